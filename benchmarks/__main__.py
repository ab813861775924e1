"""``python -m benchmarks [--quick] [--json PATH]``: run all benchmarks and print their tables."""

import sys

from coupling.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
