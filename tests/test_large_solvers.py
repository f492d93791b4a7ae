"""The solvers that ``solver="auto"`` uses on large clouds, against the exact dense solve of the
same operator: Rayleigh-Ritz on the sparse companion's eigenvectors ("ritz") and the two-level
scheme (eigengrad.solvers.multilevel). Both return an exactly D-orthonormal basis of the operator
restricted to a subspace; these tests bound how far that subspace is from the true eigenspaces."""

import numpy as np
import pytest

import eigengrad as eg
from eigengrad import shapes
from eigengrad.areas import voronoi_cells
from eigengrad.laplacian import DEFAULT_TRUNCATION, default_h, gaussian_weights, point_geometry
from eigengrad.solvers.multilevel import multilevel_spectrum, spread_subsample
from eigengrad.spectrum import stiffness_product

N_EIGS = 40


@pytest.fixture(scope="module", params=["icosphere", "ellipsoid"])
def cloud(request, icosphere):
    """The uniform icosphere (repeated eigenvalues) and a non-uniform ellipsoid (none)."""
    if request.param == "icosphere":
        return icosphere[0]
    return shapes.sample_sphere(3000, "polar", seed=3, spacing="blue") * [1.0, 0.8, 0.6]


@pytest.fixture(scope="module")
def exact(cloud):
    return eg.SpectralBasis.from_points(cloud, N_EIGS, solver="dense")


def _min_subspace_cosine(a, b, areas, m=25):
    """Smallest cosine of the principal angles between the spans of the first m columns."""
    return np.linalg.svd(a[:, :m].T @ (areas[:, None] * b[:, :m]), compute_uv=False).min()


def test_ritz_matches_the_exact_solve(cloud, exact):
    """Measured: eigenvalues within 2.7e-9 (icosphere) and 4.6e-7 (ellipsoid) relative, the
    first 25 eigenspaces at principal-angle cosines above 0.9999998."""
    b = eg.SpectralBasis.from_points(cloud, N_EIGS, solver="ritz")
    np.testing.assert_allclose(b.eigenvalues[1:], exact.eigenvalues[1:], rtol=1e-5)
    assert abs(b.eigenvalues[0]) < 1e-8 * b.eigenvalues[-1]
    gram = b.eigenvectors.T @ (b.areas[:, None] * b.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(N_EIGS), atol=1e-10)
    assert _min_subspace_cosine(exact.eigenvectors, b.eigenvectors, b.areas) > 0.99999
    assert 0 < b.residual < 0.02


def test_ritz_from_a_block_start_matches_the_exact_solve(cloud, exact, monkeypatch):
    """Many pairs start from block inverse iteration instead of Lanczos (forced here from 10
    pairs on). Measured: eigenvalues within 1.3e-5 (icosphere) and 4.8e-6 (ellipsoid), cosines
    above 0.9999998."""
    from eigengrad.solvers import direct

    monkeypatch.setattr(direct, "RITZ_BLOCK_PAIRS", 10)
    b = eg.SpectralBasis.from_points(cloud, N_EIGS, solver="ritz")
    np.testing.assert_allclose(b.eigenvalues[1:], exact.eigenvalues[1:], rtol=1e-4)
    gram = b.eigenvectors.T @ (b.areas[:, None] * b.eigenvectors)
    np.testing.assert_allclose(gram, np.eye(N_EIGS), atol=1e-10)
    assert _min_subspace_cosine(exact.eigenvectors, b.eigenvectors, b.areas) > 0.99999
    assert 0 < b.residual < 0.02


def test_ritz_vectors_are_smooth_on_a_noisy_cloud():
    """On noisy positions the companion's solves leave point-to-point roughness in the
    vectors that a gradient amplifies; the smoothing step takes it out. Measured: the gradient
    of a 30-term reconstruction moves 0.14% from the exact basis's (0.56% without the step),
    residual 5.3e-3 (0.10 without)."""
    P = shapes.sample_sphere(3000, "uniform", seed=4) * [1.0, 0.8, 0.6]
    P = P + 0.01 * np.random.default_rng(5).standard_normal(P.shape)
    f = P[:, 2].copy()
    exact = eg.SpectralBasis.from_points(P, N_EIGS, solver="dense")
    b = eg.SpectralBasis.from_points(P, N_EIGS, solver="ritz")
    g_exact = eg.eigen_gradient(exact, f, n_function=30, smooth_geometry=False)
    g = eg.eigen_gradient(b, f, n_function=30, smooth_geometry=False)
    assert np.linalg.norm(g - g_exact) / np.linalg.norm(g_exact) < 0.003
    assert b.residual < 0.02


def test_smoothing_steps_take_one_kernel_product_each():
    """Each step's ``K Q`` is built from the product that also gives the next step's ``W D phi``
    (the first's from the ``K phi`` given): the same steps as applying K afresh (to rounding),
    with ``K phi`` returned exact."""
    from eigengrad.solvers.subspace import kernel_means, rayleigh_ritz, smoothing_step

    P = shapes.sample_sphere(1500, "polar", seed=3, spacing="blue") * [1.0, 0.8, 0.6]
    geom = point_geometry(P)
    areas, _ = voronoi_cells(geom.points, geom.tree, geom.frames)
    W = gaussian_weights(geom, default_h(geom))
    rowsum = W @ areas
    start = np.c_[np.ones(len(P)), P, P[:, :2] ** 2] + 0.05 * np.random.default_rng(0).standard_normal((len(P), 6))
    vals, phi, Kphi = rayleigh_ritz(start, areas, 6, stiffness_product(W, areas, start))
    products = []

    def means(Q, out):
        products.append(Q.shape)
        return kernel_means(W, areas, Q, out)

    got = smoothing_step(vals, phi.copy(), Kphi.copy(), areas, rowsum, means, steps=3)
    assert len(products) == 3  # one a step
    for _ in range(3):
        Q = kernel_means(W, areas, phi) / (rowsum[:, None] - vals[None, :])
        vals, phi, Kphi = rayleigh_ritz(Q, areas, 6, stiffness_product(W, areas, Q))
    np.testing.assert_allclose(got[0], vals, rtol=1e-10, atol=1e-12)
    signs = np.sign(np.sum(got[1] * phi * areas[:, None], axis=0))
    np.testing.assert_allclose(got[1] * signs, phi, rtol=0, atol=1e-9 * np.abs(phi).max())
    K_phi = stiffness_product(W, areas, got[1])
    np.testing.assert_allclose(got[2], K_phi, rtol=0, atol=1e-10 * np.abs(K_phi).max())


def test_ritz_on_a_mesh_matches_the_exact_solve(icosphere):
    v, f = icosphere
    ref = eg.SpectralBasis.from_mesh(v, f, N_EIGS, solver="dense")
    b = eg.SpectralBasis.from_mesh(v, f, N_EIGS, solver="ritz")  # cotangent companion
    np.testing.assert_allclose(b.eigenvalues[1:], ref.eigenvalues[1:], rtol=1e-6)  # measured 3.1e-8


def test_multilevel_matches_the_exact_solve(cloud, exact):
    """A 1000-point subsample of 2562 or 3000 points. Measured: eigenvalues within 3.5e-4 and
    5.6e-4 relative, principal-angle cosines above 0.99989; K phi returned exactly."""
    geom = point_geometry(cloud)
    areas, _ = voronoi_cells(geom.points, geom.tree, geom.frames)
    h = default_h(geom)
    vals, phi, Kphi = multilevel_spectrum(geom, areas, h, DEFAULT_TRUNCATION, N_EIGS, coarse_points=1000)
    np.testing.assert_allclose(vals[1:], exact.eigenvalues[1:], rtol=2e-3)
    assert np.all(np.diff(vals) >= 0) and vals[0] >= 0
    np.testing.assert_allclose(phi.T @ (areas[:, None] * phi), np.eye(N_EIGS), atol=1e-10)
    assert _min_subspace_cosine(exact.eigenvectors, phi, areas) > 0.9995
    K_phi = stiffness_product(gaussian_weights(geom, h), areas, phi)
    np.testing.assert_allclose(Kphi, K_phi, rtol=0, atol=1e-10 * np.abs(K_phi).max())
    # The same sign convention as the other solvers: agreement with the exact eigenvectors of
    # the simple eigenvalues (the ellipsoid's) up to the subspace error, not up to a sign.
    if np.all(np.diff(exact.eigenvalues[1:8]) > 1e-3 * exact.eigenvalues[8]):
        dots = np.einsum("ij,ij->j", exact.eigenvectors[:, 1:8], areas[:, None] * phi[:, 1:8])
        assert np.all(dots > 0.99)


def test_a_correction_step_makes_multilevel_as_accurate_as_ritz(cloud, exact):
    """With the Voronoi companion, one preconditioned correction on the full cloud. Measured:
    eigenvalues within 2.4e-6 and 6.2e-6 relative (from 3.5e-4 and 5.6e-4 without), cosines
    above 0.999998."""
    geom = point_geometry(cloud)
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    h = default_h(geom)
    vals, phi, Kphi = multilevel_spectrum(geom, areas, h, DEFAULT_TRUNCATION, N_EIGS, coarse_points=1000,
                                          companion=companion)
    np.testing.assert_allclose(vals[1:], exact.eigenvalues[1:], rtol=3e-5)
    np.testing.assert_allclose(phi.T @ (areas[:, None] * phi), np.eye(N_EIGS), atol=1e-10)
    assert _min_subspace_cosine(exact.eigenvectors, phi, areas) > 0.99999
    K_phi = stiffness_product(gaussian_weights(geom, h), areas, phi)
    np.testing.assert_allclose(Kphi, K_phi, rtol=0, atol=1e-10 * np.abs(K_phi).max())


def test_multilevel_with_every_point_in_the_subsample_is_the_exact_solve(cloud, exact):
    """Below the subsample size the coarse level is the cloud itself."""
    b = eg.SpectralBasis.from_points(cloud, N_EIGS, solver="multilevel")
    np.testing.assert_allclose(b.eigenvalues[1:], exact.eigenvalues[1:], rtol=1e-5)
    assert b.residual < 0.02


def test_spread_subsample_covers_the_cloud(cloud):
    sub = spread_subsample(cloud, 800)
    assert abs(sub.size - 800) <= 0.05 * 800 and np.unique(sub).size == sub.size
    # Every point has a subsample point within a few subsample spacings.
    from scipy.spatial import cKDTree

    spacing = np.sqrt(4 * np.pi / sub.size)
    assert cKDTree(cloud[sub]).query(cloud)[0].max() < 2.5 * spacing


def test_auto_solver_by_size():
    from eigengrad.spectrum import auto_solver

    exact = auto_solver(3000, 100)
    assert exact in ("cholespy", "superlu")
    assert auto_solver(1000, 100) == "dense"
    assert auto_solver(3000, 400) == "dense"  # more than a tenth of the spectrum
    assert auto_solver(10000, 100) == "ritz"
    assert auto_solver(10000, 100, companion=False) == exact
    assert auto_solver(100000, 100) == "multilevel"
    assert auto_solver(100000, 100, multilevel=False) == "ritz"  # a per-point kernel width


def test_multilevel_does_not_depend_on_the_order_of_the_points(cloud):
    """The solver reorders the points internally (k-d tree leaf order) and puts the eigenvectors
    back: shuffling the input shuffles the eigenvectors' rows and nothing else."""
    perm = np.random.default_rng(7).permutation(cloud.shape[0])
    out = []
    for points in (cloud, cloud[perm]):
        geom = point_geometry(points)
        areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
        out.append(multilevel_spectrum(geom, areas, default_h(geom), DEFAULT_TRUNCATION, N_EIGS,
                                       coarse_points=1000, companion=companion) + (areas,))
    (vals, phi, Kphi, areas), (vals_p, phi_p, Kphi_p, areas_p) = out
    np.testing.assert_allclose(areas_p, areas[perm], rtol=1e-12)
    np.testing.assert_allclose(vals_p, vals, rtol=1e-8, atol=1e-10 * vals[-1])
    # Eigenspaces, not single vectors: the icosphere's eigenvalues repeat (25 ends a cluster).
    assert _min_subspace_cosine(phi[perm], phi_p, areas_p) > 1 - 1e-8
    np.testing.assert_allclose(phi_p.T @ (areas_p[:, None] * phi_p), np.eye(N_EIGS), atol=1e-10)


def test_ritz_does_not_depend_on_the_order_of_the_points(cloud):
    """"ritz" solves in its companion's reverse Cuthill-McKee order and puts the rows back."""
    perm = np.random.default_rng(8).permutation(cloud.shape[0])
    b = eg.SpectralBasis.from_points(cloud, N_EIGS, solver="ritz")
    b_p = eg.SpectralBasis.from_points(cloud[perm], N_EIGS, solver="ritz")
    np.testing.assert_allclose(b_p.eigenvalues, b.eigenvalues, rtol=1e-8, atol=1e-10 * b.eigenvalues[-1])
    assert _min_subspace_cosine(b.eigenvectors[perm], b_p.eigenvectors, b_p.areas) > 1 - 1e-8


def test_block_solves_in_chunks_of_columns_equal_one_solve(monkeypatch):
    """``solve_many`` solves a block a chunk of columns at a time (and in place where asked):
    the same solutions as one solve of the whole block."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from eigengrad.solvers import factorization

    P = shapes.sample_sphere(800, "polar", seed=5, spacing="blue")
    geom = point_geometry(P)
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    S = sp.csc_matrix(sp.diags(np.asarray(companion.sum(axis=1)).ravel()) - companion)
    B = np.random.default_rng(1).standard_normal((800, 40))
    expected = spla.splu(sp.csc_matrix(S + 0.1 * sp.identity(800))).solve(B)
    monkeypatch.setattr(factorization, "SOLVE_CHUNK_BYTES", 1.0)  # chunks of SOLVE_MIN_COLUMNS
    for solver in factorization.FACTORIZATIONS if factorization.has_cholespy() else ("superlu",):
        op = factorization.shift_invert_operator(S, 0.1, solver)
        np.testing.assert_allclose(op.solve_many(B), expected, rtol=0, atol=1e-10 * np.abs(expected).max())
        inplace = B.copy()
        assert op.solve_many(inplace, overwrite=True) is inplace
        np.testing.assert_allclose(inplace, expected, rtol=0, atol=1e-10 * np.abs(expected).max())
        op.release()
        with pytest.raises(ValueError, match="released"):
            op.solve_many(B)


def test_rayleigh_ritz_in_place_equals_the_copying_step():
    from eigengrad.solvers.subspace import rayleigh_ritz

    P = shapes.sample_sphere(1000, "polar", seed=2, spacing="blue")
    geom = point_geometry(P)
    areas, _ = voronoi_cells(geom.points, geom.tree, geom.frames)
    W = gaussian_weights(geom, default_h(geom))
    Q = np.c_[np.ones(len(P)), P, P**2] + 0.01 * np.random.default_rng(0).standard_normal((len(P), 7))
    KQ = stiffness_product(W, areas, Q)
    for n_eigs in (7, 4):  # square and tall coefficients
        expected = rayleigh_ritz(Q, areas, n_eigs, KQ)
        Q2, KQ2 = Q.copy(), KQ.copy()
        got = rayleigh_ritz(Q2, areas, n_eigs, KQ2, overwrite=True)
        if n_eigs == 7:
            assert np.shares_memory(got[1], Q2) and np.shares_memory(got[2], KQ2)
        for a, b in zip(got, expected):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())


def test_rows_rotated_in_place_to_fewer_columns():
    """``_rotate_rows`` writes ``A Y`` over ``A`` even where ``Y`` drops columns (the result a
    contiguous view of the buffer's start), over several row blocks."""
    from eigengrad.solvers import subspace

    rng = np.random.default_rng(4)
    A = rng.standard_normal((2 * subspace._ROWS + 123, 9))
    for r in (9, 7, 1):
        Y = rng.standard_normal((9, r))
        expected = A @ Y
        B = A.copy()
        got = subspace._rotate_rows(B, Y)
        assert got.flags.c_contiguous and np.shares_memory(got, B) and got.shape == (A.shape[0], r)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("smoothing", [-1, 1.5, True, "2"])
def test_ritz_smoothing_steps_that_are_not_a_count(smoothing):
    from eigengrad.solvers.direct import solve_spectrum

    P = shapes.sample_sphere(600, "polar", seed=1, spacing="blue")
    geom = point_geometry(P)
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    W = gaussian_weights(geom, default_h(geom))
    with pytest.raises(ValueError, match=f"smoothing must be a non-negative integer, got {smoothing!r}"):
        solve_spectrum(W, areas, 6, "ritz", companion=companion, smoothing=smoothing)
