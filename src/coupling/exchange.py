"""Exchanges between the solid and the fluid: pore volume, permeability, pressure forces.

Functions on arrays, with no hidden state (docs/coupling.md). The fluid lives on a
`geometry.TriangleMesh` whose nodes are the particle centres (node ``a`` is particle ``a``);
the solid hands over positions, radii and bond states, the fluid hands back nodal pressures.

Laws (docs/coupling.md, docs/design.md, coupling):

- **Solid volume of a dual cell**: the solid of a triangle is the three disk sectors inside it,
  ``S_T = t sum_{v in T} theta_v,T r_v^2 / 2`` (``theta_v,T`` its interior angle at ``v``), and
  each of its three nodes takes a third, as it takes a third of the area:
  ``V_s,a = sum_{T ni a} S_T / 3``. A cell's porosity is then the area-weighted mean of its
  triangles' (each in (0, 1) for touching disks), whatever the shape of the triangles.
  Grains are incompressible (Biot alpha = 1): ``V_s`` is fixed while the mesh keeps its
  topology, so ``dV_p = dV_cell``.
- **Pore volume and porosity**: ``V_p = V_cell - V_s`` with ``V_cell = t A_a`` (the barycentric
  dual-cell area), ``phi = 1 - V_s / V_cell``; a cell whose porosity leaves (0, 1) is an error
  naming the node.
- **Permeability per side**: intact sides keep the matrix permeability (optionally
  Kozeny-Carman in the current porosity); the side of a separated bond takes the cubic law
  ``k = w^2 / 12`` with the opening ``w = d - r_i - r_j`` floored at a residual aperture, capped
  at a maximum permeability.
- **Pressure forces**: ``F_i = -t sum_faces P_f L_f n_f`` over the faces of the dual cell of
  ``i`` (``n_f`` pointing out of the cell), with an interior face at the mean pressure of the
  triangle it lies in and a boundary face at its boundary pressure. This is the virtual work of
  the nodal pressures on the volume change, ``F . dx = sum_a p_a dV_a`` exactly (to first order
  in ``dx``), so the fluid gives the solid exactly the work its storage equation sees. A uniform
  pressure equal to the boundary pressure gives no force on any particle. The seed's
  ``(1 - phi)`` form (buoyancy only) is ``form="seed"``.

Signs: pressure [Pa] positive in compression of the fluid; forces [N] in the global frame;
volumes [m^3] (``dV > 0`` in extension). Units SI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from particle_lattice.geometry import TriangleMesh
from particle_lattice.geometry import mesh as geometry_mesh

from . import _kernels

__all__ = [
    "PermeabilityLaw",
    "area_gradients",
    "boundary_face_pressure",
    "pore_volume",
    "porosity",
    "pressure_forces",
    "side_apertures",
    "side_permeability",
    "solid_volume",
    "undrained_eigenpair",
    "undrained_eigenvalue",
    "undrained_stiffness",
    "volume_gradient_matrix",
]


def solid_volume(mesh: TriangleMesh, radius, thickness: float) -> np.ndarray:
    """Solid volume of each dual cell [m^3], shape (n_nodes,): a third of each triangle's solid.

    ``V_s,a = sum_{T ni a} S_T / 3`` with ``S_T = t sum_{v in T} theta_v,T r_v^2 / 2`` the disk
    sectors inside triangle ``T`` (module docstring); zero for a node in no triangle.

    Parameters
    ----------
    mesh : TriangleMesh
    radius : array_like, shape (n_nodes,)
        Disk radii [m] (> 0), node ``a`` being particle ``a``.
    thickness : float
        Out-of-plane thickness ``t`` [m] (> 0).
    """
    r = _nodal(mesh, radius, "radius")
    if np.any(r <= 0):
        raise ValueError(f"radius must be > 0 [m], got min {r.min()!r}")
    _check_positive("thickness", thickness, "[m]")
    out = np.zeros(mesh.n_nodes)
    _kernels.triangle_solid_thirds(mesh.points, mesh.triangles, r, out)  # per unit thickness
    out *= float(thickness)
    return out


def pore_volume(
    mesh: TriangleMesh, solid_volume, thickness: float, min_porosity: float = 0.0
) -> np.ndarray:
    """Nodal pore volume ``V_cell - V_s`` [m^3], checked to lie in (0, V_cell) on mesh nodes.

    With ``min_porosity > 0`` a cell compressed below the pore volume ``min_porosity V_s``
    (crushed rock at a blasthole wall, whose dual cell collapses onto its grain) keeps that
    pore volume instead of being refused: its fluid no longer sees the cell's volume change
    there (docs/blasting.md). The floor is a fraction of the grain's volume, which does not
    change, so a crushed cell cannot compress its fluid without bound.

    Parameters
    ----------
    mesh : TriangleMesh
        The current (moved) mesh.
    solid_volume : array_like, shape (n_nodes,)
        Solid volume of each cell [m^3] (`solid_volume`, kept while the topology is kept).
    thickness : float
        [m] (> 0).
    min_porosity : float
        Floor of the pore volume as a fraction of the grain volume [-], in [0, 0.5); 0: no
        floor, a collapsed cell is refused.

    Raises
    ------
    ValueError
        Naming the first node whose porosity is not in (0, 1), with its value: the cell has
        collapsed onto its grain (or the grain volume is inconsistent with the mesh).
    """
    _check_positive("thickness", thickness, "[m]")
    if not (np.isfinite(min_porosity) and 0.0 <= min_porosity < 0.5):
        raise ValueError(f"min_porosity must be in [0, 0.5), got {min_porosity!r}")
    vs = np.asarray(solid_volume, dtype=np.float64)
    if vs.shape != (mesh.n_nodes,):
        raise ValueError(f"solid_volume must have shape ({mesh.n_nodes},), got {vs.shape}")
    vp = np.empty(mesh.n_nodes)
    a = _kernels.pore_volume_rows(
        mesh.nodal_areas, vs, float(thickness), mesh.node_in_mesh, float(min_porosity), vp
    )
    if a >= 0:
        vcell = float(thickness) * mesh.nodal_areas[a]
        raise ValueError(
            f"porosity of node {a} is {1 - vs[a] / vcell:.6g}, outside (0, 1): its dual cell "
            f"({vcell:.6g} m^3) no longer holds its grain ({vs[a]:.6g} m^3); the mesh has "
            "collapsed there (remesh, or a smaller step)"
        )
    return vp


def porosity(
    mesh: TriangleMesh, solid_volume, thickness: float, min_porosity: float = 0.0
) -> np.ndarray:
    """Nodal porosity ``1 - V_s / V_cell`` [-] (NaN for nodes in no triangle).

    The pore volume is floored as in `pore_volume` (``min_porosity``).
    """
    vp = pore_volume(mesh, solid_volume, thickness, min_porosity)
    vcell = float(thickness) * mesh.nodal_areas
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = np.where(mesh.node_in_mesh, vp / vcell, np.nan)
    return phi


def side_apertures(mesh: TriangleMesh, radius) -> np.ndarray:
    """Opening of every side, centre distance minus ``r_i + r_j`` [m] (< 0 where disks overlap)."""
    r = _nodal(mesh, radius, "radius")
    return mesh.side_lengths - r[mesh.sides[:, 0]] - r[mesh.sides[:, 1]]


@dataclass(frozen=True)
class PermeabilityLaw:
    """Permeability of the mesh sides: matrix, cracks (cubic law) and joints.

    Parameters
    ----------
    matrix_permeability : float
        Intrinsic permeability of intact rock ``k_m`` [m^2] (>= 0).
    residual_aperture : float
        Smallest hydraulic aperture of an open crack [m] (> 0): a separated bond whose disks
        touch or overlap still conducts as a crack of this aperture.
    max_permeability : float or None
        Cap on any side's permeability [m^2] (> 0); ``None`` caps at the cubic law of an
        aperture of one mean disk radius (beyond that the pair is an open void, not a crack).
    kozeny_carman : bool
        Scale the matrix permeability by the Kozeny-Carman factor
        ``[phi^3 / (1 - phi)^2] / [phi0^3 / (1 - phi0)^2]`` of the side's porosity (the mean of
        its two nodes) against the reference porosity ``phi0``.
    reference_porosity : float or None
        ``phi0`` in (0, 1) for Kozeny-Carman (required when ``kozeny_carman``).
    crack_flow : bool
        Separated bonds conduct by the cubic law (default); False keeps the matrix
        permeability on them (a dry rock whose cracks take no fluid: a blast with the gas
        on the hole wall only, docs/blasting.md).
    """

    matrix_permeability: float
    residual_aperture: float = 1e-6
    max_permeability: float | None = None
    kozeny_carman: bool = False
    reference_porosity: float | None = None
    crack_flow: bool = True

    def __post_init__(self):
        if not (np.isfinite(self.matrix_permeability) and self.matrix_permeability >= 0):
            raise ValueError(
                f"matrix_permeability must be a finite number >= 0 [m^2], "
                f"got {self.matrix_permeability!r}"
            )
        _check_positive("residual_aperture", self.residual_aperture, "[m]")
        if self.max_permeability is not None:
            _check_positive("max_permeability", self.max_permeability, "[m^2]")
        if self.kozeny_carman:
            phi0 = self.reference_porosity
            if phi0 is None or not (0.0 < phi0 < 1.0):
                raise ValueError(
                    f"reference_porosity must be in (0, 1) with kozeny_carman, got {phi0!r}"
                )

    def cap(self, mean_radius: float) -> float:
        """The permeability cap [m^2] for disks of mean radius ``mean_radius`` [m]."""
        if self.max_permeability is not None:
            return float(self.max_permeability)
        return float(mean_radius) ** 2 / 12.0


def side_permeability(
    law: PermeabilityLaw,
    mesh: TriangleMesh,
    radius,
    open_sides=None,
    porosity_nodes=None,
    joint_aperture=None,
) -> np.ndarray:
    """Permeability of every side [m^2], shape (n_sides,).

    Parameters
    ----------
    law : PermeabilityLaw
    mesh : TriangleMesh
        Current (moved) mesh.
    radius : array_like, shape (n_nodes,)
        Disk radii [m].
    open_sides : array_like of bool, shape (n_sides,), optional
        Sides whose bond has separated (cracks) or that lie on an open joint.
    porosity_nodes : array_like, shape (n_nodes,), optional
        Nodal porosity (needed with Kozeny-Carman).
    joint_aperture : array_like, shape (n_sides,), optional
        Initial aperture of joint sides [m] (NaN or 0 elsewhere): a joint side conducts at
        least as a crack of this aperture (plus its current opening beyond contact).

    Returns
    -------
    ndarray, shape (n_sides,)
        ``k_m`` (or Kozeny-Carman) on intact sides; ``min(max(w, w_res)^2 / 12, k_max)`` on
        open sides, ``w`` the current opening (centre distance minus the radii).
    """
    r = _nodal(mesh, radius, "radius")
    ns = mesh.n_sides
    k = np.full(ns, float(law.matrix_permeability))
    if law.kozeny_carman:
        if porosity_nodes is None:
            raise ValueError("porosity_nodes is required with kozeny_carman")
        phi = _nodal(mesh, porosity_nodes, "porosity_nodes")
        ps = 0.5 * (phi[mesh.sides[:, 0]] + phi[mesh.sides[:, 1]])
        phi0 = law.reference_porosity
        k *= (ps**3 / (1.0 - ps) ** 2) / (phi0**3 / (1.0 - phi0) ** 2)
    cap = law.cap(float(np.mean(r)) if r.size else 0.0)
    if open_sides is None:
        open_sides = np.zeros(ns, dtype=bool)
    open_sides = np.asarray(open_sides, dtype=bool)
    if open_sides.shape != (ns,):
        raise ValueError(f"open_sides must have shape ({ns},), got {open_sides.shape}")
    if joint_aperture is None:
        ja = np.zeros(ns)
    else:
        ja = np.asarray(joint_aperture, dtype=np.float64)
        if ja.shape != (ns,):
            raise ValueError(f"joint_aperture must have shape ({ns},), got {ja.shape}")
        ja = np.where(np.isfinite(ja), ja, 0.0)
    out = np.empty(ns)
    _kernels.side_permeability(
        mesh.points, mesh.sides, r, k, open_sides, ja, float(law.residual_aperture), cap, out
    )
    return out


def boundary_face_pressure(
    mesh: TriangleMesh, pressure, prescribed=None, ambient: float = 0.0, faces=()
) -> np.ndarray:
    """Pressure on every boundary face [Pa], shape (n_boundary_faces,).

    In order of precedence, a boundary face (half a boundary side, owned by one node) is at

    1. the pressure of a ``faces`` entry naming its node: ``(nodes, value)`` pairs with
       ``nodes`` an index array and ``value`` [Pa] (a borehole or a fluid-filled crack outside
       the mesh, whose pressure acts on the wall and need not enter the rock);
    2. its node's pressure where the node has a prescribed pressure (``prescribed``: a drained
       surface, or a borehole whose fluid enters the rock);
    3. the ``ambient`` pressure otherwise (a free surface, or the skin of an undrained
       boundary against which the fluid pushes).

    Parameters
    ----------
    pressure : array_like, shape (n_nodes,)
        Nodal pressure [Pa].
    prescribed : array_like of bool, shape (n_nodes,), optional
        Nodes with a prescribed pressure.
    ambient : float
        [Pa], finite.
    faces : sequence of (array_like of int, float)
        Face pressures by owner node (later entries win).
    """
    p = _nodal(mesh, pressure, "pressure")
    if not np.isfinite(ambient):
        raise ValueError(f"ambient must be finite [Pa], got {ambient!r}")
    nodes = mesh.boundary_face_nodes
    out = np.full(nodes.shape[0], float(ambient))
    if prescribed is not None:
        pres = np.asarray(prescribed, dtype=bool)
        if pres.shape != (mesh.n_nodes,):
            raise ValueError(f"prescribed must have shape ({mesh.n_nodes},), got {pres.shape}")
        sel = pres[nodes]
        out[sel] = p[nodes[sel]]
    for owner, value in faces:
        if not np.isfinite(value):
            raise ValueError(f"face pressure must be finite [Pa], got {value!r}")
        mask = np.zeros(mesh.n_nodes, dtype=bool)
        mask[np.asarray(owner, dtype=np.int64)] = True
        out[mask[nodes]] = float(value)
    return out


def area_gradients(mesh: TriangleMesh) -> np.ndarray:
    """``dA_T / dx_v`` of every triangle at each vertex [m], shape (n_triangles, 3, 2).

    For a counter-clockwise triangle ``(i, j, k)``: ``dA/dx_i = ((y_j - y_k), (x_k - x_j)) / 2``,
    half the inward normal times the length of the opposite side.
    """
    g = np.empty((mesh.n_triangles, 3, 2))
    _kernels.scaled_area_gradients(mesh.points, mesh.triangles, np.ones(mesh.n_nodes), g)
    return g


def pressure_forces(
    mesh: TriangleMesh,
    pressure,
    boundary_pressure,
    thickness: float,
    form: str = "full",
    porosity_nodes=None,
) -> np.ndarray:
    """Pore-pressure force on every particle [N], shape (n_nodes, 2).

    ``F_i = -t sum_faces P_f L_f n_f`` over the dual cell of ``i``: interior faces at the mean
    pressure of their triangle, boundary faces at ``boundary_pressure`` (module docstring).
    Written over triangles this is ``F_i = t sum_{T ni i} pbar_T dA_T/dx_i - t sum_bf p_bf L n``.

    Parameters
    ----------
    mesh : TriangleMesh
        Current (moved) mesh.
    pressure : array_like, shape (n_nodes,)
        Nodal pressure [Pa].
    boundary_pressure : array_like, shape (n_boundary_faces,)
        Pressure on each boundary face [Pa] (`boundary_face_pressure`).
    thickness : float
        [m] (> 0).
    form : {"full", "seed"}
        ``"full"``: the force above (Biot alpha = 1, energy-consistent). ``"seed"``: the seed's
        eq. 26, the same force times ``(1 - phi_i)`` (needs ``porosity_nodes``): buoyancy only,
        which leaves the fluid's drag on the skeleton out (docs/coupling.md).
    porosity_nodes : array_like, shape (n_nodes,), optional
        Nodal porosity for ``form="seed"``.
    """
    p = _nodal(mesh, pressure, "pressure")
    _check_positive("thickness", thickness, "[m]")
    pb = np.asarray(boundary_pressure, dtype=np.float64)
    nbf = mesh.boundary_face_nodes.shape[0]
    if pb.shape != (nbf,):
        raise ValueError(f"boundary_pressure must have shape ({nbf},), got {pb.shape}")
    if not np.all(np.isfinite(pb)):
        raise ValueError("boundary_pressure must be finite")
    if form not in ("full", "seed"):
        raise ValueError(f"form must be 'full' or 'seed', got {form!r}")
    force = np.empty((mesh.n_nodes, 2))
    bf = (mesh.boundary_face_nodes, mesh.boundary_face_lengths, mesh.boundary_face_normals, pb)
    if mesh.n_nodes >= _kernels.PARALLEL_MIN_NODES and (
        numba.get_num_threads() >= geometry_mesh.PARALLEL_MIN_THREADS
    ):
        _kernels.pressure_forces_parallel(
            mesh.points, mesh.triangles, mesh.node_triangle_indptr, mesh.node_triangle_indices,
            mesh.node_triangle_slots, p, *bf, float(thickness), force,
        )  # fmt: skip
    else:
        _kernels.pressure_forces_serial(
            mesh.points, mesh.triangles, p, *bf, float(thickness), force
        )
    if form == "seed":
        if porosity_nodes is None:
            raise ValueError("form='seed' needs porosity_nodes")
        phi = _nodal(mesh, porosity_nodes, "porosity_nodes")
        force *= np.where(mesh.node_in_mesh, 1.0 - phi, 0.0)[:, None]
    return force


def undrained_stiffness(
    mesh: TriangleMesh, pore_volume, bulk_modulus, pressure, mass, thickness: float
) -> np.ndarray:
    """Gershgorin bound of the pore fluid's stiffness on each particle [1/s^2], shape (n_nodes,).

    At fixed fluid mass the fluid's energy is ``sum_a B_a dV_a^2 / (2 V_a)``, whose Hessian in
    the particle positions is ``sum_a (B_a / V_a) g_a g_a^T`` with ``g_a = dV_a/dx``; the
    pressure force adds the geometric term ``t sum_T pbar_T d^2A_T/dx^2``. The returned value is
    an upper bound on the absolute row sums of ``M^-1/2 K_fluid M^-1/2`` for the particle's two
    translational rows (``|g_a|`` bounded by the triangle inequality over the triangles of
    ``a``); added to the solid's Gershgorin rows it keeps the stable-step bound valid
    (undrained stiffening, about ``K_f / phi`` per cell).

    Parameters
    ----------
    pore_volume : array_like, shape (n_nodes,)
        Current nodal pore volume [m^3] (> 0 on mesh nodes).
    bulk_modulus : float or array_like, shape (n_nodes,)
        Fluid bulk modulus ``B`` [Pa] (``gamma p`` for a gas).
    pressure : array_like, shape (n_nodes,)
        Nodal pressure [Pa] (geometric term).
    mass : array_like, shape (n_nodes,)
        Particle masses [kg] (> 0).
    thickness : float
        [m].
    """
    vp = _nodal(mesh, pore_volume, "pore_volume")
    m = _nodal(mesh, mass, "mass")
    p = _nodal(mesh, pressure, "pressure")
    b = np.broadcast_to(np.asarray(bulk_modulus, dtype=np.float64), (mesh.n_nodes,))
    t = float(thickness)
    tri = mesh.triangles
    n = mesh.n_nodes
    inside = mesh.node_in_mesh
    if np.any(vp[inside] <= 0) or np.any(m <= 0) or np.any(b < 0):
        raise ValueError("pore_volume and mass must be > 0 and bulk_modulus >= 0")
    inv_sqrt_m = 1.0 / np.sqrt(m)
    g = np.abs(area_gradients(mesh))  # (nt, 3, 2)
    # s_T = sum_v |dA_T/dx_v|_1 / sqrt(m_v): bound on sum_jd |g_a,jd| / sqrt(m_j), per triangle
    s_t = np.sum(g.sum(axis=2) * inv_sqrt_m[tri], axis=1)
    s_node = (t / 3.0) * np.bincount(tri.ravel(), weights=np.repeat(s_t, 3), minlength=n)
    coef = np.where(inside, b / np.where(inside, vp, 1.0), 0.0) * s_node  # (B_a / V_a) S_a
    w_t = coef[tri].sum(axis=1)  # W_T = sum_{a in T} (B_a / V_a) S_a
    rows = np.zeros((n, 2))
    for d in range(2):
        rows[:, d] = np.bincount(
            tri.ravel(), weights=(g[..., d] * w_t[:, None]).ravel(), minlength=n
        )
    rows *= (t / 3.0) * inv_sqrt_m[:, None]
    # geometric stiffness of the pressure force: |d^2 A_T / dx_i dx_j| entries are 1/2, one per
    # row for each other vertex j of T
    pbar = np.abs(p[tri].mean(axis=1))
    other = inv_sqrt_m[tri].sum(axis=1)[:, None] - inv_sqrt_m[tri]  # sum over j != i in T
    geo = np.bincount(tri.ravel(), weights=(0.5 * t * pbar[:, None] * other).ravel(), minlength=n)
    geo *= inv_sqrt_m
    return rows.max(axis=1) + geo


def volume_gradient_matrix(mesh: TriangleMesh, thickness: float) -> sp.csr_matrix:
    """``G[a, 2 v + d] = dV_a / dx_v,d`` [m^2]: how each nodal cell volume follows the particles.

    ``V_a = t sum_{T ni a} A_T / 3``, so ``G`` has ``(t / 3) dA_T/dx_v`` for every triangle ``T``
    and every pair of its vertices ``(a, v)``; shape ``(n_nodes, 2 n_nodes)``.
    """
    _check_positive("thickness", thickness, "[m]")
    tri = mesh.triangles
    g = area_gradients(mesh) * (float(thickness) / 3.0)  # (nt, 3 v, 2 d)
    rows = np.repeat(tri, 6, axis=1).ravel()  # a, for each (v, d)
    cols = np.tile((2 * tri[:, :, None] + np.arange(2)).reshape(-1, 6), (1, 3)).ravel()
    vals = np.tile(g.reshape(-1, 6), (1, 3)).ravel()
    n = mesh.n_nodes
    return sp.csr_matrix((vals, (rows, cols)), shape=(n, 2 * n))


def undrained_eigenvalue(
    mesh: TriangleMesh, pore_volume, bulk_modulus, mass, thickness: float
) -> float:
    """Upper bound on the largest eigenvalue of the undrained stiffness [1/s^2].

    `undrained_eigenpair` without the vector.
    """
    return undrained_eigenpair(mesh, pore_volume, bulk_modulus, mass, thickness)[0]


def undrained_eigenpair(
    mesh: TriangleMesh, pore_volume, bulk_modulus, mass, thickness: float, start=None
) -> tuple[float, np.ndarray | None]:
    """Upper bound on the largest eigenvalue of ``M^-1/2 G^T diag(B / V) G M^-1/2`` [1/s^2].

    The undrained stiffness of the pore fluid at fixed fluid mass (see `undrained_stiffness`),
    estimated by Lanczos (full reorthogonalisation, stopped at ``LANCZOS_TOLERANCE``) and
    raised by the residual norm of the Ritz pair, which bounds the distance to the nearest
    eigenvalue. Sharper than the Gershgorin rows (about 5x on lattices); the caller adds it to
    the solid's bound (Weyl's inequality). The geometric term of a pre-stressed fluid is not
    included (`undrained_stiffness` has it).

    The nonzero spectrum is that of the node-space matrix ``S G M^-1 G^T S`` (``S`` =
    ``diag(sqrt(B / V))``), half the size, applied matrix-free (two passes over the triangles
    per product, `coupling._kernels.undrained_matvec`).

    ``start`` (shape ``(n_nodes,)``, optional) starts the Lanczos iteration, e.g. from the
    vector of the previous call on a remeshed or moved mesh: it changes the iteration count
    (after a remesh by flips about 11 products instead of ARPACK's 22-40), not the bound; the
    iteration still takes 10 products, so a larger eigenvalue elsewhere is not missed
    (`_largest_eigenpair`). Returns ``(bound, vector)``; the vector is None for meshes of at
    most 100 nodes (solved densely).
    """
    vp = _nodal(mesh, pore_volume, "pore_volume")
    m = _nodal(mesh, mass, "mass")
    b = np.broadcast_to(np.asarray(bulk_modulus, dtype=np.float64), (mesh.n_nodes,))
    inside = mesh.node_in_mesh
    if np.any(vp[inside] <= 0) or np.any(m <= 0) or np.any(b < 0):
        raise ValueError("pore_volume and mass must be > 0 and bulk_modulus >= 0")
    n = mesh.n_nodes
    sw = np.sqrt(np.where(inside, b / np.where(inside, vp, 1.0), 0.0))
    if n <= 100:
        g = volume_gradient_matrix(mesh, thickness) @ sp.diags(1.0 / np.sqrt(np.repeat(m, 2)))
        a = (sp.diags(sw) @ g @ g.T @ sp.diags(sw)).toarray()
        return float(np.linalg.eigvalsh(a).max()), None
    _check_positive("thickness", thickness, "[m]")
    tri = mesh.triangles
    gs = np.empty((mesh.n_triangles, 3, 2))
    _kernels.scaled_area_gradients(mesh.points, tri, float(thickness) / 3.0 / np.sqrt(m), gs)
    y = np.empty((n, 2))

    def apply(x):
        out = np.empty(n)
        _kernels.undrained_matvec(tri, gs, sw, np.ascontiguousarray(x, dtype=np.float64), y, out)
        return out

    v0 = None
    if start is not None:
        v0 = np.asarray(start, dtype=np.float64)
        if v0.shape != (n,) or not np.all(np.isfinite(v0)) or not np.any(v0):
            v0 = None  # not a usable start (another mesh size): a random one
    theta, v = _largest_eigenpair(apply, n, v0, LANCZOS_TOLERANCE)
    return float(theta + np.linalg.norm(apply(v) - theta * v)), v


#: Relative residual at which `undrained_eigenpair` stops its Lanczos iteration. Any value
#: keeps the bound (the residual norm is added); 1e-4 loosens it by at most that fraction.
LANCZOS_TOLERANCE = 1e-4


def _largest_eigenpair(
    apply, n: int, v0, tol: float, steps=60, restarts=20, min_steps=10, mix=1e-2
):
    """Largest Ritz pair ``(theta, v)`` of the symmetric positive semi-definite ``apply``.

    Lanczos with full reorthogonalisation, stopped when the Ritz residual estimate
    ``beta_j |s_j|`` falls to ``tol theta`` after at least ``min_steps`` products, restarted
    from the current Ritz vector after ``steps``. A start vector (the previous remesh's) is
    mixed with ``mix`` of a fixed random vector, and the ``min_steps`` Krylov steps amplify any
    part along an eigenvector above ``theta`` (by about 250 for one 10 % above, the stable
    step's margin), so that a new, larger eigenvalue elsewhere in the mesh (a cell that a
    flip made small) shows in the residual instead of being missed. The caller turns
    ``theta`` into a bound by adding the true residual norm.
    """
    rng = np.random.default_rng(20261217)
    noise = rng.standard_normal(n)
    if v0 is None:
        q = noise
    else:
        q = v0 / np.linalg.norm(v0)
        q = q + mix * noise / np.linalg.norm(noise)
    q = q / np.linalg.norm(q)
    theta, vec = 0.0, q
    for _ in range(restarts):
        basis = np.empty((steps + 1, n))
        basis[0] = q
        alpha, beta = np.zeros(steps), np.zeros(steps)
        for j in range(steps):
            w = apply(basis[j])
            alpha[j] = basis[j] @ w
            w -= alpha[j] * basis[j]  # the three-term recurrence ...
            if j > 0:
                w -= beta[j - 1] * basis[j - 1]
            size = np.linalg.norm(w)
            w -= basis[: j + 1].T @ (basis[: j + 1] @ w)  # ... and full reorthogonalisation
            beta[j] = np.linalg.norm(w)
            if beta[j] < 0.7 * size:  # cancellation: once more ("twice is enough")
                w -= basis[: j + 1].T @ (basis[: j + 1] @ w)
                beta[j] = np.linalg.norm(w)
            vals, vecs = sla.eigh_tridiagonal(alpha[: j + 1], beta[:j])
            theta, s = float(vals[-1]), vecs[:, -1]
            converged = beta[j] * abs(s[-1]) <= tol * abs(theta) and j + 1 >= min_steps
            done = converged or beta[j] <= 1e-300 * max(abs(theta), 1.0)
            if done or j == steps - 1:
                vec = basis[: j + 1].T @ s
                break
            basis[j + 1] = w / beta[j]
        if done:
            break
        q = vec / np.linalg.norm(vec)
    return theta, vec


def _nodal(mesh: TriangleMesh, values, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (mesh.n_nodes,):
        raise ValueError(f"{name} must have shape ({mesh.n_nodes},), got {v.shape}")
    if not np.isfinite(v).all() and not np.isfinite(v[mesh.node_in_mesh]).all():
        raise ValueError(f"{name} must be finite on mesh nodes")
    return v


def _check_positive(name, value, unit):
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 {unit}, got {value!r}")
