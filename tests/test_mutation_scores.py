"""tools/mutation_scores.py: scores from mutmut's result files, equivalents, stale records, the README block."""

from __future__ import annotations

import json

from tools import mutation_scores as scores


def _meta(folder, module_file: str, codes: dict) -> None:
    path = folder / "harness" / f"{module_file}.meta"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"exit_code_by_key": codes}))


def test_scores_per_module_count_equivalents_out_and_flag_stale_records(tmp_path, monkeypatch, capsys):
    _meta(tmp_path, "gate.py", {f"harness.gate.x_evaluate__mutmut_{k}": 1 for k in range(1, 10)}
          | {"harness.gate.x_evaluate__mutmut_10": 0})
    _meta(tmp_path, "compare/stats.py", {"harness.compare.stats.xǁZǁp__mutmut_1": 1,
                                         "harness.compare.stats.xǁZǁp__mutmut_2": 0,
                                         "harness.compare.stats.x_f__mutmut_1": 33,
                                         "harness.compare.stats.x_f__mutmut_2": None,
                                         "harness.compare.stats.x_f__mutmut_3": -6,
                                         "harness.compare.stats.x_f__mutmut_4": 36})
    equivalents = tmp_path / "equivalent.toml"
    equivalents.write_text('[mutant."harness.compare.stats.xǁZǁp__mutmut_2"]\nreason = "same"\n'
                           '[mutant."harness.gate.x_evaluate__mutmut_3"]\nreason = "now killed"\n')
    monkeypatch.setattr(scores, "EQUIVALENT", equivalents)
    rows = {r["module"]: r for r in scores.score_rows(scores.outcomes(tmp_path), scores.equivalents())}
    assert rows["harness.gate"]["killed"] == 9 and rows["harness.gate"]["survived"] == 1
    assert rows["harness.gate"]["score"] == 0.9
    stats = rows["harness.compare.stats"]
    assert (stats["killed"], stats["equivalent"], stats["no tests"], stats["not run"]) == (1, 1, 1, 1)
    assert (stats["crashed"], stats["other"]) == (1, 1), "SIGABRT is a crash, a timeout another outcome"
    assert stats["score"] == 0.5, "killed or crashed over the run, non-equivalent mutants: a mutant no test " \
                                  "reaches counts, and so does a timeout"
    assert scores.main(["--mutants", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "harness.gate.x_evaluate__mutmut_3 is killed: remove its entry" in err
    assert "harness.compare.stats" in err.splitlines()[-1], "under the goal, and not wholly run"


def test_the_readme_block_is_replaced_not_appended(tmp_path, monkeypatch):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n## Mutation testing\n\ntext\n\n{scores.MARKER}\n\n## Next\n")
    monkeypatch.setattr(scores, "ROOT", tmp_path)
    rows = scores.score_rows({"harness.gate.x_e__mutmut_1": "killed"}, {})
    scores.write_readme(rows)
    scores.write_readme(rows)
    text = readme.read_text()
    assert text.count("| `harness.gate` | 1 | 1 |") == 1 and text.count("| all |") == 1
    assert text.index("| all |") < text.index("## Next") and "Measured " in text


OLD_BLOCK = """Measured 2026-12-20 on commit `9035c73` (`make mutate`; a partial run):

| module | mutants | killed | crashed | survived | equivalent | no tests | other | not run | score |
| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |
| `harness.gate` | 39 | 37 | 0 | 0 | 2 | 0 | 0 | 0 | 100% |
| `harness.oracle.gaps` | 387 | 0 | 0 | 0 | 0 | 0 | 0 | 387 | - |
| `harness.store` | 747 | 552 | 0 | 12 | 16 | 0 | 0 | 167 | 98% |
| all | 1173 | 589 | 0 | 12 | 18 | 0 | 0 | 554 | 98% |
"""


def test_a_partial_run_replaces_the_rows_of_the_modules_it_ran_and_keeps_the_others_with_their_date(
        tmp_path, monkeypatch):
    """A later run of some modules only (mutmut run NAME ...): their rows are today's, each other module
    keeps its row from the README as it was, dated with the run it came from (the old table's one date), and
    the total is summed over the rows shown."""
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{scores.MARKER}\n\n{OLD_BLOCK}\n## Next\n")
    monkeypatch.setattr(scores, "ROOT", tmp_path)
    found = {f"harness.oracle.gaps.x_g__mutmut_{k}": "killed" for k in range(9)} | {
        "harness.oracle.gaps.x_g__mutmut_9": "survived", "harness.store.x_s__mutmut_1": "not checked"}
    scores.write_readme(scores.score_rows(found, {}))
    text = readme.read_text()
    today = f"{scores.datetime.date.today().isoformat()} `"
    lines = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| ")}
    assert lines["| `harness.oracle.gaps`"].startswith("| `harness.oracle.gaps` | 10 | 9 | 0 | 1 |")
    assert " | 90% | " + today in lines["| `harness.oracle.gaps`"]
    assert lines["| `harness.gate`"] == ("| `harness.gate` | 39 | 37 | 0 | 0 | 2 | 0 | 0 | 0 | 100% "
                                         "| 2026-12-20 `9035c73` |")
    assert lines["| `harness.store`"].endswith("| 167 | 98% | 2026-12-20 `9035c73` |"), "not run again: kept"
    assert lines["| all"].startswith("| all | 796 | 598 | 0 | 13 | 18 |"), lines["| all"]
    assert "keep the date and commit they were measured on" in text and text.count("| all |") == 1
    # Written again from the same record: the kept rows keep their own dates, not the block's new one.
    scores.write_readme(scores.score_rows(found, {}))
    assert readme.read_text().count("2026-12-20 `9035c73` |") == 2
