"""Command line: the only place that prints verdicts and chooses exit codes.

Exit codes: 0 every scene passes; 1 a scene fails its gate; 2 bad input (a
scene file, a plugin, an option) or a missing or unreadable reference; 3 a
stale reference (the scene changed, or ``reference --check`` finds that the
installed Mitsuba renders it differently).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shlex
import signal
import sys
import tempfile
import time
from pathlib import Path

from harness.errors import HarnessError, InputError
from harness.progress import Progress
from harness.results import EXIT_FAIL, EXIT_INPUT, EXIT_PASS, EXIT_STALE

_STARTED = time.perf_counter()
"""Set when the CLI module loads, before the deferred heavy imports (numpy and the
harness modules that ``harness run`` needs): the start of its "import" stage."""

SWEEP_LATEST = "sweep-latest"

DEFAULT_REPORTS_DIR = Path("reports")


def _scenes_option(parser: argparse.ArgumentParser) -> None:
    from harness.scene_folder import DEFAULT_SCENES_DIR

    parser.add_argument("names", nargs="*", metavar="NAME", help="scene names (default: all)")
    parser.add_argument("--scenes", type=Path, default=DEFAULT_SCENES_DIR, metavar="DIR",
                        help="folder of <name>/scene.toml (default: the shipped reference_scenes/)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="compare the custom renderer with the stored references")
    _scenes_option(p)
    p.add_argument("--intersector", action="append", default=None, metavar="NAME|MODULE:FUNCTION",
                   help="registered intersector (see `harness intersectors`) or a plugin function; repeat for "
                        "several, each judged on every scene (the index shows a scene x intersector matrix)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR",
                   help="where run folders go (default: reports/)")
    p.add_argument("--precision", choices=("f32", "f64"), default=None,
                   help="judge plugin intersectors as float32 or float64 (default: their PRECISION attribute, "
                        "else the dtype of the t they return)")
    p.add_argument("--no-stiff", action="store_true",
                   help="skip the stiff stage (the stiff families that stiff scenes name)")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE",
                   help="also write JUnit XML: one test case per scene and stage")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write results.json here")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="run only the K-th of N deterministic shares of the scenes (join them with `harness merge`)")

    p = sub.add_parser("merge", help="join shard run folders into one report and one verdict")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE")
    p.add_argument("--json", type=Path, default=None, metavar="FILE")

    p = sub.add_parser("stiff", help="measure intersectors on the stiff and extreme ray families")
    p.add_argument("--intersector", action="append", default=None, metavar="NAME|MODULE:FUNCTION",
                   help="an entrant (repeat for several; default: every registered one and Mitsuba's)")
    p.add_argument("--family", action="append", default=None, metavar="NAME", help="a family (default: all)")
    p.add_argument("--precision", choices=("f32", "f64"), default=None,
                   help="judge plugin intersectors as float32 or float64 (default: their PRECISION attribute, "
                        "else the dtype of the t they return)")
    p.add_argument("--rays", type=int, default=None, metavar="N", help="rays per family (default: 10000)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")
    p.add_argument("--calibrate", action="store_true",
                   help="measure the default entrants and rewrite harness/stiff/thresholds.toml")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE",
                   help="also write JUnit XML: one test case per entrant and family")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write results.json here")

    p = sub.add_parser("sweep", help="error against run time of every entrant on the scenes")
    _scenes_option(p)
    p.add_argument("--intersector", action="append", default=None, metavar="NAME|MODULE:FUNCTION",
                   help="an entrant (repeat; default: every registered one, mitsuba-llvm and mitsuba-scalar)")
    p.add_argument("--repeats", type=int, default=3, help="runs per measurement; the median is kept")
    p.add_argument("--precision", choices=("f32", "f64"), default=None,
                   help="judge plugin intersectors as float32 or float64 (default: their PRECISION attribute, "
                        "else the dtype of the t they return)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")

    p = sub.add_parser("reference", help="render and store Mitsuba references (refused when CI is set)")
    _scenes_option(p)
    p.add_argument("--variant", default=None, help="Mitsuba variant (default: llvm_ad_rgb, else scalar_rgb)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--missing", action="store_true", help="render only the references that are absent")
    mode.add_argument("--update", action="store_true", help="re-render the named scenes and show what changed")
    mode.add_argument("--check", action="store_true",
                      help="re-render in memory; report stored references that no longer match (exit 3)")

    p = sub.add_parser("export", help="write a scene as Mitsuba 3 XML")
    p.add_argument("name", metavar="NAME")
    p.add_argument("--scenes", type=Path, default=None, metavar="DIR")
    p.add_argument("-o", "--output", type=Path, default=None, help="file to write (default: stdout)")

    p = sub.add_parser("selftest", help="seeded faults that the gate must catch (exit 1 if one slips through)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")

    p = sub.add_parser("scenes", help="list the scenes with the stages each needs")
    p.add_argument("--scenes", type=Path, default=None, metavar="DIR")

    _bench_parser(sub)
    sub.add_parser("intersectors", help="list the registered intersectors")
    return parser


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `harness run | head` ends quietly
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except HarnessError as e:  # every HarnessError is bad input or a reference problem
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT


def cmd_run(args) -> int:
    from harness import results
    from harness.entrants import DEFAULT_INTERSECTOR, resolve
    from harness.report.junit import junit_xml
    from harness.scene_folder import load_scenes, scene_paths
    from harness.suite import run_matrix, run_suite, shard_of

    import_seconds = time.perf_counter() - _STARTED  # interpreter start excluded; the imports are most of it
    scenes = load_scenes(scene_paths(args.scenes, args.names))
    if args.shard:
        scenes = shard_of(scenes, *_parse_shard(args.shard))
    specs = list(dict.fromkeys(args.intersector or [DEFAULT_INTERSECTOR]))
    intersectors = [resolve(spec, args.precision) for spec in specs]
    if len(intersectors) > 1 and args.shard:
        raise InputError("--shard: shards join single-intersector runs; give one --intersector")
    sweep = args.reports / SWEEP_LATEST
    options = dict(stiff=not args.no_stiff,
                   refresh_command=f"harness reference --update --scenes {shlex.quote(str(args.scenes))}",
                   sweep_dir=sweep if (sweep / "sweep.html").is_file() else None, import_seconds=import_seconds)
    if len(intersectors) == 1:
        outcome = run_suite(scenes, intersectors[0], args.reports, command=_command(),
                            on_progress=Progress("scenes"), **options)
        suites, parts = [outcome], []
    else:
        outcome = run_matrix(scenes, intersectors, args.reports, command=_command(),
                             on_progress=Progress("scenes"), **options)
        suites = outcome.suites
        parts = [(suite.summary["intersector"], suite.summary) for suite in suites]
    for suite in suites:
        for result in suite.results:
            print(result.summary_line())
        if suite.stability:
            print(f"[{suite.summary['intersector']}] {suite.stability.line()}")
    if args.json:
        _write_out(args.json, results.dumps(outcome.summary))
    if args.junit:
        _write_out(args.junit, junit_xml(outcome.summary, parts))
    print(f"report: {outcome.index}")
    return outcome.exit_code


def _parse_shard(text: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise InputError(f"--shard: expected K/N such as 2/4, got {text!r}") from None
    if not 1 <= k <= n:
        raise InputError(f"--shard: K must be in 1..N, got {text!r}")
    return k, n


def cmd_merge(args) -> int:
    from harness import results
    from harness.report.junit import junit_xml
    from harness.report.merge import merge_runs

    run_dir = results.new_run_dir(args.reports)
    summary, index = merge_runs(args.runs, run_dir)
    results.point_latest(args.reports, run_dir)
    for scene in summary["scenes"]:
        print(f"{scene['name']}: {scene['status'].upper()}")
    if args.json:
        _write_out(args.json, results.dumps(summary))
    if args.junit:
        _write_out(args.junit, junit_xml(summary))
    print(f"report: {index}")
    return results.exit_code(summary)


def _command() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in (sys.argv[1:] or ["run"]))


def _write_out(path: Path, text: str) -> None:
    """Write a file the user named, whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def cmd_stiff(args) -> int:
    from harness import results as results_layer
    from harness.entrants import registry, resolve
    from harness.report.html import write_stiff_report
    from harness.report.junit import junit_xml
    from harness.results import new_run_dir, point_latest
    from harness.stiff.families import FAMILIES
    from harness.stiff.measure import stiff_stage
    from harness.stiff.thresholds import load_thresholds, write_thresholds

    for family in args.family or []:
        if family not in FAMILIES:
            raise InputError(f"--family: unknown family {family!r} (families: {', '.join(FAMILIES)})")
    if args.rays is not None and args.rays < 1:
        raise InputError(f"--rays: must be >= 1, got {args.rays}")
    if args.calibrate and (args.intersector or args.family or args.rays or args.seed is not None):
        raise InputError("--calibrate measures the defaults: give it no --intersector, --family, --rays or --seed")
    entrants = [resolve(name, args.precision) for name in args.intersector or registry()]
    outcome = stiff_stage(entrants, args.family, args.seed, args.rays, on_progress=Progress("stiff families"))
    if args.calibrate:
        print(f"wrote {write_thresholds(outcome.result)}")
        outcome = dataclasses.replace(outcome, violations=[], thresholds=load_thresholds())
    result = outcome.result
    for entrant in result.entrants:
        cells = [result.cell(entrant, f) for f in result.families]
        wrong = {c.family: c.wrong for c in cells if c.wrong}
        precision = {"f32": "float32", "f64": "float64"}.get(cells[0].precision, "?") if cells else "?"
        print(f"{entrant} ({precision}): {sum(wrong.values())} wrong rays of {sum(c.rays for c in cells)}"
              + (f" ({', '.join(f'{k} {v}' for k, v in wrong.items())})" if wrong else ""))
    for violation in outcome.envelope_violations:
        print(violation.line())
    for violation in outcome.violations:
        print(f"outside thresholds: {violation.line()}")
    print(outcome.line())
    run_dir = new_run_dir(args.reports)
    summary = results_layer.stiff_summary(outcome, command=_command())
    page = write_stiff_report(run_dir, outcome, summary)
    point_latest(args.reports, run_dir)
    if args.json:
        _write_out(args.json, results_layer.dumps(summary))
    if args.junit:
        _write_out(args.junit, junit_xml(summary))
    print(f"report: {page}")
    return EXIT_FAIL if outcome.failed else EXIT_PASS


def cmd_sweep(args) -> int:
    from harness.custom.drjit_backend import DRJIT_SUFFIX, default_device, unavailable_reason
    from harness.entrants import DEFAULT_INTERSECTOR, registry, resolve
    from harness.plan import plan_scene
    from harness.reference.mitsuba_env import choose_variant
    from harness.report.sweep_page import write_sweep_report
    from harness.results import new_run_dir, point_latest
    from harness.scene_folder import load_scenes, scene_paths
    from harness.sweep import suite_points, sweep_monte_carlo, sweep_scene

    if args.repeats < 1:
        raise InputError(f"--repeats: must be >= 1, got {args.repeats}")
    scenes = load_scenes(scene_paths(args.scenes, args.names))
    entrants = [resolve(n, args.precision)
                for n in args.intersector or [*registry("numpy"), "mitsuba-llvm", "mitsuba-scalar"]]
    progress = Progress("sweep")
    points = []
    variant = choose_variant().variant
    # The default intersector with each shader: numpy's, and Dr.Jit's where it runs.
    shaders = [resolve(DEFAULT_INTERSECTOR)]
    if unavailable_reason(default_device()) is None:
        shaders.append(resolve(DEFAULT_INTERSECTOR + DRJIT_SUFFIX))
    for done, scene in enumerate(scenes):
        progress(done, len(scenes), scene.name)
        points += sweep_scene(scene, entrants, repeats=args.repeats)
        if plan_scene(scene).has("monte_carlo"):
            points += sweep_monte_carlo(scene, shaders, variant)
    progress(len(scenes), len(scenes), "done")
    suite = suite_points(points)
    for p in sorted(suite, key=lambda p: p.seconds):
        print(f"{p.entrant}: {p.seconds:.3g} s in all, worst wrong share {p.wrong_fraction:.3g}, worst p99 "
              f"relative t error {p.t_rel_err_p99:.3g}{' (Pareto front)' if p.pareto else ''}")
    run_dir = new_run_dir(args.reports)
    page = write_sweep_report(run_dir, points, suite, command=_command(), repeats=args.repeats)
    point_latest(args.reports, run_dir)
    point_latest(args.reports, run_dir, SWEEP_LATEST)  # `harness run` shows the newest sweep on its index
    print(f"report: {page}")
    return EXIT_PASS


def cmd_reference(args) -> int:
    from harness.reference.mitsuba_env import choose_variant
    from harness.reference.render import render_reference
    from harness.reference.workflow import diff_references
    from harness.scene_folder import load_scenes, scene_paths
    from harness.store import read_render, reference_path, write_render

    writes = not args.check
    if writes and os.environ.get("CI"):
        raise InputError("harness reference: refused because CI is set: references change only on purpose, "
                         "on a developer's machine (run it there and commit the result; --check is allowed)")
    if args.update and not args.names:
        raise InputError("harness reference --update: name the scenes to update")
    scenes = load_scenes(scene_paths(args.scenes, args.names))
    if args.missing:
        scenes = [s for s in scenes if not reference_path(s).is_file()]
        if not scenes:
            print("every reference is present")
            return EXIT_PASS
    choice = choose_variant(args.variant)
    if choice.note:
        print(choice.note)
    stale = 0
    progress = Progress("references")
    for done, scene in enumerate(scenes):
        progress(done, len(scenes), scene.name)
        path = reference_path(scene)
        render, provenance = render_reference(scene, choice.variant)
        old = None
        if path.is_file():
            try:
                old = read_render(path)
            except HarnessError as e:
                print(f"{scene.name}: the stored reference is unreadable ({e})")
        diff = diff_references(old[0], old[1], render, provenance) if old else None
        if args.check:
            if old is None or diff.changed:
                stale += 1
                print(f"{scene.name}: STALE " + ("(no readable reference)" if old is None else "; ".join(diff.lines)))
            else:
                print(f"{scene.name}: matches Mitsuba {provenance['mitsuba_version']} {choice.variant}")
            continue
        write_render(path, render, (scene.camera.height, scene.camera.width), provenance)
        change = "new" if old is None else ("unchanged" if not diff.changed else "; ".join(diff.lines))
        print(f"{scene.name}: wrote {path} (Mitsuba {provenance['mitsuba_version']} {choice.variant}, "
              f"{provenance['integrator']}): {change}")
    progress(len(scenes), len(scenes), "done")
    return EXIT_STALE if stale else EXIT_PASS


def cmd_export(args) -> int:
    from harness.reference.scene_spec import scene_spec, to_xml
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths

    (scene,) = load_scenes(scene_paths(args.scenes or DEFAULT_SCENES_DIR, [args.name]))
    xml = to_xml(scene_spec(scene))
    if args.output is None:
        sys.stdout.write(xml)
        return EXIT_PASS
    _write_out(args.output, xml)
    print(f"{scene.name}: wrote {args.output}")
    return EXIT_PASS


def cmd_selftest(args) -> int:
    from harness.results import new_run_dir
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
    from harness.selftest import FAULTS, run_selftest

    names = sorted({f.scene for f in FAULTS})
    scenes = {s.name: s for s in load_scenes(scene_paths(DEFAULT_SCENES_DIR, names))}
    outcomes = run_selftest(scenes, new_run_dir(args.reports) / "selftest", on_progress=Progress("selftest"))
    for outcome in outcomes:
        print(outcome.line())
    missed = [o for o in outcomes if not o.caught]
    print(f"{len(outcomes) - len(missed)} of {len(outcomes)} faults caught")
    return EXIT_FAIL if missed else EXIT_PASS


def cmd_scenes(args) -> int:
    from harness.plan import plan_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths

    scenes = load_scenes(scene_paths(args.scenes or DEFAULT_SCENES_DIR))
    width = max(len(s.name) for s in scenes)
    for scene in scenes:
        plan = plan_scene(scene)
        integrator = plan.integrator["type"] + (f" max_depth={plan.integrator['max_depth']}"
                                                if "max_depth" in plan.integrator else "")
        print(f"{scene.name:<{width}}  {' '.join(plan.stages):<44}  Mitsuba: {integrator}")
    return EXIT_PASS


# --- harness bench ---------------------------------------------------------------------------------

def _bench_parser(subparsers) -> None:
    from harness.bench.workload import DEFAULT_SEED, QUICK_RAYS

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
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="the JSON (default: DIR/bench.json)")


def _bench_options(args) -> tuple[int, list[int], int]:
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
    return rays, spheres, repeats


def cmd_bench(args) -> int:
    """``harness bench``: measure, print the tables, write the JSON and the plot. Returns 0."""
    import json

    from harness.bench import format_tables, plot, run_bench
    from harness.bench.measure import QUICK_SHADING_SCENES, SHADING_SCENES
    from harness.bench.timing import ORACLE_CALL_SECONDS, SLOW_CALL_SECONDS

    rays, spheres, repeats = _bench_options(args)
    out_dir = args.out if args.out is not None else _bench_out_dir(DEFAULT_REPORTS_DIR)
    json_path = args.json if args.json is not None else out_dir / "bench.json"
    print(f"harness bench: {rays} rays per sphere count {' '.join(map(str, spheres))}, median of >= {repeats} calls "
          f"after a warm-up, seed {args.seed}; numpy and the oracle on a prefix of the rays sized to "
          f"~{SLOW_CALL_SECONDS:g} s / ~{ORACLE_CALL_SECONDS:g} s a call", flush=True)
    shading_scenes = QUICK_SHADING_SCENES if args.quick else SHADING_SCENES
    record = run_bench(rays, spheres, repeats, args.seed, shading_scenes=shading_scenes,
                       log=lambda s: print(f"  measuring {s}", flush=True))
    print(f"machine: {record['machine']}; Dr.Jit device {record['config']['drjit_device']}; "
          f"measured in {record['seconds']:.0f} s")
    print(format_tables(record))
    out_dir.mkdir(parents=True, exist_ok=True)
    figure = out_dir / "throughput.png"
    plot(record, figure)
    record["figure"] = str(figure)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(record, indent=1))
    print(f"\nplot: {figure}\njson: {json_path}")
    return EXIT_PASS


def _bench_out_dir(reports: Path) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    path = reports / f"bench-{stamp}"
    k = 1
    while path.exists():
        path = reports / f"bench-{stamp}-{k}"
        k += 1
    return path


def cmd_intersectors(args) -> int:
    from harness.entrants import DEFAULT_INTERSECTOR, registry

    everyone = registry()
    width = max(len(n) for n in everyone)
    for name, intersector in everyone.items():
        mark = " (default)" if name == DEFAULT_INTERSECTOR else ""
        print(f"{name:<{width}}  {intersector.summary}{mark}")
    print("plugins: --intersector MODULE:FUNCTION, "
          "intersect(origins, directions, centers, radii, tmin, tmax) -> (t, index)")
    return EXIT_PASS


COMMANDS = {"run": cmd_run, "stiff": cmd_stiff, "sweep": cmd_sweep, "selftest": cmd_selftest, "scenes": cmd_scenes,
            "reference": cmd_reference, "merge": cmd_merge, "bench": cmd_bench,
            "export": cmd_export, "intersectors": cmd_intersectors}

if __name__ == "__main__":
    sys.exit(main())
