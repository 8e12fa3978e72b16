"""Deliberate faults in the custom shader make the right scene fail and name the
right stage (the issue's "done means" for the shader and the planner)."""

from __future__ import annotations

import numpy as np
import pytest

import harness.custom.shade as shade
from harness.custom.intersect import INTERSECTORS
from harness.run import DEFAULT_SCENES_DIR, FAIL, PASS, SCENE_FILE, run_scene
from harness.scene import load_scene


def _run(name, tmp_path):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    return run_scene(scene, INTERSECTORS["rtg-f32"], tmp_path / name)


def _dimmer_mirror(monkeypatch):
    original = shade._Shader._mirror
    monkeypatch.setattr(shade._Shader, "_mirror", lambda self, *a: 0.95 * original(self, *a))


def _wrong_ior(monkeypatch):
    original = shade._Shader.__init__

    def init(self, *args):
        original(self, *args)
        self.iors = self.iors * 1.1

    monkeypatch.setattr(shade._Shader, "__init__", init)


def _linear_falloff(monkeypatch):
    monkeypatch.setattr(shade, "point_light_falloff", lambda distance2: 1.0 / np.sqrt(distance2))


@pytest.mark.parametrize("fault,scene,stage", [
    (_dimmer_mirror, "mirror_ball", "secondary"),
    (_wrong_ior, "glass_ball", "monte_carlo"),
    (_linear_falloff, "diffuse_shadows_ground", "shading"),
])
def test_fault_fails_the_right_scene_and_stage(tmp_path, monkeypatch, fault, scene, stage):
    assert _run(scene, tmp_path / "before").status == PASS
    fault(monkeypatch)
    result = _run(scene, tmp_path / "after")
    assert result.status == FAIL, result.summary_line()
    assert result.verdict.failed_stages == (stage,), result.summary_line()


def test_faults_leave_unrelated_scenes_alone(tmp_path, monkeypatch):
    _dimmer_mirror(monkeypatch)
    _wrong_ior(monkeypatch)
    for name in ("diffuse_shadows_ground", "environment_lit"):
        assert _run(name, tmp_path).status == PASS, name
