"""Envelope (profile) Cholesky factorisation of a sparse symmetric positive definite matrix.

The gas of a blast fills the holes' walls, the cracks and the joints: its Newton matrix is the
block of those nodes (`fluid._solver.GasBlock`), a set of chains and small patches. Ordered by
reverse Cuthill-McKee, each row of such a matrix reaches only a few columns left of its
diagonal, and a Cholesky factor that stores every row from its first nonzero to the diagonal
(its envelope) fills nothing outside it. Its cost is ``sum_i w_i^2`` for the factorisation and
``2 sum_i w_i`` for a solve, ``w_i`` the envelope width of row ``i``; for chains that is a few
times the matrix's own entries, and a solve takes microseconds where a general sparse solver's
bookkeeping takes a millisecond. For a two-dimensional mesh the widths grow like the square root
of the size and a general sparse factorisation (nested orderings, supernodes) is the better
one: `envelope_cost` tells the caller which case it has.

Row-oriented ("bordering") Cholesky ``A = L L^T``: for each row ``i``,
``L_ij = (A_ij - sum_{k<j} L_ik L_jk) / L_jj`` over the envelope and
``L_ii = sqrt(A_ii - sum_{k<i} L_ik^2)``. A pivot that is not positive means ``A`` is not
positive definite: the factorisation reports it and the caller falls back.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import reverse_cuthill_mckee


@njit(cache=True)
def _envelope(indptr, indices, perm, inv):
    """First column (in the new order) of each row of the permuted matrix's lower triangle."""
    n = perm.shape[0]
    first = np.empty(n, dtype=np.int64)
    for i in range(n):
        row = perm[i]
        f = i
        for e in range(indptr[row], indptr[row + 1]):
            j = inv[indices[e]]
            if j < f:
                f = j
        first[i] = f
    return first


@njit(cache=True)
def _factor(indptr, indices, data, perm, inv, first, env_ptr, env, inv_diag):
    """Fill the envelope with the permuted matrix and factorise it in place; False if not SPD.

    ``inv_diag[i] = 1 / L_ii``: the solves multiply by it (a division on the chain of
    dependent rows costs several times a multiplication).
    """
    n = perm.shape[0]
    for i in range(n):
        row = perm[i]
        base = env_ptr[i] - first[i]  # env[base + j] holds column j of row i
        for k in range(env_ptr[i], env_ptr[i + 1]):
            env[k] = 0.0
        for e in range(indptr[row], indptr[row + 1]):
            j = inv[indices[e]]
            if j <= i:
                env[base + j] += data[e]
    for i in range(n):
        fi = first[i]
        bi = env_ptr[i] - fi
        for j in range(fi, i):
            fj = first[j]
            bj = env_ptr[j] - fj
            s = env[bi + j]
            for k in range(max(fi, fj), j):
                s -= env[bi + k] * env[bj + k]
            env[bi + j] = s * inv_diag[j]
        s = env[bi + i]
        for k in range(fi, i):
            s -= env[bi + k] * env[bi + k]
        if not s > 0.0:
            return False
        env[bi + i] = np.sqrt(s)
        inv_diag[i] = 1.0 / env[bi + i]
    return True


@njit(cache=True)
def _solve(perm, first, env_ptr, env, inv_diag, b, x):
    """``x = A^-1 b`` with the factor: ``L z = P b``, ``L^T y = z``, ``x = P^T y``."""
    n = perm.shape[0]
    z = np.empty(n)
    for i in range(n):
        fi = first[i]
        bi = env_ptr[i] - fi
        s = b[perm[i]]
        for k in range(fi, i):
            s -= env[bi + k] * z[k]
        z[i] = s * inv_diag[i]
    for i in range(n - 1, -1, -1):
        fi = first[i]
        bi = env_ptr[i] - fi
        zi = z[i] * inv_diag[i]
        z[i] = zi
        for k in range(fi, i):
            z[k] -= env[bi + k] * zi
    for i in range(n):
        x[perm[i]] = z[i]


def envelope_cost(a: sp.csr_matrix):
    """The reverse Cuthill-McKee order of ``a`` and the cost of its envelope factorisation.

    Returns ``(perm, first, flops)``: the order, the first column of each permuted row, and
    ``sum_i w_i^2``, the factorisation's multiply-adds.
    """
    perm = reverse_cuthill_mckee(a, symmetric_mode=True).astype(np.int64)
    inv = np.empty_like(perm)
    inv[perm] = np.arange(perm.size)  # (`layout`'s, before the envelope is known)
    indptr = np.asarray(a.indptr, dtype=np.int64)
    first = _envelope(indptr, np.asarray(a.indices, dtype=np.int64), perm, inv)
    w = np.arange(perm.size) - first
    return perm, first, float(np.sum(w.astype(np.float64) ** 2))


def layout(perm, first):
    """``(inv, env_ptr)``: the inverse order, and where each row's envelope starts in storage."""
    n = perm.size
    inv = np.empty_like(perm)
    inv[perm] = np.arange(n)
    env_ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.arange(n) - first + 1, out=env_ptr[1:])
    return inv, env_ptr


def affordable_iterations(factor_flops, factor_entries, matrix_entries, n) -> int:
    """Conjugate-gradient iterations that cost as much as a factorisation of ``factor_flops``.

    An iteration as `fluid._solver.Solver._pcg` does it: a solve with a factor of
    ``factor_entries``, two products with a matrix of ``matrix_entries`` (the update and the
    true residual), eight vector operations of length ``n``. 0 below two (a reuse that can
    afford one iteration is not worth trying).
    """
    k = int(factor_flops / (2.0 * factor_entries + 4.0 * matrix_entries + 8.0 * n))
    return k if k >= 2 else 0


class EnvelopeCholesky:
    """``A = P^T L L^T P`` of a symmetric positive definite ``a`` (CSR, both triangles).

    ``order``: ``(perm, first, flops)`` from `envelope_cost` (computed if None). Raises
    `numpy.linalg.LinAlgError` when ``a`` is not positive definite. ``solve(b)`` as SuperLU's.
    """

    def __init__(self, a: sp.csr_matrix, order=None):
        perm, first, flops = order if order is not None else envelope_cost(a)
        n = perm.size
        inv, env_ptr = layout(perm, first)
        env = np.empty(int(env_ptr[-1]))
        inv_diag = np.empty(n)
        indptr = np.asarray(a.indptr, dtype=np.int64)
        indices = np.asarray(a.indices, dtype=np.int64)
        data = np.asarray(a.data, dtype=np.float64)
        ok = _factor(indptr, indices, data, perm, inv, first, env_ptr, env, inv_diag)
        if not ok:
            raise np.linalg.LinAlgError("matrix is not positive definite")
        self.perm, self.first, self.env_ptr, self.env = perm, first, env_ptr, env
        self.inv_diag = inv_diag
        self.shape = a.shape
        self.flops = flops + a.nnz  # the factorisation's multiply-adds, with filling it

    def affordable_iterations(self, matrix_entries: int) -> int:
        """`affordable_iterations` of this factorisation, for a matrix of ``matrix_entries``."""
        return affordable_iterations(self.flops, self.nnz, matrix_entries, self.perm.size)

    @property
    def nnz(self) -> int:
        """Stored entries of the factor (its envelope)."""
        return int(self.env.size)

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = np.empty(self.perm.size)
        b = np.asarray(b, dtype=np.float64)
        _solve(self.perm, self.first, self.env_ptr, self.env, self.inv_diag, b, x)
        return x
