"""Time-stepping schemes of `DarcyFlow`: explicit, the seed's diagonal scheme, implicit theta.

A scheme is a small frozen description that also carries out its own substeps on a
`fluid.state.FlowState` (``scheme._advance(state, solver, dt, record)``): `DarcyFlow.advance`
validates the step, keeps a snapshot to restore on failure, and hands over. All three move fluid
mass between nodes with the flow operator (docs/design.md, fluid) and get the pressure back from
the equation of state.

- `Explicit`: forward Euler, conditionally stable. The stable step comes from Gershgorin's
  theorem per node (`stable_time_step`); a requested step above it is sub-cycled into equal
  substeps (``subcycle=True``) or refused with a ValueError naming both steps. Mass balance to
  round-off.
- `Diagonal`: the seed's scheme: each node's own pressure implicit, its neighbours frozen at
  the old values. Unconditionally bounded where all conductances are >= 0, first order, and
  not conservative (the two ends of a side see different flows): its balance defect is
  reported, not hidden.
- `Theta`: ``theta = 1`` backward Euler, ``theta = 1/2`` Crank-Nicolson, with a sparse LU
  factorisation reused while it serves (`fluid._solver`): as a preconditioner of conjugate
  gradients for the liquid's changed matrix and for each Newton system of a gas (the symmetric
  factor of its Newton matrix, on the nodes the gas reaches). Balance to solver tolerance.

No endless loops. Every scheme counts its substeps before it starts and refuses a call that
would take more than ``max_substeps`` (default `MAX_SUBSTEPS`), naming the count and the way
out (the implicit scheme, or a larger ``max_step``); a gas's explicit sub-cycling, whose limit is
re-evaluated every substep, is also stopped at the bound. A substep shorter than
`MIN_STEP_SPACINGS` float spacings of the current time is refused (``t + h`` would round to
``t``). After every substep the pressure of each free node is checked (finite; above
``p_ref - B`` for a liquid, above 0 for a gas) and every prescribed value when it is applied,
with the node, value and time in the message (`fluid.state.FlowStateError`, ValueError).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _gas_newton, _kernels

__all__ = [
    "BACKWARD_EULER",
    "CRANK_NICOLSON",
    "MAX_SUBSTEPS",
    "MIN_STEP_SPACINGS",
    "NEWTON_FORCING",
    "NEWTON_FORCING_MAX",
    "Diagonal",
    "Explicit",
    "Theta",
    "stable_time_step",
]

#: Gas Newton: each linear system ``J d = -R`` solved with a reused factorisation stops when
#: ``||J d + R||_2 <= eta ||R||_2`` (inexact Newton; the stopping test of the Newton iteration
#: itself is unchanged). ``eta`` follows Eisenstat and Walker's second choice,
#: ``eta_k = 0.9 (||R_k|| / ||R_k-1||)^2``, kept in [`NEWTON_FORCING`, `NEWTON_FORCING_MAX`]
#: and starting at the largest: far from the solution a loose solve moves the iterate as far as
#: an exact one, and the forcing tightens as the residual falls (docs/fluid.md). Their
#: safeguard against a sudden tightening, ``max(eta_k, 0.9 eta_k-1^2)`` while ``0.9 eta_k-1^2
#: > 0.1``, never acts below a cap of 0.1 and is left out.
NEWTON_FORCING = 1e-6
NEWTON_FORCING_MAX = 0.1


def next_forcing(norm_new: float, norm_old: float) -> float:
    """The forcing after a Newton step took the residual norm from ``norm_old`` to ``norm_new``.

    Eisenstat and Walker's second choice (see `NEWTON_FORCING`), in [`NEWTON_FORCING`,
    `NEWTON_FORCING_MAX`].
    """
    eta = 0.9 * (norm_new / norm_old) ** 2 if norm_old > 0.0 else NEWTON_FORCING
    return min(NEWTON_FORCING_MAX, max(NEWTON_FORCING, eta))


#: Default bound on the substeps of one `DarcyFlow.advance` call (every scheme).
MAX_SUBSTEPS = 100_000

#: A substep must be at least this many float spacings of the current time
#: (``np.spacing(t)``): shorter, ``t + h`` rounds by more than 1/16 of the step, and below one
#: spacing the time does not advance at all.
MIN_STEP_SPACINGS = 16


def _check_max_substeps(owner, value):
    if int(value) != value or value < 1:
        raise ValueError(f"{owner}.max_substeps must be an integer >= 1, got {value!r}")


def _check_max_step(owner, value):
    if value is not None and not (np.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.max_step must be a finite number > 0 [s] or None, got {value!r}")


def check_substep(t: float, h: float, what: str) -> None:
    """Refuse a substep ``h`` [s] too short to advance the time ``t`` [s] in float64."""
    t, h = float(t), float(h)
    spacing = float(np.spacing(abs(t)))
    if not h >= MIN_STEP_SPACINGS * spacing:
        raise ValueError(
            f"{what} h = {h!r} s is below {MIN_STEP_SPACINGS} float spacings of the time "
            f"t = {t!r} s (spacing {spacing:.3g} s): the time would not advance; use a larger "
            "step or the implicit scheme"
        )


def _refuse_count(name, count, dt, h, bound, advice):
    raise ValueError(
        f"{name}: dt = {dt:.6g} s needs {count:.6g} substeps of {h:.6g} s, more than "
        f"max_substeps = {bound}; {advice}"
    )


def stable_time_step(state, solver, method: str = "gershgorin") -> float:
    """Explicit (forward Euler) stable step at the current state [s].

    ``"gershgorin"``: ``min_a 2 S_a / R_a`` over free nodes, a guaranteed bound (see
    `fluid._kernels.gershgorin_steps`); for the liquid ``min_a V_a / (B sum_b |C_ab|)``.
    ``"spectral"``: ``2 / lambda`` from a Lanczos estimate of the top eigenvalue (see
    `DarcyFlow.stable_time_step`). ``inf`` when no free node has a flow.
    """
    if method == "spectral":
        return solver.spectral_step(state)
    if method != "gershgorin":
        raise ValueError(f"method must be 'gershgorin' or 'spectral', got {method!r}")
    op = state.operator
    kind, bulk = state.eos[0], state.eos[1]
    if kind == _kernels.LIQUID:  # no pressure in the rows: kept with the operator
        return float(_kernels.liquid_stable_step(op.liquid_row_sums, state.volume, state.roles,
                                                 bulk))  # fmt: skip
    out = np.empty(state.mesh.n_nodes)
    _kernels.gershgorin_steps(
        op.indptr,
        op.neighbours,
        op.conductance,
        state.pressure,
        state.volume,
        state.roles,
        *state.eos,
        out,
    )
    return float(out.min()) if out.size else math.inf


@dataclass(frozen=True)
class Explicit:
    """Forward Euler with the Gershgorin stable step.

    Parameters
    ----------
    safety : float
        Fraction of the stable step used per substep, in (0, 1].
    subcycle : bool
        True: a step above ``safety`` times the limit is split into equal substeps; False: it
        raises ValueError.
    check_limit : bool
        False runs every requested step as one substep whatever the limit, and skips the state
        checks (the pressure may leave the fluid's range): for stability studies only
        (`verification.darcy_stability`), an explicit opt-out, never a default.
    limit : {"gershgorin", "spectral"}
        How the stable step is predicted (`DarcyFlow.stable_time_step`): the per-node
        Gershgorin bound (default) or the sharper Lanczos estimate.
    max_substeps : int
        Refuse a call that needs more substeps than this (>= 1), with the count and the advice
        to use the implicit scheme.
    """

    safety: float = 0.9
    subcycle: bool = True
    check_limit: bool = True
    limit: str = "gershgorin"
    max_substeps: int = MAX_SUBSTEPS

    def __post_init__(self):
        if not (np.isfinite(self.safety) and 0 < self.safety <= 1):
            raise ValueError(f"Explicit.safety must be in (0, 1], got {self.safety!r}")
        if self.limit not in ("gershgorin", "spectral"):
            raise ValueError(
                f"Explicit.limit must be 'gershgorin' or 'spectral', got {self.limit!r}"
            )
        _check_max_substeps("Explicit", self.max_substeps)

    def _advance(self, state, solver, dt, record):
        """Carry out ``dt`` [s]; returns ``(substeps, newton_iterations)``."""
        t_end = state.time + dt
        if not self.check_limit:
            _pointwise_substep(state, dt, t_end, diagonal=False, tol=0.0, check=False)
            record()
            return 1, 0
        limit = stable_time_step(state, solver, self.limit)
        allowed = self.safety * limit
        if not self.subcycle and dt > allowed:
            raise ValueError(
                f"time step dt = {dt:.6g} s exceeds the explicit stable limit "
                f"{self.safety:g} x {limit:.6g} s = {allowed:.6g} s; "
                "use a smaller step, subcycle=True, or an implicit scheme"
            )
        if not allowed > 0:
            raise ValueError(
                f"explicit stable limit is {limit!r} s (a node without storage?): "
                "use an implicit scheme"
            )
        estimate = dt / allowed * (1 - 1e-12)
        advice = "use an implicit scheme (BACKWARD_EULER) or a smaller dt"
        if estimate > self.max_substeps:
            _refuse_count("explicit sub-cycling", math.ceil(estimate), dt, allowed,
                          self.max_substeps, advice)  # fmt: skip
        if state.eos[0] == _kernels.LIQUID:
            n = max(1, math.ceil(estimate))
            check_substep(state.time, dt / n, "explicit substep")
            for k in range(n):
                _pointwise_substep(
                    state, dt / n, t_end if k == n - 1 else None, diagonal=False, tol=0.0
                )
                record()
            return n, 0
        n_sub = 0
        lim = allowed
        while state.time < t_end:
            if n_sub >= self.max_substeps:
                _refuse_count("explicit gas sub-cycling (limit re-evaluated each substep)",
                              n_sub + 1, dt, lim, self.max_substeps, advice)  # fmt: skip
            lim = self.safety * stable_time_step(state, solver, self.limit)
            remaining = t_end - state.time
            last = remaining <= lim * (1 + 1e-12)
            h = remaining if last else min(lim, 0.5 * remaining)
            check_substep(state.time, h, "explicit gas substep")
            _pointwise_substep(state, h, t_end if last else None, diagonal=False, tol=0.0)
            n_sub += 1
            record()
        return n_sub, 0


def _planned_substeps(name, scheme, state, dt):
    """Number of equal substeps of ``dt`` for a ``max_step`` scheme, refused above the bound."""
    if scheme.max_step is None:
        n = 1
    else:
        estimate = dt / scheme.max_step * (1 - 1e-12)
        if estimate > scheme.max_substeps:
            _refuse_count(name, math.ceil(estimate), dt, scheme.max_step, scheme.max_substeps,
                          "use a larger max_step (or None) or a smaller dt")  # fmt: skip
        n = max(1, math.ceil(estimate))
    check_substep(state.time, dt / n, f"{name} substep")
    return n


@dataclass(frozen=True)
class Diagonal:
    """The seed's diagonal scheme (own node implicit, neighbours frozen).

    Parameters
    ----------
    max_step : float or None
        Largest substep [s] (> 0); None: one substep per `DarcyFlow.advance` call.
    tol : float
        Relative tolerance of the per-node Newton solve (gas only), in (0, 1e-3].
    max_substeps : int
        Refuse a call that needs more substeps than this (>= 1).
    """

    max_step: float | None = None
    tol: float = 1e-13
    max_substeps: int = MAX_SUBSTEPS

    def __post_init__(self):
        _check_max_step("Diagonal", self.max_step)
        if not (0 < self.tol <= 1e-3):
            raise ValueError(f"Diagonal.tol must be in (0, 1e-3], got {self.tol!r}")
        _check_max_substeps("Diagonal", self.max_substeps)

    def _advance(self, state, solver, dt, record):
        """Carry out ``dt`` [s]; returns ``(substeps, newton_iterations)``."""
        t_end = state.time + dt
        n = _planned_substeps("diagonal", self, state, dt)
        for k in range(n):
            _pointwise_substep(
                state, dt / n, t_end if k == n - 1 else None, diagonal=True, tol=self.tol
            )
            record()
        return n, 0


@dataclass(frozen=True)
class Theta:
    """Implicit theta scheme with a sparse direct solve.

    Parameters
    ----------
    theta : float
        Implicitness in [1/2, 1]: 1 backward Euler (L-stable), 1/2 Crank-Nicolson (second
        order, A-stable but not damping: a pressure step rings).
    max_step : float or None
        Largest substep [s] (> 0); None: one substep per `DarcyFlow.advance` call.
    newton_tol : float
        Gas: Newton stops when every relative pressure update is below it, in (0, 1e-3].
    max_newton : int
        Gas: iteration limit (>= 1); not converging raises RuntimeError.
    max_reuse_iterations : int
        After the matrix changed (liquid: pore volume, geometry, permeability; gas: also the
        Newton iterate, so at every Newton iteration) the kept factorisation preconditions
        conjugate gradients (liquid; gas to `NEWTON_FORCING` of the Newton residual); a
        solve that needs more iterations than this refactorises (>= 0), and so does the next
        change after a solve that needed more than half of it. 0 refactorises
        every changed matrix (a factorisation per Newton iteration for a gas: the scheme
        before the reuse, for comparisons). Each iteration costs about one triangular solve;
        a SuperLU factorisation costs 30-45 of them at 1e4-1e5 nodes on the 2-core
        development machine, hence the default 20. See `fluid._solver`.
    max_substeps : int
        Refuse a call that needs more substeps than this (>= 1).
    """

    theta: float = 1.0
    max_step: float | None = None
    newton_tol: float = 1e-12
    max_newton: int = 40
    max_reuse_iterations: int = 20
    max_substeps: int = MAX_SUBSTEPS

    def __post_init__(self):
        if not (0.5 <= self.theta <= 1.0):
            raise ValueError(f"Theta.theta must be in [0.5, 1], got {self.theta!r}")
        _check_max_step("Theta", self.max_step)
        if not (0 < self.newton_tol <= 1e-3):
            raise ValueError(f"Theta.newton_tol must be in (0, 1e-3], got {self.newton_tol!r}")
        if int(self.max_newton) != self.max_newton or self.max_newton < 1:
            raise ValueError(f"Theta.max_newton must be an integer >= 1, got {self.max_newton!r}")
        if int(self.max_reuse_iterations) != self.max_reuse_iterations or (
            self.max_reuse_iterations < 0
        ):
            raise ValueError(
                "Theta.max_reuse_iterations must be an integer >= 0, "
                f"got {self.max_reuse_iterations!r}"
            )
        _check_max_substeps("Theta", self.max_substeps)

    def _advance(self, state, solver, dt, record):
        """Carry out ``dt`` [s]; returns ``(substeps, newton_iterations)``."""
        t_end = state.time + dt
        n = _planned_substeps("theta", self, state, dt)
        newton = 0
        for k in range(n):
            t_new = t_end if k == n - 1 else None
            if state.eos[0] == _kernels.LIQUID:
                self._liquid_substep(state, solver, dt / n, t_new)
            else:
                t1 = state.time + dt / n if t_new is None else t_new
                newton += self._gas_substep(state, solver, dt / n, t1, 0)
            record()
        return n, newton

    def _liquid_substep(self, state, solver, h, t_new):
        theta = self.theta
        t0 = state.time
        t1 = t0 + h if t_new is None else t_new
        p_old = state.pressure
        p_new = p_old.copy()
        state.apply_pressure_bcs(t1, p_new)
        q_bar = theta * state.inflow_vector(t1) + (1 - theta) * state.inflow_vector(t0)
        f = state.free
        storage = state.storage_liquid()[f]
        q_old = state.operator.outflow(p_old)
        # (S/h + theta K_ff) p'_f = S/h p_f - (1-theta) (K p)_f - theta K_fd p'_d + q
        p_d = p_new.copy()
        p_d[f] = 0.0
        rhs = (
            storage / h * p_old[f] - (1 - theta) * q_old[f] - theta * state.operator.outflow(p_d)[f]
        )
        rhs += q_bar[f]
        x = solver.solve_liquid(state, h, theta, storage, rhs, self.max_reuse_iterations)
        p_new[f] = x
        state.check_pressure_field(p_new, t1, "theta substep")
        q_new = state.operator.outflow(p_new)
        d_in = -h * (theta * np.sum(q_new[f]) + (1 - theta) * np.sum(q_old[f]))
        out = _theta_prescribed_outflow(state, theta, h, p_old, p_new)
        state.finish_substep(t1, p_new, d_in, h * float(np.sum(q_bar)), out, apply_bcs=False)

    def _gas_substep(self, state, solver, h, t1, depth):
        """Theta step of the gas; a Newton failure splits the substep in two (at most 12 deep)."""
        result = self._gas_newton(state, solver, h, t1)
        if result is None:
            if depth >= 12:
                raise RuntimeError(
                    f"Newton did not converge even after splitting the step to h = {h:.6g} s"
                )
            t_mid = state.time + 0.5 * h
            check_substep(state.time, 0.5 * h, "theta gas substep (Newton split)")
            iterations = self._gas_substep(state, solver, 0.5 * h, t_mid, depth + 1)
            return iterations + self._gas_substep(state, solver, 0.5 * h, t1, depth + 1)
        p_new, d_in, inflow, iterations = result
        state.check_pressure_field(p_new, t1, "theta gas substep")
        out = _theta_prescribed_outflow(state, self.theta, h, state.pressure, p_new)
        state.finish_substep(t1, p_new, d_in, inflow, out, apply_bcs=False)
        return iterations

    def _gas_newton(self, state, solver, h, t1):
        """Newton with backtracking on the residual norm for one theta step of the gas.

        The unknowns are the free nodes with a conducting side or an inflow (`_solver.GasBlock`);
        every other free node keeps its pressure exactly. Each Newton system is solved by
        `fluid._solver.Solver.solve_gas` (kept factors precondition conjugate gradients, to
        the forcing term of `next_forcing`); the iteration stops, as with exact solves, when
        every relative update is below ``newton_tol`` or the residual is at its round-off
        floor. Returns ``(p_new, dirichlet_inflow, inflow, iterations)`` or None if it fails.
        """
        theta = self.theta
        gamma = state.eos[3]
        p_old = state.pressure
        p_new = p_old.copy()
        state.apply_pressure_bcs(t1, p_new)
        q_bar = theta * state.inflow_vector(t1) + (1 - theta) * state.inflow_vector(state.time)
        inflow = h * float(np.sum(q_bar))
        block = solver.gas_block(state, q_bar)
        rows = block.rows
        if rows.size == 0:  # nothing flows: every free node keeps its pressure
            return p_new, 0.0, inflow, 0
        # the Newton iterates are the block's nodes' pressures: its rows, then the prescribed
        # nodes they touch (held at their new values)
        nodes, n = block.nodes, rows.size
        vol = state.volume[rows]
        f_old, r_old = block.outflow(p_old[nodes])
        fixed = h * ((1 - theta) * f_old - q_bar[rows]) - vol * r_old

        def residual(pn):
            out, r = block.outflow(pn)
            return vol * r + h * theta * out + fixed, r, out

        def done(pn, f_new, iterations):
            p_new[rows] = pn[:n]
            d_in = -h * (theta * np.sum(f_new) + (1 - theta) * np.sum(f_old))
            return p_new, d_in, inflow, iterations

        pn = p_new[nodes]
        envelope = solver.fresh_envelope(block, self.max_reuse_iterations)
        if envelope is not None:  # the whole iteration in one numba call (`fluid._gas_newton`)
            work = pn.copy()
            status, iterations, f_new = _gas_newton.newton(
                work, n, vol, fixed, block.ent_ptr, block.ent, block.ent_node, block.cond,
                block.m_indptr, block.m_indices, block.m_pos, block.m_diag, *envelope,
                theta * h, gamma, state.eos[2], self.newton_tol, self.max_newton,
            )  # fmt: skip
            solver.factorizations += iterations
            if status == _gas_newton.CONVERGED:
                return done(work, f_new, iterations)
            if status == _gas_newton.FAILED:
                return None
            block.order = False  # not positive definite: SuperLU, below
        res, r_new, f_new = residual(pn)
        norm = np.linalg.norm(res)
        forcing = NEWTON_FORCING_MAX
        for iterations in range(1, self.max_newton + 1):
            x = pn[:n]
            # J = A R with A = diag(V r'/r) + theta h L symmetric (r'/r = 1/(gamma p)): solve
            # A y = -res, then the update is y / r
            data = block.matrix_data(theta * h, vol / (gamma * x))
            y = solver.solve_gas(block, h, theta, data, -res, self.max_reuse_iterations, forcing)
            delta = y / r_new
            # every iterate stays above a tenth of the current one, node by node (a global
            # shrink would let one node draining towards zero stall the whole front)
            alpha = 1.0
            # round-off of the residual: the stored masses and the flows it balances
            noise = 1e-13 * (float(np.linalg.norm(vol * r_new)) + float(np.linalg.norm(fixed)))
            for _ in range(40):
                trial = pn.copy()
                trial[:n] = np.maximum(x + alpha * delta, 0.1 * x)
                res_t, r_t, f_t = residual(trial)
                norm_t = np.linalg.norm(res_t)
                if norm_t <= (1 - 1e-4 * alpha) * norm or norm_t <= noise:
                    break
                alpha *= 0.5
            else:
                if norm > 10.0 * noise:
                    return None
                # no descent left below the round-off of the residual: converged
                return done(pn, f_new, iterations)
            forcing = next_forcing(norm_t, norm)
            pn, res, r_new, f_new, norm = trial, res_t, r_t, f_t, norm_t
            step = np.max(np.abs(trial[:n] - x) / x)
            floor = 1e-14 * float(np.max(vol * r_new))
            if step <= self.newton_tol or np.max(np.abs(res)) <= floor or norm <= noise:
                return done(pn, f_new, iterations)
        return None


def _theta_prescribed_outflow(state, theta, h, p_old, p_new):
    """Flow into each prescribed node over a theta substep [m^3 ref], shape (n_prescribed,)."""
    out = theta * state.prescribed_outflow_rate(p_new)
    if theta < 1.0:
        out += (1.0 - theta) * state.prescribed_outflow_rate(p_old)
    return h * out


def _pointwise_substep(state, h, t_new, diagonal, tol, check=True):
    """One explicit (inflow at t) or diagonal (own node implicit, inflow at t + h) substep."""
    op = state.operator
    kind, bulk, pref, gamma = state.eos
    p_new = np.empty_like(state.pressure)
    d_in = np.empty_like(state.pressure)
    q = state.inflow_vector(state.time + h if diagonal else state.time)
    if kind == _kernels.LIQUID:
        liquid = _kernels.diagonal_liquid if diagonal else _kernels.explicit_liquid
        liquid(
            op.indptr, op.neighbours, op.conductance, state.pressure,
            state.storage_liquid(), q, state.roles, h, p_new, d_in,
        )  # fmt: skip
    else:
        r = np.empty_like(state.pressure)
        _kernels.fill_rel_density(state.pressure, *state.eos, r)
        args = (op.indptr, op.neighbours, op.conductance, state.pressure, r, state.volume,
                q, state.roles, bulk, pref, gamma, h)  # fmt: skip
        if diagonal:
            _kernels.diagonal_gas(*args, tol, p_new, d_in)
        else:
            _kernels.explicit_gas(*args, p_new, d_in)
    t1 = state.time + h if t_new is None else t_new
    if check:
        state.check_pressure_field(
            p_new, t1, "diagonal substep" if diagonal else "explicit substep"
        )
    # the flows the free nodes saw: the diagonal scheme's at their new pressure against the
    # prescribed ones' old values, the explicit one's all at the old pressure
    out = h * state.prescribed_outflow_rate(p_new if diagonal else state.pressure, state.pressure)
    state.finish_substep(t1, p_new, h * float(np.sum(d_in)), h * float(np.sum(q)), out)


BACKWARD_EULER = Theta(1.0)
CRANK_NICOLSON = Theta(0.5)
