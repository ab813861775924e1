"""Case ``time_step_limit``: predicted (Gershgorin) against exact stability limit of the step.

Setup. A free triangular lattice (10 x 10 small, 30 x 30 full) of the granite-like rock of
`verification._dynamics.rock` (``Kr = Ks``), rotation on, unbreakable bonds, excited by
white-noise velocities and spins (every mode, including the top of the spectrum) of rms
``1e-6 c_p``.

1. Exact undamped limit ``2 / sqrt(lambda_max)`` of the linearised system, ``lambda_max`` of
   ``M^-1/2 K M^-1/2`` (`solid.assemble_stiffness`, `solid.mass_vector`,
   ``scipy.sparse.linalg.eigsh``). Reported: the ratio predicted / exact, which must be <= 1
   (the prediction must be conservative).
2. Runs: 0.95 x predicted (via ``set_time_step``) and 0.99 x exact must stay bounded: the
   largest relative energy balance error over the run below 1e-4. 1.01 x and 1.1 x exact must
   grow: the velocity norm ``sqrt(sum m v^2 + I w^2)`` must grow by more than 10^3 (the
   error is the inverse growth, tolerance 1e-3), or the run raises `solid.SimulationDiverged`
   (error 0). The steps above the predicted limit are set with
   ``set_time_step(dt, allow_unstable=True)``: past the guard on purpose.
3. ``set_time_step(1.01 x predicted)`` must raise `solid.UnstableTimeStep` with a message
   naming the limit (error 0 if so, 1 otherwise).
4. Viscosity on, damping ratio 0.5 (`solid.BondClass.with_damping_ratio`, reduced mass m/2):
   a run at 0.95 x the predicted damped step stays bounded (the velocity norm never exceeds
   its initial value). The energy balance of that run is reported only: the kernel books the
   viscous dissipation as ``dt v(t+dt/2) . C v(t+dt/2)`` per step, which is first-order in
   ``dt`` against the leapfrog energy and far off for strongly damped fast modes (see
   docs/verification_dynamics.md). The exact damped limit is found on a 4 x 4 (small) or
   6 x 6 (full) lattice from
   the amplification matrix of the leapfrog step with the viscous force lagged by half a step
   (as the kernel does, see `solid.timestep`)::

       v+ = v - dt M^-1 (K u + C v),   u+ = u + dt v+

   by bisection on ``dt`` for spectral radius 1 (dense eigenvalues); the same bisection with
   ``C = 0`` must reproduce ``2 / sqrt(lambda_max)``. Reported: predicted / exact damped;
   a run at 1.1 x the exact damped limit must grow.

Expected runtime: small about 8 s, full about 50 s (30 s of it the dense 6 x 6
bisection) on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh

from particle_lattice import geometry, solid
from particle_lattice.solid import continuum

from . import _dynamics as dyn
from ._harness import Record, format_table, timed

CASE = "time_step_limit"
BOUNDED_TOLERANCE = 1e-4
GROWTH_TOLERANCE = 1e-3  # inverse of the required growth factor
AMPLITUDE = 1e-6  # rms particle speed / c_p [-]


def exact_limit(model) -> float:
    """``2 / sqrt(lambda_max(M^-1/2 K M^-1/2))`` of the linearised lattice [s]."""
    p = model.particles
    k = solid.assemble_stiffness(p, model.bonds, model.classes, rotation=model.rotation)
    inv = sp.diags(1.0 / np.sqrt(solid.mass_vector(p, rotation=model.rotation)))
    lam = eigsh(inv @ k @ inv, k=1, which="LA", return_eigenvectors=False, tol=1e-12)[0]
    return 2.0 / float(np.sqrt(lam))


def _spectral_radius(dt, mk, mc):
    n = mk.shape[0]
    eye = np.eye(n)
    damp = eye - dt * mc
    g = np.block([[eye - dt * dt * mk, dt * damp], [-dt * mk, damp]])
    return float(np.max(np.abs(np.linalg.eigvals(g))))


def exact_damped_limit(model, viscous: bool, guess: float) -> float:
    """Largest stable leapfrog step of the linearised (damped) system, by bisection [s]."""
    p = model.particles
    m_inv = 1.0 / solid.mass_vector(p, rotation=model.rotation)
    k = solid.assemble_stiffness(p, model.bonds, model.classes, rotation=model.rotation)
    mk = m_inv[:, None] * k.toarray()
    if viscous:
        c = solid.assemble_damping(p, model.bonds, model.classes, rotation=model.rotation)
        mc = m_inv[:, None] * c.toarray()
    else:
        mc = np.zeros_like(mk)

    def unstable(dt):
        return _spectral_radius(dt, mk, mc) > 1.0 + 1e-7

    lo, hi = 0.5 * guess, guess
    while not unstable(hi):
        lo, hi = hi, 1.25 * hi
    while unstable(lo):
        lo *= 0.8
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return lo


def _lattice(n, mp, damping_ratio=None):
    pk = geometry.triangular_lattice(n, n, mp.radius)
    mass = mp.mass
    v, w = dyn.random_velocity(np.full(pk.n, mass), pk.radius, AMPLITUDE * _c_p(mp), seed=3)
    if damping_ratio is None:
        bc = dyn.elastic_class(mp)
    else:
        bc = solid.BondClass.with_damping_ratio(mp.kn, mp.ks, mp.kr, damping_ratio, 0.5 * mass)
    return dyn.build_model(
        pk, [bc], 0, geometry.find_bonds(pk, 1e-6), mp.particle_density, velocity=v, spin=w,
        rotation=True, viscosity=damping_ratio is not None, track_energy=True,
    )  # fmt: skip


def _c_p(mp):
    return continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, mp.radius, mp.thickness, mp.particle_density
    ).p_wave_speed


def _velocity_norm(model):
    p = model.particles
    return float(np.sqrt(np.sum(p.mass * np.sum(p.velocity**2, axis=1)) +
                         np.sum(p.inertia * p.spin**2)))  # fmt: skip


def _run(model, dt, n_steps, through_guard: bool):
    """Step at ``dt``; returns (max relative energy error, growth factor, diverged message)."""
    if through_guard:
        model.set_time_step(dt)
    else:
        model.set_time_step(dt, allow_unstable=True)  # deliberately past the guard
    v0 = _velocity_norm(model)
    worst, growth = 0.0, 1.0
    chunk = max(1, n_steps // 40)
    try:
        for _ in range(0, n_steps, chunk):
            model.step(chunk)
            worst = max(worst, dyn.relative_energy_error(model))
            growth = max(growth, _velocity_norm(model) / v0)
    except solid.SimulationDiverged as exc:
        return worst, np.inf, str(exc)
    return worst, growth, None


def run(size: str = "full") -> list[Record]:
    """Run the case at ``size`` ``"small"`` or ``"full"`` (see module docstring)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    dyn.warm_up()
    mp = dyn.rock()
    n = 10 if size == "small" else 30
    n_steps = 2000 if size == "small" else 10_000
    n_dense = 4 if size == "small" else 6
    records: list[Record] = []

    with timed() as tm:
        model = _lattice(n, mp)
        predicted = model.stable_time_step()
        exact = exact_limit(model)
    base = {"lattice": f"triangular {n}x{n}", "particles": int(model.particles.n),
            "predicted_s": predicted, "exact_s": exact, "steps": n_steps}  # fmt: skip
    records.append(Record(CASE, {**base, "wall_s": tm["wall_s"]},
                          "ratio predicted / exact undamped limit (<= 1)",
                          predicted / exact, 1.0, tm["wall_s"]))  # fmt: skip

    def bounded(label, dt, guard, mdl=None, extra=None):
        mdl = mdl if mdl is not None else _lattice(n, mp)
        with timed() as t:
            worst, growth, msg = _run(mdl, dt, n_steps, guard)
        err = worst if msg is None else np.inf
        params = {**base, **(extra or {}), "dt_s": dt, "growth": growth, "diverged": msg,
                  "wall_s": t["wall_s"]}  # fmt: skip
        records.append(Record(CASE, params, f"{label}: bounded, max |energy balance|/E0", err,
                              BOUNDED_TOLERANCE, t["wall_s"]))  # fmt: skip

    def grows(label, dt, mdl=None, extra=None, steps=None):
        mdl = mdl if mdl is not None else _lattice(n, mp)
        with timed() as t:
            _, growth, msg = _run(mdl, dt, steps or n_steps, False)
        params = {**base, **(extra or {}), "dt_s": dt, "growth": growth, "diverged": msg,
                  "wall_s": t["wall_s"]}  # fmt: skip
        records.append(Record(CASE, params, f"{label}: grows, 1 / velocity growth", 1.0 / growth,
                              GROWTH_TOLERANCE, t["wall_s"]))  # fmt: skip

    bounded("0.95 x predicted", 0.95 * predicted, True)
    bounded("0.99 x exact", 0.99 * exact, False)
    grows("1.01 x exact", 1.01 * exact)
    grows("1.1 x exact", 1.1 * exact)

    # the guard
    with timed() as t:
        guarded = _lattice(n, mp)
        try:
            guarded.set_time_step(1.01 * predicted)
            msg, err = "accepted", 1.0
        except solid.UnstableTimeStep as exc:
            msg = str(exc)
            err = 0.0 if f"{predicted:.6g}" in msg else 1.0
    records.append(Record(CASE, {**base, "message": msg, "wall_s": t["wall_s"]},
                          "set_time_step(1.01 x predicted) refused, names limit", err, 0.0,
                          t["wall_s"]))  # fmt: skip

    # viscosity on, damping ratio 0.5
    damped = _lattice(n, mp, damping_ratio=0.5)
    pred_d = damped.stable_time_step()
    with timed() as t:
        worst, growth, msg = _run(damped, 0.95 * pred_d, n_steps, True)
        rep = damped.energy()
        mech = (rep.kinetic + rep.stored) / rep.initial
    params = {**base, "damping_ratio": 0.5, "predicted_damped_s": pred_d, "dt_s": 0.95 * pred_d,
              "growth": growth, "diverged": msg, "final_energy_over_initial": mech,
              "viscous_over_initial": rep.viscous / rep.initial, "wall_s": t["wall_s"]}  # fmt: skip
    records.append(Record(CASE, params, "zeta=0.5, 0.95 x predicted: bounded, velocity growth",
                          growth, 1.0 + 1e-9, t["wall_s"]))  # fmt: skip
    records.append(Record(CASE, params, "zeta=0.5: |energy balance|/E0 (viscous bookkeeping)",
                          worst, None, t["wall_s"]))  # fmt: skip
    with timed() as t:
        small_u = _lattice(n_dense, mp)
        small_d = _lattice(n_dense, mp, damping_ratio=0.5)
        ex_u = exact_limit(small_u)
        bis_u = exact_damped_limit(small_u, False, small_u.stable_time_step())
        ex_d = exact_damped_limit(small_d, True, small_d.stable_time_step())
        pr_d = small_d.stable_time_step()
    p6 = {"lattice": f"triangular {n_dense}x{n_dense}", "exact_undamped_eigsh_s": ex_u,
          "exact_undamped_bisection_s": bis_u, "exact_damped_s": ex_d, "predicted_damped_s": pr_d,
          "predicted_undamped_s": small_u.stable_time_step(), "damping_ratio": 0.5,
          "wall_s": t["wall_s"]}  # fmt: skip
    records.append(Record(CASE, p6, "bisection vs eigsh undamped limit, rel. diff.",
                          abs(bis_u / ex_u - 1.0), 1e-6, t["wall_s"]))  # fmt: skip
    records.append(Record(CASE, p6, "ratio predicted / exact damped limit (<= 1)",
                          pr_d / ex_d, 1.0, t["wall_s"]))  # fmt: skip
    grows("zeta=0.5, 1.1 x exact damped (dense lattice)", 1.1 * ex_d,
          _lattice(n_dense, mp, damping_ratio=0.5),
          {"lattice": f"triangular {n_dense}x{n_dense}", "exact_damped_s": ex_d},
          steps=2000)  # fmt: skip
    return records


if __name__ == "__main__":
    print(format_table(run("full")))
