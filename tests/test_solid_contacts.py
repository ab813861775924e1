"""Contacts and walls: detection against brute force, Newton 3, Coulomb cap, bond hand-off."""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid
from particle_lattice.solid.contacts import ContactState

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
RHO, T = 2500.0, 0.01


def _loose(positions, radii, law, **kw):
    """Random disks, deliberately overlapping (the contact tests want deep pairs)."""
    pk = geometry.Packing(positions, radii)
    with warnings.catch_warnings():  # the warning itself is tested in test_hardening_solid
        warnings.simplefilter("ignore", solid.LargeInitialOverlap)
        return solid.LatticeModel(
            solid.Particles.from_packing(pk, RHO, T),
            solid.Bonds.from_pairs(np.zeros((0, 2))),
            solid.BondClassTable.from_classes([solid.BondClass(1.0, 0.0)]),
            contact_law=law,
            **kw,
        )


def _assert_gathered_pairwise(model, pi, pj, out):
    """One particle pass from rest: each particle's momentum change is its pairs' sum.

    With all bond, wall and external forces off, ``m dv / dt`` of particle p must equal
    ``sum_{pairs with i = p} F - sum_{pairs with j = p} F`` and ``I dw / dt`` the torques
    ``torque_i`` / ``torque_j`` of those pairs: i receives +F, j receives -F.
    """
    from particle_lattice.solid import _kernels, _kernels_setup

    p = model.particles
    n = p.n
    zeros = np.zeros((n, 2)), np.zeros(n)
    kin = _kernels.Kinematics(
        zeros[0].copy(),
        zeros[0].copy(),
        zeros[1].copy(),
        zeros[1].copy(),
        p.radius,
        p.mass,
        p.inertia,
        zeros[0].copy(),
        zeros[1].copy(),
        np.zeros(n, np.uint8),
    )
    pair_offsets, j_offsets, j_entries = _kernels_setup.build_contact_gather(n, pi, pj)
    contacts = model.contacts._replace(
        out=out, pair_offsets=pair_offsets, j_offsets=j_offsets, j_entries=j_entries
    )
    no_bonds = np.zeros(n + 1, np.int64), np.zeros(0, np.int32)
    bonds = model._bond_arrays()._replace(csr_offsets=no_bonds[0], csr_entries=no_bonds[1])
    dt = 1e-3
    opts = model._options(dt, False)._replace(
        gravity_x=0.0, gravity_y=0.0, damping=0.0, has_walls=False, has_bonds=False
    )
    _kernels.particle_pass(
        opts, kin, bonds, contacts, model._walls, model._scratch, model._cell_arrays()
    )
    f = np.zeros((n, 2))
    t = np.zeros(n)
    np.add.at(f, pi, out[:, :2])
    np.add.at(f, pj, -out[:, :2])
    np.add.at(t, pi, out[:, 2])
    np.add.at(t, pj, out[:, 3])
    scale = np.abs(out).max() + 1e-300
    got_f = kin.velocity * (p.mass / dt)[:, None]
    np.testing.assert_allclose(got_f, f, rtol=1e-12, atol=1e-12 * scale)
    if model.rotation:
        np.testing.assert_allclose(kin.spin * p.inertia / dt, t, rtol=1e-12, atol=1e-12 * scale)


def _random_cloud(seed, n):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 0.2, size=(n, 2))
    rad = rng.uniform(0.004, 0.012, size=n)
    return pos, rad, rng


@SETTINGS
@given(seed=st.integers(0, 10_000), n=st.integers(2, 200), skin=st.floats(1e-4, 5e-3))
def test_verlet_list_equals_brute_force(seed, n, skin):
    pos, rad, rng = _random_cloud(seed, n)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)]).reshape(-1, 2)
    bonds = solid.Bonds.from_pairs(pairs[rng.random(len(pairs)) < 0.05])
    c = ContactState.build(pos, rad, skin, bonds, None)
    d = np.linalg.norm(pos[pairs[:, 1]] - pos[pairs[:, 0]], axis=1)
    expect = pairs[d < rad[pairs[:, 0]] + rad[pairs[:, 1]] + skin]
    got = np.column_stack([c.i, c.j])
    np.testing.assert_array_equal(got, expect)  # same pairs, sorted by (i, j)
    # bond index of listed bonded pairs
    for k in range(c.n):
        hit = np.flatnonzero((bonds.i == c.i[k]) & (bonds.j == c.j[k]))
        assert c.bond[k] == (hit[0] if hit.size else -1)


@SETTINGS
@given(seed=st.integers(0, 10_000), phi=st.floats(0.0, 60.0), zeta=st.floats(0.0, 0.9))
def test_contact_forces_equal_opposite_capped_and_only_on_overlap(seed, phi, zeta):
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(12, 10, 0.01)
    pos = pk.position + rng.normal(scale=4e-4, size=pk.position.shape)
    rad = rng.uniform(0.0095, 0.0105, size=pk.n)
    m = RHO * np.pi * 0.01**2 * T
    eta = 2 * zeta * np.sqrt(m / 2 * 1e4)
    law = solid.ContactLaw(1e4, 5e3, phi, eta, eta, rolling_stiffness=0.5, rolling_friction=0.1)
    model = _loose(pos, rad, law)
    p = model.particles
    p.velocity[:] = rng.normal(scale=0.05, size=(p.n, 2))
    p.spin[:] = rng.normal(scale=5.0, size=p.n)
    model.step(5)
    c = model.contacts
    out = c.out
    x = p.position
    scale = np.abs(out).max() + 1e-300
    # per pair: angular momentum balance, torque_i + torque_j = (x_j - x_i) x F (j gets -F)
    arm = x[c.j] - x[c.i]
    cross = arm[:, 0] * out[:, 1] - arm[:, 1] * out[:, 0]
    atol = 1e-12 * scale * np.abs(arm).max()
    np.testing.assert_allclose(out[:, 2] + out[:, 3], cross, rtol=0, atol=atol)
    # and the particle pass applies +F to i and -F to j (per pair, not only in the sum)
    _assert_gathered_pairwise(model, c.i, c.j, out)
    # forces only where disks overlap; shear within the Coulomb cap of the spring force
    d = np.linalg.norm(x[c.j] - x[c.i], axis=1)
    delta = rad[c.i] + rad[c.j] - d
    n = (x[c.j] - x[c.i]) / d[:, None]
    fs = -out[:, 0] * n[:, 1] + out[:, 1] * n[:, 0]
    apart = delta <= 0
    assert np.all(out[apart] == 0.0)
    cap = np.tan(np.radians(phi)) * law.normal_stiffness * np.maximum(delta, 0)
    assert np.all(np.abs(fs) <= cap * (1 + 1e-12) + 1e-12 * scale)
    roll = np.abs(c.rolling_moment)
    r_eff = rad[c.i] * rad[c.j] / (rad[c.i] + rad[c.j])
    # the overlap r_i + r_j - d loses the digits of d (0.02 m) it cancels: the kernel's and
    # this test's overlaps differ by a few ulp of d (the kernel contracts to FMA)
    delta_hi = np.maximum(delta + 8 * np.finfo(float).eps * d, 0)
    roll_cap = 0.1 * r_eff * law.normal_stiffness * delta_hi
    assert np.all(roll <= roll_cap * (1 + 1e-12) + 1e-300)


def test_history_survives_a_rebuild():
    pos = np.array([[0.0, 0.0], [0.0199, 0.0]])
    rad = np.full(2, 0.01)
    law = solid.ContactLaw(1e5, 5e4, 40.0)
    model = _loose(pos, rad, law)
    model.hold([0], "all")
    model.hold([1], "all", velocity=(0.0, 1e-3))  # shear the contact slowly
    model.step(50)
    fs_before = model.contacts.shear_force.copy()
    assert np.abs(fs_before).max() > 0
    model._rebuild_contacts()
    np.testing.assert_array_equal(model.contacts.shear_force, fs_before)


def test_bonded_pairs_get_no_contact_force_and_hand_over_on_separation():
    r = 0.01
    pk = geometry.Packing(np.array([[0.0, 0.0], [2 * r, 0.0]]), np.full(2, r))
    bond = solid.BondClass(1e6, 5e5, 1e5, tensile_force=5.0, cohesion_force=50.0)
    law = solid.ContactLaw(1e6, 5e5, 30.0)
    model = solid.LatticeModel.from_packing(pk, bond, RHO, T, reorder=False, contact_law=law)
    model.hold([0], "all")
    # push together: the bond (not the contact) carries the compression
    model.hold([1], "x", velocity=(-1e-3, 0.0))
    model.step(100)
    assert model.bonds.state[0] == solid.INTACT
    assert np.all(model.contacts.out == 0.0)
    fn_bond, _ = model.bond_normal_shear()
    assert fn_bond[0] < 0
    # pull apart until the bond breaks in tension; no overlap then, so no contact force jump
    model.hold([1], "x", velocity=(2e-3, 0.0))
    for _ in range(2000):
        model.step(1)
        if model.bonds.state[0] == solid.SEPARATED:
            break
    assert model.bonds.state[0] == solid.SEPARATED
    assert model.bonds.mode[0] == solid.MODE_TENSILE
    assert np.all(model.contacts.out == 0.0)
    # pushed back together, the contact law takes the pair over
    model.hold([1], "x", velocity=(-2e-2, 0.0))
    model.step(200)
    d = np.linalg.norm(model.particles.position[1] - model.particles.position[0])
    assert d < 2 * r
    k = np.flatnonzero((model.contacts.i == 0) & (model.contacts.j == 1))[0]
    assert model.contacts.bond[k] == 0
    expect = -law.normal_stiffness * (2 * r - d)
    assert np.isclose(model.contacts.out[k, 0], expect, rtol=1e-6)


def test_trapdoor_wall_vanishes_at_its_time():
    m = RHO * np.pi * 0.01**2 * T
    y0 = 0.01 - m * 9.81 / 1e5  # resting overlap
    pos = np.array([[0.0, y0]])
    law = solid.ContactLaw(1e5, 5e4, 30.0)
    model = _loose(
        pos,
        np.full(1, 0.01),
        law,
        gravity=(0.0, -9.81),
        walls=[solid.Wall((-1.0, 0.0), (1.0, 0.0), remove_at=0.01)],
    )
    model.step(int(0.02 / model.time_step))
    # resting on the floor until t = 0.01, then free fall for 0.01 s
    fall = y0 - model.particles.position[0, 1]
    assert abs(fall - 0.5 * 9.81 * 0.01**2) < 0.02 * 0.5 * 9.81 * 0.01**2
    assert np.all(model.wall_forces() == 0.0)  # the vanished wall carries nothing


def test_moving_wall_work_enters_the_energy_balance():
    pos = np.array([[0.0, 0.0105]])
    law = solid.ContactLaw(1e5, 5e4, 30.0, 0.5, 0.5)
    model = _loose(
        pos,
        np.full(1, 0.01),
        law,
        track_energy=True,
        walls=[solid.Wall((-1.0, 0.0), (1.0, 0.0), velocity=(0.0, 0.2))],
    )
    model.set_time_step(0.05 * model.time_step)
    model.step(4000)
    e = model.energy()
    assert model.particles.velocity[0, 1] > 0.1  # kicked upward by the wall
    assert e.external_work > 0
    assert abs(e.balance_error) < 2e-2 * e.external_work


@pytest.mark.parametrize("track_energy", [False, True])
def test_granular_run_is_identical_on_one_and_two_threads(track_energy):
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one numba thread on this machine: 1 and 2 threads cannot be compared")
    results = []
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        rng = np.random.default_rng(5)
        pk = geometry.triangular_lattice(40, 30, 0.01)
        pos = pk.position + rng.normal(scale=3e-4, size=pk.position.shape)
        law = solid.ContactLaw(
            1e4, 5e3, 30.0, 0.05, 0.05, rolling_stiffness=0.1, rolling_friction=0.05
        )
        model = _loose(
            pos,
            np.full(pk.n, 0.0099),
            law,
            gravity=(0.0, -9.81),
            parallel=True,
            walls=[solid.Wall((-1.0, -0.02), (2.0, -0.02))],
            track_energy=track_energy,
        )
        model.step(300)
        books = model.energy() if track_energy else None
        results.append((model.particles.position.copy(), model.contacts.shear_force.copy(), books))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    assert results[0][2] == results[1][2]  # the energy books too, bit for bit


def test_pass_by_pass_timing_steps_exactly_like_the_fused_step():
    """`pass_seconds` runs the passes of `step` one call each: the same run, bitwise."""
    runs = []
    for timed in (False, True):
        rng = np.random.default_rng(7)
        pk = geometry.triangular_lattice(20, 15, 0.01)
        pos = pk.position + rng.normal(scale=3e-4, size=pk.position.shape)
        law = solid.ContactLaw(
            1e4, 5e3, 30.0, 0.05, 0.05, rolling_stiffness=0.1, rolling_friction=0.05
        )
        model = _loose(
            pos, np.full(pk.n, 0.0099), law, gravity=(0.0, -9.81),
            walls=[solid.Wall((-1.0, -0.02), (2.0, -0.02))],
        )  # fmt: skip
        model.particles.velocity[:] = rng.normal(scale=0.3, size=pos.shape)
        model.invalidate()
        if timed:
            seconds = model.pass_seconds(200)
            assert set(seconds) == {"particles", "bonds", "contacts", "walls", "rebuild"}
            assert all(v >= 0 for v in seconds.values())
            assert seconds["contacts"] > 0
            assert seconds["rebuild"] > 0
        else:
            model.step(200)
        runs.append((model, model.counters.verlet_rebuilds))
    (a, ra), (b, rb) = runs
    assert ra == rb > 1  # the motion asked for rebuilds, at the same steps
    assert a.step_count == b.step_count
    assert a.time == pytest.approx(b.time, rel=1e-12)
    np.testing.assert_array_equal(a.particles.position, b.particles.position)
    np.testing.assert_array_equal(a.particles.spin, b.particles.spin)
    np.testing.assert_array_equal(a.contacts.shear_force, b.contacts.shear_force)


def test_pass_by_pass_timing_refuses_a_model_keeping_energy_books():
    pk = geometry.triangular_lattice(4, 4, 0.01)
    law = solid.ContactLaw(1e4, 5e3, 30.0, 0.05, 0.05)
    model = _loose(pk.position, np.full(pk.n, 0.0099), law, track_energy=True)
    with pytest.raises(ValueError, match="track_energy"):
        model.pass_seconds(3)


def test_reorder_mid_run_changes_nothing_but_round_off():
    pk = geometry.triangular_lattice(10, 8, 0.01)
    bond = solid.BondClass(1e6, 4e5, 2e5)
    law = solid.ContactLaw(1e6, 4e5, 30.0)

    def run(reorder):
        model = solid.LatticeModel.from_packing(pk, bond, RHO, T, reorder=False, contact_law=law)
        model.particles.velocity[:] = np.random.default_rng(2).normal(scale=1e-3, size=(pk.n, 2))
        model.step(100)
        if reorder:
            model.particles.position[:] += 0.0  # positions unchanged; order by Morton code
            model.reorder()
        model.step(100)
        out = np.empty_like(model.particles.position)
        out[model.particles.id] = model.particles.position
        return out

    a, b = run(False), run(True)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-15 * np.abs(a).max() * 100)


def test_remove_particles_keeps_the_rest_and_books_the_energy():
    pk = geometry.triangular_lattice(10, 8, 0.01)
    bond = solid.BondClass(1e6, 4e5, 2e5, tensile_force=0.5, cohesion_force=0.5)
    law = solid.ContactLaw(1e6, 4e5, 30.0)

    def make():
        m = solid.LatticeModel.from_packing(
            pk, bond, RHO, T, contact_law=law, track_energy=True, gravity=(0.0, -9.81)
        )
        m.particles.velocity[:] = np.random.default_rng(4).normal(scale=0.05, size=(pk.n, 2))
        return m

    a, b = make(), make()
    a.step(300)
    b.step(300)
    gone = np.flatnonzero(b.particles.position[:, 1] < np.median(b.particles.position[:, 1]))
    kept = b.remove_particles(gone)
    assert b.particles.n == pk.n - gone.size
    # bonds and contacts of the kept particles keep their state, renumbered
    np.testing.assert_array_equal(b.particles.position, a.particles.position[kept])
    assert np.all(b.bonds.i < b.particles.n)
    assert np.all(b.bonds.j < b.particles.n)
    e = b.energy()
    assert e.removed > 0
    b.step(200)
    e = b.energy()
    assert abs(e.balance_error) < 5e-2 * (e.initial + abs(e.external_work))
    # intact bonds still carry no contact force
    k = b.contacts
    held = (k.bond >= 0) & (b.bonds.state[np.maximum(k.bond, 0)] != solid.SEPARATED)
    assert np.all(k.out[held] == 0.0)


def test_near_wall_flags_change_nothing(monkeypatch):
    """Skipping disks far from every wall gives bitwise the same run as checking all."""
    pk = geometry.triangular_lattice(12, 6, 0.01, origin=(0.02, 0.05))
    law = solid.ContactLaw(1e5, 5e4, 30.0, 0.05, 0.05)

    def run(check_all):
        m = _loose(
            pk.position,
            pk.radius,
            law,
            gravity=(0.0, -9.81),
            walls=[
                solid.Wall((0.0, 0.0), (0.3, 0.0)),
                solid.Wall((0.0, 0.0), (0.0, 0.3)),
                solid.Wall((0.3, 0.0), (0.3, 0.3)),
            ],
        )
        low = np.inf  # lowest disk centre over the run (the disks bounce on the floor)
        for _ in range(30):
            m.step(100)
            low = min(low, m.particles.position[:, 1].min())
        return m, low

    a, low = run(False)
    with monkeypatch.context() as patch:
        patch.setattr(solid.LatticeModel, "_update_wall_near", lambda m: m._walls.near.fill(1))
        b, _ = run(True)
    assert a.counters.verlet_rebuilds > 3  # the disks fell onto the floor: flags renewed
    assert np.count_nonzero(a._walls.near) < a.particles.n  # some disks were skipped
    assert np.all(b._walls.near == 1)
    assert low < 0.0101  # they reached the floor
    np.testing.assert_array_equal(a.particles.position, b.particles.position)
    np.testing.assert_array_equal(a._walls.shear_force, b._walls.shear_force)
    np.testing.assert_array_equal(a.wall_forces(), b.wall_forces())


def _broken_slab(reorder):
    """A bonded slab dropped on a floor: some bonds separate, separated pairs touch."""
    r = 0.005
    pk = geometry.triangular_lattice(16, 6, r, origin=(0.01, 0.006))
    bond = solid.BondClass(2e5, 1e5, 5e4, tensile_force=3.0, cohesion_force=4.0)
    law = solid.ContactLaw(2e5, 1e5, 30.0, rolling_stiffness=0.01, rolling_friction=0.05)
    model = solid.LatticeModel.from_packing(
        pk,
        bond,
        RHO,
        T,
        gravity=(0.0, -9.81),
        contact_law=law,
        reorder=reorder,
        walls=[solid.Wall((-1.0, 0.0), (2.0, 0.0))],
        track_energy=True,
    )
    model.particles.velocity[:, 1] = -1.0
    model.particles.velocity[:, 0] = np.linspace(-0.5, 0.5, model.particles.n)
    model.step(300)
    return model


def _touching_ids(model):
    p, k = model.particles, model.contacts
    t = k.touching(p.position, p.radius, model.bonds.state)
    return {tuple(sorted((p.id[a], p.id[b]))) for a, b in zip(k.i[t], k.j[t], strict=True)}


def test_reorder_keeps_contacts_pointing_at_their_bonds():
    """After reorder() the contacts name the renumbered bonds (no stale bond indices)."""
    model = _broken_slab(reorder=False)
    sep = model.bonds.state == solid.SEPARATED
    assert 0 < sep.sum() < model.bonds.n  # separated and intact bonds side by side
    touching = _touching_ids(model)
    assert touching  # separated pairs in contact
    energy = model.contact_stored_energy()
    bond_of_pair = {
        (
            model.particles.id[model.bonds.i[b]],
            model.particles.id[model.bonds.j[b]],
        ): model.bonds.id[b]
        for b in range(model.bonds.n)
    }
    model.reorder()
    assert not np.all(model.particles.id == np.arange(model.particles.n))  # really renumbered
    assert _touching_ids(model) == touching
    assert np.isclose(model.contact_stored_energy(), energy, rtol=1e-12, atol=0.0)
    k, b, ids = model.contacts, model.bonds, model.particles.id
    listed = k.bond >= 0
    np.testing.assert_array_equal(b.i[k.bond[listed]], k.i[listed])
    np.testing.assert_array_equal(b.j[k.bond[listed]], k.j[listed])
    for c in np.flatnonzero(listed):
        key = tuple(sorted((ids[k.i[c]], ids[k.j[c]])))
        assert bond_of_pair[key] == b.id[k.bond[c]]
    # and the run goes on as without the reorder, energy books included
    twin = _broken_slab(reorder=False)
    model.step(50)
    twin.step(50)
    e, f = model.energy(), twin.energy()
    scale = e.initial + abs(e.external_work)
    for name in ("kinetic", "stored", "external_work", "contact", "slip", "broken"):
        assert abs(getattr(e, name) - getattr(f, name)) < 1e-9 * scale, name


def test_particle_and_bond_ids_survive_reorder_and_removal():
    model = _broken_slab(reorder=True)
    p = model.particles
    by_id = dict(zip(p.id, map(tuple, p.position), strict=True))
    pairs = {
        model.bonds.id[b]: (p.id[model.bonds.i[b]], p.id[model.bonds.j[b]])
        for b in range(model.bonds.n)
    }
    model.reorder()
    gone = np.flatnonzero(model.particles.position[:, 0] < 0.05)
    ids_gone = set(model.particles.id[gone])
    model.remove_particles(gone)
    p = model.particles
    assert set(p.id).isdisjoint(ids_gone)
    assert len(set(p.id)) == p.n
    for pid, x in zip(p.id, p.position, strict=True):
        assert by_id[pid] == tuple(x)
    for b in range(model.bonds.n):
        assert set(pairs[model.bonds.id[b]]) == {p.id[model.bonds.i[b]], p.id[model.bonds.j[b]]}


def test_wall_forces_carry_the_weight():
    """A column of disks at rest on a floor: the floor carries m g, the side walls nothing."""
    r = 0.01
    n = 4
    pos = np.column_stack([np.zeros(n), r + 2 * r * np.arange(n)])
    law = solid.ContactLaw(1e5, 5e4, 30.0, 0.5, 0.5)
    model = _loose(
        pos,
        np.full(n, r),
        law,
        gravity=(0.0, -9.81),
        local_damping=0.3,
        walls=[solid.Wall((-1.0, 0.0), (1.0, 0.0)), solid.Wall((0.5, 0.0), (0.5, 1.0))],
    )
    model.step(20_000)
    weight = float(model.particles.mass.sum()) * 9.81
    f = model.wall_forces()
    assert f.shape == (2, 2)
    np.testing.assert_allclose(f[0], [0.0, -weight], rtol=0, atol=1e-9 * weight)
    np.testing.assert_array_equal(f[1], [0.0, 0.0])
    # the same force the floor's contact law puts on the bottom disk, with the opposite sign
    assert np.isclose(model._walls.out[0, 1], weight, rtol=1e-9)


def test_wall_applies_rolling_resistance_of_its_law():
    """Walls use the contact law, rolling resistance included.

    A spinning disk held on a frictionless floor is braked by the rolling moment, capped at
    ``mu_r R* kn delta`` with ``R* = r`` (the wall is flat).
    """
    r, delta = 0.01, 1e-4
    kn, mu_r = 1e5, 0.2
    law = solid.ContactLaw(kn, 5e4, 0.0, rolling_stiffness=50.0, rolling_friction=mu_r)
    model = _loose(
        np.array([[0.0, r - delta]]),
        np.full(1, r),
        law,
        walls=[solid.Wall((-1.0, 0.0), (1.0, 0.0))],
    )
    model.hold([0], "xy")
    w0 = 1000.0
    model.particles.spin[0] = w0
    model.step(10)  # the rolling spring reaches its cap within a few steps
    cap = mu_r * r * kn * delta
    assert np.isclose(model._walls.rolling_moment[0, 0], -cap, rtol=1e-12)
    w1 = model.particles.spin[0]
    model.step(100)
    inertia = model.particles.inertia[0]
    expect = w1 - 100 * model.time_step * cap / inertia  # constant braking moment
    assert 0.0 < expect < w1
    assert np.isclose(model.particles.spin[0], expect, rtol=1e-9)
    # the same moment as a disk-disk contact would give, sign included: it opposes the spin
    assert model._walls.out[0, 2] < 0.0


def test_wall_and_disk_contacts_share_the_law_and_its_signs():
    """A wall is a partner of infinite mass and radius in the same law.

    A disk sliding and spinning on a wall, and the same disk on a held disk of radius
    R >> r (R* -> r), slow down alike: the lever arms differ by ``delta / r`` (the wall's
    contact point is on the wall, the disks' at ``d r_i / (r_i + r_j)``), ``R*`` by ``r / R``.
    """
    r, big, delta = 0.01, 1e3, 1e-5
    law = solid.ContactLaw(1e5, 5e4, 20.0, 0.3, 0.2, rolling_stiffness=0.5, rolling_friction=0.1)

    def run(with_wall):
        if with_wall:
            pos, rad, walls = (
                np.array([[0.0, r - delta]]),
                np.full(1, r),
                [solid.Wall((-1.0, 0.0), (1.0, 0.0))],
            )
        else:
            pos = np.array([[0.0, r - delta], [0.0, -big]])
            rad, walls = np.array([r, big]), []
        pk = geometry.Packing(pos, rad)
        m = solid.LatticeModel(
            solid.Particles.from_packing(pk, RHO, T),
            solid.Bonds.from_pairs(np.zeros((0, 2))),
            solid.BondClassTable.from_classes([solid.BondClass(1.0, 0.0)]),
            contact_law=law,
            walls=walls,
            time_step=2e-6,
            skin=1e-3,
        )
        if not with_wall:
            m.hold([1], "all")
        m.hold([0], "y")
        m.particles.velocity[0, 0] = 0.05
        m.particles.spin[0] = 3.0
        m.step(100)
        return m.particles.velocity[0, 0] - 0.05, m.particles.spin[0] - 3.0

    wall, disk = run(True), run(False)
    assert wall[0] < -5e-3  # friction acted
    assert wall[1] < -1.0  # and rolling resistance
    np.testing.assert_allclose(wall, disk, rtol=2e-3)  # O(delta / r) = 1e-3


@pytest.mark.parametrize("bonded", [False, True])
def test_reorder_of_sliding_contacts_changes_nothing_but_round_off(bonded):
    """A pair whose ends swap keeps its shear force (a component along its own tangent).

    Frictional, rolling contacts of a granular gas (no bonds at all, or bonds that all broke)
    are renumbered mid-run by `reorder`; the run goes on as without it, to round-off.
    """
    lattice = geometry.triangular_lattice(8, 8, 0.005)
    scrambled = np.random.default_rng(3).permutation(lattice.n)  # reorder() swaps many pairs
    pk = geometry.Packing(lattice.position[scrambled], lattice.radius[scrambled])
    law = solid.ContactLaw(1e6, 4e5, 30.0, rolling_stiffness=0.02, rolling_friction=0.1)
    weak = solid.BondClass(1e6, 4e5, 2e5, tensile_force=1e-6, cohesion_force=1e-6)

    def run(reorder):
        if bonded:
            model = solid.LatticeModel.from_packing(
                pk, weak, RHO, T, reorder=False, contact_law=law, gravity=(0.0, 0.0)
            )
        else:
            model = solid.LatticeModel(
                solid.Particles.from_packing(pk, RHO, T),
                solid.Bonds.from_pairs(np.zeros((0, 2))),
                solid.BondClassTable.from_classes([weak]),
                contact_law=law,
                gravity=(0.0, 0.0),
            )
        angle = np.random.default_rng(1).uniform(0.0, 2.0 * np.pi, pk.n)
        model.particles.velocity[:] = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        model.step(40)
        if reorder:
            perm = model.reorder()
            assert not np.array_equal(perm, np.arange(pk.n))
        model.step(40)
        out = np.empty_like(model.particles.position)
        out[model.particles.id] = model.particles.position
        return out

    a, b = run(False), run(True)
    # with the shear force flipped on a swap the disks drifted apart by microns
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
