"""The z-test, moments, and convergence fits of harness.compare.stats on
synthetic Monte Carlo renders with known truth. Every random draw is seeded."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from harness.compare.stats import (
    ConvergenceFit,
    ZTestResult,
    _erfc,
    convergence_slope,
    expected_slope,
    sidak_alpha,
    z_test,
)
from harness.estimators import RunningMeanVar, mean_var_of_samples, moments_to_mean_var
from harness.report.figures import plot_convergence, write_pvalue_map
from tests.conftest import drawn_png

SEED = 20261213
SHAPE = (48, 64, 3)
TEST_SPP, REF_SPP = 64, 1024


def render(rng: np.random.Generator, truth: np.ndarray, sigma: np.ndarray, spp: int):
    """A synthetic unbiased render: the mean of ``spp`` Gaussian samples per
    pixel and channel (drawn as the mean's exact distribution) and the sample
    variance (sigma^2 chi2(spp - 1) / (spp - 1), its exact distribution)."""
    mean = truth + sigma / math.sqrt(spp) * rng.standard_normal(truth.shape)
    var = sigma ** 2 * rng.chisquare(spp - 1, truth.shape) / (spp - 1)
    return mean, var


def scene(rng: np.random.Generator):
    truth = rng.uniform(0.05, 1.0, SHAPE)
    sigma = rng.uniform(0.05, 0.5, SHAPE)
    return truth, sigma


def diff_std_err(sigma: np.ndarray) -> np.ndarray:
    return np.sqrt(sigma ** 2 / TEST_SPP + sigma ** 2 / REF_SPP)


def test_unbiased_renders_pass_over_seeds():
    failed_pixels = 0
    for k in range(20):
        rng = np.random.default_rng(SEED + k)
        truth, sigma = scene(rng)
        result = z_test(*render(rng, truth, sigma, TEST_SPP), TEST_SPP, *render(rng, truth, sigma, REF_SPP), REF_SPP)
        assert result.passed, f"seed {SEED + k}: pass_share {result.pass_share}"
        failed_pixels += int(result.failed.sum())
    # Family-wise alpha 0.01 per image for known variances; with variances
    # estimated from 64 samples the t tails give about 0.07 failing pixels per
    # image (measured over 300 seeds), far below the 0.25 % allowance.
    assert failed_pixels <= 5


def test_unbiased_renders_from_samples_pass():
    """End to end from per-sample images, estimated variances and all."""
    rng = np.random.default_rng(SEED)
    truth = rng.uniform(0.1, 1.0, (24, 32, 3))
    noise = rng.uniform(0.1, 1.0, (24, 32, 3))
    # Uniform (non-Gaussian) samples: mean truth, per-sample std noise.
    samples = lambda n: truth + noise * math.sqrt(12) * (rng.random((n, 24, 32, 3)) - 0.5)  # noqa: E731
    test = mean_var_of_samples(samples(32))
    ref = mean_var_of_samples(samples(512))
    result = z_test(test.mean, test.var, 32, ref.mean, ref.var, 512)
    assert result.passed
    assert result.pass_share >= 0.999


def test_local_bias_fails():
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test_mean, test_var = render(rng, truth, sigma, TEST_SPP)
    biased = rng.random(SHAPE[:2]) < 0.05
    # 6 standard errors of the difference in one channel of 5 % of the pixels.
    test_mean[..., 1] += np.where(biased, 6.0 * diff_std_err(sigma[..., 1]), 0.0)
    result = z_test(test_mean, test_var, TEST_SPP, *render(rng, truth, sigma, REF_SPP), REF_SPP)
    assert not result.passed
    assert result.pass_share < 0.99
    assert result.failed[biased].mean() > 0.5
    assert result.failed[~biased].sum() <= 1


def test_global_bias_fails():
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test_mean, test_var = render(rng, truth, sigma, TEST_SPP)
    test_mean += 8.0 * diff_std_err(sigma)
    result = z_test(test_mean, test_var, TEST_SPP, *render(rng, truth, sigma, REF_SPP), REF_SPP)
    assert not result.passed
    assert result.pass_share < 0.1


def test_nonfinite_test_pixels_fail():
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test_mean, test_var = render(rng, truth, sigma, TEST_SPP)
    ref_mean, ref_var = render(rng, truth, sigma, REF_SPP)
    test_mean[3, 4, 0] = np.nan
    test_mean[10, 11, 2] = np.inf
    test_var[20, 21, 1] = np.nan
    result = z_test(test_mean, test_var, TEST_SPP, ref_mean, ref_var, REF_SPP)
    for y, x in ((3, 4), (10, 11), (20, 21)):
        assert result.failed[y, x] and result.z[y, x] == np.inf and result.p_value[y, x] == 0.0
    assert result.nonfinite.sum() == 3
    metrics = result.metrics()
    assert metrics["nonfinite_pixels"] == 3.0 and metrics["failed_pixels"] >= 3.0
    # 3 of 3072 pixels is within the 0.25 % allowance; a larger share is not.
    assert result.passed
    test_mean[:8] = np.nan
    assert not z_test(test_mean, test_var, TEST_SPP, ref_mean, ref_var, REF_SPP).passed


def test_sidak_alpha_formula():
    assert sidak_alpha(0.01, 1) == pytest.approx(0.01, rel=1e-12)
    for pixels in (2, 100, 256 * 256, 4096 * 4096):
        assert sidak_alpha(0.01, pixels) == pytest.approx(1 - (1 - 0.01) ** (1 / pixels), rel=1e-9)
        # Family-wise level restored exactly.
        assert 1 - (1 - sidak_alpha(0.01, pixels)) ** pixels == pytest.approx(0.01, rel=1e-6)
    result = z_test(np.zeros((4, 5, 3)), np.ones((4, 5, 3)), 16, np.zeros((4, 5, 3)), np.ones((4, 5, 3)), 16)
    assert result.alpha_pixel == pytest.approx(1 - 0.99 ** (1 / 20), rel=1e-12)
    with pytest.raises(ValueError):
        sidak_alpha(0.0, 10)


def test_z_and_p_values_known():
    """One pixel, exact z; the p-value Šidák-combined over the 3 channels."""
    test_mean = np.array([[[1.0, 0.0, 0.0]]])
    ref_mean = np.zeros((1, 1, 3))
    var = np.full((1, 1, 3), 0.5)
    result = z_test(test_mean, var, 2, ref_mean, var, 2)
    # standard error sqrt(0.5/2 + 0.5/2) = sqrt(0.5); z = 1/sqrt(0.5)
    assert result.z[0, 0] == pytest.approx(math.sqrt(2.0))
    p1 = math.erfc(1.0)  # two-sided p of z = sqrt(2)
    assert result.p_value[0, 0] == pytest.approx(1 - (1 - p1) ** 3)
    # Mitsuba's form is the special case of an exact reference (ref_spp -> inf).
    mitsuba_z = abs(1.0 - 0.0) * math.sqrt(64 / max(0.5, 1e-4))
    near_exact = z_test(test_mean, var, 64, ref_mean, var, 10 ** 12)
    assert near_exact.z[0, 0] == pytest.approx(mitsuba_z, rel=1e-9)


def test_variance_floor_keeps_z_finite():
    zero = np.zeros((2, 2, 3))
    same = z_test(zero, zero, 8, zero, zero, 8)
    assert np.all(same.z == 0.0) and np.all(same.p_value == 1.0) and same.passed
    shifted = z_test(zero + 0.01, zero, 8, zero, zero, 8)
    # sqrt(1e-4/8 + 1e-4/8) = 0.005: z = 2
    assert np.allclose(shifted.z, 2.0)


def test_metrics_are_plain_floats():
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    result = z_test(*render(rng, truth, sigma, TEST_SPP), TEST_SPP, *render(rng, truth, sigma, REF_SPP), REF_SPP)
    assert isinstance(result, ZTestResult)
    metrics = result.metrics()
    assert {"pass_share", "failed_pixels", "alpha_pixel", "z_max", "min_p"} <= metrics.keys()
    assert all(type(v) is float for v in metrics.values())
    assert metrics["z_max"] == pytest.approx(float(result.z.max()))
    assert result.z.shape == result.p_value.shape == result.failed.shape == SHAPE[:2]


def test_shape_mismatch_raises():
    a, b = np.zeros((4, 4, 3)), np.zeros((4, 5, 3))
    with pytest.raises(ValueError, match=r"\(4, 4, 3\).*\(4, 5, 3\)"):
        z_test(a, a, 4, b, b, 4)
    with pytest.raises(ValueError, match="test_var"):
        z_test(a, np.zeros((4, 4)), 4, a, a, 4)
    with pytest.raises(ValueError, match="shapes differ"):
        moments_to_mean_var(a, b, 4)
    with pytest.raises(ValueError):
        mean_var_of_samples(np.zeros((4, 4, 3)))
    with pytest.raises(ValueError):
        convergence_slope([1, 2, 4], [1.0, 0.5])
    with pytest.raises(ValueError):
        z_test(a, a, 0, a, a, 4)


def test_moments_to_mean_var_matches_numpy(rng):
    samples = rng.gamma(2.0, 0.3, (37, 5, 6, 3))
    m1, m2 = samples.mean(axis=0), (samples ** 2).mean(axis=0)
    mean, var = moments_to_mean_var(m1, m2, 37)
    np.testing.assert_allclose(mean, samples.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(var, samples.var(axis=0, ddof=1), rtol=1e-9, atol=1e-14)
    got = mean_var_of_samples(samples)
    np.testing.assert_allclose(got.mean, samples.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(got.var, samples.var(axis=0, ddof=1), rtol=1e-12)


def test_moments_clip_negative_variance():
    m1 = np.full((1, 1, 3), 0.3, dtype=np.float32)
    m2 = m1 * m1 - np.float32(1e-7)  # cancellation leaves a tiny negative variance
    mean, var = moments_to_mean_var(m1, m2, 16)
    assert np.all(var == 0.0)
    with pytest.raises(ValueError):
        moments_to_mean_var(m1, m2, 1)


def test_running_mean_var_matches_numpy(rng):
    samples = 1e4 + rng.standard_normal((50, 3, 4, 3))  # large offset: no cancellation
    running = RunningMeanVar()
    for batch in (samples[:1], samples[1:17], samples[17:18][0], samples[18:]):
        running.add(batch)
    assert running.count == 50
    mean, var = running.result()
    np.testing.assert_allclose(mean, samples.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(var, samples.var(axis=0, ddof=1), rtol=1e-9)
    with pytest.raises(ValueError, match="shapes differ"):
        running.add(np.zeros((2, 3, 5, 3)))
    with pytest.raises(ValueError):
        RunningMeanVar().result()


def test_convergence_slope_unbiased():
    rng = np.random.default_rng(SEED)
    spp = 2 ** np.arange(2, 13)
    error = 0.7 / np.sqrt(spp) * np.exp(0.03 * rng.standard_normal(spp.size))
    fit = convergence_slope(spp, error)
    assert isinstance(fit, ConvergenceFit)
    assert abs(fit.slope - expected_slope) < 0.05
    assert fit.intercept == pytest.approx(math.log10(0.7), abs=0.05)
    assert fit.r2 > 0.99


def test_convergence_slope_of_monte_carlo_rmse():
    """RMSE of real sample means (uniform samples) against the truth."""
    rng = np.random.default_rng(SEED)
    truth = rng.uniform(0.0, 1.0, (32, 32, 3))
    spp = 2 ** np.arange(1, 10)
    rmse = []
    for n in spp:
        mean = (truth + (rng.random((n, 32, 32, 3)) - 0.5)).mean(axis=0)
        rmse.append(np.sqrt(np.mean((mean - truth) ** 2)))
    assert abs(convergence_slope(spp, rmse).slope - expected_slope) < 0.05


def test_convergence_slope_biased_plateaus():
    spp = 2 ** np.arange(10, 17)
    error = np.sqrt(0.1 ** 2 + 1.0 / spp)  # bias 0.1 dominates
    assert abs(convergence_slope(spp, error).slope) < 0.05


def test_convergence_slope_ignores_unusable_points():
    spp = np.array([0, 1, 4, 16, 64, 256])
    error = np.array([1.0, 1.0, 0.5, 0.0, np.nan, 1 / 16])
    fit = convergence_slope(spp, error)
    assert fit.slope == pytest.approx(-0.5, abs=1e-12)
    assert fit.r2 == pytest.approx(1.0)
    with pytest.raises(ValueError):
        convergence_slope([4, 4], [1.0, 0.5])


def test_plot_convergence_writes_png(tmp_path):
    spp = 2 ** np.arange(1, 9)
    path = tmp_path / "convergence.png"
    fits = plot_convergence(path, {"unbiased": (spp, 1 / np.sqrt(spp)),
                                   "biased": (spp, np.sqrt(0.01 + 1 / spp)),
                                   "one point": ([4], [0.5])})
    assert drawn_png(path)
    assert fits["unbiased"].slope == pytest.approx(-0.5) and "one point" not in fits


def test_write_pvalue_map_writes_png(tmp_path):
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test_mean, test_var = render(rng, truth, sigma, TEST_SPP)
    test_mean[:5] += 10 * diff_std_err(sigma[:5])
    test_mean[6, 6] = np.nan
    result = z_test(test_mean, test_var, TEST_SPP, *render(rng, truth, sigma, REF_SPP), REF_SPP)
    path = tmp_path / "pvalue.png"
    write_pvalue_map(path, result.p_value, result.alpha_pixel)
    assert drawn_png(path)


@pytest.mark.parametrize("failing,passes", [(10, True), (11, False)])
def test_the_z_test_at_its_allowance(failing, passes):
    """4000 pixels, ``failing`` of them far off: 10 is Mitsuba's 0.25 % allowance exactly and passes, one more
    fails, both in the z-test's own verdict and through the gate's mc_fail_fraction_max."""
    from harness import gate

    rng = np.random.default_rng(17)
    shape, spp = (40, 100, 3), 64
    reference = np.full(shape, 0.5)
    variance = np.full(shape, 0.01)
    test = reference + rng.normal(0.0, 1e-6, shape)  # every pixel well inside its noise
    test.reshape(-1, 3)[:failing] += 1.0  # z of about 80: far past any Sidak-corrected alpha
    result = z_test(test, variance, spp, reference, variance, spp)
    assert result.passed is passes, (failing, result.pass_share)
    fail_fraction = 1.0 - result.metrics()["pass_share"]
    assert fail_fraction == pytest.approx(failing / 4000, abs=1e-12)
    limit = {t.key: t.default_for("f32") for t in gate.THRESHOLDS}
    verdict = gate.evaluate({"mc_fail_fraction": fail_fraction}, limit)
    assert verdict.passed is passes, (failing, fail_fraction)


def test_metrics_record_every_value_of_the_test():
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test_mean, test_var = render(rng, truth, sigma, TEST_SPP)
    reference = render(rng, truth, sigma, REF_SPP)
    test_mean[2, 3] += 10 * diff_std_err(sigma[2, 3])
    result = z_test(test_mean, test_var, TEST_SPP, *reference, REF_SPP)
    assert result.metrics() == {
        "pixels": float(truth.shape[0] * truth.shape[1]), "pass_share": result.pass_share,
        "pass_fraction": result.pass_fraction, "failed_pixels": float(result.failed.sum()),
        "nonfinite_pixels": 0.0, "alpha_pixel": result.alpha_pixel, "z_max": float(result.z.max()),
        "min_p": float(result.p_value.min())}, f"seed {SEED}"
    assert 0.0 < result.metrics()["min_p"] < result.alpha_pixel and result.metrics()["z_max"] > 9
    test_mean[4, 4] = np.inf
    broken = z_test(test_mean, test_var, TEST_SPP, *reference, REF_SPP).metrics()
    assert broken["z_max"] == math.inf and broken["nonfinite_pixels"] == 1.0 and broken["min_p"] == 0.0
    empty = ZTestResult(np.zeros((0, 0)), np.zeros((0, 0)), 0.01, np.zeros((0, 0), bool), 1.0, True, 0.99,
                        np.zeros((0, 0), bool))
    assert empty.metrics()["z_max"] == 0.0 and empty.metrics()["min_p"] == 1.0, "no pixel: nothing significant"


def test_erfc_is_elementwise_and_keeps_the_shape():
    x = np.array([[0.0, 0.5, 1.0], [2.0, -1.0, 30.0]])
    values = _erfc(x)
    assert values.shape == (2, 3) and values.dtype == np.float64
    assert values.tolist() == [[math.erfc(v) for v in row] for row in x.tolist()]


def _images(shape=(4, 5, 3)):
    rng = np.random.default_rng(SEED)
    mean = rng.uniform(0.2, 1.0, shape)
    return mean, np.full(shape, 0.01), mean.copy(), np.full(shape, 0.01)


@pytest.mark.parametrize("change,message", [
    ({"alpha": 0.0}, "alpha must be in (0, 1), got 0.0"),
    ({"alpha": 1.0}, "alpha must be in (0, 1), got 1.0"),
    ({"alpha": 1.5}, "alpha must be in (0, 1), got 1.5"),
    ({"test_spp": 0}, "test_spp must be >= 1, got 0"),
    ({"ref_spp": 0}, "ref_spp must be >= 1, got 0"),
    ({"pass_fraction": -0.1}, "pass_fraction must be in [0, 1], got -0.1"),
    ({"pass_fraction": 1.5}, "pass_fraction must be in [0, 1], got 1.5"),
    ({"variance_floor": 0.0}, "variance_floor must be finite and > 0, got 0.0"),
    ({"variance_floor": math.inf}, "variance_floor must be finite and > 0, got inf"),
    ({"images": _images((0, 5, 3))}, "empty image: test_mean (0, 5, 3)"),
    ({"images": _images((4, 5, 0))}, "empty image: test_mean (4, 5, 0)"),
    ({"images": _images((20, 3))}, "expected (H, W, C) images, got test_mean (20, 3)"),
])
def test_bad_arguments_are_refused_by_name(change, message):
    change = dict(change)  # the parameter is shared by every run of the test in this process
    test_mean, test_var, ref_mean, ref_var = change.pop("images", _images())
    args = {"test_spp": 16, "ref_spp": 256, **change}
    spp = {k: args.pop(k) for k in ("test_spp", "ref_spp")}
    with pytest.raises(ValueError) as error:
        z_test(test_mean, test_var, spp["test_spp"], ref_mean, ref_var, spp["ref_spp"], **args)
    assert str(error.value) == message


@pytest.mark.parametrize("which", ["test_mean", "test_var", "ref_mean", "ref_var"])
def test_a_shape_mismatch_names_each_array(which):
    arrays = dict(zip(("test_mean", "test_var", "ref_mean", "ref_var"), _images()))
    arrays[which] = arrays[which][:, :4]
    with pytest.raises(ValueError) as error:
        z_test(arrays["test_mean"], arrays["test_var"], 16, arrays["ref_mean"], arrays["ref_var"], 256)
    shapes = ", ".join(f"{name} {(4, 4, 3) if name == which else (4, 5, 3)}" for name in arrays)
    assert str(error.value) == f"shapes differ: {shapes}"


def test_pass_fraction_takes_its_bounds_and_spp_one_is_a_sample():
    images = _images()
    assert z_test(images[0], images[1], 1, images[2], images[3], 1, pass_fraction=0.0).passed
    assert z_test(images[0], images[1], 1, images[2], images[3], 1, pass_fraction=1.0).passed
    assert sidak_alpha(0.5, 1) == pytest.approx(0.5)
    with pytest.raises(ValueError, match=r"^tests must be >= 1, got 0$"):
        sidak_alpha(0.01, 0)


def test_p_is_the_two_sided_normal_tail_of_z():
    """A difference of z standard errors, z the two-sided level-``alpha`` quantile, has p = alpha (one pixel,
    one channel: alpha_pixel = alpha), and a tiny step past it fails; a far one has p = 0."""
    test_mean, test_var, ref_mean, ref_var = _images((1, 1, 1))
    spp, floor = 4, 1e-4
    alpha = 0.01
    # |difference| = z * standard error, with z the level's two-sided quantile: p = alpha exactly (one pixel,
    # one channel, so alpha_pixel = alpha).
    z = math.sqrt(2.0) * _erfcinv(alpha)
    std_err = math.sqrt(2 * max(0.01, floor) / spp)
    at_level = ref_mean + z * std_err * (1 + 1e-9)
    result = z_test(at_level, test_var, spp, ref_mean, ref_var, spp, alpha=alpha)
    assert result.p_value[0, 0] == pytest.approx(alpha, rel=1e-6) and result.alpha_pixel == pytest.approx(alpha)
    assert result.p_value[0, 0] < alpha and result.failed[0, 0]
    far = z_test(ref_mean + 100.0, test_var, spp, ref_mean, ref_var, spp)
    assert far.p_value[0, 0] == 0.0 and far.failed.all()


def _erfcinv(p: float) -> float:
    """Inverse of math.erfc by bisection (the tests need no SciPy)."""
    low, high = 0.0, 10.0
    for _ in range(200):
        mid = (low + high) / 2
        low, high = (mid, high) if math.erfc(mid) > p else (low, mid)
    return (low + high) / 2


def test_float32_inputs_are_tested_in_float64():
    """Renders arrive as float32: the statistic is computed in float64 whatever the inputs' type."""
    rng = np.random.default_rng(SEED)
    truth, sigma = scene(rng)
    test = [a.astype(np.float32) for a in render(rng, truth, sigma, TEST_SPP)]
    ref = [a.astype(np.float32) for a in render(rng, truth, sigma, REF_SPP)]
    single = z_test(*test, TEST_SPP, *ref, REF_SPP)
    double = z_test(*(a.astype(np.float64) for a in test), TEST_SPP, *(a.astype(np.float64) for a in ref), REF_SPP)
    assert np.array_equal(single.z, double.z) and np.array_equal(single.p_value, double.p_value), f"seed {SEED}"


def test_non_finite_and_huge_inputs_fail_their_pixels_without_a_warning():
    """NaN, infinite and overflowing pixels are verdicts (they fail), not numpy warnings in a CI log."""
    test_mean, test_var, ref_mean, ref_var = _images()
    test_mean[0, 0, 0], test_var[1, 1, 1] = np.nan, np.inf
    test_mean[2, 2, 2] = ref_mean[2, 2, 2] = np.inf  # inf - inf: an invalid operation
    test_mean[3, 3] = 1e308  # the squared terms overflow
    test_var[3, 4] = 1e308
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = z_test(test_mean, test_var, 16, ref_mean, ref_var, 256)
    assert result.failed[0, 0] and result.failed[1, 1] and result.failed[2, 2] and result.failed[3, 3]
    assert result.nonfinite.sum() == 3 and np.isinf(result.z[:3, :3].diagonal()).all()


def _exact_least_squares(lx, ly) -> tuple[float, float, float]:
    """Slope, intercept and r2 of the least-squares line through ``(lx, ly)`` in exact rational arithmetic on
    the given floats (an independent computation: no rounding, no numpy), rounded once at the end."""
    from fractions import Fraction

    xs, ys = [Fraction(float(v)) for v in lx], [Fraction(float(v)) for v in ly]
    n = len(xs)
    mx, my = sum(xs) / n, sum(ys) / n
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    intercept = my - slope * mx
    ss_res = sum((y - intercept - slope * x) ** 2 for x, y in zip(xs, ys))
    ss_tot = sum((y - my) ** 2 for y in ys)
    return float(slope), float(intercept), float(1 - ss_res / ss_tot)


@pytest.mark.parametrize("amplitude,power", [(0.7, -0.5), (3.0, -1.0), (1e-4, -0.25), (2.0, 0.5)])
def test_convergence_slope_of_an_exact_power_law(amplitude, power):
    """error = A spp^s is the line log10(error) = log10(A) + s log10(spp): slope s, intercept log10(A), r2 1."""
    spp = np.array([1, 2, 4, 8, 16, 64, 256, 1024])
    fit = convergence_slope(spp, amplitude * spp.astype(np.float64) ** power)
    assert fit.slope == pytest.approx(power, rel=1e-12)
    assert fit.intercept == pytest.approx(math.log10(amplitude), rel=1e-12, abs=1e-12)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("seed,spp", [(SEED, 2 ** np.arange(0, 13)),  # log10 errors spread over decades
                                      (SEED + 1, np.array([1, 2, 4, 8, 16]))])  # SS_tot under 1
def test_convergence_slope_of_noisy_errors_is_the_least_squares_line(seed, spp):
    """Slope, intercept and r2 against numpy.polyfit on the log10 values and the squared correlation
    coefficient (r2 of a straight-line least-squares fit), and against exact rational arithmetic."""
    rng = np.random.default_rng(seed)
    error = 0.7 * spp ** -0.5 * 10 ** (0.1 * rng.standard_normal(spp.size))
    lx, ly = np.log10(spp.astype(np.float64)), np.log10(error)
    fit = convergence_slope(spp, error)
    slope, intercept = np.polyfit(lx, ly, 1)
    r2 = np.corrcoef(lx, ly)[0, 1] ** 2
    assert 0.5 < r2 < 0.999, f"seed {seed}: the case must be neither a perfect nor a useless fit"
    assert fit.slope == pytest.approx(slope, rel=1e-10), f"seed {seed}"
    assert fit.intercept == pytest.approx(intercept, rel=1e-10), f"seed {seed}"
    assert fit.r2 == pytest.approx(r2, rel=1e-10), f"seed {seed}"
    assert (fit.slope, fit.intercept, fit.r2) == pytest.approx(_exact_least_squares(lx, ly), rel=1e-12)


@pytest.mark.parametrize("seed", range(SEED, SEED + 5))
def test_convergence_slope_is_accurate_far_from_one_sample_and_unit_error(seed):
    """A converged plateau at 1e6..1e9 spp and error about 1e-12: the log values are far from 0 and their
    spread is tiny, so only a fit centred on the means keeps the slope's digits (an uncentred sum cancels);
    against exact rational arithmetic on the same log10 values."""
    rng = np.random.default_rng(seed)
    spp = np.geomspace(1e6, 1e9, 7)
    error = 1e-12 * (1 + 1e-6 * rng.standard_normal(spp.size))
    slope, intercept, _ = _exact_least_squares(np.log10(spp), np.log10(error))
    fit = convergence_slope(spp, error)
    assert fit.slope == pytest.approx(slope, rel=1e-12, abs=0), f"seed {seed}"  # the slope is about 1e-7
    assert fit.intercept == pytest.approx(intercept, rel=1e-12), f"seed {seed}"


@pytest.mark.parametrize("error", [0.1, 0.3, 0.7, 0.123, 2.5, 1.0, 1e-9])
@pytest.mark.parametrize("points", [2, 3, 5, 7, 10])
def test_equal_errors_are_a_flat_exact_fit(error, points):
    """All errors equal: log10(error) = log10(error) + 0 log10(spp) exactly (SS_res = SS_tot = 0), so
    slope 0, intercept log10(error) and r2 1, whether or not the mean of the equal log10 values rounds."""
    fit = convergence_slope(2 ** np.arange(points), np.full(points, error))
    assert (fit.slope, fit.intercept, fit.r2) == (0.0, float(np.log10(error)), 1.0), (error, points)


def test_two_points_and_spp_one_make_a_fit():
    """Two usable points are enough; spp = 1 is usable (log10 1 = 0: its error is 10**intercept)."""
    fit = convergence_slope([1, 4], [1.0, 0.5])
    assert fit.slope == pytest.approx(-0.5, rel=1e-15)
    assert fit.intercept == 0.0 and fit.r2 == 1.0
    fit = convergence_slope([1, 100], [1.0, 10.0])  # log10 errors exactly 1 apart
    assert (fit.slope, fit.intercept, fit.r2) == (0.5, 0.0, 1.0)
    fit = convergence_slope([0, 1, 16, 32], [1.0, 0.8, math.inf, 0.2])  # 1 and 32 are left
    assert fit.slope == pytest.approx(math.log10(0.2 / 0.8) / math.log10(32), rel=1e-12)
    assert fit.intercept == pytest.approx(math.log10(0.8), rel=1e-12)


def test_float32_inputs_are_fitted_in_float64():
    """float32 spp and errors are fitted as the float64 numbers they hold (not in float32's 7 digits)."""
    rng = np.random.default_rng(SEED)
    spp = (2 ** np.arange(1, 12)).astype(np.float32)
    error = (0.3 / np.sqrt(spp) * np.exp(0.05 * rng.standard_normal(spp.size))).astype(np.float32)
    double = convergence_slope(spp.astype(np.float64), error.astype(np.float64))
    for args in ((spp, error), (spp, error.astype(np.float64)), (spp.astype(np.float64), error)):
        single = convergence_slope(*args)
        assert (single.slope, single.intercept, single.r2) == (double.slope, double.intercept, double.r2)


@pytest.mark.parametrize("spp,error,message", [
    ([1, 2, 4], [1.0, 0.5], "spp and error must be 1-D of the same length: spp (3,), error (2,)"),
    ([1], [1.0, 0.5], "spp and error must be 1-D of the same length: spp (1,), error (2,)"),
    ([[1, 2], [4, 8]], [[1.0, 0.7], [0.5, 0.35]],
     "spp and error must be 1-D of the same length: spp (2, 2), error (2, 2)"),
    (4, 1.0, "spp and error must be 1-D of the same length: spp (), error ()"),
    ([4, 4], [1.0, 0.5], "need at least 2 points with distinct positive spp and positive finite error, "
                         "got 2 usable of 2"),
    ([1, 2, 4], [1.0, 0.0, math.nan], "need at least 2 points with distinct positive spp and positive finite "
                                      "error, got 1 usable of 3"),
    ([0, -2, math.inf, 8], [1.0, 1.0, 1.0, -1.0], "need at least 2 points with distinct positive spp and "
                                                  "positive finite error, got 0 usable of 4"),
    ([], [], "need at least 2 points with distinct positive spp and positive finite error, got 0 usable of 0"),
])
def test_convergence_slope_refuses_with_its_reason(spp, error, message):
    with pytest.raises(ValueError) as raised:
        convergence_slope(spp, error)
    assert str(raised.value) == message


def test_predict_is_the_fitted_power_law():
    """predict(spp) = 10**intercept * spp**slope, at spp = 1 (10**intercept) and beyond, for ints, floats and
    float32 alike (computed in float64), keeping the input's shape."""
    fit = ConvergenceFit(slope=-0.37, intercept=0.42, r2=1.0)
    spp = [1, 2, 3, 10, 64, 1000, 123456]
    expected = [10 ** 0.42 * s ** -0.37 for s in spp]
    assert fit.predict(1) == pytest.approx(10 ** 0.42, rel=1e-15)
    np.testing.assert_allclose(fit.predict(spp), expected, rtol=1e-14)
    np.testing.assert_allclose(fit.predict(np.array(spp, dtype=np.float64)), expected, rtol=1e-14)
    single = fit.predict(np.array(spp, dtype=np.float32))
    assert single.dtype == np.float64
    np.testing.assert_allclose(single, expected, rtol=1e-14)
    assert fit.predict(np.array([[4, 16], [64, 256]])).shape == (2, 2)
    fitted = convergence_slope([1, 10, 100], [2.0, 2.0 * 10 ** -0.5, 0.2])
    np.testing.assert_allclose(fitted.predict([1, 10, 100, 1000]), [2.0, 2.0 * 10 ** -0.5, 0.2, 2.0 * 10 ** -1.5],
                               rtol=1e-12)
