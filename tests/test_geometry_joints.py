"""Joint sets: geometry of the traces, persistence, and bonds crossing joints."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from particle_lattice import geometry

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _exact_cross(p1, p2, q1, q2):
    """Reference predicate in exact rational arithmetic (half-open side rule)."""
    p1, p2, q1, q2 = ([Fraction(float(c)) for c in v] for v in (p1, p2, q1, q2))

    def cross(a, b):
        return a[0] * b[1] - a[1] * b[0]

    def sub(a, b):
        return (a[0] - b[0], a[1] - b[1])

    d = sub(q2, q1)
    o1, o2 = cross(d, sub(p1, q1)), cross(d, sub(p2, q1))
    e = sub(p2, p1)
    o3, o4 = cross(e, sub(q1, p1)), cross(e, sub(q2, p1))
    sign = lambda v: (v > 0) - (v < 0)  # noqa: E731
    return ((o1 >= 0) != (o2 >= 0)) and sign(o3) * sign(o4) <= 0


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 60),
    n_bonds=st.integers(1, 80),
    n_seg=st.integers(1, 8),
    bond_scale=st.floats(0.02, 1.0),
)
def test_bonds_crossing_equals_brute_force(seed, n, n_bonds, n_seg, bond_scale):
    rng = np.random.default_rng(seed)
    # bonds: short random segments of varying length; joints: random segments of any length
    a = rng.uniform(0.0, 1.0, (n, 2))
    i = rng.integers(0, n, n_bonds)
    j = rng.integers(0, n, n_bonds)
    keep = i != j
    pairs = np.column_stack([i[keep], j[keep]])
    pos = a.copy()
    # pull the disks together so that bonds are short compared with the joints
    pos[pairs[:, 1]] = pos[pairs[:, 0]] + bond_scale * (pos[pairs[:, 1]] - pos[pairs[:, 0]])
    seg = rng.uniform(-0.2, 1.2, (n_seg, 2, 2))
    got = geometry.bonds_crossing(pos, pairs, seg)
    want = np.array(
        [any(_exact_cross(pos[p], pos[q], s[0], s[1]) for s in seg) for p, q in pairs],
        dtype=bool,
    )
    np.testing.assert_array_equal(got, want)


def test_bench_blast_joint_set():
    # seed bench blast: five joints at 7.5 m spacing dipping 30 degrees toward the free face
    js = geometry.JointSet(spacing=7.5, dip_deg=30.0, offset=10.0, count=5)
    domain = (0.0, 60.0, 0.0, 20.0)
    seg, k = js.segments(domain, return_index=True)
    assert seg.shape == (5, 2, 2)
    np.testing.assert_array_equal(k, np.arange(5))
    d = seg[:, 1] - seg[:, 0]
    np.testing.assert_allclose(np.degrees(np.arctan2(-d[:, 1], d[:, 0])), 30.0)
    # perpendicular distances between neighbours and from the origin
    c = seg[:, 0] @ js.normal
    np.testing.assert_allclose(c, 10.0 + 7.5 * np.arange(5), atol=1e-12)
    # every end point on the boundary of the domain, every segment spans it
    x, y = seg[..., 0], seg[..., 1]
    on_edge = np.isclose(x, 0.0) | np.isclose(x, 60.0) | np.isclose(y, 0.0) | np.isclose(y, 20.0)
    assert np.all(on_edge)
    assert np.all((x >= -1e-12) & (x <= 60 + 1e-12) & (y >= -1e-12) & (y <= 20 + 1e-12))


@SETTINGS
@given(
    dip=st.floats(-90.0, 90.0),
    spacing=st.floats(0.3, 3.0),
    persistence=st.floats(0.1, 1.0),
    trace=st.floats(0.2, 2.0),
    seed=st.integers(0, 1000),
)
def test_persistence_and_clipping(dip, spacing, persistence, trace, seed):
    domain = (0.0, 10.0, -2.0, 5.0)
    full = geometry.JointSet(spacing, dip, offset=0.1).segments(domain)
    js = geometry.JointSet(spacing, dip, persistence, 0.1, trace_length=trace, seed=seed)
    seg, k = js.segments(domain, return_index=True)
    length = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert np.all(length > 0)
    if persistence < 1.0:  # at persistence 1 a trace is one joint across the domain
        assert np.all(length <= trace * (1 + 1e-9))
    t = js.direction
    assert np.all(np.abs((seg[:, 1] - seg[:, 0]) @ js.normal) < 1e-9)
    assert np.all((seg[:, 1] - seg[:, 0]) @ t > 0)
    pts = seg.reshape(-1, 2)
    assert np.all((pts >= [0.0 - 1e-9, -2.0 - 1e-9]) & (pts <= [10.0 + 1e-9, 5.0 + 1e-9]))
    full_len = np.linalg.norm(full[:, 1] - full[:, 0], axis=1)
    # per trace, the joint fraction equals the persistence to within one period's worth
    period = trace / persistence
    for line, total in enumerate(full_len):
        kk = np.round((full[line, 0] @ js.normal - 0.1) / spacing)
        got = length[k == kk].sum()
        assert abs(got - persistence * total) <= trace + 1e-9
        assert got <= total + 1e-9
    if persistence < 1.0:
        for kk in np.unique(k):
            s = np.sort(seg[k == kk, 0] @ t)
            if s.size > 1:  # starts of pieces inside the domain are one period apart
                np.testing.assert_allclose(np.diff(s)[1:], period, rtol=1e-9, atol=1e-9)


def test_random_phase_is_reproducible():
    a = geometry.JointSet(1.0, 45.0, 0.5, trace_length=0.7, seed=3).segments((0, 8, 0, 8))
    b = geometry.JointSet(1.0, 45.0, 0.5, trace_length=0.7, seed=3).segments((0, 8, 0, 8))
    c = geometry.JointSet(1.0, 45.0, 0.5, trace_length=0.7, seed=4).segments((0, 8, 0, 8))
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or np.any(a != c)
    # a fixed phase aligns the pieces on every trace
    d = geometry.JointSet(1.0, 0.0, 0.5, trace_length=1.0, phase=0.25).segments((0, 8, 0, 8))
    np.testing.assert_allclose(np.unique(np.round(d[:, 0, 0], 9)), [0.25, 2.25, 4.25, 6.25])


def test_full_joints_cut_a_lattice_into_pieces():
    pk = geometry.triangular_lattice(40, 30, 0.5)  # x in [0, 39.5], y in [0, 25.1]
    pairs = geometry.find_bonds(pk)
    domain = (-1.0, 41.0, -1.0, 27.0)
    for dip, spacing, offset in ((30.0, 7.5, 3.3), (-60.0, 9.0, 2.0), (0.0, 10.0, 0.0)):
        seg = geometry.JointSet(spacing, dip, offset=offset).segments(domain)
        # offset 0 at dip 0 puts joints exactly through rows y = 0 (outside: no cut), ...
        kept, crossing = geometry.remove_crossing_bonds(pk.position, pairs, seg)
        assert len(kept) + crossing.sum() == len(pairs)
        n_comp, comp = connected_components(
            coo_matrix((np.ones(len(kept)), (kept[:, 0], kept[:, 1])), shape=(pk.n, pk.n)),
            directed=False,
        )
        # one piece more than the joints that separate disks
        c = pk.position @ geometry.JointSet(spacing, dip, offset=offset).normal - offset
        sides = np.floor(c / spacing)
        assert n_comp == np.unique(sides).size
        # every piece lies between two consecutive joints (the half-open rule: a disk on a
        # joint belongs to the piece on the + side)
        for p in range(n_comp):
            assert np.unique(sides[comp == p]).size == 1


def test_assign_joint_class():
    pk = geometry.triangular_lattice(20, 20, 0.5)
    pairs = geometry.find_bonds(pk)
    seg = geometry.joint_segments(
        [geometry.JointSet(4.0, 30.0, offset=1.1), geometry.JointSet(5.0, -75.0, 0.6, 0.5, 2.0)],
        (-1, 21, -1, 18),
    )
    base = np.where(np.arange(len(pairs)) % 3 == 0, 1, 0)
    cls = geometry.assign_joint_class(pk.position, pairs, seg, base, joint_class=2)
    crossing = geometry.bonds_crossing(pk.position, pairs, seg)
    assert crossing.any()
    np.testing.assert_array_equal(cls, np.where(crossing, 2, base))
    assert cls.dtype == np.uint8
    assert np.all(base == np.where(np.arange(len(pairs)) % 3 == 0, 1, 0))  # input untouched


def test_joint_validation():
    with pytest.raises(ValueError, match="spacing"):
        geometry.JointSet(0.0, 30.0)
    with pytest.raises(ValueError, match="dip_deg"):
        geometry.JointSet(1.0, 120.0)
    with pytest.raises(ValueError, match="trace_length"):
        geometry.JointSet(1.0, 30.0, persistence=0.5)
    with pytest.raises(ValueError, match="persistence"):
        geometry.JointSet(1.0, 30.0, persistence=0.0, trace_length=1.0)
    with pytest.raises(ValueError, match="segments"):
        geometry.bonds_crossing(np.zeros((2, 2)), np.array([[0, 1]]), np.zeros((3, 2)))
    assert not geometry.bonds_crossing(np.eye(2), np.array([[0, 1]]), np.zeros((0, 2, 2))).any()
