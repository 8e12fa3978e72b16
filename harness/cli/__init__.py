"""Command line: the only place that prints verdicts and chooses exit codes.

Exit codes: 0 every scene passes; 1 a scene fails its gate; 2 bad input (a
scene file, a plugin, an option) or a missing or unreadable reference; 3 a
stale reference (the scene changed, or ``reference --check`` finds that the
installed Mitsuba renders it differently).
"""

from __future__ import annotations

import argparse
import signal
import sys

from harness.cli import bench, common, run, scenes, stiff  # noqa: F401  (common first: its clock starts the run)
from harness.errors import HarnessError
from harness.results import EXIT_INPUT

MODULES = (run, stiff, scenes, bench)
COMMANDS = {name: command for module in MODULES for name, command in module.COMMANDS.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for module in MODULES:
        module.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `harness run | head` ends quietly
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except HarnessError as e:  # every HarnessError is bad input or a reference problem
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":
    sys.exit(main())
