"""Scene set-up cost: macro-particle growth and random packings, which run before the first step.

What is measured
----------------
``grow_grains``: `geometry.grow_grains` on a bonded triangular lattice (bonds = touching pairs)
with 100 seeds and convexity 0.5, at 2e4 and 1e5 disks (``quick``: 2e4), after one call that
compiles (or loads) the numba kernels; best of 3 repeats with different seeds.

``random_packing``: `geometry.random_packing` of a square filled with radii 4-6 mm, at about
2e3 and 2e4 disks (``quick``: 2e3), best of 3 seeds.

Record fields: ``kernel``, ``n_particles``, ``n_bonds`` (grains only), ``repeats``, ``wall_s``
(best wall time of one call) [s], ``particles_per_s`` [1/s], ``load_1min``.

Target (informational, printed as PASS/MISS, never asserted): growing 100 grains over 2e4
disks in under 0.5 s (measured 5-20 ms on the development machine).

Run with ``plm bench bench_geometry [--quick]``.
"""

from __future__ import annotations

import math
import os
import sys
import time

from particle_lattice import geometry

TARGET_GROW_2E4_S = 0.5  # [s]


def _load_1min() -> float:
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover - platform without getloadavg
        return float("nan")


def _best(fn, repeats: int) -> float:
    best = math.inf
    for k in range(repeats):
        t0 = time.perf_counter()
        fn(k)
        best = min(best, time.perf_counter() - t0)
    return best


def measure_grow_grains(side: int, repeats: int = 3) -> dict:
    """Best time of growing 100 grains over a ``side x side`` triangular lattice [s]."""
    pk = geometry.triangular_lattice(side, side, 0.01)
    pairs = geometry.find_bonds(pk)
    geometry.grow_grains(pk, pairs, 100, seed=0, convexity=0.5)  # compile or load the cache
    wall = _best(lambda k: geometry.grow_grains(pk, pairs, 100, seed=k + 1, convexity=0.5), repeats)
    return {
        "kernel": "grow_grains",
        "n_particles": pk.n,
        "n_bonds": int(pairs.shape[0]),
        "repeats": repeats,
        "wall_s": wall,
        "particles_per_s": pk.n / wall,
        "load_1min": _load_1min(),
    }


def measure_random_packing(width: float, repeats: int = 3) -> dict:
    """Best time of a random packing of a ``width`` square with radii 4-6 mm [s]."""
    n = geometry.random_packing(width, width, 0.004, 0.006, seed=0).n  # and warm-up
    wall = _best(lambda k: geometry.random_packing(width, width, 0.004, 0.006, seed=k), repeats)
    return {
        "kernel": "random_packing",
        "n_particles": n,
        "n_bonds": 0,
        "repeats": repeats,
        "wall_s": wall,
        "particles_per_s": n / wall,
        "load_1min": _load_1min(),
    }


def format_table(records: list[dict]) -> str:
    """Fixed-width table of the records."""
    lines = [f"{'kernel':<16} {'n_particles':>11} {'wall_s':>10} {'particles/s':>12} {'load':>5}"]
    for r in records:
        lines.append(
            f"{r['kernel']:<16} {r['n_particles']:>11d} {r['wall_s']:>10.4f} "
            f"{r['particles_per_s']:>12.3e} {r['load_1min']:>5.2f}"
        )
    return "\n".join(lines)


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the set-up benchmark and print its table (``threads`` is ignored: serial code)."""
    sides = (141,) if quick else (141, 316)
    widths = (0.25,) if quick else (0.25, 0.8)
    records = [measure_grow_grains(s) for s in sides]
    records += [measure_random_packing(w) for w in widths]
    print(format_table(records))
    grow = next(r for r in records if r["kernel"] == "grow_grains")
    verdict = "PASS" if grow["wall_s"] < TARGET_GROW_2E4_S else "MISS"
    print(
        f"target: 100 grains over {grow['n_particles']} disks in < {TARGET_GROW_2E4_S} s: "
        f"{grow['wall_s']:.4f} s {verdict}",
        file=sys.stdout,
    )
    return records


if __name__ == "__main__":
    run(quick="--quick" in sys.argv)
