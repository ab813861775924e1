import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from particle_lattice.geometry import (
    Packing,
    TriangleMesh,
    delaunay_mesh,
    find_bonds,
    remove_in_circles,
    square_lattice,
    triangular_lattice,
)
from particle_lattice.geometry import mesh as mesh_module


def _random_points(seed, n=60):
    rng = np.random.default_rng(seed)
    return rng.random((n, 2))


def _check_invariants(mesh: TriangleMesh):
    pts, tri = mesh.points, mesh.triangles
    # counter-clockwise, positive areas that match the shoelace formula
    e1, e2 = pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert np.all(area > 0)
    np.testing.assert_allclose(mesh.triangle_areas, area, rtol=1e-12)
    # local side k is opposite vertex k
    for k in range(3):
        s = mesh.sides[mesh.triangle_sides[:, k]]
        a, b = tri[:, (k + 1) % 3], tri[:, (k + 2) % 3]
        np.testing.assert_array_equal(s[:, 0], np.minimum(a, b))
        np.testing.assert_array_equal(s[:, 1], np.maximum(a, b))
    # sides unique, sorted, i < j; left/right triangles consistent
    assert np.all(mesh.sides[:, 0] < mesh.sides[:, 1])
    keys = mesh.sides[:, 0] * mesh.n_nodes + mesh.sides[:, 1]
    assert np.all(np.diff(keys) > 0)
    for s, (tl, tr) in enumerate(mesh.side_triangles):
        i, j = mesh.sides[s]
        for t, want_left in ((tl, True), (tr, False)):
            if t < 0:
                continue
            assert s in mesh.triangle_sides[t]
            c = np.setdiff1d(tri[t], [i, j])[0]
            d, e = pts[j] - pts[i], pts[c] - pts[i]
            assert (d[0] * e[1] - d[1] * e[0] > 0) == want_left
    # node -> triangle CSR
    for a in range(mesh.n_nodes):
        ts = mesh.node_triangle_indices[
            mesh.node_triangle_indptr[a] : mesh.node_triangle_indptr[a + 1]
        ]
        slots = mesh.node_triangle_slots[
            mesh.node_triangle_indptr[a] : mesh.node_triangle_indptr[a + 1]
        ]
        np.testing.assert_array_equal(ts, np.flatnonzero(np.any(tri == a, axis=1)))
        np.testing.assert_array_equal(tri[ts, slots], a)
    # one-third nodal areas add up to the mesh area
    np.testing.assert_allclose(mesh.nodal_areas.sum(), mesh.triangle_areas.sum(), rtol=1e-12)


def _cell_sums(mesh: TriangleMesh):
    """Per node: sum of L n over its dual-cell faces and the enclosed area (1/2) sum x.n L."""
    n = mesh.n_nodes
    ln = np.zeros((n, 2))
    area = np.zeros(n)
    fa, fb = mesh.dual_face_nodes[:, 0], mesh.dual_face_nodes[:, 1]
    w = mesh.dual_face_lengths[:, None] * mesh.dual_face_normals
    xm = mesh.dual_face_midpoints
    np.add.at(ln, fa, w)
    np.add.at(ln, fb, -w)
    np.add.at(area, fa, 0.5 * np.sum(xm * w, axis=1))
    np.add.at(area, fb, -0.5 * np.sum(xm * w, axis=1))
    wb = mesh.boundary_face_lengths[:, None] * mesh.boundary_face_normals
    np.add.at(ln, mesh.boundary_face_nodes, wb)
    np.add.at(
        area, mesh.boundary_face_nodes, 0.5 * np.sum(mesh.boundary_face_midpoints * wb, axis=1)
    )
    return ln, area


@pytest.mark.parametrize(
    ("packing", "n_tri"),
    [(triangular_lattice(9, 7, 0.5), 2 * 8 * 6), (square_lattice(6, 5, 0.5), 2 * 5 * 4)],
)
def test_lattice_triangle_counts_and_invariants(packing, n_tri):
    mesh = delaunay_mesh(packing)
    assert mesh.n_triangles == n_tri  # hull slivers of the zig-zag edges removed, no gaps
    _check_invariants(mesh)
    width = packing.bounds()
    assert mesh.triangle_areas.sum() <= (width[1] - width[0]) * (width[3] - width[2]) + 1e-12


def test_hole_triangles_removed():
    pk, _ = remove_in_circles(triangular_lattice(30, 30, 0.5), [[14.5, 12.5]], [4.0])
    mesh = delaunay_mesh(pk)
    _check_invariants(mesh)
    centroids = mesh.triangle_centroids
    assert np.all(np.linalg.norm(centroids - [14.5, 12.5], axis=1) > 4.0 - 1.0)
    # hole wall sides are boundary sides
    mid = 0.5 * (
        mesh.points[mesh.sides[mesh.boundary_sides, 0]]
        + mesh.points[mesh.sides[mesh.boundary_sides, 1]]
    )
    near_hole = np.linalg.norm(mid - [14.5, 12.5], axis=1) < 5.0
    assert near_hole.sum() >= 20


def test_bond_criterion_keeps_only_bonded_triangles():
    pk = triangular_lattice(8, 8, 0.5)
    bonds = find_bonds(pk)
    drop = bonds[len(bonds) // 2]
    kept = np.array([b for b in bonds if tuple(b) != tuple(drop)])
    mesh = delaunay_mesh(pk, bonds=kept)
    full = delaunay_mesh(pk)
    assert mesh.n_triangles == full.n_triangles - 2
    keys = set(map(tuple, kept))
    assert all(tuple(s) in keys for s in mesh.sides)


def test_points_without_radii_use_nearest_neighbour_spacing():
    pts = triangular_lattice(9, 7, 0.5).position
    assert delaunay_mesh(pts).n_triangles == 2 * 8 * 6


def test_isolated_node_has_zero_area():
    pk = triangular_lattice(6, 6, 0.5)
    far = Packing(np.vstack([pk.position, [[40.0, 40.0]]]), np.append(pk.radius, 0.5))
    mesh = delaunay_mesh(far)
    assert not mesh.node_in_mesh[-1]
    assert mesh.nodal_areas[-1] == 0.0
    assert mesh.node_in_mesh[:-1].all()


def test_invalid_parameters():
    with pytest.raises(ValueError, match="max_side_factor"):
        delaunay_mesh(triangular_lattice(4, 4, 0.5), max_side_factor=0.9)
    with pytest.raises(ValueError, match="at least 3"):
        delaunay_mesh(np.zeros((2, 2)))
    mesh = delaunay_mesh(triangular_lattice(4, 4, 0.5))
    flipped = mesh.points.copy()
    flipped[:, 0] *= -1
    with pytest.raises(ValueError, match="inverted"):
        mesh.moved(flipped)


def test_moved_keeps_topology_and_updates_geometry():
    mesh = delaunay_mesh(triangular_lattice(6, 5, 0.5))
    moved = mesh.moved(mesh.points * 1.1)
    np.testing.assert_array_equal(moved.triangles, mesh.triangles)
    np.testing.assert_allclose(moved.triangle_areas, 1.21 * mesh.triangle_areas, rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(1.2, 4.0))
def test_random_mesh_invariants_and_closed_dual_cells(seed, factor):
    pts = _random_points(seed)
    try:
        mesh = delaunay_mesh(pts, max_side_factor=factor)
    except ValueError:  # every triangle removed: refused with the count (tested below)
        with pytest.raises(ValueError, match="no triangle left"):
            delaunay_mesh(pts, max_side_factor=factor)
        assume(False)
    _check_invariants(mesh)
    ln, area = _cell_sums(mesh)
    inside = mesh.node_in_mesh
    scale = mesh.side_lengths.mean()
    # every dual cell is closed: sum of L n vanishes (a uniform pressure gives no force)
    assert np.abs(ln[inside]).max() <= 1e-12 * scale
    # and encloses exactly the one-third nodal area
    np.testing.assert_allclose(area[inside], mesh.nodal_areas[inside], rtol=1e-9, atol=1e-14)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_dual_face_normals_point_from_a_to_b(seed):
    mesh = delaunay_mesh(_random_points(seed), max_side_factor=3.0)
    a, b = mesh.dual_face_nodes[:, 0], mesh.dual_face_nodes[:, 1]
    ab = mesh.points[b] - mesh.points[a]
    assert np.all(np.sum(mesh.dual_face_normals * ab, axis=1) > 0)
    np.testing.assert_allclose(np.linalg.norm(mesh.dual_face_normals, axis=1), 1.0, rtol=1e-12)
    # boundary normals point away from their triangle
    s = mesh.boundary_face_sides
    t = np.max(mesh.side_triangles[s], axis=1)
    out = mesh.boundary_face_midpoints - mesh.triangle_centroids[t]
    assert np.all(np.sum(out * mesh.boundary_face_normals, axis=1) > 0)


# --- motion, maps and validation ----------------------------------------------------------


def test_moved_shares_topology_and_equals_a_fresh_build():
    mesh = delaunay_mesh(_random_points(3, 80), max_side_factor=3.0)
    rng = np.random.default_rng(4)
    x = mesh.points + rng.uniform(-1e-3, 1e-3, mesh.points.shape)
    moved = mesh.moved(x)
    assert moved.triangles is mesh.triangles
    assert moved.sides is mesh.sides
    fresh = TriangleMesh.from_triangles(x, mesh.triangles)
    for name in (
        "triangle_areas",
        "nodal_areas",
        "side_lengths",
        "dual_face_normals",
        "dual_face_lengths",
        "dual_face_midpoints",
        "boundary_face_normals",
        "boundary_face_lengths",
        "boundary_face_midpoints",
    ):
        np.testing.assert_array_equal(getattr(moved, name), getattr(fresh, name), err_msg=name)
    np.testing.assert_array_equal(moved.boundary_nodes, fresh.boundary_nodes)
    _check_invariants(moved)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_moved_refuses_non_finite_positions_naming_the_node(bad):
    mesh = delaunay_mesh(triangular_lattice(5, 5, 0.5))
    x = mesh.points.copy()
    x[7, 1] = bad
    with pytest.raises(ValueError, match="node 7"):
        mesh.moved(x)
    x = mesh.points.copy()
    x[:, 0] *= -1
    with pytest.raises(ValueError, match="first: triangle 0"):
        mesh.moved(x)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_side_index_maps_pairs_to_sides(seed):
    mesh = delaunay_mesh(_random_points(seed), max_side_factor=3.0)
    s = np.arange(mesh.n_sides)
    np.testing.assert_array_equal(mesh.side_index(mesh.sides), s)
    np.testing.assert_array_equal(mesh.side_index(mesh.sides[:, ::-1]), s)
    rng = np.random.default_rng(seed)
    pairs = rng.integers(0, mesh.n_nodes, (200, 2))
    got = mesh.side_index(pairs)
    keys = {tuple(p) for p in mesh.sides.tolist()}
    want = [tuple(sorted(p)) in keys for p in pairs.tolist()]
    np.testing.assert_array_equal(got >= 0, want)
    hit = got >= 0
    np.testing.assert_array_equal(mesh.sides[got[hit]], np.sort(pairs[hit], axis=1))


def test_side_index_of_lattice_bonds_and_bad_pairs():
    pk = triangular_lattice(8, 8, 0.5)
    mesh = delaunay_mesh(pk)
    bonds = find_bonds(pk)
    assert np.all(mesh.side_index(bonds) >= 0)  # every bond of the lattice is a side
    assert mesh.side_index(np.zeros((0, 2), dtype=int)).shape == (0,)
    with pytest.raises(ValueError, match="pairs must be integer"):
        mesh.side_index([[0.0, 1.5]])
    with pytest.raises(ValueError, match="pairs must be node indices"):
        mesh.side_index([[0, mesh.n_nodes]])
    with pytest.raises(ValueError, match="shape"):
        mesh.side_index([[0, 1, 2]])


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_triangle_angles_sum_to_pi_and_follow_the_law_of_cosines(seed):
    mesh = delaunay_mesh(_random_points(seed), max_side_factor=3.0)
    ang = mesh.triangle_angles
    assert ang.shape == (mesh.n_triangles, 3)
    np.testing.assert_allclose(ang.sum(axis=1), np.pi, rtol=1e-13)
    # the side opposite vertex k: a^2 = b^2 + c^2 - 2 b c cos(theta_k)
    a = mesh.side_lengths[mesh.triangle_sides]
    b, c = a[:, [1, 2, 0]], a[:, [2, 0, 1]]
    np.testing.assert_allclose(a**2, b**2 + c**2 - 2 * b * c * np.cos(ang), rtol=1e-9, atol=1e-14)
    lattice = delaunay_mesh(triangular_lattice(6, 6, 0.5))
    np.testing.assert_allclose(lattice.triangle_angles, np.pi / 3, rtol=1e-12)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_min_angle_is_the_smallest_triangle_angle(seed):
    mesh = delaunay_mesh(_random_points(seed), max_side_factor=3.0)
    # arccos near 0 loses digits (d arccos / dx is infinite at 1): compare sines
    assert abs(np.sin(mesh.min_angle) - np.sin(mesh.triangle_angles.min())) <= 1e-7
    lattice = delaunay_mesh(triangular_lattice(6, 6, 0.5))
    assert abs(lattice.min_angle - np.pi / 3) <= 1e-12
    # a triangle of zero area has an angle of 0
    flat = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert mesh_module._max_angle_cosine(flat, np.array([[0, 1, 2]])) == 2.0


def test_triangle_source_maps_to_the_qhull_simplices():
    from scipy.spatial import Delaunay

    pts = _random_points(11, 100)
    mesh = delaunay_mesh(pts, max_side_factor=2.0)
    simplices = Delaunay(pts).simplices
    np.testing.assert_array_equal(
        np.sort(mesh.triangles, axis=1), np.sort(simplices[mesh.triangle_source], axis=1)
    )
    assert np.unique(mesh.triangle_source).size == mesh.n_triangles
    again = TriangleMesh.from_triangles(mesh.points, mesh.triangles[::-1])
    np.testing.assert_array_equal(again.triangle_source, np.arange(mesh.n_triangles))
    assert mesh.moved(mesh.points).triangle_source is mesh.triangle_source


def test_collinear_duplicate_and_empty_inputs_are_refused():
    with pytest.raises(ValueError, match="collinear"):
        delaunay_mesh(np.column_stack([np.arange(6.0), 2.0 * np.arange(6.0)]))
    pts = _random_points(5, 30)
    dup = np.vstack([pts, pts[[4]]])
    with pytest.raises(ValueError, match="points 4 and 30 coincide"):
        delaunay_mesh(dup)
    near = np.vstack([pts, pts[[4]] + [1e-13, 0.0]])
    with pytest.raises(ValueError, match="points 4 and 30 coincide"):
        delaunay_mesh(near)
    pk = triangular_lattice(5, 5, 0.5)
    with pytest.raises(ValueError, match="no triangle left"):
        delaunay_mesh(pk, bonds=[[0, 1]])
    with pytest.raises(ValueError, match="at least one triangle"):
        TriangleMesh.from_triangles(pk.position, np.zeros((0, 3), dtype=int))


def test_float_and_boolean_node_indices_are_refused_not_truncated():
    pk = triangular_lattice(5, 5, 0.5)
    bonds = find_bonds(pk).astype(float)
    mesh = delaunay_mesh(pk, bonds=bonds)  # integral floats are exact: accepted
    assert mesh.n_triangles == delaunay_mesh(pk).n_triangles
    bonds[3, 1] += 0.5
    with pytest.raises(ValueError, match="bonds must be integer node indices, got"):
        delaunay_mesh(pk, bonds=bonds)
    with pytest.raises(ValueError, match="triangles must be integer"):
        TriangleMesh.from_triangles(pk.position, [[0, 1, 5.5]])
    with pytest.raises(ValueError, match="booleans"):
        TriangleMesh.from_triangles(pk.position, [[True, False, True]])


def test_area_kernels_agree_bitwise_on_one_and_many_threads():
    """Triangle and nodal areas: the serial pass and the blocked parallel one, the same floats.

    Nodal areas sum each node's triangles in ascending order, as a scatter would.
    """
    from particle_lattice.geometry import mesh as mesh_module

    mesh = delaunay_mesh(_random_points(5, 3000), max_side_factor=3.0)
    args = (mesh.points, mesh.triangles, mesh.node_triangle_indptr, mesh.node_triangle_indices)
    out = []
    for kernel in (mesh_module._areas_serial, mesh_module._areas_parallel):
        area, third, nodal = (
            np.empty(mesh.n_triangles),
            np.empty(mesh.n_triangles),
            np.empty(mesh.n_nodes),
        )
        assert kernel(*args, area, third, nodal) == 0
        out.append((area, nodal))
    np.testing.assert_array_equal(out[0][0], out[1][0])
    np.testing.assert_array_equal(out[0][1], out[1][1])
    scatter = np.bincount(
        mesh.triangles.ravel(), weights=np.repeat(out[0][0] / 3.0, 3), minlength=mesh.n_nodes
    )
    np.testing.assert_array_equal(out[0][1], scatter)


def _jittered_grid(seed, n=16, jitter=0.2):
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), axis=-1).reshape(-1, 2).astype(float)
    inner = (g > 0).all(axis=1) & (g < n - 1).all(axis=1)
    g[inner] += rng.uniform(-jitter, jitter, (int(inner.sum()), 2))
    return g, inner, rng


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_flips_reach_the_delaunay_triangulation_of_the_moved_points(seed):
    """Interior motion of a grid (the hull fixed): flipping gives Qhull's triangulation."""
    from particle_lattice.geometry import flipped_to_delaunay

    g, inner, rng = _jittered_grid(seed)
    mesh = delaunay_mesh(g, max_side_factor=None)
    x = g.copy()
    x[inner] += rng.uniform(-0.3, 0.3, (int(inner.sum()), 2))
    try:
        flipped = flipped_to_delaunay(mesh, x)
    except ValueError:  # the motion inverted a triangle: not a case for flips
        return
    fresh = delaunay_mesh(x, max_side_factor=None)
    assert {tuple(sorted(t)) for t in flipped.triangles} == {
        tuple(sorted(t)) for t in fresh.triangles
    }
    _check_invariants(flipped)
    np.testing.assert_array_equal(flipped.boundary_nodes, mesh.boundary_nodes)


def test_flips_keep_a_delaunay_mesh_and_refuse_an_inverted_one():
    from particle_lattice.geometry import flipped_to_delaunay

    g, inner, rng = _jittered_grid(3)
    mesh = delaunay_mesh(g, max_side_factor=None)
    same = flipped_to_delaunay(mesh, g)
    assert same.triangles is mesh.triangles  # nothing to flip: the moved mesh itself
    x = g.copy()
    x[:, 0] *= -1  # every triangle turns clockwise
    with pytest.raises(ValueError, match="inverted"):
        flipped_to_delaunay(mesh, x)


def _sorted_topology(tri, n):
    """The topology by sorting (the mesh's former derivation), as a reference."""
    a, b = tri[:, [1, 2, 0]], tri[:, [2, 0, 1]]
    keys = (np.minimum(a, b) * n + np.maximum(a, b)).ravel()
    side_keys, inverse = np.unique(keys, return_inverse=True)
    side_triangles = np.full((side_keys.size, 2), -1)
    side_triangles.ravel()[2 * inverse.ravel() + np.where((a < b).ravel(), 0, 1)] = np.repeat(
        np.arange(tri.shape[0]), 3
    )
    order = np.argsort(tri.ravel(), kind="stable")
    return (np.column_stack([side_keys // n, side_keys % n]), inverse.reshape(-1, 3),
            side_triangles, order // 3, order % 3)  # fmt: skip


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([None, 2.5, 4.0]))
def test_topology_is_the_sorted_derivation(seed, factor):
    """Sides, their triangles and the node-to-triangle CSR equal the sort-based derivation."""
    mesh = delaunay_mesh(_random_points(seed, 80), max_side_factor=factor)
    sides, tri_sides, side_tri, indices, slots = _sorted_topology(mesh.triangles, mesh.n_nodes)
    np.testing.assert_array_equal(mesh.sides, sides)
    np.testing.assert_array_equal(mesh.triangle_sides, tri_sides)
    np.testing.assert_array_equal(mesh.side_triangles, side_tri)
    np.testing.assert_array_equal(mesh.node_triangle_indices, indices)
    np.testing.assert_array_equal(mesh.node_triangle_slots, slots)
    counts = np.bincount(mesh.triangles.ravel(), minlength=mesh.n_nodes)
    np.testing.assert_array_equal(np.diff(mesh.node_triangle_indptr), counts)
