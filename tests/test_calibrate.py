"""Calibration (`coupling.calibrate`): the targets file, the elastic stage, the output.

A whole calibration takes minutes (docs/calibration.md has the granite run); here the elastic
stage runs on a small random packing in this process (``workers = 0``), the strength scaling it
relies on is tested in test_labtests.py, and the calibrated tables must make a scene that
`plm run` can build.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from particle_lattice import solid
from particle_lattice.coupling import build_scene, calibrate, labtests, parse_scene
from particle_lattice.coupling import scene as sc
from particle_lattice.coupling.scene import SceneError

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
name = "small"
[targets]
young = 40e9
poisson = 0.2
tensile_strength = 5e6
ucs = 100e6
[packing]
kind = "random"
radius_min = 4e-3
radius_max = 6e-3
[rock]
density = 2600.0
[specimens]
ucs_width = 8.0
ucs_height = 16.0
brazilian_diameter = 12.0
brazilian_discs = 1
[search]
max_iterations = 3
"""


def test_elastic_stage_reaches_e_and_nu_on_a_random_packing():
    spec = calibrate.parse_targets(SMALL)
    runner = calibrate._Runner(workers=0)
    stage = calibrate._Stage(spec, runner)
    micro = solid.triangular_micro_parameters(40e9, 0.2, 2600.0, 5e6, 5e6, 30.0, 5e-3, 1.0)
    material = sc.MicroMaterial(
        normal_stiffness=micro.kn, shear_stiffness=micro.ks, rotational_stiffness=micro.kr,
        density=micro.particle_density,
    )  # fmt: skip
    rock = labtests.Rock(material, calibrate._packing_table(spec), contacts=sc.Contacts())
    history, notes = [], []
    rock = calibrate._elastic_stage(spec, rock, stage, history, notes, lambda line: None)
    assert not notes
    # a fresh elastic test of the result: nu is where three search points got (the search
    # stops at 1e-3 of the target), E is linear in Kn at a fixed Ks / Kn (the time step, and so
    # the sampled strains, change with Kn: 1e-3 measured)
    fresh = runner.run([stage.ucs_call(calibrate._elastic_rock(rock), max_strain=1e-3)])[0]
    assert fresh.young == pytest.approx(40e9, rel=5e-3)
    assert fresh.poisson == pytest.approx(0.2, abs=0.01)
    # scaling Kn leaves nu as the search measured it (up to the sampling: 4e-4 measured)
    assert history[-1]["poisson"] == pytest.approx(fresh.poisson, abs=2e-3)
    m = rock.material
    assert m.rotational_stiffness == pytest.approx(m.shear_stiffness)  # Kr / Ks = 1 kept


def _small_rock():
    """The SMALL targets with a hand-made micro material (no calibration run)."""
    spec = calibrate.parse_targets(SMALL)
    material = sc.MicroMaterial(
        normal_stiffness=1.1e11, shear_stiffness=3.3e10, rotational_stiffness=3.3e10,
        density=3100.0, tensile_force=8.7e4, cohesion_force=5.1e5, friction_angle=30.0,
    )  # fmt: skip
    return spec, material, labtests.Rock(material, calibrate._packing_table(spec),
                                         contacts=sc.Contacts())  # fmt: skip


def test_calibrated_tables_make_a_scene():
    spec, material, rock = _small_rock()
    records = [{"property": "young", "target": 40e9, "achieved": 40e9, "relative_error": 0.0}]
    cal = calibrate.Calibration(spec, material, rock, records, {}, [], [], 0, 0.0)
    text = (
        '[scene]\nname = "calibrated"\n[packing]\nkind = "random"\nwidth = 0.1\n'
        "height = 0.1\nradius_min = 4e-3\nradius_max = 6e-3\n"
        + calibrate.material_toml(cal)
        + "[run]\nsteps = 1\n"
    )
    built = build_scene(parse_scene(text))
    bulk = built.model.classes
    assert bulk.kn[0] == material.normal_stiffness
    assert bulk.ks[0] == material.shear_stiffness
    assert bulk.tensile_force[0] == material.tensile_force
    assert bulk.cohesion_force[0] == material.cohesion_force
    assert json.loads(cal.json_records()) == records


def test_a_calibration_that_is_not_quasi_static_does_not_pass():
    spec, material, rock = _small_rock()
    records = [{"property": "ucs", "target": 150e6, "achieved": 151e6, "relative_error": 0.0067}]
    tol = calibrate.QUASI_STATIC_TOLERANCE
    for change, ok in ((0.5 * tol, True), (-0.5 * tol, True), (-2.5 * tol, False)):
        cal = calibrate.Calibration(spec, material, rock, records, {}, [], [], 0, 0.0,
                                    {"ucs": change})  # fmt: skip
        assert cal.quasi_static() is ok
        assert cal.passed() is ok
        assert ("NOT quasi-static" in cal.table()) is not ok


@pytest.mark.parametrize("sign", [1.0, -1.0])  # increasing (strengths) and decreasing (nu)
@pytest.mark.parametrize("start", [(0.0, 4.0), (0.5, 0.6)])  # bracketing, and not
def test_root_search_finds_the_root_of_a_monotone_function(sign, start):
    calls = []

    def f(x):
        calls.append(x)
        return sign * (x**3 - 2.0)

    pts = calibrate._root_search(f, {x: f(x) for x in start}, 1e-10, 40, -1.0, 10.0)
    best = min(pts, key=lambda x: abs(pts[x]))
    assert best == pytest.approx(2.0 ** (1.0 / 3.0), abs=1e-9)
    assert len(calls) - 2 < 15  # superlinear: Illinois, not bisection's 35
    # out of reach: stops at the limit instead of measuring it again
    pts = calibrate._root_search(f, {0.0: f(0.0), 0.5: f(0.5)}, 1e-10, 40, -1.0, 1.0)
    assert max(pts) == 1.0
    assert len(pts) <= 4


def test_targets_file_is_checked():
    with pytest.raises(SceneError, match=r"packing\.radius_min"):
        calibrate.parse_targets(SMALL.replace("radius_min = 4e-3", ""))
    lattice = SMALL.replace('kind = "random"', 'kind = "triangular"\nradius = 5e-3')
    with pytest.raises(SceneError, match=r"targets\.poisson"):
        calibrate.parse_targets(lattice.replace("poisson = 0.2", "poisson = 0.4"))
    with pytest.raises(SceneError, match=r"targets\.colour"):
        calibrate.parse_targets(SMALL.replace("[targets]", "[targets]\ncolour = 1"))
    granite = calibrate.load_targets(calibrate.example_targets_path("granite"))
    assert granite.targets.ucs / granite.targets.tensile_strength == 15.0


def test_docs_reference_matches_the_declarations():
    page = (ROOT / "docs" / "calibration.md").read_text()
    assert calibrate.targets_reference_markdown() in page, "regenerate docs/calibration.md"
