"""Blastholes: explosive pressures, pressure laws, the hole's wall in the mesh, its gas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice import geometry
from particle_lattice.coupling import blast as bl


def test_borehole_pressure_of_anfo_is_in_the_quoted_range():
    # rho VOD^2 / 8: ANFO 800 kg/m^3 at 4000 m/s -> 1.6 GPa (docs/blasting.md: 1.2-2.2 GPa)
    anfo = bl.EXPLOSIVES["anfo"]
    assert anfo.borehole_pressure == pytest.approx(800 * 4000**2 / 8, rel=1e-15)
    assert 1.2e9 <= anfo.borehole_pressure <= 2.2e9
    emulsion = bl.EXPLOSIVES["emulsion"]
    assert 2.8e9 <= emulsion.borehole_pressure <= 5.3e9


def test_decoupling_follows_the_volume_ratio_law():
    e = bl.Explosive("x", 1000.0, 4000.0, gamma=1.4)
    # charge radius half the hole's: volume ratio 1/4, pressure ratio (1/4)^1.4
    assert e.hole_pressure(0.025, 0.05) == pytest.approx(e.borehole_pressure * 0.25**1.4)
    assert e.hole_pressure(None, 0.05) == e.borehole_pressure
    # the same law as the products' gas expanding from the charge volume into the hole
    gas = bl.products_gas(e)
    assert float(gas.pressure_at(0.25)) == pytest.approx(e.hole_pressure(0.025, 0.05))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(density=50.0), "density"),
        (dict(detonation_velocity=2e4), "detonation_velocity"),
        (dict(gamma=3.0), "gamma"),
    ],
)
def test_explosive_refuses_out_of_range_values(kwargs, name):
    base = dict(name="x", density=800.0, detonation_velocity=4000.0)
    base.update(kwargs)
    with pytest.raises(ValueError, match=name):
        bl.Explosive(**base)


def test_linear_decay_and_two_exponential_shapes():
    lin = bl.LinearDecay(decay_time=1e-3)
    assert lin.shape(-1e-9) == 0.0
    assert lin.shape(0.0) == 1.0
    assert lin.shape(0.25e-3) == pytest.approx(0.75)
    assert lin.shape(1e-3) == 0.0
    two = bl.TwoExponential(decay_time=1e-3, rise_time=1e-4)
    tp = two.peak_time
    assert two.shape(tp) == pytest.approx(1.0, rel=1e-14)
    assert two.shape(0.9 * tp) < 1.0
    assert two.shape(1.1 * tp) < 1.0
    assert tp == pytest.approx(math.log(10.0) / (1e4 - 1e3))
    with pytest.raises(ValueError, match="rise_time"):
        bl.TwoExponential(decay_time=1e-4, rise_time=1e-3)


def test_hole_fires_at_its_delay_and_is_ambient_before():
    hole = bl.Blasthole((0.0, 0.0), 0.05, law=bl.LinearDecay(1e-3, peak=1e9), delay=1e-4)
    s = bl.HoleState(hole, np.arange(3), ambient=1e5, thickness=1.0)
    assert s.value(0.5e-4) == 1e5
    assert s.value(1e-4) == pytest.approx(1e9)
    assert s.value(1e-4 + 0.5e-3) == pytest.approx(1e5 + 0.5 * (1e9 - 1e5))


def _holed_lattice(n=24, hole=3.2, r=0.005):
    pk = geometry.triangular_lattice(n, n, r)
    centre = pk.position.mean(axis=0)
    pk, _ = geometry.remove_in_circles(pk, [centre], [hole * 2 * r])
    return pk, centre


def test_wall_loop_encloses_the_hole_and_its_void_is_the_polygon_less_the_sectors():
    pk, centre = _holed_lattice()
    mesh = geometry.delaunay_mesh(pk)
    loop = bl.hole_wall_loop(mesh, centre)
    d = np.linalg.norm(pk.position[loop] - centre, axis=1)
    # the wall disks are the nearest to the hole: within one spacing of its edge
    assert d.min() >= 3.2 * 0.01
    assert d.max() < 3.2 * 0.01 + 0.0101
    # every loop side is a mesh boundary side
    assert set(loop.tolist()) <= set(mesh.boundary_nodes.tolist())
    # void = polygon area - sum of sectors; with equal radii the interior angles of a simple
    # polygon sum to (m - 2) pi, so the sectors sum to (m - 2) pi r^2 / 2
    x = pk.position[loop]
    poly = 0.5 * abs(np.dot(x[:, 0], np.roll(x[:, 1], -1)) - np.dot(np.roll(x[:, 0], -1), x[:, 1]))
    m = loop.size
    expected = poly - (m - 2) * math.pi * 0.005**2 / 2
    assert bl.hole_void_area(pk.position, pk.radius, loop) == pytest.approx(expected, rel=1e-12)


def test_wall_loop_refuses_a_centre_in_the_rock():
    pk, centre = _holed_lattice()
    mesh = geometry.delaunay_mesh(pk)
    with pytest.raises(ValueError, match="no hole of the fluid mesh"):
        bl.hole_wall_loop(mesh, centre + np.array([0.08, 0.0]))


@settings(max_examples=20, deadline=None)
@given(
    angle=st.floats(0, 2 * math.pi),
    shift=st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
)
def test_void_area_is_invariant_under_rigid_motion(angle, shift):
    pk, centre = _holed_lattice(n=16, hole=2.2)
    mesh = geometry.delaunay_mesh(pk)
    loop = bl.hole_wall_loop(mesh, centre)
    c, s = math.cos(angle), math.sin(angle)
    x = pk.position @ np.array([[c, s], [-s, c]]) + np.asarray(shift)
    a0 = bl.hole_void_area(pk.position, pk.radius, loop)
    assert bl.hole_void_area(x, pk.radius, loop) == pytest.approx(a0, rel=1e-9)


def test_explosion_gas_in_a_closed_hole_expands_polytropically():
    e = bl.Explosive("x", 1000.0, 4000.0, gamma=1.3)
    hole = bl.Blasthole((0.0, 0.0), 0.05, law=bl.ExplosionGas(), explosive=e, charge_radius=0.03)
    t = 0.1
    s = bl.HoleState(hole, np.arange(3), ambient=1e5, thickness=t)
    v0 = math.pi * 0.05**2 * t
    s.update(0.0, v0)
    assert s.fired
    assert s.mass == pytest.approx(1000.0 * math.pi * 0.03**2 * t)
    assert s.pressure == pytest.approx(e.hole_pressure(0.03, 0.05), rel=1e-12)
    # the hole doubles its volume adiabatically: p falls by 2^gamma
    p1 = s.pressure
    s.update(1e-5, 2 * v0)
    assert s.pressure == pytest.approx(p1 / 2**1.3, rel=1e-12)
    # trapezoid work of the expansion
    assert s.work == pytest.approx(0.5 * (p1 + s.pressure) * v0)


def test_explosion_gas_fires_as_an_inflow_of_the_charge_mass():
    e = bl.EXPLOSIVES["anfo"]
    hole = bl.Blasthole((0.0, 0.0), 0.05, law=bl.ExplosionGas(), explosive=e, delay=1e-4)
    s = bl.HoleState(hole, np.arange(4), ambient=1e5, thickness=1.0)
    s.before_flow(0.5e-4, 1e-6)
    assert not s.fired
    assert s.inflow(0.5e-4) == 0.0
    s.before_flow(1e-4 - 0.5e-6, 1e-6)  # the step that reaches the delay
    assert s.fired
    # rate [m^3/s at rho_e] times the step times rho_e is the charge
    assert s.inflow(1e-4) * 1e-6 * e.density == pytest.approx(s.charge_mass, rel=1e-14)
    s.before_flow(1e-4 + 0.5e-6, 1e-6)
    assert s.inflow(1e-4) == 0.0  # once


def test_hole_damage_counts_cracks_and_the_crushed_zone():
    # a synthetic pattern: all bonds broken within 2 hole radii, four radial cracks beyond
    a, h = 0.05, 0.005
    pts, broken = [], []
    for rho in np.arange(a, 8 * a, h / 2):
        for phi in np.arange(0, 2 * np.pi, h / rho):
            pts.append((rho * math.cos(phi), rho * math.sin(phi)))
            crack = min(abs(((phi + np.pi / 4) % (np.pi / 2)) - np.pi / 4), 1.0) * rho < h
            broken.append(rho < 2 * a or (crack and rho < 6 * a))
    x = np.asarray(pts)
    n = x.shape[0]
    idx = np.arange(n)
    # each point is a bond of zero length (i = j): its midpoint is the point
    d = bl.hole_damage(x, idx, idx, np.asarray(broken), (0.0, 0.0), a, 2 * h)
    _assert_damage(d, a, h, cracks=4)


def _assert_damage(d, a, h, cracks):
    """The synthetic patterns of the two tests: crushed to 2a, ``cracks`` cracks to 6a."""
    assert d.crushed_radius == pytest.approx(2 * a, abs=2 * h)
    counts = dict(zip(np.round(d.radii / a, 2), d.crack_count, strict=True))
    assert counts[3.0] == cracks
    assert counts[4.0] == cracks
    assert counts[8.0] == 0
    assert d.crack_length == pytest.approx(5 * a, abs=h)


@pytest.mark.parametrize("angle", [0.0, 30.0, -90.0])
def test_hole_damage_of_a_slot_measures_from_its_axis(angle):
    # a slot of length 4a and half-width a along `angle`: every bond broken within 2a of the
    # charge column, and six cracks to 6a from it: two along the axis beyond the ends, four
    # across it at t = +-a (two on each side)
    a, h, length = 0.05, 0.005, 0.2
    u = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
    n = np.array([-u[1], u[0]])
    g = np.arange(-0.6, 0.6, h / 2)
    t, q = (m.ravel() for m in np.meshgrid(g, g))
    rho = np.hypot(np.clip(np.abs(t) - 0.5 * length, 0.0, None), q)
    keep = rho >= a
    t, q, rho = t[keep], q[keep], rho[keep]
    crack = ((np.abs(q) < h) & (np.abs(t) > 0.5 * length)) | (
        (np.abs(np.abs(t) - a) < h) & (np.abs(q) > 0.0)
    )
    broken = (rho < 2 * a) | (crack & (rho < 6 * a))
    centre = np.array([0.3, -0.1])
    x = centre + t[:, None] * u + q[:, None] * n
    idx = np.arange(x.shape[0])
    d = bl.hole_damage(x, idx, idx, broken, centre, a, 2 * h, length=length, angle=angle)
    _assert_damage(d, a, h, cracks=6)
    # the same bonds read as a circle around the centre see no ring of the slot
    circle = bl.hole_damage(x, idx, idx, broken, centre, a, 2 * h)
    assert circle.crushed_radius > d.crushed_radius
    with pytest.raises(ValueError, match="length must be finite and >= 0"):
        bl.hole_damage(x, idx, idx, broken, centre, a, 2 * h, length=-1.0)


def test_crushed_zone_relations():
    # Kanchibotla: r0 sqrt(P / UCS); P = 1.6 GPa, UCS = 160 MPa -> sqrt(10)
    assert bl.crushed_zone_radius_kanchibotla(0.05, 1.6e9, 1.6e8) == pytest.approx(
        0.05 * math.sqrt(10.0)
    )


def test_burden_motion_weighs_by_mass_along_the_face_normal():
    x = np.zeros((4, 2))
    v = np.array([[0.0, 10.0], [0.0, 20.0], [5.0, 30.0], [0.0, -100.0]])
    m = np.array([1.0, 1.0, 2.0, 1.0])
    inside = np.array([True, True, True, False])
    b = bl.burden_motion(x, v, m, inside, (0.0, 2.0))
    assert b.mean_velocity == pytest.approx((10 + 20 + 2 * 30) / 4)
    assert b.max_velocity == 30.0
    assert b.p90_velocity == 30.0
    assert b.mass == 4.0
    with pytest.raises(ValueError, match="in_burden"):
        bl.burden_motion(x, v, m, np.zeros(4, dtype=bool), (0.0, 1.0))
