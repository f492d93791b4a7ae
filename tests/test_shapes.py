"""Test shapes and functions: the icosphere's topology, the samplers' densities, and the
analytic gradients, Hessians and Laplace-Beltrami values against finite differences and
closed forms."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from eigengrad import shapes

# -- icosphere -------------------------------------------------------------------------------

@pytest.mark.parametrize("s", [0, 1, 2, 3, 4])
def test_icosphere_is_a_closed_outward_triangulated_unit_sphere(s):
    v, f = shapes.icosphere(s)
    assert v.shape == (10 * 4**s + 2, 3) and f.shape == (20 * 4**s, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-14)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed 2-manifold
    assert len(v) - len(unique) + len(f) == 2  # Euler characteristic of the sphere
    # Directed edges appear once each: consistent orientation; outward normals.
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(np.einsum("ij,ij->i", normal, v[f].mean(axis=1)) > 0)
    assert len(np.unique(np.round(v, 12), axis=0)) == len(v)  # no duplicated vertices


def test_icosphere_area_approaches_the_sphere(icosphere):
    v, f = icosphere
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    assert 0.99 * 4 * np.pi < area < 4 * np.pi


# -- samplers --------------------------------------------------------------------------------

@pytest.mark.parametrize("sampler", ["polar", "patches", "waves", "uniform"])
@pytest.mark.parametrize("spacing", ["random", "blue", "cvt"])
def test_sample_sphere_shape_norm_and_seed(sampler, spacing):
    p = shapes.sample_sphere(500, sampler, seed=4, spacing=spacing)
    assert p.shape == (500, 3) and p.dtype == np.float64
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_array_equal(p, shapes.sample_sphere(500, sampler, seed=4, spacing=spacing))
    assert not np.allclose(p, shapes.sample_sphere(500, sampler, seed=5, spacing=spacing))


def polar_cap_fraction(contrast, z0=0.8):
    """Exact share of the 'polar' density in the cap z > z0 (area element 2 pi dz)."""
    def integral(a, b):  # of 1 + (c - 1) ((1 + z) / 2)^2 over [a, b]
        return (b - a) + (contrast - 1) * ((1 + b) ** 3 - (1 + a) ** 3) / 12.0
    return integral(z0, 1.0) / integral(-1.0, 1.0)


@pytest.mark.parametrize("contrast", [1.0, 3.0, 5.0])
def test_random_polar_sampling_follows_its_density(contrast):
    """Independent samples: the count in each polar cap is binomial with the exact share."""
    n = 6000
    p = shapes.sample_sphere(n, "polar", seed=11, spacing="random", contrast=contrast)
    for share, count in ((polar_cap_fraction(contrast), (p[:, 2] > 0.8).sum()),
                         (1 - polar_cap_fraction(contrast, -0.8), (p[:, 2] < -0.8).sum())):
        sd = np.sqrt(n * share * (1 - share))
        assert abs(count - n * share) < 4 * sd, (contrast, count, n * share)


@pytest.mark.parametrize("spacing", ["blue", "cvt"])
def test_spaced_samplings_keep_the_density_without_near_coincidences(spacing):
    """Measured on 3000 polar points (contrast 3): north/south cap ratio 2.63 (blue), 2.61 (cvt)
    against the density's 2.79; nearest-neighbour distance at least 0.63 of the median,
    against 0.044 for independent samples."""
    p = shapes.sample_sphere(3000, "polar", seed=1, spacing=spacing)
    north, south = (p[:, 2] > 0.8).sum(), (p[:, 2] < -0.8).sum()
    expected = polar_cap_fraction(3.0) / (1 - polar_cap_fraction(3.0, -0.8))
    assert 0.85 * expected < north / south < 1.1 * expected
    d = cKDTree(p).query(p, k=2)[0][:, 1]
    assert d.min() > 0.5 * np.median(d)


def test_held_out_samplers_are_non_uniform():
    for sampler in ("patches", "waves"):
        p = shapes.sample_sphere(3000, sampler, seed=2, spacing="random", contrast=5.0)
        d = cKDTree(p).query(p, k=11)[0][:, 1:].mean(axis=1)
        # Local spacing ~ density^(-1/2): a 1:5 density gives spacings apart by about sqrt(5).
        assert np.percentile(d, 95) / np.percentile(d, 5) > 1.6


def test_sample_sphere_bad_arguments():
    with pytest.raises(ValueError, match="sampler must be 'uniform' or one of .*got 'stripes'"):
        shapes.sample_sphere(100, "stripes")
    with pytest.raises(ValueError, match="spacing must be 'cvt', 'blue' or 'random', got 'poisson'"):
        shapes.sample_sphere(100, "polar", spacing="poisson")
    with pytest.raises(ValueError, match="contrast must be >= 1, got 0.5"):
        shapes.sample_sphere(100, "polar", contrast=0.5)


@pytest.mark.parametrize("call", [lambda: shapes.sample_sphere(0), lambda: shapes.sample_sphere(-5),
                                  lambda: shapes.sample_sphere(10.5), lambda: shapes.icosphere(-1)])
def test_counts_that_are_not_positive_integers(call):
    with pytest.raises(ValueError, match=r"\b(n|subdivisions)\b"):
        call()


# -- functions -------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def random_points():
    return np.random.default_rng(9).uniform(-1.0, 1.0, size=(50, 3))


@pytest.mark.parametrize("name", sorted(shapes.FUNCTIONS))
def test_gradient_and_hessian_against_finite_differences(random_points, name):
    fn = shapes.FUNCTIONS[name]
    p, eps = random_points, 1e-6
    fd_grad = np.stack([(fn.value(p + eps * e) - fn.value(p - eps * e)) / (2 * eps) for e in np.eye(3)], axis=1)
    np.testing.assert_allclose(fn.gradient(p), fd_grad, rtol=1e-7, atol=1e-7 * np.abs(fd_grad).max())
    fd_hess = np.stack([(fn.gradient(p + eps * e) - fn.gradient(p - eps * e)) / (2 * eps) for e in np.eye(3)], axis=2)
    H = fn.hessian(p)
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=0)
    np.testing.assert_allclose(H, fd_hess, rtol=1e-6, atol=1e-6 * max(np.abs(fd_hess).max(), 1.0))
    assert fn.name == name


def test_paper_functions_closed_forms(random_points):
    x, y, z = random_points.T
    np.testing.assert_allclose(shapes.FUNCTIONS["f2"].value(random_points), (np.sin(2 * x) + 2) * (2 - np.cos(2 * y)))
    np.testing.assert_allclose(shapes.FUNCTIONS["f3"].value(random_points),
                               (np.sin(5 * x) + 5) * (y**3 + 5) * np.exp(z))


def tangent_directions(p):
    """Two unit tangent vectors at each point of the unit sphere."""
    a = np.cross(p, [0.3, 0.5, 0.81])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.cross(p, a)


def great_circle_derivative(value, p, t, eps=1e-6):
    return (value(np.cos(eps) * p + np.sin(eps) * t) - value(np.cos(eps) * p - np.sin(eps) * t)) / (2 * eps)


@pytest.fixture(scope="module")
def sphere_points():
    p = np.random.default_rng(10).normal(size=(60, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


@pytest.mark.parametrize("name", sorted(shapes.FUNCTIONS))
def test_surface_gradient_is_the_derivative_along_the_sphere(sphere_points, name):
    fn, p = shapes.FUNCTIONS[name], sphere_points
    g = shapes.surface_gradient(fn, p)
    assert np.abs(np.einsum("ij,ij->i", g, p)).max() <= 1e-13 * np.abs(g).max()
    for t in tangent_directions(p):
        np.testing.assert_allclose(np.einsum("ij,ij->i", g, t), great_circle_derivative(fn.value, p, t),
                                   rtol=1e-6, atol=1e-7 * np.abs(g).max())
    np.testing.assert_allclose(shapes.surface_gradient(fn, p, normals=p), g, atol=1e-15)


def test_surface_gradient_with_given_normals():
    fn = shapes.FUNCTIONS["xyz"]
    p = np.random.default_rng(1).normal(size=(20, 3))
    n = np.tile([0.0, 0.0, 1.0], (20, 1))  # the plane z = const
    g = shapes.surface_gradient(fn, p, normals=n)
    np.testing.assert_allclose(g, np.c_[p[:, 1] * p[:, 2], p[:, 0] * p[:, 2], 0 * p[:, 0]], atol=1e-15)


@pytest.mark.parametrize("name, closed_form", [
    ("x", lambda p: -2 * p[:, 0]),  # degree-1 harmonic
    ("xyz", lambda p: -12 * p[:, 0] * p[:, 1] * p[:, 2]),  # degree-3 harmonic
    ("x^2", lambda p: 2 - 6 * p[:, 0] ** 2),
    ("e^x", lambda p: np.exp(p[:, 0]) * (1 - p[:, 0] ** 2 - 2 * p[:, 0])),
])
def test_sphere_laplacian_closed_forms(sphere_points, name, closed_form):
    np.testing.assert_allclose(shapes.sphere_laplacian(shapes.FUNCTIONS[name], sphere_points),
                               closed_form(sphere_points), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["f2", "f3"])
def test_sphere_laplacian_in_spherical_coordinates(sphere_points, name):
    """Laplace-Beltrami as (1/sin t) d_t(sin t d_t f) + (1/sin^2 t) d_pp f, by finite differences."""
    fn = shapes.FUNCTIONS[name]
    p = sphere_points[np.abs(sphere_points[:, 2]) < 0.9]
    theta, phi = np.arccos(p[:, 2]), np.arctan2(p[:, 1], p[:, 0])

    def f(t, q):
        return fn.value(np.c_[np.sin(t) * np.cos(q), np.sin(t) * np.sin(q), np.cos(t)])

    e = 1e-4
    term_t = (np.sin(theta + e / 2) * (f(theta + e, phi) - f(theta, phi))
              - np.sin(theta - e / 2) * (f(theta, phi) - f(theta - e, phi))) / (e * e * np.sin(theta))
    term_p = (f(theta, phi + e) - 2 * f(theta, phi) + f(theta, phi - e)) / (e * e * np.sin(theta) ** 2)
    expected = term_t + term_p
    np.testing.assert_allclose(shapes.sphere_laplacian(fn, p), expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())


def test_figure7_function_and_gradient(sphere_points):
    p = sphere_points
    f, g = shapes.spherical_function_fig7(p)
    theta, phi = np.arccos(p[:, 2]), np.arctan2(p[:, 1], p[:, 0])
    np.testing.assert_allclose(f, np.sin(theta) * np.sin(6 * theta) * np.sin(2 * phi), atol=1e-14)
    assert np.abs(np.einsum("ij,ij->i", g, p)).max() <= 1e-13 * np.abs(g).max()

    def value(q):
        return shapes.spherical_function_fig7(q / np.linalg.norm(q, axis=1, keepdims=True))[0]

    for t in tangent_directions(p):
        np.testing.assert_allclose(np.einsum("ij,ij->i", g, t), great_circle_derivative(value, p, t),
                                   rtol=1e-6, atol=1e-7 * np.abs(g).max())


def density_radius(p, contrast):
    """The polar density's local radius density^(-1/2) at p."""
    return 1.0 / np.sqrt(1.0 + (contrast - 1.0) * ((1.0 + p[:, 2]) / 2.0) ** 2)


@pytest.mark.parametrize("contrast", [5.0, 10.0])
def test_blue_spacing_is_a_variable_radius_poisson_disk_sampling(contrast):
    """An (eps, delta)-sampling relative to the local radius r = density^(-1/2): no two points
    closer than delta r, no empty disk wider than eps r. Measured on 4000 points (delta over the
    median nearest-neighbour distance, eps over it): 0.82 / 1.9 (contrast 5), 0.81 / 1.7
    (contrast 10); independent samples: 0.015 / 3.9 and 0.016 / 4.1."""
    p = shapes.sample_sphere(4000, "polar", seed=3, spacing="blue", contrast=contrast)
    tree = cKDTree(p)
    nn = tree.query(p, k=2)[0][:, 1] / density_radius(p, contrast)
    scale = np.median(nn)
    assert nn.min() > 0.7 * scale
    probes = np.random.default_rng(0).normal(size=(100000, 3))
    probes /= np.linalg.norm(probes, axis=1, keepdims=True)
    empty = tree.query(probes)[0] / density_radius(probes, contrast)
    assert empty.max() < 2.5 * scale
    # And the density is kept: the cap counts follow it.
    north, south = (p[:, 2] > 0.8).sum(), (p[:, 2] < -0.8).sum()
    expected = polar_cap_fraction(contrast) / (1 - polar_cap_fraction(contrast, -0.8))
    assert 0.8 * expected < north / south < 1.2 * expected


def test_torus_is_closed_genus_one_and_wound_outwards():
    v, f, n = shapes.torus(major=2.0, minor=0.5, around=24, tube=10)
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    assert len(v) - len(edges) + len(f) == 0
    # The exact normal is the unit offset from the centre circle.
    centre = 2.0 * np.c_[v[:, :2] / np.linalg.norm(v[:, :2], axis=1, keepdims=True), np.zeros(len(v))]
    np.testing.assert_allclose(n, (v - centre) / 0.5, atol=1e-12)
    face_normal = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(np.einsum("ij,ij->i", face_normal, n[f].mean(axis=1)) > 0)
    with pytest.raises(ValueError, match="minor < major"):
        shapes.torus(major=1.0, minor=1.0)


def test_mesh_surface_samples_lie_on_their_faces_area_uniformly():
    # Two triangles of areas 1 and 3 in the plane z = 0.
    v = np.array([[0.0, 0, 0], [2, 0, 0], [0, 1, 0], [4, 0, 0], [2, 3, 0]])
    f = np.array([[0, 1, 2], [1, 3, 4]])
    p, tri, bary = shapes.sample_mesh_surface(v, f, 20000, seed=5)
    assert bary.min() >= 0.0 and np.allclose(bary.sum(axis=1), 1.0)
    np.testing.assert_allclose(p, np.einsum("ni,nid->nd", bary, v[f[tri]]), atol=1e-15)
    share = np.mean(tri == 1)
    assert abs(share - 0.75) <= 4 * np.sqrt(0.75 * 0.25 / 20000)  # binomial, four sd
    # Uniform within a face: the samples' mean is the centroid (four standard errors).
    on = p[tri == 1]
    assert np.abs(on.mean(axis=0) - v[f[1]].mean(axis=0)).max() <= 4 * on.std(axis=0).max() / np.sqrt(len(on))
    again = shapes.sample_mesh_surface(v, f, 20000, seed=np.random.default_rng(5))[0]
    np.testing.assert_array_equal(again, p)


def test_mesh_surface_sampling_refuses_bad_input():
    v, f = shapes.icosphere(1)
    for n in (0, 2.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            shapes.sample_mesh_surface(v, f, n)
    with pytest.raises(ValueError, match="no area"):
        shapes.sample_mesh_surface([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]], [[0, 1, 2]], 10)  # a line
