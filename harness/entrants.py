"""Entrants: everything that answers the intersector contract, in one registry.

The contract, for every registered intersector and every plugin::

    intersect(origins, directions, centers, radii, tmin, tmax) -> (t, index)

``origins``/``directions`` float32 (N, 3), directions not normalized;
``centers`` float32 (M, 3); ``radii`` float32 (M,); ``tmin``/``tmax`` Python
floats. ``t`` (N,) float, the parametric distance along the given direction
(``p = o + t d``), ``inf`` on a miss; ``index`` (N,) integer sphere index, -1
on a miss. Rays with a NaN or infinite component miss. A plugin may return a
third array, its outward unit normals at the hits, (N, 3) float (anything on a
miss): then those are what the normal check judges, and what the shader uses,
instead of normals rebuilt from ``t``.

The registry (:func:`registry`) maps every name to its :class:`Intersector`:
the numpy formulations (:mod:`harness.custom.intersect`), their Dr.Jit twins
(:mod:`harness.custom.drjit_backend`) and Mitsuba's entrants
(:mod:`harness.reference.entrants`). Its :data:`PROVIDERS` name those modules
as data, as packaging entry points do, and import them when the registry is
first asked; so this module sits below the renderers and imports none of
them, and Dr.Jit or Mitsuba load only when an entrant of theirs is called.
:func:`resolve` is the one resolver of every command: a registered name, or
``MODULE:FUNCTION`` for a plugin, which :func:`checked` wraps so that every
call checks the contract.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from harness import sandbox, sandbox_worker
from harness.errors import PluginError, SceneError
from harness.gate import PRECISIONS
from harness.records import t_precision
from harness.sandbox import DEFAULT_LIMITS, Limits

IntersectFn = Callable[..., tuple[np.ndarray, np.ndarray]]

DEFAULT_INTERSECTOR = "rtg-f32"


@dataclass(frozen=True)
class Intersector:
    """A named entrant with the contract of the module docstring."""

    name: str
    function: IntersectFn
    summary: str
    kind: str = "plugin"
    """Where it comes from: ``numpy``, ``drjit``, ``mitsuba`` (the registry's groups) or ``plugin``."""
    expect_as: tuple[str, ...] = ()
    """Further names whose ``[expect]`` entry in a scene file applies to it when it has none of its own: a
    Dr.Jit intersector computes what its numpy twin computes (:mod:`harness.custom.drjit_backend`)."""
    precision: str | None = None
    """Its precision class, ``f32`` or ``f64`` (:data:`harness.gate.PRECISIONS`): the ulps and the limits it
    is judged by. Declared (registered entrants; a plugin's ``PRECISION``, module or function attribute;
    ``--precision``), else None: the dtype of the ``t`` it returns decides."""

    handles_invalid: bool = False
    """It claims the documented outcome for invalid input (NaN, infinite or zero rays, degenerate spheres: a
    miss), so the stiff ``invalid`` family gates it. Registered entrants do; a plugin says so with a
    ``HANDLES_INVALID = True`` attribute on its function or module."""

    def precision_of(self, t) -> str:
        """The class its answer ``t`` is judged in: the declared one, else :func:`harness.records.t_precision`."""
        return self.precision or t_precision(t)

    def __call__(self, origins, directions, centers, radii, tmin, tmax):
        """``(t, index)``, whatever else the function returns."""
        result = self.function(origins, directions, centers, radii, tmin, tmax)
        return result[0], result[1]

    def answer(self, origins, directions, centers, radii, tmin, tmax):
        """``(t, index, normals)``: the normals the entrant returns, or None."""
        result = self.function(origins, directions, centers, radii, tmin, tmax)
        return result[0], result[1], (result[2] if len(result) > 2 else None)

    @property
    def expectation_names(self) -> tuple[str, ...]:
        """The ``[expect]`` keys that speak for this entrant, the first present one deciding."""
        return (self.name, *self.expect_as)


# --- the registry -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Provider:
    """A group of registered entrants: ``module.attribute`` is a ``{name: Intersector}`` mapping."""

    group: str
    module: str
    attribute: str

    def load(self) -> dict[str, Intersector]:
        return getattr(importlib.import_module(self.module), self.attribute)


PROVIDERS = (
    Provider("numpy", "harness.custom.intersect", "INTERSECTORS"),
    Provider("drjit", "harness.custom.drjit_backend", "DRJIT_INTERSECTORS"),
    Provider("mitsuba", "harness.reference.entrants", "MITSUBA_ENTRANTS"),
)
"""In listing order. Importing these modules loads neither Dr.Jit nor Mitsuba."""


def registry(*groups: str) -> dict[str, Intersector]:
    """Every registered entrant by name (or those of the named ``groups``), in :data:`PROVIDERS` order."""
    unknown = set(groups) - {p.group for p in PROVIDERS}
    if unknown:
        raise ValueError(f"unknown entrant groups {sorted(unknown)}")
    out: dict[str, Intersector] = {}
    for provider in PROVIDERS:
        if not groups or provider.group in groups:
            out.update(provider.load())
    return out


def resolve(spec: str, precision: str | None = None, limits: Limits = DEFAULT_LIMITS) -> Intersector:
    """A registered entrant by name, or a plugin ``MODULE:FUNCTION``.

    ``MODULE`` is a dotted module name found on ``sys.path`` or in the current
    directory, or a path to a ``.py`` file; it is imported in the plugin's own
    process (:func:`harness.sandbox.spawn`), never in the harness's, within
    ``limits``. A plugin's precision class: ``precision`` (the command line's
    ``--precision``), else the function's or the module's ``PRECISION``
    attribute, else its ``t`` dtype."""
    _check_precision(precision, "--precision")
    registered = registry()
    if spec in registered:
        return registered[spec]
    if ":" not in spec:
        raise PluginError(f"unknown intersector {spec!r} (registered: {', '.join(registered)}; "
                          "or MODULE:FUNCTION for a plugin)")
    module_name, _, function_name = spec.rpartition(":")
    isolated = sandbox.spawn(module_name, function_name, spec, limits)
    return _plugin(isolated, spec, precision, isolated.attributes)


def plugin(function, name: str, precision: str | None = None, limits: Limits = DEFAULT_LIMITS) -> Intersector:
    """A function of this process (the pytest fixture's) as an entrant, served by a forked child
    (:func:`harness.sandbox.fork`) within ``limits``; its precision class and its claim to handle invalid
    input read from ``precision`` or the function's or its module's ``PRECISION`` and ``HANDLES_INVALID``."""
    declared = sandbox_worker.attributes(function)
    return _plugin(sandbox.fork(function, name, limits), name, precision, declared)


def _check_precision(value, key: str) -> None:
    if value is not None and value not in PRECISIONS:
        raise PluginError(f"{key} must be one of {', '.join(PRECISIONS)}, got {value!r}")


def _plugin(isolated, name: str, precision: str | None, declared: dict) -> Intersector:
    _check_precision(declared.get("PRECISION"), f"plugin {name!r}: PRECISION")
    return Intersector(name, checked(isolated, name), f"plugin {name}",
                       precision=precision or declared.get("PRECISION"),
                       handles_invalid=bool(declared.get("HANDLES_INVALID")))


def check_expectations(path: Path, expect: dict[str, str]) -> None:
    """Every key of a scene's ``[expect]`` table names a registered entrant (a :class:`SceneError` naming
    the file and the key otherwise)."""
    registered = registry()
    for name in sorted(expect):
        if name not in registered:
            raise SceneError(path, f"expect.{name}", f"unknown key (allowed: {', '.join(sorted(registered))})")


def check_names(path: Path, key: str, names, also=()) -> None:
    """Every one of ``names`` (a scene file's ``key``) is a registered entrant or one of ``also``."""
    allowed = [*registry(), *also]
    for name in names:
        if name not in allowed:
            raise SceneError(path, key, f"unknown entrant {name!r} (registered: {', '.join(allowed)})")


def expected_verdict(expect: dict[str, str], intersector: Intersector) -> str:
    """``intersector``'s expected verdict from a scene's ``[expect]`` table: 'pass' unless it says otherwise."""
    for name in intersector.expectation_names:
        if name in expect:
            return expect[name]
    return "pass"


# --- plugins ----------------------------------------------------------------------------------------

def checked(isolated: IntersectFn, spec: str) -> IntersectFn:
    """Wrap a sandboxed plugin (its answer already arrays, :mod:`harness.sandbox_worker`) so that a broken
    contract is a :class:`PluginError`."""

    def intersect(origins, directions, centers, radii, tmin, tmax):
        n = len(origins)
        result = isolated(origins, directions, centers, radii, float(tmin), float(tmax))
        t, index = result[:2]
        if t.shape != (n,) or not np.issubdtype(t.dtype, np.floating):
            raise PluginError(f"plugin {spec!r}: t must be a float array of shape ({n},), "
                              f"got {t.dtype} {t.shape}")
        if index.shape != (n,) or not np.issubdtype(index.dtype, np.integer):
            raise PluginError(f"plugin {spec!r}: index must be an integer array of shape ({n},), "
                              f"got {index.dtype} {index.shape}")
        if np.any((index < -1) | (index >= len(radii))):
            raise PluginError(f"plugin {spec!r}: index must lie in [-1, {len(radii) - 1}]")
        if len(result) == 2:
            return t, index.astype(np.int32)
        normals = np.asarray(result[2])
        if normals.shape != (n, 3) or not np.issubdtype(normals.dtype, np.floating):
            raise PluginError(f"plugin {spec!r}: normals must be a float array of shape ({n}, 3), "
                              f"got {normals.dtype} {normals.shape}")
        return t, index.astype(np.int32), normals

    return intersect
