"""`harness run` and friends on the shipped scenes, in-process through the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from harness.cli import main
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR
from harness.store import REFERENCE_NAME, read_render
from tests.conftest import MINIMAL_SCENE, SHIPPED_SCENES, check_report_file, write_scene

FAR = "far_sphere"


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def verdicts(out: str) -> dict[str, str]:
    """Scene name -> verdict word, from the per-scene lines ``[intersector] scene: VERDICT ...`` (not the stiff
    or report lines)."""
    lines = [line.split("] ", 1)[1] for line in out.splitlines() if line.startswith("[")]
    return {line.split(":")[0]: line.split()[1] for line in lines if not line.startswith("stiff:")}


EXPECTED_FAILURES = {
    "naive-f32": {"far_small_sphere", "many_spheres", "orthographic_view"},
    "stable-f32": {"far_small_sphere", "many_spheres", "orthographic_view"},
}
"""The scenes each intersector is known to fail, written here rather than read from the scenes' ``[expect]``
tables (the harness's own data): the textbook float32 discriminant loses t at distance/radius 1000 and more
(far_small_sphere, many_spheres' far rows, the orthographic camera 1000 units out). The test checks the tables
say the same."""


def expected(intersector: str, failing: set[str] = frozenset()) -> dict[str, str]:
    """What each shipped scene should say: XFAIL where :data:`EXPECTED_FAILURES` lists it, FAIL for
    ``failing`` (a failure no scene declares), PASS for the rest; and each scene's own ``[expect]`` entry
    must agree with that list."""
    known = EXPECTED_FAILURES.get(intersector, set())
    out = {}
    for name in SHIPPED_SCENES:
        scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
        assert (scene.expect.get(intersector) == "fail") == (name in known), f"{name}: [expect] {intersector}"
        out[name] = "XFAIL" if name in known else "FAIL" if name in failing else "PASS"
    return out


def test_default_passes_every_shipped_scene(tmp_path, capsys):
    assert "rtg-f32" not in EXPECTED_FAILURES  # every scene, no expected failure
    code, out, _ = run(capsys, "run", "--reports", str(tmp_path))
    assert code == 0, out
    assert verdicts(out) == expected("rtg-f32")
    assert "stiff: PASS" in out
    results = json.loads((tmp_path / "latest" / "results.json").read_text())
    assert results["verdict"] == "pass" and results["intersector"] == "rtg-f32"
    assert results["stability"]["verdict"] == "pass"
    stability_page = (tmp_path / "latest" / "stability.html").read_text()
    assert all(c["family"] in stability_page for c in results["stability"]["cells"]) and "</html>" in stability_page
    run_dir = (tmp_path / "latest").resolve()
    assert out.splitlines()[-1] == f"report: {tmp_path / run_dir.name / 'index.html'}"
    for record in results["scenes"]:
        page = tmp_path / "latest" / record["name"]
        camera = load_scene(DEFAULT_SCENES_DIR / record["name"] / "scene.toml").camera
        shape = (camera.height, camera.width)
        for f in record["files"].values():
            path = page.parent / f if f.endswith("index.html") else page / f
            problem = check_report_file(path, record["name"], shape)
            assert problem is None, f"{record['name']}/{f}: {problem}"
        files, stages = record["files"], record["stages"]
        assert ("custom_png" in files) == ("shading" in stages), record["name"]
        assert ("p_value_png" in files) == ("convergence_png" in files) == ("monte_carlo" in stages), record["name"]
        assert ("abs_err_png" in files) == ("shading" in stages and "monte_carlo" not in stages), record["name"]


@pytest.mark.parametrize("intersector", ["naive-f32", "stable-f32"])
def test_textbook_discriminant_fails_only_the_far_sphere(tmp_path, capsys, intersector):
    code, out, _ = run(capsys, "run", "--intersector", intersector, "--reports", str(tmp_path), "--no-stiff")
    assert code == 1, out
    assert verdicts(out) == expected(intersector, failing={FAR}), out


@pytest.mark.slow
@pytest.mark.parametrize("intersector", ["naive-f64", "stable-f64", "rtg-f64"])
def test_float64_passes_everything(tmp_path, capsys, intersector):
    code, out, _ = run(capsys, "run", "--intersector", intersector, "--reports", str(tmp_path))
    assert code == 0, out
    assert verdicts(out) == expected(intersector), out


def test_far_root_plugin_fails_and_names_scenes(tmp_path, capsys):
    code, out, _ = run(capsys, "run", "--intersector", "tests.plugins.faulty:far_root", "--reports", str(tmp_path))
    assert code == 1
    failing = {n for n, v in verdicts(out).items() if v == "FAIL"}
    assert failing == set(SHIPPED_SCENES), out
    lines = out.splitlines()
    for k, line in enumerate(lines):  # each failing scene's first check line: the wrong rays
        if line.startswith("[") and line.split("] ", 1)[1].split(":")[0] in failing:
            assert lines[k + 1].startswith("    hits custom_wrong: ") and "wrong-root hits" in lines[k + 1], out
    assert "stiff: FAIL (" in out and "outside the required envelope" in out, "a plugin is gated by the envelopes"
    record = json.loads((tmp_path / "latest" / "results.json").read_text())["scenes"][0]
    assert record["metrics"]["hits"]["custom wrong root"] > 0


def test_nan_t_counts_as_failure(tmp_path, capsys):
    code, out, _ = run(capsys, "run", "single_flat_sphere", "--intersector", "tests.plugins.faulty:nan_t",
                       "--reports", str(tmp_path), "--no-stiff")
    assert code == 1, out
    record = json.loads((tmp_path / "latest" / "results.json").read_text())["scenes"][0]
    assert record["metrics"]["hits"]["nonfinite_t"] > 0
    assert record["metrics"]["hits"]["t_rel_err_max"] == "nan"


def test_bad_scene_exits_2_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    scenes = tmp_path / "scenes"
    write_scene(scenes / "bad", MINIMAL_SCENE.replace("radius = 1.0", "radius = -2.0"))
    reports = tmp_path / "reports"
    code, out, err = run(capsys, "run", "--scenes", str(scenes), "--reports", str(reports))
    assert code == 2
    assert err.strip() == f"error: {scenes / 'bad' / 'scene.toml'}: sphere[0].radius: must be > 0, got -2.0"
    assert not reports.exists()
    code, _, err = run(capsys, "reference", "--scenes", str(scenes))
    assert code == 2 and "sphere[0].radius" in err
    assert not (scenes / "bad" / REFERENCE_NAME).exists()


@pytest.mark.parametrize("spec,message", [
    ("tests.plugins.nope:f", "cannot import"),
    ("tests.plugins.faulty:wrong_shape", "shape"),
    ("nonsense", "unknown intersector"),
])
def test_bad_plugin_exits_2(tmp_path, capsys, spec, message):
    code, _, err = run(capsys, "run", "single_flat_sphere", "--intersector", spec, "--reports", str(tmp_path))
    assert code == 2 and message in err and err.count("\n") == 1


def test_unknown_scene_name_exits_2(tmp_path, capsys):
    code, _, err = run(capsys, "run", "no_such_scene", "--reports", str(tmp_path))
    assert code == 2 and "no scene named 'no_such_scene'" in err


def test_missing_and_stale_references_exit_2_and_3(scenes_copy, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    (scenes_copy / FAR / REFERENCE_NAME).unlink()
    scene_file = scenes_copy / "single_flat_sphere" / "scene.toml"
    scene_file.write_text(scene_file.read_text().replace("radius = 1.0", "radius = 1.1"))
    code, out, _ = run(capsys, "run", FAR, "single_flat_sphere", "--scenes", str(scenes_copy),
                       "--reports", str(tmp_path), "--no-stiff")
    assert code == 2, "a missing reference outranks a stale one"
    lines = {line.split("] ", 1)[1].split(":")[0]: line for line in out.splitlines() if line.startswith("[")}
    assert "no stored reference" in lines[FAR] and f"harness reference --update {FAR}" in lines[FAR]
    flat = lines["single_flat_sphere"]
    assert "stale" in flat and "harness reference --update single_flat_sphere" in flat

    code, out, _ = run(capsys, "reference", "--missing", "--scenes", str(scenes_copy))
    assert code == 0 and out.splitlines() == [line for line in out.splitlines() if line.startswith(FAR)], out
    assert "new" in out
    code, out, _ = run(capsys, "run", FAR, "single_flat_sphere", "--scenes", str(scenes_copy),
                       "--reports", str(tmp_path), "--no-stiff")
    assert code == 3, "only the stale reference is left"
    code, out, _ = run(capsys, "reference", "--update", "single_flat_sphere", "--scenes", str(scenes_copy))
    assert code == 0 and "hit or sphere changed on" in out, out
    _, provenance, _ = read_render(scenes_copy / FAR / REFERENCE_NAME)
    assert provenance["mitsuba_version"] and provenance["scene_hash"]
    code, out, _ = run(capsys, "run", FAR, "single_flat_sphere", "--scenes", str(scenes_copy),
                       "--reports", str(tmp_path), "--no-stiff")
    assert code == 0, out


def test_console_script_lists_intersectors():
    script = Path(sys.executable).parent / "harness"
    out = subprocess.run([str(script), "intersectors"], capture_output=True, text=True, check=True).stdout
    assert "rtg-f32" in out and "(default)" in out and "naive-f64" in out


def test_a_mitsuba_error_is_a_reference_error_not_a_failure(scenes_copy, tmp_path, capsys):
    """Tamper with the stored Mitsuba hits of one scene (as a Mitsuba bug would):
    the oracle blames the reference, and the custom intersector still passes."""
    import numpy as np

    from harness.records import Hits, Render
    from harness.store import write_render

    path = scenes_copy / FAR / REFERENCE_NAME
    render, provenance, shape = read_render(path)
    index = render.hits.index.copy()
    t = render.hits.t_param.copy()
    rows, cols = np.divmod(np.arange(index.size), render.radiance.shape[1])
    centre = (abs(rows - render.radiance.shape[0] / 2) < 20) & (abs(cols - render.radiance.shape[1] / 2) < 20)
    broken = np.flatnonzero((index >= 0) & centre)[::31][:40]  # well inside the silhouette
    index[broken], t[broken] = -1, np.inf
    write_render(path, Render(Hits(t, index), render.surface, render.radiance), shape, provenance)

    code, out, _ = run(capsys, "run", FAR, "--scenes", str(scenes_copy), "--reports", str(tmp_path),
                       "--intersector", "rtg-f64", "--no-stiff")
    assert code == 0, out
    hits = json.loads((tmp_path / "latest" / "results.json").read_text())["scenes"][0]["metrics"]["hits"]
    assert hits["reference_wrong"] == len(broken) and hits["Mitsuba false miss"] == len(broken)
    assert hits["custom_wrong"] == 0


def test_reference_check_and_ci_refusal(scenes_copy, capsys, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    code, out, _ = run(capsys, "reference", "--check", "far_sphere", "single_flat_sphere", "--scenes", str(scenes_copy))
    assert code == 0 and out.count("matches Mitsuba") == 2, out

    path = scenes_copy / FAR / REFERENCE_NAME
    render, provenance, shape = read_render(path)
    from harness.records import Render
    from harness.store import write_render
    write_render(path, Render(render.hits, render.surface, render.radiance * 1.01), shape, provenance)
    code, out, _ = run(capsys, "reference", "--check", FAR, "--scenes", str(scenes_copy))
    assert code == 3 and "STALE" in out and "radiance changed on" in out, out

    monkeypatch.setenv("CI", "true")
    before = path.read_bytes()
    code, _, err = run(capsys, "reference", "--update", FAR, "--scenes", str(scenes_copy))
    assert code == 2 and "refused because CI is set" in err
    assert path.read_bytes() == before


def test_junit_and_json_outputs(tmp_path, capsys):
    import xml.etree.ElementTree as ET

    junit, results = tmp_path / "ci" / "junit.xml", tmp_path / "ci" / "results.json"
    code, out, _ = run(capsys, "run", FAR, "single_flat_sphere", "--intersector", "naive-f32", "--reports",
                       str(tmp_path / "r"), "--junit", str(junit), "--json", str(results))
    assert code == 1
    suite = ET.parse(junit).getroot()
    cases = {(c.get("classname"), c.get("name")): c for c in suite.iter("testcase")}
    assert set(cases) == {("harness.far_sphere", s) for s in ("hits", "shading", "shadows")} | {
        ("harness.single_flat_sphere", "hits")}
    failure = cases[("harness.far_sphere", "hits")].find("failure")
    assert "hits t_rel_err_p99: " in failure.get("message") and "; limit 1e-05: " in failure.get("message")
    assert "Limit's reason (t_rel_err_p99 <= 1e-05, gate.t_rel_err_p99_max): " in failure.text
    assert cases[("harness.single_flat_sphere", "hits")].find("failure") is None
    assert suite.get("failures") == "2" and suite.get("tests") == "4"
    assert json.loads(results.read_text())["verdict"] == "fail"


def test_time_by_stage_in_results(tmp_path, capsys):
    assert main(["run", FAR, "glass_ball", "--reports", str(tmp_path)]) == 0
    capsys.readouterr()
    results = json.loads((tmp_path / "latest" / "results.json").read_text())
    assert {"import", "reference", "rays", "custom", "oracle", "compare", "report"} <= set(results["timings"])
    assert all(v >= 0 for v in results["timings"].values())
    glass = next(s for s in results["scenes"] if s["name"] == "glass_ball")
    assert "convergence" in glass["timings"] and abs(sum(glass["timings"].values()) - glass["seconds"]) < 1e-9
    assert "Time by stage" in (tmp_path / "latest" / "index.html").read_text()


def test_report_stage_covers_the_figures_and_pages(tmp_path, capsys, monkeypatch):
    """The "report" stage holds writing the figures and pages, not only the EXRs: every span spent in
    ``_write_figures`` (timed here around the real one) lies inside the recorded time, for the scene and for
    the run. No threshold on how long anything takes."""
    import time

    from harness.report import html

    spans: dict[str, float] = {}
    write_figures = html._write_figures

    def timed(scene_dir, result):
        began = time.perf_counter()
        files = write_figures(scene_dir, result)
        spans[result.name] = time.perf_counter() - began
        return files

    monkeypatch.setattr(html, "_write_figures", timed)
    assert main(["run", FAR, "--no-stiff", "--reports", str(tmp_path)]) == 0
    capsys.readouterr()
    results = json.loads((tmp_path / "latest" / "results.json").read_text())
    (scene,) = results["scenes"]
    assert set(spans) == {FAR} and spans[FAR] > 0
    assert {"import", "reference", "rays", "custom", "oracle", "compare", "report"} <= set(results["timings"])
    assert scene["timings"]["report"] >= spans[FAR]
    assert results["timings"]["report"] >= scene["timings"]["report"]
    assert abs(sum(scene["timings"].values()) - scene["seconds"]) < 1e-9
