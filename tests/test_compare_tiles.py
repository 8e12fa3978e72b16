"""The judge in tiles (harness/compare/hits.py TILE_RAYS): every number and per-ray verdict of compare_hits is
the same bits whatever the tile size, on shipped scenes of each kind (flat, shaded, many spheres, a camera
inside a sphere, rays at the near clip)."""

import numpy as np
import pytest

from harness.compare.hits import compare_hits
from harness.custom.render import CustomRenderer
from harness.entrants import resolve
from harness.rays import primary_rays
from harness.scene_folder import DEFAULT_SCENES_DIR
from harness.scene_file import load_scene
from harness.store import load_reference

SCENES = ("three_overlapping_spheres", "many_spheres", "camera_inside_sphere", "near_clip_spheres",
          "huge_ground_sphere", "far_small_sphere")
"""far_small_sphere: naive-f32 errs there in the first tile and in later ones, so the joined examples are
compared on something."""


def same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("intersector", ["rtg-f32", "naive-f32"])
def test_tiles_give_the_bits_of_one_pass(name, intersector):
    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    reference, _ = load_reference(scene)
    rays = primary_rays(scene.camera)
    entrant = resolve(intersector)
    custom = CustomRenderer(entrant).render(scene, rays)
    precision = entrant.precision_of(custom.hits.t_param)
    args = dict(precision=precision, thresholds=scene.gates[precision])
    whole = compare_hits(scene, rays, custom, reference, tile_rays=len(rays), **args)
    tiled = compare_hits(scene, rays, custom, reference, tile_rays=997, **args)  # a prime: a short last tile
    where = f"scene {name}, {intersector}"
    assert tiled.metrics == whole.metrics, where
    for field in ("ray_class", "t_rel_err", "normal_err"):
        assert same(getattr(tiled, field), getattr(whole, field)), (where, field)
    for side, fields in (("custom", ("label", "ulp_error")), ("reference", ("label",))):
        for field in fields:
            assert same(getattr(getattr(tiled, side), field), getattr(getattr(whole, side), field)), \
                (where, side, field)
    # What the metrics reduce tile by tile is not held for every ray (memory: 17 bytes a ray).
    assert tiled.custom.silhouette_ulps is None and tiled.reference.ulp_error is None, where
    for field in ("index", "t_float32", "t_float64", "valid_ray"):
        assert same(getattr(tiled.oracle, field), getattr(whole.oracle, field)), (where, field)
    assert tiled.oracle.fallback_rays == whole.oracle.fallback_rays, where
    spheres = np.where(whole.oracle.index >= 0, whole.oracle.index, 0)
    for a, b in zip(tiled.oracle.geometry_at(spheres), whole.oracle.geometry_at(spheres)):
        assert same(a, b), where
    # repr: the same text, NaN included (a NaN field is not == itself)
    assert repr(tiled.examples) == repr(whole.examples), where
    assert repr(tiled.reference_examples) == repr(whole.reference_examples), where
    if (name, intersector) == ("far_small_sphere", "naive-f32"):
        assert {e["ray"] // 997 for e in whole.examples} > {0}, "examples from the first tile and later ones"
    assert [d.record() for d in tiled.diagnoses] == [d.record() for d in whole.diagnoses], where


@pytest.mark.parametrize("name", ["diffuse_shadows_ground", "mirror_ball", "many_spheres"])
def test_traced_rays_in_tiles_are_judged_as_in_one_pass(name):
    from harness.compare.traced import judge_traced

    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    rays = primary_rays(scene.camera)
    renderer = CustomRenderer(resolve("naive-f32"))
    log = renderer.traced_rays(scene, rays, renderer.render(scene, rays))
    for kind, entries in log.entries.items():
        if not entries:
            continue
        args = dict(precision="f32", band_ulps=8.0, silhouette_ulps=32.0)
        whole = judge_traced(entries, kind, tile_rays=1 << 30, **args)
        tiled = judge_traced(entries, kind, tile_rays=613, **args)
        where = f"scene {name}, {kind} rays"
        assert tiled["metrics"] == whole["metrics"] and tiled["examples"] == whole["examples"], where
        assert tiled["diagnoses"] == whole["diagnoses"] and tiled["wrong_rays"] == whole["wrong_rays"], where
        for key in whole["pixels"]:
            assert same(tiled["pixels"][key], whole["pixels"][key]), (where, key)


def test_tallies_keep_a_nan_maximum_whichever_tile_holds_it():
    """A NaN maximum (a NaN t of a hit, a NaN pixel) fails the gate whether its tile comes first or last:
    HitTally and ImageTally join their tiles' maxima with np.max, not Python's max (which keeps a NaN only
    where it comes first)."""
    import math

    from harness.compare.hits import HitTally
    from harness.compare.images import ImageTally, compare_images

    for order in ([0.5, math.nan], [math.nan, 0.5]):
        tally = HitTally()
        for value in order:
            tile = HitTally()
            tile.maximum("t_rel_err_vs_reference_max", value)
            tally.join(tile)
        assert math.isnan(tally._max("t_rel_err_vs_reference_max")), order
    none = np.zeros((1, 2), bool)
    clean, broken = np.zeros((1, 2, 3)), np.zeros((1, 2, 3))
    broken[0, 1, 2] = np.nan
    for tiles in ((clean, broken), (broken, clean)):
        joined = ImageTally()
        for custom in tiles:
            joined.join(compare_images(custom, np.zeros((1, 2, 3)), hit_disagree=none, abs_tol=1, rel_tol=1).tally)
        metrics = joined.metrics()
        assert math.isnan(metrics["abs_err_max"]) and math.isnan(metrics["abs_err_mean"]), tiles[0] is clean
        assert metrics["pixels"] == 4 and metrics["nonfinite_pixels"] == 1
