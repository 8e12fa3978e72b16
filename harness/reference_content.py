"""What a stored reference may hold: the channels of each layer group, and the checks that refuse a corrupt
or edited reference (:func:`check_content`, :class:`ContentCheck` over tiles of rows) with one line naming
the file and the layer or header key. :mod:`harness.store` applies them when it opens a reference, and
:mod:`harness.references` to what Mitsuba rendered before it is stored."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np

from harness.errors import ReferenceStoreError
from harness.estimators import ladder
from harness.plan import plan_scene
from harness.scene import Scene

XYZ = ("X", "Y", "Z")
LAYERS = {"hits": ("hit.t", "hit.index") + tuple(f"hit.{v}.{a}" for v in "NP" for a in XYZ),
          "rgb": ("R", "G", "B"), "variance": ("var.R", "var.G", "var.B")}
"""The channels of each layer group that ``harness.layers`` names (:attr:`harness.plan.Plan.reference_layers`)."""
CHECKED = LAYERS["hits"] + LAYERS["rgb"] + LAYERS["variance"]
"""The channels :class:`ContentCheck` reads."""


def require_layers(path: Path, channels, groups, why: str, fix: str) -> None:
    """Refuse ``path`` unless ``channels`` holds every channel of the layer ``groups`` (``why``: who needs them)."""
    missing = [name for group in groups for name in LAYERS[group] if name not in channels]
    if missing:
        raise ReferenceStoreError(path, f"missing layers {', '.join(missing)} ({why})", fix)


def integer_key(path: Path, provenance: dict, key: str, minimum: int, fix: str, default: str | None = None) -> int:
    """Header key ``harness.<key>`` of ``path`` as an integer >= ``minimum``."""
    text = provenance.get(key, default)
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise ReferenceStoreError(path, f"header harness.{key}: not an integer ({text!r})", fix) from None
    if value < minimum:
        raise ReferenceStoreError(path, f"header harness.{key}: must be >= {minimum}, got {value}", fix)
    return value


def check_content(path: Path, channels: dict[str, np.ndarray], provenance: dict[str, str], scene: Scene,
                  fix: str) -> None:
    """Refuse, with :class:`ReferenceStoreError` naming ``path`` and the layer or header key, a reference of
    ``scene`` that lacks a layer the scene's stages need, holds a NaN or infinite radiance or variance (or a
    negative variance), a sphere index that is not an integer in ``[-1, M - 1]``, a hit whose ``t`` is not
    finite and > 0, a miss whose ``t`` is not inf, a non-finite hit point or normal, or Monte Carlo metadata
    (``harness.spp``, ``harness.convergence``) other than the scene's. These are what :mod:`harness.store`
    and Mitsuba write; anything else is a corrupt or edited file that would otherwise be judged."""
    content = ContentCheck(path, scene, fix)
    content.require(channels)
    content.add(channels, 0)
    content.finish(provenance)



class ContentCheck:
    """:func:`check_content` over tiles of image rows: each check's count and first bad pixel (row-major) are
    tallied over the tiles, and :meth:`finish` refuses the file on the first failing check in the order of
    :func:`check_content`, with the whole file's count and first pixel. Tiles may be checked apart, each in a
    :meth:`part`, and joined in their order (:meth:`join`): the tally is the same."""

    def __init__(self, path: Path, scene: Scene, fix: str):
        self.path, self.fix, self.spheres = path, fix, len(scene.spheres)
        self.plan = plan_scene(scene)
        self.scene = scene
        self.found: dict[str, list] = {}

    def require(self, names) -> None:
        plan = self.plan
        groups = ["hits"] + (["rgb"] if plan.has("shading") else []) + (["variance"] if plan.has("monte_carlo")
                                                                         else [])
        require_layers(self.path, set(names), groups, f"the scene's stages: {' '.join(plan.stages)}", self.fix)

    def _note(self, key: str, bad: np.ndarray, values: np.ndarray, first_row: int) -> None:
        entry = self.found.setdefault(key, [0, None, None])
        count = int(np.count_nonzero(bad))
        entry[0] += count
        if count and entry[1] is None:
            k = int(np.flatnonzero(bad)[0])
            row, col = divmod(k, bad.shape[1])
            entry[1], entry[2] = f"row {row + first_row}, col {col}", values.reshape(-1)[k]

    def add(self, channels: dict[str, np.ndarray], first_row: int) -> None:
        """The planes of the image rows from ``first_row`` on."""
        index = np.asarray(channels["hit.index"], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            bad = ~np.isfinite(index) | (index != np.round(index)) | (index < -1) | (index > self.spheres - 1)
        self._note("hit.index", bad, index, first_row)
        hit = index >= 0
        t = np.asarray(channels["hit.t"], dtype=np.float64)
        with np.errstate(invalid="ignore"):
            self._note("hit.t hits", hit & ~(np.isfinite(t) & (t > 0)), t, first_row)
        self._note("hit.t misses", ~hit & (t != np.inf), t, first_row)
        for name in LAYERS["hits"][2:] + LAYERS["rgb"] + LAYERS["variance"]:
            if name not in channels:
                continue
            values = np.asarray(channels[name], dtype=np.float64)
            with np.errstate(invalid="ignore"):
                bad = ~np.isfinite(values) | ((values < 0) if name.startswith("var.") else False)
            self._note(name, bad, values, first_row)

    def part(self) -> ContentCheck:
        """An empty tally of the same file, for rows checked apart (:meth:`join`)."""
        part = copy.copy(self)
        part.found = {}
        return part

    def join(self, part: ContentCheck) -> None:
        """Add the tally of ``part``, whose rows follow those added so far."""
        for key, (count, where, value) in part.found.items():
            entry = self.found.setdefault(key, [0, None, None])
            entry[0] += count
            if count and entry[1] is None:
                entry[1], entry[2] = where, value

    @property
    def clean(self) -> bool:
        """No value added so far fails a check."""
        return not any(count for count, _, _ in self.found.values())

    def finish(self, provenance: dict[str, str]) -> None:
        """Refuse the file on the first failing check (the order of :meth:`add`), then its Monte Carlo
        metadata."""
        self.refuse_values()
        self.check_header(provenance)

    def check_header(self, provenance: dict[str, str]) -> None:
        """Refuse the file on its Monte Carlo metadata (``harness.spp``, ``seed``, ``convergence``)."""
        _check_monte_carlo(self.path, provenance, self.scene, self.plan.has("monte_carlo"), self.fix)

    def refuse_values(self) -> None:
        """Refuse the file on the first failing check of the values added (the order of :meth:`add`)."""
        for key, (count, where, value) in self.found.items():
            if not count:
                continue
            if key == "hit.index":
                message = (f"hit.index: {count} pixels hold a value that is not a sphere index (first {value:g} "
                           f"at {where}): an integer in -1..{self.spheres - 1} (-1 a miss; the scene has "
                           f"{self.spheres} spheres)")
            elif key == "hit.t hits":
                message = f"hit.t: {count} hits have a t that is not finite and > 0 (first {value:g} at {where})"
            elif key == "hit.t misses":
                message = f"hit.t: {count} misses have a t other than inf (first {value:g} at {where})"
            else:
                what = "NaN, infinite or negative" if key.startswith("var.") else "NaN or infinite"
                message = f"{key}: {count} pixels are {what} (first {value:g} at {where})"
            raise ReferenceStoreError(self.path, message, self.fix)


def _check_monte_carlo(path: Path, provenance: dict[str, str], scene: Scene, sampled: bool, fix: str) -> None:
    spp = integer_key(path, provenance, "spp", 1, fix)
    integer_key(path, provenance, "seed", 0, fix)
    if sampled and spp != scene.render.reference_spp:
        raise ReferenceStoreError(path, f"header harness.spp: {spp} differs from the scene's reference_spp = "
                                        f"{scene.render.reference_spp}", fix)
    text = provenance.get("convergence", "{}" if not sampled else None)
    if text is None:
        raise ReferenceStoreError(path, "header harness.convergence: missing (Mitsuba's convergence study of a "
                                        "Monte Carlo scene)", fix)
    try:
        study = json.loads(text)
        valid = isinstance(study, dict) and all(
            k.isdigit() and int(k) >= 1 and isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(v) and v >= 0 for k, v in study.items())
    except (ValueError, RecursionError):
        valid = False
    if not valid:
        raise ReferenceStoreError(path, f"header harness.convergence: not a JSON object of spp -> finite error "
                                        f">= 0 ({text[:60]!r})", fix)
    expected = sorted(ladder(scene.render.spp)) if sampled else []
    if sorted(int(k) for k in study) != expected:
        raise ReferenceStoreError(path, f"header harness.convergence: spp {sorted(int(k) for k in study)} differ "
                                        f"from the scene's ladder {expected}", fix)
