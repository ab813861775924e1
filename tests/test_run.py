"""Running scene files: results, restart bit for bit, SIGKILL, Ctrl-C, block caving, plm run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numba
import numpy as np
import pytest

from particle_lattice.coupling import output, runner
from particle_lattice.coupling import scene as sc
from particle_lattice.coupling.scenes import block_caving as bcv

# A small specimen in compression: bonds break in tension and shear, broken pairs become
# contacts; about 1,800 steps.
SPECIMEN = """
[scene]
name = "specimen"
thickness = 0.01

[packing]
kind = "triangular"
radius = 1e-3
nx = 14
ny = 16

[material]
kind = "continuum"
young = 30e9
poisson = 0.2
density = 2600.0
tensile_strength = 5e6
cohesion = 15e6
damping_ratio = 0.1

[contacts]
restitution = 0.5

[[boundary]]
region = { kind = "strip", side = "bottom", width = 0.5e-3 }
hold = "all"

[[boundary]]
region = { kind = "strip", side = "top", width = 0.5e-3 }
hold = "all"
velocity = [0.0, -2.0]
scale = { kind = "ramp", value = 1.0, duration = 2e-5 }

[output]
every = 120
history_every = 10
checkpoint_every = 2

[run]
steps = 1800
"""


def _scene(text=SPECIMEN):
    return sc.parse_scene(text, "specimen.toml")


def _run(path, text=SPECIMEN, stop_after_frames=None):
    run = runner.SceneRun(_scene(text), text, str(path))
    if stop_after_frames is not None:
        trigger, action = run.sim._actions[-1]

        def stopping(view):
            if run.frames + 1 >= stop_after_frames:
                run.request_stop()
            action(view)

        run.sim._actions[-1] = (trigger, stopping)
    return run.run()


def _same_results(a_path, b_path) -> list[str]:
    """Names of everything that differs between two result files (empty: bit for bit)."""
    diffs = []
    with output.open_results(str(a_path)) as a, output.open_results(str(b_path)) as b:
        if a.n_frames != b.n_frames:
            return [f"frames {a.n_frames} != {b.n_frames}"]
        for k in range(a.n_frames):
            fa, fb = a.frame(k), b.frame(k)
            if fa["time"] != fb["time"]:
                diffs.append(f"frame {k} time")
            for group in ("particles", "bonds", "contacts", "fluid"):
                ta, tb = fa[group] or {}, fb[group] or {}
                for name in set(ta) | set(tb):
                    if name not in ta or name not in tb or not np.array_equal(ta[name], tb[name]):
                        diffs.append(f"frame {k} {group}/{name}")
        for table in ("index", "history", "cracks"):
            ta, tb = getattr(a, table)(), getattr(b, table)()
            for name in set(ta) | set(tb):
                if not np.array_equal(ta[name], tb[name], equal_nan=True):
                    diffs.append(f"{table}/{name}")
    return diffs


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run, on one thread."""
    path = tmp_path_factory.mktemp("ref") / "ref.h5"
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        result = _run(path)
    finally:
        numba.set_num_threads(before)
    return path, result


def test_a_run_writes_frames_histories_and_cracks(reference):
    path, result = reference
    assert result.status == "complete"
    assert result.steps == 1800
    with output.open_results(str(path)) as r:
        assert r.status == "complete"
        assert r.n_frames == 1800 // 120 + 1
        assert list(r.index()["step"]) == list(range(0, 1801, 120))
        last = r.frame(-1)
        # bonds broke in both modes and broken pairs touch as contacts
        assert np.count_nonzero(last["bonds"]["state"] == 2) > 10
        assert set(np.unique(last["bonds"]["mode"])) >= {1, 2}
        assert last["contacts"]["pairs"].shape[0] > 0
        # compressive (the unclipped dashpot may pull while a pair separates)
        assert np.mean(last["contacts"]["normal_force"]) < 0.0
        h = r.history()
        assert np.array_equal(h["step"], np.arange(0, 1801, 10))
        # the energy ledger closes to first order in the step where bonds break and contacts
        # slide (docs/design.md): measured 2.7e-3 of the work done
        assert abs(h["balance_error"][-1]) < 1e-2 * h["external_work"][-1]
        c = r.cracks()
        failed = np.count_nonzero(last["bonds"]["state"] != 0)
        assert h["broken_tensile"][-1] + h["broken_shear"][-1] == failed
        assert np.count_nonzero(c["state"] == 1) == failed  # one yield event per failed bond
        assert np.all(np.diff(c["time"]) >= 0)
        # the held top row moved down at the ramped velocity: x(t) = integral of v(t)
        y0 = r.frame(0)["particles"]["position"][:, 1]
        top = y0 >= y0.max() - 0.5e-3
        ids0 = r.frame(0)["particles"]["id"]
        idl = last["particles"]["id"]
        assert np.array_equal(ids0, idl)
        dy = last["particles"]["position"][top, 1] - y0[top]
        t = last["time"]
        # velocity updated every 10 steps (piecewise constant): within one control interval
        expected = -2.0 * (t - 1e-5)
        dt = r.attrs["time_step"]
        assert np.allclose(dy, expected, atol=2.0 * 10 * dt)


@pytest.mark.parametrize("threads", [1, 2])
def test_restart_continues_bit_for_bit(reference, tmp_path, threads):
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip(
            f"needs {threads} numba threads, this machine has {numba.config.NUMBA_NUM_THREADS}"
        )
    ref_path, _ = reference
    path = tmp_path / "b.h5"
    before = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        stopped = _run(path, stop_after_frames=7)
        assert stopped.status == "interrupted"
        with output.open_results(str(path)) as r:
            assert r.n_frames == 7
            assert r.checkpoints()["step"][-1] == 6 * 120
        again = runner.SceneRun.restart(str(path)).run()
    finally:
        numba.set_num_threads(before)
    assert again.status == "complete"
    assert _same_results(ref_path, path) == []


def test_restart_refuses_a_complete_run_and_other_layouts(reference, tmp_path):
    ref_path, _ = reference
    with pytest.raises(output.ResultsError, match="complete; there is nothing to continue"):
        runner.SceneRun.restart(str(ref_path))
    old = tmp_path / "old.h5"
    _run(old, stop_after_frames=3)
    with h5py.File(old, "r+") as f:
        f.attrs["layout_version"] = 0
    with pytest.raises(output.ResultsError, match="layout version 0"):
        runner.SceneRun.restart(str(old))


def _plm(*argv, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "particle_lattice.coupling.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _frames_on_disk(path) -> int:
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            return int(f["frames/index"].shape[0])
    except (OSError, KeyError):
        return 0


def _wait_for_frames(proc, path, n, timeout=300.0) -> int:
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"plm run ended early: {proc.communicate()[1]}")
        k = _frames_on_disk(path)
        if k >= n:
            return k
        time.sleep(0.02)
    raise AssertionError("timed out waiting for frames")


def test_sigkill_leaves_every_completed_frame_and_restart_completes(reference, tmp_path):
    ref_path, _ = reference
    scene_file = tmp_path / "specimen.toml"
    scene_file.write_text(SPECIMEN)
    path = tmp_path / "killed.h5"
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = _plm("run", str(scene_file), "-o", str(path), "--quiet", "--no-plots", env=env)
    seen = _wait_for_frames(proc, path, 5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    with output.open_results(str(path)) as r:
        assert r.status == "running"
        assert r.n_frames >= seen
        with output.open_results(str(ref_path)) as ref:
            for k in range(r.n_frames):  # every listed frame is complete and correct
                fa, fb = r.frame(k), ref.frame(k)
                assert np.array_equal(fa["particles"]["position"], fb["particles"]["position"])
                assert np.array_equal(fa["bonds"]["state"], fb["bonds"]["state"])
    done = _plm("run", "--restart", str(path), "--quiet", "--no-plots", env=env)
    out, err = done.communicate(timeout=600)
    assert done.returncode == 0, err
    assert _same_results(ref_path, path) == []
    with h5py.File(path, "r") as f:  # closed cleanly: any HDF5 reader opens it
        assert f["status"][()] == b"complete"


def test_ctrl_c_finishes_the_frame_and_closes_the_file(tmp_path):
    scene_file = tmp_path / "specimen.toml"
    scene_file.write_text(SPECIMEN)
    path = tmp_path / "c.h5"
    proc = _plm("run", str(scene_file), "-o", str(path), "--no-plots")
    seen = _wait_for_frames(proc, path, 3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "finishing the current frame" in err
    assert f"plm run --restart {os.path.relpath(path)}" in out or "--restart" in out
    with h5py.File(path, "r") as f:  # closed: no SWMR needed
        assert f["status"][()] == b"interrupted"
        n = int(f["frames/index"].shape[0])
        assert seen <= n <= seen + 2
        assert int(f["checkpoints/index"][-1]["frames"]) == n


def test_plm_run_writes_results_xdmf_and_figures(tmp_path):
    text = SPECIMEN.replace("steps = 1800", "steps = 240")
    scene_file = tmp_path / "small.toml"
    scene_file.write_text(text)
    proc = _plm("run", str(scene_file), cwd=str(tmp_path))
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    names = sorted(os.listdir(tmp_path))
    for expected in (
        "small.h5",
        "small.particles.xdmf",
        "small.bonds.xdmf",
        "small.contacts.xdmf",
        "small.histories.png",
    ):
        assert expected in names
        assert expected in out
    assert any(n.startswith("small.frame000002") and n.endswith(".png") for n in names)
    again = _plm("run", str(scene_file), cwd=str(tmp_path))
    _, err = again.communicate(timeout=300)
    assert again.returncode == 2
    assert "exists: use --force" in err


TINY_CAVING = """
[scene]
name = "caving"
thickness = 0.01
seed = 3

[block_caving]
n_particles = 400
particles_per_grain = 15.0
min_grain_particles = 4
door_width = 2.5
settle_time = 0.12
flow_time = 0.25
stop_on_plateau = inf
density_factor = 10.0

[output]
interval = 0.05
history_every = 1
energy = false
"""


def test_block_caving_scene_runs_the_same_case_as_run_case(tmp_path):
    scene = _scene(TINY_CAVING)
    result = runner.SceneRun(scene, TINY_CAVING, str(tmp_path / "bc.h5")).run()
    from particle_lattice.coupling import build

    cfg = build.block_caving_config(scene.block_caving, 3, 0.01)
    ref = bcv.run_case(bcv.build_scene(cfg), 10.0)
    assert result.steps == ref.steps
    with output.open_results(result.path) as r:
        h = r.history()
        assert np.array_equal(h["time"], ref.times)
        assert np.array_equal(h["discharged_mass"], ref.discharged_mass)
        assert np.array_equal(h["broken_total"], ref.broken_bonds)
        assert np.array_equal(h["separated_tensile"], ref.broken_tensile)
        # mass is conserved: present in the model plus removed is the box mass
        assert np.allclose(h["present_mass"] + h["removed_mass"], ref.box_mass, rtol=1e-12)
        _, case, _ = bcv.from_results(r)
        assert case.flow_rate() == ref.flow_rate()


LOADED = """
[scene]
name = "loaded"
thickness = 0.01

[packing]
kind = "triangular"
radius = 1e-3
nx = 8
ny = 6

[material]
kind = "continuum"
young = 30e9
poisson = 0.2
density = 2600.0

[[boundary]]
region = { kind = "box" }
force = [0.0, -30.0]
scale = { kind = "ramp", value = 1.0, duration = 4e-6, initial = 0.5 }

[output]
every = 50
history_every = 10

[run]
steps = 200
control_interval = 7
"""


def test_time_dependent_loads_give_the_momentum_of_their_impulse(tmp_path):
    # no holds, no gravity: internal forces cancel, so the momentum after N steps is
    # dt * (sum over steps of the load in force), the load updated every control interval
    result = runner.SceneRun(_scene(LOADED), LOADED, str(tmp_path / "l.h5")).run()
    with output.open_results(result.path) as r:
        dt = float(r.attrs["time_step"])
        last = r.frame(-1)
    scene = _scene(LOADED)
    fn = scene.boundary[0].scale
    total = 0.0
    for s in range(200):
        t_update = (s // 7) * 7 * dt  # the load set at the last control step
        total += dt * (-30.0) * fn(t_update)
    from particle_lattice.coupling import build

    mass = build.build_scene(scene).model.particles.mass
    v = last["particles"]["velocity"]
    momentum = float(np.sum(mass * v[:, 1]))
    assert momentum == pytest.approx(total, rel=1e-10)
    assert float(np.sum(mass * v[:, 0])) == pytest.approx(0.0, abs=1e-12 * abs(total))


DAMPED = """
[scene]
name = "damped"
thickness = 0.01

[packing]
kind = "square"
radius = 1e-3
nx = 6
ny = 6

[material]
kind = "micro"
normal_stiffness = 1e7
shear_stiffness = 5e6
density = 2600.0

[gravity]
acceleration = [0.0, -1000.0]

[damping]
local = 0.5
until = 2e-4

[[boundary]]
region = { kind = "strip", side = "bottom", width = 1e-4 }
hold = "all"

[output]
every = 100
history_every = 10

[run]
end_time = 5e-4
"""


def test_local_damping_is_switched_off_at_its_time(tmp_path):
    result = runner.SceneRun(_scene(DAMPED), DAMPED, str(tmp_path / "d.h5")).run()
    with output.open_results(result.path) as r:
        h = r.history()
        dt = float(r.attrs["time_step"])
    before = h["time"] < 2e-4
    after = h["time"] > 2e-4 + 2 * dt
    # the only dissipation is the local damping: it grows until 2e-4 s and stops there
    grew = h["dissipated"][before]
    assert grew[1] > 0.0
    assert grew[-1] > 1.5 * grew[1]
    d_after = h["dissipated"][after]
    assert np.ptp(d_after) <= 1e-12 * d_after[0]
    assert abs(h["balance_error"][-1]) < 1e-6 * h["external_work"][-1]


def test_a_saturated_scene_restarts_bit_for_bit_with_the_implicit_fluid(tmp_path):
    from particle_lattice.coupling.examples import example_text

    text = (
        example_text("saturated-column")
        .replace("ny = 40", "ny = 10")
        .replace("end_time = 0.1", "steps = 120")
        .replace("interval = 5e-3", "every = 20\ncheckpoint_every = 2")
    )
    ref = runner.SceneRun(_scene(text), text, str(tmp_path / "a.h5")).run()
    run = runner.SceneRun(_scene(text), text, str(tmp_path / "b.h5"))
    trigger, action = run.sim._actions[-1]

    def stopping(view):
        if run.frames + 1 >= 4:  # an interrupt between two regular checkpoints
            run.request_stop()
        action(view)

    run.sim._actions[-1] = (trigger, stopping)
    assert run.run().status == "interrupted"
    again = runner.SceneRun.restart(str(tmp_path / "b.h5")).run()
    assert again.steps == ref.steps == 120
    assert _same_results(tmp_path / "a.h5", tmp_path / "b.h5") == []
    with output.open_results(ref.path) as r:
        h = r.history()
        p = r.frame(-1)["fluid"]["pressure"]
    # the load went into the pore pressure, and the fluid's books close to round-off
    assert p.max() > 1e5
    assert np.all(np.abs(h["fluid_mass_error"]) < 1e-12 * h["fluid_mass"])
