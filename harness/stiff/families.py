"""Seeded generators of stiff and extreme ray-sphere cases.

Every intersector solves ``a t^2 + 2 b' t + c' = 0`` with ``f = o - c``,
``a = d.d``, ``b' = f.d``, ``c' = f.f - r^2`` (see
:mod:`harness.custom.intersect`). Each family below pushes one term of that
quadratic, or one step of its solution, to where floating point breaks, and
sweeps one parameter across the break. The families, in the order of
:data:`FAMILIES`:

``far``
    a sphere at ``D/r`` = 1e1 ... 1e7 radii: ``b'^2`` and ``a c'`` are both
    about ``D^4`` and agree in all but ``(r/D)^2`` of their digits, so the
    textbook discriminant ``b'^2 - a c'`` cancels (catastrophically in float32
    from ``D/r`` ~ 1e3 on); at 1e7 the sphere's disk is a few float32 ulps of
    direction wide.
``tiny``
    radius 1e-5 ... 1e-2 a few units away: ``r^2`` is below the rounding error
    of ``f.f``, so ``c'`` loses the sphere altogether.
``huge_ground``
    a radius-1e6 ground sphere seen from 1 unit above its top, rays 1 ... 1e-4
    rad below the horizontal: ``f.f`` and ``r^2`` are ~1e12 and differ by
    ~2e6; below the horizon's dip (~1.4e-3 rad) the rays graze or miss.
``grazing``
    rays whose line passes 1e-6 ... 1e-2 rad inside or outside the silhouette:
    the discriminant is near zero, its sign is the hit/miss decision and
    ``t`` is ill-conditioned (it moves like ``sqrt`` of the error).
``spawn_outward``, ``spawn_inward``
    secondary rays from a point on the surface rounded to float32 (a few ulps
    off the true surface), with and without Mitsuba's spawn offset: ``c'`` is
    rounding noise around zero, so the root at ``t ~ 0`` (self-intersection)
    may land on either side of ``tmin = 0``; inward rays must still find the
    far side.
``inside``
    origins inside the ball at fraction 0 ... 0.999 of the radius: ``c' < 0``,
    the near root is negative and the far root is the answer.
``unnormalized``
    ``|d|`` = 1e-6 ... 1e6 on one moderate geometry: ``a`` spans 24 decades and
    ``t`` scales with ``1/|d|``; a formulation that assumes ``a = 1`` fails.
``concentric``
    two concentric spheres 1e-5 of a radius apart: the closest-hit comparison
    must separate roots that differ in the fifth digit; the inner sphere is
    listed first, so a tie won by the earlier sphere is wrong.
``touching``
    two spheres touching at one point, rays passing 1e-1 ... 1e-5 radii from
    it, seen side on: both spheres are hit at grazing incidence, the gap
    between them is ``~x^2/r`` wide, and the sphere index flips across it.
``float32_limits``
    one well-conditioned case scaled by 1e-30 ... 1e18 (``r^2`` and ``d.d``
    underflow float32 at the small end, ``f.f`` nears its limit at the big
    end), plus ``|d|`` = 1e19, 1e20 at positions of scale 1e18, where ``d.d``
    overflows float32 although every input is finite.
``invalid``
    NaN, infinite and zero inputs and degenerate spheres, one kind per sweep
    value (codes in :data:`INVALID_KINDS`); the documented outcome is a miss.
``tmin_end``, ``tmax_end``
    the search interval's ends: ``tmin = 1`` (as for primary rays) or
    ``tmax = 1`` (as for a point light's shadow ray), and each ray's entry
    root at ``1 + delta`` with ``delta`` = -1e-2 ... +1e-2 (signed): just below
    ``tmin`` the entry is out of range and the exit root is the answer, just
    above it the entry is; just below ``tmax`` it is a hit, just above a miss.

How a case is built: the scene (origins, centres, radii) is drawn in float64
and rounded to float32 first; the directions are then aimed, in float64, from
those rounded origins at those rounded spheres, and rounded last. So the
float32 inputs, which the oracle takes as exact, still carry the intended
geometry up to one rounding of the direction (~1e-7 rad). Aimed rays use
:func:`disk_fractions`: 70 % across the sphere's apparent disk, 15 % just
inside and 15 % just outside its silhouette.

Every case but ``tmin_end`` and ``tmax_end`` has ``tmin = 0`` and ``tmax = inf``. :func:`generate` is
deterministic: case ``i`` of family ``name`` draws from
``np.random.default_rng([seed, crc32(name), i])``, so the same seed gives
bit-identical arrays, and adding or reordering families changes no other
family's cases.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from harness.stiff.geometry import (  # noqa: F401  (Case and spawn_offset: part of this module's interface)
    MITSUBA_RAY_EPSILON,
    Case,
    aim_at_sphere,
    direction_lengths,
    directions_around,
    disk_fractions,
    log_uniform,
    make_case,
    points_around,
    random_perpendicular,
    round_f32,
    separated_spheres,
    spawn_offset,
    unit,
    unit_vectors,
    view,
)

SPAWN_MIN_COSINE = 1e-3
"""Smallest cosine between a spawned direction and the normal. Rounding a
surface point to float32 tilts its radial direction by up to ~2.5e-4 rad (a
radius-0.1 sphere 200 units out), so a smaller cosine would not say reliably
which hemisphere the ray is in."""

SPHERES_PER_SCENE = 8
"""Spheres in the multi-sphere scenes (``spawn_*``, ``inside``)."""

CONCENTRIC_GAP = 1e-5
"""Outer radius of ``concentric`` = inner radius * (1 + CONCENTRIC_GAP)."""

GROUND_RADIUS = 1e6
POSITION_SCALE_MAX = 1e18
"""``float32_limits`` scales positions by ``min(s, POSITION_SCALE_MAX)``: beyond
it, ``|o - c|^2`` would overflow float32 before ``d.d`` does."""

INVALID_KINDS: dict[float, str] = {
    0.0: "NaN origin: one random component of every origin is NaN",
    1.0: "infinite origin: one random component of every origin is +inf or -inf",
    2.0: "NaN direction: one random component of every direction is NaN",
    3.0: "infinite direction: one random component of every direction is +inf or -inf",
    4.0: "zero direction: every direction is (0, 0, 0)",
    5.0: "zero radius: the sphere has radius 0; half the rays pass through its centre",
    6.0: "negative radius: the radius is -r, rays aimed across the disk of |r| (r^2 alone says hit)",
    7.0: "NaN centre: one random component of the sphere's centre is NaN",
}
"""Sweep codes of the ``invalid`` family; in every kind the rest of the case is a
well-conditioned sphere with rays aimed at it."""

VALUE_NAMES: dict[str, tuple[str, ...]] = {
    "invalid": tuple(INVALID_KINDS[code].split(":")[0] for code in sorted(INVALID_KINDS)),
}
"""Per family whose sweep values are codes, not quantities: a short name for each value, in sweep order
(the plots' tick labels and the pages' legends)."""


@dataclass(frozen=True)
class Family:
    name: str
    parameter: str  # what the sweep parameter is, with unit, e.g. "distance / radius"
    description: str  # one sentence: what it stresses and why
    sweep: tuple[float, ...]  # the parameter values, in increasing order
    log_scale: bool  # whether plots should use a log x axis
    make: Callable[[np.random.Generator, int, float], Case]  # (rng, n_rays, parameter) -> Case


# ---------------------------------------------------------------------------
# The families' makers: (rng, n_rays, parameter) -> Case.


def _make_far(rng: np.random.Generator, n_rays: int, distance_over_radius: float) -> Case:
    radius = round_f32(rng.uniform(0.5, 2.0))
    center = round_f32(distance_over_radius * radius * unit_vectors(rng, 1)[0])
    p_origin = round_f32(rng.uniform(-1, 1, (n_rays, 3)))  # a camera near the world origin
    d_world = aim_at_sphere(rng, p_origin, center, radius, disk_fractions(rng, n_rays))
    d_world *= direction_lengths(rng, n_rays)[:, None]
    return make_case("far", distance_over_radius, p_origin, d_world, center, radius)


def _make_tiny(rng: np.random.Generator, n_rays: int, radius_param: float) -> Case:
    radius = round_f32(radius_param)
    center = round_f32(rng.uniform(-1, 1, 3))
    p_origin = round_f32(points_around(rng, center, rng.uniform(1, 10, n_rays)))
    d_world = aim_at_sphere(rng, p_origin, center, radius, disk_fractions(rng, n_rays))
    d_world *= direction_lengths(rng, n_rays)[:, None]
    return make_case("tiny", radius_param, p_origin, d_world, center, radius)


def _make_huge_ground(rng: np.random.Generator, n_rays: int, angle_below_horizontal_rad: float) -> Case:
    center = np.array([0.0, -GROUND_RADIUS, 0.0])
    p_origin = np.column_stack([rng.uniform(-1, 1, n_rays), np.ones(n_rays), rng.uniform(-1, 1, n_rays)])
    p_origin = round_f32(p_origin)
    theta, phi = angle_below_horizontal_rad, rng.uniform(0, 2 * np.pi, n_rays)
    d_world = np.column_stack([np.cos(theta) * np.cos(phi), np.full(n_rays, -np.sin(theta)),
                               np.cos(theta) * np.sin(phi)])
    d_world *= direction_lengths(rng, n_rays)[:, None]
    return make_case("huge_ground", angle_below_horizontal_rad, p_origin, d_world, center, GROUND_RADIUS)


def _make_grazing(rng: np.random.Generator, n_rays: int, epsilon_rad: float) -> Case:
    radius = round_f32(rng.uniform(0.5, 2.0))
    center = round_f32(rng.uniform(-1, 1, 3))
    p_origin = round_f32(points_around(rng, center, rng.uniform(5, 20, n_rays)))
    w, alpha = view(p_origin, center, radius)
    n_inside = (n_rays + 1) // 2  # the first half passes inside the silhouette, the rest outside
    side = np.where(np.arange(n_rays) < n_inside, -1.0, 1.0)
    d_world = directions_around(rng, w, alpha + side * epsilon_rad) * direction_lengths(rng, n_rays)[:, None]
    return make_case("grazing", epsilon_rad, p_origin, d_world, center, radius)


def _spawn_cosines(rng: np.random.Generator, n: int) -> np.ndarray:
    """Cosines with the normal: half uniform, half log-uniform (grazing), in [SPAWN_MIN_COSINE, 1]."""
    uniform = rng.uniform(SPAWN_MIN_COSINE, 1.0, n)
    grazing = log_uniform(rng, SPAWN_MIN_COSINE, 1.0, n)
    return np.where(np.arange(n) % 2 == 0, uniform, grazing)


def _make_spawn(rng: np.random.Generator, n_rays: int, offset_units: float, *, inward: bool) -> Case:
    centers, radii = separated_spheres(rng, SPHERES_PER_SCENE, (0.1, 100.0), 100.0)
    k = rng.integers(len(radii), size=n_rays)
    p_surface = round_f32(centers[k] + radii[k][:, None] * unit_vectors(rng, n_rays))
    n_world = unit(p_surface - centers[k])  # the normal at the rounded point, as a renderer computes it
    side = -1.0 if inward else 1.0
    offset = side * offset_units * spawn_offset(p_surface)
    p_origin = round_f32(p_surface + offset[:, None] * n_world)
    d_world = directions_around(rng, side * n_world, np.arccos(_spawn_cosines(rng, n_rays)))
    d_world *= direction_lengths(rng, n_rays)[:, None]
    return make_case("spawn_inward" if inward else "spawn_outward", offset_units, p_origin, d_world, centers, radii)


def _make_spawn_outward(rng: np.random.Generator, n_rays: int, offset_units: float) -> Case:
    return _make_spawn(rng, n_rays, offset_units, inward=False)


def _make_spawn_inward(rng: np.random.Generator, n_rays: int, offset_units: float) -> Case:
    return _make_spawn(rng, n_rays, offset_units, inward=True)


def _make_inside(rng: np.random.Generator, n_rays: int, fraction_of_radius: float) -> Case:
    centers, radii = separated_spheres(rng, SPHERES_PER_SCENE, (0.1, 10.0), 10.0)
    k = rng.integers(len(radii), size=n_rays)
    distance = fraction_of_radius * radii[k]
    p_origin = round_f32(centers[k] + distance[:, None] * unit_vectors(rng, n_rays))
    d_world = unit_vectors(rng, n_rays) * direction_lengths(rng, n_rays)[:, None]
    return make_case("inside", fraction_of_radius, p_origin, d_world, centers, radii)


def _make_unnormalized(rng: np.random.Generator, n_rays: int, direction_length: float) -> Case:
    radius = 1.0
    center = round_f32(rng.uniform(-1, 1, 3))
    p_origin = round_f32(points_around(rng, center, rng.uniform(5, 15, n_rays)))
    d_world = aim_at_sphere(rng, p_origin, center, radius, disk_fractions(rng, n_rays)) * direction_length
    return make_case("unnormalized", direction_length, p_origin, d_world, center, radius)


def _make_concentric(rng: np.random.Generator, n_rays: int, distance_over_radius: float) -> Case:
    r_inner = round_f32(rng.uniform(0.5, 2.0))
    r_outer = round_f32(r_inner * (1 + CONCENTRIC_GAP))
    center = round_f32(rng.uniform(-1, 1, 3))
    p_origin = round_f32(points_around(rng, center, np.full(n_rays, distance_over_radius * r_outer)))
    w, alpha_outer = view(p_origin, center, r_outer)
    _, alpha_inner = view(p_origin, center, r_inner)
    # 80 % aimed as usual at the outer disk, 20 % into the thin ring between the silhouettes.
    theta = np.where(rng.random(n_rays) < 0.8, disk_fractions(rng, n_rays) * alpha_outer,
                     rng.uniform(alpha_inner, alpha_outer))
    d_world = directions_around(rng, w, theta) * direction_lengths(rng, n_rays)[:, None]
    return make_case("concentric", distance_over_radius, p_origin, d_world,
                 np.stack([center, center]), [r_inner, r_outer])


def _make_touching(rng: np.random.Generator, n_rays: int, aim_distance_over_radius: float) -> Case:
    radius = round_f32(rng.uniform(0.5, 2.0))
    axis = unit_vectors(rng, 1)[0]
    p_mid = rng.uniform(-1, 1, 3)
    centers = round_f32(np.stack([p_mid - radius * axis, p_mid + radius * axis]))
    p_touch = centers.mean(axis=0)
    # Side on: origins in the plane through the touching point perpendicular to the
    # axis, where that point lies on both silhouettes.
    w = random_perpendicular(rng, np.tile(axis, (n_rays, 1)))
    p_origin = round_f32(p_touch - rng.uniform(5, 20, n_rays)[:, None] * radius * w)
    p_aim = p_touch + aim_distance_over_radius * radius * random_perpendicular(rng, unit(p_touch - p_origin))
    d_world = unit(p_aim - p_origin) * direction_lengths(rng, n_rays)[:, None]
    return make_case("touching", aim_distance_over_radius, p_origin, d_world, centers, [radius, radius])


def _make_float32_limits(rng: np.random.Generator, n_rays: int, scale: float) -> Case:
    position_scale = min(scale, POSITION_SCALE_MAX)
    center = round_f32(position_scale * rng.uniform(-1, 1, 3))
    radius = round_f32(position_scale)
    p_origin = round_f32(points_around(rng, center, position_scale * rng.uniform(3, 6, n_rays)))
    d_world = aim_at_sphere(rng, p_origin, center, radius, disk_fractions(rng, n_rays))
    d_world *= (scale * direction_lengths(rng, n_rays))[:, None]
    return make_case("float32_limits", scale, p_origin, d_world, center, radius)


def _one_component(rng: np.random.Generator, values: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """A copy of ``values`` (n, 3) with one random component per row set to ``fill`` (n,)."""
    out = values.copy()
    out[np.arange(len(out)), rng.integers(3, size=len(out))] = fill
    return out


def _make_invalid(rng: np.random.Generator, n_rays: int, kind: float) -> Case:
    if kind not in INVALID_KINDS:
        raise ValueError(f"invalid kind {kind!r}: expected one of {sorted(INVALID_KINDS)}")
    radius = round_f32(rng.uniform(0.5, 2.0))
    center = round_f32(rng.uniform(-1, 1, 3))
    p_origin = round_f32(points_around(rng, center, rng.uniform(3, 10, n_rays)))
    fraction = disk_fractions(rng, n_rays)
    if kind == 5.0:
        fraction[::2] = 0.0  # straight at the centre: a double root there if r = 0 were a sphere
    d_world = aim_at_sphere(rng, p_origin, center, radius, fraction) * direction_lengths(rng, n_rays)[:, None]
    nan, signed_inf = np.full(n_rays, np.nan), np.where(rng.random(n_rays) < 0.5, -np.inf, np.inf)
    if kind == 0.0:
        p_origin = _one_component(rng, p_origin, nan)
    elif kind == 1.0:
        p_origin = _one_component(rng, p_origin, signed_inf)
    elif kind == 2.0:
        d_world = _one_component(rng, d_world, nan)
    elif kind == 3.0:
        d_world = _one_component(rng, d_world, signed_inf)
    elif kind == 4.0:
        d_world = np.zeros_like(d_world)
    elif kind == 5.0:
        radius = 0.0
    elif kind == 6.0:
        radius = -radius
    elif kind == 7.0:
        center = _one_component(rng, center[None], np.full(1, np.nan))[0]
    return make_case("invalid", kind, p_origin, d_world, center, radius)


INTERVAL_END_OFFSETS = (-1e-2, -1e-4, -1e-6, 1e-6, 1e-4, 1e-2)
"""Signed relative distance of the entry root from the interval's end (``root / end - 1``). The aim is taken
from the float32-rounded origin and only the direction is rounded after it, so the exact root lies within
2e-7 of its aim (measured; tests/test_stiff_families.py): 1e-6 stays on its side of the end."""


def _make_interval_end(rng: np.random.Generator, n_rays: int, offset: float, *, end: str) -> Case:
    radius = round_f32(rng.uniform(0.5, 2.0))
    center = round_f32(rng.uniform(-1, 1, 3))
    # Entry points on the sphere and directions entering it at 0 to 78 degrees from the inward normal.
    inward = -unit_vectors(rng, n_rays)
    p_entry = center - radius * inward
    d_unit = directions_around(rng, inward, np.arccos(rng.uniform(0.2, 1.0, n_rays)))
    length = direction_lengths(rng, n_rays)
    t_entry = 1.0 + offset  # the interval's end is at t = 1
    p_origin = round_f32(p_entry - t_entry * length[:, None] * d_unit)
    d_world = (p_entry - p_origin) / t_entry  # aimed from the rounded origin: the entry stays at t_entry
    tmin, tmax = (1.0, np.inf) if end == "tmin" else (0.0, 1.0)
    return make_case(f"{end}_end", offset, p_origin, d_world, center, radius, tmin=tmin, tmax=tmax)


def _make_tmin_end(rng: np.random.Generator, n_rays: int, offset: float) -> Case:
    return _make_interval_end(rng, n_rays, offset, end="tmin")


def _make_tmax_end(rng: np.random.Generator, n_rays: int, offset: float) -> Case:
    return _make_interval_end(rng, n_rays, offset, end="tmax")


# ---------------------------------------------------------------------------
# The registry.

FAMILIES: dict[str, Family] = {f.name: f for f in (
    Family("far", "distance / radius",
           "A sphere 1e1 to 1e7 radii away: the textbook discriminant b'^2 - a c' cancels, "
           "and at 1e7 the disk is a few float32 ulps of direction wide.",
           (1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7), True, _make_far),
    Family("tiny", "radius (scene units, seen from 1 to 10 units)",
           "A sphere of radius 1e-5 to 1e-2 a few units away: r^2 falls below the rounding error of f.f.",
           (1e-5, 1e-4, 1e-3, 1e-2), True, _make_tiny),
    Family("huge_ground", "angle below the horizontal (rad)",
           "A radius-1e6 ground seen from 1 unit above its top: f.f and r^2 are ~1e12 and differ by ~2e6, "
           "and rays below the horizon's ~1.4e-3 rad dip graze or miss.",
           (1e-4, 1e-3, 2e-3, 1e-2, 1e-1, 1.0), True, _make_huge_ground),
    Family("grazing", "angle from the silhouette (rad)",
           "Rays whose line passes epsilon inside (first half: hits) or outside (second half: misses) "
           "the silhouette: the sign of a near-zero discriminant decides the hit, and t is ill-conditioned.",
           (1e-6, 1e-5, 1e-4, 1e-3, 1e-2), True, _make_grazing),
    Family("spawn_outward", "offset along the normal (Mitsuba spawn offsets)",
           "Rays leaving a float32-rounded surface point outwards, without and with Mitsuba's spawn offset: "
           "c' is rounding noise around 0, so a root near t = 0 is a self-intersection (the answer is a miss "
           "unless another sphere is in the way).",
           (0.0, 1.0), False, _make_spawn_outward),
    Family("spawn_inward", "offset along the inward normal (Mitsuba spawn offsets)",
           "Rays leaving a float32-rounded surface point inwards, without and with Mitsuba's spawn offset "
           "(subtracted): the root near t = 0 must be skipped and the far side found.",
           (0.0, 1.0), False, _make_spawn_inward),
    Family("inside", "origin distance from the centre / radius",
           "Origins inside a sphere at a fraction 0 to 0.999 of its radius, random directions: c' < 0, "
           "the near root is negative and the far root is the hit.",
           (0.0, 0.5, 0.9, 0.999), False, _make_inside),
    Family("unnormalized", "|d| (scene units per unit of t)",
           "One moderate geometry (radius 1 at 5 to 15 units) with |d| from 1e-6 to 1e6: a = d.d spans "
           "24 decades and t scales with 1/|d|.",
           (1e-6, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6), True, _make_unnormalized),
    Family("concentric", "distance / radius",
           "Two concentric spheres of radii r and r (1 + 1e-5), the inner listed first: the closest hit "
           "must separate roots that differ in the fifth digit.",
           (5.0, 50.0, 500.0), True, _make_concentric),
    Family("touching", "distance of the aim point from the touching point / radius",
           "Two equal spheres touching at one point, seen side on, rays passing near that point: grazing "
           "hits on both, and the sphere index flips across a gap ~x^2/r wide.",
           (1e-5, 1e-3, 1e-1), True, _make_touching),
    Family("float32_limits", "scale s (positions and radius x min(s, 1e18), |d| x s)",
           "A well-conditioned case scaled by 1e-30 to 1e18, where r^2 and d.d underflow or f.f nears "
           "overflow in float32, then |d| of 1e19 and 1e20 at 1e18, where d.d overflows float32.",
           (1e-30, 1e-20, 1e-10, 1.0, 1e10, 1e18, 1e19, 1e20), True, _make_float32_limits),
    Family("invalid", "kind of invalid input (INVALID_KINDS)",
           "NaN, infinite and zero rays and degenerate spheres (codes in INVALID_KINDS): "
           "the documented outcome is a miss, never a hit or a crash.",
           tuple(sorted(INVALID_KINDS)), False, _make_invalid),
    Family("tmin_end", "entry root / tmin - 1 (tmin = 1)",
           "Each ray's entry root just below or above tmin = 1: below, the entry is out of range and the exit "
           "root is the answer; a search that ignores tmin, or starts at 0, returns the entry.",
           INTERVAL_END_OFFSETS, True, _make_tmin_end),
    Family("tmax_end", "entry root / tmax - 1 (tmax = 1)",
           "Each ray's entry root just below or above tmax = 1, as a shadow ray's light: below it is a hit, "
           "above a miss; a search that ignores tmax returns a hit beyond the light.",
           INTERVAL_END_OFFSETS, True, _make_tmax_end),
)}
"""The families, in the order of the module docstring."""


def _rays_per_value(n_rays: int, n_values: int) -> list[int]:
    """``n_rays`` split as evenly as possible (the first values get the remainder), at least 1 each."""
    base, extra = divmod(n_rays, n_values)
    return [max(1, base + (i < extra)) for i in range(n_values)]


BATCH_RAYS = 1 << 18
"""Most rays of one generated case: a sweep value with more rays comes in batches of this many (each from its
own seeded generator), so that ``harness stiff --rays 1e8`` holds a batch at a time, about 0.2 GB of rays,
oracle and answers, whatever the count. Every count up to it gives the very rays it always did."""


def generate(name: str, *, seed: int = 0, n_rays: int = 10_000) -> list[Case]:
    """All cases of a family: n_rays rays in total, split evenly over its sweep values (at least 1 per value),
    deterministic for a seed. Unknown name -> ValueError listing the valid names."""
    return [case for _, case in iter_cases(name, seed=seed, n_rays=n_rays, batch_rays=None)]


def iter_cases(name: str, *, seed: int = 0, n_rays: int = 10_000, batch_rays: int | None = BATCH_RAYS):
    """:func:`generate`'s cases one at a time, as ``(sweep value's position, case)``: a sweep value with more
    than ``batch_rays`` rays (None: no limit) in batches of at most that many, batch ``b`` drawn from the
    generator seeded ``[seed, family, value, b]``; one with fewer in one case, from ``[seed, family, value]``
    as always."""
    family = FAMILIES.get(name)
    if family is None:
        raise ValueError(f"unknown family {name!r}: expected one of {', '.join(FAMILIES)}")
    if n_rays < 1:
        raise ValueError(f"n_rays must be >= 1, got {n_rays}")
    family_key = zlib.crc32(name.encode())
    for i, (value, count) in enumerate(zip(family.sweep, _rays_per_value(n_rays, len(family.sweep)))):
        if batch_rays is None or count <= batch_rays:
            yield i, family.make(np.random.default_rng([seed, family_key, i]), count, value)
            continue
        for b, start in enumerate(range(0, count, batch_rays)):
            size = min(batch_rays, count - start)
            yield i, family.make(np.random.default_rng([seed, family_key, i, b]), size, value)
