"""Case ``energy_conservation``: undamped elastic vibration of a random packing.

Setup. A dense random packing (`geometry.random_packing`, radius ratio 1:1.5, radii 4-6 mm,
bonds within its recommended gap), unbreakable bonds with the granite-like micro parameters
of `verification._dynamics.rock` (``Kr = Ks``), rotation on, viscosity off, free boundaries,
no damping. It vibrates from a smooth initial velocity field (a few low modes, peak particle
speed ``a c_p`` with strain amplitude ``a``; spins equal to the local rotation rate); the
energy report of the model (``track_energy=True``) gives ``|balance_error| / initial``, whose
largest value over the run is the error. Tolerance 1e-4 over 10^4 steps at the default step
(0.9 of the predicted stable step) for ``a = 1e-5``.

The leapfrog energy ``1/2 m v(t-dt/2).v(t+dt/2) + stored`` is exactly conserved by the scheme
for a linear system, so what remains is the geometric non-linearity of the co-rotational
rate-form bond law (it has no exact potential; the stored energy is evaluated with the current
bond directions). That error is first order in the strain amplitude and does not decrease
with the step: the full size shows both with an amplitude sweep (``a = 1e-6, 1e-5, 1e-4``),
a step-size sweep (0.9, 0.45, 0.225 of the predicted limit over the same simulated time, the
speed-against-error table and plot) and white-noise velocities (every mode excited, report
only).

Expected runtime: small about 3 s (94 particles, 2000 steps), full about 30 s (about 930
particles, 10^4 steps per run) on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np

from particle_lattice.solid import continuum

from . import _dynamics as dyn
from ._harness import Record, format_table, timed

CASE = "energy_conservation"
TOLERANCE = 1e-4
AMPLITUDE = 1e-5  # strain amplitude of the main run [-]


def _run_one(pk, pairs, mp, c_p, amplitude, step_fraction, n_default_steps, field="smooth"):
    """One run; returns (max relative energy error, wall time of stepping [s], info dict)."""
    if field == "smooth":
        v, w = dyn.smooth_velocity(pk.position, amplitude * c_p)
    else:
        mass = mp.particle_density * np.pi * pk.radius**2 * mp.thickness
        v, w = dyn.random_velocity(mass, pk.radius, amplitude * c_p, seed=7)
    model = dyn.build_model(
        pk, [dyn.elastic_class(mp)], 0, pairs, mp.particle_density, velocity=v, spin=w,
        rotation=True, viscosity=False, track_energy=True,
    )  # fmt: skip
    default_dt = model.time_step
    if step_fraction is not None:
        model.set_time_step(step_fraction * model.stable_time_step())
    n_steps = int(round(n_default_steps * default_dt / model.time_step))
    err, wall = dyn.run_energy(model, n_steps, 50)
    info = {
        "particles": int(pk.n), "bonds": int(pairs.shape[0]), "steps": n_steps,
        "dt_s": model.time_step, "dt_over_predicted": model.time_step / model.stable_time_step(),
        "simulated_s": model.time, "strain_amplitude": amplitude, "field": field,
        "initial_energy_J": model.energy().initial, "wall_s": wall,
    }  # fmt: skip
    return err, wall, info


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    dyn.warm_up()
    mp = dyn.rock()
    c_p = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, mp.radius, mp.thickness, mp.particle_density
    ).p_wave_speed
    box = 0.1 if size == "small" else 0.3
    n_steps = 2000 if size == "small" else 10_000
    with timed() as tm:
        pk, pairs = dyn.random_packing_bonds(box, box, 4e-3, 6e-3, seed=1)
    records: list[Record] = []
    base = {"packing": "random_packing 1:1.5, seed 1", "box_m": box, "packing_wall_s": tm["wall_s"]}

    def rec(metric, err, wall, info, tol=TOLERANCE):
        records.append(Record(CASE, {**base, **info}, metric, err, tol, wall))

    err, wall, info = _run_one(pk, pairs, mp, c_p, AMPLITUDE, None, n_steps)
    rec(f"max |energy balance| / E0, {n_steps} steps, default dt", err, wall, info)
    if size == "full":
        for amp in (1e-6, 1e-4):
            err, wall, info = _run_one(pk, pairs, mp, c_p, amp, None, n_steps)
            rec(f"same, strain amplitude {amp:g}", err, wall, info, tol=None)
        err, wall, info = _run_one(pk, pairs, mp, c_p, AMPLITUDE, None, n_steps, field="random")
        rec("same, white-noise velocities and spins", err, wall, info, tol=None)
        sweep = []
        for frac in (0.9, 0.45, 0.225):
            err, wall, info = _run_one(pk, pairs, mp, c_p, AMPLITUDE, frac, n_steps)
            rec(f"same simulated time, dt = {frac:g} x predicted", err, wall, info)
            sweep.append((frac, info["steps"], err, wall))
        _report_sweep(sweep)
    return records


def _report_sweep(sweep) -> None:
    print("energy error against wall time (same simulated time, strain amplitude 1e-5)")
    print(f"{'dt/pred':>8} {'steps':>7} {'error':>11} {'wall_s':>8}")
    for frac, steps, err, wall in sweep:
        print(f"{frac:>8.3f} {steps:>7d} {err:>11.3e} {wall:>8.2f}")
    fig, ax = dyn.figure()
    ax.loglog([s[3] for s in sweep], [s[2] for s in sweep], marker="o")
    for frac, _, err, wall in sweep:
        ax.annotate(f"dt={frac:g} pred", (wall, err), textcoords="offset points",
                    xytext=(4, 4), fontsize=8)  # fmt: skip
    ax.axhline(TOLERANCE, color="grey", ls="--", lw=0.8, label="tolerance 1e-4")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("max |energy balance error| / initial energy")
    ax.set_title("Random packing, undamped vibration: energy error vs cost")
    ax.legend()
    print("plot:", dyn.save_plot(fig, "energy_conservation_error_vs_time.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
