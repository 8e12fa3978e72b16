"""The shards that ``harness merge`` joins, read and checked before anything is written.

Each shard's ``results.json`` is checked against the schema a ``--shard K/N`` run writes (every key the
merge, the index page and the JUnit XML read, with its type), its scene names against the scene-name rule
(no path can leave the merged folder), its files (regular files and folders only), and the shards together:
all K of N present exactly once, of one N, one intersector and one plan of scenes. A shard run on a scene
that has changed since, or whose scene file differs from another shard's, is a :class:`StaleShard`
(exit code 3). Errors name the file and the key.
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from harness import results as results_layer
from harness.errors import ShardError, StaleShard
from harness.outputs import kind_of
from harness.results import RESULTS_FILE, STATUS_ORDER
from harness.scene import NAME_RE
from harness.scene_folder import SCENE_FILE, scene_file_hash, scene_file_in, share_of
from harness.scene_limits import RESERVED_SCENE_NAMES

VERDICTS = (results_layer.PASS, results_layer.FAIL, results_layer.ERROR)
NUMBER = (int, float)
VALUE = (int, float, str)
"""A check's value or limit: a number, or the string that :func:`harness.results.json_safe` writes for a
NaN or an infinity."""

TOP_KEYS = {"harness_version": str, "created_utc": str, "command": str, "refresh_command": str, "intersector": str,
            "run_id": str, "verdict": str, "scenes": list, "timings": dict}
SCENE_KEYS = {"name": str, "description": str, "status": str, "stale": bool, "precision": str, "stages": list,
              "error": str, "fix": str, "failed_stages": list, "checked_stages": list, "checks": list,
              "metrics": dict, "diagnoses": list, "examples": list, "thresholds": dict, "provenance": dict,
              "seconds": NUMBER, "timings": dict, "files": dict}
CHECK_KEYS = {"stage": str, "metric": str, "value": VALUE, "limit": VALUE, "key": str, "passed": bool,
              "reason": str}
STABILITY_KEYS = {"verdict": str, "cells": list, "families": dict, "violations": list, "envelope_violations": list,
                  "envelopes": dict, "gated_entrants": list}
CELL_KEYS = {"entrant": str, "family": str}
VIOLATION_KEYS = {"entrant": str, "family": str, "metric": str, "value": VALUE, "limit": VALUE}
ENVELOPE_KEYS = {"entrant": str, "family": str, "line": str, "reason": str, "missing": list}


@dataclass
class Shard:
    """One shard's run folder, its ``results.json`` content and what the merge copies from it."""

    folder: Path
    summary: dict
    copies: list[tuple[Path, str]] = field(default_factory=list)
    """(file in the shard's folder, its path relative to the merged folder): scene folders' files, the stiff
    stage's plots and page."""

    @property
    def file(self) -> Path:
        return self.folder / RESULTS_FILE

    @property
    def k(self) -> int:
        return self.summary["shard"]["k"]

    @property
    def label(self) -> str:
        return f"{self.k}/{self.summary['shard']['n']}"


def _type_name(kinds) -> str:
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "a list",
             dict: "a table", type(None): "null"}
    if int in kinds and float in kinds:  # a number, whole or not
        kinds = tuple(k for k in kinds if k is not int)
    return " or ".join(names[k] for k in kinds)


def _check_type(file: Path, key: str, value, kinds) -> None:
    kinds = kinds if isinstance(kinds, tuple) else (kinds,)
    if isinstance(value, bool) and bool not in kinds or not isinstance(value, kinds):
        raise ShardError(f"{file}: {key}: must be {_type_name(kinds)}, got {type(value).__name__} {value!r:.60}")


def _check_keys(file: Path, prefix: str, record, keys: dict) -> None:
    """``record`` is a table holding every key of ``keys`` with its type."""
    _check_type(file, prefix or "(top level)", record, dict)
    for key, kinds in keys.items():
        path = f"{prefix}.{key}" if prefix else key
        if key not in record:
            raise ShardError(f"{file}: {path}: missing (not a results.json that `harness run --shard` writes)")
        _check_type(file, path, record[key], kinds)


def _check_list(file: Path, key: str, values: list, kinds) -> None:
    for i, value in enumerate(values):
        _check_type(file, f"{key}[{i}]", value, kinds)


def _check_records(file: Path, key: str, records: list, keys: dict) -> None:
    for i, record in enumerate(records):
        _check_keys(file, f"{key}[{i}]", record, keys)


def check_scene_name(file: Path, key: str, name: str) -> None:
    """A scene name from a shard is a plain scene-folder name (the rule of :mod:`harness.scene_file`) that
    collides with no file of the run folder: joined to the merged folder it stays inside it."""
    if not NAME_RE.fullmatch(name) or ".." in name:
        raise ShardError(f"{file}: {key}: {name!r:.80} is not a scene name (1-64 ASCII letters, digits, '_', '.' "
                         "or '-'; no path separators, no '..'): refused")
    if name.lower() in RESERVED_SCENE_NAMES or (name.startswith("stiff_") and name.endswith(".png")):
        raise ShardError(f"{file}: {key}: {name!r} is the name of a report file of the run folder: refused")


def check_summary(file: Path, summary: dict) -> None:
    """A shard's ``results.json`` content holds what the merge, the index and JUnit read, of the right types."""
    _check_keys(file, "", summary, TOP_KEYS)
    if summary["verdict"] not in VERDICTS:
        raise ShardError(f"{file}: verdict: must be one of {', '.join(VERDICTS)}, got {summary['verdict']!r:.60}")
    for stage, seconds in summary["timings"].items():
        _check_type(file, f"timings.{stage}", seconds, NUMBER)
    shard = summary.get("shard")
    if shard is None:
        raise ShardError(f"{file}: shard: missing: not a shard (`harness merge` joins the run folders of "
                         "`harness run --shard K/N`)")
    _check_keys(file, "shard", shard, {"k": int, "n": int, "scenes_dir": str, "plan": dict})
    if not 1 <= shard["k"] <= shard["n"]:
        raise ShardError(f"{file}: shard: K must be in 1..N, got {shard['k']}/{shard['n']}")
    for name, digest in shard["plan"].items():
        check_scene_name(file, "shard.plan", name)
        _check_type(file, f"shard.plan.{name}", digest, str)
    for i, record in enumerate(summary["scenes"]):
        key = f"scenes[{i}]"
        _check_keys(file, key, record, SCENE_KEYS)
        check_scene_name(file, f"{key}.name", record["name"])
        if record["status"] not in STATUS_ORDER:
            raise ShardError(f"{file}: {key}.status: must be one of {', '.join(STATUS_ORDER)}, "
                             f"got {record['status']!r:.60}")
        for listed in ("stages", "failed_stages", "checked_stages"):
            _check_list(file, f"{key}.{listed}", record[listed], str)
        _check_records(file, f"{key}.checks", record["checks"], CHECK_KEYS)
        _check_list(file, f"{key}.files", list(record["files"].values()), str)
        if record["files"] and record["files"].get("page") != f"{record['name']}/index.html":
            raise ShardError(f"{file}: {key}.files.page: must be {record['name']}/index.html")
        for stage, seconds in record["timings"].items():
            _check_type(file, f"{key}.timings.{stage}", seconds, NUMBER)
        expectation = record.get("expectation")
        if expectation is not None:
            _check_keys(file, f"{key}.expectation", expectation, {"verdict": str, "reason": str, "source": str})
    stability = summary.get("stability")
    if stability is not None:
        _check_keys(file, "stability", stability, STABILITY_KEYS)
        _check_records(file, "stability.cells", stability["cells"], CELL_KEYS)
        _check_records(file, "stability.violations", stability["violations"], VIOLATION_KEYS)
        _check_records(file, "stability.envelope_violations", stability["envelope_violations"], ENVELOPE_KEYS)
        _check_list(file, "stability.gated_entrants", stability["gated_entrants"], str)
        for entrant, by_family in stability["envelopes"].items():
            _check_type(file, f"stability.envelopes.{entrant}", by_family, dict)


def _regular_files(folder: Path, relative: str, file: Path, key: str) -> list[tuple[Path, str]]:
    """Every file under ``folder`` as (path, path relative to the merged folder); anything but regular files
    and folders (a symlink, a FIFO, a device) is refused: the merge copies the shard's own files only."""
    found = []
    for entry in sorted(os.listdir(folder)):
        path = folder / entry
        mode = os.lstat(path).st_mode
        if stat.S_ISDIR(mode):
            found += _regular_files(path, f"{relative}/{entry}", file, key)
        elif stat.S_ISREG(mode):
            found.append((path, f"{relative}/{entry}"))
        else:
            raise ShardError(f"{path}: {key}: {kind_of(mode)}: refused (a shard's report holds "
                             "regular files only)")
    return found


def _copies(shard: Shard) -> list[tuple[Path, str]]:
    """What the merge copies from ``shard``: each scene's folder (a judged scene must have one), the stiff
    stage's plots and page."""
    copies = []
    for i, record in enumerate(shard.summary["scenes"]):
        folder = shard.folder / record["name"]
        key = f"scenes[{i}] ({record['name']})"
        if not os.path.lexists(folder):
            if record["files"]:
                raise ShardError(f"{shard.file}: {key}: its folder {folder} is missing (an incomplete shard report)")
            continue
        if not stat.S_ISDIR(os.lstat(folder).st_mode):
            raise ShardError(f"{folder}: {key}: {kind_of(os.lstat(folder).st_mode)}, not a scene folder: "
                             "refused")
        copies += _regular_files(folder, record["name"], shard.file, key)
    for entry in sorted(os.listdir(shard.folder)):
        if entry == "stability.html" or (entry.startswith("stiff_") and entry.endswith(".png")):
            path = shard.folder / entry
            mode = os.lstat(path).st_mode
            if not stat.S_ISREG(mode):
                raise ShardError(f"{path}: (stiff stage): {kind_of(mode)}: refused")
            copies.append((path, entry))
    return copies


def read_shards(folders: list[Path]) -> list[Shard]:
    """Every shard read and checked (:func:`check_summary`, :func:`check_together`), with what the merge
    copies from each; a :class:`ShardError` naming the file and the key, or a :class:`StaleShard`."""
    shards = []
    for folder in folders:
        folder = Path(folder)
        summary = results_layer.read_results(folder)
        shard = Shard(folder, summary)
        check_summary(shard.file, summary)
        shards.append(shard)
    check_together(shards)
    for shard in shards:
        try:
            shard.copies = _copies(shard)
        except OSError as e:
            raise ShardError(f"{e.filename or shard.folder}: (shard folder): cannot read: {e.strerror}") from None
    check_fresh(shards)
    return shards


def check_together(shards: list[Shard]) -> None:
    """The shards are all K of one N, each once, of one intersector and one plan of scenes, and each holds
    exactly the scenes of its share."""
    first = shards[0]
    n = first.summary["shard"]["n"]
    plan = first.summary["shard"]["plan"]
    seen: dict[int, Shard] = {}
    runs: dict[str, Shard] = {}
    for shard in shards:
        record = shard.summary["shard"]
        if record["n"] != n:
            raise ShardError(f"{shard.file}: shard.n: a shard of {record['n']}, but {first.file} is one of {n}: "
                             "foreign shards (merge the shards of one run)")
        if shard.summary["intersector"] != first.summary["intersector"]:
            raise ShardError(f"{shard.file}: intersector: {shard.summary['intersector']!r}, but {first.file} ran "
                             f"{first.summary['intersector']!r}: foreign shards")
        if set(record["plan"]) != set(plan):
            extra = sorted(set(record["plan"]) ^ set(plan))
            raise ShardError(f"{shard.file}: shard.plan: cut from other scenes than {first.file} (differing: "
                             f"{', '.join(extra[:5])}{', ...' if len(extra) > 5 else ''}): foreign shards")
        if shard.summary["run_id"] in runs:
            raise ShardError(f"{shard.file}: run_id: the same run as {runs[shard.summary['run_id']].file}: "
                             "a shard given twice")
        runs[shard.summary["run_id"]] = shard
        if shard.k in seen:
            raise ShardError(f"{shard.file}: shard.k: shard {shard.label} given twice (also {seen[shard.k].file})")
        seen[shard.k] = shard
        share = {name for name in plan if share_of(name, n) == shard.k}
        names = [r["name"] for r in shard.summary["scenes"]]
        duplicates = sorted({x for x in names if names.count(x) > 1})
        strays = sorted(set(names) - share)
        if duplicates or strays:
            raise ShardError(f"{shard.file}: scenes: {(duplicates or strays)[0]!r} "
                             + ("is recorded twice" if duplicates else f"is not in share {shard.label} of the plan"))
        if set(names) != share:
            raise ShardError(f"{shard.file}: scenes: no record of {min(share - set(names))!r} of share "
                             f"{shard.label} (an incomplete shard)")
    missing = [k for k in range(1, n + 1) if k not in seen]
    if missing:
        raise ShardError(f"{first.file}: shard: missing shard{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(f'{k}/{n}' for k in missing)}: merge all {n} (each `harness run --shard K/{n}`)")


def check_fresh(shards: list[Shard]) -> None:
    """No shard was run on a scene file other than the others' or than the scene folder holds now (where
    that folder is on this machine): that shard is stale, a :class:`StaleShard` (exit code 3)."""
    first = shards[0]
    for shard in shards[1:]:
        for name, digest in shard.summary["shard"]["plan"].items():
            if digest != first.summary["shard"]["plan"][name]:
                raise StaleShard(f"{shard.file}: shard.plan.{name}: shard {shard.label} ran another {SCENE_FILE} "
                                 f"than shard {first.label} ({first.file}): the scene changed between them; run "
                                 "the shards again")
    for shard in shards:
        record = shard.summary["shard"]
        folder = Path(record["scenes_dir"])
        if not folder.is_dir():
            continue  # the scenes are not on this machine: the shards agree with one another, checked above
        for name, digest in record["plan"].items():
            path = scene_file_in(folder, name)
            if share_of(name, record["n"]) == shard.k and scene_file_hash(path) != digest:
                raise StaleShard(f"{path}: (scene file): changed since shard {shard.label} ran it ({shard.file}): "
                                 "a stale shard; run the shards again")
