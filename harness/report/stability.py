"""The stability page: entrants x stiff families, with plots (its record in ``results.json`` is
:func:`harness.results.stiff_record`, whose cells carry the verdict and the gate with its limits).

How the plots are made to be read at a glance:

* every entrant has one colour and one marker (:func:`entrant_styles`); a Dr.Jit intersector computes what
  its numpy twin computes, so it gets its twin's colour and marker, hollow, on a dashed line: where the two
  coincide, both stay visible;
* the legend sits outside the axes (beside the far plot, above the grid of small plots), never over a line;
* the figures are no wider than the page (:data:`PAGE_WIDTH_PX`) at :data:`DPI`, so they show at their own
  size, and no text is smaller than :data:`MIN_FONT_PT` there;
* every x axis names its parameter, and a family whose sweep values are codes (``invalid``) labels each
  value by name (:data:`harness.stiff.families.VALUE_NAMES`).
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.colors import to_hex

from harness.records import ERRORS, LABELS
from harness.report.figures import plain_log_ticks, plain_number, plt, save
from harness.results import REPORTED
from harness.stiff.families import FAMILIES, VALUE_NAMES
from harness.stiff.stability import StabilityResult

FAR_PLOT = "stiff_far_rel_err.png"
RATES_PLOT = "stiff_wrong_rates.png"

PAGE_WIDTH_PX = 1168
"""The content width of the report's pages (``style.css``: body max-width 1200 px less its padding): a
figure no wider shows at its own size, so the font sizes below are what the reader sees."""
DPI = 100
"""At 100 dots per inch a 9 pt label is 12.5 image pixels, shown as 12.5 CSS pixels: above 9 pt at CSS's
96 px per inch."""
FIGURE_WIDTH_IN = 11.5
MIN_FONT_PT = 9.0
"""The smallest text of the figures: tick labels and legend entries."""
LABEL_FONT_PT, TITLE_FONT_PT = 10.0, 11.0

MARKERS = (("o", "●", "○"), ("s", "■", "□"), ("^", "▲", "△"), ("D", "◆", "◇"), ("v", "▼", "▽"),
           ("<", "◀", "◁"), (">", "▶", "▷"), ("*", "★", "☆"))
"""(matplotlib marker, filled glyph, hollow glyph): the page's tables show an entrant's marker as the plots
draw it. With tab10's ten colours, 40 entrants get distinct (colour, marker) pairs."""
COLOURS = tuple(to_hex(c) for c in plt.get_cmap("tab10").colors)


@dataclass(frozen=True)
class Style:
    colour: str
    marker: str
    glyph: str
    """The marker as a character, for the page (hollow for a twin)."""
    twin_of: str = ""
    """The entrant this one computes the same thing as, drawn alike: hollow marker, dashed line."""

    def plot_kwargs(self) -> dict:
        hollow = {"markerfacecolor": "none", "markeredgewidth": 1.4} if self.twin_of else {}
        return {"color": self.colour, "marker": self.marker, "linestyle": "--" if self.twin_of else "-",
                "markersize": 7 if self.twin_of else 5.5, **hollow}


def entrant_styles(entrants: list[str], twins: dict[str, str]) -> dict[str, Style]:
    """One colour and marker per entrant, in order; an entrant whose twin (``twins``: entrant -> the one it
    computes the same thing as) is also drawn shares its colour and marker, hollow."""
    bases = list(dict.fromkeys(twins.get(e) if twins.get(e) in entrants else e for e in entrants))
    styles = {}
    for entrant in entrants:
        twin = twins.get(entrant) if twins.get(entrant) in entrants else ""
        k = bases.index(twin or entrant)
        marker, filled, hollow = MARKERS[k % len(MARKERS)]
        styles[entrant] = Style(COLOURS[k % len(COLOURS)], marker, hollow if twin else filled, twin)
    return styles


def _legend_entries(styles: dict[str, Style]) -> tuple[list, list[str]]:
    handles = [plt.Line2D([], [], **s.plot_kwargs()) for s in styles.values()]
    return handles, list(styles)


def far_figure(result: StabilityResult, styles: dict[str, Style]):
    """Median relative ``t`` error against distance / radius, log-log, the legend to the right; None without
    the ``far`` family."""
    if "far" not in result.families:
        return None
    fig = plt.figure(figsize=(FIGURE_WIDTH_IN, 5.2), dpi=DPI)
    ax = fig.add_axes((0.08, 0.11, 0.62, 0.81))  # fixed: one draw; the right 0.3 holds the legend
    for entrant in result.entrants:
        sweep = result.cell(entrant, "far").sweep
        x, y = np.array(sweep.parameter), np.array(sweep.rel_err_median, dtype=float)
        ok = np.isfinite(y) & (y > 0)
        if ok.any():
            ax.plot(x[ok], y[ok], **styles[entrant].plot_kwargs())
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain_log_ticks(ax.xaxis)
    plain_log_ticks(ax.yaxis)
    ax.tick_params(labelsize=MIN_FONT_PT)
    ax.set_xlabel(FAMILIES["far"].parameter, fontsize=LABEL_FONT_PT)
    ax.set_ylabel("median relative t error (outside the band)", fontsize=LABEL_FONT_PT)
    ax.set_title("far sphere: t error against distance / radius", fontsize=TITLE_FONT_PT)
    ax.grid(True, which="major", alpha=0.3)
    handles, labels = _legend_entries(styles)
    fig.legend(handles, labels, loc="center left", bbox_to_anchor=(0.72, 0.5), fontsize=MIN_FONT_PT,
               ncol=math.ceil(len(labels) / 22), frameon=False)
    return fig


RATES_COLUMNS = 3
RATES_AXES_IN, RATES_ROW_GAP_IN, RATES_BOTTOM_IN, LEGEND_ROW_IN, LEGEND_GAP_IN = 2.1, 1.3, 1.15, 0.26, 0.5
"""The grid's fixed layout, inches: each plot's height; between rows, a row's tick labels (turned, for named
values), its axis label on up to two lines and the next row's title; below the last row the same; per row of
the legend above the grid, and between the legend and the first row's titles. Fixed, so the figure draws
once."""
LEGEND_COLUMNS = 5


def _set_x_axis(ax, family: str, x: np.ndarray) -> None:
    """The family's parameter, named, on the x axis: log (symlog where the sweep has zero or negative
    values) or linear with a tick per sweep value, or each value's name."""
    names = VALUE_NAMES.get(family)
    if names:
        ax.set_xticks(x, names, rotation=35, ha="right", rotation_mode="anchor")
    elif FAMILIES[family].log_scale:
        if (x > 0).all():
            ax.set_xscale("log")
        else:
            ax.set_xscale("symlog", linthresh=min((abs(v) for v in x if v), default=1.0))
        plain_log_ticks(ax.xaxis)
    else:  # a tick per value; a label only where it does not run into the one before
        shown, last = [], -math.inf
        for v in x:
            near = v - last < 0.12 * (x.max() - x.min())
            shown.append("" if near else plain_number(float(v)))
            last = last if near else v
        ax.set_xticks(x, shown)
    ax.set_xlabel("\n".join(textwrap.wrap(FAMILIES[family].parameter, 44)), fontsize=LABEL_FONT_PT)


def rates_figure(result: StabilityResult, styles: dict[str, Style]):
    """Per family, the share of wrong rays (outside the band) against its parameter; the legend above."""
    families = result.families
    rows = math.ceil(len(families) / RATES_COLUMNS)
    legend_in = LEGEND_ROW_IN * math.ceil(len(styles) / LEGEND_COLUMNS) + LEGEND_GAP_IN
    height_in = legend_in + rows * RATES_AXES_IN + (rows - 1) * RATES_ROW_GAP_IN + RATES_BOTTOM_IN
    fig, axes = plt.subplots(rows, RATES_COLUMNS, figsize=(FIGURE_WIDTH_IN, height_in), dpi=DPI, squeeze=False)
    fig.subplots_adjust(left=0.07, right=0.99, top=1 - legend_in / height_in, bottom=RATES_BOTTOM_IN / height_in,
                        wspace=0.3, hspace=RATES_ROW_GAP_IN / RATES_AXES_IN)
    for ax, family in zip(axes.flat, families):
        top = 0.0
        for entrant in result.entrants:
            sweep = result.cell(entrant, family).sweep
            x = np.array(sweep.parameter, dtype=float)
            rate = 100 * np.array(sweep.wrong, dtype=float) / np.maximum(sweep.rays, 1)
            top = max(top, float(rate.max(initial=0.0)))
            ax.plot(x, rate, **styles[entrant].plot_kwargs())
        _set_x_axis(ax, family, np.array(FAMILIES[family].sweep, dtype=float))
        if top == 0:  # a flat line at 0 reads as "no data" on matplotlib's default -0.05 to 0.05
            ax.set_ylim(-2, 100)
            ax.text(0.5, 0.6, "no wrong rays", transform=ax.transAxes, ha="center", fontsize=LABEL_FONT_PT,
                    color="#555")
        else:
            ax.set_ylim(bottom=-0.02 * top)
        ax.set_title(family, fontsize=TITLE_FONT_PT)
        ax.set_ylabel("wrong rays %", fontsize=LABEL_FONT_PT)
        ax.tick_params(labelsize=MIN_FONT_PT)
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[len(families):]:
        ax.set_axis_off()
    handles, labels = _legend_entries(styles)
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 1 - 0.1 / height_in),
               ncol=min(len(labels), LEGEND_COLUMNS), fontsize=MIN_FONT_PT, frameon=False)
    return fig


def _envelope_text(values: list, family: str) -> str:
    """Sweep values as the page writes them: their names, or plain numbers; the whole sweep as "all"."""
    sweep = list(FAMILIES[family].sweep)
    if list(values) == sweep:
        return f"all {len(sweep)} values"
    names = dict(zip(sweep, VALUE_NAMES.get(family, ())))
    return ", ".join(names.get(v) or plain_number(float(v)) for v in values) or "none"


def _envelope_summary(cell: dict, envelope: dict) -> str:
    """The model's one-line envelope (:func:`harness.stiff.envelopes.summary`), in names where the family's
    values are codes."""
    names = VALUE_NAMES.get(cell["family"])
    if not names:
        return envelope.get("summary", "")
    errs = [f"{name} ({w})" for name, w in zip(names, cell["sweep"]["wrong"]) if w]
    return f"errs at {', '.join(errs)}" if errs else f"holds every kind ({len(names)})"


def _wrong_text(counts: dict) -> str:
    parts = [f"{LABELS[c]} {counts[LABELS[c]]}" for c in ERRORS if counts.get(LABELS[c])]
    return ", ".join(parts)


def view(record: dict, styles: dict[str, Style]) -> dict:
    """What the template shows beside the record: per cell (entrant, family) its gate in words, its limit and
    the value measured against it; per family the required envelopes with their reasons; the tally."""
    cells = {}
    for cell in record["cells"]:
        family, gate = cell["family"], cell["gate"]
        envelope = record["envelopes"].get(cell["entrant"], {}).get(family, {})
        if gate["by"] == "thresholds":
            by = "calibrated thresholds"
            limits = [f"{c['metric']} ≤ {plain_number(float(c['limit']))}" for c in gate["checks"]]
            values = [(plain_number(float(c["value"])), float(c["value"]) <= float(c["limit"]))
                      for c in gate["checks"]]
        elif gate["by"] == "envelope":
            by = f"the {'float32' if gate['precision'] == 'f32' else 'float64'} envelope"
            limits = [f"holds {_envelope_text(gate['required'], family)}"]
            errs = [f"{_envelope_text([v], family)} ({w} {'ray' if w == 1 else 'rays'})"
                    for v, w in zip(gate["errs_at"], gate["wrong_at"])]
            values = [(f"errs at {', '.join(errs)}", False) if errs else ("holds them", True)]
        else:
            by, limits, values = "not gated", [f"none: {gate['why']}"], []
        held, required = envelope.get("held", []), envelope.get("required", [])
        cells[(cell["entrant"], family)] = {
            "outside_envelope": gate["by"] == "thresholds" and any(v not in held for v in required),
            "verdict": cell["verdict"], "by": by, "limit_lines": limits, "value_lines": values,
            "envelope": _envelope_summary(cell, envelope),
            "wrong": _wrong_text(cell["counts"]), "style": styles.get(cell["entrant"])}
    required: dict[str, dict[tuple[str, str], str]] = {family: {} for family in record["families"]}
    for cell in record["cells"]:
        e = record["envelopes"].get(cell["entrant"], {}).get(cell["family"], {})
        if cell["precision"] and e.get("reason"):
            precision = "float32" if cell["precision"] == "f32" else "float64"
            required[cell["family"]].setdefault((precision, _envelope_text(e["required"], cell["family"])),
                                                e["reason"])
    tally: dict[str, int] = {}
    for cell in record["cells"]:
        tally[cell["verdict"]] = tally.get(cell["verdict"], 0) + 1
    return {"cells": cells, "required": {f: sorted(r.items()) for f, r in required.items()}, "tally": tally}


def write_stability(run_dir: Path, env, run: dict, record: dict, result: StabilityResult, root: str = "") -> Path:
    """Write ``stability.html`` and its plots into ``run_dir``."""
    styles = entrant_styles(result.entrants, record.get("twins", {}))
    far = far_figure(result, styles)
    if far is not None:
        save(far, run_dir / FAR_PLOT)
    save(rates_figure(result, styles), run_dir / RATES_PLOT)
    page = env.get_template("stability.html.j2").render(
        run=run, stability=record, far_plot=FAR_PLOT if far is not None else "", rates_plot=RATES_PLOT,
        families=FAMILIES, root=root, shown=view(record, styles), reported=REPORTED, styles=styles)
    path = run_dir / "stability.html"
    path.write_text(page)
    return path
