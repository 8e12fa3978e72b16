"""``harness bench``: its options, tables and files (the measuring is :mod:`harness.bench`)."""

from __future__ import annotations

import time
from pathlib import Path

from harness.cli.common import (
    DEFAULT_REPORTS_DIR,
    write_out,
)
from harness.errors import InputError
from harness.exit_codes import EXIT_PASS

DEFAULT_SEED, QUICK_RAYS = 0, 1 << 14
""":mod:`harness.bench.workload`'s, as plain numbers so that the parser loads no numpy (``harness --help``);
tests/test_cli.py holds them equal."""


def add_parsers(subparsers) -> None:
    p = subparsers.add_parser("bench", help="throughput of every intersector backend, Mitsuba, the oracle "
                                            "and the memory bound on the same rays")
    p.add_argument("--rays", type=int, default=None, metavar="N", help=f"rays per sphere count (default 2^20; "
                                                                       f"--quick: 2^{QUICK_RAYS.bit_length() - 1})")
    p.add_argument("--spheres", type=int, nargs="+", default=None, metavar="M",
                   help="sphere counts (default: 1 8 64 256; --quick: 1 8)")
    p.add_argument("--repeats", type=int, default=None, metavar="K",
                   help="timed calls per entry, the median is kept (default 5; --quick: 1)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED)
    p.add_argument("--quick", action="store_true", help="a small smoke run: 2^14 rays, 1 and 8 spheres, 1 repeat")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="folder for the plot and the JSON (default: reports/bench-<UTC time>/)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE",
                   help="the JSON (default: DIR/bench.json; with --scale DIR/scale.json)")
    p.add_argument("--scale", action="store_true",
                   help="wall time and peak memory of `harness run` against `harness reference` over image sizes "
                        "and sphere counts, Dr.Jit's compile time and the brute-force / BVH crossover "
                        "(see --ladder; --repeats default 3)")
    p.add_argument("--ladder", choices=("quick", "full"), default=None,
                   help="--scale's scenes: full (the default) or quick (a 64 x 48 image, 1 to 8 spheres; the "
                        "default with --quick)")


def bench_options(args) -> tuple[int, list[int], int]:
    from harness.bench.workload import (
        DEFAULT_RAYS,
        DEFAULT_REPEATS,
        DEFAULT_SPHERES,
        QUICK_RAYS,
        QUICK_REPEATS,
        QUICK_SPHERES,
    )

    rays = args.rays if args.rays is not None else (QUICK_RAYS if args.quick else DEFAULT_RAYS)
    spheres = args.spheres if args.spheres is not None else list(QUICK_SPHERES if args.quick else DEFAULT_SPHERES)
    repeats = args.repeats if args.repeats is not None else (QUICK_REPEATS if args.quick else DEFAULT_REPEATS)
    if rays < 1:
        raise InputError(f"--rays: must be >= 1, got {rays}")
    if not spheres or min(spheres) < 1:
        raise InputError(f"--spheres: every count must be >= 1, got {spheres}")
    if repeats < 1:
        raise InputError(f"--repeats: must be >= 1, got {repeats}")
    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0 (a seed of numpy's generator), got {args.seed}")
    return rays, spheres, repeats


def cmd_bench(args) -> int:
    """``harness bench``: measure, print the tables, write the JSON and the plot. Returns 0."""
    if args.scale:
        return cmd_scale(args)
    if args.ladder is not None:
        raise InputError("--ladder: only with --scale")
    import json

    from harness.bench import format_tables, plot, run_bench
    from harness.bench.measure import QUICK_SHADING_SCENES, SHADING_SCENES
    from harness.bench.timing import ORACLE_CALL_SECONDS, SLOW_CALL_SECONDS
    from harness.outputs import RUN_OVERHEAD_BYTES, check_output_file, check_reports_dir

    rays, spheres, repeats = bench_options(args)
    folder = args.out if args.out is not None else new_bench_dir(DEFAULT_REPORTS_DIR)
    json_path = args.json if args.json is not None else folder / "bench.json"
    check_reports_dir(folder, RUN_OVERHEAD_BYTES, latest=(), option="--out")
    check_output_file(json_path, "--json")
    print(f"harness bench: {rays} rays per sphere count {' '.join(map(str, spheres))}, median of >= {repeats} calls "
          f"after a warm-up, seed {args.seed}; numpy and the oracle on a prefix of the rays sized to "
          f"~{SLOW_CALL_SECONDS:g} s / ~{ORACLE_CALL_SECONDS:g} s a call", flush=True)
    shading_scenes = QUICK_SHADING_SCENES if args.quick else SHADING_SCENES
    record = run_bench(rays, spheres, repeats, args.seed, shading_scenes=shading_scenes,
                       log=lambda s: print(f"  measuring {s}", flush=True))
    print(f"machine: {record['machine']}; Dr.Jit device {record['config']['drjit_device']}; "
          f"measured in {record['seconds']:.0f} s")
    print(format_tables(record))
    folder.mkdir(parents=True, exist_ok=True)
    figure = folder / "throughput.png"
    plot(record, figure)
    record["figure"] = str(figure)
    write_out(json_path, json.dumps(record, indent=1), "--json")
    print(f"\nplot: {figure}\njson: {json_path}")
    return EXIT_PASS


def cmd_scale(args) -> int:
    """``harness bench --scale``: measure the ladder, print its tables, write the JSON. Returns 0."""
    import json

    from harness.bench.scale import DEFAULT_REPEATS, LADDERS, run_scale
    from harness.bench.tables import format_scale
    from harness.outputs import check_output_file

    for option, value in (("--rays", args.rays), ("--spheres", args.spheres)):
        if value is not None:
            raise InputError(f"{option}: not used by --scale (its ladders are fixed: --ladder quick|full)")
    ladder = LADDERS[args.ladder or ("quick" if args.quick else "full")]
    repeats = args.repeats if args.repeats is not None else DEFAULT_REPEATS
    if repeats < 1:
        raise InputError(f"--repeats: must be >= 1, got {repeats}")
    if args.seed < 0:
        raise InputError(f"--seed: must be >= 0 (a seed of numpy's generator), got {args.seed}")
    folder = args.out if args.out is not None else new_bench_dir(DEFAULT_REPORTS_DIR)
    json_path = args.json if args.json is not None else folder / "scale.json"
    check_output_file(json_path, "--json")
    print(f"harness bench --scale: ladder {ladder.name}, {len(ladder.rungs)} scenes, {repeats} repeats, "
          f"seed {args.seed}", flush=True)
    record = run_scale(ladder, repeats, args.seed, log=lambda s: print(f"  {s}", flush=True))
    print(f"machine: {record['machine']}; measured in {record['seconds']:.0f} s")
    print(format_scale(record))
    json_path.parent.mkdir(parents=True, exist_ok=True)
    write_out(json_path, json.dumps(record, indent=1), "--json")
    print(f"\njson: {json_path}")
    return EXIT_PASS


def new_bench_dir(reports: Path) -> Path:
    """``reports/bench-<UTC time>``, a new folder name."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    path = reports / f"bench-{stamp}"
    k = 1
    while path.exists():
        path = reports / f"bench-{stamp}-{k}"
        k += 1
    return path


COMMANDS = {"bench": cmd_bench}
