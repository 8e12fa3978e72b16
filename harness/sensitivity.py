"""Fault sensitivity: for each kind of realistic intersector fault, the smallest size the gate catches and the
check that names it, measured (``harness sensitivity``; the README's table is its output).

Each fault is a plugin built on a sound intersector (the RTG form, float32 or float64) with one defect of a
graded size, planted deterministically (which rays it hits depends on the ray's position in the call, not on
chance). For each size on the fault's ladder, from the mildest up, the faulty plugin runs through the scenes
and stiff families where that fault matters, exactly as ``harness run`` would judge it; the first size at
which a scene or family fails is the fault's detection threshold, with the first failing check. The ladder is
searched by bisection (the gate is monotone in a fault's size), so each kind costs a handful of runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from harness.entrants import Intersector
from harness.results import FAIL
from harness.run import run_scene
from harness.scene import Scene
from harness.stiff.measure import stiff_stage

GOLDEN = (math.sqrt(5) - 1) / 2


def _share(n: int, share: float) -> np.ndarray:
    """A deterministic, evenly spread ``share`` of ``n`` rays (a low-discrepancy sequence on the ray index,
    shifted by half a step so that no index is picked at every share): below one ray in ``n``, none."""
    return ((np.arange(n) + 0.5) * GOLDEN) % 1.0 < share


def _is_shadow(tmin: float) -> bool:
    """The harness's shadow and secondary rays search from 0, primary rays from the image plane (t = 1)."""
    return tmin == 0.0


@dataclass(frozen=True)
class FaultKind:
    name: str
    summary: str
    """What the fault does, with ``{size}``'s meaning."""
    unit: str
    sizes: tuple[float, ...]
    """The ladder, mildest first."""
    make: Callable[[Callable, float], Callable]
    """(sound intersect function, size) -> the faulty intersect function."""
    scenes: tuple[str, ...]
    families: tuple[str, ...] = ()


def _bias(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        return (t * (1 + size)).astype(t.dtype), i
    return intersect


def _noise(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        wobble = np.sin(np.arange(len(t)) * 12.9898) * 43758.5453 % 1.0 * 2 - 1  # uniform in [-1, 1), fixed
        return (t * (1 + size * wobble)).astype(t.dtype), i
    return intersect


def _silhouette_drops(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        hit = i >= 0
        k = np.maximum(i, 0)
        o64, d64 = o.astype(np.float64), d.astype(np.float64)
        f = o64 - c.astype(np.float64)[k]
        line = np.linalg.norm(np.cross(f, d64), axis=1) / np.linalg.norm(d64, axis=1)
        drop = hit & (1 - line / r.astype(np.float64)[k] < size)  # within size x r of the silhouette
        return np.where(drop, np.inf, t).astype(t.dtype), np.where(drop, -1, i)
    return intersect


def _wrong_sphere(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        swap = (i >= 0) & _share(len(i), size) & (len(r) > 1)
        return t, np.where(swap, (i + 1) % max(len(r), 1), i)
    return intersect


def _far_root(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        pick = (i >= 0) & _share(len(i), size)
        k = np.maximum(i, 0)
        o64, d64 = o.astype(np.float64), d.astype(np.float64)
        centre = -np.einsum("ij,ij->i", o64 - c.astype(np.float64)[k], d64) / np.einsum("ij,ij->i", d64, d64)
        far = 2 * centre - t.astype(np.float64)
        return np.where(pick & (far <= tmax), far, t).astype(t.dtype), i
    return intersect


def _primary_tmin(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        return good(o, d, c, r, tmin if _is_shadow(tmin) else tmin * (1 - size), tmax)
    return intersect


def _shadow_fault(good, size, flipped_when_hit: bool):
    """On a share ``size`` of the finite shadow rays whose answer is a miss (``flipped_when_hit`` False: a
    false occlusion at ``tmax / 2`` on sphere 0) or a hit (True: a leak, answered as a miss)."""
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        if not (_is_shadow(tmin) and math.isfinite(tmax)):
            return t, i
        flip = ((i >= 0) == flipped_when_hit) & _share(len(i), size)
        return (np.where(flip, np.inf if flipped_when_hit else tmax / 2, t).astype(t.dtype),
                np.where(flip, -1 if flipped_when_hit else 0, i))
    return intersect


def _false_occlusion(good, size):
    return _shadow_fault(good, size, flipped_when_hit=False)


def _leaks(good, size):
    return _shadow_fault(good, size, flipped_when_hit=True)


def _length_misses(good, size):
    def intersect(o, d, c, r, tmin, tmax):
        t, i = good(o, d, c, r, tmin, tmax)
        length = np.linalg.norm(d.astype(np.float64), axis=1)
        miss = (length > size) | (length < 1 / size)
        return np.where(miss, np.inf, t).astype(t.dtype), np.where(miss, -1, i)
    return intersect


def _ladder(low: float, high: float) -> tuple[float, ...]:
    return tuple(float(10.0 ** k) for k in range(int(math.log10(low)), int(math.log10(high)) + 1))


KINDS: tuple[FaultKind, ...] = (
    FaultKind("t bias", "every t scaled by 1 + size", "relative", _ladder(1e-14, 1e-1), _bias,
              ("single_flat_sphere", "diffuse_shadows_ground")),
    FaultKind("t noise", "every t scaled by 1 + size u, u uniform in [-1, 1)", "relative", _ladder(1e-14, 1e-1),
              _noise, ("single_flat_sphere", "diffuse_shadows_ground")),
    FaultKind("silhouette drops", "hits whose line passes within size x r of the silhouette dropped", "of r",
              _ladder(1e-9, 1e-1), _silhouette_drops, ("far_small_sphere", "single_flat_sphere")),
    FaultKind("wrong sphere", "a share size of hits report the next sphere", "share of hits", _ladder(1e-6, 1e-1),
              _wrong_sphere, ("three_overlapping_spheres", "many_spheres")),
    FaultKind("far root", "a share size of hits return the far root", "share of hits", _ladder(1e-6, 1e-1),
              _far_root, ("single_flat_sphere", "close_wide_camera")),
    FaultKind("primary tmin", "primary rays search from tmin (1 - size)", "relative", _ladder(1e-8, 1.0),
              _primary_tmin, ("near_clip_spheres",), ("tmin_end",)),
    FaultKind("false occlusion", "a share size of unblocked shadow rays report a blocker", "share of shadow rays",
              _ladder(1e-6, 1e-1), _false_occlusion, ("diffuse_shadows_ground", "many_spheres")),
    FaultKind("shadow leaks", "a share size of blocked shadow rays let the light through", "share of shadow rays",
              _ladder(1e-6, 1e-1), _leaks, ("diffuse_shadows_ground", "camera_inside_sphere")),
    FaultKind("|d|-dependent misses", "rays with |d| above size or below 1/size miss", "|d| threshold",
              tuple(reversed(_ladder(1e1, 1e7))), _length_misses, ("near_clip_spheres",), ("unnormalized",)),
)


@dataclass(frozen=True)
class Detection:
    kind: FaultKind
    base: str
    size: float | None
    """The smallest size on the ladder that the gate catches; None: not even the largest."""
    check: str
    """The first failing check at that size: ``scene: stage metric`` or ``stiff family: envelope``."""


def _caught(fault: Intersector, kind: FaultKind, scenes: dict[str, Scene], out_dir: Path,
            rays: int) -> str | None:
    """The first failing check of ``fault`` on the kind's scenes and families, or None if it passes."""
    for name in kind.scenes:
        result = run_scene(scenes[name], fault, out_dir / name)
        if result.status == FAIL:
            worst = result.verdict.worst  # the check the console line names
            return f"{name}: {worst.stage} {worst.metric}"
    if kind.families:
        outcome = stiff_stage([fault], list(kind.families), rays=rays)
        if outcome.envelope_violations:
            return f"stiff {outcome.envelope_violations[0].family}: required envelope"
    return None


def detect(kind: FaultKind, base: Intersector, scenes: dict[str, Scene], out_dir: Path, *,
           rays: int = 2000) -> Detection:
    """The smallest caught size of ``kind`` planted in ``base``, by bisection over its ladder."""
    def attempt(k: int) -> str | None:
        size = kind.sizes[k]
        fault = Intersector(f"{base.name}+{kind.name}@{size:g}", kind.make(base.function, size),
                            kind.summary, precision=base.precision)
        return _caught(fault, kind, scenes, out_dir / f"{kind.name}-{k}".replace(" ", "_").replace("|", ""), rays)

    low, high = 0, len(kind.sizes) - 1
    found = attempt(high)
    if found is None:
        return Detection(kind, base.name, None, "")
    check = found
    while low < high:  # invariant: caught at high
        mid = (low + high) // 2
        found = attempt(mid)
        if found is None:
            low = mid + 1
        else:
            high, check = mid, found
    return Detection(kind, base.name, kind.sizes[high], check)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def table(detections: list[Detection]) -> str:
    """The README's Markdown table: one row per fault kind, a column per base intersector."""
    bases = list(dict.fromkeys(d.base for d in detections))
    rows = ["| fault | size | " + " | ".join(f"caught in `{b}` from" for b in bases) + " |",
            "| --- | --- | " + " | ".join("---" for _ in bases) + " |"]
    for kind in dict.fromkeys(d.kind for d in detections):
        cells = []
        for base in bases:
            d = next(x for x in detections if x.kind == kind and x.base == base)
            cells.append("not caught" if d.size is None else f"{d.size:g} ({d.check})")
        summary = f"{kind.summary.replace('size', '*size*')} ({kind.unit})"
        rows.append(f"| {_cell(kind.name)} | {_cell(summary)} | " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(rows)
