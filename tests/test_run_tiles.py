"""harness.run.run_scene in tiles of image rows (TILE_PIXELS), its maps on disk (harness.scene_maps): every
number, verdict, diagnosis, example, map and written file is the same as in one tile with the maps in memory,
on shipped scenes of each kind (flat, shaded with shadows, mirrors, many spheres, a scale out of float32's
reach, rays at the near clip, a camera inside a sphere), with a float32 entrant that errs across tiles and a
Dr.Jit one (its shadow rays traced apart, tile after tile); the tiles after the first judged in this process
and in forked workers (harness.run_tiles)."""

import os

import numpy as np
import pytest

import harness.run
import harness.run_tiles
from harness.entrants import resolve
from harness.report.html import write_scene_figures
from harness.run import run_scene
from harness.scene_folder import DEFAULT_SCENES_DIR
from harness.scene_file import load_scene
from harness.scene_maps import SceneMaps

CASES = [("three_overlapping_spheres", "naive-f32"), ("far_small_sphere", "naive-f32"),
         ("diffuse_shadows_ground", "rtg-f32"), ("mirror_ball", "naive-f32"), ("many_spheres", "rtg-f32"),
         ("huge_ground_sphere", "rtg-f32"), ("near_clip_spheres", "naive-f32"),
         ("camera_inside_sphere", "stable-f64-drjit"), ("orthographic_view", "rtg-f64")]
CORES = len(os.sched_getaffinity(0))
TILE_ROWS = 7
"""Rows a tile: no shipped scene's height is a multiple of it, so the last tile is short."""


def files(folder):
    """Every file written under ``folder``, but the maps' own (alive while the result is)."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and not p.parent.name.startswith(".maps-")}


def same_value(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return repr(a) == repr(b)  # repr: NaN equal to itself


@pytest.mark.parametrize("forked", [False, True], ids=["here", "forked"])
@pytest.mark.parametrize("name,intersector", CASES)
def test_tiles_and_maps_on_disk_give_the_bits_of_one_tile(name, intersector, forked, tmp_path, monkeypatch):
    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    entrant = resolve(intersector)
    whole = run_scene(scene, entrant, tmp_path / "whole" / name)
    monkeypatch.setattr(harness.run, "ON_DISK_PIXELS", 0)
    # Earlier tests may leave idle threads behind (Dask's IO loop), which would make the run judge in turn
    # (harness.forked.fork_is_safe); the workers touch nothing they hold.
    monkeypatch.setattr(harness.run_tiles, "fork_is_safe", lambda: forked)
    monkeypatch.setattr(harness.run_tiles, "FORK_PIXELS_MIN", 0)
    workers, choose = [], harness.run_tiles.workers_for
    monkeypatch.setattr(harness.run, "workers_for", lambda *args: workers.append(choose(*args)) or workers[-1])
    tiled = run_scene(scene, entrant, tmp_path / "tiled" / name, tile_pixels=scene.camera.width * TILE_ROWS)
    where = f"scene {name}, {intersector}, tiles of {TILE_ROWS} rows, {workers} workers"
    # Dr.Jit runs its kernels on every core, and is never forked.
    assert len(workers) == 1 and (workers[0] > 1) == (forked and entrant.kind == "numpy" and CORES > 1), where
    assert isinstance(tiled.maps, SceneMaps) and tiled.maps.on_disk and not whole.maps.on_disk, where
    for field in ("status", "verdict", "metrics", "diagnoses", "examples", "thresholds", "precision"):
        assert repr(getattr(tiled, field)) == repr(getattr(whole, field)), (where, field)
    assert sorted(tiled.maps) == sorted(whole.maps), where
    for key in whole.maps:
        assert same_value(tiled.maps[key], whole.maps[key]), (where, key)
    if (name, intersector) == ("far_small_sphere", "naive-f32"):
        rows = {e["row"] // TILE_ROWS for e in whole.examples}
        assert len(rows) > 1, f"{where}: examples from more than one tile"
    figures = [write_scene_figures(tmp_path / side / name / "report", result) for side, result in
               (("whole", whole), ("tiled", tiled))]
    assert repr(figures[1].files) == repr(figures[0].files) and repr(figures[1].extra) == repr(figures[0].extra)
    written = [files(tmp_path / side / name) for side in ("whole", "tiled")]
    assert len(list((tmp_path / "tiled" / name).glob(".maps-*"))) == 1, f"{where}: custom.exr's planes left"
    assert written[1].keys() == written[0].keys(), where
    for path in written[0]:
        assert written[1][path] == written[0][path], (where, str(path))


def test_a_monte_carlo_scene_is_one_tile(tmp_path):
    """Its estimate draws whole-image passes: asked for tiles, it is judged whole all the same."""
    scene = load_scene(DEFAULT_SCENES_DIR / "glass_ball" / "scene.toml")
    entrant = resolve("rtg-f32")
    whole = run_scene(scene, entrant, tmp_path / "whole")
    tiled = run_scene(scene, entrant, tmp_path / "tiled", tile_pixels=scene.camera.width * TILE_ROWS)
    assert repr(tiled.metrics) == repr(whole.metrics)
    assert (tmp_path / "tiled" / "custom.exr").read_bytes() == (tmp_path / "whole" / "custom.exr").read_bytes()


def test_maps_on_disk_read_as_written_and_leave_with_the_maps(tmp_path):
    """Filled in rows out of order, read back as one array (a read-only memory map), set values kept in
    memory; the private folder goes when the maps are dropped, and a pickled copy is a plain dict."""
    import gc
    import pickle

    maps = SceneMaps(tmp_path)
    values = np.arange(30, dtype=np.int16).reshape(10, 3)
    maps.fill("a", slice(5, 10), values[5:], 10)
    maps.fill("a", slice(0, 5), values[:5], 10)
    maps.put("b", {"x": 1})
    assert maps.on_disk and sorted(maps) == ["a", "b"] and len(maps) == 2
    got = maps["a"]
    assert got.dtype == np.int16 and np.array_equal(got, values) and not got.flags.writeable
    copy = pickle.loads(pickle.dumps(maps))
    assert type(copy) is dict and np.array_equal(copy["a"], values) and copy["b"] == {"x": 1}
    folder = next(tmp_path.iterdir())
    del got, maps
    gc.collect()
    assert not folder.exists()


def test_one_tile_cut_for_the_workers_gives_its_bits(tmp_path, monkeypatch):
    """An image of one tile, judged in forked workers: cut into a thin first tile and one a worker, it gives
    the numbers and files of the tile judged here."""
    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    entrant = resolve("rtg-f32")
    here = run_scene(scene, entrant, tmp_path / "here")
    monkeypatch.setattr(harness.run_tiles, "fork_is_safe", lambda: True)
    monkeypatch.setattr(harness.run_tiles, "FORK_PIXELS_MIN", 0)
    forked = run_scene(scene, entrant, tmp_path / "forked")
    assert forked.maps.on_disk and not here.maps.on_disk
    for field in ("status", "verdict", "metrics", "diagnoses", "examples", "thresholds"):
        assert repr(getattr(forked, field)) == repr(getattr(here, field)), field
    for key in here.maps:
        assert same_value(forked.maps[key], here.maps[key]), key
    assert (tmp_path / "forked" / "custom.exr").read_bytes() == (tmp_path / "here" / "custom.exr").read_bytes()


def test_an_image_without_the_viewer_leaves_out_the_maps_only_the_viewer_reads(tmp_path, monkeypatch):
    """Past VIEWER_PIXELS_MAX (lowered here below the scene's size) the run leaves out VIEWER_ONLY's maps, and
    the scene's figures, tests and worst pixels are those drawn from every map."""
    from harness.report import viewer_data

    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    entrant = resolve("naive-f32")
    monkeypatch.setattr(viewer_data, "VIEWER_PIXELS_MAX", scene.camera.width * scene.camera.height - 1)
    lean = run_scene(scene, entrant, tmp_path / "lean")
    with monkeypatch.context() as kept:
        kept.setattr(harness.run_tiles, "omitted_because", lambda shape: None)
        full = run_scene(scene, entrant, tmp_path / "full")
    assert set(viewer_data.VIEWER_ONLY) <= set(full.maps)
    assert sorted(lean.maps) == sorted(set(full.maps) - set(viewer_data.VIEWER_ONLY))
    figures = [write_scene_figures(tmp_path / side / "report", result) for side, result in
               (("lean", lean), ("full", full))]
    assert figures[0].extra["viewer_omitted"] and figures[0].extra["worst"]
    assert repr(figures[0].files) == repr(figures[1].files) and repr(figures[0].extra) == repr(figures[1].extra)
    assert files(tmp_path / "lean" / "report") == files(tmp_path / "full" / "report")


@pytest.mark.parametrize("name", ["diffuse_shadows_ground", "mirror_ball"])
def test_figures_and_viewer_data_drawn_in_forked_workers_are_those_drawn_here(name, tmp_path, monkeypatch):
    """Maps on disk: the figures drawn by forked workers, and the viewer data written from the arrays they
    encoded, are the files drawn in this process, byte for byte."""
    import harness.report.html

    scene = load_scene(DEFAULT_SCENES_DIR / name / "scene.toml")
    monkeypatch.setattr(harness.run, "ON_DISK_PIXELS", 0)
    result = run_scene(scene, resolve("naive-f32"), tmp_path / "run")
    assert result.maps.on_disk
    written, pools, made = {}, [], harness.report.html.Jobs
    monkeypatch.setattr(harness.report.html, "Jobs", lambda jobs, workers: pools.append((len(jobs), workers))
                        or made(jobs, workers))
    monkeypatch.setattr(harness.report.html, "cores", lambda: 2)
    for side, forked in (("here", False), ("forked", True)):
        monkeypatch.setattr(harness.report.html, "fork_is_safe", lambda: forked)
        figures = write_scene_figures(tmp_path / side, result)
        written[side] = (figures.files, repr(figures.extra), files(tmp_path / side))
    # Forked, the viewer data's arrays are jobs of their own.
    assert pools[0][1] == 1 and pools[1][1] == 2 and pools[1][0] > pools[0][0], pools
    assert "viewer_data_js" in written["here"][0], name
    assert written["forked"][:2] == written["here"][:2], name
    assert written["forked"][2].keys() == written["here"][2].keys(), name
    for path, data in written["here"][2].items():
        assert written["forked"][2][path] == data, (name, str(path))


def test_custom_exr_holds_the_custom_render_losslessly_and_the_reference_stays_zip(tmp_path):
    """custom.exr (harness.store.WRITTEN: PIZ, written every run) holds the custom side's float32 radiance, t
    and sphere index of every pixel bit for bit; a stored reference stays ZIP (harness.store.STORED)."""
    import OpenEXR

    from harness.store import read_render, reference_path

    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    result = run_scene(scene, resolve("naive-f32"), tmp_path)
    compression = {}
    for name, path in (("custom", tmp_path / "custom.exr"), ("reference", reference_path(scene))):
        with OpenEXR.File(str(path)) as f:
            compression[name] = dict(f.header())["compression"]
    assert compression == {"custom": OpenEXR.PIZ_COMPRESSION, "reference": OpenEXR.ZIP_COMPRESSION}
    back = read_render(tmp_path / "custom.exr")[0]
    shape = (scene.camera.height, scene.camera.width)
    assert np.array_equal(back.radiance.reshape(*shape, 3), result.maps["custom"].astype(np.float32))
    assert np.array_equal(back.hits.index, result.maps["custom_index"])
    assert np.array_equal(back.hits.t_param, result.maps["custom_t"].astype(np.float32))
