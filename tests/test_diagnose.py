"""Diagnoses name recognisable convention errors; examples show the first rays of each error class."""

from __future__ import annotations

import numpy as np
import pytest

from harness.compare.diagnose import diagnose, examples
from harness.compare.judge import judge, oracle_for
from harness.custom.intersect import INTERSECTORS
from harness.records import Query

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
