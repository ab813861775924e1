"""Region helpers: remove disks inside circles (holes, boreholes), select sets by region."""

from __future__ import annotations

import numpy as np

from .packing import Packing

#: Relative tolerance of `remove_in_circles`: a centre closer to a circle than this fraction of
#: its radius counts as *on* the circle and is kept. Lattice sites at exactly the hole radius are
#: then kept on every side alike, instead of being removed or kept by round-off.
CIRCLE_TOLERANCE = 1e-9


def remove_in_circles(packing: Packing, centres, radii) -> tuple[Packing, np.ndarray]:
    """Remove every disk whose centre lies strictly inside any of the given circles.

    A centre at distance ``d`` from a circle's centre is removed when
    ``d < r (1 - CIRCLE_TOLERANCE)``; centres on the circle (within the relative tolerance
    ``CIRCLE_TOLERANCE`` = 1e-9) are kept, so a hole cut in a regular lattice is as symmetric as
    the lattice allows.

    Parameters
    ----------
    packing : Packing
    centres : array_like, shape (k, 2)
        Circle centres [m].
    radii : array_like, shape (k,)
        Circle radii [m] (> 0).

    Returns
    -------
    (Packing, ndarray)
        The remaining packing and the indices (into the input) of the kept disks.
    """
    c = np.atleast_2d(np.asarray(centres, dtype=np.float64))
    r = np.atleast_1d(np.asarray(radii, dtype=np.float64))
    if c.shape[1] != 2 or r.shape[0] != c.shape[0]:
        raise ValueError(f"centres must be (k, 2) and radii (k,), got {c.shape} and {r.shape}")
    if np.any(r <= 0):
        raise ValueError(f"circle radii must be > 0, got min {r.min():g}")
    inside = np.zeros(packing.n, dtype=bool)
    for ck, rk in zip(c, r, strict=True):
        limit = rk * (1.0 - CIRCLE_TOLERANCE)
        inside |= np.sum((packing.position - ck) ** 2, axis=1) < limit * limit
    kept = np.flatnonzero(~inside)
    return packing.subset(kept), kept


def select_box(positions: np.ndarray, xmin=-np.inf, xmax=np.inf, ymin=-np.inf, ymax=np.inf):
    """Indices of the points with ``xmin <= x <= xmax`` and ``ymin <= y <= ymax`` [m]."""
    p = np.asarray(positions)
    m = (p[:, 0] >= xmin) & (p[:, 0] <= xmax) & (p[:, 1] >= ymin) & (p[:, 1] <= ymax)
    return np.flatnonzero(m)


def select_circle(positions: np.ndarray, centre, radius: float) -> np.ndarray:
    """Indices of the points within ``radius`` [m] of ``centre``."""
    p = np.asarray(positions)
    return np.flatnonzero(np.sum((p - np.asarray(centre)) ** 2, axis=1) <= radius * radius)


def select_annulus(positions: np.ndarray, centre, r_inner: float, r_outer: float) -> np.ndarray:
    """Indices of the points with ``r_inner <= |x - centre| <= r_outer`` [m] (hole walls)."""
    d2 = np.sum((np.asarray(positions) - np.asarray(centre)) ** 2, axis=1)
    return np.flatnonzero((d2 >= r_inner * r_inner) & (d2 <= r_outer * r_outer))


def boundary_strip(points, side: str, width: float) -> np.ndarray:
    """Indices of the disks within ``width`` [m] of one side of the bounding box of centres.

    Parameters
    ----------
    points : Packing or ndarray (n, 2)
        A packing, or disk centres (e.g. ``model.particles.position``) [m].
    side : {"left", "right", "bottom", "top"}
    width : float
        Strip width measured from the extreme centre [m] (>= 0).
    """
    if width < 0:
        raise ValueError(f"width must be >= 0, got {width!r}")
    p = points.position if isinstance(points, Packing) else np.asarray(points, dtype=float)
    x, y = p[:, 0], p[:, 1]
    tests = {
        "left": x <= x.min() + width,
        "right": x >= x.max() - width,
        "bottom": y <= y.min() + width,
        "top": y >= y.max() - width,
    }
    if side not in tests:
        raise ValueError(f"side must be one of {sorted(tests)}, got {side!r}")
    return np.flatnonzero(tests[side])
