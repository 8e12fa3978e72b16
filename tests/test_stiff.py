"""The stiff stage: measurement, calibrated thresholds and `harness stiff`."""

from __future__ import annotations

import json
import re

import pytest

from harness.cli import main
from harness.custom.intersect import INTERSECTORS
from harness.entrants import resolve
from harness.reference.entrants import MITSUBA_ENTRANTS
from harness.stiff.families import FAMILIES
from harness.stiff.measure import DEFAULT_RAYS, DEFAULT_SEED, measure
from harness.stiff.thresholds import calibrated, check, load_thresholds


def test_textbook_float32_fails_far_and_tiny_where_rtg_holds():
    result = measure([INTERSECTORS["naive-f32"], INTERSECTORS["rtg-f32"]], ["far", "tiny"], seed=3, n_rays=1400)
    for family in ("far", "tiny"):
        assert result.cell("naive-f32", family).wrong > 20, family
        assert result.cell("rtg-f32", family).wrong == 0, family
        assert result.cell("rtg-f32", family).ulp_p99 < result.cell("naive-f32", family).ulp_p99


def test_invalid_input_is_a_miss_for_every_registered_intersector():
    result = measure(list(INTERSECTORS.values()), ["invalid"], n_rays=800)
    for name in INTERSECTORS:
        assert result.cell(name, "invalid").wrong == 0, name


def test_thresholds_cover_every_default_entrant_and_family():
    from harness.custom.drjit_backend import DRJIT_INTERSECTORS

    thresholds = load_thresholds()
    for entrant in [*INTERSECTORS, *DRJIT_INTERSECTORS, *MITSUBA_ENTRANTS]:
        assert set(thresholds[entrant]) == set(FAMILIES), entrant


@pytest.mark.parametrize("name", ["rtg-f32", "naive-f32", "naive-f64"])
def test_stored_thresholds_are_reproduced_by_measurement(name):
    """`harness stiff --calibrate` would write the same limits again."""
    result = measure([INTERSECTORS[name]], seed=DEFAULT_SEED, n_rays=DEFAULT_RAYS)
    assert calibrated(result)[name] == load_thresholds()[name]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MITSUBA_ENTRANTS))
def test_stored_mitsuba_thresholds_are_reproduced(name):
    result = measure([MITSUBA_ENTRANTS[name]], seed=DEFAULT_SEED, n_rays=DEFAULT_RAYS)
    assert calibrated(result)[name] == load_thresholds()[name]


def test_a_regression_is_caught():
    """naive-f32 measured against rtg-f32's thresholds: the far and tiny families fail."""
    result = measure([INTERSECTORS["naive-f32"]], ["far", "tiny"], n_rays=1400)
    thresholds = {"naive-f32": load_thresholds()["rtg-f32"]}
    failing = {(v.family, v.metric) for v in check(result, thresholds)}
    assert {("far", "wrong_fraction"), ("tiny", "wrong_fraction")} <= failing


def test_cli_runs_a_plugin_and_writes_the_page(tmp_path, capsys):
    code = main(["stiff", "--family", "far", "--family", "inside", "--rays", "140",
                 "--intersector", "rtg-f32", "--intersector", "tests.plugins.faulty:far_root",
                 "--reports", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 1, out  # a plugin is gated by its precision class's required envelopes
    assert "tests.plugins.faulty:far_root (float64):" in out and "wrong rays" in out
    # Under its entrant, one line per failing family: the wrong rays of how many, at each value it must hold.
    assert "    tests.plugins.faulty:far_root on far: outside the required envelope, " in out, out
    assert re.search(r"rays wrong where it must hold every ray \(by distance / radius: 10: \d+ of \d+, ", out), out
    assert re.search(r"^=== 1 failed, 3 passed of 4 entrant x family cells in \d+(\.\d+)? s ===$", out, re.M), out
    record = json.loads((tmp_path / "stiff-latest" / "results.json").read_text())["stability"]
    assert record["gated_entrants"] == ["rtg-f32"]
    far_root = {c["family"]: c for c in record["cells"] if c["entrant"] == "tests.plugins.faulty:far_root"}
    assert far_root["far"]["counts"]["wrong root"] > 0
    page = (tmp_path / "stiff-latest" / "stability.html").read_text()
    assert "tests.plugins.faulty:far_root" in page and "</html>" in page
    assert f"(the newest: {tmp_path / 'stiff-latest' / 'stability.html'})" in out
    assert not (tmp_path / "latest").exists(), "reports/latest is for runs with an index page"


@pytest.mark.parametrize("args,message", [
    (["--family", "nope"], "unknown family"),
    (["--rays", "0"], "must be >= 1"),
    (["--calibrate", "--rays", "10"], "--calibrate measures the defaults"),
    (["--intersector", "nope"], "unknown intersector"),
])
def test_cli_bad_options_exit_2(tmp_path, capsys, args, message):
    assert main(["stiff", *args, "--reports", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_mitsuba_entrants_resolve_by_name():
    assert resolve("mitsuba-llvm").name == "mitsuba-llvm"


def test_a_large_count_streams_in_batches_with_the_statistics_of_one_pass(monkeypatch):
    """Rays past BATCH_RAYS a sweep value come in batches, and the cell's counts and order statistics are
    those of all its rays; below it, the very rays and numbers of one case per sweep value."""
    from harness.entrants import resolve
    from harness.stiff import families, measure as measure_module

    entrant = resolve("rtg-f32")
    whole = measure_module.measure([entrant], ["far"], seed=3, n_rays=3000)
    monkeypatch.setattr(families, "BATCH_RAYS", 100)
    monkeypatch.setattr(measure_module, "iter_cases",
                        lambda name, **kw: families.iter_cases(name, batch_rays=100, **kw))
    batched = measure_module.measure([entrant], ["far"], seed=3, n_rays=3000)
    a, b = whole.cell("rtg-f32", "far"), batched.cell("rtg-f32", "far")
    assert a.rays == b.rays == 3000
    assert len(b.sweep.parameter) == len(a.sweep.parameter), "one sweep entry per value, not per batch"
    assert b.sweep.rays == a.sweep.rays
    # Other rays (each batch its own generator), the same family: the statistics agree to sampling noise.
    assert sum(b.counts.values()) == sum(a.counts.values()) == 3000
    assert abs(b.ulp_median - a.ulp_median) <= 1.0 + 0.5 * a.ulp_median


def test_order_statistics_are_exact_then_within_their_histogram_bound(monkeypatch):
    import math

    import numpy as np

    from harness.stiff import stability

    rng = np.random.default_rng(11)
    values = np.concatenate([np.zeros(50), rng.lognormal(0.0, 3.0, 20_000), [np.inf]])
    exact = stability.OrderStatistics()
    for part in np.array_split(values, 7):
        exact.add(part)
    finite = values
    assert exact.exact and exact.quantile(0.5) == float(np.median(finite))
    assert exact.quantile(0.99) == float(np.percentile(finite, 99)) and exact.maximum() == math.inf
    monkeypatch.setattr(stability, "EXACT_VALUES_MAX", 1000)
    binned = stability.OrderStatistics()
    for part in np.array_split(values, 7):
        binned.add(part)
    assert not binned.exact and binned.count == values.size and binned.maximum() == math.inf
    ordered = np.sort(values)
    for q in (0.001, 0.5, 0.99):
        rank = math.floor(q * (values.size - 1))
        got, want = binned.quantile(q), ordered[rank]
        assert want == 0 and got == 0 or abs(math.log2(got / want)) <= 1 / stability.BINS_PER_OCTAVE, (q, got, want)
    try:
        binned.add([-1.0])
    except ValueError:
        pass
    else:
        raise AssertionError("a negative value must be refused")
