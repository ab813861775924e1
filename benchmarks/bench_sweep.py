"""Parameter sweeps on Dask: 8 small tasks on 1 worker against 2 workers.

What is measured
----------------
``sweep``: `coupling.sweep.run_sweep` of ``TASKS`` tasks (a bonded triangular lattice of
``SIDE`` x ``SIDE`` disks in uniaxial compression, ``STEPS`` steps, the eight values of
``material.tensile_strength`` in `VARY`) on a `dask.distributed.LocalCluster` of 1 and then 2
worker processes, one thread each, numba at one thread in each worker (the ``plm sweep``
default). Each cluster is started and warmed (every worker runs one tiny scene, so numba's
cached machine code is loaded) before the timed sweep, which runs into an empty folder; the
start-up is recorded apart (``startup_s``).

Record fields
-------------
kernel (``"sweep"``), workers, tasks, n_particles, steps (per task), wall_s (the sweep, table
written), task_s (sum of the tasks' own wall times, scene build and result file included, as
`coupling.sweep.TaskRecord.wall_s`), run_s (sum of `SceneRun.run` times alone), speedup (the
1-worker wall_s over this one), overhead_s_per_task (``(workers * wall_s - task_s) / tasks``:
the worker-seconds per task not spent in a task, i.e. Dask scheduling, transfer, idle tail;
on 1 worker exactly the sweep's wall time minus the sum of the tasks' times, per task),
startup_s (cluster start and warm-up), load_1min, other_cpu (cores used by processes other
than this one and its cluster while timing).

Target (printed as PASS/MISS, never asserted): speed-up of 2 workers over 1 at least 1.8 on
two cores. Meaningful only on a quiet machine (``other_cpu`` near 0).

Run with ``plm bench bench_sweep [--quick]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

from .bench_solid import _busy_seconds, _load_1min

KERNEL = "sweep"
TASKS = 8
SIDE, STEPS = 40, 3000
QUICK_SIDE, QUICK_STEPS = 20, 1000
TARGET_SPEEDUP = 1.8
VARY = "material.tensile_strength=" + ",".join(f"{v:.1f}e6" for v in range(2, 2 + TASKS))

SCENE = """
[scene]
name = "bench-sweep"
thickness = 0.01
seed = 1

[packing]
kind = "triangular"
radius = 1e-3
nx = {side}
ny = {side}

[material]
kind = "continuum"
young = 30e9
poisson = 0.2
density = 2600.0
tensile_strength = 5e6
cohesion = 15e6
friction_angle = 30.0
damping_ratio = 0.1

[contacts]
friction_angle = 30.0

[[boundary]]
region = {{ kind = "strip", side = "bottom", width = 0.5e-3 }}
hold = "all"

[[boundary]]
region = {{ kind = "strip", side = "top", width = 0.5e-3 }}
hold = "all"
velocity = [0.0, -2.0]

[output]
every = {every}
history_every = 50

[run]
steps = {steps}
"""


def _warm(out_dir: str) -> float:
    """Run one tiny scene in this worker (loads numba's cached code); its wall time [s]."""
    from particle_lattice.coupling import sweep

    t0 = time.perf_counter()
    text = SCENE.format(side=6, steps=20, every=10)
    (task,) = sweep.expand(text, [sweep.parse_vary("scene.seed=1")])
    folder = os.path.join(out_dir, f"warm-{os.getpid()}")
    os.makedirs(folder, exist_ok=True)
    sweep.run_task(task, folder)
    return time.perf_counter() - t0


def _cluster_cpu() -> float:
    """CPU seconds [s] of this process's descendants (the cluster's nannies and workers)."""
    import psutil

    total = 0.0
    for child in psutil.Process().children(recursive=True):
        try:
            t = child.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            pass
    return total


def measure(workers: int, side: int, steps: int) -> dict:
    """One timed sweep on a fresh LocalCluster of ``workers`` processes."""
    from particle_lattice.coupling import sweep

    text = SCENE.format(side=side, steps=steps, every=max(1, steps // 5))
    tasks = sweep.expand(text, [sweep.parse_vary(VARY)], "bench-sweep")
    with tempfile.TemporaryDirectory(prefix="plm-bench-sweep-") as tmp:
        t0 = time.perf_counter()
        client, cluster = sweep._cluster_client(workers, None, dashboard=False)  # plm's own
        try:
            client.run(_warm, tmp)
            startup = time.perf_counter() - t0
            out_dir = os.path.join(tmp, "sweep")
            b0, m0 = _busy_seconds()
            c0 = _cluster_cpu()
            w0 = time.perf_counter()
            result = sweep.run_sweep(tasks, out_dir, client=client, progress=lambda r: None)
            wall = time.perf_counter() - w0
            b1, m1 = _busy_seconds()
            c1 = _cluster_cpu()
        finally:
            client.close()
            cluster.close()
    failed = [r for r in result.records if r.status != "complete"]
    if failed:
        raise RuntimeError(f"bench_sweep: a task did not complete: {failed[0].error}")
    task_s = sum(r.wall_s for r in result.records)
    return {
        "kernel": KERNEL,
        "workers": workers,
        "tasks": len(tasks),
        "n_particles": side * side,
        "steps": steps,
        "wall_s": wall,
        "task_s": task_s,
        "run_s": sum(r.run_s for r in result.records),
        "overhead_s_per_task": (workers * wall - task_s) / len(tasks),
        "startup_s": startup,
        "load_1min": _load_1min(),
        "other_cpu": ((b1 - b0) - (m1 - m0) - (c1 - c0)) / wall,
    }


def format_table(records: list[dict]) -> str:
    """The records as a table, with the speed-up target."""
    head = (
        f"{'kernel':<7}{'workers':>8}{'tasks':>6}{'n':>6}{'steps':>6}{'wall_s':>8}{'task_s':>8}"
        f"{'speedup':>8}{'ovh_s/task':>11}{'start_s':>8}{'load':>6}{'other':>6}  target"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        note = ""
        if r["workers"] == 2:
            ok = r["speedup"] >= TARGET_SPEEDUP
            note = f"{'PASS' if ok else 'MISS'} >= {TARGET_SPEEDUP}"
        lines.append(
            f"{r['kernel']:<7}{r['workers']:>8d}{r['tasks']:>6d}{r['n_particles']:>6d}"
            f"{r['steps']:>6d}{r['wall_s']:>8.2f}{r['task_s']:>8.2f}{r['speedup']:>8.2f}"
            f"{r['overhead_s_per_task']:>11.3f}{r['startup_s']:>8.2f}{r['load_1min']:>6.2f}"
            f"{r['other_cpu']:>6.2f}  {note}"
        )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the sweep benchmark and print its table.

    Parameters
    ----------
    quick : bool
        400 disks, 1,000 steps per task (seconds).
    threads : list of int or None
        Ignored: every worker runs numba at one thread; the worker count is the subject.

    Returns
    -------
    list of dict
        One record per worker count (1, 2); fields in the module docstring.
    """
    side, steps = (QUICK_SIDE, QUICK_STEPS) if quick else (SIDE, STEPS)
    records = [measure(w, side, steps) for w in (1, 2)]
    for r in records:
        r["speedup"] = records[0]["wall_s"] / r["wall_s"]
    print(format_table(records))
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
