"""The ``plm`` command line: ``plm verify``, ``plm bench`` (``plm run`` and ``plm plot`` follow)."""

from __future__ import annotations

import argparse
import importlib
import json
import sys


def _cmd_verify(args) -> int:
    from particle_lattice.verification.__main__ import main as verify_main

    argv = list(args.cases)
    if args.json:
        argv += ["--json", args.json]
    argv += ["--size", args.size]
    return verify_main(argv)


def _cmd_bench(args) -> int:
    from particle_lattice.benchmarks import BENCHMARK_MODULES

    names = args.benchmarks or list(BENCHMARK_MODULES)
    records: list[dict] = []
    for name in names:
        try:
            module = importlib.import_module(f"particle_lattice.benchmarks.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"particle_lattice.benchmarks.{name}":
                print(f"plm bench: benchmark {name!r} is not available", file=sys.stderr)
                continue
            raise
        records.extend(module.run(quick=args.quick, threads=args.threads))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(records, fh, indent=1)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``plm``."""
    parser = argparse.ArgumentParser(prog="plm", description="particle-lattice method")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("verify", help="run the verification suite")
    p.add_argument("cases", nargs="*", help="case modules (default: all)")
    p.add_argument("--json", metavar="PATH", help="write records as JSON")
    p.add_argument("--size", choices=("small", "full"), default="full")
    p.set_defaults(func=_cmd_verify)

    p = sub.add_parser("bench", help="run the benchmarks")
    p.add_argument("benchmarks", nargs="*", help="benchmark modules (default: all)")
    p.add_argument("--json", metavar="PATH", help="write records as JSON")
    p.add_argument("--quick", action="store_true", help="small sizes only (seconds)")
    p.add_argument(
        "--threads", type=int, nargs="+", default=None, help="thread counts (default: 1 and all)"
    )
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``plm``."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
