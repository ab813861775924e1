"""Periodic cells: closed-form moduli, rigid-motion invariance, momentum, boundary invariance."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid
from particle_lattice.geometry.periodic import (
    find_periodic_bonds,
    periodic_pairs,
    periodic_triangular_lattice,
)

R = 0.01  # [m]
T = 0.02  # [m]
RHO = 2700.0  # [kg/m^3]
KN, KS = 1e9, 0.4e9  # [N/m]


def _model(shift=(0.0, 0.0), nx=6, ny=6, **options):
    packing, cell = periodic_triangular_lattice(nx, ny, R)
    packing = geometry.Packing(packing.position + np.asarray(shift), packing.radius)
    bc = solid.BondClass(KN, KS, KS)
    model = solid.LatticeModel.from_periodic_packing(
        packing, cell, bc, RHO, T, reorder=False, **options
    )
    return model, cell


def _strain_stress(model, strain, steps=4):
    """Drive the cell along the symmetric ``strain`` (2, 2) in ``steps`` steps; sigma [Pa]."""
    model.set_velocity_gradient(np.asarray(strain) / (steps * model.time_step))
    model.step(steps)
    return model.cell_stress()


def test_periodic_lattice_gives_closed_form_stiffness():
    # an affine strain is the equilibrium of the lattice: the homogenised stress per strain
    # is the closed-form stiffness, to round-off at a strain of 1e-12 (the geometric
    # non-linearity is of the order of the strain)
    moduli = solid.triangular_lattice_moduli(KN, KS, KS, R, T, RHO)
    e = 1e-12
    sig_xx = _strain_stress(_model()[0], [[e, 0.0], [0.0, 0.0]]) / e
    sig_yy = _strain_stress(_model()[0], [[0.0, 0.0], [0.0, e]]) / e
    sig_xy = _strain_stress(_model()[0], [[0.0, e], [e, 0.0]]) / e  # eps_xy = e
    c11 = np.array([sig_xx[0, 0], sig_yy[1, 1]])
    c12 = np.array([sig_xx[1, 1], sig_yy[0, 0]])
    c66 = np.array([sig_xy[0, 1], sig_xy[1, 0]]) / 2.0
    np.testing.assert_allclose(c11, moduli.c11, rtol=1e-10)
    np.testing.assert_allclose(c12, moduli.c12, rtol=1e-10)
    np.testing.assert_allclose(c66, moduli.c66, rtol=1e-10)
    # no coupling between normal and shear components (cubic symmetry)
    scale = moduli.c11
    assert abs(sig_xx[0, 1]) < 1e-10 * scale
    assert abs(sig_xy[0, 0]) < 1e-10 * scale


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shift=st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
    velocity=st.tuples(st.floats(-50.0, 50.0), st.floats(-50.0, 50.0)),
    spin=st.floats(-20.0, 20.0),
)
def test_rigid_motion_of_the_cell_gives_no_stress(shift, velocity, spin):
    # a rigid translation (any shift, a uniform velocity carrying particles across the
    # boundary) and a rigid spin of the cell with the particles spinning along: no stress
    # but the leapfrog defect of a rotation, (omega dt)^2 / 2 of strain per step
    model, cell = _model(shift)
    model.particles.velocity[:] = velocity
    model.particles.spin[:] = spin
    model.set_velocity_gradient([[0.0, -spin], [spin, 0.0]])
    image0 = model._cell.bond_image.copy()
    steps = 400
    model.step(steps)
    omega_dt = abs(spin) * model.time_step
    moduli = solid.triangular_lattice_moduli(KN, KS, KS, R, T, RHO)
    bound = moduli.c11 * (steps * omega_dt**2 + 1e-12)
    assert np.abs(model.cell_stress()).max() <= bound
    # the cell turned rigidly (its lengths and area are kept to round-off)
    np.testing.assert_allclose(np.linalg.svd(model.cell)[1], np.linalg.svd(cell)[1], rtol=1e-12)
    if np.hypot(*velocity) * steps * model.time_step > 2 * R:
        assert np.any(model._cell.bond_image != image0)  # particles were mapped back


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    rate=st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
)
def test_momentum_and_pair_torques_in_a_deforming_cell(seed, rate):
    # every bond gives equal and opposite forces across the boundary as inside it: the total
    # fluctuation momentum is conserved to round-off while the cell deforms, and each
    # bond's torques balance the moment of its force, tq_i + tq_j = d x F
    model, _ = _model()
    rng = np.random.default_rng(seed)
    p = model.particles
    p.velocity[:] = rng.normal(scale=0.05, size=p.velocity.shape)
    p.spin[:] = rng.normal(scale=5.0, size=p.n)
    momentum0 = (p.mass[:, None] * p.velocity).sum(axis=0)
    scale = (p.mass[:, None] * np.abs(p.velocity)).sum()
    model.set_velocity_gradient(np.array([[rate[0], rate[2]], [rate[2], rate[1]]]) * 10.0)
    model.step(300)
    momentum = (p.mass[:, None] * p.velocity).sum(axis=0)
    np.testing.assert_allclose(momentum, momentum0, atol=1e-12 * scale)
    out = model._scratch.bond_out
    d = model._bond_branch()
    moment = d[:, 0] * out[:, 1] - d[:, 1] * out[:, 0]
    crossing = np.any(model._cell.bond_image != 0, axis=1)
    assert crossing.any()
    np.testing.assert_allclose(out[:, 2] + out[:, 3], moment, atol=1e-12 * np.abs(moment).max())


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    shift=st.tuples(st.floats(0.006, 0.05), st.floats(0.0, 0.05)),
)
def test_a_bond_across_the_boundary_behaves_as_inside(seed, shift):
    # the same lattice, shifted so that other bonds cross the boundary: the same random
    # fluctuation velocities and strain rate give the same bond forces and stress
    rng = np.random.default_rng(seed)
    a, _ = _model()
    b, _ = _model(shift)
    assert np.any(a._cell.bond_image != b._cell.bond_image)
    velocity = rng.normal(scale=0.05, size=a.particles.velocity.shape)
    spin = rng.normal(scale=5.0, size=a.particles.n)
    lg = rng.normal(scale=5.0, size=(2, 2))
    for m in (a, b):
        m.particles.velocity[:] = velocity
        m.particles.spin[:] = spin
        m.set_velocity_gradient(lg)
        m.step(200)
    scale = np.abs(a.bonds.force).max()
    np.testing.assert_allclose(b.bonds.force, a.bonds.force, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(
        b.bonds.moment, a.bonds.moment, atol=1e-9 * np.abs(a.bonds.moment).max()
    )
    np.testing.assert_allclose(
        b.cell_stress(), a.cell_stress(), atol=1e-9 * np.abs(a.cell_stress()).max()
    )


def test_contacts_across_the_boundary_behave_as_inside():
    # loose disks (no bonds) compressed until they touch, in two shifted copies of the cell:
    # the same stress (to the round-off that the sliding contacts amplify), and contacts
    # across the boundary do carry load
    law = solid.ContactLaw(KN, KS, friction_angle=20.0)
    models = []
    for shift in ((0.0, 0.0), (0.013, 0.027)):
        packing, cell = periodic_triangular_lattice(6, 6, R)
        packing = geometry.Packing(packing.position + np.asarray(shift), 0.995 * packing.radius)
        model = solid.LatticeModel.from_periodic_packing(
            packing, cell, solid.BondClass(KN, KS, KS), RHO, T, reorder=False,
            contact_law=law, local_damping=0.3,
        )  # fmt: skip
        assert model.bonds.n == 0
        rng = np.random.default_rng(3)
        model.particles.velocity[:] = rng.normal(scale=0.01, size=model.particles.velocity.shape)
        model.set_velocity_gradient([[-40.0, 5.0], [5.0, -20.0]])
        model.step(1500)
        models.append(model)
    a, b = models
    for m in (a, b):
        d = np.linalg.norm(m._contact_branch(), axis=1)
        gap = d - m.particles.radius[m.contacts.i] - m.particles.radius[m.contacts.j]
        crossing = np.any(m._cell.contact_image != 0, axis=1)
        assert np.any((gap < 0) & crossing)
    sa, sb = a.cell_stress(), b.cell_stress()
    assert sa[0, 0] < 0
    assert sa[1, 1] < 0
    np.testing.assert_allclose(sb, sa, atol=1e-8 * np.abs(sa).max())


def test_periodic_pairs_match_brute_force_in_a_sheared_cell():
    rng = np.random.default_rng(1)
    cell = np.array([[0.2, 0.07], [0.0, 0.15]])
    x = rng.uniform(-0.3, 0.5, size=(60, 2))
    cutoff = 0.05
    pairs, image = periodic_pairs(x, cell, cutoff)
    found = {
        (int(i), int(j), int(k1), int(k2)) for (i, j), (k1, k2) in zip(pairs, image, strict=True)
    }
    k = np.array([(k1, k2) for k1 in range(-6, 7) for k2 in range(-6, 7)])
    i, j = np.triu_indices(60, 1)
    d = x[j][:, None, :] + (k @ cell.T)[None, :, :] - x[i][:, None, :]
    hit_pair, hit_image = np.nonzero(np.einsum("pkc,pkc->pk", d, d) < cutoff**2)
    brute = {
        (int(i[p]), int(j[p]), int(k[q, 0]), int(k[q, 1]))
        for p, q in zip(hit_pair, hit_image, strict=True)
    }
    assert found == brute
    assert len(found) > 20


def test_periodic_lattice_bonds_and_refusals():
    packing, cell = periodic_triangular_lattice(5, 4, R)
    pairs, image = find_periodic_bonds(packing, cell)
    assert np.all(np.bincount(pairs.ravel(), minlength=packing.n) == 6)  # six neighbours each
    d = packing.position[pairs[:, 1]] + image @ cell.T - packing.position[pairs[:, 0]]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2 * R, rtol=1e-12)
    with pytest.raises(ValueError, match="ny must be even"):
        periodic_triangular_lattice(5, 5, R)
    with pytest.raises(ValueError, match="too small"):
        periodic_pairs(packing.position, cell, 0.6 * cell[1, 1])
    with pytest.raises(ValueError, match="track_energy"):
        _model(track_energy=True)
    model, _ = _model()
    with pytest.raises(ValueError, match="per step"):
        model.set_velocity_gradient(np.eye(2) / model.time_step)
    with pytest.raises(ValueError, match="periodic cell"):
        model.reorder()


def test_uniaxial_stress_test_reads_the_plane_stress_moduli():
    # a strain rate along x with sigma_yy held at zero by the servo on the cell: the fitted
    # isotropic stiffness is the closed form, read as plane stress
    model, _ = _model(nx=6, ny=6, local_damping=0.7)
    moduli = solid.triangular_lattice_moduli(KN, KS, KS, R, T, RHO)
    rate = 1e-9 / model.time_step
    result = solid.strain_test(
        model, [[rate, 0.0], [0.0, 0.0]], 2e-7, records=12, servo=(1, 0.0, moduli.c11),
        servo_steps=10,
    )  # fmt: skip
    fit = result.isotropic_moduli()
    assert fit["young_plane_stress"] == pytest.approx(moduli.young_plane_stress, rel=1e-6)
    assert fit["poisson_plane_stress"] == pytest.approx(moduli.poisson_plane_stress, rel=1e-6)
    # the servo kept sigma_yy small against sigma_xx, and the cell contracted sideways
    assert np.abs(result.stress[1:, 1, 1]).max() < 0.05 * np.abs(result.stress[-1, 0, 0])
    assert result.strain[-1, 1, 1] < -0.5 * moduli.poisson_plane_stress * result.strain[-1, 0, 0]


def test_periodic_random_packing_fills_the_cell_without_walls():
    r = 0.01
    packing, cell = geometry.periodic_random_packing(0.2, 0.16, 2 * r / 3, 4 * r / 3, seed=4)
    again, _ = geometry.periodic_random_packing(0.2, 0.16, 2 * r / 3, 4 * r / 3, seed=4)
    np.testing.assert_array_equal(packing.position, again.position)
    np.testing.assert_array_equal(cell, np.diag([0.2, 0.16]))
    assert np.all((packing.position >= 0) & (packing.position < [0.2, 0.16]))
    assert packing.radius.min() >= 2 * r / 3
    assert packing.radius.max() <= 4 * r / 3
    pairs, image = geometry.find_periodic_bonds(packing, cell, geometry.RECOMMENDED_BOND_GAP)
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(packing.position[j] + image @ cell.T - packing.position[i], axis=1)
    overlap = (packing.radius[i] + packing.radius[j] - d) / np.minimum(
        packing.radius[i], packing.radius[j]
    )
    assert overlap.max() <= 1e-3  # the default overlap_tolerance
    fraction = np.pi * np.sum(packing.radius**2) / (0.2 * 0.16)
    assert 0.8 < fraction < 0.87  # jammed
    assert 3.8 < 2 * pairs.shape[0] / packing.n < 4.4  # mean coordination, rattlers included
    assert np.any(image != 0)  # bonds across the boundary
