"""No endless loops, states the fluid cannot have, and bad inputs: each refused with a message."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice.fluid import (
    BACKWARD_EULER,
    MAX_SUBSTEPS,
    DarcyFlow,
    Diagonal,
    Explicit,
    FlowStateError,
    IdealGas,
    InflowBC,
    Liquid,
    PressureBC,
    Theta,
)
from particle_lattice.geometry import Packing, delaunay_mesh, triangular_lattice

WATER = Liquid(bulk_modulus=2.2e9, viscosity=1.0e-3)
GAS = IdealGas(viscosity=1.8e-5, gamma=1.0, reference_pressure=1.0e5)


@pytest.fixture(scope="module")
def mesh():
    return delaunay_mesh(triangular_lattice(8, 8, 0.05))


def _left(mesh):
    return np.flatnonzero(mesh.points[:, 0] < mesh.points[:, 0].min() + 0.03)


def _same_state(flow, pressure, time, books):
    np.testing.assert_array_equal(flow.pressure, pressure)
    assert flow.time == time
    b = flow.balance()
    assert (b.inflow, b.outflow, b.removed) == books


def _snapshot(flow):
    b = flow.balance()
    return flow.pressure.copy(), flow.time, (b.inflow, b.outflow, b.removed)


# --- substep bounds ------------------------------------------------------------------------


def test_explicit_refuses_a_permeability_contrast_that_needs_1e12_substeps(mesh):
    k = np.full(mesh.n_sides, 1e-18)
    k[mesh.n_sides // 2] = 1e-6  # one open side: contrast 1e12
    flow = DarcyFlow(mesh, WATER, permeability=k, porosity=0.1, pressure_bcs=[])
    before = _snapshot(flow)
    with pytest.raises(ValueError, match=r"substeps .* max_substeps = 100000.*BACKWARD_EULER"):
        flow.advance(1.0)
    _same_state(flow, *before)
    # the implicit scheme takes the same step in one substep
    flow.scheme = BACKWARD_EULER
    assert flow.advance(1.0).substeps == 1


def test_explicit_refuses_a_sliver_node_and_gas_next_to_a_tiny_pore(mesh):
    pk = triangular_lattice(6, 6, 0.05)
    v = np.full(pk.n, 1e-3)
    m = delaunay_mesh(pk)
    v[m.n_nodes // 2] = 1e-21  # a sliver's pore volume: a stable step near 1e-21 s
    flow = DarcyFlow(m, WATER, permeability=1e-12, pore_volume=v)
    with pytest.raises(ValueError, match="substeps"):
        flow.advance(1e-3)
    gas = DarcyFlow(m, GAS, permeability=1e-12, pore_volume=v, pressure=1e9)
    with pytest.raises(ValueError, match="substeps"):
        gas.advance(1e-3)


def test_max_step_schemes_refuse_more_substeps_than_their_bound(mesh):
    for scheme in (Theta(1.0, max_step=1e-12), Diagonal(max_step=1e-12)):
        flow = DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.1, scheme=scheme)
        with pytest.raises(ValueError, match=r"1e\+12 substeps.*max_step"):
            flow.advance(1.0)
        assert flow.time == 0.0
    with pytest.raises(ValueError, match="max_substeps"):
        Explicit(max_substeps=0)


def test_substep_below_the_float_spacing_of_the_time_is_refused(mesh):
    # gas at t = 1e9 s: its re-evaluated substeps (about 1e-8 s) fall below the spacing of t
    # (1.2e-7 s), so t + h == t and the sub-cycling would never end
    flow = DarcyFlow(
        mesh,
        GAS,
        permeability=1e-6,
        porosity=0.1,
        pressure=1e5,
        pressure_bcs=[PressureBC(_left(mesh), 1e6)],
        time=1e9,
    )
    assert flow.stable_time_step() < 16 * np.spacing(1e9)
    with pytest.raises(ValueError, match="float spacings of the time"):
        flow.advance(1e-5)
    assert flow.time == 1e9
    with pytest.raises(ValueError, match="float spacings"):
        DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.1, time=1e9).advance(1e-12)


# --- states and boundary values ------------------------------------------------------------


@pytest.mark.parametrize("scheme", [Explicit(), BACKWARD_EULER, Diagonal()])
def test_extraction_below_zero_density_names_the_node_and_restores_the_state(mesh, scheme):
    node = mesh.n_nodes // 2
    flow = DarcyFlow(
        mesh,
        WATER,
        permeability=1e-15,
        porosity=0.1,
        inflow_bcs=[InflowBC([node], -1.0)],  # 1 m^3/s out of a node holding ~1e-4 m^3
        scheme=scheme,
    )
    before = _snapshot(flow)
    with pytest.raises(FlowStateError, match=rf"node {node} .*p_ref - B"):
        flow.advance(1e-3)
    _same_state(flow, *before)


def test_boundary_values_the_fluid_cannot_have_are_refused_when_applied(mesh):
    left = _left(mesh)
    late = PressureBC(left, lambda t: 1e6 if t < 1.0 else -3e9)  # below p_ref - B after 1 s
    flow = DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.1, pressure_bcs=[late])
    flow.scheme = BACKWARD_EULER
    flow.advance(0.5)
    with pytest.raises(ValueError, match=rf"node {left[0]} gives -3000000000.0 Pa .*p_ref - B"):
        flow.advance(1.0)
    assert flow.time == 0.5
    gas_bc = PressureBC(left, lambda t: 1e5 if t < 1.0 else 0.0)
    gas = DarcyFlow(
        mesh, GAS, permeability=1e-12, porosity=0.1, pressure=1e5, pressure_bcs=[gas_bc]
    )
    gas.scheme = BACKWARD_EULER
    with pytest.raises(ValueError, match="a gas needs p > 0"):
        gas.advance(2.0)  # before: "Factor is exactly singular" from SuperLU


def test_boundary_condition_on_a_node_in_no_triangle_is_refused():
    pk = triangular_lattice(6, 6, 0.5)
    far = Packing(np.vstack([pk.position, [[40.0, 40.0]]]), np.append(pk.radius, 0.5))
    mesh = delaunay_mesh(far)
    lone = mesh.n_nodes - 1
    for bcs in (
        {"pressure_bcs": [PressureBC([lone], 1.0)]},
        {"inflow_bcs": [InflowBC([lone], 1.0)]},
    ):
        with pytest.raises(ValueError, match=f"node {lone} belongs to no triangle"):
            DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.1, **bcs)


def test_float_node_indices_are_refused_not_truncated(mesh):
    with pytest.raises(ValueError, match="integer node indices"):
        PressureBC([1.5, 2.0], 1.0)
    with pytest.raises(ValueError, match="integer node indices"):
        InflowBC(np.array([3.7]), 1.0)
    with pytest.raises(ValueError, match="booleans"):
        PressureBC(np.zeros(mesh.n_nodes, dtype=bool), 1.0)
    assert PressureBC(np.array([2.0, 3.0]), 1.0).nodes.tolist() == [2, 3]


def test_relative_error_is_round_off_in_a_closed_domain_at_rest(mesh):
    for fluid, p in ((WATER, 1e6), (GAS, 2e5)):
        flow = DarcyFlow(mesh, fluid, permeability=1e-12, porosity=0.1, pressure=p)
        flow.scheme = BACKWARD_EULER
        for _ in range(3):
            flow.advance(10.0)
        b = flow.balance()
        assert b.relative_error <= 1e-13  # it read 1.0: the change was itself round-off
        assert b.relative_error == abs(b.error) / max(b.stored, b.initial)


# --- fuzz: advance either finishes within its bound or refuses ------------------------------


@settings(max_examples=40, deadline=None)
@given(
    log_dt=st.floats(-9, 3),
    log_contrast=st.floats(0, 12),
    log_volume=st.floats(-16, -2),
    pressure=st.floats(-3e9, 3e9),
    gas=st.booleans(),
    extraction=st.floats(-1e-3, 1e-3),
    log_time=st.floats(-3, 12),
    seed=st.integers(0, 2**16),
)
def test_explicit_advance_finishes_within_its_bound_or_refuses(
    log_dt, log_contrast, log_volume, pressure, gas, extraction, log_time, seed
):
    mesh = delaunay_mesh(triangular_lattice(5, 5, 0.05))
    rng = np.random.default_rng(seed)
    k = 1e-14 * 10 ** (log_contrast * rng.random(mesh.n_sides))
    v = 10**log_volume * (0.5 + rng.random(mesh.n_nodes))
    fluid = GAS if gas else WATER
    p0 = abs(pressure) + 1.0 if gas else pressure
    try:
        flow = DarcyFlow(
            mesh,
            fluid,
            permeability=k,
            pore_volume=v,
            pressure=p0,
            inflow_bcs=[InflowBC([mesh.n_nodes // 2], extraction)],
            scheme=Explicit(max_substeps=2000),
            time=10**log_time,
        )
    except ValueError:
        return  # refused at construction (e.g. a liquid below p_ref - B): nothing to advance
    before = _snapshot(flow)
    try:
        report = flow.advance(10**log_dt)
    except (ValueError, FlowStateError):
        _same_state(flow, *before)
        return
    assert 1 <= report.substeps <= 2000
    assert flow.time == pytest.approx(before[1] + 10**log_dt, rel=1e-9)
    assert np.all(np.isfinite(flow.pressure))


def test_default_bound_is_documented():
    assert Explicit().max_substeps == MAX_SUBSTEPS == BACKWARD_EULER.max_substeps
