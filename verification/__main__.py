"""Verification command line: ``python -m particle_lattice.verification [NAMES] [--json PATH]``."""

from __future__ import annotations

import argparse
import sys

from ._harness import all_cases, format_table, run_cases, write_json


def main(argv: list[str] | None = None) -> int:
    """Run verification cases, print a table, optionally write JSON; exit 1 on a failure."""
    parser = argparse.ArgumentParser(
        prog="python -m particle_lattice.verification", description=__doc__
    )
    parser.add_argument("cases", nargs="*", help=f"case modules (default all): {all_cases()}")
    parser.add_argument("--json", metavar="PATH", help="write records as JSON to PATH")
    parser.add_argument(
        "--size", choices=("small", "full"), default="full", help="problem size (default full)"
    )
    args = parser.parse_args(argv)
    records = run_cases(args.cases or None, size=args.size)
    print(format_table(records))
    if args.json:
        write_json(records, args.json)
    return 1 if any(r.passed is False for r in records) else 0


if __name__ == "__main__":
    sys.exit(main())
