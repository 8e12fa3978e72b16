"""PNG figures of a scene result: sRGB images, error heatmaps with colour bars,
the hit-class map with its legend."""

from __future__ import annotations

import warnings
from pathlib import Path

with warnings.catch_warnings():
    # colour-science warns at import that SciPy is absent; the sRGB encoding used here does not need it.
    warnings.simplefilter("ignore")
    import colour
import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, LogNorm  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from harness.compare.hits import CLASSES  # noqa: E402

CLASS_COLOURS = {
    0: "#000000",  # both miss
    1: "#3a3a3a",  # same sphere
    2: "#ff3b30",  # custom wrong
    3: "#00c2ff",  # Mitsuba wrong
    4: "#ffcc00",  # both wrong
    5: "#b06cff",  # ambiguous
}


def write_srgb_png(path: Path, radiance: np.ndarray) -> None:
    """Linear radiance -> sRGB-encoded 8-bit PNG (IEC 61966-2-1 via colour-science).
    Values are clipped to [0, 1]; NaN shows as magenta so it cannot hide."""
    linear = np.asarray(radiance, dtype=np.float64)
    bad = ~np.isfinite(linear).all(axis=2)
    encoded = colour.cctf_encoding(np.clip(np.nan_to_num(linear, nan=0.0), 0, 1), function="sRGB")
    encoded[bad] = (1.0, 0.0, 1.0)
    plt.imsave(path, np.round(encoded * 255).astype(np.uint8))


def _figure(width_px: int, height_px: int):
    scale = max(1.0, 480 / max(width_px, 1))
    fig, ax = plt.subplots(figsize=(width_px * scale / 100 + 1.6, height_px * scale / 100 + 0.4), dpi=100)
    ax.set_axis_off()
    return fig, ax


def write_heatmap(path: Path, values: np.ndarray, label: str, *, floor: float = 1e-9) -> None:
    """Per-pixel error map on a log colour scale with a colour bar; exact
    zeros are drawn at the floor, non-finite values in magenta."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    shown = np.where(finite, np.maximum(values, floor), np.nan)
    top = float(np.nanmax(shown)) if finite.any() else floor
    fig, ax = _figure(values.shape[1], values.shape[0])
    cmap = plt.get_cmap("magma").with_extremes(bad="#ff00ff")
    image = ax.imshow(shown, cmap=cmap, norm=LogNorm(vmin=floor, vmax=max(top, floor * 10)),
                      interpolation="nearest")
    fig.colorbar(image, ax=ax, label=label, fraction=0.05, pad=0.02)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def write_class_map(path: Path, ray_class: np.ndarray) -> None:
    """One colour per hit class (see :data:`harness.compare.hits.CLASSES`), with counts."""
    codes = sorted(CLASSES)
    cmap = ListedColormap([CLASS_COLOURS[c] for c in codes])
    fig, ax = _figure(ray_class.shape[1], ray_class.shape[0])
    ax.imshow(ray_class, cmap=cmap, vmin=-0.5, vmax=len(codes) - 0.5, interpolation="nearest")
    counts = {c: int((ray_class == c).sum()) for c in codes}
    handles = [Patch(facecolor=CLASS_COLOURS[c], edgecolor="#888", label=f"{CLASSES[c]}: {counts[c]}")
               for c in codes]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1), fontsize=8, frameon=False)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
