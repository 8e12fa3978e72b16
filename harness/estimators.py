"""Sample estimators, below both renderers and the judge: the per-pixel mean
and per-sample variance of Monte Carlo samples, and the convergence study's
sample counts and noise-corrected error.

- :func:`mean_var_from_sums`: from running sums, as both renderers accumulate;
- :func:`moments_to_mean_var`: from Mitsuba's ``moment`` integrator;
- :func:`mean_var_of_samples` and :class:`RunningMeanVar`: from samples held
  at once or streamed in batches;
- :func:`ladder` and :func:`noise_corrected_rmse`: the convergence study. The
  error of an estimate at ``k`` samples per pixel is measured against the
  stored high-spp reference mean, whose own noise (``ref_var / ref_spp`` per
  pixel) is subtracted from the mean squared error, so that the curve shows
  the estimate's error and not the reference's:
  ``error(k) = sqrt(max(MSE_k - mean(ref_var) / ref_spp, 0))``. For an
  unbiased estimator it falls as ``k^-1/2``; a plateau means bias.

Units: means are in the image's units (linear radiance); variances are
*per-sample* variances, in radiance squared.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def check_same_shapes(**arrays: np.ndarray) -> None:
    shapes = {name: np.shape(a) for name, a in arrays.items()}
    if len(set(shapes.values())) > 1:
        listed = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
        raise ValueError(f"shapes differ: {listed}")


def check_spp(name: str, spp: int, minimum: int) -> int:
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)):
        raise ValueError(f"{name} must be an integer sample count, got {spp!r}")
    if spp < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {spp}")
    return int(spp)


class MeanVar(NamedTuple):
    """Per-pixel sample mean and unbiased per-sample variance (ddof = 1)."""

    mean: np.ndarray
    var: np.ndarray


def mean_var_from_sums(total: np.ndarray, total_sq: np.ndarray, count: int) -> MeanVar:
    """Mean and unbiased per-sample variance of ``count`` samples from their
    running sum and sum of squares (float64), as both renderers accumulate them:
    ``mean = S1 / n``, ``var = max(S2 / n - mean^2, 0) * n / (n - 1)`` (0 for one sample)."""
    mean = total / count
    variance = np.clip(total_sq / count - mean**2, 0, None) * (count / (count - 1) if count > 1 else 0.0)
    return MeanVar(mean, variance)


def moments_to_mean_var(first_moment: np.ndarray, second_moment: np.ndarray, spp: int) -> MeanVar:
    """Mean and unbiased per-sample variance from the first and second raw
    moments per pixel, as Mitsuba's ``moment`` integrator writes them (its
    output channels are the inner integrator's ``E[x]`` then ``E[x^2]``; with
    RGB, ``img[..., 0:3]`` and ``img[..., 3:6]``)::

        mean = m1
        var  = (m2 - m1^2) * spp / (spp - 1),   clipped at 0

    the sample variance with Bessel's correction (``numpy.var(ddof=1)``).
    ``RenderingRegressionTest.render_reference`` uses ``m2 - m1^2`` without the
    factor, negligible at its 8192 spp. Units: ``mean`` as the image,
    ``var`` its square. The factor assumes equal sample weights (a box
    reconstruction filter, every sample in its own pixel); wider filters weight
    samples unequally and the effective count is smaller. Inputs are taken to
    float64, but ``m2 - m1^2`` cancels where the variance is small against
    ``m1^2``, so moments stored in float32 carry a variance error of about
    ``6e-8 m1^2``. Clipping removes the negative values that cancellation
    leaves; NaN stays NaN (and fails :func:`harness.compare.stats.z_test`).

    Raises ``ValueError`` if the shapes differ or ``spp < 2``.
    """
    check_same_shapes(first_moment=first_moment, second_moment=second_moment)
    spp = check_spp("spp", spp, 2)
    m1 = np.asarray(first_moment, dtype=np.float64)
    m2 = np.asarray(second_moment, dtype=np.float64)
    var = np.clip((m2 - m1 * m1) * (spp / (spp - 1)), 0.0, None)
    return MeanVar(m1.copy(), var)


def mean_var_of_samples(samples: np.ndarray) -> MeanVar:
    """Per-pixel mean and unbiased per-sample variance (``ddof = 1``) of
    ``samples`` of shape (spp, H, W, C), one image per sample, as the custom
    renderer produces them. Computed in float64 with NumPy's two-pass
    ``mean``/``var``. Raises ``ValueError`` unless ``samples`` has 4 axes and
    at least 2 samples."""
    s = np.asarray(samples, dtype=np.float64)
    if s.ndim != 4:
        raise ValueError(f"samples must be (spp, H, W, C), got {s.shape}")
    if s.shape[0] < 2:
        raise ValueError(f"need at least 2 samples per pixel for a variance, got samples {s.shape}")
    return MeanVar(s.mean(axis=0), s.var(axis=0, ddof=1))


class RunningMeanVar:
    """Streaming per-pixel mean and variance over batches of samples, for a
    renderer that cannot hold all its samples at once.

    Each batch (k, H, W, C) is reduced to its count, mean and sum of squared
    deviations ``M2`` and merged with the running totals by the pairwise update
    of Chan, Golub and LeVeque (1979), Welford's (1962) update generalised to
    batches::

        delta = mean_b - mean_a,  n = n_a + n_b
        mean  = mean_a + delta n_b / n
        M2    = M2_a + M2_b + delta^2 n_a n_b / n

    which avoids the cancellation of ``E[x^2] - E[x]^2``. The variance is
    ``M2 / (n - 1)``, per sample, in the image's units squared.
    """

    def __init__(self) -> None:
        self.count = 0
        self._mean: np.ndarray | None = None
        self._m2: np.ndarray | None = None

    def add(self, samples: np.ndarray) -> None:
        """Add a batch (k, H, W, C), or one sample (H, W, C). Raises
        ``ValueError`` if its image shape differs from earlier batches'."""
        s = np.asarray(samples, dtype=np.float64)
        if s.ndim == 3:
            s = s[np.newaxis]
        if s.ndim != 4:
            raise ValueError(f"samples must be (k, H, W, C) or (H, W, C), got {np.shape(samples)}")
        if self._mean is not None and s.shape[1:] != self._mean.shape:
            raise ValueError(f"shapes differ: batch image {s.shape[1:]}, earlier {self._mean.shape}")
        n_b = s.shape[0]
        if n_b == 0:
            return
        mean_b = s.mean(axis=0)
        m2_b = ((s - mean_b) ** 2).sum(axis=0)
        if self._mean is None:
            self.count, self._mean, self._m2 = n_b, mean_b, m2_b
            return
        n_a = self.count
        n = n_a + n_b
        delta = mean_b - self._mean
        self._mean = self._mean + delta * (n_b / n)
        self._m2 = self._m2 + m2_b + delta * delta * (n_a * n_b / n)
        self.count = n

    def result(self) -> MeanVar:
        """Mean and unbiased per-sample variance so far. Raises ``ValueError``
        with fewer than 2 samples."""
        if self._mean is None or self.count < 2:
            raise ValueError(f"need at least 2 samples for a variance, have {self.count}")
        return MeanVar(self._mean.copy(), self._m2 / (self.count - 1))


# --- the convergence study ------------------------------------------------------------------------

LADDER_DIVISORS = (16, 4, 1)
"""The study renders at ``spp / 16``, ``spp / 4`` and ``spp`` samples per pixel."""


def ladder(spp: int) -> list[int]:
    return sorted({max(1, spp // k) for k in LADDER_DIVISORS})


def noise_corrected_rmse(estimate: np.ndarray, ref_mean: np.ndarray, ref_var: np.ndarray, ref_spp: int) -> float:
    mse = float(np.mean((np.asarray(estimate, np.float64) - ref_mean) ** 2))
    floor = float(np.mean(ref_var)) / ref_spp
    return float(np.sqrt(max(mse - floor, 0.0)))
