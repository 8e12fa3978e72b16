"""The records that flow between the stages, shared by the custom renderer, the
Mitsuba reference and the store.

As in pbrt-v4, the geometric hit (which sphere, at which ``t``) is kept apart
from the surface record (point and normal) and from the shaded colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MISS = -1
"""Sphere index of a ray that hits nothing."""


@dataclass(frozen=True)
class Hits:
    """Closest hit per ray.

    ``t_param`` is the parametric distance along the ray's own, unnormalized
    direction (``p = o + t_param * d``), ``inf`` on a miss; ``index`` is the
    position of the hit sphere in the scene file, :data:`MISS` on a miss.
    """

    t_param: np.ndarray
    index: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.index != MISS


@dataclass(frozen=True)
class Surface:
    """Hit point and outward unit normal per ray, world space; zero on a miss."""

    p_world: np.ndarray
    n_world: np.ndarray


@dataclass(frozen=True)
class Render:
    """One side's answer for a scene: per-ray hits and surface, and the image.

    ``surface`` is None where the scene's shading needs no hit points or
    normals (the custom renderer without lights or bounces). Per-ray arrays are flat, in
    image row-major order (pixel (0, 0) top-left);
    ``radiance`` is (height, width, 3) linear RGB.
    """

    hits: Hits
    surface: Surface | None
    radiance: np.ndarray | None
    """None where the scene has no shading stage."""
    variance: np.ndarray | None = None
    """(height, width, 3) per-sample variance of ``radiance`` where it is a
    Monte Carlo mean of ``spp`` samples; None where it is exact."""
    spp: int = 1
