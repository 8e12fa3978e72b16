"""The results layer: what a run found, in one vocabulary, and ``results.json``.

Everything above the judge speaks this module's language: the statuses of a
scene, :class:`SceneResult`, the stiff stage's :class:`StiffOutcome`, the run's
verdict and exit code (:func:`run_verdict`, :func:`exit_code`: computed here
only), the ``results.json`` schema (built by :func:`scene_record` and
:func:`run_summary`, written by :func:`write_results`, read back by
:func:`read_results`, all with :data:`SCHEMA_VERSION`), number formatting,
and the run folders (:func:`harness.outputs.new_run_dir`, :func:`harness.outputs.point_latest`, also
importable from here).

The report, merge, JUnit, the suite and the CLI use it; it imports no renderer,
no judge and no report.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from harness import __version__, gate
from harness.blocks import blocks
from harness.errors import InputError
from harness.exit_codes import (  # noqa: F401  (the documented exit codes, importable from here too)
    EXIT_FAIL,
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_PASS,
    EXIT_STALE,
)
from harness.outputs import new_run_dir, point_latest  # noqa: F401  (the run folders, named here too)
from harness.stiff.envelopes import EnvelopeViolation, judged_precision
from harness.stiff.families import FAMILIES, VALUE_NAMES
from harness.stiff.stability import StabilityResult
from harness.stiff.thresholds import CALIBRATE_COMMAND, Violation

SCHEMA_VERSION = 1
"""Version of the ``results.json`` layout; :func:`read_results` refuses any other."""
RESULTS_FILE = "results.json"
THUMBNAIL_KEYS = ("thumb_custom", "thumb_reference", "thumb_diff")
"""A scene record's ``files`` keys of the index's thumbnails (:mod:`harness.report.index_figures`)."""

PASS, FAIL, ERROR = "pass", "fail", "error"
XFAIL, XPASS = "xfail", "xpass"
"""A scene's ``[expect]`` says the intersector should fail it: failing is then
``xfail`` (expected, not a gate failure) and passing is ``xpass`` (a gate
failure: the expectation is out of date)."""
FAILING = (FAIL, XPASS)
STATUS_ORDER = (ERROR, FAIL, XPASS, XFAIL, PASS)
"""Worst first: the order of the report's rows and of the status counts."""


def status_of(passed: bool, expected: str) -> str:
    if expected == "fail":
        return XPASS if passed else XFAIL
    return PASS if passed else FAIL


def format_number(value: float) -> str:
    """Counts as integers, everything else to three significant digits."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def format_fraction(fraction: float) -> str:
    """A check's value as a multiple of its limit, as the report shows it: two significant digits (``0.37×``,
    ``2.4×``), whole numbers from 10 (``12×``, ``1234×``), a short exponent outside [1e-3, 1e4) (``3.1e-7×``),
    ``∞×`` past a limit of 0 or for a value that is not finite. Near 1, as many digits (up to twelve) as it takes
    to show which side of the limit the value is on: a failing 1.004 reads ``1.004×``, not ``1×``."""
    f = float(fraction)
    if math.isnan(f) or math.isinf(f):
        return "∞×" if f > 0 or math.isnan(f) else "-∞×"
    if f == 0:
        return "0×"
    if abs(f) >= 1e4 or abs(f) < 1e-3:
        mantissa, exponent = f"{f:.1e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}×"
    if abs(f) >= 10:
        return f"{f:.0f}×"
    for digits in range(2, 13):
        text = f"{f:.{digits}g}"
        if (float(text) > 1) == (f > 1) and (float(text) < 1) == (f < 1):
            break
    return f"{text}×"


def worst_check(checks: list[dict]) -> dict | None:
    """The check nearest its limit (or furthest past it) of a scene record's ``checks``, as the gate ranks them
    (:attr:`harness.gate.Check.severity`: value / limit): ``{"stage", "metric", "key", "value", "limit",
    "fraction", "failing", "checks"}``, with how many checks fail and how many there are; None without checks.
    Reads records as ``results.json`` holds them (a non-finite value is a string there)."""
    if not checks:
        return None
    worst = max(checks, key=lambda c: _severity(c["value"], c["limit"]))
    return {"stage": worst["stage"], "metric": worst["metric"], "key": worst.get("key", ""),
            "value": float(worst["value"]), "limit": float(worst["limit"]),
            "fraction": _severity(worst["value"], worst["limit"]),
            "failing": sum(not c["passed"] for c in checks), "checks": len(checks)}


def worst_text(worst: dict | None) -> str:
    """The worst check on one line: ``t_rel_err_p99 0.37×``; past a limit of 0, the count instead
    (``custom_wrong 128 > 0``), as a multiple of 0 says nothing; ``no check`` without one."""
    if worst is None:
        return "no check"
    value = float(worst["value"])
    if not math.isfinite(value):
        return f"{worst['metric']} {value}"
    if worst["limit"] == 0:
        return f"{worst['metric']} {format_number(value)} {'>' if value > 0 else '='} 0"
    return f"{worst['metric']} {format_fraction(worst['fraction'])}"


# --- what a run found -----------------------------------------------------------------------------

@dataclass
class SceneResult:
    name: str
    description: str
    status: str
    verdict: gate.Verdict = field(default_factory=gate.Verdict)
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    provenance: dict[str, str] = field(default_factory=dict)
    error: str = ""
    fix: str = ""
    seconds: float = 0.0
    thresholds: dict[str, float] = field(default_factory=dict)
    """The thresholds it was judged by: its precision class's, the scene's overrides applied."""
    precision: str = "f32"
    """The entrant's precision class (:attr:`harness.entrants.Intersector.precision`)."""
    stages: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per stage: reference (loading it), rays, custom, oracle, compare,
    convergence (the custom renders of the convergence study), report (writing the EXRs here; the
    scene's record in results.json adds its figures and page, see harness.report.html)."""
    stale: bool = False
    """The error is a stale reference (exit code 3), not a missing or unreadable one."""
    diagnoses: list[dict] = field(default_factory=list)
    """What the entrant's errors say (:class:`harness.compare.diagnose.Diagnosis` records)."""
    examples: list[dict] = field(default_factory=list)
    """The first rays of each error class: ray, pixel, returned and exact values."""
    intersector: str = ""
    """The entrant judged."""
    expectation: dict | None = None
    """The expectation that made the status xfail or xpass, where a project's configuration declared it:
    ``{"verdict", "reason", "source"}`` (:class:`harness.project.Expectation`)."""
    maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """Per-pixel arrays for the report (images, error and class maps)."""


@dataclass(frozen=True)
class StiffOutcome:
    """The stiff stage: the measurement, the cells outside their thresholds, and the thresholds used."""

    result: StabilityResult
    violations: list[Violation]
    """Calibrated entrants' cells outside their thresholds (harness/stiff/thresholds.toml)."""
    thresholds: dict
    envelope_violations: list[EnvelopeViolation] = field(default_factory=list)
    """Entrants outside their precision class's required envelope (harness/stiff/envelopes.toml)."""
    envelopes: dict = field(default_factory=dict)
    """entrant -> family -> its envelope (:func:`harness.stiff.envelopes.envelope_records`)."""
    expected: list[dict] = field(default_factory=list)
    """Families a project expects its entrant to fail, that it does fail (xfail), with the expectation."""
    unexpected_passes: list[dict] = field(default_factory=list)
    """Families a project expects its entrant to fail, that it holds (xpass: the expectation is out of date)."""
    twins: dict[str, str] = field(default_factory=dict)
    """entrant -> the entrant it computes the same thing as (a Dr.Jit intersector's numpy twin), for plots
    that draw twins alike."""

    @property
    def failed(self) -> bool:
        return bool(self.violations or self.envelope_violations or self.unexpected_passes)

    @property
    def gated_entrants(self) -> list[str]:
        return [e for e in self.result.entrants if e in self.thresholds]

    def line(self) -> str:
        """One console line: the verdict and the first violation, or what was checked."""
        families = len(self.result.families)
        if self.unexpected_passes:
            first = self.unexpected_passes[0]
            return (f"stiff: FAIL ({first['entrant']} holds {first['family']}, expected to fail: update "
                    f"{first['source']})")
        if self.envelope_violations:
            return (f"stiff: FAIL ({len(self.envelope_violations)} outside the required envelopes; first: "
                    f"{self.envelope_violations[0].line()})")
        if self.violations:
            return f"stiff: FAIL ({len(self.violations)} outside thresholds; first: {self.violations[0].line()})"
        enveloped = [e for e in self.result.entrants if e not in self.thresholds]
        parts = ([f"within the required envelopes for {', '.join(enveloped)}"] if enveloped else []) + (
            [f"within the calibrated thresholds of {', '.join(self.gated_entrants)}"] if self.gated_entrants else [])
        return f"stiff: PASS ({families} {'family' if families == 1 else 'families'}; {'; '.join(parts)})"


@dataclass
class SweepPoint:
    """One entrant on one scene (or, as ``scene = "suite"``, over all of them) in ``harness sweep``."""

    scene: str
    entrant: str
    seconds: float
    """Median wall time of the closest-hit search over the scene's rays."""
    t_rel_err_p99: float
    wrong_fraction: float
    rays: int
    pareto: bool = False
    metric: str = "hits"
    """"hits": the closest-hit search, error against the oracle; "pixels": a Monte
    Carlo render at ``spp``, error = noise-corrected RMSE against the reference."""
    spp: int = 0


# --- the verdict -----------------------------------------------------------------------------------

def run_verdict(statuses, stiff_failed: bool = False) -> str:
    """The run's verdict from its scenes' statuses: ``error`` if a scene could not be judged, ``fail`` if one
    fails its gate or passes unexpectedly or the stiff stage failed, else ``pass``."""
    statuses = list(statuses)
    if ERROR in statuses:
        return ERROR
    return FAIL if stiff_failed or any(s in FAILING for s in statuses) else PASS


def exit_code(summary: dict) -> int:
    """The exit code of a run (or merged shards) from its ``results.json`` content: a missing or unreadable
    reference first, then a stale one, then the gate. A run of several intersectors: the worst of theirs."""
    if "entrants" in summary:
        return worst_exit_code(e["exit_code"] for e in summary["entrants"])
    scenes = summary.get("scenes", [])
    if any(s["status"] == ERROR and not s.get("stale") for s in scenes):
        return EXIT_INPUT
    if any(s.get("stale") for s in scenes):
        return EXIT_STALE
    return EXIT_FAIL if summary["verdict"] == FAIL else EXIT_PASS


def worst_exit_code(codes) -> int:
    """The exit code of several runs: bad input first, then a stale reference, then a failed gate."""
    codes = set(codes)
    for code in (EXIT_INPUT, EXIT_STALE, EXIT_FAIL):
        if code in codes:
            return code
    return EXIT_PASS


# --- results.json -----------------------------------------------------------------------------------

def header(command: str) -> dict:
    """What every ``results.json`` starts with."""
    return {"schema": SCHEMA_VERSION, "harness_version": __version__,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": command}


def run_header(command: str) -> dict:
    """:func:`header` and a ``run_id`` of its own (random): what a run's ``results.json`` starts with, so
    that ``harness merge`` can tell one shard given twice from two shards."""
    return {**header(command), "run_id": new_run_id()}


def new_run_id() -> str:
    return uuid.uuid4().hex


def scene_record(result: SceneResult) -> dict:
    files = {} if result.status == ERROR else {
        "page": f"{result.name}/index.html", "custom_exr": "custom.exr", "reference_exr": "reference.exr"}
    record = {
        "name": result.name,
        "description": result.description,
        "status": result.status,
        "stale": result.stale,
        "precision": result.precision,
        "stages": list(result.stages),
        "error": result.error,
        "fix": result.fix,
        "failed_stages": list(result.verdict.failed_stages),
        "checked_stages": [s for s in result.stages if any(c.stage == s for c in result.verdict.checks)],
        "checks": [
            {"stage": c.stage, "metric": c.metric, "value": c.value, "limit": c.limit,
             "key": c.key, "passed": c.passed, "reason": c.reason}
            for c in result.verdict.checks
        ],
        "metrics": result.metrics,
        "expectation": result.expectation,
        "diagnoses": result.diagnoses,
        "examples": result.examples,
        "evidence": check_evidence(result),
        "thresholds": result.thresholds,
        "provenance": result.provenance,
        "seconds": result.seconds,
        "timings": dict(result.timings),  # a copy: the report adds its own time to the record's "report"
        "files": files,
    }
    record["worst"] = worst_check(record["checks"])
    return record


REPORTED = "reported"
"""The verdict of a stiff cell that no gate judges: shown, neither a pass nor a failure."""


def stiff_cell_gates(outcome: StiffOutcome) -> dict[tuple[str, str], dict]:
    """Per (entrant, family): ``verdict`` and ``gate``, what judged it with each limit beside its measured
    value. The verdict comes from the same lists as :attr:`StiffOutcome.failed`, so a cell fails exactly when
    the stage does because of it: ``xpass`` (held a family expected to fail), ``fail`` (outside its calibrated
    thresholds or its class's required envelope), ``xfail`` (outside, as a project expects), ``pass``, or
    :data:`REPORTED` when nothing gates it (the invalid-input family for an entrant that does not claim such
    input, a family with no calibrated thresholds for a calibrated entrant)."""
    failed = {(v.entrant, v.family) for v in [*outcome.violations, *outcome.envelope_violations]}
    expected = {(r["entrant"], r["family"]) for r in outcome.expected}
    xpass = {(r["entrant"], r["family"]) for r in outcome.unexpected_passes}
    out = {}
    for key, cell in outcome.result.cells.items():
        entrant, family = key
        envelope = outcome.envelopes[entrant][family]  # envelope_records holds every measured cell
        if entrant in outcome.thresholds:
            limits = outcome.thresholds[entrant].get(family)
            checks = [] if limits is None else [
                {"metric": "wrong share", "value": cell.wrong_fraction, "limit": limits["wrong_fraction_max"]}]
            if limits and "ulp_p99_max" in limits:
                checks.append({"metric": "ulp p99", "value": cell.ulp_p99, "limit": limits["ulp_p99_max"]})
            gate = ({"by": "thresholds", "checks": checks} if checks else
                    {"by": "none", "why": f"no calibrated thresholds for this family (run {CALIBRATE_COMMAND})"})
        elif not envelope["gated"]:
            gate = {"by": "none", "why": "invalid input not claimed (no HANDLES_INVALID)"}
        else:
            required = envelope["required"]
            errs = [(v, w) for v, w in zip(cell.sweep.parameter, cell.sweep.wrong) if v in required and w]
            gate = {"by": "envelope", "precision": judged_precision(cell), "required": required,
                    "errs_at": [v for v, _ in errs], "wrong_at": [w for _, w in errs]}
        verdict = (XPASS if key in xpass else FAIL if key in failed else XFAIL if key in expected
                   else REPORTED if gate["by"] == "none" else PASS)
        out[key] = {"verdict": verdict, "gate": gate}
    return out


def check_evidence(result: SceneResult) -> dict[str, dict]:
    """Where the values of a scene's statistics come from, so that a failure can be read without the report
    (the console, JUnit and CI annotations: :mod:`harness.report.console`). Per metric, where it applies:
    ``pixel``, the ``[row, col]`` of the worst ray or pixel (the largest relative ``t`` error, a non-finite one
    first; the largest colour error among the pixels over tolerance, mirrors and glass apart; the smallest
    p-value of the z-test), with its ``value``; for the 99th percentile of the ``t`` error, ``over`` of ``of``:
    the hits on the exact sphere over its limit."""
    maps, out = result.maps, {}
    if "t_rel_err" in maps and "custom_index" in maps:
        width = maps["t_rel_err"].shape[-1]
        limit = result.thresholds.get("t_rel_err_p99_max")
        worst, over, of = _Worst(), 0, 0
        # A block of pixels at a time, each map looked up afresh (harness.scene_maps: read from its file).
        for rows in blocks(np.size(maps["custom_index"])):
            rel = np.asarray(maps["t_rel_err"], dtype=np.float64).reshape(-1)[rows]
            index = np.asarray(maps["custom_index"]).reshape(-1)[rows]
            same = (index >= 0) & (index == np.asarray(maps["exact_index"]).reshape(-1)[rows])
            rank = np.where(same, np.where(np.isfinite(rel), rel, np.inf), -1.0)  # non-finite: the worst
            worst.add(rank, rel, rows.start)
            over += int(np.count_nonzero(rank > limit)) if limit is not None else 0
            of += int(same.sum())
        if of:
            out["t_rel_err_max"] = {"pixel": list(divmod(worst.k, width)), "value": worst.value}
            if limit is not None:
                out["t_rel_err_p99"] = {"over": over, "of": of}
    if maps.get("over_tolerance") is not None and "abs_err" in maps:
        width = np.shape(maps["over_tolerance"])[1]
        has_secondary = maps.get("secondary_pixels") is not None
        found = {"pixel_fail_fraction": _Worst(), "secondary_fail_fraction": _Worst()}
        for rows in blocks(np.size(maps["over_tolerance"])):
            over = np.asarray(maps["over_tolerance"]).reshape(-1)[rows]
            secondary = np.asarray(maps["secondary_pixels"]).reshape(-1)[rows] if has_secondary else None
            err = np.nan_to_num(np.asarray(maps["abs_err"], dtype=np.float64).reshape(-1)[rows], nan=np.inf)
            for metric, mask in (("pixel_fail_fraction", over if secondary is None else over & ~secondary),
                                 ("secondary_fail_fraction", None if secondary is None else over & secondary)):
                if mask is not None and mask.any():
                    found[metric].add(np.where(mask, err, -1.0), err, rows.start)
        for metric, worst in found.items():
            if worst.k is not None:
                out[metric] = {"pixel": list(divmod(worst.k, width)), "value": worst.value}
    if maps.get("p_value") is not None:
        p_value = np.asarray(maps["p_value"], dtype=np.float64)
        k = int(np.argmin(np.nan_to_num(p_value, nan=-1.0)))  # a NaN (a non-finite pixel) is the worst
        out["mc_fail_fraction"] = {"pixel": list(divmod(k, p_value.shape[1])), "value": float(p_value.flat[k])}
    return out


class _Worst:
    """The first pixel of the largest rank over blocks of pixels, as ``np.argmax`` of them all gives it."""

    def __init__(self):
        self.k, self.rank, self.value = None, -np.inf, None

    def add(self, rank: np.ndarray, values: np.ndarray, start: int) -> None:
        """``rank`` and ``values`` of the pixels from ``start`` on; a later block wins only with a larger rank."""
        if rank.size == 0:
            return
        k = int(np.argmax(rank))
        if self.k is None or rank[k] > self.rank:
            self.k, self.rank, self.value = start + k, rank[k], float(values[k])


def stiff_record(outcome: StiffOutcome) -> dict:
    result = outcome.result
    gates = stiff_cell_gates(outcome)
    return {
        "seed": result.seed,
        "rays_per_family": result.rays_per_family,
        "families": {name: {"parameter": FAMILIES[name].parameter, "description": FAMILIES[name].description,
                            "sweep": list(FAMILIES[name].sweep), "value_names": list(VALUE_NAMES.get(name, ()))}
                     for name in result.families},
        "entrants": result.entrants,
        "verdict": FAIL if outcome.failed else PASS,
        "violations": [v.__dict__ for v in outcome.violations],
        "envelope_violations": [v.record() for v in outcome.envelope_violations],
        "expected_failures": outcome.expected,
        "unexpected_passes": outcome.unexpected_passes,
        "envelopes": outcome.envelopes,
        "calibrate_command": CALIBRATE_COMMAND,
        "gated_entrants": outcome.gated_entrants,
        "seconds": result.seconds,
        "twins": dict(outcome.twins),
        "cells": [{**cell.record(), **gates[key]} for key, cell in result.cells.items()],
    }


def stiff_summary(outcome: StiffOutcome, *, command: str) -> dict:
    """The content of a ``harness stiff`` run's ``results.json``."""
    record = stiff_record(outcome)
    return {**run_header(command), "verdict": record["verdict"], "stability": record}


def sort_records(records: list[dict]) -> list[dict]:
    """Scene records worst first, then by name (the report's order)."""
    return sorted(records, key=lambda r: (STATUS_ORDER.index(r["status"]), r["name"]))


def status_counts(records: list[dict]) -> dict[str, int]:
    return {s: sum(r["status"] == s for r in records) for s in STATUS_ORDER}


def run_summary(records: list[dict], *, command: str, intersector: str, refresh_command: str,
                stability: dict | None = None, timings: dict[str, float] | None = None,
                shard: dict | None = None) -> dict:
    """The content of a run's ``results.json`` from its scene records (:func:`scene_record`) and the stiff
    stage's record (:func:`stiff_record`), with the verdict. ``shard``: which share of which scenes a
    ``--shard K/N`` run did (:func:`harness.suite.shard_record`), else None."""
    records = sort_records(records)
    stiff_failed = bool(stability and stability["verdict"] == FAIL)
    return {
        **run_header(command),
        "intersector": intersector,
        "verdict": run_verdict((r["status"] for r in records), stiff_failed),
        "counts": status_counts(records),
        "refresh_command": refresh_command,
        "scenes": records,
        "stability": stability,
        "sweep": None,
        "timings": dict(timings or {}),
        "shard": shard,
    }


def sweep_summary(points: list[SweepPoint], suite: list[SweepPoint], *, command: str, repeats: int) -> dict:
    """The content of a ``harness sweep`` run's ``results.json``."""
    return {**run_header(command), "verdict": "measured", "sweep": {
        "repeats": repeats, "points": [asdict(p) for p in points], "suite": [asdict(p) for p in suite]}}


def matrix_summary(entries: list[tuple[str, str, dict]], *, command: str) -> dict:
    """The content of the top ``results.json`` of a run of several intersectors: per ``(intersector, folder,
    its own results.json content)``, the verdict, exit code and per scene the status, the worst check as a
    fraction of its limit and the time; each folder holds that intersector's whole report."""
    rows = []
    for name, folder, summary in entries:
        scenes = []
        for record in summary["scenes"]:
            files = record["files"]
            scenes.append({"name": record["name"], "status": record["status"], "seconds": record["seconds"],
                           "page": f"{folder}/{files['page']}" if files else "",
                           "worst": worst_check(record["checks"]), "previous": record.get("previous"),
                           "thumbnails": {k: f"{folder}/{record['name']}/{files[k]}" for k in THUMBNAIL_KEYS
                                          if k in files}})
        stiff = summary.get("stability")
        rows.append({"intersector": name, "dir": folder, "verdict": summary["verdict"],
                     "previous": summary.get("previous"),
                     "sweep_page": f"{folder}/{summary['sweep']['page']}" if summary.get("sweep") else "",
                     "exit_code": exit_code(summary), "counts": summary["counts"], "scenes": scenes,
                     "stiff": None if stiff is None else {"verdict": stiff["verdict"],
                                                          "page": f"{folder}/stability.html"}})
    verdicts = [r["verdict"] for r in rows]
    verdict = ERROR if ERROR in verdicts else (FAIL if FAIL in verdicts else PASS)
    return {**run_header(command), "verdict": verdict, "entrants": rows}


def _severity(value, limit) -> float:
    """``value / limit`` as the gate ranks checks (:attr:`harness.gate.Check.severity`)."""
    return gate.Check("", "", float(value), float(limit), "").severity


def json_safe(value):
    """JSON has no NaN or infinity: write them as strings, never drop them; tuples become lists."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def dumps(summary: dict) -> str:
    """The text of ``results.json``."""
    return json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n"


def write_results(run_dir: Path, summary: dict) -> Path:
    path = Path(run_dir) / RESULTS_FILE
    path.write_text(dumps(summary))
    return path


def read_results(run_dir: Path) -> dict:
    """A run folder's ``results.json``; an :class:`InputError` naming the file when it is missing, not JSON,
    or of another schema version."""
    path = Path(run_dir) / RESULTS_FILE
    if not path.is_file():
        raise InputError(f"{run_dir}: not a run folder (no {RESULTS_FILE})")
    try:
        summary = json.loads(path.read_text())
    except (ValueError, RecursionError) as e:  # not JSON, not UTF-8, or nested too deep to parse
        raise InputError(f"{path}: invalid JSON ({e})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read: {e.strerror}") from None
    if not isinstance(summary, dict) or summary.get("schema") != SCHEMA_VERSION:
        found = summary.get("schema") if isinstance(summary, dict) else None
        raise InputError(f"{path}: schema: expected {SCHEMA_VERSION}, got {found!r} "
                         "(written by another version of the harness: run it again)")
    return summary
