"""Case ``darcy_stability``: the explicit scheme at and around its predicted stable step.

Setup. Three meshes of particle centres (12 x 12 small, 40 x 40 full): a square lattice, a
triangular lattice and a polydisperse random packing; liquid ``B = 2 GPa``, ``k = 1e-12 m^2``,
``mu = 1e-3 Pa s``, porosity 0.2, no-flow everywhere, a random initial pressure (every mode
present). Two predictions of the stable step from `DarcyFlow.stable_time_step`: the per-node
Gershgorin bound (the default, ``min V / (B sum |C|)``) and the Lanczos estimate
(``method="spectral"``). The exact limit is ``2 / lambda_max`` of ``S^-1/2 K S^-1/2`` by a
dense eigen-decomposition (``S = V / B``).

Measured:

1. The threshold: the smallest step at which ``N`` explicit steps (N = 600 small, 3000 full)
   grow the pressure spread ``max |p - mean|``, by bisection to 0.5 % (0.1 % full), run
   through `DarcyFlow.advance` with ``Explicit(check_limit=False)``. It must be within 10 % of
   the spectral prediction, which must match the exact limit to 1e-6. The Gershgorin bound
   must be conservative (Gershgorin / threshold <= 1); its ratio is reported: it is not within
   10 % on these meshes (0.75 on the triangular lattice, whose top mode is not a
   checkerboard; about 0.6-0.7 on the square lattice, whose one-third nodal volumes vary
   with qhull's choice of diagonals, and on the packing).
2. Runs at 0.95 and 1.05 of the spectral prediction: bounded (spread ratio <= 1), growing
   (>= 1e3); at 0.95 of the Gershgorin prediction: bounded.
3. ``Explicit(subcycle=False)`` refuses a step of 1.05 x the prediction with a ValueError
   naming both steps; the default sub-cycles it and stays bounded.

Expected runtime: small about 4 s, full about 60 s.
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry
from particle_lattice.fluid import DarcyFlow, Explicit, Liquid

from ._fluid import polydisperse_packing
from ._harness import Record, format_table, timed

CASE = "darcy_stability"
FLUID = Liquid(bulk_modulus=2.0e9, viscosity=1.0e-3)
PERMEABILITY = 1e-12
POROSITY = 0.2


def meshes(size: str):
    """``(name, mesh)`` of the three test meshes."""
    n = 12 if size == "small" else 40
    return [
        ("square lattice", geometry.delaunay_mesh(geometry.square_lattice(n, n, 0.005))),
        ("triangular lattice", geometry.delaunay_mesh(geometry.triangular_lattice(n, n, 0.005))),
        (
            "polydisperse packing",
            geometry.delaunay_mesh(_scaled(polydisperse_packing(n * n, 3)), 2.5),
        ),
    ]


def _scaled(pk):
    return geometry.Packing(pk.position * 0.01, pk.radius * 0.01)


def _flow(mesh, p0, scheme):
    return DarcyFlow(
        mesh, FLUID, permeability=PERMEABILITY, porosity=POROSITY, pressure=p0, scheme=scheme
    )


def exact_limit(mesh) -> float:
    """``2 / lambda_max(S^-1/2 K S^-1/2)`` over the free nodes, dense eigenvalues [s]."""
    flow = _flow(mesh, 0.0, Explicit())
    f = flow.free_nodes
    k = flow.operator.matrix().toarray()[np.ix_(f, f)]
    s = 1.0 / np.sqrt(flow.pore_volume[f] / FLUID.bulk_modulus)
    return 2.0 / float(np.linalg.eigvalsh(s[:, None] * k * s[None, :]).max())


def growth(mesh, p0, dt, n_steps) -> float:
    """Spread ``max |p - mean|`` after ``n_steps`` explicit steps of ``dt`` over the initial."""
    flow = _flow(mesh, p0, Explicit(check_limit=False))
    for _ in range(n_steps):
        flow.advance(dt)
        spread = np.max(np.abs(flow.pressure - flow.pressure.mean()))
        if not np.isfinite(spread) or spread > 1e12 * np.ptp(p0):
            return np.inf
    return float(spread / np.max(np.abs(p0 - p0.mean())))


def threshold(mesh, p0, guess, n_steps, width) -> float:
    """Smallest growing step by bisection to relative ``width`` [s]."""
    lo, hi = 0.5 * guess, 2.0 * guess
    while growth(mesh, p0, hi, n_steps) <= 1.0:
        lo, hi = hi, 2.0 * hi
    while growth(mesh, p0, lo, n_steps) > 1.0:
        lo *= 0.5
    while hi - lo > width * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if growth(mesh, p0, mid, n_steps) > 1.0 else (mid, hi)
    return 0.5 * (lo + hi)


def run(size: str = "full") -> list[Record]:
    """Run the case on the three meshes."""
    n_steps = 600 if size == "small" else 3000
    width = 5e-3 if size == "small" else 1e-3
    records = []
    rng = np.random.default_rng(5)
    for name, mesh in meshes(size):
        p0 = rng.normal(size=mesh.n_nodes) * 1e5
        with timed() as t:
            flow = _flow(mesh, p0, Explicit())
            gershgorin = flow.stable_time_step()
            spectral = flow.stable_time_step("spectral")
            exact = exact_limit(mesh)
            measured = threshold(mesh, p0, spectral, n_steps, width)
        params = {
            "mesh": name,
            "n_nodes": mesh.n_nodes,
            "steps": n_steps,
            "gershgorin_s": gershgorin,
            "spectral_s": spectral,
            "exact_s": exact,
            "measured_s": measured,
            "bisection_width": width,
        }
        records += [
            Record(
                CASE,
                params,
                f"{name}: |spectral / exact - 1|",
                abs(spectral / exact - 1),
                1e-6,
                t["wall_s"],
            ),
            Record(
                CASE,
                params,
                f"{name}: |measured / spectral - 1|",
                abs(measured / spectral - 1),
                0.1,
                t["wall_s"],
            ),
            Record(
                CASE,
                params,
                f"{name}: Gershgorin / measured (<= 1)",
                gershgorin / measured,
                1.0,
                t["wall_s"],
            ),
        ]
        for factor, reference, ref_name, bounded in (
            (0.95, spectral, "spectral", True),
            (1.05, spectral, "spectral", False),
            (0.95, gershgorin, "Gershgorin", True),
        ):
            with timed() as t:
                g = growth(mesh, p0, factor * reference, n_steps)
            label = f"{name}: {factor:g} x {ref_name}, spread growth"
            if bounded:
                records.append(
                    Record(
                        CASE, {**params, "factor": factor}, label + " (<= 1)", g, 1.0, t["wall_s"]
                    )
                )
            else:
                records.append(
                    Record(
                        CASE,
                        {**params, "factor": factor},
                        label + " (>= 1e3)",
                        1.0 / g,
                        1e-3,
                        t["wall_s"],
                    )
                )
    # refusal and sub-cycling
    name, mesh = meshes(size)[0]
    p0 = rng.normal(size=mesh.n_nodes) * 1e5
    strict = _flow(mesh, p0, Explicit(subcycle=False))
    limit = 0.9 * strict.stable_time_step()
    with timed() as t:
        try:
            strict.advance(1.05 * limit)
            refused = 1.0
        except ValueError as exc:
            msg = str(exc)
            refused = 0.0 if (f"{1.05 * limit:.6g}" in msg and f"{limit:.6g}" in msg) else 1.0
    records.append(
        Record(
            CASE,
            {"mesh": name},
            "subcycle=False refuses 1.05 x limit, names both",
            refused,
            0.0,
            t["wall_s"],
        )
    )
    flow = _flow(mesh, p0, Explicit())
    with timed() as t:
        report = flow.advance(1.05 * limit * 200)
    spread = np.max(np.abs(flow.pressure - flow.pressure.mean())) / np.max(np.abs(p0 - p0.mean()))
    records.append(
        Record(
            CASE,
            {"mesh": name, "substeps": report.substeps},
            "sub-cycled 210 x limit: spread growth (<= 1)",
            float(spread),
            1.0,
            t["wall_s"],
        )
    )
    return records


if __name__ == "__main__":
    print(format_table(run("full")))
