"""Numba kernels of non-bonded contacts and walls (private, array-only; DESIGN 1.3).

Contacts: a Verlet list of pairs ``(i, j)``, ``i < j``, whose gap is below the skin, built by a
cell list and sorted by ``(i, j)``; a pair that is also a bond carries the bond index and is
skipped while that bond is not separated, so a separating bond hands its pair over at once.
Contact law (sign convention as for bonds: the force is that of j on i, normal positive in
tension): normal ``fn = -kn delta + eta_n g_n`` while the disks overlap (``delta > 0``) and zero
otherwise, so the spring never pulls; the dashpot is not clipped, which keeps the restitution
coefficient of the linear spring-dashpot analytic, ``e = exp(-zeta pi / sqrt(1 - zeta^2))``),
incremental
shear spring ``fs += ks g_s dt`` with viscosity ``eta_s g_s``, the total capped at
``mu kn delta`` (Coulomb), and an optional rolling spring capped at ``mu_r R* kn delta``.
``params`` = (kn, ks, mu, eta_n, eta_s, k_roll, mu_roll) [N/m, N/m, -, N s/m, N s/m, N m/rad, -].
Walls are segments; a disk touching a wall gets the same law with the wall as an immovable,
infinitely massive partner moving at its own velocity.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

BLOCK = 1024
SEPARATED = 2


@njit(cache=True)
def _cell_lists(position, cell):
    """Sort particles into square cells of side ``cell``: (order, starts, nx, ny, x0, y0)."""
    n = position.shape[0]
    x0 = position[:, 0].min()
    y0 = position[:, 1].min()
    nx = int((position[:, 0].max() - x0) / cell) + 1
    ny = int((position[:, 1].max() - y0) / cell) + 1
    ids = np.empty(n, dtype=np.int64)
    for p in range(n):
        cx = int((position[p, 0] - x0) / cell)
        cy = int((position[p, 1] - y0) / cell)
        ids[p] = cy * nx + cx
    order = np.argsort(ids, kind="mergesort")
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for p in range(n):
        starts[ids[p] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    return order, starts, nx, ny, x0, y0


@njit(cache=True)
def _neighbours(p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, out, count_only):
    cx = int((position[p, 0] - x0) / cell)
    cy = int((position[p, 1] - y0) / cell)
    k = 0
    for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
        for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
            c = gy * nx + gx
            for s in range(starts[c], starts[c + 1]):
                q = order[s]
                if q <= p:
                    continue
                dx = position[q, 0] - position[p, 0]
                dy = position[q, 1] - position[p, 1]
                reach = radius[p] + radius[q] + skin
                if dx * dx + dy * dy < reach * reach:
                    if not count_only:
                        out[k] = q
                    k += 1
    return k


@njit(cache=True, parallel=True)
def build_pairs(position, radius, skin, bond_start, bond_j, bond_state_unused):
    """Verlet pairs with gap < ``skin`` [m], sorted by (i, j), and their bond index (or -1).

    ``bond_start[i]:bond_start[i+1]`` is the range of bonds whose ``i`` is particle i (bonds
    sorted by (i, j)); the bond index of a pair is found by binary search in ``bond_j``.
    """
    n = position.shape[0]
    cell = 2.0 * radius.max() + skin
    order, starts, nx, ny, x0, y0 = _cell_lists(position, cell)
    counts = np.zeros(n + 1, dtype=np.int64)
    dummy = np.empty(0, dtype=np.int64)
    for p in prange(n):
        counts[p + 1] = _neighbours(
            p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, dummy, True
        )
    offsets = np.cumsum(counts)
    npairs = offsets[n]
    pi = np.empty(npairs, dtype=np.int32)
    pj = np.empty(npairs, dtype=np.int32)
    pb = np.empty(npairs, dtype=np.int64)
    for p in prange(n):
        lo = offsets[p]
        k = _neighbours(
            p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, pj[lo:], False
        )
        seg = pj[lo : lo + k]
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
def transfer_history(old_i, old_j, old_fs, old_mr, new_i, new_j, new_fs, new_mr):
    """Copy shear force and rolling moment of pairs present in both sorted lists."""
    a = 0
    no = old_i.shape[0]
    for c in range(new_i.shape[0]):
        while a < no and (old_i[a] < new_i[c] or (old_i[a] == new_i[c] and old_j[a] < new_j[c])):
            a += 1
        if a < no and old_i[a] == new_i[c] and old_j[a] == new_j[c]:
            new_fs[c] = old_fs[a]
            new_mr[c] = old_mr[a]
        else:
            new_fs[c] = 0.0
            new_mr[c] = 0.0


@njit(cache=True, inline="always")
def contact_law(delta, gn, gs, dw, fs, mr, r_eff, dt, kn, ks, mu, eta_n, eta_s, k_roll, mu_roll):
    """Contact forces for overlap ``delta > 0`` [m] (see module docstring).

    Returns (fn_total, fs_total, m_roll, fs_stored, dissipated [J]).
    """
    fn_el = -kn * delta
    fn = fn_el + eta_n * gn
    e_diss = (fn - fn_el) * gn * dt
    fs_old = fs
    fs = fs + ks * gs * dt
    fmax = mu * kn * delta
    fs_tot = fs + eta_s * gs
    if abs(fs_tot) > fmax:
        fs_tot = fmax if fs_tot > 0.0 else -fmax
        fs = fs_tot
    if ks > 0.0:
        e_diss += fs_tot * gs * dt - 0.5 * (fs * fs - fs_old * fs_old) / ks
    if k_roll > 0.0:
        mr_old = mr
        mr = mr + k_roll * dw * dt
        cap = mu_roll * r_eff * kn * delta
        if abs(mr) > cap:
            mr = cap if mr > 0.0 else -cap
        e_diss += mr * dw * dt - 0.5 * (mr * mr - mr_old * mr_old) / k_roll
    return fn, fs_tot, mr, fs, e_diss


@njit(cache=True)
def _contact_block(
    blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
    params, rotation, c_out, energy_blocks,
):  # fmt: skip
    nc = ci.shape[0]
    kn, ks, mu, eta_n, eta_s, k_roll, mu_roll = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6],
    )  # fmt: skip
    e_diss = 0.0
    for c in range(blk * BLOCK, min(nc, (blk + 1) * BLOCK)):
        b = cbond[c]
        i = ci[c]
        j = cj[c]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        d2 = dx * dx + dy * dy
        rsum = radius[i] + radius[j]
        if (b >= 0 and bond_state[b] != SEPARATED) or d2 >= rsum * rsum:
            if ks > 0.0:
                e_diss += 0.5 * c_fs[c] * c_fs[c] / ks  # stored shear lost on opening
            if k_roll > 0.0:
                e_diss += 0.5 * c_mr[c] * c_mr[c] / k_roll
            c_fs[c] = 0.0
            c_mr[c] = 0.0
            c_out[c, 0] = 0.0
            c_out[c, 1] = 0.0
            c_out[c, 2] = 0.0
            c_out[c, 3] = 0.0
            continue
        d = np.sqrt(d2)
        nx = dx / d
        ny = dy / d
        sx = -ny
        sy = nx
        ai = d * radius[i] / rsum
        aj = d - ai
        gx = velocity[j, 0] - velocity[i, 0]
        gy = velocity[j, 1] - velocity[i, 1]
        dw = 0.0
        if rotation:
            lever = ai * spin[i] + aj * spin[j]
            gx -= lever * sx
            gy -= lever * sy
            dw = spin[j] - spin[i]
        gn = gx * nx + gy * ny
        gs = gx * sx + gy * sy
        r_eff = radius[i] * radius[j] / rsum
        fn, fs_tot, mr, fs, e = contact_law(
            rsum - d, gn, gs, dw, c_fs[c], c_mr[c], r_eff, dt, kn, ks, mu, eta_n, eta_s,
            k_roll, mu_roll,
        )  # fmt: skip
        e_diss += e
        c_fs[c] = fs
        c_mr[c] = mr
        c_out[c, 0] = fn * nx + fs_tot * sx
        c_out[c, 1] = fn * ny + fs_tot * sy
        c_out[c, 2] = ai * fs_tot + mr
        c_out[c, 3] = aj * fs_tot - mr
    energy_blocks[blk, 0] = e_diss


@njit(cache=True, parallel=True)
def contact_pass(
    dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr, params,
    rotation, c_out, energy_blocks,
):  # fmt: skip
    """Contact forces of every Verlet pair into ``c_out`` rows (Fx, Fy, torque_i, torque_j).

    ``energy_blocks[k, 0]`` receives the energy dissipated in block k this step [J].
    """
    for blk in prange((ci.shape[0] + BLOCK - 1) // BLOCK):
        _contact_block(
            blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
            params, rotation, c_out, energy_blocks,
        )  # fmt: skip


@njit(cache=True)
def contact_pass_serial(
    dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr, params,
    rotation, c_out, energy_blocks,
):  # fmt: skip
    """Serial `contact_pass` (same results)."""
    for blk in range((ci.shape[0] + BLOCK - 1) // BLOCK):
        _contact_block(
            blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
            params, rotation, c_out, energy_blocks,
        )  # fmt: skip


@njit(cache=True)
def wall_pass(
    dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity, wall_active,
    wall_fs, params, rotation, wall_out, energy,
):  # fmt: skip
    """Move the walls by ``dt``, then disk-wall forces into ``wall_out[p] = (Fx, Fy, torque)``.

    ``energy[0]`` accumulates the work done by moving walls, ``energy[1]`` the dissipation [J].
    The force on the particle is ``fn n_w + fs t`` with ``n_w`` from the wall to the centre
    (the spring part pushes the disk off the wall) and ``t = (-n_w,y, n_w,x)``.
    """
    kn, ks, mu, eta_n, eta_s = params[0], params[1], params[2], params[3], params[4]
    n = position.shape[0]
    nw = wall_p0.shape[0]
    for w in range(nw):
        wall_p0[w, 0] += dt * wall_velocity[w, 0]
        wall_p0[w, 1] += dt * wall_velocity[w, 1]
        wall_p1[w, 0] += dt * wall_velocity[w, 0]
        wall_p1[w, 1] += dt * wall_velocity[w, 1]
    for p in range(n):
        fx = 0.0
        fy = 0.0
        tq = 0.0
        for w in range(nw):
            if not wall_active[w]:
                wall_fs[p, w] = 0.0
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
            dist2 = qx * qx + qy * qy
            r = radius[p]
            if dist2 >= r * r or dist2 == 0.0:
                if ks > 0.0:
                    energy[1] += 0.5 * wall_fs[p, w] ** 2 / ks
                wall_fs[p, w] = 0.0
                continue
            dist = np.sqrt(dist2)
            nx = qx / dist
            ny = qy / dist
            tx = -ny
            ty = nx
            delta = r - dist
            vx = velocity[p, 0] - wall_velocity[w, 0]
            vy = velocity[p, 1] - wall_velocity[w, 1]
            if rotation:
                vx -= dist * spin[p] * tx
                vy -= dist * spin[p] * ty
            un = vx * nx + vy * ny
            ut = vx * tx + vy * ty
            fn_el = kn * delta
            fn = fn_el - eta_n * un
            fs_old = wall_fs[p, w]
            fs = fs_old - ks * ut * dt
            fs_tot = fs - eta_s * ut
            fmax = mu * fn_el
            if abs(fs_tot) > fmax:
                fs_tot = fmax if fs_tot > 0.0 else -fmax
                fs = fs_tot
            wall_fs[p, w] = fs
            e = -(fn - fn_el) * un * dt - fs_tot * ut * dt
            if ks > 0.0:
                e -= 0.5 * (fs * fs - fs_old * fs_old) / ks
            energy[1] += e
            wfx = fn * nx + fs_tot * tx
            wfy = fn * ny + fs_tot * ty
            energy[0] += (wfx * wall_velocity[w, 0] + wfy * wall_velocity[w, 1]) * dt
            fx += wfx
            fy += wfy
            tq -= dist * fs_tot
        wall_out[p, 0] = fx
        wall_out[p, 1] = fy
        wall_out[p, 2] = tq


@njit(cache=True)
def contact_stored_energy(position, radius, ci, cj, cbond, bond_state, c_fs, c_mr, params):
    """Elastic energy in the active contacts [J]: ``kn delta^2 / 2 + fs^2 / (2 ks)``."""
    kn, ks, k_roll = params[0], params[1], params[5]
    total = 0.0
    for c in range(ci.shape[0]):
        b = cbond[c]
        if b >= 0 and bond_state[b] != SEPARATED:
            continue
        i = ci[c]
        j = cj[c]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        delta = radius[i] + radius[j] - np.sqrt(dx * dx + dy * dy)
        if delta > 0.0:
            total += 0.5 * kn * delta * delta
            if ks > 0.0:
                total += 0.5 * c_fs[c] * c_fs[c] / ks
            if k_roll > 0.0:
                total += 0.5 * c_mr[c] * c_mr[c] / k_roll
    return total


@njit(cache=True)
def wall_stored_energy(position, radius, wall_p0, wall_p1, wall_active, wall_fs, params):
    """Elastic energy in the disk-wall contacts [J]."""
    kn, ks = params[0], params[1]
    total = 0.0
    for p in range(position.shape[0]):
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
            delta = radius[p] - np.sqrt(qx * qx + qy * qy)
            if delta > 0.0:
                total += 0.5 * kn * delta * delta
                if ks > 0.0:
                    total += 0.5 * wall_fs[p, w] ** 2 / ks
    return total
