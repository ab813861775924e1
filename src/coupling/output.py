"""Result files: HDF5 (h5py) written incrementally, read back, with XDMF and VTU (docs/results.md).

One run writes one HDF5 file: the scene it ran, frames at the output interval (particles,
bonds, contacts, fluid), histories of scalars every few steps, the crack events as a table,
and checkpoints for `plm run --restart`. The layout is versioned (`LAYOUT_VERSION`);
docs/results.md describes every group and dataset with its unit and sign.

Crash safety: the writer creates every group and dataset before the run starts (the number of
frames and checkpoints is known from the scene), then switches the file to HDF5's single-writer
multiple-reader mode (SWMR), in which the library orders its metadata writes so that the file on
disk is always consistent. Each frame is written, the file flushed, and only then is the frame
appended to ``frames/index``: a run killed at any moment, even with SIGKILL, leaves a file that
opens (`ResultFile` opens an unclosed file in SWMR read mode) and holds every frame listed in
the index. A cleanly closed file opens in any HDF5 reader (ParaView, meshio, h5py); one left by
a killed run needs SWMR read mode, or ``h5clear -s``, or ``plm run --restart``.

Data that rarely changes (particle ids, radii, grains, bond pairs, triangles) is written only
in the frames where it changed; ``frames/index/*_from`` names the frame that holds it.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass

import h5py
import numpy as np

__all__ = [
    "LAYOUT_VERSION",
    "ResultFile",
    "ResultWriter",
    "ResultsError",
    "open_results",
]

#: Version of the HDF5 layout described in docs/results.md. Readers refuse other versions.
LAYOUT_VERSION = 1
FORMAT_NAME = "particle-lattice results"
MAX_FRAMES = 20000  # frames are created up front (crash safety): refuse absurd counts
CHUNK_ROWS = 65536

# (group, name, dtype, trailing shape, field that enables it or None = always, topology)
_FRAME_DATASETS = (
    ("particles", "position", "f8", (2,), None, False),
    ("particles", "velocity", "f8", (2,), "velocity", False),
    ("particles", "spin", "f8", (), "spin", False),
    ("particles", "id", "i8", (), None, True),
    ("particles", "vertex", "i4", (), None, True),
    ("particles", "radius", "f8", (), "radius", True),
    ("particles", "grain", "i4", (), "grain", True),
    ("bonds", "pairs", "i4", (2,), "bonds", True),
    ("bonds", "state", "i1", (), "bonds", False),
    ("bonds", "mode", "i1", (), "bonds", False),
    ("bonds", "normal_force", "f8", (), "bond_forces", False),
    ("bonds", "shear_force", "f8", (), "bond_forces", False),
    ("bonds", "moment", "f8", (), "bond_forces", False),
    ("contacts", "pairs", "i4", (2,), "contacts", False),
    ("contacts", "normal_force", "f8", (), "contacts", False),
    ("contacts", "shear_force", "f8", (), "contacts", False),
    ("fluid", "pressure", "f8", (), "pressure", False),
    ("fluid", "triangles", "i4", (3,), "pressure", True),
)
_TOPOLOGY_REF = {"particles": "particles_from", "bonds": "bonds_from", "fluid": "mesh_from"}
_SIZE_COLUMN = {
    "particles": "n_particles",
    "bonds": "n_bonds",
    "contacts": "n_contacts",
    "fluid": "n_triangles",
}
_INDEX_COLUMNS = (
    ("time", "f8"),
    ("step", "i8"),
    ("n_particles", "i8"),
    ("n_bonds", "i8"),
    ("n_contacts", "i8"),
    ("n_triangles", "i8"),
    ("particles_from", "i8"),
    ("bonds_from", "i8"),
    ("mesh_from", "i8"),
)
CRACK_COLUMNS = (
    ("time", "f8"),
    ("x", "f8"),
    ("y", "f8"),
    ("mode", "i1"),
    ("state", "i1"),
    ("bond", "i8"),
    ("i", "i8"),
    ("j", "i8"),
)
_CHECKPOINT_INDEX = (
    ("slot", "i8"),
    ("step", "i8"),
    ("time", "f8"),
    ("frames", "i8"),
    ("history", "i8"),
    ("cracks", "i8"),
)


class ResultsError(RuntimeError):
    """A result file that cannot be read or continued; the message says why and what to do."""


def frame_group_name(k: int) -> str:
    """HDF5 path of frame ``k``."""
    return f"frames/{k:06d}"


def _chunk(rows_hint: int, trailing: tuple) -> tuple:
    return (int(min(max(rows_hint, 1), CHUNK_ROWS)), *trailing)


MAX_RANK = 4  # rank of the arrays a checkpoint can hold


@dataclass(frozen=True)
class CheckpointEntry:
    """One array of the checkpoint state: its dtype (the shape is stored with each write)."""

    dtype: str


def state_template(state: dict) -> dict:
    """The template of a checkpoint state (name -> `CheckpointEntry`) from one example state."""
    out = {}
    for name, value in state.items():
        a = np.asarray(value)
        if a.ndim > MAX_RANK:
            raise ValueError(f"checkpoint array {name!r} has rank {a.ndim} > {MAX_RANK}")
        out[name] = CheckpointEntry(a.dtype.str)
    return out


class ResultWriter:
    """Writes one result file incrementally (see the module docstring and docs/results.md).

    Parameters
    ----------
    path : str
        The HDF5 file [created; an existing file is replaced once the new one is set up].
    scene_text : str
        The scene file as run (stored verbatim).
    scene_name : str
    n_frames : int
        Frames to create (the run writes at most this many), in ``[1, MAX_FRAMES]``.
    fields : sequence of str
        Frame fields (`coupling.scene.FRAME_FIELDS`); positions and ids are always written.
    history_columns : sequence of str
        Names of the scalar histories (each float64; ``step`` is int64 and always present).
    sizes : dict
        Row-count hints for chunking: ``n_particles``, ``n_bonds``, ``n_contacts``,
        ``n_triangles``.
    checkpoint : dict or None
        Template of the checkpoint state (`state_template`), or None for no checkpoints.
    compression : int
        gzip level (0: none) of integer data; float data too with ``compress_floats``.
    attrs : dict
        Extra root attributes (JSON-serialisable scalars and strings).
    """

    def __init__(
        self,
        path: str,
        *,
        scene_text: str,
        scene_name: str,
        n_frames: int,
        fields,
        history_columns,
        sizes: dict,
        checkpoint: dict | None = None,
        compression: int = 1,
        compress_floats: bool = False,
        attrs: dict | None = None,
        publish: bool = True,
    ):
        if not 1 <= int(n_frames) <= MAX_FRAMES:
            raise ValueError(
                f"n_frames must be in [1, {MAX_FRAMES}] (frames are created up front), "
                f"got {n_frames}; use a longer output interval"
            )
        self.path = os.path.abspath(path)
        self.n_frames = int(n_frames)
        self.fields = tuple(fields)
        self.history_columns = ("time", "step", *[c for c in history_columns if c != "time"])
        self.checkpoint_template = checkpoint
        self._compression = int(compression)
        self._compress_floats = bool(compress_floats)
        self.frames_written = 0
        self.history_rows = 0
        self.crack_rows = 0
        self.checkpoints_written = 0
        self._history_buffer: list[dict] = []
        self._crack_buffer: list[dict] = []
        self._last_topology: dict = {}
        self._topology_from = {"particles_from": -1, "bonds_from": -1, "mesh_from": -1}
        self._rows: list[dict] = []  # index rows of the written frames (for the XDMF)
        self.closed = False
        folder = os.path.dirname(self.path)
        fd, self._tmp = tempfile.mkstemp(dir=folder, prefix=".plm-", suffix=".h5")
        os.close(fd)
        self.file = None
        try:
            self.file = h5py.File(self._tmp, "w", libver="latest")
            self._create(scene_text, scene_name, sizes, attrs or {})
            if publish:
                self.publish()
        except BaseException:
            self.discard()
            raise

    def publish(self) -> None:
        """Switch the file to SWMR mode and move it to its path (replacing an older file).

        Until then the file lives under a temporary name in the same folder; `copy_from` fills
        it first when a run is continued.
        """
        self.file.swmr_mode = True
        self.file.flush()
        os.replace(self._tmp, self.path)
        self._tmp = None

    def discard(self) -> None:
        """Close and delete a file that was not published."""
        try:
            if self.file is not None:
                self.file.close()
        except Exception:  # noqa: S110 - cleaning up after the real error
            pass
        if self._tmp is not None and os.path.exists(self._tmp):
            os.unlink(self._tmp)
        self.closed = True

    # --- creation ------------------------------------------------------------------------------
    def _filters(self, dtype: str) -> dict:
        level = self._compression
        if level == 0 or (dtype.startswith("f") and not self._compress_floats):
            return {}
        return {"compression": "gzip", "compression_opts": level, "shuffle": True}

    def _extendable(self, where, name, dtype, trailing=(), rows_hint=1024):
        return where.create_dataset(
            name,
            shape=(0, *trailing),
            maxshape=(None, *trailing),
            chunks=_chunk(rows_hint, trailing),
            dtype=dtype,
            **self._filters(dtype),
        )

    def _create(self, scene_text, scene_name, sizes, attrs) -> None:
        f = self.file
        f.attrs["format"] = FORMAT_NAME
        f.attrs["layout_version"] = LAYOUT_VERSION
        f.attrs["scene_name"] = scene_name
        f.attrs["frames_planned"] = self.n_frames
        f.attrs["fields"] = json.dumps(list(self.fields))
        from particle_lattice import __version__

        f.attrs["created_by"] = f"particle-lattice {__version__}"
        for k, v in attrs.items():
            f.attrs[k] = v
        f.create_dataset("scene", data=scene_text, dtype=h5py.string_dtype("utf-8"))
        f.create_dataset("status", data=np.array(b"running", dtype="S16"))
        index = f.create_group("frames/index")
        for name, dt in _INDEX_COLUMNS:
            self._extendable(index, name, dt, rows_hint=256)
        self._datasets = [d for d in _FRAME_DATASETS if d[4] is None or d[4] in self.fields]
        hint = {
            "particles": sizes.get("n_particles", 1),
            "bonds": sizes.get("n_bonds", 1),
            "contacts": sizes.get("n_contacts", 1),
            "fluid": sizes.get("n_particles", 1),
        }
        for k in range(self.n_frames):
            g = f.create_group(frame_group_name(k))
            for group, name, dt, trailing, _, _ in self._datasets:
                rows = sizes.get("n_triangles", 1) if name == "triangles" else hint[group]
                self._extendable(g, f"{group}/{name}", dt, trailing, rows)
        hist = f.create_group("history")
        for name in self.history_columns:
            self._extendable(hist, name, "i8" if name == "step" else "f8", rows_hint=4096)
        cracks = f.create_group("cracks")
        for name, dt in CRACK_COLUMNS:
            self._extendable(cracks, name, dt, rows_hint=4096)
        cp = f.create_group("checkpoints")
        for name, dt in _CHECKPOINT_INDEX:
            self._extendable(cp, f"index/{name}", dt, rows_hint=64)
        if self.checkpoint_template is not None:
            names = list(self.checkpoint_template)
            cp.attrs["names"] = json.dumps(names)
            for slot in (0, 1):
                sg = cp.create_group(f"slot{slot}")
                sg.create_dataset("shapes", shape=(len(names), MAX_RANK + 1), dtype="i8")
                for name, e in self.checkpoint_template.items():
                    self._extendable(sg, name, e.dtype, rows_hint=CHUNK_ROWS)

    # --- writing ---------------------------------------------------------------------------
    @staticmethod
    def _put(ds, values) -> None:
        a = np.asarray(values, dtype=ds.dtype)
        if a.shape[0] > ds.shape[0]:
            ds.resize(a.shape[0], axis=0)
        if a.shape[0]:
            ds[: a.shape[0]] = a

    def _append(self, ds, values) -> None:
        a = np.asarray(values, dtype=ds.dtype)
        n = ds.shape[0]
        ds.resize(n + a.shape[0], axis=0)
        if a.shape[0]:
            ds[n:] = a

    def write_frame(self, frame: dict) -> int:
        """Write one frame and the buffered histories and cracks; return its index.

        ``frame`` holds ``time`` [s], ``step`` and the tables ``particles``, ``bonds``,
        ``contacts``, ``fluid`` (dicts of arrays named as in docs/results.md; ``bonds``,
        ``contacts`` and ``fluid`` may be None). The frame is listed in ``frames/index`` only
        after its data has been flushed.
        """
        if self.frames_written >= self.n_frames:
            raise ResultsError(
                f"all {self.n_frames} frames of {self.path} are written; the run wrote more "
                "frames than its output interval allows"
            )
        k = self.frames_written
        g = self.file[frame_group_name(k)]
        sizes = {"n_particles": 0, "n_bonds": 0, "n_contacts": 0, "n_triangles": 0}
        p = frame["particles"]
        n = int(np.asarray(p["position"]).shape[0])
        tables = {
            "particles": dict(p, vertex=np.arange(n, dtype=np.int32)),
            "bonds": frame.get("bonds"),
            "contacts": frame.get("contacts"),
            "fluid": frame.get("fluid"),
        }
        sizes["n_particles"] = n
        if tables["bonds"] is not None and "bonds" in self.fields:
            sizes["n_bonds"] = int(np.asarray(tables["bonds"]["pairs"]).shape[0])
        if tables["contacts"] is not None and "contacts" in self.fields:
            sizes["n_contacts"] = int(np.asarray(tables["contacts"]["pairs"]).shape[0])
        if tables["fluid"] is not None and "pressure" in self.fields:
            sizes["n_triangles"] = int(np.asarray(tables["fluid"]["triangles"]).shape[0])
        changed = {}
        for group in _TOPOLOGY_REF:
            t = tables[group]
            if t is None:
                continue
            names = [d[1] for d in self._datasets if d[0] == group and d[5]]
            cur = {name: np.asarray(t[name]) for name in names if name in t}
            last = self._last_topology.get(group)
            same = last is not None and all(
                last[nm].shape == a.shape and np.array_equal(last[nm], a) for nm, a in cur.items()
            )
            changed[group] = not same
            if not same:
                self._last_topology[group] = {nm: a.copy() for nm, a in cur.items()}
                self._topology_from[_TOPOLOGY_REF[group]] = k
        for group, name, _, _, _, topo in self._datasets:
            t = tables[group]
            if t is None or name not in t:
                continue
            if topo and not changed.get(group, True):
                continue
            self._put(g[f"{group}/{name}"], t[name])
        self._flush_tables()
        self.file.flush()
        row = {"time": float(frame["time"]), "step": int(frame["step"]), **sizes}
        row.update(self._topology_from)
        index = self.file["frames/index"]
        for name, _ in _INDEX_COLUMNS:
            self._append(index[name], [row[name]])
        self.file.flush()
        self._rows.append(row)
        self.frames_written += 1
        return k

    def add_history(self, row: dict) -> None:
        """Buffer one history row (written with the next frame or checkpoint)."""
        self._history_buffer.append(row)

    def add_cracks(self, events: dict) -> None:
        """Buffer crack events: a dict of equal-length arrays named as `CRACK_COLUMNS`."""
        if len(events["time"]):
            self._crack_buffer.append(events)

    def _flush_tables(self) -> None:
        if self._history_buffer:
            hist = self.file["history"]
            rows = self._history_buffer
            for name in self.history_columns:
                self._append(hist[name], [r.get(name, np.nan) for r in rows])
            self.history_rows += len(rows)
            self._history_buffer = []
        if self._crack_buffer:
            cracks = self.file["cracks"]
            for name, _ in CRACK_COLUMNS:
                self._append(cracks[name], np.concatenate([e[name] for e in self._crack_buffer]))
            self.crack_rows += sum(len(e["time"]) for e in self._crack_buffer)
            self._crack_buffer = []

    def write_checkpoint(self, state: dict, step: int, time: float) -> None:
        """Write the complete state into the slot not holding the last checkpoint.

        The checkpoint is listed in ``checkpoints/index`` only once its data is flushed, so the
        previous checkpoint stays valid until the new one is complete.
        """
        if self.checkpoint_template is None:
            raise ResultsError("this result file was created without checkpoints")
        if set(state) != set(self.checkpoint_template):
            missing = set(self.checkpoint_template) ^ set(state)
            raise ResultsError(f"checkpoint state does not match its template: {sorted(missing)}")
        self._flush_tables()
        slot = self.checkpoints_written % 2
        sg = self.file[f"checkpoints/slot{slot}"]
        shapes = np.full((len(self.checkpoint_template), MAX_RANK + 1), -1, dtype=np.int64)
        for row, name in enumerate(self.checkpoint_template):
            a = np.asarray(state[name])
            self._put(sg[name], a.reshape(-1))
            shapes[row, 0] = a.ndim
            shapes[row, 1 : 1 + a.ndim] = a.shape
        sg["shapes"][...] = shapes
        self.file.flush()
        index = self.file["checkpoints/index"]
        row = {
            "slot": slot,
            "step": int(step),
            "time": float(time),
            "frames": self.frames_written,
            "history": self.history_rows,
            "cracks": self.crack_rows,
        }
        for name, _ in _CHECKPOINT_INDEX:
            self._append(index[name], [row[name]])
        self.file.flush()
        self.checkpoints_written += 1

    def index_rows(self) -> list[dict]:
        """The index rows of the frames written so far (for `coupling.xdmf`)."""
        return list(self._rows)

    def close(self, status: str = "complete") -> None:
        """Write the buffered rows, set the status and close the file."""
        if self.closed:
            return
        self._flush_tables()
        self.file["status"][()] = np.array(status.encode()[:16], dtype="S16")
        self.file.flush()
        self.file.close()
        self.closed = True

    # copying the beginning of an earlier file (restart) -------------------------------------
    def copy_from(self, old: ResultFile, frames: int, history: int, cracks: int) -> None:
        """Copy the first ``frames`` frames, ``history`` rows and ``cracks`` rows of ``old``."""
        src = old.file
        for k in range(frames):
            g_old = src[frame_group_name(k)]
            g_new = self.file[frame_group_name(k)]
            for group, name, _, _, _, _ in self._datasets:
                path = f"{group}/{name}"
                if path in g_old and g_old[path].shape[0]:
                    self._put(g_new[path], g_old[path][()])
        for name, _ in _INDEX_COLUMNS:
            self._append(self.file["frames/index"][name], src["frames/index"][name][:frames])
        for name in self.history_columns:
            self._append(self.file["history"][name], src["history"][name][:history])
        for name, _ in CRACK_COLUMNS:
            self._append(self.file["cracks"][name], src["cracks"][name][:cracks])
        self.frames_written, self.history_rows, self.crack_rows = frames, history, cracks
        idx = src["frames/index"]
        self._rows = [
            {name: idx[name][k].item() for name, _ in _INDEX_COLUMNS} for k in range(frames)
        ]
        if frames:
            last = self._rows[-1]
            self._topology_from = {key: int(last[key]) for key in self._topology_from}
            for group, ref in _TOPOLOGY_REF.items():
                holder = int(last[ref])
                if holder < 0:
                    continue
                g_old = src[frame_group_name(holder)]
                names = [d[1] for d in self._datasets if d[0] == group and d[5]]
                self._last_topology[group] = {
                    nm: g_old[f"{group}/{nm}"][()] for nm in names if f"{group}/{nm}" in g_old
                }
                if group == "particles":
                    self._last_topology[group]["vertex"] = np.arange(
                        int(last["n_particles"]), dtype=np.int32
                    )
        self.file.flush()


# --------------------------------------------------------------------------------------------
# reading


def _open_h5(path: str) -> h5py.File:
    if not os.path.exists(path):
        raise ResultsError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise ResultsError(f"{path}: not an HDF5 file (no HDF5 signature)")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        text = str(exc)
        if "already open for write" in text or "SWMR" in text:
            try:
                return h5py.File(path, "r", libver="latest", swmr=True)
            except OSError as exc2:
                text = str(exc2)
        if "truncated" in text or "eof" in text.lower():
            raise ResultsError(
                f"{path} is truncated (the file is shorter than its own metadata says: "
                f"copied or written only in part); it cannot be read. HDF5 said: {text}"
            ) from None
        raise ResultsError(f"{path} cannot be opened as a result file. HDF5 said: {text}") from None


class ResultFile:
    """A result file opened for reading (also one left open by a killed run).

    Attributes
    ----------
    path : str
    layout_version : int
    scene_text : str
        The scene file the run was started with.
    status : str
        ``running`` (still being written, or the run was killed), ``complete``,
        ``interrupted`` (Ctrl-C), ``stopped`` (ended early by the scene, e.g. a plateau).
    n_frames : int
        Complete frames.
    """

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        self.file = _open_h5(self.path)
        try:
            self._check()
        except BaseException:
            self.file.close()
            raise

    def _check(self) -> None:
        f = self.file
        if f.attrs.get("format") != FORMAT_NAME:
            raise ResultsError(f"{self.path} is an HDF5 file but not a particle-lattice result")
        self.layout_version = int(f.attrs.get("layout_version", -1))
        if self.layout_version != LAYOUT_VERSION:
            raise ResultsError(
                f"{self.path} has result layout version {self.layout_version}; this version of "
                f"particle-lattice reads layout {LAYOUT_VERSION} only (docs/results.md lists "
                "the changes); open it with the version that wrote it "
                f"({f.attrs.get('created_by', 'unknown')})"
            )
        try:
            self.scene_text = f["scene"][()].decode()
            self.status = f["status"][()].decode().rstrip("\x00")
            self.n_frames = int(f["frames/index/time"].shape[0])
            self.fields = tuple(json.loads(f.attrs["fields"]))
        except (KeyError, OSError) as exc:
            raise ResultsError(f"{self.path}: damaged result file ({exc})") from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        """Close the file."""
        self.file.close()

    # --- contents ----------------------------------------------------------------------------
    @property
    def attrs(self) -> dict:
        """Root attributes."""
        return dict(self.file.attrs)

    def index(self) -> dict:
        """The frame index: a dict of arrays (``time``, ``step``, sizes, ``*_from``)."""
        n = self.n_frames
        return {name: self.file["frames/index"][name][:n] for name, _ in _INDEX_COLUMNS}

    def times(self) -> np.ndarray:
        """Times of the complete frames [s]."""
        return self.file["frames/index/time"][: self.n_frames]

    def frame(self, k: int) -> dict:
        """Frame ``k`` (negative counts from the end) as nested dicts of arrays."""
        n = self.n_frames
        if n == 0:
            raise ResultsError(f"{self.path} holds no complete frame")
        if not -n <= k < n:
            raise ResultsError(f"frame {k} does not exist: {self.path} holds frames 0 to {n - 1}")
        k = k % n
        idx = {name: int(self.file["frames/index"][name][k]) for name, _ in _INDEX_COLUMNS[1:]}
        out: dict = {"index": k, "time": float(self.file["frames/index/time"][k]), **idx}
        for group in ("particles", "bonds", "contacts", "fluid"):
            size = idx[_SIZE_COLUMN[group]]
            table = {}
            for g, name, _, _, _, topo in _FRAME_DATASETS:
                if g != group:
                    continue
                holder = idx[_TOPOLOGY_REF[group]] if topo else k
                path = f"{frame_group_name(holder)}/{group}/{name}"
                if holder < 0 or path not in self.file:
                    continue
                ds = self.file[path]
                rows = size if name != "triangles" else idx["n_triangles"]
                if group == "particles":
                    rows = idx["n_particles"]
                table[name] = ds[:rows]
            out[group] = table if table else None
        return out

    def history(self) -> dict:
        """The scalar histories: a dict of arrays (``time`` [s], ``step``, ...)."""
        h = self.file["history"]
        n = h["time"].shape[0]
        return {name: h[name][:n] for name in h}

    def cracks(self) -> dict:
        """The crack events (`CRACK_COLUMNS`): a dict of arrays."""
        c = self.file["cracks"]
        n = c["time"].shape[0]
        return {name: c[name][:n] for name, _ in CRACK_COLUMNS}

    def checkpoints(self) -> dict:
        """The checkpoint index (``slot``, ``step``, ``time``, ``frames``, ``history``, ...)."""
        c = self.file["checkpoints/index"]
        n = c["step"].shape[0]
        return {name: c[name][:n] for name, _ in _CHECKPOINT_INDEX}

    def last_checkpoint(self) -> tuple[dict, dict]:
        """``(state, info)`` of the newest complete checkpoint."""
        idx = self.checkpoints()
        if idx["step"].size == 0:
            raise ResultsError(
                f"{self.path} holds no complete checkpoint to restart from (the run was stopped "
                "before its first checkpoint, or the scene sets output.checkpoint_every = 0)"
            )
        k = idx["step"].size - 1
        info = {name: idx[name][k].item() for name in idx}
        cp = self.file["checkpoints"]
        names = json.loads(cp.attrs["names"])
        sg = cp[f"slot{info['slot']}"]
        shapes = sg["shapes"][()]
        state = {}
        for name, row in zip(names, shapes, strict=True):
            shape = tuple(int(v) for v in row[1 : 1 + int(row[0])])
            size = int(np.prod(shape)) if shape else 1
            state[name] = sg[name][:size].reshape(shape)
        return state, info

    def summary(self) -> str:
        """A few lines on what the file holds (for ``plm info``)."""
        lines = [
            f"file        {self.path}",
            f"scene       {self.file.attrs.get('scene_name', '?')}",
            f"layout      version {self.layout_version} ({self.file.attrs.get('created_by', '')})",
            f"status      {self.status}"
            + (" (still being written, or the run was killed)" if self.status == "running" else ""),
        ]
        t = self.times()
        planned = int(self.file.attrs.get("frames_planned", 0))
        if self.n_frames:
            idx = self.index()
            lines.append(
                f"frames      {self.n_frames} of {planned} planned, t = {t[0]:.6g} .. "
                f"{t[-1]:.6g} s, steps {int(idx['step'][0])} .. {int(idx['step'][-1])}"
            )
            lines.append(
                f"last frame  {int(idx['n_particles'][-1])} particles, "
                f"{int(idx['n_bonds'][-1])} bonds, {int(idx['n_contacts'][-1])} contacts, "
                f"{int(idx['n_triangles'][-1])} fluid triangles"
            )
        else:
            lines.append(f"frames      0 of {planned} planned")
        lines.append(f"fields      {', '.join(self.fields)}")
        h = self.history()
        if h["time"].size:
            cols = [c for c in h if c not in ("time", "step")]
            lines.append(
                f"history     {h['time'].size} rows, t = {h['time'][0]:.6g} .. "
                f"{h['time'][-1]:.6g} s: {', '.join(sorted(cols))}"
            )
        else:
            lines.append("history     0 rows")
        c = self.cracks()
        n_c = c["time"].size
        tens = int(np.count_nonzero(c["mode"] == 1)) if n_c else 0
        lines.append(f"cracks      {n_c} events ({tens} tensile, {n_c - tens} shear)")
        cp = self.checkpoints()
        if cp["step"].size:
            lines.append(
                f"checkpoint  {cp['step'].size} written, last at step {int(cp['step'][-1])}, "
                f"t = {cp['time'][-1]:.6g} s"
            )
        else:
            lines.append("checkpoint  none")
        size = os.path.getsize(self.path)
        lines.append(f"size        {size / 1e6:.3f} MB")
        return "\n".join(lines)


def open_results(path: str) -> ResultFile:
    """Open a result file for reading (`ResultFile`); refuse damaged or foreign files."""
    return ResultFile(path)
