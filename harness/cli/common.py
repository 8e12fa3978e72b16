"""What the commands share: where reports go, the scene-folder options, the command line, writing a file the
user named."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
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


def scenes_option(parser: argparse.ArgumentParser) -> None:
    from harness.scene_folder import DEFAULT_SCENES_DIR

    parser.add_argument("names", nargs="*", metavar="NAME", help="scene names (default: all)")
    parser.add_argument("--scenes", type=Path, default=DEFAULT_SCENES_DIR, metavar="DIR",
                        help="folder of <name>/scene.toml (default: the shipped reference_scenes/)")


def command_line() -> str:
    return "harness " + " ".join(shlex.quote(a) for a in (sys.argv[1:] or ["run"]))


def write_out(path: Path, text: str) -> None:
    """Write a file the user named, whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)
