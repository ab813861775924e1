"""Cost of writing results: a run with a frame every 100 steps against the same run without.

What is measured
----------------
``output``: a bonded triangular lattice (`coupling.scene` with ``packing.kind =
"triangular"``, continuum material, unbreakable bonds, gravity, the bottom row held) of about
10^5 particles (``quick``: 10^4) runs ``STEPS`` steps twice, on the same thread count:

- *with output*: `coupling.runner.SceneRun` writing a frame every ``FRAME_EVERY`` steps (all
  frame fields: positions, velocities, spins, bond states and forces, contacts) and a history
  row with the energy ledger at every frame, into an HDF5 file in a temporary folder (SWMR,
  flushed per frame; docs/results.md); no checkpoint during the timed loop;
- *reference*: the same scene built the same way, stepped by `coupling.Simulation` with an
  action every ``FRAME_EVERY`` steps that does nothing, so the solid is advanced in the same
  chunks.

Both time ``Simulation.run(steps=STEPS)`` only (construction, the initial frame and closing
the file are outside). Each pair is measured ``REPEATS`` times, alternating, and the best of
each is kept.

Record fields
-------------
kernel ("output"), n_particles, n_bonds, threads, steps, frame_every, frames (written in the
timed loop), wall_s (with output), wall_s_reference, overhead (``wall_s / wall_s_reference -
1``), bytes_per_frame (file size over frames), write_s_per_frame (the difference spread over
the frames), load_1min, other_cpu (cores used by other processes while timing).

Target (informational: printed as PASS/MISS, never asserted)
------------------------------------------------------------
- 10^5 particles: overhead at most 5 %.

Run with ``plm bench bench_output [--quick]`` or ``python -m
particle_lattice.benchmarks.bench_output [--quick]``. The measurement is only meaningful on a
quiet machine (``other`` near 0).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time

from .bench_solid import _available_threads, _busy_seconds, _load_1min

KERNEL = "output"
FULL_SIDE = 316  # 316 x 316 = 99,856 particles
QUICK_SIDE = 100
STEPS = 1000
QUICK_STEPS = 400
FRAME_EVERY = 100
REPEATS = 3
TARGET_OVERHEAD = 0.05

SCENE = """
[scene]
name = "bench-output"
thickness = 0.01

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
damping_ratio = 0.05

[gravity]
acceleration = [0.0, -9.81]

[[boundary]]
region = {{ kind = "strip", side = "bottom", width = 0.5e-3 }}
hold = "all"

[output]
every = {frame_every}
history_every = {frame_every}
checkpoint_every = 0

[run]
steps = {steps}
"""


def _with_output(text: str, folder: str, steps: int):
    from particle_lattice.coupling import runner
    from particle_lattice.coupling import scene as sc

    path = os.path.join(folder, "bench.h5")
    run = runner.SceneRun(sc.parse_scene(text), text, path)
    t0 = time.perf_counter()
    run.sim.run(steps=steps)
    wall = time.perf_counter() - t0
    frames = run.writer.frames_written - 1
    run.writer.close("complete")
    size = os.path.getsize(path)
    os.unlink(path)
    return wall, frames, size, run.sim.model


def _reference(text: str, steps: int):
    from particle_lattice.coupling import build as bld
    from particle_lattice.coupling import scene as sc
    from particle_lattice.coupling.simulation import Simulation
    from particle_lattice.coupling.triggers import Every

    built = bld.build_scene(sc.parse_scene(text))
    sim = Simulation(built.model, None, built.external_force(0.0))
    sim.add_action(Every(FRAME_EVERY), lambda view: None)
    t0 = time.perf_counter()
    sim.run(steps=steps)
    return time.perf_counter() - t0


def measure(side: int, steps: int, threads: int, repeats: int = REPEATS) -> dict:
    """Time the run with and without output (best of ``repeats`` each); return one record."""
    import numba

    numba.set_num_threads(int(threads))
    text = SCENE.format(side=side, steps=steps, frame_every=FRAME_EVERY)
    _reference(text, 2 * FRAME_EVERY)  # compile and warm up
    load = _load_1min()
    busy0, mine0 = _busy_seconds()
    t_start = time.perf_counter()
    best_out, best_ref = math.inf, math.inf
    with tempfile.TemporaryDirectory(prefix="plm-bench-") as folder:
        for _ in range(repeats):
            wall, frames, size, model = _with_output(text, folder, steps)
            best_out = min(best_out, wall)
            best_ref = min(best_ref, _reference(text, steps))
    busy1, mine1 = _busy_seconds()
    other = ((busy1 - busy0) - (mine1 - mine0)) / (time.perf_counter() - t_start)
    other = max(0.0, other) if math.isfinite(other) else float("nan")
    return {
        "kernel": KERNEL,
        "n_particles": int(model.particles.n),
        "n_bonds": int(model.bonds.n),
        "threads": int(threads),
        "steps": int(steps),
        "frame_every": FRAME_EVERY,
        "frames": int(frames),
        "wall_s": float(best_out),
        "wall_s_reference": float(best_ref),
        "overhead": float(best_out / best_ref - 1.0),
        "bytes_per_frame": float(size / max(frames + 1, 1)),
        "write_s_per_frame": float((best_out - best_ref) / max(frames, 1)),
        "load_1min": load,
        "other_cpu": other,
    }


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records with the PASS/MISS note of the target."""
    head = (
        f"{'kernel':<8}{'n_particles':>12}{'n_bonds':>10}{'thr':>4}{'steps':>7}{'frames':>7}"
        f"{'wall_s':>9}{'ref_s':>9}{'overhead':>9}{'MB/frame':>9}{'ms/frame':>9}"
        f"{'load':>6}{'other':>6}  target"
    )
    lines = [head, "-" * len(head)]
    for r in records:
        note = ""
        if r["n_particles"] >= 90_000:
            ok = r["overhead"] <= TARGET_OVERHEAD
            note = f"{'PASS' if ok else 'MISS'} <= {100 * TARGET_OVERHEAD:.0f} %"
        lines.append(
            f"{r['kernel']:<8}{r['n_particles']:>12d}{r['n_bonds']:>10d}{r['threads']:>4d}"
            f"{r['steps']:>7d}{r['frames']:>7d}{r['wall_s']:>9.3f}{r['wall_s_reference']:>9.3f}"
            f"{100 * r['overhead']:>8.1f}%{r['bytes_per_frame'] / 1e6:>9.2f}"
            f"{1e3 * r['write_s_per_frame']:>9.1f}{r['load_1min']:>6.2f}{r['other_cpu']:>6.2f}"
            f"  {note}"
        )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the output benchmark and print its table.

    Parameters
    ----------
    quick : bool
        10^4 particles, 400 steps (seconds).
    threads : list of int or None
        numba thread counts (default 1 and all).

    Returns
    -------
    list of dict
        One record per thread count; fields in the module docstring.
    """
    side, steps = (QUICK_SIDE, QUICK_STEPS) if quick else (FULL_SIDE, STEPS)
    records = [measure(side, steps, t) for t in _available_threads(threads)]
    print(format_table(records))
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv[1:])
