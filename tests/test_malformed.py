"""The malformed-input corpus (tests/malformed/): every file is refused through
the CLI with one line naming the file and the key, the reason word for word
(tests/malformed/expected.toml), exit code 2, no traceback, and nothing written.
Scene folder names are checked too."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest

from harness.cli import main
from tests.conftest import MINIMAL_SCENE, write_scene

CORPUS = Path(__file__).parent / "malformed"
EXPECTED = tomllib.loads((CORPUS / "expected.toml").read_text(encoding="utf-8"))


def test_corpus_is_large_and_complete():
    files = {p.stem for p in CORPUS.glob("*.toml")} - {"expected"}
    assert files == set(EXPECTED) and len(files) >= 30


@pytest.mark.parametrize("case", sorted(EXPECTED))
@pytest.mark.parametrize("command", ["run", "reference"])
def test_refused_with_one_line(tmp_path, capsys, monkeypatch, case, command):
    monkeypatch.delenv("CI", raising=False)
    scenes = tmp_path / "scenes"
    (scenes / case).mkdir(parents=True)
    shutil.copyfile(CORPUS / f"{case}.toml", scenes / case / "scene.toml")
    reports = tmp_path / "reports"
    extra = ["--reports", str(reports)] if command == "run" else []
    code = main([command, "--scenes", str(scenes), *extra])
    out, err = capsys.readouterr()
    expected = EXPECTED[case]
    assert code == 2, out + err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    prefix = f"error: {scenes / case / 'scene.toml'}: {expected['key']}: "
    if "reason" in expected:  # the message is the product: word for word
        assert err == f"{prefix}{expected['reason']}\n", err
    else:
        assert err.startswith(prefix + expected["starts"]), err
    assert not reports.exists() and sorted(p.name for p in (scenes / case).iterdir()) == ["scene.toml"]


@pytest.mark.parametrize("folder", ["..x", "a b", "<script>", "caf\u00e9", "-dash",
                                    # what a run writes beside its scene folders (any case)
                                    "index.html", "results.json", "sweep", "Index.HTML", "viewer.js"])
def test_bad_scene_folder_names(tmp_path, capsys, folder):
    scenes = tmp_path / "scenes"
    write_scene(scenes / folder, MINIMAL_SCENE)
    assert main(["run", "--scenes", str(scenes), "--reports", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "(scene name)" in err and err.count("\n") == 1 and not (tmp_path / "r").exists()
