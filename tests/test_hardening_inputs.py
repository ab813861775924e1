"""Issue 10, section 7: random bad values for the public constructors and methods.

Each test draws bad values (NaN, inf, negative, zero where it is out of range, wrong shape,
wrong type) for one argument, asserts a `ValueError` (or the module's own subclass) whose
message names the argument, and for methods of a model that the model still steps after the
refused call, with its state unchanged. Examples are modest (small models) so the file runs in
seconds after compilation.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid
from particle_lattice.coupling.scenes import block_caving as bc

RHO, T = 2500.0, 0.01
EXAMPLES = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NAN, INF = math.nan, math.inf

non_finite = st.sampled_from([NAN, INF, -INF])
wrong_type = st.sampled_from(["1.0", None, [1.0, 2.0], {"a": 1}, object()])
wrong_type_point = st.sampled_from(["1.0", None, "ab", {"a": 1}, object(), [[1.0, 2.0]]])
negative = st.floats(max_value=-1e-300, allow_nan=False, allow_infinity=False)


def _bad(*extra):
    """NaN/inf, wrong types, and the given out-of-range strategies."""
    return st.one_of(non_finite, wrong_type, *extra)


def _not_none(value):
    return value is not None


def _model(**options):
    pk = geometry.triangular_lattice(4, 4, 0.01)
    bond = solid.BondClass(1e6, 4e5, 2e5, tensile_force=50.0, cohesion_force=50.0)
    return solid.LatticeModel.from_packing(pk, bond, RHO, T, **options)


def _refused(call, name, errors=(ValueError,)):
    """``call()`` raises one of ``errors`` naming ``name``; returns the exception."""
    with pytest.raises(errors, match=re.escape(name)) as err:
        call()
    return err.value


def _snapshot(model):
    p = model.particles
    return (model.time_step, model.time, model.step_count, p.position.copy(),
            p.velocity.copy(), p.spin.copy(), p.constraint.copy(), p.external_force.copy(),
            p.external_torque.copy(), model.bonds.force.copy())  # fmt: skip


def _unchanged_and_steps(model, before):
    after = _snapshot(model)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)
    model.step(3)
    assert model.step_count == before[2] + 3
    assert np.all(np.isfinite(model.particles.position))


# --- solid: parameter objects --------------------------------------------------------------
BOND_BAD = {
    "normal_stiffness": _bad(negative, st.just(0.0)),
    "shear_stiffness": _bad(negative),
    "rotational_stiffness": _bad(negative),
    "normal_viscosity": _bad(negative),
    "tensile_force": st.one_of(st.just(NAN), wrong_type, negative),
    "cohesion_force": st.one_of(st.just(NAN), wrong_type, negative),
    "friction_angle": _bad(negative, st.floats(90.0, 1e6)),
    "moment_factor": _bad(negative, st.floats(1.0, 1e6, exclude_min=True)),
}


@EXAMPLES
@given(data=st.data(), name=st.sampled_from(sorted(BOND_BAD)))
def test_bond_class_refuses_bad_fields(data, name):
    value = data.draw(BOND_BAD[name])
    kwargs = {"normal_stiffness": 1e6, "shear_stiffness": 4e5, name: value}
    _refused(lambda: solid.BondClass(**kwargs), name)


CONTACT_BAD = {
    "normal_stiffness": _bad(negative, st.just(0.0)),
    "shear_stiffness": _bad(negative),
    "friction_angle": _bad(negative, st.floats(90.0, 1e6)),
    "normal_viscosity": _bad(negative),
    "shear_viscosity": _bad(negative),
    "rolling_stiffness": _bad(negative),
    "rolling_friction": _bad(negative),
}


@EXAMPLES
@given(data=st.data(), name=st.sampled_from(sorted(CONTACT_BAD)))
def test_contact_law_refuses_bad_fields(data, name):
    value = data.draw(CONTACT_BAD[name])
    kwargs = {"normal_stiffness": 1e6, "shear_stiffness": 4e5, name: value}
    _refused(lambda: solid.ContactLaw(**kwargs), name)


bad_point = st.one_of(
    wrong_type_point,
    st.tuples(non_finite, st.just(0.0)),
    st.just((0.0, 0.0, 0.0)),
    st.just((0.0,)),
)


@EXAMPLES
@given(field=st.sampled_from(["start", "end", "velocity", "remove_at"]), data=st.data())
def test_wall_refuses_bad_fields(field, data):
    kwargs = {"start": (0.0, 0.0), "end": (1.0, 0.0)}
    if field == "remove_at":
        kwargs[field] = data.draw(st.one_of(st.just(NAN), wrong_type, negative))
    else:
        kwargs[field] = data.draw(bad_point)
    _refused(lambda: solid.Wall(**kwargs), field)


# --- solid: construction -------------------------------------------------------------------
FROM_PACKING_BAD = {
    "density": _bad(negative, st.just(0.0)),
    "thickness": _bad(negative, st.just(0.0)),
    "gap_tolerance": _bad(negative, st.floats(1.0, 1e6, exclude_min=True)),
    "local_damping": _bad(negative, st.floats(1.0, 1e6)),
    "check_interval": _bad(
        st.integers(-10, 0), st.floats(1.01, 9.99).filter(lambda v: not v.is_integer())
    ),
    # None is the default for time_step and skin
    "time_step": _bad(negative, st.just(0.0), st.floats(1e-3, 1e3)).filter(_not_none),
    "gravity": st.one_of(wrong_type_point, st.tuples(non_finite, st.just(0.0)), st.just((0, 0, 0))),
    "skin": _bad(negative, st.just(0.0)).filter(_not_none),
    "time": st.one_of(non_finite, wrong_type),
}


@EXAMPLES
@given(data=st.data(), name=st.sampled_from(sorted(FROM_PACKING_BAD)))
def test_from_packing_refuses_bad_options(data, name):
    value = data.draw(FROM_PACKING_BAD[name])
    pk = geometry.triangular_lattice(4, 4, 0.01)
    kwargs = {"density": RHO, "thickness": T, name: value}
    bond = solid.BondClass(1e6, 4e5, 2e5)
    _refused(lambda: solid.LatticeModel.from_packing(pk, bond, **kwargs), name)


# --- solid: methods of a model, which must still step after a refusal ------------------------
index_bad = st.one_of(
    st.lists(st.integers(-50, -1), min_size=1, max_size=3),
    st.lists(st.integers(16, 100), min_size=1, max_size=3),
    st.lists(st.floats(0.0, 15.0), min_size=1, max_size=3),
    st.sampled_from([["1"], [None], [[0, 1], [2]], np.zeros(5, dtype=bool)]),
)
velocity_bad = st.one_of(
    st.tuples(non_finite, st.floats(-1, 1)),
    st.tuples(st.floats(-1, 1), non_finite),
    st.sampled_from([(0.0, 0.0, 0.0), (1.0,), "fast", np.zeros((5, 2))]),
)


@EXAMPLES
@given(data=st.data(), what=st.sampled_from(["index", "velocity", "spin", "dofs"]))
def test_hold_refuses_bad_arguments(data, what):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    kwargs = {"index": [1, 2]}
    if what == "index":
        kwargs["index"] = data.draw(index_bad)
    elif what == "velocity":
        kwargs["velocity"] = data.draw(velocity_bad)
    elif what == "spin":
        kwargs["spin"] = data.draw(st.one_of(non_finite, st.just([0.0, 1.0, 2.0]), st.just("x")))
    else:
        kwargs["dofs"] = data.draw(st.sampled_from(["", "z", "xz", None, 3, "ALL"]))
    _refused(lambda: model.hold(**kwargs), what)
    _unchanged_and_steps(model, before)


@EXAMPLES
@given(
    n_steps=st.one_of(
        non_finite,
        st.integers(-1000, -1),
        st.floats(0.0, 100.0).filter(lambda v: not v.is_integer()),
        st.sampled_from(["3", None, [2], True, 2 + 0j]),
    )
)
def test_step_refuses_bad_counts(n_steps):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    _refused(lambda: model.step(n_steps), "n_steps")
    _unchanged_and_steps(model, before)


@EXAMPLES
@given(dt=_bad(negative, st.just(0.0), st.floats(2.0, 1e6)))
def test_set_time_step_refuses_bad_steps(dt):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    if isinstance(dt, float) and math.isfinite(dt) and dt > 0:
        dt = dt * model.stable_time_step()  # above the limit
    _refused(lambda: model.set_time_step(dt), "time_step")
    _unchanged_and_steps(model, before)
    with pytest.raises(ValueError, match="time_step"):
        model.time_step = dt


force_bad = st.one_of(
    st.sampled_from([np.zeros((15, 2)), np.zeros((16, 3)), np.zeros(16), "x", None]),
    st.builds(
        lambda k, v: np.where(np.arange(32).reshape(16, 2) == k, v, 0.0),
        st.integers(0, 31),
        non_finite,
    ),  # fmt: skip
)
torque_bad = st.one_of(
    st.sampled_from([np.zeros(15), np.zeros((16, 2)), "x", [[0.0]]]),
    st.builds(lambda k, v: np.where(np.arange(16) == k, v, 0.0), st.integers(0, 15), non_finite),
)


@EXAMPLES
@given(which=st.sampled_from(["force", "torque"]), data=st.data())
def test_set_external_force_refuses_bad_arrays(which, data):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    if which == "force":
        args = (data.draw(force_bad),)
    else:
        args = (np.zeros((16, 2)), data.draw(torque_bad))
    _refused(lambda: model.set_external_force(*args), which)
    _unchanged_and_steps(model, before)


@EXAMPLES
@given(omega2=st.one_of(non_finite, negative, wrong_type, st.just(np.ones(3))))
def test_set_extra_stiffness_refuses_bad_values(omega2):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    _refused(lambda: model.set_extra_stiffness(omega2), "omega2")
    _unchanged_and_steps(model, before)


@EXAMPLES
@given(
    name=st.sampled_from(["gravity", "local_damping", "check_interval"]),
    data=st.data(),
)
def test_option_assignment_refuses_bad_values(name, data):
    model = _model()
    model.step(1)
    before = _snapshot(model)
    value = data.draw(FROM_PACKING_BAD[name])
    _refused(lambda: setattr(model, name, value), name)
    _unchanged_and_steps(model, before)


# --- geometry ------------------------------------------------------------------------------
LATTICE_BAD = {
    "nx": _bad(st.integers(-5, 0), st.floats(1.1, 9.9).filter(lambda v: not v.is_integer())),
    "ny": _bad(st.integers(-5, 0), st.just(True)),
    "radius": _bad(negative, st.just(0.0)),
    "origin": st.one_of(wrong_type_point, st.tuples(non_finite, st.just(0.0)), st.just((0, 0, 0))),
}


@EXAMPLES
@given(
    lattice=st.sampled_from([geometry.triangular_lattice, geometry.square_lattice]),
    name=st.sampled_from(sorted(LATTICE_BAD)),
    data=st.data(),
)
def test_lattices_refuse_bad_arguments(lattice, name, data):
    kwargs = {"nx": 4, "ny": 4, "radius": 0.01, name: data.draw(LATTICE_BAD[name])}
    _refused(lambda: lattice(**kwargs), name)


@EXAMPLES
@given(
    what=st.sampled_from(["packing", "max_side_factor", "bonds"]),
    data=st.data(),
)
def test_delaunay_mesh_refuses_bad_arguments(what, data):
    pts = geometry.triangular_lattice(4, 4, 0.01).position.copy()
    kwargs = {"packing": pts}
    if what == "packing":
        k = data.draw(st.integers(0, 15))
        kind = data.draw(st.sampled_from(["nan", "dup", "line", "shape", "few"]))
        if kind == "nan":
            pts[k] = data.draw(non_finite)
        elif kind == "dup":
            pts[k] = pts[(k + 1) % 16]
        elif kind == "line":
            pts[:, 1] = 0.5 * pts[:, 0] + 1.0
        elif kind == "shape":
            kwargs["packing"] = np.zeros((16, 3))
        else:
            kwargs["packing"] = pts[:2]
    elif what == "max_side_factor":
        bad = st.one_of(non_finite, st.sampled_from(["1.6", [1.6], True]), negative)
        kwargs[what] = data.draw(st.one_of(bad, st.floats(0.0, 1.0)))  # None is allowed
    else:
        kwargs[what] = data.draw(
            st.sampled_from([[[0, 1.5]], [[0, 99]], [[-1, 2]], [[0, 1, 2]], [["a", "b"]]])
        )
    _refused(lambda: geometry.delaunay_mesh(**kwargs), what)


@EXAMPLES
@given(
    kind=st.sampled_from(["nan", "shape", "inverted"]),
    k=st.integers(0, 15),
    value=non_finite,
)
def test_moved_mesh_refuses_bad_positions(kind, k, value):
    mesh = geometry.delaunay_mesh(geometry.triangular_lattice(4, 4, 0.01))
    pts = mesh.points.copy()
    if kind == "nan":
        pts[k, k % 2] = value
    elif kind == "shape":
        pts = pts[:k]
    else:
        pts[:, 0] *= -1.0  # mirror: every triangle inverted
    _refused(lambda: mesh.moved(pts), "positions" if kind != "inverted" else "inverted")


@EXAMPLES
@given(
    what=st.sampled_from(["centres", "radii"]),
    value=st.one_of(non_finite, negative, st.just(0.0), st.just("x")),
)
def test_remove_in_circles_refuses_bad_circles(what, value):
    pk = geometry.triangular_lattice(4, 4, 0.01)
    centres, radii = [[0.03, 0.03]], [0.01]
    if what == "centres":
        if isinstance(value, float) and math.isfinite(value):
            centres = [[0.0, 0.0, value]]  # wrong shape
        else:
            centres = [[value, 0.0]]
    else:
        radii = [value]
    _refused(lambda: geometry.remove_in_circles(pk, centres, radii), what)


@EXAMPLES
@given(
    what=st.sampled_from(["select_box", "select_circle", "select_annulus", "boundary_strip"]),
    value=st.one_of(st.just(NAN), negative, st.just("x")),
)
def test_region_selections_refuse_bad_bounds(what, value):
    pts = geometry.triangular_lattice(4, 4, 0.01).position
    if what == "select_box":
        if isinstance(value, float) and not math.isnan(value):
            value = NAN  # any bound may be negative
        call, name = (lambda: geometry.select_box(pts, xmin=value)), "xmin"
    elif what == "select_circle":
        call, name = (lambda: geometry.select_circle(pts, (0.0, 0.0), value)), "radius"
    elif what == "select_annulus":
        call, name = (lambda: geometry.select_annulus(pts, (0.0, 0.0), value, 1.0)), "r_inner"
    else:
        call, name = (lambda: geometry.boundary_strip(pts, "left", value)), "width"
    _refused(call, name)


# --- configs -------------------------------------------------------------------------------
CONFIG_BAD = {
    "shear_ratio": _bad(negative),
    "friction_angle": _bad(negative, st.floats(90.0, 1e4)),
    "bond_damping_ratio": _bad(negative, st.floats(1.0, 1e4, exclude_min=True)),
    "restitution": _bad(negative, st.just(0.0), st.floats(1.0, 1e4, exclude_min=True)),
    "settle_damping": _bad(negative, st.floats(1.0, 1e4)),
    "convexity": _bad(negative, st.floats(1.0, 1e4, exclude_min=True)),
    "n_particles": _bad(st.integers(-10, 199), st.just(500.5)),
    "seed": _bad(st.integers(-10, -1), st.just(1.5)),
    "radius_max": _bad(negative, st.floats(1.6e-2, 1.0)),  # ratio to radius_min above 3
    "plateau_tolerance": st.one_of(st.just(NAN), wrong_type, negative),
    "stop_on_plateau": st.one_of(st.just(NAN), wrong_type, negative, st.just(0.0)),
}


@EXAMPLES
@given(name=st.sampled_from(sorted(CONFIG_BAD)), data=st.data())
def test_block_caving_config_validates_its_fields(name, data):
    value = data.draw(CONFIG_BAD[name])
    _refused(lambda: bc.BlockCavingConfig(**{name: value}), name)
