"""The float64 prefilter of the exact oracle (harness/oracle/prefilter.py) changes
nothing: with and without it every output (index, both rounded roots, the
silhouette gaps and centre distances, validity masks, ``fallback_rays``) is
bit-identical, on the adversarial and random corpora of tests/test_oracle.py,
on the shipped ``many_spheres`` scene, and on seeded property tests over
near-silhouette rays, 1e-30..1e18 scales in float32 and float64, float32
subnormals, many spheres and tmin/tmax clipping. A skipped pair never has an
exact root in range (checked against the rational solver), and the identity
test is shown to catch a prefilter that skips too much.

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

import harness.oracle.prefilter as prefilter
from harness.oracle import exact_intersect, rational
from harness.oracle.exact import check_range
from harness.rays import primary_rays
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from tests.conftest import SEED
from tests.test_oracle import adversarial_cases, random_cases

FIELDS = ("index", "t_float32", "t_float64", "silhouette_gap", "centre_distance", "valid_ray", "valid_sphere")


def first_difference(with_filter, without) -> str | None:
    """Where two oracle results differ bit for bit (None if nowhere)."""
    for name in FIELDS:
        x, y = getattr(with_filter, name), getattr(without, name)
        if x.dtype != y.dtype or x.shape != y.shape:
            return f"{name}: {x.dtype}{x.shape} against {y.dtype}{y.shape}"
        differ = x.view(np.uint8).reshape(x.shape + (-1,)) != y.view(np.uint8).reshape(y.shape + (-1,))
        where = np.argwhere(differ.any(axis=-1))
        if where.size:
            at = tuple(where[0])
            return f"{name}{list(at)}: {x[at]!r} with the prefilter, {y[at]!r} without ({len(where)} differ)"
    if with_filter.fallback_rays != without.fallback_rays:
        return f"fallback_rays: {with_filter.fallback_rays} with the prefilter, {without.fallback_rays} without"
    return None


def assert_identical(origins, directions, centers, radii, tmin, tmax, context=""):
    args = (origins, directions, centers, radii, tmin, tmax)
    if refused(*args):
        return
    difference = first_difference(exact_intersect(*args), exact_intersect(*args, prefilter=False))
    assert difference is None, f"{context} seed={SEED}: {difference}"


def refused(origins, directions, centers, radii, tmin, tmax) -> bool:
    """Inputs outside the oracle's proven range: exact_intersect refuses them with a ValueError (checked)."""
    try:
        check_range(origins, directions, centers, radii, tmin, tmax)
    except ValueError:
        with pytest.raises(ValueError, match="exact_intersect: "):
            exact_intersect(origins, directions, centers, radii, tmin, tmax)
        return True
    return False


# --- the existing corpora -------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_corpora_ray_by_ray(rng, dtype):
    """Each case of tests/test_oracle.py's corpora (tangent, surface, far, huge,
    touching, concentric, extreme, random) alone."""
    print(f"seed={SEED}")
    for name, o, d, centers, radii, tmin in adversarial_cases(rng, 150) + random_cases(rng, 300):
        o, d, centers, radii = (np.asarray(x, dtype=dtype) for x in (o, d, centers, radii))
        assert_identical(o[None], d[None], centers, radii, tmin, np.inf, context=name)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_corpora_against_all_their_spheres(rng, dtype):
    """All rays of the corpora in one batch against the union of their spheres
    (many spheres, many near-silhouette pairs, one exactly duplicated sphere), with tmin 0 and 0.5."""
    print(f"seed={SEED}")
    cases = [c for c in adversarial_cases(rng, 48) if c[0] != "extreme"] + random_cases(rng, 300)
    o = np.asarray([c[1] for c in cases], dtype=dtype)
    d = np.asarray([c[2] for c in cases], dtype=dtype)
    spheres = np.unique(np.concatenate([np.column_stack([c[3], c[4]]) for c in cases]).astype(dtype), axis=0)
    spheres = np.concatenate([spheres[::2], spheres[:1]])  # the last one repeats the first: exact ties
    for tmin in (0.0, 0.5):
        assert_identical(o, d, spheres[:, :3], spheres[:, 3], tmin, np.inf,
                         context=f"{len(o)} rays x {len(spheres)} spheres")


def test_many_spheres_scene():
    """The scene that motivated the prefilter: 120 spheres, its own camera rays (every third)."""
    scene = load_scene(DEFAULT_SCENES_DIR / "many_spheres" / SCENE_FILE)
    rays = primary_rays(scene.camera)
    centers, radii = scene.sphere_arrays()
    assert_identical(rays.origins[::3], rays.directions[::3], centers, radii, rays.t_min, rays.t_max)


# --- seeded property tests ------------------------------------------------------------------------------------


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _nudge(x, rng, ulps: int):
    """Move each component by up to ``ulps`` units in the last place of its own dtype."""
    steps = rng.integers(-ulps, ulps + 1, x.shape)
    return (x + steps * np.spacing(x)).astype(x.dtype)


def adversarial_batch(rng, dtype, scale: float, d_scale: float, n_spheres: int, n_rays: int):
    """Spheres (random, plus a concentric and a touching pair and a huge one) and rays: random,
    aimed inside a sphere, tangent within a few ulps, starting on a surface, and leaving a sphere
    behind them. Coordinates scaled by ``scale``, directions by ``d_scale``."""
    centers = rng.uniform(-5, 5, (n_spheres, 3))
    radii = rng.uniform(0.1, 2.0, n_spheres)
    centers[:2], radii[:2] = centers[0], [1.0, 1.0 + 1e-5]              # concentric
    centers[2:4], radii[2:4] = [[-1.0, 7.0, 0.0], [1.0, 7.0, 0.0]], 1.0    # touching
    centers[4], radii[4] = [0.0, -1e3, 0.0], 1e3 - 6.0                      # huge ground
    which = rng.integers(0, n_spheres, n_rays)
    c, r = centers[which], radii[which]
    normal = _unit(rng.normal(size=(n_rays, 3)))
    tangent = _unit(np.cross(normal, rng.normal(size=(n_rays, 3))))
    kind = rng.integers(0, 5, n_rays)
    o = rng.uniform(-10, 10, (n_rays, 3))
    d = rng.normal(size=(n_rays, 3))
    aim = c + 0.9 * r[:, None] * rng.uniform(-1, 1, (n_rays, 3)) / np.sqrt(3)
    o[kind == 1] = o[kind == 1] + 10 * _unit(o[kind == 1])
    d[kind == 1] = (aim - o)[kind == 1]
    touch = c + r[:, None] * normal
    o[kind == 2] = (touch - rng.uniform(0.5, 20, n_rays)[:, None] * tangent)[kind == 2]
    d[kind == 2] = tangent[kind == 2]
    o[kind == 3] = touch[kind == 3]
    o[kind == 4] = (c + (r[:, None] * rng.uniform(1.0, 3.0, (n_rays, 1))) * normal)[kind == 4]
    d[kind == 4] = normal[kind == 4] * rng.choice([-1.0, 1.0], (n_rays, 1))[kind == 4]
    o = (o * scale).astype(dtype)
    d = (_unit(d) * d_scale * 10 ** rng.uniform(-1, 1, (n_rays, 1))).astype(dtype)
    o[kind == 2] = _nudge(o[kind == 2], rng, 4)   # tangent within a few ulps, either side
    d[kind == 2] = _nudge(d[kind == 2], rng, 2)
    return o, d, (centers * scale).astype(dtype), (radii * scale).astype(dtype)


def clipping_range(rng, o, d, centers, radii, mode: str) -> tuple[float, float]:
    """``tmin``, ``tmax``: open, from 0, or cut through the float64 roots of the batch
    (some exactly at a root, some a few ulps beside one)."""
    if mode == "open":
        return 0.0, math.inf
    f = o.astype(np.float64)[:, None, :] - centers.astype(np.float64)[None]
    d64 = d.astype(np.float64)
    a = np.einsum("ij,ij->i", d64, d64)[:, None]
    b = np.einsum("ijk,ik->ij", f, d64)
    with np.errstate(invalid="ignore"):
        disc = b * b - a * (np.einsum("ijk,ijk->ij", f, f) - radii.astype(np.float64) ** 2)
        roots = np.concatenate([((-b - np.sqrt(disc)) / a).ravel(), ((-b + np.sqrt(disc)) / a).ravel()])
    roots = roots[np.isfinite(roots)]
    if roots.size == 0:
        return 0.0, math.inf
    picks = [float(np.nextafter(x, x + rng.integers(-2, 3))) for x in rng.choice(roots, 2)]
    lo, hi = min(picks), max(picks)
    if mode == "tmin":
        return lo, math.inf
    return (0.0, hi) if mode == "tmax" else (lo, hi)


DTYPES = st.sampled_from(["float32", "float64"])
MODES = st.sampled_from(["open", "tmin", "tmax", "both"])
ADVERSARIAL_BATCHES = given(DTYPES, st.integers(-30, 18), st.integers(-6, 6), st.integers(6, 24), MODES,
                            st.integers(0, 2**32 - 1))
"""Draws (dtype name, scale exponent, |d| exponent, spheres, clipping mode, batch seed) of an adversarial batch."""
ADVERSARIAL_BATCHES_EXHAUSTIVE = given(DTYPES, st.integers(-30, 18), st.integers(-6, 20), st.integers(6, 64), MODES,
                                       st.integers(0, 2**32 - 1))
"""The same over a wider range of directions and sphere counts (the slow tests)."""


def _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays):
    dtype = np.dtype(dtype_name).type
    rng = np.random.default_rng([SEED, batch_seed])
    o, d, c, r = adversarial_batch(rng, dtype, 10.0**scale_exp, 10.0**d_exp, n_spheres, n_rays)
    tmin, tmax = clipping_range(rng, o, d, c, r, mode)
    context = f"{dtype_name} scale 1e{scale_exp} |d| 1e{d_exp} {n_spheres} spheres {mode} [{tmin}, {tmax}] " \
              f"batch_seed={batch_seed}"
    assert_identical(o, d, c, r, tmin, tmax, context=context)


PROPERTY = settings(max_examples=40, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@seed(SEED)
@PROPERTY
@ADVERSARIAL_BATCHES
def test_identical_on_adversarial_batches(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    print(f"seed={SEED}")
    _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays=80)


@pytest.mark.slow
@seed(SEED)
@settings(PROPERTY, max_examples=600)
@ADVERSARIAL_BATCHES_EXHAUSTIVE
def test_identical_on_adversarial_batches_exhaustive(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    print(f"seed={SEED}")
    _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays=200)


@pytest.mark.parametrize("scale_exp,d_exp", [(-30, -6), (-30, 6), (18, 2), (12, 20), (0, 0)])
@pytest.mark.parametrize("dtype_name", ["float32", "float64"])
def test_identical_at_the_extremes_of_the_range(dtype_name, scale_exp, d_exp):
    """The corners of the tested range (coordinates 1e-30..1e18, |d| up to 1e20), open and clipped."""
    print(f"seed={SEED}")
    for mode in ("open", "both"):
        _check_batch(dtype_name, scale_exp, d_exp, 12, mode, batch_seed=(scale_exp + 100) * 100 + d_exp + 50, n_rays=60)


def test_float32_subnormal_and_extreme_values():
    """float32 subnormal radii and coordinates, the largest float32 coordinates, zero components."""
    tiny = np.float32(1e-42)   # subnormal
    big = np.float32(1e37)
    o = np.float32([[0, 0, 10 * tiny], [tiny, 0, 40 * tiny], [0, 0, big], [0, 3 * tiny, 0], [1e-38, 0, 0]])
    d = np.float32([[0, 0, -1], [0, tiny, -1e20], [0, 1e-3, -1], [1, 0, 0], [-1, 1e-30, 0]])
    c = np.float32([[0, 0, 0], [tiny, tiny, 0], [0, 0, -big], [0, 0, 0]])
    r = np.float32([3 * tiny, tiny, big, 2 * tiny])
    for tmin, tmax in ((0.0, math.inf), (1e-40, 1e38), (5.0, math.inf)):
        assert_identical(o, d, c, r, tmin, tmax)


def test_float64_outside_the_tame_window_is_kept():
    """float64 inputs whose squares under- or overflow: every pair stays a candidate, results identical (and
    beyond 2^-200 or 2^200 the oracle refuses them: its double-word bounds are not proven there)."""
    rng = np.random.default_rng(SEED)
    for scale in (1e-200, 1e200):
        o, d, c, r = adversarial_batch(rng, np.float64, scale, 1.0, 8, 40)
        assert refused(o, d, c, r, 0.0, math.inf), scale
    for scale in (1e-60, 1e60):
        o, d, c, r = adversarial_batch(rng, np.float64, scale, 1.0, 8, 40)
        with np.errstate(all="ignore"):
            assert_identical(o, d, c, r, 0.0, math.inf, context=f"scale {scale}")
        ray_tame = prefilter.tame(o) & prefilter.tame(d)
        assert not (ray_tame.any() and prefilter.tame(np.column_stack([c, r])).any()), scale


# --- the prefilter itself -------------------------------------------------------------------------------------


def test_tame_window():
    """Every finite float32 is tame (its smallest subnormal and largest value included); float64 beyond is not."""
    f32 = np.finfo(np.float32)
    edge = [prefilter.TAME_MIN, prefilter.TAME_MAX, 0.0, -0.0, -1.5, float(f32.smallest_subnormal), float(f32.max)]
    assert prefilter.tame(np.array([edge])).all()
    for bad in (prefilter.TAME_MIN / 2, prefilter.TAME_MAX * 2, 5e-324, np.inf, np.nan):
        assert not prefilter.tame(np.array([[1.0, bad, 0.0]])).any(), bad


def test_a_sphere_outside_the_tame_window_keeps_every_ray():
    """The prefilter's float64 bounds hold only inside the tame window: a sphere outside it (radius 1e-200, or
    centre 1e200) sends every valid ray to the double-word root pass, even rays that miss it by far."""
    rng = np.random.default_rng([SEED, 8])
    o_cols, d_cols = rng.uniform(-1, 1, (3, 9)) + [[0], [0], [10]], rng.uniform(-1, 1, (3, 9))
    a = prefilter.direction_norm2(d_cols)
    ray_tame = prefilter.tame(o_cols.T) & prefilter.tame(d_cols.T)
    for center, radius in ((np.array([40.0, 0, 0]), 1e-200), (np.array([1e200, 0, 0]), 1.0)):
        sphere_tame = bool(prefilter.tame(np.append(center, radius)[None])[0])
        kept = prefilter.candidate_rays(o_cols, d_cols, a, ray_tame, center, radius, 0.0, math.inf, sphere_tame)
        assert not sphere_tame and kept.tolist() == list(range(9)), (center, radius, kept)
    kept = prefilter.candidate_rays(o_cols, d_cols, a, ray_tame, np.array([40.0, 0, 0]), 1e-3, 0.0, math.inf, True)
    assert kept.size == 0, "the same rays miss a tame sphere there by far: all skipped"


def _skipped_pairs(o, d, c, r, tmin, tmax):
    """(ray, sphere) pairs that the prefilter skips."""
    o64, d64 = o.astype(np.float64), d.astype(np.float64)
    o_cols, d_cols = np.ascontiguousarray(o64.T), np.ascontiguousarray(d64.T)
    a = prefilter.direction_norm2(d_cols)
    ray_tame = prefilter.tame(o64) & prefilter.tame(d64)
    out = []
    for k in range(len(r)):
        center, radius = c[k].astype(np.float64), np.float64(r[k])
        sphere_tame = bool(prefilter.tame(np.append(center, radius)[None])[0])
        kept = prefilter.candidate_rays(o_cols, d_cols, a, ray_tame, center, radius, tmin, tmax, sphere_tame)
        out += [(i, k) for i in np.setdiff1d(np.arange(len(o)), kept)]
    return out


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_skipped_pairs_have_no_exact_root_in_range(dtype):
    """The claim itself, against exact rational arithmetic: a skipped pair has no root in [tmin, tmax]."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 7])
    checked = 0
    for scale_exp, mode in ((0, "open"), (-30, "both"), (18, "tmin"), (3, "tmax")):
        o, d, c, r = adversarial_batch(rng, dtype, 10.0**scale_exp, 1.0, 8, 60)
        tmin, tmax = clipping_range(rng, o, d, c, r, mode)
        bound = Fraction(10**400) if math.isinf(tmax) else Fraction(tmax)
        pairs = _skipped_pairs(o, d, c, r, tmin, tmax)
        for i, k in pairs[::3]:
            assert rational.near_root(o[i], d[i], c[k], r[k], Fraction(tmin), bound) is None, (i, k, mode)
            checked += 1
    assert checked > 100


def test_prefilter_skips_most_pairs_of_many_spheres():
    """Of 120 spheres a camera ray can touch only a few: most pairs must skip the root pass."""
    scene = load_scene(DEFAULT_SCENES_DIR / "many_spheres" / SCENE_FILE)
    rays = primary_rays(scene.camera)
    c, r = scene.sphere_arrays()
    o, d = rays.origins[::37], rays.directions[::37]
    skipped = len(_skipped_pairs(o, d, c, r, rays.t_min, rays.t_max))
    assert skipped > 0.9 * len(o) * len(r), skipped


def test_identity_check_catches_a_prefilter_that_skips_too_much(monkeypatch):
    """Sensitivity: a distance factor below zero skips pairs that do hit, and the comparison sees it."""
    monkeypatch.setattr(prefilter, "DISTANCE_FACTOR", -2.0**-8)
    rng = np.random.default_rng(SEED)
    o, d, c, r = adversarial_batch(rng, np.float32, 1.0, 1.0, 8, 200)
    args = (o, d, c, r, 0.0, math.inf)
    assert first_difference(exact_intersect(*args), exact_intersect(*args, prefilter=False)) is not None
