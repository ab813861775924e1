"""Numba bond kernel against the numpy reference, CSR gather, and the step's basic physics."""

import numba
import numpy as np
import pytest
from solid_reference import reference_bond_pass

from particle_lattice import geometry, solid


def _random_model(seed, nx=6, ny=5, rotation=True):
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(nx, ny, 0.01)
    pos = pk.position + rng.normal(scale=1e-4, size=pk.position.shape)
    rad = pk.radius * rng.uniform(0.9, 1.1, size=pk.n)
    pk = geometry.Packing(pos, rad)
    classes = [
        solid.BondClass(
            1e7,
            4e6,
            2e6,
            3.0,
            2.0,
            1.0,
            tensile_force=50.0,
            cohesion_force=80.0,
            friction_angle=30.0,
            moment_factor=0.5,
        ),
        solid.BondClass(
            3e6,
            3e6,
            0.0,
            0.0,
            0.0,
            0.0,
            tensile_force=10.0,
            cohesion_force=5.0,
            friction_angle=20.0,
            moment_factor=0.0,
        ),
    ]
    model = solid.LatticeModel.from_packing(
        pk, classes, 2500.0, 0.01, gap_tolerance=0.2, rotation=rotation
    )
    b = model.bonds
    b.bond_class[:] = rng.integers(0, 2, size=b.n)
    b.force[:] = rng.normal(scale=40.0, size=(b.n, 2))
    b.moment[:] = rng.normal(scale=0.2, size=b.n)
    b.state[:] = rng.choice([0, 0, 0, 1, 2], size=b.n)
    b.force[b.state == 2] = 0.0
    b.moment[b.state == 2] = 0.0
    model.particles.velocity[:] = rng.normal(scale=0.5, size=(pk.n, 2))
    model.particles.spin[:] = rng.normal(scale=20.0, size=pk.n)
    return model


def _bond_pass(model, dt):
    model.time = 0.5
    out = model._bond_pass(dt, parallel=True)
    return out, model._scratch.bond_blocks


@pytest.mark.parametrize("rotation", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_bond_pass_matches_reference(seed, rotation):
    model = _random_model(seed, rotation=rotation)
    p = model.particles
    ref = reference_bond_pass(
        0.5,
        1e-5,
        p.position,
        p.velocity,
        p.spin,
        p.radius,
        model.bonds.copy(),
        model.classes,
        rotation=rotation,
    )
    out, _ = _bond_pass(model, 1e-5)
    b = model.bonds
    np.testing.assert_array_equal(b.state, ref[3])
    np.testing.assert_array_equal(b.mode, ref[4])
    scale = np.abs(ref[0]).max()
    np.testing.assert_allclose(out, ref[0], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(b.force, ref[1], rtol=0, atol=1e-12 * np.abs(ref[1]).max())
    np.testing.assert_allclose(b.moment, ref[2], rtol=0, atol=1e-12 * np.abs(ref[2]).max())
    # the reference exercised every branch: yield, separation, intact
    assert {0, 1, 2} <= set(np.unique(ref[3]))


def test_state_changes_are_timed():
    model = _random_model(7)
    before = model.bonds.state.copy()
    _bond_pass(model, 1e-5)
    b = model.bonds
    newly_yielded = (before == 0) & (b.state != 0)
    newly_separated = (before != 2) & (b.state == 2)
    assert newly_yielded.any()
    assert newly_separated.any()
    assert np.all(b.time_yield[newly_yielded] == 0.5)
    assert np.all(b.mode[newly_yielded] > 0)
    assert np.all(b.time_separation[newly_separated] == 0.5)
    assert np.all(np.isnan(b.time_separation[b.state != 2]))


def test_csr_gather_lists_every_bond_end_once():
    model = _random_model(1)
    offsets, entries = model._csr
    b = model.bonds
    assert offsets[-1] == 2 * b.n
    for p in range(model.particles.n):
        e = entries[offsets[p] : offsets[p + 1]]
        own = np.where(e >= 0, e, -e - 1)
        assert np.all(np.diff(own) > 0)  # increasing bond order: deterministic sums
        assert np.all(np.where(e >= 0, b.i[own], b.j[own]) == p)


def test_two_disks_spring_period():
    """Two bonded disks oscillate at omega = sqrt(2 Kn / m) (normal mode), energy conserved."""
    r, rho, t, kn = 0.01, 2500.0, 0.01, 1e6
    pk = geometry.Packing(np.array([[0.0, 0.0], [2 * r, 0.0]]), np.full(2, r))
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(kn, 0.0), rho, t, reorder=False, track_energy=True
    )
    m = model.particles.mass[0]
    omega = np.sqrt(2 * kn / m)
    dt = 0.01 / omega
    model.set_time_step(dt)
    amp = 1e-6
    model.particles.velocity[:, 0] = [-amp * omega / 2, amp * omega / 2]  # counted at prime
    n_period = int(round(2 * np.pi / omega / dt))
    xs = []
    for _ in range(n_period):
        model.step(1)
        xs.append(model.particles.position[1, 0] - model.particles.position[0, 0] - 2 * r)
    xs = np.array(xs)
    # exact discrete solution of leapfrog: x_k = A sin(omega_h k dt),
    # sin(omega_h dt / 2) = omega dt / 2, with x_1 = dt v_rel(1/2)
    omega_h = 2 * np.arcsin(omega * dt / 2) / dt
    k = np.arange(1, n_period + 1)
    expect = amp * omega * dt / np.sin(omega_h * dt) * np.sin(omega_h * dt * k)
    assert np.max(np.abs(xs - expect)) < 1e-9 * amp
    e = model.energy()
    assert abs(e.balance_error) < 1e-10 * e.initial


def test_thread_count_gives_bitwise_identical_results():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread on this machine: 1 and 2 threads cannot be compared")
    results = []
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        model = _random_model(3, nx=40, ny=30)
        model.parallel = True
        model.bonds.state[:] = 0
        model.set_time_step(0.5 * model.stable_time_step())
        model.step(20)
        results.append((model.particles.position.copy(), model.bonds.force.copy()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("fraction", [0.9, 0.3])
def test_energy_balance_is_exact_for_a_linear_damped_loaded_system(fraction):
    """Leapfrog energy identity: viscous, local damping, applied force and reactions."""
    r = 0.01
    pk = geometry.triangular_lattice(4, 3, r)
    m = 2500 * np.pi * r * r * 0.01
    bc = solid.BondClass.with_damping_ratio(1e6, 4e5, 2e5, 0.2, m / 2)
    model = solid.LatticeModel.from_packing(
        pk, bc, 2500.0, 0.01, track_energy=True, local_damping=0.3
    )
    model.hold([0], "all")
    model.set_time_step(fraction * model.stable_time_step())
    model.particles.velocity[:] = np.random.default_rng(0).normal(scale=1e-6, size=(pk.n, 2))
    force = np.zeros((pk.n, 2))
    force[5] = [1e-3, -2e-3]  # small: linear regime
    model.set_external_force(force)
    model.step(400)
    e = model.energy()
    assert e.viscous > 0
    assert e.damping > 0
    assert abs(e.balance_error) < 1e-7 * max(e.external_work, e.initial)
