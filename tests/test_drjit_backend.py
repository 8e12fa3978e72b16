"""The Dr.Jit intersectors' two sphere loops (harness/custom/drjit_backend.py): the symbolic loop gives
the unrolled loop's bits for every formulation and precision, and its kernel is the same whatever the
number of spheres. (Agreement with numpy: tests/test_backends.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from harness.custom import drjit_backend
from harness.custom.drjit_backend import DRJIT_INTERSECTORS, kernel_of, unavailable_reason

pytestmark = pytest.mark.skipif(unavailable_reason("llvm") is not None,
                                reason=f"Dr.Jit LLVM backend: {unavailable_reason('llvm')}")

DRJIT_NAMES = sorted(DRJIT_INTERSECTORS)
SPHERE_COUNTS = (1, 7, 8, 9, 3 * drjit_backend.SPHERES_PER_ITERATION + 5)
"""Fewer than a block, one block, one more, and several blocks with a padded last one."""


def _scene(rng: np.random.Generator, m: int, n: int = 3000):
    """Rays towards a cluster of ``m`` spheres with a duplicated sphere (exact ties), one of radius
    0 and one with a NaN centre (never hit) when ``m`` allows, some rays starting inside spheres, a
    NaN ray and a zero direction; random ``tmin`` and ``tmax``."""
    centers = rng.uniform(-4, 4, (m, 3)).astype(np.float32)
    radii = rng.uniform(0.2, 2.5, m).astype(np.float32)
    if m >= 3:
        centers[m - 1], radii[m - 1] = centers[0], radii[0]  # a tie: the earlier sphere wins it
    if m >= 5:
        radii[1] = 0.0
        centers[2, 1] = np.nan
    origins = rng.uniform(-1, 1, (n, 3)).astype(np.float32) + np.float32([0, 0, 12])
    origins[: n // 10] = rng.uniform(-4, 4, (n // 10, 3))  # many start inside a sphere
    directions = (rng.uniform(-0.4, 0.4, (n, 3)) + [0, 0, -1]).astype(np.float32)
    origins[-1, 0] = np.nan
    directions[-2] = 0.0
    tmin, tmax = float(rng.uniform(0, 0.5)), float(rng.choice([np.inf, rng.uniform(5, 20)]))
    return origins, directions, centers, radii, tmin, tmax


def _trace(name: str, case, looped: bool):
    origins, directions, centers, radii, tmin, tmax = case
    kernel = kernel_of(DRJIT_INTERSECTORS[name])
    xp = kernel.backend()
    o, d = xp.rays(origins, directions)
    t, index = kernel.trace(xp, o, d, xp.spheres(centers, radii), len(origins), tmin, tmax, looped=looped)
    xp.dr.eval(t, index)
    return np.array(t, dtype=xp.dtype), np.array(index, dtype=np.int32)


@pytest.mark.parametrize("name", DRJIT_NAMES)
def test_the_symbolic_loop_gives_the_unrolled_bits(name, rng):
    for m in SPHERE_COUNTS:
        case = _scene(rng, m)
        t_unrolled, i_unrolled = _trace(name, case, looped=False)
        t_looped, i_looped = _trace(name, case, looped=True)
        bits = np.uint32 if t_unrolled.dtype == np.float32 else np.uint64
        differ = (t_unrolled.view(bits) != t_looped.view(bits)) | (i_unrolled != i_looped)
        assert not differ.any(), (f"{name}, {m} spheres, tmin {case[4]}, tmax {case[5]}: {int(differ.sum())} rays "
                                  f"differ, first ray {int(np.argmax(differ))}")
        if m >= 7:
            assert (i_looped >= 0).any() and (i_looped < 0).any(), f"{name}, {m} spheres: hits and misses"
        if m >= 3:
            assert not (i_looped == m - 1).any(), f"{name}, {m} spheres: the duplicate never wins the tie"


@pytest.fixture
def kernels():
    """Kernels launched inside the block: (hash, operation count) of each."""
    import drjit as dr

    dr.kernel_history()  # clears it
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    yield lambda: [(k["hash"], k["operation_count"]) for k in dr.kernel_history() if "operation_count" in k]
    dr.set_flag(dr.JitFlag.KernelHistory, False)


def _kernel_of_call(name: str, m: int, looped, rng, kernels) -> tuple:
    kernels()  # clears the history
    origins, directions, centers, radii, _, _ = _scene(rng, m, n=64)
    kernel = kernel_of(DRJIT_INTERSECTORS[name])
    xp = kernel.backend()
    o, d = xp.rays(origins, directions)
    xp.dr.eval(o, d)
    spheres = xp.spheres(centers, radii)
    kernel.prepare(spheres, looped)  # the parameters are made (and evaluated) before the call
    xp.parameter(0.0), xp.parameter(np.inf)
    kernels()
    t, index = kernel.trace(xp, o, d, spheres, len(origins), 0.0, np.inf, looped=looped)
    xp.dr.eval(t, index)
    launched = kernels()
    assert len(launched) == 1, f"{name}, {m} spheres: one call launched {launched}"
    return launched[0]


@pytest.mark.parametrize("name", ["naive-f32-drjit", "rtg-f64-drjit"])
def test_the_looped_kernel_is_the_same_whatever_the_sphere_count(name, rng, kernels):
    few, many = (_kernel_of_call(name, m, True, rng, kernels) for m in (3, 300))
    assert few == many, f"{name}: the looped kernel of 3 spheres is {few}, of 300 {many} (hash, operations)"
    unrolled_few, unrolled_more = (_kernel_of_call(name, m, False, rng, kernels) for m in (3, 6))
    assert unrolled_more[1] > unrolled_few[1], f"{name}: the unrolled kernel grows with the spheres"


def test_the_loop_is_chosen_by_the_number_of_usable_spheres(rng, kernels):
    name = "rtg-f32-drjit"
    limit = drjit_backend.UNROLLED_MAX_SPHERES
    looped = _kernel_of_call(name, 300, True, rng, kernels)
    # _scene gives 2 unusable spheres of m >= 5
    assert _kernel_of_call(name, limit + 3, None, rng, kernels) == looped
    unrolled = _kernel_of_call(name, limit + 2, False, rng, kernels)
    assert _kernel_of_call(name, limit + 2, None, rng, kernels) == unrolled
    kernel = kernel_of(DRJIT_INTERSECTORS[name])
    spheres = kernel.backend().spheres(np.zeros((limit + 1, 3), np.float32), np.r_[np.ones(limit), 0.0])
    assert len(spheres) == limit and not kernel.prepare(spheres), "a sphere of radius 0 does not count"


def _at_offset(values: np.ndarray, offset_bytes: int) -> np.ndarray:
    """A copy of ``values`` starting ``offset_bytes`` past a 64-byte boundary."""
    buffer = np.empty(values.nbytes + 128, dtype=np.uint8)
    start = -buffer.ctypes.data % 64 + offset_bytes
    out = buffer[start:start + values.nbytes].view(values.dtype)
    out[...] = values
    return out


def test_a_kernel_reading_an_aligned_array_does_not_depend_on_the_input_buffer(kernels):
    """Dr.Jit compiles a kernel that loads a mapped numpy buffer for the buffer's alignment; the
    aligned copy makes it one kernel (the shader reads the hits this way)."""
    import drjit as dr

    xp = kernel_of(DRJIT_INTERSECTORS["rtg-f64-drjit"]).backend()
    values = np.arange(1000, dtype=np.float64)
    launched = {}
    for offset in (0, 8, 16, 48):
        for label, convert in (("aligned", lambda v: xp.aligned(v, xp.Float)), ("mapped", xp.Float)):
            kernels()
            dr.eval(convert(_at_offset(values, offset)) * 2.0 + 1.0)
            launched.setdefault(label, set()).update(h for h, _ in kernels())
    assert len(launched["aligned"]) == 1, f"aligned copies: kernels {launched['aligned']}"
    assert len(launched["mapped"]) == 2, "Dr.Jit 1.5 compiles a mapped buffer's kernel for its alignment"
