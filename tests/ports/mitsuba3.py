"""Mitsuba 3's sphere intersection, ported to numpy in float32, as a plugin intersector.

Source (read, then rewritten in numpy; no C++ copied):

* repository ``mitsuba-renderer/mitsuba3``, commit ``b45b0a930275114de0f8c34e8cf52775e176ca9a``
  (the newest stored snapshot, 2026-08-08);
* ``src/shapes/sphere.cpp``: ``Sphere::ray_intersect_preliminary_impl`` (the plane-shift version: the
  origin is first moved to the plane through the centre perpendicular to the ray);
* ``include/mitsuba/core/math.h``: ``math::solve_quadratic`` (the q-form: ``discrim = fmsub(b, b, 4 a c)``,
  ``temp = -0.5 (b + copysign(sqrt(discrim), b))``, roots ``temp / a`` and ``c / temp``, ordered with
  min/max; ``a == 0`` is the linear case ``-c / b``);
* ``include/mitsuba/core/ray.h``: ``Ray::operator()(t) = fmadd(d, t, o)``;
* ``src/render/embree.h``: ``embree_intersect_packet`` (how the CPU variants call the routine: Embree
  tnear = 0, ``maxt`` = Embree's current ``tfar``, which the routine's ``t`` replaces on a hit);
* Dr.Jit 1.5.0's ``include/drjit/array_router.h`` / ``array_base.h`` (as shipped in the ``drjit`` wheel
  here): ``dot`` and ``squared_norm`` of a 3-vector of packets are the fma chain
  ``fma(z, z', fma(y, y', x x'))``.

Precision: float32 throughout, as in the ``llvm_ad_*`` and ``cuda_*`` variants (``Value`` is
``float32_array_t`` when ``is_diff_v<Float>`` or CUDA). Every ``fmadd``/``fmsub`` of the source, and the
fma chains inside ``dot``/``squared_norm``, is a fused multiply-add here (the shipped ``sphere.so`` was
checked: its packet instantiations use ``vfmadd``/``vfmsub`` exactly there and nowhere else, so no extra
contraction). A float32 fma is emulated as follows: the product of two float32 numbers is exact in float64;
the float64 sum with the addend is rounded *to odd* (TwoSum gives the exact error, and an inexact sum with
an even last bit is moved one float64 ulp towards the error); rounding that once to float32 gives the
correctly rounded fma (53 >= 24 + 2 bits, so round-to-odd then round-to-nearest is a single correct
rounding). Everything else is a plain float32 operation.

The routine, per sphere (centre ``c``, radius ``r``) and ray (``o``, unit ``d``, ``maxt``)::

    l = o - c;  plane_t = dot(-l, d) / sqrt(squared_norm(d));  o' = fma(d, plane_t, o) - c
    A = squared_norm(d);  B = 2 dot(o', d);  C = squared_norm(o') - r*r
    (found, near, far) = solve_quadratic(A, B, C);  near += plane_t;  far += plane_t
    hit = found and (near <= maxt and far >= 0) and not (near < 0 and far > maxt)
    t = far if near < 0 else near

What was adapted, and why:

* **The contract's rays.** Mitsuba assumes unit-length directions: its plane shift divides ``dot(-l, d)``
  by ``|d|`` where a general direction needs ``|d|^2``. A Mitsuba renderer's rays are always normalized,
  so the port does what its sensors do, in float32: ``n = sqrt(squared_norm(d))`` (fma chain) and
  ``d_unit = d * (1 / n)`` (Dr.Jit's ``normalize`` is ``v * rsqrt(squared_norm(v))``; ``rsqrt`` is taken
  as ``1 / sqrt``, two roundings). Mitsuba has no tmin (its routine accepts ``t >= 0``), so the ray
  handed over starts at ``fma(d, tmin, o)`` (``Ray::operator()``, one rounding; exact for tmin = 0) and
  has ``maxt = (tmax - tmin) * n`` (float32; ``inf`` stays ``inf``). Mitsuba's distance ``t`` is
  converted back in float32: ``t_param = tmin + t / n``. Whether ``t_param`` lies in ``[tmin, tmax]`` is
  Mitsuba's decision (made in its own units) and is not re-checked. The harness's own ``mitsuba-llvm``
  entrant does the same conversions in float64 with one rounding each. Measured against that entrant
  (real Mitsuba 3.9.1, ``llvm_ad_rgb``): handed the entrant's float64-rounded rays, :func:`trace` gives
  bit-identical ``t`` and the same sphere on every ray tried (16,000 random rays at a unit sphere near
  and 1000 units away, 8 random spheres with tmin/tmax, 40,000 rays within 100 ulps of a silhouette);
  through this float32 adapter the sphere index still agrees on every random ray and differs on 2-15
  rays in 10,000 aimed within 100 ulps of the silhouette (all within 0.6 ulp of it), and ``t`` differs
  by a median of 1 ulp (max 9-12 ulps on random rays at one sphere, 99 with 8 spheres and tmin = 1e-3,
  up to ~1000 ulps on near-tangent rays, where the root is ill-conditioned).
* **Closest-hit traversal.** The spheres are visited in order (brute force, vectorized over rays), each
  with ``maxt`` = the closest distance found so far, which is what Embree's ``tfar`` is to the callback;
  a sphere whose ``t`` equals the current ``maxt`` replaces the earlier one (``near <= maxt``), as in the
  callback (Embree's BVH order can differ on exact ties).
* **Scene building.** A sphere with ``radius <= 0`` or a non-finite centre or radius is left out (never
  hit), as the harness's Mitsuba entrants leave it out of the Mitsuba scene; the radius is used as given
  (Mitsuba derives it back from a ``to_world`` scale, which can differ by an ulp for some radii).
* **Hit rule.** A hit is reported only with a finite ``t_param`` (the contract cannot express a hit
  without a distance); so ``index >= 0`` always comes with a finite ``t``, a miss with ``inf``. Rays with
  NaN or infinite components, or a zero direction, come out of the routine as misses on their own (NaN
  comparisons are false).
* Not ported: Embree's bounding-box culling (conservative for the spheres' boxes), ``ray_test``, the
  surface-interaction part.
"""

from __future__ import annotations

import numpy as np

PRECISION = "f32"
EXPECTED = "pass"
WHY = ("Mitsuba's plane-shifted q-form is sound float32 code: after moving the origin next to the sphere the "
       "discriminant no longer cancels; the harness judges it as float32, and on huge_ground_sphere "
       "against the sound float32 forms.")
EXPECTED_STIFF = "pass"
"""The verdict of ``harness stiff`` (every family): every required float32 envelope."""
SOURCE = ("mitsuba-renderer/mitsuba3, src/shapes/sphere.cpp (Sphere::ray_intersect_preliminary_impl) + "
          "include/mitsuba/core/math.h (math::solve_quadratic), commit b45b0a930275114de0f8c34e8cf52775e176ca9a")

F32 = np.float32


def fma32(a, b, c):
    """Correctly rounded float32 ``a * b + c`` (see the module docstring: exact float64 product, the sum
    rounded to odd in float64, one rounding to float32)."""
    a, b, c = (np.asarray(x, dtype=np.float32) for x in (a, b, c))
    p = a.astype(np.float64) * b.astype(np.float64)  # exact
    c64 = c.astype(np.float64)
    s = p + c64
    # TwoSum: p + c = s + e exactly (when s is finite).
    bv = s - p
    e = (p - (s - bv)) + (c64 - bv)
    bits = s.view(np.int64)
    fix = np.isfinite(s) & (e != 0) & ((bits & 1) == 0)
    s_odd = np.where(fix, np.nextafter(s, np.where(e > 0, np.inf, -np.inf)), s)
    return s_odd.astype(np.float32)


def _dot(ax, ay, az, bx, by, bz):
    """Dr.Jit's ``dot`` of two 3-vectors of float32 packets: ``fma(az, bz, fma(ay, by, ax * bx))``."""
    return fma32(az, bz, fma32(ay, by, ax * bx))


def solve_quadratic(a, b, c):
    """``math::solve_quadratic`` in float32: (found, x0, x1), x0 <= x1."""
    linear = a == F32(0)
    valid_linear = linear & (b != F32(0))
    x_lin = -c / b
    discrim = fma32(b, b, -((F32(4) * a) * c))  # fmsub(b, b, Scalar(4) * a * c)
    valid_quadratic = ~linear & (discrim >= F32(0))
    sqrt_discrim = np.sqrt(discrim)
    temp = F32(-0.5) * (b + np.copysign(sqrt_discrim, b))
    x0p = temp / a
    x1p = c / temp
    x0m = np.minimum(x0p, x1p)
    x1m = np.maximum(x0p, x1p)
    x0 = np.where(linear, x_lin, x0m)
    x1 = np.where(linear, x_lin, x1m)
    return valid_linear | valid_quadratic, x0, x1


def ray_intersect_preliminary(o, d, maxt, center, radius):
    """``Sphere::ray_intersect_preliminary_impl`` for one sphere, vectorized over rays.

    ``o``, ``d``: float32 (N, 3), ``d`` unit length (Mitsuba's assumption); ``maxt``: float32 (N,).
    Returns (active, t): the hit mask and Mitsuba's float32 distance ``t`` (``inf`` where not active)."""
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    cx, cy, cz = (F32(v) for v in center)
    r = F32(radius)
    # Plane through the centre, perpendicular to the ray.
    lx, ly, lz = ox - cx, oy - cy, oz - cz
    A = _dot(dx, dy, dz, dx, dy, dz)  # squared_norm(d)
    plane_t = _dot(-lx, -ly, -lz, dx, dy, dz) / np.sqrt(A)  # dot(-l, d) / norm(d)
    # New origin: ray(plane_t) - center, ray(t) = fmadd(d, t, o).
    px, py, pz = fma32(dx, plane_t, ox) - cx, fma32(dy, plane_t, oy) - cy, fma32(dz, plane_t, oz) - cz
    B = F32(2) * _dot(px, py, pz, dx, dy, dz)
    C = _dot(px, py, pz, px, py, pz) - r * r
    found, near_t, far_t = solve_quadratic(A, B, C)
    near_t = near_t + plane_t
    far_t = far_t + plane_t
    out_bounds = ~((near_t <= maxt) & (far_t >= F32(0)))  # NaN-aware, as in the source
    in_bounds = (near_t < F32(0)) & (far_t > maxt)
    active = found & ~out_bounds & ~in_bounds
    t = np.where(near_t < F32(0), far_t, near_t)
    return active, np.where(active, t, F32(np.inf)).astype(np.float32)


def trace(o, d, maxt, centers, radii):
    """Closest hit over all spheres, in order, each called with the closest distance so far as ``maxt``
    (what Embree's ``tfar`` is to the callback). Rays already in Mitsuba's form (unit ``d``, ``maxt`` in
    distance units). Returns (t_dist float32, index int32)."""
    n = len(o)
    best = np.asarray(maxt, dtype=np.float32).copy()
    t_hit = np.full(n, np.inf, dtype=np.float32)
    index = np.full(n, -1, dtype=np.int32)
    for k, (c, r) in enumerate(zip(centers, radii)):
        if not (np.isfinite(r) and r > 0 and np.all(np.isfinite(c))):
            continue  # left out of the scene, as the harness's Mitsuba entrants do
        active, t = ray_intersect_preliminary(o, d, best, c, r)
        best = np.where(active, t, best)
        t_hit = np.where(active, t, t_hit)
        index = np.where(active, np.int32(k), index)
    return t_hit, index


def intersect(origins, directions, centers, radii, tmin, tmax):
    """The plugin contract (see the harness README): float32 parametric ``t`` (inf on a miss), int32 index."""
    o = np.asarray(origins, dtype=np.float32).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float32).reshape(-1, 3)
    c = np.asarray(centers, dtype=np.float32).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float32).reshape(-1)
    n = len(o)
    if n == 0:
        return np.empty(0, dtype=np.float32), np.empty(0, dtype=np.int32)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        tmin32, tmax32 = F32(tmin), F32(tmax)
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
        norm = np.sqrt(_dot(dx, dy, dz, dx, dy, dz))  # float32 |d|
        d_unit = d * (F32(1) / norm)[:, None]  # as Mitsuba's sensors normalize: v * rsqrt(|v|^2)
        o_start = fma32(d, tmin32, o)  # Ray::operator()(tmin) = fmadd(d, tmin, o)
        maxt = (tmax32 - tmin32) * norm  # inf stays inf
        t_dist, index = trace(o_start, d_unit, maxt, c, r)
        t = tmin32 + t_dist / norm
        hit = (index >= 0) & np.isfinite(t)
    return np.where(hit, t, F32(np.inf)).astype(np.float32), np.where(hit, index, -1).astype(np.int32)
