"""The oracle's culling (harness/oracle/culling.py) changes nothing: with and without the tree
(``exact_intersect(..., cull=False)``: every pair) the index, both rounded roots, the validity masks and
``fallback_rays`` are bit-identical, on seeded adversarial batches (hypothesis: float32 and float64, scales
1e-30..1e18, |d| 1e-6..1e6, clipped and open), on float64 beyond the tame window up to 2^200 (no ray is culled
there), on every shipped scene's primary rays (the tree forced on), on boxes of up to 1024 spheres seen from outside
and from inside a sphere (``tmin = -inf``), on concentric and duplicated shells and huge spheres. A culled pair is a
decided miss of the double-word pass (checked with the pass itself) and an exact miss of the line (checked in
rational arithmetic); the folding of certified hits equals one pass per sphere in order (a reference loop, the
oracle's previous algorithm); the identity check catches a tree that culls too much.

Seeds: ``HARNESS_TEST_SEED`` (printed by each test and in the failure report).
"""

from __future__ import annotations

import math
import warnings
from contextlib import contextmanager
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import seed, settings

import harness.oracle.culling as culling
import harness.oracle.exact as exact
from harness.oracle import exact_intersect, gaps, prefilter, rational
from harness.rays import primary_rays
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from tests.conftest import SEED, SHIPPED_SCENES
from tests.test_oracle import adversarial_cases, random_cases
from tests.test_oracle_prefilter import (
    ADVERSARIAL_BATCHES,
    ADVERSARIAL_BATCHES_EXHAUSTIVE,
    PROPERTY,
    adversarial_batch,
    clipping_range,
    refused,
)

OUTPUTS = ("index", "t_float32", "t_float64", "valid_ray", "valid_sphere")


def first_difference(x, y, names=OUTPUTS) -> str | None:
    """Where two oracle results differ bit for bit (None if nowhere)."""
    for name in names:
        a, b = getattr(x, name), getattr(y, name)
        if a.dtype != b.dtype or a.shape != b.shape:
            return f"{name}: {a.dtype}{a.shape} against {b.dtype}{b.shape}"
        if a.tobytes() != b.tobytes():
            differ = np.flatnonzero((a.view(np.uint8).reshape(len(a), -1)
                                     != b.view(np.uint8).reshape(len(b), -1)).any(axis=1))
            i = differ[0]
            return f"{name}[{i}]: {a[i]!r} with the tree, {b[i]!r} without ({len(differ)} differ)"
    if x.fallback_rays != y.fallback_rays:
        return f"fallback_rays: {x.fallback_rays} with the tree, {y.fallback_rays} without"
    return None


@contextmanager
def tree_always():
    """The tree built whatever the number of spheres (``exact.CULL_MIN_SPHERES`` is a speed choice)."""
    kept = exact.CULL_MIN_SPHERES
    exact.CULL_MIN_SPHERES = 1
    try:
        yield
    finally:
        exact.CULL_MIN_SPHERES = kept


def assert_same_with_and_without_tree(o, d, c, r, tmin, tmax, context=""):
    args = (o, d, c, r, tmin, tmax)
    if refused(*args):
        return
    with np.errstate(all="ignore"), tree_always():
        difference = first_difference(exact_intersect(*args), exact_intersect(*args, cull=False))
    assert difference is None, f"{context} seed={SEED}: {difference}"


def spheres_in_a_box(rng, m: int, half: float = 10.0):
    """``m`` non-overlapping spheres in ``[-half, half]^3``, one per cell of a jittered grid."""
    cells = int(np.ceil(m ** (1 / 3)))
    size = 2 * half / cells
    ijk = np.column_stack(np.unravel_index(rng.choice(cells**3, m, replace=False), (cells,) * 3))
    radius = size * rng.uniform(0.2, 0.45, m)
    centre = -half + (ijk + 0.5) * size + rng.uniform(-1, 1, (m, 3)) * (size / 2 - radius)[:, None]
    return centre, radius


def camera(width: int, height: int, eye):
    """Pinhole rays (unnormalized directions, 60 degrees across) from ``eye`` down -z."""
    x = ((np.arange(width) + 0.5) / width * 2 - 1) * math.tan(math.radians(30))
    y = ((np.arange(height) + 0.5) / height * 2 - 1) * math.tan(math.radians(30)) * height / width
    px, py = np.meshgrid(x, y)
    d = np.column_stack([px.ravel(), py.ravel(), -np.ones(px.size)])
    return np.tile(np.asarray(eye, dtype=np.float64), (len(d), 1)), d


# --- identical with and without the tree ------------------------------------------------------------------------


@seed(SEED)
@PROPERTY
@ADVERSARIAL_BATCHES
def test_identical_on_adversarial_batches(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    """tests/test_oracle_prefilter.py's batches: tangent within a few ulps, on the surface, leaving a sphere,
    concentric, touching and huge spheres."""
    print(f"seed={SEED}")
    dtype = np.dtype(dtype_name).type
    rng = np.random.default_rng([SEED, batch_seed, 3])
    o, d, c, r = adversarial_batch(rng, dtype, 10.0**scale_exp, 10.0**d_exp, n_spheres, 80)
    tmin, tmax = clipping_range(rng, o, d, c, r, mode)
    assert_same_with_and_without_tree(o, d, c, r, tmin, tmax, context=f"{dtype_name} 1e{scale_exp} |d| 1e{d_exp} "
                                      f"{n_spheres} spheres {mode} batch_seed={batch_seed}")


@pytest.mark.slow
@seed(SEED)
@settings(PROPERTY, max_examples=600)
@ADVERSARIAL_BATCHES_EXHAUSTIVE
def test_identical_on_adversarial_batches_exhaustive(dtype_name, scale_exp, d_exp, n_spheres, mode, batch_seed):
    print(f"seed={SEED}")
    dtype = np.dtype(dtype_name).type
    rng = np.random.default_rng([SEED, batch_seed, 3])
    o, d, c, r = adversarial_batch(rng, dtype, 10.0**scale_exp, 10.0**d_exp, n_spheres, 200)
    tmin, tmax = clipping_range(rng, o, d, c, r, mode)
    assert_same_with_and_without_tree(o, d, c, r, tmin, tmax, context=f"{dtype_name} 1e{scale_exp} |d| 1e{d_exp} "
                                      f"{n_spheres} spheres {mode} batch_seed={batch_seed}")


@pytest.mark.parametrize("scale", [2.0**150, 2.0**-150, 1e55, 1e-55, 2.0**195, 2.0**-195])
def test_identical_up_to_the_edge_of_the_range(scale):
    """float64 inside the tame window's edge (2^+-150) and beyond it (where every pair is solved), up to 2^200."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 5])
    o, d, c, r = adversarial_batch(rng, np.float64, scale, 1.0, 24, 120)
    for mode in ("open", "both"):
        tmin, tmax = clipping_range(rng, o, d, c, r, mode)
        assert_same_with_and_without_tree(o, d, c, r, tmin, tmax, context=f"scale {scale:g} {mode}")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_identical_on_the_corpora(rng, dtype):
    """tests/test_oracle.py's corpora in one batch against all their spheres (a duplicated one: exact ties)."""
    print(f"seed={SEED}")
    cases = [c for c in adversarial_cases(rng, 48) if c[0] != "extreme"] + random_cases(rng, 300)
    o = np.asarray([c[1] for c in cases], dtype=dtype)
    d = np.asarray([c[2] for c in cases], dtype=dtype)
    spheres = np.unique(np.concatenate([np.column_stack([c[3], c[4]]) for c in cases]).astype(dtype), axis=0)
    spheres = np.concatenate([spheres, spheres[:1]])
    for tmin in (0.0, 0.5, -math.inf):
        assert_same_with_and_without_tree(o, d, spheres[:, :3], spheres[:, 3], tmin, math.inf, context=f"tmin {tmin}")


@pytest.mark.parametrize("scene_name", SHIPPED_SCENES)
def test_identical_on_shipped_scenes(scene_name):
    """Every shipped scene's primary rays, the tree built whatever the number of spheres."""
    scene = load_scene(DEFAULT_SCENES_DIR / scene_name / SCENE_FILE)
    rays = primary_rays(scene.camera)
    c, r = scene.sphere_arrays()
    assert_same_with_and_without_tree(rays.origins, rays.directions, c, r, rays.t_min, rays.t_max, scene_name)


@pytest.mark.parametrize("m", [120, 1024])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_identical_on_boxes_of_spheres(m, dtype):
    """Random non-overlapping spheres seen from outside their box, and from the centre of one of them (every
    line starts inside a sphere; tmin = -inf takes the roots behind too), with a tmax through the box."""
    rng = np.random.default_rng([SEED, m])
    c, r = spheres_in_a_box(rng, m)
    for eye, tmin, tmax in (((0.3, 0.2, 30.0), 0.0, math.inf), (c[0], -math.inf, math.inf), (c[1], 0.0, 4.0),
                            ((0.1, -0.2, 30.0), 25.0, 31.0)):
        o, d = camera(40, 30, eye)
        o, d = o.astype(dtype), d.astype(dtype)
        assert_same_with_and_without_tree(o, d, c.astype(dtype), r.astype(dtype), tmin, tmax,
                                          context=f"{m} spheres, eye {eye}, [{tmin}, {tmax}]")


def test_identical_on_shells_and_huge_spheres():
    """Thirty concentric shells, each duplicated one ulp larger (a near-tie on every hit), inside a huge sphere
    and beside a tiny one: many certified hits per ray, many rays to the rational fallback."""
    rng = np.random.default_rng([SEED, 9])
    radii = np.linspace(0.5, 3.0, 30)
    r = np.concatenate([radii, np.nextafter(radii, 10.0), [1e6, 1e-6]])
    c = np.zeros((len(r), 3))
    c[-1] = [4.0, 0.0, 0.0]
    o, d = rng.uniform(-5, 5, (400, 3)), rng.normal(size=(400, 3))
    for tmin in (0.0, -math.inf):
        assert_same_with_and_without_tree(o, d, c, r, tmin, math.inf, context=f"shells tmin {tmin}")


def test_identity_check_catches_a_tree_that_culls_too_much(monkeypatch):
    """Sensitivity: leaves half the size of their sphere cull pairs that hit, and the comparison sees it."""
    monkeypatch.setattr(culling, "P_REL", -0.01)  # leaves of half-side about r - 0.4, for radii 0.7 to 1.5
    rng = np.random.default_rng(SEED)
    c, r = spheres_in_a_box(rng, 200)
    o, d = camera(40, 30, (0.3, 0.2, 30.0))
    args = (o, d, c, r, 0.0, math.inf)
    with tree_always():
        assert first_difference(exact_intersect(*args), exact_intersect(*args, cull=False)) is not None


# --- what the tree leaves out -------------------------------------------------------------------------------------


def candidate_mask(o, d, c, r) -> np.ndarray:
    """(N, M) bool: the pairs the tree yields (float64 inputs, every ray and sphere tame and valid)."""
    tree = culling.SphereTree(c, r, np.arange(len(r)), np.arange(0), float(np.abs(o).max()))
    out = np.zeros((len(o), len(r)), dtype=bool)
    for rows, spheres in tree.candidates(np.ascontiguousarray(o.T), np.ascontiguousarray(d.T), np.arange(len(o))):
        assert not out[rows, spheres].any(), "a pair yielded twice"
        out[rows, spheres] = True
    return out


def culled_batches():
    """(name, o, d, c, r) float64 batches, all tame: adversarial batches at several scales (tangent rays within a
    few ulps), a box of spheres from outside and from inside."""
    rng = np.random.default_rng([SEED, 21])
    for scale_exp, d_exp in ((0, 0), (-30, 3), (18, -3), (40, 0)):
        o, d, c, r = adversarial_batch(rng, np.float64, 10.0**scale_exp, 10.0**d_exp, 16, 150)
        yield f"adversarial 1e{scale_exp}", o, d, c, r
    c, r = spheres_in_a_box(rng, 300)
    for eye in (np.array([0.3, 0.2, 30.0]), c[0]):
        o, d = camera(24, 18, eye)
        yield f"box from {eye}", o, d, c, r
        # Rays through points of the spheres' silhouettes seen from the eye, rounded: tangent within an ulp.
        w = c - eye
        dist = np.linalg.norm(w, axis=1)
        k = rng.choice(np.flatnonzero(dist > 1.01 * r), 200)
        u = np.cross(w[k], rng.normal(size=(200, 3)))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        edge = (c[k] - (r[k] ** 2 / dist[k] ** 2)[:, None] * w[k]
                + (r[k] * np.sqrt(dist[k] ** 2 - r[k] ** 2) / dist[k])[:, None] * u)
        yield f"silhouettes from {eye}", np.tile(eye, (200, 1)), edge - eye, c, r


def test_culled_pairs_are_decided_misses():
    """Every pair the tree leaves out is one the double-word root pass decides a miss (so it changes nothing), and
    (a sample, exactly) one whose line misses the sphere."""
    print(f"seed={SEED}")
    checked = 0
    for name, o, d, c, r in culled_batches():
        culled = np.argwhere(~candidate_mask(o, d, c, r))
        i, k = culled[:, 0], culled[:, 1]
        assert i.size > 0, name
        d_cols = tuple(np.ascontiguousarray(d[i, j]) for j in range(3))
        ray = gaps.ray_terms(d_cols)
        terms = gaps.line_terms(tuple(np.ascontiguousarray(o[i, j]) for j in range(3)), ray,
                                tuple(np.ascontiguousarray(c[k, j]) for j in range(3)), r[k])
        with np.errstate(all="ignore"):
            decided, hit, _, _ = exact._sphere_pass(ray, terms, -math.inf, math.inf)
        assert (decided & ~hit).all(), f"{name}: {np.count_nonzero(~(decided & ~hit))} culled pairs not decided misses"
        for j in np.linspace(0, i.size - 1, 40).astype(int):
            oi, di, ci, ri = ([Fraction(float(x)) for x in v] for v in (o[i[j]], d[i[j]], c[k[j]], [r[k[j]]]))
            f = [a - b for a, b in zip(oi, ci)]
            a_, b_ = sum(x * x for x in di), sum(x * y for x, y in zip(f, di))
            assert b_ * b_ - a_ * (sum(x * x for x in f) - ri[0] ** 2) < 0, f"{name}: pair {i[j]}, {k[j]}"
            checked += 1
    assert checked >= 200


def leaf_pairs(tree, o, d, rows) -> set[tuple[int, int]]:
    """The pairs the tree must yield for the rays ``rows`` of ``o``, ``d`` (N, 3): each with every sphere whose
    leaf box its line meets (the slab test, leaf by leaf: no traversal), and with every sphere of ``always``."""
    leaf = tree.first_leaf + np.arange(tree.leaf_sphere.size)
    found = {(int(i), int(k)) for i in rows for k in tree.always}
    for i in rows:
        meets = culling.line_meets(*([np.full(leaf.size, x) for x in v] for v in (o[i], d[i])),
                                   tree.lo[:, leaf], tree.hi[:, leaf])
        found |= {(int(i), int(k)) for k in tree.leaf_sphere[meets]}
    return found


@pytest.mark.parametrize("frontier_max", [culling.FRONTIER_MAX, 3])
def test_candidates_are_the_pairs_whose_line_meets_a_leaf_box(monkeypatch, frontier_max):
    """The traversal yields, once each, exactly the pairs of the leaf-by-leaf slab test: for one ray alone, and
    for lines whose one flat component (x, y or z: alone in a query too) puts them in a face of a leaf's box,
    which only the exact test of a flat component keeps (the division gives 0/0 there). Whatever the size of
    the frontiers (3 pairs: many of them, some that no line meets)."""
    monkeypatch.setattr(culling, "FRONTIER_MAX", frontier_max)
    rng = np.random.default_rng([SEED, 5])
    c, r = spheres_in_a_box(rng, 70)
    tree = culling.SphereTree(c, r, np.arange(3, len(r)), np.arange(3), 40.0)
    leaf = tree.first_leaf + np.arange(tree.leaf_sphere.size)
    o = [np.array([0.3, 0.2, 30.0])]
    d = [c[7] - o[0]]
    for axis, j in ((0, 0), (1, 1), (2, 2)):  # in the low face of leaf j's box along `axis`, through its middle
        middle = (tree.lo[:, leaf[j]] + tree.hi[:, leaf[j]]) / 2
        middle[axis] = tree.lo[axis, leaf[j]]
        direction = np.full(3, 2.0)
        direction[axis] = 0.0  # the only flat component
        o.append(middle - 20.0 * direction)
        d.append(direction)
    fan_o, fan_d = camera(6, 5, np.array([0.3, 0.2, 30.0]))  # frontiers that some rays miss entirely
    o, d = np.concatenate([np.array(o), fan_o]), np.concatenate([np.array(d), fan_d])
    assert all(o[i, axis] == tree.lo[axis, leaf[axis]] for i, axis in ((1, 0), (2, 1), (3, 2)))
    for rows in (np.arange(1), np.array([2]), np.array([3]), np.arange(len(o))):
        got = [(int(i), int(k)) for at, ks in tree.candidates(np.ascontiguousarray(o.T), np.ascontiguousarray(d.T),
                                                               rows) for i, k in zip(at, ks)]
        assert len(got) == len(set(got)), "a pair yielded twice"
        assert set(got) == leaf_pairs(tree, o, d, rows), (SEED, rows)
    for i, j in ((1, 0), (2, 1), (3, 2)):
        assert (i, int(tree.leaf_sphere[j])) in set(got), f"the line in a face of leaf {j}'s box"


def test_leaves_hold_their_padded_ball_and_nodes_their_children():
    """The tree's boxes (module docstring, 3.): each leaf contains its sphere's cube of half-side R + P, each node
    its children, with room to spare (the slab test's pad)."""
    rng = np.random.default_rng([SEED, 4])
    c, r = spheres_in_a_box(rng, 77)
    c[0], r[0] = [0.0, -1e6, 0.0], 1e6 - 12.0  # a huge one
    c[1], r[1] = c[2], r[2]                     # a duplicate
    bound = 35.0
    tree = culling.SphereTree(c, r, np.arange(len(r)), np.arange(0), bound)
    leaf = tree.first_leaf + np.arange(len(r))
    k = tree.leaf_sphere
    need = r[k] + 14.5 * 2.0**-53 * (np.sqrt(3) * (bound + np.abs(c[k]).max(axis=1)) + r[k])
    assert (tree.lo[:, leaf] < (c[k] - need[:, None]).T).all() and (tree.hi[:, leaf] > (c[k] + need[:, None]).T).all()
    for node in range(1, tree.first_leaf):
        for child in (2 * node, 2 * node + 1):
            if tree.nonempty[child]:
                assert (tree.lo[:, node] < tree.lo[:, child]).all() and (tree.hi[:, node] > tree.hi[:, child]).all()
    assert sorted(k) == list(range(len(r)))


def test_spread_bits_interleaves_bits_0_to_9_and_drops_the_rest():
    """Bit i of q lands on bit 3 i, for every 10-bit value; bits from 10 up are dropped (the Morton code's
    grid is 1024 cells an axis)."""
    q = np.arange(1 << 12)
    expected = sum(((q >> i) & 1) << (3 * i) for i in range(10)).astype(np.uint64)
    np.testing.assert_array_equal(culling._spread_bits(q), expected)


def test_morton_order_sorts_centres_by_their_interleaved_grid_cell():
    """Centres scaled to the grid over their bounding box (1023 cells an axis, offset from its low corner), then
    sorted by the code x0 y0 z0 x1 y1 z1 ... (bit 3i of x's cell, 3i+1 of y's, 3i+2 of z's), ties in input
    order. An axis of no extent (every centre at y = 5) counts as cell 0 there."""
    corner = np.array([[x, 5.0, z] for x in (3.0, -1.0) for z in (7.0, 2.0)])  # x in [-1, 3], z in [2, 7]
    centers = np.vstack([corner, [[1.0, 5.0, 4.5], [-1.0, 5.0, 2.0]]])  # the middle cell; a duplicate corner
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 on the flat axis
        assert culling.morton_order(centers).tolist() == [3, 5, 4, 1, 2, 0], "low corner, its duplicate, middle"
    rng = np.random.default_rng([SEED, 6])
    centers = rng.uniform(-50.0, 80.0, (40, 3)) * np.array([1.0, 3.0, 0.5])
    low, span = centers.min(axis=0), centers.max(axis=0) - centers.min(axis=0)
    cells = np.floor((centers - low) / span * 1023).astype(np.int64)
    codes = [sum(((int(q) >> i) & 1) << (3 * i + axis) for axis, q in enumerate(cell) for i in range(10))
             for cell in cells]
    assert culling.morton_order(centers).tolist() == sorted(range(40), key=lambda k: (codes[k], k)), SEED


def test_every_pair_covers_each_pair_once():
    rays, spheres = np.array([3, 5, 9]), np.array([0, 2, 4, 6, 8])
    got = [(int(i), int(k)) for rows, ks in culling.every_pair(rays, spheres, size=4) for i, k in zip(rows, ks)]
    assert sorted(got) == sorted((i, k) for i in rays for k in spheres)


# Lines against the unit box [0, 1]^3, each (origin, direction, meets): parallel to an axis (a direction component
# of 0: the line lies wholly in that slab or wholly outside it), on a face (0/0 in the slab's division) and
# beside the box; one oblique line through it.
AXIS_LINES = [
    ((-5.0, 0.5, 0.5), (1.0, 0.0, 0.0), True),   # along x through the middle
    ((0.5, -5.0, 0.5), (0.0, 1.0, 0.0), True),
    ((0.0, -5.0, 0.5), (0.0, 1.0, 0.0), True),   # in the face x = 0
    ((1.0, -5.0, 0.5), (0.0, 1.0, 0.0), True),   # in the face x = 1
    ((0.5, 0.0, -5.0), (0.0, 0.0, 2.0), True),   # in the face y = 0
    ((-0.5, -5.0, 0.5), (0.0, 1.0, 0.0), False),  # beside x = 0
    ((1.5, -5.0, 0.5), (0.0, 1.0, 0.0), False),   # beside x = 1
    ((0.5, 1.0 + 2.0 ** -52, -5.0), (0.0, 0.0, 1.0), False),  # one ulp above the face y = 1
    ((-1.0, 1.0, 0.5), (1.0, -1.0, 0.0), True),   # touches the edge x = y = 0 only: enter == leave
    ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0), True),
]


def test_line_meets_is_exact_for_lines_parallel_to_an_axis():
    """The slab test on lines with a direction component of 0: in the slab (ends included: a line in a face
    meets the box) or not, whatever the division gives (0/0 on a face), and without a floating-point warning;
    the default is to expect such lines (``flat_possible``)."""
    o, d, expected = (np.array(x, dtype=np.float64).T for x in zip(*AXIS_LINES))
    box = [np.zeros(len(expected)) for _ in range(3)], [np.ones(len(expected)) for _ in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(culling.line_meets(o, d, *box, flat_possible=True), expected)
        np.testing.assert_array_equal(culling.line_meets(o, d, *box), expected)
    oblique = slice(-1, None)  # no component 0: the promise that lets the check go
    assert culling.line_meets(o[:, oblique], d[:, oblique], *([x[oblique] for x in b] for b in box),
                              flat_possible=False).tolist() == [True]


# --- the fold of certified hits ------------------------------------------------------------------------------------


def one_pass_per_sphere(o, d, c, r, tmin, tmax):
    """The oracle's previous algorithm, kept here as the reference: every valid ray through the double-word pass
    against each valid sphere in turn, each pass merged into the best hit so far (a certified hit whose enclosure
    overlaps the best one's: undecided), then the certified rounding and the rational fallback. (index, t32, t64,
    fallback_rays)."""
    o, d = np.asarray(o, dtype=np.float64), np.asarray(d, dtype=np.float64)
    c, r = np.asarray(c, dtype=np.float64), np.asarray(r, dtype=np.float64)
    n = len(o)
    valid_ray, valid_sphere = gaps.valid_rays(o, d), gaps.valid_spheres(c, r)
    o_cols = tuple(np.ascontiguousarray(np.where(valid_ray, o[:, j], 0.0)) for j in range(3))
    ray = gaps.ray_terms(tuple(np.ascontiguousarray(np.where(valid_ray, d[:, j], 1.0)) for j in range(3)))
    best_t, best_rel, best_index = (np.full(n, np.inf), np.zeros(n)), np.zeros(n), np.full(n, -1)
    undecided = np.zeros(n, dtype=bool)
    for k in np.flatnonzero(valid_sphere):
        with np.errstate(all="ignore"):
            decided, hit, t, rel = exact._sphere_pass(ray, gaps.line_terms(o_cols, ray, c[k], r[k]), tmin, tmax)
            lo, hi = t[0] - rel * np.abs(t[0]), t[0] + rel * np.abs(t[0])
            best_lo, best_hi = best_t[0] - best_rel * np.abs(best_t[0]), best_t[0] + best_rel * np.abs(best_t[0])
        overlap = hit & (best_index >= 0) & ~((hi < best_lo) | (lo > best_hi))
        undecided |= ~decided | overlap
        better = hit & ~overlap & ((best_index < 0) | (hi < best_lo))
        best_t = tuple(np.where(better, t[j], best_t[j]) for j in range(2))
        best_rel, best_index = np.where(better, rel, best_rel), np.where(better, k, best_index)
    undecided &= valid_ray
    best_index = np.where(valid_ray, best_index, -1)
    hit = best_index >= 0
    t32, t64 = np.full(n, np.inf, dtype=np.float32), np.full(n, np.inf)
    if hit.any():
        t_hit = (best_t[0][hit], best_t[1][hit])
        t32[hit], sure32 = exact._certified_round(t_hit, best_rel[hit], np.float32)
        t64[hit], sure64 = exact._certified_round(t_hit, best_rel[hit], np.float64)
        undecided[np.flatnonzero(hit)[~(sure32 & sure64)]] = True
    for i in np.flatnonzero(undecided):
        best_index[i], root = rational.closest_hit(o[i], d[i], c, r, tmin, tmax, valid_sphere)
        t32[i], t64[i] = (root.round(t) if root is not None else np.inf for t in (np.float32, np.float64))
    return best_index.astype(np.int32), t32, t64, int(undecided.sum())


@pytest.mark.parametrize("cull", [True, False])
def test_fold_equals_one_pass_per_sphere(cull):
    """Near-ties (duplicated shells, touching spheres), many hits per ray, clipped: the same index, roots and
    fallback count as the reference loop."""
    print(f"seed={SEED}")
    rng = np.random.default_rng([SEED, 13])
    radii = np.linspace(0.5, 3.0, 12)
    c = np.concatenate([np.zeros((24, 3)), [[-1.0, 7.0, 0.0], [1.0, 7.0, 0.0]], rng.uniform(-5, 5, (10, 3))])
    r = np.concatenate([radii, np.nextafter(radii, 10.0), [1.0, 1.0], rng.uniform(0.2, 1.5, 10)])
    o, d = rng.uniform(-6, 8, (300, 3)), rng.normal(size=(300, 3))
    o[:60], d[:60] = [0.0, 9.0, 0.0], np.column_stack([rng.normal(size=60) * 0.2, -np.ones(60), np.zeros(60)])
    for dtype in (np.float32, np.float64):
        args = tuple(np.asarray(x, dtype=dtype) for x in (o, d, c, r))
        for tmin, tmax in ((0.0, math.inf), (-math.inf, math.inf), (0.5, 6.0)):
            with np.errstate(all="ignore"), tree_always():
                got = exact_intersect(*args, tmin, tmax, cull=cull)
                want = one_pass_per_sphere(*args, tmin, tmax)
            context = f"{dtype.__name__} [{tmin}, {tmax}] seed={SEED}"
            for name, value in zip(("index", "t_float32", "t_float64"), want[:3]):
                assert getattr(got, name).tobytes() == value.tobytes(), f"{name}: {context}"
            assert got.fallback_rays == want[3] > 0, context


def test_tame_rays_and_the_tree_agree_with_prefilter_tameness():
    """The tree holds exactly the tame valid spheres; a sphere outside the window is a candidate of every ray."""
    c = np.array([[0.0, 0.0, 0.0], [1e55, 0.0, 0.0], [3.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    r = np.array([1.0, 1e54, 1.0, 1.0])
    valid, tame = gaps.valid_spheres(c, r), prefilter.tame(np.column_stack([c, r]))
    assert valid.tolist() == [True, True, True, False] and tame.tolist() == [True, False, True, False]
    tree = culling.SphereTree(c, r, np.flatnonzero(valid & tame), np.flatnonzero(valid & ~tame), 10.0)
    o = np.array([[0.0, 5.0, 5.0]])
    d = np.array([[0.0, 0.0, 1.0]])   # misses spheres 0 and 2 by far
    got = {int(k) for _, ks in tree.candidates(o.T.copy(), d.T.copy(), np.arange(1)) for k in ks}
    assert got == {1}
