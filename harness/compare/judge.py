"""One entrant's answer to a query, judged against the exact oracle: the one
judging function of the scene comparison (:mod:`harness.compare.hits`), the
sweep (:mod:`harness.sweep`) and the stiff measurement
(:mod:`harness.stiff.measure`).

The verdict per ray comes from :func:`harness.compare.classify.classify`; the
accuracy of ``t`` is its relative error against the exact root,
``|t - t_exact| / |t_exact|``, on the rays where the entrant hits the exact
sphere (NaN elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.blocks import blocks
from harness.compare.classify import DEFAULT_BAND_ULPS, DEFAULT_SILHOUETTE_ULPS, Classification, classify
from harness.oracle import OracleResult, exact_intersect
from harness.records import Hits, Query
from harness.records import t_precision as precision_of


def oracle_for(query: Query) -> OracleResult:
    """The exact answer to ``query``: computed once, then every entrant's answer is judged against it."""
    return exact_intersect(query.origins, query.directions, query.centers, query.radii, query.tmin, query.tmax)


def statistic(fn, values: np.ndarray) -> float:
    """``fn`` of ``values`` as a float that lets NaN through (a NaN must fail the gate); 0 when empty."""
    values = np.asarray(values)
    if values.size == 0 or (fn is np.nanmax and np.isnan(values).all()):
        return 0.0
    return float(fn(values))


def p99(values: np.ndarray) -> float:
    """The 99th percentile (linear interpolation), 0 when empty: the accuracy statistic that the gate and the
    sweep report."""
    return statistic(lambda v: np.percentile(v, 99), values)


@dataclass(frozen=True)
class Judgement:
    """One entrant's answer to one query against the exact oracle."""

    hits: Hits
    """The answer as given (its ``t`` in the entrant's precision)."""
    classification: Classification
    precision: str
    rel_err: np.ndarray
    """(N,) float64 relative ``t`` error against the exact root where the entrant hits the exact sphere
    (inf or NaN where its ``t`` is not finite), NaN elsewhere."""
    same_sphere: np.ndarray
    """(N,) bool: the entrant hits the sphere the oracle hits."""

    @property
    def wrong(self) -> np.ndarray:
        return self.classification.wrong

    @property
    def t_rel_err_p99(self) -> float:
        """99th percentile of the relative ``t`` error over the rays that hit the exact sphere."""
        return p99(self.rel_err[self.same_sphere])

    @property
    def accurate_rel_err(self) -> np.ndarray:
        """The relative ``t`` error where it is well conditioned: the exact sphere with a finite ``t``, outside
        the ambiguity band (grazing rays and roots next to the origin left out)."""
        c = self.classification
        return self.rel_err[np.isfinite(c.ulp_error) & ~c.in_band]


def t_rel_error(hits: Hits, oracle: OracleResult) -> tuple[np.ndarray, np.ndarray]:
    """``(rel_err, same_sphere)`` of an answer against ``oracle``: (N,) float64 ``|t - t_exact| / |t_exact|``
    where ``hits`` names the sphere the oracle hits (inf or NaN where its ``t`` is not finite), NaN elsewhere;
    and (N,) bool, where it does. No classification: what the accuracy of ``t`` needs, and no more."""
    index = np.asarray(hits.index)
    same = (index >= 0) & (index == oracle.index)
    rel_err = np.full(len(index), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.asarray(hits.t_param, dtype=np.float64)[same]
        exact = oracle.t_float64[same]
        rel_err[same] = np.abs(t - exact) / np.abs(exact)
    return rel_err, same


def judge(query: Query, hits: Hits, oracle: OracleResult, *, precision: str | None = None,
          band_ulps: float = DEFAULT_BAND_ULPS, silhouette_ulps: float = DEFAULT_SILHOUETTE_ULPS) -> Judgement:
    """Judge ``hits``, an entrant's answer to ``query``, against ``oracle`` (:func:`oracle_for` of the same
    query). ``precision``: the entrant's class ('f32' or 'f64'; default: that of its ``t``)."""
    precision = precision or precision_of(hits.t_param)
    classification = classify(hits.t_param, hits.index, oracle, query.origins, query.directions, query.centers,
                              query.radii, query.tmin, query.tmax, precision=precision, band_ulps=band_ulps,
                              silhouette_ulps=silhouette_ulps)
    rel_err, same = t_rel_error(hits, oracle)
    return Judgement(hits, classification, precision, rel_err, same)


TILE_RAYS = 1 << 18
"""Rays judged at a time by :func:`judge_in_tiles`: the oracle's and the classification's float64 temporaries
(about 400 bytes a ray) stay those of a tile, about 0.1 GB, whatever the image; only the per-ray answers are
kept for the whole query. Every verdict is per ray, so the answers are the same bits as in one pass. (Measured
at 2048 x 1536 pixels: the judge as fast as with tiles of 2^20 rays, 223 MiB above its start, not 639.)"""

FIELDS = ("label", "ulp_error", "in_band", "silhouette_ulps", "rel_err", "same_sphere")
"""The per-ray fields of a :class:`Judgement` (its classification's four, then its own two)."""


class _PerRay:
    """A query's per-ray answers, filled tile by tile into arrays made on first use: no list of tiles to join,
    so no second copy, and nothing of a tile kept beyond its answers."""

    def __init__(self, n: int):
        self.n, self.arrays = n, {}

    def put(self, name: str, rows: slice, values) -> None:
        values = np.asarray(values)
        if name not in self.arrays:
            self.arrays[name] = np.empty(self.n, dtype=values.dtype)
        self.arrays[name][rows] = values

    def get(self, name: str) -> np.ndarray | None:
        return self.arrays.get(name)


def judge_in_tiles(query: Query, answers: dict[str, tuple[Hits, str]], *, band_ulps: float = DEFAULT_BAND_ULPS,
                   silhouette_ulps: float = DEFAULT_SILHOUETTE_ULPS, tile_rays: int = TILE_RAYS, clock=None,
                   each_tile=None, keep: dict[str, tuple[str, ...]] | None = None,
                   ) -> tuple[OracleResult, dict[str, Judgement], dict[str, np.ndarray]]:
    """The oracle for ``query`` and each of ``answers`` (``{name: (hits, precision)}``) judged against it, as
    :func:`oracle_for` and :func:`judge` on the whole query give them, :data:`TILE_RAYS` rays at a time.
    ``clock``: an optional :class:`harness.run_tiles.StageClock` that times the oracle apart. ``each_tile(rows, sub,
    oracle, judged)``: more per-ray arrays from each tile (``{name: (tile,) array}``), returned joined as the
    third value; it sees every field of the tile's judgements (their hits without the entrant's normals).
    ``keep``: by answer, which of :data:`FIELDS` its returned judgement holds for the whole query (default:
    all); the others are None, and never held whole (a caller that reduces them tile by tile in ``each_tile``
    saves their memory). The oracle result keeps the query's rays as given (its pair queries promote the rows
    they read); its silhouette geometry is computed again where asked, not kept."""
    out, fallback_rays, last = _PerRay(len(query)), 0, None
    kept = {name: (keep or {}).get(name, FIELDS) for name in answers}
    for rows in blocks(len(query), block=tile_rays):
        sub = Query(query.origins[rows], query.directions[rows], query.centers, query.radii, query.tmin, query.tmax)
        if clock is not None:
            clock.start("oracle")
        last = oracle_for(sub)
        if clock is not None:
            clock.stop()
        judged = {}
        for name, (hits, precision) in answers.items():
            mine = Hits(hits.t_param[rows], hits.index[rows])  # the entrant's normals: judged apart (hits.py)
            judged[name] = judge(sub, mine, last, precision=precision, band_ulps=band_ulps,
                                 silhouette_ulps=silhouette_ulps)
            for field in kept[name]:
                source = judged[name] if field in ("rel_err", "same_sphere") else judged[name].classification
                out.put(f"{name} {field}", rows, getattr(source, field))
        for key, values in (each_tile(rows, sub, last, judged) if each_tile else {}).items():
            out.put(f"extra {key}", rows, values)
        for field in ("index", "t_float32", "t_float64", "valid_ray"):
            out.put(field, rows, getattr(last, field))
        fallback_rays += last.fallback_rays
    oracle = OracleResult(
        index=out.get("index"), t_float32=out.get("t_float32"), t_float64=out.get("t_float64"),
        valid_ray=out.get("valid_ray"), valid_sphere=last.valid_sphere, fallback_rays=fallback_rays,
        origins=query.origins, directions=query.directions, centers=last.centers, radii=last.radii,
        far_gaps=last.far_gaps)
    judgements = {name: Judgement(hits, Classification(*(out.get(f"{name} {f}") for f in FIELDS[:4])),
                                  judged[name].precision, out.get(f"{name} rel_err"), out.get(f"{name} same_sphere"))
                  for name, (hits, _) in answers.items()}
    extra = {key[len("extra "):]: values for key, values in out.arrays.items() if key.startswith("extra ")}
    return oracle, judgements, extra
