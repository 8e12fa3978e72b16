"""Statistics for comparing noisy (Monte Carlo) renders honestly.

A Monte Carlo render is an estimate: two correct renders of the same scene
differ pixel by pixel by noise, so a fixed per-pixel tolerance
(:mod:`harness.compare.images`) either fails correct renders or passes wrong
ones. This module asks instead whether the difference is *larger than the
noise explains*:

- :func:`z_test`: a per-pixel two-sample z-test with a Šidák correction over
  the pixels, the image passing when enough pixels pass, modelled on
  Mitsuba 3's own render tests (``src/render/tests/test_renders.py``) and on
  ``mitsuba.python.testing.RenderingRegressionTest``;
- the per-pixel mean and per-sample variance the test needs come from
  :mod:`harness.estimators`;
- :func:`convergence_slope`: the log-log slope of an error against the sample
  count (about -1/2 for the RMSE of an unbiased estimator; a plateau, slope
  near 0, means bias).

The figures that leave the evidence (the convergence plot, the p-value map)
are drawn by :mod:`harness.report.figures`.

Units: means are in the image's units (linear radiance); variances are
*per-sample* variances, in radiance squared; ``z`` is dimensionless (standard
errors of the difference); p-values and significance levels are
probabilities.

The normal distribution is taken from :func:`math.erfc` (SciPy is not a
dependency).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.estimators import check_same_shapes, check_spp

MITSUBA_VARIANCE_FLOOR = 1e-4
"""Floor of the per-sample variance (radiance^2) in Mitsuba's z statistic,
``dr.maximum(ref_var, 1e-4)`` in ``RenderingRegressionTest.run``."""

MITSUBA_ALPHA = 0.01
"""Family-wise significance level of Mitsuba's render tests (``significance_level``)."""

MITSUBA_PASS_FRACTION = 0.9975
"""Share of pixels that must pass in Mitsuba's render tests (``pixel_success_rate``)."""

expected_slope = -0.5
"""Log-log slope of the RMSE of an unbiased Monte Carlo estimator against the
sample count: RMSE = sigma / sqrt(spp)."""


def _erfc(x: np.ndarray) -> np.ndarray:
    """Element-wise complementary error function, ``math.erfc``."""
    x = np.asarray(x, dtype=np.float64)
    return np.frompyfunc(math.erfc, 1, 1)(x).astype(np.float64).reshape(x.shape)


def sidak_alpha(alpha: float, tests: int) -> float:
    """Per-test significance level that keeps the family-wise level at ``alpha``
    over ``tests`` independent tests: ``1 - (1 - alpha)^(1/tests)`` (Šidák 1967),
    computed as ``-expm1(log1p(-alpha) / tests)`` so it stays accurate when
    ``alpha / tests`` is tiny. Mitsuba's render tests use it over the pixels."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if tests < 1:
        raise ValueError(f"tests must be >= 1, got {tests}")
    return float(-math.expm1(math.log1p(-alpha) / tests))


# --------------------------------------------------------------------------- z-test


@dataclass(frozen=True)
class ZTestResult:
    """Outcome of :func:`z_test`. Per-pixel arrays are (H, W)."""

    z: np.ndarray
    """(H, W) largest |z| over the channels, in standard errors of the
    difference of the two means; ``inf`` where an input is not finite."""
    p_value: np.ndarray
    """(H, W) two-sided p-value of the pixel, Šidák-combined over its channels."""
    alpha_pixel: float
    """Per-pixel significance level, Šidák-corrected over the pixels."""
    failed: np.ndarray
    """(H, W) bool: ``p_value < alpha_pixel``, or an input is not finite."""
    pass_share: float
    """Share of pixels that pass, in [0, 1]."""
    passed: bool
    """``pass_share >= pass_fraction``."""
    pass_fraction: float
    """The share of passing pixels that was required."""
    nonfinite: np.ndarray
    """(H, W) bool: some channel of some input is NaN or infinite."""

    def metrics(self) -> dict[str, float]:
        """Plain floats for ``results.json`` and the gate. ``z_max`` is ``inf``
        when a pixel is not finite (its z is infinite)."""
        pixels = self.z.size
        return {
            "pixels": float(pixels),
            "pass_share": float(self.pass_share),
            "pass_fraction": float(self.pass_fraction),
            "failed_pixels": float(np.count_nonzero(self.failed)),
            "nonfinite_pixels": float(np.count_nonzero(self.nonfinite)),
            "alpha_pixel": float(self.alpha_pixel),
            "z_max": float(self.z.max()) if pixels else 0.0,
            "min_p": float(self.p_value.min()) if pixels else 1.0,
        }


def z_test(test_mean: np.ndarray, test_var: np.ndarray, test_spp: int,
           ref_mean: np.ndarray, ref_var: np.ndarray, ref_spp: int, *,
           alpha: float = MITSUBA_ALPHA, pass_fraction: float = MITSUBA_PASS_FRACTION,
           variance_floor: float = MITSUBA_VARIANCE_FLOOR) -> ZTestResult:
    """Two-sample z-test, pixel by pixel, of a noisy test render against a noisy
    reference: is their difference explained by their noise?

    Inputs are (H, W, C) arrays (C = 3 for RGB): the per-pixel means of the two
    renders (linear radiance) and their per-sample variances (radiance^2, e.g.
    from :func:`moments_to_mean_var`), and the sample counts per pixel
    ``test_spp`` and ``ref_spp``.

    Statistic, per pixel and channel::

        z = |test_mean - ref_mean| / sqrt(max(test_var, floor) / test_spp
                                          + max(ref_var, floor) / ref_spp)

    the difference of the two means in units of its own standard error: the
    variance of a difference of independent means is the sum of their
    variances, ``var / spp`` each. Mitsuba's own tests
    (``src/render/tests/test_renders.py`` and
    ``mitsuba.python.testing.RenderingRegressionTest.run``) compute
    ``z = |mean - ref| * sqrt(spp / max(ref_var, 1e-4))``: the reference is taken
    as exact, its noise ignored, with the test's spp and the reference's
    per-sample variance. The harness knows both sides' variances, so it uses the
    variance of the difference; with ``ref_spp >> test_spp`` the two agree.
    ``floor`` (``variance_floor``, radiance^2, Mitsuba's 1e-4) keeps ``z``
    finite where a side has zero variance (a deterministic pixel, the
    background); it is absolute, so on very dim images it dominates and the test
    loses power.

    Channels: a pixel's ``z`` is the largest over its channels, and its p-value
    is Šidák-combined over the C channels,
    ``p = 1 - (1 - erfc(z_max / sqrt(2)))^C``, so the pixel's false-fail
    probability is at most the per-pixel level. Channels of a render are
    correlated (the same paths carry all three), so a chi-square sum of the
    squared z (which assumes independent channels) would be miscalibrated, and a
    per-channel count (Mitsuba counts passing channel values and divides by 3)
    tests 3 hypotheses per pixel at the one-test level. With a two-sided test on
    jointly normal channels, Šidák's inequality holds for any correlation, so
    the max with this correction is valid (conservative when correlated) and a
    fault in a single channel is not diluted.

    Pixels: ``alpha_pixel = 1 - (1 - alpha)^(1 / pixels)`` (Šidák, as Mitsuba),
    so a correct render has at most an ``alpha`` chance of *any* failing pixel;
    a pixel fails when ``p < alpha_pixel``, and the image passes when the share
    of passing pixels is at least ``pass_fraction`` (Mitsuba: 99.75 %), which
    tolerates a few outliers (fireflies) while a bias over more than
    ``1 - pass_fraction`` of the image fails. A pixel with a NaN or infinity in
    any input fails (``z = inf``, ``p = 0``).

    The variances are estimates, so at low spp ``z`` follows a Student t more
    than a normal and the nominal ``alpha_pixel`` is optimistic in the far
    tail; ``pass_fraction`` absorbs the few extra failures this causes.

    Raises ``ValueError`` on shape mismatches (naming the shapes), on sample
    counts below 1, or on levels outside their ranges.
    """
    check_same_shapes(test_mean=test_mean, test_var=test_var, ref_mean=ref_mean, ref_var=ref_var)
    if np.ndim(test_mean) != 3:
        raise ValueError(f"expected (H, W, C) images, got test_mean {np.shape(test_mean)}")
    test_spp = check_spp("test_spp", test_spp, 1)
    ref_spp = check_spp("ref_spp", ref_spp, 1)
    if not 0.0 <= pass_fraction <= 1.0:
        raise ValueError(f"pass_fraction must be in [0, 1], got {pass_fraction}")
    if not (variance_floor > 0.0 and math.isfinite(variance_floor)):
        raise ValueError(f"variance_floor must be finite and > 0, got {variance_floor}")

    height, width, channels = np.shape(test_mean)
    pixels = height * width
    if pixels == 0 or channels == 0:
        raise ValueError(f"empty image: test_mean {np.shape(test_mean)}")
    alpha_pixel = sidak_alpha(alpha, pixels)

    tm, tv, rm, rv = (np.asarray(a, dtype=np.float64) for a in (test_mean, test_var, ref_mean, ref_var))
    nonfinite = ~(np.isfinite(tm) & np.isfinite(tv) & np.isfinite(rm) & np.isfinite(rv)).all(axis=2)

    with np.errstate(invalid="ignore", over="ignore"):
        std_err = np.sqrt(np.maximum(tv, variance_floor) / test_spp + np.maximum(rv, variance_floor) / ref_spp)
        z_channel = np.abs(tm - rm) / std_err
        z = np.where(nonfinite, np.inf, z_channel.max(axis=2))

    p_channel = _erfc(z / math.sqrt(2.0))  # two-sided p of the largest channel; erfc(inf) = 0
    # 1 - (1 - p)^C, accurate for tiny p; in [0, 1] with no clip: p_channel is in [0, 1] (z >= 0, erfc(0) = 1
    # exactly), so the log is in [-inf, 0] and -expm1 of it in [0, 1].
    with np.errstate(divide="ignore"):
        p_value = -np.expm1(channels * np.log1p(-p_channel))

    failed = (p_value < alpha_pixel) | nonfinite
    pass_share = float(1.0 - np.count_nonzero(failed) / pixels)
    return ZTestResult(z=z, p_value=p_value, alpha_pixel=alpha_pixel, failed=failed,
                       pass_share=pass_share, passed=bool(pass_share >= pass_fraction),
                       pass_fraction=float(pass_fraction), nonfinite=nonfinite)


# --------------------------------------------------------------------------- convergence


@dataclass(frozen=True)
class ConvergenceFit:
    """Least-squares line ``log10(error) = intercept + slope * log10(spp)``,
    i.e. ``error ~ 10**intercept * spp**slope``. The slope does not depend on
    the base of the logarithm; the intercept is the base-10 log of the fitted
    error at one sample per pixel."""

    slope: float
    intercept: float
    r2: float
    """Coefficient of determination of the fit in log-log space (1 for a
    perfect power law)."""

    def predict(self, spp) -> np.ndarray:
        """Fitted error at ``spp``."""
        return 10.0 ** (self.intercept + self.slope * np.log10(np.asarray(spp, dtype=np.float64)))


def convergence_slope(spp, error) -> ConvergenceFit:
    """Ordinary least-squares fit of ``log10(error)`` against ``log10(spp)``.

    For the RMSE of an unbiased estimator, ``RMSE = sigma / sqrt(spp)``, so
    the slope is about :data:`expected_slope` (-1/2); a biased estimator's error
    levels off at its bias, and the slope over the plateau tends to 0. Points
    where ``spp`` or ``error`` is not positive and finite are ignored (an exact
    zero error has no logarithm). ``r2`` is ``1 - SS_res / SS_tot`` in log-log
    space (1 when all the errors are equal: a flat line, slope 0, fitted exactly).

    Raises ``ValueError`` if the shapes differ or fewer than two usable points
    with distinct ``spp`` remain.
    """
    x = np.asarray(spp, dtype=np.float64)
    y = np.asarray(error, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape:
        raise ValueError(f"spp and error must be 1-D of the same length: spp {x.shape}, error {y.shape}")
    usable = np.isfinite(x) & (x > 0) & np.isfinite(y) & (y > 0)
    lx, ly = np.log10(x[usable]), np.log10(y[usable])
    if lx.size < 2 or np.ptp(lx) == 0.0:
        raise ValueError(f"need at least 2 points with distinct positive spp and positive finite error, "
                         f"got {int(usable.sum())} usable of {x.size}")
    if np.ptp(ly) == 0.0:
        # Equal errors are a flat line fitted exactly (SS_res = SS_tot = 0). Not left to the sums below: the
        # mean of n equal values need not round to that value, and then residuals as large as the deviations
        # from it leave r2 near 0.
        return ConvergenceFit(slope=0.0, intercept=float(ly.max()), r2=1.0)
    mx, my = lx.mean(), ly.mean()
    slope = float(np.sum((lx - mx) * (ly - my)) / np.sum((lx - mx) ** 2))
    intercept = float(my - slope * mx)
    residual = ly - (intercept + slope * lx)
    # SS_tot > 0 (no guard): the log errors are not all equal, so the largest deviation from their mean is at
    # least half their spread, and distinct log10 values of floats are at least 6e-33 apart (a nonzero one is
    # at least 4.8e-17 from 0, log10(1 - 2**-53)): its square does not underflow.
    ss_res, ss_tot = float(np.sum(residual ** 2)), float(np.sum((ly - my) ** 2))
    return ConvergenceFit(slope=slope, intercept=intercept, r2=1.0 - ss_res / ss_tot)
