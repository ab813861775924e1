"""Parameter sweeps on Dask: the table, skip-on-rerun, failed tasks, equality with serial runs.

Tiny scenes (168 disks, 300 steps) on one 2-worker LocalCluster shared by the module.
"""

import csv
import io
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from particle_lattice.coupling import cli, output
from particle_lattice.coupling import sweep as sw

TINY = """
[scene]
name = "tiny"
thickness = 0.01
seed = 1

[packing]
kind = "triangular"
radius = 1e-3
nx = 12
ny = 14

[material]
kind = "continuum"
young = 30e9
poisson = 0.2
density = 2600.0
tensile_strength = 5e6
cohesion = 15e6
friction_angle = 30.0
damping_ratio = 0.1

[contacts]
friction_angle = 30.0

[[boundary]]
region = { kind = "strip", side = "bottom", width = 0.5e-3 }
hold = "all"

[[boundary]]
region = { kind = "strip", side = "top", width = 0.5e-3 }
hold = "all"
velocity = [0.0, -2.0]

[output]
every = 50
history_every = 25

[run]
steps = 300
"""

VARY = ["material.tensile_strength=2e6,5e6", "boundary.1.velocity=[0.0, -2.0],[0.0, -4.0]"]


@pytest.fixture(scope="module")
def client():
    pytest.importorskip("dask.distributed")
    c, cluster = sw._cluster_client(2, None, dashboard=False)  # plm sweep's own cluster
    yield c
    c.close()
    cluster.close()


def _table(path):
    with open(path, encoding="utf-8") as fh:
        return list(csv.DictReader(io.StringIO(fh.read())))


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _tasks(vary=VARY):
    return sw.expand(TINY, [sw.parse_vary(v) for v in vary], "tiny")


def test_parse_vary_reads_toml_values():
    assert sw.parse_vary("material.friction_angle=20,30.5") == (
        "material.friction_angle",
        (20, 30.5),
    )
    key, values = sw.parse_vary("boundary.1.velocity=[0.0, -1.0],[1, 2]")
    assert values == ([0.0, -1.0], [1, 2])
    assert sw.parse_vary('packing.kind=triangular,"square"')[1] == ("triangular", "square")
    for bad, message in [
        ("material.young", "expected KEY=V1,V2"),
        ("material.young=", "an empty value"),
        ("material.young=1,1", "given twice"),
        ("material.young=1e9 2e9", "not a TOML value"),
    ]:
        with pytest.raises(sw.SweepError, match=message):
            sw.parse_vary(bad)


@pytest.mark.parametrize(
    ("vary", "message"),
    [
        ("materal.young=1e9", "the top level has no 'materal'; it has: scene, packing"),
        ("material.yung=1e9", "allowed keys: kind, young"),
        ("material.young=-1e9", "material.young: must be > 0"),
        ("boundary.5.hold=all", "an array of 2 tables; index it with 0 to 1"),
    ],
)
def test_bad_keys_and_values_are_refused_before_any_task(vary, message):
    with pytest.raises(sw.SweepError, match=message):
        _tasks([vary])


def test_cli_refuses_a_bad_key_with_exit_2(tmp_path, capsys):
    scene = tmp_path / "tiny.toml"
    scene.write_text(TINY)
    with pytest.raises(SystemExit) as exc:
        cli.main(["sweep", str(scene), "--vary", "material.nope=1", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    assert "material.nope" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_task_names_are_stable_and_distinct():
    a, b = _tasks(), _tasks()
    assert [t.name for t in a] == [t.name for t in b]
    assert len({t.name for t in a}) == 4


def test_sweep_table_rerun_skips_done_tasks_and_equals_serial_runs(client, tmp_path):
    tasks = _tasks()
    out = tmp_path / "sweep"
    first = sw.run_sweep(tasks, str(out), client=client, progress=lambda r: None)
    assert (first.ran, first.skipped, first.failed) == (4, 0, 0)
    rows = _table(first.summary_path)
    assert [r["status"] for r in rows] == ["complete"] * 4
    assert [(r["material.tensile_strength"], r["boundary.1.velocity"]) for r in rows] == [
        ("2000000.0", "[0.0, -2.0]"),
        ("2000000.0", "[0.0, -4.0]"),
        ("5000000.0", "[0.0, -2.0]"),
        ("5000000.0", "[0.0, -4.0]"),
    ]  # sorted by the values: numbers by value, the velocity lists by their JSON text
    assert {r["steps"] for r in rows} == {"300"}
    # weaker bonds and a faster platen break more bonds: the outcome columns carry the physics
    broken = {
        (r["material.tensile_strength"], r["boundary.1.velocity"]): float(r["final_broken_tensile"])
        + float(r["final_broken_shear"])
        for r in rows
    }
    assert broken[("2000000.0", "[0.0, -4.0]")] > broken[("5000000.0", "[0.0, -2.0]")]

    # a rerun skips all four and gives the same table (wall time aside)
    again = sw.run_sweep(tasks, str(out), client=client, progress=lambda r: None)
    assert (again.ran, again.skipped) == (0, 4)
    assert _without_wall(_table(again.summary_path)) == _without_wall(rows)

    # a deleted file and a half-written one (truncated, as a killed copy) run again
    gone, cut = tasks[0], tasks[3]
    os.unlink(out / f"{gone.name}.h5")
    path = out / f"{cut.name}.h5"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert not sw.task_is_done(str(out), cut)
    third = sw.run_sweep(tasks, str(out), client=client, progress=lambda r: None)
    assert (third.ran, third.skipped) == (2, 2)
    assert _without_wall(_table(third.summary_path)) == _without_wall(rows)

    # a file of a killed run (status "running") is not done either
    with h5py.File(out / f"{gone.name}.h5", "r+") as f:
        f["status"][()] = np.bytes_(b"running".ljust(len(f["status"][()]), b"\x00"))
    assert not sw.task_is_done(str(out), gone)

    # the same tasks run serially in this process give the same arrays, bit for bit
    serial = tmp_path / "serial"
    serial.mkdir()
    for task in tasks[1:]:
        assert sw.run_task(task, str(serial)).status == "complete"
        with (
            output.open_results(str(out / f"{task.name}.h5")) as a,
            output.open_results(str(serial / f"{task.name}.h5")) as b,
        ):
            ha, hb = a.history(), b.history()
            assert list(ha) == list(hb)
            for name in ha:
                np.testing.assert_array_equal(ha[name], hb[name])
            assert a.n_frames == b.n_frames
            fa, fb = a.frame(-1), b.frame(-1)
            for group in ("particles", "bonds"):
                for name in fa[group]:
                    np.testing.assert_array_equal(fa[group][name], fb[group][name])


def test_a_failing_task_is_recorded_and_the_others_complete(client, tmp_path):
    tasks = _tasks(["run.time_step=1e-8,1.0"])  # 1 s is far above the stable step
    result = sw.run_sweep(tasks, str(tmp_path), client=client, progress=lambda r: None)
    assert (result.ran, result.failed) == (2, 1)
    rows = {r["run.time_step"]: r for r in _table(result.summary_path)}
    assert rows["1e-08"]["status"] == "complete"
    assert rows["1e-08"]["steps"] == "300"
    assert rows["1.0"]["status"] == "failed"
    assert "run.time_step" in rows["1.0"]["error"]
    assert "exceeds the predicted stable limit" in rows["1.0"]["error"]
    # a failed task runs again on the next sweep (here through --scheduler ADDRESS: an
    # existing cluster); the complete one is skipped
    again = sw.run_sweep(
        tasks, str(tmp_path), scheduler=client.scheduler.address, progress=lambda r: None
    )
    assert (again.ran, again.skipped, again.failed) == (1, 1, 1)


def test_a_task_runs_on_one_numba_thread_in_sweeps_and_calibrations(client):
    """Each task sets numba's thread count in the thread that runs it.

    The worker's pool may be larger: a sweep task goes through `numba_threads_set`, a lab test
    through the calibration's runner.
    """
    from particle_lattice.coupling import calibrate

    def threads():
        import numba

        return numba.get_num_threads()

    assert calibrate._Runner(None, client=client).run([(threads, (), {})] * 2) == [1, 1]

    def in_task():
        with sw.numba_threads_set(1):
            return threads()

    assert client.gather([client.submit(in_task, pure=False) for _ in range(2)]) == [1, 1]


def test_workers_compile_when_the_main_module_imported_numba_first(tmp_path):
    """A first compilation in a worker works when plm's main module imported numba.

    A worker process imports the parent's main module before the Dask Nanny sets its ``env``;
    plm's main module imports particle_lattice (numba, its threads started). A first
    compilation in the worker (a cold cache on a fresh install) re-reads numba's environment:
    with NUMBA_NUM_THREADS given to the workers' ``env`` it found another value than at import
    and raised. A freshly defined function is never in the cache.
    """
    pytest.importorskip("dask.distributed")
    script = tmp_path / "main_like_plm.py"
    script.write_text(
        textwrap.dedent("""
        import particle_lattice  # noqa: F401  (at top level, as the plm console script)
        from particle_lattice.coupling.sweep import _cluster_client


        def compile_fresh(x):
            import numba

            return numba.njit(lambda v: v + 1)(x)


        if __name__ == "__main__":
            client, cluster = _cluster_client(1, None, dashboard=False)
            try:
                print("result", client.submit(compile_fresh, 41, pure=False).result())
            finally:
                client.close()
                cluster.close()
    """)
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_NUM_THREADS"}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=300, cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "result 42" in done.stdout
