"""The fixed colour scale of the scene pages' error maps (the PNG heat maps and the viewer's error view).

One scale for every scene, anchored on the tolerance the error is judged by: logarithmic from
``tolerance / 10^DECADES`` to ``tolerance * 10^DECADES``, the tolerance in the middle, where the colours
change from dark blues (within the tolerance) to bright oranges and yellows (over it). So a passing scene
whose errors are 1e-6 against a tolerance of 1e-4 looks dark, and a failing one at 0.3 looks bright, whatever
else is in the image; a scale that stretched to each image's own maximum made both look the same.

What the scale cannot show has a colour of its own, none of them on the scale (:data:`SPECIAL`):

* ``zero``: the error is exactly 0 (the two sides agree to the bit);
* ``miss``: there is nothing to compare (both sides' rays miss, so there is no ``t``);
* ``other``: the two answers are not comparable (the entrant hits another sphere than the exact one: the
  hit-class map says which is wrong);
* ``nonfinite``: the value is NaN or infinite (magenta, as everywhere in the report: NaN cannot hide);
* ``over``: above the scale's top (white, beyond the brightest yellow).

Values above 0 and below the scale's bottom take its darkest colour. Pixels that fail their per-pixel test
are outlined in :data:`OUTLINE` (:func:`outline`), so that one wrong pixel among thousands is a ring, not a
dot.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.colors import ListedColormap, LogNorm, to_rgb

from harness.blocks import blocks

DECADES = 3
"""Decades of the scale on each side of the tolerance: 10^-3 of the tolerance is as good as exact for every
threshold of :mod:`harness.gate` (float32 ulps are 6e-8, the tolerances 1e-5 to 1e-3), and 10^3 times it is
an error no reader needs told apart from a larger one."""
LEVELS = 256
"""Colours on the scale (half below the tolerance, half above)."""
BELOW = ("#0b0b1a", "#46639a")
"""The lower half's ends: near black to a muted steel blue (within the tolerance)."""
ABOVE = ("#e8590c", "#ffe066")
"""The upper half's ends: orange to yellow (over the tolerance)."""
SPECIAL = {
    "zero": "#2f9e44",
    "miss": "#9e9e9e",
    "other": "#9c36b5",
    "nonfinite": "#ff00ff",
    "over": "#ffffff",
}
"""The colours off the scale (see the module docstring), none of them a colour of the scale."""
SPECIAL_LABELS = {
    "zero": "exactly 0",
    "miss": "miss (nothing to compare)",
    "other": "other sphere (see the hit classes)",
    "nonfinite": "NaN or infinite",
    "over": "above the scale",
}
OUTLINE = "#00e5ff"
"""The outline of the pixels that fail their per-pixel test (cyan: on no scale, beside no special colour)."""


def _ramp(start: str, end: str, n: int) -> np.ndarray:
    return np.linspace(to_rgb(start), to_rgb(end), n)


def colour_map() -> ListedColormap:
    """The scale's :data:`LEVELS` colours, bottom to top, with ``over`` and ``bad`` (non-finite) set."""
    half = LEVELS // 2
    colours = np.concatenate([_ramp(*BELOW, half), _ramp(*ABOVE, LEVELS - half)])
    return ListedColormap(colours, name="harness-error").with_extremes(
        over=SPECIAL["over"], under=colours[0], bad=SPECIAL["nonfinite"])


def scale_range(tolerance: float) -> tuple[float, float]:
    """(bottom, top) of the scale anchored on ``tolerance`` (> 0, finite)."""
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"an error scale needs a positive, finite tolerance, got {tolerance!r}")
    return tolerance / 10.0**DECADES, tolerance * 10.0**DECADES


def norm(tolerance: float) -> LogNorm:
    """The scale's log norm: 0 at the bottom, 1 at the top, 0.5 at ``tolerance``."""
    return LogNorm(*scale_range(tolerance), clip=False)


def _rgba(colour: str) -> np.ndarray:
    return np.array([round(c * 255) for c in to_rgb(colour)] + [255], dtype=np.uint8)


def error_rgba(values: np.ndarray, tolerance: float, *, miss: np.ndarray | None = None,
               other: np.ndarray | None = None) -> np.ndarray:
    """(…, 4) uint8 colours of ``values`` (errors, >= 0) on the scale anchored on ``tolerance``; ``miss`` and
    ``other``: boolean masks of the same shape drawn in their special colours (they win over the value).
    The colour of a value depends on it and the tolerance only, never on the other values: so it is computed
    a block of values at a time (:mod:`harness.blocks`), the float64 temporaries of the colour map
    those of a block, not of the image."""
    values = np.asarray(values)
    flat = values.reshape(-1)
    masks = [(np.asarray(mask, dtype=bool).reshape(-1), _rgba(SPECIAL[key]))
             for mask, key in ((miss, "miss"), (other, "other")) if mask is not None]
    cmap, scale = colour_map(), norm(tolerance)
    zero = _rgba(SPECIAL["zero"])
    rgba = np.empty((flat.size, 4), dtype=np.uint8)
    for rows in blocks(flat.size):
        part = np.asarray(flat[rows], dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            fraction = np.asarray(scale(np.where(part > 0, part, np.nan)), dtype=np.float64)
        colours = cmap(np.where(np.isfinite(part), fraction, np.nan), bytes=True)  # below the bottom: darkest
        colours[part == 0] = zero
        for mask, colour in masks:
            colours[mask[rows]] = colour
        rgba[rows] = colours
    return rgba.reshape(*values.shape, 4)


def outline(mask: np.ndarray, scale: int) -> np.ndarray:
    """The (H * scale, W * scale) boolean ring one screen pixel wide just inside the edge of every region of
    ``mask`` (H, W) upscaled by ``scale``: where a pixel of the region borders one outside it (or the image's
    edge). At ``scale`` 1 the region's own edge pixels."""
    big = np.repeat(np.repeat(np.asarray(mask, dtype=bool), scale, axis=0), scale, axis=1)
    padded = np.pad(big, 1, constant_values=False)
    inner = (padded[1:-1, 1:-1] & padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:])
    return big & ~inner


def scale_record(tolerance: float) -> dict:
    """The scale as data for the viewer (``static/viewer.js`` draws the same colours): its ends, the
    tolerance, the colours as hex, bottom first, and the special colours."""
    bottom, top = scale_range(tolerance)
    colours = colour_map()(np.linspace(0, 1, LEVELS), bytes=True)[:, :3]
    return {"tolerance": tolerance, "bottom": bottom, "top": top, "decades": DECADES,
            "colours": "".join(f"{r:02x}{g:02x}{b:02x}" for r, g, b in colours),
            "special": dict(SPECIAL), "special_labels": dict(SPECIAL_LABELS), "outline": OUTLINE}
