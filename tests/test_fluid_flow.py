import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice.fluid import (
    BACKWARD_EULER,
    CRANK_NICOLSON,
    BoreholePressure,
    DarcyFlow,
    Diagonal,
    Explicit,
    IdealGas,
    InflowBC,
    Liquid,
    PressureBC,
    Theta,
    flow_operator,
    pore_volume,
    steady_pressure,
)
from particle_lattice.fluid.reference import p1_steady, p1_transient_backward_euler
from particle_lattice.geometry import delaunay_mesh, triangular_lattice

WATER = Liquid(bulk_modulus=2.0e9, viscosity=1.0e-3)
GAS = IdealGas(viscosity=1.8e-5, gamma=1.0, reference_pressure=1.0e5)


@pytest.fixture(scope="module")
def mesh():
    rng = np.random.default_rng(1)
    pk = triangular_lattice(14, 12, 0.05)
    return delaunay_mesh(pk.position + rng.uniform(-0.01, 0.01, pk.position.shape))


def _left_right(mesh):
    x = mesh.points[:, 0]
    return np.flatnonzero(x < x.min() + 0.03), np.flatnonzero(x > x.max() - 0.03)


def _flow(mesh, fluid=WATER, scheme=None, **kw):
    left, right = _left_right(mesh)
    args = dict(
        permeability=1e-12,
        porosity=0.2,
        thickness=0.5,
        pressure=1e5 if fluid is GAS else 0.0,
        pressure_bcs=[PressureBC(left, 3e5 if fluid is GAS else 1e6)],
        inflow_bcs=[InflowBC(right[:3], 1e-9)],
    )
    args.update(kw)
    return DarcyFlow(mesh, fluid, scheme=scheme, **args)


# --- numpy references of one step ---------------------------------------------------------


def _neighbour_sums(mesh, cond_side, p, weight=None):
    """Per node: sum_b C (p_a - p_b) (optionally times a side weight)."""
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    w = np.ones(mesh.n_sides) if weight is None else weight
    f = w * cond_side * (p[i] - p[j])
    q = np.zeros(mesh.n_nodes)
    np.add.at(q, i, f)
    np.add.at(q, j, -f)
    return q


def test_explicit_liquid_step_matches_numpy(mesh):
    flow = _flow(mesh, scheme=Explicit(subcycle=False))
    p0 = flow.pressure.copy()
    dt = 0.5 * flow.stable_time_step()
    flow.advance(dt)
    q = _neighbour_sums(mesh, flow.operator.side_conductance, p0)
    inflow = np.zeros(mesh.n_nodes)
    inflow[flow.inflow_bcs[0].nodes] = 1e-9 / 3
    want = p0 + dt * WATER.bulk_modulus * (inflow - q) / flow.pore_volume
    f = flow.free_nodes
    np.testing.assert_allclose(flow.pressure[f], want[f], rtol=1e-13, atol=1e-9)


def test_explicit_gas_step_matches_numpy(mesh):
    flow = _flow(mesh, fluid=GAS, scheme=Explicit(subcycle=False), inflow_bcs=())
    p0 = flow.pressure.copy()
    dt = 0.5 * flow.stable_time_step()
    flow.advance(dt)
    r = GAS.relative_density(p0)
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    mass_out = _neighbour_sums(mesh, flow.operator.side_conductance, p0, 0.5 * (r[i] + r[j]))
    m = flow.pore_volume * r - dt * mass_out
    want = GAS.pressure_at(m / flow.pore_volume)
    f = flow.free_nodes
    np.testing.assert_allclose(flow.pressure[f], want[f], rtol=1e-13)


def test_diagonal_liquid_step_matches_numpy(mesh):
    flow = _flow(mesh, scheme=Diagonal(), inflow_bcs=())
    p0 = flow.pressure.copy()
    dt = 3.0 * flow.stable_time_step()
    flow.advance(dt)
    c = flow.operator.side_conductance
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    csum = np.bincount(i, c, mesh.n_nodes) + np.bincount(j, c, mesh.n_nodes)
    cp = np.bincount(i, c * p0[j], mesh.n_nodes) + np.bincount(j, c * p0[i], mesh.n_nodes)
    s = flow.pore_volume / WATER.bulk_modulus
    want = (s * p0 + dt * cp) / (s + dt * csum)
    f = flow.free_nodes
    np.testing.assert_allclose(flow.pressure[f], want[f], rtol=1e-13, atol=1e-9)


def test_stable_time_step_is_gershgorin(mesh):
    flow = _flow(mesh)
    c = np.abs(flow.operator.side_conductance)
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    csum = np.bincount(i, c, mesh.n_nodes) + np.bincount(j, c, mesh.n_nodes)
    f = flow.free_nodes
    want = np.min(flow.pore_volume[f] / (WATER.bulk_modulus * csum[f]))
    assert flow.stable_time_step() == pytest.approx(want, rel=1e-13)


# --- schemes: balance, stability, factorisation -------------------------------------------


@pytest.mark.parametrize(
    ("scheme", "tol"),
    [(Explicit(), 1e-12), (BACKWARD_EULER, 1e-10), (CRANK_NICOLSON, 1e-10)],
)
@pytest.mark.parametrize("fluid", [WATER, GAS])
def test_mass_balance_closes(mesh, scheme, tol, fluid):
    flow = _flow(mesh, fluid=fluid, scheme=scheme)
    dt = 20 * flow.stable_time_step()
    reports = [flow.advance(dt, report_substeps=True) for _ in range(5)]
    assert all(b.exchange_relative_error <= tol for r in reports for b in r.substep_balances)
    final = reports[-1].balance
    assert abs(final.stored - final.initial) > 0  # something happened
    assert final.exchange_relative_error <= tol
    assert final.relative_error <= final.exchange_relative_error
    assert final.inflow == pytest.approx(fluid.density * 1e-9 * 5 * dt, rel=1e-12)


def test_explicit_refuses_or_subcycles_a_large_step(mesh):
    strict = _flow(mesh, scheme=Explicit(subcycle=False))
    limit = 0.9 * strict.stable_time_step()
    with pytest.raises(ValueError, match="exceeds the explicit stable limit") as info:
        strict.advance(1.5 * limit)
    assert f"{1.5 * limit:.6g}" in str(info.value)
    assert f"{limit:.6g}" in str(info.value)
    report = _flow(mesh, scheme=Explicit()).advance(7.5 * limit)
    assert report.substeps == 8


def test_explicit_above_limit_grows_below_decays(mesh):
    # no boundary conditions: a random field must decay to its mean below the limit
    rng = np.random.default_rng(0)
    p0 = rng.normal(size=mesh.n_nodes) * 1e5
    for factor, grows in ((0.95, False), (1.6, True)):
        flow = DarcyFlow(
            mesh,
            WATER,
            permeability=1e-12,
            porosity=0.2,
            pressure=p0,
            scheme=Explicit(check_limit=False),
        )
        dt = factor * flow.stable_time_step()
        for _ in range(300):
            flow.advance(dt)
        spread = np.ptp(flow.pressure)
        assert (spread > np.ptp(p0)) == grows


def test_factorisation_reused_until_permeability_changes(mesh):
    flow = _flow(mesh, scheme=BACKWARD_EULER)
    for _ in range(4):
        flow.advance(1.0)
    assert flow.factorizations == 1
    # a doubled permeability: conjugate gradients preconditioned with the old factors
    flow.set_permeability(2e-12)
    twin = _flow(mesh, scheme=BACKWARD_EULER, permeability=2e-12, pressure=flow.pressure.copy())
    report = flow.advance(1.0)
    twin.advance(1.0)
    assert flow.factorizations == 1
    assert report.solver_iterations > 0
    np.testing.assert_allclose(flow.pressure, twin.pressure, rtol=0, atol=1e-12 * 1e6)
    # a change of four decades is beyond the reuse bound: a new factorisation
    flow.set_permeability(2e-8)
    assert flow.advance(1.0).factorizations == 1
    assert flow.factorizations == 2
    flow.advance(0.5)  # a new step size needs a new factorisation
    assert flow.factorizations == 3


def test_backward_euler_equals_scikit_fem_lumped(mesh):
    left, right = _left_right(mesh)
    flow = DarcyFlow(
        mesh,
        WATER,
        triangle_permeability=np.full(mesh.n_triangles, 1e-12),
        porosity=0.2,
        thickness=1.0,
        pressure=0.0,
        pressure_bcs=[PressureBC(left, 1e6), PressureBC(right, 0.0)],
        scheme=BACKWARD_EULER,
    )
    dt = 50 * flow.stable_time_step()
    for _ in range(6):
        flow.advance(dt)
    nodes = np.concatenate([left, right])
    values = np.concatenate([np.full(left.size, 1e6), np.zeros(right.size)])
    order = np.argsort(nodes)
    ref = p1_transient_backward_euler(
        mesh,
        1e-12 / WATER.viscosity,
        0.2 / WATER.bulk_modulus,
        np.zeros(mesh.n_nodes),
        nodes[order],
        values[order],
        dt,
        6,
        lumped=True,
    )
    np.testing.assert_allclose(flow.pressure, ref, rtol=0, atol=1e-8 * 1e6)


def test_gas_newton_converges_with_large_pressure_ratio(mesh):
    left, _ = _left_right(mesh)
    flow = DarcyFlow(
        mesh,
        IdealGas(gamma=1.4),
        permeability=1e-14,
        porosity=0.1,
        pressure=1e5,
        pressure_bcs=[PressureBC(left, 1e9)],
        scheme=BACKWARD_EULER,
    )
    dt = 1e3 * flow.stable_time_step()
    for _ in range(3):
        report = flow.advance(dt)
    assert report.newton_iterations < 40
    assert report.balance.exchange_relative_error <= 1e-9
    assert flow.pressure.min() >= 1e5 * (1 - 1e-9)
    assert flow.pressure.max() <= 1e9 * (1 + 1e-9)


def test_diagonal_scheme_bounded_for_huge_steps(mesh):
    flow = _flow(mesh, scheme=Diagonal(), inflow_bcs=())
    flow.advance(1e6 * flow.stable_time_step())
    assert flow.pressure.min() >= -1e-6
    assert flow.pressure.max() <= 1e6 * (1 + 1e-12)


@settings(max_examples=10, deadline=None)
@given(st.sampled_from(["explicit", "diagonal", "be", "cn"]), st.floats(-1e6, 1e7))
def test_uniform_pressure_stays_uniform(scheme_name, level):
    mesh = delaunay_mesh(triangular_lattice(8, 8, 0.05))
    scheme = {
        "explicit": Explicit(),
        "diagonal": Diagonal(),
        "be": BACKWARD_EULER,
        "cn": CRANK_NICOLSON,
    }[scheme_name]
    flow = DarcyFlow(mesh, WATER, permeability=1e-12, porosity=0.3, pressure=level, scheme=scheme)
    flow.advance(10 * flow.stable_time_step())
    np.testing.assert_allclose(flow.pressure, level, rtol=1e-13, atol=1e-9)


def test_inflow_into_closed_domain_raises_pressure_by_stored_volume(mesh):
    nodes = np.arange(5)
    flow = DarcyFlow(
        mesh,
        WATER,
        permeability=1e-12,
        porosity=0.2,
        pressure=0.0,
        inflow_bcs=[InflowBC(nodes, 1e-8)],
        scheme=BACKWARD_EULER,
    )
    flow.advance(100.0)
    stored = np.sum(flow.pore_volume * flow.pressure / WATER.bulk_modulus)
    assert stored == pytest.approx(1e-6, rel=1e-10)


def test_undrained_pore_volume_change(mesh):
    flow = _flow(mesh, inflow_bcs=())
    before = flow.balance()
    v = flow.pore_volume.copy()
    p0 = flow.pressure.copy()
    flow.set_pore_volume(v * (1 + 1e-5))
    f = flow.free_nodes
    # dp = -B dV / V to first order, mass unchanged
    np.testing.assert_allclose(flow.pressure[f] - p0[f], -WATER.bulk_modulus * 1e-5, rtol=1e-3)
    after = flow.balance()
    assert after.stored == pytest.approx(before.stored, rel=1e-14)
    assert after.exchange_relative_error <= 1e-6


def test_borehole_pressure_history_drives_boundary():
    hist = BoreholePressure(peak=1e8, decay_time=1e-3, ambient=1e5, fire_time=2e-4)
    assert hist(0.0) == 1e5
    assert hist(2e-4) == 1e8
    assert hist(7e-4) == pytest.approx(0.5 * (1e8 + 1e5))
    assert hist(1.3e-3) == 1e5
    with pytest.raises(ValueError, match="decay_time"):
        BoreholePressure(peak=1e8, decay_time=0.0)


def test_steady_pressure_reproduces_linear_field_and_reference(mesh):
    left, right = _left_right(mesh)
    rng = np.random.default_rng(3)
    k = 10 ** rng.uniform(-1, 1, mesh.n_triangles)
    op = flow_operator(mesh, triangle_mobility=k)
    p = steady_pressure(op, [PressureBC(left, 2.0), PressureBC(right, -1.0)])
    nodes = np.concatenate([left, right])
    vals = np.concatenate([np.full(left.size, 2.0), np.full(right.size, -1.0)])
    order = np.argsort(nodes)
    ref = p1_steady(mesh, k, nodes[order], vals[order])
    np.testing.assert_allclose(p, ref, rtol=0, atol=1e-10)
    # constant mobility: a linear field with the boundary values of a linear field is exact
    x = mesh.points[:, 0]
    bnd = mesh.boundary_nodes
    lin = steady_pressure(
        flow_operator(mesh, side_mobility=1.0), [PressureBC([b], 3.0 * x[b] + 1.0) for b in bnd]
    )
    np.testing.assert_allclose(lin, 3.0 * x + 1.0, rtol=0, atol=1e-12)


def test_parameter_validation_names_parameter(mesh):
    with pytest.raises(ValueError, match="porosity"):
        _flow(mesh, porosity=1.5)
    with pytest.raises(ValueError, match="permeability"):
        _flow(mesh, permeability=-1.0)
    with pytest.raises(ValueError, match="bulk_modulus"):
        Liquid(bulk_modulus=0.0)
    with pytest.raises(ValueError, match="gamma"):
        IdealGas(gamma=2.0)
    with pytest.raises(ValueError, match="theta"):
        Theta(theta=0.3)
    with pytest.raises(ValueError, match="safety"):
        Explicit(safety=1.5)
    with pytest.raises(ValueError, match="dt"):
        _flow(mesh).advance(-1.0)
    with pytest.raises(ValueError, match="pressure"):
        _flow(mesh, fluid=GAS, pressure=-1.0)
    left, _ = _left_right(mesh)
    with pytest.raises(ValueError, match="InflowBC"):
        _flow(mesh, inflow_bcs=[InflowBC(left, 1.0)])
    with pytest.raises(ValueError, match="pore_volume"):
        DarcyFlow(mesh, WATER, permeability=1e-12, pore_volume=np.zeros(mesh.n_nodes))
    with pytest.raises(ValueError, match="PressureBC"):
        steady_pressure(flow_operator(mesh, side_mobility=1.0), [])


def test_pore_volume_is_one_third_area_times_porosity(mesh):
    v = pore_volume(mesh, 0.25, thickness=2.0)
    np.testing.assert_allclose(v, 0.5 * mesh.nodal_areas, rtol=1e-14)
    assert v.sum() == pytest.approx(0.5 * mesh.triangle_areas.sum(), rel=1e-13)


def test_per_node_pressure_values_and_spectral_step(mesh):
    left, right = _left_right(mesh)
    nodes = np.concatenate([right, left])  # any order: values follow their nodes
    values = np.concatenate([np.full(right.size, -2.0), np.full(left.size, 5.0)])
    op = flow_operator(mesh, side_mobility=1.0)
    p = steady_pressure(op, [PressureBC(nodes, values)])
    np.testing.assert_allclose(p[left], 5.0)
    np.testing.assert_allclose(p[right], -2.0)
    with pytest.raises(ValueError, match="repeat"):
        PressureBC([1, 1], [0.0, 1.0])
    flow = _flow(mesh, inflow_bcs=())
    gersh, spec = flow.stable_time_step(), flow.stable_time_step("spectral")
    f = flow.free_nodes
    k = flow.operator.matrix().toarray()[np.ix_(f, f)]
    s = 1.0 / np.sqrt(flow.pore_volume[f] / WATER.bulk_modulus)
    exact = 2.0 / np.linalg.eigvalsh(s[:, None] * k * s[None, :]).max()
    assert gersh <= exact * (1 + 1e-12)
    assert spec == pytest.approx(exact, rel=1e-8)
    with pytest.raises(ValueError, match="method"):
        flow.stable_time_step("power")


def test_serial_and_parallel_kernels_agree_bitwise():
    import numba

    from particle_lattice.fluid import _kernels

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread on this machine: 1 and 2 threads cannot be compared")
    big = delaunay_mesh(triangular_lattice(150, 150, 0.05))
    assert big.n_nodes >= _kernels.PARALLEL_MIN_NODES
    flow = DarcyFlow(
        big,
        WATER,
        permeability=1e-12,
        porosity=0.2,
        pressure=np.random.default_rng(2).normal(size=big.n_nodes),
    )
    dt = 0.5 * flow.stable_time_step()
    threads = numba.get_num_threads()
    results = []
    try:
        for t in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(t)
            f = DarcyFlow(
                big,
                WATER,
                permeability=1e-12,
                porosity=0.2,
                pressure=flow.pressure.copy(),
                scheme=Explicit(subcycle=False),
            )
            f.advance(dt)
            results.append(f.pressure.copy())
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(results[0], results[1])


def test_diagonal_gas_step_solves_its_node_equation(mesh):
    flow = _flow(mesh, fluid=GAS, scheme=Diagonal(), inflow_bcs=())
    p0 = flow.pressure.copy()
    dt = 5.0 * flow.stable_time_step()
    flow.advance(dt)
    p1 = flow.pressure
    r0, r1 = GAS.relative_density(p0), GAS.relative_density(p1)
    c = flow.operator.side_conductance
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    # node a: V (r(p_a') - r_a) + dt sum_b (r(p_a') + r_b)/2 C (p_a' - p_b) = 0, neighbours old
    res = flow.pore_volume * (r1 - r0)
    np.add.at(res, i, dt * 0.5 * (r1[i] + r0[j]) * c * (p1[i] - p0[j]))
    np.add.at(res, j, dt * 0.5 * (r1[j] + r0[i]) * c * (p1[j] - p0[i]))
    f = flow.free_nodes
    scale = flow.pore_volume[f] * r1[f]
    assert np.max(np.abs(res[f]) / scale) < 1e-12


def test_system_matrix_is_the_factorised_one(mesh):
    flow = _flow(mesh, scheme=BACKWARD_EULER, inflow_bcs=())
    a = flow.system_matrix(2.0).toarray()
    f = flow.free_nodes
    k = flow.operator.matrix().toarray()[np.ix_(f, f)]
    s = flow.pore_volume[f] / WATER.bulk_modulus
    np.testing.assert_allclose(a, np.diag(s / 2.0) + k, rtol=1e-13, atol=1e-30)
    assert set(np.unique(flow.node_roles)) <= {0, 1, 2}


def test_factorisation_survives_a_small_pore_volume_change(mesh):
    flow = _flow(mesh, scheme=BACKWARD_EULER)
    flow.advance(1.0)
    rng = np.random.default_rng(8)
    v = flow.pore_volume * (1 + 1e-3 * rng.uniform(-1, 1, mesh.n_nodes))
    flow.set_pore_volume(v)
    twin = _flow(
        mesh, scheme=BACKWARD_EULER, pore_volume=v, porosity=None, pressure=flow.pressure.copy()
    )
    it0 = flow.solver_iterations
    flow.advance(1.0)
    twin.advance(1.0)
    assert flow.factorizations == 1
    assert 0 < flow.solver_iterations - it0 <= 4  # a 1e-3 change converges in a few iterations
    np.testing.assert_allclose(flow.pressure, twin.pressure, rtol=1e-12, atol=1e-6)
    assert flow.balance().exchange_relative_error <= 1e-10
    # past the iteration bound (here 1) the matrix is refactorised
    flow.scheme = Theta(1.0, max_reuse_iterations=1)
    flow.set_pore_volume(flow.pore_volume * 1.5)
    flow.advance(1.0)
    assert flow.factorizations == 2


def test_liquid_stable_step_and_content_are_the_per_node_formulas(mesh):
    # the liquid's explicit limit from the operator's cached row sums is the Gershgorin value
    # min_a V_a / (B sum_b |C_ab|) of every node, and the books' content is the plain sums
    from particle_lattice.fluid import _kernels

    flow = _flow(mesh, pressure=np.linspace(0.0, 2e6, mesh.n_nodes))
    st_ = flow.state
    op = st_.operator
    out = np.empty(mesh.n_nodes)
    _kernels.gershgorin_steps(op.indptr, op.neighbours, op.conductance, st_.pressure,
                              st_.volume, st_.roles, *st_.eos, out)  # fmt: skip
    assert flow.stable_time_step() == out.min()  # the same floats
    rows = np.bincount(np.repeat(np.arange(mesh.n_nodes), np.diff(op.indptr)),
                       weights=np.abs(op.conductance), minlength=mesh.n_nodes)  # fmt: skip
    free = st_.roles == 1
    expected = np.min(st_.volume[free] / (WATER.bulk_modulus * rows[free]))
    assert flow.stable_time_step() == pytest.approx(expected, rel=1e-14)
    base, excess = st_.content()
    f = st_.free
    assert base == pytest.approx(np.sum(st_.volume[f]), rel=1e-15)
    assert excess == pytest.approx(
        np.sum(st_.volume[f] * st_.pressure[f] / WATER.bulk_modulus), rel=1e-14
    )
