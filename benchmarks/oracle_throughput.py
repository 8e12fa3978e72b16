"""Throughput of the exact oracle next to the float64 intersector, on the same
rays, measured in one run (the ratio is what counts on a shared machine), the
speed-up of its float64 prefilter (``exact_intersect(..., prefilter=False)``
against the default), results checked bit-identical, and of its float64 gaps
for far misses (``far_gaps=False``: double-word gaps for every pair, as before),
checked identical but for those gaps, which stay within their bound.

    .venv/bin/python benchmarks/oracle_throughput.py [--rays N] [--spheres M ...]

Target (issue 3): the oracle at least 1e6 rays/s for one sphere here.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect, far_miss


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


ROOT_OUTPUTS = ("index", "t_float32", "t_float64", "valid_ray", "valid_sphere")


def same_bits(x, y, names=ROOT_OUTPUTS + ("silhouette_gap", "centre_distance")) -> bool:
    """Two oracle results equal in every output of ``names`` and ``fallback_rays``, NaN bit patterns included."""
    return x.fallback_rays == y.fallback_rays and all(
        getattr(x, n).tobytes() == getattr(y, n).tobytes() for n in names)


def gaps_within_bound(fast, slow) -> bool:
    """The float64 gaps of far misses within ``GAP_BOUND_U + 8`` u of the double-word ones (the 8 is derived in
    tests/test_oracle_far_miss.py), every other gap bit-identical."""
    with np.errstate(invalid="ignore", divide="ignore"):
        err_u = np.abs(fast.silhouette_gap - slow.silhouette_gap) / (2.0**-53 * np.abs(slow.silhouette_gap))
    differ = fast.silhouette_gap.view(np.int64) != slow.silhouette_gap.view(np.int64)
    return bool((err_u[differ] <= far_miss.GAP_BOUND_U + 8).all())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=1 << 20)
    parser.add_argument("--spheres", type=int, nargs="*", default=[1, 8, 120])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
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
        double_word_gaps_s = median_seconds(lambda: exact_intersect(*call, far_gaps=False), args.repeats)
        f64_s = median_seconds(lambda: INTERSECTORS["rtg-f64"](*call), args.repeats)
        result = exact_intersect(*call)
        identical = same_bits(result, exact_intersect(*call, prefilter=False))
        double_word = exact_intersect(*call, far_gaps=False)
        gaps_ok = same_bits(result, double_word, ROOT_OUTPUTS) and gaps_within_bound(result, double_word)
        float64_pairs = int((result.silhouette_gap.view(np.int64) != double_word.silhouette_gap.view(np.int64)).sum())
        row = {"spheres": m, "rays": n, "oracle_rays_per_s": n / oracle_s,
               "oracle_unfiltered_rays_per_s": n / unfiltered_s, "prefilter_speedup": unfiltered_s / oracle_s,
               "oracle_double_word_gaps_rays_per_s": n / double_word_gaps_s,
               "far_gaps_speedup": double_word_gaps_s / oracle_s, "far_miss_pairs_differing": float64_pairs,
               "rtg_f64_rays_per_s": n / f64_s, "oracle_over_rtg_f64_time": oracle_s / f64_s,
               "oracle_fallback_rays": result.fallback_rays, "prefilter_bit_identical": identical,
               "far_gaps_within_bound": gaps_ok}
        rows.append(row)
        print(f"{m:4d} spheres: oracle {row['oracle_rays_per_s']:.3g} rays/s ({row['prefilter_speedup']:.2f}x "
              f"the {row['oracle_unfiltered_rays_per_s']:.3g} without the prefilter, "
              f"{'bit-identical' if identical else 'RESULTS DIFFER'}; {row['far_gaps_speedup']:.2f}x the "
              f"{row['oracle_double_word_gaps_rays_per_s']:.3g} with double-word gaps for every pair, "
              f"{'within the bound' if gaps_ok else 'GAPS OUT OF BOUND'}), rtg-f64 {row['rtg_f64_rays_per_s']:.3g} "
              f"rays/s, oracle takes {row['oracle_over_rtg_f64_time']:.1f}x as long "
              f"({result.fallback_rays} rays needed the exact fallback)")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
