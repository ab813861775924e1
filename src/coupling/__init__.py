"""Coupling, simulations, scenes, output and the ``plm`` command line.

``coupling`` composes ``solid`` and ``fluid`` (it is the only package that may import both):
the exchanges of porosity, pore-volume change and pressure forces (`coupling.exchange`,
docs/coupling.md), the simulation loop that runs only the physics a scene enables
(`Simulation`, with `PoreFluid` for a saturated scene and `coupling.triggers` for when actions
run), the embedded scenes (`coupling.scenes`) and the ``plm`` command line (`coupling.cli`).
"""

from . import exchange, triggers
from .exchange import PermeabilityLaw
from .simulation import FacePressure, PoreFluid, RemeshPolicy, Simulation, SimulationView
from .triggers import AtTimes, Every, Never, OnEvent

__all__ = [
    "AtTimes",
    "Every",
    "FacePressure",
    "Never",
    "OnEvent",
    "PermeabilityLaw",
    "PoreFluid",
    "RemeshPolicy",
    "Simulation",
    "SimulationView",
    "exchange",
    "triggers",
]
