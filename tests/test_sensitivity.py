"""Fault sensitivity: the smallest caught size of each fault kind, measured, is what the README says."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from harness.cli import main
from harness.entrants import resolve
from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
from harness.sensitivity import KINDS, detect

README = (Path(__file__).parent.parent / "README.md").read_text()
BY_NAME = {k.name: k for k in KINDS}


def _scenes(kind):
    return {s.name: s for s in load_scenes(scene_paths(DEFAULT_SCENES_DIR, list(kind.scenes)))}


@pytest.mark.parametrize("name,base,size,check", [
    ("t bias", "rtg-f64", 1e-9, "single_flat_sphere: hits t_rel_err_p99"),
    ("t bias", "rtg-f32", 1e-5, "single_flat_sphere: hits t_rel_err_p99"),
    ("primary tmin", "rtg-f64", 1e-6, "stiff tmin_end: required envelope"),
])
def test_detection_thresholds(tmp_path, name, base, size, check):
    """A 1e-7 bias in float64 fails (the issue's example), a 1e-10 one passes: the threshold is 1e-9."""
    detection = detect(BY_NAME[name], resolve(base), _scenes(BY_NAME[name]), tmp_path)
    assert (detection.size, detection.check) == (size, check)


def test_the_readme_table_has_every_kind():
    section = README.split("## Fault sensitivity", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| (.+?) \| .+ \| .+ \| .+ \|$", section, re.M)
    assert [r.replace("\\|", "|") for r in rows[2:]] == [k.name for k in KINDS]


@pytest.mark.slow
def test_the_readme_table_is_what_the_command_measures(tmp_path, capsys):
    assert main(["sensitivity", "--reports", str(tmp_path)]) == 0
    table = capsys.readouterr().out.strip()
    assert table in README
