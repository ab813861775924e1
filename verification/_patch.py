"""Shared machinery of the patch tests (`patch_triangular`, `patch_square`, `patch_random`).

A patch test imposes a homogeneous strain ``eps`` on the boundary particles of a bonded
packing, ``u = eps x`` with the boundary rotations held at ``theta = 0`` (the rotation of a
symmetric ``eps`` is zero), and solves for the interior statically, in one of two ways:

* **direct**: `solid.static_solve`, the linearised lattice (`solid.assemble_stiffness`, DOFs
  ``u_x, u_y, theta``) with the boundary DOFs prescribed; the interior DOFs (all three free)
  come from ``K_ff u_f = -K_fb u_b`` (`scipy.sparse.linalg.spsolve`). Bond forces follow from
  the linearised bond law (`solid.linear_bond_forces`).
* **dr** (dynamic relaxation): the real time-stepping kernel (`solid.LatticeModel` with local
  non-viscous damping). The boundary particles are held at velocity ``eps x / T`` during a ramp
  of ``T = ramp_steps dt``, then at zero velocity, and the model steps until the largest
  out-of-balance force (or torque / radius) of a free particle is below a tolerance relative to
  the RMS bond force (`out_of_balance`).

Homogenised stress (`solid.homogenised_stress`: per-particle cell average = Love-Weber formula
over a particle set ``P``)::

    sigma = 1/(A_P t) sum_{p in P} sum_{bonds c of p} (x_c - x_p) (x) f_c
          = 1/(A_P t) sum_bonds (a_i [i in P] + a_j [j in P]) n (x) F

with ``F`` the force of j on i (tension positive: ``F . n > 0``), ``n`` the unit vector from i
to j, ``a_i, a_j`` the lever arms to the contact point, ``A_P`` the area of the cells of ``P``
(lattice cell area times ``|P|`` for regular lattices, Voronoi cells for random packings) and
``t`` the thickness. Branch vectors are taken in the reference configuration (small-strain
homogenisation). Tension positive; ``sigma[a, b] = sum l_a F_b`` (not symmetrised: the
measured ``sigma_xy`` and ``sigma_yx`` are both compared).

Units SI throughout.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from particle_lattice import geometry, solid

from ._harness import Record, format_table

# --- micro parameters: a granite-like lattice ------------------------------------------------
RADIUS = 0.01  # disk radius of the regular lattices [m]
THICKNESS = 2.0 * RADIUS  # sheet thickness t = particle diameter [m]
GRANITE = {
    "young": 60e9,  # [Pa], plane-stress reading of the triangular lattice
    "poisson": 0.2,  # [-]
    "density": 2700.0,  # [kg/m^3], mass per volume of the triangular lattice
    "tensile_strength": 10e6,  # [Pa]
    "cohesion": 20e6,  # [Pa]
    "friction_angle_deg": 30.0,  # [deg]
}
ROTATIONAL_STIFFNESS_RATIO = 1.0  # Kr / Ks

# --- loadings -----------------------------------------------------------------------------------
LOADINGS = {
    "uniaxial": np.array([[1.0, 0.0], [0.0, 0.0]]),  # eps_xx = e (uniaxial strain)
    "biaxial": np.array([[1.0, 0.0], [0.0, 1.0]]),  # eps_xx = eps_yy = e
    "pure_shear": np.array([[0.0, 1.0], [1.0, 0.0]]),  # eps_xy = eps_yx = e (gamma = 2 e)
}

# --- tolerances and dynamic-relaxation settings -------------------------------------------------
STRESS_TOLERANCE = 1e-8  # relative stress error, both methods
DIRECT_AFFINE_TOLERANCE = 1e-8  # relative deviation from u = eps x, direct solve
DR_AFFINE_TOLERANCE = 1e-8  # relative deviation from u = eps x, dynamic relaxation (+/- pair)
DIRECT_STRAIN = 1e-4  # strain magnitude of the direct solve (linear: any value)
DR_STRAIN = 1e-5  # strain magnitude of the dynamic relaxation (see `dr_patch`)
LOCAL_DAMPING = 0.7  # local non-viscous damping coefficient of the DR runs
DR_FORCE_TOLERANCE = 1e-12  # stop DR when max out-of-balance force < this * RMS bond force
DR_CHECK = 100  # steps between out-of-balance checks


def micro_parameters() -> solid.MicroParameters:
    """Micro parameters of the granite-like triangular lattice (plane-stress reading).

    ``Kn, Ks, Kr`` [N/m] from `solid.triangular_micro_parameters` for E = 60 GPa, nu = 0.2,
    2700 kg/m^3, radius 0.01 m, thickness 0.02 m, ``Kr = Ks``; the same springs are used for the
    square lattice and the random packings.
    """
    return solid.triangular_micro_parameters(
        **GRANITE,
        radius=RADIUS,
        thickness=THICKNESS,
        reading="plane_stress",
        rotational_stiffness_ratio=ROTATIONAL_STIFFNESS_RATIO,
    )


def bond_class(micro: solid.MicroParameters) -> solid.BondClass:
    """Elastic bond class with the stiffnesses and (never reached) strengths of ``micro``."""
    return solid.BondClass.from_micro_parameters(micro)


def strain_tensor(loading: str, magnitude: float) -> np.ndarray:
    """Symmetric small-strain tensor (2, 2) [-] of a named loading scaled by ``magnitude``."""
    return magnitude * LOADINGS[loading]


def closed_form_stress(moduli: solid.LatticeModuli, eps: np.ndarray) -> np.ndarray:
    """``sigma = C : eps`` [Pa] of a cubic 2D sheet with ``c11, c12, c66`` (engineering shear)."""
    sxx = moduli.c11 * eps[0, 0] + moduli.c12 * eps[1, 1]
    syy = moduli.c12 * eps[0, 0] + moduli.c11 * eps[1, 1]
    sxy = 2.0 * moduli.c66 * eps[0, 1]
    return np.array([[sxx, sxy], [sxy, syy]])


def relative_stress_error(sigma: np.ndarray, reference: np.ndarray) -> float:
    """``max |sigma_ab - ref_ab| / max |ref_ab|`` over all four components [-]."""
    return float(np.abs(sigma - reference).max() / np.abs(reference).max())


def centred_lattice(kind: str, n: int, radius: float = RADIUS) -> geometry.Packing:
    """``n x n`` triangular or square lattice whose bounding box is centred on the origin.

    Centring halves the largest coordinate and with it the round-off of ``x(t) - x(0)``.
    """
    if kind == "triangular":
        span = (2.0 * radius * (n - 1) + radius, math.sqrt(3.0) * radius * (n - 1))
        return geometry.triangular_lattice(n, n, radius, origin=(-0.5 * span[0], -0.5 * span[1]))
    if kind == "square":
        half = radius * (n - 1)
        return geometry.square_lattice(n, n, radius, origin=(-half, -half))
    raise ValueError(f"kind must be 'triangular' or 'square', got {kind!r}")


def coordination(n_particles: int, bond_i: np.ndarray, bond_j: np.ndarray) -> np.ndarray:
    """Number of bonds of every particle."""
    return np.bincount(bond_i, minlength=n_particles) + np.bincount(bond_j, minlength=n_particles)


# --- homogenisation -----------------------------------------------------------------------------


def affine_error(u, position, radius, eps, interior) -> float:
    """Largest deviation from the affine field over ``interior``, relative to max ``|eps x|``.

    The deviation of particle p is ``max(|u_p - eps x_p|, r_p |theta_p|)`` (the affine rotation
    of a symmetric ``eps`` is 0); ``u`` is (n, 3) or (n, 2) (then rotations are not checked).
    """
    affine = position @ eps.T
    dev = np.linalg.norm(u[interior, :2] - affine[interior], axis=1)
    if u.shape[1] == 3:
        dev = np.maximum(dev, radius[interior] * np.abs(u[interior, 2]))
    return float(dev.max() / np.linalg.norm(affine, axis=1).max())


# --- method (a): direct sparse solve ------------------------------------------------------------


def linear_model(packing, bc, density, thickness, gap_tolerance) -> solid.LatticeModel:
    """Bond the packing (`geometry.find_bonds`) in its own order (no Morton reorder)."""
    return solid.LatticeModel.from_packing(
        packing, bc, density, thickness, gap_tolerance=gap_tolerance, reorder=False
    )


def direct_solve(model: solid.LatticeModel, boundary: np.ndarray, eps: np.ndarray):
    """Static linear solution with ``u = eps x``, ``theta = 0`` prescribed on ``boundary``.

    Returns
    -------
    u : ndarray (n, 3)
        Displacements [m] and rotations [rad] of every particle.
    force : ndarray (nb, 2)
        Linearised bond forces of j on i [N].
    residual : float
        ``max |K u|`` over the free DOFs relative to ``max |K_fb u_b|`` [-].
    """
    p = model.particles
    held = np.full((p.n, 3), np.nan)
    held[boundary, :2] = p.position[boundary] @ eps.T
    held[boundary, 2] = 0.0
    sol = solid.static_solve(model, held)
    return sol.displacement, sol.force, sol.residual


# --- method (b): dynamic relaxation with the stepping kernel ------------------------------------


def out_of_balance(model: solid.LatticeModel, free: np.ndarray) -> float:
    """Max out-of-balance force of the ``free`` particles relative to the RMS bond force [-].

    Per particle the larger of ``|sum F|`` and ``|sum torque| / r``, from the stored elastic
    bond forces and moments (the DR models have no viscosity, gravity or applied loads).
    """
    p, b = model.particles, model.bonds
    d, n, s, ai, aj = solid.linear.bond_frames(p.position, p.radius, b.i, b.j)
    fs = np.einsum("ij,ij->i", b.force, s)
    net = np.zeros((p.n, 2))
    np.add.at(net, b.i, b.force)
    np.add.at(net, b.j, -b.force)
    torque = np.zeros(p.n)
    np.add.at(torque, b.i, ai * fs + b.moment)
    np.add.at(torque, b.j, aj * fs - b.moment)
    worst = max(
        float(np.linalg.norm(net[free], axis=1).max()),
        float(np.abs(torque[free] / p.radius[free]).max()),
    )
    rms = float(np.sqrt(np.mean(np.einsum("ij,ij->i", b.force, b.force))))
    return worst / rms if rms > 0 else math.inf


@dataclass
class RelaxationResult:
    """Outcome of one dynamic-relaxation run (all arrays in the model's particle order)."""

    displacement: np.ndarray  # (n, 3): x(t) - x(0) [m] and rotation [rad]
    force: np.ndarray  # (nb, 2) stored bond forces of j on i [N]
    out_of_balance: float  # final max out-of-balance force / RMS bond force [-]
    converged: bool
    steps: int  # ramp + relaxation steps
    time_step: float  # [s]
    wall_s: float
    history: list = field(default_factory=list)  # (step, out_of_balance) every DR_CHECK steps


def relax(
    model: solid.LatticeModel,
    boundary: np.ndarray,
    free: np.ndarray,
    eps: np.ndarray,
    ramp_steps: int,
    max_steps: int,
    tolerance: float = DR_FORCE_TOLERANCE,
) -> RelaxationResult:
    """Impose ``u = eps x`` on ``boundary`` through held velocities and relax to equilibrium.

    The boundary is held (all DOFs, spin 0) at velocity ``eps x / T`` for ``ramp_steps`` steps
    (``T = ramp_steps dt``), then at zero velocity; the model then steps in chunks of
    `DR_CHECK` until `out_of_balance` is below ``tolerance`` or ``max_steps`` is reached.
    ``converged`` also requires every bond to be still intact.

    Time step: the model's default, 0.9 of its predicted stable step. Local damping
    ``-alpha |F| sign(v)`` raises the effective stiffness of a mode moving against its force to
    ``(1 + alpha) K``; the highest modes are in that phase at every step, so the leapfrog limit
    is ``2 / sqrt((1 + alpha) lambda_max)``, which `solid.LatticeModel.stable_time_step`
    includes (before it did, the default step was 1.002 times the damped limit at alpha = 0.7
    on the 20 x 20 triangular patch and the rotational Nyquist mode grew by about 1.1 per
    step; this case found it).
    """
    t0 = time.perf_counter()
    p = model.particles
    x0 = p.position.copy()
    model.hold(boundary, "all")
    model.set_time_step(solid.DEFAULT_SAFETY * model.stable_time_step())
    ramp_time = ramp_steps * model.time_step
    model.hold(boundary, "all", velocity=(x0[boundary] @ eps.T) / ramp_time)
    model.step(ramp_steps)
    model.hold(boundary, "all")
    history = []
    steps = ramp_steps
    ratio = out_of_balance(model, free)
    while ratio >= tolerance and steps < max_steps and model.intact_fraction() == 1.0:
        model.step(DR_CHECK)
        steps += DR_CHECK
        ratio = out_of_balance(model, free)
        history.append((steps, ratio))
    displacement = np.column_stack([p.position - x0, p.angle])
    return RelaxationResult(
        displacement=displacement,
        force=model.bonds.force.copy(),
        out_of_balance=ratio,
        converged=bool(ratio < tolerance and model.intact_fraction() == 1.0),
        steps=steps,
        time_step=model.time_step,
        wall_s=time.perf_counter() - t0,
        history=history,
    )


# --- the regular-lattice cases ------------------------------------------------------------------

LATTICE = {
    "triangular": (6, solid.triangular_lattice_moduli),
    "square": (4, solid.square_lattice_moduli),
}

# Sizes: (direct n x n, DR n x n, DR ramp steps, DR max steps)
REGULAR_SIZES = {
    "small": {"direct": 20, "dr": 20, "ramp": 1000, "max_steps": 20_000},
    "full": {"direct": 40, "dr": 40, "ramp": 2000, "max_steps": 80_000},
}


def regular_case(case: str, lattice: str, size: str = "full") -> list[Record]:
    """Records of the patch test on an ``n x n`` regular lattice (both methods, 3 loadings)."""
    if size not in REGULAR_SIZES:
        raise ValueError(f"size must be one of {tuple(REGULAR_SIZES)}, got {size!r}")
    cfg = REGULAR_SIZES[size]
    micro = micro_parameters()
    bc = bond_class(micro)
    full, moduli_of = LATTICE[lattice]
    moduli = moduli_of(micro.kn, micro.ks, micro.kr, RADIUS, THICKNESS, micro.particle_density)
    common = {
        "lattice": lattice,
        "radius_m": RADIUS,
        "thickness_m": THICKNESS,
        "kn": micro.kn,
        "ks": micro.ks,
        "kr": micro.kr,
        "c11": moduli.c11,
        "c12": moduli.c12,
        "c66": moduli.c66,
        "boundary": "particles with fewer than full coordination; u = eps x, theta = 0",
    }
    records = []
    for loading in LOADINGS:
        records += _regular_direct(case, lattice, loading, cfg, micro, bc, full, moduli, common)
    for loading in LOADINGS:
        records += _regular_dr(case, lattice, loading, cfg, micro, bc, full, moduli, common)
    return records


def _regular_direct(case, lattice, loading, cfg, micro, bc, full, moduli, common):
    t0 = time.perf_counter()
    n = cfg["direct"]
    pk = centred_lattice(lattice, n)
    system = linear_model(pk, bc, micro.particle_density, THICKNESS, 1e-6)
    p, b = system.particles, system.bonds
    coord = coordination(p.n, b.i, b.j)
    boundary = np.flatnonzero(coord < full)
    interior = np.flatnonzero(coord == full)
    eps = strain_tensor(loading, DIRECT_STRAIN)
    u, force, residual = direct_solve(system, boundary, eps)
    area = interior.size * moduli.cell_area
    sigma = solid.homogenised_stress(system, interior, area, THICKNESS, force=force)
    reference = closed_form_stress(moduli, eps)
    wall = time.perf_counter() - t0
    params = dict(
        common, loading=loading, method="direct", n=f"{n}x{n}", particles=p.n, bonds=b.n,
        interior_particles=int(interior.size), strain=DIRECT_STRAIN,
        rotation_dofs="boundary theta = 0 prescribed, interior theta free",
        linear_residual=residual, sigma_measured=sigma.tolist(), sigma_closed=reference.tolist(),
    )  # fmt: skip
    return [
        Record(case, params, f"{loading} direct: max rel. stress err vs C:eps",
               relative_stress_error(sigma, reference), STRESS_TOLERANCE, wall),
        Record(case, params, f"{loading} direct: max rel. dev. from affine u",
               affine_error(u, p.position, p.radius, eps, interior), DIRECT_AFFINE_TOLERANCE,
               wall),
    ]  # fmt: skip


def dr_patch(packing, micro, bc, eps, boundary_of, ramp_steps, max_steps, gap_tolerance=1e-6):
    """Dynamic relaxation under ``+eps`` and ``-eps``; returns the odd part and both runs.

    The measured response is ``R = (R(+eps) - R(-eps)) / 2`` (displacements and bond forces):
    every even-order term in the strain cancels exactly, so the geometric nonlinearity of the
    co-rotational kernel enters at relative order ``e^2`` only. A single run has a relative
    stress error of order ``e`` (measured 0.5 e in pure shear on the triangular lattice, 1.0 e
    on the square one: second-order normal stresses under shear), while the round-off of
    ``x(t) - x(0)`` (about 1e-16 |x| per step, accumulated) limits the affine check to about
    ``1e-15 m / (e |x|)``; no single strain gets both below 1e-8. With the pair at
    ``e = 1e-5`` both terms are below 1e-9 (see docs/verification_patch.md).

    ``boundary_of(model)`` returns ``(boundary, free)`` index arrays in the model's order.
    """
    runs = []
    for sign in (1.0, -1.0):
        model = solid.LatticeModel.from_packing(
            packing, bc, micro.particle_density, THICKNESS, gap_tolerance=gap_tolerance,
            local_damping=LOCAL_DAMPING, viscosity=False,
        )  # fmt: skip
        boundary, free = boundary_of(model)
        x0 = model.particles.position.copy()
        runs.append(relax(model, boundary, free, sign * eps, ramp_steps, max_steps))
    displacement = 0.5 * (runs[0].displacement - runs[1].displacement)
    force = 0.5 * (runs[0].force - runs[1].force)
    return displacement, force, runs, model, x0, boundary, free


def _regular_dr(case, lattice, loading, cfg, micro, bc, full, moduli, common):
    t0 = time.perf_counter()
    n = cfg["dr"]
    pk = centred_lattice(lattice, n)
    eps = strain_tensor(loading, DR_STRAIN)

    def boundary_of(model):
        coord = coordination(model.particles.n, model.bonds.i, model.bonds.j)
        return np.flatnonzero(coord < full), np.flatnonzero(coord == full)

    u, force, runs, model, x0, boundary, free = dr_patch(
        pk, micro, bc, eps, boundary_of, cfg["ramp"], cfg["max_steps"]
    )
    p, b = model.particles, model.bonds
    area = free.size * moduli.cell_area
    reference = closed_form_stress(moduli, eps)

    def stress(f):
        return solid.homogenised_stress(model, free, area, THICKNESS, force=f, position=x0)

    sigma = stress(force)
    one_sided_stress = relative_stress_error(stress(runs[0].force), reference)
    one_sided_affine = affine_error(runs[0].displacement, x0, p.radius, eps, free)
    wall = time.perf_counter() - t0
    params = dict(
        common, loading=loading, method="dynamic_relaxation", n=f"{n}x{n}", particles=p.n,
        bonds=b.n, interior_particles=int(free.size), strain=DR_STRAIN,
        strain_pair="(+eps, -eps), odd part", local_damping=LOCAL_DAMPING,
        time_step_s=runs[0].time_step, ramp_steps=cfg["ramp"],
        steps=[r.steps for r in runs], out_of_balance=[r.out_of_balance for r in runs],
        out_of_balance_tolerance=DR_FORCE_TOLERANCE, converged=[r.converged for r in runs],
        one_sided_stress_error=one_sided_stress, one_sided_affine_error=one_sided_affine,
        sigma_measured=sigma.tolist(), sigma_closed=reference.tolist(),
    )  # fmt: skip
    converged = all(r.converged for r in runs)
    stress_err = relative_stress_error(sigma, reference) if converged else math.inf
    affine_err = affine_error(u, x0, p.radius, eps, free) if converged else math.inf
    return [
        Record(case, params, f"{loading} DR: max rel. stress err vs C:eps", stress_err,
               STRESS_TOLERANCE, wall),
        Record(case, params, f"{loading} DR: max rel. dev. from affine u", affine_err,
               DR_AFFINE_TOLERANCE, wall),
    ]  # fmt: skip


def print_records(records: list[Record]) -> None:
    """Print the records as the harness table."""
    print(format_table(records))
