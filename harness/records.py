"""The records that flow between the stages, shared by the custom renderer, the
Mitsuba reference and the store.

As in pbrt-v4, the geometric hit (which sphere, at which ``t``) is kept apart
from the surface record (point and normal) and from the shaded colour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MISS = -1
"""Sphere index of a ray that hits nothing."""

CORRECT, FALSE_HIT, FALSE_MISS, WRONG_SPHERE, WRONG_ROOT, NONFINITE, AMBIGUOUS, SILHOUETTE, OUT_OF_CONTRACT = range(9)
LABELS = ("correct", "false hit", "false miss", "wrong sphere", "wrong root", "non-finite", "ambiguous",
          "silhouette", "out of contract")
"""Per-ray verdicts of one entrant against the exact oracle, by code (:mod:`harness.compare.classify`
decides them; the stiff cells and the report count them)."""
ERRORS = (FALSE_HIT, FALSE_MISS, WRONG_SPHERE, WRONG_ROOT, NONFINITE, OUT_OF_CONTRACT)
"""The verdicts that are errors (``ambiguous`` and ``silhouette`` are not: the answer lies within the
band, or within the silhouette limit of a silhouette)."""


def t_precision(t) -> str:
    """The precision class an answer's ``t`` is judged in when its entrant declares none: float32 ``t`` is
    'f32', any other 'f64'."""
    return "f32" if np.asarray(t).dtype == np.float32 else "f64"


@dataclass(frozen=True)
class Query:
    """What an entrant is asked, in the intersector contract's terms (:mod:`harness.entrants`): rays
    (``origins``, ``directions``: float32 (N, 3), directions not normalized), spheres (``centers`` float32
    (M, 3), ``radii`` float32 (M,)) and the parametric interval ``[tmin, tmax]``. The scene comparison, the
    sweep and the stiff families all judge answers to one of these."""

    origins: np.ndarray
    directions: np.ndarray
    centers: np.ndarray
    radii: np.ndarray
    tmin: float
    tmax: float

    def __len__(self) -> int:
        return len(self.origins)

    def answer(self, intersector) -> "Hits":
        """``intersector``'s closest hits for this query (with its normals, where it returns them)."""
        args = (self.origins, self.directions, self.centers, self.radii, self.tmin, self.tmax)
        if hasattr(intersector, "answer"):
            t, index, normals = intersector.answer(*args)
        else:
            (t, index), normals = intersector(*args), None
        return Hits(np.asarray(t), np.asarray(index, dtype=np.int32),
                    None if normals is None else np.asarray(normals, dtype=np.float64))


@dataclass(frozen=True)
class Hits:
    """Closest hit per ray.

    ``t_param`` is the parametric distance along the ray's own, unnormalized
    direction (``p = o + t_param * d``), ``inf`` on a miss; ``index`` is the
    position of the hit sphere in the scene file, :data:`MISS` on a miss.
    """

    t_param: np.ndarray
    index: np.ndarray
    n_world: np.ndarray | None = None
    """(N, 3) the entrant's own outward normals at its hits, where it returns them (the contract's optional
    third array); None: the harness rebuilds them from ``t``."""

    @property
    def hit(self) -> np.ndarray:
        return self.index != MISS


@dataclass(frozen=True)
class Surface:
    """Hit point and outward unit normal per ray, world space; zero on a miss."""

    p_world: np.ndarray | None
    """None in a stored reference loaded for judging (:func:`harness.store.open_reference`): nothing reads it."""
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
    trace_log: object | None = field(default=None, compare=False, repr=False)
    """The shadow and secondary rays its shading pass traced, with their answers, where that pass recorded
    them (:class:`harness.custom.shade.TraceLog`: the custom renderer's deterministic numpy shading), so that
    the judge need not trace them again."""
