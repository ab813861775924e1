"""scikit-fem reference: P1 (and mixed RT0-P0) Darcy on the same triangulation.

Independent of the vertex-centred kernels: matrices are assembled by scikit-fem from the weak
form ``int K grad p . grad v``, with the mobility constant per triangle, and the linear
systems are solved by scikit-fem's ``condense``/``solve``. Used by the verification suite to
check `fluid.flow_operator` (which must equal the P1 stiffness) and the schemes. Node numbering
is that of the `TriangleMesh`; nodes in no triangle get zero rows (steady: ``nan``).

Signs and units as in `fluid`: ``K p`` is the net outflow [m^3/s]; mobility [m^2/(Pa s)];
storage coefficient ``phi t / B`` [m/Pa]; thickness ``t`` [m].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP0,
    ElementTriP1,
    ElementTriRT0,
    LinearForm,
    MeshTri,
    asm,
    condense,
    solve,
)
from skfem.helpers import dot, grad

from particle_lattice.geometry.mesh import TriangleMesh

__all__ = [
    "p1_mass",
    "p1_stiffness",
    "p1_steady",
    "p1_transient_backward_euler",
    "rt0_steady",
]


@BilinearForm
def _weighted_laplace(u, v, w):
    return w["k"] * dot(grad(u), grad(v))


@BilinearForm
def _weighted_mass(u, v, w):
    return w["c"] * u * v


def _skfem_mesh(mesh: TriangleMesh):
    """scikit-fem mesh of the nodes in some triangle, and their indices in ``mesh``."""
    used = np.flatnonzero(mesh.node_in_mesh)
    local = np.full(mesh.n_nodes, -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    return MeshTri(mesh.points[used].T.copy(), local[mesh.triangles].T.copy()), used


def _per_triangle(mesh, values, name):
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(mesh.n_triangles, float(v))
    if v.shape != (mesh.n_triangles,):
        raise ValueError(
            f"{name} must be a scalar or have shape ({mesh.n_triangles},), got {v.shape}"
        )
    return v


def _expand(mat, used, n):
    """Embed a matrix on the used nodes into the full node numbering."""
    coo = mat.tocoo()
    return sp.csr_matrix((coo.data, (used[coo.row], used[coo.col])), shape=(n, n))


def p1_stiffness(mesh: TriangleMesh, triangle_mobility, thickness: float = 1.0) -> sp.csr_matrix:
    """P1 stiffness ``t int K grad phi_a . grad phi_b`` [m^3/(Pa s)], K constant per triangle.

    Parameters
    ----------
    triangle_mobility : float or array_like, shape (n_triangles,)
        ``k / mu`` [m^2/(Pa s)].
    thickness : float
        [m].
    """
    k = _per_triangle(mesh, triangle_mobility, "triangle_mobility")
    skm, used = _skfem_mesh(mesh)
    basis = Basis(skm, ElementTriP1())
    kk = basis.with_element(ElementTriP0()).interpolate(k)
    return _expand(thickness * asm(_weighted_laplace, basis, k=kk), used, mesh.n_nodes)


def p1_mass(
    mesh: TriangleMesh, storage, thickness: float = 1.0, lumped: bool = False
) -> sp.csr_matrix:
    """P1 mass ``t int c phi_a phi_b`` [m^3/Pa]; ``c = phi / B`` per triangle [1/Pa].

    ``lumped=True`` returns the row-sum diagonal, which is the one-third nodal volume over
    ``B`` that the vertex-centred schemes use.
    """
    c = _per_triangle(mesh, storage, "storage")
    skm, used = _skfem_mesh(mesh)
    basis = Basis(skm, ElementTriP1())
    cc = basis.with_element(ElementTriP0()).interpolate(c)
    m = thickness * asm(_weighted_mass, basis, c=cc)
    if lumped:
        m = sp.diags(np.asarray(m.sum(axis=1)).ravel(), format="csr")
    return _expand(m, used, mesh.n_nodes)


def _bc_arrays(mesh, pressure_nodes, pressure_values, inflow):
    n = mesh.n_nodes
    d = np.unique(np.asarray(pressure_nodes, dtype=np.int64))
    if d.size == 0:
        raise ValueError("pressure_nodes must name at least one node")
    vals = np.broadcast_to(np.asarray(pressure_values, dtype=np.float64), (d.size,))
    q = np.zeros(n) if inflow is None else np.asarray(inflow, dtype=np.float64)
    if q.shape != (n,):
        raise ValueError(f"inflow must have shape ({n},), got {q.shape}")
    return d, vals, q


def p1_steady(
    mesh: TriangleMesh,
    triangle_mobility,
    pressure_nodes,
    pressure_values,
    inflow=None,
    thickness: float = 1.0,
) -> np.ndarray:
    """Steady P1 pressure with prescribed nodal pressures and nodal inflows.

    Parameters
    ----------
    pressure_nodes : array_like of int
        Prescribed nodes; ``pressure_values`` [Pa] (scalar or one per node, in ascending
        node order after de-duplication).
    inflow : array_like, shape (n_nodes,), optional
        Nodal inflow [m^3/s] (point sources at the free nodes).

    Returns
    -------
    ndarray, shape (n_nodes,)
        Pressure [Pa]; ``nan`` on nodes in no triangle.
    """
    d, vals, q = _bc_arrays(mesh, pressure_nodes, pressure_values, inflow)
    skm, used = _skfem_mesh(mesh)
    local = np.full(mesh.n_nodes, -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    k = _per_triangle(mesh, triangle_mobility, "triangle_mobility")
    basis = Basis(skm, ElementTriP1())
    kk = basis.with_element(ElementTriP0()).interpolate(k)
    a = thickness * asm(_weighted_laplace, basis, k=kk)
    x = np.zeros(used.size)
    dl = local[d]
    if np.any(dl < 0):
        raise ValueError("pressure_nodes must be nodes of some triangle")
    x[dl] = vals
    p_local = solve(*condense(a, q[used], x=x, D=dl))
    p = np.full(mesh.n_nodes, np.nan)
    p[used] = p_local
    return p


def p1_transient_backward_euler(
    mesh: TriangleMesh,
    triangle_mobility,
    storage,
    pressure0,
    pressure_nodes,
    pressure_values,
    dt: float,
    n_steps: int,
    thickness: float = 1.0,
    lumped: bool = False,
) -> np.ndarray:
    """Backward-Euler P1 transient ``M dp/dt + K p = 0`` with constant prescribed pressures.

    Parameters
    ----------
    storage : float or array_like, shape (n_triangles,)
        ``phi / B`` [1/Pa] per triangle.
    pressure0 : array_like, shape (n_nodes,)
        Initial pressure [Pa].
    dt : float
        Step [s]; ``n_steps`` steps are taken.
    lumped : bool
        Lumped (row-sum) mass instead of the consistent mass.

    Returns
    -------
    ndarray, shape (n_nodes,)
        Pressure after ``n_steps`` steps [Pa] (nodes in no triangle keep ``pressure0``).
    """
    d, vals, _ = _bc_arrays(mesh, pressure_nodes, pressure_values, None)
    skm, used = _skfem_mesh(mesh)
    local = np.full(mesh.n_nodes, -1, dtype=np.int64)
    local[used] = np.arange(used.size)
    basis = Basis(skm, ElementTriP1())
    p0_basis = basis.with_element(ElementTriP0())
    kk = p0_basis.interpolate(_per_triangle(mesh, triangle_mobility, "triangle_mobility"))
    cc = p0_basis.interpolate(_per_triangle(mesh, storage, "storage"))
    a = thickness * asm(_weighted_laplace, basis, k=kk)
    m = thickness * asm(_weighted_mass, basis, c=cc)
    if lumped:
        m = sp.diags(np.asarray(m.sum(axis=1)).ravel(), format="csr")
    lhs = (m / dt + a).tocsr()
    p = np.asarray(pressure0, dtype=np.float64).copy()
    x = p[used].copy()
    dl = local[d]
    x[dl] = vals
    for _ in range(int(n_steps)):
        rhs = m @ x / dt
        x = solve(*condense(lhs, rhs, x=x, D=dl))
    p[used] = x
    return p


@LinearForm
def _zero_source(v, w):
    return 0.0 * v


def rt0_steady(
    mesh: TriangleMesh,
    triangle_mobility,
    boundary_pressure,
) -> tuple[np.ndarray, np.ndarray]:
    """Mixed RT0-P0 steady Darcy with a pressure prescribed on the whole boundary (weakly).

    Solves ``K^-1 u + grad p = 0``, ``div u = 0`` with ``p = g`` on the boundary, ``g`` given
    as a function of position. Returns the triangle pressure [Pa] and the triangle-mean Darcy
    flux [m/s] (per unit thickness).

    Parameters
    ----------
    boundary_pressure : callable
        ``g(x, y) -> p`` [Pa], vectorised over arrays.
    """
    from skfem import BoundaryFacetBasis

    k = _per_triangle(mesh, triangle_mobility, "triangle_mobility")
    skm, _ = _skfem_mesh(mesh)
    rt = Basis(skm, ElementTriRT0())
    p0 = rt.with_element(ElementTriP0())
    kinv = p0.interpolate(1.0 / k)

    @BilinearForm
    def flux_mass(u, v, w):
        return w["kinv"] * dot(u, v)

    @BilinearForm
    def divergence(u, q, w):
        from skfem.helpers import div

        return div(u) * q

    a = asm(flux_mass, rt, kinv=kinv)
    b = asm(divergence, rt, p0)
    fb = BoundaryFacetBasis(skm, ElementTriRT0())

    @LinearForm
    def boundary_term(v, w):
        x, y = w.x
        return -boundary_pressure(x, y) * dot(v, w.n)

    f = asm(boundary_term, fb)
    n_u = rt.N
    system = sp.bmat([[a, -b.T], [-b, None]], format="csr")
    rhs = np.concatenate([f, np.zeros(p0.N)])
    sol = solve(system, rhs)
    u, p = sol[:n_u], sol[n_u:]
    flux = np.asarray(rt.interpolate(u)).mean(axis=-1).T  # (n_triangles, 2)
    return p, flux
