"""Error against run time."""

from __future__ import annotations

import json

from harness.cli import main
from harness.sweep import pareto_front


def test_pareto_front():
    points = [(1.0, 1.0), (2.0, 0.5), (3.0, 0.6), (0.5, 2.0), (2.0, 1.0)]
    assert pareto_front(points) == [True, True, False, True, False]


def test_sweep_command(tmp_path, capsys):
    code = main(["sweep", "far_small_sphere", "single_flat_sphere", "--repeats", "1", "--reports", str(tmp_path),
                 "--intersector", "naive-f32", "--intersector", "rtg-f32", "--intersector", "rtg-f64"])
    out = capsys.readouterr().out
    assert code == 0, out
    sweep = json.loads((tmp_path / "sweep-latest" / "results.json").read_text())["sweep"]
    far = {p["entrant"]: p for p in sweep["points"] if p["scene"] == "far_small_sphere"}
    assert far["naive-f32"]["wrong_fraction"] > 0 == far["rtg-f32"]["wrong_fraction"]
    assert far["rtg-f64"]["t_rel_err_p99"] < far["rtg-f32"]["t_rel_err_p99"] < far["naive-f32"]["t_rel_err_p99"]
    assert not far["naive-f32"]["pareto"] or far["naive-f32"]["seconds"] < far["rtg-f32"]["seconds"]
    assert all(p["seconds"] > 0 for p in sweep["points"])
    for name in ("sweep.html", "sweep_suite.png", "sweep_far_small_sphere.png"):
        assert (tmp_path / "sweep-latest" / name).is_file()
    assert not (tmp_path / "latest").exists(), "reports/latest is for runs with an index page"
    assert f"(the newest: {tmp_path / 'sweep-latest' / 'sweep.html'};" in out


def test_monte_carlo_scenes_get_pixel_error_against_spp(tmp_path, capsys):
    assert main(["sweep", "environment_lit", "--repeats", "1", "--reports", str(tmp_path),
                 "--intersector", "rtg-f32"]) == 0
    capsys.readouterr()
    points = json.loads((tmp_path / "sweep-latest" / "results.json").read_text())["sweep"]["points"]
    pixels = [p for p in points if p["metric"] == "pixels"]
    for shader in ("rtg-f32", "rtg-f32-drjit"):  # the numpy shader and the Dr.Jit one
        custom = sorted((p["spp"], p["wrong_fraction"]) for p in pixels if p["entrant"].split(" @")[0] == shader)
        assert [spp for spp, _ in custom] == [4, 16, 64], shader
        assert custom[0][1] > custom[1][1] > custom[2][1] > 0, f"{shader}: more samples, less error"
    assert any(p["entrant"].startswith("mitsuba-") for p in pixels)
    assert (tmp_path / "sweep-latest" / "sweep_environment_lit_pixels.png").is_file()


def test_run_shows_the_newest_sweep(tmp_path, capsys):
    assert main(["sweep", "far_sphere", "--repeats", "1", "--reports", str(tmp_path), "--intersector", "rtg-f32"]) == 0
    assert main(["run", "far_sphere", "--reports", str(tmp_path)]) == 0
    run = (tmp_path / "latest").resolve()
    assert main(["stiff", "--family", "far", "--rays", "14", "--intersector", "rtg-f32",
                 "--reports", str(tmp_path)]) == 0
    assert main(["sweep", "far_sphere", "--repeats", "1", "--reports", str(tmp_path), "--intersector", "rtg-f32"]) == 0
    capsys.readouterr()
    assert (tmp_path / "latest").resolve() == run, "stiff and sweep leave reports/latest to harness run"
    assert (run / "index.html").is_file()
    assert (tmp_path / "stiff-latest" / "stability.html").is_file()
    results = json.loads((run / "results.json").read_text())
    assert results["sweep"]["page"] == "sweep/sweep.html"
    assert (run / "sweep" / "sweep.html").is_file() and (run / "sweep" / "sweep_suite.png").is_file()
    assert 'src="sweep/sweep_suite.png"' in (run / "index.html").read_text()
