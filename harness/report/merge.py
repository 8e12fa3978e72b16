"""``harness merge``: join the run folders of shards (``harness run --shard K/N``)
into one report and one verdict, as if one run had done all the scenes.

Everything is read, checked (:mod:`harness.report.shards`) and rendered in memory first; only then is the
merged folder written, inside ``--reports``, so that an error writes nothing at all."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from harness import results as results_layer
from harness.report.html import SUITE_CHART, copy_static, environment
from harness.report.index_figures import write_suite_chart
from harness.report.shards import Shard, read_shards
from harness.results import FAIL, PASS


def merge_summaries(shards: list[dict]) -> dict:
    """The merged ``results.json`` content of the shards' (checked: :func:`harness.report.shards.read_shards`)."""
    scenes = results_layer.sort_records([scene for shard in shards for scene in shard.get("scenes", [])])
    stability = _merge_stability([s["stability"] for s in shards if s.get("stability")])
    stiff_failed = bool(stability and stability["verdict"] == FAIL)
    first = shards[0]
    timings: dict[str, float] = {}
    for shard in shards:  # machine time of all shards together
        for stage, seconds in shard.get("timings", {}).items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    return {**{k: first[k] for k in ("schema", "harness_version", "created_utc", "command", "refresh_command")},
            "run_id": results_layer.new_run_id(),
            "intersector": first["intersector"],
            "verdict": results_layer.run_verdict((s["status"] for s in scenes), stiff_failed),
            "counts": results_layer.status_counts(scenes), "scenes": scenes,
            "stability": stability, "sweep": None, "timings": timings, "shard": None,
            "shards": sorted(({"k": s["shard"]["k"], "n": s["shard"]["n"], "run_id": s["run_id"]} for s in shards),
                             key=lambda r: r["k"])}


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


@dataclass(frozen=True)
class Merge:
    """A merge, checked and rendered, not yet written."""

    shards: list[Shard]
    summary: dict
    results_text: str
    index_html: str

    @property
    def bytes(self) -> int:
        """What writing it takes: the shards' files copied and the merged pages."""
        return sum(path.stat().st_size for shard in self.shards for path, _ in shard.copies) + len(
            self.results_text) + len(self.index_html)


def plan_merge(shard_dirs: list[Path]) -> Merge:
    """Read and check the shards and render the merged ``results.json`` and index page in memory; writes
    nothing. A :class:`~harness.errors.ShardError` (or :class:`~harness.errors.StaleShard`) names the file
    and the key."""
    shards = read_shards(shard_dirs)
    summary = merge_summaries([s.summary for s in shards])
    if summary.get("scenes"):
        summary["suite_chart"] = SUITE_CHART  # drawn by write_merge
    results_text = results_layer.dumps(summary)
    index_html = environment().get_template("index.html.j2").render(run=summary)
    return Merge(shards, summary, results_text, index_html)


def write_merge(merge: Merge, run_dir: Path) -> Path:
    """Write a checked merge into the new run folder ``run_dir``: the shards' copied files, the static
    files, ``results.json`` and the index page (returned)."""
    copied = set()
    for shard in merge.shards:
        for source, relative in shard.copies:
            if relative == "stability.html" and relative in copied:
                continue  # the first shard's page; the merged numbers are in results.json
            target = run_dir / relative
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target)
            copied.add(relative)
    if merge.summary.get("scenes"):
        write_suite_chart(run_dir / SUITE_CHART, merge.summary["scenes"])
    copy_static(run_dir)
    (run_dir / results_layer.RESULTS_FILE).write_text(merge.results_text)
    index = run_dir / "index.html"
    index.write_text(merge.index_html)
    return index
