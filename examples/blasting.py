"""Run the blasting examples and print what docs/blasting.md says to read in them.

    python examples/blasting.py [--out FOLDER] [--quick]

1. ``single-hole`` at three peak pressures: crushed-zone radius beside Kanchibotla's
   ``r0 sqrt(P / UCS)``, the number of cracks crossing rings around the hole, crack length.
2. ``two-holes`` fired together and 0.1 ms apart: the broken share of the web between them.
3. ``bench-blast`` with and without its joints: burden velocity, energy balance, and the
   fragment sizes against the Kuz-Ram prediction for the same design (docs/fragmentation.md),
   with a figure of the passing curves.
4. ``bench-section`` (the vertical section) at three particle sizes (coarse, medium, fine):
   disks, run time, burden velocity, fines share, x50 and x80 by equivalent diameter and by
   largest extent, Rosin-Rammler n and R^2, beside Kuz-Ram; the finest resolved fragment
   (two disks) is the resolution limit. ``--only section --sizes coarse,medium`` runs a part.

Every figure printed is measured on the run it names; ``--quick`` shortens the runs (a smoke
test, not the figures of the docs).
"""

from __future__ import annotations

import argparse
import math
import os
import time
import tomllib

import numpy as np

from particle_lattice import coupling, solid
from particle_lattice.coupling import blast as bl
from particle_lattice.coupling import fragmentation as fr
from particle_lattice.coupling.examples import example_text
from particle_lattice.coupling.sweep import _dump_toml, _set_key


def _scene(name: str, changes: dict, quick: bool) -> tuple:
    data = tomllib.loads(example_text(name))
    for key in [k for k in changes if changes[k] is None]:
        data.pop(key)  # a table left out (the joints)
    changes = {k: v for k, v in changes.items() if v is not None}
    for key, value in changes.items():
        _set_key(data, key, value)
    if quick:
        data["run"]["end_time"] = data["run"]["end_time"] / 5
    text = _dump_toml(data)
    return coupling.parse_scene(text), text


def _run(name: str, changes: dict, out: str, tag: str, quick: bool):
    scene, text = _scene(name, changes, quick)
    t0 = time.perf_counter()
    run = coupling.SceneRun(scene, text, os.path.join(out, f"{name}-{tag}.h5"))
    run.run()
    return run, time.perf_counter() - t0


def _ucs(material) -> float:
    phi = math.radians(material.friction_angle)
    return 2 * material.cohesion * math.cos(phi) / (1 - math.sin(phi))


def single_hole(out: str, quick: bool) -> None:
    """Crushed zone and cracks of `single-hole` at three peak pressures."""
    print("\n## single-hole: crushed zone and radial cracks")
    print("peak [GPa] | crushed r [m] (Kanchibotla) | cracks at 2, 3, 4, 6, 8 r0 | length [m]"
          " | tip speed [m/s] | separated | balance/work | wall [s]")  # fmt: skip
    for peak in (0.4e9, 0.8e9, 1.6e9):
        run, wall = _run("single-hole", {"blast.peak": peak}, out, f"{peak / 1e9:g}GPa", quick)
        m, h = run.sim.model, run.sim.holes[0]
        spacing = 2 * float(np.median(m.particles.radius))
        d = bl.hole_damage(
            m.particles.position, m.bonds.i, m.bonds.j, m.bonds.state == solid.SEPARATED,
            h.hole.centre, h.hole.radius, spacing,
        )  # fmt: skip
        kan = bl.crushed_zone_radius_kanchibotla(h.hole.radius, peak, _ucs(run.scene.material))
        e = m.energy()
        counts = ", ".join(str(int(c)) for c in d.crack_count[1:])
        sep = int(np.count_nonzero(m.bonds.state == solid.SEPARATED))
        # the cracks against time from the frames: the speed of the farthest crack tip over
        # the first half of the run
        with coupling.open_results(run.path) as res:
            hist = bl.damage_history(res, h.hole.centre, h.hole.radius, spacing)
        half = max(2, hist["time"].size // 2)
        speed = np.polyfit(hist["time"][1:half], hist["crack_length"][1:half], 1)[0]
        print(f"{peak / 1e9:.1f} | {d.crushed_radius:.3f} ({kan:.3f}) | {counts} | "
              f"{d.crack_length:.3f} | {speed:.0f} | {sep} | "
              f"{e.balance_error / e.external_work:.2e} | {wall:.0f}")  # fmt: skip


def two_holes(out: str, quick: bool) -> None:
    """The web between the holes of `two-holes`, fired together and 0.1 ms apart."""
    print("\n## two-holes: the web between the holes")
    print("delay [ms] | broken share of the web | separated | wall [s]")
    for delay in (0.0, 1e-4):
        run, wall = _run(
            "two-holes", {"blastholes.1.delay": delay}, out, f"{delay * 1e3:g}ms", quick
        )
        m = run.sim.model
        a, b = (np.asarray(h.hole.centre) for h in run.sim.holes)
        r = run.sim.holes[0].hole.radius
        spacing = 2 * float(np.median(m.particles.radius))
        x0 = run.sim.link.mesh.points  # positions now
        mid = 0.5 * (x0[m.bonds.i] + x0[m.bonds.j])
        t = np.clip((mid - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
        dist = np.linalg.norm(mid - (a + t[:, None] * (b - a)), axis=1)
        web = (
            (dist < spacing)
            & (t * np.linalg.norm(b - a) > r)
            & ((1 - t) * np.linalg.norm(b - a) > r)
        )
        share = float(np.mean(m.bonds.state[web] == solid.SEPARATED))
        sep = int(np.count_nonzero(m.bonds.state == solid.SEPARATED))
        print(f"{delay * 1e3:.1f} | {share:.2f} | {sep} | {wall:.0f}")


def bench(out: str, quick: bool) -> None:
    """Burden velocity and fragments of `bench-blast`, with and without joints."""
    print("\n## bench-blast: burden velocity and fragmentation")
    design = fr.BlastDesign(**DESIGN)
    k = fr.kuz_ram(design)
    print(f"Kuz-Ram for the design (B 7 m, S 8 m, H 15 m, d 300 mm, L 11 m, ANFO, A 10): "
          f"x50 = {k.x50:.3f} m, x80 = {k.x80:.3f} m, n = {k.n:.2f}, "
          f"powder factor {k.powder_factor:.3f} kg/m^3")  # fmt: skip
    print(
        "joints | burden v mean / p90 [m/s] | x50, x80 diameter [m] | RR n, R^2 | "
        "fines | balance/work | wall [s]"
    )
    for tag, changes in (("joints", {}), ("intact", {"joints": None})):
        run, wall = _run("bench-blast", changes, out, tag, quick)
        m = run.sim.model
        x, v = m.particles.position, m.particles.velocity
        burden = (x[:, 1] > 23.5) & (x[:, 0] > 10.0) & (x[:, 0] < 38.0)
        bm = bl.burden_motion(x, v, m.particles.mass, burden, (0.0, 1.0))
        region = (x[:, 1] > 12.0) & (x[:, 0] > 8.0) & (x[:, 0] < 44.0)
        rep = fr.fragmentation_report(
            x, m.particles.radius, m.bonds.i, m.bonds.j, m.bonds.state,
            masses=m.particles.mass, region=region, design=design,
        )  # fmt: skip
        an = rep.diameter
        rr = an.rosin_rammler
        e = m.energy()
        path = os.path.join(out, f"bench-blast-{tag}-fragments.png")
        fr.plot_fragmentation(rep, path)
        n_txt = f"{rr.n:.2f}, {rr.r_squared:.3f}" if rr is not None else "-"
        print(f"{tag} | {bm.mean_velocity:.1f} / {bm.p90_velocity:.1f} | "
              f"{an.x50:.3f}, {an.x80:.3f} | {n_txt} | {rep.fines_share:.3f} | "
              f"{e.balance_error / e.external_work:.2e} | {wall:.0f}   ({path})")  # fmt: skip


#: The bench design of both bench scenes (plan view and section) for Kuz-Ram.
DESIGN = dict(
    burden=7.0, spacing=8.0, bench_height=15.0, hole_diameter=0.3, charge_length=11.0,
    explosive_density=800.0, rws=100.0, rock_factor=10.0, drilling_deviation=0.0,
)  # fmt: skip


def section_figures(run) -> tuple:
    """Burden velocity and fragments of a finished `bench-section` run.

    The burden is the rock between the first row (x = 21 m) and the free face (x = 28 m)
    above the floor (y = 5 m), its velocity along the face's outward normal ``(1, 0)``; the
    fragments are counted in the bench above the floor from 4 m behind the second row
    (x = 10 m, as ``bench`` counts the plan view's) to the face and what has left it.
    Positions are the final ones (the burden has moved a few centimetres by then).
    """
    m = run.sim.model
    x, v = m.particles.position, m.particles.velocity
    burden = (x[:, 0] > 21.5) & (x[:, 1] > 5.0)
    bm = bl.burden_motion(x, v, m.particles.mass, burden, (1.0, 0.0))
    region = (x[:, 0] > 10.0) & (x[:, 1] > 5.0)
    rep = fr.fragmentation_report(
        x, m.particles.radius, m.bonds.i, m.bonds.j, m.bonds.state,
        masses=m.particles.mass, region=region, design=fr.BlastDesign(**DESIGN),
    )  # fmt: skip
    return bm, rep


def plot_burden_velocity(path_h5: str, mass: np.ndarray, path_png: str) -> str:
    """Burden velocity along the face normal ``(1, 0)`` against time, from the frames."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rows = []
    with coupling.open_results(path_h5) as res:
        for k in range(res.n_frames):
            f = res.frame(k)
            x, v = f["particles"]["position"], f["particles"]["velocity"]
            burden = (x[:, 0] > 21.5) & (x[:, 1] > 5.0)
            bm = bl.burden_motion(x, v, mass, burden, (1.0, 0.0))
            rows.append((f["time"], bm.mean_velocity, bm.p90_velocity, bm.max_velocity))
    t, mean, p90, vmax = (np.array(c) for c in zip(*rows, strict=True))
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=110)
    ax.plot(t * 1e3, mean, label="mean (by mass)")
    ax.plot(t * 1e3, p90, label="90th percentile")
    ax.plot(t * 1e3, vmax, ":", label="largest")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("burden velocity along the face normal [m/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path_png)
    plt.close(fig)
    return path_png


def bench_section(out: str, quick: bool, sizes=("coarse", "medium", "fine")) -> None:
    """x50 / x80 of `bench-section` at three particle sizes beside Kuz-Ram."""
    from particle_lattice.coupling import plotting

    print("\n## bench-section: the vertical section at three particle sizes")
    k = fr.kuz_ram(fr.BlastDesign(**DESIGN))
    print(f"Kuz-Ram for the design: x50 = {k.x50:.3f} m, x80 = {k.x80:.3f} m, n = {k.n:.2f}")
    print(
        "size | disks | wall [s] | burden v mean / p90 [m/s] | fines | limit d / e [m] | "
        "x50, x80 diameter [m] | x50, x80 extent [m] | RR n, R^2 (diameter) | "
        "RR n, R^2 (extent) | balance/work"
    )
    for size in sizes:
        data = tomllib.loads(example_text("bench-section", size))
        if quick:
            data["run"]["end_time"] = data["run"]["end_time"] / 5
        text = _dump_toml(data)
        scene = coupling.parse_scene(text)
        path = os.path.join(out, f"bench-section-{size}.h5")
        t0 = time.perf_counter()
        run = coupling.SceneRun(scene, text, path)
        run.run()
        wall = time.perf_counter() - t0
        with coupling.open_results(path) as res:
            plotting.plot_all(res, out)
        bm, rep = section_figures(run)
        plot_burden_velocity(
            path,
            run.sim.model.particles.mass,
            os.path.join(out, f"bench-section-{size}-burden.png"),
        )
        fr.plot_fragmentation(rep, os.path.join(out, f"bench-section-{size}-fragments.png"))
        fr.plot_fragmentation(
            rep, os.path.join(out, f"bench-section-{size}-fragments-extent.png"), "extent"
        )
        e = run.sim.model.energy()

        def fit(a):
            rr = a.rosin_rammler
            return f"{rr.n:.2f}, {rr.r_squared:.3f}" if rr is not None else "-"

        d, x = rep.diameter, rep.extent
        print(f"{size} | {run.sim.model.particles.n} | {wall:.0f} | "
              f"{bm.mean_velocity:.2f} / {bm.p90_velocity:.2f} | {rep.fines_share:.3f} | "
              f"{d.resolution_limit:.3f} / {x.resolution_limit:.3f} | "
              f"{d.x50:.3f}, {d.x80:.3f} | {x.x50:.3f}, {x.x80:.3f} | {fit(d)} | {fit(x)} | "
              f"{e.balance_error / e.external_work:.2e}", flush=True)  # fmt: skip


def main(argv=None) -> int:
    """Run the three studies into ``--out``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default="blasting-results", help="folder for results and figures")
    p.add_argument("--quick", action="store_true", help="a fifth of each run (smoke test)")
    p.add_argument(
        "--only",
        choices=("single", "two", "bench", "section"),
        action="append",
        help="run only these studies (repeatable; default all)",
    )
    p.add_argument(
        "--sizes",
        default="coarse,medium,fine",
        help="sizes of bench-section, comma-separated (default coarse,medium,fine)",
    )
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    only = set(args.only or ("single", "two", "bench", "section"))
    if "single" in only:
        single_hole(args.out, args.quick)
    if "two" in only:
        two_holes(args.out, args.quick)
    if "bench" in only:
        bench(args.out, args.quick)
    if "section" in only:
        bench_section(args.out, args.quick, tuple(args.sizes.split(",")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
