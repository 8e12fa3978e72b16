"""Stiff-case thresholds per entrant and family: data, set from a measurement.

``harness stiff --calibrate`` measures every registered formulation and
Mitsuba entrant on the default families, seed and size, and writes
``harness/stiff/thresholds.toml`` with, per (entrant, family):

* ``wrong_fraction_max = (wrong + max(2, wrong / 4)) / rays``: the measured
  share of wrong rays outside the band, with a margin of a quarter and at
  least two rays;
* ``ulp_p99_max = max(1, 2 x measured ulp p99)``: twice the measured 99th
  percentile of the ulp error (outside the band), at least one ulp.

The cases are seeded, so the same installation measures the same numbers; the
margin absorbs other seeds and sizes and small platform differences (libm,
Dr.Jit's LLVM code generation). ``harness stiff`` checks every measured cell
that has thresholds; a cell with no finite ulp error outside the band (a NaN
p99: too few rays, ``--rays 1``) is checked on its wrong share only.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from harness.errors import InputError
from harness.stiff.stability import StabilityResult

THRESHOLDS_FILE = Path(__file__).with_name("thresholds.toml")
CALIBRATE_COMMAND = "harness stiff --calibrate"


@dataclass(frozen=True)
class Violation:
    entrant: str
    family: str
    metric: str
    value: float
    limit: float

    def line(self) -> str:
        return f"{self.entrant} on {self.family}: {self.metric} {self.value:.3g} > {self.limit:.3g}"


def calibrated(result: StabilityResult) -> dict[str, dict[str, dict[str, float]]]:
    table: dict[str, dict[str, dict[str, float]]] = {}
    for (entrant, family), cell in result.cells.items():
        limits = {"wrong_fraction_max": (cell.wrong + max(2, cell.wrong / 4)) / cell.rays}
        if math.isfinite(cell.ulp_p99):
            limits["ulp_p99_max"] = max(1.0, 2 * cell.ulp_p99)
        table.setdefault(entrant, {})[family] = limits
    return table


def write_thresholds(result: StabilityResult, path: Path = THRESHOLDS_FILE) -> Path:
    lines = [
        f"# Written by `{CALIBRATE_COMMAND}` (seed {result.seed}, {result.rays_per_family} rays per family);",
        "# the margins are explained in harness/stiff/thresholds.py. Re-run that command, do not edit.",
        "",
    ]
    for entrant, families in calibrated(result).items():
        for family, limits in families.items():
            lines.append(f'["{entrant}".{family}]')
            lines.extend(f"{key} = {value!r}" for key, value in limits.items())
            lines.append("")
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def load_thresholds(path: Path = THRESHOLDS_FILE) -> dict:
    if not path.is_file():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: invalid TOML ({e}); re-create it with `{CALIBRATE_COMMAND}`") from None


def check(result: StabilityResult, thresholds: dict) -> list[Violation]:
    violations = []
    for (entrant, family), cell in result.cells.items():
        limits = thresholds.get(entrant, {}).get(family)
        if not limits:
            continue
        if cell.wrong_fraction > limits["wrong_fraction_max"]:
            violations.append(Violation(entrant, family, "wrong_fraction", cell.wrong_fraction,
                                        limits["wrong_fraction_max"]))
        # A NaN p99 is no sample: no finite t error outside the band (a few rays, all in the band or all
        # missed, as `--rays 1` gives); rays answered wrong or non-finite count in wrong_fraction above.
        if "ulp_p99_max" in limits and not math.isnan(cell.ulp_p99) and not cell.ulp_p99 <= limits["ulp_p99_max"]:
            violations.append(Violation(entrant, family, "ulp_p99", cell.ulp_p99, limits["ulp_p99_max"]))
    return violations
