"""Mitsuba XML scenes end to end (issue 16, points 4 and 5): every shipped scene comes back from its export
as the same scene, and Mitsuba files written as Mitsuba's documentation and tutorials write them
(``tests/data/mitsuba_xml``) import, get their references and pass ``harness run``, by folder and by path,
with the reference beside the XML and stale when the XML changes."""

from __future__ import annotations

import dataclasses
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.reference.xml_import import load_xml_scene
from harness.scene import Material
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, scene_paths

DATA = Path(__file__).resolve().parent / "data" / "mitsuba_xml"
ONE_SIDED = "two_sided" in Material.__dataclass_fields__
ONE_SIDED_FILES = {"one_sided.xml"}
"""Files whose plain diffuse needs the harness's one-sided diffuse (another change of issue 16)."""
SHIPPED = [p.parent.name for p in scene_paths(DEFAULT_SCENES_DIR)]


def _files() -> list[Path]:
    return [p for p in sorted(DATA.glob("*.xml")) if ONE_SIDED or p.name not in ONE_SIDED_FILES]


def _pixel_centres(xml_text: str) -> bool:
    """Whether the exported sensor samples pixel centres in Mitsuba's terms: a stratified or multijitter
    sampler of one sample without jitter (read from the XML here, not by the import under test)."""
    sampler = ET.fromstring(xml_text).find("sensor/sampler")
    values = {e.get("name"): e.get("value") for e in sampler}
    return (sampler.get("type") in ("stratified", "multijitter") and values.get("sample_count") == "1"
            and values.get("jitter") == "false")


def _canonical(scene, sampling: bool) -> tuple:
    """What the content hash holds, material names aside (and the sampling where ``sampling`` is False)."""
    render = {"max_depth": scene.render.max_depth}
    if sampling:
        render.update(reference_spp=scene.render.reference_spp, antialias=scene.render.antialias)
    materials = [{k: v for k, v in dataclasses.asdict(scene.material_of(i)).items() if k != "name"}
                 for i in range(len(scene.spheres))]
    return (dataclasses.asdict(scene.camera), [(s.center, s.radius) for s in scene.spheres], materials,
            [dataclasses.asdict(light) for light in scene.lights], render)


@pytest.mark.parametrize("name", SHIPPED)
def test_import_of_the_export_is_the_same_scene(tmp_path, capsys, name):
    """``harness export NAME -o X.xml`` then the import: the same content hash (camera, spheres, materials by
    name, lights, depth and sampling), and what the sampler says read from the XML by hand."""
    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    path = tmp_path / f"{name}.xml"
    assert main(["export", name, "-o", str(path)]) == 0, capsys.readouterr().err
    text = path.read_text()
    assert _pixel_centres(text) != scene.render.antialias, name
    named = [bsdf.get("id") for bsdf in ET.fromstring(text).findall("bsdf")]
    assert sorted(named) == sorted({s.material for s in scene.spheres}), name
    imported = load_xml_scene(path)
    assert _canonical(imported, True) == _canonical(scene, True), name
    assert imported.content_hash == scene.content_hash, (name, imported, scene)


@pytest.fixture
def xml_folder(tmp_path, monkeypatch) -> Path:
    """The tutorial-style files in a folder of their own; off CI, since their references are written here."""
    monkeypatch.delenv("CI", raising=False)  # `harness reference` writes only off CI
    folder = tmp_path / "xml_scenes"
    folder.mkdir()
    for path in _files():
        shutil.copyfile(path, folder / path.name)
    return folder


def test_the_mitsuba_files_import_render_their_references_and_pass(xml_folder, tmp_path, capsys):
    assert main(["reference", "--scenes", str(xml_folder)]) == 0, capsys.readouterr()
    out = capsys.readouterr().out
    for path in sorted(xml_folder.glob("*.xml")):
        assert (xml_folder / f"{path.stem}.reference.exr").is_file(), out
    assert main(["run", "--scenes", str(xml_folder), "--no-stiff", "--reports", str(tmp_path / "reports")]) == 0, \
        capsys.readouterr()
    out = capsys.readouterr().out
    assert f"=== {len(_files())} passed" in out, out
    # The same scene through `harness import`: the same content, so the same reference serves both.
    for path in sorted(xml_folder.glob("*.xml")):
        assert main(["import", str(path), "-o", str(tmp_path / "imported" / path.stem)]) == 0
        assert load_scene(tmp_path / "imported" / path.stem / "scene.toml").content_hash == \
            load_xml_scene(path).content_hash


def test_run_on_an_xml_path_and_its_reference_going_stale(xml_folder, tmp_path, capsys):
    path = xml_folder / "diffuse_trio.xml"
    reports = str(tmp_path / "reports")
    assert main(["run", str(path), "--reports", reports]) == 2  # no reference yet
    assert f"no stored reference; run `harness reference --update {path}`" in capsys.readouterr().out
    assert main(["reference", str(path)]) == 0
    assert main(["run", str(path), "--reports", reports]) == 0
    assert f"1 scene from {xml_folder}" in capsys.readouterr().out
    path.write_text(path.read_text().replace('value="0.8, 0.2, 0.15"', 'value="0.8, 0.25, 0.15"'))
    assert main(["run", str(path), "--reports", reports]) == 3
    assert f"stale: the scene changed since the reference was rendered; run `harness reference --update {path}`" \
        in capsys.readouterr().out
    path.write_text(path.read_text().replace("<!-- Three", "<!-- Edited: three"))  # a comment: not the scene
    assert main(["reference", "--update", str(path)]) == 0
    assert main(["run", str(path), "--reports", reports]) == 0


def test_the_files_mean_what_mitsuba_says(xml_folder):
    trio = load_xml_scene(xml_folder / "diffuse_trio.xml")
    assert trio.camera.fov_axis == "y"  # smaller, on a 64 x 48 film
    assert [m.name for m in trio.materials.values()] == ["ground", "red", "diffuse_1"]
    assert trio.materials["ground"].color == (0.6, 0.6, 0.6)  # a uniform spectrum
    assert trio.spheres[2].center == (1.1, 0.5, 0.8) and trio.spheres[2].radius == 0.5
    glass = load_xml_scene(xml_folder / "glass_ball.xml")
    assert glass.material_of(0).ior == float(np.float32(1.5046) / np.float32(1.000277))  # bk7 in air
    assert glass.render.max_depth == 6 and not glass.render.antialias
    mirror = load_xml_scene(xml_folder / "mirror_and_lights.xml", {"max_depth": "5"})
    assert mirror.render.max_depth == 5 and mirror.material_of(1) == Material("red", "flat", (0.9, 0.15, 0.1))
    pair = load_xml_scene(xml_folder / "antialiased_pair.xml")
    assert pair.render.antialias and pair.render.reference_spp == 256  # independent, $spp: the pixel's area
    assert load_xml_scene(xml_folder / "antialiased_pair.xml", {"spp": "64"}).render.reference_spp == 64
    assert pair.lights[0].irradiance == (3.0, 3.0, 3.0)
    ortho = load_xml_scene(xml_folder / "orthographic_sun.xml")
    assert ortho.camera.view_width == 6.0 and ortho.spheres[1].center == (-1.5, 0.8, 0.0)
    assert ortho.spheres[1].radius == 0.8


@pytest.mark.skipif(not ONE_SIDED, reason="harness.scene.Material has no two_sided yet")
def test_plain_diffuse_is_one_sided(xml_folder):
    scene = load_xml_scene(xml_folder / "one_sided.xml")
    assert scene.materials["diffuse_1"].two_sided is False and scene.materials["diffuse_2"].two_sided is True
    assert scene.materials["default"] == Material("default", "diffuse", (0.5, 0.5, 0.5), two_sided=False)


def test_scenes_lists_xml_files_and_refuses_a_name_given_twice(xml_folder, capsys):
    assert main(["scenes", "--scenes", str(xml_folder)]) == 0
    out = capsys.readouterr().out
    assert "glass_ball" in out and "Mitsuba: path max_depth=6" in out
    (xml_folder / "glass_ball").mkdir()
    shutil.copyfile(DEFAULT_SCENES_DIR / "glass_ball" / "scene.toml", xml_folder / "glass_ball" / "scene.toml")
    assert main(["scenes", "--scenes", str(xml_folder)]) == 2
    assert "the scene name 'glass_ball' is also" in capsys.readouterr().err


def test_a_command_without_xml_support_says_so(xml_folder):
    from harness.errors import InputError
    from harness.scene_folder import load_scenes

    with pytest.raises(InputError, match="`harness import` makes one"):
        load_scenes([xml_folder / "glass_ball.xml"])


def _named_export(scene) -> str:
    """The shipped export (:func:`harness.reference.scene_spec.to_xml`) with what the content hash needs and
    it does not yet write: each material's BSDF once at the top with the material's name as its ``id``,
    referenced by its spheres, and an area sampler (``independent``, ``reference_spp``) for an antialiased
    scene. What ``test_import_of_the_export_is_the_same_scene`` asks of the export, here done to its output."""
    from harness.reference.scene_spec import scene_spec, to_xml

    root = ET.fromstring(to_xml(scene_spec(scene)))
    defined = set()
    for k, shape in enumerate(root.findall("shape")):
        name = scene.spheres[k].material
        bsdf = shape.find("bsdf")
        shape.remove(bsdf)
        if name not in defined:
            bsdf.set("id", name)
            root.insert(list(root).index(shape), bsdf)
            defined.add(name)
        shape.insert(0, ET.Element("ref", id=name))
    if scene.render.antialias:
        sampler = root.find("sensor/sampler")
        sampler.attrib["type"] = "independent"
        for child in list(sampler):
            sampler.remove(child)
        ET.SubElement(sampler, "integer", name="sample_count", value=str(scene.render.reference_spp))
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("name", SHIPPED)
def test_an_export_that_names_its_materials_comes_back_exactly(tmp_path, name):
    """The import is the export's inverse: given the names and the sampling, the very same content hash."""
    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    path = tmp_path / f"{name}.xml"
    path.write_text(_named_export(scene))
    imported = load_xml_scene(path)
    assert imported.content_hash == scene.content_hash, (name, imported, scene)


def test_shards_of_an_xml_folder_merge(xml_folder, tmp_path, capsys):
    """``--shard`` over a folder of XML files, merged: each shard's scene files are found again in the folder
    (``NAME.xml``, not ``NAME/scene.toml``), so nothing is stale; XML files named by path are refused."""
    assert main(["reference", "--scenes", str(xml_folder)]) == 0
    runs = []
    for k in (1, 2):
        reports = tmp_path / f"shard{k}"
        assert main(["run", "--scenes", str(xml_folder), "--no-stiff", "--shard", f"{k}/2",
                     "--reports", str(reports)]) == 0, capsys.readouterr()
        runs.append(str((reports / "latest").resolve()))
    assert main(["merge", *runs, "--reports", str(tmp_path / "merged")]) == 0, capsys.readouterr()
    assert main(["run", str(xml_folder / "glass_ball.xml"), "--shard", "1/2"]) == 2
    assert "--shard: give XML scenes through --scenes DIR" in capsys.readouterr().err
