"""Scene files: the shipped ones load; every kind of invalid input is refused
with one line that names the file and the key."""

from __future__ import annotations

import pytest

from harness.entrants import registry
from harness.errors import SceneError
from harness.gate import DEFAULTS
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE, load_scenes
from tests.conftest import MINIMAL_SCENE, SHIPPED_SCENES, write_scene


@pytest.mark.parametrize("name", SHIPPED_SCENES)
def test_shipped_scene_loads(name):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    assert scene.name == name
    assert scene.description
    assert set(scene.gates) == set(DEFAULTS)
    assert all(set(scene.gates[p]) == set(DEFAULTS[p]) for p in DEFAULTS)


def test_at_least_five_shipped_scenes():
    assert len(SHIPPED_SCENES) >= 5


def test_minimal_scene_values(tmp_path):
    scene = load_scene(write_scene(tmp_path / "mini", MINIMAL_SCENE))
    assert scene.camera.width == 16 and scene.camera.fov_axis == "x" and scene.camera.near_clip == 1.0
    assert scene.spheres[0].radius == 1.0
    assert scene.materials["red"].color == (0.8, 0.2, 0.2)
    assert scene.lights[0].intensity == (10.0, 10.0, 10.0)


def test_gate_override(tmp_path):
    scene = load_scene(write_scene(tmp_path / "g", MINIMAL_SCENE + "\n[gate]\nt_rel_err_max = 0.5\n"))
    for precision in ("f32", "f64"):
        assert scene.gates[precision]["t_rel_err_max"] == 0.5
        assert scene.gates[precision]["pixel_abs_tol"] == DEFAULTS[precision]["pixel_abs_tol"]


def test_gate_override_per_precision(tmp_path):
    text = MINIMAL_SCENE + "\n[gate]\nt_rel_err_max = 0.5\n[gate.f64]\nt_rel_err_max = 1e-9\nnormal_err_max_rad = 1\n"
    scene = load_scene(write_scene(tmp_path / "g", text))
    assert scene.gates["f32"]["t_rel_err_max"] == 0.5 and scene.gates["f64"]["t_rel_err_max"] == 1e-9
    assert scene.gates["f64"]["normal_err_max_rad"] == 1
    assert scene.gates["f32"]["normal_err_max_rad"] == DEFAULTS["f32"]["normal_err_max_rad"]
    assert DEFAULTS["f64"]["t_rel_err_p99_max"] < DEFAULTS["f32"]["t_rel_err_p99_max"]
    with pytest.raises(SceneError, match=r"gate\.f16: unknown key"):
        load_scene(write_scene(tmp_path / "h", MINIMAL_SCENE + "\n[gate.f16]\nt_rel_err_max = 1\n"))
    with pytest.raises(SceneError, match=r"gate\.f64\.foo: unknown key"):
        load_scene(write_scene(tmp_path / "i", MINIMAL_SCENE + "\n[gate.f64]\nfoo = 1\n"))


def test_content_hash_ignores_description_and_gate(tmp_path):
    a = load_scene(write_scene(tmp_path / "a", MINIMAL_SCENE))
    b = load_scene(write_scene(tmp_path / "b", MINIMAL_SCENE.replace("test scene", "other")
                               + "\n[gate]\nt_rel_err_max = 0.5\n"))
    c = load_scene(write_scene(tmp_path / "c", MINIMAL_SCENE.replace("radius = 1.0", "radius = 1.5")))
    assert a.content_hash == b.content_hash != c.content_hash


def test_two_sided_defaults_to_true_and_only_false_enters_the_content_hash(tmp_path):
    albedo = "albedo = [0.8, 0.2, 0.2]"
    scenes = {value: load_scene(write_scene(tmp_path / value, MINIMAL_SCENE.replace(
        albedo, albedo + ("" if value == "omitted" else f"\ntwo_sided = {value}"))))
        for value in ("omitted", "true", "false")}
    assert [s.materials["red"].two_sided for s in scenes.values()] == [True, True, False]
    assert scenes["omitted"].content_hash == scenes["true"].content_hash != scenes["false"].content_hash
    # A two-sided material hashes the fields it had before two_sided existed: every stored reference stays fresh.
    assert set(scenes["true"].materials["red"].content()) == {"name", "type", "color", "ior"}
    assert scenes["false"].materials["red"].content()["two_sided"] is False


# (what to change in MINIMAL_SCENE, the key the error must name, a word of the reason)
BAD_SCENES = {
    "syntax": (("fov = 40.0", "fov = = 40"), "(syntax)", "invalid TOML"),
    "missing camera key": (("fov = 40.0\n", ""), "camera.fov", "missing"),
    "missing top-level": (('description = "test scene"', ""), "description", "missing"),
    "unknown key": (("fov = 40.0", "fov = 40.0\nzoom = 2"), "camera.zoom", "unknown key"),
    "unknown top-level": (('description = "test scene"', 'description = "x"\nfoo = 1'), "foo", "unknown key"),
    "wrong type": (("width = 16", 'width = "16"'), "camera.width", "integer"),
    "float width": (("width = 16", "width = 16.5"), "camera.width", "integer"),
    "bool number": (("fov = 40.0", "fov = true"), "camera.fov", "number"),
    "short vector": (("eye = [0.0, 0.0, 5.0]", "eye = [0.0, 5.0]"), "camera.eye", "3 numbers"),
    "nan": (("radius = 1.0", "radius = nan"), "sphere[0].radius", "finite"),
    "inf": (("eye = [0.0, 0.0, 5.0]", "eye = [0.0, 0.0, inf]"), "camera.eye", "finite"),
    "radius zero": (("radius = 1.0", "radius = 0.0"), "sphere[0].radius", "> 0"),
    "radius negative": (("radius = 1.0", "radius = -1.0"), "sphere[0].radius", "> 0"),
    "unknown material": (('material = "red"', 'material = "blue"'), "sphere[0].material", "unknown material"),
    "unknown material type": (('type = "diffuse"', 'type = "glossy"'), "material.red.type", "unknown material type"),
    "unknown light type": (('type = "point"', 'type = "spot"'), "light[0].type", "unknown light type"),
    "fov zero": (("fov = 40.0", "fov = 0.0"), "camera.fov", "(0, 180)"),
    "fov 180": (("fov = 40.0", "fov = 180.0"), "camera.fov", "(0, 180)"),
    "fov axis": (('fov_axis = "x"', 'fov_axis = "z"'), "camera.fov_axis", "'x' or 'y'"),
    "zero width": (("width = 16", "width = 0"), "camera.width", "> 0"),
    "huge image": (("width = 16", "width = 100000000"), "camera.width", "exceeds"),
    "up parallel": (("up = [0.0, 1.0, 0.0]", "up = [0.0, 0.0, 2.0]"), "camera.up", "parallel"),
    "eye is look_at": (("eye = [0.0, 0.0, 5.0]", "eye = [0.0, 0.0, 0.0]"), "camera.look_at", "differ"),
    "albedo above one": (("albedo = [0.8, 0.2, 0.2]", "albedo = [1.8, 0.2, 0.2]"), "material.red.albedo", "<= 1"),
    "negative intensity": (("intensity = 10.0", "intensity = -1.0"), "light[0].intensity", ">= 0"),
    "unknown gate key": (("intensity = 10.0", "intensity = 10.0\n[gate]\nfoo = 1"), "gate.foo", "unknown key"),
    "negative gate": (("intensity = 10.0", "intensity = 10.0\n[gate]\nt_rel_err_max = -1"),
                      "gate.t_rel_err_max", ">= 0"),
    "ior out of range": (('type = "diffuse"\nalbedo = [0.8, 0.2, 0.2]', 'type = "dielectric"\nior = 0.5'),
                         "material.red.ior", "[1, 4]"),
    "antialias not bool": (("intensity = 10.0", "intensity = 10.0\n[render]\nantialias = 1"),
                           "render.antialias", "true or false"),
    "two_sided not bool": (("albedo = [0.8, 0.2, 0.2]", 'albedo = [0.8, 0.2, 0.2]\ntwo_sided = "no"'),
                           "material.red.two_sided", "true or false"),
    "two_sided on a mirror": (('type = "diffuse"\nalbedo = [0.8, 0.2, 0.2]', 'type = "mirror"\ntwo_sided = false'),
                              "material.red.two_sided", "only a diffuse material"),
    "two_sided on flat, even true": (('type = "diffuse"\nalbedo = [0.8, 0.2, 0.2]',
                                      'type = "flat"\ncolor = 1.0\ntwo_sided = true'),
                                     "material.red.two_sided", "only a diffuse material"),
    "spp zero": (("intensity = 10.0", "intensity = 10.0\n[render]\nspp = 0"), "render.spp", ">= 1"),
    "unknown stiff family": (('description = "test scene"', 'description = "x"\nstiff = ["nope"]'), "stiff",
                             "unknown family"),
    "orthographic with fov": (('fov_axis = "x"', 'type = "orthographic"\nview_width = 2.0'), "camera.fov",
                              "unknown key"),
    "zero light direction": (('type = "point"\nposition = [2.0, 3.0, 4.0]\nintensity = 10.0',
                              'type = "directional"\ndirection = [0.0, 0.0, 0.0]\nirradiance = 1.0'),
                             "light[0].direction", "must not be zero"),
    "two environments": (('type = "point"\nposition = [2.0, 3.0, 4.0]\nintensity = 10.0',
                          'type = "constant"\nradiance = 1.0\n[[light]]\ntype = "constant"\nradiance = 2.0'),
                         "light", "at most one"),
    "mirror with diffuse": (('[material.red]\ntype = "diffuse"\nalbedo = [0.8, 0.2, 0.2]',
                             '[material.red]\ntype = "diffuse"\nalbedo = [0.8, 0.2, 0.2]\n'
                             '[material.chrome]\ntype = "mirror"\n'
                             '[[sphere]]\ncenter = [2.0, 0.0, 0.0]\nradius = 0.5\nmaterial = "chrome"'),
                            "material.chrome", "interreflection"),
    "flat with diffuse": (('[material.red]\ntype = "diffuse"\nalbedo = [0.8, 0.2, 0.2]',
                           '[material.red]\ntype = "diffuse"\nalbedo = [0.8, 0.2, 0.2]\n'
                           '[material.glow]\ntype = "flat"\ncolor = 1.0\n'
                           '[[sphere]]\ncenter = [2.0, 0.0, 0.0]\nradius = 0.5\nmaterial = "glow"'),
                          "material.glow", "area emitter"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_is_refused_naming_file_and_key(tmp_path, case):
    (old, new), key, reason = BAD_SCENES[case]
    assert old in MINIMAL_SCENE, f"test case {case!r} does not apply"
    path = write_scene(tmp_path / "bad", MINIMAL_SCENE.replace(old, new, 1))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {key}: "), message
    assert reason in message, message


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "nope" / SCENE_FILE)



def test_a_drjit_intersector_inherits_its_numpy_twins_expectation(tmp_path):
    text = MINIMAL_SCENE + '\n[expect]\nrtg-f32 = "fail"\nnaive-f32 = "fail"\nnaive-f32-drjit = "pass"\n'
    scene = load_scene(write_scene(tmp_path, text))
    entrants = registry()
    assert scene.expected(entrants["rtg-f32-drjit"]) == "fail"
    assert scene.expected(entrants["naive-f32-drjit"]) == "pass"  # named itself
    assert scene.expected(entrants["rtg-f64-drjit"]) == scene.expected(entrants["rtg-f64"]) == "pass"
    assert scene.expected(entrants["mitsuba-llvm"]) == "pass"


def test_expectation_names_are_checked_against_the_registry_when_loaded(tmp_path):
    path = write_scene(tmp_path / "other", MINIMAL_SCENE + '\n[expect]\nrtg-f32-cuda = "fail"\n')
    assert load_scene(path).expect == {"rtg-f32-cuda": "fail"}  # data in the scene model
    with pytest.raises(SceneError, match="expect.rtg-f32-cuda: unknown key"):
        load_scenes([path])


REACH = """
[reach.f32]
metrics = ["t_rel_err_p99"]
peers = ["stable-f32"]
margin = 1.0
reason = "float32 keeps 7 digits"

[reach.f32.evidence.t_rel_err_p99]
stable-f32 = 0.01
"""


def test_a_reach_table_loads_with_a_margin_of_one_or_more(tmp_path):
    """[reach.f32]: the metrics, peers, margin (1 is the least: the worst peer itself), reason and evidence."""
    for margin in (1.0, 1.5):
        scene = load_scene(write_scene(tmp_path / "ok", MINIMAL_SCENE + REACH.replace("1.0", str(margin))))
        reach = scene.reach["f32"]
        assert (reach.metrics, reach.peers, reach.margin) == (("t_rel_err_p99",), ("stable-f32",), margin)
        assert reach.evidence == {"t_rel_err_p99": {"stable-f32": 0.01}} and reach.reason == "float32 keeps 7 digits"


@pytest.mark.parametrize("old,new,key,reason", [
    ('metrics = ["t_rel_err_p99"]', "metrics = []", "metrics", "must be a non-empty list of names"),
    ('metrics = ["t_rel_err_p99"]', 'metrics = "t_rel_err_p99"', "metrics", "must be a non-empty list of names"),
    ('peers = ["stable-f32"]', "peers = [1]", "peers", "must be a non-empty list of names"),
    ('metrics = ["t_rel_err_p99"]', 'metrics = ["t_rel_err_mean"]', "metrics",
     "unknown metric 't_rel_err_mean' (allowed: t_rel_err_p99, t_rel_err_max)"),
    ("margin = 1.0", "margin = 0.99", "margin", "must be >= 1, got 0.99"),
    ("[reach.f32.evidence.t_rel_err_p99]", "[reach.f32.evidence.t_rel_err_max]", "evidence.t_rel_err_p99",
     "missing required key"),
    ("stable-f32 = 0.01", "stable-f32 = 0.01\n[reach.f32.evidence.t_rel_err_max]\nstable-f32 = 0.02",
     "evidence.t_rel_err_max", "unknown key (allowed: t_rel_err_p99)"),
    ("stable-f32 = 0.01", 'stable-f32 = "1%"', "evidence.t_rel_err_p99.stable-f32", "must be a number, got a string"),
], ids=["no metrics", "metrics a string", "peer not a name", "unknown metric", "margin under one",
        "no evidence of a metric", "evidence of another metric", "evidence not a number"])
def test_a_bad_reach_table_is_refused_word_for_word(tmp_path, old, new, key, reason):
    path = write_scene(tmp_path / "bad", MINIMAL_SCENE + REACH.replace(old, new))
    with pytest.raises(SceneError) as refused:
        load_scene(path)
    assert str(refused.value) == f"{path}: reach.f32.{key}: {reason}"
