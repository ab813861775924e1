"""Blastholes in a vertical section: slots (capsules) in the packing, their wall and charge."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice import coupling, geometry
from particle_lattice.coupling import blast as bl
from particle_lattice.coupling import exchange as ex
from particle_lattice.coupling.build import build_scene
from particle_lattice.coupling.examples import SIZES, example_sizes, example_text


def _axis_frame_distance(x, centre, length, angle_deg):
    """Distance to the axis written in the axis's frame (not the projection of the module)."""
    th = math.radians(angle_deg)
    t = np.array([math.sin(th), math.cos(th)])  # along the axis
    n = np.array([math.cos(th), -math.sin(th)])  # across it
    rel = np.asarray(x) - np.asarray(centre)
    u, w = rel @ t, rel @ n
    beyond = np.maximum(np.abs(u) - 0.5 * length, 0.0)
    return np.hypot(beyond, w)


@settings(max_examples=40, deadline=None)
@given(
    cx=st.floats(0.0, 0.3),
    cy=st.floats(0.0, 0.3),
    length=st.floats(0.0, 0.3),
    angle=st.floats(-90.0, 90.0),
    radius=st.floats(0.004, 0.05),
    seed=st.integers(0, 2**16),
)
def test_capsule_cut_removes_exactly_the_centres_within_the_radius_of_the_segment(
    cx, cy, length, angle, radius, seed
):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 0.3, size=(400, 2))
    pk = geometry.Packing(x, np.full(400, 0.001))
    kept_pk, kept = geometry.remove_in_capsules(pk, [(cx, cy)], [radius], [length], [angle])
    d = _axis_frame_distance(x, (cx, cy), length, angle)
    clear = np.abs(d - radius) > 1e-9 * radius + 1e-12  # off the rim (round-off decides there)
    removed = np.ones(400, dtype=bool)
    removed[kept] = False
    np.testing.assert_array_equal(removed[clear], (d < radius)[clear])
    np.testing.assert_array_equal(kept_pk.position, x[kept])


def test_a_capsule_of_length_zero_is_the_circle_bit_for_bit():
    pk = geometry.triangular_lattice(40, 40, 0.005)
    centres, radii = [(0.1, 0.09), (0.31, 0.2)], [0.021, 0.0153]
    a, ka = geometry.remove_in_circles(pk, centres, radii)
    b, kb = geometry.remove_in_capsules(pk, centres, radii, [0.0, 0.0], [0.0, 37.0])
    np.testing.assert_array_equal(ka, kb)
    np.testing.assert_array_equal(a.position, b.position)
    h = bl.Blasthole((0.0, 0.0), 0.15, charge_radius=0.1)
    assert not h.is_slot
    assert h.charge_area() == math.pi * 0.1 * 0.1
    assert h.peak_pressure == h.explosive.hole_pressure(0.1, 0.15)


def _scene_text(extra: str) -> str:
    return f"""
[scene]
name = "slot"
thickness = 1.0

[packing]
kind = "triangular"
radius = 0.005
nx = 40
ny = 60

[material]
kind = "continuum"
young = 60e9
poisson = 0.25
density = 2700.0
tensile_strength = 10e6
cohesion = 30e6
friction_angle = 45.0

[[blastholes]]
centre = [0.2, 0.26]
radius = 0.016
{extra}

[blast]
peak = 3e8
gas_into_cracks = false

[run]
steps = 1
"""


def test_a_scene_hole_with_length_zero_builds_the_packing_of_before():
    old = build_scene(coupling.parse_scene(_scene_text("")))
    new = build_scene(coupling.parse_scene(_scene_text("length = 0.0\nangle = 0.0")))
    np.testing.assert_array_equal(old.model.particles.position, new.model.particles.position)
    np.testing.assert_array_equal(old.model.bonds.i, new.model.bonds.i)
    slot = build_scene(coupling.parse_scene(_scene_text("length = 0.2\nangle = 10.0")))
    assert slot.blast.holes[0].is_slot
    assert slot.blast.holes[0].angle == 10.0
    # the scene's lattice prediction (regions are checked against it) is the built packing
    left = coupling.scene.remaining_centres(slot.scene)
    assert left.shape[0] == slot.model.particles.n


def _slot_mesh(length, angle, r=0.005, hole=0.016):
    pk = geometry.triangular_lattice(80, 110, r)
    centre = pk.position.mean(axis=0)
    pk, _ = geometry.remove_in_capsules(pk, [centre], [hole], [length], [angle])
    return pk, centre, geometry.delaunay_mesh(pk)


@pytest.mark.parametrize("angle", [0.0, 20.0, -55.0])
def test_uniform_pressure_on_a_slot_wall_balances_and_pushes_each_long_side_with_p_l_t(angle):
    length, hole, r, thickness, p = 0.5, 0.016, 0.005, 0.7, 2.0e8
    pk, centre, mesh = _slot_mesh(length, angle, r, hole)
    loop = bl.hole_wall_loop(mesh, centre)
    # the wall is the slot's rim: every wall centre within one spacing outside the radius,
    # and the loop spans the whole axis
    d = _axis_frame_distance(pk.position[loop], centre, length, angle)
    assert d.min() >= hole * (1 - 1e-9)
    assert d.max() < hole + 2 * r
    th = math.radians(angle)
    along = np.array([math.sin(th), math.cos(th)])
    across = np.array([math.cos(th), -math.sin(th)])
    rel = pk.position[loop] - centre
    u, w = rel @ along, rel @ across
    assert u.min() < -0.5 * length - hole
    assert u.max() > 0.5 * length + hole
    zero = np.zeros(mesh.n_nodes)
    pb = ex.boundary_face_pressure(mesh, zero, ambient=0.0, faces=[(loop, p)])
    force = ex.pressure_forces(mesh, zero, pb, thickness)
    # a closed wall under a uniform pressure: the face vectors L n close (round-off only)
    scale = p * length * thickness
    assert np.linalg.norm(force.sum(axis=0)) < 1e-10 * scale
    for side in (1.0, -1.0):
        nodes = loop[(np.abs(u) <= 0.5 * length) & (side * w > 0)]
        f = force[nodes].sum(axis=0)
        # the faces owned by the side's nodes run along the axis between the first and the
        # last of them, give or take half a boundary side (at most one spacing 2 r) at each
        # end: |F - P L t| <= 2 (2 r) P t, 8 % of P L t here; the zig-zag of the lattice
        # along a slanted wall tilts F by at most one spacing over L
        assert side * (f @ across) == pytest.approx(scale, abs=2 * 2 * r * p * thickness)
        assert abs(f @ along) <= 2 * r * p * thickness


def test_slot_charge_area_and_validation_name_the_parameter():
    h = bl.Blasthole((0.0, 0.0), 0.15, length=10.7, charge_radius=0.1)
    assert h.is_slot
    assert h.charge_area() == pytest.approx(2 * 0.1 * 10.7 + math.pi * 0.01, rel=1e-15)
    assert h.hole_area() == pytest.approx(2 * 0.15 * 10.7 + math.pi * 0.15**2, rel=1e-15)
    # the prescribed laws' peak is the real cylindrical hole's (docs/blasting.md)
    assert h.peak_pressure == h.explosive.hole_pressure(0.1, 0.15)
    st_ = bl.HoleState(h, np.arange(3), 1e5, 2.0)
    assert st_.charge_mass == pytest.approx(800.0 * h.charge_area() * 2.0, rel=1e-15)
    with pytest.raises(ValueError, match=r"Blasthole.length .* >= 0 .*got -1"):
        bl.Blasthole((0.0, 0.0), 0.15, length=-1.0)
    with pytest.raises(ValueError, match=r"Blasthole.angle must be in \[-90, 90\].*got 95"):
        bl.Blasthole((0.0, 0.0), 0.15, length=1.0, angle=95.0)
    with pytest.raises(ValueError, match="capsule angle must be in"):
        geometry.remove_in_capsules(
            geometry.triangular_lattice(4, 4, 0.01), [(0, 0)], [0.01], [1.0], [91.0]
        )


def test_scene_refuses_crossing_slots_and_a_slot_outside_the_packing():
    crossing = _scene_text("length = 0.2\n") + (
        "\n[[blastholes]]\ncentre = [0.2, 0.26]\nradius = 0.016\nlength = 0.2\nangle = 90.0\n"
    )
    with pytest.raises(coupling.SceneError, match="overlaps blastholes\\[0\\]: axes 0 m apart"):
        coupling.parse_scene(crossing)
    # parallel slots 0.05 m apart: their axes are, and the radii add to 0.032: accepted
    parallel = _scene_text("length = 0.2\n") + (
        "\n[[blastholes]]\ncentre = [0.25, 0.26]\nradius = 0.016\nlength = 0.2\n"
    )
    assert len(coupling.parse_scene(parallel).blastholes) == 2
    outside = _scene_text("length = 0.2\n").replace("centre = [0.2, 0.26]", "centre = [0.2, 0.8]")
    with pytest.raises(coupling.SceneError, match="lies outside the packing"):
        coupling.parse_scene(outside)


def test_bench_section_design_holes_stemming_and_sub_drill():
    scene = coupling.parse_scene(example_text("bench-section"))
    top = max(coupling.scene.lattice_centres(scene.packing)[:, 1])
    floor, face = 5.0, 28.0
    assert top - floor == pytest.approx(15.0, abs=0.1)  # bench height
    xs = sorted(h.centre[0] for h in scene.blastholes)
    assert face - xs[1] == pytest.approx(7.0)
    assert xs[1] - xs[0] == pytest.approx(7.0)
    for h in scene.blastholes:
        assert h.length > 0
        assert h.angle == 0.0
        assert 2 * h.radius == pytest.approx(0.3)
        assert h.spacing == 8.0  # the plan view's spacing along the rows
        bottom = h.centre[1] - 0.5 * h.length - h.radius
        column = h.length + 2 * h.radius
        assert bottom == pytest.approx(floor - 1.0)  # 1 m of sub-drill
        assert column == pytest.approx(11.0)  # the charge column
        assert top - (bottom + column) == pytest.approx(5.0, abs=0.1)  # stemming (rock)
    delays = sorted(h.delay for h in scene.blastholes)
    assert delays == [0.0, pytest.approx(1e-4)]
    assert scene.blast.gas_into_cracks is False
    assert len(scene.joints) == 1


@pytest.mark.parametrize(("size", "factor"), [("medium", math.sqrt(0.5)), ("fine", 0.5)])
def test_example_sizes_scale_the_radius_over_the_same_domain(size, factor):
    for name, sizes in SIZES.items():
        if size not in sizes:
            continue
        assert example_sizes(name).index(size) > 0
        coarse = tomllib.loads(example_text(name))["packing"]
        other = tomllib.loads(example_text(name, size))
        pk = other["packing"]
        assert pk["radius"] == pytest.approx(coarse["radius"] * factor, rel=1e-12)
        assert (
            other["scene"]["name"] == f"{tomllib.loads(example_text(name))['scene']['name']}-{size}"
        )
        # the same domain to within one spacing of either lattice
        for n, step in (("nx", 2.0), ("ny", math.sqrt(3.0))):
            extent_c = (coarse[n] - 1) * step * coarse["radius"]
            extent_o = (pk[n] - 1) * step * pk["radius"]
            assert abs(extent_o - extent_c) <= step * coarse["radius"]
    assert example_sizes("bench-section") == ("coarse", "medium", "fine")


def test_a_slot_for_a_row_of_holes_carries_the_row_s_force_and_charge_per_metre():
    # a row of 300 mm holes 8 m apart, 11 m columns (axis 10.7 m), seen as one slot
    r, axis, s = 0.15, 10.7, 8.0
    h = bl.Blasthole((0.0, 0.0), r, length=axis, spacing=s)
    assert h.row_factor == pytest.approx(2 * r / s, rel=1e-15)
    # the wall force on one long side per metre of the row: the slot's P' L equals the
    # hole's P (2 r) L (its wall pushed apart over its diameter) once every S
    assert h.peak_pressure * axis == pytest.approx(h.hole_pressure * 2 * r * axis / s, rel=1e-15)
    assert h.hole_pressure == h.explosive.borehole_pressure
    # the gas charge is the row's charge per metre of the row: one column every S
    column = math.pi * r * r * (axis + 2 * r)
    assert h.charge_area() == pytest.approx(column / s, rel=1e-15)
    assert bl.HoleState(h, np.arange(3), 1e5, 1.0).charge_mass == pytest.approx(
        800.0 * column / s, rel=1e-15
    )
    with pytest.raises(ValueError, match="Blasthole.spacing applies to a slot"):
        bl.Blasthole((0.0, 0.0), r, spacing=s)
    with pytest.raises(
        ValueError, match=r"Blasthole.spacing must be a finite number > 0.3 \[m\], got 0.2"
    ):
        bl.Blasthole((0.0, 0.0), r, length=axis, spacing=0.2)
    with pytest.raises(coupling.SceneError, match=r"blastholes\[0\].spacing.*hole diameter"):
        coupling.parse_scene(_scene_text("spacing = 8.0"))


def test_bench_section_walls_span_the_charge_columns_and_feel_the_row_pressure(tmp_path):
    # the example on 100 mm disks (a quarter of the coarse count): each slot is a hole of the
    # fluid mesh whose wall runs along the whole charge column, loaded at 2 r_h / S of the
    # borehole pressure once fired
    data = tomllib.loads(example_text("bench-section"))
    data["packing"].update(radius=0.1, nx=141, ny=117)
    data["run"] = {"steps": 1}
    data.pop("output", None)
    from particle_lattice.coupling.sweep import _dump_toml

    text = _dump_toml(data)
    run = coupling.SceneRun(coupling.parse_scene(text), text, str(tmp_path / "s.h5"))
    x = run.sim.model.particles.position
    for h in run.sim.holes:
        wall = x[h.wall]
        bottom = h.hole.centre[1] - 0.5 * h.hole.length - h.hole.radius
        top = h.hole.centre[1] + 0.5 * h.hole.length + h.hole.radius
        assert wall[:, 1].min() < bottom + 0.2
        assert wall[:, 1].max() > top - 0.2
        assert np.all(np.abs(wall[:, 0] - h.hole.centre[0]) < h.hole.radius + 0.2)
        assert h.peak == pytest.approx(1.6e9 * 0.3 / 8.0, rel=1e-12)


def test_an_example_without_a_medium_size_names_the_sizes_it_has():
    with pytest.raises(ValueError, match="has no size 'medium'; it has: coarse, fine"):
        example_text("bench-blast", "medium")
