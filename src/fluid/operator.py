"""The nodal flow operator (docs/design.md, fluid): side conductances, application, matrix.

Per triangle the pressure gradient comes from Gauss' theorem with side-midpoint values
(`triangle_gradients`); for a counter-clockwise triangle with outward side vectors ``N_k``
(normal times length of the side opposite vertex ``k``) the hat-function gradients are
``grad phi_k = -N_k / (2 A)``. The flow of side ``ab`` (opposite vertex ``c``) inside the
triangle is ``w_c K_ab (p_a - p_b)`` from ``a`` to ``b``, with the geometric weight
``w_c = -A grad phi_a . grad phi_b = -(N_a . N_b) / (4 A) = cot(angle at c) / 2``: the Darcy
flow ``-K_ab grad p`` through the part of the side's perpendicular bisector inside the
triangle. Summed over a node's triangles this is the net OUTflow ``Q_a``; with ``K`` constant
in each triangle ``Q = K_P1 p``, the P1 finite-element stiffness (the seed's rule, eqs. 20-23,
gives the same nodal sums, with the sign of the inflow). With permeability per side the side
form stays symmetric and conservative (the seed's half-per-node rule would not: see
docs/fluid.md). A side opposite an obtuse angle has a negative weight; in that triangle it
uses the smallest mobility of the triangle's three sides, which keeps each triangle's
contribution (and so the operator) positive semi-definite for any side mobilities and leaves
it unchanged when the mobility is constant in the triangle. On a Delaunay mesh the two weights
of an interior side sum to ``(cot alpha + cot beta) / 2 >= 0``; only sides next to an obtuse
angle (mostly on the boundary) can carry a negative conductance.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from particle_lattice.geometry import mesh as geometry_mesh
from particle_lattice.geometry.mesh import TriangleMesh

from . import _kernels

__all__ = ["FlowOperator", "flow_operator", "stiffness_weights", "triangle_gradients"]


def stiffness_weights(mesh: TriangleMesh) -> np.ndarray:
    """Geometric weight of each triangle side, ``w_tk = -(N_a . N_b) / (4 A_t)`` [-].

    ``k`` is the local side (opposite vertex ``k``, joining vertices ``a = (k+1) % 3`` and
    ``b = (k+2) % 3``); ``N_a``, ``N_b`` are the outward normal-times-length vectors of the
    sides opposite ``a`` and ``b``. Equals ``cot(angle at vertex k) / 2``.

    Returns
    -------
    ndarray, shape (n_triangles, 3)
    """
    out = np.empty((mesh.n_triangles, 3))
    _kernels.stiffness_weights(mesh.points, mesh.triangles, mesh.triangle_areas, out)
    return out


def triangle_gradients(mesh: TriangleMesh, pressure) -> np.ndarray:
    """Pressure gradient per triangle, Gauss' theorem with side-midpoint values [Pa/m].

    Parameters
    ----------
    pressure : array_like, shape (n_nodes,)
        Nodal pressure [Pa].

    Returns
    -------
    ndarray, shape (n_triangles, 2)
        Exact for a linear field; the Darcy velocity of the triangle is ``-K grad p``.
    """
    p = _as_nodal(mesh, pressure, "pressure")
    out = np.empty((mesh.n_triangles, 2))
    with _kernels.serial_below(mesh.n_nodes):
        _kernels.triangle_gradients(mesh.points, mesh.triangles, p, out)
    return out


@dataclass(frozen=True)
class FlowOperator:
    """Side conductances of a mesh and the node-to-neighbour CSR that applies them.

    Build with `flow_operator`. A new permeability is a new operator (`with_mobility`).

    Attributes
    ----------
    mesh : TriangleMesh
    thickness : float
        Out-of-plane thickness ``t`` [m].
    mobility : ndarray, shape (n_triangles, 3)
        Mobility ``K = k / mu`` [m^2/(Pa s)] of local side ``k`` of each triangle, as given.
    side_conductance : ndarray, shape (n_sides,)
        ``C_s = t sum_T w_Tk K_Tk`` over the (one or two) triangles of side ``s`` [m^3/(Pa s)];
        the flow from ``sides[s, 0]`` to ``sides[s, 1]`` is ``C_s (p_i - p_j)``.
    indptr : ndarray, shape (n_nodes + 1,), int64
        CSR pointer: entries of node ``a`` are ``indptr[a]:indptr[a + 1]``.
    neighbours : ndarray, shape (2 n_sides,), int64
        Neighbour node of each entry, ascending within a node.
    entry_sides : ndarray, shape (2 n_sides,), int64
        Side of each entry.
    conductance : ndarray, shape (2 n_sides,)
        ``side_conductance[entry_sides]`` [m^3/(Pa s)].
    """

    mesh: TriangleMesh
    thickness: float
    mobility: np.ndarray
    side_conductance: np.ndarray
    indptr: np.ndarray
    neighbours: np.ndarray
    entry_sides: np.ndarray
    conductance: np.ndarray

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return self.mesh.n_nodes

    @functools.cached_property
    def liquid_row_sums(self) -> np.ndarray:
        """``sum_b 2 |C_ab|`` of every node [m^3/(Pa s)]: the liquid's explicit limit rows."""
        out = np.empty(self.n_nodes)
        _kernels.liquid_row_sums(self.indptr, self.conductance, out)
        return out

    @functools.cached_property
    def conducts(self) -> bool:
        """Whether any side has a nonzero conductance (else nothing can flow)."""
        return bool(np.any(self.conductance))

    @property
    def triangle_mobility(self) -> np.ndarray:
        """Mobility each local side uses [m^2/(Pa s)], (n_triangles, 3).

        ``mobility``, except that a side opposite an obtuse angle takes its triangle's smallest.
        """
        obtuse = stiffness_weights(self.mesh) < 0
        return np.where(obtuse, self.mobility.min(axis=1)[:, None], self.mobility)

    def outflow(self, pressure, out: np.ndarray | None = None) -> np.ndarray:
        """Net volumetric outflow ``Q = K p`` of every node [m^3/s] (positive: fluid leaves).

        Parameters
        ----------
        pressure : array_like, shape (n_nodes,)
            Nodal pressure [Pa].
        out : ndarray, shape (n_nodes,), optional
            Output buffer.
        """
        p = _as_nodal(self.mesh, pressure, "pressure")
        if out is None:
            out = np.empty(self.n_nodes)
        with _kernels.serial_below(self.n_nodes):
            _kernels.outflow_linear(self.indptr, self.neighbours, self.conductance, p, out)
        return out

    def side_flows(self, pressure) -> np.ndarray:
        """Flow along each side from ``sides[s, 0]`` to ``sides[s, 1]`` [m^3/s]."""
        p = _as_nodal(self.mesh, pressure, "pressure")
        out = np.empty(self.mesh.n_sides)
        with _kernels.serial_below(self.n_nodes):
            _kernels.side_flows(self.mesh.sides, self.side_conductance, p, out)
        return out

    def matrix(self) -> sp.csr_matrix:
        """The operator as a symmetric sparse matrix ``K`` [m^3/(Pa s)], ``Q = K p``.

        ``K_ab = -C_ab`` off the diagonal, ``K_aa = sum_b C_ab``; constants are in its null space.
        """
        n = self.n_nodes
        rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(self.indptr))
        off = sp.csr_matrix((-self.conductance, self.neighbours, self.indptr), shape=(n, n))
        diag = np.bincount(rows, weights=self.conductance, minlength=n)
        return (off + sp.diags(diag, format="csr")).tocsr()

    def with_mobility(self, side_mobility=None, triangle_mobility=None) -> FlowOperator:
        """The same mesh and thickness with a new mobility (see `flow_operator`)."""
        return flow_operator(self.mesh, side_mobility, triangle_mobility, self.thickness)


def flow_operator(
    mesh: TriangleMesh,
    side_mobility=None,
    triangle_mobility=None,
    thickness: float = 1.0,
) -> FlowOperator:
    """Build the flow operator of ``mesh`` with a mobility ``K = k / mu`` [m^2/(Pa s)].

    Give exactly one of ``side_mobility`` and ``triangle_mobility``.

    Parameters
    ----------
    mesh : TriangleMesh
    side_mobility : float or array_like, shape (n_sides,)
        Mobility of each side (both of its triangles use it), >= 0.
    triangle_mobility : array_like, shape (n_triangles,) or (n_triangles, 3)
        Mobility constant per triangle, or per local side of each triangle, >= 0.
    thickness : float
        Out-of-plane thickness ``t`` [m], > 0.
    """
    if (side_mobility is None) == (triangle_mobility is None):
        raise ValueError("give exactly one of side_mobility and triangle_mobility")
    if not (np.isfinite(thickness) and thickness > 0):
        raise ValueError(f"thickness must be a finite number > 0 [m], got {thickness!r}")
    nt, ns = mesh.n_triangles, mesh.n_sides
    if side_mobility is not None:
        k_side = np.asarray(side_mobility, dtype=np.float64)
        if k_side.ndim == 0:
            k_side = np.full(ns, float(k_side))
        if k_side.shape != (ns,):
            raise ValueError(
                f"side_mobility must be a scalar or have shape ({ns},), got {k_side.shape}"
            )
        _check_mobility("side_mobility", k_side)
        k_tri = k_side[mesh.triangle_sides]
    else:
        k_tri = np.asarray(triangle_mobility, dtype=np.float64)
        if k_tri.shape == (nt,):
            k_tri = np.repeat(k_tri[:, None], 3, axis=1)
        if k_tri.shape != (nt, 3):
            raise ValueError(
                f"triangle_mobility must have shape ({nt},) or ({nt}, 3), got {k_tri.shape}"
            )
        _check_mobility("triangle_mobility", k_tri)
    return _operator_from(mesh, k_tri, float(thickness), _neighbour_csr(mesh))


def _operator_from(mesh, mobility, thickness, csr) -> FlowOperator:
    """`FlowOperator` from a validated mobility per triangle side and the mesh's CSR.

    One pass over the triangles (`fluid._kernels.conductances_serial`, or a gather per side on
    several threads from `PARALLEL_MIN_NODES` nodes); ``csr`` is the mesh's `_neighbour_csr`
    (kept while the topology is unchanged).
    """
    # A side opposite an obtuse angle has a negative weight; in that triangle it uses the
    # smallest mobility of the triangle's sides, so every triangle's contribution stays
    # positive semi-definite (exactly P1 when the mobility is constant in the triangle).
    indptr, nbr, entry_sides = csr
    mobility = np.ascontiguousarray(mobility, dtype=np.float64)
    side_cond = np.empty(mesh.n_sides)
    cond = np.empty(entry_sides.shape[0])
    if mesh.n_nodes >= _kernels.PARALLEL_MIN_NODES and (
        numba.get_num_threads() >= geometry_mesh.PARALLEL_MIN_THREADS
    ):
        _kernels.conductances_parallel(
            mesh.points, mesh.triangles, mesh.triangle_areas, mobility, mesh.side_triangles,
            mesh.triangle_sides, entry_sides, float(thickness), side_cond, cond,
        )  # fmt: skip
    else:
        _kernels.conductances_serial(
            mesh.points, mesh.triangles, mesh.triangle_areas, mobility, mesh.triangle_sides,
            entry_sides, float(thickness), side_cond, cond,
        )  # fmt: skip
    return FlowOperator(
        mesh=mesh,
        thickness=float(thickness),
        mobility=mobility,
        side_conductance=side_cond,
        indptr=indptr,
        neighbours=nbr,
        entry_sides=entry_sides,
        conductance=cond,
    )


def _neighbour_csr(mesh: TriangleMesh):
    """Node-to-neighbour CSR of the sides: ``(indptr, neighbours, entry_sides)``."""
    n, ns = mesh.n_nodes, mesh.n_sides
    indptr = np.empty(n + 1, dtype=np.int64)
    nbr = np.empty(2 * ns, dtype=np.int64)
    entry_sides = np.empty(2 * ns, dtype=np.int64)
    _kernels.neighbour_csr(n, mesh.sides, indptr, nbr, entry_sides)
    return indptr, nbr, entry_sides


def _check_mobility(name, k):
    if not np.all(np.isfinite(k)) or np.any(k < 0):
        bad = k[~(np.isfinite(k) & (k >= 0))].ravel()[0]
        raise ValueError(f"{name} must be finite and >= 0 [m^2/(Pa s)], got {bad!r}")


def _as_nodal(mesh: TriangleMesh, values, name: str) -> np.ndarray:
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.shape != (mesh.n_nodes,):
        raise ValueError(f"{name} must have shape ({mesh.n_nodes},), got {v.shape}")
    return v
