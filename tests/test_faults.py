"""Deliberate faults in the custom shader make the right scene fail and name the
right stage (the issue's "done means" for the shader and the planner)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from harness.custom import shade
from harness.custom.intersect import INTERSECTORS
from harness.custom.render import CustomRenderer
from harness.report.console import scene_lines
from harness.results import FAIL, PASS, scene_record
from harness.run import run_scene
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

GOOD = INTERSECTORS["rtg-f32"]


def _run(name, tmp_path, shader_class=None):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    renderer = CustomRenderer(GOOD, functools.partial(shade.shade, shader_class=shader_class)) if shader_class else None
    return run_scene(scene, GOOD, tmp_path / name, renderer=renderer)


class DimmerMirror(shade.NumpyShader):
    def mirror(self, *args):
        return 0.95 * super().mirror(*args)


class WrongIor(shade.NumpyShader):
    def __init__(self, *args):
        super().__init__(*args)
        self.iors = self.iors * 1.1


class LinearFalloff(shade.NumpyShader):
    falloff = staticmethod(lambda distance2: 1.0 / np.sqrt(distance2))


class BothFaults(DimmerMirror, WrongIor):
    pass


@pytest.mark.parametrize("fault,scene,stage", [
    (DimmerMirror, "mirror_ball", "secondary"),
    (WrongIor, "glass_ball", "monte_carlo"),
    (LinearFalloff, "diffuse_shadows_ground", "shading"),
])
def test_fault_fails_the_right_scene_and_stage(tmp_path, fault, scene, stage):
    assert _run(scene, tmp_path / "before").status == PASS
    result = _run(scene, tmp_path / "after", fault)
    assert result.status == FAIL, _lines(result)
    assert result.verdict.failed_stages == (stage,), _lines(result)


def test_faults_leave_unrelated_scenes_alone(tmp_path):
    for name in ("diffuse_shadows_ground", "environment_lit"):
        assert _run(name, tmp_path, BothFaults).status == PASS, name


def _lines(result) -> str:
    """What the console says of ``result`` (an assertion's message)."""
    return "\n".join(scene_lines(scene_record(result)))
