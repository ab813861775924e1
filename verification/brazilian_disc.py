"""Case ``brazilian_disc``: tensile splitting of a bonded disc between two platens.

Setup. `coupling.labtests.brazilian_disc` on a disc of diameter ``D`` (20, 30, 40 particle
diameters; 0.2, 0.3, 0.4 m) cut from a dense random packing (`coupling.labtests.disc_specimen`:
radii 4-6 mm, bonds within `geometry.random_packing.RECOMMENDED_BOND_GAP`, flattened top and
bottom at 10 deg so each platen bears on a few disks), the rock micro parameters of
`verification._fracture` (bond ``Kn, Ks, Kr`` of the triangular mapping of E = 60 GPa,
nu = 0.25; ``f_T = 1e5 N``, i.e. a nominal bond tensile stress ``sigma_T0 = f_T / (2 r t) =
10 MPa``, ``C = 2e5 N``, 30 deg), contacts between disks whose bond has separated (bond
``Kn, Ks``, 30 deg, also the platens' law). The bottom platen is fixed, the top one moves down
at a strain rate of 0.1 /s (the load rises over hundreds of P-wave transit times of the disc),
no gravity, local damping 0.5 (dynamic relaxation for a quasi-static test). A random packing
is used rather than a cut triangular lattice: in the regular lattice the Poisson expansion
stretches every bond along x and they all break before a diametral crack forms.

Measures. The load ``P`` is the mean of the two platens' forces. The failure is the first load
drop of more than 10 % below its running maximum (the split; the split halves of a flattened
disc can carry load again by crushing under the platens). Tensile strength
``sigma_t = 2 P / (pi D t)`` at the failure and its ratio to ``sigma_T0`` (report), the stress at
the first bond yield (report), and the crack: the midpoints of the separated bonds when the load
has fallen to 80 % of the failure load, whose mean ``|x - x_c| / D`` (x_c the disc centre) is
small for a crack along the loaded diameter (a uniform scatter over the disc gives
4/(3 pi) / 2 = 0.21); tolerance 0.1. Quasi-static check: the top and bottom platen forces at the
failure agree within 10 %; in the full size, halving the rate at D = 20 (report).

Known limit: the disc's strength scatters from one packing to the next (2.4-5.2 MPa at D = 30
over seeds 0-2, docs/calibration.md): a calibration averages several discs.

Expected runtime: small about 5-10 s (D = 20 only), full about 30 s on the 2-core machine
(25 s of lab tests on 2026-12-17, quiet; D = 20, 30, 40; a load rate check at D = 20 with
half the rate; plots of the load curves and crack maps).
"""

from __future__ import annotations

import numpy as np

from particle_lattice import solid
from particle_lattice.coupling import labtests

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "brazilian_disc"
STRAIN_RATE = 0.1  # [1/s]
FLAT_DEG = 10.0  # half-angle of the loading flats [deg]
TOL_CRACK = 0.1  # mean |x - x_c| / D of the separated bonds at the 80 % post-failure load
TOL_BALANCE = 0.1  # |P_top - P_bottom| / P at the failure: the test is quasi-static


def simulate(n_diameters: float, strain_rate: float = STRAIN_RATE, seed: int = 1) -> dict:
    """Load a disc of ``n_diameters`` particle diameters to failure; returns a result dict."""
    diameter = n_diameters * 2.0 * fr.RADIUS
    res = labtests.brazilian_disc(
        fr.lab_rock("random", seed), diameter, strain_rate=strain_rate, flat_deg=FLAT_DEG
    )
    c = res.curve
    open_ = c["crack_points"][:, 3] == 1.0  # separated bonds: the open crack
    crack = float(np.mean(np.abs(c["crack_points"][open_, 0]))) / diameter
    hist = np.column_stack([c["displacement"], c["stress"], c["bottom_stress"]])
    return {
        "D_m": diameter, "n_diameters": n_diameters, "particles": res.particles,
        "bonds": res.bonds, "dt_s": res.time_step, "steps": res.steps,
        "speed_m_s": res.loading_speed, "local_damping": 0.5, "flat_deg": FLAT_DEG,
        "sigma_t_Pa": res.peak_stress, "platen_mismatch_at_failure": res.platen_mismatch,
        "sigma_t_over_sigma_T0": res.peak_stress / fr.BOND_TENSILE_STRESS,
        "sigma_first_break_Pa": res.first_yield_stress,
        "platen_disp_at_peak_over_D": res.strain_at_peak,
        "cracks_at_end": res.cracks_final, "crack_mean_abs_x_over_D": crack,
        "_hist": hist, "_result": res,
    }  # fmt: skip


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    sizes = (20.0,) if size == "small" else (20.0, 30.0, 40.0)
    records: list[Record] = []
    results = []
    for nd in sizes:
        with timed() as tm:
            res = simulate(nd)
        results.append(res)
        info = {k: v for k, v in res.items() if not k.startswith("_")}
        records.append(Record(
            CASE, info, f"D={nd:g}d: crack mean |x - xc| / D at 80% post-failure",
            res["crack_mean_abs_x_over_D"], TOL_CRACK, tm["wall_s"],
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: sigma_t = 2P/(pi D t) / sigma_T0 (bond)",
            res["sigma_t_over_sigma_T0"], None, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: sigma at first bond yield / sigma_T0",
            res["sigma_first_break_Pa"] / fr.BOND_TENSILE_STRESS, None, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: |P_top - P_bottom| / P at failure (quasi-static)",
            res["platen_mismatch_at_failure"], TOL_BALANCE, 0.0,
        ))  # fmt: skip
    if size == "full":
        with timed() as tm:
            slow = simulate(20.0, strain_rate=0.5 * STRAIN_RATE)
        ratio = slow["sigma_t_Pa"] / results[0]["sigma_t_Pa"]
        info = {k: v for k, v in slow.items() if not k.startswith("_")}
        records.append(Record(
            CASE, info, "D=20d: |sigma_t(rate/2) / sigma_t(rate) - 1| (load rate)",
            abs(ratio - 1.0), None, tm["wall_s"],
        ))  # fmt: skip
        _plot(results)
    return records


def _plot(results) -> None:
    fig, ax = fr.figure()
    for res in results:
        h = res["_hist"]
        ax.plot(h[:, 0] / res["D_m"], 0.5 * (h[:, 1] + h[:, 2]) / 1e6,
                label=f"D = {res['n_diameters']:g} d ({res['particles']} disks)")  # fmt: skip
    ax.set_xlabel("platen displacement / D")
    ax.set_ylabel("2 P / (pi D t) [MPa]")
    ax.set_title("Brazilian test, random packing, f_T / (2 r t) = 10 MPa")
    ax.legend()
    print("plot:", fr.save_plot(fig, "brazilian_disc_load.png"))
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 5))
    for a, res in zip(np.atleast_1d(axes), results, strict=True):
        pts = res["_result"].curve["crack_points"]
        pts = pts[pts[:, 3] == 1.0]
        colour = np.where(pts[:, 2] == solid.MODE_TENSILE, "tab:red", "tab:blue")
        a.add_patch(plt.Circle((0, 0), 0.5 * res["D_m"], fill=False, color="grey"))
        a.scatter(pts[:, 0], pts[:, 1], s=4, c=colour)
        a.set_aspect("equal")
        a.set_title(f"D = {res['n_diameters']:g} d: mean |x|/D = "
                    f"{res['crack_mean_abs_x_over_D']:.3f}", fontsize=9)  # fmt: skip
    fig.suptitle("separated bonds at 80 % post-failure load (red tensile, blue shear)")
    print("plot:", fr.save_plot(fig, "brazilian_disc_crack_map.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
