"""The subject under test, end to end: camera rays -> closest hits -> shading."""

from __future__ import annotations

import numpy as np

from harness.custom.intersect import Intersector
from harness.custom.shade import shade, sphere_arrays, surface_at
from harness.rays import Rays, primary_rays
from harness.records import Hits, Render
from harness.scene import Scene


def render_custom(scene: Scene, intersector: Intersector, rays: Rays | None = None) -> Render:
    """Render ``scene`` with ``intersector`` on the harness's primary rays.
    Computes only what the scene needs: no normals or shadow rays without lights."""
    rays = primary_rays(scene.camera) if rays is None else rays
    centers, radii = sphere_arrays(scene)
    t_param, index = intersector(rays.origins, rays.directions, centers, radii, rays.t_min, rays.t_max)
    hits = Hits(np.asarray(t_param), np.asarray(index, dtype=np.int32))
    surface = surface_at(scene, rays, hits) if scene.needs_surface else None
    radiance = shade(scene, rays, hits, surface, intersector)
    camera = scene.camera
    return Render(hits, surface, radiance.reshape(camera.height, camera.width, 3))
