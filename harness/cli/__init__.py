"""Command line: the only place that prints verdicts and chooses exit codes.

Exit codes: 0 every scene passes; 1 a scene fails its gate; 2 bad input (a
scene file, a plugin, an option, a ``--dask`` cluster that cannot do the work)
or a missing or unreadable reference; 3 a stale reference (the scene changed,
or ``reference --check`` finds that the installed Mitsuba renders it differently); 4 an internal error of the harness
(one line, with where to report it); 130 interrupted (SIGINT or SIGTERM).
No Python traceback reaches the user: ``HARNESS_TRACEBACK=1`` shows one for
an internal error.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from pathlib import Path

from harness.cli import bench, common, importer, run, scenes, stiff  # noqa: F401  (common first: its clock starts the run)
from harness.errors import HarnessError
from harness.exit_codes import EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED

MODULES = (run, stiff, scenes, importer, bench)
COMMANDS = {name: command for module in MODULES for name, command in module.COMMANDS.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="harness", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for module in MODULES:
        module.add_parsers(sub)
    return parser


REPORT_TO = "the project's issue tracker"


class Terminated(BaseException):
    """SIGTERM, raised where the process is, so that every ``finally`` and ``except`` on the way out removes
    what it had half-written, as for Ctrl-C's KeyboardInterrupt."""


def _terminate(signum, frame):
    raise Terminated()


HANDLED = (signal.SIGPIPE, signal.SIGTERM, signal.SIGINT)
"""The signals :func:`main` handles while it runs, and gives back as they were when it returns: a caller in
the same process (a test, a renderer's own tooling) keeps its own (one left with SIGPIPE's default was killed
by a later write to a closed pipe: pytest ended with 141 in CI)."""


def main(argv: list[str] | None = None) -> int:
    previous = {signum: signal.getsignal(signum) for signum in HANDLED}
    try:
        return _main(argv)
    finally:
        try:
            sys.stdout.flush()  # under SIGPIPE's default still: `harness run | head` ends quietly here
        except (OSError, ValueError):
            pass
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _main(argv: list[str] | None) -> int:
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # `harness run | head` ends quietly
    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even where the parent ignored it (`cmd &`)
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except HarnessError as e:  # every HarnessError is bad input or a reference problem
        print(f"error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except (KeyboardInterrupt, Terminated) as e:
        what = "SIGTERM" if isinstance(e, Terminated) else "SIGINT"
        print(f"harness: interrupted ({what}); nothing half-written was left", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as e:  # noqa: BLE001  (the last line of defence: a bug of the harness, in one line)
        if os.environ.get("HARNESS_TRACEBACK"):
            traceback.print_exc()
        where = traceback.extract_tb(e.__traceback__)[-1]
        print(f"internal error: {type(e).__name__}: {e} (at {Path(where.filename).name}:{where.lineno}); "
              f"please report it to {REPORT_TO} with the command `{common.command_line()}` "
              "(HARNESS_TRACEBACK=1 shows the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
