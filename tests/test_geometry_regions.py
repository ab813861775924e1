"""Region selections: holes cut in lattices are as symmetric as the lattice."""

import numpy as np
import pytest

from particle_lattice import geometry
from particle_lattice.geometry import regions


def _hole(tolerance, monkeypatch, radius_spacings=10.0):
    monkeypatch.setattr(regions, "CIRCLE_TOLERANCE", tolerance)
    pk = geometry.triangular_lattice(41, 41, 0.5, origin=(0.1, 0.3))  # spacing 1 [m]
    centre = pk.position[20 * 41 + 20]  # a lattice site in the middle
    kept_pk, kept = geometry.remove_in_circles(pk, [centre], [radius_spacings])
    removed = np.setdiff1d(np.arange(pk.n), kept)
    rel = pk.position - centre
    return rel, removed, kept


@pytest.mark.parametrize("radius", [6.0, 10.0, 13.0])
def test_hole_in_a_lattice_is_mirror_symmetric(radius, monkeypatch):
    rel, removed, kept = _hole(regions.CIRCLE_TOLERANCE, monkeypatch, radius)
    key = {tuple(np.round(v, 6)) for v in rel[removed]}
    for sx, sy in ((-1, 1), (1, -1), (-1, -1)):
        assert {(round(sx * x, 6) + 0.0, round(sy * y, 6) + 0.0) for x, y in key} == {
            (x + 0.0, y + 0.0) for x, y in key
        }
    # sites on the circle (within round-off) are kept, all of them
    d = np.linalg.norm(rel, axis=1)
    on = np.flatnonzero(np.abs(d - radius) < 1e-6 * radius)
    assert on.size >= 6
    assert np.all(np.isin(on, kept))
    assert np.all(d[removed] < radius)


def test_without_the_tolerance_the_hole_is_lopsided(monkeypatch):
    # the defect the tolerance removes: sites at exactly 10 spacings fall either way
    rel, removed, _ = _hole(0.0, monkeypatch, 10.0)
    key = {tuple(np.round(v, 6)) for v in rel[removed]}
    mirrored = {(round(-x, 6) + 0.0, y + 0.0) for x, y in key}
    assert mirrored != {(x + 0.0, y + 0.0) for x, y in key}


def test_remove_in_circles_validation():
    pk = geometry.triangular_lattice(5, 5, 0.5)
    with pytest.raises(ValueError, match="radii must be > 0"):
        geometry.remove_in_circles(pk, [[0.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match=r"centres must be \(k, 2\)"):
        geometry.remove_in_circles(pk, [[0.0, 0.0, 0.0]], [1.0])
