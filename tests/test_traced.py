"""harness.compare.traced: shadow and secondary rays judged against closed-form answers (a unit sphere at the
origin, rays along +z), each kind of error planted once and named in the record the scene page shows."""

from __future__ import annotations

import numpy as np
import pytest

from harness.compare.classify import DEFAULT_BAND_ULPS, DEFAULT_SILHOUETTE_ULPS
from harness.compare.traced import WRONG_RAYS_MAX, judge_traced
from harness.records import MISS, Hits, Query

TOLERANCES = {"precision": "f32", "band_ulps": DEFAULT_BAND_ULPS, "silhouette_ulps": DEFAULT_SILHOUETTE_ULPS}
CENTERS, RADII = np.zeros((1, 3), np.float32), np.ones(1, np.float32)


def _query(origins_xy, tmax: float) -> Query:
    """Rays from z = -3 along +z (the unit sphere's near root at t = 2 on the axis) at the given (x, y)."""
    origins = np.array([[x, y, -3.0] for x, y in origins_xy], np.float32)
    directions = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (len(origins), 1))
    return Query(origins, directions, CENTERS, RADII, 0.0, tmax)


def _hits(t_param, index) -> Hits:
    return Hits(np.array(t_param, np.float32), np.array(index, np.int32))


def test_each_shadow_error_is_counted_and_recorded_with_its_pixel():
    # Blocked on the axis (exact t = 2), open at x = 3; the entrant: right, a leak, a false occlusion,
    # and a NaN blocker.
    query = _query([(0, 0), (0, 0), (3, 0), (0, 0.5)], tmax=10.0)
    answer = _hits([2.0, np.inf, 2.0, np.nan], [0, MISS, 0, 0])
    pixels = np.array([10, 11, 12, 13])
    judged = judge_traced([(query, answer, pixels)], "shadow", **TOLERANCES)
    assert judged["metrics"] == {"shadow_rays": 4, "shadow_ambiguous": 0, "shadow_false_occlusions": 1,
                                 "shadow_leaks": 1, "shadow_contract_violations": 1, "shadow_wrong": 3}
    assert judged["pixels"]["pixel"].tolist() == [10, 11, 12, 13]
    assert judged["pixels"]["wrong"].tolist() == [False, True, True, True]
    assert judged["pixels"]["blocked"].tolist() == [True, False, True, True]
    leak, occlusion, nonfinite = judged["wrong_rays"]
    assert [r["label"] for r in judged["wrong_rays"]] == ["leak", "false occlusion", "non-finite t"]
    assert [r["pixel"] for r in judged["wrong_rays"]] == [11, 12, 13]
    assert leak["origin"] == [0.0, 0.0, -3.0] and leak["direction"] == [0.0, 0.0, 1.0] and leak["tmax"] == 10.0
    assert leak["t"] == np.inf and leak["index"] == MISS and leak["exact_index"] == 0
    assert leak["exact_t"] == pytest.approx(2.0, rel=1e-12)
    assert occlusion["t"] == 2.0 and occlusion["index"] == 0 and occlusion["exact_index"] == MISS
    assert occlusion["exact_t"] == np.inf
    assert all(r["kind"] == "shadow" for r in judged["wrong_rays"])


def test_a_blocker_beyond_tmax_breaks_the_contract():
    # The sphere is at t = 2, beyond tmax = 1.5: no blocker in range; an entrant that ignores tmax reports it.
    query = _query([(0, 0), (0, 0)], tmax=1.5)
    judged = judge_traced([(query, _hits([2.0, np.inf], [0, MISS]), np.array([0, 1]))], "shadow", **TOLERANCES)
    assert judged["metrics"]["shadow_contract_violations"] == 1 and judged["metrics"]["shadow_wrong"] == 1
    assert judged["metrics"]["shadow_false_occlusions"] == judged["metrics"]["shadow_leaks"] == 0
    (record,) = judged["wrong_rays"]
    assert record["label"] == "blocker beyond tmax (out of contract)" and record["tmax"] == 1.5


def test_secondary_rays_count_every_topology_error_as_a_wrong_bounce():
    query = _query([(0, 0), (0, 0), (3, 0)], tmax=np.inf)
    judged = judge_traced([(query, _hits([2.0, np.inf, 2.0], [0, MISS, 0]), np.array([5, 6, 7]))], "secondary",
                          **TOLERANCES)
    assert judged["metrics"] == {"secondary_rays": 3, "secondary_ambiguous": 0, "secondary_wrong": 2}
    assert [r["label"] for r in judged["wrong_rays"]] == ["wrong bounce: false miss", "wrong bounce: false hit"]
    assert [r["pixel"] for r in judged["wrong_rays"]] == [6, 7]


def test_passes_add_up_and_wrong_rays_stop_at_the_cap():
    n = WRONG_RAYS_MAX + 7
    query = _query([(0, 0)] * n, tmax=10.0)
    leaks = (query, _hits([np.inf] * n, [MISS] * n), np.arange(n))
    judged = judge_traced([leaks, leaks], "shadow", **TOLERANCES)
    assert judged["metrics"]["shadow_rays"] == 2 * n and judged["metrics"]["shadow_leaks"] == 2 * n
    assert len(judged["wrong_rays"]) == WRONG_RAYS_MAX
    assert len(judged["pixels"]["pixel"]) == 2 * n and judged["pixels"]["wrong"].all()


def test_no_pass_gives_empty_per_ray_arrays_of_their_types():
    judged = judge_traced([], "shadow", **TOLERANCES)
    assert judged["metrics"] == {} and judged["wrong_rays"] == []
    assert judged["pixels"]["pixel"].dtype == np.int64 and judged["pixels"]["wrong"].dtype == bool
