"""The exact oracle: for float32 or float64 rays and spheres, taken as exact
values, the exact closest hit, its root correctly rounded, and each sphere's
exact silhouette distance.

Method: a filter, as in Shewchuk's adaptive predicates or CGAL's filtered
kernels. Every ray is first solved in vectorized double-word arithmetic
(:mod:`harness.oracle.double_word`, about 106 bits), carrying a rigorous
first-order error bound for each quantity, built from the published
per-operation bounds and padded by a factor of 2. A ray is *certified* when
the bounds decide everything: the sign of the discriminant, each root against
``tmin``/``tmax``, which sphere is closest, and the rounding of the root to the
caller's precision. The few rays that are not certified (tangent rays, origins
exactly on a surface, near-ties between spheres) are solved again in exact
rational arithmetic (:mod:`harness.oracle.rational`). Double-word rather than
rationals throughout because it is about 10^4 times faster, and rather than
plain float64 because the discriminant's cancellation needs the extra bits.

Per sphere, float64 comes first (:func:`harness.oracle.prefilter.pair_terms`:
``f``, ``|f x d|^2``, ``|f|^2`` for every ray), then double-word only where
float64 cannot answer. The silhouette gap and centre distance: from float64
for the *far misses* (:mod:`harness.oracle.far_miss`: pairs whose float64 gap
is proven within 32 u of the exact one), from the double-word ``|f x d|^2``,
``disc`` and ``|f|^2`` (:func:`_line_terms`) for the others
(``exact_intersect(..., far_gaps=False)``: for every pair, as before). The
root pass (``b``, error bounds, roots, their certification) runs only on the
rays that the float64 prefilter (:mod:`harness.oracle.prefilter`) cannot rule
out: those whose line misses the sphere by more than a rigorous bound on the
float64 error, or whose sphere lies certainly outside ``[tmin, tmax]``, and
for which the double-word pass would certainly have decided the same. The
results are bit-identical with and without it
(``exact_intersect(..., prefilter=False)``); neither switch changes the
index, the rounded roots or ``fallback_rays``.

The discriminant is evaluated as ``disc = a r^2 - |f x d|^2`` (Lagrange's
identity ``(f.d)^2 - (d.d)(f.f) = -|f x d|^2``), with ``f = o - c`` exact:
it cancels only at a silhouette, where cancellation is the true condition of
the problem, not (as the textbook ``b^2 - a c`` does) for every ray towards a
distant sphere.

Documented outcomes for invalid input: a ray with a NaN or infinite component
or a zero direction hits nothing (``valid_ray`` is False); a sphere with a
non-finite centre or radius, or radius <= 0, is never hit (``valid_sphere``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from harness.oracle import double_word as dw
from harness.oracle import far_miss, prefilter, rational

PADDING = 2.0
"""Factor on every first-order bound, covering the neglected second-order terms."""

_U2 = dw.U2


@dataclass(frozen=True)
class OracleResult:
    index: np.ndarray
    """(N,) int32: the exactly closest sphere hit in [tmin, tmax], -1 on a miss."""
    t_float32: np.ndarray
    """(N,) float32: the exact root correctly rounded to float32; inf on a miss."""
    t_float64: np.ndarray
    """(N,) float64: the exact root correctly rounded to float64; inf on a miss."""
    silhouette_gap: np.ndarray
    """(N, M) float64: distance of the sphere's centre from the ray's line minus
    the radius (world units): negative where the line enters the sphere; NaN
    for an invalid ray or sphere. Two kinds of pairs:

    * *far misses* (:mod:`harness.oracle.far_miss`: the line passes at least
      about 1.25 r from the centre and ``|o - c| <= 10 gap``; most pairs of a
      scene with many spheres) take the float64 ``sqrt(|f x d|^2 / d.d) - r``:
      proven within ``GAP_BOUND_U`` = 32 u of the exact gap (u = 2^-53), so
      fewer than 32 ulps (measured against mpmath: at most 6.7 u, 6 ulps, on
      random and aimed far misses, float32 and float64, scales 1e-30..1e18);
    * all others, silhouettes included, the double-word discriminant: the
      error is a few float64 ulps of the gap plus at most about 1e-30 |o - c|^2
      / (line distance + radius), so about 1e-31 of the scale at a silhouette
      (measured: 4 u of the gap on random pairs, 1e-32 (|o - c| + r) on
      tangent rays).

    ``exact_intersect(..., far_gaps=False)`` gives the double-word value for
    every pair."""
    centre_distance: np.ndarray
    """(N, M) float64: |o - c|, the scale of the ambiguity band; NaN for an
    invalid ray or sphere. For far misses the float64 ``sqrt(f.f)``, proven
    within 3.51 u (measured: 2.4 u); otherwise from the double-word ``f.f``,
    within 1.5 u (measured: 1.4 u)."""
    valid_ray: np.ndarray
    valid_sphere: np.ndarray
    fallback_rays: int
    """How many rays needed the rational fallback."""

    def t_rounded(self, precision: str) -> np.ndarray:
        """The exact root correctly rounded to ``precision`` ('f32' or 'f64')."""
        return self.t_float32 if precision == "f32" else self.t_float64


def _abs(x):
    return np.abs(x[0])


def _certified_round(t, rel, dtype):
    """Round double-word ``t``, whose relative error is at most ``rel``, to
    ``dtype``: the rounded value, and whether it is certain (both ends of the
    error interval round to it; rounding is monotone)."""
    width = (rel + 8 * _U2) * np.abs(t[0])
    rnd = dw.to_float if dtype == np.float64 else _dw_to_f32
    value = rnd(t)
    sure = (rnd(dw.add(t, dw.from_float(-width))) == value) & (rnd(dw.add(t, dw.from_float(width))) == value)
    return value, sure


def _dw_to_f32(x) -> np.ndarray:
    """Correctly round double-word values to float32. ``float32(hi)`` is right
    unless ``hi`` lies exactly halfway between two float32 numbers and ``lo``
    breaks the tie: since |lo| <= ulp64(hi) / 2, no other midpoint can lie
    between ``hi`` and ``hi + lo``."""
    hi, lo = x
    with np.errstate(over="ignore", invalid="ignore"):
        r = hi.astype(np.float32)
        r64 = r.astype(np.float64)
        toward = np.where(r64 < hi, np.nextafter(r, np.float32(np.inf)), np.nextafter(r, np.float32(-np.inf)))
        midpoint = (hi != r64) & ((r64 + toward.astype(np.float64)) / 2 == hi)
    fix = midpoint & (((r64 < hi) & (lo > 0)) | ((r64 > hi) & (lo < 0)))
    return np.where(fix, toward, r).astype(np.float32)


_CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))
"""(i, j, k): component i of f x d is f_j d_k - f_k d_j."""


class _RayTerms(NamedTuple):
    """What depends on the ray only, computed once per block (:func:`_ray_terms`)."""

    d: tuple
    """The float64 direction components, one contiguous (N,) array per axis."""
    d_parts: tuple
    """Dekker splits of the direction components, per axis."""
    a: tuple
    """d.d in double-word."""
    a_parts: tuple
    """Dekker split of ``a[0]``."""


class _LineTerms(NamedTuple):
    """Double-word quantities of one sphere and many rays that the silhouette gap needs
    (:func:`_line_terms`); the root pass reuses them."""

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
    """r^2 (scalars), exact."""
    a_r2: tuple
    """(d.d) r^2."""
    disc: tuple
    """a r^2 - |f x d|^2."""
    ff: tuple
    """|f|^2."""


def _ray_terms(d_cols: tuple) -> _RayTerms:
    """``a = d.d`` in double-word and the splits that every sphere's products reuse. Splitting an
    operand once instead of at every product gives the same values (the same operations), faster."""
    d_parts = tuple(dw.split(di) for di in d_cols)
    a = dw.add(dw.add(dw.two_prod(d_cols[0], d_cols[0], d_parts[0], d_parts[0]),
                      dw.two_prod(d_cols[1], d_cols[1], d_parts[1], d_parts[1])),
               dw.two_prod(d_cols[2], d_cols[2], d_parts[2], d_parts[2]))
    return _RayTerms(d_cols, d_parts, a, dw.split(a[0]))


def _line_terms(o_cols, ray: _RayTerms, center, radius) -> _LineTerms:
    """The double-word terms of one sphere (float64 ``center``, ``radius``) for all rays
    (``o_cols``: the origins' components, each contiguous)."""
    d, d_parts = ray.d, ray.d_parts
    f = [dw.two_sum(o_cols[i], -center[i]) for i in range(3)]  # exact
    f_parts = [dw.split(fi[0]) for fi in f]
    cross2 = dw.from_float(np.zeros(len(o_cols[0])))
    xs, x2s = [], []
    for i, j, k in _CYCLIC:
        x = dw.sub(dw.mul_fp(f[j], d[k], f_parts[j], d_parts[k]), dw.mul_fp(f[k], d[j], f_parts[k], d_parts[j]))
        x2 = dw.square(x)
        cross2 = dw.add(cross2, x2)
        xs.append(x)
        x2s.append(x2)
    r2 = dw.two_prod(radius, radius)  # scalars: the same IEEE operations as on arrays
    a_r2 = dw.mul(ray.a, r2, ray.a_parts)
    disc = dw.sub(a_r2, cross2)
    ff = dw.add(dw.add(dw.square(f[0], f_parts[0]), dw.square(f[1], f_parts[1])), dw.square(f[2], f_parts[2]))
    return _LineTerms(tuple(f), tuple(f_parts), tuple(xs), tuple(x2s), cross2, r2, a_r2, disc, ff)


def _gap_and_distance(terms: _LineTerms, a_float, radius):
    """Silhouette gap and centre distance (world units), float64, for every ray of ``terms``
    (``a_float``: ``dw.to_float(d.d)``)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        centre_distance = np.sqrt(dw.to_float(terms.ff))
        line_distance = np.sqrt(dw.to_float(terms.cross2) / a_float)
        gap = -dw.to_float(terms.disc) / (a_float * (line_distance + radius))
    return gap, centre_distance


def _sphere_pass(ray: _RayTerms, terms: _LineTerms, tmin, tmax):
    """Double-word solution for one sphere and the rays of ``ray`` and ``terms``, with
    rigorous error bounds.

    Returns (decided, hit, t_dw, rel_err): ``decided`` where the bounds settle
    hit/miss and the root; ``t_dw`` and ``rel_err`` the chosen root and its
    relative error bound.
    """
    f, d, a = terms.f, ray.d, ray.a
    f_abs = [np.abs(fi[0]) for fi in f]
    d_abs = [np.abs(di) for di in d]

    err_a = 2 * dw.ERR_ADD * _U2 * a[0]

    prods = [dw.mul_fp(f[i], d[i], terms.f_parts[i], ray.d_parts[i]) for i in range(3)]
    b = dw.add(dw.add(prods[0], prods[1]), prods[2])
    err_b = (dw.ERR_MUL_FP + 2 * dw.ERR_ADD) * _U2 * sum(f_abs[i] * d_abs[i] for i in range(3))

    cross2 = terms.cross2
    err_cross2 = np.zeros(len(d[0]))
    for (i, j, k), x, x2 in zip(_CYCLIC, terms.x, terms.x2):
        e = (dw.ERR_MUL_FP + dw.ERR_ADD) * _U2 * (f_abs[j] * d_abs[k] + f_abs[k] * d_abs[j])
        err_cross2 += (2 * _abs(x) + e) * e + dw.ERR_MUL * _U2 * x2[0]
    err_cross2 += 2 * dw.ERR_ADD * _U2 * cross2[0]

    r2, a_r2, disc = terms.r2, terms.a_r2, terms.disc
    err_a_r2 = err_a * r2[0] + dw.ERR_MUL * _U2 * a_r2[0]
    err_disc = PADDING * (err_a_r2 + err_cross2 + dw.ERR_ADD * _U2 * (a_r2[0] + cross2[0]))

    ff = terms.ff
    c_prime = dw.sub(ff, r2)
    err_c = PADDING * ((dw.ERR_MUL + 2 * dw.ERR_ADD) * _U2 * ff[0] + dw.ERR_ADD * _U2 * (ff[0] + r2[0]))

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        hit_sure = disc[0] - err_disc > 0
        miss_sure = disc[0] + err_disc < 0
        root = dw.sqrt((np.where(hit_sure, disc[0], 0.0), np.where(hit_sure, disc[1], 0.0)))
        err_root = err_disc / np.sqrt(np.maximum(disc[0] - err_disc, 0)) + dw.ERR_SQRT * _U2 * root[0]
        sign = np.where(b[0] >= 0, 1.0, -1.0)
        q = dw.neg(dw.add(b, (sign * root[0], sign * root[1])))
        err_q = err_b + err_root + dw.ERR_ADD * _U2 * (np.abs(b[0]) + root[0])
        rel_q = err_q / np.abs(q[0])
        t_q = dw.div(q, a)                      # q / a
        t_c = dw.div(c_prime, q)                # c' / q
        rel_tq = PADDING * (rel_q + err_a / a[0] + dw.ERR_DIV * _U2)
        rel_tc = PADDING * (err_c / np.abs(c_prime[0]) + rel_q + dw.ERR_DIV * _U2)

        near_is_q = t_q[0] <= t_c[0]
        t0 = tuple(np.where(near_is_q, t_q[i], t_c[i]) for i in range(2))
        t1 = tuple(np.where(near_is_q, t_c[i], t_q[i]) for i in range(2))
        rel0 = np.where(near_is_q, rel_tq, rel_tc)
        rel1 = np.where(near_is_q, rel_tc, rel_tq)
        lo0, hi0 = t0[0] - rel0 * np.abs(t0[0]), t0[0] + rel0 * np.abs(t0[0])
        lo1, hi1 = t1[0] - rel1 * np.abs(t1[0]), t1[0] + rel1 * np.abs(t1[0])
        separated = hi0 < lo1
        in0 = (lo0 >= tmin) & (hi0 <= tmax)
        out0 = (hi0 < tmin) | (lo0 > tmax)
        in1 = (lo1 >= tmin) & (hi1 <= tmax)
        out1 = (hi1 < tmin) | (lo1 > tmax)
        choose0 = in0
        choose1 = out0 & in1
        none = out0 & out1
        root_decided = separated & (choose0 | choose1 | none) & np.isfinite(rel0) & np.isfinite(rel1)

    decided = miss_sure | (hit_sure & root_decided)
    hit = hit_sure & root_decided & (choose0 | choose1)
    t = tuple(np.where(choose0, t0[i], t1[i]) for i in range(2))
    rel = np.where(choose0, rel0, rel1)
    return decided, hit, t, rel


CHUNK = 1 << 14
"""Rays per block: numpy temporaries of this size stay in cache (about 3x faster than one block)."""


MAGNITUDE_RANGE = (2.0**-200, 2.0**200)
"""Where the double-word error bounds are proven: every product of four inputs, and its low word, stays a
normal float64 (no underflow, no overflow). Every float32 value lies inside (1.4e-45 to 3.4e38); float64 inputs
beyond it (an independent 300-bit check found t off by 3e13 ulps, and hit/miss flipped, at 1e-160) are
refused."""


def check_range(origins, directions, centers, radii, tmin: float, tmax: float) -> None:
    """A ``ValueError`` for inputs the oracle cannot decide exactly: finite nonzero magnitudes outside
    :data:`MAGNITUDE_RANGE`, a NaN or ``+inf`` ``tmin``, a NaN ``tmax``, or ``tmin > tmax``. NaN and infinite
    coordinates are fine: such rays and spheres are invalid, and never hit."""
    low, high = MAGNITUDE_RANGE
    for name, values in (("origins", origins), ("directions", directions), ("centers", centers), ("radii", radii)):
        v = np.abs(np.asarray(values, dtype=np.float64))
        finite = v[np.isfinite(v) & (v > 0)]
        if finite.size and (finite.min() < low or finite.max() > high):
            raise ValueError(f"exact_intersect: {name}: nonzero magnitudes must lie in [2^-200, 2^200] (where the "
                             f"double-word bounds hold), got {finite.min():.3g} to {finite.max():.3g}")
    if np.isnan(tmin) or tmin == np.inf or np.isnan(tmax) or tmin > tmax:
        raise ValueError(f"exact_intersect: need tmin <= tmax, tmin finite or -inf, got [{tmin}, {tmax}]")
    for name, end in (("tmin", tmin), ("tmax", tmax)):
        if np.isfinite(end) and end != 0 and not low <= abs(end) <= high:
            raise ValueError(f"exact_intersect: {name} = {end:g} lies outside [2^-200, 2^200]")


def exact_intersect(origins, directions, centers, radii, tmin: float, tmax: float, *,
                    prefilter: bool = True, far_gaps: bool = True) -> OracleResult:
    """The exact answer for rays against spheres (the intersector contract's
    inputs, float32 or float64), its root correctly rounded to float32 and to
    float64.

    ``prefilter``: skip the double-word root pass for the ray-sphere pairs that
    float64 proves to have no root in range and that pass to be decided
    (:mod:`harness.oracle.prefilter`); the result is bit-identical either way,
    ``False`` exists to check that.

    ``far_gaps``: take ``silhouette_gap`` and ``centre_distance`` from float64
    for the pairs that float64 proves to be far misses, with a gap within
    ``GAP_BOUND_U`` u of itself (:mod:`harness.oracle.far_miss`); ``False``
    gives the double-word values for every pair, as before. Neither switch
    changes ``index``, the rounded roots or ``fallback_rays``.
    """
    check_range(origins, directions, centers, radii, tmin, tmax)
    n, m = len(origins), len(np.reshape(radii, -1))
    gaps, distances = np.full((n, m), np.nan), np.full((n, m), np.nan)
    parts = [_exact_block(origins[i:i + CHUNK], directions[i:i + CHUNK], centers, radii, tmin, tmax,
                          gaps[i:i + CHUNK], distances[i:i + CHUNK], prefilter, far_gaps)
             for i in range(0, max(n, 1), CHUNK)]
    if len(parts) == 1:
        return parts[0]
    # The (N, M) arrays were filled in place, block by block: only the per-ray outputs are joined.
    return OracleResult(
        *(np.concatenate([getattr(p, name) for p in parts]) for name in ("index", "t_float32", "t_float64")),
        gaps, distances, np.concatenate([p.valid_ray for p in parts]),
        parts[0].valid_sphere, sum(p.fallback_rays for p in parts))


def sphere_roots(origins, directions, centers, radii, tmin: float, spheres) -> np.ndarray:
    """(N,) float64: for each ray ``i``, the exact nearest root ``t >= tmin`` of sphere ``spheres[i]``
    alone (the other spheres ignored), correctly rounded to float64; ``inf`` where it has none or the sphere
    is invalid. What the judge needs to tell two spheres' roots apart along a ray
    (:func:`harness.compare.classify.classify`) without calling an entrant's code."""
    spheres = np.asarray(spheres, dtype=np.int64)
    c, r = np.asarray(centers).reshape(-1, 3), np.asarray(radii).reshape(-1)
    out = np.full(len(spheres), np.inf)
    for k in np.unique(spheres):
        rows = np.flatnonzero(spheres == k)
        out[rows] = exact_intersect(origins[rows], directions[rows], c[k:k + 1], r[k:k + 1], tmin, np.inf).t_float64
    return out


def root_pairs(origins, directions, centers, radii, spheres) -> tuple[np.ndarray, np.ndarray]:
    """(N,) float64 ``(near, far)``: both roots of sphere ``spheres[i]`` along ray ``i`` (any sign, no search
    interval), from the double-word discriminant ``a r^2 - |f x d|^2`` and the q-form, rounded to float64: to
    about 1e-30 relative away from tangency (near it the roots are ill-conditioned whatever the method). NaN
    where the line misses the sphere or it is invalid. What the judge needs to tell whether a disputed root
    lies at an end of the search interval (:func:`harness.compare.classify.classify`)."""
    spheres = np.asarray(spheres, dtype=np.int64)
    c, r = np.asarray(centers, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64).reshape(-1)
    near, far = np.full(len(spheres), np.nan), np.full(len(spheres), np.nan)
    for k in np.unique(spheres):
        rows = np.flatnonzero(spheres == k)
        o_cols = tuple(np.ascontiguousarray(np.asarray(origins, dtype=np.float64)[rows, i]) for i in range(3))
        d_cols = tuple(np.ascontiguousarray(np.asarray(directions, dtype=np.float64)[rows, i]) for i in range(3))
        ray = _ray_terms(d_cols)
        terms = _line_terms(o_cols, ray, c[k], r[k])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            b = dw.add(dw.add(*(dw.mul_fp(terms.f[i], d_cols[i], terms.f_parts[i], ray.d_parts[i])
                                for i in range(2))),
                       dw.mul_fp(terms.f[2], d_cols[2], terms.f_parts[2], ray.d_parts[2]))
            real = (terms.disc[0] >= 0) & np.isfinite(r[k]) & (r[k] > 0)
            root = dw.sqrt((np.where(real, terms.disc[0], 0.0), np.where(real, terms.disc[1], 0.0)))
            sign = np.where(b[0] >= 0, 1.0, -1.0)
            q = dw.neg(dw.add(b, (sign * root[0], sign * root[1])))
            t_q = dw.to_float(dw.div(q, ray.a))
            t_c = dw.to_float(dw.div(dw.sub(terms.ff, terms.r2), q))
        near[rows] = np.where(real, np.minimum(t_q, t_c), np.nan)
        far[rows] = np.where(real, np.maximum(t_q, t_c), np.nan)
    return near, far


class _Best:
    """Per ray, the closest certified hit so far (double-word root, its relative bound, sphere) and
    whether the ray needs the rational fallback."""

    def __init__(self, n: int):
        self.t = (np.full(n, np.inf), np.zeros(n))
        self.rel = np.zeros(n)
        self.index = np.full(n, -1, dtype=np.int32)
        self.undecided = np.zeros(n, dtype=bool)

    def merge(self, rows, k: int, decided, hit, t, rel) -> None:
        """Fold sphere ``k``'s pass over the rays ``rows`` (an index array or ``slice(None)``) in.
        A certified hit whose enclosure overlaps the best one's is a near-tie: undecided."""
        best_t = (self.t[0][rows], self.t[1][rows])
        best_rel, best_index = self.rel[rows], self.index[rows]
        with np.errstate(invalid="ignore"):
            lo, hi = t[0] - rel * np.abs(t[0]), t[0] + rel * np.abs(t[0])
            best_lo = best_t[0] - best_rel * np.abs(best_t[0])
            best_hi = best_t[0] + best_rel * np.abs(best_t[0])
        overlap = hit & (best_index >= 0) & ~((hi < best_lo) | (lo > best_hi))
        self.undecided[rows] |= ~decided | overlap
        better = hit & ~overlap & ((best_index < 0) | (hi < best_lo))
        self.t[0][rows] = np.where(better, t[0], best_t[0])
        self.t[1][rows] = np.where(better, t[1], best_t[1])
        self.rel[rows] = np.where(better, rel, best_rel)
        self.index[rows] = np.where(better, k, best_index)


class _Float64Pass:
    """Per block, the float64 work in front of the double-word pass: the terms of each pair
    (:func:`harness.oracle.prefilter.pair_terms`), the prefilter's candidates and the far misses."""

    def __init__(self, o, d, o_cols, d_cols, valid_ray, c, r):
        self.valid_ray = valid_ray
        self.o_cols, self.d_cols = o_cols, d_cols
        self.a = prefilter.direction_norm2(self.d_cols)
        self.ray_tame = valid_ray & prefilter.tame(o) & prefilter.tame(d)
        self.sphere_tame = prefilter.tame(np.column_stack([c, r]))

    def terms(self, center, radius) -> prefilter.PairTerms:
        return prefilter.pair_terms(self.o_cols, self.d_cols, self.a, center, radius)

    def root_rows(self, terms, k: int, radius, tmin, tmax) -> np.ndarray:
        """(N,) bool: the valid rays that sphere ``k`` still needs the root pass for."""
        if not self.sphere_tame[k]:
            return self.valid_ray
        need = np.zeros(len(self.valid_ray), dtype=bool)
        need[prefilter.candidates(terms, self.d_cols, self.a, self.ray_tame, radius, tmin, tmax)] = True
        return need & self.valid_ray

    def far(self, terms, k: int, radius) -> far_miss.FarMiss:
        pair_tame = self.ray_tame & self.sphere_tame[k]
        return far_miss.far_misses(terms.cross2, self.a, terms.ff, radius, pair_tame)


def _take(value, rows):
    """``value`` (nested tuples of arrays and scalars) restricted to the rays ``rows``."""
    if isinstance(value, tuple):
        items = [_take(v, rows) for v in value]
        return type(value)(*items) if hasattr(value, "_fields") else tuple(items)
    return value[rows] if np.ndim(value) else value


def _double_word_pass(o_cols, ray: _RayTerms, a_float, center, radius, k: int, need_root, need_gap, gap, dist,
                      best: _Best, tmin, tmax) -> None:
    """Sphere ``k`` in double-word, on the rays that need it: the gap and centre distance where ``need_gap``
    (written into ``gap``, ``dist``), the root pass where ``need_root`` (merged into ``best``). Every quantity is
    elementwise, so computing it on a subset of the rays gives the same bits."""
    need = need_root | need_gap
    count = np.count_nonzero(need)
    if count == 0:
        return
    # Gathering the ray terms (16 arrays) costs about as much as computing them for all: only below half.
    everything = count > len(need) // 2
    rows = slice(None) if everything else np.flatnonzero(need)
    sub_ray = ray if everything else _take(ray, rows)
    terms = _line_terms(o_cols[:, rows], sub_ray, center, radius)
    gap_dw, dist_dw = _gap_and_distance(terms, a_float[rows], radius)
    if everything:
        np.copyto(gap, gap_dw, where=need_gap)
        np.copyto(dist, dist_dw, where=need_gap)
        root_rows = np.flatnonzero(need_root)
    else:
        gap_here = need_gap[rows]
        gap[rows[gap_here]] = gap_dw[gap_here]
        dist[rows[gap_here]] = dist_dw[gap_here]
        root_rows = rows[need_root[rows]]
    if root_rows.size == len(need):
        best.merge(slice(None), k, *_sphere_pass(sub_ray, terms, tmin, tmax))
    elif root_rows.size:
        # Positions of the root rows within ``rows``: integer indices, taken once for every array.
        at = root_rows if everything else np.flatnonzero(need_root[rows])
        best.merge(root_rows, k, *_sphere_pass(_take(sub_ray, at), _take(terms, at), tmin, tmax))


def _exact_block(origins, directions, centers, radii, tmin, tmax, gaps, distances, use_prefilter: bool = True,
                 far_gaps: bool = True) -> OracleResult:
    """One block of rays; ``gaps`` and ``distances`` are its rows of the (N, M) outputs, NaN-filled, written here."""
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    n = len(o)
    valid_ray = np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1) & (np.abs(d).max(axis=1) > 0)
    valid_sphere = np.isfinite(c).all(axis=1) & np.isfinite(r) & (r > 0)

    best = _Best(n)
    safe_o = np.where(valid_ray[:, None], o, 0.0)
    safe_d = np.where(valid_ray[:, None], d, 1.0)
    # Component-major copies: every sphere reads each component many times, contiguous is faster.
    o_cols, d_cols = np.ascontiguousarray(safe_o.T), np.ascontiguousarray(safe_d.T)
    ray = _ray_terms(tuple(d_cols))
    a_float = dw.to_float(ray.a)
    float64 = _Float64Pass(safe_o, safe_d, o_cols, d_cols, valid_ray, c, r) if use_prefilter or far_gaps else None
    every_ray = np.ones(n, dtype=bool)
    for k in np.flatnonzero(valid_sphere):
        pair = float64.terms(c[k], r[k]) if float64 is not None else None
        # Without the prefilter every ray takes the root pass, invalid ones too (masked below), as it always did.
        need_root = float64.root_rows(pair, k, r[k], tmin, tmax) if use_prefilter else every_ray
        # Each column is assembled contiguous and written once: scattered writes into the (N, M) outputs are slow.
        gap, dist = np.full(n, np.nan), np.full(n, np.nan)
        need_gap = valid_ray
        if far_gaps:
            far = float64.far(pair, k, r[k])
            np.copyto(gap, far.gap, where=far.far)
            np.copyto(dist, far.centre_distance, where=far.far)
            need_gap = valid_ray & ~far.far
        _double_word_pass(o_cols, ray, a_float, c[k], r[k], k, need_root, need_gap, gap, dist, best, tmin, tmax)
        gaps[:, k], distances[:, k] = gap, dist
    undecided = best.undecided & valid_ray
    best_index = np.where(valid_ray, best.index, -1).astype(np.int32)
    best_t, best_rel = best.t, best.rel

    hit = best_index >= 0
    t32 = np.full(n, np.inf, dtype=np.float32)
    t64 = np.full(n, np.inf)
    if hit.any():
        t_hit = (best_t[0][hit], best_t[1][hit])
        t32[hit], sure32 = _certified_round(t_hit, best_rel[hit], np.float32)
        t64[hit], sure64 = _certified_round(t_hit, best_rel[hit], np.float64)
        undecided[np.flatnonzero(hit)[~(sure32 & sure64)]] = True

    rows = np.flatnonzero(undecided)
    for i in rows:
        index, root = rational.closest_hit(o[i], d[i], c, r, tmin, tmax, valid_sphere)
        best_index[i] = index
        t32[i] = root.round(np.float32) if root is not None else np.inf
        t64[i] = root.round(np.float64) if root is not None else np.inf
    return OracleResult(best_index, t32, t64, gaps, distances, valid_ray, valid_sphere, len(rows))
