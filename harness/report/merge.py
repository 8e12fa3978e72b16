"""``harness merge``: join the run folders of shards (``harness run --shard K/N``)
into one report and one verdict, as if one run had done all the scenes."""

from __future__ import annotations

import shutil
from pathlib import Path

from harness import results as results_layer
from harness.errors import InputError
from harness.report.html import copy_static, write_index, write_index_figures
from harness.results import FAIL, PASS


def merge_summaries(shards: list[dict]) -> dict:
    intersectors = {s.get("intersector") for s in shards}
    if len(intersectors) != 1:
        raise InputError(f"shards ran different intersectors: {', '.join(sorted(map(str, intersectors)))}")
    scenes = [scene for shard in shards for scene in shard.get("scenes", [])]
    names = [s["name"] for s in scenes]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise InputError(f"scenes in more than one shard: {', '.join(duplicates)}")
    scenes = results_layer.sort_records(scenes)
    stability = _merge_stability([s["stability"] for s in shards if s.get("stability")])
    stiff_failed = bool(stability and stability["verdict"] == FAIL)
    first = shards[0]
    timings: dict[str, float] = {}
    for shard in shards:  # machine time of all shards together
        for stage, seconds in shard.get("timings", {}).items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    return {**{k: first[k] for k in ("schema", "harness_version", "created_utc", "command", "refresh_command")},
            "intersector": first["intersector"],
            "verdict": results_layer.run_verdict((s["status"] for s in scenes), stiff_failed),
            "counts": results_layer.status_counts(scenes), "scenes": scenes,
            "stability": stability, "sweep": None, "timings": timings, "shards": len(shards)}


def _merge_stability(parts: list[dict]) -> dict | None:
    if not parts:
        return None
    merged = dict(parts[0])
    cells = {(c["entrant"], c["family"]): c for part in parts for c in part["cells"]}
    merged["cells"] = list(cells.values())
    merged["families"] = {k: v for part in parts for k, v in part["families"].items()}
    merged["violations"] = [v for part in parts for v in part["violations"]]
    merged["envelope_violations"] = [v for part in parts for v in part.get("envelope_violations", [])]
    merged["envelopes"] = {}
    for part in parts:
        for entrant, by_family in part.get("envelopes", {}).items():
            merged["envelopes"].setdefault(entrant, {}).update(by_family)
    merged["gated_entrants"] = sorted({e for part in parts for e in part["gated_entrants"]})
    merged["verdict"] = FAIL if merged["violations"] or merged["envelope_violations"] else PASS
    return merged


def merge_runs(shard_dirs: list[Path], run_dir: Path) -> tuple[dict, Path]:
    """Copy the shards' scene folders into ``run_dir`` and write the joined
    ``results.json`` and index page; return the summary and the index path."""
    shards = [results_layer.read_results(Path(d)) for d in shard_dirs]
    summary = merge_summaries(shards)
    for directory, shard in zip(shard_dirs, shards):
        for scene in shard.get("scenes", []):
            source = Path(directory) / scene["name"]
            if source.is_dir():
                shutil.copytree(source, run_dir / scene["name"])
        for extra in Path(directory).glob("stiff_*.png"):
            shutil.copyfile(extra, run_dir / extra.name)
        if (Path(directory) / "stability.html").is_file() and not (run_dir / "stability.html").exists():
            shutil.copyfile(Path(directory) / "stability.html", run_dir / "stability.html")
    write_index_figures(run_dir, summary)
    results_layer.write_results(run_dir, summary)
    copy_static(run_dir)
    return summary, write_index(run_dir, summary)
