"""Case ``darcy_transient_step``: 1D diffusion from a pressure step on a half-space (erfc).

Setup. A long strip of particle centres on a square lattice (spacing ``h``, length
``L = 1 m``, 4 rows) meshed by `geometry.delaunay_mesh`; water-like liquid ``B = 2 GPa``,
``k = 1e-12 m^2``, ``mu = 1e-3 Pa s``, porosity 0.2, so ``D = k B / (mu phi) = 10 m^2/s``.
Initial pressure 0; the column ``x = 0`` is held at ``p0 = 1 MPa`` from ``t = 0``; no flow
elsewhere. Exact: ``p = p0 erfc(x / (2 sqrt(D t)))``, compared at ``T = L^2 / (64 D)``
(``sqrt(D T) = L / 8``: the far end sees ``erfc(4) = 1.5e-8``, a half-space). On a square
lattice every row is the 1D three-point scheme with lumped storage.

Measured (error = max nodal ``|p - p_exact| / p0``):

1. Time-step convergence on a fixed mesh, against the exact semi-discrete solution on that
   mesh (generalised eigen-decomposition of the lumped storage and the operator, so the
   spatial error drops out): explicit at 0.9, 0.45, 0.225, 0.1125 of its stable step, the
   diagonal scheme, backward Euler and Crank-Nicolson at ``T / N``. Observed orders; expected
   1, 1, 1, 2 (passes within 0.25, CN on its asymptotic steps).
2. Spacing convergence against erfc with ``dt = 0.5`` of the explicit stable step for every
   scheme (so the temporal error is ``O(h^2)`` too): observed order, expected 2 (within 0.25).
   The diagonal scheme is reported only: it is forward Euler with the storage inflated by the
   factor ``1 + dt / dt_explicit``, so at a fixed ratio its error does not shrink with ``h``
   (measured: about 7 % at 0.5); it converges only as ``dt / h^2 -> 0``.
3. Mass balance of every run, relative to the mass exchanged
   (`MassBalance.exchange_relative_error`): <= 1e-12 (explicit), <= 1e-10 (implicit); the
   diagonal scheme's defect is reported (it is not conservative).
4. Work-precision: error against erfc and wall time for the schemes over spacings and steps
   (report records, a printed table, and in full size the PNG
   ``verification/output/darcy_transient_step.png``). `benchmarks.bench_fluid` reuses it.

Expected runtime: small about 5 s, full about 3 minutes (both on an idle 2-core machine).
"""

from __future__ import annotations

import os
import time

import numpy as np
import scipy.linalg as sla
from scipy.special import erfc

from particle_lattice.fluid import (
    BACKWARD_EULER,
    CRANK_NICOLSON,
    DarcyFlow,
    Diagonal,
    Explicit,
    Liquid,
    PressureBC,
)

from ._fluid import OUTPUT_DIR, observed_order, square_strip
from ._harness import Record, format_table

CASE = "darcy_transient_step"
LENGTH = 1.0  # [m]
ROWS = 4
P0 = 1.0e6  # [Pa]
PERMEABILITY = 1.0e-12  # [m^2]
POROSITY = 0.2
FLUID = Liquid(bulk_modulus=2.0e9, viscosity=1.0e-3)
DIFFUSIVITY = PERMEABILITY * FLUID.bulk_modulus / (FLUID.viscosity * POROSITY)  # [m^2/s]
T_END = LENGTH**2 / (64.0 * DIFFUSIVITY)  # [s]

SCHEMES = {
    "explicit": lambda: Explicit(safety=1.0, subcycle=False),
    "diagonal": Diagonal,
    "backward Euler": lambda: BACKWARD_EULER,
    "Crank-Nicolson": lambda: CRANK_NICOLSON,
}


def build(h: float, scheme) -> DarcyFlow:
    """The strip of spacing ``h`` with the step condition at ``x = 0``."""
    n_along = int(round(LENGTH / h)) + 1
    _, mesh = square_strip(n_along, ROWS, h)
    left = np.flatnonzero(mesh.points[:, 0] < 0.5 * h)
    return DarcyFlow(
        mesh,
        FLUID,
        permeability=PERMEABILITY,
        porosity=POROSITY,
        pressure=0.0,
        pressure_bcs=[PressureBC(left, P0)],
        scheme=scheme,
    )


def explicit_limit(h: float) -> float:
    """Gershgorin stable step of the strip [s] (exact on the square lattice)."""
    return build(h, Explicit()).stable_time_step()


def simulate(h: float, scheme_name: str, n_steps: int):
    """Run to ``T_END`` in ``n_steps`` equal steps; returns the flow and the wall time [s]."""
    flow = build(h, SCHEMES[scheme_name]())
    dt = T_END / n_steps
    t0 = time.perf_counter()
    for _ in range(n_steps):
        flow.advance(dt)
    return flow, time.perf_counter() - t0


def erfc_error(flow) -> float:
    """Max nodal error against the half-space solution over ``p0``."""
    x = flow.mesh.points[:, 0]
    exact = P0 * erfc(x / (2.0 * np.sqrt(DIFFUSIVITY * T_END)))
    return float(np.max(np.abs(flow.pressure - exact)) / P0)


def semi_discrete(h: float) -> np.ndarray:
    """Exact-in-time solution of the lumped semi-discrete system at ``T_END`` [Pa]."""
    flow = build(h, Explicit())
    f = flow.free_nodes
    k = flow.operator.matrix().toarray()
    m = flow.pore_volume[f] / FLUID.bulk_modulus
    a = k[np.ix_(f, f)]
    # steady state is p0 everywhere (no flow but at x = 0): p(t) = p0 - exp(-M^-1 A t) p0
    s = 1.0 / np.sqrt(m)
    lam, q = sla.eigh(s[:, None] * a * s[None, :])
    coef = q.T @ (np.sqrt(m) * np.full(f.size, P0))
    p = flow.pressure.copy()
    p[f] = P0 - s * (q @ (np.exp(-lam * T_END) * coef))
    return p


def time_convergence(size: str):
    """Records and rows of the time-step study."""
    h = 1.0 / 25 if size == "small" else 1.0 / 200
    ref = semi_discrete(h)
    limit = explicit_limit(h)
    plans = {
        "explicit": [int(np.ceil(T_END / (f * limit))) for f in (0.9, 0.45, 0.225, 0.1125)],
        "diagonal": [int(np.ceil(T_END / (f * limit))) for f in (0.9, 0.45, 0.225, 0.1125)],
        "backward Euler": [16, 32, 64, 128, 256],
        "Crank-Nicolson": [32, 64, 128, 256] if size == "small" else [256, 512, 1024, 2048],
    }
    expected = {"explicit": 1.0, "diagonal": 1.0, "backward Euler": 1.0, "Crank-Nicolson": 2.0}
    records, rows = [], []
    for name, steps_list in plans.items():
        errs, dts, wall = [], [], 0.0
        for n_steps in steps_list:
            flow, w = simulate(h, name, n_steps)
            wall += w
            err = float(np.max(np.abs(flow.pressure - ref)) / P0)
            errs.append(err)
            dts.append(T_END / n_steps)
            rows.append((name, h, T_END / n_steps, err, w))
            records.append(_balance_record(flow, name, {"h_m": h, "steps": n_steps}, w))
        order = observed_order(dts, errs)
        params = {
            "h_m": h,
            "explicit_limit_s": limit,
            "T_s": T_END,
            "dt_s": dts,
            "errors_vs_semi_discrete": errs,
        }
        records.append(
            Record(
                CASE,
                params,
                f"{name}: |time order - {expected[name]:g}| (order {order:.3f})",
                abs(order - expected[name]),
                0.25,
                wall,
            )
        )
    return records, rows


def space_convergence(size: str):
    """Records and rows of the spacing study (dt = 0.5 explicit limit for every scheme)."""
    spacings = [1 / 10, 1 / 20, 1 / 40, 1 / 80]
    if size == "full":
        spacings += [1 / 160, 1 / 320]
    records, rows = [], []
    for name in SCHEMES:
        errs, wall = [], 0.0
        for h in spacings:
            n_steps = int(np.ceil(T_END / (0.5 * explicit_limit(h))))
            flow, w = simulate(h, name, n_steps)
            wall += w
            errs.append(erfc_error(flow))
            rows.append((name, h, T_END / n_steps, errs[-1], w))
        order = observed_order(spacings, errs)
        params = {"spacings_m": spacings, "errors_vs_erfc": errs, "dt_over_explicit_limit": 0.5}
        if name == "diagonal":
            # S (p' - p) = -dt sum C (p' - p_b) is forward Euler with the storage inflated by
            # (1 + dt / dt_explicit): at a fixed ratio the error does not shrink with h
            records.append(
                Record(
                    CASE,
                    params,
                    f"diagonal: space order at dt = 0.5 dt_E (inconsistent; report) {order:.3f}",
                    order,
                    None,
                    wall,
                )
            )
            records.append(
                Record(
                    CASE,
                    params,
                    f"diagonal: error vs erfc at h = {spacings[-1]:.4g} (report)",
                    errs[-1],
                    None,
                    wall,
                )
            )
            continue
        records.append(
            Record(
                CASE,
                params,
                f"{name}: |space order - 2| (order {order:.3f})",
                abs(order - 2.0),
                0.25,
                wall,
            )
        )
        records.append(
            Record(
                CASE,
                params,
                f"{name}: max error vs erfc at h = {spacings[-1]:.4g}",
                errs[-1],
                2e-3 if size == "small" else 2e-4,
                wall,
            )
        )
    return records, rows


def work_precision(size: str):
    """Rows ``(scheme, h, dt, error vs erfc, wall_s)`` over spacings and steps."""
    small = size == "small"
    spacings = [1 / 25, 1 / 50] if small else [1 / 25, 1 / 50, 1 / 100, 1 / 200, 1 / 400]
    implicit_steps = [16, 64] if small else [16, 64, 256, 1024]
    rows = []
    for h in spacings:
        limit = explicit_limit(h)
        n_explicit = int(np.ceil(T_END / (0.9 * limit)))
        plans = {
            "explicit": [n_explicit],
            "diagonal": [n_explicit] if small else [n_explicit, 4 * n_explicit],
            "backward Euler": implicit_steps,
            "Crank-Nicolson": implicit_steps,
        }
        for name, steps_list in plans.items():
            for n_steps in steps_list:
                flow, w = simulate(h, name, n_steps)
                rows.append((name, h, T_END / n_steps, erfc_error(flow), w))
    return rows


def _balance_record(flow, name, params, wall):
    bal = flow.balance()
    tol = {"explicit": 1e-12, "diagonal": None}.get(name, 1e-10)
    return Record(
        CASE,
        {**params, "scheme": name, "stored_kg": bal.stored, "outflow_kg": bal.outflow},
        f"{name}: relative mass balance error",
        bal.exchange_relative_error,
        tol,
        wall,
    )


def run(size: str = "full") -> list[Record]:
    """Run the three studies; prints the work-precision table."""
    simulate(1 / 20, "explicit", 40)  # compile the kernels outside the timings
    for name in ("diagonal", "backward Euler"):
        simulate(1 / 20, name, 2)
    records, _ = time_convergence(size)
    recs, _ = space_convergence(size)
    records += recs
    rows = work_precision(size)
    print(f"{'scheme':<16} {'h [m]':>9} {'dt [s]':>10} {'error':>10} {'wall [s]':>9}")
    for name, h, dt, err, w in rows:
        print(f"{name:<16} {h:>9.4g} {dt:>10.3e} {err:>10.3e} {w:>9.4f}")
        records.append(
            Record(
                CASE,
                {"scheme": name, "h_m": h, "dt_s": dt, "wall_s": w},
                f"work-precision {name} h={h:.3g} dt={dt:.2e}: error",
                err,
                None,
                w,
            )
        )
    if size == "full":
        _plot(rows)
    return records


def _plot(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(OUTPUT_DIR, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name, marker in zip(SCHEMES, "osd^", strict=True):
        pts = np.array([(w, e) for n, _, _, e, w in rows if n == name])
        ax.loglog(pts[:, 0], pts[:, 1], marker, linestyle="none", label=name)
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("max error / p0 at T (vs erfc)")
    ax.set_title("Pressure step on a half-space: work-precision")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(OUTPUT_DIR, "darcy_transient_step.png"), dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    print(format_table(run("full")))
