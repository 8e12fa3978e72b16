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
from importlib import resources
from pathlib import Path

import jinja2

from harness import __version__
from harness.compare.hits import CLASSES
from harness.compare.stats import plot_convergence, write_pvalue_map
from harness.gate import BY_KEY
from harness.report.figures import write_class_map, write_heatmap, write_srgb_png
from harness.report.stability import stability_record, write_stability
from harness.report.viewer_data import FILE_NAME as VIEWER_DATA
from harness.report.viewer_data import write_viewer_data
from harness.run import ERROR, FAIL, PASS, XFAIL, XPASS, SceneResult, format_number

_ORDER = {ERROR: 0, FAIL: 1, XPASS: 2, XFAIL: 3, PASS: 4}


def _env() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("harness.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
    )
    env.filters["num"] = format_number
    return env


def _json_safe(value):
    """JSON has no NaN or infinity: write them as strings, never drop them."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def scene_record(result: SceneResult) -> dict:
    files = {} if result.status == ERROR else {
        "page": f"{result.name}/index.html", "custom_exr": "custom.exr", "reference_exr": "reference.exr"}
    return {
        "name": result.name,
        "description": result.description,
        "status": result.status,
        "stages": list(result.stages),
        "error": result.error,
        "fix": result.fix,
        "failed_stages": list(result.verdict.failed_stages),
        "checks": [
            {"stage": c.stage, "metric": c.metric, "value": c.value, "limit": c.limit,
             "key": c.key, "passed": c.passed, "reason": BY_KEY[c.key].reason}
            for c in result.verdict.checks
        ],
        "metrics": result.metrics,
        "thresholds": result.thresholds,
        "provenance": result.provenance,
        "seconds": result.seconds,
        "timings": dict(result.timings),  # a copy: the report adds its own time to the record's "report"
        "files": files,
    }


def _write_results(run_dir: Path, summary: dict) -> None:
    (run_dir / "results.json").write_text(json.dumps(_json_safe(summary), indent=2, allow_nan=False) + "\n")


STATIC_FILES = ("style.css", "index.js", "viewer.js", "viewer.css")
"""Shipped with the package, copied into every run folder: the pages are self-contained."""


def _copy_static(run_dir: Path) -> None:
    static = resources.files("harness.report") / "static"
    for name in STATIC_FILES:
        shutil.copyfile(static / name, run_dir / name)


def _header(command: str) -> dict:
    return {"harness_version": __version__, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": command}


def write_stiff_report(run_dir: Path, result, violations, thresholds, *, command: str) -> Path:
    """The report of ``harness stiff``: ``stability.html`` and ``results.json``."""
    record = stability_record(result, violations, thresholds)
    summary = {**_header(command), "verdict": record["verdict"], "stability": record}
    _write_results(run_dir, summary)
    _copy_static(run_dir)
    return write_stability(run_dir, _env(), summary, record, result)


def write_report(run_dir: Path, results: list[SceneResult], *, intersector: str, command: str,
                 refresh_command: str, stability=None, sweep_dir: Path | None = None,
                 timings: dict[str, float] | None = None) -> Path:
    """Write figures, ``results.json`` and the pages; return the index page.
    ``stability``: (result, violations, thresholds) of the stiff stage, if run.
    ``sweep_dir``: a ``harness sweep`` run, copied into ``sweep/`` (self-contained).
    ``timings``: the run's seconds by stage; its ``report`` stage, and each scene record's, get the time spent
    here (see :func:`_add_report_time`)."""
    started = time.perf_counter()
    results = sorted(results, key=lambda r: (_ORDER[r.status], r.name))
    records = [scene_record(r) for r in results]
    counts = {s: sum(r.status == s for r in results) for s in _ORDER}
    stability_summary = stability_record(*stability) if stability else None
    stiff_failed = bool(stability_summary and stability_summary["verdict"] == FAIL)
    verdict = ERROR if counts[ERROR] else (FAIL if counts[FAIL] + counts[XPASS] or stiff_failed else PASS)
    summary = {
        **_header(command),
        "intersector": intersector,
        "verdict": verdict,
        "counts": counts,
        "refresh_command": refresh_command,
        "scenes": records,
        "stability": stability_summary,
        "sweep": None,
        "timings": dict(timings or {}),
    }
    _copy_static(run_dir)
    if sweep_dir is not None:
        shutil.copytree(Path(sweep_dir).resolve(), run_dir / "sweep")
        sweep_record = json.loads((run_dir / "sweep" / "results.json").read_text())
        summary["sweep"] = {"page": "sweep/sweep.html", "chart": "sweep/sweep_suite.png",
                            "created_utc": sweep_record["created_utc"]}
    env = _env()
    if stability:
        write_stability(run_dir, env, summary, stability_summary, stability[0])
    for result, record in zip(results, records):
        if result.status == ERROR:
            continue
        scene_started = time.perf_counter()
        scene_dir = run_dir / result.name
        scene_dir.mkdir(parents=True, exist_ok=True)
        record["files"].update(_write_figures(scene_dir, result))
        page = env.get_template("scene.html.j2").render(
            run=summary, scene=record, classes=CLASSES, class_counts=_class_counts(result))
        (scene_dir / "index.html").write_text(page)
        _add_report_time(record, time.perf_counter() - scene_started)
    _add_report_time(summary, time.perf_counter() - started)
    _write_results(run_dir, summary)  # after the figures: it lists their files and the time they took
    index = run_dir / "index.html"
    index.write_text(env.get_template("index.html.j2").render(run=summary))
    return index


def _add_report_time(record: dict, seconds: float) -> None:
    """Count ``seconds`` of writing the report in ``record``'s ``report`` stage (and its ``seconds``, for a
    scene, which stays the sum of its stages). A scene's record gets its figures and page (the EXRs are already
    in, from :func:`harness.run.run_scene`); the run's gets everything :func:`write_report` does up to
    ``results.json``. Left out, as no file can hold the time of writing itself: serialising ``results.json``
    and rendering the index page, a few milliseconds."""
    record["timings"]["report"] = record["timings"].get("report", 0.0) + seconds
    if "seconds" in record:
        record["seconds"] += seconds


def _class_counts(result: SceneResult) -> dict[str, int]:
    ray_class = result.maps["ray_class"]
    return {CLASSES[c]: int((ray_class == c).sum()) for c in CLASSES}


def _write_figures(scene_dir: Path, result: SceneResult) -> dict[str, str]:
    """The figures this scene's stages have, as {key: file name}."""
    maps, files = result.maps, {}

    def out(key: str, name: str) -> Path:
        files[key] = name
        return scene_dir / name

    if maps.get("custom") is not None:
        write_srgb_png(out("custom_png", "custom.png"), maps["custom"])
        write_srgb_png(out("reference_png", "reference.png"), maps["reference"])
    if "abs_err" in maps:
        write_heatmap(out("abs_err_png", "abs_err.png"), maps["abs_err"], "|custom - Mitsuba| (max over RGB)")
    if "p_value" in maps:
        write_pvalue_map(out("p_value_png", "p_value.png"), maps["p_value"], maps["alpha_pixel"])
    if "convergence" in maps:
        series = {label: (list(points), list(points.values())) for label, points in maps["convergence"].items()
                  if points}
        plot_convergence(out("convergence_png", "convergence.png"), series)
    write_class_map(out("hit_classes_png", "hit_classes.png"), maps["ray_class"])
    write_viewer_data(out("viewer_data_js", VIEWER_DATA), result.name, maps, maps["ray_class"].shape)
    write_heatmap(out("t_rel_err_png", "t_rel_err.png"), maps["t_rel_err"], "relative t error against the exact root")
    return files
