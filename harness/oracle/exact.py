"""The exact oracle: for float32 or float64 rays and spheres, taken as exact
values, the exact closest hit, its root correctly rounded, and on demand the
exact silhouette distance of any ray-sphere pair.

Method: a filter, as in Shewchuk's adaptive predicates or CGAL's filtered
kernels. Every candidate ray-sphere pair is solved in vectorized double-word
arithmetic (:mod:`harness.oracle.double_word`, about 106 bits), carrying a
rigorous first-order error bound for each quantity, built from the published
per-operation bounds and padded by a factor of 2. A ray is *certified* when
the bounds decide everything: the sign of the discriminant, each root against
``tmin``/``tmax``, which sphere is closest, and the rounding of the root to the
caller's precision. The few rays that are not certified (tangent rays, origins
exactly on a surface, near-ties between spheres) are solved again in exact
rational arithmetic (:mod:`harness.oracle.rational`). Double-word rather than
rationals throughout because it is about 10^4 times faster, and rather than
plain float64 because the discriminant's cancellation needs the extra bits.

Which pairs are solved: a conservative float64 bounding volume hierarchy
(:mod:`harness.oracle.culling`, from :data:`CULL_MIN_SPHERES` spheres on)
leaves out the spheres whose padded box the ray's line misses (each of them a
miss that the double-word pass would certainly decide); the float64 prefilter (:mod:`harness.oracle.prefilter`)
then leaves out the pairs whose line misses the sphere by more than a
rigorous bound on the float64 error, or whose sphere lies certainly outside
``[tmin, tmax]``, and for which the double-word pass would certainly have
decided the same; the double-word root pass takes the rest. Every per-pair
quantity is elementwise, so the passes run on flat arrays of (ray, sphere)
pairs, and the certified hits are folded per ray in sphere order
(:class:`_Best`). The results are bit-identical with and without the tree
(``exact_intersect(..., cull=False)``: every pair) and with and without the
prefilter (``prefilter=False``); neither switch changes the index, the
rounded roots or ``fallback_rays``. Time O(rays x candidates), memory O(rays
+ spheres) per block of :data:`CHUNK` rays.

The silhouette gap and the centre distance are computed on demand, for the
pairs asked (:meth:`OracleResult.pair_geometry`, from
:mod:`harness.oracle.gaps`): the judge needs them only at the sphere of each
answer; those at the oracle's own certified answers come with the root pass.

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

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from harness.oracle import culling, gaps, prefilter, rational
from harness.oracle import double_word as dw
from harness.oracle.prefilter import tame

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
    valid_ray: np.ndarray
    valid_sphere: np.ndarray
    fallback_rays: int
    """How many rays needed the rational fallback."""
    origins: np.ndarray
    """(N, 3) float64: the rays' origins (a copy), which :meth:`pair_geometry` reads."""
    directions: np.ndarray
    """(N, 3) float64: the rays' directions (a copy)."""
    centers: np.ndarray
    """(M, 3) float64: the spheres' centres (a copy)."""
    radii: np.ndarray
    """(M,) float64: the spheres' radii (a copy)."""
    far_gaps: bool = True
    """Whether :meth:`pair_geometry` takes far misses' gaps from float64 (:mod:`harness.oracle.gaps`)."""
    known_at_index: tuple | None = field(default=None, repr=False, compare=False)
    """``(known, gap, centre_distance)``, (N,) each: :meth:`pair_geometry` at ``index`` where ``known``, kept from
    the root pass (whose double-word terms give the same bits: a certified hit is never a far miss, whose test
    proves the line misses); the others are computed when first asked."""

    def t_rounded(self, precision: str) -> np.ndarray:
        """The exact root correctly rounded to ``precision`` ('f32' or 'f64')."""
        return self.t_float32 if precision == "f32" else self.t_float64

    def pair_geometry(self, rows, spheres) -> tuple[np.ndarray, np.ndarray]:
        """``(gap, centre_distance)``, (P,) float64 each, of the pairs (ray ``rows[j]``, sphere ``spheres[j]``):
        the distance of the centre from the ray's line minus the radius (world units, negative where the line
        enters the sphere) and ``|o - c|``; NaN for an invalid ray or sphere. Their accuracy:
        :mod:`harness.oracle.gaps` (far misses from float64 within 32 u unless ``far_gaps`` is False, the
        others from double-word). O(P)."""
        return gaps.pair_geometry(self.origins, self.directions, self.centers, self.radii, rows, spheres,
                                  far_gaps=self.far_gaps)

    def geometry_at(self, spheres) -> tuple[np.ndarray, np.ndarray]:
        """(N,) ``(gap, centre_distance)`` of each ray ``i`` with sphere ``spheres[i]`` (:meth:`pair_geometry`);
        NaN where ``spheres[i] < 0``. The values at the oracle's own spheres (``index``) are computed once and
        kept: an entrant mostly names the same sphere."""
        spheres = np.asarray(spheres, dtype=np.int64)
        gap, distance = (x.copy() for x in self._at_index)
        other = np.flatnonzero(spheres != self.index)
        gap[other], distance[other] = np.nan, np.nan
        asked = other[spheres[other] >= 0]
        gap[asked], distance[asked] = self.pair_geometry(asked, spheres[asked])
        return gap, distance

    @cached_property
    def _at_index(self) -> tuple[np.ndarray, np.ndarray]:
        known = np.zeros(len(self.index), dtype=bool)
        gap, distance = np.full(len(self.index), np.nan), np.full(len(self.index), np.nan)
        if self.known_at_index is not None:
            known, gap, distance = (x.copy() for x in self.known_at_index)
        rows = np.flatnonzero((self.index >= 0) & ~known)
        gap[rows], distance[rows] = self.pair_geometry(rows, self.index[rows])
        return gap, distance

    @cached_property
    def _every_pair(self) -> tuple[np.ndarray, np.ndarray]:
        n, m = len(self.origins), len(self.radii)
        gap, distance = self.pair_geometry(np.repeat(np.arange(n), m), np.tile(np.arange(m), n))
        return gap.reshape(n, m), distance.reshape(n, m)

    @property
    def silhouette_gap(self) -> np.ndarray:
        """(N, M) float64: :meth:`pair_geometry`'s gap of every pair, computed on first use and kept: O(N M) time
        and memory, for tests and small cases (the judge asks for the pairs it needs)."""
        return self._every_pair[0]

    @property
    def centre_distance(self) -> np.ndarray:
        """(N, M) float64: :meth:`pair_geometry`'s centre distance of every pair; O(N M), as
        :attr:`silhouette_gap`."""
        return self._every_pair[1]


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


def _sphere_pass(ray: gaps.RayTerms, terms: gaps.LineTerms, tmin, tmax):
    """Double-word solution for the ray-sphere pairs of ``ray`` and ``terms`` (elementwise), with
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
    for (i, j, k), x, x2 in zip(gaps.CYCLIC, terms.x, terms.x2):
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


CULL_MIN_SPHERES = 64
"""Fewest tame valid spheres for which the tree is built; below, every pair goes to the prefilter, which is then as
fast (measured, benchmarks/oracle_throughput.py, spheres in a box seen from outside: the tree 0.6x to 1.0x as fast
at 8 to 32 spheres, 1.4x to 1.6x at 64, 1.6x at 128, 4x to 5x at 512)."""


def exact_intersect(origins, directions, centers, radii, tmin: float, tmax: float, *,
                    prefilter: bool = True, far_gaps: bool = True, cull: bool = True) -> OracleResult:
    """The exact answer for rays against spheres (the intersector contract's
    inputs, float32 or float64), its root correctly rounded to float32 and to
    float64.

    ``cull``: solve each ray only against the spheres whose padded box its line
    meets (:mod:`harness.oracle.culling`); ``prefilter``: skip the double-word
    root pass for the pairs that float64 proves to have no root in range and
    that pass to be decided (:mod:`harness.oracle.prefilter`). The result is
    bit-identical either way; ``False`` exists to check that.

    ``far_gaps``: :meth:`OracleResult.pair_geometry` takes the silhouette gap
    and centre distance from float64 for the pairs that float64 proves to be
    far misses (:mod:`harness.oracle.far_miss`); ``False`` gives the
    double-word values for every pair. No switch changes ``index``, the
    rounded roots or ``fallback_rays``.
    """
    check_range(origins, directions, centers, radii, tmin, tmax)
    o, d = (np.array(x, dtype=np.float64).reshape(-1, 3) for x in (origins, directions))
    c = np.array(centers, dtype=np.float64).reshape(-1, 3)
    r = np.array(radii, dtype=np.float64).reshape(-1)
    valid_sphere = gaps.valid_spheres(c, r)
    sphere_tame = tame(np.column_stack([c, r]))
    valid_ray = gaps.valid_rays(o, d)
    ray_tame = valid_ray & tame(o) & tame(d)
    tree = None
    if cull and np.count_nonzero(valid_sphere & sphere_tame) >= CULL_MIN_SPHERES:
        bound = float(np.abs(o[ray_tame]).max()) if ray_tame.any() else 0.0
        tree = culling.SphereTree(c, r, np.flatnonzero(valid_sphere & sphere_tame),
                                  np.flatnonzero(valid_sphere & ~sphere_tame), bound)
    every = np.flatnonzero(valid_sphere)

    def pairs(o_cols, d_cols, valid_ray, ray_tame):
        if tree is None:
            yield from culling.every_pair(np.flatnonzero(valid_ray), every)
            return
        yield from tree.candidates(o_cols, d_cols, np.flatnonzero(ray_tame))
        yield from culling.every_pair(np.flatnonzero(valid_ray & ~ray_tame), every)

    def fallback(i, o_i, d_i):
        return rational.closest_hit(o_i, d_i, c, r, tmin, tmax, valid_sphere)

    spheres = _Spheres(c, r, valid_sphere, sphere_tame)
    parts = [_solve_block(o[i:i + CHUNK], d[i:i + CHUNK], valid_ray[i:i + CHUNK], ray_tame[i:i + CHUNK], spheres,
                          tmin, tmax, prefilter, pairs, fallback) for i in range(0, max(len(o), 1), CHUNK)]
    index, t32, t64, _, known, gap, distance = (np.concatenate([np.atleast_1d(p[j]) for p in parts])
                                                for j in range(7))
    return OracleResult(index=index, t_float32=t32, t_float64=t64, valid_ray=valid_ray, valid_sphere=valid_sphere,
                        fallback_rays=sum(p[3] for p in parts), origins=o, directions=d, centers=c, radii=r,
                        far_gaps=far_gaps, known_at_index=(known, gap, distance))


def sphere_roots(origins, directions, centers, radii, tmin: float, spheres) -> np.ndarray:
    """(N,) float64: for each ray ``i``, the exact nearest root ``t >= tmin`` of sphere ``spheres[i]``
    alone (the other spheres ignored), correctly rounded to float64; ``inf`` where it has none, the sphere
    is invalid or ``spheres[i] < 0``. What the judge needs to tell two spheres' roots apart along a ray
    (:func:`harness.compare.classify.classify`) without calling an entrant's code. One pass over the (ray,
    sphere) pairs, as :func:`exact_intersect` with that sphere alone would give."""
    spheres = np.asarray(spheres, dtype=np.int64).reshape(-1)
    c = np.array(centers, dtype=np.float64).reshape(-1, 3)
    r = np.array(radii, dtype=np.float64).reshape(-1)
    rows = np.flatnonzero(spheres >= 0)
    out = np.full(len(spheres), np.inf)
    if rows.size == 0:
        return out
    own = spheres[rows]
    o, d = (np.array(x, dtype=np.float64).reshape(-1, 3)[rows] for x in (origins, directions))
    check_range(o, d, c[own], r[own], tmin, np.inf)
    valid_sphere = gaps.valid_spheres(c, r)
    sphere_set = _Spheres(c, r, valid_sphere, prefilter.tame(np.column_stack([c, r])))
    valid_ray = gaps.valid_rays(o, d)
    ray_tame = valid_ray & prefilter.tame(o) & prefilter.tame(d)
    for start in range(0, rows.size, CHUNK):
        block_own = own[start:start + CHUNK]

        def pairs(o_cols, d_cols, valid_ray, ray_tame, block_own=block_own):
            mine = np.flatnonzero(valid_ray & valid_sphere[block_own])
            yield mine, block_own[mine]

        def fallback(i, o_i, d_i, block_own=block_own):
            k = block_own[i]
            index, root = rational.closest_hit(o_i, d_i, c[k:k + 1], r[k:k + 1], tmin, np.inf, valid_sphere[k:k + 1])
            return (k if index >= 0 else -1), root

        block = slice(start, start + CHUNK)
        part = _solve_block(o[block], d[block], valid_ray[block], ray_tame[block], sphere_set, tmin, np.inf, True,
                            pairs, fallback)
        out[rows[start:start + CHUNK]] = part[2]
    return out


def root_pairs(origins, directions, centers, radii, spheres) -> tuple[np.ndarray, np.ndarray]:
    """(N,) float64 ``(near, far)``: both roots of sphere ``spheres[i]`` along ray ``i`` (any sign, no search
    interval), from the double-word discriminant ``a r^2 - |f x d|^2`` and the q-form, rounded to float64: to
    about 1e-30 relative away from tangency (near it the roots are ill-conditioned whatever the method). NaN
    where the line misses the sphere or it is invalid. What the judge needs to tell whether a disputed root
    lies at an end of the search interval (:func:`harness.compare.classify.classify`). Elementwise over the
    pairs, in passes of :data:`harness.oracle.gaps.PAIR_CHUNK`."""
    spheres = np.asarray(spheres, dtype=np.int64).reshape(-1)
    c, r = np.asarray(centers, dtype=np.float64).reshape(-1, 3), np.asarray(radii, dtype=np.float64).reshape(-1)
    o_all, d_all = (np.asarray(x, dtype=np.float64).reshape(-1, 3) for x in (origins, directions))
    near, far = np.full(len(spheres), np.nan), np.full(len(spheres), np.nan)
    for start in range(0, len(spheres), gaps.PAIR_CHUNK):
        at = slice(start, start + gaps.PAIR_CHUNK)
        o_cols, d_cols = (tuple(np.ascontiguousarray(x[at, i]) for i in range(3)) for x in (o_all, d_all))
        k = spheres[at]
        rk = r[k]
        ray = gaps.ray_terms(d_cols)
        terms = gaps.line_terms(o_cols, ray, tuple(np.ascontiguousarray(c[k, i]) for i in range(3)), rk)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            b = dw.add(dw.add(*(dw.mul_fp(terms.f[i], d_cols[i], terms.f_parts[i], ray.d_parts[i])
                                for i in range(2))),
                       dw.mul_fp(terms.f[2], d_cols[2], terms.f_parts[2], ray.d_parts[2]))
            real = (terms.disc[0] >= 0) & np.isfinite(rk) & (rk > 0)
            root = dw.sqrt((np.where(real, terms.disc[0], 0.0), np.where(real, terms.disc[1], 0.0)))
            sign = np.where(b[0] >= 0, 1.0, -1.0)
            q = dw.neg(dw.add(b, (sign * root[0], sign * root[1])))
            t_q = dw.to_float(dw.div(q, ray.a))
            t_c = dw.to_float(dw.div(dw.sub(terms.ff, terms.r2), q))
            near[at] = np.where(real, np.minimum(t_q, t_c), np.nan)
            far[at] = np.where(real, np.maximum(t_q, t_c), np.nan)
    return near, far


class _Best:
    """Per ray, the closest certified hit so far (double-word root, its relative bound, sphere) and
    whether the ray needs the rational fallback."""

    def __init__(self, n: int):
        self.t = (np.full(n, np.inf), np.zeros(n))
        self.rel = np.zeros(n)
        self.index = np.full(n, -1, dtype=np.int32)
        self.undecided = np.zeros(n, dtype=bool)
        self.gap, self.distance = np.full(n, np.nan), np.full(n, np.nan)
        """The best hit's silhouette gap and centre distance (:func:`harness.oracle.gaps.gap_and_distance` of the
        root pass's terms: what :func:`harness.oracle.gaps.pair_geometry` gives, a certified hit never being a
        far miss), kept for the judge."""

    def fold(self, rows, k, t, rel) -> None:
        """Fold certified hits in: of sphere(s) ``k`` on the distinct rays ``rows``, root enclosures ``t (1 +-
        rel)``. A hit whose enclosure overlaps the best one's is a near-tie: undecided."""
        best_t = (self.t[0][rows], self.t[1][rows])
        best_rel, best_index = self.rel[rows], self.index[rows]
        with np.errstate(invalid="ignore"):
            lo, hi = t[0] - rel * np.abs(t[0]), t[0] + rel * np.abs(t[0])
            best_lo = best_t[0] - best_rel * np.abs(best_t[0])
            best_hi = best_t[0] + best_rel * np.abs(best_t[0])
        overlap = (best_index >= 0) & ~((hi < best_lo) | (lo > best_hi))
        self.undecided[rows] |= overlap
        better = ~overlap & ((best_index < 0) | (hi < best_lo))
        self.t[0][rows] = np.where(better, t[0], best_t[0])
        self.t[1][rows] = np.where(better, t[1], best_t[1])
        self.rel[rows] = np.where(better, rel, best_rel)
        self.index[rows] = np.where(better, k, best_index)

    def fold_in_sphere_order(self, hits) -> None:
        """Fold the certified hits ``hits`` (a list of ``(rows, spheres, t_hi, t_lo, rel, gap, distance)``
        arrays) ray by ray in increasing sphere order, as one pass per sphere would: round ``j`` folds each ray's
        ``j``-th hit. Pairs that are no hit leave the best hit alone, so their order does not matter. Once per
        block, on a fresh :class:`_Best`."""
        if not hits:
            return
        rows, spheres, t_hi, t_lo, rel, gap, distance = (np.concatenate(x) for x in zip(*hits))
        if rows.size == 0:
            return
        order = np.lexsort((spheres, rows))
        rows, spheres, t_hi, t_lo, rel, gap, distance = (x[order] for x in (rows, spheres, t_hi, t_lo, rel, gap,
                                                                               distance))
        starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
        rank = np.arange(rows.size) - np.repeat(starts, np.diff(np.r_[starts, rows.size]))
        by_rank = np.argsort(rank, kind="stable")
        bounds = np.searchsorted(rank[by_rank], np.arange(rank.max() + 2))
        first = by_rank[bounds[0]:bounds[1]]  # each ray's first hit (the fold runs once per block): nothing to beat
        self.t[0][rows[first]], self.t[1][rows[first]] = t_hi[first], t_lo[first]
        self.rel[rows[first]], self.index[rows[first]] = rel[first], spheres[first]
        for j in range(1, rank.max() + 1):
            at = by_rank[bounds[j]:bounds[j + 1]]
            self.fold(rows[at], spheres[at], (t_hi[at], t_lo[at]), rel[at])
        # Each (ray, sphere) pair is one hit at most, and the hits are sorted by it: find each best one.
        key = rows * (int(spheres.max()) + 1) + spheres
        have = np.flatnonzero(self.index >= 0)
        at = np.searchsorted(key, have * (int(spheres.max()) + 1) + self.index[have])
        self.gap[have], self.distance[have] = gap[at], distance[at]


class _Spheres:
    """The spheres of a call, float64, with their validity and tameness, and contiguous centre components."""

    def __init__(self, c, r, valid, tame_):
        self.c, self.r, self.valid, self.tame = c, r, valid, tame_
        self.c_cols = tuple(np.ascontiguousarray(c[:, i]) for i in range(3))


def _solve_block(o, d, valid_ray, ray_tame, spheres: _Spheres, tmin, tmax, use_prefilter: bool, pairs, fallback):
    """One block of rays (float64 (n, 3) ``o``, ``d``, their validity and tameness) against the spheres:
    ``pairs(o_cols, d_cols, valid_ray, ray_tame)`` yields the candidate (rays, spheres) index arrays (block
    rows); ``fallback(i, o_i, d_i)`` solves block ray ``i`` exactly, ``(index, rational.Root or None)``.
    Returns ``(index, t_float32, t_float64, fallback_rays)``."""
    n = len(o)
    # Component-major copies (contiguous per axis), invalid rays replaced by harmless values (masked below).
    o_cols = np.ascontiguousarray(np.where(valid_ray[:, None], o, 0.0).T)
    d_cols = np.ascontiguousarray(np.where(valid_ray[:, None], d, 1.0).T)
    ray = gaps.ray_terms(tuple(d_cols))
    a = prefilter.direction_norm2(d_cols)
    def kept():  # the pairs the prefilter leaves to the root pass
        for rows, ks in culling.batches(pairs(o_cols, d_cols, valid_ray, ray_tame), gaps.PAIR_CHUNK):
            if not use_prefilter:
                yield rows, ks
                continue
            d_pair, a_pair = np.take(d_cols, rows, axis=1), np.take(a, rows)
            terms = prefilter.pair_terms(np.take(o_cols, rows, axis=1), d_pair, a_pair,
                                         tuple(np.take(ci, ks) for ci in spheres.c_cols), np.take(spheres.r, ks))
            need = prefilter.candidates(terms, d_pair, a_pair, ray_tame[rows] & spheres.tame[ks],
                                        np.take(spheres.r, ks), tmin, tmax)
            yield rows[need], ks[need]

    best, hits = _Best(n), []
    for rows, ks in culling.batches(kept(), gaps.PAIR_CHUNK):
        sub_ray = gaps.take(ray, rows)
        terms = gaps.line_terms(np.take(o_cols, rows, axis=1), sub_ray,
                                tuple(np.take(ci, ks) for ci in spheres.c_cols), np.take(spheres.r, ks))
        decided, hit, t, rel = _sphere_pass(sub_ray, terms, tmin, tmax)
        best.undecided[rows[~decided]] = True
        gap, distance = gaps.gap_and_distance(terms, dw.to_float(sub_ray.a), np.take(spheres.r, ks))
        hits.append((rows[hit], ks[hit], t[0][hit], t[1][hit], rel[hit], gap[hit], distance[hit]))
    best.fold_in_sphere_order(hits)
    undecided = best.undecided & valid_ray
    best_index = np.where(valid_ray, best.index, -1).astype(np.int32)

    hit = best_index >= 0
    t32 = np.full(n, np.inf, dtype=np.float32)
    t64 = np.full(n, np.inf)
    if hit.any():
        t_hit = (best.t[0][hit], best.t[1][hit])
        t32[hit], sure32 = _certified_round(t_hit, best.rel[hit], np.float32)
        t64[hit], sure64 = _certified_round(t_hit, best.rel[hit], np.float64)
        undecided[np.flatnonzero(hit)[~(sure32 & sure64)]] = True

    # The judge's geometry at each certified answer, from the root pass (the fallback's answers: on demand).
    known = hit & ~undecided
    gap, distance = np.where(known, best.gap, np.nan), np.where(known, best.distance, np.nan)
    rows = np.flatnonzero(undecided)
    for i in rows:
        index, root = fallback(i, o[i], d[i])
        best_index[i] = index
        t32[i] = root.round(np.float32) if root is not None else np.inf
        t64[i] = root.round(np.float64) if root is not None else np.inf
    return best_index, t32, t64, len(rows), known, gap, distance
