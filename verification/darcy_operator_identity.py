"""Case ``darcy_operator_identity``: the vertex-centred flow operator against scikit-fem P1.

Setup. Four kinds of Delaunay meshes of particle centres: a regular triangular lattice; uniform
random points (long hull sides removed with ``max_side_factor = 3``); a polydisperse random
sequential-addition packing (radii in ``[r, 2r]``, ``max_side_factor = 2.5``); a jittered
triangular lattice with two circular holes removed (the hole-spanning triangles go by the
default criterion). The mobility is constant per triangle, log-uniform over eight decades
(1e-4 .. 1e4 m^2/(Pa s)), thickness 0.37 m.

Measured, row by row so that every node is held to its own scale (the mobility spans eight
decades): (1) ``max_a max_b |K_vc - K_fem|_ab / max_b |K_fem|_ab`` between
`fluid.FlowOperator.matrix` and `fluid.reference.p1_stiffness` (assembled by scikit-fem from the
weak form); (2) the matrix-free numba kernel `FlowOperator.outflow` on a random pressure against
``K_fem p``: ``max_a |Q_a - (K_fem p)_a| / (|K_fem| |p|)_a``. Tolerance 1e-12 each (docs/design.md,
fluid: the operator *is* the P1 stiffness).

Expected runtime: small about 2 s (about 600 nodes per mesh), full about 10 s (about 40 000).
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry
from particle_lattice.fluid import flow_operator
from particle_lattice.fluid.reference import p1_stiffness

from ._fluid import polydisperse_packing
from ._harness import Record, format_table, timed

CASE = "darcy_operator_identity"
TOLERANCE = 1e-12
THICKNESS = 0.37


def meshes(size: str):
    """The four test meshes as ``(name, TriangleMesh)``."""
    n = 25 if size == "small" else 200
    rng = np.random.default_rng(2024)
    out = [("triangular lattice", geometry.delaunay_mesh(geometry.triangular_lattice(n, n, 0.5)))]
    out.append(
        ("random points", geometry.delaunay_mesh(rng.random((n * n, 2)) * n, max_side_factor=3.0))
    )
    out.append(
        ("polydisperse packing", geometry.delaunay_mesh(polydisperse_packing(n * n, seed=7), 2.5))
    )
    pk = geometry.triangular_lattice(n, n, 0.5)
    jitter = jittered(pk, rng, 0.12)
    holes, _ = geometry.remove_in_circles(
        jitter, [[0.3 * n, 0.3 * n], [0.65 * n, 0.6 * n]], [0.12 * n, 0.08 * n]
    )
    out.append(("jittered lattice with holes", geometry.delaunay_mesh(holes)))
    return out


def jittered(pk, rng, amplitude):
    """The packing with centres moved by uniform noise of ``amplitude`` times the spacing."""
    d = 2.0 * pk.radius[:, None] * rng.uniform(-amplitude, amplitude, pk.position.shape)
    return geometry.Packing(pk.position + d, pk.radius)


def run(size: str = "full") -> list[Record]:
    """Run the case; one pair of records per mesh."""
    records = []
    rng = np.random.default_rng(11)
    for name, mesh in meshes(size):
        k = 10 ** rng.uniform(-4, 4, mesh.n_triangles)
        p = rng.normal(size=mesh.n_nodes)
        with timed() as t_fem:
            k_fem = p1_stiffness(mesh, k, thickness=THICKNESS)
        with timed() as t_vc:
            op = flow_operator(mesh, triangle_mobility=k, thickness=THICKNESS)
            k_vc = op.matrix()
        # row-scaled: every node is held to its own scale (mobilities span eight decades)
        row_scale = abs(k_fem).max(axis=1).toarray().ravel()
        used = row_scale > 0
        diff_rows = abs(k_vc - k_fem).max(axis=1).toarray().ravel()
        matrix_err = np.max(diff_rows[used] / row_scale[used])
        q_ref = k_fem @ p
        with timed() as t_kernel:
            q = op.outflow(p)
        q_scale = abs(k_fem) @ np.abs(p)
        apply_err = np.max(np.abs(q - q_ref)[used] / q_scale[used])
        params = {
            "mesh": name,
            "n_nodes": mesh.n_nodes,
            "n_triangles": mesh.n_triangles,
            "n_sides": mesh.n_sides,
            "mobility_range": [1e-4, 1e4],
            "thickness_m": THICKNESS,
            "negative_conductance_sides": int(np.sum(op.side_conductance < 0)),
            "wall_fem_s": t_fem["wall_s"],
            "wall_vc_s": t_vc["wall_s"],
        }
        records.append(
            Record(
                CASE,
                params,
                f"{name}: max_ij |K_vc-K_fem|/max_j |K_fem| (row)",
                float(matrix_err),
                TOLERANCE,
                t_fem["wall_s"] + t_vc["wall_s"],
            )
        )
        records.append(
            Record(
                CASE,
                params,
                f"{name}: kernel |Kp - K_fem p|/(|K_fem||p|)",
                float(apply_err),
                TOLERANCE,
                t_kernel["wall_s"],
            )
        )
    return records


if __name__ == "__main__":
    print(format_table(run("full")))
