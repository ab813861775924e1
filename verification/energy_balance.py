"""Cases ``energy_balance`` and ``energy_balance_contacts``: energy books of contacts.

``energy_balance``. A bonded disc of ``D`` particle diameters cut from a random packing
(`verification._fracture.random_disc`, no flats; bonds within
`geometry.random_packing.RECOMMENDED_BOND_GAP`, the breakable rock bonds of
`verification._fracture`) moves at 3 m/s onto a static `solid.Wall` 0.1 mm below it. It
cracks at the wall and the fragments collide with each other and with the wall through the
contact law (bond ``Kn, Ks``, friction 30 deg, normal and shear dashpots for a restitution of
0.5 on the disk mass: pair reduced mass ``m/2``, wall ``m``). No gravity, no local damping,
no bond viscosity. Error tolerance 0.01 at every step. The convergence ratio is reported, not
judged: what remains (about 1e-3 at every step) does not come from the contacts but from the
rate-form bond law with rotation, which does not conserve energy (an unbreakable disc of the
same bonds with random spins and no contacts shows the same floor, about 2e-4, at 1, 1/2 and
1/4 of the default step; with rotation off the impact converges at second order).

``energy_balance_contacts``. A triangular lattice of ``N x N`` disks (radius 5 mm, 2500
kg/m^3, thickness 1 cm) bonded with ``Kn = 1e6 N/m``, ``Ks = 0.4 Kn``, ``Kr = 0.2 Kn`` and
strengths of 1e-6 N, so that every bond breaks within the first steps into frictional
contacts, inside a box of four static walls 0.1 mm away. Each disk starts at 1 m/s in a
random direction. Contacts: ``kn = Kn``, ``ks = 0.4 Kn``, friction 30 deg, normal and shear
dashpots for a restitution of 0.5 (pair reduced mass ``m/2``, walls ``m``). Tolerances 0.03
at the default step and 3e-3 at a quarter of it; the convergence ratio (finest over default
error) is judged against 1/8, i.e. an observed order above 3/2 (the books are second order,
docs/solid.md, energy; a first-order booking gives 1/4).

Measures (both cases). With ``track_energy=True`` the model's `EnergyReport` gives kinetic +
stored (bonds, contacts, wall contacts) + dissipated (contact and wall dashpots and friction,
bond slip, broken-bond energy) against the initial energy plus external work (zero: the walls
are static). The error is the largest ``|balance_error| / initial`` over 20 samples of the
run. The same run at 1, 1/2 and 1/4 of the default step over the same simulated time: each
error and the ratio of the finest to the default step's error, with the observed order
``-log(ratio) / log(4)``. What remains in ``energy_balance_contacts`` is the normal spring
of contacts that open or close between steps (the step in which a contact starts or ends
integrates its spring force by the trapezoid over a fraction of the step only): second order.

Expected runtime: ``energy_balance`` small about 6 s (D = 20, 3 ms), full about 50 s (D = 30,
6 ms) on the loaded machine; ``energy_balance_contacts`` under a second at both sizes (N = 12,
3 ms small; N = 24, 5 ms full), compilation aside.
"""

from __future__ import annotations

import time

import numpy as np

from particle_lattice import geometry, solid

from . import _fracture as fr
from ._harness import Record, format_table

CASE = ("energy_balance", "energy_balance_contacts")
SPEED = 3.0  # impact speed [m/s]
RESTITUTION = 0.5
FRACTIONS = (1.0, 0.5, 0.25)
TOL = {1.0: 0.01, 0.5: 0.01, 0.25: 0.01}
SAMPLES = 20
# energy_balance_contacts
GAS_RADIUS, GAS_DENSITY, GAS_THICKNESS = 0.005, 2500.0, 0.01  # [m], [kg/m^3], [m]
GAS_KN = 1e6  # [N/m]
GAS_SPEED = 1.0  # [m/s]
GAS_FRICTION = 30.0  # [deg]
TOL_GAS = {1.0: 0.03, 0.5: None, 0.25: 3e-3}
TOL_GAS_RATIO = 0.125


def _model(pk, pairs, mp):
    particles = solid.Particles.from_packing(pk, mp.particle_density, fr.THICKNESS)
    particles.velocity[:, 1] = -SPEED
    m = float(np.mean(particles.mass))
    law = solid.ContactLaw.with_restitution(mp.kn, mp.ks, 30.0, RESTITUTION, 0.5 * m)
    wall_law = solid.ContactLaw.with_restitution(mp.kn, mp.ks, 30.0, RESTITUTION, m)
    y0 = float((pk.position[:, 1] - pk.radius).min()) - 1e-4
    span = float(np.ptp(pk.position[:, 0])) + 1.0
    return solid.LatticeModel(
        particles, solid.Bonds.from_pairs(pairs),
        solid.BondClassTable.from_classes([fr.breakable_class(mp)]), contact_law=law,
        walls=[solid.Wall((-span, y0), (span, y0))], wall_law=wall_law, track_energy=True,
        gravity=(0.0, 0.0),
    )  # fmt: skip


def gas_model(n_side: int) -> solid.LatticeModel:
    """The ``energy_balance_contacts`` lattice (module docstring), velocities set."""
    r = GAS_RADIUS
    pk = geometry.triangular_lattice(n_side, n_side, r)
    bond = solid.BondClass(
        GAS_KN, 0.4 * GAS_KN, 0.2 * GAS_KN, tensile_force=1e-6, cohesion_force=1e-6
    )
    m = GAS_DENSITY * np.pi * r * r * GAS_THICKNESS
    ks = 0.4 * GAS_KN
    law = solid.ContactLaw.with_restitution(GAS_KN, ks, GAS_FRICTION, RESTITUTION, 0.5 * m)
    wall_law = solid.ContactLaw.with_restitution(GAS_KN, ks, GAS_FRICTION, RESTITUTION, m)
    lo = pk.position.min(axis=0) - r - 1e-4
    hi = pk.position.max(axis=0) + r + 1e-4
    walls = [
        solid.Wall((lo[0] - r, lo[1]), (hi[0] + r, lo[1])),
        solid.Wall((lo[0] - r, hi[1]), (hi[0] + r, hi[1])),
        solid.Wall((lo[0], lo[1] - r), (lo[0], hi[1] + r)),
        solid.Wall((hi[0], lo[1] - r), (hi[0], hi[1] + r)),
    ]
    model = solid.LatticeModel.from_packing(
        pk, bond, GAS_DENSITY, GAS_THICKNESS, contact_law=law, walls=walls,
        wall_law=wall_law, track_energy=True, gravity=(0.0, 0.0),
    )  # fmt: skip
    angle = np.random.default_rng(1).uniform(0.0, 2.0 * np.pi, model.particles.n)
    model.particles.velocity[:] = GAS_SPEED * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return model


def _worst_balance(model, fraction: float, duration: float):
    """Step ``model`` at ``fraction`` of its step for ``duration`` [s]; the largest error."""
    model.set_time_step(fraction * model.time_step)
    n = int(round(duration / model.time_step))
    worst = 0.0
    t0 = time.perf_counter()
    for k in range(SAMPLES):
        model.step(n * (k + 1) // SAMPLES - n * k // SAMPLES)
        rep = model.energy()
        worst = max(worst, abs(rep.balance_error) / rep.initial)
    return n, rep, worst, time.perf_counter() - t0


def simulate_gas(n_side: int, fraction: float, duration: float) -> dict:
    """One ``energy_balance_contacts`` run at ``fraction`` of the default step."""
    model = gas_model(n_side)
    n, rep, worst, wall_s = _worst_balance(model, fraction, duration)
    b = model.bonds
    return {
        "particles": int(model.particles.n), "bonds": int(b.n), "dt_fraction": fraction,
        "dt_s": model.time_step, "steps": n, "simulated_s": model.time,
        "separated": int(np.sum(b.state == solid.SEPARATED)),
        "initial_J": rep.initial, "kinetic_J": rep.kinetic, "stored_J": rep.stored,
        "contact_dissipated_J": rep.contact, "slip_J": rep.slip, "broken_J": rep.broken,
        "final_balance_error_J": rep.balance_error, "max_rel_error": worst, "wall_s": wall_s,
    }  # fmt: skip


def simulate(pk, pairs, mp, fraction: float, duration: float) -> dict:
    """One impact run at ``fraction`` of the default step for ``duration`` [s]."""
    model = _model(pk, pairs, mp)
    n, rep, worst, wall_s = _worst_balance(model, fraction, duration)
    b = model.bonds
    return {
        "particles": int(pk.n), "bonds": int(b.n), "dt_fraction": fraction,
        "dt_s": model.time_step, "steps": n, "simulated_s": model.time,
        "separated": int(np.sum(b.state == solid.SEPARATED)),
        "contact_rebuilds": model.counters.verlet_rebuilds,
        "initial_J": rep.initial, "kinetic_J": rep.kinetic, "stored_J": rep.stored,
        "contact_dissipated_J": rep.contact, "slip_J": rep.slip, "broken_J": rep.broken,
        "external_work_J": rep.external_work, "final_balance_error_J": rep.balance_error,
        "max_rel_error": worst, "wall_s": wall_s,
    }  # fmt: skip


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    from particle_lattice.geometry.random_packing import RECOMMENDED_BOND_GAP

    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    n_diam, duration = (20.0, 3e-3) if size == "small" else (30.0, 6e-3)
    mp = fr.rock()
    pk = fr.random_disc(n_diam, flat_deg=0.0)
    pairs = geometry.find_bonds(pk, RECOMMENDED_BOND_GAP)
    records: list[Record] = []
    errs = {}
    for f in FRACTIONS:
        res = simulate(pk, pairs, mp, f, duration)
        errs[f] = res["max_rel_error"]
        records.append(Record(
            CASE[0], {**res, "D_diameters": n_diam, "speed_m_s": SPEED},
            f"D={n_diam:g}d impact, dt={f:g} x default: max |balance| / E0",
            res["max_rel_error"], TOL[f], res["wall_s"],
        ))  # fmt: skip
    records.append(_convergence(CASE[0], errs, None))
    n_side, duration = (12, 3e-3) if size == "small" else (24, 5e-3)
    errs = {}
    for f in FRACTIONS:
        res = simulate_gas(n_side, f, duration)
        errs[f] = res["max_rel_error"]
        records.append(Record(
            CASE[1], {**res, "N": n_side, "speed_m_s": GAS_SPEED},
            f"{n_side}x{n_side} broken lattice, dt={f:g} x default: max |balance| / E0",
            res["max_rel_error"], TOL_GAS[f], res["wall_s"],
        ))  # fmt: skip
    records.append(_convergence(CASE[1], errs, TOL_GAS_RATIO))
    return records


def _convergence(case: str, errs: dict, tolerance) -> Record:
    """The ratio error(dt/4) / error(dt) and the observed order."""
    ratio = errs[FRACTIONS[-1]] / errs[FRACTIONS[0]]
    return Record(
        case, {"errors": errs, "observed_order": float(-np.log(ratio) / np.log(4.0))},
        "error(dt/4) / error(dt) (convergence)", ratio, tolerance, 0.0,
    )  # fmt: skip


if __name__ == "__main__":
    print(format_table(run("full")))
