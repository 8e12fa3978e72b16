"""``harness merge``: join the run folders of shards (``harness run --shard K/N``)
into one report and one verdict, as if one run had done all the scenes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from harness.errors import InputError
from harness.run import ERROR, FAIL, PASS, XFAIL, XPASS

_ORDER = {ERROR: 0, FAIL: 1, XPASS: 2, XFAIL: 3, PASS: 4}


def load_shard(path: Path) -> dict:
    results = path / "results.json"
    if not results.is_file():
        raise InputError(f"{path}: not a run folder (no results.json)")
    try:
        return json.loads(results.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{results}: invalid JSON ({e})") from None


def merge_summaries(shards: list[dict]) -> dict:
    intersectors = {s.get("intersector") for s in shards}
    if len(intersectors) != 1:
        raise InputError(f"shards ran different intersectors: {', '.join(sorted(map(str, intersectors)))}")
    scenes = [scene for shard in shards for scene in shard.get("scenes", [])]
    names = [s["name"] for s in scenes]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise InputError(f"scenes in more than one shard: {', '.join(duplicates)}")
    scenes.sort(key=lambda r: (_ORDER[r["status"]], r["name"]))
    counts = {status: sum(r["status"] == status for r in scenes) for status in _ORDER}
    stability = _merge_stability([s["stability"] for s in shards if s.get("stability")])
    stiff_failed = bool(stability and stability["verdict"] == FAIL)
    verdict = ERROR if counts[ERROR] else (FAIL if counts[FAIL] + counts[XPASS] or stiff_failed else PASS)
    first = shards[0]
    timings: dict[str, float] = {}
    for shard in shards:  # machine time of all shards together
        for stage, seconds in shard.get("timings", {}).items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    return {**{k: first[k] for k in ("harness_version", "created_utc", "command", "refresh_command")},
            "intersector": first["intersector"], "verdict": verdict, "counts": counts, "scenes": scenes,
            "stability": stability, "sweep": None, "timings": timings, "shards": len(shards)}


def _merge_stability(parts: list[dict]) -> dict | None:
    if not parts:
        return None
    merged = dict(parts[0])
    cells = {(c["entrant"], c["family"]): c for part in parts for c in part["cells"]}
    merged["cells"] = list(cells.values())
    merged["families"] = {k: v for part in parts for k, v in part["families"].items()}
    merged["violations"] = [v for part in parts for v in part["violations"]]
    merged["gated_entrants"] = sorted({e for part in parts for e in part["gated_entrants"]})
    merged["verdict"] = FAIL if merged["violations"] else PASS
    return merged


def merge_runs(shard_dirs: list[Path], run_dir: Path) -> tuple[dict, Path]:
    """Copy the shards' scene folders into ``run_dir`` and write the joined
    ``results.json`` and index page; return the summary and the index path."""
    from harness.report.html import _copy_static, _env, _write_results

    shards = [load_shard(Path(d)) for d in shard_dirs]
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
    _write_results(run_dir, summary)
    _copy_static(run_dir)
    index = run_dir / "index.html"
    index.write_text(_env().get_template("index.html.j2").render(run=summary))
    return summary, index
