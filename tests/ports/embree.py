"""Embree's sphere-point intersector (``SphereIntersector1``), as a plugin intersector, in float32.

Source
    Intel Embree, repository RenderKit/embree, snapshot commit
    93040c7a5c2c3831eac66a25517a6dba8e622683 (``kernels/geometry/sphere_intersector.h`` last
    changed by 8251272aaf36be42121a4d9c9858c16338c43b93; the same routine is in the indexed
    2c0bdb043de558c121df254e6bbf0ca3f1de6898 without the culling option):

    - ``kernels/geometry/sphere_intersector.h``: ``SphereIntersector1<M>::intersect`` (and the
      identical ``SphereIntersectorK<M,K>::intersect``), built with the default
      ``EMBREE_BACKFACE_CULLING_SPHERES=OFF`` (``CMakeLists.txt``), so back hits are reported;
    - ``kernels/geometry/intersector_epilog.h``: ``Intersect1EpilogM::operator()`` (no filter
      function: ``select_min`` of the valid lanes, then ``ray.tfar = hit.vt[i]``);
    - ``kernels/geometry/spherei_intersector.h``: ``SphereMiIntersector1::intersect`` (the leaf
      call that passes that epilog);
    - ``common/math/emath.h``: ``rcp(float)``; ``common/math/vec3fa.h``: ``dot(Vec3fx, Vec3fx)``;
      ``common/math/vec3.h``: ``dot(Vec3<T>, Vec3<T>) = madd(a.x,b.x,madd(a.y,b.y,a.z*b.z))``;
      ``common/simd/vfloat4_sse2.h``: ``madd`` = ``_mm_fmadd_ps`` under ``__AVX2__``;
    - ``kernels/common/scene_points.h``: ``Points::valid`` / ``buildBounds`` (which spheres the BVH
      builder keeps); ``common/math/constants.h``: ``FLT_LARGE = 1.844E18f``;
    - ``kernels/common/context.h``: ``enlargeRadiusToMinWidth`` (the identity unless a ray-query
      min-width factor is set, which it is not by default).

The routine, per sphere (``c`` centre, ``r`` radius, all float)::

    rd2 = rcp(dot(dir, dir));  c0 = c - org;  projC0 = dot(c0, dir) * rd2
    perp = c0 - projC0 * dir;  l2 = dot(perp, perp);  r2 = r * r
    valid if l2 <= r2;  td = sqrt((r2 - l2) * rd2)
    t_front = projC0 - td;  t_back = projC0 + td
    valid_front = tnear <= t_front <= tfar;  valid_back = tnear <= t_back <= tfar   (inclusive)
    t = valid_front ? t_front : t_back

and the epilog accepts it and sets ``ray.tfar = t`` (the shrinking tmax of the closest hit).

What was adapted, and why
    - Vectorized over rays with numpy; spheres are tested one at a time in index order, each
      with the closest-so-far as ``ray.tfar``, as the traversal does leaf by leaf. The BVH (its
      leaf order, its box culling) is not modelled; one sphere per call. The contract's
      ``tmin``/``tmax`` are ``ray.tnear()``/``ray.tfar``, rounded to float (``RTCRay`` holds
      floats). Exact tie: ``t <= ray.tfar`` is inclusive and the epilog overwrites, so in this
      one-sphere-per-call loop the later sphere (higher index) takes the hit. (Within one
      M-wide leaf ``select_min`` would pick the lowest lane.)
    - The single-ray path is modelled (``rtcIntersect1``: ``SphereIntersector1``, whose
      ``ray.dir`` is a scalar ``Vec3ff``, so ``rd2`` uses the scalar ``dot`` and ``rcp``). The
      packet path ``SphereIntersectorK`` computes ``rd2`` with the vector ``dot`` (FMA) and the
      vector ``rcp`` (``r + r*(1 - a*r)``); the rest is the same.
    - The "second hit" branch (``valid_second = valid_front & valid_back & t_back <= tfar``)
      exists for filter functions; without one it can only re-accept the same sphere at the same
      ``t`` (when ``td`` is 0), so it changes nothing and is left out.
    - Arithmetic is modelled on the AVX2 kernels (what an x86-64 CPU with AVX2 runs; Embree
      dispatches per ISA at run time): the per-lane ``Vec3vf<M>`` dot products are FMAs,
      ``fma(x, x', fma(y, y', z*z'))``, emulated here exactly (float64 product, round-to-odd sum,
      one rounding to float32); ``dot(ray.dir, ray.dir)`` is the scalar ``Vec3fx`` dot
      (``_mm_dp_ps`` / ``reduce_add``: ``(x*x + y*y) + z*z``, each step rounded); every other
      operation is one rounded float32 operation.
    - ``rcp`` is not a division: ``emath.h`` takes the hardware estimate ``_mm_rcp_ss``
      (relative error <= 1.5 * 2^-12) and one Newton step, ``r * fnmadd(r, a, 2)``. The estimate's
      table is implementation-specific (Intel and AMD differ), so it is modelled as 1/a rounded
      to 12 significant bits (within the documented bound), with the instruction's special cases
      (0 or a denormal gives inf, inf gives 0, results below 2^-126 flush to 0); the Newton step
      is Embree's, an exact FMA then a rounded multiply. So ``rd2`` is within a couple of ulps of
      ``1/a`` and not bit-identical to any one CPU; with ``RCP = "div"`` the module uses a true
      division instead (Embree's aarch64 vector path).
    - The BVH builder drops a sphere unless its centre and radius all lie strictly inside
      ``(-FLT_LARGE, FLT_LARGE)`` (NaN and inf fail) and ``radius >= 0`` (``Points::valid``), so
      such spheres are never hit; a zero radius is kept, and a ray whose ``l2`` rounds to exactly 0
      (aimed through the centre) hits it there. Rays are not validated
      (``EMBREE_IGNORE_INVALID_RAYS`` is OFF by default): NaN falls through the comparisons.
    - Floating-point environment: IEEE default (no FTZ/DAZ). Embree recommends that applications
      enable flush-to-zero and denormals-are-zero; that is the caller's choice and not modelled.
"""

from __future__ import annotations

import numpy as np

PRECISION = "f32"
EXPECTED = "pass"
WHY = ("Sound float32 code: the discriminant is r^2 minus the squared distance of the centre from the "
       "ray's line (no cancellation for distant spheres), both roots are tried with inclusive limits, "
       "and back hits are reported, so rays from inside find the far root.")
EXPECTED_STIFF = "pass"
"""The verdict of ``harness stiff`` (every family): every required float32 envelope (its float32_limits errors
at 1e-30, 1e-20 and beyond 1e18 lie outside them; zero radii are not claimed)."""
SOURCE = ("RenderKit/embree, kernels/geometry/sphere_intersector.h (SphereIntersector1::intersect) + "
          "kernels/geometry/intersector_epilog.h (Intersect1EpilogM), commit "
          "93040c7a5c2c3831eac66a25517a6dba8e622683")

RCP = "sse-avx2"          # "sse-avx2": _mm_rcp_ss model + Embree's Newton step; "div": 1.0f / a

F32 = np.float32
FLT_LARGE = F32(1.844e18)                     # common/math/constants.h
_TWO = F32(2.0)
_TINY = F32(np.finfo(np.float32).tiny)        # 2^-126


def _fma32(a, b, c):
    """Correctly rounded float32 ``a*b + c`` (one rounding), as ``_mm_fmadd_ps``."""
    p = a.astype(np.float64) * b.astype(np.float64)          # exact: 24 + 24 bits < 53
    c64 = np.asarray(c).astype(np.float64)
    s = p + c64
    bb = s - p                                                # TwoSum: e = (p + c) - s exactly
    e = (p - (s - bb)) + (c64 - bb)
    # Round to odd at 53 bits, then round to nearest at 24: no double-rounding error.
    even = (s.view(np.int64) & 1) == 0
    fix = (e != 0) & even & np.isfinite(s) & np.isfinite(e)
    s = np.where(fix, np.nextafter(s, np.where(e > 0, np.inf, -np.inf)), s)
    return s.astype(np.float32)


def _round_significand(x, bits):
    """Round float32 ``x`` to ``bits`` significant bits (to nearest, ties to even)."""
    m, ex = np.frexp(x.astype(np.float64))
    scale = float(2 ** bits)
    return np.ldexp(np.round(m * scale) / scale, ex).astype(np.float32)


def _rcp_ss(a):
    """A model of ``_mm_rcp_ss``: 12-bit reciprocal estimate with the instruction's special cases."""
    absa = np.abs(a)
    est = _round_significand(F32(1.0) / a, 12)
    est = np.where(absa < _TINY, np.copysign(F32(np.inf), a), est)       # 0 or denormal -> inf
    est = np.where(np.abs(est) < _TINY, np.copysign(F32(0.0), a), est)   # tiny results flush to 0
    est = np.where(np.isinf(a), np.copysign(F32(0.0), a), est)
    return np.where(np.isnan(a), a, est).astype(np.float32)


def rcp(a):
    """``embree::rcp(float)`` of ``common/math/emath.h``, AVX2 path: ``r * fnmadd(r, a, 2)``."""
    if RCP == "div":
        return (F32(1.0) / a).astype(np.float32)
    r = _rcp_ss(a)
    return (r * _fma32(-r, a, np.full_like(a, _TWO))).astype(np.float32)


def _dot_fma(a, b):
    """``dot(Vec3vf<M>, Vec3vf<M>)``: ``madd(a.x, b.x, madd(a.y, b.y, a.z*b.z))`` with FMA."""
    return _fma32(a[0], b[0], _fma32(a[1], b[1], a[2] * b[2]))


def intersect(origins, directions, centers, radii, tmin, tmax):
    """The contract of ``harness run --intersector``; see the module docstring."""
    org = np.asarray(origins, dtype=F32).reshape(-1, 3)
    dir_ = np.asarray(directions, dtype=F32).reshape(-1, 3)
    centers = np.asarray(centers, dtype=F32).reshape(-1, 3)
    radii = np.asarray(radii, dtype=F32).reshape(-1)
    n = len(org)
    ox, oy, oz = (np.ascontiguousarray(org[:, i]) for i in range(3))
    dx, dy, dz = (np.ascontiguousarray(dir_[:, i]) for i in range(3))
    tnear = F32(tmin)
    tfar = np.full(n, F32(tmax), dtype=F32)
    index = np.full(n, -1, dtype=np.int64)
    # Points::valid: isvalid4(x, y, z, r) and r >= 0; other spheres are not in the BVH.
    keep = np.all((np.column_stack([centers, radii]) > -FLT_LARGE)
                  & (np.column_stack([centers, radii]) < FLT_LARGE), axis=1) & ~(radii < F32(0.0))
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        rd2 = rcp((dx * dx + dy * dy) + dz * dz)            # rcp(dot(ray.dir, ray.dir)), scalar dot
        for k in np.flatnonzero(keep):
            cx, cy, cz = centers[k]
            radius = radii[k]
            c0 = (cx - ox, cy - oy, cz - oz)                  # center - ray_org
            projC0 = _dot_fma(c0, (dx, dy, dz)) * rd2
            perp = (c0[0] - projC0 * dx, c0[1] - projC0 * dy, c0[2] - projC0 * dz)
            l2 = _dot_fma(perp, perp)
            r2 = radius * radius
            valid = l2 <= r2
            td = np.sqrt((r2 - l2) * rd2)
            t_front = projC0 - td
            t_back = projC0 + td
            valid_front = valid & (tnear <= t_front) & (t_front <= tfar)
            valid_back = valid & (tnear <= t_back) & (t_back <= tfar)
            valid_first = valid_front | valid_back
            t_first = np.where(valid_front, t_front, t_back)
            tfar[valid_first] = t_first[valid_first]          # epilog: ray.tfar = hit.vt[i]
            index[valid_first] = k
    t = np.where(index >= 0, tfar, F32(np.inf)).astype(F32)
    return t, index
