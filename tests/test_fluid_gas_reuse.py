"""Implicit gas: the kept factorisation preconditions conjugate gradients for each Newton system."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from particle_lattice.fluid import (
    BACKWARD_EULER,
    DarcyFlow,
    IdealGas,
    Liquid,
    PressureBC,
    Theta,
)
from particle_lattice.fluid.schemes import NEWTON_FORCING, NEWTON_FORCING_MAX, next_forcing
from particle_lattice.geometry import delaunay_mesh, triangular_lattice

GAS = IdealGas(viscosity=2e-5, gamma=1.3, reference_pressure=1e5)
WATER = Liquid(bulk_modulus=2.0e9, viscosity=1.0e-3)
SPACING = 0.01


def _hole_flow(max_reuse_iterations, side=16):
    """Gas at 1e5 Pa around a central hole held at 1e7 Pa, rock permeability 1e-15 m^2."""
    mesh = delaunay_mesh(triangular_lattice(side, side, SPACING))
    centre = mesh.points.mean(axis=0)
    hole = np.flatnonzero(np.linalg.norm(mesh.points - centre, axis=1) < 1.5 * SPACING)
    return DarcyFlow(
        mesh,
        GAS,
        permeability=1e-15,
        porosity=0.02,
        pressure=1e5,
        pressure_bcs=[PressureBC(hole, 1e7)],
        scheme=Theta(1.0, max_reuse_iterations=max_reuse_iterations),
    )


def _crack_sides(mesh, n_cracks=3):
    """Sides along ``n_cracks`` radial lines from the centre, nearest the centre first."""
    centre = mesh.points.mean(axis=0)
    mid = 0.5 * (mesh.points[mesh.sides[:, 0]] + mesh.points[mesh.sides[:, 1]]) - centre
    out = []
    for angle in np.linspace(0, 2 * np.pi, n_cracks, endpoint=False) + 0.3:
        u = np.array([np.cos(angle), np.sin(angle)])
        along, off = mid @ u, np.abs(mid @ np.array([-u[1], u[0]]))
        sel = np.flatnonzero((along > 0) & (off < 0.6 * SPACING))
        out.append(sel[np.argsort(along[sel])])
    return out


def _run_cracking(flow, steps, dt=1e-6):
    """Crack growth with the coupling's changes; returns the Newton iterations.

    Every step one more side of each crack opens (1e-11 m^2), the nodes move a little (pore
    volume with them) and the pore volume changes again.
    """
    rng = np.random.default_rng(4)
    k = np.full(flow.mesh.n_sides, 1e-15)
    cracks = _crack_sides(flow.mesh)
    x = flow.mesh.points.copy()
    newton = 0
    for s in range(steps):
        for crack in cracks:
            k[crack[s]] = 1e-11
        flow.set_permeability(k)
        x = x + rng.uniform(-1e-6, 1e-6, x.shape) * SPACING
        moved = flow.mesh.moved(x)
        flow.move(moved, 0.02 * flow.thickness * moved.nodal_areas)
        flow.set_pore_volume(flow.pore_volume * (1 + 1e-4 * rng.uniform(-1, 1, x.shape[0])))
        newton += flow.advance(dt).newton_iterations
    return newton


def test_reuse_agrees_with_fresh_factorisations_and_factorises_less():
    steps = 6
    fresh, reuse = _hole_flow(0), _hole_flow(20)
    newton_fresh = _run_cracking(fresh, steps)
    newton_reuse = _run_cracking(reuse, steps)
    # the fresh path factorises at every Newton iteration (no step split in this case)
    assert fresh.factorizations == newton_fresh
    assert fresh.solver_iterations == 0
    # same answer to the Newton tolerance (1e-12 relative update) ...
    np.testing.assert_allclose(reuse.pressure, fresh.pressure, rtol=1e-10, atol=0)
    scale = np.abs(fresh.prescribed_outflow).max()
    np.testing.assert_allclose(
        reuse.prescribed_outflow, fresh.prescribed_outflow, rtol=0, atol=1e-10 * scale
    )
    # ... the books close to solver tolerance, and the per-node split matches them ...
    for flow in (fresh, reuse):
        balance = flow.balance()
        assert balance.exchange_relative_error <= 1e-12
        assert abs(flow.prescribed_outflow.sum() - balance.outflow) <= 1e-13 * scale
    # ... with far fewer factorisations than Newton iterations (measured 1 against 29)
    assert reuse.factorizations < newton_reuse / 2
    assert reuse.solver_iterations > 0


def test_bound_of_one_iteration_refactorises_more():
    tight, loose = _hole_flow(1), _hole_flow(20)
    _run_cracking(tight, 4)
    _run_cracking(loose, 4)
    assert tight.factorizations > loose.factorizations
    np.testing.assert_allclose(tight.pressure, loose.pressure, rtol=1e-10, atol=0)


def test_gas_krylov_solve_meets_the_forcing_with_the_old_factors():
    """A Newton system with factors of a Jacobian at another pressure.

    Conjugate gradients meet the residual target and compute no new factorisation.
    """
    flow = _hole_flow(20)
    flow.advance(1e-6)  # factorises the Jacobian at the first Newton iterate
    state, solver = flow.state, flow._solver
    f0, it0 = solver.factorizations, solver.iterations
    rng = np.random.default_rng(2)
    p = state.pressure * (1 + 0.01 * rng.uniform(-1, 1, state.pressure.shape))
    block = solver.gas_block(state, np.zeros(state.pressure.size))
    rows = block.rows
    data = block.matrix_data(1e-6, state.volume[rows] / (GAS.gamma * p[rows]))
    rhs = rng.standard_normal(rows.size)
    x = solver.solve_gas(block, 1e-6, 1.0, data, rhs, 20, NEWTON_FORCING)
    a = block.matrix(data)
    assert np.linalg.norm(a @ x - rhs) <= NEWTON_FORCING * np.linalg.norm(rhs)
    assert solver.factorizations == f0
    assert 0 < solver.iterations - it0 <= 20
    # a new step h has no factors of its own: a fresh factorisation, solved directly
    x = solver.solve_gas(block, 2e-6, 1.0, data, rhs, 20, NEWTON_FORCING)
    assert solver.factorizations == f0 + 1


def test_liquid_bound_zero_refactorises_every_changed_matrix():
    mesh = delaunay_mesh(triangular_lattice(10, 10, SPACING))
    left = np.flatnonzero(mesh.points[:, 0] < 0.5 * SPACING)
    flows = [
        DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.2,
                  pressure_bcs=[PressureBC(left, 1e6)], scheme=scheme)
        for scheme in (Theta(1.0, max_reuse_iterations=0), BACKWARD_EULER)
    ]  # fmt: skip
    for flow in flows:
        for _ in range(3):
            flow.set_pore_volume(flow.pore_volume * 1.001)
            flow.advance(1.0)
    assert flows[0].factorizations == 3
    assert flows[1].factorizations == 1
    np.testing.assert_allclose(flows[0].pressure, flows[1].pressure, rtol=1e-11, atol=1e-6)


def test_max_reuse_iterations_is_validated():
    Theta(max_reuse_iterations=0)
    with pytest.raises(ValueError, match="max_reuse_iterations must be an integer >= 0"):
        Theta(max_reuse_iterations=-1)
    with pytest.raises(ValueError, match="max_reuse_iterations must be an integer >= 0"):
        Theta(max_reuse_iterations=2.5)


@given(ratio=st.floats(0.0, 10.0), norm=st.floats(1e-30, 1e30))
def test_forcing_stays_in_its_bounds_and_tightens_with_the_residual(ratio, norm):
    """Eisenstat-Walker's second choice: 0.9 (||R_k|| / ||R_k-1||)^2, clipped to its bounds."""
    new = next_forcing(ratio * norm, norm)
    assert NEWTON_FORCING <= new <= NEWTON_FORCING_MAX
    raw = 0.9 * ratio**2
    assert new == pytest.approx(min(NEWTON_FORCING_MAX, max(NEWTON_FORCING, raw)), rel=1e-12)
    # a smaller residual never asks for a looser solve
    assert next_forcing(0.5 * ratio * norm, norm) <= new
