"""The CLI's last lines of defence (issue 13, point 4 and 6): a signal ends a run with one line, exit 130 and
nothing half-written; a bug of the harness is one line with exit 4, never a traceback."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import harness.cli as cli
from harness.cli import main

ROOT = Path(__file__).resolve().parent.parent

SLOW_PLUGIN = """
import pathlib, time
def intersect(o, d, c, r, tmin, tmax):
    pathlib.Path({marker!r}).touch()
    time.sleep(600)
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_is_one_line_exit_130_and_no_report(tmp_path, signum):
    marker = tmp_path / "called"
    (tmp_path / "slow.py").write_text(SLOW_PLUGIN.format(marker=str(marker)))
    reports = tmp_path / "reports"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen([sys.executable, "-m", "harness", "run", "single_flat_sphere", "--intersector",
                                f"{tmp_path / 'slow.py'}:intersect", "--reports", str(reports)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    while not marker.exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.1)
    assert marker.exists(), process.communicate()
    process.send_signal(signum)
    out, err = process.communicate(timeout=60)
    name = signal.Signals(signum).name
    assert process.returncode == 130, (out, err)
    assert err.strip() == f"harness: interrupted ({name}); nothing half-written was left", err
    assert not reports.exists() or [p.name for p in reports.iterdir()] == [], list(reports.iterdir())


@pytest.fixture(scope="module")
def large_scene(tmp_path_factory):
    """diffuse_shadows_ground at 1024 x 768 (past harness.run_tiles.FORK_PIXELS_MIN: judged in forked
    workers) with its Mitsuba reference, rendered here."""
    scenes = tmp_path_factory.mktemp("large") / "scenes"
    text = (ROOT / "reference_scenes" / "diffuse_shadows_ground" / "scene.toml").read_text()
    folder = scenes / "large"
    folder.mkdir(parents=True)
    (folder / "scene.toml").write_text(text.replace("width = 200", "width = 1024").replace("height = 150",
                                                                                            "height = 768"))
    env = {k: v for k, v in os.environ.items() if k != "CI"}  # CI refuses to render references
    subprocess.run([sys.executable, "-m", "harness", "reference", "large", "--scenes", str(scenes)], env=env,
                   check=True, capture_output=True, timeout=300)
    return scenes


def _children(pid: int) -> list[int]:
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return found


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_a_signal_while_forked_workers_judge_is_one_line_exit_130_and_leaves_nothing(large_scene, tmp_path, how):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) or SIGTERM to the harness alone, while
    its forked workers judge the tiles of a large image: exit 130 with the one line, within seconds, no
    process of the group left, nothing in the reports (no report, no custom.exr, no maps, no temporary file)."""
    reports = tmp_path / "reports"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen([sys.executable, "-m", "harness", "run", "large", "--scenes", str(large_scene),
                                "--no-stiff", "--reports", str(reports)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    deadline = time.monotonic() + 120
    while len(_children(process.pid)) < 2 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    workers = _children(process.pid)
    assert len(workers) >= 2, ("no forked workers seen", process.poll())
    if how == "ctrl-c":
        os.killpg(process.pid, signal.SIGINT)
    else:
        process.send_signal(signal.SIGTERM)
    try:
        out, err = process.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
    name = "SIGINT" if how == "ctrl-c" else "SIGTERM"
    assert process.returncode == 130, (out, err)
    assert err.strip() == f"harness: interrupted ({name}); nothing half-written was left", err
    left = [pid for pid in workers if Path(f"/proc/{pid}").exists()
            and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]
    assert left == [], f"workers {left} outlived the run"
    assert not reports.exists() or [p.name for p in reports.iterdir()] == [], sorted(reports.rglob("*"))


def test_an_internal_error_is_one_line_exit_4(monkeypatch, capsys):
    def broken(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setitem(cli.COMMANDS, "intersectors", broken)
    monkeypatch.delenv("HARNESS_TRACEBACK", raising=False)
    assert main(["intersectors"]) == 4
    err = capsys.readouterr().err
    assert err.startswith("internal error: ZeroDivisionError: division by zero (at test_cli.py:")
    assert err.count("\n") == 1 and "please report it" in err and "Traceback" not in err


HEAVY_PACKAGES = ("numpy", "mitsuba", "drjit", "matplotlib", "colour")
"""What ``harness --help`` must not load: numpy alone took about 170 ms of its 0.66 s (issue 15, point 4)."""

HELP_IMPORTS = f"""
import contextlib, io, sys
from harness.cli import COMMANDS, build_parser
for argv in [["--help"]] + [[name, "--help"] for name in COMMANDS]:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        try:
            build_parser().parse_args(argv)
        except SystemExit:
            pass
    assert "usage: harness" in out.getvalue(), argv
print(sorted(m for m in sys.modules if m.split(".")[0] in {set(HEAVY_PACKAGES)!r}))
"""


def test_help_loads_no_numpy_nor_a_renderer():
    """Building the parser and printing every command's --help imports none of :data:`HEAVY_PACKAGES`: the
    heavy modules are imported inside the commands (a fresh interpreter, since this one has them loaded)."""
    result = subprocess.run([sys.executable, "-c", HELP_IMPORTS], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]", f"--help imported {result.stdout.strip()}"


def test_bench_help_defaults_are_the_workloads():
    """The bench parser's plain numbers (kept free of numpy) are :mod:`harness.bench.workload`'s."""
    from harness.bench import workload
    from harness.cli import bench

    assert (bench.DEFAULT_SEED, bench.QUICK_RAYS) == (workload.DEFAULT_SEED, workload.QUICK_RAYS)


def test_main_gives_back_the_callers_signal_handlers(capsys):
    """main() handles SIGPIPE, SIGTERM and SIGINT while it runs and restores the caller's after: a test
    process left with SIGPIPE's default was killed by a later write to a closed pipe (pytest exit 141)."""
    before = {signum: signal.getsignal(signum) for signum in cli.HANDLED}
    assert main(["intersectors"]) == 0
    assert {signum: signal.getsignal(signum) for signum in cli.HANDLED} == before
    assert "rtg-f32" in capsys.readouterr().out
