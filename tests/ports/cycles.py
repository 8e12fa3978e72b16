"""Blender Cycles' point-cloud sphere test (``point_intersect_test``), as a plugin intersector, in float32.

Source
    Blender, repository blender/blender, ``intern/cycles/kernel/geom/point_intersect.h``, commit
    7ebe54021ae8d007056869e4a260f22ce7ac40be (the same routine, only includes and the
    ``make_float3``/``float4_to_float3`` spelling differing, at 00dcfdf916c69672210b006e62d966f1bc2fbeb7):

    - ``point_intersect_test`` (the sphere test) and ``point_intersect`` (which writes
      ``isect->t`` on a hit);
    - the closest-hit loop, ``intern/cycles/kernel/bvh/traversal.h`` (BVH2, commit
      489cba30e4f8b546e4ebec81700b845653265d7e): ``dir = bvh_clamp_direction(ray->D)``,
      ``isect->t = ray->tmax``, and every ``PRIMITIVE_POINT`` is tested with
      ``point_intersect(kg, isect, P, dir, tmin, isect->t, ...)``;
    - ``bvh_clamp_direction`` (``intern/cycles/kernel/geom/object.h``, commit
      c58e695f2107c287dd1a093fd03195471feb7347): a direction component
      with ``|x| <= 8.271806E-25f`` becomes ``copysignf(8.271806E-25f, x)``;
    - which points the BVH2 builder keeps: ``BVHBuild::add_reference_points``
      (``intern/cycles/bvh/build.cpp``, commit 7e55dfcf271dd1786baddbe35421b470250fb054),
      ``PointCloud::Point::bounds_grow`` (``bounds.grow(P, radius)``) and ``BoundBox::valid``
      (``intern/cycles/util/boundbox.h``: ``min <= max`` per axis and all finite).

The routine (``c`` centre, ``r`` radius, all float)::

    rd2 = 1.0f / dot(D, D);  c0 = c - P;  projC0 = dot(c0, D) * rd2
    perp = c0 - projC0 * D;  l2 = dot(perp, perp);  r2 = r * r
    if (!(l2 <= r2)) miss;  td = sqrt((r2 - l2) * rd2);  t_front = projC0 - td
    hit iff ray_tmin <= t_front && t_front <= ray_tmax   (inclusive)

``/* Always back-face culling for now. */``: the back root ``projC0 + td`` sits in an ``#if 0``
block, so only the front root is ever reported and a ray that starts inside a sphere (its front
root is behind it) misses that sphere. That is the routine's documented behaviour, and why this
port is expected to fail a harness that asks for the far root from inside.

What was adapted, and why
    - Vectorized over rays with numpy; the points are tested one at a time in index order with
      ``ray_tmax`` = the closest-so-far (``isect->t``), as the traversal does leaf by leaf; the
      BVH itself (node order, box culling) is not modelled. The contract's ``tmin``/``tmax`` are
      ``ray->tmin``/``ray->tmax``, rounded to float. Exact tie: ``t_front <= ray_tmax`` is
      inclusive and ``isect->t`` is overwritten, so the later point (higher index) takes the hit.
    - The direction is clamped with ``bvh_clamp_direction`` first, as the traversal does, and the
      returned ``t`` is along the clamped direction (what Cycles reports). The clamp changes only
      components of magnitude <= 8.3e-25 (an exact 0 becomes +8.3e-25), and also a NaN component:
      ``fabsf(NaN) > ooeps`` is false, so it becomes ``copysignf(ooeps, NaN)``, a tiny finite value,
      and such a ray can hit (the stiff ``invalid`` family's NaN-direction kind shows it).
    - ``rd2`` is a true division (``1.0f / dot``), not an estimate. The arithmetic is modelled on
      the CPU kernel's SSE ``float3`` (``dot`` = ``_mm_dp_ps``, ``(x*x' + y*y') + z*z'``) or the
      scalar fallback, which agree: every operation is one rounded float32 operation, no FMA
      contraction. (A GPU build may contract ``a*b + c`` into FMAs and differ in the last bits.)
    - The builder keeps a point only if ``c - r <= c + r`` on every axis and all six bounds are
      finite (float32): a negative or NaN radius, or a non-finite centre, drops it (never hit); a
      zero radius is kept, and a ray whose ``l2`` rounds to 0 hits it at its centre.
    - Only ``t`` and the point index are returned; ``isect->prim`` is the index. A miss is
      ``t = inf``, index ``-1``.
"""

from __future__ import annotations

import numpy as np

PRECISION = "f32"
EXPECTED = "fail"
WHY = ("Front faces only ('Always back-face culling for now'): the far root is never reported, so a "
       "ray starting inside a sphere misses it (camera_inside_sphere and the stiff `inside` family).")
EXPECTED_STIFF = "fail"
"""The verdict of ``harness stiff`` (every family): outside the inside, spawn_inward and tmin_end envelopes: no
far root, ever."""
SOURCE = ("blender/blender, intern/cycles/kernel/geom/point_intersect.h (point_intersect_test) + "
          "intern/cycles/kernel/bvh/traversal.h (closest-hit loop), commit "
          "7ebe54021ae8d007056869e4a260f22ce7ac40be")

F32 = np.float32
OOEPS = F32(8.271806e-25)                     # bvh_clamp_direction


def _dot(a, b):
    # float3 dot: a.x*b.x + a.y*b.y + a.z*b.z (SSE4.1 _mm_dp_ps sums in the same order).
    return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]


def _clamp_direction(x):
    return np.where(np.abs(x) > OOEPS, x, np.copysign(OOEPS, x)).astype(F32)


def intersect(origins, directions, centers, radii, tmin, tmax):
    """The contract of ``harness run --intersector``; see the module docstring."""
    org = np.asarray(origins, dtype=F32).reshape(-1, 3)
    dir_ = np.asarray(directions, dtype=F32).reshape(-1, 3)
    centers = np.asarray(centers, dtype=F32).reshape(-1, 3)
    radii = np.asarray(radii, dtype=F32).reshape(-1)
    n = len(org)
    px, py, pz = (np.ascontiguousarray(org[:, i]) for i in range(3))
    D = tuple(_clamp_direction(np.ascontiguousarray(dir_[:, i])) for i in range(3))
    ray_tmin = F32(tmin)
    isect_t = np.full(n, F32(tmax), dtype=F32)       # isect->t = ray->tmax
    index = np.full(n, -1, dtype=np.int64)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        # add_reference_points: bounds.grow(P, radius) from BoundBox::empty, kept if bounds.valid().
        # ccl::min/max are _mm_min_ps/_mm_max_ps(pt, bound): a NaN operand yields the bound.
        lo = centers - radii[:, None]
        hi = centers + radii[:, None]
        big = F32(np.finfo(np.float32).max)
        lo = np.where(lo < big, lo, big)
        hi = np.where(hi > -big, hi, -big)
        keep = np.all((lo <= hi) & np.isfinite(lo) & np.isfinite(hi), axis=1)
        rd2 = F32(1.0) / _dot(D, D)
        for k in np.flatnonzero(keep):
            cx, cy, cz = centers[k]
            radius = radii[k]
            c0 = (cx - px, cy - py, cz - pz)
            projC0 = _dot(c0, D) * rd2
            perp = (c0[0] - projC0 * D[0], c0[1] - projC0 * D[1], c0[2] - projC0 * D[2])
            l2 = _dot(perp, perp)
            r2 = radius * radius
            valid = l2 <= r2                               # if (!(l2 <= r2)) return false
            td = np.sqrt((r2 - l2) * rd2)
            t_front = projC0 - td
            valid_front = valid & (ray_tmin <= t_front) & (t_front <= isect_t)
            # Always back-face culling for now: the t_back branch is compiled out (#if 0).
            isect_t[valid_front] = t_front[valid_front]
            index[valid_front] = k
    t = np.where(index >= 0, isect_t, F32(np.inf)).astype(F32)
    return t, index
