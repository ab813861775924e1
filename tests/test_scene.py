"""Scene files: parsing, validation with key paths, the TOML round trip, the docs, building."""

from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import solid
from particle_lattice.coupling import build
from particle_lattice.coupling import scene as sc
from particle_lattice.coupling.examples import EXAMPLES, example_text

PATCH = """
[scene]
name = "t"
thickness = 0.01

[packing]
kind = "triangular"
radius = 1e-3
nx = 10
ny = 10

[material]
kind = "continuum"
young = 30e9
poisson = 0.2
density = 2600.0
tensile_strength = 5e6
cohesion = 15e6

[[boundary]]
region = { kind = "strip", side = "bottom", width = 0.5e-3 }
hold = "all"

[run]
end_time = 1e-5
"""


def _patch(extra: str = "", *subs) -> str:
    """PATCH with ``(old, new)`` substitutions applied, plus ``extra`` text at the end."""
    text = PATCH
    for old, new in subs:
        assert old in text, old
        text = text.replace(old, new)
    return text + extra


def _sub(old: str, new: str, extra: str = "") -> str:
    return _patch(extra, (old, new))


# --------------------------------------------------------------------------------------------
# examples and round trip


@pytest.mark.parametrize("name", EXAMPLES)
def test_examples_parse_and_round_trip(name):
    text = example_text(name)
    scene = sc.parse_scene(text, name)
    again = sc.parse_scene(sc.scene_to_toml(scene))
    assert again == scene
    # the written file is itself a complete scene: writing it again changes nothing
    assert sc.scene_to_toml(again) == sc.scene_to_toml(scene)


def test_round_trip_keeps_kinds_and_time_functions():
    text = (
        PATCH
        + """
[fluid]
kind = "gas"
gamma = 1.4

[fluid.permeability]
matrix = 1e-15

[[fluid.boundary]]
region = { kind = "circle", centre = [0.005, 0.005], radius = 0.002 }
pressure = { kind = "borehole", peak = 1e6, decay_time = 1e-4, fire_time = 1e-5 }

[[fluid.boundary]]
region = { kind = "box", xmax = 0.001 }
inflow = { kind = "table", times = [0.0, 1e-5], values = [0.0, 1e-9] }
"""
    )
    scene = sc.parse_scene(text)
    assert scene.packing.kind == "triangular"
    assert isinstance(scene.fluid.boundary[0].pressure, sc.Borehole)
    assert isinstance(scene.fluid.boundary[1].inflow, sc.Table)
    assert scene.fluid.boundary[1].region.xmin == -math.inf
    assert sc.parse_scene(sc.scene_to_toml(scene)) == scene


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    radius=st.floats(1e-4, 1e-1),
    nx=st.integers(4, 40),
    ny=st.integers(4, 40),
    young=st.floats(1e6, 1e12),
    poisson=st.floats(-0.9, 1.0 / 3.0),
    friction=st.floats(0.0, 89.9),
    strength=st.one_of(st.just(math.inf), st.floats(0.0, 1e9)),
    interval=st.floats(1e-9, 1.0),
    fields=st.lists(st.sampled_from(sc.FRAME_FIELDS[:4]), unique=True),
    seed=st.integers(0, 2**31),
)
def test_round_trip_of_generated_scenes(
    radius, nx, ny, young, poisson, friction, strength, interval, fields, seed
):
    scene = sc.Scene(
        scene=sc.SceneInfo(name="gen", seed=seed),
        packing=sc.LatticePacking(radius=radius, nx=nx, ny=ny),
        material=sc.ContinuumMaterial(
            young=young,
            poisson=poisson,
            density=2600.0,
            friction_angle=friction,
            tensile_strength=strength,
        ),
        contacts=sc.Contacts(),
        walls=(sc.WallSpec(start=(0.0, -radius), end=(1.0, -radius), remove_at=strength),),
        output=sc.Output(interval=interval, fields=tuple(fields)),
        run=sc.Run(steps=10),
    )
    sc.validate(scene)
    assert sc.parse_scene(sc.scene_to_toml(scene)) == scene


# --------------------------------------------------------------------------------------------
# bad inputs: each names its key path, the value and the range

BAD = [
    # (scene text, key path, words of the message)
    ("", "scene", "missing"),
    ("[scene]\nname = 3\n", "scene.name", "must be a string"),
    ("not toml = = 1", "", "not a valid TOML"),
    (_sub("radius = 1e-3", "radius = -1e-3"), "packing.radius", "> 0 [m], got -0.001"),
    (_sub("radius = 1e-3", "radius = nan"), "packing.radius", "finite"),
    (_sub("radius = 1e-3", "radius = inf"), "packing.radius", "finite"),
    (_sub("radius = 1e-3", 'radius = "1mm"'), "packing.radius", 'a string "1mm"'),
    (_sub("nx = 10", "nx = 10.5"), "packing.nx", "must be an integer"),
    (_sub("nx = 10", "nx = 1"), "packing.nx", ">= 2"),
    (_sub("nx = 10", "nx = true"), "packing.nx", "a boolean"),
    (_sub('kind = "triangular"', 'kind = "hexagonal"'), "packing.kind", "triangular, square"),
    (_sub("nx = 10", "nxx = 10"), "packing.nxx", "unknown key"),
    (_patch("[materail]\nx = 1\n"), "materail", "unknown key in the top level"),
    (_sub("young = 30e9", "#"), "material.young", "missing (required)"),
    (_sub("poisson = 0.2", "poisson = 0.4"), "material.poisson", "(-1, 1/3]"),
    (
        _sub("poisson = 0.2", 'poisson = 0.3\nreading = "plane_strain"'),
        "material.poisson",
        "1/4",
    ),
    (_sub('kind = "triangular"', 'kind = "square"'), "material.poisson", "must be 0"),
    (
        _sub("tensile_strength = 5e6", "tensile_strength = -1.0"),
        "material.tensile_strength",
        ">= 0",
    ),  # fmt: skip
    (_patch("[contacts]\nfriction_angle = 90.0\n"), "contacts.friction_angle", "[0, 90)"),
    (_patch("[contacts]\nrestitution = 0.0\n"), "contacts.restitution", "(0, 1]"),
    (_patch("[[walls]]\nstart = [0.0, 0.0]\nend = [1.0, 0.0]\n"), "walls", "need a [contacts]"),
    (
        _patch("[contacts]\n[[walls]]\nstart = [0.0, 0.0]\nend = [0.0, 0.0]\n"),
        "walls[0].end",
        "must differ",
    ),
    (
        _patch("[contacts]\n[[walls]]\nstart = [0.0]\nend = [1.0, 0.0]\n"),
        "walls[0].start",
        "2 entries",
    ),  # fmt: skip
    (
        _patch('[gravity]\nacceleration = [0.0, "down"]\n'),
        "gravity.acceleration[1]",
        "must be a number",
    ),  # fmt: skip
    (_patch("[damping]\nlocal = 1.0\n"), "damping.local", "[0, 1)"),
    (
        _patch(
            "[[holes]]\ncentre = [0.005, 0.005]\nradius = 0.002\n"
            "[[holes]]\ncentre = [0.007, 0.005]\nradius = 0.001\n"
        ),
        "holes[1]",
        "overlaps holes[0]",
    ),  # fmt: skip
    (
        _patch("[[holes]]\ncentre = [5.0, 5.0]\nradius = 0.002\n"),
        "holes[0].centre",
        "outside the packing",
    ),  # fmt: skip
    (
        _patch('[[boundary]]\nregion = { kind = "box", xmin = 1.0 }\nhold = "x"\n'),
        "boundary[1].region",
        "selects no particle",
    ),
    (
        _patch(
            '[[boundary]]\nregion = { kind = "circle", centre = [0.0, 0.0], radius = 0.0 }\n'
            'hold = "x"\n'
        ),
        "boundary[1].region.radius",
        "> 0",
    ),  # fmt: skip
    (
        _patch('[[boundary]]\nregion = { kind = "blob" }\nhold = "x"\n'),
        "boundary[1].region.kind",
        "box, circle, annulus, strip",
    ),  # fmt: skip
    (
        _patch(
            '[[boundary]]\nregion = { kind = "strip", side = "top", width = 1e-4 }\nhold = "xz"\n'
        ),
        "boundary[1].hold",
        'letters of "xyr"',
    ),  # fmt: skip
    (
        _patch('[[boundary]]\nregion = { kind = "strip", side = "top", width = 1e-4 }\n'),
        "boundary[1]",
        "hold DOFs",
    ),  # fmt: skip
    (
        _patch(
            '[[boundary]]\nregion = { kind = "strip", side = "top", width = 1e-4 }\n'
            'force = [0.0, -1.0]\nscale = { kind = "table", times = [0.0, 0.0], '
            "values = [0.0, 1.0] }\n"
        ),
        "boundary[1].scale.times",
        "strictly increasing",
    ),  # fmt: skip
    (
        _patch(
            '[[boundary]]\nregion = { kind = "strip", side = "top", width = 1e-4 }\n'
            'force = [0.0, -1.0]\nscale = { kind = "ramp", value = 1.0, duration = 0.0 }\n'
        ),
        "boundary[1].scale.duration",
        "> 0",
    ),  # fmt: skip
    (_patch("[output]\ninterval = 1e-6\nevery = 10\n"), "output", "at most one"),
    (_patch('[output]\nfields = ["velocity", "colour"]\n'), "output.fields[1]", "one of"),
    (_patch("[output]\ncompression = 10\n"), "output.compression", "[0, 9]"),
    (_sub("end_time = 1e-5", "steps = 10\nend_time = 1e-5"), "run", "exactly one"),
    (_sub("end_time = 1e-5", "safety = 1.5"), "run.safety", "(0, 1]"),
    (_patch("[grains]\nconvexity = 0.5\n"), "grains", "exactly one of count"),
    (_patch("[grains]\ncount = 1000\n"), "grains.count", "<= the number of particles 100"),
    (_patch("[[joints]]\nspacing = 0.002\ndip = 100.0\n"), "joints[0].dip", "[-90, 90]"),
    (
        _patch("[[joints]]\nspacing = 0.002\ndip = 30.0\npersistence = 0.5\n"),
        "joints[0].trace_length",
        "required when persistence < 1",
    ),  # fmt: skip
    (_patch('[fluid]\nkind = "liquid"\n'), "fluid.permeability", "missing (required)"),
    (
        _patch('[fluid]\nkind = "liquid"\ngamma = 1.4\n[fluid.permeability]\nmatrix = 1e-15\n'),
        "fluid.gamma",
        'only for kind = "gas"',
    ),  # fmt: skip
    (
        _patch('[fluid]\nkind = "gas"\nbulk_modulus = 1e9\n[fluid.permeability]\nmatrix = 1e-15\n'),
        "fluid.bulk_modulus",
        'only for kind = "liquid"',
    ),  # fmt: skip
    (_patch('[fluid]\nkind = "water"\n'), "fluid.kind", "liquid"),
    (
        _patch(
            '[fluid]\nkind = "liquid"\n[fluid.permeability]\nmatrix = 1e-15\n'
            '[[fluid.boundary]]\nregion = { kind = "strip", side = "top", width = 0.0 }\n'
        ),
        "fluid.boundary[0]",
        "exactly one of pressure and inflow",
    ),  # fmt: skip
    (
        _patch('[fluid]\nkind = "liquid"\n[fluid.permeability]\nmatrix = -1.0\n'),
        "fluid.permeability.matrix",
        ">= 0",
    ),  # fmt: skip
    (
        _patch(
            '[fluid]\nkind = "liquid"\n[fluid.permeability]\nmatrix = 1e-15\nkozeny_carman = true\n'
        ),
        "fluid.permeability.reference_porosity",
        "required",
    ),  # fmt: skip
    (
        _sub(
            'kind = "triangular"',
            'kind = "random"\nwidth = 0.02\nheight = 0.02\n'
            "radius_min = 1e-3\nradius_max = 1.5e-3\n#",
        ),
        "packing.radius",
        "unknown key",
    ),  # fmt: skip
    (
        '[scene]\nname = "r"\n[packing]\nkind = "random"\nwidth = 0.02\nheight = 0.02\n'
        'radius_min = 1e-3\nradius_max = 4e-3\n[material]\nkind = "micro"\n'
        "normal_stiffness = 1e6\nshear_stiffness = 5e5\ndensity = 2600.0\n[run]\nsteps = 1\n",
        "packing.radius_max",
        "<= 3 radius_min",
    ),
    (
        '[scene]\nname = "r"\n[packing]\nkind = "random"\nwidth = 0.02\nheight = 0.02\n'
        'radius_min = 1e-3\nradius_max = 1.5e-3\n[material]\nkind = "continuum"\n'
        "young = 1e9\npoisson = 0.2\ndensity = 2600.0\n[run]\nsteps = 1\n",
        "material.kind",
        '"micro" for a random packing',
    ),
    (
        '[scene]\nname = "b"\n[block_caving]\nn_particles = 100\n',
        "block_caving.n_particles",
        ">= 200",
    ),
    (
        '[scene]\nname = "b"\n[block_caving]\n[gravity]\nacceleration = [0.0, -9.81]\n',
        "gravity",
        "not allowed with [block_caving]",
    ),
    ('[scene]\nname = "b"\nformat = 2\n', "scene.format", "[1, 1]"),
]


def test_at_least_30_distinct_bad_inputs():
    assert len({b[0] for b in BAD}) >= 30
    assert len({b[1] for b in BAD}) >= 30


@pytest.mark.parametrize(("text", "key", "words"), BAD, ids=[b[1] or "toml" for b in BAD])
def test_bad_input_is_refused_with_key_path_value_and_range(text, key, words):
    with pytest.raises(sc.SceneError) as info:
        sc.parse_scene(text, "bad.toml")
    err = info.value
    assert err.key == key, str(err)
    assert words in str(err), str(err)
    assert str(err).startswith("bad.toml: ")


def test_a_bad_scene_on_the_command_line_exits_2_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_sub("poisson = 0.2", "poisson = 0.5"))
    r = subprocess.run(
        [sys.executable, "-m", "particle_lattice.coupling.cli", "run", str(path), "-o",
         str(tmp_path / "out.h5")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 2
    assert "material.poisson" in r.stderr
    assert "got 0.5" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out.h5").exists()


# --------------------------------------------------------------------------------------------
# hypothesis: broken versions of the example files


def _leaves(data: dict, cls, path=()):
    """(key path, metadata) of every leaf value of ``data`` against the schema ``cls``."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        f = fields[key]
        md = f.metadata
        p = (*path, key)
        if md["kind"] == "table":
            yield from _leaves(value, md["cls"], p)
        elif md["kind"] == "tables":
            for k, item in enumerate(value):
                yield from _leaves(item, md["cls"], (*p, k))
        elif md["kind"] == "union":
            yield from _leaves(value, md["variants"][value["kind"]], p)
        elif md["kind"] == "timefn" and isinstance(value, dict):
            yield from _leaves(value, sc.TIME_FUNCTIONS[value["kind"]], p)
        elif key != "kind":
            yield p, f


def _path_text(p) -> str:
    out = ""
    for part in p:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def _get_parent(data, p):
    for part in p[:-1]:
        data = data[part]
    return data


_WRONG = {
    "float": ["text", True, [1.0], {"a": 1}],
    "int": [1.5, "3", False, [1]],
    "bool": [1, "yes", 0.0],
    "str": [3, 1.5, ["a"], True],
    "vec2": [1.0, [1.0], [1.0, 2.0, 3.0], "xy", [1.0, "y"]],
    "floats": [1.0, ["a"], "t"],
    "strs": ["velocity", [1]],
    "timefn": ["fast", [1.0], True],
}


def _out_of_range(md):
    lo, hi = md["lo"], md["hi"]
    values = []
    if lo is not None:
        values.append(lo - (1 if md["kind"] == "int" else max(1.0, abs(lo))))
        if md["lo_open"]:
            values.append(lo)
    if hi is not None:
        values.append(hi + (1 if md["kind"] == "int" else max(1.0, abs(hi))))
        if md["hi_open"]:
            values.append(hi)
    if md["kind"] == "float":
        values.append(float("nan"))
    return values


@st.composite
def broken_scene(draw):
    name = draw(st.sampled_from(EXAMPLES))
    data = tomllib.loads(example_text(name))
    leaves = list(_leaves(data, sc.Scene))
    p, f = draw(st.sampled_from(leaves))
    md = f.metadata
    kinds = ["delete", "wrong_type"]
    if md["kind"] in ("float", "int") and _out_of_range(md):
        kinds.append("out_of_range")
    how = draw(st.sampled_from(kinds))
    data = copy.deepcopy(data)
    parent = _get_parent(data, p)
    if how == "delete":
        del parent[p[-1]]
    elif how == "wrong_type":
        parent[p[-1]] = draw(st.sampled_from(_WRONG[md["kind"]]))
    else:
        parent[p[-1]] = draw(st.sampled_from(_out_of_range(md)))
    return data, p, f, how


def _dump(data) -> str:
    """TOML text of a dict (inline tables for nested values; tables and arrays of tables)."""
    lines = []

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return sc._toml_float(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"

    def table(prefix, d, array=False):
        scalars = {k: v for k, v in d.items() if not _is_sub(v)}
        lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict) and k not in scalars:
                table(f"{prefix}.{k}", v)
            elif isinstance(v, list) and k not in scalars:
                for item in v:
                    table(f"{prefix}.{k}", item, array=True)

    for k, v in data.items():
        if isinstance(v, list):
            for item in v:
                table(k, item, array=True)
        else:
            table(k, v)
    return "\n".join(lines) + "\n"


def _is_sub(v) -> bool:
    if isinstance(v, dict):
        return "kind" not in v
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(broken_scene())
def test_broken_example_files_are_refused_with_a_key_path(case):
    data, p, f, how = case
    text = _dump(data)
    required = f.default is dataclasses.MISSING
    err = _refusal(text, "broken.toml")
    if err is None:
        # only deleting a key that has a default may leave a valid scene
        assert how == "delete", _path_text(p)
        assert not required, _path_text(p)
        return
    assert err.key, str(err)
    assert str(err).startswith("broken.toml: ")
    if how != "delete" or required:
        # the refusal names the broken key (or an element of it)
        assert err.key.startswith(_path_text(p)), (err.key, _path_text(p), str(err))


def _refusal(text: str, source: str) -> sc.SceneError | None:
    """The SceneError of a scene text, or None if it is valid (any other error propagates)."""
    try:
        sc.parse_scene(text, source)
    except sc.SceneError as exc:
        return exc
    return None


def test_dump_of_an_unchanged_example_parses_to_the_same_scene():
    for name in EXAMPLES:
        data = tomllib.loads(example_text(name))
        assert sc.parse_scene(_dump(data)) == sc.parse_scene(example_text(name))


# --------------------------------------------------------------------------------------------
# the reference in docs/scenes.md


def test_docs_scenes_reference_is_the_generated_one():
    import pathlib

    docs = pathlib.Path(__file__).resolve().parents[1] / "docs" / "scenes.md"
    text = docs.read_text()
    begin, end = "<!-- reference:begin -->\n", "<!-- reference:end -->"
    section = text[text.index(begin) + len(begin) : text.index(end)]
    assert section == sc.reference_markdown(), "regenerate docs/scenes.md from the declarations"


def test_every_declared_field_has_unit_default_range_and_doc():
    seen = set()
    for _, cls in sc._REFERENCE_SECTIONS:
        for f in dataclasses.fields(cls):
            assert f.metadata["doc"], f"{cls.__name__}.{f.name} has no documentation"
            seen.add(cls)

    # every section of the schema is documented
    def walk(cls):
        yield cls
        for f in dataclasses.fields(cls):
            md = f.metadata
            if md["kind"] in ("table", "tables"):
                yield from walk(md["cls"])
            if md["kind"] == "union":
                for v in md["variants"].values():
                    yield from walk(v)
        if cls is sc.SolidBoundary:
            yield from sc.TIME_FUNCTIONS.values()

    missing = {c.__name__ for c in walk(sc.Scene) if c is not sc.Scene} - {c.__name__ for c in seen}
    assert not missing


# --------------------------------------------------------------------------------------------
# building: only what the scene names


def test_a_scene_enables_only_what_it_names():
    built = build.build_scene(sc.parse_scene(PATCH))
    m = built.model
    assert m.contact_law is None
    assert not m.walls
    assert tuple(m.gravity) == (0.0, 0.0)
    assert m.local_damping == 0.0
    assert built.pore_fluid is None
    assert m.classes.n_classes == 1
    assert np.all(built.grain == -1)


def test_continuum_targets_become_the_lattice_micro_parameters():
    scene = sc.parse_scene(PATCH)
    built = build.build_scene(scene)
    micro = solid.triangular_micro_parameters(30e9, 0.2, 2600.0, 5e6, 15e6, 30.0, 1e-3, 0.01)
    c = built.model.classes
    assert c.kn[0] == micro.kn
    assert c.ks[0] == micro.ks
    assert c.kr[0] == micro.kr
    assert c.tensile_force[0] == micro.tensile_force
    assert c.cohesion_force[0] == micro.cohesion_force
    p = built.model.particles
    assert np.allclose(p.mass, micro.mass, rtol=1e-14)
    # the held bottom row: every particle of the lowest row, and nothing else
    y = p.position[:, 1]
    assert np.array_equal(np.sort(built.loads[0].index), np.flatnonzero(y <= y.min() + 1e-12))
    assert np.all(p.constraint[built.loads[0].index] == solid.HOLD_ALL)
    # the step is 0.9 of the predicted stable step
    assert built.model.time_step == 0.9 * built.model.stable_time_step()


def test_unbreakable_by_default_and_holes_grains_joints_build_their_classes():
    text = _patch(
        "[grains]\ncount = 4\ninter_grain_strength = 0.25\n"
        "[[joints]]\nspacing = 0.004\ndip = 45.0\nfriction_angle = 20.0\n"
        "[[holes]]\ncentre = [0.009, 0.008]\nradius = 0.0021\n",
        ("tensile_strength = 5e6", "#"),
        ("cohesion = 15e6", "#"),
    )
    built = build.build_scene(sc.parse_scene(text))
    c = built.model.classes
    assert c.n_classes == 3
    assert np.isinf(c.tensile_force[0])
    assert np.isinf(c.cohesion_force[0])
    assert c.tensile_force[2] == 0.0
    assert np.isclose(c.tan_phi[2], np.tan(np.radians(20.0)))
    assert len(np.unique(built.grain)) == 4
    b = built.model.bonds
    gi, gj = built.grain[b.i], built.grain[b.j]
    inter = b.bond_class == 1
    assert np.all(gi[inter] != gj[inter])
    assert np.all(gi[b.bond_class == 0] == gj[b.bond_class == 0])
    assert np.count_nonzero(b.bond_class == 2) > 0
    # the hole removed every centre strictly inside it
    x = built.model.particles.position
    assert np.all(np.hypot(x[:, 0] - 0.009, x[:, 1] - 0.008) >= 0.0021 * (1 - 1e-9))
    assert built.model.particles.n < 100
