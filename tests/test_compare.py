"""Hit and image comparison, and the gate, on small synthetic cases."""

from __future__ import annotations

import tomllib
from pathlib import Path

import math

import numpy as np
import pytest

from harness import gate
from harness.compare.hits import (
    AGREE_HIT,
    AGREE_MISS,
    AMBIGUOUS,
    BOTH_WRONG,
    CUSTOM_WRONG,
    REFERENCE_WRONG,
    compare_hits,
)
from harness.compare.images import compare_images
from harness.plan import STAGES
from harness.rays import Rays
from harness.records import Hits, Render, Surface, t_precision
from harness.scene_file import parse_scene
from tests.conftest import MINIMAL_SCENE


def _scene(tmp_path, spheres):
    data = tomllib.loads(MINIMAL_SCENE)
    data["sphere"] = [{"center": c, "radius": r, "material": "red"} for c, r in spheres]
    data["camera"].update(width=len(spheres) and 1, height=1)
    return parse_scene(data, tmp_path / "c" / "scene.toml")


def _render(t, index):
    t, index = np.asarray(t, float), np.asarray(index, np.int32)
    n = np.tile([0.0, 0.0, 1.0], (len(t), 1))
    return Render(Hits(t, index), Surface(np.zeros((len(t), 3)), n), np.zeros((1, len(t), 3), np.float32))


def _compare(scene, rays, custom, reference):
    precision = t_precision(custom.hits.t_param)
    return compare_hits(scene, rays, custom, reference, precision=precision, thresholds=scene.gates[precision])


def test_three_way_arbitration(tmp_path):
    scene = _scene(tmp_path, [([0.0, 0.0, 0.0], 1.0), ([0.0, 0.0, -3.0], 1.0)])
    origins = np.float32([[0, 0, 5]] * 6 + [[-5, 1, 0]])
    directions = np.float32([[0, 0, -1]] * 4 + [[0, 5, -1], [0, 0, -1], [1, 0, 0]])
    rays = Rays(origins, directions, 0.0, np.inf)
    # exact answers: sphere 0 at t = 4 for the first four and the sixth; a miss; tangent at t = 5
    custom = _render([4, 4, np.inf, np.inf, np.inf, 7, np.inf], [0, 0, -1, -1, -1, 1, -1])
    reference = _render([4, np.inf, 4, np.inf, np.inf, 7, 5], [0, -1, 0, -1, -1, 1, 0])
    result = _compare(scene, rays, custom, reference)
    assert result.ray_class.tolist() == [AGREE_HIT, REFERENCE_WRONG, CUSTOM_WRONG, BOTH_WRONG, AGREE_MISS,
                                         BOTH_WRONG, AMBIGUOUS]
    m = result.metrics
    assert (m["custom_wrong"], m["reference_wrong"], m["both_wrong"], m["ambiguous"]) == (3, 3, 2, 1)
    # The per-ray t error map: exact on the rays whose sphere is the exact one, 0 where there is none.
    assert result.t_rel_err.tolist()[2:5] == [0.0, 0.0, 0.0] and result.t_rel_err[0] == 0.0
    assert m["custom false miss"] == 2 and m["custom wrong sphere"] == 1


def test_t_error_is_measured_against_the_exact_root(tmp_path):
    scene = _scene(tmp_path, [([0.0, 0.0, 0.0], 1.0)])
    rays = Rays(np.float32([[0, 0, 5]] * 2), np.float32([[0, 0, -1]] * 2), 0.0, np.inf)
    custom = _render([4.004, 4], [0, 0])
    result = _compare(scene, rays, custom, _render([4.004, 4.004], [0, 0]))
    assert np.isclose(result.metrics["t_rel_err_max"], 1e-3)
    assert result.metrics["t_rel_err_vs_reference_max"] > 0


def test_image_metrics_and_nonfinite():
    ref = np.zeros((2, 2, 3))
    custom = ref.copy()
    custom[0, 0] = [1e-5, 0, 0]      # within tolerance
    custom[0, 1] = [0.5, 0, 0]       # over
    custom[1, 0] = [np.nan, 0, 0]    # non-finite: over, never averaged away
    custom[1, 1] = [0.5, 0, 0]       # over, but a hit/miss pixel: counted apart
    disagree = np.array([[False, False], [False, True]])
    result = compare_images(custom, ref, hit_disagree=disagree, abs_tol=1e-4, rel_tol=1e-3)
    assert result.over_tolerance.tolist() == [[False, True], [True, False]]
    m = result.metrics
    assert m["pixels_over_tol"] == 2 and m["nonfinite_pixels"] == 1 and m["hit_mismatch_pixels"] == 1
    assert np.isnan(m["abs_err_max"])


def test_gate_verdict_and_worst():
    thresholds = dict(gate.DEFAULTS["f32"])
    ok = gate.evaluate({"custom_wrong": 0, "t_rel_err_p99": 1e-7}, thresholds)
    assert ok.passed and ok.failed_stages == ()
    bad = gate.evaluate({"custom_wrong": 3, "t_rel_err_p99": 2e-5, "pixel_fail_fraction": float("nan")}, thresholds)
    assert not bad.passed
    assert set(bad.failed_stages) == {"hits", "shading"}
    assert bad.worst.severity == float("inf")


def test_limits_and_reasons_are_per_precision():
    """A float64 entrant is held to float64's limits, with float64's reasons: a 1e-7 relative t error passes
    float32's limit and fails float64's."""
    metrics = {"t_rel_err_p99": 1e-7}
    f32 = gate.evaluate(metrics, gate.DEFAULTS["f32"], "f32")
    f64 = gate.evaluate(metrics, gate.DEFAULTS["f64"], "f64")
    assert f32.passed and not f64.passed
    assert f32.checks[0].reason == gate.BY_KEY["t_rel_err_p99_max"].reason
    assert f64.checks[0].reason == gate.BY_KEY["t_rel_err_p99_max"].f64_reason != f32.checks[0].reason


def test_every_threshold_has_its_own_reason_for_each_class():
    """A reason per key, not one text pasted under several (it is what the report shows beside each check),
    and float64's own where its default differs from float32's; every stage one the plan knows."""
    reasons = [t.reason for t in gate.THRESHOLDS]
    assert len(set(reasons)) == len(reasons), "two thresholds share one reason"
    for t in gate.THRESHOLDS:
        assert t.stage in STAGES, t.key
        if t.f64 is not None and t.f64 != t.default:
            assert t.f64_reason and t.f64_reason != t.reason, f"{t.key}: float64's default needs its own reason"


# --- mutants that once survived (issue 17): each channel, each statistic, each sign -------------------------


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_a_difference_in_one_channel_alone_is_over_tolerance(channel):
    """The pixel tolerance holds for every channel: an error in green or blue alone fails as red does."""
    reference = np.full((2, 3, 3), 0.5)
    custom = reference.copy()
    custom[1, 2, channel] += 0.1  # far over abs_tol + rel_tol * 0.5
    result = compare_images(custom, reference, hit_disagree=np.zeros((2, 3), dtype=bool), abs_tol=1e-3,
                            rel_tol=1e-3)
    assert result.over_tolerance.sum() == 1 and result.over_tolerance[1, 2], f"channel {channel}"
    assert result.metrics["pixels_over_tol"] == 1 and result.abs_err[1, 2] == pytest.approx(0.1)


def test_the_t_error_p99_is_the_99th_percentile_not_the_median():
    """t_rel_err_p99 from compare_hits against np.percentile of errors computed from the exact roots: a
    distribution whose median and 99th percentile differ by four orders of magnitude."""
    from harness.compare.hits import compare_hits
    from harness.oracle import exact_intersect
    from harness.rays import primary_rays

    scene = parse_scene(tomllib.loads(MINIMAL_SCENE), Path("minimal/scene.toml"))
    rays = primary_rays(scene.camera)
    centers, radii = scene.sphere_arrays()
    exact = exact_intersect(rays.origins, rays.directions, centers, radii, rays.t_min, rays.t_max)
    hit = exact.index >= 0
    rel = np.where(np.arange(len(rays)) % 10 == 0, 1e-3, 1e-7)  # 10 % of the rays far off: p99 is 1e-3
    t = np.where(hit, exact.t_float64 * (1 + rel), np.inf)
    render = Render(Hits(t, exact.index.copy()), None, None)
    metrics = compare_hits(scene, rays, render, render, precision="f64",
                           thresholds=scene.gates["f64"]).metrics
    errors = np.abs(t[hit] - exact.t_float64[hit]) / exact.t_float64[hit]
    assert metrics["t_rel_err_p99"] == pytest.approx(np.percentile(errors, 99), rel=1e-9)
    assert metrics["t_rel_err_p99"] > 100 * np.median(errors)


def test_a_flipped_normal_is_pi_off_not_exact():
    from harness.compare.hits import _angle

    n = np.array([[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]])
    assert np.allclose(_angle(n, -n), np.pi) and np.allclose(_angle(n, n), 0.0)


@pytest.mark.parametrize("low", [np.float16, np.float32, np.float64, np.longdouble])
def test_angles_are_float64_whatever_the_precision_of_either_side(low):
    """Unit vectors at 30 and 135 degrees to the x axis, one side in ``low`` precision: the angles in float64
    (an extended-precision side too: np.longdouble, 80-bit on x86-64 Linux), to that side's rounding."""
    from harness.compare.hits import _angle

    degrees = np.array([30.0, 135.0])
    rad = np.radians(degrees)
    a = np.array([[1.0, 0.0, 0.0]] * 2)
    b = np.stack([np.cos(rad), np.sin(rad), np.zeros(2)], axis=1)
    tol = 4 * float(np.finfo(low).eps)
    for first, second in ((a.astype(low), b), (a, b.astype(low))):
        angle = _angle(first, second)
        assert angle.dtype == np.float64, low
        assert np.allclose(angle, rad, rtol=0, atol=tol), (low, angle)


def test_exact_normals_are_the_outward_unit_normals_at_the_exact_hit():
    """Rays aimed at the centres of spheres of radii 2 and 0.5 (float32-exact inputs) hit where the normal is
    minus the unit direction, in closed form; seeded random rays aimed at points of the near side of a sphere
    get that point's unit normal (to the rounding of the float32 directions) and a norm of 1."""
    from harness.compare.hits import exact_normals
    from harness.oracle import exact_intersect
    from harness.records import Query

    seed = 17
    rng = np.random.default_rng(seed)
    centers = np.array([[0.0, 0.0, 10.0], [3.0, -1.0, 20.0]], np.float32)
    radii = np.array([2.0, 0.5], np.float32)
    origins = [[0.0, 0.0, 0.0], [1.0, 2.0, -3.0]]
    directions = [[0.0, 0.0, 1.0], [1.0, -1.5, 11.5]]  # along centre - origin: (0, 0, 10) and (2, -3, 23)
    expected = [[0.0, 0.0, -1.0], -np.array([2.0, -3.0, 23.0]) / np.sqrt(542.0)]
    u = rng.normal(size=(64, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u = u[u[:, 2] < -0.5]  # the side of sphere 0 that faces the origin (its silhouette is at -0.2)
    origins += [[0.0, 0.0, 0.0]] * len(u)
    directions += list(centers[0] + radii[0] * u)
    expected += list(u)
    query = Query(np.array(origins, np.float32), np.array(directions, np.float32), centers, radii, 0.0, np.inf)
    oracle = exact_intersect(query.origins, query.directions, centers, radii, query.tmin, query.tmax)
    assert list(oracle.index[:2]) == [0, 1] and (oracle.index[2:] == 0).all(), f"seed {seed}"
    rows = np.arange(len(origins))
    n = exact_normals(query, oracle, rows)
    assert np.allclose(n[:2], expected[:2], rtol=0, atol=1e-14), n[:2]
    assert np.allclose(n, expected, rtol=0, atol=1e-5), f"seed {seed}"
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, rtol=0, atol=1e-14), f"seed {seed}"


def test_image_metrics_in_closed_form_with_secondary_and_mitsuba_wrong_pixels():
    """A 2 x 3 image with hand-computed errors: every metric, the tolerance at its boundary (a difference equal
    to abs_tol + rel_tol |r| is within), mirror/glass pixels counted as the secondary stage's, and pixels where
    only Mitsuba's hit is wrong left out of the check and counted."""
    reference = np.full((2, 3, 3), 0.5)
    custom = reference.copy()
    abs_tol, rel_tol = 0.125, 0.25  # dyadic, so the boundary difference is exact: 0.125 + 0.25 * 0.5 = 0.25
    custom[0, 0, 1] += 0.25  # at the tolerance: within
    custom[0, 1] += 0.5  # over, a primary pixel
    custom[0, 2, 2] -= 0.375  # over, on a mirror: the secondary stage's
    custom[1, 0] += 1.0  # over, but Mitsuba's hit there is wrong: not judged
    custom[1, 2, 0] += 0.5  # over, a second primary pixel (primary and secondary counts differ)
    secondary = np.array([[False, False, True], [False, False, False]])
    mitsuba_wrong = np.array([[False, False, False], [True, False, False]])
    none = np.zeros((2, 3), dtype=bool)
    result = compare_images(custom, reference, hit_disagree=none, abs_tol=abs_tol, rel_tol=rel_tol,
                            secondary=secondary, reference_wrong=mitsuba_wrong)
    assert result.over_tolerance.tolist() == [[False, True, True], [False, False, True]]
    diff = np.abs(custom - reference)
    assert result.metrics == {
        "pixels": 6, "abs_err_max": 1.0, "abs_err_mean": diff.mean(), "rel_err_max": 1.0 / 0.5,
        "rmse": float(np.sqrt(np.mean(diff ** 2))), "nonfinite_pixels": 0, "pixels_over_tol": 3,
        "hit_mismatch_pixels": 0, "mitsuba_wrong_pixels": 1, "pixel_fail_fraction": 2 / 6,
        "secondary_fail_fraction": 1 / 6}
    assert result.abs_err.tolist() == [[0.25, 0.5, 0.375], [1.0, 0.0, 0.5]]
    plain = compare_images(custom, reference, hit_disagree=none, abs_tol=abs_tol, rel_tol=rel_tol)
    assert plain.metrics["pixels_over_tol"] == 4 and plain.metrics["pixel_fail_fraction"] == 4 / 6
    assert plain.metrics["mitsuba_wrong_pixels"] == 0 and "secondary_fail_fraction" not in plain.metrics
    dark = compare_images(custom * 0 + 0.002, np.zeros((2, 3, 3)), hit_disagree=none, abs_tol=1, rel_tol=1)
    assert dark.metrics["rel_err_max"] == pytest.approx(0.002 / 1e-2), "relative to at least RELATIVE_EPSILON"


def test_float32_images_are_compared_in_float64():
    rng = np.random.default_rng(20261220)
    reference = rng.uniform(0, 1, (3, 4, 3)).astype(np.float32)
    reference[0, 0] = 0.003  # below RELATIVE_EPSILON, which float32 would round
    custom = (reference + rng.normal(0, 1e-3, reference.shape)).astype(np.float32)
    args = {"hit_disagree": np.zeros((3, 4), dtype=bool), "abs_tol": 1e-3, "rel_tol": 1e-3}
    single = compare_images(custom, reference, **args)
    assert single.metrics == compare_images(custom.astype(np.float64), reference.astype(np.float64), **args).metrics


def test_images_of_other_shapes_are_refused_naming_both():
    with pytest.raises(ValueError, match=r"^image shapes differ: \(2, 2, 3\) vs \(2, 3, 3\)$"):
        compare_images(np.zeros((2, 2, 3)), np.zeros((2, 3, 3)), hit_disagree=np.zeros((2, 2), bool), abs_tol=1,
                       rel_tol=1)


def test_arbitration_of_the_two_verdicts_ray_by_ray():
    """arbitrate's rule, one ray per case: neither side wrong and the same answer agrees; neither wrong but
    different answers, or either side judged ambiguous or at the silhouette (alone), is ambiguous; a wrong
    side names itself."""
    from harness.compare.classify import Classification
    from harness.compare.hits import arbitrate
    from harness.records import AMBIGUOUS as AMBIG, CORRECT, FALSE_MISS, SILHOUETTE

    def side(labels):
        n = len(labels)
        return Classification(np.array(labels, np.int8), np.zeros(n), np.zeros(n, bool), np.full(n, np.nan))

    custom = side([CORRECT, CORRECT, AMBIG, CORRECT, CORRECT, FALSE_MISS, CORRECT, FALSE_MISS])
    mitsuba = side([CORRECT, CORRECT, CORRECT, SILHOUETTE, CORRECT, CORRECT, FALSE_MISS, FALSE_MISS])
    same = np.array([True, True, True, True, False, True, True, True])
    reference_hit = np.array([True, False, True, True, True, True, True, True])
    ray_class = arbitrate(custom, mitsuba, same, reference_hit)
    assert ray_class.tolist() == [AGREE_HIT, AGREE_MISS, AMBIGUOUS, AMBIGUOUS, AMBIGUOUS, CUSTOM_WRONG,
                                  REFERENCE_WRONG, BOTH_WRONG]
    assert ray_class.dtype == np.int8


def test_compare_hits_judges_with_the_given_tolerances_tiles_and_clock(tmp_path, monkeypatch):
    import harness.compare.hits as hits_module
    from harness.run_tiles import StageClock

    scene = _scene(tmp_path, [([0.0, 0.0, 0.0], 1.0)])
    rays = Rays(np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]]), 0.0, np.inf)
    seen, judge = {}, hits_module.judge_in_tiles

    def spy(query, answers, **options):
        seen.update(options)
        return judge(query, answers, **options)

    monkeypatch.setattr(hits_module, "judge_in_tiles", spy)
    thresholds = {**scene.gates["f64"], "ambiguity_band_ulps": 3.0, "silhouette_ulps_max": 7.0}
    clock = StageClock()
    compare_hits(scene, rays, _render([4.0], [0]), _render([4.0], [0]), precision="f64", thresholds=thresholds,
                 clock=clock, tile_rays=5)
    assert {k: seen[k] for k in ("band_ulps", "silhouette_ulps", "tile_rays")} == {
        "band_ulps": 3.0, "silhouette_ulps": 7.0, "tile_rays": 5}
    assert seen["clock"] is clock and "oracle" in clock.seconds


def test_trust_refuses_only_past_the_share_and_says_it_in_percent(tmp_path):
    """1 contradicted ray of 100 is the allowed 1 % (kept); 2 of 100 is over (refused, "2.0%")."""
    from harness.compare.hits import check_reference_trust
    from harness.errors import ReferenceStoreError

    scene = _scene(tmp_path, [([0.0, 0.0, 0.0], 1.0)])
    check_reference_trust(scene, 1, 100)
    with pytest.raises(ReferenceStoreError) as error:
        check_reference_trust(scene, 2, 100)
    assert "contradicts Mitsuba's hits on 2 of the 100 rays that either hits (2.0%; at most 1% allowed" in str(
        error.value)


def test_hit_metrics_against_closed_form_roots(tmp_path):
    """Rays along -z at offsets x onto a unit sphere at the origin: exact t = 5 - sqrt(1 - x^2). The custom side
    returns t (1 + e) with known e; Mitsuba the exact t in float32. Every hit metric follows from e by hand; a
    NaN t on a hit is counted as non-finite and a contract violation, and makes the t statistics NaN (never
    a silent pass)."""
    scene = _scene(tmp_path, [([0.0, 0.0, 0.0], 1.0)])
    x = np.array([0.0, 0.1, 0.2, 0.3])
    origins = np.stack([x, np.zeros(4), np.full(4, 5.0)], axis=1).astype(np.float32)
    rays = Rays(origins, np.float32([[0, 0, -1]] * 4), 0.0, np.inf)
    exact = 5.0 - np.sqrt(1.0 - origins[:, 0].astype(np.float64) ** 2)
    e = np.array([1e-6, 2e-6, 4e-6, 8e-6])
    reference = _render(exact.astype(np.float32).astype(np.float64), [0] * 4)
    m = _compare(scene, rays, _render(exact * (1 + e), [0] * 4), reference).metrics
    assert (m["rays"], m["hits_exact"], m["hits_custom"], m["hits_reference"]) == (4, 4, 4, 4)
    assert m["nonfinite_t"] == 0 and m["contract_violations"] == 0 and m["custom_wrong"] == 0
    assert m["ambiguous"] == 0 and m["ambiguous_fraction"] == 0.0
    assert m["t_rel_err_max"] == pytest.approx(8e-6, rel=1e-6)
    assert m["t_rel_err_mean"] == pytest.approx(e.mean(), rel=1e-6)
    assert m["t_rel_err_p99"] == pytest.approx(np.percentile(e, 99), rel=1e-6)
    ulps = e * exact / np.spacing(exact)
    assert m["t_ulp_err_max"] == pytest.approx(ulps.max(), rel=1e-3)
    assert m["t_ulp_err_median"] == pytest.approx(np.median(ulps), rel=1e-3)
    assert m["t_rel_err_vs_reference_max"] == pytest.approx(8e-6, rel=2e-2)
    assert 0 <= m["reference_t_ulp_err_max"] <= 0.5, "float32 rounding of the exact t: at most half an ulp"
    assert m["normals_from_entrant"] == 0 and m["oracle_fallback_rays"] == 0
    assert "Mitsuba correct" not in m and "custom correct" not in m and m["Mitsuba false miss"] == 0

    t = exact * (1 + e)
    t[3] = np.nan
    m = _compare(scene, rays, _render(t, [0] * 4), reference).metrics
    assert m["nonfinite_t"] == 1 and m["custom non-finite"] == 1 and m["contract_violations"] == 1
    assert np.isnan(m["t_rel_err_max"]) and np.isnan(m["t_rel_err_p99"])
    half = _render(list(exact[:2]) + [np.inf, np.inf], [0, 0, -1, -1])
    m = _compare(scene, rays, half, reference).metrics
    assert m["hits_custom"] == 2 and m["hits_reference"] == 4 and m["custom false miss"] == 2


@pytest.mark.parametrize("block_pixels", [1, 7, 13 * 5, 1 << 30])
def test_compare_images_in_row_blocks_gives_one_pass_bits(monkeypatch, block_pixels):
    """compare_images works in row blocks (its temporaries those of a block); every map and number is the same
    bits for any block size, NaN and inf included, and equals the closed forms on the whole image."""
    import harness.blocks

    seed = 20261220
    rng = np.random.default_rng(seed)
    shape = (29, 13, 3)
    reference = rng.random(shape).astype(np.float32)
    custom = reference + rng.normal(0, 1e-3, shape)
    custom[3, 4, 1], custom[7, 0, 2], custom[28, 12, 0] = np.nan, np.inf, -np.inf
    disagree, wrong = rng.random(shape[:2]) < 0.1, rng.random(shape[:2]) < 0.05
    monkeypatch.setattr(harness.blocks, "BLOCK", block_pixels)
    got = compare_images(custom, reference, hit_disagree=disagree, abs_tol=1e-3, rel_tol=1e-3,
                         reference_wrong=wrong)
    diff = np.abs(custom - reference.astype(np.float64))
    with np.errstate(invalid="ignore"):
        within = (diff <= 1e-3 + 1e-3 * np.abs(reference.astype(np.float64))).all(axis=2)
    finite = np.isfinite(custom).all(axis=2)
    np.testing.assert_array_equal(got.abs_err, diff.max(axis=2), err_msg=f"seed {seed}")
    np.testing.assert_array_equal(got.over_tolerance, ~finite | (~within & ~(disagree | wrong)))
    assert np.isnan(got.metrics["abs_err_max"]) and np.isnan(got.metrics["rel_err_max"])
    assert np.isnan(got.metrics["abs_err_mean"]) and np.isnan(got.metrics["rmse"])
    finite_only = np.where(np.isfinite(custom), custom, reference)
    clean = compare_images(finite_only, reference, hit_disagree=disagree, abs_tol=1e-3, rel_tol=1e-3)
    d = np.abs(finite_only - reference.astype(np.float64))
    # The means: each image row's sum (numpy's, of its own values), the rows added correctly rounded (fsum), so
    # that neither blocks nor a run's tiles of rows change a bit; within an ulp or two of numpy's whole mean.
    assert clean.metrics["abs_err_mean"] == math.fsum(d.sum(axis=(1, 2)).tolist()) / d.size, f"seed {seed}"
    assert clean.metrics["rmse"] == math.sqrt(math.fsum((d**2).sum(axis=(1, 2)).tolist()) / d.size)
    assert clean.metrics["abs_err_mean"] == pytest.approx(float(d.mean()), rel=1e-14)
    assert clean.metrics["rel_err_max"] == float((d / np.maximum(np.abs(reference.astype(np.float64)), 1e-2)).max())


def test_pixel_means_past_float64_range_are_inf():
    """Two image rows whose error sums are each finite (1e308) add up past float64's range: the mean is inf
    (what numpy's whole-image mean gave), not an OverflowError from math.fsum."""
    reference = np.zeros((2, 1, 3))
    custom = np.zeros((2, 1, 3))
    custom[:, 0, 0] = 1e308
    with np.errstate(over="ignore"):  # the squares (rmse) overflow as they should
        result = compare_images(custom, reference, hit_disagree=np.zeros((2, 1), bool), abs_tol=1, rel_tol=1)
    assert result.metrics["abs_err_mean"] == np.inf and result.metrics["abs_err_max"] == 1e308
