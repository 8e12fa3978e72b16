"""``harness stiff`` and ``harness sweep``: intersectors on the stiff families, and error against run time."""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from harness.cli.common import (
    DEFAULT_REPORTS_DIR,
    STARTED,
    STIFF_LATEST,
    SWEEP_LATEST,
    check_outputs,
    command_line,
    dask_option,
    fanout_of,
    intersector_options,
    report_to_ci,
    resolve_intersectors,
    scenes_option,
    write_out,
)
from harness.errors import InputError
from harness.progress import Progress
from harness.exit_codes import EXIT_FAIL, EXIT_PASS


def ray_count(text: str) -> int:
    """``--rays``: a whole number, written plainly or as ``1e8``."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value.is_integer() and abs(value) <= 2**53):
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}")
    return int(value)  # the command itself refuses one below 1


def add_parsers(sub) -> None:
    p = sub.add_parser("stiff", help="measure intersectors on the stiff and extreme ray families")
    intersector_options(p, "an entrant (repeat for several; default: every registered one and Mitsuba's)")
    p.add_argument("--family", action="append", default=None, metavar="NAME", help="a family (default: all)")
    p.add_argument("--rays", type=ray_count, default=None, metavar="N",
                   help="rays per family (default: 10000; 1e8 is fine: they come in batches, memory stays bounded)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")
    p.add_argument("--calibrate", action="store_true",
                   help="measure the default entrants and rewrite harness/stiff/thresholds.toml")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE",
                   help="also write JUnit XML: one test case per entrant and family")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write results.json here")
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="the project's pyproject.toml with [tool.sphere-harness] (default: ./pyproject.toml, if any)")
    dask_option(p, "the families")

    p = sub.add_parser("sweep", help="error against run time of every entrant on the scenes")
    scenes_option(p)
    intersector_options(p, "an entrant (repeat; default: every registered one, mitsuba-llvm and mitsuba-scalar)")
    p.add_argument("--repeats", type=int, default=3, help="runs per measurement; the median is kept")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")


def cmd_stiff(args) -> int:
    from harness import results as results_layer
    from harness.entrants import registry
    from harness.outputs import RUN_OVERHEAD_BYTES, run_folder
    from harness.project import load_project
    from harness.report import ci, console
    from harness.report.html import write_stiff_report
    from harness.report.junit import junit_xml
    from harness.results import new_run_dir, point_latest
    from harness.stiff.families import FAMILIES
    from harness.stiff.measure import stiff_stage
    from harness.stiff.thresholds import load_thresholds, write_thresholds

    for family in args.family or []:
        if family not in FAMILIES:
            raise InputError(f"--family: unknown family {family!r} (families: {', '.join(FAMILIES)})")
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed: must be >= 0 (a seed of numpy's generator), got {args.seed}")
    if args.rays is not None and args.rays < 1:
        raise InputError(f"--rays: must be >= 1, got {args.rays}")
    if args.calibrate and (args.intersector or args.family or args.rays or args.seed is not None):
        raise InputError("--calibrate measures the defaults: give it no --intersector, --family, --rays or --seed")
    project = load_project(args.config)
    check_outputs(args, RUN_OVERHEAD_BYTES, latest=(STIFF_LATEST,))
    entrants = resolve_intersectors(args, args.intersector or registry())
    with fanout_of(args) as fanout:  # --dask: a family per task on a cluster
        outcome = (fanout.stiff_stage if fanout else stiff_stage)(
            entrants, args.family, args.seed, args.rays, on_progress=Progress("stiff families"),
            expect=project.stiff_expectation)
    if args.calibrate:
        print(f"wrote {write_thresholds(outcome.result)}")
        outcome = dataclasses.replace(outcome, violations=[], thresholds=load_thresholds())
    result = outcome.result
    summary = results_layer.stiff_summary(outcome, command=command_line())
    failures = console.stiff_failure_lines(summary["stability"])
    for entrant in result.entrants:
        cells = [result.cell(entrant, f) for f in result.families]
        wrong = {c.family: c.wrong for c in cells if c.wrong}
        precision = {"f32": "float32", "f64": "float64"}.get(cells[0].precision, "?") if cells else "?"
        print(f"{entrant} ({precision}): {sum(wrong.values())} wrong rays of {sum(c.rays for c in cells)}"
              + (f" ({', '.join(f'{k} {v}' for k, v in wrong.items())})" if wrong else ""))
        for line in failures:  # one per failing family, under its entrant
            if line.startswith(f"{entrant} on "):
                print(console.INDENT + line)
    for expected in outcome.expected:
        print(f"expected to fail: {expected['entrant']} on {expected['family']} ({expected['reason']})")
    print(console.stiff_status_line(summary["stability"]) if outcome.failed else outcome.line())
    run_dir = new_run_dir(args.reports)
    with run_folder(run_dir):
        page = write_stiff_report(run_dir, outcome, summary)
        newest = point_latest(args.reports, run_dir, STIFF_LATEST)
    if args.json:
        write_out(args.json, results_layer.dumps(summary), "--json")
    if args.junit:
        write_out(args.junit, junit_xml(summary), "--junit")
    tally = console.stiff_tally(summary["stability"], time.perf_counter() - STARTED)
    report_to_ci(ci.stiff_step_summary("harness stiff: " + summary["verdict"].upper(), summary["stability"], tally,
                                       str(page)), ci.stiff_annotations(summary["stability"]))
    print(tally)
    print(f"report: {page} (the newest: {newest / page.name})")
    return EXIT_FAIL if outcome.failed else EXIT_PASS


def cmd_sweep(args) -> int:
    from harness.custom.drjit_backend import DRJIT_SUFFIX, default_device, unavailable_reason
    from harness.entrants import DEFAULT_INTERSECTOR, registry, resolve
    from harness.outputs import report_bytes, run_folder
    from harness.plan import plan_scene
    from harness.reference.mitsuba_env import choose_variant
    from harness.report.sweep_page import write_sweep_report
    from harness.results import new_run_dir, point_latest
    from harness.scene_folder import load_scenes, scene_paths
    from harness.sweep import suite_points, sweep_monte_carlo, sweep_scene

    if args.repeats < 1:
        raise InputError(f"--repeats: must be >= 1, got {args.repeats}")
    scenes = load_scenes(scene_paths(args.scenes, args.names))
    check_outputs(args, report_bytes([0] * len(scenes)), latest=(SWEEP_LATEST,))
    entrants = resolve_intersectors(args, args.intersector or [*registry("numpy"), "mitsuba-llvm", "mitsuba-scalar"])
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
    with run_folder(run_dir):
        page = write_sweep_report(run_dir, points, suite, command=command_line(), repeats=args.repeats)
        newest = point_latest(args.reports, run_dir, SWEEP_LATEST)  # `harness run` shows it on its index
    print(f"report: {page} (the newest: {newest / page.name}; `harness run` shows it on its index)")
    return EXIT_PASS


COMMANDS = {"stiff": cmd_stiff, "sweep": cmd_sweep}
