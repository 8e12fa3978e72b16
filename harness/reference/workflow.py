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
    """What changed from the reference ``old`` to ``new`` (:class:`DiffTally` of one tile, the whole image)."""
    tally = DiffTally(old_provenance, new_provenance, old.hits.index.shape, new.hits.index.shape)
    tally.add(old, new)
    return tally.diff()


class DiffTally:
    """What changed from an old reference to a new one, tallied over tiles of image rows (:meth:`add` the two
    references' renders of the same rows): the provenance keys that differ, then, if both have the same
    rays (``old_shape``, ``new_shape``), the rays whose hit or sphere changed, how far ``t`` moved
    (:data:`T_RTOL`), and the pixels whose radiance or variance moved beyond :data:`RADIANCE_ATOL` +
    :data:`RADIANCE_RTOL` of the new value. The counts and maxima are those of the whole image."""

    def __init__(self, old_provenance: dict, new_provenance: dict, old_shape: tuple, new_shape: tuple):
        self.lines = [f"{key}: {old_provenance.get(key)} -> {new_provenance.get(key)}"
                      for key in ("mitsuba_version", "variant", "integrator", "layers", "spp")
                      if old_provenance.get(key) != new_provenance.get(key)]
        self.rays = (int(np.prod(old_shape)), int(np.prod(new_shape)))
        self.index_changed, self.t_over, self.t_max = 0, 0, 0.0
        self.presence: dict[str, str] = {}
        self.over = {"radiance": [0, 0.0], "variance": [0, 0.0]}

    def add(self, old: Render, new: Render) -> None:
        if self.rays[0] != self.rays[1]:
            return
        self.index_changed += int((old.hits.index != new.hits.index).sum())
        same = (old.hits.index == new.hits.index) & new.hits.hit
        with np.errstate(invalid="ignore", divide="ignore"):
            t_rel = np.abs(old.hits.t_param[same] - new.hits.t_param[same]) / np.abs(new.hits.t_param[same])
        if t_rel.size:
            self.t_max = max(self.t_max, float(t_rel.max()))
            self.t_over += int((t_rel > T_RTOL).sum())
        for name, tally in self.over.items():
            a, b = getattr(old, name), getattr(new, name)
            if (a is None) != (b is None):
                self.presence[name] = (f"{name}: {'absent' if a is None else 'present'} -> "
                                       f"{'absent' if b is None else 'present'}")
            elif a is not None:
                delta = np.abs(a.astype(np.float64) - b.astype(np.float64))
                tally[0] += int((delta > RADIANCE_ATOL + RADIANCE_RTOL * np.abs(b.astype(np.float64)))
                                .any(axis=-1).sum())
                tally[1] = max(tally[1], float(delta.max(initial=0.0)))

    def diff(self) -> ReferenceDiff:
        if self.rays[0] != self.rays[1]:
            return ReferenceDiff(self.lines + [f"rays: {self.rays[0]} -> {self.rays[1]}"])
        lines = list(self.lines)
        if self.index_changed:
            lines.append(f"hit or sphere changed on {self.index_changed} rays")
        if self.t_max > T_RTOL:
            lines.append(f"t changed by up to {self.t_max:.3g} (relative) on {self.t_over} rays")
        for name, (over, largest) in self.over.items():
            if name in self.presence:
                lines.append(self.presence[name])
            elif over:
                lines.append(f"{name} changed on {over} pixels, by up to {largest:.3g}")
        return ReferenceDiff(lines)
