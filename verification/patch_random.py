"""Patch test of random packings: measured E and nu, spread over seeds, convergence with size.

The loadings of the regular patch tests (uniaxial strain, biaxial strain, pure shear
``eps_xy = e``) are imposed on a square random dense packing from `geometry.random_packing`
(radii uniform in ``[2/3, 4/3] x 0.01 m``, ratio 1:2, mean radius 0.01 m, thickness 0.02 m),
bonded with ``geometry.find_bonds(packing, geometry.RECOMMENDED_BOND_GAP)`` and the granite-like
springs of the regular cases (``Kn, Ks`` of a triangular lattice with E = 60 GPa, nu = 0.2 in
plane stress, ``Kr = Ks``; see `verification._patch`). Boundary: every particle whose centre
lies within ``2 r_max`` of the extreme centres of a side, ``u = eps x``, ``theta = 0``;
particles not connected through bonds to the boundary are removed. Solved by the sparse direct
solve of the linearised packing. The homogenised stress is the Love-Weber cell average over the
interior particles (centres at least ``2 r_max + 2 r_mean`` from the extreme centres, cells from
the Voronoi diagram of the centres). From it, the effective 2D stiffness::

    uniaxial  eps_xx = e:          c11 = sigma_xx / e,  c21 = sigma_yy / e
    biaxial   eps_xx = eps_yy = e: c22 = sigma_yy / e - c21,  c12' = sigma_xx / e - c11
    pure shear eps_xy = e:         c66 = (sigma_xy + sigma_yx) / (4 e)

and, reading the sample as isotropic with ``C11 = (c11 + c22)/2``, ``C12 = (c21 + c12')/2``,
Young's modulus and Poisson's ratio in plane stress (``E = (C11^2 - C12^2)/C11``,
``nu = C12/C11``) and in plane strain (``nu = C12/(C11 + C12)``,
``E = (C11 - C12)(C11 + 2 C12)/(C11 + C12)``), the same formulas as
`solid.continuum.LatticeModuli`. Reported (no pass/fail): their mean and standard deviation over
5 seeds at 3 sample sizes, the isotropy index ``2 c66 / (C11 - C12)`` (1 for an isotropic
sample), the interior mean coordination, and the regular-lattice closed forms with the same
``Kn, Ks`` (`solid.triangular_lattice_moduli`, `solid.square_lattice_moduli`).

Expected runtime (2-core machine, numba cache warm): small (boxes of 12, 16, 24 mean diameters,
5 seeds each, 130-580 particles) about 5 s; full (20, 40, 80 mean diameters, 390-6600 particles)
about 22 s.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, Voronoi

from particle_lattice import geometry, solid

from ._harness import Record
from ._patch import (
    DIRECT_STRAIN,
    LOADINGS,
    RADIUS,
    THICKNESS,
    bond_class,
    coordination,
    direct_solve,
    linear_model,
    micro_parameters,
    print_records,
    strain_tensor,
)

CASE = "patch_random"

RADIUS_MIN = 2.0 * RADIUS / 3.0  # [m]
RADIUS_MAX = 4.0 * RADIUS / 3.0  # [m]; mean radius RADIUS = 0.01 m
SEEDS = (0, 1, 2, 3, 4)
# Side of the square box in mean diameters (2 RADIUS).
SIZES = {"small": (12, 16, 24), "full": (20, 40, 80)}
BOUNDARY_WIDTH = 2.0 * RADIUS_MAX  # held strip, measured from the extreme centres [m]
INTERIOR_MARGIN = 2.0 * RADIUS  # extra margin (one mean diameter) between held strip and region [m]

QUANTITIES = (
    ("young_plane_stress", "E plane stress [Pa]"),
    ("poisson_plane_stress", "nu plane stress [-]"),
    ("young_plane_strain", "E plane strain [Pa]"),
    ("poisson_plane_strain", "nu plane strain [-]"),
)


def young_poisson(c11: float, c12: float) -> dict:
    """E [Pa] and nu [-] of an isotropic 2D stiffness in both readings (`LatticeModuli` forms)."""
    return {
        "young_plane_stress": (c11 - c12) * (c11 + c12) / c11,
        "poisson_plane_stress": c12 / c11,
        "young_plane_strain": (c11 - c12) * (c11 + 2.0 * c12) / (c11 + c12),
        "poisson_plane_strain": c12 / (c11 + c12),
    }


def voronoi_areas(positions: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Areas [m^2] of the Voronoi cells of the points ``index`` (which must be bounded)."""
    vor = Voronoi(positions)
    areas = np.empty(index.size)
    for k, p in enumerate(index):
        region = vor.regions[vor.point_region[p]]
        if not region or -1 in region:
            raise ValueError(f"Voronoi cell of particle {p} is unbounded (not interior)")
        areas[k] = ConvexHull(vor.vertices[region]).volume
    return areas


def connected_to(n: int, pairs: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Boolean mask of the particles connected through bonds to any particle in ``seeds``."""
    graph = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return np.isin(label, np.unique(label[seeds]))


def boundary_mask(packing: geometry.Packing, width: float) -> np.ndarray:
    """Particles within ``width`` [m] of the extreme centres of any side."""
    mask = np.zeros(packing.n, dtype=bool)
    for side in ("left", "right", "bottom", "top"):
        mask[geometry.boundary_strip(packing, side, width)] = True
    return mask


def measure_sample(side_diameters: int, seed: int, micro, bc) -> dict:
    """Build, bond and solve one random sample; return its stiffness, E, nu and statistics."""
    side = side_diameters * 2.0 * RADIUS
    packing = geometry.random_packing(side, side, RADIUS_MIN, RADIUS_MAX, seed=seed)
    pairs = geometry.find_bonds(packing, geometry.RECOMMENDED_BOND_GAP)
    held = boundary_mask(packing, BOUNDARY_WIDTH)
    keep = connected_to(packing.n, pairs, np.flatnonzero(held))
    removed = int(packing.n - keep.sum())
    packing = packing.subset(keep)
    held = held[keep]
    system = linear_model(
        packing, bc, micro.particle_density, THICKNESS, geometry.RECOMMENDED_BOND_GAP
    )
    p, b = system.particles, system.bonds
    xmin, xmax, ymin, ymax = packing.bounds()
    m = BOUNDARY_WIDTH + INTERIOR_MARGIN
    region_index = geometry.select_box(p.position, xmin + m, xmax - m, ymin + m, ymax - m)
    region = np.zeros(p.n, dtype=bool)
    region[region_index] = True
    area = float(voronoi_areas(p.position, region_index).sum())
    boundary = np.flatnonzero(held)
    sigma = {}
    for loading in LOADINGS:
        eps = strain_tensor(loading, DIRECT_STRAIN)
        _, force, residual = direct_solve(system, boundary, eps)
        if residual > 1e-8:
            raise RuntimeError(f"direct solve residual {residual:.3e} (seed {seed}, {loading})")
        sigma[loading] = (
            solid.homogenised_stress(system, region, area, THICKNESS, force=force) / DIRECT_STRAIN
        )
    c11 = sigma["uniaxial"][0, 0]
    c21 = sigma["uniaxial"][1, 1]
    c12b = sigma["biaxial"][0, 0] - c11
    c22 = sigma["biaxial"][1, 1] - c21
    c66 = 0.25 * (sigma["pure_shear"][0, 1] + sigma["pure_shear"][1, 0])
    c11_iso = 0.5 * (c11 + c22)
    c12_iso = 0.5 * (c21 + c12b)
    coord = coordination(p.n, b.i, b.j)
    out = young_poisson(c11_iso, c12_iso)
    out.update(
        particles=p.n, bonds=b.n, removed_unconnected=removed,
        interior_particles=int(region_index.size),
        interior_coordination=float(coord[region_index].mean()),
        c11=c11, c22=c22, c12=c12_iso, c66=c66,
        isotropy=2.0 * c66 / (c11_iso - c12_iso),
    )  # fmt: skip
    return out


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ("small" or "full") and return its report-only records."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {tuple(SIZES)}, got {size!r}")
    micro = micro_parameters()
    bc = bond_class(micro)
    base = {
        "radius_min_m": RADIUS_MIN, "radius_max_m": RADIUS_MAX, "thickness_m": THICKNESS,
        "kn": micro.kn, "ks": micro.ks, "kr": micro.kr,
        "bond_gap_tolerance": geometry.RECOMMENDED_BOND_GAP, "seeds": list(SEEDS),
        "strain": DIRECT_STRAIN, "method": "direct",
        "boundary": f"centres within {BOUNDARY_WIDTH:g} m of a side: u = eps x, theta = 0",
        "interior_margin_m": BOUNDARY_WIDTH + INTERIOR_MARGIN,
    }  # fmt: skip
    records = []
    for lattice, moduli_of in (
        ("triangular", solid.triangular_lattice_moduli),
        ("square", solid.square_lattice_moduli),
    ):
        moduli = moduli_of(micro.kn, micro.ks, micro.kr, RADIUS, THICKNESS,
                           micro.particle_density)  # fmt: skip
        for key, label in QUANTITIES:
            records.append(Record(
                CASE, dict(base, lattice=lattice, source="closed form"),
                f"{lattice} lattice formula: {label}", float(getattr(moduli, key)), None, 0.0,
            ))  # fmt: skip
    for side in SIZES[size]:
        t0 = time.perf_counter()
        samples = [measure_sample(side, seed, micro, bc) for seed in SEEDS]
        wall = time.perf_counter() - t0
        params = dict(
            base, box_mean_diameters=side, box_side_m=side * 2.0 * RADIUS,
            particles=[s["particles"] for s in samples],
            interior_particles=[s["interior_particles"] for s in samples],
            removed_unconnected=[s["removed_unconnected"] for s in samples],
        )  # fmt: skip
        for key, label in (*QUANTITIES, ("isotropy", "2 c66/(C11-C12) [-]"),
                           ("interior_coordination", "interior coordination [-]")):  # fmt: skip
            values = np.array([s[key] for s in samples])
            p = dict(params, quantity=key, values=values.tolist(),
                     mean=float(values.mean()), std=float(values.std(ddof=1)))  # fmt: skip
            records.append(Record(CASE, p, f"L={side}d: {label} mean", p["mean"], None, wall))
            if key in dict(QUANTITIES):
                records.append(Record(CASE, p, f"L={side}d: {label} std", p["std"], None, wall))
    return records


if __name__ == "__main__":
    print_records(run())
