"""The static response of a free lattice body to self-equilibrated loads."""

from __future__ import annotations

import numpy as np

from particle_lattice import solid


def free_static_displacement(model, loads, position) -> np.ndarray:
    """Displacement [m] ``(n, 2)`` of the linearised lattice under balanced ``loads`` [N].

    ``position`` are the reference centres the rigid motion is measured about.

    `solid.static_solve` needs supports: the leftmost particle is held in x, y and rotation
    and the rightmost in y (a statically determinate support: with loads whose sum and moment
    vanish they carry nothing); the rigid motion they impose is then removed, so the result has
    no net (mass-weighted) translation or rotation, as a free body released from rest under
    balanced loads.
    """
    x0 = np.asarray(position, dtype=float)  # the reference centres (for the rigid motion)
    n = model.particles.n
    p1, p2 = int(np.argmin(x0[:, 0])), int(np.argmax(x0[:, 0]))
    held = np.full((n, 3), np.nan)
    held[p1, :] = 0.0
    held[p2, 1] = 0.0
    loads3 = np.zeros((n, 3))
    loads3[:, :2] = loads
    loads3[p1, :] = 0.0
    loads3[p2, 1] = 0.0
    u = solid.static_solve(model, held, loads3).displacement[:, :2]
    m = model.particles.mass
    r = x0 - np.average(x0, axis=0, weights=m)
    u = u - np.average(u, axis=0, weights=m)
    omega = np.sum(m * (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0])) / np.sum(m * np.sum(r * r, 1))
    return u - omega * np.column_stack([-r[:, 1], r[:, 0]])
