"""Image metrics on a bounded sample of tiles (harness/compare/sampled.py): the whole image below the bound,
else equal tiles inside the image whose combined value is the metric over their pixels together."""

import math

import numpy as np
import pytest

from harness.compare import metrics as registry
from harness.compare.sampled import PIXELS_MAX, TILE, sample_tiles, sampled_metrics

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
