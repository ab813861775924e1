"""Blast scenes: the embedded examples parse and build, holes fire on time, the books close."""

from __future__ import annotations

import math

import numpy as np
import pytest

from particle_lattice import coupling
from particle_lattice.coupling import blast as bl
from particle_lattice.coupling.examples import example_text

TINY = """
[scene]
name = "tiny-blast"
thickness = 1.0

[packing]
kind = "triangular"
radius = 0.005
nx = 34
ny = 40

[material]
kind = "continuum"
young = 60e9
poisson = 0.25
density = 2700.0
tensile_strength = 10e6
cohesion = 30e6
friction_angle = 45.0

[[blastholes]]
centre = [0.085, 0.17]
radius = 0.022

[[blastholes]]
centre = [0.255, 0.17]
radius = 0.022
delay = 2e-5

[blast]
law = "{law}"
peak = 3e8
decay_time = 1e-4
gas_into_cracks = {gas}

[[blast.vent]]
region = {{ kind = "strip", side = "top", width = 0.006 }}

[output]
every = 20
history_every = 5

[run]
steps = {steps}
"""


def _run(tmp_path, law="linear", gas="false", steps=60):
    text = TINY.format(law=law, gas=gas, steps=steps)
    scene = coupling.parse_scene(text)
    run = coupling.SceneRun(scene, text, str(tmp_path / "out.h5"))
    run.run()
    return run


@pytest.mark.parametrize("name", ["single-hole", "two-holes", "bench-blast", "bench-section"])
def test_examples_parse_and_name_their_holes(name):
    scene = coupling.parse_scene(example_text(name))
    assert scene.blastholes
    assert scene.fluid is None
    assert coupling.scene.scene_to_toml(scene)  # round trip of the new tables


def test_second_hole_is_ambient_until_its_delay_and_the_energy_books_close(tmp_path):
    run = _run(tmp_path)
    h = coupling.open_results(run.path).history()
    t = h["time"]
    before = t < 2e-5 - 1e-12
    assert np.all(h["hole1_pressure"][before] == 1e5)
    assert np.all(h["hole1_pressure"][~before & (t > 0)] > 1e8)
    assert np.all(h["hole0_pressure"][t > 0] > 1e8)
    # the pressure work on the rock balances its kinetic, stored and dissipated energies
    e = run.sim.model.energy()
    assert e.external_work > 0
    assert abs(e.balance_error) < 0.01 * e.external_work
    # the work booked by the coupling is the model's external work (same forces, same steps)
    assert run.sim.link.work_on_solid == pytest.approx(e.external_work, rel=0.02)


def test_damage_history_reads_the_frames_and_ends_at_the_final_damage(tmp_path):
    run = _run(tmp_path)
    m = run.sim.model
    h = run.sim.holes[0]
    with coupling.open_results(run.path) as res:
        hist = bl.damage_history(res, h.hole.centre, h.hole.radius, 0.01)
        assert hist["time"].shape == (res.n_frames,)
    assert hist["crack_length"][0] == 0.0  # nothing broken at the start
    assert np.all(np.diff(hist["crack_length"]) >= 0)  # separated bonds stay separated
    last = bl.hole_damage(
        m.particles.position, m.bonds.i, m.bonds.j, m.bonds.state == 2, h.hole.centre,
        h.hole.radius, 0.01,
    )  # fmt: skip
    assert hist["crack_length"][-1] == pytest.approx(last.crack_length, rel=1e-6)
    assert np.array_equal(hist["crack_count"][-1], last.crack_count)


def test_explosion_gas_mass_is_conserved_between_holes_rock_and_vent(tmp_path):
    run = _run(tmp_path, law="gas", gas="true", steps=40)
    flow = run.sim.link.flow
    bal = flow.balance()
    holes = run.sim.holes
    assert all(h.fired for h in holes)
    fired = sum(h.charge_mass for h in holes)
    # the products entered the flow as the holes' inflow, all of them
    assert bal.inflow == pytest.approx(fired, rel=1e-12)
    # and are now in the holes, in the rock or vented: the flow's books close
    assert abs(bal.error) < 1e-9 * fired
    in_holes = sum(h.mass for h in holes)
    vented = float(np.sum(flow.prescribed_outflow))
    assert 0 < in_holes < fired
    assert abs(vented) < 0.1 * fired  # net: air may enter where the rock dilates
    in_rock = bal.stored - in_holes
    assert in_rock > bal.initial  # the gas did enter the cracks
    # the hole's gas is one body: its wall nodes share one pressure, the one on its faces
    for h in holes:
        assert np.ptp(flow.pressure[h.wall]) <= 1e-9 * h.pressure
        assert h.pressure > 1e5


def test_restart_of_a_blast_continues_bit_for_bit(tmp_path):
    text = TINY.format(law="gas", gas="true", steps=30)
    scene = coupling.parse_scene(text)
    whole = coupling.SceneRun(scene, text, str(tmp_path / "whole.h5"))
    whole.run()
    part = coupling.SceneRun(scene, text, str(tmp_path / "part.h5"))
    part.sim.add_action(coupling.Every(15), lambda v: part.request_stop())
    part.run()
    again = coupling.SceneRun.restart(str(tmp_path / "part.h5"))
    again.run()
    for a, b in zip(whole.sim.holes, again.sim.holes, strict=True):
        assert a.state() == b.state()
    assert np.array_equal(whole.sim.model.particles.position, again.sim.model.particles.position)


def test_blast_scene_refuses_a_fluid_table_and_a_charge_larger_than_the_hole():
    text = TINY.format(law="linear", gas="false", steps=10)
    with pytest.raises(coupling.SceneError, match="fluid"):
        coupling.parse_scene(text + '\n[fluid]\nkind = "gas"\n[fluid.permeability]\nmatrix = 0.0\n')
    bad = text.replace(
        "radius = 0.022\n\n[[blastholes]]", "radius = 0.022\ncharge_radius = 0.03\n\n[[blastholes]]"
    )
    with pytest.raises(coupling.SceneError, match="charge_radius"):
        coupling.parse_scene(bad)


def test_kanchibotla_crushed_zone_of_the_single_hole_example():
    scene = coupling.parse_scene(example_text("single-hole"))
    hole = scene.blastholes[0]
    p = bl.EXPLOSIVES[scene.blast.explosive].borehole_pressure
    # UCS of the Mohr-Coulomb material with tension cut-off: 2 c cos(phi) / (1 - sin(phi))
    m = scene.material
    phi = math.radians(m.friction_angle)
    ucs = 2 * m.cohesion * math.cos(phi) / (1 - math.sin(phi))
    rc = bl.crushed_zone_radius_kanchibotla(hole.radius, p, ucs)
    assert rc == pytest.approx(hole.radius * math.sqrt(p / ucs))
    assert hole.radius < rc < 10 * hole.radius
