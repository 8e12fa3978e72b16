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

Every registered intersector, and every plugin, has one contract::

    intersect(origins, directions, centers, radii, tmin, tmax) -> (t, index)

``origins``/``directions`` float32 (N, 3), ``centers`` float32 (M, 3),
``radii`` float32 (M,), ``tmin``/``tmax`` Python floats; ``t`` (N,) parametric
distances (``inf`` on a miss) and ``index`` (N,) sphere indices (-1 on a miss).
Rays with a NaN or infinite component miss (every comparison with NaN is false).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from harness.records import MISS

IntersectFn = Callable[..., tuple[np.ndarray, np.ndarray]]


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    # Explicit sums keep the arithmetic in the arrays' dtype and in a fixed order.
    return x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1] + x[:, 2] * y[:, 2]


def _quadratic_terms(f: np.ndarray, d: np.ndarray, radius) -> tuple:
    a = _dot(d, d)
    b_half = _dot(f, d)
    c = _dot(f, f) - radius * radius
    return a, b_half, c


def _textbook_discriminant(a, b_half, c, f, d, radius):
    return b_half * b_half - a * c


def _rtg_discriminant(a, b_half, c, f, d, radius):
    # |f - (b'/a) d| is the distance of the centre from the ray's line (RTG eq. 7.7).
    closest = f - (b_half / a)[:, None] * d
    return a * (radius * radius - _dot(closest, closest))


def _textbook_roots(a, b_half, c, disc):
    root = np.sqrt(disc)
    return (-b_half - root) / a, (-b_half + root) / a


def _q_form_roots(a, b_half, c, disc):
    root = np.sqrt(disc)
    q = -(b_half + np.where(b_half >= 0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_c = np.where(q != 0, c / q, 0)  # q == 0 only when b' = disc = 0, so c' = 0: a double root at 0
        t_q = q / a
    return np.minimum(t_c, t_q), np.maximum(t_c, t_q)


@dataclass(frozen=True)
class Formulation:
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


def ray_intersect(origins, directions, center, radius, tmin, tmax, *,
                  formulation: Formulation, dtype=np.float32) -> np.ndarray:
    """The lecture's ``ray_intersect(ray, sphere, tmin, tmax)`` for many rays and one sphere.

    Returns the smallest root in ``[tmin, tmax]`` per ray (``tmax`` may be an
    array: the closest hit so far), ``inf`` where there is none. All arithmetic
    in ``dtype``.
    """
    o = np.asarray(origins, dtype=dtype)
    d = np.asarray(directions, dtype=dtype)
    c_sphere = np.asarray(center, dtype=dtype)
    radius = dtype(radius)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):
        f = o - c_sphere
        a, b_half, c = _quadratic_terms(f, d, radius)
        disc = formulation.discriminant(a, b_half, c, f, d, radius)
        t0, t1 = formulation.roots(a, b_half, c, np.where(disc >= 0, disc, np.nan))
    inf = dtype(np.inf)
    t = np.where((t0 >= tmin) & (t0 <= tmax), t0, np.where((t1 >= tmin) & (t1 <= tmax), t1, inf))
    return t.astype(dtype, copy=False)


def find_intersection(origins, directions, centers, radii, tmin, tmax, *,
                      formulation: Formulation, dtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """The lecture's brute-force ``find_intersection``: every sphere in turn,
    searching up to the closest hit so far. On a tie the earlier sphere wins.
    A sphere with radius <= 0 or a non-finite centre or radius is never hit
    (the documented outcome; the scene files refuse such spheres anyway)."""
    n = len(origins)
    closest_t = np.full(n, np.inf, dtype=dtype)
    closest_index = np.full(n, MISS, dtype=np.int32)
    t_limit = np.full(n, tmax, dtype=dtype)
    for k, (center, radius) in enumerate(zip(centers, radii)):
        if not (radius > 0 and np.isfinite(radius) and np.isfinite(center).all()):
            continue
        t = ray_intersect(origins, directions, center, radius, tmin, t_limit,
                          formulation=formulation, dtype=dtype)
        closer = t < closest_t
        closest_t = np.where(closer, t, closest_t)
        closest_index[closer] = k
        t_limit = np.minimum(t_limit, closest_t)
    return closest_t, closest_index


@dataclass(frozen=True)
class Intersector:
    """A named intersector with the plugin contract (see the module docstring)."""

    name: str
    function: IntersectFn
    summary: str

    def __call__(self, origins, directions, centers, radii, tmin, tmax):
        return self.function(origins, directions, centers, radii, tmin, tmax)


def _make(formulation: Formulation, precision: str) -> Intersector:
    dtype = PRECISIONS[precision]

    def intersect(origins, directions, centers, radii, tmin, tmax):
        return find_intersection(origins, directions, centers, radii, tmin, tmax,
                                 formulation=formulation, dtype=dtype)

    name = f"{formulation.name}-{precision}"
    intersect.__name__ = intersect.__qualname__ = name.replace("-", "_")
    return Intersector(name, intersect, f"{formulation.summary}, {np.dtype(dtype).name}")


INTERSECTORS: dict[str, Intersector] = {
    i.name: i for i in (_make(f, p) for f in FORMULATIONS.values() for p in PRECISIONS)
}
DEFAULT_INTERSECTOR = "rtg-f32"
