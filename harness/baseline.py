"""Baselines: an intersector's accepted state, recorded from a run, and the regressions of a later run against
it, so that a project's CI fails when its own intersector gets worse than it was.

``harness baseline save [RUN_DIR] -o FILE`` writes, per intersector of the run, each scene's status and gated
metrics and each stiff family's held sweep values. ``harness run --baseline FILE`` (or the project's
``[tool.sphere-harness] baseline``) then reports a *regression* where

* a scene that passed now fails (or cannot be judged);
* a gated metric is worse than recorded by more than the margin (a share of the recorded value: a value
  that was 0 regresses at any increase);
* a stiff family's envelope shrank: a sweep value held before is not held now.

Regressions fail the run (exit code 1) and are listed in the console, ``results.json``, the index and JUnit.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from harness.errors import InputError
from harness.results import FAIL, PASS, XFAIL, header, json_safe

BASELINE_SCHEMA = 1
KIND = "sphere-harness baseline"


@dataclass(frozen=True)
class Regression:
    intersector: str
    where: str
    """A scene's name, or ``stiff.<family>``."""
    kind: str
    """``status``, ``metric`` or ``envelope``."""
    text: str

    def record(self) -> dict:
        return {"intersector": self.intersector, "where": self.where, "kind": self.kind, "text": self.text}


def entry_of(summary: dict) -> dict:
    """One intersector's part of a baseline, from its run's ``results.json`` content."""
    scenes = {r["name"]: {"status": r["status"],
                          "metrics": {c["metric"]: c["value"] for c in r["checks"]}} for r in summary["scenes"]}
    envelopes = {}
    for entrant, families in ((summary.get("stability") or {}).get("envelopes") or {}).items():
        if entrant == summary["intersector"]:
            envelopes = {family: e["held"] for family, e in families.items()}
    return {"scenes": scenes, "envelopes": envelopes}


def baseline_of(summaries: list[dict], *, command: str, margin: float) -> dict:
    """A baseline from the ``results.json`` content of each intersector of a run."""
    return {**header(command), "kind": KIND, "baseline_schema": BASELINE_SCHEMA, "margin": margin,
            "entrants": {s["intersector"]: entry_of(s) for s in summaries}}


def baseline_text(baseline: dict) -> str:
    """The baseline file's content."""
    return json.dumps(json_safe(baseline), indent=2, allow_nan=False) + "\n"


def read_baseline(path: Path) -> dict:
    """A baseline file; an :class:`InputError` naming it when it is missing, not JSON or not a baseline."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: --baseline: no such file (record one with `harness baseline save`)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: invalid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("kind") != KIND or data.get("baseline_schema") != BASELINE_SCHEMA:
        raise InputError(f"{path}: not a baseline of this version (record it again with `harness baseline save`)")
    return data


def _float(value) -> float:
    return float(value)  # also "nan" and "inf", as results.json writes them


def regressions(baseline: dict, summary: dict, margin: float | None = None) -> list[Regression]:
    """What got worse in ``summary`` (one intersector's run) against its entry in ``baseline``."""
    name = summary["intersector"]
    entry = baseline["entrants"].get(name)
    if entry is None:
        return []
    margin = baseline.get("margin", 0.25) if margin is None else margin
    now = entry_of(summary)
    out = []
    for scene, before in entry["scenes"].items():
        current = now["scenes"].get(scene)
        if current is None:
            continue
        if before["status"] in (PASS, XFAIL) and current["status"] not in (PASS, XFAIL):
            out.append(Regression(name, scene, "status",
                                  f"{scene}: {before['status']} before, {current['status']} now"))
        for metric, old in before["metrics"].items():
            if metric not in current["metrics"]:
                continue
            old, new = _float(old), _float(current["metrics"][metric])
            worse = (math.isfinite(old) and not math.isfinite(new)) or (
                math.isfinite(new) and new > old and new > old * (1 + margin))
            if worse:
                out.append(Regression(name, scene, "metric",
                                      f"{scene}: {metric} {old:.3g} before, {new:.3g} now (margin {margin:.0%})"))
    for family, held_before in entry["envelopes"].items():
        held_now = now["envelopes"].get(family)
        if held_now is None:
            continue
        lost = [v for v in held_before if v not in held_now]
        if lost:
            out.append(Regression(name, f"stiff.{family}", "envelope",
                                  f"stiff {family}: held {', '.join(f'{v:g}' for v in lost)} before, errs there now"))
    return out


def verdict_with(summary: dict, found: list[Regression]) -> str:
    """The run's verdict once its regressions count: a passing run with a regression fails."""
    return FAIL if found and summary["verdict"] == PASS else summary["verdict"]
