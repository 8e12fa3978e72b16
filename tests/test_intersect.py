"""The custom intersectors against closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest

from harness.custom.intersect import FORMULATIONS, INTERSECTORS, ray_intersect
from harness.entrants import DEFAULT_INTERSECTOR
from harness.oracle import exact_intersect

NAMES = sorted(INTERSECTORS)
UNIT = (np.zeros((1, 3), np.float32), np.ones(1, np.float32))  # unit sphere at the origin


def one(intersector, o, d, spheres=UNIT, tmin=0.0, tmax=np.inf):
    t, index = INTERSECTORS[intersector](np.array([o], np.float32), np.array([d], np.float32),
                                         spheres[0], spheres[1], tmin, tmax)
    return float(t[0]), int(index[0])


def test_registry_names_and_default():
    assert NAMES == sorted(f"{f}-{p}" for f in ("naive", "stable", "rtg") for p in ("f32", "f64"))
    assert DEFAULT_INTERSECTOR == "rtg-f32"


@pytest.mark.parametrize("name", NAMES)
def test_centre_ray(name):
    # From z = 5 towards the centre with |d| = 2: the near surface is 4 away, t = 2.
    assert one(name, (0, 0, 5), (0, 0, -2)) == (2.0, 0)


@pytest.mark.parametrize("name", NAMES)
def test_tangent_ray_hits_once(name):
    # y = 1 touches the unit sphere at (0, 1, 0): a double root at distance 5.
    assert one(name, (-5, 1, 0), (1, 0, 0)) == (5.0, 0)


@pytest.mark.parametrize("name", NAMES)
def test_just_outside_tangent_misses(name):
    assert one(name, (-5, 1.0001, 0), (1, 0, 0)) == (np.inf, -1)


@pytest.mark.parametrize("name", NAMES)
def test_origin_inside_gives_far_root(name):
    t, index = one(name, (0, 0, 0.5), (0, 0, 1))
    assert (t, index) == (0.5, 0)


@pytest.mark.parametrize("name", NAMES)
def test_sphere_behind_misses(name):
    assert one(name, (0, 0, 5), (0, 0, 1)) == (np.inf, -1)


@pytest.mark.parametrize("name", NAMES)
def test_tmin_edges(name):
    # Roots at t = 4 and t = 6.
    o, d = (0, 0, 5), (0, 0, -1)
    assert one(name, o, d, tmin=4.0) == (4.0, 0), "a root exactly at tmin counts"
    assert one(name, o, d, tmin=4.5) == (6.0, 0), "past the near root, the far one"
    assert one(name, o, d, tmin=6.5) == (np.inf, -1)


@pytest.mark.parametrize("name", NAMES)
def test_tmax_edges(name):
    o, d = (0, 0, 5), (0, 0, -1)
    assert one(name, o, d, tmax=4.0) == (4.0, 0), "a root exactly at tmax counts"
    assert one(name, o, d, tmax=3.5) == (np.inf, -1)


@pytest.mark.parametrize("name", NAMES)
def test_closest_hit_whatever_the_order(name):
    centers = np.array([[0, 0, -10], [0, 0, 0], [0, 0, -5]], np.float32)
    radii = np.array([1, 1, 1], np.float32)
    assert one(name, (0, 0, 5), (0, 0, -1), (centers, radii)) == (4.0, 1)
    assert one(name, (0, 0, 5), (0, 0, -1), (centers[::-1].copy(), radii)) == (4.0, 1)


@pytest.mark.parametrize("name", NAMES)
def test_direction_scale_scales_t(name, rng):
    o = rng.uniform(-3, 3, (200, 3)).astype(np.float32) + np.float32([0, 0, 8])
    d = (rng.uniform(-0.2, 0.2, (200, 3)) + [0, 0, -1]).astype(np.float32)
    centers, radii = UNIT
    t1, i1 = INTERSECTORS[name](o, d, centers, radii, 0.0, np.inf)
    t4, i4 = INTERSECTORS[name](o, d * np.float32(4), centers, radii, 0.0, np.inf)
    np.testing.assert_array_equal(i1, i4)
    np.testing.assert_array_equal(t4 * 4, t1)  # scaling by a power of two is exact


@pytest.mark.parametrize("name", NAMES)
def test_nan_ray_misses(name):
    assert one(name, (np.nan, 0, 5), (0, 0, -1)) == (np.inf, -1)
    assert one(name, (0, 0, 5), (0, 0, 0)) == (np.inf, -1)


@pytest.mark.parametrize("precision,dtype", [("f32", np.float32), ("f64", np.float64)])
def test_precision_is_kept(precision, dtype):
    t, _ = INTERSECTORS[f"rtg-{precision}"](np.zeros((2, 3), np.float32) + [0, 0, 5], np.float32([[0, 0, -1]] * 2),
                                            *UNIT, 0.0, np.inf)
    assert t.dtype == dtype


def test_far_sphere_breaks_textbook_float32_only(rng):
    """A unit sphere 1000 away: the textbook discriminant loses about half of
    the float32 digits (relative t error ~1e-5 or worse), the RTG one does not."""
    n = 2000
    o = np.zeros((n, 3), np.float32) + np.float32([0, 0, 1000])
    target = rng.uniform(-0.7, 0.7, (n, 3)) * [1, 1, 0]
    d = (target - o).astype(np.float32) / np.float32(1000)
    centers, radii = UNIT
    oracle = exact_intersect(o, d, centers, radii, 0.0, np.inf)  # the exact roots, not another formulation's
    assert (oracle.index == 0).all()
    exact = oracle.t_float64

    def err(name):
        t, _ = INTERSECTORS[name](o, d, centers, radii, 0.0, np.inf)
        return np.max(np.abs(t - exact) / exact)

    assert err("rtg-f32") < 1e-6
    assert err("naive-f32") > 1e-5
    assert err("stable-f32") > 1e-5


def test_ray_intersect_with_array_tmax():
    o = np.float32([[0, 0, 5], [0, 0, 5]])
    d = np.float32([[0, 0, -1], [0, 0, -1]])
    t = ray_intersect(o, d, (0, 0, 0), 1.0, 0.0, np.float32([10, 3]), formulation=FORMULATIONS["rtg"])
    assert t.tolist() == [4.0, np.inf]


@pytest.mark.parametrize("name", NAMES)
def test_rays_taken_a_block_at_a_time_give_the_bits_of_all_at_once(name, monkeypatch):
    """find_intersection takes RAYS_PER_BLOCK rays at a time: each ray's answer is its own, so blocks of 7 rays
    (the last short) give the t and index of one pass over all of them, with a limit per ray too (seed 5)."""
    import harness.custom.intersect as intersect

    rng = np.random.default_rng(5)
    n, m = 1000, 9
    origins = rng.normal(0, 0.2, (n, 3)).astype(np.float32) + np.float32([0, 0, 8])
    directions = (rng.normal(0, 0.15, (n, 3)) + [0, 0, -1]).astype(np.float32)
    centers = rng.uniform(-1.5, 1.5, (m, 3)).astype(np.float32)
    radii = rng.uniform(0.2, 0.9, m).astype(np.float32)
    tmax = rng.uniform(4, 12, n)
    for limit in (np.inf, tmax):
        monkeypatch.setattr(intersect, "RAYS_PER_BLOCK", n)
        whole = INTERSECTORS[name](origins, directions, centers, radii, 1e-3, limit)
        monkeypatch.setattr(intersect, "RAYS_PER_BLOCK", 7)
        blocked = INTERSECTORS[name](origins, directions, centers, radii, 1e-3, limit)
        assert n // 10 < np.count_nonzero(whole[1] >= 0) < n, "seed 5: some rays hit, some miss"
        for a, b in zip(whole, blocked):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (name, "per-ray limit" if np.ndim(limit) else "")
