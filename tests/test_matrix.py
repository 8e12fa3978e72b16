"""Several intersectors in one run: each judged on every scene, one report each, a scene x intersector index,
every console line naming its intersector, the worst exit code."""

from __future__ import annotations

import html
import json
import xml.etree.ElementTree as ET

from harness.cli import main
from harness.results import worst_text
from tests.conftest import check_report_file

SCENES = ["single_flat_sphere", "near_clip_spheres"]


def test_two_intersectors_one_report_each_and_a_matrix(tmp_path, capsys):
    plugin = tmp_path / "from_zero.py"
    plugin.write_text("from harness.custom.intersect import INTERSECTORS\n"
                      "def intersect(o, d, c, r, tmin, tmax):\n"
                      "    return INTERSECTORS['rtg-f64'](o, d, c, r, 0.0, tmax)  # tmin ignored\n")
    spec = f"{plugin}:intersect"
    junit, results = tmp_path / "junit.xml", tmp_path / "results.json"
    code = main(["run", *SCENES, "--intersector", "rtg-f32", "--intersector", spec, "--no-stiff",
                 "--reports", str(tmp_path / "r"), "--junit", str(junit), "--json", str(results)])
    out = capsys.readouterr().out
    assert code == 1, out  # the plugin fails near_clip_spheres: the worst of the two
    lines = out.splitlines()
    assert lines[0].startswith("harness ") and f"intersectors rtg-f32, {spec} -- 2 scenes from " in lines[0], out
    assert lines[-2].startswith("=== 1 failed, 3 passed in ") and lines[-1].startswith("report: "), out
    scene_lines = [line for line in lines[1:-2] if not line.startswith(" ")]  # check lines are indented
    assert len(scene_lines) == 4 and all(line.startswith(("[rtg-f32] ", f"[{spec}] ")) for line in scene_lines), out
    failing = lines.index(next(line for line in lines if line.startswith(f"[{spec}] near_clip_spheres: FAIL (")))
    assert lines[failing + 1].startswith("    hits contract_violations: "), out
    summary = json.loads(results.read_text())
    assert [e["intersector"] for e in summary["entrants"]] == ["rtg-f32", spec]
    assert [e["verdict"] for e in summary["entrants"]] == ["pass", "fail"] and summary["verdict"] == "fail"
    run_dir = tmp_path / "r" / "latest"
    for entrant in summary["entrants"]:
        index = (run_dir / entrant["dir"] / "index.html").read_text()
        for scene in entrant["scenes"]:
            assert f'href="{scene["name"]}/index.html"' in index, (entrant["intersector"], scene["name"])
            assert check_report_file(run_dir / scene["page"], scene["name"], None) is None, scene["page"]
            assert float(scene["worst"]["fraction"]) >= 0
    page = (run_dir / "index.html").read_text()
    assert all(f'href="{e["dir"]}/index.html"' in page for e in summary["entrants"])
    # Per cell the custom thumbnail that flips to Mitsuba's, the worst check on one line, a sortable column.
    for entrant in summary["entrants"]:
        for scene in entrant["scenes"]:
            assert check_report_file(run_dir / scene["thumbnails"]["thumb_custom"], scene["name"], None) is None
            assert f'src="{scene["thumbnails"]["thumb_custom"]}"' in page
    assert page.count('class="flip"') == 2 * len(SCENES) and page.count('data-sort-type="number"') == 2
    for entrant in summary["entrants"]:
        assert all(html.escape(worst_text(s["worst"]), quote=False) in page for s in entrant["scenes"])
    classes = {c.get("classname") for c in ET.parse(junit).getroot().iter("testcase")}
    assert {f"harness.rtg-f32.{s}" for s in SCENES} | {f"harness.{spec}.{s}" for s in SCENES} <= classes


def test_one_intersector_keeps_the_single_layout(tmp_path, capsys):
    assert main(["run", SCENES[0], "--no-stiff", "--reports", str(tmp_path)]) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "latest" / "results.json").read_text())
    assert summary["intersector"] == "rtg-f32" and "entrants" not in summary
