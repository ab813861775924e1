"""Numba kernels of the exchange (private, array-only; the laws are in `coupling.exchange`).

Each kernel writes one row per node or per side from its own inputs only; per-node sums run
over the node's triangles in the fixed order of the mesh's node-to-triangle CSR, so results do
not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

PARALLEL_MIN_NODES = 20_000  # below this the serial loops are faster (no thread wake-up)


@njit(cache=True)
def _gather_rows(lo, hi, points, tri, indptr, indices, slots, pbar, t, out):
    """Rows ``lo:hi`` of the interior part of the pressure force, gathered per node."""
    for a in range(lo, hi):
        fx = 0.0
        fy = 0.0
        for q in range(indptr[a], indptr[a + 1]):
            tt = indices[q]
            s = slots[q]
            j = tri[tt, 1 if s == 0 else (2 if s == 1 else 0)]
            k = tri[tt, 2 if s == 0 else (0 if s == 1 else 1)]
            fx += pbar[tt] * (points[j, 1] - points[k, 1])
            fy += pbar[tt] * (points[k, 0] - points[j, 0])
        out[a, 0] = 0.5 * t * fx
        out[a, 1] = 0.5 * t * fy


@njit(cache=True, parallel=True)
def pressure_forces(
    points, tri, indptr, indices, slots, pressure, bf_nodes, bf_lengths, bf_normals, bf_pressure,
    t, out, parallel,
):  # fmt: skip
    """``F_a = t sum_{T ni a} pbar_T dA_T/dx_a - t sum_{bf of a} p_bf L_bf n_bf`` into ``out``.

    ``indptr, indices, slots``: the mesh's node-to-triangle CSR and local vertex slots;
    ``dA_T/dx_a = ((y_j - y_k), (x_k - x_j)) / 2`` for the counter-clockwise ``(a, j, k)``.
    Serial: one pass over triangles scattering to their vertices (in triangle order); parallel:
    a gather per node over its triangles in CSR order. Both orders are fixed.
    """
    n = points.shape[0]
    nt = tri.shape[0]
    if parallel:
        pbar = np.empty(nt)
        for tt in prange(nt):
            pbar[tt] = (pressure[tri[tt, 0]] + pressure[tri[tt, 1]] + pressure[tri[tt, 2]]) / 3.0
        nblocks = (n + 1023) // 1024
        for blk in prange(nblocks):
            _gather_rows(
                blk * 1024, min(n, (blk + 1) * 1024), points, tri, indptr, indices, slots,
                pbar, t, out,
            )  # fmt: skip
    else:
        for a in range(n):
            out[a, 0] = 0.0
            out[a, 1] = 0.0
        h = 0.5 * t
        for tt in range(nt):
            i0 = tri[tt, 0]
            i1 = tri[tt, 1]
            i2 = tri[tt, 2]
            w = h * (pressure[i0] + pressure[i1] + pressure[i2]) / 3.0
            x0 = points[i0, 0]
            y0 = points[i0, 1]
            x1 = points[i1, 0]
            y1 = points[i1, 1]
            x2 = points[i2, 0]
            y2 = points[i2, 1]
            out[i0, 0] += w * (y1 - y2)
            out[i0, 1] += w * (x2 - x1)
            out[i1, 0] += w * (y2 - y0)
            out[i1, 1] += w * (x0 - x2)
            out[i2, 0] += w * (y0 - y1)
            out[i2, 1] += w * (x1 - x0)
    for f in range(bf_nodes.shape[0]):  # boundary faces: few, serial, fixed order
        a = bf_nodes[f]
        s = t * bf_pressure[f] * bf_lengths[f]
        out[a, 0] -= s * bf_normals[f, 0]
        out[a, 1] -= s * bf_normals[f, 1]


@njit(cache=True)
def side_permeability(
    points, sides, radius, k_matrix, open_sides, joint_aperture, residual, cap, out
):  # fmt: skip
    """Per side: ``k_matrix`` (intact), cubic law on open sides, joint aperture, capped.

    ``k_matrix`` has one value per side (matrix or Kozeny-Carman); ``joint_aperture`` is NaN
    or <= 0 where a side is not on a joint.
    """
    for s in range(sides.shape[0]):
        i = sides[s, 0]
        j = sides[s, 1]
        k = k_matrix[s]
        if open_sides[s] or joint_aperture[s] > 0.0:
            dx = points[j, 0] - points[i, 0]
            dy = points[j, 1] - points[i, 1]
            w = np.sqrt(dx * dx + dy * dy) - radius[i] - radius[j]
            if open_sides[s]:
                a = max(w, residual)
                k = max(k, a * a / 12.0)
            ja = joint_aperture[s]
            if ja > 0.0:
                a = ja + max(w, 0.0)
                k = max(k, a * a / 12.0)
        out[s] = min(k, cap)


@njit(cache=True)
def normal_shear(position, bond_i, bond_j, force, normal, shear):
    """Normal (``F . n``, positive in tension) and shear (``F . s``) part of each bond force.

    ``n`` is the unit vector from i to j, ``s = (-n_y, n_x)``; ``force`` (n_bonds, 2) [N] is the
    stored force of j on i. Writes ``normal`` and ``shear`` (n_bonds,) [N]; serial (a frame of
    output, a few ns per bond).
    """
    for b in range(bond_i.shape[0]):
        i = bond_i[b]
        j = bond_j[b]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        inv = 1.0 / np.sqrt(dx * dx + dy * dy)
        nx = dx * inv
        ny = dy * inv
        normal[b] = force[b, 0] * nx + force[b, 1] * ny
        shear[b] = -force[b, 0] * ny + force[b, 1] * nx
