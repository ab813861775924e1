"""Case ``mandel``: a saturated sample squeezed between rigid frictionless plates.

Setup. A square lattice of ``NX`` columns by ``NY`` rows (radius 5 mm, thickness 10 mm,
unbreakable bonds ``Kn`` = 1e8 N/m, so ``c11 = Kn / t`` = 10 GPa and ``c12`` = 0), cut through
the centres of all four boundary lines (`verification._cut_lattice`: the solid and the fluid
then occupy the same rectangle, ``2 a`` wide between the side columns), saturated with water.
The plates are the top and bottom rows held in y (rigid: the row moves as one; frictionless:
free in x); the bottom plate is fixed, the top plate is driven by a servo so that the total
force it carries (the bonds and the fluid on its row) is ``2 F t`` with ``F / a`` = 1 MPa,
from t = 0. The sides are free and drained (pressure 0). Dynamic relaxation (local damping
0.3).

Reference (`verification._poroelastic`): Mandel's solution with the plane-strain constants of
the 2D medium, ``MandelConstants(lam = c12, G = (c11 - c12) / 2, K_f / phi, k / mu)`` (only
``c11`` and ``c12`` enter: the deformation has no shear). The centre pressure first rises
above its undrained value (the Mandel-Cryer effect), then decays. The permeability puts the
consolidation time ``t_c = a^2 / c`` at ``STEPS_PER_TC`` steps.

Measures: the pressure at the centre (the mean over the middle column of nodes, between the
plates) against the series at 12 times up to ``0.5 t_c`` (largest error relative to the
undrained pressure ``p0``), and the profile ``p(x)`` at ``t / t_c`` = 0.05, 0.15, 0.3 (largest
nodal error relative to ``p0``); tolerance 3 % at full size (5 % small); the Mandel-Cryer rise
of the model's centre pressure above ``p0`` (report, beside the series' rise).

Expected runtime: small about 1 min (17 x 7), full about 5 min (41 x 9).
"""

from __future__ import annotations

import time

import numpy as np

from particle_lattice import fluid, solid
from particle_lattice.coupling import PermeabilityLaw, PoreFluid, Simulation

from . import _poroelastic as pe
from ._cut_lattice import cut_square_lattice
from ._harness import Record, format_table

CASE = "mandel"
RADIUS, THICKNESS = 0.005, 0.01
KN = 1e8  # normal bond stiffness [N/m]
DENSITY = 2700.0  # [kg/m^3]
WATER = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
STRESS = 1e6  # F / a [Pa]
DAMPING = 0.3
SERVO_STEPS = 20.0  # the servo corrects a force error over about this many steps
HISTORY = np.linspace(0.025, 0.5, 12)  # t / t_c of the centre-pressure checks
PROFILES = (0.05, 0.15, 0.3)
# columns, rows, steps per t_c, tolerance
SIZES = {"small": (17, 7, 6000, 0.05), "full": (41, 9, 15000, 0.03)}


def simulate(nx: int, ny: int, steps_per_tc: int) -> dict:
    """Run the squeezed sample to ``t_c / 2``; centre pressure history and profiles."""
    bond = solid.BondClass(KN, 0.3 * KN, 0.3 * KN)
    model, mesh, x0, lines = cut_square_lattice(
        nx, ny, RADIUS, THICKNESS, DENSITY, bond, local_damping=DAMPING, viscosity=False
    )
    top = np.flatnonzero(lines["top"])
    bottom = np.flatnonzero(lines["bottom"])
    sides = np.flatnonzero(lines["left"] | lines["right"])
    model.hold(top, "y")
    model.hold(bottom, "y")
    xc = 0.5 * (x0[:, 0].min() + x0[:, 0].max())
    half_width = 0.5 * np.ptp(x0[:, 0])
    load = 2.0 * STRESS * half_width * THICKNESS  # total force on a plate [N]
    c11, c12 = KN / THICKNESS, 0.0
    probe = Simulation(model, PoreFluid(WATER, PermeabilityLaw(0.0), mesh=mesh))
    dt = model.time_step
    phi = float(np.median(probe.link.porosity()))
    shear = 0.5 * (c11 - c12)
    c0 = pe.MandelConstants(c12, shear, WATER.bulk_modulus / phi, 1.0)
    t_c = steps_per_tc * dt
    mobility = half_width**2 / t_c / c0.consolidation  # c is linear in the mobility
    consts = pe.MandelConstants(c12, shear, WATER.bulk_modulus / phi, mobility)
    spec = PoreFluid(
        WATER,
        PermeabilityLaw(mobility * WATER.viscosity),
        pressure_bcs=(fluid.PressureBC(sides, 0.0),),
        mesh=mesh,
    )
    sim = Simulation(model, spec)
    # servo: the undrained sample stiffness sets the gain (the stiffest response it meets)
    lam_u = c12 + consts.biot_modulus
    e_u = 4 * shear * (lam_u + shear) / (lam_u + 2 * shear)
    stiffness = e_u * 2 * half_width * THICKNESS / np.ptp(x0[:, 1])  # [N/m]
    gain = 1.0 / (SERVO_STEPS * dt * stiffness)  # [m/s per N]
    b = model.bonds
    top_as_i, top_as_j = np.isin(b.i, top), np.isin(b.j, top)
    p0 = consts.skempton * (1 + consts.undrained_poisson) * STRESS / 3.0
    plates = lines["top"] | lines["bottom"]
    centre = (np.abs(x0[:, 0] - xc) < 0.1 * RADIUS) & ~plates
    history, profiles, loads = [], {}, []
    t_wall = time.perf_counter()
    checks = {int(round(q * steps_per_tc)): q for q in (*HISTORY, *PROFILES)}
    for step in range(1, int(0.5 * steps_per_tc) + 1):
        sim.run(steps=1)
        # the sample pushes the top row up with its bonds (force of j on i: +F on i, -F on
        # j) and the fluid; the plate must carry that push [N]
        f = b.force[:, 1]
        carried = f[top_as_i].sum() - f[top_as_j].sum() + sim.link.force[top, 1].sum()
        model.particles.velocity[top, 1] = -gain * (load - carried)
        model.invalidate()
        if step in checks:
            p = sim.link.flow.pressure
            tt = step / steps_per_tc
            history.append((tt, float(np.mean(p[centre]))))
            loads.append(carried / load)
            if checks[step] in PROFILES:
                profiles[checks[step]] = (tt, p.copy())
    return {
        "particles": int(model.particles.n),
        "dt_s": dt,
        "t_c_s": t_c,
        "phi": phi,
        "consts": consts,
        "half_width": half_width,
        "p0": p0,
        "history": history,
        "profiles": profiles,
        "x": x0[:, 0] - xc,
        "interior": ~plates,
        "load_error": float(np.max(np.abs(np.array(loads) - 1.0))),
        "wall_s": time.perf_counter() - t_wall,
    }


def run(size: str = "full") -> list[Record]:
    """Run the case and return its records."""
    nx, ny, steps_per_tc, tol = SIZES[size]
    res = simulate(nx, ny, steps_per_tc)
    c, a, p0, tc = res["consts"], res["half_width"], res["p0"], res["t_c_s"]
    errs, peak_model, peak_series = [], 0.0, 0.0
    for tt, pc in res["history"]:
        ref = float(pe.mandel_pressure(np.array([0.0]), tt * tc, STRESS * a, a, c)[0])
        errs.append(abs(pc - ref) / p0)
        peak_model, peak_series = max(peak_model, pc), max(peak_series, ref)
    params = {"particles": res["particles"], "dt_s": res["dt_s"], "t_c_s": tc,
              "phi": res["phi"], "p0_Pa": p0, "nu": c.poisson, "nu_u": c.undrained_poisson,
              "plate_load_error": res["load_error"]}  # fmt: skip
    records = [
        Record(CASE, params, "centre pressure vs Mandel, max |p - p_series| / p0",
               max(errs), tol, res["wall_s"])
    ]  # fmt: skip
    x, inner = res["x"], res["interior"]
    for q, (tt, p) in sorted(res["profiles"].items()):
        ref = pe.mandel_pressure(x[inner], tt * tc, STRESS * a, a, c)
        records.append(
            Record(CASE, {**params, "t_over_tc": q}, f"profile at t/t_c = {q:g}: max err / p0",
                   float(np.max(np.abs(p[inner] - ref)) / p0), tol, 0.0)
        )  # fmt: skip
    records.append(
        Record(CASE, {**params, "series_rise": peak_series / p0 - 1.0},
               "Mandel-Cryer rise of the model's centre pressure, max p / p0 - 1",
               peak_model / p0 - 1.0, None, 0.0)
    )  # fmt: skip
    return records


if __name__ == "__main__":
    import sys

    print(format_table(run(sys.argv[1] if len(sys.argv) > 1 else "full")))
