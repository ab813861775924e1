"""Triangle mesh of particle centres: Delaunay triangulation, side and dual-cell geometry.

The fluid (docs/design.md, fluid) lives on the Delaunay triangulation of the disk centres. Triangles
that span holes, boreholes and free boundaries are removed by the criterion of `delaunay_mesh`; the
remaining triangles define sides (the lines along which permeability lives), barycentric (one-third)
nodal areas, and the dual cells whose faces carry the pore-pressure tractions of the coupling
(docs/design.md). All arrays are plain numpy (float64, int64 indices) in a frozen `TriangleMesh`.

Conventions
-----------
- Triangles are counter-clockwise (positive signed area).
- Local side ``k`` of a triangle is the side *opposite* its vertex ``k``, i.e. the side from
  vertex ``(k + 1) % 3`` to vertex ``(k + 2) % 3``.
- Sides are unique node pairs ``(i, j)`` with ``i < j``, sorted by ``(i, j)``.
- ``side_triangles[s, 0]`` is the triangle to the left of the directed side ``i -> j``,
  ``side_triangles[s, 1]`` the one to its right; ``-1`` where there is none (boundary side).
- Dual cells are barycentric: the cell of node ``a`` in triangle ``abc`` is the quadrilateral
  ``a``, midpoint of ``ab``, centroid, midpoint of ``ca``; its area is one third of the
  triangle's. Interior dual faces join a triangle's centroid to one of its side midpoints and
  separate the side's two nodes; boundary faces are the two halves of each boundary side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from .packing import Packing

__all__ = ["TriangleMesh", "delaunay_mesh"]

#: Default of ``max_side_factor``: a triangle is removed when one of its sides is longer than
#: this multiple of the local spacing. It must exceed sqrt(2) (diagonal of a square lattice) and
#: stays below sqrt(3) (the hull sliver over the zig-zag edge of a triangular lattice).
DEFAULT_MAX_SIDE_FACTOR = 1.6

#: Triangles with ``area <= DEGENERATE_AREA * (longest side)**2`` are removed as degenerate
#: (collinear centres on a straight free boundary).
DEGENERATE_AREA = 1e-10


@dataclass(frozen=True)
class TriangleMesh:
    """Triangles of particle centres with their sides, nodal areas and dual-cell faces.

    Build with `delaunay_mesh` (or `TriangleMesh.from_triangles` for a given connectivity);
    every derived array is computed once at construction. All lengths [m], areas [m^2].

    Attributes
    ----------
    points : ndarray, shape (n_nodes, 2)
        Node (particle centre) positions [m].
    triangles : ndarray, shape (n_triangles, 3), int64
        Counter-clockwise node triples.
    sides : ndarray, shape (n_sides, 2), int64
        Unique sides ``(i, j)``, ``i < j``, sorted by ``(i, j)``.
    triangle_sides : ndarray, shape (n_triangles, 3), int64
        Index into ``sides`` of local side ``k`` (opposite vertex ``k``).
    side_triangles : ndarray, shape (n_sides, 2), int64
        Triangle left and right of the directed side ``i -> j``; ``-1`` for none.
    node_triangle_indptr : ndarray, shape (n_nodes + 1,), int64
        CSR pointer of the node-to-triangle map.
    node_triangle_indices : ndarray, shape (3 n_triangles,), int64
        Triangles of node ``a``: ``node_triangle_indices[indptr[a]:indptr[a + 1]]`` (ascending).
    node_triangle_slots : ndarray, shape (3 n_triangles,), int64
        Local vertex index (0, 1, 2) of the node in each of those triangles.
    triangle_areas : ndarray, shape (n_triangles,)
        Triangle areas [m^2], all > 0.
    nodal_areas : ndarray, shape (n_nodes,)
        Barycentric nodal (dual-cell) areas, one third of each adjacent triangle [m^2]; zero
        for a node that belongs to no triangle.
    side_lengths : ndarray, shape (n_sides,)
        Side lengths [m].
    boundary_sides : ndarray, shape (n_boundary_sides,), int64
        Sides with a triangle on one side only (free surfaces, hole walls, outer boundary).
    boundary_nodes : ndarray, int64
        Nodes on a boundary side, ascending.
    dual_face_nodes : ndarray, shape (3 n_triangles, 2), int64
        For each interior dual face (one per triangle and local side, row ``3 t + k``): the
        nodes ``(a, b)`` whose cells it separates.
    dual_face_normals : ndarray, shape (3 n_triangles, 2)
        Unit normal of the face pointing out of the cell of ``a`` into that of ``b``.
    dual_face_lengths : ndarray, shape (3 n_triangles,)
        Face length (centroid to side midpoint) [m].
    dual_face_midpoints : ndarray, shape (3 n_triangles, 2)
        Face midpoints [m].
    dual_face_sides : ndarray, shape (3 n_triangles,), int64
        Side whose nodes the face separates.
    boundary_face_nodes : ndarray, shape (2 n_boundary_sides,), int64
        Node owning each boundary face (half of a boundary side).
    boundary_face_normals : ndarray, shape (2 n_boundary_sides, 2)
        Unit normal pointing out of the mesh.
    boundary_face_lengths : ndarray, shape (2 n_boundary_sides,)
        Half the boundary side's length [m].
    boundary_face_midpoints : ndarray, shape (2 n_boundary_sides, 2)
        Face midpoints [m].
    boundary_face_sides : ndarray, shape (2 n_boundary_sides,), int64
        Boundary side each face is half of.
    """

    points: np.ndarray
    triangles: np.ndarray
    sides: np.ndarray
    triangle_sides: np.ndarray
    side_triangles: np.ndarray
    node_triangle_indptr: np.ndarray
    node_triangle_indices: np.ndarray
    node_triangle_slots: np.ndarray
    triangle_areas: np.ndarray
    nodal_areas: np.ndarray
    side_lengths: np.ndarray
    boundary_sides: np.ndarray
    boundary_nodes: np.ndarray
    dual_face_nodes: np.ndarray
    dual_face_normals: np.ndarray
    dual_face_lengths: np.ndarray
    dual_face_midpoints: np.ndarray
    dual_face_sides: np.ndarray
    boundary_face_nodes: np.ndarray
    boundary_face_normals: np.ndarray
    boundary_face_lengths: np.ndarray
    boundary_face_midpoints: np.ndarray
    boundary_face_sides: np.ndarray

    @property
    def n_nodes(self) -> int:
        """Number of nodes (including nodes that belong to no triangle)."""
        return self.points.shape[0]

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return self.triangles.shape[0]

    @property
    def n_sides(self) -> int:
        """Number of sides."""
        return self.sides.shape[0]

    @property
    def node_in_mesh(self) -> np.ndarray:
        """Boolean mask, shape (n_nodes,): the node belongs to at least one triangle."""
        return np.diff(self.node_triangle_indptr) > 0

    @property
    def triangle_centroids(self) -> np.ndarray:
        """Triangle centroids, shape (n_triangles, 2) [m]."""
        return self.points[self.triangles].mean(axis=1)

    @classmethod
    def from_triangles(cls, points, triangles) -> TriangleMesh:
        """Build the mesh of a given connectivity.

        Parameters
        ----------
        points : array_like, shape (n_nodes, 2)
            Node positions [m].
        triangles : array_like, shape (n_triangles, 3)
            Node triples, either orientation (they are made counter-clockwise); each must have
            a positive area and every side may be shared by at most two triangles.
        """
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"points must be a finite (n, 2) array, got shape {pts.shape}")
        tri = np.array(triangles, dtype=np.int64).reshape(-1, 3)
        n = pts.shape[0]
        if tri.size and (tri.min() < 0 or tri.max() >= n):
            raise ValueError(
                f"triangles must index points in [0, {n}), got [{tri.min()}, {tri.max()}]"
            )
        area2 = _signed_double_area(pts, tri)
        flip = area2 < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        area2 = np.abs(area2)
        if np.any(area2 <= 0):
            raise ValueError(f"triangles must have positive area, {int(np.sum(area2 <= 0))} do not")
        return _build(pts, tri, 0.5 * area2)

    def moved(self, positions) -> TriangleMesh:
        """The same topology on new node positions (the coupling's small-motion update).

        Parameters
        ----------
        positions : array_like, shape (n_nodes, 2)
            New node positions [m].

        Raises
        ------
        ValueError
            If a triangle has inverted or collapsed (signed area <= 0): rebuild the mesh.
        """
        pts = np.ascontiguousarray(positions, dtype=np.float64)
        if pts.shape != self.points.shape:
            raise ValueError(f"positions must have shape {self.points.shape}, got {pts.shape}")
        area2 = _signed_double_area(pts, self.triangles)
        if np.any(area2 <= 0):
            bad = int(np.sum(area2 <= 0))
            raise ValueError(f"{bad} triangles inverted or collapsed (area <= 0): rebuild the mesh")
        return _build(pts, self.triangles, 0.5 * area2)


def delaunay_mesh(
    packing,
    max_side_factor: float | None = DEFAULT_MAX_SIDE_FACTOR,
    bonds=None,
) -> TriangleMesh:
    """Delaunay triangulation of particle centres without hole- and boundary-spanning triangles.

    Removal criterion (a triangle is removed if any applies):

    1. *long side*: one of its sides ``(i, j)`` is longer than ``max_side_factor * h_ij``, with
       the local spacing ``h_ij = r_i + r_j`` (the contact distance) when radii are known
       (a `Packing`), else the mean of the two centres' nearest-neighbour distances. This
       removes the triangles across holes, boreholes, open joints and the slivers that the
       convex hull adds along free boundaries. Disabled with ``max_side_factor=None``.
    2. *not bonded*: when ``bonds`` is given, one of its sides is not a bond.
    3. *degenerate*: its area is at most ``DEGENERATE_AREA`` times its longest side squared.

    Nodes left in no triangle (loose grains, isolated centres) stay in the mesh with zero
    nodal area; `TriangleMesh.node_in_mesh` marks them.

    Parameters
    ----------
    packing : Packing or array_like, shape (n, 2)
        Disk centres [m] (with radii for a `Packing`); at least 3 non-collinear points.
    max_side_factor : float or None
        Longest allowed side as a multiple of the local spacing, > 1 (default 1.6: keeps the
        diagonals of a square lattice, sqrt(2), and removes hull slivers of a triangular
        lattice, sqrt(3)).
    bonds : array_like, shape (n_bonds, 2), optional
        Bonded pairs; if given only triangles whose three sides are bonds are kept.

    Returns
    -------
    TriangleMesh
    """
    if isinstance(packing, Packing):
        pts, radii = packing.position, packing.radius
    else:
        pts = np.ascontiguousarray(packing, dtype=np.float64)
        radii = None
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"packing must be a Packing or a finite (n, 2) array, got {pts.shape}")
    if pts.shape[0] < 3:
        raise ValueError(f"need at least 3 points for a triangulation, got {pts.shape[0]}")
    if max_side_factor is not None and not (np.isfinite(max_side_factor) and max_side_factor > 1):
        raise ValueError(
            f"max_side_factor must be a finite number > 1 or None, got {max_side_factor!r}"
        )
    tri = Delaunay(pts).simplices.astype(np.int64)
    area2 = _signed_double_area(pts, tri)
    flip = area2 < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    area2 = np.abs(area2)
    # side vectors: local side k opposite vertex k
    a, b = tri[:, [1, 2, 0]], tri[:, [2, 0, 1]]
    side_len = np.linalg.norm(pts[b] - pts[a], axis=2)
    keep = area2 > 2.0 * DEGENERATE_AREA * side_len.max(axis=1) ** 2
    if max_side_factor is not None:
        if radii is not None:
            spacing = radii[a] + radii[b]
        else:
            nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
            spacing = 0.5 * (nn[a] + nn[b])
        keep &= np.all(side_len <= max_side_factor * spacing, axis=1)
    if bonds is not None:
        bond = np.sort(np.asarray(bonds, dtype=np.int64).reshape(-1, 2), axis=1)
        n = pts.shape[0]
        bond_keys = np.unique(bond[:, 0] * n + bond[:, 1])
        side_keys = np.minimum(a, b) * n + np.maximum(a, b)
        is_bond = np.isin(side_keys, bond_keys)
        keep &= np.all(is_bond, axis=1)
    tri = tri[keep]
    # locality: triangles ordered by their smallest node
    order = np.lexsort((tri.max(axis=1), tri.min(axis=1)))
    tri = np.ascontiguousarray(tri[order])
    return _build(pts, tri, 0.5 * area2[keep][order])


def _signed_double_area(pts: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Twice the signed area of each triangle [m^2] (positive when counter-clockwise)."""
    p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def _build(pts: np.ndarray, tri: np.ndarray, area: np.ndarray) -> TriangleMesh:
    """Derive every array of a `TriangleMesh` from counter-clockwise triangles and their areas."""
    n, nt = pts.shape[0], tri.shape[0]
    a = tri[:, [1, 2, 0]]  # start of local side k
    b = tri[:, [2, 0, 1]]  # end of local side k (counter-clockwise direction)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    keys = (lo * n + hi).ravel()
    side_keys, inverse = np.unique(keys, return_inverse=True)
    sides = np.column_stack([side_keys // n, side_keys % n]).astype(np.int64)
    triangle_sides = inverse.reshape(nt, 3).astype(np.int64)
    ns = sides.shape[0]
    # a counter-clockwise triangle lies to the left of its directed side a -> b
    left = (a < b).ravel()
    side_triangles = np.full((ns, 2), -1, dtype=np.int64)
    owner = np.repeat(np.arange(nt, dtype=np.int64), 3)
    col = np.where(left, 0, 1)
    flat_slot = inverse * 2 + col
    if np.unique(flat_slot).size != flat_slot.size:
        raise ValueError("a side is shared by more than two triangles (non-manifold connectivity)")
    side_triangles.ravel()[flat_slot] = owner
    # node -> triangle CSR (stable sort keeps triangles ascending per node)
    flat = tri.ravel()
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    node_triangle_indices = (order // 3).astype(np.int64)
    node_triangle_slots = (order % 3).astype(np.int64)
    nodal_areas = np.bincount(flat, weights=np.repeat(area / 3.0, 3), minlength=n).astype(
        np.float64
    )
    side_lengths = np.linalg.norm(pts[sides[:, 1]] - pts[sides[:, 0]], axis=1)
    # interior dual faces: centroid -> midpoint of local side k, separating a and b
    centroid = pts[tri].mean(axis=1)
    mid = 0.5 * (pts[a] + pts[b])  # (nt, 3, 2)
    vec = mid - centroid[:, None, :]
    normal = np.stack([vec[..., 1], -vec[..., 0]], axis=-1)
    length = np.linalg.norm(vec, axis=2)
    normal /= length[..., None]
    ab = pts[b] - pts[a]
    sign = np.sign(np.sum(normal * ab, axis=2))
    normal *= sign[..., None]
    dual_face_nodes = np.stack([a, b], axis=-1).reshape(-1, 2)
    dual_face_normals = normal.reshape(-1, 2)
    dual_face_lengths = length.ravel()
    dual_face_midpoints = (0.5 * (mid + centroid[:, None, :])).reshape(-1, 2)
    dual_face_sides = triangle_sides.ravel().copy()
    # boundary sides and their half-side faces
    boundary_sides = np.flatnonzero(np.any(side_triangles < 0, axis=1)).astype(np.int64)
    bi, bj = sides[boundary_sides, 0], sides[boundary_sides, 1]
    d = pts[bj] - pts[bi]
    blen = np.linalg.norm(d, axis=1)
    right = np.column_stack([d[:, 1], -d[:, 0]]) / blen[:, None]
    # triangle on the left of i -> j: the outside is to the right, and vice versa
    outward = np.where((side_triangles[boundary_sides, 0] >= 0)[:, None], right, -right)
    bmid = 0.5 * (pts[bi] + pts[bj])
    boundary_face_nodes = np.column_stack([bi, bj]).ravel()
    boundary_face_normals = np.repeat(outward, 2, axis=0)
    boundary_face_lengths = np.repeat(0.5 * blen, 2)
    boundary_face_midpoints = 0.5 * (pts[boundary_face_nodes] + np.repeat(bmid, 2, axis=0))
    boundary_face_sides = np.repeat(boundary_sides, 2)
    boundary_nodes = np.unique(boundary_face_nodes).astype(np.int64)
    return TriangleMesh(
        points=pts,
        triangles=tri,
        sides=sides,
        triangle_sides=triangle_sides,
        side_triangles=side_triangles,
        node_triangle_indptr=indptr,
        node_triangle_indices=node_triangle_indices,
        node_triangle_slots=node_triangle_slots,
        triangle_areas=np.ascontiguousarray(area, dtype=np.float64),
        nodal_areas=nodal_areas,
        side_lengths=side_lengths,
        boundary_sides=boundary_sides,
        boundary_nodes=boundary_nodes,
        dual_face_nodes=np.ascontiguousarray(dual_face_nodes),
        dual_face_normals=np.ascontiguousarray(dual_face_normals),
        dual_face_lengths=dual_face_lengths,
        dual_face_midpoints=np.ascontiguousarray(dual_face_midpoints),
        dual_face_sides=dual_face_sides,
        boundary_face_nodes=boundary_face_nodes.astype(np.int64),
        boundary_face_normals=np.ascontiguousarray(boundary_face_normals),
        boundary_face_lengths=boundary_face_lengths,
        boundary_face_midpoints=np.ascontiguousarray(boundary_face_midpoints),
        boundary_face_sides=boundary_face_sides,
    )
