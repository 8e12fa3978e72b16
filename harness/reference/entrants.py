"""Mitsuba 3 as intersector *entrants*: ``scene.ray_intersect`` behind exactly the
project's intersector contract (see :mod:`harness.entrants`)::

    intersect(origins, directions, centers, radii, tmin, tmax) -> (t, index)

so that Mitsuba's own accuracy can be measured by the same rules as the custom
intersectors. ``t`` is float32 (Mitsuba's ``t`` is float32 in these variants),
parametric along the *given* direction, ``inf`` on a miss; ``index`` is int32,
:data:`~harness.records.MISS` (-1) on a miss.

Entrants (:data:`MITSUBA_ENTRANTS`):

``mitsuba-scalar``
    ``scalar_rgb``, one ``scene.ray_intersect`` per ray in a Python loop
    (scalar variants take one ray); normalized directions.
``mitsuba-llvm``
    ``llvm_ad_rgb``, all rays in one vectorized call; normalized directions.
``mitsuba-llvm-raw``
    ``llvm_ad_rgb`` with the directions handed over *unnormalized*, as given,
    and Mitsuba's ``t`` read as parametric. Mitsuba assumes unit directions:
    its sphere test first moves the origin to the plane through the centre,
    by ``-dot(o - c, d)`` along ``d`` (a projection that divides by ``|d|``
    where it should divide by ``|d|^2``), so with ``|d|`` far from 1 the
    moved origin lands far from the sphere and float32 cancellation ruins the
    answer. This entrant shows what that assumption costs; it is not a
    reference. Measured on a unit sphere 1000 units away with ``|d| = 1000``:
    61 % of hit/miss answers wrong, relative ``t`` error median 0.12 on the
    rays both call hits (``|d| = 10``: 34 % and 1e-3; ``|d| = 1``: exact).

How a ray is handed over (Mitsuba rays cover ``[0, maxt]``; there is no tmin):

* origin ``o + tmin d``, computed in float64 and rounded to float32;
* direction ``d / |d|`` (``|d|`` and the quotient in float64, rounded to
  float32), or ``d`` itself for the raw entrant;
* ``maxt = (tmax - tmin) |d|`` (raw: ``tmax - tmin``), in float64 and rounded
  to float32; ``inf`` stays ``inf``;
* back: ``t_param = tmin + t_dist / |d|`` (raw: ``tmin + t_mitsuba``), in
  float64, then rounded to float32. Whether the result lies in
  ``[tmin, tmax]`` is Mitsuba's decision (it compares in float32 against the
  rounded ``maxt``) and is not re-checked here.

Which sphere was hit comes from shape identity, as in
:mod:`harness.reference.render`: sphere ``k`` is the shape with id
``sphere_{k:03d}`` (the hit shape's registry id looked up in one pass in the
JIT variant, :func:`harness.reference.render.sphere_indices`; ``si.shape.id()``
in the scalar one). The Mitsuba scene is built with
``mi.load_dict`` and cached per (variant, centres, radii), so repeated calls
with the same spheres do not reload it, and switching variants back and forth
keeps each variant's scenes. The Mitsuba variant that was active before a
call is active again after it.

Measured with Mitsuba 3.9.1 / Dr.Jit 1.5.0 (``tests/test_entrants.py`` keeps
these facts checked):

* **Spheres Mitsuba cannot represent.** The ``sphere`` plugin refuses nothing
  on load: ``radius < 0`` silently becomes a sphere of radius ``|r|`` (it is
  hit), ``radius = 0``, a NaN or infinite radius, and a NaN or infinite
  centre load (some with a "non-uniform scaling" warning) and are never hit.
  Here a sphere with ``radius <= 0`` or a non-finite centre or radius is left
  out of the Mitsuba scene, so ``index`` never points at it; with no valid
  sphere the scene is empty and every ray misses. Positive radii are passed
  as they are: Mitsuba derives the radius back from its ``to_world`` matrix,
  so a radius whose square under- or overflows float32 (below about 1e-19 or
  above about 1.8e19) is misrepresented by Mitsuba, and that is measured, not
  hidden.
* **Degenerate rays.** A NaN or infinite component in the origin or the
  direction, a zero direction (``d / |d|`` is NaN), and a NaN ``maxt`` all
  come back from Mitsuba, in both variants, as misses (``t = inf``, no
  shape). Nothing is done to such rays before handing them over; they miss
  because Mitsuba says so.
* **Hit rule.** A ray is reported as a hit when Mitsuba's ``si.is_valid()``
  holds, its shape is one of the scene's spheres, and the converted float32
  ``t`` is finite. ``is_valid()`` is ``t != inf``, so a NaN ``t`` would count
  as valid; it was never observed, and it (or a hit whose parametric ``t``
  overflows float32, e.g. ``|d|`` ~ 1e-45) is reported as a miss, since the
  contract cannot express a hit without a distance. So ``index >= 0`` always
  comes with a finite ``t``, and a miss always with ``t = inf``.
* An origin inside a sphere returns the far root; an origin exactly on the
  surface hits at ``t_dist = 0``.
* Speed: ``mitsuba-llvm`` traces 1e5 rays against four spheres in about
  30 ms once compiled (2 cores), plus about 60 ms when another variant was
  active (``mi.set_variant`` there and back); ``mitsuba-scalar`` about 2 us
  a ray.
* No rays (``N = 0``) returns empty arrays without calling Mitsuba: a
  zero-sized Dr.Jit array makes Dr.Jit 1.5 abort the whole process.

``llvm_ad_rgb`` needs a libLLVM that Dr.Jit can use (:mod:`harness.llvm`);
without one, calling a llvm entrant raises :class:`~harness.errors.InputError`
with a one-line reason.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Callable

import numpy as np

from harness import llvm
from harness.entrants import Intersector
from harness.errors import InputError
from harness.records import MISS
from harness.reference.mitsuba_env import load_mitsuba
from harness.reference.render import registry_ids, sphere_indices
from harness.reference.scene_spec import SPHERE_ID, sphere_index_of

SCALAR_VARIANT = "scalar_rgb"
LLVM_VARIANT = "llvm_ad_rgb"

_SCENE_CACHE_SIZE = 16
_scene_cache: OrderedDict = OrderedDict()
"""(variant, centres bytes, radii bytes) -> (Mitsuba scene, its shapes, their sphere indices)."""


# --- Mitsuba, the variant, the scene ---------------------------------------------------------

def _llvm_unavailable_reason() -> str | None:
    if llvm.configure() is None:
        return (f"{LLVM_VARIANT} needs a libLLVM >= {llvm.MIN_VERSION} for Dr.Jit and none was found "
                f"(install {llvm.APT_PACKAGE}, or set DRJIT_LIBLLVM_PATH)")
    import drjit as dr  # deferred: after llvm.configure()

    if not dr.has_backend(dr.JitBackend.LLVM):
        return f"{LLVM_VARIANT}: Dr.Jit's LLVM backend did not initialize (DRJIT_LIBLLVM_PATH set too late?)"
    return None


def activate_variant(name: str, variant: str):
    """Mitsuba with ``variant`` active, and the variant that was active before (or None)."""
    if variant.startswith("llvm"):
        reason = _llvm_unavailable_reason()
        if reason is not None:
            raise InputError(f"{name}: {reason}")
    llvm.configure()
    import mitsuba as mi  # deferred: Dr.Jit must see DRJIT_LIBLLVM_PATH first

    previous = mi.variant()
    if previous == variant:
        return mi, previous
    try:
        return load_mitsuba(variant), previous
    except InputError as e:
        raise InputError(f"{name}: {e}") from None


def restore_variant(mi, previous: str | None) -> None:
    """Make ``previous`` (from :func:`activate_variant`) the active variant again."""
    if previous is not None and mi.variant() != previous:
        mi.set_variant(previous)


def representable_spheres(centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Boolean mask of the spheres handed to Mitsuba: finite centre and radius, radius > 0."""
    return np.isfinite(centers).all(axis=1) & np.isfinite(radii) & (radii > 0)


def sphere_scene(mi, variant: str, centers: np.ndarray, radii: np.ndarray):
    """Mitsuba's scene of the representable spheres (ids ``sphere_{k:03d}``) in ``variant`` (active), its
    shapes and their sphere indices; cached per (variant, centres, radii). ``harness bench`` times Mitsuba
    on these scenes too."""
    key = (variant, centers.tobytes(), radii.tobytes())
    cached = _scene_cache.get(key)
    if cached is not None:
        _scene_cache.move_to_end(key)
        return cached
    spec: dict = {"type": "scene"}
    for k in np.flatnonzero(representable_spheres(centers, radii)):
        spec[SPHERE_ID.format(int(k))] = {
            "type": "sphere",
            "center": [float(x) for x in centers[k]],  # float32 values, exactly
            "radius": float(radii[k]),
        }
    logger = mi.logger()
    level = logger.log_level()
    # Spheres at the float32 limits make Mitsuba warn ("non-uniform scaling"); what it
    # then answers is what the stiff families measure, so the warning is noise here.
    logger.set_log_level(mi.LogLevel.Error)
    try:
        mi_scene = mi.load_dict(spec)
    finally:
        logger.set_log_level(level)
    shapes = list(mi_scene.shapes())
    entry = (mi_scene, shapes, [sphere_index_of(s.id()) for s in shapes])
    _scene_cache[key] = entry
    while len(_scene_cache) > _SCENE_CACHE_SIZE:
        _scene_cache.popitem(last=False)
    return entry


def clear_scene_cache() -> None:
    _scene_cache.clear()


# --- rays in, hits out ------------------------------------------------------------------------

def _as_rays(name: str, origins, directions) -> tuple[np.ndarray, np.ndarray]:
    o = np.asarray(origins, dtype=np.float32)
    d = np.asarray(directions, dtype=np.float32)
    if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
        raise InputError(f"{name}: origins and directions must both be (N, 3), got {o.shape} and {d.shape}")
    return o, d


def _as_spheres(name: str, centers, radii) -> tuple[np.ndarray, np.ndarray]:
    c = np.ascontiguousarray(np.asarray(centers, dtype=np.float32).reshape(-1, 3))
    r = np.ascontiguousarray(np.asarray(radii, dtype=np.float32).reshape(-1))
    if len(c) != len(r):
        raise InputError(f"{name}: {len(c)} centers but {len(r)} radii")
    return c, r


def _hand_over(o: np.ndarray, d: np.ndarray, tmin: float, tmax: float, normalize: bool):
    """Origin, direction and maxt for Mitsuba (float32), and the length that converts t back."""
    d64 = d.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        start = (o.astype(np.float64) + tmin * d64).astype(np.float32)
        if normalize:
            length = np.sqrt(d64[:, 0] ** 2 + d64[:, 1] ** 2 + d64[:, 2] ** 2)
            direction = (d64 / length[:, None]).astype(np.float32)
            maxt = ((tmax - tmin) * length).astype(np.float32)
        else:
            length = np.ones(len(d))
            direction = d
            maxt = np.full(len(d), tmax - tmin).astype(np.float32)
    return start, direction, maxt, length


def _convert_back(valid: np.ndarray, index: np.ndarray, t_dist: np.ndarray, length: np.ndarray, tmin: float):
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        t = (tmin + t_dist.astype(np.float64) / length).astype(np.float32)
    hit = valid & (index != MISS) & np.isfinite(t)
    t = np.where(hit, t, np.float32(np.inf)).astype(np.float32)
    index = np.where(hit, index, MISS).astype(np.int32)
    return t, index


def _trace_llvm(mi, shapes, shape_index, mi_scene, start, direction, maxt):
    import drjit as dr

    ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.ascontiguousarray(x)) for x in start.T)),
                   mi.Vector3f(*(mi.Float(np.ascontiguousarray(x)) for x in direction.T)))
    ray.maxt = mi.Float(maxt)
    si = mi_scene.ray_intersect(ray)
    valid, hit_ids, t_dist = si.is_valid(), registry_ids(mi, si.shape), mi.Float(si.t)
    dr.eval(valid, hit_ids, t_dist)  # one kernel for all three
    index = sphere_indices(mi, np.array(hit_ids), shapes, shape_index)
    return np.array(valid, dtype=bool), index, np.array(t_dist, dtype=np.float32)


def _trace_scalar(mi, shapes, shape_index, mi_scene, start, direction, maxt):
    count = len(start)
    valid = np.zeros(count, dtype=bool)
    index = np.full(count, MISS, dtype=np.int32)
    t_dist = np.full(count, np.inf, dtype=np.float32)
    by_id = {s.id(): k for s, k in zip(shapes, shape_index)}
    point, vector, ray_type = mi.Point3f, mi.Vector3f, mi.Ray3f
    for i, (p, v, m) in enumerate(zip(start.tolist(), direction.tolist(), maxt.tolist())):
        ray = ray_type(point(*p), vector(*v))
        ray.maxt = m
        si = mi_scene.ray_intersect(ray)
        if si.is_valid():
            valid[i], t_dist[i] = True, si.t
            index[i] = by_id.get(si.shape.id(), MISS) if si.shape is not None else MISS
    return valid, index, t_dist


def _make(name: str, variant: str, normalize: bool, summary: str) -> Intersector:
    trace: Callable = _trace_scalar if variant.startswith("scalar") else _trace_llvm

    def intersect(origins, directions, centers, radii, tmin, tmax):
        o, d = _as_rays(name, origins, directions)
        c, r = _as_spheres(name, centers, radii)
        tmin, tmax = float(tmin), float(tmax)
        mi, previous = activate_variant(name, variant)
        try:
            if len(o) == 0:  # a zero-sized Dr.Jit array aborts the process
                return np.zeros(0, dtype=np.float32), np.zeros(0, dtype=np.int32)
            mi_scene, shapes, shape_index = sphere_scene(mi, variant, c, r)
            start, direction, maxt, length = _hand_over(o, d, tmin, tmax, normalize)
            valid, index, t_dist = trace(mi, shapes, shape_index, mi_scene, start, direction, maxt)
        finally:
            restore_variant(mi, previous)
        return _convert_back(valid, index, t_dist, length, tmin)

    intersect.__name__ = intersect.__qualname__ = name.replace("-", "_")
    intersect.__doc__ = f"{summary} (see harness.reference.entrants)."
    return Intersector(name, intersect, summary, kind="mitsuba", precision="f32", handles_invalid=True)


MITSUBA_ENTRANTS: dict[str, Intersector] = {
    i.name: i for i in (
        _make("mitsuba-scalar", SCALAR_VARIANT, True,
              "Mitsuba 3 scalar_rgb scene.ray_intersect, one ray at a time, normalized directions"),
        _make("mitsuba-llvm", LLVM_VARIANT, True,
              "Mitsuba 3 llvm_ad_rgb scene.ray_intersect, vectorized, normalized directions"),
        _make("mitsuba-llvm-raw", LLVM_VARIANT, False,
              "Mitsuba 3 llvm_ad_rgb scene.ray_intersect on the unnormalized directions as given "
              "(shows the cost of Mitsuba's unit-length assumption)"),
    )
}
