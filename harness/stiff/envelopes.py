"""Envelopes: the part of each stiff family's sweep an entrant holds, and the part every entrant of its
precision class must hold.

An entrant *holds* a sweep value when it answers every ray of it right: no error outside the ambiguity band and
the silhouette limit (and no exception). Its *envelope* on a family is the set of values it holds, summarized as
"far: holds 1e1 to 1e4; errs at 1e5 (1 ray), 1e7 (39)", with its relative ``t`` error there. The *required*
envelopes are data, per precision class and family, with the reason each was chosen
(``harness/stiff/envelopes.toml``: so that sound published code passes). An entrant outside its class's
required envelope fails the stiff stage; the invalid-input family gates only an entrant that claims to handle
such input (:attr:`harness.entrants.Intersector.handles_invalid`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from harness.errors import InputError
from harness.gate import PRECISIONS
from harness.stiff.families import FAMILIES
from harness.stiff.stability import Cell, StabilityResult

ENVELOPES_FILE = Path(__file__).with_name("envelopes.toml")
INVALID_FAMILIES = ("invalid",)
"""Families about invalid input: gated only for an entrant that claims to handle it."""


@dataclass(frozen=True)
class Required:
    family: str
    precision: str
    values: tuple[float, ...]
    reason: str


@dataclass(frozen=True)
class EnvelopeViolation:
    entrant: str
    family: str
    missing: tuple[float, ...]
    """Required sweep values the entrant does not hold."""
    wrong: tuple[int, ...]
    """Its wrong rays at each of them."""
    reason: str

    def line(self) -> str:
        where = ", ".join(f"{_num(v)} ({w} {'ray' if w == 1 else 'rays'})" for v, w in zip(self.missing, self.wrong))
        return f"{self.entrant} on {self.family}: outside the required envelope, errs at {where}"

    def record(self) -> dict:
        return {"entrant": self.entrant, "family": self.family, "missing": list(self.missing),
                "wrong": list(self.wrong), "reason": self.reason, "line": self.line()}


def _num(value: float) -> str:
    return f"{value:g}"


def load_required(path: Path = ENVELOPES_FILE) -> dict[tuple[str, str], Required]:
    """(precision, family) -> :class:`Required`, every family of every precision class."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise InputError(f"{path}: cannot read the required envelopes ({e})") from None
    out = {}
    for precision in PRECISIONS:
        table = data.get(precision, {})
        for family, spec in FAMILIES.items():
            entry = table.get(family)
            if not isinstance(entry, dict) or "hold" not in entry or not entry.get("reason"):
                raise InputError(f"{path}: {precision}.{family}: needs hold = \"all\" or a list, and a reason")
            hold = spec.sweep if entry["hold"] == "all" else tuple(float(v) for v in entry["hold"])
            unknown = [v for v in hold if v not in spec.sweep]
            if unknown:
                raise InputError(f"{path}: {precision}.{family}.hold: {unknown} not in the sweep {spec.sweep}")
            out[(precision, family)] = Required(family, precision, tuple(hold), entry["reason"])
    return out


def held(cell: Cell) -> list[bool]:
    """Per sweep value of ``cell``: whether every ray was answered right."""
    return [w == 0 for w in cell.sweep.wrong]


def summary(cell: Cell) -> str:
    """One line: the values held, as a range where they run on, and where it errs."""
    values, ok = cell.sweep.parameter, held(cell)
    if all(ok):
        return f"holds it all ({_num(values[0])} to {_num(values[-1])})"
    kept = [_num(v) for v, k in zip(values, ok) if k]
    errs = ", ".join(f"{_num(v)} ({w})" for v, w, k in zip(values, cell.sweep.wrong, ok) if not k)
    first_bad = ok.index(False)
    if kept and all(ok[:first_bad]) and not any(ok[first_bad:]):
        span = kept[0] if len(kept) == 1 else f"{kept[0]} to {kept[-1]}"
        return f"holds {span}; errs from {_num(values[first_bad])}: {errs}"
    return f"holds {', '.join(kept) or 'nothing'}; errs at {errs}"


UNANSWERED_PRECISION = "f32"
"""The class whose envelope holds an entrant that raised on every case of a family, so that no answer told its
precision: every family's float32 envelope is a non-empty set of values, and an exception errs at each of
them, so such an entrant is outside it (without a class it would be judged by no envelope at all)."""


def judged_precision(cell: Cell) -> str:
    """The precision class whose envelope ``cell`` is held to."""
    return cell.precision or UNANSWERED_PRECISION


def gated(entrant, family: str) -> bool:
    return family not in INVALID_FAMILIES or bool(getattr(entrant, "handles_invalid", False))


def check_envelopes(result: StabilityResult, entrants, required=None, calibrated=()) -> list[EnvelopeViolation]:
    """Every measured cell of a gated family against its precision class's required envelope, but those of
    ``calibrated`` entrants: a registered entrant with calibrated thresholds (harness/stiff/thresholds.toml) is
    gated by them, its own measured behaviour (the textbook forms lie outside the envelopes by design)."""
    required = load_required() if required is None else required
    by_name = {e.name: e for e in entrants}
    out = []
    for (name, family), cell in result.cells.items():
        if name in calibrated or not gated(by_name.get(name), family):
            continue
        need = required[(judged_precision(cell), family)]
        wrong = dict(zip(cell.sweep.parameter, cell.sweep.wrong))
        missing = tuple(v for v in need.values if wrong.get(v, 0) > 0)
        if missing:
            out.append(EnvelopeViolation(name, family, missing, tuple(wrong[v] for v in missing), need.reason))
    return out


def envelope_records(result: StabilityResult, entrants, required=None) -> dict[str, dict[str, dict]]:
    """entrant -> family -> its envelope: values held, required, the summary line, the relative t error."""
    required = load_required() if required is None else required
    by_name = {e.name: e for e in entrants}
    out: dict[str, dict[str, dict]] = {}
    for (name, family), cell in result.cells.items():
        need = required.get((judged_precision(cell), family))
        ok = held(cell)
        there = [m for m, k in zip(cell.sweep.rel_err_max, ok) if k and math.isfinite(m)]
        out.setdefault(name, {})[family] = {
            "held": [v for v, k in zip(cell.sweep.parameter, ok) if k],
            "required": list(need.values) if need else [],
            "reason": need.reason if need else "",
            "gated": gated(by_name.get(name), family),
            "summary": summary(cell),
            "rel_err_max_held": max(there) if there else None,
        }
    return out
