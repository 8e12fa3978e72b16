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
