"""Numba kernels of the particle-lattice step (private; arrays and named tuples of arrays).

One scalar law per interaction (`bond_law`, `contact_law`), one loop over interactions that
applies it and writes per-interaction forces (`bond_pass`, `contact_pass`, `wall_pass`), and one
loop over particles that gathers them through a CSR adjacency and integrates (`particle_pass`).
`advance` runs whole steps without returning to Python. Every kernel that `advance` calls lives
in this file: numba's cache only checks the file of the function it compiled, so a kernel in
another file could change without `advance` being recompiled. Kernels called only from Python
(broad phase, CSR build, history transfer, near-wall flags) are in `_kernels_setup`.

Arguments are bundled in named tuples of arrays (numba compiles them like tuples, with
``cache=True`` and ``parallel=True``): `Kinematics` (particles), `BondArrays` (bonds and their
gather), the bond class table (`solid.BondClassTable`), `solid.contacts.ContactState` and
`solid.contacts.ContactParams` (contacts and their law), `WallArrays`, `Scratch`, the energy
`Ledger`, the periodic cell `CellArrays` and the scalar `StepOptions`. A new bond law touches
`bond_law`, the class table and the docs, nothing else. Inside a kernel the arrays are taken
out of their bundle once, before the loops: taking an array out of a tuple updates its
reference count, which per item of a loop made the bond pass several times slower.

Symbols (docs/design.md, bonds and motion), for bond b = (i, j):
    d, n, s      length, unit normal i->j, tangent (-n_y, n_x)
    ai, aj       lever arms d r_i/(r_i+r_j), d r_j/(r_i+r_j)
    g            v_j - v_i - (ai w_i + aj w_j) s   (relative velocity at the contact)
    fn, fs, m    stored elastic normal force (tension > 0), shear force, moment on i
    out[b]       (Fx, Fy, torque on i, torque on j) of the total force on i; j receives -F
Race-freedom and determinism: an interaction loop writes only row b of its outputs; the
particle loop writes only particle p and sums its interactions in the fixed CSR order, so
results are bitwise independent of the thread count. Energy sums are formed per fixed-size
block and added in block order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

BLOCK = 1024  # items per block of the parallel loops (fixed: keeps reductions deterministic)
PARALLEL_MIN_BONDS = 8 * BLOCK  # below this the serial passes are faster (no thread wake-up)

INTACT = 0
YIELDED = 1
SEPARATED = 2
MODE_TENSILE = 1
MODE_SHEAR = 2

BOOKED = 0  # ledger row: energy up to the time of the last report
PENDING = 1  # ledger row: the part of this step's work that belongs after that time


class Kinematics(NamedTuple):
    """Particle arrays of the step (the fields of `solid.Particles` the kernels use).

    ``position, velocity (n, 2)`` [m, m/s], ``angle, spin (n,)`` [rad, rad/s], ``radius`` [m],
    ``mass`` [kg], ``inertia`` [kg m^2], ``external_force (n, 2)`` [N], ``external_torque (n,)``
    [N m], ``constraint (n,)`` uint8 bit mask of held DOFs.
    """

    position: np.ndarray
    velocity: np.ndarray
    angle: np.ndarray
    spin: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    external_force: np.ndarray
    external_torque: np.ndarray
    constraint: np.ndarray


class BondArrays(NamedTuple):
    """Bond state (the fields of `solid.Bonds`) and the particle -> bond CSR gather.

    ``csr_entries[csr_offsets[p]:csr_offsets[p + 1]]`` are ``b`` where p is i of bond b and
    ``-b - 1`` where p is j, in increasing bond order.
    """

    i: np.ndarray
    j: np.ndarray
    bond_class: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    state: np.ndarray
    mode: np.ndarray
    time_yield: np.ndarray
    time_separation: np.ndarray
    csr_offsets: np.ndarray
    csr_entries: np.ndarray


class WallArrays(NamedTuple):
    """Walls and the disk-wall contact state (``nw`` walls, ``n`` particles).

    ``start, end (nw, 2)`` current end points [m] (moved by ``velocity (nw, 2)`` [m/s] every
    step), ``active (nw,)`` bool; per disk-wall pair the shear force ``shear_force (n, nw)``
    [N] and rolling moment ``rolling_moment (n, nw)`` [N m; ``(0, nw)`` without rolling
    resistance] of the contact law (the disk is i,
    the wall j), and, with energy tracking, ``previous_force (n, nw, 3)``: the total shear
    force [N], the normal dashpot force [N] and the power of the wall force on the wall's
    motion ``F . v_wall`` [W] at the last pass (``(0, nw, 3)`` without energy tracking: the
    second half of their work is booked in the next step, see `contact_law`);
    ``out (n, 3)`` the summed wall force (Fx, Fy) [N] and torque [N m] on each
    disk; ``near (n,)`` uint8 flags of disks that may touch a wall; per particle block k
    ``energy_blocks[k] = (work of moving walls, dissipation)`` [J] and ``force_blocks[k, w]``
    the force [N] the disks of block k exert on wall w.
    """

    start: np.ndarray
    end: np.ndarray
    velocity: np.ndarray
    active: np.ndarray
    shear_force: np.ndarray
    rolling_moment: np.ndarray
    out: np.ndarray
    near: np.ndarray
    energy_blocks: np.ndarray
    force_blocks: np.ndarray
    previous_force: np.ndarray


class Scratch(NamedTuple):
    """Per-step outputs of the passes.

    ``bond_out (nb, 4)`` (module docstring); ``bond_blocks (nbb, 3)`` (viscous, slip, broken
    energy [J] per block); ``vis_prev (nb, 3)`` (last viscous force and moment of each bond,
    for the second half of its work; ``(0, 3)`` without energy tracking);
    ``particle_blocks (npb, 6)`` (per particle block: external work and damping before the
    report [J], kinetic energy [J], largest squared displacement since the Verlet build
    [m^2], external work and damping after the report [J]).
    """

    bond_out: np.ndarray
    bond_blocks: np.ndarray
    vis_prev: np.ndarray
    particle_blocks: np.ndarray


class Ledger(NamedTuple):
    """Energy ledger [J]: each field is a (2,) array, ``[BOOKED, PENDING]``.

    Accumulated: ``external_work`` (external forces, gravity, reactions of held DOFs),
    ``damping`` (local damping), ``viscous``, ``slip`` (return to the yield surface),
    ``broken`` (released by separating bonds), ``contact`` (contact dissipation: dashpots,
    friction, rolling friction and the spring energy lost on opening, see `contact_law`),
    ``wall_work`` (work of moving walls, trapezoid of the wall force), ``wall_dissipation``
    (as ``contact``, and the springs of a vanishing wall), ``removed`` (energy of removed
    particles).
    Snapshots at the last report time: ``kinetic``, ``bond_stored``, ``contact_stored``,
    ``wall_stored``, and ``initial`` (the leapfrog energy at the first step).
    """

    external_work: np.ndarray
    damping: np.ndarray
    viscous: np.ndarray
    slip: np.ndarray
    broken: np.ndarray
    contact: np.ndarray
    wall_work: np.ndarray
    wall_dissipation: np.ndarray
    removed: np.ndarray
    kinetic: np.ndarray
    bond_stored: np.ndarray
    contact_stored: np.ndarray
    wall_stored: np.ndarray
    initial: np.ndarray


class StepOptions(NamedTuple):
    """Scalar options of a pass.

    Step ``dt`` [s], gravity [m/s^2], local damping [-], squared displacement that triggers a
    Verlet rebuild [m^2], and the switches. ``has_bonds`` and ``has_external`` (any external
    force or torque not zero) let the passes skip arrays that hold nothing: each read of a
    per-particle or per-pair array costs memory traffic in every step.
    """

    dt: float
    gravity_x: float
    gravity_y: float
    damping: float
    rebuild_disp2: float
    rotation: bool
    viscous: bool
    track_energy: bool
    parallel: bool
    has_contacts: bool
    has_walls: bool
    initial_step: bool
    has_bonds: bool
    has_external: bool
    periodic: bool = False
    cell_rebuild_strain: float = 0.0


class CellArrays(NamedTuple):
    """The periodic cell of the step (docs/periodic.md); read only when ``opts.periodic``.

    ``cell (2, 2)`` the cell matrix ``h = [a1 a2]`` [m], advanced in place every step by the
    affine map of the velocity gradient (`cell_maps`); ``velocity_gradient (2, 2)`` ``L``
    [1/s]; ``bond_image (nb, 2)`` and ``contact_image (nc, 2)``: the integer images, stored
    as float64, of the bonds and of the Verlet pairs (the branch vector of pair (i, j) is
    ``x_j + h @ image - x_i``); ``reference_inverse (2, 2)`` [1/m] ``h^-1`` at the last
    Verlet-list build (the affine part of the motion since then is ``F = h h_ref^-1``).
    Without a cell every array is empty or zero (`no_cell`).
    """

    cell: np.ndarray
    velocity_gradient: np.ndarray
    bond_image: np.ndarray
    contact_image: np.ndarray
    reference_inverse: np.ndarray


def no_cell() -> CellArrays:
    """The `CellArrays` of a model without a periodic cell (nothing is read)."""
    return CellArrays(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((0, 2)), np.zeros((0, 2)),
                      np.zeros((2, 2)))  # fmt: skip


@njit(cache=True)
def cell_maps(dt, lg):
    """The affine maps of one step of the velocity gradient ``lg = L (2, 2)`` [1/s].

    Returns ``(c00, c01, c10, c11, m00, m01, m10, m11)``, the entries of two (2, 2) maps (as
    scalars: nothing is allocated in the passes): the step map
    ``C = (I - dt L / 2)^-1 (I + dt L / 2)`` (the Cayley / midpoint form: a rotation for an
    antisymmetric ``L``, so a rigid spin of the cell keeps its lengths), which takes the cell
    and the affine part of every position from ``t`` to ``t + dt`` (``h' = C h``,
    ``x' = C x + dt v``), and ``M = (I + dt L / 2)^-1 L`` [1/s], which gives the exact affine
    part of a branch vector's increment over the step from its new value:
    ``d' - d = dt (dv + M (d' - dt dv))`` for the fluctuation velocity difference ``dv``.
    """
    h = 0.5 * dt
    # A = I - h L, B = I + h L
    a00 = 1.0 - h * lg[0, 0]
    a01 = -h * lg[0, 1]
    a10 = -h * lg[1, 0]
    a11 = 1.0 - h * lg[1, 1]
    b00 = 1.0 + h * lg[0, 0]
    b01 = h * lg[0, 1]
    b10 = h * lg[1, 0]
    b11 = 1.0 + h * lg[1, 1]
    inv_a = 1.0 / (a00 * a11 - a01 * a10)
    inv_b = 1.0 / (b00 * b11 - b01 * b10)
    return (
        inv_a * (a11 * b00 - a01 * b10),
        inv_a * (a11 * b01 - a01 * b11),
        inv_a * (-a10 * b00 + a00 * b10),
        inv_a * (-a10 * b01 + a00 * b11),
        inv_b * (b11 * lg[0, 0] - b01 * lg[1, 0]),
        inv_b * (b11 * lg[0, 1] - b01 * lg[1, 1]),
        inv_b * (-b10 * lg[0, 0] + b00 * lg[1, 0]),
        inv_b * (-b10 * lg[0, 1] + b00 * lg[1, 1]),
    )


@njit(cache=True)
def advance_cell(dt, cell):
    """Move the cell matrix by one step of its velocity gradient: ``h <- C h`` (`cell_maps`)."""
    c00, c01, c10, c11, _, _, _, _ = cell_maps(dt, cell.velocity_gradient)
    h = cell.cell
    h00 = c00 * h[0, 0] + c01 * h[1, 0]
    h01 = c00 * h[0, 1] + c01 * h[1, 1]
    h10 = c10 * h[0, 0] + c11 * h[1, 0]
    h11 = c10 * h[0, 1] + c11 * h[1, 1]
    h[0, 0] = h00
    h[0, 1] = h01
    h[1, 0] = h10
    h[1, 1] = h11


def new_ledger() -> Ledger:
    """A zeroed `Ledger`."""
    return Ledger(*(np.zeros(2) for _ in Ledger._fields))


# --- bonds ----------------------------------------------------------------------------------


@njit(cache=True)
def bond_law(fn, fs, m, gn, gs, dw, d, inv_d, dt, table, k, state):
    """Rate-form elastic update and Mohr-Coulomb yield of one bond (docs/design.md, bonds).

    Parameters are the co-rotated stored forces ``fn, fs`` [N] and moment ``m`` [N m], the
    relative contact velocity ``gn, gs`` [m/s], the relative spin ``dw = w_j - w_i`` [rad/s],
    the bond length ``d`` [m] and its inverse, the step ``dt`` [s], the class table and the
    bond's class ``k``, and the bond state.

    Returns
    -------
    (fn, fs, m, state, mode, e_slip, e_break)
        Updated stored forces, the new state, the failure mode if the bond yielded now (else
        0), the energy removed by the return to the yield surface [J] and the energy released
        by separation [J], both in the leapfrog sense: the drop of stored energy less half the
        work the removed force would do over the step (exact for a linear spring).

    Speed: every class parameter is read here, unconditionally, before any branch, and the
    law is left to LLVM to inline (numba's own inlining with reads of the table inside the
    branches made the bond pass 4-5x slower: the arrays were taken out of the table, with
    their reference counts, for every bond).
    """
    kn = table.kn[k]
    ks = table.ks[k]
    kr = table.kr[k]
    alpha = table.alpha[k]
    tan_phi = table.tan_phi[k]
    f_t = table.tensile_force[k]
    coh = table.cohesion_force[k]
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
def _bond_block(blk, time, opts, kin, bonds, table, scratch, cell):
    """Bond pass over block ``blk`` (see `bond_pass`)."""
    dt = opts.dt
    periodic = opts.periodic
    image = cell.bond_image
    h = cell.cell
    _, _, _, _, m00, m01, m10, m11 = cell_maps(dt, cell.velocity_gradient)
    h00, h01, h10, h11 = h[0, 0], h[0, 1], h[1, 0], h[1, 1]
    rotation = opts.rotation
    viscous = opts.viscous
    track_visc = opts.track_energy and opts.viscous
    position = kin.position
    velocity = kin.velocity
    spin = kin.spin
    radius = kin.radius
    # arrays are taken out of the bundles once, before the loop (see `bond_law`)
    bond_i = bonds.i
    bond_j = bonds.j
    bond_class = bonds.bond_class
    state = bonds.state
    mode = bonds.mode
    time_yield = bonds.time_yield
    time_separation = bonds.time_separation
    force = bonds.force
    moment = bonds.moment
    eta_n = table.eta_n
    eta_s = table.eta_s
    eta_r = table.eta_r
    out = scratch.bond_out
    vis_prev = scratch.vis_prev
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
        if periodic:  # the image of j next to i (docs/periodic.md)
            dx += h00 * image[b, 0] + h01 * image[b, 1]
            dy += h10 * image[b, 0] + h11 * image[b, 1]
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
        if periodic:  # the affine part of the step's relative motion (`cell_maps`)
            ex = dx - dt * gx
            ey = dy - dt * gy
            gx += m00 * ex + m01 * ey
            gy += m10 * ex + m11 * ey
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
        fn0 = rfx * nx + rfy * ny
        fs0 = rfx * sx + rfy * sy
        fn, fs, m, st_new, md, e_slip, e_break = bond_law(
            fn0, fs0, moment[b], gn, gs, dw, d, inv_d, dt, table, k, st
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
            fvn = eta_n[k] * gn
            fvs = eta_s[k] * gs
            mv = d * d * eta_r[k] * dw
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
    scratch.bond_blocks[blk, 0] = e_visc
    scratch.bond_blocks[blk, 1] = e_slip_sum
    scratch.bond_blocks[blk, 2] = e_break_sum


@njit(cache=True, parallel=True)
def bond_pass(time, opts, kin, bonds, table, scratch, cell):
    """Update every bond by ``opts.dt`` and write its total force and torques to ``bond_out``.

    ``time`` [s] stamps state changes. ``scratch.bond_blocks[k]`` receives the viscous
    dissipation, slip dissipation and broken-bond energy [J] of block k in this step. With
    rotation off, spins are ignored and the stored force co-rotates with the bond itself
    (``dphi = g.s dt / d``). With ``opts.periodic`` the branch vectors and relative velocities
    include the images and the affine motion of the cell (`CellArrays`).
    """
    nblocks = (bonds.i.shape[0] + BLOCK - 1) // BLOCK
    if opts.parallel:
        for blk in prange(nblocks):
            _bond_block(blk, time, opts, kin, bonds, table, scratch, cell)
    else:
        for blk in range(nblocks):
            _bond_block(blk, time, opts, kin, bonds, table, scratch, cell)


# --- particles ------------------------------------------------------------------------------


@njit(cache=True)
def _particle_block(blk, opts, kin, bonds, contacts, walls, scratch, cell):
    """Particle pass over block ``blk`` (see `particle_pass`)."""
    dt = opts.dt
    periodic = opts.periodic
    c00, c01, c10, c11, _, _, _, _ = cell_maps(dt, cell.velocity_gradient)
    # affine map since the Verlet build, at t + dt: F = C h h_ref^-1
    hc = cell.cell
    r_inv = cell.reference_inverse
    g00 = c00 * hc[0, 0] + c01 * hc[1, 0]
    g01 = c00 * hc[0, 1] + c01 * hc[1, 1]
    g10 = c10 * hc[0, 0] + c11 * hc[1, 0]
    g11 = c10 * hc[0, 1] + c11 * hc[1, 1]
    f00 = g00 * r_inv[0, 0] + g01 * r_inv[1, 0]
    f01 = g00 * r_inv[0, 1] + g01 * r_inv[1, 1]
    f10 = g10 * r_inv[0, 0] + g11 * r_inv[1, 0]
    f11 = g10 * r_inv[0, 1] + g11 * r_inv[1, 1]
    damping = opts.damping
    gravity_x = opts.gravity_x
    gravity_y = opts.gravity_y
    has_walls = opts.has_walls
    track_disp = opts.has_contacts
    want_kinetic = opts.track_energy
    position = kin.position
    velocity = kin.velocity
    spin = kin.spin
    inertia = kin.inertia
    mass = kin.mass
    angle = kin.angle
    external_force = kin.external_force
    external_torque = kin.external_torque
    constraint = kin.constraint
    out = scratch.bond_out
    csr_offsets = bonds.csr_offsets
    csr_entries = bonds.csr_entries
    pair_offsets = contacts.pair_offsets
    j_offsets = contacts.j_offsets
    j_entries = contacts.j_entries
    c_out = contacts.out
    wall_out = walls.out
    x_ref = contacts.reference_position
    n = position.shape[0]
    w_now = 0.0
    w_next = 0.0
    d_now = 0.0
    d_next = 0.0
    e_kin = 0.0
    disp2 = 0.0
    has_bonds = opts.has_bonds
    has_external = opts.has_external
    for p in range(blk * BLOCK, min(n, (blk + 1) * BLOCK)):
        mp = mass[p]
        dt_m = dt / mp
        fx = 0.0
        fy = 0.0
        tq = 0.0
        if has_bonds:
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
        if track_disp:
            # contacts: p's rows as j (scattered, through the gather), then as i (contiguous)
            for k in range(j_offsets[p], j_offsets[p + 1]):
                c = j_entries[k]
                fx -= c_out[c, 0]
                fy -= c_out[c, 1]
                tq += c_out[c, 3]
            for c in range(pair_offsets[p], pair_offsets[p + 1]):
                fx += c_out[c, 0]
                fy += c_out[c, 1]
                tq += c_out[c, 2]
        if has_walls:
            fx += wall_out[p, 0]
            fy += wall_out[p, 1]
            tq += wall_out[p, 2]
        ext_x = mp * gravity_x
        ext_y = mp * gravity_y
        if has_external:
            ext_x += external_force[p, 0]
            ext_y += external_force[p, 1]
        fx += ext_x
        fy += ext_y
        cons = constraint[p]
        vx0 = velocity[p, 0]
        vy0 = velocity[p, 1]
        # Work of the non-conservative forces of this pass, F(t) . (v(t-dt/2) + v(t+dt/2)) dt/2:
        # the first half belongs before the energy report at t, the second half after it.
        if cons & 1:
            gx = ext_x - fx  # external force plus the reaction that balances the rest
            vx1 = vx0
        else:
            gx = ext_x
            if damping > 0.0 and vx0 != 0.0:
                fd = -damping * abs(fx) * (1.0 if vx0 > 0.0 else -1.0)
                fx += fd
                d_now -= 0.5 * fd * vx0 * dt
                d_next -= 0.5 * fd * (vx0 + fx * dt_m) * dt
            vx1 = vx0 + fx * dt_m
        if cons & 2:
            gy = ext_y - fy
            vy1 = vy0
        else:
            gy = ext_y
            if damping > 0.0 and vy0 != 0.0:
                fd = -damping * abs(fy) * (1.0 if vy0 > 0.0 else -1.0)
                fy += fd
                d_now -= 0.5 * fd * vy0 * dt
                d_next -= 0.5 * fd * (vy0 + fy * dt_m) * dt
            vy1 = vy0 + fy * dt_m
        w_now += 0.5 * (gx * vx0 + gy * vy0) * dt
        w_next += 0.5 * (gx * vx1 + gy * vy1) * dt
        velocity[p, 0] = vx1
        velocity[p, 1] = vy1
        if periodic:
            # velocities are the fluctuation about the affine field of the cell: x' = C x + dt v
            x0 = position[p, 0]
            y0 = position[p, 1]
            position[p, 0] = c00 * x0 + c01 * y0 + dt * vx1
            position[p, 1] = c10 * x0 + c11 * y0 + dt * vy1
            if track_disp:  # the displacement beyond the affine one since the Verlet build
                ux = position[p, 0] - f00 * x_ref[p, 0] - f01 * x_ref[p, 1]
                uy = position[p, 1] - f10 * x_ref[p, 0] - f11 * x_ref[p, 1]
                disp2 = max(disp2, ux * ux + uy * uy)
        else:
            position[p, 0] += dt * vx1
            position[p, 1] += dt * vy1
            if track_disp:
                ux = position[p, 0] - x_ref[p, 0]
                uy = position[p, 1] - x_ref[p, 1]
                disp2 = max(disp2, ux * ux + uy * uy)
        if want_kinetic:
            e_kin += 0.5 * mp * (vx0 * vx1 + vy0 * vy1)
        if opts.rotation:
            ext_t = external_torque[p] if has_external else 0.0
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
            angle[p] += dt * w1
            if want_kinetic:
                e_kin += 0.5 * inertia[p] * w0 * w1
    blocks = scratch.particle_blocks
    blocks[blk, 0] = w_now
    blocks[blk, 1] = d_now
    blocks[blk, 2] = e_kin
    blocks[blk, 3] = disp2
    blocks[blk, 4] = w_next
    blocks[blk, 5] = d_next


@njit(cache=True, parallel=True)
def particle_pass(opts, kin, bonds, contacts, walls, scratch, cell):
    """Gather the interaction forces of every particle and advance it by one leapfrog step.

    ``v(t + dt/2) = v(t - dt/2) + dt F(t) / m`` and ``x(t + dt) = x(t) + dt v(t + dt/2)``, the
    same for spin and rotation. ``F`` holds the bond, contact and wall forces, gravity ``m g``,
    the external force and the local non-viscous damping ``-damping |F| sign(v)`` per
    component. Held degrees of freedom keep their velocity. ``scratch.particle_blocks[k]``
    receives the block's energy terms (see `Scratch`) [J]. With ``opts.periodic`` the
    velocities are fluctuations about the affine field of the cell and the positions move by
    ``x' = C x + dt v`` (`cell_maps`); the cell itself is moved by `advance_cell` after this.
    """
    nblocks = (kin.position.shape[0] + BLOCK - 1) // BLOCK
    if opts.parallel:
        for blk in prange(nblocks):
            _particle_block(blk, opts, kin, bonds, contacts, walls, scratch, cell)
    else:
        for blk in range(nblocks):
            _particle_block(blk, opts, kin, bonds, contacts, walls, scratch, cell)


# --- non-bonded contacts and walls (docs/design.md, contacts and walls) ---------------------
# Contacts: a Verlet list of pairs ``(i, j)``, ``i < j``, whose gap is below the skin, sorted by
# ``(i, j)``; a pair that is also a bond carries the bond index and is skipped while that bond
# is not separated, so a separating bond hands its pair over at once. Contact law (sign
# convention as for bonds: the force is that of j on i, normal positive in tension): normal
# ``fn = -kn delta + eta_n g_n`` while the disks overlap (``delta > 0``) and zero otherwise, so
# the spring never pulls; the dashpot is not clipped, which keeps the restitution coefficient
# of the linear spring-dashpot analytic, ``e = exp(-zeta pi / sqrt(1 - zeta^2))``; incremental
# shear spring ``fs += ks g_s dt`` with viscosity ``eta_s g_s``, the total capped at
# ``mu kn delta`` (Coulomb); an optional rolling spring capped at ``mu_r R* kn delta``.
# Walls are segments; a disk touching a wall gets the same law with the disk as i and the wall
# as j, a partner of infinite mass and inertia moving at the wall's velocity without spin
# (lever arm ``a_i`` = distance to the contact point, ``R* = r_i``).


@njit(cache=True, inline="always")
def contact_law(delta, gn, gs, dw, fs, mr, r_eff, dt, law, track, fs_tot_old, fn_visc_old):
    """Contact forces for overlap ``delta > 0`` [m] (see the comment above).

    ``gn, gs`` [m/s] relative contact velocity, ``dw = w_j - w_i`` [rad/s], ``fs`` [N] and
    ``mr`` [N m] the stored shear force and rolling moment, ``r_eff = R*`` [m], ``law`` a
    `solid.contacts.ContactParams`; ``fs_tot_old`` and ``fn_visc_old`` [N] the total shear
    force and the normal dashpot force of the last pass (read only when ``track``).
    Returns (fn_total, fs_total, m_roll, fs_stored, fn_dashpot, dissipated [J]); the
    dissipation is only formed when ``track``.

    Dissipation of the step, in the leapfrog sense (docs/solid.md, energy): the forces of the
    last pass (``t``) and of this one (``t + dt``) each act for half of the interval on the
    velocity ``g(t + dt/2)`` of this pass, so the work the contact takes from the particles is
    the trapezoid ``(F(t) + F(t + dt))/2 . g dt``, and what its springs do not store is
    dissipated: ``(fn_d(t) + fn_d(t+dt))/2 gn dt`` (dashpot)
    ``+ (fs_tot(t) + fs_tot(t+dt))/2 gs dt - [fs^2/2ks]`` (shear: friction and dashpot)
    ``+ (mr(t) + mr(t+dt))/2 dw dt - [mr^2/2k_roll]`` (rolling), ``[.]`` the change over the
    step. An elastic spring below its cap books zero (to round-off): its increment is exactly
    ``k g dt``. The normal spring is conservative and books nothing.
    """
    kn = law.kn
    fn_el = -kn * delta
    fn_visc = law.eta_n * gn
    fn = fn_el + fn_visc
    fs_old = fs
    fs = fs + law.ks * gs * dt
    fmax = law.mu * kn * delta
    fs_tot = fs + law.eta_s * gs
    if abs(fs_tot) > fmax:
        fs_tot = fmax if fs_tot > 0.0 else -fmax
        fs = fs_tot
    e_diss = 0.0
    if track:
        e_diss = 0.5 * (fn_visc_old + fn_visc) * gn * dt
        e_diss += (
            0.5 * (fs_tot_old + fs_tot) * gs * dt - 0.5 * (fs * fs - fs_old * fs_old) * law.inv_ks
        )
    if law.k_roll > 0.0:
        mr_old = mr
        mr = mr + law.k_roll * dw * dt
        cap = law.mu_roll * r_eff * kn * delta
        if abs(mr) > cap:
            mr = cap if mr > 0.0 else -cap
        if track:
            e_diss += (
                0.5 * (mr_old + mr) * dw * dt - 0.5 * (mr * mr - mr_old * mr_old) * law.inv_k_roll
            )
    return fn, fs_tot, mr, fs, fn_visc, e_diss


@njit(cache=True)
def _pair_velocity(position, velocity, spin, radius, i, j, rotation):
    """Relative contact velocity ``(gn, gs, dw)`` of pair ``(i, j)`` at the current positions."""
    dx = position[j, 0] - position[i, 0]
    dy = position[j, 1] - position[i, 1]
    d = np.sqrt(dx * dx + dy * dy)
    nx = dx / d
    ny = dy / d
    sx = -ny
    sy = nx
    gx = velocity[j, 0] - velocity[i, 0]
    gy = velocity[j, 1] - velocity[i, 1]
    dw = 0.0
    if rotation:
        ai = d * radius[i] / (radius[i] + radius[j])
        lever = ai * spin[i] + (d - ai) * spin[j]
        gx -= lever * sx
        gy -= lever * sy
        dw = spin[j] - spin[i]
    return gx * nx + gy * ny, gx * sx + gy * sy, dw


# FMA contraction and reciprocal division in the contact law: 10-20 % of the contact pass in
# same-process comparisons; the same compiled code runs on every thread, so results stay
# bitwise independent of the thread count.
@njit(cache=True, fastmath={"contract", "arcp"})
def _contact_block(blk, opts, kin, contacts, bond_state, law, cell):
    dt = opts.dt
    periodic = opts.periodic
    image = cell.contact_image
    hc = cell.cell
    _, _, _, _, m00, m01, m10, m11 = cell_maps(dt, cell.velocity_gradient)
    h00, h01, h10, h11 = hc[0, 0], hc[0, 1], hc[1, 0], hc[1, 1]
    track = opts.track_energy
    position = kin.position
    velocity = kin.velocity
    spin = kin.spin
    radius = kin.radius
    c_fs = contacts.shear_force
    c_mr = contacts.rolling_moment
    rolling = law.k_roll > 0.0  # without rolling resistance c_mr is empty
    c_prev = contacts.previous_force
    c_out = contacts.out
    c_i = contacts.i
    c_j = contacts.j
    c_bond = contacts.bond
    inv_ks = law.inv_ks
    inv_k_roll = law.inv_k_roll
    nc = c_i.shape[0]
    e_diss = 0.0
    has_bonds = opts.has_bonds
    for c in range(blk * BLOCK, min(nc, (blk + 1) * BLOCK)):
        i = c_i[c]
        j = c_j[c]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        if periodic:  # the image of j next to i (docs/periodic.md)
            dx += h00 * image[c, 0] + h01 * image[c, 1]
            dy += h10 * image[c, 0] + h11 * image[c, 1]
        d2 = dx * dx + dy * dy
        rsum = radius[i] + radius[j]
        held = False
        if has_bonds:  # without bonds the bond column is not read at all
            b = c_bond[c]
            held = b >= 0 and bond_state[b] != SEPARATED
        if held or d2 >= rsum * rsum:
            mr0 = c_mr[c] if rolling else 0.0
            if track and (c_prev[c, 0] != 0.0 or c_prev[c, 1] != 0.0 or mr0 != 0.0):
                # the forces of the last pass still act for half of this interval (see
                # `contact_law`): the second half of their work is dissipated here
                gn, gs, dw = _pair_velocity(position, velocity, spin, radius, i, j, opts.rotation)
                e_diss += 0.5 * (c_prev[c, 1] * gn + c_prev[c, 0] * gs + mr0 * dw) * dt
            if track:
                # stored shear and rolling energy lost on opening
                e_diss += 0.5 * (c_fs[c] * c_fs[c] * inv_ks + mr0 * mr0 * inv_k_roll)
                c_prev[c, 0] = 0.0
                c_prev[c, 1] = 0.0
            c_fs[c] = 0.0
            if rolling:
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
        if periodic:  # the affine part of the step's relative motion (`cell_maps`)
            ex = dx - dt * gx
            ey = dy - dt * gy
            gx += m00 * ex + m01 * ey
            gy += m10 * ex + m11 * ey
        dw = 0.0
        if opts.rotation:
            lever = ai * spin[i] + aj * spin[j]
            gx -= lever * sx
            gy -= lever * sy
            dw = spin[j] - spin[i]
        gn = gx * nx + gy * ny
        gs = gx * sx + gy * sy
        r_eff = radius[i] * radius[j] * inv_rsum
        fs_tot_old = 0.0
        fn_visc_old = 0.0
        if track:
            fs_tot_old = c_prev[c, 0]
            fn_visc_old = c_prev[c, 1]
        fn, fs_tot, mr, fs, fn_visc, e = contact_law(
            rsum - d, gn, gs, dw, c_fs[c], c_mr[c] if rolling else 0.0, r_eff, dt, law, track,
            fs_tot_old, fn_visc_old,
        )  # fmt: skip
        if track:
            e_diss += e
            c_prev[c, 0] = fs_tot
            c_prev[c, 1] = fn_visc
        c_fs[c] = fs
        if rolling:
            c_mr[c] = mr
        c_out[c, 0] = fn * nx + fs_tot * sx
        c_out[c, 1] = fn * ny + fs_tot * sy
        c_out[c, 2] = ai * fs_tot + mr
        c_out[c, 3] = aj * fs_tot - mr
    contacts.energy_blocks[blk, 0] = e_diss


@njit(cache=True, parallel=True)
def contact_pass(opts, kin, contacts, bonds, law, cell):
    """Contact forces of every Verlet pair into ``contacts.out`` rows (Fx, Fy, tq_i, tq_j).

    ``contacts.energy_blocks[k, 0]`` receives the energy dissipated in block k this step [J]
    (formed only when ``opts.track_energy``). With ``opts.periodic`` the pairs' images and
    the cell's affine motion enter as in `bond_pass`.
    """
    nblocks = (contacts.i.shape[0] + BLOCK - 1) // BLOCK
    if opts.parallel:
        for blk in prange(nblocks):
            _contact_block(blk, opts, kin, contacts, bonds.state, law, cell)
    else:
        for blk in range(nblocks):
            _contact_block(blk, opts, kin, contacts, bonds.state, law, cell)


@njit(cache=True)
def _wall_block(blk, opts, kin, walls, law):
    dt = opts.dt
    position = kin.position
    velocity = kin.velocity
    spin = kin.spin
    radius = kin.radius
    wall_p0 = walls.start
    wall_p1 = walls.end
    wall_velocity = walls.velocity
    wall_fs = walls.shear_force
    wall_mr = walls.rolling_moment
    rolling = law.k_roll > 0.0  # without rolling resistance wall_mr is empty
    wall_prev = walls.previous_force
    track = opts.track_energy
    wall_out = walls.out
    force_blocks = walls.force_blocks
    near = walls.near
    active = walls.active
    inv_ks = law.inv_ks
    inv_k_roll = law.inv_k_roll
    n = position.shape[0]
    nw = wall_p0.shape[0]
    for w in range(nw):
        force_blocks[blk, w, 0] = 0.0
        force_blocks[blk, w, 1] = 0.0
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
            if not active[w]:
                wall_fs[p, w] = 0.0
                if rolling:
                    wall_mr[p, w] = 0.0
                if track:
                    wall_prev[p, w, 0] = 0.0
                    wall_prev[p, w, 1] = 0.0
                    wall_prev[p, w, 2] = 0.0
                continue
            # bounding-box test first: most disks are far from most walls (a disk that
            # touched the wall at the last pass is looked at: its force's work is not done)
            if (
                wall_fs[p, w] == 0.0
                and (not rolling or wall_mr[p, w] == 0.0)
                and (
                    not track
                    or (
                        wall_prev[p, w, 0] == 0.0
                        and wall_prev[p, w, 1] == 0.0
                        and wall_prev[p, w, 2] == 0.0
                    )
                )
                and (
                    px + rp < min(wall_p0[w, 0], wall_p1[w, 0])
                    or px - rp > max(wall_p0[w, 0], wall_p1[w, 0])
                    or py + rp < min(wall_p0[w, 1], wall_p1[w, 1])
                    or py - rp > max(wall_p0[w, 1], wall_p1[w, 1])
                )
            ):
                continue
            ex = wall_p1[w, 0] - wall_p0[w, 0]
            ey = wall_p1[w, 1] - wall_p0[w, 1]
            rx = position[p, 0] - wall_p0[w, 0]
            ry = position[p, 1] - wall_p0[w, 1]
            el2 = ex * ex + ey * ey
            u = (rx * ex + ry * ey) / el2 if el2 > 0.0 else 0.0
            u = min(max(u, 0.0), 1.0)
            qx = rx - u * ex  # from the closest wall point to the centre
            qy = ry - u * ey
            dist2 = qx * qx + qy * qy
            r = radius[p]
            if dist2 >= r * r or dist2 == 0.0:
                if track:
                    if dist2 > 0.0:
                        # second half of the work of the last pass's forces (see
                        # `contact_law`), and of their push on the moving wall
                        dist = np.sqrt(dist2)
                        nx = -qx / dist
                        ny = -qy / dist
                        gx = wall_velocity[w, 0] - velocity[p, 0]
                        gy = wall_velocity[w, 1] - velocity[p, 1]
                        dw = 0.0
                        if opts.rotation:
                            gx += dist * spin[p] * ny
                            gy -= dist * spin[p] * nx
                            dw = -spin[p]
                        gn = gx * nx + gy * ny
                        gs = -gx * ny + gy * nx
                        e_diss += (
                            0.5
                            * (
                                wall_prev[p, w, 1] * gn
                                + wall_prev[p, w, 0] * gs
                                + (wall_mr[p, w] * dw if rolling else 0.0)
                            )
                            * dt
                        )
                    e_work += 0.5 * wall_prev[p, w, 2] * dt
                    # stored shear and rolling energy lost on opening
                    e_diss += 0.5 * (
                        wall_fs[p, w] * wall_fs[p, w] * inv_ks
                        + (wall_mr[p, w] * wall_mr[p, w] * inv_k_roll if rolling else 0.0)
                    )
                    wall_prev[p, w, 0] = 0.0
                    wall_prev[p, w, 1] = 0.0
                    wall_prev[p, w, 2] = 0.0
                wall_fs[p, w] = 0.0
                if rolling:
                    wall_mr[p, w] = 0.0
                continue
            dist = np.sqrt(dist2)
            # the disk is i, the wall j: n from the centre to the contact point, s = (-n_y, n_x)
            nx = -qx / dist
            ny = -qy / dist
            sx = -ny
            sy = nx
            gx = wall_velocity[w, 0] - velocity[p, 0]
            gy = wall_velocity[w, 1] - velocity[p, 1]
            dw = 0.0
            if opts.rotation:
                gx -= dist * spin[p] * sx
                gy -= dist * spin[p] * sy
                dw = -spin[p]
            gn = gx * nx + gy * ny
            gs = gx * sx + gy * sy
            fs_tot_old = 0.0
            fn_visc_old = 0.0
            if track:
                fs_tot_old = wall_prev[p, w, 0]
                fn_visc_old = wall_prev[p, w, 1]
            fn, fs_tot, mr, fs, fn_visc, e = contact_law(
                r - dist, gn, gs, dw, wall_fs[p, w], wall_mr[p, w] if rolling else 0.0, r, dt,
                law, track,
                fs_tot_old, fn_visc_old,
            )  # fmt: skip
            wall_fs[p, w] = fs
            if rolling:
                wall_mr[p, w] = mr
            wfx = fn * nx + fs_tot * sx
            wfy = fn * ny + fs_tot * sy
            if track:
                e_diss += e
                # work of the moving wall: like every force, the wall force of the last pass
                # and this one act for half of the interval each (trapezoid)
                power = wfx * wall_velocity[w, 0] + wfy * wall_velocity[w, 1]
                e_work += 0.5 * (wall_prev[p, w, 2] + power) * dt
                wall_prev[p, w, 0] = fs_tot
                wall_prev[p, w, 1] = fn_visc
                wall_prev[p, w, 2] = power
            force_blocks[blk, w, 0] -= wfx
            force_blocks[blk, w, 1] -= wfy
            fx += wfx
            fy += wfy
            tq += dist * fs_tot + mr
        wall_out[p, 0] = fx
        wall_out[p, 1] = fy
        wall_out[p, 2] = tq
    walls.energy_blocks[blk, 0] = e_work
    walls.energy_blocks[blk, 1] = e_diss


@njit(cache=True, parallel=True)
def wall_pass(opts, kin, walls, law):
    """Move the walls by ``opts.dt``, then disk-wall forces into ``walls.out``.

    ``walls.out[p] = (Fx, Fy, torque)`` on disk p, ``walls.force_blocks[k, w]`` the force the
    disks of particle block k exert on wall w [N], ``walls.energy_blocks[k]`` the work done by
    moving walls and the dissipation [J] of block k. Blocks of particles are independent (each
    writes its own rows), so the result does not depend on the thread count.
    """
    for w in range(walls.start.shape[0]):
        walls.start[w, 0] += opts.dt * walls.velocity[w, 0]
        walls.start[w, 1] += opts.dt * walls.velocity[w, 1]
        walls.end[w, 0] += opts.dt * walls.velocity[w, 0]
        walls.end[w, 1] += opts.dt * walls.velocity[w, 1]
    nblocks = (kin.position.shape[0] + BLOCK - 1) // BLOCK
    if opts.parallel:
        for blk in prange(nblocks):
            _wall_block(blk, opts, kin, walls, law)
    else:
        for blk in range(nblocks):
            _wall_block(blk, opts, kin, walls, law)


@njit(cache=True)
def vanishing_wall_books(opts, kin, walls, law, w):
    """Corrections [J] to the last step's books when wall ``w`` vanishes after it.

    The last pass formed the forces at ``t`` with the wall; when it vanishes at ``t`` they are
    formed again without it, so they never act. The books of the last interval had their first
    half of work (`contact_law`) and the springs' energy at ``t``; without them, each disk
    touching the wall releases ``E(t) - (F(t) . g) dt / 2`` (``E`` its normal, shear and rolling
    spring energy, ``F`` the normal, shear and rolling forces of the last pass, ``g`` the
    relative velocity of the interval: exact for a linear spring), and the wall's work loses
    ``(F . v_wall) dt / 2``. Returns (dissipation, wall work) to add to the pending books.
    Needs the energy history (``walls.previous_force``).
    """
    dt = opts.dt
    position = kin.position
    velocity = kin.velocity
    spin = kin.spin
    radius = kin.radius
    wall_fs = walls.shear_force
    wall_mr = walls.rolling_moment
    wall_prev = walls.previous_force
    ex = walls.end[w, 0] - walls.start[w, 0]
    ey = walls.end[w, 1] - walls.start[w, 1]
    el2 = ex * ex + ey * ey
    e_diss = 0.0
    e_work = 0.0
    for p in range(position.shape[0]):
        rx = position[p, 0] - walls.start[w, 0]
        ry = position[p, 1] - walls.start[w, 1]
        u = (rx * ex + ry * ey) / el2 if el2 > 0.0 else 0.0
        u = min(max(u, 0.0), 1.0)
        qx = rx - u * ex
        qy = ry - u * ey
        dist2 = qx * qx + qy * qy
        r = radius[p]
        if dist2 >= r * r or dist2 == 0.0:
            continue
        dist = np.sqrt(dist2)
        nx = -qx / dist
        ny = -qy / dist
        gx = walls.velocity[w, 0] - velocity[p, 0]
        gy = walls.velocity[w, 1] - velocity[p, 1]
        dw = 0.0
        if opts.rotation:
            gx += dist * spin[p] * ny
            gy -= dist * spin[p] * nx
            dw = -spin[p]
        gn = gx * nx + gy * ny
        gs = -gx * ny + gy * nx
        delta = r - dist
        fs = wall_fs[p, w]
        mr = wall_mr[p, w] if law.k_roll > 0.0 else 0.0
        fn = -law.kn * delta + wall_prev[p, w, 1]
        stored = 0.5 * (law.kn * delta * delta + fs * fs * law.inv_ks + mr * mr * law.inv_k_roll)
        e_diss += stored - 0.5 * (fn * gn + wall_prev[p, w, 0] * gs + mr * dw) * dt
        e_work -= 0.5 * wall_prev[p, w, 2] * dt
    return e_diss, e_work


# --- stored energies ------------------------------------------------------------------------


@njit(cache=True)
def contact_stored_energy(kin, contacts, bond_state, law):
    """Elastic energy in the touching contacts [J].

    ``kn delta^2 / 2 + fs^2 / (2 ks) + mr^2 / (2 k_roll)``.
    """
    position = kin.position
    radius = kin.radius
    c_fs = contacts.shear_force
    c_mr = contacts.rolling_moment
    c_i, c_j, c_bond = contacts.i, contacts.j, contacts.bond
    total = 0.0
    for c in range(c_i.shape[0]):
        b = c_bond[c]
        if b >= 0 and bond_state[b] != SEPARATED:
            continue
        i = c_i[c]
        j = c_j[c]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        delta = radius[i] + radius[j] - np.sqrt(dx * dx + dy * dy)
        if delta > 0.0:
            total += 0.5 * law.kn * delta * delta
            if law.ks > 0.0:
                total += 0.5 * c_fs[c] * c_fs[c] / law.ks
            if law.k_roll > 0.0:
                total += 0.5 * c_mr[c] * c_mr[c] / law.k_roll
    return total


@njit(cache=True)
def wall_stored_energy(kin, walls, law):
    """Elastic energy in the disk-wall contacts [J] (the contact law's springs)."""
    position = kin.position
    radius = kin.radius
    wall_p0 = walls.start
    wall_p1 = walls.end
    active, wall_fs, wall_mr = walls.active, walls.shear_force, walls.rolling_moment
    total = 0.0
    for p in range(position.shape[0]):
        for w in range(wall_p0.shape[0]):
            if not active[w]:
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
                total += 0.5 * law.kn * delta * delta
                if law.ks > 0.0:
                    total += 0.5 * wall_fs[p, w] ** 2 / law.ks
                if law.k_roll > 0.0:
                    total += 0.5 * wall_mr[p, w] ** 2 / law.k_roll
    return total


@njit(cache=True, parallel=True)
def stored_energy(position, bonds, table):
    """Elastic energy stored in the non-separated bonds [J] (current lengths for ``d^2 Kr``).

    Summed per fixed block and then in block order (thread-count independent).
    """
    bond_i, bond_j, state, force, moment = bonds.i, bonds.j, bonds.state, bonds.force, bonds.moment
    bond_class, kn, ks, kr = bonds.bond_class, table.kn, table.ks, table.kr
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
            total += 0.5 * fn * fn / kn[k]
            if ks[k] > 0.0:
                total += 0.5 * fs * fs / ks[k]
            if kr[k] > 0.0:
                total += 0.5 * moment[b] * moment[b] / (kr[k] * d2)
        partial[blk] = total
    total = 0.0
    for blk in range(nblocks):
        total += partial[blk]
    return total


# --- the step -------------------------------------------------------------------------------


@njit(cache=True)
def affine_strain(cell):
    """Frobenius norm of ``h h_ref^-1 - I`` (the affine strain since the Verlet build) [-]."""
    h = cell.cell
    r = cell.reference_inverse
    f00 = h[0, 0] * r[0, 0] + h[0, 1] * r[1, 0] - 1.0
    f01 = h[0, 0] * r[0, 1] + h[0, 1] * r[1, 1]
    f10 = h[1, 0] * r[0, 0] + h[1, 1] * r[1, 0]
    f11 = h[1, 0] * r[0, 1] + h[1, 1] * r[1, 1] - 1.0
    return np.sqrt(f00 * f00 + f01 * f01 + f10 * f10 + f11 * f11)


@njit(cache=True)
def _settle(field):
    """Move the pending part of a ledger field into its booked part."""
    field[BOOKED] += field[PENDING]
    field[PENDING] = 0.0


@njit(cache=True)
def advance(
    n_steps, time, opts, kin, bonds, table, contacts, law, walls, wall_law, scratch, ledger, cell
):
    """Run up to ``n_steps`` leapfrog steps from ``time`` [s].

    Returns (new time, steps done, whether the Verlet list must be rebuilt now).

    On entry ``scratch.bond_out``, ``contacts.out`` and ``walls.out`` hold the forces at
    ``time`` (the model primes them with a zero-length pass). Each step: the particle pass moves
    particles to ``t + dt`` with velocities at ``t + dt/2``; then the bond, contact and wall
    passes form the forces at ``t + dt`` from those velocities (the rate form integrates exactly
    the displacement increment of the step). With contacts, the run stops early after a step
    in which a particle has moved more than ``sqrt(opts.rebuild_disp2)`` from
    ``contacts.reference_position`` (the Verlet list must be rebuilt).

    With ``opts.track_energy`` the `Ledger` accumulates the work and dissipation of every step
    and receives the kinetic and stored energies at the time of the last step's particle pass
    (a run that stops early for a rebuild leaves them for the next call); the part of a step's
    work that belongs after that time waits in the ``PENDING`` row until the next step.
    ``ledger.initial`` receives the leapfrog energy at the start of the run when
    ``opts.initial_step`` (the model's first step).

    With ``opts.periodic`` the cell moves after the particle pass (`advance_cell`), and with
    contacts the run also stops when the affine strain since the Verlet build,
    ``|h h_ref^-1 - I|`` (Frobenius), exceeds ``opts.cell_rebuild_strain``.
    """
    done = 0
    track_energy = opts.track_energy
    has_contacts = opts.has_contacts
    has_walls = opts.has_walls
    pb = scratch.particle_blocks
    bb = scratch.bond_blocks
    cb = contacts.energy_blocks
    wb = walls.energy_blocks
    for step in range(n_steps):
        last = step == n_steps - 1
        first = opts.initial_step and step == 0
        if track_energy and (last or first):
            ledger.bond_stored[BOOKED] = stored_energy(kin.position, bonds, table)
            if has_contacts:
                ledger.contact_stored[BOOKED] = contact_stored_energy(
                    kin, contacts, bonds.state, law
                )
            if has_walls:
                ledger.wall_stored[BOOKED] = wall_stored_energy(kin, walls, wall_law)
        t_new = time + (step + 1) * opts.dt
        particle_pass(opts, kin, bonds, contacts, walls, scratch, cell)
        if opts.periodic:
            advance_cell(opts.dt, cell)
        bond_pass(t_new, opts, kin, bonds, table, scratch, cell)
        if has_contacts:
            contact_pass(opts, kin, contacts, bonds, law, cell)
        if has_walls:
            wall_pass(opts, kin, walls, wall_law)
        done += 1
        if track_energy:
            # The pending parts belong after the energy report at the time of the previous
            # step's particle pass (docs/design.md, motion and time step: the leapfrog energy
            # at t uses v(t -+ dt/2)); they are booked now.
            _settle(ledger.external_work)
            _settle(ledger.damping)
            _settle(ledger.viscous)
            _settle(ledger.slip)
            _settle(ledger.broken)
            _settle(ledger.contact)
            _settle(ledger.wall_work)
            _settle(ledger.wall_dissipation)
            e_kin = 0.0
            for k in range(pb.shape[0]):
                if not first:  # before the first pass there is no interval to book
                    ledger.external_work[BOOKED] += pb[k, 0]
                    ledger.damping[BOOKED] += pb[k, 1]
                e_kin += pb[k, 2]
                ledger.external_work[PENDING] += pb[k, 4]
                ledger.damping[PENDING] += pb[k, 5]
            for k in range(bb.shape[0]):
                ledger.viscous[PENDING] += bb[k, 0]
                ledger.slip[PENDING] += bb[k, 1]
                ledger.broken[PENDING] += bb[k, 2]
            if has_contacts:
                for k in range(cb.shape[0]):
                    ledger.contact[PENDING] += cb[k, 0]
            ledger.kinetic[BOOKED] = e_kin
            if first:
                # the leapfrog energy at the start, 1/2 m v(-dt/2).v(dt/2) + stored
                ledger.initial[BOOKED] = e_kin + ledger.bond_stored[BOOKED]
                if has_contacts:
                    ledger.initial[BOOKED] += ledger.contact_stored[BOOKED]
                if has_walls:
                    ledger.initial[BOOKED] += ledger.wall_stored[BOOKED]
            if has_walls:
                for k in range(wb.shape[0]):
                    ledger.wall_work[PENDING] += wb[k, 0]
                    ledger.wall_dissipation[PENDING] += wb[k, 1]
        if has_contacts:
            disp2 = 0.0
            for k in range(pb.shape[0]):
                disp2 = max(disp2, pb[k, 3])
            if disp2 > opts.rebuild_disp2:
                return time + done * opts.dt, done, True
            if opts.periodic and affine_strain(cell) > opts.cell_rebuild_strain:
                return time + done * opts.dt, done, True
    return time + done * opts.dt, done, False
