"""Mitsuba plugins -> the parts of a harness scene: one function per kind of plugin, each reading exactly the
parameters it understands, with Mitsuba's defaults (cited from its plugin sources, checked against an
instantiated plugin in ``tests/test_xml_import.py``), and refusing everything else with a
:class:`~harness.errors.SourceError` naming the file, line and element: a parameter it does not read, a
texture where a colour is expected, a non-uniform scale, an unsupported plugin. Nothing is approximated:
where Mitsuba would render something the harness scene cannot say, the import stops.

The values come from :mod:`harness.reference.xml_source` (Mitsuba's parser, double precision) and go out as
the tables of a ``scene.toml`` (:mod:`harness.scene_file`'s schema).
"""

from __future__ import annotations

import numpy as np

from harness.reference.xml_source import Node, Spectrum, authored_lookat

SIMILARITY_TOL = 1e-10
"""How far (relative) a sphere's or camera's ``to_world`` may be from a similarity (orthogonal columns of
one length; for a camera, of length 1) and still be read as one. Mitsuba's parser composes ``rotate``,
``scale``, ``translate`` and ``lookat`` in double precision, where an exact similarity keeps its columns
orthogonal and equal to about 1e-15; float32, in which both sides render, resolves 6e-8, so what this
admits moves a sphere by under 1e-10 of its size, and a deliberate non-uniform scale or shear is far above
it."""

DEFAULTS = {
    "sphere.center": (0.0, 0.0, 0.0), "sphere.radius": 1.0,                       # src/shapes/sphere.cpp
    "diffuse.reflectance": 0.5,                                                    # src/bsdfs/diffuse.cpp
    "conductor.material": "none", "conductor.specular_reflectance": 1.0,           # src/bsdfs/conductor.cpp
    "dielectric.int_ior": "bk7", "dielectric.ext_ior": "air",                      # src/bsdfs/dielectric.cpp
    "point.intensity": 1.0, "directional.irradiance": 1.0,                         # src/emitters/*.cpp
    "constant.radiance": 1.0, "area.radiance": 1.0,
    "sensor.near_clip": 1e-2, "sensor.far_clip": 1e4, "perspective.fov_axis": "x",  # src/render/sensor.cpp
    "hdrfilm.width": 768, "hdrfilm.height": 576,                                   # src/films/hdrfilm.cpp
    "sampler.sample_count": 4, "sampler.jitter": True,                             # src/samplers/*.cpp
    "box.radius": 0.5,                                                             # src/rfilters/box.cpp
    "path.max_depth": -1, "direct.max_depth": 2,                                   # src/integrators/
}
"""Mitsuba 3's defaults for the parameters the import reads (the source file that sets each)."""

IGNORED = {
    "sampling_weight": "an emitter's share of the light samples: changes noise, not the expected image",
    "seed": "a sampler's seed: the reference is rendered with the harness's own",
    "rr_depth": "where Russian roulette starts: unbiased, so it changes noise only (the harness's reference "
                "turns it off)",
    "emitter_samples": "samples per emitter of the direct integrator: noise only",
    "bsdf_samples": "BSDF samples of the direct integrator: noise only",
    "shading_samples": "samples of the direct integrator: noise only",
    "component_format": "how the film stores its pixels, not what they are",
    "compensate": "the film's compensated summation: rounding only",
    "shutter_open": "the shutter: nothing in a harness scene moves", "shutter_close": "the shutter",
    "focus_distance": "a pinhole camera has no focus",
}
"""Parameters that do not change what a harness scene renders, each with the reason it may be left out."""


def check_params(node: Node, known: set[str], objects: set[str] = frozenset()) -> None:
    """Refuse any parameter of ``node`` beyond ``known`` (and :data:`IGNORED`) and any nested object whose
    tag is not in ``objects``."""
    for name in node.params:
        if name not in known and name not in IGNORED:
            supported = ", ".join(sorted(known)) or "none"
            raise node.error(f"unsupported parameter (the import reads: {supported})", name)
    for name, child in node.objects.items():
        if name in known:
            continue  # a named object where a value was expected: the caller refuses it with its reason
        if child.tag not in objects:
            raise child.error(f"a <{child.tag}> here has no harness counterpart")


def number(node: Node, name: str, default: float | None = None) -> float:
    if name in node.objects:
        raise node.objects[name].error(f"{name}: must be a number, not a plugin")
    if name not in node.params:
        if default is None:
            raise node.error(f"{name}: missing (Mitsuba has no default the harness can use)")
        return float(default)
    kind, value = node.params[name]
    if kind not in ("Float", "Integer"):
        raise node.error(f"must be a number, got a {kind.lower()}", name)
    return float(value)


def _typed(node: Node, name: str, default, kind: str, what: str, convert):
    """Parameter ``name`` of ``node`` as ``convert`` makes it, if Mitsuba parsed it as ``kind``; ``default``
    where it is absent; a refusal naming the element otherwise."""
    if name not in node.params:
        return default
    found, value = node.params[name]
    if found != kind:
        raise node.error(f"must be {what}, got a {found.lower()}", name)
    return convert(value)


def integer(node: Node, name: str, default: int) -> int:
    return _typed(node, name, default, "Integer", "an integer", int)


def string(node: Node, name: str, default: str) -> str:
    return _typed(node, name, default, "String", "a string", str)


def boolean(node: Node, name: str, default: bool) -> bool:
    return _typed(node, name, default, "Bool", "a boolean", bool)


def colour(node: Node, name: str, default: float) -> tuple[float, float, float]:
    """An RGB value: ``<rgb>``, a uniform ``<spectrum>`` or a number. A texture is refused (the harness's
    colours are constant), and so is a sampled spectrum: Mitsuba's RGB variants reduce it to RGB by
    integrating it against colour matching functions, which even for a constant one is not exact
    (``400:0.5, 700:0.5`` becomes (0.4977, 0.4999, 0.4975))."""
    if name in node.objects:
        texture = node.objects[name]
        raise texture.error(f"a textured {name} cannot be represented: a harness colour is one RGB value")
    if name not in node.params:
        return (float(default),) * 3
    kind, value = node.params[name]
    if kind == "Color":
        return tuple(float(v) for v in value)
    if kind in ("Float", "Integer"):
        return (float(value),) * 3
    if kind == "Spectrum" and isinstance(value, Spectrum):
        if value.uniform:
            return (value.values[0],) * 3
        raise node.error("a sampled spectrum: Mitsuba's RGB variants convert it to RGB by integration, which "
                         "is not exact (a constant one loses about 0.5 %); give an <rgb> or a uniform "
                         "<spectrum value=\"...\">", name)
    raise node.error(f"must be a colour (rgb, a uniform spectrum or a number), got a {kind.lower()}", name)


def vector(node: Node, name: str) -> tuple[float, float, float]:
    kind, value = node.params[name]
    if kind != "Vector":
        raise node.error(f"must be a point or vector, got a {kind.lower()}", name)
    return tuple(float(v) for v in value)


def transform(node: Node, name: str = "to_world") -> np.ndarray | None:
    if name not in node.params:
        return None
    kind, value = node.params[name]
    if kind != "Transform":
        raise node.error(f"must be a transform, got a {kind.lower()}", name)
    if not np.array_equal(value[3], [0.0, 0.0, 0.0, 1.0]):
        raise node.error("a projective transform (its last row is not 0 0 0 1) cannot be represented", name)
    return value


def similarity(node: Node, matrix: np.ndarray, name: str = "to_world") -> float:
    """The scale factor of ``matrix``'s linear part, which must be a rotation times a uniform scale
    (:data:`SIMILARITY_TOL`): a non-uniform scale, a shear or a mirroring is refused."""
    linear = matrix[:3, :3]
    lengths = np.linalg.norm(linear, axis=0)
    scale = float(lengths.max())
    if scale == 0 or not np.all(np.isfinite(linear)):
        raise node.error("a degenerate transform (it collapses space) cannot be represented", name)
    gram = linear.T @ linear / scale**2
    if np.abs(gram - np.eye(3)).max() > SIMILARITY_TOL:
        what = ("a non-uniform scale" if np.abs(gram - np.diag(np.diag(gram))).max() <= SIMILARITY_TOL
                else "a shear or non-uniform scale")
        raise node.error(f"{what} (axis scales {', '.join(f'{v:.6g}' for v in lengths)}) would make an "
                         "ellipsoid: only rotations, uniform scales and translations keep a sphere", name)
    if np.linalg.det(linear) < 0:
        raise node.error("a mirroring transform (negative determinant): Mitsuba then turns the sphere's "
                         "normals inwards, which a harness sphere cannot say", name)
    return scale


# --- shapes and materials -------------------------------------------------------------------------------

def sphere(shape: Node) -> tuple[list[float], float, Node | None, Node | None]:
    """``(center, radius, bsdf, area emitter)`` of a ``<shape type="sphere">``: ``center`` and ``radius``
    composed with ``to_world`` as Mitsuba composes them (``to_world * translate(center) * scale(radius)``,
    then the centre is the image of the origin and the radius the length of the image of the x axis:
    src/shapes/sphere.cpp), in double precision."""
    if shape.plugin != "sphere":
        raise shape.error(f"the shape {shape.plugin!r} has no harness counterpart (only spheres are imported)")
    check_params(shape, {"center", "radius", "to_world", "flip_normals"}, {"bsdf", "emitter"})
    if boolean(shape, "flip_normals", False):
        raise shape.error("inward-facing normals cannot be represented: a harness sphere faces outwards",
                          "flip_normals")
    center = np.array(vector(shape, "center") if "center" in shape.params else DEFAULTS["sphere.center"])
    radius = number(shape, "radius", DEFAULTS["sphere.radius"])
    matrix = transform(shape)
    if matrix is not None:
        similarity(shape, matrix)
        radius = radius * float(np.linalg.norm(matrix[:3, 0]))
        center = matrix[:3, :3] @ center + matrix[:3, 3] if np.any(center) else matrix[:3, 3].copy()
    bsdfs = [c for c in shape.nested() if c.tag == "bsdf"]
    emitters = [c for c in shape.nested() if c.tag == "emitter"]
    if len(bsdfs) > 1:
        raise bsdfs[1].error("a shape takes one BSDF")
    if len(emitters) > 1:
        raise emitters[1].error("a shape takes one emitter")
    if emitters and emitters[0].plugin != "area":
        raise emitters[0].error(f"a {emitters[0].plugin!r} emitter on a shape cannot be represented (an 'area' "
                                "emitter makes a flat colour)")
    return [float(v) for v in center], float(radius), (bsdfs[0] if bsdfs else None), \
        (emitters[0] if emitters else None)


def material(bsdf: Node | None) -> dict:
    """The harness material of a BSDF (None: Mitsuba's default BSDF, a one-sided ``diffuse`` of
    reflectance 0.5, src/render/shape.cpp)."""
    if bsdf is None:
        return {"type": "diffuse", "albedo": [DEFAULTS["diffuse.reflectance"]] * 3, "two_sided": False}
    if bsdf.plugin == "twosided":
        check_params(bsdf, set(), {"bsdf"})
        inner = {c.index: c for c in bsdf.nested()}
        if len(inner) != 1:
            raise bsdf.error("different BSDFs on the two sides cannot be represented")
        (front,) = inner.values()
        if front.plugin != "diffuse":
            raise front.error(f"a two-sided {front.plugin!r} has no harness counterpart (twosided is read for "
                              "diffuse only)")
        table = material(front)
        del table["two_sided"]  # two-sided is the harness's default
        return table
    if bsdf.plugin == "diffuse":
        check_params(bsdf, {"reflectance"})
        return {"type": "diffuse", "albedo": list(colour(bsdf, "reflectance", DEFAULTS["diffuse.reflectance"])),
                "two_sided": False}
    if bsdf.plugin == "conductor":
        if "eta" in bsdf.params or "k" in bsdf.params:
            raise bsdf.error("a conductor with a complex index of refraction reflects by Fresnel's equations; "
                             "the harness's mirror is Mitsuba's material 'none'",
                             "eta" if "eta" in bsdf.params else "k")
        check_params(bsdf, {"material", "specular_reflectance"})
        name = string(bsdf, "material", DEFAULTS["conductor.material"])
        if name != "none":
            raise bsdf.error(f"the measured conductor {name!r} reflects by Fresnel's equations; the harness's "
                             "mirror is Mitsuba's material 'none'", "material")
        return {"type": "mirror",
                "reflectance": list(colour(bsdf, "specular_reflectance",
                                           DEFAULTS["conductor.specular_reflectance"]))}
    if bsdf.plugin == "dielectric":
        check_params(bsdf, {"int_ior", "ext_ior", "specular_reflectance", "specular_transmittance"})
        for name in ("specular_reflectance", "specular_transmittance"):
            if name in bsdf.params or name in bsdf.objects:
                if colour(bsdf, name, 1.0) != (1.0, 1.0, 1.0):
                    raise bsdf.error("a tinted dielectric cannot be represented (the harness's glass is "
                                     "clear)", name)
        return {"type": "dielectric", "ior": relative_ior(bsdf)}
    raise bsdf.error(f"the BSDF {bsdf.plugin!r} has no harness counterpart (supported: diffuse, twosided "
                     "diffuse, conductor as a mirror, dielectric)")


def relative_ior(bsdf: Node) -> float:
    """The index the harness's glass in air (``ext_ior = 1``) must have to refract as this ``dielectric``
    does: Mitsuba uses only ``eta = int_ior / ext_ior``, in float32 (src/bsdfs/dielectric.cpp), so that is
    taken from the instantiated plugin, its named indices (``bk7``, ``air``) looked up by Mitsuba itself.
    Where ``ext_ior`` is 1 and ``int_ior`` a number, that number as written (Mitsuba's eta is it, rounded)."""
    import mitsuba as mi

    values = {}
    for name in ("int_ior", "ext_ior"):
        if name in bsdf.params:
            kind, value = bsdf.params[name]
            if kind not in ("Float", "Integer", "String"):
                raise bsdf.error(f"must be a number or a material name, got a {kind.lower()}", name)
            values[name] = float(value) if kind != "String" else str(value)
    if values.get("ext_ior") == 1.0 and isinstance(values.get("int_ior"), float):
        return values["int_ior"]
    try:
        plugin = mi.load_dict({"type": "dielectric", **values})
    except RuntimeError as e:
        raise bsdf.error(" ".join(str(e).split("] ", 1)[-1].split())) from None
    return float(mi.traverse(plugin)["eta"])


def flat_colour(emitter: Node) -> list[float]:
    check_params(emitter, {"radiance"})
    return list(colour(emitter, "radiance", DEFAULTS["area.radiance"]))


def is_black(bsdf: Node | None) -> bool:
    """Whether a BSDF reflects nothing (a diffuse of reflectance 0, either side): what a flat sphere needs,
    as the harness's export gives one (an area emitter on a black diffuse)."""
    if bsdf is None:
        return False
    if bsdf.plugin == "twosided":
        return all(is_black(c) for c in bsdf.nested())
    return bsdf.plugin == "diffuse" and not bsdf.objects and \
        colour(bsdf, "reflectance", DEFAULTS["diffuse.reflectance"]) == (0.0, 0.0, 0.0)


# --- emitters -----------------------------------------------------------------------------------------

def light(emitter: Node) -> dict:
    """The harness light of a scene-level emitter (point, directional, constant)."""
    if emitter.plugin == "point":
        check_params(emitter, {"position", "to_world", "intensity"})
        matrix = transform(emitter)
        position = vector(emitter, "position") if "position" in emitter.params else (
            tuple(matrix[:3, 3]) if matrix is not None else (0.0, 0.0, 0.0))  # src/emitters/point.cpp
        return {"type": "point", "position": [float(v) for v in position],
                "intensity": list(colour(emitter, "intensity", DEFAULTS["point.intensity"]))}
    if emitter.plugin == "directional":
        check_params(emitter, {"direction", "to_world", "irradiance"})
        matrix = transform(emitter)
        direction = vector(emitter, "direction") if "direction" in emitter.params else (
            tuple(matrix[:3, 2]) if matrix is not None else (0.0, 0.0, 1.0))  # the local +z, as Mitsuba's
        return {"type": "directional", "direction": [float(v) for v in direction],
                "irradiance": list(colour(emitter, "irradiance", DEFAULTS["directional.irradiance"]))}
    if emitter.plugin == "constant":
        check_params(emitter, {"radiance"})
        return {"type": "constant", "radiance": list(colour(emitter, "radiance", DEFAULTS["constant.radiance"]))}
    if emitter.plugin == "area":
        raise emitter.error("an area emitter belongs inside a <shape>")
    raise emitter.error(f"the emitter {emitter.plugin!r} has no harness counterpart (supported: point, "
                        "directional, constant, and area on a sphere)")


# --- the sensor -------------------------------------------------------------------------------------------

def camera(sensor: Node) -> tuple[dict, dict, float]:
    """``(camera table, sampling, far clip depth)`` of a ``perspective`` or ``orthographic`` sensor, its
    film and sampler. ``sampling`` says whether the pixels are sampled at their centres (a ``stratified``
    or ``multijitter`` sampler of one sample, no jitter: the harness's default) or integrated over their
    area (``antialias``, with the sampler's ``sample_count``)."""
    if sensor.plugin not in ("perspective", "orthographic"):
        raise sensor.error(f"the sensor {sensor.plugin!r} has no harness counterpart (supported: perspective, "
                           "orthographic)")
    known = {"near_clip", "far_clip", "to_world"} | ({"fov", "fov_axis"} if sensor.plugin == "perspective" else set())
    if sensor.plugin == "perspective":
        for name in ("focal_length", "principal_point_offset_x", "principal_point_offset_y"):
            if name in sensor.params and not (name.startswith("principal") and number(sensor, name) == 0):
                raise sensor.error("a focal length converts to a field of view only up to rounding: give fov"
                                   if name == "focal_length" else "an off-centre principal point cannot be "
                                   "represented", name)
            known.add(name)
    check_params(sensor, known, {"film", "sampler"})
    films = [c for c in sensor.nested() if c.tag == "film"]
    samplers = [c for c in sensor.nested() if c.tag == "sampler"]
    if not films:
        raise sensor.error("no <film>: give an hdrfilm with its width and height (Mitsuba's default is "
                           "768 x 576 with a Gaussian filter, which the harness does not have)")
    width, height = film(films[0])
    table: dict = {"type": sensor.plugin, "width": width, "height": height}
    near = number(sensor, "near_clip", DEFAULTS["sensor.near_clip"])
    far = number(sensor, "far_clip", DEFAULTS["sensor.far_clip"])
    matrix = transform(sensor)
    authored = authored_lookat(sensor, matrix) if matrix is not None else None
    if matrix is None:
        matrix = np.eye(4)
    scale_z = 1.0
    if authored is not None:
        eye, look_at, up, scale = authored
        scales = scale or (1.0, 1.0, 1.0)
    else:
        scales = tuple(float(v) for v in np.linalg.norm(matrix[:3, :3], axis=0))
        rotation = matrix[:3, :3] / np.array(scales)
        if (np.abs(rotation.T @ rotation - np.eye(3)).max() > SIMILARITY_TOL or np.linalg.det(rotation) < 0
                or min(scales) == 0):
            raise sensor.error("a camera transform must be a rotation and a translation (a lookat)"
                               + (", with an axis scale for an orthographic extent" if sensor.plugin ==
                                  "orthographic" else ""), "to_world")
        eye = tuple(float(v) for v in matrix[:3, 3])
        look_at = tuple(float(e + f) for e, f in zip(eye, rotation[:, 2]))
        up = tuple(float(v) for v in rotation[:, 1])
    if sensor.plugin == "perspective":
        if max(abs(s - 1) for s in scales) > SIMILARITY_TOL:
            raise sensor.error("a scaled perspective camera (Mitsuba refuses scale factors there)", "to_world")
        table.update(fov=perspective_fov(sensor, width, height), fov_axis=fov_axis(sensor, width, height))
    else:
        if abs(scales[0] - scales[1]) > SIMILARITY_TOL * max(scales):
            raise sensor.error(f"an orthographic view scaled differently along x and y ({scales[0]:.6g}, "
                               f"{scales[1]:.6g}) has non-square pixels, which the harness does not have", "to_world")
        table["view_width"] = 2 * scales[0]  # Mitsuba's orthographic view spans camera x in [-1, 1]
        scale_z = scales[2]
    table.update(eye=list(eye), look_at=list(look_at), up=list(up))
    # The near plane is at near_clip in camera space; an orthographic to_world scales it along z
    # (src/sensors/orthographic.cpp: the ray starts at to_world * (x, y, near_clip)).
    table["near_clip"] = near if scale_z == 1.0 else near * scale_z
    far_depth = far if sensor.plugin == "perspective" else near * scale_z + (far - near)
    return table, sampling(samplers[0] if samplers else None), far_depth


def perspective_fov(sensor: Node, width: int, height: int) -> float:
    if "fov" not in sensor.params:
        raise sensor.error("no fov: Mitsuba's default is a 50 mm focal length, which converts to a field of view "
                           "only up to rounding; give fov")
    return number(sensor, "fov")


def fov_axis(sensor: Node, width: int, height: int) -> str:
    """The harness's ``x`` or ``y`` for Mitsuba's ``fov_axis``: ``smaller`` and ``larger`` name one of them
    by the aspect ratio as Mitsuba does (src/render/sensor.cpp: ``smaller`` is ``y`` where width/height > 1,
    else ``x``); ``diagonal`` is refused (Mitsuba converts it to a horizontal angle with its own tan and
    atan, which the harness cannot repeat to the last bit)."""
    axis = string(sensor, "fov_axis", DEFAULTS["perspective.fov_axis"]).lower()
    wide = width / height > 1
    mapped = {"x": "x", "y": "y", "smaller": "y" if wide else "x", "larger": "x" if wide else "y"}
    if axis not in mapped:
        raise sensor.error(f"fov_axis {axis!r} cannot be represented (the harness's fov runs along x or y; "
                           "Mitsuba's conversion of a diagonal one rounds)" if axis == "diagonal" else
                           f"unknown fov_axis {axis!r} (Mitsuba's are x, y, diagonal, smaller, larger)", "fov_axis")
    return mapped[axis]


def film(node: Node) -> tuple[int, int]:
    if node.plugin != "hdrfilm":
        raise node.error(f"the film {node.plugin!r} has no harness counterpart (supported: hdrfilm)")
    check_params(node, {"width", "height", "pixel_format", "sample_border", "crop_offset_x", "crop_offset_y",
                        "crop_width", "crop_height"}, {"rfilter"})
    width = integer(node, "width", DEFAULTS["hdrfilm.width"])
    height = integer(node, "height", DEFAULTS["hdrfilm.height"])
    if string(node, "pixel_format", "rgb").lower() not in ("rgb", "rgba"):
        raise node.error("only RGB pixels can be compared (pixel_format rgb or rgba)", "pixel_format")
    if boolean(node, "sample_border", False):
        raise node.error("sample_border renders past the image's edge, which the harness does not", "sample_border")
    full = {"crop_offset_x": 0, "crop_offset_y": 0, "crop_width": width, "crop_height": height}
    for name, value in full.items():
        if integer(node, name, value) != value:
            raise node.error("a cropped film cannot be represented", name)
    filters = [c for c in node.nested() if c.tag == "rfilter"]
    if not filters:
        raise node.error("no <rfilter>: Mitsuba's default is a Gaussian, which spreads each sample over the "
                         "neighbouring pixels; the harness's pixels are box-filtered: add <rfilter type=\"box\"/>")
    rfilter = filters[0]
    if rfilter.plugin != "box":
        raise rfilter.error(f"the {rfilter.plugin!r} filter spreads each sample over the neighbouring pixels; "
                            "the harness's pixels are box-filtered (<rfilter type=\"box\"/>)")
    check_params(rfilter, {"radius"})
    if number(rfilter, "radius", DEFAULTS["box.radius"]) != DEFAULTS["box.radius"]:
        raise rfilter.error("a box wider or narrower than a pixel cannot be represented", "radius")
    return width, height


PIXEL_CENTRE_SAMPLERS = ("stratified", "multijitter")
SAMPLERS = ("independent", "stratified", "multijitter", "orthogonal", "ldsampler")


def sampling(node: Node | None) -> dict:
    """``{"antialias": False}`` where every sample lies at its pixel's centre (a stratified or multijitter
    sampler with one sample and no jitter: src/samplers/stratified.cpp puts it at offset 0.5), else
    ``{"antialias": True, "reference_spp": sample_count}`` (the pixel's area, box-filtered, at the file's
    sample count). No sampler: Mitsuba's ``independent`` with 4 samples."""
    if node is None:
        return {"antialias": True, "reference_spp": DEFAULTS["sampler.sample_count"]}
    if node.plugin not in SAMPLERS:
        raise node.error(f"the sampler {node.plugin!r} is not one the import knows ({', '.join(SAMPLERS)})")
    check_params(node, {"sample_count", "jitter", "strength", "dimension"} if node.plugin != "independent"
                 else {"sample_count"})
    count = integer(node, "sample_count", DEFAULTS["sampler.sample_count"])
    if count < 1:
        raise node.error(f"must be >= 1, got {count}", "sample_count")
    jitter = boolean(node, "jitter", DEFAULTS["sampler.jitter"])
    if node.plugin in PIXEL_CENTRE_SAMPLERS and count == 1 and not jitter:
        return {"antialias": False}
    return {"antialias": True, "reference_spp": count}


def integrator(node: Node | None) -> tuple[str, int]:
    """``(type, max_depth)`` of the integrator (none: Mitsuba's default ``path``, unbounded depth)."""
    if node is None:
        return "path", DEFAULTS["path.max_depth"]
    if node.plugin not in ("path", "direct"):
        raise node.error(f"the integrator {node.plugin!r} has no harness counterpart (supported: path, direct)")
    check_params(node, {"max_depth", "hide_emitters"})
    if boolean(node, "hide_emitters", False):
        raise node.error("hidden emitters cannot be represented (the harness shows what rays meet)",
                         "hide_emitters")
    if node.plugin == "direct":
        if "max_depth" in node.params:
            raise node.error("the direct integrator has no max_depth", "max_depth")
        return "direct", DEFAULTS["direct.max_depth"]
    return "path", integer(node, "max_depth", DEFAULTS["path.max_depth"])
