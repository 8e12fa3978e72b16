"""Progress output: a bar on a terminal, periodic plain lines elsewhere."""

from __future__ import annotations

import io

from harness.progress import Progress


class FakeTerminal(io.StringIO):
    def isatty(self):
        return True


def test_terminal_gets_a_bar():
    out = FakeTerminal()
    progress = Progress("scenes", out)
    for k in range(4):
        progress(k, 3, f"scene{k}")
    text = out.getvalue()
    assert text.count("\r") == 4 and "[" in text and "3/3" in text and text.endswith("\n")


def test_log_gets_plain_lines_not_every_step(monkeypatch):
    out = io.StringIO()
    progress = Progress("references", out)
    for k in range(100):
        progress(k, 100, "x")
    progress(100, 100, "done")
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith("references: 100/100 done") and len(lines) < 5 and "\r" not in out.getvalue()
