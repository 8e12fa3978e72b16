"""One formula source, two backends: the numpy intersectors are unchanged, and
the Dr.Jit ones agree with them."""

from __future__ import annotations

import numpy as np
import pytest

from harness import llvm
from harness.compare.classify import classify, ulp_distance
from harness.custom import drjit_backend
from harness.custom.drjit_backend import DRJIT_INTERSECTORS, DrJitIntersector, unavailable_reason
from harness.custom.intersect import FORMULATIONS, INTERSECTORS, ray_intersect
from harness.entrants import resolve
from harness.errors import InputError
from harness.oracle import exact_intersect
from harness.stiff.families import FAMILIES, generate

UNIT = (np.zeros((1, 3), np.float32), np.ones(1, np.float32))
needs_llvm = pytest.mark.skipif(unavailable_reason("llvm") is not None,
                                reason=f"Dr.Jit LLVM backend: {unavailable_reason('llvm')}")


# --- the numpy formulas before they were written against the array interface (frozen copy) -----

def _old_dot(x, y):
    return x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1] + x[:, 2] * y[:, 2]


def _old_ray_intersect(origins, directions, center, radius, tmin, tmax, *, formulation, dtype):
    o = np.asarray(origins, dtype=dtype)
    d = np.asarray(directions, dtype=dtype)
    c_sphere = np.asarray(center, dtype=dtype)
    radius = dtype(radius)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        f = o - c_sphere
        a, b_half, c = _old_dot(d, d), _old_dot(f, d), _old_dot(f, f) - radius * radius
        if formulation == "rtg":
            closest = f - (b_half / a)[:, None] * d
            disc = a * (radius * radius - _old_dot(closest, closest))
        else:
            disc = b_half * b_half - a * c
        disc = np.where(disc >= 0, disc, np.nan)
        root = np.sqrt(disc)
        if formulation == "naive":
            t0, t1 = (-b_half - root) / a, (-b_half + root) / a
        else:
            q = -(b_half + np.where(b_half >= 0, root, -root))
            t_c = np.where(q != 0, c / q, 0)
            t_q = q / a
            t0, t1 = np.minimum(t_c, t_q), np.maximum(t_c, t_q)
    inf = dtype(np.inf)
    t = np.where((t0 >= tmin) & (t0 <= tmax), t0, np.where((t1 >= tmin) & (t1 <= tmax), t1, inf))
    return t.astype(dtype, copy=False)


def _old_find_intersection(origins, directions, centers, radii, tmin, tmax, *, formulation, dtype):
    n = len(origins)
    closest_t = np.full(n, np.inf, dtype=dtype)
    closest_index = np.full(n, -1, dtype=np.int32)
    t_limit = np.full(n, tmax, dtype=dtype)
    for k, (center, radius) in enumerate(zip(centers, radii)):
        if not (radius > 0 and np.isfinite(radius) and np.isfinite(center).all()):
            continue
        t = _old_ray_intersect(origins, directions, center, radius, tmin, t_limit,
                               formulation=formulation, dtype=dtype)
        closer = t < closest_t
        closest_t = np.where(closer, t, closest_t)
        closest_index[closer] = k
        t_limit = np.minimum(t_limit, closest_t)
    return closest_t, closest_index


def _random_case(rng, n=4000, m=8):
    o = rng.uniform(-6, 6, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32) * np.float32(rng.uniform(0.01, 100))
    c = rng.uniform(-3, 3, (m, 3)).astype(np.float32)
    r = rng.uniform(0.2, 2, m).astype(np.float32)
    return o, d, c, r


def _far_case(rng, n=3000):
    o = np.zeros((n, 3), np.float32) + np.float32([0, 0, 1000])
    d = ((rng.uniform(-1.1, 1.1, (n, 3)) * [1, 1, 0] - o) / 1000).astype(np.float32)
    return o, d, *UNIT


def _tangent_case(rng, n=3000):
    # Rays along x at heights within a few ulps of the unit sphere's silhouette y = 1.
    y = np.float32(1) + np.float32(2**-23) * rng.integers(-8, 9, n).astype(np.float32)
    o = np.stack([np.full(n, -5, np.float32), y, rng.uniform(-1e-3, 1e-3, n).astype(np.float32)], axis=1)
    d = np.tile(np.float32([1, 0, 0]), (n, 1))
    return o, d, *UNIT


def _cases(seed):
    rng = np.random.default_rng(seed)
    out = [(*_random_case(rng), 0.0, np.inf), (*_random_case(rng), 0.7, 3.3),
           (*_far_case(rng), 0.0, np.inf), (*_tangent_case(rng), 0.0, np.inf)]
    for family in FAMILIES:
        for case in generate(family, seed=seed, n_rays=1500):
            out.append((case.origins, case.directions, case.centers, case.radii, case.tmin, case.tmax))
    return out


def _same_bits(x, y):
    return x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x.view(np.uint8), y.view(np.uint8))


@pytest.mark.parametrize("name", sorted(INTERSECTORS))
def test_numpy_results_are_bit_identical_to_the_frozen_formulas(name):
    formulation, precision = name.split("-")
    dtype = {"f32": np.float32, "f64": np.float64}[precision]
    for o, d, c, r, tmin, tmax in _cases(seed=5):
        t, index = INTERSECTORS[name](o, d, c, r, tmin, tmax)
        t_old, index_old = _old_find_intersection(o, d, c, r, tmin, tmax, formulation=formulation, dtype=dtype)
        assert _same_bits(t, t_old), name
        assert index.dtype == np.int32 and np.array_equal(index, index_old), name


@pytest.mark.parametrize("formulation", sorted(FORMULATIONS))
def test_ray_intersect_is_bit_identical_on_float64_input_and_array_tmax(formulation, rng):
    # harness.compare.classify calls ray_intersect with float64 rays.
    o, d, c, r = _random_case(rng, n=3000, m=1)
    tmax = rng.uniform(0, 20, len(o)).astype(np.float64)
    for dtype in (np.float32, np.float64):
        args = (o.astype(np.float64), d.astype(np.float64), c[0], r[0], 0.25)
        new = ray_intersect(*args, tmax, formulation=FORMULATIONS[formulation], dtype=dtype)
        old = _old_ray_intersect(*args, tmax, formulation=formulation, dtype=dtype)
        assert _same_bits(new, old)


# --- the Dr.Jit intersectors -------------------------------------------------------------------

DRJIT_NAMES = sorted(DRJIT_INTERSECTORS)


def test_drjit_registry():
    assert DRJIT_NAMES == sorted(f"{f}-{p}-drjit" for f in ("naive", "stable", "rtg") for p in ("f32", "f64"))
    assert not set(DRJIT_NAMES) & set(INTERSECTORS), "INTERSECTORS stays numpy-only"
    for name in DRJIT_NAMES:
        assert resolve(name) is DRJIT_INTERSECTORS[name]


def one(name, o, d, spheres=UNIT, tmin=0.0, tmax=np.inf):
    t, index = DRJIT_INTERSECTORS[name](np.array([o], np.float32), np.array([d], np.float32),
                                        spheres[0], spheres[1], tmin, tmax)
    return float(t[0]), int(index[0])


@needs_llvm
@pytest.mark.parametrize("name", DRJIT_NAMES)
def test_drjit_closed_form_cases(name):
    assert one(name, (0, 0, 5), (0, 0, -2)) == (2.0, 0), "centre ray"
    assert one(name, (-5, 1, 0), (1, 0, 0)) == (5.0, 0), "tangent ray hits once"
    assert one(name, (-5, 1.0001, 0), (1, 0, 0)) == (np.inf, -1), "just outside the tangent"
    assert one(name, (0, 0, 0.5), (0, 0, 1)) == (0.5, 0), "origin inside: the far root"
    assert one(name, (0, 0, 5), (0, 0, 1)) == (np.inf, -1), "sphere behind"
    o, d = (0, 0, 5), (0, 0, -1)  # roots at t = 4 and t = 6
    assert one(name, o, d, tmin=4.0) == (4.0, 0), "a root exactly at tmin counts"
    assert one(name, o, d, tmin=4.5) == (6.0, 0), "past the near root, the far one"
    assert one(name, o, d, tmin=6.5) == (np.inf, -1)
    assert one(name, o, d, tmax=4.0) == (4.0, 0), "a root exactly at tmax counts"
    assert one(name, o, d, tmax=3.5) == (np.inf, -1)
    centers = np.array([[0, 0, -10], [0, 0, 0], [0, 0, -5]], np.float32)
    radii = np.array([1, 1, 1], np.float32)
    assert one(name, o, d, (centers, radii)) == (4.0, 1), "closest hit whatever the order"
    assert one(name, o, d, (centers[::-1].copy(), radii)) == (4.0, 1)
    assert one(name, (np.nan, 0, 5), (0, 0, -1)) == (np.inf, -1), "NaN ray misses"
    assert one(name, (0, 0, 5), (0, 0, 0)) == (np.inf, -1), "zero direction misses"


@needs_llvm
@pytest.mark.parametrize("name", DRJIT_NAMES)
def test_drjit_direction_scale_precision_and_degenerate_input(name, rng):
    o = rng.uniform(-3, 3, (200, 3)).astype(np.float32) + np.float32([0, 0, 8])
    d = (rng.uniform(-0.2, 0.2, (200, 3)) + [0, 0, -1]).astype(np.float32)
    t1, i1 = DRJIT_INTERSECTORS[name](o, d, *UNIT, 0.0, np.inf)
    t4, i4 = DRJIT_INTERSECTORS[name](o, d * np.float32(4), *UNIT, 0.0, np.inf)
    np.testing.assert_array_equal(i1, i4)
    np.testing.assert_array_equal(t4 * 4, t1)  # scaling by a power of two is exact
    assert t1.dtype == (np.float32 if "-f32-" in name else np.float64) and i1.dtype == np.int32
    t, index = DRJIT_INTERSECTORS[name](o[:0], d[:0], *UNIT, 0.0, np.inf)
    assert t.shape == index.shape == (0,)
    bad = (np.float32([[0, 0, 0], [np.nan, 0, 0]]), np.float32([-1, 1]))  # never hit
    t, index = DRJIT_INTERSECTORS[name](o, d, *bad, 0.0, np.inf)
    assert np.all(index == -1) and np.all(t == np.inf)


def _subnormal_rays(o, d, c, r, precision) -> np.ndarray:
    """Rays for which a term of the quadratic (a product, a dot product, the
    discriminant) is a nonzero number below the smallest normal float of
    ``precision`` (estimated in float64, with a margin of 4x)."""
    tiny = 4 * float(np.finfo(np.float32 if precision == "f32" else np.float64).tiny)
    o64, d64 = o.astype(np.float64), d.astype(np.float64)
    flagged = np.zeros(len(o), bool)
    with np.errstate(all="ignore"):
        for center, radius in zip(c.astype(np.float64), r.astype(np.float64)):
            f = o64 - center
            a, b = np.sum(d64 * d64, 1), np.sum(f * d64, 1)
            cc = np.sum(f * f, 1) - radius * radius
            s = b / a
            closest = f - s[:, None] * d64
            for x in (d64 * d64, f * d64, f * f, a, b, cc, b * b, a * cc, s[:, None] * d64, closest * closest,
                      a * (radius * radius - np.sum(closest * closest, 1))):
                x = np.abs(x).reshape(len(o), -1)
                flagged |= np.any((x > 0) & (x < tiny), axis=1)
    return flagged


@needs_llvm
@pytest.mark.parametrize("precision", ["f32", "f64"])
@pytest.mark.parametrize("formulation", sorted(FORMULATIONS))
def test_drjit_agrees_with_numpy(formulation, precision, rng):
    """Same sphere except inside the ambiguity band, ``t`` within 4 ulps."""
    numpy_path = INTERSECTORS[f"{formulation}-{precision}"]
    drjit_path = DRJIT_INTERSECTORS[f"{formulation}-{precision}-drjit"]
    o, d, c, r = _random_case(rng, n=20000, m=16)
    t_np, i_np = numpy_path(o, d, c, r, 0.0, np.inf)
    t_dj, i_dj = drjit_path(o, d, c, r, 0.0, np.inf)
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    verdict = classify(t_dj, i_dj, oracle, o, d, c, r, 0.0, precision=precision)
    differ = i_np != i_dj
    assert np.all(verdict.in_band[differ])
    same_hit = ~differ & (i_np >= 0)
    assert np.nanmax(ulp_distance(t_np[same_hit], t_dj[same_hit], precision)) <= 4


@needs_llvm
@pytest.mark.parametrize("precision", ["f32", "f64"])
@pytest.mark.parametrize("formulation", sorted(FORMULATIONS))
def test_drjit_llvm_is_bit_identical_but_for_subnormals(formulation, precision):
    """The facts of harness.custom.drjit_backend's docstring: on LLVM no fused
    multiply-adds, so t and index are numpy's exactly, except on rays whose
    arithmetic meets subnormal numbers (Dr.Jit's thread pool flushes them to zero)."""
    if drjit_backend.default_device() != "llvm":
        pytest.skip("measured on the LLVM backend")
    numpy_path = INTERSECTORS[f"{formulation}-{precision}"]
    drjit_path = DRJIT_INTERSECTORS[f"{formulation}-{precision}-drjit"]
    flagged_total = 0
    for o, d, c, r, tmin, tmax in _cases(seed=11):
        t_np, i_np = numpy_path(o, d, c, r, tmin, tmax)
        t_dj, i_dj = drjit_path(o, d, c, r, tmin, tmax)
        bits = np.uint32 if precision == "f32" else np.uint64
        differ = (t_np.view(bits) != t_dj.view(bits)) | (i_np != i_dj)  # bit for bit, a zero's sign too
        flagged = _subnormal_rays(o, d, c, r, precision)
        assert not np.any(differ & ~flagged)
        flagged_total += flagged.sum()
    assert (flagged_total > 0) == (precision == "f32"), "the float32_limits family meets float32 subnormals"


def test_drjit_without_libllvm_is_a_one_line_input_error(monkeypatch):
    monkeypatch.setattr(llvm, "configure", lambda: None)
    monkeypatch.setattr(drjit_backend, "_available", set())
    intersector = DrJitIntersector("rtg-f32-drjit", FORMULATIONS["rtg"], "f32", device="llvm")
    with pytest.raises(InputError) as e:
        intersector(np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32), *UNIT, 0.0, np.inf)
    message = str(e.value)
    assert "\n" not in message and message.startswith("rtg-f32-drjit: ") and "libLLVM" in message
