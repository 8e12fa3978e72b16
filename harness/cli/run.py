"""``harness run``, ``harness merge`` and ``harness baseline``: judging intersectors on the scenes."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

from harness import __version__
from harness.cli.common import (
    DEFAULT_REPORTS_DIR,
    STARTED,
    SWEEP_LATEST,
    check_outputs,
    command_line,
    dask_option,
    fanout_of,
    intersector_options,
    mitsuba_text,
    report_to_ci,
    resolve_intersectors,
    scenes_option,
    shown_path,
    write_out,
    xml_scenes,
)
from harness.errors import InputError
from harness.progress import Progress
from harness.exit_codes import EXIT_PASS


def add_parsers(sub) -> None:
    p = sub.add_parser("run", help="compare the custom renderer with the stored references")
    scenes_option(p, xml=True)
    intersector_options(p, "registered intersector (see `harness intersectors`) or a plugin function; repeat "
                           "for several, each judged on every scene (the index shows a scene x intersector matrix)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR",
                   help="where run folders go (default: reports/)")
    p.add_argument("--no-stiff", action="store_true",
                   help="skip the stiff stage (the stiff families that stiff scenes name)")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE",
                   help="also write JUnit XML: one test case per scene and stage")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write results.json here")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="run only the K-th of N deterministic shares of the scenes (join them with `harness merge`)")
    p.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="the project's pyproject.toml with [tool.sphere-harness] (default: ./pyproject.toml, if any)")
    p.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                   help="fail on regressions against this baseline (default: the project's baseline, if recorded)")
    dask_option(p, "the scenes and stiff families")

    p = sub.add_parser("baseline", help="record a run as the accepted state that later runs are compared with")
    p.add_argument("action", choices=("save",))
    p.add_argument("run", nargs="?", type=Path, default=None, metavar="RUN_DIR",
                   help="a run folder (default: reports/latest)")
    p.add_argument("-o", "--output", type=Path, default=None, metavar="FILE",
                   help="the baseline file (default: the project's baseline, else harness-baseline.json)")
    p.add_argument("--margin", type=float, default=None,
                   help="how much worse a gated metric may get before it regresses, as a share (default: the "
                        "project's baseline_margin, else 0.25)")
    p.add_argument("--config", type=Path, default=None, metavar="FILE")

    p = sub.add_parser("merge", help="join shard run folders into one report and one verdict")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")
    p.add_argument("--junit", type=Path, default=None, metavar="FILE")
    p.add_argument("--json", type=Path, default=None, metavar="FILE")


def cmd_run(args) -> int:
    from harness import results
    from harness.baseline import read_baseline
    from harness.entrants import DEFAULT_INTERSECTOR
    from harness.outputs import report_bytes
    from harness.project import load_project
    from harness.report import ci, console
    from harness.report.junit import junit_xml
    from harness.scene_folder import is_xml
    from harness.suite import run_matrix, run_suite, shard_of, shard_record

    import_seconds = time.perf_counter() - STARTED  # interpreter start excluded; the imports are most of it
    shard = _parse_shard(args.shard) if args.shard is not None else None  # `--shard=` is an error, not "all"
    if shard and any(is_xml(name) for name in args.names):
        raise InputError("--shard: give XML scenes through --scenes DIR, not by path (each shard's merge finds "
                         "its scenes in that folder)")
    scenes = xml_scenes(args)
    project = load_project(args.config)
    _check_expected_scenes(project, args.scenes)
    baseline_path = args.baseline or (project.baseline if project.baseline and project.baseline.is_file() else None)
    baseline = read_baseline(baseline_path) if baseline_path else None
    specs = list(dict.fromkeys(args.intersector or [DEFAULT_INTERSECTOR]))
    if len(specs) > 1 and shard:
        raise InputError("--shard: shards join single-intersector runs; give one --intersector")
    record = None
    if shard:
        record = shard_record(scenes, *shard, args.scenes)
        scenes = shard_of(scenes, *shard)
    check_outputs(args, report_bytes([s.camera.width * s.camera.height for s in scenes], len(specs)))
    intersectors = resolve_intersectors(args, specs)
    header = console.header_line(harness_version=__version__, mitsuba=mitsuba_text(),
                                 intersectors=[i.name for i in intersectors], scenes=len(scenes),
                                 scenes_dir=_shown_source(args),
                                 note=f"shard {shard[0]}/{shard[1]}" if shard else "")
    print(header, flush=True)  # before the progress on stderr
    sweep = args.reports / SWEEP_LATEST
    options = dict(stiff=not args.no_stiff,
                   refresh_command="harness reference --update " + (
                       " ".join(shlex.quote(n) for n in args.names) if any(is_xml(n) for n in args.names)
                       else f"--scenes {shlex.quote(str(args.scenes))}"),
                   sweep_dir=sweep if (sweep / "sweep.html").is_file() else None, import_seconds=import_seconds,
                   project=project, baseline=baseline, baseline_file=str(baseline_path or ""))
    with fanout_of(args) as options["fanout"]:  # --dask: the scenes and families on a cluster
        if len(intersectors) == 1:
            outcome = run_suite(scenes, intersectors[0], args.reports, command=command_line(),
                                on_progress=Progress("scenes"), shard=record, **options)
        else:
            outcome = run_matrix(scenes, intersectors, args.reports, command=command_line(),
                                 on_progress=Progress("scenes"), **options)
    if len(intersectors) == 1:
        suites, parts = [outcome], []
    else:
        suites = outcome.suites
        parts = [(suite.summary["intersector"], suite.summary) for suite in suites]
    for suite in suites:
        name = suite.summary["intersector"]
        records = {r["name"]: r for r in suite.summary["scenes"]}
        for result in suite.results:  # in the order they ran
            print("\n".join(console.scene_lines(records[result.name], name)))
        if suite.stability and suite.stability.failed:
            print(f"[{name}] {console.stiff_status_line(suite.summary['stability'])}")
            for line in console.stiff_failure_lines(suite.summary["stability"]):
                print(console.INDENT + line)
        elif suite.stability:
            print(f"[{name}] {suite.stability.line()}")
        if "baseline" in suite.summary:
            print(f"[{name}] {_baseline_line(suite.summary['baseline'])}")
            for regression in suite.summary["baseline"]["regressions"][1:]:
                print(f"[{name}] baseline regression: {regression['text']}")
    if args.json:
        write_out(args.json, results.dumps(outcome.summary), "--json")
    if args.junit:
        write_out(args.junit, junit_xml(outcome.summary, parts), "--junit")
    entries = [(suite.summary["intersector"], suite.summary) for suite in suites]
    files = {scene.name: scene.path for scene in scenes}
    extras = [f"{part} ({name})" if len(suites) > 1 else part
              for name, summary in entries for part in console.run_extras(summary)]
    tally = console.tally_line([r["status"] for _, summary in entries for r in summary["scenes"]],
                               time.perf_counter() - STARTED, extras)
    report_to_ci(ci.step_summary("harness run: " + outcome.summary["verdict"].upper(), entries, tally, header,
                                 str(outcome.index)),
                 ci.annotations(entries, lambda scene: files.get(scene, args.scenes / scene / "scene.toml")))
    print(tally)
    print(f"report: {outcome.index}")
    return outcome.exit_code


def _shown_source(args) -> str:
    """Where the scenes come from, for the header: ``--scenes``, or the folder of the XML files named alone."""
    from harness.scene_folder import is_xml

    if args.names and all(is_xml(n) for n in args.names):
        folders = {str(Path(n).parent) for n in args.names}
        return shown_path(folders.pop()) if len(folders) == 1 else ", ".join(shown_path(n) for n in args.names)
    return shown_path(args.scenes)


def _check_expected_scenes(project, scenes_dir: Path) -> None:
    """Every scene a project's expectation names is a scene of the folder."""
    from harness.errors import ConfigError
    from harness.scene_folder import scene_name, scene_paths

    available = {scene_name(p) for p in scene_paths(scenes_dir, xml=True)}
    for e in project.expectations:
        if e.scene is not None and e.scene not in available:
            raise ConfigError(project.path, e.source.split(": ", 1)[1] + ".scene",
                              f"no scene named {e.scene!r} in {scenes_dir}")


def _baseline_line(record: dict) -> str:
    found = record["regressions"]
    if not record["known"]:
        return f"baseline: not in {record['file']} (record it with `harness baseline save`)"
    if not found:
        return f"baseline: no regression against {record['file']}"
    return f"baseline: FAIL ({len(found)} regressions against {record['file']}; first: {found[0]['text']})"


def cmd_baseline(args) -> int:
    from harness import results
    from harness.baseline import baseline_of, baseline_text
    from harness.outputs import check_output_file
    from harness.project import DEFAULT_MARGIN, load_project

    project = load_project(args.config)
    run_dir = args.run or DEFAULT_REPORTS_DIR / "latest"
    summary = results.read_results(run_dir)
    if "entrants" in summary:
        summaries = [results.read_results(Path(run_dir) / e["dir"]) for e in summary["entrants"]]
    elif "scenes" in summary:
        summaries = [summary]
    else:
        raise InputError(f"{run_dir}: not a `harness run` folder (a baseline records scenes)")
    margin = args.margin if args.margin is not None else (project.margin if project.path else DEFAULT_MARGIN)
    if margin < 0:
        raise InputError(f"--margin: must be >= 0, got {margin}")
    output = args.output or project.baseline or Path("harness-baseline.json")
    check_output_file(output, "-o")
    baseline = baseline_of(summaries, command=command_line(), margin=margin)
    write_out(output, baseline_text(baseline), "-o")
    for name, entry in baseline["entrants"].items():
        print(f"[{name}] {len(entry['scenes'])} scenes and {len(entry['envelopes'])} stiff families recorded")
    print(f"wrote {output} (margin {margin:.0%})")
    return EXIT_PASS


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
    from harness.errors import StaleShard
    from harness.outputs import RUN_OVERHEAD_BYTES, run_folder
    from harness.report import ci, console
    from harness.report.junit import junit_xml
    from harness.report.merge import plan_merge, write_merge
    from harness.scene_folder import scene_file_in

    # Everything read, checked and rendered before anything is written: an error writes nothing at all.
    try:
        merge = plan_merge(args.runs)
    except StaleShard as e:
        print(f"error: {e}", file=sys.stderr)
        return results.EXIT_STALE
    summary = merge.summary
    junit = junit_xml(summary) if args.junit else None
    check_outputs(args, merge.bytes + RUN_OVERHEAD_BYTES)
    run_dir = results.new_run_dir(args.reports)
    with run_folder(run_dir):
        index = write_merge(merge, run_dir)
        results.point_latest(args.reports, run_dir)
    first = merge.shards[0].summary
    scenes_dir = Path(first["shard"]["scenes_dir"])
    references = sorted({f"{s['provenance'].get('mitsuba_version', '?')} {s['provenance'].get('variant', '?')}"
                         for s in summary["scenes"] if s.get("provenance")})
    header = console.header_line(
        harness_version=summary["harness_version"], intersectors=[summary["intersector"]],
        mitsuba=f"references by Mitsuba {', '.join(references) or '(none read)'}",
        scenes=len(summary["scenes"]), scenes_dir=shown_path(scenes_dir), note=f"{len(merge.shards)} shards merged")
    print(header)
    for scene in summary["scenes"]:
        print("\n".join(console.scene_lines(scene, summary["intersector"])))
    if summary.get("stability"):
        print(f"[{summary['intersector']}] " + (console.stiff_status_line(summary["stability"])
                                                if summary["stability"]["verdict"] == results.FAIL else "stiff: PASS"))
        for line in console.stiff_failure_lines(summary["stability"]):
            print(console.INDENT + line)
    if args.json:
        write_out(args.json, merge.results_text, "--json")
    if junit is not None:
        write_out(args.junit, junit, "--junit")
    machine_seconds = sum(summary.get("timings", {}).values())
    tally = console.tally_line([s["status"] for s in summary["scenes"]], machine_seconds, console.run_extras(summary),
                               where=f"of machine time over {len(merge.shards)} shards")
    entries = [(summary["intersector"], summary)]
    report_to_ci(ci.step_summary("harness merge: " + summary["verdict"].upper(), entries, tally, header, str(index)),
                 ci.annotations(entries, lambda scene: scene_file_in(scenes_dir, scene)))
    print(tally)
    print(f"report: {index}")
    return results.exit_code(summary)


COMMANDS = {"run": cmd_run, "baseline": cmd_baseline, "merge": cmd_merge}
