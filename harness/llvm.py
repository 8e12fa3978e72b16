"""Find a libLLVM that Dr.Jit's LLVM backend can use, before Dr.Jit is imported.

Dr.Jit 1.5 loads whatever libLLVM it finds first. Debian 12's default libLLVM 15
loads but crashes the first kernel that uses a float minimum
(``LLVM ERROR: Cannot select ... fminimum``), and 14 is refused; libLLVM 16 or
newer works (Debian's ``libllvm19`` is the tested one). Dr.Jit reads the
``DRJIT_LIBLLVM_PATH`` environment variable at import time, so
:func:`configure` must run before the first ``import drjit`` or ``import mitsuba``.

``python -m harness.llvm --ensure`` is the set-up step of ``make``: it finds a
usable libLLVM, installs ``libllvm19`` with apt when none is there and the user
is root, and otherwise says in one line that Mitsuba will fall back to
``scalar_rgb``.
"""

from __future__ import annotations

import glob
import os
import re
import subprocess
import sys
from pathlib import Path

MIN_VERSION = 16
"""Oldest libLLVM major version that Dr.Jit 1.5 runs correctly (see module docstring)."""

APT_PACKAGE = "libllvm19"

_SEARCH_GLOBS = (
    "/usr/lib/*-linux-gnu/libLLVM-[0-9]*.so*",
    "/usr/lib/*-linux-gnu/libLLVM.so.[0-9]*",
    "/usr/lib/llvm-[0-9]*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
)
_VERSION_RE = re.compile(r"(?:libLLVM-|libLLVM\.so\.|llvm-)(\d+)")


def library_major_version(path: str | os.PathLike) -> int | None:
    """Major version of a libLLVM file, read from its name (``libLLVM-19.so``,
    ``libLLVM.so.19.1``, ``/usr/lib/llvm-19/lib/libLLVM.so``); None if unknown."""
    versions = [int(v) for v in _VERSION_RE.findall(str(path))]
    return max(versions) if versions else None


def find_libllvm(min_version: int = MIN_VERSION) -> Path | None:
    """The newest libLLVM on this system whose major version is >= ``min_version``.

    An existing ``DRJIT_LIBLLVM_PATH`` that points at a file wins, whatever its
    name: the user chose it.
    """
    chosen = os.environ.get("DRJIT_LIBLLVM_PATH")
    if chosen and Path(chosen).is_file():
        return Path(chosen)
    candidates = []
    for pattern in _SEARCH_GLOBS:
        for name in glob.glob(pattern):
            version = library_major_version(name)
            if version is not None and version >= min_version and Path(name).is_file():
                candidates.append((version, name))
    if not candidates:
        return None
    return Path(max(candidates)[1])


def configure() -> Path | None:
    """Point Dr.Jit at a usable libLLVM by setting ``DRJIT_LIBLLVM_PATH``.

    Returns the library's path, or None when there is none (then only the
    ``scalar_*`` Mitsuba variants work). Has no effect once Dr.Jit is imported,
    which is why :mod:`harness.reference.mitsuba_env` calls it first.
    """
    path = find_libllvm()
    if path is not None:
        os.environ["DRJIT_LIBLLVM_PATH"] = str(path)
    return path


def ensure(*, install: bool) -> tuple[Path | None, str]:
    """Find a usable libLLVM, installing ``libllvm19`` with apt if allowed.

    Returns the path (or None) and a one-line message for the user.
    """
    path = find_libllvm()
    if path is not None:
        return path, f"libLLVM: {path}"
    is_root = hasattr(os, "geteuid") and os.geteuid() == 0
    if install and is_root and _which("apt-get"):
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", APT_PACKAGE]):
            subprocess.run(cmd, check=False, env=env, stdout=subprocess.DEVNULL)
        path = find_libllvm()
        if path is not None:
            return path, f"libLLVM: installed {APT_PACKAGE}, using {path}"
    return None, (
        f"libLLVM: none >= {MIN_VERSION} found (install {APT_PACKAGE} as root); "
        "Mitsuba falls back to the scalar_rgb variant"
    )


def _which(program: str) -> bool:
    return any(Path(d, program).is_file() for d in os.environ.get("PATH", "").split(os.pathsep))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    _, message = ensure(install="--ensure" in args)
    print(message)
    return 0


if __name__ == "__main__":
    sys.exit(main())
