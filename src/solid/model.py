"""The lattice model: state, options, the stable step, stepping, energy and divergence checks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from particle_lattice.geometry import Packing, find_bonds, morton_order

from . import _kernels
from .contacts import ContactLaw, ContactState, Wall, contact_omega2_bound
from .state import (
    HOLD_ALL,
    HOLD_ROTATION,
    HOLD_X,
    HOLD_Y,
    INTACT,
    BondClass,
    BondClassTable,
    Bonds,
    Particles,
)
from .timestep import stable_time_step

DEFAULT_SAFETY = 0.9  # default step = DEFAULT_SAFETY * predicted stable step


class UnstableTimeStep(ValueError):
    """A requested time step exceeds the predicted stable limit."""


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
    contacts and walls, and ``external_work`` includes the work of moving walls. The kinetic
    energy is the leapfrog one, ``1/2 m v(t - dt/2) . v(t + dt/2)`` (plus rotation), which the
    scheme conserves exactly for a linear undamped system. Bond bookkeeping is exact for linear
    systems; contacts are booked to first order in the step.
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


@dataclass
class LatticeModel:
    """A bonded particle lattice ready to step.

    Parameters
    ----------
    particles : Particles
    bonds : Bonds
    classes : BondClassTable
    rotation : bool
        Integrate spins and rotations (off: particles translate only; costs nothing).
    viscosity : bool
        Apply bond viscosities (off, or all zero: costs nothing).
    gravity : (float, float)
        Gravitational acceleration [m/s^2].
    local_damping : float
        Local non-viscous damping coefficient in ``[0, 1)`` (dynamic relaxation).
    time_step : float or None
        Step [s]; ``None`` takes ``DEFAULT_SAFETY`` times the predicted stable step. A larger
        step than the predicted limit is refused with `UnstableTimeStep`.
    track_energy : bool
        Accumulate external work and dissipation every step.
    check_interval : int
        Steps between checks for non-finite or runaway values (>= 1).
    parallel : bool or None
        Use the threaded passes; ``None`` chooses them from ``PARALLEL_MIN_BONDS`` bonds up.
    contact_law : ContactLaw or None
        Law of non-bonded contacts (separated bonds, fragments, loose grains); ``None``: no
        contact detection at all.
    walls : list of Wall
        Rigid segments (need a ``wall_law`` or a ``contact_law``).
    wall_law : ContactLaw or None
        Law of disk-wall contacts (default: ``contact_law``).
    skin : float or None
        Verlet skin [m] (default 0.3 of the smallest radius); the list is rebuilt when a particle
        has moved 0.4 skin since the last build.
    """

    particles: Particles
    bonds: Bonds
    classes: BondClassTable
    rotation: bool = True
    viscosity: bool = True
    gravity: tuple[float, float] = (0.0, 0.0)
    local_damping: float = 0.0
    time_step: float | None = None
    track_energy: bool = False
    check_interval: int = 200
    parallel: bool | None = None
    contact_law: ContactLaw | None = None
    walls: list = field(default_factory=list)
    wall_law: ContactLaw | None = None
    skin: float | None = None
    time: float = 0.0
    step_count: int = 0
    _csr: tuple = field(default=None, repr=False)
    _out: np.ndarray = field(default=None, repr=False)
    _energy: np.ndarray = field(default=None, repr=False)
    _initial_energy: float = field(default=None, repr=False)
    _stable: float = field(default=None, repr=False)

    def __post_init__(self):
        if not 0.0 <= self.local_damping < 1.0:
            raise ValueError(f"local_damping must be in [0, 1), got {self.local_damping!r}")
        if int(self.check_interval) < 1:
            raise ValueError(f"check_interval must be >= 1, got {self.check_interval!r}")
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be two finite numbers [m/s^2], got {self.gravity!r}")
        nb = self.bonds.n
        if nb and (
            self.bonds.i.max() >= self.particles.n or self.bonds.j.max() >= self.particles.n
        ):
            raise ValueError("bond particle index out of range")
        if nb and int(self.bonds.bond_class.max()) >= self.classes.n_classes:
            raise ValueError(
                f"bond_class {int(self.bonds.bond_class.max())} has no entry in the class table "
                f"(n_classes = {self.classes.n_classes})"
            )
        self.walls = list(self.walls)
        for w in self.walls:
            if not isinstance(w, Wall):
                raise TypeError(f"walls must be solid.Wall objects, got {type(w).__name__}")
        if self.walls and self.wall_law is None:
            if self.contact_law is None:
                raise ValueError("walls need a wall_law or a contact_law")
            self.wall_law = self.contact_law
        if self.skin is None:
            self.skin = 0.3 * float(self.particles.radius.min()) if self.particles.n else 0.0
        if not (np.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"skin must be a finite number > 0 [m], got {self.skin!r}")
        n = self.particles.n
        nw = len(self.walls)
        self._wall_p0 = np.array([w.start for w in self.walls], dtype=float).reshape(nw, 2)
        self._wall_p1 = np.array([w.end for w in self.walls], dtype=float).reshape(nw, 2)
        self._wall_v = np.array([w.velocity for w in self.walls], dtype=float).reshape(nw, 2)
        self._wall_active = np.array([w.remove_at > self.time for w in self.walls], dtype=bool)
        self._wall_fs = np.zeros((n if nw else 0, nw))
        self._wall_out = np.zeros((n if nw else 1, 3))
        self._wall_near = np.ones(n if nw else 1, dtype=np.uint8)
        self._w_params = (self.wall_law or self.contact_law or ContactLaw(1.0, 0.0)).params()
        self._c_params = (self.contact_law or ContactLaw(1.0, 0.0)).params()
        self.contacts = ContactState.empty(n)
        self._rebuild_topology()
        self._energy = np.zeros(26)
        self._primed = False
        limit = self.stable_time_step()
        if self.time_step is None:
            self.time_step = DEFAULT_SAFETY * limit
        else:
            self.set_time_step(self.time_step)
        if self.contact_law is not None:
            self._rebuild_contacts()
        self._initial_energy = self._mechanical_energy_now()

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

        Particles are put in Morton order when ``reorder`` (keeps bonded neighbours close in
        memory); ``model.order`` maps new to original indices.
        """
        order = morton_order(packing.position) if reorder else np.arange(packing.n)
        packing = packing.subset(order)
        classes = bond_class if isinstance(bond_class, list | tuple) else [bond_class]
        particles = Particles.from_packing(packing, density, thickness)
        bonds = Bonds.from_pairs(find_bonds(packing, gap_tolerance))
        model = cls(particles, bonds, BondClassTable.from_classes(classes), **options)
        model.order = order
        return model

    def _rebuild_topology(self):
        offsets, entries = _kernels.build_csr(self.particles.n, self.bonds.i, self.bonds.j)
        self._csr = (offsets, entries)
        self._out = np.zeros((self.bonds.n, 4))
        nbb = max(1, -(-self.bonds.n // _kernels.BLOCK))
        npb = max(1, -(-self.particles.n // _kernels.BLOCK))
        self._bond_blocks = np.zeros((nbb, 3))
        self._particle_blocks = np.zeros((npb, 6))
        self._wall_energy = np.zeros((npb, 2))
        self._vis_prev = np.zeros((self.bonds.n if self.track_energy else 0, 3))
        self._stable = None
        self._primed = False

    # --- time step --------------------------------------------------------------------------
    @property
    def viscous(self) -> bool:
        """Whether viscous bond forces are computed."""
        return bool(self.viscosity and self.classes.viscous)

    def stable_time_step(self) -> float:
        """Predicted stable step [s] (Gershgorin bound, docs/design.md), cached per topology.

        With local damping ``alpha`` the bound is divided by ``sqrt(1 + alpha)``.
        """
        if self._stable is None:
            extra = 0.0
            law = self.contact_law or self.wall_law
            if law is not None:
                extra = contact_omega2_bound(self.particles, law, self.rotation, bool(self.walls))
            # local damping amplifies the force of the highest mode up to (1 + alpha) F:
            # the leapfrog limit becomes 2 / sqrt((1 + alpha) omega_max^2)
            self._stable = stable_time_step(
                self.particles, self.bonds, self.classes, self.rotation, self.viscous, extra
            ) / np.sqrt(1.0 + self.local_damping)
        return self._stable

    def set_time_step(self, dt: float) -> None:
        """Set the step [s]; refuse one above the predicted stable limit."""
        limit = self.stable_time_step()
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"time_step must be a finite number > 0 [s], got {dt!r}")
        if dt > limit:
            raise UnstableTimeStep(
                f"time_step {dt:.6g} s exceeds the predicted stable limit {limit:.6g} s "
                f"(Gershgorin bound over translational and rotational stiffness); "
                f"use at most {limit:.6g} s, e.g. the default {DEFAULT_SAFETY * limit:.6g} s"
            )
        self.time_step = float(dt)

    # --- boundary conditions ------------------------------------------------------------------
    def hold(self, index, dofs: str = "all", velocity=None, spin=None) -> None:
        """Hold DOFs of particles ``index`` at a velocity (fixed when it is zero).

        ``dofs`` is any combination of ``"x"``, ``"y"``, ``"r"`` or ``"all"``. ``velocity``
        [m/s] (shape (2,) or (k, 2)) and ``spin`` [rad/s] set the held velocity (default 0).
        """
        bits = {"x": HOLD_X, "y": HOLD_Y, "r": HOLD_ROTATION}
        if dofs == "all":
            mask = HOLD_ALL
        else:
            if not dofs or any(c not in bits for c in dofs):
                raise ValueError(f"dofs must be 'all' or letters from 'xyr', got {dofs!r}")
            mask = np.uint8(sum(int(bits[c]) for c in set(dofs)))
        index = np.asarray(index)
        p = self.particles
        p.constraint[index] |= mask
        v = np.zeros(2) if velocity is None else np.asarray(velocity, dtype=float)
        if mask & HOLD_X:
            p.velocity[index, 0] = v[..., 0]
        if mask & HOLD_Y:
            p.velocity[index, 1] = v[..., 1]
        if mask & HOLD_ROTATION:
            p.spin[index] = 0.0 if spin is None else spin
        self._stable = None
        self.set_time_step(min(self.time_step, DEFAULT_SAFETY * self.stable_time_step()))

    def release(self, index) -> None:
        """Free all DOFs of particles ``index``."""
        self.particles.constraint[np.asarray(index)] = 0
        self._stable = None
        limit = self.stable_time_step()
        if self.time_step > limit:
            self.time_step = DEFAULT_SAFETY * limit

    # --- stepping -------------------------------------------------------------------------------
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` leapfrog steps, checking for divergence every ``check_interval``."""
        if int(n_steps) != n_steps or n_steps < 0:
            raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
        remaining = int(n_steps)
        while remaining > 0:
            chunk = min(remaining, int(self.check_interval))
            chunk = min(chunk, self._steps_to_next_wall_event())
            done = self._advance(chunk) if chunk > 0 else 0
            remaining -= done
            self._apply_wall_events()
            self.check()

    def _steps_to_next_wall_event(self) -> int:
        times = [w.remove_at for w, a in zip(self.walls, self._wall_active, strict=True) if a]
        if not times or not np.isfinite(min(times)):
            return 1 << 62
        return max(0, int(np.ceil((min(times) - self.time) / self.time_step - 1e-9)))

    def _apply_wall_events(self) -> None:
        for k, w in enumerate(self.walls):
            if self._wall_active[k] and self.time >= w.remove_at - 1e-12 * self.time_step:
                self._wall_active[k] = False
                self._wall_fs[:, k] = 0.0
                self._primed = False  # wall forces at this time must drop out

    def prime(self) -> None:
        """Form the bond forces at the current time without an increment (dt = 0).

        Called before the first step, and again after the state was changed from outside
        (``invalidate()``): yields a pre-stress beyond strength at once and sets the viscous
        forces from the current velocities.
        """
        p = self.particles
        if self.step_count == 0:
            # velocities or holds set after construction count in the initial energy
            self._initial_energy = self._mechanical_energy_now()
        self._bond_pass(0.0)
        if self.track_energy:
            self._energy[4] += float(self._bond_blocks[:, 2].sum())
        if self.contact_law is not None:
            self._rebuild_contacts()
        if self.walls:
            _kernels.wall_pass(
                0.0, p.position, p.velocity, p.spin, p.radius, self._wall_p0, self._wall_p1,
                self._wall_v, self._wall_active, self._wall_fs, self._w_params, self.rotation,
                self._wall_out, self._wall_energy, False, self._wall_near,
            )  # fmt: skip
        self._primed = True

    def _bond_pass(self, dt: float, parallel: bool = False) -> np.ndarray:
        """One bond pass at the current time with increment ``dt`` [s]; returns ``_out``.

        Updates the stored bond forces and states and writes the per-bond force and torques
        (``Fx, Fy, torque_i, torque_j`` of the force on i) to ``self._out``.
        """
        p, b, c = self.particles, self.bonds, self.classes
        _kernels.bond_pass(
            self.time, dt, p.position, p.velocity, p.spin, p.radius, b.i, b.j, b.bond_class,
            b.force, b.moment, b.state, b.mode, b.time_yield, b.time_separation, c.kn, c.ks,
            c.kr, c.eta_n, c.eta_s, c.eta_r, c.tensile_force, c.cohesion_force, c.tan_phi,
            c.alpha, self.rotation, self.viscous, self._out, self._bond_blocks, self._vis_prev,
            self.track_energy and self.viscous, parallel,
        )  # fmt: skip
        return self._out

    def _rebuild_contacts(self) -> None:
        """Rebuild the Verlet list (history kept) and form its forces at the current time."""
        p = self.particles
        c = ContactState.build(p.position, p.radius, self.skin, self.bonds, self.contacts)
        _kernels.contact_pass(
            0.0, p.position, p.velocity, p.spin, p.radius, c.i, c.j, c.bond, self.bonds.state,
            c.shear_force, c.rolling_moment, self._c_params, self.rotation, c.out,
            c.energy_blocks, self._use_parallel(), self.track_energy,
        )  # fmt: skip
        self.contacts = c
        self.contact_rebuilds = getattr(self, "contact_rebuilds", 0) + 1
        if self.walls:
            self._update_wall_near()

    def _update_wall_near(self) -> None:
        """Flag the disks that may touch a wall before the next Verlet-list build.

        Between builds no disk moves more than 0.4 skin, so a disk farther than ``r + skin``
        from every static wall cannot reach one. Without contacts (no rebuilds) or with a
        moving wall every disk is checked every step.
        """
        p = self.particles
        if self.contact_law is None or np.any(self._wall_v != 0.0):
            self._wall_near[:] = 1
            return
        _kernels.near_walls(
            p.position, p.radius, float(self.skin), self._wall_p0, self._wall_p1,
            self._wall_active, self._wall_near,
        )  # fmt: skip

    def _use_parallel(self) -> bool:
        if self.parallel is None:
            work = self.bonds.n + self.contacts.n + len(self.walls) * self.particles.n
            return work >= _kernels.PARALLEL_MIN_BONDS
        return bool(self.parallel)

    def invalidate(self) -> None:
        """Mark the bond forces stale after an outside change of positions or bond forces."""
        self._primed = False

    def _advance(self, n: int) -> None:
        if not self._primed:
            self.prime()
        p, b, c = self.particles, self.bonds, self.classes
        offsets, entries = self._csr
        k = self.contacts
        has_contacts = self.contact_law is not None
        self.time, done, rebuild = _kernels.advance(
            n, self.time, self.time_step, p.position, p.velocity, p.angle, p.spin, p.radius,
            p.mass, p.inertia, p.applied_force, p.applied_torque, p.constraint,
            float(self.gravity[0]), float(self.gravity[1]), float(self.local_damping),
            offsets, entries, b.i, b.j, b.bond_class, b.force, b.moment, b.state, b.mode,
            b.time_yield, b.time_separation, c.kn, c.ks, c.kr, c.eta_n, c.eta_s, c.eta_r,
            c.tensile_force, c.cohesion_force, c.tan_phi, c.alpha, self.rotation, self.viscous,
            self.track_energy, self._out, self._bond_blocks, self._particle_blocks, self._energy,
            self._use_parallel(), has_contacts, k.i, k.j, k.bond, k.shear_force,
            k.rolling_moment, self._c_params, k.out, k.offsets, k.entries, k.energy_blocks,
            k.reference_position if has_contacts else p.position, (0.4 * self.skin) ** 2,
            bool(self.walls), self._wall_p0, self._wall_p1, self._wall_v, self._wall_active,
            self._wall_fs, self._w_params, self._wall_out, self._wall_energy, self._vis_prev,
            self.step_count == 0, self._wall_near,
        )  # fmt: skip
        self.step_count += done
        if rebuild:
            self._rebuild_contacts()
        return done

    def check(self) -> None:
        """Raise `SimulationDiverged` on non-finite state or a particle moving > r/2 per step."""
        p = self.particles
        for name, arr in (("position", p.position), ("velocity", p.velocity), ("spin", p.spin)):
            bad = ~np.isfinite(arr)
            if bad.any():
                idx = int(np.flatnonzero(bad.reshape(p.n, -1).any(axis=1))[0])
                raise SimulationDiverged(
                    f"non-finite {name} at step {self.step_count} (t = {self.time:.6g} s), "
                    f"particle {idx}: {arr[idx]}",
                    self.step_count, idx, name,
                )  # fmt: skip
        speed = np.sqrt(np.einsum("ij,ij->i", p.velocity, p.velocity))
        ratio = speed * self.time_step / p.radius
        idx = int(np.argmax(ratio)) if p.n else 0
        if p.n and ratio[idx] > 0.5:
            raise SimulationDiverged(
                f"runaway velocity at step {self.step_count} (t = {self.time:.6g} s), particle "
                f"{idx}: |v| = {speed[idx]:.6g} m/s moves it {ratio[idx]:.3g} radii per step "
                f"(limit 0.5); the step or the loading is unstable",
                self.step_count, idx, "velocity",
            )  # fmt: skip

    # --- energy -----------------------------------------------------------------------------------
    def stored_energy(self) -> float:
        """Elastic energy in the bonds [J]."""
        b, c = self.bonds, self.classes
        return float(
            _kernels.stored_energy(
                self.particles.position,
                b.i,
                b.j,
                b.bond_class,
                b.force,
                b.moment,
                b.state,
                c.kn,
                c.ks,
                c.kr,
            )  # fmt: skip
        )

    def contact_stored_energy(self) -> float:
        """Elastic energy in the contacts and wall contacts [J]."""
        p, k = self.particles, self.contacts
        total = 0.0
        if self.contact_law is not None and k.n:
            total += _kernels.contact_stored_energy(
                p.position, p.radius, k.i, k.j, k.bond, self.bonds.state, k.shear_force,
                k.rolling_moment, self._c_params,
            )  # fmt: skip
        if self.walls:
            total += _kernels.wall_stored_energy(
                p.position, p.radius, self._wall_p0, self._wall_p1, self._wall_active,
                self._wall_fs, self._w_params,
            )  # fmt: skip
        return float(total)

    def _mechanical_energy_now(self) -> float:
        p = self.particles
        kin = 0.5 * float(np.sum(p.mass * np.einsum("ij,ij->i", p.velocity, p.velocity)))
        if self.rotation:
            kin += 0.5 * float(np.sum(p.inertia * p.spin**2))
        return kin + self.stored_energy() + self.contact_stored_energy()

    def energy(self) -> EnergyReport:
        """Energy bookkeeping at the time of the last force evaluation (needs track_energy)."""
        if not self.track_energy:
            raise RuntimeError("energy() needs LatticeModel(track_energy=True)")
        e = self._energy
        if self.step_count == 0:
            p = self.particles
            kin = 0.5 * float(np.sum(p.mass * np.einsum("ij,ij->i", p.velocity, p.velocity)))
            if self.rotation:
                kin += 0.5 * float(np.sum(p.inertia * p.spin**2))
            t = self.time
        else:
            kin = float(e[5])
            t = self.time - self.time_step
        if self.step_count == 0:
            stored = self.stored_energy() + self.contact_stored_energy()
            contact = 0.0
        else:
            stored = float(e[6] + e[10] + e[11])
            contact = float(e[7] + e[9])
        # initial: the leapfrog energy 1/2 m v(-dt/2).v(+dt/2) + stored at the first step
        initial = self._initial_energy if self.step_count == 0 else float(e[24])
        return EnergyReport(
            time=t, kinetic=kin, stored=stored, external_work=float(e[0] + e[8]),
            contact=float(contact),
            removed=float(e[25]),
            damping=float(e[1]), viscous=float(e[2]), slip=float(e[3]), broken=float(e[4]),
            initial=initial,
        )  # fmt: skip

    # --- queries --------------------------------------------------------------------------------
    def bond_normal_shear(self) -> tuple[np.ndarray, np.ndarray]:
        """Stored elastic normal (tension > 0) and shear force of every bond [N]."""
        p, b = self.particles, self.bonds
        dx = p.position[b.j] - p.position[b.i]
        n = dx / np.linalg.norm(dx, axis=1)[:, None]
        fn = np.einsum("ij,ij->i", b.force, n)
        fs = -b.force[:, 0] * n[:, 1] + b.force[:, 1] * n[:, 0]
        return fn, fs

    def intact_fraction(self) -> float:
        """Fraction of bonds still intact."""
        return float(np.mean(self.bonds.state == INTACT)) if self.bonds.n else 1.0

    def remove_particles(self, index) -> np.ndarray:
        """Take particles out of the model (e.g. fragments that left through a trapdoor).

        Bonds and contacts touching them are dropped; everything else keeps its state and
        history, in the same order. With ``track_energy`` their kinetic energy and the stored
        energy of the dropped bonds and contacts are booked as ``removed``. ``self.order``
        keeps mapping current indices to the original packing. Returns the kept indices.
        """
        p = self.particles
        mask = np.zeros(p.n, dtype=bool)
        mask[np.asarray(index)] = True
        keep = np.flatnonzero(~mask)
        if keep.size == p.n:
            return keep
        new_of_old = np.full(p.n, -1, dtype=np.int64)
        new_of_old[keep] = np.arange(keep.size)
        b = self.bonds
        kb = ~(mask[b.i] | mask[b.j])
        new_bond_of_old = np.cumsum(kb) - 1  # valid where kb
        k = self.contacts
        kc = ~(mask[k.i] | mask[k.j]) if k.n else np.zeros(0, dtype=bool)
        if self.track_energy:
            kin = 0.5 * np.sum(p.mass[mask] * np.einsum("ij,ij->i", p.velocity[mask],
                                                          p.velocity[mask]))  # fmt: skip
            if self.rotation:
                kin += 0.5 * np.sum(p.inertia[mask] * p.spin[mask] ** 2)
            before = self.stored_energy() + self.contact_stored_energy()
        self.particles = p.permuted(keep)
        self.bonds = Bonds(
            i=new_of_old[b.i[kb]].astype(np.int32), j=new_of_old[b.j[kb]].astype(np.int32),
            bond_class=b.bond_class[kb], force=b.force[kb], moment=b.moment[kb],
            state=b.state[kb], mode=b.mode[kb], time_yield=b.time_yield[kb],
            time_separation=b.time_separation[kb],
        )  # fmt: skip
        if self._vis_prev.shape[0]:
            self._vis_prev = self._vis_prev[kb].copy()
        if k.n:
            self.contacts = ContactState(
                i=new_of_old[k.i[kc]].astype(np.int32), j=new_of_old[k.j[kc]].astype(np.int32),
                bond=np.where(k.bond[kc] >= 0, new_bond_of_old[np.maximum(k.bond[kc], 0)], -1),
                shear_force=k.shear_force[kc],
                rolling_moment=k.rolling_moment[kc], out=k.out[kc], offsets=k.offsets,
                entries=k.entries, reference_position=k.reference_position,
                energy_blocks=k.energy_blocks,
            )  # fmt: skip
        else:
            self.contacts = ContactState.empty(keep.size)
        if self._wall_fs.shape[0]:
            self._wall_fs = self._wall_fs[keep].copy()
            self._wall_out = self._wall_out[keep].copy()
            self._wall_near = self._wall_near[keep].copy()
        if hasattr(self, "order"):
            self.order = self.order[keep]
        vis_prev = self._vis_prev
        self._rebuild_topology()
        self._vis_prev = vis_prev
        if self.track_energy:
            after = self.stored_energy() + self.contact_stored_energy()
            self._energy[25] += kin + before - after
        return keep

    def reorder(self) -> np.ndarray:
        """Put the particles back in Morton order of their current positions.

        Granular flows scatter neighbours in memory; re-sorting restores locality (docs/design.md,
        architecture). Bonds, contact histories and wall histories follow their particles;
        ``self.order`` keeps mapping current indices to the original packing. Returns the
        permutation applied (new index k holds the particle that was at ``perm[k]``).
        """
        perm = morton_order(self.particles.position)
        inverse = np.empty_like(perm)
        inverse[perm] = np.arange(perm.size)
        self.particles = self.particles.permuted(perm)
        self.bonds = self.bonds.renumbered(inverse)
        if self._wall_fs.shape[0]:
            self._wall_fs = self._wall_fs[perm].copy()
            self._wall_near = self._wall_near[perm].copy()
        if self.contacts.n:
            old = self.contacts
            a, b = inverse[old.i], inverse[old.j]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            key = np.lexsort((hi, lo))
            # swapping i and j flips the sign of the shear force and rolling moment
            sign = np.where(a > b, -1.0, 1.0)[key]
            self.contacts = ContactState(
                i=lo[key].astype(np.int32), j=hi[key].astype(np.int32), bond=old.bond[key],
                shear_force=old.shear_force[key] * sign,
                rolling_moment=old.rolling_moment[key] * sign,
                out=old.out, offsets=old.offsets, entries=old.entries,
                reference_position=old.reference_position, energy_blocks=old.energy_blocks,
            )  # fmt: skip
        if hasattr(self, "order"):
            self.order = self.order[perm]
        self._rebuild_topology()
        return perm
