"""Fracture bookkeeping: fragments, sizes, passing distribution, fits, break counts."""

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from particle_lattice import geometry, solid
from particle_lattice.solid import fragments as fr

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _union_find_labels(n, i, j, connect):
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b, c in zip(i, j, connect, strict=True):
        if c:
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = [find(a) for a in range(n)]
    label, out = {}, []
    for r in roots:  # number by first occurrence = lowest particle index
        out.append(label.setdefault(r, len(label)))
    return np.array(out)


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 80),
    density=st.floats(0.0, 3.0),
    with_yielded=st.booleans(),
)
def test_fragments_equal_union_find(seed, n, density, with_yielded):
    rng = np.random.default_rng(seed)
    nb = int(density * n)
    i = rng.integers(0, n, nb)
    j = rng.integers(0, n, nb)
    state = rng.choice([solid.INTACT, solid.YIELDED, solid.SEPARATED], nb).astype(np.int8)
    states = (solid.INTACT, solid.YIELDED) if with_yielded else (solid.INTACT,)
    got = fr.fragments(n, i, j, state, connecting_states=states)
    want = _union_find_labels(n, i, j, np.isin(state, states))
    np.testing.assert_array_equal(got, want)


def test_fragments_default_excludes_yielded():
    i, j = np.array([0, 1, 2]), np.array([1, 2, 3])
    st_ = np.array([solid.INTACT, solid.YIELDED, solid.SEPARATED], dtype=np.int8)
    np.testing.assert_array_equal(fr.fragments(5, i, j, st_), [0, 0, 1, 2, 3])
    both = fr.fragments(5, i, j, st_, connecting_states=(solid.INTACT, solid.YIELDED))
    np.testing.assert_array_equal(both, [0, 0, 0, 1, 2])


def test_fragment_sizes_match_particle_masses():
    pk = geometry.triangular_lattice(6, 5, 0.01)
    pk = geometry.Packing(pk.position, pk.radius * np.linspace(0.8, 1.0, pk.n))
    parts = solid.Particles.from_packing(pk, 2600.0, 0.05)
    fid = np.arange(pk.n) % 4
    sz = fr.fragment_sizes(fid, pk.radius, 0.05, 2600.0)
    for f in range(4):
        np.testing.assert_allclose(sz.mass[f], parts.mass[fid == f].sum(), rtol=1e-12)
        np.testing.assert_allclose(sz.area[f], np.sum(np.pi * pk.radius[fid == f] ** 2))
    np.testing.assert_allclose(sz.diameter, np.sqrt(4 * sz.area / np.pi))
    np.testing.assert_array_equal(sz.n_particles, np.bincount(fid))
    bulk = fr.fragment_sizes(fid, pk.radius, 0.05, 2600.0, packing_fraction=np.pi / (2 * 3**0.5))
    np.testing.assert_allclose(bulk.area, sz.area * 2 * 3**0.5 / np.pi)
    np.testing.assert_allclose(bulk.mass, sz.mass)
    # a single disk of a fragment: diameter 2 r
    one = fr.fragment_sizes(np.array([0]), np.array([0.3]), 1.0, 1.0)
    np.testing.assert_allclose(one.diameter, [0.6])


@SETTINGS
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 50))
def test_passing_distribution_brute_force(seed, n):
    rng = np.random.default_rng(seed)
    size = rng.choice(rng.uniform(0.1, 1.0, 10), n)  # repeated sizes too
    mass = rng.uniform(0.0, 2.0, n)
    mass[0] += 0.1
    x, p = fr.passing_distribution(size, mass)
    assert np.all(np.diff(x) > 0)
    assert np.all(np.diff(p) >= 0)
    assert p[-1] == pytest.approx(1.0)
    for xk, pk in zip(x, p, strict=True):
        assert pk == pytest.approx(mass[size <= xk].sum() / mass.sum())


@SETTINGS
@given(
    x50=st.floats(0.01, 1.0),
    n=st.floats(0.5, 4.0),
    noise=st.sampled_from([0.0, 0.005]),
    seed=st.integers(0, 1000),
)
def test_rosin_rammler_fit_recovers_parameters(x50, n, noise, seed):
    rng = np.random.default_rng(seed)
    x = x50 * np.geomspace(0.05, 5.0, 50)
    p = np.clip(fr.rosin_rammler(x, x50, n) + noise * rng.normal(size=x.size), 0.0, 1.0)
    fit = fr.fit_rosin_rammler(x, p)
    # noise-free: measured errors ~1e-13; with 0.005 noise on P: measured up to ~1.5 %
    tol = 1e-6 if noise == 0.0 else 0.05
    assert fit.x50 == pytest.approx(x50, rel=tol)
    assert fit.n == pytest.approx(n, rel=tol)
    assert fit.rms <= 2 * noise + 1e-9


@SETTINGS
@given(
    x50=st.floats(0.01, 0.5),
    ratio=st.floats(2.0, 50.0),
    b=st.floats(0.8, 4.0),
    noise=st.sampled_from([0.0, 0.005]),
    seed=st.integers(0, 1000),
)
def test_swebrec_fit_recovers_parameters(x50, ratio, b, noise, seed):
    rng = np.random.default_rng(seed)
    xmax = ratio * x50
    x = np.geomspace(x50 / 20.0, xmax, 50)
    p = np.clip(fr.swebrec(x, x50, xmax, b) + noise * rng.normal(size=x.size), 0.0, 1.0)
    fit = fr.fit_swebrec(x, p)
    assert fit.rms <= 2 * noise + 1e-9
    if noise == 0.0:
        assert fit.x50 == pytest.approx(x50, rel=1e-5)
        assert fit.b == pytest.approx(b, rel=1e-5)
        assert fit.xmax == pytest.approx(xmax, rel=1e-5)
        return
    # with noise, x50 (where the curve is steepest) is well determined; xmax and b are not
    # when the curve is steep (b = 4, x50 / 20 to 19 x50: xmax read 25 % high for one draw),
    # so the fitted curve is compared with the true one: within 4 noise levels (measured up
    # to 2.9 over 145 draws at the corners of the ranges)
    assert fit.x50 == pytest.approx(x50, rel=0.10)
    fitted = fr.swebrec(x, fit.x50, fit.xmax, fit.b)
    assert np.max(np.abs(fitted - fr.swebrec(x, x50, xmax, b))) <= 4 * noise


@pytest.mark.parametrize("kind", ["rr", "swebrec"])
def test_fits_from_synthetic_fragment_population(kind):
    # 500 equal-mass fragments at the mid-quantiles of a known distribution: the empirical
    # mass-passing curve is within 1/500 of it
    u = (np.arange(500) + 0.5) / 500
    if kind == "rr":
        d = 0.2 * (-np.log1p(-u) / np.log(2.0)) ** (1.0 / 1.3)
        fit = fr.fit_rosin_rammler(*fr.passing_distribution(d, np.ones_like(d)))
        assert fit.x50 == pytest.approx(0.2, rel=0.01)
        assert fit.n == pytest.approx(1.3, rel=0.02)
    else:
        x50, xmax, b = 0.1, 0.8, 2.2
        d = xmax * np.exp(-((1.0 / u - 1.0) ** (1.0 / b)) * np.log(xmax / x50))
        fit = fr.fit_swebrec(*fr.passing_distribution(d, np.ones_like(d)))
        assert fit.x50 == pytest.approx(x50, rel=0.01)
        assert fit.b == pytest.approx(b, rel=0.03)
        assert fit.xmax == pytest.approx(xmax, rel=0.03)


def _synthetic_bonds(seed, nb=300):
    rng = np.random.default_rng(seed)
    state = rng.choice([0, 1, 2], nb).astype(np.int8)
    mode = np.where(state == 0, 0, rng.choice([1, 2], nb)).astype(np.int8)
    ty = np.where(state == 0, np.nan, rng.uniform(0.0, 1.0, nb))
    ts = np.where(state == 2, ty + rng.uniform(0.0, 0.5, nb), np.nan)
    i = rng.integers(0, 50, nb)
    return SimpleNamespace(
        i=i, j=(i + 1 + rng.integers(0, 48, nb)) % 50, state=state, mode=mode,
        time_yield=ty, time_separation=ts,
    )  # fmt: skip


def test_break_counts_and_history_brute_force():
    b = _synthetic_bonds(0)
    c = fr.break_counts(b)
    assert c.n_bonds == 300
    assert c.intact + c.yielded + c.separated == 300
    assert c.failed_tensile == sum(
        (s != 0) and (m == 1) for s, m in zip(b.state, b.mode, strict=True)
    )
    assert c.failed_shear == sum(
        (s != 0) and (m == 2) for s, m in zip(b.state, b.mode, strict=True)
    )
    assert c.separated_tensile == sum(
        (s == 2) and (m == 1) for s, m in zip(b.state, b.mode, strict=True)
    )
    assert c.failed_tensile + c.failed_shear == c.yielded + c.separated
    times = np.linspace(-0.1, 1.6, 30)
    h = fr.break_history(b, times)
    for k, t in enumerate(times):
        assert h.failed_shear[k] == np.count_nonzero((b.mode == 2) & (b.time_yield <= t))
        assert h.separated_tensile[k] == np.count_nonzero((b.mode == 1) & (b.time_separation <= t))
    assert h.failed_tensile[-1] == c.failed_tensile
    assert h.separated_shear[-1] == c.separated_shear
    pos = np.random.default_rng(1).uniform(size=(50, 2))
    cm = fr.crack_map(b, pos)
    np.testing.assert_array_equal(np.sort(cm.index), np.flatnonzero(b.state == 2))
    assert np.all(np.diff(cm.time) >= 0)
    np.testing.assert_allclose(cm.midpoint, 0.5 * (pos[b.i[cm.index]] + pos[b.j[cm.index]]))
    cy = fr.crack_map(b, pos, event="yield")
    assert cy.index.size == c.yielded + c.separated
    np.testing.assert_array_equal(cy.mode, b.mode[cy.index])


def test_fracture_run_bookkeeping():
    # a bonded strip pulled apart at constant speed: it breaks in tension, and the crack map,
    # break counts and fragments agree with each other
    pk = geometry.triangular_lattice(16, 4, 0.01)
    bc = solid.BondClass(1e6, 4e5, 0.0, tensile_force=50.0, cohesion_force=200.0)
    model = solid.LatticeModel.from_packing(pk, bc, 2500.0, 0.01, reorder=False)
    x = model.particles.position[:, 0]
    left, right = np.flatnonzero(x < 0.015), np.flatnonzero(x > x.max() - 0.015)
    model.hold(left, velocity=(0.0, 0.0))
    model.hold(right, velocity=(0.5, 0.0))
    model.step(3000)
    b = model.bonds
    counts = fr.break_counts(b)
    assert counts.separated > 0
    assert counts.failed_tensile > 0
    fid = fr.fragments(model.particles.n, b.i, b.j, b.state)
    assert fid[left[0]] != fid[right[0]]
    cm = fr.crack_map(b, model.particles.position)
    assert cm.index.size == counts.separated
    assert np.all(np.isfinite(cm.time))
    assert np.all(cm.time <= model.time)
    h = fr.break_history(b, [model.time])
    assert h.separated_tensile[0] + h.separated_shear[0] == counts.separated
    sizes = fr.fragment_sizes(fid, model.particles.radius, 0.01, 2500.0)
    np.testing.assert_allclose(sizes.mass.sum(), model.particles.mass.sum())


def test_fit_validation():
    with pytest.raises(ValueError, match="three distinct"):
        fr.fit_rosin_rammler([0.1, 0.2], [0.3, 0.9])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        fr.fit_swebrec([0.1, 0.2, 0.3], [0.3, 0.9, 1.5])
    with pytest.raises(ValueError, match="packing_fraction"):
        fr.fragment_sizes(np.zeros(2, int), np.ones(2), 1.0, 1.0, packing_fraction=0.0)
    with pytest.raises(ValueError, match="event"):
        fr.crack_map(_synthetic_bonds(0), np.zeros((50, 2)), event="bogus")


# ---------------------------------------------------------------------------------------------
# largest extent, passing sizes, goodness of fit, fines
# ---------------------------------------------------------------------------------------------


def _brute_extent(p, r):
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    return float((d + r[:, None] + r[None, :]).max())


@pytest.mark.parametrize("k", [1, 2, 3, 10, 48, 49, 200])
@pytest.mark.parametrize("angle", [0.0, 0.7])
def test_extent_of_straight_chain_is_2rk(k, angle):
    # k touching disks of radius r on a line: the extent is 2 r k (above 48 disks the centres
    # are collinear, so the hull fails and the line branch answers)
    r = 0.013
    t = 2 * r * np.arange(k)
    pos = np.column_stack([t * np.cos(angle), t * np.sin(angle)]) + [0.3, -1.2]
    ext = fr.fragment_extent(np.zeros(k, int), pos, np.full(k, r))
    np.testing.assert_allclose(ext, [2 * r * k], rtol=1e-12)


def test_extent_of_single_disks_and_of_a_big_disk_inside():
    # isolated disks: 2 r each; a large disk among small ones decides the extent even though
    # its centre is not on the hull of the centres (the candidate pruning must keep it)
    r = np.array([0.1, 0.2, 0.05])
    ext = fr.fragment_extent(np.arange(3), np.zeros((3, 2)), r)
    np.testing.assert_allclose(ext, 2 * r)
    rng = np.random.default_rng(3)
    ring = rng.uniform(-1, 1, size=(300, 2))
    pos = np.vstack([ring, [[0.0, 0.0]]])
    rad = np.concatenate([np.full(300, 0.01), [5.0]])
    ext = fr.fragment_extent(np.zeros(301, int), pos, rad)
    assert ext[0] == pytest.approx(_brute_extent(pos, rad), rel=1e-12)
    assert ext[0] >= 10.0


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 160),
    n_frag=st.integers(1, 4),
    spread=st.floats(0.0, 3.0),
)
def test_extent_equals_brute_force_and_is_rigid_invariant(seed, n, n_frag, spread):
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=(n, 2)) * rng.uniform(0.1, 2.0, 2)
    rad = 0.01 * np.exp(spread * rng.uniform(-1, 1, n))
    fid = np.sort(rng.integers(0, n_frag, n))
    fid = np.unique(fid, return_inverse=True)[1].ravel()
    ext = fr.fragment_extent(fid, pos, rad)
    for f in range(fid.max() + 1):
        sel = fid == f
        assert ext[f] == pytest.approx(_brute_extent(pos[sel], rad[sel]), rel=1e-12)
    c, s = np.cos(1.1), np.sin(1.1)
    moved = pos @ np.array([[c, s], [-s, c]]) + [5.0, -3.0]
    np.testing.assert_allclose(fr.fragment_extent(fid, moved, rad), ext, rtol=1e-10)


def test_fragment_sizes_with_positions_fills_extent():
    pk = geometry.square_lattice(3, 2, 0.01)
    sz = fr.fragment_sizes(np.zeros(6, int), pk.radius, 0.1, 2000.0, position=pk.position)
    # 3 x 2 rectangle of disks: corner centres 2r sqrt(2^2 + 1^2) apart, plus 2r
    np.testing.assert_allclose(sz.extent, [0.02 * np.sqrt(5) + 0.02])
    assert fr.fragment_sizes(np.zeros(6, int), pk.radius, 0.1, 2000.0).extent is None


def test_passing_size_interpolates_in_log_size():
    x = np.array([0.1, 0.2, 0.4, 0.8])
    p = np.array([0.2, 0.4, 0.4, 1.0])
    assert fr.passing_size(x, p, 0.2) == pytest.approx(0.1)
    assert fr.passing_size(x, p, 0.3) == pytest.approx(0.1 * 2**0.5)  # half way in ln x
    assert fr.passing_size(x, p, 0.4) == pytest.approx(0.2)  # first size reaching 0.4
    assert fr.passing_size(x, p, 0.7) == pytest.approx(0.4 * 2**0.5)
    assert fr.passing_size(x, p, 1.0) == pytest.approx(0.8)
    assert np.isnan(fr.passing_size(x, p, 0.1))  # below the first point
    with pytest.raises(ValueError, match="fraction"):
        fr.passing_size(x, p, 0.0)


def test_fit_sizes_and_goodness_of_fit():
    x50, n = 0.2, 1.4
    x = x50 * np.geomspace(0.05, 5.0, 40)
    rr = fr.fit_rosin_rammler(x, fr.rosin_rammler(x, x50, n))
    assert rr.r_squared == pytest.approx(1.0, abs=1e-12)
    assert rr.max_error < 1e-9
    # x80 = x50 (ln 5 / ln 2)^(1/n) = 0.2 * 2.32193^(1/1.4) = 0.36505
    assert rr.x80 == pytest.approx(0.36505, rel=1e-4)
    assert rr.passing(rr.x80) == pytest.approx(0.8)
    xs = np.geomspace(0.01, 0.9, 40)
    sw = fr.fit_swebrec(xs, fr.swebrec(xs, 0.1, 0.9, 2.0))
    assert sw.r_squared == pytest.approx(1.0, abs=1e-12)
    # x80 = xmax exp(-ln(xmax/x50) (1/0.8 - 1)^(1/b)) = 0.9 exp(-ln 9 * 0.5) = 0.3
    assert sw.x80 == pytest.approx(0.3, rel=1e-6)
    # a poor model: a Rosin-Rammler fit of a two-step curve has R^2 < 1 and a large error
    xb = np.array([0.1, 0.11, 0.12, 1.0, 1.1, 1.2])
    pb = np.array([0.45, 0.5, 0.5, 0.5, 0.5, 1.0])
    bad = fr.fit_rosin_rammler(xb, pb)
    assert bad.r_squared < 0.95
    assert bad.max_error > 0.1
    res = bad.passing(xb) - pb
    assert bad.max_error == pytest.approx(np.abs(res).max(), rel=1e-9)
    assert bad.r_squared == pytest.approx(
        1 - np.sum(res**2) / np.sum((pb - pb.mean()) ** 2), rel=1e-9
    )


def test_analyse_passing_counts_fines_but_does_not_fit_them():
    # 400 equal-mass fragments at the mid-quantiles of a Rosin-Rammler population; the 60
    # finest are declared fines: the fit of the rest (whose passing includes the fines' mass)
    # still recovers the population, and the fines share is 60/400
    u = (np.arange(400) + 0.5) / 400
    d = 0.2 * (-np.log1p(-u) / np.log(2.0)) ** (1.0 / 1.3)
    resolved = np.arange(400) >= 60
    a = fr.analyse_passing(d, np.ones(400), resolved, resolution_limit=d[60], measure="diameter")
    assert a.fines_share == pytest.approx(0.15)
    assert a.fitted.sum() == 340
    assert np.all(a.size[a.fitted] >= d[60])
    assert a.rosin_rammler.x50 == pytest.approx(0.2, rel=0.01)
    assert a.rosin_rammler.n == pytest.approx(1.3, rel=0.02)
    assert a.rosin_rammler.r_squared > 0.999
    assert a.x50 == pytest.approx(0.2, rel=0.01)
    assert a.x80 == pytest.approx(0.2 * (np.log(5) / np.log(2)) ** (1 / 1.3), rel=0.01)
    # a quantile among the fines is not resolved
    many = fr.analyse_passing(d, np.ones(400), np.arange(400) >= 220)
    assert np.isnan(many.x50)
    assert np.isfinite(many.x80)
    # too few resolved sizes: no fit
    few = fr.analyse_passing(d, np.ones(400), np.arange(400) >= 398)
    assert few.rosin_rammler is None
    assert few.swebrec is None
