"""The custom intersector: the lecture's ray-sphere test, vectorized over rays.

Ray ``p(t) = o + t d`` with an unnormalized ``d``; sphere ``|p - c|^2 = r^2``.
With ``f = o - c``, ``a = d.d``, ``b' = f.d``, ``c' = f.f - r^2`` the roots of
``a t^2 + 2 b' t + c' = 0`` are ``t = (-b' -+ sqrt(disc)) / a`` with
``disc = b'^2 - a c'``. Three formulations of that, each run in float32 or
float64 throughout:

``naive``
    the textbook quadratic formula (lecture 8; Shirley & Marschner,
    *Fundamentals of Computer Graphics*, 4.4.1).
``stable``
    the textbook discriminant with the cancellation-free root pair
    ``q = -(b' + sign(b') sqrt(disc))``, ``t0 = c'/q``, ``t1 = q/a``
    (Press et al., *Numerical Recipes*, 5.6).
``rtg``
    Ray Tracing Gems ch. 7 (Haines, Günther, Akenine-Möller 2019): the
    discriminant from the squared distance of the centre to the ray,
    ``disc = a (r^2 - |f - (b'/a) d|^2)``, which does not cancel for a distant
    sphere, with the q-form roots.

Every registered intersector, and every plugin, has the one contract of
:mod:`harness.entrants` (``intersect(origins, directions, centers, radii, tmin,
tmax) -> (t, index)``); the six here are the registry's ``numpy`` group.
Rays with a NaN or infinite component miss (every comparison with NaN is false).

One formula source, several backends. Each formulation below is written once,
over component arrays (``o = (ox, oy, oz)``, ``d = (dx, dy, dz)``) and a
backend namespace ``xp`` (:mod:`harness.custom.backends`: ``where``,
``sqrt``, ``minimum``, ``maximum``, ``inf``/``nan``, ``scalar``, ``full``,
plus the arithmetic operators and comparisons). :func:`sphere_hit` and
:func:`closest_hit` run the same lines on numpy (the intersectors registered
here) and on Dr.Jit (:mod:`harness.custom.drjit_backend`, where the loop over
the spheres traces one JIT kernel).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from harness.blocks import blocks
from harness.custom.backends import NUMPY_BACKENDS, ArrayBackend, NumpyBackend
from harness.entrants import Intersector
from harness.records import MISS

# --- the formulas, written once against the array interface -------------------------------------
# ``f``, ``d``: 3-tuples of component arrays; ``radius``, the centre's components: ``xp.scalar``s.

def _dot(x, y):
    # Explicit sums keep the arithmetic in the arrays' dtype and in a fixed order.
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def _quadratic_terms(f, d, radius) -> tuple:
    a = _dot(d, d)
    b_half = _dot(f, d)
    c = _dot(f, f) - radius * radius
    return a, b_half, c


def _textbook_discriminant(xp: ArrayBackend, a, b_half, c, f, d, radius):
    return b_half * b_half - a * c


def _rtg_discriminant(xp: ArrayBackend, a, b_half, c, f, d, radius):
    # |f - (b'/a) d| is the distance of the centre from the ray's line (RTG eq. 7.7).
    s = b_half / a
    closest = (f[0] - s * d[0], f[1] - s * d[1], f[2] - s * d[2])
    return a * (radius * radius - _dot(closest, closest))


def _textbook_roots(xp: ArrayBackend, a, b_half, c, disc):
    root = xp.sqrt(disc)
    return (-b_half - root) / a, (-b_half + root) / a


def _q_form_roots(xp: ArrayBackend, a, b_half, c, disc):
    root = xp.sqrt(disc)
    q = -(b_half + xp.where(b_half >= 0, root, -root))
    t_c = xp.where(q != 0, c / q, xp.scalar(0))  # q == 0 only when b' = disc = 0, so c' = 0: a double root at 0
    t_q = q / a
    return xp.minimum(t_c, t_q), xp.maximum(t_c, t_q)


@dataclass(frozen=True)
class Formulation:
    """One formulation of the quadratic: ``discriminant(xp, a, b', c', f, d, r)``
    and ``roots(xp, a, b', c', disc) -> (t_near, t_far)``, over component
    arrays and a backend ``xp`` (see the module docstring)."""

    name: str
    discriminant: Callable
    roots: Callable
    summary: str


FORMULATIONS = {
    f.name: f for f in (
        Formulation("naive", _textbook_discriminant, _textbook_roots,
                    "textbook quadratic formula (lecture 8)"),
        Formulation("stable", _textbook_discriminant, _q_form_roots,
                    "textbook discriminant, cancellation-free q-form roots"),
        Formulation("rtg", _rtg_discriminant, _q_form_roots,
                    "Ray Tracing Gems ch. 7 discriminant, q-form roots"),
    )
}

PRECISIONS = {"f32": np.float32, "f64": np.float64}


def sphere_hit(xp: ArrayBackend, formulation: Formulation, o, d, center, radius, tmin, tmax):
    """The lecture's ``ray_intersect(ray, sphere, tmin, tmax)`` on any backend:
    the smallest root in ``[tmin, tmax]`` per ray, ``xp.inf`` where there is none.

    ``o``, ``d``: 3-tuples of component arrays; ``center``: 3 backend scalars;
    ``radius``: a backend scalar; ``tmin``, ``tmax``: scalars or arrays.
    A negative or NaN discriminant is no hit whatever the backend does with
    the NaN roots it gives."""
    f = (o[0] - center[0], o[1] - center[1], o[2] - center[2])
    a, b_half, c = _quadratic_terms(f, d, radius)
    disc = formulation.discriminant(xp, a, b_half, c, f, d, radius)
    real = disc >= 0
    t0, t1 = formulation.roots(xp, a, b_half, c, xp.where(real, disc, xp.nan))
    return xp.where(real & (t0 >= tmin) & (t0 <= tmax), t0,
                    xp.where(real & (t1 >= tmin) & (t1 <= tmax), t1, xp.inf))


def usable_spheres(centers, radii) -> Iterator[tuple[int, np.ndarray, float]]:
    """``(k, centre, radius)`` of the spheres that can be hit: radius > 0, finite
    centre and radius (the others are never hit: the documented outcome)."""
    for k, (center, radius) in enumerate(zip(centers, radii)):
        if radius > 0 and np.isfinite(radius) and np.isfinite(center).all():
            yield k, center, radius


def closest_hit(xp: ArrayBackend, formulation: Formulation, o, d, spheres, n: int, tmin, tmax):
    """The lecture's brute-force ``find_intersection`` on any backend: every
    sphere of ``spheres`` (``(k, (cx, cy, cz), r)`` with backend scalars) in
    turn, searching up to the closest hit so far. On a tie the earlier sphere
    wins. Returns ``(t, index)``: ``xp.inf`` and ``MISS`` where nothing is hit.
    On Dr.Jit this Python loop traces one kernel for all the spheres, unrolled; above
    :data:`harness.custom.drjit_backend.UNROLLED_MAX_SPHERES` the backend runs the same lines in a
    symbolic loop instead (``looped_closest_hit``), with the same tie rule and the same bits."""
    closest_t = xp.full(n, xp.inf)
    closest_index = xp.full_index(n, MISS)
    t_limit = xp.full(n, tmax)
    for k, center, radius in spheres:
        t = sphere_hit(xp, formulation, o, d, center, radius, tmin, t_limit)
        closer = t < closest_t
        closest_t = xp.where(closer, t, closest_t)
        closest_index = xp.where(closer, xp.index(k), closest_index)
        t_limit = xp.minimum(t_limit, closest_t)
    return closest_t, closest_index


KERNEL_PARTS = ("terms", "discriminant", "roots")


def partial_kernel(xp: ArrayBackend, formulation: Formulation, o, d, spheres, part: str):
    """The arithmetic of :func:`closest_hit` up to ``part`` of :data:`KERNEL_PARTS`, one value per ray
    summed over ``spheres`` so that nothing is left out: ``terms`` (``f``, ``a``, ``b'``, ``c'``),
    ``discriminant``, ``roots`` (the square root and divisions). The hook ``harness bench`` times the parts
    of a Dr.Jit kernel with (what each adds to the kernel); it is not an intersector."""
    if part not in KERNEL_PARTS:
        raise ValueError(f"unknown kernel part {part!r} (parts: {', '.join(KERNEL_PARTS)})")
    total = None
    for _, center, radius in spheres:
        f = (o[0] - center[0], o[1] - center[1], o[2] - center[2])
        a, b_half, c = _quadratic_terms(f, d, radius)
        if part == "terms":
            value = a + b_half + c
        else:
            disc = formulation.discriminant(xp, a, b_half, c, f, d, radius)
            if part == "discriminant":
                value = disc
            else:
                real = disc >= 0
                t0, t1 = formulation.roots(xp, a, b_half, c, xp.where(real, disc, xp.nan))
                value = t0 + t1
        total = value if total is None else total + value
    return total


# --- the numpy backend: the registered intersectors ----------------------------------------------

def _numpy_backend(dtype) -> NumpyBackend:
    dtype = np.dtype(dtype)
    for backend in NUMPY_BACKENDS.values():
        if np.dtype(backend.dtype) == dtype:
            return backend
    return NumpyBackend(dtype)


def ray_intersect(origins, directions, center, radius, tmin, tmax, *,
                  formulation: Formulation, dtype=np.float32) -> np.ndarray:
    """The lecture's ``ray_intersect(ray, sphere, tmin, tmax)`` for many rays and one sphere.

    Returns the smallest root in ``[tmin, tmax]`` per ray (``tmax`` may be an
    array: the closest hit so far), ``inf`` where there is none. All arithmetic
    in ``dtype``.
    """
    xp = _numpy_backend(dtype)
    o, d = xp.components(origins), xp.components(directions)
    center = tuple(xp.scalar(x) for x in np.asarray(center, dtype=xp.dtype).reshape(3))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        t = sphere_hit(xp, formulation, o, d, center, xp.scalar(radius), tmin, tmax)
    return t.astype(xp.dtype, copy=False)


RAYS_PER_BLOCK = 1 << 15
"""Rays :func:`find_intersection` takes through the spheres at a time: the dozen temporaries a sphere makes of
a block stay in the cache. Measured on 2^17 rays (2 cores, best of 3): 2^15 at a time 2.0 to 3.5 times as fast
as all at once, from 1 to 1024 spheres, float32 and float64 alike; 2^14 and 2^13 no faster. Each ray's answer
is its own: the same bits whatever the block."""


def find_intersection(origins, directions, centers, radii, tmin, tmax, *,
                      formulation: Formulation, dtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """The lecture's brute-force ``find_intersection``: every sphere in turn,
    searching up to the closest hit so far. On a tie the earlier sphere wins.
    A sphere with radius <= 0 or a non-finite centre or radius is never hit
    (the documented outcome; the scene files refuse such spheres anyway).
    :data:`RAYS_PER_BLOCK` rays at a time."""
    xp = _numpy_backend(dtype)
    spheres = [(k, tuple(xp.scalar(x) for x in center), xp.scalar(radius))
               for k, center, radius in usable_spheres(centers, radii)]
    origins, directions = np.asarray(origins), np.asarray(directions)

    def at(limit, rows):  # a per-ray limit, or one for every ray
        return limit[rows] if np.ndim(limit) else limit

    parts = []
    for rows in blocks(len(origins), block=RAYS_PER_BLOCK):
        o, d = xp.components(origins[rows]), xp.components(directions[rows])
        with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
            parts.append(closest_hit(xp, formulation, o, d, spheres, len(o[0]), at(tmin, rows), at(tmax, rows)))
    if len(parts) == 1:
        return parts[0]
    return np.concatenate([t for t, _ in parts]), np.concatenate([index for _, index in parts])


def _make(formulation: Formulation, precision: str) -> Intersector:
    dtype = PRECISIONS[precision]

    def intersect(origins, directions, centers, radii, tmin, tmax):
        return find_intersection(origins, directions, centers, radii, tmin, tmax,
                                 formulation=formulation, dtype=dtype)

    name = f"{formulation.name}-{precision}"
    intersect.__name__ = intersect.__qualname__ = name.replace("-", "_")
    return Intersector(name, intersect, f"{formulation.summary}, {np.dtype(dtype).name}", kind="numpy",
                       precision=precision, handles_invalid=True)


INTERSECTORS: dict[str, Intersector] = {
    i.name: i for i in (_make(f, p) for f in FORMULATIONS.values() for p in PRECISIONS)
}
