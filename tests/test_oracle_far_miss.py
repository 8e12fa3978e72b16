"""The float64 gaps of far misses (harness/oracle/far_miss.py): the oracle's
``silhouette_gap`` and ``centre_distance`` with them (the default) and without
them (``far_gaps=False``, double-word for every pair, as before).

Checked: every other output (index, both rounded roots, validity masks,
``fallback_rays``) is bit-identical; a pair's gap or centre distance differs
only where the far-miss test holds, and there by at most the derived bounds
(below); against mpmath the float64 gap of a far miss is within
``GAP_BOUND_U u`` of the exact gap and its centre distance within
``CENTRE_DISTANCE_BOUND_U u``; every entrant's classification of every
shipped scene is the same either way. Corpora: tests/test_oracle.py's, the
adversarial batches of tests/test_oracle_prefilter.py (scales 1e-30..1e18,
float32 and float64, seeded hypothesis), and far misses built at the edge of
the test (line distance 1.1..30 radii, aimed at 1e-3..1 rad from the centre).

**Bound between the two.** The double-word gap ``fl(-fl(disc) / fl(a_f
fl(l_f + r)))`` (``exact._gap_and_distance``, ``l_f = fl(sqrt(fl(fl(cross2) /
a_f)))``, ``a_f`` the float64 ``d.d``) carries the roundings of ``disc``
(``u``), of ``cross2`` and ``a`` and the quotient and root in ``l_f`` (``2.5
u``, times ``L / (L + R)``), of the sum (``u``), of ``a_f`` and the product
(``2 u``) and of the quotient (``u``): ``7.5 u`` of the gap, plus the
double-word errors, at most ``52 u^2 M / |DISC|`` with ``M = A (2 |F|^2 +
R^2)`` (harness/oracle/prefilter.py), which is below ``2^-40 u`` for a far
miss (``|F| <= 10 G``, ``L >= 1.25 R``). So the two gaps differ by at most
``(GAP_BOUND_U + 8) u`` of either; the two centre distances (``1.5 u`` for
``fl(sqrt(fl(ff)))`` plus ``3.51 u``) by ``5.1 u``.

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import seed, settings

import harness.oracle.far_miss as far_miss
from harness.compare.classify import classify
from harness.compare.judge import precision_of
from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect, prefilter
from harness.rays import primary_rays
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from tests.conftest import SEED, SHIPPED_SCENES
from tests.test_oracle import adversarial_cases, random_cases
from tests.test_oracle_prefilter import (
    ADVERSARIAL_BATCHES,
    ADVERSARIAL_BATCHES_EXHAUSTIVE,
    PROPERTY,
    adversarial_batch,
    clipping_range,
    refused,
)

U = 2.0**-53
SAME = ("index", "t_float32", "t_float64", "valid_ray", "valid_sphere")
GAP_BETWEEN_U = far_miss.GAP_BOUND_U + 8.0
"""Largest difference of the float64 and the double-word gap of a far miss, in u of the double-word gap."""
CENTRE_DISTANCE_BETWEEN_U = 5.1
PREC_BITS = 1200
"""As tests/test_oracle.py: every product and sum of these inputs is exact in mpmath at this precision."""


def far_mask(o, d, c, r) -> np.ndarray:
    """(N, M) bool: the pairs that the far-miss test takes from float64, recomputed from the modules' functions."""
    o64, d64 = np.asarray(o, dtype=np.float64), np.asarray(d, dtype=np.float64)
    c64, r64 = np.asarray(c, dtype=np.float64).reshape(-1, 3), np.asarray(r, dtype=np.float64).reshape(-1)
    valid_ray = np.isfinite(o64).all(axis=1) & np.isfinite(d64).all(axis=1) & (np.abs(d64).max(axis=1) > 0)
    valid_sphere = np.isfinite(c64).all(axis=1) & np.isfinite(r64) & (r64 > 0)
    o64, d64 = np.where(valid_ray[:, None], o64, 0.0), np.where(valid_ray[:, None], d64, 1.0)
    o_cols, d_cols = np.ascontiguousarray(o64.T), np.ascontiguousarray(d64.T)
    a = prefilter.direction_norm2(d_cols)
    ray_tame = valid_ray & prefilter.tame(o64) & prefilter.tame(d64)
    sphere_tame = prefilter.tame(np.column_stack([c64, r64]))
    out = np.zeros((len(o64), len(r64)), dtype=bool)
    for k in np.flatnonzero(valid_sphere):
        terms = prefilter.pair_terms(o_cols, d_cols, a, c64[k], r64[k])
        out[:, k] = far_miss.far_misses(terms.cross2, a, terms.ff, r64[k], ray_tame & sphere_tame[k]).far
    return out


def check_against_double_word(o, d, c, r, tmin=0.0, tmax=math.inf, context="") -> int:
    """The assertions of the module docstring's first part; returns how many pairs were far misses."""
    if refused(o, d, c, r, tmin, tmax):
        return 0
    fast = exact_intersect(o, d, c, r, tmin, tmax)
    slow = exact_intersect(o, d, c, r, tmin, tmax, far_gaps=False)
    where = f"{context} seed={SEED}"
    for name in SAME:
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), f"{name} differs: {where}"
    assert fast.fallback_rays == slow.fallback_rays, where
    far = far_mask(o, d, c, r)
    for name, bound in (("silhouette_gap", GAP_BETWEEN_U), ("centre_distance", CENTRE_DISTANCE_BETWEEN_U)):
        x, y = getattr(fast, name), getattr(slow, name)
        differ = x.view(np.int64) != y.view(np.int64)
        assert not (differ & ~far).any(), f"{name} differs outside the far misses: {where}"
        err_u = np.abs(x[far] - y[far]) / (U * np.abs(y[far]))
        assert np.isfinite(x[far]).all() and (err_u <= bound).all(), \
            f"{name}: {err_u.max():.3g} u > {bound} u between float64 and double-word: {where}"
    assert (fast.silhouette_gap[far] > 0).all(), where
    return int(far.sum())


# --- float64 against double-word ------------------------------------------------------------------------------


def aimed_far_misses(rng, n: int, scale: float = 1.0, d_scale: float = 1.0):
    """Rays (float64) missing one sphere each at line distance 1.1..30 radii, their direction 1e-3..1 rad from the
    centre (sphere ahead or behind): both sides of the far-miss test, where its ``Delta / G`` term decides.
    Returns (origins, directions, centres, radii), one sphere per ray."""
    c = rng.uniform(-5, 5, (n, 3))
    r = 10 ** rng.uniform(-2, 0.5, n)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normal = np.cross(d, rng.normal(size=(n, 3)))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    line = r * 10 ** rng.uniform(math.log10(1.1), math.log10(30), n)
    along = line / np.tan(10 ** rng.uniform(-3, math.log10(1.5), n)) * rng.choice([-1.0, 1.0], n)
    o = c + line[:, None] * normal - along[:, None] * d
    return o * scale, d * d_scale, c * scale, r * scale


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_corpora_of_test_oracle(rng, dtype):
    """tests/test_oracle.py's corpora in one batch against all their spheres."""
    print(f"seed={SEED}")
    cases = [c for c in adversarial_cases(rng, 48) if c[0] != "extreme"] + random_cases(rng, 300)
    o = np.asarray([c[1] for c in cases], dtype=dtype)
    d = np.asarray([c[2] for c in cases], dtype=dtype)
    spheres = np.unique(np.concatenate([np.column_stack([c[3], c[4]]) for c in cases]).astype(dtype), axis=0)
    assert check_against_double_word(o, d, spheres[:, :3], spheres[:, 3], context=f"{dtype.__name__}") > 1000


@pytest.mark.parametrize("scale_exp,d_exp", [(0, 0), (-30, -6), (-30, 6), (18, 2), (12, 20)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_aimed_far_misses(dtype, scale_exp, d_exp):
    """The edge of the test, at the corners of the tested range (every ray against every sphere of the batch)."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, scale_exp + 100, d_exp + 100])
    o, d, c, r = (x.astype(dtype) for x in aimed_far_misses(rng, 300, 10.0**scale_exp, 10.0**d_exp))
    far = check_against_double_word(o, d, c, r, context=f"{dtype.__name__} 1e{scale_exp} |d| 1e{d_exp}")
    assert far > 0.5 * len(o) * len(r), far


def test_many_spheres_scene():
    """The shipped scene that motivated it (every other ray): most pairs are far misses."""
    scene = load_scene(DEFAULT_SCENES_DIR / "many_spheres" / SCENE_FILE)
    rays = primary_rays(scene.camera)
    c, r = scene.sphere_arrays()
    o, d = rays.origins[::2], rays.directions[::2]
    assert check_against_double_word(o, d, c, r, rays.t_min, rays.t_max) > 0.8 * len(o) * len(r)


def test_float64_outside_the_tame_window_keeps_double_word():
    """Inputs whose squares under- or overflow float64: no pair is a far miss, the gaps are the double-word ones;
    beyond 2^-200 or 2^200 the oracle refuses them."""
    rng = np.random.default_rng(SEED)
    for scale in (1e-200, 1e200):
        o, d, c, r = adversarial_batch(rng, np.float64, scale, 1.0, 8, 40)
        assert refused(o, d, c, r, 0.0, math.inf), scale
    for scale in (1e-70, 1e70):  # squares and products beyond float64's normal range, inputs inside the window
        o, d, c, r = adversarial_batch(rng, np.float64, scale, 1.0, 8, 40)
        with np.errstate(all="ignore"):
            assert check_against_double_word(o, d, c, r, context=f"scale {scale}") == 0


def _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays):
    """An adversarial batch of tests/test_oracle_prefilter.py plus a quarter as many aimed far misses."""
    dtype = np.dtype(dtype_name).type
    rng = np.random.default_rng([SEED, batch_seed])
    o, d, c, r = adversarial_batch(rng, dtype, 10.0**scale_exp, 10.0**d_exp, n_spheres, n_rays)
    extra = [x.astype(dtype) for x in aimed_far_misses(rng, n_rays // 4, 10.0**scale_exp, 10.0**d_exp)]
    o, d = np.concatenate([o, extra[0]]), np.concatenate([d, extra[1]])
    c, r = np.concatenate([c, extra[2]]), np.concatenate([r, extra[3]])
    tmin, tmax = clipping_range(rng, o, d, c, r, mode)
    check_against_double_word(o, d, c, r, tmin, tmax, context=f"{dtype_name} 1e{scale_exp} |d| 1e{d_exp} "
                              f"{len(r)} spheres [{tmin}, {tmax}] batch_seed={batch_seed}")


@seed(SEED)
@PROPERTY
@ADVERSARIAL_BATCHES
def test_adversarial_batches(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    print(f"seed={SEED}")
    _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays=80)


@pytest.mark.slow
@seed(SEED)
@settings(PROPERTY, max_examples=600)
@ADVERSARIAL_BATCHES_EXHAUSTIVE
def test_adversarial_batches_exhaustive(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    print(f"seed={SEED}")
    _check_batch(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed, n_rays=200)


# --- float64 against exact ------------------------------------------------------------------------------------


def exact_gap_and_distance(o, d, c, r):
    """Exact silhouette gap and centre distance of one pair (mpmath, PREC_BITS)."""
    mpmath.mp.prec = PREC_BITS
    f = [mpmath.mpf(float(oi)) - mpmath.mpf(float(ci)) for oi, ci in zip(o, c)]
    dd = [mpmath.mpf(float(di)) for di in d]
    x = [f[1] * dd[2] - f[2] * dd[1], f[2] * dd[0] - f[0] * dd[2], f[0] * dd[1] - f[1] * dd[0]]
    a = sum(di * di for di in dd)
    return mpmath.sqrt(sum(xi * xi for xi in x) / a) - mpmath.mpf(float(r)), mpmath.sqrt(sum(fi * fi for fi in f))


def far_errors_u(o, d, c, r):
    """(gap, centre distance) relative errors, in u, of the oracle's far-miss pairs against mpmath."""
    res = exact_intersect(o, d, c, r, 0.0, math.inf)
    far = np.argwhere(far_mask(o, d, c, r))
    gap_u, distance_u = [], []
    for i, k in far:
        gap, distance = exact_gap_and_distance(o[i], d[i], c[k], r[k])
        gap_u.append(float(abs(mpmath.mpf(float(res.silhouette_gap[i, k])) - gap) / (U * gap)))
        distance_u.append(float(abs(mpmath.mpf(float(res.centre_distance[i, k])) - distance) / (U * distance)))
    return np.array(gap_u), np.array(distance_u)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_far_miss_gaps_against_mpmath(dtype):
    """The claim itself: within GAP_BOUND_U u of the exact gap, CENTRE_DISTANCE_BOUND_U u of the exact distance."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 11])
    checked = 0
    for scale_exp, d_exp in ((0, 0), (-30, 3), (18, -2)):
        o, d, c, r = (x.astype(dtype) for x in aimed_far_misses(rng, 40, 10.0**scale_exp, 10.0**d_exp))
        gap_u, distance_u = far_errors_u(o, d, c, r)
        assert gap_u.size > 400, gap_u.size
        assert gap_u.max() <= far_miss.GAP_BOUND_U, (scale_exp, d_exp, gap_u.max())
        assert distance_u.max() <= far_miss.CENTRE_DISTANCE_BOUND_U, (scale_exp, d_exp, distance_u.max())
        checked += gap_u.size
    assert checked > 1500


def test_the_far_miss_test_is_needed(monkeypatch):
    """Sensitivity: without the ``Delta / G`` limit (K = 2^20) the corpus holds float64 gaps off by more than
    GAP_BOUND_U u, which the mpmath comparison sees: the test, not luck, keeps the bound."""
    claimed = far_miss.GAP_BOUND_U
    monkeypatch.setattr(far_miss, "GAP_BOUND_U", 2.0**20)
    rng = np.random.default_rng([SEED, 12])
    o, d, c, r = aimed_far_misses(rng, 40)
    gap_u, _ = far_errors_u(o, d, c, r)
    assert gap_u.max() > claimed, gap_u.max()


# --- the classification ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("scene_name", SHIPPED_SCENES)
def test_classification_unchanged_on_shipped_scenes(scene_name):
    """Every numpy entrant's verdicts (labels, band, ulp errors) on each shipped scene's camera rays are the same
    with the float64 gaps as with double-word ones."""
    scene = load_scene(DEFAULT_SCENES_DIR / scene_name / SCENE_FILE)
    rays = primary_rays(scene.camera)
    o, d = rays.origins[::2], rays.directions[::2]
    c, r = scene.sphere_arrays()
    args = (o, d, c, r, rays.t_min, rays.t_max)
    fast, slow = exact_intersect(*args), exact_intersect(*args, far_gaps=False)
    for name, entrant in INTERSECTORS.items():
        t, index = entrant(*args)
        verdicts = [classify(t, index, oracle, o, d, c, r, rays.t_min, precision=precision_of(t))
                    for oracle in (fast, slow)]
        for field in ("label", "in_band", "ulp_error"):
            assert getattr(verdicts[0], field).tobytes() == getattr(verdicts[1], field).tobytes(), (name, field)
