"""Find Debian's Chromium for the browser tests; install it with apt when it is
missing and the user is root (``--ensure``, run by ``make test``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

CANDIDATES = ("chromium", "chromium-browser")
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
"""Flags from the machine notes: no background networking on a closed network."""


def find_chromium() -> str | None:
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def ensure() -> str | None:
    path = find_chromium()
    if path is None and hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], env=env, check=False, stdout=subprocess.DEVNULL)
        subprocess.run(["apt-get", "install", "-y", "-qq", "chromium"], env=env, check=False,
                       stdout=subprocess.DEVNULL)
        path = find_chromium()
    return path


if __name__ == "__main__":
    found = ensure() if "--ensure" in sys.argv else find_chromium()
    print(f"chromium: {found}" if found else "chromium: not found (the browser tests will fail under CI)")
