"""The custom shader: the lecture's "lights and shading" after the closest hit,
extended Whitted-style to mirrors and glass.

``flat``
    the material's colour, seen from outside the sphere (black from inside,
    as Mitsuba's one-sided area emitter that stands for it).
``diffuse``
    Lambertian, two-sided (lit on the side the viewer sees): for each point light
    ``albedo / pi * intensity * max(0, n.l) / distance^2``, for each directional
    light ``albedo / pi * irradiance * max(0, n.l)``, when a shadow ray reaches
    the light (radiance, W sr^-1 m^-2 per RGB channel); under a constant
    environment, one cosine-weighted shadow ray per sample: ``albedo * L_env``
    if it escapes (the cosine and 1/pi cancel against the sampling density).
    One-sided (``two_sided = false``): the same from outside, black where the
    viewer is on the back side (``n.d >= 0``, ``n`` the outward normal), as
    Mitsuba's plain ``diffuse`` (``src/bsdfs/diffuse.cpp``: ``eval`` and
    ``sample`` return 0 unless ``cos_theta_i > 0``, ``wi`` in the shading frame,
    which on a sphere is the outward geometric normal); it still occludes.
``mirror``
    ``reflectance`` times the radiance along the mirrored ray.
``dielectric``
    exact unpolarized Fresnel reflectance ``F`` (pbrt-v4 ``FrDielectric``);
    one sample picks reflection with probability ``F``, else refraction (Snell),
    with weight 1, as Mitsuba's ``dielectric`` does. (Mitsuba scales refracted
    radiance by eta^2 and back by 1/eta^2 on leaving; through a closed sphere in
    air the two cancel, so it is left out.)
A constant environment is also seen by rays that miss. Path depth counts as
Mitsuba's ``max_depth``: emission along segment ``k`` counts when
``k <= max_depth``, light gathered at its end when ``k + 1 <= max_depth``.

Shadow rays go through the intersector under test, like a real renderer's.
They start off the surface by Mitsuba's spawn offset (``Interaction::spawn_ray``
in ``mitsuba/render/interaction.h``: ``(1 + max|p|) * 1500 * 2^-24`` along the
normal) and stop short of the light by ``ShadowEpsilon = 10 x`` that factor, so
neither side shows acne and both agree on what a grazing shadow ray sees.

The shadow and secondary rays are recorded with their answers in a :class:`TraceLog` for the judge: every one
where they fit (all the shipped scenes), else those of a spread sample of the pixels, a stride fixed in advance
from the image's size (:func:`sampling_stride`), so that the log is the same whether the image is shaded at once
or in blocks of any size.
"""

from __future__ import annotations

import numpy as np

from harness.entrants import IntersectFn
from harness.rays import Rays
from harness.records import Hits, Query, Surface
from harness.scene import Scene

RAY_EPSILON = 1500 * 2.0**-24
SHADOW_EPSILON = 10 * RAY_EPSILON


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def surface_at(scene: Scene, rays: Rays, hits: Hits) -> Surface:
    """Hit point ``p = o + t d`` in float64 from the intersector's ``t``, and the outward normal: the
    intersector's own (normalized) where it returns normals, else ``(p - c) / r``, normalized; zero where a
    ray misses."""
    hit = hits.hit
    centers, radii = scene.sphere_arrays()
    p_world = np.zeros((len(rays), 3))
    n_world = np.zeros((len(rays), 3))
    idx = hits.index[hit]
    p = rays.origins[hit].astype(np.float64) + hits.t_param[hit, None].astype(np.float64) * rays.directions[hit]
    n = (p - centers[idx]) / radii[idx, None] if hits.n_world is None else hits.n_world[hit]
    p_world[hit] = p
    with np.errstate(invalid="ignore", divide="ignore"):
        n_world[hit] = n / np.linalg.norm(n, axis=1, keepdims=True)
    return Surface(p_world, n_world)


def shade(scene: Scene, rays: Rays, hits: Hits, surface: Surface | None, intersect: IntersectFn,
          rng: np.random.Generator | None = None, *, shader_class: type[NumpyShader] | None = None,
          log: TraceLog | None = None, pixels: np.ndarray | None = None) -> np.ndarray:
    """Radiance (N, 3) float64 along each ray: one sample where the scene needs
    sampling (``rng`` required), else the exact value. ``surface`` is needed only
    when :attr:`Scene.needs_surface`. ``shader_class``: :class:`NumpyShader` or a
    subclass with some of its parts replaced (the self-test's faults). ``log``:
    where the shadow and secondary queries and their answers are recorded; ``pixels``: the pixel of each ray
    there (default ``0 .. N-1``: ``rays`` are the whole image; a block of it passes its own)."""
    shader = (shader_class or NumpyShader)(scene, intersect, rng, log)
    return shader.radiance(rays, hits, surface, depth=1, pixels=pixels)


def point_light_falloff(distance2: np.ndarray) -> np.ndarray:
    """Inverse-square law: irradiance from a point light falls as 1/d^2."""
    return 1.0 / distance2


def _face_forward(n: np.ndarray, d: np.ndarray) -> np.ndarray:
    return np.where(_dot(n, d)[:, None] > 0, -n, n)


def fresnel_dielectric(cos_i, eta, xp=np):
    """Unpolarized Fresnel reflectance of a smooth dielectric interface and the
    cosine of the transmitted direction (0 under total internal reflection).
    ``cos_i > 0`` on the incident side, ``eta = n_t / n_i`` (pbrt-v4 FrDielectric).
    ``xp``: numpy, or anything with its ``where``, ``sqrt`` and ``clip`` (the
    Dr.Jit shader passes one, so both shaders run these lines)."""
    sin2_t = (1 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1
    cos_t = xp.sqrt(xp.clip(1 - sin2_t, 0, None))
    r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    return xp.where(tir, 1.0, (r_parl * r_parl + r_perp * r_perp) / 2), xp.where(tir, 0.0, cos_t)


def _cosine_directions(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cosine-weighted directions around unit normals ``n`` (Malley's method)."""
    u1, u2 = rng.random(len(n)), rng.random(len(n))
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u1)], axis=1)
    helper = np.where(np.abs(n[:, :1]) > 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    t = np.cross(helper, n)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return local[:, :1] * t + local[:, 1:2] * b + local[:, 2:] * n


MAX_TRACED_RAYS = 1 << 18
"""Rays per kind a :class:`TraceLog` keeps: every ray of the shipped scenes (at most 60,000 by the bound of
:meth:`TraceLog.for_image`), and at most about 10 MiB (40 to 44 bytes a ray) for any image."""


def sampling_stride(pixels: int, rays_per_pixel: int, max_rays: int) -> int:
    """The smallest stride ``s`` such that the pixels ``0, s, 2s, ...`` of an image of ``pixels`` pixels, each
    with at most ``rays_per_pixel`` rays of a kind, have at most ``max_rays`` of them: 1 when every ray fits."""
    kept_pixels = max(1, max_rays // max(rays_per_pixel, 1))
    return max(1, -(-pixels // kept_pixels))


class TraceLog:
    """Every query the shader put to the intersector under test beyond the primary rays, with its answer and
    the pixel (primary ray) each ray serves, by kind: ``shadow`` (one per light and lit point) and
    ``secondary`` (reflected and refracted rays). The pixels let the report say, per pixel, which of its
    shadow or secondary rays the judge found wrong.

    At most ``max_rays`` rays per kind are kept, so that a large or sampled image's log stays small: the rays
    of the pixels that are multiples of the kind's stride (``strides``, default 1: every ray; :meth:`for_image`
    picks the smallest that fits an upper bound of the rays, a spread sample of the whole image), and beyond
    ``max_rays`` none (a safety net that a stride from a true bound never reaches). The log is the same
    whatever blocks of pixels the image is shaded in: each pass (one light's shadow rays, or one bounce's
    secondary rays, at one place of the path tree: ``key``) joins its blocks' rays in pixel order, and
    :attr:`entries` lists the passes in the order one whole-image pass traces them."""

    KINDS = ("shadow", "secondary")

    def __init__(self, max_rays: int = MAX_TRACED_RAYS, strides: dict[str, int] | None = None):
        self.max_rays = max_rays
        self.strides = {kind: 1 for kind in self.KINDS} | (strides or {})
        self._passes: dict[str, dict[tuple, list[tuple[Query, Hits, np.ndarray]]]] = {k: {} for k in self.KINDS}

    @classmethod
    def for_image(cls, scene: Scene, pixels: int, max_rays: int = MAX_TRACED_RAYS) -> TraceLog:
        """A log for shading ``pixels`` primary rays of ``scene``, strided by an upper bound of each kind's
        rays: a path is one chain of segments (a mirror or glass continues it along one ray, every other
        material ends it), so a pixel has at most one shadow ray per light (at the diffuse surface that ends
        its path) and one secondary ray per bounce (``max_depth - 1``)."""
        per_pixel = {"shadow": len(scene.lights), "secondary": max(0, scene.render.max_depth - 1)}
        return cls(max_rays, {kind: sampling_stride(pixels, rays, max_rays) for kind, rays in per_pixel.items()})

    @property
    def entries(self) -> dict[str, list[tuple[Query, Hits, np.ndarray]]]:
        """Per kind, one ``(query, hits, pixels)`` per pass, in the order one whole-image pass traces them."""
        for passes in self._passes.values():
            for key, parts in passes.items():
                if len(parts) > 1:
                    passes[key] = [_joined(parts)]
        return {kind: [passes[key][0] for key in sorted(passes)] for kind, passes in self._passes.items()}

    def part(self) -> TraceLog:
        """An empty log of the same strides, for a tile of the image shaded apart and then :meth:`join` ed."""
        return TraceLog(self.max_rays, self.strides)

    def join(self, other: TraceLog) -> None:
        """Add the rays of ``other`` (a :meth:`part`), whose pixels follow this log's, pass by pass; beyond
        ``max_rays`` a kind keeps none, as :meth:`record` would not."""
        for kind, passes in other._passes.items():
            for key, parts in passes.items():
                for query, hits, pixels in parts:
                    keep = max(0, self.max_rays - self.rays(kind))
                    if keep < len(query):
                        query = Query(query.origins[:keep], query.directions[:keep], query.centers, query.radii,
                                      query.tmin, query.tmax)
                        hits, pixels = Hits(hits.t_param[:keep], hits.index[:keep]), pixels[:keep]
                    if len(query):
                        self._passes[kind].setdefault(key, []).append((query, hits, pixels))

    def rays(self, kind: str) -> int:
        return sum(len(q) for parts in self._passes[kind].values() for q, _, _ in parts)

    def record(self, kind: str, query: Query, t, index, pixels=None, key: tuple = ()) -> None:
        """Keep ``query``'s rays of the sampled pixels with the answer (``t``, ``index``); ``pixels``: the
        primary ray of each (-1 where unknown: kept only at stride 1); ``key``: the pass they belong to, a
        tuple that sorts in the order of the passes (:meth:`NumpyShader.radiance`)."""
        pixels = np.full(len(query), -1, dtype=np.int64) if pixels is None else np.asarray(pixels, dtype=np.int64)
        stride = self.strides[kind]
        keep = np.arange(len(query)) if stride == 1 else np.flatnonzero(pixels % stride == 0)
        keep = keep[:max(0, self.max_rays - self.rays(kind))]
        if keep.size == 0:
            return
        if keep.size == len(query):
            keep = slice(None)  # views: no copy of a pass that is kept whole
        self._passes[kind].setdefault(key, []).append((
            Query(query.origins[keep], query.directions[keep], query.centers, query.radii, query.tmin, query.tmax),
            Hits(np.asarray(t)[keep], np.asarray(index, dtype=np.int32)[keep]), pixels[keep]))


def _joined(parts: list[tuple[Query, Hits, np.ndarray]]) -> tuple[Query, Hits, np.ndarray]:
    """One pass's blocks as one: the same spheres and interval, the rays in block order."""
    first = parts[0][0]
    query = Query(np.concatenate([q.origins for q, _, _ in parts]), np.concatenate([q.directions for q, _, _ in parts]),
                  first.centers, first.radii, first.tmin, first.tmax)
    hits = Hits(np.concatenate([h.t_param for _, h, _ in parts]), np.concatenate([h.index for _, h, _ in parts]))
    return query, hits, np.concatenate([p for _, _, p in parts])


class NumpyShader:
    """The shader of the module docstring, on numpy arrays. Its parts are the seams a variant replaces in a
    subclass (:mod:`harness.selftest` plants its faults so): :attr:`falloff` (a point light's),
    :attr:`ray_epsilon` (the spawn offset's scale), :attr:`fresnel`, :meth:`visible` (a shadow ray's test)
    and :meth:`mirror`."""

    falloff = staticmethod(point_light_falloff)
    ray_epsilon = RAY_EPSILON
    fresnel = staticmethod(fresnel_dielectric)

    def __init__(self, scene: Scene, intersect: IntersectFn, rng, log: TraceLog | None = None):
        self.scene, self.intersect, self.rng, self.log = scene, intersect, rng, log
        self.centers, self.radii = scene.sphere_arrays()
        materials = [scene.material_of(i) for i in range(len(scene.spheres))]
        self.kinds = np.array([m.type for m in materials] + ["none"])
        self.colours = np.array([m.color for m in materials] + [(0.0, 0.0, 0.0)])
        self.iors = np.array([m.ior for m in materials] + [1.0])
        self.one_sided = np.array([not m.two_sided for m in materials] + [False])
        env = scene.lights_of("constant")
        self.env = np.asarray(env[0].radiance) if env else None
        self.max_depth = scene.render.max_depth
        # The primary ray (pixel) of each row being shaded, and of each shadow ray about to be traced, and the
        # key of the pass being traced (``_path``: the place in the path tree; a shadow pass adds its light):
        # what the log records beside the rays (the seams' signatures stay as they are).
        self._pixels = self._shadow_pixels = None
        self._path = self._shadow_path = ()

    def _trace(self, origins: np.ndarray, directions: np.ndarray) -> tuple[Rays, Hits, Surface]:
        rays = Rays(origins.astype(np.float32), directions.astype(np.float32), 0.0, np.inf)
        t, index = self.intersect(rays.origins, rays.directions, self.centers, self.radii, 0.0, np.inf)
        hits = Hits(np.asarray(t), np.asarray(index, dtype=np.int32))
        if self.log is not None:
            self.log.record("secondary", rays.against(self.centers, self.radii), t, index, self._pixels, self._path)
        return rays, hits, surface_at(self.scene, rays, hits)

    def spawn(self, p: np.ndarray, n: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Mitsuba's ``spawn_ray`` origin: off the surface on the side ``d`` leaves to."""
        offset = (1 + np.abs(p).max(axis=1, keepdims=True)) * self.ray_epsilon
        side = np.where(_dot(n, d)[:, None] >= 0, 1.0, -1.0)
        return p + side * n * offset

    def visible(self, origins: np.ndarray, directions: np.ndarray, tmax: float) -> np.ndarray:
        """Whether each shadow ray reaches ``tmax`` unblocked, traced by the intersector under test."""
        o, d = origins.astype(np.float32), directions.astype(np.float32)
        t, blocker = self.intersect(o, d, self.centers, self.radii, 0.0, tmax)
        if self.log is not None:
            self.log.record("shadow", Query(o, d, self.centers, self.radii, 0.0, float(tmax)), t, blocker,
                            self._shadow_pixels, self._shadow_path)
        return np.asarray(blocker) < 0

    def radiance(self, rays: Rays, hits: Hits, surface: Surface | None, depth: int,
                 pixels: np.ndarray | None = None) -> np.ndarray:
        """Radiance along ``rays`` at path depth ``depth``; ``pixels``: the primary ray of each (default: they
        are the primary rays). The passes it traces are keyed ``path + (m,)`` (``path``: its own place,
        ``()`` at the camera; ``m``: the material's rank below), a shadow pass adding its light's index and a
        bounce's passes extending its key, so that the keys sort in the order the passes are traced here."""
        radiance = np.zeros((len(rays), 3))
        pixels = np.arange(len(rays)) if pixels is None else pixels
        if depth > self.max_depth:
            return radiance
        kind = self.kinds[hits.index]  # index -1 picks the trailing "none"
        if self.env is not None:
            radiance[kind == "none"] = self.env
        flat = kind == "flat"
        if flat.any():
            f = rays.origins[flat].astype(np.float64) - self.centers[hits.index[flat]]
            outside = _dot(f, f) > self.radii[hits.index[flat]].astype(np.float64) ** 2
            radiance[flat] = self.colours[hits.index[flat]] * outside[:, None]
        if depth + 1 > self.max_depth:
            return radiance
        d = rays.directions.astype(np.float64)
        path = self._path
        shaders = (("diffuse", self._diffuse), ("mirror", self.mirror), ("dielectric", self._dielectric))
        for rank, (name, shader) in enumerate(shaders):
            rows = np.flatnonzero(kind == name)
            if name == "diffuse" and rows.size and self.scene.lights:
                rows = rows[self._front_or_two_sided(rows, hits, surface, d)]
            if rows.size and (name != "diffuse" or self.scene.lights):
                self._pixels, self._path = pixels[rows], path + (rank,)
                radiance[rows] = shader(d[rows], surface.p_world[rows], surface.n_world[rows],
                                        self.colours[hits.index[rows]], self.iors[hits.index[rows]], depth)
        self._path = path
        return radiance

    def _front_or_two_sided(self, rows, hits, surface, d) -> np.ndarray:
        """Which of the diffuse ``rows`` gather light: all of a two-sided material; of a one-sided one, those
        seen from the front, ``n.d < 0`` (Mitsuba's ``cos_theta_i > 0``); the rest stay black."""
        one_sided = self.one_sided[hits.index[rows]]
        keep = np.ones(len(rows), dtype=bool)
        if one_sided.any():
            keep[one_sided] = _dot(surface.n_world[rows[one_sided]], d[rows[one_sided]]) < 0
        return keep

    def _diffuse(self, d, p, n, albedo, _ior, depth) -> np.ndarray:
        n_face = _face_forward(n, d)
        origins = self.spawn(p, n_face, n_face)
        radiance = np.zeros_like(p)
        for k, light in enumerate(self.scene.lights):
            self._shadow_path = self._path + (k,)
            if light.type == "constant":
                directions = _cosine_directions(n_face, self.rng)
                self._shadow_pixels = self._pixels
                visible = self.visible(origins, directions, np.inf)
                radiance[visible] += albedo[visible] * np.asarray(light.radiance)
                continue
            if light.type == "point":
                to_light = np.asarray(light.position) - p
                distance2 = _dot(to_light, to_light)
                cos_theta = _dot(n_face, to_light) / np.sqrt(distance2)
                scale = np.asarray(light.intensity)[None, :] * self.falloff(distance2)[:, None]
            else:
                to_light = np.broadcast_to(-np.asarray(light.direction), p.shape)
                cos_theta = _dot(n_face, to_light)
                scale = np.broadcast_to(np.asarray(light.irradiance), p.shape)
            lit = np.flatnonzero(cos_theta > 0)
            if lit.size == 0:
                continue
            self._shadow_pixels = None if self._pixels is None else self._pixels[lit]
            if light.type == "point":
                # Unnormalized, so the light is at t = 1 (Mitsuba's spawn_ray_to).
                shadow_dirs = np.asarray(light.position) - origins[lit].astype(np.float32).astype(np.float64)
                visible = lit[self.visible(origins[lit], shadow_dirs, 1.0 - SHADOW_EPSILON)]
            else:
                visible = lit[self.visible(origins[lit], to_light[lit], np.inf)]
            radiance[visible] += albedo[visible] / np.pi * scale[visible] * cos_theta[visible, None]
        return radiance

    def _continue(self, origins, directions, depth) -> np.ndarray:
        pixels = self._pixels  # the rows being shaded; radiance() below moves it to the next bounce's rows
        rays, hits, surface = self._trace(origins, directions)
        return self.radiance(rays, hits, surface, depth + 1, pixels)

    def mirror(self, d, p, n, reflectance, _ior, depth) -> np.ndarray:
        d_unit = d / np.linalg.norm(d, axis=1, keepdims=True)
        reflected = d_unit - 2 * _dot(d_unit, n)[:, None] * n
        return reflectance * self._continue(self.spawn(p, n, reflected), reflected, depth)

    def _dielectric(self, d, p, n, _colour, ior, depth) -> np.ndarray:
        d_unit = d / np.linalg.norm(d, axis=1, keepdims=True)
        entering = _dot(d_unit, n) < 0
        n_face = np.where(entering[:, None], n, -n)
        eta = np.where(entering, ior, 1 / ior)
        cos_i = -_dot(d_unit, n_face)
        fresnel, cos_t = self.fresnel(cos_i, eta)
        reflect = self.rng.random(len(d)) < fresnel
        reflected = d_unit + 2 * cos_i[:, None] * n_face
        refracted = d_unit / eta[:, None] + (cos_i / eta - cos_t)[:, None] * n_face
        directions = np.where(reflect[:, None], reflected, refracted)
        return self._continue(self.spawn(p, n_face, directions), directions, depth)
