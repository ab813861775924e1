"""2D particle lattice: bonded disks with rotation, yield, separation (DESIGN 1.1-1.5).

``solid`` owns the mechanical state (`Particles`, `Bonds`, `BondClass`), the bond law and the
leapfrog stepping (`LatticeModel`), the stable time step, energy bookkeeping and the continuum
relations of regular lattices. It imports ``geometry`` at most, never ``fluid`` or
``coupling``. Conventions: SI units; bond normal force positive in tension; the stored bond
force is the force of j on i; moments and spins counter-clockwise positive.
"""

import os

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    # tbb adds 17-127 us per parallel loop on these machines; omp about 2 us (DESIGN 2).
    numba.config.THREADING_LAYER = "omp"

from solid.contacts import ContactLaw, ContactState, Wall  # noqa: E402
from solid.continuum import (  # noqa: E402
    LatticeModuli,
    MicroParameters,
    square_lattice_moduli,
    square_micro_parameters,
    triangular_dispersion,
    triangular_lattice_moduli,
    triangular_micro_parameters,
)
from solid.linear import assemble_damping, assemble_stiffness, mass_vector  # noqa: E402
from solid.model import (  # noqa: E402
    DEFAULT_SAFETY,
    EnergyReport,
    LatticeModel,
    SimulationDiverged,
    UnstableTimeStep,
)
from solid.state import (  # noqa: E402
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
from solid.timestep import critical_time_step, stable_time_step  # noqa: E402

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
    "Bonds",
    "ContactLaw",
    "ContactState",
    "EnergyReport",
    "LatticeModel",
    "LatticeModuli",
    "MicroParameters",
    "Particles",
    "SimulationDiverged",
    "UnstableTimeStep",
    "Wall",
    "assemble_damping",
    "assemble_stiffness",
    "critical_time_step",
    "mass_vector",
    "square_lattice_moduli",
    "square_micro_parameters",
    "stable_time_step",
    "triangular_dispersion",
    "triangular_lattice_moduli",
    "triangular_micro_parameters",
]
