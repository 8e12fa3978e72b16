"""Stability measurement: entrants x stiff families, judged by the exact oracle.

For every case of every family (:mod:`harness.stiff.families`) the oracle is
computed once; each entrant's answer is judged against it
(:func:`harness.compare.judge.judge`). A cell (entrant, family) keeps the counts
of each class, the ulp error statistics of ``t`` on the rays where entrant and
oracle hit the same sphere, and the same per sweep value, for the plots.
"""

from __future__ import annotations

import time

import numpy as np

from harness.compare.judge import Judgement, judge, oracle_for
from harness.entrants import Intersector
from harness.errors import PluginError
from harness.records import LABELS
from harness.results import StiffOutcome
from harness.stiff.envelopes import check_envelopes, envelope_records, load_required
from harness.stiff.families import FAMILIES, Case, iter_cases
from harness.stiff.stability import Cell, OrderStatistics, StabilityResult
from harness.stiff.thresholds import check, load_thresholds

DEFAULT_RAYS = 10_000
DEFAULT_SEED = 0


def _judge_case(entrant: Intersector, case: Case, oracle) -> tuple[Judgement | None, str]:
    """``entrant``'s answer to ``case`` judged, or None and the error of a plugin that broke its contract."""
    query = case.query
    try:
        hits = query.answer(entrant)
    except PluginError as e:
        return None, str(e)
    return judge(query, hits, oracle, precision=entrant.precision_of(hits.t_param)), ""


def measure(entrants: list[Intersector], families: list[str] | None = None, *,
            seed: int = DEFAULT_SEED, n_rays: int = DEFAULT_RAYS, on_progress=None) -> StabilityResult:
    """Run every entrant through every family (default: all); ``on_progress(done,
    total, label)`` is called after each family. The rays come in batches
    (:func:`harness.stiff.families.iter_cases`) and every statistic is accumulated
    (:class:`harness.stiff.stability.OrderStatistics`), so memory is bounded whatever ``n_rays``."""
    families = list(FAMILIES) if families is None else families
    cells: dict[tuple[str, str], Cell] = {}
    seconds = {"oracle": 0.0, **{e.name: 0.0 for e in entrants}}
    ulps: dict[tuple[str, str], OrderStatistics] = {}
    rels: dict[tuple[str, str], OrderStatistics] = {}
    for done, family in enumerate(families):
        if on_progress:
            on_progress(done, len(families), family)
        sweeps: dict[tuple[str, int], _SweepValue] = {}
        for position, case in iter_cases(family, seed=seed, n_rays=n_rays):
            start = time.perf_counter()
            oracle = oracle_for(case.query)
            seconds["oracle"] += time.perf_counter() - start
            for entrant in entrants:
                key = (entrant.name, family)
                cell = cells.setdefault(key, Cell(entrant.name, family, ""))
                start = time.perf_counter()
                judged, crash = _judge_case(entrant, case, oracle)
                seconds[entrant.name] += time.perf_counter() - start
                n = len(case.origins)
                cell.rays += n
                value = sweeps.setdefault((entrant.name, position), _SweepValue(case.parameter))
                value.rays += n
                if judged is None:
                    cell.crashed = cell.crashed or crash
                    cell.counts["non-finite"] = cell.counts.get("non-finite", 0) + n
                    value.wrong += n
                    value.crashed = True
                    continue
                classification, rel, cell.precision = judged.classification, judged.accurate_rel_err, judged.precision
                for label, count in classification.counts().items():
                    cell.counts[label] = cell.counts.get(label, 0) + count
                value.wrong += int(classification.wrong.sum())
                value.ambiguous += int((classification.label == LABELS.index("ambiguous")).sum())
                value.rel.add(rel)
                ulps.setdefault(key, OrderStatistics()).add(
                    classification.ulp_error[np.isfinite(classification.ulp_error) & ~classification.in_band])
                rels.setdefault(key, OrderStatistics()).add(rel)
                cell.in_band += int(classification.in_band.sum())
        for (name, _), value in sorted(sweeps.items(), key=lambda item: item[0][1]):
            value.append_to(cells[(name, family)].sweep)
    if on_progress:
        on_progress(len(families), len(families), "done")
    for key, stats in ulps.items():
        if stats.count:
            cells[key].ulp_median, cells[key].ulp_p99, cells[key].ulp_max = (
                stats.quantile(0.5), stats.quantile(0.99), stats.maximum())
    for key, stats in rels.items():
        if stats.count:
            cells[key].rel_median, cells[key].rel_p99, cells[key].rel_max = (
                stats.quantile(0.5), stats.quantile(0.99), stats.maximum())
    return StabilityResult(seed, n_rays, families, [e.name for e in entrants], cells, seconds)


class _SweepValue:
    """One sweep value's counts over its batches, for one entrant."""

    def __init__(self, parameter: float):
        self.parameter, self.rays, self.wrong, self.ambiguous, self.crashed = parameter, 0, 0, 0, False
        self.rel = OrderStatistics()

    def append_to(self, sweep) -> None:
        sweep.parameter.append(self.parameter)
        sweep.rays.append(self.rays)
        sweep.wrong.append(self.wrong)
        sweep.ambiguous.append(self.ambiguous)
        # A value on which the entrant crashed has no error to show (as when it crashed on the only batch).
        shown = self.rel.count and not self.crashed
        sweep.rel_err_median.append(self.rel.quantile(0.5) if shown else float("nan"))
        sweep.rel_err_max.append(self.rel.maximum() if shown else float("nan"))


def stiff_stage(entrants: list[Intersector], families: list[str] | None = None, seed: int | None = None,
                rays: int | None = None, on_progress=None, expect=None) -> StiffOutcome:
    """Entrants through the stiff families, checked against their calibrated thresholds or the required
    envelopes. ``expect(entrant, family)``: a project's :class:`~harness.project.Expectation` for that family,
    or None; an expected failure outside the envelope is ``xfail``, one inside it ``xpass`` (a failure: the
    expectation is out of date)."""
    result = measure(entrants, families, seed=DEFAULT_SEED if seed is None else seed,
                     n_rays=DEFAULT_RAYS if rays is None else rays, on_progress=on_progress)
    return outcome_of(result, entrants, expect)


def outcome_of(result: StabilityResult, entrants: list[Intersector], expect=None) -> StiffOutcome:
    """The measurement ``result`` of ``entrants`` checked against their calibrated thresholds or the
    required envelopes, with the expectations of ``expect`` (:func:`stiff_stage`); shared by a fanned-out
    stage (:mod:`harness.fanout`), which measures the families on a cluster and judges here."""
    thresholds = load_thresholds()
    required = load_required()
    envelopes = check_envelopes(result, entrants, required, calibrated=set(thresholds))
    expected, surprises = [], []
    if expect is not None:
        outside = {(v.entrant, v.family) for v in envelopes}
        for entrant in entrants:
            for family in result.families:
                e = expect(entrant, family)
                if e is None or e.verdict != "fail":
                    continue
                record = {"entrant": entrant.name, "family": family, **e.record()}
                (expected if (entrant.name, family) in outside else surprises).append(record)
        waived = {(r["entrant"], r["family"]) for r in expected}
        envelopes = [v for v in envelopes if (v.entrant, v.family) not in waived]
    twins = {e.name: e.expect_as[0] for e in entrants if e.expect_as}
    return StiffOutcome(result, check(result, thresholds), thresholds, envelopes,
                        envelope_records(result, entrants, required), expected, surprises, twins)
