"""The bench's workload: seeded spheres and rays, the same for every entry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_RAYS = 1 << 20
DEFAULT_SPHERES = (1, 8, 64, 256)
DEFAULT_REPEATS = 5
DEFAULT_SEED = 0
QUICK_RAYS, QUICK_SPHERES, QUICK_REPEATS = 1 << 14, (1, 8), 1


@dataclass
class Workload:
    origins: np.ndarray
    directions: np.ndarray
    centers: np.ndarray
    radii: np.ndarray


def workload(n_rays: int, n_spheres: int, seed: int = DEFAULT_SEED) -> Workload:
    """Seeded spheres in [-4, 4]^3 (radii 0.25-0.75) and rays from a cloud
    around (0, 0, 20) towards points within 1.2 radii of a random sphere's
    centre; directions unnormalized (length about 1 to 4)."""
    rng = np.random.default_rng([seed, n_spheres])
    centers = rng.uniform(-4, 4, (n_spheres, 3)).astype(np.float32)
    radii = rng.uniform(0.25, 0.75, n_spheres).astype(np.float32)
    origins = (rng.uniform(-2, 2, (n_rays, 3)) + [0, 0, 20]).astype(np.float32)
    aim = rng.integers(n_spheres, size=n_rays)
    targets = centers[aim] + rng.uniform(-1.2, 1.2, (n_rays, 3)) * radii[aim, None]
    directions = ((targets - origins) * rng.uniform(0.05, 0.2, n_rays)[:, None]).astype(np.float32)
    return Workload(origins, directions, centers, radii)
