"""`harness bench --scale`: the quick ladder end to end (every column, ratios from the measured times, load
averages recorded), generated scenes that are seeded, non-overlapping and all visible, refused rungs reported
and not run; the README's scale table is what the command prints (no timing assertions).

``python -m tests.test_bench_scale`` regenerates the README's table from a real run of its command."""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import statistics
import sys
from pathlib import Path

import numpy as np
import pytest

from harness import cli, scene_limits
from harness.bench import scale
from harness.bench.scale import LADDERS, Ladder, Rung, hidden_spheres, layout, run_scale, scene_toml, write_rung
from harness.bench.tables import SCALE_COLUMNS, format_scale
from harness.custom.drjit_backend import unavailable_reason
from harness.errors import InputError
from harness.scene_file import load_scene
from tests.conftest import write_readme_sample

ROOT = Path(__file__).parent.parent
README = ROOT / "README.md"
SAMPLE_START = ("<!-- bench-scale: `python -m tests.test_bench_scale` writes this block from a real run of its "
                "command -->")

needs_llvm = pytest.mark.skipif(unavailable_reason("llvm") is not None,
                                reason=f"Dr.Jit LLVM backend: {unavailable_reason('llvm')}")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick ladder run through the CLI, one repeat: its printed lines and its JSON."""
    json_path = tmp_path_factory.mktemp("scale") / "scale.json"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(["bench", "--scale", "--ladder", "quick", "--repeats", "1", "--json", str(json_path)])
    return {"code": code, "lines": out.getvalue().splitlines(), "record": json.loads(json_path.read_text())}


@needs_llvm
def test_quick_ladder_measures_every_rung(quick):
    assert quick["code"] == 0, "\n".join(quick["lines"])
    record = quick["record"]
    assert record["config"]["ladder"] == "quick" and record["config"]["repeats"] == 1
    assert [r["name"] for r in record["rungs"]] == [r.name for r in LADDERS["quick"].rungs]
    for r in record["rungs"]:
        assert r["refused"] is None, r
        for command in ("reference", "run"):
            (sample,) = r[command]
            assert sample["ok"] and sample["exit_code"] in scale.EXPECTED_EXIT[command], (r["name"], sample)
            assert sample["seconds"] > 0 and sample["peak_mib"] > 0, sample
            assert len(sample["load_avg"]) == 3 and all(v >= 0 for v in sample["load_avg"]), sample


@needs_llvm
def test_table_has_every_column_and_ratios_from_the_measured_times(quick):
    lines = quick["lines"]
    header = next(k for k, line in enumerate(lines) if line.startswith("scene "))
    positions = [lines[header].find(column) for column in SCALE_COLUMNS]
    assert all(p >= 0 for p in positions) and positions == sorted(positions), lines[header]
    for k, r in enumerate(quick["record"]["rungs"]):
        s = r["summary"]
        ref = [x["seconds"] for x in r["reference"]]
        run = [x["seconds"] for x in r["run"]]
        assert s["reference"]["min_s"] == min(ref) and s["reference"]["median_s"] == statistics.median(ref)
        assert s["ratio_median"] == pytest.approx(statistics.median(run) / statistics.median(ref), rel=1e-12)
        assert s["load_avg_median"] == statistics.median(x["load_avg"][0] for x in r["reference"] + r["run"])
        row = lines[header + 1 + k].split()
        assert row[:3] == [r["name"], str(r["pixels"]), str(r["spheres"])], row
        assert f"{s['ratio_median']:.2f}" in row and f"{s['load_avg_median']:.2f}" == row[-1], row
        assert f"{s['run']['peak_mib']:.0f}" in row and f"{s['reference']['peak_mib']:.0f}" in row, row
        custom = statistics.median(x["custom_s"] for x in r["run"])
        assert 0 < custom < statistics.median(run), "the custom stage is part of the run"
        own = (statistics.median(run) - custom) / statistics.median(ref)
        assert s["run"]["own_ratio_median"] == pytest.approx(own, rel=1e-12) and f"{own:.2f}" in row, row


@needs_llvm
def test_compile_times_and_crossover_are_measured_with_the_load(quick):
    record, text = quick["record"], "\n".join(quick["lines"])
    assert [c["spheres"] for c in record["compile"]] == list(LADDERS["quick"].compile_spheres)
    for c in record["compile"]:
        assert c["refused"] is None and not c["disk_cache_hit"], c  # a fresh, empty kernel cache
        assert c["first_call_s"]["median"] > 0 and c["llvm_compile_s"]["median"] > 0, c
        assert all(len(s["load_avg"]) == 3 for s in c["samples"]), c
    cross = record["crossover"]
    assert cross["skipped"] is None and cross["rows"], cross
    for row in cross["rows"]:
        rates = {name: e["rays_per_s"] for name, e in row["entries"].items()}
        assert row["custom_over_mitsuba"] == rates[cross["custom"]] / rates[cross["mitsuba"]], row
        assert len(row["load_avg"]) == 3, row
    ratios = [row["custom_over_mitsuba"] for row in cross["rows"]]
    assert all(r >= 1 for r in ratios[:-1]), "measuring stops at the first count where Mitsuba is faster"
    if cross["crossing_spheres"] is not None:
        low, high = cross["bracket"]
        assert low < cross["crossing_spheres"] <= high and ratios[-1] < 1 <= ratios[-2], cross
        assert f"faster from about {cross['crossing_spheres']:.0f} spheres" in text
    assert "Dr.Jit kernel compile time by sphere count" in text and "crossover: rays/s of" in text


def test_refused_rungs_are_reported_not_run(tmp_path):
    """A rung the validator refuses names its limit and starts no child; so does a compile count above
    spheres_max. The counts follow the limits, so the test holds when they are raised."""
    too_many = int(scene_limits.value("spheres_max")) + 1
    rungs = [Rung("spheres", 16, 12, too_many)]
    spheres = min(64, int(scene_limits.value("spheres_max")))
    side = math.isqrt(int(scene_limits.value("pixels_max")))
    if side * side * spheres * 2 > scene_limits.value("pairs_max"):  # one point light: 2 passes
        rungs.append(Rung("image", side, side, spheres))
    record = run_scale(Ladder("refused", tuple(rungs), (too_many,), (), 0), repeats=1, crossover=False)
    assert [r["refused"]["limit"] for r in record["rungs"]] == ["spheres_max", "pairs_max"][:len(rungs)]
    assert all(r["reference"] == [] == r["run"] for r in record["rungs"])
    text = format_scale(record)
    for r in record["rungs"]:
        assert f"{r['name']}: refused by limit {r['refused']['limit']}" in text, text
    if unavailable_reason("llvm") is None:
        assert record["compile"][0]["refused"]["limit"] == "spheres_max"
        assert re.search(rf"^  {too_many}\s+refused by limit spheres_max$", text, re.M), text


@pytest.mark.parametrize("width, height, spheres", [(64, 48, 1), (64, 48, 3), (64, 48, 8), (256, 192, 256)])
def test_generated_scenes_are_seeded_valid_disjoint_and_all_visible(tmp_path, rng, width, height, spheres):
    """The bench's seed 0 and one drawn from HARNESS_TEST_SEED."""
    for seed in (0, int(rng.integers(2**31))):
        assert scene_toml(width, height, spheres, seed) == scene_toml(width, height, spheres, seed)
        assert write_rung(tmp_path, Rung("spheres", width, height, spheres), seed) is None, (seed, spheres)
        scene = load_scene(tmp_path / f"scale-{width}x{height}-{spheres}" / "scene.toml")
        assert len(scene.spheres) == spheres and scene.has_diffuse
        centers, radii, _ = layout(width, height, spheres, seed)
        gap = np.linalg.norm(centers[:, None] - centers[None], axis=-1) - (radii[:, None] + radii[None])
        np.fill_diagonal(gap, np.inf)
        assert gap.min() > 0, f"seed {seed}: spheres overlap"
        assert hidden_spheres(scene) == [], f"seed {seed}: hidden spheres"


@pytest.mark.slow
def test_ten_thousand_spheres_are_all_visible(tmp_path, monkeypatch):
    """The largest rung of the sphere ladder, past today's limits: every sphere is still hit by a pixel."""
    monkeypatch.setattr(scene_limits, "check_scene", lambda scene: None)
    path = tmp_path / "big" / "scene.toml"
    path.parent.mkdir()
    path.write_text(scene_toml(256, 192, 10_000, 0))
    assert path.stat().st_size <= scene_limits.value("file_bytes_max")
    assert hidden_spheres(load_scene(path)) == []


def test_options():
    from harness.cli.bench import cmd_bench

    for argv in (["--ladder", "quick"], ["--scale", "--rays", "100"], ["--scale", "--spheres", "3"],
                 ["--scale", "--repeats", "0"], ["--scale", "--seed", "-1"]):
        with pytest.raises(InputError):
            cmd_bench(cli.build_parser().parse_args(["bench", *argv]))


# --- the README's table --------------------------------------------------------------------------------------

def _sample() -> tuple[list[str], list[str]]:
    """The README's scale table: the command's arguments and the lines it printed."""
    block = README.read_text().split(SAMPLE_START, 1)[1].split("```", 2)[1]
    language, command, *lines = block.strip("\n").splitlines()
    assert language == "text" and command.startswith("$ harness bench --scale"), command
    return command[len("$ harness "):].split(), lines


def test_readme_table_has_the_columns_the_command_prints():
    args, lines = _sample()
    parsed = cli.build_parser().parse_args(args)
    assert parsed.scale
    header = next(line for line in lines if line.startswith("scene "))
    assert header.split("  ") and all(column in header for column in SCALE_COLUMNS), header
    assert any(line.startswith("Dr.Jit kernel compile time") for line in lines)
    assert any(line.startswith("crossover: ") for line in lines)


def update_readme() -> None:
    """Rewrite the README's scale table from a run of its command (progress lines and the JSON path left
    out)."""
    import tempfile

    args, _ = _sample()
    with tempfile.TemporaryDirectory() as tmp:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = cli.main([*args, "--json", str(Path(tmp) / "scale.json")])
    if code != 0:
        raise SystemExit(f"harness {' '.join(args)}: exit {code}\n{out.getvalue()}")
    lines = out.getvalue().splitlines()
    first_table = next(k for k, line in enumerate(lines) if line.startswith("machine: "))
    printed = [lines[0]] + [line for line in lines[first_table:] if not line.startswith("json: ")]  # no progress
    while printed and printed[-1] == "":
        printed.pop()
    write_readme_sample(README, SAMPLE_START, args, printed)


if __name__ == "__main__":
    sys.exit(update_readme())


TOUCHED_MIB = 64


def test_peak_memory_counts_forked_workers(tmp_path):
    """A command whose parent and forked child each touch 64 MiB of their own: the peak counts both (the
    largest process's ru_maxrss alone would count one), and no more than both with the interpreters, however
    much this process holds (a child's ru_maxrss starts at it)."""
    held = bytearray(256 << 20)  # noqa: F841 (touched: more than the command's peak)
    script = (f"import os, time\nown = bytearray({TOUCHED_MIB} << 20)\n"
              f"if os.fork() == 0:\n    mine = bytearray({TOUCHED_MIB} << 20)\n    time.sleep(1.5)\n    os._exit(0)\n"
              f"time.sleep(1.5)\nos.wait()\n")
    sample = scale.timed_child([sys.executable, "-c", script], tmp_path, scale._child_env(), tmp_path / "log")
    assert sample["exit_code"] == 0, sample
    assert 2 * TOUCHED_MIB < sample["peak_mib"] < 2 * TOUCHED_MIB + 60, sample
