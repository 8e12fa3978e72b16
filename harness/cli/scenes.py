"""The scene folder's commands: references, export, the scenes' stages, the self-test, the registered intersectors."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from harness.cli.common import (
    DEFAULT_REPORTS_DIR,
    check_outputs,
    dask_option,
    fanout_of,
    scenes_option,
    write_out,
    xml_scenes,
)
from harness.errors import InputError
from harness.exit_codes import EXIT_FAIL, EXIT_INPUT, EXIT_PASS, EXIT_STALE
from harness.progress import Progress


def add_parsers(sub) -> None:
    p = sub.add_parser("reference", help="render and store Mitsuba references (refused when CI is set)")
    scenes_option(p, xml=True)
    p.add_argument("--variant", default=None, help="Mitsuba variant (default: llvm_ad_rgb, else scalar_rgb)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--missing", action="store_true", help="render only the references that are absent")
    mode.add_argument("--update", action="store_true", help="re-render the named scenes and show what changed")
    mode.add_argument("--check", action="store_true",
                      help="re-render in memory; report stored references that no longer match (exit 3)")
    dask_option(p, "the renders")

    p = sub.add_parser("export", help="write a scene as Mitsuba 3 XML, or every file (and the one-line recipe) "
                                      "that renders its stored reference with Mitsuba alone")
    p.add_argument("name", metavar="NAME")
    p.add_argument("--scenes", type=Path, default=None, metavar="DIR")
    where = p.add_mutually_exclusive_group()
    where.add_argument("-o", "--output", type=Path, default=None,
                       help="file to write the whole scene to, NAME.xml's content (default: stdout)")
    where.add_argument("--dir", type=Path, default=None, metavar="DIR",
                       help="write NAME.xml, the recipe's other files and render_reference.py into DIR, and the "
                            "recipe as DIR/recipe.txt")

    p = sub.add_parser("selftest", help="seeded faults that the gate must catch (exit 1 if one slips through)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")

    p = sub.add_parser("sensitivity", help="the smallest size of each kind of intersector fault that the gate "
                                           "catches, and the check that names it (the README's table)")
    p.add_argument("--kind", action="append", default=None, metavar="NAME", help="a fault kind (default: all)")
    p.add_argument("--base", action="append", default=None, metavar="NAME",
                   help="the sound intersector the faults are planted in (default: rtg-f32 and rtg-f64)")
    p.add_argument("--reports", type=Path, default=DEFAULT_REPORTS_DIR, metavar="DIR")

    p = sub.add_parser("scenes", help="list the scenes with the stages each needs")
    p.add_argument("--scenes", type=Path, default=None, metavar="DIR",
                   help="folder of <name>/scene.toml and <name>.xml (default: the shipped reference_scenes/)")
    sub.add_parser("intersectors", help="list the registered intersectors")


def cmd_reference(args) -> int:
    from harness.compare.hits import trusted_reference
    from harness.errors import MissingReference, ReferenceStoreError, StaleReference
    from harness.reference.mitsuba_env import choose_variant
    from harness.reference.render import render_tiles
    from harness.references import take_reference
    from harness.results import worst_exit_code
    from harness.run import require_exact_hit
    from harness.store import open_reference, reference_path

    writes = not args.check
    if writes and os.environ.get("CI"):
        raise InputError("harness reference: refused because CI is set: references change only on purpose, "
                         "on a developer's machine (run it there and commit the result; --check is allowed)")
    if args.update and not args.names:
        raise InputError("harness reference --update: name the scenes to update")
    scenes = xml_scenes(args)
    for scene in scenes:  # a scene that tests nothing gets no reference either
        require_exact_hit(scene)
    if args.missing:
        scenes = [s for s in scenes if not reference_path(s).is_file()]
        if not scenes:
            print("every reference is present")
            return EXIT_PASS
    if writes:
        for scene in scenes:  # before any rendering: nothing is written when a target cannot be
            _check_target(reference_path(scene))
    choice = choose_variant(args.variant)
    if choice.note:
        print(choice.note)
    with fanout_of(args) as fanout:  # --dask: every tile started on a cluster, taken in order
        tiles_of = (fanout.render_references(scenes, choice.variant) if fanout
                    else lambda k: render_tiles(scenes[k], choice.variant))
        stale = invalid = 0
        progress = Progress("references")
        for done, scene in enumerate(scenes):
            progress(done, len(scenes), scene.name)
            path = reference_path(scene)
            if args.check:
                try:  # the checks of `harness run`, with its messages
                    trusted_reference(scene, open_reference(scene)[0])
                except (MissingReference, StaleReference):
                    pass  # re-rendered below: the difference says what changed
                except ReferenceStoreError as e:
                    print(f"error: {e}", file=sys.stderr)
                    invalid += 1
                    continue

            def fix_of(provenance, name=scene.name):  # what Mitsuba rendered is refused as a stored one would be
                return (f"Mitsuba {provenance['mitsuba_version']} {choice.variant} renders the scene so: check its "
                        f"values (`harness export {name}` shows what Mitsuba is given)")

            outcome = take_reference(scene, tiles_of(done), write=writes, fix_of=fix_of)
            if outcome.unreadable:
                print(f"{scene.name}: the stored reference is unreadable ({outcome.unreadable})")
            diff, provenance = outcome.diff, outcome.provenance
            if args.check:
                if diff is None or diff.changed:
                    stale += 1
                    print(f"{scene.name}: STALE "
                          + ("(no readable reference)" if diff is None else "; ".join(diff.lines)))
                else:
                    print(f"{scene.name}: matches Mitsuba {provenance['mitsuba_version']} {choice.variant}")
                continue
            change = "new" if diff is None else ("unchanged" if not diff.changed else "; ".join(diff.lines))
            print(f"{scene.name}: wrote {path} (Mitsuba {provenance['mitsuba_version']} {choice.variant}, "
                  f"{provenance['integrator']}): {change}")
    progress(len(scenes), len(scenes), "done")
    return worst_exit_code([EXIT_INPUT] * bool(invalid) + [EXIT_STALE] * bool(stale))


def _check_target(path: Path) -> None:
    """A reference is written over a regular file or where there is none: not over a directory, a FIFO, a
    device or a dangling link (the rename would fail, or replace the link)."""
    from harness.errors import ReferenceStoreError

    if path.is_symlink() and not path.exists():
        raise ReferenceStoreError(path, "unreadable reference: a dangling symbolic link", "remove it")
    if path.exists() and not path.is_file():
        kind = "is a directory" if path.is_dir() else "not a regular file"
        raise ReferenceStoreError(path, f"unreadable reference: {kind}", "remove it")


def cmd_export(args) -> int:
    from harness.outputs import check_output_file, check_reports_dir
    from harness.reference.export import RECIPE_FILE, export_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths

    (scene,) = load_scenes(scene_paths(args.scenes or DEFAULT_SCENES_DIR, [args.name]))
    check_outputs(args, 0)
    export = export_scene(scene)
    if args.dir is None:
        xml = export.files[export.scene_file]
        if args.output is None:
            sys.stdout.write(xml)
        else:
            write_out(args.output, xml, "-o")
            print(f"{scene.name}: wrote {args.output}")
        if export.note:  # on stderr: stdout may be the XML itself
            print(f"{scene.name}: this XML alone does not render the stored reference: {export.note}; "
                  f"`harness export {scene.name} --dir DIR` writes the files and the recipe that do",
                  file=sys.stderr)
        return EXIT_PASS
    texts = {args.dir / name: text for name, text in export.files.items()}
    texts[args.dir / RECIPE_FILE] = export.recipe_line + "\n"
    check_reports_dir(args.dir, sum(len(t.encode()) for t in texts.values()), latest=(), option="--dir")
    for path in texts:  # before any write: nothing is written when one target cannot be
        check_output_file(path, "--dir")
    for path, text in texts.items():
        write_out(path, text, "--dir")
    print(f"{scene.name}: wrote {', '.join(str(p) for p in texts)}")
    if export.kind == "plain":
        print(f"{scene.name}: mi.render(mi.load_file({export.scene_file!r})) renders the stored reference")
    else:
        print(f"{scene.name}: {export.scene_file} (the whole scene) alone does not render the stored reference: "
              f"{export.note}")
    print(f"{scene.name}: recipe (in {args.dir}, Mitsuba alone): {export.recipe_line}")
    return EXIT_PASS


def cmd_selftest(args) -> int:
    from harness.outputs import report_bytes
    from harness.results import new_run_dir
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
    from harness.selftest import FAULTS, run_selftest

    names = sorted({f.scene for f in FAULTS})
    scenes = {s.name: s for s in load_scenes(scene_paths(DEFAULT_SCENES_DIR, names))}
    check_outputs(args, report_bytes([s.camera.width * s.camera.height for s in scenes.values()], len(FAULTS)),
                  latest=())
    outcomes = run_selftest(scenes, new_run_dir(args.reports) / "selftest", on_progress=Progress("selftest"))
    for outcome in outcomes:
        print(outcome.line())
    missed = [o for o in outcomes if not o.caught]
    print(f"{len(outcomes) - len(missed)} of {len(outcomes)} faults caught")
    return EXIT_FAIL if missed else EXIT_PASS


def cmd_sensitivity(args) -> int:
    from harness.entrants import resolve
    from harness.outputs import report_bytes
    from harness.results import new_run_dir
    from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
    from harness.sensitivity import KINDS, detect, table

    known = {k.name: k for k in KINDS}
    unknown = [k for k in args.kind or [] if k not in known]
    if unknown:
        raise InputError(f"--kind: unknown fault kind {unknown[0]!r} (kinds: {', '.join(known)})")
    kinds = [known[k] for k in args.kind] if args.kind else list(KINDS)
    bases = [resolve(name) for name in args.base or ["rtg-f32", "rtg-f64"]]
    names = sorted({n for k in kinds for n in k.scenes})
    scenes = {s.name: s for s in load_scenes(scene_paths(DEFAULT_SCENES_DIR, names))}
    check_outputs(args, report_bytes([s.camera.width * s.camera.height for s in scenes.values()], len(bases)),
                  latest=())
    out_dir = new_run_dir(args.reports) / "sensitivity"
    progress = Progress("fault kinds")
    detections = []
    for done, kind in enumerate(kinds):
        progress(done, len(kinds), kind.name)
        detections += [detect(kind, base, scenes, out_dir / base.name) for base in bases]
    progress(len(kinds), len(kinds), "done")
    print(table(detections))
    return EXIT_PASS


def cmd_scenes(args) -> int:
    from harness.plan import plan_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR

    scenes = xml_scenes(argparse.Namespace(scenes=args.scenes or DEFAULT_SCENES_DIR, names=[]))
    width = max(len(s.name) for s in scenes)
    for scene in scenes:
        plan = plan_scene(scene)
        integrator = plan.integrator["type"] + (f" max_depth={plan.integrator['max_depth']}"
                                                if "max_depth" in plan.integrator else "")
        print(f"{scene.name:<{width}}  {' '.join(plan.stages):<44}  Mitsuba: {integrator}")
    return EXIT_PASS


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


COMMANDS = {"reference": cmd_reference, "export": cmd_export, "selftest": cmd_selftest, "scenes": cmd_scenes,
            "intersectors": cmd_intersectors, "sensitivity": cmd_sensitivity}
