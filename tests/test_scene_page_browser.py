"""The scene page read as a failure is read, in headless Chromium (tests/test_report_browser.py has the
browser and the viewer's basic controls): the checks near the top and failing first, the expectation of an
XFAIL page, the fixed error scale with its tolerance mark, the worst pixels and their "next", the inspector's
verdicts, normal and traced rays, fit to width and the hit classes one by one. Small real runs: three shipped
scenes under naive-f32 (a failing, an expected-to-fail and a passing hits-only page) and a plugin that
ignores a shadow ray's tmax (tests/plugins/faulty.py), whose shadow rays the judge finds wrong."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from harness.cli import main
from harness.report import error_scale
from harness.report.pixels import number
from harness.report.viewer_data import GLOBAL, decode_array
from tests.test_report_browser import (
    _canvas_rgb,
    _hover,
    _inspector,
    _inspector_text,
    _open_viewer,
    _watched_page,
    _zoom,
    browser,  # noqa: F401  (the module's browser fixture)
)

pytestmark = pytest.mark.browser

FAILING, EXPECTED, PASSING = "far_sphere", "many_spheres", "single_flat_sphere"
SHADOWS = "occluder_behind_light"
TOP_PX = 900
"""The checks table starts within this many pixels of the top of the page (a 1400 x 1000 window shows it
without scrolling)."""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    reports = tmp_path_factory.mktemp("scene-pages")
    assert main(["run", "--intersector", "naive-f32", "--no-stiff", "--reports", str(reports),
                 FAILING, EXPECTED, PASSING]) == 1
    return (reports / "latest").resolve()


@pytest.fixture(scope="module")
def shadow_run(tmp_path_factory):
    reports = tmp_path_factory.mktemp("shadow-pages")
    assert main(["run", "--intersector", "tests.plugins.faulty:ignores_tmax", "--no-stiff", "--reports",
                 str(reports), SHADOWS]) == 1
    return (reports / "latest").resolve()


def _record(run_dir, name) -> dict:
    return next(s for s in json.loads((run_dir / "results.json").read_text())["scenes"] if s["name"] == name)


def _data(scene_dir) -> dict:
    """The viewer's data as the page reads it, arrays decoded."""
    prefix = f"window.{GLOBAL} = "
    line = next(s for s in (scene_dir / "viewer_data.js").read_text().splitlines() if s.startswith(prefix))
    payload = json.loads(line[len(prefix):].rstrip(";"))
    payload["arrays"] = {k: decode_array(v) for k, v in payload["arrays"].items()}
    return payload


def _open(browser, scene_dir):  # noqa: F811
    page, problems = _open_viewer(browser, scene_dir)
    page.set_viewport_size({"width": 1400, "height": 1000})
    return page, problems


def _top(page, selector) -> float:
    return page.evaluate(f"document.querySelector('{selector}').getBoundingClientRect().top + window.scrollY")


def test_checks_table_is_near_the_top_failing_checks_first(browser, run):  # noqa: F811
    for name in (FAILING, EXPECTED, PASSING):
        page, problems = _open(browser, run / name)
        assert _top(page, "table.checks") < TOP_PX, name
        rows = page.locator("table.checks tbody tr")
        classes = [rows.nth(k).get_attribute("class") for k in range(rows.count())]
        assert classes == sorted(classes), f"{name}: failing checks before passing ones"
        record = _record(run, name)
        assert classes.count("fail") == sum(not c["passed"] for c in record["checks"])
        ratios = [float(rows.nth(k).get_attribute("data-ratio")) for k in range(rows.count())]
        failing = ratios[:classes.count("fail")]
        assert failing == sorted(failing, reverse=True), f"{name}: the worst failing check first"
        for k in range(rows.count()):
            cells = rows.nth(k).locator("td")
            check = next(c for c in record["checks"] if cells.nth(2).inner_text() == c["metric"])
            how_far = cells.nth(5).inner_text()
            if check["limit"] > 0 and not check["passed"]:
                assert how_far == f"{number(check['value'] / check['limit'])}× the limit", how_far
            elif check["limit"] == 0:
                assert how_far == ("at the limit (0)" if check["value"] == 0 else
                                   f"{number(check['value'])} over a limit of 0")
            assert cells.nth(3).inner_text() == number(check["value"])
        assert problems == [], f"{name}: {problems}"
        page.close()
    page, problems = _open(browser, run / FAILING)
    first = page.locator("table.checks tbody tr").first
    assert first.get_attribute("class") == "fail" and "× the limit" in first.inner_text()
    assert "3 of 8 checks fail" in page.locator(".scene-summary").inner_text()
    assert problems == []


def test_xfail_page_shows_the_expectation_that_makes_it_expected(browser, run):  # noqa: F811
    page, problems = _open(browser, run / EXPECTED)
    assert page.locator("h1").inner_text() == f"{EXPECTED}: XFAIL"
    box = page.locator("#expectation")
    assert box.is_visible()
    text = box.inner_text()
    assert "Expected to fail" in text and "this failure is expected" in text
    assert "the textbook discriminant in float32" in text, "the reason: the comment above [expect]"
    assert f"{EXPECTED}/scene.toml: [expect] naive-f32" in text, "where it is declared"
    assert _record(run, EXPECTED)["expectation"]["verdict"] == "fail"
    page.close()
    page, more = _open(browser, run / FAILING)
    assert page.locator("#expectation").count() == 0, "a plain failure expects nothing"
    assert problems == more == []


def test_error_view_uses_the_fixed_scale_with_the_tolerance_marked(browser, run):  # noqa: F811
    scene_dir = run / FAILING
    data = _data(scene_dir)
    tolerance = data["tolerances"]["pixel_abs_tol"]
    page, problems = _open(browser, scene_dir)
    assert not page.locator("#viewer-scale").is_visible()
    page.keyboard.press("e")
    assert page.locator("#viewer-label").get_attribute("data-shown") == "error"
    assert page.locator("#viewer-scale").is_visible()
    bar = page.locator("#viewer-scale-bar").bounding_box()
    mark = page.locator("#viewer-scale-tolerance").bounding_box()
    assert mark["x"] == pytest.approx(bar["x"] + bar["width"] / 2, abs=2), "the tolerance is in the middle"
    assert float(page.locator("#viewer-scale-tolerance").get_attribute("data-value")) == tolerance
    assert f"pixel_abs_tol = {number(tolerance)}" in page.locator("#viewer-scale-tolerance-label").inner_text()
    assert page.locator("#viewer-scale-bottom").inner_text() == number(tolerance / 1e3)
    assert page.locator("#viewer-scale-top").inner_text() == number(tolerance * 1e3)
    # The canvas draws what harness/report/error_scale.py draws, pixel for pixel.
    custom, reference = data["arrays"]["custom"], data["arrays"]["reference"]
    c_index, r_index = data["arrays"]["custom_index"], data["arrays"]["reference_index"]
    error = np.abs(custom.astype(np.float64) - reference).reshape(-1, 3).max(axis=1)
    width = data["width"]
    judged = c_index == r_index
    both_miss = judged & (c_index < 0) & (error == 0)
    for label, rows in (("in range", np.flatnonzero(judged & (error > tolerance / 1e3) & (error < tolerance * 1e3))),
                        ("above", np.flatnonzero(judged & (error > tolerance * 1e3))),
                        ("miss", np.flatnonzero(both_miss)), ("other", np.flatnonzero(~judged))):
        assert len(rows), label
        for i in rows[:: max(1, len(rows) // 5)][:5]:
            expected = error_scale.error_rgba(error[i:i + 1], tolerance, miss=both_miss[i:i + 1],
                                              other=~judged[i:i + 1])[0, :3]
            assert _canvas_rgb(page, int(i % width), int(i // width)) == list(expected), (label, i)
    # The figures use the same scale: anchored on the tolerance, said in the caption.
    figure = page.locator('figure.error-map[data-key="abs_err_png"]')
    assert float(figure.get_attribute("data-tolerance")) == tolerance
    assert float(figure.get_attribute("data-bottom")) == pytest.approx(tolerance / 1e3)
    assert f"anchored on pixel_abs_tol = {number(tolerance)}" in figure.inner_text()
    assert page.locator('figure.error-map[data-key="normal_err_png"]').count() == 1
    assert problems == []


def test_next_worst_pixel_centres_the_viewer_on_it(browser, run):  # noqa: F811
    scene_dir = run / FAILING
    worst = _data(scene_dir)["worst"]
    assert len(worst) >= 3 and not worst[0]["passed"]
    page, problems = _open(browser, scene_dir)
    assert page.locator("table.worst tbody tr").count() == len(worst)
    seen = []
    for k in range(3):
        page.click("#viewer-worst-next")
        entry = worst[k]
        assert page.locator("#viewer-worst-pos").inner_text() == f"{k + 1} of {len(worst)}"
        assert _inspector(page)["pixel"] == f"({entry['x']}, {entry['y']})"
        assert page.locator("#viewer-marker.pinned").is_visible()
        assert _zoom(page) >= 8
        scroll = page.locator("#viewer-scroll").bounding_box()
        marker = page.locator("#viewer-marker").bounding_box()
        centre = (marker["x"] + marker["width"] / 2, marker["y"] + marker["height"] / 2)
        assert scroll["x"] <= centre[0] <= scroll["x"] + scroll["width"]
        assert scroll["y"] <= centre[1] <= scroll["y"] + scroll["height"]
        offsets = page.evaluate("(s => [s.scrollLeft, s.scrollTop, s.scrollWidth - s.clientWidth,"
                                " s.scrollHeight - s.clientHeight])(document.getElementById('viewer-scroll'))")
        for axis, (left, size) in enumerate(((scroll["x"], scroll["width"]), (scroll["y"], scroll["height"]))):
            clamped = offsets[axis] <= 0 or offsets[axis] >= offsets[axis + 2]
            if not clamped:
                assert centre[axis] == pytest.approx(left + size / 2, abs=_zoom(page) + 16), "centred"
        assert page.locator("table.worst tr.current").get_attribute("data-index") == str(k)
        seen.append(offsets[:2])
    assert len({tuple(s) for s in seen}) > 1, "the viewer moved between entries"
    page.keyboard.press("p")
    assert _inspector(page)["pixel"] == f"({worst[1]['x']}, {worst[1]['y']})"
    page.locator("table.worst tbody tr").nth(len(worst) - 1).locator("button").click()
    assert _inspector(page)["pixel"] == f"({worst[-1]['x']}, {worst[-1]['y']})"
    page.keyboard.press("n")
    assert _inspector(page)["pixel"] == f"({worst[0]['x']}, {worst[0]['y']})", "next wraps round"
    assert problems == []


def test_inspector_says_pass_or_fail_and_shows_the_normal(browser, run):  # noqa: F811
    scene_dir = run / FAILING
    data = _data(scene_dir)
    arrays, width = data["arrays"], data["width"]
    bits = data["criteria"]
    normal_fail = int(np.flatnonzero(arrays["verdict"] & bits["normal"])[0])
    clean = int(np.flatnonzero((arrays["verdict"] == 0) & (arrays["ray_class"] == 1))[0])  # same sphere, passes
    page, problems = _open(browser, scene_dir)
    _hover(page, normal_fail % width, normal_fail // width)
    cells, shown = _inspector(page), _inspector_text(page)
    assert shown["verdict"].startswith("fail") and "normal" in shown["verdict"]
    assert shown["test-normal-verdict"] == "fail"
    angle = float(arrays["normal_err"][normal_fail])
    assert np.float32(float(cells["test-normal-value"])) == np.float32(angle)
    assert shown["test-normal-value"] == number(float(np.float32(angle)))
    assert float(cells["test-normal-limit"]) == data["tolerances"]["normal_err_max_rad"]
    normal = [float(v) for v in shown["normal"].strip("()").split(", ")]
    assert normal == pytest.approx(arrays["custom_normal"][3 * normal_fail:3 * normal_fail + 3], abs=1e-3)
    assert "rad from the exact normal" in shown["normal-err"]
    assert shown["test-shadow-value"] == f"0 of {arrays['shadow_rays'][normal_fail]} wrong"
    assert "all judged right" in shown["traced"]
    # Every number in the inspector in one format.
    numbers = page.evaluate("Array.from(document.querySelectorAll('#viewer [data-v]'))"
                            ".map(e => [e.textContent.trim(), e.dataset.v])")
    assert len(numbers) > 10 and all(text == number(float(full)) for text, full in numbers)

    _hover(page, clean % width, clean // width)
    shown = _inspector_text(page)
    assert shown["verdict"].startswith("pass")
    assert {shown[f"test-{k}-verdict"] for k in bits if f"test-{k}-verdict" in shown} == {"pass"}
    assert problems == []


def test_inspector_shows_the_pixels_shadow_rays_with_their_verdicts(browser, shadow_run):  # noqa: F811
    scene_dir = shadow_run / SHADOWS
    data = _data(scene_dir)
    arrays, width = data["arrays"], data["width"]
    assert data["worst"][0]["test"] == "shadow", "a wrong ray leads the worst list"
    page, problems = _open(browser, scene_dir)
    page.click("#viewer-worst-next")
    entry = data["worst"][0]
    i = entry["y"] * width + entry["x"]
    shown = _inspector_text(page)
    assert shown["verdict"].startswith("fail") and "shadow" in shown["verdict"]
    assert shown["test-shadow-verdict"] == "fail"
    assert shown["test-shadow-value"] == f"{arrays['shadow_wrong'][i]} of {arrays['shadow_rays'][i]} wrong"
    rays = page.locator('#viewer .viewer-traced li[data-kind="shadow"]')
    listed = [r for r in data["traced_wrong"] if r["pixel"] == i]
    assert rays.count() == len(listed) >= 1
    text = rays.first.inner_text()
    assert "blocker beyond tmax" in text and f"up to t {number(listed[0]['tmax'])}" in text
    assert "exact miss" in text, "the exact shadow ray reaches the light"
    # A lit pixel whose shadow ray is right says so.
    right = int(np.flatnonzero((arrays["shadow_rays"] > 0) & (arrays["shadow_wrong"] == 0)
                               & (arrays["shadow_blocked"] == 0))[0])
    page.keyboard.press("Escape")  # unpin the worst pixel
    _hover(page, right % width, right // width)
    shown = _inspector_text(page)
    assert shown["pixel"] == f"({right % width}, {right // width})"
    assert shown["test-shadow-verdict"] == "pass"
    assert "all judged right (none blocked: lit)" in shown["traced"]
    assert problems == []


def test_fit_to_width(browser, run):  # noqa: F811
    page, problems = _open(browser, run / FAILING)
    width = page.evaluate("document.getElementById('viewer-canvas').width")
    page.click("#viewer-zoom-fit")
    assert page.locator("#viewer-zoom-value").inner_text().startswith("fit")
    canvas = page.locator("#viewer-canvas").bounding_box()
    inspector = page.locator("#viewer-inspector").bounding_box()
    section = page.locator("#viewer").bounding_box()
    assert canvas["width"] > 2 * width * 2, "a 160-pixel image fills far more than its default 2x"
    assert canvas["x"] + canvas["width"] <= inspector["x"] + 1, "beside the inspector"
    assert canvas["width"] >= section["width"] - inspector["width"] - 60, "and as wide as there is room"
    overflow = page.evaluate("(s => s.scrollWidth - s.clientWidth)(document.getElementById('viewer-scroll'))")
    assert overflow <= 1, "no horizontal scrolling"
    zoom = _zoom(page)
    _hover(page, 37, 21)
    assert _inspector(page)["pixel"] == "(37, 21)", "the inspector follows the fitted image"
    page.click("#viewer-zoom-in")
    assert _zoom(page) == min(z for z in (1, 2, 4, 8, 16) if z > zoom)
    page.keyboard.press("w")
    assert _zoom(page) == pytest.approx(zoom)
    assert problems == []


def test_hit_classes_one_by_one(browser, run):  # noqa: F811
    scene_dir = run / FAILING
    data = _data(scene_dir)
    ray_class, width = data["arrays"]["ray_class"], data["width"]
    colours = data["class_colours"]
    page, problems = _open(browser, scene_dir)
    assert not page.locator("#viewer-class-toggles").is_visible()
    page.keyboard.press("h")
    assert page.locator("#viewer-class-toggles").is_visible()
    toggles = page.locator("#viewer-class-toggles input[data-class]")
    assert toggles.count() == len(data["classes"])
    same, miss = (int(np.flatnonzero(ray_class == code)[0]) for code in (1, 0))

    def rgb(i):
        return _canvas_rgb(page, i % width, i // width)

    def hex_rgb(colour):
        return [int(colour[k:k + 2], 16) for k in (1, 3, 5)]

    assert rgb(same) == hex_rgb(colours["1"]) and rgb(miss) == hex_rgb(colours["0"])
    page.locator('#viewer-class-toggles input[data-class="1"]').uncheck()
    assert rgb(same) == [236, 236, 236], "a class switched off"
    assert rgb(miss) == hex_rgb(colours["0"]), "the others stay"
    label = page.locator("#viewer-class-toggles label").nth(1).inner_text()
    assert label.strip() == f"same sphere ({int((ray_class == 1).sum())})"
    assert page.locator("figure.class-panels img").evaluate("i => i.complete && i.naturalWidth > 0")
    assert problems == []


def test_every_number_on_the_page_has_one_format(browser, run):  # noqa: F811
    page, problems = _open(browser, run / FAILING)
    record = _record(run, FAILING)
    values = page.locator("table.checks tbody tr td:nth-child(4)").all_inner_texts()
    assert sorted(values) == sorted(number(c["value"]) for c in record["checks"])
    hits = page.locator("details.metrics").first
    shown = dict(zip((t.strip() for t in hits.locator("th").all_text_contents()),
                     (t.strip() for t in hits.locator("td").all_text_contents())))
    stage = hits.locator("h3").text_content().split(" (")[0]
    for key, value in record["metrics"][stage].items():
        if isinstance(value, (int, float)) and math.isfinite(value):
            assert shown[key] == number(value), key
    assert problems == []


def test_an_image_past_the_viewers_size_gets_the_page_without_the_viewer(browser, tmp_path, monkeypatch):  # noqa: F811
    """Past harness.report.viewer_data.VIEWER_PIXELS_MAX (here lowered below far_sphere's 160 x 120): no
    viewer data and no viewer, a line that says why with both pixel counts, and the rest of the page as
    before: the worst pixels' table (as text), the figures, no problem in the console."""
    from harness.report import viewer_data

    monkeypatch.setattr(viewer_data, "VIEWER_PIXELS_MAX", 160 * 120 - 1)
    assert main(["run", "--intersector", "naive-f32", "--no-stiff", "--reports", str(tmp_path), FAILING]) == 1
    scene_dir = (tmp_path / "latest" / FAILING).resolve()
    assert not (scene_dir / "viewer_data.js").exists()
    assert "viewer_data_js" not in _record(tmp_path / "latest", FAILING)["files"]
    page, problems = _watched_page(browser, scene_dir)
    page.wait_for_load_state("load")
    text = page.locator("#viewer-omitted").inner_text()
    assert f"up to {160 * 120 - 1:,} pixels" in text and f"this one has {160 * 120:,}" in text, text
    assert page.locator("#viewer-canvas").count() == 0 and page.locator(".worst-go").count() == 0
    rows = page.locator("table.worst tbody tr")
    assert rows.count() > 0 and rows.first.get_attribute("class") == "fail"
    assert page.evaluate("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")
    assert page.locator("figure.error-map").count() > 0
    assert problems == [], problems
    page.close()
