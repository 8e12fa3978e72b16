"""The import rules (``[tool.importlinter]`` in pyproject.toml) hold, a planted violation breaks them, and
library modules stay small."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
MAX_MODULE_LINES = 550
"""'No library module over about 500 lines' (the redesign's rule), with a margin for a docstring."""


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=300)


def test_the_import_rules_hold():
    result = _lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


@pytest.mark.parametrize("module,planted,broken", [
    ("scene.py", "from harness.custom import shade", "harness.compare is not allowed to import harness.custom"),
    ("compare/classify.py", "from harness.custom.intersect import FORMULATIONS", "harness.compare is not allowed"),
    ("report/html.py", "from harness.run import run_scene", "harness.report is not allowed to import harness.run"),
    ("custom/render.py", "import mitsuba", "harness.custom is not allowed to import mitsuba"),
    ("oracle/exact.py", "from harness.compare import judge", "harness.oracle is not allowed to import harness.compare"),
])
def test_a_planted_lazy_import_breaks_them(tmp_path, module, planted, broken):
    """An import inside a function counts: the rules see lazy imports, which a renderer-free module could
    otherwise hide."""
    shutil.copytree(ROOT / "harness", tmp_path / "harness", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copyfile(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    path = tmp_path / "harness" / module
    path.write_text(path.read_text() + f"\n\ndef _planted():\n    {planted}  # noqa\n")
    result = _lint(tmp_path)
    assert result.returncode != 0 and broken in result.stdout, result.stdout + result.stderr


def test_a_new_module_must_be_given_a_layer(tmp_path):
    """``exhaustive``: a module that no layer names breaks the rules, so the layers stay the whole map."""
    shutil.copytree(ROOT / "harness", tmp_path / "harness", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copyfile(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    (tmp_path / "harness" / "helpers.py").write_text('"""Somewhere to put things."""\n')
    result = _lint(tmp_path)
    assert result.returncode != 0 and "harness.helpers" in result.stdout, result.stdout + result.stderr


def test_library_modules_are_small():
    sizes = {p.relative_to(ROOT).as_posix(): len(p.read_text().splitlines()) for p in (ROOT / "harness").rglob("*.py")}
    too_long = {path: n for path, n in sizes.items() if n > MAX_MODULE_LINES}
    assert not too_long, too_long
