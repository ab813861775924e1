"""Case ``brazilian_disc``: tensile splitting of a bonded disc between two platens.

Setup. A disc of diameter ``D`` (20, 30, 40 particle diameters; 0.2, 0.3, 0.4 m) cut from a
dense random packing (`verification._fracture.random_disc`: radii 4-6 mm, bonds within
`geometry.random_packing.RECOMMENDED_BOND_GAP`, flattened top and bottom at 10 deg so each
platen bears on a few disks), the rock micro parameters of `verification._fracture` (bond
``Kn, Ks, Kr`` of the triangular mapping of E = 60 GPa, nu = 0.25; ``f_T = 1e5 N``, i.e. a
nominal bond tensile stress ``sigma_T0 = f_T / (2 r t) = 10 MPa``, ``C = 2e5 N``, 30 deg),
contacts between disks whose bond has separated (bond ``Kn, Ks``, 30 deg). Two walls: the
bottom one fixed, the top one moving down at 0.05 m/s (a strain rate of 0.06-0.25 /s: the
load rises over hundreds of P-wave transit times of the disc), no gravity, local damping 0.5
(dynamic relaxation for a quasi-static test). A random packing is used rather than a cut
triangular lattice: in the regular lattice the Poisson expansion stretches every bond along x
and they all break before a diametral crack forms (a distributed, lattice-direction failure).

Measures. The load ``P`` is the downward force of the top wall on the disks touching it
(`verification._fracture.wall_force`; the bottom wall's reaction is recorded beside it). Peak
load, Brazilian tensile strength ``sigma_t = 2 P / (pi D t)`` and its ratio to ``sigma_T0``
(report), the stress at the first bond separation (report), and the crack: the midpoints of the
separated bonds when the load has dropped to 80 % of the peak, whose mean ``|x - x_c| / D``
(x_c the disc centre) is small for a crack along the loaded diameter (a uniform scatter over
the disc gives 4/(3 pi) / 2 = 0.21); tolerance 0.1. Quasi-static check: the top and bottom
platen forces at the peak agree within 10 %. The test stops when the load has fallen below
30 % of the peak.

Known limit: at D = 80 the platen speed of 0.05 m/s is too fast for the damped lattice to
equilibrate (local damping makes the load transfer diffusive, its time growing like D^2): the
platen forces differed by about half the load at the peak, the quasi-static check failed and
the peak was not a static strength; a slower platen (about 4 times) would be needed there, at
about 4 times the cost (40 min). The full size therefore stops at D = 40.

Expected runtime: small about 2 s (D = 20 only), full about 2-3 min on the 2-core machine
(D = 20, 30, 40; a load rate check at D = 20 with half the speed; plots of the load curves and
crack maps).
"""

from __future__ import annotations

import numpy as np

from particle_lattice import solid

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "brazilian_disc"
SPEED = 0.05  # top platen speed [m/s]
DAMPING = 0.5  # local damping [-]
FLAT_DEG = 10.0  # half-angle of the loading flats [deg]
CHUNK = 50  # steps between load samples
TOL_CRACK = 0.1  # mean |x - x_c| / D of the separated bonds at the 80 % post-peak load
MAX_STEPS = 2_000_000
TOL_BALANCE = 0.1  # |P_top - P_bottom| / P at the peak: the test is quasi-static


def simulate(n_diameters: float, speed: float = SPEED, seed: int = 1) -> dict:
    """Load a disc of ``n_diameters`` particle diameters to failure; returns a result dict."""
    from particle_lattice.geometry.random_packing import RECOMMENDED_BOND_GAP

    mp = fr.rock()
    pk = fr.random_disc(n_diameters, FLAT_DEG, seed)
    diameter = n_diameters * 2.0 * fr.RADIUS
    top = float((pk.position[:, 1] + pk.radius).max())
    bottom = float((pk.position[:, 1] - pk.radius).min())
    walls = [
        solid.Wall((-diameter, top), (diameter, top), velocity=(0.0, -speed)),
        solid.Wall((-diameter, bottom), (diameter, bottom)),
    ]
    model = fr.contact_model(
        pk, fr.breakable_class(mp), mp, walls, gap_tolerance=RECOMMENDED_BOND_GAP,
        local_damping=DAMPING,
    )  # fmt: skip
    centre = model.particles.position.mean(axis=0)
    hist = []  # (platen displacement [m], P top [N], P bottom [N], separated)
    peak, at_peak, at_80, first = 0.0, None, None, None
    sep_prev = 0
    while model.step_count < MAX_STEPS:
        model.step(CHUNK)
        p_top = -float(fr.wall_force(model, 0)[1])
        p_bot = float(fr.wall_force(model, 1)[1])
        sep = model.bonds.state == solid.SEPARATED
        n_sep = int(sep.sum())
        hist.append((speed * model.time, p_top, p_bot, n_sep))
        if first is None and n_sep > sep_prev:
            first = p_top
        sep_prev = n_sep
        if p_top > peak:
            peak = p_top
            at_peak = (sep.copy(), model.particles.position.copy(), p_bot)
        if at_80 is None and peak > 0 and p_top < 0.8 * peak:
            at_80 = (sep.copy(), model.particles.position.copy())
        if peak > 0 and p_top < 0.3 * peak:
            break
    if at_80 is None:
        raise RuntimeError(f"brazilian_disc: no post-peak drop within {MAX_STEPS} steps")
    b = model.bonds
    sep80, pos80 = at_80
    mid80 = 0.5 * (pos80[b.i] + pos80[b.j])
    crack = float(np.mean(np.abs(mid80[sep80, 0] - centre[0]))) / diameter
    tensile = float(np.mean(b.mode[sep80] == solid.MODE_TENSILE))
    hist = np.array(hist)
    k = int(np.argmax(hist[:, 1]))
    scale = 2.0 / (np.pi * diameter * fr.THICKNESS)
    return {
        "D_m": diameter, "n_diameters": n_diameters, "particles": int(pk.n),
        "bonds": int(b.n), "dt_s": model.time_step, "steps": model.step_count,
        "speed_m_s": speed, "local_damping": DAMPING, "flat_deg": FLAT_DEG,
        "peak_load_N": float(hist[k, 1]), "bottom_load_at_peak_N": float(at_peak[2]),
        "sigma_t_Pa": float(scale * hist[k, 1]),
        "sigma_t_over_sigma_T0": float(scale * hist[k, 1] / fr.BOND_TENSILE_STRESS),
        "sigma_first_break_Pa": float(scale * first) if first is not None else float("nan"),
        "platen_disp_at_peak_over_D": float(hist[k, 0] / diameter),
        "separated_at_80pct": int(sep80.sum()), "tensile_fraction_at_80pct": tensile,
        "crack_mean_abs_x_over_D": crack,
        "_hist": hist, "_crack": (mid80[sep80], b.mode[sep80], pos80, centre),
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
            CASE, info, f"D={nd:g}d: crack mean |x - xc| / D at 80% post-peak",
            res["crack_mean_abs_x_over_D"], TOL_CRACK, tm["wall_s"],
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: sigma_t = 2P/(pi D t) / sigma_T0 (bond)",
            res["sigma_t_over_sigma_T0"], None, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: sigma at first bond separation / sigma_T0",
            res["sigma_first_break_Pa"] / fr.BOND_TENSILE_STRESS, None, 0.0,
        ))  # fmt: skip
        records.append(Record(
            CASE, info, f"D={nd:g}d: |P_top - P_bottom| / P at peak (quasi-static)",
            abs(res["peak_load_N"] - res["bottom_load_at_peak_N"]) / res["peak_load_N"],
            TOL_BALANCE, 0.0,
        ))  # fmt: skip
    if size == "full":
        with timed() as tm:
            slow = simulate(20.0, speed=0.5 * SPEED)
        ratio = slow["sigma_t_Pa"] / results[0]["sigma_t_Pa"]
        info = {k: v for k, v in slow.items() if not k.startswith("_")}
        records.append(Record(
            CASE, info, "D=20d: |sigma_t(v/2) / sigma_t(v) - 1| (load rate)",
            abs(ratio - 1.0), None, tm["wall_s"],
        ))  # fmt: skip
        _plot(results)
    return records


def _plot(results) -> None:
    fig, ax = fr.figure()
    for res in results:
        h = res["_hist"]
        ax.plot(h[:, 0] / res["D_m"], 2.0 * h[:, 1] / (np.pi * res["D_m"] * fr.THICKNESS) / 1e6,
                label=f"D = {res['n_diameters']:g} d ({res['particles']} disks)")  # fmt: skip
    ax.set_xlabel("platen displacement / D")
    ax.set_ylabel("2 P / (pi D t) [MPa]")
    ax.set_title("Brazilian test, random packing, f_T / (2 r t) = 10 MPa")
    ax.legend()
    print("plot:", fr.save_plot(fig, "brazilian_disc_load.png"))
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 5))
    for a, res in zip(np.atleast_1d(axes), results, strict=True):
        mid, mode, pos, centre = res["_crack"]
        a.scatter(pos[:, 0] - centre[0], pos[:, 1] - centre[1], s=0.5, c="lightgrey")
        colour = np.where(mode == solid.MODE_TENSILE, "tab:red", "tab:blue")
        a.scatter(mid[:, 0] - centre[0], mid[:, 1] - centre[1], s=4, c=colour)
        a.set_aspect("equal")
        a.set_title(f"D = {res['n_diameters']:g} d: mean |x|/D = "
                    f"{res['crack_mean_abs_x_over_D']:.3f}", fontsize=9)  # fmt: skip
    fig.suptitle("separated bonds at 80 % post-peak load (red tensile, blue shear)")
    print("plot:", fr.save_plot(fig, "brazilian_disc_crack_map.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
