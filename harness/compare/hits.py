"""Hit-by-hit comparison of the custom renderer and Mitsuba on the same rays,
with the exact oracle as judge (three-way arbitration).

Each side is classified against the oracle (:mod:`harness.compare.classify`);
then each ray gets one class of :data:`CLASSES`. Where the two sides disagree
the oracle decides who is wrong: ``custom wrong``, ``reference wrong`` (Mitsuba
is wrong, which never fails a scene), ``both wrong``, or ``ambiguous`` (within
the band, where float inputs can tip the answer either way, or within the
silhouette limit). The custom side is also judged where both agree: agreeing on
a wrong answer is still wrong. Each side is judged in its own precision class.

A reference that the oracle contradicts on more than
:data:`REFERENCE_WRONG_SHARE_MAX` of the rays that either hits is refused as
untrustworthy (:func:`check_reference_trust`): Mitsuba errs at a few
silhouettes, not on whole spheres, so such a file was edited or rendered from
something else, and judging against it would pass anything.

Normals are judged against the exact normal at the exact hit point
(``(o + t_exact d - c) / r`` in float64), not against Mitsuba's float32 one, so
that a float64 entrant is measured, not Mitsuba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.compare.classify import AMBIGUOUS as LABEL_AMBIGUOUS
from harness.compare.classify import NONFINITE, OUT_OF_CONTRACT, SILHOUETTE, Classification
from harness.compare.diagnose import Diagnosis, diagnose, examples
from harness.compare.judge import Judgement, judge, oracle_for, p99, statistic
from harness.errors import ReferenceStoreError
from harness.oracle import OracleResult
from harness.rays import Rays, primary_rays
from harness.records import Hits, Query, Render
from harness.scene import Scene
from harness.store import reference_path, refresh_command

AGREE_MISS, AGREE_HIT, CUSTOM_WRONG, REFERENCE_WRONG, BOTH_WRONG, AMBIGUOUS = range(6)
CLASSES = {
    AGREE_MISS: "both miss",
    AGREE_HIT: "same sphere",
    CUSTOM_WRONG: "custom wrong",
    REFERENCE_WRONG: "Mitsuba wrong",
    BOTH_WRONG: "both wrong",
    AMBIGUOUS: "ambiguous (band or silhouette)",
}
REFERENCE_PRECISION = "f32"
"""Mitsuba's llvm and scalar variants return float32 ``t``."""
REFERENCE_WRONG_SHARE_MAX = 0.01
"""The largest share of the rays that Mitsuba or the oracle hits on which the oracle may contradict a stored
reference (outside the band and the silhouette limit) before the reference is refused as untrustworthy.
Measured: Mitsuba is wrong on 0 of the 389,136 primary rays of the 18 shipped scenes, and its entrants
(``mitsuba-llvm``, ``mitsuba-scalar``) on 0 of the 10^4 rays of every stiff family but ``float32_limits``,
whose scales of 1e-30 and 1e18 lie outside what a scene may hold (harness/stiff/thresholds.toml: a
``wrong_fraction_max`` of 2e-4 is the calibration's margin of 2 rays over 0 wrong). 1 % is fifty times that
margin, and far below what an edited file shows: hit layers that say "all miss" are wrong on nearly every ray
that hits, a camera off by one pixel on a sphere's rim (about 4 % of the pixels of a 100-pixel disc). The
share is of the rays either side hits, so that a small sphere in a wide sky is not diluted by misses."""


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
    diagnoses: list[Diagnosis]
    """What the custom side's errors say (:mod:`harness.compare.diagnose`)."""
    examples: list[dict]
    """The custom side's first rays of each error class, with the pixel (``row``, ``col``) each belongs to."""
    reference_examples: list[dict]
    """Mitsuba's first rays of each error class (``class`` prefixed ``Mitsuba:``), with their pixels."""
    normal_err: np.ndarray | None = None
    """(N,) angle (rad) between the entrant's normal and the exact one where it hits the exact sphere, NaN
    elsewhere; None where the scene needs no surface (the report's per-pixel verdict and inspector)."""


def arbitrate(custom: Classification, reference: Classification, same_answer: np.ndarray,
              reference_hit: np.ndarray) -> np.ndarray:
    """One class per ray from the two sides' verdicts against the oracle."""
    c_wrong, r_wrong = custom.wrong, reference.wrong
    ray_class = np.where(reference_hit, AGREE_HIT, AGREE_MISS).astype(np.int8)
    # Neither side wrong, yet they differ (or one is judged ambiguous): within the band.
    either_ambiguous = (np.isin(custom.label, (LABEL_AMBIGUOUS, SILHOUETTE))
                        | np.isin(reference.label, (LABEL_AMBIGUOUS, SILHOUETTE)))
    ray_class[~same_answer | either_ambiguous] = AMBIGUOUS
    ray_class[c_wrong & ~r_wrong] = CUSTOM_WRONG
    ray_class[~c_wrong & r_wrong] = REFERENCE_WRONG
    ray_class[c_wrong & r_wrong] = BOTH_WRONG
    return ray_class


TILE_RAYS = 1 << 20
"""Rays judged at a time by :func:`compare_hits`: the oracle's and the classification's float64 temporaries
(about 400 bytes a ray) stay those of a tile, about 0.4 GB, whatever the image; only the per-ray answers are
kept for the whole image. Every verdict is per ray, so the answers are the same bits as in one pass."""


class _PerRay:
    """The whole query's per-ray answers, filled tile by tile into arrays made on first use: no list of tiles to
    join, so no second copy, and nothing of a tile kept beyond its answers."""

    def __init__(self, n: int):
        self.n, self.arrays = n, {}
        self.fallback_rays = 0

    def put(self, name: str, rows: slice, values) -> None:
        values = np.asarray(values)
        if name not in self.arrays:
            self.arrays[name] = np.empty(self.n, dtype=values.dtype)
        self.arrays[name][rows] = values

    def __getitem__(self, name: str) -> np.ndarray:
        return self.arrays[name]


_CLASSIFICATION = ("label", "ulp_error", "in_band", "silhouette_ulps")


def _judge_tile(query: Query, custom: Render, reference: Render, rows: slice, precision: str,
                tolerances: dict[str, float], out: _PerRay, clock) -> OracleResult:
    """Judge the rays ``rows`` of ``query`` and put the answers into ``out``: the oracle's, both sides'
    judgements and the custom normals' errors. Returns the tile's oracle result (for its spheres' fields)."""
    sub = Query(query.origins[rows], query.directions[rows], query.centers, query.radii, query.tmin, query.tmax)
    if clock is not None:
        clock.start("oracle")
    oracle = oracle_for(sub)
    if clock is not None:
        clock.stop()
    n_world = custom.hits.n_world
    mine = Hits(custom.hits.t_param[rows], custom.hits.index[rows], None if n_world is None else n_world[rows])
    theirs = Hits(reference.hits.t_param[rows].astype(np.float32), reference.hits.index[rows])
    for side, hits, side_precision in (("custom", mine, precision), ("reference", theirs, REFERENCE_PRECISION)):
        judged = judge(sub, hits, oracle, precision=side_precision, **tolerances)
        for field in _CLASSIFICATION:
            out.put(f"{side} {field}", rows, getattr(judged.classification, field))
        out.put(f"{side} rel_err", rows, judged.rel_err)
        out.put(f"{side} same_sphere", rows, judged.same_sphere)
        if side == "custom" and custom.surface is not None:
            normal_err = np.full(len(sub), np.nan)
            normal_err[judged.same_sphere] = normal_errors(sub, judged, oracle, custom.surface.n_world[rows])
            out.put("normal_err", rows, normal_err)
    for field in ("index", "t_float32", "t_float64", "valid_ray"):
        out.put(field, rows, getattr(oracle, field))
    gap, distance = oracle.geometry_at(np.asarray(oracle.index))  # kept from the root pass where it can be
    out.put("gap", rows, gap)
    out.put("distance", rows, distance)
    out.fallback_rays += oracle.fallback_rays
    return oracle


def _judgement(out: _PerRay, side: str, hits: Hits, precision: str) -> Judgement:
    classification = Classification(*(out[f"{side} {field}"] for field in _CLASSIFICATION))
    return Judgement(hits, classification, precision, out[f"{side} rel_err"], out[f"{side} same_sphere"])


def compare_hits(scene: Scene, rays: Rays, custom: Render, reference: Render, *, precision: str,
                 thresholds: dict[str, float], clock=None, tile_rays: int = TILE_RAYS) -> HitComparison:
    """Judge both sides' hits on ``rays``: the custom side in ``precision`` with ``thresholds`` (that class's,
    the scene's overrides applied), Mitsuba in float32, :data:`TILE_RAYS` rays at a time. ``clock``: an
    optional :class:`harness.run.StageClock` that times the oracle apart."""
    tolerances = {"band_ulps": thresholds["ambiguity_band_ulps"], "silhouette_ulps": thresholds["silhouette_ulps_max"]}
    query = rays.against(*scene.sphere_arrays())
    out = _PerRay(len(query))
    for start in range(0, max(len(query), 1), tile_rays):
        last = _judge_tile(query, custom, reference, slice(start, start + tile_rays), precision, tolerances, out, clock)
    oracle = OracleResult(
        index=out["index"], t_float32=out["t_float32"], t_float64=out["t_float64"], valid_ray=out["valid_ray"],
        valid_sphere=last.valid_sphere, fallback_rays=out.fallback_rays, origins=query.origins,
        directions=query.directions, centers=last.centers, radii=last.radii, far_gaps=last.far_gaps,
        known_at_index=(out["index"] >= 0, out["gap"], out["distance"]))
    judged = _judgement(out, "custom", custom.hits, precision)
    judged_custom = judged.classification
    reference_judgement = _judgement(out, "reference", Hits(reference.hits.t_param.astype(np.float32),
                                                            reference.hits.index), REFERENCE_PRECISION)
    judged_reference = reference_judgement.classification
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
    contract = np.isin(judged_custom.label, (NONFINITE, OUT_OF_CONTRACT))
    metrics = {
        "rays": count,
        "hits_exact": int((oracle.index >= 0).sum()),
        "hits_custom": int(custom.hits.hit.sum()),
        "hits_reference": int(reference.hits.hit.sum()),
        "custom_wrong": int((judged_custom.wrong & ~contract).sum()),
        "contract_violations": int(contract.sum()),
        "reference_wrong": int(judged_reference.wrong.sum()),
        "both_wrong": int((ray_class == BOTH_WRONG).sum()),
        "ambiguous": int((ray_class == AMBIGUOUS).sum()),
        "ambiguous_fraction": float((ray_class == AMBIGUOUS).sum() / count),
        "silhouette_ulps": statistic(np.nanmax, np.abs(judged_custom.silhouette_ulps)),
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
    normal_err = None
    if custom.surface is not None:
        metrics["normals_from_entrant"] = int(custom.hits.n_world is not None)
        normal_err = out["normal_err"]
        metrics["normal_err_max_rad"] = statistic(np.max, normal_err[judged.same_sphere])
        if reference.surface is not None:
            metrics["normal_err_vs_reference_max_rad"] = statistic(
                np.max, _angle(custom.surface.n_world[both_same], reference.surface.n_world[both_same]))
    first = examples(query, judged, oracle)
    theirs = examples(query, reference_judgement, oracle)
    for example in first + theirs:
        example["row"], example["col"] = divmod(example["ray"], scene.camera.width)
    for example in theirs:
        example["class"] = f"Mitsuba: {example['class']}"
    return HitComparison(ray_class, t_rel_err, judged_custom, judged_reference, oracle, metrics,
                         diagnose(query, judged, oracle), first, theirs, normal_err)


def judge_reference(query, reference: Render, oracle: OracleResult, tolerances: dict[str, float]) -> Judgement:
    """Mitsuba's stored hits judged against ``oracle`` in float32 (:data:`REFERENCE_PRECISION`), with
    ``tolerances`` (``band_ulps``, ``silhouette_ulps``)."""
    return judge(query, Hits(reference.hits.t_param.astype(np.float32), reference.hits.index), oracle,
                 precision=REFERENCE_PRECISION, **tolerances)


def check_reference_trust(scene: Scene, reference: Render, judged: Classification, oracle: OracleResult,
                          fix: str | None = None) -> None:
    """Refuse the stored reference of ``scene`` (:class:`ReferenceStoreError`, exit code 2) when the oracle
    contradicts its hits (``judged``: :func:`judge_reference`'s verdicts) on more than
    :data:`REFERENCE_WRONG_SHARE_MAX` of the rays that it or the oracle hits. ``fix``: what to do (default:
    re-render it)."""
    wrong = int(judged.wrong.sum())
    considered = int(((oracle.index >= 0) | reference.hits.hit).sum())
    if wrong and wrong > REFERENCE_WRONG_SHARE_MAX * considered:
        raise ReferenceStoreError(
            reference_path(scene),
            f"hit.index, hit.t: untrustworthy reference: the exact oracle contradicts Mitsuba's hits on {wrong} "
            f"of the {considered} rays that either hits ({wrong / max(considered, 1):.1%}; at most "
            f"{REFERENCE_WRONG_SHARE_MAX:.0%} allowed, harness.compare.hits.REFERENCE_WRONG_SHARE_MAX)",
            fix or f"re-render it: run `{refresh_command(scene)}`")


def trusted_reference(scene: Scene, reference: Render, fix: str | None = None) -> None:
    """:func:`check_reference_trust` of a loaded reference on the scene's primary rays, with the float32
    tolerances of the scene (what ``harness reference --check`` runs; ``harness run`` checks the verdicts
    it computes anyway)."""
    query = primary_rays(scene.camera).against(*scene.sphere_arrays())
    oracle = oracle_for(query)
    gates = scene.gates[REFERENCE_PRECISION]
    judged = judge_reference(query, reference, oracle, {"band_ulps": gates["ambiguity_band_ulps"],
                                                        "silhouette_ulps": gates["silhouette_ulps_max"]})
    check_reference_trust(scene, reference, judged.classification, oracle, fix)


def exact_normals(query, oracle: OracleResult, rows: np.ndarray) -> np.ndarray:
    """(len(rows), 3) outward unit normals at the exact hit points of ``rows`` (rays the oracle hits):
    ``(o + t_exact d - c) / r``, in float64 from the correctly rounded root."""
    o = query.origins[rows].astype(np.float64)
    d = query.directions[rows].astype(np.float64)
    k = oracle.index[rows]
    c = np.asarray(query.centers, dtype=np.float64)[k]
    n = o + oracle.t_float64[rows, None] * d - c
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def normal_errors(query, judged: Judgement, oracle: OracleResult, n_world: np.ndarray) -> np.ndarray:
    """Angles (rad) between the entrant's normals ``n_world`` (N, 3) and the exact ones, on the rays where it
    hits the exact sphere."""
    rows = np.flatnonzero(judged.same_sphere)
    return _angle(np.asarray(n_world, dtype=np.float64)[rows], exact_normals(query, oracle, rows))


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (rad) between the rows of ``a`` and ``b``, in float64 whatever their precision."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
