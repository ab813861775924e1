"""Case ``uniaxial_compression``: a bonded rectangular sample between two platens.

Setup. A triangular lattice of ``nx x ny`` disks (radius 5 mm, thickness 1 m; rows along x),
the rock micro parameters of `verification._fracture` (plane-stress E = 60 GPa, nu = 0.25 by
`solid.triangular_micro_parameters`; ``f_T = 1e5 N``, ``C = 2e5 N``, 30 deg), contacts after
separation (bond ``Kn, Ks``, 30 deg), between two frictionless walls (friction angle 0, so the
sample expands freely sideways: uniaxial stress): bottom fixed, top moving down at 0.05 m/s
(strain rate 0.3-0.6 /s), no gravity, local damping 0.5 (dynamic relaxation, quasi-static).

Measures. Stress ``sigma = P / (W t)`` with ``P`` the top wall's force
(`verification._fracture.wall_force`) and ``W = n_cross r`` the width carried by the
``n_cross = 2 nx - 1`` bonds crossing a horizontal section (each interior bond of the two
inclined families carries the stress of a width ``r``; the zig-zag free edges make this
``(nx - 1/2) 2 r``, not ``nx 2 r``). Strain from an extensometer: the change of the distance
between the mean heights of the rows at 1/4 and 3/4 of the height (free of the platen contact
compliance), and the lateral strain likewise from the outer columns over the middle 40 %.
Young's modulus and Poisson ratio are the slopes of a linear fit over the elastic part (from
10 % of the stress at the first bond yield up to it), against the patch-test values
`solid.triangular_lattice_moduli(...).young_plane_stress` and ``.poisson_plane_stress``
(relative error of E, tolerance 5 %; absolute error of nu, tolerance 0.03). The stress-strain
curve, the stress at first yield and the peak strength are reported (the regular lattice fails
first by its horizontal bonds, stretched by the Poisson expansion; the columns left carry load
much further). The test stops when the stress has fallen below half its peak.

Expected runtime: small about 3 s (10 x 20 disks), full about 4 min (20 x 40 and 30 x 60,
stress-strain plot).
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid
from particle_lattice.solid import continuum

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "uniaxial_compression"
SPEED = 0.05  # top platen speed [m/s]
DAMPING = 0.5
CHUNK = 50
TOL_YOUNG = 0.05
TOL_POISSON = 0.03
MAX_STEPS = 2_000_000


def simulate(nx: int, ny: int, speed: float = SPEED) -> dict:
    """Compress an ``nx x ny`` lattice to failure; returns a result dict."""
    mp = fr.rock()
    r = fr.RADIUS
    pk = geometry.triangular_lattice(nx, ny, r)
    x, y = pk.position.T
    top, bottom = float(y.max() + r), float(y.min() - r)
    width = float(x.max() - x.min()) + 4 * r
    walls = [
        solid.Wall((x.min() - width, top), (x.max() + width, top), velocity=(0.0, -speed)),
        solid.Wall((x.min() - width, bottom), (x.max() + width, bottom)),
    ]
    model = fr.contact_model(
        pk, fr.breakable_class(mp), mp, walls, reorder=False, local_damping=DAMPING,
        wall_law=solid.ContactLaw(mp.kn, mp.ks, 0.0),
    )  # fmt: skip
    h = y.max() - y.min()
    up = np.flatnonzero(np.abs(y - (y.min() + 0.75 * h)) < 0.9 * r)
    lo = np.flatnonzero(np.abs(y - (y.min() + 0.25 * h)) < 0.9 * r)
    mid = (y > y.min() + 0.3 * h) & (y < y.min() + 0.7 * h)
    left = np.flatnonzero(mid & (x < x.min() + 1.5 * r))
    right = np.flatnonzero(mid & (x > x.max() - 1.5 * r))
    gauge = y[up].mean() - y[lo].mean()
    span = x[right].mean() - x[left].mean()
    n_cross = 2 * nx - 1
    area = n_cross * r * fr.THICKNESS
    hist = []  # (axial strain, lateral strain, stress [Pa], yielded bonds)
    peak = 0.0
    while model.step_count < MAX_STEPS:
        model.step(CHUNK)
        pos = model.particles.position
        eps = -(pos[up, 1].mean() - pos[lo, 1].mean() - gauge) / gauge
        lat = (pos[right, 0].mean() - pos[left, 0].mean() - span) / span
        sigma = -float(fr.wall_force(model, 0)[1]) / area
        hist.append((eps, lat, sigma, int(np.sum(model.bonds.state != solid.INTACT))))
        peak = max(peak, sigma)
        if peak > 0 and sigma < 0.5 * peak:
            break
    hist = np.array(hist)
    k_peak = int(np.argmax(hist[:, 2]))
    broken = np.flatnonzero(hist[:, 3] > 0)
    k_yield = int(broken[0]) if broken.size else k_peak
    s_yield = hist[k_yield, 2]
    sel = (np.arange(len(hist)) < k_yield) & (hist[:, 2] >= 0.1 * s_yield)
    young = float(np.polyfit(hist[sel, 0], hist[sel, 2], 1)[0])
    poisson = float(np.polyfit(hist[sel, 0], hist[sel, 1], 1)[0])
    ref = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, r, fr.THICKNESS, mp.particle_density
    )
    return {
        "nx": nx, "ny": ny, "particles": int(pk.n), "bonds": int(model.bonds.n),
        "dt_s": model.time_step, "steps": model.step_count, "speed_m_s": speed,
        "local_damping": DAMPING, "section_width_m": n_cross * r,
        "young_Pa": young, "young_patch_Pa": ref.young_plane_stress,
        "poisson": poisson, "poisson_patch": ref.poisson_plane_stress, "fit_points": int(sel.sum()),
        "stress_first_yield_Pa": float(s_yield), "strain_first_yield": float(hist[k_yield, 0]),
        "peak_stress_Pa": float(hist[k_peak, 2]), "strain_at_peak": float(hist[k_peak, 0]),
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
