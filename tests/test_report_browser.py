"""The HTML report in a real browser: Debian's Chromium, headless, driven by
Playwright (no browser download). Any console error or page error fails."""

from __future__ import annotations

import itertools
import json
import math
import os

import pytest

from harness.cli import main
from harness.report.pixels import number
from tests.browser_setup import CHROMIUM_ARGS, find_chromium
from tests.conftest import SHIPPED_SCENES

pytestmark = pytest.mark.browser



@pytest.fixture(scope="module")
def browser():
    chromium = find_chromium()
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("Chromium is missing under CI: `make test` installs it (apt-get install chromium)")
        pytest.skip("Chromium not installed (make test installs it when run as root)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    reports = tmp_path_factory.mktemp("reports")
    # A failing run, so that the report shows failures as well as passes.
    assert main(["run", "--intersector", "naive-f32", "--reports", str(reports)]) == 1
    return (reports / "latest").resolve()


def _open(browser, path):
    page = browser.new_page()
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
    page.goto(path.as_uri())
    page.wait_for_load_state("load")
    return page, problems


def _all_images_loaded(page) -> bool:
    return page.evaluate("Array.from(document.images).every(i => i.complete && i.naturalWidth > 0)")


def test_index_page(browser, report):
    page, problems = _open(browser, report / "index.html")
    assert page.title().startswith("FAIL")
    rows = page.locator("table.scenes tbody tr")
    assert rows.count() == len(SHIPPED_SCENES) + 1, "one row per scene and one for the stiff cases"
    assert rows.first.get_attribute("class") == "fail", "failures come first"
    assert "far_sphere" in rows.first.inner_text()
    assert "harness reference" in page.locator(".banner").inner_text()
    stages = page.locator("h2:has-text('Time by stage') + table th")
    assert stages.first.is_visible() and "report" in stages.all_inner_texts(), "the time by stage is on the page"
    assert "Time by stage" not in page.title()
    assert problems == []


def test_every_scene_page(browser, report):
    records = {r["name"]: r for r in json.loads((report / "results.json").read_text())["scenes"]}
    for name in SHIPPED_SCENES:
        page, problems = _open(browser, report / name / "index.html")
        assert page.locator("h1").inner_text().startswith(name)
        assert page.locator("table.checks tbody tr").count() == len(records[name]["checks"]) >= 4
        assert page.locator("span.stage").count() == len(records[name]["stages"])
        assert _all_images_loaded(page), name
        assert problems == [], f"{name}: {problems}"
        page.close()


def _shown_at_own_size(page) -> bool:
    """Every image shows at its own size (the figures' 9 pt ticks stay 9 pt), at 1400 px."""
    return page.evaluate("Array.from(document.images).every(i => i.clientWidth >= i.naturalWidth - 1)")


def _check_stability_page(page) -> str:
    """What any stability page must hold; returns its verdict. No failure-styled cell under a passing
    headline, every row's style its verdict's, every row its limit, images at their own size."""
    verdict = page.locator("h1").inner_text().removeprefix("Stability: ").lower()
    assert verdict in ("pass", "fail")
    tables = page.locator("table.stiff, table.verdicts")
    failing = tables.locator(".badge.fail, .badge.xpass, tr.fail, tr.xpass").count()
    assert (failing > 0) == (verdict == "fail"), f"{failing} failure-styled cells under {verdict.upper()}"
    rows = page.locator("table.stiff tbody tr")
    assert rows.count() >= 1
    for k in range(rows.count()):
        row = rows.nth(k)
        badge = row.locator(".badge")
        assert row.get_attribute("class") in badge.get_attribute("class").split(), row.inner_text()
        assert row.locator("td.limit").inner_text().strip(), f"no limit: {row.inner_text()}"
    header = page.locator("header").inner_text()
    assert " 1 entrants" not in header and " 1 families" not in header
    assert _all_images_loaded(page) and _shown_at_own_size(page)
    return verdict


def test_stability_page(browser, report):
    page, problems = _open(browser, report / "stability.html")
    assert page.locator("h1").inner_text().startswith("Stability")
    record = json.loads((report / "results.json").read_text())["stability"]
    assert page.locator("table.stiff").count() == len(record["families"]) >= 1
    assert _check_stability_page(page) == record["verdict"]
    # naive-f32 lies outside the float32 envelope by design, inside its own calibrated thresholds: a pass, marked
    assert record["verdict"] == "pass" and page.locator("table.verdicts .outside").count() >= 1
    assert "1 entrant through" in page.locator("header").inner_text()
    assert problems == []


@pytest.fixture(scope="module")
def stiff_page(report):
    """``harness stiff`` beside the run: a calibrated entrant, and a plugin that does not claim invalid input."""
    reports, latest = report.parent, report
    assert main(["stiff", "--rays", "200", "--family", "far", "--family", "invalid", "--intersector", "rtg-f32",
                 "--intersector", "tests.plugins.faulty:correct", "--reports", str(reports)]) == 0
    assert (reports / "latest").resolve() == latest, "harness stiff leaves reports/latest to harness run"
    return reports / "stiff-latest" / "stability.html"


def test_stiff_page_shows_what_is_not_gated_as_such(browser, stiff_page):
    page, problems = _open(browser, stiff_page)
    assert _check_stability_page(page) == "pass"
    reported = page.locator("table.stiff tr.reported")
    assert reported.count() >= 1 and "not gated" in reported.first.inner_text()
    assert "invalid input not claimed" in reported.first.locator("td.limit").inner_text()
    assert "not gated" in page.locator("dl.legend").inner_text(), "the legend says what the style means"
    ticks = page.locator("#invalid ~ p small").first.inner_text()
    assert "NaN origin" in ticks, "the invalid family's codes are named"
    assert problems == []


def test_sweep_page_grid(browser, report):
    reports = report.parent
    assert main(["sweep", "far_small_sphere", "--repeats", "1", "--intersector", "naive-f32",
                 "--intersector", "rtg-f32", "--reports", str(reports)]) == 0
    assert (reports / "latest").resolve() == report, "harness sweep leaves reports/latest to harness run"
    page, problems = _open(browser, reports / "sweep-latest" / "sweep.html")
    assert _all_images_loaded(page) and _shown_at_own_size(page)
    boxes = [page.locator(".sweep-grid img, .sweep-grid .blank").nth(k).bounding_box()
             for k in range(page.locator(".sweep-grid img, .sweep-grid .blank").count())]
    assert len(boxes) == 2  # one scene, two quantities (no Monte Carlo scene: no pixel column)
    for a, b in itertools.combinations(boxes, 2):
        apart = a["x"] + a["width"] <= b["x"] or b["x"] + b["width"] <= a["x"] or \
            a["y"] + a["height"] <= b["y"] or b["y"] + b["height"] <= a["y"]
        assert apart, "charts collide"
    page.click("nav a")
    page.wait_for_load_state("load")
    assert page.title().startswith("FAIL"), "the link back opens the newest run's index"
    assert problems == []


def test_scene_link_navigates(browser, report):
    page, problems = _open(browser, report / "index.html")
    page.click("text=far_sphere")
    page.wait_for_load_state("load")
    assert "far_sphere: FAIL" in page.locator("h1").inner_text()
    assert problems == []


# ---- the scene pages' image viewer (harness/report/static/viewer.js) ----------

SHADED, HITS_ONLY, HITS_DISAGREE = "far_sphere", "single_flat_sphere", "far_small_sphere"
"""A scene with shading; one without (both sides agree on every hit); one
without shading where naive-f32 and Mitsuba name different spheres."""


def _watched_page(browser, scene_dir):
    """A scene page opened, and the list its console errors and warnings, page errors and failed requests go
    to."""
    page = browser.new_page(viewport={"width": 1300, "height": 1100})
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
            if m.type in ("error", "warning") else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url}"))
    page.goto((scene_dir / "index.html").as_uri())
    return page, problems


def _open_viewer(browser, scene_dir):
    """A scene page with its viewer decoded; warnings count as problems too."""
    page, problems = _watched_page(browser, scene_dir)
    page.wait_for_selector("#viewer[data-ready]", state="attached", timeout=10_000)
    return page, problems


def _exr_channels(path) -> dict:
    """Every channel of an EXR as (H, W) arrays. ``read_render`` wants the
    surface and RGB layers, which a hits-only custom render does not write."""
    import numpy as np
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.array(c.pixels) for name, c in f.channels().items()}


def _sides(scene_dir):
    """(custom, reference) as dicts: "rgb" (H, W, 3) or None, "t" and "index" (H, W)."""
    import numpy as np

    from harness.store import read_render

    sides = []
    for name in ("custom.exr", "reference.exr"):
        channels = _exr_channels(scene_dir / name)
        if "R" in channels:
            render, _, shape = read_render(scene_dir / name)
            rgb, t, index = render.radiance, render.hits.t_param.reshape(shape), render.hits.index.reshape(shape)
        else:
            rgb, t, index = None, channels["hit.t"], channels["hit.index"].astype(np.int32)
        sides.append({"rgb": rgb, "t": t.astype(np.float32), "index": index})
    return sides


def _exact(name):
    """The exact oracle's (index, t_float64), (H, W), as the harness computes them."""
    from harness.oracle import exact_intersect
    from harness.rays import primary_rays
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    rays = primary_rays(scene.camera)
    oracle = exact_intersect(rays.origins, rays.directions, *scene.sphere_arrays(), rays.t_min, rays.t_max)
    shape = (scene.camera.height, scene.camera.width)
    return oracle.index.reshape(shape), oracle.t_float64.reshape(shape)


def _srgb_byte(linear: float) -> int:
    """IEC 61966-2-1 encoding of a linear value, clipped, to 8 bits."""
    v = min(max(float(linear), 0.0), 1.0)
    encoded = 12.92 * v if v <= 0.0031308 else 1.055 * v ** (1 / 2.4) - 0.055
    return int(math.floor(encoded * 255 + 0.5))


def _rgb_bytes(linear) -> list[int]:
    return [_srgb_byte(v) for v in linear]


def _canvas_rgb(page, x: int, y: int) -> list[int]:
    return page.evaluate("([x, y]) => Array.from(document.getElementById('viewer-canvas')"
                         ".getContext('2d').getImageData(x, y, 1, 1).data.slice(0, 3))", [x, y])


def _canvas_all(page) -> list[int]:
    return page.evaluate("(c => Array.from(c.getContext('2d').getImageData(0, 0, c.width, c.height).data))"
                         "(document.getElementById('viewer-canvas'))")


def _label(page) -> tuple[str, str]:
    label = page.locator("#viewer-label")
    return label.get_attribute("data-shown"), label.inner_text()


def _zoom(page) -> float:
    box = page.locator("#viewer-canvas").bounding_box()
    return box["width"] / page.evaluate("document.getElementById('viewer-canvas').width")


def _set_zoom(page, zoom: int) -> None:
    for _ in range(8):
        current = int(page.locator("#viewer-zoom-value").inner_text().rstrip("×"))
        if current == zoom:
            return
        page.click("#viewer-zoom-in" if current < zoom else "#viewer-zoom-out")
    raise AssertionError(f"zoom {zoom} not reached")


def _hover(page, x: int, y: int) -> None:
    """Move the mouse to the centre of image pixel (x, y), from the canvas box and the zoom."""
    canvas = page.locator("#viewer-canvas")
    canvas.scroll_into_view_if_needed()
    box, zoom = canvas.bounding_box(), _zoom(page)
    page.mouse.move(box["x"] + (x + 0.5) * zoom, box["y"] + (y + 0.5) * zoom)


def _inspector(page) -> dict[str, str]:
    """The inspector's cells: every digit of a number (its data-v), the text of anything else."""
    return page.evaluate("Object.fromEntries(Array.from(document.querySelectorAll('#viewer [data-k]'))"
                         ".map(e => [e.dataset.k, e.dataset.v ?? e.textContent.trim()]))")


def _inspector_text(page) -> dict[str, str]:
    """The inspector's cells as shown (numbers to 4 significant digits)."""
    return page.evaluate("Object.fromEntries(Array.from(document.querySelectorAll('#viewer [data-k]'))"
                         ".map(e => [e.dataset.k, e.textContent.trim()]))")


def _index(text: str) -> int:
    return -1 if text == "miss" else int(text)


def _differing_pixel(custom, reference) -> tuple[int, int]:
    """A pixel whose encoded colours differ clearly between the two sides."""
    import numpy as np

    enc = [np.vectorize(_srgb_byte)(side) for side in (custom, reference)]
    gap = np.abs(enc[0].astype(int) - enc[1].astype(int)).max(axis=2)
    ys, xs = np.nonzero(gap >= 20)
    assert len(ys), "the scene has no pixel where custom and Mitsuba differ"
    return int(xs[len(xs) // 2]), int(ys[len(ys) // 2])


def test_viewer_on_every_scene_page(browser, report):
    for name in SHIPPED_SCENES:
        page, problems = _open_viewer(browser, report / name)
        shown, text = _label(page)
        assert shown == "custom" and "naive-f32" in text, name
        width = page.evaluate("document.getElementById('viewer-canvas').width")
        height = page.evaluate("document.getElementById('viewer-canvas').height")
        assert (height, width) == _exr_channels(report / name / "reference.exr")["hit.t"].shape, name
        assert (report / name / "viewer_data.js").stat().st_size < 2_000_000, f"{name}: the data stays compact"
        _hover(page, width // 2, height // 2)
        assert _inspector(page)["pixel"] == f"({width // 2}, {height // 2})", name
        page.keyboard.press("f")
        assert _label(page)[0] == "reference", name
        assert problems == [], f"{name}: {problems}"
        page.close()


def test_viewer_flicker_key_and_hold(browser, report):
    custom, reference = _sides(report / SHADED)
    x, y = _differing_pixel(custom["rgb"], reference["rgb"])
    page, problems = _open_viewer(browser, report / SHADED)
    assert _canvas_rgb(page, x, y) == _rgb_bytes(custom["rgb"][y, x])
    assert _label(page) == ("custom", "custom (naive-f32)")

    page.keyboard.press("f")
    shown, text = _label(page)
    assert shown == "reference" and text.startswith("Mitsuba")
    assert _canvas_rgb(page, x, y) == _rgb_bytes(reference["rgb"][y, x])
    page.keyboard.press("f")
    assert _label(page)[0] == "custom"
    assert _canvas_rgb(page, x, y) == _rgb_bytes(custom["rgb"][y, x])

    # Space flickers while the pointer is over the viewer.
    _hover(page, x, y)
    page.keyboard.press(" ")
    assert _label(page)[0] == "reference"
    page.keyboard.press(" ")
    assert _label(page)[0] == "custom"

    # Hovering the hold area shows the reference until the pointer leaves it.
    page.hover("#viewer-hold")
    shown, text = _label(page)
    assert shown == "reference" and "held" in text
    assert _canvas_rgb(page, x, y) == _rgb_bytes(reference["rgb"][y, x])
    _hover(page, x, y)
    assert _label(page)[0] == "custom"
    assert _canvas_rgb(page, x, y) == _rgb_bytes(custom["rgb"][y, x])

    # Shift over the image holds the reference too.
    page.keyboard.down("Shift")
    assert _label(page)[0] == "reference"
    assert _canvas_rgb(page, x, y) == _rgb_bytes(reference["rgb"][y, x])
    page.keyboard.up("Shift")
    assert _label(page)[0] == "custom"
    assert problems == []


def test_viewer_split_slider(browser, report):
    custom, reference = _sides(report / SHADED)
    x, y = _differing_pixel(custom["rgb"], reference["rgb"])
    page, problems = _open_viewer(browser, report / SHADED)
    page.keyboard.press("s")
    assert _label(page)[0] == "split"
    assert page.locator("#viewer-divider").is_visible()
    split = page.locator("#viewer-split")
    split.fill(str(x + 1))  # column x is left of the divider: custom
    assert _canvas_rgb(page, x, y) == _rgb_bytes(custom["rgb"][y, x])
    assert _canvas_rgb(page, x + 1, y) == _rgb_bytes(reference["rgb"][y, x + 1])
    split.fill(str(x))  # now right of it: Mitsuba
    assert _canvas_rgb(page, x, y) == _rgb_bytes(reference["rgb"][y, x])
    assert _canvas_rgb(page, x - 1, y) == _rgb_bytes(custom["rgb"][y, x - 1])
    divider = page.locator("#viewer-divider").bounding_box()
    canvas = page.locator("#viewer-canvas").bounding_box()
    assert divider["x"] == pytest.approx(canvas["x"] + x * _zoom(page), abs=1)

    # Dragging the slider with the mouse: all the way left shows Mitsuba everywhere, right custom.
    page.keyboard.press("c")
    box = split.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] - 20, box["y"] + box["height"] / 2, steps=5)
    page.mouse.up()
    assert _label(page)[0] == "split", "dragging the divider switches to the split view"
    assert split.input_value() == "0"
    assert _canvas_rgb(page, x, y) == _rgb_bytes(reference["rgb"][y, x])
    page.mouse.move(box["x"] + 3, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] + 20, box["y"] + box["height"] / 2, steps=5)
    page.mouse.up()
    assert split.input_value() == str(custom["rgb"].shape[1])
    assert _canvas_rgb(page, x, y) == _rgb_bytes(custom["rgb"][y, x])
    assert problems == []


def test_viewer_exposure_and_difference(browser, report):
    import numpy as np

    custom, reference = _sides(report / SHADED)
    rgb = custom["rgb"]
    # A grey-ish pixel whose doubled value is still below 1 and encodes differently.
    ys, xs = np.nonzero((rgb.min(axis=2) > 0.05) & (rgb.max(axis=2) < 0.3))
    x, y = int(xs[0]), int(ys[0])
    linear = rgb[y, x].astype(np.float64)
    page, problems = _open_viewer(browser, report / SHADED)
    before = _canvas_rgb(page, x, y)
    assert before == _rgb_bytes(linear)
    page.locator("#viewer-exposure").fill("1")
    assert page.locator("#viewer-exposure-value").inner_text() == "+1.0"
    after = _canvas_rgb(page, x, y)
    assert after == _rgb_bytes(2 * linear)
    assert all(a - b >= 20 for a, b in zip(after, before)), "one stop up doubles the linear value"
    page.keyboard.press("[")  # one stop down: back to 0
    assert page.locator("#viewer-exposure-value").inner_text() == "±0.0"
    assert _canvas_rgb(page, x, y) == before
    page.keyboard.press("]")
    page.keyboard.press("]")
    assert _canvas_rgb(page, x, y) == _rgb_bytes(4 * linear)

    # The difference view: |custom - reference| with its own exposure.
    dx, dy = _differing_pixel(custom["rgb"], reference["rgb"])
    diff = np.abs(custom["rgb"][dy, dx].astype(np.float64) - reference["rgb"][dy, dx])
    page.check("input[name=viewer-mode][value=difference]")
    shown, text = _label(page)
    assert shown == "difference" and text.startswith("|custom")
    assert _canvas_rgb(page, dx, dy) == _rgb_bytes(diff)
    page.locator("#viewer-diff-exposure").fill("3")
    assert page.locator("#viewer-diff-exposure-value").inner_text() == "+3.0"
    assert _canvas_rgb(page, dx, dy) == _rgb_bytes(8 * diff)
    assert problems == []


def test_viewer_zoom(browser, report):
    width = _exr_channels(report / SHADED / "reference.exr")["hit.t"].shape[1]
    page, problems = _open_viewer(browser, report / SHADED)
    canvas = page.locator("#viewer-canvas")
    assert canvas.evaluate("c => getComputedStyle(c).imageRendering") == "pixelated"
    assert _zoom(page) == 2 and page.locator("#viewer-zoom-value").inner_text() == "2×"
    page.click("#viewer-zoom-in")
    assert _zoom(page) == 4
    _hover(page, 10, 10)
    page.mouse.wheel(0, -100)
    page.wait_for_function("document.getElementById('viewer-zoom-value').textContent === '8×'")
    assert canvas.bounding_box()["width"] == width * 8
    page.keyboard.press("-")
    assert _zoom(page) == 4
    _set_zoom(page, 16)
    assert _zoom(page) == 16 and page.locator("#viewer-zoom-in").is_disabled()
    _set_zoom(page, 1)
    assert _zoom(page) == 1 and page.locator("#viewer-zoom-out").is_disabled()
    assert problems == []


@pytest.mark.parametrize("zoom", [1, 4])
def test_viewer_inspector_shaded(browser, report, zoom):
    import numpy as np

    custom, reference = _sides(report / SHADED)
    exact_index, exact_t = _exact(SHADED)
    disagree = np.argwhere(custom["index"] != reference["index"])[0]
    height, width = exact_t.shape
    pixels = [(width // 2, height // 2), (0, 0), (width - 1, height - 1), (int(disagree[1]), int(disagree[0]))]
    page, problems = _open_viewer(browser, report / SHADED)
    _set_zoom(page, zoom)
    for x, y in pixels:
        _hover(page, x, y)
        cells = _inspector(page)
        assert cells["pixel"] == f"({x}, {y})"
        for k, channel in enumerate("rgb"):
            c, r = float(custom["rgb"][y, x, k]), float(reference["rgb"][y, x, k])
            # Every digit in data-v: read back, each rounds to the EXR's float32.
            assert np.float32(float(cells[f"custom-{channel}"])) == np.float32(c)
            assert np.float32(float(cells[f"reference-{channel}"])) == np.float32(r)
            assert float(cells[f"reference-{channel}"]) == pytest.approx(r, rel=1e-6, abs=1e-12)
            assert float(cells[f"difference-{channel}"]) == pytest.approx(abs(c - r), abs=1e-6 * max(abs(c), abs(r)))
        for row, side in (("custom", custom), ("reference", reference)):
            assert _index(cells[f"{row}-index"]) == side["index"][y, x], (row, x, y)
            assert np.float32(float(cells[f"{row}-t"])) == side["t"][y, x], (row, x, y)
        assert _index(cells["exact-index"]) == exact_index[y, x]
        assert float(cells["exact-t"]) == exact_t[y, x], "float64, shortest round-trip form"
        shown = _inspector_text(page)
        for key in ("custom-r", "reference-g", "difference-b", "custom-t", "exact-t"):
            assert shown[key] == number(float(cells[key])), "shown: the page's one format (4 digits)"
        if custom["index"][y, x] == exact_index[y, x] >= 0:
            rel = abs(float(custom["t"][y, x]) - exact_t[y, x]) / abs(exact_t[y, x])
            assert float(cells["custom-t-err"]) == pytest.approx(rel, rel=2e-3, abs=1e-30)
        else:
            assert cells["custom-t-err"] == "–"
    assert cells["custom-index"] != cells["reference-index"], "the last pixel is one the two sides disagree on"

    # A click pins the pixel: the inspector keeps it while the pointer moves on.
    x, y = pixels[0]
    _hover(page, x, y)
    page.mouse.down()
    page.mouse.up()
    _hover(page, 3, 3)
    assert _inspector(page)["pixel"] == f"({x}, {y})"
    assert page.locator("#viewer-marker.pinned").is_visible()
    _hover(page, x, y)
    page.mouse.down()
    page.mouse.up()
    _hover(page, 3, 3)
    assert _inspector(page)["pixel"] == "(3, 3)"
    assert problems == []


@pytest.mark.parametrize("name", [HITS_ONLY, HITS_DISAGREE])
def test_viewer_without_shading(browser, report, name):
    import numpy as np

    custom, reference = _sides(report / name)
    assert custom["rgb"] is None and reference["rgb"] is None
    exact_index, exact_t = _exact(name)
    page, problems = _open_viewer(browser, report / name)
    assert not page.locator("#viewer-exposure").is_visible(), "no radiance: no exposure"
    assert page.locator(".viewer-no-radiance-note").is_visible()
    shown, text = _label(page)
    assert shown == "custom" and "sphere index" in text

    height, width = exact_t.shape
    hit = tuple(int(v) for v in np.argwhere(custom["index"] >= 0)[0])
    miss = tuple(int(v) for v in np.argwhere(custom["index"] < 0)[0])
    assert _canvas_rgb(page, hit[1], hit[0]) != _canvas_rgb(page, miss[1], miss[0]), "false colour: hit against miss"
    disagree = np.argwhere(custom["index"] != reference["index"])
    before = _canvas_all(page)
    page.keyboard.press("f")
    shown, text = _label(page)
    assert shown == "reference" and text.startswith("Mitsuba")
    after = _canvas_all(page)
    if len(disagree):
        y, x = (int(v) for v in disagree[0])
        changed = _canvas_rgb(page, x, y)
        page.keyboard.press("f")
        assert _canvas_rgb(page, x, y) != changed, "where the sphere index differs, the flicker shows it"
        page.keyboard.press("d")
        assert _canvas_rgb(page, x, y) == [255, 255, 255]
        same = np.argwhere(custom["index"] == reference["index"])[0]
        assert _canvas_rgb(page, int(same[1]), int(same[0])) == [0, 0, 0]
    else:
        assert after == before, "both sides name the same sphere everywhere: nothing changes"

    for y, x in (hit, miss, (height // 2, width // 2)):
        _hover(page, x, y)
        cells = _inspector(page)
        assert cells["pixel"] == f"({x}, {y})"
        assert cells["custom-r"] == cells["reference-g"] == cells["difference-b"] == "n/a"
        for row, side in (("custom", custom), ("reference", reference)):
            assert _index(cells[f"{row}-index"]) == side["index"][y, x]
            assert np.float32(float(cells[f"{row}-t"])) == side["t"][y, x]
        assert _index(cells["exact-index"]) == exact_index[y, x]
        assert float(cells["exact-t"]) == exact_t[y, x]
    assert problems == []


def test_viewer_shows_na_for_missing_hit_data(browser, report, tmp_path):
    """Older results without the exact oracle's arrays: the inspector says n/a."""
    import shutil

    from harness.report.html import STATIC_FILES
    from harness.report.viewer_data import GLOBAL

    for name in STATIC_FILES:
        shutil.copyfile(report / name, tmp_path / name)
    scene_dir = tmp_path / SHADED
    shutil.copytree(report / SHADED, scene_dir)
    script = scene_dir / "viewer_data.js"
    prefix = f"window.{GLOBAL} = "
    line = next(s for s in script.read_text().splitlines() if s.startswith(prefix))
    payload = json.loads(line[len(prefix):].rstrip(";"))
    for key in ("exact_t", "exact_index", "reference_t"):
        del payload["arrays"][key]
    script.write_text(f"{prefix}{json.dumps(payload)};\n")

    page, problems = _open_viewer(browser, scene_dir)
    _hover(page, 80, 60)
    cells = _inspector(page)
    assert cells["exact-index"] == cells["exact-t"] == cells["reference-t"] == "n/a"
    assert cells["custom-t-err"] == "–"
    assert cells["custom-index"] == "0" and float(cells["custom-t"]) > 0
    assert problems == []


def test_viewer_data_encoding_is_lossless():
    import numpy as np

    from harness.report.viewer_data import decode_array, encode_array

    f32 = np.array([0.1, np.inf, -np.inf, np.nan, 3.5], dtype=np.float32).astype(np.float64)
    f64 = np.array([0.1, 1 / 3, np.inf], dtype=np.float64)
    for values, dtype in ((f32, "float32"), (f64, "float64"), (np.array([-1, 0, 112]), "int8"),
                          (np.array([-1, 300]), "int16"), (np.array([-1, 1 << 20]), "int32")):
        record = encode_array(values)
        assert record["dtype"] == dtype
        np.testing.assert_array_equal(decode_array(record), values)


def test_index_filter_and_stage_badges(browser, report):
    page, problems = _open(browser, report / "index.html")
    rows = page.locator("table.scenes tbody tr")
    total = rows.count()
    page.fill("#filter-name", "far")
    visible = [r for r in range(total) if rows.nth(r).is_visible()]
    names = [rows.nth(r).get_attribute("data-name") for r in visible]
    assert names and all("far" in n for n in names)
    page.fill("#filter-name", "")
    page.select_option("#filter-status", "fail")
    statuses = {rows.nth(r).get_attribute("data-status") for r in range(total) if rows.nth(r).is_visible()}
    assert statuses == {"fail"}
    assert "shown" in page.locator("#filter-count").inner_text()
    far = page.locator('tr[data-name="far_sphere"] .stage.failed')
    assert {far.nth(i).inner_text() for i in range(far.count())} >= {"hits"}
    assert problems == []


# ---- the index: thumbnails, sorting, the previous run (harness/report/static/index.js) ----------------------

INDEX_SCENES = ["far_sphere", "far_small_sphere", "three_overlapping_spheres"]
"""A shaded scene, one without shading (with a stiff family: the stiff page's link) and one of three spheres."""
GOOD_PLUGIN = "from tests.plugins.faulty import correct as intersect\n"
BROKEN_PLUGIN = ("from tests.plugins.faulty import correct, far_root\n"
                 "def intersect(o, d, c, r, tmin, tmax):  # the far root wherever the scene has one sphere\n"
                 "    return (far_root if len(c) == 1 else correct)(o, d, c, r, tmin, tmax)\n")


@pytest.fixture(scope="module")
def index_runs(tmp_path_factory):
    """Two runs of the same plugin file, edited between them: first correct (all pass), then broken on the
    one-sphere scenes (two new failures). Returns (first run, second run) folders."""
    base = tmp_path_factory.mktemp("index")
    reports, plugin = base / "reports", base / "mine.py"
    runs = []
    for source, code in ((GOOD_PLUGIN, 0), (BROKEN_PLUGIN, 1)):
        plugin.write_text(source)
        assert main(["run", *INDEX_SCENES, "--intersector", f"{plugin}:intersect", "--reports", str(reports)]) == code
        runs.append((reports / "latest").resolve())
    return runs


def _visible_side(page, row) -> str:
    """Which of a row's two flip images is shown: "custom" or "reference"."""
    return page.evaluate("""(name) => {
        const flip = document.querySelector(`tr[data-name="${name}"] .flip`);
        const shown = Array.from(flip.querySelectorAll("img")).filter(i => getComputedStyle(i).visibility !== "hidden");
        return shown.length === 1 ? (shown[0].classList.contains("custom") ? "custom" : "reference") : "both";
    }""", row)


def test_index_thumbnails_load_and_flip(browser, index_runs):
    run = index_runs[1]
    page, problems = _open(browser, run / "index.html")
    assert _all_images_loaded(page)
    for name in INDEX_SCENES:
        row = page.locator(f'tr[data-name="{name}"]')
        widths = [row.locator(f"img.thumb.{side}").evaluate("i => i.naturalWidth")
                  for side in ("custom", "reference", "diff")]
        assert all(0 < w <= 120 for w in widths), (name, widths)
        assert _visible_side(page, name) == "custom"
    flip = page.locator('tr[data-name="far_sphere"] .flip')
    flip.hover()
    assert _visible_side(page, "far_sphere") == "reference" and "Mitsuba" in flip.inner_text()
    page.mouse.move(5, 5)
    assert _visible_side(page, "far_sphere") == "custom"
    flip.click()  # pinned: Mitsuba's stays when the pointer leaves
    page.mouse.move(5, 5)
    assert _visible_side(page, "far_sphere") == "reference"
    assert _visible_side(page, "three_overlapping_spheres") == "custom"
    page.click("#flip-all")
    assert {_visible_side(page, n) for n in INDEX_SCENES} == {"reference"}
    page.click("#flip-all")
    assert {_visible_side(page, n) for n in INDEX_SCENES} == {"custom"}
    assert problems == []


def test_index_sorts_by_the_worst_check(browser, index_runs):
    run = index_runs[1]
    records = json.loads((run / "results.json").read_text())["scenes"]
    fraction = {r["name"]: float(r["worst"]["fraction"]) for r in records}
    assert math.isinf(fraction["far_sphere"]) and fraction["three_overlapping_spheres"] < 1
    page, problems = _open(browser, run / "index.html")
    worst = page.locator("table.scenes thead th", has_text="worst check")
    cells = page.locator("table.scenes tbody.sortable td.worst")
    assert all("\n" not in t for t in cells.all_inner_texts()), "the worst check stays on one line"
    assert cells.nth(0).get_attribute("title").startswith("hits: custom_wrong")

    def order():
        return page.eval_on_selector_all("table.scenes tbody.sortable tr", "rows => rows.map(r => r.dataset.name)")

    worst.click()
    assert worst.get_attribute("aria-sort") == "descending"
    assert [fraction[n] for n in order()] == sorted(fraction.values(), reverse=True)
    worst.click()
    assert worst.get_attribute("aria-sort") == "ascending"
    assert order()[0] == "three_overlapping_spheres"
    assert [fraction[n] for n in order()] == sorted(fraction.values())
    assert page.locator("table.scenes tbody tr").last.get_attribute("data-name") == "stiff cases", "stays last"
    page.locator("table.scenes thead th", has_text="scene").first.click()
    assert order() == sorted(INDEX_SCENES)
    assert problems == []


def test_index_previous_run_marks_new_failures(browser, index_runs):
    first, second = index_runs
    page, problems = _open(browser, first / "index.html")
    assert page.locator("table.scenes thead th", has_text="previous run").count() == 0, "no previous run yet"
    assert "no previous run" in page.locator("nav.run-links").inner_text()
    page.close()

    page, problems_second = _open(browser, second / "index.html")
    assert page.locator("table.scenes thead th", has_text="previous run").count() == 1
    changes = {n: page.locator(f'tr[data-name="{n}"] td.previous').get_attribute("data-change") for n in INDEX_SCENES}
    assert changes == {"far_sphere": "new failure", "far_small_sphere": "new failure",
                       "three_overlapping_spheres": "same"}
    mark = page.locator('tr[data-name="far_sphere"] td.previous .change')
    assert mark.inner_text() == "new failure" and mark.evaluate("e => getComputedStyle(e).backgroundColor") != \
        "rgba(0, 0, 0, 0)"
    assert page.locator('tr[data-name="far_sphere"] td.previous .badge').inner_text() == "pass"
    assert page.locator('tr[data-name="three_overlapping_spheres"] td.previous .change').count() == 0
    nav = page.locator("nav.run-links")
    assert "2 new failures, 0 fixed" in nav.inner_text()
    nav.locator(f'a:has-text("{first.name}")').click()
    page.wait_for_load_state("load")
    assert page.url == (first / "index.html").as_uri()
    assert problems == problems_second == []


def test_index_links_to_the_stiff_page_and_charts_the_suite(browser, index_runs):
    run = index_runs[1]
    page, problems = _open(browser, run / "index.html")
    chart = page.locator('img[src="suite.png"]')
    assert chart.evaluate("i => i.naturalWidth") > 0
    nav = page.locator("nav.run-links")
    assert nav.bounding_box()["y"] < page.locator("table.scenes").bounding_box()["y"], "the links come first"
    nav.locator("a.stiff-link").click()
    page.wait_for_load_state("load")
    assert page.url.endswith("/stability.html") and page.locator("h1").inner_text().startswith("Stability")
    assert problems == []


def _check_index_consistent(page, summary: dict) -> None:
    """No page contradicts itself: under a passing headline no row or badge is styled as failing; a row's style
    is its status; a failing row names a failed stage or check; every stage badge is a stage with a check."""
    records = {s["name"]: s for s in summary["scenes"]}
    headline = page.locator("h1").first.inner_text().strip().lower()
    rows = page.locator("table.scenes tbody tr[data-name]")
    for k in range(rows.count()):
        row = rows.nth(k)
        name = row.get_attribute("data-name")
        if name not in records:
            continue  # the stiff row
        record = records[name]
        assert row.get_attribute("data-status") == record["status"], name
        badges = [row.locator(".stage").nth(i) for i in range(row.locator(".stage").count())]
        stages = [b.inner_text().strip() for b in badges]
        assert set(stages) <= set(record["checked_stages"]), (name, stages, record["checked_stages"])
        failed = [s for b, s in zip(badges, stages) if "failed" in b.get_attribute("class").split()]
        assert set(failed) == set(record["failed_stages"]) & set(stages), (name, failed)
        if record["status"] == "pass":
            assert not failed and "fail" not in row.locator(".badge").first.get_attribute("class").split(), name
    if headline == "pass":
        assert page.locator("table.scenes .badge.fail, table.scenes .stage.failed").count() == 0


def test_no_page_contradicts_itself(browser, report, index_runs):
    """A failing run (naive-f32 on every shipped scene), a passing and a failing run of a plugin: the index and
    every scene page of each agree with results.json and with their own headline."""
    for run in (report, *index_runs):
        summary = json.loads((run / "results.json").read_text())
        page, problems = _open(browser, run / "index.html")
        _check_index_consistent(page, summary)
        assert problems == []
        for record in summary["scenes"]:
            if record["status"] == "error":
                continue
            scene, problems = _open(browser, run / record["name"] / "index.html")
            heading = scene.locator("h1").first.inner_text()
            assert heading.strip().lower().endswith(record["status"]), (record["name"], heading)
            failing_rows = scene.locator("table.checks tr.fail, table.checks .badge.fail").count()
            assert (failing_rows > 0) == (record["status"] in ("fail", "xfail")), (record["name"], failing_rows)
            assert problems == []
            scene.close()
        page.close()
