"""Image metrics at a bounded cost: the not-gated metrics of :mod:`harness.compare.metrics` on a large image
are computed on a fixed, stated sample of tiles rather than on every pixel.

FLIP and CIEDE2000 cost microseconds a pixel (measured on two cores at 2048 x 1536: FLIP 9.2 s, CIEDE2000
4.3 s, the other metrics under 1 s together), so on a 4096 x 4096 image they would cost more than Mitsuba's
own render of it. No gate reads them (the gate reads :mod:`harness.compare.images`' per-pixel tolerance, on
every pixel), so above :data:`PIXELS_MAX` pixels they are shown for a sample: :data:`TILE` x :data:`TILE`
tiles at the centres of a grid of equal cells, as many as fit in :data:`PIXELS_MAX`. The tiles are the same
for every run of a scene (no randomness) and the report says how many pixels were measured.

Each metric on the sample is the one its definition gives for the sampled pixels taken together: a mean over
equal tiles for the mean metrics, ``sqrt`` of the mean squared error for ``rmse``, PSNR from the mean squared
error. FLIP's filters stop at a tile's edge (FLIP pads there), and its exposure range is taken once from the
whole reference (:func:`harness.compare.metrics.lit_exposure_options`), so every tile is seen at the same exposures
as the whole image would be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.compare import metrics as registry

PIXELS_MAX = 1 << 18
"""The most pixels the image metrics are computed on (512 x 512, five times the largest shipped scene): about
1.2 s of FLIP and CIEDE2000 on two cores at the measured 4.4 us a pixel, where a 1024 x 768 image would take
3.5 s, more than Mitsuba's whole render of it (measured 4.6 s); an image up to this size is measured whole."""

TILE = 128
"""Edge of a sampled tile in pixels: wide enough for FLIP's spatial filters (at 67 pixels per degree its
widest, the edge detector's, reaches about 11 pixels), small enough that 16 tiles spread over the image."""

MEAN_METRICS = ("abs", "rel", "relmse", "smape", "flip", "ciede2000")
"""Metrics whose value is a mean over the pixels: on equal tiles, the mean of the tiles' values."""


@dataclass(frozen=True)
class Sample:
    """Which pixels the metrics were computed on."""

    tiles: tuple[tuple[int, int, int, int], ...]
    """``(row, col, height, width)`` of each tile, in pixels; one tile covering everything when not sampled."""
    pixels: int
    """Pixels measured (the sum of the tiles' areas)."""
    total: int
    """Pixels of the image."""

    @property
    def whole(self) -> bool:
        return self.pixels == self.total


def sample_tiles(height: int, width: int, *, pixels_max: int = PIXELS_MAX, tile: int = TILE) -> Sample:
    """The tiles of an image of ``height`` x ``width`` pixels: the whole image when it has at most
    ``pixels_max`` pixels, else a grid of cells shaped like the image, one ``tile`` x ``tile`` tile (clipped
    to the image) at each cell's centre, as many cells as fit in ``pixels_max``."""
    total = height * width
    if total <= pixels_max:
        return Sample(((0, 0, height, width),), total, total)
    tile_h, tile_w = min(tile, height), min(tile, width)
    count = max(1, pixels_max // (tile_h * tile_w))
    # Columns and rows of cells in the image's aspect ratio, at most ``count`` cells, none thinner than a tile.
    cols = max(1, min(width // tile_w, count, round(math.sqrt(count * width / height))))
    rows = max(1, min(height // tile_h, count // cols))
    tiles = []
    for i in range(rows):
        for j in range(cols):
            top = int((i + 0.5) * height / rows) - tile_h // 2
            left = int((j + 0.5) * width / cols) - tile_w // 2
            # The clamp never binds (a cell is at least a tile high, so the centred tile fits: tests/test_sampled.py
            # checks every small shape); it stays as the statement of what a tile must satisfy.
            tiles.append((min(max(top, 0), height - tile_h), min(max(left, 0), width - tile_w), tile_h, tile_w))
    return Sample(tuple(tiles), len(tiles) * tile_h * tile_w, total)


class Patches:
    """The pixels of an image that ``sample`` measures, filled from its rows as a tiled run makes them
    (:meth:`fill`), and read by :func:`sampled_metrics` as it reads the whole image (``image[top:top + h,
    left:left + w]`` of a sampled tile)."""

    def __init__(self, sample: Sample):
        self.sample = sample
        self._tiles: dict[tuple[int, int], np.ndarray] = {}
        self._filled: dict[tuple[int, int], list[tuple[int, int]]] = {}  # per patch, the row spans filled

    def fill(self, rows: slice, values: np.ndarray) -> None:
        """``values``: the image's rows ``rows`` (rows, W, ...)."""
        for top, left, h, w in self.sample.tiles:
            first, last = max(top, rows.start), min(top + h, rows.stop)
            if first >= last:
                continue
            tile = self._tiles.get((top, left))
            if tile is None:
                tile = self._tiles[top, left] = np.empty((h, w) + values.shape[2:], dtype=values.dtype)
            tile[first - top:last - top] = values[first - rows.start:last - rows.start, left:left + w]
            self._filled.setdefault((top, left), []).append((first - top, last - top))

    def join(self, other: Patches) -> None:
        """Take the rows ``other`` (of the same sample) was filled with: a tile of the image filled apart."""
        for key, spans in other._filled.items():
            for first, last in spans:
                tile = other._tiles[key]
                if key not in self._tiles:
                    self._tiles[key] = np.empty_like(tile)
                self._tiles[key][first:last] = tile[first:last]
                self._filled.setdefault(key, []).append((first, last))

    def __getitem__(self, key: tuple[slice, slice]) -> np.ndarray:
        return self._tiles[key[0].start, key[1].start]


def sampled_metrics(names, test: np.ndarray, reference: np.ndarray, *, sample: Sample | None = None,
                    flip_options=None) -> tuple[dict[str, float], Sample]:
    """The metrics ``names`` of ``test`` against ``reference`` ((H, W, 3) linear RGB; ``test`` may be the
    :class:`Patches` of ``sample``, and so may ``reference`` where ``flip_options`` is given) on ``sample``
    (default: :func:`sample_tiles` of the image), as ``{name: value}``, and the sample. ``flip_options()``:
    FLIP's exposures for the whole reference (default: :func:`harness.compare.metrics.lit_exposure_options` of
    ``reference``). A metric that refuses the images (FLIP on an all-black reference without exposures) is
    NaN."""
    sample = sample or sample_tiles(*reference.shape[:2])
    flip_options = flip_options or (lambda: registry.lit_exposure_options(reference))
    values = {}
    for name in names:
        per_tile = []
        try:
            options = flip_options() if name == "flip" and not sample.whole else {}
            for top, left, h, w in sample.tiles:
                per_tile.append(registry.compute(name, test[top:top + h, left:left + w],
                                                 reference[top:top + h, left:left + w], **options).value)
        except ValueError:  # FLIP refuses an all-black reference without exposures
            values[name] = float("nan")
            continue
        values[name] = _combine(name, np.array(per_tile))
    return values, sample


def _combine(name: str, per_tile: np.ndarray) -> float:
    """One value from equal tiles' values, as the metric's definition gives it over their pixels together."""
    if len(per_tile) == 1:
        return float(per_tile[0])
    if name in MEAN_METRICS:
        return float(per_tile.mean())
    if name == "rmse":
        return float(np.sqrt((per_tile**2).mean()))
    if name == "psnr":
        mse = (10.0 ** (-per_tile / 10.0)).mean()  # inf dB (identical tiles) is an MSE of 0
        return math.inf if mse == 0 else float(10.0 * math.log10(1.0 / mse))
    raise ValueError(f"sampled_metrics: no rule to combine tiles of {name!r}")

