"""Issue 10, section 1: an unstable run must never look like physics.

A breakable lattice stepped above its limit stops with `SimulationDiverged` naming the step,
the quantity (bonds, energy) and the time step as the likely cause; an unbreakable lattice
pulled to 100 % strain stays stable because the step follows the geometric stiffness of its
stretched bonds.
"""

import warnings

import numpy as np
import pytest

from particle_lattice import geometry, solid

RHO, T = 2500.0, 0.01


def _breakable(track_energy, factor, seed=0):
    pk = geometry.triangular_lattice(12, 12, 0.01)
    bond = solid.BondClass(1e6, 4e5, 2e5, tensile_force=50.0, cohesion_force=50.0)
    model = solid.LatticeModel.from_packing(
        pk, bond, RHO, T, track_energy=track_energy, check_interval=20
    )
    rng = np.random.default_rng(seed)
    model.particles.velocity[:] = rng.normal(0.0, 0.01, (model.particles.n, 2))
    model.set_time_step(factor * model.stable_time_step(), allow_unstable=factor > 1)
    return model


@pytest.mark.parametrize("factor", [1.5, 2.0])
def test_bonds_broken_by_an_unstable_step_stop_the_run(factor):
    model = _breakable(False, factor)
    with pytest.raises(solid.SimulationDiverged, match=r"break rate at step \d+.*time step") as e:
        model.step(1000)
    assert e.value.quantity == "bonds"
    assert e.value.step is not None


@pytest.mark.parametrize("factor", [1.2, 1.5])
def test_energy_created_by_an_unstable_step_stops_the_run(factor):
    model = _breakable(True, factor)
    with pytest.raises(solid.SimulationDiverged, match=r"(energy growth|break rate).*time step"):
        model.step(1000)


def test_energy_growth_names_the_energies():
    model = _breakable(True, 1.2)
    with pytest.raises(solid.SimulationDiverged, match="energy growth at step") as err:
        model.step(1000)
    assert err.value.quantity == "energy"
    assert "exceeds 2 x the energy supplied" in str(err.value)


@pytest.mark.parametrize("track_energy", [False, True])
def test_the_same_lattice_at_a_stable_step_runs(track_energy):
    model = _breakable(track_energy, 0.9)
    model.step(1000)
    assert model.intact_fraction() == 1.0


def test_mass_failure_from_an_imposed_state_is_not_an_instability():
    # velocities far beyond strength break most bonds in the first steps: physics (of a
    # violent start), not an instability; the break-rate check leaves those steps out
    model = _breakable(False, 0.9)
    model.particles.velocity[:] *= 300.0
    model.step(200)
    assert model.intact_fraction() < 0.5


def _pulled_strip():
    pk = geometry.triangular_lattice(10, 4, 0.01)
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(1e6, 4e5, 2e5), RHO, T, track_energy=True
    )
    x = model.particles.position[:, 0]
    left = np.flatnonzero(x < x.min() + 1e-9)
    right = np.flatnonzero(x > x.max() - 1e-9)
    model.hold(left)
    model.hold(right, velocity=(0.5, 0.0))
    return model, right, x.min(), x.max() - x.min()


def _pull_to_full_strain(model, right, x0, length):
    while (model.particles.position[right, 0].mean() - x0) / length < 2.0:  # 100 % strain
        model.step(200)


def test_unbreakable_lattice_pulled_to_full_strain_stays_stable():
    model, right, x0, length = _pulled_strip()
    dt0 = model.time_step
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _pull_to_full_strain(model, right, x0, length)
    lowered = [w for w in caught if issubclass(w.category, solid.TimeStepLowered)]
    assert lowered, "the step must follow the geometric stiffness"
    assert "geometric stiffness F_n / d" in str(lowered[0].message)
    assert model.time_step < dt0
    assert np.all(np.isfinite(model.particles.position))
    assert np.abs(model.particles.velocity).max() < 5.0  # the pull is 0.5 m/s
    e = model.energy()
    assert abs(e.balance_error) < 0.05 * e.external_work


def test_a_stiff_rock_lattice_pulled_to_full_strain_stops_with_the_stretch_named():
    # Ks = Kr = Kn / 5: the step follows, but near 80 % strain the rate-form law creates
    # energy at any step (halving it does not help): the energy check stops the run and
    # names the stretch, instead of particles reaching km/s unnoticed
    pk = geometry.triangular_lattice(12, 4, 0.005)
    bond = solid.BondClass(4.6e10, 9.2e9, 9.2e9)
    model = solid.LatticeModel.from_packing(pk, bond, 2700.0, 1.0, track_energy=True)
    x = model.particles.position[:, 0]
    left, right = np.flatnonzero(x < x.min() + 1e-9), np.flatnonzero(x > x.max() - 1e-9)
    model.hold(left)
    model.hold(right, velocity=(20.0, 0.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solid.TimeStepLowered)
        with pytest.raises(solid.SimulationDiverged, match="bonds are stretched up to") as err:
            _pull_to_full_strain(model, right, x.min(), x.max() - x.min())
    assert err.value.quantity == "energy"


def test_geometric_follow_is_off_for_an_explicitly_unstable_step():
    model, right, x0, length = _pulled_strip()
    model.set_time_step(model.time_step, allow_unstable=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error", solid.TimeStepLowered)
        with pytest.raises(solid.SimulationDiverged):
            _pull_to_full_strain(model, right, x0, length)


def test_a_pre_stressed_start_counts_its_stored_energy():
    pk = geometry.triangular_lattice(5, 5, 0.01)
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(1e6, 4e5, 2e5), RHO, T, track_energy=True
    )
    p, b = model.particles, model.bonds
    n = p.position[b.j] - p.position[b.i]
    b.force[:] = 0.5 * n / np.linalg.norm(n, axis=1)[:, None]  # 0.5 N of tension in every bond
    model.invalidate()
    stored = model.stored_energy()
    assert stored > 0
    for steps in (0, 1, 50):
        model.step(steps)
        e = model.energy()
        assert e.initial == pytest.approx(stored, rel=1e-12)
        assert abs(e.balance_error) < 1e-4 * stored
