"""Throughput of the exact oracle, measured in one run (the ratios are what count on a shared machine).

Part 1, next to the float64 intersector on the same rays (a bundle from a 2 x 2 patch at z = 12 towards a cloud of
spheres around the origin): the oracle's rays/s, the speed-up of its float64 prefilter
(``exact_intersect(..., prefilter=False)`` against the default, results checked bit-identical) and of its float64
gaps for far misses (``pair_geometry`` over every pair with ``far_gaps=False``: double-word for every pair),
checked identical but for those gaps, which stay within their bound.

Part 2, culling (:mod:`harness.oracle.culling`): random non-overlapping spheres in a box, seen by a pinhole camera
outside it (about 50k rays), with and without the tree (``cull=False``; fewer rays at 10^4 spheres, where every pair
is solved), rays/s (median of the repeats) and the peak of the traced memory (``tracemalloc``, which numpy reports
its arrays to), results checked bit-identical on the rays both solved. Below ``CULL_MIN_SPHERES`` the default builds
no tree either: the two then run the same code, and their ratio shows the noise.

    .venv/bin/python benchmarks/oracle_throughput.py [--rays N] [--spheres M ...] [--cull-spheres M ...]

Target (issue 3): the oracle at least 1e6 rays/s for one sphere here.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc

import numpy as np

from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect, far_miss
from harness.oracle.exact import CULL_MIN_SPHERES


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


ROOT_OUTPUTS = ("index", "t_float32", "t_float64", "valid_ray", "valid_sphere")


def same_bits(x, y, names=ROOT_OUTPUTS) -> bool:
    """Two oracle results equal in every output of ``names`` and ``fallback_rays``, NaN bit patterns included."""
    return x.fallback_rays == y.fallback_rays and all(
        getattr(x, n).tobytes() == getattr(y, n).tobytes() for n in names)


def gaps_within_bound(fast, slow) -> bool:
    """The float64 gaps of far misses within ``GAP_BOUND_U + 8`` u of the double-word ones (the 8 is derived in
    tests/test_oracle_far_miss.py), every other gap bit-identical."""
    with np.errstate(invalid="ignore", divide="ignore"):
        err_u = np.abs(fast - slow) / (2.0**-53 * np.abs(slow))
    differ = fast.view(np.int64) != slow.view(np.int64)
    return bool((err_u[differ] <= far_miss.GAP_BOUND_U + 8).all())


def every_pair(result):
    n, m = len(result.index), len(result.radii)
    return np.repeat(np.arange(n), m), np.tile(np.arange(m), n)


def patch_part(args, rng) -> list[dict]:
    origins = (rng.uniform(-1, 1, (args.rays, 3)) + [0, 0, 12]).astype(np.float32)
    directions = (rng.uniform(-0.2, 0.2, (args.rays, 3)) + [0, 0, -1]).astype(np.float32)
    rows = []
    for m in args.spheres:
        many = m > 8  # then small spheres spread out, as in the shipped many_spheres scene
        centers = rng.uniform(*((-2.5, 2.5) if many else (-2, 2)), (m, 3)).astype(np.float32)
        radii = rng.uniform(*((0.1, 0.3) if many else (0.3, 1.0)), m).astype(np.float32)
        n = max(args.rays // 16, 1) if many else args.rays  # fewer rays keep the run short; rates are per ray
        call = (origins[:n], directions[:n], centers, radii, 0.0, np.inf)
        oracle_s = median_seconds(lambda: exact_intersect(*call), args.repeats)
        unfiltered_s = median_seconds(lambda: exact_intersect(*call, prefilter=False), args.repeats)
        f64_s = median_seconds(lambda: INTERSECTORS["rtg-f64"](*call), args.repeats)
        result = exact_intersect(*call)
        identical = same_bits(result, exact_intersect(*call, prefilter=False))
        double_word = exact_intersect(*call, far_gaps=False)
        pairs = every_pair(result)
        gaps_s = median_seconds(lambda: result.pair_geometry(*pairs), args.repeats)
        double_word_gaps_s = median_seconds(lambda: double_word.pair_geometry(*pairs), args.repeats)
        fast_gap, slow_gap = result.pair_geometry(*pairs)[0], double_word.pair_geometry(*pairs)[0]
        gaps_ok = same_bits(result, double_word) and gaps_within_bound(fast_gap, slow_gap)
        row = {"spheres": m, "rays": n, "oracle_rays_per_s": n / oracle_s,
               "oracle_unfiltered_rays_per_s": n / unfiltered_s, "prefilter_speedup": unfiltered_s / oracle_s,
               "pair_geometry_pairs_per_s": pairs[0].size / gaps_s,
               "far_gaps_speedup": double_word_gaps_s / gaps_s,
               "far_miss_pairs_differing": int((fast_gap.view(np.int64) != slow_gap.view(np.int64)).sum()),
               "rtg_f64_rays_per_s": n / f64_s, "oracle_over_rtg_f64_time": oracle_s / f64_s,
               "oracle_fallback_rays": result.fallback_rays, "prefilter_bit_identical": identical,
               "far_gaps_within_bound": gaps_ok}
        rows.append(row)
        print(f"{m:5d} spheres: oracle {row['oracle_rays_per_s']:.3g} rays/s ({row['prefilter_speedup']:.2f}x "
              f"the {row['oracle_unfiltered_rays_per_s']:.3g} without the prefilter, "
              f"{'bit-identical' if identical else 'RESULTS DIFFER'}), rtg-f64 {row['rtg_f64_rays_per_s']:.3g} "
              f"rays/s, oracle takes {row['oracle_over_rtg_f64_time']:.1f}x as long "
              f"({result.fallback_rays} rays needed the exact fallback); gaps of every pair "
              f"{row['pair_geometry_pairs_per_s']:.3g} pairs/s, {row['far_gaps_speedup']:.2f}x double-word's, "
              f"{'within the bound' if gaps_ok else 'GAPS OUT OF BOUND'}")
    return rows


def spheres_in_a_box(rng, m: int, half: float = 10.0):
    """``m`` spheres in ``[-half, half]^3``, none overlapping: one per cell of a jittered grid (radius 0.2 to 0.45
    of the cell, the centre moved within what keeps the sphere inside its cell). float32."""
    cells = int(np.ceil(m ** (1 / 3)))
    size = 2 * half / cells
    picked = rng.choice(cells**3, m, replace=False)
    ijk = np.column_stack(np.unravel_index(picked, (cells,) * 3))
    radius = size * rng.uniform(0.2, 0.45, m)
    slack = size / 2 - radius
    centre = -half + (ijk + 0.5) * size + rng.uniform(-1, 1, (m, 3)) * slack[:, None]
    return centre.astype(np.float32), radius.astype(np.float32)


def camera_rays(width: int, height: int, half: float = 10.0):
    """A pinhole camera at ``(0.3, 0.2, 3 half)`` looking down -z over the box (60 degrees across), one ray per
    pixel centre; float32 origins and directions (unnormalized, as the harness's cameras give)."""
    x = (np.arange(width) + 0.5) / width * 2 - 1
    y = (np.arange(height) + 0.5) / height * 2 - 1
    px, py = np.meshgrid(x * np.tan(np.radians(30)), y * np.tan(np.radians(30)) * height / width)
    directions = np.column_stack([px.ravel(), py.ravel(), -np.ones(px.size)])
    origins = np.tile([0.3, 0.2, 3 * half], (px.size, 1))
    return origins.astype(np.float32), directions.astype(np.float32)


def measured(fn, repeats: int):
    """``(result, median seconds over repeats, peak traced bytes of one more call)``: tracemalloc slows numpy's
    allocations, so the timed calls run without it."""
    seconds = median_seconds(fn, repeats)
    tracemalloc.start()
    result = fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, seconds, peak


def culling_part(args, rng) -> list[dict]:
    width = int(round(np.sqrt(args.cull_rays * 4 / 3)))
    origins, directions = camera_rays(width, args.cull_rays // width)
    n = len(origins)
    rows = []
    for m in args.cull_spheres:
        centers, radii = spheres_in_a_box(rng, m)
        # Every pair is solved without the tree: at 10^4 spheres a few thousand rays already take a while.
        n_flat = n if m * n <= args.flat_pairs_max else max(args.flat_pairs_max // m, 1)
        flat_rows = np.linspace(0, n - 1, n_flat).astype(int)
        culled, cull_s, cull_peak = measured(lambda: exact_intersect(origins, directions, centers, radii, 0.0,
                                                                     np.inf), args.repeats)
        flat, flat_s, flat_peak = measured(lambda: exact_intersect(origins[flat_rows], directions[flat_rows],
                                                                   centers, radii, 0.0, np.inf, cull=False),
                                           args.repeats)
        sub = exact_intersect(origins[flat_rows], directions[flat_rows], centers, radii, 0.0, np.inf)
        identical = same_bits(sub, flat)
        row = {"spheres": m, "rays": n, "culled_rays_per_s": n / cull_s, "culled_peak_mib": cull_peak / 2**20,
               "no_cull_rays": n_flat, "no_cull_rays_per_s": n_flat / flat_s, "no_cull_peak_mib": flat_peak / 2**20,
               "cull_speedup": (n / cull_s) / (n_flat / flat_s), "hits": int((culled.index >= 0).sum()),
               "fallback_rays": culled.fallback_rays, "cull_bit_identical": identical,
               "tree_built": m >= CULL_MIN_SPHERES}
        rows.append(row)
        tree = "with the tree" if row["tree_built"] else f"by default (no tree below {CULL_MIN_SPHERES} spheres)"
        print(f"{m:5d} spheres in a box, {n} camera rays: {row['culled_rays_per_s']:.3g} rays/s {tree} "
              f"(peak {row['culled_peak_mib']:.1f} MiB), {row['no_cull_rays_per_s']:.3g} rays/s without it on "
              f"{n_flat} rays (peak {row['no_cull_peak_mib']:.1f} MiB): {row['cull_speedup']:.3g}x, "
              f"{'bit-identical' if identical else 'RESULTS DIFFER'} ({row['hits']} hits, "
              f"{culled.fallback_rays} rays needed the exact fallback)")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=1 << 20)
    parser.add_argument("--spheres", type=int, nargs="*", default=[1, 8, 120])
    parser.add_argument("--cull-rays", type=int, default=50_000)
    parser.add_argument("--cull-spheres", type=int, nargs="*", default=[3, 120, 1024, 10_000])
    parser.add_argument("--flat-pairs-max", type=int, default=1 << 24,
                        help="most ray-sphere pairs of a run without the tree (fewer rays beyond)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = {"patch": patch_part(args, rng), "culling": culling_part(args, rng)}
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
