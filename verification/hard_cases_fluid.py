"""Case ``hard_cases_fluid``: stiff and nonlinear flows, each with the scheme for it, and a remesh.

1. *Fracture in tight rock, permeability contrast 1e8.* Triangular lattice, 1 m x 1 m
   (spacing 0.05 m small, 0.02 m full); rock ``k = 1e-18 m^2``, a fracture of sides along the
   middle row from ``x = 0`` to ``x = 0.6 m`` with ``k = 1e-10 m^2``; water ``B = 2.2 GPa``,
   porosity 0.05. The fracture mouth is held at 10 MPa, the right edge at 0; 100 backward-Euler
   steps of 10 s (about 2e7 explicit stable steps each at 0.05 m). Checked: the pressure stays
   in ``[0, 10 MPa]`` (discrete maximum principle), the mass balance closes to 1e-7 (the
   round-off floor is the contrast times the machine epsilon, 2e-8), the
   fracture tip reaches the mouth pressure within 1 % after the first step. Crank-Nicolson on
   the same problem is reported: it is not L-stable, the stiff fracture modes ring.
2. *Gas, pressure ratio 1e4 (borehole to ambient).* Triangular lattice 2 m x 2 m with a
   borehole of radius 0.1 m; adiabatic gas (``gamma = 1.4``), ``k = 1e-12 m^2``,
   ``mu = 1.8e-5 Pa s``, porosity 0.05; the wall follows `fluid.BoreholePressure` (1 GPa
   peak, linear decay to the 0.1 MPa ambient in 2 ms), the outer edge is ambient. Backward
   Euler with Newton iterations, steps of 2e-5 s to 4 ms. Checked: positive and within
   ``[ambient, peak]``, mass balance to 1e-8; the explicit scheme with state-dependent
   sub-cycling is run on the same problem (balance to 1e-10: round-off accumulated over 3e3
   to 1e4 substeps) and the difference is reported.
3. *Water (B = 2.2 GPa) in a fracture of aperture 1 mm.* The fracture plane as a strip of
   particle centres (square lattice, 10 m long, spacing 0.05 m small, 0.025 m full) with
   thickness = aperture, porosity 1 and the cubic-law permeability ``w^2 / 12``: diffusivity
   ``D = 1.8e5 m^2/s``. A 1 MPa step at ``x = 0``; coupling steps of 1e-7 s to 1e-5 s. The
   explicit scheme refuses the coupling step (``subcycle=False``) and sub-cycles it by
   default; backward Euler and Crank-Nicolson take it directly. Checked per scheme: bounded,
   mass balance (1e-12 explicit, 1e-10 implicit), max error against ``erfc`` (the half-space
   solution: ``sqrt(D T) = 1.35 m``). For Crank-Nicolson the bound and the error are reported
   only: it is A- but not L-stable and rings after the step (overshoot 20-50 %).

4. *Remeshing water (B = 2.2 GPa) in a square lattice.* The centres of a square lattice (spacing
   0.05 m; 40 x 40 small, 120 x 120 full) are cocircular in fours, so a motion of 1e-3 spacings
   flips about half the diagonals of the Delaunay mesh. The flow (porosity 0.1) is moved with
   the nodes, then remeshed onto the Delaunay mesh of the moved centres (`DarcyFlow.remesh`,
   the overlap transfer of `fluid.transfer`). Checked: a uniform 10 MPa stays uniform (relative
   density within 128 eps), the mass books agree before and after (change of the balance
   error within 64 eps of the stored mass). Reported: keeping each node's mass instead (the
   pressure from the new cell volume) makes the pressure jump by hundreds of MPa; for a linear
   pressure field the transfer's deviation from the field, relative to the pressure drop over
   one spacing (the remap's smoothing, first order in the spacing).

Mass balances are relative to the mass exchanged (`MassBalance.exchange_relative_error`; the
stored mass of water at ``p_ref = 0`` is thousands of times the mass a step moves and would
hide the defect).

Expected runtime: small about 5 s, full about 60 s.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erfc

from particle_lattice import geometry
from particle_lattice.fluid import (
    BACKWARD_EULER,
    CRANK_NICOLSON,
    BoreholePressure,
    DarcyFlow,
    Explicit,
    IdealGas,
    Liquid,
    PressureBC,
)

from ._fluid import square_strip
from ._harness import Record, format_table, timed

CASE = "hard_cases_fluid"
# The fracture carries its flow through pressure differences at the round-off of the pressure
# itself: with a 1e8 contrast the flows, and so the balance, are resolved to about
# 1e8 x 2.2e-16 = 2e-8 of the rock flow (measured 6e-9); the tolerance is five times that floor.
FRACTURE_BALANCE_TOL = 1e-7
WATER = Liquid(bulk_modulus=2.2e9, viscosity=1.0e-3)


def fracture_contrast(size: str) -> list[Record]:
    """Case 1: a 1e8 permeability contrast, backward Euler (and Crank-Nicolson reported)."""
    h = 0.05 if size == "small" else 0.02
    n = int(round(1.0 / h)) + 1
    rows = int(round(1.0 / (np.sqrt(3) / 2 * h))) + 1
    mesh = geometry.delaunay_mesh(geometry.triangular_lattice(n, rows, 0.5 * h))
    pts = mesh.points
    y_mid = pts[(rows // 2) * n, 1]
    on_row = np.abs(pts[:, 1] - y_mid) < 1e-9 * h
    i, j = mesh.sides[:, 0], mesh.sides[:, 1]
    frac = on_row[i] & on_row[j] & (np.maximum(pts[i, 0], pts[j, 0]) <= 0.6 + 1e-9)
    k = np.where(frac, 1e-10, 1e-18)
    row_x = np.where(on_row, pts[:, 0], np.inf)
    mouth = np.flatnonzero(on_row & (row_x <= row_x.min() + 1e-9))
    tip = np.flatnonzero(
        on_row & (np.abs(pts[:, 0] - pts[on_row][pts[on_row, 0] <= 0.6 + 1e-9, 0].max()) < 1e-9)
    )
    right = np.flatnonzero(pts[:, 0] > pts[:, 0].max() - 0.25 * h)
    p0 = 1e7
    records = []
    for name, scheme in (("backward Euler", BACKWARD_EULER), ("Crank-Nicolson", CRANK_NICOLSON)):
        flow = DarcyFlow(
            mesh,
            WATER,
            permeability=k,
            porosity=0.05,
            pressure=0.0,
            pressure_bcs=[PressureBC(mouth, p0), PressureBC(right, 0.0)],
            scheme=scheme,
        )
        stiffness = 10.0 / flow.stable_time_step()
        with timed() as t:
            first = flow.advance(10.0)
            tip_ratio = float(flow.pressure[tip].min() / p0)
            low, high = flow.pressure.min(), flow.pressure.max()
            for _ in range(99):
                report = flow.advance(10.0)
                low, high = min(low, flow.pressure.min()), max(high, flow.pressure.max())
        overshoot = max(0.0, -low, high - p0) / p0
        params = {
            "scheme": name,
            "h_m": h,
            "n_nodes": mesh.n_nodes,
            "fracture_sides": int(frac.sum()),
            "contrast": 1e8,
            "dt_s": 10.0,
            "dt_over_explicit_limit": stiffness,
            "factorizations": flow.factorizations,
            "first_step_factorizations": first.factorizations,
        }
        if name == "backward Euler":
            records += [
                Record(
                    CASE,
                    params,
                    "fracture 1e8, BE: overshoot of [0, p0] / p0",
                    overshoot,
                    1e-9,
                    t["wall_s"],
                ),
                Record(
                    CASE,
                    params,
                    "fracture 1e8, BE: relative mass balance error",
                    report.balance.exchange_relative_error,
                    FRACTURE_BALANCE_TOL,
                    t["wall_s"],
                ),
                Record(
                    CASE,
                    params,
                    "fracture 1e8, BE: 1 - p_tip / p0 after one step",
                    1.0 - tip_ratio,
                    1e-2,
                    t["wall_s"],
                ),
            ]
        else:
            records += [
                Record(
                    CASE,
                    params,
                    "fracture 1e8, CN: overshoot / p0 (report: rings)",
                    overshoot,
                    None,
                    t["wall_s"],
                ),
                Record(
                    CASE,
                    params,
                    "fracture 1e8, CN: relative mass balance error",
                    report.balance.exchange_relative_error,
                    FRACTURE_BALANCE_TOL,
                    t["wall_s"],
                ),
            ]
    return records


def gas_borehole(size: str) -> list[Record]:
    """Case 2: gas with a borehole-to-ambient pressure ratio of 1e4."""
    h = 0.05 if size == "small" else 0.025
    n = int(round(2.0 / h)) + 1
    rows = int(round(2.0 / (np.sqrt(3) / 2 * h))) + 1
    pk = geometry.triangular_lattice(n, rows, 0.5 * h, origin=(-1.0, -1.0))
    radius = 0.1
    pk, _ = geometry.remove_in_circles(pk, [[0.0, 0.0]], [radius])
    mesh = geometry.delaunay_mesh(pk)
    r = np.linalg.norm(mesh.points, axis=1)
    wall = np.flatnonzero(r < radius + h)
    x, y = mesh.points[:, 0], mesh.points[:, 1]
    edge = np.flatnonzero(
        (np.abs(x) > 1.0 - 0.6 * h) | (np.abs(y) > y.max() - 0.6 * h) | (y < y.min() + 0.6 * h)
    )
    ambient, peak = 1e5, 1e9
    history = BoreholePressure(peak=peak, decay_time=2e-3, ambient=ambient)
    gas = IdealGas(viscosity=1.8e-5, gamma=1.4, reference_pressure=ambient)
    bcs = [PressureBC(wall, history), PressureBC(edge, ambient)]
    records = []
    results = {}
    for name, scheme, dt in (
        ("backward Euler", BACKWARD_EULER, 2e-5),
        ("explicit", Explicit(), 2e-5),
    ):
        flow = DarcyFlow(
            mesh,
            gas,
            permeability=1e-12,
            porosity=0.05,
            pressure=ambient,
            pressure_bcs=bcs,
            scheme=scheme,
        )
        flow.advance(1e-9)  # fire: the wall jumps to the peak
        stiffness = dt / flow.stable_time_step()
        low, high, newton, substeps, worst = np.inf, 0.0, 0, 0, 0.0
        with timed() as t:
            while flow.time < 4e-3 - 1e-12:
                report = flow.advance(dt)
                newton += report.newton_iterations
                substeps += report.substeps
                worst = max(worst, report.balance.exchange_relative_error)
                low, high = min(low, flow.pressure.min()), max(high, flow.pressure.max())
        results[name] = flow.pressure.copy()
        params = {
            "scheme": name,
            "h_m": h,
            "n_nodes": mesh.n_nodes,
            "ratio": peak / ambient,
            "dt_s": dt,
            "dt_over_explicit_limit_at_peak": stiffness,
            "newton_iterations": newton,
            "substeps": substeps,
            "min_Pa": low,
            "max_Pa": high,
        }
        # explicit: round-off accumulated over 3e3 (small) to 1e4 (full) nonlinear substeps
        tol = 1e-8 if name == "backward Euler" else 1e-10
        records += [
            Record(
                CASE,
                params,
                f"gas 1e4, {name}: outside [ambient, peak] / peak",
                max(0.0, ambient - low, high - peak) / peak,
                1e-9,
                t["wall_s"],
            ),
            Record(
                CASE,
                params,
                f"gas 1e4, {name}: worst relative mass balance error",
                worst,
                tol,
                t["wall_s"],
            ),
        ]
    diff = float(np.max(np.abs(results["backward Euler"] - results["explicit"])) / peak)
    records.append(
        Record(
            CASE,
            {"h_m": h},
            "gas 1e4: max |BE - explicit| / peak at 4 ms (report)",
            diff,
            None,
            0.0,
        )
    )
    return records


def water_fracture(size: str) -> list[Record]:
    """Case 3: water in a 1 mm fracture: a diffusivity of 1.8e5 m^2/s."""
    h = 0.05 if size == "small" else 0.025
    aperture = 1e-3
    k = aperture**2 / 12.0
    diffusivity = k / WATER.viscosity * WATER.bulk_modulus
    _, mesh = square_strip(int(round(10.0 / h)) + 1, 4, h)
    left = np.flatnonzero(mesh.points[:, 0] < 0.5 * h)
    p0, dt_c, t_end = 1e6, 1e-7, 1e-5
    records = []

    def make(scheme):
        return DarcyFlow(
            mesh,
            WATER,
            permeability=k,
            porosity=1.0,
            thickness=aperture,
            pressure=0.0,
            pressure_bcs=[PressureBC(left, p0)],
            scheme=scheme,
        )

    strict = make(Explicit(subcycle=False))
    try:
        strict.advance(dt_c)
        refused = 1.0
    except ValueError as exc:
        refused = 0.0 if "exceeds the explicit stable limit" in str(exc) else 1.0
    records.append(
        Record(
            CASE,
            {"dt_s": dt_c, "limit_s": strict.stable_time_step()},
            "1 mm fracture: explicit refuses the coupling step",
            refused,
            0.0,
            0.0,
        )
    )
    exact = p0 * erfc(mesh.points[:, 0] / (2.0 * np.sqrt(diffusivity * t_end)))
    for name, scheme, tol_err in (
        ("explicit", Explicit(), 5e-3),
        ("backward Euler", BACKWARD_EULER, 5e-3),
        ("Crank-Nicolson", CRANK_NICOLSON, None),
    ):
        flow = make(scheme)
        substeps, low, high = 0, 0.0, 0.0
        with timed() as t:
            for _ in range(int(round(t_end / dt_c))):
                report = flow.advance(dt_c)
                substeps += report.substeps
                low, high = min(low, flow.pressure.min()), max(high, flow.pressure.max())
        err = float(np.max(np.abs(flow.pressure - exact)) / p0)
        params = {
            "scheme": name,
            "h_m": h,
            "diffusivity_m2_s": diffusivity,
            "dt_coupling_s": dt_c,
            "explicit_limit_s": flow.stable_time_step(),
            "substeps": substeps,
        }
        tol_mass = 1e-12 if name == "explicit" else 1e-10
        records += [
            Record(
                CASE,
                params,
                f"1 mm fracture, {name}: outside [0, p0] / p0"
                + (" (report: CN rings)" if name == "Crank-Nicolson" else ""),
                max(0.0, -low, high - p0) / p0,
                None if name == "Crank-Nicolson" else 1e-9,
                t["wall_s"],
            ),
            Record(
                CASE,
                params,
                f"1 mm fracture, {name}: relative mass balance error",
                report.balance.exchange_relative_error,
                tol_mass,
                t["wall_s"],
            ),
            Record(
                CASE,
                params,
                f"1 mm fracture, {name}: max error vs erfc / p0"
                + (" (report)" if tol_err is None else ""),
                err,
                tol_err,
                t["wall_s"],
            ),
        ]
    return records


def remesh_transfer(size: str) -> list[Record]:
    """Case 4: remeshing water in a square lattice whose diagonals flip."""
    h = 0.05
    n = 40 if size == "small" else 120
    rng = np.random.default_rng(11)
    pk = geometry.square_lattice(n, n, 0.5 * h)
    x0 = pk.position + rng.uniform(-1e-6, 1e-6, pk.position.shape) * h
    x1 = x0 + rng.uniform(-1e-3, 1e-3, x0.shape) * h
    old = geometry.delaunay_mesh(x0).moved(x1)
    new = geometry.delaunay_mesh(x1)
    eps = np.finfo(float).eps
    p0, porosity = 1e7, 0.1
    records = []
    with timed() as t:
        flow = DarcyFlow(old, WATER, permeability=1e-15, porosity=porosity, pressure=p0)
        before = flow.balance()
        report = flow.remesh(new, porosity * new.nodal_areas, permeability=1e-15)
        after = flow.balance()
    r = WATER.relative_density(flow.pressure)
    params = {
        "n_nodes": new.n_nodes,
        "changed_triangles": report.changed_triangles[0],
        "n_triangles": old.n_triangles,
        "overlapping_pairs": report.overlapping_pairs,
    }
    records.append(
        Record(
            CASE,
            params,
            "remesh, uniform 10 MPa: max |rho/rho0 - 1| / eps",
            float(np.max(np.abs(r / WATER.relative_density(p0) - 1)) / eps),
            128.0,
            t["wall_s"],
        )
    )
    records.append(
        Record(
            CASE,
            params,
            "remesh: |change of balance error| / (eps stored)",
            abs(after.error - before.error) / (eps * after.stored),
            64.0,
            t["wall_s"],
        )
    )
    naive = p0 + WATER.bulk_modulus * (1 + p0 / WATER.bulk_modulus) * (
        old.nodal_areas / new.nodal_areas - 1
    )
    records.append(
        Record(
            CASE,
            params,
            "remesh, keeping each node's mass instead: max |dp| [MPa] (report)",
            float(np.max(np.abs(naive - p0)) / 1e6),
            None,
            0.0,
        )
    )
    grad = 1e7  # [Pa/m]
    linear = p0 + grad * (x1[:, 0] - x1[:, 0].mean())
    flow = DarcyFlow(old, WATER, permeability=1e-15, porosity=porosity, pressure=linear)
    flow.remesh(new, porosity * new.nodal_areas, permeability=1e-15)
    inner = new.node_in_mesh & ~np.isin(np.arange(new.n_nodes), new.boundary_nodes)
    records.append(
        Record(
            CASE,
            params,
            "remesh, linear field: max |p - p_lin| / (grad h) inside (report)",
            float(np.max(np.abs(flow.pressure - linear)[inner]) / (grad * h)),
            None,
            0.0,
        )
    )
    return records


def run(size: str = "full") -> list[Record]:
    """Run the four hard cases."""
    return (
        fracture_contrast(size) + gas_borehole(size) + water_fracture(size) + remesh_transfer(size)
    )


if __name__ == "__main__":
    print(format_table(run("full")))
