"""The Mitsuba side: the stored references are what Mitsuba renders now, and the
exported XML is the same scene as the dict."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from harness.cli import main
from harness.plan import plan_scene
from harness.reference.export import export_spec
from harness.reference.mitsuba_env import load_mitsuba
from harness.reference.render import SEED, SPP, render_reference
from harness.reference.scene_spec import material_ids, scene_spec, sphere_index_of, to_mitsuba_dict, to_xml
from harness.reference.workflow import diff_references
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import load_reference
from tests.conftest import SHIPPED_SCENES

# `make test` re-renders a sample; `make test-all` every shipped scene.
SAMPLE = {"far_sphere", "diffuse_shadows_ground", "glass_ball"}
SCENE_PARAMS = [pytest.param(n, marks=() if n in SAMPLE else pytest.mark.slow) for n in SHIPPED_SCENES]


@pytest.mark.parametrize("name", SCENE_PARAMS)
def test_stored_reference_is_reproduced(name, mitsuba_variant):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    stored, provenance = load_reference(scene)
    if provenance["variant"] != mitsuba_variant:
        pytest.skip(f"{name}: stored with {provenance['variant']}, this machine runs {mitsuba_variant}")
    fresh, fresh_provenance = render_reference(scene, mitsuba_variant)
    # Same variant, same seed: bit-identical hits (as float32, the stored precision), and the radiance that
    # `harness reference --check` accepts (Mitsuba's LLVM kernels are compiled for the host CPU, and differ in
    # the last bits between AVX2 and AVX-512 machines: harness.reference.workflow.RADIANCE_ATOL and RADIANCE_RTOL).
    np.testing.assert_array_equal(fresh.hits.index, stored.hits.index, err_msg=name)
    np.testing.assert_array_equal(fresh.hits.t_param.astype(np.float32), stored.hits.t_param.astype(np.float32),
                                  err_msg=name)
    diff = diff_references(stored, provenance, fresh, fresh_provenance)
    assert not diff.changed, f"{name}: {'; '.join(diff.lines)}"


@pytest.mark.parametrize("name", ["far_sphere", "diffuse_shadows_ground", "single_flat_sphere", "orthographic_view",
                                  "mirror_ball", "directional_sun", "glass_ball", "one_sided_diffuse"])
def test_exported_xml_renders_like_the_dict(name, tmp_path, mitsuba_variant, capsys):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    xml_path = tmp_path / f"{name}.xml"
    assert main(["export", name, "-o", str(xml_path)]) == 0
    assert xml_path.read_text() == to_xml(export_spec(scene), material_ids(scene))
    mi = load_mitsuba(mitsuba_variant)
    from_dict = mi.load_dict(to_mitsuba_dict(export_spec(scene), mi))
    from_xml = mi.load_file(str(xml_path))
    a = np.array(mi.render(from_dict, spp=SPP, seed=SEED))
    b = np.array(mi.render(from_xml, spp=SPP, seed=SEED))
    # Same scene, same samples: only float rounding of the look-at transform
    # (the XML parser and ScalarTransform4f round it differently) may differ;
    # a different scene or light choice would differ by a whole light's share.
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert [s.id() for s in from_xml.shapes()] == [s.id() for s in from_dict.shapes()]
    stored = load_reference(scene)[0]
    exact = not plan_scene(scene).has("monte_carlo") and len(scene.lights_of("point") + scene.lights_of(
        "directional")) <= 1  # one sample at each pixel centre is exact then
    if stored.radiance is not None and exact:  # the XML's transform rounds as above
        np.testing.assert_allclose(b, stored.radiance, atol=1e-5)


def test_one_sided_diffuse_exports_plain_diffuse():
    """Mitsuba's diffuse is one-sided: a two-sided material is wrapped in ``twosided``, a one-sided one not."""
    scene = load_scene(DEFAULT_SCENES_DIR / "one_sided_diffuse" / SCENE_FILE)
    shapes = ET.fromstring(to_xml(scene_spec(scene))).iter("shape")
    seen = {}
    for shape in shapes:
        material = scene.material_of(sphere_index_of(shape.get("id")))
        bsdf = shape.find("bsdf")
        inner = bsdf.find("bsdf") if material.two_sided else bsdf
        seen[material.two_sided] = (bsdf.get("type"), inner.get("type"))
    assert seen == {True: ("twosided", "diffuse"), False: ("diffuse", "diffuse")}


def test_export_to_stdout(capsys):
    assert main(["export", "single_flat_sphere"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("<scene") and 'type="area"' in out and 'type="box"' in out
