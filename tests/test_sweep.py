"""Error against run time."""

from __future__ import annotations

import json
from html.parser import HTMLParser

from harness.cli import main
from harness.sweep import pareto_front
from tests.conftest import check_report_file


class _Table(HTMLParser):
    """The rows of the first table inside ``details.numbers``, as {header: cell text}."""

    def __init__(self):
        super().__init__()
        self.inside, self.head, self.rows, self.cell = False, [], [], None

    def handle_starttag(self, tag, attrs):
        if tag == "details" and ("class", "numbers") in attrs:
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = ""

    def handle_endtag(self, tag):
        if tag == "details":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append(" ".join(self.cell.split()))
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def _numbers(page: str) -> list[dict[str, str]]:
    table = _Table()
    table.feed(page)
    head, *rows = table.rows
    return [dict(zip(head, row)) for row in rows]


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
    for name in ("sweep.html", "sweep_suite.png", "sweep_far_small_sphere_t.png"):
        assert check_report_file(tmp_path / "sweep-latest" / name, "far_small_sphere", None) is None, name
    assert not (tmp_path / "latest").exists(), "reports/latest is for runs with an index page"
    assert f"(the newest: {tmp_path / 'sweep-latest' / 'sweep.html'};" in out
    page = (tmp_path / "sweep-latest" / "sweep.html").read_text()
    assert 'href="../latest/index.html"' in page, "a link back to the newest run's index"
    for scene in ("far_small_sphere", "single_flat_sphere"):
        wrong = any(p["wrong_fraction"] > 0 for p in sweep["points"] if p["scene"] == scene)
        wrong_chart = tmp_path / "sweep-latest" / f"sweep_{scene}_wrong.png"  # drawn only where some are wrong
        assert check_report_file(wrong_chart, scene, None) is None if wrong else not wrong_chart.exists(), scene
        assert check_report_file(tmp_path / "sweep-latest" / f"sweep_{scene}_t.png", scene, None) is None, scene
        assert f'src="sweep_{scene}_t.png"' in page, scene
    assert page.count('class="column-head"') == 2, "no Monte Carlo scene: no pixel-error column"
    rows = _numbers(page)
    assert len(rows) == len(sweep["points"])
    assert all(row["pixel RMSE"] == "" and row["spp"] == "" for row in rows), "not measured: blank, never 0"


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
    chart = tmp_path / "sweep-latest" / "sweep_environment_lit_pixels.png"
    assert check_report_file(chart, "environment_lit", None) is None
    rows = [r for r in _numbers((tmp_path / "sweep-latest" / "sweep.html").read_text()) if r["spp"]]
    assert len(rows) == len(pixels) and all(r["pixel RMSE"] for r in rows)
    assert all(r["wrong share"] == r["p99 rel. t error"] == "" for r in rows), "not measured: blank, never 0"


def test_run_shows_the_newest_sweep(tmp_path, capsys):
    assert main(["sweep", "far_sphere", "--repeats", "1", "--reports", str(tmp_path), "--intersector", "rtg-f32"]) == 0
    assert main(["run", "far_sphere", "--reports", str(tmp_path)]) == 0
    run = (tmp_path / "latest").resolve()
    assert main(["stiff", "--family", "far", "--rays", "14", "--intersector", "rtg-f32",
                 "--reports", str(tmp_path)]) == 0
    assert main(["sweep", "far_sphere", "--repeats", "1", "--reports", str(tmp_path), "--intersector", "rtg-f32"]) == 0
    capsys.readouterr()
    assert (tmp_path / "latest").resolve() == run, "stiff and sweep leave reports/latest to harness run"
    assert "far_sphere" in (run / "index.html").read_text()
    assert "</html>" in (tmp_path / "stiff-latest" / "stability.html").read_text()
    results = json.loads((run / "results.json").read_text())
    assert results["sweep"]["page"] == "sweep/sweep.html"
    assert check_report_file(run / "sweep" / "sweep.html", "far_sphere", None) is None
    assert check_report_file(run / "sweep" / "sweep_suite.png", "far_sphere", None) is None
    # The index draws the sweep's suite itself, one quantity per axis (harness/report/index_figures.py).
    assert results["sweep"]["suite_chart"] == "sweep_chart.png"
    assert check_report_file(run / "sweep_chart.png", "far_sphere", None) is None
    index = (run / "index.html").read_text()
    assert 'src="sweep_chart.png"' in index and '<a href="sweep/sweep.html" class="sweep-link">' in index
    assert 'href="../index.html"' in (run / "sweep" / "sweep.html").read_text(), "the copy links back to its run"
