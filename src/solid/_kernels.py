"""Numba kernels of the particle lattice (private, array-only).

One scalar law (`bond_law`), one parallel loop over bonds that applies it (`bond_pass`), and one
parallel loop over particles that gathers the bond forces through a CSR adjacency and integrates
(`particle_pass`); the same for non-bonded contacts (`contact_law`, `build_pairs`,
`contact_pass`) and walls (`wall_pass`). `advance` runs whole steps without returning to
Python. Contacts and walls live in this module too: numba's cache only checks the file of the
function it compiled, so kernels that `advance` calls must share its file to be recompiled
when they change.

Symbols (docs/design.md, bonds and motion), for bond b = (i, j):
    d, n, s      length, unit normal i->j, tangent (-n_y, n_x)
    ai, aj       lever arms d r_i/(r_i+r_j), d r_j/(r_i+r_j)
    g            v_j - v_i - (ai w_i + aj w_j) s   (relative velocity at the contact)
    fn, fs, m    stored elastic normal force (tension > 0), shear force, moment on i
    out[b]       (Fx, Fy, torque on i, torque on j) of the total bond force on i
Race-freedom and determinism: the bond loop writes only row b of its outputs; the particle loop
writes only particle p and sums its bonds in the fixed CSR order, so results are bitwise
independent of the thread count. Energy sums are formed per fixed-size block and added in block
order by the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

BLOCK = 1024  # items per block of the parallel loops (fixed: keeps reductions deterministic)
PARALLEL_MIN_BONDS = 8 * BLOCK  # below this the serial passes are faster (no thread wake-up)

INTACT = 0
YIELDED = 1
SEPARATED = 2
MODE_TENSILE = 1
MODE_SHEAR = 2


@njit(cache=True, inline="always")
def bond_law(fn, fs, m, gn, gs, dw, d, inv_d, dt, kn, ks, kr, f_t, coh, tan_phi, alpha, state):
    """Rate-form elastic update and Mohr-Coulomb yield of one bond (docs/design.md, bonds).

    Parameters are the co-rotated stored forces ``fn, fs`` [N] and moment ``m`` [N m], the
    relative contact velocity ``gn, gs`` [m/s], the relative spin ``dw = w_j - w_i`` [rad/s],
    the bond length ``d`` [m] and its inverse, the step ``dt`` [s], the class parameters and
    the bond state.

    Returns
    -------
    (fn, fs, m, state, mode, e_slip, e_break)
        Updated stored forces, the new state, the failure mode if the bond yielded now (else
        0), the energy removed by the return to the yield surface [J] and the energy released
        by separation [J], both in the leapfrog sense: the drop of stored energy less half the
        work the removed force would do over the step (exact for a linear spring).
    """
    fn = fn + kn * gn * dt
    fs = fs + ks * gs * dt
    m = m + d * d * kr * dw * dt
    mode = 0
    e_slip = 0.0
    e_break = 0.0
    if state == INTACT:
        fn_eff = fn + 2.0 * alpha * inv_d * abs(m)
        if fn_eff > f_t:
            state = YIELDED
            mode = MODE_TENSILE
        elif abs(fs) > coh - tan_phi * fn_eff:
            state = YIELDED
            mode = MODE_SHEAR
    if state == YIELDED:
        if fn >= 0.0:
            # Tension on a yielded bond: it separates and releases its stored energy.
            # In leapfrog terms the release is the stored energy less half the work the
            # dropped force would do over this step: F^2/2K - F.g dt/2 (exact for a spring).
            e_break = 0.5 * fn * fn / kn - 0.5 * fn * gn * dt
            if ks > 0.0:
                e_break += 0.5 * fs * fs / ks - 0.5 * fs * gs * dt
            if kr > 0.0:
                e_break += 0.5 * m * m / (kr * d * d) - 0.5 * m * dw * dt
            return 0.0, 0.0, 0.0, SEPARATED, mode, 0.0, e_break
        if alpha > 0.0 and kr > 0.0:
            m_cap = -fn * d / (2.0 * alpha)
            if abs(m) > m_cap:
                m_new = m_cap if m > 0.0 else -m_cap
                e_slip += 0.5 * (m * m - m_new * m_new) / (kr * d * d) - 0.5 * (m - m_new) * dw * dt
                m = m_new
        fn_eff = fn + 2.0 * alpha * inv_d * abs(m)
        fs_max = -tan_phi * fn_eff
        if abs(fs) > fs_max and ks > 0.0:
            fs_new = fs_max if fs > 0.0 else -fs_max
            e_slip += 0.5 * (fs * fs - fs_new * fs_new) / ks - 0.5 * (fs - fs_new) * gs * dt
            fs = fs_new
    return fn, fs, m, state, mode, e_slip, e_break


@njit(cache=True)
def _bond_block(
    blk,
    time,
    dt,
    position,
    velocity,
    spin,
    radius,
    bond_i,
    bond_j,
    bond_class,
    force,
    moment,
    state,
    mode,
    time_yield,
    time_separation,
    kn_c,
    ks_c,
    kr_c,
    eta_n_c,
    eta_s_c,
    eta_r_c,
    f_t_c,
    coh_c,
    tan_phi_c,
    alpha_c,
    rotation,
    viscous,
    out,
    energy_blocks,
    vis_prev,
    track_visc,
):
    """Bond pass over block ``blk`` (see `bond_pass`)."""
    nb = bond_i.shape[0]
    e_visc = 0.0
    e_slip_sum = 0.0
    e_break_sum = 0.0
    for b in range(blk * BLOCK, min(nb, (blk + 1) * BLOCK)):
        st = state[b]
        if st == SEPARATED:
            out[b, 0] = 0.0
            out[b, 1] = 0.0
            out[b, 2] = 0.0
            out[b, 3] = 0.0
            continue
        i = bond_i[b]
        j = bond_j[b]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        d = np.sqrt(dx * dx + dy * dy)
        inv_d = 1.0 / d
        nx = dx * inv_d
        ny = dy * inv_d
        sx = -ny
        sy = nx
        ai = d * radius[i] / (radius[i] + radius[j])
        aj = d - ai
        gx = velocity[j, 0] - velocity[i, 0]
        gy = velocity[j, 1] - velocity[i, 1]
        if rotation:
            wi = spin[i]
            wj = spin[j]
            lever = ai * wi + aj * wj
            gx -= lever * sx
            gy -= lever * sy
            dw = wj - wi
            h = 0.25 * (wi + wj) * dt
        else:
            dw = 0.0
            h = 0.5 * (gx * sx + gy * sy) * dt * inv_d
        gn = gx * nx + gy * ny
        gs = gx * sx + gy * sy
        # Co-rotate the stored force by dphi = 2 h (Cayley form: exactly norm-preserving).
        h2 = h * h
        inv = 1.0 / (1.0 + h2)
        c = (1.0 - h2) * inv
        sn = 2.0 * h * inv
        fx = force[b, 0]
        fy = force[b, 1]
        rfx = c * fx - sn * fy
        rfy = sn * fx + c * fy
        k = bond_class[b]
        fn, fs, m, st_new, md, e_slip, e_break = bond_law(
            rfx * nx + rfy * ny,
            rfx * sx + rfy * sy,
            moment[b],
            gn,
            gs,
            dw,
            d,
            inv_d,
            dt,
            kn_c[k],
            ks_c[k],
            kr_c[k],
            f_t_c[k],
            coh_c[k],
            tan_phi_c[k],
            alpha_c[k],
            st,
        )
        e_slip_sum += e_slip
        e_break_sum += e_break
        if st_new != st:
            state[b] = st_new
            if md != 0:
                mode[b] = md
                time_yield[b] = time
            if st_new == SEPARATED:
                time_separation[b] = time
        force[b, 0] = fn * nx + fs * sx
        force[b, 1] = fn * ny + fs * sy
        moment[b] = m
        if track_visc:
            # second half of the work of last step's viscous force, over this step's motion
            e_visc += 0.5 * (vis_prev[b, 0] * gx + vis_prev[b, 1] * gy + vis_prev[b, 2] * dw) * dt
            vis_prev[b, 0] = 0.0
            vis_prev[b, 1] = 0.0
            vis_prev[b, 2] = 0.0
        if viscous and st_new != SEPARATED:
            fvn = eta_n_c[k] * gn
            fvs = eta_s_c[k] * gs
            mv = d * d * eta_r_c[k] * dw
            # first half of the work of the new viscous force (it acts over the next step)
            e_visc += 0.5 * (fvn * gn + fvs * gs + mv * dw) * dt
            if track_visc:
                vis_prev[b, 0] = fvn * nx + fvs * sx
                vis_prev[b, 1] = fvn * ny + fvs * sy
                vis_prev[b, 2] = mv
            fn += fvn
            fs += fvs
            m += mv
        out[b, 0] = fn * nx + fs * sx
        out[b, 1] = fn * ny + fs * sy
        out[b, 2] = ai * fs + m
        out[b, 3] = aj * fs - m
    energy_blocks[blk, 0] = e_visc
    energy_blocks[blk, 1] = e_slip_sum
    energy_blocks[blk, 2] = e_break_sum


@njit(cache=True, parallel=True)
def bond_pass(
    time,
    dt,
    position,
    velocity,
    spin,
    radius,
    bond_i,
    bond_j,
    bond_class,
    force,
    moment,
    state,
    mode,
    time_yield,
    time_separation,
    kn_c,
    ks_c,
    kr_c,
    eta_n_c,
    eta_s_c,
    eta_r_c,
    f_t_c,
    coh_c,
    tan_phi_c,
    alpha_c,
    rotation,
    viscous,
    out,
    energy_blocks,
    vis_prev,
    track_visc,
    parallel,
):
    """Update every bond for one step and write its total force and torques to ``out``.

    ``energy_blocks[k]`` receives the viscous dissipation, slip dissipation and broken-bond
    energy [J] of block k in this step (columns 0, 1, 2). With ``rotation`` False, spins are
    ignored and the stored force co-rotates with the bond itself (``dphi = g.s dt / d``).
    """
    nblocks = (bond_i.shape[0] + BLOCK - 1) // BLOCK
    if parallel:
        for blk in prange(nblocks):
            _bond_block(
                blk,
                time,
                dt,
                position,
                velocity,
                spin,
                radius,
                bond_i,
                bond_j,
                bond_class,
                force,
                moment,
                state,
                mode,
                time_yield,
                time_separation,
                kn_c,
                ks_c,
                kr_c,
                eta_n_c,
                eta_s_c,
                eta_r_c,
                f_t_c,
                coh_c,
                tan_phi_c,
                alpha_c,
                rotation,
                viscous,
                out,
                energy_blocks,
                vis_prev,
                track_visc,
            )
    else:
        for blk in range(nblocks):
            _bond_block(
                blk,
                time,
                dt,
                position,
                velocity,
                spin,
                radius,
                bond_i,
                bond_j,
                bond_class,
                force,
                moment,
                state,
                mode,
                time_yield,
                time_separation,
                kn_c,
                ks_c,
                kr_c,
                eta_n_c,
                eta_s_c,
                eta_r_c,
                f_t_c,
                coh_c,
                tan_phi_c,
                alpha_c,
                rotation,
                viscous,
                out,
                energy_blocks,
                vis_prev,
                track_visc,
            )


@njit(cache=True)
def _particle_block(
    blk,
    dt,
    position,
    velocity,
    rotation_angle,
    spin,
    mass,
    inertia,
    applied_force,
    applied_torque,
    constraint,
    gravity_x,
    gravity_y,
    damping,
    csr_offsets,
    csr_entries,
    out,
    c_offsets,
    c_entries,
    c_out,
    wall_out,
    has_walls,
    x_ref,
    track_disp,
    rotation,
    want_kinetic,
    energy_blocks,
):
    """Particle pass over block ``blk`` (see `particle_pass`)."""
    n = position.shape[0]
    w_now = 0.0
    w_next = 0.0
    d_now = 0.0
    d_next = 0.0
    e_kin = 0.0
    disp2 = 0.0
    for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
        mp = mass[p]
        fx = 0.0
        fy = 0.0
        tq = 0.0
        for k in range(csr_offsets[p], csr_offsets[p + 1]):
            e = csr_entries[k]
            if e >= 0:
                fx += out[e, 0]
                fy += out[e, 1]
                tq += out[e, 2]
            else:
                b = -e - 1
                fx -= out[b, 0]
                fy -= out[b, 1]
                tq += out[b, 3]
        for k in range(c_offsets[p], c_offsets[p + 1]):
            e = c_entries[k]
            if e >= 0:
                fx += c_out[e, 0]
                fy += c_out[e, 1]
                tq += c_out[e, 2]
            else:
                b = -e - 1
                fx -= c_out[b, 0]
                fy -= c_out[b, 1]
                tq += c_out[b, 3]
        if has_walls:
            fx += wall_out[p, 0]
            fy += wall_out[p, 1]
            tq += wall_out[p, 2]
        ext_x = applied_force[p, 0] + mp * gravity_x
        ext_y = applied_force[p, 1] + mp * gravity_y
        fx += ext_x
        fy += ext_y
        cons = constraint[p]
        vx0 = velocity[p, 0]
        vy0 = velocity[p, 1]
        # Work of the non-conservative forces of this pass, F(t) . (v(t-dt/2) + v(t+dt/2)) dt/2:
        # the first half belongs before the energy report at t, the second half after it.
        if cons & 1:
            gx = ext_x - fx  # applied force plus the reaction that balances the rest
            vx1 = vx0
        else:
            gx = ext_x
            if damping > 0.0 and vx0 != 0.0:
                fd = -damping * abs(fx) * (1.0 if vx0 > 0.0 else -1.0)
                fx += fd
                d_now -= 0.5 * fd * vx0 * dt
                d_next -= 0.5 * fd * (vx0 + dt * fx / mp) * dt
            vx1 = vx0 + dt * fx / mp
        if cons & 2:
            gy = ext_y - fy
            vy1 = vy0
        else:
            gy = ext_y
            if damping > 0.0 and vy0 != 0.0:
                fd = -damping * abs(fy) * (1.0 if vy0 > 0.0 else -1.0)
                fy += fd
                d_now -= 0.5 * fd * vy0 * dt
                d_next -= 0.5 * fd * (vy0 + dt * fy / mp) * dt
            vy1 = vy0 + dt * fy / mp
        w_now += 0.5 * (gx * vx0 + gy * vy0) * dt
        w_next += 0.5 * (gx * vx1 + gy * vy1) * dt
        velocity[p, 0] = vx1
        velocity[p, 1] = vy1
        position[p, 0] += dt * vx1
        position[p, 1] += dt * vy1
        if track_disp:
            ux = position[p, 0] - x_ref[p, 0]
            uy = position[p, 1] - x_ref[p, 1]
            disp2 = max(disp2, ux * ux + uy * uy)
        if want_kinetic:
            e_kin += 0.5 * mp * (vx0 * vx1 + vy0 * vy1)
        if rotation:
            ext_t = applied_torque[p]
            tq += ext_t
            w0 = spin[p]
            if cons & 4:
                gt = ext_t - tq
                w1 = w0
            else:
                gt = ext_t
                if damping > 0.0 and w0 != 0.0:
                    td = -damping * abs(tq) * (1.0 if w0 > 0.0 else -1.0)
                    tq += td
                    d_now -= 0.5 * td * w0 * dt
                    d_next -= 0.5 * td * (w0 + dt * tq / inertia[p]) * dt
                w1 = w0 + dt * tq / inertia[p]
            w_now += 0.5 * gt * w0 * dt
            w_next += 0.5 * gt * w1 * dt
            spin[p] = w1
            rotation_angle[p] += dt * w1
            if want_kinetic:
                e_kin += 0.5 * inertia[p] * w0 * w1
    energy_blocks[blk, 0] = w_now
    energy_blocks[blk, 1] = d_now
    energy_blocks[blk, 2] = e_kin
    energy_blocks[blk, 3] = disp2
    energy_blocks[blk, 4] = w_next
    energy_blocks[blk, 5] = d_next


@njit(cache=True, parallel=True)
def particle_pass(
    dt,
    position,
    velocity,
    rotation_angle,
    spin,
    mass,
    inertia,
    applied_force,
    applied_torque,
    constraint,
    gravity_x,
    gravity_y,
    damping,
    csr_offsets,
    csr_entries,
    out,
    c_offsets,
    c_entries,
    c_out,
    wall_out,
    has_walls,
    x_ref,
    track_disp,
    rotation,
    want_kinetic,
    energy_blocks,
    parallel,
):
    """Gather bond forces per particle and advance it by one leapfrog step.

    ``v(t + dt/2) = v(t - dt/2) + dt F(t) / m`` and ``x(t + dt) = x(t) + dt v(t + dt/2)``, the
    same for spin and rotation. ``F`` holds the bond forces, gravity ``m g``, the applied force
    and the local non-viscous damping ``-damping |F| sign(v)`` per component. Held degrees of
    freedom keep their velocity. ``energy_blocks[k]`` receives, for block k, the external work
    (applied, gravity and constraint reactions), the damping dissipation, and, if
    ``want_kinetic``, the kinetic energy ``1/2 m v(t-dt/2) . v(t+dt/2)`` at time t [J].
    """
    nblocks = (position.shape[0] + BLOCK - 1) // BLOCK
    if parallel:
        for blk in prange(nblocks):
            _particle_block(
                blk,
                dt,
                position,
                velocity,
                rotation_angle,
                spin,
                mass,
                inertia,
                applied_force,
                applied_torque,
                constraint,
                gravity_x,
                gravity_y,
                damping,
                csr_offsets,
                csr_entries,
                out,
                c_offsets,
                c_entries,
                c_out,
                wall_out,
                has_walls,
                x_ref,
                track_disp,
                rotation,
                want_kinetic,
                energy_blocks,
            )
    else:
        for blk in range(nblocks):
            _particle_block(
                blk,
                dt,
                position,
                velocity,
                rotation_angle,
                spin,
                mass,
                inertia,
                applied_force,
                applied_torque,
                constraint,
                gravity_x,
                gravity_y,
                damping,
                csr_offsets,
                csr_entries,
                out,
                c_offsets,
                c_entries,
                c_out,
                wall_out,
                has_walls,
                x_ref,
                track_disp,
                rotation,
                want_kinetic,
                energy_blocks,
            )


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


# --- Non-bonded contacts and walls (docs/design.md, contacts and walls) -----------------------
# Numba kernels of non-bonded contacts and walls (private, array-only; docs/design.md, contacts and
# walls).
#
# Contacts: a Verlet list of pairs ``(i, j)``, ``i < j``, whose gap is below the skin, built by a
# cell list and sorted by ``(i, j)``; a pair that is also a bond carries the bond index and is
# skipped while that bond is not separated, so a separating bond hands its pair over at once.
# Contact law (sign convention as for bonds: the force is that of j on i, normal positive in
# tension): normal ``fn = -kn delta + eta_n g_n`` while the disks overlap (``delta > 0``) and zero
# otherwise, so the spring never pulls; the dashpot is not clipped, which keeps the restitution
# coefficient of the linear spring-dashpot analytic, ``e = exp(-zeta pi / sqrt(1 - zeta^2))``),
# incremental
# shear spring ``fs += ks g_s dt`` with viscosity ``eta_s g_s``, the total capped at
# ``mu kn delta`` (Coulomb), and an optional rolling spring capped at ``mu_r R* kn delta``.
# ``params`` = (kn, ks, mu, eta_n, eta_s, k_roll, mu_roll) [N/m, N/m, -, N s/m, N s/m, N m/rad, -].
# Walls are segments; a disk touching a wall gets the same law with the wall as an immovable,
# infinitely massive partner moving at its own velocity.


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
def build_pairs(position, radius, skin, bond_start, bond_j, bond_state_unused):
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
        if k <= _SCRATCH:
            for a in range(k):
                pj[lo + a] = scratch[p, a]
        else:
            _neighbours(
                p, position, radius, skin, cell, order, starts, nx, ny, x0, y0, sxyr,
                pj[lo : lo + k],
            )  # fmt: skip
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
def contact_law(
    delta, gn, gs, dw, fs, mr, r_eff, dt, kn, ks, inv_ks, mu, eta_n, eta_s, k_roll, inv_k_roll,
    mu_roll, track,
):  # fmt: skip
    """Contact forces for overlap ``delta > 0`` [m] (see module docstring).

    ``inv_ks`` and ``inv_k_roll`` are ``1/ks`` and ``1/k_roll`` (0 where the spring is 0).
    Returns (fn_total, fs_total, m_roll, fs_stored, dissipated [J]); the dissipation is only
    formed when ``track``.
    """
    fn_el = -kn * delta
    fn = fn_el + eta_n * gn
    fs_old = fs
    fs = fs + ks * gs * dt
    fmax = mu * kn * delta
    fs_tot = fs + eta_s * gs
    if abs(fs_tot) > fmax:
        fs_tot = fmax if fs_tot > 0.0 else -fmax
        fs = fs_tot
    e_diss = 0.0
    if track:
        e_diss = (fn - fn_el) * gn * dt
        e_diss += fs_tot * gs * dt - 0.5 * (fs * fs - fs_old * fs_old) * inv_ks
    if k_roll > 0.0:
        mr_old = mr
        mr = mr + k_roll * dw * dt
        cap = mu_roll * r_eff * kn * delta
        if abs(mr) > cap:
            mr = cap if mr > 0.0 else -cap
        if track:
            e_diss += mr * dw * dt - 0.5 * (mr * mr - mr_old * mr_old) * inv_k_roll
    return fn, fs_tot, mr, fs, e_diss


@njit(cache=True)
def _contact_block(
    blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
    params, rotation, c_out, energy_blocks, track,
):  # fmt: skip
    nc = ci.shape[0]
    kn, ks, mu, eta_n, eta_s, k_roll, mu_roll = (
        params[0], params[1], params[2], params[3], params[4], params[5], params[6],
    )  # fmt: skip
    inv_ks = 1.0 / ks if ks > 0.0 else 0.0
    inv_k_roll = 1.0 / k_roll if k_roll > 0.0 else 0.0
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
            # stored shear and rolling energy lost on opening
            e_diss += 0.5 * (c_fs[c] * c_fs[c] * inv_ks + c_mr[c] * c_mr[c] * inv_k_roll)
            c_fs[c] = 0.0
            c_mr[c] = 0.0
            c_out[c, 0] = 0.0
            c_out[c, 1] = 0.0
            c_out[c, 2] = 0.0
            c_out[c, 3] = 0.0
            continue
        d = np.sqrt(d2)
        inv_d = 1.0 / d
        nx = dx * inv_d
        ny = dy * inv_d
        sx = -ny
        sy = nx
        inv_rsum = 1.0 / rsum
        ai = d * radius[i] * inv_rsum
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
        r_eff = radius[i] * radius[j] * inv_rsum
        fn, fs_tot, mr, fs, e = contact_law(
            rsum - d, gn, gs, dw, c_fs[c], c_mr[c], r_eff, dt, kn, ks, inv_ks, mu, eta_n, eta_s,
            k_roll, inv_k_roll, mu_roll, track,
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
    rotation, c_out, energy_blocks, parallel, track,
):  # fmt: skip
    """Contact forces of every Verlet pair into ``c_out`` rows (Fx, Fy, torque_i, torque_j).

    ``energy_blocks[k, 0]`` receives the energy dissipated in block k this step [J] (formed
    only when ``track``).
    """
    if parallel:
        for blk in prange((ci.shape[0] + BLOCK - 1) // BLOCK):
            _contact_block(
                blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
                params, rotation, c_out, energy_blocks, track,
            )  # fmt: skip
    else:
        for blk in range((ci.shape[0] + BLOCK - 1) // BLOCK):
            _contact_block(
                blk, dt, position, velocity, spin, radius, ci, cj, cbond, bond_state, c_fs, c_mr,
                params, rotation, c_out, energy_blocks, track,
            )  # fmt: skip


@njit(cache=True)
def _wall_block(
    blk, dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity, wall_active,
    wall_fs, params, rotation, wall_out, energy_blocks, near,
):  # fmt: skip
    kn, ks, mu, eta_n, eta_s = params[0], params[1], params[2], params[3], params[4]
    n = position.shape[0]
    nw = wall_p0.shape[0]
    e_work = 0.0
    e_diss = 0.0
    for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
        if not near[p]:  # farther than r + skin from every wall at the last list build
            wall_out[p, 0] = 0.0
            wall_out[p, 1] = 0.0
            wall_out[p, 2] = 0.0
            continue
        fx = 0.0
        fy = 0.0
        tq = 0.0
        px = position[p, 0]
        py = position[p, 1]
        rp = radius[p]
        for w in range(nw):
            if not wall_active[w]:
                wall_fs[p, w] = 0.0
                continue
            # bounding-box test first: most disks are far from most walls
            if wall_fs[p, w] == 0.0 and (
                px + rp < min(wall_p0[w, 0], wall_p1[w, 0])
                or px - rp > max(wall_p0[w, 0], wall_p1[w, 0])
                or py + rp < min(wall_p0[w, 1], wall_p1[w, 1])
                or py - rp > max(wall_p0[w, 1], wall_p1[w, 1])
            ):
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
                    e_diss += 0.5 * wall_fs[p, w] ** 2 / ks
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
            e_diss += e
            wfx = fn * nx + fs_tot * tx
            wfy = fn * ny + fs_tot * ty
            e_work += (wfx * wall_velocity[w, 0] + wfy * wall_velocity[w, 1]) * dt
            fx += wfx
            fy += wfy
            tq -= dist * fs_tot
        wall_out[p, 0] = fx
        wall_out[p, 1] = fy
        wall_out[p, 2] = tq
    energy_blocks[blk, 0] = e_work
    energy_blocks[blk, 1] = e_diss


@njit(cache=True, parallel=True)
def wall_pass(
    dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity, wall_active,
    wall_fs, params, rotation, wall_out, energy_blocks, parallel, near,
):  # fmt: skip
    """Move the walls by ``dt``, then disk-wall forces into ``wall_out[p] = (Fx, Fy, torque)``.

    ``energy_blocks[k]`` receives the work done by moving walls and the dissipation [J] of
    particle block k. The force on the particle is ``fn n_w + fs t`` with ``n_w`` from the
    wall to the centre and ``t = (-n_w,y, n_w,x)``. Blocks of particles are independent
    (each writes its own rows), so the result does not depend on the thread count.
    """
    for w in range(wall_p0.shape[0]):
        wall_p0[w, 0] += dt * wall_velocity[w, 0]
        wall_p0[w, 1] += dt * wall_velocity[w, 1]
        wall_p1[w, 0] += dt * wall_velocity[w, 0]
        wall_p1[w, 1] += dt * wall_velocity[w, 1]
    nblocks = (position.shape[0] + BLOCK - 1) // BLOCK
    if parallel:
        for blk in prange(nblocks):
            _wall_block(
                blk, dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity,
                wall_active, wall_fs, params, rotation, wall_out, energy_blocks, near,
            )  # fmt: skip
    else:
        for blk in range(nblocks):
            _wall_block(
                blk, dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity,
                wall_active, wall_fs, params, rotation, wall_out, energy_blocks, near,
            )  # fmt: skip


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


@njit(cache=True, parallel=True)
def stored_energy(position, bond_i, bond_j, bond_class, force, moment, state, kn_c, ks_c, kr_c):
    """Elastic energy stored in the non-separated bonds [J] (current lengths for ``d^2 Kr``).

    Summed per fixed block and then in block order (thread-count independent).
    """
    nb = bond_i.shape[0]
    nblocks = (nb + BLOCK - 1) // BLOCK
    partial = np.zeros(nblocks)
    for blk in prange(nblocks):
        total = 0.0
        for b in range(blk * BLOCK, min(nb, (blk + 1) * BLOCK)):
            if state[b] == SEPARATED:
                continue
            i = bond_i[b]
            j = bond_j[b]
            dx = position[j, 0] - position[i, 0]
            dy = position[j, 1] - position[i, 1]
            d2 = dx * dx + dy * dy
            d = np.sqrt(d2)
            nx = dx / d
            ny = dy / d
            fn = force[b, 0] * nx + force[b, 1] * ny
            fs = -force[b, 0] * ny + force[b, 1] * nx
            k = bond_class[b]
            total += 0.5 * fn * fn / kn_c[k]
            if ks_c[k] > 0.0:
                total += 0.5 * fs * fs / ks_c[k]
            if kr_c[k] > 0.0:
                total += 0.5 * moment[b] * moment[b] / (kr_c[k] * d2)
        partial[blk] = total
    total = 0.0
    for blk in range(nblocks):
        total += partial[blk]
    return total


@njit(cache=True)
def advance(
    n_steps,
    time,
    dt,
    position,
    velocity,
    rotation_angle,
    spin,
    radius,
    mass,
    inertia,
    applied_force,
    applied_torque,
    constraint,
    gravity_x,
    gravity_y,
    damping,
    csr_offsets,
    csr_entries,
    bond_i,
    bond_j,
    bond_class,
    force,
    moment,
    state,
    mode,
    time_yield,
    time_separation,
    kn_c,
    ks_c,
    kr_c,
    eta_n_c,
    eta_s_c,
    eta_r_c,
    f_t_c,
    coh_c,
    tan_phi_c,
    alpha_c,
    rotation,
    viscous,
    track_energy,
    out,
    bond_energy_blocks,
    particle_energy_blocks,
    energy_totals,
    parallel,
    has_contacts,
    c_i,
    c_j,
    c_bond,
    c_fs,
    c_mr,
    c_params,
    c_out,
    c_offsets,
    c_entries,
    contact_energy_blocks,
    x_ref,
    rebuild_disp2,
    has_walls,
    wall_p0,
    wall_p1,
    wall_velocity,
    wall_active,
    wall_fs,
    w_params,
    wall_out,
    wall_energy,
    vis_prev,
    initial_step,
    wall_near,
):
    """Run up to ``n_steps`` leapfrog steps from ``time`` [s].

    Returns (new time, steps done, whether the Verlet list must be rebuilt now).

    On entry ``out`` (bonds), ``c_out`` (contacts) and ``wall_out`` (walls) hold the forces at
    ``time`` (the model primes them with a zero-length pass). Each step: the particle pass moves
    particles to ``t + dt`` with velocities at ``t + dt/2``; then the bond, contact and wall
    passes form the forces at ``t + dt`` from those velocities (the rate form integrates exactly
    the displacement increment of the step). With contacts, the run stops early after a step
    in which a particle has moved more than ``sqrt(rebuild_disp2)`` from ``x_ref`` (the Verlet
    list must be rebuilt).

    ``energy_totals`` accumulates (if ``track_energy``): 0 external work, 1 damping
    dissipation, 2 viscous dissipation, 3 slip (friction/yield) dissipation, 4 broken-bond
    energy, 7 contact dissipation, 8 wall work, 9 wall dissipation [J]; entries 5, 6, 10, 11
    receive the kinetic, bond, contact and wall stored energy at the time of the last step's
    particle pass (a run that stops early for a rebuild leaves them for the next call); entries
    12-23 hold the parts of 0-11 that belong after that time; entry 24 receives the leapfrog
    energy at the start of the run when ``initial_step`` (the model's first step).
    ``vis_prev`` (n_bonds, 3) keeps each bond's viscous force for the second half of its work
    (used with ``track_energy``).
    """
    done = 0
    track_visc = track_energy and viscous
    for step in range(n_steps):
        last = step == n_steps - 1
        first = initial_step and step == 0
        if track_energy and (last or first):
            energy_totals[6] = stored_energy(
                position, bond_i, bond_j, bond_class, force, moment, state, kn_c, ks_c, kr_c
            )
            if has_contacts:
                energy_totals[10] = contact_stored_energy(
                    position, radius, c_i, c_j, c_bond, state, c_fs, c_mr, c_params
                )
            if has_walls:
                energy_totals[11] = wall_stored_energy(
                    position, radius, wall_p0, wall_p1, wall_active, wall_fs, w_params
                )
        want_kinetic = track_energy
        t_new = time + (step + 1) * dt
        particle_pass(
            dt, position, velocity, rotation_angle, spin, mass, inertia, applied_force,
            applied_torque, constraint, gravity_x, gravity_y, damping, csr_offsets,
            csr_entries, out, c_offsets, c_entries, c_out, wall_out, has_walls, x_ref,
            has_contacts, rotation, want_kinetic, particle_energy_blocks, parallel,
        )  # fmt: skip
        bond_pass(
            t_new, dt, position, velocity, spin, radius, bond_i, bond_j, bond_class, force,
            moment, state, mode, time_yield, time_separation, kn_c, ks_c, kr_c, eta_n_c,
            eta_s_c, eta_r_c, f_t_c, coh_c, tan_phi_c, alpha_c, rotation, viscous, out,
            bond_energy_blocks, vis_prev, track_visc, parallel,
        )  # fmt: skip
        if has_contacts:
            contact_pass(
                dt, position, velocity, spin, radius, c_i, c_j, c_bond, state, c_fs, c_mr,
                c_params, rotation, c_out, contact_energy_blocks, parallel, track_energy,
            )  # fmt: skip
        if has_walls:
            wall_pass(
                dt, position, velocity, spin, radius, wall_p0, wall_p1, wall_velocity,
                wall_active, wall_fs, w_params, rotation, wall_out, wall_energy, parallel,
                wall_near,
            )  # fmt: skip
        done += 1
        if track_energy:
            # Entries 12 + q hold what belongs after the energy report at the time of this
            # step's particle pass (docs/design.md, motion and time step: leapfrog energy at t uses
            # v(t -+ dt/2)); they move into entry q at the next step.
            for q in range(12):
                energy_totals[q] += energy_totals[12 + q]
                energy_totals[12 + q] = 0.0
            e_kin = 0.0
            for k in range(particle_energy_blocks.shape[0]):
                if not first:  # before the first pass there is no interval to book
                    energy_totals[0] += particle_energy_blocks[k, 0]
                    energy_totals[1] += particle_energy_blocks[k, 1]
                e_kin += particle_energy_blocks[k, 2]
                energy_totals[12] += particle_energy_blocks[k, 4]
                energy_totals[13] += particle_energy_blocks[k, 5]
            for k in range(bond_energy_blocks.shape[0]):
                energy_totals[14] += bond_energy_blocks[k, 0]
                energy_totals[15] += bond_energy_blocks[k, 1]
                energy_totals[16] += bond_energy_blocks[k, 2]
            if has_contacts:
                for k in range(contact_energy_blocks.shape[0]):
                    energy_totals[19] += contact_energy_blocks[k, 0]
            energy_totals[5] = e_kin
            if first:
                # the leapfrog energy at the start, 1/2 m v(-dt/2).v(dt/2) + stored
                energy_totals[24] = e_kin + energy_totals[6]
                if has_contacts:
                    energy_totals[24] += energy_totals[10]
                if has_walls:
                    energy_totals[24] += energy_totals[11]
        if has_walls and track_energy:
            for k in range(wall_energy.shape[0]):
                energy_totals[20] += wall_energy[k, 0]
                energy_totals[21] += wall_energy[k, 1]
        if has_contacts:
            disp2 = 0.0
            for k in range(particle_energy_blocks.shape[0]):
                disp2 = max(disp2, particle_energy_blocks[k, 3])
            if disp2 > rebuild_disp2:
                return time + done * dt, done, True
    return time + done * dt, done, False
