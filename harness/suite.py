"""A whole run: scenes -> results -> stiff stage -> report -> verdict. Shared
by ``harness run`` and the pytest plugin; prints nothing."""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from harness import results as results_layer
from harness.entrants import Intersector
from harness.results import ERROR, FAILING, SceneResult, StiffOutcome, new_run_dir, point_latest
from harness.run import run_scene
from harness.scene import Scene
from harness.stiff.measure import stiff_stage


@dataclass(frozen=True)
class SuiteResult:
    results: list[SceneResult]
    stability: StiffOutcome | None
    """The stiff stage, if it ran."""
    run_dir: Path
    index: Path
    summary: dict
    """The run's ``results.json`` content (:func:`harness.results.run_summary`), as written."""

    @property
    def exit_code(self) -> int:
        return results_layer.exit_code(self.summary)

    @property
    def failing(self) -> list[SceneResult]:
        return [r for r in self.results if r.status in FAILING or r.status == ERROR]


def shard_of(scenes: list[Scene], k: int, n: int) -> list[Scene]:
    """The K-th of N shares (1-based): a scene belongs to share ``crc32(name) % N + 1``,
    so adding a scene moves no other scene between shards."""
    return [s for s in scenes if zlib.crc32(s.name.encode()) % n + 1 == k]


def run_suite(scenes: list[Scene], intersector: Intersector, reports_dir: Path, *, command: str,
              refresh_command: str, stiff: bool = True, on_progress=None,
              sweep_dir: Path | None = None, import_seconds: float = 0.0) -> SuiteResult:
    """Run ``scenes`` against ``intersector``, the stiff families the stiff
    scenes name (unless ``stiff`` is False), and write the report; a
    ``sweep_dir`` (a ``harness sweep`` run) is copied in and shown on the index. ``import_seconds``: the
    caller's imports, the start of the ``import`` stage; the report's own (matplotlib, Jinja2) are added."""
    began = time.perf_counter()
    from harness.report.html import write_report

    import_seconds += time.perf_counter() - began
    run_dir = new_run_dir(reports_dir)
    results = []
    for done, scene in enumerate(scenes):
        if on_progress:
            on_progress(done, len(scenes), scene.name)
        results.append(run_scene(scene, intersector, run_dir / scene.name))
    if on_progress:
        on_progress(len(scenes), len(scenes), "report")
    families = sorted({f for scene in scenes for f in scene.stiff})
    started = time.perf_counter()
    stability = stiff_stage([intersector], families) if families and stiff else None
    timings = {"import": import_seconds}
    for result in results:
        for stage, seconds in result.timings.items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    timings["stiff"] = time.perf_counter() - started
    summary = results_layer.run_summary(
        [results_layer.scene_record(r) for r in results], command=command, intersector=intersector.name,
        refresh_command=refresh_command, stability=results_layer.stiff_record(stability) if stability else None,
        timings=timings)
    # write_report adds its own time (figures, pages) to the "report" stage, which holds the EXRs so far.
    index = write_report(run_dir, results, summary, stability=stability, sweep_dir=sweep_dir)
    point_latest(reports_dir, run_dir)
    return SuiteResult(results, stability, run_dir, index, summary)
