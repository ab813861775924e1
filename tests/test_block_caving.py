"""Smoke run of the block-caving scene at a tiny size, with real checks of its bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from particle_lattice.coupling.scenes import block_caving as bc

TINY = bc.BlockCavingConfig(
    n_particles=400,
    particles_per_grain=15.0,
    min_grain_particles=4,
    door_width=2.5,
    settle_time=0.12,
    flow_time=0.25,
    stop_on_plateau=float("inf"),
    sample_interval=5e-3,
    snapshot_interval=0.05,
    seed=3,
)


@pytest.fixture(scope="module")
def scene():
    return bc.build_scene(TINY)


@pytest.fixture(scope="module")
def heavy(scene):
    return bc.run_case(scene, 10.0, "heavy")


def test_scene_is_loose_grains_in_the_box(scene):
    assert 250 <= scene.n <= 600
    assert scene.n_grains >= 10
    # every disk lies inside the box and every bond joins two disks of the same grain
    x, y = scene.position[:, 0], scene.position[:, 1]
    assert np.all((x - scene.radius >= -1e-12) & (x + scene.radius <= scene.width + 1e-12))
    assert np.all(y - scene.radius >= -1e-12)
    assert np.all(scene.grain[scene.pairs[:, 0]] == scene.grain[scene.pairs[:, 1]])
    # loosening: no two disks of different grains touch (gap of about one disk)
    d = np.linalg.norm(scene.position[:, None, :] - scene.position[None, :, :], axis=2)
    touch = d < (scene.radius[:, None] + scene.radius[None, :]) * 1.001
    other = scene.grain[:, None] != scene.grain[None, :]
    assert not np.any(touch & other)
    x0, x1 = scene.door
    assert 0.0 < x0 < x1 < scene.width
    assert np.isclose(x0 + x1, scene.width)


def test_same_seed_same_scene(scene):
    again = bc.build_scene(TINY)
    assert np.array_equal(again.position, scene.position)
    assert np.array_equal(again.grain, scene.grain)


def test_mass_conserved_and_discharge_monotone(scene, heavy):
    res = heavy
    # every sample: mass still in the model plus removed mass is the box mass
    np.testing.assert_allclose(res.present_mass + res.removed_mass, res.box_mass, rtol=1e-12)
    assert np.all(np.diff(res.removed_mass) >= 0.0)
    assert res.removed_mass[-1] > 0.0  # the collector took fragments away
    # nothing leaves the box while the door is closed
    before = ~res.after_open()
    assert res.outside_before_open == 0
    assert np.all(res.discharged_mass[before] == 0.0)
    # the door opened and heavy grains fell out; the curve never goes down
    assert res.discharged_mass[-1] > 0.05 * res.box_mass
    assert np.all(np.diff(res.discharged_mass) >= -1e-12 * res.box_mass)
    assert np.all(np.diff(res.broken_bonds) >= 0)
    assert np.all(res.broken_in_box <= res.broken_bonds)
    np.testing.assert_array_equal(res.broken_tensile + res.broken_shear, res.broken_bonds)
    assert res.flow_rate() > 0.0


def test_light_case_breaks_less(scene, heavy):
    light = bc.run_case(scene, 1.0, "light")
    assert light.outside_before_open == 0
    np.testing.assert_allclose(light.present_mass + light.removed_mass, light.box_mass, rtol=1e-12)
    # same bond strength, ten times the weight: the heavy grains break more bonds
    assert heavy.broken_bonds[-1] > light.broken_bonds[-1]
    arch = bc.arch_geometry(light.snapshots["final"], scene)
    assert arch["span"] >= scene.door[1] - scene.door[0] - 1e-12
    assert arch["span"] <= scene.width


def test_remove_particles_keeps_state(scene):
    model = bc.make_model(scene)
    model.step(300)
    keep = np.ones(model.particles.n, dtype=bool)
    keep[scene.grain == 0] = False  # drop one whole grain
    before = (model.time, model.step_count, model.time_step)
    position = model.particles.position.copy()
    velocity = model.particles.velocity.copy()
    b = model.bonds
    kb = keep[b.i] & keep[b.j]
    force = b.force[kb].copy()
    new = bc.remove_particles(model, keep)
    assert new.particles.n == int(keep.sum())
    assert (new.time, new.step_count, new.time_step) == before
    np.testing.assert_array_equal(new.particles.position, position[keep])
    np.testing.assert_array_equal(new.particles.velocity, velocity[keep])
    assert new.bonds.n == int(kb.sum())
    np.testing.assert_array_equal(new.bonds.force, force)
    new.step(50)  # and it goes on stepping
    assert np.all(np.isfinite(new.particles.position))
