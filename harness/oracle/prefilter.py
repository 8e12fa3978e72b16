"""Float64 prefilter in front of the oracle's double-word root pass: the
ray-sphere pairs whose outcome is certain without it.

:func:`harness.oracle.exact.exact_intersect` solves ray-sphere pairs (those
that its culling, :mod:`harness.oracle.culling`, leaves) in double-word
arithmetic. For most of them the answer is a plain miss that float64 already
proves; :func:`candidate_rays` returns, for one sphere, the rays that still
need the root pass (:func:`candidates`: for flat arrays of pairs). A pair is
skipped only when the double-word pass would certainly have come to the same
conclusion ("no root of this sphere in ``[tmin, tmax]``, decided"), so every
result of the oracle (index, rounded roots, and ``fallback_rays``) stays
bit-identical. The silhouette gap and centre distance are not decided here;
:mod:`harness.oracle.gaps` reuses the float64 terms of :func:`pair_terms`
for the pairs that float64 gets within a few ulps (:mod:`harness.oracle.far_miss`),
the others take them from double-word.

Notation: capitals are exact values of the inputs (float32 or float64 taken
as exact), lower case their float64 evaluations, ``u = 2^-53``,
``gamma_n = n u / (1 - n u)``; ``F = O - C``, ``A = D.D``, ``B = F.D``,
``X = F x D``, ``FF = F.F``, ``DISC = A R^2 - |X|^2``, ``c' = FF - R^2``.

**Why float64 is safe here (the tame window).** The derivations use the
standard model ``fl(x op y) = (x op y)(1 + delta)``, ``|delta| <= u`` (Higham,
*Accuracy and Stability of Numerical Algorithms*, 2nd ed., eq. (2.4)), which
holds only without overflow and underflow. A ray or sphere is *tame* when each
of its components is 0 or has magnitude in ``[2^-160, 2^160]`` (every finite
float32 is: float32 spans ``[2^-149, 2^128]``). For tame inputs every nonzero
``f_i`` lies in ``[2^-212, 2^161]`` (a nonzero difference of floats of
magnitude ``>= 2^-160`` is a multiple of ``2^-212``), every product
``f_j d_k`` in ``[2^-372, 2^321]``, every cross-product component in
``{0} U [2^-424, 2^323]``, and every square or product of those in
``[2^-848, 2^650]``: no operation below underflows or overflows, neither here
nor in the double-word pass (whose values, low parts included, stay far
above the underflow threshold ``2^-1022``, and whose Dekker splits
``(2^27 + 1) x`` stay below ``2^1023``). Pairs with a non-tame ray or sphere (only
float64 inputs outside that window) are always kept as candidates.

**Certain miss of the line** (Higham Lemma 3.1: products of ``n`` factors
``(1 + delta_i)^(+-1)`` are ``1 + theta_n``, ``|theta_n| <= gamma_n``;
Lemma 3.3: ``gamma_j + gamma_k + gamma_j gamma_k <= gamma_(j+k)``). With
``S_i = |F_j D_k| + |F_k D_j|``:

- ``x_i = fl(fl(f_j d_k) - fl(f_k d_j))`` with ``f = F (1 + delta)``, so
  ``|x_i - X_i| <= gamma_3 S_i`` and ``|x_i| <= (1 + gamma_3) S_i``;
- ``|x_i^2 - X_i^2| = |x_i - X_i| |x_i + X_i| <= gamma_3 (2 + gamma_3) S_i^2
  <= gamma_6 S_i^2``; the square and the two additions of
  ``cross2 = fl(x_0^2 + x_1^2 + x_2^2)`` contribute ``1 + theta_3`` per term,
  hence ``|cross2 - |X|^2| <= (gamma_6 (1 + gamma_3) + gamma_3) sum S_i^2
  <= gamma_9 sum S_i^2``;
- ``a = A (1 + theta_3)``, ``ar2 = fl(a fl(r r)) = A R^2 (1 + theta_5)``;
- ``sum S_i^2 <= 2 sum_(j != k) F_j^2 D_k^2 <= 2 FF A`` (``(x + y)^2 <=
  2 x^2 + 2 y^2``), so both errors are at most ``gamma_9 M`` with
  ``M = A (2 FF + R^2)``; its evaluation ``m = fl(a fl(2 ff + r2))``
  satisfies ``m >= (1 - gamma_12) M`` (``ff = FF (1 + theta_5)``).

The test ``fl(cross2 - ar2) > c_d m`` implies (rounding is monotone) the same
for the exact difference of the two floats, hence ``|X|^2 - A R^2 >
(c_d (1 - gamma_12) - gamma_9) M > 0``: the line certainly misses, ``DISC <
0``. With ``c_d = 2^-47 = 64 u`` (a safety factor of 3.5 over ``2 gamma_9``)
the margin is at least ``50 u M``, while the double-word pass evaluates
``DISC`` with an error and a bound ``err_disc`` both at most ``52 u^2 M``
(from its per-operation bounds, :mod:`harness.oracle.double_word`): it
concludes ``miss_sure`` too, as ``-50 u M + 104 u^2 M < 0``. Multiplying by a power of two is exact here.

**Certainly out of [tmin, tmax]** (the line hits, but both roots lie on one
side of the range). Such a pair is skipped only when, besides, the double-word
pass certainly *decides* it (a hit certified, two separated roots, each
certainly outside the range); otherwise it would have sent the ray to the
rational fallback and ``fallback_rays`` would change. With ``kappa = 2^-20``,
``T = sum |F_i D_i|``, ``H = R / sqrt(A)`` and the root scale
``W = T / A + H`` (both roots lie in ``[-B/A - H, -B/A + H]``, so their
magnitudes are at most ``W``), the float64 tests below prove:

1. ``DISC >= kappa M``: ``fl(ar2 - cross2) > 2 kappa m`` (errors as above);
2. ``|c'| >= kappa (FF + R^2)``: ``|fl(ff - r2)| > 2 kappa fl(ff + r2)``, since
   ``|(ff - r2) - c'| <= gamma_5 (FF + R^2)``;
3. ``sqrt(DISC) >= kappa (T + R sqrt(A))`` (separated roots):
   ``fl(ar2 - cross2) > 4 kappa^2 v`` with ``v = fl((tt + r sqrt(a))^2) >=
   (1 - gamma_12) (T + R sqrt(A))^2``, and ``DISC`` is at least half the
   computed difference by 1.;
4. ``-B/A + H <= tmin - kappa W`` (or ``-B/A - H >= tmax + kappa W``):
   ``tc = fl(-b/a)`` is within ``gamma_8 T / A`` of ``-B/A``, ``h =
   fl(r / sqrt(a))`` within ``gamma_5 H`` of ``H``, so ``t_hi = fl(tc + h)``
   is within ``gamma_9 W`` of ``-B/A + H``; ``w = fl(tt / a + h) >= (1 -
   gamma_9) W``; the test is ``fl(t_hi + 2 kappa w) < tmin``.

Under 1.-3. the double-word pass's own bounds (``exact._sphere_pass``:
``err_b <= 8 u^2 T``, ``err_disc <= 52 u^2 M``, ``err_c <= 32 u^2 (FF +
R^2)``, ``|q| = |b| + sqrt(DISC) >= sqrt(DISC)``, ``err_root <= err_disc /
sqrt(DISC / 2) + 8 u^2 sqrt(DISC)``) give relative root bounds
``rel <= 2 u^2 (114 / kappa + 32) < 2^-77``: both roots are certified, their
enclosures (plus the float64 rounding of their ends, ``u W``) are far narrower
than their separation ``2 sqrt(DISC) / A >= 2 kappa W`` and than their
distance ``kappa W`` from the range, so the pass decides "no root in range".
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

TAME_MIN = 2.0**-160
"""Smallest nonzero input magnitude for which float64 and double-word evaluation cannot underflow."""
TAME_MAX = 2.0**160
"""Largest input magnitude for which neither can overflow (degree 4 stays below 2^650)."""

DISTANCE_FACTOR = 2.0**-47
"""``c_d``: a line certainly misses when ``|f x d|^2 - a r^2 > c_d a (2 |f|^2 + r^2)`` (64 u >= 3.5 * 2 gamma_9)."""
KAPPA = 2.0**-20
"""Relative margin that every out-of-range skip demands (docstring, 1.-4.)."""


def tame(rows: np.ndarray) -> np.ndarray:
    """(N, K) float64 -> (N,) bool: every component 0 or of magnitude in [TAME_MIN, TAME_MAX] (NaN is not)."""
    out = np.ones(len(rows), dtype=bool)
    for column in np.asarray(rows).T:  # column by column: several times faster than a reduction over axis 1
        magnitude = np.abs(column)
        out &= (magnitude == 0) | ((magnitude >= TAME_MIN) & (magnitude <= TAME_MAX))
    return out


def direction_norm2(d_cols: np.ndarray) -> np.ndarray:
    """``a = fl(d.d)`` of (3, N) directions, float64, summed in the order the derivation assumes."""
    return (d_cols[0] * d_cols[0] + d_cols[1] * d_cols[1]) + d_cols[2] * d_cols[2]


class PairTerms(NamedTuple):
    """The float64 terms of one sphere and many rays (:func:`pair_terms`), notation of the module docstring; the
    far-miss gaps of :mod:`harness.oracle.far_miss` reuse ``cross2`` and ``ff``."""

    f: list
    """``fl(o_i - c_i)`` per axis."""
    cross2: np.ndarray
    """``fl(|f x d|^2)``."""
    ff: np.ndarray
    """``fl(|f|^2)``."""
    r2: float | np.ndarray
    """``fl(r r)``: a scalar for one sphere, (N,) for one sphere per ray."""
    ar2: np.ndarray
    """``fl(a fl(r r))``."""
    scale_m: np.ndarray
    """``m = fl(a fl(2 ff + r2))``."""


def pair_terms(o_cols, d_cols, a, center, radius) -> PairTerms:
    """:class:`PairTerms` of (3, N) float64 origins and directions (``a``: :func:`direction_norm2`) against one
    sphere (float64 ``center``, ``radius``) or one sphere per ray (``center``: three (N,) arrays, ``radius``
    (N,)): elementwise, the same bits either way. Non-tame inputs may overflow here (silently): the tests that use
    these terms leave such pairs out."""
    with np.errstate(all="ignore"):
        f = [o_cols[i] - center[i] for i in range(3)]
        cross2 = _cross_norm2(f, d_cols)
        ff = (f[0] * f[0] + f[1] * f[1]) + f[2] * f[2]
        r2 = radius * radius
        return PairTerms(f, cross2, ff, r2, a * r2, a * (2.0 * ff + r2))


def candidate_rays(o_cols, d_cols, a, ray_tame, center, radius, tmin: float, tmax: float,
                   sphere_tame: bool) -> np.ndarray:
    """Indices of the rays whose pair with this sphere still needs the double-word root pass.

    ``o_cols``, ``d_cols``: (3, N) float64 origins and directions of valid rays;
    ``a``: :func:`direction_norm2` of ``d_cols``; ``ray_tame``: (N,) :func:`tame`
    of origins and directions; ``center``, ``radius``: float64 (a valid
    sphere); ``sphere_tame``: :func:`tame` of centre and radius.
    """
    if not sphere_tame:
        return np.arange(o_cols.shape[1])
    return candidates(pair_terms(o_cols, d_cols, a, center, radius), d_cols, a, ray_tame, radius, tmin, tmax)


def candidates(terms: PairTerms, d_cols, a, ray_tame, radius, tmin: float, tmax: float) -> np.ndarray:
    """:func:`candidate_rays` for a tame sphere whose :func:`pair_terms` are known: the distance test on every ray,
    the range test on the rest. With one sphere per ray (``radius`` (N,), :func:`pair_terms` likewise), the
    candidate pairs: ``ray_tame`` then says whether ray and sphere are both tame."""
    with np.errstate(all="ignore"):  # only non-tame rays can overflow, and they are kept
        line_misses = (terms.cross2 - terms.ar2 > DISTANCE_FACTOR * terms.scale_m) & ray_tame
        rest = np.flatnonzero(~line_misses)
        if rest.size == 0:
            return rest
        out_of_range = _certainly_out_of_range([fi[rest] for fi in terms.f], d_cols[:, rest], a[rest],
                                               terms.ff[rest], terms.cross2[rest], terms.ar2[rest],
                                               terms.scale_m[rest], _at(radius, rest), _at(terms.r2, rest), tmin,
                                               tmax)
    return rest[~(out_of_range & ray_tame[rest])]


def _at(value, rows):
    """A per-pair array restricted to ``rows``; a scalar (one sphere for every ray) as it is."""
    return value[rows] if np.ndim(value) else value


def _cross_norm2(f, d_cols):
    """``fl(|f x d|^2)``, components ``f_j d_k - f_k d_j`` squared and summed left to right."""
    x0 = f[1] * d_cols[2] - f[2] * d_cols[1]
    x1 = f[2] * d_cols[0] - f[0] * d_cols[2]
    x2 = f[0] * d_cols[1] - f[1] * d_cols[0]
    return (x0 * x0 + x1 * x1) + x2 * x2


def _certainly_out_of_range(f, d_cols, a, ff, cross2, ar2, scale_m, radius, r2, tmin, tmax):
    """Tests 1.-4. of the module docstring for pairs whose line may hit: (K,) bool."""
    products = [f[i] * d_cols[i] for i in range(3)]
    b = (products[0] + products[1]) + products[2]
    tt = (np.abs(products[0]) + np.abs(products[1])) + np.abs(products[2])
    sqrt_a = np.sqrt(a)
    h = radius / sqrt_a
    tc = -b / a
    w = tt / a + h
    disc = ar2 - cross2
    hit_by_margin = disc > 2 * KAPPA * scale_m
    origin_off_surface = np.abs(ff - r2) > 2 * KAPPA * (ff + r2)
    spread = tt + radius * sqrt_a
    separated = disc > 4 * KAPPA**2 * (spread * spread)
    before = (tc + h) + 2 * KAPPA * w < tmin
    after = (tc - h) - 2 * KAPPA * w > tmax
    return hit_by_margin & origin_off_surface & separated & (before | after)
