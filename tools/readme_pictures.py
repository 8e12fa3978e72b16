"""The README's pictures, regenerated from real runs: `make readme-pictures`.

A run of a faulty intersector (the far root of the closest sphere, a classic bug:
``tests/plugins/faulty.py:far_root``) on a few shipped scenes, with the stiff stage
of the stiff scenes among them, opened in Debian's Chromium (headless, driven by
Playwright) at 1400 px: the index, the worst scene's page and the stability page
are captured to ``docs/img/``. Nothing here is drawn by hand; run it again after a
change to the report and commit the pictures.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "img"
SCENES = ["single_flat_sphere", "far_sphere", "three_overlapping_spheres", "mirror_ball", "far_small_sphere"]
PLUGIN = "tests.plugins.faulty:far_root"
VIEWPORT = {"width": 1400, "height": 900}
PICTURES = {"index.png": "index.html", "scene.png": None, "stability.png": "stability.html"}
"""Picture -> page of the run (None: the page of the first failing scene)."""


def run_harness(reports: Path) -> Path:
    """The run folder of ``harness run`` of :data:`PLUGIN` on :data:`SCENES` (it fails: exit 1)."""
    done = subprocess.run([sys.executable, "-m", "harness", "run", *SCENES, "--intersector", PLUGIN,
                           "--scenes", "reference_scenes", "--reports", str(reports)],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode != 1:
        sys.exit(f"readme_pictures: expected a failing run (exit 1), got {done.returncode}:\n{done.stderr}")
    return (reports / "latest").resolve()


def capture(run_dir: Path) -> list[Path]:
    sys.path.insert(0, str(ROOT))
    from playwright.sync_api import sync_playwright

    from tests.browser_setup import CHROMIUM_ARGS, find_chromium

    chromium = find_chromium()
    if chromium is None:
        sys.exit("readme_pictures: Chromium not found (`make test` installs it as root)")
    summary = json.loads((run_dir / "results.json").read_text())
    failing = next(s["name"] for s in summary["scenes"] if s["status"] == "fail")
    OUT.mkdir(parents=True, exist_ok=True)
    written = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport=VIEWPORT)
        for picture, target in PICTURES.items():
            url = (run_dir / (target or f"{failing}/index.html")).as_uri()
            page.goto(url)
            page.wait_for_load_state("networkidle")
            path = OUT / picture
            page.screenshot(path=str(path), clip={"x": 0, "y": 0, **VIEWPORT})
            written.append(path)
        browser.close()
    return written


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for path in capture(run_harness(Path(tmp))):
            print(f"wrote {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
