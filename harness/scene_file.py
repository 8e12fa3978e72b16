"""Scene files: ``reference_scenes/<name>/scene.toml`` -> frozen :class:`~harness.scene.Scene`.

The schema is documented in the README. Validation is strict: a missing or
unknown key, a wrong type, a non-finite number or an inconsistent scene raises
:class:`~harness.errors.SceneError`, whose one-line message names the file and
the key (``sphere[1].radius``, ``material.red.albedo``, ``camera.fov``).
"""

from __future__ import annotations

import errno
import math
import os
import stat
import tomllib
from dataclasses import asdict
from pathlib import Path

from harness import gate, scene_limits
from harness.errors import SceneError
from harness.scene import (
    NAME_RE,
    REACH_METRICS,
    Camera,
    ConstantLight,
    DirectionalLight,
    Light,
    Material,
    OutOfReach,
    PointLight,
    RenderSettings,
    Scene,
    Sphere,
)
from harness.stiff.families import FAMILIES
from harness.toml_reader import TableReader, type_name

MATERIAL_KEYS = {"flat": "color", "diffuse": "albedo", "mirror": "reflectance", "dielectric": "ior"}
LIGHT_KEYS = {"point": ("position", "intensity"), "directional": ("direction", "irradiance"),
              "constant": ("radiance",)}
CAMERA_TYPES = ("perspective", "orthographic")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a ``scene.toml``; the scene's name is its folder's name."""
    path = Path(path)
    try:
        data = tomllib.loads(read_scene_bytes(path).decode("utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise SceneError(path, "(syntax)", f"invalid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise SceneError(path, "(file)", f"cannot read: {e}") from None
    except ValueError as e:  # tomllib converts integers with int(), which refuses more than 4300 digits
        raise SceneError(path, "(syntax)", f"invalid TOML: {str(e).split(':')[0]}") from None
    return parse_scene(data, path)


def read_scene_bytes(path: Path) -> bytes:
    """The bytes of ``path``: a regular file (a symlink to one is followed) of at most ``file_bytes_max``.

    A FIFO, device, socket or folder is refused before it is opened (a FIFO would block, ``/dev/zero`` never
    end), and the file is opened non-blocking and checked again after opening, in case it was replaced in
    between. A dangling or looping symlink is an error, never a scene that is silently left out."""
    limit = scene_limits.value("file_bytes_max")
    try:
        before = os.stat(path)
        if not stat.S_ISREG(before.st_mode):
            raise SceneError(path, "(file)", f"not a regular file ({_kind(before.st_mode)})")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
        with os.fdopen(fd, "rb") as f:
            after = os.fstat(f.fileno())
            if not stat.S_ISREG(after.st_mode):
                raise SceneError(path, "(file)", f"not a regular file ({_kind(after.st_mode)})")
            data = f.read(int(limit) + 1)
    except FileNotFoundError:
        if path.is_symlink():
            raise SceneError(path, "(file)", f"a dangling symlink (to {os.readlink(path)!r}, which does not "
                                             "exist)") from None
        raise SceneError(path, "(file)", "no such file") from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise SceneError(path, "(file)", "a symlink loop") from None
        raise SceneError(path, "(file)", f"cannot read: {e.strerror or e}") from None
    if len(data) > limit:
        raise SceneError(path, "(file)", f"larger than {scene_limits.LIMITS['file_bytes_max'].shown} "
                                         "(file_bytes_max): not a scene file")
    return data


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a plain file"


def _check_name(path: Path, key: str, name: str, what: str) -> None:
    if not NAME_RE.fullmatch(name) or ".." in name:
        raise SceneError(path, key, f"{what} {name!r} must be 1-64 ASCII letters, digits, '_', '.' or '-' "
                                    "(no path separators, no '..')")


def _check_scene_name(path: Path) -> None:
    name = path.parent.name
    _check_name(path, "(scene name)", name, "the scene's folder name")
    if name.lower() in scene_limits.RESERVED_SCENE_NAMES:
        raise SceneError(path, "(scene name)", f"the scene's folder name {name!r} is a file the report writes "
                                               "into a run folder (reserved: "
                                               f"{', '.join(sorted(scene_limits.RESERVED_SCENE_NAMES))})")


def parse_scene(data: dict, path: Path) -> Scene:
    _check_scene_name(path)
    top = TableReader(path, data, "")
    top.check_keys({"description", "camera", "sphere", "material"},
                   {"light", "gate", "expect", "render", "stiff", "reach", "tests_misses"})
    description = top.string("description")
    if any(ord(ch) < 32 for ch in description):
        raise top.fail("description", "must be one line of text (no control characters)")

    camera = _parse_camera(TableReader(path, data["camera"], "camera"))

    if not isinstance(data["material"], dict) or not data["material"]:
        raise top.fail("material", "must be a table of named materials ([material.NAME])")
    for name in data["material"]:
        _check_name(path, f"material.{name}", name, "a material name")
    materials = {name: _parse_material(TableReader(path, table, f"material.{name}"), name)
                 for name, table in data["material"].items()}

    spheres = tuple(_parse_sphere(TableReader(path, t, f"sphere[{i}]"), materials)
                    for i, t in enumerate(_array_of_tables(top, "sphere", required=True)))
    lights = tuple(_parse_light(TableReader(path, t, f"light[{i}]"))
                   for i, t in enumerate(_array_of_tables(top, "light")))

    gates = _parse_gate(TableReader(path, data.get("gate", {}), "gate"))
    expect = _parse_expect(TableReader(path, data.get("expect", {}), "expect"))
    render = _parse_render(TableReader(path, data.get("render", {}), "render"))
    reach_reader = TableReader(path, data.get("reach", {}), "reach")
    reach_reader.check_keys(set(), set(gate.PRECISIONS))
    reach = {p: _parse_reach(TableReader(path, reach_reader.table[p], f"reach.{p}"), p) for p in reach_reader.table}
    tests_misses = top.raw("tests_misses", False)
    if not isinstance(tests_misses, bool):
        raise top.fail("tests_misses", f"must be true or false, got {type_name(tests_misses)}")
    scene = Scene(path.parent.name, path, description, camera, spheres, materials, lights, gates, expect,
                  render, _parse_stiff(top), reach, tests_misses)
    _check_consistency(scene)
    _check_representable(scene)
    scene_limits.check_scene(scene)
    return scene


def _check_representable(scene: Scene) -> None:
    """Every number either side renders is one float32 holds, and lengths stay where the float32 quadratic
    can work (:func:`harness.scene_limits.check_numbers`)."""
    cam = scene.camera
    numbers = [("camera.eye", cam.eye, "position"), ("camera.look_at", cam.look_at, "position"),
               ("camera.up", cam.up, "direction"), ("camera.near_clip", (cam.near_clip,), "length")]
    if cam.type == "orthographic":
        numbers.append(("camera.view_width", (cam.view_width,), "length"))
    for i, sphere in enumerate(scene.spheres):
        numbers += [(f"sphere[{i}].center", sphere.center, "position"),
                    (f"sphere[{i}].radius", (sphere.radius,), "length")]
    for name, material in scene.materials.items():
        if material.type != "dielectric":
            numbers.append((f"material.{name}.{MATERIAL_KEYS[material.type]}", material.color, "radiometric"))
    for i, light in enumerate(scene.lights):
        kinds = {"position": "position", "direction": "direction"}
        numbers += [(f"light[{i}].{key}", getattr(light, key), kinds.get(key, "radiometric"))
                    for key in LIGHT_KEYS[light.type]]
    for key, values, kind in numbers:
        scene_limits.check_numbers(scene.path, key, values, kind)


def _parse_gate(r: TableReader) -> dict[str, dict[str, float]]:
    """``[gate]`` (every precision class) and ``[gate.f32]`` / ``[gate.f64]`` (one) over the defaults."""
    r.check_keys(set(), set(gate.BY_KEY) | set(gate.PRECISIONS))
    gates = {p: dict(gate.DEFAULTS[p]) for p in gate.PRECISIONS}
    overrides = {p: _thresholds(TableReader(r.path, r.table.get(p, {}), r.key(p))) for p in gate.PRECISIONS}
    shared = _thresholds(r, skip=gate.PRECISIONS)
    for p in gate.PRECISIONS:
        gates[p].update(shared)
        gates[p].update(overrides[p])
    return gates


def _thresholds(r: TableReader, skip=()) -> dict[str, float]:
    r.check_keys(set(), set(gate.BY_KEY) | set(skip))
    values = {}
    for key in r.table:
        if key in skip:
            continue
        value = r.number(key)
        if value < 0:
            raise r.fail(key, f"must be >= 0, got {value}")
        values[key] = value
    return values


def _parse_reach(r: TableReader, precision: str) -> OutOfReach:
    r.check_keys({"metrics", "peers", "margin", "reason", "evidence"})
    names = {}
    for key in ("metrics", "peers"):
        value = r.raw(key)
        if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
            raise r.fail(key, "must be a non-empty list of names")
        names[key] = tuple(value)
    for metric in names["metrics"]:
        if metric not in REACH_METRICS:
            raise r.fail("metrics", f"unknown metric {metric!r} (allowed: {', '.join(REACH_METRICS)})")
    margin = r.number("margin")
    if margin < 1:
        raise r.fail("margin", f"must be >= 1, got {margin}")
    evidence_reader = TableReader(r.path, r.raw("evidence"), r.key("evidence"))
    evidence_reader.check_keys(set(names["metrics"]))
    evidence = {}
    for metric in names["metrics"]:
        values = TableReader(r.path, evidence_reader.table[metric], evidence_reader.key(metric))
        evidence[metric] = {name: values.number(name) for name in values.table}
    return OutOfReach(precision, names["metrics"], names["peers"], margin, r.string("reason"), evidence)


def _parse_expect(r: TableReader) -> dict[str, str]:
    expect = {}
    for name in r.table:
        verdict = r.string(name)
        if verdict not in ("pass", "fail"):
            raise r.fail(name, f"must be 'pass' or 'fail', got {verdict!r}")
        expect[name] = verdict
    return expect


NO_EXPECT_REASON = "the scene file's [expect] table says so (no comment there gives the reason)"


def expect_reason(path: Path, name: str) -> str:
    """Why the scene file at ``path`` expects entrant ``name`` to fail, in its author's words: the comment
    after ``name = "fail"`` in ``[expect]``, else the comment lines right above ``[expect]``, else
    :data:`NO_EXPECT_REASON`. TOML keeps no comments, so the text is read again; the scene page shows it
    beside the verdict that it makes expected."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return NO_EXPECT_REASON
    heading = next((k for k, line in enumerate(lines) if line.strip() == "[expect]"), None)
    if heading is None:
        return NO_EXPECT_REASON
    for line in lines[heading + 1:]:
        key, _, rest = line.partition("=")
        if line.lstrip().startswith("["):
            break
        if key.strip().strip('"') == name and "#" in rest:
            return rest.split("#", 1)[1].strip()
    above = []
    for line in reversed(lines[:heading]):
        if not line.lstrip().startswith("#"):
            break
        above.insert(0, line.lstrip()[1:].strip())
    return " ".join(above) or NO_EXPECT_REASON


def _array_of_tables(top: TableReader, name: str, required: bool = False) -> list:
    value = top.raw(name, [])
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise top.fail(name, f"must be an array of tables ([[{name}]])")
    if required and not value:
        raise top.fail(name, "needs at least one entry")
    return value


def _parse_camera(r: TableReader) -> Camera:
    kind = r.string("type", "perspective")
    if kind not in CAMERA_TYPES:
        raise r.fail("type", f"unknown camera type {kind!r} (allowed: {', '.join(CAMERA_TYPES)})")
    common = {"eye", "look_at", "up", "width", "height"}
    if kind == "perspective":
        r.check_keys(common | {"fov"}, {"fov_axis", "near_clip", "type"})
        fov, view_width = r.number("fov"), 0.0
        if not 0 < fov < 180:
            raise r.fail("fov", f"must be in (0, 180) degrees, got {fov}")
    else:
        r.check_keys(common | {"view_width"}, {"near_clip", "type"})
        fov, view_width = 0.0, r.number("view_width")
        if view_width <= 0:
            raise r.fail("view_width", f"must be > 0, got {view_width}")
    eye, look_at, up = r.vec3("eye"), r.vec3("look_at"), r.vec3("up")
    fov_axis = r.string("fov_axis", "x")
    if fov_axis not in ("x", "y"):
        raise r.fail("fov_axis", f"must be 'x' or 'y', got {fov_axis!r}")
    width, height = r.integer("width"), r.integer("height")
    for name, value in (("width", width), ("height", height)):
        if value <= 0:
            raise r.fail(name, f"must be > 0, got {value}")
    if width * height > scene_limits.value("pixels_max"):
        raise r.fail("width", f"{width} x {height} pixels exceeds the limit of "
                              f"{scene_limits.LIMITS['pixels_max'].shown} (pixels_max)")
    near_clip = r.number("near_clip", 1.0)
    if near_clip <= 0:
        raise r.fail("near_clip", f"must be > 0, got {near_clip}")
    forward = [b - a for a, b in zip(eye, look_at)]
    if math.hypot(*forward) == 0:
        raise r.fail("look_at", "must differ from eye")
    cross = (up[1] * forward[2] - up[2] * forward[1],
             up[2] * forward[0] - up[0] * forward[2],
             up[0] * forward[1] - up[1] * forward[0])
    if math.hypot(*cross) <= 1e-9 * math.hypot(*up) * math.hypot(*forward):
        raise r.fail("up", "must not be parallel to the view direction (look_at - eye)")
    return Camera(eye, look_at, up, fov, fov_axis, width, height, near_clip, kind, view_width)


def _parse_material(r: TableReader, name: str) -> Material:
    kind = r.raw("type")
    if kind not in MATERIAL_KEYS:
        raise r.fail("type", f"unknown material type {kind!r} (allowed: {', '.join(MATERIAL_KEYS)})")
    key = MATERIAL_KEYS[kind]
    if "two_sided" in r.table and kind != "diffuse":
        # Only Mitsuba's diffuse has a sidedness to choose (plain or in twosided); flat is its one-sided
        # area emitter, mirror and glass are shaded on whichever side is hit.
        raise r.fail("two_sided", f"only a diffuse material can be one-sided, not a {kind} one")
    if kind == "dielectric":
        r.check_keys({"type", "ior"})
        ior = r.number("ior")
        if not 1 <= ior <= 4:
            raise r.fail("ior", f"must be in [1, 4], got {ior}")
        return Material(name, kind, (1.0, 1.0, 1.0), ior)
    if kind == "mirror":
        r.check_keys({"type"}, {key})
        colour = r.rgb(key) if key in r.table else (1.0, 1.0, 1.0)
    else:
        r.check_keys({"type", key}, {"two_sided"} if kind == "diffuse" else set())
        colour = r.rgb(key)
    if kind in ("diffuse", "mirror") and max(colour) > 1:
        raise r.fail(key, f"must be <= 1, got {list(colour)}")
    two_sided = r.raw("two_sided", True)
    if not isinstance(two_sided, bool):
        raise r.fail("two_sided", f"must be true or false, got {type_name(two_sided)}")
    return Material(name, kind, colour, two_sided=two_sided)


def _parse_sphere(r: TableReader, materials: dict[str, Material]) -> Sphere:
    r.check_keys({"center", "radius", "material"})
    center, radius, material = r.vec3("center"), r.number("radius"), r.string("material")
    if radius <= 0:
        raise r.fail("radius", f"must be > 0, got {radius}")
    if material not in materials:
        raise r.fail("material", f"unknown material {material!r} (defined: {', '.join(sorted(materials))})")
    return Sphere(center, radius, material)


def _parse_light(r: TableReader) -> Light:
    kind = r.raw("type")
    if kind not in LIGHT_KEYS:
        raise r.fail("type", f"unknown light type {kind!r} (allowed: {', '.join(LIGHT_KEYS)})")
    r.check_keys({"type", *LIGHT_KEYS[kind]})
    if kind == "point":
        return PointLight(r.vec3("position"), r.rgb("intensity"))
    if kind == "constant":
        return ConstantLight(r.rgb("radiance"))
    direction = r.vec3("direction")
    length = math.hypot(*direction)
    if length == 0:
        raise r.fail("direction", "must not be zero")
    return DirectionalLight(tuple(v / length for v in direction), r.rgb("irradiance"))


def _parse_render(r: TableReader) -> RenderSettings:
    r.check_keys(set(), {"max_depth", "spp", "reference_spp", "antialias"})
    defaults = RenderSettings()
    values = {}
    if "antialias" in r.table:
        if not isinstance(r.table["antialias"], bool):
            raise r.fail("antialias", f"must be true or false, got {type_name(r.table['antialias'])}")
        values["antialias"] = r.table["antialias"]
    for key, limit in (("max_depth", "max_depth_max"), ("spp", "spp_max"), ("reference_spp", "spp_max")):
        if key in r.table:
            value = r.integer(key)
            if value < 1:
                raise r.fail(key, f"must be >= 1, got {value}")
            if value > scene_limits.value(limit):
                raise r.fail(key, f"{value} exceeds the limit of {scene_limits.LIMITS[limit].shown} ({limit})")
            values[key] = value
    return RenderSettings(**{**asdict(defaults), **values})


def _parse_stiff(top: TableReader) -> tuple[str, ...]:
    value = top.raw("stiff", [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise top.fail("stiff", "must be a list of stiff family names")
    for name in value:
        if name not in FAMILIES:
            raise top.fail("stiff", f"unknown family {name!r} (families: {', '.join(FAMILIES)})")
    return tuple(value)


def _check_consistency(scene: Scene) -> None:
    """Refuse scenes that the two sides would render differently by design."""
    used = [scene.material_of(i) for i in range(len(scene.spheres))]
    flat = next((m for m in used if m.type == "flat"), None)
    if flat is not None and scene.has_diffuse:
        raise SceneError(
            scene.path, f"material.{flat.name}",
            "a flat material cannot share a scene with diffuse ones: Mitsuba models flat colour "
            "as an area emitter, which would light the diffuse spheres")
    specular = next((m for m in used if m.type in ("mirror", "dielectric")), None)
    if specular is not None and scene.has_diffuse:
        raise SceneError(
            scene.path, f"material.{specular.name}",
            "a mirror or dielectric cannot share a scene with diffuse spheres: Mitsuba's path "
            "tracer would add diffuse interreflection, which the custom Whitted shader leaves out")
    if len(scene.lights_of("constant")) > 1:
        raise SceneError(scene.path, "light", "at most one constant environment")
