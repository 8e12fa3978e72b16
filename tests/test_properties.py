"""Property-based tests (hypothesis, derandomized) over random spheres and rays.

The documented bound of ``rtg-f64`` (README, "Intersectors"): for a ray whose
line passes at least 1 % of the radius inside the silhouette, from an origin
outside the sphere at most 100 radii away, the relative error of ``t`` against
the exact root is at most 1e-12, and the sphere is the exact one.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect

RTG64 = INTERSECTORS["rtg-f64"]
BOUND = 1e-12
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True)
MIN_CHECKED = 100
"""Examples that must reach the assertions (out of SETTINGS' 150): a filter (``assume``) that discards most
would otherwise leave a test that checks nothing and passes."""

coord = st.floats(-100, 100, allow_nan=False, width=32)
unit = st.floats(-1, 1, allow_nan=False)


@st.composite
def aimed_ray(draw):
    """A sphere and a ray aimed well inside its silhouette, as float32 inputs."""
    center = np.array([draw(coord), draw(coord), draw(coord)])
    radius = draw(st.floats(0.01, 10))
    distance = radius * draw(st.floats(1.5, 100))
    towards = np.array([draw(unit), draw(unit), draw(unit)]) + [0, 0, 1e-3]
    towards /= np.linalg.norm(towards)
    origin = center + distance * towards
    # Aim at a point of the disk seen from the origin, within 0.98 of its radius (clear of the silhouette).
    side = np.cross(towards, [0.3, 0.5, 0.8])
    side /= np.linalg.norm(side)
    aim = center + side * radius * 0.98 * draw(st.floats(0, 1)) * (distance - radius) / distance
    length = 2.0 ** draw(st.integers(-6, 6))
    direction = (aim - origin) / np.linalg.norm(aim - origin) * length
    return (np.float32([origin]), np.float32([direction]), np.float32([center]), np.float32([radius]))


def _exact(o, d, c, r):
    return exact_intersect(o, d, c, r, 0.0, np.inf)


def test_rtg_f64_within_its_bound_of_the_oracle():
    checked = []

    @SETTINGS
    @given(aimed_ray())
    def check(case):
        o, d, c, r = case
        exact = _exact(o, d, c, r)
        # float32 rounding may move the ray out of the documented regime: such examples are discarded, not passed
        assume(exact.index[0] >= 0 and exact.silhouette_gap[0, 0] <= -0.01 * r[0])
        t, index = RTG64(o, d, c, r, 0.0, np.inf)
        assert index[0] == exact.index[0]
        assert abs(t[0] - exact.t_float64[0]) <= BOUND * exact.t_float64[0]
        checked.append(case)

    check()
    assert len(checked) >= MIN_CHECKED, f"only {len(checked)} examples inside the documented regime"


def test_translation_leaves_hits_unchanged():
    """Moving scene and rays together by a vector of small integers (exact in
    float32 here) changes neither the sphere nor t beyond the bound."""
    checked = []

    @SETTINGS
    @given(aimed_ray(), st.integers(-8, 8), st.integers(-8, 8), st.integers(-8, 8))
    def check(case, kx, ky, kz):
        o, d, c, r = case
        shift = np.float32([[kx, ky, kz]])
        assume(np.array_equal(o + shift - shift, o) and np.array_equal(c + shift - shift, c))  # same scene
        t0, i0 = RTG64(o, d, c, r, 0.0, np.inf)
        t1, i1 = RTG64(o + shift, d, c + shift, r, 0.0, np.inf)
        assert i0[0] == i1[0]
        if i0[0] >= 0:
            assert abs(t0[0] - t1[0]) <= BOUND * t0[0]
        checked.append(case)

    check()
    assert len(checked) >= MIN_CHECKED, f"only {len(checked)} translations were exact in float32"


@SETTINGS
@given(aimed_ray(), st.integers(-20, 20))
def test_power_of_two_direction_scale(case, k):
    """Scaling d by 2^k keeps the sphere and scales t by exactly 2^-k
    (every step of the RTG form scales exactly by a power of two)."""
    o, d, c, r = case
    t0, i0 = RTG64(o, d, c, r, 0.0, np.inf)
    t1, i1 = RTG64(o, d * np.float32(2.0**k), c, r, 0.0, np.inf)
    assert i0[0] == i1[0]
    if i0[0] >= 0:
        assert t1[0] * 2.0**k == t0[0]
