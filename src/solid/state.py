"""State of the particle lattice: particles, bonds and bond classes as structure-of-arrays.

Sign conventions (docs/design.md, bonds): for a bond ``(i, j)`` the unit normal ``n`` points from i
to j and the tangent is ``s_hat = (-n_y, n_x)``. The stored bond force is the force that j exerts on
i, in the global frame; i receives ``+F`` and j receives ``-F``. Its normal component ``F . n`` is
positive in tension. The stored moment ``M`` acts on i (j receives ``-M``), counter-clockwise
positive. Units SI: [m], [m/s], [rad], [rad/s], [kg], [kg m^2], [N], [N m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from particle_lattice.geometry import Packing

# Bond states (``Bonds.state``).
INTACT = np.int8(0)
YIELDED = np.int8(1)
SEPARATED = np.int8(2)

# Failure modes (``Bonds.mode``): which inequality was violated when the bond yielded.
MODE_NONE = np.int8(0)
MODE_TENSILE = np.int8(1)
MODE_SHEAR = np.int8(2)

# Constraint bits (``Particles.constraint``): a set bit holds that degree of freedom at its
# current velocity (fixed when that velocity is zero, prescribed otherwise).
HOLD_X = np.uint8(1)
HOLD_Y = np.uint8(2)
HOLD_ROTATION = np.uint8(4)
HOLD_ALL = np.uint8(7)


@dataclass
class Particles:
    """Disks of the lattice (structure of arrays, ``n`` particles).

    Attributes
    ----------
    position : ndarray (n, 2)
        Centres [m].
    velocity : ndarray (n, 2)
        Velocities [m/s]; in the leapfrog scheme, at the half step ``t - dt/2``.
    angle : ndarray (n,)
        Rotation angles [rad], counter-clockwise positive.
    spin : ndarray (n,)
        Angular velocities about z [rad/s] (half step, like ``velocity``).
    radius : ndarray (n,)
        Radii [m].
    mass : ndarray (n,)
        Masses ``rho_s pi r^2 t`` [kg].
    inertia : ndarray (n,)
        Moments of inertia ``m D^2 / 8`` [kg m^2].
    external_force : ndarray (n, 2)
        External force besides gravity (loads, fluid tractions) [N]; set it with
        `LatticeModel.set_external_force`.
    external_torque : ndarray (n,)
        External torque [N m], counter-clockwise positive.
    constraint : ndarray (n,) uint8
        Bit mask of held degrees of freedom (``HOLD_X | HOLD_Y | HOLD_ROTATION``).
    id : ndarray (n,) int64
        Permanent identity of each particle: its index in the packing it was built from
        (default ``0 .. n-1``). Reordering (`LatticeModel.reorder`, the Morton order of
        `LatticeModel.from_packing`) and removal (`LatticeModel.remove_particles`) change the
        index of a particle, never its ``id``.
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
    id: np.ndarray | None = None

    def __post_init__(self):
        if self.id is None:
            self.id = np.arange(self.position.shape[0], dtype=np.int64)

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.position.shape[0]

    @classmethod
    def from_packing(cls, packing: Packing, density: float, thickness: float) -> Particles:
        """Particles at rest from a packing, in the packing's order (``id = 0 .. n-1``).

        Parameters
        ----------
        packing : geometry.Packing
        density : float
            Solid density ``rho_s`` [kg/m^3] (> 0).
        thickness : float
            Out-of-plane thickness ``t`` [m] (> 0).
        """
        _check_positive("density", density)
        _check_positive("thickness", thickness)
        n = packing.n
        r = packing.radius.copy()
        mass = density * np.pi * r * r * thickness
        return cls(
            position=packing.position.copy(),
            velocity=np.zeros((n, 2)),
            angle=np.zeros(n),
            spin=np.zeros(n),
            radius=r,
            mass=mass,
            inertia=mass * (2.0 * r) ** 2 / 8.0,
            external_force=np.zeros((n, 2)),
            external_torque=np.zeros(n),
            constraint=np.zeros(n, dtype=np.uint8),
            id=np.arange(n, dtype=np.int64),
        )

    def permuted(self, order: np.ndarray) -> Particles:
        """Copy with new particle k the old particle ``order[k]`` (a permutation or a subset)."""
        return Particles(**{name: getattr(self, name)[order].copy() for name in _PARTICLE_FIELDS})

    def copy(self) -> Particles:
        """Deep copy."""
        return Particles(**{name: getattr(self, name).copy() for name in _PARTICLE_FIELDS})


_PARTICLE_FIELDS = (
    "position",
    "velocity",
    "angle",
    "spin",
    "radius",
    "mass",
    "inertia",
    "external_force",
    "external_torque",
    "constraint",
    "id",
)


@dataclass(frozen=True)
class BondClass:
    """Micro parameters of one class of bonds (docs/design.md, bonds).

    Parameters
    ----------
    normal_stiffness : float
        ``Kn`` [N/m] (> 0).
    shear_stiffness : float
        ``Ks`` [N/m] (>= 0).
    rotational_stiffness : float
        ``Kr`` [N/m] (>= 0); the moment stiffness is ``d^2 Kr`` [N m/rad].
    normal_viscosity, shear_viscosity, rotational_viscosity : float
        ``eta_n, eta_s, eta_r`` [N s/m] (>= 0); the moment viscosity is ``d^2 eta_r``.
    tensile_force : float
        Tension cut-off ``f_T`` [N] (>= 0; ``inf`` for unbreakable bonds): a force, the bond's
        tensile strength times its cross-section (`solid.continuum` turns stresses into it).
    cohesion_force : float
        Shear strength at zero normal force ``C`` [N] (>= 0; ``inf`` for unbreakable).
    friction_angle : float
        ``phi`` [deg], in ``[0, 90)``.
    moment_factor : float
        ``alpha`` in ``[0, 1]``: ``F_n_eff = F_n + (2 alpha / d) |M|``.
    """

    normal_stiffness: float
    shear_stiffness: float
    rotational_stiffness: float = 0.0
    normal_viscosity: float = 0.0
    shear_viscosity: float = 0.0
    rotational_viscosity: float = 0.0
    tensile_force: float = np.inf
    cohesion_force: float = np.inf
    friction_angle: float = 30.0
    moment_factor: float = 0.0

    def __post_init__(self):
        _check_range("normal_stiffness", self.normal_stiffness, 0.0, np.inf, low_open=True)
        for name in (
            "shear_stiffness",
            "rotational_stiffness",
            "normal_viscosity",
            "shear_viscosity",
            "rotational_viscosity",
        ):
            _check_range(name, getattr(self, name), 0.0, np.inf)
        for name in ("tensile_force", "cohesion_force"):
            v = check_real(name, getattr(self, name))
            if not (v >= 0.0):  # inf allowed, nan refused
                raise ValueError(f"{name} must be >= 0 [N] (inf for unbreakable), got {v!r}")
        _check_range("friction_angle", self.friction_angle, 0.0, 90.0, high_open=True)
        _check_range("moment_factor", self.moment_factor, 0.0, 1.0)

    @classmethod
    def from_micro_parameters(cls, micro, moment_factor: float = 0.0, **viscosities) -> BondClass:
        """Bond class from `solid.continuum.MicroParameters` (stiffnesses and strengths).

        ``viscosities`` may give ``normal_viscosity``, ``shear_viscosity`` and
        ``rotational_viscosity`` [N s/m].
        """
        return cls(
            normal_stiffness=micro.kn,
            shear_stiffness=micro.ks,
            rotational_stiffness=micro.kr,
            tensile_force=micro.tensile_force,
            cohesion_force=micro.cohesion_force,
            friction_angle=float(np.degrees(np.arctan(micro.tan_friction))),
            moment_factor=moment_factor,
            **viscosities,
        )

    @classmethod
    def with_damping_ratio(
        cls,
        normal_stiffness: float,
        shear_stiffness: float,
        rotational_stiffness: float,
        damping_ratio: float,
        reduced_mass: float,
        **strengths,
    ) -> BondClass:
        """Bond class whose viscosities are a fraction of critical damping.

        ``eta = 2 zeta sqrt(m_red K)`` for each of the three springs, with ``m_red`` the
        reduced mass ``m_i m_j / (m_i + m_j)`` of a typical pair [kg] and ``zeta`` in ``[0, 1]``.
        """
        _check_range("damping_ratio", damping_ratio, 0.0, 1.0)
        _check_positive("reduced_mass", reduced_mass)

        def eta(k):
            return 2.0 * damping_ratio * np.sqrt(reduced_mass * k)

        return cls(
            normal_stiffness,
            shear_stiffness,
            rotational_stiffness,
            eta(normal_stiffness),
            eta(shear_stiffness),
            eta(rotational_stiffness),
            **strengths,
        )


# Kernel field of the class table -> (BondClass attribute, conversion). A new bond law adds
# its parameters to `BondClass`, here and to `BondClassTable`, and reads them in
# `_kernels.bond_law` as ``table.<field>[k]``.
_TABLE_FROM_CLASS = {
    "kn": ("normal_stiffness", float),
    "ks": ("shear_stiffness", float),
    "kr": ("rotational_stiffness", float),
    "eta_n": ("normal_viscosity", float),
    "eta_s": ("shear_viscosity", float),
    "eta_r": ("rotational_viscosity", float),
    "tensile_force": ("tensile_force", float),
    "cohesion_force": ("cohesion_force", float),
    "tan_phi": ("friction_angle", lambda deg: np.tan(np.radians(deg))),
    "alpha": ("moment_factor", float),
}


class BondClassTable(NamedTuple):
    """Bond classes packed as arrays for the kernels, shape ``(n_classes,)`` each.

    ``kn, ks, kr`` [N/m], ``eta_n, eta_s, eta_r`` [N s/m], ``tensile_force, cohesion_force``
    [N], ``tan_phi`` (tangent of the friction angle) [-], ``alpha`` (moment factor) [-]. A
    named tuple of arrays: the kernels receive it as it is.
    """

    kn: np.ndarray
    ks: np.ndarray
    kr: np.ndarray
    eta_n: np.ndarray
    eta_s: np.ndarray
    eta_r: np.ndarray
    tensile_force: np.ndarray
    cohesion_force: np.ndarray
    tan_phi: np.ndarray
    alpha: np.ndarray

    @classmethod
    def from_classes(cls, classes) -> BondClassTable:
        """Pack a sequence of `BondClass` (at most 256) into arrays."""
        classes = list(classes)
        if not 1 <= len(classes) <= 256:
            raise ValueError(f"need 1 to 256 bond classes, got {len(classes)}")
        for k, c in enumerate(classes):
            if not isinstance(c, BondClass):
                raise TypeError(f"bond class {k} must be a solid.BondClass, got {type(c).__name__}")
        return cls(
            **{
                name: np.array([convert(getattr(c, attr)) for c in classes], dtype=np.float64)
                for name, (attr, convert) in _TABLE_FROM_CLASS.items()
            }
        )

    @property
    def n_classes(self) -> int:
        """Number of classes."""
        return self.kn.shape[0]

    @property
    def viscous(self) -> bool:
        """Whether any class has a non-zero viscosity."""
        return bool(np.any(self.eta_n > 0) or np.any(self.eta_s > 0) or np.any(self.eta_r > 0))


@dataclass
class Bonds:
    """Bonds of the lattice (structure of arrays, ``n_bonds`` bonds sorted by ``(i, j)``).

    Attributes
    ----------
    i, j : ndarray (n_bonds,) int32
        Particle indices, ``i < j``.
    bond_class : ndarray (n_bonds,) uint8
        Index into the `BondClassTable`.
    force : ndarray (n_bonds, 2)
        Stored elastic force that j exerts on i, global frame [N] (``F . n > 0`` in tension).
    moment : ndarray (n_bonds,)
        Stored elastic moment acting on i [N m].
    state : ndarray (n_bonds,) int8
        ``INTACT``, ``YIELDED`` or ``SEPARATED``.
    mode : ndarray (n_bonds,) int8
        ``MODE_TENSILE`` or ``MODE_SHEAR`` once yielded, ``MODE_NONE`` before.
    time_yield, time_separation : ndarray (n_bonds,)
        Time of each state change [s], NaN until it happens.
    id : ndarray (n_bonds,) int64
        Permanent identity of each bond: the row of the pair list it was made from
        (`Bonds.from_pairs`; default ``0 .. n_bonds-1``). It survives re-sorting and removal.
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
    id: np.ndarray | None = None

    def __post_init__(self):
        if self.id is None:
            self.id = np.arange(self.i.shape[0], dtype=np.int64)

    @property
    def n(self) -> int:
        """Number of bonds."""
        return self.i.shape[0]

    @classmethod
    def from_pairs(cls, pairs: np.ndarray, bond_class=0) -> Bonds:
        """Unstressed intact bonds for the given pairs, re-sorted by ``(min, max)`` of each pair.

        The bonds are reordered: bond k joins ``i < j`` and the bonds are sorted by ``(i, j)``
        (the order the kernels and the contact search rely on). ``bonds.id[k]`` is the row of
        ``pairs`` that bond k came from, so ``pairs[bonds.id]`` lists the pairs in bond order.

        Parameters
        ----------
        pairs : ndarray (n_bonds, 2)
            Particle index pairs (any order within a pair; duplicates refused).
        bond_class : int or ndarray (n_bonds,)
            Class index of each bond (in the order of ``pairs``).
        """
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if np.any(pairs[:, 0] == pairs[:, 1]):
            raise ValueError("a bond joins a particle to itself")
        if pairs.size and pairs.min() < 0:
            raise ValueError("bond particle indices must be >= 0")
        cls_arr = np.broadcast_to(np.asarray(bond_class, dtype=np.int64), (pairs.shape[0],))
        if cls_arr.size and (cls_arr.min() < 0 or cls_arr.max() > 255):
            raise ValueError("bond_class must be in [0, 255]")
        lo, hi = pairs.min(axis=1), pairs.max(axis=1)
        order = np.lexsort((hi, lo))
        lo, hi, cls_arr = lo[order], hi[order], cls_arr[order]
        if lo.size > 1 and np.any((lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1])):
            raise ValueError("duplicate bonds")
        nb = lo.size
        return cls(
            i=lo.astype(np.int32),
            j=hi.astype(np.int32),
            bond_class=cls_arr.astype(np.uint8),
            force=np.zeros((nb, 2)),
            moment=np.zeros(nb),
            state=np.zeros(nb, dtype=np.int8),
            mode=np.zeros(nb, dtype=np.int8),
            time_yield=np.full(nb, np.nan),
            time_separation=np.full(nb, np.nan),
            id=order.astype(np.int64),
        )

    def renumbering(self, new_index_of_old: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bond map of a particle renumbering, ``(order, swapped)``.

        ``new_index_of_old[p]`` is the new index of old particle p, or -1 for a removed one.
        Bonds with a removed end are dropped; new bond k is old bond ``order[k]``, sorted by
        the new ``(i, j)``; ``swapped[k]`` marks the bonds whose ends change places.
        """
        new_index_of_old = np.asarray(new_index_of_old)
        a = new_index_of_old[self.i]
        b = new_index_of_old[self.j]
        kept = np.flatnonzero((a >= 0) & (b >= 0))
        a, b = a[kept], b[kept]
        swap = a > b
        order = np.lexsort((np.where(swap, a, b), np.where(swap, b, a)))
        return kept[order], swap[order]

    def renumbered(self, new_index_of_old: np.ndarray) -> Bonds:
        """Bonds with particle indices mapped through ``new_index_of_old``, re-sorted.

        See `renumbering`; a swap of ends flips the stored force and moment (they act on i).
        """
        order, swapped = self.renumbering(new_index_of_old)
        return self.taken(order, swapped, new_index_of_old)

    def taken(self, order: np.ndarray, swapped: np.ndarray, new_index_of_old: np.ndarray) -> Bonds:
        """Bonds ``order`` with ends mapped through ``new_index_of_old`` (see `renumbering`)."""
        a = np.asarray(new_index_of_old)[self.i[order]]
        b = np.asarray(new_index_of_old)[self.j[order]]
        force = self.force[order].copy()
        moment = self.moment[order].copy()
        # Swapping i and j flips the force (it is the force on the new i) and the moment.
        force[swapped] *= -1.0
        moment[swapped] *= -1.0
        return Bonds(
            i=np.where(swapped, b, a).astype(np.int32),
            j=np.where(swapped, a, b).astype(np.int32),
            bond_class=self.bond_class[order].copy(),
            force=force,
            moment=moment,
            state=self.state[order].copy(),
            mode=self.mode[order].copy(),
            time_yield=self.time_yield[order].copy(),
            time_separation=self.time_separation[order].copy(),
            id=self.id[order].copy(),
        )

    def copy(self) -> Bonds:
        """Deep copy."""
        return Bonds(**{k: getattr(self, k).copy() for k in _BOND_FIELDS})


_BOND_FIELDS = (
    "i",
    "j",
    "bond_class",
    "force",
    "moment",
    "state",
    "mode",
    "time_yield",
    "time_separation",
    "id",
)


def check_real(name: str, v) -> float:
    """``v`` as a float if it is a real number (not bool, str, None or an array), else refuse."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a real number, got {v!r} ({type(v).__name__})")
    return float(v)


def _check_positive(name, v):
    check_real(name, v)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def _check_range(name, v, lo, hi, low_open=False, high_open=False):
    check_real(name, v)
    ok = (
        bool(np.isfinite(v))
        and (v > lo if low_open else v >= lo)
        and (v < hi if high_open else v <= hi)
    )
    if not ok:
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise ValueError(f"{name} must be in {lb}{lo:g}, {hi:g}{rb}, got {v!r}")
