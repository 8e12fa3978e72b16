"""The index page's parts that need no browser: the worst check as a fraction of its limit, the previous run's
lookup and what changed since, the thumbnails and the suite chart (harness/report/history.py,
harness/report/index_figures.py, harness/results.py). The page itself: tests/test_report_browser.py."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from PIL import Image

from harness.report.history import (
    CHANGED,
    FIXED,
    MAX_RUNS_SEARCHED,
    NEW_FAILURE,
    SAME,
    add_previous,
    change_of,
    find_previous_run,
)
from harness.report.index_figures import (
    DIFF_DECADES,
    THUMB_MAX_PX,
    Panel,
    bar_panels,
    write_suite_chart,
    write_thumbnails,
)
from harness.results import format_fraction, header, worst_check, worst_text, write_results


@pytest.mark.parametrize(("fraction", "text"), [
    (0.37, "0.37×"), (0.0099, "0.0099×"), (2.44, "2.4×"), (9.96, "10×"), (12.3, "12×"), (1234.4, "1234×"),
    (3.14e-7, "3.1e-7×"), (2.5e5, "2.5e5×"), (1e-4, "1e-4×"), (0.0, "0×"), (1.0, "1×"),
    # Near the limit, as many digits as it takes to tell a pass from a fail.
    (1.004, "1.004×"), (0.9996, "0.9996×"), (1.0000004, "1.0000004×"),
    (math.inf, "∞×"), (math.nan, "∞×"), (-math.inf, "-∞×"), (-2.5, "-2.5×"),
    # The edges of the exponent form: 1e4 is the first value with one, 1e-3 the first without.
    (1e4, "1e4×"), (9999.4, "9999×"), (1e-3, "0.001×"), (9.99e-4, "1e-3×"),
    # Two digits wherever they show the side of the limit; at most twelve, even where those do not.
    (1.23456, "1.2×"), (0.87654, "0.88×"), (1 + 1e-12, "1×"),
])
def test_fraction_formatting(fraction, text):
    assert format_fraction(fraction) == text


def test_fraction_never_hides_the_side_of_the_limit():
    for fraction in np.linspace(0.95, 1.05, 1001):
        shown = float(format_fraction(fraction).rstrip("×"))
        assert (shown > 1) == (fraction > 1) or abs(fraction - 1) < 1e-6, fraction
        assert len(format_fraction(fraction)) <= 12


def _check(metric, value, limit, passed=None):
    passed = value <= limit if passed is None else passed
    return {"stage": "hits", "metric": metric, "value": value, "limit": limit, "key": f"{metric}_max",
            "passed": passed, "reason": "why"}


def test_worst_check_and_its_line():
    checks = [_check("t_rel_err_p99", 3.7e-10, 1e-9), _check("silhouette_ulps", 1.0, 32.0)]
    worst = worst_check(checks)
    assert worst["metric"] == "t_rel_err_p99" and worst["fraction"] == pytest.approx(0.37)
    assert (worst["stage"], worst["key"]) == ("hits", "t_rel_err_p99_max")
    keyless = {k: v for k, v in checks[0].items() if k != "key"}  # a record from before checks had keys
    assert worst_check([keyless])["key"] == ""
    assert (worst["failing"], worst["checks"]) == (0, 2)
    assert worst_text(worst) == "t_rel_err_p99 0.37×"
    # Past a limit of 0 the count says more than an infinite multiple; it outranks any finite fraction.
    failing = checks + [_check("custom_wrong", 128.0, 0.0), _check("rel_err", 24.0, 2.0)]
    worst = worst_check(failing)
    assert worst_text(worst) == "custom_wrong 128 > 0" and worst["failing"] == 2
    assert worst_text(worst_check([_check("custom_wrong", 0.0, 0.0)])) == "custom_wrong 0 = 0"
    assert worst_text(worst_check([_check("custom_wrong", 1.0, 0.0)])) == "custom_wrong 1 > 0", "one is over"
    # results.json writes non-finite values as strings; a NaN is the worst there is.
    read_back = json.loads(json.dumps(checks + [_check("abs_err_max", "nan", 0.1, passed=False)]))
    worst = worst_check(read_back)
    assert worst["metric"] == "abs_err_max" and math.isinf(worst["fraction"])
    assert worst_text(worst) == "abs_err_max nan"
    assert worst_check([]) is None and worst_text(None) == "no check"


def test_change_of_status():
    assert change_of("pass", "fail") == change_of("xfail", "error") == change_of("pass", "xpass") == NEW_FAILURE
    assert change_of("fail", "pass") == change_of("error", "xfail") == FIXED
    assert change_of("pass", "xfail") == change_of("fail", "error") == CHANGED
    assert change_of("fail", "fail") == change_of("pass", "pass") == SAME


def _scene(name, status, fraction=0.5):
    return {"name": name, "status": status, "seconds": 1.0,
            "checks": [_check("t_rel_err_p99", fraction * 1e-9, 1e-9, passed=status in ("pass", "xpass"))]}


def _run(folder, intersector, scenes, *, mtime, matrix_part=""):
    """A run folder with a results.json of ``scenes`` ((name, status) pairs), written at ``mtime``."""
    folder.mkdir(parents=True)
    summary = {**header("test"), "intersector": intersector, "verdict": "pass",
               "scenes": [_scene(n, s) for n, s in scenes]}
    if matrix_part:
        part = folder / matrix_part
        part.mkdir()
        write_results(part, summary)
        summary = {**header("test"), "verdict": "pass", "entrants": [{"intersector": intersector, "dir": matrix_part}]}
    write_results(folder, summary)
    os.utime(folder / "results.json", (mtime, mtime))
    return folder


def test_previous_run_is_the_last_written_of_the_same_intersector(tmp_path):
    reports = tmp_path / "reports"
    older = _run(reports / "20260101T000000Z-1", "mine", [("a", "pass"), ("b", "pass")], mtime=1000)
    # Started later (its name sorts last), but finished before `newer`: the time written decides.
    _run(reports / "20260101T000009Z-2", "mine", [("a", "pass")], mtime=1500)
    newer = _run(reports / "20260101T000005Z-3", "mine", [("a", "fail"), ("b", "pass")], mtime=2000)
    _run(reports / "20260101T000006Z-4", "other", [("a", "pass")], mtime=3000)  # another intersector
    _run(reports / "20260101T000007Z-5", "mine", [("z", "pass")], mtime=3100)  # no scene in common
    broken = reports / "20260101T000008Z-6"
    broken.mkdir()
    (broken / "results.json").write_text("{ not json")
    os.utime(broken / "results.json", (3200, 3200))
    (reports / "stiff-run").mkdir()  # no results.json: not a run folder
    (reports / "latest").symlink_to(broken.name)
    current = reports / "20260101T000010Z-7"
    current.mkdir()

    found = find_previous_run(reports, "mine", ["a", "b"], exclude=[current])
    assert found.folder == newer and found.label == newer.name
    assert [s["status"] for s in found.summary["scenes"]] == ["fail", "pass"]
    assert find_previous_run(reports, "mine", ["b"], exclude=[current, newer]).folder == older
    assert find_previous_run(reports, "nobody", ["a"]) is None
    assert find_previous_run(tmp_path / "missing", "mine", ["a"]) is None


def test_previous_run_inside_a_run_of_several_intersectors(tmp_path):
    reports = tmp_path / "reports"
    _run(reports / "20260101T000000Z-1", "mine", [("a", "pass")], mtime=1000)
    matrix = _run(reports / "20260101T000001Z-2", "mine", [("a", "fail")], mtime=2000, matrix_part="mine")
    found = find_previous_run(reports, "mine", ["a"])
    assert found.folder == matrix / "mine" and found.label == f"{matrix.name}/mine"
    # A part of the run being written looks past the run it belongs to.
    assert find_previous_run(reports, "mine", ["a"], exclude=[matrix]).folder.name == "20260101T000000Z-1"


def test_the_search_reads_only_the_newest_folders(tmp_path):
    reports = tmp_path / "reports"
    _run(reports / "old", "mine", [("a", "pass")], mtime=1000)
    for k in range(MAX_RUNS_SEARCHED):
        _run(reports / f"other-{k}", "other", [("a", "pass")], mtime=2000 + k)
    assert find_previous_run(reports, "mine", ["a"]) is None


def test_add_previous_records_each_change(tmp_path):
    reports = tmp_path / "reports"
    _run(reports / "before", "mine", [("a", "pass"), ("b", "fail"), ("c", "pass"), ("d", "fail")], mtime=1000)
    run_dir = reports / "now"
    run_dir.mkdir()
    summary = {"scenes": [_scene("a", "fail"), _scene("b", "pass"), _scene("c", "pass"), _scene("d", "error"),
                          _scene("e", "pass")]}
    add_previous(summary, run_dir, find_previous_run(reports, "mine", "abcde", exclude=[run_dir]))
    changes = {s["name"]: s["previous"] and s["previous"]["change"] for s in summary["scenes"]}
    assert changes == {"a": NEW_FAILURE, "b": FIXED, "c": SAME, "d": CHANGED, "e": None}
    assert summary["previous"]["changes"] == {NEW_FAILURE: 1, FIXED: 1, CHANGED: 1, SAME: 1}
    assert summary["previous"]["new_scenes"] == 1 and summary["previous"]["index"] == "../before/index.html"
    assert summary["scenes"][0]["previous"]["worst"]["fraction"] == pytest.approx(0.5)
    empty = {"scenes": [_scene("a", "pass")]}
    add_previous(empty, run_dir, None)
    assert empty["previous"] is None and empty["scenes"][0]["previous"] is None


# ---- thumbnails and charts ------------------------------------------------------------------------------------

def _png(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def test_thumbnails_shrink_keep_one_wrong_pixel_and_show_nan(tmp_path):
    height, width = 150, 200
    custom = np.full((height, width, 3), 0.18)
    reference = custom.copy()
    custom[77, 51] = 0.9  # one pixel off: max-pooled, it stays visible in the shrunk difference
    custom[10, 10, 1] = np.nan
    maps = {"ray_class": np.ones((height, width), dtype=np.int8), "custom": custom, "reference": reference}
    files = write_thumbnails(tmp_path, maps)
    assert set(files) == {"thumb_custom", "thumb_reference", "thumb_diff"}
    diff = _png(tmp_path / files["thumb_diff"])
    assert diff.shape == (75, 100, 3) and max(diff.shape[:2]) <= THUMB_MAX_PX
    assert diff[77 // 2, 51 // 2].sum() > 300, "the wrong pixel is bright"
    assert (diff[5, 5] == (255, 0, 255)).all(), "a NaN is magenta"
    assert diff[40, 80].sum() < 30, f"no difference: black (below {10 ** DIFF_DECADES[0]})"
    assert (_png(tmp_path / files["thumb_custom"])[5, 5] == (255, 0, 255)).all()


def test_thumbnails_of_a_scene_without_shading(tmp_path):
    ray_class = np.ones((12, 16), dtype=np.int8)
    ray_class[0, :] = 0
    ray_class[6, 8] = 2  # custom wrong
    index = np.where(ray_class.reshape(-1) == 0, -1, 0)
    files = write_thumbnails(tmp_path, {"ray_class": ray_class, "custom_index": index, "reference_index": index})
    scale = THUMB_MAX_PX // 16  # a tiny image is enlarged by a whole factor
    diff = _png(tmp_path / files["thumb_diff"])
    assert diff.shape == (12 * scale, 16 * scale, 3)
    assert tuple(diff[6 * scale, 8 * scale]) == (0xFF, 0x3B, 0x30), "custom wrong in the class map's red"
    custom = _png(tmp_path / files["thumb_custom"])
    assert tuple(custom[0, 0]) == (34, 34, 34) and tuple(custom[-1, -1]) != (34, 34, 34), "miss grey, hit coloured"


def _boxes(fig, texts):
    renderer = fig.canvas.get_renderer()
    return [t.get_window_extent(renderer) for t in texts if t.get_text().strip() and t.get_visible()]


def test_suite_chart_one_quantity_per_axis_and_no_label_overprints(tmp_path):
    names = [f"scene_with_a_rather_long_name_{k}" for k in range(18)]
    rng = np.random.default_rng(3)
    values = [list(10.0 ** rng.uniform(-16, 0, len(names))) for _ in range(2)] + [list(rng.uniform(0, 5, 18))]
    values[0][3] = 0.0
    values[1][4] = None
    panels = [Panel("wrong rays, share", values[0]), Panel("p99 relative t error", values[1], limits=[1e-9] * 18),
              Panel("time, s", values[2], log=False)]
    fig = bar_panels(names, panels)
    fig.canvas.draw()
    axes = fig.axes
    assert [ax.get_xlabel() for ax in axes] == [p.label for p in panels], "one quantity per axis, each labelled"
    labels = _boxes(fig, axes[0].get_yticklabels())
    assert len(labels) == len(names)
    assert not any(a.overlaps(b) for i, a in enumerate(labels) for b in labels[i + 1:]), "names overprint"
    for k, ax in enumerate(axes):
        written = _boxes(fig, ax.texts)
        assert len(written) == len(names)
        assert not any(a.overlaps(b) for i, a in enumerate(written) for b in written[i + 1:]), f"panel {k}"
        ticks = [ax.transData.transform((line.get_xdata()[0], line.get_ydata()[0]))[0] for line in ax.lines]
        if panels[k].limits:
            assert len(ticks) == len(names), "every limit marked"
            assert all(box.x0 > x for box, x in zip(written, ticks)), "a value is written across its limit's tick"
        if k + 1 < len(axes):
            right_edge = axes[k + 1].get_window_extent().x0
            assert all(box.x1 < right_edge for box in written), f"panel {k}'s values run into the next panel"
    assert max(box.x1 for box in labels) < axes[0].get_window_extent().x0, "names sit left of the first panel"

    records = [{"name": n, "status": "fail" if k == 0 else "pass", "seconds": 0.5,
                "metrics": {"hits": {"rays": 100, "custom_wrong": 3 if k == 0 else 0, "t_rel_err_p99": 1e-12}},
                "checks": [_check("t_rel_err_p99", 1e-12, 1e-9)]} for k, n in enumerate(names[:3])]
    write_suite_chart(tmp_path / "suite.png", records)
    assert Image.open(tmp_path / "suite.png").size[1] > 100
