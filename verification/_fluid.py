"""Shared helpers of the fluid verification cases: meshes, quadrature error, observed order."""

from __future__ import annotations

import os

import numpy as np

from particle_lattice import geometry
from particle_lattice.geometry import Packing

OUTPUT_DIR = os.path.join(os.path.dirname(__file__), "output")

# Degree-4 six-point Gauss rule on the reference triangle (Dunavant): barycentrics, weights.
_A1, _B1, _W1 = 0.445948490915965, 0.108103018168070, 0.223381589678011
_A2, _B2, _W2 = 0.091576213509771, 0.816847572980459, 0.109951743655322
_BARY = np.array(
    [
        [_A1, _A1, _B1],
        [_A1, _B1, _A1],
        [_B1, _A1, _A1],
        [_A2, _A2, _B2],
        [_A2, _B2, _A2],
        [_B2, _A2, _A2],
    ]
)
_WEIGHTS = np.array([_W1, _W1, _W1, _W2, _W2, _W2])


def p1_l2_error(mesh, nodal, exact) -> tuple[float, float]:
    """``(||p_h - p||_L2, ||p||_L2)`` over the mesh, ``p_h`` the P1 interpolant of ``nodal``.

    ``exact(x, y)`` is vectorised; integration by a degree-4 rule per triangle [Pa m].
    """
    pts = mesh.points[mesh.triangles]  # (nt, 3, 2)
    vals = nodal[mesh.triangles]  # (nt, 3)
    xq = np.einsum("qk,tkd->tqd", _BARY, pts)
    ph = vals @ _BARY.T  # (nt, q)
    pe = exact(xq[..., 0], xq[..., 1])
    w = mesh.triangle_areas[:, None] * _WEIGHTS[None, :]
    return float(np.sqrt(np.sum(w * (ph - pe) ** 2))), float(np.sqrt(np.sum(w * pe**2)))


def observed_order(h, err) -> float:
    """Least-squares slope of ``log(err)`` against ``log(h)``."""
    return float(np.polyfit(np.log(np.asarray(h)), np.log(np.asarray(err)), 1)[0])


def polydisperse_packing(n_target: int, seed: int, ratio: float = 2.0) -> Packing:
    """Random sequential addition of disks with radii uniform in ``[r, ratio r]`` in a square.

    The square's side is chosen for about ``n_target`` disks at an area fraction near 0.5; a
    disk is placed at a random position when it overlaps none placed before, until 40
    consecutive attempts fail per disk still missing. Radii [m] around 0.5.
    """
    rng = np.random.default_rng(seed)
    r_min, r_max = 0.5, 0.5 * ratio
    mean_area = np.pi * (r_min**2 + r_min * r_max + r_max**2) / 3.0
    side = float(np.sqrt(n_target * mean_area / 0.5))
    cell = 2.0 * r_max
    grid: dict[tuple[int, int], list[int]] = {}
    pos, rad = [], []
    failures = 0
    while len(pos) < n_target and failures < 40 * n_target:
        r = rng.uniform(r_min, r_max)
        x = rng.uniform(r, side - r, 2)
        ci, cj = int(x[0] // cell), int(x[1] // cell)
        ok = True
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                for k in grid.get((ci + di, cj + dj), ()):
                    if np.sum((pos[k] - x) ** 2) < (rad[k] + r) ** 2:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if not ok:
            failures += 1
            continue
        grid.setdefault((ci, cj), []).append(len(pos))
        pos.append(x)
        rad.append(r)
    return Packing(np.array(pos), np.array(rad))


def square_strip(n_along: int, n_across: int, spacing: float):
    """Square-lattice strip along x, first column at ``x = 0``, and its Delaunay mesh."""
    pk = geometry.square_lattice(n_along, n_across, 0.5 * spacing)
    return pk, geometry.delaunay_mesh(pk)
