"""Scene -> Mitsuba scene description, written once and serialized twice: as the
dict that ``mi.load_dict`` takes, and as the XML that ``mi.load_file`` takes
(:func:`to_xml`; :mod:`harness.reference.export` decides which files ``harness
export`` writes).

The XML is written here rather than by Mitsuba 3.9's own writer
(``mitsuba.parser.parse_dict`` then ``write_string``): that writer puts each
top-level object's key in a ``name`` attribute, not ``id``, so ``mi.load_file``
gives the spheres empty ids (the hit sphere could not be named), and it writes
the camera as a look-at it derives from the matrix (``target = eye +`` the unit
forward, ``up`` re-orthogonalised) or, with the orthographic scale folded in, as
a float32 ``matrix``, so the scene's own ``look_at``, ``up`` and ``view_width``
could not be read back. It does render bit-identically to the dict, where this
XML's ``lookat`` (composed by the parser in double) gives a camera matrix up to
2 float32 ulps away, up to 1.2e-5 in a pixel (tests/test_export.py).

Mapping, and why:

* camera: ``perspective`` with the same ``fov``/``fov_axis`` and
  ``near_clip``, so Mitsuba's rays also start on the image plane;
* noise-free pixel centres: ``box`` filter, ``stratified`` sampler with one
  sample and no jitter;
* ``diffuse`` -> ``twosided`` ``diffuse`` (Mitsuba's diffuse is one-sided, the
  harness's is two-sided unless ``two_sided = false``, which exports plain ``diffuse``);
* ``flat`` -> an ``area`` emitter with the colour as radiance on a black BSDF
  (Mitsuba has no unlit material; the scene validation keeps flat and diffuse
  materials apart, since the emitter would light diffuse spheres);
* ``mirror`` -> ``conductor`` with ``material = none`` (reflectance 1) and
  ``specular_reflectance``; ``dielectric`` -> ``dielectric`` with ``int_ior``
  and ``ext_ior = 1``; ``directional`` and ``constant`` lights -> the emitters
  of those names; an ``orthographic`` camera -> ``orthographic`` scaled to
  ``view_width``;
* integrator: the plan's (:mod:`harness.plan`), the smallest that renders the
  scene. ``direct`` picks one emitter at random per sample, so with several
  delta lights :mod:`harness.reference.render` renders each alone and sums.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from harness.plan import plan_scene
from harness.scene import Scene

SPHERE_ID = "sphere_{:03d}"


@dataclass(frozen=True)
class RGBValue:
    value: tuple[float, float, float]


@dataclass(frozen=True)
class VectorValue:
    value: tuple[float, float, float]


@dataclass(frozen=True)
class LookAt:
    origin: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float]
    scale: tuple[float, float, float] | None = None
    """Applied first, in camera space (the orthographic camera's extent)."""


@dataclass(frozen=True)
class Ref:
    """A reference to an object written elsewhere in the file by its ``id`` (XML only)."""
    id: str


def sphere_index_of(shape_id: str) -> int:
    return int(shape_id.rsplit("_", 1)[1])


def far_clip(scene: Scene) -> float:
    """Beyond the farthest sphere, with a margin; Mitsuba's default is 1e4."""
    eye = scene.camera.eye
    farthest = max(math.dist(eye, s.center) + s.radius for s in scene.spheres)
    return max(1e4, 10 * farthest)


def integrator_spec(scene: Scene) -> dict:
    return dict(plan_scene(scene).integrator)


def _sensor(scene: Scene) -> dict:
    cam = scene.camera
    common = {
        "near_clip": cam.near_clip,
        "far_clip": far_clip(scene),
        "sampler": {"type": "stratified", "sample_count": 1, "jitter": False},
        "film": {"type": "hdrfilm", "width": cam.width, "height": cam.height,
                 "pixel_format": "rgb", "component_format": "float32", "rfilter": {"type": "box"}},
    }
    if cam.type == "orthographic":
        half = cam.view_width / 2
        return {"type": "orthographic", "to_world": LookAt(cam.eye, cam.look_at, cam.up, (half, half, 1.0)),
                **common}
    return {"type": "perspective", "fov": cam.fov, "fov_axis": cam.fov_axis,
            "to_world": LookAt(cam.eye, cam.look_at, cam.up), **common}


def _bsdf(material) -> dict:
    """The Mitsuba BSDF of ``material``. A diffuse one: Mitsuba's ``diffuse`` is one-sided (black from the
    back), so a two-sided material is wrapped in ``twosided`` and a one-sided one (``two_sided = false``)
    is the plain ``diffuse``."""
    if material.type == "diffuse":
        diffuse = {"type": "diffuse", "reflectance": RGBValue(material.color)}
        return {"type": "twosided", "bsdf": diffuse} if material.two_sided else diffuse
    if material.type == "mirror":
        return {"type": "conductor", "material": "none", "specular_reflectance": RGBValue(material.color)}
    if material.type == "dielectric":
        return {"type": "dielectric", "int_ior": material.ior, "ext_ior": 1.0}
    return {"type": "diffuse", "reflectance": RGBValue((0.0, 0.0, 0.0))}


def _emitter(light) -> dict:
    if light.type == "point":
        return {"type": "point", "position": light.position, "intensity": RGBValue(light.intensity)}
    if light.type == "directional":
        return {"type": "directional", "direction": VectorValue(light.direction),
                "irradiance": RGBValue(light.irradiance)}
    return {"type": "constant", "radiance": RGBValue(light.radiance)}


def scene_spec(scene: Scene, light_indices: list[int] | None = None) -> dict:
    """The Mitsuba description of ``scene``, with all its lights or only those listed."""
    spec: dict = {"type": "scene", "integrator": integrator_spec(scene), "sensor": _sensor(scene)}
    for k, sphere in enumerate(scene.spheres):
        material = scene.materials[sphere.material]
        shape: dict = {"type": "sphere", "center": sphere.center, "radius": sphere.radius, "bsdf": _bsdf(material)}
        if material.type == "flat":
            shape["emitter"] = {"type": "area", "radiance": RGBValue(material.color)}
        spec[SPHERE_ID.format(k)] = shape
    for k, light in enumerate(scene.lights):
        if light_indices is not None and k not in light_indices:
            continue
        spec[f"light_{k:03d}"] = _emitter(light)
    return spec


def to_mitsuba_dict(spec: dict, mi) -> dict:
    """The spec as ``mi.load_dict`` input (needs a variant set)."""

    def convert(value):
        if isinstance(value, dict):
            return {k: convert(v) for k, v in value.items()}
        if isinstance(value, RGBValue):
            return {"type": "rgb", "value": list(value.value)}
        if isinstance(value, VectorValue):
            return list(value.value)
        if isinstance(value, LookAt):
            transform = mi.ScalarTransform4f().look_at(origin=value.origin, target=value.target, up=value.up)
            return transform if value.scale is None else transform @ mi.ScalarTransform4f().scale(value.scale)
        if isinstance(value, tuple):
            return list(value)
        return value

    return convert(spec)


def _fmt(x) -> str:
    return repr(float(x))


def _triple(v) -> str:
    return ", ".join(_fmt(x) for x in v)


def to_xml(spec: dict, material_of: dict[str, str] | None = None) -> str:
    """The spec as a Mitsuba 3 XML scene file. ``material_of``: shape key -> the harness material's name; each
    named BSDF is then written once at the top with that ``id`` and the shapes refer to it (``<ref>``), as
    Mitsuba's own scenes share materials, so that an import gets the names back (the content hash holds them)."""
    root = ET.Element("scene", version="3.0.0")
    material_of = material_of or {}
    written = set()
    for key, value in spec.items():
        name = material_of.get(key)
        if name is not None and name not in written:
            _add(root, "bsdf", value["bsdf"], element_id=name)
            written.add(name)
    for key, value in spec.items():
        if key == "type":
            continue
        if key in material_of:
            value = {**value, "bsdf": Ref(material_of[key])}
        _add(root, key, value, top_level=True)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def material_ids(scene: Scene) -> dict[str, str]:
    """Shape key of :func:`scene_spec` -> its sphere's material name, for :func:`to_xml`."""
    return {SPHERE_ID.format(k): sphere.material for k, sphere in enumerate(scene.spheres)}


_PLUGIN_TAGS = {"integrator", "sensor", "sampler", "film", "rfilter", "bsdf", "emitter", "shape"}


def _plugin_tag(key: str, value: dict) -> str:
    if key in _PLUGIN_TAGS:
        return key
    if value["type"] == "sphere":
        return "shape"
    return "emitter"


def _add(parent: ET.Element, key: str, value, top_level: bool = False, element_id: str | None = None) -> None:
    if isinstance(value, Ref):
        ET.SubElement(parent, "ref", id=value.id)
    elif isinstance(value, dict):
        tag = _plugin_tag(key, value)
        attrs = {"type": value["type"]}
        if top_level and tag in ("shape", "emitter"):
            attrs["id"] = key
        if element_id is not None:
            attrs["id"] = element_id
        elem = ET.SubElement(parent, tag, attrs)
        for k, v in value.items():
            if k != "type":
                _add(elem, k, v)
    elif isinstance(value, RGBValue):
        ET.SubElement(parent, "rgb", name=key, value=_triple(value.value))
    elif isinstance(value, VectorValue):
        x, y, z = (_fmt(v) for v in value.value)
        ET.SubElement(parent, "vector", name=key, x=x, y=y, z=z)
    elif isinstance(value, LookAt):
        transform = ET.SubElement(parent, "transform", name=key)
        if value.scale is not None:
            x, y, z = (_fmt(v) for v in value.scale)
            ET.SubElement(transform, "scale", x=x, y=y, z=z)
        ET.SubElement(transform, "lookat", origin=_triple(value.origin),
                      target=_triple(value.target), up=_triple(value.up))
    elif isinstance(value, bool):
        ET.SubElement(parent, "boolean", name=key, value=str(value).lower())
    elif isinstance(value, int):
        ET.SubElement(parent, "integer", name=key, value=str(value))
    elif isinstance(value, float):
        ET.SubElement(parent, "float", name=key, value=_fmt(value))
    elif isinstance(value, str):
        ET.SubElement(parent, "string", name=key, value=value)
    elif isinstance(value, tuple) and len(value) == 3:
        ET.SubElement(parent, "point", name=key, x=_fmt(value[0]), y=_fmt(value[1]), z=_fmt(value[2]))
    else:
        raise TypeError(f"no XML form for {key}={value!r}")
