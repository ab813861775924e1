"""Stable time step of the explicit leapfrog scheme (docs/design.md, motion and time step).

For an undamped linear system the leapfrog scheme is stable for ``dt < 2 / omega_max``; with
velocity-proportional damping evaluated at the lagged half step (as the bond viscosity is here)
a mode of frequency ``omega`` and damping ratio ``zeta`` is stable for
``omega dt < 2 (sqrt(1 + zeta^2) - zeta)``. ``omega_max^2`` is bounded by the Gershgorin row
sums of ``M^-1/2 K M^-1/2`` over translational and rotational DOFs, which covers the rotational
optical branch (``omega^2 = 24 Ks / m`` at zero wavenumber in the triangular lattice), and the
damping rate by the same bound on ``M^-1/2 C M^-1/2``.
"""

from __future__ import annotations

import numpy as np

from .linear import gershgorin_bound, gershgorin_rows, max_row_with_extra
from .state import BondClassTable, Bonds, Particles


def critical_time_step(omega_max: float, damping_rate: float = 0.0) -> float:
    """Leapfrog limit ``2 (sqrt(1 + zeta^2) - zeta) / omega_max`` [s].

    ``omega_max`` [rad/s]; ``damping_rate`` bounds the eigenvalues of ``M^-1 C`` [1/s], so
    ``zeta = damping_rate / (2 omega_max)``.
    """
    if omega_max <= 0.0:
        return np.inf
    zeta = damping_rate / (2.0 * omega_max)
    return 2.0 * (np.sqrt(1.0 + zeta * zeta) - zeta) / omega_max


def stable_time_step(
    particles: Particles,
    bonds: Bonds,
    table: BondClassTable,
    rotation: bool = True,
    viscous: bool = True,
    extra_stiffness: float = 0.0,
    particle_omega2: np.ndarray | None = None,
) -> float:
    """Predicted stable step [s] from the Gershgorin bound (not yet scaled by a safety factor).

    ``extra_stiffness`` [1/s^2] adds to the bound (e.g. contact springs, added by callers);
    ``particle_omega2`` (n,) [1/s^2] adds to the rows of each particle's free translational
    DOFs before the maximum is taken (`solid.linear.gershgorin_bound`).
    """
    parts = gershgorin_parts(particles, bonds, table, rotation, viscous)
    return limit_from_parts(parts, particles, rotation, extra_stiffness, particle_omega2)


def gershgorin_parts(
    particles: Particles,
    bonds: Bonds,
    table: BondClassTable,
    rotation=True,
    viscous=True,
    branch=None,
) -> tuple[np.ndarray, float]:
    """(stiffness rows of `solid.linear.gershgorin_rows`, damping-rate bound [1/s]).

    What `stable_time_step` needs from the bonds; a caller that adds a changing per-particle
    stiffness keeps these and calls `limit_from_parts` (the bond pass costs seconds at 10^5
    particles, the addition microseconds). ``branch (n_bonds, 2)`` [m]: the bonds' branch
    vectors in a periodic cell (`solid.linear.bond_blocks`), None for ``x_j - x_i``.
    """
    rows = gershgorin_rows(particles, bonds, table.kn, table.ks, table.kr, rotation, branch)
    rate = 0.0
    if viscous and table.viscous:
        rate = gershgorin_bound(
            particles, bonds, table.eta_n, table.eta_s, table.eta_r, rotation, branch=branch
        )
    return rows, rate


def limit_from_parts(
    parts, particles: Particles, rotation=True, extra_stiffness=0.0, particle_omega2=None
) -> float:
    """`stable_time_step` from `gershgorin_parts` and the extra stiffness (see there) [s]."""
    rows, rate = parts
    omega2 = max_row_with_extra(rows, particles, rotation, particle_omega2)
    omega2 += extra_stiffness
    return critical_time_step(np.sqrt(omega2), rate)


class GershgorinCache:
    """The bond part of the stable step (`gershgorin_parts`) kept for one bond set and table.

    A cache, not state: `parts` recomputes it whenever the table, the bonds object or the
    viscous switch differ from the ones it was computed for, and `clear` forgets it (the
    owner calls it when masses, constraints or the bond topology change).
    """

    __slots__ = ("_key", "_parts")

    def __init__(self):
        self.clear()

    def clear(self) -> None:
        """Forget the kept rows."""
        self._key = None
        self._parts = None

    def parts(self, particles, bonds, table, rotation, viscous, keep=True, branch=None):
        """`gershgorin_parts` of the arguments, from the cache when they are the same objects.

        ``keep=False`` computes without replacing what is kept (a trial table); ``branch`` as
        in `gershgorin_parts` (not part of the key: the owner clears the cache).
        """
        key = (table, bonds, rotation, viscous)
        if self._key is not None and all(a is b for a, b in zip(self._key, key, strict=True)):
            return self._parts
        parts = gershgorin_parts(particles, bonds, table, rotation, viscous, branch)
        if keep:
            self._key, self._parts = key, parts
        return parts
