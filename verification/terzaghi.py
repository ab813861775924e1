"""Case ``terzaghi``: one-dimensional consolidation of a saturated bonded lattice.

Setup. A square lattice column of ``NX = 6`` disks by ``N`` rows (radius 5 mm, sheet thickness
10 mm), unbreakable bonds (``Kn`` = 1e8 N/m: constrained modulus ``M = c11 = Kn / t`` = 10 GPa),
saturated with water (``K_f`` = 2.2 GPa, ``mu`` = 1e-3 Pa s), porosity the lattice's void
fraction ``1 - pi / 4`` (`coupling.exchange`). Oedometric: the side columns are held in x; they
lie on the symmetry planes of a wider column, so the lattice is cut through them
(`verification._cut_lattice`: half mass, half vertical bond stiffness, half load on their top
disks, like their half dual cells): the discrete column is then exactly one-dimensional, the
undrained state uniform to round-off. The base row is held in
y; the top row is drained (pressure 0) and carries a sudden load ``sigma`` = 1 MPa from t = 0
(``sigma 2 r t`` per top disk). Base and sides are undrained. The fluid mesh splits every
lattice square along the same diagonal (the Delaunay triangulation of a square lattice is
degenerate). Dynamic relaxation (local damping 0.3) keeps the skeleton quasi-static; the
permeability puts ``T_v = 1`` at ``STEPS_PER_ROW * N`` steps, so the wave transit across the
column is a small fraction of the consolidation time.

Reference (`verification._poroelastic`): the undrained pressure
``p0 = sigma / (1 + phi M / K_f)``, the series ``p(z, T_v)`` with ``T_v = c_v t / H^2``,
``c_v = (k / mu) / (1 / M + phi / K_f)``, ``H`` the height between the top and base rows, and the
degree of consolidation ``U = 1 - mean(p) / p0`` (mean over the column, area-weighted).

Measures. ``p0``: the same column sealed (``k = 0``) and relaxed under the load: its uniform
pressure against ``p0`` (tolerance 1 % at every resolution). Profiles: the
largest nodal ``|p - p_series| / p0`` at ``T_v`` = 0.05, 0.2, 0.5 and 1, and
``|U - U_series|`` (tolerance 1 % at the finest resolution). Convergence: the profile error at
``T_v = 0.2`` over the resolutions and its observed order (report). The seed's ``(1 - phi)``
traction on the sealed column: its pressure against Terzaghi's ``p0`` (report: it predicts
``sigma / (1 - phi + phi M / K_f)``, and the record gives its error against that too).

Dynamic relaxation uses local damping 0.3 (at 0.7 the column creeps to equilibrium over
several hundred steps, at 0.3 it settles in about 15 steps per row).

Small size: N = 5, 8 at 600 steps per row, profile tolerance 3 % (a regression check); full:
N = 10, 20, 40 at 1500 steps per row, tolerance 1 %.

Expected runtime: small about 40 s, full about 6 min.
"""

from __future__ import annotations

import math
import time

import numpy as np

from particle_lattice import fluid, solid
from particle_lattice.coupling import PoreFluid, Simulation
from particle_lattice.coupling import exchange as ex
from particle_lattice.coupling.exchange import PermeabilityLaw
from particle_lattice.coupling.triggers import AtTimes

from . import _poroelastic as pe
from ._cut_lattice import cut_square_lattice
from ._harness import Record, format_table

CASE = "terzaghi"
NX = 6
RADIUS = 0.005  # [m]
THICKNESS = 0.01  # [m]
KN = 1e8  # normal bond stiffness [N/m]: M = Kn / t = 10 GPa
DENSITY = 2700.0  # [kg/m^3]
FLUID = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
LOAD = 1e6  # [Pa]
DAMPING = 0.3
STEPS_PER_ROW = 1500  # steps to T_v = 1 per row of the column
TIMES = (0.05, 0.2, 0.5, 1.0)  # T_v of the profile checks
UNDRAINED_STEPS_PER_ROW = 60  # dynamic relaxation of the sealed column
TOL_P0 = 0.01
TOL_PROFILE = 0.01
# rows, steps per row to T_v = 1, profile tolerance at the finest rows
SIZES = {"small": ((5, 8), 600, 0.03), "full": ((10, 20, 40), STEPS_PER_ROW, TOL_PROFILE)}


def _column(rows: int):
    """Model (square lattice cut through its side columns), mesh, load, top nodes, centres."""
    bond = solid.BondClass(KN, 0.3 * KN, 0.3 * KN)
    model, mesh, x, lines = cut_square_lattice(
        NX, rows, RADIUS, THICKNESS, DENSITY, bond, cuts=("left", "right"),
        local_damping=DAMPING, viscosity=False,
    )  # fmt: skip
    side = lines["left"] | lines["right"]
    model.hold(np.flatnonzero(side), "x")
    model.hold(np.flatnonzero(lines["bottom"]), "y")
    top = np.flatnonzero(lines["top"])
    load = np.zeros((model.particles.n, 2))
    load[top, 1] = -LOAD * 2.0 * RADIUS * THICKNESS
    load[top[side[top]], 1] *= 0.5  # the half columns of the cuts
    return model, mesh, load, top, x


def simulate(
    rows: int, traction: str = "full", until_tv: float = 1.0, steps_per_row: int = STEPS_PER_ROW
) -> dict:
    """One consolidation run of a column of ``rows`` rows; pressures at the check times."""
    model, mesh, load, top, x0 = _column(rows)
    base_y = float(x0[:, 1].min())
    height = float(x0[:, 1].max()) - base_y
    modulus = KN / THICKNESS  # c11 of the square lattice
    bc = (fluid.PressureBC(top, 0.0),)

    def make(mobility):
        spec = PoreFluid(
            FLUID,
            PermeabilityLaw(mobility * FLUID.viscosity),
            pressure=0.0,
            pressure_bcs=bc,
            traction=traction,
            mesh=mesh,
        )
        return Simulation(model, spec, external_force=load)

    # the coupled step does not depend on the permeability: take it first, then the
    # permeability that puts T_v = 1 at STEPS_PER_ROW * rows steps
    dt = make(0.0).model.time_step
    phi = float(
        np.median(
            ex.porosity(mesh, ex.solid_volume(mesh, model.particles.radius, THICKNESS), THICKNESS)
        )
    )
    t_c = steps_per_row * rows * dt  # time of T_v = 1 [s]
    cv = height**2 / t_c
    mobility = cv * (1.0 / modulus + phi / FLUID.bulk_modulus)
    sim = make(mobility)
    p0 = pe.terzaghi_initial_pressure(LOAD, modulus, phi, FLUID.bulk_modulus)
    check = tuple(t for t in TIMES if t <= until_tv)
    samples = {}

    def record(view):
        tv = view.time / t_c
        key = min(check, key=lambda c: abs(c - tv))
        samples[key] = (tv, view.pressure.copy())

    sim.add_action(AtTimes(tuple(c * t_c for c in check)), record)
    t0 = time.perf_counter()
    sim.run(until=max(check) * t_c)
    wall = time.perf_counter() - t0
    return {
        "rows": rows,
        "particles": int(model.particles.n),
        "dt_s": model.time_step,
        "steps": int(sim.step),
        "t_c_s": t_c,
        "phi": phi,
        "modulus_Pa": modulus,
        "p0": p0,
        "depth": (base_y + height) - x0[:, 1],
        "free": sim.link.flow.node_roles == 1,
        "areas": mesh.nodal_areas,
        "samples": samples,
        "height": height,
        "remeshes": sim.link.remeshes,
        "wall_s": wall,
    }


def undrained(rows: int, traction: str = "full") -> dict:
    """The sudden load on the sealed column (k = 0): the pressure it settles at [Pa].

    ``UNDRAINED_STEPS_PER_ROW * rows`` steps of dynamic relaxation, then the mean pressure over
    the column against ``p0`` (and, for the seed's traction, its own prediction).
    """
    model, mesh, load, top, x0 = _column(rows)
    spec = PoreFluid(FLUID, PermeabilityLaw(0.0), traction=traction, mesh=mesh)
    sim = Simulation(model, spec, external_force=load)
    t0 = time.perf_counter()
    sim.run(steps=UNDRAINED_STEPS_PER_ROW * rows)
    p = sim.link.flow.pressure
    phi = float(np.median(sim.link.porosity()))
    modulus = KN / THICKNESS
    return {
        "rows": rows,
        "steps": int(sim.step),
        "phi": phi,
        "pressure": float(np.mean(p)),
        "spread": float(np.ptp(p) / np.mean(p)),
        "p0": pe.terzaghi_initial_pressure(LOAD, modulus, phi, FLUID.bulk_modulus),
        "p0_seed": LOAD / (1.0 - phi + phi * modulus / FLUID.bulk_modulus),
        "wall_s": time.perf_counter() - t0,
    }


def profile_errors(run: dict) -> dict:
    """Profile and degree-of-consolidation errors at each check time."""
    p0, h, free = run["p0"], run["height"], run["free"]
    out = {}
    for tv_target, (tv, p) in sorted(run["samples"].items()):
        if tv_target not in TIMES:
            continue
        ref = pe.terzaghi_pressure(run["depth"], tv, p0, h)
        err = float(np.max(np.abs(p[free] - ref[free])) / p0)
        w = run["areas"]
        u = 1.0 - float(np.sum(w * p) / np.sum(w)) / p0
        u_ref = 1.0 - float(np.sum(w * ref) / np.sum(w)) / p0
        out[tv_target] = {"tv": tv, "profile": err, "degree": abs(u - u_ref), "U": u}
    return out


def run(size: str = "full") -> list[Record]:
    """Run the case at the sizes of ``size`` and return its records."""
    sizes, steps_per_row, tol_profile = SIZES[size]
    records: list[Record] = []
    profile_at = {}
    for rows in sizes:
        und = undrained(rows)
        records.append(
            Record(CASE, {k: und[k] for k in ("rows", "steps", "phi", "p0", "spread")},
                   "undrained p0: |mean p / p0 - 1| (sealed column)",
                   abs(und["pressure"] / und["p0"] - 1.0), TOL_P0, und["wall_s"])
        )  # fmt: skip
        res = simulate(rows, steps_per_row=steps_per_row)
        finest = rows == sizes[-1]
        params = {"rows": rows, "particles": res["particles"], "steps": res["steps"],
                  "dt_s": res["dt_s"], "phi": res["phi"], "M_Pa": res["modulus_Pa"],
                  "p0_Pa": res["p0"], "remeshes": res["remeshes"]}  # fmt: skip
        for tv, e in profile_errors(res).items():
            tol = tol_profile if finest else None
            wall = res["wall_s"] if tv == TIMES[0] else 0.0
            records.append(
                Record(CASE, {**params, "T_v": tv}, f"max |p - series| / p0 at T_v = {tv:g}",
                       e["profile"], tol, wall)
            )  # fmt: skip
            records.append(
                Record(CASE, {**params, "T_v": tv, "U": e["U"]},
                       f"|U - U_series| at T_v = {tv:g}", e["degree"], tol, 0.0)
            )  # fmt: skip
            if tv == 0.2:
                profile_at[rows] = e["profile"]
    if len(profile_at) >= 2:
        r = sorted(profile_at)
        order = math.log(profile_at[r[-2]] / profile_at[r[-1]]) / math.log(r[-1] / r[-2])
        records.append(
            Record(CASE, {"rows": r, "errors": [profile_at[k] for k in r]},
                   "observed order of the T_v = 0.2 profile error", order, None, 0.0)
        )  # fmt: skip
    mid = sizes[len(sizes) // 2]
    seed = undrained(mid, traction="seed")
    records.append(
        Record(CASE, {"rows": mid, "traction": "seed", "p0_Pa": seed["p0"],
                      "p0_seed_predicted_Pa": seed["p0_seed"],
                      "error_against_its_prediction": seed["pressure"] / seed["p0_seed"] - 1.0},
               "seed (1 - phi) traction: |p / p0 - 1| against Terzaghi's p0",
               abs(seed["pressure"] / seed["p0"] - 1.0), None, seed["wall_s"])
    )  # fmt: skip
    return records


if __name__ == "__main__":
    import sys

    print(format_table(run(sys.argv[1] if len(sys.argv) > 1 else "full")))
