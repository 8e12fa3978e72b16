"""The custom shader: the lecture's "lights and shading" after the closest hit.

``flat``
    the material's colour, seen from outside the sphere (black from inside,
    as Mitsuba's one-sided area emitter that stands for it).
``diffuse``
    Lambertian, two-sided: for each point light
    ``albedo / pi * intensity * max(0, n.l) / distance^2`` when a shadow ray
    reaches the light (radiance, W sr^-1 m^-2 per RGB channel).

Shadow rays go through the intersector under test, like a real renderer's.
They start off the surface by Mitsuba's spawn offset (``Interaction::spawn_ray``
in ``mitsuba/render/interaction.h``: ``(1 + max|p|) * 1500 * 2^-24`` along the
normal) and stop short of the light by ``ShadowEpsilon = 10 x`` that factor, so
neither side shows acne and both agree on what a grazing shadow ray sees.
"""

from __future__ import annotations

import numpy as np

from harness.custom.intersect import IntersectFn
from harness.rays import Rays
from harness.records import Hits, Surface
from harness.scene import Scene

RAY_EPSILON = 1500 * 2.0**-24
SHADOW_EPSILON = 10 * RAY_EPSILON


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def sphere_arrays(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (M, 3) and radii (M,) as float32, the intersector's input."""
    centers = np.array([s.center for s in scene.spheres], dtype=np.float32).reshape(-1, 3)
    radii = np.array([s.radius for s in scene.spheres], dtype=np.float32)
    return centers, radii


def surface_at(scene: Scene, rays: Rays, hits: Hits) -> Surface:
    """Hit point ``p = o + t d`` and outward normal ``(p - c) / r``, normalized,
    in float64 from the intersector's ``t``; zero where a ray misses."""
    hit = hits.hit
    centers, radii = sphere_arrays(scene)
    p_world = np.zeros((len(rays), 3))
    n_world = np.zeros((len(rays), 3))
    idx = hits.index[hit]
    p = rays.origins[hit].astype(np.float64) + hits.t_param[hit, None].astype(np.float64) * rays.directions[hit]
    n = (p - centers[idx]) / radii[idx, None]
    p_world[hit] = p
    n_world[hit] = n / np.linalg.norm(n, axis=1, keepdims=True)
    return Surface(p_world, n_world)


def shade(scene: Scene, rays: Rays, hits: Hits, surface: Surface | None, intersect: IntersectFn) -> np.ndarray:
    """Radiance (N, 3) float64 along each ray; ``surface`` is needed only when
    :attr:`Scene.needs_surface`."""
    radiance = np.zeros((len(rays), 3))
    centers, radii = sphere_arrays(scene)
    kinds = np.array([scene.material_of(i).type for i in range(len(scene.spheres))] + ["none"])
    colours = np.array([scene.material_of(i).color for i in range(len(scene.spheres))] + [(0, 0, 0)])
    kind = kinds[hits.index]  # index -1 picks the trailing "none"

    flat = kind == "flat"
    if flat.any():
        f = rays.origins[flat].astype(np.float64) - centers[hits.index[flat]]
        outside = _dot(f, f) > radii[hits.index[flat]].astype(np.float64) ** 2
        radiance[flat] = colours[hits.index[flat]] * outside[:, None]

    diffuse = np.flatnonzero(kind == "diffuse")
    if diffuse.size and scene.lights:
        radiance[diffuse] = _direct_diffuse(scene, rays.directions[diffuse], surface.p_world[diffuse],
                                            surface.n_world[diffuse], colours[hits.index[diffuse]],
                                            centers, radii, intersect)
    return radiance


def _direct_diffuse(scene, directions, p, n, albedo, centers, radii, intersect) -> np.ndarray:
    n_face = np.where(_dot(n, directions.astype(np.float64))[:, None] > 0, -n, n)
    offset = (1 + np.abs(p).max(axis=1, keepdims=True)) * RAY_EPSILON
    shadow_origins = (p + n_face * offset).astype(np.float32)
    radiance = np.zeros_like(p)
    for light in scene.lights:
        position = np.asarray(light.position)
        to_light = position - p
        distance2 = _dot(to_light, to_light)
        cos_theta = _dot(n_face, to_light) / np.sqrt(distance2)
        lit = np.flatnonzero(cos_theta > 0)
        if lit.size == 0:
            continue
        shadow_dirs = (position - shadow_origins[lit].astype(np.float64)).astype(np.float32)
        _, blocker = intersect(shadow_origins[lit], shadow_dirs, centers, radii, 0.0, 1.0 - SHADOW_EPSILON)
        visible = lit[np.asarray(blocker) < 0]
        radiance[visible] += (albedo[visible] / np.pi * np.asarray(light.intensity)
                              * (cos_theta[visible] / distance2[visible])[:, None])
    return radiance
