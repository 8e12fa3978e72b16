"""What a scene's page shows beyond its ``results.json`` record: the checks ranked worst first with how far
each is from its limit, the error maps on fixed scales, the hit classes one by one, the worst pixels, and the
per-pixel data of the viewer and its inspector. :mod:`harness.report.html` calls it for every judged scene.

Why this order on the page: a reader opens a scene page to learn what failed and where. So the top is a
compact summary (verdict, the expectation that makes a failure expected, the stages) and the checks table,
failing checks first; then the worst pixels, each a click away in the viewer; the figures follow.
"""

from __future__ import annotations

import math
from collections import ChainMap
from collections.abc import Iterator
from functools import partial

import numpy as np

from harness.compare.hits import CLASSES
from harness.report import error_scale
from harness.report.figures import CLASS_COLOURS, write_class_panels, write_error_map_rows
from harness.report.pixels import (
    BITS,
    CRITERIA,
    measures,
    number,
    traced_counts,
    verdict_bits,
    worst_pixels,
)
from harness.report.viewer_data import FILE_NAME as VIEWER_DATA
from harness.report.viewer_data import omitted_because, write_viewer_data
from harness.results import SceneResult


def severity(value: float, limit: float) -> float:
    """``value / limit`` as the gate ranks checks (:attr:`harness.gate.Check.severity`): inf where the value
    is not finite, or over a limit of 0."""
    if not math.isfinite(value):
        return math.inf
    if limit == 0:
        return math.inf if value > 0 else 0.0
    return value / limit


def how_far(value: float, limit: float, passed: bool) -> str:
    """How far a check's value is from its limit, in words: ``14.8× the limit`` (over it), ``0.42 of the
    limit`` (within it), ``128 over a limit of 0``."""
    if not math.isfinite(value):
        return "not finite"
    if limit == 0:
        return f"{number(value)} over a limit of 0" if value > 0 else "at the limit (0)"
    ratio = value / limit
    return f"{number(ratio)}× the limit" if not passed else f"{number(ratio)} of the limit"


def check_rows(checks: list[dict]) -> list[dict]:
    """The checks of a scene record, failing ones first, each group worst first (by value over limit), with
    ``ratio`` and ``how_far``."""
    rows = [{**c, "ratio": severity(float(c["value"]), float(c["limit"])),
             "how_far": how_far(float(c["value"]), float(c["limit"]), c["passed"])} for c in checks]
    return sorted(rows, key=lambda c: (c["passed"], -c["ratio"]))


def _error_maps(maps: dict, thresholds: dict) -> Iterator[dict]:
    """The error maps this scene has: key, file, tolerance, caption, and ``rows_of(rows)``: the values and the
    masks (miss, other, outlined) of a block of image rows, each map looked up afresh (on disk, a fresh memory
    map: harness.scene_maps), so that a block's values and masks are held while a map is drawn, not an
    image's."""
    shape = np.shape(maps["ray_class"])

    def rows_of(key: str, rows: slice, dtype=None) -> np.ndarray:
        return np.asarray(maps[key], dtype=dtype).reshape(shape)[rows]

    def hits(rows: slice):
        c_index, e_index = rows_of("custom_index", rows), rows_of("exact_index", rows)
        same, both_miss = (c_index == e_index) & (e_index >= 0), (c_index < 0) & (e_index < 0)
        return same, both_miss, ~same & ~both_miss

    if "abs_err" in maps:
        tol = thresholds["pixel_abs_tol"]

        def radiance(rows: slice):
            c_index, r_index = rows_of("custom_index", rows), rows_of("reference_index", rows)
            abs_err = rows_of("abs_err", rows)
            over = None if maps.get("over_tolerance") is None else rows_of("over_tolerance", rows)
            return abs_err, (c_index < 0) & (r_index < 0) & (abs_err == 0), c_index != r_index, over

        yield {"key": "abs_err_png", "file": "abs_err.png", "rows_of": radiance, "tolerance": tol,
               "label": "|custom - Mitsuba|, largest channel", "named": {},
               "caption": f"radiance error, log scale {number(tol / 1e3)} .. {number(tol * 1e3)} anchored on "
                          f"pixel_abs_tol = {number(tol)} (the black line); outlined: over the per-pixel "
                          f"tolerance pixel_abs_tol + pixel_rel_tol × |Mitsuba|; purple: the hits differ, "
                          f"the hit stage judges the pixel"}
    tol, ray_limit = thresholds["t_rel_err_p99_max"], thresholds["t_rel_err_max"]

    def t_error(rows: slice):
        same, both_miss, other = hits(rows)
        t_err = np.where(same, rows_of("t_rel_err", rows), np.nan)
        return t_err, both_miss, other, ~(t_err <= ray_limit) & same

    yield {"key": "t_rel_err_png", "file": "t_rel_err.png", "rows_of": t_error, "tolerance": tol,
           "label": "relative t error against the exact root", "named": {ray_limit: "max"} if ray_limit != tol else {},
           "caption": f"relative t error, log scale anchored on t_rel_err_p99_max = {number(tol)} (the limit "
                      f"of the 99th percentile); outlined: over t_rel_err_max = {number(ray_limit)}, a single "
                      f"ray's limit; purple: another sphere than the exact one"}
    if maps.get("normal_err") is not None:
        normal_tol = thresholds["normal_err_max_rad"]

        def normal(rows: slice):
            same, both_miss, other = hits(rows)
            angle = rows_of("normal_err", rows, np.float64)
            return np.where(same, angle, np.nan), both_miss, other, ~(angle <= normal_tol) & same

        yield {"key": "normal_err_png", "file": "normal_err.png", "rows_of": normal, "tolerance": normal_tol,
               "label": "angle to the exact normal (rad)", "named": {},
               "caption": f"normal error, log scale anchored on normal_err_max_rad = {number(normal_tol)} rad; "
                          f"outlined: over it; purple: another sphere than the exact one"}


def figure_jobs(result: SceneResult, out) -> tuple[list, list[dict]]:
    """The scene's error maps and hit-class panels as jobs that each write one file (``out(key, name)``: the
    path of figure ``key`` named ``name``, recorded in the scene's files), and the page's entries of the
    error maps."""
    maps, thresholds = result.maps, result.thresholds
    shape = np.shape(maps["ray_class"])
    jobs, figures = [], []
    for spec in _error_maps(maps, thresholds):
        jobs.append(partial(write_error_map_rows, out(spec["key"], spec["file"]), shape, spec["rows_of"],
                            spec["tolerance"], spec["label"], named=spec["named"]))
        figures.append({"key": spec["key"], "file": spec["file"], "caption": spec["caption"],
                        "tolerance": spec["tolerance"], "bottom": error_scale.scale_range(spec["tolerance"])[0],
                        "top": error_scale.scale_range(spec["tolerance"])[1]})
    jobs.append(partial(write_class_panels, out("hit_classes_png", "hit_classes.png"), maps["ray_class"]))
    return jobs, figures


def page_data(result: SceneResult, out, beside=None, records=None) -> dict:
    """What the page template needs beyond the record and the figures: the tests, the worst pixels, and the
    viewer data, written (``out(key, name)`` as in :func:`figure_jobs`; none for an image past
    :data:`harness.report.viewer_data.VIEWER_PIXELS_MAX`). ``beside``: an executor that writes the viewer data
    while this thread goes on (its compression holds no lock; the caller waits for the future under
    ``"viewer_data"``); ``records``: its arrays encoded elsewhere, as
    :func:`harness.report.viewer_data.write_viewer_data` takes them."""
    maps, thresholds = result.maps, result.thresholds
    shape = np.shape(maps["ray_class"])
    height, width = shape
    size = height * width
    counts = {kind: traced_counts(maps, kind, size) for kind in ("shadow", "secondary")}  # for both, once
    tests = measures(maps, thresholds, size, counts)
    worst = worst_pixels(maps, thresholds, tests, width)
    page = {"worst": worst, "tests": sorted(tests, key=CRITERIA.index), "viewer_omitted": omitted_because(shape)}
    if not page["viewer_omitted"]:
        view, extra = _viewer_inputs(maps, thresholds, tests, counts, worst, size)
        args = (out("viewer_data_js", VIEWER_DATA), result.name, view, shape, extra, records)
        page["viewer_data"] = beside.submit(write_viewer_data, *args) if beside else write_viewer_data(*args)
    return page


def _viewer_inputs(maps, thresholds: dict, tests: dict, counts: dict, worst: list, size: int):
    """The maps the viewer data is written from (looked up one at a time as it is written, not copied out
    at once: on disk, each lookup maps its file afresh, harness.scene_maps) and its lists and records."""
    added = {"verdict": verdict_bits(tests, size)}
    for kind, per_pixel in counts.items():
        if per_pixel is not None:
            added.update({f"{kind}_{k}": v for k, v in per_pixel.items() if kind == "shadow" or k != "blocked"})
    error_kind = "radiance" if "abs_err" in maps else "t"
    tolerance = thresholds["pixel_abs_tol"] if error_kind == "radiance" else thresholds["t_rel_err_p99_max"]
    extra = {
        "tolerances": {k: thresholds[k] for k in ("pixel_abs_tol", "pixel_rel_tol", "t_rel_err_max",
                                                  "t_rel_err_p99_max", "normal_err_max_rad")},
        "alpha_pixel": maps.get("alpha_pixel"),
        "criteria": {name: BITS[name] for name in CRITERIA if name in tests},
        "worst": worst,
        "traced_wrong": [r for kind in ("shadow", "secondary")
                         for r in maps.get("traced", {}).get(kind, {}).get("wrong_rays", [])],
        "error_kind": error_kind, "error_scale": error_scale.scale_record(tolerance),
        "class_colours": {str(code): colour for code, colour in CLASS_COLOURS.items()},
    }
    return ChainMap(added, maps), extra


TEST_NAMES = {"primary": "primary ray", "radiance": "radiance", "t": "t error", "normal": "normal",
              "shadow": "shadow rays", "secondary": "secondary rays"}


def map_context(result: SceneResult) -> dict:
    """What the scene template needs of ``result``'s maps beyond its figures: the count of each hit class,
    and the name of the radiance test."""
    ray_class = result.maps["ray_class"]
    names = dict(TEST_NAMES, radiance="z-test p (fails under)" if result.maps.get("p_value") is not None
                 else "radiance")
    return {"class_counts": {CLASSES[c]: int((ray_class == c).sum()) for c in CLASSES}, "test_names": names}


def context(record: dict, extra: dict) -> dict:
    """The scene template's variables beyond ``run`` and ``scene``; ``extra``: its figures' (with
    :func:`map_context`)."""
    checks = check_rows(record["checks"])
    return {"classes": CLASSES, "class_colours": CLASS_COLOURS, "pixel_number": number,
            "checks": checks, "failing": [c for c in checks if not c["passed"]], **extra}
