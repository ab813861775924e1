"""Case ``sliding_block``: a bonded block on an inclined wall, stick and Coulomb sliding.

Setup. A small block of unbreakable bonds (triangular lattice of ``nx x ny`` disks of radius
5 mm, density 2700 kg/m^3, thickness 1 m; bonds ``Kn = 1e7 N/m``, ``Ks = Kr = Kn/2``, with
viscosities of 0.3 of critical damping on the pair reduced mass: undamped, the 10 x 5 block
develops a friction-excited rocking vibration that lifts disks off the wall, and its sliding
acceleration comes out 3-18 % high) rests
with its bottom row on a long horizontal `solid.Wall` (the wall friction acts on the disks that
touch it: the bottom row). The wall law is a linear spring-dashpot (``kn = 1e7 N/m``,
``ks = kn/2``, restitution 0.3 on the mass of one disk) with friction angle ``phi = 30 deg``.
Instead of tilting the wall, gravity (9.81 m/s^2) is rotated: ``g = 9.81 (sin b, -cos b)``, so
the wall is the slope and +x points down it. The block starts exactly touching (overlap 0),
settles for 0.02 s under gravity normal to the wall, then the inclination is ramped linearly
from 0 to ``b`` over 0.05 s (a slow tilt, many contact periods, so the shear springs load
without overshoot) and held for 0.1 s. The stiffnesses are chosen soft (time step about 28 us)
because the result does not depend on them; no local damping.

Measures. Below the friction angle (stick), the block's centre-of-mass displacement along the
slope over the whole tilt and hold, divided by the slip distance ``a t^2 / 2`` the block would
cover in the hold time at the analytic acceleration of the steepest sliding inclination run
(tolerance 1e-3: stick). Above it (slide), the acceleration from a least-squares quadratic fit
of the centre-of-mass position over the hold (after 0.02 s of settling transient), against the
analytic ``a = g (sin b - tan(phi) cos b)`` of a rigid block with Coulomb friction (relative
error, tolerance 2 %).

Expected runtime: small about 1 s (6 x 3 block, b = 20 and 40 deg), full about 5 s (10 x 5
block, b = 10, 20, 28, 32, 40, 50, 60 deg, plus a plot of the displacement histories).
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "sliding_block"
RADIUS = 5e-3  # [m]
DENSITY = 2700.0  # [kg/m^3]
KN = 1e7  # bond and wall normal stiffness [N/m]
G = 9.81  # [m/s^2]
PHI = 30.0  # wall friction angle [deg]
SETTLE = 0.02  # [s]
RAMP = 0.05  # [s]
HOLD = 0.1  # [s]
TRANSIENT = 0.02  # skipped at the start of the hold before the fit [s]
TOL_STICK = 1e-3
BOND_DAMPING = 0.3  # critical-damping ratio of the block's bonds [-]
TOL_ACCEL = 0.02


def analytic_acceleration(beta_deg: float) -> float:
    """``g (sin b - tan(phi) cos b)`` [m/s^2] (negative: the block sticks)."""
    b = np.radians(beta_deg)
    return float(G * (np.sin(b) - np.tan(np.radians(PHI)) * np.cos(b)))


def simulate(beta_deg: float, nx: int, ny: int):
    """Settle, tilt to ``beta_deg`` and hold; returns (times [s], x_com [m], info)."""
    pk = geometry.triangular_lattice(nx, ny, RADIUS, origin=(0.0, RADIUS))
    m_disk = DENSITY * np.pi * RADIUS**2 * fr.THICKNESS
    bond = solid.BondClass.with_damping_ratio(KN, 0.5 * KN, 0.5 * KN, BOND_DAMPING, 0.5 * m_disk)
    law = solid.ContactLaw.with_restitution(KN, 0.5 * KN, PHI, 0.3, m_disk)
    model = solid.LatticeModel.from_packing(
        pk, bond, DENSITY, fr.THICKNESS, walls=[solid.Wall((-1.0, 0.0), (10.0, 0.0))],
        wall_law=law, gravity=(0.0, -G),
    )  # fmt: skip
    dt = model.time_step
    model.step(int(SETTLE / dt))
    mass = model.particles.mass
    n = int((RAMP + HOLD) / dt)
    chunk = max(1, n // 500)
    times, xs = [], []
    t_start = model.time
    x0 = float(np.average(model.particles.position[:, 0], weights=mass))
    done = 0
    while done < n:
        frac = min(1.0, (model.time - t_start) / RAMP)
        b = np.radians(beta_deg) * frac
        model.gravity = (G * np.sin(b), -G * np.cos(b))
        k = min(chunk, n - done)
        model.step(k)
        done += k
        times.append(model.time - t_start)
        xs.append(float(np.average(model.particles.position[:, 0], weights=mass)) - x0)
    info = {
        "block": f"{nx} x {ny} triangular, {model.particles.n} disks, {model.bonds.n} bonds",
        "beta_deg": beta_deg, "phi_deg": PHI, "dt_s": dt, "steps": model.step_count,
        "settle_s": SETTLE, "ramp_s": RAMP, "hold_s": HOLD,
    }  # fmt: skip
    return np.array(times), np.array(xs), info


def fitted_acceleration(times, xs) -> float:
    """Acceleration [m/s^2] of a quadratic fit of ``xs`` over the hold after the transient."""
    sel = times >= RAMP + TRANSIENT
    return float(2.0 * np.polyfit(times[sel], xs[sel], 2)[0])


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    small = size == "small"
    nx, ny = (6, 3) if small else (10, 5)
    betas = (20.0, 40.0) if small else (10.0, 20.0, 28.0, 32.0, 40.0, 50.0, 60.0)
    runs = {}
    for b in betas:
        with timed() as tm:
            runs[b] = simulate(b, nx, ny)
        runs[b][2]["wall_s"] = tm["wall_s"]
    slide = [b for b in betas if b > PHI]
    a_ref = analytic_acceleration(max(slide))
    slip_ref = 0.5 * a_ref * HOLD**2
    records: list[Record] = []
    for b in betas:
        times, xs, info = runs[b]
        a_th = analytic_acceleration(b)
        if b < PHI:
            disp = float(np.max(np.abs(xs)))
            records.append(Record(
                CASE, {**info, "max_displacement_m": disp, "reference_slip_m": slip_ref,
                       "reference_beta_deg": max(slide)},
                f"stick b={b:g}: max |dx| / slip at b={max(slide):g} in hold",
                disp / slip_ref, TOL_STICK, info["wall_s"],
            ))  # fmt: skip
        else:
            a = fitted_acceleration(times, xs)
            records.append(Record(
                CASE, {**info, "acceleration_m_s2": a, "analytic_m_s2": a_th},
                f"slide b={b:g}: |a - g(sin b - tan phi cos b)| / a",
                abs(a - a_th) / a_th, TOL_ACCEL, info["wall_s"],
            ))  # fmt: skip
    if not small:
        _plot(runs)
    return records


def _plot(runs) -> None:
    fig, ax = fr.figure()
    for b, (times, xs, _) in runs.items():
        ax.plot(times, xs * 1e3, label=f"b = {b:g} deg")
        if b > PHI:
            t = times[times >= RAMP]
            sel = times >= RAMP + TRANSIENT
            x1 = xs[sel][0]
            t1 = times[sel][0]
            v1 = np.gradient(xs, times)[sel][0]
            a = analytic_acceleration(b)
            ref = x1 + v1 * (t - t1) + 0.5 * a * (t - t1) ** 2
            ax.plot(t, ref * 1e3, "k:", lw=0.8)
    ax.axvline(RAMP, color="grey", lw=0.6)
    ax.set_xlabel("time since tilt start [s]")
    ax.set_ylabel("centre-of-mass displacement down the slope [mm]")
    ax.set_title(f"Bonded block on a wall, phi = {PHI:g} deg (dotted: analytic from fit start)")
    ax.legend(fontsize=8)
    print("plot:", fr.save_plot(fig, "sliding_block_displacement.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
