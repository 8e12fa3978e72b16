"""What a run says in a log, from its ``results.json`` content: a header, one status line per scene, one line
per failing check (its value, limit, how far over, the count with its denominator and the ray classes, the worst
pixel), and a pytest-style tally.

``harness run``, ``harness merge`` and ``harness stiff`` print these lines; the pytest plugin, JUnit
(:mod:`harness.report.junit`) and the CI annotations (:mod:`harness.report.ci`) state the same facts in the
same words, so that a failure reads alike wherever it is seen. Everything here works on the records
(:func:`harness.results.scene_record`), in memory or read back from a run folder (where a NaN is the string
``"nan"``), and prints nothing.
"""

from __future__ import annotations

import math

from harness.results import ERROR, FAIL, FAILING, PASS, XFAIL, XPASS, format_number

INDENT = "    "
"""Before each check line: under its scene's status line."""

TALLY_WORDS = ((FAIL, "failed"), (PASS, "passed"), (XFAIL, "xfailed"), (XPASS, "xpassed"), (ERROR, "error"))
"""The tally's order and words, pytest's (``=== 1 failed, 10 passed, 4 xfailed in 12 s ===``)."""

RAY_CLASSES = {
    "custom_wrong": ("hits", "rays", (("custom false hit", "false hit", "false hits"),
                                      ("custom false miss", "false miss", "false misses"),
                                      ("custom wrong sphere", "wrong-sphere hit", "wrong-sphere hits"),
                                      ("custom wrong root", "wrong-root hit", "wrong-root hits"))),
    "contract_violations": ("hits", "rays", (("custom non-finite", "non-finite t", "non-finite t"),
                                             ("custom out of contract", "out-of-contract answer",
                                              "out-of-contract answers"))),
    "shadow_wrong": ("shadows", "shadow_rays", (("shadow_false_occlusions", "false occlusion", "false occlusions"),
                                                ("shadow_leaks", "leak", "leaks"),
                                                ("shadow_contract_violations", "contract violation",
                                                 "contract violations"))),
    "secondary_wrong": ("secondary", "secondary_rays", ()),
}
"""Count checks: where the metric's denominator is (stage, metric) and which counts split it into ray classes
(metric, singular, plural), as :mod:`harness.compare.hits` and :mod:`harness.compare.traced` record them."""

PIXEL_SHARES = {
    "pixel_fail_fraction": ("shading", "pixels", "over tolerance", "abs error"),
    "secondary_fail_fraction": ("shading", "pixels", "over tolerance, seeing a mirror or glass first", "abs error"),
    "mc_fail_fraction": ("monte_carlo", "pixels", "failing the z-test", "p-value"),
}
"""Share-of-pixels checks: where the pixel count is, what the counted pixels are, and what their worst pixel's
value is (:func:`harness.results.check_evidence`)."""

UNITS = {"normal_err_max_rad": " rad", "silhouette_ulps": " ulps"}
EXAMPLE_CLASSES = {"custom_wrong": ("false hit", "false miss", "wrong sphere", "wrong root"),
                   "contract_violations": ("non-finite", "out of contract")}
"""The classes of the examples (:func:`harness.compare.diagnose.examples`) that show a count check's first ray."""


def number(value) -> str:
    """``results.format_number`` (counts with thousands separators), for values read back from JSON too
    (``"nan"``)."""
    value = _float(value)
    if not math.isfinite(value):
        return "not finite"
    return f"{int(value):,}" if value.is_integer() and abs(value) < 1e15 else format_number(value)


def count(value) -> str:
    """An integer with thousands separators: ``19,200``."""
    return f"{round(_float(value)):,}"


def percent(share: float) -> str:
    """A share as a percentage to two significant digits: ``0.67 %``."""
    return f"{100 * share:.2g} %"


def seconds_text(seconds: float) -> str:
    """``0.22 s``, ``4.2 s``, ``41 s``."""
    return f"{seconds:.2f} s" if seconds < 1 else f"{seconds:.1f} s" if seconds < 10 else f"{seconds:.0f} s"


def times_text(over: float) -> str:
    """How far over, readably: ``4.2x``, ``496x``, ``3.1e+07x``."""
    if over < 10:
        return f"{over:.2g}x"
    return f"{over:,.0f}x" if over < 1e4 else f"{over:.1e}x"


def ratio(value, limit) -> float:
    """How far over its limit a value is (``value / limit``): inf for a non-finite value, or a positive one
    over a limit of 0; as :attr:`harness.gate.Check.severity` ranks checks."""
    value, limit = _float(value), _float(limit)
    if not math.isfinite(value):
        return math.inf
    if limit == 0:
        return math.inf if value > 0 else 0.0
    return value / limit


# --- the run ----------------------------------------------------------------------------------------

def header_line(*, harness_version: str, mitsuba: str, intersectors: list[str], scenes: int, scenes_dir: str,
                note: str = "") -> str:
    """The first line of a run's log: what ran, against which Mitsuba (``mitsuba``: its version, variant and
    Dr.Jit's), on which scenes."""
    who = f"intersector {intersectors[0]}" if len(intersectors) == 1 else f"intersectors {', '.join(intersectors)}"
    where = f"{scenes} scene{'s' if scenes != 1 else ''} from {scenes_dir}" + (f" ({note})" if note else "")
    return f"harness {harness_version} -- {mitsuba} -- {who} -- {where}"


def tally_line(statuses, seconds: float, extra: list[str] = (), where: str = "", of: str = "") -> str:
    """``=== 2 failed, 14 passed, 2 xfailed in 41 s ===`` from the scenes' statuses (of every intersector);
    ``extra``: more parts (``stiff failed``, ``3 baseline regressions``); ``where``: after the time; ``of``: what
    was counted, where not scenes (``of 24 entrant x family cells``)."""
    statuses = list(statuses)
    parts = []
    for status, word in TALLY_WORDS:
        n = statuses.count(status)
        if n:
            parts.append(f"{n} {word}{'s' if status == ERROR and n != 1 else ''}")
    parts += list(extra)
    if of and parts:
        parts[-1] += f" of {len(statuses)} {of}"
    time_part = f"in {seconds_text(seconds)}" + (f" {where}" if where else "")
    return f"=== {', '.join(parts) or 'no scenes'} {time_part} ==="


def run_extras(summary: dict) -> list[str]:
    """The tally's parts beyond the scenes of one intersector's run: its stiff stage and baseline, where they
    failed."""
    extra = []
    stability = summary.get("stability")
    if stability and stability.get("verdict") == FAIL:
        extra.append("stiff failed")
    regressions = (summary.get("baseline") or {}).get("regressions") or []
    if regressions:
        extra.append(f"{len(regressions)} baseline regression{'s' if len(regressions) != 1 else ''}")
    return extra


# --- a scene ----------------------------------------------------------------------------------------

def scene_lines(record: dict, intersector: str = "") -> list[str]:
    """A scene's status line and, where it fails its gate, one indented line per failing check and per
    diagnosis."""
    lines = [status_line(record, intersector)]
    if record["status"] == FAIL:
        lines += [INDENT + line for line in failing_check_lines(record)]
        lines += [f"{INDENT}diagnosis: {d['text']}" for d in record.get("diagnoses", [])]
    return lines


def status_line(record: dict, intersector: str = "") -> str:
    """``[rtg-f32] far_sphere: FAIL (5 of 8 checks over their limits, 0.21 s)``."""
    head = f"[{intersector}] {record['name']}" if intersector else record["name"]
    return f"{head}: {status_text(record)}"


def status_text(record: dict) -> str:
    """A scene's status line after its name: ``FAIL (5 of 8 checks over their limits, 0.21 s)``."""
    status = record["status"]
    if status == ERROR:
        return f"ERROR {record['error']}"
    checks = record.get("checks", [])
    failing = [c for c in checks if not c["passed"]]
    took = seconds_text(_float(record.get("seconds", 0.0)))
    if status == XPASS:
        where = (record.get("expectation") or {}).get("source") or "[expect] in the scene file"
        detail = f"expected to fail, passed: update {where}"
    elif status == XFAIL:
        reason = (record.get("expectation") or {}).get("reason")
        why = f"expected to fail: {reason};" if reason else "expected to fail by [expect] in the scene file;"
        detail = f"{why} {len(failing)} of {len(checks)} checks over their limits, {took}"
    elif failing:
        detail = f"{len(failing)} of {len(checks)} checks over their limits, {took}"
    else:
        worst = worst_check(record)
        nearest = ratio(worst["value"], worst["limit"]) if worst else 0.0
        detail = f"{len(checks)} checks, {took}" + (
            f"; nearest its limit: {worst['stage']} {worst['metric']} at {percent(nearest)} of it" if nearest else "")
    return f"{status.upper()} ({detail}{mitsuba_wrong_note(record)})"


def worst_check(record: dict) -> dict | None:
    """The check furthest over (or nearest) its limit, the first of equals (:attr:`harness.gate.Verdict.worst`)."""
    return max(record.get("checks", []), key=lambda c: ratio(c["value"], c["limit"]), default=None)


def failing_check_lines(record: dict) -> list[str]:
    """One line per failing check of a scene, in the gate's order (stage by stage, the wrong rays first: the
    cause before its consequences)."""
    return [check_line(record, c) for c in record.get("checks", []) if not c["passed"]]


def check_line(record: dict, check: dict) -> str:
    """One check against its limit, with what the record says about it:

    ``hits custom_wrong: 128 of 19,200 rays (0.67 %), all false hits; limit 0; first at pixel (row 3, col 70)``
    ``shading pixel_fail_fraction: 9,519 of 19,200 pixels (50 %) over tolerance; limit 0.1 %: 496x the limit``
    """
    metric, value, limit = check["metric"], check["value"], check["limit"]
    metrics = record.get("metrics", {})
    evidence = record.get("evidence", {}).get(metric, {})
    where = ""
    if metric in RAY_CLASSES:
        stage, total_key, classes = RAY_CLASSES[metric]
        total = metrics.get(stage, {}).get(total_key)
        share = _float(value) / _float(total) if total else math.nan
        shown = f"{count(value)} of {count(total)} {total_key.replace('_', ' ')} ({percent(share)})" if total else \
            f"{count(value)} rays"
        stride = _float(metrics.get(stage, {}).get(total_key.replace("_rays", "_pixel_stride"), 1)) \
            if total_key.endswith("_rays") else 1
        if stride > 1:  # the traced rays judged are a sample (harness.custom.shade.TraceLog)
            shown += f" (those of every {_ordinal(int(stride))} pixel)"
        split = [(int(_float(metrics.get(stage, {}).get(key, 0))), one, many) for key, one, many in classes]
        split = [(n, one, many) for n, one, many in split if n]
        if len(split) == 1 and split[0][0] == round(_float(value)):
            shown += f", all {split[0][2]}"
        elif split:
            shown += ", " + ", ".join(f"{n:,} {one if n == 1 else many}" for n, one, many in split)
        limit_text = count(limit)
        first = _first_example(record, metric)
        if first is not None:
            where = f"; first at pixel (row {first['row']}, col {first['col']})"
    elif metric in PIXEL_SHARES:
        stage, total_key, what, worst_name = PIXEL_SHARES[metric]
        total = metrics.get(stage, {}).get(total_key)
        shown = (f"{count(_float(value) * _float(total))} of {count(total)} pixels ({percent(_float(value))}) {what}"
                 if total and math.isfinite(_float(value)) else f"{number(value)} of the pixels {what}")
        limit_text = percent(_float(limit))
        if "pixel" in evidence:
            row, col = evidence["pixel"]
            where = f"; worst pixel (row {row}, col {col}), {worst_name} {number(evidence['value'])}"
    else:
        shown = number(value) + UNITS.get(metric, "")
        if metric == "t_rel_err_p99" and evidence.get("of"):
            over, of = count(evidence["over"]), count(evidence["of"])
            shown += f" ({over} of {of} hits on the exact sphere over the limit)"
        slope = metrics.get("monte_carlo", {}).get("convergence_slope")
        if metric == "convergence_slope_error" and slope is not None:
            shown += f" (error against spp falls as spp^{number(slope)}, not ^-0.5)"
        limit_text = number(limit) + UNITS.get(metric, "")
        if "pixel" in evidence:
            row, col = evidence["pixel"]
            where = f"; worst pixel (row {row}, col {col})"
    over = ratio(value, limit)
    how_far = f": {times_text(over)} the limit" if math.isfinite(over) and _float(limit) > 0 else ""
    return f"{check['stage']} {metric}: {shown}; limit {limit_text}{how_far}{where}"


def mitsuba_wrong_note(record: dict) -> str:
    """Where the oracle found Mitsuba's hits wrong: how many rays, and how many pixels the shading check
    therefore left out (they are counted, never dropped silently)."""
    metrics = record.get("metrics", {})
    wrong = int(_float(metrics.get("hits", {}).get("reference_wrong", 0)))
    if not wrong:
        return ""
    unchecked = int(_float(metrics.get("shading", {}).get("mitsuba_wrong_pixels", 0)))
    return f"; Mitsuba wrong on {wrong:,} rays" + (f", {unchecked:,} pixels left out of the shading check"
                                                   if unchecked else "")


def summary_text(record: dict) -> str:
    """A failing or unexpected scene in a few lines without its name: what CI annotations and JUnit show."""
    if record["status"] == FAIL:
        return "\n".join(failing_check_lines(record) + [f"diagnosis: {d['text']}" for d in record.get("diagnoses", [])])
    return status_text(record)


def failing(records: list[dict]) -> list[dict]:
    return [r for r in records if r["status"] in FAILING or r["status"] == ERROR]


def _first_example(record: dict, metric: str) -> dict | None:
    classes = EXAMPLE_CLASSES.get(metric, ())
    return next((e for e in record.get("examples", []) if e.get("class") in classes and "row" in e), None)


def _float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


# --- the stiff stage ----------------------------------------------------------------------------------

def stiff_failure_lines(stability: dict) -> list[str]:
    """One line per failing entrant and family of a stiff record (:func:`stiff_failures`)."""
    return [f"{entrant} on {family}: {what}" for entrant, family, what in stiff_failures(stability)]


def stiff_failures(stability: dict) -> list[tuple[str, str, str]]:
    """``(entrant, family, what failed)`` per failing entrant and family of a stiff record
    (:func:`harness.results.stiff_record`): the wrong rays at the sweep values its required envelope names
    (limit 0), or the calibrated metric over its threshold, or the expectation it contradicts."""
    cells = {(c["entrant"], c["family"]): c for c in stability.get("cells", [])}
    families = stability.get("families", {})
    out = []
    for v in stability.get("envelope_violations", []):
        sweep = cells.get((v["entrant"], v["family"]), {}).get("sweep", {})
        rays = dict(zip(sweep.get("parameter", []), sweep.get("rays", [])))
        wrong = [int(w) for w in v.get("wrong", [])]
        of = sum(int(rays.get(p, 0)) for p in v["missing"])
        parameter = families.get(v["family"], {}).get("parameter", "value")
        at = ", ".join(f"{p:g}: {w:,}" + (f" of {int(rays[p]):,}" if p in rays else "")
                       for p, w in zip(v["missing"], wrong))
        total = f"{sum(wrong):,} of {of:,} rays wrong" if of else f"{sum(wrong):,} rays wrong"
        what = f"outside the required envelope, {total} where it must hold every ray (by {parameter}: {at}); limit 0"
        out.append((v["entrant"], v["family"], what))
    for v in stability.get("violations", []):
        over = ratio(v["value"], v["limit"])
        how_far = f": {times_text(over)} the limit" if math.isfinite(over) else ""
        out.append((v["entrant"], v["family"],
                    f"{v['metric']} {number(v['value'])}; calibrated limit {number(v['limit'])}{how_far}"))
    for u in stability.get("unexpected_passes", []):
        out.append((u["entrant"], u["family"], f"holds it, expected to fail: update {u['source']}"))
    return out


def stiff_status_line(stability: dict) -> str:
    """``stiff: FAIL (2 of 24 entrant x family cells failed)`` for a failed stiff record, the lines of
    :func:`stiff_failure_lines` to follow."""
    failed = {(v["entrant"], v["family"]) for key in ("envelope_violations", "violations", "unexpected_passes")
              for v in stability.get(key, [])}
    return f"stiff: FAIL ({len(failed)} of {len(stability.get('cells', []))} entrant x family cells failed)"


def stiff_tally(stability: dict, seconds: float) -> str:
    """The tally of a ``harness stiff`` run over its entrant x family cells."""
    failed = {(v["entrant"], v["family"]) for v in stability.get("envelope_violations", [])}
    failed |= {(v["entrant"], v["family"]) for v in stability.get("violations", [])}
    xpassed = {(u["entrant"], u["family"]) for u in stability.get("unexpected_passes", [])} - failed
    xfailed = {(e["entrant"], e["family"]) for e in stability.get("expected_failures", [])} - failed
    statuses = []
    for cell in stability.get("cells", []):
        key = (cell["entrant"], cell["family"])
        statuses.append(FAIL if key in failed else XPASS if key in xpassed else XFAIL if key in xfailed else PASS)
    return tally_line(statuses, seconds, of="entrant x family cells")


def _ordinal(n: int) -> str:
    """``12`` -> ``12th``, ``2`` -> ``2nd``, ``21`` -> ``21st``, ``13`` -> ``13th``."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"
