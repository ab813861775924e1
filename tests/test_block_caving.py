"""Smoke run of the block-caving scene at a tiny size, with real checks of its bookkeeping."""

from __future__ import annotations

import numpy as np
import pytest

from coupling.scenes import block_caving as bc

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
    x, y = scene.positions[:, 0], scene.positions[:, 1]
    assert np.all((x - scene.radii >= -1e-12) & (x + scene.radii <= scene.width + 1e-12))
    assert np.all(y - scene.radii >= -1e-12)
    assert np.all(scene.grain[scene.pairs[:, 0]] == scene.grain[scene.pairs[:, 1]])
    # loosening: no two disks of different grains touch (gap of about one disk)
    d = np.linalg.norm(scene.positions[:, None, :] - scene.positions[None, :, :], axis=2)
    touch = d < (scene.radii[:, None] + scene.radii[None, :]) * 1.001
    other = scene.grain[:, None] != scene.grain[None, :]
    assert not np.any(touch & other)
    x0, x1 = scene.door
    assert 0.0 < x0 < x1 < scene.width
    assert np.isclose(x0 + x1, scene.width)


def test_same_seed_same_scene(scene):
    again = bc.build_scene(TINY)
    assert np.array_equal(again.positions, scene.positions)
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
    new = bc.remove_particles(model, keep)
    assert new.particles.n == int(keep.sum())
    assert new.time == model.time
    assert new.step_count == model.step_count
    assert new.time_step == model.time_step
    np.testing.assert_array_equal(new.particles.position, model.particles.position[keep])
    np.testing.assert_array_equal(new.particles.velocity, model.particles.velocity[keep])
    kb = keep[model.bonds.i] & keep[model.bonds.j]
    assert new.bonds.n == int(kb.sum())
    np.testing.assert_array_equal(new.bonds.force, model.bonds.force[kb])


def test_remove_nothing_continues_the_same_run(scene):
    """With every particle kept, the copy (histories carried over) steps like the original."""
    model = bc.make_model(scene)
    model.step(300)
    copy = bc.remove_particles(model, np.ones(model.particles.n, dtype=bool))
    model.step(200)
    copy.step(200)
    np.testing.assert_allclose(
        copy.particles.position,
        model.particles.position,
        rtol=0,
        atol=1e-9 * scene.config.radius_min,
    )
    np.testing.assert_allclose(
        copy.particles.velocity, model.particles.velocity, rtol=1e-6, atol=1e-9
    )
