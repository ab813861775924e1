"""Case ``hard_cases_solid``: awkward lattices stepped at the automatic (default) step.

Each sub-case is built with ``time_step=None`` (0.9 of the predicted stable step), rotation on,
viscosity off, ``track_energy=True``, and must either run stably with a bounded relative energy
balance error ``max |balance_error| / (initial + external work)`` or be refused with a clear
message (none is refused here). Granite-like micro parameters of
`verification._dynamics.rock` (E = 60 GPa, nu = 0.25 plane stress, r = 5 mm, t = 1 m).

1. ``contrast``: triangular lattice with a soft horizontal layer (middle third): bonds with
   both ends in the layer have 1e-4 of the stiffness of the others. Smooth vibration of strain
   amplitude 1e-5. Tolerance 1e-4.
2. ``polydisperse``: `geometry.random_packing` with radius ratio 1:3 (2-6 mm), same vibration.
   Tolerance 1e-4.
3. ``hole``: a hole of radius 5.5 r centred on a lattice site in the middle of a triangular
   lattice, a sudden pressure of 1 GPa on its wall applied as external force
   (`LatticeModel.set_external_force`) on the particles within 1.5 r of the wall:
   ``p * (2 pi R / n_wall) * t``, radially outward,
   constant from t = 0. Bonds unbreakable (the case checks stability and the energy balance
   with external work, not fracture). The wall strain is about p / (2 mu) = 2 %: the measured
   balance error (2.0e-2 at 1 GPa, 1.9e-3 at 100 MPa, 1.9e-4 at 10 MPa) is proportional to the
   load, i.e. the geometric non-linearity of the co-rotational rate form at that strain (the
   bookkeeping itself is exact for linear systems); tolerance 5e-2. Reported: max
   displacement, and its ratio to the static Lame value ``p R / (2 mu)`` (a sudden load
   overshoots up to twice it).
   The same with the real strengths of `rock` (10 MPa tension, 20 MPa cohesion, 30 deg) is
   reported too: the wall fractures, loose wall particles keep their constant applied force
   and run away, and the divergence check stops the run with a message naming step, particle
   and speed (reported: that message, the intact fraction, the balance error until then).
4. ``kr_zero``: triangular lattice with ``Kr = 0`` (rotations still on), white-noise
   velocities and spins of strain amplitude 1e-5. Tolerance 1e-4.

Expected runtime: small about 4 s, full about 25 s on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid
from particle_lattice.solid import continuum

from . import _dynamics as dyn
from ._harness import Record, format_table, timed

CASE = "hard_cases_solid"
AMPLITUDE = 1e-5
PRESSURE = 1e9  # [Pa]
# Sudden load: the balance error is proportional to the load (2.0e-2 / 1.9e-3 / 1.9e-4 at
# 1 GPa / 100 MPa / 10 MPa): geometric non-linearity at 2 % wall strain; tolerance 5e-2.
HOLE_TOLERANCE = 5e-2


def _balance(model) -> float:
    rep = model.energy()
    return abs(rep.balance_error) / (rep.initial + abs(rep.external_work))


def _run(model, n_steps, n_samples=40):
    """Step and track the worst balance error; returns (error, wall_s, diverged message)."""
    chunk = max(1, n_steps // n_samples)
    worst = 0.0
    with timed() as tm:
        try:
            for _ in range(0, n_steps, chunk):
                model.step(chunk)
                worst = max(worst, _balance(model))
        except solid.SimulationDiverged as exc:
            return worst, tm, str(exc)
    return worst, tm, None


def _params(model, extra):
    return {"particles": int(model.particles.n), "bonds": int(model.bonds.n),
            "dt_s": float(model.time_step), "predicted_s": float(model.stable_time_step()),
            "steps": int(model.step_count), **extra}  # fmt: skip


def contrast(mp, c_p, n, n_steps):
    """Soft layer with a 1e4 stiffness contrast."""
    pk = geometry.triangular_lattice(n, n, mp.radius)
    pairs = geometry.find_bonds(pk, 1e-6)
    y = pk.position[:, 1]
    lo, hi = y.min() + (y.max() - y.min()) / 3.0, y.min() + 2.0 * (y.max() - y.min()) / 3.0
    inside = (y >= lo) & (y <= hi)
    soft = inside[pairs[:, 0]] & inside[pairs[:, 1]]
    v, w = dyn.smooth_velocity(pk.position, AMPLITUDE * c_p)
    model = dyn.build_model(
        pk, [dyn.elastic_class(mp), dyn.elastic_class(mp, 1e-4)], soft.astype(np.int64), pairs,
        mp.particle_density, velocity=v, spin=w, rotation=True, viscosity=False,
        track_energy=True,
    )  # fmt: skip
    err, tm, msg = _run(model, n_steps)
    return err, tm["wall_s"], _params(model, {"soft_bonds": int(soft.sum()), "contrast": 1e4,
                                              "diverged": msg})  # fmt: skip


def polydisperse(mp, c_p, box, n_steps):
    """Random packing with radius ratio 1:3."""
    pk, pairs = dyn.random_packing_bonds(box, box, 2e-3, 6e-3, seed=4)
    v, w = dyn.smooth_velocity(pk.position, AMPLITUDE * c_p)
    model = dyn.build_model(pk, [dyn.elastic_class(mp)], 0, pairs, mp.particle_density,
                            velocity=v, spin=w, rotation=True, viscosity=False,
                            track_energy=True)  # fmt: skip
    err, tm, msg = _run(model, n_steps)
    return err, tm["wall_s"], _params(model, {"radius_ratio": 3.0, "diverged": msg})


def hole(mp, moduli, n, n_steps, strong: bool):
    """Sudden 1 GPa pressure on the wall of a hole of radius 5 r."""
    r = mp.radius
    pk0 = geometry.triangular_lattice(n, int(round(n * 2 / np.sqrt(3))), r)
    xmin, xmax, ymin, ymax = pk0.bounds()
    middle = np.array([0.5 * (xmin + xmax), 0.5 * (ymin + ymax)])
    # centre on a lattice site: the hole and its wall are then six-fold symmetric and the
    # pressure forces sum to zero (no rigid-body acceleration)
    centre = pk0.position[np.argmin(np.linalg.norm(pk0.position - middle, axis=1))]
    hole_radius = 5.5 * r
    pk, _ = geometry.remove_in_circles(pk0, [centre], [hole_radius])
    bc = (solid.BondClass(mp.kn, mp.ks, mp.kr, tensile_force=mp.tensile_force,
                          cohesion_force=mp.cohesion_force, friction_angle=30.0)
          if strong else dyn.elastic_class(mp))  # fmt: skip
    model = dyn.build_model(pk, [bc], 0, geometry.find_bonds(pk, 1e-6), mp.particle_density,
                            rotation=True, viscosity=False, track_energy=True)  # fmt: skip
    p = model.particles
    rel = p.position - centre
    dist = np.linalg.norm(rel, axis=1)
    wall = dist < hole_radius + 1.5 * r
    n_wall = int(wall.sum())
    arc = 2.0 * np.pi * hole_radius / n_wall
    load = np.zeros((p.n, 2))
    load[wall] = (PRESSURE * arc * mp.thickness) * rel[wall] / dist[wall, None]
    model.set_external_force(load)
    x0 = p.position.copy()
    if strong:
        # a wall particle that breaks loose keeps its constant applied force and runs away:
        # the divergence check must then stop the run with a clear message
        model.check_interval = 20
    err, tm, msg = _run(model, n_steps)
    disp = float(np.max(np.linalg.norm(p.position - x0, axis=1)))
    static = PRESSURE * hole_radius / (2.0 * moduli.mu * mp.thickness)
    extra = {"pressure_Pa": PRESSURE, "hole_radius_m": hole_radius, "wall_particles": n_wall,
             "max_displacement_m": disp, "static_wall_displacement_m": static,
             "max_over_static": disp / static, "strengths": "rock" if strong else "unbreakable",
             "intact_fraction": model.intact_fraction(), "diverged": msg,
             "external_work_J": model.energy().external_work,
             "net_applied_force_N": float(np.linalg.norm(load.sum(axis=0)))}  # fmt: skip
    return err, tm["wall_s"], _params(model, extra)


def kr_zero(c_p, n, n_steps):
    """Triangular lattice with Kr = 0, every mode excited."""
    mp = dyn.rock(kr_ratio=0.0)
    pk = geometry.triangular_lattice(n, n, mp.radius)
    mass = np.full(pk.n, mp.mass)
    v, w = dyn.random_velocity(mass, pk.radius, AMPLITUDE * c_p, seed=5)
    model = dyn.build_model(pk, [dyn.elastic_class(mp)], 0, geometry.find_bonds(pk, 1e-6),
                            mp.particle_density, velocity=v, spin=w, rotation=True,
                            viscosity=False, track_energy=True)  # fmt: skip
    err, tm, msg = _run(model, n_steps)
    return err, tm["wall_s"], _params(model, {"kr": 0.0, "diverged": msg})


def run(size: str = "full") -> list[Record]:
    """Run the sub-cases at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    dyn.warm_up()
    mp = dyn.rock()
    moduli = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, mp.radius, mp.thickness, mp.particle_density
    )
    c_p = moduli.p_wave_speed
    small = size == "small"
    n = 12 if small else 30
    n_steps = 2000 if small else 10_000
    records: list[Record] = []

    def rec(name, tol, result):
        err, wall, params = result
        params["wall_s"] = wall
        records.append(Record(CASE, params, f"{name}: max |energy balance| / E", err, tol, wall))

    rec("1e4 stiffness contrast", 1e-4, contrast(mp, c_p, n, n_steps))
    rec("polydisperse 1:3", 1e-4, polydisperse(mp, c_p, 0.06 if small else 0.2, n_steps))
    hole_n = 24 if small else 50
    hole_steps = 1000 if small else 4000
    rec(
        "1 GPa hole, unbreakable",
        HOLE_TOLERANCE,
        hole(mp, moduli, hole_n, hole_steps, strong=False),
    )
    rec("1 GPa hole, rock strengths", None, hole(mp, moduli, hole_n, hole_steps, strong=True))
    rec("Kr = 0", 1e-4, kr_zero(c_p, n, n_steps))
    return records


if __name__ == "__main__":
    print(format_table(run("full")))
