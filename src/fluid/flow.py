"""Transient compressible Darcy flow on a `TriangleMesh`: `DarcyFlow` and `steady_pressure`.

`DarcyFlow` is the user's entry point. It composes three parts (docs/fluid.md, the flow class):

- the flow state, `fluid.state.FlowState` (``flow.state``): mesh, fluid, pressure, pore
  volume, permeability, boundary conditions, time and the mass ledger, with the changes the
  coupling makes every step (`set_pore_volume`, `set_permeability`, `move`, `remesh`);
- the scheme (`fluid.schemes`): each of `Explicit`, `Diagonal` and `Theta` carries out its own
  substeps;
- the solver and its caches (`fluid._solver`): the sparsity pattern, the factorisation and its
  reuse, the spectral estimate of the stable step.

Fluid content is kept in mass form: node ``a`` holds ``rho_ref V_a r(p_a)`` with
``r = rho / rho_ref``; flows between nodes move mass; pressure follows from the equation of state.
``Q`` is always the net OUTflow. The balance is taken over the free nodes (see `MassBalance`).

`steady_pressure` solves the steady problem ``K p = q`` with the same boundary conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from particle_lattice.geometry.mesh import TriangleMesh

from . import _kernels
from ._solver import Solver
from .operator import FlowOperator
from .schemes import Diagonal, Explicit, Theta, check_substep, stable_time_step
from .state import FREE, PRESCRIBED, FlowState, FlowStateError, MassBalance, _check_nodes
from .storage import IdealGas, Liquid
from .transfer import TransferReport

__all__ = ["DarcyFlow", "FlowStateError", "MassBalance", "StepReport", "steady_pressure"]


@dataclass(frozen=True)
class StepReport:
    """What one `DarcyFlow.advance` call did.

    Attributes
    ----------
    time : float
        Time at the end of the step [s].
    dt : float
        The requested step [s].
    substeps : int
        Number of substeps taken.
    balance : MassBalance
        Bookkeeping at the end of the step.
    factorizations : int
        Sparse LU factorisations computed during the step.
    newton_iterations : int
        Newton iterations summed over substeps (gas, theta scheme).
    substep_balances : tuple of MassBalance
        One per substep when requested (``report_substeps=True``), else empty.
    solver_iterations : int
        Iterative-refinement and preconditioned conjugate-gradient iterations of the implicit
        solves during the step (liquid systems and gas Newton systems; each costs about one
        triangular solve).
    """

    time: float
    dt: float
    substeps: int
    balance: MassBalance
    factorizations: int = 0
    newton_iterations: int = 0
    substep_balances: tuple = ()
    solver_iterations: int = 0


class DarcyFlow:
    """Compressible Darcy flow of a liquid or an ideal gas on a mesh of particle centres.

    Parameters
    ----------
    mesh : TriangleMesh
    fluid : Liquid or IdealGas
    permeability : float or array_like, shape (n_sides,)
        Intrinsic permeability ``k`` of each side [m^2], >= 0; mobility ``K = k / mu``.
    triangle_permeability : array_like, shape (n_triangles,) or (n_triangles, 3)
        Alternative to ``permeability``: constant per triangle, or per local side.
    porosity : float or array_like, shape (n_triangles,)
        Porosity [-] in (0, 1] for the lumped pore volume; or give ``pore_volume``.
    pore_volume : array_like, shape (n_nodes,)
        Nodal pore volume [m^3], > 0 on nodes in the mesh (instead of ``porosity``).
    thickness : float
        Out-of-plane thickness [m], > 0.
    pressure : float or array_like, shape (n_nodes,)
        Initial pressure [Pa] (prescribed nodes are overwritten by their condition).
    pressure_bcs : sequence of PressureBC
        On nodes of the mesh (a node in no triangle is refused).
    inflow_bcs : sequence of InflowBC
        On free nodes of the mesh.
    scheme : Explicit, Diagonal or Theta
        Default ``Explicit()``.
    time : float
        Initial time [s].

    Attributes
    ----------
    state : fluid.state.FlowState
        The flow state this object advances.
    scheme : Explicit, Diagonal or Theta
        May be replaced between steps.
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
        scheme=None,
        time: float = 0.0,
    ):
        if not isinstance(fluid, Liquid | IdealGas):
            raise ValueError(f"fluid must be a Liquid or an IdealGas, got {type(fluid).__name__}")
        self.scheme = Explicit() if scheme is None else scheme
        self.state = FlowState(
            mesh,
            fluid,
            permeability,
            triangle_permeability=triangle_permeability,
            porosity=porosity,
            pore_volume=pore_volume,
            thickness=thickness,
            pressure=pressure,
            pressure_bcs=pressure_bcs,
            inflow_bcs=inflow_bcs,
            time=time,
        )
        self._solver = Solver()

    # ----------------------------------------------------------------- state access
    @property
    def scheme(self):
        """The time-stepping scheme (`Explicit`, `Diagonal` or `Theta`)."""
        return self._scheme

    @scheme.setter
    def scheme(self, value):
        if not isinstance(value, Explicit | Diagonal | Theta):
            raise ValueError(f"scheme must be Explicit, Diagonal or Theta, got {value!r}")
        self._scheme = value

    @property
    def mesh(self) -> TriangleMesh:
        """The current mesh."""
        return self.state.mesh

    @property
    def fluid(self) -> Liquid | IdealGas:
        """The pore fluid."""
        return self.state.fluid

    @property
    def operator(self) -> FlowOperator:
        """The flow operator (side conductances [m^3/(Pa s)]) of the current geometry."""
        return self.state.operator

    @property
    def thickness(self) -> float:
        """Out-of-plane thickness [m]."""
        return self.state.thickness

    @property
    def time(self) -> float:
        """Current time [s]."""
        return self.state.time

    @property
    def pressure_bcs(self) -> tuple:
        """The prescribed-pressure conditions."""
        return self.state.pressure_bcs

    @property
    def inflow_bcs(self) -> tuple:
        """The prescribed-inflow conditions."""
        return self.state.inflow_bcs

    @property
    def pressure(self) -> np.ndarray:
        """Nodal pressure [Pa], shape (n_nodes,) (read-only view)."""
        v = self.state.pressure.view()
        v.flags.writeable = False
        return v

    @property
    def pore_volume(self) -> np.ndarray:
        """Nodal pore volume [m^3] (read-only view)."""
        v = self.state.volume.view()
        v.flags.writeable = False
        return v

    @property
    def triangle_permeability(self) -> np.ndarray:
        """Permeability of each local side of each triangle as given [m^2] (read-only)."""
        return self.state.triangle_permeability

    @property
    def node_roles(self) -> np.ndarray:
        """Per node: 0 inactive (in no triangle), 1 free, 2 prescribed pressure (int8 copy)."""
        return self.state.roles.copy()

    @property
    def free_nodes(self) -> np.ndarray:
        """Indices of the nodes whose pressure evolves."""
        return self.state.free.copy()

    @property
    def factorizations(self) -> int:
        """Sparse LU factorisations computed so far."""
        return self._solver.factorizations

    @property
    def solver_iterations(self) -> int:
        """Refinement and preconditioned CG iterations so far (theta scheme, liquid and gas)."""
        return self._solver.iterations

    def system_matrix(self, dt: float, theta: float = 1.0) -> sp.csr_matrix:
        """The liquid's implicit matrix ``S/dt + theta K_ff`` on the free nodes [m^3/(Pa s)].

        ``S = V / B`` [m^3/Pa]; rows and columns follow `free_nodes`. This is the matrix that
        `Theta` factorises (for comparisons with other solvers).
        """
        if self.state.eos[0] != _kernels.LIQUID:
            raise ValueError("system_matrix is defined for a Liquid (a gas needs its Jacobian)")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
        if not (0.5 <= theta <= 1.0):
            raise ValueError(f"theta must be in [0.5, 1], got {theta!r}")
        return self._solver.system_matrix(self.state, theta, dt)

    def balance(self) -> MassBalance:
        """Mass bookkeeping now [kg]."""
        return self.state.balance()

    @property
    def prescribed_outflow(self) -> np.ndarray:
        """Cumulative net outflow into each prescribed-pressure node [kg], shape (n_nodes,).

        The mass that left the free nodes into that node since the start (negative: the node
        fed the domain), from the same side flows as `MassBalance.outflow`, whose value its
        sum equals to round-off, for every scheme and fluid. The mass-conserving transfer of
        `remesh` books the mass exchanged between free and prescribed cells on the prescribed
        node concerned. Zero on nodes that were never prescribed; a node that stops being
        prescribed (new ``pressure_bcs`` at a remesh) keeps its total, frozen, so the sum
        still equals the outflow. A copy: take differences between steps for the flow of a
        step (e.g. the gas a borehole gave to the rock).
        """
        return self.state.ledger.prescribed_outflow.copy()

    # ----------------------------------------------------------------- changes
    def set_permeability(self, permeability=None, *, triangle_permeability=None) -> None:
        """Replace the permeability [m^2] (e.g. broken bonds raise it), geometry unchanged.

        Cheap (the geometric weights and the neighbour map are kept); the implicit scheme
        keeps its factorisation as a preconditioner (`Theta.max_reuse_iterations`).
        """
        self.state.set_permeability(permeability, triangle_permeability=triangle_permeability)

    def mix(self, nodes) -> float:
        """Mix the fluid of the free ``nodes`` to one pressure at fixed mass; return it [Pa].

        The fluid of a cavity that the mesh does not resolve (a blasthole whose void is shared
        among its wall nodes) is one body: its nodes take the density ``sum V r / sum V``, so
        the stored mass is unchanged to round-off.
        """
        state = self.state
        nodes = np.asarray(nodes, dtype=np.int64)
        if nodes.size == 0 or np.any(state.roles[nodes] != 1):
            raise ValueError("mix needs at least one node, all of them free")
        vol = state.volume[nodes]
        r = self.fluid.relative_density(state.pressure[nodes])
        p = float(self.fluid.pressure_at(np.sum(vol * r) / np.sum(vol)))
        pressure = state.pressure.copy()
        pressure[nodes] = p
        state.pressure = pressure
        return p

    def set_pore_volume(self, pore_volume) -> None:
        """Change the nodal pore volume [m^3] at fixed fluid mass (undrained response).

        The coupling's volume-change source: each free node keeps its mass ``rho V`` and its
        pressure follows from ``rho' = rho V / V'`` (``dp = -B dV / V`` to first order). The
        implicit scheme keeps its factorisation as a preconditioner.

        Raises
        ------
        FlowStateError
            If a node's pressure would leave the fluid's range (nothing changes then).
        """
        self.state.set_pore_volume(pore_volume)

    def move(
        self,
        mesh: TriangleMesh,
        pore_volume,
        permeability=None,
        *,
        triangle_permeability=None,
        keep_conductances: bool = False,
    ) -> None:
        """Move the nodes: the same triangles on new positions (``mesh = flow.mesh.moved(x)``).

        What the coupling does every coupling step. Conductances follow the new geometry with
        the permeability of each triangle side kept, or replaced when ``permeability`` (per
        side, or scalar) or ``triangle_permeability`` is given; with ``keep_conductances``
        (no permeability given) they stay those of the previous geometry, for a motion too
        small to change them (the caller's tolerance). The new ``pore_volume``
        [m^3] is applied at fixed fluid mass per node, as `set_pore_volume`. Vectorised and
        numba work only; the implicit scheme (liquid and gas) keeps its factorisation as a
        preconditioner while it converges within `Theta.max_reuse_iterations`.

        Raises
        ------
        ValueError
            ``mesh`` has other triangles (use `remesh`), or an invalid volume or permeability.
        FlowStateError
            If a node's pressure would leave the fluid's range (nothing changes then).
        """
        self.state.move(
            mesh,
            pore_volume,
            permeability,
            triangle_permeability=triangle_permeability,
            keep_conductances=keep_conductances,
        )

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
    ) -> TransferReport:
        """Move the flow onto a new triangulation of the same nodes, conserving fluid mass.

        The fluid mass of each old dual cell is shared among the new cells by area of overlap;
        what no new cell covers stays with its own node (nodes persist); a node that leaves
        the mesh hands its mass to the new cells over its old cell, else to its old
        neighbours still in the mesh, else it is booked as removed (`fluid.transfer`). The
        new pressure follows from the new mass and ``pore_volume`` [m^3] by the equation of
        state. The mass ledger continues: before and after agree to round-off (mass exchanged with
        prescribed-pressure cells is booked as outflow). The factorisation and the pattern
        are rebuilt at the next implicit step.

        Parameters
        ----------
        mesh : TriangleMesh
            The new mesh, same number of nodes (e.g. ``delaunay_mesh`` of the current
            positions).
        pore_volume : array_like, shape (n_nodes,)
            New nodal pore volume [m^3].
        permeability, triangle_permeability
            Permeability of the new sides [m^2] (required: the sides changed).
        pressure_bcs, inflow_bcs : sequence, optional
            New boundary conditions; default: keep the current ones (their nodes must be in
            the new mesh).
        new_pore_space : {"fill", "empty"}
            The part of a new cell that no old cell covered (pore space joining the flow
            domain): ``"fill"`` (default) fills it with fluid at the node's pressure before
            the remesh and books the mass as added (``MassBalance.removed`` negative);
            ``"empty"`` leaves it empty (strict conservation; a node whose whole cell is new
            is then refused).

        Returns
        -------
        fluid.transfer.TransferReport
        """
        return self.state.remesh(
            mesh,
            pore_volume,
            permeability,
            triangle_permeability=triangle_permeability,
            pressure_bcs=pressure_bcs,
            inflow_bcs=inflow_bcs,
            new_pore_space=new_pore_space,
        )

    # ----------------------------------------------------------------- time step
    def stable_time_step(self, method: str = "gershgorin") -> float:
        """Explicit (forward Euler) stable step at the current state [s].

        Parameters
        ----------
        method : {"gershgorin", "spectral"}
            ``"gershgorin"`` (default, docs/design.md, fluid): ``min_a 2 S_a / R_a`` over free
            nodes, a guaranteed bound (see `fluid._kernels.gershgorin_steps`); for the liquid
            ``min_a V_a / (B sum_b |C_ab|)``. It is conservative by the shape of the top mode:
            25 % on a triangular lattice, about 30-40 % on packings. ``"spectral"``:
            ``2 / lambda`` with ``lambda`` the Lanczos (``eigsh``) estimate of the largest
            eigenvalue of ``S^-1/2 K_ff S^-1/2`` plus its residual norm (an upper bound of the
            eigenvalue found), with ``K`` linearised at the current state for a gas (side
            densities frozen). Sharp to the Lanczos tolerance; cached for a liquid while
            permeability and pore volume are unchanged.

        Returns ``inf`` when no free node has a flow.
        """
        with _kernels.serial_below(self.state.mesh.n_nodes):
            return stable_time_step(self.state, self._solver, method)

    def advance(self, dt: float, report_substeps: bool = False) -> StepReport:
        """Advance the pressure by ``dt`` [s] with the scheme, sub-cycling as it requires.

        Parameters
        ----------
        dt : float
            Step [s], > 0 (a coupling step).
        report_substeps : bool
            Record the mass balance after every substep in the report.

        Raises
        ------
        ValueError
            ``dt`` invalid; above the explicit stable limit with ``subcycle=False``; more
            substeps than the scheme's ``max_substeps``; a substep too short for the float
            time; a boundary value the fluid cannot have.
        FlowStateError
            A node's pressure left the fluid's range (liquid at or below ``p_ref - B``, gas at
            or below 0, or not finite).

        When it raises, the state (pressure, time, books) is what it was before the call.
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
        check_substep(self.state.time, dt, "dt")
        solver = self._solver
        fact0, iter0 = solver.factorizations, solver.iterations
        records = []
        state = self.state

        def record():
            if report_substeps:
                records.append(state.balance())

        snapshot = state.snapshot()
        try:
            if not self.inflow_bcs and not state.operator.conducts:
                # nothing can flow (a dry rock under a blast): the pressures stay, the
                # prescribed ones take their new values, no scheme and no solve
                p_new = state.pressure.copy()
                state.finish_substep(state.time + dt, p_new, 0.0, 0.0, 0.0)
                record()
                substeps, newton = 1, 0
            else:
                with _kernels.serial_below(state.mesh.n_nodes):
                    substeps, newton = self._scheme._advance(state, solver, dt, record)
        except BaseException:
            state.restore(snapshot)
            raise
        return StepReport(
            time=state.time,
            dt=float(dt),
            substeps=substeps,
            balance=state.balance(),
            factorizations=solver.factorizations - fact0,
            newton_iterations=newton,
            substep_balances=tuple(records),
            solver_iterations=solver.iterations - iter0,
        )


def steady_pressure(
    operator: FlowOperator, pressure_bcs, inflow_bcs=(), time: float = 0.0
) -> np.ndarray:
    """Steady pressure ``K p = q`` with prescribed pressures and inflows (sparse direct solve).

    Parameters
    ----------
    operator : FlowOperator
        Conductances [m^3/(Pa s)] (mobility, thickness included).
    pressure_bcs : sequence of PressureBC
        At least one node of every connected part of the mesh must be prescribed.
    inflow_bcs : sequence of InflowBC
        Inflow [m^3/s] into free nodes.
    time : float
        Time at which the conditions are evaluated [s].

    Returns
    -------
    ndarray, shape (n_nodes,)
        Pressure [Pa]; ``nan`` on nodes in no triangle.
    """
    mesh = operator.mesh
    n = mesh.n_nodes
    state = np.where(mesh.node_in_mesh, FREE, 0).astype(np.int8)
    p = np.full(n, np.nan)
    if not pressure_bcs:
        raise ValueError(
            "steady_pressure needs at least one PressureBC (the no-flow problem is singular)"
        )
    inside = mesh.node_in_mesh
    for bc in pressure_bcs:
        _check_nodes("PressureBC.nodes", bc.nodes, n, inside)
        state[bc.nodes] = PRESCRIBED
        p[bc.nodes] = bc.value(time)
    q = np.zeros(n)
    for bc in inflow_bcs:
        _check_nodes("InflowBC.nodes", bc.nodes, n, inside)
        if np.any(state[bc.nodes] != FREE):
            raise ValueError("InflowBC.nodes must be free nodes (in the mesh, no PressureBC)")
        q[bc.nodes] += bc.total(time) * bc.weights
    k = operator.matrix()
    graph = sp.csr_matrix(
        (np.ones(operator.neighbours.size), operator.neighbours, operator.indptr), shape=(n, n)
    )
    ncomp, label = connected_components(graph, directed=False)
    held = np.zeros(ncomp, dtype=bool)
    held[label[state == PRESCRIBED]] = True
    if np.any(~held[label[state == FREE]]):
        raise ValueError(
            "every connected part of the mesh needs a PressureBC node for a steady solve"
        )
    f = np.flatnonzero(state == FREE)
    d = np.flatnonzero(state == PRESCRIBED)
    rhs = q[f] - k[f][:, d] @ p[d]
    p[f] = spla.spsolve(k[f][:, f].tocsc(), rhs)
    return p
