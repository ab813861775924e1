"""The flow state: mesh, fluid, pressure, pore volume, permeability, boundary conditions, ledger.

`FlowState` holds everything that describes the pore fluid at one instant, and nothing about how
it is advanced (the schemes, `fluid.schemes`) or solved (the sparse factorisation and its caches,
`fluid._solver`). `DarcyFlow` composes the three. Fluid content is kept in mass form
(docs/fluid.md): node ``a`` holds ``rho_ref V_a r(p_a)`` with ``r = rho / rho_ref``; flows between
nodes move mass; the pressure follows from the equation of state. ``Q`` is always the net OUTflow.

Node roles: *free* (pressure evolves), *prescribed* (a `PressureBC`), *inactive* (in no
triangle: pressure frozen, no flow, no mass in the books). The mass ledger is taken over the
free nodes: ``stored + outflow + removed = initial + inflow`` [kg], with ``outflow`` the net mass
leaving through prescribed-pressure nodes, ``inflow`` the prescribed inflow (`InflowBC`) and
``removed`` the mass a remesh could give to no node (`fluid.transfer`). The ledger also splits
``outflow`` by prescribed node (``ledger.prescribed_outflow``, shape (n_nodes,), [kg]; see
`DarcyFlow.prescribed_outflow`): each substep books the flows the scheme used on the
prescribed node they enter, and a remesh the transfer's exchange with prescribed cells.

State changes that the coupling makes every step, each cheap (vectorised numpy and numba, no
Python loop over nodes or sides): `set_pore_volume` (undrained, at fixed mass per node),
`set_permeability`, `move` (new node positions on the same triangles) and `remesh` (a new
triangulation of the same nodes, with the mass-conserving transfer of `fluid.transfer`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from particle_lattice.geometry.mesh import TriangleMesh

from . import _kernels
from .boundary import InflowBC, PressureBC
from .operator import FlowOperator, _neighbour_csr, _operator_from
from .storage import IdealGas, Liquid
from .storage import pore_volume as lumped_pore_volume

__all__ = ["FlowState", "FlowStateError", "MassBalance"]

INACTIVE, FREE, PRESCRIBED = 0, 1, 2


class FlowStateError(RuntimeError):
    """The flow reached a state its fluid cannot have (e.g. a liquid at ``p <= p_ref - B``).

    `DarcyFlow.advance` restores the state it had before the call when it raises this.
    """


@dataclass(frozen=True)
class MassBalance:
    """Fluid mass bookkeeping over the free nodes since the start [kg].

    Attributes
    ----------
    time : float
        [s].
    initial : float
        Mass stored at the start [kg].
    stored : float
        Mass stored now [kg].
    inflow : float
        Cumulative prescribed inflow [kg].
    outflow : float
        Cumulative net outflow through prescribed-pressure nodes [kg] (negative: net inflow).
    removed : float
        Net mass that remeshing took out of the flow domain [kg]: fluid of nodes that left the
        mesh with no neighbour left to receive it, less the fluid that filled new pore space
        (`DarcyFlow.remesh`, ``new_pore_space="fill"``); zero without remeshing.
    error : float
        ``stored + outflow + removed - initial - inflow`` [kg].
    relative_error : float
        ``|error|`` over the largest of the stored mass (now or at the start), the inflow, the
        outflow and the removed mass: the defect as a fraction of the fluid the books hold.
        Round-off level (1e-16) for a closed domain at rest.
    exchange_relative_error : float
        ``|error|`` over the largest *change* of the books (stored-mass change, inflow, outflow,
        removed): the sharper figure for a scheme's conservation (it sees the defect against
        what was moved, not against a large stored mass), but it reads about 1 when nothing
        moves (both are round-off), e.g. in a closed domain at rest.
    """

    time: float
    initial: float
    stored: float
    inflow: float
    outflow: float
    removed: float
    error: float
    relative_error: float
    exchange_relative_error: float


@dataclass
class _Ledger:
    """Running mass books: initial content and cumulative exchanges (see `MassBalance`)."""

    initial: tuple  # (sum V, sum V (r - 1)) over free nodes at the start [m^3]
    inflow: float = 0.0  # [kg]
    outflow: float = 0.0  # [kg]
    removed: float = 0.0  # [kg]
    #: cumulative net outflow into each node while it was prescribed [kg], shape (n_nodes,)
    prescribed_outflow: np.ndarray | None = None


class FlowState:
    """The state of the pore fluid on a mesh of particle centres (see the module docstring).

    Parameters are those of `DarcyFlow` (which builds this); every one is validated with a
    message that names it.

    Attributes
    ----------
    mesh : TriangleMesh
    fluid : Liquid or IdealGas
    thickness : float
        Out-of-plane thickness [m].
    operator : FlowOperator
        Side conductances [m^3/(Pa s)] from the current geometry and permeability.
    time : float
        [s].
    pressure_bcs, inflow_bcs : tuple
        Boundary conditions (node indices refer to mesh nodes; they persist across remeshing).
    roles : ndarray of int8, shape (n_nodes,)
        0 inactive, 1 free, 2 prescribed pressure.
    free : ndarray of int64
        Indices of the free nodes.
    versions : dict
        Counters that the solver caches key on: ``"topology"`` (triangles, roles), ``"operator"``
        (conductances), ``"volume"`` (pore volume).
    """

    def __init__(
        self,
        mesh: TriangleMesh,
        fluid: Liquid | IdealGas,
        permeability=None,
        *,
        triangle_permeability=None,
        porosity=None,
        pore_volume=None,
        thickness: float = 1.0,
        pressure=0.0,
        pressure_bcs=(),
        inflow_bcs=(),
        time: float = 0.0,
    ):
        if not isinstance(mesh, TriangleMesh):
            raise ValueError(f"mesh must be a TriangleMesh, got {type(mesh).__name__}")
        if not isinstance(fluid, Liquid | IdealGas):
            raise ValueError(f"fluid must be a Liquid or an IdealGas, got {type(fluid).__name__}")
        if not np.isfinite(time):
            raise ValueError(f"time must be finite [s], got {time!r}")
        if not (np.isfinite(thickness) and thickness > 0):
            raise ValueError(f"thickness must be a finite number > 0 [m], got {thickness!r}")
        self.mesh = mesh
        self.fluid = fluid
        self.eos = fluid._eos
        self.time = float(time)
        self.thickness = float(thickness)
        self._csr = _neighbour_csr(mesh)
        self._set_k_tri(
            self._permeability_per_triangle_side(mesh, permeability, triangle_permeability)
        )
        self.operator = self._operator()
        n = mesh.n_nodes
        if (porosity is None) == (pore_volume is None):
            raise ValueError("give exactly one of porosity and pore_volume")
        if porosity is not None:
            vol = lumped_pore_volume(mesh, porosity, self.thickness)
        else:
            vol = _check_volume(mesh, pore_volume)
        self.pressure_bcs, self.inflow_bcs, self.roles = _roles(mesh, pressure_bcs, inflow_bcs)
        self.free = np.flatnonzero(self.roles == FREE)
        self.prescribed = np.flatnonzero(self.roles == PRESCRIBED)
        self.volume = vol
        p = np.asarray(pressure, dtype=np.float64)
        p = np.full(n, float(p)) if p.ndim == 0 else p.copy()
        if p.shape != (n,):
            raise ValueError(f"pressure must be a scalar or have shape ({n},), got {p.shape}")
        self.pressure = p
        self.apply_pressure_bcs(self.time)
        self.fluid.check_pressure("pressure", self.pressure[self.roles > 0])
        self.versions = {"topology": 0, "operator": 0, "volume": 0}
        self.ledger = _Ledger(initial=self.content(), prescribed_outflow=np.zeros(n))

    # ----------------------------------------------------------------- permeability
    def _permeability_per_triangle_side(self, mesh, permeability, triangle_permeability):
        """Permeability of each local side of each triangle [m^2], shape (n_triangles, 3)."""
        if (permeability is None) == (triangle_permeability is None):
            raise ValueError("give exactly one of permeability and triangle_permeability")
        nt, ns = mesh.n_triangles, mesh.n_sides
        if permeability is not None:
            k = np.asarray(permeability, dtype=np.float64)
            if k.ndim == 0:
                k = np.full(ns, float(k))
            if k.shape != (ns,):
                raise ValueError(
                    f"permeability must be a scalar or have shape ({ns},) (one per side), "
                    f"got {k.shape}"
                )
            _check_permeability("permeability", k)
            return k[mesh.triangle_sides]
        k = np.asarray(triangle_permeability, dtype=np.float64)
        if k.shape == (nt,):
            k = np.repeat(k[:, None], 3, axis=1)
        if k.shape != (nt, 3):
            raise ValueError(
                f"triangle_permeability must have shape ({nt},) or ({nt}, 3), got {k.shape}"
            )
        _check_permeability("triangle_permeability", k)
        return k

    def _set_k_tri(self, k_tri) -> None:
        """Keep the permeability per triangle side [m^2] and its mobility ``k / mu``."""
        self._k_tri = k_tri
        self._mobility = k_tri / self.fluid.viscosity

    def _operator(self) -> FlowOperator:
        return _operator_from(self.mesh, self._mobility, self.thickness, self._csr)

    @property
    def triangle_permeability(self) -> np.ndarray:
        """Permeability of each local side of each triangle as given [m^2], (n_triangles, 3)."""
        v = self._k_tri.view()
        v.flags.writeable = False
        return v

    def set_permeability(self, permeability=None, *, triangle_permeability=None) -> None:
        """Replace the permeability [m^2] (e.g. broken bonds): new conductances, same geometry."""
        self._set_k_tri(
            self._permeability_per_triangle_side(self.mesh, permeability, triangle_permeability)
        )
        self.operator = self._operator()
        self.versions["operator"] += 1

    # ----------------------------------------------------------------- pore volume
    def undrained_pressure(self, volume: np.ndarray) -> np.ndarray:
        """Pressure after changing the pore volume to ``volume`` at fixed mass per free node."""
        kind, bulk, pref, _ = self.eos
        f = self.free
        if kind == _kernels.LIQUID:
            p = np.empty_like(self.pressure)
            _kernels.undrained_liquid(self.pressure, self.volume, volume, f, bulk, pref, p)
        else:
            p = self.pressure.copy()
            r = self.fluid.relative_density(p[f]) * self.volume[f] / volume[f]
            p[f] = self.fluid.pressure_at(r)
        return p

    def set_pore_volume(self, pore_volume) -> None:
        """Change the nodal pore volume [m^3] at fixed fluid mass (undrained response).

        Each free node keeps its mass ``rho V`` and its pressure follows from
        ``rho' = rho V / V'`` (``dp = -B dV / V`` to first order).
        """
        vol = _check_volume(self.mesh, pore_volume)
        p = self.undrained_pressure(vol)
        self.check_pressure_field(p, self.time, "set_pore_volume")
        self.pressure = p
        self.volume = vol
        self.versions["volume"] += 1

    # ----------------------------------------------------------------- motion
    def move(
        self,
        mesh: TriangleMesh,
        pore_volume,
        permeability=None,
        *,
        triangle_permeability=None,
        keep_conductances: bool = False,
    ):
        """New node positions on the same triangles (``mesh = self.mesh.moved(x)``).

        Conductances are recomputed from the new geometry with the permeability of each
        triangle side kept (or replaced when ``permeability`` / ``triangle_permeability`` is
        given), or kept as they are with ``keep_conductances``; the new pore volume is applied
        at fixed fluid mass per node (as `set_pore_volume`). The neighbour CSR and the
        sparsity pattern are kept.
        """
        if not isinstance(mesh, TriangleMesh):
            raise ValueError(f"mesh must be a TriangleMesh, got {type(mesh).__name__}")
        if not self.mesh.same_topology(mesh):
            raise ValueError(
                "mesh must have the triangles of the current mesh (use mesh.moved(positions)); "
                "for a new triangulation use remesh"
            )
        vol = _check_volume(mesh, pore_volume)
        given = permeability is not None or triangle_permeability is not None
        if keep_conductances and given:
            raise ValueError("keep_conductances cannot be used with a new permeability")
        if not given:
            k_tri, mobility = self._k_tri, self._mobility
        else:
            k_tri = self._permeability_per_triangle_side(mesh, permeability, triangle_permeability)
            mobility = k_tri / self.fluid.viscosity
        if keep_conductances:
            operator = self.operator
        else:
            operator = _operator_from(mesh, mobility, self.thickness, self._csr)
        p = self.undrained_pressure(vol)
        self.check_pressure_field(p, self.time, "move")
        self.mesh, self._k_tri, self._mobility, self.operator = mesh, k_tri, mobility, operator
        self.pressure, self.volume = p, vol
        if not keep_conductances:
            self.versions["operator"] += 1
        self.versions["volume"] += 1

    def remesh(
        self,
        mesh: TriangleMesh,
        pore_volume,
        permeability=None,
        *,
        triangle_permeability=None,
        pressure_bcs=None,
        inflow_bcs=None,
        new_pore_space: str = "fill",
    ):
        """A new triangulation of the same nodes, with the fluid mass transferred by overlap.

        See `fluid.transfer` for the rule; the ledger continues (mass exchanged with
        prescribed-pressure cells is booked as outflow, mass with nowhere to go as removed,
        fluid that fills new pore space as removed with a negative sign). Boundary conditions
        are kept unless new ones are given. Returns the `fluid.transfer.TransferReport`.
        Nothing changes when it raises.
        """
        from .transfer import transfer_mass

        if not isinstance(mesh, TriangleMesh):
            raise ValueError(f"mesh must be a TriangleMesh, got {type(mesh).__name__}")
        if mesh.n_nodes != self.mesh.n_nodes:
            raise ValueError(
                f"mesh must have the same {self.mesh.n_nodes} nodes, got {mesh.n_nodes} "
                "(a remesh keeps the particles; removing particles is not a remesh)"
            )
        if new_pore_space not in ("fill", "empty"):
            raise ValueError(f"new_pore_space must be 'fill' or 'empty', got {new_pore_space!r}")
        vol = _check_volume(mesh, pore_volume)
        if permeability is None and triangle_permeability is None:
            raise ValueError("remesh needs the permeability of the new sides (permeability=...)")
        k_tri = self._permeability_per_triangle_side(mesh, permeability, triangle_permeability)
        pbcs = self.pressure_bcs if pressure_bcs is None else pressure_bcs
        ibcs = self.inflow_bcs if inflow_bcs is None else inflow_bcs
        pbcs, ibcs, roles = _roles(mesh, pbcs, ibcs)
        p_new = self.pressure.copy()
        for bc in pbcs:
            p_new[bc.nodes] = self._bc_value(bc, self.time)
        kind, bulk, pref, gamma = self.eos
        r_old = np.zeros(mesh.n_nodes)
        active = self.roles > 0
        r_old[active] = self.fluid.relative_density(self.pressure[active])
        content = np.where(active, self.volume * r_old, 0.0)
        result = transfer_mass(self.mesh, mesh, content, self.roles, roles)
        new_free = roles == FREE
        m_new = result.mass.copy()
        added = 0.0
        csr = _neighbour_csr(mesh)
        if new_pore_space == "fill":
            fill = self._fill_new_pore_space(mesh, csr, vol, result, active)
            added = float(np.sum(fill[new_free]))
            m_new += fill
        bad = new_free & ~(m_new > 0)
        if bad.any():
            a = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"remesh: free node {a} receives no fluid (its new dual cell overlaps no old "
                f"cell: mass {float(m_new[a])!r} m^3 at reference density); use "
                "new_pore_space='fill' to fill new pore space at the local pressure"
            )
        r_new = m_new[new_free] / vol[new_free]
        if kind == _kernels.LIQUID:
            p_new[new_free] = pref + bulk * (r_new - 1.0)
        else:
            p_new[new_free] = self.fluid.pressure_at(r_new)
        self._check_field(p_new, roles, self.time, "remesh")
        rho = self.fluid.density
        stored_before = rho * sum(self.content())
        mobility = k_tri / self.fluid.viscosity
        operator = _operator_from(mesh, mobility, self.thickness, csr)
        # commit
        self.mesh, self._csr, self.operator = mesh, csr, operator
        self._k_tri, self._mobility = k_tri, mobility
        self.pressure_bcs, self.inflow_bcs, self.roles = pbcs, ibcs, roles
        self.free = np.flatnonzero(roles == FREE)
        self.prescribed = np.flatnonzero(roles == PRESCRIBED)
        self.pressure, self.volume = p_new, vol
        self.ledger.outflow += rho * (result.to_prescribed - result.from_prescribed)
        self.ledger.prescribed_outflow += rho * result.prescribed_exchange
        self.ledger.removed += rho * (result.removed - added)
        for key in self.versions:
            self.versions[key] += 1
        return result.report(rho, stored_before, rho * sum(self.content()), rho * added)

    def _fill_new_pore_space(self, mesh, csr, vol, result, active) -> np.ndarray:
        """Fluid [m^3 at reference density] for the part of each new cell no old cell covered.

        At the node's pressure before the remesh; a node that joins the mesh takes the mean
        pressure of its new neighbours that had fluid, else its own (frozen) pressure.
        """
        area = mesh.nodal_areas
        inside = area > 0
        frac = np.zeros(mesh.n_nodes)
        frac[inside] = 1.0 - result.covered_new_area[inside] / area[inside]
        frac[frac <= 1e-12] = 0.0  # round-off of the clipped areas
        p_fill = self.pressure.copy()
        indptr, neighbours, _ = csr
        for a in result.nodes_joined:  # joining nodes only: rare, a loop over their neighbours
            nbrs = neighbours[indptr[a] : indptr[a + 1]]
            nbrs = nbrs[active[nbrs]]
            if nbrs.size:
                p_fill[a] = float(np.mean(self.pressure[nbrs]))
        r = self.fluid.relative_density(p_fill)
        return np.where(frac > 0, vol * frac * r, 0.0)

    # ----------------------------------------------------------------- boundary conditions
    def _bc_value(self, bc: PressureBC, t: float):
        v = bc.value(t)
        low = float(np.min(v))
        t = float(t)
        kind, bulk, pref, _ = self.eos
        if kind == _kernels.LIQUID and not low > pref - bulk:
            node = bc.nodes[int(np.argmin(v))] if np.ndim(v) else bc.nodes[0]
            raise ValueError(
                f"PressureBC on node {node} gives {low!r} Pa at t = {t!r} s: a Liquid needs "
                f"p > p_ref - B = {pref - bulk:g} Pa (positive density)"
            )
        if kind == _kernels.GAS and not low > 0:
            node = bc.nodes[int(np.argmin(v))] if np.ndim(v) else bc.nodes[0]
            raise ValueError(
                f"PressureBC on node {node} gives {low!r} Pa at t = {t!r} s: a gas needs p > 0"
            )
        return v

    def apply_pressure_bcs(self, t: float, p: np.ndarray | None = None) -> None:
        """Write the prescribed pressures at time ``t`` [s] into ``p`` (default the state's).

        Raises
        ------
        ValueError
            A value the fluid cannot have (liquid at ``p <= p_ref - B``, gas at ``p <= 0``),
            naming the node, the value and the time.
        """
        p = self.pressure if p is None else p
        for bc in self.pressure_bcs:
            p[bc.nodes] = self._bc_value(bc, t)

    def inflow_vector(self, t: float) -> np.ndarray:
        """Prescribed inflow per node at time ``t`` [m^3/s at reference density]."""
        q = np.zeros(self.mesh.n_nodes)
        for bc in self.inflow_bcs:
            q[bc.nodes] += bc.total(t) * bc.weights
        return q

    # ----------------------------------------------------------------- checks
    def check_pressure_field(self, p: np.ndarray, t: float, where: str) -> None:
        """Refuse a pressure field the fluid cannot have on a free node (names node and value)."""
        self._check_field(p, self.roles, t, where)

    def _check_field(self, p, roles, t, where):
        kind, bulk, pref, _ = self.eos
        low = pref - bulk if kind == _kernels.LIQUID else 0.0
        a = _kernels.first_invalid_pressure(p, roles, low)
        if a < 0:
            return
        t = float(t)
        what = (
            f"p_ref - B = {low:g} Pa (negative density)" if kind == _kernels.LIQUID else "0 (gas)"
        )
        cause = (
            "not finite (the substep emptied the node or its solve failed)"
            if not np.isfinite(p[a])
            else f"at or below {what}"
        )
        raise FlowStateError(
            f"{where} at t = {t!r} s: node {a} reaches pressure {float(p[a])!r} Pa, {cause}; "
            "likely causes: an extraction (negative InflowBC) larger than the node holds, a "
            "pore-volume change too large for the fluid, or a step too large for the scheme"
        )

    # ----------------------------------------------------------------- substeps and books
    def storage_liquid(self) -> np.ndarray:
        """``S = V / B`` [m^3/Pa] per node."""
        return self.volume / self.fluid.bulk_modulus

    def mass_outflow(self, p: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Net mass outflow ``F_a`` of every node [m^3/s at reference density]."""
        op = self.operator
        out = np.empty_like(p)
        d_in = np.empty_like(p)
        _kernels.mass_outflow(
            op.indptr, op.neighbours, op.conductance, p, r, self.eos[0], self.eos[3], self.roles,
            out, d_in,
        )  # fmt: skip
        return out

    def prescribed_outflow_rate(self, p_free: np.ndarray, p_prescribed=None) -> np.ndarray:
        """Net flow from the free nodes into each node of ``self.prescribed`` [m^3/s ref].

        The free nodes at ``p_free`` [Pa] and the prescribed ones at ``p_prescribed``
        (default ``p_free``), both shape (n_nodes,); positive: fluid leaves the free nodes
        into the prescribed node. Shape (n_prescribed,). See `_kernels.prescribed_outflow`.
        """
        op = self.operator
        out = np.empty(self.prescribed.size)
        p_prescribed = p_free if p_prescribed is None else p_prescribed
        _kernels.prescribed_outflow(
            op.indptr, op.neighbours, op.conductance, self.prescribed, p_free, p_prescribed,
            *self.eos, self.roles, out,
        )  # fmt: skip
        return out

    def finish_substep(
        self, t_new, p_new, dirichlet_in, inflow, prescribed_out, apply_bcs=True
    ) -> None:
        """Commit a substep: time, pressure, and the exchanges with the boundary [m^3 ref].

        ``dirichlet_in`` (float) is the net inflow from prescribed nodes over the substep and
        ``prescribed_out`` (shape (n_prescribed,)) its split by prescribed node, with the
        opposite sign (outflow into the node); ``inflow`` the prescribed inflow (float).
        """
        self.time = t_new
        if apply_bcs:
            self.apply_pressure_bcs(self.time, p_new)
        self.pressure = p_new
        rho = self.fluid.density
        self.ledger.outflow -= rho * float(dirichlet_in)
        self.ledger.inflow += rho * float(inflow)
        self.ledger.prescribed_outflow[self.prescribed] += rho * prescribed_out

    def content(self) -> tuple[float, float]:
        """(sum of V, sum of V (r - 1)) over free nodes [m^3]: reference volume of fluid."""
        f = self.free
        kind, bulk, pref, _ = self.eos
        if kind == _kernels.LIQUID:
            base, excess = _kernels.liquid_content(self.pressure, self.volume, f, pref, bulk)
            return float(base), float(excess)
        excess = self.fluid.relative_density(self.pressure[f]) - 1.0
        v = self.volume[f]
        return float(np.sum(v)), float(np.sum(v * excess))

    def balance(self) -> MassBalance:
        """The mass books now [kg] (see `MassBalance`)."""
        rho = self.fluid.density
        led = self.ledger
        base0, excess0 = led.initial
        base, excess = self.content()
        change = rho * ((base - base0) + (excess - excess0))
        error = change + led.outflow + led.removed - led.inflow
        initial, stored = rho * (base0 + excess0), rho * (base + excess)
        moved = max(
            rho * abs(base - base0),
            rho * abs(excess - excess0),
            abs(led.inflow),
            abs(led.outflow),
            abs(led.removed),
            1e-300,
        )
        held = max(abs(initial), abs(stored), abs(led.inflow), abs(led.outflow), 1e-300)
        held = max(held, abs(led.removed))
        return MassBalance(
            time=self.time,
            initial=initial,
            stored=stored,
            inflow=led.inflow,
            outflow=led.outflow,
            removed=led.removed,
            error=error,
            relative_error=abs(error) / held,
            exchange_relative_error=abs(error) / moved,
        )

    def snapshot(self):
        """What `restore` needs to undo a failed advance (pressure, time, books)."""
        led = self.ledger
        per_node = led.prescribed_outflow[self.prescribed]  # a copy (fancy indexing)
        return (self.pressure.copy(), self.time, led.inflow, led.outflow, led.removed, per_node)

    def restore(self, snap) -> None:
        """Undo to a `snapshot` (taken with the same node roles)."""
        p, t, inflow, outflow, removed, per_node = snap
        self.pressure, self.time = p, t
        self.ledger.inflow, self.ledger.outflow, self.ledger.removed = inflow, outflow, removed
        self.ledger.prescribed_outflow[self.prescribed] = per_node


def _roles(mesh: TriangleMesh, pressure_bcs, inflow_bcs):
    """Validated boundary conditions and the per-node roles they give on ``mesh``."""
    pressure_bcs, inflow_bcs = tuple(pressure_bcs), tuple(inflow_bcs)
    n = mesh.n_nodes
    inside = mesh.node_in_mesh
    roles = np.where(inside, FREE, INACTIVE).astype(np.int8)
    for bc in pressure_bcs:
        if not isinstance(bc, PressureBC):
            raise ValueError(f"pressure_bcs must hold PressureBC, got {type(bc).__name__}")
        _check_nodes("PressureBC.nodes", bc.nodes, n, inside)
        roles[bc.nodes] = PRESCRIBED
    for bc in inflow_bcs:
        if not isinstance(bc, InflowBC):
            raise ValueError(f"inflow_bcs must hold InflowBC, got {type(bc).__name__}")
        _check_nodes("InflowBC.nodes", bc.nodes, n, inside)
        if np.any(roles[bc.nodes] != FREE):
            a = int(bc.nodes[np.flatnonzero(roles[bc.nodes] != FREE)[0]])
            raise ValueError(
                f"InflowBC.nodes must be free nodes (in the mesh, no PressureBC), node {a} is not"
            )
    return pressure_bcs, inflow_bcs, roles


def _check_nodes(name, nodes, n, inside=None):
    if nodes.min() < 0 or nodes.max() >= n:
        raise ValueError(f"{name} must be in [0, {n}), got [{nodes.min()}, {nodes.max()}]")
    if inside is not None and not np.all(inside[nodes]):
        a = int(nodes[np.flatnonzero(~inside[nodes])[0]])
        raise ValueError(
            f"{name}: node {a} belongs to no triangle of the mesh (no flow reaches it); "
            "a boundary condition needs nodes in the mesh (mesh.node_in_mesh)"
        )


def _check_volume(mesh: TriangleMesh, pore_volume) -> np.ndarray:
    v = np.array(pore_volume, dtype=np.float64)
    n = mesh.n_nodes
    if v.shape != (n,):
        raise ValueError(f"pore_volume must have shape ({n},), got {v.shape}")
    a = _kernels.first_invalid_volume(v, mesh.node_in_mesh)
    if a >= 0:
        raise ValueError(
            f"pore_volume must be finite, > 0 on mesh nodes and >= 0 elsewhere [m^3], "
            f"got {v[a]!r} at node {a}"
        )
    return v


def _check_permeability(name, k):
    good = np.isfinite(k) & (k >= 0)
    if not good.all():
        bad = k[~good].ravel()[0]
        raise ValueError(f"{name} must be finite and >= 0 [m^2], got {bad!r}")
