"""Renders as multi-layer OpenEXR files, with provenance, written atomically.

Layers (all FLOAT), only those the scene's stages use (:mod:`harness.plan`):
``hit.t`` (``t_param``, inf on a miss), ``hit.index`` (sphere index, -1 on a
miss), ``hit.N.X/Y/Z`` (outward unit normal) and ``hit.P.X/Y/Z`` (hit point,
world space) always in a reference; ``R G B`` (linear radiance) with a shading
stage; ``var.R var.G var.B`` (per-sample variance of a Monte Carlo mean of
``spp`` samples) with a Monte Carlo stage. A custom render whose scene needs
no normals has no ``hit.N``/``hit.P``. Provenance is kept as string
attributes ``harness.<key>`` in the header: Mitsuba version, variant,
integrator, the layers, spp, seed, the scene's content hash and the harness
version.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import OpenEXR

from harness.errors import MissingReference, ReferenceStoreError, StaleReference
from harness.outputs import remove_stale_temps, temp_prefix
from harness.records import Hits, Render, Surface
from harness.scene import Scene

REFERENCE_NAME = "reference.exr"
PROVENANCE_KEYS = ("mitsuba_version", "variant", "integrator", "layers", "spp", "seed", "scene_hash",
                   "harness_version")
_PREFIX = "harness."
_XYZ = ("X", "Y", "Z")


def reference_path(scene: Scene) -> Path:
    return scene.path.parent / REFERENCE_NAME


def refresh_command(scene: Scene) -> str:
    return f"harness reference --update {scene.name} --scenes {scene.path.parent.parent}"


def write_render(path: str | Path, render: Render, shape: tuple[int, int],
                 provenance: dict[str, str] | None = None) -> None:
    """Write ``render`` to ``path`` via a temporary file in the same folder and
    a rename, so a reader never sees a half-written file."""
    path = Path(path)
    height, width = shape

    def plane(values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(values, dtype=np.float32).reshape(height, width))

    channels = {}
    if render.radiance is not None:
        channels.update({name: plane(render.radiance[..., k]) for k, name in enumerate("RGB")})
    if render.variance is not None:
        channels.update({f"var.{name}": plane(render.variance[..., k]) for k, name in enumerate("RGB")})
    channels["hit.t"] = plane(render.hits.t_param)
    channels["hit.index"] = plane(render.hits.index)
    if render.surface is not None:
        for k, axis in enumerate(_XYZ):
            channels[f"hit.N.{axis}"] = plane(render.surface.n_world[:, k])
            channels[f"hit.P.{axis}"] = plane(render.surface.p_world[:, k])
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update({_PREFIX + k: str(v) for k, v in (provenance or {}).items()})

    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path.parent, path.name)  # those of a killed write (harness.outputs.TEMP_MARK)
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; a reference is shared data
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_render(path: str | Path) -> tuple[Render, dict[str, str], tuple[int, int]]:
    """Read a file written by :func:`write_render`; raises
    :class:`ReferenceStoreError` naming the file and what is wrong."""
    path = Path(path)
    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            # Copy out before the file closes: the bindings clear their dicts on close.
            header = dict(f.header())
            channels = {name: np.array(c.pixels) for name, c in f.channels().items()}
    except Exception as e:
        raise ReferenceStoreError(path, f"unreadable EXR ({e})", "re-render it with `harness reference`") from None
    provenance = {k[len(_PREFIX):]: str(v) for k, v in header.items() if str(k).startswith(_PREFIX)}
    layers = provenance.get("layers", "hits rgb").split()
    needed = ["hit.t", "hit.index"] + [f"hit.{v}.{a}" for v in "NP" for a in _XYZ]
    needed += ["R", "G", "B"] if "rgb" in layers else []
    needed += ["var.R", "var.G", "var.B"] if "variance" in layers else []
    missing = [name for name in needed if name not in channels]
    if missing:
        raise ReferenceStoreError(path, f"missing layers {', '.join(missing)}", "re-render it with `harness reference`")

    def flat(name: str) -> np.ndarray:
        return channels[name].reshape(-1).astype(np.float64)

    def rgb(prefix: str) -> np.ndarray | None:
        if f"{prefix}R" not in channels:
            return None
        return np.stack([channels[f"{prefix}{c}"] for c in "RGB"], axis=-1).astype(np.float32)

    hits = Hits(flat("hit.t"), flat("hit.index").astype(np.int32))
    surface = Surface(np.stack([flat(f"hit.P.{a}") for a in _XYZ], axis=1),
                      np.stack([flat(f"hit.N.{a}") for a in _XYZ], axis=1))
    try:
        spp = int(provenance.get("spp", "1"))
    except ValueError:
        raise ReferenceStoreError(path, f"header harness.spp is not an integer ({provenance['spp']!r})",
                                  "re-render it with `harness reference`") from None
    return Render(hits, surface, rgb(""), rgb("var."), spp), provenance, channels["hit.t"].shape


def load_reference(scene: Scene) -> tuple[Render, dict[str, str]]:
    """The stored reference of ``scene``, checked against the scene: present,
    readable, complete, of the right size and rendered from this scene content."""
    path = reference_path(scene)
    fix = f"run `{refresh_command(scene)}`"
    if not path.is_file():
        raise MissingReference(path, "no stored reference", fix)
    render, provenance, shape = read_render(path)
    missing = [k for k in PROVENANCE_KEYS if k not in provenance]
    if missing:
        raise ReferenceStoreError(path, f"header lacks provenance {', '.join(missing)}", fix)
    if shape != (scene.camera.height, scene.camera.width):
        raise StaleReference(path, f"resolution {shape[1]}x{shape[0]} differs from the scene's "
                                   f"{scene.camera.width}x{scene.camera.height}", fix)
    if provenance["scene_hash"] != scene.content_hash:
        raise StaleReference(path, "stale: the scene changed since the reference was rendered", fix)
    return render, provenance
