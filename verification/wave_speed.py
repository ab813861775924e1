"""Cases ``wave_speed_p`` and ``wave_speed_s``: plane waves in the triangular lattice.

Setup. A plane wave travelling along x (a bond direction) in an infinite triangular lattice
depends on x only, so every row moves like every other row of the same parity, and the lattice
reduces exactly to a two-row cell that is periodic in y. The engine has no periodic boundaries,
so the cell is built as a two-row strip (``triangular_lattice(nx, 2, r)``) in which each
diagonal bond stands for its two periodic images (the up and the down neighbour at the same
x offset) and gets twice the stiffness (``2 Kn, 2 Ks, 2 Kr``). This is exact, not an
approximation, once the degrees of freedom that the mirror symmetry ``y -> -y`` decouples are
held: the longitudinal (P) branch along x moves ``u_x`` only (``u_y`` and ``theta`` held at
zero), the transverse (S) and rotational branches move ``u_y`` and ``theta`` only (``u_x``
held). For those fields the two images contribute the same force on the free DOFs and the same
moment, so the strip is the periodic lattice, with rotations on, ``Kr = Ks`` non-zero and
viscosity off. Top and bottom edges thus play no role at all; only the two ends of the strip
do, and every measurement below ends before an end's disturbance reaches the measured region.

1. Pulse speed. A Gaussian velocity pulse (FWHM of W spacings, amplitude 1e-6 of the wave
   speed; for S the spin is set to the local rotation rate ``1/2 dv_y/dx`` so that the optical
   branch is hardly excited) splits into two halves; the kinetic-energy centroid of the part
   ahead of ``x0 + W`` is fitted by a straight line in time once that half has left the
   source region. Its slope (the energy-weighted group velocity) is compared with the
   long-wave closed form ``c_p``, ``c_s`` of `solid.continuum.triangular_lattice_moduli`;
   tolerance 1 % for W >= 10 spacings. The pulse width is the resolution of the
   speed-against-error study (W = 10, 20, 40, 80 at full size): the error is the lattice
   dispersion, ``~ d^2 / W^2``, and the cost grows as ``W^2``.
2. Phase velocity. A standing Bloch wave ``Re(U e^{i k x})`` with the mode shape ``U`` (ux for
   P, (uy, theta) for S) of `solid.continuum.triangular_dynamical_matrix` is launched through
   the velocities at wavelengths 20, 8 and 4 spacings. In the interior every DOF then moves as
   ``sin(Omega t)``; ``cos(Omega dt)`` is fitted from the three-term recurrence
   ``a_{n+1} + a_{n-1} = 2 cos(Omega dt) a_n`` of a window sum, and the leapfrog's known time
   dispersion is removed with ``omega = (2/dt) sin(Omega dt/2)``. ``omega / k`` is compared
   with `solid.continuum.triangular_dispersion` (tolerance 1e-6, set by the amplitude's
   geometric nonlinearity); the raw ``Omega / k`` error is reported too.

Material: `verification._dynamics.rock` (E = 60 GPa, nu = 0.25 plane stress, Kr = Ks),
r = 5 mm. Expected runtime: small about 3 s (W = 10 only), full about 30 s on a loaded
2-core machine.
"""

from __future__ import annotations

import math

import numpy as np

from particle_lattice import geometry
from particle_lattice.solid import continuum

from . import _dynamics as dyn
from ._harness import Record, format_table, timed

CASE = ("wave_speed_p", "wave_speed_s")

AMPLITUDE = 1e-6  # peak particle speed / wave speed [-]
PULSE_TOLERANCE = 1e-2
PHASE_TOLERANCE = 1e-6
WAVELENGTHS = (20.0, 8.0, 4.0)  # [spacings]


def strip_model(nx: int, polarisation: str, mp):
    """Two-row periodic-equivalent strip of ``nx`` columns for P (``"p"``) or S (``"s"``).

    Returns
    -------
    LatticeModel
        Rotation on, viscosity off; ``u_y, theta`` held for P, ``u_x`` held for S.
    """
    r = mp.radius
    pk = geometry.triangular_lattice(nx, 2, r)
    pairs = geometry.find_bonds(pk, 1e-6)
    y = pk.position[:, 1]
    diagonal = np.abs(y[pairs[:, 1]] - y[pairs[:, 0]]) > 0.5 * r
    model = dyn.build_model(
        pk, [dyn.elastic_class(mp), dyn.elastic_class(mp, 2.0)], diagonal.astype(np.int64),
        pairs, mp.particle_density, rotation=True, viscosity=False, check_interval=1000,
    )  # fmt: skip
    everything = np.arange(model.particles.n)
    model.hold(everything, "yr" if polarisation == "p" else "x")
    return model


def pulse_speed(polarisation: str, width: float, mp, moduli) -> tuple[float, dict]:
    """Energy-centroid speed of a Gaussian pulse of FWHM ``width`` spacings [m/s].

    Returns
    -------
    speed : float
        Fitted centroid speed [m/s].
    info : dict
        Particles, steps and the fit window.
    """
    d = 2.0 * mp.radius
    c_ref = moduli.p_wave_speed if polarisation == "p" else moduli.s_wave_speed
    sigma = width * d / (2.0 * math.sqrt(2.0 * math.log(2.0)))
    length = max(60.0 * sigma, 200.0 * d)
    nx = int(math.ceil(length / d))
    model = strip_model(nx, polarisation, mp)
    p = model.particles
    x = p.position[:, 0].copy()
    x0 = 0.4 * length
    g = np.exp(-0.5 * ((x - x0) / sigma) ** 2)
    v0 = AMPLITUDE * c_ref
    if polarisation == "p":
        p.velocity[:, 0] = v0 * g
    else:
        p.velocity[:, 1] = v0 * g
        p.spin[:] = -0.5 * v0 * (x - x0) / sigma**2 * g
    model.invalidate()
    x_cut = x0 + width * d
    t_start = (width * d + 4.0 * sigma) / c_ref
    t_end = (length - 6.0 * sigma - x0) / c_ref
    dt = model.time_step
    n_start = int(t_start / dt)
    n_samples = 40
    chunk = max(1, int((t_end - t_start) / dt / n_samples))
    model.step(n_start)
    times, centroids = [], []
    ahead = x > x_cut
    for _ in range(n_samples):
        model.step(chunk)
        e = 0.5 * p.mass * np.sum(p.velocity**2, axis=1) + 0.5 * p.inertia * p.spin**2
        e = e[ahead]
        times.append(model.time)
        centroids.append(float(np.sum(e * p.position[ahead, 0]) / np.sum(e)))
    slope = float(np.polyfit(np.array(times), np.array(centroids), 1)[0])
    info = {"particles": int(p.n), "steps": int(model.step_count), "dt_s": dt,
            "fit_window_m": [float(centroids[0]), float(centroids[-1])]}  # fmt: skip
    return slope, info


def mode_shape(polarisation: str, k: float, mp):
    """Bloch mode ``U`` (ux, uy, theta) [m, m, rad per unit] and ``omega^2`` at ``(k, 0)``."""
    dyn_matrix = continuum.triangular_dynamical_matrix(
        [[k, 0.0]], mp.kn, mp.ks, mp.kr, mp.radius, mp.mass, mp.inertia
    )[0]
    w2, vec = np.linalg.eigh(dyn_matrix)
    scale = 1.0 / np.sqrt(np.array([mp.mass, mp.mass, mp.inertia]))
    shapes = vec * scale[:, None]
    ux_weight = np.abs(vec[0, :]) ** 2
    p_index = int(np.argmax(ux_weight))
    if polarisation == "p":
        idx = p_index
    else:
        others = [i for i in range(3) if i != p_index]
        idx = min(others, key=lambda i: w2[i])
    return shapes[:, idx], float(w2[idx])


def phase_velocity(polarisation: str, wavelength: float, mp) -> dict:
    """Measured and reference phase velocity of a standing Bloch wave [m/s]."""
    d = 2.0 * mp.radius
    k = 2.0 * math.pi / (wavelength * d)
    shape, _ = mode_shape(polarisation, k, mp)
    nx = 240
    model = strip_model(nx, polarisation, mp)
    p = model.particles
    x = p.position[:, 0].copy()
    y0 = p.position[:, 1].copy()
    phase = np.exp(1j * k * x)
    pattern = np.real(shape[:, None] * phase[None, :])  # (3, n)
    # normalise to a peak translational speed AMPLITUDE * c (c ~ omega/k)
    omega_ref_all = continuum.triangular_dispersion(
        [[k, 0.0]], mp.kn, mp.ks, mp.kr, mp.radius, mp.mass, mp.inertia
    )[0]
    _, w2 = mode_shape(polarisation, k, mp)
    omega_ref = float(omega_ref_all[np.argmin(np.abs(omega_ref_all - math.sqrt(w2)))])
    c_phase_ref = omega_ref / k
    dof = 0 if polarisation == "p" else 1
    peak = np.max(np.abs(pattern[dof]))
    pattern *= AMPLITUDE * c_phase_ref / peak
    if polarisation == "p":
        p.velocity[:, 0] = pattern[0]
    else:
        p.velocity[:, 1] = pattern[1]
        p.spin[:] = pattern[2]
    model.invalidate()
    centre = 0.5 * (x.min() + x.max())
    half_window = 20.0 * d
    window = np.abs(x - centre) < half_window
    weights = pattern[dof, window]
    c_max = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, mp.radius, mp.thickness, mp.particle_density
    ).p_wave_speed
    t_clean = 0.6 * (centre - x.min() - half_window) / c_max
    n = int(t_clean / model.time_step)
    series = np.zeros(n + 1)
    for s in range(1, n + 1):
        model.step(1)
        q = p.position[window, 0] - x[window] if dof == 0 else p.position[window, 1] - y0[window]
        series[s] = float(np.dot(weights, q))
    a = series
    cos_omega_dt = float(np.dot(a[2:] + a[:-2], a[1:-1]) / (2.0 * np.dot(a[1:-1], a[1:-1])))
    dt = model.time_step
    omega_raw = math.acos(cos_omega_dt) / dt
    omega_space = 2.0 / dt * math.sqrt(0.5 * (1.0 - cos_omega_dt))
    return {
        "k_rad_per_m": k, "wavelength_spacings": wavelength, "steps": n, "dt_s": dt,
        "phase_velocity_ref_m_s": c_phase_ref, "phase_velocity_m_s": omega_space / k,
        "phase_velocity_raw_m_s": omega_raw / k, "omega_dt": omega_raw * dt,
    }  # fmt: skip


def run(size: str = "full") -> list[Record]:
    """Run both cases; ``size`` ``"small"`` (W = 10 only) or ``"full"`` (W = 10..80)."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    dyn.warm_up()
    mp = dyn.rock()
    moduli = continuum.triangular_lattice_moduli(
        mp.kn, mp.ks, mp.kr, mp.radius, mp.thickness, mp.particle_density
    )
    widths = (10.0,) if size == "small" else (10.0, 20.0, 40.0, 80.0)
    records: list[Record] = []
    sweep = []
    for pol, case in (("p", "wave_speed_p"), ("s", "wave_speed_s")):
        c_ref = moduli.p_wave_speed if pol == "p" else moduli.s_wave_speed
        for w in widths:
            with timed() as tm:
                speed, info = pulse_speed(pol, w, mp, moduli)
            err = abs(speed / c_ref - 1.0)
            params = {"pulse_fwhm_spacings": w, "measured_m_s": speed, "closed_form_m_s": c_ref,
                      "wall_s": tm["wall_s"], "reading": "plane stress", **info}  # fmt: skip
            records.append(Record(case, params, "rel. error of pulse energy-centroid speed",
                                  err, PULSE_TOLERANCE, tm["wall_s"]))  # fmt: skip
            sweep.append((pol, w, err, tm["wall_s"]))
        for lam in WAVELENGTHS:
            with timed() as tm:
                res = phase_velocity(pol, lam, mp)
            ref = res["phase_velocity_ref_m_s"]
            err = abs(res["phase_velocity_m_s"] / ref - 1.0)
            raw = abs(res["phase_velocity_raw_m_s"] / ref - 1.0)
            params = {**res, "wall_s": tm["wall_s"]}
            records.append(Record(case, params,
                                  f"phase vel. vs dispersion, lambda={lam:g}d (dt removed)",
                                  err, PHASE_TOLERANCE, tm["wall_s"]))  # fmt: skip
            records.append(Record(case, params,
                                  f"phase vel. vs dispersion, lambda={lam:g}d (raw leapfrog)",
                                  raw, None, tm["wall_s"]))  # fmt: skip
    if size == "full":
        _report_sweep(sweep)
    return records


def _report_sweep(sweep) -> None:
    print("pulse speed against wall time (error = |c_measured / c_closed_form - 1|)")
    print(f"{'wave':>4} {'FWHM [d]':>9} {'error':>11} {'wall_s':>8}")
    for pol, w, err, wall in sweep:
        print(f"{pol.upper():>4} {w:>9.0f} {err:>11.3e} {wall:>8.2f}")
    fig, ax = dyn.figure()
    for pol, marker in (("p", "o"), ("s", "s")):
        rows = [(wall, err, w) for q, w, err, wall in sweep if q == pol]
        ax.loglog([r[0] for r in rows], [r[1] for r in rows], marker=marker,
                  label=f"{pol.upper()} wave")  # fmt: skip
        for wall, err, w in rows:
            ax.annotate(f"W={w:g}d", (wall, err), textcoords="offset points", xytext=(4, 4),
                        fontsize=8)  # fmt: skip
    ax.axhline(PULSE_TOLERANCE, color="grey", ls="--", lw=0.8, label="tolerance 1%")
    ax.set_xlabel("wall time [s]")
    ax.set_ylabel("relative error of the pulse speed")
    ax.set_title("Triangular lattice: pulse speed vs closed form (plane stress)")
    ax.legend()
    print("plot:", dyn.save_plot(fig, "wave_speed_error_vs_time.png"))


if __name__ == "__main__":
    print(format_table(run("full")))
