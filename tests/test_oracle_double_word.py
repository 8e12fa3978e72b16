"""The oracle's double-word arithmetic (harness/oracle/double_word.py) against exact rational arithmetic: the
error-free transformations (TwoSum, Fast2Sum, Dekker's split and TwoProd) are exact, every result is normalized
(``hi == fl(hi + lo)``), and each operation stays within the relative bound that harness/oracle/exact.py carries
for it (Joldes, Muller, Popescu 2017); numpy scalars take the same operations as arrays, to the bit.

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

from fractions import Fraction

import mpmath
import numpy as np
import pytest

from harness.oracle import double_word as dw
from tests.conftest import SEED

N = 400


def floats(rng, n: int = N, spread: int = 60) -> np.ndarray:
    """Signed float64 with full random significands, exponents in [-spread, spread]."""
    return rng.uniform(-1, 1, n) * np.exp2(rng.integers(-spread, spread, n).astype(np.float64))


def double_words(rng, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """Normalized double-words hi + lo with lo a random fraction of ulp(hi) / 2 (lo = 0 for a tenth)."""
    hi = floats(rng, n)
    lo = rng.uniform(-0.5, 0.5, n) * np.spacing(np.abs(hi))
    lo[::10] = 0.0
    return dw.fast_two_sum(hi, lo)


def exact(x) -> list[Fraction]:
    """hi + lo of each double-word, exactly."""
    return [Fraction(float(h)) + Fraction(float(lo)) for h, lo in zip(np.atleast_1d(x[0]), np.atleast_1d(x[1]))]


def mp_fraction(v) -> Fraction:
    """An mpmath number as the exact fraction it is."""
    man, exp = v.man_exp
    return Fraction(man) * Fraction(2) ** exp


def assert_normalized(x, what: str) -> None:
    hi, lo = np.atleast_1d(x[0]), np.atleast_1d(x[1])
    bad = np.flatnonzero(hi + lo != hi)
    assert not bad.size, f"seed={SEED} {what}: not normalized at {bad[:5]}: {hi[bad[:5]]!r} + {lo[bad[:5]]!r}"


def assert_within(got, want: list[Fraction], bound: float, what: str) -> None:
    """|got - want| <= bound * u^2 * |want| for every element."""
    errors = [abs(g - w) / abs(w) if w else abs(g) for g, w in zip(exact(got), want)]
    worst = int(np.argmax([float(e) for e in errors]))
    assert errors[worst] <= Fraction(bound) * Fraction(dw.U2), (
        f"seed={SEED} {what}: relative error {float(errors[worst]):.3g} at {worst}, bound {bound} u^2")


def scalars_agree(op, *args) -> None:
    """The scalar branch (numpy float64 scalars in, as the per-sphere pass gives) gives each array result's bits."""
    whole = op(*args)
    for i in range(0, N, 37):
        one = op(*(tuple(np.float64(part[i]) for part in a) if isinstance(a, tuple) else np.float64(a[i])
                   for a in args))
        assert [float(one[0]), float(one[1])] == [float(whole[0][i]), float(whole[1][i])], (op.__name__, i, SEED)


def test_error_free_transformations_are_exact():
    """TwoSum (any order), Fast2Sum (|a| >= |b|), split (two halves of at most 26 bits) and TwoProd: s + e is
    a + b (a * b) exactly, and s is the float64 sum (product); scalars alike."""
    rng = np.random.default_rng([SEED, 51])
    a, b = floats(rng), floats(rng)
    big, small = np.where(np.abs(a) >= np.abs(b), a, b), np.where(np.abs(a) >= np.abs(b), b, a)
    for op, x, y, want in ((dw.two_sum, a, b, [Fraction(p) + Fraction(q) for p, q in zip(a, b)]),
                           (dw.fast_two_sum, big, small, [Fraction(p) + Fraction(q) for p, q in zip(big, small)]),
                           (dw.two_prod, a, b, [Fraction(p) * Fraction(q) for p, q in zip(a, b)])):
        s, e = op(x, y)
        assert exact((s, e)) == want, (op.__name__, SEED)
        assert np.array_equal(s, x * y if op is dw.two_prod else x + y), op.__name__
        assert_normalized((s, e), op.__name__)
        scalars_agree(op, x, y)
    hi, lo = dw.split(a)
    assert np.array_equal(hi + lo, a) and np.array_equal(dw.split(np.float64(a[7]))[0], hi[7])
    for half in (hi, lo):  # at most 26 significant bits: exact when scaled to an integer below 2^26
        m, _ = np.frexp(half)
        assert (np.abs(np.ldexp(m, 26) % 1) == 0).all(), SEED
    parts = dw.split(a), dw.split(b)
    assert [x.tobytes() for x in dw.two_prod(a, b, *parts)] == [x.tobytes() for x in dw.two_prod(a, b)]


@pytest.mark.parametrize("name", ["add", "sub", "mul", "mul_fp", "square", "div", "sqrt"])
def test_operations_are_within_their_bounds(name):
    """Each operation against its exact value (the square root against mpmath at 400 bits), within the bound
    the oracle's error analysis takes for it; the result normalized; scalars to the bit of arrays."""
    rng = np.random.default_rng([SEED, 52, len(name)])
    x, y = double_words(rng), double_words(rng)
    b = floats(rng)
    if name == "add":
        got, want, bound = dw.add(x, y), [p + q for p, q in zip(exact(x), exact(y))], dw.ERR_ADD
        scalars_agree(dw.add, x, y)
    elif name == "sub":
        got, want, bound = dw.sub(x, y), [p - q for p, q in zip(exact(x), exact(y))], dw.ERR_ADD
        scalars_agree(dw.sub, x, y)
    elif name == "mul":
        got, want, bound = dw.mul(x, y), [p * q for p, q in zip(exact(x), exact(y))], dw.ERR_MUL
        scalars_agree(dw.mul, x, y)
        assert all(np.array_equal(g, h) for g, h in zip(got, dw.mul(x, y, dw.split(x[0]), dw.split(y[0]))))
    elif name == "mul_fp":
        got, want, bound = dw.mul_fp(x, b), [p * Fraction(q) for p, q in zip(exact(x), b)], dw.ERR_MUL_FP
        scalars_agree(dw.mul_fp, x, b)
        assert all(np.array_equal(g, h) for g, h in zip(got, dw.mul_fp(x, b, dw.split(x[0]), dw.split(b))))
    elif name == "square":
        got, want, bound = dw.square(x), [p * p for p in exact(x)], dw.ERR_MUL
        assert all(np.array_equal(g, h) for g, h in zip(got, dw.mul(x, x)))
        assert all(np.array_equal(g, h) for g, h in zip(got, dw.square(x, dw.split(x[0]))))
    elif name == "div":
        got, want, bound = dw.div(x, y), [p / q for p, q in zip(exact(x), exact(y))], dw.ERR_DIV
        scalars_agree(dw.div, x, y)
    else:
        x = dw.fast_two_sum(np.abs(x[0]), np.where(x[0] < 0, -x[1], x[1]))
        mpmath.mp.prec = 400
        got = dw.sqrt(x)
        want = [mp_fraction(mpmath.sqrt(mpmath.mpf(float(h)) + mpmath.mpf(float(lo)))) for h, lo in zip(*x)]
        bound = dw.ERR_SQRT
        scalars_agree(dw.sqrt, x)
    assert_normalized(got, name)
    assert_within(got, want, bound, name)


def test_sqrt_of_zero_and_to_float_rounding():
    """sqrt(0) is exactly (0, 0), and its Newton step's 0 / 0 raises no floating-point error even where the
    caller raises on every one; to_float is hi + lo rounded once; from_float gives float64 (a, 0) whatever the
    input's type (a float32 hi would break every bound)."""
    with np.errstate(all="raise"):
        assert [v.tolist() for v in dw.sqrt((np.zeros(2), np.zeros(2)))] == [[0.0, 0.0], [0.0, 0.0]]
        assert [float(v) for v in dw.sqrt((np.float64(0.0), np.float64(0.0)))] == [0.0, 0.0]
    rng = np.random.default_rng([SEED, 53])
    x = double_words(rng)
    assert np.array_equal(dw.to_float(x), x[0])
    assert dw.to_float((np.array([1.0]), np.array([2.0**-53])))[0] == 1.0  # a tie: to even
    assert dw.to_float((np.array([1.0]), np.array([2.0**-52])))[0] == 1.0 + 2.0**-52
    hi, lo = dw.from_float(np.array([1.5, -2.0], dtype=np.float32))
    assert hi.dtype == lo.dtype == np.float64 and hi.tolist() == [1.5, -2.0] and lo.tolist() == [0.0, 0.0]
    assert dw.neg((hi, lo + 1))[0].tolist() == [-1.5, 2.0] and dw.neg((hi, lo + 1))[1].tolist() == [-1.0, -1.0]
