"""What changed between two references of a scene: for ``harness reference
--update`` (show the change) and ``--check`` (is the stored one still what the
installed Mitsuba renders?)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.records import Render

RADIANCE_ATOL = 1e-6
"""Re-rendering with the same variant and seed reproduces a reference to float32
rounding; more than this is a change. Mitsuba's LLVM kernels are compiled for the host CPU, so the last bits
depend on it: on the machine that rendered the shipped references, 0; on an AVX2 AMD EPYC (no AVX-512), the
hits bit for bit and the radiance of half of diffuse_shadows_ground's values off by a median 4 float32 ulps,
at most 1.3e-8 (far_sphere: 1.2e-8); on brighter pixels a few ulps are more than this, hence
:data:`RADIANCE_RTOL`."""
RADIANCE_RTOL = 2e-3
"""And this share of the stored value. Mitsuba's kernels on another CPU round differently, and a few of those
differences grow where terms cancel: on that AVX2 machine, deterministic scenes up to 1.9e-4 of the value
(many_spheres, a pixel of 0.058 off by 2,405 float32 ulps), and a Monte Carlo one up to 1.3e-3 (antialiased_edges:
a pixel-area sample that lands elsewhere). Twice the gate's own per-pixel ``pixel_rel_tol`` (1e-3): a change below
it cannot be told from the host's rounding, and moves no verdict."""
T_RTOL = 1e-6


@dataclass(frozen=True)
class ReferenceDiff:
    lines: list[str] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.lines)


def diff_references(old: Render, old_provenance: dict, new: Render, new_provenance: dict) -> ReferenceDiff:
    lines = []
    for key in ("mitsuba_version", "variant", "integrator", "layers", "spp"):
        if old_provenance.get(key) != new_provenance.get(key):
            lines.append(f"{key}: {old_provenance.get(key)} -> {new_provenance.get(key)}")
    if old.hits.index.shape != new.hits.index.shape:
        return ReferenceDiff(lines + [f"rays: {old.hits.index.size} -> {new.hits.index.size}"])
    index_changed = int((old.hits.index != new.hits.index).sum())
    if index_changed:
        lines.append(f"hit or sphere changed on {index_changed} rays")
    same = (old.hits.index == new.hits.index) & new.hits.hit
    with np.errstate(invalid="ignore", divide="ignore"):
        t_rel = np.abs(old.hits.t_param[same] - new.hits.t_param[same]) / np.abs(new.hits.t_param[same])
    if t_rel.size and t_rel.max() > T_RTOL:
        lines.append(f"t changed by up to {t_rel.max():.3g} (relative) on {int((t_rel > T_RTOL).sum())} rays")
    for name in ("radiance", "variance"):
        a, b = getattr(old, name), getattr(new, name)
        if (a is None) != (b is None):
            lines.append(f"{name}: {'absent' if a is None else 'present'} -> {'absent' if b is None else 'present'}")
        elif a is not None:
            delta = np.abs(a.astype(np.float64) - b.astype(np.float64))
            over = int((delta > RADIANCE_ATOL + RADIANCE_RTOL * np.abs(b.astype(np.float64))).any(axis=-1).sum())
            if over:
                lines.append(f"{name} changed on {over} pixels, by up to {delta.max():.3g}")
    return ReferenceDiff(lines)
