"""Throughput of the exact oracle next to the float64 intersector, on the same
rays, measured in one run (the ratio is what counts on a shared machine).

    .venv/bin/python benchmarks/oracle_throughput.py [--rays N] [--spheres M]

Target (issue 3): the oracle at least 1e6 rays/s for one sphere here.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=1 << 20)
    parser.add_argument("--spheres", type=int, nargs="*", default=[1, 8])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    origins = (rng.uniform(-1, 1, (args.rays, 3)) + [0, 0, 12]).astype(np.float32)
    directions = (rng.uniform(-0.2, 0.2, (args.rays, 3)) + [0, 0, -1]).astype(np.float32)
    rows = []
    for m in args.spheres:
        centers = rng.uniform(-2, 2, (m, 3)).astype(np.float32)
        radii = rng.uniform(0.3, 1.0, m).astype(np.float32)
        call = (origins, directions, centers, radii, 0.0, np.inf)
        oracle_s = median_seconds(lambda: exact_intersect(*call), args.repeats)
        f64_s = median_seconds(lambda: INTERSECTORS["rtg-f64"](*call), args.repeats)
        fallback = exact_intersect(*call).fallback_rays
        row = {"spheres": m, "rays": args.rays, "oracle_rays_per_s": args.rays / oracle_s,
               "rtg_f64_rays_per_s": args.rays / f64_s, "oracle_over_rtg_f64_time": oracle_s / f64_s,
               "oracle_fallback_rays": fallback}
        rows.append(row)
        print(f"{m:4d} spheres: oracle {row['oracle_rays_per_s']:.3g} rays/s, rtg-f64 "
              f"{row['rtg_f64_rays_per_s']:.3g} rays/s, oracle takes {row['oracle_over_rtg_f64_time']:.1f}x "
              f"as long ({fallback} rays needed the exact fallback)")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
