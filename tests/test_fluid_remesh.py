"""Moving meshes, permeability updates and the mass-conserving transfer to a new mesh."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from particle_lattice.fluid import (
    BACKWARD_EULER,
    DarcyFlow,
    Explicit,
    IdealGas,
    Liquid,
    PressureBC,
    dual_cell_overlap,
    flow_operator,
    pore_volume,
    transfer_mass,
)
from particle_lattice.geometry import TriangleMesh, delaunay_mesh, triangular_lattice

WATER = Liquid(bulk_modulus=2.2e9, viscosity=1.0e-3)
GAS = IdealGas(viscosity=1.8e-5, gamma=1.4, reference_pressure=1.0e5)
EPS = np.finfo(float).eps


def _flip_edges(mesh: TriangleMesh, rng, n_flips: int) -> TriangleMesh:
    """Another valid triangulation of the same points and region: random interior edge flips."""
    pts = mesh.points
    for _ in range(n_flips):
        interior = np.flatnonzero(np.all(mesh.side_triangles >= 0, axis=1))
        for s in rng.permutation(interior):
            t1, t2 = mesh.side_triangles[s]
            i, j = mesh.sides[s]
            a = int(np.setdiff1d(mesh.triangles[t1], [i, j])[0])
            b = int(np.setdiff1d(mesh.triangles[t2], [i, j])[0])

            def cross(o, p, q):
                return (pts[p, 0] - pts[o, 0]) * (pts[q, 1] - pts[o, 1]) - (
                    pts[p, 1] - pts[o, 1]
                ) * (pts[q, 0] - pts[o, 0])

            # the quadrilateral i a j b is strictly convex: the flip keeps positive areas
            if cross(a, b, i) * cross(a, b, j) < 0 and cross(i, j, a) * cross(i, j, b) < 0:
                tri = mesh.triangles.copy()
                tri[t1], tri[t2] = [a, b, i], [a, b, j]
                mesh = TriangleMesh.from_triangles(pts, tri)
                break
    return mesh


def _points(seed, n=60):
    rng = np.random.default_rng(seed)
    return rng.random((n, 2))


# --- moving the mesh -------------------------------------------------------------------------


def _moving_case():
    pk = triangular_lattice(12, 10, 0.05)
    mesh = delaunay_mesh(pk)
    left = np.flatnonzero(mesh.points[:, 0] < 0.01)
    rng = np.random.default_rng(2)
    x = mesh.points + rng.uniform(-2e-3, 2e-3, mesh.points.shape)
    return mesh, left, mesh.moved(x)


def test_move_recomputes_conductances_and_applies_the_volume_undrained():
    mesh, left, moved = _moving_case()
    flow = DarcyFlow(
        mesh,
        WATER,
        permeability=1e-12,
        porosity=0.2,
        pressure=1e5,
        pressure_bcs=[PressureBC(left, 1e6)],
    )
    flow.advance(0.5 * flow.stable_time_step())
    v_new = pore_volume(moved, 0.2)
    twin = DarcyFlow(
        mesh,
        WATER,
        permeability=1e-12,
        pore_volume=flow.pore_volume.copy(),
        pressure=flow.pressure.copy(),
    )
    twin.set_pore_volume(v_new)  # the same undrained response, on the old geometry
    before = flow.balance()
    flow.move(moved, v_new)
    np.testing.assert_array_equal(
        flow.operator.side_conductance,
        flow_operator(moved, side_mobility=np.full(moved.n_sides, 1e-12) / 1e-3).side_conductance,
    )
    f = flow.free_nodes
    np.testing.assert_array_equal(flow.pressure[f], twin.pressure[f])
    after = flow.balance()
    assert after.stored == pytest.approx(before.stored, rel=1e-14)
    assert abs(after.error) <= 1e-14 * after.stored
    with pytest.raises(ValueError, match="use mesh.moved"):
        flow.move(delaunay_mesh(triangular_lattice(12, 10, 0.05).position[::-1]), v_new)


def test_move_keeps_or_replaces_the_permeability_of_each_side():
    mesh, _, moved = _moving_case()
    rng = np.random.default_rng(5)
    k = 10 ** rng.uniform(-15, -11, mesh.n_sides)
    flow = DarcyFlow(mesh, WATER, permeability=k, porosity=0.2)
    flow.move(moved, pore_volume(moved, 0.2))
    want = flow_operator(moved, side_mobility=k / 1e-3).side_conductance
    np.testing.assert_array_equal(flow.operator.side_conductance, want)
    flow.move(mesh, pore_volume(mesh, 0.2), permeability=2 * k)
    want = flow_operator(mesh, side_mobility=2 * k / 1e-3).side_conductance
    np.testing.assert_array_equal(flow.operator.side_conductance, want)


def test_implicit_steps_on_a_moving_mesh_reuse_the_factorisation():
    mesh, left, _ = _moving_case()
    rng = np.random.default_rng(7)
    kwargs = dict(permeability=1e-12, porosity=0.2, pressure=0.0)
    bcs = [PressureBC(left, 1e6)]
    flow = DarcyFlow(mesh, WATER, pressure_bcs=bcs, scheme=BACKWARD_EULER, **kwargs)
    dt = 50 * flow.stable_time_step()
    flow.advance(dt)
    current = mesh
    for _ in range(5):  # small strains of a coupling step, and a few broken bonds
        current = current.moved(current.points + rng.uniform(-1e-5, 1e-5, mesh.points.shape))
        k = np.full(mesh.n_sides, 1e-12)
        k[rng.integers(0, mesh.n_sides, 3)] = 1e-10
        flow.move(current, pore_volume(current, 0.2), permeability=k)
        twin = DarcyFlow(
            current,
            WATER,
            permeability=k,
            pore_volume=flow.pore_volume.copy(),
            pressure=flow.pressure.copy(),
            pressure_bcs=bcs,
            scheme=BACKWARD_EULER,
            time=flow.time,
        )
        report = flow.advance(dt)
        twin.advance(dt)
        np.testing.assert_allclose(flow.pressure, twin.pressure, rtol=0, atol=1e-9 * 1e6)
        assert report.solver_iterations <= BACKWARD_EULER.max_reuse_iterations + 2
        assert report.balance.exchange_relative_error <= 1e-10
    assert flow.factorizations == 1


# --- the overlap of dual cells ---------------------------------------------------------------


def test_overlap_of_a_mesh_with_itself_is_the_nodal_areas():
    mesh = delaunay_mesh(_points(1, 80), max_side_factor=None)
    w = dual_cell_overlap(mesh, mesh)
    assert abs(w - sp.diags(mesh.nodal_areas)).max() == 0.0


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 30))
def test_overlap_rows_and_columns_are_the_new_and_old_cell_areas(seed, n_flips):
    old = delaunay_mesh(_points(seed), max_side_factor=None)
    new = _flip_edges(old, np.random.default_rng(seed), n_flips)
    w = dual_cell_overlap(old, new)
    scale = old.nodal_areas.max()
    np.testing.assert_allclose(
        np.asarray(w.sum(axis=1)).ravel(), new.nodal_areas, atol=1e-14 * scale
    )
    np.testing.assert_allclose(
        np.asarray(w.sum(axis=0)).ravel(), old.nodal_areas, atol=1e-14 * scale
    )
    assert w.min() >= 0.0


def test_overlap_in_space_of_shifted_meshes_is_the_same_on_any_thread_count():
    """Cells at different positions (a shifted lattice): every triangle is clipped.

    The blocks that run out of rows (more than 12 pieces per triangle) are redone, the serial
    and parallel clipping give the same rows, and interior cells are covered exactly.
    """
    import numba

    from particle_lattice.fluid import _overlap_kernels

    pk = triangular_lattice(40, 34, 0.5)
    old = delaunay_mesh(pk)
    spacing = 1.0
    new = delaunay_mesh(pk.position + spacing * np.array([0.37, 0.21]), max_side_factor=None)
    sel_old = np.arange(old.n_triangles, dtype=np.int64)
    sel_new = np.arange(new.n_triangles, dtype=np.int64)
    args = (old.points, old.triangles, sel_old, new.points, new.triangles, sel_new)
    serial = _overlap_kernels.clipped_pieces(*args, parallel=False)
    threads = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    try:
        parallel = _overlap_kernels.clipped_pieces(*args, parallel=True)
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(serial[:3], parallel[:3], strict=True):
        np.testing.assert_array_equal(a, b)
    assert serial[3] == parallel[3]
    o, n, area, _ = serial
    assert o.size > _overlap_kernels._ROWS_PER_TRIANGLE * old.n_triangles  # blocks were redone
    # a new cell well inside both domains is covered exactly by old cells
    covered = np.bincount(n, weights=area, minlength=new.n_nodes)
    lo, hi = old.points.min(axis=0) + 2 * spacing, old.points.max(axis=0) - 2 * spacing
    inner = np.all((new.points > lo) & (new.points < hi), axis=1)
    assert inner.sum() > 500
    np.testing.assert_allclose(covered[inner], new.nodal_areas[inner], rtol=1e-12)
    assert np.all(covered <= new.nodal_areas * (1 + 1e-12))


def _cell_of(mesh, x):
    """Node whose barycentric dual cell holds each point, -1 outside the mesh.

    Inside a triangle the cell is that of the largest barycentric coordinate: the median
    through a vertex is where the other two coordinates are equal.
    """
    out = np.full(len(x), -1)
    for tri in mesh.triangles:
        p = mesh.points[tri]
        lam = np.linalg.solve(np.vstack([p.T, np.ones(3)]), np.vstack([x.T, np.ones(len(x))]))
        inside = np.all(lam >= 0, axis=0)
        out[inside] = tri[np.argmax(lam[:, inside], axis=0)]
    return out


def test_overlap_equals_a_monte_carlo_count():
    rng = np.random.default_rng(3)
    old = delaunay_mesh(rng.random((12, 2)), max_side_factor=None)
    new = _flip_edges(old, rng, 4)
    w = dual_cell_overlap(old, new).toarray()
    x = rng.random((200_000, 2))
    a, b = _cell_of(new, x), _cell_of(old, x)
    ok = (a >= 0) & (b >= 0)
    counts = np.zeros_like(w)
    np.add.at(counts, (a[ok], b[ok]), 1.0 / len(x))
    # binomial noise of a cell fraction near 0.08 over 2e5 points: sigma 6e-4
    np.testing.assert_allclose(w, counts, rtol=0, atol=3e-3)


# --- remeshing the flow ----------------------------------------------------------------------


@settings(max_examples=20, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    motion=st.floats(0.0, 0.05),
    gas=st.booleans(),
    with_bc=st.booleans(),
    factor=st.sampled_from([None, 2.0, 3.0]),
)
def test_remesh_conserves_the_books_for_random_motions_of_random_points(
    seed, motion, gas, with_bc, factor
):
    rng = np.random.default_rng(seed)
    x0 = rng.random((50, 2))
    try:
        old = delaunay_mesh(x0, max_side_factor=factor)
    except ValueError:
        assume(False)
    fluid = GAS if gas else WATER
    base = 2e5 if gas else 1e6
    p0 = base * (1 + 0.5 * rng.random(50))
    bcs = [PressureBC([int(old.boundary_nodes[0])], base)] if with_bc else []
    flow = DarcyFlow(old, fluid, permeability=1e-12, porosity=0.3, pressure=p0, pressure_bcs=bcs)
    x1 = x0 + motion * rng.uniform(-1, 1, x0.shape)
    try:  # move when the old triangles survive the motion, else remesh from the old positions
        flow.move(old.moved(x1), pore_volume(old.moved(x1), 0.3))
    except ValueError:
        pass
    try:
        new = delaunay_mesh(x1, max_side_factor=factor)
    except ValueError:
        assume(False)
    assume(not bcs or new.node_in_mesh[bcs[0].nodes].all())
    before = flow.balance()
    report = flow.remesh(new, pore_volume(new, 0.3), permeability=1e-12)
    after = flow.balance()
    held = max(before.stored, after.stored)
    assert abs(after.error - before.error) <= 64 * EPS * held
    assert report.stored_before == pytest.approx(before.stored, rel=1e-14)
    assert report.stored_after == pytest.approx(after.stored, rel=1e-14)
    exchanged = report.to_prescribed - report.from_prescribed + report.removed - report.added
    assert report.stored_before - report.stored_after == pytest.approx(
        exchanged, abs=64 * EPS * held
    )
    assert after.relative_error <= 1e-13
    if gas and flow.operator.conductance.min() < 0:
        # a side with a negative conductance (an obtuse angle at the mesh boundary) pumps gas
        # from low to high pressure; with the pressure ratios a transfer into a small new
        # cell can create (300 here once), the backward-Euler gas step may have no positive
        # solution and Newton fails (docs/fluid.md): the step is checked on M-matrix meshes
        return
    flow.scheme = BACKWARD_EULER
    flow.advance(1e-3)  # the flow goes on on the new mesh
    assert flow.balance().relative_error <= 1e-12


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.sampled_from([WATER, GAS]))
def test_uniform_pressure_stays_uniform_after_a_remesh(seed, n_flips, fluid):
    rng = np.random.default_rng(seed)
    old = delaunay_mesh(rng.random((60, 2)) * 50.0 + 1e3, max_side_factor=None)  # far origin
    new = _flip_edges(old, rng, n_flips)
    p = 3e6 if fluid is WATER else 2e5
    flow = DarcyFlow(old, fluid, permeability=1e-12, porosity=0.25, pressure=p)
    report = flow.remesh(new, pore_volume(new, 0.25), permeability=1e-12)
    r = fluid.relative_density(flow.pressure)
    # round-off of some twenty clipped pieces per cell, summed in another order than the new
    # pore volume (measured up to 40 eps), and the area of a sliver triangle is itself only
    # known to about eps / sin(smallest angle): random flips make slivers
    conditioning = 1.0 / np.sin(min(old.triangle_angles.min(), new.triangle_angles.min()))
    np.testing.assert_allclose(r, fluid.relative_density(p), rtol=128 * EPS * conditioning)
    # keeping each node's mass instead would change the density by the change of its area
    naive = old.nodal_areas / np.where(new.nodal_areas > 0, new.nodal_areas, 1.0)
    assert report.changed_triangles[0] == 0 or np.abs(naive - 1).max() > 1e-3


def test_a_node_leaving_the_mesh_hands_its_mass_to_its_neighbours():
    pk = triangular_lattice(6, 6, 0.5)
    old = delaunay_mesh(pk)
    corner = int(np.argmin(pk.position[:, 0] + pk.position[:, 1]))
    keep = ~np.any(old.triangles == corner, axis=1)
    new = TriangleMesh.from_triangles(old.points, old.triangles[keep])
    assert not new.node_in_mesh[corner]
    flow = DarcyFlow(old, WATER, permeability=1e-12, porosity=0.3, pressure=2e6)
    before = flow.balance()
    report = flow.remesh(new, pore_volume(new, 0.3), permeability=1e-12)
    assert report.nodes_left.tolist() == [corner]
    after = flow.balance()
    assert abs(after.error - before.error) <= 64 * EPS * before.stored
    assert report.removed == 0.0
    assert flow.node_roles[corner] == 0
    # its corner triangle is gone: the neighbours' fluid is denser (mass kept, volume lost)
    assert flow.pressure[flow.free_nodes].max() > 2e6


def test_a_detached_node_removes_its_mass_from_the_books():
    pk = triangular_lattice(6, 6, 0.5)
    old = delaunay_mesh(pk)
    t = 0
    lone = old.triangles[t]
    others = np.setdiff1d(np.arange(old.n_triangles), [t])
    # the new mesh drops every triangle touching the first triangle's nodes
    touching = np.any(np.isin(old.triangles, lone), axis=1)
    new = TriangleMesh.from_triangles(old.points, old.triangles[~touching])
    del others
    flow = DarcyFlow(old, WATER, permeability=1e-12, porosity=0.3, pressure=1e6)
    before = flow.balance()
    report = flow.remesh(new, pore_volume(new, 0.3), permeability=1e-12)
    after = flow.balance()
    assert abs(after.error - before.error) <= 64 * EPS * before.stored
    assert after.removed == pytest.approx(report.removed)
    assert report.nodes_left.size >= 3


def test_remesh_refuses_a_boundary_condition_off_the_new_mesh_and_a_wrong_mesh():
    pk = triangular_lattice(6, 6, 0.5)
    old = delaunay_mesh(pk)
    corner = int(np.argmin(pk.position[:, 0] + pk.position[:, 1]))
    keep = ~np.any(old.triangles == corner, axis=1)
    new = TriangleMesh.from_triangles(old.points, old.triangles[keep])
    flow = DarcyFlow(
        old, WATER, permeability=1e-12, porosity=0.3, pressure_bcs=[PressureBC([corner], 1.0)]
    )
    with pytest.raises(ValueError, match=f"node {corner} belongs to no triangle"):
        flow.remesh(new, pore_volume(new, 0.3), permeability=1e-12)
    report = flow.remesh(new, pore_volume(new, 0.3), permeability=1e-12, pressure_bcs=[])
    assert report.to_prescribed == 0.0
    assert report.from_prescribed > 0.0
    with pytest.raises(ValueError, match="same 36 nodes"):
        flow.remesh(delaunay_mesh(triangular_lattice(5, 5, 0.5)), np.ones(25), permeability=1.0)
    with pytest.raises(ValueError, match="permeability"):
        flow.remesh(new, pore_volume(new, 0.3))


def test_transfer_mass_conserves_with_roles_and_validates():
    rng = np.random.default_rng(9)
    old = delaunay_mesh(rng.random((40, 2)), max_side_factor=None)
    new = _flip_edges(old, rng, 10)
    m = rng.random(40) * old.nodal_areas
    res = transfer_mass(old, new, m)
    assert res.mass.sum() == pytest.approx(m.sum(), rel=1e-14)
    with pytest.raises(ValueError, match="mass"):
        transfer_mass(old, new, -m)


def test_explicit_flow_continues_after_a_remesh_with_the_same_results_as_a_fresh_one():
    rng = np.random.default_rng(4)
    old = delaunay_mesh(rng.random((70, 2)), max_side_factor=None)
    new = _flip_edges(old, rng, 8)
    flow = DarcyFlow(old, WATER, permeability=1e-12, porosity=0.2, pressure=1e6, scheme=Explicit())
    flow.remesh(new, pore_volume(new, 0.2), permeability=1e-12)
    fresh = DarcyFlow(
        new,
        WATER,
        permeability=1e-12,
        pore_volume=flow.pore_volume.copy(),
        pressure=flow.pressure.copy(),
    )
    dt = 3 * fresh.stable_time_step()
    flow.advance(dt)
    fresh.advance(dt)
    np.testing.assert_array_equal(flow.pressure, fresh.pressure)


def test_new_pore_space_is_filled_at_the_local_pressure_or_left_empty():
    pk = triangular_lattice(6, 6, 0.5)
    full = delaunay_mesh(pk)
    corner = int(np.argmin(pk.position[:, 0] + pk.position[:, 1]))
    keep = ~np.any(full.triangles == corner, axis=1)
    old = TriangleMesh.from_triangles(full.points, full.triangles[keep])  # corner not in mesh
    p = 2e6
    for space in ("fill", "empty"):
        flow = DarcyFlow(old, WATER, permeability=1e-12, porosity=0.3, pressure=p)
        before = flow.balance()
        if space == "empty":
            with pytest.raises(ValueError, match=f"free node {corner} receives no fluid"):
                flow.remesh(full, pore_volume(full, 0.3), permeability=1e-12, new_pore_space=space)
            assert flow.balance() == before
            continue
        report = flow.remesh(full, pore_volume(full, 0.3), permeability=1e-12)
        assert report.nodes_joined.tolist() == [corner]
        # the corner's cell and its neighbours' new parts are filled at p: uniform stays uniform
        np.testing.assert_allclose(flow.pressure, p, rtol=0, atol=128 * EPS * WATER.bulk_modulus)
        after = flow.balance()
        assert report.added > 0
        assert after.removed == pytest.approx(-report.added, rel=1e-14)
        assert abs(after.error - before.error) <= 64 * EPS * after.stored
