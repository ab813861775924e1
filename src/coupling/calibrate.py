"""Calibration of bond micro parameters to a rock's laboratory properties (docs/calibration.md).

``plm calibrate TARGETS.toml`` (or ``--example granite``) reads a targets file (`parse_targets`):
Young's modulus, Poisson's ratio, the Brazilian tensile strength and the UCS to reach, the
packing (kind and resolution), the rock's density, the bond settings that are not searched
(friction angle, moment factor, ``Kr / Ks``), the contact law and grains, and the specimen
sizes. `calibrate` then:

1. **Elastic constants.** On a regular triangular lattice, the closed form
   (`solid.triangular_micro_parameters`). On a random packing, Poisson's ratio depends on
   ``Ks / Kn`` alone and Young's modulus is proportional to ``Kn`` at a fixed ratio: elastic
   uniaxial tests (unbreakable bonds, strains up to 1e-3) on the UCS specimen find the ratio
   by regula falsi, then ``Kn`` is scaled to the target E.
2. **Strengths.** At fixed stiffness and fixed strength ratios every strength scales with the
   bond strengths (a test with twice ``f_T`` and ``C`` at twice the rate is the same motion at
   twice the displacements): UCS / tensile strength depends only on ``C / f_T`` (with the
   fixed friction angle and moment factor). That ratio is searched (secant in logarithms, each
   point a UCS test and ``brazilian_discs`` Brazilian tests on different packings, as a lab
   averages several discs), then ``f_T`` and ``C`` are scaled together to the target tensile
   strength. The law is exact for the bonds but not for the contacts (they close at fixed
   gaps), so ``refinements`` re-measures at the scaled strengths correct the scale and the
   ratio (along the measured slope).
3. **Verification.** A fresh run of every test with the calibrated parameters (not the last
   search point): the achieved values of the report come from it, and with ``confining``
   stresses the biaxial tests and the Mohr-Coulomb friction angle.

The simulations of each stage run as tasks on Dask, through the sweep machinery's cluster
(`coupling.sweep`, docs/sweeps.md): a `LocalCluster` of one single-threaded worker per core by
default. Units SI; stresses of the lab tests positive in compression (`coupling.labtests`).
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import dataclass, field, replace

import numpy as np

from particle_lattice import solid

from . import labtests
from . import scene as sc
from .scene import SceneError, spec

__all__ = [
    "EXAMPLES",
    "Calibration",
    "CalibrationSpec",
    "calibrate",
    "example_targets_path",
    "load_targets",
    "material_toml",
    "parse_targets",
    "plot_calibration",
    "targets_reference_markdown",
]


#: Embedded targets files (``plm calibrate --example NAME``), in ``coupling/examples``.
EXAMPLES = ("granite",)


def example_targets_path(name: str) -> str:
    """Path of the embedded targets file ``name`` (one of `EXAMPLES`)."""
    import os

    if name not in EXAMPLES:
        raise ValueError(f"unknown calibration example {name!r}; known: {', '.join(EXAMPLES)}")
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "examples",
                        f"{name}.targets.toml")  # fmt: skip


#: Axial strain of the elastic uniaxial tests (unbreakable bonds): the moduli are fitted from
#: 10 % to 50 % of it, past the start-up waves of the platen (at 2e-4 they read E 30 % low).
ELASTIC_STRAIN = 1e-3

#: The quasi-static check of the verification run: halving the loading rate may change a peak
#: by at most this fraction (docs/calibration.md).
QUASI_STATIC_TOLERANCE = 0.02


def _quasi_static(change: float) -> bool:
    """Whether a peak's relative change at half the loading rate is within the tolerance."""
    return abs(change) <= QUASI_STATIC_TOLERANCE


# ---------------------------------------------------------------------------------------------
# the targets file


@dataclass(frozen=True, kw_only=True)
class Targets:
    """``[targets]``: the laboratory properties to reach."""

    young: float = spec(kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Young's modulus E.")
    poisson: float = spec(kind="float", lo=0.0, hi=0.5, hi_open=True, doc="Poisson's ratio.")
    tensile_strength: float = spec(
        kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Brazilian tensile strength."
    )
    ucs: float = spec(
        kind="float", unit="Pa", lo=0.0, lo_open=True, doc="Uniaxial compressive strength."
    )
    friction_angle: float | None = spec(
        None, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True,
        doc="Friction angle of the biaxial peaks (measured and reported, not searched).",
    )  # fmt: skip
    tolerance: float = spec(
        0.05, kind="float", lo=0.0, hi=1.0, lo_open=True, doc="Relative tolerance of a target."
    )


@dataclass(frozen=True, kw_only=True)
class PackingSpec:
    """``[packing]``: the kind of packing and its resolution (the specimens set the size)."""

    kind: str = spec(
        "random", kind="str", choices=("random", "triangular"), doc="Random or a lattice."
    )
    radius_min: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Random: smallest radius."
    )
    radius_max: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Random: largest radius."
    )
    radius: float | None = spec(
        None, kind="float", unit="m", lo=0.0, lo_open=True, doc="Triangular: disk radius."
    )
    bond_gap: float | None = spec(
        None, kind="float", lo=0.0, hi=1.0, doc="Bonding gap (default that of the kind)."
    )


@dataclass(frozen=True, kw_only=True)
class RockSpec:
    """``[rock]``: the rock's mass and the sheet thickness."""

    density: float = spec(
        kind="float", unit="kg/m^3", lo=0.0, lo_open=True, doc="Mass per volume of the rock."
    )
    thickness: float = spec(1.0, kind="float", unit="m", lo=0.0, lo_open=True, doc="Thickness.")


@dataclass(frozen=True, kw_only=True)
class BondSpec:
    """``[bonds]``: bond settings kept fixed by the search."""

    friction_angle: float = spec(
        30.0, kind="float", unit="deg", lo=0.0, hi=90.0, hi_open=True, doc="Bond friction phi."
    )
    moment_factor: float = spec(0.0, kind="float", lo=0.0, hi=1.0, doc="alpha of the yield law.")
    rotational_stiffness_ratio: float = spec(1.0, kind="float", lo=0.0, doc="Kr / Ks.")
    damping_ratio: float = spec(
        0.0, kind="float", lo=0.0, hi=1.0, doc="Bond viscosity, fraction of critical damping."
    )


@dataclass(frozen=True, kw_only=True)
class SpecimenSpec:
    """``[specimens]``: the laboratory specimens, sizes in mean disk diameters."""

    ucs_width: float = spec(16.0, kind="float", lo=4.0, doc="UCS specimen width [diameters].")
    ucs_height: float = spec(32.0, kind="float", lo=4.0, doc="UCS specimen height [diameters].")
    brazilian_diameter: float = spec(
        24.0, kind="float", lo=8.0, doc="Brazilian disc diameter [diameters]."
    )
    brazilian_discs: int = spec(3, kind="int", lo=1, doc="Discs (packings) averaged.")
    confining: tuple = spec(
        (), kind="floats", unit="Pa", lo=0.0, lo_open=True,
        doc="Confining stresses of the biaxial tests of the verification run.",
    )  # fmt: skip
    strain_rate: float = spec(
        0.25, kind="float", unit="1/s", lo=0.0, lo_open=True, doc="Compression strain rate."
    )
    brazilian_strain_rate: float = spec(
        0.1, kind="float", unit="1/s", lo=0.0, lo_open=True, doc="Brazilian platen rate / D."
    )
    ucs_stop_fraction: float = spec(
        0.5, kind="float", lo=0.0, hi=1.0, lo_open=True, hi_open=True,
        doc="The UCS test ends at a drop of the stress below this fraction of its running "
        "peak, and reads the UCS there (0.95: at the first failure).",
    )  # fmt: skip
    seed: int = spec(0, kind="int", lo=0, doc="Seed of the packings (disc k: seed + k).")


@dataclass(frozen=True, kw_only=True)
class SearchSpec:
    """``[search]``: the search's limits."""

    max_iterations: int = spec(6, kind="int", lo=1, doc="Search points of each stage.")
    refinements: int = spec(
        2, kind="int", lo=0, doc="Re-measures at the scaled strengths (see the method)."
    )


@dataclass(frozen=True, kw_only=True)
class CalibrationSpec:
    """A whole targets file (docs/calibration.md)."""

    name: str = spec("calibration", kind="str", doc="Name of the calibration.")
    targets: object = spec(kind="table", cls=Targets, doc="The properties to reach.")
    packing: object = spec(kind="table", cls=PackingSpec, doc="The packing.")
    rock: object = spec(kind="table", cls=RockSpec, doc="Density and thickness.")
    bonds: object = spec(BondSpec(), kind="table", cls=BondSpec, doc="Fixed bond settings.")
    contacts: object = spec(
        sc.Contacts(), kind="table", cls=sc.Contacts, doc="Contact law of separated pairs."
    )
    grains: object = spec(None, kind="table", cls=sc.Grains, doc="Macro-particles.")
    specimens: object = spec(
        SpecimenSpec(), kind="table", cls=SpecimenSpec, doc="Laboratory specimens."
    )
    search: object = spec(SearchSpec(), kind="table", cls=SearchSpec, doc="Search limits.")

    @property
    def mean_radius(self) -> float:
        """Mean disk radius [m] of the packing."""
        p = self.packing
        return p.radius if p.kind == "triangular" else 0.5 * (p.radius_min + p.radius_max)


_REFERENCE_SECTIONS = (
    ("(top level)", None),
    ("[targets]", Targets),
    ("[packing]", PackingSpec),
    ("[rock]", RockSpec),
    ("[bonds]", BondSpec),
    ("[specimens]", SpecimenSpec),
    ("[search]", SearchSpec),
)


def targets_reference_markdown() -> str:
    """The field reference of a targets file (docs/calibration.md), from the declarations.

    ``[contacts]`` and ``[grains]`` are the scene file's tables (docs/scenes.md).
    """
    out = []
    for title, cls in _REFERENCE_SECTIONS:
        out.append(f"### `{title}`")
        out.append("")
        if cls is None:
            out.append('`name` (string, default "calibration"): names the calibration.')
        else:
            out.append((cls.__doc__ or "").strip().splitlines()[0])
            out.append("")
            out.extend(sc._section_rows(cls))
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def parse_targets(text: str, source: str | None = None) -> CalibrationSpec:
    """Parse and check a targets file (TOML ``text``); `SceneError` names the bad key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("", f"not a valid TOML file: {exc}", source) from None
    try:
        spec_ = sc._table("", data, CalibrationSpec)
        p = spec_.packing
        if p.kind == "random":
            for key in ("radius_min", "radius_max"):
                if getattr(p, key) is None:
                    raise SceneError(f"packing.{key}", "missing (required for a random packing)")
            if p.radius_max < p.radius_min:
                raise SceneError("packing.radius_max", "must be >= packing.radius_min")
        elif p.radius is None:
            raise SceneError("packing.radius", "missing (required for a triangular lattice)")
        if p.kind == "triangular" and spec_.targets.poisson > 1.0 / 3.0:
            raise SceneError(
                "targets.poisson", "must be <= 1/3 on a triangular lattice (plane stress)"
            )
    except SceneError as exc:
        if source and exc.source is None:
            raise SceneError(exc.key, exc.reason, source) from None
        raise
    return spec_


def load_targets(path: str) -> CalibrationSpec:
    """Read and check a targets file."""
    with open(path, encoding="utf-8") as fh:
        return parse_targets(fh.read(), path)


# ---------------------------------------------------------------------------------------------
# the result


@dataclass
class Calibration:
    """The calibrated micro parameters and how they were found.

    ``material`` is the calibrated `coupling.scene.MicroMaterial` (bond ``Kn, Ks, Kr`` [N/m],
    particle density [kg/m^3], ``f_T, C`` [N]); ``rock`` the `coupling.labtests.Rock` it makes
    with the packing, contacts and grains. ``records``: one dict per target, ``{property,
    target, achieved, relative_error}`` from the fresh verification run (``achieved`` in SI;
    the strength ratio and the friction angle [deg] included). ``verification``: the
    `coupling.labtests.LabResult` of that run by test (``"ucs"``, ``"brazilian"`` list,
    ``"biaxial"`` list). ``history``: every search point, one dict each (stage, parameters,
    measures). ``notes``: what could not be reached and why. ``simulations`` counts the lab
    tests run, ``wall_seconds`` the whole calibration. ``rate_changes``: the relative change of
    the UCS and of the first disc's Brazilian strength when the verification run repeats them
    at half the loading rate (the quasi-static check: within `QUASI_STATIC_TOLERANCE`).
    """

    spec: CalibrationSpec
    material: sc.MicroMaterial
    rock: labtests.Rock
    records: list
    verification: dict
    history: list
    notes: list
    simulations: int
    wall_seconds: float
    rate_changes: dict = field(default_factory=dict)

    def quasi_static(self) -> bool:
        """Whether halving the loading rate moved each verified peak within tolerance."""
        return all(_quasi_static(v) for v in self.rate_changes.values())

    def passed(self) -> bool:
        """Whether every target is within the targets' tolerance, in quasi-static tests."""
        tol = self.spec.targets.tolerance
        within = all(abs(r["relative_error"]) <= tol for r in self.records)
        return within and self.quasi_static()

    def json_records(self) -> str:
        """The records as JSON (one object per target)."""
        return json.dumps(self.records, indent=2)

    def table(self) -> str:
        """A plain-text table of the targets against the verification run."""
        lines = [f"{'property':<22} {'target':>12} {'achieved':>12} {'rel. error':>11}"]
        for r in self.records:
            lines.append(
                f"{r['property']:<22} {r['target']:>12.4g} {r['achieved']:>12.4g} "
                f"{r['relative_error']:>+11.4f}"
            )
        for name, change in self.rate_changes.items():
            verdict = "ok" if _quasi_static(change) else "NOT quasi-static"
            lines.append(f"{name} at half the loading rate: {change:+.4f} ({verdict})")
        return "\n".join(lines)


def material_toml(cal: Calibration) -> str:
    """The calibrated set as scene-file tables (docs/scenes.md): ``[material]``, ``[contacts]``.

    With the packing it was calibrated for as a comment; ``[grains]`` when it has grains. Paste
    into a scene whose ``[packing]`` has the same kind and radii.
    """
    p = cal.spec.packing
    if p.kind == "random":
        where = f'kind = "random", radius_min = {p.radius_min!r}, radius_max = {p.radius_max!r}'
    else:
        where = f'kind = "triangular", radius = {p.radius!r}'
    gap = cal.rock.packing.bond_gap
    lines = [
        f"# calibrated by plm calibrate ({cal.spec.name}) for [packing] {where}, "
        f"bond_gap = {gap!r}, thickness {cal.spec.rock.thickness!r} m",
        f"# targets: {json.dumps({r['property']: r['target'] for r in cal.records})}",
        "",
    ]
    sc._write_table(lines, "material", cal.material)
    sc._write_table(lines, "contacts", cal.rock.contacts)
    if cal.rock.grains is not None:
        sc._write_table(lines, "grains", cal.rock.grains)
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------------------------------------
# running lab tests on Dask


def _on_one_thread(f, args, kwargs):
    """``f(*args, **kwargs)`` with numba on one thread (a lab test as a Dask task)."""
    from .sweep import numba_threads_set

    with numba_threads_set(1):
        return f(*args, **kwargs)


class _Runner:
    """Runs lab tests: in this process (``workers = 0``) or as tasks on a Dask cluster."""

    def __init__(self, workers: int | None, scheduler: str | None = None, client=None):
        self.count = 0
        self.client, self.cluster = client, None
        if client is None and workers != 0:
            from .sweep import _cluster_client

            self.client, self.cluster = _cluster_client(workers, scheduler, dashboard=False)

    def run(self, calls: list) -> list:
        """``calls``: ``(function, args, kwargs)``; returns their results in order."""
        self.count += len(calls)
        if self.client is None:
            return [f(*a, **kw) for f, a, kw in calls]
        futures = [self.client.submit(_on_one_thread, f, a, kw, pure=False) for f, a, kw in calls]
        return self.client.gather(futures)

    def close(self) -> None:
        if self.cluster is not None:
            self.client.close()
            self.cluster.close()


# ---------------------------------------------------------------------------------------------
# the calibration


def _packing_table(spec_: CalibrationSpec):
    p = spec_.packing
    if p.kind == "random":
        from particle_lattice.geometry.random_packing import RECOMMENDED_BOND_GAP

        gap = RECOMMENDED_BOND_GAP if p.bond_gap is None else p.bond_gap
        return sc.RandomPacking(
            width=1.0, height=1.0, radius_min=p.radius_min, radius_max=p.radius_max, bond_gap=gap
        )
    gap = 1e-6 if p.bond_gap is None else p.bond_gap
    return sc.LatticePacking(kind="triangular", radius=p.radius, nx=2, ny=2, bond_gap=gap)


def _particle_density(spec_: CalibrationSpec, rock: labtests.Rock, width, height) -> float:
    """Density of the disks [kg/m^3] that gives the rock's mass per volume in the specimen.

    The rock's density over the packing fraction of the UCS specimen (the disks' area over
    ``width x height``, which the random packing fills).
    """
    pk = labtests.rectangle_specimen(rock, width, height)
    fraction = float(np.sum(np.pi * pk.radius**2)) / (width * height)
    return spec_.rock.density / fraction


class _Stage:
    """The tests of one parameter set: a UCS test and the Brazilian discs."""

    def __init__(self, spec_: CalibrationSpec, runner: _Runner):
        self.spec, self.runner = spec_, runner
        d = 2.0 * spec_.mean_radius
        s = spec_.specimens
        self.width, self.height = s.ucs_width * d, s.ucs_height * d
        self.diameter = s.brazilian_diameter * d

    def ucs_call(self, rock, **kw):
        s = self.spec.specimens
        kw = dict(strain_rate=s.strain_rate, stop_fraction=s.ucs_stop_fraction, **kw)
        return (labtests.uniaxial_compression, (rock, self.width, self.height), kw)

    def brazilian_calls(self, rock):
        s = self.spec.specimens
        return [
            (labtests.brazilian_disc, (replace(rock, seed=s.seed + k), self.diameter),
             dict(strain_rate=s.brazilian_strain_rate))
            for k in range(s.brazilian_discs)
        ]  # fmt: skip

    def strengths(self, rocks: list) -> list:
        """``(ucs result, [brazilian results])`` for each rock, all run at once."""
        calls = []
        for rock in rocks:
            calls.append(self.ucs_call(rock))
            calls += self.brazilian_calls(rock)
        out = self.runner.run(calls)
        n = 1 + self.spec.specimens.brazilian_discs
        return [(out[k * n], out[k * n + 1 : (k + 1) * n]) for k in range(len(rocks))]


def _elastic_rock(rock: labtests.Rock) -> labtests.Rock:
    return rock.with_material(tensile_force=math.inf, cohesion_force=math.inf)


def _root_search(f, points: dict, tol: float, max_new: int, lo: float, hi: float) -> dict:
    """Search a root of a monotone ``f`` from measured ``points`` ``{x: f(x)}`` (two or more).

    Until two neighbouring points bracket the root, a secant through the two points of
    smallest ``|f|`` (clamped to ``[lo, hi]``); then regula falsi on the bracket, Illinois
    style (an end kept twice in a row has its value halved). Stops when a point has
    ``|f| <= tol``, after ``max_new`` new points, or when the next point was measured already
    (a limit reached: out of reach). Returns ``points`` with the new ones added.
    """
    halved, kept = {}, None
    for _ in range(max_new):
        if min(abs(v) for v in points.values()) <= tol:
            break
        xs = sorted(points)
        bracket = [(a, b) for a, b in zip(xs, xs[1:], strict=False) if points[a] * points[b] < 0]
        if bracket:
            a, b = bracket[0]  # f is monotone: one sign change
            fa, fb = halved.get(a, points[a]), halved.get(b, points[b])
            x = (a * fb - b * fa) / (fb - fa)
        else:
            (x1, f1), (x0, f0) = sorted(points.items(), key=lambda p: abs(p[1]))[:2]
            x = x1 - f1 * (x1 - x0) / (f1 - f0) if f1 != f0 else 2.0 * x1 - x0
            x = min(max(x, lo), hi)
        if any(abs(x - p) <= 1e-9 * max(1.0, abs(p)) for p in points):
            break
        points[x] = fx = f(x)
        if bracket:
            end = b if fx * points[a] > 0 else a  # the end the new point does not replace
            if end == kept:
                halved[end] = 0.5 * halved.get(end, points[end])
            kept = end
    return points


def calibrate(
    spec_: CalibrationSpec,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
    progress=None,
) -> Calibration:
    """Calibrate the bond micro parameters to ``spec_``'s targets (see the module docstring).

    ``workers``: Dask LocalCluster workers (default one per core; 0 runs every test in this
    process); ``scheduler``: the address of an existing Dask scheduler; ``client``: an
    existing `dask.distributed.Client`. ``progress`` is called with one line per search point.
    """
    t_start = time.perf_counter()
    say = progress or (lambda line: None)
    runner = _Runner(workers, scheduler, client)
    try:
        return _calibrate(spec_, runner, say, t_start)
    finally:
        runner.close()


def _calibrate(spec_: CalibrationSpec, runner: _Runner, say, t_start) -> Calibration:
    tg, bs, r_mean = spec_.targets, spec_.bonds, spec_.mean_radius
    thickness = spec_.rock.thickness
    history: list[dict] = []
    notes: list[str] = []
    stage = _Stage(spec_, runner)
    # closed-form start (exact on the triangular lattice, up to its edges)
    nu0 = tg.poisson if spec_.packing.kind == "triangular" else min(tg.poisson, 0.3)
    micro = solid.triangular_micro_parameters(
        tg.young, nu0, spec_.rock.density, tg.tensile_strength, tg.tensile_strength,
        bs.friction_angle, r_mean, thickness,
        rotational_stiffness_ratio=bs.rotational_stiffness_ratio,
    )  # fmt: skip
    base = sc.MicroMaterial(
        normal_stiffness=micro.kn, shear_stiffness=micro.ks, rotational_stiffness=micro.kr,
        density=micro.particle_density, tensile_force=micro.tensile_force,
        cohesion_force=micro.cohesion_force, friction_angle=bs.friction_angle,
        moment_factor=bs.moment_factor, damping_ratio=bs.damping_ratio,
    )  # fmt: skip
    rock = labtests.Rock(base, _packing_table(spec_), spec_.grains, spec_.contacts,
                         thickness, spec_.specimens.seed)  # fmt: skip
    if spec_.packing.kind == "random":
        density = _particle_density(spec_, rock, stage.width, stage.height)
        rock = rock.with_material(density=density)
    rock = _elastic_stage(spec_, rock, stage, history, notes, say)
    # ---- strengths: the ratio C / f_T, then the scale
    rock = _strength_stage(spec_, rock, stage, history, notes, say)
    # ---- the fresh verification run
    say("verification run")
    braz_calls = stage.brazilian_calls(rock)
    fn, args, kw = braz_calls[0]
    braz_calls[0] = (fn, args, dict(kw, check_rate=True))
    calls = [stage.ucs_call(rock, check_rate=True)] + braz_calls
    w, h = stage.width, stage.height
    calls += [(labtests.biaxial_compression, (rock, w, h, s3),
               dict(strain_rate=spec_.specimens.strain_rate))
              for s3 in spec_.specimens.confining]  # fmt: skip
    out = runner.run(calls)
    runner.count += 2  # the UCS test and disc 0 ran again at half the rate
    nd = spec_.specimens.brazilian_discs
    ucs, braz, biax = out[0], out[1 : 1 + nd], out[1 + nd :]
    sigma_t = float(np.mean([b.peak_stress for b in braz]))
    records = [
        _record("young", tg.young, ucs.young),
        _record("poisson", tg.poisson, ucs.poisson),
        _record("tensile_strength", tg.tensile_strength, sigma_t),
        _record("ucs", tg.ucs, ucs.peak_stress),
        _record("strength_ratio", tg.ucs / tg.tensile_strength, ucs.peak_stress / sigma_t),
    ]
    if spec_.specimens.confining:
        env = labtests.strength_envelope([ucs, *biax])
        if tg.friction_angle is not None:
            records.append(_record("friction_angle", tg.friction_angle, env.friction_angle))
        else:
            notes.append(f"friction angle of the biaxial peaks: {env.friction_angle:.1f} deg")
    elif tg.friction_angle is not None:
        notes.append("targets.friction_angle needs specimens.confining stresses: not measured")
    rate_changes = {"ucs": float(ucs.peak_change_half_rate),
                    "tensile_strength (disc 0)": float(braz[0].peak_change_half_rate)}  # fmt: skip
    for name, change in rate_changes.items():
        if not _quasi_static(change):
            notes.append(
                f"{name} changed by {change:+.1%} at half the loading rate (quasi-static within "
                f"{QUASI_STATIC_TOLERANCE:.0%}): lower [specimens] strain_rate or "
                "brazilian_strain_rate, or read the peak differently (ucs_stop_fraction)"
            )
    scatter = float(np.std([b.peak_stress for b in braz]) / sigma_t) if nd > 1 else 0.0
    notes.append(f"Brazilian strength scatter over {nd} discs: {scatter:.1%} (std / mean)")
    return Calibration(
        spec_, rock.material, rock, records,
        {"ucs": ucs, "brazilian": list(braz), "biaxial": list(biax)}, history, notes,
        runner.count, time.perf_counter() - t_start, rate_changes,
    )  # fmt: skip


def _record(prop: str, target: float, achieved: float) -> dict:
    return {"property": prop, "target": float(target), "achieved": float(achieved),
            "relative_error": float(achieved / target - 1.0)}  # fmt: skip


def _elastic_stage(spec_, rock, stage: _Stage, history, notes, say) -> labtests.Rock:
    """Ks / Kn by regula falsi on Poisson's ratio, then Kn scaled to the target E.

    On the triangular lattice ``Ks / Kn`` is the closed form's and one elastic test scales
    ``Kn``: the lab test's stress over the caliper width reads the lattice's E low by its
    edges (docs/calibration.md), and the calibrated E is the one the lab test measures.
    """
    tg, kr_ratio = spec_.targets, spec_.bonds.rotational_stiffness_ratio
    kn = rock.material.normal_stiffness

    def with_ratio(ratio: float) -> labtests.Rock:
        return rock.with_material(shear_stiffness=ratio * kn,
                                  rotational_stiffness=kr_ratio * ratio * kn)  # fmt: skip

    def measure(ratios):
        calls = [
            stage.ucs_call(_elastic_rock(with_ratio(q)), max_strain=ELASTIC_STRAIN) for q in ratios
        ]
        out = stage.runner.run(calls)
        for q, res in zip(ratios, out, strict=True):
            history.append({"stage": "elastic", "shear_ratio": q, "young": res.young,
                            "poisson": res.poisson})  # fmt: skip
            say(f"elastic: Ks/Kn = {q:.4g}: E = {res.young / 1e9:.4g} GPa, nu = {res.poisson:.4f}")
        return out

    if spec_.packing.kind == "triangular":
        q = rock.material.shear_stiffness / kn
        res = measure([q])[0]
        scale = tg.young / res.young
        return rock.with_material(
            normal_stiffness=scale * kn, shear_stiffness=scale * q * kn,
            rotational_stiffness=scale * rock.material.rotational_stiffness,
        )  # fmt: skip
    lo, hi = 0.05, 1.0
    r_lo, r_hi = measure([lo, hi])
    f_lo, f_hi = r_lo.poisson - tg.poisson, r_hi.poisson - tg.poisson
    results = {lo: r_lo, hi: r_hi}
    if f_lo * f_hi > 0:
        q = lo if abs(f_lo) < abs(f_hi) else hi
        notes.append(
            f"Poisson's ratio {tg.poisson:g} is out of this packing's reach with Ks/Kn in "
            f"[{lo}, {hi}] (nu = {r_lo.poisson:.3f} to {r_hi.poisson:.3f}); Ks/Kn = {q:g} kept"
        )
    else:

        def f(q):
            results[q] = measure([q])[0]
            return results[q].poisson - tg.poisson

        pts = _root_search(f, {lo: f_lo, hi: f_hi}, 0.1 * tg.tolerance * tg.poisson,
                           spec_.search.max_iterations, lo, hi)  # fmt: skip
        q = min(pts, key=lambda x: abs(pts[x]))
    scale = tg.young / results[q].young
    return rock.with_material(
        normal_stiffness=scale * kn, shear_stiffness=scale * q * kn,
        rotational_stiffness=scale * kr_ratio * q * kn,
    )  # fmt: skip


def _strength_stage(spec_, rock, stage: _Stage, history, notes, say) -> labtests.Rock:
    """C / f_T by a secant in logarithms on UCS / sigma_t, then both scaled to sigma_t."""
    tg = spec_.targets
    target_ratio = tg.ucs / tg.tensile_strength
    f_t = rock.material.tensile_force
    points = {}

    def with_lambda(lam: float) -> labtests.Rock:
        return rock.with_material(tensile_force=f_t, cohesion_force=lam * f_t)

    def measure(lams):
        out = stage.strengths([with_lambda(q) for q in lams])
        for q, (ucs, braz) in zip(lams, out, strict=True):
            st = float(np.mean([b.peak_stress for b in braz]))
            points[q] = (ucs.peak_stress, st)
            history.append({"stage": "strength", "cohesion_ratio": q, "ucs": ucs.peak_stress,
                            "tensile_strength": st, "ratio": ucs.peak_stress / st})  # fmt: skip
            say(f"strength: C/f_T = {q:.4g}: UCS = {ucs.peak_stress / 1e6:.4g} MPa, "
                f"sigma_t = {st / 1e6:.4g} MPa, ratio {ucs.peak_stress / st:.3g}")  # fmt: skip
        return [math.log(points[q][0] / points[q][1] / target_ratio) for q in lams]

    tol = 0.5 * tg.tolerance  # on log(ratio / target): about relative
    lo_lim, hi_lim = math.log(0.25), math.log(64.0)
    start = (math.log(4.0), math.log(16.0))
    _root_search(lambda x: measure([math.exp(x)])[0],
                 dict(zip(start, measure([4.0, 16.0]), strict=True)), tol,
                 spec_.search.max_iterations, lo_lim, hi_lim)  # fmt: skip
    best = min(points, key=lambda q: abs(math.log(points[q][0] / points[q][1] / target_ratio)))
    ucs, st = points[best]
    if abs(ucs / st / target_ratio - 1.0) > tg.tolerance:
        measured = ", ".join(f"{q:.3g}: {u / s:.3g}" for q, (u, s) in sorted(points.items()))
        notes.append(
            f"the strength ratio {target_ratio:.3g} was not reached: closest {ucs / st:.3g} at "
            f"C/f_T = {best:.3g} (C/f_T: ratio {measured})"
        )
    # Refine: the scaling law is exact for the bonds but not for the contacts, which close at
    # fixed gaps; re-measure at the scaled strengths, rescale f_T on the tensile error and move
    # C / f_T along the measured slope of log(ratio) against log(C / f_T).
    lams = sorted(points)
    k = max(1, min(len(lams) - 1, int(np.searchsorted(lams, best))))
    (l0, (u0, s0)), (l1, (u1, s1)) = (lams[k - 1], points[lams[k - 1]]), (lams[k], points[lams[k]])
    slope = math.log((u1 / s1) / (u0 / s0)) / math.log(l1 / l0)
    scale, lam = tg.tensile_strength / st, best
    for _ in range(spec_.search.refinements):
        ucs_res, braz = stage.strengths([rock.with_material(
            tensile_force=scale * f_t, cohesion_force=scale * lam * f_t)])[0]  # fmt: skip
        st = float(np.mean([b.peak_stress for b in braz]))
        ratio = ucs_res.peak_stress / st
        history.append({"stage": "refine", "cohesion_ratio": lam, "scale": scale,
                        "ucs": ucs_res.peak_stress, "tensile_strength": st,
                        "ratio": ratio})  # fmt: skip
        say(f"refine: C/f_T = {lam:.4g}, f_T = {scale * f_t:.4g} N: UCS = "
            f"{ucs_res.peak_stress / 1e6:.4g} MPa, sigma_t = {st / 1e6:.4g} MPa")  # fmt: skip
        err_t, err_r = st / tg.tensile_strength - 1.0, ratio / target_ratio - 1.0
        if max(abs(err_t), abs(err_r)) <= 0.5 * tg.tolerance:
            break
        scale *= tg.tensile_strength / st
        if slope > 0.05 and abs(err_r) > 0.5 * tg.tolerance:
            lam *= math.exp(-math.log(ratio / target_ratio) / slope)
    return rock.with_material(tensile_force=scale * f_t, cohesion_force=scale * lam * f_t)


# ---------------------------------------------------------------------------------------------
# plot


def plot_calibration(cal: Calibration, path: str) -> str:
    """The search as a PNG at ``path``; returns ``path``.

    Poisson's ratio against ``Ks / Kn`` and UCS / sigma_t against ``C / f_T``, the targets
    dashed and the verification run marked.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    el = [h for h in cal.history if h["stage"] == "elastic"]
    st = [h for h in cal.history if h["stage"] == "strength"]
    tg = cal.spec.targets
    if el:
        order = np.argsort([h["shear_ratio"] for h in el])
        a1.plot([el[k]["shear_ratio"] for k in order], [el[k]["poisson"] for k in order], "o-")
        a1.axhline(tg.poisson, ls="--", c="k", lw=0.8, label="target")
        kn = cal.material.normal_stiffness
        a1.plot([cal.material.shear_stiffness / kn], [cal.verification["ucs"].poisson], "r*",
                ms=12, label="verification run")  # fmt: skip
        a1.set_xlabel("Ks / Kn")
        a1.set_ylabel("Poisson's ratio (uniaxial test)")
        a1.legend()
    else:
        a1.text(0.5, 0.5, "triangular lattice: closed form", ha="center", transform=a1.transAxes)
    order = np.argsort([h["cohesion_ratio"] for h in st])
    a2.semilogx([st[k]["cohesion_ratio"] for k in order], [st[k]["ratio"] for k in order], "o-")
    rf = [h for h in cal.history if h["stage"] == "refine"]
    if rf:
        a2.plot([h["cohesion_ratio"] for h in rf], [h["ratio"] for h in rf], "x", c="tab:green",
                ms=9, label="refinements")  # fmt: skip
    a2.axhline(tg.ucs / tg.tensile_strength, ls="--", c="k", lw=0.8, label="target")
    m = cal.material
    ratio = [r["achieved"] for r in cal.records if r["property"] == "strength_ratio"][0]
    a2.plot([m.cohesion_force / m.tensile_force], [ratio], "r*", ms=12, label="verification run")
    a2.set_xlabel("C / f_T")
    a2.set_ylabel("UCS / Brazilian tensile strength")
    a2.legend()
    fig.suptitle(f"calibration {cal.spec.name}: {cal.simulations} lab tests, "
                 f"{cal.wall_seconds:.0f} s")  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
