"""Periodic cells: closed-form moduli of a periodic lattice, random packings without walls.

Three parts, all on the granite-like springs of the patch tests (`verification._patch`:
``Kn, Ks`` of a triangular lattice with E = 60 GPa, nu = 0.2 in plane stress, ``Kr = Ks``,
radius 0.01 m, thickness 0.02 m):

1. *Periodic triangular lattice* (`geometry.periodic_triangular_lattice`, 12 x 12): the cell
   is driven by a velocity gradient to a strain of 1e-12 (uniaxial strain along x and y,
   pure shear ``eps_xy = e``) and `LatticeModel.cell_stress` per strain is the stiffness;
   ``c11, c12, c66`` against `solid.triangular_lattice_moduli`, tolerance 1e-10 relative (the
   geometric non-linearity is of the order of the strain).
2. *Random packings* (`geometry.random_packing.periodic_random_packing`, radii uniform in
   ``[2/3, 4/3] x 0.01 m``, bonded with ``RECOMMENDED_BOND_GAP``): each loading of the patch
   tests (uniaxial, biaxial strain, pure shear) at a strain of 1e-5, reached in 200 steps and
   relaxed (local damping 0.7, ``L = 0``) until the stress changes by less than 1e-9 of itself
   per 250 steps; the effective 2D stiffness, E and nu (plane stress and plane strain) as in
   `verification.patch_random`, mean and standard deviation over seeds, per cell size. The
   walled patch (`verification.patch_random.measure_sample`, boundary ring held at
   ``u = eps x``) is measured on the same sizes and seeds for comparison (the patch averages
   over its interior, the cell over everything). The mean coordination (all disks of the
   cell, the interior disks of the patch) is reported with them. Report only; the measured
   convergence is in docs/periodic.md.
3. *Strength* of one random cell (16 mean diameters, 12 at the small size; seed 0) with
   breakable bonds (tensile force ``f_T = 1e-4 Kn 2 r_mean``, cohesion ``2 f_T``, friction
   30 deg) and contacts:
   `solid.strain_test` in uniaxial stress along x, ``sigma_yy`` held at zero by the servo on
   the cell, in tension and in compression, at a strain of 4e-8 per step (small) or at 1e-8
   and 5e-9 per step (full: the quasi-static check; at 2e-8 the compression peak was 3 %
   above the half rate's); the peak stress and the strain at the peak. Report only.

Expected runtime (2-core machine, numba cache warm): small (cells of 8 and 12 mean
diameters, 2 seeds, with the walled patch at the same sizes; the strength paths) about
10 s; full (10, 20, 40, 80 mean diameters, 5 seeds) about 3 minutes (3 min 14 s on 2026-12-17,
quiet: 75 s for the five periodic cells of 80 diameters, 30 s for their walled patches, 53 s
for the strength paths).
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from particle_lattice import geometry, solid
from particle_lattice.geometry.periodic import periodic_triangular_lattice
from particle_lattice.geometry.random_packing import periodic_random_packing

from ._harness import Record
from ._patch import LOADINGS, RADIUS, THICKNESS, bond_class, micro_parameters, print_records
from .patch_random import QUANTITIES, RADIUS_MAX, RADIUS_MIN, measure_sample, young_poisson

CASE = "periodic_cell"

SIZES = {"small": ((8, 12), (0, 1)), "full": ((10, 20, 40, 80), (0, 1, 2, 3, 4))}
LATTICE_N = 12  # disks per row and rows of the periodic lattice
LATTICE_STRAIN = 1e-12
LATTICE_TOLERANCE = 1e-10
STRAIN = 1e-5  # strain of the random-packing loadings [-]
RAMP_STEPS = 200
RELAX_CHUNK = 250
RELAX_TOLERANCE = 1e-9  # relative stress change per chunk that ends the relaxation
DAMPING = 0.7
STRENGTH_SIDE = {"small": 12, "full": 16}  # mean diameters
# (strain per step, final tensile strain, final compressive strain) [-]; full runs repeat the
# test at half the rate (the quasi-static check)
STRENGTH_PATH = {"small": ((4e-8,), 2e-4, 1e-3), "full": ((1e-8, 5e-9), 4e-4, 3e-3)}
SERVO_STIFFNESS = 3e10  # [Pa], about c11 of the random packings


def lattice_stiffness(micro) -> tuple[dict, float]:
    """``c11, c12, c66`` [Pa] of the periodic lattice (several estimates each) and wall [s]."""
    bc = bond_class(micro)
    packing, cell = periodic_triangular_lattice(LATTICE_N, LATTICE_N, RADIUS)
    t0 = time.perf_counter()
    sigma = {}
    for name, strain in (
        ("xx", [[1.0, 0.0], [0.0, 0.0]]),
        ("yy", [[0.0, 0.0], [0.0, 1.0]]),
        ("xy", [[0.0, 1.0], [1.0, 0.0]]),
    ):
        model = solid.LatticeModel.from_periodic_packing(
            packing, cell, bc, micro.particle_density, THICKNESS
        )
        steps = 4
        model.set_velocity_gradient(LATTICE_STRAIN * np.array(strain) / (steps * model.time_step))
        model.step(steps)
        sigma[name] = model.cell_stress() / LATTICE_STRAIN
    out = {
        "c11": [sigma["xx"][0, 0], sigma["yy"][1, 1]],
        "c12": [sigma["xx"][1, 1], sigma["yy"][0, 0]],
        "c66": [0.5 * sigma["xy"][0, 1], 0.5 * sigma["xy"][1, 0]],
    }
    return out, time.perf_counter() - t0


def relaxed_stress(model, strain: np.ndarray) -> tuple[np.ndarray, int]:
    """Drive the cell to ``strain`` (2, 2) and relax it; (stress [Pa], steps of relaxation)."""
    model.set_velocity_gradient(strain / (RAMP_STEPS * model.time_step))
    model.step(RAMP_STEPS)
    model.set_velocity_gradient(np.zeros((2, 2)))
    previous = model.cell_stress()
    steps = 0
    for _ in range(400):
        model.step(RELAX_CHUNK)
        steps += RELAX_CHUNK
        sigma = model.cell_stress()
        change = np.abs(sigma - previous).max() / np.abs(sigma).max()
        previous = sigma
        if change < RELAX_TOLERANCE:
            break
    return previous, steps


def measure_cell(side_diameters: int, seed: int, micro, bc) -> dict:
    """One periodic random cell: its stiffness, E and nu and statistics."""
    side = side_diameters * 2.0 * RADIUS
    packing, cell = periodic_random_packing(side, side, RADIUS_MIN, RADIUS_MAX, seed=seed)
    sigma = {}
    relax = []
    for loading in LOADINGS:
        model = solid.LatticeModel.from_periodic_packing(
            packing, cell, bc, micro.particle_density, THICKNESS,
            gap_tolerance=geometry.RECOMMENDED_BOND_GAP, local_damping=DAMPING,
        )  # fmt: skip
        stress, steps = relaxed_stress(model, STRAIN * LOADINGS[loading])
        sigma[loading] = stress / STRAIN
        relax.append(steps)
    c11 = sigma["uniaxial"][0, 0]
    c21 = sigma["uniaxial"][1, 1]
    c12b = sigma["biaxial"][0, 0] - c11
    c22 = sigma["biaxial"][1, 1] - c21
    c66 = 0.25 * (sigma["pure_shear"][0, 1] + sigma["pure_shear"][1, 0])
    c11_iso = 0.5 * (c11 + c22)
    c12_iso = 0.5 * (c21 + c12b)
    degree = np.bincount(np.concatenate([model.bonds.i, model.bonds.j]), minlength=packing.n)
    out = young_poisson(c11_iso, c12_iso)
    out.update(
        particles=packing.n, bonds=model.bonds.n, coordination=float(degree.mean()),
        c11=c11, c22=c22, c12=c12_iso, c66=c66, isotropy=2.0 * c66 / (c11_iso - c12_iso),
        relax_steps=max(relax),
    )  # fmt: skip
    return out


def strength(micro, size: str) -> list[tuple[str, float, dict]]:
    """Peaks of one breakable random cell in uniaxial stress (tension, compression)."""
    side = STRENGTH_SIDE[size] * 2.0 * RADIUS
    packing, cell = periodic_random_packing(side, side, RADIUS_MIN, RADIUS_MAX, seed=0)
    f_t = 1e-4 * micro.kn * 2.0 * RADIUS
    bc = solid.BondClass(
        micro.kn, micro.ks, micro.kr, tensile_force=f_t, cohesion_force=2.0 * f_t,
        friction_angle=30.0,
    )  # fmt: skip
    law = solid.ContactLaw(micro.kn, micro.ks, friction_angle=30.0)
    out = []
    per_step, tension, compression = STRENGTH_PATH[size]
    for (sign, name, final), strain_per_step in itertools.product(
        ((1.0, "tension", tension), (-1.0, "compression", compression)), per_step
    ):
        t0 = time.perf_counter()
        model = solid.LatticeModel.from_periodic_packing(
            packing, cell, bc, micro.particle_density, THICKNESS,
            gap_tolerance=geometry.RECOMMENDED_BOND_GAP, local_damping=DAMPING,
            contact_law=law,
        )  # fmt: skip
        rate = strain_per_step / model.time_step
        result = solid.strain_test(
            model, [[sign * rate, 0.0], [0.0, 0.0]], final, records=60,
            servo=(1, 0.0, SERVO_STIFFNESS),
        )  # fmt: skip
        peak, at = result.peak((0, 0))
        params = {
            "cell_mean_diameters": STRENGTH_SIDE[size], "seed": 0, "particles": packing.n,
            "tensile_force_N": f_t, "cohesion_force_N": 2 * f_t, "friction_deg": 30.0,
            "strain_per_step": strain_per_step, "final_strain": sign * final,
            "strain_at_peak": at, "intact_at_end": float(result.intact_fraction[-1]),
            "largest_sigma_yy_Pa": float(np.abs(result.stress[:, 1, 1]).max()),
        }  # fmt: skip
        out.append(
            (f"{name} at {strain_per_step:.0e}/step", peak, params, time.perf_counter() - t0)
        )
    return out


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ("small" or "full") and return its records."""
    if size not in SIZES:
        raise ValueError(f"size must be one of {tuple(SIZES)}, got {size!r}")
    micro = micro_parameters()
    bc = bond_class(micro)
    records = []
    moduli = solid.triangular_lattice_moduli(
        micro.kn, micro.ks, micro.kr, RADIUS, THICKNESS, micro.particle_density
    )
    measured, wall = lattice_stiffness(micro)
    for key, values in measured.items():
        exact = getattr(moduli, key)
        error = float(np.max(np.abs(np.array(values) - exact)) / exact)
        params = {"lattice": f"{LATTICE_N} x {LATTICE_N}", "strain": LATTICE_STRAIN,
                  "measured": values, "closed_form": exact}  # fmt: skip
        records.append(
            Record(
                CASE,
                params,
                f"periodic lattice {key} relative error",
                error,
                LATTICE_TOLERANCE,
                wall,
            )  # fmt: skip
        )
    sizes, seeds = SIZES[size]
    base = {"radius_min_m": RADIUS_MIN, "radius_max_m": RADIUS_MAX, "thickness_m": THICKNESS,
            "kn": micro.kn, "ks": micro.ks, "kr": micro.kr, "strain": STRAIN,
            "bond_gap_tolerance": geometry.RECOMMENDED_BOND_GAP, "seeds": list(seeds)}  # fmt: skip
    for side in sizes:
        for kind, measure in (("periodic", measure_cell), ("walled", measure_sample)):
            t0 = time.perf_counter()
            samples = [measure(side, seed, micro, bc) for seed in seeds]
            wall = time.perf_counter() - t0
            params = dict(base, kind=kind, cell_mean_diameters=side,
                          particles=[s["particles"] for s in samples])  # fmt: skip
            if kind == "periodic":
                params["relax_steps"] = [s["relax_steps"] for s in samples]
            coordination = "coordination" if kind == "periodic" else "interior_coordination"
            for key, label in (*QUANTITIES, ("isotropy", "2 c66/(C11-C12) [-]"),
                               (coordination, "coordination [-]")):  # fmt: skip
                values = np.array([s[key] for s in samples])
                p = dict(params, quantity=key, values=values.tolist(),
                         mean=float(values.mean()), std=float(values.std(ddof=1)))  # fmt: skip
                records.append(Record(CASE, p, f"{kind} L={side}d: {label} mean", p["mean"],
                                      None, wall))  # fmt: skip
                if key in dict(QUANTITIES):
                    records.append(Record(CASE, p, f"{kind} L={side}d: {label} std", p["std"],
                                          None, wall))  # fmt: skip
    for name, peak, params, wall in strength(micro, size):
        records.append(Record(CASE, params, f"random cell {name} peak sigma_xx [Pa]", peak,
                              None, wall))  # fmt: skip
    return records


if __name__ == "__main__":
    import sys

    print_records(run(sys.argv[1] if len(sys.argv) > 1 else "small"))
