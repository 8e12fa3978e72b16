"""Typed, strict access to TOML tables: every error names the file and the key (``sphere[1].radius``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from harness.errors import SceneError
from harness.scene import RGB, Vec3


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
        if not math.isfinite(value):
            raise self.fail(name, f"must be finite, got {value}")
        return float(value)

    def integer(self, name: str) -> int:
        value = self.table.get(name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {type_name(value)}")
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
        if not all(math.isfinite(v) for v in value):
            raise self.fail(name, f"must be finite, got {value}")
        return (float(value[0]), float(value[1]), float(value[2]))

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


def _describe(value: Any) -> str:
    return f"a list of {len(value)}" if isinstance(value, list) else type_name(value)


