"""Case ``energy_balance``: energy bookkeeping of a fracturing impact with fragment contacts.

Setup. A bonded disc of ``D`` particle diameters cut from a random packing
(`verification._fracture.random_disc`, no flats; bonds within
`geometry.random_packing.RECOMMENDED_BOND_GAP`, the breakable rock bonds of
`verification._fracture`) moves at 3 m/s onto a static `solid.Wall` 0.1 mm below it. It
cracks at the wall and the fragments collide with each other and with the wall through the
contact law (bond ``Kn, Ks``, friction 30 deg, normal and shear dashpots for a restitution of
0.5 on the disk mass: pair reduced mass ``m/2``, wall ``m``). No gravity, no local damping,
no bond viscosity.

Measures. With ``track_energy=True`` the model's `EnergyReport` gives kinetic + stored (bonds,
contacts, wall contacts) + dissipated (contact and wall dashpots and friction, bond slip,
broken-bond energy) against the initial kinetic energy plus external work (zero: the wall is
static). The error is the largest ``|balance_error| / initial`` over 20 samples of the run.
The same run at 1, 1/2 and 1/4 of the default step over the same simulated time: each error
(tolerance 0.1 at the default step, 0.03 at the finest) and the convergence, the ratio of the
finest to the default step's error (tolerance 0.5, i.e. an observed order above 1/2). The
residual comes from contacts that open and close between steps (the spring energy of a
contact is not conserved by the step in which it starts or ends) and is first order in dt.

Expected runtime: small about 6 s (D = 20, 3 ms), full about 50 s (D = 30, 6 ms) on the
loaded machine.
"""

from __future__ import annotations

import time

import numpy as np

from particle_lattice import geometry, solid

from . import _fracture as fr
from ._harness import Record, format_table

CASE = "energy_balance"
SPEED = 3.0  # impact speed [m/s]
RESTITUTION = 0.5
FRACTIONS = (1.0, 0.5, 0.25)
TOL = {1.0: 0.1, 0.5: None, 0.25: 0.03}
TOL_RATIO = 0.5
SAMPLES = 20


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


def simulate(pk, pairs, mp, fraction: float, duration: float) -> dict:
    """One impact run at ``fraction`` of the default step for ``duration`` [s]."""
    model = _model(pk, pairs, mp)
    model.set_time_step(fraction * model.time_step)
    n = int(round(duration / model.time_step))
    worst = 0.0
    t0 = time.perf_counter()
    for k in range(SAMPLES):
        model.step(n * (k + 1) // SAMPLES - n * k // SAMPLES)
        rep = model.energy()
        worst = max(worst, abs(rep.balance_error) / rep.initial)
    wall_s = time.perf_counter() - t0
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
            CASE, {**res, "D_diameters": n_diam, "speed_m_s": SPEED},
            f"D={n_diam:g}d impact, dt={f:g} x default: max |balance| / E0",
            res["max_rel_error"], TOL[f], res["wall_s"],
        ))  # fmt: skip
    ratio = errs[FRACTIONS[-1]] / errs[FRACTIONS[0]]
    records.append(Record(
        CASE, {"errors": errs, "observed_order": float(-np.log(ratio) / np.log(4.0))},
        "error(dt/4) / error(dt) (convergence)", ratio, TOL_RATIO, 0.0,
    ))  # fmt: skip
    return records


if __name__ == "__main__":
    print(format_table(run("full")))
