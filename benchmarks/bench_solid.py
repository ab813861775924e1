"""Throughput of the solid step: a bonded triangular lattice stepped by `LatticeModel.step`.

What is measured
----------------
A triangular lattice of equal disks (``geometry.triangular_lattice``) bonded to all touching
neighbours (``LatticeModel.from_packing``, Morton reorder on), rotation and bond viscosity on,
no fracture (default strengths are infinite), every particle with a small random velocity and
spin so the arithmetic is real; the same with rotation off. Sizes 10^4, 10^5 and 10^6
particles (``quick``: 10^4 and 10^5 with few steps), on 1 and 2 numba threads (omp layer).
Each configuration is compiled and warmed up, then ``model.step(steps)`` is timed with enough
steps for at least 1 s per repeat (0.1 s in ``quick``), best of 3 repeats.

Record fields
-------------
kernel : str
    ``"solid_bonds"`` (the fused particle pass + bond pass of `solid._kernels.advance`).
n_particles, n_bonds : int
threads : int
    numba threads (``numba.set_num_threads``).
rotation : bool
steps : int
    Steps per timed repeat.
wall_s : float
    Best wall time of one repeat [s].
bond_updates_per_s : float
    ``n_bonds * steps / wall_s`` [1/s].
particle_steps_per_s : float
    ``n_particles * steps / wall_s`` [1/s].
bytes_per_particle : float
    Sum of ``nbytes`` of every distinct array the model holds while stepping (particles with
    their ``id``, bonds with their ``id``, class table, CSR adjacency, the per-bond scratch,
    energy blocks and ledger), measured by walking the model's declared attributes, divided by
    ``n_particles`` [B].
load_1min : float
    1-minute load average of the machine just before the measurement.
other_cpu : float
    CPU cores used by other processes during the timed repeats (from ``/proc/stat`` minus this
    process; NaN off Linux). Timings on a shared 2-core machine are only comparable at similar
    values; 2-thread figures need it near 0.

Targets (informational: printed as PASS/MISS, never asserted in tests)
----------------------------------------------------------------------
- 10^5 particles, 2 threads, rotation on: at least 6e7 bond-updates/s.
- 10^6 particles, 2 threads, rotation on: at least 4e7 bond-updates/s.
- At most 500 bytes per particle.
- Cost per step linear in N up to 10^6 (ns per particle-step printed per size, with the
  ratio between consecutive sizes; 1.0 is perfectly linear).

For scale: the fastest established bonded-particle code measured on this 2-core machine reaches
1.1e7 bond-updates/s on the same lattice; a kernel-only prototype of this step reached 9.6e7
(docs/design.md, architecture). Anything under 1.1e7 points to a structural fault (unsorted
particles, per-step Python overhead, the tbb threading layer).

Run with ``plm bench bench_solid [--quick] [--threads 1 2] [--json PATH]`` or
``python -m particle_lattice.benchmarks.bench_solid [--quick]``.
"""

from __future__ import annotations

import math
import os
import sys
import time

import numpy as np

from particle_lattice import geometry, solid

KERNEL = "solid_bonds"
FULL_SIZES = (10_000, 100_000, 1_000_000)
QUICK_SIZES = (10_000, 100_000)
FULL_MIN_WALL_S = 1.0  # each timed repeat lasts at least this long at full size [s]
QUICK_MIN_WALL_S = 0.1
REPEATS = 3

# Targets (docs/design.md, performance facts).
TARGET_BOND_UPDATES = {100_000: 6e7, 1_000_000: 4e7}  # 2 threads, rotation on [1/s]
TARGET_THREADS = 2
TARGET_BYTES_PER_PARTICLE = 500.0
ESTABLISHED_CODE = 1.1e7  # fastest established code on this lattice [bond-updates/s]
PROTOTYPE = 9.6e7  # kernel-only prototype [bond-updates/s]

# Lattice and material (granite-like scale; the values only set the time step).
RADIUS = 1e-3  # [m]
DENSITY = 2700.0  # [kg/m^3]
THICKNESS = 2e-3  # [m]
KN = 1e7  # normal stiffness [N/m]
KS = 0.3 * KN  # shear stiffness [N/m]
KR = 0.1 * KN  # rotational stiffness [N/m] (moment = d^2 Kr dtheta)
DAMPING_RATIO = 0.05
VELOCITY_STRAIN = 1e-6  # random velocity amplitude as a strain rate times r / dt scale


def _lattice_shape(n_particles: int) -> tuple[int, int]:
    """``(nx, ny)`` with ``nx * ny == n_particles`` and nx the divisor closest to sqrt(n)."""
    root = math.sqrt(n_particles)
    nx = min(
        (d for d in range(1, n_particles + 1) if n_particles % d == 0 and d >= root),
        key=lambda d: d - root,
    )
    return nx, n_particles // nx


def build_model(n_particles: int, rotation: bool = True, seed: int = 0) -> solid.LatticeModel:
    """Bonded triangular lattice of about ``n_particles`` disks with random small velocities.

    Parameters
    ----------
    n_particles : int
        Requested particle count (the lattice is ``nx * ny`` with nx, ny near sqrt(n)).
    rotation : bool
        Integrate spins (``LatticeModel(rotation=...)``).
    seed : int
        Seed of the random velocities [-].

    Returns
    -------
    solid.LatticeModel
        Viscous, unbreakable, Morton-ordered model at its default time step.
    """
    nx, ny = _lattice_shape(n_particles)
    pk = geometry.triangular_lattice(nx, ny, RADIUS)
    mass = DENSITY * math.pi * RADIUS**2 * THICKNESS
    bc = solid.BondClass.with_damping_ratio(KN, KS, KR, DAMPING_RATIO, reduced_mass=0.5 * mass)
    model = solid.LatticeModel.from_packing(
        pk, bc, DENSITY, THICKNESS, reorder=True, rotation=rotation, viscosity=True
    )
    rng = np.random.default_rng(seed)
    # Velocity scale: a displacement of VELOCITY_STRAIN * r per step (far below the 0.5 r limit).
    v0 = VELOCITY_STRAIN * RADIUS / model.time_step
    p = model.particles
    p.velocity[:] = rng.uniform(-v0, v0, size=p.velocity.shape)
    if rotation:
        p.spin[:] = rng.uniform(-v0 / RADIUS, v0 / RADIUS, size=p.n)
    model.invalidate()
    return model


def _collect_arrays(obj, seen: dict, depth: int = 0) -> None:
    """Add every ndarray reachable from ``obj`` (attributes, tuples, lists, dicts) to ``seen``."""
    if depth > 4:
        return
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        seen[id(base)] = base
        return
    if isinstance(obj, tuple | list):
        for item in obj:
            _collect_arrays(item, seen, depth + 1)
        return
    if isinstance(obj, dict):
        for item in obj.values():
            _collect_arrays(item, seen, depth + 1)
        return
    if not type(obj).__module__.startswith(("particle_lattice.solid", "particle_lattice.geometry")):
        return
    attrs = getattr(obj, "__dict__", None)
    if attrs is not None:
        for item in attrs.values():
            _collect_arrays(item, seen, depth + 1)
    for cls in type(obj).__mro__:  # declared state (``__slots__``) of the model
        for name in getattr(cls, "__slots__", ()):
            if hasattr(obj, name):
                _collect_arrays(getattr(obj, name), seen, depth + 1)


def model_nbytes(model: solid.LatticeModel) -> int:
    """Bytes of all distinct arrays held by ``model`` (views counted once, by their base) [B]."""
    seen: dict = {}
    _collect_arrays(model, seen)
    return int(sum(a.nbytes for a in seen.values()))


def _busy_seconds() -> tuple[float, float]:
    """(CPU seconds busy on the whole machine, CPU seconds of this process); NaN off Linux."""
    t = os.times()
    mine = t.user + t.system
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(v) for v in fh.readline().split()[1:8]]
    except (OSError, ValueError):  # pragma: no cover - not Linux
        return float("nan"), mine
    busy = sum(fields) - fields[3] - fields[4]  # minus idle and iowait
    return busy / os.sysconf("SC_CLK_TCK"), mine


def _load_1min() -> float:
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover - platform without getloadavg
        return float("nan")


def _time_steps(model: solid.LatticeModel, steps: int, repeats: int) -> float:
    """Best wall time [s] of ``repeats`` runs of ``model.step(steps)``."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.step(steps)
        best = min(best, time.perf_counter() - t0)
    return best


def measure(
    model: solid.LatticeModel,
    threads: int,
    min_wall_s: float,
    repeats: int = REPEATS,
    steps: int | None = None,
) -> dict:
    """Warm up, choose the step count and time ``model.step``; return one record.

    Parameters
    ----------
    model : solid.LatticeModel
    threads : int
        numba threads for this measurement.
    min_wall_s : float
        Minimum duration of one timed repeat [s] (sets the step count).
    repeats : int
        Timed repeats; the best is reported.
    steps : int or None
        Fixed step count instead of calibrating from ``min_wall_s``.
    """
    import numba

    numba.set_num_threads(int(threads))
    model.step(2)  # compile (cached after the first run) and wake the thread pool
    if steps is None:
        # Grow the step count until one run lasts min_wall_s (timed, not estimated).
        steps = 2
        while True:
            t = _time_steps(model, steps, 1)
            if t >= min_wall_s or steps >= 1 << 24:
                break
            steps = max(steps + 1, math.ceil(steps * min(8.0, 1.2 * min_wall_s / t)))
    load = _load_1min()
    busy0, mine0 = _busy_seconds()
    t0 = time.perf_counter()
    wall = _time_steps(model, steps, repeats)
    busy1, mine1 = _busy_seconds()
    other_cpu = ((busy1 - busy0) - (mine1 - mine0)) / (time.perf_counter() - t0)
    other_cpu = max(0.0, other_cpu) if math.isfinite(other_cpu) else float("nan")
    n, nb = model.particles.n, model.bonds.n
    return {
        "kernel": KERNEL,
        "n_particles": int(n),
        "n_bonds": int(nb),
        "threads": int(threads),
        "rotation": bool(model.rotation),
        "steps": int(steps),
        "wall_s": float(wall),
        "bond_updates_per_s": nb * steps / wall,
        "particle_steps_per_s": n * steps / wall,
        "bytes_per_particle": model_nbytes(model) / n,
        "load_1min": load,
        "other_cpu": other_cpu,
    }


def _available_threads(threads: list[int] | None) -> list[int]:
    import numba

    limit = int(numba.config.NUMBA_NUM_THREADS)
    wanted = sorted({1, limit}) if threads is None else list(dict.fromkeys(threads))
    usable = [t for t in wanted if 1 <= t <= limit]
    for t in wanted:
        if t not in usable:
            print(f"bench_solid: skipping {t} threads (numba allows 1..{limit})", file=sys.stderr)
    return usable


def _status(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def _target_note(rec: dict) -> str:
    notes = []
    target = TARGET_BOND_UPDATES.get(rec["n_particles"])
    if target is not None and rec["threads"] == TARGET_THREADS and rec["rotation"]:
        notes.append(f"{_status(rec['bond_updates_per_s'] >= target)} >={target:.1e}/s")
    if rec["bond_updates_per_s"] < ESTABLISHED_CODE:
        notes.append("below 1.1e7: structural fault?")
    return "  ".join(notes)


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records, PASS/MISS against the targets, and the linearity check."""
    head = (
        f"{'kernel':<12}{'n_particles':>12}{'n_bonds':>10}{'thr':>4}{'rot':>5}{'steps':>7}"
        f"{'wall_s':>8}{'bond_upd/s':>12}{'part_stp/s':>12}{'ns/p-step':>10}{'B/part':>8}"
        f"{'load':>6}{'other':>6}  target"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        ns = 1e9 / r["particle_steps_per_s"]
        bpp = r["bytes_per_particle"]
        lines.append(
            f"{r['kernel']:<12}{r['n_particles']:>12d}{r['n_bonds']:>10d}{r['threads']:>4d}"
            f"{'on' if r['rotation'] else 'off':>5}{r['steps']:>7d}{r['wall_s']:>8.3f}"
            f"{r['bond_updates_per_s']:>12.3e}{r['particle_steps_per_s']:>12.3e}{ns:>10.2f}"
            f"{bpp:>8.1f}{r['load_1min']:>6.2f}{r['other_cpu']:>6.2f}  {_target_note(r)}"
        )
    if records:
        worst = max(r["bytes_per_particle"] for r in records)
        lines.append(
            f"memory: max {worst:.1f} B/particle, target <= {TARGET_BYTES_PER_PARTICLE:.0f}: "
            f"{_status(worst <= TARGET_BYTES_PER_PARTICLE)}"
        )
    lines.append("cost per step linear in N (ns per particle-step; ratio to the previous size):")
    groups: dict = {}
    for r in records:
        groups.setdefault((r["threads"], r["rotation"]), []).append(r)
    for (thr, rot), recs in sorted(groups.items()):
        recs = sorted(recs, key=lambda r: r["n_particles"])
        parts = []
        prev = None
        for r in recs:
            ns = 1e9 / r["particle_steps_per_s"]
            ratio = "" if prev is None else f" (x{ns / prev:.2f})"
            parts.append(f"{r['n_particles']:.0e}: {ns:.2f}{ratio}")
            prev = ns
        lines.append(f"  threads={thr} rotation={'on' if rot else 'off'}: " + ", ".join(parts))
    lines.append(
        f"scale: established code {ESTABLISHED_CODE:.1e}, kernel-only prototype {PROTOTYPE:.1e} "
        f"bond-updates/s (10^5 particles, 2 threads, rotation on)"
    )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the solid benchmark and print its table.

    Parameters
    ----------
    quick : bool
        Sizes 10^4 and 10^5 only, about 0.1 s per repeat (seconds in total).
    threads : list of int or None
        numba thread counts (default 1 and the maximum, i.e. 1 and 2 here).

    Returns
    -------
    list of dict
        One record per (size, rotation, threads); fields in the module docstring.
    """
    import numba

    sizes = QUICK_SIZES if quick else FULL_SIZES
    min_wall = QUICK_MIN_WALL_S if quick else FULL_MIN_WALL_S
    thread_counts = _available_threads(threads)
    initial_threads = numba.get_num_threads()
    records: list[dict] = []
    try:
        for n in sizes:
            for rotation in (True, False):
                model = build_model(n, rotation=rotation)
                for thr in thread_counts:
                    rec = measure(model, thr, min_wall)
                    records.append(rec)
                    print(
                        f"bench_solid: n={rec['n_particles']} rotation={rotation} threads={thr}: "
                        f"{rec['bond_updates_per_s']:.3e} bond-updates/s "
                        f"(load {rec['load_1min']:.2f}, other processes "
                        f"{rec['other_cpu']:.2f} cores)",
                        file=sys.stderr,
                        flush=True,
                    )
                del model
    finally:
        numba.set_num_threads(initial_threads)
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel region ran (only serial passes)
        layer = "not initialised"
    print(f"solid step throughput (numba threading layer {layer})")
    print(format_table(records))
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
