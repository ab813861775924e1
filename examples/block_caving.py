"""Block caving (seed "Granular flow"): arching light grains, flowing heavy ones.

A box of loose, randomly shaped macro-particles (grains of elemental disks, strong intra-grain
bonds, no inter-grain bonds) settles under gravity on a closed trapdoor; at ``t0`` the door
opens. Case 1 (density 2600 kg/m^3) discharges until a stable arch forms over the opening;
case 2 (the same packing, ten times denser elemental disks, same bond strength) breaks
asperities and grains and keeps flowing. The scene itself is `coupling.scenes.block_caving`
(parameters and their meaning: `BlockCavingConfig`, docs/block_caving.md).

Usage::

    python examples/block_caving.py [--case 1|2|both] [--n 8000] [--out DIR] [--threads 1]

Writes PNG figures to ``--out`` (default ``examples/output/``): the initial and settled state,
the arch (case 1), a snapshot of the sustained flow (case 2), all coloured by grain, and the
discharge and broken-bond curves; prints the key figures (plateau mass, time to arch, arch span
and height, sustained flow rate, broken bonds).

Threads: the default is one numba thread. On a 2-core machine shared with other jobs the
two-thread step stalls at every parallel barrier (measured 27 ms per step against 0.54 ms on
one thread at 3,500 disks, load 6); pass ``--threads 2`` on an idle machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np


def _colours(n_grains: int, seed: int = 3):
    import matplotlib

    base = matplotlib.colormaps["tab20"](np.linspace(0.0, 1.0, 20))
    rng = np.random.default_rng(seed)
    return base[rng.integers(0, 20, size=max(n_grains, 1))]


def draw_state(ax, snapshot, scene, title: str, arch: dict | None = None, door_open=True):
    """Disks of ``snapshot`` coloured by grain, the walls, and optionally the arch profile."""
    from matplotlib.collections import EllipseCollection

    colours = _colours(scene.n_grains)
    d = 2.0 * snapshot.radius
    coll = EllipseCollection(
        d,
        d,
        np.zeros_like(d),
        units="xy",
        offsets=snapshot.position,
        offset_transform=ax.transData,
        facecolors=colours[snapshot.grain],
        edgecolors="none",
    )
    ax.add_collection(coll)
    w, h = scene.width, scene.wall_height
    x0, x1 = scene.door
    ax.plot([0, 0], [0, h], "k-", lw=1.5)
    ax.plot([w, w], [0, h], "k-", lw=1.5)
    ax.plot([0, x0], [0, 0], "k-", lw=1.5)
    ax.plot([x1, w], [0, 0], "k-", lw=1.5)
    if not door_open:
        ax.plot([x0, x1], [0, 0], "k--", lw=1.5)
    if arch is not None and arch["span"] > 0:
        ax.plot(arch["x"], arch["y_low"], "r-", lw=1.0, label="lower surface")
        span_cm, height_cm = 100 * arch["span"], 100 * arch["height"]
        label = f"span {span_cm:.1f} cm, height {height_cm:.1f} cm"
        ax.plot([arch["left"], arch["right"]], [0, 0], "r|-", lw=2.0, ms=10, label=label)
        ax.legend(loc="upper right", fontsize=7)
    ax.set_xlim(-0.05 * w, 1.05 * w)
    ax.set_ylim(-0.35 * scene.height, 1.05 * scene.height)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def save_state(path, snapshot, scene, title, **kw):
    """Write one state figure (`draw_state`) to ``path``."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 6.2))
    draw_state(ax, snapshot, scene, title, **kw)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def save_curves(path, results):
    """Discharged mass fraction and broken bonds against time after the opening."""
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.0, 6.5), sharex=True)
    for res, style in zip(results, ("C0-", "C3-"), strict=False):
        t = res.times - res.t_open
        a1.plot(t, res.discharged_mass / res.box_mass, style, label=f"{res.label}")
        a2.plot(t, res.broken_bonds, style, label=f"{res.label}: all broken")
        a2.plot(t, res.broken_in_box, style.replace("-", "--"), label=f"{res.label}: in the box")
    for ax in (a1, a2):
        ax.axvline(0.0, color="k", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    a1.set_ylabel("discharged mass / box mass [-]")
    a2.set_ylabel("broken (separated) bonds")
    a2.set_xlabel("time after the door opens [s]  (negative: settling)")
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def _flow_snapshot(res):
    """Snapshot of the sustained flow: the stored one closest to half the final discharge."""
    half = 0.5 * res.discharged_mass[-1]
    best, best_err = None, np.inf
    for name, s in res.snapshots.items():
        if not name.startswith("t="):
            continue
        k = int(np.searchsorted(res.times, s.time - 1e-12))
        k = min(k, res.times.size - 1)
        err = abs(res.discharged_mass[k] - half)
        if err < best_err:
            best, best_err = s, err
    return best or res.snapshots["final"]


def report(res, scene, bc) -> dict:
    """Key figures of one case as a dict (also printed)."""
    after = res.after_open()
    broken_open = int(res.broken_bonds[after][0])
    out = {
        "case": res.label,
        "density": res.density,
        "box_mass": res.box_mass,
        "discharged": float(res.discharged_mass[-1]),
        "discharged_fraction": float(res.discharged_mass[-1] / res.box_mass),
        "flow_rate": res.flow_rate(),
        "broken_at_open": broken_open,
        "broken_final": int(res.broken_bonds[-1]),
        "broken_in_box": int(res.broken_in_box[-1]),
        "broken_tensile": int(res.broken_tensile[-1]),
        "broken_shear": int(res.broken_shear[-1]),
        "n_bonds": res.n_bonds,
        "simulated_after_open": float(res.times[-1] - res.t_open),
        "plateau": res.plateau(scene.config.plateau_tolerance),
        "steps": res.steps,
        "time_step": res.time_step,
        "rebuilds": res.contact_rebuilds,
        "wall_s": res.wall_s,
        "outside_before_open": res.outside_before_open,
        "settled_ke_over_pe": res.settled_kinetic / res.potential_scale,
    }
    arch = bc.arch_geometry(res.snapshots["final"], scene)
    out["arch"] = arch
    print(f"--- {res.label}: density {res.density:.0f} kg/m^3, box mass {res.box_mass:.3f} kg")
    print(
        f"  time step {res.time_step:.3e} s, {res.steps} steps, {res.contact_rebuilds} Verlet "
        f"rebuilds, {res.n_removals} collector removals, wall {res.wall_s:.1f} s"
    )
    print(
        f"  settled (t0 = {res.t_open:.2f} s): kinetic / (M g H / 2) = "
        f"{out['settled_ke_over_pe']:.2e}; disks outside the box before opening: "
        f"{res.outside_before_open}"
    )
    print(
        f"  discharged {out['discharged']:.3f} kg = {100 * out['discharged_fraction']:.1f} % "
        f"of the box after {out['simulated_after_open']:.2f} s"
    )
    if out["plateau"] is not None:
        m, t = out["plateau"]
        print(f"  PLATEAU: {m:.3f} kg ({100 * m / res.box_mass:.1f} %), time to arch {t:.3f} s")
    else:
        print("  no plateau: the flow goes on")
    print(f"  flow rate (20-80 % of the final discharge): {out['flow_rate']:.3f} kg/s")
    print(
        f"  arch over the opening: span {arch['span'] * 100:.1f} cm "
        f"({arch['span_over_door']:.2f} door widths), "
        f"height {arch['height'] * 100:.1f} cm"
    )
    print(
        f"  broken bonds: {broken_open} at opening, {out['broken_final']} at the end "
        f"({out['broken_in_box']} broke in the box; tensile {out['broken_tensile']}, shear "
        f"{out['broken_shear']}) of {res.n_bonds}"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line entry: build the scene, run the cases, print and plot (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", choices=("1", "2", "both"), default="both")
    ap.add_argument("--n", type=int, default=8000, help="elemental disks in the box (target)")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "output"))
    ap.add_argument("--threads", type=int, default=1, help="numba threads (default 1)")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import numba

    numba.set_num_threads(max(1, min(args.threads, numba.config.NUMBA_NUM_THREADS)))
    from particle_lattice.coupling.scenes import block_caving as bc

    cfg = bc.BlockCavingConfig(n_particles=args.n)
    if args.seed is not None:
        cfg = bc.replace(cfg, seed=args.seed)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    scene = bc.build_scene(cfg)
    x0, x1 = scene.door
    r_mm = (cfg.radius_min * 1e3, cfg.radius_max * 1e3)
    print(
        f"scene: {scene.n} disks (radii {r_mm[0]:.1f}-{r_mm[1]:.1f} mm),"
        f" {scene.n_grains} grains (mean diameter {scene.grain_diameter * 100:.1f} cm), "
        f"{scene.pairs.shape[0]} intra-grain bonds, "
        f"box {scene.width:.3f} x {scene.height:.3f} m,"
        f" door {100 * (x1 - x0):.1f} cm = {(x1 - x0) / scene.grain_diameter:.2f} grain "
        f"diameters; built in {time.perf_counter() - t0:.1f} s"
    )
    print(
        f"material: kn = {cfg.contact_stiffness:.3g} N/m, ks/kn = {cfg.shear_ratio}, friction "
        f"{cfg.friction_angle} deg, restitution {cfg.restitution}, bond strength (tension = "
        f"cohesion) {cfg.bond_strength} N, settling {cfg.settle_time} s with local damping "
        f"{cfg.settle_damping} (settling only)"
    )
    cases = {"1": (1.0, "case 1 (light)"), "2": (10.0, "case 2 (10x density)")}
    chosen = ["1", "2"] if args.case == "both" else [args.case]
    results, reports = [], []
    for key in chosen:
        factor, label = cases[key]

        def progress(d):
            print(
                f"  [{d['label']}] t-t0 = {d['time']:.2f} s: discharged {d['discharged']:.3f} "
                f"kg, broken {int(d['broken'])}",
                flush=True,
            )

        stop = None if key == "1" else float("inf")
        res = bc.run_case(scene, factor, label, stop_on_plateau=stop, progress=progress)
        results.append(res)
        reports.append(report(res, scene, bc))
        if key == "1":
            save_state(
                os.path.join(args.out, "block_caving_initial.png"),
                res.snapshots["initial"],
                scene,
                "initial state (loose grains)",
                door_open=False,
            )
            save_state(
                os.path.join(args.out, "block_caving_settled.png"),
                res.snapshots["settled"],
                scene,
                f"settled, t0 = {res.t_open:.2f} s (door closed)",
                door_open=False,
            )
            rep = reports[-1]
            save_state(
                os.path.join(args.out, "block_caving_arch.png"),
                res.snapshots["final"],
                scene,
                f"{label}: t - t0 = {res.times[-1] - res.t_open:.2f} s",
                arch=rep["arch"],
            )
        else:
            if "1" not in chosen:
                save_state(
                    os.path.join(args.out, "block_caving_initial.png"),
                    res.snapshots["initial"],
                    scene,
                    "initial state (loose grains)",
                    door_open=False,
                )
            snap = _flow_snapshot(res)
            save_state(
                os.path.join(args.out, "block_caving_flow.png"),
                snap,
                scene,
                f"{label}: sustained flow, t - t0 = {snap.time - res.t_open:.2f} s",
            )
            save_state(
                os.path.join(args.out, "block_caving_flow_final.png"),
                res.snapshots["final"],
                scene,
                f"{label}: t - t0 = {res.times[-1] - res.t_open:.2f} s",
            )
    save_curves(os.path.join(args.out, "block_caving_discharge.png"), results)
    print(f"figures in {os.path.abspath(args.out)}; total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
