"""A whole run: scenes -> results -> stiff stage -> report -> exit code. Shared
by ``harness run`` and the pytest plugin; prints nothing."""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from harness.custom.intersect import Intersector
from harness.run import ERROR, FAILING, SceneResult, new_run_dir, point_latest, run_scene
from harness.scene import Scene


@dataclass(frozen=True)
class SuiteResult:
    results: list[SceneResult]
    stability: tuple | None
    """(StabilityResult, violations, thresholds) of the stiff stage, if it ran."""
    run_dir: Path
    index: Path

    @property
    def unreadable(self) -> bool:
        """A reference is missing or unreadable."""
        return any(r.status == ERROR and not r.stale for r in self.results)

    @property
    def stale(self) -> bool:
        return any(r.stale for r in self.results)

    @property
    def failed(self) -> bool:
        """A scene fails its gate (or passes unexpectedly), or the stiff stage leaves its thresholds."""
        return any(r.status in FAILING for r in self.results) or bool(self.stability and self.stability[1])

    @property
    def failing(self) -> list[SceneResult]:
        return [r for r in self.results if r.status in FAILING or r.status == ERROR]

    def results_json(self) -> dict:
        return json.loads((self.run_dir / "results.json").read_text())


def shard_of(scenes: list[Scene], k: int, n: int) -> list[Scene]:
    """The K-th of N shares (1-based): a scene belongs to share ``crc32(name) % N + 1``,
    so adding a scene moves no other scene between shards."""
    return [s for s in scenes if zlib.crc32(s.name.encode()) % n + 1 == k]


def stiff_stage(entrants, families=None, seed=None, rays=None, on_progress=None):
    """Entrants through the stiff families, checked against their calibrated thresholds."""
    from harness.stiff.measure import DEFAULT_RAYS, DEFAULT_SEED, measure
    from harness.stiff.thresholds import check, load_thresholds

    result = measure(entrants, families, seed=DEFAULT_SEED if seed is None else seed,
                     n_rays=DEFAULT_RAYS if rays is None else rays, on_progress=on_progress)
    thresholds = load_thresholds()
    return result, check(result, thresholds), thresholds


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
    # write_report adds its own time (figures, pages) to the "report" stage, which holds the EXRs so far.
    index = write_report(run_dir, results, intersector=intersector.name, command=command,
                         refresh_command=refresh_command, stability=stability, sweep_dir=sweep_dir,
                         timings=timings)
    point_latest(reports_dir, run_dir)
    return SuiteResult(results, stability, run_dir, index)
