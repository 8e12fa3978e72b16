"""harness.compare.judge: the statistics the gate reads from per-ray values."""

from __future__ import annotations

import numpy as np

from harness.compare.judge import p99, statistic


def test_statistic_lets_nan_through_and_is_zero_when_empty():
    assert np.isnan(statistic(np.max, np.array([1.0, np.nan]))), "a NaN fails the gate: never dropped"
    assert statistic(np.nanmax, np.array([np.nan, 2.0, 1.0])) == 2.0, "nanmax over the values that are numbers"
    assert statistic(np.nanmax, np.array([np.nan, np.nan])) == 0.0, "no number at all: nothing measured"
    assert statistic(np.max, np.array([])) == 0.0 and statistic(np.median, np.array([3.0, 1.0, 2.0])) == 2.0
    assert p99(np.array([])) == 0.0 and p99(np.arange(101.0)) == 99.0


def _tie_query(n: int = 1500, seed: int = 3):
    """Rays from z = 6 towards two coincident unit spheres (every hit a tie: the rational fallback decides),
    a third sphere they partly hit, one far off to the side that every ray misses by far (its silhouette gap
    from float64), and every 97th ray with a NaN direction (invalid)."""
    from harness.records import Query

    rng = np.random.default_rng(seed)
    origins = np.tile(np.float32([0, 0, 6]), (n, 1))
    directions = (rng.normal(0, 0.12, (n, 3)) + [0, 0, -1]).astype(np.float32)
    directions[::97] = np.nan
    centers = np.float32([[0, 0, 0], [0, 0, 0], [0.5, 0.2, -0.3], [40, 0, -10]])
    radii = np.float32([1, 1, 0.9, 0.5])
    return Query(origins, directions, centers, radii, 1e-3, np.inf)


def test_judge_in_tiles_gives_the_oracle_and_judgements_of_the_whole_query():
    """Tiles of 600 rays (the last short): the oracle's every field, its silhouette geometry asked again, the
    fallback count summed over tiles that each needed the fallback, and the judgement of a float32 entrant
    (precision, classification, t errors) are those of oracle_for and judge on the whole query (seed 3)."""
    import dataclasses

    from harness.compare.judge import FIELDS, judge, judge_in_tiles, oracle_for
    from harness.custom.intersect import INTERSECTORS
    from harness.oracle import OracleResult

    query = _tie_query()
    hits = query.answer(INTERSECTORS["naive-f32"])
    whole = oracle_for(query)
    expected = judge(query, hits, whole, precision="f32")
    oracle, judged, _ = judge_in_tiles(query, {"entrant": (hits, "f32")}, tile_rays=600)
    per_tile = [oracle_for(type(query)(query.origins[s], query.directions[s], query.centers, query.radii,
                                       query.tmin, query.tmax)).fallback_rays for s in
                (slice(k, k + 600) for k in range(0, len(query), 600))]
    assert min(per_tile) > 0 and oracle.fallback_rays == whole.fallback_rays == sum(per_tile), per_tile
    assert not whole.valid_ray.all() and whole.valid_ray.any()
    for f in dataclasses.fields(OracleResult):
        if f.name in ("fallback_rays", "known_at_index"):
            continue
        got, want = getattr(oracle, f.name), getattr(whole, f.name)
        # The rays as given (float32), the oracle's own copies float64: the same values.
        assert np.array_equal(np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64),
                              equal_nan=True), f.name
        assert f.name in ("origins", "directions") or np.asarray(got).dtype == np.asarray(want).dtype, f.name
    far_off = np.full(len(query), 3)
    for got, want in zip(oracle.geometry_at(far_off), whole.geometry_at(far_off)):
        assert got.tobytes() == want.tobytes(), "the far sphere's silhouette gaps and centre distances"
    mine = judged["entrant"]
    assert mine.precision == expected.precision == "f32" and mine.hits is hits
    for name in FIELDS:
        source = (mine, expected) if name in ("rel_err", "same_sphere") else (mine.classification,
                                                                             expected.classification)
        got, want = (getattr(s, name) for s in source)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), name


def test_judge_takes_the_precision_of_the_answers_t_when_not_told():
    from harness.compare.judge import judge, oracle_for

    query = _tie_query(200)
    oracle = oracle_for(query)
    t64 = np.where(oracle.index >= 0, oracle.t_float64, np.inf)
    for t, precision in ((t64.astype(np.float32), "f32"), (t64, "f64")):
        from harness.records import Hits

        judged = judge(query, Hits(t, oracle.index), oracle)
        assert judged.precision == precision and not judged.wrong.any(), precision


def test_t_rel_error_of_a_root_at_the_origin_warns_of_nothing():
    """The exact root 0 (the ray starts on the sphere, tmin = 0): an answer of 0 is 0 / 0, NaN, and one of
    1e-7 is x / 0, inf; neither is a numpy warning (the judge runs under warnings as errors here)."""
    import warnings

    from harness.compare.judge import oracle_for, t_rel_error
    from harness.records import Hits, Query

    origins = np.float32([[0, 0, 1], [0, 0, 1], [0, 0, 3]])
    directions = np.float32([[0, 0, 1], [0, 0, 1], [0, 0, -1]])
    query = Query(origins, directions, np.float32([[0, 0, 0]]), np.float32([1]), 0.0, np.inf)
    oracle = oracle_for(query)
    assert oracle.index.tolist() == [0, 0, 0] and oracle.t_float64.tolist() == [0.0, 0.0, 2.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rel_err, same = t_rel_error(Hits(np.float32([0, 1e-7, 2]), np.int32([0, 0, 0])), oracle)
    assert same.all() and np.isnan(rel_err[0]) and rel_err[1] == np.inf and rel_err[2] == 0
