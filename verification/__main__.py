"""Verification command line: ``python -m particle_lattice.verification [NAMES] [--json PATH]``.

The same as ``plm verify`` (`particle_lattice.coupling.cli`): exit status 1 when a case fails,
2 on an argument error.
"""

import sys

from particle_lattice.coupling.cli import main

if __name__ == "__main__":
    sys.exit(main(["verify", *sys.argv[1:]]))
