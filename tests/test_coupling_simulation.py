"""coupling.Simulation: the dry loop costs nothing extra, the coupled loop obeys the physics."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice import fluid, geometry, solid
from particle_lattice.coupling import (
    AtTimes,
    Every,
    FacePressure,
    PermeabilityLaw,
    PoreFluid,
    RemeshPolicy,
    Simulation,
)
from particle_lattice.coupling import exchange as ex

R, T = 0.005, 0.01
WATER = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)


def lattice_model(nx=8, ny=8, young=20e9, **options):
    micro = solid.triangular_micro_parameters(
        young, 0.2, 2700.0, 1e12, 1e12, 30.0, radius=R, thickness=T
    )
    pk = geometry.triangular_lattice(nx, ny, R)
    bond = solid.BondClass(micro.kn, micro.ks, micro.kr)
    return solid.LatticeModel.from_packing(pk, bond, micro.particle_density, T, **options)


def test_dry_simulation_steps_exactly_as_the_model_and_fires_actions_on_time():
    a, b = lattice_model(), lattice_model()
    rng = np.random.default_rng(0)
    v = rng.normal(scale=1e-3, size=a.particles.velocity.shape)
    for m in (a, b):
        m.particles.velocity[:] = v
        m.invalidate()
    sim = Simulation(b)
    seen = []
    sim.add_action(Every(7), lambda view: seen.append(view.step))
    sim.add_action(AtTimes((30.5 * b.time_step,)), lambda view: seen.append(-view.step))
    sim.run(steps=50)
    a.step(50)
    assert np.array_equal(a.particles.position, b.particles.position)
    assert np.array_equal(a.particles.velocity, b.particles.velocity)
    assert seen == [7, 14, 21, 28, -31, 35, 42, 49]


def test_an_action_that_stops_ends_the_run_after_its_step_and_the_next_run_goes_on():
    sim = Simulation(lattice_model(4, 4))
    seen = []

    def action(view):
        seen.append(view.step)
        if view.step == 15:
            sim.stop()

    sim.add_action(Every(5), action)
    assert sim.run(steps=40) is False
    assert sim.step == 15
    assert seen == [5, 10, 15]
    assert sim.run(steps=7) is True  # a new run is not stopped by the old request
    assert sim.step == 22
    assert seen == [5, 10, 15, 20]


def test_the_view_is_read_only():
    sim = Simulation(lattice_model(4, 4))
    views = []
    sim.add_action(Every(1), views.append)
    sim.run(steps=1)
    with pytest.raises(ValueError, match="read-only"):
        views[0].position[0, 0] = 1.0


def test_a_pore_fluid_needs_the_thickness():
    m = lattice_model(4, 4)
    bare = solid.LatticeModel(m.particles, m.bonds, m.classes)
    with pytest.raises(ValueError, match="thickness"):
        Simulation(bare, PoreFluid(WATER, PermeabilityLaw(0.0)))


def test_the_fluid_lowers_the_stable_step_of_a_soft_rock_and_a_larger_step_is_refused():
    dry = lattice_model(young=1e9)
    dry_limit = dry.stable_time_step()
    model = lattice_model(young=1e9)
    sim = Simulation(model, PoreFluid(WATER, PermeabilityLaw(0.0)))
    coupled = model.stable_time_step()
    # K_f / phi is 25 x the skeleton's modulus; the limit falls below the dry one (which the
    # rotational branch sets) and below the fluid's own undrained frequency
    lam = ex.undrained_eigenvalue(sim.link.mesh, sim.link.flow.pore_volume, WATER.bulk_modulus,
                                  model.particles.mass, T)  # fmt: skip
    assert coupled < 0.8 * dry_limit
    assert coupled <= 2.0 / np.sqrt(lam)
    assert model.time_step == pytest.approx(solid.DEFAULT_SAFETY * coupled)
    with pytest.raises(solid.UnstableTimeStep, match="undrained stiffness"):
        Simulation(lattice_model(young=1e9), PoreFluid(WATER, PermeabilityLaw(0.0)),
                   time_step=0.9 * dry_limit)  # fmt: skip
    assert sim.step == 0


def test_uniform_pore_pressure_leaves_an_unloaded_lattice_at_rest():
    # the fluid at the ambient pressure everywhere pushes nothing
    model = lattice_model(6, 6)
    sim = Simulation(model, PoreFluid(WATER, PermeabilityLaw(1e-12), pressure=3e6,
                                      ambient_pressure=3e6))  # fmt: skip
    x0 = model.particles.position.copy()
    sim.run(steps=200)
    assert np.abs(model.particles.position - x0).max() < 1e-12 * R
    assert np.allclose(sim.link.flow.pressure, 3e6, rtol=1e-12)


def test_undrained_compression_of_a_sealed_sample_gives_the_biot_pressure():
    # A square of rock compressed between fixed base and a loaded top, sides held (rollers),
    # k = 0: at equilibrium the pressure is uniform and p = K_f eps_v / phi, with
    # sigma = M eps + p (Biot alpha = 1); the lattice is a square one (exactly 1D response).
    from particle_lattice.verification import terzaghi as tz

    model, mesh, load, top, x0 = tz._column(6)
    sim = Simulation(model, PoreFluid(tz.FLUID, PermeabilityLaw(0.0), mesh=mesh),
                     external_force=load)  # fmt: skip
    sim.run(steps=3000)
    p = sim.link.flow.pressure
    phi = float(np.median(sim.link.porosity()))
    expected = tz.LOAD / (1.0 + phi * (tz.KN / tz.THICKNESS) / tz.FLUID.bulk_modulus)
    assert np.allclose(p, expected, rtol=1e-3)
    assert np.ptp(p) < 1e-4 * expected


@pytest.mark.parametrize("incremental", [True, False])  # repair by flips, or triangulate anew
@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 1000))
def test_fluid_mass_is_conserved_through_remeshes_of_a_shaken_lattice(incremental, seed):
    model = lattice_model(8, 8)
    rng = np.random.default_rng(seed)
    model.particles.velocity[:] = rng.normal(scale=2.0, size=model.particles.velocity.shape)
    model.invalidate()
    p0 = rng.uniform(0.0, 2e6, model.particles.n)
    spec = PoreFluid(WATER, PermeabilityLaw(1e-13), pressure=p0,
                     remesh=RemeshPolicy(min_angle=0.0, max_displacement=1e-3,
                                         incremental=incremental))  # fmt: skip
    sim = Simulation(model, spec)
    worst = 0.0
    for _ in range(20):
        sim.run(steps=2)
        worst = max(worst, sim.link.flow.balance().relative_error)
    assert sim.link.remeshes >= 5
    assert worst < 1e-12


def test_a_uniform_velocity_changes_nothing_in_a_saturated_lattice():
    # Galilean invariance: the same saturated lattice at rest and drifting at 3 m/s give the
    # same pressures, pore volumes and relative motion (to the round-off of the positions)
    p0 = np.linspace(1e5, 2e6, 36)
    runs = []
    for drift in ((0.0, 0.0), (3.0, -2.0)):
        model = lattice_model(6, 6)
        model.particles.velocity[:] = drift
        model.invalidate()
        sim = Simulation(model, PoreFluid(WATER, PermeabilityLaw(1e-13), pressure=p0,
                                          remesh=RemeshPolicy(max_displacement=1e9)))  # fmt: skip
        sim.run(steps=30)
        x = model.particles.position - np.asarray(drift) * model.time
        runs.append((sim.link.flow.pressure.copy(), sim.link.flow.pore_volume.copy(), x))
    (pa, va, xa), (pb, vb, xb) = runs
    assert np.allclose(pb, pa, rtol=0, atol=1e-5 * np.abs(pa).max())
    assert np.allclose(vb, va, rtol=1e-7)
    assert np.allclose(xb, xa, rtol=0, atol=1e-9 * R)


def test_a_face_pressure_pushes_a_hole_wall_outward():
    pk = geometry.triangular_lattice(20, 20, R)
    centre = pk.position.mean(axis=0)
    pk, _ = geometry.remove_in_circles(pk, [centre], [4.5 * R])
    micro = solid.triangular_micro_parameters(20e9, 0.2, 2700.0, 1e12, 1e12, 30.0,
                                              radius=R, thickness=T)  # fmt: skip
    model = solid.LatticeModel.from_packing(pk, solid.BondClass(micro.kn, micro.ks, micro.kr),
                                            micro.particle_density, T)  # fmt: skip
    x = model.particles.position
    mesh = geometry.delaunay_mesh(geometry.Packing(x, model.particles.radius))
    b = mesh.boundary_nodes
    wall = b[np.linalg.norm(x[b] - centre, axis=1) < 8 * R]  # the hole's boundary nodes
    spec = PoreFluid(fluid.Liquid(bulk_modulus=1e4), PermeabilityLaw(0.0),
                     face_pressures=(FacePressure(wall, 1e7),))  # fmt: skip
    sim = Simulation(model, spec)
    f = sim.link.force
    radial = np.einsum("ij,ij->i", f[wall], x[wall] - centre)
    assert np.all(radial[np.abs(f[wall]).sum(axis=1) > 0] > 0)
    total = np.abs(f).sum()
    assert np.abs(f.sum(axis=0)).max() < 1e-9 * total  # the hole pushes symmetrically
    # virial of the push: sum F . (x - c) = 2 p t A_hole exactly (the hole polygon through the
    # wall centres: the boundary faces close it; interior pressures are zero)
    m = sim.link.mesh
    hole = np.flatnonzero(np.all(np.isin(m.sides, wall), axis=1) & np.any(m.side_triangles < 0, 1))
    a, b = m.sides[hole, 0], m.sides[hole, 1]
    mesh_on_left = m.side_triangles[hole, 0] >= 0
    a, b = np.where(mesh_on_left, a, b), np.where(mesh_on_left, b, a)
    xa, xb = m.points[a] - centre, m.points[b] - centre
    area = -0.5 * np.sum(xa[:, 0] * xb[:, 1] - xa[:, 1] * xb[:, 0])  # clockwise loop
    virial = np.einsum("ij,ij->i", f, x - centre).sum()
    assert area > np.pi * (4.0 * R) ** 2
    assert virial == pytest.approx(2 * 1e7 * T * area, rel=1e-9)


def test_a_bond_that_separates_during_the_run_opens_its_side_by_the_cubic_law():
    # the permeability of intact sides is kept while the mesh moves; a bond separated during
    # the run must give its side the cubic law of the current opening from the next exchange
    model = lattice_model(6, 6)
    rng = np.random.default_rng(3)
    model.particles.velocity[:] = rng.normal(scale=0.5, size=model.particles.velocity.shape)
    model.invalidate()
    law = PermeabilityLaw(1e-18, residual_aperture=1e-6)
    sim = Simulation(model, PoreFluid(WATER, law, remesh=RemeshPolicy(max_displacement=1e9)))
    sim.run(steps=3)
    link = sim.link
    k_intact = link.flow.triangle_permeability.copy()
    assert np.allclose(k_intact[link.mesh.triangle_sides >= 0], 1e-18)
    bond = int(np.flatnonzero(link.bond_side >= 0)[len(link.bond_side) // 2])
    model.bonds.state[bond] = solid.SEPARATED
    sim.run(steps=2)
    side = link.bond_side[bond]
    open_sides = np.zeros(link.mesh.n_sides, dtype=bool)
    open_sides[side] = True
    expected = ex.side_permeability(law, link.mesh, model.particles.radius, open_sides=open_sides)
    k_tri = link.flow.triangle_permeability
    ts = link.mesh.triangle_sides
    assert np.array_equal(k_tri, expected[ts])
    assert expected[side] > 1e3 * 1e-18  # the crack conducts: w >= residual aperture 1 um


def _conductances(flow):
    return flow.state.operator.conductance.copy()


@pytest.mark.parametrize("seed", [0, 1])
def test_side_conductances_change_to_first_order_in_the_motion(seed):
    # what RemeshPolicy.conductance_motion neglects: on a lattice, a motion of delta r changes
    # a side's conductance by at most about 2.5 delta (60-degree cotangents, docs/coupling.md)
    model = lattice_model(10, 10)
    sim = Simulation(model, PoreFluid(WATER, PermeabilityLaw(1e-13), pressure=1e5))
    flow, mesh = sim.link.flow, sim.link.mesh
    c0 = _conductances(flow)
    direction = np.random.default_rng(seed).uniform(-1.0, 1.0, mesh.points.shape)
    change = []
    for delta in (1e-3, 5e-4):
        moved = mesh.moved(mesh.points + delta * R * direction)
        vp = ex.pore_volume(moved, sim.link.solid_volume, T)
        flow.move(moved, vp)
        c = _conductances(flow)
        change.append(np.abs(c - c0).max() / np.abs(c0).max())
        flow.move(mesh, ex.pore_volume(mesh, sim.link.solid_volume, T))
    assert 0 < change[0] < 3e-3
    assert change[1] / change[0] == pytest.approx(0.5, rel=0.05)  # first order
    # kept conductances stay what they were, and a new permeability cannot be kept
    flow.move(mesh.moved(mesh.points + 1e-3 * R * direction),
              ex.pore_volume(mesh, sim.link.solid_volume, T), keep_conductances=True)  # fmt: skip
    assert np.array_equal(_conductances(flow), c0)
    with pytest.raises(ValueError, match="keep_conductances"):
        flow.move(mesh, ex.pore_volume(mesh, sim.link.solid_volume, T), permeability=1e-12,
                  keep_conductances=True)  # fmt: skip


def test_kept_conductances_change_the_pressures_by_the_order_of_the_tolerance():
    # a shaken saturated lattice with the conductances taken every step, and kept while the
    # particles move less than 1e-3 or 1e-2 of a radius: mass conserved to round-off in each,
    # pressures within the neglected change of the conductances, fewer operator builds
    runs = {}
    for motion in (0.0, 1e-3, 1e-2):
        model = lattice_model(8, 8)
        rng = np.random.default_rng(4)
        model.particles.velocity[:] = rng.normal(scale=2.0, size=model.particles.velocity.shape)
        model.invalidate()
        left = geometry.boundary_strip(model.particles.position, "left", 0.1 * R)
        policy = RemeshPolicy(max_displacement=1e9, conductance_motion=motion)
        spec = PoreFluid(WATER, PermeabilityLaw(1e-13), pressure=rng.uniform(1e5, 2e6, 64),
                         pressure_bcs=(fluid.PressureBC(left, 0.0),), remesh=policy)  # fmt: skip
        sim = Simulation(model, spec)
        builds = sim.link.flow.state.versions["operator"]
        sim.run(steps=300)
        flow = sim.link.flow
        assert flow.balance().relative_error < 1e-12
        runs[motion] = (flow.pressure.copy(), flow.state.versions["operator"] - builds)
    p_ref, builds_ref = runs[0.0]
    assert builds_ref == 300
    scale = np.abs(p_ref).max()
    for motion in (1e-3, 1e-2):
        p, builds = runs[motion]
        assert builds < builds_ref
        assert np.abs(p - p_ref).max() < 0.1 * motion * scale  # 3.5e-5, 2.5e-4 measured
    assert runs[1e-2][1] < runs[1e-3][1]


def test_a_non_finite_solid_state_stops_a_coupled_run_with_the_solid_diagnosis():
    # the solid checks every check_interval steps (counted across its one-step calls); a NaN
    # that reaches the exchange first is still reported as the solid's divergence
    model = lattice_model(6, 6)
    assert model.check_interval > 10
    sim = Simulation(model, PoreFluid(WATER, PermeabilityLaw(1e-13), pressure=1e5))
    sim.run(steps=5)
    model.particles.position[14, 0] = np.nan
    with pytest.raises(solid.SimulationDiverged, match="non-finite position at step") as err:
        sim.run(steps=5)
    assert err.value.quantity == "position"
    assert sim.step < 10
