"""Contacts and walls: detection against brute force, Newton 3, Coulomb cap, bond hand-off."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid
from particle_lattice.solid.contacts import ContactState

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
RHO, T = 2500.0, 0.01


def _loose(positions, radii, law, **kw):
    pk = geometry.Packing(positions, radii)
    return solid.LatticeModel(
        solid.Particles.from_packing(pk, RHO, T),
        solid.Bonds.from_pairs(np.zeros((0, 2))),
        solid.BondClassTable.from_classes([solid.BondClass(1.0, 0.0)]),
        contact_law=law,
        **kw,
    )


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
    f = np.zeros((p.n, 2))
    t = np.zeros(p.n)
    np.add.at(f, c.i, out[:, :2])
    np.add.at(f, c.j, -out[:, :2])
    np.add.at(t, c.i, out[:, 2])
    np.add.at(t, c.j, out[:, 3])
    scale = np.abs(out).max() + 1e-300
    assert np.abs(f.sum(axis=0)).max() <= 1e-12 * scale * max(c.n, 1)
    x = p.position
    torque = np.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0]) + t.sum()
    assert abs(torque) <= 1e-12 * scale * max(c.n, 1)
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
    roll_cap = 0.1 * r_eff * law.normal_stiffness * np.maximum(delta, 0)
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
    assert not model._wall_active[0]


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


def test_granular_run_is_identical_on_one_and_two_threads():
    import numba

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
        )
        model.step(300)
        results.append((model.particles.position.copy(), model.contacts.shear_force.copy()))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])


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
        out[model.order] = model.particles.position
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


def test_near_wall_flags_change_nothing():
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
        if check_all:
            m._update_wall_near = lambda: m._wall_near.fill(1)
            m._wall_near.fill(1)
        m.step(3000)
        return m

    a, b = run(False), run(True)
    assert a.contact_rebuilds > 3  # the disks fell onto the floor: lists and flags renewed
    assert np.count_nonzero(a._wall_near) < a.particles.n  # some disks were skipped
    assert a.particles.position[:, 1].min() < 0.0101  # they reached the floor
    np.testing.assert_array_equal(a.particles.position, b.particles.position)
    np.testing.assert_array_equal(a._wall_fs, b._wall_fs)
