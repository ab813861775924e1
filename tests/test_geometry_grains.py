"""Macro-particle growth: partition, connectivity, reproducibility, convexity control."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from particle_lattice import geometry

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _components(n, pairs):
    a = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(a, directed=False)


def _random_graph(seed, nx, ny, keep_fraction, jitter):
    """A jittered lattice with a random subset of its bonds (possibly disconnected)."""
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(nx, ny, 1.0)
    pos = pk.position + rng.uniform(-jitter, jitter, pk.position.shape)
    pairs = geometry.find_bonds(geometry.Packing(pos, pk.radius), gap_tolerance=0.5)
    pairs = pairs[rng.random(len(pairs)) < keep_fraction]
    return pos, pairs


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    nx=st.integers(1, 14),
    ny=st.integers(1, 14),
    keep=st.floats(0.3, 1.0),
    jitter=st.floats(0.0, 0.3),
    convexity=st.floats(0.0, 1.0),
    grains_fraction=st.floats(0.0, 1.0),
)
def test_every_particle_in_exactly_one_connected_grain(
    seed, nx, ny, keep, jitter, convexity, grains_fraction
):
    pos, pairs = _random_graph(seed, nx, ny, keep, jitter)
    n = pos.shape[0]
    n_grains = 1 + int(grains_fraction * (n - 1))
    grain = geometry.grow_grains(pos, pairs, n_grains, seed=seed, convexity=convexity)
    assert grain.shape == (n,)
    assert grain.min() == 0
    n_total = int(grain.max()) + 1
    sizes = np.bincount(grain)
    assert np.all(sizes >= 1)  # ids are contiguous: every grain has a disk
    n_comp, comp = _components(n, pairs)
    # extra grains only for bond-graph components that got no random seed
    assert n_grains <= n_total <= n_grains + n_comp
    for g in range(n_total):
        members = np.flatnonzero(grain == g)
        inside = np.isin(pairs[:, 0], members) & np.isin(pairs[:, 1], members)
        local = np.searchsorted(members, pairs[inside])
        k, _ = _components(members.size, local.reshape(-1, 2))
        assert k == 1, f"grain {g} of {members.size} disks has {k} parts"
    # a grain never spans two bond-graph components
    assert np.all([np.unique(comp[grain == g]).size == 1 for g in range(n_total)])


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), convexity=st.floats(0.0, 1.0))
def test_explicit_seeds_own_their_grain(seed, convexity):
    pos, pairs = _random_graph(seed, 12, 10, 1.0, 0.1)
    rng = np.random.default_rng(seed)
    seeds = rng.choice(pos.shape[0], 7, replace=False)
    grain = geometry.grow_grains(pos, pairs, seeds=seeds, seed=seed, convexity=convexity)
    np.testing.assert_array_equal(grain[seeds], np.arange(7))
    assert grain.max() == 6  # the lattice is connected: no extra grain


def test_reproducible_from_seed():
    pk = geometry.triangular_lattice(40, 40, 0.01)
    pairs = geometry.find_bonds(pk)
    for c in (0.0, 0.4, 1.0):
        a = geometry.grow_grains(pk, pairs, 25, seed=11, convexity=c)
        b = geometry.grow_grains(pk, pairs, 25, seed=11, convexity=c)
        np.testing.assert_array_equal(a, b)
        d = geometry.grow_grains(pk, pairs, 25, seed=12, convexity=c)
        assert np.any(a != d)
    gen = geometry.grow_grains(pk, pairs, 25, seed=np.random.default_rng(11), convexity=0.4)
    np.testing.assert_array_equal(gen, geometry.grow_grains(pk, pairs, 25, seed=11, convexity=0.4))


def test_convexity_control_changes_solidity():
    pk = geometry.triangular_lattice(60, 60, 0.01)
    pairs = geometry.find_bonds(pk)
    mean = {}
    for c in (0.0, 0.5, 1.0):
        mean[c] = np.mean(
            [
                geometry.grain_solidity(
                    pk.position, geometry.grow_grains(pk, pairs, 30, seed=s, convexity=c)
                ).mean()
                for s in range(3)
            ]
        )
    # measured 0.80-0.82, 0.89-0.92 and 0.99-1.0 over seeds 0-4
    assert mean[1.0] > 0.97
    assert mean[0.0] < 0.88
    assert mean[0.0] + 0.04 < mean[0.5] < mean[1.0] - 0.04


def test_full_convexity_is_voronoi_of_the_seeds():
    pk = geometry.triangular_lattice(50, 50, 0.01)
    pairs = geometry.find_bonds(pk)
    seeds = np.random.default_rng(3).choice(pk.n, 20, replace=False)
    grain = geometry.grow_grains(pk, pairs, seeds=seeds, convexity=1.0)
    d2 = np.sum((pk.position[:, None, :] - pk.position[seeds][None]) ** 2, axis=2)
    nearest = np.argmin(d2, axis=1)
    # ties and the graph metric leave a few disks on cell boundaries to the other neighbour
    assert np.mean(nearest == grain) > 0.97
    grain0 = geometry.grow_grains(pk, pairs, seeds=seeds, convexity=0.0)
    assert np.mean(nearest == grain0) < np.mean(nearest == grain) - 0.05


def test_random_packing_grains_and_loose_grains():
    pk = geometry.random_packing(0.2, 0.2, 0.004, 0.006, seed=0)
    pairs = geometry.find_bonds(pk, geometry.RECOMMENDED_BOND_GAP)
    grain = geometry.grow_grains(pk, pairs, 12, seed=5, convexity=0.7)
    assert np.all(grain >= 0)
    cls = geometry.classify_bonds(pairs, grain)
    assert cls.dtype == np.uint8
    np.testing.assert_array_equal(cls, (grain[pairs[:, 0]] != grain[pairs[:, 1]]).astype(np.uint8))
    assert set(np.unique(cls)) == {geometry.INTRA_GRAIN, geometry.INTER_GRAIN}
    loose = geometry.drop_inter_grain_bonds(pairs, grain)
    assert len(loose) == np.count_nonzero(cls == geometry.INTRA_GRAIN)
    # without inter-grain bonds the bond graph falls apart into exactly the grains
    n_comp, comp = _components(pk.n, loose)
    assert n_comp == grain.max() + 1
    _, a = np.unique(comp, return_inverse=True)
    pairs_ab = np.unique(np.column_stack([a, grain]), axis=0)
    assert len(pairs_ab) == n_comp  # one-to-one


def test_grain_solidity_of_known_shapes():
    pk = geometry.square_lattice(9, 9, 0.5)
    x, y = pk.position.T
    # an L-shaped grain (0) and the rest (1): the L's hull holds the missing square
    grain = np.where((x < 3.0) | (y < 3.0), 0, 1)
    s = geometry.grain_solidity(pk.position, grain)
    n_l = np.count_nonzero(grain == 0)
    # hull of the L: the square 9x9 cut by the diagonal from (2,8) to (8,2)
    in_hull = np.count_nonzero(x + y <= 10.0 + 1e-9)
    assert s[0] == pytest.approx(n_l / in_hull)
    assert s[1] == pytest.approx(1.0)


def test_grow_grains_validation():
    pk = geometry.triangular_lattice(5, 5, 1.0)
    pairs = geometry.find_bonds(pk)
    with pytest.raises(ValueError, match="convexity"):
        geometry.grow_grains(pk, pairs, 3, convexity=1.5)
    with pytest.raises(ValueError, match="exactly one"):
        geometry.grow_grains(pk, pairs, 3, seeds=[0, 1])
    with pytest.raises(ValueError, match="n_grains"):
        geometry.grow_grains(pk, pairs, 0)
    with pytest.raises(ValueError, match="distinct"):
        geometry.grow_grains(pk, pairs, seeds=[1, 1])
    with pytest.raises(ValueError, match="pairs"):
        geometry.grow_grains(pk, np.array([[0, 99]]), 2)
