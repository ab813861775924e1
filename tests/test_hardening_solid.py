"""Issue 10, section 4 (solid): crashes and opaque errors become diagnoses.

Every refused call is checked to leave the model able to step, and every refusal to name the
parameter (or the particle) at fault.
"""

import warnings

import numpy as np
import pytest

from particle_lattice import geometry, solid

RHO, T = 2500.0, 0.01


def _lattice(nx=4, ny=4, **options):
    pk = geometry.triangular_lattice(nx, ny, 0.01)
    return solid.LatticeModel.from_packing(pk, solid.BondClass(1e6, 4e5, 2e5), RHO, T, **options)


def _still_steps(model):
    before = model.step_count
    model.step(2)
    assert model.step_count == before + 2
    assert np.all(np.isfinite(model.particles.position))


@pytest.mark.parametrize("value", [np.inf, 1e300, -1e200])
def test_runaway_position_is_a_diagnosis_before_the_broad_phase(value):
    model = _lattice(contact_law=solid.ContactLaw(1e6, 4e5))
    model.step(1)
    model.particles.position[5] = [value, 0.0]
    model.invalidate()
    with pytest.raises(solid.SimulationDiverged, match="particle 5") as err:
        model.step(1)
    assert err.value.particle == 5
    assert err.value.quantity == "position"


def test_huge_force_stops_with_the_particle_named_not_a_crash():
    # a finite force so large that the first step throws the particle out of float range:
    # the Verlet rebuild it triggers must not see it (it segfaulted in the cell grid)
    model = _lattice(contact_law=solid.ContactLaw(1e6, 4e5))
    force = np.zeros((model.particles.n, 2))
    force[2] = 1e305
    model.set_external_force(force)
    with pytest.raises(solid.SimulationDiverged, match="particle 2") as err:
        model.step(5)
    assert err.value.particle == 2


def test_a_construction_far_from_the_origin_is_refused_naming_the_particle():
    pk = geometry.triangular_lattice(3, 3, 0.01)
    particles = solid.Particles.from_packing(pk, RHO, T)
    particles.position[4] = [1e12, 0.0]
    bonds = solid.Bonds.from_pairs([[0, 1]])
    table = solid.BondClassTable.from_classes([solid.BondClass(1e6, 4e5)])
    with pytest.raises(ValueError, match="particles.position of particle 4"):
        solid.LatticeModel(particles, bonds, table, contact_law=solid.ContactLaw(1e6, 4e5))


@pytest.mark.parametrize("contacts", [False, True])
def test_coincident_centres_are_refused_naming_the_pair(contacts):
    pos = np.array([[0.0, 0.0], [0.02, 0.0], [0.04, 0.0], [0.02, 0.0]])
    pk = geometry.Packing(pos, np.full(4, 0.01))
    law = solid.ContactLaw(1e6, 4e5) if contacts else None
    with pytest.raises(ValueError, match="particles 1 and 3 have the same centre"):
        solid.LatticeModel.from_packing(
            pk, solid.BondClass(1e6, 4e5), RHO, T, reorder=False, contact_law=law
        )


def test_large_initial_overlap_warns_with_the_pair_and_the_overlap():
    pos = np.array([[0.0, 0.0], [0.02, 0.0], [0.0, 0.011]])  # 0 and 2 overlap by 0.9 r
    pk = geometry.Packing(pos, np.full(3, 0.01))
    particles = solid.Particles.from_packing(pk, RHO, T)
    bonds = solid.Bonds.from_pairs([[0, 1]])
    table = solid.BondClassTable.from_classes([solid.BondClass(1e6, 4e5)])
    law = solid.ContactLaw(1e6, 4e5)
    with pytest.warns(solid.LargeInitialOverlap, match=r"particles 0 and 2 overlap by 0\.9"):
        solid.LatticeModel(particles, bonds, table, contact_law=law)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # a bonded overlap does not push (incremental bond law), nor does any without contacts
        solid.LatticeModel(
            particles, solid.Bonds.from_pairs([[0, 1], [0, 2]]), table, contact_law=law
        )
        solid.LatticeModel(particles, bonds, table, time_step=1e-6)
        # small overlaps (below 10 % of the radius) are ordinary contacts
        small = pos.copy()
        small[2, 1] = 0.0195
        pk2 = geometry.Packing(small, np.full(3, 0.01))
        solid.LatticeModel(solid.Particles.from_packing(pk2, RHO, T), bonds, table, contact_law=law)


@pytest.mark.parametrize("walls", [False, True])
def test_an_emptied_model_steps_and_reports(walls):
    law = solid.ContactLaw(1e6, 4e5)
    wall = [solid.Wall((-1.0, -0.1), (1.0, -0.1))] if walls else []
    model = _lattice(contact_law=law, walls=wall, track_energy=True)
    model.step(3)
    model.remove_particles(np.arange(model.particles.n))
    model.step(3)
    assert model.particles.n == 0
    assert model.step_count == 6
    report = model.energy()
    assert np.isfinite(report.balance_error)
    assert model.intact_fraction() == 1.0
    assert model.stable_time_step() == np.inf
    assert model.wall_forces().shape == (len(wall), 2)
    assert model.bond_geometry().length.shape == (0,)
    model.reorder()
    model.hold([])
    model.set_external_force(np.zeros((0, 2)))
    model.step(1)


@pytest.mark.parametrize("n_steps", [np.inf, np.nan, -1, 2.5, "3", None, True, [2]])
def test_step_counts_that_are_not_whole_numbers_are_refused(n_steps):
    model = _lattice()
    with pytest.raises(ValueError, match="n_steps must be a whole number >= 0"):
        model.step(n_steps)
    assert model.step_count == 0
    _still_steps(model)
    model.step(np.int64(2))
    model.step(3.0)
    assert model.step_count == 7


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("position", np.zeros((16, 3)), r"particles.position must be an array of shape \(n, 2\)"),
        ("radius", np.full(5, 0.01), r"particles.radius must have shape \(16,\)"),
        ("mass", np.ones(20), r"particles.mass must have shape \(16,\)"),
        ("inertia", np.ones((16, 1)), r"particles.inertia must have shape \(16,\)"),
        ("constraint", np.zeros(3, np.uint8), r"particles.constraint must have shape \(16,\)"),
        ("constraint", np.zeros(16, np.int64), "particles.constraint must have dtype kind 'u'"),
        ("velocity", np.full((16, 2), np.nan), "particles.velocity must be finite; particle 0"),
        ("external_force", np.zeros(16), r"particles.external_force must have shape \(16, 2\)"),
        ("spin", [0.0] * 16, r"particles.spin must have shape \(16,\), got list"),
    ],
)
def test_particle_arrays_of_the_wrong_shape_are_refused(field, value, message):
    good = _lattice()
    particles = good.particles.copy()
    setattr(particles, field, value)
    with pytest.raises(ValueError, match=message):
        solid.LatticeModel(particles, good.bonds, good.classes)
    _still_steps(solid.LatticeModel(good.particles.copy(), good.bonds.copy(), good.classes))


def test_bond_arrays_of_the_wrong_shape_are_refused():
    good = _lattice()
    bonds = good.bonds.copy()
    bonds.force = np.zeros((bonds.n, 3))
    with pytest.raises(ValueError, match=r"bonds.force must have shape"):
        solid.LatticeModel(good.particles.copy(), bonds, good.classes)
    bonds = good.bonds.copy()
    bonds.moment[3] = np.inf
    with pytest.raises(ValueError, match="bonds.moment must be finite; bond 3"):
        solid.LatticeModel(good.particles.copy(), bonds, good.classes)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"index": [-1]}, "index -1 is out of range"),
        ({"index": [16]}, "index 16 is out of range"),
        ({"index": [1.5]}, "index must hold integer particle indices"),
        ({"index": [1.0]}, "index must hold integer particle indices"),
        ({"index": [1], "velocity": [np.nan, 0.0]}, "velocity must be finite"),
        ({"index": [1], "velocity": [np.inf, 0.0]}, "velocity must be finite"),
        ({"index": [1, 2], "velocity": np.zeros((3, 2))}, r"velocity must have shape \(2,\)"),
        ({"index": [1], "velocity": [0.0, 0.0, 0.0]}, r"velocity must have shape \(2,\)"),
        ({"index": [1], "velocity": "fast"}, "velocity must be numbers"),
        ({"index": [1, 2], "spin": [0.0, 1.0, 2.0]}, "spin must be a number or have shape"),
        ({"index": [1], "spin": np.nan}, "spin must be finite"),
        ({"index": [1], "dofs": "z"}, "dofs must be 'all' or letters"),
    ],
)
def test_bad_holds_are_refused_before_any_change(kwargs, message):
    model = _lattice()
    model.step(1)
    before = model.particles.copy()
    with pytest.raises(ValueError, match=message):
        model.hold(**kwargs)
    for name in ("velocity", "spin", "constraint"):
        assert np.array_equal(getattr(model.particles, name), getattr(before, name))
    _still_steps(model)
