"""Hit-by-hit comparison of two renders on the same rays.

Each ray gets one class (:data:`CLASSES`). A disagreement is *ambiguous*, not
an error, when the ray is so close to a silhouette, to where two spheres' roots
meet, or to the image plane that float32 inputs can tip it either way. The
test is made in float64 on the float32 inputs, with ``band = ambiguity_band``:

* silhouette: ``| |f - (f.d / d.d) d| - r | <= band |f|`` with ``f = o - c``
  (the distance of the centre from the ray's line against the radius);
* two spheres: ``|t_a - t_b| <= band max(t_a, t_b)`` for their near roots;
* image plane: a root within ``band |f| / |d|`` of ``tmin``.

The exact oracle (a later stage) will replace this float64 judgement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.custom.intersect import FORMULATIONS, ray_intersect
from harness.custom.shade import sphere_arrays
from harness.rays import Rays
from harness.records import Render
from harness.scene import Scene

AGREE_MISS, AGREE_HIT, CUSTOM_ONLY, REFERENCE_ONLY, WRONG_SPHERE, AMBIGUOUS = range(6)
CLASSES = {
    AGREE_MISS: "both miss",
    AGREE_HIT: "same sphere",
    CUSTOM_ONLY: "only custom hits",
    REFERENCE_ONLY: "only Mitsuba hits",
    WRONG_SPHERE: "different sphere",
    AMBIGUOUS: "ambiguous (within the band)",
}


@dataclass(frozen=True)
class HitComparison:
    ray_class: np.ndarray
    """(N,) one of the class codes above."""
    t_rel_err: np.ndarray
    """(N,) |t_custom - t_ref| / t_ref where both hit the same sphere, else 0."""
    normal_err_rad: np.ndarray
    metrics: dict[str, float]


def _line_distance_gap(o, d, center, radius) -> np.ndarray:
    """| distance(centre, ray line) - r | / |o - c|, float64."""
    f = o - center
    along = np.einsum("ij,ij->i", f, d) / np.einsum("ij,ij->i", d, d)
    closest = f - along[:, None] * d
    f_len = np.linalg.norm(f, axis=1)
    return np.abs(np.linalg.norm(closest, axis=1) - radius) / f_len


def _near_root64(o, d, center, radius, t_min) -> np.ndarray:
    return ray_intersect(o, d, center, radius, t_min, np.inf, formulation=FORMULATIONS["rtg"], dtype=np.float64)


def _ambiguous(scene: Scene, rays: Rays, custom: Render, reference: Render,
               rows: np.ndarray, band: float) -> np.ndarray:
    """For disagreeing rays ``rows``: is each within the ambiguity band?"""
    centers, radii = sphere_arrays(scene)
    o = rays.origins[rows].astype(np.float64)
    d = rays.directions[rows].astype(np.float64)
    result = np.zeros(len(rows), dtype=bool)
    d_len = np.linalg.norm(d, axis=1)
    for side in (custom, reference):
        idx = side.hits.index[rows]
        for k in np.unique(idx[idx >= 0]):
            sel = idx == k
            c, r = centers[k].astype(np.float64), float(radii[k])
            result[sel] |= _line_distance_gap(o[sel], d[sel], c, r) <= band
            f_len = np.linalg.norm(o[sel] - c, axis=1)
            t_near = _near_root64(o[sel], d[sel], c, r, rays.t_min)
            result[sel] |= np.abs(t_near - rays.t_min) * d_len[sel] <= band * f_len
    both = (custom.hits.index[rows] >= 0) & (reference.hits.index[rows] >= 0)
    if both.any():
        sub = np.flatnonzero(both)
        t_a = np.empty(len(sub))
        t_b = np.empty(len(sub))
        for out, side in ((t_a, custom), (t_b, reference)):
            idx = side.hits.index[rows][sub]
            for k in np.unique(idx):
                sel = idx == k
                out[sel] = _near_root64(o[sub][sel], d[sub][sel], centers[k].astype(np.float64),
                                        float(radii[k]), rays.t_min)
        result[sub] |= np.abs(t_a - t_b) <= band * np.maximum(t_a, t_b)
    return result


def compare_hits(scene: Scene, rays: Rays, custom: Render, reference: Render) -> HitComparison:
    band = scene.gate["ambiguity_band"]
    hit_c, hit_r = custom.hits.hit, reference.hits.hit
    ray_class = np.full(len(rays), AGREE_MISS, dtype=np.int8)
    same = hit_c & hit_r & (custom.hits.index == reference.hits.index)
    ray_class[same] = AGREE_HIT
    ray_class[hit_c & ~hit_r] = CUSTOM_ONLY
    ray_class[~hit_c & hit_r] = REFERENCE_ONLY
    ray_class[hit_c & hit_r & ~same] = WRONG_SPHERE
    disagree = np.flatnonzero(ray_class >= CUSTOM_ONLY)
    if disagree.size:
        ray_class[disagree[_ambiguous(scene, rays, custom, reference, disagree, band)]] = AMBIGUOUS

    t_c = np.asarray(custom.hits.t_param, dtype=np.float64)
    t_r = np.asarray(reference.hits.t_param, dtype=np.float64)
    t_rel_err = np.zeros(len(rays))
    with np.errstate(invalid="ignore", divide="ignore"):
        t_rel_err[same] = np.abs(t_c[same] - t_r[same]) / np.abs(t_r[same])
    normal_err = np.zeros(len(rays))
    if custom.surface is not None and reference.surface is not None:
        n_c, n_r = custom.surface.n_world[same], reference.surface.n_world[same]
        normal_err[same] = np.arctan2(np.linalg.norm(np.cross(n_c, n_r), axis=1), np.einsum("ij,ij->i", n_c, n_r))

    errs = t_rel_err[same]
    count = len(rays)
    metrics = {
        "rays": count,
        "hits_reference": int(hit_r.sum()),
        "hits_custom": int(hit_c.sum()),
        "hit_mismatch": int(np.isin(ray_class, (CUSTOM_ONLY, REFERENCE_ONLY)).sum()),
        "index_mismatch": int((ray_class == WRONG_SPHERE).sum()),
        "ambiguous": int((ray_class == AMBIGUOUS).sum()),
        "ambiguous_fraction": float((ray_class == AMBIGUOUS).sum() / count),
        "nonfinite_t": int((hit_c & ~np.isfinite(t_c)).sum()),
        "t_rel_err_max": _reduce(np.max, errs),
        "t_rel_err_p99": _reduce(lambda e: np.percentile(e, 99), errs),
        "t_rel_err_mean": _reduce(np.mean, errs),
    }
    if custom.surface is not None:
        metrics["normal_err_max_rad"] = _reduce(np.max, normal_err[same])
    return HitComparison(ray_class, t_rel_err, normal_err, metrics)


def _reduce(fn, values: np.ndarray) -> float:
    """A statistic that lets NaN through (a NaN must fail the gate), 0 when empty."""
    return float(fn(values)) if values.size else 0.0
