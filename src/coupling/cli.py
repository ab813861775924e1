"""The ``plm`` command line: run scenes, inspect and plot results, verify, benchmark.

    plm run SCENE.toml [-o OUT.h5]     plm run --example NAME     plm run --restart OUT.h5
    plm examples [--show NAME]         plm info OUT.h5
    plm plot OUT.h5 [--frame K] [--field F]     plm export OUT.h5 --vtu [--xdmf]
    plm verify [CASES]                 plm bench [BENCHMARKS]
    plm sweep SCENE.toml --vary KEY=V1,V2,... [--vary ...] [--out DIR] [--workers N]
    plm calibrate TARGETS.toml | --example granite [--out DIR] [--json PATH] [--workers N]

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

from ._files import write_atomically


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


def _input_path(text: str) -> str:
    """An existing file (checked before any work)."""
    path = os.path.abspath(text)
    if not os.path.exists(path):
        raise argparse.ArgumentTypeError(f"{text!r} does not exist")
    if os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    return path


def _output_folder(text: str) -> str:
    """An existing writable folder."""
    path = os.path.abspath(text)
    if not os.path.isdir(path):
        raise argparse.ArgumentTypeError(f"folder {text!r} does not exist")
    if not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"folder {text!r} is not writable")
    return path


def _threads(text: str) -> int:
    """One thread count (an integer >= 1)."""
    counts = _thread_counts(text)
    if len(counts) != 1:
        raise argparse.ArgumentTypeError(f"--threads takes one count here, got {text!r}")
    return counts[0]


class _Progress:
    """Progress of a run: a tqdm bar on a terminal, plain lines otherwise, nothing if quiet."""

    def __init__(self, mode: str, stream=None):
        import time

        self.mode = mode
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.last_line = self.start
        self.last_fraction = 0.0
        self.first_step = None
        self.bar = None
        self._time = time.perf_counter

    def __call__(self, step: int, end_step: int, t: float, end_time: float) -> None:
        if self.mode == "quiet":
            return
        now = self._time()
        if self.first_step is None:
            self.first_step = step
            self.start = now
        done = step - self.first_step
        rate = done / (now - self.start) if now > self.start and done > 0 else 0.0
        fraction = step / end_step if end_step else 1.0
        eta = (end_step - step) / rate if rate > 0 else float("nan")
        if self.mode == "bar":
            if self.bar is None:
                import shutil

                from tqdm import tqdm

                width = shutil.get_terminal_size((100, 24)).columns or 100
                self.bar = tqdm(
                    total=end_step, initial=step, unit="step", file=self.stream, ncols=width
                )
            self.bar.update(step - self.bar.n)
            self.bar.set_postfix_str(f"t = {t:.4g} of {end_time:.4g} s", refresh=False)
            return
        if now - self.last_line >= 10.0 or fraction - self.last_fraction >= 0.1 or step == 0:
            self.last_line, self.last_fraction = now, fraction
            eta_text = f"{eta:.0f} s" if eta == eta else "?"
            print(
                f"plm run: t = {t:.6g} s of {end_time:.6g} s ({100 * fraction:.0f} %), "
                f"step {step} of {end_step}, {rate:.0f} steps/s, ETA {eta_text}",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _cmd_run(args, parser) -> int:
    import signal

    from . import output, plotting, runner
    from . import scene as sc
    from .examples import example_path

    if args.threads is not None:
        import numba

        if args.threads > numba.config.NUMBA_NUM_THREADS:
            parser.error(
                f"--threads {args.threads} exceeds the {numba.config.NUMBA_NUM_THREADS} "
                "threads numba can use here"
            )
        numba.set_num_threads(args.threads)
    if args.restart is not None:
        if args.scene is not None or args.example is not None or args.output is not None:
            parser.error("--restart OUT.h5 continues a run: give no scene, --example or -o")
        path = args.restart
    else:
        if (args.scene is None) == (args.example is None):
            parser.error("give a scene file or --example NAME (or --restart OUT.h5)")
        source = args.scene if args.scene is not None else example_path(args.example, parser)
        if args.size != "coarse" and args.example is None:
            parser.error("--size applies to --example NAME (a scene file is run as it is)")
        try:
            if args.example is not None:
                from .examples import example_text

                try:
                    text = example_text(args.example, args.size)
                except ValueError as exc:
                    parser.error(str(exc))
            else:
                with open(source, encoding="utf-8") as fh:
                    text = fh.read()
            scene = sc.parse_scene(text, os.path.relpath(source))
        except sc.SceneError as exc:
            parser.error(str(exc))
        except (OSError, UnicodeDecodeError) as exc:
            parser.error(f"cannot read {source}: {exc}")
        stem = os.path.splitext(os.path.basename(source))[0]
        if args.size != "coarse":
            stem = f"{stem}-{args.size}"
        path = args.output or os.path.abspath(f"{stem}.h5")
        if os.path.exists(path) and not args.force:
            parser.error(
                f"{path} exists: use --force to replace it, or --restart {os.path.relpath(path)} "
                "to continue it"
            )
    mode = "quiet" if args.quiet else ("bar" if sys.stderr.isatty() else "lines")
    progress = _Progress(mode)
    try:
        if args.restart is not None:
            run = runner.SceneRun.restart(path, progress=progress)
        else:
            run = runner.SceneRun(scene, text, path, progress=progress)
    except output.ResultsError as exc:
        parser.error(str(exc))
    except sc.SceneError as exc:
        parser.error(str(exc))

    def on_interrupt(signum, frame):
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print(
            "\nplm run: interrupted: finishing the current frame, then closing the file "
            "(Ctrl-C again stops at once)",
            file=sys.stderr,
            flush=True,
        )
        run.request_stop()

    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        result = run.run()
    finally:
        signal.signal(signal.SIGINT, previous)
        progress.close()
    files = list(result.files)
    if not args.no_plots:
        with output.open_results(result.path) as res:
            files += plotting.plot_all(res, os.path.dirname(result.path))
    if not args.quiet:
        print(
            f"plm run: {result.status}: {result.steps} steps, t = {result.time:.6g} s, "
            f"{result.frames} frames in {result.wall_s:.1f} s",
            file=sys.stderr,
        )
        print("wrote:")
        for f in files:
            print(f"  {os.path.relpath(f)}")
        if result.status == "interrupted":
            print(f"continue with: plm run --restart {os.path.relpath(result.path)}")
    return 130 if result.status == "interrupted" else 0


def _workers(text: str) -> int:
    """A worker count (an integer >= 1)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _cmd_sweep(args, parser) -> int:
    from . import sweep
    from .examples import EXAMPLES, example_path

    if args.workers is not None and args.scheduler is not None:
        parser.error("give --workers N (a new local cluster) or --scheduler ADDRESS, not both")
    if os.path.exists(args.scene):
        source = args.scene
        if os.path.isdir(source):
            parser.error(f"{args.scene!r} is a folder, not a scene file")
    elif args.scene in EXAMPLES:
        source = example_path(args.scene, parser)
    else:
        parser.error(
            f"{args.scene!r} is neither a scene file nor an example ({', '.join(EXAMPLES)})"
        )
    try:
        with open(source, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        parser.error(f"cannot read {source}: {exc}")
    stem = os.path.splitext(os.path.basename(source))[0]
    out_dir = os.path.abspath(args.out or f"{stem}-sweep")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        parser.error(f"--out {args.out!r} is a file, not a folder")
    parent = os.path.dirname(out_dir)
    if not os.path.isdir(out_dir) and not os.path.isdir(parent):
        parser.error(f"folder {parent!r} of --out {out_dir!r} does not exist")
    try:
        variations = [sweep.parse_vary(v) for v in args.vary]
        tasks = sweep.expand(text, variations, os.path.relpath(source))
    except sweep.SweepError as exc:
        parser.error(str(exc))

    def announce(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    result = sweep.run_sweep(
        tasks, out_dir, workers=args.workers, scheduler=args.scheduler, announce=announce
    )
    print(
        f"plm sweep: {len(tasks)} tasks: {result.ran} run, {result.skipped} done before, "
        f"{result.failed} failed, in {result.wall_s:.1f} s",
        file=sys.stderr,
    )
    for rec in result.records:
        if rec.status == "failed":
            shown = ", ".join(f"{k}={v!r}" for k, v in rec.values)
            print(f"  failed: {shown}: {rec.error}", file=sys.stderr)
    print(f"wrote: {os.path.relpath(result.summary_path)}")
    return 1 if result.failed else 0


def _cmd_calibrate(args, parser) -> int:
    from . import calibrate as cb
    from .scene import SceneError

    if (args.targets is None) == (args.example is None):
        parser.error("give a targets file or --example NAME (one of them)")
    if args.workers is not None and args.scheduler is not None:
        parser.error("give --workers N (a new local cluster) or --scheduler ADDRESS, not both")
    if args.example is not None:
        if args.example not in cb.EXAMPLES:
            parser.error(f"unknown example {args.example!r}; known: {', '.join(cb.EXAMPLES)}")
        source = cb.example_targets_path(args.example)
    else:
        source = args.targets
        if not os.path.isfile(source):
            parser.error(f"targets file {source!r} does not exist")
    try:
        spec = cb.load_targets(source)
    except SceneError as exc:
        parser.error(str(exc))
    except (OSError, UnicodeDecodeError) as exc:
        parser.error(f"cannot read {source}: {exc}")
    out_dir = os.path.abspath(args.out or f"{spec.name}-calibration")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        parser.error(f"--out {args.out!r} is a file, not a folder")
    if not os.path.isdir(os.path.dirname(out_dir)):
        parser.error(f"folder {os.path.dirname(out_dir)!r} of --out {out_dir!r} does not exist")
    if args.json is not None and not os.path.isdir(os.path.dirname(os.path.abspath(args.json))):
        parser.error(f"the folder of --json {args.json!r} does not exist")
    os.makedirs(out_dir, exist_ok=True)

    def say(line: str) -> None:
        print(f"plm calibrate: {line}", file=sys.stderr, flush=True)

    cal = cb.calibrate(spec, workers=args.workers, scheduler=args.scheduler, progress=say)
    print(cal.table())
    for note in cal.notes:
        print(f"note: {note}")
    print(f"{cal.simulations} lab tests in {cal.wall_seconds:.0f} s")
    material = os.path.join(out_dir, "calibrated.toml")
    write_atomically(material, cb.material_toml(cal))
    records = cal.json_records() + "\n"
    write_atomically(os.path.join(out_dir, "records.json"), records)
    plot = cb.plot_calibration(cal, os.path.join(out_dir, "calibration_search.png"))
    if args.json is not None:
        write_atomically(args.json, records)
        print(f"wrote: {args.json}")
    for path in (material, plot):
        print(f"wrote: {os.path.relpath(path)}")
    return 0 if cal.passed() else 1


def _cmd_examples(args, parser) -> int:
    from .examples import EXAMPLES, example_path, example_summary

    if args.show is not None:
        with open(example_path(args.show, parser), encoding="utf-8") as fh:
            sys.stdout.write(fh.read())
        return 0
    for name in EXAMPLES:
        print(f"{name:20s} {example_summary(name)}")
    print("\nplm run --example NAME runs one; plm examples --show NAME prints it.")
    return 0


def _open_results(path, parser):
    from . import output

    try:
        return output.open_results(path)
    except output.ResultsError as exc:
        parser.error(str(exc))


def _cmd_info(args, parser) -> int:
    with _open_results(args.results, parser) as res:
        print(res.summary())
        if "block_caving_door" in res.attrs and res.n_frames and res.history()["time"].size:
            from .scenes import block_caving as bcv

            print(bcv.figures_text(bcv.figures(*bcv.from_results(res))))
    return 0


def _cmd_plot(args, parser) -> int:
    from . import output, plotting

    with _open_results(args.results, parser) as res:
        if res.n_frames == 0 and not res.history()["time"].size:
            parser.error(f"{res.path} holds no frame and no history yet")
        if (
            args.frame is not None
            and res.n_frames
            and not -res.n_frames <= args.frame < res.n_frames
        ):
            parser.error(f"--frame {args.frame}: the file holds frames 0 to {res.n_frames - 1}")
        folder = args.output or os.path.dirname(res.path)
        try:
            files = plotting.plot_all(
                res, folder, -1 if args.frame is None else args.frame, args.field
            )
        except output.ResultsError as exc:
            parser.error(str(exc))
    for f in files:
        print(os.path.relpath(f))
    return 0


def _cmd_export(args, parser) -> int:
    from . import xdmf

    if not (args.vtu or args.xdmf):
        parser.error("choose what to export: --vtu and/or --xdmf")
    with _open_results(args.results, parser) as res:
        files = []
        if args.xdmf:
            files += xdmf.write_xdmf_for(res)
        if args.vtu:
            folder = args.output or os.path.dirname(res.path)
            files += xdmf.export_vtu(res, folder)
    print(f"wrote {len(files)} files:")
    for f in files[:8]:
        print(f"  {os.path.relpath(f)}")
    if len(files) > 8:
        print(f"  ... and {len(files) - 8} more")
    return 0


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
    refs = None
    if args.reference is not None:
        from particle_lattice.benchmarks import peers

        try:
            with open(args.reference, encoding="utf-8") as fh:
                refs = peers.parse_reference(fh.read(), os.path.relpath(args.reference))
        except (OSError, UnicodeDecodeError, peers.ReferenceError) as exc:
            parser.error(str(exc))
    names = args.benchmarks or list(BENCHMARK_MODULES)
    records: list[dict] = []
    for name in names:
        module = importlib.import_module(f"particle_lattice.benchmarks.{name}")
        records.extend(module.run(quick=args.quick, threads=args.threads))
    if refs is not None:
        print(peers.format_rows(peers.attach_peer_ratio(records, refs)))
    if args.json:
        write_atomically(args.json, json.dumps(records, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``plm``."""
    parser = argparse.ArgumentParser(prog="plm", description="particle-lattice method")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a scene file (docs/scenes.md) into a result file")
    p.add_argument("scene", nargs="?", type=_input_path, help="scene file (TOML)")
    p.add_argument("--example", metavar="NAME", help="run an embedded example (plm examples)")
    p.add_argument(
        "--size",
        default="coarse",
        choices=("coarse", "medium", "fine"),
        help="size of the example (medium: the radius / sqrt(2); fine: disks of half the "
        "radius; where the example has it)",
    )
    p.add_argument("-o", "--output", type=_output_path, help="result file (default SCENE.h5)")
    p.add_argument("--restart", metavar="OUT.h5", type=_input_path, help="continue a run")
    p.add_argument("--force", action="store_true", help="replace an existing result file")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")
    p.add_argument("--no-plots", action="store_true", help="write no PNG figures at the end")
    p.add_argument("--threads", type=_threads, metavar="N", help="numba threads (default all)")
    p.set_defaults(func=_cmd_run, sub=p)

    p = sub.add_parser(
        "sweep", help="run a scene for every combination of varied keys, on Dask (docs/sweeps.md)"
    )
    p.add_argument("scene", metavar="SCENE", help="scene file (TOML) or an example name")
    p.add_argument(
        "--vary",
        metavar="KEY=V1,V2,...",
        action="append",
        required=True,
        help="a dotted key of the scene and its TOML values, e.g. material.friction_angle=20,30 "
        "(several --vary: every combination)",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default SCENE-sweep)")
    p.add_argument(
        "--workers", type=_workers, metavar="N", help="local Dask workers (default one per core)"
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler")
    p.set_defaults(func=_cmd_sweep, sub=p)

    p = sub.add_parser(
        "calibrate",
        help="find bond micro parameters that reach a rock's lab properties (docs/calibration.md)",
    )
    p.add_argument("targets", nargs="?", metavar="TARGETS", help="targets file (TOML)")
    p.add_argument("--example", metavar="NAME", help="an embedded targets file (granite)")
    p.add_argument("--out", metavar="DIR", help="output folder (default NAME-calibration)")
    p.add_argument("--json", metavar="PATH", help="also write the records (JSON) to PATH")
    p.add_argument(
        "--workers", type=_workers, metavar="N", help="local Dask workers (default one per core)"
    )
    p.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler")
    p.set_defaults(func=_cmd_calibrate, sub=p)

    p = sub.add_parser("examples", help="list the embedded example scenes")
    p.add_argument("--show", metavar="NAME", help="print one scene file")
    p.set_defaults(func=_cmd_examples, sub=p)

    p = sub.add_parser("info", help="what a result file holds")
    p.add_argument("results", type=_input_path, metavar="OUT.h5")
    p.set_defaults(func=_cmd_info, sub=p)

    p = sub.add_parser("plot", help="PNG figures of a result file")
    p.add_argument("results", type=_input_path, metavar="OUT.h5")
    p.add_argument("--frame", type=int, help="frame index (default the last; -1 counts back)")
    p.add_argument("--field", help="colour the particles by: speed, velocity_x, velocity_y, "
                   "spin, radius, grain, id, pressure")  # fmt: skip
    p.add_argument("-o", "--output", type=_output_folder, help="folder (default beside OUT.h5)")
    p.set_defaults(func=_cmd_plot, sub=p)

    p = sub.add_parser("export", help="export a result file for other tools")
    p.add_argument("results", type=_input_path, metavar="OUT.h5")
    p.add_argument("--vtu", action="store_true", help="VTU files per frame (meshio) and .pvd")
    p.add_argument("--xdmf", action="store_true", help="rewrite the XDMF files beside OUT.h5")
    p.add_argument("-o", "--output", type=_output_folder, help="folder of the VTU files")
    p.set_defaults(func=_cmd_export, sub=p)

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
        "--reference",
        metavar="PATH",
        type=_input_path,
        help="the lines ../shared/peers/run.sh printed in this sitting: records of the same "
        "scenes gain peer_ratio (ours / the established code's)",
    )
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
