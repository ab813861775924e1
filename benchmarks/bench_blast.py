"""Blast step: the bench blast with its holes loaded through the fluid, against the dry step.

What is measured
----------------
The embedded ``bench-blast`` scene (plan view, eight holes fired 0.1 ms apart, jointed
granite-like rock; docs/blasting.md) at its coarse size (about 74,000 disks) and, without
``quick``, its fine size (about 296,000; the wall loading only), on 1 and 2 numba threads,
for two loadings:

- ``wall``: the scene as shipped (linear decay, the gas on the hole walls only);
- ``gas``: the explosion gas flowing into the cracks (``law = "gas"``,
  ``gas_into_cracks = true``, vented at the free face), with the implicit gas scheme.

For each, the scene is built and run for ``WARM_MS`` of blast (the first holes fire and crack
the rock), then timed over ``TIMED_MS`` more; the gas loading also from ``LATE_WARM_MS``,
when its block has grown from the cracks into two-dimensional crushed zones (about 3,500
nodes at 0.3 ms, 10,000 at 0.5 ms on the coarse size) and costs several times more.
``blast_step`` is one `coupling.Simulation` step (solid step, exchange, fluid step) with
``fluid_share`` (the fluid's own step) and
``exchange_share`` (everything that is not the solid step) of it, and
``factorizations_per_ms`` (sparse factorisations of the implicit scheme per millisecond of
blast). Then ``dry_step``: `solid.LatticeModel.step` of the same model over the same number of
steps right after, the pressure forces held (the dry step of the same packing and state).

Record fields: ``kernel``, ``size``, ``loading``, ``from_ms`` (the start of the timed window
[ms of blast]), ``n_particles``, ``threads``, ``steps``,
``step_s`` [s], ``particle_steps_per_s``, ``fluid_share``, ``exchange_share``,
``factorizations_per_ms``, ``ratio_to_dry``, ``load_1min``, ``other_cpu``.

Target (printed as PASS/MISS, never asserted): the blast step within 3 x the dry step at 2
threads.

Run with ``plm bench bench_blast [--quick]``.
"""

from __future__ import annotations

import sys
import time
import tomllib

import numba

from particle_lattice import coupling
from particle_lattice.coupling.examples import example_text
from particle_lattice.coupling.sweep import _dump_toml

from .bench_solid import _busy_seconds, _load_1min

WARM_MS, TIMED_MS = 0.3, 0.3
LATE_WARM_MS = 0.6
TARGET_RATIO = 3.0


def _scene(size: str, loading: str):
    data = tomllib.loads(example_text("bench-blast", size))
    if loading == "gas":
        data["blast"]["law"] = "gas"
        data["blast"]["gas_into_cracks"] = True
        data["blast"]["vent"] = [{"region": {"kind": "strip", "side": "top", "width": 0.2}}]
    data["output"] = {"energy": False, "checkpoint_every": 0}
    return coupling.parse_scene(_dump_toml(data))


def measure(size: str, loading: str, threads: int, warm_ms: float = WARM_MS) -> list[dict]:
    """The blast step and the dry step of one configuration, timed from ``warm_ms``."""
    numba.set_num_threads(threads)
    scene = _scene(size, loading)
    built = coupling.build_scene(scene)
    sim = coupling.Simulation(built.model, built.pore_fluid, blast=built.blast)
    sim.auto_time_step(scene.run.safety)
    model, link = sim.model, sim.link
    dt = model.time_step
    sim.run(until=warm_ms * 1e-3)
    steps = max(4, int(round(TIMED_MS * 1e-3 / dt)))
    t_before = dict(link.timings)
    fact0 = link.flow.factorizations
    b0, m0 = _busy_seconds()
    w0 = time.perf_counter()
    sim.run(steps=steps)
    wall = time.perf_counter() - w0
    b1, m1 = _busy_seconds()
    other = ((b1 - b0) - (m1 - m0)) / wall if wall > 0 else float("nan")
    parts = {k: link.timings[k] - t_before[k] for k in link.timings}
    exchange = sum(parts.values())
    fact = link.flow.factorizations - fact0
    n = model.particles.n
    w1 = time.perf_counter()
    model.step(steps)
    dry = time.perf_counter() - w1
    base = {"size": size, "loading": loading, "from_ms": warm_ms, "n_particles": n,
            "threads": threads,
            "steps": steps, "load_1min": _load_1min(), "other_cpu": other}  # fmt: skip
    return [
        dict(
            base,
            kernel="blast_step",
            step_s=wall / steps,
            particle_steps_per_s=n * steps / wall,
            fluid_share=parts["fluid"] / wall,
            exchange_share=exchange / wall,
            factorizations_per_ms=fact / (steps * dt * 1e3),
            ratio_to_dry=wall / dry,
        ),  # fmt: skip
        dict(base, kernel="dry_step", step_s=dry / steps, particle_steps_per_s=n * steps / dry),
    ]


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records."""
    head = (f"{'kernel':<11} {'size':<6} {'load':<5} {'from':>4} {'n':>7} {'thr':>3} {'steps':>5} "
            f"{'step_s':>10} {'pst/s':>9} {'fluid%':>6} {'exch%':>6} {'fact/ms':>8} "
            f"{'x dry':>6} {'load':>5} {'other':>5}")  # fmt: skip
    lines = [head, "-" * len(head)]
    for r in records:
        fl = f"{100 * r['fluid_share']:.1f}" if "fluid_share" in r else ""
        ex = f"{100 * r['exchange_share']:.1f}" if "exchange_share" in r else ""
        fa = f"{r['factorizations_per_ms']:.1f}" if "factorizations_per_ms" in r else ""
        ra = f"{r['ratio_to_dry']:.2f}" if "ratio_to_dry" in r else ""
        lines.append(
            f"{r['kernel']:<11} {r['size']:<6} {r['loading']:<5} {r['from_ms']:>4.1f} "
            f"{r['n_particles']:>7d} "
            f"{r['threads']:>3d} {r['steps']:>5d} {r['step_s']:>10.3e} "
            f"{r['particle_steps_per_s']:>9.3g} {fl:>6} {ex:>6} {fa:>8} {ra:>6} "
            f"{r['load_1min']:>5.2f} {r['other_cpu']:>5.2f}"
        )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the blast benchmark and print its table and target."""
    sizes = ("coarse",) if quick else ("coarse", "fine")
    counts = sorted({t for t in (threads or [1, numba.config.NUMBA_NUM_THREADS])
                     if t <= numba.config.NUMBA_NUM_THREADS})  # fmt: skip
    initial = numba.get_num_threads()
    records: list[dict] = []
    try:
        for size in sizes:
            # the gas loading at the fine size (about 300,000 disks) takes minutes per step
            cases = [("wall", WARM_MS)]
            if size == "coarse":
                cases += [("gas", WARM_MS), ("gas", LATE_WARM_MS)]
            for loading, warm in cases:
                for thr in counts:
                    recs = measure(size, loading, thr, warm)
                    records.extend(recs)
                    r = recs[0]
                    print(
                        f"bench_blast: {size} {loading} from {warm} ms threads={thr}: "
                        f"{r['step_s']:.3e} s/step, {r['ratio_to_dry']:.2f} x dry",
                        file=sys.stderr,
                        flush=True,
                    )
    finally:
        numba.set_num_threads(initial)
    print(format_table(records))
    for r in records:
        if r["kernel"] == "blast_step" and r["threads"] == max(counts):
            ok = r["ratio_to_dry"] <= TARGET_RATIO
            print(
                f"target blast step <= {TARGET_RATIO} x dry ({r['size']} {r['loading']} from "
                f"{r['from_ms']} ms thr={r['threads']}): {r['ratio_to_dry']:.2f} "
                f"{'PASS' if ok else 'MISS'}"
            )
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv)
