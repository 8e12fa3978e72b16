"""The stiff stage's measurement as data: per (entrant, family) a :class:`Cell`
of class counts and ulp statistics, with a :class:`Sweep` per swept parameter
value for the plots; :class:`StabilityResult` holds them all.

Filled by :func:`harness.stiff.measure.measure`; checked by
:mod:`harness.stiff.thresholds`; drawn by :mod:`harness.report.stability`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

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
