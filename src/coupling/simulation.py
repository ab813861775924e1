"""The coupled simulation: a lattice model, optionally a pore fluid, and what happens when.

`Simulation` composes a `solid.LatticeModel` and, only when the scene has one, a pore fluid
(`PoreFluid`, carried out by a `fluid.DarcyFlow` on the Delaunay mesh of the particle centres).
One pass of the loop (`Simulation.run`), the staggered scheme of docs/coupling.md:

1. the solid advances ``n`` steps, up to the next coupling step or trigger, with the pressure
   forces held;
2. solid to fluid: the mesh follows the particles (rebuilt when it must be), the pore volume
   and the side permeability follow from the new positions and bond states, the fluid takes
   the volume change at fixed mass (undrained) and advances over the same ``n dt``;
3. fluid to solid: the pressure forces at the new pressures and positions are set on the
   particles for the next pass;
4. the actions whose trigger fires are called with a read-only view.

Without a fluid, steps 2 and 3 do not exist and the solid advances from one trigger to the
next in one call. The splitting is first order in the coupling interval (docs/coupling.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from particle_lattice import fluid as fl
from particle_lattice import geometry, solid

from . import _kernels
from . import exchange as ex
from .triggers import NEVER, TIME_TOLERANCE, Every, Trigger

#: The smallest angle of the fluid mesh is checked again after the particles have moved this many
#: smallest radii since the last check (the angles cannot change without relative motion).
ANGLE_CHECK_MOTION = 0.05

__all__ = ["FacePressure", "PoreFluid", "RemeshPolicy", "Simulation", "SimulationView"]


@dataclass(frozen=True)
class FacePressure:
    """Pressure on the mesh-boundary faces of a set of particles: a borehole or crack wall.

    The fluid in a hole (or in a crack left out of the mesh) pushes on the boundary faces of
    the wall particles' dual cells without entering the rock; to let it enter as well, give
    the same nodes a `fluid.PressureBC` (docs/coupling.md, pressure forces).

    Parameters
    ----------
    nodes : array_like of int
        Particles (mesh nodes) whose boundary faces carry the pressure.
    pressure : float or callable
        [Pa]: a constant, or ``f(t) -> float`` (e.g. `fluid.BoreholePressure`).
    """

    nodes: np.ndarray
    pressure: float | Callable[[float], float]

    def __post_init__(self):
        nodes = np.unique(np.asarray(self.nodes).ravel())
        if nodes.size == 0 or not np.issubdtype(nodes.dtype, np.integer) or nodes.min() < 0:
            raise ValueError(
                f"FacePressure.nodes must be non-negative integer indices (at least one), "
                f"got {self.nodes!r}"
            )
        object.__setattr__(self, "nodes", nodes.astype(np.int64))
        if not callable(self.pressure) and not np.isfinite(self.pressure):
            raise ValueError(
                f"FacePressure.pressure must be finite or callable, got {self.pressure!r}"
            )

    def value(self, t: float) -> float:
        """Pressure at time ``t`` [Pa]."""
        v = float(self.pressure(t)) if callable(self.pressure) else float(self.pressure)
        if not np.isfinite(v):
            raise ValueError(f"FacePressure.pressure({t!r}) = {v!r} is not finite")
        return v


@dataclass(frozen=True)
class RemeshPolicy:
    """When the fluid mesh is rebuilt from the current particle positions.

    The mesh keeps its topology while the motion is small; it is rebuilt (with a
    mass-conserving transfer of the fluid) when

    - a triangle has inverted or collapsed (`geometry.TriangleMesh.moved` refuses it), or
    - a triangle's smallest angle falls below ``min_angle`` [deg], or
    - a particle has moved more than ``max_displacement`` times the smallest radius since the
      last build (the triangulation is then no longer Delaunay, in general).

    With ``incremental`` (the default) a mesh whose triangles are all still valid is repaired
    by edge flips (`geometry.flipped_to_delaunay`: the same domain, Delaunay again, a few
    hundredths of the cost of a new triangulation); an inverted triangle, or a mesh made of
    bonds only (``PoreFluid.bonded_mesh``), takes a new triangulation (`delaunay_mesh`).

    Parameters
    ----------
    min_angle : float
        [deg] in [0, 30).
    max_displacement : float
        Fraction of the smallest radius [-], > 0.
    incremental : bool
        Repair by flips where possible (else always triangulate anew).
    conductance_motion : float
        Fraction of the smallest radius [-], >= 0: the side conductances (which follow the
        shape of the triangles) are recomputed from the current positions once a particle has
        moved this far since they last were, and whenever a side's permeability changes (a
        bond separates, an opening changes); 0: at every coupling step. Pore volumes and
        pressure forces always take the current positions. The default 1e-4 keeps the
        conductances within about 0.025 % of the current geometry's on a lattice
        (docs/coupling.md).
    """

    min_angle: float = 5.0
    max_displacement: float = 0.5
    incremental: bool = True
    conductance_motion: float = 1e-4

    def __post_init__(self):
        if not (np.isfinite(self.min_angle) and 0.0 <= self.min_angle < 30.0):
            raise ValueError(
                f"RemeshPolicy.min_angle must be in [0, 30) [deg], got {self.min_angle!r}"
            )
        if not (np.isfinite(self.max_displacement) and self.max_displacement > 0):
            raise ValueError(
                f"RemeshPolicy.max_displacement must be a finite number > 0, "
                f"got {self.max_displacement!r}"
            )
        if not (np.isfinite(self.conductance_motion) and self.conductance_motion >= 0):
            raise ValueError(
                f"RemeshPolicy.conductance_motion must be a finite number >= 0, "
                f"got {self.conductance_motion!r}"
            )


@dataclass(frozen=True)
class PoreFluid:
    """The pore fluid of a coupled scene.

    Node ``a`` of the fluid mesh is particle ``a`` of the model, so boundary conditions name
    particle indices (in the model's current order).

    Parameters
    ----------
    fluid : fluid.Liquid or fluid.IdealGas
    permeability : coupling.exchange.PermeabilityLaw
        Matrix permeability, crack law, cap.
    pressure : float or array_like (n_particles,)
        Initial pore pressure [Pa].
    pressure_bcs, inflow_bcs : sequence of fluid.PressureBC / fluid.InflowBC
        Drained boundaries, boreholes, injection. Everything else is no-flow.
    scheme : fluid.Explicit, fluid.Diagonal or fluid.Theta
        Time scheme of the fluid over each coupling interval (default explicit, sub-cycled).
    ambient_pressure : float
        Pressure on every boundary face without a prescribed pressure [Pa] (free surfaces and
        the skin of undrained boundaries).
    traction : {"full", "seed"}
        Pressure force: the full, energy-consistent force (Biot alpha = 1), or the seed's
        ``(1 - phi)`` form (buoyancy only; kept for comparison: docs/coupling.md).
    max_side_factor : float or None
        Triangle removal criterion of `geometry.delaunay_mesh` (holes, free surfaces).
    remesh : RemeshPolicy
    coupling_interval : int
        Mechanical steps per coupling step (>= 1; 1 by default: the pressure force is then as
        current as the contact forces, and the undrained stiffness is integrated stably).
    joint_aperture : array_like (n_bonds,) or None
        Initial hydraulic aperture [m] of the bonds that lie on joints (NaN elsewhere).
    mesh : geometry.TriangleMesh or None
        The initial fluid mesh (nodes = particles, in the model's order); ``None`` builds the
        Delaunay mesh of the particle centres (`max_side_factor`, `bonded_mesh`). A given mesh
        serves lattices whose Delaunay triangulation is degenerate (a square lattice, where a
        consistent choice of diagonals keeps the dual cells equal); rebuilds are Delaunay.
    face_pressures : sequence of FacePressure
        Pressures on boundary faces by owner particle (boreholes, cracks outside the mesh);
        they take precedence over prescribed and ambient pressures.
    min_porosity : float
        Floor of the nodal porosity [-], in [0, 0.5) (`coupling.exchange.pore_volume`): 0
        refuses a cell that has collapsed onto its grains; a blast's crushed zone needs a floor.
    bonded_mesh : bool
        Keep only the triangles whose three sides are bonds (`geometry.delaunay_mesh` with
        ``bonds``): the triangles across separated bonds of a pre-cut crack are left out, so
        the crack is a slit in the fluid mesh whose faces carry a `FacePressure`.
    """

    fluid: fl.Liquid | fl.IdealGas
    permeability: ex.PermeabilityLaw
    pressure: float | np.ndarray = 0.0
    pressure_bcs: tuple = ()
    inflow_bcs: tuple = ()
    scheme: fl.Explicit | fl.Diagonal | fl.Theta = field(default_factory=fl.Explicit)
    ambient_pressure: float = 0.0
    traction: str = "full"
    max_side_factor: float | None = geometry.mesh.DEFAULT_MAX_SIDE_FACTOR
    remesh: RemeshPolicy = field(default_factory=RemeshPolicy)
    coupling_interval: int = 1
    joint_aperture: np.ndarray | None = None
    face_pressures: tuple = ()
    bonded_mesh: bool = False
    mesh: geometry.TriangleMesh | None = None
    min_porosity: float = 0.0

    def __post_init__(self):
        if not isinstance(self.fluid, fl.Liquid | fl.IdealGas):
            raise ValueError(
                f"PoreFluid.fluid must be a fluid.Liquid or fluid.IdealGas, got {self.fluid!r}"
            )
        if not isinstance(self.permeability, ex.PermeabilityLaw):
            raise ValueError("PoreFluid.permeability must be a coupling.exchange.PermeabilityLaw")
        if self.traction not in ("full", "seed"):
            raise ValueError(f"PoreFluid.traction must be 'full' or 'seed', got {self.traction!r}")
        if not np.isfinite(self.ambient_pressure):
            raise ValueError(
                f"PoreFluid.ambient_pressure must be finite [Pa], got {self.ambient_pressure!r}"
            )
        if not (np.isfinite(self.min_porosity) and 0.0 <= self.min_porosity < 0.5):
            raise ValueError(
                f"PoreFluid.min_porosity must be in [0, 0.5), got {self.min_porosity!r}"
            )
        n = self.coupling_interval
        if int(n) != n or n < 1:
            raise ValueError(f"PoreFluid.coupling_interval must be an integer >= 1, got {n!r}")
        object.__setattr__(self, "pressure_bcs", tuple(self.pressure_bcs))
        object.__setattr__(self, "inflow_bcs", tuple(self.inflow_bcs))
        object.__setattr__(self, "face_pressures", tuple(self.face_pressures))
        for fp in self.face_pressures:
            if not isinstance(fp, FacePressure):
                raise ValueError(f"PoreFluid.face_pressures must hold FacePressure, got {fp!r}")


@dataclass(frozen=True)
class SimulationView:
    """Read-only view of a simulation handed to actions (arrays are read-only views).

    Attributes: ``step`` (steps done), ``time`` [s], ``time_step`` [s], ``position`` (n, 2)
    [m], ``velocity`` (n, 2) [m/s], ``spin`` (n,) [rad/s], ``radius`` (n,) [m], ``bond_state``
    (n_bonds,), ``pressure`` (n,) [Pa] or None, ``remeshes``, and ``model`` / ``flow`` for
    queries (an action must not change them: use `Simulation` methods between runs).
    """

    step: int
    time: float
    time_step: float
    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray
    radius: np.ndarray
    bond_state: np.ndarray
    pressure: np.ndarray | None
    remeshes: int
    model: solid.LatticeModel
    flow: fl.DarcyFlow | None


def _readonly(a):
    v = a.view()
    v.flags.writeable = False
    return v


class Simulation:
    """A lattice model, optionally coupled with a pore fluid, and its actions.

    Parameters
    ----------
    model : solid.LatticeModel
        The solid (stepped as it is configured: its time step, damping, walls, contacts).
    pore_fluid : PoreFluid or None
        The pore fluid; ``None``: a dry simulation (no fluid in the step).
    external_force : array_like (n, 2) or None
        Loads on the particles besides the fluid [N], held constant (e.g. a platen load).

    blast : coupling.blast.Blast or None
        Blastholes (docs/blasting.md): their pressures act through the pore fluid's boundary
        (prescribed on the wall nodes with ``gas_into_cracks``, else on the wall faces), so a
        blast needs ``pore_fluid`` (for the explosion gas: `coupling.blast.products_gas`).
    time_step : float or None
        The solid's step [s]. With a pore fluid, ``None`` sets 0.9 of the coupled stable limit
        (the undrained stiffness of the fluid added to the solid's bound,
        `coupling.exchange.undrained_eigenvalue`; `auto_time_step`), and a given step above
        that limit is refused with `solid.UnstableTimeStep` naming it. Without a fluid,
        ``None`` keeps the model's step.
    """

    def __init__(
        self,
        model: solid.LatticeModel,
        pore_fluid: PoreFluid | None = None,
        external_force=None,
        time_step: float | None = None,
        blast=None,
    ):
        if not isinstance(model, solid.LatticeModel):
            raise ValueError(f"model must be a solid.LatticeModel, got {type(model).__name__}")
        self.model = model
        self.pore_fluid = pore_fluid
        self._actions: list[tuple[Trigger, Callable]] = []
        self._stop = False
        n = model.particles.n
        f = np.zeros((n, 2)) if external_force is None else np.array(external_force, dtype=float)
        if f.shape != (n, 2) or not np.all(np.isfinite(f)):
            raise ValueError(
                f"external_force must be a finite (n, 2) array with n = {n}, got shape {f.shape}"
            )
        self.external_force = f
        self.link: _FluidLink | None = None
        self.holes: list = []
        if blast is not None:
            pore_fluid = self._prepare_blast(model, pore_fluid, blast)
        self.pore_fluid = pore_fluid
        if pore_fluid is not None:
            if model.thickness is None:
                raise ValueError(
                    "a pore fluid needs the model's thickness: build the model with "
                    "LatticeModel.from_packing or LatticeModel(..., thickness=t)"
                )
            self.link = _FluidLink(model, pore_fluid, getattr(self, "_cavities", ()))
            self.link.bcs_for_mesh = getattr(self, "_dry_rock", None)
            if self.holes:
                if blast.gas_into_cracks:
                    # the rock's gas reaches the holes' pressure: the coupled step must hold
                    self.link.stiffness_pressure = blast.peak_pressure
                self.link.hook = self._update_holes
                self.link.before_advance = self._before_flow
                self._update_holes()
            if time_step is None:
                self.auto_time_step()
            else:
                self.link.update_stiffness(model)
                model.set_time_step(time_step)
        elif time_step is not None:
            model.set_time_step(time_step)
        self._apply_forces()

    # --- configuration ----------------------------------------------------------------------
    def add_action(self, trigger: Trigger, action: Callable[[SimulationView], None]) -> None:
        """Call ``action(view)`` whenever ``trigger`` fires (after the step that made it fire)."""
        if not isinstance(trigger, Trigger):
            raise ValueError(f"trigger must be a coupling.triggers.Trigger, got {trigger!r}")
        if not callable(action):
            raise ValueError("action must be callable: action(view)")
        self._actions.append((trigger, action))

    def set_external_force(self, force) -> None:
        """Replace the loads on the particles besides the fluid [N], shape (n, 2)."""
        f = np.array(force, dtype=float)
        if f.shape != self.external_force.shape or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be a finite array of shape {self.external_force.shape}")
        self.external_force = f
        self._apply_forces()

    def remove_particles(self, index) -> np.ndarray:
        """Take particles out of a dry simulation (a collector); return the kept indices.

        `solid.LatticeModel.remove_particles` does the work; the external force follows.
        """
        if self.link is not None:
            raise ValueError("particles cannot be removed from a simulation with a pore fluid")
        keep = self.model.remove_particles(index)
        self.external_force = self.external_force[keep]
        self._apply_forces()
        return keep

    def auto_time_step(self, safety: float = solid.DEFAULT_SAFETY) -> float:
        """Set the solid's step to ``safety`` times the (coupled) stable limit; return it [s]."""
        if not (np.isfinite(safety) and 0 < safety <= 1):
            raise ValueError(f"safety must be in (0, 1], got {safety!r}")
        if self.link is not None:
            # lower the step below any coupled limit first, then give the model the stiffness
            self.model.set_time_step(1e-6 * self.model.stable_time_step())
            self.link.update_stiffness(self.model)
        dt = safety * self.model.stable_time_step()
        self.model.set_time_step(dt)
        return dt

    def _prepare_blast(self, model, pore_fluid, blast) -> PoreFluid:
        from . import blast as bl

        if not isinstance(blast, bl.Blast):
            raise ValueError(f"blast must be a coupling.blast.Blast, got {type(blast).__name__}")
        if pore_fluid is None:
            raise ValueError(
                "a blast acts through the pore fluid's boundary: give a PoreFluid (for the "
                "explosion gas, fluid = coupling.blast.products_gas(explosive))"
            )
        if model.thickness is None:
            raise ValueError("a blast needs the model's thickness (LatticeModel.from_packing)")
        if pore_fluid.bonded_mesh:
            raise ValueError("a blast needs the Delaunay fluid mesh (PoreFluid.bonded_mesh=False)")
        p = model.particles
        mesh = pore_fluid.mesh
        if mesh is None:
            mesh = geometry.delaunay_mesh(
                geometry.Packing(p.position, p.radius), max_side_factor=pore_fluid.max_side_factor
            )
        gas = any(isinstance(h.law, bl.ExplosionGas) for h in blast.holes)
        if gas and not isinstance(pore_fluid.fluid, fl.IdealGas):
            raise ValueError(
                "an ExplosionGas hole needs the products as the pore fluid: "
                "PoreFluid(fluid=coupling.blast.products_gas(explosive), ...)"
            )
        bcs, faces = list(pore_fluid.pressure_bcs), list(pore_fluid.face_pressures)
        inflows = list(pore_fluid.inflow_bcs)
        used = np.zeros(p.n, dtype=bool)
        self._cavities = []
        for k, hole in enumerate(blast.holes):
            wall = bl.hole_wall_loop(mesh, hole.centre)
            if np.any(used[wall]):
                raise ValueError(f"blast hole {k} shares wall particles with another hole")
            used[wall] = True
            state = bl.HoleState(hole, wall, pore_fluid.ambient_pressure, model.thickness)
            self.holes.append(state)
            if state.gas is not None and blast.gas_into_cracks:
                # the products are fluid of the flow: the hole's void on its wall nodes, the
                # charge as an inflow there, the wall faces at the mixed pressure
                inflows.append(fl.InflowBC(wall, state.inflow))
                faces.append(FacePressure(wall, state.value))
                self._cavities.append(self._cavity(state))
            elif blast.gas_into_cracks:
                bcs.append(fl.PressureBC(wall, state.value))
            else:
                faces.append(FacePressure(wall, state.value))
        for bc in pore_fluid.pressure_bcs:
            if np.any(used[np.asarray(bc.nodes)]):
                raise ValueError("a fluid pressure boundary names a blast hole's wall particles")
        self._dry_rock = None
        if not blast.gas_into_cracks:
            # a dry rock: its pore gas stays at the ambient pressure everywhere (no undrained
            # response, no flow); the mesh carries the holes' wall faces
            ambient = float(pore_fluid.ambient_pressure)

            def dry_rock(m):
                return (fl.PressureBC(np.flatnonzero(m.node_in_mesh), ambient),)

            self._dry_rock = dry_rock
            bcs = list(dry_rock(mesh))
            inflows = []
        self._blast = blast
        return replace(
            pore_fluid,
            pressure_bcs=tuple(bcs),
            inflow_bcs=tuple(inflows),
            face_pressures=tuple(faces),
            mesh=mesh,
        )

    def _cavity(self, state):
        from .blast import hole_void_area

        def add(vp):
            p = self.model.particles
            void = hole_void_area(p.position, p.radius, state.wall) * self.model.thickness
            vp[state.wall] += void / state.wall.size

        return add

    def _before_flow(self, dt: float) -> None:
        t = self.link.flow.time
        for h in self.holes:
            h.before_flow(t, dt)

    def _update_holes(self) -> None:
        """Each hole's void and gas after the fluid step (before the forces are set)."""
        link = self.link
        x, r = self.model.particles.position, self.model.particles.radius
        t = link.flow.time
        from .blast import hole_void_area

        for h in self.holes:
            vol = hole_void_area(x, r, h.wall) * link.thickness
            if h.gas is not None and self._blast.gas_into_cracks:
                p = link.flow.mix(h.wall)
                rho = link.flow.fluid.density * float(link.flow.fluid.relative_density(p))
                h.update(t, vol, p, rho * float(np.sum(link.flow.pore_volume[h.wall])))
            else:
                h.update(t, vol)

    # --- running ------------------------------------------------------------------------------
    @property
    def step(self) -> int:
        """Steps done by the solid."""
        return self.model.step_count

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.model.time

    def run(self, steps: int | None = None, until: float | None = None) -> bool:
        """Advance ``steps`` steps, or until the time ``until`` [s] is reached.

        Returns False if an action called `stop` (the run ends after that action's step),
        True if the end was reached.
        """
        end = self._end_step(steps, until)
        self._stop = False
        while self.step < end:
            n = min(end, self._next_stop()) - self.step
            self.model.step(n)
            if self.link is not None:
                try:
                    self.link.exchange(self.model, n)
                except (ValueError, fl.FlowStateError):
                    # the solid checks every check_interval steps: a non-finite or runaway
                    # solid state reaches the exchange first; name it as the solid would
                    self.model.check()
                    raise
                self._apply_forces()
            self._fire_actions()
            if self._stop:
                return False
        return True

    def stop(self) -> None:
        """End the current `run` once the actions of this step have been called."""
        self._stop = True

    def view(self) -> SimulationView:
        """Read-only view of the current state."""
        p, m = self.model.particles, self.model
        return SimulationView(
            step=m.step_count,
            time=m.time,
            time_step=m.time_step,
            position=_readonly(p.position),
            velocity=_readonly(p.velocity),
            spin=_readonly(p.spin),
            radius=_readonly(p.radius),
            bond_state=_readonly(m.bonds.state),
            pressure=None if self.link is None else self.link.flow.pressure,
            remeshes=0 if self.link is None else self.link.remeshes,
            model=m,
            flow=None if self.link is None else self.link.flow,
        )

    # --- internals ----------------------------------------------------------------------------
    def _end_step(self, steps, until) -> int:
        if (steps is None) == (until is None):
            raise ValueError("give exactly one of steps and until")
        if steps is not None:
            if int(steps) != steps or steps < 0:
                raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
            return self.step + int(steps)
        if not np.isfinite(until):
            raise ValueError(f"until must be a finite time [s], got {until!r}")
        remaining = (until - self.time) / self.model.time_step
        return self.step + max(0, int(np.ceil(remaining - TIME_TOLERANCE)))

    def _next_stop(self) -> int:
        dt = self.model.time_step
        nxt = min((t.next_step(self.step, self.time, dt) for t, _ in self._actions), default=NEVER)
        if self.link is not None:
            nxt = min(nxt, Every(self.link.interval).next_step(self.step, self.time, dt))
        return nxt

    def _fire_actions(self) -> None:
        if not self._actions:
            return
        view = None
        dt = self.model.time_step
        for trigger, action in self._actions:
            if view is None:
                view = self.view()
            if trigger.fires(self.step, self.time, dt, view):
                action(view)

    def _apply_forces(self) -> None:
        total = self.external_force if self.link is None else self.external_force + self.link.force
        self.model.set_external_force(total)


class _FluidLink:
    """State of the exchange between the model and its pore fluid (docs/coupling.md)."""

    def __init__(self, model: solid.LatticeModel, spec: PoreFluid, cavities=()):
        self.spec = spec
        self.interval = int(spec.coupling_interval)
        p = model.particles
        self.thickness = float(model.thickness)
        self.remeshes = 0
        self._eigenvector = None  # of the undrained stiffness: starts the next estimate
        self.timings = {"solid_to_fluid": 0.0, "fluid": 0.0, "fluid_to_solid": 0.0, "remesh": 0.0}
        self.r_min = float(p.radius.min())
        self.cavities = list(cavities)  # add(vp): a cavity's void onto its nodes, in place
        if spec.mesh is None:
            self.mesh = self._build_mesh(p.position, p.radius, model)
        else:
            if spec.mesh.n_nodes != p.n:
                raise ValueError(
                    f"PoreFluid.mesh has {spec.mesh.n_nodes} nodes, the model {p.n} particles"
                )
            self.mesh = spec.mesh.moved(p.position)
        self.solid_volume = ex.solid_volume(self.mesh, p.radius, self.thickness)
        vp = self._pore_volume(self.mesh)
        self.bond_side = self.mesh.side_index(np.column_stack([model.bonds.i, model.bonds.j]))
        self.flow = fl.DarcyFlow(
            self.mesh,
            spec.fluid,
            permeability=self._permeability(model),
            pore_volume=vp,
            thickness=self.thickness,
            pressure=spec.pressure,
            pressure_bcs=spec.pressure_bcs,
            inflow_bcs=spec.inflow_bcs,
            scheme=spec.scheme,
            time=model.time,
        )
        self.prescribed = self.flow.node_roles == 2
        self.reference = p.position.copy()
        self._angle_reference = p.position.copy()
        self._conductance_reference = p.position.copy()  # where the conductances were taken
        self.force = np.zeros((p.n, 2))
        self.work_on_solid = 0.0  # sum F . dx over the coupling intervals [J]
        self.work_pdv = 0.0  # sum p dV_p of the undrained volume changes [J]
        self._x_prev = p.position.copy()
        self._vp_prev = vp
        self.hook = None  # called after the fluid step, before the forces (the blast's holes)
        self.before_advance = None  # called with the step [s] before the fluid step
        self.bcs_for_mesh = None  # mesh -> pressure conditions after a rebuild (None: kept)
        self.stiffness_pressure = -math.inf  # the stiffness takes at least this pressure [Pa]
        self.update_forces()

    # the pieces of one exchange -----------------------------------------------------------
    def exchange(self, model: solid.LatticeModel, n_steps: int) -> None:
        """Solid to fluid, fluid over ``n_steps`` steps, fluid to solid.

        Wall time of each part accumulates in ``timings`` [s] (``solid_to_fluid``, ``fluid``,
        ``fluid_to_solid``, ``remesh``).
        """
        t0 = time.perf_counter()
        x = model.particles.position
        self.work_on_solid += _kernels.work_and_advance(self.force, x, self._x_prev)
        why = self._must_remesh(x)
        if why:
            t_r = time.perf_counter()
            self._remesh(model, flips=why != "inverted")
            self.timings["remesh"] += time.perf_counter() - t_r
        vp = self._pore_volume(self.mesh)
        p_before = self.flow.pressure.copy()
        perm = self._moving_permeability(model)
        keep = False
        if perm is None and self.spec.remesh.conductance_motion > 0:
            limit = self.spec.remesh.conductance_motion * self.r_min
            keep = _kernels.max_squared_distance(x, self._conductance_reference) <= limit**2
        if not keep:
            self._conductance_reference[:] = x
        self.flow.move(self.mesh, pore_volume=vp, permeability=perm, keep_conductances=keep)
        p_after = self.flow.pressure
        self.work_pdv += _kernels.pressure_volume_work(p_before, p_after, vp, self._vp_prev)
        self._vp_prev = vp
        if self.before_advance is not None:
            self.before_advance(n_steps * model.time_step)
        t1 = time.perf_counter()
        self.flow.advance(n_steps * model.time_step)
        if self.hook is not None:
            self.hook()
        t2 = time.perf_counter()
        self.update_forces()
        t3 = time.perf_counter()
        self.timings["solid_to_fluid"] += t1 - t0
        self.timings["fluid"] += t2 - t1
        self.timings["fluid_to_solid"] += t3 - t2

    def porosity(self) -> np.ndarray:
        """Current nodal porosity [-] (NaN on nodes in no triangle)."""
        return ex.porosity(self.mesh, self.solid_volume, self.thickness, self.spec.min_porosity)

    def update_forces(self) -> None:
        """Pressure forces at the current pressures on the current mesh."""
        p = self.flow.pressure
        t = self.flow.time
        faces = [(fp.nodes, fp.value(t)) for fp in self.spec.face_pressures]
        pb = ex.boundary_face_pressure(
            self.mesh, p, self.prescribed, self.spec.ambient_pressure, faces
        )
        phi = None
        if self.spec.traction == "seed":
            phi = ex.porosity(self.mesh, self.solid_volume, self.thickness, self.spec.min_porosity)
        self.force = ex.pressure_forces(
            self.mesh, p, pb, self.thickness, form=self.spec.traction, porosity_nodes=phi
        )

    def update_stiffness(self, model: solid.LatticeModel) -> None:
        """Give the model the fluid's undrained stiffness for its stable step.

        Raises `solid.UnstableTimeStep` (from the model) when the current step exceeds the
        coupled limit.
        """
        p = np.maximum(self.flow.pressure, self.stiffness_pressure)
        bulk = self.spec.fluid.bulk_modulus_at(p)
        bulk[self.prescribed] = 0.0  # a drained node's pressure is held: no undrained stiffness
        vp = self.flow.pore_volume
        if np.any(bulk[vp > 0] > 0):
            lam, self._eigenvector = ex.undrained_eigenpair(
                self.mesh, vp, bulk, model.particles.mass, self.thickness, start=self._eigenvector
            )
        else:
            lam = 0.0  # every node drained (a dry rock under a blast)
        try:
            model.set_extra_stiffness(lam)
        except solid.UnstableTimeStep as exc:
            raise solid.UnstableTimeStep(
                f"{exc} (the extra stiffness is the undrained stiffness of the pore fluid, "
                f"{lam:.4g} 1/s^2; Simulation(time_step=None) takes 0.9 of the coupled limit)",
                exc.time_step,
                exc.limit,
            ) from None

    # helpers --------------------------------------------------------------------------------
    def _pore_volume(self, mesh) -> np.ndarray:
        """Nodal pore volume [m^3], with the cavities' voids (``cavities``) on their nodes."""
        vp = ex.pore_volume(mesh, self.solid_volume, self.thickness, self.spec.min_porosity)
        for add in self.cavities:
            add(vp)
        return vp

    def _build_mesh(self, position, radius, model) -> geometry.TriangleMesh:
        bonds = None
        if self.spec.bonded_mesh:
            b = model.bonds
            keep = b.state != solid.SEPARATED
            bonds = np.column_stack([b.i[keep], b.j[keep]])
        return geometry.delaunay_mesh(
            geometry.Packing(position, radius),
            max_side_factor=self.spec.max_side_factor,
            bonds=bonds,
        )

    def _permeability(self, model: solid.LatticeModel) -> np.ndarray:
        b = model.bonds
        open_sides = np.zeros(self.mesh.n_sides, dtype=bool)
        if self.spec.permeability.crack_flow:
            sep = (b.state == solid.SEPARATED) & (self.bond_side >= 0)
            open_sides[self.bond_side[sep]] = True
        joint = None
        if self.spec.joint_aperture is not None:
            joint = np.full(self.mesh.n_sides, np.nan)
            ja = np.asarray(self.spec.joint_aperture, dtype=float)
            on = np.isfinite(ja) & (self.bond_side >= 0)
            joint[self.bond_side[on]] = ja[on]
        phi = None
        if self.spec.permeability.kozeny_carman:
            phi = ex.porosity(self.mesh, self.solid_volume, self.thickness, self.spec.min_porosity)
        return ex.side_permeability(
            self.spec.permeability,
            self.mesh,
            model.particles.radius,
            open_sides=open_sides,
            porosity_nodes=phi,
            joint_aperture=joint,
        )

    def _moving_permeability(self, model: solid.LatticeModel) -> np.ndarray | None:
        """The side permeabilities after motion, or None when motion cannot change them.

        Only the openings of separated bonds and joints (cubic law) and the porosity
        (Kozeny-Carman) depend on the positions; with none of them the fluid keeps the
        permeabilities it has.
        """
        if self.spec.permeability.kozeny_carman or self.spec.joint_aperture is not None:
            return self._permeability(model)
        if not self.spec.permeability.crack_flow:
            return None
        if _kernels.any_separated_side(model.bonds.state, self.bond_side, solid.SEPARATED):
            return self._permeability(model)
        return None

    def _must_remesh(self, x) -> str:
        """Why the mesh must be rebuilt (``inverted``, ``angle``, ``motion``), or ``""``."""
        try:
            moved = self.mesh.moved(x)
        except ValueError:
            return "inverted"
        self.mesh = moved
        pol = self.spec.remesh
        if x.size == 0:
            return ""
        disp2 = _kernels.max_squared_distance(x, self.reference)
        if disp2 > (pol.max_displacement * self.r_min) ** 2:
            return "motion"
        # angles change only as particles move relative to each other: look again after a
        # motion of ANGLE_CHECK_MOTION smallest radii since the last look
        if pol.min_angle > 0:
            moved2 = _kernels.max_squared_distance(x, self._angle_reference)
            if moved2 > (ANGLE_CHECK_MOTION * self.r_min) ** 2:
                self._angle_reference = x.copy()
                if np.degrees(moved.min_angle) < pol.min_angle:
                    return "angle"
        return ""

    def _remesh(self, model: solid.LatticeModel, flips: bool = False) -> None:
        p = model.particles
        new = None
        if flips and self.spec.remesh.incremental and not self.spec.bonded_mesh:
            try:
                new = geometry.flipped_to_delaunay(self.mesh, p.position)
            except ValueError:  # a triangle inverted after all: triangulate anew
                new = None
        if new is None:
            new = self._build_mesh(p.position, p.radius, model)
        self.mesh = new
        self.solid_volume = ex.solid_volume(new, p.radius, self.thickness)
        self.bond_side = new.side_index(np.column_stack([model.bonds.i, model.bonds.j]))
        vp = self._pore_volume(new)
        bcs = None if self.bcs_for_mesh is None else self.bcs_for_mesh(new)
        self.flow.remesh(
            new, pore_volume=vp, permeability=self._permeability(model), pressure_bcs=bcs
        )
        self._vp_prev = vp
        self.prescribed = self.flow.node_roles == 2
        self.reference = p.position.copy()
        self._angle_reference = p.position.copy()
        self._conductance_reference[:] = p.position
        self.remeshes += 1
        self.update_stiffness(model)
