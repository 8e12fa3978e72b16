"""Hit-by-hit comparison of the custom renderer and Mitsuba on the same rays,
with the exact oracle as judge (three-way arbitration).

Each side is classified against the oracle (:mod:`harness.compare.classify`);
then each ray gets one class of :data:`CLASSES`. Where the two sides disagree
the oracle decides who is wrong: ``custom wrong``, ``reference wrong`` (Mitsuba
is wrong, which never fails a scene), ``both wrong``, or ``ambiguous`` (within
the band, where float inputs can tip the answer either way). The custom side is
also judged where both agree: agreeing on a wrong answer is still wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.compare.classify import AMBIGUOUS as LABEL_AMBIGUOUS
from harness.compare.classify import Classification
from harness.compare.judge import judge, oracle_for, p99, statistic
from harness.oracle import OracleResult
from harness.rays import Rays
from harness.records import Hits, Render
from harness.scene import Scene

AGREE_MISS, AGREE_HIT, CUSTOM_WRONG, REFERENCE_WRONG, BOTH_WRONG, AMBIGUOUS = range(6)
CLASSES = {
    AGREE_MISS: "both miss",
    AGREE_HIT: "same sphere",
    CUSTOM_WRONG: "custom wrong",
    REFERENCE_WRONG: "Mitsuba wrong",
    BOTH_WRONG: "both wrong",
    AMBIGUOUS: "ambiguous (within the band)",
}
REFERENCE_PRECISION = "f32"
"""Mitsuba's llvm and scalar variants return float32 ``t``."""


@dataclass(frozen=True)
class HitComparison:
    ray_class: np.ndarray
    """(N,) one of the class codes above."""
    t_rel_err: np.ndarray
    """(N,) |t_custom - t_exact| / t_exact where the custom side hits the exact sphere, else 0."""
    custom: Classification
    reference: Classification
    oracle: OracleResult
    metrics: dict[str, float]


def arbitrate(custom: Classification, reference: Classification, same_answer: np.ndarray,
              reference_hit: np.ndarray) -> np.ndarray:
    """One class per ray from the two sides' verdicts against the oracle."""
    c_wrong, r_wrong = custom.wrong, reference.wrong
    ray_class = np.where(reference_hit, AGREE_HIT, AGREE_MISS).astype(np.int8)
    # Neither side wrong, yet they differ (or one is judged ambiguous): within the band.
    either_ambiguous = (custom.label == LABEL_AMBIGUOUS) | (reference.label == LABEL_AMBIGUOUS)
    ray_class[~same_answer | either_ambiguous] = AMBIGUOUS
    ray_class[c_wrong & ~r_wrong] = CUSTOM_WRONG
    ray_class[~c_wrong & r_wrong] = REFERENCE_WRONG
    ray_class[c_wrong & r_wrong] = BOTH_WRONG
    return ray_class


def compare_hits(scene: Scene, rays: Rays, custom: Render, reference: Render, clock=None) -> HitComparison:
    """``clock``: an optional :class:`harness.run.StageClock` that times the oracle apart."""
    band_ulps = scene.gate["ambiguity_band_ulps"]
    query = rays.against(*scene.sphere_arrays())
    if clock is not None:
        clock.start("oracle")
    oracle = oracle_for(query)
    if clock is not None:
        clock.stop()
    judged = judge(query, custom.hits, oracle, band_ulps=band_ulps)
    judged_custom = judged.classification
    judged_reference = judge(query, Hits(reference.hits.t_param.astype(np.float32), reference.hits.index), oracle,
                             precision=REFERENCE_PRECISION, band_ulps=band_ulps).classification
    same_answer = custom.hits.index == reference.hits.index
    ray_class = arbitrate(judged_custom, judged_reference, same_answer, reference.hits.hit)

    t_c = np.asarray(custom.hits.t_param, dtype=np.float64)
    t_r = np.asarray(reference.hits.t_param, dtype=np.float64)
    exact_sphere = judged.same_sphere
    t_rel_err = np.where(exact_sphere, judged.rel_err, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        both_same = same_answer & custom.hits.hit
        vs_reference = np.abs(t_c[both_same] - t_r[both_same]) / np.abs(t_r[both_same])

    count = len(rays)
    errs = t_rel_err[exact_sphere]
    metrics = {
        "rays": count,
        "hits_exact": int((oracle.index >= 0).sum()),
        "hits_custom": int(custom.hits.hit.sum()),
        "hits_reference": int(reference.hits.hit.sum()),
        "custom_wrong": int(judged_custom.wrong.sum()),
        "reference_wrong": int(judged_reference.wrong.sum()),
        "both_wrong": int((ray_class == BOTH_WRONG).sum()),
        "ambiguous": int((ray_class == AMBIGUOUS).sum()),
        "ambiguous_fraction": float((ray_class == AMBIGUOUS).sum() / count),
        "oracle_fallback_rays": oracle.fallback_rays,
        "nonfinite_t": int((custom.hits.hit & ~np.isfinite(t_c)).sum()),
        "t_rel_err_max": statistic(np.max, errs),
        "t_rel_err_p99": p99(errs),
        "t_rel_err_mean": statistic(np.mean, errs),
        "t_ulp_err_max": statistic(np.max, judged_custom.ulp_error[exact_sphere]),
        "t_ulp_err_median": statistic(np.median, judged_custom.ulp_error[exact_sphere]),
        "reference_t_ulp_err_max": statistic(np.nanmax, judged_reference.ulp_error),
        "t_rel_err_vs_reference_max": statistic(np.max, vs_reference),
    }
    metrics.update({f"custom {k}": v for k, v in judged_custom.counts().items() if k != "correct"})
    metrics.update({f"Mitsuba {k}": v for k, v in judged_reference.counts().items() if k != "correct"})
    if custom.surface is not None and reference.surface is not None:
        n_c, n_r = custom.surface.n_world[both_same], reference.surface.n_world[both_same]
        angle = np.arctan2(np.linalg.norm(np.cross(n_c, n_r), axis=1), np.einsum("ij,ij->i", n_c, n_r))
        metrics["normal_err_max_rad"] = statistic(np.max, angle)
    return HitComparison(ray_class, t_rel_err, judged_custom, judged_reference, oracle, metrics)
