"""Build a validated `coupling.scene.Scene` into a lattice model and its pore fluid.

Construction order (docs/scenes.md): packing (lattice or random), holes, Morton order, bonds
(touching pairs), grains and their bond classes, joint sets (one bond class per set), the
material's bond class(es), particles, contact law, walls, gravity and damping; then the solid
boundary conditions (held DOFs, loads) and, with a ``[fluid]`` table, the pore fluid with its
boundary conditions on the particles of their regions (node ``a`` of the fluid is particle
``a`` of the model). Only what the scene names is enabled.

Bond classes: 0 the bulk material (inside grains), 1 between grains (when the scene has grains
with ``inter_grain = "weak"``), then one class per joint set (zero tensile strength and
cohesion, the set's friction angle, the bulk stiffness).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from particle_lattice import fluid as fl
from particle_lattice import geometry, solid

from . import exchange as ex
from . import scene as sc
from .scene import SceneError

__all__ = ["BuiltScene", "SolidLoad", "build_scene"]

#: Porosity floor of a blast scene's pore cells (crushed rock at the hole walls).
MIN_POROSITY_BLAST = 0.01


@dataclass
class SolidLoad:
    """A solid boundary condition on particles ``index`` (model order at build time)."""

    index: np.ndarray
    hold: str | None
    velocity: tuple
    force: tuple | None
    scale: object  # time function (callable) or None

    def factor(self, t: float) -> float:
        """The time function at ``t`` [s] (1 without one)."""
        return 1.0 if self.scale is None else float(self.scale(t))

    @property
    def time_dependent(self) -> bool:
        """Whether the condition changes in time."""
        return self.scale is not None and not isinstance(self.scale, sc.Constant)


@dataclass
class BuiltScene:
    """The pieces a scene builds into (before the run).

    Attributes
    ----------
    scene : coupling.scene.Scene
    model : solid.LatticeModel
        At rest, holds and loads applied, time step set from ``run.safety`` or
        ``run.time_step`` (the coupled limit where the scene has a fluid: see `time_step`).
    pore_fluid : coupling.PoreFluid or None
    grain : ndarray (n,) int64
        Grain of each particle (-1 without grains).
    particle_id : ndarray (n,) int64
        Identity of each particle (``model.particles.id`` at build time): its index in the
        packing after the holes, before the Morton order.
    loads : list of SolidLoad
    bond_class_names : list of str
    block_caving : coupling.scenes.block_caving.Scene or None
        The block-caving geometry (box, door, grain diameter) for its driver.
    blast : coupling.blast.Blast or None
        The blastholes (with ``pore_fluid`` the explosion products: docs/blasting.md).
    """

    scene: sc.Scene
    model: solid.LatticeModel
    pore_fluid: object | None
    grain: np.ndarray
    particle_id: np.ndarray
    loads: list = field(default_factory=list)
    bond_class_names: list = field(default_factory=list)
    block_caving: object | None = None
    blast: object | None = None

    def external_force(self, t: float) -> np.ndarray:
        """The loads of the scene at time ``t`` [s] as an (n, 2) array [N]."""
        f = np.zeros((self.model.particles.n, 2))
        for load in self.loads:
            if load.force is not None and load.index.size:
                f[load.index] += np.asarray(load.force) * (load.factor(t) / load.index.size)
        return f


def _selected(region, x: np.ndarray, path: str, what: str) -> np.ndarray:
    """Indices of the points ``x`` (particles or mesh nodes) in ``region``; none is an error."""
    idx = region.select(x)
    if idx.size == 0:
        raise SceneError(path, f"selects no {what}: {sc._describe(region)}")
    return idx


def _packing(pk, seed: int) -> geometry.Packing:
    if isinstance(pk, sc.RandomPacking):
        p = geometry.random_packing(pk.width, pk.height, pk.radius_min, pk.radius_max, seed=seed)
        ox, oy = pk.origin
        return geometry.Packing(p.position + np.array([ox, oy]), p.radius)
    make = geometry.square_lattice if pk.kind == "square" else geometry.triangular_lattice
    return make(pk.nx, pk.ny, pk.radius, origin=pk.origin)


def _reduced_mass(density: float, radius: np.ndarray, thickness: float) -> float:
    r = float(np.mean(radius))
    return 0.5 * density * math.pi * r * r * thickness


def _finite_or_zero(v: float) -> float:
    return v if math.isfinite(v) else 0.0


def _bulk_class(mat, pk, thickness: float, radius: np.ndarray):
    """The bulk bond class and the particle density [kg/m^3] of the material table."""
    if isinstance(mat, sc.ContinuumMaterial):
        kw = dict(
            young=mat.young,
            poisson=mat.poisson,
            density=mat.density,
            tensile_strength=_finite_or_zero(mat.tensile_strength),
            cohesion=_finite_or_zero(mat.cohesion),
            friction_angle_deg=mat.friction_angle,
            radius=pk.radius,
            thickness=thickness,
            reading=mat.reading,
            rotational_stiffness_ratio=mat.rotational_stiffness_ratio,
        )
        try:
            if pk.kind == "square":
                micro = solid.square_micro_parameters(**kw, shear_modulus=mat.shear_modulus)
            else:
                micro = solid.triangular_micro_parameters(**kw)
        except ValueError as exc:
            raise SceneError("material", str(exc)) from None
        kn, ks, kr = micro.kn, micro.ks, micro.kr
        # the continuum relations take finite strengths: inf (unbreakable) is set afterwards
        tensile = micro.tensile_force if math.isfinite(mat.tensile_strength) else math.inf
        cohesion = micro.cohesion_force if math.isfinite(mat.cohesion) else math.inf
        density = micro.particle_density
    else:
        kn, ks, kr = mat.normal_stiffness, mat.shear_stiffness, mat.rotational_stiffness
        tensile, cohesion = mat.tensile_force, mat.cohesion_force
        density = mat.density
    m_red = _reduced_mass(density, radius, thickness)
    strengths = dict(
        tensile_force=tensile,
        cohesion_force=cohesion,
        friction_angle=mat.friction_angle,
        moment_factor=mat.moment_factor,
    )
    bond = solid.BondClass.with_damping_ratio(kn, ks, kr, mat.damping_ratio, m_red, **strengths)
    return bond, density, m_red


def grain_classes(pk: geometry.Packing, pairs: np.ndarray, bulk, grains, seed: int):
    """Bond pairs and classes of the bulk material with optional grains.

    ``bulk`` is the bulk `solid.BondClass`; ``grains`` a `coupling.scene.Grains` table or
    ``None``. Returns ``(pairs, bond_class (nb,) uint8, classes, names, grain (n,) int64)``:
    without grains every pair is class 0 (``"bulk"``) and ``grain`` is -1; with grains the
    seeds are ``count`` (or ``n / particles_per_grain``) disks drawn with ``seed``, the
    inter-grain bonds are dropped (``inter_grain = "none"``) or class 1 (``"inter_grain"``, the
    bulk class with its strengths times ``inter_grain_strength``).
    """
    classes, names = [bulk], ["bulk"]
    grain = np.full(pk.n, -1, dtype=np.int64)
    bond_class = np.zeros(pairs.shape[0], dtype=np.uint8)
    g = grains
    if g is None:
        return pairs, bond_class, classes, names, grain
    n_seeds = g.count if g.count is not None else max(1, round(pk.n / g.particles_per_grain))
    grain = geometry.grow_grains(pk, pairs, n_seeds, seed=seed, convexity=g.convexity)
    grain = np.asarray(grain, dtype=np.int64)
    if g.inter_grain == "none":
        pairs = geometry.drop_inter_grain_bonds(pairs, grain)
        bond_class = np.zeros(pairs.shape[0], dtype=np.uint8)
    else:
        bond_class = geometry.classify_bonds(pairs, grain)
        f = g.inter_grain_strength
        classes.append(
            replace(
                bulk,
                tensile_force=bulk.tensile_force * f if f > 0 else 0.0,
                cohesion_force=bulk.cohesion_force * f if f > 0 else 0.0,
            )
        )
        names.append("inter_grain")
    return pairs, bond_class, classes, names, grain


def contact_law(c, bulk, m_red: float) -> solid.ContactLaw:
    """The `solid.ContactLaw` of a `coupling.scene.Contacts` table.

    ``kn`` defaults to the bulk bonds' ``Kn``, ``ks`` to ``kn / 2``; the normal viscosity gives
    the table's restitution for the reduced mass ``m_red`` [kg] of two mean disks.
    """
    kn = c.normal_stiffness if c.normal_stiffness is not None else bulk.normal_stiffness
    ks = c.shear_stiffness if c.shear_stiffness is not None else 0.5 * kn
    return solid.ContactLaw.with_restitution(
        kn, ks, c.friction_angle, c.restitution, m_red,
        rolling_stiffness=c.rolling_stiffness, rolling_friction=c.rolling_friction,
    )  # fmt: skip


def build_scene(scene: sc.Scene) -> BuiltScene:
    """Build a validated scene into a `BuiltScene` (see the module docstring).

    Raises `SceneError` on what only the built packing can reveal (a region of a random
    packing that selects nothing), before any step is taken.
    """
    if scene.block_caving is not None:
        return _build_block_caving(scene)
    info = scene.scene
    pk = _packing(scene.packing, info.seed)
    holes = [h for _, h in sc.all_holes(scene)]
    if holes and all(sc._hole_length(h) == 0.0 for h in holes):
        pk, _ = geometry.remove_in_circles(pk, [h.centre for h in holes], [h.radius for h in holes])
    elif holes:  # slots (blastholes in a vertical section) among them
        pk, _ = geometry.remove_in_capsules(
            pk,
            [h.centre for h in holes],
            [h.radius for h in holes],
            [sc._hole_length(h) for h in holes],
            [float(getattr(h, "angle", 0.0)) for h in holes],
        )
        if pk.n < 2:
            raise SceneError("holes", "leave fewer than two particles")
    order = geometry.morton_order(pk.position)
    particle_id = order.astype(np.int64)
    pk = pk.subset(order)
    pairs = geometry.find_bonds(pk, scene.packing.bond_gap)
    bulk, density, m_red = _bulk_class(scene.material, scene.packing, info.thickness, pk.radius)
    pairs, bond_class, classes, names, grain = grain_classes(
        pk, pairs, bulk, scene.grains, info.seed
    )
    joint_aperture = None
    if scene.joints:
        xmin, xmax, ymin, ymax = pk.bounds()
        pad = float(pk.radius.max())
        domain = (xmin - pad, xmax + pad, ymin - pad, ymax + pad)
        aperture = np.full(pairs.shape[0], np.nan)
        for k, j in enumerate(scene.joints):
            js = geometry.JointSet(
                spacing=j.spacing, dip_deg=j.dip, persistence=j.persistence, offset=j.offset,
                trace_length=j.trace_length, count=j.count, origin=j.origin, phase=j.phase,
                seed=info.seed + k,
            )  # fmt: skip
            segs = js.segments(domain)
            if len(classes) >= 256:
                raise SceneError(f"joints[{k}]", "more than 256 bond classes")
            cls_index = len(classes)
            crossing = geometry.bonds_crossing(pk.position, pairs, segs)
            bond_class = np.where(crossing, np.uint8(cls_index), bond_class).astype(np.uint8)
            if j.aperture is not None:
                aperture[crossing] = j.aperture
            classes.append(
                replace(
                    bulk, tensile_force=0.0, cohesion_force=0.0, friction_angle=j.friction_angle
                )
            )
            names.append(f"joint_set_{k}")
        if np.isfinite(aperture).any():
            joint_aperture = aperture
    particles = solid.Particles.from_packing(pk, density, info.thickness)
    particles.id[:] = particle_id  # identity: the index in the packing after the holes
    bonds = solid.Bonds.from_pairs(pairs, bond_class)
    if joint_aperture is not None:
        # Bonds.from_pairs sorts the pairs by (i, j): carry the apertures along
        lo, hi = pairs.min(axis=1), pairs.max(axis=1)
        joint_aperture = joint_aperture[np.lexsort((hi, lo))]
    law = None if scene.contacts is None else contact_law(scene.contacts, bulk, m_red)
    walls = [
        solid.Wall(w.start, w.end, velocity=w.velocity, remove_at=w.remove_at) for w in scene.walls
    ]
    gravity = (0.0, 0.0) if scene.gravity is None else scene.gravity.acceleration
    damping = 0.0 if scene.damping is None else scene.damping.local
    out = scene.output or sc.Output()
    try:
        model = solid.LatticeModel(
            particles,
            bonds,
            solid.BondClassTable.from_classes(classes),
            rotation=info.rotation,
            viscosity=True,
            thickness=info.thickness,
            gravity=gravity,
            local_damping=damping,
            track_energy=out.energy,
            contact_law=law,
            walls=walls,
            skin=None if scene.contacts is None else scene.contacts.skin,
        )
    except (ValueError, TypeError) as exc:
        raise SceneError("", f"the scene does not make a valid model: {exc}") from None

    x = model.particles.position
    loads = []
    for k, b in enumerate(scene.boundary):
        idx = _selected(b.region, x, f"boundary[{k}].region", "particle")
        load = SolidLoad(idx, b.hold, b.velocity, b.force, b.scale)
        if b.hold is not None:
            v = np.asarray(b.velocity) * load.factor(0.0)
            model.hold(idx, b.hold, velocity=v)
        loads.append(load)
    pore = None
    blast = None
    if scene.fluid is not None:
        pore = _pore_fluid(scene, x, joint_aperture)
    elif scene.blastholes:
        pore, blast = _blast(scene, x, joint_aperture)
    built = BuiltScene(scene, model, pore, grain, particle_id, loads, names, blast=blast)
    run = scene.run
    if pore is not None:
        return built  # the coupled limit is set with the fluid (`coupling.SceneRun`)
    if run.time_step is not None:
        try:
            model.set_time_step(run.time_step)
        except solid.UnstableTimeStep as exc:
            raise SceneError("run.time_step", str(exc)) from None
    else:
        model.set_time_step(run.safety * model.stable_time_step())
    return built


def _time_function(fn):
    """A scene time function as a number (constant) or a callable of time [s]."""
    if isinstance(fn, sc.Constant):
        return float(fn.value)
    if isinstance(fn, sc.Borehole):
        return fl.BoreholePressure(fn.peak, fn.decay_time, fn.ambient, fn.fire_time)
    return fn


def _pore_fluid(scene: sc.Scene, x: np.ndarray, joint_aperture):
    from .simulation import PoreFluid, RemeshPolicy

    f = scene.fluid
    if f.kind == "liquid":
        liquid = fl.Liquid(
            bulk_modulus=2.2e9 if f.bulk_modulus is None else f.bulk_modulus,
            viscosity=1e-3 if f.viscosity is None else f.viscosity,
            density=1000.0 if f.density is None else f.density,
            reference_pressure=0.0 if f.reference_pressure is None else f.reference_pressure,
        )
    else:
        liquid = fl.IdealGas(
            viscosity=1.8e-5 if f.viscosity is None else f.viscosity,
            gamma=1.0 if f.gamma is None else f.gamma,
            density=1.2 if f.density is None else f.density,
            reference_pressure=1e5 if f.reference_pressure is None else f.reference_pressure,
        )
    p0 = f.initial_pressure if f.initial_pressure is not None else liquid.reference_pressure
    perm = f.permeability
    law = ex.PermeabilityLaw(
        matrix_permeability=perm.matrix,
        residual_aperture=perm.residual_aperture,
        max_permeability=perm.max,
        kozeny_carman=perm.kozeny_carman,
        reference_porosity=perm.reference_porosity,
    )
    pressure_bcs, inflow_bcs = [], []
    for k, b in enumerate(f.boundary):
        idx = _selected(b.region, x, f"fluid.boundary[{k}].region", "node")
        if b.pressure is not None:
            pressure_bcs.append(fl.PressureBC(idx, _time_function(b.pressure)))
        else:
            inflow_bcs.append(fl.InflowBC(idx, _time_function(b.inflow)))
    scheme = {
        "explicit": fl.Explicit(),
        "diagonal": fl.Diagonal(),
        "implicit": fl.Theta(f.theta),
    }[f.scheme]
    remesh = (
        RemeshPolicy()
        if f.remesh is None
        else RemeshPolicy(f.remesh.min_angle, f.remesh.max_displacement)
    )
    return PoreFluid(
        fluid=liquid,
        permeability=law,
        pressure=p0,
        pressure_bcs=tuple(pressure_bcs),
        inflow_bcs=tuple(inflow_bcs),
        scheme=scheme,
        ambient_pressure=f.ambient_pressure,
        traction=f.traction,
        remesh=remesh,
        coupling_interval=f.coupling_interval,
        joint_aperture=joint_aperture,
    )


def _blast(scene: sc.Scene, x: np.ndarray, joint_aperture):
    """The pore fluid (explosion products) and the `coupling.blast.Blast` of a blast scene."""
    from . import blast as bl
    from .simulation import PoreFluid, RemeshPolicy

    spec = scene.blast or sc.BlastSpec()
    explosive = bl.EXPLOSIVES[spec.explosive]
    if spec.gamma is not None:
        explosive = replace(explosive, gamma=spec.gamma)
    if spec.law == "linear":
        law = bl.LinearDecay(decay_time=spec.decay_time, peak=spec.peak)
    elif spec.law == "two_exponential":
        law = bl.TwoExponential(spec.decay_time, spec.rise_time, peak=spec.peak)
    else:
        law = bl.ExplosionGas()
    holes = tuple(
        bl.Blasthole(
            h.centre,
            h.radius,
            law=law,
            explosive=explosive,
            charge_radius=h.charge_radius,
            delay=h.delay,
            length=h.length,
            angle=h.angle,
            spacing=h.spacing,
        )
        for h in scene.blastholes
    )
    vents = []
    for k, v in enumerate(spec.vent):
        idx = _selected(v.region, x, f"blast.vent[{k}].region", "node")
        vents.append(fl.PressureBC(idx, spec.ambient_pressure))
    pore = PoreFluid(
        fluid=bl.products_gas(explosive, spec.viscosity),
        permeability=ex.PermeabilityLaw(
            matrix_permeability=spec.permeability if spec.gas_into_cracks else 0.0,
            residual_aperture=spec.residual_aperture,
            crack_flow=spec.gas_into_cracks,
        ),
        pressure=spec.ambient_pressure,
        pressure_bcs=tuple(vents),
        scheme=fl.Theta(1.0),
        ambient_pressure=spec.ambient_pressure,
        coupling_interval=spec.coupling_interval,
        joint_aperture=joint_aperture if spec.gas_into_cracks else None,
        min_porosity=MIN_POROSITY_BLAST,
        # with the gas in the holes the mesh carries only the wall faces and a rock gas that
        # does not flow: it is rebuilt only where a triangle inverts
        remesh=RemeshPolicy() if spec.gas_into_cracks else RemeshPolicy(0.0, 1e9),
    )
    return pore, bl.Blast(holes, gas_into_cracks=spec.gas_into_cracks)


def block_caving_config(bc: sc.BlockCaving, seed: int, thickness: float):
    """The `BlockCavingConfig` of a ``[block_caving]`` table."""
    from .scenes.block_caving import BlockCavingConfig

    names = {f for f in BlockCavingConfig.__dataclass_fields__}
    kw = {k: getattr(bc, k) for k in names if hasattr(bc, k)}
    kw.update(seed=seed, thickness=thickness)
    return BlockCavingConfig(**kw)


def _build_block_caving(scene: sc.Scene) -> BuiltScene:
    from .scenes import block_caving as bcv

    cfg = block_caving_config(scene.block_caving, scene.scene.seed, scene.scene.thickness)
    geo = bcv.build_scene(cfg)
    out = scene.output or sc.Output()
    model = bcv.make_model(geo, scene.block_caving.density_factor, track_energy=out.energy)
    if scene.run is not None and scene.run.safety != 0.9:
        model.set_time_step(scene.run.safety * model.stable_time_step())
    built = BuiltScene(
        scene,
        model,
        None,
        geo.grain.astype(np.int64),
        np.arange(geo.n, dtype=np.int64),
        [],
        ["intra_grain"],
        block_caving=geo,
    )
    return built
