"""The paper's baselines: quadratic fit, piecewise-linear mesh gradient, Laplace smoothing and
the smoothness measure, against exact gradients and hand-computed cases."""

import numpy as np
import pytest
from scipy.spatial import Delaunay, cKDTree
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import shapes
from eigengrad.reproduce import gradient_errors

ROTATION = Rotation.from_euler("zxz", [0.4, 1.1, -0.8]).as_matrix()
ORIGIN = np.array([1.0, -2.0, 0.5])


@pytest.fixture(scope="module")
def tilted_plane():
    """Random points of a square placed on a tilted plane: (points, uv, Delaunay triangles)."""
    uv = np.random.default_rng(2).uniform(-1.0, 1.0, size=(400, 2))
    points = np.c_[uv, np.zeros(len(uv))] @ ROTATION.T + ORIGIN
    return points, uv, Delaunay(uv).simplices


def in_space(g_uv):
    """Plane-coordinate vectors (n, 2) as 3-D vectors on the tilted plane."""
    return np.c_[g_uv, np.zeros(len(g_uv))] @ ROTATION.T


# -- quadratic fit ---------------------------------------------------------------------------

def test_fit_gradient_of_linear_and_quadratic_functions_on_a_plane(tilted_plane):
    """A quadratic fit reproduces quadratics: exact up to the fit's ridge term (measured 2e-9
    relative)."""
    points, uv, _ = tilted_plane
    u, v = uv.T
    cases = [(0.7 * u - 1.3 * v + 2.0, np.c_[0.7 + 0 * u, -1.3 + 0 * u]),
             (u * u + u * v - 3 * v * v, np.c_[2 * u + v, u - 6 * v])]
    for f, g_uv in cases:
        g = eg.fit_gradient(points, f)
        truth = in_space(g_uv)
        assert np.abs(g - truth).max() <= 1e-8 * np.abs(truth).max()


# Measured on the 2562-vertex icosphere (magnitude %, median angle deg): fit x 0.00051 / 0.0050,
# f2 1.10 / 0.259; mesh_gradient x 0.134 / 0.110, f2 0.553 / 0.233.
@pytest.mark.parametrize("which, fname, bound", [
    ("fit", "x", (0.0006, 0.0055)), ("fit", "f2", (1.15, 0.27)),
    ("mesh", "x", (0.14, 0.115)), ("mesh", "f2", (0.58, 0.245)),
])
def test_baselines_on_the_sphere(icosphere, which, fname, bound):
    v, f = icosphere
    fn = shapes.FUNCTIONS[fname]
    g = eg.fit_gradient(v, fn.value(v)) if which == "fit" else eg.mesh_gradient(v, f, fn.value(v))
    e = gradient_errors(g, shapes.surface_gradient(fn, v))
    assert e["magnitude"] <= bound[0] and e["median_angle"] <= bound[1], e


def test_fit_gradient_batch_equals_loop_and_k(icosphere):
    v = icosphere[0]
    F = np.c_[shapes.FUNCTIONS["f2"].value(v), v[:, 1] ** 3, np.exp(v[:, 2])]
    for k in (15, 8):
        batch = eg.fit_gradient(v, F, k=k)
        assert batch.shape == (2562, 3, 3)
        loop = np.stack([eg.fit_gradient(v, F[:, j], k=k) for j in range(3)], axis=1)
        np.testing.assert_allclose(batch, loop, rtol=0, atol=1e-12 * np.abs(loop).max())


@pytest.mark.parametrize("which", ["fit", "mesh"])
def test_baselines_rigid_motions_and_units(which):
    p = shapes.sample_sphere(500, "waves", seed=1, spacing="blue") * [1.0, 0.7, 0.8]
    from scipy.spatial import ConvexHull

    faces = ConvexHull(p / np.array([1.0, 0.7, 0.8])).simplices
    f = np.sin(3 * p[:, 0]) * p[:, 1]

    def grad(q):
        return eg.fit_gradient(q, f) if which == "fit" else eg.mesh_gradient(q, faces, f)

    ref = grad(p)
    tol = 1e-10 * np.abs(ref).max()
    np.testing.assert_allclose(grad(p @ ROTATION.T + [5.0, 1.0, -2.0]), ref @ ROTATION.T, rtol=0, atol=tol)
    for s in (1e3, 1e-3):
        np.testing.assert_allclose(grad(p * s) * s, ref, rtol=0, atol=tol)


# -- piecewise-linear gradient ---------------------------------------------------------------

def test_mesh_gradient_of_a_linear_function_is_exact(tilted_plane):
    points, uv, tri = tilted_plane
    a = np.array([0.3, -2.0, 1.7])  # ambient gradient; its in-plane part is the surface gradient
    f = points @ a + 4.0
    normal = ROTATION[:, 2]
    truth = a - (a @ normal) * normal
    g = eg.mesh_gradient(points, tri, f)
    np.testing.assert_allclose(g, np.broadcast_to(truth, g.shape), rtol=0, atol=1e-10)


def test_mesh_gradient_of_one_triangle():
    v = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0]], float)
    g = eg.mesh_gradient(v, [[0, 1, 2]], [1.0, 5.0, 7.0])
    np.testing.assert_allclose(g, [[2.0, 2.0, 0.0]] * 3, atol=1e-14)
    # Orientation of the triangle does not matter.
    np.testing.assert_allclose(eg.mesh_gradient(v, [[0, 2, 1]], [1.0, 5.0, 7.0]), g, atol=1e-14)


def test_mesh_gradient_averages_with_area_weights():
    # Triangle A (area 1/2) has gradient (1, 0); triangle B (area 1) has (-2, 0).
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-2, 0, 0]], float)
    faces = [[0, 1, 2], [0, 2, 3]]
    f = [0.0, 1.0, 0.0, 4.0]
    g = eg.mesh_gradient(v, faces, f)
    shared = (0.5 * 1.0 + 1.0 * -2.0) / 1.5  # vertices 0 and 2 belong to both
    expected = [[shared, 0, 0], [1, 0, 0], [shared, 0, 0], [-2, 0, 0]]
    np.testing.assert_allclose(g, expected, atol=1e-14)


def test_mesh_gradient_batch_equals_loop(icosphere):
    v, f = icosphere
    F = np.c_[v[:, 0] ** 2, shapes.FUNCTIONS["f3"].value(v)]
    batch = eg.mesh_gradient(v, f, F)
    assert batch.shape == (2562, 2, 3)
    loop = np.stack([eg.mesh_gradient(v, f, F[:, j]) for j in range(2)], axis=1)
    np.testing.assert_allclose(batch, loop, rtol=0, atol=1e-12 * np.abs(loop).max())


def test_mesh_gradient_vertex_in_no_triangle():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]], float)
    with pytest.raises(ValueError, match=r"1 vertices belong to no triangle \(first: \[3\]\)"):
        eg.mesh_gradient(v, [[0, 1, 2]], [0.0, 1.0, 2.0, 3.0])


# -- Laplace smoothing -----------------------------------------------------------------------

def test_laplace_smoothing_one_step_is_the_umbrella_operator(small_icosphere):
    v = small_icosphere[0]
    f = np.random.default_rng(3).standard_normal(len(v))
    _, idx = cKDTree(v).query(v, k=11)
    expected = f + 0.5 * (f[idx[:, 1:]].mean(axis=1) - f)
    np.testing.assert_allclose(eg.laplace_smoothing(v, f, iterations=1, k=10, step=0.5), expected, atol=1e-14)
    np.testing.assert_array_equal(eg.laplace_smoothing(v, f, iterations=0), f)


def test_laplace_smoothing_keeps_constants_and_removes_noise(small_icosphere):
    v = small_icosphere[0]
    np.testing.assert_allclose(eg.laplace_smoothing(v, np.full(len(v), 3.0)), 3.0, rtol=1e-14)
    noise = np.random.default_rng(4).standard_normal(len(v))
    # Smoothing is linear: the noise part of x + noise is the smoothed noise, much reduced.
    smoothed = eg.laplace_smoothing(v, v[:, 0] + noise, iterations=15)
    noise_part = smoothed - eg.laplace_smoothing(v, v[:, 0], iterations=15)
    np.testing.assert_allclose(noise_part, eg.laplace_smoothing(v, noise, iterations=15), atol=1e-12)
    assert np.std(noise_part) < 0.3 * np.std(noise)
    pts = eg.laplace_smoothing(v, v, iterations=3)
    assert pts.shape == v.shape
    F = np.c_[noise, v[:, 1]]
    np.testing.assert_allclose(eg.laplace_smoothing(v, F), np.c_[eg.laplace_smoothing(v, noise),
                                                                  eg.laplace_smoothing(v, v[:, 1])], atol=1e-14)


# -- smoothness ------------------------------------------------------------------------------

def test_smoothness_of_simple_fields(small_icosphere):
    v = small_icosphere[0]
    const = np.tile([0.0, 2.0, 0.0], (len(v), 1))
    assert eg.smoothness(v, const) == pytest.approx(1.0, abs=1e-14)
    assert eg.smoothness(v, const, normalize=False) == pytest.approx(4.0, rel=1e-14)
    assert eg.smoothness(v, -const) == pytest.approx(1.0, abs=1e-14)
    assert eg.smoothness(v, np.zeros_like(v)) == 0.0
    random = np.random.default_rng(5).standard_normal(v.shape)
    assert abs(eg.smoothness(v, random)) < 0.05
    g = shapes.surface_gradient(shapes.FUNCTIONS["x"], v)
    assert eg.smoothness(v, g) == pytest.approx(eg.smoothness(v, 7.0 * g), rel=1e-12)
    assert eg.smoothness(v, g) > eg.smoothness(v, g + 0.5 * random)


def test_smoothness_is_the_mean_neighbour_dot_product(small_icosphere):
    v = small_icosphere[0]
    vec = np.random.default_rng(6).standard_normal(v.shape)
    unit = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    _, idx = cKDTree(v).query(v, k=16)
    expected = np.mean([unit[i] @ unit[j] for i in range(len(v)) for j in idx[i, 1:]])
    assert eg.smoothness(v, vec) == pytest.approx(expected, rel=1e-12)
