"""Convergence study of a Monte Carlo stage: error against spp, and its slope.

The error of an estimate at ``k`` samples per pixel is measured against the
stored high-spp reference mean, whose own noise (``ref_var / ref_spp`` per
pixel) is subtracted from the mean squared error, so that the curve shows the
estimate's error and not the reference's:
``error(k) = sqrt(max(MSE_k - mean(ref_var) / ref_spp, 0))``.
For an unbiased estimator it falls as ``k^-1/2``; a plateau means bias.
"""

from __future__ import annotations

import numpy as np

LADDER_DIVISORS = (16, 4, 1)
"""The study renders at ``spp / 16``, ``spp / 4`` and ``spp`` samples per pixel."""


def ladder(spp: int) -> list[int]:
    return sorted({max(1, spp // k) for k in LADDER_DIVISORS})


def noise_corrected_rmse(estimate: np.ndarray, ref_mean: np.ndarray, ref_var: np.ndarray, ref_spp: int) -> float:
    mse = float(np.mean((np.asarray(estimate, np.float64) - ref_mean) ** 2))
    floor = float(np.mean(ref_var)) / ref_spp
    return float(np.sqrt(max(mse - floor, 0.0)))
