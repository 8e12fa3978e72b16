"""The README stays true: its plugin example runs, its gate table lists every
threshold with its default, its quick start is the two commands."""

from __future__ import annotations

import re
from pathlib import Path

from harness.cli import main
from harness.gate import THRESHOLDS

README = (Path(__file__).parent.parent / "README.md").read_text()


def test_quick_start_is_two_commands():
    block = README.split("## Quick start", 1)[1].split("```sh", 1)[1].split("```", 1)[0]
    assert block.split() == ["make", "report", "make", "test"]


def test_gate_table_matches_defaults():
    for t in THRESHOLDS:
        row = re.search(rf"^\| `{t.key}` \| `([^`]+)` \| `([^`]+)` \|", README, re.M)
        assert row, f"README gate table lacks {t.key}"
        assert eval(row.group(1)) == t.default_for("f32"), t.key
        assert eval(row.group(2)) == t.default_for("f64"), t.key
    keys = re.findall(r"^\| `(\w+)` \| `", README.split("## The gate", 1)[1].split("##", 1)[0], re.M)
    assert keys == [t.key for t in THRESHOLDS]


def test_plugin_example_passes_the_shipped_scenes(tmp_path, monkeypatch, capsys):
    code = README.split("A short example, `my_tracer.py`:", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    (tmp_path / "my_tracer.py").write_text(code)
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--intersector", "my_tracer:intersect", "--reports", str(tmp_path / "r")]) == 0, \
        capsys.readouterr().out


def test_layout_names_every_module():
    """The README's layout section names every module of the package (and names no module that is gone)."""
    layout = README.split("## Layout", 1)[1].split("```", 2)[1]
    root = Path(__file__).parent.parent / "harness"
    named = set(re.findall(r"^\s+(\w+\.py|\w+/)", layout, re.M))
    modules = {p.name for p in root.rglob("*.py") if p.name != "__init__.py"} | {
        p.name + "/" for p in root.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    assert modules <= named, f"not in the README's layout: {sorted(modules - named)}"
    assert named - {"templates/", "harness/"} <= modules | {"templates/"}, sorted(named - modules)


def test_contents_link_every_section_and_pictures_exist():
    """The table of contents names every section, in order, and every picture the README shows is in the
    repository (`make readme-pictures` regenerates them)."""
    headings = re.findall(r"^## (.+)$", README, re.M)
    assert headings[0] == "Contents"
    linked = re.findall(r"\[([^\]]+)\]\(#[a-z0-9-]+\)", README.split("## Contents", 1)[1].split("\n## ", 1)[0])
    assert linked == headings[1:]
    root = Path(__file__).parent.parent
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert pictures and all((root / p).is_file() for p in pictures), pictures
