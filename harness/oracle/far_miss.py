"""Float64 silhouette gap and centre distance for the ray-sphere pairs that are
*far misses*: where float64 provably gets the gap to within ``GAP_BOUND_U``
units ``u`` of itself.

The oracle reports, for the ray-sphere pairs asked
(:func:`harness.oracle.gaps.pair_geometry`), the silhouette gap ``G = L - R``
(``L`` the distance of the centre from the ray's line) and the centre distance
``Delta = |O - C|``: the ambiguity band of :mod:`harness.compare.classify`
compares them with ``w = 8 eps (|O - C| + |O|)``. In double-word arithmetic
they cost the most, yet for most pairs the line passes far from the sphere and
float64 is accurate enough: this module proves, per pair, that the
float64 gap has a relative error of at most ``K u`` (``K = GAP_BOUND_U``), so
fewer than ``K`` float64 ulps (``ulp(G) > u |G|``), and the float64 centre
distance at most ``3.51 u``. The other pairs keep the double-word values.

Notation as in :mod:`harness.oracle.prefilter` (capitals exact, lower case
float64 evaluations, ``u = 2^-53``, ``gamma_n = n u / (1 - n u)``, Higham,
*Accuracy and Stability of Numerical Algorithms*, 2nd ed., the standard model
(2.4), Lemmas 3.1 and 3.3), with ``F = O - C``, ``A = D.D``, ``X = F x D``,
``S_i = |F_j D_k| + |F_k D_j|``, ``L = |X| / sqrt(A)``, ``Delta = |F|``,
``G = L - R``. The float64 values are the prefilter's ``f_i = fl(O_i - C_i)``,
``x_i = fl(fl(f_j D_k) - fl(f_k D_j))``, ``cross2 = fl(fl(x_0^2 + x_1^2) +
x_2^2)``, ``a = fl(fl(D_0^2 + D_1^2) + D_2^2)``, ``ff = fl(fl(f_0^2 + f_1^2) +
f_2^2)``, and here ``q = fl(cross2 / a)``, ``s = fl(sqrt(q))``, ``g = fl(s -
R)``, ``cd = fl(sqrt(ff))``. Only pairs of tame rays and spheres qualify (the
prefilter's window: no operation there under- or overflows) with ``q >=
Q_MIN`` (the quotient, the one new operation that could underflow, is normal;
then so is everything after it).

**1. The cross product as a vector.** ``x_i - X_i = (F_j D_k e_1 - F_k D_j
e_2)(1 + tau) + X_i tau`` with ``|e_1|, |e_2| <= gamma_2`` (the rounding of
``f`` and of the product) and ``|tau| <= u`` (the subtraction), so by the
triangle inequality in R^3 ``|x - X| <= gamma_2 (1 + u) |S| + u |X|``, and
``|S|^2 = sum S_i^2 <= 2 sum_(j != k) F_j^2 D_k^2 <= 2 Delta^2 A``. With
``l = |x| / sqrt(A)``: ``|l - L| <= sqrt(2) gamma_2 (1 + u) Delta + u L``.
This term, the rounding of ``f`` and of the products before the cross
product's cancellation, is why a far miss must bound ``Delta / G`` (the sine
of the angle between ``F`` and ``D``), not only ``L / R``: a ray aimed at a
distant sphere and missing it by a few radii has ``Delta / G`` large and a
float64 gap with as many ulps of error.

**2. The line distance.** ``cross2`` and ``a`` are sums of non-negative terms
each carrying at most three rounding factors, so ``cross2 = |x|^2 (1 +
theta_3)``, ``a = A (1 + theta_3')``; ``q = l^2 (1 + theta_7)`` (Lemma 3.1),
and ``s = l (1 + eta)`` with ``|eta| <= u + (1 + u) gamma_7 / (2 - gamma_7)
<= 4.5 u (1 + 2^-40)`` (``|sqrt(1 + t) - 1| <= |t| / (2 - |t|)``).

**3. The gap.** ``g - G = (s - L)(1 + delta) + G delta`` and ``s - L = (l -
L)(1 + eta) + L eta``, hence::

    |g - G| <= u (2.83 Delta + 5.51 L + G)                          (*)

(``2 sqrt(2) (1 + 2^-40) < 2.83``, ``5.5 (1 + 2^-40) < 5.51``), and by the
same steps ``|s - L| <= u (2.83 Delta + 5.51 L)``.

**4. The centre distance.** ``ff = FF (1 + theta_5)`` (each ``f_i^2`` carries
three factors, the sum two more), so ``|cd - Delta| <= (u + (1 + u) gamma_5 /
(2 - gamma_5)) Delta <= 3.51 u Delta``: always accurate, but it is taken from
float64 only for far misses (elsewhere the double-word value stays, as before).

**5. The test.** A pair is a far miss when ``fl(fl(6 s) + fl(3 cd)) <= fl((K
- 2) g)`` (and ``q >= Q_MIN``). Rounding is monotone, so the test implies
``(6 s + 3 cd)(1 - u)^2 <= (K - 2) g (1 + u)``, i.e. ``6 s + 3 cd <= (K - 2) g
(1 + 4 u)``. By 3. and 4., ``L <= (s + 2.83 u Delta) / (1 - 5.51 u)`` and
``Delta <= cd / (1 - 3.51 u)``, so ``2.83 Delta + 5.51 L <= 6 s + 3 cd``; with
(*) the error ``E = |g - G|`` satisfies ``E <= u ((K - 2)(1 + 4 u)(G + E) +
G)``, which gives ``E <= u G (K - 1 + 4 K u) / (1 - K u) <= K u G`` for ``K <=
2^25``. And ``G > 0``: the test forces ``g >= 0``, ``g = 0`` would force ``s =
cd = 0`` and then ``g = -R``; so ``G >= g / (1 + K u) > 0`` -- the line misses.
The test also gives, to within a few ``u``, ``L >= R (K - 2) / (K - 8)``
(``1.25 R`` for ``K = 32``) and ``Delta <= G (K - 2) / 3`` (``10 G``); so
``Delta - R >= Delta / 5``, and the float64 ``cd - R``, which the band also
uses, is within ``18 u`` of ``Delta - R``, relatively.

The pairs that are not far misses (near silhouettes, and rays aimed almost at
a distant sphere, ``Delta > 10 G``) keep the double-word gap, whose error is a
few ulps of the gap.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

GAP_BOUND_U = 32.0
"""``K``: a far miss's float64 gap is within ``K u |G|`` of the exact gap (fewer than K ulps). The test can hold
only for ``K > 9.3`` (``2.83 + 5.51 + 1``, at ``Delta = L``, ``G -> L``); 32 takes the float64 gap for 89 % of the
pairs of ``many_spheres``, 16 for 44 %."""
CENTRE_DISTANCE_BOUND_U = 3.51
"""The float64 centre distance is within ``3.51 u`` of the exact one, relatively (docstring, 4.)."""
Q_MIN = 2.0**-1021
"""Smallest ``fl(cross2 / a)`` accepted: the quotient is then normal, and the standard model holds for it."""


class FarMiss(NamedTuple):
    """One sphere against many rays."""

    far: np.ndarray
    """(N,) bool: the pair is a certified far miss (docstring, 5.)."""
    gap: np.ndarray
    """(N,) float64 ``g``, world units; trustworthy only where ``far``."""
    centre_distance: np.ndarray
    """(N,) float64 ``cd``, world units; taken only where ``far``."""


def far_misses(cross2, a, ff, radius, pair_tame) -> FarMiss:
    """The far-miss test and the float64 gap and centre distance of one sphere (float64 ``radius``) and many rays.

    ``cross2``, ``a``, ``ff``: the prefilter's float64 ``|f x d|^2``, ``d.d`` and ``|f|^2``
    (:func:`harness.oracle.prefilter.pair_terms`), summed in the order the derivation assumes; ``pair_tame``: (N,)
    bool, ray and sphere both in the tame window (elsewhere the standard model may not hold: never far).
    """
    with np.errstate(all="ignore"):  # only pairs outside the tame window can under- or overflow, and they are not far
        q = cross2 / a
        line_distance = np.sqrt(q)
        gap = line_distance - radius
        centre_distance = np.sqrt(ff)
        # The constants are small integers: 6 s, 3 cd and (K - 2) g each round once, as the derivation counts.
        far = (6.0 * line_distance + 3.0 * centre_distance <= (GAP_BOUND_U - 2.0) * gap) & (q >= Q_MIN) & pair_tame
    return FarMiss(far, gap, centre_distance)
