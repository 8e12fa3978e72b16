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

import numpy as np

from harness.oracle import double_word as dw
from harness.oracle import rational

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
    the radius (world units): negative where the line enters the sphere. Exact
    to about 1e-25 relative; NaN for an invalid ray or sphere."""
    centre_distance: np.ndarray
    """(N, M) float64: |o - c|, the scale of the ambiguity band."""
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


def _sphere_pass(o, d, center, radius, tmin, tmax):
    """Double-word solution for one sphere and all rays.

    Returns (decided, hit, t_dw, rel_err, gap, centre_distance): ``decided``
    where the bounds settle hit/miss and the root; ``t_dw`` and ``rel_err``
    the chosen root and its relative error bound.
    """
    f = [dw.two_sum(o[:, i], -center[i]) for i in range(3)]  # exact
    f_abs = [np.abs(fi[0]) for fi in f]
    d_abs = [np.abs(d[:, i]) for i in range(3)]

    a = dw.add(dw.add(dw.two_prod(d[:, 0], d[:, 0]), dw.two_prod(d[:, 1], d[:, 1])), dw.two_prod(d[:, 2], d[:, 2]))
    err_a = 2 * dw.ERR_ADD * _U2 * a[0]

    prods = [dw.mul_fp(f[i], d[:, i]) for i in range(3)]
    b = dw.add(dw.add(prods[0], prods[1]), prods[2])
    err_b = (dw.ERR_MUL_FP + 2 * dw.ERR_ADD) * _U2 * sum(f_abs[i] * d_abs[i] for i in range(3))

    cross2 = dw.from_float(np.zeros(len(o)))
    err_cross2 = np.zeros(len(o))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        x = dw.sub(dw.mul_fp(f[j], d[:, k]), dw.mul_fp(f[k], d[:, j]))
        e = (dw.ERR_MUL_FP + dw.ERR_ADD) * _U2 * (f_abs[j] * d_abs[k] + f_abs[k] * d_abs[j])
        x2 = dw.square(x)
        err_cross2 += (2 * _abs(x) + e) * e + dw.ERR_MUL * _U2 * x2[0]
        cross2 = dw.add(cross2, x2)
    err_cross2 += 2 * dw.ERR_ADD * _U2 * cross2[0]

    r2 = dw.two_prod(np.full(len(o), radius), np.full(len(o), radius))
    a_r2 = dw.mul(a, r2)
    err_a_r2 = err_a * r2[0] + dw.ERR_MUL * _U2 * a_r2[0]
    disc = dw.sub(a_r2, cross2)
    err_disc = PADDING * (err_a_r2 + err_cross2 + dw.ERR_ADD * _U2 * (a_r2[0] + cross2[0]))

    ff = dw.add(dw.add(dw.square(f[0]), dw.square(f[1])), dw.square(f[2]))
    c_prime = dw.sub(ff, r2)
    err_c = PADDING * ((dw.ERR_MUL + 2 * dw.ERR_ADD) * _U2 * ff[0] + dw.ERR_ADD * _U2 * (ff[0] + r2[0]))

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        centre_distance = np.sqrt(dw.to_float(ff))
        line_distance = np.sqrt(dw.to_float(cross2) / dw.to_float(a))
        gap = -dw.to_float(disc) / (dw.to_float(a) * (line_distance + radius))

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
    return decided, hit, t, rel, gap, centre_distance


CHUNK = 1 << 14
"""Rays per block: numpy temporaries of this size stay in cache (about 3x faster than one block)."""


def exact_intersect(origins, directions, centers, radii, tmin: float, tmax: float) -> OracleResult:
    """The exact answer for rays against spheres (the intersector contract's
    inputs, float32 or float64), its root correctly rounded to float32 and to
    float64."""
    n = len(origins)
    if n <= CHUNK:
        return _exact_block(origins, directions, centers, radii, tmin, tmax)
    parts = [_exact_block(origins[i:i + CHUNK], directions[i:i + CHUNK], centers, radii, tmin, tmax)
             for i in range(0, n, CHUNK)]
    return OracleResult(
        *(np.concatenate([getattr(p, name) for p in parts])
          for name in ("index", "t_float32", "t_float64", "silhouette_gap", "centre_distance", "valid_ray")),
        parts[0].valid_sphere, sum(p.fallback_rays for p in parts))


def _exact_block(origins, directions, centers, radii, tmin, tmax) -> OracleResult:
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    n, m = len(o), len(r)
    valid_ray = np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1) & (np.abs(d).max(axis=1) > 0)
    valid_sphere = np.isfinite(c).all(axis=1) & np.isfinite(r) & (r > 0)

    best_t = (np.full(n, np.inf), np.zeros(n))
    best_rel = np.zeros(n)
    best_index = np.full(n, -1, dtype=np.int32)
    undecided = np.zeros(n, dtype=bool)
    gaps = np.full((n, m), np.nan)
    distances = np.full((n, m), np.nan)
    safe_o = np.where(valid_ray[:, None], o, 0.0)
    safe_d = np.where(valid_ray[:, None], d, 1.0)
    for k in np.flatnonzero(valid_sphere):
        decided, hit, t, rel, gap, dist = _sphere_pass(safe_o, safe_d, c[k], r[k], tmin, tmax)
        gaps[:, k] = np.where(valid_ray, gap, np.nan)
        distances[:, k] = np.where(valid_ray, dist, np.nan)
        undecided |= ~decided
        with np.errstate(invalid="ignore"):
            lo, hi = t[0] - rel * np.abs(t[0]), t[0] + rel * np.abs(t[0])
            best_lo = best_t[0] - best_rel * np.abs(best_t[0])
            best_hi = best_t[0] + best_rel * np.abs(best_t[0])
        overlap = hit & (best_index >= 0) & ~((hi < best_lo) | (lo > best_hi))
        undecided |= overlap
        better = hit & ~overlap & ((best_index < 0) | (hi < best_lo))
        best_t = (np.where(better, t[0], best_t[0]), np.where(better, t[1], best_t[1]))
        best_rel = np.where(better, rel, best_rel)
        best_index = np.where(better, k, best_index).astype(np.int32)
    undecided &= valid_ray
    best_index = np.where(valid_ray, best_index, -1).astype(np.int32)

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
