"""Sparse linear algebra of the implicit schemes and its caches (private).

`Solver` owns what can be reused between steps of a `FlowState`: the sparsity pattern of the
free-free block (kept while the triangles and node roles are unchanged), the factorisation of
the liquid's implicit matrix ``S/h + theta K_ff`` (SuperLU) or of the gas's Newton matrix
(envelope Cholesky or SuperLU) with its reuse, and the Lanczos estimate of the explicit
stable step. Caches key on
``FlowState.versions``.

Reuse of the factorisation (liquid). A factorisation belongs to one step ``h``, one ``theta``
and one pattern; a new ``h`` or ``theta`` or pattern refactorises. While those are unchanged
and the matrix itself is too (no change of pore volume, geometry or permeability since the
factorisation) a solve is direct, with iterative refinement. When the matrix changed (the
coupling's ``set_pore_volume``, ``move`` and ``set_permeability`` every step), it is solved by
conjugate gradients preconditioned with the old factorisation (both matrices are symmetric
positive definite): a relative change ``eps`` of the storage converges in about
``log(1e-13) / log(eps / 4)`` iterations, a change of a few sides' permeability (broken bonds) in
about as many iterations as sides changed (since the factorisation). When a solve does not
converge within the bound (`Theta.max_reuse_iterations`), or the previous one needed more than
half of it and the matrix has changed again, the matrix is refactorised. A bound of 0
refactorises every changed matrix (the path before the reuse, kept for comparisons).

Reuse of the factorisation (gas). The unknowns are the free nodes the gas can reach
(`GasBlock`: a conducting side or an inflow; every other free node keeps its pressure exactly).
The Newton matrix ``J = V r'(p) + theta h dF/dp`` is not symmetric (the Kirchhoff side flow
gives ``dF_a/dp_b = -C_ab r_b``), but ``J = A R`` with ``R = diag(r)`` and the symmetric
positive definite ``A = diag(V r'/r) + theta h L`` (``L`` the conducting sides' Laplacian),
whose off-diagonal part does not depend on the iterate. A factorisation of an earlier ``A``
(same ``h``, ``theta``, topology and block nodes: of an earlier iteration, substep or step,
before the coupling's changes of pore volume, geometry and permeability) preconditions
conjugate gradients on the current ``A``; a solve stops when ``||rhs - A y||_2 <= forcing
||rhs||_2`` (`schemes.NEWTON_FORCING`: inexact Newton, whose own stopping test is unchanged).
The policy is the liquid's: a new ``h``, ``theta``, topology or block, a bound of 0, a previous
reuse that needed more than half the bound, or a solve that does not converge within it,
refactorises the current ``A`` and solves directly. The factorisation is an envelope Cholesky
(`fluid._envelope`) when the block is chains and small patches (cracks and joints), SuperLU
otherwise. Counters: ``factorizations`` and ``iterations`` (refinement and conjugate-gradient
iterations; each costs about one triangular solve).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _kernels
from ._envelope import EnvelopeCholesky, affordable_iterations, envelope_cost, layout
from .state import FREE, FlowState

#: Largest envelope Cholesky, in multiply-adds per matrix entry (`Solver._factorize_symmetric`).
ENVELOPE_FLOPS_PER_ENTRY = 64.0

#: Conjugate-gradient target: residual below this fraction of ``max |rhs|`` (as the refinement).
RESIDUAL_TARGET = 1e-13


class GasBlock:
    """The unknowns of one gas Newton step and the pattern of its matrix.

    The free nodes with a conducting side (``C != 0``) or a prescribed inflow, ascending
    (``rows``); every other free node keeps its pressure over the substep exactly, and no
    row's equation depends on it (`_kernels.gas_block`). In a blast the sides of intact rock
    do not conduct, and the block is the holes' walls, the cracks and the joints: a small part
    of the mesh, and its factorisation and Krylov vectors are that small. ``topology`` is the
    mesh topology version the block was built on.
    """

    def __init__(self, state, nodes, n_rows, ent_ptr, ent, ent_node, m_indptr, m_indices, m_pos,
                 m_diag):  # fmt: skip
        op = state.operator
        self.nodes, self.rows = nodes, nodes[:n_rows]
        self.ent_ptr, self.ent, self.ent_node = ent_ptr, ent, ent_node
        self.m_indptr, self.m_indices, self.m_pos, self.m_diag = m_indptr, m_indices, m_pos, m_diag
        self.topology = state.versions["topology"]
        self.cond, self.eos = op.conductance, state.eos
        self.order = None  # the factorisation's ordering, once chosen (`Solver.solve_gas`)
        self._matrix = None

    @property
    def size(self) -> int:
        return int(self.rows.size)

    def outflow(self, pn: np.ndarray):
        """``(F, r)`` of each row at the pressures ``pn`` of the block's ``nodes`` [Pa].

        ``F`` the net mass outflow [m^3/s at reference density], ``r`` the relative density.
        """
        n = self.rows.size
        r, out = np.empty(pn.size), np.empty(n)
        _kernels.gas_block_outflow(pn, n, self.ent_ptr, self.ent, self.ent_node, self.cond,
                                   *self.eos, r, out)  # fmt: skip
        return out, r[:n]

    def matrix_data(self, scale: float, diagonal: np.ndarray) -> np.ndarray:
        """Data of ``diag(diagonal) + scale L`` in the block pattern (see `_kernels`)."""
        data = np.empty(self.m_indices.size)
        with _kernels.serial_below(self.rows.size):
            _kernels.gas_block_matrix(self.rows, self.ent_ptr, self.ent, self.cond, self.m_pos,
                                      self.m_diag, scale, diagonal, data)  # fmt: skip
        return data

    def matrix(self, data: np.ndarray) -> sp.csr_matrix:
        """The block's matrix with ``data``.

        One CSR object per block, whose data each call replaces (building a scipy matrix
        costs more than an envelope solve).
        """
        if self._matrix is None:
            n = self.rows.size
            self._matrix = sp.csr_matrix((data, self.m_indices, self.m_indptr), shape=(n, n))
        else:
            self._matrix.data = data
        return self._matrix


class Solver:
    """Pattern, factorisation and spectral-estimate caches of one `FlowState`."""

    def __init__(self):
        self.factorizations = 0
        self.iterations = 0
        self._pattern = None
        self._pattern_key = None
        self._lu = None
        self._lu_key = None
        self._lu_versions = None
        self._lu_matrix = None
        self._lu_floor = 0.0
        self._lu_rows = None
        self._last_reuse = 0
        self._last_matrix = None
        self._spectral_key = None
        self._spectral_value = math.inf

    # ----------------------------------------------------------------- pattern
    def pattern(self, state: FlowState) -> dict:
        """CSR pattern of ``operator + diagonal`` restricted to the free nodes."""
        key = state.versions["topology"]
        if self._pattern is not None and self._pattern_key == key:
            return self._pattern
        op = state.operator
        n = state.mesh.n_nodes
        rows_off = np.repeat(np.arange(n, dtype=np.int64), np.diff(op.indptr))
        rows = np.concatenate([rows_off, np.arange(n, dtype=np.int64)])
        cols = np.concatenate([op.neighbours, np.arange(n, dtype=np.int64)])
        order = np.lexsort((cols, rows))
        pos = np.empty_like(order)
        pos[order] = np.arange(order.size)
        off_pos, diag_pos = pos[: rows_off.size], pos[rows_off.size :]
        rows_s, cols_s = rows[order], cols[order]
        is_free = state.roles == FREE
        keep = is_free[rows_s] & is_free[cols_s]
        local = np.full(n, -1, dtype=np.int64)
        local[state.free] = np.arange(state.free.size)
        nf = state.free.size
        ff_indptr = np.zeros(nf + 1, dtype=np.int64)
        np.cumsum(np.bincount(local[rows_s[keep]], minlength=nf), out=ff_indptr[1:])
        ff_indices = local[cols_s[keep]]
        ff_rows = np.repeat(np.arange(nf), np.diff(ff_indptr))
        self._pattern = {
            "off_pos": off_pos,
            "diag_pos": diag_pos,
            "keep": keep,
            "nnz": order.size,
            "ff_indices": ff_indices,
            "ff_indptr": ff_indptr,
            "ff_diag": np.flatnonzero(ff_indices == ff_rows),
            "rows_off": rows_off,
            "nf": nf,
        }
        self._pattern_key = key
        self._lu = None  # a factorisation belongs to its pattern
        return self._pattern

    def _csr(self, pat, data) -> sp.csr_matrix:
        nf = pat["nf"]
        return sp.csr_matrix((data, pat["ff_indices"], pat["ff_indptr"]), shape=(nf, nf))

    # ----------------------------------------------------------------- liquid
    def matrix_data(self, state: FlowState, theta: float, h: float, storage) -> np.ndarray:
        """Data of ``S/h + theta K`` on the free-free block (liquid), in the pattern's order."""
        pat = self.pattern(state)
        op = state.operator
        data = np.zeros(pat["nnz"])
        data[pat["off_pos"]] = -theta * op.conductance
        diag = np.bincount(pat["rows_off"], weights=op.conductance, minlength=state.mesh.n_nodes)
        data[pat["diag_pos"]] = theta * diag
        data = data[pat["keep"]]
        data[pat["ff_diag"]] += storage / h
        return data

    def system_matrix(self, state: FlowState, theta: float, h: float) -> sp.csr_matrix:
        """The liquid's implicit matrix ``S/h + theta K_ff`` [m^3/(Pa s)] (free nodes)."""
        storage = state.storage_liquid()[state.free]
        return self._csr(self.pattern(state), self.matrix_data(state, theta, h, storage))

    def factorize(self, state: FlowState, data):
        """SuperLU factorisation of the free-free matrix with ``data`` (counted)."""
        a = self._csr(self.pattern(state), data)
        self._last_matrix = a
        return self._factorize_matrix(a)

    def _factorize_matrix(self, a: sp.csr_matrix):
        """SuperLU factorisation of ``a`` (counted)."""
        self.factorizations += 1
        factor = a.tocsc()
        # sides that do not conduct (intact rock of zero permeability around a blast's
        # cracks) are structural zeros of this matrix: without them the factor of a mostly
        # dry mesh is nearly diagonal instead of the fill of the whole mesh
        factor.eliminate_zeros()
        return spla.splu(factor, permc_spec="MMD_AT_PLUS_A")

    def solve_liquid(self, state, h, theta, storage, rhs, max_reuse_iterations):
        """Solve ``(S/h + theta K_ff) x = rhs``, reusing the factorisation where it can."""
        key = (h, theta, state.versions["topology"])
        versions = (state.versions["operator"], state.versions["volume"])
        self.pattern(state)  # may drop a factorisation of an old pattern
        if self._lu is None or self._lu_key != key:
            return self._fresh(state, h, theta, storage, rhs, key, versions)
        if self._lu_versions == versions:
            x, _ = self._refine(self._lu_matrix, rhs, self._lu.solve(rhs))
            return x
        if max_reuse_iterations == 0 or 2 * self._last_reuse > max_reuse_iterations:
            # the last solve with these factors needed more than half the bound, and the matrix
            # has changed again since: refactorise now rather than iterate towards the bound
            return self._fresh(state, h, theta, storage, rhs, key, versions)
        a = self._csr(self._pattern, self.matrix_data(state, theta, h, storage))
        it0 = self.iterations
        x, ok = self._pcg(a, rhs, max_reuse_iterations)
        self._last_reuse = self.iterations - it0
        if ok:
            return x
        return self._fresh(state, h, theta, storage, rhs, key, versions)

    def _fresh(self, state, h, theta, storage, rhs, key, versions):
        self._last_reuse = 0
        self._lu = self.factorize(state, self.matrix_data(state, theta, h, storage))
        self._lu_matrix = self._last_matrix
        self._lu_key, self._lu_versions = key, versions
        x, norm = self._refine(self._lu_matrix, rhs, self._lu.solve(rhs))
        scale = np.max(np.abs(rhs)) if rhs.size else 0.0
        self._lu_floor = norm / scale if scale > 0 else 0.0
        return x

    def _refine(self, a, rhs, x):
        """Iterative refinement with the factorisation until the target or a stall."""
        target = RESIDUAL_TARGET * np.max(np.abs(rhs)) if rhs.size else 0.0
        previous = np.inf
        norm = 0.0
        for _ in range(30):
            residual = rhs - a @ x
            norm = np.max(np.abs(residual)) if residual.size else 0.0
            if norm <= target:
                return x, norm
            if norm > 0.5 * previous:  # stalled at the round-off floor of this system
                break
            previous = norm
            self.iterations += 1
            x = x + self._lu.solve(residual)
        return x, norm

    def _pcg(self, a, rhs, max_iterations, converged=None):
        """Conjugate gradients on ``a`` preconditioned with the kept factorisation.

        Converged when the true residual is below `RESIDUAL_TARGET` of ``max |rhs|`` or below
        four times the floor the last factorisation reached on its own matrix; or, when given,
        when ``converged(true residual)`` holds.
        """
        if converged is None:
            scale = np.max(np.abs(rhs)) if rhs.size else 0.0
            target = max(RESIDUAL_TARGET, 4.0 * self._lu_floor) * scale

            def converged(residual):
                return np.max(np.abs(residual), initial=0.0) <= target

        x = self._lu.solve(rhs)
        r = rhs - a @ x
        if converged(r):
            return x, True
        z = self._lu.solve(r)
        d = z.copy()
        rz = float(r @ z)
        for _ in range(max_iterations):
            self.iterations += 1
            q = a @ d
            dq = float(d @ q)
            if not dq > 0:
                return x, False
            alpha = rz / dq
            x = x + alpha * d
            r = r - alpha * q
            true_r = rhs - a @ x
            if converged(true_r):
                return x, True
            z = self._lu.solve(r)
            rz_new = float(r @ z)
            d = z + (rz_new / rz) * d
            rz = rz_new
        return x, False

    # ----------------------------------------------------------------- gas
    def gas_block(self, state: FlowState, source: np.ndarray) -> GasBlock:
        """The unknowns and matrix pattern of a gas Newton step (`GasBlock`)."""
        op = state.operator
        parts = _kernels.gas_block(op.indptr, op.neighbours, op.conductance, state.roles, source)
        return GasBlock(state, *parts)

    def solve_gas(self, block: GasBlock, h, theta, data, rhs, max_reuse_iterations, forcing):
        """Solve ``A y = rhs`` for the gas Newton step (``A`` the block matrix with ``data``).

        ``A = diag(V r'/r) + theta h L`` is the symmetric factor of the Newton matrix
        ``J = A R`` (`_kernels.gas_block_matrix`; the Newton update is ``y / r``). A kept
        factorisation of an earlier ``A`` (same ``h``, ``theta``, mesh topology and block
        rows) preconditions conjugate gradients, which stop when ``||rhs - A y||_2 <= forcing
        ||rhs||_2``; a fresh factorisation solves directly. Refactorises (the policy of
        `solve_liquid`) when there is no kept factorisation for this key, when the bound is 0,
        when the previous reuse needed more than half the bound, or when the iteration does not
        converge within it. The bound is ``max_reuse_iterations``, and for an envelope factor
        no more iterations than cost as much as the factorisation
        (`EnvelopeCholesky.affordable_iterations`): a factor of chains costs a few solves.
        """
        key = ("gas", h, theta, block.topology)
        a = block.matrix(data)
        bound = max_reuse_iterations
        if isinstance(self._lu, EnvelopeCholesky):
            bound = min(bound, self._lu.affordable_iterations(a.nnz))
        fresh = (
            self._lu is None
            or self._lu_key != key
            or not np.array_equal(self._lu_rows, block.rows)
            or bound == 0
            or 2 * self._last_reuse > bound
        )
        if not fresh:
            it0 = self.iterations
            target = forcing * float(np.linalg.norm(rhs))
            x, ok = self._pcg(a, rhs, bound, lambda r: np.linalg.norm(r) <= target)
            self._last_reuse = self.iterations - it0
            if ok:
                return x
        self._last_reuse = 0
        self._lu = self._factorize_symmetric(a, block)
        self._lu_matrix = a
        self._lu_key, self._lu_versions, self._lu_rows = key, None, block.rows
        return self._lu.solve(rhs)

    @staticmethod
    def _choose_order(block: GasBlock) -> None:
        """``block.order``: the envelope's ``(perm, first, flops)``, or False for SuperLU."""
        if block.order is None:
            n = block.rows.size  # the pattern decides (not `block.matrix`, whose data it is)
            a = sp.csr_matrix((np.ones(block.m_indices.size), block.m_indices, block.m_indptr),
                              shape=(n, n))  # fmt: skip
            perm, first, flops = envelope_cost(a)
            cheap = flops <= ENVELOPE_FLOPS_PER_ENTRY * a.nnz
            block.order = (perm, first, flops) if cheap else False

    def fresh_envelope(self, block: GasBlock, max_reuse_iterations: int):
        """The envelope order when each Newton iteration should factorise afresh, else None.

        Returns ``(perm, inv, first, env_ptr)`` for `fluid._gas_newton`. That is when the
        block is envelope-factorised and a reuse could not afford two conjugate-gradient
        iterations (`fluid._envelope.affordable_iterations`), or when ``max_reuse_iterations``
        is 0.
        """
        self._choose_order(block)
        if not block.order:
            return None
        perm, first, flops = block.order
        n, nnz = block.rows.size, block.m_indices.size
        inv, env_ptr = layout(perm, first)
        if max_reuse_iterations > 0 and affordable_iterations(flops + nnz, env_ptr[-1], nnz, n):
            return None
        return perm, inv, first, env_ptr

    def _factorize_symmetric(self, a: sp.csr_matrix, block: GasBlock):
        """Factorisation of the symmetric positive definite block matrix ``a`` (counted).

        An envelope Cholesky in the reverse Cuthill-McKee order of the block (kept on the
        block: its pattern is fixed for the substep) when its envelope costs at most
        `ENVELOPE_FLOPS_PER_ENTRY` multiply-adds per entry of ``a`` (chains and small patches:
        cracks and joints); SuperLU otherwise (a two-dimensional region).
        """
        self._choose_order(block)
        if block.order:
            try:
                factor = EnvelopeCholesky(a, block.order)
            except np.linalg.LinAlgError:
                pass
            else:
                self.factorizations += 1
                return factor
        return self._factorize_matrix(a)

    # ----------------------------------------------------------------- spectral estimate
    def spectral_step(self, state: FlowState) -> float:
        """``2 / lambda`` from a Lanczos estimate of the top eigenvalue of ``S^-1/2 K_ff S^-1/2``.

        Cached for a liquid while the conductances and the pore volume are unchanged.
        """
        kind = state.eos[0]
        key = (state.versions["topology"], state.versions["operator"], state.versions["volume"])
        if kind == _kernels.LIQUID and self._spectral_key == key:
            return self._spectral_value
        f = state.free
        if f.size == 0:
            return math.inf
        op = state.operator
        fluid = state.fluid
        n = state.mesh.n_nodes
        if kind == _kernels.LIQUID:
            cond = op.conductance
            storage = state.volume[f] / fluid.bulk_modulus
        else:
            r = fluid.relative_density(state.pressure)
            rows = np.repeat(np.arange(n), np.diff(op.indptr))
            cond = op.conductance * 0.5 * (r[rows] + r[op.neighbours])
            storage = state.volume[f] * r[f] / (fluid.gamma * state.pressure[f])
        rows = np.repeat(np.arange(n), np.diff(op.indptr))
        k = sp.csr_matrix((-cond, op.neighbours, op.indptr), shape=(n, n))
        k = k + sp.diags(np.bincount(rows, weights=cond, minlength=n))
        scale = sp.diags(1.0 / np.sqrt(storage))
        a = (scale @ k.tocsr()[f][:, f] @ scale).tocsr()
        if f.size <= 64:
            lam = float(np.linalg.eigvalsh(a.toarray()).max())
        else:
            # a fixed start vector: ARPACK's own is random, which made the estimate (and the
            # figures built on it) change from run to run in the last digits
            v0 = np.random.default_rng(0).standard_normal(f.size)
            theta, vec = spla.eigsh(a, k=1, which="LA", tol=1e-10, v0=v0)
            v = vec[:, 0]
            lam = float(theta[0] + np.linalg.norm(a @ v - theta[0] * v))
        value = 2.0 / lam if lam > 0 else math.inf
        if kind == _kernels.LIQUID:
            self._spectral_key, self._spectral_value = key, value
        return value
