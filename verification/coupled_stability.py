"""Case ``coupled_stability``: the pore fluid stiffens the skeleton, and the step must know it.

Setup. A soft rock lattice (triangular, 16 x 16 disks, radius 5 mm, thickness 10 mm, E = 1 GPa,
nu = 0.2, no damping, no viscosity) with small random velocities, dry or saturated with water
(``K_f`` = 2.2 GPa: ``K_f / phi`` is about 25 times the skeleton's modulus; permeability
1e-15 m^2, undrained boundaries).

Measures (kinetic-energy growth over ``STEPS`` steps, the largest kinetic energy over the
first one's):

- dry at 0.95 of the dry stable limit: bounded (growth below 10);
- saturated at 0.9 of the coupled limit (`coupling.Simulation`'s default): bounded;
- saturated at the dry run's step: `coupling.Simulation` refuses it with
  `solid.UnstableTimeStep` (checked), and forced through (`set_time_step(...,
  allow_unstable=True)`) the run grows without bound (growth above 1e6, or the model stops it
  with `solid.SimulationDiverged`).

The ratio of the coupled to the dry limit is reported.

Expected runtime: small about 15 s, full the same.
"""

from __future__ import annotations

import time

import numpy as np

from particle_lattice import fluid, geometry, solid
from particle_lattice.coupling import PermeabilityLaw, PoreFluid, Simulation

from ._harness import Record, format_table

CASE = "coupled_stability"
RADIUS, THICKNESS = 0.005, 0.01
WATER = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
STEPS = 3000
BOUNDED, GROWN = 10.0, 1e6


def _model():
    micro = solid.triangular_micro_parameters(
        1e9, 0.2, 2700.0, 1e12, 1e12, 30.0, radius=RADIUS, thickness=THICKNESS
    )
    pk = geometry.triangular_lattice(16, 16, RADIUS)
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(micro.kn, micro.ks, micro.kr), micro.particle_density, THICKNESS,
        viscosity=False,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    model.particles.velocity[:] = rng.normal(scale=1e-3, size=model.particles.velocity.shape)
    model.invalidate()
    return model


def _spec():
    return PoreFluid(WATER, PermeabilityLaw(1e-15))


def _kinetic(model) -> float:
    p = model.particles
    return 0.5 * float(np.sum(p.mass * np.sum(p.velocity**2, axis=1)))


def _growth(run_one) -> float:
    first, worst = None, 0.0
    try:
        for _ in range(STEPS // 50):
            k = run_one()
            first = k if first is None else first
            worst = max(worst, k)
    except solid.SimulationDiverged:
        return np.inf
    return worst / first


def run(size: str = "full") -> list[Record]:
    """Run the three cases and return the records."""
    t0 = time.perf_counter()
    dry = _model()
    dry_limit = dry.stable_time_step()
    dry.set_time_step(0.95 * dry_limit)

    def dry_step():
        dry.step(50)
        return _kinetic(dry)

    g_dry = _growth(dry_step)
    wet = _model()
    sim = Simulation(wet, _spec())
    coupled_limit = wet.stable_time_step()

    def wet_step(s=sim, m=wet):
        s.run(steps=50)
        return _kinetic(m)

    g_wet = _growth(wet_step)
    refused = False
    try:
        Simulation(_model(), _spec(), time_step=0.95 * dry_limit)
    except solid.UnstableTimeStep:
        refused = True
    forced_model = _model()
    forced = Simulation(forced_model, _spec())
    forced_model.set_time_step(0.95 * dry_limit, allow_unstable=True)
    g_forced = _growth(lambda: (forced.run(steps=50), _kinetic(forced_model))[1])
    wall = time.perf_counter() - t0
    params = {"dry_limit_s": dry_limit, "coupled_limit_s": coupled_limit,
              "ratio": coupled_limit / dry_limit, "steps": STEPS}  # fmt: skip
    return [
        Record(CASE, params, "dry at 0.95 dry limit: kinetic-energy growth", g_dry, BOUNDED, wall),
        Record(CASE, params, "saturated at 0.9 coupled limit: growth", g_wet, BOUNDED, 0.0),
        Record(CASE, params, "saturated at the dry step: refused (0 = yes)",
               0.0 if refused else 1.0, 0.0, 0.0),
        Record(CASE, params, "forced through at the dry step: 1e6 / growth",
               GROWN / g_forced if g_forced > 0 else np.inf, 1.0, 0.0),
    ]  # fmt: skip


if __name__ == "__main__":
    import sys

    print(format_table(run(sys.argv[1] if len(sys.argv) > 1 else "full")))
