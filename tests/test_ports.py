"""The gate on published code: faithful ports of six renderers' sphere routines (tests/ports/, each citing
its source) get the verdicts their design earns, with the check that names the failure.

``make test`` runs each port on the scenes and families that decide its verdict (a sample); the slow variants
run ``harness run`` on every shipped scene and ``harness stiff`` on every family, as a user's CI would."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from harness.cli import main

PORTS = ("rtiow", "embree", "mitsuba3", "pbrt_v4", "pbrt_v3", "cycles")
DECISIVE = {
    # port: {scene: the check that fails it, or None where it passes}
    "rtiow": {"far_small_sphere": None, "huge_ground_sphere": None, "camera_inside_sphere": None},
    "embree": {"far_small_sphere": None, "huge_ground_sphere": None, "camera_inside_sphere": None},
    "mitsuba3": {"far_small_sphere": None, "huge_ground_sphere": None, "camera_inside_sphere": None},
    "pbrt_v4": {"far_small_sphere": None, "huge_ground_sphere": None, "camera_inside_sphere": None},
    "pbrt_v3": {"far_small_sphere": "hits custom_wrong", "huge_ground_sphere": None},
    "cycles": {"camera_inside_sphere": "hits custom_wrong", "near_clip_spheres": "hits custom_wrong"},
}
STIFF_DECISIVE = {"pbrt_v4": "concentric", "pbrt_v3": "far", "cycles": "inside"}
"""A family each port that fails ``harness stiff`` fails."""


def _spec(port: str) -> str:
    return f"{Path(__file__).parent / 'ports' / port}.py:intersect"


def _module(port: str):
    return importlib.import_module(f"tests.ports.{port}")


@pytest.mark.parametrize("port", PORTS)
def test_every_port_says_where_it_comes_from(port):
    module = _module(port)
    assert module.PRECISION in ("f32", "f64") and module.EXPECTED in ("pass", "fail")
    assert module.EXPECTED_STIFF in ("pass", "fail") and module.WHY and "commit" in module.SOURCE


@pytest.mark.parametrize("port", PORTS)
def test_decisive_scenes(tmp_path, capsys, port):
    scenes = DECISIVE[port]
    code = main(["run", *scenes, "--intersector", _spec(port), "--no-stiff", "--reports", str(tmp_path)])
    out = capsys.readouterr().out
    lines = out.splitlines()
    for scene, check in scenes.items():
        at = next(k for k, line in enumerate(lines) if f"] {scene}: " in line)
        if check is None:
            assert f"{scene}: PASS" in lines[at], lines[at]
        else:
            assert f"{scene}: FAIL (" in lines[at], lines[at]
            checks = [line.strip() for line in lines[at + 1:] if line.startswith("    ")][:20]
            assert any(line.startswith(f"{check}: ") for line in checks), out  # one line per failing check
    assert code == (1 if any(scenes.values()) else 0), out


@pytest.mark.parametrize("port", sorted(STIFF_DECISIVE))
def test_decisive_stiff_family(tmp_path, capsys, port):
    family = STIFF_DECISIVE[port]
    assert main(["stiff", "--family", family, "--rays", "3000", "--intersector", _spec(port),
                 "--reports", str(tmp_path)]) == 1
    assert f"on {family}: outside the required envelope" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("port", PORTS)
def test_harness_run_on_every_scene(tmp_path, capsys, port):
    """As a user's CI: every shipped scene and the stiff families they name, no configuration."""
    code = main(["run", "--intersector", _spec(port), "--reports", str(tmp_path)])
    assert code == (0 if _module(port).EXPECTED == "pass" else 1), capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("port", PORTS)
def test_harness_stiff_on_every_family(tmp_path, capsys, port):
    code = main(["stiff", "--intersector", _spec(port), "--reports", str(tmp_path)])
    assert code == (0 if _module(port).EXPECTED_STIFF == "pass" else 1), capsys.readouterr().out
