"""The oracle's exact fallback (harness/oracle/rational.py) on its own, fast: a root ``P + s sqrt(D)`` enclosed,
compared, signed against a rational and rounded exactly (against mpmath at 2000 bits and against roots with a
perfect-square D, whose value is rational), IEEE rounding to float32 and float64 at ties and at overflow, and the
smallest root in range of one sphere and of many (ties to the earlier sphere, invalid spheres and ranges).

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest

from harness.oracle import rational
from harness.oracle.rational import Root
from tests.conftest import SEED

F = Fraction


def mp_value(root: Root):
    mpmath.mp.prec = 2000
    p = mpmath.mpf(root.p.numerator) / root.p.denominator
    d = mpmath.mpf(root.d.numerator) / root.d.denominator
    return p + root.s * mpmath.sqrt(d)


def random_roots(rng, n: int) -> list[Root]:
    """Roots with random rational P and D (non-square D: irrational values), both signs of s."""
    out = []
    for _ in range(n):
        p = F(int(rng.integers(-10**6, 10**6)), int(rng.integers(1, 10**4)))
        d = F(int(rng.integers(1, 10**8)), int(rng.integers(1, 10**4)))
        out.append(Root(p, int(rng.choice([-1, 1])), d))
    return out


def test_interval_encloses_the_value_within_two_to_the_minus_bits():
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 61])
    for root in random_roots(rng, 40):
        value = mp_value(root)
        for bits in (1, 64, 300):
            lo, hi = root.interval(bits)
            assert lo <= hi and hi - lo <= F(1, 2**bits), (root, bits)
            assert mpmath.mpf(lo.numerator) / lo.denominator <= value <= mpmath.mpf(hi.numerator) / hi.denominator
    assert Root(F(1, 3), 1, F(9, 4)).interval(64) == (F(11, 6), F(11, 6)), "a square D: the exact value"
    assert Root(F(1, 3), -1, F(9, 4)).interval(64) == (F(-7, 6), F(-7, 6))
    assert Root(F(5), 0, F(7)).interval(8) == Root(F(5), 1, F(0)).interval(8) == (F(5), F(5))
    lo, hi = Root(F(0), -1, F(2)).interval(10)
    assert (lo, hi) == (F(-1449, 1024), F(-1448, 1024)), "-sqrt(2) between -1449/1024 and -1448/1024"


def test_sign_minus_is_exact():
    """Against mpmath on random roots and points near them, and exactly 0 at the value itself."""
    rng = np.random.default_rng([SEED, 62])
    for root in random_roots(rng, 60):
        value = mp_value(root)
        lo, hi = root.interval(80)
        for x in (lo, hi, root.p, root.p + 1, root.p - 1, F(0)):
            want = int(mpmath.sign(value - mpmath.mpf(x.numerator) / x.denominator))
            assert root.sign_minus(x) == want, (root, x)
    for s, x, want in ((1, F(3), 0), (1, F(5, 2), 1), (1, F(7, 2), -1), (-1, F(-1), 0), (-1, F(-3, 2), 1),
                       (-1, F(-1, 2), -1), (0, F(1), 0), (0, F(2), -1), (0, F(0), 1)):
        assert Root(F(1), s, F(4)).sign_minus(x) == want, (s, x)  # 1 + s 2 against x
    assert Root(F(2), 1, F(0)).sign_minus(F(2)) == Root(F(2), -1, F(0)).sign_minus(F(2)) == 0
    assert Root(F(2), 1, F(0)).sign_minus(F(3)) == -1 and Root(F(2), -1, F(0)).sign_minus(F(1)) == 1


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_round_is_correct(dtype):
    """Irrational values: mpmath's value at 2000 bits rounded once; rational ones (square D): exact ties."""
    rng = np.random.default_rng([SEED, 63])
    for root in random_roots(rng, 40):
        value = mp_value(root)
        want = float(value) if dtype == np.float64 else float(_f32_nearest(value))
        assert root.round(dtype) == want, (root, dtype)
    one_ulp = F(1, 2**52) if dtype == np.float64 else F(1, 2**23)
    # 1 + s sqrt(D) with sqrt(D) a half-ulp tie: to even (1); three half-ulps: to even (1 + 2 ulp)
    assert Root(F(1), 1, (one_ulp / 2) ** 2).round(dtype) == 1.0
    assert Root(F(1), 1, (3 * one_ulp / 2) ** 2).round(dtype) == 1.0 + 2 * float(one_ulp)
    assert Root(F(1), -1, (one_ulp / 4) ** 2).round(dtype) == 1.0


def _f32_nearest(value):
    """mpmath value -> nearest float32, ties to even (the value is irrational here: no tie)."""
    c = np.float32(float(value))
    options = [np.nextafter(c, np.float32(-np.inf)), c, np.nextafter(c, np.float32(np.inf))]
    return min(options, key=lambda v: abs(mpmath.mpf(float(v)) - value))


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")  # just below the edge: float64 -> float32 is inf
def test_round_fraction_ties_and_overflow():
    """Ties to even in float32 and float64; from the largest finite float plus half its ulp on, infinity with
    the sign; just below it, the largest finite float."""
    r = rational._round_fraction
    assert r(F(1) + F(1, 2**24), np.float32) == 1.0
    assert r(F(1) + F(3, 2**24), np.float32) == 1.0 + 2.0**-22
    assert r(F(1) + F(1, 2**24) + F(1, 2**60), np.float32) == 1.0 + 2.0**-23
    assert r(F(1) + F(1, 2**53), np.float64) == 1.0 and r(F(1) + F(3, 2**53), np.float64) == 1.0 + 2.0**-51
    assert r(F(-3, 7), np.float32) == float(np.float32(-3 / 7)) and r(F(1, 3), np.float64) == 1 / 3
    f32_max, f64_max = float(np.finfo(np.float32).max), float(np.finfo(np.float64).max)
    edge = F(2**128 - 2**103)
    assert r(edge, np.float32) == math.inf and r(-edge, np.float32) == -math.inf
    assert r(edge - F(1, 2**60), np.float32) == f32_max and r(-edge + 1, np.float32) == -f32_max
    edge = F(2**1024 - 2**970)
    assert r(edge - F(1, 2**60), np.float64) == f64_max and r(-edge + 1, np.float64) == -f64_max


def test_round_fraction_overflows_float64_to_infinity():
    """Past the largest float64 plus half its ulp, infinity, as the docstring promises (it raised OverflowError:
    math.copysign(math.inf, x) converted the Fraction to float first)."""
    edge = F(2**1024 - 2**970)
    assert rational._round_fraction(edge, np.float64) == math.inf
    assert rational._round_fraction(-edge, np.float64) == -math.inf


def test_compare_orders_roots_exactly():
    rng = np.random.default_rng([SEED, 64])
    roots = random_roots(rng, 24)
    for x, y in zip(roots, roots[1:]):
        want = int(mpmath.sign(mp_value(x) - mp_value(y)))
        assert rational.compare(x, y) == want and rational.compare(y, x) == -want, (x, y)
    sqrt2 = Root(F(0), 1, F(2))
    assert rational.compare(sqrt2, Root(F(0), 1, F(2))) == 0
    assert rational.compare(Root(F(3), 0, F(0)), Root(F(1), 1, F(4))) == 0, "3 and 1 + sqrt(4): equal, both rational"
    close = Root(F(1, 2**200), 1, F(2))  # sqrt(2) + 2^-200: apart only past 128 bits
    assert rational.compare(sqrt2, close) == -1 and rational.compare(close, sqrt2) == 1
    beyond = Root(F(1, 2**5000), 1, F(2))  # apart only past MAX_BITS: taken as equal
    assert rational.compare(sqrt2, beyond) == 0


def test_near_root_is_the_smallest_root_in_range():
    """Ray (0, 0, 5) towards -z against the unit sphere at 0: roots 4 and 6, both ends inclusive."""
    o, d, c = (0.0, 0.0, 5.0), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)
    assert rational.near_root(o, d, c, 1.0, F(0), F(10)) == Root(F(5), -1, F(1))
    assert rational.near_root(o, d, c, 1.0, F(4), F(4)) == Root(F(5), -1, F(1)), "at tmin = tmax"
    assert rational.near_root(o, d, c, 1.0, F(9, 2), F(6)) == Root(F(5), 1, F(1)), "past the near root"
    assert rational.near_root(o, d, c, 1.0, F(9, 2), F(11, 2)) is None, "between the roots"
    assert rational.near_root(o, d, c, 1.0, F(0), F(39, 10)) is None, "before the near root"
    assert rational.near_root(o, d, c, 1.0, F(61, 10), F(10)) is None, "past the far root"
    assert rational.near_root(o, (0.0, 0.0, 0.0), c, 1.0, F(0), F(10)) is None, "no direction"
    assert rational.near_root((1.5, 0.0, 5.0), d, c, 1.0, F(0), F(10)) is None, "a miss"
    assert rational.near_root((1.0, 0.0, 5.0), (0.0, 0.0, -2.0), c, 1.0, F(0), F(10)) == Root(F(5, 2), -1, F(0))
    root = rational.near_root((0.5, 0.25, 3.0), (0.1, -0.2, -1.0), (0.25, 0.0, 0.5), 0.75, F(0), F(10**6))
    f = [F(0.5) - F(0.25), F(0.25), F(3.0) - F(0.5)]
    dd = [F(0.1), F(-0.2), F(-1.0)]
    a, b = sum(x * x for x in dd), sum(x * y for x, y in zip(f, dd))
    disc = b * b - a * (sum(x * x for x in f) - F(0.75) ** 2)
    assert root == Root(-b / a, -1, disc / (a * a)), "the exact P and D of the float inputs"


def test_closest_hit_over_spheres():
    o, d = (0.0, 0.0, 5.0), (0.0, 0.0, -1.0)
    centers, radii = [(0.0, 0.0, 0.0), (0.0, 0.0, 2.0), (0.0, 0.0, 2.0), (0.0, 0.0, 3.5)], [1.0, 0.5, 0.5, 0.125]
    valid = [True, True, True, True]
    assert rational.closest_hit(o, d, centers, radii, 0.0, math.inf, valid) == (3, Root(F(3, 2), -1, F(1, 64)))
    assert rational.closest_hit(o, d, centers, radii, 2.0, math.inf, valid) == (1, Root(F(3), -1, F(1, 4))), \
        "two equal spheres: the earlier wins"
    assert rational.closest_hit(o, d, centers, radii, 2.0, math.inf, [True, False, True, True])[0] == 2
    assert rational.closest_hit(o, d, centers, radii, 0.0, 1.3, valid) == (-1, None), "every root past tmax"
    assert rational.closest_hit(o, d, centers, radii, 0.0, 1.4, valid)[0] == 3
    assert rational.closest_hit(o, d, centers, radii, -math.inf, -7.0, valid) == (-1, None)
    behind = rational.closest_hit((0.0, 0.0, 5.0), (0.0, 0.0, 1.0), centers, radii, -math.inf, math.inf, valid)
    assert behind == (0, Root(F(-5), -1, F(1))), "tmin -inf: the smallest root, behind the origin"
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match=f"^tmin must be finite or -inf, got {bad}$"):
            rational.closest_hit(o, d, centers, radii, bad, math.inf, valid)
