"""LatticeModel state and public seams.

Declared state, time step, loads, extra stiffness, counters, bond geometry, static solve and
homogenised stress.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid

RHO, T = 2500.0, 0.01
SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _lattice(nx=6, ny=5, **options):
    pk = geometry.triangular_lattice(nx, ny, 0.01)
    bc = solid.BondClass(1e6, 4e5, 2e5)
    return solid.LatticeModel.from_packing(pk, bc, RHO, T, **options)


def _single(radius=0.01, **options):
    pk = geometry.Packing(np.zeros((1, 2)), np.array([radius]))
    return solid.LatticeModel(
        solid.Particles.from_packing(pk, RHO, T),
        solid.Bonds.from_pairs(np.zeros((0, 2))),
        solid.BondClassTable.from_classes([solid.BondClass(1.0, 0.0)]),
        **options,
    )


def test_state_is_declared():
    model = _lattice(contact_law=solid.ContactLaw(1e6, 4e5))
    assert not hasattr(model, "__dict__")
    with pytest.raises(AttributeError):
        model.order = np.arange(3)  # no attribute can appear after construction
    model.step(3)
    model.reorder()
    with pytest.raises(AttributeError):
        model.rotation = False  # fixed at construction


def test_time_step_assignment_is_validated():
    model = _lattice()
    limit = model.stable_time_step()
    with pytest.raises(solid.UnstableTimeStep, match=f"{limit:.6g}") as err:
        model.time_step = 1.5 * limit
    assert err.value.limit == limit
    assert model.time_step < limit  # unchanged
    model.time_step = 0.5 * limit
    assert model.time_step == 0.5 * limit
    with pytest.raises(ValueError, match="time_step must be a finite number > 0"):
        model.time_step = np.nan
    model.set_time_step(2.0 * limit, allow_unstable=True)
    assert model.time_step == 2.0 * limit


def test_non_finite_default_step_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="stable step is inf.*give time_step explicitly"):
        _single()
    model = _single(time_step=1e-4)  # explicit: fine, nothing can go unstable
    model.step(2)
    pk = geometry.Packing(np.array([[0.0, 0.0], [0.02, 0.0]]), np.array([0.01, np.inf]))
    pair = solid.Bonds.from_pairs([[0, 1]])
    table = solid.BondClassTable.from_classes([solid.BondClass(1e6, 4e5)])
    particles = solid.Particles.from_packing(pk, RHO, T)
    with pytest.raises(ValueError, match="particles.radius must be finite and > 0; particle 1"):
        solid.LatticeModel(particles, pair, table, time_step=1e-6)


def test_options_that_may_change_are_validated():
    model = _lattice()
    with pytest.raises(ValueError, match="gravity must be two finite numbers"):
        model.gravity = (0.0, np.inf)
    model.gravity = (0.0, -9.81)
    assert model.gravity == (0.0, -9.81)
    with pytest.raises(ValueError, match="check_interval"):
        model.check_interval = 0
    with pytest.raises(ValueError, match=r"local_damping must be in \[0, 1\)"):
        model.local_damping = 1.0
    model.set_time_step(model.stable_time_step())
    with pytest.raises(solid.UnstableTimeStep, match="local_damping 0.5 lowers"):
        model.local_damping = 0.5  # divides the limit by sqrt(1.5): below the step
    assert model.local_damping == 0.0


def test_external_force_is_validated_and_booked():
    model = _lattice(track_energy=True)
    n = model.particles.n
    with pytest.raises(ValueError, match=rf"force must have shape \({n}, 2\)"):
        model.set_external_force(np.zeros((n, 3)))
    bad = np.zeros((n, 2))
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="particle 4"):
        model.set_external_force(bad)
    force = np.zeros((n, 2))
    force[0] = [1e-3, 0.0]
    torque = np.zeros(n)
    torque[1] = 1e-5
    model.set_external_force(force, torque)
    model.set_external_force(force)  # torque None: kept
    assert model.particles.external_torque[1] == 1e-5
    model.step(200)
    e = model.energy()
    assert e.external_work > 0
    assert abs(e.balance_error) < 1e-7 * e.external_work  # leapfrog books, linear regime


def test_a_step_load_acts_first_on_the_next_half_step_velocity():
    """Leapfrog timing: a force set at t changes v(t + dt/2) by dt F / m."""
    model = _lattice(rotation=False)
    model.step(1)
    v0 = model.particles.velocity.copy()
    force = np.zeros((model.particles.n, 2))
    force[3] = [2e-3, -1e-3]
    model.set_external_force(force)
    model.step(1)
    dv = (model.particles.velocity - v0)[3]
    m = model.particles.mass[3]
    np.testing.assert_allclose(dv, model.time_step * force[3] / m, rtol=1e-12)


def test_extra_stiffness_lowers_the_limit_and_follows_the_particles():
    model = _lattice(rotation=False, viscosity=False)
    base = model.stable_time_step()
    bound = 4.0 / base**2  # omega_max^2 of the bond matrix (no damping: dt = 2 / omega)
    n = model.particles.n
    omega2 = np.zeros(n)
    omega2[np.argmax(model.particles.id)] = 3.0 * bound
    model.set_time_step(0.2 * base)
    model.set_extra_stiffness(omega2)
    limit = model.stable_time_step()
    assert limit < base
    # the particle's row grew by exactly omega2, and no row exceeds bound + omega2
    assert 2.0 / np.sqrt(4.0 * bound) <= limit <= 2.0 / np.sqrt(3.0 * bound)
    model.reorder()  # the extra stiffness is per particle: it follows its particle
    assert model.stable_time_step() == pytest.approx(limit, rel=1e-12)
    with pytest.raises(solid.UnstableTimeStep, match="was") as err:
        model.set_extra_stiffness(1e6 * bound)  # scalar: every particle
    assert err.value.limit < model.time_step
    assert model.stable_time_step() == pytest.approx(limit, rel=1e-12)  # nothing changed
    with pytest.raises(ValueError, match="omega2 must be finite and >= 0"):
        model.set_extra_stiffness(-1.0)
    model.set_extra_stiffness(0.0)
    assert model.stable_time_step() == pytest.approx(base, rel=1e-12)


def test_release_lowering_the_step_says_so():
    model = _lattice()
    free = model.particles.n // 2
    model.hold(np.delete(np.arange(model.particles.n), free), "all")  # one free particle
    model.set_time_step(model.stable_time_step())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert model.hold([0], "all") == model.time_step  # limit not lower: no warning
    with pytest.warns(solid.TimeStepLowered, match="release.. lowered the time step"):
        dt = model.release(np.arange(model.particles.n))
    assert dt == model.time_step == pytest.approx(solid.DEFAULT_SAFETY * model.stable_time_step())
    with pytest.raises(ValueError, match="index -1 is out of range"):
        model.hold([-1])
    with pytest.raises(ValueError, match="integer particle indices"):
        model.hold([0.5])


def test_counters_count_rebuilds_and_failures():
    pk = geometry.triangular_lattice(10, 4, 0.01)
    bc = solid.BondClass(1e6, 4e5, 2e5, tensile_force=0.2, cohesion_force=0.3)
    model = solid.LatticeModel.from_packing(
        pk, bc, RHO, T, contact_law=solid.ContactLaw(1e6, 4e5), gravity=(0.0, -9.81)
    )
    model.particles.velocity[:] = np.random.default_rng(1).normal(scale=0.3, size=(pk.n, 2))
    start = model.counters
    assert start.verlet_rebuilds >= 1  # at construction
    model.step(300)
    c = model.counters
    b = model.bonds
    assert c.steps == 300
    assert c.verlet_rebuilds > start.verlet_rebuilds
    assert c.verlet_rebuild_seconds > 0
    sep = b.state == solid.SEPARATED
    assert c.bonds_separated_tensile == np.count_nonzero(sep & (b.mode == solid.MODE_TENSILE))
    assert c.bonds_separated_shear == np.count_nonzero(sep & (b.mode == solid.MODE_SHEAR))
    assert c.bonds_yielded_tensile + c.bonds_yielded_shear == np.count_nonzero(b.mode > 0)
    assert c.bonds_separated_tensile + c.bonds_separated_shear > 0
    model.remove_particles(np.arange(10))
    assert model.counters.bonds_separated_tensile == c.bonds_separated_tensile  # still counted


@SETTINGS
@given(stretch=st.floats(-2e-5, 2e-5), gap=st.floats(0.0, 1e-4))
def test_bond_geometry_of_a_pulled_pair(stretch, gap):
    """Two bonded disks moved apart by u: length, opening d - r_i - r_j, stretch F_n / Kn = u."""
    r = 0.01
    pk = geometry.Packing(np.array([[0.0, 0.0], [2 * r + gap, 0.0]]), np.full(2, r))
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(1e6, 4e5, 2e5), RHO, T, gap_tolerance=0.01, reorder=False
    )
    model.hold([0], "all")
    n_steps = 50
    model.hold([1], "all", velocity=(stretch / (n_steps * model.time_step), 0.0))
    model.step(n_steps)
    g = model.bond_geometry()
    d = 2 * r + gap + stretch
    np.testing.assert_allclose(g.length, [d], rtol=1e-13)
    np.testing.assert_allclose(g.opening, [gap + stretch], rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.stretch, [stretch], rtol=1e-9, atol=1e-18)


def test_bonds_from_pairs_say_where_each_pair_went():
    pairs = np.array([[5, 2], [0, 1], [3, 1], [1, 2]])
    bonds = solid.Bonds.from_pairs(pairs, bond_class=[0, 1, 2, 3])
    np.testing.assert_array_equal(
        np.sort(pairs[bonds.id], axis=1), np.column_stack([bonds.i, bonds.j])
    )
    np.testing.assert_array_equal(bonds.bond_class, bonds.id)  # classes follow their pairs
    pk = geometry.triangular_lattice(5, 4, 0.01)
    model = solid.LatticeModel.from_packing(pk, solid.BondClass(1e6, 4e5), RHO, T)
    np.testing.assert_array_equal(pk.position[model.particles.id], model.particles.position)


def test_static_solve_of_a_loaded_pair():
    """One bond, particle 0 held, a force P on particle 1 along the bond: u = P / Kn."""
    r, kn, load = 0.01, 1e6, 3.0
    pk = geometry.Packing(np.array([[0.0, 0.0], [2 * r, 0.0]]), np.full(2, r))
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(kn, 4e5, 2e5), RHO, T, reorder=False
    )
    held = np.full((2, 3), np.nan)
    held[0] = 0.0
    loads = np.zeros((2, 3))
    loads[1, 0] = load
    sol = solid.static_solve(model, held, loads)
    np.testing.assert_allclose(sol.displacement[1], [load / kn, 0.0, 0.0], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(sol.force[0], [load, 0.0], rtol=1e-12, atol=1e-12)  # tension
    np.testing.assert_allclose(sol.reaction[0], [-load, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    assert sol.residual < 1e-12
    with pytest.raises(ValueError, match="singular"):
        solid.static_solve(model, np.full((2, 3), np.nan), loads)  # nothing held
    with pytest.raises(ValueError, match="held must have shape"):
        solid.static_solve(model, np.zeros((2, 2)))


def test_static_solve_and_homogenised_stress_on_a_triangular_patch():
    """Boundary held at u = eps x: the interior is affine and its stress is C : eps."""
    r, t = 0.01, 0.02
    micro = solid.triangular_micro_parameters(
        young=60e9,
        poisson=0.2,
        density=2700.0,
        tensile_strength=10e6,
        cohesion=20e6,
        friction_angle_deg=30.0,
        radius=r,
        thickness=t,
        reading="plane_stress",
        rotational_stiffness_ratio=1.0,
    )
    pk = geometry.triangular_lattice(8, 8, r)
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass.from_micro_parameters(micro), micro.particle_density, t
    )
    p, b = model.particles, model.bonds
    coord = np.bincount(b.i, minlength=p.n) + np.bincount(b.j, minlength=p.n)
    boundary, interior = np.flatnonzero(coord < 6), np.flatnonzero(coord == 6)
    eps = 1e-4 * np.array([[1.0, 0.3], [0.3, -0.5]])
    held = np.full((p.n, 3), np.nan)
    held[boundary, :2] = p.position[boundary] @ eps.T
    held[boundary, 2] = 0.0
    sol = solid.static_solve(model, held)
    affine = p.position @ eps.T
    scale = np.abs(affine).max()
    np.testing.assert_allclose(sol.displacement[:, :2], affine, rtol=0, atol=1e-11 * scale)
    moduli = solid.triangular_lattice_moduli(
        micro.kn, micro.ks, micro.kr, r, t, micro.particle_density
    )
    area = interior.size * moduli.cell_area
    sigma = solid.homogenised_stress(model, interior, area, t, force=sol.force)
    sxx = moduli.c11 * eps[0, 0] + moduli.c12 * eps[1, 1]
    syy = moduli.c12 * eps[0, 0] + moduli.c11 * eps[1, 1]
    sxy = 2.0 * moduli.c66 * eps[0, 1]
    expect = np.array([[sxx, sxy], [sxy, syy]])
    np.testing.assert_allclose(sigma, expect, rtol=0, atol=1e-11 * np.abs(expect).max())
    # the stored forces of the model are zero: its own stress is zero
    assert np.all(solid.homogenised_stress(model, interior, area, t) == 0.0)


def test_wall_segments_move_with_their_wall():
    law = solid.ContactLaw(1e5, 5e4)
    model = _single(contact_law=law, walls=[solid.Wall((-1.0, -0.5), (1.0, -0.5), (0.0, 0.1))])
    model.step(10)
    seg = model.wall_segments()
    np.testing.assert_allclose(seg[0, :, 1], -0.5 + 10 * model.time_step * 0.1, rtol=1e-12)
