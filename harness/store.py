"""Renders as multi-layer OpenEXR files, with provenance, written atomically.

Layers (all FLOAT), only those the scene's stages use (:mod:`harness.plan`):
``hit.t`` (``t_param``, inf on a miss), ``hit.index`` (sphere index, -1 on a
miss), ``hit.N.X/Y/Z`` (outward unit normal) and ``hit.P.X/Y/Z`` (hit point,
world space) always in a reference; ``R G B`` (linear radiance) with a shading
stage; ``var.R var.G var.B`` (per-sample variance of a Monte Carlo mean of
``spp`` samples) with a Monte Carlo stage. A custom render whose scene needs
no normals has no ``hit.N``/``hit.P``. Provenance is kept as string
attributes ``harness.<key>`` in the header: Mitsuba version, variant,
integrator, the layers, spp, seed, the scene's content hash, Mitsuba's
convergence study (Monte Carlo scenes) and the harness version.

A stored reference is checked (:mod:`harness.reference_content`) when it is opened
(:func:`open_reference`, which reads it a tile of rows at a time; :func:`load_reference` reads it whole; a
run checks each tile's values as it reads them for judging, :meth:`ReferenceRows.checked_rows`), so
that a corrupt or edited file is refused with one line naming the file and the
layer or header key, never judged: every layer the scene's stages need,
finite radiance and variance (an infinite reference pixel would accept any
custom value), sphere indices that are integers of the scene, a finite
positive ``t`` on every hit, and valid Monte Carlo metadata. Whether Mitsuba's
hits are *right* is the exact oracle's question (:mod:`harness.compare.hits`).

Writes go through a temporary file ``.<name>.harness-tmp-<pid>-<random>.tmp``
beside the target (:data:`harness.outputs.TEMP_MARK`); one left by a writer
that was killed is removed by the next load or write
(:func:`remove_stale_temp_files`).
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
import time
from pathlib import Path

import Imath
import numpy as np
import OpenEXR

from harness.blocks import blocks
from harness.errors import MissingReference, ReferenceStoreError, StaleReference
from harness.outputs import remove_stale_temps, temp_prefix
from harness.records import Hits, Render, Surface
from harness.reference_content import CHECKED, LAYERS, XYZ, ContentCheck, integer_key, require_layers
from harness.scene import Scene

REFERENCE_NAME = "reference.exr"
PROVENANCE_KEYS = ("mitsuba_version", "variant", "integrator", "layers", "spp", "seed", "scene_hash",
                   "harness_version")
_PREFIX = "harness."

if hasattr(OpenEXR, "set_global_thread_count"):
    # OpenEXR (de)compresses a file's line blocks on its own thread pool, which is off (0 threads) by default:
    # on 2 cores a 4096 x 4096 render of 11 channels writes in 5.1-5.5 s against 7.6-7.7 s, reads in 3.1-3.7 s
    # against 4.7-5.4 s (measured), the same bytes.
    OpenEXR.set_global_thread_count(len(os.sched_getaffinity(0)))



_FORK_PAUSED = [0]
"""The thread count of OpenEXR's pool while a fork is made (:func:`_pause_exr_threads`)."""


def _pause_exr_threads() -> None:
    """Before any fork (``os.fork``: the run's forked workers, a forked plugin, mutmut's mutants): OpenEXR's
    thread pool stopped, so that the child has no queue waiting on threads it lacks (a child reading an EXR
    then waited for ever on a futex: seen under mutmut, which forks a process that had read references)."""
    _FORK_PAUSED[0] = OpenEXR.global_thread_count() if hasattr(OpenEXR, "global_thread_count") else 0
    if _FORK_PAUSED[0]:
        OpenEXR.set_global_thread_count(0)


def _resume_exr_threads() -> None:
    """After the fork, in the parent: the pool started again (a child reads single-threaded)."""
    if _FORK_PAUSED[0]:
        OpenEXR.set_global_thread_count(_FORK_PAUSED[0])


os.register_at_fork(before=_pause_exr_threads, after_in_parent=_resume_exr_threads)


_STARTED_S = time.time()
"""About when this process started (the store is imported before anything is written): a temporary file
without a writer's id that is older than this belongs to no write of ours."""


XML_REFERENCE_SUFFIX = ".reference.exr"
"""A scene read from a Mitsuba XML file ``NAME.xml`` keeps its reference beside it, ``NAME.reference.exr``
(several XML scenes can share a folder; a ``scene.toml`` has a folder of its own)."""


def reference_path(scene: Scene) -> Path:
    if scene.path.suffix.lower() == ".xml":
        return scene.path.with_name(scene.path.stem + XML_REFERENCE_SUFFIX)
    return scene.path.parent / REFERENCE_NAME


def refresh_command(scene: Scene) -> str:
    if scene.path.suffix.lower() == ".xml":
        return f"harness reference --update {scene.path}"
    return f"harness reference --update {scene.name} --scenes {scene.path.parent.parent}"


# --- temporary files ---------------------------------------------------------------------------------

_LEGACY_TEMP = re.compile(r"^\.(?P<name>.+)\.[a-z0-9_]{8}\.tmp$")
"""The temporary name of harness versions before :data:`harness.outputs.TEMP_MARK`: no writer's id."""


def remove_stale_temp_files(folder: str | Path, name: str = REFERENCE_NAME) -> list[Path]:
    """Remove the temporary files of writes of ``folder / name`` that can no longer finish
    (:func:`harness.outputs.remove_stale_temps`), and those of older harness versions, which carry no
    writer's id, when they are older than this process. Only regular files of those names are touched.
    Returns the paths removed."""
    removed = remove_stale_temps(Path(folder), name)
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _LEGACY_TEMP.match(entry.name)
        if not match or match.group("name") != name:
            continue
        try:
            info = entry.stat(follow_symlinks=False)
            if stat.S_ISREG(info.st_mode) and info.st_mtime < _STARTED_S:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


# --- writing -------------------------------------------------------------------------------------------

def render_channels(render: Render, shape: tuple[int, int]) -> dict[str, np.ndarray]:
    """The float32 planes (``shape``) that :func:`write_render` writes of ``render``, by channel name: of a
    tile of image rows as of a whole image."""
    height, width = shape

    def plane(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(values, dtype=np.float32).reshape(height, width))

    channels = {}
    if render.radiance is not None:
        channels.update({name: plane(render.radiance[..., k]) for k, name in enumerate("RGB")})
    if render.variance is not None:
        channels.update({f"var.{name}": plane(render.variance[..., k]) for k, name in enumerate("RGB")})
    channels["hit.t"] = plane(render.hits.t_param)
    channels["hit.index"] = plane(render.hits.index)
    if render.surface is not None:
        for k, axis in enumerate(XYZ):
            channels[f"hit.N.{axis}"] = plane(render.surface.n_world[:, k])
            if render.surface.p_world is not None:  # else the file lacks them, and is refused when read
                channels[f"hit.P.{axis}"] = plane(render.surface.p_world[:, k])
    return channels


def write_render(path: str | Path, render: Render, shape: tuple[int, int],
                 provenance: dict[str, str] | None = None) -> None:
    """Write ``render`` to ``path`` (its :func:`render_channels`, through :class:`RowWriter`
    :data:`WRITE_ROWS_PIXELS` at a time, so that a block's float32 copies are held, not the image's): via a
    temporary file in the same folder and a rename, so a reader never sees a half-written file. Stale temporary
    files of earlier writes of ``path`` are removed first."""
    channels = render_channels(render, shape)
    with RowWriter(path, list(channels), shape, provenance) as out:
        for rows in blocks(shape[0], block=max(1, WRITE_ROWS_PIXELS // max(shape[1], 1))):
            out.write({name: plane[rows] for name, plane in channels.items()})
        out.commit()


WRITE_ROWS_PIXELS = 1 << 20
"""Pixels of the rows :func:`write_render` writes at a time."""

_SCANLINES = hasattr(OpenEXR, "OutputFile") and hasattr(OpenEXR, "InputFile")
"""Whether the bindings still have their scanline-range files (deprecated since OpenEXR 3.3's ``File`` API,
which reads and writes whole images only): where they are gone, a reference is read and written whole."""


STORED = "ZIP_COMPRESSION"
"""The compression of a stored reference: lossless, and read back fastest (every run reads it, once: at
4096 x 4096, 2.2 s in row ranges against PIZ's 2.7 s)."""
WRITTEN = "PIZ_COMPRESSION"
"""The compression of a run's custom.exr, written every run and read by people: lossless too, and at 4096 x 4096
written in 4.7 s against ZIP's 6.5 s, 234 MB against 302 MB (measured on a run's custom.exr)."""


class RowWriter:
    """An EXR of the float32 channels ``names`` of ``shape`` (scanlines compressed as ``compression``, an
    ``OpenEXR.Compression`` name: :data:`STORED` or :data:`WRITTEN`; ``provenance`` as
    ``harness.<key>`` string attributes), written a tile of image rows at a time (:meth:`write`, top to
    bottom) into a temporary file beside ``path``, which becomes ``path`` only at :meth:`commit`, once every
    row is written: a reader never sees a half-written file, and a write left without a commit (an error, a
    check that refused what was rendered) leaves nothing. Use it as a context manager. Stale temporary files
    of earlier writes of ``path`` are removed first. Without scanline files in the bindings (:data:`_SCANLINES`)
    the tiles are held and written whole at the commit."""

    def __init__(self, path: str | Path, names: list[str], shape: tuple[int, int],
                 provenance: dict[str, str] | None = None, compression: str = STORED):
        self.path, self.names, self.shape, self.compression = Path(path), list(names), shape, compression
        self.rows_written, self._out, self._parts = 0, None, []
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(self.path.parent, self.path.name)  # those of a killed write (harness.outputs.TEMP_MARK)
        fd, self._tmp = tempfile.mkstemp(prefix=temp_prefix(self.path.name), suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._attributes = {_PREFIX + k: str(v) for k, v in (provenance or {}).items()}
        if _SCANLINES:
            height, width = shape
            header = OpenEXR.Header(width, height)
            header["compression"] = Imath.Compression(getattr(Imath.Compression, compression))
            header["channels"] = {name: Imath.Channel(_FLOAT) for name in self.names}
            header.update({k: v.encode() for k, v in self._attributes.items()})
            try:
                self._out = OpenEXR.OutputFile(self._tmp, header)
            except BaseException:
                Path(self._tmp).unlink(missing_ok=True)
                raise

    def __enter__(self) -> RowWriter:
        return self

    def __exit__(self, *exc) -> None:
        if self._tmp is not None:  # not committed
            self._close()
            Path(self._tmp).unlink(missing_ok=True)
            self._tmp = None

    def write(self, planes: dict[str, np.ndarray]) -> None:
        """The next image rows: ``{name: (rows, width) plane}`` of every channel."""
        count = int(np.shape(planes[self.names[0]])[0])
        if self.rows_written + count > self.shape[0]:
            raise ValueError(f"{self.path}: {self.rows_written + count} rows written of {self.shape[0]}")
        planes = {name: np.ascontiguousarray(planes[name], dtype=np.float32) for name in self.names}
        if self._out is not None:
            self._out.writePixels({name: plane.tobytes() for name, plane in planes.items()}, count)
        else:
            self._parts.append(planes)
        self.rows_written += count

    def commit(self) -> None:
        """Make the written file ``path`` (every row must have been written)."""
        if self.rows_written != self.shape[0]:
            raise ValueError(f"{self.path}: {self.rows_written} rows written of {self.shape[0]}")
        self._close()
        if not _SCANLINES:
            channels = {name: np.concatenate([p[name] for p in self._parts]) for name in self.names}
            self._parts = []
            with OpenEXR.File({"compression": getattr(OpenEXR, self.compression), "type": OpenEXR.scanlineimage,
                               **self._attributes}, channels) as f:
                f.write(self._tmp)
        os.chmod(self._tmp, 0o644)  # mkstemp makes it private; a reference is shared data
        os.replace(self._tmp, self.path)
        self._tmp = None

    def _close(self) -> None:
        out, self._out = self._out, None
        if out is not None:
            out.close()


# --- reading -------------------------------------------------------------------------------------------

def _read_exr(path: Path, fix: str) -> tuple[dict[str, str], dict[str, np.ndarray]]:
    """The provenance and the channels of the EXR at ``path``, which must be a regular file."""
    _regular_file(path, fix)
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            # Copy out before the file closes: the bindings clear their dicts on close.
            header = dict(f.header())
            # The pixels are arrays that own their data (no copy needed: the closing file keeps no hold on them).
            channels = {name: c.pixels for name, c in f.channels().items()}
    except Exception as e:
        raise ReferenceStoreError(path, f"unreadable EXR ({e})", fix) from None
    return _provenance(header), channels


def _read_header(path: Path, fix: str) -> tuple[dict[str, str], list[str], tuple[int, int] | None]:
    """The provenance, the channel names and the ``(height, width)`` of the EXR at ``path`` (a regular file),
    its pixels not read (None: no channels)."""
    _regular_file(path, fix)
    try:
        with OpenEXR.File(str(path), header_only=True) as f:
            header = dict(f.header())
    except Exception as e:
        raise ReferenceStoreError(path, f"unreadable EXR ({e})", fix) from None
    names = [c.name for c in header.get("channels", [])]
    (x0, y0), (x1, y1) = header["dataWindow"]
    return _provenance(header), names, ((int(y1 - y0) + 1, int(x1 - x0) + 1) if names else None)


def _provenance(header: dict) -> dict[str, str]:
    return {k[len(_PREFIX):]: str(v) for k, v in header.items() if str(k).startswith(_PREFIX)}


def _regular_file(path: Path, fix: str) -> None:
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        kind = "a dangling symbolic link" if path.is_symlink() else None
        if kind is None:
            raise MissingReference(path, "no stored reference", fix) from None
        raise ReferenceStoreError(path, f"unreadable reference: {kind}", fix) from None
    except OSError as e:
        raise ReferenceStoreError(path, f"unreadable reference: {e.strerror or e}", fix) from None
    if stat.S_ISDIR(mode):
        raise ReferenceStoreError(path, "unreadable reference: is a directory", fix)
    if not stat.S_ISREG(mode):
        raise ReferenceStoreError(path, "unreadable reference: not a regular file", fix)




def _render_of(channels: dict[str, np.ndarray], spp: int, points: bool = True) -> Render:
    """The render the channels hold, taken out of ``channels``; ``points``: with the hit points (``harness
    run``'s judge reads only the normals, and leaves them out: 12 bytes a pixel)."""
    # Each plane leaves ``channels`` as it is converted, so that a plane and its conversion are held, not every
    # plane and every conversion (at 4096 x 4096 the planes are 0.7 GB).
    def flat(name: str) -> np.ndarray:
        return channels.pop(name).reshape(-1).astype(np.float64)

    def stack(names) -> np.ndarray:
        return np.stack([channels.pop(name).reshape(-1) for name in names], axis=-1).astype(np.float32)

    def rgb(prefix: str) -> np.ndarray | None:
        if f"{prefix}R" not in channels:
            return None
        shape = channels[f"{prefix}R"].shape
        return stack([f"{prefix}{c}" for c in "RGB"]).reshape(shape + (3,))

    if not points:
        for axis in XYZ:
            channels.pop(f"hit.P.{axis}", None)
    index = flat("hit.index")
    # Only read_render gets here unchecked (the old file that `harness reference` replaces): no cast of NaN.
    index = np.where(np.isfinite(index) & (np.abs(index) < 2**31), index, -1).astype(np.int32)
    hits = Hits(flat("hit.t"), index)
    # Float32 as stored (Mitsuba's own precision): half the memory of float64, and the same values wherever
    # they meet float64 (harness.compare.hits promotes them).
    surface = Surface(stack([f"hit.P.{a}" for a in XYZ]) if points else None, stack([f"hit.N.{a}" for a in XYZ]))
    return Render(hits, surface, rgb(""), rgb("var."), spp)


def read_render(path: str | Path) -> tuple[Render, dict[str, str], tuple[int, int]]:
    """Read a file written by :func:`write_render`, whole, with the layers its header's ``harness.layers``
    names (no check against a scene: :func:`load_reference` does that); raises :class:`ReferenceStoreError`
    naming the file and what is wrong."""
    reader, provenance = open_stored(path, points=True)
    return reader.rows(slice(0, reader.shape[0])), provenance, reader.shape


def open_stored(path: str | Path, points: bool = False) -> tuple[ReferenceRows, dict[str, str]]:
    """The file at ``path`` written by :func:`write_render` as a reader of row tiles, and its provenance: its
    header read, and the layers its ``harness.layers`` names present (no check against a scene, nor of its
    values: the old file that ``harness reference`` compares with what it renders). ``points``: with the hit
    points."""
    path = Path(path)
    fix = "re-render it with `harness reference`"
    provenance, names, shape = _read_header(path, fix)
    layers = provenance.get("layers", "hits rgb").split()
    require_layers(path, set(names), ["hits"] + [g for g in ("rgb", "variance") if g in layers], "harness.layers", fix)
    spp = integer_key(path, provenance, "spp", 1, fix, default="1")
    return ReferenceRows(path, names, shape, spp, fix, points), provenance


READ_ROWS_PIXELS = 1 << 20
"""Pixels of the rows :func:`open_reference` checks at a time: its planes are a tile's, whatever the image."""


class ReferenceRows:
    """A stored reference that :func:`open_reference` checked, read a tile of image rows at a time: each tile's
    scanlines decoded once for every channel it needs (OpenEXR's ``InputFile.channels``), the hit points left
    out unless ``points`` (the judge reads only the normals)."""

    def __init__(self, path: Path, names: list[str], shape: tuple[int, int], spp: int, fix: str,
                 points: bool = False):
        self.path, self.shape, self.spp, self.fix, self.points = path, shape, spp, fix, points
        self.names = [n for n in names if n in _LOADED or (points and n.startswith("hit.P."))]
        self.checked = [n for n in names if n in CHECKED]
        self.content: ContentCheck | None = None
        """The check of the values, where :func:`open_reference` left it to the reader (:meth:`checked_rows`)."""

    def planes(self, rows: slice, names: list[str] | None = None) -> dict[str, np.ndarray]:
        """The float32 planes ``(rows, width)`` of ``names`` (default: every channel a judge reads) at ``rows``."""
        names = self.names if names is None else names
        count = rows.stop - rows.start
        if count <= 0:
            return {name: np.empty((0, self.shape[1]), np.float32) for name in names}
        if not _SCANLINES:
            channels = _read_exr(self.path, self.fix)[1]
            return {name: np.asarray(channels[name], dtype=np.float32)[rows] for name in names}
        try:
            data = OpenEXR.InputFile(str(self.path)).channels(names, _FLOAT, rows.start, rows.stop - 1)
        except Exception as e:
            raise ReferenceStoreError(self.path, f"unreadable EXR ({e})", self.fix) from None
        return {name: np.frombuffer(plane, np.float32).reshape(count, self.shape[1])
                for name, plane in zip(names, data)}

    def rows(self, rows: slice) -> Render:
        """The reference at image rows ``rows`` (its per-ray arrays those rows' pixels)."""
        return _render_of(self.planes(rows), self.spp, points=self.points)

    def checked_rows(self, rows: slice) -> tuple[Render | None, ContentCheck]:
        """Image rows ``rows`` read once, their values checked (:attr:`content`'s checks, in a
        :meth:`~harness.reference_content.ContentCheck.part` of their own, for the caller to join in row
        order) and the reference at those rows, None where a value fails a check."""
        planes = self.planes(rows, list(dict.fromkeys(self.names + self.checked)))
        part = self.content.part()
        part.add(planes, rows.start)
        if not part.clean:
            return None, part
        return _render_of({name: planes[name] for name in self.names}, self.spp, points=self.points), part


_LOADED = tuple(n for n in LAYERS["hits"] if not n.startswith("hit.P.")) + LAYERS["rgb"] + LAYERS["variance"]
"""The channels a loaded reference keeps (its hit points are not read: the judge reads only normals)."""
_FLOAT = Imath.PixelType(Imath.PixelType.FLOAT)


def open_reference(scene: Scene, values: bool = True) -> tuple[ReferenceRows, dict[str, str]]:
    """The stored reference of ``scene``, checked against the scene: present, readable, complete, of the
    right size, rendered from this scene content, and holding values a reference can hold
    (:func:`harness.reference_content.check_content`, tile by tile with the whole file's counts and first
    positions), as a reader of row tiles, and its provenance. Stale temporary files of killed writes in the
    scene's folder are removed first. ``values`` False: the values are left to be checked as the reader's
    tiles are read (:meth:`ReferenceRows.checked_rows`, joined into :attr:`ReferenceRows.content`): a run
    reads its reference once, not twice (at 4096 x 4096 the whole pass took 1.9 s before the first tile)."""
    path = reference_path(scene)
    fix = f"run `{refresh_command(scene)}`"
    remove_stale_temp_files(path.parent, path.name)
    provenance, names, shape = _read_header(path, fix)
    missing = [k for k in PROVENANCE_KEYS if k not in provenance]
    if missing:
        raise ReferenceStoreError(path, f"header lacks provenance {', '.join(missing)}", fix)
    if shape is not None and shape != (scene.camera.height, scene.camera.width):
        raise StaleReference(path, f"resolution {shape[1]}x{shape[0]} differs from the scene's "
                                   f"{scene.camera.width}x{scene.camera.height}", fix)
    if provenance["scene_hash"] != scene.content_hash:
        raise StaleReference(path, "stale: the scene changed since the reference was rendered", fix)
    content = ContentCheck(path, scene, fix)
    content.require(names)
    reader = ReferenceRows(path, names, (scene.camera.height, scene.camera.width), 1, fix)
    if values:
        for rows in blocks(scene.camera.height, block=max(1, READ_ROWS_PIXELS // scene.camera.width)):
            content.add(reader.planes(rows, reader.checked), rows.start)
        content.finish(provenance)
    else:
        content.check_header(provenance)
        reader.content = content
    reader.spp = int(provenance["spp"])
    return reader, provenance


def load_reference(scene: Scene) -> tuple[Render, dict[str, str]]:
    """:func:`open_reference`'s reference read whole."""
    reader, provenance = open_reference(scene)
    return reader.rows(slice(0, scene.camera.height)), provenance
