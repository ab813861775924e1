"""Laboratory tests on a bonded specimen: uniaxial and biaxial compression, Brazilian disc.

Each test builds a specimen of a `Rock` (the material, packing, grains and contact tables of a
scene file, docs/scenes.md), loads it quasi-statically between rigid platens and returns a
`LabResult`. docs/calibration.md describes the tests, their measures and the quasi-static check.

Conventions. Stresses and strains of a `LabResult` are **positive in compression** (the rock
mechanics reading of a laboratory test; the model's forces keep their own signs, docs/design.md).
Stresses [Pa] are platen forces over the specimen's cross-section times the thickness ``t``: a
rectangle's width (or height, for the lateral stress) is the distance between the platens, or
the caliper width ``max(x + r) - min(x - r)`` of the disks when the sides are free; the
Brazilian tensile strength is ``2 P / (pi D t)``. Strains come from extensometers inside the
specimen, free of the platen contact compliance: the mean heights of the disks in two bands at
1/4 and 3/4 of the height (axial), the mean abscissae of the outer disks over the middle 40 %
of the height (lateral). Young's modulus and Poisson's ratio are the slopes of linear fits of
the elastic part of the curve (the deviatoric stress in a biaxial test): from 10 % of the
stress at the first bond yield up to it, or from 10 % to 50 % of the peak when bonds yield too
early for that. A lattice's effective width differs from its caliper width by a disk radius on
each side (docs/calibration.md), which the callers that compare with a closed form correct.

Loading: the top platen moves down at ``strain_rate * height`` (the Brazilian disc at
``strain_rate * D``), reached by a linear ramp over `RAMP_STEPS` steps; the bottom one is
fixed; the specimen has local damping (dynamic relaxation, docs/solid.md) and no gravity. A
test is quasi-static when the platen forces agree (`LabResult.platen_mismatch`, the relative
difference of the top and bottom forces at the peak) and the peak does not depend on the rate:
``check_rate=True`` runs the test again at half the rate and records the relative change of
the peak (`LabResult.peak_change_half_rate`).
"""

from __future__ import annotations

import functools
import inspect
import math
import time as _time
from dataclasses import dataclass, field, replace

import numpy as np

from particle_lattice import geometry, solid
from particle_lattice.geometry.random_packing import random_packing

from . import build
from . import scene as sc

__all__ = [
    "LabResult",
    "Rock",
    "StrengthEnvelope",
    "biaxial_compression",
    "brazilian_disc",
    "rectangle_specimen",
    "disc_specimen",
    "strength_envelope",
    "uniaxial_compression",
]

_MAX_STEPS = 3_000_000


def _check_positive(name: str, value, unit: str = "") -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0{unit}, got {value!r}")
    return v


def _check_fraction(name: str, value) -> float:
    v = float(value)
    if not (0.0 < v < 1.0):
        raise ValueError(f"{name} must be in (0, 1), got {value!r}")
    return v


@dataclass(frozen=True)
class Rock:
    """What a laboratory specimen is made of: the tables of a scene file (docs/scenes.md).

    Parameters
    ----------
    material : `coupling.scene.MicroMaterial` or `coupling.scene.ContinuumMaterial`
        The bonds (a continuum material on a regular lattice only).
    packing : `coupling.scene.RandomPacking` or `coupling.scene.LatticePacking`
        The kind of packing, its radii and bonding gap; its size (``width, height`` or
        ``nx, ny``) is replaced by each test's specimen.
    grains : `coupling.scene.Grains` or None
        Macro-particles grown from seeds (their seeds drawn with ``seed``).
    contacts : `coupling.scene.Contacts`
        The contact law of separated pairs (default: the table's defaults, 30 deg friction).
    thickness : float
        Out-of-plane thickness ``t`` [m].
    seed : int
        Seed of the random packing and of the grain seeds.
    """

    material: sc.MicroMaterial | sc.ContinuumMaterial
    packing: sc.RandomPacking | sc.LatticePacking
    grains: sc.Grains | None = None
    contacts: sc.Contacts = field(default_factory=sc.Contacts)
    thickness: float = 1.0
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.material, sc.MicroMaterial | sc.ContinuumMaterial):
            raise TypeError(f"material must be a scene material table, got {self.material!r}")
        if not isinstance(self.packing, sc.RandomPacking | sc.LatticePacking):
            raise TypeError(f"packing must be a scene packing table, got {self.packing!r}")
        if isinstance(self.material, sc.ContinuumMaterial) and self.random:
            raise ValueError(
                "a continuum material needs a regular lattice (triangular or square) packing; "
                "give a random packing a micro material"
            )
        _check_positive("thickness", self.thickness, " [m]")

    @classmethod
    def from_scene(cls, scene: sc.Scene) -> Rock:
        """The rock of a scene file: its material, packing, grains and contacts tables."""
        if scene.material is None or scene.packing is None:
            raise sc.SceneError("material", "a rock needs the scene's [material] and [packing]")
        return cls(
            scene.material, scene.packing, scene.grains, scene.contacts or sc.Contacts(),
            scene.scene.thickness, scene.scene.seed,
        )  # fmt: skip

    @property
    def random(self) -> bool:
        """Whether the packing is random (else a regular lattice)."""
        return isinstance(self.packing, sc.RandomPacking)

    @property
    def mean_radius(self) -> float:
        """Mean disk radius [m] of the packing table."""
        if self.random:
            return 0.5 * (self.packing.radius_min + self.packing.radius_max)
        return float(self.packing.radius)

    def with_material(self, **changes) -> Rock:
        """The rock with some material parameters changed (`dataclasses.replace`)."""
        return replace(self, material=replace(self.material, **changes))


@dataclass(frozen=True)
class LabResult:
    """The outcome of a laboratory test (stresses and strains positive in compression).

    ``peak_stress`` [Pa] is the uniaxial compressive strength (uniaxial), the axial stress
    ``sigma_1`` at the peak of the deviatoric stress (biaxial) or the tensile strength
    ``2 P / (pi D t)`` (Brazilian); ``first_yield_stress`` [Pa] the same measure when the first
    bond yielded; ``strain_at_peak`` the axial strain there (the platen displacement over ``D``
    for the Brazilian disc). ``young`` [Pa] and ``poisson`` are nan for the Brazilian disc.
    ``cracks_at_peak`` and ``cracks_final`` count the yielded or separated bonds by mode
    (``"tensile"``, ``"shear"``). ``platen_mismatch`` is ``|F_top - F_bottom| / F_top`` at the
    peak; ``peak_change_half_rate`` the relative change of ``peak_stress`` at half the loading
    rate (None unless asked). ``curve`` holds the sampled history, one array per quantity
    (see each test). ``loading_speed`` [m/s], ``time_step`` [s], ``wall_seconds`` [s].
    """

    test: str
    peak_stress: float
    first_yield_stress: float
    strain_at_peak: float
    young: float
    poisson: float
    confining: float
    cracks_at_peak: dict
    cracks_final: dict
    platen_mismatch: float
    curve: dict
    particles: int
    bonds: int
    steps: int
    time_step: float
    loading_speed: float
    wall_seconds: float
    peak_change_half_rate: float | None = None

    def summary(self) -> dict:
        """The scalar fields as a dict (the curve left out), for tables and JSON."""
        out = {}
        for k, v in self.__dict__.items():
            if k == "curve":
                continue
            out[k] = dict(v) if isinstance(v, dict) else v
        return out


# ---------------------------------------------------------------------------------------------
# specimens


def rectangle_specimen(rock: Rock, width: float, height: float) -> geometry.Packing:
    """The disks of a ``width x height`` [m] rectangle of ``rock``'s packing, lower left at 0.

    A random packing fills the rectangle (`geometry.random_packing`, seeded by ``rock.seed``);
    a lattice has ``round(width / 2r)`` disks per row and ``round(height / (sqrt(3) r))``
    (triangular) or ``round(height / 2r)`` (square) rows, at least 2 each.
    """
    width = _check_positive("width", width, " [m]")
    height = _check_positive("height", height, " [m]")
    pk = rock.packing
    if rock.random:
        return random_packing(width, height, pk.radius_min, pk.radius_max, seed=rock.seed)
    r = float(pk.radius)
    nx = max(2, round(width / (2 * r)))
    if pk.kind == "square":
        return geometry.square_lattice(nx, max(2, round(height / (2 * r))), r)
    return geometry.triangular_lattice(nx, max(2, round(height / (math.sqrt(3) * r))), r)


def disc_specimen(rock: Rock, diameter: float, flat_deg: float = 10.0) -> geometry.Packing:
    """The disks of a disc of ``diameter`` [m] with loading flats, centred at the origin.

    The disks whose whole area lies inside the circle and between the flats at
    ``|y| = (D/2) cos(flat_deg)`` are kept from a square of side ``D + 4 r_mean`` of ``rock``'s
    packing centred on its mean disk position (the flats spread the platen load over a few
    disks).
    """
    diameter = _check_positive("diameter", diameter, " [m]")
    if not (0.0 <= float(flat_deg) < 45.0):
        raise ValueError(f"flat_deg must be in [0, 45) [deg], got {flat_deg!r}")
    side = diameter + 4.0 * rock.mean_radius
    pk = rectangle_specimen(rock, side, side)
    pos = pk.position - pk.position.mean(axis=0)
    r = pk.radius
    half = 0.5 * diameter
    keep = (np.hypot(pos[:, 0], pos[:, 1]) <= half - r) & (
        np.abs(pos[:, 1]) <= half * math.cos(math.radians(flat_deg)) - r
    )
    if keep.sum() < 10:
        raise ValueError(f"diameter {diameter!r} m holds fewer than 10 disks of this packing")
    return geometry.Packing(pos[keep], r[keep])


def _model(rock: Rock, pk: geometry.Packing, walls, platen_friction, damping):
    """The specimen's lattice model: bonds, grains, contacts and platens."""
    pk = pk.subset(geometry.morton_order(pk.position))
    gap = rock.packing.bond_gap
    pairs = geometry.find_bonds(pk, gap)
    bulk, density, m_red = build._bulk_class(rock.material, rock.packing, rock.thickness, pk.radius)
    pairs, bond_class, classes, _, _ = build.grain_classes(pk, pairs, bulk, rock.grains, rock.seed)
    law = build.contact_law(rock.contacts, bulk, m_red)
    friction = law.friction_angle if platen_friction is None else float(platen_friction)
    wall_law = replace(law, friction_angle=friction)
    particles = solid.Particles.from_packing(pk, density, rock.thickness)
    model = solid.LatticeModel(
        particles, solid.Bonds.from_pairs(pairs, bond_class),
        solid.BondClassTable.from_classes(classes), thickness=rock.thickness,
        local_damping=damping, contact_law=law, walls=walls, wall_law=wall_law,
    )  # fmt: skip
    return model


def _cracks(model) -> dict:
    b = model.bonds
    broken = b.state != solid.INTACT
    return {
        "tensile": int(np.sum(broken & (b.mode == solid.MODE_TENSILE))),
        "shear": int(np.sum(broken & (b.mode == solid.MODE_SHEAR))),
    }


def _moduli(axial, lateral, stress, k_peak, first) -> tuple[float, float]:
    """Slopes of stress and lateral strain against axial strain over the elastic part.

    The samples before the peak from 10 % to 100 % of ``s_up``, where ``s_up`` is the stress
    at the first bond yield when that is below half the peak and leaves five samples or more,
    else half the peak.
    """
    idx = np.arange(len(stress))
    pre = idx <= k_peak
    s_up = 0.5 * stress[k_peak]
    if first is not None and stress[first] < s_up:
        sel = pre & (idx < first) & (stress >= 0.1 * stress[first])
        if sel.sum() >= 5:
            s_up = None
    if s_up is not None:
        sel = pre & (stress >= 0.1 * s_up) & (stress <= s_up)
    if sel.sum() < 3:
        return math.nan, math.nan
    young = float(np.polyfit(axial[sel], stress[sel], 1)[0])
    poisson = float(np.polyfit(axial[sel], -lateral[sel], 1)[0]) if lateral is not None else 0.0
    return young, poisson


class _Extensometer:
    """Axial and lateral strains (compression positive) from bands of disks of a rectangle."""

    def __init__(self, x: np.ndarray, radius: np.ndarray):
        y0, y1 = float(x[:, 1].min()), float(x[:, 1].max())
        x0, x1 = float(x[:, 0].min()), float(x[:, 0].max())
        h = y1 - y0
        r = float(radius.mean())
        band = max(0.9 * r, 0.02 * h)
        self.up = np.flatnonzero(np.abs(x[:, 1] - (y0 + 0.75 * h)) < band)
        self.lo = np.flatnonzero(np.abs(x[:, 1] - (y0 + 0.25 * h)) < band)
        mid = (x[:, 1] > y0 + 0.3 * h) & (x[:, 1] < y0 + 0.7 * h)
        edge = 1.5 * float(radius.max())
        self.left = np.flatnonzero(mid & (x[:, 0] < x0 + edge))
        self.right = np.flatnonzero(mid & (x[:, 0] > x1 - edge))
        if min(len(self.up), len(self.lo), len(self.left), len(self.right)) == 0:
            raise ValueError("the specimen is too small for the extensometer bands")
        self.reset(x)

    def reset(self, x) -> None:
        self.gauge = x[self.up, 1].mean() - x[self.lo, 1].mean()
        self.span = x[self.right, 0].mean() - x[self.left, 0].mean()

    def strains(self, x) -> tuple[float, float]:
        axial = -(x[self.up, 1].mean() - x[self.lo, 1].mean() - self.gauge) / self.gauge
        lateral = -(x[self.right, 0].mean() - x[self.left, 0].mean() - self.span) / self.span
        return float(axial), float(lateral)


def _platens(pk: geometry.Packing, sides: bool):
    """Top (0), bottom (1) and, with ``sides``, left (2) and right (3) walls touching ``pk``."""
    x, r = pk.position, pk.radius
    left, right = float((x[:, 0] - r).min()), float((x[:, 0] + r).max())
    bottom, top = float((x[:, 1] - r).min()), float((x[:, 1] + r).max())
    w, h = right - left, top - bottom
    walls = [
        solid.Wall((left - w, top), (right + w, top)),
        solid.Wall((left - w, bottom), (right + w, bottom)),
    ]
    if sides:
        walls += [
            solid.Wall((left, bottom - h), (left, top + h)),
            solid.Wall((right, bottom - h), (right, top + h)),
        ]
    return walls, (left, right, bottom, top)


#: Steps over which the loading platen's speed rises linearly from 0 (tens of wave transits of
#: a specimen of a few tens of disks): a platen started at full speed gives the specimen a
#: kick whose waves read in the first 1e-4 of strain (E read 5 % low at the first bond yield).
RAMP_STEPS = 2000


class _Ramp:
    """The loading platen (wall 0) moving down at ``speed`` [m/s], reached over `RAMP_STEPS`."""

    def __init__(self, model, speed: float):
        self.model, self.speed, self.start = model, speed, model.step_count

    def update(self) -> None:
        f = min(1.0, (self.model.step_count - self.start) / RAMP_STEPS)
        self.model.set_wall_velocity(0, (0.0, -f * self.speed))


class _Frame:
    """The walls around a rectangle: stresses on them and, for a biaxial test, the servo.

    Walls 0 (top) and 1 (bottom) are the platens; with confinement walls 2 (left) and 3
    (right) hold the confining stress ``confining`` [Pa] by a proportional-integral servo on
    each wall's velocity (docs/calibration.md): with the force error ``e = (sigma_c - sigma)
    L t`` on a wall of length ``L``, ``v = GAIN (e + sum(e) / INTEGRAL) / (k dt_s)``, where
    ``dt_s`` is the time between samples and ``k`` the stiffness the wall meets: the specimen's
    ``2 E_b t L / L_across`` (``E_b = sqrt(3) (1 - 1/4) Kn / t`` the modulus of a triangular
    lattice of the bulk bonds, an upper bound for a random packing, so that the servo
    undershoots rather than overshoots), the speed capped at ``v_max`` [m/s]. Without
    confinement the stress is the top force over the caliper width fixed at the start.
    """

    GAIN = 0.5
    INTEGRAL = 8.0  # samples

    def __init__(self, model, rock: Rock, bounds, chunk: int, confining=None, v_max=0.0):
        left, right, bottom, top = bounds
        self.t = rock.thickness
        self.width0 = right - left
        self.confining = confining
        self.v_max = v_max
        self.interval = chunk * model.time_step
        kn = float(model.classes.kn[0])  # the bulk class
        e_t = math.sqrt(3.0) * 0.75 * kn  # E_b t [N/m]
        self.k_side = 2.0 * e_t * (top - bottom) / (right - left)
        self.k_end = 2.0 * e_t * (right - left) / (top - bottom)
        self.integral = np.zeros(4)

    def _velocity(self, k: int, force_error: float, k_wall: float) -> float:
        self.integral[k] += force_error
        v = self.GAIN * (force_error + self.integral[k] / self.INTEGRAL) / (k_wall * self.interval)
        return float(np.clip(v, -self.v_max, self.v_max))

    def stresses(self, model) -> tuple[float, float, float]:
        """Top, bottom and mean side stresses [Pa] (compression positive) at the last step."""
        f = -model.wall_forces()  # the walls' forces on the disks [N]
        if self.confining is None:
            return (
                -float(f[0, 1]) / (self.width0 * self.t),
                float(f[1, 1]) / (self.width0 * self.t),
                0.0,
            )
        seg = model.wall_segments()
        h = float(seg[0, 0, 1] - seg[1, 0, 1])
        w = float(seg[3, 0, 0] - seg[2, 0, 0])
        self.sides = (float(f[2, 0]) / (h * self.t), -float(f[3, 0]) / (h * self.t))
        return -float(f[0, 1]) / (w * self.t), float(f[1, 1]) / (w * self.t), 0.5 * sum(self.sides)

    def hold_sides(self, model) -> None:
        """Move the side walls towards the confining stress (after `stresses`)."""
        seg = model.wall_segments()
        h = float(seg[0, 0, 1] - seg[1, 0, 1])
        for k, s, sign in ((2, self.sides[0], 1.0), (3, self.sides[1], -1.0)):
            v = self._velocity(k, (self.confining - s) * h * self.t, self.k_side)
            model.set_wall_velocity(k, (sign * v, 0.0))

    def hold_ends(self, model, s_top: float, s_bottom: float) -> None:
        """Move the platens towards the confining stress (consolidation)."""
        seg = model.wall_segments()
        w = float(seg[3, 0, 0] - seg[2, 0, 0])
        for k, s, sign in ((0, s_top, -1.0), (1, s_bottom, 1.0)):
            v = self._velocity(k, (self.confining - s) * w * self.t, self.k_end)
            model.set_wall_velocity(k, (0.0, sign * v))


def _load(model, frame: _Frame, ext: _Extensometer, stop_fraction, max_strain, chunk, ramp):
    """Load until the post-peak drop; returns ``(curve, k_peak, k_first_yield, mismatch, cracks)``.

    The measure whose peak is sought is the axial stress (uniaxial) or the deviatoric stress
    (biaxial). ``k_first_yield`` is the first sample with a yielded bond (None if none).
    """
    names = ["axial_strain", "lateral_strain", "stress", "bottom_stress", "tensile_cracks",
             "shear_cracks"]  # fmt: skip
    confined = frame.confining is not None
    if confined:
        names += ["lateral_stress", "deviatoric_stress"]
    hist = {k: [] for k in names}
    key = "deviatoric_stress" if confined else "stress"
    peak, k_peak, first, mismatch, cracks_peak = -math.inf, 0, None, math.nan, {}
    while model.step_count < _MAX_STEPS:
        ramp.update()
        model.step(chunk)
        s_top, s_bot, s_lat = frame.stresses(model)
        if confined:
            frame.hold_sides(model)
        axial, lateral = ext.strains(model.particles.position)
        c = _cracks(model)
        row = [axial, lateral, s_top, s_bot, c["tensile"], c["shear"]]
        if confined:
            row += [s_lat, s_top - s_lat]
        for k, v in zip(names, row, strict=True):
            hist[k].append(v)
        s = hist[key][-1]
        n = len(hist[key]) - 1
        if first is None and c["tensile"] + c["shear"] > 0:
            first = n
        if s > peak:
            peak, k_peak, cracks_peak = s, n, c
            mismatch = abs(s_top - s_bot) / abs(s_top) if s_top != 0.0 else math.nan
        # a drop or a plateau counts once a bond has yielded (not the start-up waves)
        dropped = first is not None and s < stop_fraction * peak and k_peak < n
        plateau = first is not None and axial > 3.0 * hist["axial_strain"][k_peak] > 0.0
        if dropped or plateau or axial > max_strain:
            break
    curve = {k: np.asarray(v) for k, v in hist.items()}
    return curve, k_peak, first, mismatch, cracks_peak


def _finish(test, model, curve, key, found, t0, speed, confining, strain_key) -> LabResult:
    """The `LabResult`: ``key`` names the measure of the peak and the moduli's stress."""
    k_peak, first, mismatch, cracks_peak = found
    value = curve["stress"] if test == "biaxial" else curve[key]  # sigma_1 at the peak of q
    stress = curve[key]
    if "lateral_strain" in curve:
        axial, lateral = curve["axial_strain"], curve["lateral_strain"]
        young, poisson = _moduli(axial, lateral, stress, k_peak, first)
    else:
        young, poisson = math.nan, math.nan
    return LabResult(
        test=test, peak_stress=float(value[k_peak]),
        first_yield_stress=float(value[first]) if first is not None else math.nan,
        strain_at_peak=float(curve[strain_key][k_peak]), young=young, poisson=poisson,
        confining=confining, cracks_at_peak=cracks_peak, cracks_final=_cracks(model),
        platen_mismatch=mismatch, curve=curve, particles=int(model.particles.n),
        bonds=int(model.bonds.n), steps=int(model.step_count), time_step=model.time_step,
        loading_speed=speed, wall_seconds=_time.perf_counter() - t0,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# tests


def _rate_checked(test):
    """Give ``test`` the keyword ``check_rate`` (default False).

    With ``check_rate=True`` the test runs again at half the strain rate (and twice the steps
    between samples) and the result records the relative change of the peak
    (`LabResult.peak_change_half_rate`).
    """

    @functools.wraps(test)
    def run(*args, check_rate: bool = False, **kwargs):
        res = test(*args, **kwargs)
        if not check_rate:
            return res
        bound = inspect.signature(test).bind(*args, **kwargs)
        bound.apply_defaults()
        bound.arguments["strain_rate"] *= 0.5
        bound.arguments["chunk"] *= 2
        slow = test(*bound.args, **bound.kwargs)
        return replace(res, peak_change_half_rate=slow.peak_stress / res.peak_stress - 1.0)

    return run


@_rate_checked
def uniaxial_compression(
    rock: Rock,
    width: float,
    height: float,
    *,
    strain_rate: float = 0.25,
    damping: float = 0.5,
    stop_fraction: float = 0.5,
    max_strain: float = 0.05,
    platen_friction: float = 0.0,
    chunk: int = 50,
) -> LabResult:
    """Uniaxial compression of a ``width x height`` [m] rectangle between two platens.

    The top platen moves down at ``strain_rate * height`` [m/s] (``strain_rate`` [1/s]), the
    bottom one is fixed, the sides are free; frictionless platens by default
    (``platen_friction`` [deg]: uniaxial stress). Samples every ``chunk`` steps; stops when the
    stress has fallen below ``stop_fraction`` of its peak, the axial strain exceeds
    ``max_strain`` or three times the strain at the peak (a plateau). ``curve`` keys:
    ``axial_strain``, ``lateral_strain``, ``stress`` [Pa] (the top platen's force over the
    caliper width), ``bottom_stress`` [Pa], ``tensile_cracks``, ``shear_cracks`` (counts).
    """
    strain_rate = _check_positive("strain_rate", strain_rate, " [1/s]")
    stop_fraction = _check_fraction("stop_fraction", stop_fraction)
    pk = rectangle_specimen(rock, width, height)
    walls, bounds = _platens(pk, sides=False)
    speed = strain_rate * (bounds[3] - bounds[2])
    model = _model(rock, pk, walls, platen_friction, damping)
    frame = _Frame(model, rock, bounds, chunk)
    ext = _Extensometer(model.particles.position, model.particles.radius)
    t0 = _time.perf_counter()
    curve, *found = _load(model, frame, ext, stop_fraction, max_strain, chunk, _Ramp(model, speed))
    return _finish("uniaxial", model, curve, "stress", found, t0, speed, 0.0, "axial_strain")


@_rate_checked
def biaxial_compression(
    rock: Rock,
    width: float,
    height: float,
    confining: float,
    *,
    strain_rate: float = 0.25,
    damping: float = 0.5,
    stop_fraction: float = 0.8,
    max_strain: float = 0.05,
    platen_friction: float = 0.0,
    chunk: int = 25,
    consolidation_tolerance: float = 0.01,
) -> LabResult:
    """Biaxial compression of a ``width x height`` [m] rectangle at a confining stress [Pa].

    Four walls. Consolidation: all four are servo-controlled (see `_Frame`) until each wall's
    stress is within ``consolidation_tolerance`` of ``confining`` (relative) over five samples
    in a row. Loading: the top platen moves down at ``strain_rate * height`` [m/s], the
    bottom is fixed, the side walls keep holding ``confining``. The peak is that of the
    deviatoric stress ``q = sigma_1 - sigma_3``; ``peak_stress`` is ``sigma_1`` there.
    ``curve`` keys: those of `uniaxial_compression` (``stress`` is ``sigma_1`` over the width
    between the side walls) and ``lateral_stress`` (``sigma_3``, the mean of the two side
    walls) and ``deviatoric_stress`` [Pa]. Stops when ``q`` has fallen below
    ``stop_fraction`` of its peak, the axial strain exceeds ``max_strain`` or three times the
    strain at the peak (a plateau: a ductile specimen).
    """
    confining = _check_positive("confining", confining, " [Pa]")
    strain_rate = _check_positive("strain_rate", strain_rate, " [1/s]")
    stop_fraction = _check_fraction("stop_fraction", stop_fraction)
    tol = _check_fraction("consolidation_tolerance", consolidation_tolerance)
    pk = rectangle_specimen(rock, width, height)
    walls, bounds = _platens(pk, sides=True)
    speed = strain_rate * (bounds[3] - bounds[2])
    model = _model(rock, pk, walls, platen_friction, damping)
    frame = _Frame(model, rock, bounds, chunk, confining=confining, v_max=2.0 * speed)
    t0 = _time.perf_counter()
    settled = 0
    while settled < 5:
        if model.step_count > _MAX_STEPS // 2:
            raise RuntimeError(
                f"biaxial_compression: the confining stress {confining:g} Pa was not reached "
                f"within {model.step_count} steps (stresses {frame.stresses(model)})"
            )
        model.step(chunk)
        s_top, s_bot, _ = frame.stresses(model)
        frame.hold_sides(model)
        frame.hold_ends(model, s_top, s_bot)
        errors = [abs(s / confining - 1.0) for s in (s_top, s_bot, *frame.sides)]
        settled = settled + 1 if max(errors) < tol else 0
    model.set_wall_velocity(1, (0.0, 0.0))
    ext = _Extensometer(model.particles.position, model.particles.radius)
    curve, *found = _load(model, frame, ext, stop_fraction, max_strain, chunk, _Ramp(model, speed))
    return _finish("biaxial", model, curve, "deviatoric_stress", found, t0, speed, confining,
                   "axial_strain")  # fmt: skip


@_rate_checked
def brazilian_disc(
    rock: Rock,
    diameter: float,
    *,
    strain_rate: float = 0.1,
    damping: float = 0.5,
    flat_deg: float = 10.0,
    failure_drop: float = 0.1,
    stop_fraction: float = 0.3,
    platen_friction: float | None = None,
    chunk: int = 50,
) -> LabResult:
    """Brazilian test: a disc of ``diameter`` [m] (`disc_specimen`) split between two platens.

    The top platen moves down at ``strain_rate * diameter`` [m/s]; platen friction defaults to
    the contact law's. Failure is the first load drop of more than ``failure_drop`` (relative)
    below the load's running maximum with a yielded bond in the disc's central square of side
    ``D / 3``: the split along the loaded diameter, which a valid Brazilian test starts at the
    centre. (A drop from crushing under a platen, without a central crack, is not the failure;
    the split halves of a disc with flats can carry load again, up to above the splitting
    load, by crushing under the platens; ISRM reads the strength at the split, not at a later
    maximum.) ``peak_stress`` is the tensile strength ``2 P / (pi D t)`` at the load
    ``P`` (the mean of the two platens' loads) before that drop; ``strain_at_peak`` the platen
    displacement over ``D``. The run stops
    after the failure when the load has fallen below ``stop_fraction`` of ``P`` or the platen
    has moved 1.5 times its displacement at the failure. ``curve`` keys: ``displacement`` [m],
    ``displacement_over_diameter``, ``stress``, ``bottom_stress`` and ``load_stress`` [Pa]
    (``2 P / (pi D t)`` of the top and bottom platens and of their mean), ``tensile_cracks``,
    ``shear_cracks``, ``crack_points`` ``(k, 4)`` (of the yielded bonds: ``x, y`` [m] about the
    disc centre, the mode, `solid.MODE_TENSILE` or `solid.MODE_SHEAR`, and 1 for a separated
    bond, 0 for one still carrying friction) and ``crack_x``: the
    ``x`` [m] of the yielded bonds' midpoints relative to the disc centre when the load first
    falls to 80 % of ``P`` after the failure (else at the end): the crack's position about the
    loaded diameter.
    """
    diameter = _check_positive("diameter", diameter, " [m]")
    strain_rate = _check_positive("strain_rate", strain_rate, " [1/s]")
    stop_fraction = _check_fraction("stop_fraction", stop_fraction)
    failure_drop = _check_fraction("failure_drop", failure_drop)
    pk = disc_specimen(rock, diameter, flat_deg)
    walls, _ = _platens(pk, sides=False)
    speed = strain_rate * diameter
    model = _model(rock, pk, walls, platen_friction, damping)
    ramp = _Ramp(model, speed)
    top0 = float(model.wall_segments()[0, 0, 1])
    scale = 2.0 / (math.pi * diameter * rock.thickness)
    centre = model.particles.position.mean(axis=0)
    names = ["displacement", "stress", "bottom_stress", "tensile_cracks", "shear_cracks"]
    hist = {k: [] for k in names}
    t0 = _time.perf_counter()
    peak, k_peak, first, mismatch, cracks_peak = -math.inf, 0, None, math.nan, {}
    failed, cracks = False, None
    while model.step_count < _MAX_STEPS:
        ramp.update()
        model.step(chunk)
        f = -model.wall_forces()
        p_top, p_bot = -float(f[0, 1]), float(f[1, 1])
        c = _cracks(model)
        disp = -float(model.wall_segments()[0, 0, 1] - top0)
        for k, v in zip(names, (disp, scale * p_top, scale * p_bot, c["tensile"], c["shear"]),
                        strict=True):  # fmt: skip
            hist[k].append(v)
        n = len(hist["stress"]) - 1
        if first is None and c["tensile"] + c["shear"] > 0:
            first = n
        load = 0.5 * (p_top + p_bot)  # the mean of the platens: less of the waves in it
        if not failed and load > peak:
            peak, k_peak, cracks_peak = load, n, c
            mismatch = abs(p_top - p_bot) / load if load > 0 else math.nan
        dropped = first is not None and load < (1.0 - failure_drop) * peak
        failed = failed or (dropped and _central_cracks(model, centre, diameter) > 0)
        if failed:
            if cracks is None and load < 0.8 * peak:
                cracks = _crack_points(model, centre)
            if load < stop_fraction * peak or disp > 1.5 * hist["displacement"][k_peak]:
                break
    curve = {k: np.asarray(v) for k, v in hist.items()}
    curve["crack_points"] = cracks if cracks is not None else _crack_points(model, centre)
    curve["crack_x"] = curve["crack_points"][:, 0]
    curve["displacement_over_diameter"] = curve["displacement"] / diameter
    curve["load_stress"] = 0.5 * (curve["stress"] + curve["bottom_stress"])
    found = (k_peak, first, mismatch, cracks_peak)
    return _finish("brazilian", model, curve, "load_stress", found, t0, speed, 0.0,
                   "displacement_over_diameter")  # fmt: skip


def _central_cracks(model, centre, diameter: float) -> int:
    """Yielded bonds with midpoints in the central square of side ``D / 3`` of a disc."""
    b, x = model.bonds, model.particles.position
    broken = np.flatnonzero(b.state != solid.INTACT)
    if broken.size == 0:
        return 0
    mid = 0.5 * (x[b.i[broken]] + x[b.j[broken]]) - centre
    return int(np.sum(np.all(np.abs(mid) < diameter / 6.0, axis=1)))


def _crack_points(model, centre) -> np.ndarray:
    """``(k, 4)``: the yielded bonds' midpoints ``x, y`` [m] about ``centre``, mode, separated."""
    b, x = model.bonds, model.particles.position
    broken = b.state != solid.INTACT
    mid = 0.5 * (x[b.i[broken]] + x[b.j[broken]]) - centre
    separated = b.state[broken] == solid.SEPARATED
    return np.column_stack([mid, b.mode[broken].astype(float), separated.astype(float)])


# ---------------------------------------------------------------------------------------------
# strength envelope


@dataclass(frozen=True)
class StrengthEnvelope:
    """A Mohr-Coulomb envelope fitted to peak stresses: ``sigma_1 = ucs + k sigma_3``.

    ``k = (1 + sin phi) / (1 - sin phi)``; ``friction_angle`` [deg], ``cohesion`` and ``ucs``
    [Pa] (``ucs = 2 c cos phi / (1 - sin phi)``), ``residual`` the rms misfit [Pa].
    """

    friction_angle: float
    cohesion: float
    ucs: float
    slope: float
    residual: float


def strength_envelope(results) -> StrengthEnvelope:
    """Fit a Mohr-Coulomb envelope to the peaks of two or more compression tests.

    ``results``: `LabResult` of `uniaxial_compression` (``sigma_3 = 0``) and
    `biaxial_compression`, at two or more different confining stresses.
    """
    s3 = np.array([r.confining for r in results], dtype=float)
    s1 = np.array([r.peak_stress for r in results], dtype=float)
    if len(np.unique(s3)) < 2:
        raise ValueError("strength_envelope needs tests at two or more confining stresses")
    k, ucs = np.polyfit(s3, s1, 1)
    if k <= 1.0:
        raise ValueError(f"the peaks give a slope k = {k:.3g} <= 1: no friction angle")
    sin_phi = (k - 1.0) / (k + 1.0)
    phi = math.asin(sin_phi)
    cohesion = ucs * (1.0 - sin_phi) / (2.0 * math.cos(phi))
    residual = float(np.sqrt(np.mean((ucs + k * s3 - s1) ** 2)))
    return StrengthEnvelope(math.degrees(phi), float(cohesion), float(ucs), float(k), residual)
