"""Geometry of the stiff families, all float64 until the case is rounded to float32 (:func:`case`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.records import Query

MITSUBA_RAY_EPSILON = 1500 * 2.0**-24
"""Mitsuba 3's ``math::RayEpsilon<float>`` (``1500 * Epsilon``, ``Epsilon = 2^-24``)."""

SILHOUETTE_SHARE_INSIDE = 0.15
SILHOUETTE_SHARE_OUTSIDE = 0.15
SILHOUETTE_MARGIN_RANGE = (1e-6, 1e-2)
"""Aimed rays near a silhouette sit at ``(1 -+ m) * alpha``, ``m`` log-uniform in this range."""


@dataclass(frozen=True)
class Case:
    """One batch of rays against one set of spheres, for one value of the family's sweep parameter."""

    family: str
    parameter: float  # the sweep value for this batch
    origins: np.ndarray  # float32 (N, 3)
    directions: np.ndarray  # float32 (N, 3), NOT normalized in general
    centers: np.ndarray  # float32 (M, 3)
    radii: np.ndarray  # float32 (M,)
    tmin: float
    tmax: float

    def __post_init__(self):
        n_rays, n_spheres = len(self.origins), len(self.radii)
        for name, shape in (("origins", (n_rays, 3)), ("directions", (n_rays, 3)),
                            ("centers", (n_spheres, 3)), ("radii", (n_spheres,))):
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.dtype != np.float32 or value.shape != shape:
                raise ValueError(f"Case.{name}: expected float32 {shape}, got "
                                 f"{getattr(value, 'dtype', type(value).__name__)} {np.shape(value)}")

    @property
    def n_rays(self) -> int:
        return len(self.origins)

    @property
    def query(self) -> Query:
        return Query(self.origins, self.directions, self.centers, self.radii, self.tmin, self.tmax)




def round_f32(x) -> np.ndarray:
    """``x`` rounded to float32 and held in float64: the values the oracle will see."""
    return np.asarray(x, dtype=np.float64).astype(np.float32).astype(np.float64)


def norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...i,...i->...", v, v))


def unit(v: np.ndarray) -> np.ndarray:
    return v / norm(v)[..., None]


def unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` directions uniform on the unit sphere, (n, 3)."""
    return unit(rng.standard_normal((n, 3)))


def log_uniform(rng: np.random.Generator, low: float, high: float, n: int) -> np.ndarray:
    return np.exp(rng.uniform(np.log(low), np.log(high), n))


def direction_lengths(rng: np.random.Generator, n: int) -> np.ndarray:
    """``|d|`` of about 1 but never exactly: log-uniform in [0.5, 2]."""
    return log_uniform(rng, 0.5, 2.0, n)


def perpendicular_basis(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``u``, ``v`` with ``(u, v, w)`` orthonormal, per row of the unit ``w``
    (Duff et al. 2017, "Building an orthonormal basis, revisited")."""
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    u = np.stack([1 + sign * x * x * a, sign * b, -sign * x], axis=1)
    v = np.stack([b, sign + y * y * a, -y], axis=1)
    return u, v


def random_perpendicular(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    """A random unit vector perpendicular to each row of the unit ``w``."""
    u, v = perpendicular_basis(w)
    phi = rng.uniform(0, 2 * np.pi, len(w))[:, None]
    return np.cos(phi) * u + np.sin(phi) * v


def directions_around(rng: np.random.Generator, w: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """Unit directions at angle ``theta_rad`` from the unit ``w``, random azimuth."""
    theta = np.asarray(theta_rad, dtype=np.float64)[:, None]
    return np.cos(theta) * w + np.sin(theta) * random_perpendicular(rng, w)


def view(p_origin: np.ndarray, center: np.ndarray, radius) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction from each origin to the centre, and the sphere's apparent
    half-angle ``alpha = asin(r / |c - o|)`` in radians. Origins must be outside."""
    to_center = center - p_origin
    distance = norm(to_center)
    if np.any(distance <= np.abs(radius)):
        raise ValueError("an origin is not outside the sphere it is aimed at")
    return to_center / distance[:, None], np.arcsin(np.abs(radius) / distance)


def disk_fractions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Aim angles as fractions of the silhouette angle ``alpha``: < 1 hits, > 1 misses.

    70 % spread over the disk (``sqrt`` of a uniform: uniform in area for a
    small disk), 15 % at ``1 - m`` and 15 % at ``1 + m`` with ``m``
    log-uniform in :data:`SILHOUETTE_MARGIN_RANGE`.
    """
    kind = rng.random(n)
    spread = np.sqrt(rng.random(n))
    margin = log_uniform(rng, *SILHOUETTE_MARGIN_RANGE, n)
    inside = kind < SILHOUETTE_SHARE_INSIDE
    outside = (kind >= SILHOUETTE_SHARE_INSIDE) & (kind < SILHOUETTE_SHARE_INSIDE + SILHOUETTE_SHARE_OUTSIDE)
    return np.where(inside, 1 - margin, np.where(outside, 1 + margin, spread))


def aim_at_sphere(rng: np.random.Generator, p_origin: np.ndarray, center: np.ndarray, radius,
                   fraction: np.ndarray) -> np.ndarray:
    """Unit directions at ``fraction * alpha`` from each origin's line to the centre."""
    w, alpha = view(p_origin, center, radius)
    return directions_around(rng, w, fraction * alpha)


def points_around(rng: np.random.Generator, center: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Points at ``distance`` from ``center`` in random directions, (n, 3), unrounded."""
    distance = np.asarray(distance, dtype=np.float64)
    return center + distance[:, None] * unit_vectors(rng, len(distance))


def separated_spheres(rng: np.random.Generator, count: int, radius_range: tuple[float, float],
                       coord_max: float, attempts: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` spheres, radii log-uniform in ``radius_range``, centre
    coordinates uniform in ``[-coord_max, coord_max]``, rounded to float32, none
    overlapping: any two are more than ``0.1 (r1 + r2) + 1`` apart from surface to
    surface, so no spawn offset reaches a neighbour. Deterministic: a fixed number of draws."""
    centers, radii = [], []
    for _ in range(attempts):
        if len(radii) == count:
            break
        radius = float(round_f32(log_uniform(rng, *radius_range, 1))[0])
        center = round_f32(rng.uniform(-coord_max, coord_max, 3))
        if all(norm(center - c) > 1.1 * (radius + r) + 1 for c, r in zip(centers, radii)):
            centers.append(center)
            radii.append(radius)
    return np.array(centers), np.array(radii)


def spawn_offset(p_world: np.ndarray) -> np.ndarray:
    """Mitsuba 3's spawn offset at each surface point: ``(1 + max|p|) * 1500 * 2^-24``
    (``Interaction::offset_p``), float64, (n,)."""
    return (1 + np.max(np.abs(p_world), axis=-1)) * MITSUBA_RAY_EPSILON


def make_case(family: str, parameter: float, p_origin, d_world, centers, radii,
          tmin: float = 0.0, tmax: float = np.inf) -> Case:
    def f32(x, shape):
        return np.ascontiguousarray(np.asarray(x, dtype=np.float64).astype(np.float32).reshape(shape))

    return Case(family, float(parameter), f32(p_origin, (-1, 3)), f32(d_world, (-1, 3)),
                f32(centers, (-1, 3)), f32(radii, (-1,)), float(tmin), float(tmax))


