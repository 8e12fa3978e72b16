"""One scene's tiles of image rows rendered and judged (:class:`TileJudge`), in this process or, for a large
image, in forked worker processes (:func:`judge_tiles`, :mod:`harness.forked`), and what the scene keeps of
them joined in tile order: :func:`harness.run.run_scene`'s loop.

The workers are forked after the first tile, which makes the maps' files and fixes the entrant's precision;
each writes its tiles' rows into the scene's maps on disk (:mod:`harness.scene_maps`: rows no other tile
writes) and sends back what the scene reduces of a tile (:class:`Tile`: the tallies, the peers' errors, the
sampled patches, the luminance rows, the traced rays, custom.exr's planes), which the parent joins in tile
order, so that every number and file is the one a sequential run gives (tests/test_run_tiles.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from harness.compare.hits import REFERENCE_WRONG, HitTally, compare_hits
from harness.compare.images import ImageTally, compare_images
from harness.compare.metrics import lit_luminance
from harness.compare.reach import exact_sphere_errors
from harness.compare.sampled import Patches
from harness.custom.render import TRACE_SEED, CustomRenderer
from harness.custom.shade import TraceLog, shade
from harness.entrants import Intersector, resolve
from harness.forked import Jobs, cores, fork_is_safe
from harness.plan import Plan
from harness.rays import primary_rays
from harness.reference_content import ContentCheck
from harness.report.viewer_data import VIEWER_ONLY, omitted_because
from harness.scene import REFERENCE_PEER, OutOfReach, Scene
from harness.scene_maps import SceneMaps
from harness.store import WRITTEN, ReferenceRows, RowWriter, render_channels

@dataclass
class Tile:
    """What a tile's judgement leaves for the whole scene (the maps are written as it is judged)."""

    rows: slice
    hit_tally: HitTally
    image_tally: ImageTally | None = None
    peer_errors: dict[str, np.ndarray] = field(default_factory=dict)
    patches: tuple[Patches, Patches] | None = None
    """The custom and the reference radiance at the sampled pixels of these rows."""
    luminance: np.ndarray | None = None
    """The reference's lit luminance of these rows, where the image metrics need the whole image's."""
    log: TraceLog | None = None
    planes: dict[str, np.ndarray] | None = None
    """custom.exr's float32 planes of these rows (:func:`harness.store.render_channels`)."""
    content: ContentCheck | None = None
    """The check of the reference's values at these rows (a tile that fails it is not judged)."""
    seconds: dict[str, float] = field(default_factory=dict)
    """Per stage, the time a worker took (empty for a tile judged in this process, whose clock is the run's)."""


class TileJudge:
    """A scene's tiles, each rendered by ``renderer`` and judged against ``reference`` (:meth:`judge`); the
    scene's tallies, patches, luminance and trace log, joined from them in tile order (:meth:`join`), and the
    custom render written to ``exr_path`` as they are (:class:`harness.store.RowWriter`: the file appears at
    :meth:`commit`; leaving the ``with`` block without one leaves nothing)."""

    def __init__(self, scene: Scene, renderer: CustomRenderer, intersector: Intersector, reference: ReferenceRows,
                 plan: Plan, maps: SceneMaps, sample, luminance: np.ndarray | None, exr_path: Path):
        self.scene, self.renderer, self.intersector, self.reference = scene, renderer, intersector, reference
        self.plan, self.maps, self.exr_path, self.exr = plan, maps, exr_path, None
        self.shape = (scene.camera.height, scene.camera.width)
        self.log = TraceLog.for_image(scene, self.shape[0] * self.shape[1])
        self.trace_rng = np.random.default_rng([TRACE_SEED])  # drawn tile after tile (a sequential run's)
        self.hit_tally, self.image_tally, self.peer_errors = HitTally(), ImageTally(), {}
        self.sample, self.patches = sample, (Patches(sample), Patches(sample))
        self.luminance = luminance
        # Which spheres are mirrors or glass, by sphere index (the last entry: a miss).
        self.specular_sphere = np.isin(
            np.array([scene.material_of(i).type for i in range(len(scene.spheres))] + ["none"]),
            ("mirror", "dielectric"))
        self.precision = self.thresholds = self.spp = None
        self.content = reference.content.part()
        """The reference's values checked so far, joined in tile order: once one fails, the tiles are checked
        and no longer judged, and the run refuses the reference with the whole file's tally
        (:meth:`refuse_reference`)."""
        self.last = None
        """The last tile judged in this process, ``(rays, custom, mitsuba)``, where all are (a Monte Carlo
        scene's whole image); None where workers judged the tiles."""

    def judge(self, rows: slice, clock) -> Tile:
        """Render and judge image rows ``rows``, write their maps; ``clock``: a
        :class:`harness.run_tiles.StageClock`."""
        scene, width, height = self.scene, self.shape[1], self.shape[0]
        ray_rows = slice(rows.start * width, rows.stop * width)
        with clock("reference"):
            mitsuba, content = self.reference.checked_rows(rows)
        if mitsuba is None or not self.content.clean:
            return Tile(rows, HitTally(), content=content)  # a reference that will be refused: checked only
        log = self.log.part()
        with clock("rays"):
            rays = primary_rays(scene.camera, rows)
        with clock("custom"):
            custom = self.renderer.render(scene, rays, log=log, first_pixel=ray_rows.start)
        if self.precision is None:
            self.precision, self.spp = self.intersector.precision_of(custom.hits.t_param), custom.spp
            self.thresholds = scene.gates[self.precision]
        thresholds = self.thresholds
        tile = Tile(rows, HitTally(), log=log, content=content)
        with clock("compare"):
            hits = compare_hits(scene, rays, custom, mitsuba, precision=self.precision, thresholds=thresholds,
                                clock=clock, first_ray=ray_rows.start)
            tile.hit_tally = hits.tally
            if self.precision in scene.reach:
                tile.peer_errors = _peer_errors(scene, rays, scene.reach[self.precision], hits.oracle, mitsuba)
        _fill_hit_maps(self.maps, rows, hits, custom, mitsuba, self.shape)
        if self.plan.traces:
            with clock("traced"):
                tile.log = self.renderer.traced_rays(scene, rays, custom, log=log, first_pixel=ray_rows.start,
                                                     rng=self.trace_rng)
        if self.plan.deterministic_shading:
            with clock("compare"):
                specular = self.specular_sphere[mitsuba.hits.index].reshape(-1, width)
                pixels = compare_images(custom.radiance, mitsuba.radiance,
                                        hit_disagree=(custom.hits.index != mitsuba.hits.index).reshape(-1, width),
                                        abs_tol=thresholds["pixel_abs_tol"], rel_tol=thresholds["pixel_rel_tol"],
                                        secondary=specular if self.plan.has("secondary") else None,
                                        reference_wrong=hits.ray_class.reshape(-1, width) == REFERENCE_WRONG)
                tile.image_tally = pixels.tally
                tile.patches = (Patches(self.sample), Patches(self.sample))
                tile.patches[0].fill(rows, custom.radiance)
                tile.patches[1].fill(rows, mitsuba.radiance)
                if self.luminance is not None:
                    tile.luminance = lit_luminance(mitsuba.radiance)
            for key, values in (("custom", custom.radiance), ("reference", mitsuba.radiance),
                                ("abs_err", pixels.abs_err), ("over_tolerance", pixels.over_tolerance)):
                self.maps.fill(key, rows, values, height)
            if self.plan.has("secondary"):
                self.maps.fill("secondary_pixels", rows, specular, height)  # their failures: the secondary stage's
        tile.planes = render_channels(custom, (rows.stop - rows.start, width))
        self.last = (rays, custom, mitsuba)
        return tile

    def join(self, tile: Tile) -> None:
        """Add ``tile``, which follows the tiles joined so far (only its reference check, once one failed)."""
        self.content.join(tile.content)
        if not self.content.clean:
            return
        self.hit_tally.join(tile.hit_tally)
        for name, errors in tile.peer_errors.items():
            self.peer_errors.setdefault(name, []).append(errors)
        if tile.image_tally is not None:
            self.image_tally.join(tile.image_tally)
        if tile.patches is not None:
            for whole, part in zip(self.patches, tile.patches):
                whole.join(part)
        if tile.luminance is not None:
            self.luminance[tile.rows] = tile.luminance
        if tile.log is not None:
            self.log.join(tile.log)
        if self.exr is None:
            self.exr = RowWriter(self.exr_path, list(tile.planes), self.shape,
                                 {"intersector": self.intersector.name, "spp": str(self.spp)}, WRITTEN)
        self.exr.write(tile.planes)
        tile.planes = None

    def refuse_reference(self) -> None:
        """Raise :class:`~harness.errors.ReferenceStoreError` where a value of the reference failed its check
        (every tile joined): the message a whole-file check gives."""
        self.content.refuse_values()

    def commit(self) -> None:
        """Make custom.exr (every tile joined)."""
        self.exr.commit()

    def __enter__(self) -> TileJudge:
        return self

    def __exit__(self, *exc) -> None:
        if self.exr is not None:
            self.exr.__exit__(*exc)



FORK_PIXELS_MIN = 1 << 19
"""Images of fewer pixels are judged in this process, whatever the cores: forking, and the maps on disk that
workers fill, cost about what they save there. Measured on 2 cores, `harness run` in turn against forked
(medians of 3 interleaved runs): 512 x 384 at 256 spheres 4.67 s against 4.80 s, 640 x 480 at 3 spheres 3.36 s
against 3.57 s; 1024 x 768 at 3 spheres 4.97 s against 5.00 s, at 64 spheres 6.45 s against 5.46 s, at 256
spheres 9.88 s against 8.26 s."""


def workers_for(scene: Scene, renderer: CustomRenderer, plan: Plan) -> int:
    """How many processes judge the tiles after the first (:func:`judge_tiles`): one per core for an image of
    :data:`FORK_PIXELS_MIN` pixels or more where forking is safe, else 1 (this one)."""
    pixels = scene.camera.width * scene.camera.height
    if pixels < FORK_PIXELS_MIN or scene.camera.height < 2 or plan.has("monte_carlo") or not fork_is_safe():
        return 1  # a Monte Carlo estimate draws whole-image passes: one tile
    if renderer.intersector.kind != "numpy":
        return 1  # Dr.Jit runs its kernels on every core already; a plugin's sandbox is one pipe
    if plan.traces and renderer.shade is not shade:
        return 1  # its traced rays draw one random stream tile after tile
    return cores()


def _judge_in_worker(judge: TileJudge, rows: slice) -> Tile:
    clock = StageClock()
    tile = judge.judge(rows, clock)
    tile.seconds = clock.seconds
    return tile


def judge_tiles(judge: TileJudge, tiles: list[slice], clock, workers: int = 1) -> None:
    """Judge ``tiles`` (the scene's, in order) and join them into ``judge``, here; or, for ``workers`` more
    than one (:func:`workers_for`; the maps must be on disk), the same rows re-cut (:func:`tiles_for_workers`),
    the first here and the rest in that many processes, the stages' times of the workers going to ``clock``
    as their shares of the wall time the workers took (:meth:`StageClock.share`)."""
    if workers > 1:
        tiles = tiles_for_workers(tiles, workers)
    for rows in tiles if workers == 1 else tiles[:1]:
        tile = judge.judge(rows, clock)
        with clock("report"):  # custom.exr's rows
            judge.join(tile)
    if workers == 1:
        return
    judge.last = None  # not carried into the workers (a Monte Carlo scene, which needs it, is one tile)
    began, seconds = time.perf_counter(), {}
    with Jobs([partial(_judge_in_worker, judge, rows) for rows in tiles[1:]], workers) as jobs:
        for tile in jobs.results():  # in tile order, whichever worker finishes first
            judge.join(tile)
            for stage, value in tile.seconds.items():
                seconds[stage] = seconds.get(stage, 0.0) + value
    clock.share(seconds, time.perf_counter() - began)


FIRST_TILE_SHARE = 16
"""Where workers judge the tiles, the first, judged here while they wait, is this fraction of a tile."""


def tiles_for_workers(tiles: list[slice], workers: int) -> list[slice]:
    """The rows of ``tiles`` cut again for ``workers`` processes: a first tile of 1/:data:`FIRST_TILE_SHARE`
    of a tile's rows (it makes the maps' files; the workers wait for it), then the rest in a multiple of
    ``workers`` tiles of equal rows, none larger than those of ``tiles``, so that no worker waits for the
    last round. Every number is the same whatever the tiles (:mod:`harness.run`)."""
    rows_per_tile = tiles[0].stop - tiles[0].start
    height = tiles[-1].stop
    first = min(height - 1, max(1, rows_per_tile // FIRST_TILE_SHARE))
    rest = height - first
    count = -(-rest // rows_per_tile)
    count = -(-count // workers) * workers
    step = -(-rest // count)
    return [slice(0, first)] + [slice(start, min(start + step, height)) for start in range(first, height, step)]


class StageClock:
    """Wall time per stage of the main job (``with clock("custom"): ...``);
    a stage measured inside another (the oracle inside ``compare``) is
    subtracted from it, so the parts add up to the total."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._stack: list[tuple[str, float]] = []

    def start(self, stage: str) -> None:
        self._stack.append((stage, time.perf_counter()))

    def stop(self) -> None:
        stage, began = self._stack.pop()
        elapsed = time.perf_counter() - began
        self.seconds[stage] = self.seconds.get(stage, 0.0) + elapsed
        if self._stack:  # not the parent's own time
            parent = self._stack[-1][0]
            self.seconds[parent] = self.seconds.get(parent, 0.0) - elapsed

    def share(self, seconds: dict[str, float], wall: float) -> None:
        """Add ``seconds``, stages timed in processes that ran side by side for ``wall`` seconds, as their
        shares of ``wall`` (each scaled by ``wall / sum(seconds)``), so that the parts still add up to the
        total and a stage's figure is the wall time it accounts for."""
        total = sum(seconds.values())
        for stage, value in seconds.items():
            self.seconds[stage] = self.seconds.get(stage, 0.0) + (value * wall / total if total > 0 else 0.0)

    def __call__(self, stage: str):
        clock = self

        class _Span:
            def __enter__(self):
                clock.start(stage)

            def __exit__(self, *exc):
                clock.stop()

        return _Span()

    @property
    def total(self) -> float:
        return sum(self.seconds.values())


def _fill_hit_maps(maps: SceneMaps, rows: slice, hits, custom, mitsuba, shape: tuple[int, int]) -> None:
    """Image rows ``rows`` of the maps the report draws of the primary hits: per pixel the hit class and the
    relative ``t`` error, per ray each side's answer, the oracle's and the custom side's verdict and normals
    (those only the viewer shows, :data:`~harness.report.viewer_data.VIEWER_ONLY`, where it is drawn)."""
    height, width = shape
    viewer = omitted_because(shape) is None
    for key, values in (("ray_class", hits.ray_class), ("t_rel_err", hits.t_rel_err)):
        maps.fill(key, rows, values.reshape(-1, width), height)
    for key, values in (("custom_label", hits.custom.label), ("normal_err", hits.normal_err),
                        ("custom_normal", None if custom.surface is None else custom.surface.n_world),
                        ("custom_t", custom.hits.t_param), ("custom_index", custom.hits.index),
                        ("reference_t", mitsuba.hits.t_param), ("reference_index", mitsuba.hits.index),
                        ("exact_t", hits.oracle.t_float64), ("exact_index", hits.oracle.index)):
        if key in VIEWER_ONLY and not viewer:
            continue
        if values is None:
            maps.put(key, None)  # the same for every tile: the first, judged in the parent, puts it
        else:
            maps.fill(key, slice(rows.start * width, rows.stop * width), values, height * width)


def _peer_errors(scene: Scene, rays, reach: OutOfReach, oracle, reference) -> dict[str, np.ndarray]:
    """Each peer's :func:`harness.compare.reach.exact_sphere_errors` on ``rays``: the registered formulations
    traced now, Mitsuba's from the stored reference (``reference``: its rows of ``rays``)."""
    query = rays.against(*scene.sphere_arrays())
    return {name: exact_sphere_errors(reference.hits if name == REFERENCE_PEER else query.answer(resolve(name)),
                                      oracle) for name in reach.peers}
