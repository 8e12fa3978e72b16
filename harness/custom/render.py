"""The subject under test, end to end: camera rays -> closest hits -> shading.

Only what the scene's plan (:mod:`harness.plan`) needs is computed: no
normals without lights or bounces, no radiance without a shading stage, and
``spp`` samples per pixel only where a stage needs sampling.

The primary hits, their surface and a deterministic scene's radiance are computed in blocks of rays
(:data:`NUMPY_RAYS_PER_PASS` or :data:`MAX_RAYS_PER_PASS`, as the shader's passes) filled into whole-image
arrays, so that the transient memory is a block's whatever the image's size; each is a per-ray value, so the
same bits as in one pass. The shadow and secondary rays the numpy shader traces are logged the same whatever
the blocks (:class:`~harness.custom.shade.TraceLog`: every ray where they fit, else a stride of pixels fixed in
advance). The Monte Carlo estimate draws its samples as before, in passes of whole-image samples.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Callable

import numpy as np

from harness.blocks import blocks
from harness.custom import drjit_backend
from harness.custom.shade import TraceLog, shade, surface_at
from harness.entrants import Intersector
from harness.estimators import mean_var_from_sums
from harness.plan import plan_scene
from harness.rays import Rays, primary_rays, rays_through
from harness.records import Hits, Render, Surface
from harness.scene import Scene

TRACE_SEED = 7
"""The seed of :meth:`CustomRenderer.traced_rays`' one sample: the same rays every run."""

ShadeFn = Callable[..., np.ndarray]
"""``shade(scene, rays, hits, surface, intersect, rng=None) -> radiance`` (N, 3): :func:`harness.custom.shade.shade`
or :func:`harness.custom.drjit_shade.shade`, or a variant of them."""

MAX_RAYS_PER_PASS = 1 << 20
"""Monte Carlo samples are shaded in passes of at most this many rays (memory), on Dr.Jit:
each pass is one kernel launch, so larger is faster (measured up to 2^20)."""
NUMPY_RAYS_PER_PASS = 1 << 17
"""The numpy shader's pass size: its arrays stay in cache (measured on the shipped Monte Carlo
scenes, 2 cores, noisy: 2^17 rays per pass as fast as 2^20 or up to 20 % faster, and faster than
2^13 or one image per pass)."""


def shader_for(intersector) -> ShadeFn:
    """The shader that goes with ``intersector``: the Dr.Jit one
    (:mod:`harness.custom.drjit_shade`, one kernel) for a ``*-drjit`` intersector,
    numpy's (:mod:`harness.custom.shade`) for every other."""
    if drjit_backend.is_drjit(intersector):
        from harness.custom import drjit_shade
        return drjit_shade.shade
    return shade


@dataclass(frozen=True)
class CustomRenderer:
    """The subject under test, end to end: ``intersector`` for every ray (camera, shadow, secondary) and
    ``shader`` for the colour (default: :func:`shader_for` the intersector). Both are arguments, so a variant
    (the self-test's faults) is passed in, never patched in. ``rays_per_block``: the rays traced and shaded at
    a time outside the Monte Carlo estimate (default: the shader's pass size, :func:`_rays_per_pass`); the
    results do not depend on it."""

    intersector: Intersector
    shader: ShadeFn | None = None
    rays_per_block: int | None = None

    @property
    def shade(self) -> ShadeFn:
        return self.shader or shader_for(self.intersector)

    def render(self, scene: Scene, rays: Rays | None = None, *, spp: int | None = None, seed: int = 0,
               log: TraceLog | None = None, first_pixel: int = 0) -> Render:
        """Render ``scene`` on ``rays`` (default: the harness's primary rays). ``log``, ``first_pixel``: where
        ``rays`` are the primary rays of the pixels from ``first_pixel`` on, of a tile of the image, the
        whole image's trace log that the numpy shader's rays of this tile join (default: a log of these
        rays alone, numbered from 0)."""
        plan = plan_scene(scene)
        rays = primary_rays(scene.camera) if rays is None else rays
        block = self.rays_per_block or _rays_per_pass(self.intersector)
        hits, surface = self._primary(scene, rays, block)
        shape = (len(rays) // scene.camera.width, scene.camera.width, 3)  # the rows of a tile, or every row
        if not plan.has("shading"):
            return Render(hits, surface, None)
        if not plan.has("monte_carlo"):
            # The numpy shader records the rays it traces: the very log traced_rays would trace again.
            if self.shade is not shade:
                log = None
            elif log is None:
                log = TraceLog.for_image(scene, len(rays))

            def radiance(s: slice) -> tuple[np.ndarray]:
                args = (scene, _rows(rays, s), _rows(hits, s), _rows(surface, s), self.intersector)
                if log is None:
                    return (self.shade(*args),)
                return (shade(*args, log=log, pixels=np.arange(s.start, s.stop) + first_pixel),)

            image = _in_blocks(len(rays), block, radiance)[0].reshape(shape)
            if log is not None and surface is not None:
                # Shaded and logged: nothing traces from these points again (traced_rays returns the log), and
                # custom.exr stores them as float32: kept so, 12 bytes a pixel less through the judge.
                surface = Surface(surface.p_world.astype(np.float32), surface.n_world)
            return Render(hits, surface, image, trace_log=log)
        spp = scene.render.spp if spp is None else spp
        mean, variance = self.estimate(scene, rays, hits, surface, spp, seed)
        return Render(hits, surface, mean.reshape(shape), variance.reshape(shape), spp)

    def traced_rays(self, scene: Scene, rays: Rays, render: Render, seed: int = TRACE_SEED, *,
                    log: TraceLog | None = None, first_pixel: int = 0,
                    rng: np.random.Generator | None = None) -> TraceLog:
        """The shadow and secondary rays of one shading pass from ``render``'s primary hits on ``rays`` (one
        sample where the scene samples), each traced by the intersector through its contract and recorded
        with its answer: what the judge checks beyond the primary rays. The numpy shader generates them,
        whichever shader renders: the Dr.Jit one traces such rays inside its kernel, with the same formula
        lines, where no contract call could record them. The pass runs in blocks of rays, drawing one random
        stream block after block: where the image is one block (every shipped scene), the sample of one
        whole-image pass; past that, a sample that depends on the block size (and is the same every run).
        ``log``, ``first_pixel``, ``rng``: where ``rays`` are a tile's (as :meth:`render` says), the whole
        image's log and random stream that this tile's rays continue."""
        if render.trace_log is not None:  # recorded by the deterministic numpy shading of render()
            return render.trace_log
        log = TraceLog.for_image(scene, len(rays)) if log is None else log
        rng = np.random.default_rng([seed]) if rng is None else rng  # one stream, drawn block after block
        for s in blocks(len(rays), block=self.rays_per_block or NUMPY_RAYS_PER_PASS):
            block_rays, hits = _rows(rays, s), _rows(render.hits, s)
            surface = _rows(render.surface, s)
            if surface is None and scene.needs_surface:
                surface = surface_at(scene, block_rays, hits)
            pixels = np.arange(s.start, s.stop) + first_pixel
            shade(scene, block_rays, hits, surface, self.intersector, rng, log=log, pixels=pixels)
        return log

    def _primary(self, scene: Scene, rays: Rays, block: int) -> tuple[Hits, Surface | None]:
        """The intersector's closest hits of ``rays`` and, where the scene needs them, their surface,
        ``block`` rays at a time."""
        spheres = scene.sphere_arrays()

        def primary(s: slice) -> tuple:
            block_rays = _rows(rays, s)
            hits = block_rays.against(*spheres).answer(self.intersector)
            surface = surface_at(scene, block_rays, hits) if scene.needs_surface else Surface(None, None)
            return hits.t_param, hits.index, hits.n_world, surface.p_world, surface.n_world

        t_param, index, n_hit, p_world, n_world = _in_blocks(len(rays), block, primary)
        return Hits(t_param, index, n_hit), (Surface(p_world, n_world) if scene.needs_surface else None)

    def estimate(self, scene: Scene, rays: Rays, hits: Hits, surface: Surface | None, spp: int,
                 seed: int) -> tuple[np.ndarray, np.ndarray]:
        """The Monte Carlo estimate the scene's plan calls for: over each pixel's
        area when antialiased, else at its centre (``rays``, ``hits``)."""
        if scene.render.antialias:
            return self.sample_pixel_area(scene, spp, seed)
        return self.sample_radiance(scene, rays, hits, surface, spp, seed)

    def sample_pixel_area(self, scene: Scene, spp: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Box-filtered pixels: ``spp`` rays per pixel through uniform random points
        of its area, each traced and shaded; per-pixel mean and per-sample variance."""
        rng = np.random.default_rng([seed, spp, 1])
        camera = scene.camera
        spheres = scene.sphere_arrays()
        shader, intersector = self.shade, self.intersector

        def draw(k: int) -> np.ndarray:
            batch = [rays_through(camera, rng.random((camera.width * camera.height, 2))) for _ in range(k)]
            rays = Rays(np.concatenate([r.origins for r in batch]), np.concatenate([r.directions for r in batch]),
                        batch[0].t_min, batch[0].t_max)
            hits = rays.against(*spheres).answer(intersector)
            surface = surface_at(scene, rays, hits) if needs_numpy_surface(scene, intersector) else None
            return shader(scene, rays, hits, surface, intersector, rng)

        return _accumulate(camera.width * camera.height, spp, draw, _rays_per_pass(intersector))

    def sample_radiance(self, scene: Scene, rays: Rays, hits: Hits, surface: Surface | None, spp: int,
                        seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-ray mean and unbiased per-sample variance of ``spp`` independent
        radiance samples at ``rays``."""
        rng = np.random.default_rng([seed, spp])
        shader, intersector = self.shade, self.intersector
        if not needs_numpy_surface(scene, intersector):
            surface = None

        def draw(k: int) -> np.ndarray:
            tiled = Rays(np.tile(rays.origins, (k, 1)), np.tile(rays.directions, (k, 1)), rays.t_min, rays.t_max)
            tiled_hits = Hits(np.tile(hits.t_param, k), np.tile(hits.index, k))
            tiled_surface = None if surface is None else Surface(np.tile(surface.p_world, (k, 1)),
                                                                 np.tile(surface.n_world, (k, 1)))
            return shader(scene, tiled, tiled_hits, tiled_surface, intersector, rng)

        return _accumulate(len(rays), spp, draw, _rays_per_pass(intersector))


def render_custom(scene: Scene, intersector: Intersector, rays: Rays | None = None, *,
                  spp: int | None = None, seed: int = 0) -> Render:
    """Render ``scene`` with ``intersector`` and its shader on ``rays`` (default: the harness's primary rays)."""
    return CustomRenderer(intersector).render(scene, rays, spp=spp, seed=seed)


def needs_numpy_surface(scene: Scene, intersector) -> bool:
    """The numpy shader takes hit points and normals; the Dr.Jit one computes its own."""
    return scene.needs_surface and not drjit_backend.is_drjit(intersector)


def _rays_per_pass(intersector) -> int:
    return MAX_RAYS_PER_PASS if drjit_backend.is_drjit(intersector) else NUMPY_RAYS_PER_PASS


def _rows(record, s: slice):
    """``record`` (:class:`Rays`, :class:`Hits` or :class:`Surface`; or None) at rows ``s``: views, no copies."""
    if record is None:
        return None
    return replace(record, **{f.name: getattr(record, f.name)[s] for f in fields(record)
                              if isinstance(getattr(record, f.name), np.ndarray)})


def _in_blocks(n: int, size: int, compute) -> list[np.ndarray | None]:
    """``compute(s)``'s arrays (None: none) over the blocks ``s`` of ``size`` of ``n`` rays
    (:func:`harness.blocks.blocks`), filled into whole-image arrays of their type (made at the first block), so
    that only a block's temporaries exist."""
    whole = None
    for s in blocks(n, block=size):
        parts = compute(s)
        if whole is None:
            whole = [None if a is None else np.empty((n,) + np.shape(a)[1:], np.asarray(a).dtype) for a in parts]
        for out, part in zip(whole, parts):
            if out is not None:
                out[s] = part
    return whole


def _accumulate(n: int, spp: int, draw, rays_per_pass: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and per-sample variance of ``spp`` samples of ``n`` rays, drawn
    ``k`` samples at a time (``draw(k)``: (k * n, 3), sample-major) in passes of
    at most ``rays_per_pass`` rays; float64 sums (Welford is not needed at these
    counts)."""
    total, total2 = np.zeros((n, 3)), np.zeros((n, 3))
    per_pass = max(1, rays_per_pass // max(n, 1))
    done = 0
    while done < spp:
        k = min(per_pass, spp - done)
        samples = draw(k).reshape(k, n, 3)
        total += samples.sum(axis=0)
        total2 += (samples**2).sum(axis=0)
        done += k
    return mean_var_from_sums(total, total2, spp)
