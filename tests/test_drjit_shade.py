"""The shader on Dr.Jit: the numpy shader's radiance on every deterministic
shipped scene, the same gate on the sampled ones, one kernel per call, and
only the steps a scene needs in it."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from harness.custom import drjit_shade
from harness.custom.drjit_backend import DRJIT_INTERSECTORS, unavailable_reason
from harness.custom.intersect import INTERSECTORS
from harness.custom.render import CustomRenderer, render_custom, shader_for
from harness.custom.shade import shade as numpy_shade
from harness.plan import plan_scene
from harness.rays import primary_rays
from harness.records import Hits
from harness.report.console import scene_lines
from harness.results import PASS, scene_record
from harness.run import run_scene
from harness.scene_file import load_scene, parse_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from tests.conftest import SHIPPED_SCENES
from tests.test_drjit_backend import _at_offset

pytestmark = pytest.mark.skipif(unavailable_reason("llvm") is not None,
                                reason=f"Dr.Jit LLVM backend: {unavailable_reason('llvm')}")

ULP_1 = float(np.finfo(np.float64).eps)
AGREEMENT_ATOL = 8 * ULP_1
"""Radiance here is at most about 1: measured, the two shaders differ by at most
5.6e-16 (2.5 ulps of 1) on the shipped scenes, where sums associate differently."""


def _shipped(name: str):
    return load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)


PLANS = {name: plan_scene(_shipped(name)) for name in SHIPPED_SCENES}


def _deterministic_shaded() -> list[str]:
    return [name for name, plan in PLANS.items() if plan.has("shading") and not plan.has("monte_carlo")]


def _sampled() -> list[str]:
    return [name for name, plan in PLANS.items() if plan.has("monte_carlo")]


def test_the_drjit_intersectors_take_the_drjit_shader():
    assert shader_for(DRJIT_INTERSECTORS["rtg-f32-drjit"]) is not numpy_shade
    assert shader_for(INTERSECTORS["rtg-f32"]) is numpy_shade


@pytest.mark.parametrize("precision", ["f32", "f64"])
@pytest.mark.parametrize("name", _deterministic_shaded())
def test_same_radiance_as_the_numpy_shader(name, precision):
    scene = _shipped(name)
    numpy_render = render_custom(scene, INTERSECTORS[f"rtg-{precision}"])
    drjit_render = render_custom(scene, DRJIT_INTERSECTORS[f"rtg-{precision}-drjit"])
    np.testing.assert_array_equal(drjit_render.hits.index, numpy_render.hits.index, err_msg=name)
    difference = np.abs(drjit_render.radiance - numpy_render.radiance)
    assert difference.max() <= AGREEMENT_ATOL, (
        f"scene {name}, rtg-{precision}: {int((difference > AGREEMENT_ATOL).sum())} channels differ, "
        f"at most by {difference.max():.3g}")


@pytest.mark.parametrize("name", ["diffuse_shadows_ground", "mirror_ball"])
def test_blocks_of_any_size_shade_the_same_bits(name):
    scene = _shipped(name)
    intersector = DRJIT_INTERSECTORS["rtg-f32-drjit"]
    whole = CustomRenderer(intersector).render(scene)  # one block: the shipped scenes are small
    for block in (613, 4096):
        render = CustomRenderer(intersector, rays_per_block=block).render(scene)
        where = f"scene {name}, {block} rays per block"
        np.testing.assert_array_equal(render.hits.t_param, whole.hits.t_param, err_msg=where)
        np.testing.assert_array_equal(render.hits.index, whole.hits.index, err_msg=where)
        np.testing.assert_array_equal(render.radiance, whole.radiance, err_msg=where)


@pytest.mark.parametrize("name", _sampled())
def test_sampled_scenes_pass_the_same_gate(name, tmp_path):
    scene = _shipped(name)
    result = run_scene(scene, DRJIT_INTERSECTORS["rtg-f32-drjit"], tmp_path / name)
    assert result.status == PASS, _lines(result)


@pytest.fixture
def kernels():
    """Kernels launched inside the block, with their operation counts."""
    import drjit as dr

    dr.kernel_history()  # clears it
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    launched = []
    yield lambda: launched.extend(k for k in dr.kernel_history() if "operation_count" in k) or launched
    dr.set_flag(dr.JitFlag.KernelHistory, False)


def _variant(mutate, name="mirror_ball"):
    data = tomllib.loads((DEFAULT_SCENES_DIR / name / SCENE_FILE).read_text())
    mutate(data)
    return parse_scene(data, DEFAULT_SCENES_DIR / name / SCENE_FILE)


def _shading_operations(scene, kernels) -> int:
    """Operations in the kernel of one shading call on the camera rays (rays and hits given)."""
    intersector = DRJIT_INTERSECTORS["rtg-f32-drjit"]
    rays = primary_rays(scene.camera)
    hits = Hits(*intersector(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max))
    launched_before = len(kernels())
    drjit_shade.shade(scene, rays, hits, None, intersector, np.random.default_rng(0))
    launched = kernels()[launched_before:]
    assert len(launched) == 1, f"scene {scene.name}: one shading call launched {len(launched)} kernels"
    return launched[0]["operation_count"]


def test_one_kernel_per_call_holding_only_the_needed_steps(kernels):
    shipped = _shading_operations(_variant(lambda d: None), kernels)  # mirror_ball: max_depth 3
    fewer = {
        "max_depth 1: camera rays only, no path loop": _variant(lambda d: d["render"].update(max_depth=1)),
        "no sky: no environment term": _variant(lambda d: d.update(light=[])),
        "no mirror: no secondary rays": _variant(lambda d: d["material"].update(
            mirror={"type": "flat", "color": [0.5, 0.5, 0.5]})),
    }
    for label, scene in fewer.items():
        count = _shading_operations(scene, kernels)
        assert count < shipped, f"mirror_ball, {label}: {count} operations, not fewer than {shipped}"
    deeper = _shading_operations(_variant(lambda d: d["render"].update(max_depth=8)), kernels)
    assert deeper == shipped, "the path loop holds one segment whatever max_depth is"


def test_the_back_side_test_is_traced_only_with_a_one_sided_material(kernels):
    shipped = _shading_operations(_shipped("one_sided_diffuse"), kernels)
    two_sided = _variant(lambda d: [m.pop("two_sided", None) for m in d["material"].values()], "one_sided_diffuse")
    assert _shading_operations(two_sided, kernels) < shipped, "one_sided_diffuse made two-sided: fewer operations"


def test_lights_add_shadow_rays_and_only_sampled_lights_need_random_numbers(kernels):
    one = _variant(lambda d: None, "directional_sun")
    two = _variant(lambda d: d["light"].append({"type": "point", "position": [0.0, 5.0, 0.0],
                                                "intensity": [1.0, 1.0, 1.0]}), "directional_sun")
    assert _shading_operations(one, kernels) < _shading_operations(two, kernels)
    rays = primary_rays(one.camera)
    hits = Hits(np.full(len(rays), np.inf, np.float32), np.full(len(rays), -1, np.int32))
    drjit_shade.shade(one, rays, hits, None, DRJIT_INTERSECTORS["rtg-f32-drjit"])  # no rng: nothing sampled
    with pytest.raises(ValueError, match="needs sampling"):
        drjit_shade.shade(_shipped("environment_lit"), rays, hits, None, DRJIT_INTERSECTORS["rtg-f32-drjit"])


def _lines(result) -> str:
    """What the console says of ``result`` (an assertion's message)."""
    return "\n".join(scene_lines(scene_record(result)))


# --- the sphere loop: unrolled or symbolic, the same radiance and, looped, one kernel for any count ----

def _shade_both_ways(scene, name: str):
    intersector = DRJIT_INTERSECTORS[name]
    rays = primary_rays(scene.camera)
    hits = Hits(*intersector(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max))
    return [drjit_shade.shade(scene, rays, hits, None, intersector, np.random.default_rng(0), looped=looped)
            for looped in (False, True)]


@pytest.mark.parametrize("name", SHIPPED_SCENES)
def test_the_symbolic_sphere_loop_shades_the_same_bits(name):
    scene = _shipped(name)
    unrolled, looped = _shade_both_ways(scene, "rtg-f32-drjit")
    differ = np.any(unrolled.view(np.uint64) != looped.view(np.uint64), axis=1)
    assert not differ.any(), f"scene {name}: {int(differ.sum())} pixels differ, first {int(np.argmax(differ))}"


BASES = {"directional_sun": ["olive", "terracotta"], "mirror_ball": ["red", "green", "mirror"]}
"""Scenes to add spheres to, and the materials of the added ones: diffuse spheres under a sun (shadow
rays), a mirror ball among flat spheres (secondary rays)."""


def _with_spheres(base: str, count: int, seed: int = 0, width: int = 32, height: int = 24):
    """``base`` with ``count`` spheres in all, the added ones small and random; a small image."""
    rng = np.random.default_rng(seed)

    def mutate(data):
        data["camera"].update(width=width, height=height)
        for _ in range(count - len(data["sphere"])):
            data["sphere"].append({"center": [float(x) for x in rng.uniform([-4, 0, -6], [4, 3, 1])],
                                   "radius": float(rng.uniform(0.05, 0.3)), "material": str(rng.choice(BASES[base]))})

    return _variant(mutate, base)


@pytest.mark.parametrize("base", sorted(BASES))
@pytest.mark.parametrize("name", sorted(DRJIT_INTERSECTORS))
def test_the_symbolic_sphere_loop_shades_the_same_bits_with_every_formulation(name, base):
    scene = _with_spheres(base, 40, seed=1)
    unrolled, looped = _shade_both_ways(scene, name)
    differ = np.any(unrolled.view(np.uint64) != looped.view(np.uint64), axis=1)
    assert not differ.any(), f"{name}, {base} with 40 spheres (seed 1): {int(differ.sum())} pixels differ"


@pytest.mark.parametrize("base", sorted(BASES))
def test_the_looped_shading_kernel_is_the_same_whatever_the_sphere_count(base, kernels):
    import drjit as dr

    def launched(count: int, offset_bytes: int):
        scene = _with_spheres(base, count)
        intersector = DRJIT_INTERSECTORS["rtg-f32-drjit"]
        rays = primary_rays(scene.camera)
        t, index = intersector(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max)
        hits = Hits(_at_offset(t, offset_bytes), _at_offset(index, offset_bytes))  # nor on the hits' alignment
        dr.kernel_history()  # clears it
        drjit_shade.shade(scene, rays, hits, None, intersector, np.random.default_rng(0), looped=True)
        return [(k["hash"], k["operation_count"]) for k in dr.kernel_history() if "operation_count" in k][-1]

    kernels()
    few, many = launched(6, 0), launched(300, 16)
    assert few == many, f"{base}: the shading kernel of 6 spheres is {few}, of 300 {many} (hash, operations)"
