"""The report's map figures (harness.report.figures, harness.report.canvas): layout, colours, ticks."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import LogNorm, Normalize
from PIL import Image

from harness.compare.hits import CLASSES
from harness.report.canvas import MARGIN_PX, bar_ticks, text_width
from harness.report.figures import CLASS_COLOURS, map_layout, plain_number, write_class_map, write_heatmap


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def _hex(colour: str) -> tuple[int, ...]:
    return tuple(int(colour[k:k + 2], 16) for k in (1, 3, 5))


@pytest.mark.parametrize("value, text", [
    (1e-9, "1e-9"), (3e-2, "0.03"), (2.5e-7, "2.5e-7"), (1e5, "1e5"), (40.0, "40"), (0.0, "0"), (1e-3, "0.001"),
])
def test_plain_number(value, text):
    assert plain_number(value) == text


def test_map_layout_is_an_integer_scale_centred_on_its_column():
    layout = map_layout(160, 120, min_height=400)
    assert layout.scale == 3 and layout.image[2:] == (480, 360)
    assert layout.column == (10, 400) and layout.image[1] == 10 + 20
    assert map_layout(4000, 10).scale == 1 and map_layout(4, 4).scale == 120


def test_heatmap_pixels_are_exact_blocks_and_non_finite_is_magenta(tmp_path):
    values = np.full((6, 8), 1e-3)
    values[0, 0], values[5, 7] = np.nan, 0.0
    path = tmp_path / "heat.png"
    write_heatmap(path, values, "error")
    pixels = _pixels(path)
    layout = map_layout(8, 6, min_height=text_width("error") + 2 * MARGIN_PX)  # as write_heatmap lays it out
    left, top, s = layout.image[0], layout.image[1], layout.scale
    assert pixels.shape[1] > left + 8 * s  # the colour bar is beside the map
    block = pixels[top:top + s, left:left + s]
    assert (block == (255, 0, 255)).all()
    zero = pixels[top + 5 * s + s // 2, left + 7 * s + s // 2]
    assert tuple(zero) == colormaps["magma"](0.0, bytes=True)[:3]  # drawn at the floor: the scale's bottom colour


def test_class_map_colours_every_class(tmp_path):
    ray_class = np.array([sorted(CLASSES)] * 3)
    path = tmp_path / "classes.png"
    write_class_map(path, ray_class)
    pixels = _pixels(path)
    layout = map_layout(*ray_class.shape[::-1])
    left, top, s = layout.image[0], layout.image[1], layout.scale
    for column, code in enumerate(sorted(CLASSES)):
        assert tuple(pixels[top + s // 2, left + column * s + s // 2]) == _hex(CLASS_COLOURS[code])


def test_log_bar_ticks_are_labelled_decades():
    ticks = bar_ticks(LogNorm(1e-9, 1e-2), 360, plain_number)
    assert [label for _, label in ticks.major] == [f"1e-{k}" for k in range(9, 3, -1)] + ["0.001", "0.01"]
    assert ticks.minor and not any(label for _, label in ticks.minor)


def test_one_decade_log_bar_labels_its_2x_and_5x_ticks():
    ticks = bar_ticks(LogNorm(1e-9, 1e-8), 360, plain_number)
    assert [label for _, label in ticks.minor if label] == ["2e-9", "5e-9"]


def test_linear_bar_ticks_stay_inside_the_scale():
    ticks = bar_ticks(Normalize(0.0, 12.2), 360, plain_number)
    values = [v for v, _ in ticks.major]
    assert values[0] == 0.0 and max(values) <= 12.2 and len(values) >= 4 and not ticks.minor
