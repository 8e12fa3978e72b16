"""What a scene page says, without a browser: the checks ranked (harness.report.scene_page), the per-pixel
verdicts and the worst pixels (harness.report.pixels), and the expectation a scene's own [expect] records
(harness.run.scene_expectation, harness.scene_file.expect_reason)."""

from __future__ import annotations

import numpy as np
import pytest

from harness.compare.hits import AGREE_HIT, AGREE_MISS, CUSTOM_WRONG
from harness.records import CORRECT, FALSE_HIT
from harness.report.pixels import BITS, PER_CRITERION, SPREAD_PX, measures, verdict_bits, worst_pixels
from harness.report.scene_page import check_rows, how_far
from harness.scene_file import NO_EXPECT_REASON, expect_reason

THRESHOLDS = {"pixel_abs_tol": 1e-4, "pixel_rel_tol": 1e-3, "t_rel_err_max": 1e-3, "t_rel_err_p99_max": 1e-5,
              "normal_err_max_rad": 1e-3}
H, W = 6, 20


def _maps():
    """A 20 x 6 image, every ray hitting sphere 0: one wrong primary ray at (3, 1), one pixel over the
    radiance tolerance at (10, 2), one normal over its limit at (15, 4), one wrong shadow ray at (5, 5) (of two
    traced there); everything else within its limits."""
    n = H * W
    ray_class = np.full((H, W), AGREE_HIT, dtype=np.int8)
    ray_class[1, 3] = CUSTOM_WRONG
    ray_class[0, 0] = AGREE_MISS
    index = np.zeros(n, dtype=np.int32)
    index[0] = -1
    custom_index = index.copy()
    custom_index[1 * W + 3] = 1
    reference = np.full((H, W, 3), 0.5)
    custom = reference + 1e-6
    custom[2, 10] += 0.01
    over = np.zeros((H, W), bool)
    over[2, 10] = True
    t_rel_err = np.full((H, W), 1e-7)
    t_rel_err[3, 7] = 5e-4  # the largest t error: within t_rel_err_max
    normal = np.full(n, 1e-5)
    normal[4 * W + 15] = 0.02
    label = np.full(n, CORRECT, dtype=np.int8)
    label[1 * W + 3] = FALSE_HIT
    pixels = np.array([5 * W + 5, 5 * W + 5, 5 * W + 6])
    traced = {"shadow": {"pixels": {"pixel": pixels, "wrong": np.array([True, False, False]),
                                    "blocked": np.array([True, False, True])},
                         "wrong_rays": [{"kind": "shadow", "pixel": 5 * W + 5, "label": "false occlusion"}]}}
    return {"ray_class": ray_class, "custom_index": custom_index, "reference_index": index, "exact_index": index,
            "custom": custom, "reference": reference, "over_tolerance": over, "t_rel_err": t_rel_err,
            "normal_err": normal, "custom_label": label, "traced": traced}


def test_verdict_bits_are_the_judges_per_pixel_verdicts():
    maps = _maps()
    tests = measures(maps, THRESHOLDS, H * W)
    bits = verdict_bits(tests, H * W).reshape(H, W)
    assert bits[1, 3] == BITS["primary"]
    assert bits[2, 10] == BITS["radiance"]
    assert bits[4, 15] == BITS["normal"]
    assert bits[5, 5] == BITS["shadow"] and bits[5, 6] == 0, "one of its shadow rays is wrong; its neighbour's not"
    assert bits[3, 7] == 0, "a t error within t_rel_err_max passes the pixel"
    assert np.count_nonzero(bits) == 4


def test_worst_pixels_lead_with_wrong_rays_then_the_largest_failures():
    maps = _maps()
    tests = measures(maps, THRESHOLDS, H * W)
    worst = worst_pixels(maps, THRESHOLDS, tests, W)
    first = [(w["x"], w["y"], w["test"]) for w in worst[:4]]
    assert first[:2] == [(3, 1, "primary"), (5, 5, "shadow")], "wrong rays first"
    assert set(first[2:]) == {(10, 2, "radiance"), (15, 4, "normal")}
    assert worst[0]["text"] == "primary ray: false hit" and worst[0]["ratio"] is None
    assert worst[1]["text"] == "1 of 2 shadow rays wrong: false occlusion"
    radiance = next(w for w in worst if w["test"] == "radiance")
    assert radiance["ratio"] == pytest.approx(0.01 / (1e-4 + 1e-3 * 0.5), rel=1e-3)
    assert [w["passed"] for w in worst] == sorted(w["passed"] for w in worst), "failing pixels first"
    assert all(not w["passed"] for w in worst[:4]) and all(w["passed"] for w in worst[4:])
    t = next(w for w in worst if w["test"] == "t")
    assert (t["x"], t["y"]) == (7, 3) and t["passed"], "the nearest miss of the t test"
    pixels = [(w["x"], w["y"]) for w in worst]
    assert len(pixels) == len(set(pixels)), "one entry per pixel"
    for name in tests:
        picks = [(w["x"], w["y"]) for w in worst if w["test"] == name]
        assert len(picks) <= PER_CRITERION
        assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) > SPREAD_PX
                   for k, a in enumerate(picks) for b in picks[:k]), f"{name}: spread out"


def test_a_pixel_listed_for_a_passing_test_shows_the_tests_it_fails():
    maps = _maps()
    maps["t_rel_err"][2, 10] = 9e-4  # the radiance failure also has the largest t error
    tests = measures(maps, THRESHOLDS, H * W)
    entry = next(w for w in worst_pixels(maps, THRESHOLDS, tests, W) if (w["x"], w["y"]) == (10, 2))
    assert entry["test"] == "radiance" and not entry["passed"]
    t = next(w for w in worst_pixels(maps, THRESHOLDS, tests, W) if w["test"] == "t")
    assert (t["x"], t["y"]) != (10, 2), "the t test lists its next pixel instead"


def test_checks_failing_first_worst_first_with_how_far():
    checks = [{"metric": "a", "value": 5e-6, "limit": 1e-5, "passed": True},
              {"metric": "b", "value": 3.0, "limit": 0.0, "passed": False},
              {"metric": "c", "value": 2e-4, "limit": 1e-4, "passed": False},
              {"metric": "d", "value": 9e-6, "limit": 1e-5, "passed": True}]
    rows = check_rows(checks)
    assert [r["metric"] for r in rows] == ["b", "c", "d", "a"]
    assert [r["how_far"] for r in rows] == ["3 over a limit of 0", "2× the limit", "0.9 of the limit",
                                            "0.5 of the limit"]
    assert how_far(float("nan"), 1.0, False) == "not finite"
    assert how_far(0.0, 0.0, True) == "at the limit (0)"


def test_expect_reason_is_the_scene_files_comment(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text('description = "x"\n\n# Measured: the textbook form\n# loses the ring.\n[expect]\n'
                     'naive-f32 = "fail"\nstable-f32 = "fail"  # cancels at the rim\n')
    assert expect_reason(scene, "naive-f32") == "Measured: the textbook form loses the ring."
    assert expect_reason(scene, "stable-f32") == "cancels at the rim", "a comment on the line wins"
    scene.write_text('[expect]\nnaive-f32 = "fail"\n')
    assert expect_reason(scene, "naive-f32") == NO_EXPECT_REASON
    assert expect_reason(tmp_path / "missing.toml", "naive-f32") == NO_EXPECT_REASON


EXPECT_COMMENTS = """description = "x"

  # Measured: the textbook form
#loses the ring.
[expect]
embree-AVX = "fail"  # see issue #12: t = -b/a cancels
"quoted-f32" = "fail"  # a quoted key
plain-f32 = "fail"
  [notes]
plain-f32 = "x"  # not the reason: under [notes]
"""


@pytest.mark.parametrize("name,reason", [
    ("embree-AVX", "see issue #12: t = -b/a cancels"),  # the first entry; '#' and '=' in the comment
    ("quoted-f32", "a quoted key"),
    ("plain-f32", "Measured: the textbook form loses the ring."),  # [expect] ends at an indented table
    ("absent-f32", "Measured: the textbook form loses the ring."),
])
def test_expect_reason_reads_the_comment_as_written(tmp_path, name, reason):
    """The comment after the key (a quoted key, a name ending in X, '#' and '=' inside it) or, for a key with
    none, the comment lines above [expect] (indented, or with no space after '#'); [expect] ends at the next table
    header, indented or not. No [expect] at all: the placeholder."""
    scene = tmp_path / "scene.toml"
    scene.write_text(EXPECT_COMMENTS, encoding="utf-8")
    assert expect_reason(scene, name) == reason, EXPECT_COMMENTS
    scene.write_text('description = "x"\n# a comment, but no [expect]\n', encoding="utf-8")
    assert expect_reason(scene, name) == NO_EXPECT_REASON


def test_expect_reason_is_utf8_whatever_the_locale(tmp_path):
    """The scene file is UTF-8 on every machine: a comment with Šidák and × reads the same under the C locale
    with Python's UTF-8 mode off (a user's server, a minimal container), in a fresh interpreter."""
    import os
    import subprocess
    import sys

    import harness
    scene = tmp_path / "scene.toml"
    scene.write_text("# Šidák-corrected, × 2 the limit\n[expect]\nnaive-f32 = \"fail\"\n", encoding="utf-8")
    want = "Šidák-corrected, × 2 the limit"
    assert expect_reason(scene, "naive-f32") == want
    env = dict(os.environ, LC_ALL="C", LANG="C", PYTHONUTF8="0", PYTHONCOERCECLOCALE="0",
               PYTHONPATH=os.path.dirname(os.path.dirname(harness.__file__)))
    code = ("import locale, sys; from pathlib import Path; from harness.scene_file import expect_reason; "
            "print(locale.getpreferredencoding(False)); print(ascii(expect_reason(Path(sys.argv[1]), 'naive-f32')))")
    locale_encoding, got = subprocess.run([sys.executable, "-c", code, str(scene)], env=env, capture_output=True,
                                          text=True, check=True).stdout.splitlines()
    assert "utf" not in locale_encoding.lower(), f"the C locale is {locale_encoding} here: the test shows nothing"
    assert got == ascii(want), (locale_encoding, got)


def test_a_scene_expectation_is_recorded_with_where_it_is_declared():
    from harness.entrants import resolve
    from harness.run import scene_expectation
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

    scene = load_scene(DEFAULT_SCENES_DIR / "many_spheres" / SCENE_FILE)
    record = scene_expectation(scene, resolve("naive-f32"))
    assert record["verdict"] == "fail" and record["reason"].startswith("Measured: the textbook discriminant")
    assert record["source"].endswith("many_spheres/scene.toml: [expect] naive-f32")
    assert scene_expectation(scene, resolve("rtg-f32")) is None, "expected to pass: no expectation to show"
