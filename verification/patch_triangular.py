"""Patch test of the triangular lattice: homogeneous strain, direct solve and DR.

Uniaxial strain, biaxial strain and pure shear (``eps_xy = e``) are imposed on the outer ring of
an ``n x n`` triangular lattice of granite-like bonded disks (`verification._patch`: radius
0.01 m, thickness 0.02 m, ``Kn, Ks`` from E = 60 GPa, nu = 0.2 in plane stress, ``Kr = Ks``),
``u = eps x`` and ``theta = 0`` on the boundary, and solved statically twice: by a sparse direct
solve of the linearised lattice and by dynamic relaxation with the stepping kernel. Checked
against `solid.triangular_lattice_moduli`: the interior displacements are affine and the
homogenised interior stress equals ``C : eps`` (``c11, c12, c66``), both to 1e-8 relative.
See docs/verification_patch.md for the formulas, tolerances and measured figures.

Expected runtime (2-core machine, numba cache warm): small (20 x 20, both methods) about 2 s;
full (40 x 40, both methods) about 10 s.
"""

from __future__ import annotations

from ._harness import Record
from ._patch import print_records, regular_case

CASE = "patch_triangular"


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ("small" or "full") and return its records."""
    return regular_case(CASE, "triangular", size)


if __name__ == "__main__":
    print_records(run())
