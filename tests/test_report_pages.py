"""The stability and sweep pages without a browser: the verdict of each stiff cell agrees with the stage's,
every cell carries its limit, and the figures can be read (legends outside the axes, no text under 9 pt at
the size the page shows them, tick labels that do not run into each other, one style per entrant)."""

from __future__ import annotations

import itertools
import math

import matplotlib.text
import pytest

from harness import results as results_layer
from harness.entrants import resolve
from harness.report import stability as page
from harness.report.figures import plt
from harness.report.sweep_page import COLUMNS, cell_figure, grid, suite_figure
from harness.results import FAIL, PASS, REPORTED, SweepPoint
from harness.stiff.families import FAMILIES, VALUE_NAMES
from harness.stiff.measure import stiff_stage

ENTRANTS = ["rtg-f32", "tests.plugins.faulty:correct", "tests.plugins.faulty:far_root",
            "tests.plugins.faulty:raises"]


@pytest.fixture(scope="module")
def outcome():
    """A calibrated entrant, a sound plugin, a wrong one and one that raises, on far and invalid input."""
    return stiff_stage([resolve(name) for name in ENTRANTS], ["far", "invalid"], rays=160)


def _cells(record: dict) -> dict:
    return {(c["entrant"], c["family"]): c for c in record["cells"]}


def test_every_cell_verdict_agrees_with_the_stage(outcome):
    record = results_layer.stiff_record(outcome)
    cells = _cells(record)
    assert record["verdict"] == FAIL
    assert cells[("tests.plugins.faulty:far_root", "far")]["verdict"] == FAIL
    assert cells[("tests.plugins.faulty:raises", "far")]["verdict"] == FAIL, "raising on every ray is no pass"
    assert cells[("tests.plugins.faulty:correct", "far")]["verdict"] == PASS
    for name in ENTRANTS[1:]:  # plugins that do not claim invalid input: shown, not gated
        assert cells[(name, "invalid")]["verdict"] == REPORTED
        assert cells[(name, "invalid")]["gate"] == {"by": "none", "why": "invalid input not claimed (no HANDLES_INVALID)"}
    assert {c["verdict"] for c in cells.values() if c["entrant"] == "rtg-f32"} == {PASS}
    failing = {k for k, c in cells.items() if c["verdict"] in (FAIL, "xpass")}
    assert failing == {(v.entrant, v.family) for v in [*outcome.violations, *outcome.envelope_violations]}

    passing = stiff_stage([resolve(name) for name in ENTRANTS[:2]], ["far", "invalid"], rays=160)
    record = results_layer.stiff_record(passing)
    assert record["verdict"] == PASS
    assert {c["verdict"] for c in record["cells"]} == {PASS, REPORTED}, "no failing cell under a passing stage"


def test_every_gated_cell_has_its_limit_beside_its_value(outcome):
    record = results_layer.stiff_record(outcome)
    cells = _cells(record)
    calibrated = cells[("rtg-f32", "far")]["gate"]
    assert calibrated["by"] == "thresholds"
    assert {c["metric"] for c in calibrated["checks"]} == {"wrong share", "ulp p99"}
    assert all(c["value"] <= c["limit"] for c in calibrated["checks"])
    envelope = cells[("tests.plugins.faulty:far_root", "far")]["gate"]
    assert envelope["by"] == "envelope" and envelope["precision"] == "f64"
    assert envelope["required"] == [10.0, 100.0, 1000.0, 1e4] and envelope["errs_at"]  # envelopes.toml, f64
    shown = page.view(record, page.entrant_styles(record["entrants"], record["twins"]))
    for key, cell in shown["cells"].items():
        assert cell["limit_lines"], key
        if cell["verdict"] != REPORTED:
            assert len(cell["value_lines"]) == len(cell["limit_lines"]), key
    assert shown["cells"][("tests.plugins.faulty:far_root", "far")]["value_lines"][0][1] is False


def test_twins_share_a_colour_and_marker_and_every_other_entrant_differs():
    names = [f"entrant-{k}" for k in range(40)]
    styles = page.entrant_styles([*names, "entrant-3-drjit"], {"entrant-3-drjit": "entrant-3"})
    pairs = [(s.colour, s.marker) for name, s in styles.items() if name in names]
    assert len(set(pairs)) == len(names)
    twin, base = styles["entrant-3-drjit"], styles["entrant-3"]
    assert (twin.colour, twin.marker) == (base.colour, base.marker) and twin.glyph != base.glyph
    assert twin.plot_kwargs()["linestyle"] != base.plot_kwargs()["linestyle"]
    assert twin.plot_kwargs()["markerfacecolor"] == "none", "a hollow twin leaves the filled marker visible"
    alone = page.entrant_styles(["x-drjit"], {"x-drjit": "x"})  # its twin not drawn: a style of its own
    assert alone["x-drjit"].twin_of == ""


def _check_legible(fig) -> None:
    """The figure fits the page at its own size; its legends lie outside every axes; no text is under 9 pt;
    the tick labels of an axis do not overlap."""
    assert fig.get_size_inches()[0] * fig.dpi <= page.PAGE_WIDTH_PX
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    axes = [ax for ax in fig.axes if ax.axison]
    for legend in fig.legends + [ax.get_legend() for ax in axes if ax.get_legend()]:
        box = legend.get_window_extent(renderer)
        for ax in axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), "a legend over an axes"
            assert not box.overlaps(ax.title.get_window_extent(renderer)), "a legend over a title"
    for text in fig.findobj(matplotlib.text.Text):
        if text.get_visible() and text.get_text().strip():
            assert text.get_fontsize() >= page.MIN_FONT_PT, text.get_text()
    for ax in axes:
        labels = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text() and not t.get_rotation()]
        boxes = [t.get_window_extent(renderer) for t in labels]
        for a, b in itertools.combinations(boxes, 2):
            assert not a.overlaps(b), f"{ax.get_title()}: tick labels overlap"
    plt.close(fig)


def test_stability_figures_are_legible(outcome):
    styles = page.entrant_styles(outcome.result.entrants, outcome.twins)
    _check_legible(page.far_figure(outcome.result, styles))
    rates = page.rates_figure(outcome.result, styles)
    invalid = next(ax for ax in rates.axes if ax.get_title() == "invalid")
    assert [t.get_text() for t in invalid.get_xticklabels()] == list(VALUE_NAMES["invalid"])
    assert invalid.get_xlabel() == FAMILIES["invalid"].parameter
    _check_legible(rates)


def test_the_linear_families_label_close_values_once():
    """``inside`` sweeps 0, 0.5, 0.9, 0.999: the last two would overprint."""
    from harness.stiff.measure import measure

    result = measure([resolve("rtg-f32")], ["inside"], n_rays=8)
    fig = page.rates_figure(result, page.entrant_styles(result.entrants, {}))
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["0", "0.5", "0.9", ""]
    _check_legible(fig)


def _point(scene, entrant, seconds, wrong, t_err, metric="hits", spp=0):
    return SweepPoint(scene, entrant, seconds, t_err, wrong, 100, pareto=wrong == 0, metric=metric, spp=spp)


def test_the_sweep_grid_is_one_unit_per_column_with_blanks():
    points = [_point("a", "x", 0.1, 0.0, 1e-7), _point("a", "y", 0.2, 0.0, 0.0),
              _point("b", "x", 0.1, 0.25, 1e-3), _point("b", "y", 0.3, 0.0, math.nan),
              _point("b", "x @4", 0.5, 0.02, 0.0, "pixels", 4), _point("b", "x @16", 1.5, 0.01, 0.0, "pixels", 16)]
    cells = grid(points)
    assert cells["a"] == {"wrong": "blank:0 for every entrant", "t": "sweep_a_t.png",
                          "pixels": "blank:not measured: the scene has no Monte Carlo stage"}
    assert cells["b"] == {"wrong": "sweep_b_wrong.png", "t": "sweep_b_t.png", "pixels": "sweep_b_pixels.png"}
    styles = page.entrant_styles(["x", "y"], {})
    for column in COLUMNS:
        fig = cell_figure([p for p in points if p.scene == "b"], column, styles, (1e-6, 1.0))
        assert fig.axes[0].get_yticklabels()[0].get_text() == "0", "the floor the zeros sit on reads 0"
        _check_legible(fig)
    _check_legible(suite_figure([p for p in points if p.metric == "hits" and p.scene == "b"], styles))
