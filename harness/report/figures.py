"""PNG figures of a scene result: sRGB images, error heatmaps with colour bars,
the hit-class map with its legend; and the helpers the report's matplotlib
plots share.

Why they look as they do (measured on ``harness run``, all shipped scenes):
the maps are composed in pixels (:func:`map_layout`, :mod:`harness.report.canvas`)
instead of as matplotlib figures saved with ``bbox_inches="tight"``, which drew
every figure twice and built an artist per colour-bar tick; and log axes are
labelled in plain text (:class:`PlainLogFormatter`, ``1e-9``) instead of
mathtext (``$10^{-9}$``), which pyparsing parsed on every draw. Together that
was most of the time of writing the report."""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

with warnings.catch_warnings():
    # colour-science warns at import that SciPy is absent; the sRGB encoding used here does not need it.
    warnings.simplefilter("ignore")
    import colour
import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import LogFormatter  # noqa: E402

from harness.compare.hits import CLASSES  # noqa: E402
from harness.compare.stats import ConvergenceFit, convergence_slope, expected_slope  # noqa: E402
from harness.report import error_scale  # noqa: E402
from harness.blocks import blocks  # noqa: E402
from harness.scene_maps import Rows  # noqa: E402
from harness.report.canvas import (  # noqa: E402
    BAR_WIDTH_PX,
    LEGEND_ROW_PX,
    MARGIN_PX,
    SMALL_PX,
    Canvas,
    bar_side_px,
    bar_ticks,
    legend_side_px,
    scaled,
    text_width,
)

CLASS_COLOURS = {
    0: "#000000",  # both miss
    1: "#3a3a3a",  # same sphere
    2: "#ff3b30",  # custom wrong
    3: "#00c2ff",  # Mitsuba wrong
    4: "#ffcc00",  # both wrong
    5: "#b06cff",  # ambiguous
}


def write_srgb_png(path: Path, radiance: np.ndarray) -> None:
    """Linear radiance -> sRGB-encoded 8-bit PNG (IEC 61966-2-1 via colour-science).
    Values are clipped to [0, 1]; NaN shows as magenta so it cannot hide. Encoded a block of rows at a time
    (:mod:`harness.blocks`): the float64 temporaries of the encoding are a block's, the image's only
    its 8-bit pixels. ``radiance``: an array, or a map read a block at a time (:class:`harness.scene_maps.Rows`)."""
    radiance = radiance if isinstance(radiance, Rows) else np.asarray(radiance)
    height, width = radiance.shape[:2]
    pixels = np.empty((height, width, 3), dtype=np.uint8)
    for rows in blocks(height, 3 * width):  # a block of values: the encoding makes many temporaries of them
        linear = np.asarray(radiance[rows], dtype=np.float64)
        bad = ~np.isfinite(linear).all(axis=2)
        encoded = colour.cctf_encoding(np.clip(np.nan_to_num(linear, nan=0.0), 0, 1), function="sRGB")
        encoded[bad] = (1.0, 0.0, 1.0)
        pixels[rows] = np.round(encoded * 255).astype(np.uint8)
    plt.imsave(path, pixels)


IMAGE_TARGET_PX = 480
"""A map is drawn at the integer scale that brings its longer side nearest this many pixels (at least 1x)."""
TITLE_PX = 22
"""Height of the title line above a map (8 pt text)."""


@dataclass(frozen=True)
class MapLayout:
    """Pixel geometry of a map figure (origin top left), fixed from the image size before anything is drawn:
    the map at an integer scale (every pixel an exact block), beside it a column for a colour bar or a legend,
    an optional title line above. The figure's width is ``side_left`` plus what the column needs."""

    scale: int
    """Screen pixels per map pixel, each way."""
    image: tuple[int, int, int, int]
    """(left, top, width, height) of the map."""
    column: tuple[int, int]
    """(top, height) of the side column: the colour bar's extent; the map is centred on it."""
    side_left: int
    """Where the side column starts (one margin right of the map)."""

    @property
    def height(self) -> int:
        return self.column[0] + self.column[1] + MARGIN_PX


def map_layout(width_px: int, height_px: int, *, min_height: int = 0, title: bool = False) -> MapLayout:
    """The layout of a ``width_px`` x ``height_px`` map whose side column is at least ``min_height`` px tall
    (a colour bar's vertical label must fit), with a title line above when ``title``."""
    scale = max(1, round(IMAGE_TARGET_PX / max(width_px, height_px, 1)))
    shown_w, shown_h = width_px * scale, height_px * scale
    top = TITLE_PX if title else MARGIN_PX
    column_h = max(shown_h, min_height)
    image = (MARGIN_PX, top + (column_h - shown_h) // 2, shown_w, shown_h)
    return MapLayout(scale, image, (top, column_h), MARGIN_PX + shown_w)


def write_bar_map(path: Path, rgba: np.ndarray, cmap, norm, label: str, *, title: str = "", over: bool = False,
                  marks: tuple[float, ...] = ()) -> None:
    """PNG of a coloured map ``rgba`` ((H, W, 4) uint8: ``cmap(norm(values), bytes=True)``) beside its colour
    bar, labelled ``label``, with tick labels in plain text; ``title`` above, ``over`` and ``marks`` as in
    :meth:`Canvas.colour_bar`. Composed by :mod:`harness.report.canvas`, one pass, no matplotlib figure."""
    layout = map_layout(rgba.shape[1], rgba.shape[0], min_height=text_width(label) + 2 * MARGIN_PX,
                        title=bool(title))
    column_top, column_h = layout.column
    ticks = bar_ticks(norm, column_h, plain_number)
    canvas = Canvas(layout.side_left + bar_side_px(ticks), layout.height)
    left, top, width, _ = layout.image
    canvas.paste(left, top, rgba, layout.scale)
    canvas.colour_bar((layout.side_left + MARGIN_PX, column_top, BAR_WIDTH_PX, column_h), cmap, norm, ticks, label,
                      over=over, marks=marks)
    if title:
        canvas.text(left + width / 2, TITLE_PX / 2, title, size=SMALL_PX, anchor="mm")
    canvas.save(path)


def plain_number(value: float) -> str:
    """A tick value in plain text: ``0.002``, ``40``, ``1e-9``, ``2.5e6`` (no zero-padded exponent)."""
    if value == 0 or 1e-3 <= abs(value) < 1e4 or not np.isfinite(value):
        return f"{value:.4g}"
    mantissa, exponent = f"{value:.3e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


MAX_DECADE_LABELS = 7
"""A log axis labels at most about this many decades (every second, third, ... beyond): plain-text labels
are wider than mathtext's superscripts, and 13 decades on a 4-inch axis would overlap."""


class PlainLogFormatter(LogFormatter):
    """Log-axis tick labels in plain text (``1e-9``, ``3e-2``) where matplotlib's default writes mathtext
    (``$10^{-9}$``): mathtext is parsed with pyparsing on every draw, which was a quarter of the report's
    time, for the same information. Which ticks get a label is :class:`LogFormatter`'s choice, as before,
    except that decades are thinned to :data:`MAX_DECADE_LABELS`."""

    _stride = 1

    def set_locs(self, locs=None):
        super().set_locs(locs)
        decades = [v for v in (locs if locs is not None else []) if _decade(v) is not None]
        self._stride = max(1, math.ceil(len(decades) / MAX_DECADE_LABELS))

    def __call__(self, x, pos=None):
        if not super().__call__(x, pos):
            return ""
        decade = _decade(x)
        return "" if decade is not None and decade % self._stride else plain_number(x)


def _decade(value: float) -> int | None:
    """k where ``value`` is +-10^k, else None."""
    if value == 0 or not math.isfinite(value):
        return None
    k = round(math.log10(abs(value)))
    return k if math.isclose(abs(value), 10.0**k, rel_tol=1e-9) else None


def plain_log_ticks(axis) -> None:
    """Plain-text labels on the major and minor ticks of a log (or symlog) ``axis``."""
    axis.set_major_formatter(PlainLogFormatter())
    axis.set_minor_formatter(PlainLogFormatter())


def save(fig, path: Path) -> None:
    """Write ``fig`` as PNG at its own size and dpi (one draw: no ``bbox_inches="tight"``) and free it."""
    fig.savefig(path, dpi="figure")
    plt.close(fig)


def write_error_map(path: Path, values: np.ndarray, tolerance: float, label: str, *,
                    miss: np.ndarray | None = None, other: np.ndarray | None = None,
                    over: np.ndarray | None = None, named: dict[float, str] | None = None,
                    title: str = "") -> None:
    """PNG of per-pixel errors ``values`` (H, W) on the fixed scale of :mod:`harness.report.error_scale`
    anchored on ``tolerance``, with its colour bar (the tolerance and the values of ``named`` marked by a black
    line and labelled), a legend of the colours off the scale, and the pixels of ``over`` (H, W, bool: those
    the judge fails) outlined. ``miss`` and ``other``: masks drawn in their special colours."""
    rgba = error_scale.error_rgba(np.asarray(values), tolerance, miss=miss, other=other)
    _draw_error_map(path, rgba, over, tolerance, label, named=named, title=title, with_miss=miss is not None,
                    with_other=other is not None)


def write_error_map_rows(path: Path, shape: tuple[int, int], rows_of, tolerance: float, label: str, *,
                         named: dict[float, str] | None = None, title: str = "") -> None:
    """:func:`write_error_map` of ``(values, miss, other, over)`` given a block of image rows at a time
    (``rows_of(rows)``, ``over`` None where nothing is outlined), so that only the map's colours and its
    outline mask are whole: the same file (a pixel's colour is its value's alone)."""
    rgba = np.empty(tuple(shape) + (4,), dtype=np.uint8)
    over = np.zeros(shape, dtype=bool)
    for rows in blocks(shape[0], per_item=shape[1]):
        values, miss, other, outlined = rows_of(rows)
        rgba[rows] = error_scale.error_rgba(values, tolerance, miss=miss, other=other)
        if outlined is not None:
            over[rows] = outlined
    _draw_error_map(path, rgba, over, tolerance, label, named=named, title=title, with_miss=True, with_other=True)


def _draw_error_map(path: Path, rgba: np.ndarray, over: np.ndarray | None, tolerance: float, label: str, *,
                    named: dict[float, str] | None, title: str, with_miss: bool, with_other: bool) -> None:
    cmap, norm = error_scale.colour_map(), error_scale.norm(tolerance)
    marks = {tolerance: "tolerance", **(named or {})}
    keys = ["zero"] + (["miss"] if with_miss else []) + (["other"] if with_other else []) + ["nonfinite", "over"]
    entries = [(error_scale.SPECIAL[k], error_scale.SPECIAL_LABELS[k]) for k in keys]
    entries.append((error_scale.OUTLINE, "outline: fails its own test"))
    layout = map_layout(rgba.shape[1], rgba.shape[0], title=bool(title),
                        min_height=max(text_width(label) + 2 * MARGIN_PX, len(entries) * LEGEND_ROW_PX))
    column_top, column_h = layout.column
    ticks = _marked_ticks(bar_ticks(norm, column_h, plain_number), marks)
    bar_right = layout.side_left + bar_side_px(ticks)
    canvas = Canvas(bar_right + legend_side_px(entries), layout.height)
    left, top, width, _ = layout.image
    shown = scaled(rgba, layout.scale)  # the map as pasted: the outline is drawn on it first
    if over is not None and np.any(over):
        shown[error_scale.outline(over, layout.scale)] = [int(error_scale.OUTLINE[k:k + 2], 16) for k in (1, 3, 5)]
    canvas.paste(left, top, shown)
    canvas.colour_bar((layout.side_left + MARGIN_PX, column_top, BAR_WIDTH_PX, column_h), cmap, norm, ticks, label,
                      over=True, marks=tuple(marks))
    canvas.legend(bar_right, column_top, entries)
    if title:
        canvas.text(left + width / 2, TITLE_PX / 2, title, size=SMALL_PX, anchor="mm")
    canvas.save(path)


def _marked_ticks(ticks, marks: dict[float, str]):
    """``ticks`` with each value of ``marks`` a labelled major tick (``1e-4 tolerance``), the ticks within
    0.3 decade of one dropped so that the labels do not overprint."""
    from harness.report.canvas import Ticks

    def near(value: float) -> bool:
        return any(abs(math.log10(value) - math.log10(m)) < 0.3 for m in marks)

    major = [(v, t) for v, t in ticks.major if not near(v)] + [(v, f"{plain_number(v)} {name}")
                                                               for v, name in marks.items()]
    return Ticks(sorted(major), [(v, "" if near(v) else t) for v, t in ticks.minor])


CLASS_PANEL_PX = 200
"""A hit-class panel is drawn at the integer scale that brings its longer side nearest this (at least 1x)."""
CLASS_RING_MAX = 64
"""A class with at most this many pixels in a panel has each of them ringed: one wrong ray is then a ring
the eye finds, not one red pixel among 24,000."""
CLASS_BACKGROUND = "#ececec"


def write_class_panels(path: Path, ray_class: np.ndarray) -> None:
    """Small multiples of the hit classes: all classes in one panel, then one panel per class (its pixels
    in its colour on light grey, titled with its count), so that each class reads alone."""
    codes = sorted(CLASSES)
    height, width = ray_class.shape
    scale = max(1, round(CLASS_PANEL_PX / max(width, height, 1)))
    panel_w, panel_h = width * scale, height * scale
    columns = min(len(codes) + 1, max(1, 1000 // (panel_w + MARGIN_PX)))
    rows = math.ceil((len(codes) + 1) / columns)
    cell_w, cell_h = panel_w + MARGIN_PX, panel_h + TITLE_PX
    canvas = Canvas(MARGIN_PX + columns * cell_w, MARGIN_PX + rows * cell_h)
    palette = np.array([[int(CLASS_COLOURS[c][k:k + 2], 16) for k in (1, 3, 5)] for c in codes], dtype=np.uint8)
    background = np.array([int(CLASS_BACKGROUND[k:k + 2], 16) for k in (1, 3, 5)], dtype=np.uint8)
    counts = {c: int(np.count_nonzero(ray_class == c)) for c in codes}
    panels = [("all classes", None)] + [(f"{CLASSES[c]}: {counts[c]}", c) for c in codes]
    for k, (title, code) in enumerate(panels):
        left = MARGIN_PX + (k % columns) * cell_w
        top = MARGIN_PX + (k // columns) * cell_h
        if code is None:
            rgb = np.empty((height, width, 3), dtype=np.uint8)
            for rows in blocks(height, width):  # searchsorted's int64 indices: a block's, not the image's
                rgb[rows] = palette[np.searchsorted(codes, ray_class[rows])]
        else:
            rgb = np.where((ray_class == code)[..., None], palette[codes.index(code)], background)
        canvas.paste(left, top + TITLE_PX - 4, rgb, scale)
        canvas.text(left, top + TITLE_PX / 2 - 2, title, size=SMALL_PX)
        canvas.draw.rectangle([left - 1, top + TITLE_PX - 5, left + panel_w, top + TITLE_PX - 4 + panel_h],
                              outline="#888888")
        if code is not None and 0 < counts[code] <= CLASS_RING_MAX and code not in (0, 1):
            for y, x in zip(*np.nonzero(ray_class == code)):
                cx, cy = left + (x + 0.5) * scale, top + TITLE_PX - 4 + (y + 0.5) * scale
                radius = max(5, 2 * scale)
                canvas.draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius],
                                    outline=CLASS_COLOURS[code], width=2)
    canvas.save(path)


# --- the Monte Carlo figures ---------------------------------------------------------------------

def plot_convergence(path: Path, series: dict[str, tuple]) -> dict[str, ConvergenceFit]:
    """PNG of error against spp on log-log axes: one line per entry of
    ``series`` (label -> (spp, error)), each labelled with its fitted slope
    (:func:`harness.compare.stats.convergence_slope`), and a dashed guide of slope -1/2 through the
    first series' first point. Series with too few usable points are drawn
    without a fit. Returns the fits by label."""
    fits: dict[str, ConvergenceFit] = {}
    fig, ax = plt.subplots(figsize=(6.5, 4.5), dpi=100)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.11, top=0.93)  # fixed: one draw, no bbox_inches="tight"
    ticks: set[float] = set()
    guide = None
    for label, (spp, error) in series.items():
        x, y = np.asarray(spp, dtype=np.float64), np.asarray(error, dtype=np.float64)
        if x.shape != y.shape:
            plt.close(fig)
            raise ValueError(f"series {label!r}: shapes differ: spp {x.shape}, error {y.shape}")
        ok = np.isfinite(x) & (x > 0) & np.isfinite(y) & (y > 0)
        try:
            fit = convergence_slope(x, y)
        except ValueError:
            fit = None
        text = f"{label} (slope {fit.slope:+.3f}, r² {fit.r2:.3f})" if fit else f"{label} (no fit)"
        (line,) = ax.plot(x[ok], y[ok], marker="o", label=text)
        ticks.update(x[ok].tolist())
        if fit:
            fits[label] = fit
            ax.plot(x[ok], fit.predict(x[ok]), linestyle=":", color=line.get_color(), linewidth=1)
        if guide is None and ok.any():
            guide = (x[ok], y[ok][0] * (x[ok] / x[ok][0]) ** expected_slope)
    if guide is not None:
        ax.plot(*guide, linestyle="--", color="#888888", label="slope -1/2 (unbiased)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    _spp_ticks(ax.xaxis, sorted(ticks))
    plain_log_ticks(ax.yaxis)
    ax.set_xlabel("samples per pixel")
    ax.set_ylabel("error")
    ax.set_title("error against samples per pixel")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, path)
    return fits


def _spp_ticks(axis, spp: list[float]) -> None:
    """Ticks at the sample counts measured, labelled as integers (when there are any): they are what the
    reader compares, and a handful, where decade ticks would fall between them."""
    from matplotlib.ticker import FixedFormatter, FixedLocator, NullLocator

    if spp:
        axis.set_major_locator(FixedLocator(spp))
        axis.set_major_formatter(FixedFormatter([f"{v:g}" for v in spp]))
        axis.set_minor_locator(NullLocator())


def write_pvalue_map(path: Path, p_value: np.ndarray, alpha_pixel: float) -> None:
    """PNG heat map of ``-log10(p)`` per pixel (``p_value`` (H, W), from
    :attr:`harness.compare.stats.ZTestResult.p_value`) with a colour bar. The diverging colour map is
    centred on the threshold ``-log10(alpha_pixel)``, marked on the colour bar:
    pixels above it (red) fail, below (blue) pass. The scale ends at the
    smallest positive p-value; zero p-values (erfc underflow, non-finite
    pixels) are drawn in the dark red "over" colour, NaN in magenta."""
    from matplotlib.colors import TwoSlopeNorm

    p = np.asarray(p_value)
    if p.ndim != 2:
        raise ValueError(f"p_value must be (H, W), got {p.shape}")
    if not 0.0 < alpha_pixel < 1.0:
        raise ValueError(f"alpha_pixel must be in (0, 1), got {alpha_pixel}")
    threshold = -math.log10(alpha_pixel)
    height, width = p.shape
    # The scale ends at the largest p > 0; p = 0 (underflow, non-finite pixels) shows in the "over" colour.
    # Two passes over blocks of rows (harness.blocks): that end, then the colours.
    top, failed = 0.0, 0
    for rows in blocks(height, width):
        part, score = _p_score(p[rows])
        positive = np.isfinite(part) & (part > 0)
        if positive.any():
            top = max(top, float(score[positive].max()))
        failed += int(np.count_nonzero(part < alpha_pixel))
    vmax = max(top, 2.0 * threshold)
    norm = TwoSlopeNorm(vmin=0.0, vcenter=threshold, vmax=vmax)
    cmap = plt.get_cmap("coolwarm").with_extremes(bad="#ff00ff", over="#5a0010")
    rgba = np.empty((height, width, 4), dtype=np.uint8)
    for rows in blocks(height, width):
        part, score = _p_score(p[rows])
        score = np.where(part == 0.0, 2.0 * vmax, score)  # finite, so it takes the "over" colour, not the NaN one
        rgba[rows] = cmap(norm(score), bytes=True)
    write_bar_map(path, rgba, cmap, norm,
                  f"-log10(p); black line: threshold {threshold:.2f}, fail above", over=True, marks=(threshold,),
                  title=f"p-value map: {failed} of {p.size} pixels below alpha_pixel = {alpha_pixel:.3g}")


def _p_score(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p`` as float64 and its ``-log10`` (p clipped to [0, 1]: inf at 0, NaN where p is)."""
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return p, -np.log10(np.clip(p, 0.0, 1.0))
