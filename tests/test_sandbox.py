"""Hostile plugins (issue 13, point 1): whatever a plugin does, the harness gives a named error, exit 2, and
no report that looks like a verdict; it never judges inputs the plugin changed, and it never ends.

Each plugin is a file written into ``tmp_path``; ``harness run`` judges it on the smallest shipped scene."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from harness.cli import main
from harness.entrants import plugin, resolve
from harness.errors import PluginEnded, PluginError
from harness.sandbox import Limits

SCENE = "single_flat_sphere"
SOUND = """
import numpy as np
from harness.custom.intersect import INTERSECTORS

def sound(o, d, c, r, tmin, tmax):
    return INTERSECTORS["rtg-f64"](o, d, c, r, tmin, tmax)
"""

HOSTILE = {
    # name: (module body; the function is `intersect`), the message's telling part
    "sys_exit_in_call": ("def intersect(o, d, c, r, tmin, tmax):\n    import sys; sys.exit(0)",
                         "tried to end the run during a call: raised SystemExit(0)"),
    "raise_system_exit": ("def intersect(o, d, c, r, tmin, tmax):\n    raise SystemExit(0)",
                          "raised SystemExit(0)"),
    "os_exit_in_call": ("def intersect(o, d, c, r, tmin, tmax):\n    import os; os._exit(0)",
                        "its process exited with code 0 during a call"),
    "sys_exit_at_import": ("import sys\nsys.exit(0)\ndef intersect(o, d, c, r, tmin, tmax):\n    pass",
                           "tried to end the run during its import"),
    "os_exit_at_import": ("import os\nos._exit(0)\ndef intersect(o, d, c, r, tmin, tmax):\n    pass",
                          "its process exited with code 0 during its import"),
    "segfault": ("def intersect(o, d, c, r, tmin, tmax):\n    import ctypes; ctypes.string_at(0)",
                 "killed by SIGSEGV during a call"),
    "hang": ("def intersect(o, d, c, r, tmin, tmax):\n    import time; time.sleep(600)",
             "did not return from a call within 2 s (the limit: --plugin-timeout)"),
    "hang_at_import": ("import time\ntime.sleep(600)\ndef intersect(o, d, c, r, tmin, tmax):\n    pass",
                       "did not return from its import within 2 s"),
    "keyboard_interrupt": ("def intersect(o, d, c, r, tmin, tmax):\n    raise KeyboardInterrupt",
                           "tried to end the run during a call: raised KeyboardInterrupt"),
    "allocates_without_bound": ("import numpy as np\ndef intersect(o, d, c, r, tmin, tmax):\n"
                                "    return np.ones(1 << 36), np.ones(1 << 36, int)",
                                "raised MemoryError"),
    "writes_its_input": ("def intersect(o, d, c, r, tmin, tmax):\n    d /= 2\n    return None",
                         "raised ValueError: output array is read-only"),
    "ragged_result": ("def intersect(o, d, c, r, tmin, tmax):\n    return [[1.0], [1.0, 2.0]], [0, 0]",
                      "t is not an array"),
    "object_result": ("def intersect(o, d, c, r, tmin, tmax):\n    return [object()] * len(o), [0] * len(o)",
                      "t is not a numeric array"),
}


def _write(tmp_path, body: str, name: str = "hostile") -> str:
    path = tmp_path / f"{name}.py"
    path.write_text(textwrap.dedent(body) + "\n")
    return f"{path}:intersect"


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_hostile_plugin_is_a_named_error_and_leaves_no_report(tmp_path, capsys, case):
    body, message = HOSTILE[case]
    reports = tmp_path / "reports"
    code = main(["run", SCENE, "--intersector", _write(tmp_path, body), "--reports", str(reports),
                 "--plugin-timeout", "2", "--plugin-memory", "1024"])
    out, err = capsys.readouterr()
    assert code == 2, f"case {case}: exit {code}\n{out}{err}"
    assert err.startswith("error: plugin ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, f"case {case}: {err}"
    assert not reports.exists() or not any(reports.iterdir()), f"case {case} left {list(reports.iterdir())}"


@pytest.mark.parametrize("case", ["os_exit_in_call", "sys_exit_in_call"])
def test_stiff_gives_no_verdict_for_a_plugin_that_ends(tmp_path, capsys, case):
    code = main(["stiff", "--intersector", _write(tmp_path, HOSTILE[case][0]), "--family", "far",
                 "--rays", "100", "--reports", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and HOSTILE[case][1] in err and err.count("\n") == 1, err


def test_the_oracle_judges_the_rays_it_sent_not_the_plugins_copy(tmp_path, capsys):
    """A plugin that normalizes its copy of the directions (made writable again) answers distances, not the
    parameter of the given direction: that is wrong on every hit, whatever it did to its inputs."""
    body = SOUND + textwrap.dedent("""
    def intersect(o, d, c, r, tmin, tmax):
        d = np.array(d, copy=False)
        try:
            d.setflags(write=True)
        except ValueError:
            d = d.copy()
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return sound(o, d, c, r, tmin, tmax)
    """)
    code = main(["run", SCENE, "--intersector", _write(tmp_path, body), "--reports", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert code == 1, out


def test_inputs_arrive_read_only_and_the_callers_arrays_are_untouched(tmp_path):
    (tmp_path / "probe.py").write_text(textwrap.dedent("""
    import numpy as np
    def intersect(o, d, c, r, tmin, tmax):
        flags = [a.flags.writeable for a in (o, d, c, r)]
        return np.full(len(o), float(sum(flags))), np.full(len(o), -1)
    """))
    probe = resolve(f"{tmp_path / 'probe.py'}:intersect")
    origins, directions = np.zeros((3, 3), np.float32), np.ones((3, 3), np.float32)
    t, _ = probe(origins, directions, np.zeros((1, 3), np.float32), np.ones(1, np.float32), 0.0, np.inf)
    assert t.tolist() == [0.0, 0.0, 0.0]


def test_a_function_of_this_process_that_exits_cannot_end_it():
    """The pytest fixture's path: a closure served by a forked child. If the sandbox failed, ``os._exit``
    would end this pytest session here."""
    import os

    calls = []

    def leaves(o, d, c, r, tmin, tmax):
        calls.append(1)  # in the child: this process's list stays empty
        os._exit(0)

    entrant = plugin(leaves, "tests:leaves", limits=Limits(call_seconds=10, memory_mib=1024))
    with pytest.raises(PluginEnded, match="exited with code 0 during a call"):
        entrant(np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32), np.zeros((1, 3), np.float32),
                np.ones(1, np.float32), 0.0, np.inf)
    assert calls == []


def test_a_sound_plugin_answers_through_the_sandbox_and_keeps_its_state(tmp_path):
    body = SOUND + "\nCALLS = []\ndef intersect(o, d, c, r, tmin, tmax):\n    CALLS.append(1)\n" \
                   "    t, i = sound(o, d, c, r, tmin, tmax)\n    return np.full(len(o), float(len(CALLS))), i\n"
    entrant = resolve(_write(tmp_path, body))
    rays = (np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]]), np.zeros((1, 3), np.float32),
            np.ones(1, np.float32), 0.0, np.inf)
    assert [float(entrant(*rays)[0][0]) for _ in range(3)] == [1.0, 2.0, 3.0]


@pytest.mark.parametrize("option,value,message", [
    ("--plugin-timeout", "0", "--plugin-timeout: must be > 0"),
    ("--plugin-memory", "10", "--plugin-memory: must be at least 64"),
])
def test_limits_are_checked(tmp_path, capsys, option, value, message):
    code = main(["run", SCENE, "--intersector", _write(tmp_path, SOUND.replace("def sound", "def intersect")),
                 option, value, "--reports", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and message in err, err


def test_a_contract_error_in_stiff_is_wrong_rays_but_an_ended_plugin_is_not():
    """The stiff stage tolerates a broken answer (counted as wrong rays) but not a plugin that ended."""
    assert not issubclass(PluginEnded, PluginError)
