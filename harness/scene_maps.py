"""A judged scene's per-pixel maps (the report's figures, viewer data and worst pixels read them), filled tile
by tile as :func:`harness.run.run_scene` judges rows of the image.

Small images keep their maps in memory. A large one keeps each map in a ``.npy`` file of a private folder
beside the scene's outputs (:data:`ON_DISK_PIXELS`): a tile's rows are written into the file, so that they
leave the process, and a reader gets a fresh read-only memory
map of the file on every access, so that the report holds the maps it is drawing, and of those the pages it
touched, not every map (at 4096 x 4096 the maps are about 115 bytes a pixel, 1.9 GB). The folder goes when the
maps are dropped (the run drops them once the scene's figures are written, :mod:`harness.suite`), and with the
process at the latest.

Values that are not per-pixel arrays (the traced rays' records, a Monte Carlo scene's convergence series) are
kept in memory either way.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

ON_DISK_PIXELS = 1 << 20
"""Images of more pixels than this keep their maps on disk: what a run holds of them is then a tile's worth,
whatever the image; below it they stay in memory (at most about 120 MB), as fast as before."""


class SceneMaps(Mapping):
    """``{key: value}`` of one scene's maps, on disk or in memory as the module docstring says. Arrays are
    filled along their first axis (image rows, or rays in row-major pixel order) with :meth:`fill`; any other
    value is set whole with :meth:`put`."""

    def __init__(self, folder: Path | None = None):
        """``folder``: where a private folder of ``.npy`` files is made; None keeps every map in memory."""
        self._values: dict[str, object] = {}
        self._files: dict[str, Path] = {}
        self._layout: dict[str, tuple[int, np.dtype, tuple]] = {}  # a file's data offset, dtype and shape
        self._folder = None
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
            self._folder = Path(tempfile.mkdtemp(prefix=".maps-", dir=folder))
            self._cleanup = weakref.finalize(self, shutil.rmtree, self._folder, True)

    @property
    def on_disk(self) -> bool:
        return self._folder is not None

    def put(self, key: str, value) -> None:
        """Set ``key`` to ``value`` whole (kept in memory)."""
        self._files.pop(key, None)
        self._values[key] = value

    def fill(self, key: str, rows: slice, values, total: int) -> None:
        """Write ``values`` as rows ``rows`` of the map ``key`` of ``total`` rows (made at its first fill,
        of ``values``' dtype and trailing shape; rows not yet filled hold arbitrary values)."""
        values = np.asarray(values)
        shape = (total,) + values.shape[1:]
        if self._folder is None:
            if rows.indices(total)[:2] == (0, total) and len(values) == total:
                self._values[key] = values  # one tile: the array itself, no copy
                return
            whole = self._values.get(key)
            if whole is None:
                whole = self._values[key] = np.empty(shape, dtype=values.dtype)
            whole[rows] = values
            return
        path = self._files.get(key)
        if path is None:
            path = self._files[key] = self._folder / f"{len(self._files)}.npy"
            made = np.lib.format.open_memmap(path, mode="w+", dtype=values.dtype, shape=shape)
            self._layout[key] = (made.offset, made.dtype, made.shape)
            del made  # the header written and the file sized (sparse): the rows are written below
        offset, dtype, stored_shape = self._layout[key]
        start, stop, _ = rows.indices(total)
        row_bytes = int(np.prod(stored_shape[1:], dtype=np.int64)) * dtype.itemsize
        data = np.ascontiguousarray(values, dtype=dtype)
        if data.shape != (stop - start,) + stored_shape[1:]:
            raise ValueError(f"SceneMaps.fill {key}: rows {start}:{stop} of {stored_shape}, got {values.shape}")
        # Written, not assigned through a memory map: a mapped write faults every page in and its flush waits
        # for the disk (measured: three maps of 4096 x 4096, 480 MB in 16 tiles, 1.4-2.7 s mapped, 0.5-1.3 s
        # written; in a profiled `harness run` at 4096 x 4096 the mapped fills were 10 s of 120).
        with open(path, "r+b") as f:
            f.seek(offset + start * row_bytes)
            f.write(data.data)

    def __getitem__(self, key: str):
        if key in self._files:
            # Read-only and mapped, not read: a reader that takes a block of rows pages in that block, and
            # the pages leave the process with the array it was handed.
            return np.load(self._files[key], mmap_mode="r")
        return self._values[key]

    def __iter__(self) -> Iterator[str]:
        yield from self._values
        yield from self._files

    def __len__(self) -> int:
        return len(self._values) + len(self._files)

    def __reduce__(self):
        # Pickled (a Dask worker's result) as the plain dict it reads as: the folder is this process's.
        return dict, ({key: np.array(value) if isinstance(value, np.memmap) else value
                       for key, value in self.items()},)


class Rows:
    """``maps[key]`` read a block of rows at a time, each block from a fresh look-up (on disk, a fresh memory
    map), so that a map is paged in a block at a time and the block's pages leave with it: for writers that
    walk a whole map in blocks (the viewer data, the sRGB images). ``rows[s]`` is a copy of rows ``s``;
    ``reshape(-1)`` the same map, flat."""

    def __init__(self, maps: Mapping, key: str, flat: bool = False):
        self.maps, self.key, self.flat = maps, key, flat
        values = np.asarray(maps[key])
        self.dtype = values.dtype
        self.shape = (values.size,) if flat else values.shape
        self.size, self.ndim = values.size, len(self.shape)

    def reshape(self, *shape) -> Rows:
        if shape not in ((-1,), ((-1,),)):
            raise ValueError(f"Rows.reshape: only (-1,), got {shape}")
        return Rows(self.maps, self.key, flat=True)

    def __getitem__(self, rows) -> np.ndarray:
        values = np.asarray(self.maps[self.key])
        return np.array((values.reshape(-1) if self.flat else values)[rows])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        """The whole map (for what needs it whole: a payload built in memory)."""
        values = np.asarray(self.maps[self.key], dtype=dtype)
        return np.array(values.reshape(-1) if self.flat else values)
