"""Vectorized double-word ("double-double") arithmetic on numpy float64 arrays.

A double-word number is a pair ``(hi, lo)`` of float64 arrays with
``|lo| <= ulp(hi) / 2``, worth ``hi + lo`` exactly: about 106 significant bits.
The algorithms and their relative error bounds, in units of ``u^2`` with
``u = 2^-53``, are from M. Joldes, J.-M. Muller, V. Popescu, "Tight and
rigorous error bounds for basic building blocks of double-word arithmetic",
ACM TOMS 44(2), 2017 (TwoSum and TwoProd are exact; Dekker's splitting gives
TwoProd without an FMA, which numpy lacks). Each operation's bound is kept
here as a constant so that :mod:`harness.oracle.exact` can carry error bounds.
"""

from __future__ import annotations

import numpy as np

U2 = 2.0**-106
"""u^2 for float64: the unit of the error bounds below."""

ERR_ADD = 3.0
"""AccurateDWPlusDW: |error| <= 3 u^2 |x + y| (Joldes et al. 2017, Thm. 3.1)."""
ERR_MUL = 7.0
"""DWTimesDW1 without FMA: <= 7 u^2 |x y| (ibid., section 5; 7 covers the FMA-free variant)."""
ERR_MUL_FP = 2.0
"""DWTimesFP1: <= 1.5 u^2 + 4 u^3 |x y| (ibid., Thm. 4.1)."""
ERR_DIV = 15.0
"""DWDivDW2: <= 15 u^2 |x / y| (ibid., Thm. 6.2)."""
ERR_SQRT = 8.0
"""Newton-corrected square root (QD library's ``sqrt``): a few u^2; 8 is conservative."""

_SPLITTER = 134217729.0  # 2^27 + 1, Dekker's splitting constant


def two_sum(a, b):
    """s + e == a + b exactly (Knuth)."""
    s = a + b
    bb = s - a
    if np.ndim(s) == 0:
        return s, (a - (s - bb)) + (b - bb)
    # The same operations, into fresh temporaries (fewer allocations).
    e = s - bb
    np.subtract(a, e, out=e)
    np.subtract(b, bb, out=bb)
    e += bb
    return s, e


def fast_two_sum(a, b):
    """s + e == a + b exactly, given |a| >= |b| (Dekker)."""
    s = a + b
    if np.ndim(s) == 0:
        return s, b - (s - a)
    e = s - a
    np.subtract(b, e, out=e)
    return s, e


def split(a):
    """Dekker's splitting of a float64 into two 26-bit halves, ``hi + lo == a``. The product
    routines below take it precomputed (``a_parts``) where an operand is reused: same values."""
    c = _SPLITTER * a
    hi = c - (c - a)
    return hi, a - hi


def two_prod(a, b, a_parts=None, b_parts=None):
    """p + e == a * b exactly (Dekker), barring overflow and underflow."""
    p = a * b
    ah, al = split(a) if a_parts is None else a_parts
    bh, bl = split(b) if b_parts is None else b_parts
    if np.ndim(p) == 0:
        return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl
    # ((ah bh - p) + ah bl + al bh) + al bl, left to right, into two temporaries.
    e = ah * bh
    e -= p
    term = ah * bl
    e += term
    np.multiply(al, bh, out=term)
    e += term
    np.multiply(al, bl, out=term)
    e += term
    return p, e


def from_float(a):
    a = np.asarray(a, dtype=np.float64)
    return a, np.zeros_like(a)


def add(x, y):
    """AccurateDWPlusDW."""
    sh, sl = two_sum(x[0], y[0])
    th, tl = two_sum(x[1], y[1])
    vh, vl = fast_two_sum(sh, sl + th)
    return fast_two_sum(vh, tl + vl)


def neg(x):
    return -x[0], -x[1]


def sub(x, y):
    return add(x, neg(y))


def mul(x, y, x_parts=None, y_parts=None):
    """DWTimesDW1; ``x_parts``, ``y_parts``: :func:`split` of ``x[0]``, ``y[0]`` if already known."""
    ch, cl1 = two_prod(x[0], y[0], x_parts, y_parts)
    cl3 = cl1 + (x[0] * y[1] + x[1] * y[0])
    return fast_two_sum(ch, cl3)


def mul_fp(x, b, x_parts=None, b_parts=None):
    """DWTimesFP1: a double-word times a float64 (``x_parts``, ``b_parts`` as in :func:`mul`)."""
    ch, cl1 = two_prod(x[0], b, x_parts, b_parts)
    th, tl1 = fast_two_sum(ch, x[1] * b)
    return fast_two_sum(th, tl1 + cl1)


def square(x, x_parts=None):
    """``mul(x, x)``, splitting ``x[0]`` once."""
    parts = split(x[0]) if x_parts is None else x_parts
    return mul(x, x, parts, parts)


def div(x, y):
    """DWDivDW2."""
    th = x[0] / y[0]
    r = sub(x, mul_fp(y, th))
    tl = r[0] / y[0]
    return fast_two_sum(th, tl)


def sqrt(x):
    """Square root of a non-negative double-word, one Newton correction (QD library)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.sqrt(x[0])
        p, e = two_prod(q, q)
        r = ((x[0] - p) - e + x[1]) * 0.5 / q
    r = np.where(q > 0, r, 0.0)
    return fast_two_sum(q, r)


def to_float(x):
    """Round to the nearest float64: correct, since |lo| <= ulp(hi) / 2."""
    return x[0] + x[1]
