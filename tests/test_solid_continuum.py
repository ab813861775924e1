"""Continuum relations of regular lattices against direct numerical computations.

The references here are built from the bond energy alone (docs/design.md, bonds, linearised), with
numpy: a periodic lattice, its rectangular "bond matrix" A such that the energy is 1/2 |A q +
c(E)|^2, a least-squares relaxation of rotations and periodic fluctuations under a macroscopic
strain E (numerical homogenisation), and the eigenvalues of the assembled stiffness (the periodic
eigen-solve that the Bloch dispersion must reproduce).
"""

import math
import re

import numpy as np
import pytest

from particle_lattice.solid.continuum import (
    bond_stiffness_matrix,
    square_dispersion,
    square_lattice_moduli,
    square_micro_parameters,
    triangular_dispersion,
    triangular_lattice_moduli,
    triangular_micro_parameters,
)

RADIUS = 1.5e-3
THICKNESS = 0.02
DENSITY = 2650.0
KN, KS, KR = 2.3e8, 0.7e8, 0.4e8

SQRT3 = math.sqrt(3.0)
TRIANGULAR = {
    "offsets": [(1, 0), (0, 1), (-1, 1)],
    "a1": np.array([1.0, 0.0]),
    "a2": np.array([0.5, 0.5 * SQRT3]),
}
SQUARE = {"offsets": [(1, 0), (0, 1)], "a1": np.array([1.0, 0.0]), "a2": np.array([0.0, 1.0])}


def periodic_bond_system(lattice, nx, ny, kn, ks, kr, radius):
    """Bond matrix of a periodic nx x ny lattice (DOFs u_x, u_y, theta per particle).

    Returns (A, bonds) with bonds a list of (row_start, unit normal): each bond contributes
    rows sqrt(k) * (delta_n, delta_s, d * (theta_j - theta_i)) to A q; the affine strain
    contributes sqrt(k) * (d n.E n, d s.E n, 0) to c(E).
    """
    d = 2.0 * radius
    n_particles = nx * ny
    weights = np.sqrt([kn, ks, kr])
    rows = []
    normals = []
    for iy in range(ny):
        for ix in range(nx):
            p = iy * nx + ix
            for dx, dy in lattice["offsets"]:
                q = ((iy + dy) % ny) * nx + (ix + dx) % nx
                n = dx * lattice["a1"] + dy * lattice["a2"]
                n = n / np.linalg.norm(n)
                s = np.array([-n[1], n[0]])
                block = np.zeros((3, 3 * n_particles))
                block[0, 3 * q : 3 * q + 2] += n
                block[0, 3 * p : 3 * p + 2] -= n
                block[1, 3 * q : 3 * q + 2] += s
                block[1, 3 * p : 3 * p + 2] -= s
                block[1, 3 * p + 2] -= 0.5 * d
                block[1, 3 * q + 2] -= 0.5 * d
                block[2, 3 * q + 2] += d
                block[2, 3 * p + 2] -= d
                rows.append(weights[:, None] * block)
                normals.append(n)
    return np.vstack(rows), np.array(normals)


def affine_term(normals, strain, kn, ks, radius):
    d = 2.0 * radius
    s = np.column_stack([-normals[:, 1], normals[:, 0]])
    en = normals @ strain.T  # rows: E n
    c = np.zeros((normals.shape[0], 3))
    c[:, 0] = math.sqrt(kn) * d * np.einsum("bi,bi->b", normals, en)
    c[:, 1] = math.sqrt(ks) * d * np.einsum("bi,bi->b", s, en)
    return c.ravel()


def homogenise(lattice, cell_area, kn, ks, kr, nx=4, ny=4):
    """Voigt stiffness (eps_xx, eps_yy, gamma_xy) [Pa] from relaxed periodic-cell energies.

    Also returns, for each basis strain, the relaxed/affine energy ratio and the homogenised
    stress computed from the relaxed bond forces.
    """
    a_matrix, normals = periodic_bond_system(lattice, nx, ny, kn, ks, kr, RADIUS)
    volume = nx * ny * cell_area * THICKNESS
    d = 2.0 * RADIUS

    def relaxed(voigt):
        strain = np.array([[voigt[0], 0.5 * voigt[2]], [0.5 * voigt[2], voigt[1]]])
        c = affine_term(normals, strain, kn, ks, RADIUS)
        q, *_ = np.linalg.lstsq(a_matrix, -c, rcond=None)
        residual = a_matrix @ q + c
        energy = 0.5 * residual @ residual
        # bond forces from the relaxed state: F = Kn delta_n n + Ks delta_s s (on particle i)
        r = residual.reshape(-1, 3)
        s = np.column_stack([-normals[:, 1], normals[:, 0]])
        force = (r[:, 0:1] * math.sqrt(kn)) * normals + (r[:, 1:2] * math.sqrt(ks)) * s
        stress = d * np.einsum("bi,bj->ij", normals, force) / volume
        return energy / volume, 0.5 * c @ c / volume, stress

    basis = np.eye(3) * 1e-4
    w = [relaxed(e)[0] for e in basis]
    stiffness = np.zeros((3, 3))
    for a in range(3):
        stiffness[a, a] = 2.0 * w[a] / 1e-8
        for b in range(a + 1, 3):
            w_ab = relaxed(basis[a] + basis[b])[0]
            stiffness[a, b] = stiffness[b, a] = (w_ab - w[a] - w[b]) / 1e-8
    ratios = []
    stresses = []
    for e in basis:
        w_relaxed, w_affine, stress = relaxed(e)
        ratios.append(w_relaxed / w_affine)
        stresses.append(stress)
    return stiffness, np.array(ratios), np.array(stresses)


def closed_form_voigt(moduli):
    return np.array(
        [[moduli.c11, moduli.c12, 0.0], [moduli.c12, moduli.c11, 0.0], [0.0, 0.0, moduli.c66]]
    )


@pytest.mark.parametrize(("kn", "ks"), [(KN, KS), (KN, 0.0), (KN, 3.0 * KN)])
def test_triangular_moduli_match_numerical_homogenisation(kn, ks):
    moduli = triangular_lattice_moduli(kn, ks, KR, RADIUS, THICKNESS, DENSITY)
    stiffness, ratios, stresses = homogenise(TRIANGULAR, moduli.cell_area, kn, ks, KR)
    expected = closed_form_voigt(moduli)
    np.testing.assert_allclose(stiffness, expected, rtol=0, atol=1e-9 * moduli.c11)
    # theta = 0 and no fluctuation is already the equilibrium: relaxation gains nothing
    np.testing.assert_allclose(ratios, 1.0, rtol=1e-9)
    # homogenised stress (1/V) sum d n (x) F equals C : eps, and it is symmetric
    for e, stress in zip(np.eye(3) * 1e-4, stresses, strict=True):
        sigma = expected @ e
        np.testing.assert_allclose(
            [stress[0, 0], stress[1, 1], stress[0, 1], stress[1, 0]],
            [sigma[0], sigma[1], sigma[2], sigma[2]],
            rtol=0,
            atol=1e-9 * moduli.c11 * 1e-4,
        )
    assert moduli.isotropic


@pytest.mark.parametrize(("kn", "ks"), [(KN, KS), (KN, KN)])
def test_square_moduli_match_numerical_homogenisation(kn, ks):
    moduli = square_lattice_moduli(kn, ks, KR, RADIUS, THICKNESS, DENSITY)
    stiffness, ratios, _ = homogenise(SQUARE, moduli.cell_area, kn, ks, KR)
    np.testing.assert_allclose(stiffness, closed_form_voigt(moduli), rtol=0, atol=1e-9 * moduli.c11)
    np.testing.assert_allclose(ratios, 1.0, rtol=1e-9)
    assert moduli.isotropic == (ks == kn)


def test_triangular_closed_forms_in_spring_constants():
    m = triangular_lattice_moduli(KN, KS, KR, RADIUS, THICKNESS, DENSITY)
    t = THICKNESS
    lam = SQRT3 / (4 * t) * (KN - KS)
    mu = SQRT3 / (4 * t) * (KN + KS)
    assert m.lam == pytest.approx(lam, rel=1e-14)
    assert m.mu == pytest.approx(mu, rel=1e-14)
    assert m.poisson_plane_stress == pytest.approx((KN - KS) / (3 * KN + KS), rel=1e-14)
    assert m.young_plane_stress == pytest.approx(
        2 * SQRT3 / t * KN * (KN + KS) / (3 * KN + KS), rel=1e-14
    )
    assert m.poisson_plane_strain == pytest.approx((KN - KS) / (4 * KN), rel=1e-14)
    assert m.young_plane_strain == pytest.approx(mu * (3 * lam + 2 * mu) / (lam + mu), rel=1e-14)
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    rho_eff = mass / (SQRT3 / 2 * (2 * RADIUS) ** 2 * THICKNESS)
    assert m.effective_density == pytest.approx(rho_eff, rel=1e-14)
    assert m.p_wave_speed == pytest.approx(math.sqrt((lam + 2 * mu) / rho_eff), rel=1e-14)
    assert m.s_wave_speed == pytest.approx(math.sqrt(mu / rho_eff), rel=1e-14)
    assert m.rotational_frequency == pytest.approx(math.sqrt(24 * KS / mass), rel=1e-14)


def test_square_closed_forms_in_spring_constants():
    m = square_lattice_moduli(KN, KS, KR, RADIUS, THICKNESS, DENSITY)
    assert (m.c11, m.c12, m.c66) == pytest.approx((KN / THICKNESS, 0.0, KS / (2 * THICKNESS)))
    for young, nu in [
        (m.young_plane_stress, m.poisson_plane_stress),
        (m.young_plane_strain, m.poisson_plane_strain),
    ]:
        assert young == pytest.approx(KN / THICKNESS, rel=1e-14)
        assert nu == 0.0
    assert m.effective_density == pytest.approx(math.pi / 4 * DENSITY, rel=1e-14)


# --------------------------------------------------------------------------------------------
# inverse


@pytest.mark.parametrize(
    ("reading", "poissons"),
    [
        ("plane_stress", [-0.9, -0.3, 0.0, 0.1, 0.25, 0.3, 1.0 / 3.0]),
        ("plane_strain", [-0.9, -0.3, 0.0, 0.1, 0.2, 0.25]),
    ],
)
def test_triangular_inverse_round_trip(reading, poissons):
    young, rho = 63e9, 2700.0
    for nu in poissons:
        p = triangular_micro_parameters(
            young,
            nu,
            rho,
            8e6,
            20e6,
            35.0,
            RADIUS,
            THICKNESS,
            reading=reading,
            rotational_stiffness_ratio=0.5,
        )
        m = triangular_lattice_moduli(p.kn, p.ks, p.kr, p.radius, p.thickness, p.particle_density)
        suffix = reading
        assert getattr(m, f"young_{suffix}") == pytest.approx(young, rel=1e-12)
        assert getattr(m, f"poisson_{suffix}") == pytest.approx(nu, rel=1e-12, abs=1e-12)
        assert m.effective_density == pytest.approx(rho, rel=1e-12)
        assert p.kr == pytest.approx(0.5 * p.ks, rel=1e-15)
        assert p.ks >= 0.0
        d = 2 * RADIUS
        assert p.tensile_force == pytest.approx(8e6 * d * THICKNESS, rel=1e-15)
        assert p.cohesion_force == pytest.approx(20e6 * d * THICKNESS, rel=1e-15)
        assert p.tan_friction == pytest.approx(math.tan(math.radians(35.0)), rel=1e-15)
        assert p.mass == pytest.approx(rho * SQRT3 / 2 * d**2 * THICKNESS, rel=1e-12)
        assert p.inertia == pytest.approx(p.mass * d**2 / 8, rel=1e-15)


def test_triangular_inverse_default_rotational_stiffness_equals_shear():
    p = triangular_micro_parameters(50e9, 0.2, 2600.0, 5e6, 10e6, 30.0, RADIUS, THICKNESS)
    assert p.kr == p.ks
    assert p.reading == "plane_stress"
    assert p.lattice == "triangular"


def test_square_inverse_round_trip():
    young, rho = 40e9, 2500.0
    iso = square_micro_parameters(young, 0.0, rho, 5e6, 10e6, 30.0, RADIUS, THICKNESS)
    m = square_lattice_moduli(iso.kn, iso.ks, iso.kr, RADIUS, THICKNESS, iso.particle_density)
    assert m.young_plane_stress == pytest.approx(young, rel=1e-12)
    assert m.young_plane_strain == pytest.approx(young, rel=1e-12)
    assert m.poisson_plane_stress == 0.0
    assert m.effective_density == pytest.approx(rho, rel=1e-12)
    assert m.isotropic
    aniso = square_micro_parameters(
        young,
        0.0,
        rho,
        5e6,
        10e6,
        30.0,
        RADIUS,
        THICKNESS,
        reading="plane_strain",
        shear_modulus=7e9,
    )
    m = square_lattice_moduli(
        aniso.kn, aniso.ks, aniso.kr, RADIUS, THICKNESS, aniso.particle_density
    )
    assert m.c66 == pytest.approx(7e9, rel=1e-12)
    assert m.young_plane_strain == pytest.approx(young, rel=1e-12)
    assert not m.isotropic


GOOD = {
    "young": 60e9,
    "poisson": 0.2,
    "density": 2700.0,
    "tensile_strength": 5e6,
    "cohesion": 10e6,
    "friction_angle_deg": 30.0,
    "radius": RADIUS,
    "thickness": THICKNESS,
}


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"poisson": 0.34}, "poisson = 0.34 .*plane-stress.*-1 < poisson <= 1/3"),
        (
            {"poisson": 0.26, "reading": "plane_strain"},
            "poisson = 0.26 .*plane-strain.*-1 < poisson <= 1/4",
        ),
        ({"poisson": -1.0}, "poisson = -1.0 .*-1 < poisson <= 1/3"),
        ({"poisson": -1.5, "reading": "plane_strain"}, "poisson = -1.5 .*1/4"),
        ({"young": 0.0}, "young = 0.0 [Pa] must be > 0"),
        ({"young": -3e9}, "young = -3000000000.0 [Pa] must be > 0"),
        ({"density": 0.0}, "density = 0.0 [kg/m^3] must be > 0"),
        ({"radius": -1e-3}, "radius = -0.001 [m] must be > 0"),
        ({"thickness": 0.0}, "thickness = 0.0 [m] must be > 0"),
        ({"tensile_strength": -1.0}, "tensile_strength = -1.0 [Pa] must be >= 0"),
        ({"friction_angle_deg": 90.0}, "friction_angle_deg = 90.0 [deg]"),
        ({"poisson": float("nan")}, "poisson = nan must be a finite number"),
        ({"reading": "plain_stress"}, "reading = 'plain_stress'"),
        ({"rotational_stiffness_ratio": -1.0}, "rotational_stiffness_ratio = -1.0"),
    ],
)
def test_triangular_inverse_refusals_name_the_value(changes, pattern):
    with pytest.raises(ValueError, match=re.escape(pattern).replace(r"\.\*", ".*")):
        triangular_micro_parameters(**{**GOOD, **changes})


def test_square_inverse_refuses_nonzero_poisson():
    with pytest.raises(ValueError, match=r"poisson = 0\.2 .*square.*poisson = 0"):
        square_micro_parameters(**GOOD)
    with pytest.raises(ValueError, match=r"shear_modulus = -1\.0 \[Pa\] must be > 0"):
        square_micro_parameters(**{**GOOD, "poisson": 0.0}, shear_modulus=-1.0)


@pytest.mark.parametrize("function", [triangular_lattice_moduli, square_lattice_moduli])
@pytest.mark.parametrize(
    ("args", "pattern"),
    [
        ((0.0, KS, KR, RADIUS, THICKNESS, DENSITY), r"kn = 0\.0 \[N/m\] must be > 0"),
        ((KN, -1.0, KR, RADIUS, THICKNESS, DENSITY), r"ks = -1\.0 \[N/m\] must be >= 0"),
        ((KN, KS, -1.0, RADIUS, THICKNESS, DENSITY), r"kr = -1\.0 \[N/m\] must be >= 0"),
        ((KN, KS, KR, RADIUS, THICKNESS, 0.0), r"density = 0\.0 \[kg/m\^3\] must be > 0"),
    ],
)
def test_forward_refusals_name_the_value(function, args, pattern):
    with pytest.raises(ValueError, match=pattern):
        function(*args)


# --------------------------------------------------------------------------------------------
# dispersion


def test_bond_stiffness_matrix_gives_the_bond_energy():
    rng = np.random.default_rng(3)
    angle = rng.uniform(0, 2 * np.pi)
    n = np.array([np.cos(angle), np.sin(angle)])
    s = np.array([-n[1], n[0]])
    d = 2 * RADIUS
    k = bond_stiffness_matrix(KN, KS, KR, d, n)
    for _ in range(5):
        q = rng.normal(size=6)
        delta = q[3:5] - q[0:2] - 0.5 * d * (q[2] + q[5]) * s
        energy = 0.5 * (
            KN * (delta @ n) ** 2 + KS * (delta @ s) ** 2 + KR * d**2 * (q[5] - q[2]) ** 2
        )
        assert 0.5 * q @ k @ q == pytest.approx(energy, rel=1e-12)
    # rigid motions cost nothing: translation and rotation about the bond midpoint
    rigid_rotation = np.array(
        [0.5 * d * n[1], -0.5 * d * n[0], 1.0, -0.5 * d * n[1], 0.5 * d * n[0], 1.0]
    )
    np.testing.assert_allclose(k @ rigid_rotation, 0.0, atol=1e-12 * KN * d)
    np.testing.assert_allclose(k @ np.array([1.0, 0, 0, 1.0, 0, 0]), 0.0, atol=1e-6)


def periodic_frequencies_sq(lattice, nx, ny, kn, ks, kr, mass, inertia):
    a_matrix, _ = periodic_bond_system(lattice, nx, ny, kn, ks, kr, RADIUS)
    stiffness = a_matrix.T @ a_matrix
    scale = 1.0 / np.sqrt(np.tile([mass, mass, inertia], nx * ny))
    return np.linalg.eigvalsh(stiffness * scale[:, None] * scale[None, :])


def allowed_wave_vectors(lattice, nx, ny):
    d = 2 * RADIUS
    basis = d * np.column_stack([lattice["a1"], lattice["a2"]])
    reciprocal = 2 * np.pi * np.linalg.inv(basis).T  # columns b1, b2 with b_i . a_j = 2 pi
    p, q = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    fractions = np.column_stack([p.ravel() / nx, q.ravel() / ny])
    return fractions @ reciprocal.T


@pytest.mark.parametrize(
    ("lattice", "dispersion", "nx", "ny", "kr"),
    [
        (TRIANGULAR, triangular_dispersion, 4, 5, KR),
        (TRIANGULAR, triangular_dispersion, 6, 3, 0.0),
        (SQUARE, square_dispersion, 5, 4, KR),
    ],
)
def test_dispersion_matches_periodic_eigen_solve(lattice, dispersion, nx, ny, kr):
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    inertia = 1.3 * mass * (2 * RADIUS) ** 2 / 8  # not the default, to check it is used
    direct = periodic_frequencies_sq(lattice, nx, ny, KN, KS, kr, mass, inertia)
    k = allowed_wave_vectors(lattice, nx, ny)
    bloch = np.sort((dispersion(k, KN, KS, kr, RADIUS, mass, inertia) ** 2).ravel())
    np.testing.assert_allclose(bloch, direct, rtol=0, atol=1e-10 * direct.max())


def test_triangular_long_wave_limit():
    moduli = triangular_lattice_moduli(KN, KS, KR, RADIUS, THICKNESS, DENSITY)
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    d = 2 * RADIUS
    kd = 1e-4
    angles = np.array([0.0, 0.3, np.pi / 6, 1.0, np.pi / 2])
    k = kd / d * np.column_stack([np.cos(angles), np.sin(angles)])
    omega = triangular_dispersion(k, KN, KS, KR, RADIUS, mass)
    np.testing.assert_allclose(omega[:, 0] / (kd / d), moduli.s_wave_speed, rtol=1e-7)
    np.testing.assert_allclose(omega[:, 1] / (kd / d), moduli.p_wave_speed, rtol=1e-7)
    omega0 = triangular_dispersion([0.0, 0.0], KN, KS, KR, RADIUS, mass)
    np.testing.assert_allclose(omega0[0, :2], 0.0, atol=1e-6 * moduli.rotational_frequency)
    assert omega0[0, 2] ** 2 == pytest.approx(24 * KS / mass, rel=1e-12)
    assert omega0[0, 2] == pytest.approx(moduli.rotational_frequency, rel=1e-12)


def test_square_long_wave_limit_along_the_axes():
    moduli = square_lattice_moduli(KN, KS, KR, RADIUS, THICKNESS, DENSITY)
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    d = 2 * RADIUS
    kd = 1e-4
    k = kd / d * np.array([[1.0, 0.0], [0.0, 1.0]])
    omega = square_dispersion(k, KN, KS, KR, RADIUS, mass)
    np.testing.assert_allclose(omega[:, 0] / (kd / d), moduli.s_wave_speed, rtol=1e-7)
    np.testing.assert_allclose(omega[:, 1] / (kd / d), moduli.p_wave_speed, rtol=1e-7)
    omega0 = square_dispersion(np.zeros(2), KN, KS, KR, RADIUS, mass)
    assert omega0[0, 2] ** 2 == pytest.approx(16 * KS / mass, rel=1e-12)


def test_dispersion_rejects_bad_input():
    with pytest.raises(ValueError, match=r"k_vectors must have shape"):
        triangular_dispersion(np.zeros((4, 3)), KN, KS, KR, RADIUS, 1.0)
    with pytest.raises(ValueError, match=r"mass = 0\.0 \[kg\] must be > 0"):
        triangular_dispersion(np.zeros(2), KN, KS, KR, RADIUS, 0.0)


def test_zone_corner_frequencies():
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    d = 2 * RADIUS
    corner = triangular_dispersion([4 * np.pi / (3 * d), 0.0], KN, KS, KR, RADIUS, mass)[0] ** 2
    expected = np.sort([4.5 * (KN + KS) / mass] * 2 + [(72 * KR + 6 * KS) / mass])
    np.testing.assert_allclose(corner, expected, rtol=1e-12)
    corner = square_dispersion([np.pi / d, np.pi / d], KN, KS, KR, RADIUS, mass)[0] ** 2
    expected = np.sort([4 * (KN + KS) / mass] * 2 + [64 * KR / mass])
    np.testing.assert_allclose(corner, expected, rtol=1e-12)
