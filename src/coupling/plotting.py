"""PNG figures of a result file (matplotlib, no screen needed): ``plm plot``.

- a frame: the particles as disks coloured by a field, broken bonds drawn by failure mode
  (tensile red, shear blue; yielded but not separated bonds thinner);
- the fluid pressure over the mesh of a frame (scenes with a fluid);
- the histories: energies and the balance error, bond states, fluid mass and its balance,
  discharged mass, whichever the file holds;
- the crack events: count against time by mode, and where they happened.

Units on the axes: [m], [s], [J], [Pa], [kg].
"""

from __future__ import annotations

import os

import numpy as np

from .output import ResultFile, ResultsError

__all__ = ["FRAME_FIELDS_PLOTTABLE", "plot_all", "plot_cracks", "plot_frame", "plot_histories"]

#: Fields a frame can be coloured by, with their label.
FRAME_FIELDS_PLOTTABLE = {
    "speed": "speed |v| [m/s]",
    "velocity_x": "velocity x [m/s]",
    "velocity_y": "velocity y [m/s]",
    "spin": "spin [rad/s]",
    "radius": "radius [m]",
    "grain": "grain",
    "id": "particle id",
    "pressure": "pore pressure [Pa]",
}

_MODE_COLOURS = {1: ("tab:red", "tensile"), 2: ("tab:blue", "shear")}


def _figure(width=7.0, height=6.0):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt, plt.figure(figsize=(width, height), dpi=110)


def _field_values(frame: dict, field: str) -> np.ndarray:
    p = frame["particles"]
    if field == "speed" and "velocity" in p:
        return np.hypot(p["velocity"][:, 0], p["velocity"][:, 1])
    if field in ("velocity_x", "velocity_y") and "velocity" in p:
        return p["velocity"][:, 0 if field.endswith("x") else 1]
    if field == "pressure":
        fl = frame["fluid"]
        if fl is None or "pressure" not in fl:
            raise ResultsError("this result file has no fluid pressure (the scene has no fluid)")
        return fl["pressure"]
    if field in p and field != "position":
        return p[field]
    have = [f for f in FRAME_FIELDS_PLOTTABLE if f != "pressure" or frame["fluid"] is not None]
    raise ResultsError(
        f"field {field!r} is not in this file's frames; available: "
        + ", ".join(f for f in have if _available(frame, f))
    )


def _available(frame: dict, field: str) -> bool:
    try:
        _field_values(frame, field)
    except ResultsError:
        return False
    return True


def default_field(frame: dict) -> str:
    """The field a frame is coloured by when none is chosen: grain (if several), speed, id."""
    g = frame["particles"].get("grain")
    if g is not None and g.size and g.max() > 0:
        return "grain"
    for f in ("speed", "id"):
        if _available(frame, f):
            return f
    return "id"


def plot_frame(results: ResultFile, k: int, field: str | None, path: str) -> str:
    """Particles of frame ``k`` coloured by ``field`` and the broken bonds, as a PNG."""
    from matplotlib.collections import EllipseCollection, LineCollection

    frame = results.frame(k)
    field = field or default_field(frame)
    values = _field_values(frame, field)
    p = frame["particles"]
    x = p["position"]
    r = p["radius"] if "radius" in p else np.full(x.shape[0], _spacing(x) / 2)
    plt, fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    cmap = "tab20" if field == "grain" else "viridis"
    vals = values % 20 if field == "grain" else values
    coll = EllipseCollection(
        2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=x, offset_transform=ax.transData,
        array=vals, cmap=cmap, edgecolors="none",
    )  # fmt: skip
    ax.add_collection(coll)
    if field != "grain":
        fig.colorbar(coll, ax=ax, label=FRAME_FIELDS_PLOTTABLE.get(field, field), shrink=0.8)
    b = frame["bonds"]
    if b is not None and "pairs" in b and "state" in b:
        for mode, (colour, label) in _MODE_COLOURS.items():
            for state, width in ((2, 1.2), (1, 0.6)):
                sel = (b["state"] == state) & (b["mode"] == mode)
                if not sel.any():
                    continue
                pr = b["pairs"][sel]
                segs = np.stack([x[pr[:, 0]], x[pr[:, 1]]], axis=1)
                what = "separated" if state == 2 else "yielded"
                ax.add_collection(
                    LineCollection(segs, colors=colour, linewidths=width, label=f"{label} ({what})")
                )
        if np.any(b["state"] != 0):
            ax.legend(loc="upper right", fontsize=7)
    pad = r.max() if r.size else 0.0
    ax.set_xlim(x[:, 0].min() - pad, x[:, 0].max() + pad)
    ax.set_ylim(x[:, 1].min() - pad, x[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"{results.file.attrs.get('scene_name', '')}: frame {frame['index']}, "
        f"t = {frame['time']:.6g} s, coloured by {field}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _spacing(x: np.ndarray) -> float:
    if x.shape[0] < 2:
        return 1.0
    span = np.ptp(x, axis=0).max()
    return float(span / np.sqrt(x.shape[0]))


def plot_pressure(results: ResultFile, k: int, path: str) -> str:
    """The fluid pressure of frame ``k`` over its mesh (``tripcolor``), as a PNG."""
    frame = results.frame(k)
    fl = frame["fluid"]
    if fl is None or "triangles" not in fl:
        raise ResultsError("this result file has no fluid mesh (the scene has no fluid)")
    x = frame["particles"]["position"]
    plt, fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    tpc = ax.tripcolor(x[:, 0], x[:, 1], fl["triangles"], fl["pressure"], shading="gouraud")
    fig.colorbar(tpc, ax=ax, label="pore pressure [Pa]", shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"pressure, frame {frame['index']}, t = {frame['time']:.6g} s", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


_PANELS = (
    ("energy [J]", ("kinetic", "stored", "dissipated", "external_work", "balance_error")),
    ("bonds", ("yielded", "separated", "broken_tensile", "broken_shear")),
    ("fluid mass [kg]", ("fluid_mass", "fluid_mass_error")),
    ("discharged mass [kg]", ("discharged_mass",)),
)


def plot_histories(results: ResultFile, path: str) -> str:
    """The scalar histories against time, one panel per group, as a PNG."""
    h = results.history()
    if h["time"].size == 0:
        raise ResultsError(f"{results.path} holds no history rows yet")
    panels = [(t, [c for c in cols if c in h]) for t, cols in _PANELS]
    panels = [(t, cols) for t, cols in panels if cols]
    plt, fig = _figure(7.0, 2.4 * max(len(panels), 1))
    for n, (title, cols) in enumerate(panels, start=1):
        ax = fig.add_subplot(len(panels), 1, n)
        for c in cols:
            ax.plot(h["time"], h[c], label=c.replace("_", " "), lw=1.2)
        ax.set_ylabel(title)
        ax.legend(fontsize=7, loc="best")
        ax.grid(alpha=0.3)
    ax.set_xlabel("time [s]")
    fig.suptitle(f"{results.file.attrs.get('scene_name', '')}: histories", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_cracks(results: ResultFile, path: str) -> str:
    """Crack events: cumulative count by mode against time, and their positions."""
    c = results.cracks()
    plt, fig = _figure(10.0, 4.2)
    ax = fig.add_subplot(1, 2, 1)
    first = c["state"] == 1 if c["time"].size else np.zeros(0, bool)
    for mode, (colour, label) in _MODE_COLOURS.items():
        t = np.sort(c["time"][first & (c["mode"] == mode)])
        ax.step(np.r_[0.0, t], np.arange(t.size + 1), where="post", color=colour, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("bonds failed (yield events)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax2 = fig.add_subplot(1, 2, 2)
    if results.n_frames:
        x = results.frame(0)["particles"]["position"]
        ax2.plot(x[:, 0], x[:, 1], ",", color="0.8")
    for mode, (colour, label) in _MODE_COLOURS.items():
        sel = first & (c["mode"] == mode)
        ax2.plot(c["x"][sel], c["y"][sel], ".", ms=3, color=colour, label=label)
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    ax2.set_title("where bonds failed", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_all(results: ResultFile, folder: str, frame: int = -1, field: str | None = None):
    """Write every figure the file supports into ``folder``; return the paths."""
    stem = os.path.splitext(os.path.basename(results.path))[0]
    k = frame % results.n_frames if results.n_frames else 0
    out = []
    if results.n_frames:
        fr = results.frame(k)
        chosen = field or default_field(fr)
        out.append(
            plot_frame(
                results, k, chosen, os.path.join(folder, f"{stem}.frame{k:06d}.{chosen}.png")
            )
        )
        if fr["fluid"] is not None and "triangles" in fr["fluid"]:
            out.append(
                plot_pressure(results, k, os.path.join(folder, f"{stem}.pressure{k:06d}.png"))
            )
    if results.history()["time"].size:
        out.append(plot_histories(results, os.path.join(folder, f"{stem}.histories.png")))
    if results.cracks()["time"].size:
        out.append(plot_cracks(results, os.path.join(folder, f"{stem}.cracks.png")))
    return out
