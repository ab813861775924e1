"""Explosive loading of blastholes through the fluid boundary (docs/blasting.md).

A blasthole is a hole in the packing (its disks removed, `geometry.remove_in_circles`; in a
vertical section a slot along the charge column, `geometry.remove_in_capsules`). Its wall
particles are the nodes of the fluid mesh's boundary loop around the hole's centre, and they feel
the hole's pressure the way every fluid boundary does (`coupling.exchange.pressure_forces`:
``-t P L n`` on each boundary face), never as hand-made forces:

- with ``gas_into_cracks`` (the default) the wall nodes carry a prescribed pressure
  (`fluid.PressureBC`): the gas enters the rock through every side whose permeability a broken
  bond has raised, and pushes on the crack faces as it goes;
- without it, the pressure acts on the wall faces only (`coupling.FacePressure`), so the stress
  wave and the gas pressurisation can be studied apart.

The hole's pressure follows a law (each a small frozen dataclass, times from the hole's firing):

- `LinearDecay`: instant rise to the peak, linear decay (the default);
- `TwoExponential`: ``P (e^{-t/t_d} - e^{-t/t_r})``, normalised to the peak;
- `ExplosionGas`: the detonation products, mass ``rho_e V_charge``, expand polytropically
  (``p = p_b (rho / rho_e)^gamma``) into the hole and, through the fluid, into the cracks
  connected to it; the mass that flows into the rock leaves the hole, and the pressure falls as
  the hole and the cracks open. The pore fluid is then the same gas (`products_gas`).

Peak pressure from the explosive: the borehole pressure ``rho_e VOD^2 / 8`` (half the
Chapman-Jouguet pressure), reduced for a charge smaller than the hole by the volume-ratio law
``p = p_b (V_charge / V_hole)^gamma`` (`Explosive.hole_pressure`). Holes fire at their own
``delay``; before, a hole is an open hole at the ambient pressure.

Units SI: [m], [s], [Pa], [kg], [kg/m^3], [m/s]. Pressures positive in compression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from particle_lattice import fluid as fl
from particle_lattice import geometry

__all__ = [
    "EXPLOSIVES",
    "Blast",
    "Blasthole",
    "BurdenMotion",
    "ExplosionGas",
    "Explosive",
    "HoleDamage",
    "LinearDecay",
    "TwoExponential",
    "burden_motion",
    "crushed_zone_radius_kanchibotla",
    "damage_history",
    "hole_damage",
    "hole_wall_loop",
    "products_gas",
]


def _positive(owner, name, value, unit, lo=0.0, hi=math.inf):
    if not (np.isfinite(value) and lo < value < hi):
        rng = f"({lo:g}, {hi:g})" if math.isfinite(hi) else f"> {lo:g}"
        raise ValueError(f"{owner}.{name} must be a finite number {rng} {unit}, got {value!r}")


@dataclass(frozen=True)
class Explosive:
    """An explosive: density, detonation velocity and the expansion of its products.

    Parameters
    ----------
    name : str
    density : float
        Charge density ``rho_e`` [kg/m^3], in (100, 2500).
    detonation_velocity : float
        VOD [m/s], in (500, 10000).
    gamma : float
        Polytropic exponent of the products in their expansion in the hole and the cracks [-],
        in [1, 5/3] (about 1.2-1.5 below a few hundred MPa; docs/blasting.md).
    relative_weight_strength : float
        RWS [%] (ANFO = 100), for fragmentation predictions (Kuz-Ram).
    """

    name: str
    density: float
    detonation_velocity: float
    gamma: float = 1.3
    relative_weight_strength: float = 100.0

    def __post_init__(self):
        _positive("Explosive", "density", self.density, "[kg/m^3]", 100.0, 2500.0)
        _positive("Explosive", "detonation_velocity", self.detonation_velocity, "[m/s]", 500, 1e4)
        if not (np.isfinite(self.gamma) and 1.0 <= self.gamma <= 5.0 / 3.0):
            raise ValueError(f"Explosive.gamma must be in [1, 5/3], got {self.gamma!r}")
        _positive("Explosive", "relative_weight_strength", self.relative_weight_strength, "[%]")

    @property
    def borehole_pressure(self) -> float:
        """``rho_e VOD^2 / 8`` [Pa]: the pressure of a fully coupled charge."""
        return self.density * self.detonation_velocity**2 / 8.0

    def hole_pressure(self, charge_radius: float | None, hole_radius: float) -> float:
        """Peak pressure in a hole of ``hole_radius`` holding a charge of ``charge_radius`` [Pa].

        ``p_b (V_charge / V_hole)^gamma`` with the volumes per unit length of the two
        cylinders (``(r_c / r_h)^2``); a fully coupled charge (``None`` or ``r_c >= r_h``)
        gives the borehole pressure.
        """
        _positive("Explosive", "hole_radius", hole_radius, "[m]")
        if charge_radius is None or charge_radius >= hole_radius:
            return self.borehole_pressure
        _positive("Explosive", "charge_radius", charge_radius, "[m]")
        return self.borehole_pressure * (charge_radius / hole_radius) ** (2.0 * self.gamma)


#: Typical explosives (docs/blasting.md gives the ranges and sources).
EXPLOSIVES = {
    "anfo": Explosive("ANFO", 800.0, 4000.0, gamma=1.3, relative_weight_strength=100.0),
    "heavy_anfo": Explosive(
        "heavy ANFO", 1250.0, 4500.0, gamma=1.3, relative_weight_strength=110.0
    ),
    "emulsion": Explosive("emulsion", 1150.0, 5000.0, gamma=1.3, relative_weight_strength=85.0),
    "dynamite": Explosive("dynamite", 1400.0, 5500.0, gamma=1.3, relative_weight_strength=130.0),
}


def products_gas(explosive: Explosive, viscosity: float = 3.0e-5) -> fl.IdealGas:
    """The detonation products as the pore fluid's ideal gas.

    ``rho(p) = rho_e (p / p_b)^(1/gamma)``: at the charge density the pressure is the borehole
    pressure, the expansion is polytropic with the explosive's ``gamma``. ``viscosity`` [Pa s]
    of the hot products (about 3e-5: docs/blasting.md).
    """
    return fl.IdealGas(
        viscosity=viscosity,
        gamma=explosive.gamma,
        density=explosive.density,
        reference_pressure=explosive.borehole_pressure,
    )


# ---------------------------------------------------------------------------------------------
# pressure-time laws (times from the firing of the hole)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinearDecay:
    """Instant rise to ``peak`` [Pa], linear decay to the ambient over ``decay_time`` [s].

    ``peak = None`` takes the explosive's hole pressure (`Explosive.hole_pressure`);
    ``decay_time = inf`` holds the peak (a pressurised hole, e.g. the static Lamé check).
    """

    decay_time: float
    peak: float | None = None

    def __post_init__(self):
        if self.decay_time != math.inf:
            _positive("LinearDecay", "decay_time", self.decay_time, "[s]")
        if self.peak is not None:
            _positive("LinearDecay", "peak", self.peak, "[Pa]")

    def shape(self, t: float) -> float:
        """Fraction of the peak above the ambient at ``t`` [s] after firing, in [0, 1]."""
        if t < 0 or t >= self.decay_time:
            return 0.0
        if self.decay_time == math.inf:
            return 1.0
        return 1.0 - t / self.decay_time


@dataclass(frozen=True)
class TwoExponential:
    """``e^{-t/decay_time} - e^{-t/rise_time}``, scaled so that its maximum is the peak.

    Parameters
    ----------
    decay_time, rise_time : float
        [s], ``rise_time < decay_time``.
    peak : float or None
        [Pa] (None: the explosive's hole pressure).
    """

    decay_time: float
    rise_time: float
    peak: float | None = None

    def __post_init__(self):
        _positive("TwoExponential", "decay_time", self.decay_time, "[s]")
        _positive("TwoExponential", "rise_time", self.rise_time, "[s]", 0.0, self.decay_time)
        if self.peak is not None:
            _positive("TwoExponential", "peak", self.peak, "[Pa]")

    @property
    def peak_time(self) -> float:
        """Time of the maximum after firing [s]."""
        a, b = 1.0 / self.decay_time, 1.0 / self.rise_time
        return math.log(b / a) / (b - a)

    def shape(self, t: float) -> float:
        """Fraction of the peak at ``t`` [s] after firing."""
        if t < 0:
            return 0.0
        f = lambda s: math.exp(-s / self.decay_time) - math.exp(-s / self.rise_time)  # noqa: E731
        return f(t) / f(self.peak_time)


@dataclass(frozen=True)
class ExplosionGas:
    """The detonation products expanding into the hole and the cracks connected to it.

    At firing the hole receives the charge's products, mass ``rho_e pi r_c^2 t``; the hole's
    pressure is that of the products' gas (`products_gas`) at their density in the hole's void
    (its wall polygon less the wall disks' parts inside). With ``Blast.gas_into_cracks`` the
    products are fluid of the flow and leave the hole through the cracks (`HoleState`);
    without, the hole is a closed adiabatic volume (never below the ambient pressure).
    """


LAWS = (LinearDecay, TwoExponential, ExplosionGas)


@dataclass(frozen=True)
class Blasthole:
    """A charged hole.

    Parameters
    ----------
    centre : (float, float)
        [m]; the packing has no disk centre within ``radius`` of it.
    radius : float
        Hole radius [m], > 0.
    law : LinearDecay, TwoExponential or ExplosionGas
    explosive : Explosive
        (default ANFO).
    charge_radius : float or None
        [m]; None: fully coupled (the charge fills the hole).
    delay : float
        Firing time [s], >= 0.
    length : float
        Length [m] of the hole's axis in the plane, >= 0. 0 (the default): the hole is the
        circle of ``radius`` around ``centre`` (a plan view: an infinitely long cylinder).
        > 0: the hole is a slot, the capsule of ``radius`` around the segment of ``length``
        centred at ``centre`` (a vertical section along the charge column:
        `geometry.remove_in_capsules`), ``length + 2 radius`` long in all. The stemming above
        the charge is rock: the slot stops below the collar.
    angle : float
        Angle of the axis from the vertical [degrees], in [-90, 90] (positive towards +x);
        used only for a slot.
    spacing : float or None
        For a slot only: the spacing [m] of the real holes along their row, across the section
        (> the hole diameter). None: the slot is a continuous planar charge across the
        section's thickness. Given: the slot carries the row's charge spread along the row
        (see below).

    Charge in a section. Without ``spacing`` the charge fills the slot's width ``2 r_c``
    (``r_c`` the charge radius) along the whole axis, end caps included: area
    ``2 r_c L + pi r_c^2`` (`charge_area`), and the wall pressure of the prescribed laws is
    the real (cylindrical) hole's, `Explosive.hole_pressure` (the decoupling law of the 3D
    cylinders, ``(r_c / r_h)^2`` volume ratio). Such a slot is a wall of explosive: at
    gigapascals a plane wave crushes everything within the charge length (docs/blasting.md).
    With ``spacing = S`` the slot stands for a row of holes ``S`` apart:

    - the prescribed laws' wall pressure is the hole's times ``2 r_h / S``: the same wall force
      (and impulse) per metre of the row as the row of cylinders, ``P 2 r_h`` per hole each
      ``S``;
    - `ExplosionGas` puts the real charge per metre of the row into the slot: area
      ``pi r_c^2 (L + 2 r_c) / S`` (a column ``L + 2 r_c`` long, ``pi r_c^2`` in
      cross-section: for a full charge the slot's whole length), expanding polytropically in
      the slot's void.

    The stemming above the charge is rock in both cases: the slot stops below the collar.
    """

    centre: tuple
    radius: float
    law: object = field(default_factory=lambda: LinearDecay(decay_time=2e-3))
    explosive: Explosive = field(default_factory=lambda: EXPLOSIVES["anfo"])
    charge_radius: float | None = None
    delay: float = 0.0
    length: float = 0.0
    angle: float = 0.0
    spacing: float | None = None

    def __post_init__(self):
        c = np.asarray(self.centre, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(
                f"Blasthole.centre must be two finite numbers [m], got {self.centre!r}"
            )
        object.__setattr__(self, "centre", (float(c[0]), float(c[1])))
        _positive("Blasthole", "radius", self.radius, "[m]")
        if not isinstance(self.law, LAWS):
            raise ValueError(
                f"Blasthole.law must be a LinearDecay, TwoExponential or ExplosionGas, "
                f"got {self.law!r}"
            )
        if not isinstance(self.explosive, Explosive):
            raise ValueError(f"Blasthole.explosive must be an Explosive, got {self.explosive!r}")
        if self.charge_radius is not None:
            _positive(
                "Blasthole",
                "charge_radius",
                self.charge_radius,
                "[m]",
                0.0,
                self.radius * (1 + 1e-12),
            )
        if not (np.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"Blasthole.delay must be a finite time >= 0 [s], got {self.delay!r}")
        if not (np.isfinite(self.length) and self.length >= 0):
            raise ValueError(
                f"Blasthole.length must be a finite length >= 0 [m] (0: a circle), "
                f"got {self.length!r}"
            )
        if not (np.isfinite(self.angle) and -90.0 <= self.angle <= 90.0):
            raise ValueError(
                f"Blasthole.angle must be in [-90, 90] degrees from the vertical, "
                f"got {self.angle!r}"
            )
        if self.spacing is not None:
            if self.length == 0.0:
                raise ValueError(
                    "Blasthole.spacing applies to a slot (length > 0, a vertical section), "
                    f"got spacing={self.spacing!r} with length 0"
                )
            _positive("Blasthole", "spacing", self.spacing, "[m]", 2.0 * self.radius)

    @property
    def peak_pressure(self) -> float:
        """Peak pressure on the wall [Pa]: `hole_pressure` times `row_factor`."""
        if self.spacing is None:
            return self.hole_pressure
        return self.hole_pressure * self.row_factor

    @property
    def hole_pressure(self) -> float:
        """Peak pressure in the real hole [Pa]: the law's ``peak`` or the explosive's."""
        peak = getattr(self.law, "peak", None)
        if peak is not None:
            return float(peak)
        return self.explosive.hole_pressure(self.charge_radius, self.radius)

    @property
    def row_factor(self) -> float:
        """``2 r_h / S`` for a slot with a ``spacing``, else 1: the wall pressure's share [-]."""
        if self.spacing is None:
            return 1.0
        return 2.0 * self.radius / self.spacing

    @property
    def is_slot(self) -> bool:
        """Whether the hole is a slot (``length > 0``, a vertical section) or a circle."""
        return self.length > 0.0

    def charge_area(self) -> float:
        """Area of the charge in the plane [m^2].

        ``pi r_c^2`` for a circle; ``2 r_c L + pi r_c^2`` for a slot of axis length ``L`` (the
        charge fills the slot's width ``2 r_c`` along the axis, end caps included); for a slot
        with a ``spacing`` ``S``, the row's charge per metre of the row,
        ``pi r_c^2 (L + 2 r_c) / S``.
        """
        rc = self.radius if self.charge_radius is None else self.charge_radius
        if self.spacing is not None:
            return math.pi * rc * rc * (self.length + 2.0 * rc) / self.spacing
        if self.length > 0.0:
            return 2.0 * rc * self.length + math.pi * rc * rc
        return math.pi * rc * rc

    def hole_area(self) -> float:
        """Area of the hole in the plane [m^2]: ``pi r^2``, or ``2 r L + pi r^2`` for a slot."""
        r = self.radius
        return 2.0 * r * self.length + math.pi * r * r


@dataclass(frozen=True)
class Blast:
    """The blastholes of a simulation and how their gas acts.

    Parameters
    ----------
    holes : sequence of Blasthole
    gas_into_cracks : bool
        True: the hole pressure is prescribed on the wall nodes and the gas flows into the
        rock through the broken bonds; False: it acts on the wall faces only.
    """

    holes: tuple
    gas_into_cracks: bool = True

    def __post_init__(self):
        holes = tuple(self.holes)
        if not holes or not all(isinstance(h, Blasthole) for h in holes):
            raise ValueError("Blast.holes must hold at least one Blasthole")
        object.__setattr__(self, "holes", holes)

    @property
    def peak_pressure(self) -> float:
        """The largest peak pressure of the holes [Pa]."""
        return max(h.peak_pressure for h in self.holes)


# ---------------------------------------------------------------------------------------------
# the hole's wall in the fluid mesh
# ---------------------------------------------------------------------------------------------


def _oriented_boundary_sides(mesh: geometry.TriangleMesh) -> np.ndarray:
    """Boundary sides ``(a, b)`` oriented as in their (counter-clockwise) triangle, (m, 2).

    The mesh lies to the left of ``a -> b``; a hole of the mesh is traversed clockwise.
    """
    tri = mesh.triangles
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return edges[count[inv.ravel()] == 1]


def hole_wall_loop(mesh: geometry.TriangleMesh, centre) -> np.ndarray:
    """Nodes of the mesh's boundary loop around ``centre``, in loop order (clockwise).

    The loop is the closed chain of boundary sides that encloses ``centre`` with the mesh
    outside it (a hole of the mesh). Raises ValueError if there is none.
    """
    sides = _oriented_boundary_sides(mesh)
    nxt = {}
    for a, b in sides:
        nxt.setdefault(int(a), []).append(int(b))
    pts = mesh.points
    c = np.asarray(centre, dtype=float)
    seen = set()
    best = None
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        cur = start
        ok = True
        while True:
            outs = nxt.get(cur, [])
            if len(outs) != 1:
                ok = False  # a pinched boundary: not a simple loop
                break
            cur = outs[0]
            if cur == start:
                break
            if cur in seen:
                ok = False
                break
            loop.append(cur)
            seen.add(cur)
        if not ok or len(loop) < 3:
            continue
        poly = pts[np.asarray(loop)]
        area = _signed_area(poly)
        if area < 0 and _inside(poly, c):  # a hole (clockwise) around the centre
            if best is None or abs(area) < abs(_signed_area(pts[np.asarray(best)])):
                best = loop
    if best is None:
        raise ValueError(
            f"no hole of the fluid mesh encloses the blasthole centre {tuple(c)}: remove the "
            "disks inside the hole (geometry.remove_in_circles) and keep max_side_factor"
        )
    return np.asarray(best, dtype=np.int64)


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _inside(poly: np.ndarray, p: np.ndarray) -> bool:
    x, y = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x, -1), np.roll(y, -1)
    crosses = (y > p[1]) != (y2 > p[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x + (p[1] - y) * (x2 - x) / (y2 - y)
    return bool(np.count_nonzero(crosses & (p[0] < xi)) % 2)


def hole_void_area(position: np.ndarray, radius: np.ndarray, loop: np.ndarray) -> float:
    """Area of the hole's void [m^2]: its wall polygon less the wall disks' sectors inside.

    The polygon runs through the wall centres (``loop``, clockwise); the sector of wall disk
    ``a`` inside it spans the polygon's interior angle at ``a`` (`coupling._kernels`: one pass,
    called for every hole twice a step).
    """
    from ._kernels import hole_void_area as kernel

    return float(kernel(position, radius, np.asarray(loop, dtype=np.int64)))


# ---------------------------------------------------------------------------------------------
# the state of the holes during a run
# ---------------------------------------------------------------------------------------------


class HoleState:
    """The pressure and gas of one hole during a run (owned by `Simulation`).

    A prescribed law (`LinearDecay`, `TwoExponential`) gives the pressure as a function of
    time. The explosion gas (`ExplosionGas`) is fluid of the flow: the hole's void is shared
    among its wall nodes (their pore volume grows by it), the charge's products enter those
    nodes in the coupling step in which the hole fires (an inflow), the wall nodes are mixed to
    one pressure after every fluid step (the hole is one body of gas), and that pressure acts
    on the wall faces. The mass books are then the flow's own (`fluid.MassBalance`).
    """

    _STATE = ("fired", "mass", "volume", "pressure", "work", "inflow_rate")

    def __init__(self, hole: Blasthole, wall: np.ndarray, ambient: float, thickness: float):
        self.hole = hole
        self.wall = wall
        self.ambient = float(ambient)
        self.thickness = float(thickness)
        self.peak = hole.peak_pressure
        self.gas = products_gas(hole.explosive) if isinstance(hole.law, ExplosionGas) else None
        self.fired = False
        self.mass = 0.0  # gas in the hole and its wall cells [kg] (explosion gas)
        self.charge_mass = hole.explosive.density * hole.charge_area() * self.thickness
        self.volume = math.nan  # void of the hole [m^3]
        self.pressure = self.ambient
        self.work = 0.0  # sum p dV of the hole's void [J]
        self.inflow_rate = 0.0  # of the products while the hole fires [m^3/s at rho_e]

    def state(self) -> dict:
        """What changes during a run, as numpy scalars (checkpoints)."""
        return {name: np.float64(getattr(self, name)) for name in self._STATE}

    def load_state(self, state: dict) -> None:
        """Restore `state`."""
        for name in self._STATE:
            v = float(state[name])
            setattr(self, name, bool(v) if name == "fired" else v)

    def value(self, t: float) -> float:
        """Hole pressure at time ``t`` [Pa] (the gas's is held between exchanges)."""
        if self.gas is not None:
            return self.pressure
        s = t - self.hole.delay
        if s < 0:
            return self.ambient
        return self.ambient + (self.peak - self.ambient) * self.hole.law.shape(s)

    def inflow(self, t: float) -> float:
        """Inflow of the products into the wall nodes [m^3/s at the explosive's density]."""
        return self.inflow_rate

    def before_flow(self, t: float, dt: float) -> None:
        """Fire in the fluid step ``[t, t + dt]`` [s] that reaches the delay."""
        self.inflow_rate = 0.0
        if self.gas is not None and not self.fired and t + dt >= self.hole.delay * (1 - 1e-12):
            self.fired = True
            self.inflow_rate = self.charge_mass / (self.gas.density * dt)

    def update(self, t: float, volume: float, pressure: float | None = None, mass=None) -> None:
        """The hole at time ``t`` [s] with the void ``volume`` [m^3].

        For the explosion gas, ``pressure`` [Pa] and ``mass`` [kg] are those of its wall
        nodes after mixing. Books ``work``, the trapezoid ``sum (p_old + p_new) / 2 dV``.
        """
        p_old = self.pressure
        self.inflow_rate = 0.0
        if self.gas is not None and pressure is not None:
            self.pressure = float(pressure)
            self.mass = float(mass)
        elif self.gas is not None:
            # the gas stays in the hole (no flow into the rock): a closed adiabatic volume
            if not self.fired and t >= self.hole.delay * (1 - 1e-12):
                self.fired = True
                self.mass = self.charge_mass
            if self.fired:
                rho = self.mass / volume
                p = float(self.gas.pressure_at(rho / self.gas.density))
                self.pressure = max(p, self.ambient)
        else:
            self.pressure = self.value(t)
        if np.isfinite(self.volume):
            self.work += 0.5 * (p_old + self.pressure) * (volume - self.volume)
        self.volume = volume


# ---------------------------------------------------------------------------------------------
# damage around a hole
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HoleDamage:
    """Damage around a hole: crushed zone and radial cracks.

    Attributes
    ----------
    crushed_radius : float
        [m] from the centre: the outer radius of the rings (one spacing wide) in which at
        least half the bonds are broken, counted from the wall outwards (the hole radius if
        the first ring is not).
    crack_count : ndarray (k,) int
        Number of distinct cracks crossing each ring of ``radii``: angular clusters of broken
        bonds in the ring, two bonds in the same cluster when their angular gap is below two
        spacings along the ring.
    radii : ndarray (k,)
        [m] the rings' inner radii.
    crack_length : float
        [m] the farthest broken bond from the hole wall (radial extent of the cracks).
    """

    crushed_radius: float
    crack_count: np.ndarray
    radii: np.ndarray
    crack_length: float


def hole_damage(
    position, bonds_i, bonds_j, broken, centre, hole_radius: float, spacing: float, radii=None,
    *, length: float = 0.0, angle: float = 0.0,
) -> HoleDamage:  # fmt: skip
    """Crushed zone and radial cracks around one hole (see `HoleDamage`).

    The rings are the curves at a fixed distance from the hole's axis: circles around
    ``centre`` for a circular hole, stadiums around a slot's charge column (``length`` [m]
    along ``angle`` [deg] from +x, as the scene's ``[[blastholes]]``; ``hole_radius`` its
    half-width). Distances ("radii") are from the axis, so a slot's ``crushed_radius`` is the
    half-width of its crushed zone; positions along a ring are arc lengths, and two broken
    bonds belong to one crack when they are closer than two spacings along it.

    Parameters
    ----------
    position : (n, 2) [m]; bonds_i, bonds_j : (m,) bond ends; broken : (m,) bool
    centre : (2,) [m]; hole_radius, spacing : [m]
    radii : array_like or None
        Ring radii [m] for the crack counts (default 1.5, 2, 3, 4, 6, 8 hole radii).
    length, angle : float
        A slot's charge-column length [m] (0: a circle) and direction [deg].
    """
    if not (math.isfinite(length) and length >= 0.0):
        raise ValueError(f"hole_damage: length must be finite and >= 0 [m], got {length!r}")
    x = np.asarray(position, dtype=float)
    c = np.asarray(centre, dtype=float)
    mid = 0.5 * (x[bonds_i] + x[bonds_j]) - c
    if length == 0.0:  # a circle: distance and angle from the centre
        rho = np.hypot(mid[:, 0], mid[:, 1])
        phi = np.arctan2(mid[:, 1], mid[:, 0])

        def along(sel, r):  # arc length on the ring of radius r, and its perimeter
            return r * phi[sel], 2.0 * np.pi * r
    else:
        u = np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))])
        t, q = mid @ u, mid @ np.array([-u[1], u[0]])
        half = 0.5 * length
        beyond = np.clip(np.abs(t) - half, 0.0, None)  # along the axis past the column's end
        rho = np.hypot(beyond, q)
        # around the stadium: the +q side (t from -half to half), the cap at +half, the -q
        # side back, the cap at -half; the caps' arcs measured from the side they leave
        cap = np.arctan2(beyond, np.abs(q))  # 0 beside the column, pi/2 on its axis
        cap_plus = np.where(q >= 0.0, cap, np.pi - cap)  # from the +q side at t = +half
        cap_minus = np.where(q < 0.0, cap, np.pi - cap)  # from the -q side at t = -half

        def along(sel, r):
            ts = np.clip(t[sel], -half, half)
            s = np.where(q[sel] >= 0.0, ts + half, length + np.pi * r + (half - ts))
            s = np.where(t[sel] > half, length + r * cap_plus[sel], s)
            s = np.where(t[sel] < -half, 2.0 * length + np.pi * r + r * cap_minus[sel], s)
            return s, 2.0 * (length + np.pi * r)

    broken = np.asarray(broken, dtype=bool)
    # crushed zone: rings outwards from the wall while at least half their bonds are broken
    crushed = hole_radius
    r0 = hole_radius
    while True:
        ring = (rho >= r0) & (rho < r0 + spacing)
        if np.count_nonzero(ring) == 0 or np.mean(broken[ring]) < 0.5:
            break
        r0 += spacing
        crushed = r0
    if radii is None:
        radii = hole_radius * np.array([1.5, 2.0, 3.0, 4.0, 6.0, 8.0])
    radii = np.asarray(radii, dtype=float)
    counts = np.zeros(radii.size, dtype=np.int64)
    for k, r in enumerate(radii):
        sel = broken & (rho >= r) & (rho < r + spacing)
        if not np.any(sel):
            continue
        s, perimeter = along(sel, r)
        a = np.sort(s)
        gaps = np.diff(np.concatenate([a, [a[0] + perimeter]]))
        counts[k] = max(1, int(np.count_nonzero(gaps > 2.0 * spacing)))
    length_out = float(rho[broken].max() - hole_radius) if np.any(broken) else 0.0
    return HoleDamage(float(crushed), counts, radii, max(length_out, 0.0))


def crushed_zone_radius_kanchibotla(hole_radius: float, hole_pressure: float, ucs: float) -> float:
    """Crushed-zone radius [m] where the hole's elastic stress ``P (r0/r)^2`` equals the UCS.

    ``r_c = r0 sqrt(P / sigma_c)`` (Kanchibotla, Valery and Morrell 1999; docs/blasting.md).
    """
    for name, v in (("hole_radius", hole_radius), ("hole_pressure", hole_pressure), ("ucs", ucs)):
        _positive("crushed_zone_radius_kanchibotla", name, v, "")
    return hole_radius * math.sqrt(max(hole_pressure / ucs, 1.0))


@dataclass(frozen=True)
class BurdenMotion:
    """Motion of the burden (the rock between the free face and the first row of holes).

    Attributes
    ----------
    mean_velocity : float
        Mass-weighted mean velocity along the face's outward normal [m/s].
    p90_velocity : float
        The 90th percentile (by mass) of that velocity [m/s].
    max_velocity : float
        Its largest value [m/s].
    mass : float
        Mass of the burden particles [kg].
    """

    mean_velocity: float
    p90_velocity: float
    max_velocity: float
    mass: float


def burden_motion(position, velocity, mass, in_burden, face_normal) -> BurdenMotion:
    """Face-normal velocity of the burden particles (``in_burden``, a boolean mask).

    Parameters
    ----------
    position, velocity : (n, 2) [m], [m/s]; mass : (n,) [kg]
    in_burden : (n,) bool
    face_normal : (2,) the free face's outward normal (normalised here)
    """
    sel = np.asarray(in_burden, dtype=bool)
    if not sel.any():
        raise ValueError("in_burden selects no particle")
    nrm = np.asarray(face_normal, dtype=float)
    nrm = nrm / np.linalg.norm(nrm)
    v = np.asarray(velocity, dtype=float)[sel] @ nrm
    m = np.asarray(mass, dtype=float)[sel]
    order = np.argsort(v)
    cum = np.cumsum(m[order]) / m.sum()
    p90 = float(v[order][np.searchsorted(cum, 0.9)])
    return BurdenMotion(float(np.sum(m * v) / m.sum()), p90, float(v.max()), float(m.sum()))


def damage_history(
    results, centre, hole_radius: float, spacing: float, radii=None, *, length=0.0, angle=0.0
) -> dict:
    """`hole_damage` at every frame of a result file: the cracks around a hole against time.

    Parameters
    ----------
    results : coupling.ResultFile
        An open result file whose frames hold the bonds (``output.fields`` with ``bonds``).
    centre, hole_radius, spacing, radii, length, angle
        As for `hole_damage` [m], [deg].

    Returns
    -------
    dict
        ``time`` (k,) [s], ``crushed_radius`` (k,) [m], ``crack_length`` (k,) [m],
        ``radii`` (m,) [m] and ``crack_count`` (k, m): one row per frame.
    """
    rows = []
    for k in range(results.n_frames):
        f = results.frame(k)
        pairs = f["bonds"]["pairs"]
        d = hole_damage(
            f["particles"]["position"],
            pairs[:, 0],
            pairs[:, 1],
            f["bonds"]["state"] == 2,  # separated (solid.SEPARATED)
            centre,
            hole_radius,
            spacing,
            radii,
            length=length,
            angle=angle,
        )
        rows.append((f["time"], d))
    if not rows:
        raise ValueError("the result file holds no frame")
    return {
        "time": np.array([t for t, _ in rows]),
        "crushed_radius": np.array([d.crushed_radius for _, d in rows]),
        "crack_length": np.array([d.crack_length for _, d in rows]),
        "radii": rows[0][1].radii,
        "crack_count": np.array([d.crack_count for _, d in rows]),
    }
