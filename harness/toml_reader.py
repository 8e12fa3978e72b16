"""Typed, strict access to TOML tables: every error names the file and the key (``sphere[1].radius``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from harness.errors import SceneError
from harness.scene import RGB, Vec3

INTEGER_LIMIT = 2**63
"""Integers (pixel counts, depths, sample counts) must be below this in magnitude: TOML integers have no
bound, Mitsuba and numpy take 64-bit ones, and Python cannot print one past 4300 digits in a message."""


class TableReader:
    """Typed access to one TOML table; every error (``error``: a :class:`~harness.errors.SceneError` for a
    scene file, a :class:`~harness.errors.ConfigError` for a project's configuration) names file and key."""

    def __init__(self, path: Path, table: Any, prefix: str, error: type = SceneError):
        self.path, self.prefix, self.error = path, prefix, error
        if not isinstance(table, dict):
            raise error(path, prefix, f"must be a table, got {type_name(table)}")
        self.table = table

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, reason: str) -> SceneError:
        return self.error(self.path, self.key(name), reason)

    def check_keys(self, required: set[str], optional: set[str] = frozenset()) -> None:
        for name in sorted(required - self.table.keys()):
            raise self.fail(name, "missing required key")
        for name in sorted(self.table.keys() - required - optional):
            allowed = ", ".join(sorted(required | optional))
            raise self.fail(name, f"unknown key (allowed: {allowed})")

    def raw(self, name: str, default: Any = None) -> Any:
        return self.table.get(name, default)

    def number(self, name: str, default: float | None = None) -> float:
        value = self.table.get(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(name, f"must be a number, got {type_name(value)}")
        return self._finite(name, value)

    def integer(self, name: str) -> int:
        value = self.table.get(name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {type_name(value)}")
        if abs(value) >= INTEGER_LIMIT:
            raise self.fail(name, f"an integer of about {_digits(value)} digits is out of range (|value| < 2^63)")
        return value

    def string(self, name: str, default: str | None = None) -> str:
        value = self.table.get(name, default)
        if not isinstance(value, str):
            raise self.fail(name, f"must be a string, got {type_name(value)}")
        return value

    def vec3(self, name: str) -> Vec3:
        value = self.table.get(name)
        if (not isinstance(value, list) or len(value) != 3
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise self.fail(name, f"must be a list of 3 numbers, got {_describe(value)}")
        x, y, z = (self._finite(name, v) for v in value)
        return (x, y, z)

    def _finite(self, name: str, value: float) -> float:
        """``value`` as a finite float; TOML integers have no bound, and one past float's range (about
        1.8e308) cannot become a float at all."""
        try:
            number = float(value)
        except OverflowError:
            raise self.fail(name, f"must be finite: an integer of about {_digits(value)} digits is too large "
                                  "for a float") from None
        if not math.isfinite(number):
            raise self.fail(name, f"must be finite, got {value}")
        return number

    def rgb(self, name: str) -> RGB:
        """A colour: one number (grey) or three."""
        if isinstance(self.table.get(name), list):
            value = self.vec3(name)
        else:
            v = self.number(name)
            value = (v, v, v)
        if min(value) < 0:
            raise self.fail(name, f"must be >= 0, got {list(value)}")
        return value


def type_name(value: Any) -> str:
    return {bool: "a boolean", str: "a string", list: "a list", dict: "a table",
            int: "an integer", float: "a number", type(None): "nothing"}.get(type(value), type(value).__name__)


def _digits(value: int) -> int:
    """About how many decimal digits ``value`` has, from its bit length (``str`` refuses past 4300 digits)."""
    return int(abs(value).bit_length() * math.log10(2)) + 1


def _describe(value: Any) -> str:
    return f"a list of {len(value)}" if isinstance(value, list) else type_name(value)


