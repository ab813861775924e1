"""Initial state of a scene: lattices, packings, bonds, regions, and their geometry.

``geometry`` owns everything that exists before the first time step: disk positions and radii
(`Packing`), regular and random packings, the bonded pairs, region selections (holes, boundary
strips), and Delaunay/dual-cell geometry of particle centres. It imports none of ``solid``,
``fluid`` or ``coupling``; it returns plain numpy arrays and frozen dataclasses. Units SI.
"""

from geometry.bonding import find_bonds, morton_order
from geometry.mesh import TriangleMesh, delaunay_mesh
from geometry.packing import Packing, square_lattice, triangular_lattice
from geometry.regions import (
    boundary_strip,
    remove_in_circles,
    select_annulus,
    select_box,
    select_circle,
)

__all__ = [
    "Packing",
    "TriangleMesh",
    "boundary_strip",
    "delaunay_mesh",
    "find_bonds",
    "morton_order",
    "remove_in_circles",
    "select_annulus",
    "select_box",
    "select_circle",
    "square_lattice",
    "triangular_lattice",
]
