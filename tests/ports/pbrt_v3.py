"""pbrt-v3's sphere intersection with its ``EFloat`` error bounds, ported to numpy in float32, as a plugin
intersector.

Source (read, then rewritten in numpy; no C++ copied):

* repository ``mmp/pbrt-v3``, commit ``13d871faae88233b327d04cda24022b8bb0093ee`` (the newest stored
  snapshot, 2023-09-03; ``src/shapes/sphere.cpp`` last changed in ``3e0b2a78`` (2018-12-12) and
  ``src/core/efloat.h`` in ``62b97640`` (2019-10-12), both before the snapshot);
* ``src/shapes/sphere.cpp``: ``Sphere::Intersect`` (full version, with the ``SurfaceInteraction``; only
  its ``t`` part matters here);
* ``src/core/efloat.h``: ``class EFloat`` (value ``v`` and bounds ``[low, high]``; ``+ - * /`` compute
  ``v`` in float32 and the bounds from the operands' bounds, then ``NextFloatDown``/``NextFloatUp``; a
  divisor with ``low < 0 < high`` gives ``(-inf, inf)``; ``float * EFloat`` is ``EFloat(f) * EFloat``) and
  ``Quadratic(EFloat A, EFloat B, EFloat C, EFloat *t0, EFloat *t1)``;
* ``src/core/transform.h``: ``Transform::operator()(const Ray &, Vector3f *oError, Vector3f *dError)``
  (with the point and vector versions that return an absolute error ``gamma(3) * sum |m_ij x_j|``, plus
  ``|m_i3|`` for a point) -- which also moves the object-space origin forward by
  ``dt = Dot(Abs(d), oError) / |d|^2`` along ``d``;
* ``src/core/pbrt.h``: ``NextFloatUp``/``NextFloatDown``, ``MachineEpsilon`` (= 2^-24), ``gamma(n)``;
* ``src/core/primitive.cpp``: ``GeometricPrimitive::Intersect`` (``r.tMax = tHit`` after a hit: the
  closest-hit loop).

What the port computes, per sphere (radius ``r``, centre ``c``) and ray ``(o, d)``, float32 except where
the source uses double:

* ``WorldToObject`` is the translation by ``-c``: ``o' = o - c`` with ``oErr = gamma(3) (|o| + |c|)`` per
  axis, ``d' = d`` with ``dErr = gamma(3) |d|``; then, if ``|d|^2 > 0``,
  ``o' += d * (Dot(|d|, oErr) / |d|^2)`` (the error vector is not updated, ``tMax`` is not changed);
* ``EFloat ox(o'.x, oErr.x)`` ... ``dz(d'.z, dErr.z)`` (``[v - err, v + err]`` each moved one float
  outward; exact when ``err == 0``);
* the textbook coefficients ``a = dx dx + dy dy + dz dz``, ``b = 2 (dx ox + dy oy + dz oz)``,
  ``c = ox ox + oy oy + oz oz - EFloat(r) EFloat(r)``, left to right, as EFloats;
* ``Quadratic``: ``discrim = (double) B.v * B.v - 4. * (double) A.v * C.v`` in float64, a miss if negative;
  ``rootDiscrim = sqrt(discrim)`` (float64), ``EFloat floatRootDiscrim(rootDiscrim,
  MachineEpsilon * rootDiscrim)`` (both rounded to float32); ``q = -.5 * (B -+ floatRootDiscrim)`` on the
  sign of ``B.v``; ``t0 = q / A``, ``t1 = C / q``, swapped when ``t0.v > t1.v``;
* the rejections ``t0.UpperBound() > tMax || t1.LowerBound() <= 0``; ``tShapeHit = t0``, or ``t1`` when
  ``t0.LowerBound() <= 0`` (then rejected if ``t1.UpperBound() > tMax``); ``tHit = (Float) tShapeHit``,
  its value ``v``.

What was adapted, and why:

* **tmin.** pbrt-v3 has no tmin: a hit needs ``t > 0`` (the ``LowerBound() <= 0`` tests). The contract's
  tmin is mapped as a user would: the ray starts at ``o + tmin d`` (float32, two roundings; exact for
  tmin = 0), ``tMax = tmax - tmin`` (float32), and ``t = tmin + tHit`` (float32) on return. The direction
  is used as given (``a = |d|^2``).
* **Closest-hit traversal.** Spheres in order (brute force, vectorized over rays), each with ``tMax`` =
  the closest ``tHit`` so far, as ``GeometricPrimitive::Intersect`` leaves it in ``r.tMax`` for the next
  primitive (a BVH visits them in another order: only exact ties can differ).
* **Partial spheres.** A full sphere (zmin = -r, zmax = r, phimax = 360) is assumed, so the clipping
  tests after the hit never fire and are not ported, nor are the hit-point refinement and the rest of
  the ``SurfaceInteraction`` (they do not change ``t``). ``EFloat::Check()`` (a ``CHECK`` that
  ``low <= high``) is not ported.
* **Scene building / hit rule.** A sphere with ``radius <= 0`` or a non-finite centre or radius is left
  out (never hit), as the harness's entrants do; a hit is reported only with a finite ``t``, so
  ``index >= 0`` always comes with a finite ``t``.

Checked against pbrt-v3 itself: the ``Sphere::Intersect`` body up to the hit (extracted verbatim from
the commit above, the ``ProfilePhase`` line dropped) compiled with its own ``core/efloat.h``,
``core/transform.h`` and ``core/geometry.h`` (g++ 12, -O2 -DNDEBUG, x86-64 without FMA; glog's CHECKs
stubbed out) gives bit-identical ``tHit`` and the same sphere as :func:`trace` on 160,000 rays
(silhouette-aimed rays at unit spheres 10, 1000 and 8e5 units away, 16 random spheres with a finite
``tMax``, two concentric spheres).

Known public failure: pbrt-v3 issue #265 ("bdpt and mtl integrators render sphere incorrectly due to
precision limitations": a dark ring near the limb of a sphere about 8e5 units from the origin, gone with
``PBRT_FLOAT_AS_DOUBLE``). The textbook ``c = |o - c|^2 - r^2`` and ``b^2 - 4ac`` cancel for a distant
sphere: the hit/miss decision comes from the float64 discriminant of the *rounded* float32 coefficients,
which the EFloat bounds do not guard. Measured with the harness's exact oracle (gap in float32 ulps of
``|o - c|``), unit sphere 1000 units away: false misses up to about 1800-2500 ulps inside the silhouette
and false hits up to about 1500-2700 ulps outside it (about 5 % of rays aimed within 8000 ulps of the
silhouette are wrong); 10 units away it is still within about 8 ulps either way. ``t`` on common hits is
off by a median of ~850 ulps at 1000 units (the origin shift ``dt`` alone moves it by a few ulps).
"""

from __future__ import annotations

import numpy as np

PRECISION = "f32"
EXPECTED = "fail"
WHY = ("pbrt-v3 builds the textbook float32 coefficients (c = |o - c|^2 - r^2), whose discriminant cancels "
       "for distant spheres: at the silhouette of a sphere 1000 units away it misses rays up to ~2500 ulps "
       "inside and hits rays up to ~2700 ulps outside (pbrt-v3 issue #265).")
EXPECTED_STIFF = "fail"
"""The verdict of ``harness stiff`` (every family): outside the float32 far and tiny envelopes: the textbook
coefficients cancel from distance/radius 1e2 and radius 1e-2 down."""
SOURCE = ("mmp/pbrt-v3, src/shapes/sphere.cpp (Sphere::Intersect) + src/core/efloat.h (EFloat, Quadratic) + "
          "src/core/transform.h, commit 13d871faae88233b327d04cda24022b8bb0093ee")

F32 = np.float32
INF = F32(np.inf)
MACHINE_EPSILON = F32(2.0 ** -24)  # std::numeric_limits<float>::epsilon() * 0.5
GAMMA3 = (F32(3) * MACHINE_EPSILON) / (F32(1) - F32(3) * MACHINE_EPSILON)


def up(x):
    """``NextFloatUp`` (pbrt.h): np.nextafter towards +inf is the same function bit for bit."""
    return np.nextafter(x, INF).astype(np.float32)


def down(x):
    """``NextFloatDown`` (pbrt.h)."""
    return np.nextafter(x, -INF).astype(np.float32)


def _min(a, b):
    """``std::min(a, b)``: ``(b < a) ? b : a``."""
    return np.where(b < a, b, a)


def _max(a, b):
    """``std::max(a, b)``: ``(a < b) ? b : a``."""
    return np.where(a < b, b, a)


# --- efloat.h: EFloat as (v, low, high) triples of float32 arrays ------------------------------------

def efloat(v, err=None):
    """``EFloat(float v, float err = 0.f)``."""
    v = np.asarray(v, dtype=np.float32)
    if err is None:
        return v, v, v
    err = np.asarray(err, dtype=np.float32)
    exact = err == F32(0)
    return v, np.where(exact, v, down(v - err)), np.where(exact, v, up(v + err))


def add(a, b):
    return a[0] + b[0], down(a[1] + b[1]), up(a[2] + b[2])


def sub(a, b):
    return a[0] - b[0], down(a[1] - b[2]), up(a[2] - b[1])


def mul(a, b):
    p = (a[1] * b[1], a[2] * b[1], a[1] * b[2], a[2] * b[2])
    return (a[0] * b[0], down(_min(_min(p[0], p[1]), _min(p[2], p[3]))),
            up(_max(_max(p[0], p[1]), _max(p[2], p[3]))))


def div(a, b):
    q = (a[1] / b[1], a[2] / b[1], a[1] / b[2], a[2] / b[2])
    low = down(_min(_min(q[0], q[1]), _min(q[2], q[3])))
    high = up(_max(_max(q[0], q[1]), _max(q[2], q[3])))
    straddle = (b[1] < F32(0)) & (b[2] > F32(0))
    return a[0] / b[0], np.where(straddle, -INF, low), np.where(straddle, INF, high)


def scale(f, a):
    """``operator*(float f, EFloat fe)``: ``EFloat(f) * fe``."""
    return mul(efloat(F32(f)), a)


def quadratic(A, B, C):
    """``Quadratic(EFloat A, EFloat B, EFloat C, EFloat *t0, EFloat *t1)``: (found, t0, t1)."""
    discrim = (B[0].astype(np.float64) * B[0].astype(np.float64)
               - (4.0 * A[0].astype(np.float64)) * C[0].astype(np.float64))
    found = ~(discrim < 0.0)
    root = np.sqrt(discrim)
    frd = efloat(root.astype(np.float32), (np.float64(MACHINE_EPSILON) * root).astype(np.float32))
    b_neg = B[0] < F32(0)
    q_neg = scale(-0.5, sub(B, frd))
    q_pos = scale(-0.5, add(B, frd))
    q = tuple(np.where(b_neg, x, y) for x, y in zip(q_neg, q_pos))
    t0, t1 = div(q, A), div(C, q)
    swap = t0[0] > t1[0]
    t0, t1 = (tuple(np.where(swap, y, x) for x, y in zip(t0, t1)),
              tuple(np.where(swap, x, y) for x, y in zip(t0, t1)))
    return found, t0, t1


# --- transform.h and sphere.cpp --------------------------------------------------------------------

def object_ray(o, d, center):
    """``(*WorldToObject)(r, &oErr, &dErr)`` for ``WorldToObject`` = ``Translate(-center)``:
    (origin, origin error, direction, direction error), each a list of three float32 arrays."""
    one, zero = F32(1), F32(0)
    x, y, z = o[:, 0], o[:, 1], o[:, 2]
    vx, vy, vz = d[:, 0], d[:, 1], d[:, 2]
    wp = (zero * x + zero * y) + (zero * z + one)  # 1, or NaN for a non-finite origin
    po, po_err, pd, pd_err = [], [], [], []
    for axis in range(3):
        m = [zero, zero, zero]
        m[axis] = one
        m3 = -F32(center[axis])
        xp = (m[0] * x + m[1] * y) + (m[2] * z + m3)
        po.append(np.where(wp == one, xp, xp / wp))
        po_err.append(GAMMA3 * (((np.abs(m[0] * x) + np.abs(m[1] * y)) + np.abs(m[2] * z)) + np.abs(m3)))
        pd_err.append(GAMMA3 * ((np.abs(m[0] * vx) + np.abs(m[1] * vy)) + np.abs(m[2] * vz)))
        pd.append(m[0] * vx + m[1] * vy + m[2] * vz)
    length_squared = pd[0] * pd[0] + pd[1] * pd[1] + pd[2] * pd[2]
    dt = ((np.abs(pd[0]) * po_err[0] + np.abs(pd[1]) * po_err[1]) + np.abs(pd[2]) * po_err[2]) / length_squared
    shift = length_squared > F32(0)
    po = [np.where(shift, po[k] + pd[k] * dt, po[k]) for k in range(3)]
    return po, po_err, pd, pd_err


def sphere_intersect(o, d, t_max, center, radius):
    """``Sphere::Intersect``'s ``t`` for one sphere, vectorized over rays (``o``, ``d``: float32 (N, 3) world
    space; ``t_max``: float32 (N,)). Returns (hit, tHit float32, inf where no hit)."""
    po, po_err, pd, pd_err = object_ray(o, d, center)
    ox, oy, oz = (efloat(po[k], po_err[k]) for k in range(3))
    dx, dy, dz = (efloat(pd[k], pd_err[k]) for k in range(3))
    a = add(add(mul(dx, dx), mul(dy, dy)), mul(dz, dz))
    b = scale(2, add(add(mul(dx, ox), mul(dy, oy)), mul(dz, oz)))
    r = efloat(F32(radius))
    c = sub(add(add(mul(ox, ox), mul(oy, oy)), mul(oz, oz)), mul(r, r))
    found, t0, t1 = quadratic(a, b, c)
    ok = found & ~((t0[2] > t_max) | (t1[1] <= F32(0)))
    use_t1 = t0[1] <= F32(0)
    ok &= ~(use_t1 & (t1[2] > t_max))
    t_hit = np.where(use_t1, t1[0], t0[0])
    return ok, np.where(ok, t_hit, INF).astype(np.float32)


def trace(o, d, t_max, centers, radii):
    """Closest hit over the spheres, in order, each with ``tMax`` = the closest ``tHit`` so far
    (``GeometricPrimitive::Intersect`` sets ``r.tMax = tHit``). Returns (tHit float32, index int32)."""
    n = len(o)
    best = np.asarray(t_max, dtype=np.float32).copy()
    t_hit = np.full(n, INF, dtype=np.float32)
    index = np.full(n, -1, dtype=np.int32)
    for k, (c, r) in enumerate(zip(centers, radii)):
        if not (np.isfinite(r) and r > 0 and np.all(np.isfinite(c))):
            continue
        hit, t = sphere_intersect(o, d, best, c, r)
        hit &= np.isfinite(t)
        best = np.where(hit, t, best)
        t_hit = np.where(hit, t, t_hit)
        index = np.where(hit, np.int32(k), index)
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
        tmin32 = F32(tmin)
        o_start = o + tmin32 * d
        t_max = np.full(n, F32(tmax) - tmin32, dtype=np.float32)
        t_hit, index = trace(o_start, d, t_max, c, r)
        t = tmin32 + t_hit
        hit = (index >= 0) & np.isfinite(t)
    return np.where(hit, t, INF).astype(np.float32), np.where(hit, index, -1).astype(np.int32)
