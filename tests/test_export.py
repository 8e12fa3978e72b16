"""`harness export` (issue 16, point 1): for every shipped scene, the files `harness export NAME --dir DIR`
writes, rendered by the recipe it writes beside them (render_reference.py: Mitsuba and numpy, no harness), give
the stored reference within the scene's own gate: deterministic scenes to float32 rounding, Monte Carlo ones at
the reference spp within the scene's z-test. And where the recipe is more than `mi.render(mi.load_file(NAME.xml))`,
NAME.xml alone measurably is not the reference (which is why the recipe exists)."""

from __future__ import annotations

import ast
import runpy
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from harness.cli import main
from harness.compare.stats import z_test
from harness.plan import plan_scene
from harness.reference.export import RECIPE_FILE, RECIPE_SCRIPT, export_scene, kind_of, recipe_source
from harness.reference.mitsuba_env import load_mitsuba
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import load_reference
from tests.conftest import SHIPPED_SCENES

ROUNDING_ABS = 2e-5
"""Largest |export - stored| a deterministic pixel may show (radiance). The XML's camera is a `lookat` (and a
`scale` for the orthographic camera) that Mitsuba's XML parser composes in double and rounds, where the stored
reference's dict has `ScalarTransform4f.look_at` computed in float32: the two camera matrices differ by up to 2
float32 ulps in an entry (orthographic_view, many_spheres), which moves pixels by up to 1.2e-5 (many_spheres;
0 on far_sphere, directional_sun, mirror_ball, near_clip_spheres). A light missing or counted twice moves them
by 1e-2 and more."""

SEED = 1
"""The Monte Carlo recipe's seed: not the reference's (0), so the two estimates are independent."""

PIXEL_CENTRE_FAILS = {"environment_lit": 234, "glass_ball": 544}
"""Pixels (of 12,288) that fail the z-test when NAME.xml is rendered by plain `mi.render` at the reference spp,
seed 1 (measured with Mitsuba 3.9.1 llvm_ad_rgb; the README quotes them): the pixel-area mean is not the
pixel-centre one wherever an edge crosses the pixel. The gate allows 0.25 %, 30 pixels; the recipe fails 0 and
4 (seed 1; 0 and 1 to 6 over seeds 2 to 6)."""


def gate_of(scene):
    """The scene's tightest tolerances over the precision classes (the export is judged as the reference is,
    whichever class the intersector under test has)."""
    keys = ("pixel_abs_tol", "pixel_rel_tol", "mc_alpha", "mc_fail_fraction_max")
    return {k: min(g[k] for g in scene.gates.values()) for k in keys}


def stored(name, mitsuba_variant):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    reference, provenance = load_reference(scene)
    if provenance["variant"] != mitsuba_variant:
        pytest.skip(f"{name}: stored with {provenance['variant']}, this machine runs {mitsuba_variant}")
    return scene, reference


def run_recipe(folder, export, mitsuba_variant, monkeypatch, *extra: str) -> np.ndarray:
    """The recipe line as written (recipe.txt), run in ``folder`` by the written script; its EXR, read back."""
    line = (folder / RECIPE_FILE).read_text().split()
    assert line == export.recipe and line[:2] == ["python", RECIPE_SCRIPT]
    monkeypatch.chdir(folder)
    script = runpy.run_path(str(folder / RECIPE_SCRIPT))
    script["main"](line[2:] + ["--variant", mitsuba_variant, *extra])
    import mitsuba as mi

    return np.array(mi.Bitmap(str(folder / f"{export.name}.exr")), dtype=np.float64)


def check_deterministic(scene, reference, image):
    gate = gate_of(scene)
    if reference.radiance is None:  # hits only: the image is each hit sphere's flat colour, black on a miss
        colours = np.array([scene.material_of(k).color for k in range(len(scene.spheres))] + [(0.0, 0.0, 0.0)])
        expected = colours[reference.hits.index].reshape(image.shape)
    else:
        expected = reference.radiance.astype(np.float64)
    diff = np.abs(image - expected)
    over = ~(diff <= gate["pixel_abs_tol"] + gate["pixel_rel_tol"] * np.abs(expected)).all(axis=2)
    return int(over.sum()), float(diff.max())


def z_fail(scene, reference, image, spp):
    """Share of pixels failing the scene's z-test, as `harness run` judges a Monte Carlo render
    (harness.run._monte_carlo_stage): the export's per-sample variance is not rendered, and the reference's,
    of the same estimator, stands in for it (the larger of the two is what the run takes)."""
    gate = gate_of(scene)
    result = z_test(image, reference.variance, spp, reference.radiance, reference.variance, reference.spp,
                    alpha=gate["mc_alpha"])
    return 1.0 - result.pass_share, int(result.failed.sum())


@pytest.mark.parametrize("name", SHIPPED_SCENES)
def test_the_recipe_renders_the_stored_reference(name, tmp_path, mitsuba_variant, monkeypatch, capsys):
    """Every shipped scene, Monte Carlo ones at the reference spp: about 1 s a deterministic scene and 2 to 3 s a
    Monte Carlo one on 2 cores (glass_ball, path tracing to depth 8 at 1024 spp, the dearest), so none is
    left to `make test-all`."""
    scene, reference = stored(name, mitsuba_variant)
    export = export_scene(scene)
    assert main(["export", name, "--dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert export.recipe_line in out and all(str(tmp_path / f) in out for f in export.files), out
    if plan_scene(scene).has("monte_carlo"):
        spp = scene.render.reference_spp
        image = run_recipe(tmp_path, export, mitsuba_variant, monkeypatch, "--seed", str(SEED))
        share, failed = z_fail(scene, reference, image, spp)
        assert share <= gate_of(scene)["mc_fail_fraction_max"], (
            f"{name} ({export.kind}, seed {SEED}): {failed} pixels fail the z-test ({share:.3%})")
    else:
        image = run_recipe(tmp_path, export, mitsuba_variant, monkeypatch)
        over, worst = check_deterministic(scene, reference, image)
        assert over == 0 and worst <= ROUNDING_ABS, f"{name} ({export.kind}): {over} pixels over, max {worst:.3g}"


def test_the_shipped_scenes_recipes():
    """Which shipped scenes need more than NAME.xml (the README names them)."""
    kinds = {n: kind_of(load_scene(DEFAULT_SCENES_DIR / n / SCENE_FILE)) for n in SHIPPED_SCENES}
    assert {n for n, k in kinds.items() if k == "light_by_light"} == {"diffuse_shadows_ground", "near_clip_spheres"}
    assert {n for n, k in kinds.items() if k == "pixel_centres"} == set(PIXEL_CENTRE_FAILS)


@pytest.mark.parametrize("name", ["diffuse_shadows_ground", "near_clip_spheres"])
def test_the_whole_scene_alone_is_one_light_a_sample(name, mitsuba_variant, tmp_path):
    """NAME.xml keeps every light (an importer reads it back whole), so `mi.render` of it alone is not the
    reference: one sample picks one light (measured: 21,171 of 30,000 and 12,182 of 19,200 pixels over)."""
    scene, reference = stored(name, mitsuba_variant)
    mi = load_mitsuba(mitsuba_variant)
    export = export_scene(scene)
    path = tmp_path / export.scene_file
    path.write_text(export.files[export.scene_file])
    over, worst = check_deterministic(scene, reference, np.array(mi.render(mi.load_file(str(path))), dtype=float))
    assert over > 0.5 * reference.radiance[..., 0].size and worst > 0.1, (name, over, worst)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PIXEL_CENTRE_FAILS))
def test_plain_mi_render_is_not_the_pixel_centre_reference(name, mitsuba_variant, tmp_path):
    scene, reference = stored(name, mitsuba_variant)
    mi = load_mitsuba(mitsuba_variant)
    export = export_scene(scene)
    path = tmp_path / export.scene_file
    path.write_text(export.files[export.scene_file])
    image = np.array(mi.render(mi.load_file(str(path)), seed=SEED), dtype=np.float64)
    share, failed = z_fail(scene, reference, image, scene.render.reference_spp)
    # More than 4 times the allowance, as measured (PIXEL_CENTRE_FAILS): not a few unlucky pixels.
    assert share > 4 * gate_of(scene)["mc_fail_fraction_max"], (name, failed, PIXEL_CENTRE_FAILS[name])


def test_the_recipe_script_is_mitsuba_alone(tmp_path, capsys):
    """render_reference.py is harness/reference/recipe.py unchanged and imports nothing of the harness."""
    assert main(["export", "glass_ball", "--dir", str(tmp_path)]) == 0
    text = (tmp_path / RECIPE_SCRIPT).read_text()
    assert text == recipe_source()
    imported = {alias.name.split(".")[0] for node in ast.walk(ast.parse(text))
                if isinstance(node, (ast.Import, ast.ImportFrom))
                for alias in (node.names if isinstance(node, ast.Import) else [ast.alias(node.module)])}
    assert imported == {"__future__", "argparse", "numpy", "mitsuba", "drjit"}, imported


def test_stdout_and_o_say_when_the_file_alone_is_not_the_reference(tmp_path, capsys):
    assert main(["export", "far_sphere"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("<scene") and captured.err == ""
    assert main(["export", "diffuse_shadows_ground"]) == 0
    captured = capsys.readouterr()
    assert captured.out == export_scene(load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / SCENE_FILE)
                                        ).files["diffuse_shadows_ground.xml"]
    assert "does not render the stored reference" in captured.err and "--dir DIR" in captured.err
    assert main(["export", "glass_ball", "-o", str(tmp_path / "g.xml")]) == 0
    captured = capsys.readouterr()
    assert "wrote" in captured.out and "pixel's centre ray" in captured.err
    sampler = ET.fromstring((tmp_path / "g.xml").read_text()).find("sensor/sampler")
    assert sampler.get("type") == "stratified", "the pixel centre: reference_spp goes on the recipe's line"


def test_a_dir_that_is_a_file_is_refused_and_nothing_written(tmp_path, capsys):
    blocker = tmp_path / "out"
    blocker.write_text("mine")
    assert main(["export", "diffuse_shadows_ground", "--dir", str(blocker)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and str(blocker) in err and "--dir" in err and len(err.splitlines()) == 1
    assert blocker.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(SystemExit) as refused:  # argparse: -o and --dir exclude each other
        main(["export", "far_sphere", "--dir", str(tmp_path / "d"), "-o", str(tmp_path / "x.xml")])
    assert refused.value.code == 2 and "not allowed with" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
