"""Coupled step: solid and pore fluid together, against each alone; the exchange and remeshing.

What is measured
----------------
A saturated bonded triangular lattice (rock-like bonds, unbreakable, rotation and viscosity on,
small random velocities; water, permeability 1e-15 m^2, drained left edge at 0 Pa), at 10^4
and 10^5 particles (``quick``: 10^4), on 1 and 2 numba threads, with the explicit (sub-cycled)
and the implicit (backward Euler, factorisation reused) fluid. Each configuration is warmed
up, then timed for at least 1 s (0.2 s in ``quick``), best of 3:

- ``coupled_step``: one `coupling.Simulation` step (solid step, exchange, fluid step), with
  the breakdown of the exchange from the simulation's timings: ``solid_to_fluid_s`` (mesh
  motion, pore volume, permeability, undrained update), ``fluid_s`` (the fluid's own step),
  ``fluid_to_solid_s`` (pressure forces);
  The random velocities move the particles about 1e-6 radii per step, so the conductances
  are kept (``RemeshPolicy.conductance_motion``, default 1e-4 radii; the record gives
  ``conductance_builds_per_step``);
- ``coupled_step_fresh_conductances`` (explicit fluid): the same with the conductances taken
  at every step (``conductance_motion=0``), against the same parts;
- ``solid_step``: `solid.LatticeModel.step` of the same model alone;
- ``fluid_step``: `fluid.DarcyFlow.advance` over the same step, mesh fixed;
- ``solid_via_simulation``: a dry `Simulation` (no fluid) against `LatticeModel.step`
  (``overhead``, the relative extra cost; the two timed alternately on the same step count);
- ``remesh``: one rebuild of the fluid mesh with the mass transfer and the coupled-limit
  update, by a new triangulation (what an inverted triangle costs; at 10^5: target < 0.5 s);
- ``remesh_flips``: the same after a shear band (strain ``REPAIR_SHEAR`` over the middle
  ``REPAIR_BAND`` of the height, rigid outside: about a tenth of the triangles change), by
  edge flips
  (`geometry.flipped_to_delaunay`, the default repair when no triangle inverted).

Record fields: ``kernel``, ``n_particles``, ``threads``, ``scheme``, ``steps``, ``wall_s``,
``step_s`` (per step) [s], ``exchange_share`` (exchange over the coupled step),
``ratio_to_parts`` (coupled step over solid step plus fluid step), ``load_1min``,
``other_cpu`` (cores used by other processes while timing).

Targets (printed as PASS/MISS, never asserted): coupled step at most 1.5 x (solid step + fluid
step); exchange at most 20 % of the coupled step; a remesh at 10^5 below 0.5 s; a dry
simulation within 2 % of `LatticeModel.step`. For scale: an established pore-flow coupling
(Yade's flow engine) takes 0.22 s per flow step at 10^4 spheres on this kind of machine (3D,
so not the same work).

Run with ``plm bench bench_coupled [--quick]``.
"""

from __future__ import annotations

import math
import sys
import time

import numba
import numpy as np

from particle_lattice import fluid, geometry, solid
from particle_lattice.coupling import PoreFluid, RemeshPolicy, Simulation
from particle_lattice.coupling.exchange import PermeabilityLaw

from .bench_solid import _busy_seconds, _load_1min

RADIUS, THICKNESS = 1e-3, 2e-3
YOUNG, POISSON, DENSITY = 20e9, 0.2, 2700.0
WATER = fluid.Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
PERMEABILITY = 1e-15
FULL_SIZES, QUICK_SIZES = (10_000, 100_000), (10_000,)
SCHEMES = {"explicit": fluid.Explicit(), "implicit": fluid.BACKWARD_EULER}
TARGET_RATIO, TARGET_EXCHANGE, TARGET_REMESH_S, TARGET_OVERHEAD = 1.5, 0.2, 0.5, 0.02
REPAIR_SHEAR, REPAIR_BAND = 1.0, 0.1  # remesh_flips: shear strain in a band of this height


def build(n_particles: int, scheme: str, seed: int = 0, conductance_motion: float = 1e-4):
    """A saturated lattice model and its Simulation at the coupled default step."""
    side = int(round(math.sqrt(n_particles)))
    micro = solid.triangular_micro_parameters(
        YOUNG, POISSON, DENSITY, 1e12, 1e12, 30.0, radius=RADIUS, thickness=THICKNESS
    )
    bond = solid.BondClass.with_damping_ratio(
        micro.kn,
        micro.ks,
        micro.kr,
        0.05,
        reduced_mass=0.5 * DENSITY * np.pi * RADIUS**2 * THICKNESS,
    )
    pk = geometry.triangular_lattice(side, side, RADIUS)
    model = solid.LatticeModel.from_packing(pk, bond, micro.particle_density, THICKNESS)
    left = geometry.boundary_strip(model.particles.position, "left", 0.1 * RADIUS)
    spec = PoreFluid(
        WATER,
        PermeabilityLaw(PERMEABILITY),
        pressure=1e5,
        pressure_bcs=(fluid.PressureBC(left, 0.0),),
        scheme=SCHEMES[scheme],
        # timed without rebuilds; the conductances by the default policy, or every step (0)
        remesh=RemeshPolicy(
            min_angle=0.0, max_displacement=1e9, conductance_motion=conductance_motion
        ),  # fmt: skip
    )
    sim = Simulation(model, spec)
    dt = sim.auto_time_step()
    rng = np.random.default_rng(seed)
    v0 = 1e-6 * RADIUS / dt
    p = model.particles
    p.velocity[:] = rng.uniform(-v0, v0, size=p.velocity.shape)
    model.invalidate()
    return model, sim


def _timed(fn, min_wall: float) -> tuple[int, float, float]:
    """Grow the step count until one call lasts ``min_wall``; best of 3; (steps, wall, other)."""
    steps = 4
    fn(2)  # warm-up: compile, caches
    while True:
        t0 = time.perf_counter()
        fn(steps)
        if time.perf_counter() - t0 >= min_wall or steps > 1 << 20:
            break
        steps *= 2
    best = math.inf
    b0, m0 = _busy_seconds()
    w0 = time.perf_counter()
    for _ in range(3):
        t0 = time.perf_counter()
        fn(steps)
        best = min(best, time.perf_counter() - t0)
    b1, m1 = _busy_seconds()
    wall = time.perf_counter() - w0
    other = ((b1 - b0) - (m1 - m0)) / wall if wall > 0 else float("nan")
    return steps, best, other


def _paired(fn, ref, min_wall: float, repeats: int = 5) -> tuple[int, float, float, float]:
    """``fn`` against ``ref`` on the same step count, timed alternately; best of ``2 repeats``.

    Alternating the two (in ABBA order) cancels the drift of a shared machine that separate
    timings a few seconds apart pick up, and the penalty of going first in a pair (18 % at
    10^4 particles on 1 thread when ``fn`` always went first). Returns
    ``(steps, best fn wall, other_cpu, best ref wall)``.
    """
    steps, _, _ = _timed(ref, min_wall)
    fn(2)
    best, best_ref = math.inf, math.inf
    b0, m0 = _busy_seconds()
    w0 = time.perf_counter()
    for k in range(2 * repeats):  # ABBA order: neither pays for going first
        first, second = (fn, ref) if k % 2 == 0 else (ref, fn)
        t0 = time.perf_counter()
        first(steps)
        t1 = time.perf_counter()
        second(steps)
        t2 = time.perf_counter()
        a, b = (t1 - t0, t2 - t1) if k % 2 == 0 else (t2 - t1, t1 - t0)
        best, best_ref = min(best, a), min(best_ref, b)
    b1, m1 = _busy_seconds()
    wall = time.perf_counter() - w0
    other = ((b1 - b0) - (m1 - m0)) / wall if wall > 0 else float("nan")
    return steps, best, other, best_ref


def _shear_band(x: np.ndarray) -> None:
    """Simple shear ``REPAIR_SHEAR`` in the middle ``REPAIR_BAND`` of the height, in place."""
    y = x[:, 1] - x[:, 1].mean()
    half = 0.5 * REPAIR_BAND * np.ptp(x[:, 1])
    x[:, 0] += REPAIR_SHEAR * np.clip(y, -half, half)


def _warm_remesh() -> None:
    """Both remesh kinds once on a small model, untimed.

    Their kernels load from numba's cache on first use in a process (about 0.1 s), so the
    timed remeshes are the steady cost.
    """
    model, sim = build(2_500, "explicit")
    sim.link._remesh(model)
    _shear_band(model.particles.position)
    sim.link._remesh(model, flips=True)


def _coupled_record(sim, base: dict, kernel: str, min_wall: float) -> dict:
    """One timed `Simulation.run` record with its breakdown and conductance builds."""
    link = sim.link
    t0, s0 = dict(link.timings), sim.step
    builds0 = link.flow.state.versions["operator"]
    steps, wall, other = _timed(lambda k: sim.run(steps=k), min_wall)
    # the parts' mean per step over every call (the timings accumulate)
    all_steps = max(sim.step - s0, 1)
    parts = {k: (link.timings[k] - t0[k]) / all_steps
             for k in ("solid_to_fluid", "fluid", "fluid_to_solid")}  # fmt: skip
    coupled_s = wall / steps
    exchange = parts["solid_to_fluid"] + parts["fluid_to_solid"]
    builds = (link.flow.state.versions["operator"] - builds0) / all_steps
    return {**base, "kernel": kernel, "steps": steps, "wall_s": wall, "step_s": coupled_s,
            **{f"{k}_s": v for k, v in parts.items()}, "exchange_share": exchange / coupled_s,
            "conductance_builds_per_step": builds, "load_1min": _load_1min(),
            "other_cpu": other}  # fmt: skip


def measure(n: int, scheme: str, threads: int, min_wall: float) -> list[dict]:
    """Records of one size, scheme and thread count."""
    numba.set_num_threads(threads)
    model, sim = build(n, scheme)
    base = {"n_particles": model.particles.n, "threads": threads, "scheme": scheme}
    link = sim.link
    recs = [_coupled_record(sim, base, "coupled_step", min_wall)]
    coupled_s = recs[0]["step_s"]
    steps, wall, other = _timed(model.step, min_wall)
    solid_s = wall / steps
    recs.append({**base, "kernel": "solid_step", "steps": steps, "wall_s": wall,
                 "step_s": solid_s, "load_1min": _load_1min(), "other_cpu": other})  # fmt: skip
    flow, dt = link.flow, model.time_step

    def fluid_only(k):
        for _ in range(k):
            flow.advance(dt)

    steps, wall, other = _timed(fluid_only, min_wall)
    fluid_s = wall / steps
    recs.append({**base, "kernel": "fluid_step", "steps": steps, "wall_s": wall,
                 "step_s": fluid_s, "load_1min": _load_1min(), "other_cpu": other})  # fmt: skip
    recs[0]["ratio_to_parts"] = coupled_s / (solid_s + fluid_s)
    if scheme == "explicit":  # the conductances taken at every step, for comparison
        _, fresh = build(n, scheme, conductance_motion=0.0)
        rec = _coupled_record(fresh, base, "coupled_step_fresh_conductances", min_wall)
        rec["ratio_to_parts"] = rec["step_s"] / (solid_s + fluid_s)
        recs.append(rec)
    if scheme == "explicit":
        dry = Simulation(model)
        steps, wall, other, direct = _paired(lambda k: dry.run(steps=k), model.step, min_wall)
        recs.append({**base, "kernel": "solid_via_simulation", "steps": steps, "wall_s": wall,
                     "step_s": wall / steps, "overhead": wall / direct - 1.0,
                     "load_1min": _load_1min(), "other_cpu": other})  # fmt: skip
        _warm_remesh()
        t = time.perf_counter()
        link._remesh(model)
        t = time.perf_counter() - t
        recs.append({**base, "kernel": "remesh", "steps": 1, "wall_s": t, "step_s": t,
                     "load_1min": _load_1min(), "other_cpu": float("nan")})  # fmt: skip
        # the repair by flips after a motion (the last use of this model: it is moved by hand,
        # a shear band: simple shear in the middle REPAIR_BAND of the height, rigid motion
        # outside; the band's sides are no longer Delaunay, about a tenth of the triangles)
        _shear_band(model.particles.position)
        remeshes = link.remeshes
        t = time.perf_counter()
        link._remesh(model, flips=True)
        t = time.perf_counter() - t
        assert link.remeshes == remeshes + 1
        recs.append({**base, "kernel": "remesh_flips", "steps": 1, "wall_s": t, "step_s": t,
                     "load_1min": _load_1min(), "other_cpu": float("nan")})  # fmt: skip
    return recs


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records."""
    head = (f"{'kernel':<32} {'n':>7} {'thr':>3} {'scheme':<9} {'steps':>6} {'step_s':>10} "
            f"{'exch%':>6} {'ratio':>6} {'ovh%':>6} {'load':>5} {'other':>5}")  # fmt: skip
    lines = [head, "-" * len(head)]
    for r in records:
        ex = f"{100 * r['exchange_share']:.1f}" if "exchange_share" in r else ""
        ratio = f"{r['ratio_to_parts']:.2f}" if "ratio_to_parts" in r else ""
        ovh = f"{100 * r['overhead']:.1f}" if "overhead" in r else ""
        lines.append(
            f"{r['kernel']:<32} {r['n_particles']:>7d} {r['threads']:>3d} {r['scheme']:<9} "
            f"{r['steps']:>6d} {r['step_s']:>10.3e} {ex:>6} {ratio:>6} {ovh:>6} "
            f"{r['load_1min']:>5.2f} {r['other_cpu']:>5.2f}"
        )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the coupled benchmark and print its table and targets."""
    sizes = QUICK_SIZES if quick else FULL_SIZES
    min_wall = 0.2 if quick else 1.0
    counts = sorted({t for t in (threads or [1, numba.config.NUMBA_NUM_THREADS])
                     if t <= numba.config.NUMBA_NUM_THREADS})  # fmt: skip
    initial = numba.get_num_threads()
    records: list[dict] = []
    try:
        for n in sizes:
            for scheme in SCHEMES:
                for thr in counts:
                    recs = measure(n, scheme, thr, min_wall)
                    records.extend(recs)
                    c = recs[0]
                    print(
                        f"bench_coupled: n={c['n_particles']} {scheme} threads={thr}: coupled "
                        f"{c['step_s']:.3e} s/step, {c['ratio_to_parts']:.2f} x parts, exchange "
                        f"{100 * c['exchange_share']:.1f} % (load {c['load_1min']:.2f})",
                        file=sys.stderr,
                        flush=True,
                    )
    finally:
        numba.set_num_threads(initial)
    print(format_table(records))
    for r in records:
        if r["kernel"] in ("coupled_step", "coupled_step_fresh_conductances"):
            ok = r["ratio_to_parts"] <= TARGET_RATIO and r["exchange_share"] <= TARGET_EXCHANGE
            print(f"target coupled <= {TARGET_RATIO} x parts and exchange <= 20 % "
                  f"(n={r['n_particles']} {r['scheme']} thr={r['threads']}): "
                  f"{r['ratio_to_parts']:.2f}, {100 * r['exchange_share']:.1f} % "
                  f"{'PASS' if ok else 'MISS'}")  # fmt: skip
        if r["kernel"] in ("remesh", "remesh_flips") and r["n_particles"] >= 99_000:
            ok = r["wall_s"] < TARGET_REMESH_S
            print(f"target {r['kernel']} at 1e5 (thr={r['threads']}) < {TARGET_REMESH_S} s: "
                  f"{r['wall_s']:.3f} s {'PASS' if ok else 'MISS'}")  # fmt: skip
        if r["kernel"] == "solid_via_simulation":
            ok = r["overhead"] <= TARGET_OVERHEAD
            print(f"target dry Simulation within 2 % of LatticeModel.step "
                  f"(n={r['n_particles']} thr={r['threads']}): {100 * r['overhead']:.1f} % "
                  f"{'PASS' if ok else 'MISS'}")  # fmt: skip
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv)
