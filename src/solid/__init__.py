"""2D particle lattice: bonded disks with rotation, yield and separation (docs/design.md).

``solid`` owns the mechanical state (`Particles`, `Bonds`, `BondClass`), the bond law and the
leapfrog stepping (`LatticeModel`), the stable time step, energy bookkeeping and the continuum
relations of regular lattices. It imports ``geometry`` at most, never ``fluid`` or
``coupling``. Conventions: SI units; bond normal force positive in tension; the stored bond
force is the force of j on i; moments and spins counter-clockwise positive.
"""

from .contacts import ContactLaw, ContactParams, ContactState, Wall
from .continuum import (
    LatticeModuli,
    MicroParameters,
    square_lattice_moduli,
    square_micro_parameters,
    triangular_dispersion,
    triangular_lattice_moduli,
    triangular_micro_parameters,
)
from .linear import (
    assemble_damping,
    assemble_stiffness,
    bond_blocks,
    linear_bond_forces,
    mass_vector,
)
from .model import (
    DEFAULT_SAFETY,
    BondGeometry,
    Counters,
    EnergyReport,
    LargeInitialOverlap,
    LatticeModel,
    SimulationDiverged,
    TimeStepLowered,
    UnstableTimeStep,
)
from .periodic import PeriodicCell, StrainTestResult, strain_test
from .state import (
    HOLD_ALL,
    HOLD_ROTATION,
    HOLD_X,
    HOLD_Y,
    INTACT,
    MODE_NONE,
    MODE_SHEAR,
    MODE_TENSILE,
    SEPARATED,
    YIELDED,
    BondClass,
    BondClassTable,
    Bonds,
    Particles,
)
from .statics import StaticSolution, homogenised_stress, static_solve
from .timestep import critical_time_step, stable_time_step

__all__ = [
    "DEFAULT_SAFETY",
    "HOLD_ALL",
    "HOLD_ROTATION",
    "HOLD_X",
    "HOLD_Y",
    "INTACT",
    "MODE_NONE",
    "MODE_SHEAR",
    "MODE_TENSILE",
    "SEPARATED",
    "YIELDED",
    "BondClass",
    "BondClassTable",
    "BondGeometry",
    "Bonds",
    "ContactLaw",
    "ContactParams",
    "ContactState",
    "Counters",
    "EnergyReport",
    "LargeInitialOverlap",
    "LatticeModel",
    "LatticeModuli",
    "MicroParameters",
    "Particles",
    "PeriodicCell",
    "SimulationDiverged",
    "StaticSolution",
    "StrainTestResult",
    "TimeStepLowered",
    "UnstableTimeStep",
    "Wall",
    "assemble_damping",
    "assemble_stiffness",
    "bond_blocks",
    "critical_time_step",
    "homogenised_stress",
    "linear_bond_forces",
    "mass_vector",
    "square_lattice_moduli",
    "square_micro_parameters",
    "stable_time_step",
    "static_solve",
    "strain_test",
    "triangular_dispersion",
    "triangular_lattice_moduli",
    "triangular_micro_parameters",
]
