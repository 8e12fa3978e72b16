"""Row blocks (harness.blocks) and what the report computes with them: every file and every per-pixel
result is the same, to the byte, whatever the block size, and the same as the whole-image computation it
replaced (the worst list's ranking, the viewer data's deflate stream)."""

from __future__ import annotations

import base64
import json
import zlib

import numpy as np
import pytest

import harness.blocks as blocks_module
from harness.blocks import blocks
from harness.compare.hits import AGREE_HIT, AGREE_MISS, BOTH_WRONG, CUSTOM_WRONG, REFERENCE_WRONG
from harness.report import pixels
from harness.report.figures import write_class_panels, write_error_map, write_pvalue_map, write_srgb_png
from harness.report.index_figures import write_thumbnails
from harness.report.viewer_data import GLOBAL, encode_array, viewer_payload, write_viewer_data

THRESHOLDS = {"pixel_abs_tol": 1e-4, "pixel_rel_tol": 1e-3, "t_rel_err_max": 1e-3, "t_rel_err_p99_max": 1e-5,
              "normal_err_max_rad": 1e-3}
BLOCK_SIZES = (1, 7, 64, 1 << 30)
"""Block sizes every result is compared across: one pixel, a few (blocks that split rows), a few rows, all."""


def test_blocks_cover_the_range_in_order():
    for count, per_item, block in ((10, 1, 3), (10, 4, 9), (7, 100, 5), (5, 1, 1 << 18)):
        slices = list(blocks(count, per_item, block))
        assert [i for s in slices for i in range(count)[s]] == list(range(count))
        assert all(s.stop - s.start == max(1, block // per_item) for s in slices[:-1])
    assert list(blocks(0)) == [slice(0, 0)], "one empty block, so that a loop that fills its results runs"


def _maps(rng, height=23, width=31):
    """A scene's maps with every test of pixels.CRITERIA failing somewhere, in clusters (so that the worst
    list skips pixels near its picks), and many equal values (ties in its ranking)."""
    n = height * width
    ray_class = rng.choice([AGREE_MISS, AGREE_HIT, AGREE_HIT, AGREE_HIT, CUSTOM_WRONG, REFERENCE_WRONG, BOTH_WRONG],
                           size=(height, width)).astype(np.int8)
    ray_class[5:12, 3:11] = CUSTOM_WRONG
    exact = np.where(ray_class.reshape(-1) == AGREE_MISS, -1, rng.integers(0, 3, n)).astype(np.int32)
    custom_index = np.where(rng.random(n) < 0.1, rng.integers(-1, 3, n), exact).astype(np.int32)
    reference = rng.choice([0.0, 0.25, 0.5], size=(height, width, 3))
    custom = reference + rng.choice([0.0, 0.0, 1e-6, 1e-3, 0.05], size=(height, width, 3))
    custom[2, 2, 1] = np.nan
    t_rel_err = rng.choice([0.0, 0.0, 0.0, 1e-7, 2e-3, 5e-3], size=(height, width))
    t_rel_err[15:20, 20:28] = 4e-3
    normal = rng.choice([0.0, 1e-5, 2e-3], size=n)
    pixel = rng.integers(0, n, 3 * n)
    traced = {kind: {"pixels": {"pixel": pixel, "wrong": rng.random(3 * n) < 0.3, "blocked": rng.random(3 * n) < 0.5},
                     "wrong_rays": [{"kind": kind, "pixel": int(pixel[0]), "label": "false occlusion"}]}
              for kind in ("shadow", "secondary")}
    over = (np.abs(custom - reference) > 1e-4).any(axis=2)
    return {"ray_class": ray_class, "custom_index": custom_index, "reference_index": exact, "exact_index": exact,
            "custom": custom, "reference": reference.astype(np.float32), "over_tolerance": over,
            "abs_err": np.abs(custom - reference).max(axis=2), "t_rel_err": t_rel_err, "normal_err": normal,
            "custom_normal": rng.normal(size=(n, 3)), "custom_t": rng.random(n).astype(np.float32),
            "custom_label": rng.integers(0, 5, n).astype(np.int8), "traced": traced,
            "p_map": rng.choice([0.0, 1e-9, 0.01, 0.5, 1.0, np.nan], size=(height, width))}  # a p-value map's


def _written(tmp_path, maps, block: int, monkeypatch) -> dict[str, bytes]:
    """Every file the report writes from ``maps``, and the per-pixel results, at block size ``block``."""
    monkeypatch.setattr(blocks_module, "BLOCK", block)
    folder = tmp_path / str(block)
    folder.mkdir()
    height, width = maps["ray_class"].shape
    write_srgb_png(folder / "custom.png", maps["custom"])
    write_error_map(folder / "abs_err.png", maps["abs_err"], 1e-4, "error", miss=maps["ray_class"] == AGREE_MISS,
                    other=maps["ray_class"] == CUSTOM_WRONG, over=maps["over_tolerance"])
    write_class_panels(folder / "classes.png", maps["ray_class"])
    write_pvalue_map(folder / "p_value.png", maps["p_map"], 1e-3)
    write_thumbnails(folder, maps)
    tests = pixels.measures(maps, THRESHOLDS, height * width)
    view = dict(maps, verdict=pixels.verdict_bits(tests, height * width))
    for kind in ("shadow", "secondary"):  # rays in no pixel order: a block's counts span the image
        view.update({f"{kind}_{k}": v for k, v in pixels.traced_counts(maps, kind, height * width).items()})
    write_viewer_data(folder / "viewer_data.js", "scene", view, (height, width),
                      {"worst": pixels.worst_pixels(maps, THRESHOLDS, tests, width)})
    files = {p.name: p.read_bytes() for p in folder.iterdir()}
    files["tests"] = repr({name: [m.tolist() for m in measure] for name, measure in tests.items()}).encode()
    return files


@pytest.mark.parametrize("shape, sizes", [((23, 31), BLOCK_SIZES), ((130, 140), (97, 1 << 30))],
                         ids=["small", "thumbnail shrunk"])
def test_the_report_is_the_same_at_any_block_size(tmp_path, rng, monkeypatch, shape, sizes):
    maps = _maps(rng, *shape)
    whole = _written(tmp_path, maps, sizes[-1], monkeypatch)
    assert len(whole) == 9
    for block in sizes[:-1]:
        assert _written(tmp_path, maps, block, monkeypatch) == whole, f"block {block}"


def test_the_ranked_pixels_are_the_first_of_a_stable_sort(rng, monkeypatch):
    monkeypatch.setattr(blocks_module, "BLOCK", 50)
    maps = _maps(rng)
    size = maps["ray_class"].size
    monkeypatch.setattr(pixels, "TOP_ROWS", 40)  # fewer than the candidates, so that blocks are cut short
    for name, measure in pixels.measures(maps, THRESHOLDS, size).items():
        fails, ratio = pixels._ratios(maps, THRESHOLDS, size, {k: pixels.traced_counts(maps, k, size)
                                                               for k in ("shadow", "secondary")}, slice(0, size))[name]
        ranked = np.where(np.isnan(ratio), -np.inf, ratio)
        rows = np.flatnonzero(np.isfinite(ratio) | fails)
        rows = rows[np.argsort(-ranked[rows], kind="stable")][:40]  # the whole-image ranking it replaced
        np.testing.assert_array_equal(measure.rows, rows, err_msg=name)
        np.testing.assert_array_equal(measure.fails, fails, err_msg=name)
        np.testing.assert_array_equal(measure.ratio, ratio[rows], err_msg=name)


def test_first_largest_with_ties_is_a_stable_sorts_first(rng):
    for trial in range(300):
        n = int(rng.integers(2, 400))
        k = int(rng.integers(1, n))
        values = rng.choice([-np.inf, 0.0, 0.0, 0.0, 1.0, 2.5, np.inf], size=n) if trial % 2 else rng.random(n)
        expected = np.sort(np.argsort(-values, kind="stable")[:k])
        np.testing.assert_array_equal(pixels._first_largest(values, k), expected, err_msg=f"n={n} k={k}")


def test_the_worst_list_needs_no_more_than_the_ranked_pixels_kept(rng, monkeypatch):
    """A test's picks are among its TOP_ROWS ranked pixels however its failures cluster: the list is the one
    every ranked pixel gives, for the tests together and for each alone (all PER_CRITERION of its picks)."""
    maps = _maps(rng, 60, 70)
    size = maps["ray_class"].size
    kept = pixels.measures(maps, THRESHOLDS, size)
    monkeypatch.setattr(pixels, "TOP_ROWS", size)
    every = pixels.measures(maps, THRESHOLDS, size)
    assert all(len(every[name].rows) > len(kept[name].rows) for name in pixels.CRITERIA), "more candidates"

    def worst(tests):
        return pixels.worst_pixels(maps, THRESHOLDS, tests, 70)

    assert worst(kept) == worst(every)
    for name in pixels.CRITERIA:
        alone = worst({name: kept[name]})
        assert alone == worst({name: every[name]}) and len(alone) == pixels.PER_CRITERION, name


def test_viewer_data_is_the_whole_array_deflated_once(rng, monkeypatch):
    monkeypatch.setattr(blocks_module, "BLOCK", 5)
    for values in (rng.random((9, 7, 3)), rng.random(100).astype(np.float32).astype(np.float64),
                   rng.integers(-1, 300, 64).astype(np.int32), rng.random(50) < 0.5):
        record = encode_array(values)
        raw = values.astype(np.dtype(record["dtype"]).newbyteorder("<")).tobytes()
        assert record["data"] == base64.b64encode(zlib.compress(raw, 1)).decode("ascii")


def test_viewer_data_file_is_json_dumps_of_the_payload(tmp_path, rng, monkeypatch):
    monkeypatch.setattr(blocks_module, "BLOCK", 11)
    maps, shape = _maps(rng), (23, 31)
    extra = {"worst": [{"x": 1, "ratio": None, "text": "é ×"}], "tolerances": THRESHOLDS}
    write_viewer_data(tmp_path / "v.js", "s", maps, shape, extra)
    payload = json.dumps(viewer_payload("s", maps, shape, extra), separators=(",", ":"), allow_nan=False)
    text = (tmp_path / "v.js").read_text(encoding="ascii")
    assert text.endswith(f"window.{GLOBAL} = {payload};\n") and text.count("\n") == 2


def test_viewer_data_that_fails_half_written_leaves_no_file(tmp_path, rng):
    maps = dict(_maps(rng), custom_t=np.zeros(23 * 31, dtype=complex))  # after arrays already written
    with pytest.raises(TypeError, match="cannot export"):
        write_viewer_data(tmp_path / "v.js", "s", maps, (23, 31))
    assert not (tmp_path / "v.js").exists()


def test_traced_counts_are_the_whole_images_bincounts(rng, monkeypatch):
    monkeypatch.setattr(blocks_module, "BLOCK", 13)
    size = 23 * 31
    pixel = np.concatenate([np.sort(rng.integers(0, size, 500)), rng.integers(-1, size + 1, 500)])  # out of range
    rays = {"pixel": pixel, "wrong": rng.random(1000) < 0.3, "blocked": rng.random(1000) < 0.5}
    counts = pixels.traced_counts({"traced": {"shadow": {"pixels": rays}}}, "shadow", size)
    known = (pixel >= 0) & (pixel < size)
    np.testing.assert_array_equal(counts["rays"], np.bincount(pixel[known], minlength=size))
    for key in ("wrong", "blocked"):  # the formula it replaced: weights, summed as float64
        np.testing.assert_array_equal(counts[key], np.bincount(pixel[known], weights=rays[key][known], minlength=size))


def test_traced_counts_past_a_byte_are_kept_whole(monkeypatch):
    """A byte a pixel while every count fits; a pixel with 300 rays (more than a uint8 holds), reached across
    blocks, turns the counts to int32 with every count kept."""
    monkeypatch.setattr(blocks_module, "BLOCK", 64)
    size = 50
    pixel = np.concatenate([np.arange(size), np.full(300, 7), np.arange(size)])
    rays = {"pixel": pixel, "wrong": np.zeros(len(pixel), bool), "blocked": pixel == 7}
    counts = pixels.traced_counts({"traced": {"shadow": {"pixels": rays}}}, "shadow", size)
    np.testing.assert_array_equal(counts["rays"], np.bincount(pixel, minlength=size))
    assert counts["rays"].dtype == np.int32 and counts["rays"][7] == 302 and counts["blocked"][7] == 302
    assert counts["wrong"].dtype == np.uint8 and not counts["wrong"].any()
    few = pixels.traced_counts({"traced": {"shadow": {"pixels": {k: v[:size] for k, v in rays.items()}}}},
                               "shadow", size)
    assert few["rays"].dtype == np.uint8 and (few["rays"] == 1).all()
