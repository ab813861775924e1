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
    mesh = delaunay_mesh(_random_points(seed), max_side_factor=factor)
    assume(mesh.n_triangles > 0)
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
