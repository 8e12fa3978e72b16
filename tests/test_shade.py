"""The custom shader against closed-form radiance."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from harness.custom.intersect import INTERSECTORS
from harness.custom.render import render_custom
from harness.custom.shade import shade, surface_at
from harness.rays import Rays
from harness.records import Hits
from harness.scene_file import load_scene, parse_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import load_reference
from tests.conftest import MINIMAL_SCENE


def _scene(tmp_path, mutate=None):
    data = tomllib.loads(MINIMAL_SCENE)
    if mutate:
        mutate(data)
    return parse_scene(data, tmp_path / "s" / "scene.toml")


class CountingIntersector:
    """Wraps an intersector and counts the rays it is given."""

    def __init__(self, name="rtg-f64"):
        self.inner, self.rays, self.name = INTERSECTORS[name], 0, name

    def __call__(self, origins, *args):
        self.rays += len(origins)
        return self.inner(origins, *args)


def _one_ray(scene, o, d, intersector):
    rays = Rays(np.float32([o]), np.float32([d]), 0.0, np.inf)
    centers = np.float32([s.center for s in scene.spheres])
    radii = np.float32([s.radius for s in scene.spheres])
    hits = Hits(*intersector(rays.origins, rays.directions, centers, radii, 0.0, np.inf))
    return shade(scene, rays, hits, surface_at(scene, rays, hits), intersector)[0]


def test_diffuse_closed_form(tmp_path):
    # Ray hits the unit sphere at p = (0, 0, 1) with n = (0, 0, 1); light at (2, 3, 4).
    scene = _scene(tmp_path)
    radiance = _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"])
    to_light = np.array([2.0, 3.0, 4.0]) - [0, 0, 1]
    d2 = to_light @ to_light
    expected = np.array([0.8, 0.2, 0.2]) / np.pi * 10.0 * (to_light[2] / np.sqrt(d2)) / d2
    np.testing.assert_allclose(radiance, expected, rtol=1e-6)


def test_light_behind_surface_is_dark(tmp_path):
    scene = _scene(tmp_path, lambda d: d["light"][0].update(position=[0.0, 0.0, -5.0]))
    assert _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"]).tolist() == [0, 0, 0]


def test_hard_shadow(tmp_path):
    def add_blocker(data):
        data["sphere"].append({"center": [1.0, 1.5, 2.5], "radius": 0.3, "material": "red"})
    scene = _scene(tmp_path, add_blocker)  # on the segment from (0,0,1) to the light (2,3,4)
    assert _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"]).tolist() == [0, 0, 0]


def test_no_shadow_acne_on_lit_sphere(tmp_path):
    scene = _scene(tmp_path)
    render = render_custom(scene, INTERSECTORS["rtg-f32"])
    image = render.radiance
    lit = image.max(axis=2) > 0
    # Every pixel whose normal faces the light must be lit: no self-shadowing speckle.
    n = render.surface.n_world.reshape(image.shape)
    p = render.surface.p_world.reshape(image.shape)
    facing = (np.einsum("hwc,hwc->hw", n, np.array([2.0, 3.0, 4.0]) - p) > 1e-3) & render.hits.hit.reshape(lit.shape)
    assert np.array_equal(lit, facing)


def test_two_sided_diffuse(tmp_path):
    # From inside the sphere, looking at its back with the light inside too.
    scene = _scene(tmp_path, lambda d: d["light"][0].update(position=[0.0, 0.0, 0.0]))
    radiance = _one_ray(scene, (0, 0, 0.5), (0, 0, -1), INTERSECTORS["rtg-f64"])
    expected = np.array([0.8, 0.2, 0.2]) / np.pi * 10.0 * 1.0 / 1.0
    np.testing.assert_allclose(radiance, expected, rtol=1e-6)


def _flat(data):
    data["material"]["red"] = {"type": "flat", "color": [0.3, 0.6, 0.9]}


def test_flat_is_its_colour_from_outside_black_from_inside(tmp_path):
    scene = _scene(tmp_path, _flat)
    np.testing.assert_allclose(_one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"]), [0.3, 0.6, 0.9])
    assert _one_ray(scene, (0, 0, 0.5), (0, 0, -1), INTERSECTORS["rtg-f64"]).tolist() == [0, 0, 0]


@pytest.mark.parametrize("mutate,shadow_rays", [(_flat, False), (lambda d: d.pop("light"), False), (None, True)])
def test_normals_and_shadow_rays_only_when_needed(tmp_path, mutate, shadow_rays):
    scene = _scene(tmp_path, mutate)
    counter = CountingIntersector()
    render = render_custom(scene, counter)
    primary = scene.camera.width * scene.camera.height
    assert (counter.rays > primary) == shadow_rays
    assert (render.surface is not None) == shadow_rays


def test_fresnel_dielectric_closed_form():
    from harness.custom.shade import fresnel_dielectric

    f, cos_t = fresnel_dielectric(np.array([1.0, 0.1]), np.array([1.5, 1 / 1.5]))
    assert np.isclose(f[0], ((1.5 - 1) / (1.5 + 1)) ** 2) and cos_t[0] == 1.0
    assert f[1] == 1.0 and cos_t[1] == 0.0, "total internal reflection leaving glass at a grazing angle"


def test_directional_light_closed_form(tmp_path):
    def sun(data):
        data["light"] = [{"type": "directional", "direction": [0.0, 0.0, -2.0], "irradiance": 3.0}]
    scene = _scene(tmp_path, sun)
    radiance = _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"])
    np.testing.assert_allclose(radiance, np.array([0.8, 0.2, 0.2]) / np.pi * 3.0, rtol=1e-12)


def test_mirror_reflects_what_is_behind_the_camera(tmp_path):
    def mirror(data):
        data["material"] = {"chrome": {"type": "mirror", "reflectance": 0.5},
                            "glow": {"type": "flat", "color": [0.2, 0.4, 0.6]}}
        data["sphere"] = [{"center": [0.0, 0.0, 0.0], "radius": 1.0, "material": "chrome"},
                          {"center": [0.0, 0.0, 9.0], "radius": 1.0, "material": "glow"}]
        data.pop("light")
    scene = _scene(tmp_path, mirror)
    radiance = _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"])
    np.testing.assert_allclose(radiance, [0.1, 0.2, 0.3])


def test_max_depth_cuts_the_mirror_path(tmp_path):
    def mirror(data):
        data["material"] = {"chrome": {"type": "mirror"}, "glow": {"type": "flat", "color": 1.0}}
        data["sphere"] = [{"center": [0.0, 0.0, 0.0], "radius": 1.0, "material": "chrome"},
                          {"center": [0.0, 0.0, 9.0], "radius": 1.0, "material": "glow"}]
        data["render"] = {"max_depth": 1}
        data.pop("light")
    scene = _scene(tmp_path, mirror)
    assert _one_ray(scene, (0, 0, 5), (0, 0, -1), INTERSECTORS["rtg-f64"]).tolist() == [0, 0, 0]


def test_environment_occlusion_is_unbiased(tmp_path):
    """A lone diffuse sphere under a constant sky sees the whole sky: every
    cosine sample escapes and the radiance is albedo * L_env exactly."""
    def sky(data):
        data["light"] = [{"type": "constant", "radiance": 2.0}]
    scene = _scene(tmp_path, sky)
    rays = Rays(np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]]), 0.0, np.inf)
    intersect = INTERSECTORS["rtg-f64"]
    hits = Hits(*intersect(rays.origins, rays.directions, np.float32([[0, 0, 0]]), np.float32([1]), 0.0, np.inf))
    radiance = shade(scene, rays, hits, surface_at(scene, rays, hits), intersect, np.random.default_rng(0))
    np.testing.assert_allclose(radiance[0], np.array([0.8, 0.2, 0.2]) * 2.0)


def _one_sided(data):
    data["material"]["red"]["two_sided"] = False


LIGHTS = {
    "point inside": {"type": "point", "position": [0.0, 0.0, 0.0], "intensity": 10.0},
    "point outside": {"type": "point", "position": [2.0, 3.0, 4.0], "intensity": 10.0},
    "directional": {"type": "directional", "direction": [0.0, 0.0, -1.0], "irradiance": 3.0},
    "constant": {"type": "constant", "radiance": 2.0},
}


@pytest.mark.parametrize("light", sorted(LIGHTS))
def test_one_sided_diffuse_is_black_from_inside_and_two_sided_from_outside(tmp_path, light):
    """Mitsuba's plain diffuse: no light unless the viewer is on the front (outer) side; from there the
    same as the two-sided material."""
    def lit(data):
        data["light"] = [LIGHTS[light]]

    two = _scene(tmp_path, lit)
    one = _scene(tmp_path, lambda d: (lit(d), _one_sided(d)))
    assert not one.materials["red"].two_sided and two.materials["red"].two_sided
    intersect = INTERSECTORS["rtg-f64"]
    inside = ((0, 0, 0.5), (0, 0, -1))  # hits the back of the sphere at (0, 0, -1), n.d = 1
    assert _one_ray_sampled(one, *inside, intersect).tolist() == [0, 0, 0], light
    if light == "point inside":  # the two-sided wall is lit there (test_two_sided_diffuse)
        assert _one_ray_sampled(two, *inside, intersect).max() > 0
    outside = ((0, 0, 5), (0, 0, -1))
    np.testing.assert_array_equal(_one_ray_sampled(one, *outside, intersect),
                                  _one_ray_sampled(two, *outside, intersect), err_msg=light)


def _one_ray_sampled(scene, o, d, intersector):
    """As :func:`_one_ray`, with a fixed seed for the environment's one sample."""
    rays = Rays(np.float32([o]), np.float32([d]), 0.0, np.inf)
    hits = Hits(*intersector(rays.origins, rays.directions, *scene.sphere_arrays(), 0.0, np.inf))
    return shade(scene, rays, hits, surface_at(scene, rays, hits), intersector, np.random.default_rng(0))[0]


def test_one_sided_diffuse_without_lights_needs_no_surface(tmp_path):
    scene = _scene(tmp_path, lambda d: (_one_sided(d), d.pop("light")))
    render = render_custom(scene, INTERSECTORS["rtg-f32"])
    assert render.surface is None and not render.radiance.any()


def test_shipped_one_sided_scene_is_black_where_mitsuba_sees_a_back_side():
    """``one_sided_diffuse``: on the pixels that see the one-sided wall from inside, the stored Mitsuba
    reference and the custom render are black; the two-sided wall is lit; and the same scene made two-sided
    lights the one-sided wall, so that the scene tells the two apart."""
    scene = load_scene(DEFAULT_SCENES_DIR / "one_sided_diffuse" / SCENE_FILE)
    reference = load_reference(scene)[0]
    custom = render_custom(scene, INTERSECTORS["rtg-f32"])
    walls = {name: np.flatnonzero(reference.hits.index == k) for k, name in enumerate(("one", "two"))}
    lit_share_min = 0.8  # of a lit wall's pixels: each wall has a ball's shadow on it (11 % on the left one)
    assert min(len(rows) for rows in walls.values()) > 0.2 * len(reference.hits.index)
    for name, image in (("reference", reference.radiance), ("custom", custom.radiance)):
        flat = image.reshape(-1, 3)
        assert not flat[walls["one"]].any(), f"{name}: the one-sided wall seen from inside is black"
        assert (flat[walls["two"]].max(axis=1) > 0).mean() > lit_share_min, f"{name}: the two-sided wall is lit"
    two_sided = dataclasses.replace(scene, materials={n: dataclasses.replace(m, two_sided=True)
                                                      for n, m in scene.materials.items()})
    lit = render_custom(two_sided, INTERSECTORS["rtg-f32"]).radiance.reshape(-1, 3)[walls["one"]]
    assert (lit.max(axis=1) > 0).mean() > lit_share_min, "made two-sided, the left wall is lit"


def test_a_trace_log_joined_from_parts_is_the_log_recorded_in_one():
    """Parts of a log (tiles shaded apart) joined in pixel order: the passes of the log recorded in one, and
    past max_rays a kind keeps no more."""
    from harness.custom.shade import TraceLog
    from harness.records import Query

    rng = np.random.default_rng(5)
    centers, radii = np.zeros((1, 3), np.float32), np.ones(1, np.float32)

    def query(n):
        return Query(rng.random((n, 3)).astype(np.float32), rng.random((n, 3)).astype(np.float32), centers, radii,
                     1e-4, np.inf)

    passes = [(key, query(10), np.arange(10) + 10 * tile) for tile in range(3) for key in ((0,), (1,))]
    one, joined = TraceLog(max_rays=45), TraceLog(max_rays=45)
    for tile in range(3):
        part = joined.part()
        for key, q, pixels in passes[2 * tile:2 * tile + 2]:
            t = np.asarray(q.origins[:, 0], np.float64)
            one.record("shadow", q, t, np.zeros(len(q), np.int32), pixels, key=key)
            part.record("shadow", q, t, np.zeros(len(q), np.int32), pixels, key=key)
        joined.join(part)
    assert joined.rays("shadow") == one.rays("shadow") == 45
    for (qa, ha, pa), (qb, hb, pb) in zip(one.entries["shadow"], joined.entries["shadow"], strict=True):
        np.testing.assert_array_equal(qa.origins, qb.origins)
        np.testing.assert_array_equal(ha.t_param, hb.t_param)
        np.testing.assert_array_equal(pa, pb)
