"""Mass-conserving transfer of fluid between two triangulations of the same nodes.

When the particles move far, the coupling rebuilds the Delaunay mesh of their centres; the
nodes (particles) persist, the triangles and so the dual cells change. Keeping each node's
mass and recomputing its pressure from the new cell volume is conservative but wrong: an edge
flip changes four nodal areas by about 1/6, and water (``B = 2.2 GPa``) would jump by hundreds
of MPa. Instead the mass is shared by the overlap of the cells (docs/fluid.md, remeshing).

Rule. With ``C_b`` the old dual cell of node ``b``, ``C'_a`` the new one of node ``a`` and
``m_b`` the fluid mass of ``b``:

1. ``m'_a = sum_b m_b |C'_a cap C_b| / |C_b|``: each old cell's mass is spread uniformly over its
   area, and each new cell takes what lies inside it (`dual_cell_overlap`).
2. The part of an old cell that no new cell covers (the covered regions differ: a triangle was
   dropped, e.g. across a crack that opened) stays with its own node, whose new cell receives
   it; so the total is conserved to round-off even where the covered regions differ.
3. A node that leaves the mesh (in no new triangle) gives that uncovered part to the new cells
   that overlap its old cell, in proportion to the overlap; if none does, to its old mesh
   neighbours that are in the new mesh, in proportion to their new cell area; if none is left
   either (a detached fragment), the mass leaves the flow domain and is booked as *removed*.
4. A new cell's area that no old cell covered (pore space that joins the flow domain: a
   triangle added where the old mesh had none, a node that joins the mesh) receives nothing
   from this transfer. `DarcyFlow.remesh` then fills it, by default, with fluid at the node's
   pressure before the remesh (for a node that joins: the mean pressure of its new
   neighbours that had fluid, else its own frozen pressure), and books that mass as added
   (``removed`` negative); with ``new_pore_space="empty"`` it stays empty, which refuses a
   node whose whole new cell is uncovered (it would hold no fluid).

Limits. With the same node positions and the same covered region (a Delaunay remesh of a
mesh without removed triangles, e.g. edge flips) the transfer is exact in the sense that a
uniform density stays uniform to round-off. Where an old cell is not covered (rules 2-3),
mass is conserved but the density of the receiving cell rises by the uncovered fraction (for
a liquid ``dp = B dA / A``, hundreds of MPa for water): keep the removal criterion stable
between remeshes (`TransferReport.uncovered_old_area` tells). The cells may
also be at different positions (the old mesh at the last valid positions, the new one at the
current ones): the overlap is then taken in space, which is first order in the motion; the
recommended use is to `DarcyFlow.move` first and remesh at equal positions.

Cost: triangles with the same three nodes at the same positions in both meshes are matched in
one pass (numba) and transferred quadrilateral by quadrilateral; only changed triangles are
clipped, against candidates from a uniform grid, in blocks on the numba threads (the pieces
come out in the same order on any thread count).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from particle_lattice.geometry.mesh import TriangleMesh

from . import _overlap_kernels

__all__ = ["TransferReport", "dual_cell_overlap", "transfer_mass"]

#: Changed triangles from which the clipping runs on the numba threads.
PARALLEL_MIN_CHANGED = 2048

_FREE, _PRESCRIBED = 1, 2


@dataclass(frozen=True)
class TransferReport:
    """What one `DarcyFlow.remesh` did [kg, m^2].

    Attributes
    ----------
    stored_before, stored_after : float
        Fluid mass on the free nodes before and after [kg]. They differ only by the exchanges
        below (and round-off):
        ``after = before - to_prescribed + from_prescribed - removed + added``.
    to_prescribed : float
        Mass of free cells that went to prescribed-pressure nodes (booked as outflow) [kg].
    from_prescribed : float
        Mass of prescribed-pressure cells that went to free nodes (booked as inflow) [kg].
    removed : float
        Mass of free nodes that left the mesh with nowhere to go (rule 3) [kg].
    changed_triangles : tuple of int
        ``(old, new)``: triangles not present, with the same nodes at the same positions, in
        the other mesh (the ones clipped).
    overlapping_pairs : int
        Pairs of (old, new) triangles whose overlap was clipped.
    added : float
        Mass that filled new pore space (rule 4, ``new_pore_space="fill"``) [kg].
    uncovered_old_area, uncovered_new_area : float
        Area of the old cells that no new cell covers, and of the new cells that no old cell
        covers [m^2] (zero when the covered regions agree).
    nodes_left, nodes_joined : ndarray of int64
        Nodes in the old mesh and not in the new one, and the reverse.
    """

    stored_before: float
    stored_after: float
    to_prescribed: float
    from_prescribed: float
    removed: float
    added: float
    changed_triangles: tuple
    overlapping_pairs: int
    uncovered_old_area: float
    uncovered_new_area: float
    nodes_left: np.ndarray
    nodes_joined: np.ndarray


def _check_meshes(old_mesh, new_mesh):
    for name, m in (("old_mesh", old_mesh), ("new_mesh", new_mesh)):
        if not isinstance(m, TriangleMesh):
            raise ValueError(f"{name} must be a TriangleMesh, got {type(m).__name__}")
    if old_mesh.n_nodes != new_mesh.n_nodes:
        raise ValueError(
            f"new_mesh must have the {old_mesh.n_nodes} nodes of old_mesh, got {new_mesh.n_nodes}"
        )


def _clipped(old_mesh: TriangleMesh, new_mesh: TriangleMesh):
    """Matches of unchanged triangles, and the clipped pieces of the changed ones.

    Returns ``(match, (old_node, new_node, area), (n_old_changed, n_new_changed), pairs)``.
    """
    match = np.empty(old_mesh.n_triangles, dtype=np.int64)
    _overlap_kernels.match_triangles(
        old_mesh.points,
        old_mesh.triangles,
        new_mesh.points,
        new_mesh.triangles,
        new_mesh.node_triangle_indptr,
        new_mesh.node_triangle_indices,
        match,
    )
    same = match >= 0
    matched_new = np.zeros(new_mesh.n_triangles, dtype=bool)
    matched_new[match[same]] = True
    old_sel = np.flatnonzero(~same).astype(np.int64)
    new_sel = np.flatnonzero(~matched_new).astype(np.int64)
    parallel = old_sel.size >= PARALLEL_MIN_CHANGED and numba.get_num_threads() > 1
    o, n, a, pairs = _overlap_kernels.clipped_pieces(
        old_mesh.points, old_mesh.triangles, old_sel, new_mesh.points, new_mesh.triangles,
        new_sel, parallel,
    )  # fmt: skip
    return match, (o, n, a), (int(old_sel.size), int(new_sel.size)), int(pairs)


def dual_cell_overlap(old_mesh: TriangleMesh, new_mesh: TriangleMesh) -> sp.csr_matrix:
    """Areas of overlap of the dual cells of two meshes of the same nodes [m^2].

    Parameters
    ----------
    old_mesh, new_mesh : TriangleMesh
        Same number of nodes; each a valid triangulation (no two triangles overlap).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_nodes, n_nodes)
        ``W[a, b] = |C'_a cap C_b|``: row ``a`` a new cell, column ``b`` an old one. Row sums
        are the new nodal areas and column sums the old ones where the covered regions agree.
    """
    _check_meshes(old_mesh, new_mesh)
    match, (o, n_, a), _, _ = _clipped(old_mesh, new_mesh)
    same = match >= 0
    ident = old_mesh.triangles[same].ravel()
    rows = np.concatenate([ident, n_])
    cols = np.concatenate([ident, o])
    area = np.concatenate([np.repeat(old_mesh.triangle_areas[same] / 3.0, 3), a])
    n = old_mesh.n_nodes
    return sp.coo_matrix((area, (rows, cols)), shape=(n, n)).tocsr()


@dataclass(frozen=True)
class Transfer:
    """Result of `transfer_mass` (amounts in the units of the given mass).

    Attributes
    ----------
    mass : ndarray, shape (n_nodes,)
        Mass of each new cell (zero for nodes in no new triangle).
    to_prescribed, from_prescribed, removed : float
        As in `TransferReport`, in the units of ``mass``.
    changed_triangles, overlapping_pairs, uncovered_old_area, uncovered_new_area,
    nodes_left, nodes_joined
        As in `TransferReport`.
    covered_new_area : ndarray, shape (n_nodes,)
        Area of each new cell that old cells cover [m^2].
    prescribed_exchange : ndarray, shape (n_nodes,)
        ``to_prescribed - from_prescribed`` split by prescribed node: mass a node received
        from free cells as a prescribed node of the new mesh, less the mass its cell gave to
        free nodes as a prescribed node of the old mesh (sums to the difference to round-off).
    """

    mass: np.ndarray
    to_prescribed: float
    from_prescribed: float
    removed: float
    changed_triangles: tuple
    overlapping_pairs: int
    uncovered_old_area: float
    uncovered_new_area: float
    nodes_left: np.ndarray
    nodes_joined: np.ndarray
    covered_new_area: np.ndarray
    prescribed_exchange: np.ndarray

    def report(self, density, stored_before, stored_after, added=0.0) -> TransferReport:
        """The `TransferReport`, amounts times ``density`` (reference volume to [kg]).

        ``stored_before``, ``stored_after`` and ``added`` are given in [kg].
        """
        return TransferReport(
            stored_before=stored_before,
            stored_after=stored_after,
            to_prescribed=density * self.to_prescribed,
            from_prescribed=density * self.from_prescribed,
            removed=density * self.removed,
            added=added,
            changed_triangles=self.changed_triangles,
            overlapping_pairs=self.overlapping_pairs,
            uncovered_old_area=self.uncovered_old_area,
            uncovered_new_area=self.uncovered_new_area,
            nodes_left=self.nodes_left,
            nodes_joined=self.nodes_joined,
        )


def transfer_mass(
    old_mesh: TriangleMesh, new_mesh: TriangleMesh, mass, old_roles=None, new_roles=None
) -> Transfer:
    """Share the fluid mass of the old dual cells among the new ones (rules in the module doc).

    Parameters
    ----------
    old_mesh, new_mesh : TriangleMesh
        Two triangulations of the same nodes.
    mass : array_like, shape (n_nodes,)
        Mass of each old cell (any unit, e.g. reference volume of fluid [m^3]), >= 0, zero on
        nodes in no old triangle.
    old_roles, new_roles : array_like of int, shape (n_nodes,), optional
        Node roles (0 inactive, 1 free, 2 prescribed) for the books: mass moved from free to
        prescribed cells and back is summed in ``to_prescribed`` / ``from_prescribed``, and
        ``removed`` counts free mass only. Default: every node in its mesh is free.

    Returns
    -------
    Transfer
        ``sum(result.mass) + result.removed == sum(mass)`` to round-off.
    """
    _check_meshes(old_mesh, new_mesh)
    n = old_mesh.n_nodes
    m = np.asarray(mass, dtype=np.float64)
    old_in, new_in = old_mesh.node_in_mesh, new_mesh.node_in_mesh
    if m.shape != (n,) or not np.all(np.isfinite(m)) or np.any(m < 0) or np.any(m[~old_in] != 0):
        raise ValueError(
            f"mass must be finite, >= 0, shape ({n},) and zero on nodes in no old triangle"
        )
    old_roles = np.where(old_in, _FREE, 0) if old_roles is None else np.asarray(old_roles)
    new_roles = np.where(new_in, _FREE, 0) if new_roles is None else np.asarray(new_roles)
    old_roles = old_roles.astype(np.int64)
    new_roles = new_roles.astype(np.int64)
    match, (po, pn, pa), changed, pairs = _clipped(old_mesh, new_mesh)
    new_mass = np.zeros(n)
    covered = np.zeros(n)
    area_old = np.zeros(n)
    area_new = np.zeros(n)
    old_area = old_mesh.nodal_areas
    exchange = np.zeros(n)
    to_p, from_p = _overlap_kernels.accumulate(
        old_mesh.triangles, old_mesh.triangle_areas, match, po, pn, pa, m, old_area,
        old_roles, new_roles, new_mass, covered, area_old, area_new, exchange,
    )  # fmt: skip
    uncovered = np.where(old_in, m - covered, 0.0)
    # rule 2: a node still in the mesh keeps what no new cell covers
    stays = old_in & new_in
    new_mass[stays] += uncovered[stays]
    changed_role = stays & (old_roles != new_roles)
    became_prescribed = changed_role & (old_roles == _FREE) & (new_roles == _PRESCRIBED)
    became_free = changed_role & (old_roles == _PRESCRIBED) & (new_roles == _FREE)
    to_p += float(np.sum(uncovered[became_prescribed]))
    from_p += float(np.sum(uncovered[became_free]))
    exchange[became_prescribed] += uncovered[became_prescribed]
    exchange[became_free] -= uncovered[became_free]
    # rule 3: a node that left gives it to the new cells over its old cell, ...
    left = np.flatnonzero(old_in & ~new_in)
    removed = 0.0
    if left.size:
        gone = np.zeros(n, dtype=bool)
        gone[left] = True
        over = gone[po] & (covered[po] > 0)
        w = m[po[over]] * pa[over] / old_area[po[over]]
        src, dst = [po[over]], [pn[over]]
        amount = [uncovered[po[over]] * w / covered[po[over]]]
        # ... else to its old neighbours in the new mesh, by their new cell area, else removed
        for b in left[covered[left] <= 0]:  # detached nodes only: rare, a short loop
            nbrs = _old_neighbours(old_mesh, b)
            nbrs = nbrs[new_in[nbrs]]
            if nbrs.size == 0:
                removed += float(m[b]) if old_roles[b] == _FREE else 0.0
                continue
            src.append(np.full(nbrs.size, b))
            dst.append(nbrs)
            amount.append(m[b] * new_mesh.nodal_areas[nbrs] / new_mesh.nodal_areas[nbrs].sum())
        src, dst, amount = np.concatenate(src), np.concatenate(dst), np.concatenate(amount)
        np.add.at(new_mass, dst, amount)
        into = (old_roles[src] == _FREE) & (new_roles[dst] == _PRESCRIBED)
        outof = (old_roles[src] == _PRESCRIBED) & (new_roles[dst] == _FREE)
        to_p += float(np.sum(amount[into]))
        from_p += float(np.sum(amount[outof]))
        np.add.at(exchange, dst[into], amount[into])
        np.add.at(exchange, src[outof], -amount[outof])
    return Transfer(
        mass=new_mass,
        to_prescribed=float(to_p),
        from_prescribed=float(from_p),
        removed=removed,
        changed_triangles=changed,
        overlapping_pairs=pairs,
        uncovered_old_area=float(np.sum(np.maximum(old_area - area_old, 0.0))),
        uncovered_new_area=float(np.sum(np.maximum(new_mesh.nodal_areas - area_new, 0.0))),
        nodes_left=left.astype(np.int64),
        nodes_joined=np.flatnonzero(~old_in & new_in).astype(np.int64),
        covered_new_area=area_new,
        prescribed_exchange=exchange,
    )


def _old_neighbours(mesh: TriangleMesh, b: int) -> np.ndarray:
    """Nodes sharing a triangle with ``b`` in ``mesh``."""
    tris = mesh.node_triangle_indices[
        mesh.node_triangle_indptr[b] : mesh.node_triangle_indptr[b + 1]
    ]
    nodes = np.unique(mesh.triangles[tris].ravel())
    return nodes[nodes != b]
