"""Pytest plugin: gate your own intersector in your own test suite.

Installed with the package (entry point ``pytest11``), it provides the
``harness_gate`` fixture::

    def test_my_intersector_matches_mitsuba(harness_gate):
        harness_gate(my_tracer.intersect)                          # every shipped scene
        harness_gate(my_tracer.intersect, scenes=["far_sphere"])   # some of them

``intersect`` has the plugin contract (README: "Your own intersector"). The
test fails when a scene fails its gate, a reference is missing or stale, or a
stiff scene's families leave their thresholds, with the failing scenes, their
worst checks and the report's path in the message. Reports go to
``--harness-reports DIR`` (default: pytest's temporary directory).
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
    """A callable ``gate(intersect, scenes=None, *, name=None, stiff=True)``
    that runs the scenes against ``intersect`` and fails the test if the gate fails.
    Returns the run's ``results.json`` record on success."""
    from harness.entrants import plugin
    from harness.errors import HarnessError
    from harness.results import EXIT_PASS, json_safe
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
    from harness.suite import run_suite

    reports_option = request.config.getoption("--harness-reports")
    scenes_option = request.config.getoption("--harness-scenes")

    def gate(intersect, scenes=None, *, name=None, stiff=True):
        label = name or f"{getattr(intersect, '__module__', '?')}:{getattr(intersect, '__qualname__', 'intersect')}"
        scenes_dir = Path(scenes_option) if scenes_option else DEFAULT_SCENES_DIR
        loaded = load_scenes(scene_paths(scenes_dir, list(scenes) if scenes else None))
        reports = Path(reports_option) if reports_option else tmp_path_factory.mktemp("harness-reports")
        try:
            suite = run_suite(loaded, plugin(intersect, label), reports,
                              command=f"pytest {request.node.nodeid}", stiff=stiff,
                              refresh_command=f"harness reference --update --scenes {scenes_dir}")
        except HarnessError as e:
            pytest.fail(f"harness gate could not run {label}: {e}", pytrace=False)
        if suite.exit_code != EXIT_PASS:
            lines = [r.summary_line() for r in suite.failing]
            if suite.stability and suite.stability.failed:
                lines.append(suite.stability.line())
            pytest.fail(f"harness gate failed for {label}:\n  " + "\n  ".join(lines)
                        + f"\nreport: {suite.index}", pytrace=False)
        return json_safe(suite.summary)

    return gate
