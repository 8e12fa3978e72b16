"""The HTML report in a real browser: Debian's Chromium, headless, driven by
Playwright (no browser download). Any console error or page error fails."""

from __future__ import annotations

import json
import os

import pytest

from harness.cli import main
from tests.browser_setup import find_chromium
from tests.conftest import SHIPPED_SCENES

pytestmark = pytest.mark.browser

# Flags from the machine notes: no background networking on a closed network.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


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


def test_stability_page(browser, report):
    page, problems = _open(browser, report / "stability.html")
    assert page.locator("h1").inner_text().startswith("Stability")
    families = json.loads((report / "results.json").read_text())["stability"]["families"]
    assert page.locator("table.stiff").count() == len(families) >= 1
    assert _all_images_loaded(page)
    assert problems == []


def test_scene_link_navigates(browser, report):
    page, problems = _open(browser, report / "index.html")
    page.click("text=far_sphere")
    page.wait_for_load_state("load")
    assert "far_sphere: FAIL" in page.locator("h1").inner_text()
    assert problems == []
