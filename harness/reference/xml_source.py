"""A Mitsuba 3 XML scene file read by Mitsuba's own parser (``mitsuba.parser``), as a tree of plugin nodes
that know where they were written.

Mitsuba's parser does the XML: ``<default>`` parameters and ``-D`` style overrides (``$spp``), ``<ref>``
and nested objects, ``<include>``, version upgrades, and every value's type (an ``rgb``, a
uniform or sampled ``spectrum``, a ``transform`` composed from ``lookat``/``scale``/``rotate``/
``translate``/``matrix`` in double precision). :func:`read_source` runs it (``parse_file``,
``transform_upgrade``, ``transform_resolve_references``) and turns its ``ParserState`` into :class:`Node`
objects; a parser error becomes a :class:`~harness.errors.SourceError` naming the file and line.

Two things the parser does not keep are read from the file itself, with the standard library's expat, at
the byte offset the parser records for each node: the line of each property element (so that a refusal
names the line of ``<float name="radius">``, not only of its ``<shape>``), and the sensor's ``<lookat>``
attributes (:func:`authored_lookat`): the parser reduces a ``lookat`` to a matrix, which keeps the view
direction and the orthogonalized up vector but neither the target point nor the up vector as written, and
those are part of a harness camera. They are used only where the matrix Mitsuba's parser builds from them
is exactly the one it built from the file.
"""

from __future__ import annotations

import re
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import InputError, SourceError

PARSE_VARIANT = "scalar_rgb"
"""The variant the parser is configured for: an RGB one, as the harness renders RGB; the scalar one needs no
libLLVM. Properties are read in double precision whatever the variant."""

TAGS = {"Scene": "scene", "Sensor": "sensor", "Film": "film", "Emitter": "emitter", "Sampler": "sampler",
        "Shape": "shape", "Texture": "texture", "Volume": "volume", "Medium": "medium", "BSDF": "bsdf",
        "Integrator": "integrator", "PhaseFunction": "phase", "ReconstructionFilter": "rfilter"}
"""Mitsuba's object types and the XML tags that make them."""


@dataclass(frozen=True)
class Spectrum:
    """A ``<spectrum>`` value: ``wavelengths`` empty for a uniform one (one value)."""

    wavelengths: tuple[float, ...]
    values: tuple[float, ...]

    @property
    def uniform(self) -> bool:
        return not self.wavelengths and len(self.values) == 1


@dataclass
class RawElement:
    """An element as written: tag, attributes, first line, children (the file's own text, for locations)."""

    tag: str
    attrs: dict[str, str]
    line: int
    children: list[RawElement] = field(default_factory=list)


@dataclass
class Node:
    """One plugin of the scene file: its XML tag, plugin type and id, where it was written, its parameters
    (name -> (Mitsuba's property type name, value); ``Spectrum``, tuples for vectors and colours, a 4x4
    float64 array for a transform) and its nested or referenced objects (name -> :class:`Node`; unnamed ones
    are ``_arg_0``, ``_arg_1``, ...)."""

    tag: str
    plugin: str
    id: str
    index: int
    file: Path
    line: int
    params: dict[str, tuple[str, object]]
    objects: dict[str, Node]
    raw: RawElement | None = None

    @property
    def element(self) -> str:
        """The element as a message names it: ``<shape type="sphere" id="ball">``."""
        attrs = f' type="{self.plugin}"' if self.tag != "scene" else ""
        if self.id:
            attrs += f' id="{self.id}"'
        return f"<{self.tag}{attrs}>"

    def param_line(self, name: str) -> int:
        """The line of the element that sets parameter ``name`` (the node's own line where it is not found:
        a parameter given through an upgrade of an older format's name)."""
        for child in (self.raw.children if self.raw else ()):
            if child.attrs.get("name") == name:
                return child.line
        return self.line

    def error(self, reason: str, param: str | None = None) -> SourceError:
        """A refusal naming this node (and the line of ``param`` where given)."""
        if param is None:
            return SourceError(self.file, self.line, self.element, reason)
        return SourceError(self.file, self.param_line(param), f"{self.element} {param}", reason)

    def nested(self) -> list[Node]:
        return list(self.objects.values())


def _line_of(data: bytes, offset: int) -> int:
    return data.count(b"\n", 0, max(offset, 0)) + 1


def _raw_elements(data: bytes) -> dict[int, RawElement]:
    """Every element of a file by the byte offset of its name (the parser's ``SceneNode.offset``: one past
    the ``<``), with its children and lines."""
    parser = xml.parsers.expat.ParserCreate()
    by_offset: dict[int, RawElement] = {}
    stack: list[RawElement] = []

    def start(tag, attrs):
        element = RawElement(tag, dict(attrs), parser.CurrentLineNumber)
        by_offset[parser.CurrentByteIndex + 1] = element
        if stack:
            stack[-1].children.append(element)
        stack.append(element)

    def end(tag):
        stack.pop()

    parser.StartElementHandler, parser.EndElementHandler = start, end
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError:
        return by_offset  # Mitsuba's parser accepted it; locations are then the nodes' own lines
    return by_offset


_LOCATION = re.compile(r"Error while loading (?P<file>.+?) \(line (?P<line>\d+), col (?P<col>\d+)\): (?P<reason>.*)",
                       re.S)
_XML_FAILED = re.compile(r'Parsing of XML file "(?P<file>.+?)" failed: (?P<reason>.*?) '
                         r"\(line (?P<line>\d+), col (?P<col>\d+)\)", re.S)
_ORIGIN = re.compile(r"\[[\w.]+:\d+\] ")


def _parser_error(path: Path, message: str) -> SourceError | InputError:
    """Mitsuba's parser message as a one-line :class:`SourceError` naming the file, the line and, where the
    column points at one, the element."""
    message = _ORIGIN.sub("", message)
    unused = re.match(r"Found unused parameters:\s*(.*)", message, re.S)
    if unused:
        names = ", ".join(part.strip().lstrip("- ") for part in unused.group(1).splitlines() if part.strip())
        return InputError(f"{path}: -D: the file uses no such parameter ({names})")
    matches = list(_LOCATION.finditer(message)) or list(_XML_FAILED.finditer(message))
    if not matches:
        return SourceError(path, 1, "<scene>", " ".join(message.split()))
    last = matches[-1]  # an <include>d file's own error comes last
    file = Path(last["file"])
    if not file.is_file():  # the parser names an included file relative to the including one
        file = path.parent / file if (path.parent / file).is_file() else path
    line, col = int(last["line"]), int(last["col"])
    element = "<scene>"
    try:
        text = file.read_text(encoding="utf-8", errors="replace").splitlines()[line - 1]
        tag = re.match(r"/?([\w:-]+)", text[col - 1:])
        if tag:
            element = f"<{tag.group(1)}>"
    except (OSError, IndexError):
        pass
    return SourceError(file, line, element, " ".join(last["reason"].split()))


def read_source(path: Path, defines: dict[str, str] | None = None) -> Node:
    """The scene of the Mitsuba 3 XML file ``path`` as :class:`Node` objects (its root, a ``<scene>``),
    ``defines`` overriding its ``<default>`` parameters as ``mitsuba -D name=value`` does."""
    from harness.reference.mitsuba_env import load_mitsuba

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file" if not path.exists() else f"{path}: not a regular file")
    mi = load_mitsuba(PARSE_VARIANT)  # a variant must be active for the parser to hand out transforms
    from mitsuba import parser as mi_parser

    config = mi_parser.ParserConfig(PARSE_VARIANT)
    try:
        state = mi_parser.parse_file(config, str(path), **{k: str(v) for k, v in (defines or {}).items()})
        mi_parser.transform_upgrade(config, state)
        mi_parser.transform_resolve_references(config, state)
    except RuntimeError as e:
        raise _parser_error(path, str(e)) from None
    files = [Path(str(f)) for f in state.files]
    data = [f.read_bytes() if f.is_file() else b"" for f in files]
    raw = [_raw_elements(d) for d in data]
    nodes: dict[int, Node] = {}

    def node(index: int) -> Node:
        if index in nodes:
            return nodes[index]
        scene_node = state.nodes[index]
        props = scene_node.props
        k = scene_node.file_index
        file = files[k] if k < len(files) else path
        built = Node(TAGS.get(scene_node.type.name, scene_node.type.name.lower()), props.plugin_name(), props.id(),
                     index, file, _line_of(data[k], scene_node.offset) if k < len(data) else 1, {}, {},
                     raw[k].get(scene_node.offset) if k < len(raw) else None)
        nodes[index] = built
        for name in props.keys():
            kind = props.type(name).name
            if kind == "ResolvedReference":
                built.objects[name] = node(props[name].index())
            else:
                built.params[name] = (kind, _value(mi, kind, props[name]))
        return built

    root = node(0)
    if root.tag != "scene":
        raise root.error("the file's root element must be a <scene> (this one is a single plugin)")
    return root


def _value(mi, kind: str, value):
    if kind == "Spectrum":
        return Spectrum(tuple(float(w) for w in value.wavelengths), tuple(float(v) for v in value.values))
    if kind == "Transform":
        return np.array(value.matrix, dtype=np.float64)
    if kind in ("Vector", "Color"):
        return tuple(float(v) for v in value)
    return value


def authored_lookat(sensor: Node, matrix: np.ndarray) -> tuple[tuple, tuple, tuple, tuple | None] | None:
    """``(origin, target, up, scale)`` of the sensor's ``<transform name="to_world">`` as written, where it
    is one ``<lookat>``, after at most one ``<scale>`` (an orthographic camera's extent), with literal
    numbers, and Mitsuba's parser turns exactly those values into ``matrix``, the transform it read from
    the file; else None (the camera then comes from the matrix alone)."""
    from mitsuba import parser as mi_parser

    if sensor.raw is None:
        return None
    transforms = [c for c in sensor.raw.children if c.tag == "transform" and c.attrs.get("name") == "to_world"]
    if len(transforms) != 1:
        return None
    ops = transforms[0].children
    if not ops or ops[-1].tag != "lookat" or len(ops) > 2 or (len(ops) == 2 and ops[0].tag != "scale"):
        return None
    try:
        look = ops[-1].attrs
        origin, target = _triple(look["origin"]), _triple(look["target"])
        up = _triple(look.get("up", "0, 1, 0"))
        scale = None
        if len(ops) == 2:
            a = ops[0].attrs
            scale = (_triple(a["value"]) if "value" in a and len(_numbers(a["value"])) == 3
                     else (float(a["value"]),) * 3 if "value" in a
                     else tuple(float(a.get(axis, "1")) for axis in "xyz"))
    except (KeyError, ValueError):
        return None
    scale_xml = "" if scale is None else '<scale x="{!r}" y="{!r}" z="{!r}"/>'.format(*scale)
    text = ('<scene version="3.0.0"><sensor type="perspective"><transform name="to_world">'
            f'{scale_xml}<lookat origin="{_xml_triple(origin)}" target="{_xml_triple(target)}" '
            f'up="{_xml_triple(up)}"/></transform></sensor></scene>')
    try:
        state = mi_parser.parse_string(mi_parser.ParserConfig(PARSE_VARIANT), text)
        rebuilt = np.array(state.nodes[1].props["to_world"].matrix, dtype=np.float64)
    except RuntimeError:
        return None
    return (origin, target, up, scale) if np.array_equal(rebuilt, matrix) else None


def _numbers(text: str) -> list[float]:
    if "$" in text:
        raise ValueError("a parameter")
    return [float(x) for x in re.split(r"[,\s]+", text.strip()) if x]


def _triple(text: str) -> tuple[float, float, float]:
    values = _numbers(text)
    if len(values) != 3:
        raise ValueError("not three numbers")
    return tuple(values)


def _xml_triple(values) -> str:
    return ", ".join(repr(float(v)) for v in values)
