"""The small array interface that the intersector's formulas are written against.

Each formulation of :mod:`harness.custom.intersect` is written once, over
*component arrays* (``ox, oy, oz, dx, dy, dz``: one array per coordinate, one
element per ray) and a *backend* namespace ``xp``. The formulas use only

* the arithmetic operators ``+ - * /``, unary ``-``, and the comparisons
  ``< <= >= !=`` on arrays and backend scalars, and ``&`` on the masks they give;
* ``xp.where(mask, x, y)``: ``x`` where ``mask`` holds, else ``y``;
* ``xp.sqrt(x)``; ``xp.minimum(x, y)``, ``xp.maximum(x, y)``, both NaN if
  either argument is NaN (numpy's ``minimum``, LLVM's ``fminimum``);
* ``xp.inf``, ``xp.nan``, ``xp.scalar(x)``: constants in the backend's
  precision;
* ``xp.full(n, value)``, ``xp.full_index(n, value)``: ``n`` floats or int32
  sphere indices set to ``value``;
* ``xp.index(k)``: the sphere index ``k`` as an int32 scalar.

The per-call values (each sphere's centre and radius, ``tmin``, ``tmax``)
come from the caller, in whatever form the backend computes with in its
precision: numpy scalars of the dtype here (``tmin`` as the caller's Python
float, as numpy compares it), kernel parameters on Dr.Jit.

Backends: :class:`NumpyBackend` here (the ``naive-f32`` ... ``rtg-f64``
intersectors), and the Dr.Jit one in :mod:`harness.custom.drjit_backend`,
where the same lines trace one JIT kernel. Nothing in a formula may depend on
how a backend treats a NaN in ``!=`` (numpy: true, Dr.Jit's ordered compare:
false) or the sign of a zero from ``minimum``; the formulas mask the
discriminant's validity explicitly so that they do not.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class ArrayBackend(Protocol):
    """What a formulation may call (see the module docstring)."""

    name: str
    inf: Any
    nan: Any

    def scalar(self, x: float) -> Any: ...

    def full(self, n: int, value) -> Any: ...

    def full_index(self, n: int, value: int) -> Any: ...

    def index(self, k: int) -> Any: ...

    def where(self, mask, x, y) -> Any: ...

    def sqrt(self, x) -> Any: ...

    def minimum(self, x, y) -> Any: ...

    def maximum(self, x, y) -> Any: ...


class NumpyBackend:
    """numpy, every operation in ``dtype`` (float32 or float64), one ufunc call
    per formula line. Callers wrap the formulas in ``np.errstate`` (the
    formulas divide by zero and take square roots of NaN on purpose)."""

    name = "numpy"

    def __init__(self, dtype):
        self.dtype = np.dtype(dtype).type
        self.inf = self.dtype(np.inf)
        self.nan = self.dtype(np.nan)

    def scalar(self, x) -> np.floating:
        return self.dtype(x)

    def full(self, n: int, value) -> np.ndarray:
        return np.full(n, value, dtype=self.dtype)

    def full_index(self, n: int, value: int) -> np.ndarray:
        return np.full(n, value, dtype=np.int32)

    def index(self, k: int) -> np.int32:
        return np.int32(k)

    def components(self, xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """An (N, 3) array as three contiguous (N,) arrays in ``dtype``."""
        columns = np.ascontiguousarray(np.asarray(xyz, dtype=self.dtype).T)
        return columns[0], columns[1], columns[2]

    @staticmethod
    def where(mask, x, y):
        return np.where(mask, x, y)

    @staticmethod
    def sqrt(x):
        return np.sqrt(x)

    @staticmethod
    def minimum(x, y):
        return np.minimum(x, y)

    @staticmethod
    def maximum(x, y):
        return np.maximum(x, y)


NUMPY_BACKENDS = {"f32": NumpyBackend(np.float32), "f64": NumpyBackend(np.float64)}
