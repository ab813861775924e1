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
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a geometry.Packing, got {type(packing).__name__}")
    c = np.atleast_2d(_floats("centres", centres))
    r = np.atleast_1d(_floats("radii", radii))
    if c.ndim != 2 or c.shape[1] != 2 or r.shape != (c.shape[0],):
        raise ValueError(f"centres must be (k, 2) and radii (k,), got {c.shape} and {r.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"centres must be finite [m], got {c.tolist()}")
    if np.any(~np.isfinite(r) | (r <= 0)):
        bad = r[~np.isfinite(r) | (r <= 0)][0]
        raise ValueError(f"circle radii must be > 0 and finite [m], got {float(bad)!r}")
    inside = np.zeros(packing.n, dtype=bool)
    for ck, rk in zip(c, r, strict=True):
        limit = rk * (1.0 - CIRCLE_TOLERANCE)
        inside |= np.sum((packing.position - ck) ** 2, axis=1) < limit * limit
    kept = np.flatnonzero(~inside)
    return packing.subset(kept), kept


def select_box(positions: np.ndarray, xmin=-np.inf, xmax=np.inf, ymin=-np.inf, ymax=np.inf):
    """Indices of the points with ``xmin <= x <= xmax`` and ``ymin <= y <= ymax`` [m]."""
    p = _points("positions", positions)
    for name, v in (("xmin", xmin), ("xmax", xmax), ("ymin", ymin), ("ymax", ymax)):
        _not_nan(name, v)
    m = (p[:, 0] >= xmin) & (p[:, 0] <= xmax) & (p[:, 1] >= ymin) & (p[:, 1] <= ymax)
    return np.flatnonzero(m)


def select_circle(positions: np.ndarray, centre, radius: float) -> np.ndarray:
    """Indices of the points within ``radius`` [m] of ``centre``."""
    p = _points("positions", positions)
    c = _centre(centre)
    _not_negative("radius", radius)
    return np.flatnonzero(np.sum((p - c) ** 2, axis=1) <= radius * radius)


def select_annulus(positions: np.ndarray, centre, r_inner: float, r_outer: float) -> np.ndarray:
    """Indices of the points with ``r_inner <= |x - centre| <= r_outer`` [m] (hole walls)."""
    p = _points("positions", positions)
    c = _centre(centre)
    _not_negative("r_inner", r_inner)
    _not_negative("r_outer", r_outer)
    if r_inner > r_outer:
        raise ValueError(f"r_inner must be <= r_outer, got {r_inner!r} > {r_outer!r}")
    d2 = np.sum((p - c) ** 2, axis=1)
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
    _not_negative("width", width)
    p = points.position if isinstance(points, Packing) else _points("points", points)
    if p.shape[0] == 0:
        raise ValueError("points must hold at least one point, got none")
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


def _floats(name: str, value) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numbers, got {value!r}") from err


def _points(name: str, value) -> np.ndarray:
    p = _floats(name, value)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2) [m], got {p.shape}")
    return p


def _centre(value) -> np.ndarray:
    c = _floats("centre", value)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre must be two finite numbers [m], got {value!r}")
    return c


def _not_nan(name: str, value) -> None:
    try:
        bad = not isinstance(value, int | float | np.integer | np.floating) or np.isnan(value)
    except TypeError:
        bad = True
    if bad:
        raise ValueError(f"{name} must be a number (inf allowed) [m], got {value!r}")


def _not_negative(name: str, value) -> None:
    _not_nan(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0 [m], got {value!r}")
