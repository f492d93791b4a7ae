"""The adaptive default (eigengrad.scale): the noise estimate against known noise, exact
gradients of linear functions, the clean limit, identities (batch, units, rotations), the
explicit K1 unchanged, and degenerate inputs."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import gradient, shapes
from eigengrad.reproduce import gradient_errors
from eigengrad.solvers.threads import limited_blas

ROTATION = Rotation.from_euler("xyz", [0.4, -0.9, 1.7]).as_matrix()


@pytest.fixture(scope="module")
def sheet():
    """2000 i.i.d. random points of z = 0 in [-1, 1]^2, 60 eigenpairs."""
    rng = np.random.default_rng(0)
    p = np.c_[rng.uniform(-1.0, 1.0, (2000, 2)), np.zeros(2000)]
    return p, eg.SpectralBasis.from_points(p, n_eigs=60)


@pytest.fixture(scope="module")
def grid():
    """The 50 x 50 integer grid on z = 0, 60 eigenpairs."""
    i, j = np.meshgrid(np.arange(50.0), np.arange(50.0))
    p = np.c_[i.ravel(), j.ravel(), np.zeros(i.size)]
    return p, eg.SpectralBasis.from_points(p, n_eigs=60)


@pytest.fixture(scope="module")
def sphere():
    p = shapes.sample_sphere(2000, "polar", seed=0)
    return p, eg.SpectralBasis.from_points(p, n_eigs=60)


@pytest.fixture(scope="module")
def ellipsoid():
    p = shapes.sample_sphere(600, "polar", seed=3, spacing="blue") * [1.0, 0.8, 0.6]
    F = np.c_[np.sin(2 * p[:, 0]) + p[:, 1] * p[:, 2], np.exp(p[:, 1]), p[:, 2] ** 2]
    return p, eg.SpectralBasis.from_points(p, n_eigs=30), F


# -- linear functions on a plane: the exact gradient -----------------------------------------

def test_linear_function_on_a_random_sheet(sheet):
    """f = 3x - y: measured largest error 0.27% of |grad f| over every point, edges included
    (the spectral reconstruction alone: 15% in the interior)."""
    p, basis = sheet
    g = eg.eigen_gradient(basis, 3.0 * p[:, 0] - p[:, 1])
    interior = np.abs(p[:, :2]).max(axis=1) < 0.8
    assert np.linalg.norm(g[interior] - [3.0, -1.0, 0.0], axis=1).max() <= 0.01 * np.sqrt(10.0)
    assert np.abs(g[:, 2]).max() <= 1e-12 * np.abs(g).max()


def test_linear_function_on_an_integer_grid(grid):
    """Measured largest interior error 1.0e-4 of |grad f|."""
    p, basis = grid
    g = eg.eigen_gradient(basis, 3.0 * p[:, 0] - p[:, 1])
    interior = np.all((p[:, :2] >= 5) & (p[:, :2] <= 44), axis=1)
    assert np.linalg.norm(g[interior] - [3.0, -1.0, 0.0], axis=1).max() <= 0.01 * np.sqrt(10.0)


# -- the noise estimate ----------------------------------------------------------------------

@pytest.mark.parametrize("level", [0.003, 0.01, 0.03, 0.1])
@pytest.mark.parametrize("seed", [0, 1])
def test_noise_estimate_on_a_sphere(sphere, level, seed):
    """Gaussian noise of sd ``level`` times the range of f3 (measured within 2% to 8%)."""
    p, basis = sphere
    f = shapes.FUNCTIONS["f3"].value(p)
    sd = level * np.ptp(f)
    est = eg.estimate_noise(basis, f + sd * np.random.default_rng(seed).standard_normal(len(p)))
    assert abs(est / sd - 1.0) <= 0.25, (est, sd)


@pytest.mark.parametrize("sd", [0.01, 0.05, 0.2])
def test_noise_estimate_on_a_sheet(sheet, sd):
    p, basis = sheet
    f = np.sin(2 * p[:, 0]) * p[:, 1] + sd * np.random.default_rng(2).standard_normal(len(p))
    assert abs(eg.estimate_noise(basis, f) / sd - 1.0) <= 0.25


def test_noise_estimate_of_clean_smooth_functions(sphere, sheet):
    """Measured 7e-5 (f3 on the sphere) and 5e-5 (the sheet) of the range."""
    for _, basis, f in [(*sphere, shapes.FUNCTIONS["f3"].value(sphere[0])),
                        (*sheet, np.sin(2 * sheet[0][:, 0]) * sheet[0][:, 1])]:
        assert eg.estimate_noise(basis, f) <= 1e-3 * np.ptp(f)


def test_noise_estimate_is_unit_free(ellipsoid):
    p, basis, F = ellipsoid
    noisy = F + 0.02 * np.random.default_rng(4).standard_normal(F.shape)
    ref = eg.estimate_noise(basis, noisy)
    scaled = eg.SpectralBasis.from_points(p * 1000.0, n_eigs=30)
    np.testing.assert_allclose(eg.estimate_noise(scaled, 5.0 * noisy), 5.0 * ref, rtol=1e-8)
    np.testing.assert_allclose(ref, [eg.estimate_noise(basis, noisy[:, j]) for j in range(3)], rtol=1e-12)


# -- the adaptive default --------------------------------------------------------------------

def unsmoothed(basis, f, k=10):
    """The quadratic fit of f itself with the default's own stencils (no spectral part)."""
    geom, idx = gradient.pose_neighbourhoods(basis, k)
    a = np.asarray(f, dtype=float).reshape(len(f), -1)
    g2 = gradient._apply(gradient._chain_weights(geom, idx), idx, a)
    return gradient._to_ambient(geom.frames, g2)[:, 0]


@pytest.mark.parametrize("fname", ["x", "f2", "f3"])
def test_clean_smooth_function_keeps_the_unsmoothed_estimate(sphere, fname):
    """Clean data: nothing is noise, so the default is the quadratic fit of f itself. Measured
    largest difference below 1e-6 of the largest gradient; stated tolerance 1e-3."""
    p, basis = sphere
    f = shapes.FUNCTIONS[fname].value(p)
    g = eg.eigen_gradient(basis, f)
    ref = unsmoothed(basis, f)
    assert np.abs(g - ref).max() <= 1e-3 * np.abs(ref).max()
    assert eg.infer_scale(basis, f).kept >= 0.99


def test_noisy_function_is_smoothed_and_more_accurate(sphere):
    """3% function noise on f3: the default against the previous default (K1 = N) and the
    fit of the noisy values. Measured mean angle 6.1 deg against 6.5 and 14.5."""
    p, basis = sphere
    fn = shapes.FUNCTIONS["f3"]
    f0 = fn.value(p)
    f = f0 + 0.03 * np.ptp(f0) * np.random.default_rng(1).standard_normal(len(p))
    truth = shapes.surface_gradient(fn, p)
    e = gradient_errors(eg.eigen_gradient(basis, f), truth)["mean_angle"]
    assert e <= 6.8
    assert e <= 0.6 * gradient_errors(unsmoothed(basis, f), truth)["mean_angle"]
    scale = eg.infer_scale(basis, f)
    assert scale.kept <= 0.2 and abs(scale.relative_noise / 0.03 - 1) <= 0.25


def test_batch_equals_loop(ellipsoid):
    p, basis, F = ellipsoid
    F = F + 0.01 * np.random.default_rng(5).standard_normal(F.shape) * [1.0, 0.0, 3.0]
    batch = eg.eigen_gradient(basis, F)
    loop = np.stack([eg.eigen_gradient(basis, F[:, j]) for j in range(3)], axis=1)
    np.testing.assert_allclose(batch, loop, rtol=0, atol=1e-12 * np.abs(loop).max())
    scale = eg.infer_scale(basis, F)
    for j in range(3):
        one = eg.infer_scale(basis, F[:, j])
        assert one.n_function == scale.n_function[j]
        np.testing.assert_allclose(one.noise, scale.noise[j], rtol=1e-10)
        np.testing.assert_array_equal(one.rounds, scale.rounds[:, j])


@pytest.mark.parametrize("name, move, vector_map", [
    ("rotated", lambda p: p @ ROTATION.T, lambda g: g @ ROTATION.T),
    ("in thousands", lambda p: p * 1000.0, lambda g: g / 1000.0),
    ("in thousandths", lambda p: p * 1e-3, lambda g: g * 1000.0),
])
def test_rotation_and_unit_equivariance(ellipsoid, name, move, vector_map):
    p, basis, F = ellipsoid
    F = F + 0.02 * np.random.default_rng(6).standard_normal(F.shape)
    ref = eg.eigen_gradient(basis, F)
    moved = eg.SpectralBasis.from_points(move(p), n_eigs=30)
    expected = vector_map(ref)
    np.testing.assert_allclose(eg.eigen_gradient(moved, F), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    a, b = eg.infer_scale(basis, F), eg.infer_scale(moved, F)
    np.testing.assert_array_equal(a.n_function, b.n_function)
    np.testing.assert_allclose(a.noise, b.noise, rtol=1e-8)
    # and the units of f: the scale is the same, the gradient scales with f
    np.testing.assert_allclose(eg.eigen_gradient(basis, 1e3 * F + 7.0), 1e3 * ref, rtol=0,
                               atol=1e-9 * 1e3 * np.abs(ref).max())


def test_explicit_n_function_is_the_paper_smoothing(ellipsoid):
    """n_function=K1 is the gradient of the K1-term reconstruction, as before, and
    ``method="paper"`` keeps its default K1 = N."""
    p, basis, F = ellipsoid
    f = F[:, 0] + 0.05 * np.random.default_rng(7).standard_normal(len(p))
    geom, idx = gradient.pose_neighbourhoods(basis, 10)
    for k1 in (5, 30):
        with limited_blas():  # as eigen_gradient runs: the same products, bit for bit
            alpha = basis.eigenvectors[:, :k1].T @ (basis.areas * f)
            expected = gradient._chain(basis, geom, idx, alpha[:, None], k1)[:, 0]
        np.testing.assert_array_equal(eg.eigen_gradient(basis, f, n_function=k1), expected)
    np.testing.assert_array_equal(eg.eigen_gradient(basis, f, method="paper"),
                                  eg.eigen_gradient(basis, f, n_function=30, method="paper"))
    # The default differs from K1 = N where it keeps detail beyond the reconstruction (clean f).
    assert np.abs(eg.eigen_gradient(basis, F[:, 0]) - eg.eigen_gradient(basis, F[:, 0], n_function=30)).max() > 0


def test_adaptive_reconstruction(sphere):
    """Clean: F is f (measured within 2e-6 of the range); where a noisy residual is dropped,
    F is the K1-term reconstruction."""
    p, basis = sphere
    f = shapes.FUNCTIONS["f2"].value(p)
    F, scale = eg.adaptive_reconstruction(basis, f)
    np.testing.assert_allclose(F, f, atol=1e-4 * np.ptp(f))
    noisy = f + 0.1 * np.ptp(f) * np.random.default_rng(3).standard_normal(len(p))
    F, scale = eg.adaptive_reconstruction(basis, noisy)
    dropped = scale.rounds < 0
    assert dropped.mean() > 0.5
    np.testing.assert_allclose(F[dropped], basis.reconstruct(noisy, scale.n_function)[dropped], atol=1e-12 * np.ptp(f))
    assert "adaptive: noise" in scale.summary() and f"K1 = {scale.n_function}" in scale.summary()


# -- degenerate inputs -----------------------------------------------------------------------

def test_constant_function(ellipsoid):
    p, basis, _ = ellipsoid
    c = np.full(len(p), 4.2)
    scale = eg.infer_scale(basis, c)
    assert scale.noise <= 1e-12 * 4.2 and scale.relative_noise == 0.0
    assert np.abs(eg.eigen_gradient(basis, c)).max() <= 1e-10 * 4.2 / basis.d0


def test_single_spike_is_kept_as_data(sphere):
    """A spike is no noise to a robust estimate (one point of 2000): the default keeps it and
    gives the quadratic fit of the data, non-zero only where the spike is in the stencil."""
    p, basis = sphere
    s = np.zeros(len(p))
    s[100] = 1.0
    scale = eg.infer_scale(basis, s)
    assert scale.noise <= 1e-3
    g = eg.eigen_gradient(basis, s)
    ref = unsmoothed(basis, s)
    assert np.abs(g - ref).max() <= 1e-3 * np.abs(ref).max()
    geom, idx = gradient.pose_neighbourhoods(basis, 10)
    far = ~np.any(idx == 100, axis=1) & (np.arange(len(p)) != 100)
    assert np.abs(g[far]).max() <= 1e-3 * np.abs(g).max()


def test_pure_noise_has_no_gradient(sphere):
    """White noise: its sd is found, the reconstruction keeps only the mean and the residual is
    dropped, so the estimated gradient of the signal is 0."""
    p, basis = sphere
    z = np.random.default_rng(8).standard_normal(len(p))
    scale = eg.infer_scale(basis, z)
    assert abs(scale.noise - 1.0) <= 0.25 and scale.n_function <= 3 and scale.kept <= 0.05
    assert np.linalg.norm(eg.eigen_gradient(basis, z), axis=1).mean() <= 0.05 * np.linalg.norm(
        unsmoothed(basis, z), axis=1).mean()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_function_is_refused(ellipsoid, bad):
    p, basis, _ = ellipsoid
    f = np.zeros(len(p))
    f[3] = bad
    for fn in (eg.eigen_gradient, eg.infer_scale, eg.estimate_noise):
        with pytest.raises(ValueError, match="f"):
            fn(basis, f)
