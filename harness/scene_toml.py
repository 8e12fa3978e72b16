"""A scene's tables (``scene.toml``'s schema, :mod:`harness.scene_file`) -> TOML text, for scenes that the
harness writes itself (``harness import``). Floats are written with ``repr``, so that reading the text back
gives the very same numbers; tables come in the order the README documents them."""

from __future__ import annotations

import json
import re

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key(name: str) -> str:
    """A TOML key: bare where it can be, else quoted (a material named ``glass.1`` would otherwise be a
    dotted key)."""
    return name if _BARE_KEY.fullmatch(name) else json.dumps(name)


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # finite: the scene was validated; repr reads back to the same float
    if isinstance(value, str):
        return json.dumps(value)  # JSON's escapes (ASCII, \uXXXX) are TOML basic-string escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _table(lines: list[str], header: str, table: dict) -> None:
    lines += ["", header] + [f"{_key(k)} = {_value(v)}" for k, v in table.items()]


def scene_toml(data: dict, comments: list[str] = ()) -> str:
    """``data`` (``description``, ``camera``, ``render``, ``sphere``, ``material``, ``light``) as the text
    of a ``scene.toml``, after the ``comments`` lines."""
    lines = [f"# {c}" for c in comments]
    lines.append(f"description = {_value(data['description'])}")
    _table(lines, "[camera]", data["camera"])
    if data.get("render"):
        _table(lines, "[render]", data["render"])
    for sphere in data["sphere"]:
        _table(lines, "[[sphere]]", sphere)
    for name, material in data["material"].items():
        _table(lines, f"[material.{_key(name)}]", material)
    for light in data.get("light", []):
        _table(lines, "[[light]]", light)
    return "\n".join(lines) + "\n"
