"""A user's project configuration: ``[tool.sphere-harness]`` in the ``pyproject.toml`` of the project under
test, read by ``harness run`` (``--config``, default ``./pyproject.toml``) and by the ``harness_gate`` pytest
fixture (the pytest root's). It declares what that project owns about its own intersector::

    [tool.sphere-harness]
    baseline = "tests/harness-baseline.json"   # recorded by `harness baseline save`; compared on every run
    baseline_margin = 0.25                      # a gated metric more than 25 % worse than recorded regresses

    [[tool.sphere-harness.expect]]              # an expected failure, with its reason
    scene = "huge_ground_sphere"                # or: stiff = "float32_limits" (a stiff family)
    verdict = "fail"
    reason = "float32 ground plane: 3 % off in t; tracked in our issue 12"
    intersector = "my_tracer:intersect"         # optional: default every plugin intersector of the run

An expectation makes a failing scene (or stiff family) ``xfail`` with its reason, and a passing one ``xpass``,
which fails the run: the expectation is out of date. For a registered intersector the scene's own ``[expect]``
applies unless an expectation names it.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from harness.errors import ConfigError
from harness.toml_reader import TableReader

TABLE = "tool.sphere-harness"
DEFAULT_MARGIN = 0.25
"""A gated metric worse than its recorded value by more than this share regresses: well above the noise of a
deterministic intersector (none) and of the Monte Carlo metrics at the shipped spp (a few percent)."""


@dataclass(frozen=True)
class Expectation:
    verdict: str
    reason: str
    scene: str | None = None
    stiff: str | None = None
    intersector: str | None = None
    source: str = ""
    """Where it was declared: ``pyproject.toml: tool.sphere-harness.expect[0]``."""

    def applies(self, intersector) -> bool:
        if self.intersector is not None:
            return self.intersector == intersector.name
        return getattr(intersector, "kind", "plugin") == "plugin"

    def record(self) -> dict:
        return {"verdict": self.verdict, "reason": self.reason, "source": self.source}


@dataclass(frozen=True)
class ProjectConfig:
    path: Path | None = None
    expectations: tuple[Expectation, ...] = ()
    baseline: Path | None = None
    """Relative to the configuration file's folder."""
    margin: float = DEFAULT_MARGIN
    scene_names: frozenset = field(default_factory=frozenset)

    def scene_expectation(self, intersector, scene: str) -> Expectation | None:
        return next((e for e in self.expectations if e.scene == scene and e.applies(intersector)), None)

    def stiff_expectation(self, intersector, family: str) -> Expectation | None:
        return next((e for e in self.expectations if e.stiff == family and e.applies(intersector)), None)


def load_project(path: Path | None = None, *, required: bool = False) -> ProjectConfig:
    """The ``[tool.sphere-harness]`` table of ``path`` (default ``./pyproject.toml``); an empty configuration
    when the file or the table is absent (``required``: the file must exist). Errors name the file and key."""
    explicit = path is not None
    path = Path(path) if explicit else Path("pyproject.toml")
    if not path.is_file():
        if required or explicit:
            raise ConfigError(path, "(file)", "no such file")
        return ProjectConfig()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as e:
        raise ConfigError(path, "(syntax)", f"cannot read: {e}") from None
    table = data.get("tool", {}).get("sphere-harness")
    if table is None:
        return ProjectConfig(path)
    r = TableReader(path, table, TABLE, ConfigError)
    r.check_keys(set(), {"baseline", "baseline_margin", "expect"})
    baseline = r.string("baseline") if "baseline" in table else None
    margin = r.number("baseline_margin", DEFAULT_MARGIN)
    if margin < 0:
        raise r.fail("baseline_margin", f"must be >= 0, got {margin}")
    entries = r.raw("expect", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise r.fail("expect", "must be an array of tables ([[tool.sphere-harness.expect]])")
    expectations = [read_expectation(path, entry, f"{TABLE}.expect[{k}]") for k, entry in enumerate(entries)]
    return ProjectConfig(path, tuple(expectations), (path.parent / baseline) if baseline else None, margin)


def read_expectation(path, entry, prefix: str, intersector: str | None = None) -> Expectation:
    """One ``[[tool.sphere-harness.expect]]`` table (or a ``harness_gate(expect=...)`` dict, ``path`` then
    naming the call), checked: a :class:`ConfigError` naming ``path`` and the key. ``intersector``: whose it
    is where the table may not say (the gate's)."""
    from harness.stiff.families import FAMILIES

    e = TableReader(path, entry, prefix, ConfigError)
    e.check_keys({"verdict", "reason"}, {"scene", "stiff"} | (set() if intersector else {"intersector"}))
    verdict = e.string("verdict")
    if verdict not in ("pass", "fail"):
        raise e.fail("verdict", f"must be 'pass' or 'fail', got {verdict!r}")
    reason = e.string("reason")
    if not reason.strip():
        raise e.fail("reason", "must say why")
    scene = e.string("scene") if "scene" in entry else None
    stiff = e.string("stiff") if "stiff" in entry else None
    if (scene is None) == (stiff is None):
        raise e.fail("scene", "give one of scene or stiff")
    if stiff is not None and stiff not in FAMILIES:
        raise e.fail("stiff", f"unknown family {stiff!r} (families: {', '.join(FAMILIES)})")
    if intersector is None and "intersector" in entry:
        intersector = e.string("intersector")
    return Expectation(verdict, reason, scene, stiff, intersector, f"{path}: {prefix}" if prefix else str(path))
