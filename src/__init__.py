"""particle_lattice: the particle-lattice method for dynamic fracture and flow in jointed rock.

Bonded 2D disks that crack (`particle_lattice.solid`), compressible Darcy flow on the Delaunay
mesh of their centres (`particle_lattice.fluid`), the initial geometry of a scene
(`particle_lattice.geometry`) and the layer that couples them and runs simulations
(`particle_lattice.coupling`, with the ``plm`` command line). Users write::

    from particle_lattice import geometry, solid

The verification suite (`particle_lattice.verification`) and the benchmarks
(`particle_lattice.benchmarks`) install with the package. Design and conventions:
``docs/design.md``. On import, numba's thread count is set to the cores other processes leave
free (`particle_lattice.threads`; ``PLM_NUM_THREADS`` overrides).
"""

import os as _os

import numba as _numba

if "NUMBA_THREADING_LAYER" not in _os.environ:
    # numba's default layer (tbb) adds 17-127 us per parallel loop on small machines, omp about
    # 2 us (docs/design.md, performance facts): select omp unless the user chose a layer.
    _numba.config.THREADING_LAYER = "omp"

from .threads import choose_threads  # noqa: E402 (after the threading layer is chosen)

#: numba threads chosen at import: the cores other processes leave free (`threads`).
THREADS = choose_threads()

__version__ = "0.1.0"
__all__ = ["THREADS", "__version__", "choose_threads"]
