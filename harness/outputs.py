"""Output paths: checked before any work, and files the user named written whole, through symlinks, with
the user's umask, never over a device or a FIFO.

``harness run`` and its siblings check every place they will write (:func:`check_reports_dir`,
:func:`check_output_file`) before they render or compare anything, so that a bad ``--reports`` or
``--json`` costs no time and leaves nothing behind. A file the user named is written by
:func:`write_text`: into a temporary file beside its target, then renamed over it, so a reader never sees
half a file and a full disk leaves the old one (the temporary file is removed). A temporary file that a
killed run left behind is found and removed by the next write of the same file (:func:`remove_stale_temps`).
Errors are :class:`~harness.errors.OutputError` (exit code 2) naming the path and the option.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
import time
from pathlib import Path

from harness.errors import OutputError

RUN_OVERHEAD_BYTES = 4 << 20
"""A run folder's own files whatever its scenes: the static files (about 30 KB), the index page and
``results.json`` (about 170 KB for the shipped scenes), the stiff stage's page and plots (about 100 KB), a
copied sweep (about 1 MB). Measured on the shipped scenes and doubled, rounded up."""
SCENE_OVERHEAD_BYTES = 512 << 10
"""A scene folder's files whose size hardly depends on its pixels: the matplotlib heat maps (about 80 KB
each, at most four), the page (about 15 KB) and its record in ``results.json`` (about 10 KB). Measured on
the shipped scenes (at most about 260 KB) and doubled."""
REPORT_BYTES_PER_PIXEL = 160
"""A scene folder's files per pixel: two EXRs of at most 14 float32 layers, 112 bytes uncompressed (the
bound: ZIP compression never helps noise much), and the viewer's compressed arrays, at most 44 bytes per
pixel on the shipped scenes (``camera_inside_sphere``); the sRGB and class PNGs are a few bytes more."""
STALE_TEMP_SECONDS = 24 * 3600
"""A temporary file of :func:`write_text` whose process is gone is removed at once; one whose process id
is alive (perhaps reused by another process since) is removed when it is older than this, far longer than
any write of a report file takes."""
TEMP_MARK = ".harness-tmp-"
"""In every temporary file's name, ``.<name>.harness-tmp-<pid>-<random>``: so that cleaning up can remove
only the harness's own files, never a user's ``.<name>.something``."""
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG}
"""The errors of a write that the user can fix (free space, permissions): reported in one line, exit 2."""


def report_bytes(pixels: list[int], parts: int = 1) -> int:
    """The estimated size of a run folder of scenes with these pixel counts, judged for ``parts``
    intersectors: :data:`RUN_OVERHEAD_BYTES` plus, per scene and intersector, :data:`SCENE_OVERHEAD_BYTES`
    and :data:`REPORT_BYTES_PER_PIXEL` per pixel. An upper estimate: a run that fits it never fills the disk
    halfway through."""
    return RUN_OVERHEAD_BYTES + parts * sum(SCENE_OVERHEAD_BYTES + REPORT_BYTES_PER_PIXEL * p for p in pixels)


def kind_of(mode: int) -> str:
    """What a file is, in words, from its ``st_mode``."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISREG, "a regular file"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISLNK, "a symlink")):
        if test(mode):
            return name
    return "not a regular file"


def _existing_ancestor(path: Path, option: str) -> Path:
    """The nearest folder above ``path`` (or ``path`` itself) that exists, which must be a writable
    directory for ``path`` to be created."""
    for folder in [path, *path.parents]:
        try:
            st = os.stat(folder)
        except (FileNotFoundError, NotADirectoryError):  # not there, or under a file: look further up
            continue
        except OSError as e:
            raise OutputError(f"{path}: {option}: cannot be created: {folder}: {e.strerror}") from None
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{path}: {option}: cannot be created: {folder} is {kind_of(st.st_mode)}")
        return folder
    return Path(".")


def _check_writable(folder: Path, path: Path, option: str) -> None:
    # os.access asks the kernel with the real ids: a mode that forbids writing, and for root too a
    # read-only file system (EROFS).
    if not os.access(folder, os.W_OK | os.X_OK):
        where = "" if folder == path else f" (in {folder})"
        raise OutputError(f"{path}: {option}: not writable{where}")


def check_reports_dir(path: Path, needed_bytes: int, latest: tuple[str, ...] = ("latest",),
                      option: str = "--reports") -> None:
    """``path`` is a directory or can be created as one, is writable, has ``needed_bytes`` free
    (:func:`report_bytes`) and holds no ``latest`` that is anything but the symlink the harness keeps there.
    Writes nothing."""
    path = Path(path)
    if os.path.lexists(path):
        try:
            st = os.stat(path)
        except OSError as e:
            raise OutputError(f"{path}: {option}: {e.strerror}") from None
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{path}: {option}: not a directory (it is {kind_of(st.st_mode)})")
        folder = path
    else:
        folder = _existing_ancestor(path, option)
    _check_writable(folder, path, option)
    for name in latest:
        link = path / name
        if os.path.lexists(link) and not link.is_symlink():
            raise OutputError(f"{link}: {option}: {kind_of(os.lstat(link).st_mode)}, not the symlink the harness "
                             f"points at the newest run; move it out of {path}")
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    if free < needed_bytes:
        raise OutputError(f"{path}: {option}: {free / 2**20:.1f} MiB free, the report needs about "
                         f"{needed_bytes / 2**20:.1f} MiB (see harness.outputs.report_bytes)")


def _target(path: Path, option: str) -> tuple[Path, os.stat_result | None]:
    """Where writing ``path`` puts the bytes (through any symlinks) and its status (None: it does not
    exist yet); an error for anything but a regular file or nothing."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as e:  # ELOOP, ENOTDIR, EACCES
        raise OutputError(f"{path}: {option}: {e.strerror}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError(f"{path}: {option}: is a directory (name a file)")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{path}: {option}: is {kind_of(st.st_mode)}: refused, the harness writes only "
                         "regular files")
    return Path(os.path.realpath(path)), st


def check_output_file(path: Path, option: str) -> None:
    """``path`` is a regular file, a symlink to one, or absent with a creatable, writable folder. Writes
    nothing."""
    path = Path(path)
    target, st = _target(path, option)
    folder = target.parent if st is not None else _existing_ancestor(target.parent, option)
    _check_writable(folder, path, option)


def _umask() -> int:
    mask = os.umask(0)  # the only way to read it; set back at once
    os.umask(mask)
    return mask


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_temps(folder: Path, name: str) -> list[Path]:
    """Remove the temporary files of writing ``folder/name`` that killed runs left: those of a process
    that is gone, or older than :data:`STALE_TEMP_SECONDS`. Returns what was removed."""
    prefix = f".{name}{TEMP_MARK}"
    removed = []
    try:
        entries = [e for e in os.listdir(folder) if e.startswith(prefix)]
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        path = Path(folder) / entry
        pid_text = entry[len(prefix):].split("-", 1)[0]
        try:
            st = os.lstat(path)
        except OSError:
            continue
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):  # a file or the link of point_latest
            continue
        dead = not pid_text.isdigit() or not _pid_alive(int(pid_text))
        if dead or now - st.st_mtime > STALE_TEMP_SECONDS:
            with contextlib.suppress(OSError):
                path.unlink()
                removed.append(path)
    return removed


def temp_prefix(name: str) -> str:
    """The prefix of a temporary file for writing ``name`` (see :data:`TEMP_MARK`)."""
    return f".{name}{TEMP_MARK}{os.getpid()}-"


def write_text(path: Path, text: str, option: str) -> None:
    """Write ``text`` to the file the user named as ``option``, whole or not at all: through a symlink to
    its target (the link stays), keeping a replaced file's mode, else ``0o666`` less the umask; a directory,
    FIFO or device is refused; a full disk or a read-only folder is an :class:`OutputError` and the
    temporary file is removed."""
    path = Path(path)
    target, st = _target(path, option)
    data = text.encode()
    mode = stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask()
    tmp = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temps(target.parent, target.name)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=temp_prefix(target.name))
        with os.fdopen(fd, "wb") as f:
            _write_all(f, data)
            os.fchmod(f.fileno(), mode)  # mkstemp makes it 0600: the user's umask decides, as for `>`
        os.replace(tmp, target)
        tmp = None
    except OSError as e:
        raise OutputError(f"{path}: {option}: cannot write: {e.strerror or e}") from None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def _write_all(f, data: bytes) -> None:
    """The one write of :func:`write_text` (a seam: tests make it fail as a full disk does)."""
    f.write(data)
    f.flush()


@contextlib.contextmanager
def run_folder(run_dir: Path, keep: bool = False):
    """Writing a run folder: any exception removes the half-written folder (unless ``keep``: a part of a
    larger run, which removes it), so that a run that gives no verdict leaves no report that looks like one;
    an error of the writes that the user can fix (:data:`WRITE_ERRNOS`: a full disk, a folder made read-only
    meanwhile) becomes an :class:`OutputError` naming the file."""
    try:
        yield run_dir
    except OSError as e:
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
        if e.errno not in WRITE_ERRNOS:
            raise
        raise OutputError(f"{e.filename or run_dir}: --reports: cannot write the report: {e.strerror}") from None
    except BaseException:  # a plugin that ended, a bad reference, SIGINT or SIGTERM: no verdict, no report
        if not keep:
            shutil.rmtree(run_dir, ignore_errors=True)
        raise


# --- run folders ------------------------------------------------------------------------------------

def new_run_dir(reports_dir: Path) -> Path:
    """``reports/<UTC time>-<pid>``: two runs at once never share a folder."""
    reports_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = f"{stamp}-{os.getpid()}"
    for k in range(1000):
        path = reports_dir / (base if k == 0 else f"{base}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise RuntimeError(f"cannot create a run folder in {reports_dir}")


def point_latest(reports_dir: Path, run_dir: Path, name: str = "latest") -> Path:
    """Make ``reports/<name>`` (default ``latest``) a relative symlink to ``run_dir``, atomically. Anything
    there but a symlink (a folder or file of the user's) is refused, never replaced
    (:func:`harness.outputs.check_reports_dir` refuses it before the run)."""
    latest = reports_dir / name
    if os.path.lexists(latest) and not latest.is_symlink():
        raise OutputError(f"{latest}: --reports: not the symlink the harness points at the newest run; "
                          f"move it out of {reports_dir}")
    remove_stale_temps(reports_dir, name)
    tmp = reports_dir / f"{temp_prefix(name)}link"
    tmp.unlink(missing_ok=True)
    os.symlink(run_dir.name, tmp)
    try:
        os.replace(tmp, latest)
    finally:
        tmp.unlink(missing_ok=True)
    return latest
