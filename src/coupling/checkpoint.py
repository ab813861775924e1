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


def _is_scalar_tuple(v) -> bool:
    return (
        isinstance(v, tuple)
        and not hasattr(v, "_fields")
        and all(isinstance(x, _SCALARS) for x in v)
    )


def _is_state_object(v) -> bool:
    """An object of this project that holds state in attributes (not a table, not a cache)."""
    cls = type(v)
    return (
        cls.__module__.startswith("particle_lattice.")
        and cls.__name__ not in _CACHES
        and _fields(v) is None
        and not isinstance(v, type)
        and (hasattr(v, "__dict__") or hasattr(cls, "__slots__"))
    )


# classes that hold only caches of values derived from the state, rebuilt on demand: the
# fluid's solver (the run drops it at every checkpoint, see `drop_caches`) and the bond part
# of the solid's stable step (a restarted model computes it at construction, as the first run)
_CACHES = ("Solver", "GershgorinCache")


def _capture_value(v, key: str, out: dict):
    """Store ``v`` under ``key``; return its meta description, or None if it is not state."""
    if isinstance(v, np.ndarray):
        out[key] = v.copy()
        return "array"
    if isinstance(v, _SCALARS):
        out[key] = np.float64(v)
        return _scalar_kind(v)
    if v is None:  # kept as NaN so the set of names does not change (e.g. caches)
        out[key] = np.float64(np.nan)
        return "none"
    if _is_scalar_tuple(v):
        out[key] = np.array([float(x) for x in v])
        return {"scalars": [_scalar_kind(x) for x in v]}
    if _fields(v) is not None:
        kinds = {}
        for f in _fields(v):
            a = getattr(v, f)
            if isinstance(a, (np.ndarray, *_SCALARS)) or a is None or _is_scalar_tuple(a):
                kinds[f] = _capture_value(a, f"{key}/{f}", out)
        return {"table": kinds} if kinds else None
    if isinstance(v, dict) and all(isinstance(x, _SCALARS) for x in v.values()):
        kinds = {}
        for name, x in v.items():
            out[f"{key}/{name}"] = np.float64(x)
            kinds[str(name)] = _scalar_kind(x)
        return {"dict": kinds}
    if isinstance(v, tuple) and v and all(isinstance(a, np.ndarray) for a in v):
        for k, a in enumerate(v):
            out[f"{key}/{k}"] = a.copy()
        return {"tuple": len(v)}
    if _is_state_object(v):
        sub: dict = {}
        _capture(v, key, out, sub)
        return {"object": sub}
    return None  # configuration from the scene (laws, walls as given, conditions), or caches


def _capture(obj, prefix: str, out: dict, meta: dict) -> None:
    for name, v in _attributes(obj):
        kind = _capture_value(v, f"{prefix}/{name}", out)
        if kind is not None:
            meta[name] = kind


_CAST = {"bool": bool, "int": int, "float": float}


def _restored(value, current):
    if isinstance(current, np.ndarray):
        return np.array(value, dtype=current.dtype)
    return np.array(value)


def _restored_value(kind, key: str, state: dict, current):
    if kind == "array":
        return _restored(state[key], current)
    if isinstance(kind, str) and kind in _CAST:
        return _CAST[kind](float(state[key]))
    if kind == "none":
        return None
    if "scalars" in kind:
        return tuple(_CAST[k](float(x)) for k, x in zip(kind["scalars"], state[key], strict=True))
    if "table" in kind:
        values = {
            f: _restored_value(fk, f"{key}/{f}", state, getattr(current, f))
            for f, fk in kind["table"].items()
        }
        if isinstance(current, tuple):
            return current._replace(**values)
        return dataclasses.replace(current, **values)
    if "dict" in kind:
        return {k: _CAST[fk](float(state[f"{key}/{k}"])) for k, fk in kind["dict"].items()}
    if "tuple" in kind:
        return tuple(np.array(state[f"{key}/{k}"]) for k in range(kind["tuple"]))
    raise AssertionError(kind)


def _restore(obj, prefix: str, state: dict, meta: dict) -> None:
    for name, kind in meta.items():
        key = f"{prefix}/{name}"
        cur = getattr(obj, name, None)
        if isinstance(kind, dict) and "object" in kind:
            _restore(cur, key, state, kind["object"])  # in place
        else:
            setattr(obj, name, _restored_value(kind, key, state, cur))


def drop_caches(sim) -> None:
    """Drop the fluid solver's caches (factorisations, patterns, spectral estimates).

    A checkpoint cannot hold a sparse factorisation, so `coupling.SceneRun` drops these caches
    at every frame (where checkpoints are taken), and a restarted run starts without them: both
    then continue from the same state, and the implicit fluid scheme refactorises at the same
    step in both.
    """
    link = getattr(sim, "link", None)
    if link is None:
        return
    flow = link.flow
    solver = getattr(flow, "_solver", None)
    if solver is not None:
        flow._solver = type(solver)()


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
    if sim.link is not None:  # the exchange's state, the flow (its state, scheme) inside it
        lmeta: dict = {}
        _capture(sim.link, "link", out, lmeta)
        out["link/@meta"] = _meta_array(lmeta)
    return out


def restore_simulation(sim, state: dict) -> None:
    """Put a `simulation_state` back into ``sim`` (built from the same scene)."""
    _restore(sim.model, "model", state, _meta(state, "model/@meta"))
    sim.external_force = np.array(state["sim/external_force"], dtype=float)
    if sim.link is not None:
        _restore(sim.link, "link", state, _meta(state, "link/@meta"))
    drop_caches(sim)
