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

from .linear import gershgorin_bound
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
    omega2 = gershgorin_bound(
        particles, bonds, table.kn, table.ks, table.kr, rotation, extra=particle_omega2
    )
    omega2 += extra_stiffness
    rate = 0.0
    if viscous and table.viscous:
        rate = gershgorin_bound(particles, bonds, table.eta_n, table.eta_s, table.eta_r, rotation)
    return critical_time_step(np.sqrt(omega2), rate)
