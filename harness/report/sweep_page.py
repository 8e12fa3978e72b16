"""The error-against-run-time page of ``harness sweep``: the suite's chart, then a grid of small charts with a
row per scene and a column per quantity, and the table behind them.

Each column of the grid is one quantity in one unit on its y axis, the same range in every row, so a scene
compares with the next at a glance (:data:`COLUMNS`): the share of wrong rays, the p99 relative ``t`` error
(both of the closest-hit search) and the pixel RMSE of the Monte Carlo scenes, each against run time. The
quantities are never summed: they have different units. A chart whose every value is 0 is not drawn (the
cell says so), nor one the scene did not measure (no Monte Carlo stage), and the table leaves a quantity
that was not measured blank, never "0". Every entrant has the colour and marker of the stability page
(:func:`harness.report.stability.entrant_styles`); the legend is the page's, outside the charts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.ticker import FixedFormatter, FixedLocator, NullLocator

from harness import results as results_layer
from harness.report.figures import plain_log_ticks, plain_number, plt, save
from harness.report.html import copy_static, environment
from harness.report.stability import DPI, FIGURE_WIDTH_IN, LABEL_FONT_PT, MIN_FONT_PT, TITLE_FONT_PT, entrant_styles
from harness.results import SweepPoint

SUITE_PLOT = "sweep_suite.png"


@dataclass(frozen=True)
class Column:
    key: str
    title: str
    metric: str
    """The points it draws: "hits" (the closest-hit search) or "pixels" (a Monte Carlo render)."""
    field: str
    """The :class:`SweepPoint` attribute it plots."""


COLUMNS = (
    Column("wrong", "share of wrong rays (outside the band)", "hits", "wrong_fraction"),
    Column("t", "p99 relative t error (rays on the exact sphere)", "hits", "t_rel_err_p99"),
    Column("pixels", "pixel RMSE (reference noise removed), at the spp ladder", "pixels", "wrong_fraction"),
)
"""The grid's columns, one unit each. A pixel point keeps its RMSE in ``wrong_fraction``
(:func:`harness.sweep.sweep_monte_carlo`)."""

CELL_WIDTH_IN, CELL_HEIGHT_IN = 3.75, 2.7
"""Three cells in a row fill the page's width (:data:`harness.report.stability.PAGE_WIDTH_PX`) at
:data:`~harness.report.stability.DPI`: they show at their own size, ticks at 9 pt."""
BACK_STANDALONE = ("../latest/index.html", "the newest run's index (reports/latest), if there is one")
BACK_IN_RUN = ("../index.html", "the run's index")
"""Where the page's back link goes: beside ``reports/latest`` in the reports folder, or, once ``harness run``
has copied it into its report (``sweep/``), up to that report's index."""


def point_of(record: dict) -> SweepPoint:
    """A :class:`SweepPoint` from its ``results.json`` record (non-finite numbers are written as strings)."""
    fields = {k: float(v) if k in ("seconds", "t_rel_err_p99", "wrong_fraction") else v for k, v in record.items()}
    return SweepPoint(**fields)


def _renderer(point: SweepPoint) -> str:
    """The entrant a point belongs to: a pixel point is named ``"<renderer> @<spp>"``."""
    return point.entrant.split(" @")[0] if point.metric == "pixels" else point.entrant


def _values(points: list[SweepPoint], column: Column) -> list[float]:
    return [getattr(p, column.field) for p in points if p.metric == column.metric]


def grid(points: list[SweepPoint]) -> dict[str, dict[str, str]]:
    """Per scene and column: the chart's file name, or the reason there is none (prefixed ``"blank:"``)."""
    out: dict[str, dict[str, str]] = {}
    for scene in dict.fromkeys(p.scene for p in points):
        mine = [p for p in points if p.scene == scene]
        row = {}
        for column in COLUMNS:
            values = _values(mine, column)
            finite = [v for v in values if math.isfinite(v)]
            if not values:
                row[column.key] = "blank:not measured: " + (
                    "the scene has no Monte Carlo stage" if column.metric == "pixels" else "no closest-hit points")
            elif not any(v > 0 for v in finite):
                row[column.key] = "blank:0 for every entrant" if finite else "blank:no ray hit the exact sphere"
            else:
                row[column.key] = f"sweep_{scene}_{column.key}.png"
        out[scene] = row
    return out


def _y_range(values: list[float]) -> tuple[float, float]:
    """(floor, top): a log range over the positive ``values``, whole decades, and a floor for the zeros two
    decades below the smallest (:func:`_y_axis`)."""
    positive = [v for v in values if math.isfinite(v) and v > 0] or [1.0]
    top = 10.0 ** math.ceil(math.log10(max(positive)))
    return min(10.0 ** (math.floor(math.log10(min(positive))) - 2), top / 1e3), top


def _draw(ax, points: list[SweepPoint], field: str, styles, floor: float) -> None:
    """Points (time, value) per entrant in its style, a zero on the floor; the Pareto front ringed; a pixel
    renderer's spp ladder joined by a line, each point labelled with its spp."""
    for name in dict.fromkeys(_renderer(p) for p in points):
        mine = sorted((p for p in points if _renderer(p) == name), key=lambda p: p.seconds)
        x = np.array([p.seconds for p in mine])
        y = np.array([getattr(p, field) for p in mine], dtype=float)
        y = np.where(y > 0, y, floor)
        style = styles[name].plot_kwargs()
        ax.plot(x, y, **{**style, "linestyle": style["linestyle"] if len(mine) > 1 else "none"}, zorder=3)
        front = np.array([p.pareto for p in mine])
        if front.any():
            ax.plot(x[front], y[front], linestyle="none", marker="o", markersize=13, markerfacecolor="none",
                    markeredgecolor="black", markeredgewidth=0.9, zorder=2)
        for k, (p, value) in enumerate(zip(mine, y)):
            if p.metric == "pixels":  # above and below in turn: neighbours on the ladder often share a time
                ax.annotate(str(p.spp), (p.seconds, value), fontsize=MIN_FONT_PT, xytext=(4, 4 if k % 2 else -11),
                            textcoords="offset points", color=styles[name].colour)
    ax.set_xscale("log")
    plain_log_ticks(ax.xaxis)
    ax.xaxis.set_minor_locator(NullLocator())  # a Tick per minor tick was most of the time of drawing
    ax.tick_params(labelsize=MIN_FONT_PT)
    ax.axhline(floor, color="#999", lw=0.8, ls=":", zorder=1)
    ax.grid(True, which="major", alpha=0.3)


def _y_axis(ax, y_range: tuple[float, float]) -> None:
    """A log y axis over ``y_range`` whose bottom tick, the floor the zeros are drawn on, reads "0": a decade
    without ticks parts it from the measured values, so a zero never reads as the smallest decade."""
    floor, top = y_range
    ax.set_yscale("log")
    ax.set_ylim(floor / 2, top * 2)
    decades = list(range(round(math.log10(floor)) + 2, round(math.log10(top)) + 1))
    stride = max(1, math.ceil(len(decades) / 6))
    ticks = [floor] + [10.0 ** k for k in decades[::-1][::stride][::-1]]
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FixedFormatter(["0"] + [plain_number(t) for t in ticks[1:]]))


def cell_figure(points: list[SweepPoint], column: Column, styles, y_range: tuple[float, float]):
    """One cell of the grid: ``column``'s quantity against run time on the column's shared range."""
    fig = plt.figure(figsize=(CELL_WIDTH_IN, CELL_HEIGHT_IN), dpi=DPI)
    ax = fig.add_axes((0.2, 0.19, 0.76, 0.76))  # fixed: one draw
    _draw(ax, [p for p in points if p.metric == column.metric], column.field, styles, y_range[0])
    _y_axis(ax, y_range)
    ax.set_xlabel("run time (s, median)", fontsize=LABEL_FONT_PT)
    return fig


def suite_figure(suite: list[SweepPoint], styles):
    """The suite: total time against the worst wrong-ray share and the worst p99 relative ``t`` error, side by
    side (one quantity per axis), the legend to the right, outside the axes."""
    fig = plt.figure(figsize=(FIGURE_WIDTH_IN, 4.2), dpi=DPI)
    for k, column in enumerate(COLUMNS[:2]):
        ax = fig.add_axes((0.07 + k * 0.37, 0.14, 0.28, 0.76))
        y_range = _y_range(_values(suite, column))
        _draw(ax, suite, column.field, styles, y_range[0])
        _y_axis(ax, y_range)
        ax.set_xlabel("run time over all scenes (s)", fontsize=LABEL_FONT_PT)
        ax.set_title(f"worst {column.title.split(' (')[0]}", fontsize=TITLE_FONT_PT)
    entrants = list(dict.fromkeys(p.entrant for p in suite))
    handles = [plt.Line2D([], [], **styles[e].plot_kwargs()) for e in entrants]
    handles.append(plt.Line2D([], [], linestyle="none", marker="o", markersize=13, markerfacecolor="none",
                              markeredgecolor="black", markeredgewidth=0.9))
    fig.legend(handles, [*entrants, "Pareto front"], loc="center left", bbox_to_anchor=(0.8, 0.5),
               fontsize=MIN_FONT_PT, frameon=False)
    return fig


def _styles(points: list[SweepPoint]):
    return entrant_styles(list(dict.fromkeys(_renderer(p) for p in points)), {})


def write_sweep_page(run_dir: Path, summary: dict, back: tuple[str, str] = BACK_STANDALONE) -> Path:
    """``sweep.html`` from a sweep's ``results.json`` content (its charts already drawn), with a link
    ``back`` (href, text)."""
    points = [point_of(p) for p in summary["sweep"]["points"]]
    cells = grid(points)
    for row in cells.values():  # a folder of an older harness sweep has other charts: say so, not a broken image
        for key, cell in row.items():
            if not cell.startswith("blank:") and not (run_dir / cell).is_file():
                row[key] = "blank:not drawn: an older harness sweep wrote this folder (run it again)"
    page = environment().get_template("sweep.html.j2").render(
        run=summary, grid=cells, columns=[c for c in COLUMNS if any(c.metric == p.metric for p in points)],
        styles=_styles(points), points=summary["sweep"]["points"], suite=summary["sweep"]["suite"],
        suite_plot=SUITE_PLOT, back=back, root="")
    path = run_dir / "sweep.html"
    path.write_text(page)
    return path


def write_sweep_report(run_dir: Path, points: list[SweepPoint], suite: list[SweepPoint], *, command: str,
                       repeats: int) -> Path:
    """The charts, ``results.json`` and ``sweep.html`` of a ``harness sweep`` run."""
    styles = _styles(points)
    cells = grid(points)
    for column in COLUMNS:
        y_range = _y_range(_values(points, column))
        for scene, row in cells.items():
            if not row[column.key].startswith("blank:"):
                mine = [p for p in points if p.scene == scene]
                save(cell_figure(mine, column, styles, y_range), run_dir / row[column.key])
    save(suite_figure(suite, styles), run_dir / SUITE_PLOT)
    summary = results_layer.sweep_summary(points, suite, command=command, repeats=repeats)
    results_layer.write_results(run_dir, summary)
    copy_static(run_dir)
    return write_sweep_page(run_dir, summary)
