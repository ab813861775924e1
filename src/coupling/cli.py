"""The ``plm`` command line: ``plm verify``, ``plm bench``.

A thin layer over library calls. Argument errors are reported argparse-style (usage line and
message, exit status 2) before any computation; output paths are checked before the work
starts and written atomically (a temporary file in the same folder, renamed when complete), so
an interrupted run never leaves a file that looks current.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile


def _thread_counts(text: str) -> list[int]:
    """Parse ``"1"`` or ``"1,2"`` into thread counts (each an integer >= 1)."""
    out = []
    for part in text.split(","):
        try:
            value = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"thread count must be an integer >= 1, got {part!r}"
            ) from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"thread count must be an integer >= 1, got {value}")
        out.append(value)
    return out


def _output_path(text: str) -> str:
    """An output file path whose folder exists and is writable (checked before any work)."""
    path = os.path.abspath(text)
    folder = os.path.dirname(path)
    if os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"folder {folder!r} of {text!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise argparse.ArgumentTypeError(f"folder {folder!r} of {text!r} is not writable")
    return path


def write_atomically(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".plm-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _cmd_verify(args, parser) -> int:
    from particle_lattice.verification._harness import (
        CASE_MODULES,
        format_table,
        records_json,
        run_cases,
    )

    unknown = [c for c in args.cases if c not in CASE_MODULES]
    if unknown:
        parser.error(f"unknown verification case(s) {unknown}; known: {', '.join(CASE_MODULES)}")
    records = run_cases(args.cases or None, size=args.size)
    print(format_table(records))
    if args.json:
        write_atomically(args.json, records_json(records))
    return 1 if any(r.passed is False for r in records) else 0


def _cmd_bench(args, parser) -> int:
    from particle_lattice.benchmarks import BENCHMARK_MODULES

    unknown = [b for b in args.benchmarks if b not in BENCHMARK_MODULES]
    if unknown:
        parser.error(f"unknown benchmark(s) {unknown}; known: {', '.join(BENCHMARK_MODULES)}")
    names = args.benchmarks or list(BENCHMARK_MODULES)
    records: list[dict] = []
    for name in names:
        module = importlib.import_module(f"particle_lattice.benchmarks.{name}")
        records.extend(module.run(quick=args.quick, threads=args.threads))
    if args.json:
        write_atomically(args.json, json.dumps(records, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``plm``."""
    parser = argparse.ArgumentParser(prog="plm", description="particle-lattice method")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("verify", help="run the verification suite")
    p.add_argument("cases", nargs="*", help="case modules (default: all)")
    p.add_argument("--json", metavar="PATH", type=_output_path, help="write records as JSON")
    p.add_argument("--size", choices=("small", "full"), default="full")
    p.set_defaults(func=_cmd_verify, sub=p)

    p = sub.add_parser("bench", help="run the benchmarks")
    p.add_argument("benchmarks", nargs="*", help="benchmark modules (default: all)")
    p.add_argument("--json", metavar="PATH", type=_output_path, help="write records as JSON")
    p.add_argument("--quick", action="store_true", help="small sizes only (seconds)")
    p.add_argument(
        "--threads",
        type=_thread_counts,
        action="extend",
        default=None,
        metavar="N[,N...]",
        help="numba thread counts, e.g. --threads 1,2 or --threads 1 --threads 2 "
        "(default: 1 and all)",
    )
    p.set_defaults(func=_cmd_bench, sub=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``plm``."""
    args = build_parser().parse_args(argv)
    return int(args.func(args, args.sub) or 0)


if __name__ == "__main__":
    sys.exit(main())
