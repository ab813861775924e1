"""Exchanges between solid and fluid: pore volume, permeability, pressure forces, stiffness."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from particle_lattice import geometry
from particle_lattice.coupling import exchange as ex

T = 0.01  # thickness [m]
R = 0.005  # lattice disk radius [m]


def lattice_mesh(nx=12, ny=10, r=R):
    pk = geometry.triangular_lattice(nx, ny, r)
    return pk, geometry.delaunay_mesh(pk)


def random_mesh(seed, n=40):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 1.0, size=(n, 2))
    mesh = geometry.delaunay_mesh(pts, max_side_factor=None)
    return rng, mesh


def test_triangular_lattice_porosity_is_the_void_fraction_of_touching_disks():
    pk, mesh = lattice_mesh()
    vs = ex.solid_volume(mesh, pk.radius, T)
    phi = ex.porosity(mesh, vs, T)
    expected = 1.0 - np.pi / (2.0 * np.sqrt(3.0))  # every triangle: three 60-degree sectors
    inside = mesh.node_in_mesh
    assert np.allclose(phi[inside], expected, rtol=0, atol=1e-12)
    # the pore volumes add up to the mesh area minus the disk sectors
    vp = ex.pore_volume(mesh, vs, T)
    assert vp.sum() == pytest.approx(T * mesh.triangle_areas.sum() * expected, rel=1e-12)


def test_pore_volume_refuses_a_collapsed_cell_naming_the_node():
    pk, mesh = lattice_mesh(6, 6)
    vs = ex.solid_volume(mesh, pk.radius, T)
    x = mesh.points.copy()
    centre = 14
    nbrs = np.unique(mesh.triangles[np.any(mesh.triangles == centre, axis=1)])
    x[nbrs] += 0.1 * (x[centre] - x[nbrs])  # squeeze the 1-ring by 10 % onto the centre
    moved = mesh.moved(x)
    with pytest.raises(ValueError, match=rf"porosity of node {centre} is -0\.1\d+, outside"):
        ex.pore_volume(moved, vs, T)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), angle=st.floats(-3.0, 3.0), shift=st.floats(-5.0, 5.0))
def test_rigid_motion_changes_no_pore_volume_and_rotates_the_forces(seed, angle, shift):
    rng, mesh = random_mesh(seed)
    radius = np.full(mesh.n_nodes, 1e-3)  # small against the random cells
    vs = ex.solid_volume(mesh, radius, T)
    vp = ex.pore_volume(mesh, vs, T)
    p = rng.uniform(-1e5, 1e6, mesh.n_nodes)
    pb = ex.boundary_face_pressure(mesh, p, ambient=2e4)
    f = ex.pressure_forces(mesh, p, pb, T)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    moved = mesh.moved(mesh.points @ rot.T + shift)
    vs2 = ex.solid_volume(moved, radius, T)
    assert np.allclose(vs2, vs, rtol=1e-12, atol=0)
    assert np.allclose(ex.pore_volume(moved, vs, T), vp, rtol=1e-9, atol=1e-18)
    f2 = ex.pressure_forces(moved, p, ex.boundary_face_pressure(moved, p, ambient=2e4), T)
    scale = np.abs(f).max()
    assert np.allclose(f2, f @ rot.T, rtol=0, atol=1e-9 * scale)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), p0=st.floats(-1e9, 1e9))
def test_uniform_pressure_at_the_boundary_pressure_gives_no_force_on_any_particle(seed, p0):
    _, mesh = random_mesh(seed)
    p = np.full(mesh.n_nodes, p0)
    f = ex.pressure_forces(mesh, p, ex.boundary_face_pressure(mesh, p, ambient=p0), T)
    assert np.abs(f).max() <= 1e-12 * max(abs(p0), 1.0) * T


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), p0=st.floats(1.0, 1e9))
def test_uniform_pressure_against_ambient_pushes_only_the_boundary_and_sums_to_zero(seed, p0):
    _, mesh = random_mesh(seed)
    p = np.full(mesh.n_nodes, p0)
    f = ex.pressure_forces(mesh, p, ex.boundary_face_pressure(mesh, p, ambient=0.0), T)
    interior = np.setdiff1d(np.flatnonzero(mesh.node_in_mesh), mesh.boundary_nodes)
    tol = 1e-12 * p0 * T
    assert np.abs(f[interior]).max() <= tol
    assert np.abs(f.sum(axis=0)).max() <= tol * mesh.n_nodes  # a closed body: no net force
    # every boundary particle is pushed outward: F . (x - centroid) > 0 for a convex hull
    xb = mesh.points[mesh.boundary_nodes] - mesh.points.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", f[mesh.boundary_nodes], xb) > 0)


def test_linear_pressure_gives_minus_cell_area_times_gradient_on_interior_lattice_nodes():
    pk, mesh = lattice_mesh(14, 12)
    grad = np.array([3e6, -1.5e6])  # [Pa/m]
    p = 2e5 + mesh.points @ grad
    f = ex.pressure_forces(mesh, p, ex.boundary_face_pressure(mesh, p), T)
    interior = np.setdiff1d(np.flatnonzero(mesh.node_in_mesh), mesh.boundary_nodes)
    expected = -T * mesh.nodal_areas[interior, None] * grad
    assert np.allclose(f[interior], expected, rtol=1e-10, atol=0)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), a=st.floats(-3, 3), b=st.floats(-3, 3))
def test_pressure_force_is_linear_in_the_pressure(seed, a, b):
    rng, mesh = random_mesh(seed)
    p, q = rng.normal(size=(2, mesh.n_nodes)) * 1e6
    pb, qb = rng.normal(size=(2, mesh.boundary_face_nodes.size)) * 1e6
    lhs = ex.pressure_forces(mesh, a * p + b * q, a * pb + b * qb, T)
    rhs = a * ex.pressure_forces(mesh, p, pb, T) + b * ex.pressure_forces(mesh, q, qb, T)
    assert np.allclose(lhs, rhs, rtol=0, atol=1e-9 * np.abs(rhs).max() + 1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_pressure_force_does_the_work_the_fluid_sees_as_volume_change(seed):
    # F . dx = t sum_a p_a dA_a - t sum_bf p_bf L n . dx (to first order in dx)
    rng, mesh = random_mesh(seed)
    p = rng.uniform(0, 1e6, mesh.n_nodes)
    pb = rng.uniform(0, 1e6, mesh.boundary_face_nodes.size)
    f = ex.pressure_forces(mesh, p, pb, T)
    dx = rng.normal(size=mesh.points.shape)

    def central(h):
        plus = mesh.moved(mesh.points + h * dx).nodal_areas
        minus = mesh.moved(mesh.points - h * dx).nodal_areas
        return T * np.sum(p * (plus - minus) / (2 * h))

    # Richardson on two central differences: truncation O(h^4), and a step large enough that
    # round-off in the differences of areas stays far below the tolerance (h = 1e-7 alone
    # left 1.6e-5 of noise on one random mesh)
    # and no larger than 1 % of the thinnest triangle's height over the largest move, so that
    # no sliver of a random mesh inverts (seed 3816 did at a fixed 2e-5)
    x = mesh.points[mesh.triangles]
    longest = np.max(np.linalg.norm(x - np.roll(x, 1, axis=1), axis=2), axis=1)
    height = np.min(2.0 * mesh.triangle_areas / longest)
    h = min(2e-5, 0.01 * height / np.max(np.abs(dx)))
    dwork_fluid = (4 * central(h / 2) - central(h)) / 3
    owner = mesh.boundary_face_nodes
    ln = mesh.boundary_face_lengths[:, None] * mesh.boundary_face_normals
    dwork_boundary = -T * np.sum(pb * np.einsum("ij,ij->i", ln, dx[owner]))
    work = np.sum(f * dx)
    assert work == pytest.approx(dwork_fluid + dwork_boundary, rel=3e-6, abs=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_renumbering_the_particles_permutes_the_results(seed):
    rng, mesh = random_mesh(seed, n=30)
    perm = rng.permutation(mesh.n_nodes)
    radius = rng.uniform(0.004, 0.006, mesh.n_nodes)
    p = rng.uniform(0, 1e6, mesh.n_nodes)
    mesh2 = geometry.TriangleMesh.from_triangles(
        mesh.points[perm], np.argsort(perm)[mesh.triangles]
    )
    vs = ex.solid_volume(mesh, radius, T)
    vs2 = ex.solid_volume(mesh2, radius[perm], T)
    assert np.allclose(vs2, vs[perm], rtol=1e-13)
    f = ex.pressure_forces(mesh, p, ex.boundary_face_pressure(mesh, p, ambient=1e5), T)
    f2 = ex.pressure_forces(
        mesh2, p[perm], ex.boundary_face_pressure(mesh2, p[perm], ambient=1e5), T
    )
    assert np.allclose(f2, f[perm], rtol=0, atol=1e-9 * np.abs(f).max())


def test_seed_form_is_the_full_form_times_solid_fraction():
    pk, mesh = lattice_mesh(8, 8)
    vs = ex.solid_volume(mesh, pk.radius, T)
    phi = ex.porosity(mesh, vs, T)
    p = 1e6 + 1e7 * mesh.points[:, 1]
    pb = ex.boundary_face_pressure(mesh, p)
    full = ex.pressure_forces(mesh, p, pb, T)
    seed = ex.pressure_forces(mesh, p, pb, T, form="seed", porosity_nodes=phi)
    assert np.allclose(seed, full * (1 - phi)[:, None], rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match="porosity_nodes"):
        ex.pressure_forces(mesh, p, pb, T, form="seed")
    with pytest.raises(ValueError, match="form must be"):
        ex.pressure_forces(mesh, p, pb, T, form="half")


def test_side_permeability_intact_crack_residual_cap_and_joint():
    pk, mesh = lattice_mesh(6, 5)
    law = ex.PermeabilityLaw(1e-18, residual_aperture=1e-5, max_permeability=1e-9)
    x = mesh.points.copy()
    x[mesh.points[:, 1] > 0.02] += [0.0, 2e-4]  # open a horizontal crack by 0.2 mm
    moved = mesh.moved(x)
    w = ex.side_apertures(moved, pk.radius)
    open_sides = w > 1e-9
    k = ex.side_permeability(law, moved, pk.radius, open_sides=open_sides)
    assert np.all(k[~open_sides] == 1e-18)
    crack = open_sides & (w > 1e-5)
    assert np.allclose(k[crack], np.minimum(w[crack] ** 2 / 12.0, 1e-9), rtol=1e-14)
    # an open side whose disks touch conducts at the residual aperture
    touching = np.zeros(mesh.n_sides, dtype=bool)
    touching[0] = True
    k0 = ex.side_permeability(law, mesh, pk.radius, open_sides=touching)
    assert k0[0] == pytest.approx(1e-10 / 12.0, rel=1e-6)
    # the cap
    tight = ex.PermeabilityLaw(1e-18, max_permeability=1e-12)
    kc = ex.side_permeability(tight, moved, pk.radius, open_sides=open_sides)
    assert kc.max() == 1e-12
    # joint sides conduct at their aperture even when closed
    ja = np.full(mesh.n_sides, np.nan)
    ja[5] = 1e-4
    kj = ex.side_permeability(law, mesh, pk.radius, joint_aperture=ja)
    assert kj[5] == pytest.approx(1e-8 / 12.0, rel=1e-6)
    assert np.all(np.delete(kj, 5) == 1e-18)


def test_kozeny_carman_scales_with_porosity():
    pk, mesh = lattice_mesh(6, 5)
    vs = ex.solid_volume(mesh, pk.radius, T)
    phi = ex.porosity(mesh, vs, T)
    phi0 = float(np.nanmean(phi))
    law = ex.PermeabilityLaw(1e-15, kozeny_carman=True, reference_porosity=phi0)
    k = ex.side_permeability(law, mesh, pk.radius, porosity_nodes=phi)
    assert np.allclose(k, 1e-15, rtol=1e-10)
    moved = mesh.moved(mesh.points * 1.01)  # dilate by 2 % in area: porosity rises
    phi2 = ex.porosity(moved, vs, T)
    k2 = ex.side_permeability(law, moved, pk.radius, porosity_nodes=phi2)
    ps = 0.5 * (phi2[mesh.sides[:, 0]] + phi2[mesh.sides[:, 1]])
    expected = 1e-15 * (ps**3 / (1 - ps) ** 2) / (phi0**3 / (1 - phi0) ** 2)
    assert np.allclose(k2, expected, rtol=1e-12)
    assert np.all(k2 > 1e-15)
    with pytest.raises(ValueError, match="reference_porosity"):
        ex.PermeabilityLaw(1e-15, kozeny_carman=True)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"matrix_permeability": -1.0}, "matrix_permeability"),
        ({"matrix_permeability": np.nan}, "matrix_permeability"),
        ({"matrix_permeability": 1e-15, "residual_aperture": 0.0}, "residual_aperture"),
        ({"matrix_permeability": 1e-15, "max_permeability": -1.0}, "max_permeability"),
        (
            {"matrix_permeability": 1e-15, "kozeny_carman": True, "reference_porosity": 1.5},
            "reference_porosity",
        ),
    ],
)
def test_permeability_law_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ex.PermeabilityLaw(**kwargs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_undrained_stiffness_bounds_the_fluid_stiffness(seed):
    # the exact stiffness by finite differences of the undrained pressure force, against the
    # Gershgorin bound of each particle's rows
    rng = np.random.default_rng(seed)
    pk = geometry.triangular_lattice(6, 6, R)
    x0 = pk.position + rng.normal(scale=0.05 * R, size=pk.position.shape)
    mesh = geometry.delaunay_mesh(geometry.Packing(x0, pk.radius))
    radius = 0.7 * pk.radius  # porosity about 0.56: no cell collapses under the noise
    vs = ex.solid_volume(mesh, radius, T)
    vp0 = ex.pore_volume(mesh, vs, T)
    bulk, p0 = 2.2e9, 1e6
    mass = 2700 * np.pi * radius**2 * T

    def force(x):
        m = mesh.moved(x)
        vp = ex.pore_volume(m, vs, T)
        p = p0 + bulk * (vp0 - vp) / vp  # fixed fluid mass, linear liquid
        return ex.pressure_forces(m, p, ex.boundary_face_pressure(m, p), T).ravel()

    n = mesh.n_nodes
    k = np.zeros((2 * n, 2 * n))
    h = 1e-9
    for c in range(2 * n):
        dx = np.zeros(2 * n)
        dx[c] = h
        k[:, c] = -(force(x0 + dx.reshape(n, 2)) - force(x0 - dx.reshape(n, 2))) / (2 * h)
    minv = 1.0 / np.sqrt(np.repeat(mass, 2))
    scaled = minv[:, None] * k * minv[None, :]
    rows = np.abs(scaled).sum(axis=1).reshape(n, 2).max(axis=1)
    bound = ex.undrained_stiffness(mesh, vp0, bulk, np.full(n, p0), mass, T)
    assert np.all(bound >= rows * (1 - 1e-6))
    lam = np.abs(np.linalg.eigvals(0.5 * (scaled + scaled.T))).max()
    assert bound.max() >= lam
    assert bound.max() < 20 * lam  # a bound, not a wild overestimate
    # the spectral estimate of the fluid part alone is sharp (the geometric term is small here)
    vp_lam = ex.undrained_eigenvalue(mesh, vp0, bulk, mass, T)
    assert vp_lam == pytest.approx(lam, rel=0.02)


def test_volume_gradient_matrix_is_the_derivative_of_the_cell_volumes():
    rng, mesh = random_mesh(4, n=25)
    g = ex.volume_gradient_matrix(mesh, T)
    dx = rng.normal(size=mesh.points.shape)
    h = 1e-7
    dv = T * (
        mesh.moved(mesh.points + h * dx).nodal_areas - mesh.moved(mesh.points - h * dx).nodal_areas
    )
    assert np.allclose(g @ dx.ravel(), dv / (2 * h), rtol=1e-6, atol=1e-12)


def test_large_mesh_eigenvalue_uses_lanczos_and_stays_an_upper_bound():
    pk, mesh = lattice_mesh(24, 20)
    vs = ex.solid_volume(mesh, pk.radius, T)
    vp = ex.pore_volume(mesh, vs, T)
    mass = 2700 * np.pi * pk.radius**2 * T
    lam = ex.undrained_eigenvalue(mesh, vp, 2.2e9, mass, T)
    g = ex.volume_gradient_matrix(mesh, T).toarray() / np.sqrt(np.repeat(mass, 2))
    exact = np.linalg.eigvalsh(g.T @ np.diag(2.2e9 / np.where(vp > 0, vp, 1)) @ g).max()
    assert exact * (1 - 1e-10) <= lam <= exact * (1 + 1e-4)
    # a start vector (the previous estimate's, or one of the wrong size) changes only the
    # iteration, never the bound
    _, vec = ex.undrained_eigenpair(mesh, vp, 2.2e9, mass, T)
    rng = np.random.default_rng(0)
    for start in (vec, vec + 0.1 * rng.normal(size=vec.shape), np.ones(7), np.zeros(vec.size)):
        warm, _ = ex.undrained_eigenpair(mesh, vp, 2.2e9, mass, T, start=start)
        # an upper bound up to the round-off of the dense reference itself (1e-12 seen)
        assert exact * (1 - 1e-10) <= warm <= exact * (1 + 1e-4)


def test_warm_started_eigenvalue_finds_a_larger_one_elsewhere_in_the_mesh():
    # a start vector from the previous mesh, localised where the old largest eigenvalue was,
    # must not hide a new, larger one elsewhere (a cell a flip made small): the bound stays
    # above the dense value
    pk, mesh = lattice_mesh(24, 20)
    vs = ex.solid_volume(mesh, pk.radius, T)
    vp = ex.pore_volume(mesh, vs, T)
    mass = 2700 * np.pi * pk.radius**2 * T
    g = ex.volume_gradient_matrix(mesh, T).toarray() / np.sqrt(np.repeat(mass, 2))

    def exact(v):
        return np.linalg.eigvalsh(g.T @ np.diag(2.2e9 / np.where(v > 0, v, 1)) @ g).max()

    interior = np.ones(mesh.n_nodes, dtype=bool)
    interior[mesh.boundary_nodes] = False
    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    a, b = (int(np.argmin(np.where(interior, np.linalg.norm(mesh.points - c, axis=1), np.inf)))
            for c in (lo + 0.2 * (hi - lo), lo + 0.8 * (hi - lo)))  # fmt: skip
    vp_a = vp.copy()
    vp_a[a] *= 0.1  # the old largest eigenvalue: localised at node a
    _, vec = ex.undrained_eigenpair(mesh, vp_a, 2.2e9, mass, T)
    assert abs(vec[b]) < 1e-3 * np.abs(vec).max()
    for shrink in (0.08, 0.04):
        vp_b = vp_a.copy()
        vp_b[b] *= shrink  # a new, larger one at node b, where the start vector is ~0
        assert exact(vp_b) > 1.05 * exact(vp_a)
        warm, _ = ex.undrained_eigenpair(mesh, vp_b, 2.2e9, mass, T, start=vec)
        assert exact(vp_b) * (1 - 1e-10) <= warm <= exact(vp_b) * (1 + 1e-4)


def _reference_pressure_forces(mesh, p, pb, t):
    """Slow numpy reference: t sum_T pbar dA/dx - t sum_bf p L n."""
    g = ex.area_gradients(mesh) * (t * p[mesh.triangles].mean(axis=1))[:, None, None]
    f = np.zeros((mesh.n_nodes, 2))
    np.add.at(f, mesh.triangles.ravel(), g.reshape(-1, 2))
    ln = (t * pb * mesh.boundary_face_lengths)[:, None] * mesh.boundary_face_normals
    np.add.at(f, mesh.boundary_face_nodes, -ln)
    return f


@pytest.mark.parametrize("parallel", [False, True])
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_pressure_force_kernel_matches_the_numpy_reference(parallel, seed):
    from particle_lattice.coupling import _kernels

    rng, mesh = random_mesh(seed, n=60)
    p = rng.normal(size=mesh.n_nodes) * 1e6
    pb = rng.normal(size=mesh.boundary_face_nodes.size) * 1e6
    out = np.empty((mesh.n_nodes, 2))
    bf = (mesh.boundary_face_nodes, mesh.boundary_face_lengths, mesh.boundary_face_normals, pb)
    if parallel:
        _kernels.pressure_forces_parallel(
            mesh.points, mesh.triangles, mesh.node_triangle_indptr, mesh.node_triangle_indices,
            mesh.node_triangle_slots, p, *bf, T, out,
        )  # fmt: skip
    else:
        _kernels.pressure_forces_serial(mesh.points, mesh.triangles, p, *bf, T, out)
    ref = _reference_pressure_forces(mesh, p, pb, T)
    assert np.allclose(out, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_face_pressures_override_prescribed_and_ambient_by_owner_node():
    pk, mesh = lattice_mesh(6, 5)
    p = np.arange(mesh.n_nodes, dtype=float)
    pres = np.zeros(mesh.n_nodes, dtype=bool)
    pres[mesh.boundary_nodes[:3]] = True
    owner = mesh.boundary_nodes[2:5]
    pb = ex.boundary_face_pressure(mesh, p, pres, ambient=-1.0, faces=[(owner, 7e6)])
    nodes = mesh.boundary_face_nodes
    assert np.all(pb[np.isin(nodes, owner)] == 7e6)
    first = np.isin(nodes, mesh.boundary_nodes[:2])
    assert np.all(pb[first] == p[nodes[first]])
    rest = ~np.isin(nodes, mesh.boundary_nodes[:5])
    assert np.all(pb[rest] == -1.0)
    with pytest.raises(ValueError, match="face pressure must be finite"):
        ex.boundary_face_pressure(mesh, p, faces=[(owner, np.inf)])
