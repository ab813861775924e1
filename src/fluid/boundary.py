"""Boundary conditions: prescribed pressure, prescribed inflow; no-flow is the default.

A node that carries neither condition exchanges fluid only with its mesh neighbours: the
natural no-flow condition on every free boundary, hole wall and the outer boundary. A value
may be a constant or a function of time ``f(t) -> float`` (``t`` [s]), e.g. `BoreholePressure`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from particle_lattice.geometry.mesh import as_node_indices

__all__ = ["BoreholePressure", "InflowBC", "PressureBC"]


@dataclass(frozen=True)
class BoreholePressure:
    """Borehole pressure history: instant rise to a peak, then linear decay (seed Fig. 14).

    ``p(t) = ambient`` for ``t < fire_time``; ``peak`` at ``fire_time``; then linear down to
    ``ambient`` at ``fire_time + decay_time`` and ``ambient`` after.

    Parameters
    ----------
    peak : float
        Peak pressure [Pa].
    decay_time : float
        Duration of the linear decay [s], > 0.
    ambient : float
        Pressure before firing and after the decay [Pa].
    fire_time : float
        Firing time [s] (delays between holes: 1e-4 s in the seed).
    """

    peak: float
    decay_time: float
    ambient: float = 0.0
    fire_time: float = 0.0

    def __post_init__(self):
        for name in ("peak", "ambient", "fire_time"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not (np.isfinite(self.decay_time) and self.decay_time > 0):
            raise ValueError(f"decay_time must be a finite number > 0 [s], got {self.decay_time!r}")

    def __call__(self, t: float) -> float:
        """Pressure at time ``t`` [Pa]."""
        s = (t - self.fire_time) / self.decay_time
        if s < 0 or s >= 1:
            return float(self.ambient)
        return float(self.peak + (self.ambient - self.peak) * s)


@dataclass(frozen=True)
class PressureBC:
    """Prescribed pressure on a set of nodes.

    Parameters
    ----------
    nodes : array_like of int
        Node indices (at least one; with per-node values, no repeats); integers or
        integral floats (2.7 is refused, not truncated), not a boolean mask.
    pressure : float, array_like or callable
        Pressure [Pa]: a constant, one constant per node of ``nodes`` (e.g. a hydrostatic
        profile), or ``f(t) -> float`` applied to every node.
    """

    nodes: np.ndarray
    pressure: float | np.ndarray | Callable[[float], float]

    def __post_init__(self):
        if callable(self.pressure):
            object.__setattr__(self, "nodes", _node_array("PressureBC.nodes", self.nodes))
            return
        values = np.asarray(self.pressure, dtype=np.float64)
        if values.ndim == 0:
            object.__setattr__(self, "nodes", _node_array("PressureBC.nodes", self.nodes))
            if not np.isfinite(values):
                raise ValueError(
                    f"PressureBC.pressure must be finite or callable, got {self.pressure!r}"
                )
            return
        nodes = as_node_indices("PressureBC.nodes", self.nodes, None).ravel()
        if values.shape != nodes.shape or nodes.size == 0:
            raise ValueError(
                f"PressureBC.pressure per node must have the shape of nodes {nodes.shape}, "
                f"got {values.shape}"
            )
        order = np.argsort(nodes, kind="stable")
        nodes, values = nodes[order], values[order]
        if np.any(np.diff(nodes) == 0):
            raise ValueError("PressureBC.nodes must not repeat when pressures are given per node")
        if not np.all(np.isfinite(values)):
            raise ValueError("PressureBC.pressure values must be finite")
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "pressure", values)

    def value(self, t: float):
        """Pressure at time ``t`` [Pa]: a float, or an array with one value per node."""
        if isinstance(self.pressure, np.ndarray):
            return self.pressure
        v = float(self.pressure(t)) if callable(self.pressure) else float(self.pressure)
        if not np.isfinite(v):
            raise ValueError(f"PressureBC.pressure({t!r}) = {v!r} is not finite")
        return v


@dataclass(frozen=True)
class InflowBC:
    """Prescribed inflow rate into a set of nodes.

    Parameters
    ----------
    nodes : array_like of int
        Node indices (at least one), as for `PressureBC`.
    rate : float or callable
        Total inflow [m^3/s of fluid at its reference density; mass rate = density * rate],
        constant or ``f(t)``; negative for extraction. Split among the nodes by ``weights``.
    weights : array_like, optional
        Non-negative share of each node (default equal shares); normalised to sum 1.
    """

    nodes: np.ndarray
    rate: float | Callable[[float], float]
    weights: np.ndarray | None = None

    def __post_init__(self):
        nodes = _node_array("InflowBC.nodes", self.nodes)
        object.__setattr__(self, "nodes", nodes)
        if self.weights is None:
            w = np.full(nodes.size, 1.0 / nodes.size)
        else:
            w = np.asarray(self.weights, dtype=np.float64)
            if (
                w.shape != nodes.shape
                or not np.all(np.isfinite(w))
                or np.any(w < 0)
                or w.sum() <= 0
            ):
                raise ValueError(
                    f"InflowBC.weights must be {nodes.shape} finite values >= 0 with a positive sum"
                )
            w = w / w.sum()
        object.__setattr__(self, "weights", w)
        if not callable(self.rate) and not np.isfinite(self.rate):
            raise ValueError(f"InflowBC.rate must be finite or callable, got {self.rate!r}")

    def total(self, t: float) -> float:
        """Total inflow rate at time ``t`` [m^3/s at reference density]."""
        v = float(self.rate(t)) if callable(self.rate) else float(self.rate)
        if not np.isfinite(v):
            raise ValueError(f"InflowBC.rate({t!r}) = {v!r} is not finite")
        return v


def _node_array(name, nodes) -> np.ndarray:
    a = np.unique(as_node_indices(name, nodes, None).ravel())
    if a.size == 0:
        raise ValueError(f"{name} must name at least one node")
    return a
