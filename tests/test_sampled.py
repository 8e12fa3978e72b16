"""Image metrics on a bounded sample of tiles (harness/compare/sampled.py): the whole image below the bound,
else equal tiles inside the image whose combined value is the metric over their pixels together."""

import math
import warnings

import numpy as np
import pytest

from harness.compare import metrics as registry
from harness.compare.sampled import PIXELS_MAX, TILE, _combine, sample_tiles, sampled_metrics

SEED = 20261219


def images(height, width, seed=SEED):
    rng = np.random.default_rng(seed)
    reference = rng.random((height, width, 3)).astype(np.float32)
    test = (reference + 0.05 * rng.standard_normal(reference.shape)).astype(np.float32)
    return test, reference


def gathered(image, sample):
    """The sampled pixels, (pixels, 3), straight from the tiles (the expectation's own gathering)."""
    return np.concatenate([image[t:t + h, l:l + w].reshape(-1, 3) for t, l, h, w in sample.tiles])


def test_an_image_up_to_the_bound_is_measured_whole_and_unchanged():
    test, reference = images(48, 64)
    values, sample = sampled_metrics(("abs", "rmse", "psnr", "flip", "ciede2000"), test, reference)
    assert sample.whole and sample.tiles == ((0, 0, 48, 64),)
    for name, value in values.items():
        assert value == registry.compute(name, test, reference).value, name


@pytest.mark.parametrize("shape", [(4096, 4096), (2048, 1536), (1536, 2048), (64, 65536), (300, 5000), (1025, 1024)])
def test_tiles_lie_inside_the_image_apart_and_within_the_bound(shape):
    height, width = shape
    sample = sample_tiles(height, width)
    assert not sample.whole and sample.total == height * width
    assert sample.pixels <= PIXELS_MAX, shape
    assert sample.pixels >= PIXELS_MAX // 4, (shape, sample.pixels)  # the bound is used, not a token sample
    covered = np.zeros(shape, dtype=np.int8)
    for top, left, h, w in sample.tiles:
        assert 0 <= top and top + h <= height and 0 <= left and left + w <= width, (shape, top, left)
        assert (h, w) == (min(TILE, height), min(TILE, width))
        covered[top:top + h, left:left + w] += 1
    assert covered.max() == 1, f"{shape}: tiles overlap"
    assert sample_tiles(height, width) == sample  # fixed: the same pixels every run


def test_mean_metrics_rmse_and_psnr_on_tiles_are_those_of_the_sampled_pixels_together():
    test, reference = images(600, 800)
    sample = sample_tiles(600, 800, pixels_max=4 * 64 * 64, tile=64)
    assert len(sample.tiles) == 4
    values, _ = sampled_metrics(("abs", "rmse", "psnr"), test, reference, sample=sample)
    t, r = gathered(test, sample).astype(np.float64), gathered(reference, sample).astype(np.float64)
    assert values["abs"] == pytest.approx(np.abs(t - r).mean(), rel=1e-12)
    assert values["rmse"] == pytest.approx(math.sqrt(((t - r) ** 2).mean()), rel=1e-12)
    encode = registry._srgb_encoded
    mse = ((encode(t) - encode(r)) ** 2).mean()
    assert values["psnr"] == pytest.approx(10 * math.log10(1 / mse), rel=1e-12)


def test_sampled_flip_sees_each_tile_at_the_whole_references_exposures():
    test, reference = images(256, 256)
    reference[:128] *= 8.0  # the top half far brighter: a tile of the bottom half alone would choose others
    sample = sample_tiles(256, 256, pixels_max=2 * 64 * 64, tile=64)
    values, _ = sampled_metrics(("flip",), test, reference, sample=sample)
    luminance = np.clip(reference, 0, None) @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
    chosen = registry.lit_exposures(luminance, "aces", None)
    expected = np.mean([registry.flip_error(test[t:t + h, l:l + w], reference[t:t + h, l:l + w],
                                            start_exposure=chosen["startExposure"],
                                            stop_exposure=chosen["stopExposure"],
                                            num_exposures=chosen["numExposures"]).value
                        for t, l, h, w in sample.tiles])
    assert values["flip"] == pytest.approx(expected, rel=1e-12)


def test_a_black_reference_gives_nan_flip_and_a_nonfinite_pixel_nan_everywhere():
    test, reference = images(300, 300)
    sample = sample_tiles(300, 300, pixels_max=2 * 64 * 64, tile=64)
    black, _ = sampled_metrics(("flip",), test, np.zeros_like(reference), sample=sample)
    assert math.isnan(black["flip"])
    top, left, _, _ = sample.tiles[0]
    test[top, left, 1] = np.nan
    values, _ = sampled_metrics(("abs", "rmse", "ciede2000"), test, reference, sample=sample)
    assert all(math.isnan(v) for v in values.values()), values


def test_an_image_of_exactly_the_bound_is_measured_whole_and_one_pixel_more_is_sampled():
    side = math.isqrt(PIXELS_MAX)
    assert side * side == PIXELS_MAX and sample_tiles(side, side).whole
    assert not sample_tiles(side, side + 1).whole
    assert sample_tiles(10, 10, pixels_max=100, tile=4).whole and not sample_tiles(10, 11, pixels_max=100, tile=4).whole


def _grid(tops, lefts, h, w):
    return tuple((top, left, h, w) for top in tops for left in lefts)


# The documented rule by hand: count = pixels_max // tile^2 cells (at least one); cols = round(sqrt(count W / H))
# capped by count and by W // tile; rows = min(H // tile, count // cols); a tile at each cell's centre,
# top = floor((i + 1/2) H / rows) - tile // 2 (the same across).
HAND_SAMPLES = [
    # 1024 x 1024: 16 cells, 4 x 4 of 256 pixels; tiles at 128 + 256 i - 64.
    ((1024, 1024), {}, _grid([64, 320, 576, 832], [64, 320, 576, 832], 128, 128)),
    # 4096 x 128, one tile wide: round(sqrt(16 * 128 / 4096)) = round(0.71) = 1 column, 16 rows of 256.
    ((4096, 128), {}, _grid([64 + 256 * i for i in range(16)], [0], 128, 128)),
    # 1400 x 200: round(sqrt(16 * 200 / 1400)) = 2 columns, but 200 // 128 = 1 fits: 10 rows of 140,
    # top = 70 + 140 i - 64, left = 100 - 64.
    ((1400, 200), {}, _grid([6 + 140 * i for i in range(10)], [36], 128, 128)),
    # 20 x 25, 4 cells of 10-pixel tiles: 2 x 2 (round(sqrt(5)) = 2); tops 5 - 5, 15 - 5; lefts
    # floor(6.25) - 5, floor(18.75) - 5. The first row touches the top edge.
    ((20, 25), {"pixels_max": 499, "tile": 10}, _grid([0, 10], [1, 13], 10, 10)),
    ((25, 20), {"pixels_max": 499, "tile": 10}, _grid([1, 13], [0, 10], 10, 10)),
    # 25 x 25, room for 6 tiles: 2 columns (round(sqrt(6)) = 2), rows min(25 // 10, 6 // 2) = 2.
    ((25, 25), {"pixels_max": 600, "tile": 10}, _grid([1, 13], [1, 13], 10, 10)),
    # Room for one tile, or for less than one: one tile at the centre.
    ((20, 20), {"pixels_max": 100, "tile": 10}, _grid([5], [5], 10, 10)),
    ((20, 20), {"pixels_max": 50, "tile": 10}, _grid([5], [5], 10, 10)),
]


@pytest.mark.parametrize("shape, options, tiles", HAND_SAMPLES)
def test_the_tiles_are_those_of_the_documented_rule(shape, options, tiles):
    sample = sample_tiles(*shape, **options)
    assert sample.tiles == tiles, (shape, options)
    assert sample.pixels == sum(h * w for _, _, h, w in tiles) and sample.total == shape[0] * shape[1]


def test_tiles_lie_inside_every_small_image_apart_without_clipping():
    # Every shape up to 40 x 40 against several tiles and bounds: the tiles are placed unclipped (sampled.py
    # says why they always fit); here they are checked to be inside, of the tile's size and disjoint.
    for tile in (3, 4, 7, 10):
        for pixels_max in (20, 150, 400):
            for height in range(1, 41):
                for width in range(1, 41):
                    sample = sample_tiles(height, width, pixels_max=pixels_max, tile=tile)
                    case = (height, width, tile, pixels_max)
                    if height * width <= pixels_max:
                        assert sample.tiles == ((0, 0, height, width),), case
                        continue
                    tile_h, tile_w = min(tile, height), min(tile, width)
                    assert len(sample.tiles) <= max(1, pixels_max // (tile_h * tile_w)), case
                    covered = np.zeros((height, width), dtype=np.int8)
                    for top, left, h, w in sample.tiles:
                        assert (h, w) == (tile_h, tile_w), case
                        assert 0 <= top <= height - h and 0 <= left <= width - w, case
                        covered[top:top + h, left:left + w] += 1
                    assert covered.max() == 1 and covered.sum() == sample.pixels, case


def test_a_refused_metric_is_nan_and_the_others_are_still_measured():
    test, reference = images(300, 300)
    sample = sample_tiles(300, 300, pixels_max=2 * 64 * 64, tile=64)
    black = np.zeros_like(reference)
    values, _ = sampled_metrics(("flip", "abs", "rmse"), test, black, sample=sample)
    t = gathered(test, sample).astype(np.float64)
    assert math.isnan(values["flip"])
    assert values["abs"] == pytest.approx(np.abs(t).mean(), rel=1e-12)
    assert values["rmse"] == pytest.approx(math.sqrt((t**2).mean()), rel=1e-12)


def test_sampled_psnr_is_infinite_for_identical_images_and_zero_for_white_on_black():
    # PSNR of the sRGB-encoded images clipped to [0, 1], peak 1: identical images have an MSE of 0 (inf dB);
    # white (encoded 1) against black (0) an MSE of 1, 10 log10(1 / 1) = 0 dB.
    _, reference = images(300, 300)
    sample = sample_tiles(300, 300, pixels_max=2 * 64 * 64, tile=64)
    assert len(sample.tiles) == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an MSE of 0 is inf dB by rule, not by a division by zero
        same, _ = sampled_metrics(("psnr",), reference, reference, sample=sample)
    assert same["psnr"] == math.inf
    white, black = np.ones_like(reference), np.zeros_like(reference)
    contrast, _ = sampled_metrics(("psnr",), white, black, sample=sample)
    # Not exactly 0: the sRGB encoding of 1.0 is 1 - 2^-53, so the MSE falls short of 1 by a few 1e-16.
    assert contrast["psnr"] == pytest.approx(0.0, abs=1e-12)


def test_every_registered_metric_combines_over_tiles_and_an_unknown_one_is_refused_by_name():
    test, reference = images(300, 300)
    sample = sample_tiles(300, 300, pixels_max=2 * 64 * 64, tile=64)
    values, _ = sampled_metrics(tuple(registry.METRICS), test, reference, sample=sample)
    assert set(values) == set(registry.METRICS) and all(math.isfinite(v) for v in values.values()), values
    with pytest.raises(ValueError, match="no rule to combine tiles of 'median'"):
        _combine("median", np.array([1.0, 2.0]))


@pytest.mark.parametrize("shape,rows_per_tile", [((600, 500), 37), ((48, 64), 5)])
def test_patches_filled_from_row_tiles_give_the_whole_images_metrics(shape, rows_per_tile):
    """What harness.run does on a large image: both images' sampled pixels gathered from tiles of rows
    (Patches), FLIP's exposures from the reference's luminance filled tile by tile; every metric the same
    bits as sampled_metrics of the whole images, sampled (600 x 500) or whole (48 x 64)."""
    from harness.blocks import blocks
    from harness.compare.metrics import exposure_options, lit_luminance
    from harness.compare.sampled import Patches

    test, reference = images(*shape)
    names = ("abs", "rel", "rmse", "psnr", "flip", "ciede2000")
    whole, sample = sampled_metrics(names, test, reference)
    patches, reference_patches = Patches(sample), Patches(sample)
    luminance = np.empty(shape, np.float32)
    for rows in blocks(shape[0], block=rows_per_tile):
        patches.fill(rows, test[rows])
        reference_patches.fill(rows, reference[rows])
        luminance[rows] = lit_luminance(reference[rows])
    tiled, _ = sampled_metrics(names, patches, reference_patches, sample=sample,
                               flip_options=lambda: exposure_options(luminance))
    assert repr(tiled) == repr(whole), (shape, f"seed {SEED}")
    assert sample.whole == (shape == (48, 64))


def test_patches_filled_apart_and_joined_are_those_filled_in_one():
    """Each tile of rows fills its own Patches (as a forked worker does); joined in any order they hold the
    sampled pixels of the image filled whole."""
    from harness.compare.sampled import Patches

    rng = np.random.default_rng(11)
    image = rng.random((1500, 1200, 3)).astype(np.float32)
    sample = sample_tiles(*image.shape[:2])
    assert not sample.whole
    whole = Patches(sample)
    whole.fill(slice(0, image.shape[0]), image)
    joined = Patches(sample)
    for start in (700, 0, 1300, 1100):  # out of order, tiles of uneven rows
        rows = slice(start, {700: 1100, 0: 700, 1300: 1500, 1100: 1300}[start])
        part = Patches(sample)
        part.fill(rows, image[rows])
        joined.join(part)
    for top, left, h, w in sample.tiles:
        key = (slice(top, top + h), slice(left, left + w))
        np.testing.assert_array_equal(joined[key], whole[key], err_msg=f"patch at {top}, {left}")
