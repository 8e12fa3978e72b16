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


def test_pixels_come_back_int64_whatever_integer_type_they_are_given_in():
    query = _query([(0, 0), (3, 0)], tmax=10.0)
    answer = _hits([2.0, 2.0], [0, 0])
    passes = [(query, answer, np.array([7, 8], np.int32)), (query, answer, np.array([9, 10], np.int16))]
    judged = judge_traced(passes, "shadow", **TOLERANCES)
    assert judged["pixels"]["pixel"].dtype == np.int64
    assert judged["pixels"]["pixel"].tolist() == [7, 8, 9, 10]
    assert judged["pixels"]["wrong"].tolist() == [False, True, False, True]


def test_no_pass_gives_no_per_ray_entries():
    judged = judge_traced([], "secondary", **TOLERANCES)
    assert {k: len(v) for k, v in judged["pixels"].items()} == {"pixel": 0, "wrong": 0, "blocked": 0}
    assert judged["examples"] == [] and judged["diagnoses"] == []


# A ray 2^-18 outside the unit sphere's silhouette (x = 1 + 2^-18, exact in float32): its gap in the
# classify module's ulps, eps (|o - c| + |o|) with o = (x, 0, -3) and c = 0, is 2^-18 / (2^-23 * 2 |o|).
GRAZING_X = 1.0 + 2.0**-18
GRAZING_ULPS = 2.0**-18 / (2.0**-23 * 2.0 * np.hypot(GRAZING_X, 3.0))


@pytest.mark.parametrize("kind", ["shadow", "secondary"])
def test_the_band_and_the_silhouette_limit_given_are_the_ones_applied(kind):
    assert 1.0 < GRAZING_ULPS < DEFAULT_BAND_ULPS  # about 5.06: inside the default band, outside a 1-ulp one
    query = _query([(GRAZING_X, 0.0)], tmax=10.0)
    blocked = _hits([3.0], [0])  # the entrant grazes the sphere; the exact ray passes beside it

    def metrics(band_ulps, silhouette_ulps):
        return judge_traced([(query, blocked, np.array([0]))], kind, precision="f32", band_ulps=band_ulps,
                            silhouette_ulps=silhouette_ulps)["metrics"]

    # Within the default band: ambiguous; beyond a 1-ulp band but within the 32-ulp limit: a silhouette
    # disagreement (counted with the ambiguous ones); beyond both: an error.
    for band_ulps, silhouette_ulps, ambiguous, wrong in ((DEFAULT_BAND_ULPS, DEFAULT_SILHOUETTE_ULPS, 1, 0),
                                                          (1.0, DEFAULT_SILHOUETTE_ULPS, 1, 0), (1.0, 1.0, 0, 1)):
        got = metrics(band_ulps, silhouette_ulps)
        assert (got[f"{kind}_ambiguous"], got[f"{kind}_wrong"]) == (ambiguous, wrong), (band_ulps, silhouette_ulps)


def test_passes_are_judged_at_most_tile_rays_at_a_time_with_the_same_verdicts(monkeypatch):
    import harness.compare.judge as judge_module

    rng = np.random.default_rng(1717)
    n = 37
    xy = rng.uniform(-1.5, 1.5, (n, 2))
    query = _query(xy, tmax=10.0)
    answer = _hits(np.where(rng.random(n) < 0.5, 2.0, np.inf), np.where(rng.random(n) < 0.5, 0, MISS))
    whole = judge_traced([(query, answer, np.arange(n))], "shadow", **TOLERANCES)
    seen = []
    real = judge_module.oracle_for
    monkeypatch.setattr(judge_module, "oracle_for", lambda sub: seen.append(len(sub)) or real(sub))
    tiled = judge_traced([(query, answer, np.arange(n))], "shadow", **TOLERANCES, tile_rays=8)
    assert seen == [8, 8, 8, 8, 5], f"seed 1717: {seen}"  # 37 rays, 8 at a time
    assert tiled["metrics"] == whole["metrics"] and tiled["wrong_rays"] == whole["wrong_rays"]
    for key in ("pixel", "wrong", "blocked"):
        assert tiled["pixels"][key].tolist() == whole["pixels"][key].tolist(), key


def _planted_shadow_pass():
    """Rays 0-3 false occlusions (open at x = 3, the entrant blocked at t = 2), 4-7 leaks (blocked on the axis,
    the entrant open), 8-9 the far root (t = 4, right for a shadow: blocked either way), 10-11 NaN blockers."""
    query = _query([(3, 0)] * 4 + [(0, 0)] * 8, tmax=10.0)
    answer = _hits([2.0] * 4 + [np.inf] * 4 + [4.0] * 2 + [np.nan] * 2, [0] * 4 + [MISS] * 4 + [0] * 4)
    return query, answer, np.arange(100, 112)


def test_examples_are_the_first_wrong_rays_three_per_class_six_in_all():
    judged = judge_traced([_planted_shadow_pass()], "shadow", **TOLERANCES)
    assert judged["metrics"]["shadow_wrong"] == 10
    got = [(e["kind"], e["class"], e["ray"]) for e in judged["examples"]]
    assert got == [("shadow", "false hit", 0), ("shadow", "false hit", 1), ("shadow", "false hit", 2),
                   ("shadow", "false miss", 4), ("shadow", "false miss", 5), ("shadow", "false miss", 6)]
    occlusion = judged["examples"][0]
    assert occlusion["origin"] == [3.0, 0.0, -3.0] and occlusion["t"] == 2.0 and occlusion["exact_index"] == MISS


def test_a_shadow_ray_on_the_far_root_is_no_example_and_examples_stop_at_six_over_passes():
    query, answer, pixels = _planted_shadow_pass()
    rows = [8, 9, 4]  # two far-root answers (right for a shadow ray), then one leak
    sub = (Query(query.origins[rows], query.directions[rows], CENTERS, RADII, 0.0, 10.0),
           _hits(answer.t_param[rows], answer.index[rows]), pixels[rows])
    judged = judge_traced([sub], "shadow", **TOLERANCES)
    assert [(e["class"], e["ray"]) for e in judged["examples"]] == [("false miss", 2)]
    assert judged["metrics"]["shadow_wrong"] == 1
    several = judge_traced([sub, _planted_shadow_pass(), sub], "shadow", **TOLERANCES)
    assert [(e["class"], e["ray"]) for e in several["examples"]] == [
        ("false miss", 2), ("false hit", 0), ("false hit", 1), ("false hit", 2), ("false miss", 4),
        ("false miss", 5)]


def test_diagnoses_are_named_counted_over_passes_and_say_so():
    # Pass a: two NaN blockers and one beyond tmax = 10 (t = 12); pass b: three NaN blockers; pass c: none.
    a = (_query([(0, 0)] * 4, tmax=10.0), _hits([np.nan, np.nan, 12.0, 2.0], [0, 0, 0, 0]), np.arange(4))
    b = (_query([(0, 0)] * 3, tmax=10.0), _hits([np.nan] * 3, [0] * 3), np.arange(3))
    c = (_query([(0, 0)], tmax=10.0), _hits([2.0], [0]), np.arange(1))
    alone = judge_traced([a], "shadow", **TOLERANCES)["diagnoses"]
    assert [(d["name"], d["rays"]) for d in alone] == [("beyond tmax", 1), ("non-finite t", 2)]
    assert [d["text"] for d in alone] == ["shadow rays: 1 hits lie beyond tmax = 10",
                                          "shadow rays: 2 rays return NaN, or an infinite t with a hit"]
    assert judge_traced([a, c], "shadow", **TOLERANCES)["diagnoses"] == alone  # a pass without them adds nothing
    joined = judge_traced([a, b, c], "shadow", **TOLERANCES)["diagnoses"]
    assert [(d["name"], d["rays"]) for d in joined] == [("beyond tmax", 1), ("non-finite t", 5)]
    assert joined[0] == alone[0]
    assert joined[1]["text"] == alone[1]["text"] + " (5 in all its passes)"
    secondary = judge_traced([b, a], "secondary", **TOLERANCES)["diagnoses"]
    assert [(d["name"], d["rays"]) for d in secondary] == [("non-finite t", 5), ("beyond tmax", 1)]
    assert secondary[0]["text"] == ("secondary rays: 3 rays return NaN, or an infinite t with a hit"
                                    " (5 in all its passes)")
