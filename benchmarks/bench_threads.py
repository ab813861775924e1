"""Threads on a busy machine: 1 thread, 2 threads, and the count chosen from the free cores.

What is measured
----------------
The bonded lattice of `benchmarks.bench_solid` at 6,000 disks (``quick``: the same), stepped
for at least 1 s (0.2 s quick, best of 3), first on the machine as it is, then while a second
process keeps one core busy (a spinning Python loop, started here and stopped afterwards):
with 1 thread, with 2 threads, and with the count `particle_lattice.choose_threads` picks from
the free cores at that moment (the default a user gets on import).

Record fields: ``kernel`` (``"threads"``), ``condition`` (``quiet`` or ``one_core_busy``),
``threads`` (``1``, ``2`` or ``"auto=N"``), ``n_particles``, ``steps``, ``wall_s``,
``particle_steps_per_s``, ``slowdown`` (wall time over the 1-thread wall time of the same
condition), ``other_cpu`` (cores used by other processes while timing).

Target (printed as PASS/MISS, never asserted): with one core busy, the default (auto) count
is at most 20 % slower than 1 thread.

Run with ``plm bench bench_threads [--quick]``.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numba

from particle_lattice import choose_threads

from .bench_solid import _busy_seconds, build_model

N_PARTICLES = 6_000
TARGET_SLOWDOWN = 1.2


def _time(model, min_wall: float) -> tuple[int, float, float]:
    steps = 8
    model.step(4)
    while True:
        t0 = time.perf_counter()
        model.step(steps)
        if time.perf_counter() - t0 >= min_wall or steps > 1 << 20:
            break
        steps *= 2
    best = float("inf")
    b0, m0 = _busy_seconds()
    w0 = time.perf_counter()
    for _ in range(3):
        t0 = time.perf_counter()
        model.step(steps)
        best = min(best, time.perf_counter() - t0)
    b1, m1 = _busy_seconds()
    wall = time.perf_counter() - w0
    return steps, best, ((b1 - b0) - (m1 - m0)) / wall


def _measure(condition: str, min_wall: float) -> list[dict]:
    recs = []
    base = None
    top = numba.config.NUMBA_NUM_THREADS
    for label in (1, min(2, top), "auto"):
        if label == "auto":
            n = choose_threads()
            label = f"auto={n}"
        else:
            numba.set_num_threads(label)
        model = build_model(N_PARTICLES)
        model.parallel = True
        steps, wall, other = _time(model, min_wall)
        per_step = wall / steps
        base = per_step if base is None else base
        recs.append({
            "kernel": "threads", "condition": condition, "threads": label,
            "n_particles": model.particles.n, "steps": steps, "wall_s": wall,
            "particle_steps_per_s": model.particles.n / per_step,
            "slowdown": per_step / base, "other_cpu": other,
        })  # fmt: skip
    return recs


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the benchmark (``threads`` is ignored: the thread counts are the subject)."""
    min_wall = 0.2 if quick else 1.0
    initial = numba.get_num_threads()
    records = _measure("quiet", min_wall)
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)
        records += _measure("one_core_busy", min_wall)
    finally:
        spinner.kill()
        spinner.wait()
        numba.set_num_threads(initial)
    print(f"{'condition':<14} {'threads':>8} {'n':>6} {'steps':>6} {'part_stp/s':>11} "
          f"{'slowdown':>8} {'other':>5}")  # fmt: skip
    for r in records:
        print(f"{r['condition']:<14} {str(r['threads']):>8} {r['n_particles']:>6d} "
              f"{r['steps']:>6d} {r['particle_steps_per_s']:>11.3e} {r['slowdown']:>8.2f} "
              f"{r['other_cpu']:>5.2f}")  # fmt: skip
    auto = [r for r in records if r["condition"] == "one_core_busy" and "auto" in str(r["threads"])]
    if auto:
        ok = auto[0]["slowdown"] <= TARGET_SLOWDOWN
        print(f"target: one core busy, default threads at most {TARGET_SLOWDOWN} x the 1-thread "
              f"time: {auto[0]['slowdown']:.2f} {'PASS' if ok else 'MISS'}")  # fmt: skip
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv)
