"""Every traced ray judged: the shadow and secondary rays an entrant answered while shading
(:class:`harness.custom.shade.TraceLog`), each against the exact oracle, like the primary rays.

A shadow ray asks one thing: is anything in ``[0, tmax]``? So its errors are a *false occlusion* (the entrant
finds a blocker, the exact ray has none: a dark spot), a *leak* (the reverse: light through an occluder) and
the contract's (a blocker beyond ``tmax``, which a search that ignores ``tmax`` returns, counts here); the
sphere it names and the root do not matter. A secondary ray (a mirror's or a dielectric's) is judged like a
primary one: any topology error is a *wrong bounce*. The ambiguity band and the silhouette limit apply as
everywhere (:mod:`harness.compare.classify`).
"""

from __future__ import annotations

import numpy as np

from harness.compare.diagnose import diagnose, examples
from harness.compare.judge import judge, oracle_for
from harness.records import AMBIGUOUS, FALSE_HIT, FALSE_MISS, NONFINITE, OUT_OF_CONTRACT, SILHOUETTE

SHADOW_ERRORS = (FALSE_HIT, FALSE_MISS, NONFINITE, OUT_OF_CONTRACT)
"""What is wrong for a shadow ray: occluded or not, and the contract; not which sphere or root."""
EXAMPLES = 3


def judge_traced(entries, kind: str, *, precision: str, band_ulps: float, silhouette_ulps: float) -> dict:
    """Judge a :class:`~harness.custom.shade.TraceLog`'s entries of one ``kind`` ('shadow' or 'secondary').

    Returns ``{"metrics": ..., "examples": [...], "diagnoses": [...]}``: for shadows the counts
    ``shadow_rays``, ``shadow_false_occlusions``, ``shadow_leaks``, ``shadow_contract_violations``,
    ``shadow_ambiguous`` and ``shadow_wrong`` (their sum of errors); for secondary rays ``secondary_rays``,
    ``secondary_wrong`` (every error: a wrong bounce) and ``secondary_ambiguous``."""
    counts: dict[str, int] = {}
    first: list[dict] = []
    found: dict[str, dict] = {}

    def add(key: str, value: int) -> None:
        counts[key] = counts.get(key, 0) + int(value)

    for query, hits in entries:
        oracle = oracle_for(query)
        judged = judge(query, hits, oracle, precision=precision, band_ulps=band_ulps,
                       silhouette_ulps=silhouette_ulps)
        label = judged.classification.label
        add(f"{kind}_rays", len(query))
        add(f"{kind}_ambiguous", np.isin(label, (AMBIGUOUS, SILHOUETTE)).sum())
        if kind == "shadow":
            wrong = np.isin(label, SHADOW_ERRORS)
            add("shadow_false_occlusions", (label == FALSE_HIT).sum())
            add("shadow_leaks", (label == FALSE_MISS).sum())
            add("shadow_contract_violations", np.isin(label, (NONFINITE, OUT_OF_CONTRACT)).sum())
        else:
            wrong = judged.wrong
        add(f"{kind}_wrong", wrong.sum())
        for example in examples(query, judged, oracle, per_class=EXAMPLES):
            if len(first) < 2 * EXAMPLES and wrong[example["ray"]]:
                first.append({"kind": kind, **example})
        for diagnosis in diagnose(query, judged, oracle):
            entry = found.setdefault(diagnosis.name, {"name": diagnosis.name, "rays": 0, "first": diagnosis})
            entry["rays"] += diagnosis.rays
    diagnoses = [{"name": name, "rays": d["rays"],
                  "text": f"{kind} rays: {d['first'].text}"
                          + (f" ({d['rays']} in all its passes)" if d["rays"] != d["first"].rays else "")}
                 for name, d in found.items()]
    return {"metrics": counts, "examples": first, "diagnoses": diagnoses}
