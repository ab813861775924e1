"""Initial state of a scene: lattices, packings, bonds, regions, and their geometry.

``geometry`` owns everything that exists before the first time step: disk positions and radii
(`Packing`), regular and random packings, the bonded pairs, region selections (holes, boundary
strips), macro-particles (grains) and joint sets, periodic cells (`periodic`: cell matrix,
images, periodic lattices and pairs), and Delaunay/dual-cell geometry of particle centres.
It imports none of ``solid``, ``fluid`` or ``coupling``; it returns plain numpy
arrays and frozen dataclasses. Units SI.
"""

from .bonding import find_bonds, morton_order
from .grains import (
    INTER_GRAIN,
    INTRA_GRAIN,
    classify_bonds,
    drop_inter_grain_bonds,
    grain_solidity,
    grow_grains,
)
from .joints import (
    JointSet,
    assign_joint_class,
    bonds_crossing,
    joint_segments,
    remove_crossing_bonds,
    segments_intersect,
)
from .mesh import TriangleMesh, delaunay_mesh, flipped_to_delaunay
from .packing import Packing, square_lattice, triangular_lattice
from .periodic import (
    find_periodic_bonds,
    periodic_pairs,
    periodic_triangular_lattice,
    wrap_into_cell,
)
from .random_packing import RECOMMENDED_BOND_GAP, periodic_random_packing, random_packing
from .regions import (
    boundary_strip,
    capsule_axis,
    distance_to_segment,
    remove_in_capsules,
    remove_in_circles,
    select_annulus,
    select_box,
    select_circle,
)

__all__ = [
    "INTER_GRAIN",
    "INTRA_GRAIN",
    "JointSet",
    "Packing",
    "RECOMMENDED_BOND_GAP",
    "TriangleMesh",
    "assign_joint_class",
    "bonds_crossing",
    "boundary_strip",
    "capsule_axis",
    "classify_bonds",
    "delaunay_mesh",
    "distance_to_segment",
    "flipped_to_delaunay",
    "drop_inter_grain_bonds",
    "find_bonds",
    "find_periodic_bonds",
    "grain_solidity",
    "grow_grains",
    "joint_segments",
    "morton_order",
    "periodic_pairs",
    "periodic_random_packing",
    "periodic_triangular_lattice",
    "random_packing",
    "remove_crossing_bonds",
    "remove_in_capsules",
    "remove_in_circles",
    "segments_intersect",
    "select_annulus",
    "select_box",
    "select_circle",
    "square_lattice",
    "triangular_lattice",
    "wrap_into_cell",
]
