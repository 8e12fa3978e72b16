"""The custom intersector on Dr.Jit: the formulas of :mod:`harness.custom.intersect`,
line for line, traced into one JIT kernel per call.

Registered in :data:`DRJIT_INTERSECTORS` (kept apart from
:data:`harness.custom.intersect.INTERSECTORS`, which is numpy-only and keyed by
the stiff thresholds): ``naive-f32-drjit``, ``stable-f32-drjit``,
``rtg-f32-drjit`` and their ``-f64-drjit`` twins. Same contract as every
intersector (numpy in, numpy out)::

    intersect(origins, directions, centers, radii, tmin, tmax) -> (t, index)

How a call runs: the (N, 3) ray arrays are handed to Dr.Jit without a copy
and the kernel gathers their components; the loop over the spheres of
:func:`harness.custom.intersect.closest_hit` builds one traced expression,
evaluated once by ``dr.eval`` at the end, so the whole brute-force search is
a single kernel that reads each ray once and writes ``t`` and the index once.
That loop takes one of two forms, with the same bits (:meth:`DrJitIntersector.trace`;
``tests/test_drjit_backend.py`` checks both):

* **unrolled** (up to :data:`UNROLLED_MAX_SPHERES` usable spheres): the Python
  loop traces one copy of the test per sphere, with each sphere's centre and
  radius an opaque scalar (a kernel parameter, not a literal). The fastest
  kernel, but one per sphere count, and its compile time grows with the count
  (0.04 s at 8 spheres, 0.2 s at 32, 11-59 s at 1024);
* **looped** (above it): a Dr.Jit symbolic loop (:func:`looped_closest_hit`)
  over blocks of :data:`SPHERES_PER_ITERATION` spheres gathered from one array,
  with the number of blocks a kernel parameter: one kernel for every sphere
  count, compiled in about 0.1 s; its kernel takes 1.25-1.6x the unrolled one's
  time at 64 spheres, 0.9-1.3x at 1024.

``tmin`` and ``tmax`` are kernel parameters too, so one compiled kernel serves
every call with the same formulation, precision and loop form (and, unrolled,
number of usable spheres), and Dr.Jit's disk cache of kernels serves the next
run. The shader on Dr.Jit, :mod:`harness.custom.drjit_shade`, traces these same
lines for its secondary and shadow rays.

Device: ``llvm`` (``drjit.llvm``, CPU) unless ``cuda`` is available
(``drjit.cuda``) or ``HARNESS_DRJIT_DEVICE`` names one. The code does not
depend on which. Without a usable libLLVM (:mod:`harness.llvm`) calling an
LLVM intersector raises :class:`~harness.errors.InputError` with a one-line
reason.

Agreement with the numpy path (measured with Dr.Jit 1.5.0, libLLVM 19,
AVX-512; ``tests/test_backends.py`` keeps these facts checked):

* **No fused multiply-adds.** Dr.Jit's LLVM backend emits plain IEEE
  ``fmul``/``fadd``/``fdiv``/``llvm.sqrt`` without contraction flags, and
  :class:`DrJitBackend`'s minimum and maximum are numpy's exactly, so the
  kernel computes what numpy computes, operation for operation: ``t`` and
  ``index`` are bit-identical to ``naive-f32`` ... ``rtg-f64`` (0 rays
  differ, 0 ulps, even the sign of a zero ``t``) on random, far-sphere and
  tangent rays and on every stiff family (10,000 rays each, seed 0) but one.
* **Subnormals are flushed to zero.** Dr.Jit's thread pool (nanothread) runs
  kernels with the x86 FTZ and DAZ bits set (any kernel over more than one
  16-wide packet), and Dr.Jit offers no switch. Where an intermediate is a
  float32 subnormal (below 2^-126, about 1.2e-38: products of coordinates
  around 1e-19 or smaller) the float32 results differ: in the stiff family
  ``float32_limits`` 2,433 of 10,000 rays for ``rtg-f32-drjit`` (2,441 for
  naive and stable), all in its two tiny-scale batches (scale 1e-20: 1,250 of
  1,250; scale 1e-10: 1,183 of 1,250); judged by the exact oracle, 1,168 rays
  of those two batches are wrong for ``rtg-f32-drjit`` against 134 for
  ``rtg-f32``. Float64 meets no subnormals in any family: 0 rays differ.
* On CUDA, Dr.Jit's default fast-math division and square root are
  approximate (and flush subnormals), so there results may differ by an ulp or
  so; not measured here (no GPU).
"""

from __future__ import annotations

import functools
import importlib
import os
from dataclasses import dataclass

import numpy as np

from harness import llvm
from harness.custom.intersect import FORMULATIONS, Formulation, closest_hit, sphere_hit, usable_spheres
from harness.entrants import Intersector
from harness.errors import InputError
from harness.records import MISS

DEVICES = ("llvm", "cuda")
DEVICE_ENV = "HARNESS_DRJIT_DEVICE"
DTYPES = {"f32": np.float32, "f64": np.float64}
DRJIT_SUFFIX = "-drjit"
"""``rtg-f32`` on Dr.Jit is ``rtg-f32-drjit``."""
PARAMETER_CACHE_SIZE = 64
SPHERE_CACHE_SIZE = 8
UNROLLED_MAX_SPHERES = 32
"""Up to this many usable spheres :meth:`DrJitIntersector.trace` unrolls the sphere loop in Python (one
traced copy of the test per sphere, a kernel compiled anew for each sphere count), above it traces a
Dr.Jit symbolic loop (one kernel for every count). Measured with Dr.Jit 1.5.0, libLLVM 19 on a shared
2-core Zen 4 machine, 64 x 48 rays for compile times, kernel times from Dr.Jit's kernel history on 200k
rays (best of 7-15 interleaved runs): the first compile of the unrolled kernel took 0.04-0.05 s at 8
spheres, 0.14-0.23 s at 32, 0.25-0.47 s at 64, 1.3-4.9 s at 256 and 11-59 s at 1024, that of the looped
kernel 0.05-0.12 s at any count (up to 10^4 spheres). The looped kernel's time over the unrolled one's:
rtg-f32 1.4x at 8 spheres, 1.3x at 32, 1.25x at 64, 0.9-1.15x at 1024; rtg-f64 1.4x, 1.3x at 64, 0.95x
at 1024; naive-f32 (one division per sphere, so the loop's reads weigh more) 1.9x, 1.6x at 64, 1.3x at
1024; 8-11x at 1 sphere (a whole block of 8 for one). So the unrolled loop is kept while it compiles in
about a fifth of a second or less."""
SPHERES_PER_ITERATION = 8
"""Spheres tested in one iteration of the symbolic loop, their values read by one packet gather (the
last block padded with NaN spheres, which no ray hits). Measured as above (rtg-f32, 64 spheres, one
thread): 1.2x the unrolled kernel's time, against 1.3x with 16 per iteration and 1.6x with one."""


_available: set[str] = set()


def unavailable_reason(device: str) -> str | None:
    """Why Dr.Jit's ``device`` backend cannot run here, in one line, or None
    (remembered once a backend has worked)."""
    if device in _available:
        return None
    if device not in DEVICES:
        return f"unknown Dr.Jit device {device!r} (known: {', '.join(DEVICES)})"
    libllvm = llvm.configure()  # before the first import of Dr.Jit
    if device == "llvm" and libllvm is None:
        return (f"Dr.Jit's LLVM backend needs a libLLVM >= {llvm.MIN_VERSION} and none was found "
                f"(install {llvm.APT_PACKAGE}, or set DRJIT_LIBLLVM_PATH)")
    try:
        import drjit as dr
    except ImportError as e:
        return f"Dr.Jit cannot be imported: {e}"
    backend = dr.JitBackend.LLVM if device == "llvm" else dr.JitBackend.CUDA
    if not dr.has_backend(backend):
        if device == "llvm":
            return "Dr.Jit's LLVM backend did not initialize (DRJIT_LIBLLVM_PATH set too late?)"
        return "Dr.Jit's CUDA backend did not initialize (no GPU or driver)"
    _available.add(device)
    return None


@functools.cache
def default_device() -> str:
    """``HARNESS_DRJIT_DEVICE`` if set, else ``cuda`` when Dr.Jit's CUDA backend works, else ``llvm``."""
    chosen = os.environ.get(DEVICE_ENV)
    if chosen:
        return chosen
    llvm.configure()  # before the first import of Dr.Jit
    try:
        import drjit as dr
    except ImportError:
        return "llvm"
    return "cuda" if dr.has_backend(dr.JitBackend.CUDA) else "llvm"


class DrJitBackend:
    """The array interface of :mod:`harness.custom.backends` on Dr.Jit arrays
    (``drjit.<device>.Float`` or ``Float64``, ``Int32`` indices). Nothing is
    computed when a formula runs: every operation adds to the traced kernel."""

    name = "drjit"

    def __init__(self, device: str, precision: str):
        import drjit as dr

        module = importlib.import_module(f"drjit.{device}")
        self.dr, self.device, self.precision = dr, device, precision
        self.dtype = DTYPES[precision]
        self.Float = module.Float if precision == "f32" else module.Float64
        self.FloatX = module.ArrayXf if precision == "f32" else module.ArrayXf64
        self.Int = module.Int32
        self.UInt = module.UInt32
        self.inf = float("inf")
        self.nan = float("nan")
        self._parameters: dict = {}
        self._spheres: dict = {}

    # the interface
    def scalar(self, x):
        return self.Float(float(x))  # a literal

    def full(self, n: int, value):
        if isinstance(value, self.Float):
            return value  # a width-1 array broadcasts
        return self.dr.full(self.Float, float(value), n)

    def full_index(self, n: int, value: int):
        return self.dr.full(self.Int, int(value), n)

    def index(self, k: int):
        return self.Int(int(k))

    def where(self, mask, x, y):
        return self.dr.select(mask, x, y)

    def sqrt(self, x):
        return self.dr.sqrt(x)

    # numpy's minimum and maximum exactly, as a compare and a select: NaN if either
    # argument is NaN, else the smaller (larger) one, ``y`` on a tie (so even the
    # sign of a zero is numpy's). ``dr.minimum`` emits LLVM's ``llvm.minimum``,
    # which x86 has no instruction for: measured on the rtg-f32 kernel (2^20 rays)
    # the select form takes it from 0.87 to 0.83 ms at one sphere, 5.9 to 5.3 at eight.
    def minimum(self, x, y):
        return self.dr.select(self.dr.isnan(x) | (x < y), x, y)

    def maximum(self, x, y):
        return self.dr.select(self.dr.isnan(x) | (x > y), x, y)

    # moving data
    def parameter(self, x):
        """A per-call constant as a kernel parameter (an opaque width-1 array), not a
        literal, so that the kernel does not depend on its value. Recent ones are
        reused: each new one costs Dr.Jit an allocation and a launch."""
        value = float(self.dtype(x))
        key = value.hex()
        found = self._parameters.get(key)
        if found is None:
            found = self._parameters[key] = self.dr.opaque(self.Float, value)
            while len(self._parameters) > PARAMETER_CACHE_SIZE:
                self._parameters.pop(next(iter(self._parameters)))
        return found

    def rays(self, origins: np.ndarray, directions: np.ndarray):
        """(N, 3) numpy rays as two 3-tuples of Dr.Jit component arrays in this precision.

        Dr.Jit maps the (N, 3) buffers without copying them (a float32 C-order
        input is not copied at all) and the components are gathered by the
        kernel that uses them: de-interleaving them in numpy first (a strided
        copy per component) took about 20 ms for 2^20 rays, three times the
        whole kernel at one sphere. Evaluate the result to keep the components
        in memory for several kernels (as ``harness bench`` does)."""
        dr = self.dr
        n = len(origins)
        stride = dr.arange(self.UInt, n) * 3
        out = []
        for xyz in (origins, directions):
            flat = self.Float(np.ascontiguousarray(xyz, dtype=self.dtype).reshape(-1))
            out.append(tuple(dr.gather(self.Float, flat, stride + i) for i in range(3)))
        return out[0], out[1]

    def aligned(self, values: np.ndarray, array_type):
        """A 1-D numpy array as ``array_type``, copied first to a 64-byte boundary (:func:`aligned_copy`).

        Dr.Jit maps a numpy buffer as it is, and a kernel that loads it directly
        is compiled for the buffer's alignment (64 bytes or not: measured, two
        kernel hashes), where numpy's allocations are 16-byte aligned and only
        sometimes 64: the shading kernel, which loads the hits so, then missed
        Dr.Jit's caches at random, in a run and across runs (each miss a compile:
        about 0.5 s at 120 spheres unrolled). A gather over ``arange`` does not
        help: Dr.Jit simplifies it to the array itself (measured)."""
        return array_type(aligned_copy(values))

    def spheres(self, centers, radii) -> SphereSet:
        """The usable spheres of ``centers`` (M, 3) and ``radii`` (M,) for :meth:`DrJitIntersector.trace`
        (the last few sphere sets are remembered: a renderer asks again and again)."""
        centers = np.asarray(centers)
        radii = np.asarray(radii)
        key = (centers.dtype.str, centers.tobytes(), radii.dtype.str, radii.tobytes())
        found = self._spheres.get(key)
        if found is None:
            found = self._spheres[key] = SphereSet(self, centers, radii)
            while len(self._spheres) > SPHERE_CACHE_SIZE:
                self._spheres.pop(next(iter(self._spheres)))
        return found


class SphereSet:
    """The usable spheres of a scene (:func:`~harness.custom.intersect.usable_spheres`) in a backend's
    precision, in the two forms a kernel reads them in, each made at its first use.

    Iterating gives ``(k, (cx, cy, cz), r)`` with each value a kernel parameter (what
    :func:`~harness.custom.intersect.closest_hit` unrolls over); :meth:`packed` gives them as one
    array that a symbolic loop gathers from."""

    def __init__(self, xp: DrJitBackend, centers: np.ndarray, radii: np.ndarray):
        usable = list(usable_spheres(centers, radii))
        self.xp = xp
        self.index = np.array([k for k, _, _ in usable], dtype=np.int32)
        """The scene index of each usable sphere."""
        self.centers = np.array([c for _, c, _ in usable], dtype=xp.dtype).reshape(-1, 3)
        self.radii = np.array([r for _, _, r in usable], dtype=xp.dtype)
        self._parameters: list | None = None
        self._packed: dict = {}

    def __len__(self) -> int:
        return len(self.index)

    def __iter__(self):
        if self._parameters is None:
            opaque, Float = self.xp.dr.opaque, self.xp.Float
            self._parameters = [(int(k), tuple(opaque(Float, float(x)) for x in center), opaque(Float, float(r)))
                                for k, center, r in zip(self.index, self.centers, self.radii)]
        return iter(self._parameters)

    def packed(self, block: int) -> tuple:
        """``(data, index, blocks)``: ``data`` the Float array ``cx, cy, cz, r`` of each sphere in turn,
        padded with NaN spheres to whole blocks of ``block``; ``index`` the Int32 scene index of each
        sphere; ``blocks`` the number of blocks as a kernel parameter (UInt32), so that the kernel
        does not depend on the number of spheres.

        ``data`` is 64-byte aligned (:meth:`DrJitBackend.aligned`): from a buffer that is not, Dr.Jit
        reads a packet with one gather per value instead of one load (measured: 1.9-2.1x the kernel
        time at 64 spheres)."""
        found = self._packed.get(block)
        if found is None:
            xp = self.xp
            padding = -len(self) % block
            data = np.full((len(self) + padding, 4), np.nan, dtype=xp.dtype)
            data[:len(self), :3], data[:len(self), 3] = self.centers, self.radii
            found = self._packed[block] = (xp.aligned(data.reshape(-1), xp.Float), xp.Int(self.index),
                                           xp.dr.opaque(xp.UInt, len(data) // block))
        return found


def looped_closest_hit(xp: DrJitBackend, formulation: Formulation, o, d, spheres: SphereSet, n: int, tmin, tmax,
                       block: int = SPHERES_PER_ITERATION):
    """:func:`harness.custom.intersect.closest_hit` as a Dr.Jit symbolic loop (``drjit.while_loop``)
    over blocks of ``block`` spheres, so that the traced kernel is the same whatever the number of
    spheres. Bit for bit the unrolled result: the same :func:`~harness.custom.intersect.sphere_hit`
    lines for each sphere in the same order, the same update of the closest hit (a later sphere
    replaces it only if strictly closer, so the earlier one wins a tie); the NaN spheres that pad
    the last block are never hit and change nothing. The loop keeps each ray's position of its
    closest sphere in the packed array, mapped to the scene index once, after the loop."""
    dr = xp.dr
    data, scene_index, blocks = spheres.packed(block)
    no_slot = 0xFFFFFFFF

    def body(i, closest_t, closest_slot, t_limit):
        values = dr.gather(xp.FloatX, data, i, shape=(4 * block, n))  # one packet gather per block
        for b in range(block):
            center, radius = (values[4 * b], values[4 * b + 1], values[4 * b + 2]), values[4 * b + 3]
            t = sphere_hit(xp, formulation, o, d, center, radius, tmin, t_limit)
            closer = t < closest_t
            closest_t = dr.select(closer, t, closest_t)
            closest_slot = dr.select(closer, i * block + b, closest_slot)
            t_limit = xp.minimum(t_limit, closest_t)
        return i + 1, closest_t, closest_slot, t_limit

    state = (dr.zeros(xp.UInt, n), dr.full(xp.Float, xp.inf, n), dr.full(xp.UInt, no_slot, n), tmax)
    _, closest_t, closest_slot, _ = dr.while_loop(state, lambda i, *_: i < blocks, body, label="spheres")
    hit = closest_slot != no_slot
    return closest_t, dr.select(hit, dr.gather(xp.Int, scene_index, closest_slot, hit), MISS)


ALIGNMENT_BYTES = 64
"""The alignment Dr.Jit 1.5 (LLVM backend) takes a mapped numpy buffer as aligned at: below it,
it marks the buffer unaligned (see :meth:`DrJitBackend.aligned`)."""


def aligned_copy(values: np.ndarray) -> np.ndarray:
    """A C-contiguous copy of ``values`` starting at a multiple of :data:`ALIGNMENT_BYTES`."""
    values = np.asarray(values)
    buffer = np.empty(values.nbytes + ALIGNMENT_BYTES, dtype=np.uint8)
    offset = -buffer.ctypes.data % ALIGNMENT_BYTES
    out = buffer[offset:offset + values.nbytes].view(values.dtype).reshape(values.shape)
    out[...] = values
    return out


@dataclass(frozen=True)
class DrJitIntersector:
    """One formulation in one precision on Dr.Jit, callable with the contract.

    :meth:`trace` is the kernel alone, on Dr.Jit arrays (what ``harness bench``
    times); calling the object adds the conversions from and to numpy."""

    name: str
    formulation: Formulation
    precision: str
    device: str | None = None
    """None: :func:`default_device` at the first call."""

    def backend(self) -> DrJitBackend:
        device = self.device or default_device()
        reason = unavailable_reason(device)
        if reason is not None:
            raise InputError(f"{self.name}: {reason}")
        return _backend(device, self.precision)

    def trace(self, xp: DrJitBackend, o, d, spheres: SphereSet, n: int, tmin: float, tmax: float, *,
              looped: bool | None = None):
        """``(t, index)`` as Dr.Jit arrays (traced, not evaluated) for component
        arrays ``o``, ``d`` and ``spheres`` from :meth:`DrJitBackend.spheres`: the
        sphere loop unrolled, or a symbolic loop (:func:`looped_closest_hit`) if
        ``looped``; None: looped above :data:`UNROLLED_MAX_SPHERES`. Both give the
        same bits."""
        run = looped_closest_hit if self.prepare(spheres, looped) else closest_hit
        return run(xp, self.formulation, o, d, spheres, n, xp.parameter(tmin), xp.parameter(tmax))

    @staticmethod
    def prepare(spheres: SphereSet, looped: bool | None = None) -> bool:
        """Whether :meth:`trace` runs the symbolic loop for ``spheres`` (``looped`` as there), with
        the kernel parameters or arrays it reads made now: call it before tracing inside a Dr.Jit
        symbolic loop, where new parameters cannot be made."""
        if looped is None:
            looped = len(spheres) > UNROLLED_MAX_SPHERES
        looped = bool(looped and len(spheres))
        if looped:
            spheres.packed(SPHERES_PER_ITERATION)
        else:
            iter(spheres)
        return looped

    def __call__(self, origins, directions, centers, radii, tmin, tmax):
        o = np.asarray(origins, dtype=np.float32)
        d = np.asarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise InputError(f"{self.name}: origins and directions must both be (N, 3), got {o.shape} and {d.shape}")
        dtype, n = DTYPES[self.precision], len(o)
        xp = self.backend()
        spheres = xp.spheres(np.asarray(centers).reshape(-1, 3), np.asarray(radii).reshape(-1))
        if n == 0 or not len(spheres):  # nothing to trace (and a zero-sized Dr.Jit array aborts Dr.Jit 1.5)
            return np.full(n, np.inf, dtype=dtype), np.full(n, MISS, dtype=np.int32)
        o_dr, d_dr = xp.rays(o, d)
        t, index = self.trace(xp, o_dr, d_dr, spheres, n, float(tmin), float(tmax))
        xp.dr.eval(t, index)  # one kernel
        return np.array(t, dtype=dtype), np.array(index, dtype=np.int32)


_backends: dict = {}


def _backend(device: str, precision: str) -> DrJitBackend:
    key = (device, precision)
    if key not in _backends:
        _backends[key] = DrJitBackend(device, precision)
    return _backends[key]


def _make(formulation: Formulation, precision: str) -> Intersector:
    name = f"{formulation.name}-{precision}{DRJIT_SUFFIX}"
    kernel = DrJitIntersector(name, formulation, precision)

    def intersect(origins, directions, centers, radii, tmin, tmax):
        return kernel(origins, directions, centers, radii, tmin, tmax)

    intersect.__name__ = intersect.__qualname__ = name.replace("-", "_")
    intersect.__doc__ = f"{formulation.summary}, {np.dtype(DTYPES[precision]).name}, one Dr.Jit kernel."
    intersect.kernel = kernel
    return Intersector(name, intersect, f"{formulation.summary}, {np.dtype(DTYPES[precision]).name}, Dr.Jit kernel",
                       kind="drjit", expect_as=(name.removesuffix(DRJIT_SUFFIX),), precision=precision,
                       handles_invalid=True)


DRJIT_INTERSECTORS: dict[str, Intersector] = {
    i.name: i for i in (_make(f, p) for f in FORMULATIONS.values() for p in DTYPES)
}


def is_drjit(intersector) -> bool:
    """Whether ``intersector`` is one of :data:`DRJIT_INTERSECTORS` (or made like them)."""
    return isinstance(getattr(getattr(intersector, "function", None), "kernel", None), DrJitIntersector)


def kernel_of(intersector: Intersector) -> DrJitIntersector:
    """The :class:`DrJitIntersector` behind a registered Dr.Jit intersector."""
    return intersector.function.kernel
