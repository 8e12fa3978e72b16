"""`harness selftest`: every seeded fault is caught and names its stage."""

from __future__ import annotations

from harness.cli import main
from harness.selftest import FAULTS


def test_selftest_catches_every_fault(tmp_path, capsys):
    code = main(["selftest", "--reports", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"{len(FAULTS)} of {len(FAULTS)} faults caught" in out
    assert len(FAULTS) >= 12
    assert {f.stage for f in FAULTS} >= {"hits", "shading", "secondary", "monte_carlo"}
