"""Error against run time: every entrant on every scene's primary rays.

For each scene and configuration (intersector formulation x precision, and
Mitsuba's variants as entrants, all through the intersector contract), the run
time is the median of ``repeats`` runs of the closest-hit search over the
scene's pixel-centre rays (the same work for every entrant, so the times
compare), and the error is measured against the exact oracle: the 99th
percentile of the relative ``t`` error on rays that hit the exact sphere, and
the share of rays whose answer is wrong outside the band.
Times of one machine, measured in one run: compare them as ratios.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass

import numpy as np

from harness.compare.classify import classify
from harness.compare.hits import precision_of
from harness.custom.intersect import Intersector
from harness.custom.shade import sphere_arrays
from harness.oracle import exact_intersect
from harness.rays import primary_rays
from harness.records import Hits
from harness.scene import Scene


@dataclass
class SweepPoint:
    scene: str
    entrant: str
    seconds: float
    """Median wall time of the closest-hit search over the scene's rays."""
    t_rel_err_p99: float
    wrong_fraction: float
    rays: int
    pareto: bool = False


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
    rays = primary_rays(scene.camera)
    centers, radii = sphere_arrays(scene)
    oracle = exact_intersect(rays.origins, rays.directions, centers, radii, rays.t_min, rays.t_max)
    points = []
    for entrant in entrants:

        def search():
            t, index = entrant(rays.origins, rays.directions, centers, radii, rays.t_min, rays.t_max)
            return Hits(np.asarray(t), np.asarray(index, dtype=np.int32))

        search()  # warm up: JIT compilation and caches are not what is measured
        seconds, hits = _time(search, repeats)
        judged = classify(hits.t_param, hits.index, oracle, rays.origins, rays.directions, centers, radii,
                          rays.t_min, precision=precision_of(hits.t_param))
        same = (hits.index == oracle.index) & (oracle.index >= 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.abs(hits.t_param[same].astype(np.float64) - oracle.t_float64[same]) / oracle.t_float64[same]
        points.append(SweepPoint(scene.name, entrant.name, seconds,
                                 float(np.percentile(rel, 99)) if rel.size else 0.0,
                                 float(judged.wrong.mean()), len(rays)))
    for point, on_front in zip(points, pareto_front([(p.seconds, _error_key(p)) for p in points])):
        point.pareto = on_front
    return points


def _error_key(point: SweepPoint) -> float:
    """One error number for the front: wrong rays dominate, then t accuracy."""
    return point.wrong_fraction + point.t_rel_err_p99


def suite_points(points: list[SweepPoint]) -> list[SweepPoint]:
    """Per entrant over all scenes: total time, worst errors."""
    by_entrant: dict[str, list[SweepPoint]] = {}
    for p in points:
        by_entrant.setdefault(p.entrant, []).append(p)
    suite = [SweepPoint("suite", name, sum(p.seconds for p in ps),
                        max(p.t_rel_err_p99 for p in ps), max(p.wrong_fraction for p in ps),
                        sum(p.rays for p in ps)) for name, ps in by_entrant.items()]
    for point, on_front in zip(suite, pareto_front([(p.seconds, _error_key(p)) for p in suite])):
        point.pareto = on_front
    return suite


def records(points: list[SweepPoint]) -> list[dict]:
    return [asdict(p) for p in points]
