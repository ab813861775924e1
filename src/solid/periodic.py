"""Periodic cells of the lattice: the cell, its contact list, and strain-driven tests.

A periodic model (``LatticeModel(periodic=PeriodicCell(h, L), bond_image=...)`` or
`LatticeModel.from_periodic_packing`) lives in the cell ``h = [a1 a2]`` [m] and its images;
the branch vector of a pair ``(i, j)`` with image ``k`` is ``d = x_j + h @ k - x_i``. The cell
deforms by its velocity gradient ``L`` [1/s] (``dh/dt = L h``, integrated in the midpoint form
that keeps a rigid spin exact), every particle follows the affine field ``L x`` plus its own
velocity (``particles.velocity`` is that fluctuation), and particles that leave the cell are
mapped back into it, their pairs' images following. The homogenised stress
(`LatticeModel.cell_stress`) is ``sigma = 1/(A t) sum d (x) F``, positive in tension.
`strain_test` drives a cell quasi-statically along a strain path, optionally holding one
stress component by a servo on the cell, and reads the stress-strain curve. docs/periodic.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from particle_lattice.geometry.periodic import checked_cell, periodic_pairs

from . import _kernels_setup
from .contacts import ContactState


class PeriodicCell:
    """The periodic cell of a model: cell matrix and velocity gradient.

    Parameters
    ----------
    cell : array (2, 2)
        Cell matrix ``h = [a1 a2]`` [m]: its columns are the cell vectors (``det h > 0``).
    velocity_gradient : array (2, 2) or None
        ``L`` [1/s]: the cell deforms as ``dh/dt = L h`` (default zero: a fixed cell). Its
        symmetric part is the strain rate, its antisymmetric part the spin.
    """

    __slots__ = ("cell", "velocity_gradient")

    def __init__(self, cell, velocity_gradient=None):
        self.cell = checked_cell(cell)
        if velocity_gradient is None:
            velocity_gradient = np.zeros((2, 2))
        try:
            lg = np.array(velocity_gradient, dtype=np.float64)
        except (TypeError, ValueError):
            lg = None
        if lg is None or lg.shape != (2, 2) or not np.all(np.isfinite(lg)):
            raise ValueError(
                f"velocity_gradient must be a finite (2, 2) matrix [1/s], got {velocity_gradient!r}"
            )
        self.velocity_gradient = lg

    def __repr__(self) -> str:
        return (
            f"PeriodicCell(cell={self.cell.tolist()}, "
            f"velocity_gradient={self.velocity_gradient.tolist()})"
        )


def checked_bond_image(bond_image, n_bonds: int) -> np.ndarray:
    """Bond images as float64 (n_bonds, 2) of whole numbers (zeros for None); refuse others."""
    if bond_image is None:
        return np.zeros((n_bonds, 2))
    try:
        image = np.array(bond_image, dtype=np.float64)
    except (TypeError, ValueError):
        image = None
    if image is None or image.shape != (n_bonds, 2):
        shape = getattr(image, "shape", None)
        raise ValueError(f"bond_image must have shape ({n_bonds}, 2), got {shape}")
    bad = ~(np.isfinite(image) & (image == np.round(image)))
    if bad.any():
        b = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(f"bond_image must hold integers; bond {b} has {image[b].tolist()}")
    return np.ascontiguousarray(image)


def periodic_contact_state(
    position, radius, skin, bonds, cell, previous, rolling=True
) -> tuple[ContactState, np.ndarray]:
    """Verlet list of a periodic cell (`ContactState.build` with images) and its images.

    Pairs whose gap ``|x_j + h @ k - x_i| - r_i - r_j`` is below ``skin`` [m], sorted by
    ``(i, j)``; a pair is the bond's when the bond joins ``(i, j)`` with the same image.
    ``cell`` is the model's `_kernels.CellArrays`; history comes from ``previous`` (pairs
    are unique in a cell of at least twice the reach, so ``(i, j)`` is their key). Returns
    ``(state, image (n_contacts, 2) float64)``.
    """
    n = position.shape[0]
    if n == 0:
        return ContactState.empty(0), np.zeros((0, 2))
    h = cell.cell
    pairs, image = periodic_pairs(position, h, 2.0 * float(radius.max()) + float(skin))
    pi, pj = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(position[pj] + image @ h.T - position[pi], axis=1)
    keep = d - radius[pi] - radius[pj] < skin
    pi, pj, image = pi[keep], pj[keep], image[keep]
    pb = np.full(pi.size, -1, dtype=np.int64)
    if bonds.n and pi.size:
        bond_key = bonds.i.astype(np.int64) * n + bonds.j
        key = pi * n + pj
        at = np.minimum(np.searchsorted(bond_key, key), bonds.n - 1)
        same = (bond_key[at] == key) & np.all(cell.bond_image[at] == image, axis=1)
        pb[same] = at[same]
    pi = pi.astype(np.int32)
    pj = pj.astype(np.int32)
    fs = np.zeros(pi.size)
    mr = np.zeros(pi.size if rolling else 0)
    prev = np.zeros((0, 2))
    if previous is not None and previous.n:
        _kernels_setup.transfer_history(
            previous.i, previous.j, previous.shear_force, previous.rolling_moment,
            previous.previous_force, pi, pj, fs, mr, prev,
        )  # fmt: skip
    out = np.zeros((pi.size, 4))
    state = ContactState._assembled(n, pi, pj, pb, fs, mr, out, position.copy(), prev)
    return state, np.ascontiguousarray(image, dtype=np.float64)


@dataclass
class StrainTestResult:
    """A strain-driven test of a periodic cell (`strain_test`).

    Attributes
    ----------
    strain : ndarray (k, 2, 2)
        Small-strain measure of the cell at each record, ``eps = (F + F^T)/2 - I`` with
        ``F = h h_0^-1`` [-].
    stress : ndarray (k, 2, 2)
        `LatticeModel.cell_stress` at each record [Pa], positive in tension.
    time : ndarray (k,)
        Model time of each record [s].
    intact_fraction : ndarray (k,)
        Fraction of bonds still intact.
    """

    strain: np.ndarray
    stress: np.ndarray
    time: np.ndarray
    intact_fraction: np.ndarray

    def isotropic_moduli(self, max_strain: float | None = None) -> dict:
        """Isotropic 2D stiffness fitted to the records, and E, nu in both readings.

        Least squares of ``sigma_xx = c11 eps_xx + c12 eps_yy``, ``sigma_yy = c12 eps_xx +
        c11 eps_yy`` over the records with ``max |eps| <= max_strain`` (default all; keep it in
        the elastic range). Returns ``c11, c12`` [Pa] (per thickness, as `solid.LatticeModuli`),
        ``young_plane_stress`` [Pa] ``(c11^2 - c12^2)/c11``, ``poisson_plane_stress``
        ``c12/c11``, ``young_plane_strain`` ``(c11 - c12)(c11 + 2 c12)/(c11 + c12)`` and
        ``poisson_plane_strain`` ``c12/(c11 + c12)``.
        """
        use = np.ones(self.strain.shape[0], dtype=bool)
        if max_strain is not None:
            use = np.abs(self.strain).reshape(-1, 4).max(axis=1) <= max_strain
        e, s = self.strain[use], self.stress[use]
        a = np.concatenate([np.column_stack([e[:, 0, 0], e[:, 1, 1]]),
                            np.column_stack([e[:, 1, 1], e[:, 0, 0]])])  # fmt: skip
        rhs = np.concatenate([s[:, 0, 0], s[:, 1, 1]])
        (c11, c12), *_ = np.linalg.lstsq(a, rhs, rcond=None)
        return {
            "c11": float(c11),
            "c12": float(c12),
            "young_plane_stress": float((c11 - c12) * (c11 + c12) / c11),
            "poisson_plane_stress": float(c12 / c11),
            "young_plane_strain": float((c11 - c12) * (c11 + 2.0 * c12) / (c11 + c12)),
            "poisson_plane_strain": float(c12 / (c11 + c12)),
        }

    def peak(self, component=(0, 0)) -> tuple[float, float]:
        """``(stress, strain)`` at the largest ``|stress[component]|`` [Pa, -]."""
        a, b = component
        k = int(np.argmax(np.abs(self.stress[:, a, b])))
        return float(self.stress[k, a, b]), float(self.strain[k, a, b])


def strain_test(
    model,
    strain_rate,
    final_strain: float,
    component=(0, 0),
    records: int = 50,
    servo=None,
    servo_steps: int = 50,
    relax_steps: int = 0,
) -> StrainTestResult:
    """Drive a periodic cell along a constant strain rate and record its stress-strain curve.

    Parameters
    ----------
    model : LatticeModel
        A periodic model (quasi-static runs want ``local_damping`` around 0.7 and a strain
        per step far below the strain of interest).
    strain_rate : array (2, 2)
        The prescribed velocity gradient ``L`` [1/s] (symmetric for a pure strain path).
    final_strain : float
        Stop at the first record where ``|eps[component]|`` reaches this value [-] (> 0).
    component : (int, int)
        The strain component that measures progress.
    records : int
        Number of records along the path (>= 2).
    servo : (int, float, float) or None
        ``(axis, target_stress, stiffness)``: the normal stress ``sigma[axis, axis]`` is held
        at ``target_stress`` [Pa] (tension positive: a confinement ``p`` is ``-p``) by the cell
        instead of following ``strain_rate``: every ``servo_steps`` steps ``L[axis, axis]`` is
        set to remove half of the stress error over the next interval,
        ``-(sigma - target) / (2 stiffness servo_steps dt)``, with ``stiffness`` [Pa] an
        estimate of ``d sigma / d eps`` of that component (e.g. ``c11``), clipped to
        ``|L| dt <= 1e-5``. So a uniaxial stress test is a strain rate along x with
        ``servo=(1, 0.0, c11)``.
    servo_steps : int
        Steps between servo updates (>= 1).
    relax_steps : int
        Steps at the final strain with ``L = 0`` before the last record (>= 0).

    Returns
    -------
    StrainTestResult
        ``strain`` and ``stress`` (k, 2, 2): the cell strain ``(F + F^T)/2 - I`` with
        ``F = h h_0^-1`` and `LatticeModel.cell_stress`.
    """
    lg = PeriodicCell(model.cell, strain_rate).velocity_gradient
    if not (np.isfinite(final_strain) and final_strain > 0):
        raise ValueError(f"final_strain must be a finite number > 0, got {final_strain!r}")
    a, b = component
    rate = abs(0.5 * (lg[a, b] + lg[b, a]))
    if not rate > 0:
        raise ValueError(
            f"strain_rate must strain component {component}: its symmetric part is 0 there"
        )
    for name, value, low in (("records", records, 2), ("servo_steps", servo_steps, 1),
                             ("relax_steps", relax_steps, 0)):  # fmt: skip
        if not (isinstance(value, int) and value >= low):
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if servo is not None:
        axis, target, stiffness = servo
        if axis not in (0, 1) or not (np.isfinite(stiffness) and stiffness > 0):
            raise ValueError(
                f"servo must be (axis in (0, 1), target stress [Pa], stiffness > 0 [Pa]), "
                f"got {servo!r}"
            )
        if axis == a or axis == b:
            raise ValueError(f"the servo axis {axis} is the driven component {component}")
    h0_inv = np.linalg.inv(model.cell)
    dt = model.time_step
    steps_total = int(np.ceil(final_strain / (rate * dt)))
    per = max(1, steps_total // (records - 1))
    strain, stress, times, intact = [], [], [], []

    def record():
        f = model.cell @ h0_inv
        strain.append(0.5 * (f + f.T) - np.eye(2))
        stress.append(model.cell_stress())
        times.append(model.time)
        intact.append(model.intact_fraction())

    record()
    current = lg.copy()
    model.set_velocity_gradient(current)
    while abs(strain[-1][a, b]) < final_strain:
        if servo is None:
            model.step(per)
        else:
            axis, target, stiffness = servo
            done = 0
            while done < per:
                chunk = min(servo_steps, per - done)
                sigma = model.cell_stress()[axis, axis]
                limit = 1e-5 / dt
                current[axis, axis] = float(np.clip(
                    -0.5 * (sigma - target) / (stiffness * servo_steps * dt), -limit, limit
                ))  # fmt: skip
                model.set_velocity_gradient(current)
                model.step(chunk)
                done += chunk
        record()
    model.set_velocity_gradient(np.zeros((2, 2)))
    if relax_steps:
        model.step(relax_steps)
        record()
    return StrainTestResult(np.array(strain), np.array(stress), np.array(times), np.array(intact))
