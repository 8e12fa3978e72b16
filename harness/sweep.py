"""Error against run time: every entrant on every scene's primary rays.

For each scene and configuration (intersector formulation x precision, and
Mitsuba's variants as entrants, all through the intersector contract), the run
time is the median of ``repeats`` runs of the closest-hit search over the
scene's pixel-centre rays (the same work for every entrant, so the times
compare), and the error is measured against the exact oracle: the 99th
percentile of the relative ``t`` error on rays that hit the exact sphere, and
the share of rays whose answer is wrong outside the band.
Times of one machine, measured in one run: compare them as ratios.

Scenes with a Monte Carlo stage add a second chart, of pixel error against run
time: the custom renderer (the default intersector with the numpy shader, and
with the Dr.Jit shader where Dr.Jit runs) and Mitsuba (its plan's
integrator on the same rays, ``llvm_ad_rgb``) at the convergence study's spp
ladder, the error being the noise-corrected RMSE against the stored
high-spp reference (:func:`harness.estimators.noise_corrected_rmse`).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from harness.compare.judge import judge, oracle_for
from harness.entrants import Intersector
from harness.estimators import ladder, noise_corrected_rmse
from harness.rays import primary_rays
from harness.results import SweepPoint
from harness.scene import Scene


def pareto_front(points: list[tuple[float, float]]) -> list[bool]:
    """Whether each (time, error) point is on the lower-left Pareto front: no
    other point is at least as good in both and better in one."""
    flags = []
    for i, (t_i, e_i) in enumerate(points):
        dominated = any((t_j <= t_i and e_j <= e_i) and (t_j < t_i or e_j < e_i)
                        for j, (t_j, e_j) in enumerate(points) if j != i)
        flags.append(not dominated)
    return flags


def _time(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def sweep_scene(scene: Scene, entrants: list[Intersector], *, repeats: int = 3) -> list[SweepPoint]:
    query = primary_rays(scene.camera).against(*scene.sphere_arrays())
    oracle = oracle_for(query)
    points = []
    for entrant in entrants:
        query.answer(entrant)  # warm up: JIT compilation and caches are not what is measured
        seconds, hits = _time(lambda: query.answer(entrant), repeats)
        judged = judge(query, hits, oracle, precision=entrant.precision_of(hits.t_param))
        points.append(SweepPoint(scene.name, entrant.name, seconds, judged.t_rel_err_p99,
                                 float(judged.wrong.mean()), len(query)))
    for point, on_front in zip(points, pareto_front([(p.seconds, _error_key(p)) for p in points])):
        point.pareto = on_front
    return points


def sweep_monte_carlo(scene: Scene, intersectors: list[Intersector], variant: str | None, *,
                      repeats: int = 1) -> list[SweepPoint]:
    """Pixel error against run time at the spp ladder: each custom renderer (an
    intersector with its shader, numpy's or Dr.Jit's) and Mitsuba."""
    from harness.custom.render import CustomRenderer, needs_numpy_surface
    from harness.custom.shade import surface_at
    from harness.reference.render import load_scene_in_mitsuba, sample_on_rays
    from harness.store import load_reference

    reference, _ = load_reference(scene)
    ref_mean = reference.radiance.reshape(-1, 3).astype(np.float64)
    ref_var = reference.variance.reshape(-1, 3).astype(np.float64)
    rays = primary_rays(scene.camera)
    query = rays.against(*scene.sphere_arrays())

    def custom(intersector: Intersector):
        hits = query.answer(intersector)
        surface = surface_at(scene, rays, hits) if needs_numpy_surface(scene, intersector) else None
        renderer = CustomRenderer(intersector)
        return lambda spp, seed: renderer.estimate(scene, rays, hits, surface, spp, seed)[0]

    renderers = {intersector.name: custom(intersector) for intersector in intersectors}
    if variant:
        mi, mi_scene = load_scene_in_mitsuba(scene, variant)
        renderers[f"mitsuba-{variant}"] = lambda spp, seed: sample_on_rays(mi, mi_scene, rays, spp, seed)[0]
    points = []
    for name, render in renderers.items():
        render(4, 999)  # warm up
        for k, spp in enumerate(ladder(scene.render.spp)):
            seconds, mean = _time(lambda: render(spp, 500 + k), repeats)
            error = noise_corrected_rmse(mean, ref_mean, ref_var, reference.spp)
            points.append(SweepPoint(scene.name, f"{name} @{spp}", seconds, 0.0, error, len(rays),
                                     metric="pixels", spp=spp))
    for point, on_front in zip(points, pareto_front([(p.seconds, p.wrong_fraction) for p in points])):
        point.pareto = on_front
    return points


def _error_key(point: SweepPoint) -> float:
    """One error number for the front: wrong rays dominate, then t accuracy."""
    return point.wrong_fraction + point.t_rel_err_p99


def suite_points(points: list[SweepPoint]) -> list[SweepPoint]:
    """Per entrant over all scenes (closest-hit points): total time, worst errors."""
    by_entrant: dict[str, list[SweepPoint]] = {}
    for p in points:
        if p.metric != "hits":
            continue
        by_entrant.setdefault(p.entrant, []).append(p)
    suite = [SweepPoint("suite", name, sum(p.seconds for p in ps),
                        max(p.t_rel_err_p99 for p in ps), max(p.wrong_fraction for p in ps),
                        sum(p.rays for p in ps)) for name, ps in by_entrant.items()]
    for point, on_front in zip(suite, pareto_front([(p.seconds, _error_key(p)) for p in suite])):
        point.pareto = on_front
    return suite
