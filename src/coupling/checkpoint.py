"""The complete state of a simulation as named arrays (checkpoints), and frame helpers.

`simulation_state` returns every array and scalar the simulation keeps between steps, under
names such as ``model/particles/position``; `restore_simulation` puts them back into a
simulation built from the same scene, after which it continues exactly as the original
(bit for bit: tested with breaking bonds and contacts at one and two threads).

The model's state is taken generically: every numpy array attribute of the model, of its
particle, bond and contact tables, and of the fluid link, and every scalar attribute (time,
step count, time step, local damping, counters), with a small JSON description of what each
attribute was (array, table, tuple, scalar type, None) so it is rebuilt as it was.
Configuration that does not change during a run (bond classes, contact law, walls as given,
boundary conditions of the fluid) comes from the scene, which is rebuilt on restart.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from particle_lattice import solid

from . import _kernels

__all__ = [
    "bond_forces",
    "fluid_balance",
    "restore_simulation",
    "simulation_state",
    "touching_contacts",
]


# --------------------------------------------------------------------------------------------
# frame helpers


def bond_forces(model: solid.LatticeModel) -> tuple[np.ndarray, np.ndarray]:
    """Stored normal (positive in tension) and shear force of every bond [N].

    The same split as `solid.LatticeModel.bond_normal_shear`, in one compiled pass.
    """
    b = model.bonds
    normal, shear = np.empty(b.n), np.empty(b.n)
    if b.n:
        _kernels.normal_shear(model.particles.position, b.i, b.j, b.force, normal, shear)
    return normal, shear


def touching_contacts(model: solid.LatticeModel) -> dict:
    """The touching contacts: ``pairs`` (k, 2), ``normal_force`` and ``shear_force`` [N].

    The force is that of j on i at the last force evaluation (docs/design.md, contacts),
    dashpot included, split along ``n`` (from i to j; negative in compression) and
    ``s = (-n_y, n_x)``.
    """
    k = model.contacts
    empty = {
        "pairs": np.zeros((0, 2), dtype=np.int32),
        "normal_force": np.zeros(0),
        "shear_force": np.zeros(0),
    }
    if model.contact_law is None or k.n == 0:
        return empty
    p = model.particles
    touch = k.touching(p.position, p.radius, model.bonds.state)
    if not touch.any():
        return empty
    i, j = k.i[touch], k.j[touch]
    d = p.position[j] - p.position[i]
    n = d / np.linalg.norm(d, axis=1)[:, None]
    f = k.out[touch, :2]
    fn = np.einsum("ij,ij->i", f, n)
    fs = -f[:, 0] * n[:, 1] + f[:, 1] * n[:, 0]
    return {"pairs": np.stack([i, j], axis=1), "normal_force": fn, "shear_force": fs}


def fluid_balance(flow):
    """The fluid's mass balance (`fluid.MassBalance`) [kg]."""
    bal = flow.balance
    return bal() if callable(bal) else bal


# --------------------------------------------------------------------------------------------
# generic state of an object


_SCALARS = (bool, int, float, np.bool_, np.integer, np.floating)


def _scalar_kind(v) -> str:
    if isinstance(v, bool | np.bool_):
        return "bool"
    return "int" if isinstance(v, int | np.integer) else "float"


def _attributes(obj):
    """``(name, value)`` of the instance attributes of ``obj`` (``__dict__`` and ``__slots__``)."""
    names = list(vars(obj)) if hasattr(obj, "__dict__") else []
    for klass in type(obj).__mro__:
        slots = getattr(klass, "__slots__", ())
        for name in (slots,) if isinstance(slots, str) else slots:
            if name not in names and name not in ("__dict__", "__weakref__"):
                names.append(name)
    return [(name, getattr(obj, name)) for name in names if hasattr(obj, name)]


def _fields(v):
    """Field names of a table: a dataclass instance or a named tuple, else None."""
    if isinstance(v, tuple) and hasattr(v, "_fields"):
        return list(v._fields)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return [f.name for f in dataclasses.fields(v)]
    return None


def _capture(obj, prefix: str, out: dict, meta: dict) -> None:
    for name, v in _attributes(obj):
        key = f"{prefix}/{name}"
        if isinstance(v, np.ndarray):
            out[key] = v.copy()
            meta[name] = "array"
        elif isinstance(v, _SCALARS):
            out[key] = np.float64(v)
            meta[name] = _scalar_kind(v)
        elif v is None:  # kept as NaN so the set of names does not change (e.g. caches)
            out[key] = np.float64(np.nan)
            meta[name] = "none"
        elif _fields(v) is not None:
            kinds = {}
            for f in _fields(v):
                a = getattr(v, f)
                if isinstance(a, np.ndarray):
                    out[f"{key}/{f}"] = a.copy()
                    kinds[f] = "array"
                elif isinstance(a, _SCALARS):
                    out[f"{key}/{f}"] = np.float64(a)
                    kinds[f] = _scalar_kind(a)
            if kinds:
                meta[name] = {"table": kinds}
        elif isinstance(v, tuple) and v and all(isinstance(a, np.ndarray) for a in v):
            for k, a in enumerate(v):
                out[f"{key}/{k}"] = a.copy()
            meta[name] = {"tuple": len(v)}
        # anything else is configuration from the scene (laws, walls as given, classes)


_CAST = {"bool": bool, "int": int, "float": float}


def _restored(value, current):
    if isinstance(current, np.ndarray):
        return np.array(value, dtype=current.dtype)
    return np.array(value)


def _restore(obj, prefix: str, state: dict, meta: dict) -> None:
    for name, kind in meta.items():
        key = f"{prefix}/{name}"
        cur = getattr(obj, name, None)
        if kind == "array":
            setattr(obj, name, _restored(state[key], cur))
        elif isinstance(kind, str) and kind in _CAST:
            setattr(obj, name, _CAST[kind](float(state[key])))
        elif kind == "none":
            setattr(obj, name, None)
        elif "table" in kind:
            values = {}
            for f, fkind in kind["table"].items():
                v = state[f"{key}/{f}"]
                values[f] = (
                    _restored(v, getattr(cur, f)) if fkind == "array" else _CAST[fkind](float(v))
                )
            if isinstance(cur, tuple):
                setattr(obj, name, cur._replace(**values))
            else:
                setattr(obj, name, dataclasses.replace(cur, **values))
        elif "tuple" in kind:
            setattr(obj, name, tuple(np.array(state[f"{key}/{k}"]) for k in range(kind["tuple"])))


def _meta_array(meta: dict) -> np.ndarray:
    return np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8).copy()


def _meta(state: dict, key: str) -> dict:
    return json.loads(np.asarray(state[key], dtype=np.uint8).tobytes().decode())


def simulation_state(sim) -> dict:
    """Every array and scalar of ``sim`` (a `coupling.Simulation`) that changes in a run."""
    out: dict = {}
    meta: dict = {}
    _capture(sim.model, "model", out, meta)
    out["model/@meta"] = _meta_array(meta)
    out["sim/external_force"] = np.array(sim.external_force, dtype=float)
    if sim.link is not None:
        from .simulation import _FluidLink  # noqa: F401 - documents what is captured

        lmeta: dict = {}
        _capture(sim.link, "link", out, lmeta)
        out["link/@meta"] = _meta_array(lmeta)
        fmeta: dict = {}
        _capture(sim.link.flow, "flow", out, fmeta)
        out["flow/@meta"] = _meta_array(fmeta)
    return out


def restore_simulation(sim, state: dict) -> None:
    """Put a `simulation_state` back into ``sim`` (built from the same scene)."""
    _restore(sim.model, "model", state, _meta(state, "model/@meta"))
    sim.external_force = np.array(state["sim/external_force"], dtype=float)
    if sim.link is not None:
        _restore(sim.link, "link", state, _meta(state, "link/@meta"))
        _restore(sim.link.flow, "flow", state, _meta(state, "flow/@meta"))
