"""Per-ray verdicts of one entrant against the exact oracle.

Classes: ``correct``, ``false hit`` (hits, the exact ray misses), ``false
miss``, ``wrong sphere``, ``wrong root`` (the right sphere, but nearer to its
other root than to the exact one, the two roots lying apart), ``non-finite``
(NaN or inf ``t`` with a hit, or a NaN ``t`` anywhere), ``out of contract`` (a
hit whose finite ``t`` lies outside ``[tmin, tmax]``, or a miss whose ``t`` is
not ``inf``: what the intersector contract of :mod:`harness.entrants` rules
out), ``ambiguous`` and ``silhouette``. The last two are not errors.

Units: an *ulp* here is ``eps * (|o - c| + |o|)`` world units, ``eps`` the
entrant's machine epsilon (2^-23 or 2^-52): the rounding scale of the ray's and
the sphere's coordinates, which is what puts a ray-sphere answer in doubt.

The ambiguity band. With ``w = band_ulps`` ulps, a disagreement is
*ambiguous*, not an error, when for the sphere of either answer

* the exact ray passes within ``w`` of its silhouette (``|gap| <= w``, with
  the oracle's ``gap`` = distance of the centre from the line minus r, to a
  few ulps: :meth:`harness.oracle.exact.OracleResult.pair_geometry`);
* the origin lies within ``w`` of its surface (``| |o - c| - r | <= w``: an
  outward ray from a rounded surface point may have a genuine tiny root);
* two spheres' exact roots lie within ``w`` of each other along the ray
  (the roots from :func:`harness.oracle.sphere_roots`);
* or a root of either sphere lies within ``w`` of ``tmin`` or ``tmax`` along
  the ray (:func:`harness.oracle.root_pairs`): the end of the search interval
  then decides the answer in its last ulp.

The silhouette limit. Every hit/miss disagreement (a false hit, a false miss,
or a wrong sphere where one of the two is missed) records how far the exact
ray passes from the disputed sphere's silhouette, in ulps
(:attr:`Classification.silhouette_ulps`: negative inside, positive outside),
whatever the image size (for an origin at the centre, in ulps of the radius).
Beyond the band but within ``silhouette_ulps`` it is
a ``silhouette`` disagreement: a conservative form's choice (pbrt-v4's interval
test misses rays up to about 19 ulps inside by design), counted apart; deeper,
it stays a false hit or miss.

Only the topology (which sphere, which root) and the contract are judged
here; the accuracy of ``t`` is its error in ulps of the entrant's precision
against the correctly rounded exact root.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.oracle import OracleResult, root_pairs, sphere_roots
from harness.records import (  # noqa: F401  (the verdict vocabulary, re-exported for the judge's users)
    AMBIGUOUS,
    CORRECT,
    ERRORS,
    FALSE_HIT,
    FALSE_MISS,
    LABELS,
    NONFINITE,
    OUT_OF_CONTRACT,
    SILHOUETTE,
    WRONG_ROOT,
    WRONG_SPHERE,
)

DEFAULT_BAND_ULPS = 8.0
"""Width of the band in ulps of the coordinates: Mitsuba's and the RTG form's
silhouette error is about 2 ulps of |o - c|; 8 leaves a margin of four."""
DEFAULT_SILHOUETTE_ULPS = 32.0
"""The silhouette limit (``harness.gate``'s ``silhouette_ulps_max``)."""

EPS = {"f32": 2.0**-23, "f64": 2.0**-52}


@dataclass(frozen=True)
class Classification:
    label: np.ndarray
    """(N,) int8 class code."""
    ulp_error: np.ndarray
    """(N,) float64 |t - t_exact| in ulps of the entrant's precision where the
    entrant and the oracle hit the same sphere; NaN elsewhere."""
    in_band: np.ndarray
    """(N,) bool: the ray is inside the ambiguity band of the sphere of either
    answer, whether or not the answers differ. Its ``t`` is ill-conditioned
    (grazing, or a root next to the origin), so accuracy statistics leave it out."""
    silhouette_ulps: np.ndarray
    """(N,) float64 for the hit/miss disagreements labelled false hit, false miss or silhouette: how far the
    exact ray passes from the disputed sphere's silhouette, in ulps (module docstring), negative inside;
    NaN elsewhere."""

    def counts(self) -> dict[str, int]:
        return {name: int((self.label == code).sum()) for code, name in enumerate(LABELS)}

    @property
    def wrong(self) -> np.ndarray:
        return np.isin(self.label, ERRORS)


def ulp_distance(a: np.ndarray, b: np.ndarray, precision: str) -> np.ndarray:
    """Number of representable ``precision`` floats between ``a`` and ``b``
    (both rounded to it): 0 for equal values; NaN if either is not finite.
    Exact (integer arithmetic) up to 2^62, which float64 bit patterns reach:
    converting them to float64 first would round the count by up to 512."""
    dtype, itype = (np.float32, np.int32) if precision == "f32" else (np.float64, np.int64)
    a = np.asarray(a, dtype=dtype)
    b = np.asarray(b, dtype=dtype)

    def ordered(x):
        bits = x.view(itype).astype(np.int64)
        # Map the sign-magnitude bit pattern to a monotone integer line.
        return np.where(bits < 0, np.iinfo(itype).min - bits, bits)

    oa, ob = ordered(a), ordered(b)
    approx = np.abs(oa.astype(np.float64) - ob.astype(np.float64))
    with np.errstate(over="ignore"):
        exact = np.abs(oa - ob).astype(np.float64)  # wraps only where approx >= 2^63
    out = np.where(approx < 2.0**62, exact, approx)
    return np.where(np.isfinite(a) & np.isfinite(b), out, np.nan)


def ulp_unit(origins, centre_distance, precision: str) -> np.ndarray:
    """One ulp of the module docstring in world units, ``eps (|o - c| + |o|)``, from the oracle's ``|o - c|``
    (:meth:`OracleResult.geometry_at`: computed once there, not again per entrant): (N,) for one sphere per ray,
    or (N, M) from an (N, M) ``centre_distance``."""
    o = np.asarray(origins, dtype=np.float64)
    norm = np.linalg.norm(o, axis=1)
    centre_distance = np.asarray(centre_distance, dtype=np.float64)
    return EPS[precision] * (centre_distance + (norm[:, None] if centre_distance.ndim == 2 else norm))


class _Side:
    """One answer's sphere along each ray (the entrant's or the oracle's): the oracle's gap and centre distance
    there (:meth:`OracleResult.geometry_at`) and the ulp and band widths they give; NaN where it names none."""

    def __init__(self, which, oracle: OracleResult, origins, radii, precision: str, band_ulps: float):
        self.which = which
        self.gap, centre_distance = oracle.geometry_at(which)
        self.unit = ulp_unit(origins, centre_distance, precision)
        self.width = band_ulps * self.unit
        radius = np.full(len(which), np.nan)
        named = which >= 0
        radius[named] = radii[which[named]]
        # NaN where the side names no sphere: a comparison with NaN is False, and raises no flag.
        self.near_edge = (np.abs(self.gap) <= self.width) | (np.abs(centre_distance - radius) <= self.width)
        # The silhouette's own scale keeps the distance finite for an origin at the centre (|o - c| + |o| = 0).
        self.silhouette_unit = np.maximum(self.unit, EPS[precision] * radius)


def classify(t, index, oracle: OracleResult, origins, directions, centers, radii, tmin: float,
             tmax: float = np.inf, *, precision: str, band_ulps: float = DEFAULT_BAND_ULPS,
             silhouette_ulps: float = DEFAULT_SILHOUETTE_ULPS) -> Classification:
    """Judge one entrant's ``(t, index)`` for rays searched over ``[tmin, tmax]`` against ``oracle`` (computed
    for the same rays with the same ``precision``)."""
    t = np.asarray(t, dtype=np.float64)
    index = np.asarray(index, dtype=np.int64)
    n = len(t)
    label = np.full(n, CORRECT, dtype=np.int8)
    exact_index = oracle.index.astype(np.int64)
    entrant_hit, exact_hit = index >= 0, exact_index >= 0

    label[entrant_hit & ~exact_hit] = FALSE_HIT
    label[~entrant_hit & exact_hit] = FALSE_MISS
    label[entrant_hit & exact_hit & (index != exact_index)] = WRONG_SPHERE
    same = entrant_hit & exact_hit & (index == exact_index)

    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    # Only the pairs of each ray with the sphere of either answer: O(N), never (rays x spheres).
    mine, exact = (_Side(which, oracle, o, r, precision, band_ulps) for which in (index, exact_index))
    if same.any():
        # The other root of the same sphere: -2 b'/a - t_near (Vieta), in float64. Nearer to it than to the
        # exact root is the wrong root. A grazing ray whose two roots lie within the band of each other (2
        # sqrt(r^2 - h^2) <= w, h the line's distance from the centre) has a silhouette gap r - h <= w (r - h
        # = (r^2 - h^2) / (r + h) <= w^2 / 4 (r + h), and r - h <= r where r + h < w / 4): it is in the band,
        # so ambiguous below, whichever root it names.
        rows = np.flatnonzero(same)
        k = exact_index[same]
        f = o[same] - c[k]
        centre = -np.einsum("ij,ij->i", f, d[same]) / np.einsum("ij,ij->i", d[same], d[same])
        other = 2 * centre - oracle.t_float64[same]
        wrong_root = np.abs(t[same] - other) < np.abs(t[same] - oracle.t_float64[same])
        label[rows[wrong_root]] = WRONG_ROOT
    outside = entrant_hit & np.isfinite(t) & ~((t >= tmin) & (t <= tmax))  # a comparison with NaN raises no flag
    label[outside | (~entrant_hit & (t != np.inf))] = OUT_OF_CONTRACT
    label[(entrant_hit & ~np.isfinite(t)) | np.isnan(t)] = NONFINITE

    in_band = mine.near_edge | exact.near_edge
    disputed = np.flatnonzero(np.isin(label, ERRORS) & (label != NONFINITE) & (label != OUT_OF_CONTRACT))
    ambiguous = in_band[disputed]
    both = (index[disputed] >= 0) & (exact_index[disputed] >= 0) & (index[disputed] != exact_index[disputed])
    if both.any():
        sub = disputed[both]
        # Exact roots of the two spheres along the ray, from the oracle (never the entrant's own code).
        t_a = sphere_roots(o[sub], d[sub], c, r, tmin, index[sub])
        t_b = sphere_roots(o[sub], d[sub], c, r, tmin, exact_index[sub])
        tie_width = np.maximum(mine.width[sub], exact.width[sub])
        tie = np.abs(t_a - t_b) * np.linalg.norm(d[sub], axis=1) <= tie_width
        # Only the sphere in front can be excused by its edge: a hit the entrant claims before the exact one by
        # its own sphere's (a root next to the origin, a grazed silhouette); one behind it by the exact
        # sphere's alone (its hit may vanish with the last ulp), and, where the line misses the entrant's
        # sphere, by that one's too. A sphere grazed behind a sphere hit squarely excuses nothing.
        in_front = t[sub] < t_b
        behind = exact.near_edge[sub] & (np.isfinite(t_a) | mine.near_edge[sub])
        ambiguous[both] = tie | np.where(in_front, mine.near_edge[sub], behind)
    ends = [e for e in (tmin, tmax) if np.isfinite(e)]
    for side in (mine, exact) if ends else ():
        which = side.which
        rows = np.flatnonzero(~ambiguous & (which[disputed] >= 0))
        sub = disputed[rows]
        if sub.size == 0:
            continue
        # A root of either sphere within the band of tmin or tmax: the answer tips with the last ulp.
        roots = root_pairs(o[sub], d[sub], c, r, which[sub])
        length = np.linalg.norm(d[sub], axis=1)
        tol = side.width[sub]
        with np.errstate(invalid="ignore"):
            at_end = np.zeros(sub.size, dtype=bool)
            for root in roots:
                for end in ends:
                    at_end |= np.abs(root - end) * length <= tol
        ambiguous[rows[at_end]] = True
    label[disputed[ambiguous]] = AMBIGUOUS
    in_band[disputed[ambiguous]] = True

    silhouette = _silhouette_ulps(label, mine, exact, t, oracle.t_float64)
    shallow = np.isin(label, (FALSE_HIT, FALSE_MISS, WRONG_SPHERE)) & (np.abs(silhouette) <= silhouette_ulps)
    label[shallow] = SILHOUETTE
    silhouette[~np.isin(label, (FALSE_HIT, FALSE_MISS, SILHOUETTE))] = np.nan

    ulp = np.full(n, np.nan)
    ulp[same] = ulp_distance(t[same], oracle.t_rounded(precision)[same], precision)
    return Classification(label, ulp, in_band, silhouette)


def _silhouette_ulps(label, mine: _Side, exact: _Side, t: np.ndarray, t_exact: np.ndarray) -> np.ndarray:
    """(N,) signed distance of the exact ray from the disputed sphere's silhouette, in ulps: the entrant's
    sphere for a false hit, the oracle's for a false miss; for a wrong sphere, the entrant's where the hit it
    claims lies before the exact one, else the oracle's (the hit the entrant missed), and where the line also
    misses the entrant's sphere the farther of the two silhouettes (both errors need the excuse); NaN for
    every other ray."""
    out = np.full(len(label), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        for code, side in ((FALSE_HIT, mine), (FALSE_MISS, exact)):
            rows = np.flatnonzero(label == code)
            out[rows] = side.gap[rows] / side.silhouette_unit[rows]
        rows = np.flatnonzero(label == WRONG_SPHERE)
        ours, theirs = (side.gap[rows] / side.silhouette_unit[rows] for side in (mine, exact))
        # A negative gap: the line enters the sphere (harness.oracle.gaps).
        behind = np.where(ours < 0, theirs, np.where(np.abs(ours) >= np.abs(theirs), ours, theirs))
        out[rows] = np.where(t[rows] < t_exact[rows], ours, behind)
    return out
