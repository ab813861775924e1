"""Particle sets: the `Packing` dataclass and regular lattices filling a rectangle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Packing:
    """Centres and radii of a set of disks (no dynamics).

    The field names match `solid.Particles` (``position``, ``radius``).

    Parameters
    ----------
    position : ndarray, shape (n, 2)
        Disk centres [m].
    radius : ndarray, shape (n,)
        Disk radii [m], all > 0.
    """

    position: np.ndarray
    radius: np.ndarray

    def __post_init__(self):
        pos = np.ascontiguousarray(self.position, dtype=np.float64)
        rad = np.ascontiguousarray(self.radius, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"position must have shape (n, 2), got {pos.shape}")
        if rad.shape != (pos.shape[0],):
            raise ValueError(f"radius must have shape ({pos.shape[0]},), got {rad.shape}")
        if rad.size and not np.all(rad > 0):
            raise ValueError(f"radius must be > 0 (min {rad.min():g})")
        if not np.all(np.isfinite(pos)):
            raise ValueError("position must be finite")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "radius", rad)

    @property
    def n(self) -> int:
        """Number of disks."""
        return self.position.shape[0]

    def subset(self, index: np.ndarray) -> Packing:
        """Return the packing of the disks ``index`` (boolean mask or integer indices)."""
        return Packing(self.position[index], self.radius[index])

    def bounds(self) -> tuple[float, float, float, float]:
        """Return ``(xmin, xmax, ymin, ymax)`` of the disk centres [m]."""
        p = self.position
        return (
            float(p[:, 0].min()),
            float(p[:, 0].max()),
            float(p[:, 1].min()),
            float(p[:, 1].max()),
        )


def triangular_lattice(nx: int, ny: int, radius: float, origin=(0.0, 0.0)) -> Packing:
    """Equal touching disks on a triangular (hexagonal close-packed) lattice.

    Rows are ``2 radius`` apart along x and ``sqrt(3) radius`` apart along y; odd rows are
    shifted by ``radius``. Particles come in row-major (lattice) order, which keeps bonded
    neighbours close in memory.

    Parameters
    ----------
    nx, ny : int
        Disks per row (>= 1) and number of rows (>= 1).
    radius : float
        Disk radius [m] (> 0); the lattice spacing is ``2 radius``.
    origin : (float, float)
        Centre of the first disk [m].
    """
    _check_counts(nx, ny)
    _check_positive("radius", radius)
    _check_origin(origin)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = origin[0] + 2.0 * radius * ix + radius * (iy % 2)
    y = origin[1] + np.sqrt(3.0) * radius * iy
    pos = np.column_stack([x.ravel(), y.ravel()])
    return Packing(pos, np.full(pos.shape[0], float(radius)))


def square_lattice(nx: int, ny: int, radius: float, origin=(0.0, 0.0)) -> Packing:
    """Equal touching disks on a square lattice of spacing ``2 radius``, row-major order.

    Parameters
    ----------
    nx, ny : int
        Disks per row and number of rows (>= 1).
    radius : float
        Disk radius [m] (> 0).
    origin : (float, float)
        Centre of the first disk [m].
    """
    _check_counts(nx, ny)
    _check_positive("radius", radius)
    _check_origin(origin)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    pos = np.column_stack(
        [origin[0] + 2.0 * radius * ix.ravel(), origin[1] + 2.0 * radius * iy.ravel()]
    )
    return Packing(pos, np.full(pos.shape[0], float(radius)))


def _check_counts(nx, ny):
    for name, v in (("nx", nx), ("ny", ny)):
        whole = isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)
        if not whole and isinstance(v, float | np.floating) and np.isfinite(v):
            whole = float(v).is_integer()
        if not whole or v < 1:
            raise ValueError(f"{name} must be a whole number >= 1, got {v!r}")


def _check_origin(origin):
    try:
        o = np.asarray(origin, dtype=np.float64)
    except (TypeError, ValueError):
        o = None
    if o is None or o.shape != (2,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin must be two finite numbers [m], got {origin!r}")


def _check_positive(name, v):
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r} ({type(v).__name__})")
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
