"""The report of a run: ``results.json`` (one record per scene) and the HTML
pages that Jinja2 renders from those same records (autoescape on).

Self-contained: every path is relative, nothing is fetched, it opens from
``file://``.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import partial
from importlib import resources
from pathlib import Path

import jinja2
import numpy as np

from harness import results as results_layer
from harness.report import scene_page
from harness.forked import Jobs, cores, fork_is_safe
from harness.scene_maps import Rows, SceneMaps
from harness.report.figures import plot_convergence, write_pvalue_map, write_srgb_png
from harness.report.index_figures import write_suite_chart, write_sweep_chart, write_thumbnails
from harness.report.stability import write_stability
from harness.report.viewer_data import map_arrays, omitted_because, record_text
from harness.results import ERROR, SceneResult, StiffOutcome, format_fraction, format_number, worst_check, worst_text


def environment() -> jinja2.Environment:
    """The templates' Jinja2 environment: autoescape on, undefined names are errors."""
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("harness.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
    )
    env.filters["num"] = format_number
    env.filters["fraction"] = format_fraction
    env.filters["worst_text"] = worst_text
    env.filters["sort_key"] = sort_key
    env.globals["worst_of"] = lambda record: record.get("worst") or worst_check(record.get("checks", []))
    return env


def sort_key(value) -> str:
    """A number as a table cell's ``data-sort`` (``static/index.js`` reads it with ``Number``): ``Infinity``
    where Python writes ``inf``, empty for None (sorted last)."""
    if value is None:
        return ""
    value = float(value)
    if math.isnan(value):
        return "Infinity"  # a value that is not a number is as bad as it gets: the gate ranks it so
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return repr(value)


STATIC_FILES = ("style.css", "index.js", "index.css", "viewer.js", "viewer.css", "inspector.js")
"""Shipped with the package, copied into every run folder: the pages are self-contained."""


def copy_static(run_dir: Path) -> None:
    static = resources.files("harness.report") / "static"
    for name in STATIC_FILES:
        shutil.copyfile(static / name, run_dir / name)


def write_index(run_dir: Path, summary: dict, env: jinja2.Environment | None = None) -> Path:
    """The run's ``index.html`` from its ``results.json`` content."""
    index = run_dir / "index.html"
    index.write_text((env or environment()).get_template("index.html.j2").render(run=summary))
    return index


def write_matrix(run_dir: Path, summary: dict) -> Path:
    """The top of a run of several intersectors: ``results.json`` and the scene x intersector index."""
    results_layer.write_results(run_dir, summary)
    copy_static(run_dir)
    scenes = list(dict.fromkeys(s["name"] for e in summary["entrants"] for s in e["scenes"]))
    cells = {(e["intersector"], s["name"]): s for e in summary["entrants"] for s in e["scenes"]}
    references = {}  # Mitsuba's thumbnail of each scene, from the first intersector's folder that has it
    for entrant in summary["entrants"]:
        for s in entrant["scenes"]:
            if s.get("thumbnails", {}).get("thumb_reference"):
                references.setdefault(s["name"], s["thumbnails"]["thumb_reference"])
    index = run_dir / "index.html"
    index.write_text(environment().get_template("matrix.html.j2").render(run=summary, scenes=scenes, cells=cells,
                                                                         references=references))
    return index


def write_stiff_report(run_dir: Path, outcome: StiffOutcome, summary: dict) -> Path:
    """The report of ``harness stiff``: ``stability.html`` and ``results.json``
    (``summary``: :func:`harness.results.stiff_summary` of ``outcome``)."""
    results_layer.write_results(run_dir, summary)
    copy_static(run_dir)
    return write_stability(run_dir, environment(), summary, summary["stability"], outcome.result)


def write_report(run_dir: Path, results: list[SceneResult], summary: dict, *, stability: StiffOutcome | None = None,
                 sweep_dir: Path | None = None, figures: dict[str, SceneFigures] | None = None) -> Path:
    """Write figures, ``results.json`` and the pages of a run whose ``results.json`` content is ``summary``
    (:func:`harness.results.run_summary` of ``results``); return the index page. The figures' file names and the
    time spent here (see :func:`_add_report_time`) are added to ``summary`` and its scene records, in place.
    ``stability``: the stiff stage, if run. ``sweep_dir``: a ``harness sweep`` run, copied into ``sweep/``
    (self-contained). ``figures``: scenes' figures already written (:func:`write_scene_figures`), whose
    results may then have dropped their maps; the others' are written here."""
    started = time.perf_counter()
    by_name = {r.name: r for r in results}
    copy_static(run_dir)
    if sweep_dir is not None:
        shutil.copytree(Path(sweep_dir).resolve(), run_dir / "sweep")
        sweep_record = json.loads((run_dir / "sweep" / results_layer.RESULTS_FILE).read_text())
        from harness.report.sweep_page import BACK_IN_RUN, write_sweep_page  # it imports this module

        write_sweep_page(run_dir / "sweep", sweep_record, back=BACK_IN_RUN)  # its link back, to this run
        summary["sweep"] = {"page": "sweep/sweep.html", "chart": "sweep/sweep_suite.png",
                            "created_utc": sweep_record["created_utc"]}
    env = environment()
    if stability:
        write_stability(run_dir, env, summary, summary["stability"], stability.result)
    figures = dict(figures or {})
    for record in summary["scenes"]:
        result = by_name[record["name"]]
        if result.status == ERROR:
            continue
        scene_started = time.perf_counter()
        scene_dir = run_dir / result.name
        if result.name not in figures:
            figures[result.name] = write_scene_figures(scene_dir, result)
        made = figures[result.name]
        record["files"].update(made.files)
        page = env.get_template("scene.html.j2").render(
            run=summary, scene=record, **scene_page.context(record, made.extra))
        (scene_dir / "index.html").write_text(page)
        _add_report_time(record, made.seconds + time.perf_counter() - scene_started)
    write_index_figures(run_dir, summary)
    _add_report_time(summary, time.perf_counter() - started)
    results_layer.write_results(run_dir, summary)  # after the figures: it lists their files and the time they took
    return write_index(run_dir, summary, env)


SUITE_CHART, SWEEP_CHART = "suite.png", "sweep_chart.png"
"""The index's suite chart (per scene) and its drawing of the sweep's suite (per entrant), in the run folder."""


def write_index_figures(run_dir: Path, summary: dict) -> None:
    """The index's charts of a run's ``results.json`` content ``summary``: the suite chart, and the sweep's
    suite when a sweep is copied in (``sweep/results.json``); their names go into ``summary``, in place
    (``suite_chart``, ``sweep.suite_chart``)."""
    if summary.get("scenes"):
        write_suite_chart(run_dir / SUITE_CHART, summary["scenes"])
        summary["suite_chart"] = SUITE_CHART
    sweep = summary.get("sweep")
    if sweep and (run_dir / "sweep" / results_layer.RESULTS_FILE).is_file():
        record = json.loads((run_dir / "sweep" / results_layer.RESULTS_FILE).read_text())
        write_sweep_chart(run_dir / SWEEP_CHART, record["sweep"]["suite"])
        sweep["suite_chart"] = SWEEP_CHART


def _add_report_time(record: dict, seconds: float) -> None:
    """Count ``seconds`` of writing the report in ``record``'s ``report`` stage (and its ``seconds``, for a
    scene, which stays the sum of its stages). A scene's record gets its figures and page (the EXRs are already
    in, from :func:`harness.run.run_scene`); the run's gets everything :func:`write_report` does up to
    ``results.json``. Left out, as no file can hold the time of writing itself: serialising ``results.json``
    and rendering the index page, a few milliseconds."""
    record["timings"]["report"] = record["timings"].get("report", 0.0) + seconds
    if "seconds" in record:
        record["seconds"] += seconds


@dataclass(frozen=True)
class SceneFigures:
    """A scene's figures as written: their files, what its page needs of them, the seconds they took."""

    files: dict[str, str]
    extra: dict
    seconds: float


def write_scene_figures(scene_dir: Path, result: SceneResult) -> SceneFigures:
    """Write a judged scene's figures, thumbnails and viewer data into ``scene_dir``. The run writes them as
    soon as a scene is judged (:mod:`harness.suite`) and then drops its per-pixel maps, so that a run holds
    one scene's maps at a time, not every scene's; the page, which needs the whole run's summary, follows in
    :func:`write_report`."""
    started = time.perf_counter()
    scene_dir.mkdir(parents=True, exist_ok=True)
    files, extra = _write_figures(scene_dir, result)
    extra.update(scene_page.map_context(result))
    return SceneFigures(files, extra, time.perf_counter() - started)


def _write_figures(scene_dir: Path, result: SceneResult) -> tuple[dict[str, str], dict]:
    """The figures this scene's stages have and its thumbnails, as {key: file name}, and what the scene page
    needs of them (:func:`harness.report.scene_page.page_data`). Each figure is a job that writes one file;
    for an image whose maps are on disk the jobs run in forked processes (:mod:`harness.forked`), one per
    core, forked before anything else starts, while this process measures the tests and writes the viewer
    data; otherwise here, in turn, with the viewer data on a second thread meanwhile (zlib and the PNG encoder
    release the interpreter's lock: measured at 2048 x 1536, the report stage 5.5-7.2 s against 8.3-9.2 s
    in turn)."""
    maps, files = result.maps, {}

    def out(key: str, name: str) -> Path:
        files[key] = name
        return scene_dir / name

    jobs, error_figures = scene_page.figure_jobs(result, out)  # error maps, hit classes
    if maps.get("custom") is not None:
        jobs.append(partial(write_srgb_png, out("custom_png", "custom.png"), Rows(maps, "custom")))
        jobs.append(partial(write_srgb_png, out("reference_png", "reference.png"), Rows(maps, "reference")))
    if "p_value" in maps:
        jobs.append(partial(write_pvalue_map, out("p_value_png", "p_value.png"), maps["p_value"],
                            maps["alpha_pixel"]))
    if "convergence" in maps:
        series = {label: (list(points), list(points.values())) for label, points in maps["convergence"].items()
                  if points}
        jobs.append(partial(plot_convergence, out("convergence_png", "convergence.png"), series))
    jobs.append(partial(write_thumbnails, scene_dir, maps))
    on_disk = isinstance(maps, SceneMaps) and maps.on_disk
    workers, shape, encoded = cores() if on_disk and fork_is_safe() else 1, np.shape(maps["ray_class"]), []
    if workers > 1 and omitted_because(shape) is None:
        # The viewer data's arrays of the maps, compressed by the workers first: measured at 2048 x 1536, the
        # viewer data alone took 3 s of this process's 5.4 s report stage, beside the workers' figures.
        encoded = [(key, partial(record_text, values, dtype)) for key, values, dtype in map_arrays(maps, shape)]
    # The thread is started after the fork (at its first submit), and the jobs are left first: a job waited
    # for there ends when the block cancels it.
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="viewer-data") as beside, \
            Jobs([job for _, job in encoded] + jobs, workers) as figures:
        records = {key: partial(figures.result, k) for k, (key, _) in enumerate(encoded)}
        extra = scene_page.page_data(result, out, beside, records)  # tests, worst pixels, viewer data
        extra["error_figures"] = error_figures
        *_, thumbnails = figures.results()  # their errors, if any failed
        files.update(thumbnails)
        pending = extra.pop("viewer_data", None)
        if pending is not None:
            pending.result()  # its error, if it failed
    return files, extra
