"""Static solutions and homogenised stress of a bonded lattice (docs/solid.md, statics).

`static_solve` solves the linearised lattice (`solid.linear`: the bond springs about the
current configuration, no contacts, no yield, no geometric stiffness of a pre-stress) with
prescribed displacements on held DOFs and loads on the free ones. `homogenised_stress` is the
Love-Weber average of the bond forces over a set of particles::

    sigma = 1/(A t) sum_{p in P} sum_{bonds c of p} (x_c - x_p) (x) f_c
          = 1/(A t) sum_bonds (a_i [i in P] + a_j [j in P]) n (x) F

with ``F`` the force of j on i (tension positive: ``F . n > 0``), ``n`` the unit vector from i
to j, ``a_i, a_j`` the lever arms to the contact point, ``A`` the area of the cells of ``P``
and ``t`` the thickness; ``sigma[a, b] = sum l_a F_b`` [Pa], tension positive, not
symmetrised. Units SI.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import scipy.sparse.linalg as spla

from .linear import assemble_stiffness, bond_frames, linear_bond_forces


class StaticSolution(NamedTuple):
    """Result of `static_solve` (particle order of the model).

    ``displacement (n, ndof)``: ``u_x, u_y`` [m] (and ``theta`` [rad] with rotation);
    ``force (nb, 2)`` [N] and ``moment (nb,)`` [N m]: the linearised bond forces (of j on i,
    tension positive); ``reaction (n, ndof)`` [N, N m]: ``K u - loads`` on the held DOFs (the
    force the supports apply), 0 on the free ones; ``residual``: ``max |K u - loads|`` over the
    free DOFs relative to the largest right-hand side [-].
    """

    displacement: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    reaction: np.ndarray
    residual: float


def static_solve(model, held, loads=None) -> StaticSolution:
    """Static equilibrium of the linearised lattice of ``model``.

    Parameters
    ----------
    model : LatticeModel
        Its particles (current positions), bonds (non-separated ones), class table and
        ``rotation`` switch: ``ndof = 3`` DOFs per particle ``(u_x, u_y, theta)`` with
        rotation, ``2`` without. The model is not changed.
    held : ndarray (n, ndof)
        Prescribed displacements [m] and rotations [rad] of the held DOFs; NaN marks a free
        DOF. E.g. ``u = eps x`` on a boundary: ``held[b, :2] = x[b] @ eps.T``,
        ``held[b, 2] = 0``, NaN elsewhere.
    loads : ndarray (n, ndof) or None
        Forces [N] and moments [N m] on the free DOFs (entries on held DOFs must be 0).

    Returns
    -------
    StaticSolution

    Raises
    ------
    ValueError
        Wrong shapes, non-finite loads, or free DOFs not held against rigid motion (a
        singular stiffness).
    """
    p, b = model.particles, model.bonds
    per = 3 if model.rotation else 2
    held = np.asarray(held, dtype=float)
    if held.shape != (p.n, per):
        raise ValueError(f"held must have shape ({p.n}, {per}) (NaN = free), got {held.shape}")
    prescribed = ~np.isnan(held)
    if np.any(np.isinf(held)):
        raise ValueError("held displacements must be finite (NaN marks a free DOF)")
    if loads is not None:
        loads = np.asarray(loads, dtype=float)
        if loads.shape != (p.n, per):
            raise ValueError(f"loads must have shape ({p.n}, {per}) [N, N m], got {loads.shape}")
        if not np.all(np.isfinite(loads)):
            raise ValueError("loads must be finite")
        if np.any(loads[prescribed] != 0.0):
            raise ValueError("loads on held DOFs must be 0 (the reaction balances them)")
    u = np.where(prescribed, held, 0.0)
    prescribed = prescribed.ravel()
    free = np.flatnonzero(~prescribed)
    fixed = np.flatnonzero(prescribed)
    k = assemble_stiffness(p, b, model.classes, rotation=model.rotation)
    rhs = -(k[free][:, fixed] @ u.ravel()[fixed])
    if loads is not None:
        rhs = rhs + loads.ravel()[free]
    flat = u.ravel()
    if free.size:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", spla.MatrixRankWarning)  # refused below instead
            flat[free] = spla.spsolve(k[free][:, free].tocsc(), rhs)
        if not np.all(np.isfinite(flat[free])):
            raise ValueError(
                "the stiffness of the free DOFs is singular: some particles are not held "
                "against rigid motion (hold more DOFs, or remove unconnected particles)"
            )
    u = flat.reshape(p.n, per)
    ku = k @ flat
    if loads is not None:
        ku = ku - loads.ravel()
    scale = float(np.abs(rhs).max()) if rhs.size else 0.0
    residual = float(np.abs(ku[free]).max() / scale) if free.size and scale > 0 else 0.0
    reaction = np.where(prescribed, ku, 0.0).reshape(p.n, per)
    force, moment = linear_bond_forces(p, b, model.classes, u)
    return StaticSolution(u, force, moment, reaction, residual)


def homogenised_stress(
    model, particle_set, area: float, thickness: float, *, force=None, position=None
) -> np.ndarray:
    """Love-Weber average stress [Pa] ``(2, 2)`` of the bonds of ``particle_set``.

    Parameters
    ----------
    model : LatticeModel
    particle_set : ndarray
        Particle indices, or a boolean mask of shape (n,), whose cells are averaged.
    area : float
        Total cell area of the set [m^2] (> 0): for a regular lattice the cell area times the
        count, for a random packing e.g. the Voronoi cells.
    thickness : float
        Sheet thickness [m] (> 0).
    force : ndarray (nb, 2) or None
        Bond forces of j on i [N]; default the stored elastic forces ``model.bonds.force``
        (separated bonds carry none; viscous forces are not included).
    position : ndarray (n, 2) or None
        Positions for the branch vectors [m]; default the current ones (pass the reference
        configuration for a small-strain average).

    Returns
    -------
    ndarray (2, 2)
        ``sigma[a, b] = 1/(A t) sum w l_a F_b`` (module docstring), tension positive.
    """
    p, b = model.particles, model.bonds
    if not (np.isfinite(area) and area > 0):
        raise ValueError(f"area must be a finite number > 0 [m^2], got {area!r}")
    if not (np.isfinite(thickness) and thickness > 0):
        raise ValueError(f"thickness must be a finite number > 0 [m], got {thickness!r}")
    region = np.asarray(particle_set)
    if region.dtype != bool:
        mask = np.zeros(p.n, dtype=bool)
        mask[region] = True
        region = mask
    elif region.shape != (p.n,):
        raise ValueError(f"particle_set as a mask must have shape ({p.n},), got {region.shape}")
    x = p.position if position is None else np.asarray(position, dtype=float)
    f = b.force if force is None else np.asarray(force, dtype=float)
    if f.shape != (b.n, 2):
        raise ValueError(f"force must have shape ({b.n}, 2) [N], got {f.shape}")
    _, n, _, ai, aj = bond_frames(x, p.radius, b.i, b.j)
    weight = ai * region[b.i] + aj * region[b.j]
    return np.einsum("b,bi,bj->ij", weight, n, f) / (area * thickness)
