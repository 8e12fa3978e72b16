"""Per-pixel data of a scene page's image viewer (``static/viewer.js``).

Written as a script, ``<scene>/viewer_data.js``, that assigns one global
(:data:`GLOBAL`): a page opened from ``file://`` may load a script with
``<script src>``, but Chromium refuses it a fetch or XHR of a local JSON file.

Every array is stored losslessly and compactly: the narrowest type that holds
its values exactly (float32 where the values are float32 values, else float64;
int8, int16 or int32 for indices), little-endian bytes, zlib-compressed
(``DecompressionStream("deflate")`` in the browser), then base64::

    {"dtype": "float32", "shape": [H, W, 3], "data": "<base64 of zlib of bytes>"}

Arrays the result lacks are left out; the viewer shows ``n/a`` for them.
Two kinds are stored only for display, as float32 (:data:`DISPLAY`): the normals and their angles to the
exact ones; what the page says passes or fails comes from the judge's own verdicts (``verdict``, bits of
:data:`harness.report.pixels.BITS`), never from these.

Beside the arrays: ``tolerances`` (the thresholds the page compares with), ``worst`` (the worst pixels,
:func:`harness.report.pixels.worst_pixels`), ``traced_wrong`` (the wrong shadow and secondary rays with their
pixels, :func:`harness.compare.traced.judge_traced`), ``error_scale`` (the error view's fixed colour scale,
:func:`harness.report.error_scale.scale_record`) and ``error_kind`` (what the error view shows: ``radiance``
or ``t``).
"""

from __future__ import annotations

import base64
import json
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from harness.compare.hits import CLASSES
from harness.records import LABELS
from harness.blocks import blocks
from harness.results import json_safe
from harness.scene_maps import Rows

GLOBAL = "HARNESS_VIEWER_DATA"
FILE_NAME = "viewer_data.js"
FORMAT_VERSION = 2

VIEWER_PIXELS_MAX = 1920 * 1080
"""Images of more pixels than Full HD (1920 x 1080, 2,073,600) get no viewer data; their page says so, and
keeps the figures and the worst pixels' table (:func:`omitted_because`). A browser holds the whole file as one
script and every array decoded: measured in headless Chromium (Debian's), 2048 x 1536 shaded (157 MB of data)
ready in 7.5 s, 4096 x 4096 (755 MB) crashed the page. Writing it is most of a large image's report: at
2048 x 1536 its arrays took 4.0 s to compress, one after the other, and `harness run` took 2.1 times
Mitsuba's render with it (`harness bench --scale`, when this limit was 2^22). Full HD keeps it, at two
thirds of that size."""


def omitted_because(shape: tuple[int, int]) -> str | None:
    """Why an image of ``shape`` gets no viewer data (None: it gets it)."""
    height, width = shape
    if height * width <= VIEWER_PIXELS_MAX:
        return None
    return (f"The image viewer is left out: it holds images of up to {VIEWER_PIXELS_MAX:,} pixels (a browser "
            f"loads its per-pixel data whole), and this one has {height * width:,}. The figures below are "
            f"drawn from every pixel; custom.exr and reference.exr hold every pixel's values.")

IMAGES = ("custom", "reference")
"""(H, W, 3) linear RGB radiance; None where the scene has no shading stage."""
PER_RAY = ("custom_t", "custom_index", "reference_t", "reference_index", "exact_t", "exact_index", "ray_class")
"""One value per ray (pixel), row-major: ``t`` along the ray's own direction
(``inf`` on a miss), sphere index (-1 on a miss), the hit class of the ray."""
PER_PIXEL = ("custom_label", "verdict", "shadow_rays", "shadow_wrong", "shadow_blocked", "secondary_rays",
             "secondary_wrong")
"""One integer per pixel: the custom ray's verdict against the oracle (a code of
:data:`harness.records.LABELS`), the pixel's verdict bits, and per kind of traced ray how many were traced
for the pixel, judged wrong, and (shadow rays) found blocked by the entrant."""
DISPLAY = {"normal_err": 1, "custom_normal": 3, "p_value": 1}
"""Float arrays shown, not judged, with their values per pixel: stored as float32 (see the docstring)."""
VIEWER_ONLY = ("custom_t", "reference_t", "exact_t", "custom_normal")
"""Maps that only the viewer data is written from (the figures, the tests and the worst pixels read none of
them): the run leaves them out of an image that gets no viewer data (:func:`omitted_because`), 44 of the maps'
119 bytes a pixel."""


def _narrowest(values: np.ndarray) -> np.dtype:
    """The narrowest type that keeps every one of ``values`` exactly (looked at a block at a time)."""
    if values.dtype == bool:
        return np.dtype("<i1")
    if values.dtype.kind in "iu":
        if values.size == 0:
            return np.dtype("<i1")
        flat, low, high = values.reshape(-1), None, None
        for rows in blocks(flat.size):  # one block held at a time
            part = flat[rows]
            low = int(part.min()) if low is None else min(low, int(part.min()))
            high = int(part.max()) if high is None else max(high, int(part.max()))
        for dtype in ("<i1", "<i2", "<i4"):
            info = np.iinfo(dtype)
            if info.min <= low and high <= info.max:
                return np.dtype(dtype)
        raise ValueError(f"index values {low}..{high} do not fit in int32")
    if values.dtype.kind == "f":
        flat = values.reshape(-1)
        for rows in blocks(flat.size):
            part = flat[rows]
            back = part.astype("<f4").astype(values.dtype)
            # np.array_equal(..., equal_nan=True), written out: 13x faster on a 4096 x 4096 map (0.07 s, not 0.87 s).
            if not bool(((back == part) | ((back != back) & (part != part))).all()):
                return np.dtype("<f8")
        return np.dtype("<f4")
    raise TypeError(f"cannot export an array of {values.dtype}")


def _deflated_base64(values: np.ndarray, dtype: np.dtype) -> Iterator[str]:
    """Base64 of the zlib stream (level 1) of ``values`` as ``dtype``, little-endian, in row-major order: in
    pieces, converted and compressed a block at a time (:mod:`harness.blocks`), so that neither the
    converted array, nor its bytes, nor the whole stream is ever held. The same text as
    ``base64(zlib.compress(values.astype(dtype).tobytes(), 1))``: deflate without a flush emits the same stream
    however its input is split (it waits for its lookahead), and base64 of pieces whose lengths are multiples
    of 3 is the base64 of the whole."""
    # Level 1: measured on a 2048 x 1536 scene's maps, as small as level 6 to 1-10 % (smaller for float
    # directions) and up to 5x faster; the report of a large image is mostly this.
    compressor, pending = zlib.compressobj(1), b""
    flat = values.reshape(-1)
    for rows in blocks(flat.size):
        pending += compressor.compress(np.ascontiguousarray(flat[rows], dtype=dtype))
        whole = len(pending) - len(pending) % 3
        yield base64.b64encode(pending[:whole]).decode("ascii")
        pending = pending[whole:]
    yield base64.b64encode(pending + compressor.flush()).decode("ascii")


def _dtype(values: np.ndarray, dtype: str | None) -> np.dtype:
    """``dtype`` little-endian, or the narrowest exact type of ``values`` where it is None."""
    return _narrowest(values) if dtype is None else np.dtype(dtype).newbyteorder("<")


def encode_array(values, dtype: str | None = None) -> dict:
    """``{"dtype", "shape", "data"}`` of an array, as the module docstring says (as ``dtype``, default the
    narrowest exact type)."""
    values = np.asarray(values)
    dtype = _dtype(values, dtype)
    return {"dtype": dtype.name, "shape": list(values.shape), "data": "".join(_deflated_base64(values, dtype))}


def record_text(values: np.ndarray, dtype: str | None) -> str:
    """The JSON text of :func:`encode_array`'s record of ``values``, whole: what a forked worker of the report
    encodes for :func:`write_viewer_data` (``records``)."""
    return "".join(_record_pieces(values, dtype))


def _record_pieces(values: np.ndarray, dtype: str | None) -> Iterator[str]:
    """The JSON text of :func:`encode_array`'s record, in pieces."""
    dtype = _dtype(values, dtype)
    record = _json("dtype", dtype.name) + "," + _json("shape", list(values.shape))
    yield f'{{{record},"data":"'
    yield from _deflated_base64(values, dtype)  # base64 needs no escaping in a JSON string
    yield '"}'


def decode_array(record: dict) -> np.ndarray:
    """The inverse of :func:`encode_array` (for tests and tools)."""
    raw = zlib.decompress(base64.b64decode(record["data"]))
    return np.frombuffer(raw, dtype=np.dtype(record["dtype"]).newbyteorder("<")).reshape(record["shape"])


def map_arrays(maps: dict, shape: tuple[int, int]) -> Iterator[tuple[str, np.ndarray, str | None]]:
    """The arrays of ``maps`` the viewer knows that have the right size: ``(key, values, dtype)``, ``dtype``
    None for the narrowest exact type, float32 for :data:`DISPLAY`."""
    height, width = shape
    # Each array read a block at a time, each block looked up afresh (harness.scene_maps.Rows): a map on disk
    # is paged in a block at a time, not whole.
    for key in IMAGES:
        image = maps.get(key)
        if image is not None and np.shape(image) == (height, width, 3):
            yield key, Rows(maps, key), None
    for key in PER_RAY + PER_PIXEL:
        values = maps.get(key)
        if values is not None and np.size(values) == height * width:
            yield key, Rows(maps, key).reshape(-1), None
    for key, channels in DISPLAY.items():
        values = maps.get(key)
        if values is not None and np.size(values) == height * width * channels:
            yield key, Rows(maps, key).reshape(-1), "<f4"


_ARRAYS = object()
"""Where the arrays go in the payload (:func:`_payload`): :func:`write_viewer_data` writes them apart."""


def _payload(name: str, shape: tuple[int, int], arrays, extra: dict | None) -> dict:
    height, width = shape
    return {"version": FORMAT_VERSION, "scene": name, "width": width, "height": height,
            "classes": {str(code): label for code, label in CLASSES.items()},
            "labels": list(LABELS), "arrays": arrays, **json_safe(extra or {})}


def viewer_payload(name: str, maps: dict, shape: tuple[int, int], extra: dict | None = None) -> dict:
    """What ``viewer.js`` reads: the image size, the hit classes' names and the verdict labels, every array
    of ``maps`` it knows that has the right size, and ``extra`` (the lists and records of the docstring)."""
    arrays = {key: encode_array(values, dtype) for key, values, dtype in map_arrays(maps, shape)}
    return _payload(name, shape, arrays, extra)


def _json(key: str, value) -> str:
    """``"key":value`` as ``json.dumps`` writes it in the payload."""
    return json.dumps({key: value}, separators=(",", ":"), allow_nan=False)[1:-1]


def write_viewer_data(path: Path, name: str, maps: dict, shape: tuple[int, int], extra: dict | None = None,
                      records: dict[str, Callable[[], str]] | None = None) -> None:
    """``viewer_data.js``: ``json.dumps`` of :func:`viewer_payload`, written piece by piece, one array at a
    time and each a block at a time, so that neither the file's text nor an array's (the size of every array
    compressed) is ever held whole; but the arrays of ``records`` (``{key: a call that gives its
    record_text}``: encoded elsewhere, harness.report.html), whose text is written as it comes. A write that
    fails leaves no file."""
    records = records or {}
    payload = _payload(name, shape, _ARRAYS, extra)
    # Made first, so that a value JSON cannot hold (allow_nan=False) fails before anything is written.
    members = {key: None if value is _ARRAYS else _json(key, value) for key, value in payload.items()}
    try:
        # JSON is a JavaScript expression; ensure_ascii (the default) keeps it plain ASCII.
        with path.open("w", encoding="ascii") as f:
            f.write(f"// Per-pixel data of the image viewer, written by harness.report.viewer_data.\n"
                    f"window.{GLOBAL} = {{")
            for k, (key, member) in enumerate(members.items()):
                f.write("," if k else "")
                if member is not None:
                    f.write(member)
                    continue
                f.write(f"{json.dumps(key)}:{{")  # a str key: as json.dumps writes it in a dict
                for j, (array_key, values, dtype) in enumerate(map_arrays(maps, shape)):
                    f.write(f'{"," if j else ""}{json.dumps(array_key)}:')
                    if array_key in records:
                        f.write(records[array_key]())
                        continue
                    for piece in _record_pieces(values, dtype):
                        f.write(piece)
                f.write("}")
            f.write("};\n")
    except BaseException:
        path.unlink(missing_ok=True)
        raise
