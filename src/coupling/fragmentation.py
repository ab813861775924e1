"""Fragmentation of a blast against the blasting engineers' models (docs/fragmentation.md).

- `BlastDesign` and `kuz_ram`: the Kuz-Ram prediction of a bench-blast design (Kuznetsov's
  mean size in Cunningham's form, Cunningham's uniformity index, the Rosin-Rammler curve they
  define), as a `KuzRamPrediction`.
- `fragmentation_report`: the fragments of a (blasted) lattice with both size measures
  (equivalent diameter from the area, largest extent), the fines below the resolution limit,
  the mass-passing curve, its Rosin-Rammler and Swebrec fits with their goodness of fit,
  x50/x80 from the data and from each fit, and the Kuz-Ram prediction beside them;
  `plot_fragmentation` draws it.

Units SI: [m], [kg], [kg/m^3]; Kuz-Ram's own formula is in centimetres and millimetres
internally, every input and output here is in metres.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from particle_lattice.solid import INTACT
from particle_lattice.solid import fragments as fr

__all__ = [
    "BlastDesign",
    "FragmentationReport",
    "KuzRamPrediction",
    "fragmentation_report",
    "kuz_ram",
    "plot_fragmentation",
]

#: Relative weight strength of TNT against ANFO = 100, the reference of Kuznetsov's formula.
RWS_TNT = 115.0

MEASURES = ("diameter", "extent")


# ---------------------------------------------------------------------------------------------
# Kuz-Ram
# ---------------------------------------------------------------------------------------------


def _check_range(name, value, lo, hi, unit, closed_lo=False, hint=""):
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value >= lo if closed_lo else value > lo) and value <= hi
    if not ok:
        bracket = "[" if closed_lo else "("
        raise ValueError(
            f"{name} must be a number in {bracket}{lo:g}, {hi:g}] {unit}, got {value!r}{hint}"
        )


@dataclass(frozen=True)
class BlastDesign:
    """A bench-blast design, the inputs of the Kuz-Ram model (docs/fragmentation.md).

    Every value is explicit: in the 2D bench scene (a vertical cross-section of the bench)
    the spacing is out of plane, so nothing is inferred from the model.

    Attributes
    ----------
    burden : float
        Burden ``B`` [m], in (0, 50].
    spacing : float
        Spacing between holes of a row ``S`` [m], in (0, 50].
    bench_height : float
        Bench height ``H`` [m], in (0, 100].
    hole_diameter : float
        Hole diameter ``d`` [m], in (0, 1] (0.102 for a 102 mm hole).
    charge_length : float
        Length of the charge in the hole ``L`` [m], in (0, 2 H] (above grade plus subdrill).
    explosive_density : float
        Density of the explosive as loaded [kg/m^3], in (0, 2500] (ANFO about 800, emulsion
        1100-1300).
    rws : float
        Relative weight strength of the explosive, ANFO = 100, in (0, 300].
    rock_factor : float
        Cunningham's rock factor ``A`` (dimensionless), in (0, 50]; about 7 for medium rock,
        10 for hard, heavily fissured rock, 13 for hard, weakly fissured rock.
    drilling_deviation : float
        Standard deviation of the drilling accuracy ``W`` [m], in [0, B).
    charge_diameter : float or None
        Diameter of the charge [m] if smaller than the hole (decoupled), in (0, d]; None: the
        charge fills the hole.
    """

    burden: float
    spacing: float
    bench_height: float
    hole_diameter: float
    charge_length: float
    explosive_density: float
    rws: float = 100.0
    rock_factor: float = 7.0
    drilling_deviation: float = 0.0
    charge_diameter: float | None = None

    def __post_init__(self):
        _check_range("burden", self.burden, 0.0, 50.0, "m")
        _check_range("spacing", self.spacing, 0.0, 50.0, "m")
        _check_range("bench_height", self.bench_height, 0.0, 100.0, "m")
        _check_range(
            "hole_diameter", self.hole_diameter, 0.0, 1.0, "m", hint=" (metres: 0.102 for 102 mm)"
        )
        _check_range("charge_length", self.charge_length, 0.0, 2.0 * self.bench_height, "m")
        _check_range("explosive_density", self.explosive_density, 0.0, 2500.0, "kg/m^3")
        _check_range("rws", self.rws, 0.0, 300.0, "(ANFO = 100)")
        _check_range("rock_factor", self.rock_factor, 0.0, 50.0, "(dimensionless)")
        if not (
            isinstance(self.drilling_deviation, int | float | np.integer | np.floating)
            and 0.0 <= self.drilling_deviation < self.burden
        ):
            raise ValueError(
                f"drilling_deviation must be a number in [0, burden) = [0, {self.burden:g}) m, "
                f"got {self.drilling_deviation!r}"
            )
        if self.charge_diameter is not None:
            _check_range("charge_diameter", self.charge_diameter, 0.0, self.hole_diameter, "m")

    @property
    def charge_per_hole(self) -> float:
        """Explosive mass per hole ``Q = rho_e pi d_c^2 L / 4`` [kg]."""
        dc = self.hole_diameter if self.charge_diameter is None else self.charge_diameter
        return self.explosive_density * math.pi * dc * dc * self.charge_length / 4.0

    @property
    def powder_factor(self) -> float:
        """Explosive mass per rock volume blasted by one hole ``K = Q / (B S H)`` [kg/m^3]."""
        return self.charge_per_hole / (self.burden * self.spacing * self.bench_height)


@dataclass(frozen=True)
class KuzRamPrediction:
    """The Kuz-Ram fragment size distribution of a design (a Rosin-Rammler curve).

    Attributes
    ----------
    x50 : float
        Mean (median) fragment size from Kuznetsov's formula [m].
    n : float
        Cunningham's uniformity index (dimensionless, > 0).
    xc : float
        Characteristic size ``x50 / (ln 2)^(1/n)`` [m] (63.2 % passing).
    x80 : float
        Size passing 80 % ``x50 (ln 5 / ln 2)^(1/n)`` [m].
    powder_factor : float
        ``K`` used [kg/m^3].
    charge_per_hole : float
        ``Q`` used [kg].
    design : BlastDesign
    """

    x50: float
    n: float
    xc: float
    x80: float
    powder_factor: float
    charge_per_hole: float
    design: BlastDesign

    def passing(self, x) -> np.ndarray:
        """Passing mass fraction at sizes ``x`` [m]: ``1 - exp(-(x / xc)^n)``."""
        return fr.rosin_rammler(x, self.x50, self.n)

    def size_at(self, fraction) -> np.ndarray:
        """Size [m] passing ``fraction`` (in [0, 1))."""
        return fr.rosin_rammler_size(fraction, self.x50, self.n)


def kuz_ram(design: BlastDesign) -> KuzRamPrediction:
    """Kuz-Ram prediction of the fragment size distribution of a bench blast.

    Kuznetsov's mean size in Cunningham's form, with ``K`` [kg/m^3] and ``Q`` [kg] from the
    design and the result in centimetres::

        x50 = A K^-0.8 Q^(1/6) (115 / RWS)^(19/30)                 [cm]

    and Cunningham's uniformity index, with ``B, S, W, L, H`` in metres and ``d`` in
    millimetres::

        n = (2.2 - 14 B / d) (1 - W / B) ((1 + S / B) / 2)^0.5 (L / H)

    The curve is Rosin-Rammler, ``P(x) = 1 - exp(-ln 2 (x / x50)^n)``. Sources and validity
    in docs/fragmentation.md.

    Parameters
    ----------
    design : BlastDesign

    Returns
    -------
    KuzRamPrediction
        Sizes in metres.

    Raises
    ------
    ValueError
        If the design gives ``n <= 0`` (a burden of at least 2.2 / 14 = 0.157 m per mm of
        hole diameter: outside the model).
    """
    if not isinstance(design, BlastDesign):
        raise TypeError(f"design must be a BlastDesign, got {type(design).__name__}")
    q = design.charge_per_hole
    k = design.powder_factor
    x50_cm = design.rock_factor * k**-0.8 * q ** (1.0 / 6.0) * (RWS_TNT / design.rws) ** (19 / 30)
    b, s = design.burden, design.spacing
    d_mm = 1000.0 * design.hole_diameter
    n = (
        (2.2 - 14.0 * b / d_mm)
        * (1.0 - design.drilling_deviation / b)
        * math.sqrt((1.0 + s / b) / 2.0)
        * (design.charge_length / design.bench_height)
    )
    if not n > 0:
        raise ValueError(
            f"the design gives a uniformity index n = {n:.3g} <= 0: 14 B / d = "
            f"{14.0 * b / d_mm:.3g} must stay below 2.2 (burden {b:g} m, hole diameter "
            f"{d_mm:g} mm), outside the Kuz-Ram model"
        )
    x50 = 0.01 * x50_cm
    return KuzRamPrediction(
        x50=x50,
        n=n,
        xc=x50 / fr.LN2 ** (1.0 / n),
        x80=float(fr.rosin_rammler_size(0.8, x50, n)),
        powder_factor=k,
        charge_per_hole=q,
        design=design,
    )


# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FragmentationReport:
    """Fragments of a lattice, their size distributions and the Kuz-Ram prediction.

    Attributes
    ----------
    particle_fragment : ndarray (n,) int64
        Fragment of every particle, ``-1`` outside the region.
    sizes : solid.fragments.FragmentSizes
        Per fragment: ``n_particles``, ``area`` [m^2], ``diameter`` (equivalent, from the
        area) [m], ``mass`` [kg], ``extent`` (largest extent) [m].
    resolved : ndarray (n_fragments,) bool
        Fragments of at least ``min_particles`` disks; the others are fines.
    min_particles : int
        The resolution limit in disks.
    fines_share : float
        Mass fraction of the fines.
    total_mass : float
        Mass of the particles in the region [kg].
    diameter, extent : solid.fragments.PassingAnalysis
        Passing curve, resolution limit, x50/x80 and fits for each size measure.
    kuz_ram : KuzRamPrediction or None
        The prediction for the design, when one was given.
    """

    particle_fragment: np.ndarray
    sizes: fr.FragmentSizes
    resolved: np.ndarray
    min_particles: int
    fines_share: float
    total_mass: float
    diameter: fr.PassingAnalysis
    extent: fr.PassingAnalysis
    kuz_ram: KuzRamPrediction | None

    @property
    def n_fragments(self) -> int:
        """Number of fragments in the region (fines included)."""
        return int(self.resolved.size)

    def analysis(self, measure: str) -> fr.PassingAnalysis:
        """The analysis of ``measure`` (``"diameter"`` or ``"extent"``)."""
        if measure not in MEASURES:
            raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
        return getattr(self, measure)

    def summary(self) -> dict:
        """x50 and x80 [m] of the data, the fits and Kuz-Ram, and goodness of fit, as a dict."""
        out = {
            "n_fragments": self.n_fragments,
            "n_resolved": int(self.resolved.sum()),
            "fines_share": self.fines_share,
        }
        for m in MEASURES:
            a = self.analysis(m)
            out[f"{m}_resolution_limit"] = a.resolution_limit
            out[f"{m}_x50"], out[f"{m}_x80"] = a.x50, a.x80
            for name, f in (("rr", a.rosin_rammler), ("swebrec", a.swebrec)):
                if f is not None:
                    out[f"{m}_{name}_x50"], out[f"{m}_{name}_x80"] = f.x50, f.x80
                    out[f"{m}_{name}_r_squared"] = f.r_squared
                    out[f"{m}_{name}_max_error"] = f.max_error
            if a.rosin_rammler is not None:
                out[f"{m}_rr_n"] = a.rosin_rammler.n
            if a.swebrec is not None:
                out[f"{m}_swebrec_xmax"], out[f"{m}_swebrec_b"] = a.swebrec.xmax, a.swebrec.b
        if self.kuz_ram is not None:
            k = self.kuz_ram
            out.update(kuz_ram_x50=k.x50, kuz_ram_x80=k.x80, kuz_ram_n=k.n)
        return out


def fragmentation_report(
    positions: np.ndarray,
    radii: np.ndarray,
    bonds_i: np.ndarray,
    bonds_j: np.ndarray,
    state: np.ndarray,
    *,
    thickness: float | None = None,
    density: float | None = None,
    masses: np.ndarray | None = None,
    packing_fraction: float = 1.0,
    min_particles: int = 2,
    region: np.ndarray | None = None,
    connecting_states=(INTACT,),
    design: BlastDesign | None = None,
) -> FragmentationReport:
    """Fragment sizes, passing curves, fits and the Kuz-Ram prediction of a broken lattice.

    Fragments are the connected components of the bonds in ``connecting_states``
    (`solid.fragments.fragments`, default INTACT only). Each has two sizes: the equivalent
    diameter ``sqrt(4 A / pi)`` of its area (disk areas over ``packing_fraction``) and its
    largest extent (`solid.fragments.fragment_extent`, at ``positions``). Fragments of fewer
    than ``min_particles`` disks are fines: their mass share is reported and counted in the
    passing curve, but they are not fitted (`solid.fragments.analyse_passing`). The resolution
    limit of each measure is the size of a fragment of ``min_particles`` disks of the median
    radius: ``2 r sqrt(min_particles / packing_fraction)`` as equivalent diameter,
    ``2 r min_particles`` as largest extent (a straight chain; exact for two disks).

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Particle centres [m] (current ones: the extents of the moved fragments).
    radii : ndarray, shape (n,)
        Particle radii [m] (> 0).
    bonds_i, bonds_j, state : ndarray, shape (n_bonds,)
        Bond particle indices and states (`solid.Bonds`).
    thickness, density : float, optional
        Sheet thickness [m] and particle density [kg/m^3]: masses ``density thickness pi r^2``.
    masses : ndarray, shape (n,), optional
        Particle masses [kg] instead of ``thickness`` and ``density``.
    packing_fraction : float
        In (0, 1]: the areas are the disk areas over it (docs/fragmentation.md).
    min_particles : int
        Smallest resolved fragment, in disks (>= 1; 1 fits every fragment).
    region : ndarray, shape (n,), bool, optional
        Particles to include (e.g. the blasted part of a bench). Only bonds with both ends in
        the region connect, so a fragment that crosses the region's boundary is cut by it.
    connecting_states : sequence of int
        Bond states that hold a fragment together.
    design : BlastDesign, optional
        When given, the Kuz-Ram prediction of the design is attached.

    Returns
    -------
    FragmentationReport
    """
    pos = np.asarray(positions, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64).ravel()
    n = r.size
    if pos.shape != (n, 2):
        raise ValueError(f"positions must have shape (n, 2) = ({n}, 2), got {pos.shape}")
    if n == 0:
        raise ValueError("the report needs at least one particle")
    if isinstance(min_particles, bool) or not isinstance(min_particles, int | np.integer):
        raise ValueError(f"min_particles must be an integer >= 1, got {min_particles!r}")
    if min_particles < 1:
        raise ValueError(f"min_particles must be an integer >= 1, got {min_particles!r}")
    if not (0.0 < packing_fraction <= 1.0):
        raise ValueError(f"packing_fraction must be in (0, 1], got {packing_fraction!r}")
    if masses is None:
        if thickness is None or density is None:
            raise ValueError("give either masses, or thickness and density")
        for name, v in (("thickness", thickness), ("density", density)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        mass = density * thickness * np.pi * r * r
    else:
        if thickness is not None or density is not None:
            raise ValueError("give either masses, or thickness and density, not both")
        mass = np.asarray(masses, dtype=np.float64).ravel()
        if mass.shape != (n,) or not np.all(np.isfinite(mass)) or np.any(mass < 0):
            raise ValueError(f"masses must be finite, >= 0 and of shape ({n},), got {mass.shape}")
    if design is not None and not isinstance(design, BlastDesign):
        raise TypeError(f"design must be a BlastDesign or None, got {type(design).__name__}")

    if region is None:
        inside = np.ones(n, dtype=bool)
    else:
        inside = np.asarray(region)
        if inside.dtype != bool or inside.shape != (n,):
            raise ValueError(
                f"region must be a boolean mask of shape ({n},), got {inside.dtype} {inside.shape}"
            )
        if not inside.any():
            raise ValueError("region selects no particle")
    keep = np.flatnonzero(inside)
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[keep] = np.arange(keep.size)
    bi, bj, st = fr.bond_arrays(n, bonds_i, bonds_j, state)
    both = inside[bi] & inside[bj]
    fid = fr.fragments(
        keep.size,
        new_index[bi[both]],
        new_index[bj[both]],
        st[both],
        connecting_states=connecting_states,
    )
    r_in, m_in = r[keep], mass[keep]
    if not m_in.sum() > 0:
        raise ValueError("the particles in the region have no mass")
    base = fr.fragment_sizes(fid, r_in, 1.0, 1.0, packing_fraction, position=pos[keep])
    sizes = fr.FragmentSizes(
        n_particles=base.n_particles,
        area=base.area,
        diameter=base.diameter,
        mass=np.bincount(fid, weights=m_in),
        extent=base.extent,
    )
    resolved = sizes.n_particles >= min_particles
    r_med = float(np.median(r_in))
    limits = {
        "diameter": 2.0 * r_med * math.sqrt(min_particles / packing_fraction),
        "extent": 2.0 * r_med * min_particles,
    }
    analyses = {
        m: fr.analyse_passing(getattr(sizes, m), sizes.mass, resolved, limits[m], measure=m)
        for m in MEASURES
    }
    particle_fragment = np.full(n, -1, dtype=np.int64)
    particle_fragment[keep] = fid
    return FragmentationReport(
        particle_fragment=particle_fragment,
        sizes=sizes,
        resolved=resolved,
        min_particles=int(min_particles),
        fines_share=analyses["diameter"].fines_share,
        total_mass=float(m_in.sum()),
        diameter=analyses["diameter"],
        extent=analyses["extent"],
        kuz_ram=None if design is None else kuz_ram(design),
    )


# ---------------------------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------------------------

_MEASURE_LABELS = {
    "diameter": "equivalent diameter from the area [m]",
    "extent": "largest extent [m]",
}


def plot_fragmentation(report: FragmentationReport, path: str, measure: str = "diameter") -> str:
    """PNG of the passing curve, its fits and the Kuz-Ram curve on one log-x plot.

    The resolved points are drawn filled, the fines hollow; the resolution limit is a
    vertical dotted line, and x50/x80 of the data, each fit and Kuz-Ram are in the legend
    (below the axes).

    Parameters
    ----------
    report : FragmentationReport
    path : str
        Output file (PNG); its folder must exist.
    measure : {"diameter", "extent"}
        The size measure on the x axis.

    Returns
    -------
    str
        ``path``.
    """
    a = report.analysis(measure)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"the folder of path {path!r} does not exist")
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7.0, 6.2), dpi=110)
    ax = fig.add_subplot(1, 1, 1)

    def fmt(v):
        return "n/a" if not np.isfinite(v) else f"{v:.3g} m"

    ax.plot(
        a.size[a.fitted],
        a.passing[a.fitted],
        "o",
        ms=4,
        color="k",
        label=f"model, resolved (x50 {fmt(a.x50)}, x80 {fmt(a.x80)})",
    )
    if np.any(~a.fitted):
        ax.plot(
            a.size[~a.fitted],
            a.passing[~a.fitted],
            "o",
            ms=4,
            mfc="none",
            color="0.5",
            label=f"fines ({100 * a.fines_share:.1f} % of the mass)",
        )
    lo = min(a.size[0], a.resolution_limit) / 2.0
    hi = a.size[-1] * 2.0
    if report.kuz_ram is not None:
        lo = min(lo, float(report.kuz_ram.size_at(0.01)))
        hi = max(hi, float(report.kuz_ram.size_at(0.99)))
    xs = np.geomspace(lo, hi, 400)
    curves = []  # (curve, line style, colour, label) of the fits and the prediction
    if (f := a.rosin_rammler) is not None:
        label = f"Rosin-Rammler: x50 {fmt(f.x50)}, n {f.n:.2f}, R² {f.r_squared:.3f}"
        curves.append((f, "-", "tab:blue", label))
    if (f := a.swebrec) is not None:
        label = f"Swebrec: x50 {fmt(f.x50)}, b {f.b:.2f}, R² {f.r_squared:.3f}"
        curves.append((f, "--", "tab:green", label))
    if (k := report.kuz_ram) is not None:
        label = f"Kuz-Ram: x50 {fmt(k.x50)}, x80 {fmt(k.x80)}, n {k.n:.2f}"
        curves.append((k, "-.", "tab:red", label))
    for curve, style, colour, label in curves:
        ax.plot(xs, curve.passing(xs), style, color=colour, label=label)
    if np.isfinite(a.resolution_limit):
        ax.axvline(a.resolution_limit, color="0.3", ls=":", lw=1.2)
        ax.text(
            a.resolution_limit,
            0.98,
            f" resolution limit ({report.min_particles} disks)",
            rotation=90,
            va="top",
            ha="right",
            fontsize=8,
        )
    ax.set_xscale("log")
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel(_MEASURE_LABELS[measure])
    ax.set_ylabel("mass passing [-]")
    ax.set_title(
        f"{report.n_fragments} fragments, {int(report.resolved.sum())} resolved", fontsize=10
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
