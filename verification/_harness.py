"""Registry, record type and runner for the verification cases."""

from __future__ import annotations

import importlib
import json
import math
import time
from collections.abc import Iterable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

# Module names under ``verification``; each defines CASE and run(size).
CASE_MODULES: tuple[str, ...] = (
    "patch_triangular",
    "patch_square",
    "patch_random",
    "periodic_cell",
    "wave_speed",
    "energy_conservation",
    "time_step_limit",
    "hard_cases_solid",
    "darcy_operator_identity",
    "darcy_radial_steady",
    "darcy_transient_step",
    "darcy_stability",
    "hard_cases_fluid",
    "sliding_block",
    "normal_impact",
    "brazilian_disc",
    "uniaxial_compression",
    "energy_balance",
    "terzaghi",
    "coupled_balance",
    "coupled_stability",
    "lame_borehole",
    "mandel",
    "sneddon_crack",
    "cavity_wave",
)


@dataclass
class Record:
    """One verification result.

    Parameters
    ----------
    case : str
        Case name (e.g. ``"patch_triangular"``).
    params : dict
        What was run (sizes, loads, step sizes), JSON-serialisable.
    metric : str
        What ``error`` measures, e.g. ``"max relative stress error"``.
    error : float
        The measured error (or the measured value for report-only records).
    tolerance : float or None
        Pass threshold for ``error``; ``None`` for report-only records.
    wall_s : float
        Wall time of the measurement [s].
    passed : bool or None
        ``error <= tolerance``; ``None`` for report-only records.
    """

    case: str
    params: dict
    metric: str
    error: float
    tolerance: float | None
    wall_s: float
    passed: bool | None = field(default=None)

    def __post_init__(self):
        if self.passed is None and self.tolerance is not None:
            self.passed = bool(math.isfinite(self.error) and self.error <= self.tolerance)

    def as_dict(self) -> dict:
        """Return the record as a JSON-serialisable dict."""
        return asdict(self)


@contextmanager
def timed():
    """Context manager yielding a dict whose ``"wall_s"`` is set on exit [s]."""
    out = {"wall_s": 0.0}
    t0 = time.perf_counter()
    try:
        yield out
    finally:
        out["wall_s"] = time.perf_counter() - t0


def all_cases() -> list[str]:
    """All case modules, in suite order.

    Every registered module must import: a missing one raises (a suite that silently drops a
    case would pass without running it).
    """
    for mod in CASE_MODULES:
        importlib.import_module(f"particle_lattice.verification.{mod}")
    return list(CASE_MODULES)


def run_cases(names: Iterable[str] | None = None, size: str = "full") -> list[Record]:
    """Run the named case modules (all by default) and return their records."""
    if size not in ("small", "full"):
        raise ValueError(f"size must be 'small' or 'full', got {size!r}")
    records: list[Record] = []
    for mod in names or all_cases():
        if mod not in CASE_MODULES:
            raise ValueError(f"unknown verification case {mod!r}; known cases: {CASE_MODULES}")
        module = importlib.import_module(f"particle_lattice.verification.{mod}")
        records.extend(module.run(size=size))
    return records


def format_table(records: list[Record]) -> str:
    """Format records as a fixed-width text table."""
    lines = [f"{'case':<28} {'metric':<48} {'error':>11} {'tol':>9} {'wall_s':>8} result"]
    for r in records:
        tol = "-" if r.tolerance is None else f"{r.tolerance:.1e}"
        res = "report" if r.passed is None else ("PASS" if r.passed else "FAIL")
        lines.append(
            f"{r.case:<28} {r.metric[:48]:<48} {r.error:>11.3e} {tol:>9} {r.wall_s:>8.2f} {res}"
        )
    return "\n".join(lines)


def records_json(records: list[Record]) -> str:
    """The records as a JSON list (text)."""
    return json.dumps([r.as_dict() for r in records], indent=1, default=float)
