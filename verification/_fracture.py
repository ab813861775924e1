"""Shared helpers of the fracture and contact verification cases .

Material: the granite-like rock of `verification._dynamics` (plane stress E = 60 GPa,
nu = 0.25, rho = 2700 kg/m^3, disks of radius 5 mm, thickness 1 m) mapped to triangular-lattice
micro parameters by `solid.triangular_micro_parameters` (``Kr = Ks``), with the bond strengths
that mapping gives for a continuum tensile strength of 10 MPa, cohesion 20 MPa and friction
angle 30 deg: ``f_T = 10 MPa * 2 r t = 1e5 N``, ``C = 2e5 N``. Contacts and walls use the bond
``Kn, Ks`` and a 30 deg friction angle unless a case says otherwise. Units SI.
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid

from . import _dynamics as dyn

RADIUS = dyn.RADIUS  # [m]
THICKNESS = dyn.THICKNESS  # [m]
BOND_TENSILE_STRESS = 10e6  # continuum tensile strength behind f_T [Pa]


def rock():
    """Micro parameters of the rock (see module docstring)."""
    return dyn.rock()


def breakable_class(mp) -> solid.BondClass:
    """Breakable, undamped bond class with the stiffnesses and strengths of ``mp``."""
    return solid.BondClass(
        mp.kn, mp.ks, mp.kr, tensile_force=mp.tensile_force, cohesion_force=mp.cohesion_force,
        friction_angle=float(np.degrees(np.arctan(mp.tan_friction))),
    )  # fmt: skip


def no_bonds() -> tuple[solid.Bonds, solid.BondClassTable]:
    """An empty bond set and a one-class table (for contact-only models)."""
    bonds = solid.Bonds.from_pairs(np.zeros((0, 2), dtype=np.int64))
    return bonds, solid.BondClassTable.from_classes([solid.BondClass(1.0, 1.0)])


def random_disc(n_diameters: float, flat_deg: float = 10.0, seed: int = 1) -> geometry.Packing:
    """A disc of diameter ``n_diameters * 2 RADIUS`` cut from a random packing, centred at 0.

    `coupling.labtests.disc_specimen` of `lab_rock` ``("random", seed)``: radii 0.8-1.2
    ``RADIUS``, flats at ``|y| = (D/2) cos(flat_deg)`` (none at 0).
    """
    from particle_lattice.coupling import labtests

    return labtests.disc_specimen(lab_rock("random", seed), n_diameters * 2.0 * RADIUS, flat_deg)


def lab_rock(packing: str = "triangular", seed: int = 1):
    """The rock as a `coupling.labtests.Rock` (micro parameters of `rock`).

    ``packing`` ``"triangular"`` (disks of radius ``RADIUS``) or ``"random"`` (radii 0.8-1.2
    ``RADIUS``, bonds within `geometry.random_packing.RECOMMENDED_BOND_GAP`); contacts with the
    bond ``Kn, Ks`` and 30 deg.
    """
    from particle_lattice.coupling import labtests
    from particle_lattice.coupling import scene as sc

    mp = rock()
    phi = float(np.degrees(np.arctan(mp.tan_friction)))
    material = sc.MicroMaterial(
        normal_stiffness=mp.kn, shear_stiffness=mp.ks, rotational_stiffness=mp.kr,
        density=mp.particle_density, tensile_force=mp.tensile_force,
        cohesion_force=mp.cohesion_force, friction_angle=phi,
    )  # fmt: skip
    if packing == "random":
        pk = sc.RandomPacking(width=1.0, height=1.0, radius_min=0.8 * RADIUS,
                              radius_max=1.2 * RADIUS)  # fmt: skip
    else:
        pk = sc.LatticePacking(kind="triangular", radius=RADIUS, nx=2, ny=2)
    contacts = sc.Contacts(normal_stiffness=mp.kn, shear_stiffness=mp.ks, friction_angle=30.0)
    return labtests.Rock(material, pk, None, contacts, THICKNESS, seed)


def wall_force(model, k: int) -> np.ndarray:
    """Total force [N] (2,) that wall ``k`` exerts on the particles (`LatticeModel.wall_forces`).

    The model sums the disk-wall forces of each wall at every force evaluation; the force on
    the particles is minus the force they exert on the wall.
    """
    return -model.wall_forces()[k]


def contact_model(
    packing, bond_class, mp, walls, gap_tolerance=1e-6, contact_law=None, wall_law=None, **options
) -> solid.LatticeModel:
    """`LatticeModel.from_packing` with contacts (default: bond ``Kn, Ks``, 30 deg) and walls."""
    if contact_law is None:
        contact_law = solid.ContactLaw(mp.kn, mp.ks, 30.0)
    return solid.LatticeModel.from_packing(
        packing, bond_class, mp.particle_density, THICKNESS, gap_tolerance=gap_tolerance,
        contact_law=contact_law, walls=walls, wall_law=wall_law, **options,
    )  # fmt: skip


def bond_midpoints(model) -> np.ndarray:
    """Midpoints [m] (nb, 2) of all bonds at the current positions."""
    p, b = model.particles, model.bonds
    return 0.5 * (p.position[b.i] + p.position[b.j])


figure = dyn.figure
save_plot = dyn.save_plot
warm_up = dyn.warm_up
