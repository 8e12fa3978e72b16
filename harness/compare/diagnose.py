"""What a judged answer's errors say about the code behind it: named diagnoses of recognisable convention
errors, and the first examples of each error class (ray, returned values, exact values) for the report.

The diagnoses, each with the rays it rests on:

``behind origin``      hits with ``t < 0``: the near root taken without checking it against ``tmin``;
``below tmin``         hits with ``0 <= t < tmin``: roots below ``tmin`` accepted (``tmin`` ignored, or taken
                       as 0);
``beyond tmax``        hits with ``t > tmax``;
``finite t on a miss`` a miss must return ``t = inf``;
``non-finite t``       NaN or infinite ``t`` on a hit, or NaN anywhere;
``t is a distance``    on the rays that hit the right sphere, ``t / t_exact`` is ``|d|`` (not 1) on most of
                       them: ``t`` is measured along the normalized direction, where the contract wants the
                       parametric ``t`` of ``p = o + t d``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.compare.judge import Judgement
from harness.oracle import OracleResult
from harness.records import ERRORS, LABELS, NONFINITE, Query

DISTANCE_SHARE = 0.9
"""'t is a distance' when ``t / t_exact`` is ``|d|`` within 1e-3 on this share of the right-sphere hits (and
``|d|`` is not 1 there): a parametric ``t`` can match ``|d| t_exact`` only by accident."""
EXAMPLES_PER_CLASS = 3


@dataclass(frozen=True)
class Diagnosis:
    name: str
    rays: int
    text: str

    def record(self) -> dict:
        return {"name": self.name, "rays": self.rays, "text": self.text}


def diagnose(query: Query, judged: Judgement, oracle: OracleResult) -> list[Diagnosis]:
    """The diagnoses of the module docstring that ``judged`` (an answer to ``query``) shows."""
    return diagnoses_of(diagnosis_counts(query, judged, oracle), query.tmin, query.tmax)


DISTANCE_RAYS, DISTANCE_MATCHES = "t is a distance: rays", "t is a distance: matches"
"""The counts 't is a distance' is decided on: the right-sphere hits with a finite error, and those whose
``t / t_exact`` is ``|d|``."""


def diagnosis_counts(query: Query, judged: Judgement, oracle: OracleResult) -> dict[str, int]:
    """The rays each diagnosis of ``judged`` rests on, by name (:data:`DISTANCE_RAYS` and
    :data:`DISTANCE_MATCHES` for 't is a distance'): counts, so that the tiles of a query add up to it."""
    t = np.asarray(judged.hits.t_param)
    # float64 bounds, so that a float32 t is compared at full precision (numpy casts it a buffer at a time,
    # with no float64 copy of every t), not with bounds rounded to float32 (NEP 50).
    tmin, tmax = np.float64(query.tmin), np.float64(query.tmax)
    hit = np.asarray(judged.hits.index) >= 0
    # No errstate: comparisons and isfinite on NaN raise no floating-point warning. The "below tmin" mask is
    # empty when tmin <= 0 (no t satisfies 0 <= t < tmin), so it needs no guard.
    masks = {"behind origin": hit & (t < 0), "below tmin": hit & (t >= 0) & (t < tmin), "beyond tmax": hit & (t > tmax),
             "finite t on a miss": ~hit & np.isfinite(t),
             "non-finite t": np.isin(judged.classification.label, (NONFINITE,))}
    counts = {name: int(np.count_nonzero(mask)) for name, mask in masks.items()}
    counts[DISTANCE_RAYS], counts[DISTANCE_MATCHES] = _distance_counts(query, judged, oracle)
    return counts


def diagnoses_of(counts: dict[str, int], tmin: float, tmax: float) -> list[Diagnosis]:
    """The diagnoses that :func:`diagnosis_counts` (of rays on ``[tmin, tmax]``) show."""
    texts = {"behind origin": "{n} hits lie behind the ray origin (t < 0): the near root is taken without "
                              "checking it against tmin",
             "below tmin": f"{{n}} hits lie in [0, tmin): roots below tmin = {tmin:g} are accepted (tmin ignored, "
                           "or taken as 0)",
             "beyond tmax": f"{{n}} hits lie beyond tmax = {tmax:g}",
             "finite t on a miss": "{n} misses return a finite t (a miss returns t = inf)",
             "non-finite t": "{n} rays return NaN, or an infinite t with a hit"}
    out = [Diagnosis(name, counts[name], text.format(n=counts[name])) for name, text in texts.items() if counts[name]]
    rows, matches = counts[DISTANCE_RAYS], counts[DISTANCE_MATCHES]
    if rows and matches >= DISTANCE_SHARE * rows:
        out.append(Diagnosis("t is a distance", matches,
                             f"on {matches} of {rows} hits on the right sphere t = |d| t_exact: t is measured along "
                             "the normalized direction; return the parametric t = t_distance / |d| (p = o + t d)"))
    return out


def _distance_counts(query: Query, judged: Judgement, oracle: OracleResult) -> tuple[int, int]:
    rows = np.flatnonzero(judged.same_sphere & np.isfinite(judged.rel_err))
    if rows.size == 0:
        return 0, 0
    # The rows first, then float64: no float64 copy of every direction.
    length = np.linalg.norm(np.asarray(query.directions[rows], dtype=np.float64), axis=1)
    # No errstate: a finite rel_err = |t - t_exact| / |t_exact| means t and t_exact are finite and t_exact != 0,
    # so the division neither divides by zero nor is invalid. (The oracle's t is float64, so the ratio is too.)
    ratio = np.asarray(judged.hits.t_param[rows], dtype=np.float64) / oracle.t_float64[rows]
    telling = np.abs(length - 1) > 1e-3
    # Only telling rows (|d| not 1) can match, so the share test on matches also says most rows are telling.
    return int(rows.size), int(np.count_nonzero(telling & (np.abs(ratio / length - 1) < 1e-3)))


def examples(query: Query, judged: Judgement, oracle: OracleResult, *,
             per_class: int = EXAMPLES_PER_CLASS) -> list[dict]:
    """The first ``per_class`` rays of each error class: the ray (its index, origin, direction), what the
    entrant returned and what the oracle says."""
    label = judged.classification.label
    out = []
    for code in ERRORS:
        for i in np.flatnonzero(label == code)[:per_class]:
            out.append({
                "class": LABELS[code], "ray": int(i),
                "origin": [float(x) for x in query.origins[i]], "direction": [float(x) for x in query.directions[i]],
                "t": float(judged.hits.t_param[i]), "index": int(judged.hits.index[i]),
                "exact_t": float(oracle.t_float64[i]), "exact_index": int(oracle.index[i]),
                "silhouette_ulps": float(judged.classification.silhouette_ulps[i]),
            })
    return out


def first_examples(found: list[dict], per_class: int = EXAMPLES_PER_CLASS) -> list[dict]:
    """:func:`examples` of a whole query from those of its tiles, joined in ray order: the first ``per_class``
    of each error class, grouped by class in the order :func:`examples` gives them."""
    order = {LABELS[code]: k for k, code in enumerate(ERRORS)}
    taken: dict[str, int] = {}
    out = []
    for example in sorted(found, key=lambda e: (order[e["class"]], e["ray"])):
        if taken.setdefault(example["class"], 0) < per_class:
            taken[example["class"]] += 1
            out.append(example)
    return out
