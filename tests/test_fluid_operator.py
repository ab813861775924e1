import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice.fluid import flow_operator, stiffness_weights, triangle_gradients
from particle_lattice.fluid.reference import p1_stiffness
from particle_lattice.geometry import delaunay_mesh, remove_in_circles, triangular_lattice


def _mesh(seed, n=50):
    rng = np.random.default_rng(seed)
    return delaunay_mesh(rng.random((n, 2)), max_side_factor=3.0)


# --- short numpy references (slow, obvious) ---------------------------------------------


def seed_rule_outflow(mesh, k_triangle, thickness, p):
    """Seed eqs. 14-23 literally: Gauss gradient, side flows on outward normals, half per node.

    The seed's nodal sum is the inflow; the net outflow is its negative.
    """
    q = np.zeros(mesh.n_nodes)
    for t, (i0, i1, i2) in enumerate(mesh.triangles):
        x = mesh.points[[i0, i1, i2]]
        pv = p[[i0, i1, i2]]
        area = mesh.triangle_areas[t]
        grad = np.zeros(2)
        normals = []
        for k in range(3):
            a, b = (k + 1) % 3, (k + 2) % 3
            d = x[b] - x[a]
            n_len = np.array([d[1], -d[0]])  # outward normal times length
            normals.append((a, b, n_len))
            grad += 0.5 * (pv[a] + pv[b]) * n_len / area
        v = -k_triangle[t] * grad
        for a, b, n_len in normals:
            side_flow = thickness * v @ n_len  # out of the triangle through side ab
            q[[i0, i1, i2][a]] += 0.5 * side_flow
            q[[i0, i1, i2][b]] += 0.5 * side_flow
    return -q


def side_rule_outflow(mesh, k_side, thickness, p):
    """Side form with cotangent weights from angles: Q_a = sum_b C_ab (p_a - p_b)."""
    cond = np.zeros(mesh.n_sides)
    for t, tri in enumerate(mesh.triangles):
        k_min = k_side[mesh.triangle_sides[t]].min()
        for k in range(3):
            x = mesh.points[tri]
            e1, e2 = x[(k + 1) % 3] - x[k], x[(k + 2) % 3] - x[k]
            angle = np.arccos(e1 @ e2 / np.linalg.norm(e1) / np.linalg.norm(e2))
            s = mesh.triangle_sides[t, k]
            # a side opposite an obtuse angle uses the triangle's smallest mobility
            mob = k_min if angle > np.pi / 2 else k_side[s]
            cond[s] += thickness * mob / (2.0 * np.tan(angle))
    q = np.zeros(mesh.n_nodes)
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    np.add.at(q, i, cond * (p[i] - p[j]))
    np.add.at(q, j, cond * (p[j] - p[i]))
    return q


# --- kernels against the references -----------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_equals_seed_rule_for_triangle_constant_mobility(seed):
    mesh = _mesh(seed)
    rng = np.random.default_rng(seed + 10)
    k = 10 ** rng.uniform(-2, 2, mesh.n_triangles)
    p = rng.normal(size=mesh.n_nodes)
    op = flow_operator(mesh, triangle_mobility=k, thickness=0.3)
    want = seed_rule_outflow(mesh, k, 0.3, p)
    np.testing.assert_allclose(op.outflow(p), want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("seed", [3, 4])
def test_kernel_equals_side_rule_for_side_mobility(seed):
    mesh = _mesh(seed)
    rng = np.random.default_rng(seed)
    k = 10 ** rng.uniform(-3, 3, mesh.n_sides)
    p = rng.normal(size=mesh.n_nodes)
    op = flow_operator(mesh, side_mobility=k, thickness=2.0)
    want = side_rule_outflow(mesh, k, 2.0, p)
    np.testing.assert_allclose(op.outflow(p), want, rtol=0, atol=1e-11 * np.abs(want).max())
    np.testing.assert_allclose(op.matrix() @ p, want, rtol=0, atol=1e-11 * np.abs(want).max())


def test_stiffness_weights_are_half_cotangents():
    mesh = delaunay_mesh(triangular_lattice(5, 5, 0.5))
    np.testing.assert_allclose(stiffness_weights(mesh), 0.5 / np.sqrt(3.0), rtol=1e-12)


def test_operator_equals_scikit_fem_p1_stiffness_with_hole():
    pk, _ = remove_in_circles(triangular_lattice(20, 20, 0.5), [[9.5, 8.0]], [3.0])
    rng = np.random.default_rng(5)
    pos = pk.position + rng.uniform(-0.1, 0.1, pk.position.shape)
    mesh = delaunay_mesh(pos)
    k = 10 ** rng.uniform(-4, 4, mesh.n_triangles)
    a = p1_stiffness(mesh, k, thickness=0.5)
    b = flow_operator(mesh, triangle_mobility=k, thickness=0.5).matrix()
    assert abs(a - b).max() <= 1e-12 * abs(a).max()


def test_side_flows_and_validation():
    mesh = _mesh(7)
    op = flow_operator(mesh, side_mobility=1.0)
    p = mesh.points[:, 0].copy()
    flows = op.side_flows(p)
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    np.testing.assert_allclose(flows, op.side_conductance * (p[i] - p[j]))
    with pytest.raises(ValueError, match="side_mobility"):
        flow_operator(mesh, side_mobility=-1.0)
    with pytest.raises(ValueError, match="exactly one"):
        flow_operator(mesh)
    with pytest.raises(ValueError, match="thickness"):
        flow_operator(mesh, side_mobility=1.0, thickness=0.0)
    with pytest.raises(ValueError, match="pressure"):
        op.outflow(np.zeros(3))


def test_result_does_not_depend_on_thread_count():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread on this machine: 1 and 2 threads cannot be compared")
    mesh = delaunay_mesh(triangular_lattice(40, 40, 0.5))
    rng = np.random.default_rng(0)
    op = flow_operator(mesh, side_mobility=10 ** rng.uniform(-2, 2, mesh.n_sides))
    p = rng.normal(size=mesh.n_nodes)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = op.outflow(p).copy()
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = op.outflow(p)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(one, many)


# --- properties (hypothesis) ------------------------------------------------------------

seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=30, deadline=None)
@given(seeds, st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_linear_field_gives_exact_gradient(seed, gx, gy, c):
    mesh = _mesh(seed, 40)
    p = c + gx * mesh.points[:, 0] + gy * mesh.points[:, 1]
    g = triangle_gradients(mesh, p)
    # conditioning of a triangle's gradient: longest side over its height
    longest = mesh.side_lengths[mesh.triangle_sides].max(axis=1)
    cond = longest**2 / mesh.triangle_areas
    tol = (
        1e-13 * (abs(c) + 5 * np.abs(mesh.points).max() + 1) * cond[:, None] / longest[:, None]
        + 1e-12
    )
    assert np.all(np.abs(g - [gx, gy]) <= tol)


@settings(max_examples=30, deadline=None)
@given(seeds, st.floats(-1e6, 1e6))
def test_constant_pressure_gives_zero_flow(seed, level):
    mesh = _mesh(seed, 40)
    rng = np.random.default_rng(seed)
    op = flow_operator(mesh, side_mobility=10 ** rng.uniform(-3, 3, mesh.n_sides))
    q = op.outflow(np.full(mesh.n_nodes, level))
    assert np.abs(q).max() <= 1e-15 * abs(level) * np.abs(op.conductance).sum()


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_operator_symmetric_psd_constants_in_null_space(seed):
    mesh = _mesh(seed, 35)
    rng = np.random.default_rng(seed)
    op = flow_operator(mesh, triangle_mobility=10 ** rng.uniform(-3, 3, mesh.n_triangles))
    k = op.matrix().toarray()
    np.testing.assert_array_equal(k, k.T)
    scale = np.abs(k).max()
    assert np.abs(k @ np.ones(mesh.n_nodes)).max() <= 1e-13 * scale
    assert np.linalg.eigvalsh(k).min() >= -1e-12 * scale


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_side_mobility_operator_symmetric_psd(seed):
    # random meshes have obtuse triangles: the smallest-mobility rule keeps the operator PSD
    mesh = _mesh(seed, 35)
    rng = np.random.default_rng(seed)
    op = flow_operator(mesh, side_mobility=10 ** rng.uniform(-3, 3, mesh.n_sides))
    k = op.matrix().toarray()
    np.testing.assert_array_equal(k, k.T)
    assert np.linalg.eigvalsh(k).min() >= -1e-12 * np.abs(k).max()


@settings(max_examples=30, deadline=None)
@given(seeds)
def test_total_flow_sums_to_zero_without_boundary_flow(seed):
    mesh = _mesh(seed, 40)
    rng = np.random.default_rng(seed)
    op = flow_operator(mesh, side_mobility=10 ** rng.uniform(-3, 3, mesh.n_sides))
    q = op.outflow(rng.normal(size=mesh.n_nodes))
    assert abs(q.sum()) <= 1e-13 * np.abs(q).sum()


@settings(max_examples=20, deadline=None)
@given(seeds, seeds)
def test_permuting_nodes_permutes_the_result(seed, perm_seed):
    rng = np.random.default_rng(seed)
    pts = rng.random((40, 2))
    perm = np.random.default_rng(perm_seed).permutation(40)
    m1 = delaunay_mesh(pts, max_side_factor=3.0)
    m2 = delaunay_mesh(pts[perm], max_side_factor=3.0)
    p = rng.normal(size=40)
    q1 = flow_operator(m1, side_mobility=1.0).outflow(p)
    q2 = flow_operator(m2, side_mobility=1.0).outflow(p[perm])
    np.testing.assert_allclose(q2, q1[perm], rtol=0, atol=1e-12 * np.abs(q1).max())


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_conductance_kernels_give_the_numpy_rule_bitwise_on_one_and_many_threads(seed):
    """Serial scatter and parallel per-side gather give numpy's side sums, the same floats.

    The obtuse rule and ``np.bincount`` over the flattened triangle sides are the reference.
    """
    from particle_lattice.fluid import _kernels
    from particle_lattice.fluid.operator import _neighbour_csr

    mesh = _mesh(seed, 60)
    rng = np.random.default_rng(seed)
    k = 10 ** rng.uniform(-3, 3, (mesh.n_triangles, 3))
    w = stiffness_weights(mesh)
    assert np.any(w < 0)  # random points: obtuse angles present
    k_used = np.where(w < 0, k.min(axis=1)[:, None], k)
    ref = 0.3 * np.bincount(
        mesh.triangle_sides.ravel(), weights=(w * k_used).ravel(), minlength=mesh.n_sides
    )
    _, _, entry_sides = _neighbour_csr(mesh)
    for kernel, extra in (
        (_kernels.conductances_serial, ()),
        (_kernels.conductances_parallel, (mesh.side_triangles,)),
    ):
        side, cond = np.empty(mesh.n_sides), np.empty(entry_sides.size)
        kernel(
            mesh.points, mesh.triangles, mesh.triangle_areas, k, *extra, mesh.triangle_sides,
            entry_sides, 0.3, side, cond,
        )  # fmt: skip
        np.testing.assert_array_equal(side, ref)
        np.testing.assert_array_equal(cond, ref[entry_sides])
    op = flow_operator(mesh, triangle_mobility=k)
    np.testing.assert_array_equal(op.triangle_mobility, k_used)
