"""Transient compressible Darcy flow on a `TriangleMesh`: state, schemes, mass bookkeeping.

`DarcyFlow` holds the nodal pressure and advances it with one of the schemes of
`fluid.schemes`. Fluid content is kept in mass form (docs/fluid.md): node ``a`` holds
``rho_ref V_a r(p_a)`` with ``r = rho / rho_ref``; flows between nodes move mass; pressure
follows from the equation of state. ``Q`` is always the net OUTflow.

Node roles: *free* (pressure evolves), *prescribed* (a `PressureBC`), *inactive* (in no
triangle: pressure frozen, no flow). The balance is taken over the free nodes:
``stored + outflow = initial + inflow``, with ``outflow`` the net mass leaving through
prescribed-pressure nodes and ``inflow`` the prescribed inflow (`InflowBC`).

`steady_pressure` solves the steady problem ``K p = q`` with the same boundary conditions.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from particle_lattice.geometry.mesh import TriangleMesh

from . import _kernels
from .boundary import InflowBC, PressureBC
from .operator import FlowOperator, flow_operator
from .schemes import Diagonal, Explicit, Theta
from .storage import IdealGas, Liquid
from .storage import pore_volume as lumped_pore_volume

__all__ = ["DarcyFlow", "MassBalance", "StepReport", "steady_pressure"]

FREE, PRESCRIBED = 1, 2


def _serial_if_small(method):
    """Run a kernel-calling method on one thread for small meshes (`_kernels.serial_below`)."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with _kernels.serial_below(self.mesh.n_nodes):
            return method(self, *args, **kwargs)

    return wrapper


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
    error : float
        ``stored + outflow - initial - inflow`` [kg].
    relative_error : float
        ``|error|`` over the largest of the mass change, inflow and outflow.
    """

    time: float
    initial: float
    stored: float
    inflow: float
    outflow: float
    error: float
    relative_error: float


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
    """

    time: float
    dt: float
    substeps: int
    balance: MassBalance
    factorizations: int = 0
    newton_iterations: int = 0
    substep_balances: tuple = ()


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
    inflow_bcs : sequence of InflowBC
    scheme : Explicit, Diagonal or Theta
    time : float
        Initial time [s].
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
        self.mesh = mesh
        self.fluid = fluid
        self.scheme = Explicit() if scheme is None else scheme
        if not isinstance(self.scheme, Explicit | Diagonal | Theta):
            raise ValueError(f"scheme must be Explicit, Diagonal or Theta, got {self.scheme!r}")
        if not np.isfinite(time):
            raise ValueError(f"time must be finite [s], got {time!r}")
        self.time = float(time)
        self.thickness = float(thickness)
        self.operator = self._build_operator(permeability, triangle_permeability)
        n = mesh.n_nodes
        if (porosity is None) == (pore_volume is None):
            raise ValueError("give exactly one of porosity and pore_volume")
        if porosity is not None:
            vol = lumped_pore_volume(mesh, porosity, self.thickness)
        else:
            vol = self._check_volume(pore_volume)
        self.pressure_bcs = tuple(pressure_bcs)
        self.inflow_bcs = tuple(inflow_bcs)
        for bc in self.pressure_bcs:
            if not isinstance(bc, PressureBC):
                raise ValueError(f"pressure_bcs must hold PressureBC, got {type(bc).__name__}")
            _check_nodes("PressureBC.nodes", bc.nodes, n)
        state = np.where(mesh.node_in_mesh, FREE, 0).astype(np.int8)
        for bc in self.pressure_bcs:
            state[bc.nodes] = PRESCRIBED
        for bc in self.inflow_bcs:
            if not isinstance(bc, InflowBC):
                raise ValueError(f"inflow_bcs must hold InflowBC, got {type(bc).__name__}")
            _check_nodes("InflowBC.nodes", bc.nodes, n)
            if np.any(state[bc.nodes] != FREE):
                raise ValueError("InflowBC.nodes must be free nodes (in the mesh, no PressureBC)")
        self._state = state
        self._free = np.flatnonzero(state == FREE)
        self._volume = vol
        p = np.asarray(pressure, dtype=np.float64)
        p = np.full(n, float(p)) if p.ndim == 0 else p.copy()
        if p.shape != (n,):
            raise ValueError(f"pressure must be a scalar or have shape ({n},), got {p.shape}")
        self._pressure = p
        self._apply_pressure_bcs(self.time)
        self.fluid.check_pressure("pressure", self._pressure[state > 0])
        self._eos = fluid._eos
        self._version = 0  # any change of permeability or pore volume
        self._permeability_version = 0
        self._lu_storage = None
        self._refinements = 0
        self._lu = None
        self._lu_key = None
        self._factorizations = 0
        self._pattern = None
        self._last_matrix = None
        self._lu_matrix = None
        self._spectral_key = None
        self._spectral_value = math.inf
        self._initial = self._content()
        self._inflow = 0.0
        self._outflow = 0.0

    # ----------------------------------------------------------------- state access
    @property
    def pressure(self) -> np.ndarray:
        """Nodal pressure [Pa], shape (n_nodes,) (read-only view)."""
        v = self._pressure.view()
        v.flags.writeable = False
        return v

    @property
    def pore_volume(self) -> np.ndarray:
        """Nodal pore volume [m^3] (read-only view)."""
        v = self._volume.view()
        v.flags.writeable = False
        return v

    @property
    def node_roles(self) -> np.ndarray:
        """Per node: 0 inactive (in no triangle), 1 free, 2 prescribed pressure (int8 copy)."""
        return self._state.copy()

    def system_matrix(self, dt: float, theta: float = 1.0) -> sp.csr_matrix:
        """The liquid's implicit matrix ``S/dt + theta K_ff`` on the free nodes [m^3/(Pa s)].

        ``S = V / B`` [m^3/Pa]; rows and columns follow `free_nodes`. This is the matrix that
        `Theta` factorises (for comparisons with other solvers).
        """
        if self._eos[0] != _kernels.LIQUID:
            raise ValueError("system_matrix is defined for a Liquid (a gas needs its Jacobian)")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
        if not (0.5 <= theta <= 1.0):
            raise ValueError(f"theta must be in [0.5, 1], got {theta!r}")
        data = self._matrix_data(theta, dt, self._storage_liquid()[self._free])
        pat = self._pattern
        nf = pat["nf"]
        return sp.csr_matrix((data, pat["ff_indices"], pat["ff_indptr"]), shape=(nf, nf))

    @property
    def free_nodes(self) -> np.ndarray:
        """Indices of the nodes whose pressure evolves."""
        return self._free.copy()

    @property
    def factorizations(self) -> int:
        """Sparse LU factorisations computed so far."""
        return self._factorizations

    def balance(self) -> MassBalance:
        """Mass bookkeeping now [kg]."""
        return self._balance()

    def set_permeability(self, permeability=None, *, triangle_permeability=None) -> None:
        """Replace the permeability [m^2] (e.g. broken bonds); invalidates the factorisation."""
        self.operator = self._build_operator(permeability, triangle_permeability)
        self._version += 1
        self._permeability_version += 1

    def set_pore_volume(self, pore_volume) -> None:
        """Change the nodal pore volume [m^3] at fixed fluid mass (undrained response).

        The coupling's volume-change source: each free node keeps its mass ``rho V`` and its
        pressure follows from ``rho' = rho V / V'`` (``dp = -B dV / V`` to first order). The
        implicit liquid scheme keeps its factorisation: the changed storage is taken up by
        iterative refinement preconditioned with it (refactorised only if a node's storage
        changed by more than 10 % or the refinement stalls).
        """
        vol = self._check_volume(pore_volume)
        kind, bulk, pref, gamma = self._eos
        f = self._free
        p = self._pressure
        if kind == _kernels.LIQUID:
            excess = (p[f] - pref) / bulk  # r - 1
            new_excess = (self._volume[f] - vol[f]) / vol[f] + self._volume[f] / vol[f] * excess
            p[f] = pref + bulk * new_excess
        else:
            r = self.fluid.relative_density(p[f]) * self._volume[f] / vol[f]
            p[f] = self.fluid.pressure_at(r)
        self._volume = vol
        self._version += 1

    # ----------------------------------------------------------------- time step
    @_serial_if_small
    def stable_time_step(self, method: str = "gershgorin") -> float:
        """Explicit (forward Euler) stable step at the current state [s].

        Parameters
        ----------
        method : {"gershgorin", "spectral"}
            ``"gershgorin"`` (default, docs/design.md, fluid): ``min_a 2 S_a / R_a`` over free
            nodes, a guaranteed bound (see `fluid._kernels.gershgorin_steps`); for the liquid
            ``min_a V_a / (B sum_b |C_ab|)``. It is conservative by the shape of the top mode: 25 %
            on a triangular lattice, about 30-40 % on packings. ``"spectral"``: ``2 / lambda`` with
            ``lambda`` the Lanczos (``eigsh``) estimate of the largest eigenvalue of ``S^-1/2 K_ff
            S^-1/2`` plus its residual norm (an upper bound of the eigenvalue found), with ``K``
            linearised at the current state for a gas (side densities frozen). Sharp to the Lanczos
            tolerance; cached for a liquid while permeability and pore volume are unchanged.

        Returns ``inf`` when no free node has a flow.
        """
        if method == "spectral":
            return self._spectral_step()
        if method != "gershgorin":
            raise ValueError(f"method must be 'gershgorin' or 'spectral', got {method!r}")
        out = np.empty(self.mesh.n_nodes)
        op = self.operator
        _kernels.gershgorin_steps(
            op.indptr,
            op.neighbours,
            op.conductance,
            self._pressure,
            self._volume,
            self._state,
            *self._eos,
            out,
        )
        return float(out.min()) if out.size else math.inf

    def _spectral_step(self) -> float:
        kind = self._eos[0]
        key = ("spectral", self._version)
        if kind == _kernels.LIQUID and self._spectral_key == key:
            return self._spectral_value
        f = self._free
        if f.size == 0:
            return math.inf
        op = self.operator
        if kind == _kernels.LIQUID:
            cond = op.conductance
            storage = self._volume[f] / self.fluid.bulk_modulus
        else:
            r = self.fluid.relative_density(self._pressure)
            rows = np.repeat(np.arange(self.mesh.n_nodes), np.diff(op.indptr))
            cond = op.conductance * 0.5 * (r[rows] + r[op.neighbours])
            storage = self._volume[f] * r[f] / (self.fluid.gamma * self._pressure[f])
        n = self.mesh.n_nodes
        rows = np.repeat(np.arange(n), np.diff(op.indptr))
        k = sp.csr_matrix((-cond, op.neighbours, op.indptr), shape=(n, n))
        k = k + sp.diags(np.bincount(rows, weights=cond, minlength=n))
        scale = sp.diags(1.0 / np.sqrt(storage))
        a = (scale @ k.tocsr()[f][:, f] @ scale).tocsr()
        if f.size <= 64:
            lam = float(np.linalg.eigvalsh(a.toarray()).max())
        else:
            theta, vec = spla.eigsh(a, k=1, which="LA", tol=1e-10)
            v = vec[:, 0]
            lam = float(theta[0] + np.linalg.norm(a @ v - theta[0] * v))
        value = 2.0 / lam if lam > 0 else math.inf
        if kind == _kernels.LIQUID:
            self._spectral_key, self._spectral_value = key, value
        return value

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
            ``dt`` invalid, or above the explicit stable limit with ``subcycle=False``.
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0 [s], got {dt!r}")
        scheme = self.scheme
        fact0 = self._factorizations
        records = []
        newton = 0
        t_end = self.time + dt
        if isinstance(scheme, Explicit) and not scheme.check_limit:
            self._explicit_substep(dt, t_end)
            n_sub = 1
            if report_substeps:
                records.append(self._balance())
        elif isinstance(scheme, Explicit):
            limit = self.stable_time_step(scheme.limit)
            if not scheme.subcycle and dt > scheme.safety * limit:
                raise ValueError(
                    f"time step dt = {dt:.6g} s exceeds the explicit stable limit "
                    f"{scheme.safety:g} x {limit:.6g} s = {scheme.safety * limit:.6g} s; "
                    "use a smaller step, subcycle=True, or an implicit scheme"
                )
            n_sub = 0
            if self._eos[0] == _kernels.LIQUID:
                n = max(1, math.ceil(dt / (scheme.safety * limit) * (1 - 1e-12)))
                for k in range(n):
                    self._explicit_substep(dt / n, t_end if k == n - 1 else None)
                    n_sub += 1
                    if report_substeps:
                        records.append(self._balance())
            else:
                while self.time < t_end:
                    lim = scheme.safety * self.stable_time_step(scheme.limit)
                    remaining = t_end - self.time
                    last = remaining <= lim * (1 + 1e-12)
                    h = remaining if last else min(lim, 0.5 * remaining)
                    self._explicit_substep(h, t_end if last else None)
                    n_sub += 1
                    if report_substeps:
                        records.append(self._balance())
        else:
            n_sub = (
                1
                if scheme.max_step is None
                else max(1, math.ceil(dt / scheme.max_step * (1 - 1e-12)))
            )
            for k in range(n_sub):
                t_new = t_end if k == n_sub - 1 else None
                if isinstance(scheme, Diagonal):
                    self._diagonal_substep(dt / n_sub, t_new)
                else:
                    newton += self._theta_substep(dt / n_sub, t_new)
                if report_substeps:
                    records.append(self._balance())
        return StepReport(
            time=self.time,
            dt=float(dt),
            substeps=n_sub,
            balance=self._balance(),
            factorizations=self._factorizations - fact0,
            newton_iterations=newton,
            substep_balances=tuple(records),
        )

    # ----------------------------------------------------------------- schemes
    def _explicit_substep(self, h: float, t_new: float | None) -> None:
        self._pointwise_substep(h, t_new, diagonal=False)

    def _diagonal_substep(self, h: float, t_new: float | None) -> None:
        self._pointwise_substep(h, t_new, diagonal=True)

    @_serial_if_small
    def _pointwise_substep(self, h: float, t_new: float | None, diagonal: bool) -> None:
        """One explicit (inflow at t) or diagonal (own node implicit, inflow at t + h) substep."""
        op = self.operator
        kind, bulk, pref, gamma = self._eos
        p_new = np.empty_like(self._pressure)
        d_in = np.empty_like(self._pressure)
        q = self._inflow_vector(self.time + h if diagonal else self.time)
        if kind == _kernels.LIQUID:
            liquid = _kernels.diagonal_liquid if diagonal else _kernels.explicit_liquid
            liquid(
                op.indptr, op.neighbours, op.conductance, self._pressure,
                self._storage_liquid(), q, self._state, h, p_new, d_in,
            )  # fmt: skip
        else:
            r = np.empty_like(self._pressure)
            _kernels.fill_rel_density(self._pressure, *self._eos, r)
            args = (op.indptr, op.neighbours, op.conductance, self._pressure, r, self._volume,
                    q, self._state, bulk, pref, gamma, h)  # fmt: skip
            if diagonal:
                _kernels.diagonal_gas(*args, self.scheme.tol, p_new, d_in)
            else:
                _kernels.explicit_gas(*args, p_new, d_in)
            if not np.all(np.isfinite(p_new[self._free])):
                what = "a node's Newton solve failed" if diagonal else "emptied a node (mass <= 0)"
                name = "diagonal" if diagonal else "explicit"
                raise RuntimeError(f"{name} gas step h = {h:.6g} s: {what}")
        t1 = self.time + h if t_new is None else t_new
        self._finish_substep(t1, p_new, h * float(np.sum(d_in)), h * float(np.sum(q)))

    @_serial_if_small
    def _theta_substep(self, h: float, t_new: float | None) -> int:
        theta = self.scheme.theta
        t0 = self.time
        t1 = t0 + h if t_new is None else t_new
        p_old = self._pressure
        p_new = p_old.copy()
        self._apply_pressure_bcs(t1, p_new)
        q_bar = theta * self._inflow_vector(t1) + (1 - theta) * self._inflow_vector(t0)
        f = self._free
        kind, bulk, pref, gamma = self._eos
        if kind == _kernels.LIQUID:
            storage = self._storage_liquid()[f]
            q_old = self.operator.outflow(p_old)
            # (S/h + theta K_ff) p'_f = S/h p_f - (1-theta) (K p)_f - theta K_fd p'_d + q
            p_d = p_new.copy()
            p_d[f] = 0.0
            rhs = (
                storage / h * p_old[f]
                - (1 - theta) * q_old[f]
                - theta * self.operator.outflow(p_d)[f]
            )
            rhs += q_bar[f]
            x = self._solve_liquid(h, theta, storage, rhs)
            p_new[f] = x
            q_new = self.operator.outflow(p_new)
            d_in = -h * (theta * np.sum(q_new[f]) + (1 - theta) * np.sum(q_old[f]))
            iterations = 0
        else:
            return self._theta_gas_substep(h, t1, 0)
        self._finish_substep(t1, p_new, d_in, h * float(np.sum(q_bar)), apply_bcs=False)
        return iterations

    def _solve_liquid(self, h, theta, storage, rhs):
        """Solve ``(S/h + theta K_ff) x = rhs`` reusing the factorisation where it can."""
        key = ("liquid", h, theta, self._permeability_version)
        fresh = self._lu_key != key or np.max(np.abs(storage / self._lu_storage - 1)) > 0.1
        if fresh:
            self._lu = self._factorize(self._matrix_data(theta, h, storage))
            self._lu_matrix = self._last_matrix
            self._lu_key = key
            self._lu_storage = storage.copy()
        shift = (storage - self._lu_storage) / h  # zero unless the pore volume changed
        x = self._lu.solve(rhs)
        target = 1e-13 * np.max(np.abs(rhs))
        previous = np.inf
        for _ in range(30):
            residual = rhs - self._lu_matrix @ x - shift * x
            norm = np.max(np.abs(residual))
            if norm <= target:
                return x
            if norm > 0.5 * previous:  # stalled at the round-off floor of this system
                break
            previous = norm
            self._refinements += 1
            x = x + self._lu.solve(residual)
        if fresh or np.max(np.abs(shift * x)) <= 1e-3 * np.max(np.abs(rhs)):
            return x
        self._lu_key = None  # the old factorisation is too far off: start afresh
        return self._solve_liquid(h, theta, storage, rhs)

    def _theta_gas_substep(self, h: float, t1: float, depth: int) -> int:
        """Theta step of the gas; a Newton failure splits the substep in two (at most 12 deep)."""
        result = self._gas_newton(h, t1)
        if result is None:
            if depth >= 12:
                raise RuntimeError(
                    f"Newton did not converge even after splitting the step to h = {h:.6g} s"
                )
            t_mid = self.time + 0.5 * h
            iterations = self._theta_gas_substep(0.5 * h, t_mid, depth + 1)
            return iterations + self._theta_gas_substep(0.5 * h, t1, depth + 1)
        p_new, d_in, inflow, iterations = result
        self._finish_substep(t1, p_new, d_in, inflow, apply_bcs=False)
        return iterations

    def _gas_newton(self, h: float, t1: float):
        """Newton with backtracking on the residual norm for one theta step of the gas.

        Returns ``(p_new, dirichlet_inflow, inflow, iterations)`` or None if it fails.
        """
        theta = self.scheme.theta
        gamma = self._eos[3]
        f = self._free
        vol = self._volume[f]
        p_old = self._pressure
        p_new = p_old.copy()
        self._apply_pressure_bcs(t1, p_new)
        q_bar = theta * self._inflow_vector(t1) + (1 - theta) * self._inflow_vector(self.time)
        r_old = self.fluid.relative_density(p_old)
        f_old = self._mass_outflow(p_old, r_old)
        fixed = h * ((1 - theta) * f_old[f] - q_bar[f]) - vol * r_old[f]

        def residual(p):
            r = self.fluid.relative_density(p)
            out = self._mass_outflow(p, r)
            return vol * r[f] + h * theta * out[f] + fixed, r, out

        res, r_new, f_new = residual(p_new)
        norm = np.linalg.norm(res)
        for iterations in range(1, self.scheme.max_newton + 1):
            dr = r_new / (gamma * p_new)
            data = self._gas_jacobian_data(theta, h, p_new, r_new, dr, self._volume)
            delta = self._factorize(data).solve(-res)
            x = p_new[f]
            shrink = delta < -0.9 * x  # keep every iterate above a tenth of the current one
            alpha = (
                min(1.0, float(np.min(0.9 * x[shrink] / -delta[shrink]))) if shrink.any() else 1.0
            )
            for _ in range(40):
                trial = p_new.copy()
                trial[f] = x + alpha * delta
                res_t, r_t, f_t = residual(trial)
                norm_t = np.linalg.norm(res_t)
                if norm_t <= (1 - 1e-4 * alpha) * norm or norm_t == 0.0:
                    break
                alpha *= 0.5
            else:
                return None
            p_new, res, r_new, f_new, norm = trial, res_t, r_t, f_t, norm_t
            step = np.max(np.abs(alpha * delta) / x)
            floor = 1e-14 * float(np.max(vol * r_new[f]))
            if step <= self.scheme.newton_tol or np.max(np.abs(res)) <= floor:
                d_in = -h * (theta * np.sum(f_new[f]) + (1 - theta) * np.sum(f_old[f]))
                return p_new, d_in, h * float(np.sum(q_bar)), iterations
        return None

    def _finish_substep(self, t_new, p_new, dirichlet_in, inflow, apply_bcs=True):
        self.time = t_new
        if apply_bcs:
            self._apply_pressure_bcs(self.time, p_new)
        self._pressure = p_new
        rho = self.fluid.density
        self._outflow -= rho * float(dirichlet_in)
        self._inflow += rho * float(inflow)

    # ----------------------------------------------------------------- helpers
    def _build_operator(self, permeability, triangle_permeability) -> FlowOperator:
        mu = self.fluid.viscosity
        if (permeability is None) == (triangle_permeability is None):
            raise ValueError("give exactly one of permeability and triangle_permeability")
        try:
            if permeability is not None:
                return flow_operator(
                    self.mesh, side_mobility=np.asarray(permeability) / mu, thickness=self.thickness
                )
            return flow_operator(
                self.mesh,
                triangle_mobility=np.asarray(triangle_permeability) / mu,
                thickness=self.thickness,
            )
        except ValueError as exc:
            raise ValueError(str(exc).replace("mobility", "permeability * (1/mu)")) from None

    def _check_volume(self, pore_volume) -> np.ndarray:
        v = np.array(pore_volume, dtype=np.float64)
        n = self.mesh.n_nodes
        if v.shape != (n,):
            raise ValueError(f"pore_volume must have shape ({n},), got {v.shape}")
        inside = self.mesh.node_in_mesh
        if not np.all(np.isfinite(v)) or np.any(v[inside] <= 0) or np.any(v < 0):
            raise ValueError(
                f"pore_volume must be finite, > 0 on mesh nodes [m^3], got min {v[inside].min()!r}"
            )
        return v

    def _apply_pressure_bcs(self, t, p=None):
        p = self._pressure if p is None else p
        for bc in self.pressure_bcs:
            p[bc.nodes] = bc.value(t)

    def _inflow_vector(self, t) -> np.ndarray:
        q = np.zeros(self.mesh.n_nodes)
        for bc in self.inflow_bcs:
            q[bc.nodes] += bc.total(t) * bc.weights
        return q

    def _storage_liquid(self) -> np.ndarray:
        """``S = V / B`` [m^3/Pa]."""
        return self._volume / self.fluid.bulk_modulus

    def _mass_outflow(self, p, r) -> np.ndarray:
        op = self.operator
        out = np.empty_like(p)
        d_in = np.empty_like(p)
        _kernels.mass_outflow(
            op.indptr, op.neighbours, op.conductance, p, r, self._eos[0], self._state, out, d_in
        )
        return out

    def _content(self) -> tuple[float, float]:
        """(sum of V, sum of V (r - 1)) over free nodes [m^3]: reference volume of fluid."""
        f = self._free
        kind, bulk, pref, _ = self._eos
        if kind == _kernels.LIQUID:
            excess = (self._pressure[f] - pref) / bulk
        else:
            excess = self.fluid.relative_density(self._pressure[f]) - 1.0
        v = self._volume[f]
        return float(np.sum(v)), float(np.sum(v * excess))

    def _balance(self) -> MassBalance:
        rho = self.fluid.density
        base0, excess0 = self._initial
        base, excess = self._content()
        change = rho * ((base - base0) + (excess - excess0))
        error = change + self._outflow - self._inflow
        scale = max(
            rho * abs(base - base0),
            rho * abs(excess - excess0),
            abs(self._inflow),
            abs(self._outflow),
            1e-300,
        )
        return MassBalance(
            time=self.time,
            initial=rho * (base0 + excess0),
            stored=rho * (base + excess),
            inflow=self._inflow,
            outflow=self._outflow,
            error=error,
            relative_error=abs(error) / scale,
        )

    # sparse pattern of the operator plus diagonal, restricted to the free nodes
    def _ensure_pattern(self):
        if self._pattern is not None:
            return self._pattern
        op = self.operator
        n = self.mesh.n_nodes
        rows_off = np.repeat(np.arange(n, dtype=np.int64), np.diff(op.indptr))
        rows = np.concatenate([rows_off, np.arange(n, dtype=np.int64)])
        cols = np.concatenate([op.neighbours, np.arange(n, dtype=np.int64)])
        order = np.lexsort((cols, rows))
        pos = np.empty_like(order)
        pos[order] = np.arange(order.size)
        off_pos, diag_pos = pos[: rows_off.size], pos[rows_off.size :]
        rows_s, cols_s = rows[order], cols[order]
        is_free = self._state == FREE
        keep = is_free[rows_s] & is_free[cols_s]
        local = np.full(n, -1, dtype=np.int64)
        local[self._free] = np.arange(self._free.size)
        nf = self._free.size
        ff_indptr = np.zeros(nf + 1, dtype=np.int64)
        np.cumsum(np.bincount(local[rows_s[keep]], minlength=nf), out=ff_indptr[1:])
        self._pattern = {
            "off_pos": off_pos,
            "diag_pos": diag_pos,
            "keep": keep,
            "nnz": order.size,
            "ff_indices": local[cols_s[keep]],
            "ff_indptr": ff_indptr,
            "nf": nf,
        }
        return self._pattern

    def _matrix_data(self, theta, h, storage):
        """Data of ``S/h + theta K`` on the free-free block (liquid)."""
        pat = self._ensure_pattern()
        op = self.operator
        data = np.zeros(pat["nnz"])
        data[pat["off_pos"]] = -theta * op.conductance
        rows_off = np.repeat(np.arange(self.mesh.n_nodes), np.diff(op.indptr))
        diag = np.bincount(rows_off, weights=op.conductance, minlength=self.mesh.n_nodes)
        data[pat["diag_pos"]] = theta * diag
        data = data[pat["keep"]]
        self._add_free_diagonal(data, storage / h)
        return data

    def _gas_jacobian_data(self, theta, h, p, r, dr, vol):
        pat = self._ensure_pattern()
        op = self.operator
        full = np.empty(pat["nnz"])
        _kernels.gas_jacobian(
            op.indptr, op.neighbours, op.conductance, pat["diag_pos"], p, r, dr, full
        )
        data = theta * h * full[pat["keep"]]
        f = self._free
        self._add_free_diagonal(data, vol[f] * dr[f])
        return data

    def _add_free_diagonal(self, data, values):
        pat = self._pattern
        nf = pat["nf"]
        ind, ptr = pat["ff_indices"], pat["ff_indptr"]
        rows = np.repeat(np.arange(nf), np.diff(ptr))
        dpos = np.flatnonzero(ind == rows)
        data[dpos] += values

    def _factorize(self, data):
        pat = self._pattern
        nf = pat["nf"]
        a = sp.csr_matrix((data, pat["ff_indices"], pat["ff_indptr"]), shape=(nf, nf))
        self._last_matrix = a
        self._factorizations += 1
        return spla.splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A")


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
    for bc in pressure_bcs:
        _check_nodes("PressureBC.nodes", bc.nodes, n)
        state[bc.nodes] = PRESCRIBED
        p[bc.nodes] = bc.value(time)
    q = np.zeros(n)
    for bc in inflow_bcs:
        _check_nodes("InflowBC.nodes", bc.nodes, n)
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


def _check_nodes(name, nodes, n):
    if nodes.min() < 0 or nodes.max() >= n:
        raise ValueError(f"{name} must be in [0, {n}), got [{nodes.min()}, {nodes.max()}]")
