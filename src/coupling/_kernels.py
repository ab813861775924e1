"""Numba kernels of the exchange (private, array-only; the laws are in `coupling.exchange`).

Each kernel writes one row per node or per side from its own inputs only; per-node sums run
over the node's triangles in the fixed order of the mesh's node-to-triangle CSR, so results do
not depend on the thread count.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

PARALLEL_MIN_NODES = 20_000  # below this the serial loops are faster (no thread wake-up)
_BLOCK = 1024  # rows per parallel work item


@njit(cache=True)
def hole_void_area(position, radius, loop):
    """Area of a hole's void [m^2] (`coupling.blast.hole_void_area`).

    The clockwise polygon through the wall centres ``loop`` less, at each wall disk, the
    sector of its interior angle: from the edge to the previous vertex, counter-clockwise to
    the edge to the next one, in ``[0, 2 pi)``.
    """
    n = loop.shape[0]
    twice = 0.0
    sectors = 0.0
    for k in range(n):
        a = loop[k]
        b = loop[(k + 1) % n]
        z = loop[(k - 1) % n]
        xa, ya = position[a, 0], position[a, 1]
        twice += xa * position[b, 1] - position[b, 0] * ya
        ang = np.arctan2(position[b, 1] - ya, position[b, 0] - xa) - np.arctan2(
            position[z, 1] - ya, position[z, 0] - xa
        )
        ang = ang % (2.0 * np.pi)
        sectors += 0.5 * ang * radius[a] * radius[a]
    return -0.5 * twice - sectors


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


@njit(cache=True)
def _boundary_face_forces(bf_nodes, bf_lengths, bf_normals, bf_pressure, t, out):
    """``out[a] -= t p_bf L_bf n_bf`` over the boundary faces (few: serial, fixed order)."""
    for f in range(bf_nodes.shape[0]):
        a = bf_nodes[f]
        s = t * bf_pressure[f] * bf_lengths[f]
        out[a, 0] -= s * bf_normals[f, 0]
        out[a, 1] -= s * bf_normals[f, 1]


@njit(cache=True)
def pressure_forces_serial(
    points, tri, pressure, bf_nodes, bf_lengths, bf_normals, bf_pressure, t, out
):  # fmt: skip
    """`pressure_forces_parallel` on one thread: one scatter over the triangles in order."""
    for a in range(points.shape[0]):
        out[a, 0] = 0.0
        out[a, 1] = 0.0
    h = 0.5 * t
    for tt in range(tri.shape[0]):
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
    _boundary_face_forces(bf_nodes, bf_lengths, bf_normals, bf_pressure, t, out)


@njit(cache=True, parallel=True)
def pressure_forces_parallel(
    points, tri, indptr, indices, slots, pressure, bf_nodes, bf_lengths, bf_normals, bf_pressure,
    t, out,
):  # fmt: skip
    """``F_a = t sum_{T ni a} pbar_T dA_T/dx_a - t sum_{bf of a} p_bf L_bf n_bf`` into ``out``.

    ``indptr, indices, slots``: the mesh's node-to-triangle CSR and local vertex slots;
    ``dA_T/dx_a = ((y_j - y_k), (x_k - x_j)) / 2`` for the counter-clockwise ``(a, j, k)``.
    A gather per node over its triangles in CSR order; `pressure_forces_serial` scatters in
    triangle order instead (both orders fixed: results do not depend on the thread count).
    """
    n = points.shape[0]
    nt = tri.shape[0]
    pbar = np.empty(nt)
    for tt in prange(nt):
        pbar[tt] = (pressure[tri[tt, 0]] + pressure[tri[tt, 1]] + pressure[tri[tt, 2]]) / 3.0
    nblocks = (n + 1023) // 1024
    for blk in prange(nblocks):
        _gather_rows(
            blk * 1024, min(n, (blk + 1) * 1024), points, tri, indptr, indices, slots,
            pbar, t, out,
        )  # fmt: skip
    _boundary_face_forces(bf_nodes, bf_lengths, bf_normals, bf_pressure, t, out)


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


@njit(cache=True)
def max_squared_distance(x, ref):
    """``max_a |x_a - ref_a|^2`` over the rows of two (n, 2) arrays [m^2]; 0 when empty."""
    m = 0.0
    for a in range(x.shape[0]):
        dx = x[a, 0] - ref[a, 0]
        dy = x[a, 1] - ref[a, 1]
        d2 = dx * dx + dy * dy
        if d2 > m:
            m = d2
    return m


@njit(cache=True)
def work_and_advance(force, x, x_prev):
    """``sum_a F_a . (x_a - x_prev_a)`` [J], then ``x_prev[:] = x`` (one pass, no temporaries)."""
    w = 0.0
    for a in range(x.shape[0]):
        w += force[a, 0] * (x[a, 0] - x_prev[a, 0]) + force[a, 1] * (x[a, 1] - x_prev[a, 1])
        x_prev[a, 0] = x[a, 0]
        x_prev[a, 1] = x[a, 1]
    return w


@njit(cache=True)
def pressure_volume_work(p_before, p_after, volume, volume_before):
    """``sum_a (p_before_a + p_after_a) / 2 (V_a - V_before_a)`` [J] (trapezoidal p dV)."""
    w = 0.0
    for a in range(volume.shape[0]):
        w += 0.5 * (p_before[a] + p_after[a]) * (volume[a] - volume_before[a])
    return w


@njit(cache=True)
def undrained_matvec(tri, gs, sw, x, y, out):
    """``out = S G M^-1/2 (G M^-1/2)^T S x`` with ``S = diag(sw)``, matrix-free [1/s^2].

    ``gs[T, v, d] = (t / 3) dA_T/dx_vd / sqrt(m_v)`` (n_triangles, 3, 2), so the cell-volume
    gradient is ``G[a, (v, d)] = sum_{T ni a, v} gs[T, v, d]``. Two scatters over the
    triangles: ``y = G^T (S x)``, then ``out = S G y``; ``y`` (n_nodes, 2) is scratch. Serial:
    a gather per node on the numba threads took 4x the serial time at 10^5 nodes.
    """
    y[:] = 0.0
    for t in range(tri.shape[0]):
        i0, i1, i2 = tri[t, 0], tri[t, 1], tri[t, 2]
        s = sw[i0] * x[i0] + sw[i1] * x[i1] + sw[i2] * x[i2]
        for v in range(3):
            node = tri[t, v]
            y[node, 0] += gs[t, v, 0] * s
            y[node, 1] += gs[t, v, 1] * s
    out[:] = 0.0
    for t in range(tri.shape[0]):
        q = 0.0
        for v in range(3):
            node = tri[t, v]
            q += gs[t, v, 0] * y[node, 0] + gs[t, v, 1] * y[node, 1]
        out[tri[t, 0]] += q
        out[tri[t, 1]] += q
        out[tri[t, 2]] += q
    for a in range(out.shape[0]):
        out[a] *= sw[a]


@njit(cache=True)
def scaled_area_gradients(pts, tri, node_scale, out):
    """``out[T, v] = node_scale[v] dA_T/dx_v`` [m times the scale], shape (n_triangles, 3, 2).

    For a counter-clockwise triangle ``(i, j, k)``: ``dA/dx_i = ((y_j - y_k), (x_k - x_j)) / 2``.
    """
    for t in range(tri.shape[0]):
        for v in range(3):
            j = tri[t, (v + 1) % 3]
            k = tri[t, (v + 2) % 3]
            s = 0.5 * node_scale[tri[t, v]]
            out[t, v, 0] = s * (pts[j, 1] - pts[k, 1])
            out[t, v, 1] = s * (pts[k, 0] - pts[j, 0])


@njit(cache=True)
def triangle_solid_thirds(pts, tri, radius, out):
    """``out[a] += S_T / 3`` over the triangles, ``S_T = sum_v theta_v r_v^2 / 2`` [m^2].

    ``theta_v`` the interior angle at ``v`` (``atan2(cross, dot)`` of the two sides from
    ``v``, as `geometry.TriangleMesh.triangle_angles`); a scatter in triangle order, serial.
    """
    for t in range(tri.shape[0]):
        s = 0.0
        for v in range(3):
            a = tri[t, v]
            j = tri[t, (v + 1) % 3]
            k = tri[t, (v + 2) % 3]
            ux = pts[j, 0] - pts[a, 0]
            uy = pts[j, 1] - pts[a, 1]
            vx = pts[k, 0] - pts[a, 0]
            vy = pts[k, 1] - pts[a, 1]
            theta = np.arctan2(ux * vy - uy * vx, ux * vx + uy * vy)
            s += theta * radius[a] * radius[a]
        third = 0.5 * s / 3.0
        for v in range(3):
            out[tri[t, v]] += third


@njit(cache=True)
def pore_volume_rows(nodal_area, solid, t, inside, min_porosity, out):
    """``out = max(t A_a - V_s,a, min_porosity V_s,a)`` on mesh nodes, 0 elsewhere [m^3].

    Returns the first mesh node whose pore volume is not > 0 or whose solid volume is not
    >= 0 (NaN included), else -1: one pass for `coupling.exchange.pore_volume`.
    """
    bad = -1
    for a in range(out.shape[0]):
        if not inside[a]:
            out[a] = 0.0
            continue
        vs = solid[a]
        vp = t * nodal_area[a] - vs
        if min_porosity > 0.0:
            vp = max(vp, min_porosity * vs)
        out[a] = vp
        if bad < 0 and not (vp > 0.0 and vs >= 0.0):
            bad = a
    return bad


@njit(cache=True)
def any_separated_side(bond_state, bond_side, separated):
    """Whether a bond in state ``separated`` has a side in the mesh (``bond_side >= 0``)."""
    for b in range(bond_state.shape[0]):
        if bond_state[b] == separated and bond_side[b] >= 0:
            return True
    return False
