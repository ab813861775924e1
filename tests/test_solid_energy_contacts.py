"""Energy books of contacts and walls (docs/solid.md, energy): leapfrog-consistent, second order.

A lattice whose bonds all break into frictional, damped contacts balances to second order in
the step; an elastic contact spring books no dissipation (its work is stored, to round-off);
a moving wall's work and a vanishing wall (a trapdoor) are booked at the same time level.
"""

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
R, RHO, T, KN = 0.005, 2500.0, 0.01, 1e6
MASS = RHO * np.pi * R * R * T


def _broken_lattice(
    n_side=8,
    friction=30.0,
    restitution=0.5,
    rolling=False,
    walls=False,
    wall_speed=0.0,
    remove_at=np.inf,
    seed=1,
):
    """A bonded lattice whose bonds all break at once into contacts, disks at 1 m/s."""
    pk = geometry.triangular_lattice(n_side, n_side, R)
    bond = solid.BondClass(KN, 0.4 * KN, 0.2 * KN, tensile_force=1e-6, cohesion_force=1e-6)
    roll = {"rolling_stiffness": 0.02, "rolling_friction": 0.1} if rolling else {}
    if restitution < 1.0:
        law = solid.ContactLaw.with_restitution(
            KN, 0.4 * KN, friction, restitution, 0.5 * MASS, **roll
        )
        wall_law = solid.ContactLaw.with_restitution(
            KN, 0.4 * KN, friction, restitution, MASS, **roll
        )
    else:
        law = wall_law = solid.ContactLaw(KN, 0.4 * KN, friction, **roll)
    box = []
    if walls:
        lo = pk.position.min(axis=0) - R - 1e-4
        hi = pk.position.max(axis=0) + R + 1e-4
        box = [
            solid.Wall((lo[0] - R, lo[1]), (hi[0] + R, lo[1]), (0.0, wall_speed), remove_at),
            solid.Wall((lo[0] - R, hi[1]), (hi[0] + R, hi[1]), (0.0, -wall_speed)),
            solid.Wall((lo[0], lo[1] - R), (lo[0], hi[1] + R)),
            solid.Wall((hi[0], lo[1] - R), (hi[0], hi[1] + R)),
        ]
    model = solid.LatticeModel.from_packing(
        pk,
        bond,
        RHO,
        T,
        contact_law=law,
        walls=box,
        wall_law=wall_law if box else None,
        track_energy=True,
        gravity=(0.0, 0.0),
    )
    angle = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, model.particles.n)
    model.particles.velocity[:] = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return model


def _worst_balance(fraction, duration=2e-3, samples=10, **kw):
    """Largest |balance_error| / supplied over the run at ``fraction`` of the default step.

    The energy supplied is the initial energy plus the work of moving walls.
    """
    model = _broken_lattice(**kw)
    model.set_time_step(fraction * model.time_step)
    n = int(round(duration / model.time_step))
    worst = 0.0
    for k in range(samples):
        model.step(n * (k + 1) // samples - n * k // samples)
        e = model.energy()
        worst = max(worst, abs(e.balance_error) / (e.initial + abs(e.external_work)))
    assert not np.any(model.bonds.state == solid.INTACT)  # failed bonds: a lattice of contacts
    return worst


@pytest.mark.parametrize("walls", [False, True])
def test_a_lattice_broken_into_frictional_contacts_balances_to_second_order(walls):
    """The issue's class: contact books of first order gave 10-15 % at the default step."""
    coarse = _worst_balance(1.0, walls=walls)
    fine = _worst_balance(0.25, walls=walls)
    assert coarse < 0.03
    assert fine < 0.125 * coarse  # observed order above 3/2 (first order gives 1/4)


def test_a_wall_vanishing_under_loaded_contacts_is_booked():
    """A trapdoor opening mid-impact: its springs' energy and half-step work are booked."""
    kw = {"walls": True, "restitution": 0.2, "remove_at": 2e-4, "duration": 5e-4}
    coarse = _worst_balance(1.0, **kw)
    fine = _worst_balance(0.25, **kw)
    assert coarse < 0.03
    assert fine < 0.125 * coarse  # without the booking: about 3e-3 at every step


@SETTINGS
@given(
    friction=st.floats(0.0, 60.0),
    restitution=st.floats(0.2, 1.0),
    rolling=st.booleans(),
    walls=st.booleans(),
    wall_speed=st.floats(0.0, 0.5),
    seed=st.integers(0, 1000),
)
def test_random_contact_runs_balance_within_the_stated_tolerance(
    friction, restitution, rolling, walls, wall_speed, seed
):
    """0.03 of the energy supplied at the default step (verification energy_balance_contacts).

    Relative to the initial energy plus the work of the walls (moving walls may supply
    several times the initial energy).
    """
    worst = _worst_balance(
        1.0,
        duration=1e-3,
        n_side=6,
        friction=friction,
        restitution=restitution,
        rolling=rolling,
        walls=walls,
        wall_speed=wall_speed,
        seed=seed,
    )
    assert worst < 0.03


def _held_pair(overlap, ks_ratio, rotation, fraction, friction):
    """Disk 0 held, disk 1 pressed into it along x (its x held): the contact stays closed.

    With rotation an elastic rolling spring takes away the free mode (disk 1 rolling along
    disk 0 without slip would open the contact).
    """
    pk = geometry.Packing(np.array([[0.0, 0.0], [2.0 * R - overlap * R, 0.0]]), np.full(2, R))
    ks = ks_ratio * KN
    roll = {"rolling_stiffness": ks * R * R, "rolling_friction": 1e3} if rotation else {}
    law = solid.ContactLaw(KN, ks, friction, **roll)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solid.LargeInitialOverlap)
        model = solid.LatticeModel(
            solid.Particles.from_packing(pk, RHO, T),
            solid.Bonds.from_pairs(np.zeros((0, 2))),
            solid.BondClassTable.from_classes([solid.BondClass(KN, 0.0)]),
            contact_law=law,
            track_energy=True,
            gravity=(0.0, 0.0),
            rotation=rotation,
        )
    model.hold(0)
    model.hold(1, "x")
    model.set_time_step(fraction * model.time_step)
    return model


@SETTINGS
@given(
    overlap=st.floats(1e-3, 0.05),
    ks_ratio=st.floats(0.1, 1.0),
    speed_fraction=st.floats(0.05, 0.5),
    spin=st.floats(-1.0, 1.0),
    rotation=st.booleans(),
    fraction=st.floats(0.2, 1.0),
)
def test_an_elastic_contact_spring_books_no_dissipation(
    overlap, ks_ratio, speed_fraction, spin, rotation, fraction
):
    """A closed contact oscillating on its shear (and rolling) spring below the cap.

    The work of an elastic spring is stored, so nothing is dissipated, to round-off (the
    first-order books dissipated ``ks g_s^2 dt^2 / 2`` a step, about 1e-2 of the energy).
    """
    model = _held_pair(overlap, ks_ratio, rotation, fraction, friction=89.0)
    ks = ks_ratio * KN
    omega = np.sqrt(ks / MASS)
    # tangential amplitude v / omega: well below the slip displacement tan(89) kn delta / ks,
    # and small enough that the overlap changes by less than 1 % (d grows by y^2 / 2d)
    delta = overlap * R
    slip = np.tan(np.radians(89.0)) * KN * delta / ks
    amplitude = speed_fraction * min(0.5 * slip, 0.1 * np.sqrt(4.0 * R * delta))
    model.particles.velocity[1] = (0.0, amplitude * omega)
    model.particles.spin[1] = spin * amplitude * omega / R
    model.step(400)
    e = model.energy()
    assert e.initial > 0
    p = model.particles
    assert model.contacts.touching(p.position, p.radius, model.bonds.state).all()
    assert abs(e.contact) <= 1e-10 * e.initial
    assert abs(e.balance_error) <= 1e-3 * e.initial  # the geometric non-linearity remains


@SETTINGS
@given(
    offset=st.floats(-1.5, 1.5),
    speed=st.floats(0.1, 3.0),
    spin=st.floats(-200.0, 200.0),
    fraction=st.floats(0.2, 1.0),
)
def test_a_frictionless_elastic_collision_books_zero_dissipation(offset, speed, spin, fraction):
    """Oblique collision of two spinning disks, no friction, no dashpot: nothing dissipated."""
    pk = geometry.Packing(np.array([[0.0, 0.0], [2.5 * R, offset * R]]), np.full(2, R))
    model = solid.LatticeModel(
        solid.Particles.from_packing(pk, RHO, T),
        solid.Bonds.from_pairs(np.zeros((0, 2))),
        solid.BondClassTable.from_classes([solid.BondClass(KN, 0.0)]),
        contact_law=solid.ContactLaw(KN, 0.4 * KN, 0.0),
        track_energy=True,
        gravity=(0.0, 0.0),
    )
    model.set_time_step(fraction * model.time_step)
    model.particles.velocity[0] = (speed, 0.0)
    model.particles.spin[:] = (spin, -spin)
    model.step(int(round(3 * R / speed / model.time_step)))
    e = model.energy()
    assert e.contact == 0.0
    # only the normal spring of the steps in which the contact closes and opens remains: at
    # most kn (v_n dt)^2 / 8 each, against m* v_n^2 / 2 of the normal motion (m* = m / 2)
    omega_dt2 = KN / (0.5 * MASS) * model.time_step**2
    assert abs(e.balance_error) <= 0.5 * omega_dt2 * e.initial
