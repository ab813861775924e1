"""Bonding of neighbouring disks and space-filling-curve ordering."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .packing import Packing


def find_bonds(packing: Packing, gap_tolerance: float = 1e-6) -> np.ndarray:
    """Pairs of disks whose gap is at most ``gap_tolerance`` times the sum of their radii.

    A pair ``(i, j)`` is bonded when ``|x_j - x_i| - (r_i + r_j) <= gap_tolerance (r_i + r_j)``
    (overlapping pairs are bonded too).

    Parameters
    ----------
    packing : Packing
    gap_tolerance : float
        Relative gap tolerance, in ``[0, 1]``.

    Returns
    -------
    ndarray, shape (n_bonds, 2), int64
        Bonded pairs with ``i < j``, sorted by ``(i, j)``.
    """
    real = isinstance(gap_tolerance, int | float | np.integer | np.floating)
    if isinstance(gap_tolerance, bool) or not real or not (0.0 <= gap_tolerance <= 1.0):
        raise ValueError(f"gap_tolerance must be in [0, 1], got {gap_tolerance!r}")
    if packing.n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pos, rad = packing.position, packing.radius
    tree = cKDTree(pos)
    reach = 2.0 * rad.max() * (1.0 + gap_tolerance)
    pairs = tree.query_pairs(reach, output_type="ndarray").astype(np.int64)
    if pairs.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(pos[j] - pos[i], axis=1)
    contact = rad[i] + rad[j]
    keep = dist - contact <= gap_tolerance * contact
    pairs = np.sort(pairs[keep], axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return np.ascontiguousarray(pairs[order])


def morton_order(positions: np.ndarray, bits: int = 16) -> np.ndarray:
    """Permutation that puts points in Morton (Z-curve) order.

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Points [m].
    bits : int
        Quantisation bits per axis (1..31).

    Returns
    -------
    ndarray, shape (n,), int64
        ``positions[order]`` is Morton ordered (stable for ties).
    """
    if not 1 <= bits <= 31:
        raise ValueError(f"bits must be in [1, 31], got {bits}")
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    lo = p.min(axis=0)
    span = max(float((p.max(axis=0) - lo).max()), 1e-300)
    q = np.minimum(((p - lo) / span * (2**bits - 1)).astype(np.uint64), 2**bits - 1)
    code = _spread_bits(q[:, 0]) | (_spread_bits(q[:, 1]) << np.uint64(1))
    return np.argsort(code, kind="stable").astype(np.int64)


def _spread_bits(v: np.ndarray) -> np.ndarray:
    """Insert a zero bit between the low 32 bits of ``v`` (for Morton codes)."""
    v = v.astype(np.uint64) & np.uint64(0xFFFFFFFF)
    for shift, mask in (
        (16, 0x0000FFFF0000FFFF),
        (8, 0x00FF00FF00FF00FF),
        (4, 0x0F0F0F0F0F0F0F0F),
        (2, 0x3333333333333333),
        (1, 0x5555555555555555),
    ):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v
