"""A small raster compositor for the report's map figures: the map pixel for
pixel, a colour bar with ticks and labels, a legend, a title, on a white RGB
image written as PNG.

Why not matplotlib: a map figure is an image plus a colour bar, and
matplotlib's axes build and lay out an artist per tick (tick lines, labels,
grid lines) on every draw; that was about 30 ms of a 40 ms heatmap, times 40
figures a run. Here the layout is computed in pixels before drawing (from the
image size and the measured text), the map is pasted as integer-scaled blocks
(no resampling) and text is drawn with Pillow in DejaVu Sans, matplotlib's
default font, so the maps look like the other plots. Tick positions and labels
still come from matplotlib's locators.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from matplotlib import font_manager
from matplotlib.colors import Colormap, LogNorm, Normalize
from matplotlib.ticker import LogLocator, MaxNLocator
from PIL import Image, ImageDraw, ImageFont

TEXT_PX = 13
"""Tick and colour-bar labels: matplotlib's 10 pt at 100 dpi (about 13.9 px)."""
SMALL_PX = 11
"""Legend and title: matplotlib's 8 pt at 100 dpi."""
MARGIN_PX = 10
BAR_WIDTH_PX = 18
TICK_PX, MINOR_TICK_PX, GAP_PX = 4, 2, 3
LEGEND_ROW_PX, SWATCH_PX = 18, (16, 10)
PNG_COMPRESS_LEVEL = 3
"""zlib level of the PNGs: level 6 (Pillow's default) costs a third more time for files about 5 % smaller."""


@lru_cache(maxsize=None)
def font(size_px: int) -> ImageFont.FreeTypeFont:
    """DejaVu Sans (shipped with matplotlib, its default font) at ``size_px``."""
    return ImageFont.truetype(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans")), size_px)


def text_width(text: str, size_px: int = TEXT_PX) -> int:
    return math.ceil(font(size_px).getlength(text))


@dataclass(frozen=True)
class Ticks:
    """A colour bar's ticks: (value, label) pairs, major (labelled) and minor (short, mostly unlabelled)."""

    major: list[tuple[float, str]]
    minor: list[tuple[float, str]]

    @property
    def label_width(self) -> int:
        """Width of the widest tick label, px."""
        return max((text_width(label) for _, label in self.major + self.minor), default=0)


def bar_ticks(norm: Normalize, bar_height_px: int, label) -> Ticks:
    """Tick values for a colour bar of ``norm`` (``vmin`` to ``vmax``), labelled with ``label(value)``: decades
    (LogLocator, about one per 30 px) with the 2..9 multiples as minor ticks for a log norm, else about one
    nice number per 50 px (MaxNLocator). A log bar spanning a single decade also labels its 2x and 5x ticks,
    where matplotlib's log formatter labels minor ticks too."""
    lo, hi = float(norm.vmin), float(norm.vmax)

    def within(values) -> list[float]:  # locators return ticks beyond the ends too
        return [float(v) for v in values if lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9)]

    if isinstance(norm, LogNorm):
        numticks = max(2, bar_height_px // 30)
        major = within(LogLocator(numticks=numticks).tick_values(lo, hi))
        minor = [v for v in within(LogLocator(subs=np.arange(2, 10), numticks=numticks * 9).tick_values(lo, hi))
                 if v not in major]
        few = len(major) < 3
        return Ticks([(v, label(v)) for v in major],
                     [(v, label(v) if few and _mantissa(v) in (2, 5) else "") for v in minor])
    return Ticks([(v, label(v)) for v in within(MaxNLocator(nbins=max(2, bar_height_px // 50)).tick_values(lo, hi))],
                 [])


def _mantissa(value: float) -> int:
    """The leading digit of a positive tick value: 2 for 2e-9."""
    return round(value / 10 ** math.floor(math.log10(value) + 1e-9))


def scaled(rgb: np.ndarray, scale: int) -> np.ndarray:
    """A new (H * scale, W * scale, 3) uint8 array of the first three channels of ``rgb`` (H, W, 3 or 4), each
    pixel a ``scale`` x ``scale`` block: the map as :meth:`Canvas.paste` draws it, to draw on first."""
    rgb = np.array(rgb[..., :3], order="C")
    return rgb if scale == 1 else np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)


class Canvas:
    """A white RGB raster, ``width`` x ``height`` px, origin at the top left."""

    def __init__(self, width: int, height: int):
        self.image = Image.new("RGB", (width, height), "white")
        self.draw = ImageDraw.Draw(self.image)

    def paste(self, left: int, top: int, rgb: np.ndarray, scale: int = 1) -> None:
        """An (H, W, 3 or 4) uint8 array at (left, top), each pixel a ``scale`` x ``scale`` block."""
        pixels = scaled(rgb, scale) if scale != 1 else np.ascontiguousarray(rgb[..., :3])  # no copy at 1x
        self.image.paste(Image.fromarray(pixels), (left, top))

    def text(self, x: float, y: float, text: str, *, size: int = TEXT_PX, anchor: str = "lm") -> None:
        """``text`` at (x, y), Pillow's ``anchor`` (default: left end, vertical middle)."""
        self.draw.text((x, y), text, font=font(size), fill="black", anchor=anchor)

    def vertical_text(self, x: int, y_middle: float, text: str, *, size: int = TEXT_PX) -> None:
        """``text`` read bottom to top, its left edge at ``x``, centred on ``y_middle``."""
        width, height = text_width(text, size), size + 4
        strip = Image.new("L", (width, height), 0)
        ImageDraw.Draw(strip).text((0, height / 2), text, font=font(size), fill=255, anchor="lm")
        strip = strip.transpose(Image.Transpose.ROTATE_90)
        self.image.paste((0, 0, 0), (x, round(y_middle - width / 2)), strip)

    def colour_bar(self, box: tuple[int, int, int, int], cmap: Colormap, norm: Normalize, ticks: Ticks, label: str,
                   *, over: bool = False, marks: tuple[float, ...] = ()) -> None:
        """A vertical colour bar in ``box`` (left, top, width, height): ``cmap`` from ``norm.vmin`` (bottom) to
        ``norm.vmax`` (top), placed by ``norm`` as the map's colours are; ``over``: a triangle on top in the
        colour map's "over" colour (values above the scale); ``marks``: values drawn as a black line across."""
        left, top, width, height = box
        if over:  # matplotlib's extend="max": the triangle takes the top of the box
            tip = width
            self.draw.polygon([(left, top + tip), (left + width - 1, top + tip), (left + (width - 1) / 2, top)],
                              fill=tuple(int(c) for c in cmap.get_over()[:3] * 255 + 0.5), outline="black")
            top, height = top + tip, height - tip
        fraction = (np.arange(height)[::-1] + 0.5) / height
        strip = cmap(fraction, bytes=True)[:, None, :3]
        self.paste(left, top, np.broadcast_to(strip, (height, width, 3)))
        self.draw.rectangle([left, top, left + width - 1, top + height - 1], outline="black")
        right = left + width
        rows = _rows(norm, [v for v, _ in ticks.major + ticks.minor] + list(marks), top, height)
        lengths = [TICK_PX] * len(ticks.major) + [MINOR_TICK_PX] * len(ticks.minor)
        for (_, text), y, length in zip(ticks.major + ticks.minor, rows, lengths):
            self.draw.line([(right, y), (right + length, y)], fill="black")
            if text:
                self.text(right + TICK_PX + GAP_PX, y, text)
        for y in rows[len(lengths):]:
            self.draw.rectangle([left, y - 1, right - 1, y], fill="black")
        self.vertical_text(right + TICK_PX + 2 * GAP_PX + ticks.label_width, top + height / 2, label)

    def legend(self, left: int, top: int, entries: list[tuple[str, str]]) -> None:
        """Rows of a colour swatch (hex colour, grey edge) and its text, from (left, top) down."""
        for k, (colour, text) in enumerate(entries):
            y = top + k * LEGEND_ROW_PX + LEGEND_ROW_PX // 2
            w, h = SWATCH_PX
            self.draw.rectangle([left, y - h // 2, left + w, y + h // 2], fill=colour, outline="#888888")
            self.text(left + w + 8, y, text, size=SMALL_PX)

    def save(self, path: Path) -> None:
        self.image.save(path, format="png", compress_level=PNG_COMPRESS_LEVEL)


def _rows(norm: Normalize, values: list[float], top: int, height: int) -> list[int]:
    """The pixel row of each value on a bar from ``top`` (``vmax``) down ``height`` rows (``vmin``); one call
    of ``norm`` for them all (a matplotlib norm costs a fraction of a millisecond a call)."""
    if not values:
        return []
    fraction = np.asarray(norm(np.asarray(values, dtype=np.float64)), dtype=np.float64)
    return [round(top + (1.0 - f) * (height - 1)) for f in fraction]


def bar_side_px(ticks: Ticks) -> int:
    """Room a colour bar needs right of its map: the gap, the bar, its ticks and labels, the vertical label."""
    return MARGIN_PX + BAR_WIDTH_PX + TICK_PX + 2 * GAP_PX + ticks.label_width + TEXT_PX + 4 + MARGIN_PX


def legend_side_px(entries: list[tuple[str, str]]) -> int:
    """Room a legend needs right of its map."""
    return MARGIN_PX + SWATCH_PX[0] + 8 + max(text_width(t, SMALL_PX) for _, t in entries) + MARGIN_PX
