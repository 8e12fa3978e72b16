"""Per-ray verdicts against the exact oracle."""

from __future__ import annotations

import numpy as np

from harness.compare.classify import (
    AMBIGUOUS,
    CORRECT,
    FALSE_HIT,
    FALSE_MISS,
    NONFINITE,
    WRONG_ROOT,
    WRONG_SPHERE,
    classify,
    ulp_distance,
)
from harness.custom.intersect import INTERSECTORS
from harness.oracle import exact_intersect
from tests.plugins.faulty import far_root


def _judge(t, index, o, d, c, r, precision="f32"):
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    return classify(t, index, oracle, o, d, c, r, 0.0, precision=precision)


def test_ulp_distance():
    one = np.float32(1)
    assert ulp_distance(np.float32([1, 1]), np.float32([1, np.nextafter(one, np.float32(2))]), "f32").tolist() == [0, 1]
    assert ulp_distance(np.float32([-0.0]), np.float32([0.0]), "f32").tolist() == [0]
    assert ulp_distance(np.float32([np.nextafter(np.float32(0), one)]), np.float32([-np.nextafter(np.float32(0), one)]),
                        "f32").tolist() == [2]
    assert np.isnan(ulp_distance(np.float32([np.inf]), np.float32([1]), "f32")[0])


def test_labels_on_hand_made_answers():
    o = np.float32([[0, 0, 5]] * 6)
    d = np.float32([[0, 0, -1], [0, 3, -1], [0, 0, -1], [0, 0, -1], [0, 0, -1], [0, 0, -1]])
    c = np.float32([[0, 0, 0], [0, 0, -3]])
    r = np.float32([1, 1])
    t = np.float32([4, 5, np.inf, 7, 6, np.nan])
    index = np.int32([0, 0, -1, 1, 0, 0])
    result = _judge(t, index, o, d, c, r)
    assert result.label.tolist() == [CORRECT, FALSE_HIT, FALSE_MISS, WRONG_SPHERE, WRONG_ROOT, NONFINITE]
    assert result.ulp_error[0] == 0


def test_tangent_disagreement_is_ambiguous():
    # Exactly tangent (the oracle says hit at t = 5); missing it is within the band.
    o, d = np.float32([[-5, 1, 0]]), np.float32([[1, 0, 0]])
    result = _judge(np.float32([np.inf]), np.int32([-1]), o, d, np.float32([[0, 0, 0]]), np.float32([1]))
    assert result.label.tolist() == [AMBIGUOUS]


def test_far_sphere_textbook_float32_has_false_hits_and_misses(rng):
    n = 4000
    o = np.zeros((n, 3), np.float32) + np.float32([0, 0, 1000])
    target = rng.uniform(-1.1, 1.1, (n, 3)) * [1, 1, 0]
    d = ((target - o) / 1000).astype(np.float32)
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    counts = {}
    for name in ("naive-f32", "rtg-f32"):
        t, index = INTERSECTORS[name](o, d, c, r, 0.0, np.inf)
        counts[name] = _judge(t, index, o, d, c, r)
    naive, rtg = counts["naive-f32"], counts["rtg-f32"]
    assert naive.counts()["false hit"] + naive.counts()["false miss"] > 20
    assert rtg.wrong.sum() == 0
    assert np.nanmax(rtg.ulp_error) <= 8 < np.nanmedian(naive.ulp_error)


def test_far_root_is_a_wrong_root(rng):
    o = rng.uniform(-0.5, 0.5, (500, 3)).astype(np.float32) + np.float32([0, 0, 6])
    d = np.float32([[0, 0, -1]] * 500)
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    t, index = far_root(o, d, c, r, 0.0, np.inf)
    labels = _judge(t, index, o, d, c, r, "f64").label
    hit = index >= 0
    assert (labels[hit] == WRONG_ROOT).mean() > 0.99
