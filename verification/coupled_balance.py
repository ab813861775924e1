"""Case ``coupled_balance``: fluid mass through remeshing, and the coupled energy balance.

Setup. A square triangular lattice (``N x N`` disks, radius 5 mm, thickness 10 mm, rock-like
unbreakable bonds, no damping and no viscosity: a dynamic run) saturated with water at rest,
with a pressure pulse: the centre particle's cell starts at 20 MPa, everything else at 0; all
boundaries undrained and free (ambient 0).

Measures.

- **Fluid mass through remeshing** (permeability 1e-14 m^2, the mesh rebuilt at every step on
  purpose by a tiny `coupling.RemeshPolicy` displacement bound): the largest relative
  mass-balance error of the fluid over every coupling step (`fluid.MassBalance.relative_error`,
  relative to the stored mass), remeshes in between (tolerance 1e-12).
- **Energy** (impermeable, k = 0, no remeshing): the fluid is then an elastic medium whose
  energy is a function of the cell volumes, ``E_f = sum_a B [a_a ln(a_a / V_a) - (a_a - V_a)]``
  (``a_a = V_a (1 + p_a / B)`` the volume of the cell's water at zero pressure, fixed), and the
  pressure force is exactly ``-dE_f/dx`` (`coupling.exchange`). The coupled system is
  Hamiltonian and the leapfrog step conserves its energy to second order: the largest
  ``|E(t) - E(0)| / E(0)`` over the run, with ``E`` the solid's leapfrog kinetic and stored
  energy (`solid.LatticeModel.energy`) plus ``E_f`` at the same instant, at 1, 1/2 and 1/4 of
  the coupled default step over the same simulated time (tolerance 1e-3 at the default step),
  and the observed order (at least 1.8). The drift has a floor independent of the step, the
  solid's own: the rate-form bond law conserves energy only to a relative error proportional
  to the amplitude (`energy_conservation`), so the pulse is small (1 MPa) and the order is
  taken from the differences of successive halvings, ``(d1 - d2) / (d2 - d3) = 2^order``; the
  record gives the extrapolated floor.

Expected runtime: small about 40 s (N = 12), full about 3 min (N = 24).
"""

from __future__ import annotations

import math
import time

import numpy as np

from particle_lattice import fluid, geometry, solid
from particle_lattice.coupling import PoreFluid, RemeshPolicy, Simulation
from particle_lattice.coupling.exchange import PermeabilityLaw

from ._harness import Record, format_table

CASE = "coupled_balance"
RADIUS, THICKNESS = 0.005, 0.01
YOUNG, POISSON, DENSITY = 20e9, 0.2, 2700.0
WATER = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
PULSE = 1e6  # [Pa]
PERMEABILITY = 1e-14  # [m^2] of the remeshing run
FRACTIONS = (1.0, 0.5, 0.25)
STEPS = 300  # steps at the default step
TOL_MASS = 1e-12
TOL_ENERGY = 1e-3
TOL_ORDER = 1.8
SIZES = {"small": 12, "full": 24}


def _setup(n: int, permeability: float, remesh: RemeshPolicy, track_energy: bool):
    micro = solid.triangular_micro_parameters(
        YOUNG, POISSON, DENSITY, 1e12, 1e12, 30.0, radius=RADIUS, thickness=THICKNESS
    )
    pk = geometry.triangular_lattice(n, n, RADIUS)
    model = solid.LatticeModel.from_packing(
        pk,
        solid.BondClass(micro.kn, micro.ks, micro.kr),
        micro.particle_density,
        THICKNESS,
        viscosity=False,
        track_energy=track_energy,
    )
    x = model.particles.position
    centre = int(np.argmin(np.linalg.norm(x - x.mean(axis=0), axis=1)))
    p0 = np.zeros(model.particles.n)
    p0[centre] = PULSE
    spec = PoreFluid(WATER, PermeabilityLaw(permeability), pressure=p0, remesh=remesh)
    return model, Simulation(model, spec)


def mass_through_remeshing(n: int) -> dict:
    """Largest relative mass-balance error over a run that remeshes every few steps."""
    model, sim = _setup(n, PERMEABILITY, RemeshPolicy(min_angle=0.0, max_displacement=1e-6), False)
    worst = 0.0
    t0 = time.perf_counter()
    for _ in range(STEPS):
        sim.run(steps=1)
        worst = max(worst, sim.link.flow.balance().relative_error)
    return {"particles": int(model.particles.n), "steps": STEPS, "remeshes": sim.link.remeshes,
            "mass_error": worst, "wall_s": time.perf_counter() - t0}  # fmt: skip


def fluid_energy(pore_volume, zero_pressure_volume, bulk: float) -> float:
    """Elastic energy of the cells' water [J]: ``sum B [a ln(a / V) - (a - V)]``."""
    v, a = pore_volume, zero_pressure_volume
    on = v > 0
    return float(np.sum(bulk * (a[on] * np.log(a[on] / v[on]) - (a[on] - v[on]))))


def energy_drift(n: int, fraction: float) -> dict:
    """Largest relative drift of the coupled energy at ``fraction`` of the default step."""
    model, sim = _setup(n, 0.0, RemeshPolicy(min_angle=0.0, max_displacement=1e9), True)
    model.set_time_step(fraction * model.time_step)
    flow = sim.link.flow
    bulk = WATER.bulk_modulus
    zero_volume = flow.pore_volume * (1.0 + flow.pressure / bulk)
    steps = int(round(STEPS / fraction))
    e_f = [fluid_energy(flow.pore_volume, zero_volume, bulk)]
    e0 = e_f[0] + model.stored_energy()
    worst = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.run(steps=1)
        e_f.append(fluid_energy(flow.pore_volume, zero_volume, bulk))
        rep = model.energy()  # at the time of the last force evaluation: one step back
        total = rep.kinetic + rep.stored + e_f[-2]
        worst = max(worst, abs(total - e0) / e0)
    return {"particles": int(model.particles.n), "fraction": fraction, "dt_s": model.time_step,
            "steps": steps, "E0_J": e0, "drift": worst,
            "wall_s": time.perf_counter() - t0}  # fmt: skip


def run(size: str = "full") -> list[Record]:
    """Run the case and return its records."""
    n = SIZES[size]
    m = mass_through_remeshing(n)
    records = [
        Record(CASE, {k: m[k] for k in ("particles", "steps", "remeshes")},
               "max fluid mass-balance error / stored mass, remeshing",
               m["mass_error"], TOL_MASS, m["wall_s"])
    ]  # fmt: skip
    drifts = []
    for f in FRACTIONS:
        r = energy_drift(n, f)
        drifts.append(r["drift"])
        params = {k: r[k] for k in ("particles", "fraction", "dt_s", "steps", "E0_J")}
        records.append(
            Record(CASE, params, "max |E - E0| / E0, solid + fluid (k = 0)", r["drift"],
                   TOL_ENERGY if f == 1.0 else None, r["wall_s"])
        )  # fmt: skip
    # drift = C dt^2 + floor: the order from the differences of successive halvings
    d1, d2, d3 = drifts
    order = math.log((d1 - d2) / (d2 - d3)) / math.log(2.0) if d1 > d2 > d3 else 0.0
    floor = d3 - (d2 - d3) / (2.0**order - 1.0) if order > 0 else d3
    records.append(
        Record(CASE, {"drifts": drifts, "order": order, "floor": floor},
               "1 / observed order of the energy drift in the step (order >= 1.8)",
               1.0 / order if order > 0 else math.inf, 1.0 / TOL_ORDER, 0.0)
    )  # fmt: skip
    return records


if __name__ == "__main__":
    import sys

    print(format_table(run(sys.argv[1] if len(sys.argv) > 1 else "full")))
