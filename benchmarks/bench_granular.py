"""Throughput of the contact step: settled granular pile, trapdoor discharge, fracturing lattice.

What is measured
----------------
``granular_contacts``, two cases:

- ``settled_pile``: a dense random packing (``geometry.random_packing``, radii 5-7.5 mm) in a
  closed box of four walls, no bonds, gravity on, frictional contact law (the block-caving
  material: kn = 2e5 N/m, ks = kn/2, 30 degrees, restitution 0.3). The radii are inflated by
  0.3 % so that the near-contacts of the packing close, and the pile is relaxed with local
  damping for ``SETTLE_STEPS`` steps; the timed steps are undamped. About 4 touching contacts
  per particle (coordination, ``2 n_contacts / n``).
- ``settled_pile_full``: the same pile with the full contact law (rolling resistance on,
  ``ROLLING_STIFFNESS_FACTOR kn R*^2`` capped at ``ROLLING_FRICTION``) and the energy ledger
  kept; ``settled_pile`` is the like-for-like scene of the established code's reference run
  (Hooke contacts with tangential history and Coulomb friction: no rolling resistance, no
  energy books), this one what a user of the full law pays.
- ``trapdoor_flow``: the same pile with the middle third of the floor a trapdoor removed at
  the start; ``FLOW_STEPS`` steps of discharge run before the timing, so the Verlet list is
  rebuilt during the timed steps (neighbour search measured).

``fracture_bonds_contacts``: a bonded triangular lattice slab (same disks, bonds with the
contact stiffness and a tensile strength / cohesion of 2 N) lying on a floor wall and thrown
onto it at 3 m/s: the compressive wave and its reflection break bonds, separated pairs are
handed to the contact law. ``FRACTURE_STEPS`` steps run before the timing.

Sizes 10^4 and 10^5 particles (``quick``: 10^4), on 1 and 2 numba threads, ``parallel=True``
forced (`solid.LatticeModel` picks the serial passes for ``parallel=None`` when there are no
bonds). Each configuration is warmed up, then ``model.step(steps)`` is timed with enough steps
for at least 1 s per repeat (0.2 s in ``quick``), best of 3 repeats.

Record fields
-------------
The fields of `benchmarks.bench_solid` (kernel, n_particles, n_bonds, threads, rotation, steps,
wall_s, bond_updates_per_s, particle_steps_per_s, bytes_per_particle, load_1min, other_cpu),
plus:

case : str
    ``settled_pile``, ``trapdoor_flow`` or ``fracturing``.
contact_share : float
    Share of the timed wall time spent in contact detection: the Verlet-list rebuilds
    (``LatticeModel.counters.verlet_rebuild_seconds``), over all timed repeats.
n_contacts : int
    Touching non-bonded contacts at the end of the timing (``ContactState.touching``).
n_listed : int
    Pairs in the Verlet list (within the skin; includes intact bonded pairs).
rebuilds_per_1000_steps : float
    Verlet-list rebuilds per 1000 timed steps.
coordination : float
    ``2 n_contacts / n_particles``.
pass_particles, pass_bonds, pass_contacts, pass_walls, pass_rebuild : float
    Per-pass breakdown: the share of each pass (gather and integrate; bond law; contact law;
    wall pass; Verlet-list rebuilds) in `solid.LatticeModel.pass_seconds` over
    ``BREAKDOWN_STEPS`` steps after the timing, which runs the passes of the fused step one
    Python call each (NaN with the energy ledger, which only the fused step keeps).
pass_step_s : float
    That run's time per step [s] (the fused step's is ``wall_s / steps``; the difference is
    the call overhead of the pass-by-pass run).

Targets (informational: printed as PASS/MISS, never asserted)
---------------------------------------------------------------
- settled pile, 10^5 particles, 2 threads: at least 4e7 particle-steps/s.

For scale: the fastest established granular code measured on this 2-core machine reaches 1.8e7
particle-steps/s on the same settled 2D pile with two processes (9.3e6 on one).

Run with ``plm bench bench_granular [--quick]`` or ``python -m
particle_lattice.benchmarks.bench_granular [--quick]``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from particle_lattice import geometry, solid

from .bench_solid import _available_threads, _busy_seconds, _load_1min, model_nbytes

FULL_SIZES = (10_000, 100_000)
QUICK_SIZES = (10_000,)
FULL_MIN_WALL_S = 1.0
QUICK_MIN_WALL_S = 0.2
REPEATS = 3
SETTLE_STEPS = 400
FLOW_STEPS = 1500
FRACTURE_STEPS = 300

TARGET_PILE = 4e7  # settled pile, 10^5 particles, 2 threads [particle-steps/s]
TARGET_N = 100_000
TARGET_THREADS = 2
ESTABLISHED_2P = 1.8e7
ESTABLISHED_1P = 9.3e6

RADIUS_MIN = 5e-3  # [m]
RADIUS_MAX = 7.5e-3  # [m]
DENSITY = 2600.0  # [kg/m^3]
THICKNESS = 1e-2  # [m]
KN = 2e5  # [N/m]
KS = 0.5 * KN
FRICTION = 30.0  # [deg]
RESTITUTION = 0.3
BOND_STRENGTH = 2.0  # [N]
IMPACT_SPEED = 3.0  # [m/s]
SKIN = 0.5 * RADIUS_MIN  # [m]
ROLLING_STIFFNESS_FACTOR = 0.25  # full law: k_roll = factor * kn * R*^2 [N m/rad]
ROLLING_FRICTION = 0.05  # full law: rolling moment cap mu_r R* F_n
BREAKDOWN_STEPS = 200
PASSES = ("particles", "bonds", "contacts", "walls", "rebuild")

_PACKINGS: dict = {}


def _law(r_mean: float, rolling: bool = False) -> solid.ContactLaw:
    m_pair = 0.5 * DENSITY * math.pi * r_mean**2 * THICKNESS
    extra = {}
    if rolling:
        r_eff = 0.5 * r_mean
        extra = {
            "rolling_stiffness": ROLLING_STIFFNESS_FACTOR * KN * r_eff**2,
            "rolling_friction": ROLLING_FRICTION,
        }
    return solid.ContactLaw.with_restitution(KN, KS, FRICTION, RESTITUTION, m_pair, **extra)


def _packing(n_particles: int) -> geometry.Packing:
    """Random packing of about ``n_particles`` disks in a square box (cached per size)."""
    if n_particles not in _PACKINGS:
        mean_sq = (RADIUS_MIN**2 + RADIUS_MIN * RADIUS_MAX + RADIUS_MAX**2) / 3.0
        side = math.sqrt(n_particles * math.pi * mean_sq / 0.84)
        _PACKINGS[n_particles] = (
            geometry.random_packing(side, side, RADIUS_MIN, RADIUS_MAX, 0),
            side,
        )
    return _PACKINGS[n_particles]


def build_pile(
    n_particles: int, trapdoor: bool = False, full_law: bool = False
) -> solid.LatticeModel:
    """Settled granular pile (contacts only) in a closed box of four walls.

    With ``trapdoor`` the middle third of the floor opens at the end of the settling and
    ``FLOW_STEPS`` steps of discharge run before the model is returned; ``full_law`` adds
    rolling resistance and keeps the energy ledger.
    """
    pk, side = _packing(n_particles)
    pk = geometry.Packing(pk.position, pk.radius * 1.003)
    particles = solid.Particles.from_packing(pk, DENSITY, THICKNESS)
    bonds = solid.Bonds.from_pairs(np.zeros((0, 2), dtype=np.int64))
    classes = solid.BondClassTable.from_classes([solid.BondClass(KN, KS)])
    a, b = side / 3.0, 2.0 * side / 3.0
    walls = [
        solid.Wall((0.0, 0.0), (0.0, side)),
        solid.Wall((side, 0.0), (side, side)),
        solid.Wall((0.0, side), (side, side)),
        solid.Wall((0.0, 0.0), (a, 0.0)),
        solid.Wall((b, 0.0), (side, 0.0)),
        solid.Wall((a, 0.0), (b, 0.0)),
    ]
    model = solid.LatticeModel(
        particles,
        bonds,
        classes,
        gravity=(0.0, -9.81),
        local_damping=0.7,
        contact_law=_law(float(np.mean(pk.radius)), rolling=full_law),
        walls=walls,
        skin=SKIN,
        parallel=True,
        track_energy=full_law,
    )
    model.step(SETTLE_STEPS)
    model.local_damping = 0.0
    if trapdoor:
        model.walls[-1].remove_at = model.time  # opens now (the model drops it at the next step)
        model.step(FLOW_STEPS)
    return model


def build_fracture(n_particles: int) -> solid.LatticeModel:
    """Bonded triangular slab thrown onto a floor wall: fracturing, bonds + contacts."""
    nx = int(round(math.sqrt(n_particles * 2.0)))
    ny = max(2, n_particles // nx)
    r = 0.5 * (RADIUS_MIN + RADIUS_MAX)
    pk = geometry.triangular_lattice(nx, ny, r)
    pos = pk.position - pk.position.min(axis=0) + r
    pk = geometry.Packing(pos, pk.radius)
    m_pair = 0.5 * DENSITY * math.pi * r * r * THICKNESS
    bc = solid.BondClass.with_damping_ratio(
        KN,
        KS,
        0.0,
        0.05,
        m_pair,
        tensile_force=BOND_STRENGTH,
        cohesion_force=BOND_STRENGTH,
        friction_angle=FRICTION,
    )
    width = float(pos[:, 0].max() + r)
    walls = [solid.Wall((-width, 0.0), (2.0 * width, 0.0))]
    model = solid.LatticeModel.from_packing(
        pk,
        bc,
        DENSITY,
        THICKNESS,
        gravity=(0.0, -9.81),
        contact_law=_law(r),
        walls=walls,
        skin=SKIN,
        parallel=True,
    )
    model.particles.velocity[:, 1] = -IMPACT_SPEED
    model.invalidate()
    model.step(FRACTURE_STEPS)
    return model


def measure(
    model: solid.LatticeModel,
    kernel: str,
    case: str,
    threads: int,
    min_wall_s: float,
    repeats: int = REPEATS,
) -> dict:
    """Warm up, calibrate the step count, time ``model.step``; return one record."""
    import numba

    numba.set_num_threads(int(threads))
    model.step(3)
    steps = 4
    while True:
        t0 = time.perf_counter()
        model.step(steps)
        t = time.perf_counter() - t0
        if t >= min_wall_s or steps >= 1 << 22:
            break
        steps = max(steps + 1, math.ceil(steps * min(8.0, 1.2 * min_wall_s / t)))
    before = model.counters
    load = _load_1min()
    busy0, mine0 = _busy_seconds()
    t_start = time.perf_counter()
    best, total = math.inf, 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.step(steps)
        w = time.perf_counter() - t0
        best, total = min(best, w), total + w
    busy1, mine1 = _busy_seconds()
    other = ((busy1 - busy0) - (mine1 - mine0)) / (time.perf_counter() - t_start)
    other = max(0.0, other) if math.isfinite(other) else float("nan")
    after = model.counters
    rebuild_s = after.verlet_rebuild_seconds - before.verlet_rebuild_seconds
    rebuilds = after.verlet_rebuilds - before.verlet_rebuilds
    p = model.particles
    touching = _touching(model)
    n, nb = p.n, model.bonds.n
    breakdown = dict.fromkeys(PASSES, float("nan"))
    pass_step = float("nan")
    if not model.track_energy:
        seconds = model.pass_seconds(BREAKDOWN_STEPS)
        pass_step = sum(seconds.values())
        breakdown = {k: v / pass_step for k, v in seconds.items()}
    return {
        "kernel": kernel,
        "case": case,
        "n_particles": int(n),
        "n_bonds": int(nb),
        "threads": int(threads),
        "rotation": bool(model.rotation),
        "steps": int(steps),
        "wall_s": float(best),
        "bond_updates_per_s": nb * steps / best,
        "particle_steps_per_s": n * steps / best,
        "bytes_per_particle": model_nbytes(model) / n,
        "contact_share": rebuild_s / total,
        "n_contacts": touching,
        "n_listed": int(model.contacts.n),
        "rebuilds_per_1000_steps": 1000.0 * rebuilds / (repeats * steps),
        "coordination": 2.0 * touching / n,
        "broken_fraction": float(np.mean(model.bonds.state == solid.SEPARATED)) if nb else 0.0,
        **{f"pass_{k}": float(v) for k, v in breakdown.items()},
        "pass_step_s": pass_step,
        "load_1min": load,
        "other_cpu": other,
    }


def _touching(model: solid.LatticeModel) -> int:
    """Touching non-bonded contacts (overlapping listed pairs not held by an unbroken bond).

    Same rule as ``ContactState.touching``, which cannot be used on a model without bonds
    (it indexes the empty bond-state array).
    """
    c, p = model.contacts, model.particles
    if c.n == 0:
        return 0
    d = np.linalg.norm(p.position[c.j] - p.position[c.i], axis=1)
    free = c.bond < 0
    if model.bonds.n:
        free |= model.bonds.state[np.maximum(c.bond, 0)] == solid.SEPARATED
    return int(np.count_nonzero(free & (d < p.radius[c.i] + p.radius[c.j])))


def _note(rec: dict) -> str:
    if (
        rec["case"] == "settled_pile"
        and rec["n_particles"] >= 0.9 * TARGET_N
        and rec["threads"] == TARGET_THREADS
    ):
        ok = rec["particle_steps_per_s"] >= TARGET_PILE
        return f"{'PASS' if ok else 'MISS'} >={TARGET_PILE:.0e}/s"
    return ""


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records with the PASS/MISS note of the target."""
    head = (
        f"{'kernel':<24}{'case':<18}{'n':>8}{'bonds':>8}{'thr':>4}{'steps':>7}{'wall_s':>7}"
        f"{'part_stp/s':>11}{'ns/p-st':>8}{'contact%':>9}{'reb/1k':>7}{'n_cont':>8}"
        f"{'z':>5}{'B/part':>7}{'load':>6}{'other':>6}  target"
    )
    head_b = (
        f"{'per-pass share':<24}{'case':<18}{'n':>8}{'thr':>4}{'integr%':>8}{'bonds%':>7}"
        f"{'contact%':>9}{'walls%':>7}{'rebuild%':>9}{'ns/p-st':>8}{'fused':>7}"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        lines.append(
            f"{r['kernel']:<24}{r['case']:<18}{r['n_particles']:>8d}{r['n_bonds']:>8d}"
            f"{r['threads']:>4d}{r['steps']:>7d}{r['wall_s']:>7.2f}"
            f"{r['particle_steps_per_s']:>11.3e}{1e9 / r['particle_steps_per_s']:>8.1f}"
            f"{100 * r['contact_share']:>9.1f}{r['rebuilds_per_1000_steps']:>7.1f}"
            f"{r['n_contacts']:>8d}{r['coordination']:>5.2f}{r['bytes_per_particle']:>7.0f}"
            f"{r['load_1min']:>6.2f}{r['other_cpu']:>6.2f}  {_note(r)}"
        )
    lines += ["", head_b, "-" * len(head_b)]
    for r in records:
        if not math.isfinite(r["pass_step_s"]):
            continue
        lines.append(
            f"{r['kernel']:<24}{r['case']:<18}{r['n_particles']:>8d}{r['threads']:>4d}"
            f"{100 * r['pass_particles']:>8.1f}{100 * r['pass_bonds']:>7.1f}"
            f"{100 * r['pass_contacts']:>9.1f}{100 * r['pass_walls']:>7.1f}"
            f"{100 * r['pass_rebuild']:>9.1f}{1e9 * r['pass_step_s'] / r['n_particles']:>8.1f}"
            f"{1e9 / r['particle_steps_per_s']:>7.1f}"
        )
    lines.append(
        f"scale: established granular code {ESTABLISHED_2P:.1e} (2 processes), "
        f"{ESTABLISHED_1P:.1e} (1) particle-steps/s on the settled pile"
    )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the granular benchmark and print its table.

    Parameters
    ----------
    quick : bool
        10^4 particles only, about 0.2 s per repeat.
    threads : list of int or None
        numba thread counts (default 1 and the maximum).

    Returns
    -------
    list of dict
        One record per (kernel, case, size, threads); fields in the module docstring.
    """
    import numba

    sizes = QUICK_SIZES if quick else FULL_SIZES
    min_wall = QUICK_MIN_WALL_S if quick else FULL_MIN_WALL_S
    counts = _available_threads(threads)
    initial = numba.get_num_threads()
    records: list[dict] = []
    builders = (
        ("granular_contacts", "settled_pile", lambda n: build_pile(n)),
        ("granular_contacts", "settled_pile_full", lambda n: build_pile(n, full_law=True)),
        ("granular_contacts", "trapdoor_flow", lambda n: build_pile(n, trapdoor=True)),
        ("fracture_bonds_contacts", "fracturing", build_fracture),
    )
    try:
        for n in sizes:
            for kernel, case, build in builders:
                numba.set_num_threads(max(counts))
                model = build(n)
                for thr in counts:
                    rec = measure(model, kernel, case, thr, min_wall)
                    records.append(rec)
                    print(
                        f"bench_granular: {case} n={rec['n_particles']} threads={thr}: "
                        f"{rec['particle_steps_per_s']:.3e} particle-steps/s, contact share "
                        f"{rec['contact_share']:.2f} (load {rec['load_1min']:.2f})",
                        file=sys.stderr,
                        flush=True,
                    )
                del model
    finally:
        numba.set_num_threads(initial)
    print("granular / fracture step throughput")
    print(format_table(records))
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
