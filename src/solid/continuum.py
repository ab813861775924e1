"""Continuum relations of regular bonded-particle lattices (docs/design.md, continuum relations).

This module owns the closed-form link between the micro parameters of a regular lattice of
equal bonded disks (bond springs ``Kn, Ks, Kr`` [N/m], radius, thickness, particle density) and
the continuum it represents: elastic constants in the plane-stress and the plane-strain
reading, mass per volume, long-wave speeds and the rotational optical frequency; the inverse
from the figures a user sets (E, nu, density, strengths) to micro parameters; and the discrete
Bloch dispersion relation of the lattice with rotations. It imports numpy only, holds no
state, and returns frozen dataclasses and numpy arrays. Units SI.

Bond model (docs/design.md, bonds, linearised, equal disks of radius ``r``, spacing ``d = 2 r``,
lever arms ``a_i = a_j = d/2``). Per bond, with ``n`` the unit vector from i to j and ``s = (-n_y,
n_x)``::

    delta = u_j - u_i - (d/2) (theta_i + theta_j) s
    energy = 1/2 Kn (delta . n)^2 + 1/2 Ks (delta . s)^2 + 1/2 Kr d^2 (theta_j - theta_i)^2

The moduli are the 2D stiffness of the sheet divided by its thickness ``t``: stresses [Pa]
are force per length divided by ``t``. Which 3D reading (plane stress: thin sheet,
``sigma_zz = 0``; plane strain: thick body, ``eps_zz = 0``) a Young's modulus or Poisson
ratio refers to is said at every figure; the 2D constants ``c11, c12, c66``, the mass per
volume and the wave speeds do not depend on the reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LatticeModuli",
    "MicroParameters",
    "bond_stiffness_matrix",
    "square_dispersion",
    "square_dynamical_matrix",
    "square_lattice_moduli",
    "square_micro_parameters",
    "triangular_dispersion",
    "triangular_dynamical_matrix",
    "triangular_lattice_moduli",
    "triangular_micro_parameters",
]

_SQRT3 = math.sqrt(3.0)
_READINGS = ("plane_stress", "plane_strain")

# Unit bond directions counted once per particle (the other half of each particle's bonds are
# the same bonds seen from the neighbour).
_TRIANGULAR_DIRECTIONS = np.array([[1.0, 0.0], [0.5, 0.5 * _SQRT3], [-0.5, 0.5 * _SQRT3]])
_SQUARE_DIRECTIONS = np.array([[1.0, 0.0], [0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# validation helpers


def _check_finite(name: str, value) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} must be a finite number")
    return value


def _check_positive(name: str, value, unit: str) -> float:
    value = _check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} = {value!r} {unit} must be > 0")
    return value


def _check_non_negative(name: str, value, unit: str) -> float:
    value = _check_finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name} = {value!r} {unit} must be >= 0")
    return value


def _check_reading(reading: str) -> str:
    if reading not in _READINGS:
        raise ValueError(f"reading = {reading!r} must be one of {_READINGS}")
    return reading


def _check_friction_angle(friction_angle_deg) -> float:
    phi = _check_finite("friction_angle_deg", friction_angle_deg)
    if not 0.0 <= phi < 90.0:
        raise ValueError(f"friction_angle_deg = {phi!r} [deg] must lie in [0, 90)")
    return phi


# --------------------------------------------------------------------------------------------
# forward: micro parameters -> continuum


@dataclass(frozen=True)
class LatticeModuli:
    """Effective continuum of a regular bonded lattice of equal disks.

    The 2D stiffness of the sheet, per unit thickness, in Voigt form with engineering shear:
    ``sigma_xx = c11 eps_xx + c12 eps_yy``, ``sigma_yy = c12 eps_xx + c11 eps_yy``,
    ``sigma_xy = 2 c66 eps_xy`` (cubic symmetry; isotropic when ``2 c66 = c11 - c12``, which
    holds for the triangular lattice always and for the square lattice only when ``Ks = Kn``).

    Attributes
    ----------
    lattice : str
        ``"triangular"`` or ``"square"``.
    c11, c12, c66 : float
        2D stiffness constants of the sheet divided by its thickness [Pa]. Independent of the
        reading.
    young_plane_stress, poisson_plane_stress : float
        Young's modulus [Pa] and Poisson ratio [-] along a lattice axis, reading the sheet as
        plane stress (``sigma_zz = 0``): ``E = (c11^2 - c12^2)/c11``, ``nu = c12/c11``.
    young_plane_strain, poisson_plane_strain : float
        The same in the plane-strain reading (``eps_zz = 0``; out-of-plane constants of the
        cubic 3D material taken equal to the in-plane ones): ``nu = c12/(c11 + c12)``,
        ``E = (c11 - c12)(c11 + 2 c12)/(c11 + c12)``.
    effective_density : float
        Mass per volume of the lattice, ``m / (A_cell t)`` [kg/m^3] (not the particle
        density: the disks do not fill the cell).
    p_wave_speed, s_wave_speed : float
        Long-wave (wavelength >> spacing) P and S speeds along a lattice axis [m/s],
        ``sqrt(c11/rho_eff)`` and ``sqrt(c66/rho_eff)``; for the triangular lattice they are
        the same in every direction. Independent of the reading.
    rotational_frequency : float
        Angular frequency of the rotational optical mode at zero wavenumber [rad/s]:
        ``sqrt(24 Ks/m)`` (triangular) or ``sqrt(16 Ks/m)`` (square), with ``I = m d^2/8``.
    cell_area : float
        Area per particle [m^2]: ``sqrt(3)/2 d^2`` (triangular) or ``d^2`` (square).
    """

    lattice: str
    c11: float
    c12: float
    c66: float
    young_plane_stress: float
    poisson_plane_stress: float
    young_plane_strain: float
    poisson_plane_strain: float
    effective_density: float
    p_wave_speed: float
    s_wave_speed: float
    rotational_frequency: float
    cell_area: float

    @property
    def lam(self) -> float:
        """First Lamé constant of the 2D sheet, ``c12`` [Pa] (isotropic only if `isotropic`)."""
        return self.c12

    @property
    def mu(self) -> float:
        """Shear modulus of the 2D sheet, ``c66`` [Pa] (the same in both readings)."""
        return self.c66

    @property
    def isotropic(self) -> bool:
        """Whether the small-strain response is isotropic (``2 c66 = c11 - c12``)."""
        return abs(2.0 * self.c66 - (self.c11 - self.c12)) <= 1e-12 * self.c11


def _young_poisson(c11: float, c12: float) -> tuple[float, float, float, float]:
    """(E, nu) in plane stress, then in plane strain, along an axis of a cubic 2D stiffness."""
    e_ps = (c11 - c12) * (c11 + c12) / c11
    nu_ps = c12 / c11
    e_pe = (c11 - c12) * (c11 + 2.0 * c12) / (c11 + c12)
    nu_pe = c12 / (c11 + c12)
    return e_ps, nu_ps, e_pe, nu_pe


def _forward(lattice, c11, c12, c66, cell_area, radius, thickness, density, omega_rot_sq):
    e_ps, nu_ps, e_pe, nu_pe = _young_poisson(c11, c12)
    mass = density * math.pi * radius**2 * thickness
    rho_eff = mass / (cell_area * thickness)
    return LatticeModuli(
        lattice=lattice,
        c11=c11,
        c12=c12,
        c66=c66,
        young_plane_stress=e_ps,
        poisson_plane_stress=nu_ps,
        young_plane_strain=e_pe,
        poisson_plane_strain=nu_pe,
        effective_density=rho_eff,
        p_wave_speed=math.sqrt(c11 / rho_eff),
        s_wave_speed=math.sqrt(c66 / rho_eff),
        rotational_frequency=math.sqrt(omega_rot_sq / mass),
        cell_area=cell_area,
    )


def _check_springs(kn, ks, kr, radius, thickness, density):
    return (
        _check_positive("kn", kn, "[N/m]"),
        _check_non_negative("ks", ks, "[N/m]"),
        _check_non_negative("kr", kr, "[N/m]"),
        _check_positive("radius", radius, "[m]"),
        _check_positive("thickness", thickness, "[m]"),
        _check_positive("density", density, "[kg/m^3]"),
    )


def triangular_lattice_moduli(
    kn: float, ks: float, kr: float, radius: float, thickness: float, density: float
) -> LatticeModuli:
    """Closed-form continuum of the triangular lattice of equal bonded disks.

    Homogenising the bond forces under an affine strain (``theta = 0`` is then equilibrium by
    the lattice symmetry) gives an isotropic sheet with 2D Lamé constants::

        lambda = sqrt(3)/(4 t) (Kn - Ks),   mu = sqrt(3)/(4 t) (Kn + Ks)

    Plane-stress reading: ``nu = (Kn - Ks)/(3 Kn + Ks)`` (<= 1/3),
    ``E = (2 sqrt(3)/t) Kn (Kn + Ks)/(3 Kn + Ks)``. Plane-strain reading:
    ``nu = (Kn - Ks)/(4 Kn)`` (<= 1/4), ``E = mu (3 lambda + 2 mu)/(lambda + mu)``.
    ``Kr`` does not enter the affine moduli (only waves and curvature).

    Parameters
    ----------
    kn : float
        Normal bond stiffness [N/m] (> 0).
    ks : float
        Shear bond stiffness [N/m] (>= 0).
    kr : float
        Rotational bond stiffness [N/m] (>= 0; the bond moment is ``d^2 Kr`` times the
        relative rotation). Checked, but it does not enter the result.
    radius : float
        Disk radius ``r`` [m] (> 0); the spacing is ``d = 2 r``.
    thickness : float
        Sheet thickness ``t`` [m] (> 0).
    density : float
        Particle (solid) density ``rho_s`` [kg/m^3] (> 0), ``m = rho_s pi r^2 t``.

    Returns
    -------
    LatticeModuli
        ``c11 = lambda + 2 mu``, ``c12 = lambda``, ``c66 = mu``; both readings;
        ``rho_eff = m/(A_cell t) = pi/(2 sqrt(3)) rho_s``; ``c_p = sqrt((lambda + 2 mu)/rho_eff)``,
        ``c_s = sqrt(mu/rho_eff)``; rotational frequency ``sqrt(24 Ks/m)``.
    """
    kn, ks, kr, radius, thickness, density = _check_springs(kn, ks, kr, radius, thickness, density)
    d = 2.0 * radius
    factor = _SQRT3 / (4.0 * thickness)
    lam = factor * (kn - ks)
    mu = factor * (kn + ks)
    return _forward(
        "triangular",
        lam + 2.0 * mu,
        lam,
        mu,
        0.5 * _SQRT3 * d**2,
        radius,
        thickness,
        density,
        24.0 * ks,
    )


def square_lattice_moduli(
    kn: float, ks: float, kr: float, radius: float, thickness: float, density: float
) -> LatticeModuli:
    """Closed-form continuum of the square lattice of equal disks, nearest-neighbour bonds.

    ``c11 = Kn/t``, ``c12 = 0``, ``c66 = Ks/(2 t)`` (cubic; isotropic only when ``Ks = Kn``).
    Because ``c12 = 0`` both readings give the same figures along a lattice axis:
    ``E = Kn/t`` and ``nu = 0`` in plane stress and in plane strain. The shear modulus
    ``c66`` is independent of ``E``. ``Kr`` does not enter the affine moduli.

    Parameters
    ----------
    kn, ks, kr : float
        Normal (> 0), shear (>= 0) and rotational (>= 0) bond stiffness [N/m].
    radius : float
        Disk radius ``r`` [m] (> 0); the spacing is ``d = 2 r``.
    thickness : float
        Sheet thickness ``t`` [m] (> 0).
    density : float
        Particle (solid) density ``rho_s`` [kg/m^3] (> 0).

    Returns
    -------
    LatticeModuli
        ``rho_eff = m/(d^2 t) = pi/4 rho_s``; axis speeds ``c_p = sqrt(c11/rho_eff)``,
        ``c_s = sqrt(c66/rho_eff)``; rotational frequency ``sqrt(16 Ks/m)``.
    """
    kn, ks, kr, radius, thickness, density = _check_springs(kn, ks, kr, radius, thickness, density)
    d = 2.0 * radius
    return _forward(
        "square",
        kn / thickness,
        0.0,
        ks / (2.0 * thickness),
        d**2,
        radius,
        thickness,
        density,
        16.0 * ks,
    )


# --------------------------------------------------------------------------------------------
# inverse: continuum targets -> micro parameters


@dataclass(frozen=True)
class MicroParameters:
    """Micro parameters of a regular lattice that represent given continuum targets.

    Attributes
    ----------
    kn, ks, kr : float
        Normal, shear and rotational bond stiffness [N/m].
    tensile_force : float
        Bond tensile strength ``f_T`` [N] = tensile strength [Pa] times ``d t``.
    cohesion_force : float
        Bond cohesion ``C`` [N] = cohesion [Pa] times ``d t``.
    tan_friction : float
        ``tan(phi)`` of the bond's Coulomb criterion [-].
    particle_density : float
        Particle (solid) density ``rho_s`` [kg/m^3] for which the lattice's mass per volume
        equals the target density.
    radius, thickness : float
        Disk radius and sheet thickness [m], as given.
    lattice : str
        ``"triangular"`` or ``"square"``.
    reading : str
        ``"plane_stress"`` or ``"plane_strain"``: how the target E and nu were read.
    """

    kn: float
    ks: float
    kr: float
    tensile_force: float
    cohesion_force: float
    tan_friction: float
    particle_density: float
    radius: float
    thickness: float
    lattice: str
    reading: str

    @property
    def mass(self) -> float:
        """Particle mass ``rho_s pi r^2 t`` [kg]."""
        return self.particle_density * math.pi * self.radius**2 * self.thickness

    @property
    def inertia(self) -> float:
        """Particle moment of inertia ``m d^2/8`` with ``d = 2 r`` [kg m^2]."""
        return self.mass * (2.0 * self.radius) ** 2 / 8.0


def _check_targets(
    young,
    density,
    tensile_strength,
    cohesion,
    friction_angle_deg,
    radius,
    thickness,
    reading,
    rotational_stiffness_ratio,
):
    return (
        _check_positive("young", young, "[Pa]"),
        _check_positive("density", density, "[kg/m^3]"),
        _check_non_negative("tensile_strength", tensile_strength, "[Pa]"),
        _check_non_negative("cohesion", cohesion, "[Pa]"),
        _check_friction_angle(friction_angle_deg),
        _check_positive("radius", radius, "[m]"),
        _check_positive("thickness", thickness, "[m]"),
        _check_reading(reading),
        _check_non_negative("rotational_stiffness_ratio", rotational_stiffness_ratio, "[-]"),
    )


def triangular_micro_parameters(
    young: float,
    poisson: float,
    density: float,
    tensile_strength: float,
    cohesion: float,
    friction_angle_deg: float,
    radius: float,
    thickness: float,
    reading: str = "plane_stress",
    rotational_stiffness_ratio: float = 1.0,
) -> MicroParameters:
    """Micro parameters of a triangular lattice that reproduce given continuum targets.

    Inverts `triangular_lattice_moduli` exactly. Plane-stress reading::

        Kn = E t / (sqrt(3) (1 - nu)),            Ks = Kn (1 - 3 nu)/(1 + nu)

    (reachable for ``-1 < nu <= 1/3``); plane-strain reading::

        Kn = E t / (sqrt(3) (1 + nu)(1 - 2 nu)),  Ks = Kn (1 - 4 nu)

    (reachable for ``-1 < nu <= 1/4``). ``nu = 1/3`` (1/4) gives ``Ks = 0``.
    ``Kr = rotational_stiffness_ratio * Ks`` (default ``Kr = Ks``): ``Kr`` does not enter the
    affine moduli, only the dispersion at short wavelengths and the response to curvature.
    Bond strengths are the continuum strengths times the bond's nominal cross-section ``d t``
    (``d = 2 r``): ``f_T = tensile_strength d t``, ``C = cohesion d t``. This is a nominal
    conversion; the macroscopic strength of the lattice follows from the bond network and is
    to be measured, not assumed equal to the input.

    Parameters
    ----------
    young : float
        Target Young's modulus [Pa] (> 0), in the given reading.
    poisson : float
        Target Poisson ratio [-], in the given reading.
    density : float
        Target mass per volume of the continuum [kg/m^3] (> 0). The returned particle density
        is ``density * A_cell / (pi r^2) = 2 sqrt(3)/pi density`` so that the lattice carries
        this mass per volume (and the wave speeds come out right).
    tensile_strength : float
        Continuum tensile strength [Pa] (>= 0).
    cohesion : float
        Continuum cohesion [Pa] (>= 0).
    friction_angle_deg : float
        Friction angle ``phi`` [deg] in [0, 90).
    radius : float
        Disk radius [m] (> 0).
    thickness : float
        Sheet thickness [m] (> 0).
    reading : {"plane_stress", "plane_strain"}
        How ``young`` and ``poisson`` are read.
    rotational_stiffness_ratio : float
        ``Kr / Ks`` [-] (>= 0), default 1.

    Returns
    -------
    MicroParameters

    Raises
    ------
    ValueError
        Naming the value and the reachable range when a target cannot be reached
        (``nu > 1/3`` in plane stress, ``nu > 1/4`` in plane strain, ``nu <= -1``), or when a
        value is non-positive or non-finite where it must be positive.
    """
    (young, density, tensile_strength, cohesion, phi, radius, thickness, reading, ratio) = (
        _check_targets(
            young,
            density,
            tensile_strength,
            cohesion,
            friction_angle_deg,
            radius,
            thickness,
            reading,
            rotational_stiffness_ratio,
        )
    )
    nu = _check_finite("poisson", poisson)
    upper, upper_text = (1.0 / 3.0, "1/3") if reading == "plane_stress" else (0.25, "1/4")
    if not -1.0 < nu <= upper:
        raise ValueError(
            f"poisson = {nu!r} is not reachable by the triangular lattice with pair bonds in "
            f"the {reading.replace('_', '-')} reading: the reachable range is "
            f"-1 < poisson <= {upper_text}"
        )
    if reading == "plane_stress":
        kn = young * thickness / (_SQRT3 * (1.0 - nu))
        ks = young * thickness * (1.0 - 3.0 * nu) / (_SQRT3 * (1.0 - nu * nu))
    else:
        denominator = _SQRT3 * (1.0 + nu) * (1.0 - 2.0 * nu)
        kn = young * thickness / denominator
        ks = young * thickness * (1.0 - 4.0 * nu) / denominator
    ks = max(ks, 0.0)  # round-off at the end of the range
    d = 2.0 * radius
    cell_area = 0.5 * _SQRT3 * d**2
    return MicroParameters(
        kn=kn,
        ks=ks,
        kr=ratio * ks,
        tensile_force=tensile_strength * d * thickness,
        cohesion_force=cohesion * d * thickness,
        tan_friction=math.tan(math.radians(phi)),
        particle_density=density * cell_area / (math.pi * radius**2),
        radius=radius,
        thickness=thickness,
        lattice="triangular",
        reading=reading,
    )


def square_micro_parameters(
    young: float,
    poisson: float,
    density: float,
    tensile_strength: float,
    cohesion: float,
    friction_angle_deg: float,
    radius: float,
    thickness: float,
    reading: str = "plane_stress",
    shear_modulus: float | None = None,
    rotational_stiffness_ratio: float = 1.0,
) -> MicroParameters:
    """Micro parameters of a square lattice (nearest-neighbour bonds) for given targets.

    The square lattice has ``c12 = 0``, so its Poisson ratio is 0 in both readings and
    ``E = Kn/t`` along the axes: ``Kn = E t``. ``poisson`` must be 0; any other value is
    refused. The shear modulus ``c66 = Ks/(2 t)`` is independent of ``E``: by default
    ``Ks = Kn``, which makes the lattice isotropic (``c66 = E/2 = E/(2 (1 + 0))``); give
    ``shear_modulus`` to set ``Ks = 2 t G`` instead (anisotropic unless ``G = E/2``).
    ``Kr = rotational_stiffness_ratio * Ks``; bond strengths are the continuum strengths
    times ``d t`` as in `triangular_micro_parameters`.

    Parameters
    ----------
    young : float
        Target Young's modulus along the lattice axes [Pa] (> 0), either reading.
    poisson : float
        Target Poisson ratio [-]; must be 0.
    density : float
        Target mass per volume [kg/m^3] (> 0); the particle density returned is
        ``4/pi density``.
    tensile_strength, cohesion : float
        Continuum tensile strength and cohesion [Pa] (>= 0).
    friction_angle_deg : float
        Friction angle [deg] in [0, 90).
    radius, thickness : float
        Disk radius and sheet thickness [m] (> 0).
    reading : {"plane_stress", "plane_strain"}
        Recorded; both readings give the same figures for this lattice.
    shear_modulus : float or None
        Target shear modulus ``c66`` [Pa] (> 0), or None for the isotropic choice ``Ks = Kn``.
    rotational_stiffness_ratio : float
        ``Kr / Ks`` [-] (>= 0), default 1.

    Returns
    -------
    MicroParameters

    Raises
    ------
    ValueError
        If ``poisson`` is not 0 (naming it), or a value is out of range.
    """
    (young, density, tensile_strength, cohesion, phi, radius, thickness, reading, ratio) = (
        _check_targets(
            young,
            density,
            tensile_strength,
            cohesion,
            friction_angle_deg,
            radius,
            thickness,
            reading,
            rotational_stiffness_ratio,
        )
    )
    nu = _check_finite("poisson", poisson)
    if abs(nu) > 1e-12:
        raise ValueError(
            f"poisson = {nu!r} is not reachable by the square lattice with nearest-neighbour "
            f"bonds: its Poisson ratio is 0 in both readings (reachable range: poisson = 0); "
            f"use the triangular lattice for -1 < poisson <= 1/3"
        )
    kn = young * thickness
    if shear_modulus is None:
        ks = kn
    else:
        ks = 2.0 * thickness * _check_positive("shear_modulus", shear_modulus, "[Pa]")
    d = 2.0 * radius
    return MicroParameters(
        kn=kn,
        ks=ks,
        kr=ratio * ks,
        tensile_force=tensile_strength * d * thickness,
        cohesion_force=cohesion * d * thickness,
        tan_friction=math.tan(math.radians(phi)),
        particle_density=density * d**2 / (math.pi * radius**2),
        radius=radius,
        thickness=thickness,
        lattice="square",
        reading=reading,
    )


# --------------------------------------------------------------------------------------------
# discrete dispersion relation


def bond_stiffness_matrix(kn: float, ks: float, kr: float, spacing: float, normal) -> np.ndarray:
    """Stiffness matrix of one linearised bond between equal disks.

    DOF order ``(u_ix, u_iy, theta_i, u_jx, u_jy, theta_j)``; the energy of the bond is
    ``1/2 q^T K q`` with the bond energy of the module docstring (lever arms ``d/2``).

    Parameters
    ----------
    kn, ks, kr : float
        Normal, shear and rotational bond stiffness [N/m].
    spacing : float
        Centre distance ``d`` [m].
    normal : array_like, shape (2,)
        Unit vector from i to j.

    Returns
    -------
    numpy.ndarray, shape (6, 6)
        Symmetric stiffness [N/m, N/rad, N m/rad in the respective blocks].
    """
    n = np.asarray(normal, dtype=float)
    s = np.array([-n[1], n[0]])
    half = 0.5 * spacing
    b_normal = np.array([-n[0], -n[1], 0.0, n[0], n[1], 0.0])
    b_shear = np.array([-s[0], -s[1], -half, s[0], s[1], -half])
    b_rot = np.array([0.0, 0.0, -spacing, 0.0, 0.0, spacing])
    return (
        kn * np.outer(b_normal, b_normal)
        + ks * np.outer(b_shear, b_shear)
        + kr * np.outer(b_rot, b_rot)
    )


def _dynamical_matrix(k_vectors, directions, kn, ks, kr, radius, mass, inertia):
    kn = _check_non_negative("kn", kn, "[N/m]")
    ks = _check_non_negative("ks", ks, "[N/m]")
    kr = _check_non_negative("kr", kr, "[N/m]")
    radius = _check_positive("radius", radius, "[m]")
    mass = _check_positive("mass", mass, "[kg]")
    d = 2.0 * radius
    inertia = mass * d**2 / 8.0 if inertia is None else inertia
    inertia = _check_positive("inertia", inertia, "[kg m^2]")
    k = np.asarray(k_vectors, dtype=float)
    if k.ndim == 0 or k.shape[-1] != 2:
        raise ValueError(f"k_vectors must have shape (n_k, 2) or (2,), got {k.shape}")
    k = k.reshape(-1, 2)
    phi = np.zeros((k.shape[0], 3, 3), dtype=complex)
    for n in directions:
        kb = bond_stiffness_matrix(kn, ks, kr, d, n)
        k_ii, k_ij, k_ji, k_jj = kb[:3, :3], kb[:3, 3:], kb[3:, :3], kb[3:, 3:]
        phase = np.exp(1j * d * (k @ n))[:, None, None]
        phi += (k_ii + k_jj)[None] + phase * k_ij[None] + np.conj(phase) * k_ji[None]
    scale = 1.0 / np.sqrt(np.array([mass, mass, inertia]))
    return phi * scale[None, :, None] * scale[None, None, :]


def _frequencies(dyn: np.ndarray) -> np.ndarray:
    omega_sq = np.linalg.eigvalsh(dyn)
    # the matrix is positive semi-definite for non-negative springs: only round-off is < 0
    return np.sqrt(np.clip(omega_sq, 0.0, None))


def triangular_dynamical_matrix(k_vectors, kn, ks, kr, radius, mass, inertia=None) -> np.ndarray:
    """Bloch dynamical matrix of the triangular lattice with rotations.

    For DOFs ``(u_x, u_y, theta)`` scaled by ``sqrt(M)``, ``M = diag(m, m, I)``::

        D(k) = M^-1/2 [ sum_{3 bond directions n} K_ii + K_jj + K_ij e^{i k.d n}
                        + K_ji e^{-i k.d n} ] M^-1/2

    with ``K`` the 6x6 `bond_stiffness_matrix`. Its eigenvalues are ``omega^2``.

    Parameters
    ----------
    k_vectors : array_like, shape (n_k, 2) or (2,)
        Wave vectors [rad/m]; bonds lie along 0, 60 and 120 degrees from x.
    kn, ks, kr : float
        Normal, shear and rotational bond stiffness [N/m] (>= 0).
    radius : float
        Disk radius [m]; spacing ``d = 2 r``.
    mass : float
        Particle mass [kg].
    inertia : float or None
        Particle moment of inertia [kg m^2]; None for ``m d^2/8``.

    Returns
    -------
    numpy.ndarray, shape (n_k, 3, 3), complex
        Hermitian dynamical matrices [rad^2/s^2].
    """
    return _dynamical_matrix(k_vectors, _TRIANGULAR_DIRECTIONS, kn, ks, kr, radius, mass, inertia)


def square_dynamical_matrix(k_vectors, kn, ks, kr, radius, mass, inertia=None) -> np.ndarray:
    """Bloch dynamical matrix of the square lattice (bonds along x and y) with rotations.

    Same construction and parameters as `triangular_dynamical_matrix`, with two bond
    directions per particle.

    Returns
    -------
    numpy.ndarray, shape (n_k, 3, 3), complex
        Hermitian dynamical matrices [rad^2/s^2].
    """
    return _dynamical_matrix(k_vectors, _SQUARE_DIRECTIONS, kn, ks, kr, radius, mass, inertia)


def triangular_dispersion(k_vectors, kn, ks, kr, radius, mass, inertia=None) -> np.ndarray:
    """Discrete dispersion relation of the triangular lattice with rotations.

    Long-wave limit: the two acoustic branches have slopes ``c_s`` and ``c_p`` of
    `triangular_lattice_moduli` (in every direction); the optical (rotational) branch starts at
    ``omega^2 = 24 Ks/m`` for ``I = m d^2/8``. At the zone corner ``k = (4 pi/(3 d), 0)``
    the modes decouple: ``omega^2 = 9 (Kn + Ks)/(2 m)`` (twice, translational) and
    ``omega^2 = (72 Kr + 6 Ks)/m`` (rotational), which exceeds ``24 Ks/m`` once
    ``Kr > Ks/4``: with ``Kr > 0`` the top of the spectrum is usually there, not at ``k = 0``.

    Parameters
    ----------
    k_vectors : array_like, shape (n_k, 2) or (2,)
        Wave vectors [rad/m].
    kn, ks, kr : float
        Normal, shear and rotational bond stiffness [N/m] (>= 0).
    radius : float
        Disk radius [m].
    mass : float
        Particle mass [kg].
    inertia : float or None
        Particle moment of inertia [kg m^2]; None for ``m d^2/8``.

    Returns
    -------
    numpy.ndarray, shape (n_k, 3)
        Angular frequencies [rad/s], ascending per wave vector (branches are sorted, not
        followed through crossings; use `triangular_dynamical_matrix` for mode shapes).
    """
    return _frequencies(triangular_dynamical_matrix(k_vectors, kn, ks, kr, radius, mass, inertia))


def square_dispersion(k_vectors, kn, ks, kr, radius, mass, inertia=None) -> np.ndarray:
    """Discrete dispersion relation of the square lattice with rotations.

    Long-wave limit along an axis: slopes ``c_s = sqrt(c66/rho_eff)`` and
    ``c_p = sqrt(c11/rho_eff)``; the rotational branch starts at ``omega^2 = 16 Ks/m`` for
    ``I = m d^2/8``. At the zone corner ``k = (pi/d, pi/d)``: ``omega^2 = 4 (Kn + Ks)/m``
    (twice, translational) and ``64 Kr/m`` (rotational). Parameters as in
    `triangular_dispersion`.

    Returns
    -------
    numpy.ndarray, shape (n_k, 3)
        Angular frequencies [rad/s], ascending per wave vector.
    """
    return _frequencies(square_dynamical_matrix(k_vectors, kn, ks, kr, radius, mass, inertia))
