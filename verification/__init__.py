"""Verification suite: one case per module, each against an analytic or reference solution.

Every case module defines ``CASE`` (its name, or a tuple of names when one module reports
several closely related cases), and ``run(size="full") -> list[Record]``. ``size`` is
``"small"`` (what pytest runs, seconds) or ``"full"`` (the opt-in size the docstring states).
Run all cases with ``python -m particle_lattice.verification --json PATH`` or ``plm verify``; one
case with ``python -m particle_lattice.verification NAME``.

Record format (docs/design.md, interfaces): ``{case, params, metric, error, tolerance, wall_s,
passed}``. ``passed`` is ``None`` for cases that only report (e.g. measured moduli of random
packings).
"""

from ._harness import CASE_MODULES, Record, all_cases, run_cases, timed

__all__ = ["CASE_MODULES", "Record", "all_cases", "run_cases", "timed"]
