"""Envelope Cholesky of the gas block: exact solves of SPD graph matrices, refusal otherwise."""

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice.fluid._envelope import EnvelopeCholesky, envelope_cost


def _graph_matrix(n, edges, weights, diagonal):
    """``diag(diagonal) + L`` of a weighted graph (``L`` its Laplacian), CSR."""
    i, j = np.asarray(edges, dtype=np.int64).reshape(-1, 2).T
    w = np.asarray(weights, dtype=np.float64)
    rows, cols = np.concatenate([i, j]), np.concatenate([j, i])
    off = sp.coo_matrix((np.concatenate([-w, -w]), (rows, cols)), shape=(n, n))
    lap = off - sp.diags(np.asarray(off.sum(axis=1)).ravel())
    return (lap + sp.diags(diagonal)).tocsr()


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 60), st.integers(0, 2**31 - 1), st.floats(1e-6, 1e6))
def test_solves_chains_with_branches_and_loops_to_round_off(n, seed, stiffness):
    """Random trees plus a few loops (cracks that branch and meet), storage on the diagonal."""
    rng = np.random.default_rng(seed)
    edges = [(k, int(rng.integers(0, k))) for k in range(1, n)]
    edges += [tuple(rng.choice(n, 2, replace=False)) for _ in range(n // 5)]
    weights = stiffness * rng.uniform(0.01, 1.0, len(edges))
    a = _graph_matrix(n, edges, weights, rng.uniform(1e-3, 1.0, n))
    # a random numbering: the ordering must not depend on it
    p = rng.permutation(n)
    a = a[p][:, p].tocsr()
    b = rng.standard_normal(n)
    x = EnvelopeCholesky(a).solve(b)
    np.testing.assert_allclose(x, np.linalg.solve(a.toarray(), b), rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(x)))  # fmt: skip
    assert np.linalg.norm(a @ x - b) <= 1e-10 * np.linalg.norm(b) * max(1.0, stiffness)


def test_a_chain_costs_what_its_entries_do():
    """A path graph in any numbering: reverse Cuthill-McKee finds width 1, no fill."""
    n = 500
    rng = np.random.default_rng(0)
    p = rng.permutation(n)
    a = _graph_matrix(n, [(p[k], p[k + 1]) for k in range(n - 1)], np.ones(n - 1), np.ones(n))
    _, _, flops = envelope_cost(a)
    assert flops == n - 1
    assert EnvelopeCholesky(a).nnz == 2 * n - 1


def test_refuses_a_matrix_that_is_not_positive_definite():
    a = _graph_matrix(3, [(0, 1), (1, 2)], [1.0, 1.0], [0.0, 0.0, 0.0])  # singular Laplacian
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        EnvelopeCholesky(a)
