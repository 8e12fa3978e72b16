"""JUnit XML from a run's ``results.json`` content (in memory): one test case per scene and stage. A failure's
message states what failed, with the counts, in the console's words (:mod:`harness.report.console`: value,
limit, how far over, the rays or pixels of how many, their classes); its text repeats that, adds the diagnoses,
and then each limit's reason, labelled ``Limit's reason`` (why the limit is where it is, not what went wrong)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from harness.report import console
from harness.results import ERROR, XFAIL, XPASS


def junit_xml(results: dict, parts: list[tuple[str, dict]] = ()) -> str:
    """JUnit XML of a run's ``results.json`` content; of a run of several intersectors, ``parts`` are their
    ``(intersector, results.json content)``, each case's class name then naming its intersector."""
    suite = ET.Element("testsuite", name="harness", timestamp=results["created_utc"])
    counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    for prefix, part in parts or [("", results)]:
        _cases(suite, part, counts, f"harness.{prefix}." if prefix else "harness.")
    for key, value in counts.items():
        suite.set(key, str(value))
    ET.indent(suite)
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(suite, encoding="unicode") + "\n"


def _cases(suite: ET.Element, results: dict, counts: dict, prefix: str) -> None:
    for scene in results.get("scenes", []):
        # One case per stage that has checks of its own (stiff: one case for the run); an unreadable
        # reference errors every stage the scene has.
        stages = [s for s in (scene["stages"] if scene["status"] == ERROR else scene["checked_stages"])
                  if s != "stiff"] or ["hits"]
        for stage in stages:
            case = ET.SubElement(suite, "testcase", classname=f"{prefix}{scene['name']}", name=stage,
                                 time=f"{scene['seconds'] / len(stages):.3f}")
            counts["tests"] += 1
            if scene["status"] == ERROR:
                ET.SubElement(case, "error", message=scene["error"]).text = scene["fix"]
                counts["errors"] += 1
                continue
            failing = [c for c in scene["checks"] if c["stage"] == stage and not c["passed"]]
            if scene["status"] == XFAIL and failing:
                expectation = scene.get("expectation") or {}
                ET.SubElement(case, "skipped", message="expected to fail: " + (
                    expectation.get("reason") or "[expect] in the scene file"))
                counts["skipped"] += 1
            elif scene["status"] == XPASS and stage == stages[0]:
                ET.SubElement(case, "failure", message=console.summary_text(scene))
                counts["failures"] += 1
            elif failing:
                lines = [console.check_line(scene, c) for c in failing]
                diagnoses = [f"Diagnosis: {d['text']}" for d in scene.get("diagnoses", [])] if stage == "hits" else []
                reasons = [f"Limit's reason ({c['metric']} <= {console.number(c['limit'])}, gate.{c['key']}): "
                           f"{c['reason']}" for c in failing]
                ET.SubElement(case, "failure", message="; ".join(lines)).text = "\n".join(lines + diagnoses + reasons)
                counts["failures"] += 1
    stability = results.get("stability")
    if stability:
        _stiff_cases(suite, stability, counts)
    baseline = results.get("baseline")
    if baseline:
        case = ET.SubElement(suite, "testcase", classname=f"{prefix}baseline", name="regressions")
        counts["tests"] += 1
        if baseline["regressions"]:
            failure = ET.SubElement(case, "failure", message=f"{len(baseline['regressions'])} regressions against "
                                                             f"{baseline['file']}")
            failure.text = "\n".join(r["text"] for r in baseline["regressions"])
            counts["failures"] += 1


def _stiff_cases(suite: ET.Element, stability: dict, counts: dict) -> None:
    """One case per entrant and family; a failure states the wrong rays where the required envelope holds every
    one (then that envelope's reason) or the calibrated threshold it exceeds."""
    envelope = {(v["entrant"], v["family"]): v for v in stability.get("envelope_violations", [])}
    failures: dict = {}
    for entrant, family, what in console.stiff_failures(stability):
        failures.setdefault((entrant, family), []).append(what)
    for cell in stability["cells"]:
        key = (cell["entrant"], cell["family"])
        case = ET.SubElement(suite, "testcase", classname=f"harness.stiff.{cell['entrant']}", name=cell["family"])
        counts["tests"] += 1
        messages = failures.get(key, [])
        if messages:
            failure = ET.SubElement(case, "failure", message="; ".join(messages))
            failure.text = "\n".join(messages + ([f"Limit's reason (the required envelope): {envelope[key]['reason']}"]
                                                  if key in envelope else []))
            counts["failures"] += 1
