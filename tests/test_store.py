"""The EXR store: round trip, provenance, atomic writes, clear errors."""

from __future__ import annotations

import stat

import numpy as np
import OpenEXR
import pytest

from harness import store
from harness.errors import MissingReference, ReferenceStoreError, StaleReference
from harness.outputs import TEMP_MARK
from harness.records import Hits, Render, Surface
from harness.scene_file import load_scene
from harness.store import PROVENANCE_KEYS, load_reference, read_render, reference_path, write_render
from tests.conftest import MINIMAL_SCENE, write_scene


def _render(rng, h=12, w=16, spheres=1):
    n = h * w
    index = rng.integers(-1, spheres, n).astype(np.int32)
    t = np.where(index >= 0, rng.uniform(1, 10, n), np.inf)
    return Render(Hits(t, index), Surface(rng.normal(size=(n, 3)), rng.normal(size=(n, 3))),
                  rng.uniform(0, 2, (h, w, 3)).astype(np.float32))


def _provenance(scene):
    return {k: "x" for k in PROVENANCE_KEYS} | {"scene_hash": scene.content_hash, "spp": "1", "seed": "0",
                                              "layers": "hits rgb"}


def test_round_trip(tmp_path, rng):
    render = _render(rng, spheres=3)
    write_render(tmp_path / "r.exr", render, (12, 16), {"variant": "llvm_ad_rgb"})
    back, provenance, shape = read_render(tmp_path / "r.exr")
    assert provenance == {"variant": "llvm_ad_rgb"} and shape == (12, 16)
    np.testing.assert_array_equal(back.radiance, render.radiance)
    np.testing.assert_array_equal(back.hits.index, render.hits.index)
    np.testing.assert_array_equal(back.hits.t_param, render.hits.t_param.astype(np.float32))
    np.testing.assert_array_equal(back.surface.n_world, render.surface.n_world.astype(np.float32))
    assert list(tmp_path.iterdir()) == [tmp_path / "r.exr"], "no temporary file left behind"
    # Lossless ZIP scanlines: the references live in the repository, and a reader reads them in row ranges.
    with OpenEXR.File(str(tmp_path / "r.exr")) as f:
        header = dict(f.header())  # a copy: the file's own is emptied when it closes
    assert (header["compression"], header["type"]) == (OpenEXR.ZIP_COMPRESSION, OpenEXR.scanlineimage)


def test_variance_and_a_damaged_index_read_back(tmp_path, rng):
    """The variance layers come back as written (float32, like the radiance: half of float64's memory); an
    index that is not an integer a file can hold (NaN, 2^31; only an old file read to be replaced has one) reads
    as a miss, -1."""
    render = _render(rng)
    render = Render(Hits(render.hits.t_param, render.hits.index.astype(np.float64)), render.surface,
                    render.radiance, rng.uniform(0, 1, render.radiance.shape).astype(np.float32), 16)
    render.hits.index[:3] = [np.nan, 2.0**31, 2.0]
    write_render(tmp_path / "r.exr", render, (12, 16), {"layers": "hits rgb variance", "spp": "16"})
    back = read_render(tmp_path / "r.exr")[0]
    assert back.radiance.dtype == back.variance.dtype == back.surface.p_world.dtype == np.float32
    assert back.surface.n_world.dtype == np.float32
    np.testing.assert_array_equal(back.variance, render.variance)
    assert back.hits.index[:3].tolist() == [-1, -1, 2] and back.hits.index.dtype == np.int32


def test_write_render_makes_its_folder_clears_dead_writes_and_leaves_nothing_on_failure(tmp_path, rng):
    """A render written into folders that do not exist yet, readable by all (0644: references are shared);
    the temporary file of an earlier write that was killed (its process gone) removed, another file's kept;
    a write that fails raises its own error and leaves no temporary file."""
    path = tmp_path / "a" / "b" / "r.exr"
    path.parent.mkdir(parents=True)
    dead = path.parent / f".r.exr{TEMP_MARK}999999999-x.tmp"  # no process has that id
    other = path.parent / f".s.exr{TEMP_MARK}999999999-x.tmp"
    dead.write_bytes(b"half")
    other.write_bytes(b"half")
    write_render(path, _render(rng), (12, 16))
    assert sorted(p.name for p in path.parent.iterdir()) == sorted([other.name, "r.exr"])
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    deeper = tmp_path / "c" / "d" / "r.exr"
    write_render(deeper, _render(rng), (12, 16))
    assert read_render(deeper)[2] == (12, 16)
    blocked = tmp_path / "e" / "r.exr"
    blocked.mkdir(parents=True)  # the rename onto it fails once the file is written
    with pytest.raises(IsADirectoryError):
        write_render(blocked, _render(rng), (12, 16))
    assert list(blocked.parent.iterdir()) == [blocked]


def test_load_reference_checks(tmp_path, rng):
    scene = load_scene(write_scene(tmp_path / "mini", MINIMAL_SCENE))
    with pytest.raises(MissingReference, match="harness reference --update mini"):
        load_reference(scene)
    write_render(reference_path(scene), _render(rng), (12, 16), _provenance(scene))
    load_reference(scene)

    changed = load_scene(write_scene(tmp_path / "mini", MINIMAL_SCENE.replace("radius = 1.0", "radius = 2.0")))
    with pytest.raises(StaleReference, match="stale.*harness reference --update mini"):
        load_reference(changed)

    write_render(reference_path(scene), _render(rng, h=6), (6, 16), _provenance(scene))
    with pytest.raises(StaleReference, match="resolution 16x6"):
        load_reference(scene)

    write_render(reference_path(scene), _render(rng), (12, 16), {"variant": "x"})
    with pytest.raises(ReferenceStoreError, match="lacks provenance"):
        load_reference(scene)


def test_missing_layers_and_corruption(tmp_path):
    path = tmp_path / "partial.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": np.zeros((4, 4, 3), np.float32)}) as f:
        f.write(str(path))
    with pytest.raises(ReferenceStoreError, match="missing layers hit.t"):
        read_render(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ReferenceStoreError, match="unreadable EXR") as error:
        read_render(path)
    assert str(error.value).startswith(f"{path}: ") and error.value.fix == "re-render it with `harness reference`"


def test_read_render_takes_the_layers_and_spp_its_header_names(tmp_path, rng):
    """read_render (the old file `harness reference` replaces) needs what ``harness.layers`` lists (default:
    hits and RGB) and reads ``harness.spp`` (default 1); each problem names the file, the key and the fix."""
    path = tmp_path / "r.exr"
    fix = "re-render it with `harness reference`"
    render = _render(rng)
    write_render(path, render, (12, 16), {"layers": "hits rgb", "spp": "64"})
    back, provenance, _ = read_render(path)
    assert back.spp == 64 and provenance["layers"] == "hits rgb"
    write_render(path, render, (12, 16), {})
    assert read_render(path)[0].spp == 1, "no harness.spp: one sample"

    hits_only = Render(render.hits, render.surface, None)
    write_render(path, hits_only, (12, 16), {"layers": "hits"})
    assert read_render(path)[0].radiance is None
    write_render(path, hits_only, (12, 16), {})
    with pytest.raises(ReferenceStoreError) as error:
        read_render(path)
    assert str(error.value) == f"{path}: missing layers R, G, B (harness.layers); {fix}"
    write_render(path, render, (12, 16), {"layers": "hits rgb variance"})
    with pytest.raises(ReferenceStoreError) as error:
        read_render(path)
    assert str(error.value) == f"{path}: missing layers var.R, var.G, var.B (harness.layers); {fix}"

    for spp, reason in (("x", "not an integer ('x')"), ("0", "must be >= 1, got 0")):
        write_render(path, render, (12, 16), {"spp": spp})
        with pytest.raises(ReferenceStoreError) as error:
            read_render(path)
        assert str(error.value) == f"{path}: header harness.spp: {reason}; {fix}", spp


def test_the_fix_names_the_scene_the_way_the_command_takes_it(tmp_path):
    """A TOML scene's fix names it and its folder; an XML scene's (any case of `.xml`) names the file."""
    from harness.reference.xml_import import load_xml_scene
    from harness.store import refresh_command
    from tests.test_xml_scenes import DATA

    scene = load_scene(write_scene(tmp_path / "mini", MINIMAL_SCENE))
    assert refresh_command(scene) == f"harness reference --update mini --scenes {tmp_path}"
    for name in ("trio.xml", "trio.XML"):
        path = tmp_path / name
        path.write_text((DATA / "diffuse_trio.xml").read_text())
        assert refresh_command(load_xml_scene(path)) == f"harness reference --update {path}", name


def test_a_reference_loaded_for_judging_leaves_out_its_hit_points():
    """load_reference keeps what the judge reads (hits, normals, radiance) and not the hit points, 12 bytes a
    pixel that nothing reads; read_render, the file as written, keeps every layer."""
    from harness.scene_folder import DEFAULT_SCENES_DIR

    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    judged, _ = load_reference(scene)
    whole, _, _ = read_render(reference_path(scene))
    assert judged.surface.p_world is None and whole.surface.p_world.shape == (len(whole.hits.index), 3)
    np.testing.assert_array_equal(judged.surface.n_world, whole.surface.n_world)
    np.testing.assert_array_equal(judged.hits.t_param, whole.hits.t_param)


@pytest.mark.parametrize("scanlines", [True, False])
def test_tiles_of_rows_read_and_written_as_whole_images(tmp_path, monkeypatch, scanlines):
    """A shipped reference opened and read a few rows at a time, and written back a few rows at a time, holds
    the values read whole; the same without the bindings' scanline files (store._SCANLINES False: a release
    that drops them), where both are whole-image reads and writes."""
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR
    from harness.blocks import blocks
    from harness.store import RowWriter, open_reference, read_render

    monkeypatch.setattr(store, "_SCANLINES", scanlines)
    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    monkeypatch.setattr(store, "READ_ROWS_PIXELS", scene.camera.width * 7)
    reader, provenance = open_reference(scene)
    whole, _, shape = read_render(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "reference.exr")
    rows = slice(11, 30)
    part = reader.rows(rows)
    pixels = slice(rows.start * shape[1], rows.stop * shape[1])
    assert np.array_equal(part.hits.t_param, whole.hits.t_param[pixels])
    assert np.array_equal(part.hits.index, whole.hits.index[pixels])
    assert np.array_equal(part.surface.n_world, whole.surface.n_world[pixels]) and part.surface.p_world is None
    assert np.array_equal(part.radiance, whole.radiance[rows])
    planes = reader.planes(slice(0, shape[0]))
    with RowWriter(tmp_path / "copy.exr", list(planes), shape, {"spp": "1"}) as out:
        for r in blocks(shape[0], block=5):
            out.write({n: p[r] for n, p in planes.items()})
        out.commit()
    with OpenEXR.File(str(tmp_path / "copy.exr"), separate_channels=True) as f:
        assert str(dict(f.header())["harness.spp"]) == "1"
        copy = {name: c.pixels for name, c in f.channels().items()}
    assert copy.keys() == planes.keys() and all(np.array_equal(copy[n], planes[n], equal_nan=True) for n in copy)


def test_a_forked_child_reads_an_exr_while_this_process_keeps_its_exr_threads(tmp_path, rng):
    """OpenEXR's thread pool is stopped across every fork (harness.store's fork hooks): a child of a process
    that has read EXRs on the pool (mutmut forks one per mutant; harness.forked its workers) reads one too,
    instead of waiting for ever on threads it does not have; this process's pool runs again after."""
    import os
    import time

    render = _render(rng, h=256, w=256)
    write_render(tmp_path / "r.exr", render, (256, 256))
    read_render(tmp_path / "r.exr")  # on the pool
    threads = OpenEXR.global_thread_count()
    assert threads > 0 or len(os.sched_getaffinity(0)) == 1
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 1
        try:
            back = read_render(tmp_path / "r.exr")[0]
            code = 0 if np.array_equal(back.radiance, render.radiance) else 2
        finally:
            os._exit(code)
    deadline = time.monotonic() + 30
    while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    if done[0] == 0:
        os.kill(pid, 9)
        os.waitpid(pid, 0)
        pytest.fail("the forked child still reading after 30 s")
    assert os.waitstatus_to_exitcode(done[1]) == 0
    assert OpenEXR.global_thread_count() == threads
