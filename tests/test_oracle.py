"""The exact oracle against mpmath at 1200 bits (every discriminant of float32
and float64 inputs in these ranges is then computed exactly), on random and
adversarial rays: the float64 root must agree to the last bit."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

from harness.oracle import exact_intersect

PREC_BITS = 1200


def mp_closest(o, d, centers, radii, tmin, tmax):
    """Closest root in [tmin, tmax] over spheres, in mpmath; (index, t as mpf or None)."""
    mpmath.mp.prec = PREC_BITS
    o = [mpmath.mpf(float(x)) for x in o]
    d = [mpmath.mpf(float(x)) for x in d]
    best, best_k = None, -1
    for k, (c, r) in enumerate(zip(centers, radii)):
        if not (np.isfinite(c).all() and np.isfinite(r) and r > 0):
            continue
        f = [oi - mpmath.mpf(float(ci)) for oi, ci in zip(o, c)]
        a = sum(x * x for x in d)
        if a == 0:
            return -1, None
        b = sum(fi * di for fi, di in zip(f, d))
        disc = b * b - a * (sum(x * x for x in f) - mpmath.mpf(float(r)) ** 2)
        if disc < 0:
            continue
        for t in ((-b - mpmath.sqrt(disc)) / a, (-b + mpmath.sqrt(disc)) / a):
            if tmin <= t <= tmax:
                if best is None or t < best:
                    best, best_k = t, k
                break
    return best_k, best


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def adversarial_cases(rng, n):
    """(name, origins, directions, centers, radii, tmin) batches: tangent rays,
    origins on the surface, far, tiny and huge spheres, touching and
    concentric spheres, float32 extremes."""
    cases = []
    # Tangent rays (float64 geometry rounded: exactly or nearly tangent).
    c = rng.uniform(-5, 5, (n, 3))
    r = rng.uniform(0.1, 3, n)
    normal = _unit(rng.normal(size=(n, 3)))
    tangent = _unit(np.cross(normal, rng.normal(size=(n, 3))))
    touch = c + r[:, None] * normal
    o = touch - rng.uniform(1, 20, n)[:, None] * tangent
    for k in range(n):
        cases.append(("tangent", o[k], tangent[k], c[k:k + 1], r[k:k + 1], 0.0))
    # Origins on the surface, outward and inward.
    p = c + r[:, None] * normal
    out = _unit(normal + rng.normal(scale=0.5, size=(n, 3)))
    for k in range(n):
        cases.append(("surface-out", p[k], out[k], c[k:k + 1], r[k:k + 1], 0.0))
        cases.append(("surface-in", p[k], -out[k], c[k:k + 1], r[k:k + 1], 0.0))
    # Far, tiny, huge.
    for dist_over_r in (1e3, 1e5, 1e7):
        aim = rng.uniform(-1.2, 1.2, (n, 2))
        for k in range(n // 3):
            o = np.array([0.0, 0.0, dist_over_r])
            cases.append(("far", o, np.array([aim[k, 0], aim[k, 1], -dist_over_r]) / dist_over_r,
                          np.zeros((1, 3)), np.ones(1), 0.0))
    for k in range(n // 2):
        angle = 10 ** rng.uniform(-4, 0)
        cases.append(("huge", np.array([0.0, 1.0, 0.0]), np.array([np.cos(angle), -np.sin(angle), 0.0]),
                      np.array([[0.0, -1e6, 0.0]]), np.array([1e6]), 0.0))
    # Touching and concentric spheres.
    pair = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    for k in range(n // 2):
        target = np.array([0.0, *rng.normal(scale=1e-4, size=2)])
        o = np.array([0.0, 0.0, 5.0]) + rng.normal(scale=0.1, size=3)
        cases.append(("touching", o, target - o, pair, np.ones(2), 0.0))
        cases.append(("concentric", o, rng.uniform(-0.2, 0.2, 3) - o, np.zeros((2, 3)),
                      np.array([1.0, 1.0 + 1e-5]), 0.0))
    # float32 extremes.
    for scale in (1e-30, 1e18):
        for k in range(n // 4):
            o = rng.uniform(-1, 1, 3) * scale + [0, 0, 10 * scale]
            cases.append(("extreme", o, -o + rng.uniform(-1, 1, 3) * scale, np.zeros((1, 3)), np.ones(1) * scale, 0.0))
    return cases


def random_cases(rng, n):
    o = rng.uniform(-10, 10, (n, 3))
    d = rng.normal(size=(n, 3)) * 10 ** rng.uniform(-3, 3, (n, 1))
    centers = rng.uniform(-5, 5, (3, 3))
    radii = rng.uniform(0.5, 4, 3)
    return [("random", o[k], d[k], centers, radii, rng.choice([0.0, 0.5])) for k in range(n)]


def _check(cases, dtype):
    mismatches = []
    for name, o, d, centers, radii, tmin in cases:
        o, d, centers, radii = (np.asarray(x, dtype=dtype) for x in (o, d, centers, radii))
        res = exact_intersect(o[None], d[None], centers, radii, tmin, np.inf)
        k, t = mp_closest(o, d, centers, radii, tmin, np.inf)
        expected = float(t) if t is not None else np.inf
        got = res.t_float64[0]
        if res.index[0] != k or got != expected:
            mismatches.append((name, o.tolist(), d.tolist(), int(res.index[0]), k, got, expected))
    return mismatches


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_matches_mpmath_to_the_last_bit(rng, dtype):
    cases = adversarial_cases(rng, 600) + random_cases(rng, 2000)
    assert len(cases) >= 5000
    mismatches = _check(cases, dtype)
    assert not mismatches, f"{len(mismatches)} of {len(cases)} differ, first: {mismatches[:3]}"


def test_vectorized_equals_per_ray(rng):
    """The same rays in one batch (mostly certified by the double-word filter)
    and one at a time give identical answers."""
    cases = random_cases(rng, 3000)
    o = np.float32([c[1] for c in cases])
    d = np.float32([c[2] for c in cases])
    centers, radii = np.float32(cases[0][3]), np.float32(cases[0][4])
    batch = exact_intersect(o, d, centers, radii, 0.0, np.inf)
    for i in range(0, 3000, 97):
        one = exact_intersect(o[i:i + 1], d[i:i + 1], centers, radii, 0.0, np.inf)
        assert (one.index[0], one.t_float32[0]) == (batch.index[i], batch.t_float32[i]), i


def test_rounding_to_float32_is_correct(rng):
    cases = random_cases(rng, 500)
    for _, o, d, centers, radii, tmin in cases:
        o, d, centers, radii = (np.float32(x) for x in (o, d, centers, radii))
        res = exact_intersect(o[None], d[None], centers, radii, tmin, np.inf)
        k, t = mp_closest(o, d, centers, radii, tmin, np.inf)
        if t is None:
            assert res.index[0] == -1
            continue
        mpmath.mp.prec = PREC_BITS
        got = res.t_float32[0]
        err = abs(mpmath.mpf(float(got)) - t)
        for neighbour in (np.nextafter(got, np.float32(np.inf)), np.nextafter(got, np.float32(-np.inf))):
            assert err <= abs(mpmath.mpf(float(neighbour)) - t), (o, d)


@pytest.mark.parametrize("o,d,c,r", [
    ((np.nan, 0, 5), (0, 0, -1), (0, 0, 0), 1.0),
    ((np.inf, 0, 5), (0, 0, -1), (0, 0, 0), 1.0),
    ((0, 0, 5), (0, np.nan, -1), (0, 0, 0), 1.0),
    ((0, 0, 5), (0, 0, -np.inf), (0, 0, 0), 1.0),
    ((0, 0, 5), (0, 0, 0), (0, 0, 0), 1.0),
    ((0, 0, 5), (0, 0, -1), (0, 0, 0), 0.0),
    ((0, 0, 5), (0, 0, -1), (0, 0, 0), -1.0),
    ((0, 0, 5), (0, 0, -1), (np.nan, 0, 0), 1.0),
])
def test_invalid_input_is_a_documented_miss(o, d, c, r):
    res = exact_intersect(np.float32([o]), np.float32([d]), np.float32([c]), np.float32([r]), 0.0, np.inf)
    assert res.index[0] == -1 and res.t_float32[0] == np.inf
    assert not (res.valid_ray[0] and res.valid_sphere[0])


def test_exactly_on_surface_and_tangent():
    # Origin exactly on the unit sphere: root t = 0 (tmin = 0 includes it).
    res = exact_intersect(np.float32([[1, 0, 0]]), np.float32([[1, 0, 0]]), np.float32([[0, 0, 0]]),
                          np.float32([1]), 0.0, np.inf)
    assert (res.index[0], res.t_float32[0]) == (0, 0.0)
    # Exactly tangent: a double root.
    res = exact_intersect(np.float32([[-5, 1, 0]]), np.float32([[1, 0, 0]]), np.float32([[0, 0, 0]]),
                          np.float32([1]), 0.0, np.inf)
    assert (res.index[0], res.t_float32[0]) == (0, 5.0)
    assert res.silhouette_gap[0, 0] == 0.0
    assert res.fallback_rays == 1, "a double root cannot be certified in double-word arithmetic"


@pytest.mark.filterwarnings("ignore:overflow")
def test_rational_fallback_alone_matches_mpmath(rng, monkeypatch):
    """With the double-word filter disabled every ray takes the exact path."""
    import harness.oracle.exact as exact

    monkeypatch.setattr(exact, "PADDING", 1e300)
    cases = adversarial_cases(rng, 60) + random_cases(rng, 100)
    assert not _check(cases, np.float32)
    o = np.float32([c[1] for c in cases[-100:]])
    d = np.float32([c[2] for c in cases[-100:]])
    assert exact_intersect(o, d, np.float32(cases[-1][3]), np.float32(cases[-1][4]), 0.0, np.inf).fallback_rays > 0


def test_oracle_edges_found_by_an_independent_check():
    """Float64 inputs where the double-word bounds do not hold are refused; tmin = -inf is decided (also in
    the exact fallback); a root beyond float32's range rounds to inf in the fallback as in the fast path."""
    import pytest

    o, d = np.float64([[0, 0, 5]]), np.float64([[0, 0, -1]])
    c, r = np.zeros((1, 3)), np.ones(1)
    with pytest.raises(ValueError, match=r"origins: nonzero magnitudes must lie in \[2\^-200, 2\^200\]"):
        exact_intersect(o * 1e-160, d, c, r * 1e-160, 0.0, np.inf)
    with pytest.raises(ValueError, match="tmin <= tmax"):
        exact_intersect(o, d, c, r, 1.0, 0.5)
    inside = exact_intersect(np.float64([[0, 0, 0.5]]), d, c, r, -np.inf, np.inf)
    assert inside.t_float64[0] == -0.5 and inside.index[0] == 0  # the near root, behind
    tangent_on_surface = exact_intersect(np.float64([[0, 1, 0]]), np.float64([[1, 0, 0]]), c, r, -np.inf, np.inf)
    assert tangent_on_surface.fallback_rays == 1 and tangent_on_surface.t_float64[0] == 0.0
    # Tangent to a sphere 1e30 away along a direction of length 1e-10: the double root is at t = 1e40.
    far = exact_intersect(np.float32([[0, 1, 0]]), np.float32([[1e-10, 0, 0]]), np.float32([[1e30, 0, 0]]),
                          np.float32([1]), 0.0, np.inf)
    assert far.fallback_rays == 1 and far.index[0] == 0
    assert far.t_float32[0] == np.inf and 9e39 < far.t_float64[0] < 1.1e40
