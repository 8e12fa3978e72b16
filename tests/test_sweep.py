"""Error against run time."""

from __future__ import annotations

import json

from harness.cli import main
from harness.sweep import pareto_front


def test_pareto_front():
    points = [(1.0, 1.0), (2.0, 0.5), (3.0, 0.6), (0.5, 2.0), (2.0, 1.0)]
    assert pareto_front(points) == [True, True, False, True, False]


def test_sweep_command(tmp_path, capsys):
    code = main(["sweep", "far_sphere", "single_flat_sphere", "--repeats", "1", "--reports", str(tmp_path),
                 "--intersector", "naive-f32", "--intersector", "rtg-f32", "--intersector", "rtg-f64"])
    out = capsys.readouterr().out
    assert code == 0, out
    sweep = json.loads((tmp_path / "latest" / "results.json").read_text())["sweep"]
    far = {p["entrant"]: p for p in sweep["points"] if p["scene"] == "far_sphere"}
    assert far["naive-f32"]["wrong_fraction"] > 0 == far["rtg-f32"]["wrong_fraction"]
    assert far["rtg-f64"]["t_rel_err_p99"] < far["rtg-f32"]["t_rel_err_p99"] < far["naive-f32"]["t_rel_err_p99"]
    assert not far["naive-f32"]["pareto"] or far["naive-f32"]["seconds"] < far["rtg-f32"]["seconds"]
    assert all(p["seconds"] > 0 for p in sweep["points"])
    for name in ("sweep.html", "sweep_suite.png", "sweep_far_sphere.png"):
        assert (tmp_path / "latest" / name).is_file()
