"""The CLI's last lines of defence (issue 13, point 4 and 6): a signal ends a run with one line, exit 130 and
nothing half-written; a bug of the harness is one line with exit 4, never a traceback."""

from __future__ import annotations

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
