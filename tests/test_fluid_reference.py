import numpy as np

from particle_lattice.fluid.reference import p1_mass, p1_stiffness, rt0_steady
from particle_lattice.geometry import delaunay_mesh, triangular_lattice


def _mesh():
    rng = np.random.default_rng(4)
    pk = triangular_lattice(10, 9, 0.05)
    return delaunay_mesh(pk.position + rng.uniform(-0.01, 0.01, pk.position.shape))


def test_rt0_reproduces_a_linear_pressure_field():
    mesh = _mesh()
    k = 2.5e-3
    g = np.array([3.0, -1.5])

    def field(x, y):
        return 7.0 + g[0] * x + g[1] * y

    p, flux = rt0_steady(mesh, k, field)
    c = mesh.triangle_centroids
    np.testing.assert_allclose(p, field(c[:, 0], c[:, 1]), rtol=0, atol=1e-10)
    np.testing.assert_allclose(flux, np.broadcast_to(-k * g, flux.shape), rtol=1e-9)


def test_lumped_mass_is_one_third_volume_and_consistent_mass_sums_to_it():
    mesh = _mesh()
    m = p1_mass(mesh, 0.2 / 2e9, thickness=0.5)
    lumped = p1_mass(mesh, 0.2 / 2e9, thickness=0.5, lumped=True)
    want = 0.5 * 0.2 / 2e9 * mesh.nodal_areas
    np.testing.assert_allclose(lumped.diagonal(), want, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(m.sum(axis=1)).ravel(), want, rtol=1e-12)
    stiff = p1_stiffness(mesh, 1.0)
    assert abs(stiff - stiff.T).max() < 1e-14 * abs(stiff).max()
