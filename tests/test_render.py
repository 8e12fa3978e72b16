"""The custom render in blocks of rays: the same hits, surface, radiance and trace log whatever the block size,
and the trace log's sampling rule where the rays do not all fit (a stride of pixels fixed in advance)."""

from __future__ import annotations

import functools
import tomllib

import numpy as np
import pytest

from harness.custom.intersect import INTERSECTORS
from harness.custom.render import TRACE_SEED, CustomRenderer
from harness.custom.shade import NumpyShader, TraceLog, sampling_stride, shade, surface_at
from harness.rays import primary_rays
from harness.scene_file import load_scene, parse_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

INTERSECTOR = INTERSECTORS["rtg-f32"]
BLOCKS = (None, 4096, 613, 97, 1 << 30)
"""Default (one block on the shipped scenes), a power of two, primes that split passes mid-row, one block."""


_CAMERA = """
[camera]
eye = [0.0, 0.5, 6.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov = 50.0
width = 48
height = 36
"""
SCENES = {
    "facing_mirrors": f"""
description = "two mirrors that see each other between flat spheres under a sky"
{_CAMERA}
[render]
max_depth = 6
[[sphere]]
center = [-1.1, 0.0, 0.0]
radius = 1.0
material = "mirror"
[[sphere]]
center = [1.1, 0.0, 0.0]
radius = 1.0
material = "mirror"
[[sphere]]
center = [0.0, 2.2, -1.5]
radius = 0.8
material = "red"
[[sphere]]
center = [0.0, -2.2, 1.0]
radius = 0.8
material = "blue"
[material.mirror]
type = "mirror"
reflectance = 0.9
[material.red]
type = "flat"
color = [0.9, 0.1, 0.1]
[material.blue]
type = "flat"
color = [0.1, 0.2, 0.9]
[[light]]
type = "constant"
radiance = [0.2, 0.3, 0.4]
""",
    "lit_from_above_and_below": f"""
description = "a diffuse ball over a smaller one: light 0 (point) from below, light 1 (directional) from above"
{_CAMERA}
[[sphere]]
center = [0.0, 0.3, 0.0]
radius = 1.5
material = "white"
[[sphere]]
center = [1.2, -1.8, 1.0]
radius = 0.5
material = "white"
[material.white]
type = "diffuse"
albedo = [0.8, 0.8, 0.8]
[[light]]
type = "point"
position = [0.0, -6.0, 2.0]
intensity = 200.0
[[light]]
type = "directional"
direction = [0.2, -1.0, -0.3]
irradiance = [1.0, 1.0, 1.0]
""",
}
"""Path trees the shipped scenes do not have: several mirror-to-mirror bounces (secondary passes at several
depths); top rows lit by the second light only (a block's first pass is not the whole image's)."""


def _shipped(name: str):
    if name in SCENES:
        return parse_scene(tomllib.loads(SCENES[name]), DEFAULT_SCENES_DIR / name / SCENE_FILE)
    return load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)


def _same(a, b) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b, equal_nan=True)
                                         and np.asarray(a).dtype == np.asarray(b).dtype)


def _assert_same_log(log: TraceLog, expected: TraceLog, where: str) -> None:
    for kind in TraceLog.KINDS:
        got, want = log.entries[kind], expected.entries[kind]
        assert len(got) == len(want), (where, kind, len(got), len(want))
        for i, ((q, h, p), (q0, h0, p0)) in enumerate(zip(got, want)):
            at = (where, kind, f"pass {i}")
            assert (q.tmin, q.tmax) == (q0.tmin, q0.tmax), at
            for a, b in ((q.origins, q0.origins), (q.directions, q0.directions), (q.centers, q0.centers),
                         (q.radii, q0.radii), (h.t_param, h0.t_param), (h.index, h0.index), (p, p0)):
                assert _same(a, b), at


@pytest.mark.parametrize("name", ["facing_mirrors", "lit_from_above_and_below", "diffuse_shadows_ground", "mirror_ball",
                                  "near_clip_spheres", "one_sided_diffuse", "environment_lit", "glass_ball"])
def test_blocks_of_any_size_render_the_same(name):
    scene = _shipped(name)
    rays = primary_rays(scene.camera)
    whole = CustomRenderer(INTERSECTOR, rays_per_block=len(rays)).render(scene, rays)
    for block in BLOCKS:
        render = CustomRenderer(INTERSECTOR, rays_per_block=block).render(scene, rays)
        where = f"scene {name}, {block} rays per block"
        for field in ("t_param", "index", "n_world"):
            assert _same(getattr(render.hits, field), getattr(whole.hits, field)), (where, field)
        for field in ("p_world", "n_world"):
            assert _same(getattr(render.surface, field), getattr(whole.surface, field)), (where, field)
        assert _same(render.radiance, whole.radiance) and _same(render.variance, whole.variance), where
        assert (render.trace_log is None) == (whole.trace_log is None), where
        if whole.trace_log is not None:
            assert whole.trace_log.rays("shadow") + whole.trace_log.rays("secondary") > 0, where
            _assert_same_log(render.trace_log, whole.trace_log, where)


@pytest.mark.parametrize("name", ["facing_mirrors", "lit_from_above_and_below"])
def test_traced_rays_in_blocks_are_the_rays_the_numpy_render_logs(name):
    """A shader other than the numpy one logs nothing: traced_rays shades once more, in blocks, for the log."""
    scene = _shipped(name)
    rays = primary_rays(scene.camera)
    logged = CustomRenderer(INTERSECTOR).render(scene, rays).trace_log
    variant = functools.partial(shade, shader_class=NumpyShader)  # not `shade` itself: render logs nothing
    for block in BLOCKS:
        renderer = CustomRenderer(INTERSECTOR, variant, rays_per_block=block)
        render = renderer.render(scene, rays)
        assert render.trace_log is None
        _assert_same_log(renderer.traced_rays(scene, rays, render), logged, f"scene {name}, {block} rays per block")


def test_the_stride_is_the_smallest_that_fits_the_bound():
    assert sampling_stride(30000, 2, 1 << 18) == 1  # every ray fits
    assert sampling_stride(10, 3, 10) == 4  # pixels 0, 4, 8: 9 rays; stride 3 would keep 4 pixels, 12 rays
    assert sampling_stride(10, 1, 10) == 1
    assert sampling_stride(2048 * 1536, 1, 1 << 18) == 12
    assert sampling_stride(100, 0, 10) == 10  # no ray of the kind: any stride holds; the bound by pixels
    assert sampling_stride(0, 3, 10) == 1


def _shaded_in_blocks(scene, rays, hits, surface, log: TraceLog, block: int) -> TraceLog:
    for start in range(0, len(rays), block):
        s = slice(start, min(start + block, len(rays)))
        part = type(rays)(rays.origins[s], rays.directions[s], rays.t_min, rays.t_max)
        part_hits = type(hits)(hits.t_param[s], hits.index[s])
        part_surface = type(surface)(surface.p_world[s], surface.n_world[s])
        shade(scene, part, part_hits, part_surface, INTERSECTOR, log=log, pixels=np.arange(s.start, s.stop))
    return log


@pytest.mark.parametrize("name, kind", [("diffuse_shadows_ground", "shadow"), ("near_clip_spheres", "shadow"),
                                        ("lit_from_above_and_below", "shadow"), ("facing_mirrors", "secondary")])
def test_a_capped_log_keeps_the_same_spread_sample_whatever_the_blocks(name, kind):
    scene = _shipped(name)
    rays = primary_rays(scene.camera)
    hits = rays.against(*scene.sphere_arrays()).answer(INTERSECTOR)
    surface = surface_at(scene, rays, hits)
    full = _shaded_in_blocks(scene, rays, hits, surface, TraceLog.for_image(scene, len(rays)), len(rays))
    assert full.rays(kind) > 500, (name, kind)
    cap = full.rays(kind) // 5
    capped = [_shaded_in_blocks(scene, rays, hits, surface, TraceLog.for_image(scene, len(rays), max_rays=cap), b)
              for b in (len(rays), 4096, 613, 97)]
    where = f"scene {name}, {kind} rays capped at {cap} of {full.rays(kind)}"
    stride = capped[0].strides[kind]
    assert stride == sampling_stride(len(rays), {"shadow": len(scene.lights),
                                                 "secondary": scene.render.max_depth - 1}[kind], cap) > 1, where
    for log in capped[1:]:
        _assert_same_log(log, capped[0], where)
    # The rule itself: pass by pass, exactly the full log's rays of the pixels that are multiples of the stride.
    want = [(q, h, p, p % stride == 0) for q, h, p in full.entries[kind]]
    want = [w for w in want if w[3].any()]
    kept = capped[0].entries[kind]
    assert len(kept) == len(want), where
    for (q, h, p), (q0, h0, p0, m) in zip(kept, want):
        for a, b in ((q.origins, q0.origins), (q.directions, q0.directions), (h.t_param, h0.t_param),
                     (h.index, h0.index), (p, p0)):
            assert _same(a, b[m]), where
    assert 0 < capped[0].rays(kind) <= cap, where
    # Spread over the image, not its top rows: the kept pixels span at least half the full log's (the first
    # rays up to the cap, the old rule, span the top of the first pass only).
    pixels = np.concatenate([p for _, _, p in kept])
    full_pixels = np.concatenate([p for _, _, p in full.entries[kind]])
    assert np.ptp(pixels) > 0.5 * np.ptp(full_pixels), (where, np.ptp(pixels), np.ptp(full_pixels))


def test_record_keeps_the_strided_pixels_and_never_more_than_the_cap():
    from harness.records import Query

    def query(n: int) -> Query:
        return Query(np.zeros((n, 3), np.float32), np.ones((n, 3), np.float32), np.zeros((1, 3), np.float32),
                     np.ones(1, np.float32), 0.0, np.inf)

    log = TraceLog(max_rays=4, strides={"shadow": 3})
    log.record("shadow", query(7), np.arange(7.0), np.zeros(7), pixels=np.arange(10, 17), key=(1,))
    log.record("shadow", query(2), np.arange(2.0), np.zeros(2), pixels=None, key=(0,))  # unknown pixels: not kept
    ((_, hits, pixels),) = log.entries["shadow"]
    np.testing.assert_array_equal(pixels, [12, 15])
    np.testing.assert_array_equal(hits.t_param, [2.0, 5.0])
    log.record("shadow", query(9), np.arange(9.0), np.zeros(9), pixels=np.arange(9), key=(2,))
    assert log.rays("shadow") == 4  # the cap: a safety net past a bound that held
    capped = TraceLog(max_rays=3)
    capped.record("secondary", query(5), np.arange(5.0), np.zeros(5), key=())
    np.testing.assert_array_equal(capped.entries["secondary"][0][2], [-1, -1, -1])  # stride 1: the first ones


def test_traced_rays_of_a_sampled_scene_are_one_sample_drawn_as_in_one_whole_image_pass():
    """Its random stream runs through the blocks in pixel order: where the image is one block (every shipped
    scene), the very sample of one whole-image pass seeded TRACE_SEED."""
    scene = _shipped("environment_lit")
    rays = primary_rays(scene.camera)
    renderer = CustomRenderer(INTERSECTOR)
    render = renderer.render(scene, rays)
    expected = TraceLog.for_image(scene, len(rays))
    shade(scene, rays, render.hits, render.surface, INTERSECTOR, np.random.default_rng([TRACE_SEED]), log=expected)
    assert expected.rays("shadow") > 0
    _assert_same_log(renderer.traced_rays(scene, rays, render), expected, "scene environment_lit")
