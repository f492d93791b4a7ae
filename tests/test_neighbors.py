"""The local fits' building blocks against independent references: nearest neighbours against a
brute-force sort, the batched quadratic fits against dense least squares, the batched Cholesky
against numpy's solver, the ladder's neighbour means in a spatial order against the points' own."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from eigengrad import neighbors, shapes, stencil_scale


@pytest.fixture(scope="module")
def cloud():
    p = shapes.sample_sphere(1500, "uniform", seed=4, spacing="random")
    return p + 0.002 * np.random.default_rng(5).standard_normal(p.shape)


def test_knn_is_the_brute_force_nearest(cloud):
    dist, idx = neighbors.knn(cloud, 12)
    full = np.linalg.norm(cloud[:, None, :] - cloud[None, :, :], axis=2)
    np.fill_diagonal(full, np.inf)
    expected = np.argsort(full, axis=1, kind="stable")[:, :12]
    np.testing.assert_array_equal(idx, expected)
    np.testing.assert_allclose(dist, np.take_along_axis(full, expected, axis=1), rtol=1e-12)
    # A subset of rows gets the same rows of the answer.
    rows = np.array([7, 3, 1499, 0])
    sub_dist, sub_idx = neighbors.knn(cloud, 12, rows=rows)
    np.testing.assert_array_equal(sub_idx, idx[rows])
    np.testing.assert_array_equal(sub_dist, dist[rows])


def test_knn_drops_one_copy_of_a_duplicated_point():
    p = np.random.default_rng(0).normal(size=(40, 3))
    p = np.vstack([p, p[:3]])  # points 40, 41, 42 repeat 0, 1, 2
    dist, idx = neighbors.knn(p, 5, cKDTree(p))
    assert (idx != np.arange(43)[:, None]).all()
    for a, b in ((0, 40), (1, 41), (2, 42)):
        assert b in idx[a] and a in idx[b]
        assert dist[a, 0] == 0.0 and dist[b, 0] == 0.0


def test_quadratic_fit_weights_are_the_dense_least_squares():
    rng = np.random.default_rng(1)
    n, k = 50, 14
    uv = rng.normal(size=(n, k, 2)) * rng.uniform(0.1, 3.0, size=(n, 1, 1))
    weights, scale = neighbors.quadratic_fit_weights(*neighbors.batch_last(uv), range(6))
    values = rng.normal(size=(n, k + 1))  # at the point, then its neighbours
    for i in range(n):
        u, v = np.r_[0.0, uv[i, :, 0]] / scale[i], np.r_[0.0, uv[i, :, 1]] / scale[i]
        design = np.stack([np.ones(k + 1), u, v, u * u, u * v, v * v], axis=1)
        reference = np.linalg.lstsq(design, values[i], rcond=None)[0]
        np.testing.assert_allclose(weights[i] @ values[i], reference, rtol=1e-8, atol=1e-8 * np.abs(reference).max())
    # The gradient weights are the linear coefficients in the offsets' own units.
    grad = neighbors.quadratic_gradient_weights(uv)
    np.testing.assert_allclose(grad, weights[:, 1:3] / scale[:, None, None], rtol=1e-12)


def test_quadratic_fit_weights_reproduce_a_quadratic_exactly():
    rng = np.random.default_rng(2)
    u, v = rng.normal(size=(2, 9, 30))  # 9 neighbours of 30 points
    weights, scale = neighbors.quadratic_fit_weights(u, v, (0, 1, 2, 3, 4, 5))
    coef = np.array([0.5, -2.0, 1.5, 3.0, -1.0, 0.25])
    su, sv = np.vstack([np.zeros((1, 30)), u]) / scale, np.vstack([np.zeros((1, 30)), v]) / scale
    f = (coef[0] + coef[1] * su + coef[2] * sv + coef[3] * su ** 2 + coef[4] * su * sv + coef[5] * sv ** 2).T
    np.testing.assert_allclose(np.einsum("nck,nk->nc", weights, f), np.broadcast_to(coef, (30, 6)), atol=1e-9)


def test_batched_spd_solve_matches_numpy_and_falls_back_where_not_definite():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(20, 6, 6))
    matrices = np.matmul(a, np.swapaxes(a, 1, 2)) + 0.1 * np.eye(6)
    matrices[4] = np.diag([1.0, -2.0, 3.0, 1.0, 1.0, 1.0])  # symmetric, invertible, indefinite
    rhs = rng.normal(size=(20, 6, 3))
    x = neighbors.batched_spd_solve(np.moveaxis(matrices, 0, -1), np.moveaxis(rhs, 0, -1))
    np.testing.assert_allclose(np.moveaxis(x, -1, 0), np.linalg.solve(matrices, rhs), rtol=1e-9, atol=1e-12)
    assert np.isfinite(x).all()


def test_tangent_offsets_are_the_projected_offsets(cloud):
    idx = neighbors.knn(cloud, 8)[1]
    frames = neighbors.tangent_frames(cloud, idx)
    rows = np.arange(100, 400)
    u, v, w = neighbors.tangent_offsets(cloud, frames, idx, rows, dims=3)
    local = neighbors.project_to_frames(cloud[idx[rows]] - cloud[rows][:, None, :], frames[rows], dims=3)
    for c, got in enumerate((u, v, w)):
        np.testing.assert_allclose(got, local[..., c].T, rtol=0, atol=1e-15)


def test_ladder_neighbour_means_do_not_depend_on_their_order(cloud):
    idx = neighbors.knn(cloud, 60)[1]
    frames = neighbors.tangent_frames(cloud, idx[:, :10])
    plain = stencil_scale.stencil_ladder(cloud, frames, idx)
    ordered = stencil_scale.stencil_ladder(cloud, frames, idx, order=cKDTree(cloud).indices)
    values = np.c_[np.sin(3 * cloud[:, 0]), cloud[:, 1] + 0.05 * np.random.default_rng(6).standard_normal(len(cloud))]
    for a, b in zip(stencil_scale.select_stencil(plain, values), stencil_scale.select_stencil(ordered, values)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
