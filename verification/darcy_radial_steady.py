"""Case ``darcy_radial_steady``: steady radial flow between two radii (log solution).

Setup. Particle centres of a triangular lattice (uniform spacing ``h``, lattice offset by
``(0.31 h, 0.17 h)`` from the centre) kept in the annulus ``R0 <= r <= R1`` with ``R0 = 0.2 m``,
``R1 = 1 m``; the triangles across the borehole go by the default removal criterion. The nodes
with ``r < R0 + h`` (borehole wall) and ``r > R1 - h`` (outer ring) get the exact pressure
``p(r) = dp ln(r / R1) / ln(R0 / R1)`` with ``dp = 1 MPa``; mobility ``K = 1e-9 m^2/(Pa s)``,
thickness 1 m. Solved by `fluid.steady_pressure`.

Measured, at ``h = 0.1, 0.05, 0.025, 0.0125`` m (small) or ``0.05 .. 0.003125`` m, five
spacings (full):

- the relative L2 error of the P1 pressure field ``||p_h - p|| / ||p||`` (degree-4 quadrature
  per triangle; tolerance 1e-3 at the finest ``h``) and its observed order against ``h``
  (least-squares slope; expected 2, pass if within 0.2);
- the nodal RMS error over the free nodes (report: on the regular lattice the nodal values of
  a harmonic field are superconvergent, the observed order is reported as measured);
- the borehole inflow, the net outflow of the prescribed wall nodes, against the exact
  ``2 pi K t dp / ln(R1 / R0)`` (relative error and order, report);
- the same problem by `fluid.reference.p1_steady` (scikit-fem) on the two coarsest meshes: max
  difference over ``dp`` (tolerance 1e-10).

PNG (full only): ``verification/output/darcy_radial_steady.png``, errors against ``h``.

Expected runtime: small about 3 s, full about 30 s.
"""

from __future__ import annotations

import os

import numpy as np

from particle_lattice import geometry
from particle_lattice.fluid import PressureBC, flow_operator, steady_pressure
from particle_lattice.fluid.reference import p1_steady

from ._fluid import OUTPUT_DIR, observed_order, p1_l2_error
from ._harness import Record, format_table, timed

CASE = "darcy_radial_steady"
R0, R1 = 0.2, 1.0
DP = 1.0e6  # [Pa]
MOBILITY = 1.0e-9  # [m^2/(Pa s)]
THICKNESS = 1.0  # [m]


def exact(r):
    """Exact pressure at radius ``r`` [Pa]."""
    return DP * np.log(r / R1) / np.log(R0 / R1)


def annulus_mesh(h: float):
    """Triangular-lattice centres in the annulus and their mesh, plus the boundary node sets."""
    n = int(np.ceil(2 * R1 / h)) + 4
    rows = int(np.ceil(2 * R1 / (np.sqrt(3) * 0.5 * h))) + 4
    origin = (-R1 - 2 * h + 0.31 * h, -R1 - 2 * h + 0.17 * h)
    pk = geometry.triangular_lattice(n, rows, 0.5 * h, origin=origin)
    r = np.linalg.norm(pk.position, axis=1)
    pk = pk.subset((r >= R0) & (r <= R1))
    pk = pk.subset(geometry.morton_order(pk.position))
    mesh = geometry.delaunay_mesh(pk)
    r = np.linalg.norm(mesh.points, axis=1)
    inner = np.flatnonzero(r < R0 + h)
    outer = np.flatnonzero(r > R1 - h)
    return mesh, inner, outer


def solve(h: float):
    """Vertex-centred steady solution on the annulus of spacing ``h``."""
    mesh, inner, outer = annulus_mesh(h)
    r = np.linalg.norm(mesh.points, axis=1)
    op = flow_operator(mesh, side_mobility=MOBILITY, thickness=THICKNESS)
    nodes = np.concatenate([inner, outer])
    p = steady_pressure(op, [PressureBC(nodes, exact(r[nodes]))])
    return mesh, op, p, inner, outer


def run(size: str = "full") -> list[Record]:
    """Run the case: convergence in ``h`` and the scikit-fem cross-check."""
    spacings = [0.1, 0.05, 0.025, 0.0125]
    if size == "full":
        spacings = [0.05, 0.025, 0.0125, 0.00625, 0.003125]
    rows = []
    records = []
    q_exact = 2 * np.pi * MOBILITY * THICKNESS * DP / np.log(R1 / R0)
    for k, h in enumerate(spacings):
        with timed() as t:
            mesh, op, p, inner, outer = solve(h)
        r = np.linalg.norm(mesh.points, axis=1)
        l2, norm = p1_l2_error(mesh, p, lambda x, y: exact(np.sqrt(x * x + y * y)))
        fixed = np.zeros(mesh.n_nodes, dtype=bool)
        fixed[inner] = fixed[outer] = True
        nodal = np.sqrt(np.mean((p[~fixed] - exact(r[~fixed])) ** 2)) / DP
        q_bore = float(np.sum(op.outflow(p)[inner]))  # net outflow of the wall nodes = inflow
        rows.append(
            dict(
                h=h,
                n=mesh.n_nodes,
                l2=l2 / norm,
                nodal=nodal,
                flow=abs(q_bore / q_exact - 1),
                wall=t["wall_s"],
            )
        )
        if k < 2:
            nodes = np.concatenate([inner, outer])
            order = np.argsort(nodes)
            with timed() as t_ref:
                ref = p1_steady(
                    mesh, MOBILITY, nodes[order], exact(r[nodes[order]]), thickness=THICKNESS
                )
            diff = float(np.max(np.abs(ref - p)) / DP)
            records.append(
                Record(
                    CASE,
                    {"h_m": h, "n_nodes": mesh.n_nodes},
                    "vertex-centred vs scikit-fem P1 steady, max/dp",
                    diff,
                    1e-10,
                    t_ref["wall_s"],
                )
            )
    hs = [row["h"] for row in rows]
    params = {
        "R0_m": R0,
        "R1_m": R1,
        "dp_Pa": DP,
        "mobility": MOBILITY,
        "table": [{k: (float(v) if k != "n" else int(v)) for k, v in row.items()} for row in rows],
    }
    wall = sum(row["wall"] for row in rows)
    order_l2 = observed_order(hs, [row["l2"] for row in rows])
    order_nodal = observed_order(hs, [row["nodal"] for row in rows])
    order_flow = observed_order(hs, [row["flow"] for row in rows])
    records += [
        Record(
            CASE,
            params,
            f"|order - 2| of the P1 L2 error (order {order_l2:.3f})",
            abs(order_l2 - 2.0),
            0.2,
            wall,
        ),
        Record(
            CASE,
            params,
            f"relative L2 error at h = {hs[-1]:g} m",
            rows[-1]["l2"],
            1e-3,
            rows[-1]["wall"],
        ),
        Record(
            CASE, params, "observed order of the nodal RMS error (report)", order_nodal, None, wall
        ),
        Record(
            CASE,
            params,
            "observed order of the borehole flow error (report)",
            order_flow,
            None,
            wall,
        ),
        Record(
            CASE,
            params,
            f"borehole flow rel. error at h = {hs[-1]:g} m (report)",
            rows[-1]["flow"],
            None,
            rows[-1]["wall"],
        ),
    ]
    print_table(rows, order_l2, order_nodal, order_flow)
    if size == "full":
        _plot(rows)
    return records


def print_table(rows, order_l2, order_nodal, order_flow):
    """Print the convergence table."""
    print(f"{'h [m]':>10} {'nodes':>8} {'L2 rel':>10} {'nodal RMS':>10} {'flow rel':>10} {'s':>6}")
    for row in rows:
        print(
            f"{row['h']:>10.5g} {row['n']:>8d} {row['l2']:>10.3e} {row['nodal']:>10.3e} "
            f"{row['flow']:>10.3e} {row['wall']:>6.2f}"
        )
    print(f"observed orders: L2 {order_l2:.3f}, nodal {order_nodal:.3f}, flow {order_flow:.3f}")


def _plot(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(OUTPUT_DIR, exist_ok=True)
    h = np.array([row["h"] for row in rows])
    fig, ax = plt.subplots(figsize=(5, 4))
    for key, label in (
        ("l2", "L2 error / ||p||"),
        ("nodal", "nodal RMS / dp"),
        ("flow", "borehole flow rel. error"),
    ):
        ax.loglog(h, [row[key] for row in rows], "o-", label=label)
    ax.loglog(h, rows[0]["l2"] * (h / h[0]) ** 2, "k--", label="slope 2")
    ax.set_xlabel("spacing h [m]")
    ax.set_ylabel("error")
    ax.set_title("Steady radial Darcy flow, triangular lattice")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(OUTPUT_DIR, "darcy_radial_steady.png"), dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    print(format_table(run("full")))
