"""The report's map figures (harness.report.figures, harness.report.canvas): layout, colours, ticks."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import LogNorm, Normalize
from PIL import Image

from harness.compare.hits import CLASSES
from harness.report.canvas import MARGIN_PX, bar_ticks, text_width
from harness.report.figures import CLASS_COLOURS, map_layout, plain_number, write_class_panels, write_error_map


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


def _error_map_layout(values, label):
    """The layout write_error_map gives a map of ``values`` labelled ``label`` (7 legend rows)."""
    from harness.report.canvas import LEGEND_ROW_PX

    return map_layout(values.shape[1], values.shape[0],
                      min_height=max(text_width(label) + 2 * MARGIN_PX, 7 * LEGEND_ROW_PX))


def test_error_map_pixels_are_exact_blocks_with_special_colours(tmp_path):
    from harness.report import error_scale

    values = np.full((6, 8), 1e-3)
    values[0, 0], values[5, 7], values[2, 3] = np.nan, 0.0, 1e-9  # non-finite, exactly 0, below the scale
    miss = np.zeros((6, 8), bool)
    miss[3, 0] = True
    path = tmp_path / "heat.png"
    write_error_map(path, values, 1e-4, "error", miss=miss, other=np.zeros((6, 8), bool))
    pixels = _pixels(path)
    layout = _error_map_layout(values, "error")
    left, top, s = layout.image[0], layout.image[1], layout.scale
    assert pixels.shape[1] > left + 8 * s  # the colour bar is beside the map

    def colour(row, col):
        return tuple(pixels[top + row * s + s // 2, left + col * s + s // 2])

    assert (pixels[top:top + s, left:left + s] == (255, 0, 255)).all()
    assert colour(5, 7) == _hex(error_scale.SPECIAL["zero"])
    assert colour(3, 0) == _hex(error_scale.SPECIAL["miss"])
    assert colour(2, 3) == tuple(error_scale.colour_map()(0.0, bytes=True)[:3]), "below the scale: its darkest"
    assert colour(1, 1) == tuple(error_scale.error_rgba(np.array([1e-3]), 1e-4)[0, :3])


def test_error_map_outlines_the_pixels_over_their_tolerance_and_marks_the_tolerance(tmp_path):
    from harness.report import error_scale
    from harness.report.canvas import BAR_WIDTH_PX

    values = np.full((6, 8), 1e-6)
    values[2, 5] = 0.3
    over = values > 1e-4
    path = tmp_path / "heat.png"
    write_error_map(path, values, 1e-4, "error", over=over)
    pixels = _pixels(path)
    layout = map_layout(8, 6, min_height=max(text_width("error") + 2 * MARGIN_PX, 6 * 18))
    left, top, s = layout.image[0], layout.image[1], layout.scale
    ring = error_scale.outline(over, s)
    block = pixels[top:top + 6 * s, left:left + 8 * s]
    assert (block[ring] == _hex(error_scale.OUTLINE)).all() and ring.sum() == 4 * s - 4
    inside = block[2 * s + s // 2, 5 * s + s // 2]
    assert tuple(inside) == _hex(error_scale.SPECIAL["over"]), "0.3 is above a scale ending at 0.1"
    # The tolerance: a black line across the middle of the bar (the bar's top is the "over" triangle).
    bar_left = layout.side_left + MARGIN_PX
    column_top, column_h = layout.column
    tip = BAR_WIDTH_PX
    middle = round(column_top + tip + 0.5 * (column_h - tip - 1))
    assert (pixels[middle, bar_left + 2:bar_left + BAR_WIDTH_PX - 2] == 0).all()
    assert not (pixels[middle - 6, bar_left + 2:bar_left + BAR_WIDTH_PX - 2] == 0).all()


def test_class_panels_show_each_class_alone(tmp_path):
    from harness.report.figures import CLASS_BACKGROUND, CLASS_PANEL_PX, TITLE_PX

    block = 10  # 100 pixels a class: more than a ring marks
    ray_class = np.repeat(np.repeat(np.array([sorted(CLASSES)]), block, axis=0), block, axis=1)
    path = tmp_path / "classes.png"
    write_class_panels(path, ray_class)
    pixels = _pixels(path)
    height, width = ray_class.shape
    s = max(1, round(CLASS_PANEL_PX / width))
    cell_w = width * s + MARGIN_PX
    columns = min(len(CLASSES) + 1, max(1, 1000 // cell_w))
    for k, code in enumerate([None, *sorted(CLASSES)]):
        left = MARGIN_PX + (k % columns) * cell_w
        top = MARGIN_PX + (k // columns) * (height * s + TITLE_PX) + TITLE_PX - 4
        for column, c in enumerate(sorted(CLASSES)):
            middle = (block // 2) * s + s // 2
            got = tuple(pixels[top + middle, left + column * block * s + middle])
            shown = code is None or c == code
            assert got == _hex(CLASS_COLOURS[c] if shown else CLASS_BACKGROUND), (code, c)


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
