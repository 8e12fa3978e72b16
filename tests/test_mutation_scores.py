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
    scores.write_readme(scores.table(rows))
    scores.write_readme(scores.table(rows))
    text = readme.read_text()
    assert text.count("| `harness.gate` | 1 | 1 |") == 1 and text.count("| all |") == 1
    assert text.index("| all |") < text.index("## Next") and "Measured " in text
