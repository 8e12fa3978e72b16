"""What the commands share: where reports go, the scene-folder options, the command line, writing a file the
user named."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

STARTED = time.perf_counter()
"""Set when the CLI loads, before the deferred heavy imports (numpy and the harness modules that ``harness
run`` needs): the start of its "import" stage."""

SWEEP_LATEST = "sweep-latest"
STIFF_LATEST = "stiff-latest"
"""The pointers in the reports folder: ``latest`` is the newest run with an index page (``harness run`` and
``harness merge`` move it); ``harness sweep`` and ``harness stiff`` write pages of their own (``sweep.html``,
``stability.html``) and move only their own pointer, so ``latest`` always opens an index."""
DEFAULT_REPORTS_DIR = Path("reports")


def scenes_option(parser: argparse.ArgumentParser, xml: bool = False) -> None:
    """The scene names and ``--scenes``; with ``xml``, Mitsuba XML files too (:func:`xml_scenes`)."""
    from harness.scene_folder import DEFAULT_SCENES_DIR

    parser.add_argument("names", nargs="*", metavar="NAME" + ("|SCENE.xml" if xml else ""),
                        help="scene names (default: all)" + ("; a Mitsuba 3 XML file, imported on the fly" if xml
                                                              else ""))
    parser.add_argument("--scenes", type=Path, default=DEFAULT_SCENES_DIR, metavar="DIR",
                        help="folder of <name>/scene.toml" + (" and <name>.xml" if xml else "")
                        + " (default: the shipped reference_scenes/)")


def xml_scenes(args) -> list:
    """The scenes a command that reads Mitsuba XML names: its ``names`` in ``--scenes`` (folders and
    ``*.xml`` files) and the XML files it names by path, each imported by Mitsuba's parser
    (:func:`harness.reference.xml_import.load_xml_scene`), all validated before anything runs."""
    from harness.scene_folder import is_xml, load_scenes, scene_paths

    paths = scene_paths(args.scenes, args.names, xml=True)
    if not any(is_xml(p) for p in paths):
        return load_scenes(paths)
    from harness.reference.xml_import import load_xml_scene

    return load_scenes(paths, load_xml_scene)


def intersector_options(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--intersector`` (repeatable), ``--precision`` and the sandbox's limits for plugins."""
    from harness.sandbox import DEFAULT_LIMITS

    parser.add_argument("--intersector", action="append", default=None, metavar="NAME|MODULE:FUNCTION",
                        help=help_text)
    parser.add_argument("--precision", choices=("f32", "f64"), default=None,
                        help="judge plugin intersectors as float32 or float64 (default: their PRECISION "
                             "attribute, else the dtype of the t they return)")
    parser.add_argument("--plugin-timeout", type=float, default=DEFAULT_LIMITS.call_seconds, metavar="SECONDS",
                        help="a plugin call that takes longer is killed, exit 2 "
                             f"(default: {DEFAULT_LIMITS.call_seconds:g})")
    parser.add_argument("--plugin-memory", type=int, default=DEFAULT_LIMITS.memory_mib, metavar="MIB",
                        help="address space a plugin's process may add; beyond it its allocations fail "
                             f"(default: {DEFAULT_LIMITS.memory_mib})")


def resolve_intersectors(args, specs) -> list:
    """The entrants ``specs`` names, plugins started in their sandboxes with the command line's limits."""
    from harness.entrants import resolve
    from harness.errors import InputError
    from harness.sandbox import Limits

    if not args.plugin_timeout > 0:
        raise InputError(f"--plugin-timeout: must be > 0 seconds, got {args.plugin_timeout:g}")
    if args.plugin_memory < 64:
        raise InputError(f"--plugin-memory: must be at least 64 MiB (numpy alone needs about 30), "
                         f"got {args.plugin_memory}")
    limits = Limits(call_seconds=args.plugin_timeout, memory_mib=args.plugin_memory)
    return [resolve(spec, args.precision, limits) for spec in specs]


def dask_option(parser: argparse.ArgumentParser, work: str) -> None:
    """``--dask ADDRESS``: fan ``work`` out over a Dask cluster (:mod:`harness.fanout`)."""
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help=f"run {work} on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:8786); "
                             "the results are a local run's, every file is written here")


def fanout_of(args):
    """A context holding the :class:`harness.fanout.Fanout` of ``--dask``, or None without it (then Dask is
    never imported)."""
    import contextlib

    if not getattr(args, "dask", None):
        return contextlib.nullcontext(None)
    from harness.fanout import connect
    from harness.sandbox import DEFAULT_LIMITS, Limits

    limits = (Limits(call_seconds=args.plugin_timeout, memory_mib=args.plugin_memory)
              if hasattr(args, "plugin_timeout") else DEFAULT_LIMITS)
    return connect(args.dask, limits)


def command_line() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in (sys.argv[1:] or ["run"]))


def write_out(path: Path, text: str, option: str) -> None:
    """Write a file the user named as ``option``, whole or not at all (:func:`harness.outputs.write_text`)."""
    from harness.outputs import write_text

    write_text(path, text, option)


def check_outputs(args, needed_bytes: int, latest: tuple[str, ...] = ("latest",)) -> None:
    """Before any work: ``args.reports`` (where a command has it) can hold a report of ``needed_bytes``
    (:func:`harness.outputs.report_bytes`) and every file option (``--json``, ``--junit``, ``-o``) names a
    file that can be written. Writes nothing."""
    from harness.outputs import check_output_file, check_reports_dir

    if getattr(args, "reports", None) is not None:
        check_reports_dir(args.reports, needed_bytes, latest)
    for option, attr in (("--json", "json"), ("--junit", "junit"), ("-o", "output")):
        if getattr(args, attr, None) is not None:
            check_output_file(getattr(args, attr), option)


def shown_path(path: Path | str) -> str:
    """``path`` as a log shows it: relative to the working directory where it lies inside it."""
    from harness.report.ci import shown_path as relative

    return relative(path)


def mitsuba_text() -> str:
    """``Mitsuba 3.9.1 llvm_ad_rgb, Dr.Jit 1.5.0``: the installed versions (read from the packages' metadata,
    without importing them) and the variant this machine runs (:func:`harness.reference.mitsuba_env.choose_variant`)."""
    from importlib import metadata

    from harness.reference.mitsuba_env import choose_variant

    def version(distribution: str) -> str:
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            return "(not installed)"

    return f"Mitsuba {version('mitsuba')} {choose_variant().variant}, Dr.Jit {version('drjit')}"


def report_to_ci(markdown: str, annotations: list[str]) -> None:
    """On GitHub Actions: append ``markdown`` to the job summary, the file ``GITHUB_STEP_SUMMARY`` names (a
    warning on stderr where it cannot be written), and where ``GITHUB_ACTIONS`` is ``true`` print the
    ``annotations`` (workflow commands: :mod:`harness.report.ci`)."""
    import os

    from harness.errors import OutputError
    from harness.report import ci

    summary_file = os.environ.get("GITHUB_STEP_SUMMARY")
    if summary_file:
        try:
            ci.append_step_summary(summary_file, markdown)
        except OutputError as e:  # the summary is an extra: the gate's verdict and exit code stand
            print(f"warning: {e}", file=sys.stderr)
    if os.environ.get("GITHUB_ACTIONS") == "true":
        for line in annotations:
            print(line)
