"""What a run says in a log, in JUnit and to GitHub Actions: a header, one line per failing check with its value,
limit, how far over, the count with its denominator and the ray classes, a pytest-style tally; the job summary's
table, ``::error`` annotations escaped by GitHub's rules; the README's sample of a failing log, as the CLI prints it.

``python -m tests.test_console`` regenerates the README's sample from a real run."""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import sys
import xml.etree.ElementTree as ET
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from harness import __version__
from harness.cli import main
from harness.report import ci, console
from harness.results import ERROR, FAIL, PASS, XFAIL, XPASS, SceneResult, check_evidence
from tests.conftest import write_readme_sample

ROOT = Path(__file__).parent.parent
README = ROOT / "README.md"
FAULTY = "tests.plugins.faulty:far_root"
SCENES = ("far_sphere", "near_clip_spheres")
SAMPLE_START = "<!-- failing-log: `python -m tests.test_console` writes this block from a real run -->"
_COUNT = r"\d+ (failed|passed|xfailed|xpassed|errors?)"
TALLY = re.compile(rf"^=== {_COUNT}(, {_COUNT})* in \d+(\.\d+)? s ===$")


def _cli(argv: list[str], env: dict[str, str] | None = None) -> tuple[int, list[str]]:
    """Run the CLI in this process with ``env`` set (and GitHub's variables cleared otherwise): its exit code
    and stdout lines."""
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)  # paths in the log relative to the repository, as in CI
        for name in ("GITHUB_ACTIONS", "GITHUB_STEP_SUMMARY"):
            mp.delenv(name, raising=False)
        for name, value in (env or {}).items():
            mp.setenv(name, value)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
            code = main(argv)
    return code, out.getvalue().splitlines()


@pytest.fixture(scope="module")
def failing_run(tmp_path_factory):
    """The faulty plugin (the far root of every sphere) on two scenes, as GitHub Actions runs it."""
    tmp = tmp_path_factory.mktemp("console")
    summary_file = tmp / "step_summary.md"
    summary_file.write_text("earlier step\n")
    code, lines = _cli(["run", *SCENES, "--intersector", FAULTY, "--no-stiff", "--reports", str(tmp / "r"),
                        "--junit", str(tmp / "junit.xml"), "--json", str(tmp / "results.json")],
                       {"GITHUB_ACTIONS": "true", "GITHUB_STEP_SUMMARY": str(summary_file)})
    return {"code": code, "lines": lines, "summary": json.loads((tmp / "results.json").read_text()),
            "step_summary": summary_file.read_text(), "junit": ET.parse(tmp / "junit.xml").getroot()}


def _scene_block(lines: list[str], scene: str) -> tuple[str, list[str]]:
    """A scene's status line and the indented lines under it."""
    at = next(k for k, line in enumerate(lines) if line.startswith(f"[{FAULTY}] {scene}: "))
    below = []
    for line in lines[at + 1:]:
        if not line.startswith(console.INDENT):
            break
        below.append(line[len(console.INDENT):])
    return lines[at], below


# --- the log ------------------------------------------------------------------------------------------

def test_header_names_versions_intersector_and_scenes(failing_run):
    header = failing_run["lines"][0]
    assert header.startswith(f"harness {__version__} -- Mitsuba {metadata.version('mitsuba')} "), header
    assert f"Dr.Jit {metadata.version('drjit')} -- intersector {FAULTY} -- 2 scenes from reference_scenes" in header
    assert re.search(r"Mitsuba \S+ (scalar|llvm_ad|cuda_ad)_rgb,", header), header


def test_one_line_per_failing_check_with_value_limit_and_how_far_over(failing_run):
    records = {r["name"]: r for r in failing_run["summary"]["scenes"]}
    for scene in SCENES:
        status, below = _scene_block(failing_run["lines"], scene)
        failing = [c for c in records[scene]["checks"] if not c["passed"]]
        assert re.search(rf": FAIL \({len(failing)} of {len(records[scene]['checks'])} checks over their limits, "
                         r"\d+(\.\d+)? s\)$", status), status
        check_lines = [line for line in below if not line.startswith("diagnosis: ")]
        assert [line.split(":")[0] for line in check_lines] == [f"{c['stage']} {c['metric']}" for c in failing]
        for check, line in zip(failing, check_lines):
            assert "; limit " in line, line
            if check["limit"] > 0:  # how far over: value / limit
                shown = re.search(r": ([\d.e+,]+)x the limit", line).group(1).replace(",", "")
                assert float(shown) == pytest.approx(check["value"] / check["limit"], rel=0.05), line


def test_count_checks_give_the_denominator_the_classes_and_the_first_pixel(failing_run):
    record = next(r for r in failing_run["summary"]["scenes"] if r["name"] == "near_clip_spheres")
    hits = record["metrics"]["hits"]
    _, below = _scene_block(failing_run["lines"], "near_clip_spheres")
    line = next(line for line in below if line.startswith("hits custom_wrong: "))
    first = next(e for e in record["examples"] if e["class"] in ("wrong sphere", "wrong root"))
    assert line == (f"hits custom_wrong: {hits['custom_wrong']:,} of {hits['rays']:,} rays "
                    f"({100 * hits['custom_wrong'] / hits['rays']:.2g} %), {hits['custom wrong sphere']:,} "
                    f"wrong-sphere hits, {hits['custom wrong root']:,} wrong-root hits; limit 0; first at pixel "
                    f"(row {first['row']}, col {first['col']})")
    _, below = _scene_block(failing_run["lines"], "far_sphere")
    assert any(", all wrong-root hits; limit 0" in line for line in below), below
    pixels = next(line for line in below if line.startswith("shading pixel_fail_fraction: "))
    assert re.search(r": [\d,]+ of 19,200 pixels \(\d+ %\) over tolerance; limit 0\.1 %: \d+x the limit; "
                     r"worst pixel \(row \d+, col \d+\), abs error [\d.]+$", pixels), pixels


def test_tally_counts_the_statuses_and_the_report_ends_the_log(failing_run):
    lines = failing_run["lines"]
    assert failing_run["code"] == 1
    assert TALLY.match(lines[-2]) and lines[-2].startswith("=== 2 failed in "), lines[-2]
    assert lines[-1].startswith("report: ") and lines[-1].endswith("index.html")


def test_tally_format():
    statuses = [FAIL] * 2 + [PASS] * 14 + [XFAIL] * 2
    assert console.tally_line(statuses, 41.2) == "=== 2 failed, 14 passed, 2 xfailed in 41 s ==="
    assert console.tally_line([PASS, XPASS, ERROR, ERROR], 4.24, ["stiff failed"]) == \
        "=== 1 passed, 1 xpassed, 2 errors, stiff failed in 4.2 s ==="
    assert console.tally_line([], 0.123) == "=== no scenes in 0.12 s ==="
    assert TALLY.match(console.tally_line(statuses, 41.2))


def test_check_line_of_a_synthetic_record():
    """The issue's example, from a record as results.json holds it (NaN as a string)."""
    record = {"name": "far_sphere", "status": FAIL, "metrics": {"hits": {
        "rays": 19200, "custom false hit": 128, "custom wrong root": 0}},
        "examples": [{"class": "false hit", "row": 3, "col": 70}], "evidence": {}}
    check = {"stage": "hits", "metric": "custom_wrong", "value": 128.0, "limit": 0.0, "passed": False}
    assert console.check_line(record, check) == ("hits custom_wrong: 128 of 19,200 rays (0.67 %), all false hits; "
                                                 "limit 0; first at pixel (row 3, col 70)")
    check = {"stage": "hits", "metric": "t_rel_err_p99", "value": 4.2e-5, "limit": 1e-5, "passed": False}
    assert console.check_line(record, check) == "hits t_rel_err_p99: 4.2e-05; limit 1e-05: 4.2x the limit"
    check = {"stage": "hits", "metric": "t_rel_err_max", "value": "nan", "limit": 1e-3, "passed": False}
    assert console.check_line(record, check) == "hits t_rel_err_max: not finite; limit 0.001"


@pytest.mark.parametrize("stride, said", [(1, ""), (2, " (those of every 2nd pixel)"),
                                          (12, " (those of every 12th pixel)"), (21, " (those of every 21st pixel)"),
                                          (113, " (those of every 113th pixel)")])
def test_a_sampled_shadow_stage_says_its_rays_are_a_sample(stride, said):
    """Where a large image's shadow rays are judged at every s-th pixel (TraceLog's sample), the failing line says
    so beside the count; where every ray is judged (stride 1) it says nothing more."""
    record = {"name": "big", "status": FAIL, "metrics": {"shadows": {
        "shadow_rays": 54304, "shadow_false_occlusions": 3, "shadow_leaks": 0, "shadow_pixel_stride": stride}},
        "examples": [], "evidence": {}}
    check = {"stage": "shadows", "metric": "shadow_wrong", "value": 3.0, "limit": 0.0, "passed": False}
    assert console.check_line(record, check) == (f"shadows shadow_wrong: 3 of 54,304 shadow rays (0.0055 %){said}, "
                                                 "all false occlusions; limit 0"), stride


def test_evidence_points_at_the_worst_pixel():
    """Row-major pixels: a non-finite t error is the worst; mirrors' and glass's pixels are the secondary
    stage's; the smallest p-value is the z-test's worst."""
    t = np.zeros((2, 3))
    t[1, 2], t[0, 1] = 0.5, np.nan
    index = np.zeros(6, dtype=int)
    index[5] = -1  # a miss: not a hit on the exact sphere
    abs_err = np.array([[0.1, 0.9, 0.0], [0.3, 0.0, 0.2]])
    over = abs_err > 0.05
    secondary = np.array([[False, True, False], [False, False, False]])
    p_value = np.array([[0.5, 0.5, 1e-9], [0.5, 0.5, 0.5]])
    maps = {"t_rel_err": t, "custom_index": index, "exact_index": np.zeros(6, dtype=int), "abs_err": abs_err,
            "over_tolerance": over, "secondary_pixels": secondary, "p_value": p_value}
    evidence = check_evidence(SceneResult("s", "", FAIL, maps=maps, thresholds={"t_rel_err_p99_max": 0.1}))
    assert evidence["t_rel_err_max"]["pixel"] == [0, 1]
    assert evidence["t_rel_err_p99"] == {"over": 1, "of": 5}  # the NaN; the 0.5 lies on the miss
    assert evidence["pixel_fail_fraction"] == {"pixel": [1, 0], "value": 0.3}
    assert evidence["secondary_fail_fraction"] == {"pixel": [0, 1], "value": 0.9}
    assert evidence["mc_fail_fraction"]["pixel"] == [0, 2]


def test_evidence_at_its_edges():
    """A t error exactly at the p99 limit is not over it; the worst t error's value is given; a non-finite
    colour error (NaN) is the worst pixel, shown as inf; a mirror pixel within its tolerance is not the
    secondary stage's worst however large its error, and with none over there is no secondary entry; a NaN
    p-value (a non-finite pixel) is the z-test's worst, ahead of a p-value of 0."""
    t = np.array([[0.1, 0.05, 0.0]])
    ones = np.ones(3, dtype=int)
    abs_err = np.array([[0.2, np.nan, 0.5]])
    over = np.array([[True, True, False]])
    mirror = np.array([[True, False, True]])
    p_value = np.array([[0.5, 0.0, np.nan]])
    maps = {"t_rel_err": t, "custom_index": ones, "exact_index": ones, "abs_err": abs_err, "over_tolerance": over,
            "secondary_pixels": mirror, "p_value": p_value}
    evidence = check_evidence(SceneResult("s", "", FAIL, maps=maps, thresholds={"t_rel_err_p99_max": 0.1}))
    assert evidence["t_rel_err_max"] == {"pixel": [0, 0], "value": 0.1}
    assert evidence["t_rel_err_p99"] == {"over": 0, "of": 3}, "at the limit is within it"
    assert evidence["pixel_fail_fraction"] == {"pixel": [0, 1], "value": math.inf}
    assert evidence["secondary_fail_fraction"] == {"pixel": [0, 0], "value": 0.2}
    assert evidence["mc_fail_fraction"]["pixel"] == [0, 2] and math.isnan(evidence["mc_fail_fraction"]["value"])
    within = check_evidence(SceneResult("s", "", FAIL, maps={**maps, "over_tolerance": over & ~mirror}))
    assert "secondary_fail_fraction" not in within and within["pixel_fail_fraction"]["pixel"] == [0, 1]


# --- JUnit --------------------------------------------------------------------------------------------

def test_junit_failure_states_the_counts_then_the_limits_reason(failing_run):
    case = next(c for c in failing_run["junit"].iter("testcase")
                if c.get("classname") == "harness.far_sphere" and c.get("name") == "hits")
    failure = case.find("failure")
    record = next(r for r in failing_run["summary"]["scenes"] if r["name"] == "far_sphere")
    hits = record["metrics"]["hits"]
    message, text = failure.get("message"), failure.text
    assert f"hits custom_wrong: {hits['custom_wrong']:,} of {hits['rays']:,} rays" in message
    assert "x the limit" in message
    reason = next(c["reason"] for c in record["checks"] if c["metric"] == "custom_wrong")
    assert reason not in message, "the limit's reason is not the diagnosis"
    assert f"Limit's reason (custom_wrong <= 0, gate.custom_wrong_max): {reason}" in text.splitlines()
    assert text.index("hits custom_wrong: ") < text.index("Limit's reason")


# --- GitHub Actions ------------------------------------------------------------------------------------

def test_escaping_follows_githubs_rules():
    assert ci.escape_data("50 %\r\nnext: a, b") == "50 %25%0D%0Anext: a, b"
    assert ci.escape_property("50 %\r\nnext: a, b") == "50 %25%0D%0Anext%3A a%2C b"
    assert ci.command("error", "2 of 3\nrays: 66 %", file="a,b:c.toml", title="x failed", line="") == \
        "::error file=a%2Cb%3Ac.toml,title=x failed::2 of 3%0Arays: 66 %25"


def test_annotations_name_the_scene_file_and_escape(failing_run):
    lines = [line for line in failing_run["lines"] if line.startswith("::")]
    assert len(lines) == 2, lines
    far = next(line for line in lines if "title=far_sphere failed" in line)
    assert far.startswith("::error file=reference_scenes/far_sphere/scene.toml,title=far_sphere failed::hits "
                          "custom_wrong: "), far
    assert "%0A" in far and "%25" in far and "\n" not in far and " %)" not in far


def test_annotations_warn_on_xpass_and_stale():
    records = [{"name": "a", "status": XPASS, "checks": [], "seconds": 1.0, "expectation": None},
               {"name": "b", "status": ERROR, "stale": True, "error": "x.exr: stale: re-render it", "seconds": 0},
               {"name": "c", "status": ERROR, "stale": False, "error": "x.exr: missing", "seconds": 0},
               {"name": "d", "status": PASS, "checks": [], "seconds": 1.0}]
    lines = ci.annotations([("i", {"scenes": records})], lambda name: Path(name) / "scene.toml", cwd=Path.cwd())
    assert [line.split(" ", 1)[0] for line in lines] == ["::warning", "::warning", "::error"]
    assert lines[0].startswith("::warning file=a/scene.toml,title=a passed unexpectedly::XPASS (expected to fail")


def test_step_summary_is_a_markdown_table_with_the_tally(failing_run):
    text = failing_run["step_summary"]
    assert text.startswith("earlier step\n### harness run: FAIL\n"), "appended, never overwritten"
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert rows[0] == "| scene | intersector | status | worst check (value / limit) | time |"
    assert rows[1] == "| --- | --- | --- | --- | --- |" and len(rows) == 2 + len(SCENES)
    for scene in SCENES:
        row = next(r for r in rows if r.startswith(f"| {scene} |"))
        cells = [c.strip() for c in row.strip("|").split(" | ")]
        assert cells[1] == FAULTY and cells[2] == "❌ FAIL" and cells[3].startswith("hits custom_wrong ")
        assert re.fullmatch(r"hits custom_wrong [\d,]+ / 0", cells[3]) and cells[4].endswith(" s"), row
    assert re.search(r"^\*\*2 failed in \d+(\.\d+)? s\*\*$", text, re.M), text


def test_no_ci_output_outside_github(tmp_path):
    code, lines = _cli(["run", "single_flat_sphere", "--intersector", "rtg-f32", "--no-stiff",
                        "--reports", str(tmp_path)])
    assert code == 0 and not any(line.startswith("::") for line in lines)
    assert lines[1].startswith("[rtg-f32] single_flat_sphere: PASS (5 checks, ") and "; nearest its limit: " in lines[1]
    assert TALLY.match(lines[-2]) and lines[-2].startswith("=== 1 passed in "), lines


# --- the README's sample ------------------------------------------------------------------------------

def _sample() -> tuple[list[str], list[str]]:
    """The README's failing log: the command's arguments and the lines it printed."""
    text = README.read_text()
    block = text.split(SAMPLE_START, 1)[1].split("```", 2)[1]
    language, command, *lines = block.strip("\n").splitlines()
    assert language == "text", "the sample is a ```text block"
    assert command.startswith("$ harness "), command
    return command[len("$ harness "):].split(), lines


def _normalized(line: str) -> str:
    """A log line without what differs between machines and runs: times, versions, the run folder."""
    line = re.sub(r"^harness \S+ -- Mitsuba \S+ \S+, Dr\.Jit \S+ --", "harness V -- Mitsuba V, Dr.Jit V --", line)
    line = re.sub(r"\b\d+(\.\d+)? s\b", "T s", line)
    return re.sub(r"^report: .*", "report: PATH", line)


def _run_sample(args: list[str], reports: Path) -> list[str]:
    _, lines = _cli([*args, "--reports", str(reports)])
    return lines


def test_readme_sample_is_what_the_cli_prints(tmp_path):
    args, lines = _sample()
    assert args[0] == "run" and args[args.index("--intersector") + 1] == FAULTY
    assert 2 <= len(args[1:args.index("--intersector")]) <= 3, "two or three scenes"
    printed = _run_sample(args, tmp_path)
    assert [_normalized(line) for line in lines] == [_normalized(line) for line in printed], \
        "regenerate the README's sample: python -m tests.test_console"


def update_readme() -> None:
    """Rewrite the README's sample from a run of its command (the report's folder shown as ``reports/...``)."""
    import tempfile

    args, _ = _sample()
    with tempfile.TemporaryDirectory() as tmp:
        printed = _run_sample(args, Path(tmp))
    printed = [re.sub(r"^report: .*/(\w+-\d+)/index\.html$", r"report: reports/\1/index.html", line)
               for line in printed]
    write_readme_sample(README, SAMPLE_START, args, printed)


if __name__ == "__main__":
    sys.exit(update_readme())


@pytest.mark.parametrize("block", [1, 2, 3, 5, 1 << 18])
def test_evidence_in_blocks_is_the_whole_images(block, monkeypatch):
    """check_evidence walks the maps a block of pixels at a time (harness.blocks): the worst pixel is the
    first of the largest rank over all blocks (a tie in a later block does not win, a block with no hit on
    the exact sphere or no pixel over tolerance gives nothing), the counts add up; as np.argmax of them all."""
    import harness.blocks

    monkeypatch.setattr(harness.blocks, "BLOCK", block)
    t = np.array([[0.0, 0.3, 0.2], [0.3, np.inf, 0.1], [0.3, 0.05, 0.0]])
    index = np.array([-1, 0, 0, 0, -1, 0, 0, 0, -1])  # the inf lies on a miss; 0.3 three times, first at (0, 1)
    abs_err = np.array([[0.0, 0.4, 0.1], [0.4, 0.0, np.nan], [0.4, 0.0, 0.2]])
    over = np.array([[False, True, False], [True, False, False], [True, False, True]])
    mirror = np.array([[False, False, False], [True, False, False], [True, False, False]])
    maps = {"t_rel_err": t, "custom_index": index, "exact_index": np.zeros(9, dtype=int), "abs_err": abs_err,
            "over_tolerance": over, "secondary_pixels": mirror}
    evidence = check_evidence(SceneResult("s", "", FAIL, maps=maps, thresholds={"t_rel_err_p99_max": 0.15}))
    assert evidence["t_rel_err_max"] == {"pixel": [0, 1], "value": 0.3}, block
    assert evidence["t_rel_err_p99"] == {"over": 4, "of": 6}, block
    assert evidence["pixel_fail_fraction"] == {"pixel": [0, 1], "value": 0.4}, block
    assert evidence["secondary_fail_fraction"] == {"pixel": [1, 0], "value": 0.4}, block
