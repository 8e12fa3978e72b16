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

from harness.blocks import blocks, image_tiles
from harness.compare.classify import AMBIGUOUS as LABEL_AMBIGUOUS
from harness.compare.classify import NONFINITE, OUT_OF_CONTRACT, SILHOUETTE, Classification
from harness.compare.diagnose import Diagnosis, diagnoses_of, diagnosis_counts, examples, first_examples
from harness.compare.judge import TILE_RAYS, Judgement, judge_in_tiles, p99, statistic
from harness.errors import ReferenceStoreError
from harness.oracle import OracleResult
from harness.rays import Rays, primary_rays
from harness.records import LABELS, Hits, Render
from harness.scene import Scene
from harness.store import ReferenceRows, reference_path, refresh_command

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
Measured: Mitsuba is wrong on 0 of the 408,336 primary rays of the 19 shipped scenes, and its entrants
(``mitsuba-llvm``, ``mitsuba-scalar``) on 0 of the 10^4 rays of every stiff family but ``float32_limits``,
whose scales of 1e-30 and 1e18 lie outside what a scene may hold (harness/stiff/thresholds.toml: a
``wrong_fraction_max`` of 2e-4 is the calibration's margin of 2 rays over 0 wrong). 1 % is fifty times that
margin, and far below what an edited file shows: hit layers that say "all miss" are wrong on nearly every ray
that hits, a camera off by one pixel on a sphere's rim (about 4 % of the pixels of a 100-pixel disc). The
share is of the rays either side hits, so that a small sphere in a wide sky is not diluted by misses."""


class HitTally:
    """What the metrics, the diagnoses, the examples and the reference's trust check reduce of the judged rays,
    joinable across tiles of rays (:meth:`join`): counts summed, maxima of the tiles' maxima, the ``t`` errors
    at exact hits kept (their percentiles need every one) and the first examples of each class, so that a
    query judged in tiles gives the numbers of one judged whole."""

    def __init__(self):
        self.counts: dict[str, int] = {}
        self.maxima: dict[str, list[float]] = {}
        self.t_rel_err: list[np.ndarray] = []
        """Per tile, the relative ``t`` errors where the custom side hits the exact sphere."""
        self.t_ulp_err: list[np.ndarray] = []
        """Per tile, the ulp errors there."""
        self.found: dict[str, list[dict]] = {"custom": [], "reference": []}
        self.diagnosis_counts: dict[str, int] = {}
        self.interval: tuple[float, float] | None = None
        """The rays' ``(tmin, tmax)``: the diagnoses' texts name them."""
        self.normals_from_entrant: int | None = None
        """None where the scene needs no surface; else 1 where the entrant returned its own normals."""
        self.width = 1

    def count(self, name: str, value) -> None:
        self.counts[name] = self.counts.get(name, 0) + int(value)

    def maximum(self, name: str, value: float) -> None:
        self.maxima.setdefault(name, []).append(value)

    def join(self, other: HitTally) -> None:
        """Add ``other``'s rays, which follow this tally's."""
        for name, value in other.counts.items():
            self.count(name, value)
        for name, values in other.maxima.items():
            self.maxima.setdefault(name, []).extend(values)
        self.t_rel_err += other.t_rel_err
        self.t_ulp_err += other.t_ulp_err
        for side, found in other.found.items():
            self.found[side] += found
        for name, value in other.diagnosis_counts.items():
            self.diagnosis_counts[name] = self.diagnosis_counts.get(name, 0) + value
        self.interval = self.interval or other.interval
        if other.normals_from_entrant is not None:
            self.normals_from_entrant = other.normals_from_entrant
        self.width = other.width

    def _max(self, name: str) -> float:
        # np.max keeps a NaN wherever it lies; every tile's value is >= 0 (0 where it has none).
        return float(np.max(self.maxima[name]))

    def metrics(self) -> dict[str, float]:
        c = self.counts
        errs = np.concatenate(self.t_rel_err)
        ulps = np.concatenate(self.t_ulp_err)
        metrics = {
            "rays": c["rays"],
            "hits_exact": c["hits_exact"],
            "hits_custom": c["hits_custom"],
            "hits_reference": c["hits_reference"],
            "custom_wrong": c["custom_wrong"],
            "contract_violations": c["contract_violations"],
            "reference_wrong": c["reference_wrong"],
            "both_wrong": c["both_wrong"],
            "ambiguous": c["ambiguous"],
            "ambiguous_fraction": float(c["ambiguous"] / c["rays"]),
            # Maxima of the tiles' maxima (each 0 where it has none, and every value >= 0): the whole query's.
            "silhouette_ulps": max(self.maxima["silhouette_ulps"]),
            "oracle_fallback_rays": c["oracle_fallback_rays"],
            "nonfinite_t": c["nonfinite_t"],
            "t_rel_err_max": statistic(np.max, errs),
            "t_rel_err_p99": p99(errs),
            "t_rel_err_mean": statistic(np.mean, errs),
            "t_ulp_err_max": statistic(np.max, ulps),
            "t_ulp_err_median": statistic(np.median, ulps),
            "reference_t_ulp_err_max": max(self.maxima["reference_t_ulp_err_max"]),
            "t_rel_err_vs_reference_max": self._max("t_rel_err_vs_reference_max"),
        }
        metrics.update({f"custom {k}": c[f"custom {k}"] for k in LABELS if k != "correct"})
        metrics.update({f"Mitsuba {k}": c[f"Mitsuba {k}"] for k in LABELS if k != "correct"})
        if self.normals_from_entrant is not None:
            metrics["normals_from_entrant"] = self.normals_from_entrant
            metrics["normal_err_max_rad"] = self._max("normal_err_max_rad")
            if "normal_err_vs_reference_max_rad" in self.maxima:
                metrics["normal_err_vs_reference_max_rad"] = self._max("normal_err_vs_reference_max_rad")
        return metrics

    def diagnoses(self) -> list[Diagnosis]:
        return diagnoses_of(self.diagnosis_counts, *self.interval)

    def examples(self, side: str) -> list[dict]:
        """The first examples of each class of ``side`` (``custom`` or ``reference``), with their pixels;
        Mitsuba's classes prefixed ``Mitsuba:``."""
        out = [dict(e) for e in first_examples(self.found[side])]  # copies: each call gives the same
        for example in out:
            example["row"], example["col"] = divmod(example["ray"], self.width)
            if side == "reference":
                example["class"] = f"Mitsuba: {example['class']}"
        return out


@dataclass(frozen=True)
class HitComparison:
    ray_class: np.ndarray
    """(N,) one of the class codes above."""
    t_rel_err: np.ndarray
    """(N,) |t_custom - t_exact| / t_exact where the custom side hits the exact sphere, else 0."""
    custom: Classification
    """The custom side's verdicts: ``label`` and ``ulp_error`` per ray (``in_band`` and ``silhouette_ulps``
    None: reduced tile by tile, not held for every ray)."""
    reference: Classification
    """Mitsuba's verdicts: ``label`` per ray (the other fields None, as above)."""
    oracle: OracleResult
    tally: HitTally
    """What the numbers below come from; :meth:`HitTally.join` adds a later tile's."""
    normal_err: np.ndarray | None = None
    """(N,) angle (rad) between the entrant's normal and the exact one where it hits the exact sphere, NaN
    elsewhere; None where the scene needs no surface (the report's per-pixel verdict and inspector)."""

    @property
    def metrics(self) -> dict[str, float]:
        return self.tally.metrics()

    @property
    def diagnoses(self) -> list[Diagnosis]:
        """What the custom side's errors say (:mod:`harness.compare.diagnose`)."""
        return self.tally.diagnoses()

    @property
    def examples(self) -> list[dict]:
        """The custom side's first rays of each error class, with the pixel (``row``, ``col``) each belongs to."""
        return self.tally.examples("custom")

    @property
    def reference_examples(self) -> list[dict]:
        """Mitsuba's first rays of each error class (``class`` prefixed ``Mitsuba:``), with their pixels."""
        return self.tally.examples("reference")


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


def compare_hits(scene: Scene, rays: Rays, custom: Render, reference: Render, *, precision: str,
                 thresholds: dict[str, float], clock=None, tile_rays: int = TILE_RAYS,
                 first_ray: int = 0) -> HitComparison:
    """Judge both sides' hits on ``rays``: the custom side in ``precision`` with ``thresholds`` (that class's,
    the scene's overrides applied), Mitsuba in float32, :data:`TILE_RAYS` rays at a time. ``clock``: an
    optional :class:`harness.run_tiles.StageClock` that times the oracle apart. ``first_ray``: where ``rays`` are
    a tile of the image's rays, the number of its first (examples name their rays and pixels in the image)."""
    tolerances = {"band_ulps": thresholds["ambiguity_band_ulps"], "silhouette_ulps": thresholds["silhouette_ulps_max"]}
    query = rays.against(*scene.sphere_arrays())
    tally = HitTally()
    tally.width, tally.interval = scene.camera.width, (query.tmin, query.tmax)

    def each_tile(rows, sub, oracle, judged):
        for name, side in judged.items():
            tally.found[name] += [{**e, "ray": e["ray"] + rows.start + first_ray} for e in examples(sub, side, oracle)]
        tally.maximum("silhouette_ulps",
                      statistic(np.nanmax, np.abs(judged["custom"].classification.silhouette_ulps)))
        tally.maximum("reference_t_ulp_err_max", statistic(np.nanmax, judged["reference"].classification.ulp_error))
        if custom.surface is None:
            return {}
        normal_err = np.full(len(sub), np.nan)
        mine = judged["custom"]
        normal_err[mine.same_sphere] = normal_errors(sub, mine, oracle, custom.surface.n_world[rows])
        return {"normal_err": normal_err}

    # Mitsuba's t is judged as stored (float32 values, held in float64) in float32: REFERENCE_PRECISION, not its
    # type, sets the class. Only what the metrics, the diagnoses and the report read is kept for every ray; the
    # rest (both sides' band flags and silhouette distances, Mitsuba's t errors) is reduced tile by tile above.
    oracle, sides, per_ray = judge_in_tiles(query, {"custom": (custom.hits, precision),
                                                    "reference": (reference.hits, REFERENCE_PRECISION)},
                                            **tolerances, tile_rays=tile_rays, clock=clock, each_tile=each_tile,
                                            keep={"custom": ("label", "ulp_error", "rel_err", "same_sphere"),
                                                  "reference": ("label",)})
    judged, reference_judgement = sides["custom"], sides["reference"]
    judged_custom = judged.classification
    judged_reference = reference_judgement.classification
    same_answer = custom.hits.index == reference.hits.index
    ray_class = arbitrate(judged_custom, judged_reference, same_answer, reference.hits.hit)

    exact_sphere = judged.same_sphere
    # The judgement's own array, its NaN off the exact sphere set to 0 (what the report's map shows): no second
    # per-ray array. What reads it later (the diagnoses) reads only the exact sphere's rays.
    t_rel_err = judged.rel_err
    t_rel_err[~exact_sphere] = 0.0
    both_same = same_answer & custom.hits.hit
    t_c = np.asarray(custom.hits.t_param[both_same], dtype=np.float64)  # the rows first: no float64 copy of all
    t_r = np.asarray(reference.hits.t_param[both_same], dtype=np.float64)
    # No errstate: a stored reference's hit t is finite and > 0 (reference_content.check_content), so the division
    # is by a positive number and a non-finite custom t gives inf or NaN without a warning.
    tally.maximum("t_rel_err_vs_reference_max", statistic(np.max, np.abs(t_c - t_r) / np.abs(t_r)))

    contract = np.isin(judged_custom.label, (NONFINITE, OUT_OF_CONTRACT))
    for name, value in (
            ("rays", len(rays)),
            ("hits_exact", (oracle.index >= 0).sum()),
            ("hits_custom", custom.hits.hit.sum()),
            ("hits_reference", reference.hits.hit.sum()),
            ("custom_wrong", (judged_custom.wrong & ~contract).sum()),
            ("contract_violations", contract.sum()),
            ("reference_wrong", judged_reference.wrong.sum()),
            ("both_wrong", (ray_class == BOTH_WRONG).sum()),
            ("ambiguous", (ray_class == AMBIGUOUS).sum()),
            ("oracle_fallback_rays", oracle.fallback_rays),
            ("nonfinite_t", (custom.hits.hit & ~np.isfinite(custom.hits.t_param)).sum()),
            # The rays check_reference_trust weighs Mitsuba's errors against: those it or the oracle hits.
            ("trust_considered", ((oracle.index >= 0) | reference.hits.hit).sum())):
        tally.count(name, value)
    for prefix, classification in (("custom", judged_custom), ("Mitsuba", judged_reference)):
        for k, v in classification.counts().items():
            tally.count(f"{prefix} {k}", v)
    tally.t_rel_err.append(t_rel_err[exact_sphere])
    tally.t_ulp_err.append(judged_custom.ulp_error[exact_sphere])
    normal_err = None
    if custom.surface is not None:
        tally.normals_from_entrant = int(custom.hits.n_world is not None)
        normal_err = per_ray["normal_err"]
        tally.maximum("normal_err_max_rad", statistic(np.max, normal_err[judged.same_sphere]))
        if reference.surface is not None:
            # The maximum over tiles of rows (np.max keeps a NaN): the same value, with a tile's temporaries.
            rows = np.flatnonzero(both_same)
            for part in blocks(len(rows), block=tile_rays):
                tally.maximum("normal_err_vs_reference_max_rad", statistic(
                    np.max, _angle(custom.surface.n_world[rows[part]], reference.surface.n_world[rows[part]])))
    tally.diagnosis_counts = diagnosis_counts(query, judged, oracle)
    return HitComparison(ray_class, t_rel_err, judged_custom, judged_reference, oracle, tally, normal_err)


def check_reference_trust(scene: Scene, wrong: int, considered: int, fix: str | None = None) -> None:
    """Refuse the stored reference of ``scene`` (:class:`ReferenceStoreError`, exit code 2) when the oracle
    contradicts its hits on ``wrong`` rays (its verdicts in float32, :data:`REFERENCE_PRECISION`), more than
    :data:`REFERENCE_WRONG_SHARE_MAX` of the ``considered`` rays that it or the oracle hits (a
    :class:`HitTally`'s ``reference_wrong`` and ``trust_considered``). ``fix``: what to do (default: re-render
    it)."""
    if wrong and wrong > REFERENCE_WRONG_SHARE_MAX * considered:
        raise ReferenceStoreError(
            reference_path(scene),
            f"hit.index, hit.t: untrustworthy reference: the exact oracle contradicts Mitsuba's hits on {wrong} "
            f"of the {considered} rays that either hits ({wrong / max(considered, 1):.1%}; at most "
            f"{REFERENCE_WRONG_SHARE_MAX:.0%} allowed, harness.compare.hits.REFERENCE_WRONG_SHARE_MAX)",
            fix or f"re-render it: run `{refresh_command(scene)}`")


class TrustTally:
    """:func:`check_reference_trust` of a reference of ``scene`` over tiles of its primary rays (:meth:`add`
    a tile's hits), with the float32 tolerances of the scene: what ``harness reference`` checks before it
    stores what Mitsuba rendered, and ``--check`` of what is stored (``harness run`` checks the verdicts it
    computes anyway)."""

    def __init__(self, scene: Scene):
        self.scene, self.wrong, self.considered = scene, 0, 0
        self.spheres = scene.sphere_arrays()

    def add(self, rows: slice, hits: Hits) -> None:
        """The reference's hits of image rows ``rows``."""
        query = primary_rays(self.scene.camera, rows).against(*self.spheres)
        gates = self.scene.gates[REFERENCE_PRECISION]
        oracle, judged, _ = judge_in_tiles(query, {"reference": (hits, REFERENCE_PRECISION)},
                                           band_ulps=gates["ambiguity_band_ulps"],
                                           silhouette_ulps=gates["silhouette_ulps_max"])
        self.wrong += int(judged["reference"].classification.wrong.sum())
        self.considered += int(((oracle.index >= 0) | hits.hit).sum())

    def check(self, fix: str | None = None) -> None:
        check_reference_trust(self.scene, self.wrong, self.considered, fix)


def trusted_reference(scene: Scene, reference: Render | ReferenceRows, fix: str | None = None) -> None:
    """:class:`TrustTally` of a whole reference, a render or a stored one (:func:`harness.store.open_reference`),
    a tile of image rows at a time (:data:`harness.blocks.TILE_PIXELS`)."""
    tally, width = TrustTally(scene), scene.camera.width
    for rows in image_tiles(scene.camera.height, width):
        if isinstance(reference, ReferenceRows):
            hits = reference.rows(rows).hits
        else:
            rays = slice(rows.start * width, rows.stop * width)
            hits = Hits(reference.hits.t_param[rays], reference.hits.index[rays])
        tally.add(rows, hits)
    tally.check(fix)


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
    return _angle(n_world[rows], exact_normals(query, oracle, rows))  # _angle works in float64 itself


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (rad) between the rows of ``a`` and ``b``, in float64 whatever their precision."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
