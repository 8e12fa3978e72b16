"""pbrt-v4's sphere intersection with its ``Interval`` arithmetic, ported to numpy in float32, as a plugin
intersector.

Source (read, then rewritten in numpy; no C++ copied):

* repository ``mmp/pbrt-v4``, commit ``5f7a606806a4ac7b939131ded9d7a30ebd02416e`` (the newest stored
  snapshot, 2026-06-14; ``Sphere::BasicIntersect`` there is the same as at ``3ff79459d831...`` apart from
  spelling the discriminant's ``v = o - (b / 2a) d`` as a ``Vector3fi``);
* ``src/pbrt/shapes.h``: ``Sphere::BasicIntersect`` (called by ``Sphere::Intersect``);
* ``src/pbrt/util/math.h``: ``class Interval`` (``+ - *  /``, ``Float * Interval``, ``Sqr``, ``Sqrt``,
  ``Midpoint``/``operator Float``, the ``Interval(low, high)`` constructor that orders its ends with
  ``std::min``/``std::max``, ``FromValueAndError``);
* ``src/pbrt/util/float.h``: ``NextFloatUp``/``NextFloatDown``, ``AddRoundUp`` ... ``SqrtRoundDown``
  (CPU: the float32 result moved one float outward; ``SqrtRoundDown`` also clamps at 0), ``gamma(n)``;
* ``src/pbrt/util/transform.h``: ``Transform::operator()(const Point3fi &)`` and ``(const Vector3fi &)``
  (an exact point or vector gets the error ``gamma(3) * sum |m_ij x_j|``, plus ``|m_i3|`` for a point);
* ``src/pbrt/util/vecmath.h``: ``Point3fi``/``Vector3fi``, ``Length`` = ``sqrt(Sqr(x) + Sqr(y) + Sqr(z))``;
* ``src/pbrt/cpu/aggregates.cpp`` (``BVHAggregate::Intersect``, the closest-hit loop that passes
  ``tMax = si->tHit`` on).

What the port computes, per sphere (radius ``r``, centre ``c``) and ray ``(o, d)``, all float32 with every
interval end rounded outward by one float (``np.nextafter``, which matches pbrt's ``NextFloatUp/Down``
bit for bit, zeros and infinities included):

* object space: ``objectFromRender`` is the translation by ``-c`` (``renderFromObject = Translate(c)``);
  ``oi = [x - c -+ err]`` with ``err = gamma(3) (|x| + |c|)`` and ``di = [d -+ gamma(3) |d|]`` per axis
  (``FromValueAndError``: ``SubRoundDown(v, err)``, ``AddRoundUp(v, err)``; exact when ``err == 0``);
* ``a = Sqr(di.x) + Sqr(di.y) + Sqr(di.z)``, ``b = 2 (di.x oi.x + di.y oi.y + di.z oi.z)``,
  ``c = Sqr(oi.x) + Sqr(oi.y) + Sqr(oi.z) - Sqr(r)``, left to right, all intervals;
* the robust discriminant ``v = oi - (b / (2a)) di``, ``discrim = 4 a (r + |v|) (r - |v|)``; a miss if
  ``discrim.LowerBound() < 0``;
* ``q = -0.5 (b -+ sqrt(discrim))`` on the sign of ``(Float) b`` (the midpoint), ``t0 = q / a``,
  ``t1 = c / q`` (an interval divisor containing 0 gives ``(-inf, inf)``), swapped when
  ``t0.LowerBound() > t1.LowerBound()``;
* rejections ``t0.UpperBound() > tMax || t1.LowerBound() <= 0``; ``tShapeHit = t0``, or ``t1`` when
  ``t0.LowerBound() <= 0`` (then rejected if ``t1.UpperBound() > tMax``); the returned ``tHit`` is the
  midpoint of ``tShapeHit``.

Scalar constants follow the source's types: ``2 * a``, ``4 * a`` and ``-.5f * ...`` are ``Float * Interval``
(each end multiplied and then moved outward, even though the product by a power of two is exact);
``gamma(3) = (3 eps) / (1 - 3 eps)`` with ``eps = 2^-24``, in float32.

What was adapted, and why:

* **tmin.** pbrt-v4 has no tmin: a hit needs ``t > 0`` (the ``LowerBound() <= 0`` tests). The contract's
  tmin is mapped as a user would: the ray handed over starts at ``o + tmin d`` (float32, two roundings;
  exact for tmin = 0), ``tMax = tmax - tmin`` (float32), and ``t = tmin + tHit`` (float32) on return.
  The direction is used as given: pbrt's quadratic has ``a = |d|^2``, it needs no unit directions.
* **Render space.** The contract's world space is taken as pbrt's render space, so ``renderFromObject``
  is ``Translate(c)`` (pbrt-v4's default camera-world render space would first subtract the camera
  position from everything; a caller that has done so hands those coordinates here).
* **Closest-hit traversal.** Spheres in order (brute force, vectorized over rays), each with ``tMax`` =
  the closest ``tHit`` so far, as ``BVHAggregate::Intersect`` does (a BVH visits them in another order:
  only exact ties can differ).
* **Partial spheres.** A full sphere (zmin = -r, zmax = r, phimax = 360) is assumed, so the clipping tests
  after the hit (``pHit.z`` against zMin/zMax, ``phi > phiMax``) never fire and are not ported, nor is
  the hit-point refinement (it does not change ``t``).
* **Scene building / hit rule.** A sphere with ``radius <= 0`` or a non-finite centre or radius is left
  out (never hit), as the harness's entrants do; a hit is reported only with a finite ``t`` (pbrt would
  not be handed NaN rays: its ``DCHECK``s reject them), so ``index >= 0`` always comes with a finite ``t``.

Checked against pbrt-v4 itself: the ``BasicIntersect`` body and ``transform.h``'s two ``operator()``
bodies, extracted verbatim from the commit above and compiled with its own ``util/vecmath.h``/``math.h``/
``float.h`` (g++ 12, -O2, x86-64 without FMA, as a default pbrt build), give bit-identical ``tHit`` and
the same sphere as :func:`trace` on 160,000 rays (silhouette-aimed rays at unit spheres 10, 1000 and 8e5
units away, 16 random spheres with a finite ``tMax``, two concentric spheres).

Known behaviour, by design: the interval tests are conservative. A ray whose line passes just inside the
silhouette can have ``discrim.LowerBound() < 0`` and is reported as a miss. Measured with the harness's
exact oracle (gap in float32 ulps of ``|o - c|``): no false hits; false misses at most 28 ulps inside for
a unit sphere 10 units away and 45 ulps at 1000 units, for generic ray orientations (about 5 ulps when
the origin lies on a coordinate axis through the centre: the wide interval components then barely
matter). Two further consequences of the same conservatism: ``t0.UpperBound() > tMax`` rejects a sphere
whose root interval reaches past the closest hit so far, so with two nearly coincident roots the sphere
visited first can win (the stiff ``concentric`` family, inner sphere listed first: 1685 of 10,000 rays
report the inner sphere); and ``4 a (r + |v|)(r - |v|)`` overflows float32 when ``|d| r`` exceeds about
1e19, which makes the root intervals unbounded and the ray a miss.
"""

from __future__ import annotations

import numpy as np

PRECISION = "f32"
EXPECTED = "pass"
WHY = ("pbrt-v4's interval arithmetic is conservative by design: it never reports a false hit, its false "
       "misses lie within a few tens of float32 ulps of the silhouette (measured: <= 45 ulps of |o - c|), and "
       "its robust discriminant keeps distant spheres accurate.")
EXPECTED_STIFF = "fail"
"""The verdict of ``harness stiff`` (every family): outside two float32 envelopes: its interval test rejects
the outer of two concentric spheres 1e-5 apart (1486 of 1667 rays at 5 radii), and 4 a (r + |v|)(r - |v|)
overflows float32 at scale 1e10."""
SOURCE = ("mmp/pbrt-v4, src/pbrt/shapes.h (Sphere::BasicIntersect) + src/pbrt/util/math.h (Interval) + "
          "src/pbrt/util/float.h + src/pbrt/util/transform.h, commit 5f7a606806a4ac7b939131ded9d7a30ebd02416e")

F32 = np.float32
INF = F32(np.inf)
MACHINE_EPSILON = F32(2.0 ** -24)  # std::numeric_limits<float>::epsilon() * 0.5
GAMMA3 = (F32(3) * MACHINE_EPSILON) / (F32(1) - F32(3) * MACHINE_EPSILON)


# --- float.h: one float outward ------------------------------------------------------------------

def up(x):
    """``NextFloatUp``: np.nextafter towards +inf is the same function bit for bit (-0 -> +denorm_min,
    +inf stays, -inf -> -max, NaN stays NaN)."""
    return np.nextafter(x, INF).astype(np.float32)


def down(x):
    """``NextFloatDown`` (+0 -> -denorm_min, -inf stays, +inf -> +max)."""
    return np.nextafter(x, -INF).astype(np.float32)


def _min2(a, b):
    """``std::min(a, b)``: ``(b < a) ? b : a``."""
    return np.where(b < a, b, a)


def _max2(a, b):
    """``std::max(a, b)``: ``(a < b) ? b : a``."""
    return np.where(a < b, b, a)


def _min4(p):
    """``std::min({p0, p1, p2, p3})`` (min_element: the first smallest under ``<``)."""
    m = p[0]
    for x in p[1:]:
        m = np.where(x < m, x, m)
    return m


def _max4(p):
    """``std::max({p0, p1, p2, p3})`` (max_element: ``largest < x`` replaces)."""
    m = p[0]
    for x in p[1:]:
        m = np.where(m < x, x, m)
    return m


# --- math.h: class Interval, as (low, high) pairs of float32 arrays -------------------------------

def iv(low, high):
    """``Interval(Float low, Float high)``: ``{min(low, high), max(low, high)}``."""
    low, high = np.asarray(low, np.float32), np.asarray(high, np.float32)
    return _min2(low, high), _max2(low, high)


def from_value_and_error(v, err):
    """``Interval::FromValueAndError`` (no min/max: the ends are set directly)."""
    exact = err == F32(0)
    return np.where(exact, v, down(v - err)), np.where(exact, v, up(v + err))


def add(a, b):
    return iv(down(a[0] + b[0]), up(a[1] + b[1]))


def sub(a, b):
    return iv(down(a[0] - b[1]), up(a[1] - b[0]))


def mul(a, b):
    pairs = ((a[0], b[0]), (a[1], b[0]), (a[0], b[1]), (a[1], b[1]))
    lp = [down(x * y) for x, y in pairs]
    hp = [up(x * y) for x, y in pairs]
    return iv(_min4(lp), _max4(hp))


def scale(f, a):
    """``Float * Interval``: each end multiplied by ``f`` and moved outward."""
    f = F32(f)
    if f > 0:
        return iv(down(f * a[0]), up(f * a[1]))
    return iv(down(f * a[1]), up(f * a[0]))


def in_range0(a):
    """``InRange(0, i)``: ``0 >= low && 0 <= high``."""
    return (F32(0) >= a[0]) & (F32(0) <= a[1])


def div(a, b):
    """``Interval / Interval``: ``(-inf, inf)`` when the divisor contains 0."""
    pairs = ((a[0], b[0]), (a[1], b[0]), (a[0], b[1]), (a[1], b[1]))
    lq = [down(x / y) for x, y in pairs]
    hq = [up(x / y) for x, y in pairs]
    low, high = iv(_min4(lq), _max4(hq))
    straddle = in_range0(b)
    return np.where(straddle, -INF, low), np.where(straddle, INF, high)


def sqr(a):
    alow, ahigh = np.abs(a[0]), np.abs(a[1])
    swap = alow > ahigh
    alow, ahigh = np.where(swap, ahigh, alow), np.where(swap, alow, ahigh)
    zero = in_range0(a)
    return iv(np.where(zero, F32(0), down(alow * alow)), up(ahigh * ahigh))


def sqrt(a):
    """``Sqrt``: ``{SqrtRoundDown(low), SqrtRoundUp(high)}``; ``SqrtRoundDown`` is
    ``std::max<Float>(0, NextFloatDown(sqrt(low)))``, so a NaN there becomes 0."""
    lo = down(np.sqrt(a[0]))
    lo = np.where(F32(0) < lo, lo, F32(0))
    return iv(lo, up(np.sqrt(a[1])))


def midpoint(a):
    return (a[0] + a[1]) / F32(2)


def neg(a):
    return iv(-a[1], -a[0])


# --- shapes.h: Sphere::BasicIntersect ---------------------------------------------------------------

def object_space(o, d, center):
    """``(*objectFromRender)(Point3fi(r.o))`` and ``(Vector3fi(r.d))`` for ``objectFromRender`` =
    ``Translate(-center)``: float32 values and the exact-input error bounds of transform.h."""
    one, zero = F32(1), F32(0)
    oi, di = [], []
    x, y, z = o[:, 0], o[:, 1], o[:, 2]
    wp = (zero * x + zero * y) + (zero * z + one)  # 1, or NaN for a non-finite origin
    for axis in range(3):
        m = [zero, zero, zero]
        m[axis] = one
        m3 = -F32(center[axis])
        xp = (m[0] * x + m[1] * y) + (m[2] * z + m3)
        err = GAMMA3 * (((np.abs(m[0] * x) + np.abs(m[1] * y)) + np.abs(m[2] * z)) + np.abs(m3))
        xp = np.where(wp == one, xp, xp / wp)
        err = np.where(wp == one, err, err / wp)  # never taken for finite input (wp == 1 exactly)
        oi.append(from_value_and_error(xp, err))
    vx, vy, vz = d[:, 0], d[:, 1], d[:, 2]
    for axis in range(3):
        m = [zero, zero, zero]
        m[axis] = one
        err = GAMMA3 * ((np.abs(m[0] * vx) + np.abs(m[1] * vy)) + np.abs(m[2] * vz))
        vp = m[0] * vx + m[1] * vy + m[2] * vz
        di.append(from_value_and_error(vp, err))
    return oi, di


def basic_intersect(o, d, t_max, center, radius):
    """``Sphere::BasicIntersect`` for one sphere, vectorized over rays (``o``, ``d``: float32 (N, 3) render
    space; ``t_max``: float32 (N,)). Returns (hit, tHit float32, inf where no hit)."""
    oi, di = object_space(o, d, center)
    R = (F32(radius), F32(radius))  # Interval(radius)
    a = add(add(sqr(di[0]), sqr(di[1])), sqr(di[2]))
    b = scale(2, add(add(mul(di[0], oi[0]), mul(di[1], oi[1])), mul(di[2], oi[2])))
    c = sub(add(add(sqr(oi[0]), sqr(oi[1])), sqr(oi[2])), sqr(R))
    # Robust discriminant: v = oi - b / (2 a) * di, discrim = 4 a (r + |v|) (r - |v|).
    f = div(b, scale(2, a))
    v = [sub(oi[k], mul(f, di[k])) for k in range(3)]
    length = sqrt(add(add(sqr(v[0]), sqr(v[1])), sqr(v[2])))
    discrim = mul(mul(scale(4, a), add(R, length)), sub(R, length))
    ok = ~(discrim[0] < F32(0))
    root = sqrt(discrim)
    b_neg = midpoint(b) < F32(0)
    q_neg = scale(-0.5, sub(b, root))
    q_pos = scale(-0.5, add(b, root))
    q = (np.where(b_neg, q_neg[0], q_pos[0]), np.where(b_neg, q_neg[1], q_pos[1]))
    t0, t1 = div(q, a), div(c, q)
    swap = t0[0] > t1[0]
    t0, t1 = ((np.where(swap, t1[0], t0[0]), np.where(swap, t1[1], t0[1])),
              (np.where(swap, t0[0], t1[0]), np.where(swap, t0[1], t1[1])))
    ok &= ~((t0[1] > t_max) | (t1[0] <= F32(0)))
    use_t1 = t0[0] <= F32(0)
    ok &= ~(use_t1 & (t1[1] > t_max))
    t_hit = np.where(use_t1, midpoint(t1), midpoint(t0))
    return ok, np.where(ok, t_hit, INF).astype(np.float32)


def trace(o, d, t_max, centers, radii):
    """Closest hit over the spheres, in order, each with ``tMax`` = the closest ``tHit`` so far
    (``BVHAggregate::Intersect``). Returns (tHit float32, index int32)."""
    n = len(o)
    best = np.asarray(t_max, dtype=np.float32).copy()
    t_hit = np.full(n, INF, dtype=np.float32)
    index = np.full(n, -1, dtype=np.int32)
    for k, (c, r) in enumerate(zip(centers, radii)):
        if not (np.isfinite(r) and r > 0 and np.all(np.isfinite(c))):
            continue
        hit, t = basic_intersect(o, d, best, c, r)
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
