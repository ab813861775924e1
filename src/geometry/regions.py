"""Region helpers: remove disks inside circles or capsules (holes, blastholes), select sets."""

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
    _check_centres_radii(c, r, "circle")
    zeros = np.zeros(c.shape[0])
    kept = np.flatnonzero(~_inside_capsules(packing.position, c, r, zeros, zeros))
    return packing.subset(kept), kept


def _check_centres_radii(c: np.ndarray, r: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(c)):
        raise ValueError(f"centres must be finite [m], got {c.tolist()}")
    if np.any(~np.isfinite(r) | (r <= 0)):
        bad = r[~np.isfinite(r) | (r <= 0)][0]
        raise ValueError(f"{what} radii must be > 0 and finite [m], got {float(bad)!r}")


def _inside_capsules(position, c, r, length, angle) -> np.ndarray:
    """Whether each point is strictly inside any capsule (``d < r (1 - CIRCLE_TOLERANCE)``)."""
    inside = np.zeros(position.shape[0], dtype=bool)
    for ck, rk, lk, ak in zip(c, r, length, angle, strict=True):
        limit = rk * (1.0 - CIRCLE_TOLERANCE)
        if lk == 0.0:  # a circle: the squared distance, as remove_in_circles always did
            inside |= np.sum((position - ck) ** 2, axis=1) < limit * limit
        else:
            a, b = capsule_axis(ck, lk, ak)
            inside |= distance_to_segment(position, a, b) < limit
    return inside


def capsule_axis(centre, length: float, angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """End points ``(a, b)`` [m] of a capsule's axis.

    The axis is the segment of ``length`` [m] centred at ``centre`` [m], at ``angle_deg``
    [degrees] from the vertical (positive towards +x); the upper end is
    ``b = centre + length / 2 (sin angle, cos angle)``, ``a`` the lower one.
    """
    c = _centre(centre)
    _capsule_numbers(length, angle_deg)
    th = np.radians(float(angle_deg))
    half = 0.5 * float(length) * np.array([np.sin(th), np.cos(th)])
    return c - half, c + half


def distance_to_segment(points, a, b) -> np.ndarray:
    """Distance [m] of each point (n, 2) to the segment ``a``-``b`` (a point when ``a == b``).

    Shape (n,). The foot of the perpendicular is clamped to the segment's ends.
    """
    x = _points("points", points)
    a = _centre(a)
    b = _centre(b)
    d = b - a
    dd = float(d @ d)
    rel = x - a
    if dd == 0.0:
        return np.sqrt(np.sum(rel * rel, axis=1))
    s = np.clip(rel @ d / dd, 0.0, 1.0)
    q = rel - s[:, None] * d
    return np.sqrt(np.sum(q * q, axis=1))


def remove_in_capsules(
    packing: Packing, centres, radii, lengths, angles_deg
) -> tuple[Packing, np.ndarray]:
    """Remove every disk whose centre lies strictly inside any of the given capsules.

    A capsule (stadium) is the set of points within ``radius`` of its axis, the segment of
    ``length`` centred at ``centre`` at ``angle`` from the vertical (`capsule_axis`): a
    blasthole's charge column seen in a vertical section. A centre at distance ``d`` from the
    axis is removed when ``d < r (1 - CIRCLE_TOLERANCE)``, as for `remove_in_circles`; a capsule
    of length 0 is a circle and removes exactly what `remove_in_circles` removes.

    Parameters
    ----------
    packing : Packing
    centres : array_like, shape (k, 2)
        Centres of the axes [m].
    radii : array_like, shape (k,)
        Radii [m] (> 0): half the width of the slot.
    lengths : array_like, shape (k,)
        Axis lengths [m] (>= 0; 0 is a circle). The capsule is ``length + 2 radius`` long.
    angles_deg : array_like, shape (k,)
        Axis angles from the vertical [degrees], in [-90, 90].

    Returns
    -------
    (Packing, ndarray)
        The remaining packing and the indices (into the input) of the kept disks.
    """
    if not isinstance(packing, Packing):
        raise TypeError(f"packing must be a geometry.Packing, got {type(packing).__name__}")
    c = np.atleast_2d(_floats("centres", centres))
    r = np.atleast_1d(_floats("radii", radii))
    length = np.atleast_1d(_floats("lengths", lengths))
    angle = np.atleast_1d(_floats("angles_deg", angles_deg))
    k = c.shape[0]
    if c.ndim != 2 or c.shape[1] != 2 or r.shape != (k,) or length.shape != (k,):
        raise ValueError(
            f"centres must be (k, 2) and radii, lengths (k,), got {c.shape}, {r.shape} and "
            f"{length.shape}"
        )
    if angle.shape != (k,):
        raise ValueError(f"angles_deg must be (k,) = ({k},), got {angle.shape}")
    _check_centres_radii(c, r, "capsule")
    for lk, ak in zip(length, angle, strict=True):
        _capsule_numbers(lk, ak)
    kept = np.flatnonzero(~_inside_capsules(packing.position, c, r, length, angle))
    return packing.subset(kept), kept


def _capsule_numbers(length, angle_deg) -> None:
    if not (np.isfinite(length) and length >= 0):
        raise ValueError(f"capsule length must be a finite number >= 0 [m], got {length!r}")
    if not (np.isfinite(angle_deg) and -90.0 <= angle_deg <= 90.0):
        raise ValueError(
            f"capsule angle must be in [-90, 90] degrees from the vertical, got {angle_deg!r}"
        )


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
