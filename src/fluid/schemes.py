"""Time-stepping schemes of `DarcyFlow`: explicit, the seed's diagonal scheme, implicit theta.

A scheme is a small frozen description; `DarcyFlow.advance` carries it out. All three move
fluid mass between nodes with the flow operator (docs/design.md, fluid) and get the pressure back
from the equation of state.

- `Explicit`: forward Euler, conditionally stable. The stable step comes from Gershgorin's
  theorem per node (`DarcyFlow.stable_time_step`); a requested step above it is sub-cycled
  into equal substeps (``subcycle=True``) or refused with a ValueError naming both steps.
  Mass balance to round-off.
- `Diagonal`: the seed's scheme: each node's own pressure implicit, its neighbours frozen at
  the old values. Unconditionally bounded where all conductances are >= 0, first order, and
  not conservative (the two ends of a side see different flows): its balance defect is
  reported, not hidden.
- `Theta`: ``theta = 1`` backward Euler, ``theta = 1/2`` Crank-Nicolson, with a sparse LU
  factorisation (SuperLU) reused while the mesh, permeability, pore volume, step and
  prescribed-pressure set are unchanged; Newton iterations for a gas. Balance to solver
  tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["BACKWARD_EULER", "CRANK_NICOLSON", "Diagonal", "Explicit", "Theta"]


@dataclass(frozen=True)
class Explicit:
    """Forward Euler with the Gershgorin stable step.

    Parameters
    ----------
    safety : float
        Fraction of the stable step used per substep, in (0, 1].
    subcycle : bool
        True: a step above ``safety`` times the limit is split into equal substeps; False: it
        raises ValueError.
    check_limit : bool
        False runs every requested step as one substep whatever the limit: for stability
        studies only (`verification.darcy_stability`), an explicit opt-out, never a default.
    limit : {"gershgorin", "spectral"}
        How the stable step is predicted (`DarcyFlow.stable_time_step`): the per-node
        Gershgorin bound (default) or the sharper Lanczos estimate.
    """

    safety: float = 0.9
    subcycle: bool = True
    check_limit: bool = True
    limit: str = "gershgorin"

    def __post_init__(self):
        if not (np.isfinite(self.safety) and 0 < self.safety <= 1):
            raise ValueError(f"Explicit.safety must be in (0, 1], got {self.safety!r}")
        if self.limit not in ("gershgorin", "spectral"):
            raise ValueError(
                f"Explicit.limit must be 'gershgorin' or 'spectral', got {self.limit!r}"
            )


@dataclass(frozen=True)
class Diagonal:
    """The seed's diagonal scheme (own node implicit, neighbours frozen).

    Parameters
    ----------
    max_step : float or None
        Largest substep [s] (> 0); None: one substep per `DarcyFlow.advance` call.
    tol : float
        Relative tolerance of the per-node Newton solve (gas only), in (0, 1e-3].
    """

    max_step: float | None = None
    tol: float = 1e-13

    def __post_init__(self):
        _check_max_step("Diagonal", self.max_step)
        if not (0 < self.tol <= 1e-3):
            raise ValueError(f"Diagonal.tol must be in (0, 1e-3], got {self.tol!r}")


@dataclass(frozen=True)
class Theta:
    """Implicit theta scheme with a sparse direct solve.

    Parameters
    ----------
    theta : float
        Implicitness in [1/2, 1]: 1 backward Euler (L-stable), 1/2 Crank-Nicolson (second
        order, A-stable but not damping: a pressure step rings).
    max_step : float or None
        Largest substep [s] (> 0); None: one substep per `DarcyFlow.advance` call.
    newton_tol : float
        Gas: Newton stops when every relative pressure update is below it, in (0, 1e-3].
    max_newton : int
        Gas: iteration limit (>= 1); not converging raises RuntimeError.
    """

    theta: float = 1.0
    max_step: float | None = None
    newton_tol: float = 1e-12
    max_newton: int = 40

    def __post_init__(self):
        if not (0.5 <= self.theta <= 1.0):
            raise ValueError(f"Theta.theta must be in [0.5, 1], got {self.theta!r}")
        _check_max_step("Theta", self.max_step)
        if not (0 < self.newton_tol <= 1e-3):
            raise ValueError(f"Theta.newton_tol must be in (0, 1e-3], got {self.newton_tol!r}")
        if int(self.max_newton) != self.max_newton or self.max_newton < 1:
            raise ValueError(f"Theta.max_newton must be an integer >= 1, got {self.max_newton!r}")


def _check_max_step(owner, value):
    if value is not None and not (np.isfinite(value) and value > 0):
        raise ValueError(f"{owner}.max_step must be a finite number > 0 [s] or None, got {value!r}")


BACKWARD_EULER = Theta(1.0)
CRANK_NICOLSON = Theta(0.5)
