"""Block caving: loose macro-particles discharged through a trapdoor (seed "Granular flow").

The scene of the seed's "Granular flow" section (docs/design.md, blasting and granular flow). A box
(two side walls and a bottom made of three segments) is filled with loose, randomly shaped
macro-particles; the middle bottom segment is a trapdoor that vanishes at ``t0``
(``solid.Wall(remove_at=t0)``).

Construction (`build_scene`):

1. A dense random polydisperse packing of elemental disks (`geometry.random_packing`) fills
   the box; its touching pairs are the candidate bonds (`geometry.find_bonds` with
   `geometry.RECOMMENDED_BOND_GAP`).
2. Macro-particles are grown over that bond graph from random seeds (`geometry.grow_grains`).
   They tessellate the box, so they are interlocked, not loose.
3. Loosening: along every interface between two grains one side (chosen at random per pair of
   grains) loses its boundary disks, which leaves a gap of about one disk diameter between
   neighbouring grains. Grains then are the connected components of the remaining intra-grain
   bonds; components smaller than ``min_grain_particles`` disks are dropped.
4. Only intra-grain bonds are kept (strong, breakable: tensile strength and cohesion
   ``bond_strength`` [N]); there are no inter-grain bonds: grains interact by the frictional
   contact law (`solid.ContactLaw`) only.

Run (`run_case`): gravity on; a settling phase with the door closed and local non-viscous
damping ``settle_damping`` (the only place where local damping is used), then at ``t0`` the door
opens and damping is switched off (from then on only the contact and bond viscosities
dissipate). Disks whose whole intact-bond fragment has fallen more than ``removal_depth`` grain
diameters below the bottom are removed from the model (a draw-point collector; their mass stays
counted as discharged), so free fall never sets the Verlet-list rebuild rate.

Measured quantities every ``sample_interval``: discharged mass (removed mass plus the mass of
disks whose centre has been more than half a mean grain diameter below the bottom plane
``y = 0``: grains hanging in the opening do not count, and a disk once out stays counted),
broken (separated) and yielded bonds, split into those that broke inside the box (bond
midpoint above ``y = 0``) and below, kinetic energy of the disks in the box. Case 1
(``density_factor = 1``) is expected to arch: the discharge curve reaches a plateau and
`arch_geometry` measures span and height of the arch from the lowest disks above the opening.
Case 2 (``density_factor = 10``, same bond strength) is expected to break asperities and
grains and keep flowing.

Units SI throughout: lengths [m], masses [kg] (per the out-of-plane ``thickness``), times [s].
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from particle_lattice import geometry, solid
from particle_lattice.geometry.random_packing import RADIUS_RATIO_RANGE

from ..simulation import Simulation
from ..triggers import Trigger

GRAVITY = 9.81  # [m/s^2]


@dataclass(frozen=True)
class BlockCavingConfig:
    """Parameters of the block-caving scene (defaults: the documented run, docs/block_caving.md).

    Parameters
    ----------
    n_particles : int
        Target number of elemental disks in the box after loosening (5,000 to 20,000 for the
        seed's scene; any count >= 200 works). The box is sized for it; the actual count comes
        out within a few per cent.
    radius_min, radius_max : float
        Range of the elemental disk radii [m] (uniform, ratio <= 3).
    aspect : float
        Height / width of the filled box [-].
    particles_per_grain : float
        Mean number of packing disks per grain before loosening [-].
    convexity : float
        `geometry.grow_grains` convexity in [0, 1] (0: rough Eden grains, 1: compact Voronoi).
    min_grain_particles : int
        Grains (after loosening) with fewer disks are dropped [-].
    door_width : float
        Trapdoor width in mean grain diameters [-] (grain diameter: that of the disk of equal
        area, measured after loosening).
    density : float
        Elemental solid density of case 1 [kg/m^3]; case 2 multiplies it by ``density_factor``.
    thickness : float
        Out-of-plane thickness [m].
    contact_stiffness : float
        Normal stiffness ``kn`` [N/m] of contacts, walls and bonds.
    shear_ratio : float
        ``ks / kn`` of contacts and bonds [-].
    friction_angle : float
        Contact, wall and yielded-bond friction angle [deg].
    restitution : float
        Normal restitution coefficient of the contact law (the dashpot is scaled with the mass,
        so both cases have the same restitution) [-].
    bond_damping_ratio : float
        Bond viscosity as a fraction of critical damping of a typical pair [-].
    bond_strength : float
        Tensile strength and cohesion of intra-grain bonds [N] (the same in both cases).
    settle_time : float
        Door-opening time ``t0`` [s]: length of the damped settling phase.
    settle_damping : float
        Local non-viscous damping during settling only, in [0, 1).
    flow_time : float
        Longest simulated time after the door opens [s].
    stop_on_plateau : float
        Stop a case once the discharged mass has been constant (within ``plateau_tolerance``)
        for this long [s] and the disks in the box are at rest; ``inf``: never stop early.
    plateau_tolerance : float
        Discharged-mass change, as a fraction of the mean grain mass, that still counts as a
        plateau [-].
    sample_interval : float
        Time between recorded samples [s].
    snapshot_interval : float
        Time between stored position snapshots after the door opens [s].
    removal_depth : float
        A fragment is removed once all its disks are this many mean grain diameters below the
        bottom plane [-].
    skin : float
        Verlet skin in units of ``radius_min`` [-].
    seed : int
        Seed of the packing, grains and loosening (the same seed gives the same scene).
    """

    n_particles: int = 8000
    radius_min: float = 5e-3
    radius_max: float = 7.5e-3
    aspect: float = 1.2
    particles_per_grain: float = 40.0
    convexity: float = 0.3
    min_grain_particles: int = 6
    door_width: float = 4.5
    density: float = 2600.0
    thickness: float = 1e-2
    contact_stiffness: float = 2e5
    shear_ratio: float = 0.5
    friction_angle: float = 30.0
    restitution: float = 0.3
    bond_damping_ratio: float = 0.1
    bond_strength: float = 40.0
    settle_time: float = 0.4
    settle_damping: float = 0.7
    flow_time: float = 2.0
    stop_on_plateau: float = 0.4
    plateau_tolerance: float = 0.5
    sample_interval: float = 5e-3
    snapshot_interval: float = 0.1
    removal_depth: float = 1.0
    skin: float = 0.5
    seed: int = 1

    def __post_init__(self):
        for name, low in (("n_particles", 200), ("min_grain_particles", 1), ("seed", 0)):
            v = getattr(self, name)
            if not _whole(v) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        for name in (
            "radius_min", "radius_max", "aspect", "particles_per_grain", "door_width",
            "density", "thickness", "contact_stiffness", "bond_strength", "sample_interval",
            "snapshot_interval", "removal_depth", "skin", "flow_time", "settle_time",
            "shear_ratio", "friction_angle", "restitution", "bond_damping_ratio",
            "settle_damping", "convexity", "stop_on_plateau", "plateau_tolerance",
        ):  # fmt: skip
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                raise ValueError(f"{name} must be a number, got {v!r}")
        for name in (
            "radius_min",
            "radius_max",
            "aspect",
            "particles_per_grain",
            "door_width",
            "density",
            "thickness",
            "contact_stiffness",
            "bond_strength",
            "sample_interval",
            "snapshot_interval",
            "removal_depth",
            "skin",
            "flow_time",
            "settle_time",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not 0.0 <= self.settle_damping < 1.0:
            raise ValueError(f"settle_damping must be in [0, 1), got {self.settle_damping!r}")
        if not 0.0 < self.restitution <= 1.0:
            raise ValueError(f"restitution must be in (0, 1], got {self.restitution!r}")
        ranges = (  # name, low, high, high included, unit
            ("shear_ratio", 0.0, math.inf, False, "ks / kn [-]"),
            ("friction_angle", 0.0, 90.0, False, "[deg]"),
            ("bond_damping_ratio", 0.0, 1.0, True, "fraction of critical damping [-]"),
            ("convexity", 0.0, 1.0, True, "[-]"),
            ("plateau_tolerance", 0.0, math.inf, False, "fraction of the mean grain mass [-]"),
        )
        for name, lo, hi, closed, unit in ranges:
            v = getattr(self, name)
            if not (lo <= v and (v <= hi if closed else v < hi)):
                rb = "]" if closed else ")"
                raise ValueError(f"{name} must be in [{lo:g}, {hi:g}{rb} {unit}, got {v!r}")
        if not self.stop_on_plateau > 0:  # inf: never stop early
            raise ValueError(
                f"stop_on_plateau must be > 0 [s] (inf: never stop early), got "
                f"{self.stop_on_plateau!r}"
            )
        ratio = self.radius_max / self.radius_min
        lo, hi = RADIUS_RATIO_RANGE
        if not lo <= ratio <= hi * (1.0 + 1e-12):
            raise ValueError(
                f"radius_max / radius_min must be in [{lo:g}, {hi:g}], got {ratio:g} "
                f"(radius_min={self.radius_min!r}, radius_max={self.radius_max!r})"
            )


def _whole(v) -> bool:
    if isinstance(v, bool | np.bool_):
        return False
    if isinstance(v, int | np.integer):
        return True
    return isinstance(v, float | np.floating) and math.isfinite(v) and float(v).is_integer()


@dataclass
class Scene:
    """The initial state: loose grains of elemental disks in a box, and the box geometry.

    Attributes
    ----------
    config : BlockCavingConfig
    position : ndarray (n, 2)
        Disk centres [m], Morton-ordered; the box is ``[0, width] x [0, height]``.
    radius : ndarray (n,)
        Disk radii [m].
    grain : ndarray (n,)
        Grain index of every disk, ``0 .. n_grains - 1``.
    pairs : ndarray (n_bonds, 2)
        Intra-grain bonded pairs.
    width, height : float
        Inner width of the box and height of the filled region [m].
    wall_height : float
        Height of the side walls [m].
    door : (float, float)
        x range of the trapdoor [m].
    grain_diameter : float
        Mean equivalent diameter of the grains [m] (disk of the same area as the grain's disks).
    removed_fraction : float
        Fraction of the packing's disks removed by the loosening and the small-grain filter.
    """

    config: BlockCavingConfig
    position: np.ndarray
    radius: np.ndarray
    grain: np.ndarray
    pairs: np.ndarray
    width: float
    height: float
    wall_height: float
    door: tuple[float, float]
    grain_diameter: float
    removed_fraction: float

    @property
    def n(self) -> int:
        """Number of elemental disks."""
        return self.position.shape[0]

    @property
    def n_grains(self) -> int:
        """Number of grains."""
        return int(self.grain.max()) + 1 if self.grain.size else 0

    def walls(self, t_open: float) -> list[solid.Wall]:
        """Side walls, the two fixed bottom segments and the trapdoor (removed at ``t_open``)."""
        w, h = self.width, self.wall_height
        x0, x1 = self.door
        return [
            solid.Wall((0.0, 0.0), (0.0, h)),
            solid.Wall((w, 0.0), (w, h)),
            solid.Wall((0.0, 0.0), (x0, 0.0)),
            solid.Wall((x1, 0.0), (w, 0.0)),
            solid.Wall((x0, 0.0), (x1, 0.0), remove_at=float(t_open)),
        ]


def _components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected-component label of each of ``n`` nodes of the graph with edges ``(i, j)``."""
    graph = coo_matrix((np.ones(i.size, dtype=np.int8), (i, j)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def build_scene(config: BlockCavingConfig | None = None) -> Scene:
    """Build the box of loose macro-particles (steps 1-4 of the module docstring).

    Parameters
    ----------
    config : BlockCavingConfig, optional
        Scene parameters (default `BlockCavingConfig()`).

    Returns
    -------
    Scene
    """
    cfg = config or BlockCavingConfig()
    rng = np.random.default_rng(cfg.seed)
    mean_sq = (cfg.radius_min**2 + cfg.radius_min * cfg.radius_max + cfg.radius_max**2) / 3.0
    keep_guess = 0.705  # fraction of disks that survive the loosening (measured: 0.70-0.71)
    area = cfg.n_particles / keep_guess * np.pi * mean_sq / 0.84
    width = math.sqrt(area / cfg.aspect)
    height = cfg.aspect * width
    pk = geometry.random_packing(width, height, cfg.radius_min, cfg.radius_max, seed=cfg.seed)
    pairs = geometry.find_bonds(pk, geometry.RECOMMENDED_BOND_GAP).astype(np.int64)
    n_seeds = max(1, int(round(pk.n / cfg.particles_per_grain)))
    grain0 = geometry.grow_grains(pk, pairs, n_seeds, seed=cfg.seed, convexity=cfg.convexity)

    # loosening: per pair of touching grains, one side (random) loses its interface disks
    gi, gj = grain0[pairs[:, 0]], grain0[pairs[:, 1]]
    inter = gi != gj
    lo, hi = np.minimum(gi, gj)[inter], np.maximum(gi, gj)[inter]
    n_g = int(grain0.max()) + 1
    keys, inverse = np.unique(lo * n_g + hi, return_inverse=True)
    side_hi = rng.random(keys.size) < 0.5  # True: the higher grain id loses its disks
    a, b = pairs[inter, 0], pairs[inter, 1]
    a_is_hi = grain0[a] > grain0[b]
    loser = np.where(side_hi[inverse] == a_is_hi, a, b)
    keep = np.ones(pk.n, dtype=bool)
    keep[loser] = False

    # grains: components of the intra-grain bonds among the kept disks; drop small ones
    intra = (~inter) & keep[pairs[:, 0]] & keep[pairs[:, 1]]
    comp = _components(pk.n, pairs[intra, 0], pairs[intra, 1])
    comp = np.where(keep, comp, -1)
    labels, counts = np.unique(comp[keep], return_counts=True)
    big = labels[counts >= cfg.min_grain_particles]
    keep &= np.isin(comp, big)
    old = np.flatnonzero(keep)  # monotone: Morton order of the packing is kept
    new_of_old = np.full(pk.n, -1, dtype=np.int64)
    new_of_old[old] = np.arange(old.size)
    grain = np.unique(comp[old], return_inverse=True)[1].astype(np.int64)
    intra &= keep[pairs[:, 0]] & keep[pairs[:, 1]]
    kept_pairs = new_of_old[pairs[intra]]
    radii = pk.radius[old]
    grain_area = np.bincount(grain, weights=np.pi * radii**2)
    grain_diameter = float(np.mean(np.sqrt(4.0 * grain_area / np.pi)))
    door_w = min(cfg.door_width * grain_diameter, 0.9 * width)
    return Scene(
        config=cfg,
        position=pk.position[old].copy(),
        radius=radii.copy(),
        grain=grain,
        pairs=kept_pairs,
        width=float(width),
        height=float(height),
        wall_height=float(1.3 * height),
        door=(0.5 * (width - door_w), 0.5 * (width + door_w)),
        grain_diameter=grain_diameter,
        removed_fraction=float(1.0 - old.size / pk.n),
    )


@dataclass
class Snapshot:
    """Positions of the disks present at ``time`` [s], with their grain and radius."""

    time: float
    position: np.ndarray
    radius: np.ndarray
    grain: np.ndarray


@dataclass
class CaseResult:
    """Time series and key figures of one case (see `run_case`). Masses [kg], times [s]."""

    label: str
    density: float
    t_open: float
    time_step: float
    box_mass: float
    n_bonds: int
    times: np.ndarray
    discharged_mass: np.ndarray
    broken_bonds: np.ndarray
    broken_in_box: np.ndarray
    broken_tensile: np.ndarray
    broken_shear: np.ndarray
    yielded_bonds: np.ndarray
    kinetic_in_box: np.ndarray
    present_mass: np.ndarray
    removed_mass: np.ndarray
    outside_before_open: int
    snapshots: dict = field(default_factory=dict)
    steps: int = 0
    contact_rebuilds: int = 0
    wall_s: float = 0.0
    settled_kinetic: float = 0.0
    potential_scale: float = 0.0
    n_removals: int = 0
    grain_mass: float = 0.0

    # --- key figures ------------------------------------------------------------------------
    def after_open(self) -> np.ndarray:
        """Mask of the samples at or after the door opening."""
        return self.times >= self.t_open - 1e-12

    def plateau(self, tolerance: float | None = None, window: float = 0.3):
        """``(plateau_mass, time_to_arch)`` if the discharge curve ends on a plateau, else None.

        The plateau mass is the final discharged mass; the time to arch is the time after the
        opening from which the discharged mass stays within ``tolerance`` mean grain masses
        (default 0.5) of it. A plateau needs at least ``window`` seconds of it.
        """
        tol = (0.5 if tolerance is None else tolerance) * self.grain_mass
        m = self.discharged_mass
        t = self.times
        final = float(m[-1])
        off = np.flatnonzero(np.abs(m - final) > tol)
        start = t[off[-1] + 1] if off.size and off[-1] + 1 < t.size else t[0]
        start = max(start, self.t_open)
        if t[-1] - start < window or final <= tol:
            return None
        return final, float(start - self.t_open)

    def flow_rate(self, lo: float = 0.2, hi: float = 0.8) -> float:
        """Mean discharge rate [kg/s].

        Least-squares slope of the discharged mass against time over the samples between
        ``lo`` and ``hi`` of the final discharged mass.
        """
        m = self.discharged_mass
        final = float(m[-1])
        sel = self.after_open() & (m >= lo * final) & (m <= hi * final)
        if sel.sum() < 3:
            return float("nan")
        return float(np.polyfit(self.times[sel], m[sel], 1)[0])


def _material(cfg: BlockCavingConfig, density: float, radii: np.ndarray):
    """Contact law and bond class for elemental density ``density`` [kg/m^3]."""
    r = float(np.mean(radii))
    m_pair = 0.5 * density * np.pi * r * r * cfg.thickness  # reduced mass of a typical pair
    kn = cfg.contact_stiffness
    ks = cfg.shear_ratio * kn
    law = solid.ContactLaw.with_restitution(kn, ks, cfg.friction_angle, cfg.restitution, m_pair)
    bond = solid.BondClass.with_damping_ratio(
        kn,
        ks,
        0.0,
        cfg.bond_damping_ratio,
        m_pair,
        tensile_force=cfg.bond_strength,
        cohesion_force=cfg.bond_strength,
        friction_angle=cfg.friction_angle,
    )
    return law, bond


def make_model(
    scene: Scene, density_factor: float = 1.0, track_energy: bool = False
) -> solid.LatticeModel:
    """The scene as a `solid.LatticeModel` at rest, door closed until ``settle_time``.

    Parameters
    ----------
    scene : Scene
    density_factor : float
        Elemental density relative to ``config.density`` (case 2: 10), same bond strength.
    track_energy : bool
        Keep the energy ledger (`solid.LatticeModel.energy`); it does not change the motion.
    """
    cfg = scene.config
    density = cfg.density * density_factor
    law, bond = _material(cfg, density, scene.radius)
    pk = geometry.Packing(scene.position, scene.radius)
    particles = solid.Particles.from_packing(pk, density, cfg.thickness)
    bonds = solid.Bonds.from_pairs(scene.pairs)
    return solid.LatticeModel(
        particles,
        bonds,
        solid.BondClassTable.from_classes([bond]),
        rotation=True,
        viscosity=True,
        gravity=(0.0, -GRAVITY),
        local_damping=cfg.settle_damping,
        contact_law=law,
        walls=scene.walls(cfg.settle_time),
        skin=cfg.skin * cfg.radius_min,
        parallel=scene.n >= 4096,
        track_energy=track_energy,
    )


def remove_particles(model: solid.LatticeModel, keep: np.ndarray) -> solid.LatticeModel:
    """Take the particles outside ``keep`` (bool mask) out of ``model``, in place; return it.

    `solid.LatticeModel.remove_particles` keeps the bonds, contacts and wall contacts of the
    kept particles with their state and history (callers remove whole intact-bond fragments,
    so only separated bonds are cut).
    """
    model.remove_particles(np.flatnonzero(~np.asarray(keep, dtype=bool)))
    return model


def _removable(model, grain_diameter: float, depth: float) -> np.ndarray:
    """Mask of disks whose whole intact-bond fragment lies ``depth`` grain diameters below 0."""
    p, b = model.particles, model.bonds
    below = p.position[:, 1] < -depth * grain_diameter
    if not below.any():
        return below
    alive = b.state != solid.SEPARATED
    comp = _components(p.n, b.i[alive], b.j[alive])
    n_comp = int(comp.max()) + 1
    all_below = np.bincount(comp, weights=(~below).astype(float), minlength=n_comp) == 0
    return all_below[comp]


_REC_KEYS = ("t", "m", "broken", "box", "tens", "shear", "yield", "ke", "present", "removed")


class Discharge:
    """The measurements of a block-caving run and its collector (see the module docstring).

    `run_case` and the scene-file driver (`coupling.runner`) share it, so both take the same
    samples, remove the same fragments and stop on the same plateau. Call `sample` at every
    sample step, `collect` (after the opening) before it, and `plateau_reached` after it.
    `state` / `load_state` hold everything it keeps between samples (for checkpoints).

    Parameters
    ----------
    scene : Scene
    model : solid.LatticeModel
        The model of the case, at rest before the first sample.
    density_factor : float
    label : str
    """

    def __init__(self, scene: Scene, model: solid.LatticeModel, density_factor=1.0, label=""):
        self.scene = scene
        self.density_factor = float(density_factor)
        self.label = label
        self.t_open = scene.config.settle_time
        self.dt = model.time_step
        self.box_mass = float(model.particles.mass.sum())
        self.removed_mass = 0.0
        # total, in box, tensile, shear of removed separated bonds
        self.removed_broken = np.zeros(4)
        self.seen_separated = np.zeros(model.bonds.n, dtype=bool)
        self.bond_id = np.arange(model.bonds.n)  # original bond index of each current bond
        self.in_box_flag = np.zeros(model.bonds.n, dtype=bool)
        self.grain = scene.grain.copy()
        self.gone = np.zeros(model.particles.n, dtype=bool)
        self.y_out = -0.5 * scene.grain_diameter  # a disk below this is discharged
        self.rec: dict[str, list] = {k: [] for k in _REC_KEYS}
        self.n_removals = 0

    def sample(self, model: solid.LatticeModel) -> None:
        """Record one sample of the current state."""
        p, b = model.particles, model.bonds
        rec = self.rec
        y = p.position[:, 1]
        sep = b.state == solid.SEPARATED
        new = sep & ~self.seen_separated[self.bond_id]
        if new.any():
            mid = 0.5 * (y[b.i[new]] + y[b.j[new]])
            self.in_box_flag[self.bond_id[new]] = mid > 0.0
            self.seen_separated[self.bond_id[new]] = True
        rec["t"].append(model.time)
        self.gone[:] |= y < self.y_out  # latched: a disk that has passed out stays discharged
        rec["m"].append(self.removed_mass + float(p.mass[self.gone].sum()))
        rec["broken"].append(int(sep.sum()) + self.removed_broken[0])
        rec["box"].append(int(np.count_nonzero(self.in_box_flag)))
        rec["tens"].append(
            int(np.count_nonzero(sep & (b.mode == solid.MODE_TENSILE))) + self.removed_broken[2]
        )
        rec["shear"].append(
            int(np.count_nonzero(sep & (b.mode == solid.MODE_SHEAR))) + self.removed_broken[3]
        )
        rec["yield"].append(int(np.count_nonzero(b.state == solid.YIELDED)))
        inb = y > 0.0
        v = p.velocity[inb]
        ke = 0.5 * float(np.sum(p.mass[inb] * np.einsum("ij,ij->i", v, v)))
        ke += 0.5 * float(np.sum(p.inertia[inb] * p.spin[inb] ** 2))
        rec["ke"].append(ke)
        rec["present"].append(float(p.mass.sum()))
        rec["removed"].append(self.removed_mass)

    def removable(self, model: solid.LatticeModel) -> np.ndarray:
        """Mask of the disks the collector takes now."""
        return _removable(model, self.scene.grain_diameter, self.scene.config.removal_depth)

    def collect(self, model: solid.LatticeModel, remove=None) -> np.ndarray | None:
        """Take the fragments below the collector depth out of ``model``, in place.

        ``remove(index)`` removes the particles (default `solid.LatticeModel.remove_particles`;
        a simulation passes its own). Returns the kept mask, or None if nothing was removed.
        """
        mask = self.removable(model)
        if not mask.any():
            return None
        b = model.bonds
        cut = mask[b.i] | mask[b.j]
        cut_sep = cut & (b.state == solid.SEPARATED)
        self.removed_broken[0] += np.count_nonzero(cut_sep)
        self.removed_broken[2] += np.count_nonzero(cut_sep & (b.mode == solid.MODE_TENSILE))
        self.removed_broken[3] += np.count_nonzero(cut_sep & (b.mode == solid.MODE_SHEAR))
        self.removed_mass += float(model.particles.mass[mask].sum())
        keep = ~mask
        self.bond_id = self.bond_id[keep[b.i] & keep[b.j]]
        self.grain = self.grain[keep]
        self.gone = self.gone[keep]
        (remove or model.remove_particles)(np.flatnonzero(mask))
        self.n_removals += 1
        return keep

    def result(self) -> CaseResult:
        """The time series so far as a `CaseResult` (without snapshots and run figures)."""
        return _result(
            self.rec, self.scene, self.label, self.density_factor, self.t_open, self.dt,
            self.box_mass,
        )  # fmt: skip

    def plateau_reached(self, stop_after: float) -> bool:
        """Whether the discharge has been on a plateau for ``stop_after`` [s], at rest."""
        if not math.isfinite(stop_after):
            return False
        partial = self.result()
        plat = partial.plateau(self.scene.config.plateau_tolerance, stop_after)
        return plat is not None and self.rec["ke"][-1] < 1e-3 * max(partial.potential_scale, 1e-30)

    # checkpoints ---------------------------------------------------------------------------
    _ARRAYS = ("removed_broken", "seen_separated", "bond_id", "in_box_flag", "grain", "gone")

    def state(self) -> dict:
        """Everything kept between samples, as arrays (names without a prefix)."""
        out = {name: getattr(self, name).copy() for name in self._ARRAYS}
        out["removed_mass"] = np.float64(self.removed_mass)
        out["n_removals"] = np.int64(self.n_removals)
        for k in _REC_KEYS:
            out[f"rec_{k}"] = np.asarray(self.rec[k], dtype=np.float64)
        return out

    def load_state(self, state: dict) -> None:
        """Restore what `state` returned."""
        for name in self._ARRAYS:
            setattr(self, name, np.array(state[name], dtype=getattr(self, name).dtype))
        self.removed_mass = float(state["removed_mass"])
        self.n_removals = int(state["n_removals"])
        ints = ("broken", "box", "tens", "shear", "yield")
        for k in _REC_KEYS:
            values = np.asarray(state[f"rec_{k}"]).tolist()
            if k in ("box", "yield"):
                values = [int(v) for v in values]
            elif k in ints:
                values = [float(v) for v in values]
            self.rec[k] = values


def sample_steps(config: BlockCavingConfig, dt: float) -> tuple[int, int]:
    """``(steps per sample, step of the opening)`` for the time step ``dt`` [s]."""
    steps_per_sample = max(1, int(round(config.sample_interval / dt)))
    n_settle = int(math.ceil(config.settle_time / dt - 1e-9))
    return steps_per_sample, n_settle


class SampleSchedule(Trigger):
    """The sample steps: every ``every`` steps up to ``opening``, then every ``every`` from it.

    The opening step (the end of settling) is always a sample, whether or not ``every``
    divides it.
    """

    def __init__(self, every: int, opening: int):
        self.every, self.opening = int(every), int(opening)

    def fires(self, step, time, dt, view=None) -> bool:  # noqa: D102
        if step < self.opening:
            return step % self.every == 0
        return (step - self.opening) % self.every == 0

    def next_step(self, step, time, dt) -> int:  # noqa: D102
        if step < self.opening:
            return min(step + self.every - step % self.every, self.opening)
        return step + self.every - (step - self.opening) % self.every


def run_case(
    scene: Scene,
    density_factor: float = 1.0,
    label: str = "",
    stop_on_plateau: float | None = None,
    progress=None,
) -> CaseResult:
    """Settle with the door closed, open it at ``settle_time`` and record the discharge.

    Parameters
    ----------
    scene : Scene
    density_factor : float
        Elemental density over ``config.density`` (1: case 1, 10: case 2).
    label : str
        Name of the case in the result.
    stop_on_plateau : float, optional
        Override of ``config.stop_on_plateau`` [s] (``inf``: run the full ``flow_time``).
    progress : callable, optional
        Called as ``progress(result_so_far_dict)`` at every snapshot (for printing).

    Returns
    -------
    CaseResult
    """
    cfg = scene.config
    stop_after = cfg.stop_on_plateau if stop_on_plateau is None else stop_on_plateau
    model = make_model(scene, density_factor)
    t_open = cfg.settle_time
    dt = model.time_step
    rec = Discharge(scene, model, density_factor, label)
    snapshots: dict[str, Snapshot] = {}

    def snap(name):
        p = model.particles
        snapshots[name] = Snapshot(model.time, p.position.copy(), p.radius.copy(), rec.grain.copy())

    t_wall = _time.perf_counter()
    steps_per_sample, n_settle = sample_steps(cfg, dt)
    sim = Simulation(model)  # dry: the door, contacts and gravity are the model's own
    snap("initial")
    rec.sample(model)
    t_end = t_open + cfg.flow_time
    at = {"next_snap": t_open + cfg.snapshot_interval, "outside": 0, "settled_ke": 0.0}

    def on_sample(view):
        if model.step_count < n_settle:  # settling, door closed, local damping on
            rec.sample(model)
            return
        if model.step_count == n_settle:  # the door opens (the wall's own remove_at)
            rec.sample(model)
            x, y = model.particles.position[:, 0], model.particles.position[:, 1]
            at["outside"] = int(np.count_nonzero((x < 0) | (x > scene.width) | (y < 0)))
            at["settled_ke"] = rec.rec["ke"][-1]
            snap("settled")
            model.local_damping = 0.0  # free dynamics from the opening on
            return
        rec.collect(model, remove=sim.remove_particles)
        rec.sample(model)
        if model.time >= at["next_snap"] - 0.5 * dt:
            snap(f"t={model.time - t_open:.2f}")
            at["next_snap"] += cfg.snapshot_interval
            if progress is not None:
                progress(
                    {
                        "label": label,
                        "time": model.time - t_open,
                        "discharged": rec.rec["m"][-1],
                        "broken": rec.rec["broken"][-1],
                    }
                )
        if rec.plateau_reached(stop_after) or model.time >= t_end - 0.5 * dt:
            sim.stop()

    sim.add_action(SampleSchedule(steps_per_sample, n_settle), on_sample)
    flow_samples = max(1, math.ceil((cfg.flow_time - 0.5 * dt) / (steps_per_sample * dt)))
    sim.run(steps=n_settle + steps_per_sample * (flow_samples + 1))
    outside_before_open, settled_ke = at["outside"], at["settled_ke"]
    snap("final")
    res = rec.result()
    res.snapshots = snapshots
    res.outside_before_open = outside_before_open
    res.steps = model.step_count
    res.contact_rebuilds = model.counters.verlet_rebuilds
    res.wall_s = _time.perf_counter() - t_wall
    res.settled_kinetic = settled_ke
    res.n_removals = rec.n_removals
    return res


def _result(rec, scene, label, density_factor, t_open, dt, box_mass) -> CaseResult:
    a = {k: np.asarray(v, dtype=float) for k, v in rec.items()}
    res = CaseResult(
        label=label,
        density=scene.config.density * density_factor,
        t_open=t_open,
        time_step=dt,
        box_mass=box_mass,
        n_bonds=scene.pairs.shape[0],
        times=a["t"],
        discharged_mass=a["m"],
        broken_bonds=a["broken"],
        broken_in_box=a["box"],
        broken_tensile=a["tens"],
        broken_shear=a["shear"],
        yielded_bonds=a["yield"],
        kinetic_in_box=a["ke"],
        present_mass=a["present"],
        removed_mass=a["removed"],
        outside_before_open=0,
    )
    # potential-energy scale of the box: M g H / 2
    res.potential_scale = 0.5 * box_mass * GRAVITY * scene.height
    res.grain_mass = box_mass / max(scene.n_grains, 1)
    return res


def arch_geometry(snapshot: Snapshot, scene: Scene, column: float | None = None) -> dict:
    """Span and height of the arch over the opening, from the lowest disks above it.

    The lower free surface over the opening is sampled in columns of width ``column`` (default
    two mean disk radii) across the door and one grain diameter on either side: in each column,
    the lowest point ``y - r`` of the disks not discharged (centre above minus half a grain
    diameter). Outside the door this surface rests on the floor (``~0``). The abutments are the
    first columns outside the door, walking out from its centre, whose surface is within
    ``0.5 radius_min`` of the floor; the span is their distance (inner edges, at least the
    door width), the height the highest lower-surface point between them (about 0 for a flat
    arch of grains jammed in the opening).

    Returns
    -------
    dict
        ``span`` [m], ``height`` [m], ``apex_x`` [m], ``left``, ``right`` [m] (abutments),
        ``x``, ``y_low`` (the sampled lower surface [m], NaN in empty columns),
        ``span_over_door``.
    """
    cfg = scene.config
    col = column or (cfg.radius_min + cfg.radius_max)
    x0, x1 = scene.door
    pad = scene.grain_diameter
    edges = np.arange(x0 - pad, x1 + pad + col, col)
    centres = 0.5 * (edges[1:] + edges[:-1])
    pos, r = snapshot.position, snapshot.radius
    inside = pos[:, 1] > -0.5 * scene.grain_diameter  # not discharged
    px, bottom = pos[inside, 0], pos[inside, 1] - r[inside]
    y_low = np.full(centres.size, np.nan)
    idx = np.searchsorted(edges, px) - 1
    ok = (idx >= 0) & (idx < centres.size)
    for k, yb in zip(idx[ok], bottom[ok], strict=True):
        if not yb >= y_low[k]:  # NaN-aware minimum
            y_low[k] = yb
    thr = 0.5 * cfg.radius_min
    mid = int(np.argmin(np.abs(centres - 0.5 * (x0 + x1))))
    in_door = (centres > x0) & (centres < x1)
    lifted = in_door | ~(y_low <= thr)  # no floor under the door; NaN (empty) counts as lifted
    left = mid
    while left > 0 and lifted[left - 1]:
        left -= 1
    right = mid
    while right < centres.size - 1 and lifted[right + 1]:
        right += 1
    seg = y_low[left : right + 1]
    k = left + int(np.nanargmax(seg)) if np.isfinite(seg).any() else mid
    x_left = min(float(edges[left]), x0)  # the opening itself is always spanned
    x_right = max(float(edges[right + 1]), x1)
    span = x_right - x_left
    return {
        "span": span,
        "height": float(np.nanmax(seg)) if np.isfinite(seg).any() else float("inf"),
        "apex_x": float(centres[k]),
        "left": x_left,
        "right": x_right,
        "x": centres,
        "y_low": y_low,
        "span_over_door": span / (x1 - x0),
    }


def with_size(config: BlockCavingConfig, n_particles: int) -> BlockCavingConfig:
    """The same scene parameters at another particle count."""
    return replace(config, n_particles=int(n_particles))


def from_results(results) -> tuple[Scene, CaseResult, Snapshot]:
    """The scene, the time series and the last state of a block-caving result file.

    ``results`` is a `coupling.output.ResultFile` written by ``plm run`` from a scene with a
    ``[block_caving]`` table; the scene is rebuilt from frame 0 and the stored box geometry,
    the series from the history (one row per sample), so `CaseResult.plateau`,
    `CaseResult.flow_rate` and `arch_geometry` give the figures of docs/block_caving.md.
    """
    from particle_lattice.coupling import build
    from particle_lattice.coupling import scene as sc

    attrs = results.attrs
    if "block_caving_door" not in attrs:
        raise ValueError(f"{results.path} is not the result of a block-caving scene")
    spec = sc.parse_scene(results.scene_text)
    cfg = build.block_caving_config(spec.block_caving, spec.scene.seed, spec.scene.thickness)
    first, last = results.frame(0), results.frame(-1)
    p0 = first["particles"]
    scene = Scene(
        config=cfg,
        position=p0["position"],
        radius=p0["radius"],
        grain=p0["grain"].astype(np.int64),
        pairs=first["bonds"]["pairs"].astype(np.int64),
        width=float(attrs["block_caving_width"]),
        height=float(attrs["block_caving_height"]),
        wall_height=float(attrs["block_caving_wall_height"]),
        door=tuple(float(v) for v in attrs["block_caving_door"]),
        grain_diameter=float(attrs["block_caving_grain_diameter"]),
        removed_fraction=float(attrs["block_caving_removed_fraction"]),
    )
    h = results.history()
    rec = {
        "t": h["time"],
        "m": h["discharged_mass"],
        "broken": h["broken_total"],
        "box": h["broken_in_box"],
        "tens": h["separated_tensile"],  # the model's counters: removed bonds included
        "shear": h["separated_shear"],
        "yield": h["yielded"],
        "ke": h["kinetic_in_box"],
        "present": h["present_mass"],
        "removed": h["removed_mass"],
    }
    res = _result(
        rec, scene, spec.name, float(attrs["block_caving_density_factor"]), cfg.settle_time,
        float(attrs["time_step"]), float(attrs["block_caving_box_mass"]),
    )  # fmt: skip
    res.steps = int(results.index()["step"][-1])
    p = last["particles"]
    snap = Snapshot(last["time"], p["position"], p["radius"], p["grain"].astype(np.int64))
    return scene, res, snap


def figures(scene: Scene, res: CaseResult, final: Snapshot) -> dict:
    """The key figures of a case (docs/block_caving.md): masses [kg], times [s], lengths [m].

    As ``examples/block_caving.py`` computes them: the plateau with the default window, the
    flow rate over 20-80 % of the final discharge, the arch from the last state.
    """
    plat = res.plateau(scene.config.plateau_tolerance)
    arch = arch_geometry(final, scene)
    return {
        "box_mass": res.box_mass,
        "discharged": float(res.discharged_mass[-1]),
        "discharged_fraction": float(res.discharged_mass[-1] / res.box_mass),
        "plateau": None if plat is None else plat[0],
        "time_to_arch": None if plat is None else plat[1],
        "flow_rate": res.flow_rate(),
        "arch_span": arch["span"],
        "arch_span_over_door": arch["span_over_door"],
        "arch_height": arch["height"],
        "broken_bonds": float(res.broken_bonds[-1]),
        "broken_tensile": float(res.broken_tensile[-1]),
        "broken_shear": float(res.broken_shear[-1]),
        "steps": res.steps,
        "time_step": res.time_step,
    }


def figures_text(fig: dict) -> str:
    """The figures of `figures` as a few lines (``plm info``)."""
    lines = [
        f"block caving: box {fig['box_mass']:.4g} kg, discharged {fig['discharged']:.4g} kg "
        f"({100 * fig['discharged_fraction']:.1f} %)",
    ]
    if fig["plateau"] is not None:
        lines.append(
            f"  plateau {fig['plateau']:.4g} kg after {fig['time_to_arch']:.3f} s (time to arch);"
            f" arch span {100 * fig['arch_span']:.1f} cm ({fig['arch_span_over_door']:.2f} door "
            f"widths), height {100 * fig['arch_height']:.1f} cm"
        )
    else:
        lines.append("  no plateau: the flow goes on")
    lines.append(
        f"  flow rate (20-80 % of the final discharge) {fig['flow_rate']:.4g} kg/s; broken bonds "
        f"{fig['broken_bonds']:.0f} ({fig['broken_tensile']:.0f} tensile, "
        f"{fig['broken_shear']:.0f} shear); {fig['steps']} steps of {fig['time_step']:.4g} s"
    )
    return "\n".join(lines)
