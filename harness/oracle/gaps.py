"""The double-word terms of ray-sphere pairs, and from them (or from float64 where
:mod:`harness.oracle.far_miss` proves it accurate) the silhouette gap and the
centre distance of any given pairs, on demand.

:func:`line_terms` is shared by the oracle's root pass
(:mod:`harness.oracle.exact`) and :func:`pair_geometry`. Every quantity is
elementwise over the pairs: a sphere's centre and radius may be scalars (one
sphere, many rays) or arrays (one sphere per pair), and a pair computed alone,
in a block, or gathered with others gets the same bits (the same IEEE
operations: :mod:`harness.oracle.double_word` runs its scalar and array paths
in one order).

The silhouette gap (world units) is the distance of the sphere's centre from
the ray's line minus the radius, negative where the line enters the sphere;
the centre distance is ``|o - c|``. Two kinds of pairs:

* *far misses* (:func:`harness.oracle.far_miss.far_misses`: the line passes at
  least about 1.25 r from the centre and ``|o - c| <= 10 gap``) take the
  float64 ``sqrt(|f x d|^2 / d.d) - r``, proven within ``GAP_BOUND_U`` = 32 u
  of the exact gap (u = 2^-53; measured against mpmath at most 6.7 u), and
  the float64 ``sqrt(f.f)``, within 3.51 u (measured 2.4 u);
* all others, silhouettes included, the double-word discriminant
  (:func:`gap_and_distance`): the gap's error is a few float64 ulps of the gap
  plus at most about 1e-30 |o - c|^2 / (line distance + radius), so about
  1e-31 of the scale at a silhouette (measured: 4 u of the gap on random
  pairs, 1e-32 (|o - c| + r) on tangent rays); the centre distance within
  1.5 u (measured 1.4 u).

``far_gaps=False`` gives the double-word values for every pair.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from harness.oracle import double_word as dw
from harness.oracle import far_miss, prefilter

CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))
"""(i, j, k): component i of f x d is f_j d_k - f_k d_j."""

PAIR_CHUNK = 1 << 14
"""Pairs per pass: numpy temporaries of this size stay in cache (as the oracle's ray blocks)."""


class RayTerms(NamedTuple):
    """What depends on the ray only, computed once per block (:func:`ray_terms`)."""

    d: tuple
    """The float64 direction components, one contiguous (N,) array per axis."""
    d_parts: tuple
    """Dekker splits of the direction components, per axis."""
    a: tuple
    """d.d in double-word."""
    a_parts: tuple
    """Dekker split of ``a[0]``."""


class LineTerms(NamedTuple):
    """Double-word quantities of ray-sphere pairs that the silhouette gap needs (:func:`line_terms`); the
    root pass reuses them."""

    f: tuple
    """o - c per axis, exact."""
    f_parts: tuple
    """Dekker splits of ``f[i][0]``."""
    x: tuple
    """(f x d)_i per axis."""
    x2: tuple
    """(f x d)_i^2 per axis."""
    cross2: tuple
    """|f x d|^2."""
    r2: tuple
    """r^2, exact."""
    a_r2: tuple
    """(d.d) r^2."""
    disc: tuple
    """a r^2 - |f x d|^2."""
    ff: tuple
    """|f|^2."""


def ray_terms(d_cols: tuple) -> RayTerms:
    """``a = d.d`` in double-word and the splits that every sphere's products reuse. Splitting an
    operand once instead of at every product gives the same values (the same operations), faster."""
    d_parts = tuple(dw.split(di) for di in d_cols)
    a = dw.add(dw.add(dw.two_prod(d_cols[0], d_cols[0], d_parts[0], d_parts[0]),
                      dw.two_prod(d_cols[1], d_cols[1], d_parts[1], d_parts[1])),
               dw.two_prod(d_cols[2], d_cols[2], d_parts[2], d_parts[2]))
    return RayTerms(d_cols, d_parts, a, dw.split(a[0]))


def line_terms(o_cols, ray: RayTerms, center, radius) -> LineTerms:
    """The double-word terms of spheres (float64 ``center`` components and ``radius``: scalars, or one per
    ray) against the rays (``o_cols``: the origins' components, each contiguous)."""
    d, d_parts = ray.d, ray.d_parts
    f = [dw.two_sum(o_cols[i], -center[i]) for i in range(3)]  # exact
    f_parts = [dw.split(fi[0]) for fi in f]
    cross2 = dw.from_float(np.zeros(len(o_cols[0])))
    xs, x2s = [], []
    for i, j, k in CYCLIC:
        x = dw.sub(dw.mul_fp(f[j], d[k], f_parts[j], d_parts[k]), dw.mul_fp(f[k], d[j], f_parts[k], d_parts[j]))
        x2 = dw.square(x)
        cross2 = dw.add(cross2, x2)
        xs.append(x)
        x2s.append(x2)
    r2 = dw.two_prod(radius, radius)  # scalars or arrays: the same IEEE operations
    a_r2 = dw.mul(ray.a, r2, ray.a_parts)
    disc = dw.sub(a_r2, cross2)
    ff = dw.add(dw.add(dw.square(f[0], f_parts[0]), dw.square(f[1], f_parts[1])), dw.square(f[2], f_parts[2]))
    return LineTerms(tuple(f), tuple(f_parts), tuple(xs), tuple(x2s), cross2, r2, a_r2, disc, ff)


def gap_and_distance(terms: LineTerms, a_float, radius):
    """Silhouette gap and centre distance (world units), float64, for every pair of ``terms``
    (``a_float``: ``dw.to_float(d.d)``)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        centre_distance = np.sqrt(dw.to_float(terms.ff))
        line_distance = np.sqrt(dw.to_float(terms.cross2) / a_float)
        gap = -dw.to_float(terms.disc) / (a_float * (line_distance + radius))
    return gap, centre_distance


def valid_rays(o, d) -> np.ndarray:
    """(N,) bool: finite origin and direction, direction not zero (column by column: faster than over axis 1)."""
    out = (d[:, 0] != 0) | (d[:, 1] != 0) | (d[:, 2] != 0)
    for x in (o, d):
        for i in range(3):
            out &= np.isfinite(x[:, i])
    return out


def valid_spheres(c, r) -> np.ndarray:
    """(M,) bool: finite centre and radius, radius > 0."""
    return np.isfinite(c[:, 0]) & np.isfinite(c[:, 1]) & np.isfinite(c[:, 2]) & np.isfinite(r) & (r > 0)


def take(value, rows):
    """``value`` (nested tuples of arrays and scalars) restricted to the entries ``rows``."""
    if isinstance(value, tuple):
        items = [take(v, rows) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value[rows] if np.ndim(value) else value


def pair_geometry(origins, directions, centers, radii, rows, spheres, *, far_gaps: bool = True):
    """Silhouette gap and centre distance (world units, float64, module docstring) of the pairs (ray
    ``rows[j]``, sphere ``spheres[j]``): (P,) arrays each, NaN where the ray (a NaN or infinite component, or
    a zero direction) or the sphere (a non-finite centre or radius, or radius <= 0) is invalid.

    ``origins``, ``directions``: (N, 3), float64 or float32 (the rows read are promoted to float64);
    ``centers``: (M, 3), ``radii``: (M,) float64. O(P) time and
    memory, in passes of :data:`PAIR_CHUNK` pairs."""
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    spheres = np.asarray(spheres, dtype=np.int64).reshape(-1)
    gap, distance = np.full(rows.size, np.nan), np.full(rows.size, np.nan)
    if rows.size == 0:
        return gap, distance
    for start in range(0, rows.size, PAIR_CHUNK):
        i, k = rows[start:start + PAIR_CHUNK], spheres[start:start + PAIR_CHUNK]
        # Rows promoted as read: the rays may be kept in their own precision (float32 is exact in float64).
        o, d = np.asarray(origins[i], dtype=np.float64), np.asarray(directions[i], dtype=np.float64)
        c, r = centers[k], radii[k]
        valid = valid_rays(o, d) & valid_spheres(c, r)
        at = np.flatnonzero(valid)
        if at.size == 0:
            continue
        o_cols, d_cols = np.ascontiguousarray(o[at].T), np.ascontiguousarray(d[at].T)
        center, radius = tuple(np.ascontiguousarray(c[at, j]) for j in range(3)), r[at]
        chunk_gap, chunk_distance = np.full(at.size, np.nan), np.full(at.size, np.nan)
        rest = np.arange(at.size)
        if far_gaps:
            pair_tame = prefilter.tame(o[at]) & prefilter.tame(d[at]) & prefilter.tame(np.column_stack([c[at], radius]))
            a = prefilter.direction_norm2(d_cols)
            terms = prefilter.pair_terms(o_cols, d_cols, a, center, radius)
            far = far_miss.far_misses(terms.cross2, a, terms.ff, radius, pair_tame)
            chunk_gap[far.far], chunk_distance[far.far] = far.gap[far.far], far.centre_distance[far.far]
            rest = np.flatnonzero(~far.far)
        if rest.size:
            ray = ray_terms(tuple(np.ascontiguousarray(d_cols[j, rest]) for j in range(3)))
            terms = line_terms(o_cols[:, rest], ray, tuple(cj[rest] for cj in center), radius[rest])
            chunk_gap[rest], chunk_distance[rest] = gap_and_distance(terms, dw.to_float(ray.a), radius[rest])
        gap[start + at], distance[start + at] = chunk_gap, chunk_distance
    return gap, distance
