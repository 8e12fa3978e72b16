"""The previous run of the same scenes, and what changed since: the index's "previous" column.

A run folder (:func:`harness.results.new_run_dir`) is a direct subfolder of the reports folder holding a
``results.json``; the previous run of a run is the one whose ``results.json`` was written last, that judged
the same intersector and shares at least one scene with it. The same intersector, because a change of verdict
is only news when the code under test is what changed: ``harness run --intersector mine.py:intersect`` after
an edit of ``mine.py`` compares with the run before the edit. Last written, not newest folder name, because
the names' times are when runs started and two of them may run at once. A run of several intersectors counts
through its part for the intersector (``<run>/<folder>/results.json``).

What is added to ``results.json`` (keys only, nothing else changes): the run's ``previous`` (None without
one) and each scene record's ``previous`` (None where the previous run did not have the scene).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from harness.errors import InputError
from harness.results import ERROR, FAILING, RESULTS_FILE, read_results, worst_check

MAX_RUNS_SEARCHED = 50
"""How many of the most recently written run folders are read, newest first, looking for the previous run: a
reports folder that has gathered months of runs must not slow every run down, and the previous run of the
same intersector is nearly always among the last few."""

NEW_FAILURE, FIXED, CHANGED, SAME = "new failure", "fixed", "changed", "same"
"""How a scene's status moved since the previous run: it fails now (fail, xpass or error) and did not; it
failed and does not now; another change of status (pass to xfail, fail to error); no change."""
_FAILING = (*FAILING, ERROR)


@dataclass(frozen=True)
class PreviousRun:
    folder: Path
    """Where its ``results.json`` is (a run folder, or a part of one)."""
    label: str
    """Its folder relative to the reports folder: ``20261216T193323Z-25695`` or ``.../rtg-f32``."""
    summary: dict
    """Its ``results.json`` content."""


def change_of(before: str, now: str) -> str:
    """The change of a scene's status from ``before`` (previous run) to ``now``: one of :data:`NEW_FAILURE`,
    :data:`FIXED`, :data:`CHANGED`, :data:`SAME`."""
    if before == now:
        return SAME
    if (before in _FAILING) != (now in _FAILING):
        return NEW_FAILURE if now in _FAILING else FIXED
    return CHANGED


def _candidates(reports_dir: Path, exclude: set[Path]) -> list[Path]:
    """The run folders of ``reports_dir`` with a ``results.json``, last written first; symlinks (``latest``
    and the other pointers) and the folders in ``exclude`` left out."""
    found = []
    try:
        children = list(Path(reports_dir).iterdir())
    except OSError:
        return []
    for child in children:
        if child.is_symlink() or not child.is_dir() or child.resolve() in exclude:
            continue
        try:
            found.append(((child / RESULTS_FILE).stat().st_mtime_ns, child.name, child))
        except OSError:
            continue
    return [child for _, _, child in sorted(found, reverse=True)]


def _read(run_dir: Path) -> dict | None:
    try:
        return read_results(run_dir)
    except (InputError, OSError):  # a broken old folder is no reason to fail this run's report
        return None


def find_previous_run(reports_dir: Path, intersector: str, scene_names, *, exclude=()) -> PreviousRun | None:
    """The previous run of ``intersector`` on any of ``scene_names`` in ``reports_dir`` (see the module's
    docstring), or None. ``exclude``: folders that are not
    candidates (the run being written, a run of several intersectors being written, shards being merged)."""
    names = set(scene_names)
    skip = {Path(p).resolve() for p in exclude}
    for folder in _candidates(Path(reports_dir), skip)[:MAX_RUNS_SEARCHED]:
        summary = _read(folder)
        if summary is None:
            continue
        parts = [(folder.name, folder, summary)] if "scenes" in summary else []
        for entrant in summary.get("entrants", []):
            if entrant.get("intersector") == intersector and isinstance(entrant.get("dir"), str):
                part = _read(folder / entrant["dir"])
                if part is not None:
                    parts.append((f"{folder.name}/{entrant['dir']}", folder / entrant["dir"], part))
        for label, path, part in parts:
            if part.get("intersector") == intersector and names & {s.get("name") for s in part.get("scenes", [])}:
                return PreviousRun(path, label, part)
    return None


def add_previous(summary: dict, run_dir: Path, previous: PreviousRun | None) -> None:
    """Record in ``summary`` (a run's ``results.json`` content, written to ``run_dir``), in place, what changed
    since ``previous`` (:func:`find_previous_run`): the run's ``previous`` (its folder, index page relative to
    ``run_dir``, time, verdict and the count of each change) and each scene record's ``previous`` (its status,
    worst check and change there)."""
    if previous is None:
        summary["previous"] = None
        for record in summary["scenes"]:
            record["previous"] = None
        return
    before = previous.summary
    by_name = {s["name"]: s for s in before.get("scenes", []) if "name" in s and "status" in s}
    changes = {NEW_FAILURE: 0, FIXED: 0, CHANGED: 0, SAME: 0}
    for record in summary["scenes"]:
        old = by_name.get(record["name"])
        if old is None:
            record["previous"] = None
            continue
        change = change_of(old["status"], record["status"])
        changes[change] += 1
        record["previous"] = {"status": old["status"], "worst": worst_check(old.get("checks", [])),
                              "seconds": old.get("seconds"), "change": change}
    summary["previous"] = {
        "run": previous.label,
        "index": Path(os.path.relpath(previous.folder.resolve() / "index.html", Path(run_dir).resolve())).as_posix(),
        "created_utc": before.get("created_utc", ""), "verdict": before.get("verdict", ""),
        "changes": changes, "new_scenes": sum(r["previous"] is None for r in summary["scenes"])}
