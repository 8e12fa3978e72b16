"""``harness reference`` of one scene: Mitsuba's reference taken a tile of image rows at a time
(:func:`harness.reference.render.reference_tiles`), each tile compared with the same rows of the stored
reference, checked as a stored one would be, and written, so that what is held is a tile's whatever the image
(:data:`harness.blocks.TILE_PIXELS`).

The new file replaces the old one only once every tile is written and the whole reference passed the checks
that ``harness run`` applies to a stored one (:class:`harness.reference_content.ContentCheck`, then
:class:`harness.compare.hits.TrustTally`, with the whole file's counts): what Mitsuba rendered is refused as a
stored one would be, and a refused or failed write leaves the old file as it was.
"""

from __future__ import annotations

from collections.abc import Iterable
from contextlib import ExitStack
from dataclasses import dataclass

from harness.compare.hits import TrustTally
from harness.errors import HarnessError
from harness.records import Render
from harness.reference.workflow import DiffTally, ReferenceDiff
from harness.scene import Scene
from harness.reference_content import ContentCheck
from harness.store import RowWriter, open_stored, reference_path, render_channels

Tiles = Iterable[tuple[slice, Render, dict[str, str]]]
"""A scene's reference in row tiles, top to bottom: ``(rows, render of those rows, provenance)``."""


@dataclass(frozen=True)
class ReferenceOutcome:
    provenance: dict[str, str]
    """The new reference's (its first tile's: the same for every tile)."""
    diff: ReferenceDiff | None
    """What changed from the stored reference; None where none was stored or it could not be read."""
    unreadable: str | None = None
    """Why the stored reference could not be read (None: it could, or there was none)."""


def take_reference(scene: Scene, tiles: Tiles, *, write: bool, fix_of=None) -> ReferenceOutcome:
    """Go through the tiles of ``scene``'s new reference: compare them with the stored reference's rows
    (:class:`harness.reference.workflow.DiffTally`) and, if ``write``, check them and store them at
    :func:`harness.store.reference_path` (raises :class:`harness.errors.ReferenceStoreError` on a refused
    reference, leaving the stored one untouched). ``fix_of(provenance)``: the fix a refusal names."""
    path = reference_path(scene)
    height, width = scene.camera.height, scene.camera.width
    old, old_provenance, unreadable = None, None, None
    if path.is_file():
        try:
            old, old_provenance = open_stored(path)
        except HarnessError as e:
            unreadable = str(e)
    diff = content = trust = fix = out = provenance = None
    with ExitStack() as stack:  # the writer, opened at the first tile: it needs the tile's channels and provenance
        for rows, render, provenance in tiles:
            channels = render_channels(render, (rows.stop - rows.start, width))
            if diff is None:
                diff = DiffTally(old_provenance or {}, provenance, old.shape if old else (0,), (height, width))
                if write:
                    fix = fix_of(provenance) if fix_of else None
                    content, trust = ContentCheck(path, scene, fix), TrustTally(scene)
                    content.require(channels)
                    out = stack.enter_context(RowWriter(path, list(channels), (height, width), provenance))
            if old is not None and old.shape == (height, width):
                try:
                    diff.add(old.rows(rows), render)
                except HarnessError as e:  # a file whose header reads and whose rows do not
                    old, unreadable = None, str(e)
            if write:
                content.add(channels, rows.start)
                trust.add(rows, render.hits)
                out.write(channels)
            del channels
        if write:
            content.finish(provenance)
            trust.check(fix)
            out.commit()
    return ReferenceOutcome(provenance, diff.diff() if old is not None else None, unreadable)
