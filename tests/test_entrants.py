"""Mitsuba 3 as intersector entrants: the contract, closed-form cases, agreement
with the float64 RTG intersector, what Mitsuba's unit-length assumption costs,
and invalid spheres and rays."""

from __future__ import annotations

import numpy as np
import pytest

from harness.custom.intersect import INTERSECTORS
from harness.errors import InputError
from harness.records import MISS
from harness.reference import entrants
from harness.reference.entrants import LLVM_VARIANT, MITSUBA_ENTRANTS, SCALAR_VARIANT

F32 = np.float32
INF = float("inf")
NAN = float("nan")
ALL = list(MITSUBA_ENTRANTS)
NORMALIZED = ["mitsuba-scalar", "mitsuba-llvm"]
VARIANT_OF = {"mitsuba-scalar": SCALAR_VARIANT, "mitsuba-llvm": LLVM_VARIANT, "mitsuba-llvm-raw": LLVM_VARIANT}


@pytest.fixture(scope="session")
def llvm_reason() -> str | None:
    return entrants._llvm_unavailable_reason()


def get(name: str, llvm_reason):
    if VARIANT_OF[name].startswith("llvm") and llvm_reason is not None:
        pytest.skip(f"{LLVM_VARIANT} is not usable here: {llvm_reason}")
    return MITSUBA_ENTRANTS[name]


def arr(x) -> np.ndarray:
    return np.asarray(x, dtype=F32)


def check_contract(t, index, n):
    assert isinstance(t, np.ndarray) and isinstance(index, np.ndarray)
    assert t.shape == (n,) and index.shape == (n,)
    assert t.dtype == np.float32 and index.dtype == np.int32
    miss = index == MISS
    assert np.all(np.isinf(t[miss]) & (t[miss] > 0))
    assert np.all(np.isfinite(t[~miss]))
    assert np.all(index >= MISS)


UNIT = (arr([[0, 0, 0]]), arr([1]))


# --- closed-form cases --------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_registry(name):
    entrant = MITSUBA_ENTRANTS[name]
    assert entrant.name == name and entrant.summary and callable(entrant.function)


@pytest.mark.parametrize("name", ALL)
def test_centre_ray_with_long_direction(name, llvm_reason):
    t, index = get(name, llvm_reason)(arr([[0, 0, 5]]), arr([[0, 0, -2]]), *UNIT, 0.0, INF)
    check_contract(t, index, 1)
    assert index[0] == 0
    np.testing.assert_allclose(t, [2.0], rtol=2**-22)  # (5 - 1) / |d|, parametric


@pytest.mark.parametrize("name", ALL)
def test_closed_form_cases(name, llvm_reason):
    entrant = get(name, llvm_reason)
    o = arr([[0, 0, 5], [2, 0, 5], [0, 0, 5], [0, 0, 0], [0.5, 0, 5]])
    d = arr([[0, 0, -2], [0, 0, -2], [0, 0, 2], [0, 0, 2], [0, 0, -0.5]])
    t, index = entrant(o, d, *UNIT, 0.0, INF)
    check_contract(t, index, 5)
    np.testing.assert_array_equal(index, [0, MISS, MISS, 0, 0])
    near = (5 - np.sqrt(0.75)) / 0.5
    np.testing.assert_allclose(t[[0, 3, 4]], [2.0, 0.5, near], rtol=1e-6)  # inside: the far root


@pytest.mark.parametrize("name", ALL)
def test_closest_of_several_spheres(name, llvm_reason):
    centers = arr([[0, 0, -8], [0, 0, -4], [0, 0, 0], [3, 0, -4]])  # listed far to near
    radii = arr([1, 1, 1, 1])
    o = arr([[0, 0, 5], [3, 0, 5], [0, 0, -20]])
    d = arr([[0, 0, -2], [0, 0, -4], [0, 0, 3]])
    t, index = get(name, llvm_reason)(o, d, centers, radii, 0.0, INF)
    check_contract(t, index, 3)
    np.testing.assert_array_equal(index, [2, 3, 0])
    np.testing.assert_allclose(t, [2.0, 2.0, 11 / 3], rtol=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_tmin_and_tmax(name, llvm_reason):
    entrant = get(name, llvm_reason)
    o, d = arr([[0, 0, 5]]), arr([[0, 0, -2]])  # roots at t = 2 and t = 3
    cases = [
        (2.5, INF, 0, 3.0),    # tmin past the near root: the far root
        (0.0, 1.5, MISS, INF),  # tmax before the hit: a miss
        (0.0, 2.5, 0, 2.0),    # tmax between the roots: the near root
        (1.0, 2.5, 0, 2.0),    # both
        (3.5, INF, MISS, INF),  # past both roots
        (3.0, 2.0, MISS, INF),  # tmin > tmax
    ]
    for tmin, tmax, want_index, want_t in cases:
        t, index = entrant(o, d, *UNIT, tmin, tmax)
        check_contract(t, index, 1)
        assert index[0] == want_index, (tmin, tmax)
        np.testing.assert_allclose(t, [want_t], rtol=1e-6, err_msg=f"tmin={tmin} tmax={tmax}")


# --- agreement with the float64 RTG intersector ----------------------------------------------

def well_conditioned_rays(rng, centers, radii, count, tmin):
    """Rays from 12 units out towards the spheres (all within 6 units of the
    centre), with |d| from 0.1 to 10, so that with tmin <= 0.25 every root lies
    well past tmin; kept only when they clearly hit or miss each sphere and the
    two nearest roots are clearly apart."""
    n = 4 * count
    dirs = rng.normal(size=(n, 3))
    origins = 12 * dirs / np.linalg.norm(dirs, axis=1)[:, None]
    targets = rng.uniform(-3, 3, size=(n, 3))
    d = targets - origins
    d *= (10 ** rng.uniform(-1, 1, size=n) / np.linalg.norm(d, axis=1))[:, None]
    o, d = origins.astype(F32), d.astype(F32)
    o64, d64 = o.astype(np.float64), d.astype(np.float64)
    a = np.einsum("ij,ij->i", d64, d64)
    keep = np.ones(n, dtype=bool)
    roots = []
    for c, r in zip(centers.astype(np.float64), radii.astype(np.float64)):
        f = o64 - c
        b = np.einsum("ij,ij->i", f, d64)
        h = np.linalg.norm(f - (b / a)[:, None] * d64, axis=1)  # distance of the centre from the line
        keep &= np.abs(h - r) > 1e-2 * r
        root = np.sqrt(np.maximum(r * r - h * h, 0) / a)
        t0 = np.where(h < r, -b / a - root, np.inf)
        t0 = np.where(t0 >= tmin, t0, np.inf)
        roots.append(t0)
    roots = np.sort(np.array(roots), axis=0)
    with np.errstate(invalid="ignore"):  # inf - inf where a ray hits at most one sphere
        keep &= ~np.isfinite(roots[1]) | (roots[1] - roots[0] > 1e-3 * roots[0])
    kept = np.flatnonzero(keep)[:count]
    assert len(kept) == count, "not enough well-conditioned rays: widen the draw"
    return o[kept], d[kept]


@pytest.mark.parametrize("name", NORMALIZED)
@pytest.mark.parametrize("tmin", [0.0, 0.25])
def test_agrees_with_rtg_f64(name, tmin, rng, llvm_reason):
    entrant = get(name, llvm_reason)
    centers = rng.uniform(-2.5, 2.5, size=(5, 3)).astype(F32)
    radii = rng.uniform(0.3, 1.2, size=5).astype(F32)
    o, d = well_conditioned_rays(rng, centers, radii, 1000, tmin)
    ref_t, ref_index = INTERSECTORS["rtg-f64"](o, d, centers, radii, tmin, INF)
    t, index = entrant(o, d, centers, radii, tmin, INF)
    check_contract(t, index, len(o))
    assert 100 < np.sum(ref_index != MISS) < 900, "the draw should mix hits and misses"
    np.testing.assert_array_equal(index, ref_index)
    hit = index != MISS
    rel = np.abs(t[hit] - ref_t[hit]) / ref_t[hit]
    assert rel.max() < 1e-5, f"worst relative t error {rel.max():.3g}"


# --- Mitsuba's unit-length assumption --------------------------------------------------------

def far_sphere_rays(count=4000):
    """From the origin at a unit sphere 1000 units down -z, |d| = 1000, across
    the disc and a little beyond, skipping rays near the silhouette."""
    u = np.linspace(-1.3, 1.3, int(np.sqrt(count)))
    x, y = np.meshgrid(u, u)
    x, y = x.ravel(), y.ravel()
    rho = np.hypot(x, y)
    keep = np.abs(rho - 1) > 0.02
    target = np.stack([x[keep], y[keep], np.full(keep.sum(), -1000.0)], axis=1)
    d = 1000 * target / np.linalg.norm(target, axis=1)[:, None]
    return np.zeros_like(d, dtype=F32), d.astype(F32)


def test_raw_directions_are_badly_wrong_far_away(llvm_reason):
    """The design notes' measured fact: with |d| = 1000, Mitsuba's plane shift
    (divided by |d| instead of |d|^2) ruins hits on a unit sphere 1000 units
    away; normalized, the same rays are right."""
    get("mitsuba-llvm", llvm_reason)
    centers, radii = arr([[0, 0, -1000]]), arr([1])
    o, d = far_sphere_rays()
    ref_t, ref_index = INTERSECTORS["rtg-f64"](o, d, centers, radii, 0.0, INF)
    assert 0.3 < np.mean(ref_index == 0) < 0.7

    t, index = MITSUBA_ENTRANTS["mitsuba-llvm"](o, d, centers, radii, 0.0, INF)
    check_contract(t, index, len(o))
    np.testing.assert_array_equal(index, ref_index)
    hit = index == 0
    assert np.max(np.abs(t[hit] - ref_t[hit]) / ref_t[hit]) < 1e-5

    t_raw, index_raw = MITSUBA_ENTRANTS["mitsuba-llvm-raw"](o, d, centers, radii, 0.0, INF)
    check_contract(t_raw, index_raw, len(o))
    mismatch = np.mean(index_raw != ref_index)
    both = (index_raw == 0) & (ref_index == 0)
    rel = np.abs(t_raw[both] - ref_t[both]) / ref_t[both]
    measured = (f"hit/miss wrong on {mismatch:.1%} of rays; on {both.sum()} rays hit by both, "
                f"relative t error median {np.median(rel):.3g}, max {rel.max():.3g}")
    # Measured here (3833 rays, 1725 true hits): 61 % of hit/miss answers wrong (1332 false
    # hits, 993 false misses); on common hits the relative t error has median 0.12, max 0.29.
    assert mismatch > 0.2, measured
    assert both.sum() > 0 and np.median(rel) > 1e-2, measured


# --- invalid spheres and rays -----------------------------------------------------------------

BAD_SPHERES = {  # index: (centre, radius) Mitsuba cannot represent
    0: ([0, 0, 0], 0.0),
    1: ([3, 0, 0], -1.0),
    2: ([6, 0, 0], NAN),
    3: ([9, 0, 0], INF),
    4: ([NAN, 0, 0], 1.0),
    5: ([INF, 0, 0], 1.0),
    6: ([15, NAN, 0], 1.0),
}


@pytest.mark.parametrize("name", ALL)
def test_invalid_spheres_are_never_hit(name, llvm_reason):
    entrant = get(name, llvm_reason)
    centers = arr([c for c, _ in BAD_SPHERES.values()] + [[18, 0, 0]])
    radii = arr([r for _, r in BAD_SPHERES.values()] + [1.0])
    o = arr([[x, 0, 5] for x in (0, 3, 6, 9, 12, 15, 18)] + [[0, 0, 0]])
    d = arr([[0, 0, -1]] * 7 + [[1, 0, 0]])  # the last one sweeps along all their positions
    t, index = entrant(o, d, centers, radii, 0.0, INF)
    check_contract(t, index, len(o))
    np.testing.assert_array_equal(index, [MISS] * 6 + [7, 7])
    np.testing.assert_allclose(t[6:], [4.0, 17.0], rtol=1e-6)

    t, index = entrant(o, d, centers[:-1], radii[:-1], 0.0, INF)  # nothing valid: an empty scene
    check_contract(t, index, len(o))
    assert np.all(index == MISS)
    t, index = entrant(o, d, np.zeros((0, 3), F32), np.zeros(0, F32), 0.0, INF)  # no spheres at all
    check_contract(t, index, len(o))
    assert np.all(index == MISS)


def test_mitsuba_itself_accepts_bad_spheres(llvm_reason):
    """What the entrants' docstring says Mitsuba 3.9.1 does with such spheres:
    it loads them without complaint; a negative radius becomes |r| and is hit."""
    from harness.reference.mitsuba_env import load_mitsuba

    variants = [SCALAR_VARIANT] + ([LLVM_VARIANT] if llvm_reason is None else [])
    for variant in variants:
        mi = load_mitsuba(variant)
        for (center, radius), hit in [(([0, 0, 0], -1.0), True), (([0, 0, 0], 0.0), False),
                                      (([0, 0, 0], NAN), False), (([NAN, 0, 0], 1.0), False)]:
            scene = mi.load_dict({"type": "scene", "s": {"type": "sphere", "center": center, "radius": radius}})
            si = scene.ray_intersect(mi.Ray3f(mi.Point3f(0, 0, 5), mi.Vector3f(0, 0, -1)))
            assert bool(np.all(np.array(si.is_valid()))) == hit, (variant, center, radius)


BAD_RAYS = [  # (origin, direction)
    ([NAN, 0, 5], [0, 0, -1]),
    ([0, 0, INF], [0, 0, -1]),
    ([INF, 0, 5], [0, 0, -1]),
    ([0, 0, 5], [NAN, 0, -1]),
    ([0, 0, 5], [0, 0, NAN]),
    ([0, 0, 5], [0, 0, -INF]),
    ([0, 0, 5], [INF, 0, -1]),
    ([0, 0, 5], [0, 0, 0]),
    ([0, 0, 0], [NAN, 0, 1]),  # from inside
    ([0, 0, 0], [0, 0, 0]),    # from inside, zero direction
]


@pytest.mark.parametrize("name", ALL)
def test_invalid_rays_miss(name, llvm_reason):
    entrant = get(name, llvm_reason)
    o = arr([r[0] for r in BAD_RAYS] + [[0, 0, 5]])
    d = arr([r[1] for r in BAD_RAYS] + [[0, 0, -1]])
    for tmin in (0.0, 0.5):
        t, index = entrant(o, d, *UNIT, tmin, INF)
        check_contract(t, index, len(o))
        np.testing.assert_array_equal(index, [MISS] * len(BAD_RAYS) + [0])
        np.testing.assert_allclose(t[-1], 4.0, rtol=1e-6)
    for tmin, tmax in [(NAN, INF), (0.0, NAN), (INF, INF), (-INF, INF)]:
        t, index = entrant(o, d, *UNIT, tmin, tmax)
        check_contract(t, index, len(o))
        assert np.all(index == MISS), (tmin, tmax)


# --- contract and machinery -------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("n", [0, 1, 7])
def test_contract_shapes_and_dtypes(name, n, rng, llvm_reason):
    entrant = get(name, llvm_reason)
    o = np.tile(arr([0, 0, 5]), (n, 1))
    d = (arr([0, 0, -1]) + rng.uniform(-0.3, 0.3, size=(n, 3))).astype(F32)
    t, index = entrant(o, d, *UNIT, 0.0, INF)
    check_contract(t, index, n)
    t, index = entrant(o.astype(np.float64), d.tolist() if n else d, [0.0, 0.0, 0.0], [1.0], 0, INF)
    check_contract(t, index, n)


@pytest.mark.parametrize("name", ALL)
def test_bad_shapes_are_input_errors(name, llvm_reason):
    entrant = get(name, llvm_reason)
    with pytest.raises(InputError, match=name):
        entrant(arr([[0, 0, 5]]), arr([[0, 0, -1], [0, 0, -1]]), *UNIT, 0.0, INF)
    with pytest.raises(InputError, match=name):
        entrant(arr([[0, 0, 5]]), arr([[0, 0, -1]]), arr([[0, 0, 0], [1, 1, 1]]), arr([1]), 0.0, INF)


def test_variants_can_alternate_and_are_restored(llvm_reason):
    get("mitsuba-llvm", llvm_reason)
    from harness.reference.mitsuba_env import load_mitsuba

    o, d = arr([[0, 0, 5], [0.5, 0, 5]]), arr([[0, 0, -2], [0, 0, -1]])
    mi = load_mitsuba(SCALAR_VARIANT)
    results = []
    for name in ["mitsuba-scalar", "mitsuba-llvm", "mitsuba-scalar", "mitsuba-llvm-raw", "mitsuba-llvm"]:
        results.append(MITSUBA_ENTRANTS[name](o, d, *UNIT, 0.0, INF))
        assert mi.variant() == SCALAR_VARIANT, name
    for t, index in results:
        np.testing.assert_array_equal(index, [0, 0])
        np.testing.assert_allclose(t, results[0][0], rtol=1e-6)


def test_scenes_are_cached_per_variant(llvm_reason):
    get("mitsuba-llvm", llvm_reason)
    entrants.clear_scene_cache()
    o, d = arr([[0, 0, 5]]), arr([[0, 0, -1]])
    centers, radii = arr([[0, 0, 0], [3, 0, 0]]), arr([1, 0.5])
    for _ in range(3):
        MITSUBA_ENTRANTS["mitsuba-llvm"](o, d, centers, radii, 0.0, INF)
        MITSUBA_ENTRANTS["mitsuba-llvm-raw"](o, d, centers, radii, 0.0, INF)
        MITSUBA_ENTRANTS["mitsuba-scalar"](o, d, centers, radii, 0.0, INF)
    assert len(entrants._scene_cache) == 2  # one per variant
    first = dict(entrants._scene_cache)
    MITSUBA_ENTRANTS["mitsuba-llvm"](o, d, centers.copy(), radii.copy(), 0.0, INF)
    assert all(entrants._scene_cache[k] is v for k, v in first.items())
    MITSUBA_ENTRANTS["mitsuba-llvm"](o, d, centers, arr([1, 0.75]), 0.0, INF)
    assert len(entrants._scene_cache) == 3


def test_llvm_entrants_without_libllvm_are_input_errors(monkeypatch):
    from harness import llvm

    monkeypatch.setattr(llvm, "configure", lambda: None)
    for name in ["mitsuba-llvm", "mitsuba-llvm-raw"]:
        with pytest.raises(InputError) as excinfo:
            MITSUBA_ENTRANTS[name](arr([[0, 0, 5]]), arr([[0, 0, -1]]), *UNIT, 0.0, INF)
        message = str(excinfo.value)
        assert "\n" not in message and name in message and "libLLVM" in message


def test_llvm_entrant_on_many_rays_agrees_with_the_oracle(rng, llvm_reason):
    """100k rays in one call (its speed is `harness bench`'s to measure, not a test's): within the contract,
    and every ray the exact oracle's answer or ambiguous."""
    from harness.compare.classify import ERRORS, classify
    from harness.oracle import exact_intersect

    entrant = get("mitsuba-llvm", llvm_reason)
    n = 100_000
    o = np.column_stack([rng.uniform(-5, 5, size=(n, 2)), np.full(n, 10.0)]).astype(F32)
    d = np.column_stack([rng.uniform(-1, 1, size=(n, 2)), np.full(n, -3.0)]).astype(F32)
    centers = arr([[0, 0, 0], [2, 0, 0], [-2, 1, 0], [0, -2, 1]])
    radii = arr([1, 0.5, 1, 0.7])
    t, index = entrant(o, d, centers, radii, 0.0, INF)
    check_contract(t, index, n)
    assert 0 < np.sum(index != MISS) < n
    oracle = exact_intersect(o, d, centers, radii, 0.0, INF)
    label = classify(t, index, oracle, o, d, centers, radii, 0.0, precision="f32").label
    assert not np.isin(label, ERRORS).any(), f"{np.isin(label, ERRORS).sum()} rays wrong"
