"""Which sphere each Mitsuba hit is: the per-shape comparison loops the harness used (``si.shape ==
mi.ShapePtr(shape)`` once per shape: a numpy mask each in the reference's tracer, a ``dr.select`` chain in the
``mitsuba-llvm`` entrant) against the one-pass registry-id look-up
(:func:`harness.reference.render.sphere_indices`), on the same evaluated hits, answers checked identical.

    .venv/bin/python benchmarks/shape_identification.py [--rays N] [--spheres M ...]

Target (issue 15, point 4): the identification no longer grows by a kernel per sphere.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from harness.records import MISS
from harness.reference import entrants
from harness.reference.entrants import LLVM_VARIANT
from harness.reference.render import registry_ids, sphere_indices


def spheres_and_rays(n_spheres: int, n_rays: int, seed: int):
    rng = np.random.default_rng([seed, n_spheres])
    side = 4 * n_spheres ** (1 / 3)
    centers = rng.uniform(-side, side, (n_spheres, 3)).astype(np.float32)
    radii = rng.uniform(0.5, 1.5, n_spheres).astype(np.float32)
    origins = (rng.normal(size=(n_rays, 3)) + [0, 0, -3 * side]).astype(np.float32)
    d = centers[rng.integers(n_spheres, size=n_rays)] + rng.uniform(-1.5, 1.5, (n_rays, 3)) - origins
    return centers, radii, origins, (d / np.linalg.norm(d, axis=1)[:, None]).astype(np.float32)


def old_numpy_loop(mi, si, shapes, shape_index):
    valid = np.array(si.is_valid(), dtype=bool)
    index = np.full(len(valid), MISS, dtype=np.int32)
    for shape, k in zip(shapes, shape_index):
        index[np.array(si.shape == mi.ShapePtr(shape), dtype=bool) & valid] = k
    return index


def old_select_chain(mi, si, shapes, shape_index):
    import drjit as dr

    index = dr.full(mi.Int32, MISS, dr.width(si.t))
    for shape, k in zip(shapes, shape_index):
        index = dr.select(si.shape == mi.ShapePtr(shape), k, index)
    valid = si.is_valid()
    dr.eval(valid, index)
    return np.where(np.array(valid, dtype=bool), np.array(index, dtype=np.int32), MISS)


def one_pass(mi, si, shapes, shape_index):
    valid = np.array(si.is_valid(), dtype=bool)
    return np.where(valid, sphere_indices(mi, np.array(registry_ids(mi, si.shape)), shapes, shape_index), MISS)


def first_and_best_seconds(fn, repeats: int):
    """Seconds of the first call (Dr.Jit compiles, or finds in its kernel cache, what it has not run in this
    process) and the best of ``repeats`` calls, and the answer."""
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return times[0], min(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=50_000)
    parser.add_argument("--spheres", type=int, nargs="+", default=[8, 512, 4096])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    import drjit as dr

    mi, previous = entrants.activate_variant("bench", LLVM_VARIANT)
    try:
        print(f"{args.rays} rays, {LLVM_VARIANT}; milliseconds of the first call / the best of {args.repeats}")
        for n in args.spheres:
            centers, radii, o, d = spheres_and_rays(n, args.rays, args.seed)
            mi_scene, shapes, shape_index = entrants.sphere_scene(mi, LLVM_VARIANT, centers, radii)
            si = mi_scene.ray_intersect(mi.Ray3f(mi.Point3f(*o.T), mi.Vector3f(*d.T)))
            dr.eval(si)
            timed = {name: first_and_best_seconds(lambda: fn(mi, si, shapes, shape_index), args.repeats)
                     for name, fn in (("one pass", one_pass), ("numpy loop", old_numpy_loop),
                                      ("select chain", old_select_chain))}
            new = timed["one pass"][2]
            assert all(np.array_equal(new, out) for _, _, out in timed.values()), f"{n} spheres: answers differ"
            first, best = timed["one pass"][:2]
            parts = [f"one pass {first * 1e3:.2f} / {best * 1e3:.2f}"] + [
                f"{name} {f * 1e3:.1f} / {b * 1e3:.1f} ({f / first:.0f}x / {b / best:.0f}x)"
                for name, (f, b, _) in timed.items() if name != "one pass"]
            print(f"{n:5d} spheres ({int(np.sum(new != MISS))} hits): " + "; ".join(parts), flush=True)
    finally:
        entrants.restore_variant(mi, previous)


if __name__ == "__main__":
    main()
