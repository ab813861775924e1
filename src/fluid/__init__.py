"""Compressible Darcy flow by vertex-centred finite differences on Delaunay triangles.

``fluid`` owns the pore-fluid physics (docs/design.md, fluid) on a `geometry.TriangleMesh` of
particle centres: the nodal flow operator (per-triangle Gauss gradient, side conductances from a
permeability per side; equal to the P1 finite-element stiffness for permeability constant per
triangle), the storage law of a compressible liquid or an ideal gas in mass form, the explicit,
diagonal and implicit theta schemes with the Gershgorin stable step and sub-cycling,
prescribed-pressure, no-flow and inflow boundary conditions, and the mass bookkeeping;
``fluid.reference`` holds the scikit-fem P1 reference. It imports ``geometry`` at most, never
``solid`` or ``coupling``, and returns numpy arrays and frozen dataclasses. Signs: ``Q`` is the net
OUTflow of a node (``Q = +K p``), Darcy ``v = -K grad p``, ``dV > 0`` in extension. Units SI:
pressure [Pa], permeability [m^2], mobility ``k / mu`` [m^2/(Pa s)], conductance [m^3/(Pa s)],
volume [m^3], mass [kg], time [s].
"""

from .boundary import BoreholePressure, InflowBC, PressureBC
from .flow import DarcyFlow, StepReport, steady_pressure
from .operator import FlowOperator, flow_operator, stiffness_weights, triangle_gradients
from .schemes import BACKWARD_EULER, CRANK_NICOLSON, MAX_SUBSTEPS, Diagonal, Explicit, Theta
from .state import FlowState, FlowStateError, MassBalance
from .storage import IdealGas, Liquid, pore_volume
from .transfer import TransferReport, dual_cell_overlap, transfer_mass

__all__ = [
    "BACKWARD_EULER",
    "CRANK_NICOLSON",
    "MAX_SUBSTEPS",
    "BoreholePressure",
    "DarcyFlow",
    "Diagonal",
    "Explicit",
    "FlowOperator",
    "FlowState",
    "FlowStateError",
    "IdealGas",
    "InflowBC",
    "Liquid",
    "MassBalance",
    "PressureBC",
    "StepReport",
    "Theta",
    "TransferReport",
    "dual_cell_overlap",
    "flow_operator",
    "pore_volume",
    "steady_pressure",
    "stiffness_weights",
    "transfer_mass",
    "triangle_gradients",
]
