"""The oracle's on-demand pair queries (harness/oracle/gaps.py, OracleResult.pair_geometry and geometry_at,
exact.sphere_roots and exact.root_pairs): for any (ray, sphere) pairs, in any order, repeated, across pass
boundaries, the same bits as the (N, M) arrays and as one sphere at a time (every quantity is elementwise); NaN for
invalid rays and spheres; the result holds no (N, M) array.

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import harness.oracle.gaps as gaps
from harness.oracle import double_word as dw
from harness.oracle import exact_intersect, root_pairs, sphere_roots
from tests.conftest import SEED
from tests.test_oracle_far_miss import far_mask
from tests.test_oracle_prefilter import adversarial_batch


def batch(dtype=np.float64, scale=1.0, n_rays=120, n_spheres=14):
    """An adversarial batch (tests/test_oracle_prefilter.py) with an invalid ray and an invalid sphere added."""
    rng = np.random.default_rng([SEED, 31])
    o, d, c, r = adversarial_batch(rng, dtype, scale, 1.0, n_spheres, n_rays)
    o[3], d[5] = np.nan, 0.0
    r[6] = -1.0
    return o, d, c, r


def bits(x) -> bytes:
    return np.ascontiguousarray(x).tobytes()


@pytest.mark.parametrize("far_gaps", [True, False])
@pytest.mark.parametrize("dtype,scale", [(np.float32, 1.0), (np.float64, 1e-30), (np.float32, 1e18), (np.float64, 1e55)])
def test_pair_geometry_is_the_every_pair_arrays(monkeypatch, far_gaps, dtype, scale):
    """Random pairs (repeats, every order), with passes of 7 pairs, give the entries of the (N, M) properties."""
    print(f"seed={SEED}")
    o, d, c, r = batch(dtype, scale)
    with np.errstate(all="ignore"):
        result = exact_intersect(o, d, c, r, 0.0, math.inf, far_gaps=far_gaps)
        gap, distance = result.silhouette_gap, result.centre_distance
        assert gap.shape == distance.shape == (len(o), len(r))
        rng = np.random.default_rng([SEED, 32])
        rows, spheres = rng.integers(0, len(o), 500), rng.integers(0, len(r), 500)
        monkeypatch.setattr(gaps, "PAIR_CHUNK", 7)
        got_gap, got_distance = result.pair_geometry(rows, spheres)
    assert bits(got_gap) == bits(gap[rows, spheres]) and bits(got_distance) == bits(distance[rows, spheres])
    invalid = ~result.valid_ray[:, None] | ~result.valid_sphere[None, :]
    assert np.isnan(gap[invalid]).all() and np.isnan(distance[invalid]).all()
    assert not np.isnan(distance[~invalid]).any()


@pytest.mark.parametrize("far_gaps", [True, False])
def test_pairs_give_the_bits_of_one_sphere_at_a_time(far_gaps):
    """The double-word terms of one sphere (scalar centre and radius, the oracle's former per-sphere pass) and of
    the same pairs gathered (one centre per pair) agree bit for bit (the far misses' float64 gaps:
    tests/test_oracle_far_miss.py)."""
    o, d, c, r = batch()
    result = exact_intersect(o, d, c, r, 0.0, math.inf, far_gaps=far_gaps)
    with np.errstate(all="ignore"):
        far = far_mask(o, d, c, r)
    ok = np.flatnonzero(result.valid_ray)
    o_cols = tuple(np.ascontiguousarray(o[ok, i]) for i in range(3))
    ray = gaps.ray_terms(tuple(np.ascontiguousarray(d[ok, i]) for i in range(3)))
    for k in np.flatnonzero(result.valid_sphere):
        with np.errstate(all="ignore"):
            gap, distance = gaps.gap_and_distance(gaps.line_terms(o_cols, ray, c[k].astype(np.float64),
                                                                  np.float64(r[k])), dw.to_float(ray.a), r[k])
            got_gap, got_distance = result.pair_geometry(ok, np.full(ok.size, k))
        near = ~far[ok, k] if far_gaps else np.ones(ok.size, dtype=bool)  # the pairs that take double-word
        assert near.any() and bits(got_gap[near]) == bits(gap[near]), k
        assert bits(got_distance[near]) == bits(distance[near]), k


def test_geometry_at_each_answer():
    """``geometry_at``: the pair of each ray with the sphere it names, NaN where it names none; the oracle's own
    spheres computed once."""
    o, d, c, r = batch()
    result = exact_intersect(o, d, c, r, 0.0, math.inf)
    rng = np.random.default_rng([SEED, 33])
    for which in (result.index.astype(np.int64), rng.integers(-1, len(r), len(o)),
                  np.where(rng.random(len(o)) < 0.5, result.index, rng.integers(0, len(r), len(o)))):
        gap, distance = result.geometry_at(which)
        named = which >= 0
        want = result.pair_geometry(np.flatnonzero(named), which[named])
        assert bits(gap[named]) == bits(want[0]) and bits(distance[named]) == bits(want[1])
        assert np.isnan(gap[~named]).all() and np.isnan(distance[~named]).all()
    assert result._at_index is result._at_index


def test_the_result_holds_no_rays_by_spheres_array():
    """O(N + M) memory: no array of the result grows with rays x spheres (until the (N, M) properties are asked)."""
    rng = np.random.default_rng([SEED, 34])
    o, d = rng.uniform(-1, 1, (300, 3)) + [0, 0, 12], rng.uniform(-0.2, 0.2, (300, 3)) + [0, 0, -1]
    c, r = rng.uniform(-3, 3, (200, 3)), rng.uniform(0.1, 0.3, 200)
    result = exact_intersect(o, d, c, r, 0.0, math.inf)
    sizes = {name: value.size for name, value in vars(result).items() if isinstance(value, np.ndarray)}
    assert max(sizes.values()) <= 3 * 300, sizes


def test_sphere_roots_is_one_sphere_at_a_time():
    """Vectorized over the pairs, the same bits as the oracle on each sphere alone; inf for no sphere (-1), an
    invalid sphere, or no root at or after tmin."""
    o, d, c, r = batch(n_rays=150)
    rng = np.random.default_rng([SEED, 35])
    ks = rng.integers(-1, len(r), len(o))
    for tmin in (0.0, -math.inf, 0.5):
        with np.errstate(all="ignore"):
            got = sphere_roots(o, d, c, r, tmin, ks)
            want = np.array([exact_intersect(o[i:i + 1], d[i:i + 1], c[k:k + 1], r[k:k + 1], tmin,
                                             math.inf).t_float64[0] if k >= 0 else math.inf
                             for i, k in enumerate(ks)])
        assert bits(got) == bits(want), tmin


def test_root_pairs_is_one_sphere_at_a_time(monkeypatch):
    """Vectorized over the pairs (in passes of 11), the same bits as the per-sphere double-word roots."""
    o, d, c, r = batch(n_rays=150)
    rng = np.random.default_rng([SEED, 36])
    ks = rng.integers(0, len(r), len(o))
    with np.errstate(all="ignore"):
        whole = root_pairs(o, d, c, r, ks)
        monkeypatch.setattr(gaps, "PAIR_CHUNK", 11)
        cut = root_pairs(o, d, c, r, ks)
        alone = [root_pairs(o[i:i + 1], d[i:i + 1], c, r, ks[i:i + 1]) for i in range(len(o))]
    for j in range(2):
        assert bits(whole[j]) == bits(cut[j]) == bits(np.array([a[j][0] for a in alone]))
    hit = exact_intersect(o, d, c, r, -math.inf, math.inf).index
    rows = np.flatnonzero(hit >= 0)
    assert np.isfinite(root_pairs(o[rows], d[rows], c, r, hit[rows])[0]).all()


def mp_roots(o, d, c, r) -> tuple[float, float]:
    """Both roots of one (ray, sphere) pair in mpmath at 1200 bits (exact for these inputs' discriminants),
    rounded to float64; NaN where the line misses."""
    import mpmath
    mpmath.mp.prec = 1200
    o, d, c = ([mpmath.mpf(float(x)) for x in v] for v in (o, d, c))
    f = [oi - ci for oi, ci in zip(o, c)]
    a, b = sum(x * x for x in d), sum(fi * di for fi, di in zip(f, d))
    disc = b * b - a * (sum(x * x for x in f) - mpmath.mpf(float(r)) ** 2)
    if disc < 0:
        return math.nan, math.nan
    return float((-b - mpmath.sqrt(disc)) / a), float((-b + mpmath.sqrt(disc)) / a)


def crossing_pairs(rng, n: int, dtype):
    """``n`` rays that cross their sphere well away from tangency (passing within 0.7 radii of the centre; origins
    before, inside and past the sphere; unnormalized directions), every sixth missing it by 1.5 radii."""
    c = rng.uniform(-5, 5, (n, 3))
    r = rng.uniform(0.5, 2.0, n)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    normal = np.cross(u, rng.normal(size=(n, 3)))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    h = rng.uniform(0.0, 0.7, n)
    h[::6] = 2.5
    o = c + (h * r)[:, None] * normal - rng.uniform(-20, 20, (n, 1)) * u
    d = u * rng.uniform(0.01, 100.0, (n, 1))
    return (x.astype(dtype) for x in (o, d, c, r))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_root_pairs_are_the_exact_roots(monkeypatch, dtype):
    """Both roots to the last bit of float64 (mpmath), float32 inputs taken as the numbers they hold, NaN for a
    miss; in passes of PAIR_CHUNK pairs, each pair computed once (ceil(N / PAIR_CHUNK) passes of N pairs in all)."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 37])
    o, d, c, r = crossing_pairs(rng, 30, dtype)
    want = np.array([mp_roots(o[i], d[i], c[i], r[i]) for i in range(len(o))]).T
    passes = []
    ray_terms = gaps.ray_terms
    monkeypatch.setattr(gaps, "PAIR_CHUNK", 4)
    monkeypatch.setattr(gaps, "ray_terms", lambda d_cols: passes.append(len(d_cols[0])) or ray_terms(d_cols))
    near, far = root_pairs(o, d, c, r, np.arange(len(o)))
    assert passes == [4] * 7 + [2], passes
    for got, exact, which in ((near, want[0], "near"), (far, want[1], "far")):
        wrong = np.flatnonzero((got != exact) & ~(np.isnan(got) & np.isnan(exact)))
        assert not wrong.size, f"{which} roots {got[wrong]} against mpmath's {exact[wrong]} (pairs {wrong})"
    assert np.isnan(near[::6]).all() and np.isfinite(near).sum() == 25


def test_root_pairs_from_the_surface_and_tangent():
    """An origin exactly on the sphere (f.f = r^2: 3-4-5): one root is 0, for b = f.d > 0, < 0 and in (0, 1), so
    the q-form must take the sign of b (the other sign cancels to 0 / 0); a tangent ray (disc = 0) has its double
    root."""
    o = np.array([[3.0, 4.0, 0.0], [3.0, 4.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 5.0]])
    d = np.array([[3.0, 4.0, 0.0], [-3.0, -4.0, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, -1.0]])
    c, r = np.zeros((2, 3)), np.array([5.0, 1.0])
    near, far = root_pairs(o, d, c, r, [0, 0, 1, 1])
    assert near.tolist() == [-2.0, 0.0, -2.0, 5.0] and far.tolist() == [0.0, 2.0, 0.0, 5.0], (near, far)


def test_root_pairs_of_no_pairs_and_bad_input_raise_no_floating_point_error():
    """No pairs (a plain list of sphere indices): two empty arrays. A miss, a NaN origin, a zero direction (0 / 0
    and x / 0) and a non-positive radius give NaN, and a root whose q-form overflows in the division raises no
    floating-point error, even where the caller raises on every one (np.errstate(all="raise"))."""
    near, far = root_pairs(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((1, 3)), np.ones(1), [])
    assert near.shape == far.shape == (0,) and near.dtype == far.dtype == np.float64
    o = np.array([[0, 0, 5], [np.nan, 0, 5], [0, 0, 5], [0, 0, 5], [0, 0, 5], [0, 0, 1e154]])
    d = np.array([[0, 3, -1], [0, 0, -1], [0, 0, 0], [0, 0, -1], [0, 0, -1], [0, 0, -1e148]])
    c, r = np.zeros((3, 3)), np.array([1.0, -1.0, 0.0])
    with np.errstate(all="raise"):
        near, far = root_pairs(o, d, c, r, [0, 0, 0, 1, 2, 0])
    assert np.isnan(near[:5]).all() and np.isnan(far[:5]).all(), near


@pytest.mark.parametrize("far_gaps", [True, False])
def test_geometry_kept_from_the_root_pass_is_pair_geometry(far_gaps):
    """The gaps the root pass keeps at each certified answer (``known_at_index``) are :meth:`pair_geometry`'s bits,
    on adversarial batches at the corners of the range, shipped scenes and many spheres (the tree); the rays left
    to the rational fallback are not among them."""
    from harness.rays import primary_rays
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

    rng = np.random.default_rng([SEED, 37])
    calls = [adversarial_batch(rng, dtype, scale, 10.0 ** rng.integers(-3, 3), 20, 150) + (0.0, math.inf)
             for dtype, scale in ((np.float32, 1.0), (np.float32, 1e-30), (np.float64, 1e18), (np.float64, 1e55))]
    for name in ("many_spheres", "huge_ground_sphere", "near_clip_spheres"):
        scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
        rays = primary_rays(scene.camera)
        calls.append((rays.origins[::3], rays.directions[::3], *scene.sphere_arrays(), rays.t_min, rays.t_max))
    checked = 0
    for call in calls:
        with np.errstate(all="ignore"):
            result = exact_intersect(*call, far_gaps=far_gaps)
            known, gap, distance = result.known_at_index
            rows = np.flatnonzero(known)
            want = result.pair_geometry(rows, result.index[rows])
        assert bits(gap[rows]) == bits(want[0]) and bits(distance[rows]) == bits(want[1])
        assert np.isnan(gap[~known]).all() and (result.index[known] >= 0).all()
        checked += rows.size
    assert checked > 10_000
