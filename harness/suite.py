"""A whole run: scenes -> results -> stiff stage -> report -> verdict. Shared
by ``harness run`` and the pytest plugin; prints nothing."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, replace
from pathlib import Path

from harness import results as results_layer
from harness.baseline import regressions, verdict_with
from harness.entrants import Intersector
from harness.outputs import run_folder
from harness.project import ProjectConfig
from harness.report.history import add_previous, find_previous_run
from harness.results import ERROR, FAILING, SceneResult, StiffOutcome, new_run_dir, point_latest
from harness.run import require_exact_hit, run_scene
from harness.scene import Scene
from harness.scene_folder import scene_file_hash, share_of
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
    """The K-th of N shares (1-based) of ``scenes``: a scene belongs to share ``crc32(name) % N + 1``
    (:func:`harness.scene_folder.share_of`), so adding a scene moves no other scene between shards."""
    return [s for s in scenes if share_of(s.name, n) == k]


def shard_record(scenes: list[Scene], k: int, n: int, scenes_dir: Path) -> dict:
    """What a ``--shard K/N`` run's ``results.json`` records of the plan its share was cut from, so that
    ``harness merge`` can check that the shards it joins are all K of N, once each, and belong together:
    K and N, the scene folder, and every scene of the plan (the scenes before sharding, not only this
    share's) with the SHA-256 of its ``scene.toml`` (:func:`harness.scene_folder.scene_file_hash`): a scene
    edited since makes the shard stale."""
    return {"k": k, "n": n, "scenes_dir": str(Path(scenes_dir).resolve()),
            "plan": {s.name: scene_file_hash(s.path) for s in sorted(scenes, key=lambda s: s.name)}}


def run_suite(scenes: list[Scene], intersector: Intersector, reports_dir: Path, *, command: str,
              refresh_command: str, stiff: bool = True, on_progress=None,
              sweep_dir: Path | None = None, import_seconds: float = 0.0, run_dir: Path | None = None,
              project: ProjectConfig | None = None, baseline: dict | None = None,
              baseline_file: str = "", shard: dict | None = None, fanout=None) -> SuiteResult:
    """Run ``scenes`` against ``intersector``, the stiff families the stiff
    scenes name (unless ``stiff`` is False), and write the report; a
    ``sweep_dir`` (a ``harness sweep`` run) is copied in and shown on the index. ``import_seconds``: the
    caller's imports, the start of the ``import`` stage; the report's own (matplotlib, Jinja2) are added.
    ``run_dir``: write there (a part of a larger run) instead of a new run folder that ``latest`` points at.
    ``project``: the project's expectations (:mod:`harness.project`); ``baseline``: its accepted state
    (:mod:`harness.baseline`, read from ``baseline_file``), whose regressions fail the run. ``shard``: the
    run is a ``--shard K/N`` share (:func:`shard_record`). ``fanout``: a :class:`harness.fanout.Fanout`
    that runs the scenes and the stiff families on a Dask cluster (``--dask``), with the same results. A
    write that fails for want of space or permission removes the run folder
    (:func:`harness.outputs.run_folder`)."""
    project = project or ProjectConfig()
    began = time.perf_counter()
    from harness.report.html import write_report  # noqa: F401  (timed here: matplotlib and Jinja2 load)

    import_seconds += time.perf_counter() - began
    part = run_dir is not None
    if part:
        run_dir.mkdir(parents=True, exist_ok=True)
    else:
        for scene in scenes:  # before anything is written (a run of several intersectors checks once)
            require_exact_hit(scene)
        run_dir = new_run_dir(reports_dir)
    with run_folder(run_dir, keep=part):
        return _run_suite(scenes, intersector, reports_dir, run_dir, part, project, baseline, baseline_file, shard,
                          command=command, refresh_command=refresh_command, stiff=stiff, on_progress=on_progress,
                          sweep_dir=sweep_dir, import_seconds=import_seconds, fanout=fanout)


def _run_suite(scenes, intersector, reports_dir, run_dir, part, project, baseline, baseline_file, shard, *,
               command, refresh_command, stiff, on_progress, sweep_dir, import_seconds, fanout) -> SuiteResult:
    from harness.report.html import write_report  # imported (and timed) by run_suite

    from harness.report.html import write_scene_figures

    expectations = [project.scene_expectation(intersector, scene.name) for scene in scenes]

    def here():
        for done, scene in enumerate(scenes):
            if on_progress:
                on_progress(done, len(scenes), scene.name)
            yield run_scene(scene, intersector, run_dir / scene.name, expectation=expectations[done])

    judged = here() if fanout is None else fanout.run_scenes(scenes, intersector, run_dir, expectations, on_progress)
    results, records, figures = [], [], {}
    for result in judged:
        records.append(results_layer.scene_record(result))
        if result.status != ERROR:
            # The figures now, and the per-pixel maps dropped: the run holds one scene's maps at a time.
            figures[result.name] = write_scene_figures(run_dir / result.name, result)
            result = replace(result, maps={})
        results.append(result)
    if on_progress:
        on_progress(len(scenes), len(scenes), "report")
    families = sorted({f for scene in scenes for f in scene.stiff})
    started = time.perf_counter()
    measured = stiff_stage if fanout is None else fanout.stiff_stage
    stability = measured([intersector], families, expect=project.stiff_expectation) if families and stiff else None
    timings = {"import": import_seconds}
    for result in results:
        for stage, seconds in result.timings.items():
            timings[stage] = timings.get(stage, 0.0) + seconds
    timings["stiff"] = time.perf_counter() - started
    summary = results_layer.run_summary(
        records, command=command, intersector=intersector.name,
        refresh_command=refresh_command, stability=results_layer.stiff_record(stability) if stability else None,
        timings=timings, shard=shard)
    if baseline is not None:
        found = regressions(baseline, summary)
        summary["baseline"] = {"file": baseline_file, "margin": baseline.get("margin"),
                               "known": intersector.name in baseline["entrants"],
                               "regressions": [r.record() for r in found]}
        summary["verdict"] = verdict_with(summary, found)
    # The previous run of these scenes: not this run's folder, nor (a part) the folder of the whole run.
    add_previous(summary, run_dir, find_previous_run(reports_dir, intersector.name, [r.name for r in results],
                                                     exclude=[run_dir.parent if part else run_dir]))
    # write_report adds its own time (figures, pages) to the "report" stage, which holds the EXRs so far.
    index = write_report(run_dir, results, summary, stability=stability, sweep_dir=sweep_dir, figures=figures)
    if not part:
        point_latest(reports_dir, run_dir)
    return SuiteResult(results, stability, run_dir, index, summary)


@dataclass(frozen=True)
class MatrixResult:
    """A run of several intersectors: each one's whole report in a folder of its own, and an index of the
    scene x intersector matrix."""

    suites: list[SuiteResult]
    run_dir: Path
    index: Path
    summary: dict
    """The top ``results.json`` content (:func:`harness.results.matrix_summary`)."""

    @property
    def exit_code(self) -> int:
        return results_layer.exit_code(self.summary)


def folder_name(name: str, taken: set[str]) -> str:
    """A file-safe, unique folder name for an intersector's part of the run."""
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")[:64] or "intersector"
    folder, k = base, 1
    while folder in taken:
        k += 1
        folder = f"{base}-{k}"
    taken.add(folder)
    return folder


def run_matrix(scenes: list[Scene], intersectors: list[Intersector], reports_dir: Path, *, command: str,
               on_progress=None, **options) -> MatrixResult:
    """:func:`run_suite` for each of ``intersectors`` into one run folder, and the matrix index."""
    from harness.report.html import write_matrix

    for scene in scenes:
        require_exact_hit(scene)
    run_dir = new_run_dir(reports_dir)
    taken: set[str] = set()
    suites, entries = [], []
    with run_folder(run_dir):
        for k, intersector in enumerate(intersectors):
            folder = folder_name(intersector.name, taken)
            progress = None if on_progress is None else (
                lambda done, total, label, k=k: on_progress(k * total + done, len(intersectors) * total, label))
            suite = run_suite(scenes, intersector, reports_dir, command=command, on_progress=progress,
                              run_dir=run_dir / folder, **options)
            suites.append(suite)
            entries.append((intersector.name, folder, suite.summary))
        summary = results_layer.matrix_summary(entries, command=command)
        index = write_matrix(run_dir, summary)
    point_latest(reports_dir, run_dir)
    return MatrixResult(suites, run_dir, index, summary)
