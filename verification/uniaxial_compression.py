"""Case ``uniaxial_compression``: a bonded rectangular sample between two platens.

Setup. `coupling.labtests.uniaxial_compression` on a triangular lattice of ``nx x ny`` disks
(radius 5 mm, thickness 1 m; rows along x), the rock micro parameters of
`verification._fracture` (plane-stress E = 60 GPa, nu = 0.25 by
`solid.triangular_micro_parameters`; ``f_T = 1e5 N``, ``C = 2e5 N``, 30 deg), contacts after
separation (bond ``Kn, Ks``, 30 deg), between two frictionless platens (uniaxial stress): bottom
fixed, top moving down at a strain rate of 0.25 /s, no gravity, local damping 0.5 (dynamic
relaxation, quasi-static).

Measures. The lab test's stress is the top platen force over the caliper width
``(2 nx + 1) r``; a horizontal section of the lattice is crossed by ``2 nx - 1`` bonds, each
carrying the stress of a width ``r`` (the zig-zag free edges), so the lattice's stress is the lab
stress times ``(2 nx + 1) / (2 nx - 1)`` (docs/calibration.md). Strains from the lab test's
extensometer (rows at 1/4 and 3/4 of the height, outer columns over the middle 40 %). Young's
modulus and Poisson ratio are the lab test's fits over the elastic part (10 % of the peak up to
the first bond yield), against the patch-test values
`solid.triangular_lattice_moduli(...).young_plane_stress` and ``.poisson_plane_stress``
(relative error of E, tolerance 5 %; absolute error of nu, tolerance 0.03). The stress-strain
curve, the stress at first yield and the peak strength are reported (the regular lattice fails
first by its horizontal bonds, stretched by the Poisson expansion; the columns left carry load
much further). The test stops when the stress has fallen below half its peak.

Expected runtime: small about 3 s (10 x 20 disks), full about 45 s (20 x 40 and 30 x 60:
16 s and 26 s on 2026-12-17, quiet; stress-strain plot).
"""

from __future__ import annotations

import numpy as np

from particle_lattice.coupling import labtests
from particle_lattice.solid import continuum

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "uniaxial_compression"
STRAIN_RATE = 0.25  # [1/s]
TOL_YOUNG = 0.05
TOL_POISSON = 0.03


def simulate(nx: int, ny: int, strain_rate: float = STRAIN_RATE) -> dict:
    """Compress an ``nx x ny`` lattice to failure; returns a result dict."""
    mp = fr.rock()
    r = fr.RADIUS
    res = labtests.uniaxial_compression(
        fr.lab_rock("triangular"), 2 * nx * r, ny * np.sqrt(3.0) * r, strain_rate=strain_rate
    )
    to_lattice = (2 * nx + 1) / (2 * nx - 1)  # caliper width / the width the bonds carry
    c = res.curve
    hist = np.column_stack([c["axial_strain"], -c["lateral_strain"], c["stress"] * to_lattice,
                            c["tensile_cracks"] + c["shear_cracks"]])  # fmt: skip
    ref = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, r, fr.THICKNESS, mp.particle_density
    )
    return {
        "nx": nx, "ny": ny, "particles": res.particles, "bonds": res.bonds,
        "dt_s": res.time_step, "steps": res.steps, "speed_m_s": res.loading_speed,
        "local_damping": 0.5, "section_width_m": (2 * nx - 1) * r,
        "young_Pa": res.young * to_lattice, "young_patch_Pa": ref.young_plane_stress,
        "poisson": res.poisson, "poisson_patch": ref.poisson_plane_stress,
        "stress_first_yield_Pa": res.first_yield_stress * to_lattice,
        "strain_first_yield": float(c["axial_strain"][np.argmax(hist[:, 3] > 0)]),
        "peak_stress_Pa": res.peak_stress * to_lattice, "strain_at_peak": res.strain_at_peak,
        "platen_mismatch_at_peak": res.platen_mismatch,
        "_hist": hist,
    }  # fmt: skip


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    shapes = ((10, 20),) if size == "small" else ((20, 40), (30, 60))
    records: list[Record] = []
    results = []
    for nx, ny in shapes:
        with timed() as tm:
            res = simulate(nx, ny)
        results.append(res)
        info = {k: v for k, v in res.items() if not k.startswith("_")}
        tag = f"{nx}x{ny}"
        records.append(Record(
            CASE, info, f"{tag}: |E_fit / E_patch - 1| (initial slope)",
            abs(res["young_Pa"] / res["young_patch_Pa"] - 1.0), TOL_YOUNG, tm["wall_s"],
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"{tag}: |nu_fit - nu_patch|",
            abs(res["poisson"] - res["poisson_patch"]), TOL_POISSON, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"{tag}: stress at first bond yield [MPa]",
            res["stress_first_yield_Pa"] / 1e6, None, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"{tag}: peak strength [MPa]", res["peak_stress_Pa"] / 1e6, None, 0.0,
        ))  # fmt: skip
    if size == "full":
        _plot(results)
    return records


def _plot(results) -> None:
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.4))
    for res in results:
        h = res["_hist"]
        lab = f"{res['nx']} x {res['ny']}"
        a1.plot(h[:, 0] * 1e3, h[:, 2] / 1e6, label=lab)
        k = np.searchsorted(h[:, 0], 3 * res["strain_first_yield"])
        a2.plot(h[:k, 0] * 1e3, h[:k, 2] / 1e6, label=lab)
    e_ref = results[0]["young_patch_Pa"]
    s = np.linspace(0, 2 * results[0]["strain_first_yield"], 10)
    a2.plot(s * 1e3, e_ref * s / 1e6, "k:", label="E patch test")
    for a in (a1, a2):
        a.set_xlabel("axial strain (extensometer) [1e-3]")
        a.set_ylabel("axial stress [MPa]")
        a.legend()
    a1.set_title("uniaxial compression, triangular lattice, frictionless platens")
    a2.set_title("initial part")
    print("plot:", fr.save_plot(fig, "uniaxial_compression_stress_strain.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
