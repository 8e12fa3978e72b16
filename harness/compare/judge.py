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


def judge(query: Query, hits: Hits, oracle: OracleResult, *, precision: str | None = None,
          band_ulps: float = DEFAULT_BAND_ULPS, silhouette_ulps: float = DEFAULT_SILHOUETTE_ULPS) -> Judgement:
    """Judge ``hits``, an entrant's answer to ``query``, against ``oracle`` (:func:`oracle_for` of the same
    query). ``precision``: the entrant's class ('f32' or 'f64'; default: that of its ``t``)."""
    precision = precision or precision_of(hits.t_param)
    classification = classify(hits.t_param, hits.index, oracle, query.origins, query.directions, query.centers,
                              query.radii, query.tmin, query.tmax, precision=precision, band_ulps=band_ulps,
                              silhouette_ulps=silhouette_ulps)
    index = np.asarray(hits.index)
    same = (index >= 0) & (index == oracle.index)
    rel_err = np.full(len(index), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.asarray(hits.t_param, dtype=np.float64)[same]
        exact = oracle.t_float64[same]
        rel_err[same] = np.abs(t - exact) / np.abs(exact)
    return Judgement(hits, classification, precision, rel_err, same)
