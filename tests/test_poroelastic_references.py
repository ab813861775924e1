"""The closed-form references of the coupled verification cases, checked independently."""

import numpy as np
import pytest

from particle_lattice.verification import _poroelastic as pe


def test_terzaghi_degree_of_consolidation_at_the_textbook_time_factors():
    assert pe.terzaghi_degree(0.197) == pytest.approx(0.50, abs=1e-3)
    assert pe.terzaghi_degree(0.848) == pytest.approx(0.90, abs=1e-3)
    assert pe.terzaghi_degree(1e-9) == pytest.approx(0.0, abs=1e-3)


def test_terzaghi_pressure_starts_uniform_and_vanishes_at_the_drained_top():
    p = pe.terzaghi_pressure(np.array([0.0, 0.3, 0.7, 1.0]), 1e-5, 2.0, 1.0)
    assert p[0] == 0.0
    assert np.allclose(p[1:], 2.0, rtol=1e-3)
    # the average pressure is p0 (1 - U)
    z = np.linspace(0, 1, 4001)
    for tv in (0.05, 0.2, 1.0):
        mean = np.trapezoid(pe.terzaghi_pressure(z, tv, 1.0, 1.0), z)
        assert mean == pytest.approx(1.0 - pe.terzaghi_degree(tv), abs=1e-6)


def test_terzaghi_initial_pressure_and_coefficient():
    assert pe.terzaghi_initial_pressure(1e6, 1e10, 0.1, 2e9) == pytest.approx(1e6 / 1.5)
    cv = pe.terzaghi_consolidation_coefficient(1e-9, 1e10, 0.1, 2e9)
    assert cv == pytest.approx(1e-9 / (1e-10 + 5e-11))


def test_mandel_series_matches_a_finite_difference_solution_of_its_equations():
    c = pe.MandelConstants(lam=20e9, shear=25e9, biot_modulus=2.2e10, mobility=1e-9)
    a, load = 0.2, 2e5
    tc = a**2 / c.consolidation
    times = [0.02 * tc, 0.1 * tc, 0.4 * tc]
    xs = np.array([0.0, 0.08, 0.16])
    fd, p0 = pe.mandel_pressure_fd(xs, times, load, a, c, cells=200, steps=6000)
    assert p0 == pytest.approx(c.skempton * (1 + c.undrained_poisson) * load / (3 * a), rel=1e-12)
    for k, t in enumerate(times):
        assert np.allclose(pe.mandel_pressure(xs, t, load, a, c), fd[k], rtol=0, atol=2e-3 * p0)
    # the Mandel-Cryer effect: the centre first rises above its undrained value
    assert pe.mandel_pressure(np.array([0.0]), 0.05 * tc, load, a, c)[0] > 1.01 * p0


def test_lame_displacement_satisfies_the_boundary_tractions():
    lam, g, a, b, p = 20e9, 25e9, 0.05, 1.0, 1e7
    srr, stt = pe.lame_stresses(np.array([a, b]), a, b, p)
    assert srr == pytest.approx([-p, 0.0], abs=1e-6 * p)
    r = np.linspace(a, b, 7)
    h = 1e-7
    u = pe.lame_displacement(r, a, b, p, lam, g)
    du = (
        pe.lame_displacement(r + h, a, b, p, lam, g) - pe.lame_displacement(r - h, a, b, p, lam, g)
    ) / (2 * h)
    srr_u = lam * (du + u / r) + 2 * g * du
    stt_u = lam * (du + u / r) + 2 * g * u / r
    s_rr, s_tt = pe.lame_stresses(r, a, b, p)
    assert np.allclose(srr_u, s_rr, rtol=1e-6, atol=1e-6 * p)
    assert np.allclose(stt_u, s_tt, rtol=1e-6)


def test_sneddon_opening_volume():
    # the crack opens by the area 2 pi p c^2 / E' (integral of the ellipse)
    lam, g, c, p = 20e9, 25e9, 0.1, 1e6
    x = np.linspace(-c, c, 200001)
    area = np.trapezoid(pe.sneddon_opening(x, c, p, lam, g), x)
    e2 = 4 * g * (lam + g) / (lam + 2 * g)
    assert area == pytest.approx(2 * np.pi * p * c**2 / e2, rel=1e-5)
