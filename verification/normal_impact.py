"""Case ``normal_impact``: restitution of the linear spring-dashpot contact (disk-disk, disk-wall).

Setup. Two equal disks (radius 5 mm, density 2700 kg/m^3, thickness 1 m, no bonds, rotation
off, no gravity) approach head on at a relative speed of 1 m/s; and one disk falls at 1 m/s
onto a static `solid.Wall`. The contact law is `solid.ContactLaw.with_restitution` with
``kn = 1e8 N/m`` (peak overlap about 1 % of the radius), no shear stiffness, and the normal
dashpot set from the target restitution ``e`` through the reduced mass ``m* = m/2`` (pair) or
``m* = m`` (wall): ``zeta = -ln e / sqrt(pi^2 + ln^2 e)``
(`ContactLaw.damping_ratio_from_restitution`), the inverse of the analytic
``e = exp(-zeta pi / sqrt(1 - zeta^2))`` of the unclipped linear spring-dashpot. The measured
``e`` is the ratio of the separation to the approach speed once the disks have parted (free
flight before and after: exact).

Discretisation. Contacts start and end between steps, so one impact's error depends on the
phase of the first overlapping step; each measurement is the mean over ``K`` start gaps spread
uniformly over one step of approach (``(k + 1/2) v dt / K``), which leaves the systematic error
of the scheme: the dashpot uses the lagged half-step velocity and the spring the end-of-step
overlap. The step is swept over fractions 1, 1/2, ... of the model's default step (0.9 of the
predicted stable step, which with 6 contacts per disk gives about 5 steps per contact for the
pair and 8 for the wall). Records: ``|e_measured - e|`` at the finest step (tolerance 5e-3);
the same at the default step (report only); and the observed
order of convergence, the least-squares slope of ``log |error|`` against ``log dt`` over the
four finest steps, for e = 0.1 and 0.5 (tolerance ``|p - 1| <= 0.35``: first order). At e = 0.9
the error is below the phase noise already at the default step and gives no order.

Expected runtime: small about 3 s (e = 0.1, 0.5, 0.9; six steps down to 1/32; K = 8), full
about 2 min (e = 0.1 ... 0.9 in steps of 0.2; seven steps down to 1/64; K = 16; a plot of error
against step) on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np

from particle_lattice import geometry, solid

from . import _fracture as fr
from ._harness import Record, format_table, timed

CASE = "normal_impact"
RADIUS = 5e-3  # [m]
DENSITY = 2700.0  # [kg/m^3]
KN = 1e8  # contact normal stiffness [N/m]
SPEED = 1.0  # approach speed [m/s]
TOL_FINE = 5e-3  # |e_measured - e| at the finest step
TOL_ORDER = 0.35  # |observed order - 1|


def _model(restitution: float, wall: bool, gap: float):
    """The two-disk (or disk-wall) model with the given start gap [m]; returns (model, m*)."""
    if wall:
        pos = np.array([[0.0, RADIUS + gap]])
    else:
        pos = np.array([[0.0, 0.0], [2.0 * RADIUS + gap, 0.0]])
    pk = geometry.Packing(pos, np.full(pos.shape[0], RADIUS))
    particles = solid.Particles.from_packing(pk, DENSITY, fr.THICKNESS)
    m = float(particles.mass[0])
    m_star = m if wall else 0.5 * m
    law = solid.ContactLaw.with_restitution(KN, 0.0, 30.0, restitution, m_star)
    if wall:
        particles.velocity[0] = (0.0, -SPEED)
        opts = {"walls": [solid.Wall((-1.0, 0.0), (1.0, 0.0))], "wall_law": law}
    else:
        particles.velocity[0] = (0.5 * SPEED, 0.0)
        particles.velocity[1] = (-0.5 * SPEED, 0.0)
        opts = {"contact_law": law}
    bonds, table = fr.no_bonds()
    model = solid.LatticeModel(particles, bonds, table, rotation=False, gravity=(0.0, 0.0), **opts)
    return model, m_star


def measure(restitution: float, wall: bool, fraction: float, phases: int):
    """Phase-averaged measured restitution at ``fraction`` of the default step.

    Returns
    -------
    mean, std : float
        Mean and standard deviation of ``e`` over the ``phases`` start gaps [-].
    dt : float
        The step [s].
    steps_per_contact : float
        Analytic contact duration ``pi / omega_d`` over the step [-].
    """
    model, m_star = _model(restitution, wall, 0.0)
    dt = fraction * model.time_step
    zeta = solid.ContactLaw.damping_ratio_from_restitution(restitution)
    duration = np.pi / (np.sqrt(KN / m_star) * np.sqrt(1.0 - zeta * zeta))
    out = []
    for k in range(phases):
        model, _ = _model(restitution, wall, (k + 0.5) / phases * SPEED * dt)
        model.set_time_step(dt)
        model.step(int(1.5 * duration / dt) + 4)
        v = model.particles.velocity
        out.append(v[0, 1] / SPEED if wall else (v[1, 0] - v[0, 0]) / SPEED)
    return float(np.mean(out)), float(np.std(out)), dt, duration / dt


def observed_order(fractions, errors, n_fit: int = 4) -> float:
    """Least-squares slope of ``log |error|`` against ``log dt`` over the ``n_fit`` finest."""
    f = np.log(np.asarray(fractions[-n_fit:]))
    e = np.log(np.abs(np.asarray(errors[-n_fit:])))
    return float(np.polyfit(f, e, 1)[0])


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    small = size == "small"
    targets = (0.1, 0.5, 0.9) if small else (0.1, 0.3, 0.5, 0.7, 0.9)
    n_frac = 6 if small else 7
    fractions = [0.5**k for k in range(n_frac)]
    phases = 8 if small else 16
    records: list[Record] = []
    curves = {}
    for wall in (False, True):
        config = "disk-wall" if wall else "disk-disk"
        for e in targets:
            with timed() as tm:
                res = [measure(e, wall, f, phases) for f in fractions]
            means = [r[0] for r in res]
            errors = [m - e for m in means]
            curves[(config, e)] = errors
            base = {
                "configuration": config, "target_restitution": e, "kn_N_per_m": KN,
                "approach_speed_m_s": SPEED, "phases": phases, "dt_fractions": fractions,
                "default_dt_s": res[0][2], "steps_per_contact_default": res[0][3],
                "measured_mean": means, "measured_std_over_phases": [r[1] for r in res],
                "damping_ratio": solid.ContactLaw.damping_ratio_from_restitution(e),
            }  # fmt: skip
            wall_s = tm["wall_s"]
            records.append(Record(
                CASE, base, f"{config} e={e:g}: |e_meas - e| at dt/{1 / fractions[-1]:g}",
                abs(errors[-1]), TOL_FINE, wall_s,
            ))  # fmt: skip
            records.append(Record(
                CASE, base, f"{config} e={e:g}: |e_meas - e| at default dt",
                abs(errors[0]), None, 0.0,
            ))  # fmt: skip
            if e in (0.1, 0.5):
                p = observed_order(fractions, errors)
                records.append(Record(
                    CASE, {**base, "observed_order": p},
                    f"{config} e={e:g}: |observed order - 1| (order {p:.2f})",
                    abs(p - 1.0), TOL_ORDER, 0.0,
                ))  # fmt: skip
    if not small:
        _plot(fractions, curves)
    return records


def _plot(fractions, curves) -> None:
    fig, ax = fr.figure()
    for (config, e), errors in curves.items():
        ls = "-" if config == "disk-disk" else "--"
        ax.loglog(fractions, np.abs(errors), ls, marker="o", ms=3, label=f"{config} e={e:g}")
    ref = np.asarray(fractions)
    ax.loglog(ref, 0.05 * ref, ":", color="k", label="first order")
    ax.set_xlabel("dt / default dt")
    ax.set_ylabel("|e measured - e| (mean over start phases)")
    ax.set_title("Linear spring-dashpot restitution: error against step")
    ax.legend(fontsize=7, ncol=2)
    print("plot:", fr.save_plot(fig, "normal_impact_restitution_error.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
