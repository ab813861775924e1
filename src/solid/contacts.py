"""Non-bonded contacts and walls (docs/design.md): the contact law, wall segments, contact state.

Sign conventions as for bonds: the contact force is the force of j on i, its normal part is
positive in tension (so contact normal forces are <= 0: no tension). Units SI.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import _kernels, _kernels_setup
from .state import check_real


@dataclass(frozen=True)
class ContactLaw:
    """Linear spring-dashpot contact with Coulomb friction and optional rolling resistance.

    Parameters
    ----------
    normal_stiffness : float
        ``kn`` [N/m] (> 0): ``fn = -kn delta`` for the overlap ``delta`` [m].
    shear_stiffness : float
        ``ks`` [N/m] (>= 0) of the incremental shear spring.
    friction_angle : float
        Coulomb friction angle [deg] in ``[0, 90)``: ``|fs| <= tan(phi) kn delta``.
    normal_viscosity, shear_viscosity : float
        ``eta_n, eta_s`` [N s/m] (>= 0). The force acts only while the disks overlap; the
        dashpot is not clipped, so the restitution is the analytic one of the linear
        spring-dashpot.
    rolling_stiffness : float
        ``k_roll`` [N m/rad] (>= 0) of the rolling spring on ``w_j - w_i`` (0: off).
    rolling_friction : float
        ``mu_r`` (>= 0): the rolling moment is capped at ``mu_r R* kn delta``,
        ``R* = r_i r_j / (r_i + r_j)``.
    """

    normal_stiffness: float
    shear_stiffness: float
    friction_angle: float = 30.0
    normal_viscosity: float = 0.0
    shear_viscosity: float = 0.0
    rolling_stiffness: float = 0.0
    rolling_friction: float = 0.0

    def __post_init__(self):
        for name in (
            "normal_stiffness",
            "shear_stiffness",
            "friction_angle",
            "normal_viscosity",
            "shear_viscosity",
            "rolling_stiffness",
            "rolling_friction",
        ):
            check_real(name, getattr(self, name))
        if not (np.isfinite(self.normal_stiffness) and self.normal_stiffness > 0):
            raise ValueError(f"normal_stiffness must be in (0, inf), got {self.normal_stiffness!r}")
        for name in (
            "shear_stiffness",
            "normal_viscosity",
            "shear_viscosity",
            "rolling_stiffness",
            "rolling_friction",
        ):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be in [0, inf), got {v!r}")
        if not (0.0 <= self.friction_angle < 90.0):
            raise ValueError(f"friction_angle must be in [0, 90), got {self.friction_angle!r}")

    @staticmethod
    def damping_ratio_from_restitution(restitution: float) -> float:
        """Damping ratio of a linear spring-dashpot with restitution coefficient ``e``.

        ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` for ``0 < e <= 1``.
        """
        if not 0.0 < restitution <= 1.0:
            raise ValueError(f"restitution must be in (0, 1], got {restitution!r}")
        le = np.log(restitution)
        return float(-le / np.sqrt(np.pi**2 + le * le))

    @classmethod
    def with_restitution(
        cls,
        normal_stiffness: float,
        shear_stiffness: float,
        friction_angle: float,
        restitution: float,
        reduced_mass: float,
        **rolling,
    ) -> ContactLaw:
        """Contact law whose normal (and shear) viscosity gives restitution ``e``.

        ``eta = 2 zeta sqrt(m* k)`` with ``m*`` the reduced mass of a typical pair [kg].
        """
        if not (np.isfinite(reduced_mass) and reduced_mass > 0):
            raise ValueError(f"reduced_mass must be > 0 [kg], got {reduced_mass!r}")
        zeta = cls.damping_ratio_from_restitution(restitution)
        return cls(
            normal_stiffness,
            shear_stiffness,
            friction_angle,
            2.0 * zeta * np.sqrt(reduced_mass * normal_stiffness),
            2.0 * zeta * np.sqrt(reduced_mass * shear_stiffness),
            **rolling,
        )

    def params(self) -> ContactParams:
        """The law as the kernels read it (`ContactParams`)."""
        ks, k_roll = float(self.shear_stiffness), float(self.rolling_stiffness)
        return ContactParams(
            kn=float(self.normal_stiffness),
            ks=ks,
            mu=float(np.tan(np.radians(self.friction_angle))),
            eta_n=float(self.normal_viscosity),
            eta_s=float(self.shear_viscosity),
            k_roll=k_roll,
            mu_roll=float(self.rolling_friction),
            inv_ks=1.0 / ks if ks > 0.0 else 0.0,
            inv_k_roll=1.0 / k_roll if k_roll > 0.0 else 0.0,
        )


class ContactParams(NamedTuple):
    """A `ContactLaw` as the kernels read it.

    ``kn, ks`` [N/m], ``mu = tan(friction angle)`` [-], ``eta_n, eta_s`` [N s/m], ``k_roll``
    [N m/rad], ``mu_roll`` [-], and the reciprocals ``inv_ks = 1/ks``, ``inv_k_roll = 1/k_roll``
    (0 where the spring is 0).
    """

    kn: float
    ks: float
    mu: float
    eta_n: float
    eta_s: float
    k_roll: float
    mu_roll: float
    inv_ks: float
    inv_k_roll: float


@dataclass
class Wall:
    """A rigid line-segment wall, acting on both sides.

    Parameters
    ----------
    start, end : (float, float)
        End points [m].
    velocity : (float, float)
        Translation velocity [m/s] (the wall moves rigidly).
    remove_at : float
        Time [s] at which the wall vanishes (a trapdoor opening); ``inf`` for never.
    """

    start: tuple[float, float]
    end: tuple[float, float]
    velocity: tuple[float, float] = (0.0, 0.0)
    remove_at: float = np.inf

    def __post_init__(self):
        for name in ("start", "end", "velocity"):
            try:
                v = np.asarray(getattr(self, name), dtype=float)
            except (TypeError, ValueError):
                v = np.full(1, np.nan)
            if v.shape != (2,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"wall {name} must be two finite numbers, got {getattr(self, name)!r}"
                )
        if np.allclose(self.start, self.end):
            raise ValueError(f"wall start and end coincide: {self.start}")
        if not check_real("remove_at", self.remove_at) >= 0:
            raise ValueError(f"remove_at must be >= 0 [s], got {self.remove_at!r}")


class ContactState(NamedTuple):
    """Verlet list and per-contact history (structure of arrays, ``n_contacts`` pairs).

    ``i, j`` (i < j, sorted), ``bond`` (bond index of the pair or -1), ``shear_force`` [N] and
    ``rolling_moment`` [N m] histories (contact-law signs: the force of j on i; the rolling
    moment is empty, ``(0,)``, for a law without rolling resistance),
    ``out (n_contacts, 4)`` (Fx, Fy, torque_i, torque_j) of the force on i [N, N m], the
    gather: ``pair_offsets[p]:pair_offsets[p + 1]`` the rows of the pairs whose ``i`` is p (a
    contiguous range, the list being sorted by i) and ``j_entries[j_offsets[p]:j_offsets[p +
    1]]`` those whose ``j`` is p, in increasing order; ``reference_position`` (positions at the last
    rebuild) [m], ``energy_blocks`` (dissipation per block) [J] and, with energy tracking,
    ``previous_force (n_contacts, 2)``: the total shear force and the normal dashpot force [N]
    of the last pass, whose work over the next half step is booked in the next step
    (docs/solid.md, energy; ``(0, 2)`` without energy tracking). A named tuple of arrays: the
    kernels receive it as it is.
    """

    i: np.ndarray
    j: np.ndarray
    bond: np.ndarray
    shear_force: np.ndarray
    rolling_moment: np.ndarray
    out: np.ndarray
    pair_offsets: np.ndarray
    j_offsets: np.ndarray
    j_entries: np.ndarray
    reference_position: np.ndarray
    energy_blocks: np.ndarray
    previous_force: np.ndarray

    @property
    def n(self) -> int:
        """Number of listed pairs (within the skin; not all touching)."""
        return self.i.shape[0]

    @classmethod
    def empty(cls, n_particles: int) -> ContactState:
        """No contacts (a scene without contacts passes these to the kernels)."""
        return cls(
            i=np.zeros(0, np.int32),
            j=np.zeros(0, np.int32),
            bond=np.zeros(0, np.int64),
            shear_force=np.zeros(0),
            rolling_moment=np.zeros(0),
            out=np.zeros((0, 4)),
            pair_offsets=np.zeros(n_particles + 1, np.int64),
            j_offsets=np.zeros(n_particles + 1, np.int64),
            j_entries=np.zeros(0, np.int32),
            reference_position=np.zeros((1, 2)),
            energy_blocks=np.zeros((1, 1)),
            previous_force=np.zeros((0, 2)),
        )

    @classmethod
    def build(
        cls,
        position,
        radius,
        skin,
        bonds,
        previous: ContactState | None,
        track_energy: bool = False,
        rolling: bool = True,
    ) -> ContactState:
        """Verlet list of pairs with gap < ``skin`` [m]; history copied from ``previous``.

        ``track_energy`` keeps ``previous_force`` (the energy books need it); without
        ``rolling`` (a law without rolling resistance) ``rolling_moment`` is empty.
        """
        n = position.shape[0]
        if n == 0:  # an emptied model (everything removed) has no pairs
            return cls.empty(0)
        bond_start = np.searchsorted(bonds.i, np.arange(n + 1)).astype(np.int64)
        pi, pj, pb = _kernels_setup.build_pairs(position, radius, float(skin), bond_start, bonds.j)
        fs = np.zeros(pi.size)
        mr = np.zeros(pi.size if rolling else 0)
        prev = np.zeros((pi.size if track_energy else 0, 2))
        if previous is not None and previous.n:
            old = previous
            _kernels_setup.transfer_history(
                old.i, old.j, old.shear_force, old.rolling_moment, old.previous_force,
                pi, pj, fs, mr, prev,
            )  # fmt: skip
        out = np.zeros((pi.size, 4))
        return cls._assembled(n, pi, pj, pb, fs, mr, out, position.copy(), prev)

    @classmethod
    def _assembled(cls, n, pi, pj, pb, fs, mr, out, reference_position, prev) -> ContactState:
        pair_offsets, j_offsets, j_entries = _kernels_setup.build_contact_gather(n, pi, pj)
        return cls(
            i=pi,
            j=pj,
            bond=pb,
            shear_force=fs,
            rolling_moment=mr,
            out=out,
            pair_offsets=pair_offsets,
            j_offsets=j_offsets,
            j_entries=j_entries,
            reference_position=reference_position,
            energy_blocks=np.zeros((max(1, -(-pi.size // _kernels.BLOCK)), 1)),
            previous_force=prev,
        )

    def renumbered(self, new_index_of_old, new_bond_of_old) -> ContactState:
        """The contacts after a particle and bond renumbering (see `Bonds.renumbering`).

        ``new_index_of_old[p]`` is the new index of old particle p (-1: removed) and
        ``new_bond_of_old[b]`` that of old bond b (-1: dropped). Pairs with a removed end are
        dropped; a pair whose ends change places flips its rolling moment and force and swaps
        its torques (its shear force is a component along its own tangent, which flips with
        the normal, so it keeps its value); the list is re-sorted by ``(i, j)``.
        """
        new_index_of_old = np.asarray(new_index_of_old)
        n = int(np.count_nonzero(new_index_of_old >= 0))
        a = new_index_of_old[self.i]
        b = new_index_of_old[self.j]
        kept = np.flatnonzero((a >= 0) & (b >= 0))
        a, b = a[kept], b[kept]
        swap = a > b
        lo, hi = np.where(swap, b, a), np.where(swap, a, b)
        key = np.lexsort((hi, lo))
        rows = kept[key]
        sign = np.where(swap[key], -1.0, 1.0)
        out = self.out[rows].copy()
        out[:, :2] *= sign[:, None]
        flip = swap[key]
        out[flip, 2], out[flip, 3] = self.out[rows[flip], 3], self.out[rows[flip], 2]
        bond = self.bond[rows]
        new_bond_of_old = np.asarray(new_bond_of_old)
        if new_bond_of_old.size:
            bond = np.where(bond >= 0, new_bond_of_old[np.maximum(bond, 0)], -1)
        ref = self.reference_position
        if ref.shape[0] == new_index_of_old.shape[0]:
            moved = np.empty((n, 2))
            moved[new_index_of_old[new_index_of_old >= 0]] = ref[new_index_of_old >= 0]
            ref = moved
        else:  # placeholder of an empty list
            ref = ref.copy()
        return self._assembled(
            n,
            lo[key].astype(np.int32),
            hi[key].astype(np.int32),
            bond.astype(np.int64),
            self.shear_force[rows].copy(),
            self.rolling_moment[rows] * sign if self.rolling_moment.size else self.rolling_moment,
            out,
            ref,
            # the shear and normal forces keep their values on a swap (as the shear force)
            self.previous_force[rows] if self.previous_force.shape[0] else self.previous_force,
        )

    def touching(self, position, radius, bond_state) -> np.ndarray:
        """Mask of listed pairs that overlap and are not held by an unbroken bond."""
        d = np.linalg.norm(position[self.j] - position[self.i], axis=1)
        free = self.bond < 0
        if bond_state.size:
            free |= bond_state[np.maximum(self.bond, 0)] == 2
        return free & (d < radius[self.i] + radius[self.j])


def contact_omega2_bound(particles, law: ContactLaw, rotation: bool, walls: bool) -> float:
    """Bound on ``omega^2`` [1/s^2] that contacts can add to a particle's Gershgorin row.

    The smallest disk, touched by at most 6 others (8 with walls, which also touch it) of the
    smallest or largest radius, over contact directions sampled every 7.5 degrees: the row
    sums of the scaled spring block of one contact times the contact count.
    """
    r = particles.radius
    mass = particles.mass
    inertia = particles.inertia
    if r.size == 0:
        return 0.0
    k = int(np.argmin(r))
    big = int(np.argmax(r))
    count = 8 if walls else 6
    best = 0.0
    kn, ks = law.normal_stiffness, law.shear_stiffness
    for q in (k, big):
        ri, rj = r[k], r[q]
        d = ri + rj
        ai, aj = d * ri / d, d * rj / d
        for ang in np.radians(np.arange(0.0, 90.0 + 1e-9, 7.5)):
            n = np.array([np.cos(ang), np.sin(ang)])
            s = np.array([-n[1], n[0]])
            if rotation:
                cn = np.array([-n[0], -n[1], 0.0, n[0], n[1], 0.0])
                cs = np.array([-s[0], -s[1], -ai, s[0], s[1], -aj])
                m = np.array([mass[k], mass[k], inertia[k], mass[q], mass[q], inertia[q]])
                rows = 3
            else:
                cn = np.array([-n[0], -n[1], n[0], n[1]])
                cs = np.array([-s[0], -s[1], s[0], s[1]])
                m = np.array([mass[k], mass[k], mass[q], mass[q]])
                rows = 2
            block = kn * np.outer(cn, cn) + ks * np.outer(cs, cs)
            if law.rolling_stiffness > 0 and rotation:
                cr = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 1.0])
                block = block + law.rolling_stiffness * np.outer(cr, cr)
            scaled = np.abs(block) / np.sqrt(np.outer(m, m))
            best = max(best, float(scaled[:rows].sum(axis=1).max()))
    return count * best
