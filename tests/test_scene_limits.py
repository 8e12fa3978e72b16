"""What a scene may ask of float32, Mitsuba and the harness (harness/scene_limits.py): files read safely (FIFOs,
devices, symlinks, size), a scene with no exact hit refused unless it declares ``tests_misses``, the reserved
folder names cover what a run writes, every limit is in the README, each limit holds at its edge, and scenes at
the ends of the length range still render finite and agree on both sides. The plain-TOML cases are in the
malformed corpus (tests/malformed/)."""

from __future__ import annotations

import os
import re
import signal
import stat
from pathlib import Path

import numpy as np
import pytest

from harness import scene_limits
from harness.cli import main
from harness.errors import SceneError
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE, load_scenes, scene_paths
from tests.conftest import MINIMAL_SCENE, SHIPPED_SCENES, write_scene

README = (Path(__file__).parent.parent / "README.md").read_text()
HANG_LIMIT_S = 30
"""A command that has not answered by then hangs (a FIFO's open blocks, /dev/zero never ends)."""


class Hung(Exception):
    pass


def _main_with_timeout(argv: list[str]) -> int:
    """``main(argv)``, interrupted by SIGALRM (a failure, not a hung suite) if it does not return in time: the
    signal also breaks a blocking open() of a FIFO or an endless read of /dev/zero."""
    def hung(*_):
        raise Hung(f"harness {' '.join(argv)} did not return within {HANG_LIMIT_S} s")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.setitimer(signal.ITIMER_REAL, HANG_LIMIT_S)
    try:
        return main(argv)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _refused(tmp_path, capsys, command: str, scene_file: Path, key: str, reason: str) -> None:
    scenes, reports = scene_file.parent.parent, tmp_path / "reports"
    extra = ["--reports", str(reports)] if command == "run" else []
    code = _main_with_timeout([command, "--scenes", str(scenes), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: {scene_file}: {key}: ") and reason in err, err
    assert not reports.exists()


@pytest.fixture(autouse=True)
def _no_ci(monkeypatch):
    monkeypatch.delenv("CI", raising=False)


# --- files ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "reference"])
def test_a_fifo_is_refused_without_blocking(tmp_path, capsys, command):
    path = tmp_path / "scenes" / "pipe" / SCENE_FILE
    path.parent.mkdir(parents=True)
    os.mkfifo(path)
    _refused(tmp_path, capsys, command, path, "(file)", "not a regular file (a FIFO)")


@pytest.mark.parametrize("command", ["run", "reference"])
def test_a_device_behind_a_symlink_is_refused(tmp_path, capsys, command):
    path = tmp_path / "scenes" / "zero" / SCENE_FILE
    path.parent.mkdir(parents=True)
    path.symlink_to("/dev/zero")
    _refused(tmp_path, capsys, command, path, "(file)", "not a regular file (a character device)")


@pytest.mark.parametrize("command", ["run", "reference"])
@pytest.mark.parametrize("target,reason", [("nowhere.toml", "dangling symlink"), (SCENE_FILE, "symlink loop")])
def test_a_broken_symlink_is_an_error_not_a_skipped_scene(tmp_path, capsys, command, target, reason):
    """Before, the scene was left out and the run passed on the others (or on none)."""
    write_scene(tmp_path / "scenes" / "good", MINIMAL_SCENE)
    path = tmp_path / "scenes" / "broken" / SCENE_FILE
    path.parent.mkdir(parents=True)
    path.symlink_to(target)
    _refused(tmp_path, capsys, command, path, "(file)", reason)


def test_a_symlink_to_a_scene_file_is_followed(tmp_path):
    """Symlinks are resolved: the scene is the target's content, named by the folder that holds the link."""
    target = write_scene(tmp_path / "elsewhere" / "original", MINIMAL_SCENE)
    link = tmp_path / "scenes" / "linked" / SCENE_FILE
    link.parent.mkdir(parents=True)
    link.symlink_to(target)
    (scene,) = load_scenes(scene_paths(tmp_path / "scenes"))
    assert scene.name == "linked" and scene.path == link and scene.spheres[0].radius == 1.0


def test_a_file_past_the_size_limit_is_refused_unread(tmp_path, capsys):
    path = write_scene(tmp_path / "scenes" / "big", MINIMAL_SCENE + "#" * int(scene_limits.value("file_bytes_max")))
    _refused(tmp_path, capsys, "run", path, "(file)", f"larger than {scene_limits.LIMITS['file_bytes_max'].shown}")
    at_limit = MINIMAL_SCENE + "#" * (int(scene_limits.value("file_bytes_max")) - len(MINIMAL_SCENE))
    load_scene(write_scene(tmp_path / "ok", at_limit))


def test_a_folder_named_scene_toml_is_refused(tmp_path, capsys):
    path = tmp_path / "scenes" / "dir" / SCENE_FILE
    path.mkdir(parents=True)
    _refused(tmp_path, capsys, "run", path, "(file)", "not a regular file (a folder)")


def test_a_socket_is_refused_by_its_kind(tmp_path, monkeypatch):
    """A Unix socket named scene.toml (bound by a relative name: a tmp path may pass the 108-byte limit)."""
    import socket
    path = tmp_path / "scenes" / "sock" / SCENE_FILE
    path.parent.mkdir(parents=True)
    monkeypatch.chdir(path.parent)
    with socket.socket(socket.AF_UNIX) as server:
        server.bind(SCENE_FILE)
        with pytest.raises(SceneError) as refused:
            load_scene(path)
    assert str(refused.value) == f"{path}: (file): not a regular file (a socket)"


@pytest.mark.parametrize("mode,kind", [(stat.S_IFBLK | 0o660, "a block device"),
                                       (stat.S_IFLNK | 0o777, "not a plain file")], ids=["block", "other"])
def test_a_block_device_or_another_kind_is_refused_by_its_kind(tmp_path, monkeypatch, mode, kind):
    """A block device (not every machine lets a test reach one) and a kind that none of the tests names (a Solaris
    door or event port; here a mode that stat() never returns on Linux), as stat() would report them."""
    path = tmp_path / "scenes" / "dev" / SCENE_FILE
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda p, *a, **k: (os.stat_result((mode,) + (0,) * 9) if Path(p) == path
                                                         else real_stat(p, *a, **k)))
    with pytest.raises(SceneError) as refused:
        load_scene(path)
    assert str(refused.value) == f"{path}: (file): not a regular file ({kind})"


# --- names ------------------------------------------------------------------------------------------------

def test_the_reserved_names_cover_what_a_run_writes(tmp_path, capsys):
    """Every entry a run writes into its run folder, other than the scene folders, is reserved: a scene named
    so would collide with it."""
    from harness.report import stability

    assert main(["run", "single_flat_sphere", "--reports", str(tmp_path / "r")]) == 0, \
        capsys.readouterr().out
    run_dir = (tmp_path / "r" / "latest").resolve()
    written = {p.name for p in run_dir.iterdir()} - {"single_flat_sphere"}
    static = {p.name for p in (Path(stability.__file__).parent / "static").iterdir()}
    written |= static | {stability.FAR_PLOT, stability.RATES_PLOT, "stability.html", "sweep"}
    assert "index.html" in written and "results.json" in written
    assert written <= scene_limits.RESERVED_SCENE_NAMES, sorted(written - scene_limits.RESERVED_SCENE_NAMES)


# --- no exact hit -----------------------------------------------------------------------------------------

LOOKING_AWAY = MINIMAL_SCENE.replace("look_at = [0.0, 0.0, 0.0]", "look_at = [0.0, 0.0, 10.0]")
"""The minimal scene with the camera turned round: every primary ray misses the sphere."""


@pytest.mark.parametrize("command", ["run", "reference"])
def test_a_scene_with_no_exact_hit_is_refused(tmp_path, capsys, command):
    path = write_scene(tmp_path / "scenes" / "away", LOOKING_AWAY)
    _refused(tmp_path, capsys, command, path, "tests_misses", "no primary ray hits a sphere")
    assert sorted(p.name for p in path.parent.iterdir()) == [SCENE_FILE]


def test_a_scene_that_declares_it_tests_misses_runs(tmp_path, capsys):
    scenes = tmp_path / "scenes"
    write_scene(scenes / "away", "tests_misses = true\n" + LOOKING_AWAY)
    assert main(["reference", "--scenes", str(scenes)]) == 0, capsys.readouterr()
    assert main(["run", "--scenes", str(scenes), "--reports", str(tmp_path / "r")]) == 0, capsys.readouterr()


@pytest.mark.parametrize("candidates", [16, 0])
def test_the_exact_hit_check_finds_hits_with_and_without_candidates(tmp_path, monkeypatch, candidates):
    """The shortcut (a few rays the float32 RTG form says hit) and the full oracle pass agree: the shipped
    scenes all have hits, the scene looking away has none."""
    from harness import run

    monkeypatch.setattr(run, "CANDIDATE_RAYS", candidates)
    names = SHIPPED_SCENES if candidates else ["far_small_sphere", "single_flat_sphere"]
    for scene in load_scenes([DEFAULT_SCENES_DIR / name / SCENE_FILE for name in names]):
        run.require_exact_hit(scene)
    with pytest.raises(SceneError, match="tests_misses"):
        run.require_exact_hit(load_scene(write_scene(tmp_path / "away", LOOKING_AWAY)))


def test_a_sphere_the_strided_sample_misses_is_found_among_all_the_rays(tmp_path, monkeypatch):
    """A sphere that covers a few pixels between the sample's rays: the check goes on to every ray."""
    from harness import run
    from harness.rays import primary_rays

    monkeypatch.setattr(run, "SAMPLE_RAYS", 2)  # the first and the last pixel: both miss the small sphere
    scene = load_scene(write_scene(tmp_path / "small", MINIMAL_SCENE.replace("radius = 1.0", "radius = 0.2")))
    rays = primary_rays(scene.camera)
    _, index = run.resolve("rtg-f32")(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max)
    assert 0 < (index >= 0).sum() < 8, "the sphere should cover a few pixels, none at a corner"
    run.require_exact_hit(scene)


# --- the limits -------------------------------------------------------------------------------------------

def test_the_readme_lists_every_limit_with_its_value_and_reason():
    """The README's table is the limits table's: value and reason as the code has them (a measured figure in a
    reason drifts otherwise)."""
    section = README.split("### Scene limits", 1)[1].split("\n## ", 1)[0]
    rows = {name: (value, reason) for name, value, reason in
            re.findall(r"^\| `(\w+)` \| ([^|]+?) \| (.+) \|$", section, re.MULTILINE)}
    assert rows == {name: (limit.shown, limit.reason.replace("|", "\\|"))
                    for name, limit in scene_limits.LIMITS.items()}


def _with(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


AT_THE_LIMITS = {
    "spp_max": MINIMAL_SCENE + f"\n[render]\nspp = {2**24}\nreference_spp = {2**24}\n",
    "max_depth_max": MINIMAL_SCENE + "\n[render]\nmax_depth = 100\n",
    "lights_max": MINIMAL_SCENE + "".join(
        f'\n[[light]]\ntype = "point"\nposition = [{k * 0.01:.2f}, 3.0, 4.0]\nintensity = 0.1\n' for k in range(63)),
    "spheres_max": MINIMAL_SCENE + "".join(
        f'\n[[sphere]]\ncenter = [{k % 100 * 0.01:.2f}, {k // 100 * 0.01:.2f}, -3.0]\nradius = 0.001\nmaterial = "red"\n'
        for k in range(int(scene_limits.value("spheres_max")) - 1)),
    "pixels_max": _with(_with(MINIMAL_SCENE, "width = 16", "width = 4096"), "height = 12", "height = 4096"),
    "length_max": _with(MINIMAL_SCENE, "radius = 1.0", f"radius = {2.0**28}"),
    "length_min": _with(_with(MINIMAL_SCENE, "radius = 1.0", f"radius = {2.0**-28}"),
                        "up = [0.0, 1.0, 0.0]", f"up = [0.0, {2.0**-28}, 0.0]"),
    "float32_min": _with(MINIMAL_SCENE, "eye = [0.0, 0.0, 5.0]", f"eye = [{2.0**-126}, 0.0, 5.0]"),
}
"""One scene per limit, right at it: accepted (the corpus has each one past it, refused; spheres_max's, too large
for a file of the corpus, is :func:`test_one_sphere_past_the_limit_is_refused`)."""


@pytest.mark.parametrize("name", sorted(AT_THE_LIMITS))
def test_a_scene_at_a_limit_is_accepted(tmp_path, name):
    load_scene(write_scene(tmp_path / name, AT_THE_LIMITS[name]))


def test_one_sphere_past_the_limit_is_refused(tmp_path, capsys):
    path = write_scene(tmp_path / "scenes" / "crowd", AT_THE_LIMITS["spheres_max"] + (
        '\n[[sphere]]\ncenter = [0.5, 0.5, -4.0]\nradius = 0.001\nmaterial = "red"\n'))
    _refused(tmp_path, capsys, "run", path, "sphere", "spheres_max")


@pytest.mark.parametrize("exponent", [-28, 25])
def test_scenes_at_the_ends_of_the_length_range_render_alike(tmp_path, mitsuba_variant, exponent):
    """The minimal scene scaled by 2^exponent (every length, near_clip too, so that the radius and near_clip
    sit at length_min, the eye at 5 x 2^25 near length_max; the intensity by the square, so that the image is
    the same): the exact oracle, Mitsuba and the float32 RTG form find the same hits as at
    scale 1, and both images are finite and equal to the unscaled one. Past the limits they are not (the
    float32 RTG form loses shadows at 2^32 and every hit at 2^34)."""
    from harness.custom.render import CustomRenderer
    from harness.entrants import resolve
    from harness.oracle import exact_intersect
    from harness.rays import primary_rays
    from harness.reference.render import render_reference

    def scaled(s: float) -> str:
        text = MINIMAL_SCENE
        for old, new in (("eye = [0.0, 0.0, 5.0]", f"eye = [0.0, 0.0, {5 * s!r}]"),
                         ("radius = 1.0", f"radius = {s!r}"),
                         ("position = [2.0, 3.0, 4.0]", f"position = [{2 * s!r}, {3 * s!r}, {4 * s!r}]"),
                         ("intensity = 10.0", f"intensity = {10 * s * s!r}"),
                         ('fov_axis = "x"', f'fov_axis = "x"\nnear_clip = {s!r}')):
            text = _with(text, old, new)
        return text

    images = {}
    for label, s in (("unit", 1.0), ("scaled", 2.0**exponent)):
        scene = load_scene(write_scene(tmp_path / label, scaled(s)))
        rays = primary_rays(scene.camera)
        exact = exact_intersect(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max)
        reference, _ = render_reference(scene, mitsuba_variant)
        custom = CustomRenderer(resolve("rtg-f32")).render(scene, rays)
        assert (exact.index >= 0).sum() > 0
        np.testing.assert_array_equal(reference.hits.index, exact.index)
        np.testing.assert_array_equal(custom.hits.index, exact.index)
        images[label] = (reference.radiance.astype(np.float64).reshape(-1, 3), custom.radiance.reshape(-1, 3))
    for unit, scaled_image in zip(images["unit"], images["scaled"]):
        assert np.isfinite(scaled_image).all() and scaled_image.max() > 0
        np.testing.assert_allclose(scaled_image, unit, rtol=1e-4, atol=1e-6)
