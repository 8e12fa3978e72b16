"""Shared fixtures. Tests that draw random numbers take the ``rng`` fixture,
whose seed is printed in the failure report."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

SHIPPED_SCENES = sorted(p.parent.name for p in DEFAULT_SCENES_DIR.glob(f"*/{SCENE_FILE}"))
SEED = int(os.environ.get("HARNESS_TEST_SEED", "20261213"))


@pytest.fixture
def rng(request) -> np.random.Generator:
    request.node.user_properties.append(("seed", SEED))
    return np.random.default_rng(SEED)


def pytest_runtest_makereport(item, call):
    if call.excinfo is not None:
        props = dict(item.user_properties)
        extra = ", ".join(f"{k}={v}" for k, v in props.items())
        if extra:
            item.add_report_section(call.when, "harness", f"reproduce with: {extra} (HARNESS_TEST_SEED)")


@pytest.fixture
def scenes_copy(tmp_path) -> Path:
    """A writable copy of the shipped scenes and their references."""
    dest = tmp_path / "scenes"
    shutil.copytree(DEFAULT_SCENES_DIR, dest)
    return dest


def write_scene(folder: Path, text: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SCENE_FILE
    path.write_text(text)
    return path


MINIMAL_SCENE = """
description = "test scene"

[camera]
eye = [0.0, 0.0, 5.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov = 40.0
fov_axis = "x"
width = 16
height = 12

[[sphere]]
center = [0.0, 0.0, 0.0]
radius = 1.0
material = "red"

[material.red]
type = "diffuse"
albedo = [0.8, 0.2, 0.2]

[[light]]
type = "point"
position = [2.0, 3.0, 4.0]
intensity = 10.0
"""


@pytest.fixture(scope="session")
def mitsuba_variant() -> str:
    """The variant the harness would choose here (llvm_ad_rgb, else scalar_rgb)."""
    from harness.reference.mitsuba_env import choose_variant

    return choose_variant().variant


VOLATILE_KEYS = {"seconds", "timings", "created_utc", "command", "shards", "run_id", "shard", "previous"}
"""What legitimately differs between two runs of the same inputs (``previous``: the run before each)."""


def stable_results(value):
    """``results.json`` content without timings, dates and the command line."""
    if isinstance(value, dict):
        return {k: stable_results(v) for k, v in value.items() if k not in VOLATILE_KEYS}
    if isinstance(value, list):
        return [stable_results(v) for v in value]
    return value


def check_report_file(path: Path, scene_name: str, shape: tuple[int, int]) -> str | None:
    """What is wrong with a file a run lists for a scene (None if nothing): an EXR must hold the hit layers at
    the scene's ``shape`` (height, width), a PNG must open (a render's not one flat colour), a page must name
    its scene, a script must be a non-empty assignment. The content that matters, not only that it exists."""
    import OpenEXR

    if not path.is_file():
        return "missing"
    if path.suffix == ".exr":
        with OpenEXR.File(str(path), separate_channels=True) as f:
            channels = {name: np.array(c.pixels) for name, c in f.channels().items()}
        if not {"hit.t", "hit.index"} <= set(channels):
            return f"an EXR without the hit layers ({sorted(channels)})"
        wrong = {name: c.shape for name, c in channels.items() if c.shape != tuple(shape)}
        return None if not wrong else f"EXR layers of another size than {shape}: {wrong}"
    if path.suffix == ".png":
        shows_content = drawn_png(path)  # opens it, whatever it shows
        # A render shows its spheres and a chart its axes; a difference or error map may rightly be all one
        # colour (no error).
        drawn = path.stem in ("custom", "reference", "thumb_custom", "thumb_reference") or "sweep" in path.stem
        return None if not drawn or shows_content else "an image of one flat colour"
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".html":
        return None if scene_name in text and "</html>" in text else "a page that does not name its scene"
    if path.suffix == ".js":
        return None if "=" in text and len(text) > 100 else "an empty script"
    return None


def drawn_png(path: Path) -> bool:
    """Whether ``path`` is a PNG that opens and shows more than one colour (a chart, a map with content)."""
    from PIL import Image

    with Image.open(path) as image:
        image.load()
        return image.format == "PNG" and any(low != high for low, high in image.convert("RGB").getextrema())


def write_readme_sample(readme: Path, start: str, args: list[str], printed: list[str]) -> None:
    """Replace the ```text block after the marker ``start`` in ``readme`` with ``$ harness ARGS`` and the lines
    a real run printed (the generated samples of the README: tests/test_console.py, tests/test_bench_scale.py)."""
    text = readme.read_text()
    head, rest = text.split(start, 1)
    before, _, after = rest.split("```", 2)
    block = "\n".join([f"$ harness {' '.join(args)}", *printed])
    readme.write_text(f"{head}{start}{before}```text\n{block}\n```{after}")
    print(f"wrote {len(printed)} lines into {readme}")
