"""Numba kernels of the vertex-centred Darcy scheme (private; plain arrays in and out).

Notation shared by all kernels (docs/design.md, fluid, docs/fluid.md):

- ``indptr, nbr, cond``: node-to-neighbour CSR of the flow operator. For node ``a`` the entries
  ``e in indptr[a]:indptr[a + 1]`` name a neighbour ``b = nbr[e]`` and the side conductance
  ``C_ab = cond[e]`` [m^3/(Pa s)] (thickness included). Both directions of a side hold the same
  float, so a flow leaving ``a`` arrives at ``b`` exactly.
- ``p``: nodal pressure [Pa]; ``vol``: nodal pore volume ``V`` [m^3].
- ``state``: per node 0 = inactive (in no triangle), 1 = free, 2 = pressure prescribed.
- Fluid content is counted as *reference volume* ``V r(p)`` [m^3], with ``r = rho / rho_ref``
  the relative density; mass = ``rho_ref`` times it. Liquid (``kind`` 0, linearised):
  ``r = 1 + (p - p_ref) / B`` (a linear operator). Ideal gas (``kind`` 1):
  ``r = (p / p_ref)**(1 / gamma)``.
- Net mass OUTflow of node ``a`` (reference volume per second):
  ``F_a = sum_b C_ab (Phi(p_a) - Phi(p_b))`` with the Kirchhoff potential ``Phi(p) = int r dp``:
  ``Phi = p`` for the liquid (``F = K p``, ``K`` the P1 stiffness) and
  ``Phi = gamma / (gamma + 1) p r(p)`` for the gas. The side flow is then the exact steady
  one-dimensional flow between the two nodes, whatever their pressure ratio, and it rises with
  the upstream pressure and falls with the downstream one (a mean density ``(r_a + r_b) / 2``
  times ``p_a - p_b`` does not: it grows with the downstream pressure when that is far below
  the upstream one, which drove Newton to negative pressures at a blasthole wall).
- ``inflow``: prescribed inflow per node [m^3/s at reference density].

Every kernel loops over nodes and gathers through the CSR, writing only its own node's
entries: results do not depend on the number of threads.
"""

from __future__ import annotations

from contextlib import contextmanager

import numba
import numpy as np
from numba import njit, prange

LIQUID = 0
GAS = 1

#: Below this many nodes the kernels run on one thread (`serial_below`): a parallel region
#: costs microseconds to start and, on a loaded machine, milliseconds when a worker thread is
#: descheduled, while the whole kernel takes a few tens of microseconds.
PARALLEL_MIN_NODES = 20_000


@contextmanager
def serial_below(n_nodes: int):
    """Run the enclosed kernels on one numba thread when ``n_nodes < PARALLEL_MIN_NODES``.

    Results are identical either way (every kernel writes per node, in a fixed order).
    """
    if n_nodes >= PARALLEL_MIN_NODES or numba.get_num_threads() == 1:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


@njit(cache=True)
def rel_density(p, kind, bulk, pref, gamma):
    """Relative density ``rho / rho_ref`` of the fluid at pressure ``p`` [Pa]."""
    if kind == LIQUID:
        return 1.0 + (p - pref) / bulk
    return (p / pref) ** (1.0 / gamma)


@njit(cache=True)
def rel_density_slope(p, kind, bulk, pref, gamma):
    """``d r / d p`` [1/Pa]: ``1 / B`` (liquid), ``r / (gamma p)`` (gas)."""
    if kind == LIQUID:
        return 1.0 / bulk
    return (p / pref) ** (1.0 / gamma) / (gamma * p)


@njit(cache=True)
def pressure_of(r, kind, bulk, pref, gamma):
    """Pressure [Pa] of relative density ``r`` (inverse of `rel_density`)."""
    if kind == LIQUID:
        return pref + bulk * (r - 1.0)
    return pref * r**gamma


@njit(cache=True, parallel=True)
def outflow_linear(indptr, nbr, cond, p, out):
    """Net volumetric outflow ``out[a] = sum_b C_ab (p_a - p_b)`` [m^3/s] (``= K p``)."""
    n = indptr.shape[0] - 1
    for a in prange(n):
        pa = p[a]
        s = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            s += cond[e] * (pa - p[nbr[e]])
        out[a] = s


@njit(cache=True, parallel=True)
def side_flows(sides, side_cond, p, out):
    """Flow from ``sides[s, 0]`` to ``sides[s, 1]``: ``C_s (p_i - p_j)`` [m^3/s]."""
    for s in prange(sides.shape[0]):
        out[s] = side_cond[s] * (p[sides[s, 0]] - p[sides[s, 1]])


@njit(cache=True)
def potential(p, r, kind, gamma):
    """Kirchhoff potential ``Phi(p) = int r dp`` [Pa] at ``p`` with ``r = r(p)``."""
    if kind == LIQUID:
        return p
    return gamma / (gamma + 1.0) * p * r


@njit(cache=True, parallel=True)
def fill_rel_density(p, kind, bulk, pref, gamma, out):
    """``out[a] = r(p[a])`` for every node."""
    for a in prange(p.shape[0]):
        out[a] = rel_density(p[a], kind, bulk, pref, gamma)


@njit(cache=True, parallel=True)
def mass_outflow(indptr, nbr, cond, p, r, kind, gamma, state, out, dirichlet_in):
    """Net mass outflow ``F_a`` [m^3/s at reference density] and inflow from prescribed nodes.

    ``out[a] = sum_b C_ab (Phi_a - Phi_b)`` for every node; ``dirichlet_in[a]`` is the part
    ``sum_{b prescribed} C_ab (Phi_b - Phi_a)`` that a free node ``a`` receives from
    pressure-prescribed neighbours (zero for other nodes).
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        phia = potential(p[a], r[a], kind, gamma)
        s = 0.0
        d = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            f = cond[e] * (phia - potential(p[b], r[b], kind, gamma))
            s += f
            if state[b] == 2:
                d -= f
        out[a] = s
        dirichlet_in[a] = d if state[a] == 1 else 0.0


@njit(cache=True, parallel=True)
def prescribed_outflow(indptr, nbr, cond, prescribed, p_free, p_prescribed, kind, bulk, pref,
                       gamma, state, out):  # fmt: skip
    """Net mass flow from the free nodes into each prescribed node [m^3/s at reference density].

    ``out[q] = sum_{a free} C_ab (Phi(p_free[a]) - Phi(p_prescribed[b]))`` for
    ``b = prescribed[q]``,
    the free neighbours at the pressures ``p_free`` and the prescribed node at
    ``p_prescribed`` (the same array for the explicit and theta schemes; the diagonal scheme
    sees its free nodes at the new and the prescribed ones at the old pressure); each side
    flow is the Kirchhoff flux the free node's own kernel computes, so ``sum(out)`` is the
    ledger's outflow to round-off.
    Positive: mass leaves the free nodes into ``b``; negative: ``b`` feeds the domain.
    """
    for q in prange(prescribed.shape[0]):
        b = prescribed[q]
        pb = p_prescribed[b]
        rb = 1.0 if kind == LIQUID else rel_density(pb, kind, bulk, pref, gamma)
        phib = potential(pb, rb, kind, gamma)
        s = 0.0
        for e in range(indptr[b], indptr[b + 1]):
            a = nbr[e]
            if state[a] != 1:
                continue
            pa = p_free[a]
            ra = 1.0 if kind == LIQUID else rel_density(pa, kind, bulk, pref, gamma)
            s += cond[e] * (potential(pa, ra, kind, gamma) - phib)
        out[q] = s


@njit(cache=True, parallel=True)
def explicit_liquid(indptr, nbr, cond, p, storage, inflow, state, dt, p_out, dirichlet_in):
    """One explicit (forward Euler) step of the liquid, fused operator and update.

    ``p_out[a] = p[a] + dt (q_a - F_a) / S_a`` for free nodes, with the storage coefficient
    ``S_a = V_a / B`` [m^3/Pa]; other nodes copy ``p``. ``dirichlet_in`` as in `mass_outflow`.
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        if state[a] != 1:
            p_out[a] = p[a]
            dirichlet_in[a] = 0.0
            continue
        pa = p[a]
        s = 0.0
        d = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            f = cond[e] * (pa - p[b])
            s += f
            if state[b] == 2:
                d -= f
        p_out[a] = pa + dt * (inflow[a] - s) / storage[a]
        dirichlet_in[a] = d


@njit(cache=True, parallel=True)
def explicit_gas(
    indptr, nbr, cond, p, r, vol, inflow, state, bulk, pref, gamma, dt, p_out, dirichlet_in
):
    """One explicit step of the ideal gas in mass form.

    ``m_a' = V_a r_a - dt F_a + dt q_a``, ``p_a' = p(m_a' / V_a)`` for free nodes (exact mass
    balance); ``r`` holds ``r(p)``. A non-positive ``m_a'`` yields ``p_a' = nan`` (the caller
    refuses the step).
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        if state[a] != 1:
            p_out[a] = p[a]
            dirichlet_in[a] = 0.0
            continue
        ra = r[a]
        phia = potential(p[a], ra, GAS, gamma)
        s = 0.0
        d = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            f = cond[e] * (phia - potential(p[b], r[b], GAS, gamma))
            s += f
            if state[b] == 2:
                d -= f
        m = vol[a] * ra + dt * (inflow[a] - s)
        p_out[a] = pressure_of(m / vol[a], GAS, bulk, pref, gamma) if m > 0.0 else np.nan
        dirichlet_in[a] = d


@njit(cache=True, parallel=True)
def diagonal_liquid(indptr, nbr, cond, p, storage, inflow, state, dt, p_out, dirichlet_in):
    """The seed's diagonal scheme for the liquid: own node implicit, neighbours frozen.

    ``S_a (p_a' - p_a) = dt [q_a - sum_b C_ab (p_a' - p_b)]``, solved for ``p_a'`` node by node.
    ``dirichlet_in[a]`` is the inflow from prescribed neighbours as node ``a`` sees it,
    ``sum_{b prescribed} C_ab (p_b - p_a')``. The scheme is not conservative: the flow ``a``
    sends to ``b`` uses ``p_a'`` and ``p_b``, the one ``b`` receives uses ``p_b'`` and ``p_a``.
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        if state[a] != 1:
            p_out[a] = p[a]
            dirichlet_in[a] = 0.0
            continue
        csum = 0.0
        cp = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            csum += cond[e]
            cp += cond[e] * p[nbr[e]]
        pa = (storage[a] * p[a] + dt * (cp + inflow[a])) / (storage[a] + dt * csum)
        p_out[a] = pa
        d = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            if state[b] == 2:
                d += cond[e] * (p[b] - pa)
        dirichlet_in[a] = d


@njit(cache=True, parallel=True)
def diagonal_gas(
    indptr, nbr, cond, p, r, vol, inflow, state, bulk, pref, gamma, dt, tol, p_out, dirichlet_in
):
    """The diagonal scheme for the ideal gas: a scalar Newton solve per node.

    Solves ``V_a (r(p_a') - r_a) + dt [sum_b C_ab (Phi(p_a') - Phi_b) - q_a] = 0`` with the
    neighbours frozen, to relative tolerance ``tol`` (the residual rises monotonically in
    ``p_a'``);
    the iterate is kept positive. ``nan`` marks a node whose Newton iteration failed.
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        if state[a] != 1:
            p_out[a] = p[a]
            dirichlet_in[a] = 0.0
            continue
        x = p[a]
        ok = False
        for _ in range(60):
            rx = rel_density(x, GAS, bulk, pref, gamma)
            drx = rel_density_slope(x, GAS, bulk, pref, gamma)
            res = vol[a] * (rx - r[a]) - dt * inflow[a]
            jac = vol[a] * drx
            phix = potential(x, rx, GAS, gamma)
            for e in range(indptr[a], indptr[a + 1]):
                b = nbr[e]
                c = cond[e]
                res += dt * c * (phix - potential(p[b], r[b], GAS, gamma))
                jac += dt * c * rx
            step = -res / jac
            xn = x + step
            if xn <= 0.1 * x:
                xn = 0.1 * x
            converged = abs(xn - x) <= tol * abs(x)
            x = xn
            if converged:
                ok = True
                break
        p_out[a] = x if ok else np.nan
        rx = rel_density(x, GAS, bulk, pref, gamma)
        phix = potential(x, rx, GAS, gamma)
        d = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            if state[b] == 2:
                d += cond[e] * (potential(p[b], r[b], GAS, gamma) - phix)
        dirichlet_in[a] = d


@njit(cache=True, parallel=True)
def gershgorin_steps(indptr, nbr, cond, p, vol, state, kind, bulk, pref, gamma, out):
    """Per-node explicit stable step [s] from Gershgorin's theorem on the linearised update.

    The forward-Euler update of node ``a`` is ``dp_a = -dt J_a. dp / S_a`` with the storage
    coefficient ``S_a = V_a dr/dp`` and ``J`` the Jacobian of the mass outflow. Every
    eigenvalue of ``S^-1 J`` lies in a Gershgorin disc, so ``dt <= 2 S_a / R_a`` with the
    absolute row sum ``R_a = sum_b |dF_a/dp_a| + |dF_a/dp_b| = sum_b |C_ab| (r_a + r_b)``
    (``dF_a/dp_a = sum_b C_ab r_a``, ``dF_a/dp_b = -C_ab r_b``); for the liquid this is
    ``S_a / sum_b |C_ab|``. ``inf`` for nodes that are not free or have no flow.
    """
    n = indptr.shape[0] - 1
    for a in prange(n):
        if state[a] != 1:
            out[a] = np.inf
            continue
        pa = p[a]
        ra = rel_density(pa, kind, bulk, pref, gamma)
        da = rel_density_slope(pa, kind, bulk, pref, gamma)
        row = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            b = nbr[e]
            c = abs(cond[e])
            if kind == LIQUID:
                row += 2.0 * c
            else:
                row += c * (ra + rel_density(p[b], kind, bulk, pref, gamma))
        out[a] = 2.0 * vol[a] * da / row if row > 0.0 else np.inf


@njit(cache=True)
def first_invalid_volume(vol, inside):
    """First node whose pore volume is not finite, negative, or not > 0 on the mesh; else -1."""
    for a in range(vol.shape[0]):
        v = vol[a]
        if not (v >= 0.0 and v < np.inf) or (inside[a] and not v > 0.0):
            return a
    return -1


@njit(cache=True)
def liquid_row_sums(indptr, cond, out):
    """``out[a] = sum_b 2 |C_ab|`` [m^3/(Pa s)]: the liquid's Gershgorin row sums (no pressure)."""
    for a in range(indptr.shape[0] - 1):
        row = 0.0
        for e in range(indptr[a], indptr[a + 1]):
            row += 2.0 * abs(cond[e])
        out[a] = row


@njit(cache=True)
def liquid_stable_step(rows, vol, state, bulk):
    """``min_a 2 V_a / (B R_a)`` over free nodes with a flow [s]; ``inf`` if none.

    `gershgorin_steps`' liquid value, from the row sums of `liquid_row_sums`.
    """
    best = np.inf
    da = 1.0 / bulk
    for a in range(rows.shape[0]):
        if state[a] == 1 and rows[a] > 0.0:
            step = 2.0 * vol[a] * da / rows[a]
            if step < best:
                best = step
    return best


@njit(cache=True)
def liquid_content(p, vol, free, pref, bulk):
    """``(sum V_a, sum V_a (p_a - p_ref) / B)`` over the free nodes [m^3].

    One pass with compensated (Neumaier) sums: the books compare these totals to round-off,
    and a plain running sum over 10^5 nodes could lose more than pairwise summation does.
    """
    base, c_base = 0.0, 0.0
    excess, c_excess = 0.0, 0.0
    for i in range(free.shape[0]):
        a = free[i]
        v = vol[a]
        t = base + v
        c_base += (base - t) + v if abs(base) >= abs(v) else (v - t) + base
        base = t
        e = v * ((p[a] - pref) / bulk)
        t = excess + e
        c_excess += (excess - t) + e if abs(excess) >= abs(e) else (e - t) + excess
        excess = t
    return base + c_base, excess + c_excess


@njit(cache=True)
def gas_block(indptr, nbr, cond, state, source):
    """The unknowns of a gas Newton step: free nodes with a conducting side or a source.

    A side conducts when ``C != 0`` (the P1 weight of a side opposite an obtuse angle is
    negative). A free node whose sides all have ``C = 0`` and whose prescribed inflow
    ``source`` is zero keeps its pressure over a substep exactly (nothing flows in or out),
    and no other node's equation depends on it; the Newton system is the block of the
    remaining free nodes ("rows"). Returns ``(nodes, n_rows, ent_ptr, ent, ent_node,
    m_indptr, m_indices, m_pos, m_diag)``:

    - ``nodes[:n_rows]`` the block's rows (ascending), then the prescribed nodes they touch
      through a conducting side; ``ent_ptr, ent`` the operator entries of row ``k`` with
      ``C != 0`` (``ent[ent_ptr[k]:ent_ptr[k + 1]]``) and ``ent_node`` the neighbour's
      position in ``nodes``;
    - the block matrix's CSR pattern ``m_indptr, m_indices`` (local column numbers): per row
      the diagonal, then one column per conducting free neighbour, in operator order;
      ``m_pos[i]`` the data position of ``ent[i]`` (-1 for a prescribed neighbour, whose
      pressure is known) and ``m_diag[k]`` that of row ``k``'s diagonal.
    """
    n = indptr.shape[0] - 1
    local = np.full(n, -1, dtype=np.int64)
    n_rows = 0
    n_ent = 0
    for a in range(n):
        if state[a] != 1:
            continue
        c = 0
        for e in range(indptr[a], indptr[a + 1]):
            if cond[e] != 0.0:
                c += 1
        if c > 0 or source[a] != 0.0:
            local[a] = n_rows
            n_rows += 1
            n_ent += c
    nodes = np.empty(n_rows + n_ent, dtype=np.int64)
    ent_ptr = np.empty(n_rows + 1, dtype=np.int64)
    ent = np.empty(n_ent, dtype=np.int64)
    ent_node = np.empty(n_ent, dtype=np.int64)
    m_pos = np.empty(n_ent, dtype=np.int64)
    m_diag = np.empty(n_rows, dtype=np.int64)
    m_indptr = np.empty(n_rows + 1, dtype=np.int64)
    m_indices = np.empty(n_rows + n_ent, dtype=np.int64)
    k = 0
    i = 0
    m = 0
    n_nodes = n_rows
    ent_ptr[0] = 0
    m_indptr[0] = 0
    for a in range(n):
        if local[a] < 0 or state[a] != 1:
            continue
        nodes[k] = a
        m_diag[k] = m
        m_indices[m] = k
        m += 1
        for e in range(indptr[a], indptr[a + 1]):
            if cond[e] != 0.0:
                ent[i] = e
                b = nbr[e]
                if state[b] == 1:
                    m_pos[i] = m
                    m_indices[m] = local[b]
                    m += 1
                else:
                    m_pos[i] = -1
                    if local[b] < 0:  # a prescribed node, first met
                        local[b] = n_nodes
                        nodes[n_nodes] = b
                        n_nodes += 1
                ent_node[i] = local[b]
                i += 1
        k += 1
        ent_ptr[k] = i
        m_indptr[k] = m
    return (nodes[:n_nodes], n_rows, ent_ptr, ent, ent_node, m_indptr, m_indices[:m], m_pos,
            m_diag)  # fmt: skip


@njit(cache=True)
def gas_block_outflow(pn, n_rows, ent_ptr, ent, ent_node, cond, kind, bulk, pref, gamma, r, out):
    """Relative densities and mass outflows of a block at its nodes' pressures ``pn``.

    ``r[a] = r(pn[a])`` for every block node (see `gas_block`) and ``out[k] = F_a =
    sum_b C_ab (Phi_a - Phi_b)`` for each row: the sum of `mass_outflow` over the conducting
    sides only (the others add zero). Serial: a block is small.
    """
    phi = np.empty(pn.shape[0])
    for a in range(pn.shape[0]):
        r[a] = rel_density(pn[a], kind, bulk, pref, gamma)
        phi[a] = potential(pn[a], r[a], kind, gamma)
    for k in range(n_rows):
        s = 0.0
        for i in range(ent_ptr[k], ent_ptr[k + 1]):
            s += cond[ent[i]] * (phi[k] - phi[ent_node[i]])
        out[k] = s


@njit(cache=True, inline="always")
def gas_block_matrix_row(k, ent_ptr, ent, cond, m_pos, m_diag, scale, diagonal_k, data):
    """Row ``k`` of `gas_block_matrix` (its diagonal entry ``diagonal_k``)."""
    dsum = 0.0
    for i in range(ent_ptr[k], ent_ptr[k + 1]):
        c = cond[ent[i]]
        dsum += c
        if m_pos[i] >= 0:
            data[m_pos[i]] = -scale * c
    data[m_diag[k]] = scale * dsum + diagonal_k


@njit(cache=True, parallel=True)
def gas_block_matrix(rows, ent_ptr, ent, cond, m_pos, m_diag, scale, diagonal, data):
    """Data of the block matrix ``diag(diagonal) + scale L`` (see `gas_block`).

    ``L`` is the conducting sides' Laplacian: ``L_aa = sum_b C_ab`` (prescribed neighbours
    included), ``L_ab = -C_ab``. The gas Newton matrix is ``J = (diag(V r'/r) + theta h L) R``
    with ``R = diag(r)`` (the Kirchhoff flux: ``dF_a/dp_a = sum_b C r_a``,
    ``dF_a/dp_b = -C r_b``), so with ``diagonal = V r'/r`` and ``scale = theta h`` this is
    the symmetric factor of ``J``.
    """
    for k in prange(rows.shape[0]):
        gas_block_matrix_row(k, ent_ptr, ent, cond, m_pos, m_diag, scale, diagonal[k], data)


@njit(cache=True, parallel=True)
def triangle_gradients(points, triangles, p, out):
    """Pressure gradient per triangle by Gauss' theorem with side-midpoint values [Pa/m].

    ``grad p = (1/A) sum_sides p_mid N_side``, ``N_side`` the outward normal times the side
    length and ``p_mid`` the mean of the side's two nodal values (seed eqs. 14-19); exact for
    a linear field, and equal to the P1 gradient.
    """
    for t in prange(triangles.shape[0]):
        gx = 0.0
        gy = 0.0
        t0, t1, t2 = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        area2 = (points[t1, 0] - points[t0, 0]) * (points[t2, 1] - points[t0, 1]) - (
            points[t1, 1] - points[t0, 1]
        ) * (points[t2, 0] - points[t0, 0])
        for k in range(3):
            i = triangles[t, (k + 1) % 3]
            j = triangles[t, (k + 2) % 3]
            dx = points[j, 0] - points[i, 0]
            dy = points[j, 1] - points[i, 1]
            pm = 0.5 * (p[i] + p[j]) - p[t0]  # the sum of N vanishes: subtract for accuracy
            # outward normal of a counter-clockwise side i -> j, times its length: (dy, -dx)
            gx += pm * dy
            gy -= pm * dx
        out[t, 0] = 2.0 * gx / area2
        out[t, 1] = 2.0 * gy / area2


@njit(cache=True)
def first_invalid_pressure(p, state, low):
    """First node with ``state > 0`` whose pressure is not finite and above ``low`` [Pa], or -1.

    ``low`` is ``p_ref - B`` for the liquid (zero density) and 0 for the gas. Serial: it stops
    at the first offender, and the whole pass costs a few microseconds per 1e4 nodes.
    """
    for a in range(p.shape[0]):
        if state[a] > 0 and not (p[a] > low and p[a] < np.inf):
            return a
    return -1


@njit(cache=True)
def stiffness_weights(pts, tri, area, out):
    """``out[t, k] = -(N_a . N_b) / (4 A_t)`` for local side ``k`` of every triangle [-].

    ``N_j`` is the outward normal times length of the side opposite vertex ``j`` (the side
    ``j+1 -> j+2`` of a counter-clockwise triangle, normal ``(dy, -dx)``), ``a = (k+1) % 3``,
    ``b = (k+2) % 3``: the half-cotangent of the angle at vertex ``k`` (the arithmetic of the
    vectorised form, so the same floats).
    """
    for t in range(tri.shape[0]):
        v0, v1, v2 = tri[t, 0], tri[t, 1], tri[t, 2]
        # N_0: side v1 -> v2, N_1: side v2 -> v0, N_2: side v0 -> v1
        n0x, n0y = pts[v2, 1] - pts[v1, 1], -(pts[v2, 0] - pts[v1, 0])
        n1x, n1y = pts[v0, 1] - pts[v2, 1], -(pts[v0, 0] - pts[v2, 0])
        n2x, n2y = pts[v1, 1] - pts[v0, 1], -(pts[v1, 0] - pts[v0, 0])
        four_area = 4.0 * area[t]
        out[t, 0] = -(n1x * n2x + n1y * n2y) / four_area
        out[t, 1] = -(n2x * n0x + n2y * n0y) / four_area
        out[t, 2] = -(n0x * n1x + n0y * n1y) / four_area


@njit(cache=True)
def neighbour_csr(n, sides, indptr, nbr, entry_sides):
    """Node-to-neighbour CSR of sorted sides ``(i < j)``: neighbours ascending within a node.

    ``indptr`` (n + 1) is filled here; ``nbr`` and ``entry_sides`` have ``2 n_sides`` entries.
    Sides are sorted by ``(i, j)``, so the smaller neighbours of a node (from sides ``(b, a)``)
    arrive in ascending order, then the larger ones (from ``(a, b)``).
    """
    indptr[:] = 0
    for s in range(sides.shape[0]):
        indptr[sides[s, 0] + 1] += 1
        indptr[sides[s, 1] + 1] += 1
    for a in range(n):
        indptr[a + 1] += indptr[a]
    fill = indptr[:-1].copy()
    for s in range(sides.shape[0]):  # smaller neighbour i of node j
        j = sides[s, 1]
        nbr[fill[j]] = sides[s, 0]
        entry_sides[fill[j]] = s
        fill[j] += 1
    for s in range(sides.shape[0]):  # larger neighbour j of node i
        i = sides[s, 0]
        nbr[fill[i]] = sides[s, 1]
        entry_sides[fill[i]] = s
        fill[i] += 1


@njit(cache=True)
def _triangle_conductances(t, pts, tri, area, mobility):
    """``w_k K_k`` of the three local sides of triangle ``t`` [m^2/(Pa s)] (see `conductances`).

    ``w_k`` as in `stiffness_weights` (the same arithmetic); a side with ``w_k < 0`` (opposite
    an obtuse angle) uses the triangle's smallest mobility. A triangle of zero mobility (intact
    rock around a blast's cracks: most of the mesh) conducts nothing, and its geometry is not
    formed.
    """
    k0, k1, k2 = mobility[t, 0], mobility[t, 1], mobility[t, 2]
    if k0 == 0.0 and k1 == 0.0 and k2 == 0.0:
        return 0.0, 0.0, 0.0
    v0, v1, v2 = tri[t, 0], tri[t, 1], tri[t, 2]
    n0x, n0y = pts[v2, 1] - pts[v1, 1], -(pts[v2, 0] - pts[v1, 0])
    n1x, n1y = pts[v0, 1] - pts[v2, 1], -(pts[v0, 0] - pts[v2, 0])
    n2x, n2y = pts[v1, 1] - pts[v0, 1], -(pts[v1, 0] - pts[v0, 0])
    four_area = 4.0 * area[t]
    w0 = -(n1x * n2x + n1y * n2y) / four_area
    w1 = -(n2x * n0x + n2y * n0y) / four_area
    w2 = -(n0x * n1x + n0y * n1y) / four_area
    if w0 < 0.0 or w1 < 0.0 or w2 < 0.0:
        kmin = min(k0, min(k1, k2))
        if w0 < 0.0:
            k0 = kmin
        if w1 < 0.0:
            k1 = kmin
        if w2 < 0.0:
            k2 = kmin
    return w0 * k0, w1 * k1, w2 * k2


@njit(cache=True)
def conductances_serial(pts, tri, area, mobility, triangle_sides, entry_sides, thickness,
                        side_cond, cond):  # fmt: skip
    """See `conductances_parallel`: the same floats, by a scatter in triangle order."""
    side_cond[:] = 0.0
    for t in range(tri.shape[0]):
        c0, c1, c2 = _triangle_conductances(t, pts, tri, area, mobility)
        side_cond[triangle_sides[t, 0]] += c0
        side_cond[triangle_sides[t, 1]] += c1
        side_cond[triangle_sides[t, 2]] += c2
    for s in range(side_cond.shape[0]):
        side_cond[s] *= thickness
    for e in range(cond.shape[0]):
        cond[e] = side_cond[entry_sides[e]]


@njit(cache=True)
def _side_rows(lo, hi, pts, tri, area, mobility, side_triangles, triangle_sides, thickness,
               side_cond):  # fmt: skip
    """Sides ``lo:hi``: ``t * (0 + c_lo + c_hi)`` over their triangles in ascending order."""
    for s in range(lo, hi):
        ta = side_triangles[s, 0]
        tb = side_triangles[s, 1]
        acc = 0.0
        for h in range(2):
            t = min(ta, tb) if h == 0 else max(ta, tb)
            if t >= 0:
                c0, c1, c2 = _triangle_conductances(t, pts, tri, area, mobility)
                if triangle_sides[t, 0] == s:
                    acc += c0
                elif triangle_sides[t, 1] == s:
                    acc += c1
                else:
                    acc += c2
        side_cond[s] = thickness * acc


@njit(cache=True, parallel=True)
def conductances_parallel(pts, tri, area, mobility, side_triangles, triangle_sides, entry_sides,
                          thickness, side_cond, cond):  # fmt: skip
    """Side conductances ``C_s = t sum_T w_Tk K_Tk`` [m^3/(Pa s)] and their CSR entries.

    ``mobility`` (n_triangles, 3) is ``k / mu`` per local side; ``side_cond`` (n_sides,)
    sums the side's (one or two) triangles in ascending order, which is the order of a
    scatter over the triangles (`conductances_serial`) and of ``np.bincount`` over the
    flattened ``triangle_sides``: the same floats on any thread count. ``cond`` (2 n_sides,)
    is ``side_cond[entry_sides]``. Each side recomputes its triangles' weights (a gather: no
    two threads write the same side).
    """
    ns = side_cond.shape[0]
    b = 2048
    for blk in prange((ns + b - 1) // b):
        _side_rows(
            blk * b, min(ns, (blk + 1) * b), pts, tri, area, mobility, side_triangles,
            triangle_sides, thickness, side_cond,
        )  # fmt: skip
    for e in prange(cond.shape[0]):
        cond[e] = side_cond[entry_sides[e]]


@njit(cache=True)
def undrained_liquid(p, volume, new_volume, free, bulk, pref, out):
    """Liquid pressure after the pore volume of the ``free`` nodes changes at fixed mass [Pa].

    ``out = p`` except on ``free``: with ``e = (p - p_ref) / B = r - 1``, the new relative
    density ``r' = r V / V'`` gives ``e' = (V - V') / V' + (V / V') e`` (the arithmetic of the
    vectorised form, so the same floats).
    """
    out[:] = p
    for q in range(free.shape[0]):
        a = free[q]
        excess = (p[a] - pref) / bulk
        out[a] = pref + bulk * (
            (volume[a] - new_volume[a]) / new_volume[a] + volume[a] / new_volume[a] * excess
        )
