"""The gas Newton step on an envelope-factorised block, in one numba call (private).

`fluid.schemes.Theta` solves each gas substep by Newton on the block of nodes the gas reaches
(`fluid._solver.GasBlock`). When that block is chains and small patches (a blast's cracks and
joints) its matrix is factorised by an envelope Cholesky in microseconds, and a fresh
factorisation at every iteration (exact Newton) costs less than the Python around it: this
kernel runs the whole iteration, residual, matrix, factorisation, solve and line search, with
the arithmetic and the stopping tests of `Theta._gas_newton` (whose Python loop remains for the
blocks SuperLU factorises). The two agree to the Newton tolerance (tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._envelope import _factor, _solve
from ._kernels import GAS, gas_block_matrix_row, gas_block_outflow

#: Status codes of `newton`.
CONVERGED, FAILED, NOT_DEFINITE = 0, 1, 2


@njit(cache=True)
def _residual(pn, n, vol, fixed, ent_ptr, ent, ent_node, cond, scale, gamma, pref, res, r, out):
    """``res = V r + scale F + fixed`` over the rows at the node pressures ``pn``; its 2-norm.

    ``r`` (all block nodes) and ``out`` (rows: the mass outflow ``F``) are filled on the way
    (`_kernels.gas_block_outflow`).
    """
    gas_block_outflow(pn, n, ent_ptr, ent, ent_node, cond, GAS, pref, pref, gamma, r, out)
    s2 = 0.0
    for k in range(n):
        res[k] = vol[k] * r[k] + scale * out[k] + fixed[k]
        s2 += res[k] * res[k]
    return np.sqrt(s2)


@njit(cache=True)
def newton(pn, n, vol, fixed, ent_ptr, ent, ent_node, cond, m_indptr, m_indices, m_pos, m_diag,
           perm, inv, first, env_ptr, scale, gamma, pref, newton_tol, max_newton):  # fmt: skip
    """Newton with backtracking for one theta substep of the gas on an envelope block.

    ``pn`` the block nodes' pressures (rows first, then the prescribed nodes at their new
    values; updated in place), ``scale = theta h``, ``fixed`` the rows' known part of the
    residual. Returns ``(status, iterations, out)``: `CONVERGED`, `FAILED` (no descent above
    the round-off: the caller splits the step) or `NOT_DEFINITE` (a pivot not positive: the
    caller takes the general path); ``out`` the rows' mass outflow at the result.
    """
    m = pn.shape[0]
    res = np.empty(n)
    r = np.empty(m)
    out = np.empty(n)
    res_t = np.empty(n)
    r_t = np.empty(m)
    out_t = np.empty(n)
    trial = np.empty(m)
    data = np.empty(m_indices.shape[0])
    env = np.empty(env_ptr[n])
    inv_diag = np.empty(n)
    rhs = np.empty(n)
    y = np.empty(n)
    norm = _residual(pn, n, vol, fixed, ent_ptr, ent, ent_node, cond, scale, gamma, pref,
                     res, r, out)  # fmt: skip
    for iterations in range(1, max_newton + 1):
        # A = diag(V / (gamma p)) + theta h L, the symmetric factor of J = A diag(r)
        for k in range(n):
            diagonal_k = vol[k] / (gamma * pn[k])
            gas_block_matrix_row(k, ent_ptr, ent, cond, m_pos, m_diag, scale, diagonal_k, data)
        if not _factor(m_indptr, m_indices, data, perm, inv, first, env_ptr, env, inv_diag):
            return NOT_DEFINITE, iterations, out
        for k in range(n):
            rhs[k] = -res[k]
        _solve(perm, first, env_ptr, env, inv_diag, rhs, y)
        # round-off of the residual: the stored masses and the flows it balances
        s_vr = 0.0
        s_fx = 0.0
        for k in range(n):
            s_vr += (vol[k] * r[k]) ** 2
            s_fx += fixed[k] ** 2
        noise = 1e-13 * (np.sqrt(s_vr) + np.sqrt(s_fx))
        alpha = 1.0
        accepted = False
        for _ in range(40):
            trial[:] = pn
            for k in range(n):
                # every iterate stays above a tenth of the current one, node by node
                trial[k] = max(pn[k] + alpha * y[k] / r[k], 0.1 * pn[k])
            norm_t = _residual(trial, n, vol, fixed, ent_ptr, ent, ent_node, cond, scale, gamma,
                               pref, res_t, r_t, out_t)  # fmt: skip
            if norm_t <= (1 - 1e-4 * alpha) * norm or norm_t <= noise:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            if norm > 10.0 * noise:
                return FAILED, iterations, out
            return CONVERGED, iterations, out  # no descent left below the round-off
        step = 0.0
        big = 0.0
        vr_max = 0.0
        for k in range(n):
            step = max(step, abs(trial[k] - pn[k]) / pn[k])
            big = max(big, abs(res_t[k]))
            vr_max = max(vr_max, vol[k] * r_t[k])
        pn[:] = trial
        res[:] = res_t
        r[:] = r_t
        out[:] = out_t
        norm = norm_t
        if step <= newton_tol or big <= 1e-14 * vr_max or norm <= noise:
            return CONVERGED, iterations, out
    return FAILED, max_newton, out
