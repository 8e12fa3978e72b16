"""Plugin intersectors used by the tests: one correct, several broken."""

import numpy as np

from harness.custom.intersect import INTERSECTORS


def correct(origins, directions, centers, radii, tmin, tmax):
    return INTERSECTORS["rtg-f64"](origins, directions, centers, radii, tmin, tmax)


def far_root(origins, directions, centers, radii, tmin, tmax):
    """Returns the far root of the closest sphere instead of the near one."""
    o = origins.astype(np.float64)
    d = directions.astype(np.float64)
    best_t = np.full(len(o), np.inf)
    best_i = np.full(len(o), -1)
    for k, (c, r) in enumerate(zip(centers.astype(np.float64), radii.astype(np.float64))):
        if not r > 0:
            continue
        f = o - c
        a = np.einsum("ij,ij->i", d, d)
        b = np.einsum("ij,ij->i", f, d)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            disc = b * b - a * (np.einsum("ij,ij->i", f, f) - r * r)
            t = (-b + np.sqrt(disc)) / a
        ok = (disc >= 0) & (t >= tmin) & (t <= tmax) & (t < best_t)
        best_t[ok], best_i[ok] = t[ok], k
    return best_t, best_i


def wrong_shape(origins, directions, centers, radii, tmin, tmax):
    return np.zeros(len(origins) + 1), np.zeros(len(origins) + 1, dtype=np.int64)


def wrong_dtype(origins, directions, centers, radii, tmin, tmax):
    return np.zeros(len(origins)), np.zeros(len(origins))


def raises(origins, directions, centers, radii, tmin, tmax):
    raise ValueError("boom")


def nan_t(origins, directions, centers, radii, tmin, tmax):
    t, index = correct(origins, directions, centers, radii, tmin, tmax)
    return np.where(index >= 0, np.nan, t), index


not_callable = 3


def ignores_tmax(origins, directions, centers, radii, tmin, tmax):
    """The closest hit beyond ``tmax`` too: right on primary rays (``tmax`` is inf there), wrong on shadow rays
    toward a point light with something behind it (occluder_behind_light)."""
    return correct(origins, directions, centers, radii, tmin, np.inf)
