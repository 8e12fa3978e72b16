"""Pytest plugin: gate your own intersector in your own test suite.

Installed with the package (entry point ``pytest11``), it provides the
``harness_gate`` fixture::

    def test_my_intersector_matches_mitsuba(harness_gate):
        harness_gate(my_tracer.intersect)                          # every shipped scene
        harness_gate(my_tracer.intersect, scenes=["far_sphere"])   # some of them

``intersect`` has the plugin contract (README: "Your own intersector"). The
test fails when a scene fails its gate, a reference is missing or stale, the
stiff families leave their required envelopes, or the run regresses against
the project's baseline; its message is the console's: each failing scene with
one line per failing check (value, limit, how far over, counts), the tally
and the report's path (:mod:`harness.report.console`). The project's ``[tool.sphere-harness]`` (in the
pytest root's ``pyproject.toml``: expected failures with reasons, the
baseline) applies; ``expect=`` adds expectations and ``baseline=`` names a
baseline file. Reports go to ``--harness-reports DIR`` (default: pytest's
temporary directory).
"""

from __future__ import annotations

from pathlib import Path

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("harness", "sphere reference-validation harness")
    group.addoption("--harness-reports", default=None, metavar="DIR",
                    help="where harness_gate writes its reports (default: a temporary directory)")
    group.addoption("--harness-scenes", default=None, metavar="DIR",
                    help="scene folder for harness_gate (default: the shipped reference_scenes/)")


@pytest.fixture
def harness_gate(request, tmp_path_factory):
    """A callable ``gate(intersect, scenes=None, *, name=None, stiff=True, expect=(), baseline=None)`` that
    runs the scenes against ``intersect`` and fails the test if the gate fails. ``expect``: expectations as the
    project's ``[[tool.sphere-harness.expect]]`` tables (dicts with ``scene`` or ``stiff``, ``verdict``,
    ``reason``). Returns the run's ``results.json`` content on success."""
    import dataclasses
    import time

    from harness.baseline import read_baseline
    from harness.entrants import plugin
    from harness.errors import HarnessError
    from harness.project import load_project, read_expectation
    from harness.results import EXIT_PASS, json_safe
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
    from harness.suite import run_suite

    reports_option = request.config.getoption("--harness-reports")
    scenes_option = request.config.getoption("--harness-scenes")
    pyproject = Path(request.config.rootpath) / "pyproject.toml"

    def gate(intersect, scenes=None, *, name=None, stiff=True, expect=(), baseline=None):
        label = name or f"{getattr(intersect, '__module__', '?')}:{getattr(intersect, '__qualname__', 'intersect')}"
        scenes_dir = Path(scenes_option) if scenes_option else DEFAULT_SCENES_DIR
        began = time.perf_counter()
        problem = None
        try:
            names = [scenes] if isinstance(scenes, str) else list(scenes or [])  # one name, or several
            loaded = load_scenes(scene_paths(scenes_dir, names or None))
            project = load_project(pyproject) if pyproject.is_file() else load_project()
            extra = tuple(read_expectation("harness_gate(...)", e, f"expect[{k}]", label) for k, e in enumerate(expect))
            project = dataclasses.replace(project, expectations=extra + project.expectations)
            baseline_path = Path(baseline) if baseline else (
                project.baseline if project.baseline and project.baseline.is_file() else None)
            reports = Path(reports_option) if reports_option else tmp_path_factory.mktemp("harness-reports")
            suite = run_suite(loaded, plugin(intersect, label), reports, command=f"pytest {request.node.nodeid}",
                              stiff=stiff, refresh_command=f"harness reference --update --scenes {scenes_dir}",
                              project=project, baseline=read_baseline(baseline_path) if baseline_path else None,
                              baseline_file=str(baseline_path or ""))
        except HarnessError as e:
            problem = str(e)
        # pytest.fail outside the handler: inside it, pytest would print the error twice ("During handling of
        # the above exception, another exception occurred").
        if problem is not None:
            pytest.fail(f"harness gate could not run {label}: {problem}", pytrace=False)
        if suite.exit_code != EXIT_PASS:
            pytest.fail(failure_message(label, suite, time.perf_counter() - began), pytrace=False)
        return json_safe(suite.summary)

    return gate


def failure_message(label: str, suite, seconds: float) -> str:
    """What a failed gate says, in the console's words (:mod:`harness.report.console`): each failing scene's
    status line and its failing checks, the stiff stage's failing families, the baseline's regressions, the
    tally and the report's path."""
    from harness.report import console

    summary = suite.summary
    lines = [line for record in console.failing(summary["scenes"]) for line in console.scene_lines(record)]
    if summary.get("stability") and summary["stability"]["verdict"] == "fail":
        lines.append(console.stiff_status_line(summary["stability"]))
        lines += [console.INDENT + line for line in console.stiff_failure_lines(summary["stability"])]
    lines += [f"baseline regression: {r['text']}" for r in (summary.get("baseline") or {}).get("regressions", [])]
    tally = console.tally_line([r["status"] for r in summary["scenes"]], seconds, console.run_extras(summary))
    return "\n".join([f"harness gate failed for {label}:", *("  " + line for line in lines), tally,
                      f"report: {suite.index}"])
