"""Which sphere Mitsuba hit, in one pass (:func:`harness.reference.render.sphere_indices`): the same indices as
comparing ``si.shape`` with each shape in turn (the loop it replaced, kept here as the expectation), in the
reference's tracer and in the ``mitsuba-llvm`` entrant."""

from __future__ import annotations

import numpy as np
import pytest

from harness.records import MISS
from harness.reference import entrants
from harness.reference.entrants import LLVM_VARIANT, MITSUBA_ENTRANTS
from harness.reference.render import _trace_vectorized, registry_ids, sphere_indices

F32 = np.float32
N_SPHERES, N_RAYS = 52, 20_000
LEFT_OUT = (7, 30)
"""Spheres with radius 0, which Mitsuba's scene leaves out: the shapes' sphere indices then skip them, so the
look-up cannot pass by answering a shape's position in the list."""


@pytest.fixture(scope="module")
def mi():
    reason = entrants._llvm_unavailable_reason()
    if reason is not None:
        pytest.skip(f"{LLVM_VARIANT} is not usable here: {reason}")
    mi, previous = entrants.activate_variant("test", LLVM_VARIANT)
    yield mi
    entrants.restore_variant(mi, previous)


def seeded_spheres_and_rays(rng):
    """``N_SPHERES`` overlapping spheres in a box and ``N_RAYS`` unit rays from outside it, each aimed near a
    random sphere (some pass beside it: misses and hits of the spheres behind)."""
    centers = rng.uniform(-6, 6, (N_SPHERES, 3)).astype(F32)
    radii = rng.uniform(0.2, 1.5, N_SPHERES).astype(F32)
    radii[list(LEFT_OUT)] = 0
    origins = (rng.normal(size=(N_RAYS, 3)) * 3 + [0, 0, -30]).astype(F32)
    aim = rng.integers(N_SPHERES, size=N_RAYS)
    targets = centers[aim] + rng.uniform(-2, 2, (N_RAYS, 3)) * np.maximum(radii[aim], 0.5)[:, None]
    d = targets - origins
    return centers, radii, origins, (d / np.linalg.norm(d, axis=1)[:, None]).astype(F32)


def per_shape_loop(mi, si, shapes, shape_index) -> np.ndarray:
    """The old identification: one comparison ``si.shape == mi.ShapePtr(shape)`` (a kernel) per shape."""
    valid = np.array(si.is_valid(), dtype=bool)
    index = np.full(len(valid), MISS, dtype=np.int32)
    for shape, k in zip(shapes, shape_index):
        index[np.array(si.shape == mi.ShapePtr(shape), dtype=bool) & valid] = k
    return index


def test_one_pass_is_the_per_shape_loop(mi, rng):
    centers, radii, o, d = seeded_spheres_and_rays(rng)
    mi_scene, shapes, shape_index = entrants.sphere_scene(mi, LLVM_VARIANT, centers, radii)
    assert len(shapes) == N_SPHERES - len(LEFT_OUT) and set(LEFT_OUT).isdisjoint(shape_index)
    si = mi_scene.ray_intersect(mi.Ray3f(mi.Point3f(*o.T), mi.Vector3f(*d.T)))
    expected = per_shape_loop(mi, si, shapes, shape_index)
    hit = len(set(expected.tolist()) - {MISS})
    assert hit > 40 and 0 < np.sum(expected == MISS) < N_RAYS // 2, f"the draw should hit most spheres ({hit})"

    valid = np.array(si.is_valid(), dtype=bool)
    looked_up = np.where(valid, sphere_indices(mi, np.array(registry_ids(mi, si.shape)), shapes, shape_index), MISS)
    np.testing.assert_array_equal(looked_up, expected)
    _, traced, _, _ = _trace_vectorized(mi, mi_scene, o, d, shapes, shape_index)  # the reference's tracer
    np.testing.assert_array_equal(traced, expected)
    assert traced.dtype == np.int32

    t, index = MITSUBA_ENTRANTS["mitsuba-llvm"](o, d, centers, radii, 0.0, float("inf"))
    np.testing.assert_array_equal(index, np.where(np.isfinite(t), expected, MISS))
    assert np.array_equal(index == MISS, ~np.isfinite(t))


def test_no_shape_and_unknown_ids_are_misses(mi):
    """Registry id 0 (no shape) and an id of no listed shape look up as misses; an empty scene's list too."""
    mi_scene, shapes, shape_index = entrants.sphere_scene(mi, LLVM_VARIANT, np.zeros((2, 3), F32),
                                                          np.array([1, 2], F32))
    own = np.array(registry_ids(mi, shapes))
    ids = np.array([0, own[1], own[0], own.max() + 5, 0])
    np.testing.assert_array_equal(sphere_indices(mi, ids, shapes, shape_index), [MISS, 1, 0, MISS, MISS])
    np.testing.assert_array_equal(sphere_indices(mi, np.zeros(3, dtype=np.uint32), [], []), [MISS] * 3)
