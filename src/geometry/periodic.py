"""Periodic cells: the cell matrix, periodic lattices and the pairs across the boundary.

A periodic cell is spanned by the columns of the cell matrix ``h = [a1 a2]`` [m], shape (2, 2):
the point ``x`` and every image ``x + h @ k`` (``k`` a pair of integers) are the same point.
A pair ``(i, j)`` of a periodic packing carries the integer *image* ``k`` (shape (2,)) that
brings j next to i: the branch vector from i to j is ``d = x_j + h @ k - x_i``
(docs/periodic.md). Fractional coordinates are ``s = h^-1 x``; the cell proper is
``0 <= s < 1``. Units SI ([m]). Nothing here imports ``solid`` or ``fluid``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .packing import Packing, _check_counts, _check_positive


def checked_cell(cell, name: str = "cell") -> np.ndarray:
    """``cell`` as a float (2, 2) cell matrix [m] with finite entries and positive area.

    Raises ``ValueError`` naming ``name`` and the value otherwise.
    """
    try:
        h = np.array(cell, dtype=np.float64)
    except (TypeError, ValueError):
        h = None
    if h is None or h.shape != (2, 2) or not np.all(np.isfinite(h)):
        raise ValueError(f"{name} must be a finite (2, 2) matrix [a1 a2] [m], got {cell!r}")
    if not np.linalg.det(h) > 0.0:
        raise ValueError(
            f"{name} must have a positive area det(h) > 0 (a1, a2 counter-clockwise), got "
            f"det = {np.linalg.det(h):.6g} m^2 for {h.tolist()}"
        )
    return h


def face_distances(cell) -> np.ndarray:
    """Distances [m] between opposite faces of the cell, shape (2,): ``1 / |row a of h^-1|``.

    A nonzero lattice vector ``h @ k`` is at least ``min(face_distances)`` long.
    """
    inv = np.linalg.inv(checked_cell(cell))
    return 1.0 / np.linalg.norm(inv, axis=1)


def wrap_into_cell(position, cell) -> tuple[np.ndarray, np.ndarray]:
    """Positions mapped into the cell proper and the shifts that did it.

    Returns ``(wrapped (n, 2) [m], shift (n, 2) int64)`` with
    ``position = wrapped + shift @ h.T`` and ``0 <= h^-1 wrapped < 1`` (to round-off).
    """
    h = checked_cell(cell)
    x = np.asarray(position, dtype=np.float64)
    frac = x @ np.linalg.inv(h).T
    shift = np.floor(frac).astype(np.int64)
    return x - shift @ h.T, shift


def periodic_pairs(position, cell, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
    """Every pair closer than ``cutoff`` [m] in the periodic cell, with its image.

    Returns ``(pairs (m, 2) int64, image (m, 2) int64)``: ``i < j``, sorted by ``(i, j)``,
    with ``|x_j + h @ image - x_i| < cutoff``. The cutoff must be below half of the smallest
    `face_distances` of the cell, so that a pair has at most one image within it (refused
    otherwise). The positions may lie outside the cell proper.
    """
    h = checked_cell(cell)
    x = np.asarray(position, dtype=np.float64)
    if not (np.isfinite(cutoff) and cutoff > 0.0):
        raise ValueError(f"cutoff must be a finite number > 0 [m], got {cutoff!r}")
    widths = face_distances(h)
    if not cutoff < 0.5 * widths.min():
        raise ValueError(
            f"the cell is too small for the pair search: the distance between its opposite "
            f"faces ({widths.min():.6g} m) must exceed twice the reach {cutoff:.6g} m "
            f"(two disk diameters and the skin); use a larger cell"
        )
    n = x.shape[0]
    empty = np.zeros((0, 2), dtype=np.int64)
    if n < 2:
        return empty, empty.copy()
    wrapped, shift = wrap_into_cell(x, h)
    frac = wrapped @ np.linalg.inv(h).T
    margin = cutoff / widths  # the reach in fractional units, per axis
    points = [wrapped]
    owner = [np.arange(n)]
    images = [np.zeros((n, 2), dtype=np.int64)]
    for k1 in (-1, 0, 1):
        for k2 in (-1, 0, 1):
            if k1 == 0 and k2 == 0:
                continue
            s1 = frac[:, 0] + k1
            s2 = frac[:, 1] + k2
            near = (
                (s1 > -margin[0])
                & (s1 < 1.0 + margin[0])
                & (s2 > -margin[1])
                & (s2 < 1.0 + margin[1])
            )
            idx = np.flatnonzero(near)
            k = np.array([k1, k2], dtype=np.int64)
            points.append(wrapped[idx] + h @ k)
            owner.append(idx)
            images.append(np.broadcast_to(k, (idx.size, 2)))
    points = np.concatenate(points)
    owner = np.concatenate(owner)
    images = np.concatenate(images)
    found = cKDTree(points).query_pairs(cutoff, output_type="ndarray").astype(np.int64)
    if found.size == 0:
        return empty, empty.copy()
    a, b = found[:, 0], found[:, 1]
    # a pair of two originals is found once; a pair of an original and an image is found
    # twice (i with the image of j, and j with the image of i, both within the margin): keep
    # the one seen from the smaller index. Pairs of two images repeat pairs of originals.
    a_real = a < n
    b_real = b < n
    first = np.where(a_real, a, b)
    other = np.where(a_real, b, a)
    i = owner[first]
    j = owner[other]
    keep = (a_real & b_real) | ((a_real ^ b_real) & (i < j))
    first, other, i, j = first[keep], other[keep], i[keep], j[keep]
    k = images[other] - images[first]
    # the branch vector between the original (unwrapped) positions
    k = k - shift[j] + shift[i]
    swap = i > j  # only pairs of two originals
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    k = np.where(swap[:, None], -k, k)
    order = np.lexsort((j, i))
    rows = np.column_stack([i, j, k])[order]
    d = x[rows[:, 1]] + rows[:, 2:] @ h.T - x[rows[:, 0]]
    rows = rows[np.einsum("ij,ij->i", d, d) < cutoff * cutoff]
    return np.ascontiguousarray(rows[:, :2]), np.ascontiguousarray(rows[:, 2:])


def find_periodic_bonds(
    packing: Packing, cell, gap_tolerance: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Bonded pairs of a periodic packing and their images (`geometry.find_bonds`, periodic).

    A pair ``(i, j)`` with image ``k`` is bonded when
    ``|x_j + h @ k - x_i| - (r_i + r_j) <= gap_tolerance (r_i + r_j)``.

    Returns
    -------
    (pairs, image)
        ``pairs (n_bonds, 2)`` int64 with ``i < j`` sorted by ``(i, j)``, and ``image
        (n_bonds, 2)`` int64: the branch vector of bond b is
        ``x[j] + cell @ image[b] - x[i]``.
    """
    real = isinstance(gap_tolerance, int | float | np.integer | np.floating)
    if isinstance(gap_tolerance, bool) or not real or not (0.0 <= gap_tolerance <= 1.0):
        raise ValueError(f"gap_tolerance must be in [0, 1], got {gap_tolerance!r}")
    h = checked_cell(cell)
    if packing.n < 2:
        empty = np.zeros((0, 2), dtype=np.int64)
        return empty, empty.copy()
    reach = 2.0 * float(packing.radius.max()) * (1.0 + gap_tolerance) * (1.0 + 1e-12)
    pairs, image = periodic_pairs(packing.position, h, reach)
    i, j = pairs[:, 0], pairs[:, 1]
    d = packing.position[j] + image @ h.T - packing.position[i]
    contact = packing.radius[i] + packing.radius[j]
    keep = np.linalg.norm(d, axis=1) - contact <= gap_tolerance * contact
    return np.ascontiguousarray(pairs[keep]), np.ascontiguousarray(image[keep])


def periodic_triangular_lattice(nx: int, ny: int, radius: float) -> tuple[Packing, np.ndarray]:
    """Equal touching disks on a triangular lattice that tiles a periodic rectangular cell.

    The disks of `geometry.triangular_lattice` (spacing ``2 radius`` along x, rows
    ``sqrt(3) radius`` apart, odd rows shifted by ``radius``) with their first centre at
    ``(radius / 2, sqrt(3) radius / 2)``, in the cell ``h = diag(2 radius nx, sqrt(3) radius
    ny)``; ``ny`` must be even for the rows to tile. Every disk then has six touching
    neighbours, across the boundary too.

    Parameters
    ----------
    nx : int
        Disks per row (>= 3).
    ny : int
        Number of rows, even and >= 4.
    radius : float
        Disk radius [m] (> 0).

    Returns
    -------
    (Packing, cell)
        The disks (row-major order) and the cell matrix (2, 2) [m].
    """
    _check_counts(nx, ny)
    _check_positive("radius", radius)
    if int(nx) < 3:
        raise ValueError(f"nx must be >= 3 for a periodic lattice, got {nx!r}")
    if int(ny) < 4 or int(ny) % 2:
        raise ValueError(f"ny must be even and >= 4 so that the rows tile the cell, got {ny!r}")
    nx, ny, r = int(nx), int(ny), float(radius)
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    x = 0.5 * r + 2.0 * r * ix + r * (iy % 2)
    y = 0.5 * np.sqrt(3.0) * r + np.sqrt(3.0) * r * iy
    pos = np.column_stack([x.ravel(), y.ravel()])
    cell = np.diag([2.0 * r * nx, np.sqrt(3.0) * r * ny])
    return Packing(pos, np.full(pos.shape[0], r)), cell
