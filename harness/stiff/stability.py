"""The stiff stage's measurement as data: per (entrant, family) a :class:`Cell`
of class counts and ulp statistics, with a :class:`Sweep` per swept parameter
value for the plots; :class:`StabilityResult` holds them all.

Filled by :func:`harness.stiff.measure.measure`; checked by
:mod:`harness.stiff.thresholds`; drawn by :mod:`harness.report.stability`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from harness.records import ERRORS, FALSE_HIT, FALSE_MISS, LABELS


@dataclass
class Sweep:
    """Per sweep value of one cell."""

    parameter: list[float] = field(default_factory=list)
    rays: list[int] = field(default_factory=list)
    wrong: list[int] = field(default_factory=list)
    """Rays classified as errors (outside the band)."""
    ambiguous: list[int] = field(default_factory=list)
    rel_err_median: list[float] = field(default_factory=list)
    """Median relative t error against the exact root (same sphere), NaN if none."""
    rel_err_max: list[float] = field(default_factory=list)


@dataclass
class Cell:
    entrant: str
    family: str
    precision: str
    rays: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    in_band: int = 0
    """Rays inside the ambiguity band (counted apart; left out of the ulp statistics)."""
    ulp_median: float = float("nan")
    ulp_p99: float = float("nan")
    ulp_max: float = float("nan")
    """Ulp error statistics of t (in the entrant's precision), over rays hitting the exact sphere outside the
    band."""
    rel_median: float = float("nan")
    rel_p99: float = float("nan")
    rel_max: float = float("nan")
    """The same rays' relative t error against the exact root: comparable across precisions."""
    crashed: str = ""
    """The exception an entrant raised on a case, if any (then its rays count as wrong)."""
    sweep: Sweep = field(default_factory=Sweep)

    @property
    def wrong(self) -> int:
        return sum(self.counts.get(LABELS[c], 0) for c in ERRORS)

    @property
    def wrong_fraction(self) -> float:
        return self.wrong / self.rays if self.rays else 0.0

    def percent(self, label: str) -> float:
        return 100.0 * self.counts.get(label, 0) / self.rays if self.rays else 0.0

    def record(self) -> dict:
        out = asdict(self)
        out["wrong"] = self.wrong
        out["false_hit_percent"] = self.percent(LABELS[FALSE_HIT])
        out["false_miss_percent"] = self.percent(LABELS[FALSE_MISS])
        return out


@dataclass
class StabilityResult:
    seed: int
    rays_per_family: int
    families: list[str]
    entrants: list[str]
    cells: dict[tuple[str, str], Cell]
    seconds: dict[str, float]

    def cell(self, entrant: str, family: str) -> Cell:
        return self.cells[(entrant, family)]


EXACT_VALUES_MAX = 1 << 22
"""Values an :class:`OrderStatistics` keeps exactly (32 MiB of float64): every count the stiff stage measures by
default (10^4 rays a family) and up to about 4 M rays a cell; past it, a histogram."""

BINS_PER_OCTAVE = 1024
"""Histogram bins per factor of 2: a quantile taken from it lies within a factor ``2^(1/2048)`` (0.034 %) of a
value of the right rank, far finer than the factors of 2 to 10 between the stiff thresholds' steps."""


class OrderStatistics:
    """Median, 99th percentile and maximum of a stream of non-negative values, in bounded memory. Exact (numpy's
    ``median`` and ``percentile``, linear interpolation) while at most :data:`EXACT_VALUES_MAX` values came in;
    past that, from a histogram of :data:`BINS_PER_OCTAVE` logarithmic bins per octave (zeros and infinities
    apart): the value of each quantile's rank to within a factor ``2^(1/2048)``. The maximum is always exact."""

    def __init__(self):
        self.count = 0
        self._parts: list[np.ndarray] = []
        self._keys = np.zeros(0, dtype=np.int64)
        self._counts = np.zeros(0, dtype=np.int64)
        self._zeros = 0
        self._max = -math.inf

    def add(self, values) -> None:
        values = np.asarray(values, dtype=np.float64).ravel()
        if values.size == 0:
            return
        if np.isnan(values).any() or (values < 0).any():
            raise ValueError("OrderStatistics: values must be non-negative numbers")
        self.count += values.size
        self._max = max(self._max, float(values.max()))
        if self._parts is not None:
            self._parts.append(values)
            if self.count <= EXACT_VALUES_MAX:
                return
            values, self._parts = np.concatenate(self._parts), None
        self._zeros += int(np.count_nonzero(values == 0))
        finite = values[(values > 0) & (values < np.inf)]
        merged = np.concatenate([self._keys, np.floor(np.log2(finite) * BINS_PER_OCTAVE).astype(np.int64)])
        weights = np.concatenate([self._counts, np.ones(finite.size, dtype=np.int64)])
        self._keys, inverse = np.unique(merged, return_inverse=True)
        self._counts = np.bincount(inverse, weights=weights).astype(np.int64)

    @property
    def exact(self) -> bool:
        return self._parts is not None

    def maximum(self) -> float:
        return self._max if self.count else math.nan

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (0.5: the median), NaN with no values."""
        if self.count == 0:
            return math.nan
        if self.exact:
            values = np.concatenate(self._parts)
            return float(np.median(values)) if q == 0.5 else float(np.percentile(values, 100 * q))
        rank = int(math.floor(q * (self.count - 1)))
        if rank < self._zeros:
            return 0.0
        cumulative = self._zeros + np.cumsum(self._counts)
        k = int(np.searchsorted(cumulative, rank, side="right"))
        if k >= len(self._keys):
            return math.inf
        return float(2.0 ** ((self._keys[k] + 0.5) / BINS_PER_OCTAVE))
def join(parts: list[StabilityResult], families: list[str]) -> StabilityResult:
    """One measurement from ``parts`` that measured the same entrants, seed and rays on disjoint families
    (one part per family, measured apart: :mod:`harness.fanout`), as one :func:`harness.stiff.measure.measure`
    of ``families`` would record it: the cells family by family in ``families``' order, each family's cells
    in the entrants' order, and the seconds added up."""
    first = parts[0]
    by_family = {family: part for part in parts for family in part.families}
    cells: dict[tuple[str, str], Cell] = {}
    for family in families:
        part = by_family[family]
        cells.update({key: cell for key, cell in part.cells.items() if key[1] == family})
    seconds: dict[str, float] = {}
    for part in parts:
        for key, value in part.seconds.items():
            seconds[key] = seconds.get(key, 0.0) + value
    return StabilityResult(first.seed, first.rays_per_family, list(families), list(first.entrants), cells, seconds)
