"""State of the particle lattice: particles, bonds and bond classes as structure-of-arrays.

Sign conventions (docs/design.md, bonds): for a bond ``(i, j)`` the unit normal ``n`` points from i
to j and the tangent is ``s_hat = (-n_y, n_x)``. The stored bond force is the force that j exerts on
i, in the global frame; i receives ``+F`` and j receives ``-F``. Its normal component ``F . n`` is
positive in tension. The stored moment ``M`` acts on i (j receives ``-M``), counter-clockwise
positive. Units SI: [m], [m/s], [rad], [rad/s], [kg], [kg m^2], [N], [N m].
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    applied_force : ndarray (n, 2)
        External force besides gravity (loads, fluid tractions) [N].
    applied_torque : ndarray (n,)
        External torque [N m].
    constraint : ndarray (n,) uint8
        Bit mask of held degrees of freedom (``HOLD_X | HOLD_Y | HOLD_ROTATION``).
    """

    position: np.ndarray
    velocity: np.ndarray
    angle: np.ndarray
    spin: np.ndarray
    radius: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    applied_force: np.ndarray
    applied_torque: np.ndarray
    constraint: np.ndarray

    @property
    def n(self) -> int:
        """Number of particles."""
        return self.position.shape[0]

    @classmethod
    def from_packing(cls, packing: Packing, density: float, thickness: float) -> Particles:
        """Particles at rest from a packing.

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
            applied_force=np.zeros((n, 2)),
            applied_torque=np.zeros(n),
            constraint=np.zeros(n, dtype=np.uint8),
        )

    def permuted(self, order: np.ndarray) -> Particles:
        """Return a copy with particles reordered so that new particle k is old ``order[k]``."""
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
    "applied_force",
    "applied_torque",
    "constraint",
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
            v = getattr(self, name)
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


@dataclass(frozen=True)
class BondClassTable:
    """Bond classes packed as arrays for the kernels, shape ``(n_classes,)`` each."""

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

        def arr(attr, f=lambda v: v):
            return np.array([f(getattr(c, attr)) for c in classes], dtype=np.float64)

        return cls(
            kn=arr("normal_stiffness"),
            ks=arr("shear_stiffness"),
            kr=arr("rotational_stiffness"),
            eta_n=arr("normal_viscosity"),
            eta_s=arr("shear_viscosity"),
            eta_r=arr("rotational_viscosity"),
            tensile_force=arr("tensile_force"),
            cohesion_force=arr("cohesion_force"),
            tan_phi=arr("friction_angle", lambda v: np.tan(np.radians(v))),
            alpha=arr("moment_factor"),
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
    _csr: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def n(self) -> int:
        """Number of bonds."""
        return self.i.shape[0]

    @classmethod
    def from_pairs(cls, pairs: np.ndarray, bond_class=0) -> Bonds:
        """Unstressed intact bonds for the given pairs.

        Parameters
        ----------
        pairs : ndarray (n_bonds, 2)
            Particle index pairs (any order within a pair; duplicates refused).
        bond_class : int or ndarray (n_bonds,)
            Class index of each bond.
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
        )

    def renumbered(self, new_index_of_old: np.ndarray) -> Bonds:
        """Bonds with particle indices mapped through ``new_index_of_old``, re-sorted."""
        a = new_index_of_old[self.i]
        b = new_index_of_old[self.j]
        swap = a > b
        lo, hi = np.where(swap, b, a), np.where(swap, a, b)
        order = np.lexsort((hi, lo))
        force = self.force[order].copy()
        moment = self.moment[order].copy()
        sw = swap[order]
        # Swapping i and j flips the force (it is the force on the new i) and the moment.
        force[sw] *= -1.0
        moment[sw] *= -1.0
        return Bonds(
            i=lo[order].astype(np.int32),
            j=hi[order].astype(np.int32),
            bond_class=self.bond_class[order].copy(),
            force=force,
            moment=moment,
            state=self.state[order].copy(),
            mode=self.mode[order].copy(),
            time_yield=self.time_yield[order].copy(),
            time_separation=self.time_separation[order].copy(),
        )

    def copy(self) -> Bonds:
        """Deep copy."""
        return Bonds(
            **{
                k: getattr(self, k).copy()
                for k in (
                    "i",
                    "j",
                    "bond_class",
                    "force",
                    "moment",
                    "state",
                    "mode",
                    "time_yield",
                    "time_separation",
                )
            }
        )


def _check_positive(name, v):
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def _check_range(name, v, lo, hi, low_open=False, high_open=False):
    ok = (
        bool(np.isfinite(v))
        and (v > lo if low_open else v >= lo)
        and (v < hi if high_open else v <= hi)
    )
    if not ok:
        lb = "(" if low_open else "["
        rb = ")" if high_open else "]"
        raise ValueError(f"{name} must be in {lb}{lo:g}, {hi:g}{rb}, got {v!r}")
