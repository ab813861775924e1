"""Implicit gas in dry rock: the Newton unknowns are the nodes the gas can reach.

A free node whose sides all have zero conductance and that has no inflow keeps its pressure
exactly over a substep; the Newton system is the block of the other free nodes
(`fluid._solver.GasBlock`). These tests check that the block is that set, that leaving the
other nodes out changes nothing but round-off against solving every free node, and that the
books still close.
"""

import numpy as np

from particle_lattice.fluid import DarcyFlow, IdealGas, InflowBC, PressureBC, Theta
from particle_lattice.geometry import delaunay_mesh, triangular_lattice

GAS = IdealGas(viscosity=2e-5, gamma=1.3, reference_pressure=1e5)
SPACING = 0.01


def _cracked_flow(inflow=None):
    """Gas at 1e5 Pa in rock of zero permeability, a hole at 1e8 Pa and one radial crack."""
    mesh = delaunay_mesh(triangular_lattice(14, 14, SPACING))
    centre = mesh.points.mean(axis=0)
    hole = np.flatnonzero(np.linalg.norm(mesh.points - centre, axis=1) < 1.1 * SPACING)
    mid = 0.5 * (mesh.points[mesh.sides[:, 0]] + mesh.points[mesh.sides[:, 1]]) - centre
    crack = np.flatnonzero((mid[:, 0] > 0) & (np.abs(mid[:, 1]) < 0.3 * SPACING))
    k = np.zeros(mesh.n_sides)
    k[crack] = 1e-9
    flow = DarcyFlow(mesh, GAS, permeability=k, porosity=0.01, pressure=1e5,
                     pressure_bcs=[PressureBC(hole, 1e8)],
                     inflow_bcs=[] if inflow is None else [inflow],
                     scheme=Theta(1.0))  # fmt: skip
    return flow, hole, crack


def _crack_nodes(flow, hole, crack):
    nodes = np.unique(flow.mesh.sides[crack])
    return np.setdiff1d(nodes, hole)


def _never(block, max_reuse_iterations):
    return None


def _every_free_node(gas_block):
    return lambda state, source: gas_block(state, np.ones_like(source))


def test_block_is_the_free_nodes_on_conducting_sides():
    flow, hole, crack = _cracked_flow()
    state = flow.state
    block = flow._solver.gas_block(state, np.zeros(state.pressure.size))
    np.testing.assert_array_equal(block.rows, _crack_nodes(flow, hole, crack))
    # a node with an inflow joins the block though none of its sides conducts
    far = int(np.argmax(np.linalg.norm(flow.mesh.points - flow.mesh.points.mean(0), axis=1)))
    source = np.zeros(state.pressure.size)
    source[far] = 1e-9
    block = flow._solver.gas_block(state, source)
    assert far in block.rows
    assert block.size == _crack_nodes(flow, hole, crack).size + 1


def test_block_solve_matches_the_solve_over_every_free_node():
    results = []
    for whole in (False, True):
        flow, hole, crack = _cracked_flow()
        solver = flow._solver
        if whole:  # every free node an unknown, as if each had an inflow, by the Python Newton
            solver.gas_block = _every_free_node(solver.gas_block)
            solver.fresh_envelope = _never
        p0 = flow.pressure.copy()
        for _ in range(5):
            flow.advance(2e-6)
        results.append((flow, p0))
    (blk, p0), (full, _) = results
    # the crack (a chain) is solved by the numba Newton with a fresh envelope factor at each
    # iteration (`fluid._gas_newton`), the whole free set by the Python Newton (`_never`):
    # two implementations of one scheme
    state = blk.state
    crack_block = blk._solver.gas_block(state, np.zeros(state.pressure.size))
    assert blk._solver.fresh_envelope(crack_block, 20) is not None
    np.testing.assert_allclose(blk.pressure, full.pressure, rtol=1e-10, atol=0)
    # the gas went up the crack, and nowhere else
    nodes = _crack_nodes(blk, hole, crack)
    assert np.all(blk.pressure[nodes] > 1.5e5)
    others = np.setdiff1d(blk.state.free, nodes)
    np.testing.assert_array_equal(blk.pressure[others], p0[others])
    assert blk.balance().exchange_relative_error <= 1e-12


def test_inflow_on_an_isolated_node_is_stored_there():
    mesh = delaunay_mesh(triangular_lattice(14, 14, SPACING))
    far = int(np.argmax(np.linalg.norm(mesh.points - mesh.points.mean(0), axis=1)))
    flow, hole, crack = _cracked_flow(InflowBC(np.array([far]), 1e-7))
    v0, p0 = flow.pore_volume[far], flow.pressure[far]
    h = 1e-5
    flow.advance(h)
    # no side of that node conducts: its gas is its own plus the inflow, r = r0 + q h / V
    r_expected = GAS.relative_density(p0) + 1e-7 * h / v0
    np.testing.assert_allclose(GAS.relative_density(flow.pressure[far]), r_expected, rtol=1e-12)
    assert flow.balance().exchange_relative_error <= 1e-12
