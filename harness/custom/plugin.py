"""Choose the intersector under test: a registered name, or a user's function.

``MODULE:FUNCTION`` imports ``MODULE`` (a dotted module name found on
``sys.path`` or in the current directory, or a path to a ``.py`` file) only
when it is named, and wraps ``FUNCTION`` so that every call checks the
contract of :mod:`harness.custom.intersect`.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

import numpy as np

from harness.custom.intersect import INTERSECTORS, Intersector
from harness.errors import PluginError


def resolve_intersector(spec: str) -> Intersector:
    """A registered intersector, Dr.Jit intersector or Mitsuba entrant by name,
    or a plugin ``MODULE:FUNCTION``."""
    from harness.custom.drjit_backend import DRJIT_INTERSECTORS  # imports Dr.Jit only when called
    from harness.reference.entrants import MITSUBA_ENTRANTS  # imports Mitsuba only when called

    if spec in INTERSECTORS:
        return INTERSECTORS[spec]
    if spec in DRJIT_INTERSECTORS:
        return DRJIT_INTERSECTORS[spec]
    if spec in MITSUBA_ENTRANTS:
        return MITSUBA_ENTRANTS[spec]
    if ":" not in spec:
        raise PluginError(
            f"unknown intersector {spec!r} (registered: "
            f"{', '.join([*INTERSECTORS, *DRJIT_INTERSECTORS, *MITSUBA_ENTRANTS])}; "
            "or MODULE:FUNCTION for a plugin)")
    module_name, _, function_name = spec.rpartition(":")
    module = _import(module_name, spec)
    function = getattr(module, function_name, None)
    if not callable(function):
        raise PluginError(f"plugin {spec!r}: module {module_name!r} has no function {function_name!r}")
    return Intersector(spec, checked(function, spec), f"plugin {spec}")


def _import(module_name: str, spec: str):
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                raise PluginError(f"plugin {spec!r}: no such file {module_name!r}")
            module_spec = importlib.util.spec_from_file_location(path.stem, path)
            module = importlib.util.module_from_spec(module_spec)
            module_spec.loader.exec_module(module)
            return module
        if "" not in sys.path and str(Path.cwd()) not in sys.path:
            sys.path.insert(0, str(Path.cwd()))
        return importlib.import_module(module_name)
    except PluginError:
        raise
    except Exception as e:  # a user's module may raise anything while importing
        raise PluginError(f"plugin {spec!r}: cannot import {module_name!r}: {type(e).__name__}: {e}") from None


def checked(function, spec: str):
    """Wrap a plugin so that a broken contract is a :class:`PluginError`."""

    def intersect(origins, directions, centers, radii, tmin, tmax):
        n = len(origins)
        try:
            result = function(origins, directions, centers, radii, float(tmin), float(tmax))
        except Exception as e:
            raise PluginError(f"plugin {spec!r} raised {type(e).__name__}: {e}") from None
        if not (isinstance(result, tuple) and len(result) == 2):
            raise PluginError(f"plugin {spec!r} must return a tuple (t, index), got {type(result).__name__}")
        t, index = (np.asarray(x) for x in result)
        if t.shape != (n,) or not np.issubdtype(t.dtype, np.floating):
            raise PluginError(f"plugin {spec!r}: t must be a float array of shape ({n},), "
                              f"got {t.dtype} {t.shape}")
        if index.shape != (n,) or not np.issubdtype(index.dtype, np.integer):
            raise PluginError(f"plugin {spec!r}: index must be an integer array of shape ({n},), "
                              f"got {index.dtype} {index.shape}")
        if np.any((index < -1) | (index >= len(radii))):
            raise PluginError(f"plugin {spec!r}: index must lie in [-1, {len(radii) - 1}]")
        return t, index.astype(np.int32)

    return intersect
