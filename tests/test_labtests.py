"""Laboratory tests (`coupling.labtests`): strength scaling, the confining servo, the envelope.

Specimens are small random packings (6 x 12 disk diameters, about 70 disks) so that a test
takes seconds; the figures they give are not those of a converged specimen
(docs/calibration.md), only their relations are asserted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from particle_lattice import geometry, solid
from particle_lattice.coupling import labtests
from particle_lattice.coupling import scene as sc

R = 5e-3  # mean disk radius [m]
MP = solid.triangular_micro_parameters(60e9, 0.25, 2700.0, 10e6, 20e6, 30.0, R, 1.0)


def _rock(scale: float = 1.0, seed: int = 3) -> labtests.Rock:
    material = sc.MicroMaterial(
        normal_stiffness=MP.kn, shear_stiffness=MP.ks, rotational_stiffness=MP.kr,
        density=MP.particle_density, tensile_force=scale * MP.tensile_force,
        cohesion_force=scale * MP.cohesion_force, friction_angle=30.0,
    )  # fmt: skip
    pk = sc.RandomPacking(width=1.0, height=1.0, radius_min=0.8 * R, radius_max=1.2 * R)
    return labtests.Rock(material, pk, seed=seed)


@pytest.fixture(scope="module")
def ucs():
    return labtests.uniaxial_compression(_rock(), 12 * R, 24 * R, check_rate=True)


def test_peak_scales_with_the_bond_strengths(ucs):
    # Twice the bond strengths at twice the platen speed: the same motion at twice the
    # displacements, so every force (bonds, contacts, damping, inertia) doubles; only the
    # geometric non-linearity (strains of 1e-3), the gaps at which contacts close and the
    # sampled peak differ.
    strong = labtests.uniaxial_compression(_rock(2.0), 12 * R, 24 * R, strain_rate=0.5)
    assert strong.peak_stress / ucs.peak_stress == pytest.approx(2.0, rel=0.02)
    # contacts close at fixed gaps, not at scaled ones: the moduli agree less closely
    assert strong.young == pytest.approx(ucs.young, rel=0.05)
    assert strong.poisson == pytest.approx(ucs.poisson, abs=0.02)
    # quasi-static: the platens carry the same force, half the rate gives the same peak
    assert ucs.platen_mismatch < 0.02
    assert abs(ucs.peak_change_half_rate) < 0.02
    assert ucs.cracks_at_peak["tensile"] + ucs.cracks_at_peak["shear"] > 0


def test_biaxial_holds_the_confining_stress_and_is_stronger(ucs):
    confining = 0.2 * ucs.peak_stress
    bx = labtests.biaxial_compression(_rock(), 12 * R, 24 * R, confining)
    s3 = bx.curve["lateral_stress"]
    k = int(np.argmax(bx.curve["deviatoric_stress"]))
    # the servo holds sigma_3 to within 10 % up to the peak
    assert np.max(np.abs(s3[: k + 1] / confining - 1.0)) < 0.1
    assert bx.peak_stress == pytest.approx(bx.curve["stress"][k])
    assert bx.peak_stress > ucs.peak_stress + confining  # friction: k = sigma_1 / sigma_3 > 1


def _result(confining: float, peak: float) -> labtests.LabResult:
    return labtests.LabResult(
        test="biaxial", peak_stress=peak, first_yield_stress=math.nan, strain_at_peak=0.0,
        young=math.nan, poisson=math.nan, confining=confining, cracks_at_peak={},
        cracks_final={}, platen_mismatch=0.0, curve={}, particles=0, bonds=0, steps=0,
        time_step=0.0, loading_speed=0.0, wall_seconds=0.0,
    )  # fmt: skip


def test_strength_envelope_recovers_mohr_coulomb():
    phi, c = math.radians(40.0), 20e6
    k = (1 + math.sin(phi)) / (1 - math.sin(phi))
    ucs = 2 * c * math.cos(phi) / (1 - math.sin(phi))
    env = labtests.strength_envelope([_result(s3, ucs + k * s3) for s3 in (0.0, 5e6, 10e6)])
    assert env.friction_angle == pytest.approx(40.0, rel=1e-9)
    assert env.cohesion == pytest.approx(c, rel=1e-9)
    assert env.ucs == pytest.approx(ucs, rel=1e-9)
    with pytest.raises(ValueError, match="two or more confining"):
        labtests.strength_envelope([_result(0.0, ucs), _result(0.0, ucs)])


def test_inputs_are_checked():
    rock = _rock()
    with pytest.raises(ValueError, match="continuum material needs a regular lattice"):
        labtests.Rock(sc.ContinuumMaterial(young=1e9, poisson=0.2, density=2000.0), rock.packing)
    with pytest.raises(ValueError, match=r"strain_rate must be a finite number > 0 \[1/s\]"):
        labtests.uniaxial_compression(rock, 0.1, 0.2, strain_rate=0.0)
    with pytest.raises(ValueError, match="confining must be a finite number > 0"):
        labtests.biaxial_compression(rock, 0.1, 0.2, -1.0)
    with pytest.raises(ValueError, match="fewer than 10 disks"):
        labtests.brazilian_disc(rock, 4 * R)


def test_set_wall_velocity_moves_the_wall_rigidly():
    pk = geometry.triangular_lattice(4, 4, R)
    wall = solid.Wall((-1.0, -R), (1.0, -R))
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(MP.kn, MP.ks), 2700.0, 1.0, contact_law=solid.ContactLaw(MP.kn, 0.0),
        walls=[wall],
    )  # fmt: skip
    model.step(3)
    model.set_wall_velocity(0, (0.5, -0.25))
    start = model.wall_segments()[0]
    model.step(7)
    moved = model.wall_segments()[0] - start
    # end points near 1 m move by 1e-6 m a step: round-off of 1e-16 m a step
    np.testing.assert_allclose(moved, np.tile([0.5, -0.25], (2, 1)) * 7 * model.time_step,
                               rtol=0.0, atol=1e-14)  # fmt: skip
    with pytest.raises(ValueError, match=r"wall index k must be an integer in \[0, 1\)"):
        model.set_wall_velocity(1, (0.0, 0.0))
    with pytest.raises(ValueError, match="velocity must be two finite numbers"):
        model.set_wall_velocity(0, (np.nan, 0.0))
    assert model.walls[0] is wall
    assert wall.velocity == (0.0, 0.0)
