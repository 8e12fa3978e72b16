"""Exact ray-sphere intersection in rational arithmetic: the oracle's fallback.

Every float32 or float64 input is a rational number, so with ``f = o - c``,
``a = d.d``, ``b = f.d``, ``c' = f.f - r^2`` and ``disc = b^2 - a c'`` (all
exact :class:`fractions.Fraction`) the roots are ``t = -b/a -+ sqrt(disc)/a``,
numbers of the form ``P + s sqrt(D)`` with rational ``P, D``. Comparisons
with ``tmin``/``tmax`` are decided exactly by squaring; comparisons between
two such numbers and rounding to float32/float64 by narrowing an enclosing
interval (integer square roots) until the answer is certain.

Slow (pure Python), so :mod:`harness.oracle.exact` uses it only for rays that
its double-word error bounds cannot decide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

MAX_BITS = 4096
"""Interval narrowing gives up here: two roots that agree to 4096 bits are
taken as equal (they can be equal only by an exact coincidence)."""


@dataclass(frozen=True)
class Root:
    """The exact number ``P + s sqrt(D)`` (``D >= 0``, ``s`` in {-1, 0, +1})."""

    p: Fraction
    s: int
    d: Fraction

    def interval(self, bits: int) -> tuple[Fraction, Fraction]:
        """Rationals ``lo <= value <= hi`` with ``hi - lo <= 2^-bits``."""
        if self.s == 0 or self.d == 0:
            return self.p, self.p
        n, m = self.d.numerator, self.d.denominator  # sqrt(n/m) = sqrt(n m) / m
        scale = 1 << bits
        root = math.isqrt(n * m * scale * scale)
        lo = Fraction(root, m * scale)
        hi = lo if root * root == n * m * scale * scale else Fraction(root + 1, m * scale)
        if self.s > 0:
            return self.p + lo, self.p + hi
        return self.p - hi, self.p - lo

    def sign_minus(self, x: Fraction) -> int:
        """Sign of ``value - x``, exactly."""
        y = self.p - x  # value - x = y + s sqrt(D)
        if self.s == 0 or self.d == 0:
            return (y > 0) - (y < 0)
        if self.s > 0:
            if y >= 0:
                return 1 if (y > 0 or self.d > 0) else 0
            diff = self.d - y * y
        else:
            if y <= 0:
                return -1 if (y < 0 or self.d > 0) else 0
            diff = y * y - self.d
        return (diff > 0) - (diff < 0)

    def round(self, dtype) -> float:
        """The value correctly rounded to ``dtype`` (np.float32 or np.float64)."""
        bits = 64
        while True:
            lo, hi = self.interval(bits)
            a, b = _round_fraction(lo, dtype), _round_fraction(hi, dtype)
            if a == b or bits > MAX_BITS:  # past MAX_BITS only an exact tie remains
                return a
            bits *= 2


OVERFLOW = {np.float32: Fraction(2**128 - 2**103), np.float64: Fraction(2**1024 - 2**970)}
"""IEEE round to nearest: a magnitude from here on (the largest finite float plus half its ulp) rounds to inf."""


def _round_fraction(x: Fraction, dtype) -> float:
    """Round a rational to the nearest float of ``dtype``, ties to even; beyond the largest finite float plus
    half an ulp, to infinity, as IEEE rounding (and the double-word path) does."""
    if abs(x) >= OVERFLOW[np.float32 if dtype == np.float32 else np.float64]:
        return math.inf if x > 0 else -math.inf  # not copysign: it converts x to float, which overflows
    nearest64 = float(x)  # int / int true division rounds correctly
    if dtype == np.float64:
        return nearest64
    candidate = np.float32(nearest64)
    best, best_err = candidate, None
    for c in (np.nextafter(candidate, np.float32(-np.inf)), candidate, np.nextafter(candidate, np.float32(np.inf))):
        if not np.isfinite(c):
            continue
        err = abs(Fraction(float(c)) - x)
        if best_err is None or err < best_err or (err == best_err and int(c.view(np.uint32)) % 2 == 0):
            best, best_err = c, err
    return float(best)


def compare(x: Root, y: Root) -> int:
    """Sign of ``x - y``; 0 when they agree to :data:`MAX_BITS` bits."""
    bits = 64
    while bits <= MAX_BITS:
        xl, xh = x.interval(bits)
        yl, yh = y.interval(bits)
        if xh < yl:
            return -1
        if yh < xl:
            return 1
        if xl == xh == yl == yh:
            return 0
        bits *= 2
    return 0


def near_root(o, d, c, r, tmin: Fraction, tmax: Fraction) -> Root | None:
    """The smallest root in ``[tmin, tmax]`` of one ray and one sphere, exactly;
    inputs are sequences of floats taken as exact rationals."""
    o, d, c = ([Fraction(float(v)) for v in vec] for vec in (o, d, c))
    r = Fraction(float(r))
    f = [oi - ci for oi, ci in zip(o, c)]
    a = sum(x * x for x in d)
    if a == 0:
        return None
    b = sum(fi * di for fi, di in zip(f, d))
    c_prime = sum(x * x for x in f) - r * r
    disc = b * b - a * c_prime
    if disc < 0:
        return None
    centre, spread = -b / a, disc / (a * a)
    for s in (-1, 1):
        root = Root(centre, s, spread)
        if root.sign_minus(tmin) >= 0 and root.sign_minus(tmax) <= 0:
            return root
    return None


def closest_hit(o, d, centers, radii, tmin: float, tmax: float, valid_spheres) -> tuple[int, Root | None]:
    """Exact brute-force closest hit over spheres; the earlier sphere wins a tie."""
    if math.isnan(tmin) or tmin == math.inf:
        raise ValueError(f"tmin must be finite or -inf, got {tmin}")
    lo = Fraction(float(tmin)) if math.isfinite(tmin) else Fraction(-(10**400))  # below every root
    hi_is_inf = math.isinf(tmax) and tmax > 0
    best_index, best = -1, None
    for k, (c, r) in enumerate(zip(centers, radii)):
        if not valid_spheres[k]:
            continue
        bound = Fraction(10**400) if hi_is_inf else Fraction(float(tmax))
        root = near_root(o, d, c, r, lo, bound)
        if root is not None and (best is None or compare(root, best) < 0):
            best_index, best = k, root
    return best_index, best
