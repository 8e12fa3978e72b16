"""Blocks of rows: per-pixel and per-ray work done a bounded slice of the image (or of the rays) at a time.

Why: a whole-image expression such as ``np.abs(c - r) / (abs_tol + rel_tol * np.abs(r))`` makes several float64
temporaries the size of the image: at 4096 x 4096 the report needed 2.6 GB beyond its maps, the custom render
2.5 GB beyond its results. Computed on blocks, each temporary is a few MiB whatever the image. The results are
the same to the bit: what is computed so is elementwise, a reduction over groups that each lie within one block
(a thumbnail pixel's mean over its k x k pixels), or one whose result does not depend on the order it is taken
in (a maximum, a count, the largest values with their ties in row-major order); a mean over the whole image is
taken from a whole array, not from blocks (numpy's pairwise sum depends on where it splits).
tests/test_blocks.py checks every file the report writes at block sizes from one value to the whole image,
tests/test_render.py the custom render, tests/test_compare.py the pixel comparison.
"""

from __future__ import annotations

from collections.abc import Iterator

BLOCK = 1 << 18
"""Values per block (pixels of a map, or its RGB values where a computation makes many temporaries of them):
2 MiB a float64 temporary; large enough that numpy's cost per call does not show (a 2048 x 1536 map is 12
blocks, its RGB radiance 36)."""

TILE_PIXELS = 1 << 20
"""Pixels of a tile of whole image rows, the unit in which ``harness run`` (:func:`harness.run.run_scene`) and
``harness reference`` (:mod:`harness.references`) render, judge and store a scene: what they hold of the rays,
the renders and the judge's per-ray answers is a tile's (about 200 bytes a pixel, 0.2 GB), whatever the image.
Every shipped scene is one tile."""


def image_tiles(height: int, width: int, tile_pixels: int = TILE_PIXELS, whole: bool = False) -> list[slice]:
    """The tiles of whole image rows, about ``tile_pixels`` pixels each, in which a ``height`` x ``width``
    image is rendered and judged (:data:`TILE_PIXELS`); ``whole``: one tile of every row (a Monte Carlo
    estimate draws whole-image passes)."""
    return list(blocks(height, block=height if whole else max(1, tile_pixels // max(width, 1))))


def blocks(count: int, per_item: int = 1, block: int | None = None) -> Iterator[slice]:
    """Consecutive slices covering ``range(count)``, each of about ``block`` (default :data:`BLOCK`) elements
    when an item holds ``per_item`` of them (the rows of an image ``per_item`` pixels wide), at least one item
    each. For ``count`` 0, one empty slice, so that a loop that fills its results block by block still runs."""
    step = max(1, (BLOCK if block is None else block) // max(per_item, 1))
    for start in range(0, max(count, 1), step):
        yield slice(start, min(start + step, count))
