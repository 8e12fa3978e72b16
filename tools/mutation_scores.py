"""The mutation score of each judge module, from the last `make mutate` (mutmut 3's files under mutants/).

Prints one row per module: mutants, killed, survived, recorded as equivalent (tools/equivalent_mutants.toml,
each with its reason), the other outcomes (no test reached it; a timeout or an unknown exit; not run by the last
run), and the score: killed or crashed over the mutants run that are not equivalent. ``--readme`` writes the
table into README.md's "Mutation testing" section with the date and the commit it was measured on. Exits 1 if
a module scores under ``GOAL`` or an equivalent entry names a mutant that no longer exists or is now killed (the
record went stale).

Run by `make mutate` after `mutmut run`; not part of `make test` (a full run takes long).
"""

from __future__ import annotations

import argparse
import datetime
import json
import re
import subprocess
import sys
import tomllib
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL = 0.90
"""Share of non-equivalent mutants a judge module's tests must kill (issue 17)."""
EQUIVALENT = ROOT / "tools" / "equivalent_mutants.toml"
MARKER = "<!-- mutation scores: python tools/mutation_scores.py --readme -->"

# mutmut 3's exit-code meanings (mutmut/stats.py status_by_exit_code): 1 and 3 are kills.
OUTCOME = {0: "survived", 1: "killed", 3: "killed", 5: "no tests", 33: "no tests", 34: "skipped",
           36: "timeout", 24: "timeout", -24: "timeout", 152: "timeout", 255: "timeout", 37: "killed",
           None: "not checked", -6: "crashed", -11: "crashed"}
"""``crashed``: the test process died of SIGABRT or SIGSEGV (flip_evaluator's native code aborts on options
that flip_error exists to refuse: a mutant that lets them through kills the suite, as CI would see). Counted as
caught, in a column of its own. A timeout is not (mutmut's limit is relative to the clean run, under load)."""


def module_of(key: str) -> str:
    """``harness.gate.x_evaluate__mutmut_7`` and ``harness.gate.xǁThresholdǁreason_for__mutmut_1`` ->
    ``harness.gate``: the dotted prefix before mutmut's mangled function name."""
    return key.rsplit(".", 1)[0]


def outcomes(mutants: Path) -> dict[str, str]:
    """Every mutant's outcome, by name, from the ``.meta`` files mutmut writes beside each mutated module."""
    found = {}
    for meta in sorted(mutants.rglob("*.py.meta")):
        for key, code in json.loads(meta.read_text())["exit_code_by_key"].items():
            found[key] = OUTCOME.get(code, "suspicious")
    return found


def equivalents() -> dict[str, str]:
    """Mutants recorded as equivalent: ``{name: reason}`` from :data:`EQUIVALENT`."""
    if not EQUIVALENT.exists():
        return {}
    return {name: entry["reason"] for name, entry in tomllib.loads(EQUIVALENT.read_text())["mutant"].items()}


COLUMNS = ("killed", "crashed", "survived", "equivalent", "no tests", "other", "not run")
"""The table's outcome columns: ``other`` is a timeout or an exit code mutmut does not know; ``not run`` a mutant
the last run did not reach (an interrupted or partial run)."""


def score_rows(found: dict[str, str], equivalent: dict[str, str]) -> list[dict]:
    """Per module: the count of each of :data:`COLUMNS`, and the score, killed or crashed over the mutants run
    that are not equivalent (a mutant no test reaches counts as not killed)."""
    by_module: dict[str, Counter] = defaultdict(Counter)
    for key, outcome in found.items():
        if key in equivalent and outcome == "survived":
            outcome = "equivalent"
        elif outcome == "not checked":
            outcome = "not run"
        elif outcome not in COLUMNS:
            outcome = "other"
        by_module[module_of(key)][outcome] += 1
    return [_row(module, counts) for module, counts in sorted(by_module.items())]


def _row(module: str, counts: Counter) -> dict:
    judged = sum(counts.values()) - counts["equivalent"] - counts["not run"]
    return {"module": module, "mutants": sum(counts.values()), **{c: counts[c] for c in COLUMNS},
            "score": (counts["killed"] + counts["crashed"]) / judged if judged else None}


def table(rows: list[dict]) -> list[str]:
    def line(r: dict, name: str) -> str:
        score = "-" if r["score"] is None else f"{r['score']:.0%}"
        measured = f" {r['measured']} |" if "measured" in r else ""
        return (f"| {name} | {r['mutants']} | " + " | ".join(str(r[c]) for c in COLUMNS) + f" | {score} |"
                + measured)

    total = _row("all", sum((Counter({c: r[c] for c in COLUMNS}) for r in rows), Counter()))
    dated = any("measured" in r for r in rows)
    if dated:
        total["measured"] = ""
    return ["| module | mutants | " + " | ".join(COLUMNS) + " | score |" + (" measured |" if dated else ""),
            "| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " | ---: |" + (" --- |" if dated else ""),
            *(line(r, f"`{r['module']}`") for r in rows), line(total, "all")]


def readme_rows(block: str) -> list[dict]:
    """The module rows of the README's table ``block`` (what :func:`write_readme` wrote), each with its
    ``measured`` (date and commit; a table without that column, the block's one "Measured DATE on commit"),
    for the modules a later partial run leaves as they were."""
    found = re.search(r"Measured (\d{4}-\d\d-\d\d) on commit `(\w+)`", block)
    default = f"{found.group(1)} `{found.group(2)}`" if found else ""
    rows = []
    for text in block.splitlines():
        cells = [c.strip() for c in text.strip().strip("|").split("|")]
        if not (text.startswith("| `") and len(cells) >= 3 + len(COLUMNS)):
            continue
        counts = dict(zip(COLUMNS, (int(c) for c in cells[2:2 + len(COLUMNS)])))
        row = _row(cells[0].strip("`"), Counter(counts))
        row["measured"] = cells[3 + len(COLUMNS)] if len(cells) > 3 + len(COLUMNS) else default
        rows.append(row)
    return rows


def write_readme(rows: list[dict], not_run: int = 0) -> None:
    """Write the table of ``rows`` into README.md's block, each row dated with today and the commit; a module
    the record ran none of keeps its row from the block, with the date and commit it was measured on."""
    readme = ROOT / "README.md"
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True, check=False).stdout.strip()
    today = datetime.date.today().isoformat()
    head, rest = readme.read_text().split(MARKER, 1)
    # The block runs from the marker to the table's last row; the first time there is none yet.
    last_row, section_end = rest.find("| all |"), rest.find("\n## ")
    end = rest.index("\n", last_row) if 0 <= last_row < section_end else 0
    ran = {r["module"]: {**r, "measured": f"{today} `{commit}`"} for r in rows if r["mutants"] > r["not run"]}
    kept = [r for r in readme_rows(rest[:end]) if r["module"] not in ran]
    merged = sorted([*ran.values(), *kept], key=lambda r: r["module"])
    partial = (f"; a partial run: {not_run} mutants not run yet (the `not run` column), so their modules have no "
               "score or one over what ran" if not_run else "")
    earlier = "; rows of modules not run again keep the date and commit they were measured on" if kept else ""
    body = (f"\n\nMeasured {today} on commit `{commit}` (`make mutate`{partial}{earlier}):\n\n"
            + "\n".join(table(merged)))
    readme.write_text(head + MARKER + body + rest[end:])
    print(f"wrote the scores into {readme}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mutants", type=Path, default=ROOT / "mutants")
    parser.add_argument("--readme", action="store_true", help="write the table into README.md")
    args = parser.parse_args(argv)
    found, equivalent = outcomes(args.mutants), equivalents()
    if not found:
        print(f"no mutmut results under {args.mutants}: run `make mutate` first", file=sys.stderr)
        return 2
    rows = score_rows(found, equivalent)
    lines = table(rows)
    print("\n".join(lines))
    # Killed or gone (renumbered by an edit of its function): the record no longer names that mutant. One not
    # yet run again is not stale.
    stale = sorted(name for name in equivalent if found.get(name) not in ("survived", "not checked"))
    for name in stale:
        print(f"{EQUIVALENT.name}: {name} is {found.get(name, 'gone')}: remove its entry", file=sys.stderr)
    low = [r["module"] for r in rows if r["score"] is None or r["score"] < GOAL or r["not run"]]
    survivors = sorted(k for k, v in found.items() if v == "survived" and k not in equivalent)
    print(f"{len(survivors)} surviving mutants not recorded as equivalent (`mutmut show NAME` shows one)")
    if low:
        print(f"under the {GOAL:.0%} goal or not wholly run: {', '.join(low)}", file=sys.stderr)
    if args.readme:
        write_readme(rows, sum(r["not run"] for r in rows if r["mutants"] > r["not run"]))
    return 1 if low or stale else 0


if __name__ == "__main__":
    sys.exit(main())
