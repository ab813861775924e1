"""Shared helpers of the dynamic verification cases (wave speeds, energy, time step, hard cases).

Material: a granite-like rock read in plane stress (E = 60 GPa, nu = 0.25, rho = 2700 kg/m^3)
mapped to triangular-lattice micro parameters with `solid.continuum.triangular_micro_parameters`
(``Kr = Ks``). Units SI.
"""

from __future__ import annotations

import os
import time

import numpy as np

from particle_lattice import geometry, solid
from particle_lattice.solid import continuum
from particle_lattice.solid.model import LatticeModel

OUTPUT_DIR = os.path.join(os.path.dirname(__file__), "output")

YOUNG = 60e9  # [Pa], plane stress
POISSON = 0.25  # [-]
DENSITY = 2700.0  # [kg/m^3] continuum density
RADIUS = 5e-3  # [m]
THICKNESS = 1.0  # [m]


def rock(radius: float = RADIUS, thickness: float = THICKNESS, kr_ratio: float = 1.0):
    """Micro parameters of the granite-like rock on a triangular lattice of disks ``radius``.

    Parameters
    ----------
    radius, thickness : float
        Disk radius and sheet thickness [m].
    kr_ratio : float
        ``Kr / Ks`` [-].

    Returns
    -------
    solid.continuum.MicroParameters
        With tensile strength 10 MPa, cohesion 20 MPa and friction angle 30 deg (converted to
        bond forces by the nominal cross-section ``d t``).
    """
    return continuum.triangular_micro_parameters(
        YOUNG, POISSON, DENSITY, 10e6, 20e6, 30.0, radius, thickness,
        rotational_stiffness_ratio=kr_ratio,
    )  # fmt: skip


def elastic_class(mp, scale: float = 1.0) -> solid.BondClass:
    """Unbreakable, undamped bond class with the stiffnesses of ``mp`` times ``scale``."""
    return solid.BondClass(scale * mp.kn, scale * mp.ks, scale * mp.kr)


def build_model(
    packing,
    classes,
    bond_class,
    pairs,
    density,
    thickness=THICKNESS,
    velocity=None,
    spin=None,
    **options,
):
    """A `LatticeModel` from explicit pairs and per-bond class indices (no reordering).

    The initial velocities are set before the model is built, so that the energy report's
    ``initial`` includes their kinetic energy.

    Parameters
    ----------
    packing : geometry.Packing
    classes : list of solid.BondClass
    bond_class : int or ndarray (n_bonds,)
        Class index of each pair.
    pairs : ndarray (n_bonds, 2)
    density : float
        Particle density [kg/m^3].
    thickness : float
        Sheet thickness [m].
    velocity : ndarray (n, 2) or None
        Initial velocities [m/s].
    spin : ndarray (n,) or None
        Initial spins [rad/s].
    **options
        Passed to `solid.LatticeModel`.
    """
    particles = solid.Particles.from_packing(packing, density, thickness)
    if velocity is not None:
        particles.velocity[:] = velocity
    if spin is not None:
        particles.spin[:] = spin
    bonds = solid.Bonds.from_pairs(pairs, bond_class=bond_class)
    table = solid.BondClassTable.from_classes(classes)
    return LatticeModel(particles, bonds, table, **options)


def random_packing_bonds(width, height, radius_min, radius_max, seed):
    """`geometry.random_packing` and its bonds within the recommended gap.

    Returns
    -------
    packing : geometry.Packing
        In Morton order.
    pairs : ndarray (n_bonds, 2)
    """
    from particle_lattice.geometry.random_packing import RECOMMENDED_BOND_GAP, random_packing

    pk = random_packing(width, height, radius_min, radius_max, seed=seed)
    return pk, geometry.find_bonds(pk, RECOMMENDED_BOND_GAP)


def smooth_velocity(positions, speed: float):
    """Smooth vibration field of peak speed about ``speed`` [m/s] over the packing's box.

    ``v = speed (sin(pi X) cos(2 pi Y), cos(pi X) sin(3 pi Y))`` with ``X, Y`` the positions
    scaled to the bounding box, and the spin its local rotation rate ``1/2 curl v``.

    Returns
    -------
    velocity : ndarray (n, 2) [m/s]
    spin : ndarray (n,) [rad/s]
    """
    lo = positions.min(axis=0)
    size = positions.max(axis=0) - lo
    x, y = ((positions - lo) / size).T
    vx = np.sin(np.pi * x) * np.cos(2.0 * np.pi * y)
    vy = np.cos(np.pi * x) * np.sin(3.0 * np.pi * y)
    dvy_dx = -np.pi * np.sin(np.pi * x) * np.sin(3.0 * np.pi * y) / size[0]
    dvx_dy = -2.0 * np.pi * np.sin(np.pi * x) * np.sin(2.0 * np.pi * y) / size[1]
    return speed * np.column_stack([vx, vy]), 0.5 * speed * (dvy_dx - dvx_dy)


def random_velocity(masses, radii, speed: float, seed: int):
    """White-noise velocities and spins that excite every mode of the lattice.

    Velocities of rms ``speed`` [m/s] with zero momentum, spins of rms ``speed / radius``.

    Returns
    -------
    velocity : ndarray (n, 2) [m/s]
    spin : ndarray (n,) [rad/s]
    """
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((masses.size, 2))
    v -= np.average(v, axis=0, weights=masses)
    v *= speed / np.sqrt(np.mean(np.sum(v * v, axis=1)))
    return v, rng.standard_normal(masses.size) * speed / radii


def relative_energy_error(model: LatticeModel) -> float:
    """``|balance_error| / initial energy`` of a model with ``track_energy`` [-]."""
    rep = model.energy()
    return abs(rep.balance_error) / rep.initial


def run_energy(model: LatticeModel, n_steps: int, n_samples: int = 50):
    """Step ``n_steps`` and sample the relative energy error ``n_samples`` times.

    Returns
    -------
    max_error : float
        Largest relative balance error over the samples [-].
    wall_s : float
        Wall time of the stepping [s].
    """
    chunk = max(1, n_steps // n_samples)
    done, worst = 0, 0.0
    t0 = time.perf_counter()
    while done < n_steps:
        k = min(chunk, n_steps - done)
        model.step(k)
        done += k
        worst = max(worst, relative_energy_error(model))
    return worst, time.perf_counter() - t0


def warm_up() -> None:
    """Compile (or load from cache) the stepping kernels on a tiny model, off the clock."""
    mp = rock()
    pk = geometry.triangular_lattice(4, 4, RADIUS)
    for rot in (True, False):
        m = LatticeModel.from_packing(pk, elastic_class(mp), mp.particle_density, THICKNESS,
                                      rotation=rot, track_energy=True)  # fmt: skip
        m.step(2)
        m.energy()


def save_plot(fig, name: str) -> str:
    """Save a matplotlib figure to ``verification/output/name`` and close it; returns the path."""
    import matplotlib.pyplot as plt

    os.makedirs(OUTPUT_DIR, exist_ok=True)
    path = os.path.join(OUTPUT_DIR, name)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


def figure():
    """A new matplotlib figure and axes (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(6.4, 4.4))
