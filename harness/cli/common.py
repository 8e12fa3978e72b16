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
DEFAULT_REPORTS_DIR = Path("reports")


def scenes_option(parser: argparse.ArgumentParser) -> None:
    from harness.scene_folder import DEFAULT_SCENES_DIR

    parser.add_argument("names", nargs="*", metavar="NAME", help="scene names (default: all)")
    parser.add_argument("--scenes", type=Path, default=DEFAULT_SCENES_DIR, metavar="DIR",
                        help="folder of <name>/scene.toml (default: the shipped reference_scenes/)")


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
