"""``--dask ADDRESS`` (harness/fanout.py): ``harness run``, ``stiff`` and ``reference`` fanned out over a local
Dask cluster of two worker processes give a local run's results (the same records up to timings, the same
exit code, the same files, the same EXR bits), and a cluster that cannot do the work is one line, exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.reference.workflow import diff_references
from harness.scene_folder import DEFAULT_SCENES_DIR
from harness.store import read_render
from tests.conftest import stable_results

distributed = pytest.importorskip("distributed")

SCENES = ["far_small_sphere", "single_flat_sphere", "mirror_ball"]
"""Small shipped scenes: a stiff one (families far and tiny), a flat one, one with secondary rays."""
ROOT = Path(__file__).resolve().parent.parent


def _local_cluster(tmp: Path, **config):
    import dask

    with dask.config.set(config):  # read when the scheduler starts (here, in this process)
        return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                        local_directory=str(tmp))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler in this process and two worker processes, whose working directory is the repository's (so
    ``tests.plugins`` imports there, as on the client)."""
    cluster = _local_cluster(tmp_path_factory.mktemp("dask"))
    yield cluster.scheduler_address
    cluster.close()


def _files(run: Path) -> dict[str, bytes]:
    """Every results.json (without what differs between two runs) and every EXR of a run folder."""
    out = {}
    for path in sorted(run.rglob("*")):
        name = path.relative_to(run).as_posix()
        if path.name == "results.json":
            out[name] = stable_results(json.loads(path.read_text()))
        elif path.suffix == ".exr":
            out[name] = path.read_bytes()
    return out


def test_run_equals_a_local_run(tmp_path, cluster, capsys):
    """Two intersectors (a registered one that passes, a plugin that fails, so a matrix and exit 1) on three
    scenes with their stiff families: the same results.json records, the same EXRs, the same exit code."""
    args = ["run", *SCENES, "--intersector", "rtg-f32", "--intersector", "tests.plugins.faulty:far_root"]
    local = main([*args, "--reports", str(tmp_path / "local")])
    fanned = main([*args, "--reports", str(tmp_path / "dask"), "--dask", cluster])
    out = capsys.readouterr()
    assert (local, fanned) == (1, 1), out.err
    expected, got = _files((tmp_path / "local" / "latest").resolve()), _files((tmp_path / "dask" / "latest").resolve())
    assert sorted(got) == sorted(expected)
    assert len([n for n in got if n.endswith("custom.exr")]) == 2 * len(SCENES)
    for name in expected:
        assert got[name] == expected[name], name


def test_an_xml_scene_runs_as_a_local_run(tmp_path, cluster, capsys, monkeypatch):
    """A Mitsuba XML scene (its reference NAME.reference.exr beside it) staged on the workers as a scene.toml
    is: the same records and EXRs as a local run."""
    monkeypatch.delenv("CI", raising=False)  # `harness reference` writes only off CI
    folder = tmp_path / "xml"
    folder.mkdir()
    shutil.copyfile(ROOT / "tests" / "data" / "mitsuba_xml" / "mirror_and_lights.xml", folder / "mirror.xml")
    assert main(["reference", str(folder / "mirror.xml")]) == 0
    args = ["run", "--scenes", str(folder), "--no-stiff"]
    local = main([*args, "--reports", str(tmp_path / "local")])
    fanned = main([*args, "--reports", str(tmp_path / "dask"), "--dask", cluster])
    assert (local, fanned) == (0, 0), capsys.readouterr()
    expected, got = _files((tmp_path / "local" / "latest").resolve()), _files((tmp_path / "dask" / "latest").resolve())
    assert sorted(got) == sorted(expected) and got == expected


def test_stiff_equals_a_local_run(tmp_path, cluster, capsys):
    args = ["stiff", "--rays", "300", "--intersector", "rtg-f32", "--intersector", "naive-f32",
            "--family", "far", "--family", "grazing", "--family", "invalid"]
    local = main([*args, "--reports", str(tmp_path / "local"), "--json", str(tmp_path / "local.json")])
    fanned = main([*args, "--reports", str(tmp_path / "dask"), "--json", str(tmp_path / "dask.json"),
                   "--dask", cluster])
    capsys.readouterr()
    assert fanned == local
    expected, got = (stable_results(json.loads((tmp_path / f"{k}.json").read_text())) for k in ("local", "dask"))
    assert list(got["stability"]["families"]) == ["far", "grazing", "invalid"]
    assert got == expected


def test_reference_equals_a_local_run(tmp_path, cluster, capsys, monkeypatch):
    """Rendered on the workers and written here: the same bits as rendered here, and what ``harness reference
    --check`` accepts of the shipped ones (Mitsuba's LLVM kernels are compiled for the host CPU:
    harness.reference.workflow.RADIANCE_ATOL and RADIANCE_RTOL)."""
    monkeypatch.delenv("CI", raising=False)  # `harness reference` writes only off CI
    names = ["single_flat_sphere", "far_sphere"]
    for where in ("local", "dask"):
        for name in names:
            shutil.copytree(DEFAULT_SCENES_DIR / name, tmp_path / where / name)
            (tmp_path / where / name / "reference.exr").unlink()
    assert main(["reference", "--scenes", str(tmp_path / "local")]) == 0
    assert main(["reference", "--scenes", str(tmp_path / "dask"), "--dask", cluster]) == 0
    assert main(["reference", "--check", "--scenes", str(tmp_path / "dask"), "--dask", cluster]) == 0
    capsys.readouterr()
    for name in names:
        written = (tmp_path / "dask" / name / "reference.exr").read_bytes()
        assert written == (tmp_path / "local" / name / "reference.exr").read_bytes(), name
        ours, shipped = (read_render(folder / name / "reference.exr") for folder in (tmp_path / "dask",
                                                                                   DEFAULT_SCENES_DIR))
        diff = diff_references(shipped[0], shipped[1], ours[0], ours[1])
        assert not diff.changed, f"{name}: {'; '.join(diff.lines)}"


def test_reference_tiles_equal_local_ones(cluster, mitsuba_variant):
    """A task per tile of image rows, taken in order: each tile the one rendered here, bit for bit."""
    from harness.fanout import connect
    from harness.reference.render import render_tiles
    from harness.scene_file import load_scene

    scene = load_scene(DEFAULT_SCENES_DIR / "diffuse_shadows_ground" / "scene.toml")
    tile_pixels = 40 * scene.camera.width
    local = list(render_tiles(scene, mitsuba_variant, tile_pixels))
    with connect(cluster) as fanout:
        fanned = list(fanout.render_references([scene], mitsuba_variant, tile_pixels)(0))
    assert [rows for rows, _, _ in fanned] == [rows for rows, _, _ in local] and len(local) == 4
    for (rows, ours, provenance), (_, theirs, local_provenance) in zip(fanned, local):
        assert provenance == local_provenance
        for a, b in ((ours.hits.t_param, theirs.hits.t_param), (ours.hits.index, theirs.hits.index),
                     (ours.surface.p_world, theirs.surface.p_world), (ours.radiance, theirs.radiance)):
            np.testing.assert_array_equal(a, b, err_msg=f"rows {rows}")


def test_a_plugin_the_workers_cannot_import(tmp_path, cluster, capsys, monkeypatch):
    """Importable here (in this working directory), not on the workers: one line naming the worker, exit 2,
    no run folder left."""
    shutil.copyfile(ROOT / "tests" / "plugins" / "faulty.py", tmp_path / "only_here.py")
    monkeypatch.chdir(tmp_path)
    code = main(["run", "far_sphere", "--no-stiff", "--intersector", "only_here:far_root",
                 "--reports", str(tmp_path / "reports"), "--dask", cluster])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "cannot import 'only_here'" in err[0] and "on Dask worker tcp://" in err[0], err
    assert not any((tmp_path / "reports").glob("2*"))


def test_a_worker_that_dies(tmp_path, capsys):
    """A plugin that kills the worker running it (as a crash or the OOM killer would): with no retry allowed,
    one line naming the scene, exit 2, no run folder left."""
    dying = _local_cluster(tmp_path / "dask", **{"distributed.scheduler.allowed-failures": 0})
    try:
        code = main(["run", "far_sphere", "--no-stiff", "--intersector", "tests.plugins.kills_host:intersect",
                     "--reports", str(tmp_path / "reports"), "--dask", dying.scheduler_address])
    finally:
        dying.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "every worker that ran scene far_sphere died" in err[0], err
    assert not any((tmp_path / "reports").glob("2*"))


@pytest.mark.parametrize("address,message", [
    ("tcp://127.0.0.1:1", "cannot reach the scheduler"),
    ("nonsense", "not a scheduler address"),
    ("foo://host:1", "not a scheduler address"),
])
def test_a_scheduler_that_cannot_be_reached(tmp_path, capsys, monkeypatch, address, message):
    monkeypatch.setattr("harness.fanout.CONNECT_TIMEOUT_S", 1.0)
    code = main(["run", "far_sphere", "--no-stiff", "--reports", str(tmp_path), "--dask", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [err[0]] and err[0].startswith(f"error: --dask {address}: {message}"), err
    assert not any(tmp_path.glob("2*"))


def test_the_cli_does_not_import_dask():
    """Dask loads with --dask only: the CLI's start stays as fast without it."""
    code = "import sys, harness.cli; print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


def test_a_scheduler_without_workers(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("harness.fanout.FIRST_WORKER_TIMEOUT_S", 1.0)
    empty = distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", dashboard_address=":0")
    try:
        code = main(["stiff", "--rays", "10", "--reports", str(tmp_path), "--dask", empty.scheduler_address])
    finally:
        empty.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "no worker joined the scheduler within 1 s" in err[0], err


def test_families_measured_apart_join_into_one_measurement():
    """What the client joins from a task per family is what one measurement of them all records."""
    from harness.entrants import resolve
    from harness.stiff.measure import measure
    from harness.stiff.stability import join

    entrants = [resolve("rtg-f32"), resolve("naive-f64")]
    families = ["tiny", "far", "invalid"]
    whole = measure(entrants, families, seed=3, n_rays=200)
    joined = join([measure(entrants, [f], seed=3, n_rays=200) for f in families], families)
    assert (joined.seed, joined.rays_per_family, joined.families, joined.entrants) == (
        whole.seed, whole.rays_per_family, whole.families, whole.entrants)
    assert list(joined.cells) == list(whole.cells)
    records = [json.dumps([c.record() for c in m.cells.values()], sort_keys=True) for m in (joined, whole)]
    assert records[0] == records[1]  # as text: NaN (no hit to measure) equals NaN
    assert sorted(joined.seconds) == sorted(whole.seconds)
