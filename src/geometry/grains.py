"""Macro-particles (grains) grown over the bond graph of a packing (docs/design.md).

A grain is a connected set of disks. `grow_grains` places seed disks at random and grows every
grain, one disk at a time, over the bond graph (the pairs of `geometry.find_bonds`, on a
lattice or a random packing) until every disk belongs to exactly one grain. The growth
direction controls the shape: a grain that always takes its frontier disk closest to its seed
is compact and close to convex (a discrete Voronoi cell of the seeds); one that takes a
uniformly random frontier disk is irregular and partly non-convex (an Eden cluster).

`classify_bonds` labels bonds intra-grain or inter-grain, so that each group gets its own bond
class (strong inside grains, weak between them), and `drop_inter_grain_bonds` removes the
inter-grain bonds altogether (loose grains, as in the block-caving scene). `grain_solidity`
measures how convex the grains are. Units SI ([m]).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree

from .packing import Packing

#: Bond class of a bond whose two disks belong to the same grain (`classify_bonds`).
INTRA_GRAIN = np.uint8(0)
#: Bond class of a bond joining two different grains (`classify_bonds`).
INTER_GRAIN = np.uint8(1)


# ---------------------------------------------------------------------------------------------
# numba kernels (array-only)
# ---------------------------------------------------------------------------------------------


@njit(cache=True)
def _heap_push(keys, grain, site, size, key, g, k):
    """Push ``(key, g, k)`` on the binary min-heap held in ``keys, grain, site [:size]``."""
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if keys[parent] <= key:
            break
        keys[pos] = keys[parent]
        grain[pos] = grain[parent]
        site[pos] = site[parent]
        pos = parent
    keys[pos] = key
    grain[pos] = g
    site[pos] = k


@njit(cache=True)
def _heap_pop(keys, grain, site, size):
    """Remove the minimum of the heap ``[:size]`` (size >= 1); returns its ``(grain, site)``."""
    top_g = grain[0]
    top_k = site[0]
    size -= 1
    if size > 0:
        key = keys[size]
        g = grain[size]
        k = site[size]
        pos = 0
        while True:
            child = 2 * pos + 1
            if child >= size:
                break
            if child + 1 < size and keys[child + 1] < keys[child]:
                child += 1
            if keys[child] >= key:
                break
            keys[pos] = keys[child]
            grain[pos] = grain[child]
            site[pos] = site[child]
            pos = child
        keys[pos] = key
        grain[pos] = g
        site[pos] = k
    return top_g, top_k


@njit(cache=True)
def _grow_kernel(indptr, indices, positions, seeds, convexity, rng, grain_id):
    """Grow the grains ``seeds`` over the CSR graph ``(indptr, indices)`` into ``grain_id``.

    ``grain_id`` (n,) is -1 on entry; on exit each disk reachable from a seed holds its grain
    index. A *candidate* is a pair (grain g, unassigned disk k bonded to a disk of g). Every
    step draws a coin: with probability ``convexity`` it assigns the candidate whose disk is
    closest to its grain's seed (a global min-heap keyed on the squared distance), otherwise
    a candidate drawn uniformly (a list with swap-removal). Both structures hold every
    candidate once; entries whose disk got assigned meanwhile are dropped when met. ``rng`` is
    a ``numpy.random.Generator``.
    """
    n_grains = seeds.shape[0]
    cap = max(indices.shape[0], 1)  # each (g, k) is pushed once: at most deg(k) per disk
    list_grain = np.empty(cap, np.int64)
    list_site = np.empty(cap, np.int64)
    n_list = 0
    heap_key = np.empty(cap, np.float64)
    heap_grain = np.empty(cap, np.int64)
    heap_site = np.empty(cap, np.int64)
    n_heap = 0
    use_random = convexity < 1.0
    use_closest = convexity > 0.0

    step = 0
    while True:
        if step < n_grains:
            g = step
            p = seeds[g]
            step += 1
        elif use_closest and (not use_random or rng.random() < convexity):
            p = -1
            while n_heap > 0:
                g, p = _heap_pop(heap_key, heap_grain, heap_site, n_heap)
                n_heap -= 1
                if grain_id[p] < 0:
                    break
                p = -1
            if p < 0:
                break
        else:
            p = -1
            while n_list > 0:
                r = rng.integers(0, n_list)
                g = list_grain[r]
                p = list_site[r]
                n_list -= 1
                list_grain[r] = list_grain[n_list]
                list_site[r] = list_site[n_list]
                if grain_id[p] < 0:
                    break
                p = -1
            if p < 0:
                break
        grain_id[p] = g
        sx = positions[seeds[g], 0]
        sy = positions[seeds[g], 1]
        for a in range(indptr[p], indptr[p + 1]):
            k = indices[a]
            if grain_id[k] >= 0:
                continue
            # (g, k) is already a candidate if another neighbour of k belongs to g
            known = False
            for b in range(indptr[k], indptr[k + 1]):
                q = indices[b]
                if q != p and grain_id[q] == g:
                    known = True
                    break
            if known:
                continue
            if use_random:
                list_grain[n_list] = g
                list_site[n_list] = k
                n_list += 1
            if use_closest:
                dx = positions[k, 0] - sx
                dy = positions[k, 1] - sy
                _heap_push(heap_key, heap_grain, heap_site, n_heap, dx * dx + dy * dy, g, k)
                n_heap += 1


# ---------------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------------


def _adjacency(n: int, pairs: np.ndarray) -> csr_matrix:
    """Symmetric CSR adjacency (sorted column indices) of the bond pairs."""
    i, j = pairs[:, 0], pairs[:, 1]
    data = np.ones(2 * i.size, dtype=np.int8)
    a = csr_matrix((data, (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    a.sum_duplicates()
    a.sort_indices()
    return a


def _check_pairs(pairs, n: int) -> np.ndarray:
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if p.size and (p.min() < 0 or p.max() >= n):
        raise ValueError(f"bond pairs must index disks in [0, {n - 1}], got [{p.min()}, {p.max()}]")
    if np.any(p[:, 0] == p[:, 1]):
        raise ValueError("a bond pair joins a disk to itself")
    return p


def grow_grains(
    packing: Packing | np.ndarray,
    pairs: np.ndarray,
    n_grains: int | None = None,
    *,
    seeds: np.ndarray | None = None,
    seed: int | np.random.Generator = 0,
    convexity: float = 0.5,
) -> np.ndarray:
    """Partition a packing into connected grains grown from random seeds over its bonds.

    Random process (docs/design.md, blasting and granular flow):

    1. Seeds: ``n_grains`` distinct disks drawn uniformly at random (``seed``), or the disks
       ``seeds`` given explicitly. Each seed starts its own grain.
    2. Growth: a *candidate* is a pair (grain, unassigned disk bonded to one of the grain's
       disks). Every step flips a coin: with probability ``convexity`` it assigns the
       candidate whose disk is closest to its own grain's seed (all grains then advance at
       the same radial speed, a discrete Voronoi tessellation of the seeds); otherwise it
       assigns a candidate drawn uniformly among all candidates of all grains (Eden growth:
       each grain grows at a rate proportional to its perimeter, with a rough front). It
       repeats until no candidate is left.
    3. Bond-graph components that contain no seed (e.g. rattlers of a random packing, with no
       bond) get one extra seed each, a random disk of the component, so every disk ends in
       exactly one grain; the number of grains can then exceed ``n_grains``.

    Every grain is connected through ``pairs`` (each disk joins a grain through a bond to one
    of its disks). ``convexity = 1`` gives compact grains, the discrete Voronoi cells of the
    seeds (near-convex: mean `grain_solidity` 0.995 for 100 grains on a 2e4-disk triangular
    lattice); ``convexity = 0`` gives Eden clusters with rough, partly non-convex boundaries
    (mean solidity 0.79 on the same lattice); values in between mix the two rules step by
    step (0.82, 0.89, 0.95 at 0.25, 0.5, 0.75). About 5-20 ms for 2e4 disks. The result
    depends only on the arguments: the same ``seed`` gives the same grains (the growth is a
    serial numba kernel drawing from the ``numpy.random.Generator`` made from ``seed``).

    Parameters
    ----------
    packing : Packing or ndarray, shape (n, 2)
        The disks, or their centres [m].
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs (e.g. `geometry.find_bonds`); the growth runs over this graph.
    n_grains : int, optional
        Number of random seeds, in ``[1, n]``. Give either ``n_grains`` or ``seeds``.
    seeds : ndarray of int, optional
        Indices of the seed disks (distinct); grain ``g`` grows from ``seeds[g]``.
    seed : int or numpy.random.Generator
        Seed of the random generator (seed choice and growth).
    convexity : float
        Probability in ``[0, 1]`` that a growth step assigns the candidate closest to its
        grain's seed rather than a uniformly random candidate.

    Returns
    -------
    ndarray, shape (n,), int64
        Grain index of every disk, in ``[0, n_grains_total)``; grain ``g < len(seeds)`` grows
        from the ``g``-th seed.

    Raises
    ------
    ValueError
        For a parameter outside its range; the message names it and its value.

    Examples
    --------
    >>> import geometry
    >>> pk = geometry.triangular_lattice(60, 60, 0.01)
    >>> grain = geometry.grow_grains(pk, geometry.find_bonds(pk), 20, seed=1, convexity=1.0)
    >>> int(grain.max()) + 1
    20
    """
    positions = packing.position if isinstance(packing, Packing) else packing
    positions = np.ascontiguousarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {positions.shape}")
    n = positions.shape[0]
    p = _check_pairs(pairs, n)
    if not (np.isfinite(convexity) and 0.0 <= convexity <= 1.0):
        raise ValueError(f"convexity must be in [0, 1], got {convexity!r}")
    rng = np.random.default_rng(seed)
    if (n_grains is None) == (seeds is None):
        raise ValueError("give exactly one of n_grains and seeds")
    if seeds is None:
        if int(n_grains) != n_grains or not 1 <= n_grains <= n:
            raise ValueError(f"n_grains must be an integer in [1, {n}], got {n_grains!r}")
        seed_idx = rng.choice(n, size=int(n_grains), replace=False).astype(np.int64)
    else:
        seed_idx = np.asarray(seeds, dtype=np.int64).ravel()
        if seed_idx.size == 0 or seed_idx.min() < 0 or seed_idx.max() >= n:
            raise ValueError(f"seeds must be a non-empty set of disk indices in [0, {n - 1}]")
        if np.unique(seed_idx).size != seed_idx.size:
            raise ValueError("seeds must be distinct")
    adj = _adjacency(n, p)
    n_comp, comp = connected_components(adj, directed=False)
    seeded = np.zeros(n_comp, dtype=bool)
    seeded[comp[seed_idx]] = True
    if not seeded.all():
        extra = []
        order = np.argsort(comp, kind="stable")
        starts = np.searchsorted(comp[order], np.arange(n_comp + 1))
        for c in np.flatnonzero(~seeded):
            members = order[starts[c] : starts[c + 1]]
            extra.append(members[rng.integers(members.size)])
        seed_idx = np.concatenate([seed_idx, np.asarray(extra, dtype=np.int64)])
    grain_id = np.full(n, -1, dtype=np.int64)
    _grow_kernel(
        adj.indptr.astype(np.int64),
        adj.indices.astype(np.int64),
        positions,
        seed_idx,
        float(convexity),
        rng,
        grain_id,
    )
    if np.any(grain_id < 0):  # pragma: no cover - every component holds a seed
        raise RuntimeError("grain growth left disks unassigned")
    return grain_id


def classify_bonds(pairs: np.ndarray, grain_id: np.ndarray) -> np.ndarray:
    """Bond class from the grains: `INTRA_GRAIN` (0) inside a grain, `INTER_GRAIN` (1) between.

    Parameters
    ----------
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs.
    grain_id : ndarray, shape (n,)
        Grain of every disk (`grow_grains`).

    Returns
    -------
    ndarray, shape (n_bonds,), uint8
        0 for a bond inside a grain, 1 for a bond joining two grains; usable directly as
        ``bond_class`` of ``solid.Bonds.from_pairs`` with two classes (intra, inter).
    """
    grain_id = np.asarray(grain_id)
    p = _check_pairs(pairs, grain_id.shape[0])
    return (grain_id[p[:, 0]] != grain_id[p[:, 1]]).astype(np.uint8)


def drop_inter_grain_bonds(pairs: np.ndarray, grain_id: np.ndarray) -> np.ndarray:
    """Keep only the bonds inside grains (loose grains: no bond between grains).

    Parameters
    ----------
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs.
    grain_id : ndarray, shape (n,)
        Grain of every disk (`grow_grains`).

    Returns
    -------
    ndarray, shape (n_kept, 2), int64
        The intra-grain pairs, in their input order.
    """
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return np.ascontiguousarray(p[classify_bonds(p, grain_id) == INTRA_GRAIN])


def grain_solidity(positions: np.ndarray, grain_id: np.ndarray) -> np.ndarray:
    """Convexity measure of each grain: its disks over all disks inside its convex hull.

    The solidity of grain ``g`` is ``N_g / N_hull``, where ``N_g`` is its number of disks and
    ``N_hull`` the number of disks (of any grain) whose centres lie in the convex hull of the
    centres of grain ``g`` (boundary included, to a relative round-off of 1e-9). A convex grain
    has solidity 1; disks of other grains inside its hull (notches, embayments, tendrils)
    lower it. It is the discrete form of "grain area / convex-hull area". Grains of fewer than
    three disks or of collinear centres have solidity 1.

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Disk centres [m].
    grain_id : ndarray, shape (n,)
        Grain index of every disk, in ``[0, n_grains)``.

    Returns
    -------
    ndarray, shape (n_grains,)
        Solidity in ``(0, 1]`` of each grain (dimensionless).
    """
    pos = np.asarray(positions, dtype=np.float64)
    gid = np.asarray(grain_id, dtype=np.int64)
    if gid.shape != (pos.shape[0],):
        raise ValueError(f"grain_id must have shape ({pos.shape[0]},), got {gid.shape}")
    n_grains = int(gid.max()) + 1 if gid.size else 0
    order = np.argsort(gid, kind="stable")
    starts = np.searchsorted(gid[order], np.arange(n_grains + 1))
    tree = cKDTree(pos)
    scale = float(np.ptp(pos, axis=0).max()) if pos.shape[0] else 1.0
    out = np.ones(n_grains)
    for g in range(n_grains):
        members = pos[order[starts[g] : starts[g + 1]]]
        if members.shape[0] < 3:
            continue
        try:
            hull = ConvexHull(members)
        except QhullError:  # collinear
            continue
        lo, hi = members.min(axis=0), members.max(axis=0)
        cand = tree.query_ball_point(0.5 * (lo + hi), 0.5 * np.linalg.norm(hi - lo) * 1.000001)
        pts = pos[np.asarray(cand, dtype=np.int64)]
        inside = np.all(
            pts @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9 * scale, axis=1
        )
        out[g] = members.shape[0] / max(int(inside.sum()), members.shape[0])
    return out
