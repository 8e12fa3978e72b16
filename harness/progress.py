"""Progress of long work (reference rendering, stiff families, runs): a bar on
a terminal, plain lines every few seconds in a CI log. Used by the CLI only:
library functions take an ``on_progress(done, total, label)`` callback."""

from __future__ import annotations

import sys
import time


class Progress:
    """Callable ``(done, total, label)``; writes to ``stream`` (stderr by
    default, so that stdout keeps the verdict lines)."""

    BAR_WIDTH = 28
    LOG_INTERVAL_S = 5.0

    def __init__(self, what: str, stream=None):
        self.what = what
        self.stream = stream if stream is not None else sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = self.last_line = time.monotonic()

    def __call__(self, done: int, total: int, label: str = "") -> None:
        now = time.monotonic()
        elapsed = now - self.start
        if self.tty:
            filled = int(self.BAR_WIDTH * done / max(total, 1))
            bar = "#" * filled + "-" * (self.BAR_WIDTH - filled)
            self.stream.write(f"\r{self.what} [{bar}] {done}/{total} {label[:30]:<30} {elapsed:5.1f}s")
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()
        elif done >= total or now - self.last_line >= self.LOG_INTERVAL_S:
            self.last_line = now
            self.stream.write(f"{self.what}: {done}/{total} done ({label}), {elapsed:.0f} s\n")
            self.stream.flush()
