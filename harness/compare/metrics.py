"""A registry of image metrics: small pure functions of two linear RGB images.

Every metric takes ``test`` and ``reference``, linear RGB arrays of shape
(H, W, 3) (promoted to float64), and keyword-only options, and returns a
:class:`MetricResult`: the scalar ``value`` and, where the metric has one, an
(H, W) float64 ``error_map``. :data:`METRICS` holds them by name, in a fixed
order; :func:`compute` runs one by name and :func:`validate_metric` checks a
name (an unknown one is a ``ValueError`` listing the valid names).

Non-finite pixels are never averaged away. A pixel is *bad* when any channel
of ``test`` or of ``reference`` is NaN or infinite. With any bad pixel the
metric's ``value`` is NaN and its ``error_map`` is NaN at every bad pixel. The
rest of the map is computed with the bad pixels replaced by black (for FLIP,
whose filters reach across pixels, the neighbours of a bad pixel see black).

The metrics, in registry order:

``abs``
    mean ``|t - r|`` over pixels and channels; map: max over channels.
``rel``
    mean ``|t - r| / max(|r|, epsilon)``; map: max over channels.
``relmse``
    relative MSE, mean ``(t - r)^2 / (r^2 + epsilon)`` (the relative MSE of
    Rousselle et al. and of Mitsuba/pbrt-style comparisons); map: mean over
    channels, so ``value`` is the mean of the map.
``smape``
    symmetric mean absolute percentage error,
    mean ``2 |t - r| / (|t| + |r| + epsilon)``, in [0, 2); map: mean over channels.
``rmse``
    ``sqrt(mean((t - r)^2))``; map: per-pixel squared error, mean over channels,
    so ``value == sqrt(mean(map))``.
``psnr``
    ``10 log10(1 / MSE)`` dB on sRGB-encoded values clipped to [0, 1], peak 1;
    ``inf`` for identical encoded images; map: per-pixel squared error of the
    encoded values, mean over channels.
``flip``
    NVIDIA FLIP in HDR mode (``flip-evaluator``); value: mean FLIP in [0, 1];
    map: the FLIP error map. Its exposure range comes from the reference's lit
    pixels (:data:`FLIP_AUTO_EXPOSURE`, see :func:`flip_error`).
``ciede2000``
    CIEDE2000 colour difference of the sRGB-encoded values clipped to [0, 1],
    in CIE Lab under D65; value: mean; map: per-pixel delta E.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import flip_evaluator as flip
import numpy as np
from threadpoolctl import threadpool_limits

from harness.blocks import blocks

with warnings.catch_warnings():
    # colour-science warns at import that SciPy is absent; the functions used here do not need it.
    warnings.simplefilter("ignore")
    import colour

DEFAULT_EPSILON = 1e-2
"""Default floor of the relative metrics' denominators, so black pixels do not explode them
(the same value as ``harness.compare.images.RELATIVE_EPSILON``)."""

FLIP_TONEMAPPERS = ("ACES", "Hable", "Reinhard")
"""The tone mappers HDR-FLIP knows."""

FLIP_MIN_REFERENCE_LUMINANCE = 2.0 * float(np.finfo(np.float32).eps)
"""HDR-FLIP's automatic exposure range is ``log2(x / Y_max)`` to ``log2(x / max(Y_median, 2^-23))``;
with ``Y_max`` below 2^-23 the range is reversed and the native library calls ``exit()``, taking the
Python process with it. A reference darker than this (with a margin of 2) needs explicit exposures."""

FLIP_AUTO_EXPOSURES = ("lit", "flip")
"""How :func:`flip_error` picks its exposure range when none is given: from the lit pixels, or FLIP's own."""
FLIP_AUTO_EXPOSURE = "lit"
"""The default. FLIP's own range (paper section 2.1) runs from the exposure that maps the brightest
luminance to the tone mapper's 0.85 to the one that does so for the median luminance: the median pixel, the
typical content, is then seen bright. On a scene with a black background the median pixel is background:
FLIP floors it at 2^-23 and the ladder runs to about +24 stops, 22 exposures. Those add nothing about the
content (at +20 stops every lit pixel is white) and make float noise on black pixels weigh heavily, and each
exposure is a full LDR-FLIP: they were 0.25 to 0.35 s a scene, most of a scene's ``compare`` stage. "lit"
takes the median over the lit pixels (luminance above :data:`FLIP_LIT_LUMINANCE`), the typical content
again; on the shipped scenes that is at most 2.2 stops, 2 or 3 exposures. Where at least half the pixels
are lit the two medians are close."""
FLIP_LIT_LUMINANCE = 2.0**-23
"""A pixel is lit above this luminance: FLIP's own floor for the median."""
FLIP_MAX_EXPOSURES = 8
"""At most this many exposures when :func:`flip_error` chooses them (FLIP's rule: one per stop of range,
at least 2): a reference with a few very bright pixels gets coarser steps over the same range, not a
longer ladder."""

FLIP_THREADS = 1
"""OpenMP threads for a FLIP call. The images here are small (at most tens of thousands of pixels), and
FLIP's OpenMP threads cost more than they save: measured on the 2-core machine, a call on a 200 x 150
reference took 0.07 s with one thread against 0.19 to 0.27 s with the default two (the threads spin while
the other core is busy)."""

_SRGB = colour.RGB_COLOURSPACES["sRGB"]


@dataclass(frozen=True)
class MetricResult:
    value: float
    """The metric over the whole image; NaN when any pixel is not finite."""
    error_map: np.ndarray | None
    """(H, W) float64 per-pixel error, NaN at non-finite pixels; None for a metric without a map."""


@dataclass(frozen=True)
class Metric:
    name: str
    function: Callable[..., MetricResult]
    higher_is_better: bool
    unit: str
    summary: str

    def __call__(self, test: np.ndarray, reference: np.ndarray, **options) -> MetricResult:
        return self.function(test, reference, **options)


# --- shared plumbing ---------------------------------------------------------------------------


def _prepare(test: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both images as float64 (H, W, 3) with bad pixels set to black, and the (H, W) bad mask."""
    t = np.asarray(test, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    if t.shape != r.shape:
        raise ValueError(f"image shapes differ: test {t.shape} vs reference {r.shape}")
    if t.ndim != 3 or t.shape[2] != 3:
        raise ValueError(f"images must be (H, W, 3) linear RGB, got test {t.shape} and reference {r.shape}")
    bad = ~(np.isfinite(t).all(axis=2) & np.isfinite(r).all(axis=2))
    if bad.any():
        t = np.where(bad[..., None], 0.0, t)
        r = np.where(bad[..., None], 0.0, r)
    return t, r, bad


def _result(value: float, error_map: np.ndarray | None, bad: np.ndarray) -> MetricResult:
    """NaN value and NaN map pixels where the inputs were not finite."""
    if error_map is not None:
        error_map = np.array(error_map, dtype=np.float64)
    if bad.any():
        value = math.nan
        if error_map is not None:
            error_map[bad] = np.nan
    return MetricResult(float(value), error_map)


def _check_epsilon(epsilon: float) -> float:
    epsilon = float(epsilon)
    if not (math.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon must be finite and > 0, got {epsilon}")
    return epsilon


def _srgb_encoded(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding of linear values clipped to [0, 1]."""
    return np.asarray(colour.cctf_encoding(np.clip(linear, 0.0, 1.0), function="sRGB"), dtype=np.float64)


# --- the metrics -------------------------------------------------------------------------------


def mean_absolute_error(test: np.ndarray, reference: np.ndarray) -> MetricResult:
    """Mean ``|t - r|`` over pixels and channels; map: largest channel error per pixel."""
    t, r, bad = _prepare(test, reference)
    diff = np.abs(t - r)
    return _result(diff.mean(), diff.max(axis=2), bad)


def mean_relative_error(test: np.ndarray, reference: np.ndarray, *, epsilon: float = DEFAULT_EPSILON) -> MetricResult:
    """Mean ``|t - r| / max(|r|, epsilon)`` over pixels and channels; map: largest channel per pixel."""
    epsilon = _check_epsilon(epsilon)
    t, r, bad = _prepare(test, reference)
    rel = np.abs(t - r) / np.maximum(np.abs(r), epsilon)
    return _result(rel.mean(), rel.max(axis=2), bad)


def relative_mse(test: np.ndarray, reference: np.ndarray, *, epsilon: float = DEFAULT_EPSILON) -> MetricResult:
    """Relative MSE: mean ``(t - r)^2 / (r^2 + epsilon)``; map: mean over channels."""
    epsilon = _check_epsilon(epsilon)
    t, r, bad = _prepare(test, reference)
    per_pixel = ((t - r) ** 2 / (r * r + epsilon)).mean(axis=2)
    return _result(per_pixel.mean(), per_pixel, bad)


def symmetric_mape(test: np.ndarray, reference: np.ndarray, *, epsilon: float = DEFAULT_EPSILON) -> MetricResult:
    """Symmetric mean absolute percentage error, ``mean(2 |t - r| / (|t| + |r| + epsilon))``,
    in [0, 2) (a fraction, not per cent); map: mean over channels."""
    epsilon = _check_epsilon(epsilon)
    t, r, bad = _prepare(test, reference)
    per_pixel = (2.0 * np.abs(t - r) / (np.abs(t) + np.abs(r) + epsilon)).mean(axis=2)
    return _result(per_pixel.mean(), per_pixel, bad)


def root_mean_squared_error(test: np.ndarray, reference: np.ndarray) -> MetricResult:
    """``sqrt(mean((t - r)^2))`` over pixels and channels; map: per-pixel squared error
    (mean over channels), so the value is ``sqrt(mean(map))``."""
    t, r, bad = _prepare(test, reference)
    per_pixel = ((t - r) ** 2).mean(axis=2)
    return _result(math.sqrt(per_pixel.mean()), per_pixel, bad)


def peak_signal_noise_ratio(test: np.ndarray, reference: np.ndarray) -> MetricResult:
    """PSNR in dB, ``10 log10(1 / MSE)``, of the sRGB-encoded images clipped to [0, 1] (peak 1);
    ``inf`` when the encoded images are identical. Map: per-pixel squared error of the encoded
    values (mean over channels)."""
    t, r, bad = _prepare(test, reference)
    per_pixel = ((_srgb_encoded(t) - _srgb_encoded(r)) ** 2).mean(axis=2)
    mse = per_pixel.mean()
    value = math.inf if mse == 0 else 10.0 * math.log10(1.0 / mse)
    return _result(value, per_pixel, bad)


def flip_error(test: np.ndarray, reference: np.ndarray, *, ppd: float | None = None,
               start_exposure: float | None = None, stop_exposure: float | None = None,
               num_exposures: int | None = None, tonemapper: str = "ACES",
               auto_exposure: str = FLIP_AUTO_EXPOSURE) -> MetricResult:
    """NVIDIA FLIP in HDR mode: value the mean FLIP error in [0, 1], map the per-pixel FLIP error.

    Calls ``flip_evaluator.evaluate(reference, test, "HDR", applyMagma=False)``, which takes linear
    RGB, non-negative, float32 C-contiguous (H, W, 3); negative values are clipped to 0 for it. Options
    (None: the default below): ``ppd`` pixels per degree (FLIP: 67); ``start_exposure`` and
    ``stop_exposure`` in stops, both or neither; ``num_exposures`` >= 2 (FLIP: ``max(2, ceil(stop -
    start))``); ``tonemapper``, one of ACES (default), Hable, Reinhard.

    Without exposures, ``auto_exposure`` picks the range: "lit" (the default, :data:`FLIP_AUTO_EXPOSURE`
    says why) FLIP's rule on the reference's lit pixels, from the largest luminance to their median, with
    FLIP's exposure count bounded by :data:`FLIP_MAX_EXPOSURES`; "flip" FLIP's own (largest and median
    luminance of all pixels, paper section 2.1), which for a mostly black reference reaches about +24
    stops, so tiny errors on black pixels weigh heavily.

    The automatic exposure range needs a reference that is not (nearly) black: below a luminance of
    2^-22 everywhere this raises ``ValueError`` unless both exposures are given (the native library
    would otherwise exit the process).
    """
    parameters: dict[str, float | int | str] = {}
    if ppd is not None:
        ppd = float(ppd)
        if not (math.isfinite(ppd) and ppd > 0):
            raise ValueError(f"flip: ppd must be finite and > 0, got {ppd}")
        parameters["ppd"] = ppd
    if (start_exposure is None) != (stop_exposure is None):
        raise ValueError("flip: give both start_exposure and stop_exposure, or neither")
    if start_exposure is not None:
        start, stop = float(start_exposure), float(stop_exposure)
        if not (math.isfinite(start) and math.isfinite(stop) and start <= stop):
            raise ValueError(f"flip: exposures must be finite with start <= stop, got {start} and {stop}")
        parameters["startExposure"], parameters["stopExposure"] = start, stop
    if num_exposures is not None:
        if int(num_exposures) != num_exposures or num_exposures < 2:
            raise ValueError(f"flip: num_exposures must be an integer >= 2, got {num_exposures}")
        parameters["numExposures"] = int(num_exposures)
    by_lower = {name.lower(): name for name in FLIP_TONEMAPPERS}
    if str(tonemapper).lower() not in by_lower:
        raise ValueError(f"flip: unknown tonemapper {tonemapper!r}; valid tonemappers: {', '.join(FLIP_TONEMAPPERS)}")
    parameters["tonemapper"] = str(tonemapper).lower()
    if auto_exposure not in FLIP_AUTO_EXPOSURES:
        raise ValueError(f"flip: unknown auto_exposure {auto_exposure!r}; valid: {', '.join(FLIP_AUTO_EXPOSURES)}")

    t, r, bad = _prepare(test, reference)
    big = float(np.finfo(np.float32).max)
    t32 = np.ascontiguousarray(np.clip(t, 0.0, big), dtype=np.float32)
    r32 = np.ascontiguousarray(np.clip(r, 0.0, big), dtype=np.float32)
    if start_exposure is None:
        luminance = _checked_lit(_luminance(r32))
        if auto_exposure == "lit":
            parameters.update(lit_exposures(luminance, parameters["tonemapper"], num_exposures))
    with threadpool_limits(limits=FLIP_THREADS, user_api="openmp"):
        error_map, mean, _ = flip.evaluate(r32, t32, "HDR", applyMagma=False, parameters=parameters)
    return _result(mean, np.asarray(error_map, dtype=np.float64)[..., 0], bad)


def _luminance(r32: np.ndarray) -> np.ndarray:
    """FLIP's luminance (its ``linearRGBToLuminance``) of float32 linear RGB, per pixel."""
    return r32 @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)


def _checked_lit(luminance: np.ndarray) -> np.ndarray:
    """``luminance``; ``ValueError`` where it is (nearly) black, for which FLIP cannot choose its exposures (and
    its native library would exit)."""
    y_max = float(luminance.max(initial=0.0))
    if not y_max >= FLIP_MIN_REFERENCE_LUMINANCE:
        raise ValueError(
            f"flip: the reference is (nearly) black (largest luminance {y_max:.3g} < "
            f"{FLIP_MIN_REFERENCE_LUMINANCE:.3g}), so FLIP cannot choose its exposure range; "
            "pass start_exposure and stop_exposure")
    return luminance


def lit_exposure_options(reference: np.ndarray, tonemapper: str = "aces") -> dict[str, float | int]:
    """The exposures :func:`flip_error` chooses by itself for ``reference`` ("lit"), as its keyword options:
    so that parts of an image (:mod:`harness.compare.sampled`) are seen at the whole image's exposures.
    ``ValueError`` for a (nearly) black reference. The luminance is computed in row blocks (per pixel, the
    same bits as :func:`flip_error`'s whole-image pass), so only it, float32, is whole."""
    return exposure_options(lit_luminance(reference), tonemapper)


def lit_luminance(reference: np.ndarray) -> np.ndarray:
    """(H, W) float32: the luminance :func:`flip_error` sees of ``reference`` (H, W, 3), per pixel (so rows of
    an image give those rows of the whole image's), computed in row blocks."""
    reference = np.asarray(reference)
    _prepare(reference[:0], reference[:0])  # its shape checks, on no pixels
    luminance = np.empty(reference.shape[:2], dtype=np.float32)
    for rows in blocks(reference.shape[0], per_item=reference.shape[1]):
        _, r, _ = _prepare(reference[rows], reference[rows])
        luminance[rows] = _luminance(np.ascontiguousarray(np.clip(r, 0.0, float(np.finfo(np.float32).max)),
                                                          dtype=np.float32))
    return luminance


def exposure_options(luminance: np.ndarray, tonemapper: str = "aces") -> dict[str, float | int]:
    """:func:`lit_exposure_options` from the whole reference's :func:`lit_luminance`."""
    chosen = lit_exposures(_checked_lit(luminance), tonemapper.lower(), None)
    return {"start_exposure": chosen["startExposure"], "stop_exposure": chosen["stopExposure"],
            "num_exposures": chosen["numExposures"]}


def lit_exposures(luminance: np.ndarray, tonemapper: str, num_exposures: int | None) -> dict[str, float | int]:
    """FLIP's exposure range and count (paper section 2.1) with the median taken over the lit pixels:
    start ``log2(x_max / Y_max)``, stop ``log2(x_max / median(Y > FLIP_LIT_LUMINANCE))``, ``x_max`` the
    tone mapper's input that it maps to 0.85; ``max(2, ceil(stop - start))`` exposures, at most
    :data:`FLIP_MAX_EXPOSURES`, unless ``num_exposures`` is given."""
    x_max = _flip_x_max(tonemapper)
    lit = luminance[luminance > FLIP_LIT_LUMINANCE]
    start = math.log2(x_max / float(luminance.max()))
    stop = math.log2(x_max / float(np.median(lit)))
    count = num_exposures or min(max(2, math.ceil(stop - start)), FLIP_MAX_EXPOSURES)
    return {"startExposure": start, "stopExposure": stop, "numExposures": int(count)}


_FLIP_TONE_CURVES = {
    "aces": (0.6 * 0.6 * 2.51, 0.6 * 0.03, 0.0, 0.6 * 0.6 * 2.43, 0.6 * 0.59, 0.14),
    "hable": (0.231683, 0.013791, 0.0, 0.18, 0.3, 0.018),
    "reinhard": (1.0, 0.0, 0.0, 1.0, 1.0, 0.0),
}
"""The tone curves FLIP uses, ``y = (a x^2 + b x + c) / (d x^2 + e x + f)`` as (a, b, c, d, e, f): the
published ones (Narkowicz's ACES fit, with FLIP's exposure scale of 0.6; Hable's filmic curve; Reinhard's
``x / (1 + x)``) in the form FLIP's paper and ``flip.h`` write them; tests/test_metrics.py checks the exposures
they give against the library's own."""


def _flip_x_max(tonemapper: str) -> float:
    """The luminance that FLIP's ``tonemapper`` maps to 0.85, as FLIP computes it: the larger root of
    ``(a - 0.85 d) x^2 + (b - 0.85 e) x + (c - 0.85 f) = 0``. (Asking the library, one FLIP call on a probe,
    would cost a whole call: about 0.2 s on a busy two-core machine.)"""
    a, b, c, d, e, f = _FLIP_TONE_CURVES[tonemapper]
    qa, qb, qc = a - 0.85 * d, b - 0.85 * e, c - 0.85 * f
    return (-qb + math.sqrt(qb * qb - 4.0 * qa * qc)) / (2.0 * qa)


def ciede2000(test: np.ndarray, reference: np.ndarray) -> MetricResult:
    """CIEDE2000 colour difference of the sRGB-encoded images clipped to [0, 1], in CIE Lab
    under D65 (sRGB's whitepoint); value: mean delta E, map: per-pixel delta E."""
    t, r, bad = _prepare(test, reference)
    lab_test = _lab(_srgb_encoded(t))
    lab_ref = _lab(_srgb_encoded(r))
    delta = np.asarray(colour.delta_E(lab_ref, lab_test, method="CIE 2000"), dtype=np.float64)
    return _result(delta.mean(), delta, bad)


def _lab(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded RGB -> CIE XYZ (decoding applied) -> CIE Lab, both under sRGB's D65 whitepoint.
    (``colour.convert`` would need NetworkX, which this project does not install.)"""
    xyz = colour.sRGB_to_XYZ(encoded, illuminant=_SRGB.whitepoint)
    return colour.XYZ_to_Lab(xyz, illuminant=_SRGB.whitepoint)


# --- the registry ------------------------------------------------------------------------------

METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric("abs", mean_absolute_error, False, "", "mean absolute error over pixels and channels"),
        Metric("rel", mean_relative_error, False, "", "mean relative error |t - r| / max(|r|, epsilon)"),
        Metric("relmse", relative_mse, False, "", "relative MSE, mean (t - r)^2 / (r^2 + epsilon)"),
        Metric("smape", symmetric_mape, False, "",
               "symmetric mean absolute percentage error, mean 2|t - r| / (|t| + |r| + epsilon)"),
        Metric("rmse", root_mean_squared_error, False, "", "root mean squared error over pixels and channels"),
        Metric("psnr", peak_signal_noise_ratio, True, "dB", "PSNR of the sRGB-encoded images clipped to [0, 1]"),
        Metric("flip", flip_error, False, "", "mean NVIDIA FLIP error, HDR mode"),
        Metric("ciede2000", ciede2000, False, "",
               "mean CIEDE2000 colour difference of the sRGB-encoded images clipped to [0, 1]"),
    )
}
"""Every metric by name, in this order: abs, rel, relmse, smape, rmse, psnr, flip, ciede2000."""


def validate_metric(name: str) -> str:
    """The registry name for ``name`` (case-insensitive); ``ValueError`` listing the valid names otherwise."""
    if not isinstance(name, str) or name.lower() not in METRICS:
        raise ValueError(f"unknown metric {name!r}; valid metrics: {', '.join(METRICS)}")
    return name.lower()


def compute(name: str, test: np.ndarray, reference: np.ndarray, **options) -> MetricResult:
    """Run the metric ``name`` on ``test`` against ``reference`` with its keyword ``options``."""
    return METRICS[validate_metric(name)](test, reference, **options)
