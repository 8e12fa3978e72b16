"""GitHub Actions: a run's verdict as a job summary (a Markdown table appended to the file that
``GITHUB_STEP_SUMMARY`` names) and as workflow-command annotations (``::error file=...::...``), which GitHub
shows on the run's page and beside the scene files of a pull request.

The lines come from :mod:`harness.report.console`, so the annotations say what the log says. The CLI decides
when to write them (the variables are set); this module only builds the text (and appends the summary).
Escaping follows GitHub's workflow-command rules (the toolkit's ``escapeData`` and ``escapeProperty``).
"""

from __future__ import annotations

import os
from pathlib import Path

from harness.errors import OutputError
from harness.report import console
from harness.results import ERROR, FAIL, PASS, STATUS_ORDER, XFAIL, XPASS

STATUS_MARKS = {PASS: "✅ PASS", FAIL: "❌ FAIL", XFAIL: "☑️ XFAIL", XPASS: "⚠️ XPASS", ERROR: "❌ ERROR"}
"""How the job summary shows a status: a mark for the eye, the word for a search."""


def escape_data(text: str) -> str:
    """A workflow command's message: ``%``, CR and LF escaped (``%25``, ``%0D``, ``%0A``)."""
    return text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")


def escape_property(text: str) -> str:
    """A workflow command's property value (``file=``, ``title=``): as :func:`escape_data`, and ``:`` and
    ``,`` too (``%3A``, ``%2C``), which would end the value."""
    return escape_data(text).replace(":", "%3A").replace(",", "%2C")


def command(kind: str, message: str, **properties: str) -> str:
    """``::<kind> key=value,...::message``, escaped; empty properties left out."""
    props = ",".join(f"{k}={escape_property(v)}" for k, v in properties.items() if v)
    return f"::{kind}{' ' + props if props else ''}::{escape_data(message)}"


def shown_path(path: Path | str, cwd: Path | None = None) -> str:
    """``path`` relative to the working directory where it lies inside it (GitHub matches annotation files
    against the repository's paths), else as given."""
    cwd = Path.cwd() if cwd is None else cwd
    try:
        return Path(os.path.abspath(path)).relative_to(os.path.abspath(cwd)).as_posix()
    except ValueError:
        return str(path)


def annotations(entries: list[tuple[str, dict]], scene_file, cwd: Path | None = None) -> list[str]:
    """Workflow commands for ``entries`` (``(intersector, results.json content of its run)``): an ``::error``
    per failing or unjudged scene, naming its ``scene.toml`` (``scene_file(name)``), with the failing checks;
    a ``::warning`` per scene that passes against its expectation (xpass) or whose reference is stale; an
    ``::error`` for a failed stiff stage and for baseline regressions."""
    out = []
    several = len(entries) > 1
    for intersector, summary in entries:
        suffix = f" ({intersector})" if several else ""
        for record in summary.get("scenes", []):
            status = record["status"]
            if status not in (FAIL, XPASS, ERROR):
                continue
            kind = "warning" if status == XPASS or record.get("stale") else "error"
            word = {FAIL: "failed", XPASS: "passed unexpectedly", ERROR: "could not be judged"}[status]
            out.append(command(kind, console.summary_text(record), file=shown_path(scene_file(record["name"]), cwd),
                               title=f"{record['name']} {word}{suffix}"))
        if summary.get("stability"):
            out += stiff_annotations(summary["stability"])
        baseline = summary.get("baseline") or {}
        if baseline.get("regressions"):
            out.append(command("error", "\n".join(r["text"] for r in baseline["regressions"]),
                               file=shown_path(baseline["file"], cwd) if baseline.get("file") else "",
                               title=f"{len(baseline['regressions'])} baseline regressions{suffix}"))
    return out


def step_summary(title: str, entries: list[tuple[str, dict]], tally: str, header: str = "",
                 report: str = "") -> str:
    """The job summary in Markdown: a heading with the verdict, the header line, one row per scene and
    intersector (status, worst check as value / limit, time), failing scenes first, then the tally and the
    report's path."""
    rows = []
    for intersector, summary in entries:
        for record in summary.get("scenes", []):
            rows.append((_rank(record["status"]), record["name"], intersector, record))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    lines = [f"### {title}", ""]
    if header:
        lines += [f"`{header}`", ""]
    lines += ["| scene | intersector | status | worst check (value / limit) | time |",
              "| --- | --- | --- | --- | --- |"]
    for _, name, intersector, record in rows:
        lines.append("| " + " | ".join(_cell(x) for x in (
            name, intersector, STATUS_MARKS.get(record["status"], record["status"]), _worst(record),
            console.seconds_text(console._float(record.get("seconds", 0.0))))) + " |")
    lines += ["", f"**{tally.strip('= ')}**"]
    if report:
        lines += ["", f"report: `{report}`"]
    return "\n".join(lines) + "\n\n"


def stiff_annotations(stability: dict) -> list[str]:
    """An ``::error`` per failing entrant and family of a stiff record (:func:`harness.results.stiff_record`)."""
    out = []
    for entrant, family, what in console.stiff_failures(stability):
        out.append(command("error", what, title=f"stiff: {entrant} on {family}"))
    return out


def stiff_step_summary(title: str, stability: dict, tally: str, report: str = "") -> str:
    """The job summary of ``harness stiff``: one row per failing entrant and family, then the tally."""
    failures = console.stiff_failures(stability)
    lines = [f"### {title}", ""]
    if failures:
        lines += ["| entrant x family | what failed |", "| --- | --- |"]
    for entrant, family, what in failures:
        lines.append(f"| {_cell(f'{entrant} on {family}')} | {_cell(what)} |")
    lines += ["", f"**{tally.strip('= ')}**"] + (["", f"report: `{report}`"] if report else [])
    return "\n".join(lines) + "\n\n"


def append_step_summary(path: str | Path, text: str) -> None:
    """Append ``text`` to the job summary file (``GITHUB_STEP_SUMMARY``); an :class:`OutputError` naming it
    when it cannot be written."""
    try:
        with open(path, "a", encoding="utf-8") as f:
            f.write(text)
    except OSError as e:
        raise OutputError(f"{path}: GITHUB_STEP_SUMMARY: cannot append the job summary: "
                          f"{e.strerror or e}") from None


def _worst(record: dict) -> str:
    if record["status"] == ERROR:
        return "error: " + record["error"]
    worst = console.worst_check(record)
    if worst is None:
        return ""
    return f"{worst['stage']} {worst['metric']} {console.number(worst['value'])} / {console.number(worst['limit'])}"


def _cell(text: str) -> str:
    """A table cell: pipes escaped, one line."""
    return str(text).replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def _rank(status: str) -> int:
    return STATUS_ORDER.index(status) if status in STATUS_ORDER else len(STATUS_ORDER)
