"""The stiff-case generators: shapes, determinism, and that each family builds the
geometry it claims (checked in float64 on the float32 inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from harness.custom.intersect import INTERSECTORS
from harness.stiff.families import (
    FAMILIES,
    GROUND_RADIUS,
    INVALID_KINDS,
    POSITION_SCALE_MAX,
    SPAWN_MIN_COSINE,
    Case,
    generate,
    spawn_offset,
)
from tests.conftest import SEED

NAMES = list(FAMILIES)
N_RAYS = 10_000
AIMED = [n for n in NAMES if n not in ("invalid", "spawn_outward")]  # families whose rays are aimed at spheres


@pytest.fixture(scope="module")
def cases() -> dict[str, list[Case]]:
    return {name: generate(name, seed=SEED, n_rays=N_RAYS) for name in NAMES}


def f64(case: Case):
    return (case.origins.astype(np.float64), case.directions.astype(np.float64),
            case.centers.astype(np.float64), case.radii.astype(np.float64))


def norm(v):
    return np.sqrt(np.sum(v * v, axis=-1))


def angle_between(x, y):
    return np.arctan2(norm(np.cross(x, y)), np.sum(x * y, axis=-1))


def rtg_f64(case: Case):
    with np.errstate(all="ignore"):
        return INTERSECTORS["rtg-f64"](case.origins, case.directions, case.centers, case.radii,
                                       case.tmin, case.tmax)


def own_sphere(case: Case) -> np.ndarray:
    """Index of the sphere whose surface is nearest each origin."""
    o, _, c, r = f64(case)
    gap = np.abs(norm(o[:, None, :] - c[None]) - r[None])
    return np.argmin(gap, axis=1)


def test_registry_order_and_metadata():
    assert NAMES == ["far", "tiny", "huge_ground", "grazing", "spawn_outward", "spawn_inward", "inside",
                     "unnormalized", "concentric", "touching", "float32_limits", "invalid", "tmin_end", "tmax_end"]
    for name, family in FAMILIES.items():
        assert family.name == name
        assert family.parameter and family.description
        assert len(family.sweep) >= 2 and all(np.diff(family.sweep) > 0), name
        assert not family.log_scale or 0 not in family.sweep, name  # symlog axes need a nonzero threshold


@pytest.mark.parametrize("name", NAMES)
def test_shapes_dtypes_counts_parameters(cases, name):
    family_cases = cases[name]
    assert [c.parameter for c in family_cases] == list(FAMILIES[name].sweep)
    assert sum(c.n_rays for c in family_cases) == N_RAYS
    for case in family_cases:
        assert case.family == name
        n, m = case.n_rays, len(case.radii)
        assert n >= N_RAYS // len(family_cases) and m >= 1
        for array, shape in ((case.origins, (n, 3)), (case.directions, (n, 3)),
                             (case.centers, (m, 3)), (case.radii, (m,))):
            assert array.dtype == np.float32 and array.shape == shape
        assert (case.tmin, case.tmax) == {"tmin_end": (1.0, np.inf), "tmax_end": (0.0, 1.0)}.get(name, (0.0, np.inf))


@pytest.mark.parametrize("name", NAMES)
def test_at_least_one_ray_per_value(name):
    k = len(FAMILIES[name].sweep)
    assert [c.n_rays for c in generate(name, n_rays=1)] == [1] * k
    assert sum(c.n_rays for c in generate(name, n_rays=k + 1)) == k + 1


def test_unknown_name_and_bad_count():
    with pytest.raises(ValueError) as error:
        generate("nope")
    assert all(name in str(error.value) for name in NAMES)
    with pytest.raises(ValueError, match="n_rays"):
        generate("far", n_rays=0)


def test_case_checks_dtypes_and_shapes():
    good = np.zeros((2, 3), np.float32)
    with pytest.raises(ValueError, match="directions"):
        Case("x", 1.0, good, good.astype(np.float64), good[:1], np.ones(1, np.float32), 0.0, np.inf)
    with pytest.raises(ValueError, match="centers"):  # M comes from radii
        Case("x", 1.0, good, good, good[:1], np.ones(2, np.float32), 0.0, np.inf)


def as_bytes(family_cases):
    return [b"".join(a.tobytes() for a in (c.origins, c.directions, c.centers, c.radii)) for c in family_cases]


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_for_a_seed(rng, name):
    seed = int(rng.integers(2**31))
    first = as_bytes(generate(name, seed=seed, n_rays=200))
    assert first == as_bytes(generate(name, seed=seed, n_rays=200))
    other = as_bytes(generate(name, seed=seed + 1, n_rays=200))
    assert all(a != b for a, b in zip(first, other))


@pytest.mark.parametrize("name", [n for n in NAMES if n != "invalid"])
def test_inputs_finite(cases, name):
    for case in cases[name]:
        for array in (case.origins, case.directions, case.centers, case.radii):
            assert np.all(np.isfinite(array))
        assert np.all(case.radii > 0) and np.all(norm(case.directions.astype(np.float64)) > 0)


@pytest.mark.parametrize("name", AIMED)
def test_a_good_share_hits(cases, name):
    hits = sum(int(np.sum(rtg_f64(c)[1] >= 0)) for c in cases[name])
    assert hits > 0.3 * N_RAYS, f"{name}: {hits} of {N_RAYS} hit"


def test_far(cases):
    for case in cases["far"]:
        o, d, c, r = f64(case)
        distance = norm(c - o)
        assert np.all((distance / r > case.parameter / 2) & (distance / r < case.parameter * 2))
        alpha = np.arcsin(r / distance)
        assert np.all(angle_between(d, c - o) <= 1.011 * alpha + 2e-7), "aimed at or just beyond the disk"
        assert np.all((norm(d) > 0.49) & (norm(d) < 2.01)) and not np.allclose(norm(d), 1), "|d| ~ 1, not 1"


def test_tiny(cases):
    for case in cases["tiny"]:
        o, d, c, r = f64(case)
        assert r[0] == pytest.approx(case.parameter, rel=1e-7)
        distance = norm(c - o)
        assert np.all((distance > 0.99) & (distance < 10.01))
        assert np.all(angle_between(d, c - o) <= 1.011 * np.arcsin(r / distance) + 2e-7)


def test_huge_ground(cases):
    for case in cases["huge_ground"]:
        o, d, c, r = f64(case)
        assert r[0] == GROUND_RADIUS and np.array_equal(c[0], [0, -GROUND_RADIUS, 0])
        assert np.all(np.abs(norm(o - c) - r - 1) < 1e-5), "1 unit above the top"
        below = np.arcsin(-d[:, 1] / norm(d))
        assert np.allclose(below, case.parameter, rtol=1e-5, atol=1e-9)
        # The horizon dips by sqrt(2 h / R) ~ 1.41e-3 rad: steeper rays hit, shallower ones miss.
        hit = rtg_f64(case)[1] >= 0
        assert np.all(hit) if case.parameter > np.sqrt(2 / GROUND_RADIUS) else not np.any(hit)


def test_grazing(cases):
    for case in cases["grazing"]:
        o, d, c, r = f64(case)
        side_rad = angle_between(d, c - o) - np.arcsin(r / norm(c - o))  # > 0 outside the silhouette
        n_inside = (case.n_rays + 1) // 2
        expected = np.where(np.arange(case.n_rays) < n_inside, -case.parameter, case.parameter)
        assert np.all(np.abs(side_rad - expected) <= 0.2 * case.parameter + 2e-7)
        hit = rtg_f64(case)[1] >= 0
        assert np.array_equal(hit, np.arange(case.n_rays) < n_inside), "the first half hits, the rest misses"


@pytest.mark.parametrize("name, side", [("spawn_outward", 1.0), ("spawn_inward", -1.0)])
def test_spawn_origins_on_surface_and_hemisphere(cases, name, side):
    for case in cases[name]:
        o, d, c, r = f64(case)
        k = own_sphere(case)
        height = norm(o - c[k]) - r[k]  # signed distance from the surface
        scale = 1 + np.max(np.abs(o), axis=1)
        expected = side * case.parameter * spawn_offset(o)
        assert np.all(np.abs(height - expected) <= 1e-6 * scale), "a few ulps off the surface, plus the offset"
        cosine = side * np.sum(d * (o - c[k]), axis=1) / (norm(d) * norm(o - c[k]))
        assert np.all(cosine > 0.2 * SPAWN_MIN_COSINE) and np.all(cosine <= 1 + 1e-9)
    assert len(cases[name][0].radii) > 1, "several spheres of various sizes"


def test_spawn_offset_is_mitsubas():
    assert spawn_offset(np.array([[1.0, -3.0, 2.0]]))[0] == 4 * 1500 * 2.0**-24


def test_spawn_outward_with_offset_never_hits_its_own_sphere(cases):
    case = cases["spawn_outward"][1]
    assert case.parameter == 1.0
    t, index = rtg_f64(case)
    assert not np.any(index == own_sphere(case))


def test_spawn_inward_hits_its_own_sphere(cases):
    for case in cases["spawn_inward"]:
        t, index = rtg_f64(case)
        own = index == own_sphere(case)
        assert np.mean(own) > 0.95
        if case.parameter == 1.0:
            assert np.all(own), "from inside, the far side is always hit"


def test_inside(cases):
    for case in cases["inside"]:
        o, d, c, r = f64(case)
        k = own_sphere(case)
        fraction = norm(o - c[k]) / r[k]
        assert np.all(fraction < 1) and np.allclose(fraction, case.parameter, atol=1e-4)
        t, index = rtg_f64(case)
        assert np.array_equal(index, k) and np.all(t > 0), "the far root of the enclosing sphere"


def test_unnormalized(cases):
    for case in cases["unnormalized"]:
        o, d, c, r = f64(case)
        assert np.allclose(norm(d), case.parameter, rtol=1e-6)
        assert r[0] == 1 and np.all((norm(c - o) > 4.99) & (norm(c - o) < 15.01))


def test_concentric(cases):
    for case in cases["concentric"]:
        o, d, c, r = f64(case)
        assert np.array_equal(c[0], c[1]) and r[1] / r[0] - 1 == pytest.approx(1e-5, rel=1e-2)
        assert np.allclose(norm(c[1] - o) / r[1], case.parameter, rtol=1e-6)
        index = rtg_f64(case)[1]
        assert np.all(index[index >= 0] == 1), "the outer sphere (listed second) is always the closest hit"


def test_touching(cases):
    for case in cases["touching"]:
        o, d, c, r = f64(case)
        assert r[0] == r[1] and norm(c[1] - c[0]) == pytest.approx(2 * r[0], rel=1e-6)
        p_touch = c.mean(axis=0)
        miss_distance = norm(np.cross(p_touch - o, d)) / norm(d)
        tolerance = 0.05 * case.parameter * r[0] + 3e-7 * norm(p_touch - o)
        assert np.all(np.abs(miss_distance - case.parameter * r[0]) <= tolerance)
        side_on = np.abs(np.sum((p_touch - o) * (c[1] - c[0]), axis=1)) / (norm(p_touch - o) * 2 * r[0])
        assert np.all(side_on < 1e-5), "origins in the plane of the touching point"
        index = rtg_f64(case)[1]
        assert np.any(index == 0) and np.any(index == 1)


def test_float32_limits(cases):
    for case in cases["float32_limits"]:
        o, d, c, r = f64(case)
        position_scale = min(case.parameter, POSITION_SCALE_MAX)
        assert r[0] == pytest.approx(position_scale, rel=1e-7)
        assert np.all((norm(c - o) > 2.9 * position_scale) & (norm(c - o) < 6.1 * position_scale))
        length = norm(d) / case.parameter
        assert np.all((length > 0.49) & (length < 2.01))
        with np.errstate(over="ignore"):
            dd_f32 = np.sum(case.directions * case.directions, axis=1, dtype=np.float32)
        if case.parameter >= 1e20:
            assert np.all(np.isinf(dd_f32)), "d.d overflows float32 though d is finite"
        if case.parameter <= 1e-30:
            assert np.all(dd_f32 == 0), "d.d underflows float32"


def test_invalid(cases):
    by_code = {c.parameter: c for c in cases["invalid"]}
    assert list(by_code) == sorted(INVALID_KINDS)
    for code, case in by_code.items():
        o, d, c, r = f64(case)
        rays_valid = np.isfinite(o).all() and np.isfinite(d).all() and norm(d).min() > 0
        spheres_valid = np.isfinite(c).all() and r.min() > 0
        # Codes 0-4 spoil the rays only, 5-7 the sphere only.
        assert (rays_valid, spheres_valid) == ((False, True) if code < 5 else (True, False)), INVALID_KINDS[code]
    one_per_row = {0.0: (np.isnan, "origins"), 1.0: (np.isinf, "origins"),
                   2.0: (np.isnan, "directions"), 3.0: (np.isinf, "directions")}
    for code, (test, field) in one_per_row.items():
        assert np.all(np.sum(test(getattr(by_code[code], field)), axis=1) == 1), INVALID_KINDS[code]
    assert np.all(by_code[4.0].directions == 0)
    assert np.all(by_code[5.0].radii == 0)
    assert np.all(by_code[6.0].radii < 0)
    assert np.sum(np.isnan(by_code[7.0].centers)) == 1



@pytest.mark.parametrize("name", ["tmin_end", "tmax_end"])
def test_interval_end_roots_sit_where_the_parameter_says(cases, name):
    """The exact entry root lies at (1 + delta) within 3e-7 relative: on the side of the end the sign of delta
    says, so below tmin the answer is the exit root (beyond the entry) and beyond tmax a miss."""
    from harness.oracle import exact_intersect

    for case in cases[name]:
        o, d, c, r = f64(case)
        f = o - c
        a, b = np.sum(d * d, axis=1), np.sum(f * d, axis=1)
        disc = b * b - a * (np.sum(f * f, axis=1) - r[0] ** 2)
        entry = (-b - np.sqrt(disc)) / a
        assert np.allclose(entry, 1 + case.parameter, rtol=3e-7, atol=0), (name, case.parameter)
        oracle = exact_intersect(case.origins, case.directions, case.centers, case.radii, case.tmin, case.tmax)
        if name == "tmax_end":
            assert ((oracle.index >= 0) == (case.parameter < 0)).all()
        else:
            assert (oracle.index == 0).all()
            beyond = oracle.t_float64 > 1 + abs(case.parameter) + 1e-3  # the exit root: chords are >= 0.1 in t
            assert beyond.all() if case.parameter < 0 else not beyond.any()
