"""Noise in the positions: its estimate against known Gaussian noise, clean data, invariances,
bad input, and the default eigen-gradient that takes it out (tangent to the frames it uses)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import shapes
from eigengrad.geometry_noise import SMOOTH_FRACTION, denoised_positions
from eigengrad.gradient import _neighbourhoods, pose_geometry_noise
from eigengrad.reproduce import gradient_errors, noisy_sample


def sheet(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(0, 1, n), rng.uniform(0, 1, n), np.zeros(n)]


@pytest.mark.parametrize("sd", [0.003, 0.01, 0.03])
def test_estimate_on_a_noisy_sphere(sd):
    """4000 points on the unit sphere; measured ratios 0.97 to 1.05."""
    p = shapes.sample_sphere(4000, "uniform", seed=2)
    q = p + sd * np.random.default_rng(5).standard_normal(p.shape)
    est = eg.estimate_geometry_noise(q)
    assert abs(est.sd / sd - 1.0) <= 0.25
    assert not est.clean
    np.testing.assert_allclose(est.rms, np.sqrt(3) * est.sd)


@pytest.mark.parametrize("sd", [0.001, 0.004])
def test_estimate_on_a_noisy_sheet(sd):
    """3000 random points of the unit square (spacing about 0.02); measured ratios 0.95 to 1.0."""
    p = sheet(3000)
    q = p + sd * np.random.default_rng(6).standard_normal(p.shape)
    assert abs(eg.estimate_geometry_noise(q).sd / sd - 1.0) <= 0.25


@pytest.mark.parametrize("points", [shapes.sample_sphere(3000, "polar", seed=1), sheet(3000)],
                         ids=["sphere", "sheet"])
def test_clean_points_have_no_noise(points):
    est = eg.estimate_geometry_noise(points)
    assert est.clean and est.sd <= 0.01 * est.spacing


def test_estimate_follows_units_and_rigid_motions():
    p = shapes.sample_sphere(3000, "uniform", seed=3)
    q = p + 0.01 * np.random.default_rng(7).standard_normal(p.shape)
    est = eg.estimate_geometry_noise(q)
    moved = eg.estimate_geometry_noise(1000.0 * q @ Rotation.from_euler("xyz", [0.4, -1.0, 2.2]).as_matrix().T
                                       + [5.0, -3.0, 2.0])
    np.testing.assert_allclose(moved.sd, 1000.0 * est.sd, rtol=1e-6)
    np.testing.assert_allclose(moved.relative, est.relative, rtol=1e-6)


def test_facet_samples_are_rough_and_analytic_samples_smooth():
    """Samples of a faceted mesh leave a quadratic's residual of a few thousandths of the spacing
    (the facets' creases; measured 0.0056 for these), growing slower than a smooth surface's r^3
    (measured exponent 1.31); analytic samples of a sphere leave far less. A coarse ellipsoid's
    residual is as large as the facets' (0.0032 of the spacing) but grows like r^3 (measured
    3.22). The facets are rough, the others not, all clean; units change neither."""
    v, f = shapes.icosphere(3)
    facets = shapes.sample_mesh_surface(v, f, 5000, seed=0)[0]
    est = eg.estimate_geometry_noise(facets)
    assert est.clean and est.rough and est.growth < 2.0 and "relief above" in str(est)
    scaled = eg.estimate_geometry_noise(1000.0 * facets)
    assert scaled.rough and scaled.growth == pytest.approx(est.growth, rel=1e-9)
    smooth = eg.estimate_geometry_noise(shapes.sample_sphere(3000, "uniform", seed=1, spacing="random"))
    assert smooth.clean and not smooth.rough and "relief" not in str(smooth)
    coarse = eg.estimate_geometry_noise(shapes.sample_sphere(600, "uniform", seed=0) * [1.0, 0.7, 0.5])
    assert coarse.clean and coarse.sd >= SMOOTH_FRACTION * coarse.spacing
    assert coarse.growth >= 3.0 and not coarse.rough and "relief" not in str(coarse)


def test_growth_needs_more_points_than_its_wider_scale():
    """30 points have no 32 neighbours to grow to: no growth, so not rough; the estimate stands."""
    few = eg.estimate_geometry_noise(shapes.sample_sphere(30, "uniform", seed=0), scales=(8, 16))
    assert np.isnan(few.growth) and not few.rough and np.isfinite(few.sd)
    assert np.isfinite(eg.estimate_geometry_noise(shapes.sample_sphere(40, "uniform", seed=0), scales=(8, 16)).growth)


def test_bad_input_is_a_value_error():
    p = shapes.sample_sphere(500, "uniform", seed=0)
    with pytest.raises(ValueError, match="scales"):
        eg.estimate_geometry_noise(p, scales=(4, 8))
    with pytest.raises(ValueError, match="scales"):
        eg.estimate_geometry_noise(p[:20])
    bad = p.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        eg.estimate_geometry_noise(bad)


def test_denoised_positions_keep_clean_points_and_drop_noise_beyond_the_lowpass():
    p = shapes.sample_sphere(1000, "uniform", seed=4)
    idx = eg.SpectralBasis.from_points(p, n_eigs=10).geometry.knn_idx
    np.testing.assert_array_equal(denoised_positions(p, 0.9 * p, 0.0, idx), p)
    # Residual at the noise's level goes; residual 200 times above it stays (within 1% of it,
    # including at its sharp step across x = 0).
    noise = 0.01 * np.random.default_rng(8).standard_normal(p.shape)
    np.testing.assert_allclose(denoised_positions(p + noise, p, 0.01, idx), p, atol=0.02)
    detail = 0.2 * np.sign(p[:, :1]) * p
    np.testing.assert_allclose(denoised_positions(p + detail, p, 0.001, idx), p + detail, atol=2e-3)


@pytest.fixture(scope="module")
def noisy_figure3():
    """Figure 3(b)'s sphere and f3 at 2000 points, surface noise 1% of the diameter."""
    fn = shapes.FUNCTIONS["f3"]
    p = shapes.sample_sphere(2000, "polar", 0)
    q, f = noisy_sample(p, fn.value(p), 0.01, 0.0, np.random.default_rng(1000))
    return q, f, shapes.surface_gradient(fn, p), eg.SpectralBasis.from_points(q, n_eigs=100)


def test_default_takes_the_noise_out_of_the_positions(noisy_figure3):
    """Measured mean angle: default 2.83 deg, raw positions 2.90 deg (the stencils and planes
    widen with the noise either way; 5.0 deg with the paper's ten neighbours), the paper 2.98 deg."""
    q, f, truth, basis = noisy_figure3
    sd_true = 0.01 * 2.0 * np.max(np.linalg.norm(q - q.mean(axis=0), axis=1)) / np.sqrt(3)
    assert abs(pose_geometry_noise(basis).sd / sd_true - 1.0) <= 0.25
    adaptive = gradient_errors(eg.eigen_gradient(basis, f), truth)["mean_angle"]
    raw = gradient_errors(eg.eigen_gradient(basis, f, smooth_geometry=False), truth)["mean_angle"]
    assert adaptive <= 3.3
    assert raw <= 3.4


def test_every_gradient_is_tangent_to_its_frames(noisy_figure3):
    q, f, _, basis = noisy_figure3
    for smooth in (None, True, False):
        g, _, scale = eg.gradient.adaptive_gradient(basis, f, smooth_geometry=smooth)
        np.testing.assert_array_equal(g, eg.eigen_gradient(basis, f, smooth_geometry=smooth))
        # Under noisy positions each gradient lies in the plane fitted at its stencil's width.
        assert scale.normals is not None
        normal = np.abs(np.einsum("ij,ij->i", g, scale.normals))
        assert np.all(normal <= 1e-6 * np.linalg.norm(g, axis=1))
    for smooth in (None, True, False):
        g = eg.eigen_gradient(basis, f, n_function=30, smooth_geometry=smooth)
        geom, _ = _neighbourhoods(basis, 10, None, smooth, basis.n_eigs, "chain")
        normal = np.abs(np.einsum("ij,ij->i", g, geom.frames[:, :, 2]))
        assert np.all(normal <= 1e-6 * np.linalg.norm(g, axis=1))


def test_clean_points_keep_their_geometry():
    p = shapes.sample_sphere(1500, "polar", 2)
    basis = eg.SpectralBasis.from_points(p, n_eigs=40)
    f = np.sin(2 * p[:, 0]) + p[:, 1] * p[:, 2]
    np.testing.assert_array_equal(eg.eigen_gradient(basis, f), eg.eigen_gradient(basis, f, smooth_geometry=False))


def test_smooth_geometry_must_be_none_or_a_bool():
    p = shapes.sample_sphere(300, "uniform", 0)
    basis = eg.SpectralBasis.from_points(p, n_eigs=10)
    with pytest.raises(ValueError, match="smooth_geometry"):
        eg.eigen_gradient(basis, p[:, 0], smooth_geometry="yes")
