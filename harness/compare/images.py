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

import math
from dataclasses import dataclass

import numpy as np

from harness.blocks import blocks

RELATIVE_EPSILON = 1e-2
"""Floor of the denominator of the relative error, so black pixels do not explode it."""


class ImageTally:
    """What :func:`compare_images`' metrics reduce of its pixels, joinable across tiles of image rows
    (:meth:`join`): counts summed, maxima of the tiles' maxima (np.max keeps a NaN wherever it lies), and the
    sums behind the means per image row, added at the end with ``math.fsum`` (correctly rounded), so that
    the means do not depend on where the image is split into tiles."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.maxima: dict[str, list[float]] = {"abs_err_max": [], "rel_err_max": []}
        self.row_sums: dict[str, list[np.ndarray]] = {"abs": [], "square": []}
        self.secondary = False

    def count(self, name: str, value) -> None:
        self.counts[name] = self.counts.get(name, 0) + int(value)

    def join(self, other: ImageTally) -> None:
        """Add ``other``'s rows, which follow this tally's."""
        for name, value in other.counts.items():
            self.count(name, value)
        for group in ("maxima", "row_sums"):
            for name, values in getattr(other, group).items():
                getattr(self, group)[name] += values
        self.secondary = self.secondary or other.secondary

    def metrics(self) -> dict[str, float]:
        c = self.counts
        values = c["pixels"] * 3

        def mean(name: str) -> float:
            try:
                return math.fsum(np.concatenate(self.row_sums[name]).tolist()) / values
            except OverflowError:  # finite sums past float64's range: every term is >= 0
                return math.inf

        metrics = {
            "pixels": c["pixels"],
            "abs_err_max": float(np.max(self.maxima["abs_err_max"])),
            "abs_err_mean": mean("abs"),
            "rel_err_max": float(np.max(self.maxima["rel_err_max"])),
            "rmse": math.sqrt(mean("square")),
            "nonfinite_pixels": c["nonfinite_pixels"],
            "pixels_over_tol": c["pixels_over_tol"],
            "hit_mismatch_pixels": c["hit_mismatch_pixels"],
            "mitsuba_wrong_pixels": c["mitsuba_wrong_pixels"],
            "pixel_fail_fraction": float(c["primary_over"] / c["pixels"]),
        }
        if self.secondary:
            metrics["secondary_fail_fraction"] = float(c["secondary_over"] / c["pixels"])
        return metrics


@dataclass(frozen=True)
class ImageComparison:
    abs_err: np.ndarray
    """(H, W) largest absolute channel error."""
    over_tolerance: np.ndarray
    """(H, W) bool."""
    tally: ImageTally
    """What :attr:`metrics` come from; :meth:`ImageTally.join` adds a later tile's rows."""

    @property
    def metrics(self) -> dict[str, float]:
        return self.tally.metrics()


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
    # Row blocks keep the float64 temporaries those of a block.
    abs_err = np.empty((height, width))
    over = np.empty((height, width), dtype=bool)
    tally = ImageTally()
    for rows in blocks(height, per_item=width):
        c = np.asarray(custom[rows], dtype=np.float64)
        r = np.asarray(reference[rows], dtype=np.float64)
        diff = np.abs(c - r)
        finite = np.isfinite(c).all(axis=2)
        within = (diff <= abs_tol + rel_tol * np.abs(r)).all(axis=2)
        over[rows] = ~finite | (~within & ~unjudged[rows])
        tally.count("nonfinite_pixels", (~finite).sum())
        tally.maxima["abs_err_max"].append(diff.max(initial=-np.inf))  # keeps a NaN
        tally.maxima["rel_err_max"].append((diff / np.maximum(np.abs(r), RELATIVE_EPSILON)).max(initial=-np.inf))
        tally.row_sums["abs"].append(diff.sum(axis=(1, 2)))
        tally.row_sums["square"].append(np.square(diff).sum(axis=(1, 2)))
        abs_err[rows] = diff.max(axis=2)  # NaN where a channel is (max propagates it, with no warning)
    primary = over if secondary is None else over & ~secondary
    tally.count("pixels", height * width)
    tally.count("pixels_over_tol", over.sum())
    tally.count("hit_mismatch_pixels", hit_disagree.sum())
    tally.count("mitsuba_wrong_pixels", 0 if reference_wrong is None else reference_wrong.sum())
    tally.count("primary_over", primary.sum())
    if secondary is not None:
        tally.secondary = True
        tally.count("secondary_over", (over & secondary).sum())
    return ImageComparison(abs_err, over, tally)
