"""Output paths (issue 13, point 4): every place a command writes is checked before any work, with a
one-line error and exit code 2, and nothing written; files the user names are written whole, through
symlinks, with the user's umask, never over a directory, FIFO or device; a full disk leaves no half file;
temporary files a killed run left are removed by the next one. And ``harness stiff``'s options that used to
crash (``--seed -1``) or fail on a NaN (``--rays 1``)."""

from __future__ import annotations

import errno
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from harness import outputs
from harness.cli import main

ROOT = Path(__file__).resolve().parent.parent
SCENE = "single_flat_sphere"
"""A small shipped scene with a stored reference: the run that gets past the checks is quick."""


def one_line_error(capsys, *parts: str) -> str:
    """The command's stderr: one ``error:`` line, no traceback, naming every one of ``parts``."""
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error: ")]
    # Progress lines (stderr too) may come before an error found while writing; the error is the last line.
    assert len(errors) == 1 and err.endswith(errors[0] + "\n") and "Traceback" not in err, err
    for part in parts:
        assert part in err, err
    return err


def tree(folder: Path) -> list[str]:
    """Every path under ``folder``, hidden ones too: "nothing written" compares two of these."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def run(tmp_path, *extra: str) -> int:
    return main(["run", SCENE, "--no-stiff", *extra])


# --- --reports ---------------------------------------------------------------------------------------

def test_reports_that_is_a_file(tmp_path, capsys):
    reports = tmp_path / "reports"
    reports.write_text("mine")
    assert run(tmp_path, "--reports", str(reports)) == 2
    one_line_error(capsys, str(reports), "--reports", "not a directory")
    assert reports.read_text() == "mine" and tree(tmp_path) == ["reports"]


def test_reports_under_a_file(tmp_path, capsys):
    (tmp_path / "file").write_text("mine")
    reports = tmp_path / "file" / "reports"
    assert run(tmp_path, "--reports", str(reports)) == 2
    one_line_error(capsys, str(reports), "--reports", "cannot be created", "is a regular file")
    assert tree(tmp_path) == ["file"]


@pytest.fixture(scope="module")
def readable_checkout():
    """The harness and the scene, copied where user 65534 can read them: a checkout may sit in a folder only
    root can enter (CI's `mktemp -d` clone is mode 0700)."""
    copy = Path(tempfile.mkdtemp(prefix="harness-copy-"))
    copy.chmod(0o755)
    shutil.copytree(ROOT / "harness", copy / "harness", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "reference_scenes" / SCENE, copy / "scenes" / SCENE)
    for path in [copy, *copy.rglob("*")]:
        path.chmod(0o755 if path.is_dir() else 0o644)
    yield copy
    shutil.rmtree(copy)


def _run_as_nobody(args: list[str], cwd: Path, home: Path, checkout: Path,
                   scenes: Path | None = None) -> subprocess.CompletedProcess:
    """``harness`` (the copy in ``checkout``) as user 65534 (nobody): root writes into any folder whatever
    its mode, so a read-only folder is only read-only to someone else."""
    # What `harness run` imports, imported first: the interpreter's own files are under /root (mode 0700).
    code = ("import os, sys; from harness.cli import build_parser, main; build_parser(); import harness.suite, "
            "harness.baseline, harness.project, harness.report.junit; os.setgid(65534); os.setuid(65534); "
            "sys.exit(main(sys.argv[1:]))")
    env = {**os.environ, "PYTHONPATH": str(checkout), "PYTHONDONTWRITEBYTECODE": "1", "HOME": str(home)}
    scenes_option = ["--scenes", str(scenes or checkout / "scenes")]
    return subprocess.run([sys.executable, "-c", code, *args, *scenes_option], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300, check=False)


@pytest.mark.skipif(os.geteuid() != 0, reason="runs as user 65534, which takes root")
def test_a_scene_folder_this_user_cannot_list(tmp_path, readable_checkout):
    base = Path(tempfile.mkdtemp(prefix="harness-noread-"))
    try:
        base.chmod(0o755)
        private = base / "scenes"
        shutil.copytree(readable_checkout / "scenes", private)
        private.chmod(0o700)
        result = _run_as_nobody(["run", "--no-stiff", "--reports", str(base / "r")], base, tmp_path,
                                readable_checkout, scenes=private)
        assert result.returncode == 2, result.stderr
        assert result.stderr == f"error: {private}: --scenes: cannot list the folder: Permission denied\n"
        assert not (base / "r").exists()
    finally:
        shutil.rmtree(base)


@pytest.mark.parametrize("inside", [False, True], ids=["reports", "reports/new"])
def test_reports_read_only(tmp_path, capsys, inside, readable_checkout):
    # A folder of its own under /tmp that user 65534 can enter (pytest's tmp_path is root's, mode 0700).
    base = Path(tempfile.mkdtemp(prefix="harness-ro-"))
    try:
        base.chmod(0o755)
        read_only = base / "ro"
        read_only.mkdir()
        read_only.chmod(0o555)
        reports = read_only / "new" if inside else read_only
        args = ["run", SCENE, "--no-stiff", "--reports", str(reports)]
        if os.geteuid() == 0:
            result = _run_as_nobody(args, base, tmp_path, readable_checkout)
            code, err = result.returncode, result.stderr
        else:
            code, err = main(args), capsys.readouterr().err
        assert code == 2, err
        assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
        assert str(reports) in err and "--reports" in err and "not writable" in err, err
        assert tree(base) == ["ro"]
    finally:
        read_only.chmod(0o755)
        shutil.rmtree(base)


def test_reports_without_the_space_for_the_report(tmp_path, capsys, monkeypatch):
    free = types.SimpleNamespace(f_bavail=16, f_frsize=4096)  # 64 KiB: less than any report
    monkeypatch.setattr(os, "statvfs", lambda path: free)
    reports = tmp_path / "reports"
    assert run(tmp_path, "--reports", str(reports)) == 2
    one_line_error(capsys, str(reports), "--reports", "0.1 MiB free", "the report needs about")
    assert tree(tmp_path) == []


def test_report_estimate_covers_a_real_report(tmp_path, capsys):
    """The estimate is an upper bound of what a run writes (measured here, on a shipped scene)."""
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

    assert run(tmp_path, "--reports", str(tmp_path / "r")) == 0
    written = sum(p.stat().st_size for p in (tmp_path / "r").rglob("*") if p.is_file())
    scene = load_scene(DEFAULT_SCENES_DIR / SCENE / SCENE_FILE)
    estimate = outputs.report_bytes([scene.camera.width * scene.camera.height])
    assert written <= estimate


def test_latest_that_is_a_directory(tmp_path, capsys):
    reports = tmp_path / "reports"
    (reports / "latest").mkdir(parents=True)
    (reports / "latest" / "mine.txt").write_text("mine")
    assert run(tmp_path, "--reports", str(reports)) == 2
    one_line_error(capsys, str(reports / "latest"), "--reports", "a directory", "not the symlink")
    assert tree(tmp_path) == ["reports", "reports/latest", "reports/latest/mine.txt"]


def test_a_write_that_fills_the_disk_removes_the_run_folder(tmp_path, capsys, monkeypatch):
    from harness import results

    def full(run_dir, summary):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(Path(run_dir) / "results.json"))

    monkeypatch.setattr(results, "write_results", full)
    reports = tmp_path / "reports"
    assert run(tmp_path, "--reports", str(reports)) == 2
    one_line_error(capsys, "results.json", "--reports", "No space left on device")
    assert tree(reports) == []  # the half-written run folder is gone, and no `latest` points at it


# --- --json, --junit, -o ------------------------------------------------------------------------------

@pytest.mark.parametrize("option", ["--json", "--junit"])
def test_result_file_that_is_a_directory(tmp_path, capsys, option):
    (tmp_path / "out").mkdir()
    assert run(tmp_path, "--reports", str(tmp_path / "reports"), option, str(tmp_path / "out")) == 2
    one_line_error(capsys, str(tmp_path / "out"), option, "is a directory")
    assert tree(tmp_path) == ["out"]  # checked before the run: no report either


def test_result_file_that_is_a_fifo(tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert run(tmp_path, "--reports", str(tmp_path / "reports"), "--json", str(fifo)) == 2
    one_line_error(capsys, str(fifo), "--json", "a FIFO", "refused")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and tree(tmp_path) == ["pipe"]


def test_result_file_that_is_a_device(tmp_path, capsys):
    # A device node of the test's own (the numbers of /dev/full), never a system one: a regression here
    # would replace it with a regular file, as the harness once did.
    device = tmp_path / "full"
    try:
        os.mknod(device, 0o666 | stat.S_IFCHR, os.makedev(1, 7))
    except PermissionError:
        pytest.skip("creating a device node needs CAP_MKNOD")
    assert main(["export", SCENE, "-o", str(device)]) == 2
    one_line_error(capsys, str(device), "-o", "a character device", "refused")
    assert stat.S_ISCHR(os.lstat(device).st_mode) and tree(tmp_path) == ["full"]


def test_export_to_a_directory(tmp_path, capsys):
    assert main(["export", SCENE, "-o", str(tmp_path)]) == 2
    one_line_error(capsys, str(tmp_path), "-o", "is a directory")
    assert tree(tmp_path) == []


def test_baseline_to_a_directory(tmp_path, capsys):
    reports = tmp_path / "reports"
    assert run(tmp_path, "--reports", str(reports)) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    out.mkdir()
    assert main(["baseline", "save", str(reports / "latest"), "-o", str(out)]) == 2
    one_line_error(capsys, str(out), "-o", "is a directory")
    assert tree(out) == []


def test_bench_json_that_is_a_directory_is_refused_before_measuring(tmp_path, capsys):
    assert main(["bench", "--quick", "--out", str(tmp_path / "b"), "--json", str(tmp_path)]) == 2
    one_line_error(capsys, str(tmp_path), "--json", "is a directory")
    assert not (tmp_path / "b").exists()


def test_written_through_a_symlink(tmp_path, capsys):
    target = tmp_path / "real" / "scene.xml"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "link.xml"
    link.symlink_to(target)
    assert main(["export", SCENE, "-o", str(link)]) == 0
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert target.read_text().startswith("<scene") and tree(tmp_path) == ["link.xml", "real", "real/scene.xml"]


def test_a_dangling_symlink_creates_its_target(tmp_path, capsys):
    link = tmp_path / "link.xml"
    link.symlink_to(tmp_path / "new.xml")
    assert main(["export", SCENE, "-o", str(link)]) == 0
    assert link.is_symlink() and (tmp_path / "new.xml").read_text().startswith("<scene")


def test_a_symlink_loop_is_refused(tmp_path, capsys):
    loop = tmp_path / "loop.xml"
    loop.symlink_to(loop)
    assert main(["export", SCENE, "-o", str(loop)]) == 2
    one_line_error(capsys, str(loop), "-o", "symbolic links")
    assert loop.is_symlink() and tree(tmp_path) == ["loop.xml"]


def test_mode_follows_the_umask(tmp_path, capsys):
    previous = os.umask(0o027)
    try:
        assert main(["export", SCENE, "-o", str(tmp_path / "new.xml")]) == 0
    finally:
        os.umask(previous)
    assert stat.S_IMODE(os.stat(tmp_path / "new.xml").st_mode) == 0o640  # 0o666 less the umask, as `>` does


def test_a_replaced_file_keeps_its_mode(tmp_path, capsys):
    path = tmp_path / "kept.xml"
    path.write_text("old")
    path.chmod(0o604)
    assert main(["export", SCENE, "-o", str(path)]) == 0
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o604 and path.read_text().startswith("<scene")


def test_a_full_disk_leaves_the_old_file_and_no_temporary_one(tmp_path, capsys, monkeypatch):
    path = tmp_path / "scene.xml"
    path.write_text("old")

    def full(f, data):
        f.write(data[: len(data) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(outputs, "_write_all", full)
    assert main(["export", SCENE, "-o", str(path)]) == 2
    one_line_error(capsys, str(path), "-o", "cannot write", "No space left on device")
    assert path.read_text() == "old" and tree(tmp_path) == ["scene.xml"]


def _dead_pid() -> int:
    """A process id that no process has now."""
    for pid in range(4_000_000, 4_100_000):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            continue
    pytest.skip("no free process id found")


def test_temporary_files_of_a_killed_run_are_removed(tmp_path, capsys):
    path = tmp_path / "scene.xml"
    dead = tmp_path / f".scene.xml{outputs.TEMP_MARK}{_dead_pid()}-abc123"
    alive = tmp_path / f".scene.xml{outputs.TEMP_MARK}{os.getpid()}-def456"  # a write in progress: kept
    mine = tmp_path / ".scene.xml.backup"  # the user's own: the prefix of mkstemp alone would match it
    for p in (dead, alive, mine):
        p.write_text("partial")
    assert main(["export", SCENE, "-o", str(path)]) == 0
    assert not dead.exists() and alive.exists() and mine.read_text() == "partial"
    assert path.read_text().startswith("<scene")


def test_temporary_references_of_a_killed_write_are_removed(tmp_path, rng):
    """``harness reference`` writes an EXR the same way: the next write of that reference removes them."""
    from harness.store import write_render
    from tests.test_store import _render

    dead = tmp_path / f".reference.exr{outputs.TEMP_MARK}{_dead_pid()}-abc123.tmp"
    dead.write_bytes(b"half an EXR")
    write_render(tmp_path / "reference.exr", _render(rng), (12, 16))
    assert tree(tmp_path) == ["reference.exr"]


def test_a_stale_latest_link_is_removed(tmp_path, capsys):
    reports = tmp_path / "reports"
    reports.mkdir()
    stale = reports / f".latest{outputs.TEMP_MARK}{_dead_pid()}-link"
    stale.symlink_to("nowhere")
    assert run(tmp_path, "--reports", str(reports)) == 0
    assert not os.path.lexists(stale) and (reports / "latest").is_symlink()
    assert sorted(p.name for p in reports.iterdir() if p.name.startswith(".")) == []


def test_results_and_junit_written_through_the_run(tmp_path, capsys):
    """The run writes its named files with the checks above: through a symlink, the link kept."""
    target = tmp_path / "r.json"
    target.write_text("{}")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert run(tmp_path, "--reports", str(tmp_path / "reports"), "--json", str(link),
               "--junit", str(tmp_path / "j.xml")) == 0
    assert link.is_symlink() and '"run_id"' in target.read_text()
    assert list(ET.parse(tmp_path / "j.xml").getroot().iter("testcase")), "the JUnit file beside it has cases"


# --- harness stiff -------------------------------------------------------------------------------------

def test_stiff_negative_seed(tmp_path, capsys):
    assert main(["stiff", "--seed", "-1", "--family", "far", "--intersector", "rtg-f32",
                 "--reports", str(tmp_path / "r")]) == 2
    one_line_error(capsys, "--seed", "must be >= 0", "-1")
    assert tree(tmp_path) == []


def test_bench_negative_seed(tmp_path, capsys):
    assert main(["bench", "--quick", "--seed", "-1", "--out", str(tmp_path / "b")]) == 2
    one_line_error(capsys, "--seed", "must be >= 0", "-1")
    assert tree(tmp_path) == []


def test_stiff_one_ray_gives_a_verdict(tmp_path, capsys):
    """One ray per family leaves some cells with no finite t error outside the band (a NaN p99): judged by
    their wrong share, not failed on the NaN."""
    assert main(["stiff", "--rays", "1", "--family", "spawn_outward", "--intersector", "rtg-f32",
                 "--reports", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "stiff: PASS" in out and "nan" not in out
