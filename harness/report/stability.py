"""The stability page: entrants x stiff families, with plots (its record in ``results.json`` is
:func:`harness.results.stiff_record`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness.report.figures import plain_log_ticks, plt, save
from harness.stiff.families import FAMILIES
from harness.stiff.stability import StabilityResult

FAR_PLOT = "stiff_far_rel_err.png"
RATES_PLOT = "stiff_wrong_rates.png"


def _far_plot(path: Path, result: StabilityResult) -> bool:
    if "far" not in result.families:
        return False
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.11, top=0.93)  # fixed: one draw, no bbox_inches="tight"
    for entrant in result.entrants:
        sweep = result.cell(entrant, "far").sweep
        x, y = np.array(sweep.parameter), np.array(sweep.rel_err_median, dtype=float)
        ok = np.isfinite(y) & (y > 0)
        if ok.any():
            ax.plot(x[ok], y[ok], marker="o", label=entrant)
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain_log_ticks(ax.xaxis)
    plain_log_ticks(ax.yaxis)
    ax.set_xlabel(FAMILIES["far"].parameter)
    ax.set_ylabel("median relative t error (outside the band)")
    ax.set_title("far sphere: t error against distance / radius")
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    save(fig, path)
    return True


def _rates_plot(path: Path, result: StabilityResult) -> None:
    families = result.families
    cols = 4
    rows = math.ceil(len(families) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), dpi=90, squeeze=False)
    fig.subplots_adjust(**_grid_margins(rows, 2.8 * rows))
    for ax, family in zip(axes.flat, families):
        for entrant in result.entrants:
            sweep = result.cell(entrant, family).sweep
            x = np.array(sweep.parameter, dtype=float)
            rate = 100 * np.array(sweep.wrong, dtype=float) / np.maximum(sweep.rays, 1)
            ax.plot(x, rate, marker=".", label=entrant)
        if FAMILIES[family].log_scale:
            ax.set_xscale("symlog", linthresh=min((abs(v) for v in x if v), default=1.0))
            plain_log_ticks(ax.xaxis)
        ax.set_title(family, fontsize=9)
        ax.set_xlabel(FAMILIES[family].parameter, fontsize=7)
        ax.set_ylabel("wrong rays %", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(families):]:
        ax.set_axis_off()
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 5), fontsize=8)
    save(fig, path)


RATES_TOP_IN, RATES_BOTTOM_IN, RATES_ROW_GAP_IN = 0.3, 0.85, 0.75
"""The rates plot's fixed layout, inches: a title line on top; the bottom row's tick labels, axis label and
the legend's row; between rows, one row's tick labels and axis label and the next one's title. Fixed, so the
figure draws once (``tight_layout`` and ``bbox_inches="tight"`` drew it three times)."""


def _grid_margins(rows: int, height_in: float) -> dict[str, float]:
    """``subplots_adjust`` arguments for ``rows`` rows of plots in a figure ``height_in`` tall."""
    top, bottom = 1 - RATES_TOP_IN / height_in, RATES_BOTTOM_IN / height_in
    axes_in = (height_in * (top - bottom) - RATES_ROW_GAP_IN * (rows - 1)) / rows
    return {"left": 0.05, "right": 0.99, "top": top, "bottom": bottom, "wspace": 0.25,
            "hspace": RATES_ROW_GAP_IN / axes_in}


def write_stability(run_dir: Path, env, run: dict, record: dict, result: StabilityResult, root: str = "") -> Path:
    """Write ``stability.html`` and its plots into ``run_dir``."""
    has_far = _far_plot(run_dir / FAR_PLOT, result)
    _rates_plot(run_dir / RATES_PLOT, result)
    page = env.get_template("stability.html.j2").render(
        run=run, stability=record, far_plot=FAR_PLOT if has_far else "", rates_plot=RATES_PLOT,
        families=FAMILIES, root=root)
    path = run_dir / "stability.html"
    path.write_text(page)
    return path
