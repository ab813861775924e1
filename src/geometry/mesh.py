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

Orders and maps: `delaunay_mesh` keeps the node order of its input (node ``a`` is point ``a``)
but reorders the triangles (by their smallest, then largest node, for locality) and may swap
two vertices of a triangle to make it counter-clockwise; ``TriangleMesh.triangle_source`` maps
each triangle to the simplex of ``scipy.spatial.Delaunay`` it came from. Sides are sorted node
pairs; `TriangleMesh.side_index` maps any particle pairs (bonds) to them.

Validation: meshes refuse what would silently give a wrong flow domain: fewer than three
points, collinear points, coincident (or nearly coincident) points, no triangle left after
removal, non-finite positions, and non-integer node indices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange
from scipy.spatial import Delaunay, QhullError, cKDTree

from .packing import Packing

__all__ = ["TriangleMesh", "as_node_indices", "delaunay_mesh", "flipped_to_delaunay"]

#: Default of ``max_side_factor``: a triangle is removed when one of its sides is longer than
#: this multiple of the local spacing. It must exceed sqrt(2) (diagonal of a square lattice) and
#: stays below sqrt(3) (the hull sliver over the zig-zag edge of a triangular lattice).
DEFAULT_MAX_SIDE_FACTOR = 1.6

#: Triangles with ``area <= DEGENERATE_AREA * (longest side)**2`` are removed as degenerate
#: (collinear centres on a straight free boundary).
DEGENERATE_AREA = 1e-10

#: Two points closer than this fraction of the median nearest-neighbour distance are refused as
#: duplicates: Qhull drops an exact duplicate (a particle silently leaves the flow) and a near
#: duplicate gives slivers that the degeneracy cut removes (a hole in the mesh).
DUPLICATE_DISTANCE = 1e-9

#: Points whose spread across their principal line is below this fraction of the spread along
#: it are refused as collinear (no triangle has a meaningful area).
COLLINEAR_RATIO = 1e-12

#: `TriangleMesh.moved` runs its kernel on the numba threads from this many nodes up (below,
#: one thread: a parallel region costs more than the whole pass).
PARALLEL_MIN_NODES = 20_000

#: The exchange's per-mesh passes (side conductances, pressure forces, areas) run their
#: deterministic parallel forms only from this many numba threads (more than 2 untested). On
#: the 2-core development machine the 2-thread forms were 1.1-2.4x slower than the serial ones
#: at 7.4e4, 3.0e5 and 1.0e6 nodes. The pressure forces' parallel form gathers per node what
#: the serial one scatters per triangle (at 1e5 nodes: 2.73 ms on 2 threads, 1.36 ms serial);
#: the areas do the same work in both forms and still gain nothing (1.44 ms on 2 threads, 1.35
#: ms serial, 1.80 ms for the parallel form on 1 thread): these passes stream about 15 MB and
#: look bound by memory traffic there, not by arithmetic.
PARALLEL_MIN_THREADS = 4


def as_node_indices(name: str, values, n_nodes: int | None, shape_tail: tuple = ()) -> np.ndarray:
    """Validated int64 node indices in ``[0, n_nodes)`` (``>= 0`` when ``n_nodes`` is None).

    Parameters
    ----------
    name : str
        Name of the argument, used in the messages.
    values : array_like
        Integers, or floats with integral values (a float such as 2.7 is refused rather than
        truncated); booleans are refused (use ``np.flatnonzero(mask)``).
    n_nodes : int or None
        Number of nodes; None checks only that the indices are not negative.
    shape_tail : tuple of int
        Required trailing shape, e.g. ``(2,)`` for pairs; the result is reshaped to
        ``(-1, *shape_tail)``.

    Returns
    -------
    ndarray of int64
    """
    a = np.asarray(values)
    if a.dtype == bool:
        raise ValueError(f"{name} must be integer node indices, got booleans (use np.flatnonzero)")
    if a.size == 0:
        a = a.astype(np.int64)
    elif a.dtype.kind == "f":
        bad = ~(np.isfinite(a) & (a == np.round(a)))
        if np.any(bad):
            raise ValueError(
                f"{name} must be integer node indices, got {a[bad].ravel()[0].item()!r} "
                "(a float index is not truncated)"
            )
        a = a.astype(np.int64)
    elif a.dtype.kind not in "iu":
        raise ValueError(f"{name} must be integer node indices, got dtype {a.dtype}")
    a = a.astype(np.int64, copy=False)
    if shape_tail:
        if a.size and (a.ndim == 0 or a.shape[-1] != shape_tail[-1]):
            want = ", ".join(map(str, shape_tail))
            raise ValueError(f"{name} must have shape (n, {want}), got {a.shape}")
        a = a.reshape((-1, *shape_tail))
    if a.size and n_nodes is None and a.min() < 0:
        raise ValueError(f"{name} must be node indices >= 0, got {a.min()}")
    if a.size and n_nodes is not None and (a.min() < 0 or a.max() >= n_nodes):
        raise ValueError(
            f"{name} must be node indices in [0, {n_nodes}), got [{a.min()}, {a.max()}]"
        )
    return a


@dataclass(frozen=True)
class TriangleMesh:
    """Triangles of particle centres with their sides, nodal areas and dual-cell faces.

    Build with `delaunay_mesh` (or `TriangleMesh.from_triangles` for a given connectivity).
    Topology, areas and boundary faces are computed at construction; ``side_lengths`` and the
    interior dual faces (``dual_face_normals``, ``dual_face_lengths``, ``dual_face_midpoints``)
    and ``boundary_face_midpoints`` on first use (the coupling moves the mesh every step and
    needs none of them there). All lengths [m], areas [m^2].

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
    triangle_source : ndarray, shape (n_triangles,), int64
        Where each triangle came from: its row in ``scipy.spatial.Delaunay(points).simplices``
        for `delaunay_mesh` (vertices possibly reordered to counter-clockwise), its row in the
        ``triangles`` given to `from_triangles`. `moved` keeps it.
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
    boundary_sides: np.ndarray
    boundary_nodes: np.ndarray
    dual_face_nodes: np.ndarray
    dual_face_sides: np.ndarray
    boundary_face_nodes: np.ndarray
    boundary_face_normals: np.ndarray
    boundary_face_lengths: np.ndarray
    boundary_face_sides: np.ndarray
    triangle_source: np.ndarray
    _lazy: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def side_lengths(self) -> np.ndarray:
        """Side lengths [m], shape (n_sides,) (computed on first use)."""
        v = self._lazy.get("side_lengths")
        if v is None:
            v = np.empty(self.n_sides)
            _side_lengths_kernel(self.points, self.sides, v)
            self._lazy["side_lengths"] = v
        return v

    def _faces(self) -> dict:
        if "dual_face_normals" not in self._lazy:
            nt, nb = self.n_triangles, self.boundary_sides.shape[0]
            arrays = {
                "dual_face_normals": np.empty((3 * nt, 2)),
                "dual_face_lengths": np.empty(3 * nt),
                "dual_face_midpoints": np.empty((3 * nt, 2)),
                "boundary_face_midpoints": np.empty((2 * nb, 2)),
            }
            _faces_kernel(
                self.points, self.triangles, self.sides, self.boundary_sides, *arrays.values()
            )
            self._lazy.update(arrays)
        return self._lazy

    @property
    def dual_face_normals(self) -> np.ndarray:
        """Unit normal of each interior dual face, out of the cell of ``a`` into that of ``b``."""
        return self._faces()["dual_face_normals"]

    @property
    def dual_face_lengths(self) -> np.ndarray:
        """Length of each interior dual face (centroid to side midpoint) [m]."""
        return self._faces()["dual_face_lengths"]

    @property
    def dual_face_midpoints(self) -> np.ndarray:
        """Midpoint of each interior dual face [m], shape (3 n_triangles, 2)."""
        return self._faces()["dual_face_midpoints"]

    @property
    def boundary_face_midpoints(self) -> np.ndarray:
        """Midpoint of each boundary face [m], shape (2 n_boundary_sides, 2)."""
        return self._faces()["boundary_face_midpoints"]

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
        """Boolean mask, shape (n_nodes,): the node belongs to at least one triangle (read-only)."""
        v = self._lazy.get("node_in_mesh")
        if v is None:
            v = np.diff(self.node_triangle_indptr) > 0
            v.flags.writeable = False
            self._lazy["node_in_mesh"] = v
        return v

    @property
    def triangle_centroids(self) -> np.ndarray:
        """Triangle centroids, shape (n_triangles, 2) [m]."""
        return self.points[self.triangles].mean(axis=1)

    @property
    def triangle_angles(self) -> np.ndarray:
        """Interior angle of every triangle at each of its vertices [rad].

        Returns
        -------
        ndarray, shape (n_triangles, 3)
            Column ``k`` is the angle at vertex ``triangles[:, k]``, in (0, pi); each row sums
            to pi. The solid area of a dual cell made of disk sectors is
            ``sum_T theta_Tk r_a^2 / 2`` over the node's triangles.
        """
        p = self.points[self.triangles]  # (nt, 3, 2)
        u = p[:, [1, 2, 0]] - p  # to the next vertex
        v = p[:, [2, 0, 1]] - p  # to the previous vertex
        cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        dot = u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
        return np.arctan2(cross, dot)

    @property
    def min_angle(self) -> float:
        """Smallest interior angle of the mesh [rad] (that of `triangle_angles`, to round-off).

        One pass over the triangles without trigonometry: the largest cosine of an angle,
        ``u . v / (|u| |v|)``, then one ``arccos``. An inverted or degenerate triangle gives 0.
        """
        if self.n_triangles == 0:
            return math.pi
        return float(np.arccos(min(1.0, _max_angle_cosine(self.points, self.triangles))))

    def side_index(self, pairs) -> np.ndarray:
        """Side index of each particle pair, ``-1`` where the pair is not a side of the mesh.

        Parameters
        ----------
        pairs : array_like of int, shape (n_pairs, 2)
            Node pairs in either order (e.g. the bonds ``(i, j)`` of a lattice).

        Returns
        -------
        ndarray of int64, shape (n_pairs,)
            Index into ``sides`` (so ``sides[s] == sorted(pair)``), or ``-1``.
        """
        p = as_node_indices("pairs", pairs, self.n_nodes, (2,))
        n = np.int64(self.n_nodes)
        lo, hi = np.minimum(p[:, 0], p[:, 1]), np.maximum(p[:, 0], p[:, 1])
        keys = lo * n + hi
        side_keys = self.sides[:, 0] * n + self.sides[:, 1]  # ascending by construction
        pos = np.minimum(np.searchsorted(side_keys, keys), side_keys.size - 1)
        return np.where(side_keys[pos] == keys, pos, -1).astype(np.int64)

    @classmethod
    def from_triangles(cls, points, triangles) -> TriangleMesh:
        """Build the mesh of a given connectivity.

        Parameters
        ----------
        points : array_like, shape (n_nodes, 2)
            Node positions [m], finite.
        triangles : array_like of int, shape (n_triangles, 3)
            Node triples (at least one), either orientation (they are made counter-clockwise);
            each must have a positive area and every side may be shared by at most two
            triangles. The order is kept (``triangle_source`` is ``arange``).
        """
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"points must be a finite (n, 2) array, got shape {pts.shape}")
        n = pts.shape[0]
        tri = as_node_indices("triangles", triangles, n, (3,)).copy()
        if tri.shape[0] == 0:
            raise ValueError("triangles must hold at least one triangle, got none")
        area2 = _signed_double_area(pts, tri)
        flip = area2 < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        area2 = np.abs(area2)
        if np.any(area2 <= 0):
            bad = int(np.flatnonzero(area2 <= 0)[0])
            raise ValueError(
                f"triangles must have positive area, {int(np.sum(area2 <= 0))} do not "
                f"(first: triangle {bad}, nodes {tri[bad].tolist()})"
            )
        return _build(pts, tri, 0.5 * area2, np.arange(tri.shape[0], dtype=np.int64))

    def moved(self, positions) -> TriangleMesh:
        """The same topology on new node positions (the coupling's small-motion update).

        Only the geometric arrays are recomputed (one numba pass over the triangles and the
        boundary sides); sides, adjacency and face-node maps are shared with this mesh, so
        ``moved.triangles is self.triangles``.

        Parameters
        ----------
        positions : array_like, shape (n_nodes, 2)
            New node positions [m], finite.

        Raises
        ------
        ValueError
            If a position is not finite, or a triangle has inverted or collapsed
            (signed area <= 0): rebuild the mesh (`delaunay_mesh`).
        """
        pts = np.ascontiguousarray(positions, dtype=np.float64)
        if pts.shape != self.points.shape:
            raise ValueError(f"positions must have shape {self.points.shape}, got {pts.shape}")
        if not np.isfinite(pts).all():
            a = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
            raise ValueError(f"positions must be finite, node {a} is at {pts[a].tolist()}")
        return _with_geometry(self, pts)

    def same_topology(self, other: TriangleMesh) -> bool:
        """True when ``other`` has the same nodes count and triangles (e.g. ``self.moved(x)``)."""
        if not isinstance(other, TriangleMesh):
            return False
        if other.triangles is self.triangles:
            return True
        return other.n_nodes == self.n_nodes and np.array_equal(other.triangles, self.triangles)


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
    nodal area; `TriangleMesh.node_in_mesh` marks them. Node ``a`` of the mesh is point ``a``
    of the input; the triangles are sorted by their smallest then largest node (locality) and
    ``triangle_source`` gives each one's row in ``scipy.spatial.Delaunay(points).simplices``.

    Parameters
    ----------
    packing : Packing or array_like, shape (n, 2)
        Disk centres [m] (with radii for a `Packing`); at least 3 points, finite, not all on a
        line, no two closer than ``DUPLICATE_DISTANCE`` times the median nearest-neighbour
        distance.
    max_side_factor : float or None
        Longest allowed side as a multiple of the local spacing, > 1 (default 1.6: keeps the
        diagonals of a square lattice, sqrt(2), and removes hull slivers of a triangular
        lattice, sqrt(3)).
    bonds : array_like of int, shape (n_bonds, 2), optional
        Bonded pairs; if given only triangles whose three sides are bonds are kept.

    Returns
    -------
    TriangleMesh

    Raises
    ------
    ValueError
        For the invalid inputs above, or when no triangle survives the removal criterion.
    """
    if isinstance(packing, Packing):
        pts, radii = packing.position, packing.radius
    else:
        pts = np.ascontiguousarray(packing, dtype=np.float64)
        radii = None
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"packing must be a Packing or a finite (n, 2) array, got {pts.shape}")
    n = pts.shape[0]
    if n < 3:
        raise ValueError(f"packing: need at least 3 points for a triangulation, got {n}")
    real = isinstance(max_side_factor, int | float | np.integer | np.floating)
    if max_side_factor is not None and not (
        real and np.isfinite(max_side_factor) and max_side_factor > 1
    ):
        raise ValueError(
            f"max_side_factor must be a finite number > 1 or None, got {max_side_factor!r}"
        )
    bond = None if bonds is None else np.sort(as_node_indices("bonds", bonds, n, (2,)), axis=1)
    _check_not_collinear(pts)
    try:
        delaunay = Delaunay(pts)
    except QhullError as exc:  # pragma: no cover - the checks above catch the known causes
        raise ValueError(
            f"packing: the points cannot be triangulated ({exc.args[0][:80]})"
        ) from None
    if delaunay.coplanar.size:  # Qhull leaves out a point that coincides with another
        i, j = sorted(int(v) for v in delaunay.coplanar[0, [0, 2]])
        raise ValueError(
            f"packing: points {i} and {j} coincide (at {pts[i].tolist()}): remove one of them"
        )
    tri = delaunay.simplices.astype(np.int64)
    area2 = _signed_double_area(pts, tri)
    flip = area2 < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    area2 = np.abs(area2)
    # side vectors: local side k opposite vertex k
    a, b = tri[:, [1, 2, 0]], tri[:, [2, 0, 1]]
    side_len = np.linalg.norm(pts[b] - pts[a], axis=2)
    _check_not_coincident(pts, a, b, side_len)
    degenerate = ~(area2 > 2.0 * DEGENERATE_AREA * side_len.max(axis=1) ** 2)
    keep = ~degenerate
    long_side = np.zeros(tri.shape[0], dtype=bool)
    if max_side_factor is not None:
        if radii is not None:
            spacing = radii[a] + radii[b]
        else:
            nn = cKDTree(pts).query(pts, k=2)[0][:, 1]
            spacing = 0.5 * (nn[a] + nn[b])
        long_side = ~np.all(side_len <= max_side_factor * spacing, axis=1)
        keep &= ~long_side
    unbonded = np.zeros(tri.shape[0], dtype=bool)
    if bond is not None:
        bond_keys = np.unique(bond[:, 0] * n + bond[:, 1])
        side_keys = np.minimum(a, b) * n + np.maximum(a, b)
        unbonded = ~np.all(np.isin(side_keys, bond_keys), axis=1)
        keep &= ~unbonded
    if not keep.any():
        raise ValueError(
            f"delaunay_mesh: no triangle left of {tri.shape[0]} ({int(long_side.sum())} with a "
            f"side longer than max_side_factor = {max_side_factor!r} spacings, "
            f"{int(unbonded.sum())} with a side that is not a bond, {int(degenerate.sum())} "
            "degenerate)"
        )
    source = np.flatnonzero(keep).astype(np.int64)
    tri = tri[keep]
    # locality: triangles ordered by their smallest node
    order = np.lexsort((tri.max(axis=1), tri.min(axis=1)))
    tri = np.ascontiguousarray(tri[order])
    return _build(pts, tri, 0.5 * area2[keep][order], source[order])


def flipped_to_delaunay(mesh: TriangleMesh, positions) -> TriangleMesh:
    """The mesh on new positions with its interior sides flipped until it is Delaunay.

    Lawson's algorithm: an interior side whose opposite vertex lies inside the circumcircle
    of the other triangle (by more than a relative ``FLIP_TOLERANCE``, so cocircular points
    do not flip back and forth) is replaced by the other diagonal of its quadrilateral, and
    the four sides around it are looked at again. It keeps the nodes, the number of triangles
    and the boundary sides (the domain: holes and free surfaces stay where they are), and ends
    with the Delaunay triangulation of that domain; on a convex point set with no removed
    triangle this is `delaunay_mesh` (``max_side_factor=None``) of the new positions. The cost
    is one pass over the triangles plus a few operations per flip, against a Qhull
    triangulation for `delaunay_mesh`. The triangles keep their rows (a flip rewrites its two
    in place), and ``triangle_source`` with them.

    Parameters
    ----------
    mesh : TriangleMesh
        The current mesh.
    positions : array_like, shape (n_nodes, 2)
        New node positions [m], finite.

    Raises
    ------
    ValueError
        If a position is not finite or a triangle has inverted or collapsed on the new
        positions (flips cannot repair that: rebuild with `delaunay_mesh`).
    """
    moved = mesh.moved(positions)  # validates and refuses inverted triangles
    tri = moved.triangles.copy()
    st, ts = moved.side_triangles, moved.triangle_sides
    nbr = np.where(st[ts, 0] == np.arange(tri.shape[0])[:, None], st[ts, 1], st[ts, 0])
    flips = _lawson_flips(moved.points, tri, np.ascontiguousarray(nbr), FLIP_TOLERANCE)
    if flips < 0:
        raise ValueError("flipped_to_delaunay: the flips did not converge (rebuild the mesh)")
    if flips == 0:
        return moved
    # each flip rewrites its two triangles in their own rows: the order (and so the locality
    # of the triangle passes) of the mesh is kept, and so is triangle_source
    return _build(moved.points, tri, moved.triangle_areas, moved.triangle_source)


#: Relative tolerance of the in-circle test of `flipped_to_delaunay` (of the products of the
#: squared side lengths): a side flips only when clearly not Delaunay.
FLIP_TOLERANCE = 1e-10


@njit(cache=True)
def _incircle(pts, a, b, c, d):
    """Positive when ``d`` lies inside the circumcircle of the counter-clockwise ``a, b, c``.

    Returns (determinant, scale): the scale is the sum of the magnitudes of its terms, for a
    relative tolerance.
    """
    adx = pts[a, 0] - pts[d, 0]
    ady = pts[a, 1] - pts[d, 1]
    bdx = pts[b, 0] - pts[d, 0]
    bdy = pts[b, 1] - pts[d, 1]
    cdx = pts[c, 0] - pts[d, 0]
    cdy = pts[c, 1] - pts[d, 1]
    ad = adx * adx + ady * ady
    bd = bdx * bdx + bdy * bdy
    cd = cdx * cdx + cdy * cdy
    t1 = ad * (bdx * cdy - bdy * cdx)
    t2 = bd * (cdx * ady - cdy * adx)
    t3 = cd * (adx * bdy - ady * bdx)
    return t1 + t2 + t3, abs(t1) + abs(t2) + abs(t3)


@njit(cache=True)
def _lawson_flips(pts, tri, nbr, tol):
    """Flip interior sides of counter-clockwise ``tri`` in place until all are Delaunay.

    ``nbr[t, k]`` is the triangle across local side ``k`` of ``t`` (-1 on the boundary), kept
    up to date. Returns the number of flips, or -1 if they exceed 50 per triangle (a
    non-terminating case: the caller rebuilds).
    """
    nt = tri.shape[0]
    cap = 3 * nt + 64
    stack_t = np.empty(cap, dtype=np.int64)
    stack_k = np.empty(cap, dtype=np.int64)
    top = 0
    for t in range(nt):
        for k in range(3):
            if nbr[t, k] > t:
                stack_t[top] = t
                stack_k[top] = k
                top += 1
    flips = 0
    while top > 0:
        top -= 1
        t = stack_t[top]
        k = stack_k[top]
        u = nbr[t, k]
        if u < 0:
            continue
        a = tri[t, k]
        b = tri[t, (k + 1) % 3]
        c = tri[t, (k + 2) % 3]
        m = 0
        while nbr[u, m] != t:
            m += 1
        d = tri[u, m]
        det, scale = _incircle(pts, a, b, c, d)
        if not det > tol * scale:
            continue
        flips += 1
        if flips > 50 * nt + 1000:
            return -1
        n_ca = nbr[t, (k + 1) % 3]
        n_ab = nbr[t, (k + 2) % 3]
        n_bd = nbr[u, (m + 1) % 3]
        n_dc = nbr[u, (m + 2) % 3]
        # t = (a, b, d), u = (a, d, c): both counter-clockwise (the quad a, b, d, c is convex)
        tri[t, 0], tri[t, 1], tri[t, 2] = a, b, d
        nbr[t, 0], nbr[t, 1], nbr[t, 2] = n_bd, u, n_ab
        tri[u, 0], tri[u, 1], tri[u, 2] = a, d, c
        nbr[u, 0], nbr[u, 1], nbr[u, 2] = n_dc, n_ca, t
        if n_bd >= 0:
            for j in range(3):
                if nbr[n_bd, j] == u:
                    nbr[n_bd, j] = t
        if n_ca >= 0:
            for j in range(3):
                if nbr[n_ca, j] == t:
                    nbr[n_ca, j] = u
        if top + 4 > cap:  # grow the stack
            cap *= 2
            nt_ = np.empty(cap, dtype=np.int64)
            nk_ = np.empty(cap, dtype=np.int64)
            nt_[:top] = stack_t[:top]
            nk_[:top] = stack_k[:top]
            stack_t, stack_k = nt_, nk_
        stack_t[top], stack_k[top] = t, 0
        stack_t[top + 1], stack_k[top + 1] = t, 2
        stack_t[top + 2], stack_k[top + 2] = u, 0
        stack_t[top + 3], stack_k[top + 3] = u, 1
        top += 4
    return flips


def _check_not_collinear(pts: np.ndarray) -> None:
    """Refuse a point set without area (all points on one line), before Qhull sees it."""
    centred = pts - pts.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[1] <= COLLINEAR_RATIO * s[0]:
        raise ValueError(
            f"packing: all {pts.shape[0]} points are collinear (on one line): a triangulation "
            "needs points that span an area"
        )


def _check_not_coincident(pts, a, b, side_len) -> None:
    """Refuse two points closer than ``DUPLICATE_DISTANCE`` times the median spacing.

    A point's nearest neighbour is one of its Delaunay neighbours, so the shortest side at each
    node of the full triangulation is its nearest-neighbour distance.
    """
    n = pts.shape[0]
    nn = np.full(n, np.inf)
    np.minimum.at(nn, a.ravel(), side_len.ravel())
    np.minimum.at(nn, b.ravel(), side_len.ravel())
    finite = nn[np.isfinite(nn)]
    scale = float(np.median(finite)) if finite.size else 0.0
    close = side_len <= DUPLICATE_DISTANCE * scale
    if close.any():
        t, k = (int(v) for v in np.argwhere(close)[0])
        i, j = sorted((int(a[t, k]), int(b[t, k])))
        raise ValueError(
            f"packing: points {i} and {j} coincide (distance {side_len[t, k]:.3g} m, median "
            f"spacing {scale:.3g} m, at {pts[i].tolist()}): remove one of them"
        )


def _signed_double_area(pts: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Twice the signed area of each triangle [m^2] (positive when counter-clockwise)."""
    p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


@njit(cache=True)
def _side_lengths_kernel(pts, sides, out):
    """``out[s]`` = length of side ``s`` [m]."""
    for s in range(sides.shape[0]):
        dx = pts[sides[s, 1], 0] - pts[sides[s, 0], 0]
        dy = pts[sides[s, 1], 1] - pts[sides[s, 0], 1]
        out[s] = np.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def _faces_kernel(pts, tri, sides, boundary_sides, normals, lengths, midpoints, bmidpoints):
    """Interior dual faces and boundary-face midpoints of counter-clockwise triangles.

    Interior face ``3 t + k``: from the centroid of ``t`` to the midpoint of its local side
    ``k`` (vertices ``a = (k+1) % 3 -> b = (k+2) % 3``); unit normal from the cell of ``a``
    into that of ``b``; midpoint [m]. Boundary faces ``2 m, 2 m + 1``: the halves of boundary
    side ``m`` at its first and second node.
    """
    for t in range(tri.shape[0]):
        cx = (pts[tri[t, 0], 0] + pts[tri[t, 1], 0] + pts[tri[t, 2], 0]) / 3.0
        cy = (pts[tri[t, 0], 1] + pts[tri[t, 1], 1] + pts[tri[t, 2], 1]) / 3.0
        for k in range(3):
            a = tri[t, (k + 1) % 3]
            b = tri[t, (k + 2) % 3]
            mx = 0.5 * (pts[a, 0] + pts[b, 0])
            my = 0.5 * (pts[a, 1] + pts[b, 1])
            vx = mx - cx
            vy = my - cy
            length = np.sqrt(vx * vx + vy * vy)
            nx = vy / length
            ny = -vx / length
            if nx * (pts[b, 0] - pts[a, 0]) + ny * (pts[b, 1] - pts[a, 1]) < 0.0:
                nx = -nx
                ny = -ny
            f = 3 * t + k
            normals[f, 0] = nx
            normals[f, 1] = ny
            lengths[f] = length
            midpoints[f, 0] = 0.5 * (mx + cx)
            midpoints[f, 1] = 0.5 * (my + cy)
    for m in range(boundary_sides.shape[0]):
        s = boundary_sides[m]
        i = sides[s, 0]
        j = sides[s, 1]
        bx = 0.5 * (pts[i, 0] + pts[j, 0])
        by = 0.5 * (pts[i, 1] + pts[j, 1])
        for h in range(2):
            node = i if h == 0 else j
            bmidpoints[2 * m + h, 0] = 0.5 * (pts[node, 0] + bx)
            bmidpoints[2 * m + h, 1] = 0.5 * (pts[node, 1] + by)


@njit(cache=True)
def _boundary_faces(pts, sides, boundary_sides, side_triangles, normals, lengths):
    """Outward unit normal and length (half the side) of every boundary face [m]."""
    for m in range(boundary_sides.shape[0]):
        s = boundary_sides[m]
        i = sides[s, 0]
        j = sides[s, 1]
        dx = pts[j, 0] - pts[i, 0]
        dy = pts[j, 1] - pts[i, 1]
        blen = np.sqrt(dx * dx + dy * dy)
        # the triangle on the left of i -> j: the outside is to the right, and vice versa
        sign = 1.0 if side_triangles[s, 0] >= 0 else -1.0
        for h in range(2):
            f = 2 * m + h
            normals[f, 0] = sign * dy / blen
            normals[f, 1] = -sign * dx / blen
            lengths[f] = 0.5 * blen


#: Rows per block of the parallel passes (one call of a row kernel per block).
BLOCK = 4096


@njit(cache=True)
def _triangle_area_rows(lo, hi, pts, tri, area, third):
    """Areas of triangles ``lo:hi`` (half the signed double area) and a third of each [m^2].

    Returns how many are not positive (inverted or collapsed).
    """
    bad = 0
    for t in range(lo, hi):
        i, j, k = tri[t, 0], tri[t, 1], tri[t, 2]
        a2 = (pts[j, 0] - pts[i, 0]) * (pts[k, 1] - pts[i, 1]) - (pts[j, 1] - pts[i, 1]) * (
            pts[k, 0] - pts[i, 0]
        )
        area[t] = 0.5 * a2
        third[t] = area[t] / 3.0
        if not a2 > 0.0:
            bad += 1
    return bad


@njit(cache=True)
def _max_angle_cosine(pts, tri):
    """The largest cosine of an interior angle over the triangles (2 for a non-positive area)."""
    worst = -1.0
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        abx, aby = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]
        bcx, bcy = pts[c, 0] - pts[b, 0], pts[c, 1] - pts[b, 1]
        cax, cay = pts[a, 0] - pts[c, 0], pts[a, 1] - pts[c, 1]
        if abx * bcy - aby * bcx <= 0.0:
            return 2.0
        lab = np.sqrt(abx * abx + aby * aby)
        lbc = np.sqrt(bcx * bcx + bcy * bcy)
        lca = np.sqrt(cax * cax + cay * cay)
        # the angle at a is between ab and -ca, at b between bc and -ab, at c between ca and -bc
        ca_ = -(abx * cax + aby * cay) / (lab * lca)
        cb_ = -(bcx * abx + bcy * aby) / (lbc * lab)
        cc_ = -(cax * bcx + cay * bcy) / (lca * lbc)
        worst = max(worst, max(ca_, max(cb_, cc_)))
    return worst


@njit(cache=True)
def _nodal_area_rows(lo, hi, indptr, indices, third, nodal):
    """Nodal areas of nodes ``lo:hi``: their triangles' thirds in CSR order [m^2]."""
    for a in range(lo, hi):
        s = 0.0
        for q in range(indptr[a], indptr[a + 1]):
            s += third[indices[q]]
        nodal[a] = s


@njit(cache=True)
def _areas_serial(pts, tri, indptr, indices, area, third, nodal):
    bad = _triangle_area_rows(0, tri.shape[0], pts, tri, area, third)
    _nodal_area_rows(0, pts.shape[0], indptr, indices, third, nodal)
    return bad


@njit(cache=True, parallel=True)
def _areas_parallel(pts, tri, indptr, indices, area, third, nodal):
    nt, n = tri.shape[0], pts.shape[0]
    bad = 0
    for blk in prange((nt + BLOCK - 1) // BLOCK):
        bad += _triangle_area_rows(blk * BLOCK, min(nt, (blk + 1) * BLOCK), pts, tri, area, third)
    for blk in prange((n + BLOCK - 1) // BLOCK):
        _nodal_area_rows(blk * BLOCK, min(n, (blk + 1) * BLOCK), indptr, indices, third, nodal)
    return bad


def _areas(pts, tri, indptr, indices, area, nodal) -> int:
    """Triangle areas (half the signed double area, <= 0 when inverted) and nodal areas [m^2].

    ``nodal[a]`` is the sum of ``area[t] / 3`` over the node's triangles in the order of the
    node-to-triangle CSR (ascending triangles: the order of a scatter over triangles, so the
    same floats on any thread count). Returns the number of triangles with ``area <= 0``.
    """
    third = np.empty(tri.shape[0])
    if pts.shape[0] >= PARALLEL_MIN_NODES and numba.get_num_threads() >= PARALLEL_MIN_THREADS:
        return _areas_parallel(pts, tri, indptr, indices, area, third, nodal)
    return _areas_serial(pts, tri, indptr, indices, area, third, nodal)


@njit(cache=True)
def _topology(tri, n):
    """Sides and node-to-triangle CSR of counter-clockwise triangles (one pass per node).

    Returns ``(sides, triangle_sides, side_triangles, indptr, indices, slots, ok)``:

    - ``indptr, indices, slots``: each node's triangles in ascending order, with the node's
      local vertex slot in each;
    - ``sides`` (n_sides, 2): the distinct sides ``(lo, hi)``, ``lo < hi``, in ascending
      ``(lo, hi)``; ``triangle_sides[t, k]`` the side of local side ``k`` of ``t`` (from
      vertex ``k + 1`` to ``k + 2``); ``side_triangles[s]`` the triangle on the left of
      ``lo -> hi`` and the one on its right (-1: none);
    - ``ok`` False when a side has two triangles on one side (non-manifold connectivity).
    """
    nt = tri.shape[0]
    indptr = np.zeros(n + 1, dtype=np.int64)
    for t in range(nt):
        for k in range(3):
            indptr[tri[t, k] + 1] += 1
    for a in range(n):
        indptr[a + 1] += indptr[a]
    fill = indptr[:-1].copy()
    indices = np.empty(3 * nt, dtype=np.int64)
    slots = np.empty(3 * nt, dtype=np.int64)
    for t in range(nt):
        for k in range(3):
            a = tri[t, k]
            indices[fill[a]] = t
            slots[fill[a]] = k
            fill[a] += 1
    cap = 3 * nt
    sides = np.empty((cap, 2), dtype=np.int64)
    side_triangles = np.full((cap, 2), -1, dtype=np.int64)
    triangle_sides = np.empty((nt, 3), dtype=np.int64)
    most = 0
    for a in range(n):
        most = max(most, indptr[a + 1] - indptr[a])
    other = np.empty(2 * most, dtype=np.int64)  # a node's sides to higher nodes, per triangle
    owner = np.empty(2 * most, dtype=np.int64)
    local = np.empty(2 * most, dtype=np.int64)
    ns = 0
    ok = True
    for lo in range(n):
        m = 0
        for q in range(indptr[lo], indptr[lo + 1]):
            t = indices[q]
            s = slots[q]
            for h in range(2):  # the two local sides that touch lo: s + 2 and s + 1
                k = (s + 2 - h) % 3
                a = tri[t, (k + 1) % 3]
                b = tri[t, (k + 2) % 3]
                o = b if a == lo else a
                if o > lo:
                    # insertion by (other node, triangle): ascending, stable
                    r = m
                    while r > 0 and (other[r - 1] > o or (other[r - 1] == o and owner[r - 1] > t)):
                        other[r] = other[r - 1]
                        owner[r] = owner[r - 1]
                        local[r] = local[r - 1]
                        r -= 1
                    other[r] = o
                    owner[r] = t
                    local[r] = k
                    m += 1
        r = 0
        while r < m:
            o = other[r]
            sides[ns, 0] = lo
            sides[ns, 1] = o
            while r < m and other[r] == o:
                t = owner[r]
                k = local[r]
                triangle_sides[t, k] = ns
                col = 0 if tri[t, (k + 1) % 3] < tri[t, (k + 2) % 3] else 1
                if side_triangles[ns, col] >= 0:
                    ok = False
                side_triangles[ns, col] = t
                r += 1
            ns += 1
    return sides[:ns], triangle_sides, side_triangles[:ns], indptr, indices, slots, ok


def _build(pts: np.ndarray, tri: np.ndarray, area: np.ndarray, source: np.ndarray) -> TriangleMesh:
    """Derive every array of a `TriangleMesh` from counter-clockwise triangles and their areas."""
    n = pts.shape[0]
    tri = np.ascontiguousarray(tri, dtype=np.int64)
    a = tri[:, [1, 2, 0]]  # start of local side k
    b = tri[:, [2, 0, 1]]  # end of local side k (counter-clockwise direction)
    sides, triangle_sides, side_triangles, indptr, indices, slots, ok = _topology(tri, n)
    if not ok:
        raise ValueError("a side is shared by more than two triangles (non-manifold connectivity)")
    boundary_sides = np.flatnonzero(np.any(side_triangles < 0, axis=1)).astype(np.int64)
    boundary_face_nodes = sides[boundary_sides].ravel().astype(np.int64)
    topology = TriangleMesh(
        points=pts,
        triangles=tri,
        sides=sides,
        triangle_sides=triangle_sides,
        side_triangles=side_triangles,
        node_triangle_indptr=indptr,
        node_triangle_indices=indices,
        node_triangle_slots=slots,
        triangle_areas=area,
        nodal_areas=area,
        boundary_sides=boundary_sides,
        boundary_nodes=_sorted_unique(boundary_face_nodes, n),
        dual_face_nodes=np.ascontiguousarray(np.stack([a, b], axis=-1).reshape(-1, 2)),
        dual_face_sides=triangle_sides.ravel().copy(),
        boundary_face_nodes=boundary_face_nodes,
        boundary_face_normals=area,
        boundary_face_lengths=area,
        boundary_face_sides=np.repeat(boundary_sides, 2),
        triangle_source=np.ascontiguousarray(source, dtype=np.int64),
    )
    return _with_geometry(topology, pts)


def _sorted_unique(nodes: np.ndarray, n: int) -> np.ndarray:
    """Ascending distinct values of node indices in ``[0, n)`` (``np.unique`` without hashing)."""
    mask = np.zeros(n, dtype=bool)
    mask[nodes] = True
    return np.flatnonzero(mask).astype(np.int64)


def _with_geometry(topology: TriangleMesh, pts: np.ndarray) -> TriangleMesh:
    """A mesh with the topology arrays of ``topology`` and the geometry of ``pts``.

    Raises ValueError when a triangle has inverted or collapsed (area <= 0).
    """
    nt, nb = topology.n_triangles, topology.boundary_sides.shape[0]
    tri = topology.triangles
    nodal = np.empty(pts.shape[0])
    tri_area = np.empty(nt)
    bad = _areas(
        pts, tri, topology.node_triangle_indptr, topology.node_triangle_indices, tri_area, nodal
    )
    if bad:
        t = int(np.flatnonzero(~(tri_area > 0))[0])
        raise ValueError(
            f"{bad} triangles inverted or collapsed (area <= 0; first: triangle {t}, nodes "
            f"{tri[t].tolist()}): rebuild the mesh"
        )
    bface_normals = np.empty((2 * nb, 2))
    bface_lengths = np.empty(2 * nb)
    _boundary_faces(
        pts, topology.sides, topology.boundary_sides, topology.side_triangles, bface_normals,
        bface_lengths,
    )  # fmt: skip
    lazy = {k: v for k, v in topology._lazy.items() if k in _TOPOLOGY_CACHE}
    return TriangleMesh(
        points=pts,
        triangles=tri,
        sides=topology.sides,
        triangle_sides=topology.triangle_sides,
        side_triangles=topology.side_triangles,
        node_triangle_indptr=topology.node_triangle_indptr,
        node_triangle_indices=topology.node_triangle_indices,
        node_triangle_slots=topology.node_triangle_slots,
        triangle_areas=tri_area,
        nodal_areas=nodal,
        boundary_sides=topology.boundary_sides,
        boundary_nodes=topology.boundary_nodes,
        dual_face_nodes=topology.dual_face_nodes,
        dual_face_sides=topology.dual_face_sides,
        boundary_face_nodes=topology.boundary_face_nodes,
        boundary_face_normals=bface_normals,
        boundary_face_lengths=bface_lengths,
        boundary_face_sides=topology.boundary_face_sides,
        triangle_source=topology.triangle_source,
        _lazy=lazy,
    )


#: Cached values that depend on the topology only (shared by `TriangleMesh.moved` meshes).
_TOPOLOGY_CACHE = ("node_in_mesh",)
