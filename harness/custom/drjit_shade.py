"""The custom shader on Dr.Jit: :mod:`harness.custom.shade`'s model, traced into
one JIT kernel per call, for the ``*-drjit`` intersectors.

Same contract as :func:`harness.custom.shade.shade` (numpy in, radiance (N, 3)
float64 out) and the same model: flat, diffuse (two- or one-sided), mirror and
dielectric spheres; point, directional and constant lights; Mitsuba's spawn
offsets; path depth counted as Mitsuba's ``max_depth``. The differences are of form, not of model:

* **A loop over path segments, not recursion.** Every material but the two
  specular ones ends a path, and a specular one continues it along exactly one
  ray, so a sample is one path: ``L += beta * (emission or direct light)`` at
  each segment, ``beta *= reflectance`` at a mirror. With mirrors or glass the
  loop is a Dr.Jit symbolic loop (``drjit.while_loop``): the kernel holds one
  segment whatever ``max_depth`` is, and a packet of rays leaves the loop when
  all its paths have ended (measured on ``glass_ball``, 2^20 samples: 3.5x
  faster than the same segment unrolled ``max_depth`` times); without them the
  segment runs once, with no loop.
* **Masks, not compaction.** Every lane runs every step the kernel holds and
  :func:`drjit.select` keeps what applies to it.
* **Only what the scene needs is traced.** The steps are chosen from the scene
  when the kernel is traced: the environment term only under a constant light,
  the back-side test only with a one-sided diffuse sphere,
  the flat-emitter test only with flat spheres, normals only where a diffuse or
  specular sphere needs them, one shadow ray per light only over diffuse
  spheres, the path loop only with mirrors or glass and ``max_depth > 1``,
  random numbers only where a light or the glass samples.
  ``tests/test_drjit_shade.py`` checks this on the kernels' operation counts.
* **One kernel for any number of spheres** above
  :data:`~harness.custom.drjit_backend.UNROLLED_MAX_SPHERES`: every ray the kernel
  traces runs the intersector's sphere loop (unrolled or a symbolic loop, with the
  same bits), and the sphere count and the per-sphere tables are kernel inputs,
  not literals. ``tests/test_drjit_shade.py`` checks the kernel hash at 6 and 300
  spheres.
* **Random numbers** come from Dr.Jit's PCG32 (one stream per ray, seeded from
  the caller's numpy generator), so samples differ from the numpy shader's;
  both estimate the same mean and are gated against Mitsuba alike.

Arithmetic is float64 for shading and the intersector's precision for every
ray the kernel traces (secondary and shadow rays rounded to float32 first, as
the numpy shader hands them to the intersector), so a deterministic scene
shades to within a few float64 ulps of 1 of the numpy shader's radiance
(measured on the shipped scenes by ``tests/test_drjit_shade.py``: at most
5.6e-16; the sums associate differently, so the last bits may differ).
"""

from __future__ import annotations

import importlib

import numpy as np

from harness.custom import shade as numpy_shade
from harness.custom.drjit_backend import DrJitBackend, DrJitIntersector, kernel_of
from harness.rays import Rays
from harness.records import Hits, Surface
from harness.scene import Scene

_KINDS = ("none", "flat", "diffuse", "mirror", "dielectric")
"""Material codes in the kernel (their index); a miss (index -1) reads the "none" slot."""
NONE, FLAT, DIFFUSE, MIRROR, DIELECTRIC = range(len(_KINDS))


def shade(scene: Scene, rays: Rays, hits: Hits, surface: Surface | None, intersector,
          rng: np.random.Generator | None = None, *, looped: bool | None = None) -> np.ndarray:
    """Radiance (N, 3) float64 along each ray, as :func:`harness.custom.shade.shade`,
    on Dr.Jit with ``intersector``'s kernel (a ``*-drjit`` intersector) tracing every
    secondary and shadow ray. ``surface`` is recomputed in the kernel and not read.
    ``looped``: how the kernel loops over the spheres, as in
    :meth:`~harness.custom.drjit_backend.DrJitIntersector.trace` (None: by their number)."""
    kernel = kernel_of(intersector)
    xp = kernel.backend()
    n = len(rays)
    if n == 0:
        return np.zeros((0, 3))
    seed = None if rng is None else int(rng.integers(2**63))
    tracer = _Tracer(scene, kernel, xp, n, seed, looped)
    radiance = tracer.radiance(rays, hits)
    xp.dr.eval(radiance)
    return np.stack([np.asarray(c, dtype=np.float64) for c in (radiance.x, radiance.y, radiance.z)], axis=1)


class _Tracer:
    """One traced kernel: the rays and the per-sphere tables as inputs, the number of spheres
    as a kernel parameter (so that one kernel serves every sphere count when the
    sphere loop is a symbolic one), the lights and material kinds as literals."""

    def __init__(self, scene: Scene, kernel: DrJitIntersector, xp: DrJitBackend, n: int, seed: int | None,
                 looped: bool | None = None):
        self.scene, self.kernel, self.xp, self.n = scene, kernel, xp, n
        self.dr = xp.dr
        self.m = importlib.import_module(f"drjit.{xp.device}")
        centers, radii = scene.sphere_arrays()
        self.spheres = xp.spheres(centers, radii)
        self.looped = kernel.prepare(self.spheres, looped)  # before a loop may need them
        self.miss_slot = len(scene.spheres)
        self.miss = self.dr.opaque(self.m.Int32, self.miss_slot)
        for tmax in (float("inf"), 1.0 - numpy_shade.SHADOW_EPSILON):  # made before a loop may need them
            xp.parameter(tmax)
        xp.parameter(0.0)
        materials = [scene.material_of(i) for i in range(len(scene.spheres))]
        self.types = scene.material_types()
        m = self.m
        # Per-sphere tables with a trailing "none" entry that a miss reads.
        self.kind = m.Int32(np.array([_KINDS.index(x.type) for x in materials] + [0], dtype=np.int32))
        colours = np.array([x.color for x in materials] + [(0.0, 0.0, 0.0)], dtype=np.float64)
        self.colour = [m.Float64(colours[:, i]) for i in range(3)]
        self.ior = m.Float64(np.array([x.ior for x in materials] + [1.0], dtype=np.float64))
        one_sided = [not x.two_sided for x in materials]
        # Traced only when a sphere is one-sided diffuse: the back-side test stays out of every other kernel.
        self.one_sided = m.Bool(np.array(one_sided + [False])) if any(one_sided) else None
        self.center = [m.Float64(np.append(centers[:, i].astype(np.float64), 0.0)) for i in range(3)]
        self.radius = m.Float64(np.append(radii.astype(np.float64), 1.0))
        env = scene.lights_of("constant")
        self.env = tuple(env[0].radiance) if env else None
        gathers = scene.render.max_depth > 1  # light gathered at a first hit counts only then
        self.specular = gathers and bool(self.types & {"mirror", "dielectric"})
        self.lit_diffuse = gathers and "diffuse" in self.types and bool(scene.lights)
        self.sampled = (self.specular and "dielectric" in self.types) or (self.lit_diffuse and bool(env))
        self.rng = None
        if self.sampled:
            if seed is None:
                raise ValueError("the scene needs sampling: pass rng")
            self.rng = m.PCG32(n, self.dr.opaque(m.UInt64, seed), self.dr.arange(m.UInt64, n))

    # -- vectors (Array3f64), sums in a fixed order as in harness.custom.intersect --
    def vec(self, x, y, z):
        return self.m.Array3f64(x, y, z)

    @staticmethod
    def dot(a, b):
        return a.x * b.x + a.y * b.y + a.z * b.z

    def normalize(self, v):
        return v / self.dr.sqrt(self.dot(v, v))

    def to_float32(self, v):
        """Rounded to float32 (as the numpy shader hands rays to the intersector), kept as float64."""
        f32, f64 = self.m.Float, self.m.Float64
        return self.vec(f64(f32(v.x)), f64(f32(v.y)), f64(f32(v.z)))

    def table(self, columns, index):
        return [self.dr.gather(self.m.Float64, c, index) for c in columns]

    # -- tracing --
    def intersect(self, o, d, tmin: float, tmax: float):
        """Closest hit of the rays ``o + t d`` (float32 values) with the intersector
        under test, in its precision; ``(t float64, table index)``, misses index the
        trailing "none" entry."""
        xp, m = self.xp, self.m
        cast = xp.Float
        t, index = self.kernel.trace(xp, (cast(o.x), cast(o.y), cast(o.z)), (cast(d.x), cast(d.y), cast(d.z)),
                                     self.spheres, self.n, tmin, tmax, looped=self.looped)
        return m.Float64(t), self.dr.select(index < 0, self.miss, index)

    def visible(self, o, d, tmax: float):
        _, index = self.intersect(o, d, 0.0, tmax)
        return index == self.miss

    def radiance(self, rays: Rays, hits: Hits):
        """The path loop of the module docstring; returns Array3f64."""
        dr, m = self.dr, self.m
        o_components, d_components = self.xp.rays(rays.origins, rays.directions)
        o, d = (self.vec(*(m.Float64(c) for c in v)) for v in (o_components, d_components))
        t = self.xp.aligned(np.asarray(hits.t_param, dtype=np.float64), m.Float64)
        index = self.xp.aligned(np.where(hits.index < 0, self.miss_slot, hits.index).astype(np.int32), m.Int32)
        state = (o, d, t, index, self.vec(0.0, 0.0, 0.0), self.vec(1.0, 1.0, 1.0), m.Bool(True), m.UInt32(1))
        if self.rng is not None:
            state += (self.rng,)
        if not self.specular:  # every path ends at its first hit
            return self.segment(*state)[4]
        state = dr.while_loop(state, lambda *s: s[6], self.segment, label="path segments")
        return state[4]

    def segment(self, o, d, t, index, radiance, beta, active, depth, rng=None):
        """One path segment (depth ``depth``, 1 for camera rays) ending at the hit
        ``(t, index)``: its emission, the light gathered there, the continuation."""
        dr, m = self.dr, self.m
        max_depth = self.scene.render.max_depth
        kind = dr.gather(m.Int32, self.kind, index)
        if self.env is not None:
            radiance += dr.select(active & (kind == NONE), beta * self.vec(*self.env), 0.0)
        if "flat" in self.types:
            radiance += dr.select(active & (kind == FLAT), beta * self.flat(o, index), 0.0)
        more = active & (depth + 1 <= max_depth)  # light gathered at the end of segment k counts if k + 1 <= max_depth
        if self.lit_diffuse or self.specular:
            p, normal = self.surface(o, d, t, index)
        if self.lit_diffuse:
            albedo = self.vec(*self.table(self.colour, index))
            gathers_here = more & (kind == DIFFUSE)
            if self.one_sided is not None:  # a one-sided diffuse seen from the back is black (shade's docstring)
                gathers_here &= ~dr.gather(m.Bool, self.one_sided, index) | (self.dot(normal, d) < 0)
            radiance += dr.select(gathers_here, beta * self.direct(d, p, normal, albedo, rng), 0.0)
        if self.specular:
            o, d, weight, continues = self.scatter(d, p, normal, index, kind, rng)
            beta = beta * weight
            active = more & continues
            t, index = self.intersect(o, d, 0.0, float("inf"))
        state = (o, d, t, index, radiance, beta, active, depth + 1)
        return state if rng is None else state + (rng,)

    def flat(self, o, index):
        """The colour seen from outside the sphere, black from inside (one-sided emitter)."""
        c = self.vec(*self.table(self.center, index))
        r = self.dr.gather(self.m.Float64, self.radius, index)
        f = o - c
        colour = self.vec(*self.table(self.colour, index))
        return self.dr.select(self.dot(f, f) > r * r, colour, 0.0)

    def surface(self, o, d, t, index):
        """``p = o + t d`` and the unit outward normal ``(p - c) / r`` (as ``surface_at``)."""
        c = self.vec(*self.table(self.center, index))
        r = self.dr.gather(self.m.Float64, self.radius, index)
        p = o + t * d
        return p, self.normalize((p - c) / r)

    def spawn(self, p, normal, direction):
        """Mitsuba's ``spawn_ray`` origin, rounded to float32 for the intersector."""
        dr = self.dr
        offset = (1 + dr.maximum(dr.maximum(dr.abs(p.x), dr.abs(p.y)), dr.abs(p.z))) * numpy_shade.RAY_EPSILON
        side = dr.select(self.dot(normal, direction) >= 0, 1.0, -1.0)
        return self.to_float32(p + side * normal * offset)

    def direct(self, d, p, normal, albedo, rng):
        """Light gathered at a diffuse point: one shadow ray per light (see ``shade``)."""
        dr = self.dr
        n_face = dr.select(self.dot(normal, d) > 0, -normal, normal)
        origin = self.spawn(p, n_face, n_face)
        radiance = self.vec(0.0, 0.0, 0.0)
        for light in self.scene.lights:
            if light.type == "constant":
                direction = self.cosine_direction(n_face, rng)
                lit = self.visible(origin, self.to_float32(direction), float("inf"))
                radiance += dr.select(lit, albedo * self.vec(*light.radiance), 0.0)
                continue
            if light.type == "point":
                position = self.vec(*light.position)
                to_light = position - p
                distance2 = self.dot(to_light, to_light)
                cos_theta = self.dot(n_face, to_light) / dr.sqrt(distance2)
                scale = self.vec(*light.intensity) * numpy_shade.point_light_falloff(distance2)
                # Unnormalized, so the light is at t = 1 (Mitsuba's spawn_ray_to).
                lit = self.visible(origin, self.to_float32(position - origin), 1.0 - numpy_shade.SHADOW_EPSILON)
            else:
                to_light = -self.vec(*light.direction)
                cos_theta = self.dot(n_face, to_light)
                scale = self.vec(*light.irradiance)
                lit = self.visible(origin, self.to_float32(to_light), float("inf"))
            radiance += dr.select((cos_theta > 0) & lit, albedo / np.pi * scale * cos_theta, 0.0)
        return radiance

    def cosine_direction(self, n_face, rng):
        """A cosine-weighted direction around the unit normal (Malley's method), as
        ``harness.custom.shade._cosine_directions``."""
        dr = self.dr
        u1, u2 = rng.next_float64(), rng.next_float64()
        r, phi = dr.sqrt(u1), 2 * np.pi * u2
        helper = dr.select(dr.abs(n_face.x) > 0.9, self.vec(0.0, 1.0, 0.0), self.vec(1.0, 0.0, 0.0))
        tangent = self.normalize(dr.cross(helper, n_face))
        bitangent = dr.cross(n_face, tangent)
        return r * dr.cos(phi) * tangent + r * dr.sin(phi) * bitangent + dr.sqrt(1 - u1) * n_face

    def scatter(self, d, p, normal, index, kind, rng):
        """The one continuation of a specular segment: new float32 ray, weight, and
        whether the path goes on (mirror or glass hit)."""
        dr, m = self.dr, self.m
        d_unit = self.normalize(d)
        origin, direction = p, d_unit
        weight = self.vec(1.0, 1.0, 1.0)
        continues = m.Bool(False)
        if "mirror" in self.types:
            mirror = kind == MIRROR
            reflected = d_unit - 2 * self.dot(d_unit, normal) * normal
            origin = dr.select(mirror, self.spawn(p, normal, reflected), origin)
            direction = dr.select(mirror, reflected, direction)
            weight = dr.select(mirror, self.vec(*self.table(self.colour, index)), weight)
            continues |= mirror
        if "dielectric" in self.types:
            glass = kind == DIELECTRIC
            entering = self.dot(d_unit, normal) < 0
            n_face = dr.select(entering, normal, -normal)
            ior = dr.gather(m.Float64, self.ior, index)
            eta = dr.select(entering, ior, 1 / ior)
            cos_i = -self.dot(d_unit, n_face)
            fresnel, cos_t = numpy_shade.fresnel_dielectric(cos_i, eta, xp=_DrJitMath(dr))
            reflect = rng.next_float64() < fresnel
            reflected = d_unit + 2 * cos_i * n_face
            refracted = d_unit / eta + (cos_i / eta - cos_t) * n_face
            chosen = dr.select(reflect, reflected, refracted)
            origin = dr.select(glass, self.spawn(p, n_face, chosen), origin)
            direction = dr.select(glass, chosen, direction)
            continues |= glass
        return self.to_float32(origin), self.to_float32(direction), weight, continues


class _DrJitMath:
    """numpy's ``where``/``sqrt``/``clip`` on Dr.Jit arrays, for the formulas
    :mod:`harness.custom.shade` shares with this module."""

    def __init__(self, dr):
        self.where, self.sqrt = dr.select, dr.sqrt
        self._dr = dr

    def clip(self, x, lo, hi):
        return self._dr.maximum(x, lo) if hi is None else self._dr.clip(x, lo, hi)
