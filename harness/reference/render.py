"""Mitsuba 3 ground truth for a scene: the pixel-centre image from ``mi.render``,
and per-ray hits from ``scene.ray_intersect`` on the harness's own rays.

Mitsuba assumes unit-length directions and has no ``tmin`` (its rays cover
``[0, maxt]``), so each ray is handed over as origin ``o + tmin d`` with
direction ``d / |d|``, and Mitsuba's distance is converted back:
``t_param = tmin + t_dist / |d|``. Which sphere was hit comes from shape
identity and the shape's id (``sphere_{k:03d}``), not from the
``shape_index`` AOV: in the JIT variants :func:`sphere_indices` looks the hit
shape's registry id up in one pass (:func:`registry_ids`), in the scalar ones
the hit shape's ``id()`` names it.
"""

from __future__ import annotations

import json

import numpy as np

from harness import __version__
from harness.blocks import TILE_PIXELS, image_tiles
from harness.estimators import ladder, mean_var_from_sums, noise_corrected_rmse
from harness.plan import plan_scene
from harness.rays import Rays, primary_rays
from harness.records import MISS, Hits, Render, Surface
from harness.reference.mitsuba_env import load_mitsuba
from harness.reference.scene_spec import scene_spec, sphere_index_of, to_mitsuba_dict
from harness.scene import Scene

SPP = 1
SEED = 0


def load_scene_in_mitsuba(scene: Scene, variant: str, light_indices: list[int] | None = None,
                          rows: slice | None = None):
    """Mitsuba and the scene loaded in it; ``rows``: its film cropped to those image rows (whole rows)."""
    mi = load_mitsuba(variant)
    spec = to_mitsuba_dict(scene_spec(scene, light_indices), mi)
    if rows is not None:
        spec["sensor"]["film"].update({"crop_offset_x": 0, "crop_offset_y": rows.start,
                                       "crop_width": scene.camera.width, "crop_height": rows.stop - rows.start})
    return mi, mi.load_dict(spec)


def _render(mi, mi_scene, shape: tuple[int, int]) -> np.ndarray:
    image = mi.render(mi_scene, spp=SPP, seed=SEED)
    return np.array(image, dtype=np.float64).reshape(*shape, 3)


def light_by_light(scene: Scene) -> bool:
    """Whether :func:`render_image` renders each light alone and sums: diffuse spheres under several lights,
    none of them a constant environment (with one, a diffuse scene is Monte Carlo, :mod:`harness.plan`, and
    rendered whole by :func:`sample_on_rays`). :mod:`harness.reference.export` writes the same split."""
    return scene.has_diffuse and len(scene.lights) > 1 and not scene.lights_of("constant")


def render_image(scene: Scene, variant: str, rows: slice | None = None) -> np.ndarray:
    """(rows, width, 3) float32 linear RGB, one sample at each pixel centre, of the image rows ``rows`` (default:
    all): Mitsuba's film cropped to them, unless they are all.

    Mitsuba's ``direct`` integrator chooses one emitter at random per sample, so
    with one sample a scene with several lights would be noisy. Light is
    additive: each point light is rendered alone (then the choice is
    deterministic) and the images are summed, in float64 (:func:`light_by_light`).

    A crop is the whole film's rows up to float32 rounding, not bit for bit: Mitsuba maps a film position to
    the camera's ray through the crop window, which rounds differently (measured: rows 13-40 of mirror_ball
    identical, of diffuse_shadows_ground up to 1.3e-7 off, of far_sphere, whose rays cancel 1000 units away,
    up to 1.7e-5). So the tiles of :func:`reference_tiles` are fixed: the same scene is always cut alike.
    """
    cam = scene.camera
    crop = None if rows is None or (rows.start, rows.stop) == (0, cam.height) else rows
    shape = ((rows.stop - rows.start) if crop else cam.height, cam.width)
    if not light_by_light(scene):
        mi, mi_scene = load_scene_in_mitsuba(scene, variant, rows=crop)
        return _render(mi, mi_scene, shape).astype(np.float32)
    total = np.zeros((*shape, 3))
    for k in range(len(scene.lights)):
        mi, mi_scene = load_scene_in_mitsuba(scene, variant, [k], rows=crop)
        total += _render(mi, mi_scene, shape)
    return total.astype(np.float32)


def _hand_over(rays: Rays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mitsuba's view of the harness rays: origin ``o + tmin d``, unit direction, and |d|."""
    d64 = rays.directions.astype(np.float64)
    length = np.linalg.norm(d64, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = (d64 / length[:, None]).astype(np.float32)
    start = (rays.origins + rays.t_min * d64).astype(np.float32)
    return start, unit, length


def sample_on_rays(mi, mi_scene, rays: Rays, spp: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray mean and per-sample variance of ``spp`` radiance samples of the
    scene's integrator along the harness's own rays (``integrator.sample``),
    so that a Monte Carlo reference is at the pixel centres, like the custom
    renderer's, not spread over the pixel by the film's filter."""
    start, unit, _ = _hand_over(rays)
    integrator = mi_scene.integrator()
    n = len(start)
    total = np.zeros((n, 3))
    total2 = np.zeros((n, 3))
    per_pass = max(1, (1 << 21) // max(n, 1))
    done, pass_index = 0, 0
    while done < spp:
        k = min(per_pass, spp - done)
        o, d = np.tile(start, (k, 1)), np.tile(unit, (k, 1))
        sampler = mi.load_dict({"type": "independent", "sample_count": 1})
        sampler.seed(seed * 1_000_003 + pass_index, n * k)
        ray = mi.Ray3f(mi.Point3f(*o.T), mi.Vector3f(*d.T))
        radiance, _, _ = integrator.sample(mi_scene, sampler, ray)
        samples = np.array(radiance, dtype=np.float64).T.reshape(k, n, 3)
        total += samples.sum(axis=0)
        total2 += (samples**2).sum(axis=0)
        done += k
        pass_index += 1
    return mean_var_from_sums(total, total2, spp)


BATCHES = 32
"""Antialiased references: ``mi.render`` in this many independent batches; the
spread of the batch means gives the per-sample variance (batch means)."""


def _antialiased(scene: Scene, variant: str):
    """A sampler ``(spp, seed) -> (mean, per-sample variance)`` over pixel areas:
    ``mi.render`` with the box filter and an ``independent`` sampler."""
    mi = load_mitsuba(variant)
    spec = to_mitsuba_dict(scene_spec(scene), mi)

    def sample(spp: int, seed: int):
        batches = min(BATCHES, spp)
        per_batch = spp // batches
        spec["sensor"]["sampler"] = {"type": "independent", "sample_count": per_batch}
        mi_scene = mi.load_dict(spec)
        images = np.stack([
            np.array(mi.render(mi_scene, spp=per_batch, seed=seed * 7919 + b), dtype=np.float64).reshape(-1, 3)
            for b in range(batches)])
        mean = images.mean(axis=0)
        variance = images.var(axis=0, ddof=1) * per_batch if batches > 1 else np.zeros_like(mean)
        return mean, variance

    return sample


def trace_hits(mi, mi_scene, rays: Rays) -> tuple[Hits, Surface]:
    """Closest hits of ``rays`` in Mitsuba, converted to the harness's conventions."""
    start, unit, length = _hand_over(rays)
    shapes = mi_scene.shapes()
    shape_index = [sphere_index_of(s.id()) for s in shapes]
    if mi.variant().startswith("scalar"):
        t_dist, index, p, n = _trace_scalar(mi, mi_scene, start, unit, shapes, shape_index)
    else:
        t_dist, index, p, n = _trace_vectorized(mi, mi_scene, start, unit, shapes, shape_index)
    hit = index != MISS
    t_param = np.where(hit, rays.t_min + t_dist / length, np.inf)
    p = np.where(hit[:, None], p, 0.0)
    n = np.where(hit[:, None], n, 0.0)
    return Hits(t_param, index), Surface(p, n)


def registry_ids(mi, shapes):
    """Dr.Jit's pointer-registry ids (a lazy ``UInt32`` array) of a JIT variant's ``ShapePtr`` array, or of a
    list of shapes. A JIT array of class pointers holds, per lane, the id of the instance in Dr.Jit's pointer
    registry, 0 for none (drjit/jit.h: ``JitArray::Type`` is ``UInt32`` for a class), and ``si.shape ==
    mi.ShapePtr(shape)`` compares these ids; here they are read as the integers they are."""
    import drjit as dr

    return dr.reinterpret_array(mi.UInt32, shapes if isinstance(shapes, mi.ShapePtr) else mi.ShapePtr(shapes))


def sphere_indices(mi, hit_ids: np.ndarray, shapes: list, shape_index: list[int]) -> np.ndarray:
    """int32 sphere index of each hit shape, from its registry id (``hit_ids``, :func:`registry_ids` of
    ``si.shape``, evaluated): ``shape_index[k]`` where the id is that of ``shapes[k]``, :data:`MISS` for id 0
    (no shape) or any shape not in ``shapes``. One table look-up for every ray and every sphere, where
    comparing ``si.shape`` with each shape in turn was a kernel (and a transfer) per sphere: the same
    answer, since it is the same ids that are compared."""
    own = np.array(registry_ids(mi, shapes), dtype=np.int64) if shapes else np.zeros(0, dtype=np.int64)
    hit_ids = np.asarray(hit_ids, dtype=np.int64)
    table = np.full(max(int(own.max(initial=0)), int(hit_ids.max(initial=0))) + 1, MISS, dtype=np.int32)
    table[own] = shape_index
    table[0] = MISS  # a lane with no shape, whatever the list held
    return table[hit_ids]


def _trace_vectorized(mi, mi_scene, start, unit, shapes, shape_index):
    ray = mi.Ray3f(mi.Point3f(*start.T), mi.Vector3f(*unit.T))
    si = mi_scene.ray_intersect(ray)
    valid = np.array(si.is_valid(), dtype=bool)
    index = np.where(valid, sphere_indices(mi, np.array(registry_ids(mi, si.shape)), shapes, shape_index), MISS)
    index = index.astype(np.int32)
    t_dist = np.array(si.t, dtype=np.float64)
    p = np.array(si.p, dtype=np.float64).T
    n = np.array(si.n, dtype=np.float64).T
    return t_dist, index, p, n


def _trace_scalar(mi, mi_scene, start, unit, shapes, shape_index):
    count = len(start)
    t_dist = np.full(count, np.inf)
    index = np.full(count, MISS, dtype=np.int32)
    p = np.zeros((count, 3))
    n = np.zeros((count, 3))
    by_id = {s.id(): k for s, k in zip(shapes, shape_index)}
    for i in range(count):
        si = mi_scene.ray_intersect(mi.Ray3f(mi.Point3f(start[i]), mi.Vector3f(unit[i])))
        if si.is_valid():
            t_dist[i], index[i] = si.t, by_id[si.shape.id()]
            p[i], n[i] = si.p, si.n
    return t_dist, index, p, n


def reference_tiles(scene: Scene, tile_pixels: int = TILE_PIXELS) -> list[slice]:
    """The tiles of image rows in which ``harness reference`` renders, checks and stores ``scene``'s reference
    (:data:`harness.blocks.TILE_PIXELS`): fixed by the scene, since a film crop rounds a little differently
    from the whole film (:func:`render_image`). A Monte Carlo scene is one tile: its estimate and its
    convergence study draw whole-image passes."""
    sampled = plan_scene(scene).has("monte_carlo")
    return image_tiles(scene.camera.height, scene.camera.width, tile_pixels, whole=sampled)


class ReferenceRenderer:
    """Mitsuba's reference for ``scene``, a tile of image rows at a time (:meth:`render`): the hits of that
    tile's primary rays, and its pixel-centre image from the film cropped to those rows. What it holds between
    tiles is the scene loaded in Mitsuba for ray tracing."""

    def __init__(self, scene: Scene, variant: str):
        self.scene, self.variant, self.plan = scene, variant, plan_scene(scene)
        self.mi, self.mi_scene = load_scene_in_mitsuba(scene, variant)

    def render(self, rows: slice) -> tuple[Render, dict[str, str]]:
        """The reference at image rows ``rows`` (a tile of :func:`reference_tiles`) and its provenance (for the
        EXR header: the same for every tile)."""
        scene, plan, mi = self.scene, self.plan, self.mi
        rays = primary_rays(scene.camera, rows)
        hits, surface = trace_hits(mi, self.mi_scene, rays)
        image, variance, spp, convergence = None, None, SPP, {}
        if plan.has("monte_carlo"):
            if (rows.start, rows.stop) != (0, scene.camera.height):
                raise ValueError(f"{scene.name}: a Monte Carlo reference is rendered whole, not rows {rows}")
            shape = (scene.camera.height, scene.camera.width, 3)
            spp = scene.render.reference_spp
            sample = _antialiased(scene, self.variant) if plan.has("antialiased") else (
                lambda count, seed: sample_on_rays(mi, self.mi_scene, rays, count, seed))
            mean, var = sample(spp, SEED)
            image, variance = mean.reshape(shape).astype(np.float32), var.reshape(shape).astype(np.float32)
            # Mitsuba's own convergence, at the custom renderer's spp ladder, with other seeds.
            for k, samples in enumerate(ladder(scene.render.spp)):
                estimate, _ = sample(samples, SEED + 1 + k)
                convergence[str(samples)] = noise_corrected_rmse(estimate, mean, var, spp)
        elif plan.has("shading"):
            image = render_image(scene, self.variant, rows)
        provenance = {
            "mitsuba_version": mi.__version__,
            "variant": self.variant,
            "integrator": plan.integrator["type"],
            "layers": " ".join(plan.reference_layers),
            "spp": str(spp),
            "seed": str(SEED),
            "scene_hash": scene.content_hash,
            "convergence": json.dumps(convergence),
            "harness_version": __version__,
        }
        return Render(hits, surface, image, variance, spp), provenance


def join_tiles(tiles: list[Render]) -> Render:
    """One render of the consecutive row tiles ``tiles`` (their per-ray arrays and images in order)."""
    def cat(values):
        return None if values[0] is None else np.concatenate(values)

    surfaces = [t.surface for t in tiles]
    surface = None if surfaces[0] is None else Surface(cat([s.p_world for s in surfaces]),
                                                       cat([s.n_world for s in surfaces]))
    hits = Hits(cat([t.hits.t_param for t in tiles]), cat([t.hits.index for t in tiles]))
    return Render(hits, surface, cat([t.radiance for t in tiles]), cat([t.variance for t in tiles]), tiles[0].spp)


def render_tiles(scene: Scene, variant: str, tile_pixels: int = TILE_PIXELS):
    """``(rows, render, provenance)`` of each tile of :func:`reference_tiles`, top to bottom, rendered as it is
    asked for."""
    renderer = ReferenceRenderer(scene, variant)
    for rows in reference_tiles(scene, tile_pixels):
        yield (rows, *renderer.render(rows))


def render_reference(scene: Scene, variant: str, tile_pixels: int = TILE_PIXELS) -> tuple[Render, dict[str, str]]:
    """The reference for ``scene`` and its provenance (for the EXR header), held whole: the tiles of
    :func:`render_tiles` joined (``harness reference`` stores them a tile at a time, :mod:`harness.references`)."""
    tiles = list(render_tiles(scene, variant, tile_pixels))
    return join_tiles([render for _, render, _ in tiles]), tiles[0][2]
