"""Mitsuba 3 XML -> a harness scene (``harness import``, and ``harness run SCENE.xml`` on the fly).

The file is read by Mitsuba's own parser (:mod:`harness.reference.xml_source`), its plugins mapped one by
one (:mod:`harness.reference.xml_plugins`), and the result validated as any ``scene.toml`` is
(:func:`harness.scene_file.parse_scene`), each refusal moved to the XML element that caused it: one line
``FILE:LINE: <element>: reason``, a :class:`~harness.errors.SourceError`.

What a harness scene cannot say is refused, never approximated. Beyond the plugins' own rules, the
integrator must render what the harness's reference renders (:func:`render_settings`): Mitsuba's ``path``
tracer with its default unbounded depth adds diffuse interreflection, which the harness's shading (direct
light, Whitted mirrors and glass) leaves out, so a scene of diffuse spheres needs ``direct`` or
``max_depth = 2``; one with mirrors or glass needs a bounded ``max_depth`` (the harness's own), and an
emitting sphere (a flat colour) a black BSDF unless nothing but emission is seen (``max_depth = 1``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from harness.errors import SceneError, SourceError
from harness.reference import xml_plugins as plugins
from harness.reference.xml_source import Node, read_source
from harness.scene import NAME_RE, Scene
from harness.scene_file import parse_scene
from harness.scene_toml import scene_toml

SPECULAR = {"mirror", "dielectric"}
FIELDS = {"albedo": "reflectance", "reflectance": "specular_reflectance", "ior": "int_ior", "color": "radiance",
          "eye": "to_world", "look_at": "to_world", "up": "to_world", "view_width": "to_world",
          "reference_spp": "sample_count", "spp": "sample_count", "antialias": "sample_count"}
"""The Mitsuba parameter behind a harness key's last part, where the names differ."""


@dataclasses.dataclass
class Imported:
    """The harness scene's tables, where each came from (key prefix -> node), and the source's name."""

    data: dict
    where: dict[str, Node]
    source: Path
    defines: dict[str, str]


def convert(root: Node, source: Path, defines: dict[str, str]) -> Imported:
    """The tables of a ``scene.toml`` for the parsed scene ``root``."""
    plugins.check_params(root, set(), {"sensor", "integrator", "shape", "emitter", "bsdf", "texture"})
    children = root.nested()
    sensors = [c for c in children if c.tag == "sensor"]
    if not sensors:
        raise root.error("no <sensor>: Mitsuba would place a default camera from the scene's bounds; give a "
                         "perspective or orthographic sensor")
    if len(sensors) > 1:
        raise sensors[1].error("a harness scene has one camera (this is the file's second sensor)")
    integrators = [c for c in children if c.tag == "integrator"]
    sensor = sensors[0]
    camera, sampling, far_depth = plugins.camera(sensor)
    film = next(c for c in sensor.nested() if c.tag == "film")
    sampler = next((c for c in sensor.nested() if c.tag == "sampler"), sensor)
    where: dict[str, Node] = {"camera": sensor, "camera.width": film, "camera.height": film, "render": sampler}

    spheres, keys, tables, hints, flats = [], [], {}, {}, []
    for shape in (c for c in children if c.tag == "shape"):
        center, radius, bsdf, emitter = plugins.sphere(shape)
        if emitter is not None:
            table = {"type": "flat", "color": plugins.flat_colour(emitter)}
            key = ("flat", bsdf.index if bsdf else None, tuple(table["color"]))
            hint, origin = emitter.id or (bsdf.id if bsdf else ""), emitter
            if not plugins.is_black(bsdf):
                flats.append((shape, bsdf))
        else:
            table = plugins.material(bsdf)
            key, hint = ("bsdf", bsdf.index if bsdf else None), (bsdf.id if bsdf else "default")
            origin = bsdf.nested()[0] if bsdf is not None and bsdf.plugin == "twosided" else bsdf or shape
        if key not in tables:
            tables[key], hints[key] = table, hint
            where[f"(material {len(keys)})"] = origin
            keys.append(key)
        where[f"sphere[{len(spheres)}]"] = shape
        spheres.append((center, radius, key))
    if not spheres:
        raise root.error("no sphere: a harness scene tests ray-sphere intersection")
    names = _material_names(keys, tables, hints)
    for k, key in enumerate(keys):
        where[f"material.{names[key]}"] = where.pop(f"(material {k})")

    lights = []
    for emitter in (c for c in children if c.tag == "emitter"):
        where[f"light[{len(lights)}]"] = emitter
        if emitter.plugin == "constant":
            where["light"] = emitter  # the harness allows one constant environment: the second is named
        lights.append(plugins.light(emitter))

    types = {tables[key]["type"] for _, _, key in spheres}
    render = render_settings(integrators[0] if integrators else None, root, types, flats,
                             bool(lights) or "flat" in types, sampling)
    _check_far_clip(sensor, camera, spheres, far_depth)
    where["render.max_depth"] = integrators[0] if integrators else root
    description = f"Imported from {source.name} (Mitsuba 3 XML) by harness import" + (
        f" with -D {' -D '.join(f'{k}={v}' for k, v in defines.items())}" if defines else "")
    data = {"description": description, "camera": camera, "render": render,
            "sphere": [{"center": c, "radius": r, "material": names[key]} for c, r, key in spheres],
            "material": {names[key]: tables[key] for key in keys}, "light": lights}
    return Imported(data, where, source, dict(defines))


def _material_names(keys: list, tables: dict, hints: dict) -> dict:
    """A harness name per material: the BSDF's (or a flat sphere's emitter's) ``id`` where it is a valid,
    unused name, else ``<type>_<n>``."""
    names, taken = {}, set()
    for key in keys:
        hint = hints[key]
        if hint and NAME_RE.fullmatch(hint) and ".." not in hint and hint not in taken:
            names[key] = hint
            taken.add(hint)
    for key in keys:
        if key not in names:
            n = 1
            while f"{tables[key]['type']}_{n}" in taken:
                n += 1
            names[key] = f"{tables[key]['type']}_{n}"
            taken.add(names[key])
    return names


def render_settings(node: Node | None, root: Node, types: set[str], flats: list, lit: bool,
                    sampling: dict) -> dict:
    """The ``[render]`` table, once the integrator is known to render what the harness's reference renders
    (:func:`harness.plan.plan_scene`: ``direct`` for diffuse spheres, ``path`` with the scene's
    ``max_depth`` for mirrors and glass, ``path`` with depth 1 for flat colours alone)."""
    kind, depth = plugins.integrator(node)
    at = node or root
    param = "max_depth" if node is not None and "max_depth" in node.params else None
    if kind == "path" and depth == 0:
        raise at.error("max_depth 0 renders nothing", param)
    render = dict(sampling)
    if not render.get("antialias"):
        render.pop("antialias", None)
    if types & SPECULAR:
        if kind != "path":
            raise at.error("mirrors and glass need the path integrator (direct stops at the first surface)")
        if depth < 0:
            raise at.error("an unbounded max_depth (Mitsuba's default, -1) cannot be represented: the harness "
                           "follows mirrors and glass to its scene's max_depth; set max_depth", param)
        render["max_depth"] = depth
    elif "diffuse" in types and lit and not (kind == "direct" or depth == 2):
        how = "an unbounded max_depth" if depth < 0 else f"a max_depth of {depth}"
        raise at.error(f"the path integrator with {how} " + (
            "sees no light on diffuse spheres" if depth == 1 else "adds diffuse interreflection") +
            ", which the harness's shading (direct light only) does not: use <integrator type=\"direct\"/> or "
            "max_depth 2", param)
    if flats and not (kind == "path" and depth == 1):
        shape, bsdf = flats[0]
        reason = ("an emitting sphere is a flat colour only on a black BSDF (<bsdf type=\"diffuse\"> of "
                  "reflectance 0), or with max_depth 1, where nothing but emission is seen: this one "
                  + ("has Mitsuba's default, a diffuse of reflectance 0.5" if bsdf is None else "reflects light"))
        raise (bsdf or shape).error(reason)
    return render


def _check_far_clip(sensor: Node, camera: dict, spheres: list, far_depth: float) -> None:
    """A far clip plane that cuts a sphere is refused: the harness has none (its export puts Mitsuba's beyond
    the farthest sphere)."""
    eye, look_at = camera["eye"], camera["look_at"]
    forward = [b - a for a, b in zip(eye, look_at)]
    length = math.hypot(*forward)
    if length == 0:
        return  # refused by the scene's own validation, naming the camera
    for k, (center, radius, _) in enumerate(spheres):
        depth = sum((c - e) * f for c, e, f in zip(center, eye, forward)) / length + radius
        if depth > far_depth:
            raise sensor.error(f"far_clip ({far_depth:g} deep) cuts off sphere {k} (it reaches {depth:g} deep): "
                               "the harness has no far clip; raise far_clip", "far_clip")


def validate(imported: Imported, scene_path: Path) -> Scene:
    """:func:`harness.scene_file.parse_scene` of the tables, each refusal named at its XML element."""
    try:
        return parse_scene(imported.data, scene_path)
    except SceneError as e:
        if e.key == "(scene name)":
            raise
        raise _located(imported, e) from None


def _located(imported: Imported, error: SceneError) -> SourceError:
    key = error.key
    prefix = max((p for p in imported.where if key == p or key.startswith(p + ".") or key.startswith(p + "[")),
                 key=len, default=None)
    field = key.rsplit(".", 1)[-1] if "." in key else None
    node = imported.where.get(prefix) if prefix else None
    if node is None:
        return SourceError(imported.source, 1, "<scene>", f"{error.reason} (the harness's {key})")
    param = FIELDS.get(field, field) if field else None
    return node.error(f"{error.reason} (the harness's {key})", param if param in node.params else None)


def load_xml_scene(path: Path, defines: dict[str, str] | None = None) -> Scene:
    """The harness scene of a Mitsuba 3 XML file, named by the file's stem, its ``path`` the XML file (so
    that its reference is stored beside it: :func:`harness.store.reference_path`)."""
    path = Path(path)
    defines = dict(defines or {})
    imported = convert(read_source(path, defines), path, defines)
    try:
        scene = validate(imported, path.parent / path.stem / "scene.toml")
    except SceneError as e:  # the name: the file's stem stands where a scene.toml's folder name would
        raise SceneError(path, "(scene name)", e.reason.replace("the scene's folder name", "the file's name "
                                                                "(without .xml)")) from None
    return dataclasses.replace(scene, path=path)


def import_xml(path: Path, out_dir: Path, defines: dict[str, str] | None = None) -> tuple[Scene, str]:
    """The scene of a Mitsuba 3 XML file as ``out_dir``'s ``scene.toml``: the scene and the text to write
    there (nothing is written here). The text is read back and must give the same scene."""
    import tomllib

    path, defines = Path(path), dict(defines or {})
    imported = convert(read_source(path, defines), path, defines)
    target = Path(out_dir) / "scene.toml"
    scene = validate(imported, target)
    comment = f"Imported from {path} by `harness import`" + "".join(f" -D {k}={v}" for k, v in defines.items())
    text = scene_toml(imported.data, [comment, "Mitsuba 3 XML in, harness scene out: see the README's "
                                               "\"Import a Mitsuba scene\"."])
    again = parse_scene(tomllib.loads(text), target)
    if again.content_hash != scene.content_hash:  # a writer that lost a digit: a bug, not the user's input
        raise RuntimeError(f"the written scene.toml reads back as another scene ({target})")
    return scene, text
