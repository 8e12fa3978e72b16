"""Diagnoses name recognisable convention errors; examples show the first rays of each error class."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import harness.compare.diagnose as diagnosis
from harness.compare.diagnose import diagnose, examples
from harness.compare.judge import judge, oracle_for
from harness.custom.intersect import INTERSECTORS
from harness.records import NONFINITE, Query

GOOD = INTERSECTORS["rtg-f64"]


def _query(rng, n=400, tmin=1.0, tmax=np.inf, z=6.0):
    """Rays from a cloud around (0, 0, z) towards a unit sphere at the origin and a second one at z = -4,
    directions of length 0.2..5."""
    o = (rng.uniform(-0.5, 0.5, (n, 3)) + [0, 0, z]).astype(np.float32)
    target = rng.uniform(-1.2, 1.2, (n, 3)) * [1, 1, 0]
    d = ((target - o) / 6 * rng.uniform(0.2, 5, (n, 1))).astype(np.float32)
    return Query(o, d, np.float32([[0, 0, 0], [0, 0, -4]]), np.float32([1, 1]), tmin, tmax)


def _diagnoses(query, function):
    hits = query.answer(function)
    return {d.name: d for d in diagnose(query, judge(query, hits, oracle_for(query)), oracle_for(query))}


def test_a_correct_answer_has_none(rng):
    assert _diagnoses(_query(rng), GOOD) == {}


@pytest.mark.parametrize("name,fault", [
    ("t is a distance", lambda o, d, c, r, tmin, tmax: (
        lambda t, i: (t * np.linalg.norm(d.astype(np.float64), axis=1), i))(*GOOD(o, d, c, r, tmin, tmax))),
    ("behind origin", lambda o, d, c, r, tmin, tmax: GOOD(o, d, c, r, -np.inf, tmax)),
    ("below tmin", lambda o, d, c, r, tmin, tmax: GOOD(o, d, c, r, 0.0, tmax)),
    ("beyond tmax", lambda o, d, c, r, tmin, tmax: GOOD(o, d, c, r, tmin, np.inf)),
    ("finite t on a miss", lambda o, d, c, r, tmin, tmax: (
        lambda t, i: (np.where(i < 0, 0.0, t), i))(*GOOD(o, d, c, r, tmin, tmax))),
    ("non-finite t", lambda o, d, c, r, tmin, tmax: (
        lambda t, i: (np.where(i >= 0, np.nan, t), i))(*GOOD(o, d, c, r, tmin, tmax))),
])
def test_each_convention_error_is_named(rng, name, fault):
    # The near sphere's front surface lies at parametric t of about 5 / |d|, 1 to 25: tmin = 5 puts hits on
    # both sides of it, tmax = 2 cuts some off; from inside the near sphere (z = 0) its near root is behind.
    tmin, tmax, z = {"below tmin": (5.0, np.inf, 6.0), "beyond tmax": (0.0, 2.0, 6.0),
                     "behind origin": (0.0, np.inf, 0.0)}.get(name, (0.0, np.inf, 6.0))
    found = _diagnoses(_query(rng, tmin=tmin, tmax=tmax, z=z), fault)
    assert name in found, found
    assert found[name].rays > 0 and str(found[name].rays) in found[name].text
    assert found[name].record() == {"name": name, "rays": found[name].rays, "text": found[name].text}


def test_examples_show_the_first_rays_of_each_error_class(rng):
    query = _query(rng)
    hits = query.answer(lambda o, d, c, r, tmin, tmax: (lambda t, i: (t, np.where(i >= 0, 1 - i, i)))(
        *GOOD(o, d, c, r, tmin, tmax)))  # every hit names the other sphere
    oracle = oracle_for(query)
    first = examples(query, judge(query, hits, oracle), oracle, per_class=2)
    assert [e["class"] for e in first] == ["wrong sphere", "wrong sphere"]
    e = first[0]
    assert e["index"] == 1 - e["exact_index"] and e["origin"] == [float(x) for x in query.origins[e["ray"]]]


# Hand-built answers with closed-form t, so each boundary is hit exactly. diagnose reads only these attributes.
def _judged(t, index, *, directions=None, tmin=0.0, tmax=np.inf, label=None, same=None, rel_err=None,
            exact=None):
    from types import SimpleNamespace as NS
    n = len(t)
    query = NS(tmin=tmin, tmax=tmax, directions=np.zeros((n, 3)) if directions is None else directions)
    judged = NS(hits=NS(t_param=np.asarray(t), index=np.asarray(index)),
                classification=NS(label=np.zeros(n, np.int8) if label is None else np.asarray(label)),
                same_sphere=np.zeros(n, bool) if same is None else np.asarray(same),
                rel_err=np.full(n, np.nan) if rel_err is None else np.asarray(rel_err, np.float64))
    oracle = NS(t_float64=np.ones(n) if exact is None else np.asarray(exact, np.float64))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no floating-point warning escapes (the module uses no errstate)
        return [d.record() for d in diagnose(query, judged, oracle)]


def test_the_range_diagnoses_at_their_exact_boundaries():
    # tmin = 0.5, tmax = 2: t = 0 and 0.25 lie in [0, tmin), t = tmin and t = tmax are inside the range.
    found = _judged([-1.0, 0.0, 0.25, 0.5, 2.0, 3.0, np.inf, 1.0], [0, 0, 0, 0, 1, 1, -1, -1], tmin=0.5, tmax=2.0)
    assert found == [
        {"name": "behind origin", "rays": 1, "text": "1 hits lie behind the ray origin (t < 0): the near root is "
                                                     "taken without checking it against tmin"},
        {"name": "below tmin", "rays": 2, "text": "2 hits lie in [0, tmin): roots below tmin = 0.5 are accepted "
                                                  "(tmin ignored, or taken as 0)"},
        {"name": "beyond tmax", "rays": 1, "text": "1 hits lie beyond tmax = 2"},
        {"name": "finite t on a miss", "rays": 1, "text": "1 misses return a finite t (a miss returns t = inf)"},
    ]


def test_t_at_zero_with_tmin_zero_is_no_error():
    assert _judged([0.0, 1.0], [0, 0], tmin=0.0) == []


def test_tmax_is_compared_in_float64_against_a_float32_t():
    # float32(1 + 2**-23) > 1.0000001, but 1.0000001 rounds to that same float32.
    found = _judged(np.float32([1 + 2**-23]), [0], tmax=1.0000001)
    assert found == [{"name": "beyond tmax", "rays": 1, "text": "1 hits lie beyond tmax = 1"}]


def test_non_finite_t_text():
    found = _judged([np.nan, 1.0], [0, 0], label=[NONFINITE, 0])
    assert found == [{"name": "non-finite t", "rays": 1, "text": "1 rays return NaN, or an infinite t with a hit"}]


def _distance_text(matches, rows):
    return (f"on {matches} of {rows} hits on the right sphere t = |d| t_exact: t is measured along the normalized "
            "direction; return the parametric t = t_distance / |d| (p = o + t d)")


def test_t_is_distance_on_a_single_ray():
    # |d| = 2 and t = 2 t_exact: the one right-sphere hit says t is a distance.
    found = _judged([6.0], [0], directions=np.float32([[0, 0, -2]]), same=[True], rel_err=[1.0], exact=[3.0])
    assert found == [{"name": "t is a distance", "rays": 1, "text": _distance_text(1, 1)}]


def test_t_is_distance_on_exactly_the_share():
    # 9 of the 10 right-sphere hits with a finite rel_err have |d| = 2 and t = 2 t_exact: exactly DISTANCE_SHARE.
    # Ray 10 is a right-sphere hit with t = inf (rel_err inf), ray 11 a hit on another sphere: neither counts.
    d = np.float32([[0, 0, -2]] * 9 + [[0, 0, -1]] * 3)
    t = [2.0] * 9 + [1.0, np.inf, 5.0]
    found = _judged(t, [0] * 12, directions=d, same=[True] * 11 + [False], rel_err=[1.0] * 9 + [0.0, np.inf, 0.5],
                    exact=[1.0] * 12)
    assert found == [{"name": "t is a distance", "rays": 9, "text": _distance_text(9, 10)}]


def test_unit_directions_never_tell_t_is_a_distance():
    assert _judged([3.0], [0], directions=np.float32([[0, 0, -1]]), same=[True], rel_err=[0.0], exact=[3.0]) == []


def test_the_direction_length_is_taken_in_float64():
    # d = (1, 1, 0): |d| = sqrt 2 in float64, float32 rounds it down by 1.7e-8 relative. t / t_exact / |d| is
    # 1 + 1e-3 - 5e-9: a match in float64, not against the float32 length.
    length = np.sqrt(2.0)
    found = _judged([length * (1 + 1e-3 - 5e-9)], [0], directions=np.float32([[1, 1, 0]]), same=[True],
                    rel_err=[0.4], exact=[1.0])
    assert found == [{"name": "t is a distance", "rays": 1, "text": _distance_text(1, 1)}]


def test_first_examples_keep_the_first_of_each_class_in_ray_order():
    """Joined from tiles in any order: per class the ``per_class`` lowest rays, classes in the order of
    diagnose.ERRORS."""
    first, second = (diagnosis.LABELS[code] for code in diagnosis.ERRORS[:2])
    found = [{"class": second, "ray": 40}, {"class": first, "ray": 9}, {"class": first, "ray": 3},
             {"class": first, "ray": 7}, {"class": first, "ray": 5}]
    assert [(e["class"], e["ray"]) for e in diagnosis.first_examples(found, per_class=2)] == [
        (first, 3), (first, 5), (second, 40)]
    assert [e["ray"] for e in diagnosis.first_examples(found, per_class=1)] == [3, 40]
