"""Result files: writer and reader, XDMF read back with meshio, VTU export, refusals.

Rarely changing tables are written only when they change; other layout versions, foreign and
truncated files are refused with a clear message.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import h5py
import meshio
import numpy as np
import pytest

from particle_lattice.coupling import output, plotting, xdmf
from particle_lattice.coupling.scene import FRAME_FIELDS

N, NB, NT = 40, 90, 60


def _frame(rng, k, n=N, pairs=None, triangles=None):
    pairs = rng.integers(0, n, (NB, 2)) if pairs is None else pairs
    triangles = rng.integers(0, n, (NT, 3)) if triangles is None else triangles
    nc = k + 1
    return {
        "time": 1e-3 * k,
        "step": 10 * k,
        "particles": {
            "position": rng.random((n, 2)),
            "velocity": rng.standard_normal((n, 2)),
            "spin": rng.standard_normal(n),
            "radius": np.full(n, 0.01),
            "grain": np.arange(n) % 3,
            "id": np.arange(n) + 100,
        },
        "bonds": {
            "pairs": pairs,
            "state": rng.integers(0, 3, NB).astype(np.int8),
            "mode": rng.integers(0, 3, NB).astype(np.int8),
            "normal_force": rng.standard_normal(NB),
            "shear_force": rng.standard_normal(NB),
            "moment": rng.standard_normal(NB),
        },
        "contacts": {
            "pairs": rng.integers(0, n, (nc, 2)),
            "normal_force": -rng.random(nc),
            "shear_force": rng.standard_normal(nc),
        },
        "fluid": {"pressure": rng.random(n), "triangles": triangles},
    }


def _write(path, frames, fields=FRAME_FIELDS, close=True, checkpoint=True):
    w = output.ResultWriter(
        str(path),
        scene_text='[scene]\nname = "t"\n',
        scene_name="t",
        n_frames=len(frames) + 2,
        fields=fields,
        history_columns=["kinetic"],
        sizes={"n_particles": N, "n_bonds": NB, "n_contacts": 4, "n_triangles": NT},
        checkpoint=output.state_template({"x": np.zeros((2, 3)), "t": np.float64(0)})
        if checkpoint
        else None,
    )
    for k, fr in enumerate(frames):
        w.add_history({"time": fr["time"], "step": fr["step"], "kinetic": float(k)})
        w.add_cracks(
            {
                "time": np.array([fr["time"]]),
                "x": np.array([0.5]),
                "y": np.array([0.25]),
                "mode": np.array([1 + k % 2], np.int8),
                "state": np.array([1], np.int8),
                "bond": np.array([k]),
                "i": np.array([1]),
                "j": np.array([2]),
            }
        )
        w.write_frame(fr)
        if checkpoint:
            w.write_checkpoint({"x": np.full((k + 1, 3), float(k)), "t": np.float64(k)}, k, k)
    xdmf.write_xdmf(w.path, w.index_rows(), w.fields)
    if close:
        w.close()
    return w


@pytest.fixture
def frames():
    rng = np.random.default_rng(1)
    pairs = rng.integers(0, N, (NB, 2))
    tri = rng.integers(0, N, (NT, 3))
    out = [_frame(rng, k, pairs=pairs, triangles=tri) for k in range(4)]
    # frame 3: a remesh and new bond pairs (particles renumbered)
    out[3]["fluid"]["triangles"] = rng.integers(0, N, (NT + 5, 3))
    out[3]["bonds"]["pairs"] = rng.integers(0, N, (NB, 2))
    return out


def test_frames_histories_cracks_and_checkpoints_read_back(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    with output.open_results(str(path)) as r:
        assert r.status == "complete"
        assert r.layout_version == output.LAYOUT_VERSION
        assert r.n_frames == 4
        assert np.array_equal(r.times(), [fr["time"] for fr in frames])
        for k, fr in enumerate(frames):
            got = r.frame(k)
            for group in ("particles", "bonds", "contacts", "fluid"):
                for name, value in fr[group].items():
                    assert np.array_equal(got[group][name], value), (k, group, name)
        h = r.history()
        assert np.array_equal(h["kinetic"], [0.0, 1.0, 2.0, 3.0])
        c = r.cracks()
        assert np.array_equal(c["bond"], [0, 1, 2, 3])
        state, info = r.last_checkpoint()
        assert info["step"] == 3
        assert info["frames"] == 4
        assert np.array_equal(state["x"], np.full((4, 3), 3.0))
        assert state["t"].shape == ()
        assert "4 of 6 planned" in r.summary()


def test_rarely_changing_tables_are_written_only_when_they_change(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    with h5py.File(path, "r") as f:
        idx = f["frames/index"]
        assert list(idx["particles_from"][:]) == [0, 0, 0, 0]
        assert list(idx["bonds_from"][:]) == [0, 0, 0, 3]
        assert list(idx["mesh_from"][:]) == [0, 0, 0, 3]
        assert f["frames/000001/particles/id"].shape == (0,)
        assert f["frames/000001/bonds/pairs"].shape == (0, 2)
        assert f["frames/000003/bonds/pairs"].shape == (NB, 2)
        assert f["frames/000001/particles/position"].shape == (N, 2)  # moves every frame
        assert int(idx["n_triangles"][3]) == NT + 5


def test_xdmf_files_read_back_with_meshio(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    paths = xdmf.xdmf_paths(str(path))
    for kind in ("particles", "bonds", "contacts", "fluid"):
        with meshio.xdmf.TimeSeriesReader(paths[kind]) as reader:
            points, cells = reader.read_points_cells()
            assert np.array_equal(points, frames[0]["particles"]["position"])
            assert reader.num_steps == len(frames)
            for k, fr in enumerate(frames):
                t, point_data, cell_data = reader.read_data(k)
                assert t == fr["time"]
                if kind == "particles":
                    assert cells[0].type == "vertex"
                    assert np.array_equal(point_data["velocity"], fr["particles"]["velocity"])
                    assert np.array_equal(point_data["radius"], fr["particles"]["radius"])
                    assert np.array_equal(point_data["id"], fr["particles"]["id"])
                elif kind == "bonds":
                    assert cells[0].type == "line"
                    for name in ("state", "mode", "normal_force", "shear_force", "moment"):
                        assert np.array_equal(cell_data[name][0], fr["bonds"][name])
                elif kind == "contacts":
                    assert np.array_equal(
                        cell_data["normal_force"][0], fr["contacts"]["normal_force"]
                    )
                else:
                    assert cells[0].type == "triangle"
                    assert np.array_equal(point_data["pressure"], fr["fluid"]["pressure"])
    # every grid's geometry and topology point at datasets of the declared shape
    import xml.etree.ElementTree as ET

    with h5py.File(path, "r") as f:
        for kind in ("particles", "bonds", "fluid"):
            root = ET.parse(paths[kind]).getroot()
            for item in root.iter("DataItem"):
                h5name, h5path = item.text.strip().split(":")
                assert h5name == "r.h5"
                dims = tuple(int(v) for v in item.get("Dimensions").split())
                assert f[h5path].shape == dims, (kind, h5path)


def test_vtu_export_reads_back(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    with output.open_results(str(path)) as r:
        files = xdmf.export_vtu(r, str(tmp_path))
    assert len([f for f in files if f.endswith(".pvd")]) == 4
    m = meshio.read(tmp_path / "r.bonds.000003.vtu")
    assert np.array_equal(m.cells[0].data, frames[3]["bonds"]["pairs"])
    assert np.array_equal(m.cell_data["normal_force"][0], frames[3]["bonds"]["normal_force"])
    p = meshio.read(tmp_path / "r.particles.000002.vtu")
    assert np.array_equal(p.points[:, :2], frames[2]["particles"]["position"])


def test_plots_are_written(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    with output.open_results(str(path)) as r:
        files = plotting.plot_all(r, str(tmp_path), frame=1, field="spin")
    names = sorted(os.path.basename(f) for f in files)
    assert names == [
        "r.cracks.png",
        "r.frame000001.spin.png",
        "r.histories.png",
        "r.pressure000001.png",
    ]
    for f in files:
        assert os.path.getsize(f) > 1000
    with output.open_results(str(path)) as r, pytest.raises(output.ResultsError, match="speed"):
        plotting.plot_frame(r, 0, "colour", str(tmp_path / "x.png"))


def test_a_file_left_open_reads_in_swmr_mode(tmp_path, frames):
    path = tmp_path / "r.h5"
    w = _write(path, frames[:2], close=False)
    try:
        with output.open_results(str(path)) as r:
            assert r.status == "running"
            assert r.n_frames == 2
            assert np.array_equal(
                r.frame(1)["particles"]["position"], frames[1]["particles"]["position"]
            )
    finally:
        w.close()


def test_other_layout_versions_and_foreign_files_are_refused(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames[:1])
    old = tmp_path / "old.h5"
    shutil.copy(path, old)
    with h5py.File(old, "r+") as f:
        f.attrs["layout_version"] = 0
    with pytest.raises(output.ResultsError, match="layout version 0.*reads layout 1"):
        output.open_results(str(old))
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(output.ResultsError, match="not a particle-lattice result"):
        output.open_results(str(other))
    text = tmp_path / "text.h5"
    text.write_text("hello")
    with pytest.raises(output.ResultsError, match="not an HDF5 file"):
        output.open_results(str(text))


def _plm(*argv):
    return subprocess.run(
        [sys.executable, "-m", "particle_lattice.coupling.cli", *argv],
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_truncated_file_is_refused_by_info_plot_export_and_restart(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    cut = tmp_path / "cut.h5"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    for argv in (
        ["info", str(cut)],
        ["plot", str(cut)],
        ["export", str(cut), "--vtu"],
        ["run", "--restart", str(cut)],
    ):
        r = _plm(*argv)
        assert r.returncode == 2, (argv, r.stderr)
        assert "truncated" in r.stderr, (argv, r.stderr)
        assert "Traceback" not in r.stderr


def test_info_prints_what_the_file_holds(tmp_path, frames):
    path = tmp_path / "r.h5"
    _write(path, frames)
    r = _plm("info", str(path))
    assert r.returncode == 0, r.stderr
    for words in ("status      complete", "frames      4 of 6", "cracks      4 events", "kinetic"):
        assert words in r.stdout


def test_writer_refuses_more_frames_than_created(tmp_path, frames):
    w = _write(tmp_path / "r.h5", frames, close=False)
    w.write_frame(frames[0])
    w.write_frame(frames[0])
    with pytest.raises(output.ResultsError, match="all 6 frames"):
        w.write_frame(frames[0])
    w.close()
