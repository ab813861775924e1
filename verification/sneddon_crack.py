"""Case ``sneddon_crack``: a straight pre-cut crack opened by the fluid pressure in it.

Setup. A square block of a triangular lattice (radius 5 mm, spacing ``h`` = 10 mm, thickness
10 mm, rock-like unbreakable bonds: E = 20 GPa, nu = 0.2 in the plane-stress reading), of side
``12 c``, with a straight crack of half-length ``c`` at its centre: the bonds between two
middle rows whose midpoints lie within the crack are separated. The fluid mesh keeps only
bonded triangles (`coupling.PoreFluid(bonded_mesh=True)`), so the crack is a slit in it, and
the crack fluid's pressure ``p`` = 1 MPa acts on the slit's faces (`coupling.FacePressure` on
the crack-face particles); the rock is impermeable with a compliant pore fluid, so the load
is the crack pressure alone. The block is free. The equilibrium under these fluid forces is
the static solution of the linearised lattice (`solid.static_solve`, rigid motion removed);
at the smallest crack it is checked against dynamic relaxation of the coupled simulation.

Reference (`verification._poroelastic`): Sneddon's opening ``w(x) = 4 p sqrt(c^2 - x^2) / E'``
with the lattice's 2D modulus ``E' = 4 G (lam + G) / (lam + 2 G)`` (``lam = c12``, ``G = c66``),
``c`` from the crack's ends: the crack tip lies midway between the last separated bond and the
next intact one.

Measures: the opening (the change of the vertical distance of each separated pair) over the
inner 80 % of the crack, largest ``|w / w_Sneddon - 1|``, at three crack lengths (tolerance 5 %
at every length at full size, 8 % small), and the relative difference between the static and
the relaxed openings at the smallest crack (report). The opening falls short of Sneddon's
toward the tips (the lattice's discrete tip: 5.3 % at 0.8 c for c = 8 spacings, 1.7 % at 16),
and the finite block (side 12 c) opens the crack about 1.6 % more than the infinite plane
(the centre opening at c = 16 spacings is 1.016 of Sneddon's).

Expected runtime: small about 40 s (c = 5, 8 spacings), full about 4 min (c = 12, 16, 20).
"""

from __future__ import annotations

import time

import numpy as np

from particle_lattice import fluid, geometry, solid
from particle_lattice.coupling import FacePressure, PermeabilityLaw, PoreFluid, Simulation

from . import _poroelastic as pe
from ._harness import Record, format_table
from ._statics import free_static_displacement

CASE = "sneddon_crack"
RADIUS, THICKNESS = 0.005, 0.01
SPACING = 2 * RADIUS
YOUNG, POISSON, DENSITY = 20e9, 0.2, 2700.0
PRESSURE = 1e6  # [Pa]
COMPLIANT = fluid.Liquid(bulk_modulus=1e4)
BLOCK = 12  # block side in crack half-lengths
INNER = 0.8
TOL = 0.05
# crack half-lengths [spacings] and tolerance: the lattice's crack tip is accurate to about
# two spacings, so the error at 0.8 c falls as 1 / c (7.4 % at c = 5, 5.3 % at 8, 1.7 % at 16)
SIZES = {"small": ((5, 8), 0.08), "full": ((12, 16, 20), TOL)}
RELAX_STEPS = 4000


def build(half_length: int):
    """Model with the pre-cut crack, its Simulation, crack-face particles, crack centre."""
    side = BLOCK * half_length
    nx = side
    ny = int(round(side * 2 / np.sqrt(3)))
    pk = geometry.triangular_lattice(nx, ny, RADIUS)
    micro = solid.triangular_micro_parameters(
        YOUNG, POISSON, DENSITY, 1e12, 1e12, 30.0, radius=RADIUS, thickness=THICKNESS
    )
    model = solid.LatticeModel.from_packing(
        pk, solid.BondClass(micro.kn, micro.ks, micro.kr), micro.particle_density, THICKNESS,
        local_damping=0.3, viscosity=False,
    )  # fmt: skip
    x = model.particles.position
    rows = np.round((x[:, 1] - x[:, 1].min()) / (np.sqrt(3) * RADIUS)).astype(int)
    j0 = ny // 2 - 1
    xc = float(np.mean(x[rows == j0, 0]))
    b = model.bonds
    mid_x = 0.5 * (x[b.i, 0] + x[b.j, 0])
    across = np.minimum(rows[b.i], rows[b.j]) == j0
    across &= np.abs(rows[b.i] - rows[b.j]) == 1
    cut = across & (np.abs(mid_x - xc) < half_length * SPACING)
    b.state[cut] = solid.SEPARATED
    model.invalidate()
    faces = np.unique(np.concatenate([b.i[cut], b.j[cut]]))
    spec = PoreFluid(COMPLIANT, PermeabilityLaw(0.0), bonded_mesh=True,
                     face_pressures=(FacePressure(faces, PRESSURE),))  # fmt: skip
    sim = Simulation(model, spec)
    ends = mid_x[cut]
    c = 0.5 * (ends.max() - ends.min()) + 0.5 * RADIUS  # tip midway to the next intact bond
    moduli = solid.triangular_lattice_moduli(
        micro.kn, micro.ks, micro.kr, RADIUS, THICKNESS, micro.particle_density
    )
    return model, sim, cut, c, xc, moduli


def _opening(model, x0, displacement, cut, xc):
    b = model.bonds
    i, j = b.i[cut], b.j[cut]
    upper = np.where(x0[i, 1] > x0[j, 1], i, j)
    lower = np.where(x0[i, 1] > x0[j, 1], j, i)
    w = displacement[upper, 1] - displacement[lower, 1]
    return 0.5 * (x0[i, 0] + x0[j, 0]) - xc, w


def measure(half_length: int, relax: bool) -> dict:
    """Opening error of one crack; with ``relax`` also the dynamic-relaxation check."""
    model, sim, cut, c, xc, moduli = build(half_length)
    x0 = model.particles.position.copy()
    loads = sim.link.force.copy()
    t0 = time.perf_counter()
    u = free_static_displacement(model, loads, x0)
    xs, w = _opening(model, x0, u, cut, xc)
    ref = pe.sneddon_opening(xs, c, PRESSURE, moduli.c12, moduli.c66)
    inner = np.abs(xs) <= INNER * c
    out = {
        "particles": int(model.particles.n),
        "c_m": c,
        "cut_bonds": int(cut.sum()),
        "error": float(np.max(np.abs(w[inner] / ref[inner] - 1.0))),
        "w_centre_over_sneddon": float(w[np.argmin(np.abs(xs))] / ref[np.argmin(np.abs(xs))]),
        "wall_s": time.perf_counter() - t0,
    }
    if relax:
        sim.run(steps=RELAX_STEPS)
        _, w_dr = _opening(model, x0, model.particles.position - x0, cut, xc)
        out["relaxed_vs_static"] = float(np.max(np.abs(w_dr[inner] - w[inner])) / np.max(w))
    return out


def run(size: str = "full") -> list[Record]:
    """Run the case at its crack lengths and return the records."""
    records = []
    lengths, tol = SIZES[size]
    for k, half in enumerate(lengths):
        r = measure(half, relax=k == 0)
        params = {key: r[key] for key in ("particles", "c_m", "cut_bonds", "w_centre_over_sneddon")}
        params["half_length_spacings"] = half
        records.append(
            Record(CASE, params, "max |w / w_Sneddon - 1| over the inner 80 %", r["error"],
                   tol, r["wall_s"])
        )  # fmt: skip
        if "relaxed_vs_static" in r:
            records.append(
                Record(CASE, params, "max |w(relaxed) - w(static)| / max w",
                       r["relaxed_vs_static"], None, 0.0)
            )  # fmt: skip
    return records


if __name__ == "__main__":
    import sys

    print(format_table(run(sys.argv[1] if len(sys.argv) > 1 else "full")))
