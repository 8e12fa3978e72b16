"""A folder of scenes, ``<folder>/<name>/scene.toml`` (and, for the commands that import them, Mitsuba 3
XML files ``<folder>/<name>.xml``): which scenes it holds, and all of them loaded and checked before anything
runs or is written.

An XML scene is imported by Mitsuba's parser (:mod:`harness.reference.xml_import`), which this module may
not import (the model imports no Mitsuba): the commands that read XML pass its loader to
:func:`load_scenes`.

The scene model (numpy) is imported where scenes are loaded, not with this module: the command line's parser
reads :data:`DEFAULT_SCENES_DIR`, and ``harness --help`` stays free of numpy.
"""

from __future__ import annotations

import hashlib
import os
import stat
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from harness.errors import InputError

if TYPE_CHECKING:
    from harness.scene import Scene

SCENE_FILE = "scene.toml"
XML_SUFFIX = ".xml"
DEFAULT_SCENES_DIR = Path(__file__).resolve().parent.parent / "reference_scenes"
"""The shipped scenes, with their stored Mitsuba references."""


def is_xml(path: str | Path) -> bool:
    """Whether ``path`` names a Mitsuba XML scene file (by its suffix)."""
    return Path(path).suffix.lower() == XML_SUFFIX


def scene_name(path: Path) -> str:
    """The name of the scene in ``path``: a ``scene.toml``'s folder's name, an XML file's stem."""
    return Path(path).stem if is_xml(path) else Path(path).parent.name


def scene_file_in(folder: Path, name: str) -> Path:
    """The file of the scene ``name`` in ``folder``: ``<name>/scene.toml``, else ``<name>.xml`` where only that
    exists."""
    toml, xml = Path(folder) / name / SCENE_FILE, Path(folder) / f"{name}{XML_SUFFIX}"
    return xml if not os.path.lexists(toml) and os.path.lexists(xml) else toml


def scene_paths(scenes_dir: Path, names: list[str] | None = None, xml: bool = False) -> list[Path]:
    """``scene.toml`` of the named scenes (default: all) in ``scenes_dir``, sorted. A folder whose
    ``scene.toml`` is a dangling or looping symlink, a FIFO or a device is listed too: loading it is then an
    error that names it (:func:`harness.scene_file.read_scene_bytes`), never a scene silently left out.

    With ``xml``, the folder's ``*.xml`` files are scenes too (named by their stem; a name that both a
    folder and an XML file give is refused), and a name that ends in ``.xml`` is a file's path."""
    scenes_dir = Path(scenes_dir)
    files = [Path(n) for n in names or [] if xml and is_xml(n)]
    names = [n for n in names or [] if not (xml and is_xml(n))]
    for path in files:
        if not path.is_file():
            raise InputError(f"{path}: no such file" if not os.path.lexists(path) else f"{path}: not a regular file")
    if files and not names:
        return list(dict.fromkeys(files))
    if not scenes_dir.is_dir():
        raise InputError(f"{scenes_dir}: --scenes: no such folder")
    try:
        entries = list(scenes_dir.iterdir())
        available = {p.name: p / SCENE_FILE for p in entries if p.is_dir() and os.path.lexists(p / SCENE_FILE)}
        for p in (e for e in entries if xml and is_xml(e.name) and not e.is_dir()):
            if p.stem in available:
                raise InputError(f"{p}: --scenes: the scene name {p.stem!r} is also {available[p.stem]}: rename one")
            available[p.stem] = p
    except OSError as e:  # a folder this user may not list
        raise InputError(f"{scenes_dir}: --scenes: cannot list the folder: {e.strerror}") from None
    if not names:
        if not available:
            raise InputError(f"{scenes_dir}: --scenes: no */{SCENE_FILE}{' or *.xml' if xml else ''} in this folder")
        return [available[n] for n in sorted(available)] + files
    unknown = [n for n in names if n not in available]
    if unknown:
        raise InputError(f"{scenes_dir}: no scene named {', '.join(map(repr, unknown))} "
                         f"(available: {', '.join(sorted(available)) or 'none'})")
    return [available[n] for n in dict.fromkeys(names)] + list(dict.fromkeys(files))


def load_scenes(paths: list[Path], import_xml: Callable[[Path], Scene] | None = None) -> list[Scene]:
    """Every scene, validated (its ``[expect]`` names against the entrant registry too) before anything is
    run or written; an XML file through ``import_xml`` (:func:`harness.reference.xml_import.load_xml_scene`),
    refused where the command reads no XML. Two scenes of one name are refused: their results would
    collide."""
    from harness import entrants
    from harness.scene import REFERENCE_PEER
    from harness.scene_file import load_scene

    scenes = []
    for p in paths:
        if is_xml(p) and import_xml is None:
            raise InputError(f"{p}: this command reads harness scenes (scene.toml) only: `harness import` "
                             "makes one of a Mitsuba XML file")
        scenes.append(import_xml(p) if is_xml(p) else load_scene(p))
    seen: dict[str, Path] = {}
    for scene in scenes:
        if scene.name in seen:
            raise InputError(f"{scene.path}: a second scene named {scene.name!r} (the first is {seen[scene.name]})")
        seen[scene.name] = scene.path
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
