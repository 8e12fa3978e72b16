"""``harness reference`` in tiles of image rows (harness/references.py, harness.reference.render.render_tiles):
Mitsuba's film cropped to each tile gives the whole film's hits bit for bit and its radiance up to float32
rounding; the tiles are checked with the whole file's counts and row numbers, and written only once all of them
pass, leaving the stored reference as it was otherwise."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from harness.errors import ReferenceStoreError
from harness.outputs import TEMP_MARK
from harness.records import Hits, Render
from harness.reference.render import ReferenceRenderer, join_tiles, reference_tiles, render_reference, render_tiles
from harness.reference.workflow import diff_references
from harness.references import take_reference
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import open_reference, read_render, reference_path

ROWS = 40
"""Rows a tile in these tests: diffuse_shadows_ground (150 rows, two point lights rendered one by one) is four
tiles, the last one short."""


def _scene(name: str, folder=DEFAULT_SCENES_DIR):
    return load_scene(folder / name / SCENE_FILE)


def _tile_pixels(scene) -> int:
    return ROWS * scene.camera.width


@pytest.mark.parametrize("name", ["diffuse_shadows_ground", "mirror_ball", "far_sphere"])
def test_tiles_are_the_whole_film(name, mitsuba_variant):
    """The same rays, so the same hits bit for bit; the radiance of a cropped film within what ``harness
    reference --check`` accepts (a crop maps film positions to rays with other rounding:
    harness.reference.render.render_image)."""
    scene = _scene(name)
    tiles = reference_tiles(scene, _tile_pixels(scene))
    assert len(tiles) == -(-scene.camera.height // ROWS) and tiles[-1].stop == scene.camera.height, tiles
    whole, provenance = render_reference(scene, mitsuba_variant, tile_pixels=scene.camera.width * scene.camera.height)
    tiled, tiled_provenance = render_reference(scene, mitsuba_variant, tile_pixels=_tile_pixels(scene))
    assert tiled_provenance == provenance
    np.testing.assert_array_equal(tiled.hits.index, whole.hits.index, err_msg=name)
    np.testing.assert_array_equal(tiled.hits.t_param, whole.hits.t_param, err_msg=name)
    np.testing.assert_array_equal(tiled.surface.n_world, whole.surface.n_world, err_msg=name)
    assert tiled.radiance.shape == whole.radiance.shape
    diff = diff_references(whole, provenance, tiled, tiled_provenance)
    assert not diff.changed, f"{name}: {'; '.join(diff.lines)}"


def test_a_monte_carlo_reference_is_one_tile(mitsuba_variant):
    """Its estimate and its convergence study draw whole-image passes."""
    scene = _scene("antialiased_edges")
    assert reference_tiles(scene, 100) == [slice(0, scene.camera.height)]
    with pytest.raises(ValueError, match="rendered whole"):
        ReferenceRenderer(scene, mitsuba_variant).render(slice(0, 10))


@pytest.fixture
def folder(tmp_path):
    """A copy of diffuse_shadows_ground, its stored reference included."""
    shutil.copytree(DEFAULT_SCENES_DIR / "diffuse_shadows_ground", tmp_path / "diffuse_shadows_ground")
    return tmp_path


@pytest.fixture
def tiles(folder, mitsuba_variant):
    scene = _scene("diffuse_shadows_ground", folder)
    return scene, list(render_tiles(scene, mitsuba_variant, _tile_pixels(scene)))


def _same_file(path, render: Render) -> None:
    back, _, _ = read_render(path)
    np.testing.assert_array_equal(back.hits.index, render.hits.index)
    np.testing.assert_array_equal(back.hits.t_param, render.hits.t_param.astype(np.float32))
    np.testing.assert_array_equal(back.radiance, render.radiance)


def test_take_reference_writes_the_tiles(tiles):
    """The file holds the joined tiles; it is a reference ``harness run`` accepts; the difference from the
    shipped one is none (same machine kind up to RADIANCE_RTOL)."""
    scene, rendered = tiles
    outcome = take_reference(scene, iter(rendered), write=True)
    assert outcome.unreadable is None and outcome.provenance == rendered[0][2]
    assert not outcome.diff.changed, "; ".join(outcome.diff.lines)
    _same_file(reference_path(scene), join_tiles([render for _, render, _ in rendered]))
    open_reference(scene)
    assert not [p for p in reference_path(scene).parent.iterdir() if TEMP_MARK in p.name]


def test_check_mode_writes_nothing_and_says_what_changed(tiles):
    scene, rendered = tiles
    before = reference_path(scene).read_bytes()
    rows, render, provenance = rendered[2]
    brighter = Render(render.hits, render.surface, render.radiance + 1, render.variance, render.spp)
    changed = rendered[:2] + [(rows, brighter, provenance)] + rendered[3:]
    outcome = take_reference(scene, changed, write=False)
    assert outcome.diff.lines == [f"radiance changed on {ROWS * scene.camera.width} pixels, by up to 1"], \
        outcome.diff.lines
    assert reference_path(scene).read_bytes() == before


def _fails(scene, tiles, match: str) -> None:
    path = reference_path(scene)
    before, names = path.read_bytes(), sorted(p.name for p in path.parent.iterdir())
    with pytest.raises(ReferenceStoreError, match=match) as e:
        take_reference(scene, tiles, write=True, fix_of=lambda provenance: f"check {provenance['variant']}")
    assert str(path) in str(e.value) and "check " in str(e.value)
    assert path.read_bytes() == before, "the stored reference is left as it was"
    assert sorted(p.name for p in path.parent.iterdir()) == names, "nothing half-written is left"


def test_a_bad_tile_is_refused_with_the_whole_files_row(tiles):
    """A NaN in the third tile and one in the fourth: named at the first one's row of the whole image, with the
    whole file's count."""
    scene, rendered = tiles
    bad = list(rendered)
    for k, (row, col) in ((2, (3, 7)), (3, (0, 0))):
        rows, render, provenance = rendered[k]
        radiance = render.radiance.copy()
        radiance[row, col, 1] = np.nan
        bad[k] = (rows, Render(render.hits, render.surface, radiance), provenance)
    _fails(scene, bad, rf"G: 2 pixels are NaN or infinite \(first nan at row {rendered[2][0].start + 3}, col 7\)")


def test_hits_the_oracle_contradicts_in_one_tile_are_refused(tiles):
    """A tile whose every ray misses: more than the share of Mitsuba's errors the trust check allows, counted
    over the whole image."""
    scene, rendered = tiles
    rows, render, provenance = rendered[1]
    n = render.hits.index.size
    misses = Hits(np.full(n, np.inf), np.full(n, -1, dtype=np.int32))
    bad = rendered[:1] + [(rows, Render(misses, render.surface, render.radiance), provenance)] + rendered[2:]
    _fails(scene, bad, "untrustworthy reference")


def test_an_unreadable_reference_is_replaced(tiles):
    scene, rendered = tiles
    reference_path(scene).write_bytes(b"not an EXR")
    outcome = take_reference(scene, rendered, write=True)
    assert outcome.unreadable and outcome.diff is None
    _same_file(reference_path(scene), join_tiles([render for _, render, _ in rendered]))
