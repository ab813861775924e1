"""Tests of `geometry.random_packing`: invariants a dense random disk packing must satisfy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice.geometry import RECOMMENDED_BOND_GAP, find_bonds, morton_order, random_packing
from particle_lattice.geometry.random_packing import packing_fraction


def box_for(n_disks, radius_min, radius_max, aspect=1.0):
    """Width and height of a box that holds about ``n_disks`` disks."""
    mean_sq = (radius_min**2 + radius_min * radius_max + radius_max**2) / 3.0
    area = n_disks * np.pi * mean_sq / 0.84
    return np.sqrt(area * aspect), np.sqrt(area / aspect)


def max_relative_overlap(packing):
    """Largest pair overlap divided by the smaller radius of the pair (negative: gaps only)."""
    bonds = find_bonds(packing, 0.0)
    if bonds.size == 0:
        return -np.inf
    x, r = packing.position, packing.radius
    i, j = bonds[:, 0], bonds[:, 1]
    d = np.linalg.norm(x[j] - x[i], axis=1)
    return float(np.max((r[i] + r[j] - d) / np.minimum(r[i], r[j])))


def interior_coordination(packing, width, height, radius_max):
    """Mean number of bonds (at the recommended gap) of disks >= 2 radius_max from the edges.

    Rattlers (fewer than 3 contacts: a disk that no force network holds in 2D, free in its
    cage) are left out, as the jamming literature counts coordination: a small monodisperse
    box (seed 10226, 60 disks) had 2 of 27 interior disks with no contact at all, which took
    the mean to 3.33 while the jammed network's was 3.74.
    """
    bonds = find_bonds(packing, RECOMMENDED_BOND_GAP)
    degree = np.bincount(bonds.ravel(), minlength=packing.n)
    x = packing.position
    m = 2.0 * radius_max
    interior = (x[:, 0] >= m) & (x[:, 0] <= width - m) & (x[:, 1] >= m) & (x[:, 1] <= height - m)
    interior &= degree >= 3
    return float(degree[interior].mean()), int(interior.sum())


def check_invariants(packing, width, height, radius_min, radius_max, tol=1e-3):
    x, r = packing.position, packing.radius
    assert packing.n > 0
    assert np.all(r >= radius_min * (1 - 1e-12))
    assert np.all(r <= radius_max * (1 + 1e-12))
    slack = 1e-9 * radius_min
    assert np.all(x[:, 0] - r >= -slack)
    assert np.all(x[:, 1] - r >= -slack)
    assert np.all(x[:, 0] + r <= width + slack)
    assert np.all(x[:, 1] + r <= height + slack)
    assert max_relative_overlap(packing) <= tol
    # Morton order: sorting again changes nothing
    np.testing.assert_array_equal(morton_order(x), np.arange(packing.n))


@pytest.fixture(scope="module")
def medium_packing():
    width, height = box_for(600, 1e-3, 1.5e-3)
    return random_packing(width, height, 1e-3, 1.5e-3, seed=3), width, height


def test_reproducible_from_seed():
    width, height = box_for(150, 0.01, 0.02)
    a = random_packing(width, height, 0.01, 0.02, seed=7)
    b = random_packing(width, height, 0.01, 0.02, seed=7)
    c = random_packing(width, height, 0.01, 0.02, seed=8)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.radius, b.radius)
    assert a.n != c.n or not np.array_equal(a.position, c.position)


def test_generator_seed_accepted():
    width, height = box_for(80, 1.0, 1.2)
    a = random_packing(width, height, 1.0, 1.2, seed=np.random.default_rng(5))
    b = random_packing(width, height, 1.0, 1.2, seed=np.random.default_rng(5))
    np.testing.assert_array_equal(a.position, b.position)


def test_medium_packing_invariants_density_and_coordination(medium_packing):
    packing, width, height = medium_packing
    check_invariants(packing, width, height, 1e-3, 1.5e-3)
    assert 0.80 <= packing_fraction(packing, width, height) <= 0.87
    z, n_interior = interior_coordination(packing, width, height, 1.5e-3)
    assert n_interior > 200
    assert z >= 4.0


def test_radii_spread_over_the_range(medium_packing):
    packing, _, _ = medium_packing
    r = packing.radius
    # uniform in radius: the range is covered and the mean sits near the middle
    assert r.min() < 1.05e-3
    assert r.max() > 1.45e-3
    assert abs(r.mean() - 1.25e-3) < 0.05e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_ratio_one_to_three(seed):
    width, height = box_for(500, 0.5, 1.5, aspect=1.5)
    packing = random_packing(width, height, 0.5, 1.5, seed=seed)
    check_invariants(packing, width, height, 0.5, 1.5)
    assert packing.radius.max() / packing.radius.min() > 2.8
    z, _ = interior_coordination(packing, width, height, 1.5)
    assert z >= 4.0
    assert packing_fraction(packing, width, height) >= 0.80


def test_equal_radii():
    width, height = box_for(200, 1.0, 1.0)
    packing = random_packing(width, height, 1.0, 1.0, seed=2)
    check_invariants(packing, width, height, 1.0, 1.0)
    np.testing.assert_allclose(packing.radius, 1.0)
    z, _ = interior_coordination(packing, width, height, 1.0)
    assert z >= 4.0


def test_overlap_tolerance_is_respected():
    width, height = box_for(200, 1.0, 2.0)
    packing = random_packing(width, height, 1.0, 2.0, seed=4, overlap_tolerance=1e-5)
    assert max_relative_overlap(packing) <= 1e-5


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"radius_max": 3.5}, "radius_max / radius_min"),
        ({"radius_max": 0.9}, "radius_max / radius_min"),
        ({"radius_min": -1.0}, "radius_min"),
        ({"radius_min": float("nan")}, "radius_min"),
        ({"width": 0.0}, "width"),
        ({"height": float("inf")}, "height"),
        ({"width": 3.0}, "width"),
        ({"overlap_tolerance": 0.0}, "overlap_tolerance"),
        ({"overlap_tolerance": 0.5}, "overlap_tolerance"),
        ({"max_disks": 10}, "max_disks"),
    ],
)
def test_bad_parameters_refused(kwargs, name):
    args = {"width": 20.0, "height": 20.0, "radius_min": 1.0, "radius_max": 1.5}
    args.update(kwargs)
    with pytest.raises(ValueError, match=None) as info:
        random_packing(**args)
    message = str(info.value)
    assert name in message
    assert "got" in message


def test_ratio_message_names_range():
    with pytest.raises(ValueError, match=r"radius_max / radius_min must be in \[1, 3\], got 4"):
        random_packing(40.0, 40.0, 1.0, 4.0)


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    ratio=st.floats(1.0, 3.0),
    n_disks=st.integers(60, 150),
    aspect=st.floats(0.5, 2.0),
)
def test_property_invariants(seed, ratio, n_disks, aspect):
    radius_min = 0.1
    radius_max = ratio * radius_min
    width, height = box_for(n_disks, radius_min, radius_max, aspect)
    if min(width, height) < 4.0 * radius_max:
        width, height = max(width, 4.0 * radius_max), max(height, 4.0 * radius_max)
    packing = random_packing(width, height, radius_min, radius_max, seed=seed)
    check_invariants(packing, width, height, radius_min, radius_max)
    assert packing_fraction(packing, width, height) >= 0.60
    # small boxes are mostly boundary: only a loose bound on the interior coordination
    z, n_interior = interior_coordination(packing, width, height, radius_max)
    if n_interior >= 10:
        assert z >= 3.5
