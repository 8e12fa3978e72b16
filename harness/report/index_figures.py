"""The index page's figures: per scene a custom, a Mitsuba and a difference thumbnail; the suite chart (per
scene, one quantity per axis) and the sweep's suite chart drawn the same way.

Thumbnails are small PNGs written beside the scene page's figures, at most :data:`THUMB_MAX_PX` on their
longer side, so the index shows them at their own size (no resampling in the browser that could blur a single
wrong pixel away): a larger image is shrunk by an integer factor (radiance box-averaged in linear light; the
difference and the hit classes max-pooled, so that one wrong pixel still shows), a tiny one enlarged by an
integer factor. The charts are horizontal bars with the names on the y axis (labels never overprint), one
panel per quantity, each with its own unit and scale."""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from harness.blocks import blocks
from harness.report.canvas import PNG_COMPRESS_LEVEL
from harness.report.figures import CLASS_COLOURS, plain_log_ticks, plain_number, plt, write_srgb_png
from harness.results import ERROR, FAILING

THUMB_MAX_PX = 120
"""Longest side of a thumbnail, px: the index shows about 20 scene rows; at 120 px a row stays under the
height of a thumbnail and a half, and the shipped scenes (96 to 200 px wide) shrink by at most 2."""
THUMB_MIN_PX = 60
"""A scene image whose longer side is below this is enlarged by an integer factor (test scenes of 16 px)."""
DIFF_DECADES = (-4.0, 0.0)
"""The difference thumbnail's fixed colour scale, log10 of |custom - Mitsuba| (max over RGB, linear): 1e-4 is
black (below one 8-bit sRGB step anywhere on the scale), 1 full brightness; the same for every scene, so a
brighter thumbnail is a larger difference. Not finite: magenta."""
NONFINITE_RGB = (255, 0, 255)
MISS_RGB = (34, 34, 34)
"""A miss in the false-colour sphere-index thumbnails, as in the scene page's viewer (``static/viewer.js``)."""
_CLASS_RANK = (0, 1, 5, 3, 4, 2)
"""Hit classes from least to most telling (both miss, same sphere, ambiguous, Mitsuba wrong, both wrong,
custom wrong): a shrunk hit-class thumbnail keeps the most telling class of each block."""


def _factors(height: int, width: int) -> tuple[int, int]:
    """(shrink, enlarge) integer factors for a ``height`` x ``width`` image (one of them is 1)."""
    longest = max(height, width, 1)
    if longest > THUMB_MAX_PX:
        return math.ceil(longest / THUMB_MAX_PX), 1
    if longest < THUMB_MIN_PX:
        return 1, THUMB_MAX_PX // longest
    return 1, 1


def _blocks(values: np.ndarray, k: int) -> np.ndarray:
    """``values`` (H, W, ...) cropped to whole k x k blocks and viewed as (H/k, k, W/k, k, ...)."""
    h, w = (values.shape[0] // k) * k, (values.shape[1] // k) * k
    cropped = values[:h, :w]
    return cropped.reshape(h // k, k, w // k, k, *values.shape[2:])


def _by_bands(shape: tuple[int, int], k: int, shrink) -> np.ndarray:
    """``shrink(rows)`` of bands of whole k-row blocks of an image of ``shape`` (:mod:`harness.blocks`),
    joined: the float64 copy of the radiance a thumbnail is averaged from is a band's, not the image's. Each
    thumbnail pixel is its block's alone, so the bands give the thumbnail of the whole."""
    height, width = shape
    return np.concatenate([shrink(slice(band.start * k, band.stop * k))
                           for band in blocks(height // k, per_item=3 * k * width)])  # RGB values a band


def _difference(custom: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per pixel, the largest channel's ``|custom - Mitsuba|`` (float64), NaN where either is not finite."""
    with np.errstate(invalid="ignore"):
        diff = np.abs(np.asarray(custom, dtype=np.float64) - np.asarray(reference, dtype=np.float64)).max(axis=2)
    diff[~(np.isfinite(custom).all(axis=2) & np.isfinite(reference).all(axis=2))] = np.nan
    return diff


def shrink_mean(values: np.ndarray, k: int) -> np.ndarray:
    """Block means (NaN in a block makes its mean NaN: a non-finite pixel cannot hide)."""
    return values if k == 1 else _blocks(values, k).mean(axis=(1, 3))


def shrink_max(values: np.ndarray, k: int) -> np.ndarray:
    """Block maxima (NaN propagates)."""
    return values if k == 1 else _blocks(values, k).max(axis=(1, 3))


def enlarge(values: np.ndarray, k: int) -> np.ndarray:
    return values if k == 1 else np.repeat(np.repeat(values, k, axis=0), k, axis=1)


def sphere_colours(index: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 false colour of sphere indices: the viewer's golden-ratio hues, :data:`MISS_RGB` on a
    miss (index < 0)."""
    index = np.asarray(index)
    out = np.empty((*index.shape, 3), dtype=np.uint8)
    out[:] = MISS_RGB
    for value in np.unique(index[index >= 0]):
        hue = (int(value) * 0.618033988749895 + 0.08) % 1
        out[index == value] = [round(255 * c) for c in colorsys.hsv_to_rgb(hue, 0.55, 0.92)]
    return out


def difference_colours(abs_err: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: ``abs_err`` on the fixed log scale :data:`DIFF_DECADES` (magma), magenta where not
    finite."""
    values = np.asarray(abs_err, dtype=np.float64)
    finite = np.isfinite(values)
    with np.errstate(divide="ignore", invalid="ignore"):
        decades = np.log10(np.where(finite, np.maximum(values, 0.0), 1.0))
    lo, hi = DIFF_DECADES
    rgb = plt.get_cmap("magma")(np.clip((decades - lo) / (hi - lo), 0.0, 1.0), bytes=True)[..., :3]
    rgb[~finite] = NONFINITE_RGB
    return rgb


def class_colours(ray_class: np.ndarray, k: int) -> np.ndarray:
    """(H/k, W/k, 3) uint8 hit-class colours (:data:`harness.report.figures.CLASS_COLOURS`), each block
    showing its most telling class (:data:`_CLASS_RANK`)."""
    rank_of = np.zeros(max(_CLASS_RANK) + 1, dtype=np.int64)
    rank_of[list(_CLASS_RANK)] = np.arange(len(_CLASS_RANK))
    ranks = shrink_max(rank_of[np.asarray(ray_class, dtype=np.int64)], k)
    palette = np.array([[int(CLASS_COLOURS[c][i:i + 2], 16) for i in (1, 3, 5)] for c in _CLASS_RANK],
                       dtype=np.uint8)
    return palette[ranks]


def _save(path: Path, rgb: np.ndarray) -> None:
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(path, format="png",
                                                                    compress_level=PNG_COMPRESS_LEVEL)


def write_thumbnails(scene_dir: Path, maps: dict) -> dict[str, str]:
    """The index's three thumbnails of a scene from its result's ``maps``, as {``files`` key: file name}:
    custom and Mitsuba (sRGB; without a shading stage, the sphere index in false colour) and the difference
    (|custom - Mitsuba| on :data:`DIFF_DECADES`; without shading, the hit classes, which is what differs)."""
    ray_class = np.asarray(maps["ray_class"])
    shape = ray_class.shape
    k, scale = _factors(*shape)
    names = {"thumb_custom": "thumb_custom.png", "thumb_reference": "thumb_reference.png",
             "thumb_diff": "thumb_diff.png"}
    if maps.get("custom") is not None and maps.get("reference") is not None:
        # Each band looks its images up afresh (on disk, a fresh memory map: harness.scene_maps), so that the
        # pages of a band leave with it.
        for key, side in (("thumb_custom", "custom"), ("thumb_reference", "reference")):
            mean = _by_bands(shape, k, lambda rows: shrink_mean(np.asarray(maps[side][rows], dtype=np.float64), k))
            write_srgb_png(scene_dir / names[key], enlarge(mean, scale))
        diff = _by_bands(shape, k, lambda rows: shrink_max(_difference(maps["custom"][rows], maps["reference"][rows]),
                                                           k))
        _save(scene_dir / names["thumb_diff"], enlarge(difference_colours(diff), scale))
    else:
        for key, side in (("thumb_custom", "custom_index"), ("thumb_reference", "reference_index")):
            index = np.asarray(maps[side]).reshape(shape)[::k, ::k][: shape[0] // k, : shape[1] // k]
            _save(scene_dir / names[key], enlarge(sphere_colours(index), scale))
        _save(scene_dir / names["thumb_diff"], enlarge(class_colours(ray_class, k), scale))
    return names


# --- the charts -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Panel:
    """One quantity of a bar chart, one value per row."""

    label: str
    """The axis label, with its unit."""
    values: list
    """Per row: a number, or None where it was not measured (drawn as a blank with "–")."""
    log: bool = True
    limits: list | None = None
    """Per row, the limit the value is judged by (a black tick; a bar past it is red), or None."""


BAR_COLOUR, OVER_COLOUR = "#6a8caf", "#b3261e"
ROW_IN = 0.26
"""Height of one row, inches: two lines of 7 pt text never touch (7 pt is 0.1 in)."""


def _log_floor(values: list) -> float:
    """Where the bars of a log panel start: a decade below its smallest positive value (1e-6 without one);
    zeros are written "0" at the floor."""
    positive = [v for v in values if v is not None and math.isfinite(v) and v > 0]
    return 10.0 ** (math.floor(math.log10(min(positive))) - 1) if positive else 1e-6


def write_bar_panels(path: Path, labels: list[str], panels: list[Panel], *, title: str = "",
                     highlight: tuple[int, ...] = ()) -> None:
    """PNG of :func:`bar_panels` (once per run: the exact fit of the names is worth ``bbox_inches``' second
    draw)."""
    fig = bar_panels(labels, panels, title=title, highlight=highlight)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def bar_panels(labels: list[str], panels: list[Panel], *, title: str = "", highlight: tuple[int, ...] = ()):
    """A figure of horizontal bars: one row per label (top to bottom, names on the y axis of the first panel),
    one panel per quantity side by side, each value written at its bar's end. ``highlight``: rows whose label
    is drawn red (failing scenes)."""
    rows = len(labels)
    fig, axes = plt.subplots(1, len(panels), figsize=(2.9 * len(panels), 0.9 + ROW_IN * max(rows, 1)), dpi=100,
                             sharey=True, squeeze=False)
    axes = axes[0]
    y = np.arange(rows)
    for ax, panel in zip(axes, panels):
        limits = panel.limits or [None] * rows
        finite = [v for v in panel.values if v is not None and math.isfinite(v)]
        floor = _log_floor(panel.values) if panel.log else 0.0
        top = max([floor, *finite, *[v for v in limits if v is not None and math.isfinite(v)]])
        for k, (value, limit) in enumerate(zip(panel.values, limits)):
            marked = limit is not None and math.isfinite(limit) and (limit > floor if panel.log else True)
            if marked:
                ax.plot([limit], [k], marker="|", markersize=11, markeredgewidth=1.5, color="black", zorder=4)
            if value is None or not math.isfinite(value):
                ax.annotate("–" if value is None else f"{value}", (max(limit, floor) if marked else floor, k),
                            xytext=(4, 0), textcoords="offset points", va="center", fontsize=7, color="#555555")
                continue
            over = limit is not None and value > limit
            shown = max(value, floor)
            ax.barh(k, shown - floor, left=floor, height=0.6, color=OVER_COLOUR if over else BAR_COLOUR, zorder=3)
            # The value after the bar, or after the limit's tick where that is further right: never across it.
            ax.annotate(plain_number(value), (max(shown, limit) if marked else shown, k), xytext=(4, 0),
                        textcoords="offset points", va="center", fontsize=7, zorder=5)
        if panel.log:
            ax.set_xscale("log")
            ax.set_xlim(floor, max(top, floor * 10) * 40)  # room for the value written after the longest bar
            plain_log_ticks(ax.xaxis)
        else:
            ax.set_xlim(0, max(top, 1e-9) * 1.35)
        ax.set_xlabel(panel.label, fontsize=8)
        ax.tick_params(axis="x", labelsize=7)
        ax.grid(True, axis="x", which="major", alpha=0.3, zorder=0)
    axes[0].set_yticks(y, labels, fontsize=8)
    axes[0].set_ylim(rows - 0.5, -0.5)  # first row on top
    for k, tick in enumerate(axes[0].get_yticklabels()):
        if k in highlight:
            tick.set_color(OVER_COLOUR)
    if title:
        fig.suptitle(title, fontsize=9)
    return fig


def _metric(record: dict, metric: str):
    value = record.get("metrics", {}).get("hits", {}).get(metric)
    return None if value is None else float(value)


def write_suite_chart(path: Path, records: list[dict]) -> None:
    """The index's suite chart from the run's scene records (in the index's order): per scene the share of rays
    the custom intersector gets wrong, the p99 relative ``t`` error (its limit marked) and the scene's time."""
    labels = [f"{r['name']} ({r['status']})" for r in records]
    wrong, t_p99, t_limit = [], [], []
    for record in records:
        rays, wrong_rays = _metric(record, "rays"), _metric(record, "custom_wrong")
        wrong.append(wrong_rays / rays if rays and wrong_rays is not None else None)
        t_p99.append(_metric(record, "t_rel_err_p99"))
        t_limit.append(next((float(c["limit"]) for c in record.get("checks", []) if c["metric"] == "t_rel_err_p99"),
                            None))
    panels = [Panel("wrong rays, share of the scene's rays", wrong, limits=[0.0 if w is not None else None
                                                                            for w in wrong]),
              Panel("p99 relative t error (| limit)", t_p99, limits=t_limit),
              Panel("time, s", [r.get("seconds") for r in records], log=False)]
    write_bar_panels(path, labels, panels,
                     highlight=tuple(k for k, r in enumerate(records) if r["status"] in (*FAILING, ERROR)))


def write_sweep_chart(path: Path, suite: list[dict]) -> None:
    """The sweep's suite (``harness sweep``'s ``results.json``, ``sweep.suite``: one point per entrant over all
    scenes) as bars: run time, wrong-ray share and p99 relative ``t`` error, each on its own axis; entrants on
    the Pareto front of error against time marked."""
    points = [p for p in suite if p.get("metric", "hits") == "hits"]
    labels = [f"{p['entrant']}{' (Pareto)' if p.get('pareto') else ''}" for p in points]
    write_bar_panels(path, labels, [
        Panel("closest-hit search, all scenes, s", [float(p["seconds"]) for p in points]),
        Panel("wrong rays, share", [float(p["wrong_fraction"]) for p in points]),
        Panel("p99 relative t error", [float(p["t_rel_err_p99"]) for p in points])])
