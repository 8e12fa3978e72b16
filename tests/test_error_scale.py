"""The fixed colour scale of the scene pages' error maps (harness.report.error_scale) and the page's one
number format (harness.report.pixels.number)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from harness.report import error_scale
from harness.report.pixels import number


def _rgb(rgba) -> tuple[int, ...]:
    return tuple(int(v) for v in np.asarray(rgba)[..., :3].reshape(-1)[:3])


def _hex(colour: str) -> tuple[int, ...]:
    return tuple(round(c * 255) for c in to_rgb(colour))


def test_the_scale_is_anchored_on_the_tolerance():
    assert error_scale.scale_range(1e-4) == pytest.approx((1e-7, 1e-1))
    norm = error_scale.norm(1e-4)
    assert float(norm(1e-4)) == pytest.approx(0.5)
    assert float(norm(1e-7)) == pytest.approx(0.0) and float(norm(1e-1)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="positive, finite tolerance"):
        error_scale.scale_range(0.0)


def test_a_value_has_the_same_colour_whatever_else_is_in_the_image():
    """Fixed anchoring: the colour of 1e-6 against a tolerance of 1e-4 does not depend on the image's maximum
    (a per-image scale made a passing scene as bright as a failing one)."""
    passing = error_scale.error_rgba(np.array([1e-6, 2e-6]), 1e-4)
    failing = error_scale.error_rgba(np.array([1e-6, 0.3]), 1e-4)
    assert _rgb(passing[0]) == _rgb(failing[0])
    dark, bright = (np.asarray(_rgb(c), float) for c in (passing[0], failing[1]))
    assert dark.sum() < 200 < bright.sum(), "a passing error is dark, a failing one bright"


def test_within_the_tolerance_is_blue_over_it_orange():
    below, above = error_scale.error_rgba(np.array([0.99e-4, 1.01e-4]), 1e-4)
    r, _, b = _rgb(below)
    assert b > r, "within the tolerance: the blue half"
    r, _, b = _rgb(above)
    assert r > b, "over it: the orange half"
    # Scaled with the tolerance: 100x the tolerance has one colour whatever the tolerance.
    assert _rgb(error_scale.error_rgba(np.array([1e-3]), 1e-5)) == _rgb(error_scale.error_rgba(np.array([1e-7]), 1e-9))


def test_zero_miss_other_and_nonfinite_have_colours_of_their_own():
    values = np.array([0.0, 1e-5, 1e-5, np.nan, np.inf, 1e-12, 5.0])
    miss = np.array([False, True, False, False, False, False, False])
    other = np.array([False, False, True, False, False, False, False])
    rgba = error_scale.error_rgba(values, 1e-4, miss=miss, other=other)
    assert _rgb(rgba[0]) == _hex(error_scale.SPECIAL["zero"])
    assert _rgb(rgba[1]) == _hex(error_scale.SPECIAL["miss"])
    assert _rgb(rgba[2]) == _hex(error_scale.SPECIAL["other"])
    assert _rgb(rgba[3]) == _rgb(rgba[4]) == _hex(error_scale.SPECIAL["nonfinite"])
    assert _rgb(rgba[5]) == _rgb(error_scale.colour_map()(0.0, bytes=True)), "tiny but not zero: the darkest"
    assert _rgb(rgba[6]) == _hex(error_scale.SPECIAL["over"])
    scale = {tuple(c) for c in error_scale.colour_map()(np.linspace(0, 1, error_scale.LEVELS), bytes=True)[:, :3]}
    specials = [_hex(c) for c in error_scale.SPECIAL.values()] + [_hex(error_scale.OUTLINE)]
    assert len(set(specials)) == len(specials), "the special colours differ from each other"
    assert not scale & set(specials), "and from every colour of the scale"
    assert _hex(error_scale.SPECIAL["miss"]) != (0, 0, 0) and _hex(error_scale.SPECIAL["zero"]) != (0, 0, 0)


def test_outline_rings_a_region_inside_its_edge():
    mask = np.zeros((4, 5), bool)
    mask[1, 2] = True
    ring = error_scale.outline(mask, 3)
    assert ring.shape == (12, 15) and ring.sum() == 8, "one pixel at 3x: a 3x3 block less its centre"
    assert not ring[4, 7] and ring[3, 6] and ring[5, 8]
    assert not error_scale.outline(np.zeros((2, 2), bool), 4).any()


def test_scale_record_is_what_the_viewer_draws():
    record = error_scale.scale_record(1e-5)
    assert record["bottom"] == pytest.approx(1e-8) and record["top"] == pytest.approx(1e-2)
    colours = record["colours"]
    assert len(colours) == 6 * error_scale.LEVELS
    lut = error_scale.colour_map()(np.linspace(0, 1, error_scale.LEVELS), bytes=True)[:, :3]
    assert colours[:6] == "".join(f"{v:02x}" for v in lut[0]) and colours[-6:] == "".join(f"{v:02x}" for v in lut[-1])
    assert set(record["special"]) == set(error_scale.SPECIAL)


@pytest.mark.parametrize("value, text", [
    (0.0, "0"), (19200, "19200"), (0.123456, "0.1235"), (1.23456e-7, "1.235e-7"), (1e-7, "1e-7"),
    (2.5e-4, "2.5e-4"), (12345.6, "1.235e4"), (0.001, "0.001"), (float("inf"), "inf"), (float("nan"), "nan"),
    (-3.14159, "-3.142"), (2e5, "2e5"), ("text", "text"), (9999.7, "1e4"), (0.00099999, "0.001"),
    (1234.56, "1235"), (0.1, "0.1"),
])
def test_one_number_format(value, text):
    assert number(value) == text
