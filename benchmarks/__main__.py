"""``python -m particle_lattice.benchmarks [--quick] [--json PATH]``: run every benchmark."""

import sys

from particle_lattice.coupling.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
