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


INDEX_DTYPE = np.dtype(list(_INDEX_COLUMNS))
CRACK_DTYPE = np.dtype(list(CRACK_COLUMNS))
CHECKPOINT_DTYPE = np.dtype(list(_CHECKPOINT_INDEX))


def history_dtype(columns) -> np.dtype:
    """Row type of the history table: ``time`` f8, ``step`` i8, the other columns f8."""
    return np.dtype([(c, "i8" if c == "step" else "f8") for c in columns])


class ResultsError(RuntimeError):
    """A result file that cannot be read or continued; the message says why and what to do."""


# the array whose change makes a group's rarely changing arrays be written again
_TOPOLOGY_KEY = {"particles": "id", "bonds": "pairs", "fluid": "triangles"}


def _key_arrays(v) -> list:
    v = _value(v)
    if isinstance(v, tuple):
        return [np.asarray(a) for a in v]
    a = np.asarray(v)
    if a.ndim == 2 and a.shape[1] == 2:  # pairs: compare as (i, j) columns
        return [a[:, 0], a[:, 1]]
    return [a]


def _value(v):
    """An array given directly or as a callable (evaluated when it is written)."""
    return v() if callable(v) else v


def frame_group_name(k: int) -> str:
    """HDF5 path of frame ``k``."""
    return f"frames/{k:06d}"


def _chunk(rows_hint: int, trailing: tuple) -> tuple:
    return (int(min(max(rows_hint, 1), CHUNK_ROWS)), *trailing)


MAX_RANK = 4  # rank of the arrays a checkpoint can hold


@dataclass(frozen=True)
class CheckpointEntry:
    """One array of the checkpoint state: dtype and size of the example (chunking hint).

    The shape is stored with each write (arrays may change size during a run).
    """

    dtype: str
    size: int = 1


def state_template(state: dict) -> dict:
    """The template of a checkpoint state (name -> `CheckpointEntry`) from one example state."""
    out = {}
    for name, value in state.items():
        a = np.asarray(value)
        if a.ndim > MAX_RANK:
            raise ValueError(f"checkpoint array {name!r} has rank {a.ndim} > {MAX_RANK}")
        out[name] = CheckpointEntry(a.dtype.str, int(a.size))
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
        self._slot_rows: dict = {}  # rows of each checkpoint dataset per slot
        self._sizes: dict = {"bonds": None, "fluid": None}  # rows of the last pairs, triangles
        self.closed = False
        # a fixed temporary name beside the file: a run killed while it sets up its file leaves at
        # most this one, which the next run of the same output replaces
        folder, name = os.path.split(self.path)
        self._tmp = os.path.join(folder, f".{name}.plm-partial")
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
    def _filters(self, dtype) -> dict:
        level = self._compression
        dt = np.dtype(dtype)
        if dt.names is not None:  # tables of rows: small, written often
            return {}
        if level == 0 or (dt.kind == "f" and not self._compress_floats):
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
        self._index = self._extendable(f, "frames/index", INDEX_DTYPE, rows_hint=256)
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
        self._history_dtype = history_dtype(self.history_columns)
        self._history = self._extendable(f, "history", self._history_dtype, rows_hint=1024)
        self._cracks = self._extendable(f, "cracks", CRACK_DTYPE, rows_hint=1024)
        cp = f.create_group("checkpoints")
        self._cp_index = self._extendable(cp, "index", CHECKPOINT_DTYPE, rows_hint=64)
        if self.checkpoint_template is not None:
            names = list(self.checkpoint_template)
            cp.attrs["names"] = json.dumps(names)
            for slot in (0, 1):
                sg = cp.create_group(f"slot{slot}")
                sg.create_dataset("shapes", shape=(len(names), MAX_RANK + 1), dtype="i8")
                for name, e in self.checkpoint_template.items():
                    self._extendable(sg, name, e.dtype, rows_hint=max(e.size, 64))

    # --- writing ---------------------------------------------------------------------------
    @staticmethod
    def _put(ds, values, current_rows: int = 0) -> None:
        """Write ``values`` at the start of ``ds`` (``current_rows`` long), growing it."""
        a = np.asarray(values)
        if a.dtype != ds.dtype:
            a = a.astype(ds.dtype)
        if a.shape[0] > current_rows:
            ds.resize(a.shape[0], axis=0)
        if a.shape[0]:
            ds.write_direct(np.ascontiguousarray(a), dest_sel=np.s_[: a.shape[0]])

    @staticmethod
    def _append(ds, rows: np.ndarray, current_rows: int) -> int:
        """Append ``rows`` to ``ds`` (``current_rows`` long); return the new length."""
        if rows.shape[0] == 0:
            return current_rows
        n = current_rows + rows.shape[0]
        ds.resize(n, axis=0)
        ds[current_rows:n] = rows
        return n

    def write_frame(self, frame: dict) -> int:
        """Write one frame and the buffered histories and cracks; return its index.

        ``frame`` holds ``time`` [s], ``step`` and the tables ``particles``, ``bonds``,
        ``contacts``, ``fluid`` (dicts of arrays named as in docs/results.md; ``bonds``,
        ``contacts`` and ``fluid`` may be None). The frame is listed in ``frames/index`` only
        after its data has been flushed.

        The rarely changing arrays are written when the particle ids, the bond pairs or the
        triangles differ from those last written (radii and grains go with the ids); they
        may be given as callables, evaluated only then, and ``pairs`` as a tuple ``(i, j)``.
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
            "particles": dict(p, vertex=lambda: np.arange(n, dtype=np.int32)),
            "bonds": frame.get("bonds"),
            "contacts": frame.get("contacts"),
            "fluid": frame.get("fluid"),
        }
        changed = {}
        for group, key_name in _TOPOLOGY_KEY.items():
            t = tables[group]
            if t is None or key_name not in t:
                continue
            cur = _key_arrays(t[key_name])
            last = self._last_topology.get(group)
            same = (
                last is not None
                and len(last) == len(cur)
                and all(
                    x.shape == y.shape and np.array_equal(x, y)
                    for x, y in zip(last, cur, strict=True)
                )
            )
            changed[group] = not same
            if not same:
                self._last_topology[group] = [np.array(c, copy=True) for c in cur]
                self._topology_from[_TOPOLOGY_REF[group]] = k
        for group, name, _, _, _, topo in self._datasets:
            t = tables[group]
            if t is None or name not in t:
                continue
            if topo and not changed.get(group, True):
                continue
            a = _value(t[name])
            if isinstance(a, tuple):  # pairs given as (i, j)
                a = np.stack(a, axis=1)
            self._put(g[f"{group}/{name}"], a)  # a new, empty dataset
            if name in ("pairs", "triangles") and group != "contacts":
                self._sizes[group] = int(np.asarray(a).shape[0])
        sizes["n_particles"] = n
        if tables["bonds"] is not None and "bonds" in self.fields:
            sizes["n_bonds"] = int(np.asarray(tables["bonds"]["state"]).shape[0])
        if tables["contacts"] is not None and "contacts" in self.fields:
            sizes["n_contacts"] = int(np.asarray(tables["contacts"]["pairs"]).shape[0])
        if tables["fluid"] is not None and "pressure" in self.fields:
            sizes["n_triangles"] = int(self._sizes["fluid"])
        self._flush_tables()
        self.file.flush()
        row = {"time": float(frame["time"]), "step": int(frame["step"]), **sizes}
        row.update(self._topology_from)
        record = np.array([tuple(row[name] for name, _ in _INDEX_COLUMNS)], dtype=INDEX_DTYPE)
        self._append(self._index, record, k)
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
            rows = np.array(
                [
                    tuple(r.get(c, np.nan) for c in self.history_columns)
                    for r in self._history_buffer
                ],
                dtype=self._history_dtype,
            )
            self.history_rows = self._append(self._history, rows, self.history_rows)
            self._history_buffer = []
        if self._crack_buffer:
            n = sum(len(e["time"]) for e in self._crack_buffer)
            rows = np.empty(n, dtype=CRACK_DTYPE)
            for name, _ in CRACK_COLUMNS:
                rows[name] = np.concatenate([e[name] for e in self._crack_buffer])
            self.crack_rows = self._append(self._cracks, rows, self.crack_rows)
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
        rows = self._slot_rows.setdefault(slot, {})
        for row, name in enumerate(self.checkpoint_template):
            a = np.asarray(state[name])
            flat = a.reshape(-1)
            self._put(sg[name], flat, rows.get(name, 0))
            rows[name] = max(rows.get(name, 0), flat.shape[0])
            shapes[row, 0] = a.ndim
            shapes[row, 1 : 1 + a.ndim] = a.shape
        sg["shapes"][...] = shapes
        self.file.flush()
        record = np.array(
            [
                (
                    slot,
                    int(step),
                    float(time),
                    self.frames_written,
                    self.history_rows,
                    self.crack_rows,
                )
            ],
            dtype=CHECKPOINT_DTYPE,
        )
        self._append(self._cp_index, record, self.checkpoints_written)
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
        index = src["frames/index"][:frames]
        self._append(self._index, index.astype(INDEX_DTYPE), 0)
        hist = src["history"][:history]
        if hist.dtype != self._history_dtype:
            raise ResultsError(
                f"{old.path}: its history columns {hist.dtype.names} are not the ones this "
                f"scene writes {self._history_dtype.names}"
            )
        self._append(self._history, hist, 0)
        self._append(self._cracks, src["cracks"][:cracks].astype(CRACK_DTYPE), 0)
        self.frames_written, self.history_rows, self.crack_rows = frames, history, cracks
        self._rows = [
            {name: index[name][k].item() for name, _ in _INDEX_COLUMNS} for k in range(frames)
        ]
        if frames:
            last = self._rows[-1]
            self._topology_from = {key: int(last[key]) for key in self._topology_from}
            for group, ref in _TOPOLOGY_REF.items():
                holder = int(last[ref])
                path = f"{frame_group_name(holder)}/{group}/{_TOPOLOGY_KEY[group]}"
                if holder >= 0 and path in src:
                    self._last_topology[group] = _key_arrays(src[path][()])
                    if group != "particles":
                        self._sizes[group] = int(src[path].shape[0])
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
            self.n_frames = int(f["frames/index"].shape[0])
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
        rows = self.file["frames/index"][: self.n_frames]
        return {name: rows[name] for name, _ in _INDEX_COLUMNS}

    def times(self) -> np.ndarray:
        """Times of the complete frames [s]."""
        return self.index()["time"]

    def frame(self, k: int) -> dict:
        """Frame ``k`` (negative counts from the end) as nested dicts of arrays."""
        n = self.n_frames
        if n == 0:
            raise ResultsError(f"{self.path} holds no complete frame")
        if not -n <= k < n:
            raise ResultsError(f"frame {k} does not exist: {self.path} holds frames 0 to {n - 1}")
        k = k % n
        row = self.file["frames/index"][k]
        idx = {name: int(row[name]) for name, _ in _INDEX_COLUMNS[1:]}
        out: dict = {"index": k, "time": float(row["time"]), **idx}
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
        rows = self.file["history"][()]
        return {name: rows[name] for name in rows.dtype.names}

    def cracks(self) -> dict:
        """The crack events (`CRACK_COLUMNS`): a dict of arrays."""
        rows = self.file["cracks"][()]
        return {name: rows[name] for name, _ in CRACK_COLUMNS}

    def checkpoints(self) -> dict:
        """The checkpoint index (``slot``, ``step``, ``time``, ``frames``, ``history``, ...)."""
        rows = self.file["checkpoints/index"][()]
        return {name: rows[name] for name, _ in _CHECKPOINT_INDEX}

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
