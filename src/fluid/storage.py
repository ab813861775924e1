"""Pore fluids (compressible liquid, ideal gas) and the lumped nodal pore volume.

Storage law of the fluid (docs/design.md, fluid; seed eq. 25, Biot coefficient 1, incompressible
grains): ``dp = -B [Q dt / V + dV / V]`` with ``Q`` the net outflow [m^3/s], ``V`` the nodal pore
volume [m^3] (``dV > 0`` in extension) and ``B = rho dp/drho`` the fluid bulk modulus [Pa]. It is
integrated in mass form: each node holds the fluid mass ``rho(p) V`` and the schemes move mass
between nodes, so the balance closes to round-off; the equation of state gives ``p`` back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from particle_lattice.geometry.mesh import TriangleMesh

from . import _kernels

__all__ = ["IdealGas", "Liquid", "pore_volume"]


@dataclass(frozen=True)
class Liquid:
    """Compressible liquid with a constant bulk modulus (linearised density).

    ``rho(p) = density [1 + (p - reference_pressure) / bulk_modulus]``, so ``B`` is constant to
    first order in ``(p - p_ref) / B`` and the scheme is linear in ``p``.

    Parameters
    ----------
    bulk_modulus : float
        ``B`` [Pa], > 0 (water: 2.2e9).
    viscosity : float
        Dynamic viscosity ``mu`` [Pa s], > 0 (water: 1e-3).
    density : float
        Density at the reference pressure [kg/m^3], > 0.
    reference_pressure : float
        ``p_ref`` [Pa], finite.
    """

    bulk_modulus: float
    viscosity: float = 1.0e-3
    density: float = 1000.0
    reference_pressure: float = 0.0

    kind = _kernels.LIQUID
    gamma = 1.0

    def __post_init__(self):
        _positive("bulk_modulus", self.bulk_modulus, "[Pa]")
        _positive("viscosity", self.viscosity, "[Pa s]")
        _positive("density", self.density, "[kg/m^3]")
        if not np.isfinite(self.reference_pressure):
            raise ValueError(
                f"reference_pressure must be finite [Pa], got {self.reference_pressure!r}"
            )

    def relative_density(self, pressure):
        """``rho / density`` at ``pressure`` [Pa]."""
        return (
            1.0
            + (np.asarray(pressure, dtype=np.float64) - self.reference_pressure) / self.bulk_modulus
        )

    def pressure_at(self, relative_density):
        """Pressure [Pa] at ``rho / density``."""
        return self.reference_pressure + self.bulk_modulus * (np.asarray(relative_density) - 1.0)

    def bulk_modulus_at(self, pressure):
        """``B`` [Pa] (constant)."""
        return np.full_like(np.asarray(pressure, dtype=np.float64), self.bulk_modulus)

    def check_pressure(self, name, pressure) -> None:
        """Refuse a pressure at which the linearised density is not positive."""
        p = np.asarray(pressure, dtype=np.float64)
        low = self.reference_pressure - self.bulk_modulus
        if not np.all(np.isfinite(p)) or np.any(p <= low):
            raise ValueError(
                f"{name} must be finite and > p_ref - B = {low:g} [Pa], got min {np.min(p)!r}"
            )

    @property
    def _eos(self):
        return (self.kind, float(self.bulk_modulus), float(self.reference_pressure), 1.0)


@dataclass(frozen=True)
class IdealGas:
    """Ideal gas, isothermal (``gamma = 1``) or adiabatic (``gamma = c_p / c_v``).

    ``rho(p) = density (p / reference_pressure)**(1 / gamma)``, bulk modulus ``B = gamma p``.

    Parameters
    ----------
    viscosity : float
        Dynamic viscosity [Pa s], > 0 (air: 1.8e-5).
    gamma : float
        Polytropic exponent, in [1, 5/3] (1: isothermal; 1.4: adiabatic air).
    density : float
        Density at the reference pressure [kg/m^3], > 0 (air at 1e5 Pa, 15 C: 1.2).
    reference_pressure : float
        [Pa], > 0.
    """

    viscosity: float = 1.8e-5
    gamma: float = 1.0
    density: float = 1.2
    reference_pressure: float = 1.0e5

    kind = _kernels.GAS

    def __post_init__(self):
        _positive("viscosity", self.viscosity, "[Pa s]")
        _positive("density", self.density, "[kg/m^3]")
        _positive("reference_pressure", self.reference_pressure, "[Pa]")
        if not (np.isfinite(self.gamma) and 1.0 <= self.gamma <= 5.0 / 3.0):
            raise ValueError(f"gamma must be in [1, 5/3], got {self.gamma!r}")

    @property
    def bulk_modulus(self) -> float:
        """Bulk modulus at the reference pressure, ``gamma p_ref`` [Pa]."""
        return self.gamma * self.reference_pressure

    def relative_density(self, pressure):
        """``rho / density`` at ``pressure`` [Pa]."""
        return (np.asarray(pressure, dtype=np.float64) / self.reference_pressure) ** (
            1.0 / self.gamma
        )

    def pressure_at(self, relative_density):
        """Pressure [Pa] at ``rho / density``."""
        return self.reference_pressure * np.asarray(relative_density) ** self.gamma

    def bulk_modulus_at(self, pressure):
        """``B = gamma p`` [Pa]."""
        return self.gamma * np.asarray(pressure, dtype=np.float64)

    def check_pressure(self, name, pressure) -> None:
        """Refuse a non-positive gas pressure."""
        p = np.asarray(pressure, dtype=np.float64)
        if not np.all(np.isfinite(p)) or np.any(p <= 0):
            raise ValueError(f"{name} must be finite and > 0 [Pa] for a gas, got min {np.min(p)!r}")

    @property
    def _eos(self):
        return (
            self.kind,
            float(self.reference_pressure),
            float(self.reference_pressure),
            float(self.gamma),
        )


def pore_volume(mesh: TriangleMesh, porosity, thickness: float = 1.0) -> np.ndarray:
    """Lumped nodal pore volume: a third of each adjacent triangle's area times porosity times t.

    Parameters
    ----------
    mesh : TriangleMesh
    porosity : float or array_like, shape (n_triangles,)
        Porosity of each triangle [-], in (0, 1].
    thickness : float
        Out-of-plane thickness [m], > 0.

    Returns
    -------
    ndarray, shape (n_nodes,)
        ``V_a = t sum_T phi_T A_T / 3`` [m^3]; zero for nodes in no triangle.
    """
    phi = np.asarray(porosity, dtype=np.float64)
    if phi.ndim == 0:
        phi = np.full(mesh.n_triangles, float(phi))
    if phi.shape != (mesh.n_triangles,):
        raise ValueError(
            f"porosity must be a scalar or have shape ({mesh.n_triangles},), got {phi.shape}"
        )
    if not np.all((phi > 0) & (phi <= 1)):
        bad = phi[~((phi > 0) & (phi <= 1))][0]
        raise ValueError(f"porosity must be in (0, 1], got {bad!r}")
    _positive("thickness", thickness, "[m]")
    w = np.repeat(phi * mesh.triangle_areas / 3.0, 3)
    return float(thickness) * np.bincount(mesh.triangles.ravel(), weights=w, minlength=mesh.n_nodes)


def _positive(name, value, unit):
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
