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
from harness.compare.judge import TILE_RAYS, judge_in_tiles
from harness.records import AMBIGUOUS, FALSE_HIT, FALSE_MISS, LABELS, NONFINITE, OUT_OF_CONTRACT, SILHOUETTE

SHADOW_ERRORS = (FALSE_HIT, FALSE_MISS, NONFINITE, OUT_OF_CONTRACT)
"""What is wrong for a shadow ray: occluded or not, and the contract; not which sphere or root."""
EXAMPLES = 3
WRONG_RAYS_MAX = 400
"""Wrong rays per kind kept with their pixel, ray and answers for the scene page's inspector (the first ones):
enough to explain every wrong pixel of a thin artefact, few enough that the page's data stays small (about
0.2 kB a ray); the per-pixel counts cover them all."""
SHADOW_LABELS = {FALSE_HIT: "false occlusion", FALSE_MISS: "leak", NONFINITE: "non-finite t",
                 OUT_OF_CONTRACT: "blocker beyond tmax (out of contract)"}
"""A shadow ray's errors in its own words (its ``false hit`` is an occlusion that is not there)."""


def judge_traced(entries, kind: str, *, precision: str, band_ulps: float, silhouette_ulps: float,
                 tile_rays: int = TILE_RAYS) -> dict:
    """Judge a :class:`~harness.custom.shade.TraceLog`'s entries of one ``kind`` ('shadow' or 'secondary').

    Returns ``{"metrics": ..., "examples": [...], "diagnoses": [...], "pixels": ..., "wrong_rays": [...]}``:
    for shadows the counts ``shadow_rays``, ``shadow_false_occlusions``, ``shadow_leaks``,
    ``shadow_contract_violations``, ``shadow_ambiguous`` and ``shadow_wrong`` (their sum of errors); for
    secondary rays ``secondary_rays``, ``secondary_wrong`` (every error: a wrong bounce) and
    ``secondary_ambiguous``. ``pixels``: per ray, the pixel it serves (-1: unknown), whether it is wrong and
    whether the entrant found a blocker (``{"pixel", "wrong", "blocked"}`` arrays); ``wrong_rays``: the
    first :data:`WRONG_RAYS_MAX` wrong rays with their pixel, ray, answer and the oracle's."""
    counts: dict[str, int] = {}
    first: list[dict] = []
    found: dict[str, dict] = {}
    per_ray: dict[str, list[np.ndarray]] = {"pixel": [], "wrong": [], "blocked": []}
    wrong_rays: list[dict] = []

    def add(key: str, value: int) -> None:
        counts[key] = counts.get(key, 0) + int(value)

    for query, hits, pixels in entries:
        # In tiles: a shadow pass of a large image has as many rays as it has pixels.
        oracle, judged, _ = judge_in_tiles(query, {kind: (hits, precision)}, band_ulps=band_ulps,
                                           silhouette_ulps=silhouette_ulps, tile_rays=tile_rays)
        judged = judged[kind]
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
        per_ray["pixel"].append(np.asarray(pixels, dtype=np.int64))
        per_ray["wrong"].append(np.asarray(wrong, dtype=bool))
        per_ray["blocked"].append(np.asarray(hits.index) >= 0)
        for i in np.flatnonzero(wrong)[:max(0, WRONG_RAYS_MAX - len(wrong_rays))]:
            wrong_rays.append(_wrong_ray(kind, query, hits, oracle, int(label[i]), int(i), int(pixels[i])))
        for example in examples(query, judged, oracle, per_class=EXAMPLES):
            if len(first) < 2 * EXAMPLES and wrong[example["ray"]]:
                first.append({"kind": kind, **example})
        for diagnosis in diagnose(query, judged, oracle):
            # Keyed by the name, which the joined diagnosis takes from the key (the entry holds no copy of it).
            entry = found.setdefault(diagnosis.name, {"rays": 0, "first": diagnosis})
            entry["rays"] += diagnosis.rays
    diagnoses = [{"name": name, "rays": d["rays"],
                  "text": f"{kind} rays: {d['first'].text}"
                          + (f" ({d['rays']} in all its passes)" if d["rays"] != d["first"].rays else "")}
                 for name, d in found.items()]
    joined = {k: np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k == "pixel" else bool)
              for k, v in per_ray.items()}
    return {"metrics": counts, "examples": first, "diagnoses": diagnoses, "pixels": joined,
            "wrong_rays": wrong_rays}


def _wrong_ray(kind: str, query, hits, oracle, label: int, i: int, pixel: int) -> dict:
    """One wrong traced ray as the scene page shows it: its pixel, what is wrong, the ray and both answers."""
    return {"kind": kind, "pixel": pixel, "label": SHADOW_LABELS[label] if kind == "shadow"
            else f"wrong bounce: {LABELS[label]}",
            "origin": [float(x) for x in query.origins[i]], "direction": [float(x) for x in query.directions[i]],
            "tmax": float(query.tmax),
            "t": float(hits.t_param[i]), "index": int(hits.index[i]),
            "exact_t": float(oracle.t_float64[i]), "exact_index": int(oracle.index[i])}
