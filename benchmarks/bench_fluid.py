"""Fluid throughput: explicit operator, the three schemes, and scipy's direct solve.

Meshes: Delaunay meshes of triangular lattices of about 1e4, 1e5 and 1e6 particle centres
(quick: 1e4 only), lattice order; water-like liquid, left edge at 1 MPa, no flow elsewhere.
Kernels timed (records ``{kernel, n_nodes, n_sides, threads, steps, wall_s, step_s,
sides_per_s}``):

- ``fluid_operator``: the matrix-free operator ``Q = K p`` (numba kernel alone);
- ``fluid_explicit``: one explicit step, operator and update fused (numba kernel), and
  ``fluid_explicit_step``: the same through `fluid.DarcyFlow.advance` (Python orchestration,
  boundary conditions, bookkeeping);
- ``fluid_diagonal``: one step of the seed's diagonal scheme (numba kernel);
- ``fluid_implicit_first``: the first backward-Euler step (assembly, SuperLU factorisation,
  solve) and ``fluid_implicit``: a step with the factorisation reused (``threads`` = 1: SuperLU
  is serial);
- ``scipy_spsolve``: ``scipy.sparse.linalg.spsolve`` of the same system (factorise and solve
  each time).

The numba kernels are timed at each thread count (``numba.set_num_threads``; default 1 and
all); the ``_step`` record uses `DarcyFlow` as a user would (one thread below 2e4 nodes).
Full runs add the work-precision rows of `verification.darcy_transient_step` (kernel
``transient_<scheme>``, with ``error`` and ``h_m``, ``dt_s``).

What the coupling does every coupling step, and when it remeshes (one thread; serial
kernels and SuperLU):

- ``fluid_move``: ``mesh.moved(x)`` and `fluid.DarcyFlow.move` (new geometry, conductances,
  undrained pore volume) of a jittered lattice;
- ``fluid_set_permeability``: new per-side permeability (a few broken bonds);
- ``fluid_implicit_moved``: a backward-Euler step after a move (the kept factorisation
  preconditions conjugate gradients; ``factorizations`` and ``iterations`` per step are in the
  record), and ``fluid_implicit_broken``: the same with five sides' permeability raised
  tenfold every step (broken bonds);
- ``delaunay_mesh``: the new mesh of the moved nodes (Qhull, then the removal criterion);
- ``remesh_unchanged``: `DarcyFlow.remesh` onto the Delaunay mesh of a jittered triangular
  lattice after a small motion (no triangle changes: the matched fast path);
- ``remesh_flipped``: the same on a square lattice, whose cells are cocircular so a motion of
  1e-3 spacings flips about half of the diagonals (about half the triangles clipped).

Explosion gas in opening cracks (one thread), ``fluid_gas_cracks``: an ideal gas at 0.1 MPa
in rock of 1e-15 m^2 around a central hole held at 100 MPa; every step of 1e-8 s one more side
of each of four radial cracks opens to 1e-9 m^2 (a broken bond), the nodes move by 1e-5
spacings and the pore volume follows, then one backward-Euler step. Two rows per size:
``solve = "fresh"`` (``Theta(max_reuse_iterations=0)``: a factorisation at every Newton
iteration, the scheme before the reuse) and ``solve = "reuse"`` (the default: the kept
factorisation preconditions conjugate gradients), with ``factorizations``, ``newton`` and ``krylov``
(solver iterations) per step. Newton iterations of attempts that failed and were split are
counted in ``factorizations`` and ``krylov`` but not in ``newton`` (`StepReport`).

Targets (docs/fluid.md): at 1e4 nodes an explicit step under 1 ms and an implicit step with
a reused factorisation under 10 ms; at 1e6 nodes the explicit operator above 5e7 sides/s on
2 threads; a remesh transfer at 1e5 nodes below 0.5 s. For scale: an established pore-scale
flow coupling spends 0.22 s per flow step at 1e4 particles (3D).
"""

from __future__ import annotations

import time

import numba
import numpy as np
import scipy.sparse.linalg as spla

from particle_lattice import geometry
from particle_lattice.fluid import (
    BACKWARD_EULER,
    DarcyFlow,
    Explicit,
    IdealGas,
    Liquid,
    PressureBC,
    Theta,
    _kernels,
)

WATER = Liquid(bulk_modulus=2.2e9, viscosity=1e-3)
EXPLOSION_GAS = IdealGas(viscosity=2e-5, gamma=1.3, reference_pressure=1e5)


def _flow(n_nodes: int, scheme):
    side = int(round(np.sqrt(n_nodes)))
    mesh = geometry.delaunay_mesh(geometry.triangular_lattice(side, side, 0.005))
    left = np.flatnonzero(mesh.points[:, 0] < 0.004)
    return DarcyFlow(
        mesh,
        WATER,
        permeability=1e-12,
        porosity=0.1,
        pressure=0.0,
        pressure_bcs=[PressureBC(left, 1e6)],
        scheme=scheme,
    )


def _repeat(fn, min_time: float, max_reps: int):
    """Call ``fn`` until ``min_time`` [s] has passed (at least 3 times); return (reps, wall)."""
    fn()  # warm-up (compilation, caches)
    reps, t0 = 0, time.perf_counter()
    while reps < 3 or (time.perf_counter() - t0 < min_time and reps < max_reps):
        fn()
        reps += 1
    return reps, time.perf_counter() - t0


def _record(kernel, flow, threads, steps, wall, **extra):
    ns = flow.mesh.n_sides
    step = wall / steps
    return {
        "kernel": kernel,
        "n_nodes": flow.mesh.n_nodes,
        "n_sides": ns,
        "threads": threads,
        "steps": steps,
        "wall_s": wall,
        "step_s": step,
        "sides_per_s": ns / step,
        **extra,
    }


def bench_size(n_nodes: int, threads: list[int], min_time: float) -> list[dict]:
    """All records at one mesh size."""
    records = []
    flow = _flow(n_nodes, Explicit())
    op = flow.operator
    p = np.random.default_rng(0).normal(size=flow.mesh.n_nodes) * 1e5
    out = np.empty_like(p)
    d_in = np.empty_like(p)
    storage = flow.pore_volume / WATER.bulk_modulus
    q = np.zeros_like(p)
    state = flow.node_roles
    dt = 0.9 * flow.stable_time_step()
    previous = numba.get_num_threads()
    try:
        for t in threads:
            numba.set_num_threads(t)
            reps, wall = _repeat(
                lambda: _kernels.outflow_linear(op.indptr, op.neighbours, op.conductance, p, out),
                min_time,
                100000,
            )
            records.append(_record("fluid_operator", flow, t, reps, wall))
            reps, wall = _repeat(
                lambda: _kernels.explicit_liquid(
                    op.indptr, op.neighbours, op.conductance, p, storage, q, state, dt, out, d_in
                ),
                min_time,
                100000,
            )
            records.append(_record("fluid_explicit", flow, t, reps, wall))
            reps, wall = _repeat(
                lambda: _kernels.diagonal_liquid(
                    op.indptr,
                    op.neighbours,
                    op.conductance,
                    p,
                    storage,
                    q,
                    state,
                    10 * dt,
                    out,
                    d_in,
                ),
                min_time,
                100000,
            )
            records.append(_record("fluid_diagonal", flow, t, reps, wall))
            reps, wall = _repeat(lambda: flow.advance(dt), min_time, 100000)
            records.append(_record("fluid_explicit_step", flow, t, reps, wall))
    finally:
        numba.set_num_threads(previous)
    implicit = _flow(n_nodes, BACKWARD_EULER)
    dt_implicit = 100 * dt
    t0 = time.perf_counter()
    implicit.advance(dt_implicit)
    first = time.perf_counter() - t0
    records.append(_record("fluid_implicit_first", implicit, 1, 1, first))
    reps, wall = _repeat(lambda: implicit.advance(dt_implicit), min_time, 10000)
    records.append(_record("fluid_implicit", implicit, 1, reps, wall))
    a = implicit.system_matrix(dt_implicit).tocsc()
    rhs = np.random.default_rng(1).normal(size=a.shape[0])
    t0 = time.perf_counter()
    spla.spsolve(a, rhs)
    records.append(_record("scipy_spsolve", implicit, 1, 1, time.perf_counter() - t0))
    return records


def _timed(fn, reps: int = 3) -> float:
    """Best wall time [s] of ``reps`` calls after a warm-up call."""
    fn()
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_coupling_updates(n_nodes: int) -> list[dict]:
    """Move, permeability update, implicit step after them, Delaunay and remesh (1 thread)."""
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _coupling_updates(n_nodes)
    finally:
        numba.set_num_threads(previous)


def _coupling_updates(n_nodes: int) -> list[dict]:
    records = []
    rng = np.random.default_rng(3)
    side = int(round(np.sqrt(n_nodes)))
    h = 0.005
    pk = geometry.triangular_lattice(side, side, 0.5 * h)
    x0 = pk.position + rng.uniform(-0.05, 0.05, pk.position.shape) * h
    mesh = geometry.delaunay_mesh(x0)
    left = np.flatnonzero(mesh.points[:, 0] < 0.8 * h)
    flow = DarcyFlow(
        mesh,
        WATER,
        permeability=1e-12,
        porosity=0.1,
        pressure=0.0,
        pressure_bcs=[PressureBC(left, 1e6)],
        scheme=BACKWARD_EULER,
    )
    dt = 100 * flow.stable_time_step()
    flow.advance(dt)
    state = {"x": mesh.points.copy()}

    def geometry_pore_volume(m):
        return 0.1 * flow.thickness * m.nodal_areas

    def move():
        state["x"] = state["x"] + rng.uniform(-1e-6, 1e-6, mesh.points.shape) * h
        moved = flow.mesh.moved(state["x"])
        flow.move(moved, geometry_pore_volume(moved))

    wall = _timed(move)
    records.append(_record("fluid_move", flow, 1, 1, wall))
    k = np.full(mesh.n_sides, 1e-12)

    def permeability():
        k[rng.integers(0, mesh.n_sides, 5)] *= 10.0  # five sides open a little more
        flow.set_permeability(k)

    flow.advance(dt)
    for kernel, broken in (("fluid_implicit_moved", False), ("fluid_implicit_broken", True)):
        if broken:
            wall = _timed(permeability)
            records.append(_record("fluid_set_permeability", flow, 1, 1, wall))
        f0, i0 = flow.factorizations, flow.solver_iterations
        steps = 10
        t0 = time.perf_counter()
        for _ in range(steps):
            move()
            if broken:
                permeability()
            flow.advance(dt)
        wall = time.perf_counter() - t0
        records.append(
            _record(
                kernel,
                flow,
                1,
                steps,
                wall,
                factorizations=(flow.factorizations - f0) / steps,
                iterations=(flow.solver_iterations - i0) / steps,
            )
        )
    # remesh: Delaunay of the moved nodes, then the transfer
    x1 = flow.mesh.points
    t0 = time.perf_counter()
    new = geometry.delaunay_mesh(x1)
    records.append(_record("delaunay_mesh", flow, 1, 1, time.perf_counter() - t0))
    t0 = time.perf_counter()
    report = flow.remesh(new, geometry_pore_volume(new), permeability=1e-12)
    wall = time.perf_counter() - t0
    records.append(
        _record("remesh_unchanged", flow, 1, 1, wall, changed=report.changed_triangles[0])
    )
    sq = geometry.square_lattice(side, side, 0.5 * h)
    y0 = sq.position + rng.uniform(-1e-6, 1e-6, sq.position.shape) * h
    y1 = y0 + rng.uniform(-1e-3, 1e-3, y0.shape) * h
    old = geometry.delaunay_mesh(y0).moved(y1)
    new = geometry.delaunay_mesh(y1)
    square = DarcyFlow(old, WATER, permeability=1e-12, porosity=0.1, pressure=1e6)
    t0 = time.perf_counter()
    report = square.remesh(new, 0.1 * new.nodal_areas, permeability=1e-12)
    wall = time.perf_counter() - t0
    records.append(
        _record(
            "remesh_flipped",
            square,
            1,
            1,
            wall,
            changed=report.changed_triangles[0],
            mass_error=abs(report.stored_after - report.stored_before) / report.stored_before,
        )
    )
    return records


def bench_gas_cracks(n_nodes: int, steps: int, reuse: bool) -> dict:
    """``fluid_gas_cracks`` (see the module docstring) on one thread; returns its record."""
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _gas_cracks(n_nodes, steps, reuse)
    finally:
        numba.set_num_threads(previous)


def _gas_cracks(n_nodes: int, steps: int, reuse: bool) -> dict:
    h = 0.01
    side = int(round(np.sqrt(n_nodes)))
    mesh = geometry.delaunay_mesh(geometry.triangular_lattice(side, side, h))
    centre = mesh.points.mean(axis=0)
    hole = np.flatnonzero(np.linalg.norm(mesh.points - centre, axis=1) < 1.5 * h)
    k = np.full(mesh.n_sides, 1e-15)
    flow = DarcyFlow(
        mesh,
        EXPLOSION_GAS,
        permeability=k,
        porosity=0.02,
        pressure=1e5,
        pressure_bcs=[PressureBC(hole, 1e8)],
        scheme=Theta(1.0, max_reuse_iterations=20 if reuse else 0),
    )
    mid = 0.5 * (mesh.points[mesh.sides[:, 0]] + mesh.points[mesh.sides[:, 1]]) - centre
    cracks = []
    for angle in np.linspace(0, 2 * np.pi, 4, endpoint=False) + 0.3:
        u = np.array([np.cos(angle), np.sin(angle)])
        along, off = mid @ u, np.abs(mid @ np.array([-u[1], u[0]]))
        sel = np.flatnonzero((along > 0) & (off < 0.6 * h))
        cracks.append(sel[np.argsort(along[sel])])
    rng = np.random.default_rng(0)
    x = mesh.points.copy()
    f0, i0, newton = flow.factorizations, flow.solver_iterations, 0
    t0 = time.perf_counter()
    for s in range(steps):
        for crack in cracks:
            k[crack[s]] = 1e-9  # one more bond of each crack breaks
        x = x + rng.uniform(-1e-5, 1e-5, x.shape) * h
        moved = flow.mesh.moved(x)
        flow.move(moved, 0.02 * flow.thickness * moved.nodal_areas, permeability=k)
        newton += flow.advance(1e-8).newton_iterations
    wall = time.perf_counter() - t0
    return _record(
        "fluid_gas_cracks",
        flow,
        1,
        steps,
        wall,
        solve="reuse" if reuse else "fresh",
        factorizations=(flow.factorizations - f0) / steps,
        newton=newton / steps,
        krylov=(flow.solver_iterations - i0) / steps,
        balance_error=flow.balance().exchange_relative_error,
    )


def print_gas_cracks(records: list[dict]) -> None:
    """The gas rows: factorisations, Newton and Krylov iterations and seconds per step."""
    rows = [r for r in records if r["kernel"] == "fluid_gas_cracks"]
    if not rows:
        return
    print(f"{'gas in cracks':<14} {'n_nodes':>8} {'solve':>6} {'fact/step':>10} "
          f"{'newton/step':>12} {'krylov/step':>12} {'s/step':>9}")  # fmt: skip
    for r in rows:
        print(f"{'':<14} {r['n_nodes']:>8d} {r['solve']:>6} {r['factorizations']:>10.2f} "
              f"{r['newton']:>12.2f} {r['krylov']:>12.2f} {r['step_s']:>9.3e}")  # fmt: skip


def work_precision_records() -> list[dict]:
    """The transient step case's speed-against-error rows as benchmark records."""
    from particle_lattice.verification import darcy_transient_step as case

    out = []
    for name, h, dt, err, wall in case.work_precision("full"):
        flow = case.build(h, case.SCHEMES[name]())
        steps = int(round(case.T_END / dt))
        rec = _record(
            f"transient_{name.replace(' ', '_').replace('-', '_').lower()}",
            flow,
            1,
            steps,
            wall,
            error=err,
            h_m=h,
            dt_s=dt,
        )
        out.append(rec)
    return out


def run(quick: bool = False, threads: list[int] | None = None) -> list[dict]:
    """Run the benchmark; prints a table and returns the records."""
    sizes = [10_000] if quick else [10_000, 100_000, 1_000_000]
    if threads is None:
        threads = sorted({1, numba.config.NUMBA_NUM_THREADS})
    records = []
    for n in sizes:
        records += bench_size(n, threads, 0.2 if quick else 1.0)
    bench_coupling_updates(1_000)  # compile the kernels outside the timings
    for n in [10_000] if quick else [10_000, 100_000]:
        records += bench_coupling_updates(n)
    bench_gas_cracks(400, 2, True)  # compile outside the timings
    for n, steps in [(10_000, 5)] if quick else [(10_000, 20), (100_000, 3)]:
        records += [bench_gas_cracks(n, steps, reuse) for reuse in (False, True)]
    if not quick:
        records += work_precision_records()
    print_table(records)
    return records


def print_table(records: list[dict]) -> None:
    """Print the records and the target checks."""
    print(
        f"{'kernel':<24} {'n_nodes':>9} {'n_sides':>9} {'thr':>3} {'steps':>7} {'step_s':>11} "
        f"{'sides/s':>10} {'error':>10}"
    )
    for r in records:
        err = f"{r['error']:.3e}" if "error" in r else ""
        print(
            f"{r['kernel']:<24} {r['n_nodes']:>9d} {r['n_sides']:>9d} {r['threads']:>3d} "
            f"{r['steps']:>7d} {r['step_s']:>11.3e} {r['sides_per_s']:>10.3e} {err:>10}"
        )

    def find(kernel, n, t=None):
        for r in records:
            if (
                r["kernel"] == kernel
                and abs(r["n_nodes"] - n) < 0.1 * n
                and (t is None or r["threads"] == t)
            ):
                return r
        return None

    checks = [
        ("explicit step at 1e4 < 1 ms", find("fluid_explicit_step", 1e4, 1), "step_s", 1e-3, "<"),
        ("implicit reused step at 1e4 < 10 ms", find("fluid_implicit", 1e4), "step_s", 1e-2, "<"),
        (
            "operator at 1e6, 2 threads > 5e7 sides/s",
            find("fluid_operator", 1e6, 2),
            "sides_per_s",
            5e7,
            ">",
        ),
        ("remesh at 1e5 (unchanged) < 0.5 s", find("remesh_unchanged", 1e5), "step_s", 0.5, "<"),
        ("remesh at 1e5 (half flipped) < 0.5 s", find("remesh_flipped", 1e5), "step_s", 0.5, "<"),
    ]
    for label, rec, key, target, sense in checks:
        if rec is None:
            print(f"target {label}: not measured")
            continue
        ok = rec[key] < target if sense == "<" else rec[key] > target
        print(f"target {label}: {rec[key]:.3e} {'PASS' if ok else 'MISS'}")
    print_gas_cracks(records)


if __name__ == "__main__":
    import sys

    run(quick="--quick" in sys.argv)
