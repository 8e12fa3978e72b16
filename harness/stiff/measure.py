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
from harness.stiff.families import FAMILIES, Case, generate
from harness.stiff.stability import Cell, StabilityResult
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
    total, label)`` is called after each family."""
    families = list(FAMILIES) if families is None else families
    cells: dict[tuple[str, str], Cell] = {}
    seconds = {"oracle": 0.0, **{e.name: 0.0 for e in entrants}}
    ulps: dict[tuple[str, str], list[np.ndarray]] = {}
    rels: dict[tuple[str, str], list[np.ndarray]] = {}
    for done, family in enumerate(families):
        if on_progress:
            on_progress(done, len(families), family)
        for case in generate(family, seed=seed, n_rays=n_rays):
            start = time.perf_counter()
            oracle = oracle_for(case.query)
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
                classification, rel, cell.precision = judged.classification, judged.accurate_rel_err, judged.precision
                for label, count in classification.counts().items():
                    cell.counts[label] = cell.counts.get(label, 0) + count
                sweep.wrong.append(int(classification.wrong.sum()))
                sweep.ambiguous.append(int((classification.label == LABELS.index("ambiguous")).sum()))
                sweep.rel_err_median.append(float(np.median(rel)) if rel.size else float("nan"))
                sweep.rel_err_max.append(float(np.max(rel)) if rel.size else float("nan"))
                ulps.setdefault((entrant.name, family), []).append(
                    classification.ulp_error[np.isfinite(classification.ulp_error) & ~classification.in_band])
                rels.setdefault((entrant.name, family), []).append(rel)
                cell.in_band += int(classification.in_band.sum())
    if on_progress:
        on_progress(len(families), len(families), "done")
    for key, parts in ulps.items():
        values = np.concatenate(parts)
        if values.size:
            cell = cells[key]
            cell.ulp_median, cell.ulp_p99, cell.ulp_max = (
                float(np.median(values)), float(np.percentile(values, 99)), float(values.max()))
    for key, parts in rels.items():
        values = np.concatenate(parts)
        if values.size:
            cell = cells[key]
            cell.rel_median, cell.rel_p99, cell.rel_max = (
                float(np.median(values)), float(np.percentile(values, 99)), float(values.max()))
    return StabilityResult(seed, n_rays, families, [e.name for e in entrants], cells, seconds)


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
