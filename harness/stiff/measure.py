"""Stability measurement: entrants x stiff families, judged by the exact oracle.

For every case of every family (:mod:`harness.stiff.families`) the oracle is
computed once; each entrant's answer is classified against it
(:mod:`harness.compare.classify`). A cell (entrant, family) keeps the counts
of each class, the ulp error statistics of ``t`` on the rays where entrant and
oracle hit the same sphere, and the same per sweep value, for the plots.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from harness.compare.classify import ERRORS, FALSE_HIT, FALSE_MISS, LABELS, classify
from harness.compare.hits import precision_of
from harness.custom.intersect import Intersector
from harness.errors import PluginError
from harness.oracle import exact_intersect
from harness.stiff.families import FAMILIES, Case, generate

DEFAULT_RAYS = 10_000
DEFAULT_SEED = 0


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
    """Ulp error statistics of t, over rays hitting the exact sphere outside the band."""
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


def _judge_case(entrant: Intersector, case: Case, oracle):
    try:
        t, index = entrant(case.origins, case.directions, case.centers, case.radii, case.tmin, case.tmax)
    except PluginError as e:
        return None, str(e)
    t, index = np.asarray(t), np.asarray(index)
    precision = precision_of(t)
    judged = classify(t, index, oracle, case.origins, case.directions, case.centers, case.radii, case.tmin,
                      precision=precision)
    same = np.isfinite(judged.ulp_error) & ~judged.in_band
    exact = oracle.t_float64[same]
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(t[same].astype(np.float64) - exact) / np.abs(exact)
    return (judged, rel, precision), ""


def measure(entrants: list[Intersector], families: list[str] | None = None, *,
            seed: int = DEFAULT_SEED, n_rays: int = DEFAULT_RAYS, on_progress=None) -> StabilityResult:
    """Run every entrant through every family (default: all); ``on_progress(done,
    total, label)`` is called after each family."""
    families = list(FAMILIES) if families is None else families
    cells: dict[tuple[str, str], Cell] = {}
    seconds = {"oracle": 0.0, **{e.name: 0.0 for e in entrants}}
    ulps: dict[tuple[str, str], list[np.ndarray]] = {}
    for done, family in enumerate(families):
        if on_progress:
            on_progress(done, len(families), family)
        for case in generate(family, seed=seed, n_rays=n_rays):
            start = time.perf_counter()
            oracle = exact_intersect(case.origins, case.directions, case.centers, case.radii, case.tmin, case.tmax)
            seconds["oracle"] += time.perf_counter() - start
            for entrant in entrants:
                cell = cells.setdefault((entrant.name, family), Cell(entrant.name, family, ""))
                start = time.perf_counter()
                judged, crash = _judge_case(entrant, case, oracle)
                seconds[entrant.name] += time.perf_counter() - start
                n = len(case.origins)
                cell.rays += n
                sweep = cell.sweep
                sweep.parameter.append(case.parameter)
                sweep.rays.append(n)
                if judged is None:
                    cell.crashed = cell.crashed or crash
                    cell.counts["non-finite"] = cell.counts.get("non-finite", 0) + n
                    sweep.wrong.append(n)
                    sweep.ambiguous.append(0)
                    sweep.rel_err_median.append(float("nan"))
                    sweep.rel_err_max.append(float("nan"))
                    continue
                classification, rel, cell.precision = judged
                for label, count in classification.counts().items():
                    cell.counts[label] = cell.counts.get(label, 0) + count
                sweep.wrong.append(int(classification.wrong.sum()))
                sweep.ambiguous.append(int((classification.label == LABELS.index("ambiguous")).sum()))
                sweep.rel_err_median.append(float(np.median(rel)) if rel.size else float("nan"))
                sweep.rel_err_max.append(float(np.max(rel)) if rel.size else float("nan"))
                ulps.setdefault((entrant.name, family), []).append(
                    classification.ulp_error[np.isfinite(classification.ulp_error) & ~classification.in_band])
                cell.in_band += int(classification.in_band.sum())
    if on_progress:
        on_progress(len(families), len(families), "done")
    for key, parts in ulps.items():
        values = np.concatenate(parts)
        if values.size:
            cell = cells[key]
            cell.ulp_median, cell.ulp_p99, cell.ulp_max = (
                float(np.median(values)), float(np.percentile(values, 99)), float(values.max()))
    return StabilityResult(seed, n_rays, families, [e.name for e in entrants], cells, seconds)
