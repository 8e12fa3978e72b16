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
from pathlib import Path

import numpy as np

from harness.compare.hits import CLASSES
from harness.records import LABELS
from harness.results import json_safe

GLOBAL = "HARNESS_VIEWER_DATA"
FILE_NAME = "viewer_data.js"
FORMAT_VERSION = 2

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


def _narrowest(values: np.ndarray) -> np.ndarray:
    """The same values in the narrowest type that keeps every one of them exactly."""
    if values.dtype == bool:
        return values.astype("<i1")
    if values.dtype.kind in "iu":
        if values.size == 0:
            return values.astype("<i1")
        low, high = int(values.min()), int(values.max())
        for dtype in ("<i1", "<i2", "<i4"):
            info = np.iinfo(dtype)
            if info.min <= low and high <= info.max:
                return values.astype(dtype)
        raise ValueError(f"index values {low}..{high} do not fit in int32")
    if values.dtype.kind == "f":
        as32 = values.astype("<f4")
        back = as32.astype(values.dtype)
        # np.array_equal(..., equal_nan=True), written out: 13x faster on a 4096 x 4096 map (0.07 s, not 0.87 s).
        if bool(((back == values) | ((back != back) & (values != values))).all()):
            return as32
        return values.astype("<f8")
    raise TypeError(f"cannot export an array of {values.dtype}")


def encode_array(values) -> dict:
    array = _narrowest(np.ascontiguousarray(values))
    # Level 1: measured on a 2048 x 1536 scene's maps, as small as level 6 to 1-10 % (smaller for float
    # directions) and up to 5x faster; the report of a large image is mostly this.
    data = base64.b64encode(zlib.compress(array.tobytes(), 1)).decode("ascii")
    return {"dtype": array.dtype.name, "shape": list(array.shape), "data": data}


def decode_array(record: dict) -> np.ndarray:
    """The inverse of :func:`encode_array` (for tests and tools)."""
    raw = zlib.decompress(base64.b64decode(record["data"]))
    return np.frombuffer(raw, dtype=np.dtype(record["dtype"]).newbyteorder("<")).reshape(record["shape"])


def viewer_payload(name: str, maps: dict, shape: tuple[int, int], extra: dict | None = None) -> dict:
    """What ``viewer.js`` reads: the image size, the hit classes' names and the verdict labels, every array
    of ``maps`` it knows that has the right size, and ``extra`` (the lists and records of the docstring)."""
    height, width = shape
    arrays = {}
    for key in IMAGES:
        image = maps.get(key)
        if image is not None and np.shape(image) == (height, width, 3):
            arrays[key] = encode_array(np.asarray(image))
    for key in PER_RAY + PER_PIXEL:
        values = maps.get(key)
        if values is not None and np.size(values) == height * width:
            arrays[key] = encode_array(np.asarray(values).reshape(-1))
    for key, channels in DISPLAY.items():
        values = maps.get(key)
        if values is not None and np.size(values) == height * width * channels:
            arrays[key] = encode_array(np.asarray(values, dtype=np.float32).reshape(-1))
    return {"version": FORMAT_VERSION, "scene": name, "width": width, "height": height,
            "classes": {str(code): label for code, label in CLASSES.items()},
            "labels": list(LABELS), "arrays": arrays, **json_safe(extra or {})}


def write_viewer_data(path: Path, name: str, maps: dict, shape: tuple[int, int], extra: dict | None = None) -> None:
    payload = json.dumps(viewer_payload(name, maps, shape, extra), separators=(",", ":"), allow_nan=False)
    # JSON is a JavaScript expression; ensure_ascii (the default) keeps it plain ASCII.
    path.write_text(f"// Per-pixel data of the image viewer, written by harness.report.viewer_data.\n"
                    f"window.{GLOBAL} = {payload};\n", encoding="ascii")
