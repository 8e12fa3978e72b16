"""Pixel-by-pixel comparison of two linear RGB images.

A pixel is over tolerance when any channel has
``|custom - ref| > pixel_abs_tol + pixel_rel_tol |ref|``, or is not finite.
Pixels whose rays disagree on hit or miss are counted apart
(``hit_mismatch_pixels``; the hit stage judges them) and not again here, and
so are pixels where the oracle finds Mitsuba's hit wrong
(``mitsuba_wrong_pixels``): there the reference's colour is no yardstick. A
custom pixel that is not finite fails wherever it lies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.blocks import blocks

RELATIVE_EPSILON = 1e-2
"""Floor of the denominator of the relative error, so black pixels do not explode it."""

@dataclass(frozen=True)
class ImageComparison:
    abs_err: np.ndarray
    """(H, W) largest absolute channel error."""
    over_tolerance: np.ndarray
    """(H, W) bool."""
    metrics: dict[str, float]


def compare_images(custom: np.ndarray, reference: np.ndarray, *, hit_disagree: np.ndarray,
                   abs_tol: float, rel_tol: float, secondary: np.ndarray | None = None,
                   reference_wrong: np.ndarray | None = None) -> ImageComparison:
    """``custom``/``reference`` (H, W, 3); ``hit_disagree`` (H, W) bool.
    ``reference_wrong``: (H, W) bool, pixels whose Mitsuba hit the oracle contradicts (and the custom one
    not); left out of the check like ``hit_disagree``, and counted (``mitsuba_wrong_pixels``).
    ``secondary``: (H, W) bool, pixels whose primary hit is a mirror or glass;
    their failures are counted apart (``secondary_fail_fraction``), so that the
    verdict names the secondary-ray stage."""
    if custom.shape != reference.shape:
        raise ValueError(f"image shapes differ: {custom.shape} vs {reference.shape}")
    height, width = custom.shape[:2]
    unjudged = hit_disagree if reference_wrong is None else hit_disagree | reference_wrong
    # Row blocks keep the float64 temporaries those of a block; only |c - r| is whole, so that its mean and
    # the mean of its square are numpy's pairwise sums over the whole image, the same bits as in one pass.
    diff = np.empty((height, width, 3))
    abs_err = np.empty((height, width))
    over = np.empty((height, width), dtype=bool)
    finite = np.empty((height, width), dtype=bool)
    rel_max = -np.inf
    for rows in blocks(height, per_item=width):
        c = np.asarray(custom[rows], dtype=np.float64)
        r = np.asarray(reference[rows], dtype=np.float64)
        block = diff[rows]
        np.abs(c - r, out=block)
        finite[rows] = np.isfinite(c).all(axis=2)
        within = (block <= abs_tol + rel_tol * np.abs(r)).all(axis=2)
        over[rows] = ~finite[rows] | (~within & ~unjudged[rows])
        rel_max = np.maximum(rel_max, (block / np.maximum(np.abs(r), RELATIVE_EPSILON)).max())  # keeps a NaN
        abs_err[rows] = block.max(axis=2)  # NaN where a channel is (max propagates it, with no warning)
    metrics = {
        "pixels": int(finite.size),
        "abs_err_max": float(diff.max()),
        "abs_err_mean": float(diff.mean()),
        "rel_err_max": float(rel_max),
        "rmse": float(np.sqrt(np.mean(np.square(diff, out=diff)))),
        "nonfinite_pixels": int((~finite).sum()),
        "pixels_over_tol": int(over.sum()),
        "hit_mismatch_pixels": int(hit_disagree.sum()),
        "mitsuba_wrong_pixels": 0 if reference_wrong is None else int(reference_wrong.sum()),
    }
    primary = over if secondary is None else over & ~secondary
    metrics["pixel_fail_fraction"] = float(primary.sum() / finite.size)
    if secondary is not None:
        metrics["secondary_fail_fraction"] = float((over & secondary).sum() / finite.size)
    return ImageComparison(abs_err, over, metrics)
