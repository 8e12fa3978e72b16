"""Determinism, atomic writes under SIGKILL, concurrent runs, non-finite output, escaping."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from harness.cli import main
from harness.store import read_render
from tests.conftest import MINIMAL_SCENE, stable_results, write_scene


def test_two_runs_give_identical_results(tmp_path, capsys):
    scenes = ["far_sphere", "glass_ball", "huge_ground_sphere"]
    for k in range(2):
        assert main(["run", *scenes, "--reports", str(tmp_path / str(k))]) == 0
    capsys.readouterr()
    a, b = (json.loads((tmp_path / str(k) / "latest" / "results.json").read_text()) for k in range(2))
    assert stable_results(a) == stable_results(b)


WRITER = """
import sys, numpy as np
from harness.records import Hits, Render, Surface
from harness.store import write_render
n = 512 * 512
render = Render(Hits(np.ones(n), np.zeros(n, dtype=np.int32)), Surface(np.zeros((n, 3)), np.zeros((n, 3))),
                np.random.default_rng(1).random((512, 512, 3)).astype(np.float32))
print("ready", flush=True)
while True:
    write_render(sys.argv[1], render, (512, 512), {"round": "new"})
"""


def test_sigkill_mid_write_leaves_the_previous_file_intact(tmp_path):
    from harness.records import Hits, Render, Surface
    from harness.store import write_render

    path = tmp_path / "reference.exr"
    n = 4 * 4
    old = Render(Hits(np.ones(n), np.zeros(n, dtype=np.int32)), Surface(np.zeros((n, 3)), np.zeros((n, 3))),
                 np.zeros((4, 4, 3), np.float32))
    write_render(path, old, (4, 4), {"round": "old"})
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).parent.parent)
    assert proc.stdout.readline().strip() == "ready"
    for delay in (0.05, 0.13, 0.21):  # kill at different points of successive writes
        time.sleep(delay)
        _, provenance, _ = read_render(path)  # always a complete file, old or new
        assert provenance["round"] in ("old", "new")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _, provenance, _ = read_render(path)
    assert provenance["round"] in ("old", "new")


def test_two_runs_at_once_use_separate_folders(tmp_path):
    reports = tmp_path / "reports"
    cmd = [sys.executable, "-m", "harness", "run", "single_flat_sphere", "three_overlapping_spheres",
           "--reports", str(reports)]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    runs = [d for d in reports.iterdir() if d.is_dir() and not d.is_symlink()]
    assert len(runs) == 2
    for run in runs:
        assert json.loads((run / "results.json").read_text())["verdict"] == "pass"


def test_nonfinite_colour_fails_and_shows(tmp_path, monkeypatch, capsys):
    import harness.custom.render as render

    original = render.shade

    def nan_shade(*args, **kwargs):
        radiance = original(*args, **kwargs)
        radiance[::50] = np.nan
        return radiance

    monkeypatch.setattr(render, "shade", nan_shade)
    assert main(["run", "far_sphere", "--reports", str(tmp_path)]) == 1
    record = json.loads((tmp_path / "latest" / "results.json").read_text())["scenes"][0]
    shading = record["metrics"]["shading"]
    assert shading["nonfinite_pixels"] > 0 and shading["abs_err_max"] == "nan"
    assert "shading" in record["failed_stages"]


def test_html_in_descriptions_and_plugin_names_is_escaped(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    scenes = tmp_path / "scenes"
    write_scene(scenes / "xss", MINIMAL_SCENE.replace('description = "test scene"',
                                                      'description = "<script>alert(1)</script> caf\\u00e9"'))
    assert main(["reference", "--scenes", str(scenes)]) == 0
    folder = tmp_path / "<img src=x onerror=alert(2)>"
    folder.mkdir()
    (folder / "evil.py").write_text("from harness.custom.intersect import INTERSECTORS\n"
                                    "def f(*a):\n    return INTERSECTORS['rtg-f64'](*a)\n")
    name = f"{folder / 'evil.py'}:f"
    assert main(["run", "--scenes", str(scenes), "--reports", str(tmp_path / "r"), "--intersector", name]) == 0
    capsys.readouterr()
    pages = list((tmp_path / "r" / "latest").rglob("*.html"))
    assert pages
    for page in pages:
        text = page.read_text()
        assert "<script>alert(1)" not in text and "<img src=x" not in text, page
    index = (tmp_path / "r" / "latest" / "xss" / "index.html").read_text()
    assert "&lt;script&gt;alert(1)&lt;/script&gt; café" in index and "&lt;img src=x onerror=alert(2)&gt;" in index


def test_plugins_are_imported_only_when_named(tmp_path, capsys, monkeypatch):
    """A module beside the working directory is not imported by a default run."""
    marker = tmp_path / "imported.txt"
    (tmp_path / "sneaky.py").write_text(f"open({str(marker)!r}, 'w').write('yes')\n"
                                        "def f(*a):\n    raise RuntimeError\n")
    monkeypatch.chdir(tmp_path)
    assert main(["run", "single_flat_sphere", "--reports", str(tmp_path / "r")]) == 0
    assert not marker.exists()
