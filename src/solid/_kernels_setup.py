"""Numba kernels of the solid called only from Python (private, array-only).

The CSR gather of bonds (`build_csr`) and of contacts (`build_contact_gather`), the contact
broad phase (cell lists and `build_pairs`), the transfer of contact history between Verlet
lists (`transfer_history`), and the near-wall flags (`near_walls`). Nothing here is called by
`_kernels.advance`, so these may live in their own file (numba's cache checks only the file of
the function it compiled).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True)
def build_csr(n_particles, bond_i, bond_j):
    """CSR adjacency particle -> bonds: entry ``b`` where p is ``i`` of b, ``-b-1`` where ``j``.

    Entries of a particle are in increasing bond order (deterministic gather).
    """
    nb = bond_i.shape[0]
    counts = np.zeros(n_particles + 1, dtype=np.int64)
    for b in range(nb):
        counts[bond_i[b] + 1] += 1
        counts[bond_j[b] + 1] += 1
    offsets = np.cumsum(counts)
    fill = offsets[:-1].copy()
    entries = np.empty(2 * nb, dtype=np.int32)
    for b in range(nb):
        i = bond_i[b]
        entries[fill[i]] = b
        fill[i] += 1
        j = bond_j[b]
        entries[fill[j]] = -b - 1
        fill[j] += 1
    # Bonds were visited in increasing b, so each particle's entries are ordered by bond index.
    return offsets, entries


@njit(cache=True)
def build_contact_gather(n_particles, pair_i, pair_j):
    """Offsets of the contact pairs by ``i`` and the gather of their rows by ``j``.

    Returns ``(pair_offsets, j_offsets, j_entries)``: ``pair_offsets[p]:pair_offsets[p + 1]``
    are the pairs whose ``i`` is p (pairs sorted by i: a contiguous range of rows), and
    ``j_entries[j_offsets[p]:j_offsets[p + 1]]`` the pairs whose ``j`` is p, in increasing
    order (deterministic gather).
    """
    npairs = pair_i.shape[0]
    i_counts = np.zeros(n_particles + 1, dtype=np.int64)
    j_counts = np.zeros(n_particles + 1, dtype=np.int64)
    for c in range(npairs):
        i_counts[pair_i[c] + 1] += 1
        j_counts[pair_j[c] + 1] += 1
    pair_offsets = np.cumsum(i_counts)
    j_offsets = np.cumsum(j_counts)
    fill = j_offsets[:-1].copy()
    j_entries = np.empty(npairs, dtype=np.int32)
    for c in range(npairs):
        j = pair_j[c]
        j_entries[fill[j]] = c
        fill[j] += 1
    return pair_offsets, j_offsets, j_entries


@njit(cache=True)
def _cell_lists(position, radius, cell):
    """Counting sort of particles into square cells of side >= ``cell``.

    Returns (order, starts, nx, ny, x0, y0, cell, sorted_xyr): ``order[starts[c]:starts[c+1]]``
    are the particles of cell c, and ``sorted_xyr`` holds their x, y, r in that order
    (contiguous reads in the neighbour search). The cell grows if the particles spread so far
    that the grid would exceed ``4 n + 16`` cells.
    """
    n = position.shape[0]
    x0 = position[:, 0].min()
    y0 = position[:, 1].min()
    span_x = position[:, 0].max() - x0
    span_y = position[:, 1].max() - y0
    while (int(span_x / cell) + 1) * (int(span_y / cell) + 1) > 4 * n + 16:
        cell *= 2.0
    nx = int(span_x / cell) + 1
    ny = int(span_y / cell) + 1
    ids = np.empty(n, dtype=np.int64)
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for p in range(n):
        cx = int((position[p, 0] - x0) / cell)
        cy = int((position[p, 1] - y0) / cell)
        ids[p] = cy * nx + cx
        starts[ids[p] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    sorted_xyr = np.empty((n, 3))
    for p in range(n):  # increasing p within each cell: deterministic
        k = fill[ids[p]]
        fill[ids[p]] += 1
        order[k] = p
        sorted_xyr[k, 0] = position[p, 0]
        sorted_xyr[k, 1] = position[p, 1]
        sorted_xyr[k, 2] = radius[p]
    return order, starts, nx, ny, x0, y0, cell, sorted_xyr


@njit(cache=True)
def _neighbours(p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, sxyr, out):
    """Neighbours q > p within the skin; the first ``len(out)`` go to ``out``; returns count."""
    px = position[p, 0]
    py = position[p, 1]
    rp = radius[p] + skin
    cx = int((px - x0) / cell)
    cy = int((py - y0) / cell)
    cap = out.shape[0]
    k = 0
    for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
        for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
            c = gy * nx + gx
            for s in range(starts[c], starts[c + 1]):
                dx = sxyr[s, 0] - px
                dy = sxyr[s, 1] - py
                reach = rp + sxyr[s, 2]
                if dx * dx + dy * dy < reach * reach:
                    q = order[s]
                    if q > p:
                        if k < cap:
                            out[k] = q
                        k += 1
    return k


_SCRATCH = 16  # neighbours kept per particle by the first search


@njit(cache=True, parallel=True)
def build_pairs(position, radius, skin, bond_start, bond_j):
    """Verlet pairs with gap < ``skin`` [m], sorted by (i, j), and their bond index (or -1).

    ``bond_start[i]:bond_start[i+1]`` is the range of bonds whose ``i`` is particle i (bonds
    sorted by (i, j)); the bond index of a pair is found by binary search in ``bond_j``.
    """
    n = position.shape[0]
    order, starts, nx, ny, x0, y0, cell, sxyr = _cell_lists(
        position, radius, 2.0 * radius.max() + skin
    )
    counts = np.zeros(n + 1, dtype=np.int64)
    scratch = np.empty((n, _SCRATCH), dtype=np.int32)
    for p in prange(n):  # one search; lists longer than _SCRATCH are searched again below
        counts[p + 1] = _neighbours(
            p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, sxyr, scratch[p]
        )
    offsets = np.cumsum(counts)
    npairs = offsets[n]
    pi = np.empty(npairs, dtype=np.int32)
    pj = np.empty(npairs, dtype=np.int32)
    pb = np.empty(npairs, dtype=np.int64)
    for p in prange(n):
        lo = offsets[p]
        k = offsets[p + 1] - lo
        seg = pj[lo : lo + k]
        if k <= _SCRATCH:
            for a in range(k):
                seg[a] = scratch[p, a]
        else:
            _neighbours(p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, sxyr, seg)
        # insertion sort of the (short) neighbour list: deterministic (i, j) order
        for a in range(1, k):
            v = seg[a]
            b = a - 1
            while b >= 0 and seg[b] > v:
                seg[b + 1] = seg[b]
                b -= 1
            seg[b + 1] = v
        for a in range(k):
            pi[lo + a] = p
            q = seg[a]
            # bond index of (p, q), if any
            l = bond_start[p]
            h = bond_start[p + 1]
            while l < h:
                m = (l + h) // 2
                if bond_j[m] < q:
                    l = m + 1
                else:
                    h = m
            pb[lo + a] = l if (l < bond_start[p + 1] and bond_j[l] == q) else -1
    return pi, pj, pb


@njit(cache=True)
def transfer_history(
    old_i, old_j, old_fs, old_mr, old_prev, new_i, new_j, new_fs, new_mr, new_prev
):
    """Copy the history of pairs present in both sorted lists (zero for new pairs).

    Shear force and rolling moment, and the last pass's forces ``prev (n_pairs, 2)`` kept for
    the energy books (copied when both lists have them: ``(0, 2)`` without energy tracking).
    """
    a = 0
    no = old_i.shape[0]
    with_prev = old_prev.shape[0] == no and new_prev.shape[0] == new_i.shape[0]
    for c in range(new_i.shape[0]):
        while a < no and (old_i[a] < new_i[c] or (old_i[a] == new_i[c] and old_j[a] < new_j[c])):
            a += 1
        if a < no and old_i[a] == new_i[c] and old_j[a] == new_j[c]:
            new_fs[c] = old_fs[a]
            if new_mr.shape[0]:  # empty without rolling resistance
                new_mr[c] = old_mr[a]
            if with_prev:
                new_prev[c, 0] = old_prev[a, 0]
                new_prev[c, 1] = old_prev[a, 1]
        else:
            new_fs[c] = 0.0
            if new_mr.shape[0]:
                new_mr[c] = 0.0
            if with_prev:
                new_prev[c, 0] = 0.0
                new_prev[c, 1] = 0.0


@njit(cache=True)
def near_walls(position, radius, reach, wall_p0, wall_p1, wall_active, near):
    """Flag the disks closer than ``radius + reach`` [m] to any active wall (``near[p] = 1``)."""
    for p in range(position.shape[0]):
        near[p] = 0
        for w in range(wall_p0.shape[0]):
            if not wall_active[w]:
                continue
            ex = wall_p1[w, 0] - wall_p0[w, 0]
            ey = wall_p1[w, 1] - wall_p0[w, 1]
            rx = position[p, 0] - wall_p0[w, 0]
            ry = position[p, 1] - wall_p0[w, 1]
            el2 = ex * ex + ey * ey
            u = (rx * ex + ry * ey) / el2 if el2 > 0.0 else 0.0
            u = min(max(u, 0.0), 1.0)
            qx = rx - u * ex
            qy = ry - u * ey
            lim = radius[p] + reach
            if qx * qx + qy * qy < lim * lim:
                near[p] = 1
                break
