"""The lattice model: state, options, the stable step, stepping, energy and divergence checks.

`LatticeModel` declares all of its state (``__slots__``: no attribute is created after
construction). Its arrays are handed to the kernels bundled in the named tuples of
`solid._kernels` (docs/solid.md, architecture).
"""

from __future__ import annotations

import time as _time
import warnings
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from particle_lattice.geometry import Packing, find_bonds, morton_order
from particle_lattice.geometry.periodic import find_periodic_bonds, wrap_into_cell

from . import _kernels, _kernels_setup
from ._kernels import BOOKED, PENDING
from .contacts import ContactLaw, ContactState, Wall, contact_omega2_bound
from .periodic import PeriodicCell, checked_bond_image, periodic_contact_state
from .state import (
    HOLD_ALL,
    HOLD_ROTATION,
    HOLD_X,
    HOLD_Y,
    INTACT,
    MODE_SHEAR,
    MODE_TENSILE,
    SEPARATED,
    BondClass,
    BondClassTable,
    Bonds,
    Particles,
    check_real,
)
from .timestep import GershgorinCache, limit_from_parts

DEFAULT_SAFETY = 0.9  # default step = DEFAULT_SAFETY * predicted stable step
# A coordinate beyond this many radii of its particle has a float spacing above ~2e-5 radii:
# contacts are no longer resolved and the cell grid of the broad phase would overflow.
MAX_POSITION_RADII = 1e11
# Initial overlaps of pairs without a bond above this fraction of the smaller radius warn.
OVERLAP_WARNING_FRACTION = 0.1
# Energy-growth check (with track_energy): the mechanical energy (kinetic + stored) may not
# exceed this multiple of the energy supplied (initial + external work) plus a floor.
ENERGY_GROWTH_FACTOR = 2.0
# Break-rate check: more than this fraction of the intact bonds yielding in a single step (and
# at least BREAK_RATE_MIN_BONDS of them) is taken for an instability, not for fracture: a crack
# tip advances less than one spacing per stable step.
BREAK_RATE_FRACTION = 0.2
BREAK_RATE_MIN_BONDS = 32
# Steps after the start or an outside change (`prime`) that the break-rate check leaves out:
# a state imposed beyond strength (sudden velocities, pre-stress) may fail many bonds at
# once, while an instability needs steps to grow.
BREAK_RATE_GRACE_STEPS = 3
# Bond strain (|F| / (Kn (r_i + r_j))) above which the stable step is re-derived with the
# geometric stiffness F_n / d of bonds in tension, and re-derived again when it grows by 10 %.
GEOMETRIC_STRAIN = 0.01


class UnstableTimeStep(ValueError):
    """A time step exceeds the predicted stable limit.

    ``time_step`` and ``limit`` [s] hold the refused step and the limit (None if unknown).
    """

    def __init__(self, message, time_step=None, limit=None):
        super().__init__(message)
        self.time_step = time_step
        self.limit = limit


class TimeStepLowered(UserWarning):
    """`LatticeModel.hold` or `LatticeModel.release` lowered the time step below the new limit."""


class LargeInitialOverlap(UserWarning):
    """Disks without a bond overlap at construction by a large fraction of a radius.

    More than ``OVERLAP_WARNING_FRACTION`` of the smaller radius: the contact law will push
    them apart at once (at km/s for a stiff law and a deep overlap).
    """


class SimulationDiverged(RuntimeError):
    """The run produced non-finite or runaway values; the message names step, particle, field."""

    def __init__(self, message, step=None, particle=None, quantity=None):
        super().__init__(message)
        self.step = step
        self.particle = particle
        self.quantity = quantity


@dataclass
class EnergyReport:
    """Energy bookkeeping [J] at ``time`` [s].

    ``balance_error = kinetic + stored + dissipated - (initial + external_work)``, where
    dissipated = damping + viscous + slip + broken + contact + removed (the kinetic and stored
    energy of particles taken out by `LatticeModel.remove_particles`), ``stored`` holds bonds,
    contacts and walls, ``external_work`` includes the work of moving walls, and ``contact``
    the dissipation of disk-disk and disk-wall contacts. The kinetic energy is the leapfrog one,
    ``1/2 m v(t - dt/2) . v(t + dt/2)`` (plus rotation), which the scheme conserves exactly for
    a linear undamped system. Every dissipation is booked in the same leapfrog sense
    (docs/solid.md, energy): the balance closes to round-off for linear bonded systems and to
    second order in the step with contacts and walls (what remains is the normal spring of
    contacts that open or close between steps, and the geometric non-linearity).
    """

    time: float
    kinetic: float
    stored: float
    external_work: float
    damping: float
    viscous: float
    slip: float
    broken: float
    initial: float
    contact: float = 0.0
    removed: float = 0.0

    @property
    def dissipated(self) -> float:
        """Total dissipated energy [J]."""
        return self.damping + self.viscous + self.slip + self.broken + self.contact + self.removed

    @property
    def balance_error(self) -> float:
        """Energy balance residual [J]."""
        return self.kinetic + self.stored + self.dissipated - (self.initial + self.external_work)


@dataclass(frozen=True)
class Counters:
    """Event counts of a model since its construction (`LatticeModel.counters`).

    ``steps``; ``verlet_rebuilds`` and ``verlet_rebuild_seconds`` [s] (wall time of the contact
    list builds, the neighbour search included); ``bonds_yielded_tensile`` and
    ``bonds_yielded_shear`` (bonds that have yielded, by failure mode, whether separated since
    or not) and ``bonds_separated_tensile``, ``bonds_separated_shear`` (separated, by the mode
    of their yield). Bonds taken out with removed particles still count.
    """

    steps: int
    verlet_rebuilds: int
    verlet_rebuild_seconds: float
    bonds_yielded_tensile: int
    bonds_yielded_shear: int
    bonds_separated_tensile: int
    bonds_separated_shear: int


class BondGeometry(NamedTuple):
    """Current geometry of every bond (`LatticeModel.bond_geometry`), arrays ``(n_bonds,)``.

    ``length`` ``d = |x_j - x_i|`` [m]; ``opening`` ``d - r_i - r_j`` [m] (the gap between the
    disk surfaces, negative where they overlap); ``stretch`` ``F_n / Kn`` [m], the elastic
    stretch of the stored normal force (positive in tension, 0 for separated bonds).
    """

    length: np.ndarray
    opening: np.ndarray
    stretch: np.ndarray


def _bond_counts(bonds: Bonds, rows=None) -> np.ndarray:
    """(yielded tensile, yielded shear, separated tensile, separated shear) of ``bonds[rows]``."""
    mode = bonds.mode if rows is None else bonds.mode[rows]
    state = bonds.state if rows is None else bonds.state[rows]
    sep = state == SEPARATED
    return np.array(
        [
            np.count_nonzero(mode == MODE_TENSILE),
            np.count_nonzero(mode == MODE_SHEAR),
            np.count_nonzero(sep & (mode == MODE_TENSILE)),
            np.count_nonzero(sep & (mode == MODE_SHEAR)),
        ],
        dtype=np.int64,
    )


class LatticeModel:
    """A bonded particle lattice ready to step.

    Parameters
    ----------
    particles : Particles
    bonds : Bonds
    classes : BondClassTable
    rotation : bool
        Integrate spins and rotations (off: particles translate only; costs nothing). Fixed at
        construction.
    viscosity : bool
        Apply bond viscosities (off, or all zero: costs nothing). Fixed at construction.
    gravity : (float, float)
        Gravitational acceleration [m/s^2]; may be changed between steps.
    local_damping : float
        Local non-viscous damping coefficient in ``[0, 1)`` (dynamic relaxation); may be
        changed between steps (it enters the stable step).
    time_step : float or None
        Step [s]; ``None`` takes ``DEFAULT_SAFETY`` times the predicted stable step (refused
        when that is not finite, e.g. a lone particle without bonds or contacts). A step
        above the predicted limit is refused with `UnstableTimeStep`, at construction and on
        assignment (``model.time_step = dt`` is `set_time_step`).
    track_energy : bool
        Accumulate external work and dissipation every step. Fixed at construction.
    check_interval : int
        Steps between checks for non-finite or runaway values (>= 1).
    parallel : bool or None
        Use the threaded passes; ``None`` chooses them from ``PARALLEL_MIN_BONDS`` bonds up
        when numba has more than one thread (the results are the same floats either way).
    contact_law : ContactLaw or None
        Law of non-bonded contacts (separated bonds, fragments, loose grains); ``None``: no
        contact detection at all. Fixed at construction.
    walls : list of Wall
        Rigid segments (need a ``wall_law`` or a ``contact_law``). Their end points and
        velocity are read at construction; ``remove_at`` may be changed later.
    wall_law : ContactLaw or None
        Law of disk-wall contacts (default: ``contact_law``): the same law as disk-disk
        contacts, the wall a partner of infinite mass and inertia (docs/solid.md, walls).
    skin : float or None
        Verlet skin [m] (default 0.3 of the smallest radius); the list is rebuilt when a particle
        has moved 0.4 skin since the last build.
    time : float
        Time at the start [s].
    thickness : float or None
        Out-of-plane thickness of the sheet ``t`` [m] (> 0) that the particle masses were made
        with (`from_packing` sets it); needed by whatever turns pressures or stresses into
        forces on the particles (the pore fluid of `coupling.Simulation`).
    periodic : PeriodicCell or None
        A periodic cell (docs/periodic.md): the particles live in the cell ``h`` and its
        images, deformed by its velocity gradient ``L``; ``particles.velocity`` is then the
        fluctuation about the affine field ``L x``. Not with walls or ``track_energy``.
        Fixed at construction (the cell's ``L`` may change: `set_velocity_gradient`).
    bond_image : array (n_bonds, 2) of int or None
        With ``periodic``: the image of each bond, ``d = x_j + h @ bond_image[b] - x_i``
        (`geometry.find_periodic_bonds`, in the order of ``bonds``); None: all zero.

    Attributes
    ----------
    particles, bonds, classes, contacts, time, step_count, parallel, thickness
        The state (`Particles`, `Bonds`, `BondClassTable`, `ContactState`), the time [s], the
        number of steps done and the sheet thickness [m] (or None).
    """

    __slots__ = (
        "particles",
        "bonds",
        "classes",
        "contacts",
        "parallel",
        "time",
        "step_count",
        "thickness",
        "_rotation",
        "_viscosity",
        "_gravity",
        "_local_damping",
        "_time_step",
        "_track_energy",
        "_check_interval",
        "_contact_law",
        "_walls_list",
        "_wall_law",
        "_skin",
        "_c_params",
        "_w_params",
        "_walls",
        "_csr",
        "_scratch",
        "_ledger",
        "_initial_energy",
        "_stable",
        "_gershgorin",
        "_primed",
        "_extra_omega2",
        "_verlet_rebuilds",
        "_verlet_seconds",
        "_removed_bond_counts",
        "_unstable_allowed",
        "_energy_floor",
        "_intact_at_check",
        "_time_at_check",
        "_steps_since_check",
        "_grace_until",
        "_bond_scale",
        "_geometric_strain",
        "_cell",
    )

    def __init__(
        self,
        particles: Particles,
        bonds: Bonds,
        classes: BondClassTable,
        rotation: bool = True,
        viscosity: bool = True,
        gravity: tuple[float, float] = (0.0, 0.0),
        local_damping: float = 0.0,
        time_step: float | None = None,
        track_energy: bool = False,
        check_interval: int = 200,
        parallel: bool | None = None,
        contact_law: ContactLaw | None = None,
        walls=(),
        wall_law: ContactLaw | None = None,
        skin: float | None = None,
        time: float = 0.0,
        thickness: float | None = None,
        periodic: PeriodicCell | None = None,
        bond_image=None,
    ):
        if not isinstance(particles, Particles):
            raise TypeError(f"particles must be solid.Particles, got {type(particles).__name__}")
        if not isinstance(bonds, Bonds):
            raise TypeError(f"bonds must be solid.Bonds, got {type(bonds).__name__}")
        if not isinstance(classes, BondClassTable):
            raise TypeError(f"classes must be solid.BondClassTable, got {type(classes).__name__}")
        _check_particle_arrays(particles)
        for name in ("radius", "mass", "inertia"):
            arr = getattr(particles, name)
            bad = ~(np.isfinite(arr) & (arr > 0))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(
                    f"particles.{name} must be finite and > 0; particle {k} has {float(arr[k])}"
                )
        self.particles = particles
        self.bonds = bonds
        self.classes = classes
        self._rotation = bool(rotation)
        self._viscosity = bool(viscosity)
        self._track_energy = bool(track_energy)
        self.parallel = parallel
        if not np.isfinite(check_real("time", time)):
            raise ValueError(f"time must be a finite number [s], got {time!r}")
        self.time = float(time)
        self.step_count = 0
        if thickness is not None and not (
            np.isfinite(check_real("thickness", thickness)) and thickness > 0
        ):
            raise ValueError(
                f"thickness must be a finite number > 0 [m] or None, got {thickness!r}"
            )
        self.thickness = None if thickness is None else float(thickness)
        self._local_damping = _checked_damping(local_damping)
        self._check_interval = _checked_interval(check_interval)
        self._gravity = _checked_gravity(gravity)
        nb = bonds.n
        _check_bond_arrays(bonds)
        if nb and (bonds.i.max() >= particles.n or bonds.j.max() >= particles.n):
            raise ValueError(
                f"bond particle index out of range: bonds.i, bonds.j must be in "
                f"[0, {particles.n - 1}], got max {int(max(bonds.i.max(), bonds.j.max()))}"
            )
        if nb and (bonds.i.min() < 0 or np.any(bonds.i >= bonds.j)):
            raise ValueError("bonds must join i < j with i >= 0 (build them with Bonds.from_pairs)")
        if nb and int(bonds.bond_class.max()) >= classes.n_classes:
            raise ValueError(
                f"bond_class {int(bonds.bond_class.max())} has no entry in the class table "
                f"(n_classes = {classes.n_classes})"
            )
        walls = list(walls)
        for w in walls:
            if not isinstance(w, Wall):
                raise TypeError(f"walls must be solid.Wall objects, got {type(w).__name__}")
        for name, law in (("contact_law", contact_law), ("wall_law", wall_law)):
            if law is not None and not isinstance(law, ContactLaw):
                raise TypeError(f"{name} must be a solid.ContactLaw, got {type(law).__name__}")
        if walls and wall_law is None:
            if contact_law is None:
                raise ValueError("walls need a wall_law or a contact_law")
            wall_law = contact_law
        self._cell = None
        if periodic is not None:
            if not isinstance(periodic, PeriodicCell):
                raise TypeError(
                    f"periodic must be a solid.PeriodicCell or None, got {type(periodic).__name__}"
                )
            if walls:
                raise ValueError("a periodic cell has no walls: give walls=() with periodic")
            if track_energy:
                raise ValueError(
                    "track_energy is not available with a periodic cell (the ledger does not "
                    "book the work of the cell's deformation); give track_energy=False"
                )
            self._cell = _kernels.CellArrays(
                cell=periodic.cell.copy(),
                velocity_gradient=periodic.velocity_gradient.copy(),
                bond_image=checked_bond_image(bond_image, nb),
                contact_image=np.zeros((0, 2)),
                reference_inverse=np.linalg.inv(periodic.cell),
            )
        elif bond_image is not None:
            raise ValueError("bond_image needs a periodic cell (periodic=solid.PeriodicCell(...))")
        self._walls_list = walls
        self._contact_law = contact_law
        self._wall_law = wall_law
        if skin is None:
            skin = 0.3 * float(particles.radius.min()) if particles.n else 0.0
        if not (np.isfinite(check_real("skin", skin)) and skin > 0):
            raise ValueError(f"skin must be a finite number > 0 [m], got {skin!r}")
        self._skin = float(skin)
        self._c_params = (contact_law or ContactLaw(1.0, 0.0)).params()
        self._w_params = (wall_law or contact_law or ContactLaw(1.0, 0.0)).params()
        self._walls = _new_walls(
            walls, particles.n, self.time, self._track_energy, self._w_params.k_roll > 0.0
        )
        self._extra_omega2 = None
        self._verlet_rebuilds = 0
        self._verlet_seconds = 0.0
        self._removed_bond_counts = np.zeros(4, dtype=np.int64)
        self._unstable_allowed = False
        self._geometric_strain = GEOMETRIC_STRAIN
        self._energy_floor = _energy_floor(particles, bonds, classes, contact_law or wall_law)
        self.contacts = ContactState.empty(particles.n)
        self._ledger = _kernels.new_ledger()
        self._initial_energy = 0.0
        self._csr = None
        self._scratch = None
        self._stable = None
        self._gershgorin = GershgorinCache()
        self._primed = False
        self._time_step = None
        self._rebuild_topology()
        _check_initial_pairs(particles, bonds, contact_law is not None or bool(walls))
        limit = self.stable_time_step()
        if time_step is None:
            if not np.isfinite(limit):
                raise ValueError(self._why_no_default_step(limit))
            self._time_step = DEFAULT_SAFETY * limit
        else:
            self.set_time_step(time_step)
        if contact_law is not None:
            self._rebuild_contacts()
        self._initial_energy = self._mechanical_energy_now()
        self._intact_at_check = int(np.count_nonzero(self.bonds.state == INTACT))
        self._time_at_check = self.time
        self._steps_since_check = 0
        self._grace_until = self.time

    def __repr__(self) -> str:
        return (
            f"LatticeModel(n_particles={self.particles.n}, n_bonds={self.bonds.n}, "
            f"n_classes={self.classes.n_classes}, contacts={self._contact_law is not None}, "
            f"n_walls={len(self._walls_list)}, time={self.time:.6g} s, "
            f"time_step={self._time_step:.6g} s, step_count={self.step_count})"
        )

    # --- construction helpers -------------------------------------------------------------
    @classmethod
    def from_packing(
        cls,
        packing: Packing,
        bond_class: BondClass | list[BondClass],
        density: float,
        thickness: float,
        gap_tolerance: float = 1e-6,
        reorder: bool = True,
        **options,
    ) -> LatticeModel:
        """Bond all touching disks of a packing with one class (or class 0 of a list).

        The particles are reordered: with ``reorder`` (the default) they are put in Morton
        order of their positions (`geometry.morton_order`; keeps bonded neighbours close in
        memory, 3-7x faster steps). ``model.particles.id[k]`` is the index in ``packing`` of
        particle k, so ``packing.position[model.particles.id]`` is ``model.particles.position``.
        The bonds are those of `geometry.find_bonds` on the reordered packing, sorted by
        ``(i, j)`` (`Bonds.from_pairs`; ``model.bonds.id`` is the row of that pair list).
        ``options`` are those of `LatticeModel`.
        """
        order = morton_order(packing.position) if reorder else np.arange(packing.n)
        packing = packing.subset(order)
        classes = bond_class if isinstance(bond_class, list | tuple) else [bond_class]
        particles = Particles.from_packing(packing, density, thickness)
        particles.id = np.asarray(order, dtype=np.int64).copy()
        bonds = Bonds.from_pairs(find_bonds(packing, gap_tolerance))
        options.setdefault("thickness", thickness)
        return cls(particles, bonds, BondClassTable.from_classes(classes), **options)

    @classmethod
    def from_periodic_packing(
        cls,
        packing: Packing,
        cell,
        bond_class: BondClass | list[BondClass],
        density: float,
        thickness: float,
        gap_tolerance: float = 1e-6,
        reorder: bool = True,
        velocity_gradient=None,
        **options,
    ) -> LatticeModel:
        """A periodic cell of a packing, its touching disks bonded across the boundary too.

        As `from_packing` (Morton order with ``reorder``, ``model.particles.id`` the index
        in ``packing``), with the bonds and images of `geometry.find_periodic_bonds` in the
        cell matrix ``cell`` (2, 2) [m] and the velocity gradient ``velocity_gradient``
        (2, 2) [1/s] (default zero; `set_velocity_gradient` changes it). Positions are first
        mapped into the cell. ``options`` are those of `LatticeModel` (no walls, no
        ``track_energy``). docs/periodic.md.
        """
        periodic = PeriodicCell(cell, velocity_gradient)
        wrapped, _ = wrap_into_cell(packing.position, periodic.cell)
        packing = Packing(wrapped, packing.radius)
        order = morton_order(packing.position) if reorder else np.arange(packing.n)
        packing = packing.subset(order)
        classes = bond_class if isinstance(bond_class, list | tuple) else [bond_class]
        particles = Particles.from_packing(packing, density, thickness)
        particles.id = np.asarray(order, dtype=np.int64).copy()
        pairs, image = find_periodic_bonds(packing, periodic.cell, gap_tolerance)
        bonds = Bonds.from_pairs(pairs)
        # from_pairs keeps i < j, so each bond's image is that of its row of the pair list
        options.setdefault("thickness", thickness)
        return cls(
            particles, bonds, BondClassTable.from_classes(classes), periodic=periodic,
            bond_image=image[bonds.id], **options,
        )  # fmt: skip

    def _rebuild_topology(self, vis_prev=None) -> None:
        """Gather, scratch and per-block arrays for the current particles and bonds."""
        offsets, entries = _kernels_setup.build_csr(self.particles.n, self.bonds.i, self.bonds.j)
        self._csr = (offsets, entries)
        nb = self.bonds.n
        nbb = max(1, -(-nb // _kernels.BLOCK))
        npb = max(1, -(-self.particles.n // _kernels.BLOCK))
        if vis_prev is None:
            vis_prev = np.zeros((nb if self._track_energy else 0, 3))
        self._scratch = _kernels.Scratch(
            bond_out=np.zeros((nb, 4)),
            bond_blocks=np.zeros((nbb, 3)),
            vis_prev=vis_prev,
            particle_blocks=np.zeros((npb, 6)),
        )
        w = self._walls
        if w.energy_blocks.shape[0] != npb:
            total = w.force_blocks.sum(axis=0)
            force_blocks = np.zeros((npb,) + total.shape)
            force_blocks[0] = total
            self._walls = w._replace(energy_blocks=np.zeros((npb, 2)), force_blocks=force_blocks)
        self._stable = None
        self._gershgorin.clear()
        self._primed = False
        self._bond_scale = None

    # --- fixed options ----------------------------------------------------------------------
    @property
    def rotation(self) -> bool:
        """Whether spins and rotations are integrated (fixed at construction)."""
        return self._rotation

    @property
    def viscosity(self) -> bool:
        """Whether bond viscosities are applied (fixed at construction)."""
        return self._viscosity

    @property
    def track_energy(self) -> bool:
        """Whether the energy ledger is kept (fixed at construction)."""
        return self._track_energy

    @property
    def contact_law(self) -> ContactLaw | None:
        """Law of non-bonded contacts, or None (fixed at construction)."""
        return self._contact_law

    @property
    def wall_law(self) -> ContactLaw | None:
        """Law of disk-wall contacts, or None (fixed at construction)."""
        return self._wall_law

    @property
    def walls(self) -> list:
        """The `Wall` objects (their ``remove_at`` may be changed; the rest is read once)."""
        return self._walls_list

    @property
    def skin(self) -> float:
        """Verlet skin [m] (fixed at construction)."""
        return self._skin

    @property
    def viscous(self) -> bool:
        """Whether viscous bond forces are computed."""
        return bool(self._viscosity and self.classes.viscous)

    # --- the periodic cell (docs/periodic.md) -------------------------------------------------
    @property
    def periodic(self) -> bool:
        """Whether the model is a periodic cell (fixed at construction)."""
        return self._cell is not None

    @property
    def cell(self) -> np.ndarray:
        """The current cell matrix ``h = [a1 a2]`` (2, 2) [m] (a copy); periodic models only."""
        return self._periodic_cell().cell.copy()

    @property
    def velocity_gradient(self) -> np.ndarray:
        """The cell's velocity gradient ``L`` (2, 2) [1/s] (a copy); periodic models only."""
        return self._periodic_cell().velocity_gradient.copy()

    def set_velocity_gradient(self, velocity_gradient) -> None:
        """Set the velocity gradient ``L`` (2, 2) [1/s] of the periodic cell.

        From the next step the cell deforms as ``dh/dt = L h`` and every particle follows the
        affine field ``L x`` plus its own (fluctuation) velocity; a constant ``L`` is a
        constant strain rate. The velocities are not changed: the affine field changes for
        every particle at once. A large ``|L| dt`` is refused (above 1e-2 per step).
        """
        cell = self._periodic_cell()
        lg = PeriodicCell(cell.cell, velocity_gradient).velocity_gradient
        rate = float(np.abs(lg).max()) * self._time_step
        if rate > 1e-2:
            raise ValueError(
                f"velocity_gradient {lg.tolist()} [1/s] strains the cell by {rate:.3g} per step "
                f"(time_step {self._time_step:.6g} s); the allowed range is |L| dt <= 1e-2"
            )
        cell.velocity_gradient[:] = lg

    def cell_stress(self) -> np.ndarray:
        """Homogenised stress of the periodic cell (2, 2) [Pa], positive in tension.

        ``sigma_ab = 1 / (A t) sum d_a F_b`` over the bonds and the touching contacts (the
        forces of the last evaluation, viscous parts included), ``d = x_j + h @ image - x_i``
        the branch vector, ``F`` the force of j on i, ``A = det h`` the cell area and ``t`` the
        thickness (docs/periodic.md). Not symmetrised (the antisymmetric part is the torque
        balance residual, zero in equilibrium).
        """
        cell = self._periodic_cell()
        if self.thickness is None:
            raise ValueError("cell_stress needs the model's thickness (LatticeModel(thickness=))")
        if not self._primed:
            self.prime()
        area = float(np.linalg.det(cell.cell))
        out = self._scratch.bond_out
        sigma = self._bond_branch().T @ out[:, :2]
        c = self.contacts
        if c.n:
            sigma += self._contact_branch().T @ c.out[:, :2]
        return sigma / (area * self.thickness)

    def _periodic_cell(self) -> _kernels.CellArrays:
        if self._cell is None:
            raise ValueError("this model has no periodic cell (LatticeModel(periodic=...))")
        return self._cell

    def _cell_arrays(self) -> _kernels.CellArrays:
        return _NO_CELL if self._cell is None else self._cell

    def _bond_branch(self) -> np.ndarray:
        """Branch vectors ``x_j (+ h @ image) - x_i`` (n_bonds, 2) [m] of the bonds."""
        p, b = self.particles, self.bonds
        d = p.position[b.j] - p.position[b.i]
        if self._cell is not None:
            d += self._cell.bond_image @ self._cell.cell.T
        return d

    def _contact_branch(self) -> np.ndarray:
        """Branch vectors (n_contacts, 2) [m] of the Verlet pairs."""
        p, c = self.particles, self.contacts
        d = p.position[c.j] - p.position[c.i]
        if self._cell is not None:
            d += self._cell.contact_image @ self._cell.cell.T
        return d

    def _wrap_into_cell(self) -> None:
        """Map the particles that left the cell back into it; their pairs' images follow.

        ``x = x' + h s``: a bond or contact ``(i, j)`` keeps its branch vector with the image
        ``k + s_j - s_i``, and the Verlet reference positions move by ``h_ref s``.
        """
        cell = self._cell
        p = self.particles
        if cell is None or not p.n:
            return
        wrapped, shift = wrap_into_cell(p.position, cell.cell)
        if not shift.any():
            return
        p.position[:] = wrapped
        b = self.bonds
        if b.n:
            cell.bond_image[:] += shift[b.j] - shift[b.i]
        c = self.contacts
        if c.n:
            cell.contact_image[:] += shift[c.j] - shift[c.i]
            h_ref = np.linalg.inv(cell.reference_inverse)
            c.reference_position[:] -= shift @ h_ref.T

    # --- options that may change between steps ----------------------------------------------
    @property
    def gravity(self) -> tuple[float, float]:
        """Gravitational acceleration (g_x, g_y) [m/s^2]; assignment is validated."""
        return self._gravity

    @gravity.setter
    def gravity(self, value) -> None:
        self._gravity = _checked_gravity(value)

    @property
    def check_interval(self) -> int:
        """Steps between divergence checks (>= 1); assignment is validated."""
        return self._check_interval

    @check_interval.setter
    def check_interval(self, value) -> None:
        self._check_interval = _checked_interval(value)

    @property
    def local_damping(self) -> float:
        """Local non-viscous damping coefficient in ``[0, 1)``.

        Assignment is validated and re-derives the stable limit (it is divided by
        ``sqrt(1 + alpha)``); a value whose limit falls below the current step is refused
        with `UnstableTimeStep`.
        """
        return self._local_damping

    @local_damping.setter
    def local_damping(self, value) -> None:
        value = _checked_damping(value)
        old, old_stable = self._local_damping, self._stable
        self._local_damping = value
        self._stable = None
        limit = self.stable_time_step()
        if self._time_step > limit:
            self._local_damping, self._stable = old, old_stable
            raise UnstableTimeStep(
                f"local_damping {value!r} lowers the stable limit to {limit:.6g} s, below the "
                f"time_step {self._time_step:.6g} s; lower the step first (set_time_step)",
                self._time_step,
                limit,
            )

    # --- time step --------------------------------------------------------------------------
    @property
    def time_step(self) -> float:
        """The step [s]. Assignment is `set_time_step`: a step above the limit is refused."""
        return self._time_step

    @time_step.setter
    def time_step(self, dt: float) -> None:
        self.set_time_step(dt)

    def stable_time_step(self) -> float:
        """Predicted stable step [s] (Gershgorin bound, docs/design.md), cached per topology.

        The bound covers bonds, a bound for contacts and walls, and the extra per-particle
        stiffness of `set_extra_stiffness`; with local damping ``alpha`` it is divided by
        ``sqrt(1 + alpha)``.
        """
        if self._stable is None:
            self._stable = self._limit_for(self.classes)
        return self._stable

    def _limit_for(self, table: BondClassTable) -> float:
        """Predicted stable step [s] with the bond class table ``table`` (see above)."""
        extra = 0.0
        law = self._contact_law or self._wall_law
        if law is not None:
            extra = contact_omega2_bound(
                self.particles, law, self._rotation, bool(self._walls_list)
            )
        # the bond pass is kept for the class table in use (the extra stiffness of the pore
        # fluid changes at every remesh; the bonds' rows do not)
        parts = self._gershgorin.parts(
            self.particles, self.bonds, table, self._rotation, self.viscous,
            keep=table is self.classes,
            branch=None if self._cell is None else self._bond_branch(),
        )  # fmt: skip
        # local damping amplifies the force of the highest mode up to (1 + alpha) F:
        # the leapfrog limit becomes 2 / sqrt((1 + alpha) omega_max^2)
        return limit_from_parts(
            parts, self.particles, self._rotation, extra, self._extra_omega2
        ) / np.sqrt(1.0 + self._local_damping)

    def set_time_step(self, dt: float, *, allow_unstable: bool = False) -> None:
        """Set the step [s]; refuse one above the predicted stable limit.

        ``allow_unstable=True`` accepts any finite positive step: only for experiments on the
        stability limit itself (the run may diverge, or break bonds by the instability).
        """
        dt = check_real("time_step", dt)
        limit = self.stable_time_step()
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"time_step must be a finite number > 0 [s], got {dt!r}")
        if allow_unstable:
            self._time_step = float(dt)
            self._unstable_allowed = True
            return
        if np.isnan(limit):
            raise UnstableTimeStep(self._why_no_default_step(limit), float(dt), limit)
        if dt > limit:
            raise UnstableTimeStep(
                f"time_step {dt:.6g} s exceeds the predicted stable limit {limit:.6g} s "
                f"(Gershgorin bound over translational and rotational stiffness); "
                f"use at most {limit:.6g} s, e.g. the default {DEFAULT_SAFETY * limit:.6g} s",
                float(dt),
                limit,
            )
        self._time_step = float(dt)
        self._unstable_allowed = False

    def set_extra_stiffness(self, omega2) -> None:
        """Add a per-particle bound ``omega2`` [1/s^2] to the stable step.

        ``omega2`` (array ``(n,)`` or a scalar, finite, >= 0) is added to the Gershgorin rows of
        the free translational DOFs of each particle, so a caller can account for a stiffness
        the lattice does not know (e.g. the undrained stiffness of the pore fluid, about
        ``K_f / phi`` per cell over its mass). It replaces the previous extra stiffness, follows
        the particles through `reorder` and `remove_particles`, and clears the cached limit. If
        the current step exceeds the new limit, nothing changes and `UnstableTimeStep` is
        raised naming both limits (lower the step with `set_time_step` first).
        """
        n = self.particles.n
        arr = _as_float_array("omega2", omega2)
        if arr.ndim == 0:
            arr = np.full(n, float(arr))
        if arr.shape != (n,):
            raise ValueError(
                f"omega2 must be a scalar or an array of shape ({n},) [1/s^2], got shape "
                f"{arr.shape}"
            )
        bad = ~(np.isfinite(arr) & (arr >= 0.0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"omega2 must be finite and >= 0 [1/s^2]; particle {k} has {arr[k]!r}")
        before = self.stable_time_step()
        old, old_stable = self._extra_omega2, self._stable
        self._extra_omega2 = arr.copy() if np.any(arr > 0.0) else None
        self._stable = None
        limit = self.stable_time_step()
        if self._time_step > limit:
            self._extra_omega2, self._stable = old, old_stable
            raise UnstableTimeStep(
                f"time_step {self._time_step:.6g} s exceeds the stable limit {limit:.6g} s "
                f"with the extra stiffness (the limit was {before:.6g} s before it); lower the "
                f"step first, e.g. set_time_step({DEFAULT_SAFETY * limit:.6g})",
                self._time_step,
                limit,
            )

    def _why_no_default_step(self, limit: float) -> str:
        p = self.particles
        if np.isnan(limit):
            for name in ("radius", "mass", "inertia"):
                arr = getattr(p, name)
                bad = ~(np.isfinite(arr) & (arr > 0))
                if bad.any():
                    k = int(np.flatnonzero(bad)[0])
                    return (
                        f"the predicted stable step is NaN: particle {k} has {name} "
                        f"{float(arr[k])} (radius, mass and inertia must be finite and > 0)"
                    )
            return "the predicted stable step is NaN: a stiffness or mass is not finite"
        return (
            f"the predicted stable step is {float(limit)}: no bond, contact or wall stiffness acts "
            f"on a free degree of freedom (e.g. a lone particle without bonds and without a "
            f"contact law), so there is no default; give time_step explicitly"
        )

    # --- boundary conditions and loads -------------------------------------------------------
    def hold(self, index, dofs: str = "all", velocity=None, spin=None) -> float:
        """Hold DOFs of particles ``index`` at a velocity (fixed when it is zero).

        ``dofs`` is any combination of ``"x"``, ``"y"``, ``"r"`` or ``"all"``. ``velocity``
        [m/s] (shape (2,) or (k, 2)) and ``spin`` [rad/s] set the held velocity (default 0).
        The held velocity is the leapfrog half-step velocity: a velocity set before the step
        from t moves the particle over ``[t, t + dt]``.

        Holding changes the stable limit. If the current step exceeds the new limit it is
        lowered to ``DEFAULT_SAFETY`` times the limit with a `TimeStepLowered` warning (a step
        below the limit is kept). Returns the time step in force [s].
        """
        bits = {"x": HOLD_X, "y": HOLD_Y, "r": HOLD_ROTATION}
        if dofs == "all":
            mask = HOLD_ALL
        else:
            if not isinstance(dofs, str) or not dofs or any(c not in bits for c in dofs):
                raise ValueError(f"dofs must be 'all' or letters from 'xyr', got {dofs!r}")
            mask = np.uint8(sum(int(bits[c]) for c in set(dofs)))
        index = self._particle_index(index, "index")
        k = int(np.size(index))
        v = np.zeros(2) if velocity is None else _as_float_array("velocity", velocity)
        if v.shape not in ((2,), (k, 2)) or (np.ndim(index) == 0 and v.shape != (2,)):
            raise ValueError(
                f"velocity must have shape (2,) or ({k}, 2) [m/s] for {k} particles, got shape "
                f"{v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be finite [m/s], got {velocity!r}")
        if spin is not None:
            spin = _as_float_array("spin", spin)
            if spin.shape not in ((), (k,)) or (np.ndim(index) == 0 and spin.shape != ()):
                raise ValueError(
                    f"spin must be a number or have shape ({k},) [rad/s], got shape {spin.shape}"
                )
            if not np.all(np.isfinite(spin)):
                raise ValueError(f"spin must be finite [rad/s], got {spin!r}")
        p = self.particles
        p.constraint[index] |= mask
        if mask & HOLD_X:
            p.velocity[index, 0] = v[..., 0]
        if mask & HOLD_Y:
            p.velocity[index, 1] = v[..., 1]
        if mask & HOLD_ROTATION:
            p.spin[index] = 0.0 if spin is None else spin
        return self._limit_changed("hold")

    def release(self, index) -> float:
        """Free all DOFs of particles ``index``.

        Freeing DOFs lowers the stable limit; a step above it is lowered to
        ``DEFAULT_SAFETY`` times the new limit with a `TimeStepLowered` warning. Returns the
        time step in force [s].
        """
        self.particles.constraint[self._particle_index(index, "index")] = 0
        return self._limit_changed("release")

    def _limit_changed(self, what: str) -> float:
        self._stable = None
        self._gershgorin.clear()
        limit = self.stable_time_step()
        if self._time_step > limit:
            new = DEFAULT_SAFETY * limit
            warnings.warn(
                f"{what}() lowered the time step from {self._time_step:.6g} s to {new:.6g} s "
                f"(the stable limit is now {limit:.6g} s)",
                TimeStepLowered,
                stacklevel=3,
            )
            self._time_step = new
        return self._time_step

    def set_external_force(self, force, torque=None) -> None:
        """Set the external force [N] ``(n, 2)`` and torque [N m] ``(n,)`` on every particle.

        The step integrates them with gravity and the interaction forces; they stay constant
        until set again, and their work is booked as external work. ``torque=None`` leaves
        the torque as it is (zero unless set). Leapfrog timing: a force set at time t (between
        steps) acts first on ``v(t + dt/2)``, i.e. in the trapezoidal sense a step load starts
        half a step before t (docs/design.md, motion and time step).
        """
        n = self.particles.n
        f = _as_float_array("force", force)
        if f.shape != (n, 2):
            raise ValueError(f"force must have shape ({n}, 2) [N], got shape {f.shape}")
        _check_finite_rows("force", f)
        if torque is not None:
            t = _as_float_array("torque", torque)
            if t.shape != (n,):
                raise ValueError(f"torque must have shape ({n},) [N m], got shape {t.shape}")
            _check_finite_rows("torque", t)
            self.particles.external_torque[:] = t
        self.particles.external_force[:] = f

    def _particle_index(self, index, name: str) -> np.ndarray:
        """Validated particle indices (integers in range, or a boolean mask of length n)."""
        n = self.particles.n
        try:
            idx = np.asarray(index)
        except ValueError as err:  # ragged nesting
            raise ValueError(f"{name} must be integer particle indices, got {index!r}") from err
        if idx.dtype == bool:
            if idx.shape != (n,):
                raise ValueError(f"{name} as a mask must have shape ({n},), got {idx.shape}")
            return np.flatnonzero(idx)
        if idx.size == 0:
            return idx.astype(np.int64).ravel()
        if not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"{name} must hold integer particle indices, got dtype {idx.dtype}")
        if idx.min() < 0 or idx.max() >= n:
            bad = idx[(idx < 0) | (idx >= n)].ravel()[0]
            raise ValueError(f"{name} {int(bad)} is out of range [0, {n - 1}]")
        return idx

    # --- stepping -------------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` leapfrog steps, checking for divergence every ``check_interval``.

        The steps are counted across calls: ``step(1)`` called 200 times checks as often as
        ``step(200)`` once (a coupled loop advances the solid one step at a time, and a check
        per step cost it a fifth of the step at 10^4 particles).
        """
        remaining = _checked_step_count(n_steps)
        while remaining > 0:
            chunk = min(remaining, self._check_interval - self._steps_since_check)
            chunk = min(chunk, self._steps_to_next_wall_event())
            done = self._advance(chunk) if chunk > 0 else 0
            remaining -= done
            self._steps_since_check += done
            self._apply_wall_events()
            if self._cell is not None:
                self._wrap_into_cell()
            if self._steps_since_check >= self._check_interval:
                self.check()

    def _steps_to_next_wall_event(self) -> int:
        active = self._walls.active
        times = [w.remove_at for w, a in zip(self._walls_list, active, strict=True) if a]
        if not times or not np.isfinite(min(times)):
            return 1 << 62
        return max(0, int(np.ceil((min(times) - self.time) / self._time_step - 1e-9)))

    def _apply_wall_events(self) -> None:
        w = self._walls
        for k, wall in enumerate(self._walls_list):
            if w.active[k] and self.time >= wall.remove_at - 1e-12 * self._time_step:
                if self._track_energy and self.step_count > 0:
                    # the wall's forces at this time never act: the books of the last step
                    # lose their half of them and gain the energy of the wall's springs
                    opts = self._options(self._time_step, False)
                    diss, work = _kernels.vanishing_wall_books(
                        opts, self._kinematics(), w, self._w_params, k
                    )
                    self._ledger.wall_dissipation[PENDING] += diss
                    self._ledger.wall_work[PENDING] += work
                w.active[k] = False
                w.shear_force[:, k] = 0.0
                w.rolling_moment[:, k] = 0.0
                self._primed = False  # wall forces at this time must drop out

    def _options(self, dt: float, parallel: bool) -> _kernels.StepOptions:
        g, p = self._gravity, self.particles
        return _kernels.StepOptions(
            dt=float(dt),
            gravity_x=float(g[0]),
            gravity_y=float(g[1]),
            damping=float(self._local_damping),
            rebuild_disp2=(0.4 * self._skin) ** 2,
            rotation=self._rotation,
            viscous=self.viscous,
            track_energy=self._track_energy,
            parallel=bool(parallel),
            has_contacts=self._contact_law is not None,
            has_walls=bool(self._walls_list),
            initial_step=self.step_count == 0,
            has_bonds=self.bonds.n > 0,
            has_external=bool(p.external_force.any() or p.external_torque.any()),
            periodic=self._cell is not None,
            # with periodic contacts: the list is rebuilt when the affine strain since the last
            # build could have closed 0.2 skin of a listed gap (2 r_max + skin long at most)
            cell_rebuild_strain=(
                0.2 * self._skin / (2.0 * float(p.radius.max()) + self._skin) if p.n else 0.0
            ),
        )

    def _kinematics(self) -> _kernels.Kinematics:
        p = self.particles
        return _kernels.Kinematics(
            p.position,
            p.velocity,
            p.angle,
            p.spin,
            p.radius,
            p.mass,
            p.inertia,
            p.external_force,
            p.external_torque,
            p.constraint,
        )

    def _bond_arrays(self) -> _kernels.BondArrays:
        b = self.bonds
        offsets, entries = self._csr
        return _kernels.BondArrays(
            b.i,
            b.j,
            b.bond_class,
            b.force,
            b.moment,
            b.state,
            b.mode,
            b.time_yield,
            b.time_separation,
            offsets,
            entries,
        )

    def prime(self) -> None:
        """Form the bond forces at the current time without an increment (dt = 0).

        Called before the first step, and again after the state was changed from outside
        (``invalidate()``): yields a pre-stress beyond strength at once and sets the viscous
        forces from the current velocities.
        """
        self._check_state()  # positions or velocities set from outside are checked first
        self._grace_until = self.time + BREAK_RATE_GRACE_STEPS * self._time_step
        if self.step_count == 0:
            # velocities or holds set after construction count in the initial energy
            self._initial_energy = self._mechanical_energy_now()
        self._bond_pass(0.0)
        if self._track_energy:
            self._ledger.broken[BOOKED] += float(self._scratch.bond_blocks[:, 2].sum())
        if self._contact_law is not None:
            self._rebuild_contacts()
        if self._walls_list:
            opts = self._options(0.0, False)
            _kernels.wall_pass(opts, self._kinematics(), self._walls, self._w_params)
        self._primed = True

    def _bond_pass(self, dt: float, parallel: bool = False) -> np.ndarray:
        """One bond pass at the current time with increment ``dt`` [s]; returns the bond out.

        Updates the stored bond forces and states and writes the per-bond force and torques
        (``Fx, Fy, torque_i, torque_j`` of the force on i) to the scratch ``bond_out``.
        """
        opts = self._options(dt, parallel)
        bonds = self._bond_arrays()
        _kernels.bond_pass(
            self.time, opts, self._kinematics(), bonds, self.classes, self._scratch,
            self._cell_arrays(),
        )  # fmt: skip
        return self._scratch.bond_out

    def _rebuild_contacts(self) -> None:
        """Rebuild the Verlet list (history kept) and form its forces at the current time."""
        t0 = _time.perf_counter()
        p = self.particles
        if self._cell is None:
            c = ContactState.build(
                p.position,
                p.radius,
                self._skin,
                self.bonds,
                self.contacts,
                self._track_energy,
                rolling=self._c_params.k_roll > 0.0,
            )
        else:
            self._wrap_into_cell()
            c, image = periodic_contact_state(
                p.position, p.radius, self._skin, self.bonds, self._cell, self.contacts,
                rolling=self._c_params.k_roll > 0.0,
            )  # fmt: skip
            self._cell = self._cell._replace(
                contact_image=image, reference_inverse=np.linalg.inv(self._cell.cell)
            )
        opts = self._options(0.0, self._use_parallel())
        kin = self._kinematics()
        _kernels.contact_pass(
            opts, kin, c, self._bond_arrays(), self._c_params, self._cell_arrays()
        )
        self.contacts = c
        if self._walls_list:
            self._update_wall_near()
        self._verlet_rebuilds += 1
        self._verlet_seconds += _time.perf_counter() - t0

    def _update_wall_near(self) -> None:
        """Flag the disks that may touch a wall before the next Verlet-list build.

        Between builds no disk moves more than 0.4 skin, so a disk farther than ``r + skin``
        from every static wall cannot reach one. Without contacts (no rebuilds) or with a
        moving wall every disk is checked every step.
        """
        p, w = self.particles, self._walls
        if self._contact_law is None or np.any(w.velocity != 0.0):
            w.near[:] = 1
            return
        reach = self._skin
        _kernels_setup.near_walls(p.position, p.radius, reach, w.start, w.end, w.active, w.near)

    def _use_parallel(self) -> bool:
        if self.parallel is None:
            # on one numba thread the threaded passes only add their launch cost: about 1 ms
            # per call at 10^4 particles, paid every step by a coupled loop (same floats)
            if numba.get_num_threads() == 1:
                return False
            work = self.bonds.n + self.contacts.n + len(self._walls_list) * self.particles.n
            return work >= _kernels.PARALLEL_MIN_BONDS
        return bool(self.parallel)

    def invalidate(self) -> None:
        """Mark the bond forces stale after an outside change of positions or bond forces."""
        self._primed = False

    def _advance(self, n: int) -> int:
        if not self._primed:
            self.prime()
        opts = self._options(self._time_step, self._use_parallel())
        self.time, done, rebuild = _kernels.advance(
            n,
            self.time,
            opts,
            self._kinematics(),
            self._bond_arrays(),
            self.classes,
            self.contacts,
            self._c_params,
            self._walls,
            self._w_params,
            self._scratch,
            self._ledger,
            self._cell_arrays(),
        )
        self.step_count += done
        if rebuild:
            self._check_state()  # a runaway or non-finite position must not reach the broad phase
            self._rebuild_contacts()
        return done

    def pass_seconds(self, n_steps: int) -> dict[str, float]:
        """Advance ``n_steps`` steps one pass at a time and time each pass [s per step].

        The fused step (`step`) runs its passes inside one compiled loop; this runs the same
        passes, in the same order and with the same arithmetic, one Python call each, so the
        time of each is seen: ``particles`` (gather the bond, contact and wall rows and
        integrate), ``bonds``, ``contacts`` (the contact law over the Verlet pairs), ``walls``,
        and ``rebuild`` (Verlet-list builds, when the motion asks for one), each averaged over
        the steps. A profiling tool for benchmarks: the call overhead (tens of microseconds
        per pass) is included, divergence checks and scheduled wall removals wait for the
        next `step`, and a model that keeps the energy ledger is refused (the books are kept
        by the fused loop only).
        """
        steps = _checked_step_count(n_steps)
        if self._track_energy:
            raise ValueError("pass_seconds: not with track_energy (the fused step keeps the books)")
        if not self._primed:
            self.prime()
        opts = self._options(self._time_step, self._use_parallel())
        out = dict.fromkeys(("particles", "bonds", "contacts", "walls", "rebuild"), 0.0)
        clock = _time.perf_counter
        for _ in range(steps):
            kin, bonds, cell = self._kinematics(), self._bond_arrays(), self._cell_arrays()
            t_new = self.time + self._time_step
            t0 = clock()
            _kernels.particle_pass(
                opts, kin, bonds, self.contacts, self._walls, self._scratch, cell
            )
            if opts.periodic:
                _kernels.advance_cell(opts.dt, cell)
            t1 = clock()
            _kernels.bond_pass(t_new, opts, kin, bonds, self.classes, self._scratch, cell)
            t2 = clock()
            if opts.has_contacts:
                _kernels.contact_pass(opts, kin, self.contacts, bonds, self._c_params, cell)
            t3 = clock()
            if opts.has_walls:
                _kernels.wall_pass(opts, kin, self._walls, self._w_params)
            t4 = clock()
            self.time = t_new
            self.step_count += 1
            out["particles"] += t1 - t0
            out["bonds"] += t2 - t1
            out["contacts"] += t3 - t2
            out["walls"] += t4 - t3
            if opts.has_contacts and (
                self._scratch.particle_blocks[:, 3].max(initial=0.0) > opts.rebuild_disp2
                or (opts.periodic and _kernels.affine_strain(cell) > opts.cell_rebuild_strain)
            ):
                t5 = clock()
                self._rebuild_contacts()
                out["rebuild"] += clock() - t5
        return {k: v / steps for k, v in out.items()}

    def check(self) -> None:
        """Raise `SimulationDiverged` on a diverged run (docs/solid.md, stepping).

        Non-finite state, a position beyond ``MAX_POSITION_RADII`` radii, a particle moving
        more than r/2 per step, a break rate above ``BREAK_RATE_FRACTION`` in one step, and
        (with ``track_energy``) energy growth above ``ENERGY_GROWTH_FACTOR`` times the energy
        supplied; then lowers the step if the geometric stiffness of stretched bonds needs it.
        """
        self._steps_since_check = 0
        self._check_state()
        self._check_break_rate()
        self._check_energy_growth()
        self._follow_geometric_stiffness()

    def _check_state(self) -> None:
        """Non-finite or runaway positions and velocities (before every broad phase too)."""
        p = self.particles
        for name, arr in (("position", p.position), ("velocity", p.velocity), ("spin", p.spin)):
            bad = ~np.isfinite(arr)
            if bad.any():
                idx = int(np.flatnonzero(bad.reshape(p.n, -1).any(axis=1))[0])
                raise SimulationDiverged(
                    f"non-finite {name} at step {self.step_count} (t = {self.time:.6g} s), "
                    f"particle {idx}: {arr[idx]}{self._stretch_hint()}",
                    self.step_count,
                    idx,
                    name,
                )
        far = []
        if p.n and max(p.position.max(), -p.position.min()) > MAX_POSITION_RADII * p.radius.min():
            far = np.abs(p.position).max(axis=1) > MAX_POSITION_RADII * p.radius
        if np.any(far):
            idx = int(np.flatnonzero(far)[0])
            raise SimulationDiverged(
                f"runaway position at step {self.step_count} (t = {self.time:.6g} s), particle "
                f"{idx}: {p.position[idx]} m is more than {MAX_POSITION_RADII:.0e} radii "
                f"(r = {p.radius[idx]:.6g} m) from the origin, where float spacing no longer "
                f"resolves contacts; the step or the loading is unstable{self._stretch_hint()}",
                self.step_count,
                idx,
                "position",
            )
        speed = np.sqrt(np.einsum("ij,ij->i", p.velocity, p.velocity))
        ratio = speed * self._time_step / p.radius
        idx = int(np.argmax(ratio)) if p.n else 0
        if p.n and ratio[idx] > 0.5:
            raise SimulationDiverged(
                f"runaway velocity at step {self.step_count} (t = {self.time:.6g} s), particle "
                f"{idx}: |v| = {speed[idx]:.6g} m/s moves it {ratio[idx]:.3g} radii per step "
                f"(limit 0.5); the step or the loading is unstable{self._stretch_hint()}",
                self.step_count,
                idx,
                "velocity",
            )

    def _stretch_hint(self) -> str:
        """A clause naming large bond stretches (above 10 %) as a likely cause, else ''."""
        b = self.bonds
        if not b.n:
            return ""
        worst = float(self._bond_strain(np.where(np.isfinite(b.force), b.force, 0.0)).max())
        if not worst > 0.1:
            return ""
        return (
            f"; bonds are stretched up to a strain of {worst:.3g}: at large stretches the "
            f"rate-form law and its geometric stiffness may leave the step unstable"
        )

    def _bond_strain(self, force: np.ndarray) -> np.ndarray:
        """Per-bond strain ``|F| / (Kn (r_i + r_j))`` [-] of the bond forces ``force`` (nb, 2)."""
        b, p = self.bonds, self.particles
        kn = self.classes.kn[b.bond_class]
        return np.hypot(force[:, 0], force[:, 1]) / (kn * (p.radius[b.i] + p.radius[b.j]))

    def _check_break_rate(self) -> None:
        """Refuse more than ``BREAK_RATE_FRACTION`` of the intact bonds yielding in one step."""
        b = self.bonds
        intact = int(np.count_nonzero(b.state == INTACT)) if b.n else 0
        before, t0 = self._intact_at_check, self._time_at_check
        self._intact_at_check, self._time_at_check = intact, self.time
        lost = before - intact
        if lost < max(BREAK_RATE_MIN_BONDS, BREAK_RATE_FRACTION * before):
            return  # too few in the whole interval to exceed the rate in any one step
        t_yield = b.time_yield[b.time_yield > max(t0, self._grace_until)]
        if t_yield.size == 0:
            return
        step = np.floor((t_yield - t0) / self._time_step + 0.5).astype(np.int64)
        counts = np.bincount(step - step.min())
        worst = int(counts.max())
        if worst >= max(BREAK_RATE_MIN_BONDS, BREAK_RATE_FRACTION * before):
            at = t0 + (int(np.argmax(counts)) + step.min()) * self._time_step
            raise SimulationDiverged(
                f"break rate at step {self.step_count} (t = {self.time:.6g} s): {worst} of "
                f"{before} intact bonds yielded in the single step at t = {at:.6g} s (more than "
                f"{BREAK_RATE_FRACTION:g} of them); fracture cannot advance that fast, an "
                f"instability can: most likely the time step {self._time_step:.6g} s is too "
                f"large (predicted limit {self.stable_time_step():.6g} s){self._stretch_hint()}",
                self.step_count,
                None,
                "bonds",
            )

    def _check_energy_growth(self) -> None:
        """Refuse mechanical energy above ``ENERGY_GROWTH_FACTOR`` times the energy supplied."""
        if not self._track_energy or self.step_count == 0:
            return
        e = self._ledger
        mech = float(
            e.kinetic[BOOKED] + e.bond_stored[BOOKED] + e.contact_stored[BOOKED]
            + e.wall_stored[BOOKED]
        )  # fmt: skip
        supplied = float(e.initial[BOOKED] + e.external_work[BOOKED] + e.wall_work[BOOKED])
        allowed = ENERGY_GROWTH_FACTOR * max(supplied, 0.0) + self._energy_floor
        if mech > allowed:
            raise SimulationDiverged(
                f"energy growth at step {self.step_count} (t = {self.time:.6g} s): kinetic + "
                f"stored energy {mech:.6g} J exceeds {ENERGY_GROWTH_FACTOR:g} x the energy "
                f"supplied (initial + external work = {supplied:.6g} J); the run creates energy: "
                f"most likely the time step {self._time_step:.6g} s is too large (predicted "
                f"limit {self.stable_time_step():.6g} s){self._stretch_hint()}",
                self.step_count,
                None,
                "energy",
            )

    def _follow_geometric_stiffness(self) -> None:
        """Lower the step when stretched bonds' geometric stiffness ``F_n / d`` needs it.

        The cached limit (`stable_time_step`) holds the bond springs only. Once a bond strain
        exceeds ``GEOMETRIC_STRAIN`` (and each time it has grown by 10 % since), the limit is
        re-derived with ``Ks + max(F_n, 0) / d`` (per class, the largest) in place of ``Ks``;
        a step above it is lowered to ``DEFAULT_SAFETY`` times it with `TimeStepLowered`.
        Skipped after ``set_time_step(..., allow_unstable=True)``.
        """
        b = self.bonds
        if not b.n or self._unstable_allowed:
            return
        p = self.particles
        if self._bond_scale is None:  # smallest Kn (r_i + r_j): a force [N] per unit strain
            kn = self.classes.kn[b.bond_class]
            self._bond_scale = float(np.min(kn * (p.radius[b.i] + p.radius[b.j])))
        # cheap bound first (two reductions, no temporaries): |F| <= sqrt(2) max |F_x|, |F_y|
        bound = np.sqrt(2.0) * max(b.force.max(), -b.force.min()) / self._bond_scale
        if bound <= self._geometric_strain:
            return
        worst = float(self._bond_strain(b.force).max())
        if worst <= self._geometric_strain:
            return
        self._geometric_strain = 1.1 * worst
        fn, _ = self.bond_normal_shear()
        length = np.linalg.norm(self._bond_branch(), axis=1)
        live = b.state != SEPARATED
        geo = np.zeros(self.classes.n_classes)
        np.maximum.at(geo, b.bond_class[live], np.maximum(fn[live], 0.0) / length[live])
        table = self.classes._replace(ks=self.classes.ks + geo, kr=self.classes.kr + geo)
        limit = self._limit_for(table)
        if self._time_step > limit:
            new = DEFAULT_SAFETY * limit
            warnings.warn(
                f"stretched bonds (strain up to {worst:.3g}) add a geometric stiffness F_n / d "
                f"of up to {geo.max():.6g} N/m: the time step is lowered from "
                f"{self._time_step:.6g} s to {new:.6g} s at step {self.step_count} (limit "
                f"{limit:.6g} s)",
                TimeStepLowered,
                stacklevel=4,
            )
            self._time_step = new

    # --- energy -----------------------------------------------------------------------------------
    def stored_energy(self) -> float:
        """Elastic energy in the bonds [J]."""
        position = self.particles.position
        if self._cell is not None:
            return _periodic_bond_energy(self)
        return float(_kernels.stored_energy(position, self._bond_arrays(), self.classes))

    def contact_stored_energy(self) -> float:
        """Elastic energy in the contacts and wall contacts [J]."""
        k = self.contacts
        kin = self._kinematics()
        total = 0.0
        if self._contact_law is not None and k.n and self._cell is not None:
            total += _periodic_contact_energy(self)
        elif self._contact_law is not None and k.n:
            total += _kernels.contact_stored_energy(kin, k, self.bonds.state, self._c_params)
        if self._walls_list:
            total += _kernels.wall_stored_energy(kin, self._walls, self._w_params)
        return float(total)

    def _kinetic_energy_now(self, rows=None) -> float:
        p = self.particles
        m, v, inertia, w = p.mass, p.velocity, p.inertia, p.spin
        if rows is not None:
            m, v, inertia, w = m[rows], v[rows], inertia[rows], w[rows]
        kin = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        if self._rotation:
            kin += 0.5 * float(np.sum(inertia * w**2))
        return kin

    def _mechanical_energy_now(self) -> float:
        return self._kinetic_energy_now() + self.stored_energy() + self.contact_stored_energy()

    def energy(self) -> EnergyReport:
        """Energy bookkeeping at the time of the last force evaluation (needs track_energy)."""
        if not self._track_energy:
            raise RuntimeError("energy() needs LatticeModel(track_energy=True)")
        e = self._ledger
        if self.step_count == 0:
            kin = self._kinetic_energy_now()
            t = self.time
            stored = self.stored_energy() + self.contact_stored_energy()
            contact = 0.0
            # before the first step the state is the start: whatever it holds (velocities,
            # a pre-stress set after construction) is the initial energy
            initial = kin + stored
        else:
            kin = float(e.kinetic[BOOKED])
            t = self.time - self._time_step
            stored = float(e.bond_stored[BOOKED] + e.contact_stored[BOOKED] + e.wall_stored[BOOKED])
            contact = float(e.contact[BOOKED] + e.wall_dissipation[BOOKED])
            initial = float(e.initial[BOOKED])
        return EnergyReport(
            time=t,
            kinetic=kin,
            stored=stored,
            external_work=float(e.external_work[BOOKED] + e.wall_work[BOOKED]),
            contact=contact,
            removed=float(e.removed[BOOKED]),
            damping=float(e.damping[BOOKED]),
            viscous=float(e.viscous[BOOKED]),
            slip=float(e.slip[BOOKED]),
            broken=float(e.broken[BOOKED]),
            initial=initial,
        )

    # --- queries --------------------------------------------------------------------------------
    @property
    def counters(self) -> Counters:
        """Steps, Verlet-list rebuilds and bond failures since construction (`Counters`)."""
        bonds = _bond_counts(self.bonds) + self._removed_bond_counts
        return Counters(
            steps=int(self.step_count),
            verlet_rebuilds=int(self._verlet_rebuilds),
            verlet_rebuild_seconds=float(self._verlet_seconds),
            bonds_yielded_tensile=int(bonds[0]),
            bonds_yielded_shear=int(bonds[1]),
            bonds_separated_tensile=int(bonds[2]),
            bonds_separated_shear=int(bonds[3]),
        )

    def wall_forces(self) -> np.ndarray:
        """Total force [N] ``(n_walls, 2)`` the particles exert on each wall.

        At the last force evaluation (the end of the last step; zeros before the first step
        and for a wall that has vanished). The force on the particles is its negative.
        """
        return self._walls.force_blocks.sum(axis=0)

    def set_wall_velocity(self, k: int, velocity) -> None:
        """Set the translation velocity [m/s] ``(2,)`` of wall ``k`` from the next step on.

        For a servo-controlled platen (a confining pressure held by a wall, `coupling.labtests`).
        The wall moves rigidly from its current position; its work on the particles is booked
        with the velocity in force at each step (docs/solid.md, energy).
        """
        nw = len(self._walls_list)
        if not _is_whole(k) or not 0 <= int(k) < nw:
            raise ValueError(f"wall index k must be an integer in [0, {nw}), got {k!r}")
        v = _as_float_array("velocity", velocity)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"velocity must be two finite numbers [m/s], got {velocity!r}")
        self._walls.velocity[int(k)] = v
        if np.any(v != 0.0):
            self._walls.near[:] = 1  # a moving wall may reach any disk before the next build

    def wall_segments(self) -> np.ndarray:
        """Current end points [m] ``(n_walls, 2, 2)`` of the walls (moving walls move)."""
        return np.stack([self._walls.start, self._walls.end], axis=1).copy()

    def bond_normal_shear(self) -> tuple[np.ndarray, np.ndarray]:
        """Stored elastic normal (tension > 0) and shear force of every bond [N]."""
        b = self.bonds
        dx = self._bond_branch()
        n = dx / np.linalg.norm(dx, axis=1)[:, None]
        fn = np.einsum("ij,ij->i", b.force, n)
        fs = -b.force[:, 0] * n[:, 1] + b.force[:, 1] * n[:, 0]
        return fn, fs

    def bond_geometry(self) -> BondGeometry:
        """Length, opening and elastic stretch of every bond now (`BondGeometry`)."""
        p, b = self.particles, self.bonds
        length = np.linalg.norm(self._bond_branch(), axis=1)
        opening = length - p.radius[b.i] - p.radius[b.j]
        fn, _ = self.bond_normal_shear()
        return BondGeometry(length, opening, fn / self.classes.kn[b.bond_class])

    def intact_fraction(self) -> float:
        """Fraction of bonds still intact."""
        return float(np.mean(self.bonds.state == INTACT)) if self.bonds.n else 1.0

    # --- renumbering ------------------------------------------------------------------------------
    def remove_particles(self, index) -> np.ndarray:
        """Take particles out of the model (e.g. fragments that left through a trapdoor).

        Bonds and contacts touching them are dropped; everything else keeps its state and
        history, in the same order (`particles.id` and `bonds.id` keep the identities). With
        ``track_energy`` their kinetic energy and the stored energy of the dropped bonds and
        contacts are booked as ``removed``. Returns the kept (old) indices: new particle k is
        old particle ``keep[k]``.
        """
        p = self.particles
        mask = np.zeros(p.n, dtype=bool)
        mask[self._particle_index(index, "index")] = True
        keep = np.flatnonzero(~mask)
        if keep.size == p.n:
            return keep
        b = self.bonds
        self._removed_bond_counts += _bond_counts(b, mask[b.i] | mask[b.j])
        if self._track_energy:
            kin = self._kinetic_energy_now(mask)
            before = self.stored_energy() + self.contact_stored_energy()
        self._renumber(keep)
        if self._track_energy:
            after = self.stored_energy() + self.contact_stored_energy()
            self._ledger.removed[BOOKED] += kin + before - after
        return keep

    def reorder(self) -> np.ndarray:
        """Put the particles back in Morton order of their current positions.

        Granular flows scatter neighbours in memory; re-sorting restores locality (docs/design.md,
        architecture). Bonds, contact and wall histories follow their particles (the same path
        as `remove_particles`); ``particles.id`` keeps the identities. Returns the permutation
        applied (new index k holds the particle that was at ``perm[k]``).
        """
        perm = morton_order(self.particles.position)
        self._renumber(perm)
        return perm

    def _renumber(self, old_of_new: np.ndarray) -> None:
        """Renumber the particles: new particle k is old ``old_of_new[k]``.

        ``old_of_new`` is a subset (removal) or a permutation (reorder); every per-particle,
        per-bond, per-contact and per-wall-contact array follows.
        """
        if self._cell is not None:
            raise ValueError(
                "reorder and remove_particles are not available for a periodic cell (its "
                "images do not follow a renumbering yet); order the packing before construction"
            )
        n_old = self.particles.n
        new_of_old = np.full(n_old, -1, dtype=np.int64)
        new_of_old[old_of_new] = np.arange(old_of_new.size)
        order, swapped = self.bonds.renumbering(new_of_old)
        new_bond_of_old = np.full(self.bonds.n, -1, dtype=np.int64)
        new_bond_of_old[order] = np.arange(order.size)
        vis_prev = self._scratch.vis_prev
        if vis_prev.shape[0]:
            vis_prev = vis_prev[order].copy()
            vis_prev[swapped] *= -1.0  # the viscous force and moment act on i
        self.particles = self.particles.permuted(old_of_new)
        self.bonds = self.bonds.taken(order, swapped, new_of_old)
        if self.contacts.n:
            self.contacts = self.contacts.renumbered(new_of_old, new_bond_of_old)
        else:
            self.contacts = ContactState.empty(old_of_new.size)
        w = self._walls
        if w.shear_force.shape[0]:
            self._walls = w._replace(
                shear_force=w.shear_force[old_of_new].copy(),
                rolling_moment=(
                    w.rolling_moment[old_of_new].copy()
                    if w.rolling_moment.shape[0]
                    else w.rolling_moment
                ),
                previous_force=(
                    w.previous_force[old_of_new].copy()
                    if w.previous_force.shape[0]
                    else w.previous_force
                ),
                out=w.out[old_of_new].copy(),
                near=w.near[old_of_new].copy(),
            )
        if self._extra_omega2 is not None:
            self._extra_omega2 = self._extra_omega2[old_of_new].copy()
        self._rebuild_topology(vis_prev)
        self._intact_at_check = int(np.count_nonzero(self.bonds.state == INTACT))


_NO_CELL = _kernels.no_cell()  # what the kernels receive without a periodic cell (never read)


def _periodic_bond_energy(model: LatticeModel) -> float:
    """Elastic energy [J] of the non-separated bonds of a periodic cell (their branch vectors)."""
    b, t = model.bonds, model.classes
    live = b.state != SEPARATED
    if not live.any():
        return 0.0
    d = model._bond_branch()[live]
    length2 = np.einsum("ij,ij->i", d, d)
    n = d / np.sqrt(length2)[:, None]
    f = b.force[live]
    fn = np.einsum("ij,ij->i", f, n)
    fs = -f[:, 0] * n[:, 1] + f[:, 1] * n[:, 0]
    k = b.bond_class[live]
    energy = 0.5 * fn**2 / t.kn[k]
    ks, kr = t.ks[k], t.kr[k]
    energy += np.where(ks > 0, 0.5 * fs**2 / np.where(ks > 0, ks, 1.0), 0.0)
    moment2 = b.moment[live] ** 2
    energy += np.where(kr > 0, 0.5 * moment2 / (np.where(kr > 0, kr, 1.0) * length2), 0.0)
    return float(energy.sum())


def _periodic_contact_energy(model: LatticeModel) -> float:
    """Elastic energy [J] of the touching contacts of a periodic cell."""
    p, c, law = model.particles, model.contacts, model._c_params
    bond_state = model.bonds.state
    touching = c.bond < 0
    if bond_state.size:
        touching |= bond_state[np.maximum(c.bond, 0)] == SEPARATED
    delta = p.radius[c.i] + p.radius[c.j] - np.linalg.norm(model._contact_branch(), axis=1)
    touching &= delta > 0
    energy = 0.5 * law.kn * float(np.sum(delta[touching] ** 2))
    energy += 0.5 * law.inv_ks * float(np.sum(c.shear_force[touching] ** 2))
    if c.rolling_moment.size:
        energy += 0.5 * law.inv_k_roll * float(np.sum(c.rolling_moment[touching] ** 2))
    return energy


def _new_walls(
    walls, n: int, time: float, track_energy: bool, rolling: bool
) -> _kernels.WallArrays:
    nw = len(walls)
    npb = max(1, -(-n // _kernels.BLOCK))
    return _kernels.WallArrays(
        start=np.array([w.start for w in walls], dtype=float).reshape(nw, 2),
        end=np.array([w.end for w in walls], dtype=float).reshape(nw, 2),
        velocity=np.array([w.velocity for w in walls], dtype=float).reshape(nw, 2),
        active=np.array([w.remove_at > time for w in walls], dtype=bool),
        shear_force=np.zeros((n if nw else 0, nw)),
        rolling_moment=np.zeros((n if nw and rolling else 0, nw)),  # empty without rolling
        out=np.zeros((n if nw else 1, 3)),
        near=np.ones(n if nw else 1, dtype=np.uint8),
        energy_blocks=np.zeros((npb, 2)),
        force_blocks=np.zeros((npb, nw, 2)),
        previous_force=np.zeros((n if nw and track_energy else 0, nw, 3)),
    )


def _checked_damping(value) -> float:
    check_real("local_damping", value)
    if not (np.isfinite(value) and 0.0 <= value < 1.0):
        raise ValueError(f"local_damping must be in [0, 1), got {value!r}")
    return float(value)


def _is_whole(value) -> bool:
    """An integer, or a finite float with no fraction (bool and strings are not)."""
    if isinstance(value, bool | np.bool_):
        return False
    if isinstance(value, int | np.integer):
        return True
    return (
        isinstance(value, float | np.floating)
        and bool(np.isfinite(value))
        and (float(value).is_integer())
    )


def _checked_interval(value) -> int:
    if not _is_whole(value) or int(value) < 1:
        raise ValueError(f"check_interval must be an integer >= 1, got {value!r}")
    return int(value)


def _checked_gravity(value) -> tuple[float, float]:
    try:
        g = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        g = np.full(1, np.nan)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be two finite numbers [m/s^2], got {value!r}")
    return (float(g[0]), float(g[1]))


def _check_finite_rows(name: str, arr: np.ndarray) -> None:
    bad = ~np.isfinite(arr)
    if bad.any():
        k = int(np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))[0])
        raise ValueError(f"{name} must be finite; particle {k} has {arr[k]}")


def _checked_step_count(value) -> int:
    """``n_steps`` as an int: a whole, finite number >= 0 (bool and strings refused)."""
    if not _is_whole(value) or value < 0:
        raise ValueError(f"n_steps must be a whole number >= 0, got {value!r}")
    return int(value)


def _as_float_array(name: str, value) -> np.ndarray:
    if isinstance(value, str | bytes) or value is None:
        raise ValueError(f"{name} must be numbers, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numbers, got {value!r}") from err


_PARTICLE_SHAPES = (  # field, trailing shape, must be finite
    ("position", (2,), True),
    ("velocity", (2,), True),
    ("angle", (), True),
    ("spin", (), True),
    ("radius", (), False),
    ("mass", (), False),
    ("inertia", (), False),
    ("external_force", (2,), True),
    ("external_torque", (), True),
    ("constraint", (), False),
    ("id", (), False),
)


def _check_particle_arrays(particles: Particles) -> None:
    """Refuse particle fields of the wrong type, shape or (for state) non-finite values."""
    pos = particles.position
    if not isinstance(pos, np.ndarray) or pos.ndim != 2 or pos.shape[1] != 2:
        shape = getattr(pos, "shape", None)
        raise ValueError(f"particles.position must be an array of shape (n, 2) [m], got {shape}")
    n = pos.shape[0]
    for name, tail, finite in _PARTICLE_SHAPES:
        arr = getattr(particles, name)
        if not isinstance(arr, np.ndarray) or arr.shape != (n,) + tail:
            shape = getattr(arr, "shape", type(arr).__name__)
            raise ValueError(f"particles.{name} must have shape {(n,) + tail}, got {shape}")
        want = {"constraint": "u", "id": "i"}.get(name, "f")
        if arr.dtype.kind != want:
            raise ValueError(
                f"particles.{name} must have dtype kind {want!r} (as Particles.from_packing "
                f"makes it), got {arr.dtype}"
            )
        if finite:
            bad = ~np.isfinite(arr)
            if bad.any():
                k = int(np.flatnonzero(bad.reshape(n, -1).any(axis=1))[0])
                raise ValueError(f"particles.{name} must be finite; particle {k} has {arr[k]}")
    if particles.constraint.dtype != np.uint8:
        raise ValueError(f"particles.constraint must be uint8, got {particles.constraint.dtype}")
    far = np.abs(pos).max(axis=1) > MAX_POSITION_RADII * particles.radius if n else []
    if np.any(far):
        k = int(np.flatnonzero(far)[0])
        raise ValueError(
            f"particles.position of particle {k} ({pos[k]} m) is more than "
            f"{MAX_POSITION_RADII:.0e} radii from the origin: shift the scene closer to it"
        )


def _check_bond_arrays(bonds: Bonds) -> None:
    nb = bonds.i.shape[0] if isinstance(bonds.i, np.ndarray) else -1
    shapes = {"force": (nb, 2)}
    for name in ("i", "j", "bond_class", "force", "moment", "state", "mode"):
        arr = getattr(bonds, name)
        want = shapes.get(name, (nb,))
        if not isinstance(arr, np.ndarray) or arr.shape != want:
            shape = getattr(arr, "shape", type(arr).__name__)
            raise ValueError(f"bonds.{name} must have shape {want}, got {shape}")
    for name in ("force", "moment"):
        bad = ~np.isfinite(getattr(bonds, name))
        if bad.any():
            k = int(np.flatnonzero(bad.reshape(nb, -1).any(axis=1))[0])
            raise ValueError(f"bonds.{name} must be finite; bond {k} has {getattr(bonds, name)[k]}")


def _check_initial_pairs(particles: Particles, bonds: Bonds, contacts: bool) -> None:
    """Refuse coincident centres (naming the pair); warn on large overlaps that push apart.

    Overlaps of pairs held by an intact bond do not push (the bond law is incremental), nor
    do any without a contact law; the others above ``OVERLAP_WARNING_FRACTION`` of the
    smaller radius warn with `LargeInitialOverlap`, naming the largest.
    """
    if particles.n < 2:
        return
    p = particles
    bond_start = np.searchsorted(bonds.i, np.arange(p.n + 1)).astype(np.int64)
    pi, pj, pb = _kernels_setup.build_pairs(p.position, p.radius, 0.0, bond_start, bonds.j)
    if pi.size == 0:
        return
    d = np.linalg.norm(p.position[pj] - p.position[pi], axis=1)
    same = np.flatnonzero(d == 0.0)
    if same.size:
        a, b = int(pi[same[0]]), int(pj[same[0]])
        raise ValueError(
            f"particles {a} and {b} have the same centre {p.position[a]} m ({same.size} such "
            f"pairs): remove duplicates from the packing"
        )
    if not contacts:
        return
    free = pb < 0
    if bonds.n:
        free |= bonds.state[np.maximum(pb, 0)] == SEPARATED
    smaller = np.minimum(p.radius[pi], p.radius[pj])
    ratio = np.where(free, (p.radius[pi] + p.radius[pj] - d) / smaller, 0.0)
    k = int(np.argmax(ratio))
    if ratio[k] > OVERLAP_WARNING_FRACTION:
        warnings.warn(
            f"particles {int(pi[k])} and {int(pj[k])} overlap by {ratio[k]:.3g} of the smaller "
            f"radius ({int(np.count_nonzero(ratio > OVERLAP_WARNING_FRACTION))} pairs above "
            f"{OVERLAP_WARNING_FRACTION:g}) without a bond: the contact law will push them "
            f"apart at once",
            LargeInitialOverlap,
            stacklevel=3,
        )


def _energy_floor(particles, bonds, classes, law) -> float:
    """Energy [J] below which the energy-growth check does not act.

    Every bond and particle strained by 1e-6 of its size: the round-off of a model at rest
    with nothing supplied.
    """
    kn = float(classes.kn.max()) if classes.n_classes else 0.0
    if law is not None:
        kn = max(kn, float(law.normal_stiffness))
    size = 2.0 * float(particles.radius.mean()) if particles.n else 0.0
    count = max(bonds.n, particles.n, 1)
    return 0.5 * kn * (1e-6 * size) ** 2 * count
