"""Joint sets: families of parallel joint traces clipped to a rectangle, and the bonds they cut.

A `JointSet` is a family of parallel lines (spacing, dip, offset) along which a fraction
``persistence`` of the trace is open joint and the rest intact rock bridges. Its `segments` in
a rectangular domain, an array ``(k, 2, 2)`` of segment end points, are what the rest of the
code uses: for plotting, for the fluid and for the bonds, via
`bonds_crossing` (which bond centre-to-centre segments intersect a joint segment),
`assign_joint_class` (give those bonds a joint bond class: zero tensile strength and cohesion,
a joint friction angle) and `remove_crossing_bonds`. Units SI: [m], angles in degrees.

Example: the bench blast of the seed, five joints 7.5 m apart dipping 30 degrees:

>>> import geometry
>>> js = geometry.JointSet(spacing=7.5, dip_deg=30.0, offset=10.0, count=5)
>>> seg = js.segments((0.0, 60.0, 0.0, 20.0))
>>> seg.shape
(5, 2, 2)
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


def _check(name, ok, value, allowed):
    if not ok:
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


@dataclass(frozen=True)
class JointSet:
    """A family of parallel joints (2D traces in the x-y plane, y up).

    Geometry: the traces run along ``t = (cos dip, -sin dip)`` and have the unit normal
    ``n = (sin dip, cos dip)``. Joint ``k`` is the line ``n . (x - origin) = offset + k
    spacing``. A positive dip goes down toward +x, a negative one down toward -x; ``dip_deg =
    0`` is horizontal, ``90`` vertical (then the lines are ``x = origin_x + offset + k
    spacing``).

    Persistence: a fraction ``persistence`` of every trace is joint. With ``persistence = 1``
    each trace is one continuous joint across the domain. With ``persistence < 1`` a trace is
    a periodic sequence of joint pieces of length ``trace_length`` separated by rock bridges of
    length ``trace_length (1 - persistence) / persistence`` (period ``trace_length /
    persistence``). The pattern of trace ``k`` starts at along-trace coordinate ``t . (x -
    origin) = phase`` (the same for all traces) or, with ``phase=None``, at a uniformly random
    shift in ``[0, period)`` per trace drawn from ``seed`` (staggered bridges, reproducible).

    Parameters
    ----------
    spacing : float
        Perpendicular distance between neighbouring joints [m] (> 0).
    dip_deg : float
        Dip of the traces below the +x axis [deg], in ``[-90, 90]``.
    persistence : float
        Fraction of each trace that is joint, in ``(0, 1]``.
    offset : float
        Signed perpendicular distance of joint 0 from ``origin`` along ``n`` [m].
    trace_length : float, optional
        Length of each joint piece [m] (> 0); required when ``persistence < 1``.
    count : int, optional
        Number of joints ``k = 0 .. count - 1``; ``None`` for every ``k`` (of either sign)
        whose line meets the domain. Joints of the set that miss the domain give no segment.
    origin : (float, float)
        Reference point of the set [m].
    phase : float or None
        Along-trace start of the first joint piece [m] (``persistence < 1`` only); ``None``
        draws a random shift per trace.
    seed : int
        Seed of the random phases.
    """

    spacing: float
    dip_deg: float
    persistence: float = 1.0
    offset: float = 0.0
    trace_length: float | None = None
    count: int | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    phase: float | None = None
    seed: int = 0

    def __post_init__(self):
        s, d, p = self.spacing, self.dip_deg, self.persistence
        _check("spacing", np.isfinite(s) and s > 0, s, "a finite number > 0 [m]")
        _check("dip_deg", np.isfinite(d) and -90.0 <= d <= 90.0, d, "in [-90, 90] [deg]")
        _check("persistence", np.isfinite(p) and 0.0 < p <= 1.0, p, "in (0, 1]")
        _check("offset", np.isfinite(self.offset), self.offset, "finite [m]")
        if p < 1.0 or self.trace_length is not None:
            L = self.trace_length
            _check(
                "trace_length",
                L is not None and np.isfinite(L) and L > 0,
                L,
                "a finite number > 0 [m] (required when persistence < 1)",
            )
        if self.count is not None:
            c = self.count
            _check("count", int(c) == c and c >= 1, c, "an integer >= 1 or None")
        o = np.asarray(self.origin, dtype=float)
        _check("origin", o.shape == (2,) and np.all(np.isfinite(o)), self.origin, "(x, y) [m]")
        if self.phase is not None:
            _check("phase", np.isfinite(self.phase), self.phase, "finite [m] or None")

    @property
    def direction(self) -> np.ndarray:
        """Unit vector along the traces, ``(cos dip, -sin dip)``."""
        a = np.deg2rad(self.dip_deg)
        return np.array([np.cos(a), -np.sin(a)])

    @property
    def normal(self) -> np.ndarray:
        """Unit normal of the traces, ``(sin dip, cos dip)``."""
        a = np.deg2rad(self.dip_deg)
        return np.array([np.sin(a), np.cos(a)])

    def segments(self, domain, return_index: bool = False):
        """Joint segments of the set clipped to a rectangle.

        Parameters
        ----------
        domain : (xmin, xmax, ymin, ymax)
            The rectangle [m] (e.g. ``Packing.bounds()`` widened by a radius).
        return_index : bool
            Also return the joint index ``k`` of every segment.

        Returns
        -------
        segments : ndarray, shape (n_segments, 2, 2)
            ``segments[s, 0]`` and ``segments[s, 1]`` are the end points [m], ordered along
            ``direction``; joints in increasing ``k``, pieces in increasing along-trace order.
        index : ndarray, shape (n_segments,), int64
            Joint index ``k`` (only with ``return_index``).
        """
        xmin, xmax, ymin, ymax = (float(v) for v in domain)
        if not (xmin < xmax and ymin < ymax):
            raise ValueError(f"domain must be (xmin, xmax, ymin, ymax) with min < max: {domain}")
        o = np.asarray(self.origin, dtype=float)
        t, n = self.direction, self.normal
        corners = np.array([[xmin, ymin], [xmax, ymin], [xmin, ymax], [xmax, ymax]]) - o
        c_lo, c_hi = (corners @ n).min(), (corners @ n).max()
        if self.count is None:
            k_lo = int(np.ceil((c_lo - self.offset) / self.spacing))
            k_hi = int(np.floor((c_hi - self.offset) / self.spacing))
            ks = np.arange(k_lo, k_hi + 1)
        else:
            ks = np.arange(int(self.count))
        rng = np.random.default_rng(self.seed)
        segs, index = [], []
        for k in ks:
            c = self.offset + k * self.spacing
            base = o + c * n
            s0, s1 = _clip_line(base, t, xmin, xmax, ymin, ymax)
            if self.persistence < 1.0:
                period = self.trace_length / self.persistence
                shift = rng.uniform(0.0, period) if self.phase is None else float(self.phase)
                # along-trace coordinates are measured from the projection of the origin
                m0 = int(np.floor((s0 - shift - self.trace_length) / period))
                m1 = int(np.ceil((s1 - shift) / period))
                starts = shift + period * np.arange(m0, m1 + 1)
                a = np.maximum(starts, s0)
                b = np.minimum(starts + self.trace_length, s1)
                pieces = [(lo, hi) for lo, hi in zip(a, b, strict=True) if hi > lo]
            else:
                pieces = [(s0, s1)] if s1 > s0 else []
            for lo, hi in pieces:
                segs.append([base + lo * t, base + hi * t])
                index.append(k)
        out = np.array(segs, dtype=np.float64).reshape(-1, 2, 2)
        if return_index:
            return out, np.array(index, dtype=np.int64)
        return out


def _clip_line(base, t, xmin, xmax, ymin, ymax) -> tuple[float, float]:
    """Parameter range ``[s0, s1]`` of the line ``base + s t`` inside the rectangle."""
    s0, s1 = -np.inf, np.inf
    for axis, (lo, hi) in enumerate(((xmin, xmax), (ymin, ymax))):
        if abs(t[axis]) < 1e-15:
            if not (lo <= base[axis] <= hi):
                return 0.0, 0.0
            continue
        a, b = (lo - base[axis]) / t[axis], (hi - base[axis]) / t[axis]
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    if not s1 > s0:
        return 0.0, 0.0
    return float(s0), float(s1)


def joint_segments(joint_sets: JointSet | Iterable[JointSet], domain) -> np.ndarray:
    """Segments of one or several joint sets in a rectangle, concatenated.

    Parameters
    ----------
    joint_sets : JointSet or iterable of JointSet
    domain : (xmin, xmax, ymin, ymax)
        The rectangle [m].

    Returns
    -------
    ndarray, shape (n_segments, 2, 2)
        End points [m], set after set.
    """
    sets = [joint_sets] if isinstance(joint_sets, JointSet) else list(joint_sets)
    parts = [js.segments(domain) for js in sets]
    return np.concatenate(parts, axis=0) if parts else np.zeros((0, 2, 2))


def _as_segments(segments) -> np.ndarray:
    seg = np.asarray(segments, dtype=np.float64)
    if seg.size == 0:
        return np.zeros((0, 2, 2))
    if seg.ndim != 3 or seg.shape[1:] != (2, 2):
        raise ValueError(f"segments must have shape (k, 2, 2), got {seg.shape}")
    if not np.all(np.isfinite(seg)):
        raise ValueError("segments must be finite")
    return seg


def _cross(ax, ay, bx, by):
    return ax * by - ay * bx


def segments_intersect(p1, p2, q1, q2) -> np.ndarray:
    """Element-wise test whether segments ``p1 p2`` (bonds) cross segments ``q1 q2`` (joints).

    Rule (half-open, so that a joint line splits the plane into two sides without gaps): the
    side of a point ``x`` is ``+`` when ``cross(q2 - q1, x - q1) >= 0`` and ``-`` otherwise; a
    bond crosses when its end points are on different sides and the joint's end points are not
    strictly on the same side of the bond's line (a joint ending exactly on a bond cuts it). A
    joint through a disk centre therefore cuts only the bonds of that disk that go to the
    ``-`` side (to the right of the joint direction). Round-off decides exact ties.

    Parameters
    ----------
    p1, p2, q1, q2 : ndarray, shape (m, 2)
        End points [m]; broadcastable against each other.

    Returns
    -------
    ndarray, shape (m,), bool
    """
    dx, dy = q2[..., 0] - q1[..., 0], q2[..., 1] - q1[..., 1]
    o1 = _cross(dx, dy, p1[..., 0] - q1[..., 0], p1[..., 1] - q1[..., 1])
    o2 = _cross(dx, dy, p2[..., 0] - q1[..., 0], p2[..., 1] - q1[..., 1])
    ex, ey = p2[..., 0] - p1[..., 0], p2[..., 1] - p1[..., 1]
    o3 = _cross(ex, ey, q1[..., 0] - p1[..., 0], q1[..., 1] - p1[..., 1])
    o4 = _cross(ex, ey, q2[..., 0] - p1[..., 0], q2[..., 1] - p1[..., 1])
    return ((o1 >= 0) != (o2 >= 0)) & (np.sign(o3) * np.sign(o4) <= 0)


def bonds_crossing(positions: np.ndarray, pairs: np.ndarray, segments) -> np.ndarray:
    """Which bonds (centre-to-centre segments) intersect any joint segment.

    Prefilter: every joint segment is sampled at points ``h = 2 h_max`` apart (``h_max`` the
    largest half bond length) and a ``cKDTree`` of the bond midpoints returns the bonds within
    ``2 h_max`` of a sample, a superset of the bonds that can cut the segment; the exact test
    (`segments_intersect`, half-open side rule) runs on those candidates only. Cost is
    ``O(n_bonds log n_bonds + total joint length / h_max)``; 1e6 bonds take about a second.

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Disk centres [m].
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs.
    segments : ndarray, shape (k, 2, 2)
        Joint segments [m] (`JointSet.segments`, `joint_segments`).

    Returns
    -------
    ndarray, shape (n_bonds,), bool
        True for a bond that crosses at least one joint segment.
    """
    pos = np.asarray(positions, dtype=np.float64)
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    seg = _as_segments(segments)
    mask = np.zeros(p.shape[0], dtype=bool)
    if p.shape[0] == 0 or seg.shape[0] == 0:
        return mask
    a, b = pos[p[:, 0]], pos[p[:, 1]]
    mid = 0.5 * (a + b)
    h_max = 0.5 * float(np.sqrt(np.max(np.sum((b - a) ** 2, axis=1))))
    if h_max == 0.0:
        return mask
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    n_samples = np.ceil(length / (2.0 * h_max)).astype(np.int64) + 1
    seg_of_sample = np.repeat(np.arange(seg.shape[0]), n_samples)
    first = np.cumsum(n_samples) - n_samples
    gaps = np.maximum(n_samples - 1, 1)  # a zero-length segment has one sample
    frac = (np.arange(seg_of_sample.size) - first[seg_of_sample]) / gaps[seg_of_sample]
    samples = seg[seg_of_sample, 0] + frac[:, None] * (
        seg[seg_of_sample, 1] - seg[seg_of_sample, 0]
    )
    # any point of a segment is within h_max of a sample; a cut bond's midpoint within h_max
    radius = 2.0 * h_max * (1.0 + 1e-9)
    near = cKDTree(samples).sparse_distance_matrix(cKDTree(mid), radius, output_type="ndarray")
    if near.size == 0:
        return mask
    key = np.unique(seg_of_sample[near["i"]] * np.int64(p.shape[0]) + near["j"])
    s_idx, b_idx = np.divmod(key, np.int64(p.shape[0]))
    hit = segments_intersect(a[b_idx], b[b_idx], seg[s_idx, 0], seg[s_idx, 1])
    mask[b_idx[hit]] = True
    return mask


def assign_joint_class(
    positions: np.ndarray, pairs: np.ndarray, segments, bond_class, joint_class: int
) -> np.ndarray:
    """Bond classes with every bond that crosses a joint set to ``joint_class``.

    The joint class is a ``solid.BondClass`` of zero tensile strength and cohesion with the
    joint friction angle (geometry does not import solid; the caller builds the class table).

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Disk centres [m].
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs.
    segments : ndarray, shape (k, 2, 2)
        Joint segments [m].
    bond_class : int or ndarray, shape (n_bonds,)
        Class of every bond before the joints (e.g. `geometry.classify_bonds`).
    joint_class : int
        Class index of the joint bonds, in ``[0, 255]``.

    Returns
    -------
    ndarray, shape (n_bonds,), uint8
        The new classes (a copy).
    """
    _check("joint_class", int(joint_class) == joint_class and 0 <= joint_class <= 255,
           joint_class, "an integer in [0, 255]")  # fmt: skip
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    cls = np.broadcast_to(np.asarray(bond_class), (p.shape[0],)).astype(np.uint8)
    cls[bonds_crossing(positions, p, segments)] = joint_class
    return cls


def remove_crossing_bonds(
    positions: np.ndarray, pairs: np.ndarray, segments
) -> tuple[np.ndarray, np.ndarray]:
    """Remove the bonds that cross a joint (open joints: no bond across them).

    Parameters
    ----------
    positions : ndarray, shape (n, 2)
        Disk centres [m].
    pairs : ndarray, shape (n_bonds, 2)
        Bonded pairs.
    segments : ndarray, shape (k, 2, 2)
        Joint segments [m].

    Returns
    -------
    kept_pairs : ndarray, shape (n_kept, 2), int64
        The pairs that cross no joint, in input order.
    crossing : ndarray, shape (n_bonds,), bool
        Which input bonds were removed (to subset per-bond arrays alongside).
    """
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    crossing = bonds_crossing(positions, p, segments)
    return np.ascontiguousarray(p[~crossing]), crossing
