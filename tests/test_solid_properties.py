"""Property-based tests of the particle lattice (hypothesis): invariances and conservation."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numba import njit

from particle_lattice import geometry, solid
from particle_lattice.solid import _kernels

SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _lattice_model(seed, nx=5, ny=4, strengths=None, rotation=True, viscous=True, jitter=0.0):
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(nx, ny, 0.01)
    if jitter:
        pk = geometry.Packing(
            pk.position + rng.normal(scale=jitter, size=pk.position.shape),
            pk.radius * rng.uniform(0.95, 1.05, pk.n),
        )
    kw = strengths or {}
    eta = (2.0, 1.0, 0.5) if viscous else (0.0, 0.0, 0.0)
    bc = solid.BondClass(1e7, 4e6, 2e6, *eta, **kw)
    return solid.LatticeModel.from_packing(
        pk, bc, 2500.0, 0.01, gap_tolerance=0.2, rotation=rotation
    ), rng


def _gather(model, out):
    """Net force and torque on every particle from the per-bond outputs (numpy)."""
    p, b = model.particles, model.bonds
    f = np.zeros((p.n, 2))
    t = np.zeros(p.n)
    np.add.at(f, b.i, out[:, :2])
    np.add.at(f, b.j, -out[:, :2])
    np.add.at(t, b.i, out[:, 2])
    np.add.at(t, b.j, out[:, 3])
    return f, t


@njit  # not cached: it inlines solid kernels, whose changes a cache would not see
def _drive_rigid(
    x0, centre0, kin, bonds, table, scratch, opts, spin, trans_v, n_steps, fmag_dev, cell
):
    """Move the assembly rigidly (exact positions and velocities) and update its bonds."""
    n = x0.shape[0]
    pos = kin.position
    vel = kin.velocity
    kin.spin[:] = spin
    dt = opts.dt
    force = bonds.force
    fmag0 = np.sqrt(force[:, 0] ** 2 + force[:, 1] ** 2)
    for k in range(1, n_steps + 1):
        th = spin * k * dt
        c, s = np.cos(th), np.sin(th)
        cx = centre0[0] + trans_v[0] * k * dt
        cy = centre0[1] + trans_v[1] * k * dt
        for p in range(n):
            rx = x0[p, 0] - centre0[0]
            ry = x0[p, 1] - centre0[1]
            qx = c * rx - s * ry
            qy = s * rx + c * ry
            pos[p, 0] = cx + qx
            pos[p, 1] = cy + qy
            vel[p, 0] = trans_v[0] - spin * qy
            vel[p, 1] = trans_v[1] + spin * qx
        _kernels.bond_pass(k * dt, opts, kin, bonds, table, scratch, cell)
        for b in range(force.shape[0]):
            m = np.sqrt(force[b, 0] ** 2 + force[b, 1] ** 2)
            dev = abs(m - fmag0[b]) / fmag0[b]
            if dev > fmag_dev[0]:
                fmag_dev[0] = dev
    return pos


def _pair_moment_error(model, out):
    """Largest per-bond violation of ``torque_i + torque_j = (x_j - x_i) x F`` [N m].

    The angular momentum balance of each pair (i receives F, j receives -F); it holds for
    every bond separately, so a sum over bonds cannot hide a wrong torque.
    """
    p, b = model.particles, model.bonds
    arm = p.position[b.j] - p.position[b.i]
    cross = arm[:, 0] * out[:, 1] - arm[:, 1] * out[:, 0]
    return float(np.abs(out[:, 2] + out[:, 3] - cross).max())


@SETTINGS
@given(
    seed=st.integers(0, 10_000),
    spin=st.floats(50.0, 500.0),
    spin_sign=st.sampled_from([-1.0, 1.0]),
    spin_dt=st.floats(1e-5, 4e-5),
    vx=st.floats(-10, 10),
    vy=st.floats(-10, 10),
)
def test_rigid_motion_keeps_prestress(seed, spin, spin_sign, spin_dt, vx, vy):
    """A full turn plus a translation of a pre-stressed assembly: forces ride along unchanged."""
    model, rng = _lattice_model(seed, viscous=True)
    dt = spin_dt / spin  # realistic: 50-500 rad/s at steps of 2e-8 to 8e-7 s
    p, b, c = model.particles, model.bonds, model.classes
    b.force[:] = rng.normal(scale=100.0, size=(b.n, 2))
    b.moment[:] = rng.normal(scale=0.5, size=b.n)
    x0 = p.position.copy()
    fn0, fs0 = model.bond_normal_shear()
    m0 = b.moment.copy()
    omega = spin_sign * spin
    n_steps = int(np.ceil(2 * np.pi / (spin * dt)))
    dev = np.zeros(1)
    kin = model._kinematics()._replace(position=p.position.copy(), velocity=p.velocity.copy())
    opts = model._options(dt, False)._replace(track_energy=False, rotation=True)
    out = model._scratch.bond_out
    _drive_rigid(
        x0,
        x0.mean(axis=0),
        kin,
        model._bond_arrays(),
        c,
        model._scratch,
        opts,
        omega,
        np.array([vx, vy]),
        n_steps,
        dev,
        model._cell_arrays(),
    )
    assert dev[0] < 1e-9  # stored force magnitudes constant through the whole turn
    # body-frame components: the Cayley co-rotation lags the exact angle by
    # 2 pi (w dt)^2 / 12 over a turn (about 1e-9 at the largest spin and step drawn)
    p.position[:] = model.particles.position  # not moved by the driver; recompute frame below
    th = omega * n_steps * dt
    cth, sth = np.cos(th), np.sin(th)
    centre = x0.mean(axis=0)
    r = x0 - centre
    p.position[:] = (
        centre
        + np.array([vx, vy]) * n_steps * dt
        + np.column_stack([cth * r[:, 0] - sth * r[:, 1], sth * r[:, 0] + cth * r[:, 1]])
    )
    fn1, fs1 = model.bond_normal_shear()
    scale = np.linalg.norm(b.force, axis=1).max()
    lag = 2 * np.pi * (spin * dt) ** 2 / 12  # Cayley angle lag over a full turn [rad]
    tol = 1.1 * lag + 4e-16 * n_steps + 1e-11  # plus round-off of the per-step rotation
    assert np.max(np.abs(fn1 - fn0)) < tol * scale
    assert np.max(np.abs(fs1 - fs0)) < tol * scale
    np.testing.assert_allclose(b.moment, m0, rtol=0, atol=1e-12 * np.abs(m0).max())
    # every pair balances its angular momentum (positions of the last driven step)
    p.position[:] = kin.position
    fscale = np.abs(out[:, :2]).max()
    arm = np.linalg.norm(p.position[b.j] - p.position[b.i], axis=1).max()
    assert _pair_moment_error(model, out) < 1e-12 * fscale * arm


@SETTINGS
@given(seed=st.integers(0, 10_000), rotation=st.booleans())
def test_newtons_third_law_per_bond(seed, rotation):
    """Each bond pushes its ends equally and oppositely and balances its moments.

    Per bond: ``torque_i + torque_j = (x_j - x_i) x F``; and one particle pass from rest
    gives each particle the momentum ``dt (sum_{b: i = p} F_b - sum_{b: j = p} F_b)`` and
    the spin ``dt sum torque / I``, i.e. the kernel gives i +F and j -F bond by bond.
    """
    model, rng = _lattice_model(
        seed,
        nx=6,
        ny=5,
        rotation=rotation,
        jitter=2e-4,
        strengths=dict(tensile_force=60.0, cohesion_force=80.0, moment_factor=0.5),
    )
    b, p = model.bonds, model.particles
    b.force[:] = rng.normal(scale=40.0, size=(b.n, 2))
    b.moment[:] = rng.normal(scale=0.3, size=b.n)
    p.velocity[:] = rng.normal(scale=0.3, size=(p.n, 2))
    p.spin[:] = rng.normal(scale=30.0, size=p.n)
    out = model._bond_pass(1e-5).copy()
    scale = np.abs(out).max()
    arm = np.linalg.norm(p.position[b.j] - p.position[b.i], axis=1).max()
    assert _pair_moment_error(model, out) <= 1e-13 * scale * arm * 10
    # the gather of the particle pass, from rest, without any other force
    dt = 1e-3
    n = p.n
    kin = model._kinematics()._replace(
        position=p.position.copy(),
        velocity=np.zeros((n, 2)),
        angle=np.zeros(n),
        spin=np.zeros(n),
        external_force=np.zeros((n, 2)),
        external_torque=np.zeros(n),
        constraint=np.zeros(n, np.uint8),
    )
    opts = model._options(dt, False)._replace(gravity_x=0.0, gravity_y=0.0, damping=0.0)
    _kernels.particle_pass(
        opts, kin, model._bond_arrays(), model.contacts, model._walls, model._scratch,
        model._cell_arrays(),
    )  # fmt: skip
    f, t = _gather(model, out)
    np.testing.assert_allclose(
        kin.velocity * (p.mass / dt)[:, None], f, rtol=1e-12, atol=1e-12 * scale
    )
    if rotation:
        np.testing.assert_allclose(kin.spin * p.inertia / dt, t, rtol=1e-12, atol=1e-12 * scale)


@SETTINGS
@given(seed=st.integers(0, 10_000), rotation=st.booleans())
def test_permutation_of_particles_changes_nothing(seed, rotation):
    model, rng = _lattice_model(
        seed,
        nx=6,
        ny=5,
        rotation=rotation,
        jitter=1e-4,
        strengths=dict(tensile_force=5.0, cohesion_force=8.0, moment_factor=0.3),
    )
    model.particles.velocity[:] = rng.normal(scale=0.05, size=(model.particles.n, 2))
    model.particles.spin[:] = rng.normal(scale=5.0, size=model.particles.n)
    model.hold([0], "all")
    load = np.zeros((model.particles.n, 2))
    load[3] = [0.5, -0.2]
    model.set_external_force(load)
    order = rng.permutation(model.particles.n)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    twin = solid.LatticeModel(
        model.particles.permuted(order),
        model.bonds.renumbered(inverse),
        model.classes,
        rotation=rotation,
        time_step=model.time_step,
    )
    model.step(60)
    twin.step(60)
    scale = np.abs(model.particles.position).max()
    np.testing.assert_allclose(
        twin.particles.position, model.particles.position[order], rtol=0, atol=1e-12 * scale
    )
    np.testing.assert_allclose(
        twin.particles.velocity,
        model.particles.velocity[order],
        rtol=0,
        atol=1e-9 * np.abs(model.particles.velocity).max(),
    )
    # same bonds broke
    assert np.sum(twin.bonds.state == solid.SEPARATED) == np.sum(
        model.bonds.state == solid.SEPARATED
    )


@SETTINGS
@given(seed=st.integers(0, 10_000), alpha=st.floats(0.0, 1.0), phi=st.floats(0.0, 60.0))
def test_no_intact_bond_outside_yield_surface(seed, alpha, phi):
    ft, coh = 3.0, 5.0
    model, rng = _lattice_model(
        seed,
        nx=6,
        ny=5,
        jitter=1e-4,
        strengths=dict(
            tensile_force=ft, cohesion_force=coh, friction_angle=phi, moment_factor=alpha
        ),
    )
    p, b = model.particles, model.bonds
    p.velocity[:] = rng.normal(scale=0.02, size=(p.n, 2))
    p.spin[:] = rng.normal(scale=3.0, size=p.n)
    tphi = np.tan(np.radians(phi))
    for _ in range(40):
        model.step(1)
        fn, fs = model.bond_normal_shear()
        d = np.linalg.norm(p.position[b.j] - p.position[b.i], axis=1)
        fe = fn + 2 * alpha / d * np.abs(b.moment)
        tol = 1e-9 * (ft + coh)
        intact = b.state == solid.INTACT
        assert np.all(fe[intact] <= ft + tol)
        assert np.all(np.abs(fs[intact]) <= coh - tphi * fe[intact] + tol)
        yielded = b.state == solid.YIELDED
        assert np.all(fe[yielded] <= tol)
        assert np.all(np.abs(fs[yielded]) <= -tphi * fe[yielded] + tol)
        sep = b.state == solid.SEPARATED
        assert np.all(b.force[sep] == 0.0)


@SETTINGS
@given(
    seed=st.integers(0, 10_000),
    ks_ratio=st.floats(0.0, 3.0),
    kr_ratio=st.floats(0.0, 3.0),
    rotation=st.booleans(),
    n_fixed=st.integers(0, 3),
)
def test_gershgorin_bounds_the_exact_spectrum(seed, ks_ratio, kr_ratio, rotation, n_fixed):
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(5, 4, 0.01)
    pk = geometry.Packing(
        pk.position + rng.normal(scale=2e-4, size=pk.position.shape),
        pk.radius * rng.uniform(0.8, 1.2, pk.n),
    )
    bc = solid.BondClass(1e7, ks_ratio * 1e7, kr_ratio * 1e7)
    model = solid.LatticeModel.from_packing(
        pk, bc, 2500.0, 0.01, gap_tolerance=0.3, rotation=rotation
    )
    if n_fixed:
        model.hold(np.arange(n_fixed), "all")
    k = solid.assemble_stiffness(model.particles, model.bonds, model.classes, rotation).toarray()
    m = solid.mass_vector(model.particles, rotation)
    free = ~solid.linear.held_dofs(model.particles, rotation)
    a = k[np.ix_(free, free)] / np.sqrt(np.outer(m[free], m[free]))
    lam = np.linalg.eigvalsh(a).max()
    bound = solid.linear.gershgorin_bound(
        model.particles, model.bonds, model.classes.kn, model.classes.ks, model.classes.kr, rotation
    )
    assert bound >= lam * (1 - 1e-12)
    assert model.stable_time_step() <= 2 / np.sqrt(lam) * (1 + 1e-12)


def test_unstable_step_is_refused_with_the_limit_in_the_message():
    model, _ = _lattice_model(0)
    limit = model.stable_time_step()
    with pytest.raises(solid.UnstableTimeStep, match=f"{limit:.6g}"):
        model.set_time_step(1.01 * limit)
    with pytest.raises(solid.UnstableTimeStep):
        solid.LatticeModel(model.particles, model.bonds, model.classes, time_step=2 * limit)


def test_divergence_names_step_particle_and_quantity():
    model, _ = _lattice_model(1, viscous=False)
    model.set_time_step(3.0 * model.stable_time_step(), allow_unstable=True)  # on purpose
    model.particles.velocity[5] = [1e-3, 0.0]
    with pytest.raises(solid.SimulationDiverged) as err:
        model.step(20_000)
    assert err.value.step is not None
    assert 0 <= err.value.particle < model.particles.n
    assert err.value.quantity in ("position", "velocity", "spin")
    assert "particle" in str(err.value)


def test_bad_parameters_name_the_parameter_and_range():
    with pytest.raises(ValueError, match=r"normal_stiffness must be in \(0"):
        solid.BondClass(-1.0, 1.0)
    with pytest.raises(ValueError, match=r"moment_factor must be in \[0, 1\]"):
        solid.BondClass(1.0, 1.0, moment_factor=1.5)
    with pytest.raises(ValueError, match=r"friction_angle must be in \[0, 90\)"):
        solid.BondClass(1.0, 1.0, friction_angle=90.0)
    model, _ = _lattice_model(0)
    with pytest.raises(ValueError, match="local_damping"):
        solid.LatticeModel(model.particles, model.bonds, model.classes, local_damping=1.0)
    with pytest.raises(ValueError, match="gravity must be two finite numbers"):
        solid.LatticeModel(model.particles, model.bonds, model.classes, gravity=(0.0, np.nan))
    with pytest.raises(ValueError, match="wall velocity must be two finite numbers"):
        solid.Wall((0.0, 0.0), (1.0, 0.0), velocity=(np.inf, 0.0))
    with pytest.raises(ValueError, match="remove_at must be >= 0"):
        solid.Wall((0.0, 0.0), (1.0, 0.0), remove_at=-1.0)
