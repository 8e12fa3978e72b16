"""A folder of scenes, ``<folder>/<name>/scene.toml``: which scenes it holds, and all of them loaded and
checked before anything runs or is written.

The scene model (numpy) is imported where scenes are loaded, not with this module: the command line's parser
reads :data:`DEFAULT_SCENES_DIR`, and ``harness --help`` stays free of numpy.
"""

from __future__ import annotations

import hashlib
import os
import stat
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

from harness.errors import InputError

if TYPE_CHECKING:
    from harness.scene import Scene

SCENE_FILE = "scene.toml"
DEFAULT_SCENES_DIR = Path(__file__).resolve().parent.parent / "reference_scenes"
"""The shipped scenes, with their stored Mitsuba references."""


def scene_paths(scenes_dir: Path, names: list[str] | None = None) -> list[Path]:
    """``scene.toml`` of the named scenes (default: all) in ``scenes_dir``, sorted. A folder whose
    ``scene.toml`` is a dangling or looping symlink, a FIFO or a device is listed too: loading it is then an
    error that names it (:func:`harness.scene_file.read_scene_bytes`), never a scene silently left out."""
    scenes_dir = Path(scenes_dir)
    if not scenes_dir.is_dir():
        raise InputError(f"{scenes_dir}: --scenes: no such folder")
    try:
        available = sorted(p.name for p in scenes_dir.iterdir() if p.is_dir() and os.path.lexists(p / SCENE_FILE))
    except OSError as e:  # a folder this user may not list
        raise InputError(f"{scenes_dir}: --scenes: cannot list the folder: {e.strerror}") from None
    if not names:
        if not available:
            raise InputError(f"{scenes_dir}: --scenes: no */{SCENE_FILE} in this folder")
        return [scenes_dir / n / SCENE_FILE for n in available]
    unknown = [n for n in names if n not in available]
    if unknown:
        raise InputError(f"{scenes_dir}: no scene named {', '.join(map(repr, unknown))} "
                         f"(available: {', '.join(available) or 'none'})")
    return [scenes_dir / n / SCENE_FILE for n in dict.fromkeys(names)]


def load_scenes(paths: list[Path]) -> list[Scene]:
    """Every scene, validated (its ``[expect]`` names against the entrant registry too) before anything is
    run or written."""
    from harness import entrants
    from harness.scene import REFERENCE_PEER
    from harness.scene_file import load_scene

    scenes = [load_scene(p) for p in paths]
    for scene in scenes:
        entrants.check_expectations(scene.path, scene.expect)
        for precision, reach in scene.reach.items():
            entrants.check_names(scene.path, f"reach.{precision}.peers", reach.peers, also=(REFERENCE_PEER,))
    return scenes


def share_of(name: str, n: int) -> int:
    """The share (1..N) of ``harness run --shard K/N`` that the scene named ``name`` belongs to:
    ``crc32(name) % N + 1``, so adding a scene moves no other scene between shards."""
    return zlib.crc32(name.encode()) % n + 1


def scene_file_hash(path: Path) -> str:
    """SHA-256 of a scene file's bytes (any edit counts: the gate's thresholds too, which change a verdict);
    ``""`` where it is not a regular file (gone, or a FIFO that reading would block on)."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return ""
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""
