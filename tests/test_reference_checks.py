"""Stored references are checked on load (issue 13, point 2): corrupt or edited copies of a real shipped
reference, made with OpenEXR, are refused by `harness run` and `harness reference --check` alike, with exit
code 2, one line naming the file and the layer or header key, no traceback, and nothing written over them; a
reference the exact oracle contradicts too often is refused as untrustworthy; pixels where only Mitsuba is
wrong are counted; stale temporary files of killed writes are removed by the next run."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from harness import reference_content, store
from harness.outputs import STALE_TEMP_SECONDS, TEMP_MARK
from harness.cli import main
from harness.compare.hits import REFERENCE_WRONG_SHARE_MAX, trusted_reference
from harness.compare.images import compare_images
from harness.errors import ReferenceStoreError
from harness.records import Hits, Render
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import REFERENCE_NAME, load_reference

HITS_ONLY, SHADED, SAMPLED = "single_flat_sphere", "diffuse_shadows_ground", "environment_lit"


def _copy(tmp_path: Path, name: str) -> Path:
    """A scene folder with the shipped scene file and reference; returns the reference's path."""
    folder = tmp_path / "scenes" / name
    folder.mkdir(parents=True)
    for file in (SCENE_FILE, REFERENCE_NAME):
        shutil.copyfile(DEFAULT_SCENES_DIR / name / file, folder / file)
    return folder / REFERENCE_NAME


def _edit(path: Path, change) -> None:
    """Rewrite the EXR at ``path`` with OpenEXR, as someone editing it by hand would: ``change(provenance,
    channels)`` edits the ``harness.*`` attributes (without the prefix) and the float channels in place."""
    with OpenEXR.File(str(path), separate_channels=True) as f:
        header = dict(f.header())
        channels = {name: np.array(c.pixels) for name, c in f.channels().items()}
    provenance = {k[len("harness."):]: str(v) for k, v in header.items() if str(k).startswith("harness.")}
    change(provenance, channels)
    new_header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    new_header.update({f"harness.{k}": v for k, v in provenance.items()})
    with OpenEXR.File(new_header, {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in channels.items()}) as f:
        f.write(str(path))


def _first_hit(channels) -> tuple[int, int]:
    """A hit pixel in the middle of the hits (deep inside a sphere)."""
    inside = np.argwhere(channels["hit.index"] >= 0)
    row, col = inside[len(inside) // 2]
    return int(row), int(col)


def _set(layer: str, value: float, where=None):
    def change(provenance, channels):
        channels[layer][where or _first_hit(channels)] = value
    return change


def _drop(*layers: str, declared: str | None = None):
    def change(provenance, channels):
        for layer in layers:
            del channels[layer]
        if declared is not None:
            provenance["layers"] = declared  # the header edited to match: the scene's stages still decide
    return change


def _header(key: str, value: str | None):
    def change(provenance, channels):
        if value is None:
            del provenance[key]
        else:
            provenance[key] = value
    return change


def _all_miss(provenance, channels):
    channels["hit.index"][...] = -1
    channels["hit.t"][...] = np.inf
    for name in [n for n in channels if n.startswith(("hit.N", "hit.P"))]:
        channels[name][...] = 0


CASES = {
    "removed R, header says hits only": (SHADED, _drop("R", declared="hits"),
                                         "missing layers R (the scene's stages: hits shading shadows)"),
    "removed hit.index": (HITS_ONLY, _drop("hit.index"), "missing layers hit.index "),
    "removed var.G": (SAMPLED, _drop("var.G"), "missing layers var.G "),
    "NaN radiance": (SHADED, _set("R", np.nan), "R: 1 pixels are NaN or infinite"),
    "+inf radiance": (SHADED, _set("G", np.inf, (0, 0)), "G: 1 pixels are NaN or infinite"),
    "negative variance": (SAMPLED, _set("var.B", -1.0, (0, 0)), "var.B: 1 pixels are NaN, infinite or negative"),
    "index out of range": (HITS_ONLY, _set("hit.index", 7), "hit.index: 1 pixels hold a value that is not a sphere"),
    "index one past the last sphere": (HITS_ONLY, _set("hit.index", 1),  # the scene has one sphere, index 0
                                       "): an integer in -1..0 (-1 a miss; the scene has 1 spheres)"),
    "index NaN": (HITS_ONLY, _set("hit.index", np.nan), "hit.index: 1 pixels"),
    "index not integral": (HITS_ONLY, _set("hit.index", 0.5), "hit.index: 1 pixels"),
    "index below -1": (HITS_ONLY, _set("hit.index", -2, (0, 0)), "hit.index: 1 pixels"),
    "t NaN on a hit": (HITS_ONLY, _set("hit.t", np.nan), "hit.t: 1 hits have a t that is not finite and > 0"),
    "t negative on a hit": (HITS_ONLY, _set("hit.t", -3.0), "hit.t: 1 hits"),
    "t finite on a miss": (HITS_ONLY, _set("hit.t", 2.0, (0, 0)), "hit.t: 1 misses have a t other than inf"),
    "normal NaN": (SHADED, _set("hit.N.Y", np.nan), "hit.N.Y: 1 pixels are NaN or infinite"),
    "spp 0": (HITS_ONLY, _header("spp", "0"), "header harness.spp: must be >= 1, got 0"),
    "spp not an integer": (HITS_ONLY, _header("spp", "many"), "header harness.spp: not an integer"),
    "spp not the scene's": (SAMPLED, _header("spp", "16"), "header harness.spp: 16 differs from the scene's"),
    "seed not an integer": (HITS_ONLY, _header("seed", "x"), "header harness.seed: not an integer"),
    "convergence not JSON": (SAMPLED, _header("convergence", "{4: 0.1"), "header harness.convergence: not a JSON"),
    "convergence NaN": (SAMPLED, _header("convergence", '{"4": NaN, "16": 0.1, "64": 0.1}'),
                        "header harness.convergence: not a JSON"),
    "convergence other ladder": (SAMPLED, _header("convergence", '{"4": 0.1}'),
                                 "header harness.convergence: spp [4] differ"),
    "convergence long garbage": (SAMPLED, _header("convergence", "x" * 80),
                                 "header harness.convergence: not a JSON object of spp -> finite error >= 0 "
                                 f"({'x' * 60!r})"),
    "convergence infinite": (SAMPLED, _header("convergence", '{"4": Infinity, "16": 0.1, "64": 0.1}'),
                             "header harness.convergence: not a JSON"),
    "convergence at 1 spp": (SAMPLED, _header("convergence", '{"1": 0.3}'),
                             "header harness.convergence: spp [1] differ"),
    "convergence missing": (SAMPLED, _header("convergence", None),
                            "header harness.convergence: missing (Mitsuba's convergence study of a Monte Carlo "
                            "scene)"),
    "all miss, provenance intact": (SHADED, _all_miss, "hit.index, hit.t: untrustworthy reference: the exact "
                                                       "oracle contradicts Mitsuba's hits on "),
}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err, out + err
    return code, out, err


def _refused_alike(tmp_path, capsys, monkeypatch, name: str, reference: Path, message: str) -> None:
    """`harness run` and `harness reference --check` both refuse ``reference`` with exit code 2, the same
    one-line message naming the file, and leave the scene folder as it was."""
    monkeypatch.delenv("CI", raising=False)
    scenes, reports = reference.parent.parent, tmp_path / "reports"
    before = _snapshot(reference.parent)
    code, out, err = _run(capsys, "run", name, "--scenes", str(scenes), "--reports", str(reports), "--no-stiff")
    assert code == 2, out + err
    (line,) = [x for x in out.splitlines() if x.startswith("[")]
    assert line.startswith(f"[rtg-f32] {name}: ERROR {reference}: "), line
    assert message in line and f"harness reference --update {name}" in line, line
    assert not list(reports.glob(f"*/{name}/*.exr")), "nothing of the scene is written into the report"

    code, out, err = _run(capsys, "reference", "--check", name, "--scenes", str(scenes))
    errors = [x for x in err.splitlines() if x.startswith("error:")]
    assert code == 2 and errors == [f"error: {line.split(': ERROR ', 1)[1]}"], out + err
    assert _snapshot(reference.parent) == before, "the reference is left as it was"


@pytest.mark.parametrize("case", sorted(CASES))
def test_corrupt_reference_is_refused(tmp_path, capsys, monkeypatch, case):
    name, change, message = CASES[case]
    reference = _copy(tmp_path, name)
    _edit(reference, change)
    _refused_alike(tmp_path, capsys, monkeypatch, name, reference, message)


def test_a_convergence_study_with_an_error_of_zero_is_accepted(tmp_path):
    """An error of exactly 0 at some spp is a value the study can hold (>= 0, finite): the reference loads."""
    reference = _copy(tmp_path, SAMPLED)
    scene = load_scene(reference.parent / SCENE_FILE)
    _, provenance = load_reference(scene)
    study = json.loads(provenance["convergence"])
    _edit(reference, _header("convergence", json.dumps({k: 0.0 if i == 0 else v
                                                        for i, (k, v) in enumerate(study.items())})))
    assert json.loads(load_reference(scene)[1]["convergence"])[next(iter(study))] == 0.0


@pytest.mark.parametrize("kind,message", [("directory", "is a directory"), ("fifo", "not a regular file"),
                                          ("dangling link", "a dangling symbolic link")])
def test_reference_that_is_not_a_file(tmp_path, capsys, monkeypatch, kind, message):
    """Not "no stored reference": something is there, and it is neither read (a FIFO would block) nor replaced."""
    reference = _copy(tmp_path, HITS_ONLY)
    reference.unlink()
    {"directory": reference.mkdir, "fifo": lambda: os.mkfifo(reference),
     "dangling link": lambda: reference.symlink_to(tmp_path / "gone.exr")}[kind]()
    _refused_alike(tmp_path, capsys, monkeypatch, HITS_ONLY, reference, f"unreadable reference: {message}")
    code, _, err = _run(capsys, "reference", "--missing", "--scenes", str(reference.parent.parent))
    assert code == 2 and err.startswith(f"error: {reference}: unreadable reference: {message}"), err
    assert os.path.lexists(reference) and not reference.is_file()


def test_edited_file_still_passes_unedited(tmp_path, capsys):
    """The editing helper itself changes nothing: a rewritten but unedited copy passes, so the refusals above
    come from the edits."""
    reference = _copy(tmp_path, HITS_ONLY)
    _edit(reference, lambda provenance, channels: None)
    code, out, _ = _run(capsys, "run", HITS_ONLY, "--scenes", str(reference.parent.parent),
                        "--reports", str(tmp_path / "r"), "--no-stiff")
    assert code == 0, out


def test_trust_share_boundary(tmp_path):
    """Mitsuba's hits turned into misses on just under and just over REFERENCE_WRONG_SHARE_MAX of the rays that
    hit: the first is judged (the errors shown), the second refused."""
    scene = load_scene(_copy(tmp_path, HITS_ONLY).parent / SCENE_FILE)
    reference, _ = load_reference(scene)
    hits = np.flatnonzero(reference.hits.hit)
    allowed = int(REFERENCE_WRONG_SHARE_MAX * hits.size)

    def with_misses(count: int) -> Render:
        index, t = reference.hits.index.copy(), reference.hits.t_param.copy()
        rows = hits[len(hits) // 2 - count // 2:][:count]  # deep inside the disc: not silhouette rays
        index[rows], t[rows] = -1, np.inf
        return Render(Hits(t, index), reference.surface, reference.radiance, reference.variance, reference.spp)

    trusted_reference(scene, with_misses(allowed))
    with pytest.raises(ReferenceStoreError, match=rf"on {allowed + 1} of the {hits.size} rays"):
        trusted_reference(scene, with_misses(allowed + 1))


def test_trust_uses_the_scenes_tolerances_and_the_callers_fix(tmp_path, monkeypatch):
    """`harness reference --check` judges a reference with the scene's own float32 band and silhouette limit,
    and a refusal carries the fix its caller names."""
    import harness.compare.hits as hits_module

    scene = load_scene(_copy(tmp_path, HITS_ONLY).parent / SCENE_FILE)
    reference, _ = load_reference(scene)
    seen = {}
    judge = hits_module.judge_in_tiles

    def spy(query, answers, **tolerances):
        seen.update(tolerances)
        return judge(query, answers, **tolerances)

    monkeypatch.setattr(hits_module, "judge_in_tiles", spy)
    trusted_reference(scene, reference)
    gates = scene.gates["f32"]
    assert seen == {"band_ulps": gates["ambiguity_band_ulps"], "silhouette_ulps": gates["silhouette_ulps_max"]}
    all_miss = Render(Hits(np.full_like(reference.hits.t_param, np.inf), np.full_like(reference.hits.index, -1)),
                      reference.surface, reference.radiance, reference.variance, reference.spp)
    with pytest.raises(ReferenceStoreError) as error:
        trusted_reference(scene, all_miss, fix="run `make references`")
    assert error.value.fix == "run `make references`" and error.value.path == str(store.reference_path(scene))


def test_check_content_names_the_file_and_the_fix(tmp_path):
    """What Mitsuba rendered is checked as a stored reference would be before `harness reference` stores it."""
    scene = load_scene(_copy(tmp_path, HITS_ONLY).parent / SCENE_FILE)
    reference, provenance, shape = store.read_render(store.reference_path(scene))  # every layer, as rendered
    index = reference.hits.index.copy()
    index[0] = 7  # no such sphere
    bad = Render(Hits(reference.hits.t_param, index), reference.surface, reference.radiance, reference.variance,
                 reference.spp)
    with pytest.raises(ReferenceStoreError) as error:
        reference_content.check_content(tmp_path / "new.exr", store.render_channels(bad, shape),
                                        provenance, scene, "fix it")
    assert error.value.path == str(tmp_path / "new.exr") and error.value.fix == "fix it"
    assert "hit.index: 1 pixels hold a value that is not a sphere" in error.value.reason


def test_pixels_where_only_mitsuba_is_wrong_are_reported(tmp_path, capsys):
    """Five of Mitsuba's hits deep inside a sphere edited to misses: the scene is judged (Mitsuba's errors never
    fail it), and the five pixels the shading check cannot judge are counted in results.json and on the
    console, with examples on the scene page's record."""
    reference = _copy(tmp_path, SHADED)
    rows = []

    def five_misses(provenance, channels):
        inside = np.argwhere(channels["hit.index"] >= 0)
        for row, col in inside[len(inside) // 2:][:5]:
            rows.append((int(row), int(col)))
            channels["hit.index"][row, col], channels["hit.t"][row, col] = -1, np.inf
    _edit(reference, five_misses)
    reports = tmp_path / "reports"
    code, out, _ = _run(capsys, "run", SHADED, "--scenes", str(reference.parent.parent), "--reports", str(reports),
                        "--no-stiff")
    assert code == 0, out
    assert "Mitsuba wrong on 5 rays, 5 pixels left out of the shading check" in out, out
    record = json.loads((reports / "latest" / "results.json").read_text())["scenes"][0]
    assert record["metrics"]["hits"]["reference_wrong"] == 5
    assert record["metrics"]["shading"]["mitsuba_wrong_pixels"] == 5
    shown = {(e["row"], e["col"]) for e in record["examples"] if e["class"] == "Mitsuba: false miss"}
    assert shown and shown <= set(rows)


def test_nonfinite_custom_pixel_fails_where_the_hits_disagree():
    """A custom pixel that is NaN fails the pixel check even where the two sides disagree on the hit (before,
    those pixels left the check whatever they held)."""
    reference = np.zeros((2, 2, 3), np.float32)
    custom = reference.copy()
    custom[0, 0] = np.nan
    disagree = np.zeros((2, 2), bool)
    disagree[0, 0] = True
    result = compare_images(custom, reference, hit_disagree=disagree, abs_tol=1e-4, rel_tol=1e-3,
                            reference_wrong=disagree)
    assert result.metrics["pixels_over_tol"] == 1 and result.metrics["mitsuba_wrong_pixels"] == 1


KILLED_WRITER = """
import os, signal, sys
import numpy as np
import OpenEXR
from harness.records import Hits, Render, Surface
from harness.store import write_render

def killed(self, path):
    os.kill(os.getpid(), signal.SIGKILL)  # as if killed while the temporary file is being written

OpenEXR.File.write = killed
OpenEXR.OutputFile = lambda path, header: killed(None, path)  # the scanline writer, where the bindings have it
n = 4
write_render(sys.argv[1], Render(Hits(np.ones(n), np.zeros(n, dtype=np.int32)), Surface(np.zeros((n, 3)),
             np.zeros((n, 3))), None), (2, 2), {})
"""


def test_stale_temp_files_are_removed_by_the_next_run(tmp_path, capsys):
    reference = _copy(tmp_path, HITS_ONLY)
    folder = reference.parent
    killed = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(reference)], cwd=Path(__file__).parent.parent,
                            capture_output=True, text=True)
    assert killed.returncode == -9, killed.stderr
    (left,) = folder.glob(".reference.exr.*.tmp")  # what a killed write leaves
    legacy = folder / ".reference.exr.abcd1234.tmp"  # an older harness's name, from before this process
    legacy.write_bytes(b"x")
    os.utime(legacy, (store._STARTED_S - 60, store._STARTED_S - 60))
    live = folder / f".reference.exr{TEMP_MARK}{os.getppid()}-live0001.tmp"  # a writer that is still alive: kept
    live.write_bytes(b"x")
    old_live = folder / f".reference.exr{TEMP_MARK}{os.getppid()}-old00001.tmp"  # alive id, but an hour old: reused id
    old_live.write_bytes(b"x")
    then = time.time() - STALE_TEMP_SECONDS - 60
    os.utime(old_live, (then, then))
    not_ours = [folder / ".reference.exr.tmp", folder / "notes.tmp", folder / ".other.exr.abcd1234.tmp"]
    for path in not_ours:
        path.write_bytes(b"x")
    directory = folder / f".reference.exr{TEMP_MARK}1-dir00001.tmp"
    directory.mkdir()

    code, out, _ = _run(capsys, "run", HITS_ONLY, "--scenes", str(folder.parent), "--reports",
                        str(tmp_path / "r"), "--no-stiff")
    assert code == 0, out
    assert not left.exists() and not legacy.exists() and not old_live.exists()
    assert live.exists() and directory.is_dir() and all(p.exists() for p in not_ours)


def test_what_mitsuba_renders_is_checked_before_it_is_stored(tmp_path, capsys, monkeypatch):
    """A light so bright that Mitsuba's float32 radiance overflows: the render is refused as a stored one would
    be (or the scene before it, once scene files bound their values), and no reference is written."""
    monkeypatch.delenv("CI", raising=False)
    from tests.conftest import MINIMAL_SCENE, write_scene

    scene_file = write_scene(tmp_path / "scenes" / "blinding", MINIMAL_SCENE.replace("intensity = 10.0",
                                                                                     "intensity = 1e300"))
    code, out, err = _run(capsys, "reference", "blinding", "--scenes", str(tmp_path / "scenes"))
    errors = [x for x in err.splitlines() if x.startswith("error:")]
    assert code == 2 and len(errors) == 1 and "blinding" in errors[0], out + err
    assert sorted(p.name for p in scene_file.parent.iterdir()) == [SCENE_FILE]


def _several(provenance, channels):
    """Bad values in several tiles of 3 rows: a NaN index late, an index out of range early; a negative t on
    a hit; a NaN normal in the last rows."""
    hits = np.argwhere(channels["hit.index"] >= 0)
    late, early = tuple(hits[-1]), tuple(hits[0])
    channels["hit.index"][late] = np.nan
    channels["hit.index"][early] = 7
    channels["hit.t"][tuple(hits[len(hits) // 2])] = -1.0
    channels["hit.N.Z"][late] = np.nan


@pytest.mark.parametrize("change", [_several, _set("hit.t", -2.0), _set("R", np.inf, (0, 0)), _set("hit.N.X", np.nan)])
def test_content_checked_in_tiles_says_what_a_whole_check_says(tmp_path, monkeypatch, change):
    """open_reference checks a reference a few rows at a time (store.READ_ROWS_PIXELS), tallying each check's
    count and first pixel over the tiles: its message is the one check_content gives on the whole file."""
    scene, whole = _whole_check(tmp_path, change)
    monkeypatch.setattr(store, "READ_ROWS_PIXELS", scene.camera.width * 3)
    with pytest.raises(ReferenceStoreError) as tiled:
        store.open_reference(scene)
    assert str(tiled.value) == whole
    assert "hit.index: 2 pixels" in whole or change is not _several


def _whole_check(tmp_path, change):
    """A copy of the shaded scene with ``change`` made to its reference, and the message check_content gives
    on the whole file."""
    reference = _copy(tmp_path, SHADED)
    _edit(reference, change)
    scene = load_scene(reference.parent / SCENE_FILE)
    fix = f"run `{store.refresh_command(scene)}`"
    provenance, channels = store._read_exr(reference, fix)
    with pytest.raises(ReferenceStoreError) as whole:
        reference_content.check_content(reference, channels, provenance, scene, fix)
    return scene, str(whole.value)


@pytest.mark.parametrize("forked", [False, True], ids=["here", "forked"])
@pytest.mark.parametrize("change", [_several, _set("hit.index", 7), _set("hit.N.X", np.nan)])
def test_a_run_checks_the_reference_as_its_tiles_read_it_and_says_what_a_whole_check_says(
        tmp_path, monkeypatch, change, forked):
    """`harness run` reads its reference once: each tile's rows are checked as they are read (a tile that
    fails is not judged: an index out of range never reaches the judge), the tiles' tallies joined in order,
    here or in forked workers, and the scene is an error with the whole-file check's message, nothing of the
    custom render left."""
    import harness.run
    import harness.run_tiles
    from harness.entrants import resolve
    from harness.results import ERROR

    scene, whole = _whole_check(tmp_path, change)
    monkeypatch.setattr(harness.run, "ON_DISK_PIXELS", 0)
    monkeypatch.setattr(harness.run_tiles, "fork_is_safe", lambda: forked)
    monkeypatch.setattr(harness.run_tiles, "FORK_PIXELS_MIN", 0)
    out = tmp_path / "run"
    result = harness.run.run_scene(scene, resolve("rtg-f32"), out, tile_pixels=scene.camera.width * 3)
    assert result.status == ERROR and result.error == whole, result.error
    assert not list(out.glob("*.exr")) and not list(out.glob(".*.tmp")), sorted(p.name for p in out.iterdir())
