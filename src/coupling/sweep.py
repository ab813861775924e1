"""Parameter sweeps: one scene, every combination of a few varied keys, run as tasks on Dask.

``plm sweep SCENE.toml --vary KEY=V1,V2,... [--vary ...] [--out DIR]`` (docs/sweeps.md):

1. each ``--vary`` names a dotted key path into the scene TOML (``material.friction_angle``;
   an integer segment indexes an array of tables, ``boundary.1.velocity``) and its values,
   each a TOML value (``20``, ``2.5e6``, ``true``, ``"triangular"``, ``[0.0, -1.0]``; a bare
   word is taken as a string); several ``--vary`` give the Cartesian product;
2. every combination is a `Task`: the scene with those values set, checked by
   `coupling.scene.parse_scene` before any task runs (`expand` refuses unknown keys and bad
   values with a `SweepError` naming the key and what exists there);
3. each task runs as ``plm run --no-plots`` would (`coupling.runner.SceneRun`) into its own
   result file ``DIR/<name>.h5``, ``<name>`` a readable slug of the values and a hash of them;
   beside it ``DIR/<name>.task.json`` records the values, status, error and wall time;
4. ``DIR/summary.csv`` has one row per task, sorted by the parameter values: the values,
   ``status``, ``error``, ``wall_s`` and the scalar outcomes (`OUTCOME_COLUMNS` and
   ``final_<column>`` for every history column of the result file, docs/results.md).

A task is *done* when its result file has status ``complete`` or ``stopped`` and stores exactly
the scene text of the task; done tasks are skipped when the sweep is run again. A killed task
leaves status ``running`` and a failed one ``failed`` (or no file): both run again. A task that
raises is recorded with its error message and does not stop the others. The table is
deterministic: the same sweep gives the same rows; only ``wall_s`` differs between runs.

Units of the outcome columns as in docs/results.md (SI); wall times [s].
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import importlib.util
import io
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Callable, Sequence

from ._files import write_atomically

__all__ = [
    "OUTCOME_COLUMNS",
    "SweepError",
    "SweepResult",
    "Task",
    "TaskRecord",
    "expand",
    "parse_vary",
    "run_sweep",
    "run_task",
    "summary_rows",
    "task_is_done",
]

#: Outcome columns every row has (besides ``final_<history column>``): the result file's
#: ``status``, frames written, steps done and simulated time [s] of the last frame.
OUTCOME_COLUMNS = ("frames", "steps", "final_time")

_DONE_STATUSES = ("complete", "stopped")


class SweepError(ValueError):
    """A sweep that cannot be run (bad ``--vary``, key or value); raised before any task runs."""


@dataclasses.dataclass(frozen=True)
class Task:
    """One combination of a sweep.

    Attributes
    ----------
    values : tuple of (str, value)
        The varied keys and the values of this task, in ``--vary`` order.
    scene_text : str
        The scene file of the task (TOML).
    name : str
        File stem of the task's outputs (slug of the values and a hash of them).
    """

    values: tuple
    scene_text: str
    name: str


@dataclasses.dataclass
class TaskRecord:
    """What became of a task: status (of its result file, or ``failed``), error, wall time [s].

    ``run_s`` is the wall time of `SceneRun.run` alone (stepping and writing), ``wall_s`` that
    of the whole task (scene build included); ``skipped`` is true when the task was done
    before this sweep (its record is then read back from ``<name>.task.json``).
    """

    name: str
    values: tuple
    status: str
    error: str = ""
    wall_s: float = math.nan
    run_s: float = math.nan
    skipped: bool = False


@dataclasses.dataclass
class SweepResult:
    """A finished sweep: the task records (sorted like the table), the table path, counts."""

    records: list
    summary_path: str
    ran: int
    skipped: int
    failed: int
    wall_s: float


# --------------------------------------------------------------------------------------------
# --vary and the tasks


def _split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


def _toml_scalar(key: str, text: str):
    if not text:
        raise SweepError(f"--vary {key}: an empty value")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", text):
            return text  # a bare word: a string
        raise SweepError(f"--vary {key}: {text!r} is not a TOML value") from None


def parse_vary(text: str) -> tuple[str, tuple]:
    """Parse ``KEY=V1,V2,...`` into ``(KEY, (V1, V2, ...))``, each value a TOML value.

    Raises
    ------
    SweepError
        No ``=``, an empty key or value, a value that is not TOML, or a value given twice.
    """
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SweepError(f"--vary {text!r}: expected KEY=V1,V2,... (e.g. material.young=1e9,2e9)")
    if not re.fullmatch(r"[A-Za-z0-9_\-]+(\.[A-Za-z0-9_\-]+)*", key):
        raise SweepError(f"--vary {text!r}: the key {key!r} is not a dotted key path")
    values = tuple(_toml_scalar(key, part) for part in _split_values(rest))
    seen = []
    for v in values:
        if v in seen:
            raise SweepError(f"--vary {key}: the value {v!r} is given twice")
        seen.append(v)
    return key, values


def _set_key(data: dict, key: str, value) -> None:
    """Set the dotted ``key`` in the TOML data; every table on the way must exist."""
    node, done = data, []
    parts = key.split(".")
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(done) or "the top level"
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise SweepError(
                    f"--vary {key}: {where} is an array of {len(node)} tables; "
                    f"index it with 0 to {len(node) - 1}, not {part!r}"
                )
            part = int(part)
            if last:
                raise SweepError(f"--vary {key}: give a key inside {where}[{part}]")
        elif isinstance(node, dict):
            if not last and part not in node:
                raise SweepError(
                    f"--vary {key}: {where} has no {part!r}; it has: {', '.join(node) or '-'}"
                )
        else:
            raise SweepError(f"--vary {key}: {where} is a value, not a table")
        if last:
            node[part] = value
        else:
            node = node[part]
        done.append(str(part))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise SweepError(f"cannot write {v!r} as TOML")  # dates and times are not scene values


def _dump_toml(data: dict) -> str:
    """TOML text of parsed TOML data (tables, arrays of tables, inline values)."""
    lines: list[str] = []

    def table(prefix: str, d: dict) -> None:
        subs = []
        for k, v in d.items():
            if isinstance(v, dict):
                subs.append((k, v, False))
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                subs.append((k, v, True))
            else:
                lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
        for k, v, is_array in subs:
            name = f"{prefix}.{json.dumps(k)}" if prefix else json.dumps(k)
            for item in v if is_array else [v]:
                lines.append("")
                lines.append(f"[[{name}]]" if is_array else f"[{name}]")
                table(name, item)

    table("", data)
    return "\n".join(lines).lstrip("\n") + "\n"


def _slug(values: tuple) -> str:
    text = "_".join(f"{k.rsplit('.', 1)[-1]}={_toml_value(v)}" for k, v in values)
    text = re.sub(r"[^A-Za-z0-9=._+\-]+", "-", text).strip("-")
    return text[:80]


def _task_name(values: tuple) -> str:
    canon = json.dumps([[k, v] for k, v in values], sort_keys=True)
    digest = hashlib.sha256(canon.encode()).hexdigest()[:10]
    slug = _slug(values)
    return f"{slug}-{digest}" if slug else digest


def expand(
    scene_text: str, variations: Sequence[tuple[str, tuple]], source: str | None = None
) -> list[Task]:
    """The tasks of a sweep: every combination of the ``variations`` set in the scene.

    Parameters
    ----------
    scene_text : str
        The scene file (TOML, docs/scenes.md).
    variations : sequence of (key, values)
        As `parse_vary` returns them; keys distinct.
    source : str or None
        Names the scene in messages.

    Raises
    ------
    SweepError
        No variation, a key given twice, a key whose tables do not exist (the message lists
        what exists there), or a combination the scene parser refuses (its message: key,
        value and allowed range). Checked for every task before any runs.
    """
    from . import scene as sc

    if not variations:
        raise SweepError("give at least one --vary KEY=V1,V2,...")
    keys = [k for k, _ in variations]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise SweepError(f"--vary {dup[0]} is given more than once; give its values in one list")
    try:
        base = tomllib.loads(scene_text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{source or 'scene'}: not a valid TOML file: {exc}") from None
    tasks = []
    for combo in itertools.product(*(vals for _, vals in variations)):
        values = tuple(zip(keys, combo, strict=True))
        data = json.loads(json.dumps(base))  # a deep copy (TOML data is JSON data here)
        for key, value in values:
            _set_key(data, key, value)
        text = _dump_toml(data)
        try:
            sc.parse_scene(text, source)
        except sc.SceneError as exc:
            shown = ", ".join(f"{k}={_toml_value(v)}" for k, v in values)
            raise SweepError(f"the task {shown} is not a valid scene: {exc}") from None
        tasks.append(Task(values, text, _task_name(values)))
    return tasks


# --------------------------------------------------------------------------------------------
# one task


def _result_path(out_dir: str, task: Task) -> str:
    return os.path.join(out_dir, f"{task.name}.h5")


def _record_path(out_dir: str, task: Task) -> str:
    return os.path.join(out_dir, f"{task.name}.task.json")


def task_is_done(out_dir: str, task: Task) -> bool:
    """True if the task's result file has status complete or stopped and the task's scene.

    A file of a killed run (status ``running``), a failed run, one that cannot be read (half
    written, truncated) or that holds another scene text (the base scene was edited) is not
    done.
    """
    from . import output

    path = _result_path(out_dir, task)
    if not os.path.exists(path):
        return False
    try:
        with output.open_results(path) as res:
            return res.status in _DONE_STATUSES and res.scene_text == task.scene_text
    except Exception:  # noqa: BLE001 - any file we cannot read is not done
        return False


def _remove_outputs(out_dir: str, task: Task) -> None:
    for name in os.listdir(out_dir):
        if name.startswith(task.name + ".") or name == f".{task.name}.h5.plm-partial":
            os.unlink(os.path.join(out_dir, name))


@contextlib.contextmanager
def numba_threads_set(count: int | None):
    """Set numba to ``count`` threads (at most its pool) in the calling thread, then restore.

    numba's thread count belongs to the calling thread, so a task sets it in the thread that
    runs it (a Dask worker's executor thread). ``None`` leaves it alone.
    """
    if count is None:
        yield
        return
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(min(count, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def run_task(task: Task, out_dir: str, numba_threads: int | None = 1) -> TaskRecord:
    """Run one task into ``out_dir`` as ``plm run --no-plots`` would; never raises on a failure.

    Parameters
    ----------
    task : Task
    out_dir : str
        The sweep's output folder (exists).
    numba_threads : int or None
        Threads numba uses in this process during the task (1 in a sweep: one task per
        core); None leaves the setting alone.

    Returns
    -------
    TaskRecord
        Status of the result file (``complete``, ``stopped``), or ``failed`` with the error
        message (``ExceptionType: message``); also written to ``<name>.task.json``.
    """
    from . import runner
    from . import scene as sc

    wall = time.perf_counter()
    run_s = math.nan
    status, error = "failed", ""
    try:
        with numba_threads_set(numba_threads):
            _remove_outputs(out_dir, task)
            scene = sc.parse_scene(task.scene_text, task.name)
            run = runner.SceneRun(scene, task.scene_text, _result_path(out_dir, task))
            result = run.run()
        status, run_s = result.status, result.wall_s
    except Exception as exc:  # noqa: BLE001 - a failed task is recorded, the others go on
        error = f"{type(exc).__name__}: {exc}"
    record = TaskRecord(
        task.name, task.values, status, error, time.perf_counter() - wall, run_s, False
    )
    write_atomically(
        _record_path(out_dir, task),
        json.dumps(
            {
                "name": task.name,
                "values": [[k, v] for k, v in task.values],
                "status": record.status,
                "error": record.error,
                "wall_s": record.wall_s,
                "run_s": record.run_s,
            },
            indent=1,
        ),
    )
    return record


def _read_record(out_dir: str, task: Task) -> TaskRecord:
    wall_s = run_s = math.nan
    try:
        with open(_record_path(out_dir, task), encoding="utf-8") as fh:
            data = json.load(fh)
        wall_s, run_s = float(data["wall_s"]), float(data["run_s"])
    except (OSError, ValueError, KeyError, TypeError):
        pass  # the result file is done; the wall time is then unknown
    from . import output

    with output.open_results(_result_path(out_dir, task)) as res:
        status = res.status
    return TaskRecord(task.name, task.values, status, "", wall_s, run_s, True)


# --------------------------------------------------------------------------------------------
# the table


def _outcomes(out_dir: str, task: Task) -> dict:
    """Scalar outcomes of a task's result file (empty if it has none)."""
    from . import output

    path = _result_path(out_dir, task)
    if not os.path.exists(path):
        return {}
    try:
        with output.open_results(path) as res:
            hist = res.history()
            index = res.index()
            row = {"frames": int(res.n_frames)}
            if res.n_frames:
                row["steps"] = int(index["step"][-1])
                row["final_time"] = float(index["time"][-1])
            names = hist.dtype.names if hasattr(hist, "dtype") else tuple(hist)
            for name in names:
                if name in ("time", "step"):
                    continue
                column = hist[name]
                if len(column):
                    row[f"final_{name}"] = float(column[-1])
            return row
    except Exception:  # noqa: BLE001 - a failed task's file may be unreadable
        return {}


def _sort_key(values: tuple) -> tuple:
    """Numbers by value, other values (booleans, strings, lists) by their JSON text."""
    key = []
    for _, v in values:
        if isinstance(v, int | float) and not isinstance(v, bool):
            key.append(("0-number", v, ""))
        else:
            key.append((type(v).__name__, 0, json.dumps(v, sort_keys=True)))
    return tuple(key)


def summary_rows(out_dir: str, tasks: Sequence[Task], records: dict) -> tuple[list, list]:
    """The summary table: ``(columns, rows)``, rows sorted by the parameter values.

    Columns: the varied keys, ``name``, ``status``, ``error``, ``wall_s`` (the only column that
    differs between runs of the same sweep), `OUTCOME_COLUMNS`, then ``final_<column>`` of
    every history column any result file has, in the order first met.
    """
    keys = [k for k, _ in tasks[0].values] if tasks else []
    extra: list[str] = []
    rows = []
    for task in sorted(tasks, key=lambda t: _sort_key(t.values)):
        rec = records[task.name]
        row = {k: v for k, v in task.values}
        row.update(name=task.name, status=rec.status, error=rec.error, wall_s=rec.wall_s)
        outcomes = _outcomes(out_dir, task)
        for c in outcomes:
            if c not in OUTCOME_COLUMNS and c not in extra:
                extra.append(c)
        row.update(outcomes)
        rows.append(row)
    columns = [*keys, "name", "status", "error", "wall_s", *OUTCOME_COLUMNS, *extra]
    return columns, rows


def _csv_text(columns: list, rows: list) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        out = []
        for c in columns:
            v = row.get(c, "")
            if isinstance(v, float):
                v = repr(v)
            elif isinstance(v, bool):
                v = "true" if v else "false"
            elif isinstance(v, list | dict):
                v = _toml_value(v)
            out.append(v)
        w.writerow(out)
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# the sweep on Dask


class _Counter:
    """A counter line on stderr: ``plm sweep: K of N tasks done (F failed)``."""

    def __init__(self, total: int, stream=None):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.tty = getattr(self.stream, "isatty", lambda: False)()

    def __call__(self, record: TaskRecord) -> None:
        self.done += 1
        self.failed += record.status == "failed"
        end = "\r" if self.tty and self.done < self.total else "\n"
        print(
            f"plm sweep: {self.done} of {self.total} tasks done ({self.failed} failed)",
            end=end,
            file=self.stream,
            flush=True,
        )


def _cluster_client(workers: int | None, scheduler: str | None, dashboard: bool):
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    # No NUMBA_NUM_THREADS in the workers' environment: a worker process imports the parent's
    # main module (plm's imports particle_lattice, and so numba) before the Nanny applies its
    # ``env``, so numba would start its pool at the default size and then, at its first
    # compilation there (a cold cache), read the other value and refuse to go on. Each task
    # sets one thread itself (`numba_threads_set`).
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0" if dashboard else None,
    )
    return Client(cluster), cluster


def run_sweep(
    tasks: Sequence[Task],
    out_dir: str,
    *,
    client=None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[TaskRecord], None] | None = None,
    announce: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run the tasks not yet done on Dask, then write ``out_dir/summary.csv``.

    Parameters
    ----------
    tasks : sequence of Task
        From `expand`.
    out_dir : str
        Output folder (created if missing).
    client : dask.distributed.Client or None
        Use this client; otherwise one is made: connected to ``scheduler`` (an address such
        as ``tcp://host:8786``) or to a new `LocalCluster` of ``workers`` processes (default
        one per core), one thread each, numba at one thread in each, closed at the end.
    workers : int or None
        Workers of the LocalCluster (>= 1).
    progress : callable or None
        Called with each `TaskRecord` as its task ends (default: a counter line on stderr).
    announce : callable or None
        Called with a line naming the cluster and its dashboard address.

    Returns
    -------
    SweepResult
    """
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise SweepError(f"workers must be an integer >= 1, got {workers!r}")
    if workers is not None and scheduler is not None:
        raise SweepError("give workers (a new LocalCluster) or scheduler (an existing one)")
    wall = time.perf_counter()
    out_dir = os.path.abspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    records: dict[str, TaskRecord] = {}
    todo = []
    for task in tasks:
        if task_is_done(out_dir, task):
            records[task.name] = _read_record(out_dir, task)
        else:
            todo.append(task)
    if progress is None:
        progress = _Counter(len(todo))
    if todo:
        own_client = client is None
        cluster = None
        if own_client:
            client, cluster = _cluster_client(workers, scheduler, dashboard=True)
        try:
            if announce is not None:
                link = getattr(client, "dashboard_link", None) or "none"
                if cluster is not None and importlib.util.find_spec("bokeh") is None:
                    link += " (served only with bokeh installed: pip install bokeh)"
                n = len(client.scheduler_info().get("workers", {}))
                announce(
                    f"plm sweep: {len(todo)} tasks ({len(tasks) - len(todo)} done before) on "
                    f"{n} workers at {client.scheduler.address}; dashboard: {link}"
                )
            records.update(_submit(client, todo, out_dir, progress))
        finally:
            if own_client:
                client.close()
            if cluster is not None:
                cluster.close()
    columns, rows = summary_rows(out_dir, tasks, records)
    summary = os.path.join(out_dir, "summary.csv")
    write_atomically(summary, _csv_text(columns, rows))
    ordered = [records[row["name"]] for row in rows]
    failed = sum(r.status == "failed" for r in ordered)
    return SweepResult(
        ordered, summary, len(todo), len(tasks) - len(todo), failed, time.perf_counter() - wall
    )


def _submit(client, todo: list, out_dir: str, progress) -> dict:
    from dask.distributed import as_completed

    futures = {
        client.submit(run_task, task, out_dir, 1, key=f"plm-sweep-{task.name}", pure=False): task
        for task in todo
    }
    records = {}
    for future in as_completed(futures):
        task = futures[future]
        try:
            record = future.result()
        except Exception as exc:  # noqa: BLE001 - the worker died (killed, out of memory)
            record = TaskRecord(task.name, task.values, "failed", f"{type(exc).__name__}: {exc}")
        records[task.name] = record
        progress(record)
    return records
