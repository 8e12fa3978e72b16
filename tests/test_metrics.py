"""The image-metric registry: closed-form values, identity, monotonicity, errors, non-finite pixels."""

from __future__ import annotations

import math

import numpy as np
import pytest

import harness.blocks
from harness.compare import metrics
from harness.compare.metrics import METRICS, MetricResult, compute, flip_error, lit_exposure_options, validate_metric

SEED = 20261220
NAMES = ["abs", "rel", "relmse", "smape", "rmse", "psnr", "flip", "ciede2000"]
LOWER_IS_BETTER = [name for name in NAMES if name != "psnr"]


def _hdr_pair(rng, shape=(24, 32), sigma=0.05):
    """A positive linear reference and a test with positive additive noise of scale ``sigma``."""
    reference = rng.uniform(0.05, 0.6, (*shape, 3))
    return reference + sigma * np.abs(rng.standard_normal(reference.shape)), reference


# --- the registry ---------------------------------------------------------------------------


def test_registry_order_and_records():
    assert list(METRICS) == NAMES
    for name, metric in METRICS.items():
        assert metric.name == name
        assert isinstance(metric.higher_is_better, bool)
        assert isinstance(metric.unit, str)
        assert metric.summary and "\n" not in metric.summary
    assert [n for n, m in METRICS.items() if m.higher_is_better] == ["psnr"]
    assert METRICS["psnr"].unit == "dB"


def test_validate_metric():
    for name in NAMES:
        assert validate_metric(name) == name
    assert validate_metric("PSNR") == "psnr"


@pytest.mark.parametrize("bad", ["mse", "", "flip2", None])
def test_unknown_metric_lists_the_valid_names(bad):
    for call in (lambda: validate_metric(bad), lambda: compute(bad, np.zeros((1, 1, 3)), np.zeros((1, 1, 3)))):
        with pytest.raises(ValueError) as info:
            call()
        for name in NAMES:
            assert name in str(info.value)


@pytest.mark.parametrize("name", NAMES)
def test_shape_mismatch_names_both_shapes(name):
    with pytest.raises(ValueError) as info:
        compute(name, np.zeros((2, 3, 3)), np.zeros((3, 2, 3)))
    assert "(2, 3, 3)" in str(info.value) and "(3, 2, 3)" in str(info.value)


@pytest.mark.parametrize("name", NAMES)
def test_not_rgb_is_refused(name):
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        compute(name, np.zeros((4, 4)), np.zeros((4, 4)))


# --- identity and maps ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_identical_images(name, rng):
    image = rng.uniform(0.0, 3.0, (12, 17, 3)).astype(np.float32)
    result = compute(name, image, image.copy())
    assert isinstance(result, MetricResult)
    if name == "psnr":
        assert result.value == math.inf
    elif name == "flip":
        assert result.value == pytest.approx(0.0, abs=1e-6)
    else:
        assert result.value == 0.0
    assert result.error_map is not None
    assert result.error_map.shape == (12, 17) and result.error_map.dtype == np.float64
    assert np.allclose(result.error_map, 0.0, atol=1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_maps_are_per_pixel(name, rng):
    test, reference = _hdr_pair(rng, shape=(9, 14))
    result = compute(name, test.astype(np.float32), reference)
    assert isinstance(result.value, float) and math.isfinite(result.value)
    assert result.error_map.shape == (9, 14) and result.error_map.dtype == np.float64
    assert np.isfinite(result.error_map).all()


# --- closed-form values ---------------------------------------------------------------------

# Two pixels: the first off by 1 in red against 1, the second off by 0.5 in blue against black.
REF = np.array([[[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]])
TEST = np.array([[[2.0, 1.0, 1.0], [0.0, 0.0, 0.5]]])


def test_abs_closed_form():
    result = compute("abs", TEST, REF)
    assert result.value == pytest.approx(1.5 / 6)
    np.testing.assert_allclose(result.error_map, [[1.0, 0.5]])


def test_rel_closed_form():
    result = compute("rel", TEST, REF)
    assert result.value == pytest.approx((1.0 + 0.5 / 1e-2) / 6)
    np.testing.assert_allclose(result.error_map, [[1.0, 50.0]])
    result = compute("rel", TEST, REF, epsilon=0.5)
    assert result.value == pytest.approx((1.0 + 1.0) / 6)


def test_relmse_closed_form():
    result = compute("relmse", TEST, REF)
    first, second = 1.0 / (1.0 + 1e-2), 0.25 / (0.0 + 1e-2)
    assert result.value == pytest.approx((first + second) / 6)
    np.testing.assert_allclose(result.error_map, [[first / 3, second / 3]])
    assert compute("relmse", TEST, REF, epsilon=1.0).value == pytest.approx((0.5 + 0.25) / 6)


def test_smape_closed_form():
    result = compute("smape", TEST, REF)
    first, second = 2 * 1.0 / (2.0 + 1.0 + 1e-2), 2 * 0.5 / (0.5 + 0.0 + 1e-2)
    assert result.value == pytest.approx((first + second) / 6)
    np.testing.assert_allclose(result.error_map, [[first / 3, second / 3]])
    # Bounded by 2: a value against black is the worst case.
    assert compute("smape", np.full((1, 1, 3), 1e9), np.zeros((1, 1, 3))).value == pytest.approx(2.0)


def test_rmse_closed_form():
    result = compute("rmse", TEST, REF)
    assert result.value == pytest.approx(math.sqrt(1.25 / 6))
    np.testing.assert_allclose(result.error_map, [[1.0 / 3, 0.25 / 3]])
    assert result.value == pytest.approx(math.sqrt(result.error_map.mean()))


def test_psnr_closed_form():
    reference = np.zeros((2, 2, 3))
    test = reference.copy()
    test[0, 0] = 1.0  # encodes to 1: a squared error of 1 on 3 of 12 values, MSE 1/4
    result = compute("psnr", test, reference)
    assert result.value == pytest.approx(10 * math.log10(4.0))
    np.testing.assert_allclose(result.error_map, [[1.0, 0.0], [0.0, 0.0]])
    test[0, 0] = 5.0  # clipped to 1 before encoding
    assert compute("psnr", test, reference).value == pytest.approx(10 * math.log10(4.0))
    # sRGB encoding, not linear: linear 0.0031308 encodes to 12.92 * 0.0031308.
    test[0, 0] = 0.0031308
    expected = 10 * math.log10(1.0 / ((12.92 * 0.0031308) ** 2 / 4))
    assert compute("psnr", test, reference).value == pytest.approx(expected, rel=1e-6)


def test_ciede2000_red_against_green():
    red, green = np.array([[[1.0, 0.0, 0.0]]]), np.array([[[0.0, 1.0, 0.0]]])
    result = compute("ciede2000", red, green)
    assert result.value > 50
    assert result.error_map.shape == (1, 1) and result.error_map[0, 0] == pytest.approx(result.value)
    # Beyond [0, 1] is clipped: 2 x white is white.
    assert compute("ciede2000", np.full((1, 1, 3), 2.0), np.ones((1, 1, 3))).value == 0.0


# --- FLIP -----------------------------------------------------------------------------------


def test_flip_random_hdr_pair(rng):
    reference = rng.uniform(0.0, 4.0, (20, 24, 3)) ** 2
    test = reference * rng.uniform(0.5, 1.5, reference.shape)
    result = compute("flip", test, reference)
    assert 0.0 < result.value <= 1.0
    assert result.error_map.shape == (20, 24)
    assert (result.error_map >= 0).all() and (result.error_map <= 1).all()
    assert result.value == pytest.approx(result.error_map.mean(), rel=1e-5)


def test_flip_accepts_any_layout_and_dtype(rng):
    test, reference = _hdr_pair(rng)
    base = compute("flip", test, reference).value
    assert compute("flip", np.asfortranarray(test), reference.astype(np.float32)).value == pytest.approx(base, rel=1e-6)
    strided = np.concatenate([test, test], axis=1)[:, ::2]
    assert compute("flip", strided, reference).value == pytest.approx(
        compute("flip", np.ascontiguousarray(strided), reference).value)


def test_flip_options(rng):
    test, reference = _hdr_pair(rng)
    default = compute("flip", test, reference).value
    assert compute("flip", test, reference, tonemapper="reinhard").value != default
    assert compute("flip", test, reference, ppd=30.0).value != default
    assert 0 < compute("flip", test, reference, start_exposure=-2.0, stop_exposure=2.0, num_exposures=5).value <= 1


@pytest.mark.parametrize("options", [
    {"tonemapper": "filmic"}, {"ppd": 0.0}, {"ppd": math.nan}, {"start_exposure": 0.0},
    {"start_exposure": 2.0, "stop_exposure": 1.0}, {"num_exposures": 1}, {"auto_exposure": "median"},
])
def test_flip_bad_options_are_value_errors(options, rng):
    """The flip_evaluator wrapper would sys.exit() (or its library exit()) on these."""
    test, reference = _hdr_pair(rng)
    with pytest.raises(ValueError, match="flip"):
        compute("flip", test, reference, **options)


def test_flip_black_reference_needs_exposures():
    """FLIP's automatic exposure range is undefined for a black reference (the library would exit)."""
    black = np.zeros((8, 8, 3))
    with pytest.raises(ValueError, match="start_exposure"):
        compute("flip", black + 0.1, black)
    result = compute("flip", black + 0.1, black, start_exposure=-1.0, stop_exposure=1.0)
    assert 0 < result.value <= 1
    assert compute("flip", black, black, start_exposure=-1.0, stop_exposure=1.0).value == 0.0



def test_flip_nearly_black_is_below_its_floor_and_the_floor_itself_is_lit():
    """The refusal's edge: a largest luminance of exactly FLIP_MIN_REFERENCE_LUMINANCE is accepted, one float32
    step below it refused, word for word; no pixel at all is black too (the same refusal, not numpy's)."""
    floor = np.float32(metrics.FLIP_MIN_REFERENCE_LUMINANCE)
    assert float(floor) == metrics.FLIP_MIN_REFERENCE_LUMINANCE, "the floor is a float32 value"
    at_floor = np.array([[0.0, floor]], dtype=np.float32)
    assert metrics._checked_lit(at_floor) is at_floor
    below = np.array([[np.nextafter(floor, np.float32(0))]], dtype=np.float32)
    for luminance, shown in ((below, f"{float(below[0, 0]):.3g}"), (np.empty((0, 3), dtype=np.float32), "0")):
        with pytest.raises(ValueError) as error:
            metrics._checked_lit(luminance)
        assert str(error.value) == (
            f"flip: the reference is (nearly) black (largest luminance {shown} < "
            f"{metrics.FLIP_MIN_REFERENCE_LUMINANCE:.3g}), so FLIP cannot choose its exposure range; pass "
            "start_exposure and stop_exposure")

def test_flip_negative_values_are_clipped(rng):
    test, reference = _hdr_pair(rng)
    negative = test.copy()
    negative[0, 0] = -5.0
    clipped = test.copy()
    clipped[0, 0] = 0.0
    assert compute("flip", negative, reference).value == compute("flip", clipped, reference).value


# --- FLIP's exposure range from the lit pixels -----------------------------------------------

_LUMINANCE = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def _flips_own_exposures(reference: np.ndarray, tonemapper: str = "aces") -> dict:
    """The exposure parameters the FLIP library chooses itself for ``reference``."""
    import flip_evaluator

    r32 = np.ascontiguousarray(reference, dtype=np.float32)
    return flip_evaluator.evaluate(r32, r32, "HDR", applyMagma=False, parameters={"tonemapper": tonemapper})[2]


def _on_black(lit: np.ndarray, black_columns: int) -> np.ndarray:
    """``lit`` (H, W, 3) with ``black_columns`` black columns beside it: a scene with a black background."""
    return np.concatenate([lit, np.zeros((lit.shape[0], black_columns, 3))], axis=1)


@pytest.mark.parametrize("tonemapper", metrics.FLIP_TONEMAPPERS)
def test_flip_lit_range_is_flips_rule_and_black_pixels_do_not_move_it(tonemapper, rng):
    """On an all-lit reference (an odd pixel count, so both medians are one pixel) the "lit" range is FLIP's
    own, for each tone curve; black pixels added beside it leave it unchanged, where FLIP's own ladder grows
    to about 24 stops."""
    lit = rng.uniform(0.05, 0.6, (33, 33, 3))
    own = _flips_own_exposures(lit, tonemapper.lower())
    mine = metrics.lit_exposures(lit.astype(np.float32) @ _LUMINANCE, tonemapper.lower(), None)
    assert mine["startExposure"] == pytest.approx(own["startExposure"], abs=1e-5)
    assert mine["stopExposure"] == pytest.approx(own["stopExposure"], abs=1e-5)
    assert mine["numExposures"] == own["numExposures"]
    on_black = _on_black(lit, 99)
    assert metrics.lit_exposures(on_black.astype(np.float32) @ _LUMINANCE, tonemapper.lower(), None) == mine
    assert _flips_own_exposures(on_black, tonemapper.lower())["numExposures"] > 20


def test_flip_lit_and_own_agree_on_an_all_lit_reference(rng):
    test, reference = _hdr_pair(rng, shape=(33, 33))
    assert compute("flip", test, reference).value == pytest.approx(
        compute("flip", test, reference, auto_exposure="flip").value, rel=1e-4)


def test_flip_ignores_float_noise_on_a_black_background(rng):
    """The reason for the "lit" default: FLIP's own +24 stops make 1e-6 of noise on black pixels an error."""
    reference = _on_black(rng.uniform(0.05, 0.6, (24, 24, 3)), 40)
    test = reference + 1e-6 * rng.uniform(0.0, 1.0, reference.shape)
    own = compute("flip", test, reference, auto_exposure="flip").value
    lit = compute("flip", test, reference).value
    assert lit < own / 10


def test_flip_exposure_count_is_bounded():
    luminance = np.full(1001, 1e-3, dtype=np.float32)
    luminance[0] = 1e5  # about 27 stops above the median
    assert metrics.lit_exposures(luminance, "aces", None)["numExposures"] == metrics.FLIP_MAX_EXPOSURES
    assert metrics.lit_exposures(luminance, "aces", 12)["numExposures"] == 12
    assert metrics.lit_exposures(np.full(9, 0.5, dtype=np.float32), "aces", None)["numExposures"] == 2


# --- monotonicity ---------------------------------------------------------------------------


def test_more_noise_is_worse(rng):
    reference = rng.uniform(0.05, 0.6, (32, 32, 3))
    noise = np.abs(rng.standard_normal(reference.shape))
    values = {name: [compute(name, reference + s * noise, reference).value for s in (0.01, 0.05, 0.2)]
              for name in NAMES}
    for name in LOWER_IS_BETTER:
        assert values[name][0] < values[name][1] < values[name][2], (name, values[name])
    assert values["psnr"][0] > values["psnr"][1] > values["psnr"][2], values["psnr"]


# --- non-finite pixels ----------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_test_pixel(name, bad, rng):
    test, reference = _hdr_pair(rng, shape=(10, 12))
    test[3, 4, 1] = bad
    kept = test.copy()
    result = compute(name, test, reference)
    assert math.isnan(result.value)
    assert result.error_map.shape == (10, 12)
    assert np.isnan(result.error_map[3, 4])
    others = np.ones((10, 12), bool)
    others[3, 4] = False
    assert np.isfinite(result.error_map[others]).all()
    np.testing.assert_array_equal(test, kept)  # the input is not changed


@pytest.mark.parametrize("name", NAMES)
def test_non_finite_reference_pixel(name, rng):
    test, reference = _hdr_pair(rng, shape=(10, 12))
    reference[0, 0, 2] = math.nan
    result = compute(name, test, reference)
    assert math.isnan(result.value)
    assert np.isnan(result.error_map[0, 0]) and np.isfinite(result.error_map).sum() == 10 * 12 - 1


@pytest.mark.parametrize("name", ["rel", "relmse", "smape"])
@pytest.mark.parametrize("epsilon", [0.0, -1.0, math.nan])
def test_bad_epsilon(name, epsilon):
    with pytest.raises(ValueError, match="epsilon"):
        compute(name, np.ones((1, 1, 3)), np.ones((1, 1, 3)), epsilon=epsilon)


def test_options_are_keyword_only():
    with pytest.raises(TypeError):
        metrics.mean_relative_error(np.ones((1, 1, 3)), np.ones((1, 1, 3)), 0.1)
    with pytest.raises(TypeError):
        compute("abs", np.ones((1, 1, 3)), np.ones((1, 1, 3)), epsilon=0.1)


def test_lit_exposure_options_are_the_exposures_flip_error_picks_itself():
    """The sampled metrics see every tile at the whole reference's exposures: the options must be what
    flip_error chooses for that reference, also where channels are negative (clipped to 0 for FLIP) or beyond
    float32's range (clipped to its largest value), which move the luminance FLIP's rule reads."""
    rng = np.random.default_rng(SEED)
    reference = rng.uniform(0.0, 2.0, (24, 32, 3))
    reference[:4, :, 1] = -1.5  # negative green on lit pixels lowers their luminance unless clipped
    reference[5, 5] = 1e39  # past float32: infinite unless clipped to its maximum
    test = reference * rng.uniform(0.9, 1.1, reference.shape)
    options = lit_exposure_options(reference)
    assert flip_error(test, reference, **options).value == flip_error(test, reference).value, (SEED, options)
    clipped = np.clip(reference, 0.0, float(np.finfo(np.float32).max))
    assert options == lit_exposure_options(clipped), "the clip is FLIP's own"
    assert np.isfinite(options["start_exposure"]) and options["num_exposures"] >= 2


def test_lit_exposure_options_in_row_blocks_are_the_whole_image_ones(monkeypatch):
    """lit_exposure_options takes the luminance row block by row block (float32, whole); a NaN pixel (black to
    FLIP) and a negative channel land in a block of their own, and the options are the one-pass ones."""
    rng = np.random.default_rng(SEED)
    reference = rng.uniform(0.0, 2.0, (23, 17, 3))
    reference[3, 4] = np.nan
    reference[11, :, 2] = -1.0
    whole = lit_exposure_options(reference)
    monkeypatch.setattr(harness.blocks, "BLOCK", 1)  # a row a block
    assert lit_exposure_options(reference) == whole, SEED
    test = reference * rng.uniform(0.9, 1.1, reference.shape)
    np.testing.assert_array_equal(flip_error(test, reference, **whole).error_map,
                                  flip_error(test, reference).error_map, err_msg=str(SEED))


@pytest.fixture
def flip_parameters(monkeypatch) -> list[dict]:
    """The ``parameters`` of every call flip_error makes to flip_evaluator, in order (the call still runs)."""
    seen, real = [], metrics.flip.evaluate

    def spy(reference32, test32, mode, **kwargs):
        seen.append(dict(kwargs["parameters"]))
        return real(reference32, test32, mode, **kwargs)

    monkeypatch.setattr(metrics.flip, "evaluate", spy)
    return seen


@pytest.mark.parametrize("seed", range(4))
def test_lit_exposure_options_are_the_exposures_flip_error_hands_flip_to_the_bit(flip_parameters, seed):
    """The options equal, to the bit, the exposures flip_error passes to flip_evaluator when it picks them
    itself: a luminance computed in float32 arithmetic (as FLIP's own) and a median of float32 values (an even
    count of lit pixels: the mean of the two middle ones, which float32 rounds). A float64 luminance differs
    in the last bits of the start or the stop."""
    rng = np.random.default_rng([SEED, seed])
    reference = rng.uniform(0.0, 2.0, (10, 12, 3))  # 120 pixels, all lit: an even count
    flip_error(reference, reference)
    options = lit_exposure_options(reference)
    assert {k: flip_parameters[0][k] for k in ("startExposure", "stopExposure", "numExposures")} == {
        "startExposure": options["start_exposure"], "stopExposure": options["stop_exposure"],
        "numExposures": options["num_exposures"]}, (SEED, seed)


def test_flip_keeps_a_given_exposure_count_with_the_exposures_it_picks(flip_parameters):
    """num_exposures alone: FLIP's range from the lit pixels, with the count given (not FLIP's own, 2 here)."""
    rng = np.random.default_rng([SEED, 34])
    reference = rng.uniform(0.0, 2.0, (10, 12, 3))
    flip_error(reference, reference, num_exposures=7)
    options = lit_exposure_options(reference)
    assert options["num_exposures"] != 7 and flip_parameters[0]["numExposures"] == 7, SEED
    assert flip_parameters[0]["startExposure"] == options["start_exposure"], SEED


def test_flips_luminance_is_computed_in_float32():
    """FLIP's linearRGBToLuminance works in float: the luminance of float32 RGB is float32 arithmetic, which the
    exposure choice reads (a float64 dot product rounds differently, so the exposures would not be FLIP's)."""
    r32 = np.random.default_rng([SEED, 35]).uniform(0.0, 2.0, (4, 5, 3)).astype(np.float32)
    luminance = metrics._luminance(r32)
    assert luminance.dtype == np.float32 and luminance.shape == (4, 5), SEED
    weights = np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
    np.testing.assert_allclose(luminance, (r32.astype(np.float64) * weights).sum(axis=2), rtol=1e-6)


def test_psnr_of_identical_images_is_infinite_and_of_unit_mse_zero():
    reference = np.full((2, 2, 3), 0.25)
    assert compute("psnr", reference.copy(), reference).value == math.inf
    white, black = np.ones((2, 2, 3)), np.zeros((2, 2, 3))  # encoded values 1 apart (to rounding): MSE 1
    assert compute("psnr", white, black).value == pytest.approx(0.0, abs=1e-12)


def test_srgb_encoding_clips_to_the_unit_range_then_applies_iec_61966_2_1():
    """PSNR and CIEDE2000 see linear values clipped to [0, 1] and sRGB-encoded (IEC 61966-2-1: 12.92 x up to
    0.0031308, else 1.055 x^(1/2.4) - 0.055): a negative channel is black, not 12.92 x < 0, and one above 1
    is white."""
    linear = np.array([-0.5, -1e-3, 0.0, 0.002, 0.2, 1.0, 7.0])
    closed_form = [0.0, 0.0, 0.0, 12.92 * 0.002, 1.055 * 0.2 ** (1 / 2.4) - 0.055, 1.0, 1.0]
    np.testing.assert_allclose(metrics._srgb_encoded(linear), closed_form, rtol=1e-12, atol=0)


def test_flip_lit_median_leaves_out_pixels_at_the_floor():
    """The median that ends FLIP's range is over the pixels brighter than FLIP_LIT_LUMINANCE, strictly: pixels
    exactly at the floor are unlit. Here 3 such pixels and 2 at luminance 0.25: the median is 0.25."""
    floor = metrics.FLIP_LIT_LUMINANCE
    luminance = np.array([floor, floor, floor, 0.25, 0.25], dtype=np.float32)
    x_max = metrics._flip_x_max("aces")
    stop = metrics.lit_exposures(luminance, "aces", None)["stopExposure"]
    assert stop == pytest.approx(math.log2(x_max / 0.25), rel=1e-12), (stop, math.log2(x_max / floor))


@pytest.mark.parametrize("name", ["abs", "rel", "rmse"])
def test_metrics_compute_in_float64_whatever_the_input_dtype(name):
    """float32 images (a custom render's, Mitsuba's) are promoted to float64 before any arithmetic: the value
    is the float64 closed form of the float32 values, to the last bit, not float32 arithmetic's."""
    rng = np.random.default_rng([SEED, 32])
    reference = rng.uniform(0.05, 1.0, (9, 11, 3)).astype(np.float32)
    test = (reference * rng.uniform(0.9, 1.1, reference.shape)).astype(np.float32)
    t, r = test.astype(np.float64), reference.astype(np.float64)
    closed = {"abs": np.abs(t - r).mean(),
              "rel": (np.abs(t - r) / np.maximum(np.abs(r), metrics.DEFAULT_EPSILON)).mean(),
              "rmse": np.sqrt(((t - r) ** 2).mean())}[name]
    assert compute(name, test, reference).value == float(closed), (SEED, name)


def test_flip_sees_a_non_finite_pixel_as_black():
    """A NaN pixel makes FLIP's value NaN and its own map pixel NaN; its neighbours, which FLIP's filters reach,
    see it as black (0) in both images, as they would a black pixel."""
    rng = np.random.default_rng([SEED, 33])
    reference = rng.uniform(0.05, 1.0, (24, 24, 3))
    test = reference * rng.uniform(0.9, 1.1, reference.shape)
    with_nan, with_black = test.copy(), test.copy()
    with_nan[12, 12, 1] = np.nan
    with_black[12, 12] = 0.0
    ref_black = reference.copy()
    ref_black[12, 12] = 0.0
    options = metrics.lit_exposure_options(reference)
    seen = flip_error(with_nan, reference, **options)
    black = flip_error(with_black, ref_black, **options)
    assert math.isnan(seen.value) and np.isnan(seen.error_map[12, 12]), SEED
    neighbours = np.ones((24, 24), dtype=bool)
    neighbours[12, 12] = False
    np.testing.assert_array_equal(seen.error_map[neighbours], black.error_map[neighbours], err_msg=str(SEED))


def test_an_unknown_metric_is_refused_naming_every_valid_one():
    with pytest.raises(ValueError) as error:
        validate_metric("mse")
    assert str(error.value) == "unknown metric 'mse'; valid metrics: " + ", ".join(METRICS)
    assert ", ".join(METRICS) == "abs, rel, relmse, smape, rmse, psnr, flip, ciede2000"


def test_flip_refuses_bad_options_word_for_word():
    """Each refusal names the option and what is valid."""
    image = np.full((8, 8, 3), 0.5)
    cases = [({"start_exposure": 0.0}, "flip: give both start_exposure and stop_exposure, or neither"),
             ({"tonemapper": "filmic"}, "flip: unknown tonemapper 'filmic'; valid tonemappers: ACES, Hable, Reinhard"),
             ({"auto_exposure": "mean"}, "flip: unknown auto_exposure 'mean'; valid: lit, flip"),
             ({"ppd": 0.0}, "flip: ppd must be finite and > 0, got 0.0"),
             ({"start_exposure": 1.0, "stop_exposure": 0.0},
              "flip: exposures must be finite with start <= stop, got 1.0 and 0.0")]
    for options, message in cases:
        with pytest.raises(ValueError) as error:
            flip_error(image, image, **options)
        assert str(error.value) == message, options


def test_flip_takes_the_edges_of_its_option_ranges():
    """ppd anywhere above 0 (a distant display: under one pixel per degree), and one exposure (start == stop)."""
    rng = np.random.default_rng([SEED, 34])
    reference = rng.uniform(0.05, 1.0, (16, 16, 3))
    test = reference * rng.uniform(0.9, 1.1, reference.shape)
    assert 0.0 < flip_error(test, reference, ppd=0.5).value < 1.0, SEED
    assert 0.0 < flip_error(test, reference, start_exposure=0.0, stop_exposure=0.0).value < 1.0, SEED

