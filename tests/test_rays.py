"""The harness camera against Mitsuba's ``perspective`` sensor on the same camera."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from harness.rays import PRIMARY_T_MIN, primary_rays
from harness.reference.render import load_scene_in_mitsuba
from harness.scene_file import parse_scene
from tests.conftest import MINIMAL_SCENE


def _scene(tmp_path, **camera):
    data = tomllib.loads(MINIMAL_SCENE)
    data["camera"].update(camera)
    if camera.get("type") == "orthographic":
        for key in ("fov", "fov_axis"):
            data["camera"].pop(key, None)
    return parse_scene(data, tmp_path / "cam" / "scene.toml")


CAMERAS = {
    "fov x, wide image": dict(fov=50.0, fov_axis="x", width=40, height=24),
    "fov y, tall image": dict(fov=70.0, fov_axis="y", width=18, height=32),
    "orthographic": dict(type="orthographic", view_width=4.0, width=30, height=20, eye=[3.0, 2.0, 4.0]),
    "oblique, near clip 0.5": dict(eye=[3.0, 2.0, 4.0], look_at=[0.5, -0.2, 0.1], up=[0.1, 1.0, 0.2],
                                   fov=100.0, fov_axis="y", width=33, height=21, near_clip=0.5),
}


@pytest.mark.parametrize("case", sorted(CAMERAS))
def test_directions_match_mitsuba_sensor(tmp_path, mitsuba_variant, case):
    scene = _scene(tmp_path, **CAMERAS[case])
    cam = scene.camera
    rays = primary_rays(cam)
    mi, mi_scene = load_scene_in_mitsuba(scene, mitsuba_variant)
    sensor = mi_scene.sensors()[0]
    rows, cols = np.divmod(np.arange(cam.width * cam.height), cam.width)
    u = ((cols + 0.5) / cam.width).astype(np.float32)
    v = ((rows + 0.5) / cam.height).astype(np.float32)
    if mitsuba_variant.startswith("scalar"):
        sampled = [sensor.sample_ray(0.0, 0.5, mi.Point2f(a, b), mi.Point2f(0.5, 0.5))[0] for a, b in zip(u, v)]
        d_mi = np.array([list(r.d) for r in sampled])
        o_mi = np.array([list(r.o) for r in sampled])
    else:
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(u, v), mi.Point2f(0.5, 0.5))
        d_mi, o_mi = np.array(ray.d).T, np.array(ray.o).T
    d = rays.directions.astype(np.float64)
    unit = d / np.linalg.norm(d, axis=1, keepdims=True)
    err = np.abs(unit - d_mi).max()
    assert err <= 1e-6, f"{case}: max direction error {err:.3g}"
    # Mitsuba's rays start on the near-clip plane, which is the harness's t_param = tmin.
    start = rays.origins + PRIMARY_T_MIN * d
    assert np.abs(start - o_mi).max() <= 1e-5 * (1 + np.abs(start).max()), case


def test_pixel_zero_is_top_left(tmp_path):
    scene = _scene(tmp_path, fov=60.0, width=4, height=2)
    rays = primary_rays(scene.camera)
    first, last = rays.directions[0], rays.directions[-1]
    assert first[0] < 0 < last[0], "columns run towards +x (camera right)"
    assert first[1] > 0 > last[1], "rows run downwards"
    assert rays.directions.dtype == np.float32 and rays.origins.dtype == np.float32


def test_directions_are_not_normalized(tmp_path):
    rays = primary_rays(_scene(tmp_path, fov=90.0, width=8, height=8).camera)
    forward = -rays.directions[:, 2]
    np.testing.assert_allclose(forward, 1.0, rtol=1e-6)  # image plane at distance near_clip = 1
    assert np.linalg.norm(rays.directions, axis=1).max() > 1.2


@pytest.mark.parametrize("name", ["orthographic_view", "close_wide_camera"])
def test_rays_computed_block_by_block_are_those_of_one_pass(monkeypatch, name):
    """Blocks bound the float64 temporaries; the rays must be the same bits as with one block."""
    from harness import rays as rays_module
    from harness.scene_file import load_scene

    scene = load_scene(Path("reference_scenes") / name / "scene.toml")
    whole = rays_module.primary_rays(scene.camera)
    monkeypatch.setattr(rays_module, "RAYS_BLOCK", 1000)  # not a divisor of the pixel count: a short last block
    blocks = rays_module.primary_rays(scene.camera)
    assert blocks.origins.tobytes() == whole.origins.tobytes(), name
    assert blocks.directions.tobytes() == whole.directions.tobytes(), name
