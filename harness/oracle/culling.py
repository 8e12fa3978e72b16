"""Conservative float64 culling in front of the oracle's per-pair passes: a
bounding volume hierarchy of padded boxes over the spheres, and for each ray
the spheres whose box its *line* meets.

:func:`harness.oracle.exact.exact_intersect` takes the prefilter and the
double-word root pass only on the pairs :meth:`SphereTree.candidates` yields:
O(rays x candidates) instead of O(rays x spheres). A pair is left out only
when the double-word root pass would certainly have decided it a miss
(``miss_sure``): such a pair changes nothing in the oracle's merge, so
``index``, the rounded roots and ``fallback_rays`` are bit-identical with and
without the tree (``exact_intersect(..., cull=False)``). The test is on the
whole line, not on ``[tmin, tmax]``: a sphere behind the origin may be
tangent to the line, and the root pass would leave such a pair undecided
(the rational fallback), so culling it by the search interval would change
``fallback_rays``; the prefilter rules out such spheres as before.

Notation as in :mod:`harness.oracle.prefilter` (capitals exact, ``u =
2^-53``, ``gamma_n = n u / (1 - n u)``; Higham, *Accuracy and Stability of
Numerical Algorithms*, 2nd ed., the standard model (2.4), Lemma 3.1).
Everything here is for *tame* rays and spheres (the prefilter's window:
components 0 or of magnitude in ``[2^-160, 2^160]``; every float32 is): the
tree holds the tame valid spheres, the others are candidates of every ray
(:attr:`SphereTree.always`), and a ray that is not tame takes every sphere
(:func:`harness.oracle.exact.exact_intersect`). ``O`` bounds ``|o_i|`` over
the rays (the largest origin component of the call).

**1. A margin that decides.** If the exact line passes farther than ``R +
P`` from the centre, ``P >= 14.5 u (|F| + R)``, the double-word pass decides
``miss_sure``: then ``|X|^2 - A R^2 > A P^2 >= 210 u^2 A (FF + R^2) > 104
u^2 M`` (``M = A (2 FF + R^2)``), and that pass evaluates ``DISC`` with an
error and a bound ``err_disc`` each at most ``52 u^2 M`` (the prefilter's
docstring). A leaf's cube of half-side ``R + P`` contains that ball; its pad
is ``P = P_REL (O + max_i |C_i| + R)`` (``P_REL = 2^-30``; ``|F| + R <=
sqrt(3) (O + max |C_i|) + R``, so more than 2^18 times what 1. needs, which
also covers the rounding of ``P`` and of the leaf's corners).

**2. The slab test, rounded.** For a box ``[lo, hi]`` (float64 corners) and
a ray with ``D_i != 0`` the line enters slab ``i`` at ``a_i = (lo_i -
O_i) / D_i`` (``D_i > 0``; ``(hi_i - O_i) / D_i`` otherwise) and leaves it at
``b_i``; it meets the box iff ``max_i a_i <= min_j b_j`` (an axis with ``D_i
= 0`` is all of the line or none of it, exactly). The computed ``fl(fl(lo_i
- O_i) / D_i)`` is within ``gamma_2 |lo_i - O_i| / |D_i|`` of ``a_i``
(plus ``2^-1074`` where the quotient underflows, ``2^-914`` world units at
``|D_i| <= 2^160``), so it is at most the exact entry into the slab shrunk by
``s_i = gamma_2 (|O_i| + max(|lo_i|, |hi_i|)) + 2^-914`` on each side, and
likewise for the exits: a computed miss (``max > min``) proves that the exact
line misses the box shrunk by ``s`` on every side. Each box is therefore
padded, over what it must contain, by ``e = E_REL (O + max |corner|)``
(``E_REL = 2^-50 = 8 u``, 4x ``gamma_2``, and ``e >= 2^-210`` for tame
inputs), its corners rounded outward (``nextafter`` of the rounded value,
below or above the exact one).

**3. The tree.** A leaf is sphere ``k``'s cube of half-side ``R + P``, padded
by ``e``; a node is the union of its children's boxes, padded by its own
``e``. So every box shrunk by its ``s`` still contains what it must (a
leaf: the ball of 1.; a node: its children), and if the exact line meets the
ball of 1. it meets every box on the path from the root to the leaf shrunk by
its ``s``: every slab test on that path reports a hit, and the sphere is a
candidate. Contrapositive: a sphere that is not a candidate has an exact line
distance above ``R + P``, a decided miss by 1.

The tree is a complete binary tree over the spheres sorted by the Morton code
of their centres (Karras, "Maximizing parallelism in the construction of
BVHs, octrees, and k-d trees", HPG 2012, for the ordering; the fixed split
into halves keeps it one ``minimum`` per level); the traversal goes level by
level over flat arrays of (ray, node) pairs, vectorized, in pieces of at most
:data:`FRONTIER_MAX` pairs (memory stays bounded whatever the scene).
"""

from __future__ import annotations

import numpy as np

P_REL = 2.0**-30
"""The leaf pad ``P`` relative to ``O + max |C_i| + R``: at least 14.5 u (|F| + R) (module docstring, 1.), more than
2^18 times over; 1e-9 of the scene's scale loses no culling worth having."""
E_REL = 2.0**-50
"""The slab test's pad relative to ``O + max |corner|``: 4x ``gamma_2`` (module docstring, 2.)."""
FRONTIER_MAX = 1 << 13
"""Largest number of (ray, node) pairs tested at once (a larger level is split): the temporaries stay in cache
(measured on 10^4 spheres: 1.3x faster than 2^16, 1.1x than 2^12 or 2^14)."""
MORTON_BITS = 10
"""Bits per axis of the Morton code (a 1024^3 grid over the centres' bounding box): the order only."""


def _spread_bits(q: np.ndarray) -> np.ndarray:
    """Bits 0..9 of ``q`` moved to bits 0, 3, 6, ..., 27 (the usual magic-number interleave)."""
    q = q.astype(np.uint64) & np.uint64(0x3FF)
    for shift, mask in ((16, 0x30000FF), (8, 0x300F00F), (4, 0x30C30C3), (2, 0x9249249)):
        q = (q | (q << np.uint64(shift))) & np.uint64(mask)
    return q


def morton_order(centers: np.ndarray) -> np.ndarray:
    """Indices that sort (K, 3) finite centres by their Morton code (stable)."""
    low = centers.min(axis=0)
    span = centers.max(axis=0) - low
    scaled = (centers - low) / np.where(span > 0, span, 1.0)
    q = np.clip((scaled * (2**MORTON_BITS - 1)).astype(np.int64), 0, 2**MORTON_BITS - 1)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1)) | (_spread_bits(q[:, 2]) << np.uint64(2))
    return np.argsort(code, kind="stable")


def _pad(lo: np.ndarray, hi: np.ndarray, extra, origin_bound: float):
    """(3, K) corners grown by ``extra`` (0 or (K,)) plus the slab pad ``e`` of each box (module docstring, 2.),
    rounded outward."""
    with np.errstate(over="ignore"):
        corner = np.maximum(np.abs(lo), np.abs(hi)).max(axis=0) + extra
        grow = extra + E_REL * (origin_bound + corner)
        return np.nextafter(lo - grow, -np.inf), np.nextafter(hi + grow, np.inf)


def line_meets(o, d, lo, hi, flat_possible: bool = True) -> np.ndarray:
    """(F,) bool: the computed slab test of the lines ``o + t d`` (t real) against the boxes ``[lo, hi]``, each
    a sequence of three (F,) float64 arrays (per axis), nonempty boxes (module docstring, 2.).
    ``flat_possible=False`` promises that no direction component is 0 (one check less per axis)."""
    enter, leave = None, None
    for o_i, d_i, lo_i, hi_i in zip(o, d, lo, hi):
        with np.errstate(divide="ignore", invalid="ignore"):
            t_lo = (lo_i - o_i) / d_i
            t_hi = (hi_i - o_i) / d_i
        near, far = np.minimum(t_lo, t_hi), np.maximum(t_lo, t_hi)
        flat = d_i == 0 if flat_possible else None
        if flat_possible and flat.any():  # all of the line in the slab, or none of it: exact
            inside = (lo_i <= o_i) & (o_i <= hi_i)
            near[flat] = np.where(inside[flat], -np.inf, np.inf)
            far[flat] = np.where(inside[flat], np.inf, -np.inf)
        enter = near if enter is None else np.maximum(enter, near, out=enter)
        leave = far if leave is None else np.minimum(leave, far, out=leave)
    return enter <= leave


def every_pair(rays: np.ndarray, spheres: np.ndarray, size: int = FRONTIER_MAX):
    """Yield ``(rays, spheres)`` index arrays covering every pair of ``rays`` and ``spheres`` once, in chunks of
    about ``size`` pairs (whole spheres' columns, at least one)."""
    rays, spheres = np.asarray(rays, dtype=np.int64), np.asarray(spheres, dtype=np.int64)
    if rays.size == 0:
        return
    step = max(1, size // rays.size)
    for start in range(0, spheres.size, step):
        group = spheres[start:start + step]
        yield np.tile(rays, group.size), np.repeat(group, rays.size)


def batches(chunks, size: int):
    """Re-cut a stream of ``(rows, spheres)`` index arrays into batches of about ``size`` pairs (at most
    ``size``): the passes' fixed cost per call then stays small next to their work."""
    held, count = [], 0
    for rows, spheres in chunks:
        for start in range(0, rows.size, size):
            held.append((rows[start:start + size], spheres[start:start + size]))
            count += held[-1][0].size
            if count >= size:
                joined = tuple(np.concatenate(x) for x in zip(*held))
                for cut in range(0, count, size):
                    yield joined[0][cut:cut + size], joined[1][cut:cut + size]
                held, count = [], 0
    if count:
        yield tuple(np.concatenate(x) for x in zip(*held))


class SphereTree:
    """The tree over the tame valid spheres of a call (module docstring), for rays whose origin components are
    at most ``origin_bound`` in magnitude."""

    def __init__(self, centers: np.ndarray, radii: np.ndarray, in_tree: np.ndarray, always: np.ndarray,
                 origin_bound: float):
        """``centers`` (M, 3), ``radii`` (M,) float64; ``in_tree``: indices of the tame valid spheres;
        ``always``: indices of the other valid spheres, candidates of every ray."""
        self.always = np.asarray(always, dtype=np.int64)
        self.origin_bound = float(origin_bound)
        spheres = np.asarray(in_tree, dtype=np.int64)
        if spheres.size:
            spheres = spheres[morton_order(centers[spheres])]
        self.leaf_sphere = spheres
        leaves = 1 << max(int(spheres.size - 1).bit_length(), 0)
        self.first_leaf = leaves
        lo = np.full((3, 2 * leaves), np.inf)
        hi = np.full((3, 2 * leaves), -np.inf)
        if spheres.size:
            c, r = centers[spheres].T, radii[spheres]
            with np.errstate(over="ignore"):
                # P of the module docstring, 1.: the leaf's cube holds the ball of radius R + P.
                half = r + P_REL * ((self.origin_bound + np.abs(c).max(axis=0)) + r)
            lo[:, leaves:leaves + spheres.size], hi[:, leaves:leaves + spheres.size] = _pad(c, c, half,
                                                                                            self.origin_bound)
        width = leaves // 2
        while width >= 1:
            child_lo, child_hi = lo[:, 2 * width:4 * width], hi[:, 2 * width:4 * width]
            union_lo = np.minimum(child_lo[:, 0::2], child_lo[:, 1::2])
            union_hi = np.maximum(child_hi[:, 0::2], child_hi[:, 1::2])
            full = np.isfinite(union_lo[0])
            node_lo, node_hi = _pad(union_lo[:, full], union_hi[:, full], 0.0, self.origin_bound)
            lo[:, width:2 * width][:, full], hi[:, width:2 * width][:, full] = node_lo, node_hi
            width //= 2
        self.lo, self.hi = lo, hi
        self.nonempty = np.isfinite(lo[0])

    def candidates(self, o_cols: np.ndarray, d_cols: np.ndarray, rays: np.ndarray):
        """Yield ``(rays, spheres)`` index arrays: the pairs of the rays ``rays`` (indices into the (3, N)
        float64 ``o_cols``, ``d_cols``; tame, valid, ``|o_i| <= origin_bound``) and the tree's spheres whose
        leaf box their line meets, then those rays against :attr:`always`. Each pair once, in no set order."""
        rays = np.asarray(rays, dtype=np.int64)
        yield from every_pair(rays, self.always)
        if rays.size == 0 or self.leaf_sphere.size == 0:
            return
        flat_possible = bool((np.take(d_cols, rays, axis=1) == 0).any())
        stack = [(rays[i:i + FRONTIER_MAX], np.ones(rays[i:i + FRONTIER_MAX].size, dtype=np.int64))
                 for i in range(0, rays.size, FRONTIER_MAX)]
        while stack:
            ray, node = stack.pop()
            meets = line_meets(*([np.take(x, at) for x in table] for table, at in
                                 ((o_cols, ray), (d_cols, ray), (self.lo, node), (self.hi, node))), flat_possible)
            ray, node = ray[meets], node[meets]
            if node.size == 0:
                continue
            if node[0] >= self.first_leaf:  # a complete tree: a frontier is one level
                yield ray, self.leaf_sphere[node - self.first_leaf]
                continue
            child = (2 * node[:, None] + np.arange(2)).ravel()
            ray = np.repeat(ray, 2)
            keep = self.nonempty[child]
            ray, child = ray[keep], child[keep]
            stack.extend((ray[i:i + FRONTIER_MAX], child[i:i + FRONTIER_MAX])
                         for i in range(0, child.size, FRONTIER_MAX))
