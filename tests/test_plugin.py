"""Plugin intersectors: loading by MODULE:FUNCTION and contract checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from harness.entrants import resolve
from harness.errors import PluginError

PLUGIN_FILE = Path(__file__).parent / "plugins" / "faulty.py"
RAYS = (np.float32([[0, 0, 5], [0, 3, 5]]), np.float32([[0, 0, -1], [0, 0, -1]]),
        np.zeros((1, 3), np.float32), np.ones(1, np.float32), 0.0, np.inf)


@pytest.mark.parametrize("spec", ["tests.plugins.faulty:correct", f"{PLUGIN_FILE}:correct"])
def test_loads_by_module_or_file(spec):
    intersector = resolve(spec)
    t, index = intersector(*RAYS)
    assert t.tolist() == [4.0, np.inf] and index.tolist() == [0, -1]
    assert intersector.name == spec


def test_registered_names_resolve():
    assert resolve("naive-f64").name == "naive-f64"


@pytest.mark.parametrize("spec,message", [
    ("no-such-intersector", "unknown intersector"),
    ("tests.plugins.no_such_module:f", "cannot import"),
    ("tests.plugins.faulty:missing", "has no function"),
    ("tests.plugins.faulty:not_callable", "has no function"),
    ("/no/such/file.py:f", "no such file"),
])
def test_load_errors(spec, message):
    with pytest.raises(PluginError, match=message):
        resolve(spec)


@pytest.mark.parametrize("function,message", [
    ("wrong_shape", "shape"),
    ("wrong_dtype", "integer array"),
    ("raises", "raised ValueError: boom"),
])
def test_contract_errors(function, message):
    intersector = resolve(f"tests.plugins.faulty:{function}")
    with pytest.raises(PluginError, match=message):
        intersector(*RAYS)


def test_precision_is_declared_or_taken_from_t(tmp_path, monkeypatch):
    """The precision class: --precision first, then the function's or the module's PRECISION, then t's dtype."""
    module = tmp_path / "declared.py"
    module.write_text("import numpy as np\nPRECISION = 'f32'\n"
                      "def f(o, d, c, r, tmin, tmax):\n    return np.full(len(o), np.inf), np.full(len(o), -1)\n"
                      "def g(o, d, c, r, tmin, tmax):\n    return f(o, d, c, r, tmin, tmax)\ng.PRECISION = 'f64'\n")
    assert resolve(f"{module}:f").precision == "f32"
    assert resolve(f"{module}:g").precision == "f64"
    assert resolve(f"{module}:f", precision="f64").precision == "f64"
    undeclared = resolve("tests.plugins.faulty:correct")
    assert undeclared.precision is None
    assert undeclared.precision_of(np.zeros(1, np.float32)) == "f32"
    assert undeclared.precision_of(np.zeros(1)) == "f64"
    assert resolve("rtg-f32").precision == "f32" and resolve("mitsuba-llvm").precision == "f32"
    (tmp_path / "bad.py").write_text("PRECISION = 'f16'\ndef f(*a):\n    pass\n")
    with pytest.raises(PluginError, match="PRECISION must be one of f32, f64"):
        resolve(f"{tmp_path / 'bad.py'}:f")


def test_a_declared_precision_sets_the_limits(tmp_path, capsys):
    """A float32 routine that returns float64 t is judged as float64 unless it says otherwise: the same code
    fails far_sphere's float64 limits and passes its float32 ones when declared."""
    from harness.cli import main

    plugin = tmp_path / "widened.py"
    plugin.write_text("from harness.custom.intersect import INTERSECTORS\n"
                      "def intersect(o, d, c, r, tmin, tmax):\n"
                      "    t, i = INTERSECTORS['rtg-f32'](o, d, c, r, tmin, tmax)\n"
                      "    return t.astype('float64'), i\n")
    args = ["run", "far_sphere", "--intersector", f"{plugin}:intersect", "--reports", str(tmp_path / "r"),
            "--no-stiff"]
    assert main(args) == 1
    assert "; limit 1e-07 rad: " in capsys.readouterr().out  # float64's normal limit
    assert main([*args, "--precision", "f32"]) == 0, capsys.readouterr().out


NORMALS_PLUGIN = '''
import numpy as np
from harness.custom.intersect import INTERSECTORS

def _normals(o, d, c, t, i):
    p = o.astype(np.float64) + np.where(i >= 0, t, 0)[:, None] * d.astype(np.float64)
    n = p - c.astype(np.float64)[np.maximum(i, 0)]
    return n / np.linalg.norm(n, axis=1, keepdims=True)

def reprojected(o, d, c, r, tmin, tmax):
    """float32 t, and normals from the float32 hit point taken in float64 (as a renderer that reprojects)."""
    t, i = INTERSECTORS["rtg-f32"](o, d, c, r, tmin, tmax)
    return t, i, _normals(o, d, c, t, i)

def flipped(o, d, c, r, tmin, tmax):
    t, i, n = reprojected(o, d, c, r, tmin, tmax)
    return t, i, -n

def badly_shaped(o, d, c, r, tmin, tmax):
    t, i = INTERSECTORS["rtg-f32"](o, d, c, r, tmin, tmax)
    return t, i, np.zeros((len(t), 2))
'''


@pytest.mark.parametrize("function,code", [("reprojected", 0), ("flipped", 1)])
def test_returned_normals_are_judged(tmp_path, capsys, function, code):
    """A plugin's own normals are what the normal check judges (and the shader uses): flipped ones fail it."""
    import json

    from harness.cli import main

    (tmp_path / "normals_plugin.py").write_text(NORMALS_PLUGIN)
    args = ["run", "diffuse_shadows_ground", "--intersector", f"{tmp_path / 'normals_plugin.py'}:{function}",
            "--no-stiff", "--reports", str(tmp_path / "r"), "--json", str(tmp_path / "r.json")]
    assert main(args) == code, capsys.readouterr().out
    hits = json.loads((tmp_path / "r.json").read_text())["scenes"][0]["metrics"]["hits"]
    assert hits["normals_from_entrant"] == 1
    assert (hits["normal_err_max_rad"] < 1e-3) == (code == 0)
    if code:
        assert hits["normal_err_max_rad"] > 3.0  # pi: the opposite direction


def test_badly_shaped_normals_break_the_contract(tmp_path):
    (tmp_path / "normals_plugin.py").write_text(NORMALS_PLUGIN)
    intersector = resolve(f"{tmp_path / 'normals_plugin.py'}:badly_shaped")
    with pytest.raises(PluginError, match=r"normals must be a float array of shape \(2, 3\)"):
        intersector.answer(*RAYS)
