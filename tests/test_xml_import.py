"""Mitsuba 3 XML import (issue 16, points 2 and 3): what is mapped, to what, and what is refused with one line
naming the file, the line and the element, exit 2 and nothing written."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.errors import InputError, SourceError
from harness.reference import xml_plugins
from harness.reference.xml_import import import_xml, load_xml_scene
from harness.scene import Material
from harness.scene_file import parse_scene

ONE_SIDED = "two_sided" in Material.__dataclass_fields__
"""Whether the harness scene has one-sided diffuse materials yet (issue 16 point 2; another change adds it):
until then a plain ``diffuse``'s scene is written with ``two_sided = false`` but cannot be loaded."""
needs_one_sided = pytest.mark.skipif(not ONE_SIDED, reason="harness.scene.Material has no two_sided yet")

SENSOR = """    <sensor type="{sensor}">
{camera}        <transform name="to_world">
            <lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="1"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="16"/>
            <integer name="height" value="12"/>
{rfilter}        </film>
    </sensor>
"""
BSDF = """    <bsdf type="twosided" id="white">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.8"/>
        </bsdf>
    </bsdf>
"""
SPHERE = """    <shape type="sphere">
        <float name="radius" value="1"/>
        <ref id="white"/>
    </shape>
"""
LIGHT = """    <emitter type="point">
        <point name="position" value="2, 3, 4"/>
        <rgb name="intensity" value="20"/>
    </emitter>
"""


def scene_xml(*, integrator='<integrator type="direct"/>', sensor="perspective",
              camera='        <float name="fov" value="45"/>\n', rfilter='            <rfilter type="box"/>\n',
              bsdf=BSDF, shapes=SPHERE, emitters=LIGHT) -> str:
    return ('<scene version="3.0.0">\n'
            f"    {integrator}\n"
            + SENSOR.format(sensor=sensor, camera=camera, rfilter=rfilter) + bsdf + shapes + emitters + "</scene>\n")


def write(tmp_path: Path, text: str, name: str = "scene.xml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def line_of(text: str, needle: str | tuple[str, str]) -> int:
    """The first line holding ``needle``; for ``(anchor, needle)``, the first one at or after ``anchor``'s."""
    lines = text.splitlines()
    start = 0
    if isinstance(needle, tuple):
        start = line_of(text, needle[0]) - 1
        needle = needle[1]
    return next(k for k, line in enumerate(lines[start:], start + 1) if needle in line)


def test_the_base_scene_imports(tmp_path):
    scene = load_xml_scene(write(tmp_path, scene_xml()))
    assert scene.name == "scene" and scene.path == tmp_path / "scene.xml"
    assert scene.camera.eye == (0.0, 0.0, 5.0) and scene.camera.look_at == (0.0, 0.0, 0.0)
    assert scene.camera.near_clip == 0.01 and (scene.camera.width, scene.camera.height) == (16, 12)
    assert scene.materials["white"] == Material("white", "diffuse", (0.8, 0.8, 0.8))
    assert scene.spheres[0].center == (0.0, 0.0, 0.0) and scene.spheres[0].radius == 1.0
    assert scene.lights[0].intensity == (20.0, 20.0, 20.0) and not scene.render.antialias


@pytest.mark.parametrize("transform,center,radius", [
    ('<scale value="2"/><translate x="1" y="2" z="3"/>', (1.0, 2.0, 3.0), 2.0),
    ('<scale value="0.5"/><rotate y="1" angle="30"/><translate x="1.1" y="0.5" z="0.8"/>', (1.1, 0.5, 0.8), 0.5),
    ('<matrix value="0 -3 0 1  3 0 0 0  0 0 3 -2  0 0 0 1"/>', (1.0, 0.0, -2.0), 3.0),
])
def test_a_similarity_to_world_places_the_sphere(tmp_path, transform, center, radius):
    shapes = f"""    <shape type="sphere">
        <transform name="to_world">{transform}</transform>
        <ref id="white"/>
    </shape>
"""
    sphere = load_xml_scene(write(tmp_path, scene_xml(shapes=shapes))).spheres[0]
    assert np.allclose(sphere.center, center, rtol=0, atol=1e-15) and math.isclose(sphere.radius, radius,
                                                                                     rel_tol=1e-15)


def test_center_and_radius_compose_with_to_world_as_mitsuba_does(tmp_path):
    """Mitsuba: to_world * translate(center) * scale(radius) (src/shapes/sphere.cpp)."""
    shapes = """    <shape type="sphere">
        <point name="center" x="1" y="0" z="0"/>
        <float name="radius" value="0.5"/>
        <transform name="to_world"><scale value="2"/><translate x="0" y="1" z="0"/></transform>
        <ref id="white"/>
    </shape>
"""
    sphere = load_xml_scene(write(tmp_path, scene_xml(shapes=shapes))).spheres[0]
    assert sphere.center == (2.0, 1.0, 0.0) and sphere.radius == 1.0


@pytest.mark.parametrize("axis,width,height,expected", [
    ("x", 16, 12, "x"), ("y", 16, 12, "y"), ("smaller", 16, 12, "y"), ("larger", 16, 12, "x"),
    ("smaller", 12, 16, "x"), ("larger", 12, 16, "y"), ("smaller", 12, 12, "x"), ("larger", 12, 12, "y"),
])
def test_fov_axis_smaller_and_larger_follow_mitsubas_aspect_rule(tmp_path, axis, width, height, expected):
    text = scene_xml(camera=f'        <float name="fov" value="45"/>\n        <string name="fov_axis" value="{axis}"/>\n')
    text = text.replace('value="16"', f'value="{width}"').replace('value="12"', f'value="{height}"')
    assert load_xml_scene(write(tmp_path, text)).camera.fov_axis == expected


def test_fov_axis_y_renders_as_mitsuba_converts_it(tmp_path, mitsuba_variant):
    """The harness's fov along y gives the horizontal angle that Mitsuba's sensor computes from it."""
    import mitsuba as mi

    from harness.rays import image_plane_half_extent

    text = scene_xml(camera='        <float name="fov" value="70"/>\n        <string name="fov_axis" value="y"/>\n')
    path = write(tmp_path, text)
    half_w, _ = image_plane_half_extent(load_xml_scene(path).camera)
    sensor = mi.load_file(str(path)).sensors()[0]
    x_fov = mi.traverse(sensor)["x_fov"]
    assert math.isclose(2 * math.degrees(math.atan(half_w / 0.01)), float(x_fov[0] if hasattr(x_fov, "__len__")
                                                                            else x_fov), rel_tol=1e-6)


def test_an_orthographic_scale_is_the_view_width(tmp_path):
    camera_block = SENSOR.format(sensor="orthographic", camera="", rfilter='            <rfilter type="box"/>\n')
    camera_block = camera_block.replace("<lookat", '<scale x="2.5" y="2.5"/>\n            <lookat')
    text = scene_xml().replace(SENSOR.format(sensor="perspective", camera='        <float name="fov" value="45"/>\n',
                                             rfilter='            <rfilter type="box"/>\n'), camera_block)
    camera = load_xml_scene(write(tmp_path, text)).camera
    assert camera.type == "orthographic" and camera.view_width == 5.0 and camera.up == (0.0, 1.0, 0.0)


def test_a_camera_matrix_is_read_as_mitsubas_lookat(tmp_path):
    """Without an authored lookat the camera is the matrix's: eye its translation, the view its third column."""
    text = scene_xml().replace('<lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/>',
                               '<rotate y="1" angle="180"/><translate z="5"/>')
    camera = load_xml_scene(write(tmp_path, text)).camera
    assert np.allclose(camera.eye, (0, 0, 5)) and np.allclose(camera.look_at, (0, 0, 4), atol=1e-15)
    assert np.allclose(camera.up, (0, 1, 0))


@pytest.mark.parametrize("integrator,sampler,render", [
    ('<integrator type="direct"/>', '<sampler type="independent"><integer name="sample_count" value="$spp"/>'
                                    "</sampler>", {"antialias": True, "reference_spp": 16}),
    ('<integrator type="path"><integer name="max_depth" value="2"/></integrator>', "", {"antialias": True,
                                                                                      "reference_spp": 4}),
])
def test_sampling_over_the_pixel_area_is_antialiasing_at_the_files_spp(tmp_path, integrator, sampler, render):
    text = scene_xml(integrator=integrator).replace(
        '<sampler type="stratified">\n            <integer name="sample_count" value="1"/>\n'
        '            <boolean name="jitter" value="false"/>\n        </sampler>', sampler)
    text = text.replace('<scene version="3.0.0">', '<scene version="3.0.0">\n    <default name="spp" value="16"/>')
    scene = load_xml_scene(write(tmp_path, text))
    assert (scene.render.antialias, scene.render.reference_spp) == (render["antialias"], render["reference_spp"])


def test_defines_override_defaults(tmp_path):
    text = scene_xml().replace('<scene version="3.0.0">', '<scene version="3.0.0">\n    <default name="r" value="1"/>')
    text = text.replace('<float name="radius" value="1"/>', '<float name="radius" value="$r"/>')
    path = write(tmp_path, text)
    assert load_xml_scene(path).spheres[0].radius == 1.0
    scene = load_xml_scene(path, {"r": "0.25"})
    assert scene.spheres[0].radius == 0.25 and "-D r=0.25" in scene.description
    with pytest.raises(InputError, match=r"-D: the file uses no such parameter \(\$nope=1\)"):
        load_xml_scene(path, {"nope": "1"})


def test_mirror_glass_and_flat_colours(tmp_path):
    shapes = """    <shape type="sphere">
        <bsdf type="conductor" id="chrome"><rgb name="specular_reflectance" value="0.9, 0.8, 0.7"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="3" y="0" z="-2"/>
        <bsdf type="dielectric"><float name="int_ior" value="1.33"/><float name="ext_ior" value="1"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-3" y="0" z="-2"/>
        <bsdf type="dielectric"><string name="int_ior" value="water"/></bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0" y="3" z="-2"/>
        <bsdf type="diffuse"><rgb name="reflectance" value="0"/></bsdf>
        <emitter type="area" id="lamp"><rgb name="radiance" value="2, 1, 0.5"/></emitter>
    </shape>
"""
    emitter = '    <emitter type="constant"><spectrum name="radiance" value="0.2"/></emitter>\n'
    text = scene_xml(integrator='<integrator type="path"><integer name="max_depth" value="5"/></integrator>',
                     bsdf="", shapes=shapes, emitters=emitter)
    scene = load_xml_scene(write(tmp_path, text))
    materials = [scene.material_of(k) for k in range(4)]
    assert materials[0] == Material("chrome", "mirror", (0.9, 0.8, 0.7))
    assert materials[1].ior == 1.33  # ext_ior 1: the index as written
    assert materials[2].ior == float(np.float32(np.float32(1.333) / np.float32(1.000277)))  # water in air
    assert materials[3] == Material("lamp", "flat", (2.0, 1.0, 0.5))
    assert scene.render.max_depth == 5 and scene.lights[0].radiance == (0.2, 0.2, 0.2)


def test_plain_diffuse_is_written_one_sided(tmp_path):
    bsdf = '    <bsdf type="diffuse" id="white"><rgb name="reflectance" value="0.8"/></bsdf>\n'
    path = write(tmp_path, scene_xml(bsdf=bsdf))
    if ONE_SIDED:
        scene, text = import_xml(path, tmp_path / "out")
        assert scene.materials["white"].two_sided is False
    else:
        with pytest.raises(SourceError, match="two_sided"):
            import_xml(path, tmp_path / "out")
        from harness.reference.xml_import import convert
        from harness.reference.xml_source import read_source

        text = __import__("harness.scene_toml", fromlist=["scene_toml"]).scene_toml(
            convert(read_source(path), path, {}).data)
    assert tomllib.loads(text)["material"]["white"] == {"type": "diffuse", "albedo": [0.8] * 3, "two_sided": False}


def test_the_written_scene_toml_is_the_same_scene(tmp_path):
    path = write(tmp_path, scene_xml())
    scene, text = import_xml(path, tmp_path / "imported")
    again = parse_scene(tomllib.loads(text), tmp_path / "imported" / "scene.toml")
    assert again.content_hash == scene.content_hash == load_xml_scene(path).content_hash
    assert again.name == "imported"


# --- refusals ----------------------------------------------------------------------------------------------

NON_UNIFORM = """    <shape type="sphere">
        <transform name="to_world">
            <scale x="1" y="2" z="1"/>
        </transform>
        <ref id="white"/>
    </shape>
"""
SHEAR = NON_UNIFORM.replace('<scale x="1" y="2" z="1"/>', '<matrix value="1 0.5 0 0  0 1 0 0  0 0 1 0  0 0 0 1"/>')
TEXTURED = BSDF.replace('<rgb name="reflectance" value="0.8"/>',
                        '<texture name="reflectance" type="checkerboard"/>')
MESH = '    <shape type="obj">\n        <string name="filename" value="bunny.obj"/>\n    </shape>\n'
SAMPLED = BSDF.replace('<rgb name="reflectance" value="0.8"/>',
                       '<spectrum name="reflectance" value="400:0.5, 700:0.5"/>')
BRIGHT = BSDF.replace('value="0.8"', 'value="1.5, 0.5, 0.5"')
GOLD = '    <bsdf type="conductor" id="white"><string name="material" value="Au"/></bsdf>\n'
MIRROR = '    <bsdf type="conductor" id="white"/>\n'
UNKNOWN_PARAM = SPHERE.replace('<float name="radius" value="1"/>',
                               '<float name="radius" value="1"/>\n        <float name="roundness" value="2"/>')

REFUSALS = {
    # name: (scene_xml arguments, the line's marker, the element named, the reason's words)
    "non-uniform scale": (dict(shapes=NON_UNIFORM), ('<shape type="sphere">', '<transform name="to_world">'), '<shape type="sphere"> to_world',
                          "non-uniform scale"),
    "shear": (dict(shapes=SHEAR), ('<shape type="sphere">', '<transform name="to_world">'), '<shape type="sphere"> to_world', "shear"),
    "textured reflectance": (dict(bsdf=TEXTURED), "<texture", '<texture type="checkerboard">', "textured"),
    "mesh": (dict(shapes=MESH), '<shape type="obj">', '<shape type="obj">', "only spheres are imported"),
    "unsupported BSDF": (dict(bsdf='    <bsdf type="roughplastic" id="white"/>\n'), "roughplastic",
                         '<bsdf type="roughplastic" id="white">', "no harness counterpart"),
    "unsupported emitter": (dict(emitters='    <emitter type="spot"/>\n'), "spot", '<emitter type="spot">',
                            "no harness counterpart"),
    "unsupported integrator": (dict(integrator='<integrator type="volpath"/>'), "volpath",
                               '<integrator type="volpath">', "no harness counterpart"),
    "unsupported sensor": (dict(sensor="thinlens"), "thinlens", '<sensor type="thinlens">', "no harness counterpart"),
    "unsupported parameter": (dict(shapes=UNKNOWN_PARAM), "roundness", '<shape type="sphere"> roundness',
                              "unsupported parameter"),
    "sampled spectrum": (dict(bsdf=SAMPLED), "<spectrum", '<bsdf type="diffuse"> reflectance', "sampled spectrum"),
    "diagonal fov": (dict(camera='        <float name="fov" value="45"/>\n'
                                 '        <string name="fov_axis" value="diagonal"/>\n'), "fov_axis",
                     '<sensor type="perspective"> fov_axis', "diagonal"),
    "Gaussian filter": (dict(rfilter='            <rfilter type="gaussian"/>\n'), "gaussian",
                        '<rfilter type="gaussian">', "box-filtered"),
    "default filter": (dict(rfilter=""), '<film type="hdrfilm">', '<film type="hdrfilm">', "Gaussian"),
    "interreflection": (dict(integrator='<integrator type="path"/>'), '<integrator type="path"/>',
                        '<integrator type="path">', "interreflection"),
    "unbounded mirror depth": (dict(integrator='<integrator type="path"/>', bsdf=MIRROR, emitters=""),
                               '<integrator type="path"/>', '<integrator type="path">', "unbounded max_depth"),
    "reflectance above 1": (dict(bsdf=BRIGHT), "<rgb", '<bsdf type="diffuse"> reflectance', "must be <= 1"),
    "measured conductor": (dict(bsdf=GOLD), "Au", '<bsdf type="conductor" id="white"> material', "Fresnel"),
    "no sensor": (dict(sensor="perspective"), "<scene", "<scene>", "no <sensor>"),
    "emitting sphere on a grey BSDF": (dict(shapes=SPHERE.replace('<ref id="white"/>', '<ref id="white"/>\n'
                                                          '        <emitter type="area"/>'), emitters=""),
                                       '<bsdf type="twosided" id="white">', '<bsdf type="twosided" id="white">',
                                       "black BSDF"),
    "undefined parameter": (dict(shapes=SPHERE.replace('value="1"', 'value="$r"')), "$r", "<float>",
                            "undefined parameter"),
    "far clip": (dict(camera='        <float name="fov" value="45"/>\n        <float name="far_clip" value="5.5"/>\n'),
                 "far_clip", '<sensor type="perspective"> far_clip', "far_clip"),
}


def _refused_text(name: str) -> str:
    kwargs, *_ = REFUSALS[name]
    text = scene_xml(**kwargs)
    if name == "no sensor":
        start = text.index("    <sensor")
        text = text[:start] + text[text.index("</sensor>") + len("</sensor>\n"):]
    return text


@pytest.mark.parametrize("name", list(REFUSALS))
def test_what_cannot_be_represented_is_refused_in_one_line(tmp_path, capsys, name):
    """``harness import``: exit 2, one line ``FILE:LINE: <element>: reason``, and no DIR written."""
    _, marker, element, words = REFUSALS[name]
    text = _refused_text(name)
    path = write(tmp_path, text)
    out_dir = tmp_path / "out"
    assert main(["import", str(path), "-o", str(out_dir)]) == 2, name
    err = capsys.readouterr().err
    expected = f"error: {path}:{line_of(text, marker)}: {element}: "
    assert err.startswith(expected), (name, err, expected)
    assert words in err and err.count("\n") == 1, (name, err)
    assert not out_dir.exists(), name


def test_a_refusal_leaves_an_existing_scene_toml_alone(tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "scene.toml").write_text("# the old scene\n")
    path = write(tmp_path, scene_xml(shapes=NON_UNIFORM))
    assert main(["import", str(path), "-o", str(out_dir)]) == 2
    assert (out_dir / "scene.toml").read_text() == "# the old scene\n"
    assert sorted(p.name for p in out_dir.iterdir()) == ["scene.toml"]


def test_harness_import_writes_the_scene_folder(tmp_path, capsys):
    path = write(tmp_path, scene_xml().replace('value="45"', 'value="$fov"'))
    out_dir = tmp_path / "scenes" / "imported"
    assert main(["import", str(path), "-o", str(out_dir), "-D", "fov=30"]) == 0
    out = capsys.readouterr().out
    assert f"imported: wrote {out_dir / 'scene.toml'}" in out and "harness reference imported --scenes" in out
    from harness.scene_file import load_scene

    scene = load_scene(out_dir / "scene.toml")
    assert scene.camera.fov == 30.0 and scene.name == "imported"
    assert main(["import", str(path), "-o", str(tmp_path / "bad"), "-D", "fov"]) == 2
    assert "-D: expected NAME=VALUE" in capsys.readouterr().err


def test_mitsubas_defaults_are_what_the_import_assumes(mitsuba_variant):
    """:data:`harness.reference.xml_plugins.DEFAULTS` against the plugins Mitsuba instantiates without them."""
    import mitsuba as mi

    d = xml_plugins.DEFAULTS

    def value(plugin: dict, key: str):
        v = np.array(mi.traverse(mi.load_dict(plugin))[key], dtype=np.float64).ravel()
        return [float(x) for x in np.broadcast_to(v, (3,))] if key != "eta" else [float(v[0])]

    assert value({"type": "diffuse"}, "reflectance.value") == [d["diffuse.reflectance"]] * 3
    assert value({"type": "conductor"}, "specular_reflectance.value") == [d["conductor.specular_reflectance"]] * 3
    assert value({"type": "point"}, "intensity.value") == [d["point.intensity"]] * 3
    assert value({"type": "directional"}, "irradiance.value") == [d["directional.irradiance"]] * 3
    assert value({"type": "constant"}, "radiance.value") == [d["constant.radiance"]] * 3
    assert value({"type": "dielectric"}, "eta") == [float(np.float32(1.5046) / np.float32(1.000277))]
    sensor = mi.load_dict({"type": "perspective", "fov": 45})
    assert math.isclose(sensor.near_clip(), d["sensor.near_clip"], rel_tol=1e-7)
    assert sensor.far_clip() == d["sensor.far_clip"]
    assert tuple(sensor.film().size()) == (d["hdrfilm.width"], d["hdrfilm.height"])
    assert sensor.sampler().sample_count() == d["sampler.sample_count"]
    assert mi.load_dict({"type": "box"}).radius() == d["box.radius"]
    sphere = mi.load_dict({"type": "sphere"})
    assert list(sphere.bbox().center()) == list(d["sphere.center"])
    assert list(sphere.bbox().extents()) == [2 * d["sphere.radius"]] * 3


def test_an_included_file_is_read_and_its_refusals_name_it(tmp_path):
    """``<include>`` (Mitsuba's parser follows it): the included BSDF is used, and a refusal there names the
    included file and its line."""
    parts = tmp_path / "parts"
    parts.mkdir()
    (parts / "materials.xml").write_text('<scene version="3.0.0">\n' + BSDF + "</scene>\n")
    text = scene_xml(bsdf='    <include filename="parts/materials.xml"/>\n')
    path = write(tmp_path, text)
    assert load_xml_scene(path).materials["white"].color == (0.8, 0.8, 0.8)
    (parts / "materials.xml").write_text('<scene version="3.0.0">\n' + BRIGHT + "</scene>\n")
    with pytest.raises(SourceError) as refused:
        load_xml_scene(path)
    assert str(refused.value).startswith(f"{parts / 'materials.xml'}:4: <bsdf type=\"diffuse\"> reflectance: "
                                         "must be <= 1"), str(refused.value)


def test_a_file_name_that_cannot_name_a_scene_is_refused(tmp_path):
    path = write(tmp_path, scene_xml(), "my scene.xml")
    with pytest.raises(InputError, match=r"my scene\.xml: \(scene name\): the file's name "
                       r"\(without \.xml\) 'my scene' must be"):
        load_xml_scene(path)
