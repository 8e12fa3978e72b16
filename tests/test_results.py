"""harness.results: the stiff stage's verdict per cell and its console line, and reading a run folder back.

The stiff outcome is a real one (seeded, 14 rays a sweep value, about 0.3 s): the calibrated rtg-f32 and
naive-f32 (naive-f32 is just over its `tiny` threshold at this seed) and a plugin that returns the far root
(outside the required envelope on both families); the variants are that outcome with one list changed."""

from __future__ import annotations

import calendar
import dataclasses
import errno
import json
import math
import re
import time
from pathlib import Path

import pytest

from harness.entrants import resolve
from harness.errors import InputError
from harness.exit_codes import EXIT_FAIL, EXIT_INPUT, EXIT_PASS, EXIT_STALE
from harness.report.console import status_text
from harness.report.shards import SCENE_KEYS, _check_records
from harness.results import (
    ERROR,
    FAIL,
    PASS,
    REPORTED,
    RESULTS_FILE,
    SCHEMA_VERSION,
    XFAIL,
    XPASS,
    SceneResult,
    SweepPoint,
    dumps,
    exit_code,
    format_number,
    header,
    json_safe,
    matrix_summary,
    read_results,
    run_summary,
    run_verdict,
    scene_record,
    status_of,
    stiff_cell_gates,
    stiff_record,
    stiff_summary,
    sweep_summary,
    worst_check,
)
from harness.run import run_scene
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.stiff.families import FAMILIES, VALUE_NAMES
from harness.stiff.measure import stiff_stage

SEED, RAYS = 0, 14
FAR_ROOT = "tests.plugins.faulty:far_root"


@pytest.fixture(scope="module")
def outcome():
    entrants = [resolve(name) for name in ("rtg-f32", "naive-f32", FAR_ROOT)]
    return stiff_stage(entrants, ["far", "tiny"], SEED, RAYS)


def test_a_scenes_status_follows_its_expectation_as_pytests_xfail_does():
    """Expected to pass: passing is pass, failing is fail. Expected to fail (a scene's ``[expect]``): failing
    is xfail and passing is xpass, the expectation out of date."""
    assert {(passed, expected): status_of(passed, expected)
            for passed in (True, False) for expected in ("pass", "fail")} == {
        (True, "pass"): PASS, (False, "pass"): FAIL, (True, "fail"): XPASS, (False, "fail"): XFAIL}


def test_each_cell_is_judged_by_what_gates_its_entrant(outcome):
    cells = stiff_cell_gates(outcome)
    assert {key: c["verdict"] for key, c in cells.items()} == {
        ("rtg-f32", "far"): PASS, ("rtg-f32", "tiny"): PASS, ("naive-f32", "far"): PASS,
        ("naive-f32", "tiny"): FAIL, (FAR_ROOT, "far"): FAIL, (FAR_ROOT, "tiny"): FAIL}, f"seed {SEED}"
    naive = cells[("naive-f32", "tiny")]["gate"]
    limits = outcome.thresholds["naive-f32"]["tiny"]
    cell = outcome.result.cells[("naive-f32", "tiny")]
    assert naive == {"by": "thresholds", "checks": [
        {"metric": "wrong share", "value": cell.wrong_fraction, "limit": limits["wrong_fraction_max"]},
        {"metric": "ulp p99", "value": cell.ulp_p99, "limit": limits["ulp_p99_max"]}]}
    far_root = cells[(FAR_ROOT, "far")]["gate"]
    required = outcome.envelopes[FAR_ROOT]["far"]["required"]
    sweep = outcome.result.cells[(FAR_ROOT, "far")].sweep
    wrong = {v: w for v, w in zip(sweep.parameter, sweep.wrong) if v in required and w}
    assert far_root["by"] == "envelope" and far_root["precision"] == "f64" and far_root["required"] == required
    assert far_root["errs_at"] == list(wrong) and far_root["wrong_at"] == list(wrong.values()) != []


def test_expectations_and_missing_limits_change_the_verdict(outcome):
    # As stiff_stage makes it: an expected failure moves from the violations to `expected`.
    flagged = dataclasses.replace(
        outcome, expected=[{"entrant": FAR_ROOT, "family": "tiny"}],
        envelope_violations=[v for v in outcome.envelope_violations if v.family != "tiny"],
        unexpected_passes=[{"entrant": "rtg-f32", "family": "far", "source": "harness.toml"}])
    cells = stiff_cell_gates(flagged)
    assert cells[("rtg-f32", "far")]["verdict"] == XPASS and cells[(FAR_ROOT, "tiny")]["verdict"] == XFAIL
    assert cells[(FAR_ROOT, "far")]["verdict"] == FAIL, "an envelope violation outranks nothing expected"

    # rtg-f32 calibrated on `tiny` only, and without a ulp limit there: one check; `far` reported, not gated.
    only_share = {"wrong_fraction_max": outcome.thresholds["rtg-f32"]["tiny"]["wrong_fraction_max"]}
    cells = stiff_cell_gates(dataclasses.replace(outcome, thresholds={"rtg-f32": {"tiny": only_share}}))
    assert [c["metric"] for c in cells[("rtg-f32", "tiny")]["gate"]["checks"]] == ["wrong share"]
    assert cells[("rtg-f32", "far")]["verdict"] == REPORTED
    assert cells[("rtg-f32", "far")]["gate"]["by"] == "none" and "no calibrated thresholds" in \
        cells[("rtg-f32", "far")]["gate"]["why"]
    assert cells[("naive-f32", "tiny")]["gate"]["by"] == "envelope", "uncalibrated now: its class's envelope"

    ungated = {**outcome.envelopes, FAR_ROOT: {**outcome.envelopes[FAR_ROOT],
                                               "far": {**outcome.envelopes[FAR_ROOT]["far"], "gated": False}}}
    cells = stiff_cell_gates(dataclasses.replace(outcome, envelopes=ungated, envelope_violations=[]))
    assert cells[(FAR_ROOT, "far")]["verdict"] == REPORTED
    assert cells[(FAR_ROOT, "far")]["gate"] == {"by": "none", "why": "invalid input not claimed (no HANDLES_INVALID)"}


def test_a_scene_record_holds_what_its_readers_read(tmp_path):
    """scene_record's keys and values as results.json's readers take them: the shard merge's schema
    (SCENE_KEYS), the console's expectation, the files a run writes, the stages that have checks; an error's
    record lists no file. A real run of a shipped scene, then the same scene as a stale-reference error."""
    scene = load_scene(DEFAULT_SCENES_DIR / "single_flat_sphere" / SCENE_FILE)
    result = run_scene(scene, resolve("rtg-f32"), tmp_path / "single_flat_sphere")
    expectation = {"verdict": "fail", "reason": "a known fault", "source": "harness.toml: [expect] rtg-f32"}
    record = scene_record(dataclasses.replace(result, status=XPASS, expectation=expectation))
    error = scene_record(SceneResult("single_flat_sphere", "", ERROR, error="stale reference", fix="run this",
                                     stale=True, stages=result.stages))
    for each in (record, error):
        _check_records(tmp_path / RESULTS_FILE, "scenes", [json.loads(json.dumps(json_safe(each)))], SCENE_KEYS)
    assert (error["files"], error["stale"], error["fix"]) == ({}, True, "run this")
    assert record["files"]["page"] == "single_flat_sphere/index.html"
    for key in ("custom_exr", "reference_exr"):
        assert (tmp_path / "single_flat_sphere" / record["files"][key]).is_file(), key
    assert status_text(record).startswith("XPASS (expected to fail, passed: update harness.toml: [expect] rtg-f32")
    assert record["worst"] == worst_check(record["checks"]) and record["worst"]["checks"] == len(record["checks"])
    with_checks = {c.stage for c in result.verdict.checks}
    assert record["checked_stages"] == [s for s in result.stages if s in with_checks] and with_checks, with_checks
    unchecked = dataclasses.replace(result, stages=(*result.stages, "secondary"))
    assert scene_record(unchecked)["checked_stages"] == record["checked_stages"], "a stage with no check is not"


def test_the_run_verdict_is_its_worst_scene_or_the_stiff_stage():
    assert run_verdict([PASS, XFAIL]) == PASS, "no stiff failure unless said"
    assert run_verdict([PASS, XFAIL], stiff_failed=True) == run_verdict([PASS, XPASS]) == FAIL
    assert run_verdict([FAIL, ERROR]) == ERROR


def test_a_run_summary_counts_sorts_and_keeps_what_it_is_given():
    """run_summary: the scenes worst first with a count per status, the verdict from them and the stiff stage,
    the command, the timings and the shard as given (the merge checks the shard; a missing one is None)."""
    records = [scene_record(SceneResult(name, "", status)) for name, status in
               (("b", PASS), ("a", PASS), ("c", XFAIL), ("d", FAIL))]
    summary = run_summary(records, command="harness run --shard 1/2", intersector="rtg-f32", refresh_command="x",
                          stability={"verdict": PASS}, timings={"stiff": 1.5}, shard={"k": 1, "n": 2})
    assert [r["name"] for r in summary["scenes"]] == ["d", "c", "a", "b"]
    assert summary["counts"] == {ERROR: 0, FAIL: 1, XPASS: 0, XFAIL: 1, PASS: 2}
    assert (summary["verdict"], summary["command"], summary["timings"], summary["shard"]) == (
        FAIL, "harness run --shard 1/2", {"stiff": 1.5}, {"k": 1, "n": 2})
    passing = [r for r in records if r["status"] != FAIL]
    assert run_summary(passing, command="c", intersector="i", refresh_command="x")["verdict"] == PASS
    stiff = run_summary(passing, command="c", intersector="i", refresh_command="x", stability={"verdict": FAIL})
    assert (stiff["verdict"], stiff["timings"], stiff["shard"]) == (FAIL, {}, None)


def test_a_runs_exit_code_missing_reference_first_then_stale_then_the_gate():
    """exit_code of one run's summary (harness/exit_codes.py): 2 where a scene's reference is missing or
    unreadable, else 3 where one is stale, else 1 for a failed gate, 0 for a pass; a summary without scenes
    (nothing judged) by its verdict alone."""
    missing, stale = {"status": ERROR}, {"status": ERROR, "stale": True}
    passing = {"status": PASS, "stale": False}
    assert exit_code({"verdict": ERROR, "scenes": [stale, missing]}) == EXIT_INPUT == 2
    assert exit_code({"verdict": ERROR, "scenes": [passing, stale]}) == EXIT_STALE == 3
    assert exit_code({"verdict": FAIL, "scenes": [passing]}) == EXIT_FAIL == 1
    assert exit_code({"verdict": PASS, "scenes": [passing]}) == exit_code({"verdict": PASS}) == EXIT_PASS == 0
    assert exit_code({"verdict": FAIL}) == EXIT_FAIL


def test_numbers_read_as_counts_below_1e15_and_three_digits_otherwise():
    assert [format_number(v) for v in (7, 123456, 42.0, 999999999999999.0, 1e15, 0.000123456, "nan")] == [
        "7", "123456", "42", "999999999999999", "1e+15", "0.000123", "nan"]


def test_the_console_line_names_the_first_failure_or_what_was_checked(outcome):
    first = outcome.envelope_violations[0]
    assert outcome.line() == (f"stiff: FAIL ({len(outcome.envelope_violations)} outside the required envelopes; "
                              f"first: {first.line()})")
    thresholds_only = dataclasses.replace(outcome, envelope_violations=[])
    assert thresholds_only.line() == (f"stiff: FAIL ({len(outcome.violations)} outside thresholds; first: "
                                      f"{outcome.violations[0].line()})")
    xpass = [{"entrant": "rtg-f32", "family": "far", "source": "harness.toml: [stiff] rtg-f32"},
             {"entrant": "naive-f32", "family": "tiny", "source": "elsewhere"}]
    assert dataclasses.replace(outcome, unexpected_passes=xpass).line() == (
        "stiff: FAIL (rtg-f32 holds far, expected to fail: update harness.toml: [stiff] rtg-f32)")
    clean = dataclasses.replace(outcome, envelope_violations=[], violations=[])
    assert clean.line() == (f"stiff: PASS (2 families; within the required envelopes for {FAR_ROOT}; "
                            "within the calibrated thresholds of rtg-f32, naive-f32)")
    one = dataclasses.replace(clean, result=dataclasses.replace(clean.result, families=["far"]),
                              thresholds={})
    assert one.line() == f"stiff: PASS (1 family; within the required envelopes for rtg-f32, naive-f32, {FAR_ROOT})"


def test_read_results_names_the_file_and_what_is_wrong(tmp_path):
    assert read_results_error(tmp_path) == f"{tmp_path}: not a run folder (no {RESULTS_FILE})"
    path = tmp_path / RESULTS_FILE
    path.write_text("{not json")
    assert read_results_error(tmp_path).startswith(f"{path}: invalid JSON (")
    for content, found in (({"schema": SCHEMA_VERSION - 1}, SCHEMA_VERSION - 1), ([1, 2], None), ({}, None)):
        path.write_text(json.dumps(content))
        assert read_results_error(tmp_path) == (
            f"{path}: schema: expected {SCHEMA_VERSION}, got {found!r} "
            "(written by another version of the harness: run it again)"), content
    path.write_text(json.dumps({"schema": SCHEMA_VERSION, "verdict": "pass"}))
    assert read_results(tmp_path) == {"schema": SCHEMA_VERSION, "verdict": "pass"}


def test_read_results_reports_a_file_it_cannot_read(tmp_path, monkeypatch):
    path = tmp_path / RESULTS_FILE
    path.write_text("{}")

    def denied(self, *args, **kwargs):  # as root, no file mode makes a read fail
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(Path, "read_text", denied)
    assert read_results_error(tmp_path) == f"{path}: cannot read: Permission denied"


def read_results_error(run_dir) -> str:
    with pytest.raises(InputError) as error:
        read_results(run_dir)
    return str(error.value)


def _entrant(verdict: str, scenes: list[dict], **extra) -> dict:
    return {"verdict": verdict, "counts": {"pass": len(scenes)}, "scenes": scenes, **extra}


def _scene(name: str, status: str, files: dict) -> dict:
    checks = [{"stage": "hits", "metric": "t_rel_err_p99", "key": "t_rel_err_p99_max", "value": 1e-6,
               "limit": 1e-5, "passed": True}]
    return {"name": name, "status": status, "seconds": 0.5, "files": files, "checks": checks,
            "previous": {"status": "fail"}}


def test_the_matrix_summary_keeps_each_entrants_verdict_pages_and_history():
    files = {"page": "far/index.html", "thumb_custom": "thumb_custom.png", "custom_exr": "custom.exr"}
    good = _entrant(PASS, [_scene("far", PASS, files)], previous={"verdict": "fail"},
                    sweep={"page": "sweep/sweep.html"}, stability={"verdict": PASS})
    bad = _entrant(FAIL, [_scene("far", ERROR, {})])  # an errored scene writes no files
    summary = matrix_summary([("rtg-f32", "rtg-f32", good), ("mine", "mine", bad)], command="harness run")
    assert summary["verdict"] == FAIL and summary["command"] == "harness run"
    first, second = summary["entrants"]
    assert first["previous"] == {"verdict": "fail"} and second["previous"] is None
    assert first["sweep_page"] == "rtg-f32/sweep/sweep.html" and second["sweep_page"] == ""
    assert first["stiff"] == {"verdict": PASS, "page": "rtg-f32/stability.html"} and second["stiff"] is None
    assert first["counts"] == {"pass": 1} and first["exit_code"] == 0
    (scene,) = first["scenes"]
    assert scene["page"] == "rtg-f32/far/index.html" and scene["previous"] == {"status": "fail"}
    assert scene["thumbnails"] == {"thumb_custom": "rtg-f32/far/thumb_custom.png"}
    assert scene["worst"]["fraction"] == pytest.approx(0.1)
    assert second["scenes"][0]["page"] == "" and second["scenes"][0]["thumbnails"] == {}
    errored = matrix_summary([("a", "a", good), ("b", "b", _entrant(ERROR, []))], command="x")
    assert errored["verdict"] == ERROR
    assert matrix_summary([("a", "a", good)], command="x")["verdict"] == PASS
    # The matrix's exit code is the worst of its entrants' (a stale reference, 3, outranks a failed gate, 1).
    stale = _entrant(ERROR, [{**_scene("far", ERROR, {}), "stale": True}])
    assert [e["exit_code"] for e in summary["entrants"]] == [0, 2]
    assert exit_code(summary) == 2 and exit_code(matrix_summary([("a", "a", good), ("s", "s", stale)],
                                                                command="x")) == 3


def test_the_stiff_record_holds_the_families_verdict_lists_and_twins(outcome):
    twins = {"rtg-f32-drjit": "rtg-f32"}
    expected = [{"entrant": FAR_ROOT, "family": "tiny"}]
    xpass = [{"entrant": "rtg-f32", "family": "far", "source": "harness.toml"}]
    record = stiff_record(dataclasses.replace(outcome, twins=twins, expected=expected, unexpected_passes=xpass))
    assert record["verdict"] == FAIL and record["twins"] == twins
    assert record["expected_failures"] == expected and record["unexpected_passes"] == xpass
    assert record["envelope_violations"] == [v.record() for v in outcome.envelope_violations] != []
    assert record["violations"] == [v.__dict__ for v in outcome.violations] != []
    far = record["families"]["far"]
    assert far["sweep"] == list(FAMILIES["far"].sweep) and far["value_names"] == list(VALUE_NAMES.get("far", ()))
    coded = stiff_record(stiff_stage([resolve("rtg-f32")], ["invalid"], SEED, RAYS))["families"]["invalid"]
    assert coded["value_names"] == list(VALUE_NAMES["invalid"]) != [], "codes, not quantities: named"
    assert len(record["cells"]) == 6 and record["gated_entrants"] == ["rtg-f32", "naive-f32"]
    clean = dataclasses.replace(outcome, violations=[], envelope_violations=[])
    assert stiff_record(clean)["verdict"] == PASS


def test_a_line_with_every_entrant_calibrated_names_only_the_thresholds(outcome):
    calibrated = [e for e in outcome.result.entrants if e in outcome.thresholds]
    only = dataclasses.replace(outcome, violations=[], envelope_violations=[],
                               result=dataclasses.replace(outcome.result, entrants=calibrated))
    assert only.line() == "stiff: PASS (2 families; within the calibrated thresholds of rtg-f32, naive-f32)"


def test_the_header_time_is_utc_whatever_the_machines_zone(monkeypatch):
    """created_utc is UTC to the second, in ISO 8601 with a Z, also on a machine whose zone is not UTC."""
    monkeypatch.setenv("TZ", "Etc/GMT+5")  # five hours behind UTC
    time.tzset()
    try:
        before = time.time()
        stamp = header("harness run")["created_utc"]
        after = time.time()
    finally:
        monkeypatch.undo()
        time.tzset()
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", stamp), stamp
    seconds = calendar.timegm(time.strptime(stamp, "%Y-%m-%dT%H:%M:%SZ"))
    assert int(before) <= seconds <= after, (stamp, before)


def test_results_json_is_indented_by_two_with_non_finite_values_as_strings():
    """The text a reviewer diffs: two-space indents, one value a line, a final newline; NaN and infinities as
    the strings json_safe writes (JSON has neither)."""
    assert dumps({"a": [1, math.nan], "b": {"c": -math.inf}}) == (
        '{\n  "a": [\n    1,\n    "nan"\n  ],\n  "b": {\n    "c": "-inf"\n  }\n}\n')


def test_stiff_and_sweep_summaries_start_with_the_run_header(outcome):
    summary = stiff_summary(outcome, command="harness stiff")
    assert summary["command"] == "harness stiff" and summary["schema"] == SCHEMA_VERSION and summary["run_id"]
    assert summary["verdict"] == FAIL and summary["stability"] == stiff_record(outcome) | {
        "seconds": summary["stability"]["seconds"]}
    point = SweepPoint("far", "rtg-f32", 0.5, 1e-7, 0.0, 100, pareto=True)
    suite = SweepPoint("suite", "rtg-f32", 1.5, 2e-7, 0.0, 300)
    sweep = sweep_summary([point], [suite], command="harness sweep", repeats=3)
    assert sweep["verdict"] == "measured" and sweep["command"] == "harness sweep" and sweep["run_id"]
    assert sweep["sweep"] == {"repeats": 3, "points": [dataclasses.asdict(point)],
                              "suite": [dataclasses.asdict(suite)]}
