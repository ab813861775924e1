"""Scene files: TOML read with `tomllib` into validated frozen dataclasses (docs/scenes.md).

A scene file describes one run: the packing, the material, grains, joints, holes, contacts and
walls, gravity, damping, boundary conditions with time functions, the pore fluid, the output
and the run length. A scene enables only what it names: without a ``[fluid]`` table there is no
fluid in the step, without ``[contacts]`` no contact detection, without ``[gravity]`` no
gravity.

Every field is declared once, on its dataclass, with its kind, unit, default, allowed range and
a line of documentation (`spec`); the parser, the writer (`scene_to_toml`) and the reference
tables of docs/scenes.md (`reference_markdown`) are all driven by those declarations, so they
cannot drift apart. Bad input is refused before any work with a `SceneError` naming the key
path, the value and the allowed range: unknown keys, wrong types, missing required keys,
out-of-range values, inconsistent combinations, a region that selects nothing and overlapping
holes. Scene files are data: nothing in them is executed (time functions are a closed set of
laws, regions a closed set of shapes).

Units SI: lengths [m], times [s], forces [N], stresses and pressures [Pa], angles [deg].
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from particle_lattice import geometry

__all__ = [
    "SCENE_FORMAT_VERSION",
    "SceneError",
    "Scene",
    "load_scene",
    "parse_scene",
    "reference_markdown",
    "scene_to_toml",
]

#: Version of the scene format; a file may state it as ``[scene] format = 1``.
SCENE_FORMAT_VERSION = 1

_REQUIRED = dataclasses.MISSING


class SceneError(ValueError):
    """A scene file that cannot be used; ``key`` is the key path (``"packing.radius"``)."""

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        self.source = source
        self.reason = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key or '(top level)'}: {message}")


# --------------------------------------------------------------------------------------------
# field declarations


def spec(
    default=_REQUIRED,
    *,
    kind: str,
    unit: str = "-",
    doc: str = "",
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    choices: tuple | None = None,
    cls: type | None = None,
    variants: dict | None = None,
    finite: bool = True,
    length: int | None = None,
    min_length: int = 0,
):
    """Declare a scene field: its kind, unit, default and allowed range (see the module).

    Kinds: ``float``, ``int``, ``bool``, ``str`` (with ``choices``), ``vec2`` (two floats),
    ``floats`` and ``strs`` (lists), ``table`` (a nested dataclass ``cls``), ``tables`` (an
    array of tables of ``cls``), ``union`` (a table whose ``kind`` key picks one of
    ``variants``) and ``timefn`` (a number or a time-function table).
    """
    md = {
        "kind": kind,
        "unit": unit,
        "doc": doc,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "hi_open": hi_open,
        "choices": choices,
        "cls": cls,
        "variants": variants,
        "finite": finite,
        "length": length,
        "min_length": min_length,
    }
    if default is _REQUIRED:
        return field(metadata=md)
    return field(default=default, metadata=md)


def _range_text(md) -> str:
    lo, hi = md["lo"], md["hi"]
    if md["choices"]:
        return "one of " + ", ".join(json.dumps(c) for c in md["choices"])
    if lo is None and hi is None:
        if md["kind"] == "bool":
            return "true or false"
        return "finite" if md["finite"] and md["kind"] in ("float", "vec2", "floats") else "any"
    if hi is None:
        return f"{'>' if md['lo_open'] else '>='} {_num(lo)}"
    if lo is None:
        return f"{'<' if md['hi_open'] else '<='} {_num(hi)}"
    return f"{'(' if md['lo_open'] else '['}{_num(lo)}, {_num(hi)}{')' if md['hi_open'] else ']'}"


def _num(v) -> str:
    for frac, text in ((1.0 / 3.0, "1/3"), (5.0 / 3.0, "5/3")):
        if isinstance(v, float) and v == frac:
            return text
    if isinstance(v, float) and math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if isinstance(v, float) and v == int(v) and abs(v) < 1e6:
        return str(int(v))
    return f"{v:g}"


# --------------------------------------------------------------------------------------------
# time functions and regions (closed sets)


@dataclass(frozen=True, kw_only=True)
class Constant:
    """A constant value."""

    kind: str = spec("constant", kind="str", choices=("constant",), doc="The kind of table.")
    value: float = spec(kind="float", unit="value", doc="The value.")

    def __call__(self, t: float) -> float:
        """Value at time ``t`` [s]."""
        return float(self.value)


@dataclass(frozen=True, kw_only=True)
class Ramp:
    """``initial`` before ``start``, linear to ``value`` over ``duration``, then ``value``."""

    kind: str = spec("ramp", kind="str", choices=("ramp",), doc="The kind of table.")
    value: float = spec(kind="float", unit="value", doc="Final value.")
    duration: float = spec(kind="float", unit="s", lo=0.0, lo_open=True, doc="Rise time.")
    start: float = spec(0.0, kind="float", unit="s", lo=0.0, doc="Start of the rise.")
    initial: float = spec(0.0, kind="float", unit="value", doc="Value before the start.")

    def __call__(self, t: float) -> float:
        """Value at time ``t`` [s]."""
        s = (t - self.start) / self.duration
        if s <= 0.0:
            return float(self.initial)
        if s >= 1.0:
            return float(self.value)
        return float(self.initial + (self.value - self.initial) * s)


@dataclass(frozen=True, kw_only=True)
class Table:
    """Piecewise linear through ``(times[k], values[k])``, constant beyond the ends."""

    kind: str = spec("table", kind="str", choices=("table",), doc="The kind of table.")
    times: tuple = spec(
        kind="floats", unit="s", min_length=1, doc="Strictly increasing times of the points."
    )
    values: tuple = spec(kind="floats", unit="value", min_length=1, doc="Values at the times.")

    def __call__(self, t: float) -> float:
        """Value at time ``t`` [s]."""
        return float(np.interp(t, self.times, self.values))


@dataclass(frozen=True, kw_only=True)
class Borehole:
    """Borehole law (`fluid.BoreholePressure`): instant rise to ``peak``, linear decay."""

    kind: str = spec("borehole", kind="str", choices=("borehole",), doc="The kind of table.")
    peak: float = spec(kind="float", unit="Pa", doc="Peak pressure at the firing time.")
    decay_time: float = spec(
        kind="float", unit="s", lo=0.0, lo_open=True, doc="Duration of the linear decay."
    )
    ambient: float = spec(0.0, kind="float", unit="Pa", doc="Pressure before and after.")
    fire_time: float = spec(0.0, kind="float", unit="s", lo=0.0, doc="Firing time.")

    def __call__(self, t: float) -> float:
        """Value at time ``t`` [s] (the law of `fluid.BoreholePressure`)."""
        s = (t - self.fire_time) / self.decay_time
        if s < 0 or s >= 1:
            return float(self.ambient)
        return float(self.peak + (self.ambient - self.peak) * s)


TIME_FUNCTIONS = {"constant": Constant, "ramp": Ramp, "table": Table, "borehole": Borehole}


@dataclass(frozen=True, kw_only=True)
class Box:
    """Centres with ``xmin <= x <= xmax`` and ``ymin <= y <= ymax``."""

    kind: str = spec("box", kind="str", choices=("box",), doc="The kind of table.")
    xmin: float = spec(-math.inf, kind="float", unit="m", finite=False, doc="Left edge.")
    xmax: float = spec(math.inf, kind="float", unit="m", finite=False, doc="Right edge.")
    ymin: float = spec(-math.inf, kind="float", unit="m", finite=False, doc="Bottom edge.")
    ymax: float = spec(math.inf, kind="float", unit="m", finite=False, doc="Top edge.")

    def select(self, x: np.ndarray) -> np.ndarray:
        """Indices of the points ``x`` (n, 2) [m] inside."""
        m = (x[:, 0] >= self.xmin) & (x[:, 0] <= self.xmax)
        m &= (x[:, 1] >= self.ymin) & (x[:, 1] <= self.ymax)
        return np.flatnonzero(m)


@dataclass(frozen=True, kw_only=True)
class Circle:
    """Centres within ``radius`` of ``centre``."""

    kind: str = spec("circle", kind="str", choices=("circle",), doc="The kind of table.")
    centre: tuple = spec(kind="vec2", unit="m", doc="Centre (x, y).")
    radius: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Radius.")

    def select(self, x: np.ndarray) -> np.ndarray:
        """Indices of the points ``x`` (n, 2) [m] inside."""
        d2 = np.sum((x - np.asarray(self.centre)) ** 2, axis=1)
        return np.flatnonzero(d2 <= self.radius**2)


@dataclass(frozen=True, kw_only=True)
class Annulus:
    """Centres with ``inner <= |x - centre| <= outer`` (the wall of a hole)."""

    kind: str = spec("annulus", kind="str", choices=("annulus",), doc="The kind of table.")
    centre: tuple = spec(kind="vec2", unit="m", doc="Centre (x, y).")
    inner: float = spec(kind="float", unit="m", lo=0.0, doc="Inner radius.")
    outer: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Outer radius.")

    def select(self, x: np.ndarray) -> np.ndarray:
        """Indices of the points ``x`` (n, 2) [m] inside."""
        d2 = np.sum((x - np.asarray(self.centre)) ** 2, axis=1)
        return np.flatnonzero((d2 >= self.inner**2) & (d2 <= self.outer**2))


@dataclass(frozen=True, kw_only=True)
class Strip:
    """Centres within ``width`` of one side of the bounding box of all centres."""

    kind: str = spec("strip", kind="str", choices=("strip",), doc="The kind of table.")
    side: str = spec(kind="str", choices=("left", "right", "bottom", "top"), doc="Which side.")
    width: float = spec(kind="float", unit="m", lo=0.0, doc="Width from the extreme centre.")

    def select(self, x: np.ndarray) -> np.ndarray:
        """Indices of the points ``x`` (n, 2) [m] inside."""
        if x.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        tol = 1e-9 * max(float(np.ptp(x)), 1e-300)
        c = {"left": (0, 1.0), "right": (0, -1.0), "bottom": (1, 1.0), "top": (1, -1.0)}
        axis, sign = c[self.side]
        v = sign * x[:, axis]
        return np.flatnonzero(v <= v.min() + self.width + tol)


REGIONS = {"box": Box, "circle": Circle, "annulus": Annulus, "strip": Strip}


# --------------------------------------------------------------------------------------------
# sections


@dataclass(frozen=True, kw_only=True)
class SceneInfo:
    """``[scene]``: name and global switches."""

    name: str = spec(kind="str", doc="Name of the scene (written into the results).")
    description: str = spec("", kind="str", doc="Free text.")
    format: int = spec(
        SCENE_FORMAT_VERSION,
        kind="int",
        lo=SCENE_FORMAT_VERSION,
        hi=SCENE_FORMAT_VERSION,
        doc="Scene format version.",
    )
    thickness: float = spec(
        1.0, kind="float", unit="m", lo=0.0, lo_open=True, doc="Out-of-plane thickness."
    )
    seed: int = spec(
        0, kind="int", lo=0, doc="Seed of everything random (packing, grains, joint phases)."
    )
    rotation: bool = spec(True, kind="bool", doc="Integrate particle rotations.")


@dataclass(frozen=True, kw_only=True)
class LatticePacking:
    """``[packing]`` of ``kind = "triangular"`` or ``"square"``: a regular lattice."""

    kind: str = spec(
        "triangular", kind="str", choices=("triangular", "square"), doc="Which lattice."
    )
    radius: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Disk radius.")
    nx: int = spec(kind="int", lo=2, doc="Disks along x.")
    ny: int = spec(kind="int", lo=2, doc="Rows along y.")
    origin: tuple = spec((0.0, 0.0), kind="vec2", unit="m", doc="Centre of the first disk.")
    bond_gap: float = spec(
        1e-6,
        kind="float",
        lo=0.0,
        hi=1.0,
        doc="Relative gap up to which touching disks are bonded (`geometry.find_bonds`).",
    )


@dataclass(frozen=True, kw_only=True)
class RandomPacking:
    """``[packing]`` of ``kind = "random"``: a dense polydisperse packing in a rectangle."""

    kind: str = spec("random", kind="str", choices=("random",), doc="The kind of table.")
    width: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Box width.")
    height: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Box height.")
    radius_min: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Smallest radius.")
    radius_max: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Largest radius.")
    origin: tuple = spec((0.0, 0.0), kind="vec2", unit="m", doc="Lower left corner of the box.")
    bond_gap: float = spec(
        1e-2,
        kind="float",
        lo=0.0,
        hi=1.0,
        doc="Relative bonding gap (default `geometry.RECOMMENDED_BOND_GAP`).",
    )


PACKINGS = {"triangular": LatticePacking, "square": LatticePacking, "random": RandomPacking}


@dataclass(frozen=True, kw_only=True)
class ContinuumMaterial:
    """``[material]`` of ``kind = "continuum"``: macro targets turned into micro parameters.

    Through `solid.triangular_micro_parameters` / `solid.square_micro_parameters`
    (docs/continuum.md); regular lattices only.
    """

    kind: str = spec("continuum", kind="str", choices=("continuum",), doc="The kind of table.")
    young: float = spec(kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Young's modulus E.")
    poisson: float = spec(
        kind="float",
        lo=-1.0,
        hi=1.0 / 3.0,
        lo_open=True,
        doc="Poisson ratio (triangular: <= 1/3 plane stress, <= 1/4 plane strain; square: 0).",
    )
    density: float = spec(
        kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Mass per volume of the rock."
    )
    tensile_strength: float = spec(
        math.inf, kind="float", unit="Pa", lo=0.0, finite=False, doc="inf: unbreakable."
    )
    cohesion: float = spec(
        math.inf, kind="float", unit="Pa", lo=0.0, finite=False, doc="inf: unbreakable."
    )
    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Bond friction."
    )
    reading: str = spec(
        "plane_stress", kind="str", choices=("plane_stress", "plane_strain"), doc="E, nu read as."
    )
    rotational_stiffness_ratio: float = spec(1.0, kind="float", lo=0.0, doc="Kr / Ks.")
    shear_modulus: float | None = spec(
        None,
        kind="float",
        unit="Pa",
        lo=0.0,
        lo_open=True,
        doc="Square lattice only: shear modulus (default isotropic, Ks = Kn).",
    )
    moment_factor: float = spec(0.0, kind="float", lo=0.0, hi=1.0, doc="alpha of the yield law.")
    damping_ratio: float = spec(
        0.0, kind="float", lo=0.0, hi=1.0, doc="Bond viscosity, fraction of critical damping."
    )


@dataclass(frozen=True, kw_only=True)
class MicroMaterial:
    """``[material]`` of ``kind = "micro"``: bond micro parameters (any packing)."""

    kind: str = spec("micro", kind="str", choices=("micro",), doc="The kind of table.")
    normal_stiffness: float = spec(kind="float", unit="N/m", lo=0.0, lo_open=True, doc="Kn.")
    shear_stiffness: float = spec(kind="float", unit="N/m", lo=0.0, doc="Ks.")
    rotational_stiffness: float = spec(0.0, kind="float", unit="N/m", lo=0.0, doc="Kr.")
    density: float = spec(
        kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Particle (solid) density."
    )
    tensile_force: float = spec(
        math.inf, kind="float", unit="N", lo=0.0, finite=False, doc="f_T; inf: unbreakable."
    )
    cohesion_force: float = spec(
        math.inf, kind="float", unit="N", lo=0.0, finite=False, doc="C; inf: unbreakable."
    )
    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Bond friction."
    )
    moment_factor: float = spec(0.0, kind="float", lo=0.0, hi=1.0, doc="alpha of the yield law.")
    damping_ratio: float = spec(
        0.0, kind="float", lo=0.0, hi=1.0, doc="Bond viscosity, fraction of critical damping."
    )


MATERIALS = {"continuum": ContinuumMaterial, "micro": MicroMaterial}


@dataclass(frozen=True, kw_only=True)
class Grains:
    """``[grains]``: macro-particles grown over the bonds (`geometry.grow_grains`)."""

    count: int | None = spec(None, kind="int", lo=1, doc="Number of grain seeds.")
    particles_per_grain: float | None = spec(
        None, kind="float", lo=1.0, doc="Mean disks per grain (instead of count)."
    )
    convexity: float = spec(0.5, kind="float", lo=0.0, hi=1.0, doc="0: rough Eden, 1: Voronoi.")
    inter_grain: str = spec(
        "weak", kind="str", choices=("weak", "none"), doc="Bonds between grains: weak or none."
    )
    inter_grain_strength: float = spec(
        0.1, kind="float", lo=0.0, hi=1.0, doc="Strength of inter-grain bonds, times the bulk."
    )


@dataclass(frozen=True, kw_only=True)
class Joints:
    """``[[joints]]``: a set of parallel joints (`geometry.JointSet`)."""

    spacing: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Joint spacing.")
    dip: float = spec(kind="float", unit="deg", lo=-90.0, hi=90.0, doc="Dip below +x.")
    persistence: float = spec(1.0, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Joint part.")
    offset: float = spec(0.0, kind="float", unit="m", doc="Offset of joint 0 from origin.")
    trace_length: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Piece length (persistence < 1)."
    )
    count: int | None = spec(None, kind="int", lo=1, doc="Number of joints (default: all).")
    origin: tuple = spec((0.0, 0.0), kind="vec2", unit="m", doc="Reference point of the set.")
    phase: float | None = spec(None, kind="float", unit="m", doc="Start of the first piece.")
    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Joint friction."
    )
    aperture: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Hydraulic aperture (fluid)."
    )


@dataclass(frozen=True, kw_only=True)
class Hole:
    """``[[holes]]``: disks whose centre is inside the circle are removed."""

    centre: tuple = spec(kind="vec2", unit="m", doc="Centre (x, y).")
    radius: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Radius.")


@dataclass(frozen=True, kw_only=True)
class BlastholeSpec:
    """``[[blastholes]]``: a charged hole (docs/blasting.md); its disks are removed as a hole's.

    ``length > 0`` makes it a slot, the capsule of ``radius`` around the axis of that length
    at ``angle`` from the vertical: a charge column in a vertical section; ``spacing`` then
    spreads the charge of a row of holes that far apart over the section.
    """

    centre: tuple = spec(kind="vec2", unit="m", doc="Centre (x, y).")
    radius: float = spec(kind="float", unit="m", lo=0.0, lo_open=True, doc="Hole radius.")
    charge_radius: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Charge radius (default: full)."
    )
    delay: float = spec(0.0, kind="float", unit="s", lo=0.0, doc="Firing time.")
    length: float = spec(
        0.0, kind="float", unit="m", lo=0.0, doc="Slot axis length (0: a circle; a section)."
    )
    angle: float = spec(
        0.0, kind="float", unit="deg", lo=-90.0, hi=90.0, doc="Slot axis from the vertical."
    )
    spacing: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Slot: holes' spacing in the row."
    )


@dataclass(frozen=True, kw_only=True)
class Vent:
    """``[[blast.vent]]``: nodes of a region held at the ambient pressure (free surfaces)."""

    region: Any = spec(kind="union", variants=REGIONS, doc="Which nodes.")


EXPLOSIVE_NAMES = ("anfo", "heavy_anfo", "emulsion", "dynamite")


@dataclass(frozen=True, kw_only=True)
class BlastSpec:
    """``[blast]``: explosive, pressure law and gas of the blastholes (`coupling.blast`).

    The pore fluid of a blast scene is the explosion products (`coupling.blast.products_gas`),
    at the ambient pressure in the rock at the start; a blast scene has no ``[fluid]`` table.
    """

    explosive: str = spec(
        "anfo", kind="str", choices=EXPLOSIVE_NAMES, doc="Explosive (docs/blasting.md)."
    )
    law: str = spec(
        "linear",
        kind="str",
        choices=("linear", "two_exponential", "gas"),
        doc="Hole pressure: linear decay, two exponentials, or the expanding products.",
    )
    peak: float | None = spec(
        None, kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Peak (default: explosive's)."
    )
    decay_time: float = spec(
        2e-3, kind="float", unit="s", lo=0.0, lo_open=True, doc="Decay (linear, two_exponential)."
    )
    rise_time: float = spec(
        5e-5, kind="float", unit="s", lo=0.0, lo_open=True, doc="Rise (two_exponential)."
    )
    gas_into_cracks: bool = spec(True, kind="bool", doc="Gas flows into the rock's cracks.")
    gamma: float | None = spec(
        None, kind="float", lo=1.0, hi=5.0 / 3.0, doc="Products' exponent (default explosive's)."
    )
    viscosity: float = spec(
        3e-5, kind="float", unit="Pa s", lo=0.0, lo_open=True, doc="Products' viscosity."
    )
    ambient_pressure: float = spec(
        1e5, kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Ambient and initial pressure."
    )
    permeability: float = spec(0.0, kind="float", unit="m^2", lo=0.0, doc="Intact rock.")
    residual_aperture: float = spec(
        1e-6, kind="float", unit="m", lo=0.0, lo_open=True, doc="Smallest crack aperture."
    )
    coupling_interval: int = spec(1, kind="int", lo=1, doc="Solid steps per exchange.")
    vent: tuple = spec((), kind="tables", cls=Vent, doc="Free surfaces the gas vents through.")


@dataclass(frozen=True, kw_only=True)
class Contacts:
    """``[contacts]``: contact detection and the contact law (`solid.ContactLaw`)."""

    normal_stiffness: float | None = spec(
        None, kind="float", unit="N/m", lo=0.0, lo_open=True, doc="kn (default: the bonds' Kn)."
    )
    shear_stiffness: float | None = spec(
        None, kind="float", unit="N/m", lo=0.0, doc="ks (default: kn / 2)."
    )
    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Coulomb friction."
    )
    restitution: float = spec(
        1.0, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Normal restitution coefficient."
    )
    rolling_stiffness: float = spec(0.0, kind="float", unit="N m/rad", lo=0.0, doc="k_roll.")
    rolling_friction: float = spec(0.0, kind="float", lo=0.0, doc="mu_r.")
    skin: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Verlet skin (default 0.3 r_min)."
    )


@dataclass(frozen=True, kw_only=True)
class WallSpec:
    """``[[walls]]``: a rigid segment (`solid.Wall`); ``remove_at`` makes it a trapdoor."""

    start: tuple = spec(kind="vec2", unit="m", doc="First end point.")
    end: tuple = spec(kind="vec2", unit="m", doc="Second end point.")
    velocity: tuple = spec((0.0, 0.0), kind="vec2", unit="m/s", doc="Translation velocity.")
    remove_at: float = spec(
        math.inf, kind="float", unit="s", lo=0.0, finite=False, doc="Time it vanishes."
    )


@dataclass(frozen=True, kw_only=True)
class Gravity:
    """``[gravity]``."""

    acceleration: tuple = spec(kind="vec2", unit="m/s^2", doc="Gravitational acceleration.")


@dataclass(frozen=True, kw_only=True)
class Damping:
    """``[damping]``: local non-viscous damping (dynamic relaxation)."""

    local: float = spec(kind="float", lo=0.0, hi=1.0, hi_open=True, doc="Coefficient alpha.")
    until: float = spec(
        math.inf,
        kind="float",
        unit="s",
        lo=0.0,
        lo_open=True,
        finite=False,
        doc="Switched off at this time.",
    )


_HOLD_LETTERS = "xyr"


@dataclass(frozen=True, kw_only=True)
class SolidBoundary:
    """``[[boundary]]``: held degrees of freedom and loads on the particles of a region.

    A held velocity or a load is ``vector * scale(t)``, updated every ``run.control_interval``
    steps (piecewise constant in between).
    """

    region: Any = spec(kind="union", variants=REGIONS, doc="Which particles.")
    hold: str | None = spec(
        None, kind="str", doc='Held DOFs: "all" or letters of "xyr" (x, y, rotation).'
    )
    velocity: tuple = spec((0.0, 0.0), kind="vec2", unit="m/s", doc="Velocity of held DOFs.")
    force: tuple | None = spec(
        None, kind="vec2", unit="N", doc="Total load on the region, shared equally."
    )
    scale: Any = spec(
        None, kind="timefn", doc="Time function multiplying velocity and force (default 1)."
    )


@dataclass(frozen=True, kw_only=True)
class Permeability:
    """``[fluid.permeability]`` (`coupling.exchange.PermeabilityLaw`)."""

    matrix: float = spec(kind="float", unit="m^2", lo=0.0, doc="Intact-rock permeability.")
    residual_aperture: float = spec(
        1e-6, kind="float", unit="m", lo=0.0, lo_open=True, doc="Smallest crack aperture."
    )
    max: float | None = spec(
        None, kind="float", unit="m^2", lo=0.0, lo_open=True, doc="Cap (default r_mean^2 / 12)."
    )
    kozeny_carman: bool = spec(False, kind="bool", doc="Scale k by the Kozeny-Carman factor.")
    reference_porosity: float | None = spec(
        None, kind="float", lo=0.0, hi=1.0, lo_open=True, hi_open=True, doc="phi0 (Kozeny)."
    )


@dataclass(frozen=True, kw_only=True)
class FluidBoundary:
    """``[[fluid.boundary]]``: prescribed pressure or inflow on the nodes of a region."""

    region: Any = spec(kind="union", variants=REGIONS, doc="Which nodes.")
    pressure: Any = spec(None, kind="timefn", unit="Pa", doc="Prescribed pressure.")
    inflow: Any = spec(None, kind="timefn", unit="m^3/s", doc="Total inflow (< 0: extraction).")


@dataclass(frozen=True, kw_only=True)
class Remesh:
    """``[fluid.remesh]`` (`coupling.RemeshPolicy`)."""

    min_angle: float = spec(
        5.0, kind="float", unit="deg", lo=0.0, hi=30.0, hi_open=True, doc="Rebuild below."
    )
    max_displacement: float = spec(
        0.5, kind="float", lo=0.0, lo_open=True, doc="Rebuild beyond, times r_min."
    )


@dataclass(frozen=True, kw_only=True)
class FluidSpec:
    """``[fluid]``: the pore fluid (liquid or ideal gas) and its boundary conditions."""

    kind: str = spec(kind="str", choices=("liquid", "gas"), doc="Liquid or ideal gas.")
    bulk_modulus: float | None = spec(
        None, kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Liquid only (default 2.2e9)."
    )
    gamma: float | None = spec(
        None, kind="float", lo=1.0, hi=5.0 / 3.0, doc="Gas only: polytropic exponent (default 1)."
    )
    viscosity: float | None = spec(
        None, kind="float", unit="Pa s", lo=0.0, lo_open=True, doc="Default 1e-3 / 1.8e-5."
    )
    density: float | None = spec(
        None, kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Default 1000 / 1.2."
    )
    reference_pressure: float | None = spec(
        None, kind="float", unit="Pa", doc="Default 0 (liquid) / 1e5 (gas, > 0)."
    )
    initial_pressure: float | None = spec(
        None, kind="float", unit="Pa", doc="Initial pore pressure (default the reference)."
    )
    ambient_pressure: float = spec(0.0, kind="float", unit="Pa", doc="On free boundaries.")
    scheme: str = spec(
        "explicit", kind="str", choices=("explicit", "diagonal", "implicit"), doc="Time scheme."
    )
    theta: float = spec(1.0, kind="float", lo=0.5, hi=1.0, doc="Implicit scheme's theta.")
    coupling_interval: int = spec(1, kind="int", lo=1, doc="Solid steps per exchange.")
    traction: str = spec(
        "full", kind="str", choices=("full", "seed"), doc="Pressure force form (docs/coupling.md)."
    )
    permeability: Any = spec(kind="table", cls=Permeability, doc="Permeability law.")
    remesh: Any = spec(None, kind="table", cls=Remesh, doc="When the mesh is rebuilt.")
    boundary: tuple = spec((), kind="tables", cls=FluidBoundary, doc="Drained and fed nodes.")


#: Fields a frame may hold (``output.fields``).
FRAME_FIELDS = (
    "velocity",
    "spin",
    "radius",
    "grain",
    "bonds",
    "bond_forces",
    "contacts",
    "pressure",
)


@dataclass(frozen=True, kw_only=True)
class Output:
    """``[output]``: frames, histories and checkpoints (docs/results.md)."""

    interval: float | None = spec(
        None, kind="float", unit="s", lo=0.0, lo_open=True, doc="Time between frames."
    )
    every: int | None = spec(None, kind="int", lo=1, doc="Steps between frames (or interval).")
    fields: tuple = spec(
        FRAME_FIELDS,
        kind="strs",
        choices=FRAME_FIELDS,
        doc="Frame contents besides positions and ids.",
    )
    history_every: int = spec(10, kind="int", lo=1, doc="Steps between history rows.")
    energy: bool = spec(True, kind="bool", doc="Track the energy ledger (histories).")
    checkpoint_every: int = spec(10, kind="int", lo=0, doc="Frames between checkpoints.")
    compression: int = spec(1, kind="int", lo=0, hi=9, doc="gzip level of integer data.")
    compress_floats: bool = spec(False, kind="bool", doc="Compress float data too (slower).")


@dataclass(frozen=True, kw_only=True)
class Run:
    """``[run]``: length of the run and the time step."""

    end_time: float | None = spec(
        None, kind="float", unit="s", lo=0.0, lo_open=True, doc="Simulated time."
    )
    steps: int | None = spec(None, kind="int", lo=1, doc="Number of steps (or end_time).")
    safety: float = spec(
        0.9, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Step / stable limit."
    )
    time_step: float | None = spec(
        None, kind="float", unit="s", lo=0.0, lo_open=True, doc="Explicit step (<= the limit)."
    )
    control_interval: int = spec(10, kind="int", lo=1, doc="Steps between boundary updates.")


@dataclass(frozen=True, kw_only=True)
class BlockCaving:
    """``[block_caving]``: loose grains in a box over a trapdoor, with a collector.

    The fields of `coupling.scenes.block_caving.BlockCavingConfig` (docs/block_caving.md) and
    the density factor of the case. This table describes the whole solid scene.
    """

    n_particles: int = spec(8000, kind="int", lo=200, doc="Target number of disks.")
    radius_min: float = spec(5e-3, kind="float", unit="m", lo=0.0, lo_open=True, doc="r_min.")
    radius_max: float = spec(7.5e-3, kind="float", unit="m", lo=0.0, lo_open=True, doc="r_max.")
    aspect: float = spec(1.2, kind="float", lo=0.0, lo_open=True, doc="Fill height / width.")
    particles_per_grain: float = spec(40.0, kind="float", lo=1.0, doc="Mean disks per grain.")
    convexity: float = spec(0.3, kind="float", lo=0.0, hi=1.0, doc="Grain convexity.")
    min_grain_particles: int = spec(6, kind="int", lo=1, doc="Smaller grains are dropped.")
    door_width: float = spec(
        4.5, kind="float", lo=0.0, lo_open=True, doc="Trapdoor, in grain diameters."
    )
    density: float = spec(
        2600.0, kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Disk density (case 1)."
    )
    density_factor: float = spec(
        1.0, kind="float", lo=0.0, lo_open=True, doc="Case: 1 arches, 10 flows."
    )
    contact_stiffness: float = spec(
        2e5, kind="float", unit="N/m", lo=0.0, lo_open=True, doc="kn of contacts and bonds."
    )
    shear_ratio: float = spec(0.5, kind="float", lo=0.0, doc="ks / kn.")
    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Friction angle."
    )
    restitution: float = spec(
        0.3, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Contact restitution."
    )
    bond_damping_ratio: float = spec(0.1, kind="float", lo=0.0, hi=1.0, doc="Bond viscosity.")
    bond_strength: float = spec(
        40.0, kind="float", unit="N", lo=0.0, lo_open=True, doc="Tensile strength = cohesion."
    )
    settle_time: float = spec(
        0.4, kind="float", unit="s", lo=0.0, lo_open=True, doc="Door opens at this time."
    )
    settle_damping: float = spec(
        0.7, kind="float", lo=0.0, hi=1.0, hi_open=True, doc="Local damping while settling."
    )
    flow_time: float = spec(
        2.0, kind="float", unit="s", lo=0.0, lo_open=True, doc="Longest time after opening."
    )
    stop_on_plateau: float = spec(
        0.4,
        kind="float",
        unit="s",
        lo=0.0,
        lo_open=True,
        finite=False,
        doc="Stop after a plateau this long (inf: never).",
    )
    plateau_tolerance: float = spec(
        0.5, kind="float", lo=0.0, lo_open=True, doc="Plateau tolerance, in grain masses."
    )
    sample_interval: float = spec(
        5e-3, kind="float", unit="s", lo=0.0, lo_open=True, doc="Time between samples."
    )
    removal_depth: float = spec(
        1.0, kind="float", lo=0.0, lo_open=True, doc="Collector depth, in grain diameters."
    )
    skin: float = spec(0.5, kind="float", lo=0.0, lo_open=True, doc="Verlet skin, times r_min.")


@dataclass(frozen=True, kw_only=True)
class Scene:
    """A whole scene file. Sections that are ``None`` (or empty) are not in the scene."""

    scene: Any = spec(kind="table", cls=SceneInfo, doc="Name and global switches.")
    packing: Any = spec(None, kind="union", variants=PACKINGS, doc="The disks.")
    material: Any = spec(None, kind="union", variants=MATERIALS, doc="The bonds.")
    grains: Any = spec(None, kind="table", cls=Grains, doc="Macro-particles.")
    joints: tuple = spec((), kind="tables", cls=Joints, doc="Joint sets.")
    holes: tuple = spec((), kind="tables", cls=Hole, doc="Holes and boreholes.")
    blastholes: tuple = spec((), kind="tables", cls=BlastholeSpec, doc="Charged holes.")
    blast: Any = spec(None, kind="table", cls=BlastSpec, doc="Explosive and gas of blastholes.")
    contacts: Any = spec(None, kind="table", cls=Contacts, doc="Contact law.")
    walls: tuple = spec((), kind="tables", cls=WallSpec, doc="Rigid walls and trapdoors.")
    gravity: Any = spec(None, kind="table", cls=Gravity, doc="Gravity.")
    damping: Any = spec(None, kind="table", cls=Damping, doc="Local damping.")
    boundary: tuple = spec((), kind="tables", cls=SolidBoundary, doc="Solid boundary conditions.")
    fluid: Any = spec(None, kind="table", cls=FluidSpec, doc="Pore fluid.")
    block_caving: Any = spec(None, kind="table", cls=BlockCaving, doc="Block-caving scene.")
    output: Any = spec(None, kind="table", cls=Output, doc="Results.")
    run: Any = spec(None, kind="table", cls=Run, doc="Run length and time step.")

    @property
    def name(self) -> str:
        """The scene's name."""
        return self.scene.name


# --------------------------------------------------------------------------------------------
# parsing


def _type_name(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _show(value) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return _toml_float(value)
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def _check_range(path, value, md):
    lo, hi = md["lo"], md["hi"]
    bad = (lo is not None and (value <= lo if md["lo_open"] else value < lo)) or (
        hi is not None and (value >= hi if md["hi_open"] else value > hi)
    )
    if bad:
        unit = f" [{md['unit']}]" if md["unit"] not in ("-", "value") else ""
        raise SceneError(path, f"must be {_range_text(md)}{unit}, got {_show(value)}")


def _float(path, value, md) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(path, f"must be a number, got {_type_name(value)} {_show(value)}")
    v = float(value)
    if math.isnan(v) or (md["finite"] and math.isinf(v)):
        raise SceneError(path, f"must be a finite number, got {_show(v)}")
    _check_range(path, v, md)
    return v


def _int(path, value, md) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SceneError(path, f"must be an integer, got {_type_name(value)} {_show(value)}")
    _check_range(path, value, md)
    return int(value)


def _value(path: str, value, md):
    kind = md["kind"]
    if kind == "float":
        return _float(path, value, md)
    if kind == "int":
        return _int(path, value, md)
    if kind == "bool":
        if not isinstance(value, bool):
            raise SceneError(path, f"must be true or false, got {_type_name(value)} {_show(value)}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise SceneError(path, f"must be a string, got {_type_name(value)} {_show(value)}")
        if md["choices"] and value not in md["choices"]:
            raise SceneError(path, f"must be {_range_text(md)}, got {_show(value)}")
        return value
    if kind in ("vec2", "floats", "strs"):
        if not isinstance(value, list):
            raise SceneError(path, f"must be an array, got {_type_name(value)} {_show(value)}")
        n = 2 if kind == "vec2" else md["length"]
        if n is not None and len(value) != n:
            raise SceneError(path, f"must have {n} entries, got {len(value)}: {_show(value)}")
        if len(value) < md["min_length"]:
            raise SceneError(path, f"must have at least {md['min_length']} entries, got none")
        item_md = dict(md, kind="str" if kind == "strs" else "float")
        return tuple(_value(f"{path}[{k}]", v, item_md) for k, v in enumerate(value))
    if kind == "table":
        if not isinstance(value, dict):
            raise SceneError(path, f"must be a table, got {_type_name(value)} {_show(value)}")
        return _table(path, value, md["cls"])
    if kind == "tables":
        if isinstance(value, dict):
            value = [value]
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise SceneError(path, f"must be an array of tables, got {_show(value)}")
        return tuple(_table(f"{path}[{k}]", v, md["cls"]) for k, v in enumerate(value))
    if kind == "union":
        if not isinstance(value, dict):
            raise SceneError(path, f"must be a table, got {_type_name(value)} {_show(value)}")
        variants = md["variants"]
        if "kind" not in value:
            raise SceneError(f"{path}.kind", f"missing; must be one of {', '.join(variants)}")
        kind_value = value["kind"]
        if kind_value not in variants:
            raise SceneError(
                f"{path}.kind", f"must be one of {', '.join(variants)}, got {_show(kind_value)}"
            )
        return _table(path, value, variants[kind_value], kind_value)
    if kind == "timefn":
        if isinstance(value, int | float) and not isinstance(value, bool):
            return Constant(value=_float(path, value, dict(md, lo=None, hi=None)))
        if not isinstance(value, dict):
            raise SceneError(
                path,
                f"must be a number or a time-function table "
                f"({{kind = {' | '.join(TIME_FUNCTIONS)}, ...}}), got {_show(value)}",
            )
        return _value(path, value, dict(md, kind="union", variants=TIME_FUNCTIONS))
    raise AssertionError(kind)


def kind_of(obj) -> str | None:
    """The ``kind`` of a union table (packing, material, region, time function), or None."""
    return getattr(obj, "kind", None)


def _table(path: str, data: dict, cls, kind: str | None = None):
    fields = {f.name: f for f in dataclasses.fields(cls)}
    prefix = f"{path}." if path else ""
    for key in data:
        if key not in fields:
            what = f"[{path}]" if path else "the top level"
            if kind:
                what += f" (kind {json.dumps(kind)})"
            raise SceneError(
                f"{prefix}{key}",
                f"unknown key in {what}; allowed keys: {', '.join(fields)}",
            )
    values = {}
    for name, f in fields.items():
        if name in data:
            values[name] = _value(f"{prefix}{name}", data[name], f.metadata)
        elif f.default is _REQUIRED:
            raise SceneError(
                f"{prefix}{name}",
                f"missing (required): {f.metadata['doc']} [{f.metadata['unit']}], "
                f"{_range_text(f.metadata)}",
            )
    return cls(**values)


def parse_scene(text: str, source: str | None = None) -> Scene:
    """Parse and validate a scene from TOML ``text`` (``source`` names it in messages).

    Raises
    ------
    SceneError
        With the key path, the value and the allowed range, before any work is done.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("", f"not a valid TOML file: {exc}", source) from None
    try:
        if "scene" not in data:
            raise SceneError("scene", "missing (required): the [scene] table with a name")
        scene = _table("", data, Scene)
        validate(scene)
    except SceneError as exc:
        if source and exc.source is None:
            raise SceneError(exc.key, exc.reason, source) from None
        raise
    return scene


def load_scene(path: str) -> Scene:
    """Read and validate the scene file at ``path`` (see `parse_scene`)."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise SceneError("", f"cannot read the scene file: {exc.strerror}", str(path)) from None
    except UnicodeDecodeError:
        raise SceneError("", "not a UTF-8 text file", str(path)) from None
    return parse_scene(text, str(path))


# --------------------------------------------------------------------------------------------
# cross-field validation


def packing_domain(packing) -> tuple[float, float, float, float]:
    """Bounding rectangle ``(xmin, xmax, ymin, ymax)`` [m] of the disks of a packing section."""
    ox, oy = packing.origin
    if isinstance(packing, RandomPacking):
        return ox, ox + packing.width, oy, oy + packing.height
    r = packing.radius
    if kind_of(packing) == "square":
        w, h = 2 * r * (packing.nx - 1), 2 * r * (packing.ny - 1)
    else:
        w, h = 2 * r * (packing.nx - 1) + r, math.sqrt(3.0) * r * (packing.ny - 1)
    return ox - r, ox + w + r, oy - r, oy + h + r


def lattice_centres(packing) -> np.ndarray | None:
    """Disk centres of a lattice packing section (cheap), or None for a random packing."""
    from particle_lattice import geometry

    if isinstance(packing, RandomPacking):
        return None
    make = geometry.square_lattice if kind_of(packing) == "square" else geometry.triangular_lattice
    return make(packing.nx, packing.ny, packing.radius, origin=packing.origin).position


def _region_hits_rectangle(region, rect, margin: float) -> bool:
    xmin, xmax, ymin, ymax = rect[0] - margin, rect[1] + margin, rect[2] - margin, rect[3] + margin
    if isinstance(region, Box):
        return (
            region.xmin <= xmax
            and region.xmax >= xmin
            and (region.ymin <= ymax and region.ymax >= ymin)
        )
    if isinstance(region, Circle | Annulus):
        cx, cy = region.centre
        r = region.radius if isinstance(region, Circle) else region.outer
        dx = max(xmin - cx, 0.0, cx - xmax)
        dy = max(ymin - cy, 0.0, cy - ymax)
        if dx * dx + dy * dy > r * r:
            return False
        if isinstance(region, Annulus):  # the whole rectangle inside the inner circle
            far = max((px - cx) ** 2 + (py - cy) ** 2 for px in (xmin, xmax) for py in (ymin, ymax))
            return far >= region.inner**2
        return True
    return True  # strips always select the extreme row


def all_holes(scene: Scene) -> list:
    """``(path, hole)`` of every hole and blasthole (both remove the disks inside)."""
    return [(f"holes[{k}]", h) for k, h in enumerate(scene.holes)] + [
        (f"blastholes[{k}]", h) for k, h in enumerate(scene.blastholes)
    ]


def remaining_centres(scene: Scene) -> np.ndarray | None:
    """Centres left after the holes, for lattice packings (None for random packings)."""
    x = lattice_centres(scene.packing)
    if x is None:
        return None
    keep = np.ones(x.shape[0], dtype=bool)
    for _, h in all_holes(scene):
        limit = h.radius * (1.0 - 1e-9)
        if _hole_length(h) > 0.0:
            a, b = _hole_axis(h)
            keep &= geometry.distance_to_segment(x, a, b) >= limit
        else:
            keep &= np.sum((x - np.asarray(h.centre)) ** 2, axis=1) >= limit * limit
    return x[keep]


def _hole_length(h) -> float:
    """Axis length of a hole [m]: a blasthole's ``length`` (0 for a circle and ``[[holes]]``)."""
    return float(getattr(h, "length", 0.0))


def _hole_axis(h) -> tuple:
    """End points of a hole's axis [m] (the centre twice for a circle)."""
    return geometry.capsule_axis(h.centre, _hole_length(h), float(getattr(h, "angle", 0.0)))


def _segments_distance(a, b, c, d) -> float:
    """Shortest distance [m] between the segments ``a``-``b`` and ``c``-``d`` in the plane."""
    a, b, c, d = (np.asarray(v, dtype=float) for v in (a, b, c, d))

    def cross(o, p, q):
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    d1, d2 = cross(c, d, a), cross(c, d, b)
    d3, d4 = cross(a, b, c), cross(a, b, d)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return 0.0  # they cross
    pts = np.array([a, b])
    dist = geometry.distance_to_segment(pts, c, d).min()
    dist = min(dist, geometry.distance_to_segment(np.array([c, d]), a, b).min())
    return float(dist)


def check_region(path: str, region, centres: np.ndarray | None, rect, margin) -> None:
    """Refuse a region that selects no particle (exactly for known centres, else geometrically)."""
    if centres is not None:
        if region.select(centres).size == 0:
            raise SceneError(path, f"selects no particle: {_describe(region)}")
    elif not _region_hits_rectangle(region, rect, margin):
        raise SceneError(
            path,
            f"selects no particle: {_describe(region)} lies outside the packing "
            f"[{_num(rect[0])}, {_num(rect[1])}] x [{_num(rect[2])}, {_num(rect[3])}] m",
        )


def _describe(obj) -> str:
    d = _as_dict(obj)
    return _show(d)


def validate(scene: Scene) -> None:
    """Checks across fields (the per-field ranges are checked while parsing)."""
    bc = scene.block_caving
    if bc is not None:
        for name in ("packing", "material", "grains", "contacts", "gravity", "damping"):
            if getattr(scene, name) is not None:
                raise SceneError(
                    name,
                    "not allowed with [block_caving], which describes the whole granular scene "
                    "(packing, grains, bonds, contacts, box, gravity, settling)",
                )
        for name in ("joints", "holes", "blastholes", "walls", "boundary"):
            if getattr(scene, name):
                raise SceneError(name, "not allowed with [block_caving]")
        if scene.fluid is not None:
            raise SceneError("fluid", "not allowed with [block_caving] (a dry granular scene)")
        if bc.radius_max < bc.radius_min or bc.radius_max > 3 * bc.radius_min:
            raise SceneError(
                "block_caving.radius_max",
                f"must be in [radius_min, 3 radius_min] = [{_num(bc.radius_min)}, "
                f"{_num(3 * bc.radius_min)}] [m], got {_num(bc.radius_max)}",
            )
        if scene.run is not None and (scene.run.end_time is not None or scene.run.steps):
            raise SceneError(
                "run.end_time" if scene.run.end_time is not None else "run.steps",
                "not allowed with [block_caving]: the run lasts settle_time + flow_time "
                "(or stops on the plateau)",
            )
        if scene.run is not None and scene.run.time_step is not None:
            raise SceneError("run.time_step", "not allowed with [block_caving]")
        _validate_output(scene)
        return

    if scene.packing is None:
        raise SceneError("packing", "missing (required): the [packing] table (or [block_caving])")
    if scene.material is None:
        raise SceneError("material", "missing (required): the [material] table")
    pk, mat = scene.packing, scene.material
    pkind = kind_of(pk)
    if isinstance(pk, RandomPacking):
        if pk.radius_max < pk.radius_min:
            raise SceneError(
                "packing.radius_max",
                f"must be >= radius_min = {_num(pk.radius_min)} [m], got {_num(pk.radius_max)}",
            )
        if pk.radius_max > 3.0 * pk.radius_min:
            raise SceneError(
                "packing.radius_max",
                f"must be <= 3 radius_min = {_num(3 * pk.radius_min)} [m], "
                f"got {_num(pk.radius_max)}",
            )
        for name in ("width", "height"):
            if getattr(pk, name) < 4.0 * pk.radius_max:
                raise SceneError(
                    f"packing.{name}",
                    f"must be >= 4 radius_max = {_num(4 * pk.radius_max)} [m], "
                    f"got {_num(getattr(pk, name))}",
                )
        if isinstance(mat, ContinuumMaterial):
            raise SceneError(
                "material.kind",
                'must be "micro" for a random packing: the continuum relations hold for '
                "regular lattices only (docs/continuum.md)",
            )
    if isinstance(mat, ContinuumMaterial):
        if pkind == "square":
            if mat.poisson != 0.0:
                raise SceneError(
                    "material.poisson",
                    f"must be 0 on the square lattice (its Poisson ratio is 0), "
                    f"got {_num(mat.poisson)}",
                )
        else:
            if mat.shear_modulus is not None:
                raise SceneError("material.shear_modulus", "only for the square lattice")
            if mat.reading == "plane_strain" and mat.poisson > 0.25:
                raise SceneError(
                    "material.poisson",
                    f"must be in (-1, 1/4] on the triangular lattice read in plane strain, "
                    f"got {_num(mat.poisson)}",
                )

    rect = packing_domain(pk)
    r_max = pk.radius if isinstance(pk, LatticePacking) else pk.radius_max
    holes = all_holes(scene)
    for k, (path, h) in enumerate(holes):
        cx, cy = h.centre
        ha, hb = _hole_axis(h)
        lo_x, hi_x = min(ha[0], hb[0]) - h.radius, max(ha[0], hb[0]) + h.radius
        lo_y, hi_y = min(ha[1], hb[1]) - h.radius, max(ha[1], hb[1]) + h.radius
        if not (lo_x < rect[1] and hi_x > rect[0]) or not (lo_y < rect[3] and hi_y > rect[2]):
            raise SceneError(
                f"{path}.centre",
                f"the hole {_describe(h)} lies outside the packing [{_num(rect[0])}, "
                f"{_num(rect[1])}] x [{_num(rect[2])}, {_num(rect[3])}] m: it removes nothing",
            )
        for q in range(k):
            opath, o = holes[q]
            if _hole_length(h) == 0.0 and _hole_length(o) == 0.0:
                dist = math.hypot(cx - o.centre[0], cy - o.centre[1])
                what = "centres"
            else:
                dist = _segments_distance(ha, hb, *_hole_axis(o))
                what = "axes"
            if dist < h.radius + o.radius:
                raise SceneError(
                    path,
                    f"overlaps {opath}: {what} {dist:.6g} m apart, radii add up to "
                    f"{h.radius + o.radius:.6g} m (holes must not overlap)",
                )
    for k, h in enumerate(scene.blastholes):
        if h.spacing is not None and (h.length == 0.0 or h.spacing <= 2.0 * h.radius):
            raise SceneError(
                f"blastholes[{k}].spacing",
                f"needs a slot (length > 0) and must exceed the hole diameter "
                f"{_num(2.0 * h.radius)} [m], got {_num(h.spacing)} with length {_num(h.length)}",
            )
        if h.charge_radius is not None and h.charge_radius > h.radius:
            raise SceneError(
                f"blastholes[{k}].charge_radius",
                f"must be <= the hole radius {_num(h.radius)} [m], got {_num(h.charge_radius)}",
            )
    if scene.blast is not None and not scene.blastholes:
        raise SceneError("blast", "needs at least one [[blastholes]] table")
    if scene.blastholes and scene.fluid is not None:
        raise SceneError(
            "fluid",
            "not allowed with [[blastholes]]: the pore fluid of a blast is the explosion "
            "products, described by [blast]",
        )
    if scene.blast is not None and scene.blast.law == "two_exponential":
        if scene.blast.rise_time >= scene.blast.decay_time:
            raise SceneError(
                "blast.rise_time",
                f"must be < decay_time = {_num(scene.blast.decay_time)} [s], "
                f"got {_num(scene.blast.rise_time)}",
            )
    centres = remaining_centres(scene)
    if centres is not None:
        if holes and centres.shape[0] == lattice_centres(pk).shape[0]:
            raise SceneError(
                holes[0][0].split("[")[0], "remove no particle (every hole misses every centre)"
            )
        if centres.shape[0] < 2:
            raise SceneError("holes", "leave fewer than two particles")
        if scene.grains is not None and scene.grains.count is not None:
            if scene.grains.count > centres.shape[0]:
                raise SceneError(
                    "grains.count",
                    f"must be <= the number of particles {centres.shape[0]}, "
                    f"got {scene.grains.count}",
                )

    g = scene.grains
    if g is not None and (g.count is None) == (g.particles_per_grain is None):
        raise SceneError("grains", "give exactly one of count and particles_per_grain")

    for k, j in enumerate(scene.joints):
        if j.persistence < 1.0 and j.trace_length is None:
            raise SceneError(f"joints[{k}].trace_length", "required when persistence < 1")
        if j.phase is not None and j.persistence == 1.0:
            raise SceneError(f"joints[{k}].phase", "only used when persistence < 1")

    for k, w in enumerate(scene.walls):
        if w.start == w.end:
            raise SceneError(f"walls[{k}].end", f"must differ from start {_show(list(w.start))}")
    if scene.walls and scene.contacts is None:
        raise SceneError("walls", "need a [contacts] table (walls act through the contact law)")

    for k, b in enumerate(scene.boundary):
        path = f"boundary[{k}]"
        if b.hold is not None and b.hold != "all":
            if not b.hold or any(c not in _HOLD_LETTERS for c in b.hold):
                raise SceneError(
                    f"{path}.hold",
                    f'must be "all" or letters of "xyr", got {_show(b.hold)}',
                )
            if len(set(b.hold)) != len(b.hold):
                raise SceneError(f"{path}.hold", f"repeats a letter: {_show(b.hold)}")
        if b.hold is None and b.force is None:
            raise SceneError(path, "must hold DOFs (hold) or apply a load (force), or both")
        if b.hold is None and b.velocity != (0.0, 0.0):
            raise SceneError(f"{path}.velocity", "needs hold (the velocity of the held DOFs)")
        _check_timefn(f"{path}.scale", b.scale)
        check_region(f"{path}.region", b.region, centres, rect, r_max)

    fl = scene.fluid
    if fl is not None:
        if fl.kind == "liquid" and fl.gamma is not None:
            raise SceneError("fluid.gamma", 'only for kind = "gas"')
        if fl.kind == "gas":
            if fl.bulk_modulus is not None:
                raise SceneError(
                    "fluid.bulk_modulus", 'only for kind = "liquid" (a gas has B = gamma p)'
                )
            if fl.reference_pressure is not None and fl.reference_pressure <= 0:
                raise SceneError(
                    "fluid.reference_pressure",
                    f'must be > 0 [Pa] for kind = "gas", got {_num(fl.reference_pressure)}',
                )
            if fl.initial_pressure is not None and fl.initial_pressure <= 0:
                raise SceneError(
                    "fluid.initial_pressure",
                    f'must be > 0 [Pa] for kind = "gas", got {_num(fl.initial_pressure)}',
                )
        if fl.theta != 1.0 and fl.scheme != "implicit":
            raise SceneError("fluid.theta", 'only for scheme = "implicit"')
        perm = fl.permeability
        if perm.kozeny_carman and perm.reference_porosity is None:
            raise SceneError(
                "fluid.permeability.reference_porosity", "required when kozeny_carman = true"
            )
        for k, b in enumerate(fl.boundary):
            path = f"fluid.boundary[{k}]"
            if (b.pressure is None) == (b.inflow is None):
                raise SceneError(path, "give exactly one of pressure and inflow")
            _check_timefn(f"{path}.pressure", b.pressure)
            _check_timefn(f"{path}.inflow", b.inflow)
            check_region(f"{path}.region", b.region, centres, rect, r_max)

    run = scene.run
    if run is None:
        raise SceneError("run", "missing (required): the [run] table with end_time or steps")
    if (run.end_time is None) == (run.steps is None):
        raise SceneError("run", "give exactly one of end_time and steps")
    if run.time_step is not None and run.safety != 0.9:
        raise SceneError("run.safety", "give either time_step or safety, not both")
    if scene.damping is not None and scene.damping.local == 0.0 and scene.damping.until < math.inf:
        raise SceneError("damping.until", "is meaningless with local = 0")
    _validate_output(scene)


def _validate_output(scene: Scene) -> None:
    out = scene.output
    if out is None:
        return
    if out.interval is not None and out.every is not None:
        raise SceneError("output", "give at most one of interval and every")
    if len(set(out.fields)) != len(out.fields):
        raise SceneError("output.fields", f"repeats a field: {_show(list(out.fields))}")
    if scene.fluid is None and "pressure" in out.fields and out.fields != FRAME_FIELDS:
        raise SceneError("output.fields", '"pressure" needs a [fluid] table')
    if "bond_forces" in out.fields and "bonds" not in out.fields:
        raise SceneError("output.fields", '"bond_forces" needs "bonds" (the bond pairs)')


def _check_timefn(path: str, fn) -> None:
    if isinstance(fn, Table):
        if len(fn.times) != len(fn.values):
            raise SceneError(
                f"{path}.values",
                f"must have as many entries as times ({len(fn.times)}), got {len(fn.values)}",
            )
        if any(b <= a for a, b in zip(fn.times, fn.times[1:], strict=False)):
            raise SceneError(
                f"{path}.times", f"must be strictly increasing, got {_show(list(fn.times))}"
            )


# --------------------------------------------------------------------------------------------
# writing


def _toml_float(v: float) -> str:
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return repr(float(v))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return _toml_float(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} to TOML")


def _as_dict(obj, keep_defaults: bool = False) -> dict:
    """The non-default fields of a section (with ``kind`` first for union tables)."""
    out: dict = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        keep = keep_defaults or f.name == "kind" or f.default is _REQUIRED
        if not keep and v == f.default:
            continue
        if v is None:
            continue
        out[f.name] = v
    return out


def _inline(v):
    if isinstance(v, Constant):
        return v.value
    if dataclasses.is_dataclass(v):
        return {k: _inline(x) for k, x in _as_dict(v).items()}
    if isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
        return [_inline(x) for x in v]
    return v


def _write_table(lines: list, header: str, obj, array: bool = False) -> None:
    kinds = {f.name: f.metadata["kind"] for f in dataclasses.fields(obj)}
    scalars, subs = {}, []
    for key, v in _as_dict(obj).items():
        if kinds[key] in ("table", "tables"):
            subs.append((key, v, kinds[key] == "tables"))
        else:
            scalars[key] = _inline(v)
    lines.append(f"[[{header}]]" if array else f"[{header}]")
    for key, v in scalars.items():
        lines.append(f"{key} = {_toml_value(v)}")
    lines.append("")
    for key, v, is_array in subs:
        for item in v if is_array else (v,):
            _write_table(lines, f"{header}.{key}", item, array=is_array)


def scene_to_toml(scene: Scene) -> str:
    """The scene as a TOML file that `parse_scene` reads back to an equal `Scene`.

    Only values that differ from their default are written.
    """
    lines = [f"# particle-lattice scene, format {SCENE_FORMAT_VERSION} (docs/scenes.md)", ""]
    for f in dataclasses.fields(scene):
        v = getattr(scene, f.name)
        if v is None or v == ():
            continue
        if f.metadata["kind"] == "tables":
            for item in v:
                _write_table(lines, f.name, item, array=True)
        else:
            _write_table(lines, f.name, v)
    return "\n".join(lines).rstrip() + "\n"


# --------------------------------------------------------------------------------------------
# reference documentation


def _default_text(f) -> str:
    if f.default is _REQUIRED:
        return "required"
    v = f.default
    if v is None:
        return "none"
    if v == ():
        return "none"
    if dataclasses.is_dataclass(v):
        return "table"
    if isinstance(v, tuple):
        return _toml_value(v)
    return _toml_value(v)


def _section_rows(cls) -> list[str]:
    rows = ["| key | kind | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        md = f.metadata
        kind = md["kind"]
        if kind == "union":
            kind = "table: kind = " + " / ".join(md["variants"])
        elif kind == "timefn":
            kind = "number or time function"
        elif kind in ("table", "tables"):
            kind = f"{'array of ' if kind == 'tables' else ''}table"
        unit = md["unit"] if md["unit"] not in ("-", "value") else ""
        allowed = _range_text(md) if md["kind"] not in ("table", "tables", "union") else ""
        if md["kind"] in ("str", "strs") and not md["choices"]:
            allowed = ""
        if md["kind"] == "float" and not md["finite"]:
            allowed += " (inf allowed)"
        rows.append(
            f"| `{f.name}` | {kind} | {unit} | `{_default_text(f)}` | {allowed} | {md['doc']} |"
        )
    return rows


_REFERENCE_SECTIONS = [
    ("[scene]", SceneInfo),
    ('[packing] kind = "triangular" or "square"', LatticePacking),
    ('[packing] kind = "random"', RandomPacking),
    ('[material] kind = "continuum"', ContinuumMaterial),
    ('[material] kind = "micro"', MicroMaterial),
    ("[grains]", Grains),
    ("[[joints]]", Joints),
    ("[[holes]]", Hole),
    ("[[blastholes]]", BlastholeSpec),
    ("[blast]", BlastSpec),
    ("[[blast.vent]]", Vent),
    ("[contacts]", Contacts),
    ("[[walls]]", WallSpec),
    ("[gravity]", Gravity),
    ("[damping]", Damping),
    ("[[boundary]]", SolidBoundary),
    ("[fluid]", FluidSpec),
    ("[fluid.permeability]", Permeability),
    ("[[fluid.boundary]]", FluidBoundary),
    ("[fluid.remesh]", Remesh),
    ("[output]", Output),
    ("[run]", Run),
    ("[block_caving]", BlockCaving),
    ('region kind = "box"', Box),
    ('region kind = "circle"', Circle),
    ('region kind = "annulus"', Annulus),
    ('region kind = "strip"', Strip),
    ('time function kind = "constant"', Constant),
    ('time function kind = "ramp"', Ramp),
    ('time function kind = "table"', Table),
    ('time function kind = "borehole"', Borehole),
]


def reference_markdown() -> str:
    """The field reference of docs/scenes.md, generated from the declarations."""
    out = []
    for title, cls in _REFERENCE_SECTIONS:
        out.append(f"### `{title}`")
        out.append("")
        out.append((cls.__doc__ or "").strip().splitlines()[0])
        out.append("")
        out.extend(_section_rows(cls))
        out.append("")
    return "\n".join(out).rstrip() + "\n"
