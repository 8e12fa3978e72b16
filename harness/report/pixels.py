"""Per-pixel verdicts and the worst pixels of a scene, for its page: read from the judge's own per-ray and
per-pixel results in a :class:`~harness.results.SceneResult`'s maps, never judged again.

A pixel fails where any of the tests that look at it one by one fails (:data:`CRITERIA`): its primary ray is
wrong (the hit stage), its radiance is over the per-pixel tolerance (the shading stage: ``|custom - Mitsuba|
> pixel_abs_tol + pixel_rel_tol |Mitsuba|`` in some channel, as :mod:`harness.compare.images` decides), its
z-test fails (a Monte Carlo scene), its ``t`` is further from the exact root than ``t_rel_err_max``, its normal
further from the exact one than ``normal_err_max_rad``, or a shadow or secondary ray traced for it is wrong.
The page's inspector shows these bits (:func:`verdict_bits`), and the list of the worst pixels
(:func:`worst_pixels`) ranks the same tests, each as its value over its limit.

Checks over the whole image (the 99th percentile of the ``t`` error, the share of failing pixels) are not a
pixel's verdict: a pixel under every limit passes though the scene may fail its p99 check.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from harness.compare.hits import BOTH_WRONG, CUSTOM_WRONG, REFERENCE_WRONG
from harness.records import LABELS
from harness.blocks import blocks

CRITERIA = ("primary", "radiance", "t", "normal", "shadow", "secondary")
"""The per-pixel tests, in the order the worst list ranks failures of equal size; bit ``k`` of a pixel's
verdict is set where test ``k`` fails (:func:`verdict_bits`)."""
BITS = {name: 1 << k for k, name in enumerate(CRITERIA)}
PER_CRITERION = 8
"""Pixels each test contributes to the worst list at most, so that one test's thousand failing pixels do not
hide another's single one."""
SPREAD_PX = 3
"""Two entries of one test in the worst list lie more than this many pixels apart (each way): a failing
region shows once, by its worst pixel, and the list moves on to the next region."""
WORST_MAX = 30
"""Entries of the worst list: a page's worth; the bits and the error maps cover every pixel."""


TOP_ROWS = PER_CRITERION * len(CRITERIA) + (PER_CRITERION - 1) * ((2 * SPREAD_PX + 1) ** 2 - 1)
"""Pixels of each test kept in rank order (:class:`Measure`), enough for its worst-list picks whatever the
image: the list skips a pixel another test listed (at most ``PER_CRITERION`` each of the others) or one
within ``SPREAD_PX`` of a pick of its own (at most 48 around each of the first ``PER_CRITERION - 1``), so its
``PER_CRITERION`` picks are among its first 384."""


class Measure(NamedTuple):
    """One test of :data:`CRITERIA` over a scene's pixels (flattened, row-major)."""

    fails: np.ndarray
    """(size,) bool: the judge failed the pixel on this test."""
    rows: np.ndarray
    """The pixels ranked for the worst list: those the test applies to or fails, largest value over the limit
    first (NaN last), ties in row-major order; the first :data:`TOP_ROWS` of them."""
    ratio: np.ndarray
    """The value over the limit at ``rows`` (inf for a wrong ray; NaN where a failing pixel has no value)."""


def _flat(values, size: int) -> np.ndarray | None:
    return None if values is None or np.size(values) != size else np.asarray(values).reshape(size)


def radiance_ratio(custom: np.ndarray, reference: np.ndarray, abs_tol: float, rel_tol: float) -> np.ndarray:
    """Per pixel, the largest channel's ``|custom - Mitsuba| / (abs_tol + rel_tol |Mitsuba|)``: over 1 is over
    the per-pixel tolerance (inf where the custom value is not finite)."""
    c, r = np.asarray(custom, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ratio = (np.abs(c - r) / (abs_tol + rel_tol * np.abs(r))).max(axis=-1)
    return np.where(np.isfinite(c).all(axis=-1), ratio, np.inf)


def _ratios(maps: dict, thresholds: dict, size: int, counts: dict, rows: slice) -> dict[str, tuple]:
    """:func:`measures` of the pixels ``rows``: per test, ``(fails, ratio)`` of each of them."""
    def flat(key: str) -> np.ndarray | None:
        values = _flat(maps.get(key), size)
        return None if values is None else values[rows]

    out = {}
    ray_class = flat("ray_class")
    wrong = np.isin(ray_class, (CUSTOM_WRONG, BOTH_WRONG))
    out["primary"] = (wrong, np.where(wrong, np.inf, np.nan))
    over = flat("over_tolerance")
    if over is not None and maps.get("custom") is not None:
        custom, reference = (np.reshape(maps[key], (size, 3))[rows] for key in ("custom", "reference"))
        ratio = radiance_ratio(custom, reference, thresholds["pixel_abs_tol"], thresholds["pixel_rel_tol"])
        # Pixels whose hits differ, or whose Mitsuba hit is wrong, are not judged on radiance (images.py).
        judged = over | ((flat("custom_index") == flat("reference_index")) & (ray_class != REFERENCE_WRONG))
        out["radiance"] = (over, np.where(judged, ratio, np.nan))
    elif maps.get("p_value") is not None:
        p = np.asarray(flat("p_value"), dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # p = 0 or tiny: inf
            out["radiance"] = (p < maps["alpha_pixel"], maps["alpha_pixel"] / p)
    same = (flat("custom_index") == flat("exact_index")) & (flat("exact_index") >= 0)
    t_ratio = np.where(same, flat("t_rel_err") / thresholds["t_rel_err_max"], np.nan)
    with np.errstate(invalid="ignore"):
        out["t"] = (~(t_ratio <= 1) & same, t_ratio)
    normal = flat("normal_err")
    if normal is not None:
        n_ratio = normal / thresholds["normal_err_max_rad"]
        with np.errstate(invalid="ignore"):
            out["normal"] = (~(n_ratio <= 1) & ~np.isnan(normal), n_ratio)
    for kind in ("shadow", "secondary"):
        if counts.get(kind) is not None:
            bad = counts[kind]["wrong"][rows] > 0
            out[kind] = (bad, np.where(bad, np.inf, np.nan))
    return out


def measures(maps: dict, thresholds: dict, size: int, counts: dict | None = None) -> dict[str, Measure]:
    """Per test of :data:`CRITERIA` that this scene has, its :class:`Measure`: whether the judge failed each
    pixel on it, and its pixels ranked by value over the limit (inf for a wrong ray; NaN where the test does
    not apply to the pixel). ``counts``: :func:`traced_counts` per kind, where the caller has them.

    Computed a block of pixels at a time (:mod:`harness.blocks`), each block's :data:`TOP_ROWS` ranked
    pixels kept, then ranked together: the float64 values over the limit are a block's, not one image each
    per test."""
    if counts is None:
        counts = {kind: traced_counts(maps, kind, size) for kind in ("shadow", "secondary")}
    fails: dict[str, np.ndarray] = {}
    ranked: dict[str, list] = {}
    for rows in blocks(size, per_item=3):  # a block of RGB values: radiance_ratio's temporaries are of those
        for name, (failed, ratio) in _ratios(maps, thresholds, size, counts, rows).items():
            fails.setdefault(name, np.zeros(size, dtype=bool))[rows] = failed
            top = _top(ratio, failed)
            ranked.setdefault(name, []).append((top + rows.start, ratio[top]))
    out = {}
    for name, parts in ranked.items():
        rows, ratio = (np.concatenate(values) for values in zip(*parts))
        top = _top(ratio, np.ones(len(ratio), dtype=bool))
        out[name] = Measure(fails[name], rows[top], ratio[top])
    return out


def _top(ratio: np.ndarray, candidate: np.ndarray) -> np.ndarray:
    """Indices of the first :data:`TOP_ROWS` of the entries that are finite or ``candidate``, ranked by
    ``ratio``, largest first (NaN as -inf), ties in index order: what a stable sort of them all would give,
    without sorting them all."""
    ranks = np.where(np.isnan(ratio), -np.inf, ratio)
    rows = np.flatnonzero(np.isfinite(ratio) | candidate)
    values = ranks[rows]
    if len(rows) > TOP_ROWS:
        keep = _first_largest(values, TOP_ROWS)
        rows, values = rows[keep], values[keep]
    return rows[np.argsort(-values, kind="stable")]


def _first_largest(values: np.ndarray, k: int) -> np.ndarray:
    """The ascending indices of the ``k`` (< ``len(values)``) entries that a stable sort of ``values``, largest
    first, puts first: those above the k-th largest value, then the first of those equal to it."""
    # A floor under the k-th largest value: the k-th largest of the maxima of about 2k chunks (k of those
    # maxima are values at least as large). np.partition sees only what is above it: it is slow (15x) on
    # values that are mostly one number, as an error map's exact zeros are.
    maxima = np.maximum.reduceat(values, np.arange(0, len(values), -(-len(values) // (2 * k))))
    floor = np.partition(maxima, len(maxima) - k)[len(maxima) - k]
    above = values[values > floor]
    last = floor if len(above) < k else np.partition(above, len(above) - k)[len(above) - k]
    over = values > last
    tied = np.flatnonzero(values == last)[:k - np.count_nonzero(over)]
    return np.sort(np.concatenate([np.flatnonzero(over), tied]))


def traced_counts(maps: dict, kind: str, size: int) -> dict[str, np.ndarray] | None:
    """Per pixel, how many ``kind`` rays were traced for it, how many the judge found wrong and how many the
    entrant found blocked (``{"rays", "wrong", "blocked"}``: uint8 while every count fits, a byte a pixel, as
    a pixel has at most one such ray per light or bounce; int32 past that, fewer than 2^31 rays); None where
    the scene traced none of that kind."""
    traced = maps.get("traced", {}).get(kind)
    if traced is None:
        return None
    rays = traced["pixels"]
    pixel = rays["pixel"]
    known = (pixel >= 0) & (pixel < size)

    def count(where: np.ndarray) -> np.ndarray:
        # A block of rays at a time, each counted over the pixels it spans: rays are traced in pixel order, so
        # the counts' int64 temporary is a block's, not the image's (and the sum is the same in any order).
        counts = np.zeros(size, dtype=np.uint8)
        for block in blocks(len(pixel)):
            chosen = pixel[block][where[block]]
            if chosen.size:
                low = int(chosen.min())
                added = np.bincount(chosen - low)
                span = counts[low:int(chosen.max()) + 1]
                if counts.dtype == np.uint8 and int((span + added).max()) > np.iinfo(np.uint8).max:
                    counts = counts.astype(np.int32)
                    span = counts[low:int(chosen.max()) + 1]
                span += added.astype(counts.dtype)
        return counts

    return {"rays": count(known), "wrong": count(known & np.asarray(rays["wrong"], dtype=bool)),
            "blocked": count(known & np.asarray(rays["blocked"], dtype=bool))}


def verdict_bits(tests: dict[str, Measure], size: int) -> np.ndarray:
    """(size,) uint8: bit :data:`BITS` ``[test]`` set where the pixel fails that test."""
    bits = np.zeros(size, dtype=np.uint8)
    for name, measure in tests.items():
        bits[measure.fails] |= BITS[name]
    return bits


def worst_pixels(maps: dict, thresholds: dict, tests: dict[str, Measure], width: int) -> list[dict]:
    """The pixels to look at first: for each test, its :data:`PER_CRITERION` largest values over their limit
    (wrong rays first), no two within :data:`SPREAD_PX` of each other, one entry per pixel (the tests that
    fail there too listed with it); failing pixels before passing ones (the nearest misses), each group by
    value over limit; at most :data:`WORST_MAX`. Each entry: ``x``, ``y``, ``test`` (the test it ranks by),
    ``test_passed``, ``ratio`` (its value / limit, None for a wrong ray), ``text``, ``also`` (the other tests
    that fail there) and ``passed`` (the pixel's verdict: no test fails there)."""
    names = sorted(tests, key=lambda n: (not np.any(tests[n].fails), CRITERIA.index(n)))
    entries: dict[int, dict] = {}
    for name in names:
        fails, rows, ratio = tests[name]
        chosen: list[tuple[int, int]] = []
        for i, value in zip(rows.tolist(), ratio.tolist()):
            if len(chosen) == PER_CRITERION:
                break
            y, x = divmod(i, width)
            if i in entries or any(max(abs(x - cx), abs(y - cy)) <= SPREAD_PX for cx, cy in chosen):
                continue
            chosen.append((x, y))
            entries[i] = {"x": x, "y": y, "test": name, "test_passed": not bool(fails[i]),
                          "ratio": None if math.isinf(value) and bool(fails[i]) else value,
                          "text": describe(name, i, maps, thresholds, value),
                          "rank": -math.inf if math.isnan(value) else value}
    for i, entry in entries.items():
        entry["also"] = [n for n in CRITERIA if n in tests and n != entry["test"] and bool(tests[n].fails[i])]
        entry["passed"] = entry["test_passed"] and not entry["also"]  # the pixel's verdict: every test passes
    ordered = sorted(entries.values(), key=lambda e: (e["passed"], e["test_passed"], -e.pop("rank"),
                                                      CRITERIA.index(e["test"])))
    return ordered[:WORST_MAX]


def describe(test: str, i: int, maps: dict, thresholds: dict, ratio: float) -> str:
    """One phrase for pixel ``i``'s value on ``test``."""
    if test == "primary":
        return f"primary ray: {LABELS[int(np.asarray(maps['custom_label']).reshape(-1)[i])]}"
    if test in ("shadow", "secondary"):
        rays = maps["traced"][test]["pixels"]
        here = rays["pixel"] == i
        wrong = [r for r in maps["traced"][test]["wrong_rays"] if r["pixel"] == i]
        what = f": {wrong[0]['label']}" if wrong else ""
        return (f"{np.count_nonzero(np.asarray(rays['wrong'], dtype=bool)[here])} of {np.count_nonzero(here)} "
                f"{test} rays wrong{what}")
    if test == "radiance" and maps.get("p_value") is not None:
        p = float(np.asarray(maps["p_value"]).reshape(-1)[i])
        side = "below" if ratio > 1 else "above"
        return f"z-test p = {number(p)}, {side} alpha_pixel = {number(maps['alpha_pixel'])}"
    if test == "radiance":
        return f"radiance off by {number(ratio)}× its tolerance"
    if test == "t":
        raw = np.asarray(maps["t_rel_err"]).reshape(-1)[i]
        return f"t error {number(float(raw))}, {number(ratio)}× t_rel_err_max"
    raw = np.asarray(maps["normal_err"]).reshape(-1)[i]
    return f"normal off by {number(float(raw))} rad, {number(ratio)}× normal_err_max_rad"


def number(value: float) -> str:
    """The scene page's one number format: four significant digits, trailing zeros dropped, in scientific
    notation below 1e-3 and from 1e4 (``0.1235``, ``1.235e-7``, ``2e5``), integers below 1e5 as they are; the
    viewer writes the same (``static/inspector.js``, ``format``)."""
    if value is None:
        return "–"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return str(value)
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if value == 0:
        return "0"
    if value.is_integer() and abs(value) < 1e5:
        return str(int(value))
    rounded = float(f"{value:.3e}")  # the format is chosen by the value as shown: 9999.7 is 1e4
    if 1e-3 <= abs(rounded) < 1e4:
        return f"{rounded:.4g}"
    mantissa, exponent = f"{rounded:.3e}".split("e")
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
