"""Per-ray verdicts against the exact oracle."""

from __future__ import annotations

import numpy as np

from harness.compare.classify import (
    AMBIGUOUS,
    CORRECT,
    FALSE_HIT,
    FALSE_MISS,
    NONFINITE,
    OUT_OF_CONTRACT,
    SILHOUETTE,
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
    disagree = naive.counts()["false hit"] + naive.counts()["false miss"] + naive.counts()["silhouette"]
    assert disagree > 20 and np.nanmax(np.abs(naive.silhouette_ulps)) > 8  # beyond the band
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


def test_contract_violations_are_their_own_class():
    """Hits outside [tmin, tmax] and a finite t on a miss are out of contract, whatever the geometry."""
    o = np.float32([[0, 0, 5]] * 4)
    d = np.float32([[0, 0, -1]] * 4)
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    oracle = exact_intersect(o, d, c, r, 1.0, 5.0)
    t = np.float32([4, 0.5, 6, 3])      # right; below tmin; beyond tmax; a miss with a finite t
    index = np.int32([0, 0, 0, -1])
    result = classify(t, index, oracle, o, d, c, r, 1.0, 5.0, precision="f32")
    assert result.label.tolist() == [CORRECT, OUT_OF_CONTRACT, OUT_OF_CONTRACT, OUT_OF_CONTRACT]
    assert result.wrong.tolist() == [False, True, True, True]


def test_silhouette_distance_is_measured_in_ulps_and_limited():
    """Rays aimed just inside a unit sphere's silhouette, 1000 units away, all missed: within 8 ulps of
    |o - c| + |o| they are ambiguous, within the silhouette limit a 'silhouette', deeper a false miss; the
    recorded distance is negative (inside) and matches the aim."""
    unit = 2.0**-23 * 2000  # |o - c| + |o| = 2000
    depth_ulps = np.array([4.0, 20.0, 200.0])
    n = len(depth_ulps)
    o = np.float32([[0, 0, 1000]] * n)
    y = 1 - depth_ulps * unit  # the exact line passes at this distance from the centre
    d = (np.stack([np.zeros(n), y, -np.full(n, 1000.0)], axis=1)).astype(np.float32)
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    assert (oracle.index == 0).all()
    result = classify(np.full(n, np.inf, np.float32), np.full(n, -1, np.int32), oracle, o, d, c, r, 0.0,
                      precision="f32", band_ulps=8, silhouette_ulps=32)
    assert result.label.tolist() == [AMBIGUOUS, SILHOUETTE, FALSE_MISS]
    assert np.isnan(result.silhouette_ulps[0])  # ambiguous: not a silhouette disagreement
    assert -24 < result.silhouette_ulps[1] < -16 and -240 < result.silhouette_ulps[2] < -160


def test_float64_ulp_distance_is_exact():
    """Float64 bit patterns reach 2^62: counted in integers, not rounded through float64 (which loses up to
    512 ulps, and reported 1023-ulp errors for exact float64 answers)."""
    x = np.float64([1e300, 3.0, -2.5])
    for k in (1, 2, 17, 1000):
        y = x.copy()
        for _ in range(k):
            y = np.nextafter(y, np.inf)
        assert ulp_distance(x, y, "f64").tolist() == [k] * 3
    assert ulp_distance(np.float64([-0.0]), np.float64([0.0]), "f64").tolist() == [0]
    tiny = np.nextafter(0.0, 1.0)
    assert ulp_distance(np.float64([-tiny]), np.float64([tiny]), "f64").tolist() == [2]


def test_the_judge_asks_only_the_pairs_of_each_answer(monkeypatch, rng):
    """O(N) memory: classifying never builds the oracle's (rays x spheres) arrays; it asks the oracle's gaps for
    the ray's pair with the sphere of either answer only, the oracle's own once (the first entrant), then only
    where an entrant names another sphere."""
    from harness.oracle import OracleResult

    def refuse(self):
        raise AssertionError("classify built an (N, M) array")

    monkeypatch.setattr(OracleResult, "_every_pair", property(refuse))
    asked = []
    pair_geometry = OracleResult.pair_geometry
    monkeypatch.setattr(OracleResult, "pair_geometry",
                        lambda self, rows, spheres: asked.append(len(rows)) or pair_geometry(self, rows, spheres))
    o = (rng.uniform(-1, 1, (3000, 3)) + [0, 0, 12]).astype(np.float32)
    d = (rng.uniform(-0.2, 0.2, (3000, 3)) + [0, 0, -1]).astype(np.float32)
    c = rng.uniform(-2.5, 2.5, (300, 3)).astype(np.float32)
    r = rng.uniform(0.1, 0.3, 300).astype(np.float32)
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    hits = int((oracle.index >= 0).sum())
    for name, entrant in (("far_root", far_root), ("naive-f32", INTERSECTORS["naive-f32"])):
        t, index = entrant(o, d, c, r, 0.0, np.inf)
        asked.clear()
        classify(t, index, oracle, o, d, c, r, 0.0, precision="f32")
        other = int(((np.asarray(index) >= 0) & (np.asarray(index) != oracle.index)).sum())
        assert sum(asked) <= (hits if name == "far_root" else 0) + other, (name, asked)


def test_a_nan_t_on_a_miss_is_non_finite():
    """The classify docstring promises "NaN t anywhere": a miss (index -1) that returns NaN is non-finite, not
    a correct miss (a mutant that only looked at hits survived the suite once)."""
    o = np.array([[0.0, 0.0, 5.0], [0.0, 3.0, 5.0]], dtype=np.float32)
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]], dtype=np.float32)  # the second misses
    c, r = np.zeros((1, 3), dtype=np.float32), np.ones(1, dtype=np.float32)
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    assert list(oracle.index) == [0, -1]
    label = classify(np.array([np.nan, np.nan]), np.array([-1, -1]), oracle, o, d, c, r, 0.0,
                     precision="f32").label
    assert list(label) == [NONFINITE, NONFINITE], label


def test_a_t_past_the_chords_midpoint_is_the_wrong_root_to_the_last_float32_ulp():
    """The wrong-root rule at its boundary: an answer on the exact sphere is the far root when it lies nearer
    the far root than the near one, that is past the chord's midpoint -b'/a, which is rational in the
    float32 inputs: float32 answers a few ulps either side of it (seed 11), against that rule in exact
    rational arithmetic. The judge's own arithmetic is float64 (a float32 d.d would move the midpoint by
    about an ulp and flip some of them). Labels are int8."""
    from fractions import Fraction

    rng = np.random.default_rng(11)
    n = 300
    o = (rng.uniform(-0.3, 0.3, (n, 3)) + [0, 0, 6]).astype(np.float32)
    d = (rng.uniform(-0.05, 0.05, (n, 3)) + [0, 0, -1]).astype(np.float32) * np.float32(1.3)
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    midpoint = [-sum(Fraction(float(f)) * Fraction(float(x)) for f, x in zip(oi, di))
                / sum(Fraction(float(x)) ** 2 for x in di) for oi, di in zip(o, d)]
    m32 = np.array([float(m) for m in midpoint], dtype=np.float32)
    for step in (-3, -1, 0, 1, 3):
        t = m32.copy()
        for _ in range(abs(step)):
            t = np.nextafter(t, np.float32(np.inf if step > 0 else -np.inf))
        classification = _judge(t, np.zeros(n, np.int32), o, d, c, r)
        assert classification.label.dtype == np.int8
        expected = np.array([WRONG_ROOT if Fraction(float(ti)) > m else CORRECT
                             for ti, m in zip(t, midpoint)])
        tie = np.array([Fraction(float(ti)) == m for ti, m in zip(t, midpoint)])
        got = classification.label
        assert np.array_equal(got[~tie], expected[~tie]), (step, np.flatnonzero(got[~tie] != expected[~tie])[:5])
        assert {WRONG_ROOT, CORRECT} >= set(got.tolist())


def test_a_grazing_ray_answered_with_its_far_root_is_ambiguous_and_a_deeper_one_the_wrong_root():
    """Rays that pass k float32 ulps inside the unit sphere's silhouette, answered with their far root: within
    a few ulps (the roots within the band of each other, so the ray in the band) ambiguous, never the wrong
    root; deeper, the wrong root; answered with the exact root, correct though in the band. Beside them rays
    with 1000-long directions, which must not change that."""
    c, r = np.zeros((1, 3), np.float32), np.ones(1, np.float32)
    for k, expected in ((1, AMBIGUOUS), (16, AMBIGUOUS), (64, AMBIGUOUS), (256, WRONG_ROOT), (4096, WRONG_ROOT)):
        y = np.float32(1) - np.float32(k) * np.float32(2.0**-24)
        o = np.float32([[-5, y, 0]] + [[0, 0, 5]] * 20)
        d = np.float32([[1, 0, 0]] + [[0, 0, -1000]] * 20)
        oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
        f = o.astype(np.float64)
        a, b = (d.astype(np.float64) ** 2).sum(axis=1), (f * d).sum(axis=1)
        far = (-2 * b / a - oracle.t_float64).astype(np.float32)  # Vieta: the far root
        label = classify(far, np.zeros(len(o), np.int32), oracle, o, d, c, r, 0.0, precision="f32").label
        assert label[0] == expected and (label[1:] == WRONG_ROOT).all(), (k, label[:3])
        right = classify(oracle.t_float32, oracle.index, oracle, o, d, c, r, 0.0, precision="f32")
        assert (right.label == CORRECT).all() and right.in_band[0] == (expected == AMBIGUOUS), k


def test_the_edges_of_the_rules_by_hand():
    """Along z from z = 5 through the unit sphere at the origin (roots 4 and 6, midpoint 5, all exact): t = 5
    at the chord's midpoint is as near one root as the other, so not the wrong root; a t equal to tmin or tmax
    is inside the contract's closed interval."""
    o, d = np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]])
    c, r = np.float32([[0, 0, 0]]), np.float32([1])
    assert _judge(np.float32([5]), np.int32([0]), o, d, c, r).label.tolist() == [CORRECT]
    for tmin, tmax in ((4.0, np.inf), (0.0, 4.0)):
        oracle = exact_intersect(o, d, c, r, tmin, tmax)
        label = classify(np.float32([4]), np.int32([0]), oracle, o, d, c, r, tmin, tmax, precision="f32").label
        assert label.tolist() == [CORRECT], (tmin, tmax)


def test_a_wrong_sphere_whose_root_ties_the_exact_one_is_ambiguous_whichever_sphere_is_first():
    """Two unit spheres 5e-6 apart along 20 rays of direction length 1000 (their roots within the band of
    each other, about 9.5e-6 in world units here, measured along each ray): an answer that names the other
    one is ambiguous, not a wrong sphere, with the nearer sphere first or second in the scene; one whose
    roots lie 0.01 apart stays a wrong sphere."""
    n = 20
    o, d = np.float32([[0, 0, 5]] * n), np.float32([[0, 0, -1000]] * n)
    for gap, expected in ((5e-6, AMBIGUOUS), (0.01, WRONG_SPHERE)):
        for near, far in ((0, 1), (1, 0)):
            c = np.zeros((2, 3), np.float32)
            c[far, 2] = -gap
            r = np.float32([1, 1])
            oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
            assert (oracle.index == near).all()
            t_far = np.full(n, (4 + gap) / 1000, np.float32)
            label = classify(t_far, np.full(n, far, np.int32), oracle, o, d, c, r, 0.0, precision="f32").label
            assert (label == expected).all(), (gap, near, label[:2])


def test_a_root_on_an_end_of_the_interval_makes_a_disputed_answer_ambiguous():
    """Along z from z = 5 through the unit sphere (roots 4 and 6): with tmin = 4 or tmax = 4 the exact hit
    lies on an end of the search interval, where it tips with the last ulp, so an answer of a miss is
    ambiguous; with the interval [0, inf) it is a false miss."""
    o, d = np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]])
    c, r = np.float32([[0, 0, 0]]), np.float32([1])
    for tmin, tmax, expected in ((4.0, np.inf, AMBIGUOUS), (0.0, 4.0, AMBIGUOUS), (0.0, np.inf, FALSE_MISS)):
        oracle = exact_intersect(o, d, c, r, tmin, tmax)
        label = classify(np.float32([np.inf]), np.int32([-1]), oracle, o, d, c, r, tmin, tmax,
                         precision="f32").label
        assert label.tolist() == [expected], (tmin, tmax)


def test_only_the_sphere_in_front_excuses_a_wrong_sphere():
    """Along z from z = 5: sphere 0 at the origin, hit squarely at t = 4, and sphere 1 at (1, 0, -3), grazed
    at t = 8 behind it. An answer of sphere 1 at t = 8 lost a robust hit: a wrong sphere, not ambiguous and
    not a silhouette choice (the grazed sphere behind excuses nothing). With the exact sphere grazed instead
    (sphere 0 moved to (1, 0, 0)) and sphere 1 hit squarely behind it, the same kind of answer is ambiguous:
    the exact hit may vanish with the last ulp. And a hit claimed in front, on the sphere the ray starts on
    (a self-hit next to the origin of a spawned ray), is excused by that sphere's own edge."""
    o, d = np.float32([[0, 0, 5]]), np.float32([[0, 0, -1]])
    r = np.float32([1, 1])
    for c, answer, expected in (([[0, 0, 0], [1, 0, -3]], (8, 1), WRONG_SPHERE),
                                ([[1, 0, 0], [0, 0, -3]], (7, 1), AMBIGUOUS)):
        c = np.float32(c)
        oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
        assert oracle.index.tolist() == [0], c
        result = classify(np.float32([answer[0]]), np.int32([answer[1]]), oracle, o, d, c, r, 0.0,
                          precision="f32")
        assert result.label.tolist() == [expected], (c.tolist(), result.label, result.silhouette_ulps)
    o, d = np.float32([[0, 0, 1]]), np.float32([[0, 0, 1]])  # on sphere 0's surface, outward
    c = np.float32([[0, 0, 0], [0, 0, 5]])
    oracle = exact_intersect(o, d, c, r, 1e-4, np.inf)
    assert oracle.index.tolist() == [1] and oracle.t_float64.tolist() == [3.0]
    result = classify(np.float32([2e-4]), np.int32([0]), oracle, o, d, c, r, 1e-4, precision="f32")
    assert result.label.tolist() == [AMBIGUOUS]


def test_a_wrong_sphere_just_inside_the_exact_spheres_silhouette_is_a_silhouette_choice():
    """The ray passes 20 ulps (of eps32 (|o - c| + |o|)) inside sphere 0's silhouette, past the band (8) and
    within silhouette_ulps (32); sphere 1 behind it is hit squarely. An answer of sphere 1 lost that shallow
    hit: a silhouette choice, measured on sphere 0's silhouette (about -20 ulps)."""
    from harness.compare.classify import DEFAULT_SILHOUETTE_ULPS, EPS

    unit = 2 * EPS["f32"] * np.hypot(5.0, 1.0)  # |o - c| + |o|, the centre at the origin
    h = np.float32(1 - 20 * unit)
    o, d = np.float32([[0, h, 5]]), np.float32([[0, 0, -1]])
    c, r = np.float32([[0, 0, 0], [0, 1, -3]]), np.float32([1, 1])
    oracle = exact_intersect(o, d, c, r, 0.0, np.inf)
    assert oracle.index.tolist() == [0]
    result = classify(np.float32([7]), np.int32([1]), oracle, o, d, c, r, 0.0, precision="f32")
    assert result.label.tolist() == [SILHOUETTE], result
    assert -21 < result.silhouette_ulps[0] < -19 and DEFAULT_SILHOUETTE_ULPS >= 21
