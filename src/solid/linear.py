"""Linearised lattice: per-bond stiffness blocks, sparse assembly, and the Gershgorin bound.

Degrees of freedom of particle p are ``(u_x, u_y, theta)`` at ``3p, 3p+1, 3p+2`` (with rotation
off: ``(u_x, u_y)`` at ``2p, 2p+1``). The linearised energy of bond (i, j) about the current
configuration (docs/design.md, bonds; no geometric stiffness of a pre-stress) is

    1/2 Kn (delta . n)^2 + 1/2 Ks (delta . s)^2 + 1/2 Kr d^2 (theta_j - theta_i)^2,
    delta = u_j - u_i - (a_i theta_i + a_j theta_j) s,

and the damping matrix has the same form with ``eta_n, eta_s, eta_r``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .state import HOLD_ROTATION, HOLD_X, HOLD_Y, SEPARATED, BondClassTable, Bonds, Particles


def _bond_vectors(position, radius, bi, bj, rotation, branch=None):
    """Coefficient rows c_n, c_s, c_r of shape (nb, 6) (or (nb, 4) without rotation).

    ``branch (nb, 2)`` [m], if given, replaces ``x_j - x_i`` (a periodic cell's bonds).
    """
    dx = position[bj] - position[bi] if branch is None else branch
    d = np.linalg.norm(dx, axis=1)
    n = dx / d[:, None]
    s = np.column_stack([-n[:, 1], n[:, 0]])
    ai = d * radius[bi] / (radius[bi] + radius[bj])
    aj = d - ai
    nb = bi.size
    z = np.zeros(nb)
    if rotation:
        cn = np.column_stack([-n[:, 0], -n[:, 1], z, n[:, 0], n[:, 1], z])
        cs = np.column_stack([-s[:, 0], -s[:, 1], -ai, s[:, 0], s[:, 1], -aj])
        cr = np.column_stack([z, z, -np.ones(nb), z, z, np.ones(nb)])
    else:
        cn = np.column_stack([-n[:, 0], -n[:, 1], n[:, 0], n[:, 1]])
        cs = np.column_stack([-s[:, 0], -s[:, 1], s[:, 0], s[:, 1]])
        cr = np.zeros_like(cn)
    return d, cn, cs, cr


def bond_blocks(
    particles: Particles, bonds: Bonds, k_n, k_s, k_r, rotation=True, index=None, branch=None
):
    """Per-bond element matrices ``(nb, ndof_b, ndof_b)`` and their global DOF numbers.

    ``k_n, k_s, k_r`` are per-class coefficient arrays (stiffness [N/m] or viscosity
    [N s/m]); separated bonds are skipped. ``index`` restricts to a slice of bonds.
    ``branch (n_bonds, 2)`` [m], if given, holds every bond's branch vector ``d`` (the
    bonds of a periodic cell, ``x_j + h @ image - x_i``) in place of ``x_j - x_i``.
    """
    sel = np.flatnonzero(bonds.state != SEPARATED)
    if index is not None:
        sel = sel[index]
    bi = bonds.i[sel].astype(np.int64)
    bj = bonds.j[sel].astype(np.int64)
    cls = bonds.bond_class[sel]
    d, cn, cs, cr = _bond_vectors(
        particles.position, particles.radius, bi, bj, rotation,
        None if branch is None else branch[sel],
    )  # fmt: skip
    kn = np.asarray(k_n)[cls]
    ks = np.asarray(k_s)[cls]
    kr = np.asarray(k_r)[cls] * d * d
    blocks = (
        kn[:, None, None] * cn[:, :, None] * cn[:, None, :]
        + ks[:, None, None] * cs[:, :, None] * cs[:, None, :]
        + kr[:, None, None] * cr[:, :, None] * cr[:, None, :]
    )
    per = 3 if rotation else 2
    local = np.arange(per)
    dofs = np.concatenate([per * bi[:, None] + local, per * bj[:, None] + local], axis=1)
    return blocks, dofs


def bond_frames(position, radius, bond_i, bond_j):
    """Per-bond ``(d, n, s, a_i, a_j)`` of the given positions.

    Length [m], unit normal i->j and tangent ``(nb, 2)``, lever arms [m]
    ``a_i = d r_i / (r_i + r_j)``, ``a_j = d - a_i``.
    """
    dx = position[bond_j] - position[bond_i]
    d = np.linalg.norm(dx, axis=1)
    n = dx / d[:, None]
    s = np.column_stack([-n[:, 1], n[:, 0]])
    ai = d * radius[bond_i] / (radius[bond_i] + radius[bond_j])
    return d, n, s, ai, d - ai


def linear_bond_forces(particles: Particles, bonds: Bonds, table: BondClassTable, u, position=None):
    """Bond forces of the linearised bond law for displacements ``u`` (module docstring).

    ``F = Kn (delta.n) n + Ks (delta.s) s`` [N], the force of j on i (tension positive), and
    ``M = d^2 Kr (theta_j - theta_i)`` [N m] on i, with
    ``delta = u_j - u_i - (a_i theta_i + a_j theta_j) s`` about ``position`` (default the
    current positions) [m]. ``u`` is ``(n, 3)`` (displacements [m], rotations [rad]) or
    ``(n, 2)`` (no rotations). Separated bonds carry nothing.

    Returns
    -------
    (ndarray (nb, 2), ndarray (nb,))
        Forces [N] and moments [N m].
    """
    x = particles.position if position is None else position
    u = np.asarray(u, dtype=float)
    if u.shape[1] == 2:
        u = np.column_stack([u, np.zeros(u.shape[0])])
    bi, bj, cls = bonds.i, bonds.j, bonds.bond_class
    d, n, s, ai, aj = bond_frames(x, particles.radius, bi, bj)
    lever = ai * u[bi, 2] + aj * u[bj, 2]
    delta = u[bj, :2] - u[bi, :2] - lever[:, None] * s
    dn = np.einsum("ij,ij->i", delta, n)
    ds = np.einsum("ij,ij->i", delta, s)
    force = (table.kn[cls] * dn)[:, None] * n + (table.ks[cls] * ds)[:, None] * s
    moment = d * d * table.kr[cls] * (u[bj, 2] - u[bi, 2])
    sep = bonds.state == SEPARATED
    force[sep] = 0.0
    moment[sep] = 0.0
    return force, moment


def assemble_stiffness(particles: Particles, bonds: Bonds, table: BondClassTable, rotation=True):
    """Sparse stiffness matrix ``K`` [N/m, N/rad, N m/rad] of the linearised lattice (CSR)."""
    return _assemble(particles, bonds, (table.kn, table.ks, table.kr), rotation)


def assemble_damping(particles: Particles, bonds: Bonds, table: BondClassTable, rotation=True):
    """Sparse viscous damping matrix ``C`` [N s/m, ...] of the bond viscosities (CSR)."""
    return _assemble(particles, bonds, (table.eta_n, table.eta_s, table.eta_r), rotation)


def _assemble(particles, bonds, coeffs, rotation):
    per = 3 if rotation else 2
    blocks, dofs = bond_blocks(particles, bonds, *coeffs, rotation=rotation)
    ndof_b = dofs.shape[1]
    rows = np.repeat(dofs, ndof_b, axis=1).ravel()
    cols = np.tile(dofs, (1, ndof_b)).ravel()
    n = per * particles.n
    return sp.coo_matrix((blocks.ravel(), (rows, cols)), shape=(n, n)).tocsr()


def mass_vector(particles: Particles, rotation=True) -> np.ndarray:
    """Diagonal of the mass matrix in DOF order [kg, kg m^2]."""
    if rotation:
        return np.column_stack([particles.mass, particles.mass, particles.inertia]).ravel()
    return np.column_stack([particles.mass, particles.mass]).ravel()


def held_dofs(particles: Particles, rotation=True) -> np.ndarray:
    """Boolean mask of the DOFs held by constraints, in DOF order."""
    c = particles.constraint
    cols = [(c & HOLD_X) != 0, (c & HOLD_Y) != 0]
    if rotation:
        cols.append((c & HOLD_ROTATION) != 0)
    return np.column_stack(cols).ravel()


def gershgorin_rows(particles: Particles, bonds: Bonds, k_n, k_s, k_r, rotation=True, branch=None):
    """Gershgorin row sums of ``M^-1/2 A M^-1/2`` for a bond matrix A, one per DOF.

    Diagonal blocks of each particle are summed exactly before taking absolute values;
    off-diagonal blocks (one per bond) add their absolute row sums. Held DOFs have zero rows.
    Returns an array of shape ``(per n,)`` (``per`` = 3 with rotation, else 2) [1/s^2 for
    stiffness, 1/s for damping]; `gershgorin_bound` is its maximum. ``branch`` as in
    `bond_blocks`.
    """
    per = 3 if rotation else 2
    n = particles.n
    inv_sqrt_m = 1.0 / np.sqrt(mass_vector(particles, rotation))
    inv_sqrt_m[held_dofs(particles, rotation)] = 0.0
    diag = np.zeros((n, per, per))
    off_rows = np.zeros(per * n)
    nb_live = int(np.count_nonzero(bonds.state != SEPARATED))
    chunk = 1 << 17
    for start in range(0, nb_live, chunk):
        blocks, dofs = bond_blocks(
            particles, bonds, k_n, k_s, k_r, rotation, slice(start, start + chunk), branch
        )
        scaled = blocks * inv_sqrt_m[dofs][:, :, None] * inv_sqrt_m[dofs][:, None, :]
        pi = dofs[:, 0] // per
        pj = dofs[:, per] // per
        np.add.at(diag, pi, scaled[:, :per, :per])
        np.add.at(diag, pj, scaled[:, per:, per:])
        np.add.at(off_rows, dofs[:, :per].ravel(), np.abs(scaled[:, :per, per:]).sum(2).ravel())
        np.add.at(off_rows, dofs[:, per:].ravel(), np.abs(scaled[:, per:, :per]).sum(2).ravel())
    return np.abs(diag).sum(axis=2).ravel() + off_rows


def max_row_with_extra(rows, particles: Particles, rotation=True, extra=None) -> float:
    """The largest of the Gershgorin ``rows`` (`gershgorin_rows`), 0 when there are none.

    ``extra`` (n,) is first added to the rows of each particle's free translational DOFs.
    """
    if extra is not None:
        per = 3 if rotation else 2
        add = np.zeros((particles.n, per))
        add[:, 0] = extra
        add[:, 1] = extra
        add = add.ravel()
        add[held_dofs(particles, rotation)] = 0.0
        rows = rows + add
    return float(rows.max()) if rows.size else 0.0


def gershgorin_bound(
    particles: Particles, bonds: Bonds, k_n, k_s, k_r, rotation=True, extra=None, branch=None
):
    """Upper bound on the largest eigenvalue of ``M^-1/2 A M^-1/2`` for a bond matrix A.

    The largest `gershgorin_rows` entry; ``extra`` (n,) [same unit] is added to the rows of
    each particle's free translational DOFs (a per-particle stiffness the bond matrix does not
    hold, e.g. the pore fluid's). Returns the bound [1/s^2 for stiffness, 1/s for damping].
    ``branch`` as in `bond_blocks`.
    """
    rows = gershgorin_rows(particles, bonds, k_n, k_s, k_r, rotation, branch)
    return max_row_with_extra(rows, particles, rotation, extra)
