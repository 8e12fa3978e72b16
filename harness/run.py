"""The main job: for each scene, custom render vs stored Mitsuba reference on the
same rays, hit and pixel comparison, verdict; then the report.

Nothing here prints or exits: :mod:`harness.cli` does.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from harness import gate
from harness.blocks import TILE_PIXELS, blocks, image_tiles
from harness.compare.hits import check_reference_trust
from harness.compare.metrics import exposure_options
from harness.compare.reach import limits_from_errors
from harness.compare.sampled import sample_tiles, sampled_metrics
from harness.compare.stats import convergence_slope, expected_slope, z_test
from harness.compare.traced import judge_traced
from harness.custom.render import CustomRenderer
from harness.entrants import Intersector, resolve
from harness.errors import ReferenceStoreError, SceneError, StaleReference
from harness.estimators import ladder, noise_corrected_rmse
from harness.oracle import exact_intersect, sphere_roots
from harness.oracle.exact import CHUNK
from harness.plan import plan_scene
from harness.project import Expectation
from harness.rays import primary_rays, primary_rays_at
from harness.results import ERROR, SceneResult, status_of
from harness.scene import Scene
from harness.scene_file import expect_reason
from harness.scene_maps import ON_DISK_PIXELS, SceneMaps
from harness.store import open_reference, reference_path
from harness.run_tiles import StageClock, TileJudge, judge_tiles, workers_for


# TILE_PIXELS (harness.blocks): every number is the same whatever the tiles (tests/test_run_tiles.py): per-ray
# verdicts, counts, maxima, percentiles of the kept ``t`` errors, and means summed per image row
# (harness.compare.images.ImageTally); the maps go to files (harness.scene_maps). A Monte Carlo scene is one
# tile: its estimate draws whole-image passes.


def run_scene(scene: Scene, intersector: Intersector, out_dir: Path, *,
              renderer: CustomRenderer | None = None, expectation: Expectation | None = None,
              tile_pixels: int = TILE_PIXELS) -> SceneResult:
    """Compare ``intersector`` with the stored reference of ``scene``; write the
    custom render and a copy of the reference into ``out_dir``. ``renderer``: the
    custom side (default: ``intersector`` with its shader; the self-test passes
    its faults here). ``expectation``: the project's, which outranks the scene's
    ``[expect]``. ``tile_pixels``: see :data:`harness.blocks.TILE_PIXELS`."""
    renderer = renderer or CustomRenderer(intersector)
    clock = StageClock()
    try:
        with clock("reference"):
            reference, provenance = open_reference(scene, values=False)  # its values checked tile by tile
    except ReferenceStoreError as e:
        return _reference_error(scene, intersector, intersector.precision or "f32", e)
    plan = plan_scene(scene)
    height, width = shape = (scene.camera.height, scene.camera.width)
    sampled = plan.has("monte_carlo")
    tiles = image_tiles(height, width, tile_pixels, whole=sampled)
    workers = workers_for(scene, renderer, plan)
    # A large image's maps go to files, as do those that forked workers fill (harness.run_tiles).
    on_disk = out_dir if height * width > ON_DISK_PIXELS or workers > 1 else None
    maps = SceneMaps(on_disk)  # the report's
    sample = sample_tiles(height, width)
    # The luminance of the whole reference, which FLIP's exposures come from.
    luminance = np.empty(shape, np.float32) if plan.deterministic_shading and not sample.whole else None
    tiled = TileJudge(scene, renderer, intersector, reference, plan, maps, sample, luminance, out_dir / "custom.exr")
    with tiled:  # custom.exr is written as the tiles are joined, and kept only if the scene is judged
        judge_tiles(tiled, tiles, clock, workers)
        try:
            tiled.refuse_reference()
        except ReferenceStoreError as e:
            return _reference_error(scene, intersector, tiled.precision or intersector.precision or "f32", e)
        precision, thresholds = tiled.precision, tiled.thresholds
        hit_tally, image_tally, peer_errors, log = tiled.hit_tally, tiled.image_tally, tiled.peer_errors, tiled.log
        patches, reference_patches = tiled.patches
        rays, custom, mitsuba = tiled.last or (None, None, None)
        tiled.last = None

        metrics = {"hits": hit_tally.metrics()}
        if metrics["hits"]["hits_exact"] == 0 and not scene.tests_misses:
            raise no_exact_hit(scene)
        try:
            check_reference_trust(scene, hit_tally.counts["reference_wrong"], hit_tally.counts["trust_considered"])
        except ReferenceStoreError as e:
            return _reference_error(scene, intersector, precision, e)
        reasons = {}
        if precision in scene.reach:
            reach = scene.reach[precision]
            errors = {name: np.concatenate(parts) for name, parts in peer_errors.items()}
            limits, reasons, peers = limits_from_errors(reach, {name: errors.get(name) for name in reach.peers})
            thresholds = {**thresholds, **limits}
            metrics["hits"].update({f"peer {metric} {name}": v for metric, by_peer in peers.items()
                                    for name, v in by_peer.items()})
        diagnoses = [d.record() for d in hit_tally.diagnoses()]
        examples = hit_tally.examples("custom") + hit_tally.examples("reference")
        traced = {}
        if plan.traces:
            with clock("traced"):
                tolerances = {"band_ulps": thresholds["ambiguity_band_ulps"],
                              "silhouette_ulps": thresholds["silhouette_ulps_max"]}
                for kind, stage in (("shadow", "shadows"), ("secondary", "secondary")):
                    if plan.has(stage):
                        judged = judge_traced(log.entries[kind], kind, precision=precision, **tolerances)
                        # The rays judged are those of every s-th pixel where they would not all fit (the log's
                        # sample, harness.custom.shade.TraceLog), 1 where all are: said beside their count.
                        metrics[stage] = {**judged["metrics"], f"{kind}_pixel_stride": log.strides[kind]}
                        diagnoses += judged["diagnoses"]
                        examples += judged["examples"]
                        traced[kind] = {"pixels": judged["pixels"], "wrong_rays": judged["wrong_rays"]}
        maps.put("traced", traced)
        if plan.deterministic_shading:
            metrics["shading"] = image_tally.metrics()
            with clock("compare"):
                metrics["image metrics"] = image_metrics(patches, reference_patches, plan, sample=sample,
                                                         flip_options=lambda: exposure_options(luminance))
            del luminance
        elif sampled:
            # One tile: rays, custom and mitsuba are the whole image's.
            clock.start("compare")
            maps.put("custom", custom.radiance)
            maps.put("reference", mitsuba.radiance)
            metrics["monte_carlo"], p_value, alpha_pixel = _monte_carlo_stage(custom, mitsuba, thresholds["mc_alpha"])
            maps.put("p_value", p_value)
            maps.put("alpha_pixel", alpha_pixel)
            with clock("convergence"):
                slopes, convergence = _convergence(scene, renderer, rays, custom, mitsuba, provenance)
            maps.put("convergence", convergence)
            metrics["monte_carlo"].update(slopes)
            metrics["image metrics"] = image_metrics(custom.radiance, mitsuba.radiance, plan)
            clock.stop()
        verdict = gate.evaluate({k: v for stage in metrics.values() for k, v in stage.items()}, thresholds, precision,
                                reasons)

        del rays, custom, mitsuba
        with clock("report"):
            tiled.commit()
            shutil.copyfile(reference_path(scene), out_dir / "reference.exr")
        return SceneResult(
            scene.name, scene.description,
            status_of(verdict.passed, expectation.verdict if expectation else scene.expected(intersector)),
            verdict, metrics, provenance, seconds=clock.total, thresholds=thresholds, precision=precision,
            stages=plan.stages, timings=clock.seconds, diagnoses=diagnoses, examples=examples,
            intersector=intersector.name,
            expectation=expectation.record() if expectation else scene_expectation(scene, intersector), maps=maps)


def scene_expectation(scene: Scene, intersector: Intersector) -> dict | None:
    """The record of the scene's own ``[expect]`` entry that expects ``intersector`` to fail (the first of its
    :attr:`~harness.entrants.Intersector.expectation_names` present), as a project's expectation records
    itself: the verdict, the reason (:func:`harness.scene_file.expect_reason`) and where it is declared. None
    where the scene expects it to pass."""
    name = next((n for n in intersector.expectation_names if n in scene.expect), None)
    if name is None or scene.expect[name] != "fail":
        return None
    path = Path(scene.path)
    try:
        shown = path.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        shown = path
    return {"verdict": "fail", "reason": expect_reason(path, name), "source": f"{shown}: [expect] {name}"}


def _reference_error(scene: Scene, intersector: Intersector, precision: str, e: ReferenceStoreError) -> SceneResult:
    """The result of a scene whose stored reference is missing, unreadable, invalid, untrustworthy or stale."""
    return SceneResult(scene.name, scene.description, ERROR, error=str(e), fix=e.fix, precision=precision,
                       intersector=intersector.name, thresholds=scene.gates[precision],
                       stale=isinstance(e, StaleReference))


CANDIDATE_RAYS = 16
"""Rays that the float32 RTG form (a fast sound one) says hit, put to the exact oracle first by
:func:`require_exact_hit`: one confirmed is enough, so a scene with hits costs a few oracle rays, not a
second full pass (0.26 s on many_spheres, at most 0.07 s on the other shipped scenes)."""


SAMPLE_RAYS = 1 << 12
"""Rays of the strided sample that :func:`require_exact_hit` asks the RTG form first."""


def require_exact_hit(scene: Scene) -> None:
    """A :class:`~harness.errors.SceneError` unless some primary ray of ``scene`` hits a sphere exactly (the
    oracle's answer) or the scene declares ``tests_misses = true``. A scene whose every ray misses tests
    nothing: both sides agree on every miss whatever they compute (a sphere float32 rounds away, a camera
    looking past everything), and it would pass.

    Cheap first: up to :data:`CANDIDATE_RAYS` of the rays the float32 RTG form says hit, among a strided
    sample of :data:`SAMPLE_RAYS` rays and then among each tile of rows, go to the oracle, each against the
    sphere the form names; only if none is confirmed does every ray, tile by tile, up to the first exact
    hit."""
    if scene.tests_misses:
        return
    camera = scene.camera
    centers, radii = scene.sphere_arrays()
    count = camera.width * camera.height
    rows_per_tile = max(1, CHUNK // camera.width)

    def confirmed(rays) -> bool:
        """Whether a candidate of the RTG form among ``rays`` is an exact hit."""
        _, index = resolve("rtg-f32")(rays.origins, rays.directions, centers, radii, rays.t_min, rays.t_max)
        index = np.asarray(index)
        likely = np.flatnonzero(index >= 0)
        picked = likely[np.linspace(0, len(likely) - 1, min(len(likely), CANDIDATE_RAYS)).astype(int)]
        # A root of the sphere the RTG form names, exact and in [t_min, t_max], is an exact hit (maybe of a
        # closer one).
        roots = sphere_roots(rays.origins[picked], rays.directions[picked], centers, radii, rays.t_min,
                             index[picked])
        return bool((roots <= rays.t_max).any())

    # A strided sample first: the RTG form is brute force, and on all the rays of a large scene it would cost
    # as much as the custom render itself (measured: 16 s of 1024 x 768 pixels with 1024 spheres). Then every
    # ray, a tile of rows at a time (the rays of a tile, not of the image, are held).
    sample = np.unique(np.linspace(0, count - 1, min(count, SAMPLE_RAYS)).astype(np.int64))
    if confirmed(primary_rays_at(camera, sample)):
        return
    if len(sample) < count and any(confirmed(primary_rays(camera, rows))
                                   for rows in blocks(camera.height, block=rows_per_tile)):
        return
    for rows in blocks(camera.height, block=rows_per_tile):
        rays = primary_rays(camera, rows)
        if len(rays) and (exact_intersect(rays.origins, rays.directions, centers, radii, rays.t_min,
                                          rays.t_max).index >= 0).any():
            return
    raise no_exact_hit(scene)


def no_exact_hit(scene: Scene) -> SceneError:
    rays = scene.camera.width * scene.camera.height
    return SceneError(scene.path, "tests_misses", f"no primary ray hits a sphere (the exact oracle, on all {rays} "
                                                  "rays): the scene tests nothing; aim the camera at a sphere, or "
                                                  "declare `tests_misses = true` at the top level if it tests misses")


def _monte_carlo_stage(custom, reference, alpha: float):
    """Per-pixel z-test of two Monte Carlo means, Sidak-corrected (harness.compare.stats).

    The custom side's per-sample variance comes from few samples: on a pixel
    whose samples happen to agree (64 unoccluded sky samples of a mostly open
    hemisphere) it is near zero and z explodes. Both sides estimate the same
    pixel, so where the custom estimate is the smaller one the reference's
    (from ``reference_spp`` samples) stands in: a conservative bound."""
    test_var = np.maximum(custom.variance, reference.variance)
    result = z_test(custom.radiance, test_var, custom.spp, reference.radiance, reference.variance,
                    reference.spp, alpha=alpha)
    values = result.metrics()
    values["mc_fail_fraction"] = 1.0 - values["pass_share"]
    values.update(custom_spp=custom.spp, reference_spp=reference.spp)
    return values, result.p_value, result.alpha_pixel


def _convergence(scene: Scene, renderer: CustomRenderer, rays, custom, reference, provenance) -> tuple[dict, dict]:
    """Custom error against spp (rendered now) and Mitsuba's (stored with the
    reference), with their fitted log-log slopes."""
    ref_mean = reference.radiance.reshape(-1, 3).astype(np.float64)
    ref_var = reference.variance.reshape(-1, 3).astype(np.float64)
    series = {"custom": {}, "Mitsuba": {int(k): v for k, v in json.loads(provenance.get("convergence", "{}")).items()}}
    for k, samples in enumerate(ladder(scene.render.spp)):
        mean = custom.radiance.reshape(-1, 3) if samples == custom.spp else renderer.estimate(
            scene, rays, custom.hits, custom.surface, samples, seed=100 + k)[0]
        series["custom"][samples] = noise_corrected_rmse(mean, ref_mean, ref_var, reference.spp)
    values = {}
    for label, points in series.items():
        if len(points) >= 2:
            fit = convergence_slope(list(points), list(points.values()))
            key = "convergence_slope" if label == "custom" else "reference_convergence_slope"
            values[key] = fit.slope
    if "convergence_slope" in values:
        values["convergence_slope_error"] = abs(values["convergence_slope"] - expected_slope)
    return values, series


IMAGE_METRICS = {"deterministic": ("abs", "rel", "rmse", "psnr", "flip", "ciede2000"),
                 "monte_carlo": ("relmse", "smape", "rmse", "flip")}
"""Registry metrics each kind of shading stage shows (reported, not gated)."""


def image_metrics(custom, reference, plan, sample=None, flip_options=None) -> dict[str, float]:
    """The stage's :data:`IMAGE_METRICS`, on a bounded sample of a large image (:mod:`harness.compare.sampled`;
    ``custom``, ``reference``: the images, or their :class:`~harness.compare.sampled.Patches` of ``sample``
    with ``flip_options``), and ``measured_pixels``: how many pixels they cover."""
    names = IMAGE_METRICS["monte_carlo" if plan.has("monte_carlo") else "deterministic"]
    values, sample = sampled_metrics(names, custom, reference, sample=sample, flip_options=flip_options)
    values["measured_pixels"] = sample.pixels
    return values
