"""Square lattices cut through the centres of their boundary rows and columns.

A lattice ends half a spacing beyond its outermost centres (the disks carry material there),
while the fluid mesh ends at the centres: a body built from a plain lattice is a little
larger, for the solid, than for the fluid, an O(h / L) mismatch. Cutting the lattice through
the centres of its boundary lines removes it: each disk on a cut line keeps half its mass and
inertia (a corner on two cuts a quarter), each bond along a cut line half its stiffness, as
the dual cells of the boundary nodes are already half cells. The discrete body is then exactly
the rectangle spanned by the centres, for the solid and for the fluid (a side on a symmetry
plane of a larger body, or a free surface, alike), and a uniform state is uniform to round-off.

The Delaunay triangulation of a square lattice is degenerate; `square_lattice_mesh` cuts every
square along the same diagonal, so every interior dual cell has the same area.
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid

SIDES = ("left", "right", "bottom", "top")


def square_lattice_mesh(nx: int, ny: int, position) -> geometry.TriangleMesh:
    """Triangles of a row-major ``nx x ny`` square lattice, every square cut along one diagonal."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return geometry.TriangleMesh.from_triangles(position, tri)


def cut_square_lattice(
    nx: int,
    ny: int,
    radius: float,
    thickness: float,
    density: float,
    bond: solid.BondClass,
    cuts=SIDES,
    **options,
):
    """A square lattice model cut through the centres of the boundary lines in ``cuts``.

    Returns ``(model, mesh, position, lines)``: the `solid.LatticeModel` (particles in row-major
    lattice order, `options` passed on), its consistent fluid mesh, the initial centres and a
    dict of boolean masks of the particles on each boundary line.
    """
    for c in cuts:
        if c not in SIDES:
            raise ValueError(f"cuts must be among {SIDES}, got {c!r}")
    pk = geometry.square_lattice(nx, ny, radius)
    x = pk.position
    tol = 0.1 * radius
    lines = {
        "left": x[:, 0] < x[:, 0].min() + tol,
        "right": x[:, 0] > x[:, 0].max() - tol,
        "bottom": x[:, 1] < x[:, 1].min() + tol,
        "top": x[:, 1] > x[:, 1].max() - tol,
    }
    pairs = geometry.find_bonds(pk)
    particles = solid.Particles.from_packing(pk, density, thickness)
    on_cut = np.zeros(pairs.shape[0], dtype=bool)
    for c in cuts:
        line = lines[c]
        particles.mass[line] *= 0.5
        particles.inertia[line] *= 0.5
        on_cut |= line[pairs[:, 0]] & line[pairs[:, 1]]
    half = solid.BondClass(
        0.5 * bond.normal_stiffness,
        0.5 * bond.shear_stiffness,
        0.5 * bond.rotational_stiffness,
        0.5 * bond.normal_viscosity,
        0.5 * bond.shear_viscosity,
        0.5 * bond.rotational_viscosity,
        0.5 * bond.tensile_force,
        0.5 * bond.cohesion_force,
        bond.friction_angle,
        bond.moment_factor,
    )
    model = solid.LatticeModel(
        particles,
        solid.Bonds.from_pairs(pairs, bond_class=on_cut.astype(np.int64)),
        solid.BondClassTable.from_classes([bond, half]),
        thickness=thickness,
        **options,
    )
    return model, square_lattice_mesh(nx, ny, x), x.copy(), lines
