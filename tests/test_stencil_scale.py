"""The residual's gradient at each point's stencil width (eigengrad.stencil_scale)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import eigengrad as eg
from eigengrad import neighbors, shapes, stencil_scale
from eigengrad.stencil_scale import ladder_gradients, select_stencil, stencil_ladder


def ladder_of(p, width=60):
    idx = neighbors.knn(p, width)[1]
    return stencil_ladder(p, neighbors.tangent_frames(p, idx[:, :10]), idx)


@pytest.fixture(scope="module")
def noisy_sphere():
    rng = np.random.default_rng(3)
    p = shapes.sample_sphere(2500, "uniform", seed=1)
    return p, p + 0.01 * rng.standard_normal(p.shape)


def test_linear_function_on_a_plane_is_exact_at_every_width():
    rng = np.random.default_rng(0)
    p = np.c_[rng.random((1500, 2)), np.zeros(1500)]
    g = ladder_gradients(ladder_of(p), (3 * p[:, 0] - p[:, 1])[:, None])
    # The fits' coordinates are kept in float32: exact to their rounding (about 1e-7 relative).
    assert np.abs(g[..., 0] - [3.0, -1.0, 0.0]).max() <= 1e-5


def test_wider_widths_find_the_plane_from_a_tilted_frame():
    # The wider widths fit their planes in the smallest width's frame; with that frame tilted
    # 10 degrees off a rotated plane, each wider plane is the plane itself and the gradient of a
    # linear function its projection (the metric of the tilted chart undone).
    rng = np.random.default_rng(1)
    rotation = Rotation.random(random_state=2).as_matrix()
    p = np.c_[rng.uniform(0, 30, (900, 2)), np.zeros(900)] @ rotation.T
    t = np.radians(10.0)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(t), -np.sin(t)], [0.0, np.sin(t), np.cos(t)]])
    ladder = stencil_ladder(p, np.broadcast_to(rotation @ tilt, (900, 3, 3)), neighbors.knn(p, 60)[1])
    c = np.array([3.0, -1.0, 2.0])
    truth = c - (c @ rotation[:, 2]) * rotation[:, 2]
    g = ladder_gradients(ladder, (p @ c)[:, None])[..., 0]
    assert np.abs(g[:, 1:] - truth).max() <= 1e-4 * np.linalg.norm(c)
    assert np.abs(np.abs(ladder.frames[:, 1:, :, 2] @ rotation[:, 2]) - 1.0).max() <= 1e-12
    frames = ladder.frames[:, 1:]
    np.testing.assert_allclose(np.einsum("nsdi,nsdj->nsij", frames, frames), np.broadcast_to(np.eye(3), frames.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)


def test_power_and_gradients_are_those_of_the_expanded_weights(noisy_sphere):
    _, q = noisy_sphere
    ladder = ladder_of(q)
    f = np.c_[q[:, 2], np.sin(3 * q[:, 0])]
    g = ladder_gradients(ladder, f)
    stacked = np.concatenate([f[:, None, :], f[ladder.idx]], axis=1)
    for s, k in enumerate(ladder.scales):
        w = ladder.weights(s)
        assert w.shape == (q.shape[0], 2, k + 1)
        np.testing.assert_allclose(ladder.power[:, s], np.einsum("ntk,ntk->n", w, w), rtol=1e-10)
        expanded = ladder.frames[:, s, :, :2] @ (w @ stacked[:, :k + 1])
        np.testing.assert_allclose(g[:, s], expanded, rtol=0, atol=1e-10 * np.abs(expanded).max())


def test_fits_neighbours_taken_from_the_ladders_are_the_nearest(noisy_sphere):
    _, q = noisy_sphere
    basis = eg.SpectralBasis.from_points(q, n_eigs=20)
    eg.eigen_gradient(basis, q[:, 0])  # noisy positions: the ladder's 60 neighbours are found first
    idx = eg.gradient.pose_neighbourhoods(basis, eg.gradient.ADAPTIVE_K)[1]
    np.testing.assert_array_equal(idx, neighbors.knn(q, eg.gradient.ADAPTIVE_K)[1])


@pytest.mark.parametrize("k", [7, 12, 15, 20])
def test_fits_neighbours_from_the_geometrys_kept_ones_are_the_nearest(noisy_sphere, k):
    """The geometry keeps the nearest K_KEPT (the first 10 and the next ones); fewer, as many
    and more are the k nearest."""
    _, q = noisy_sphere
    basis = eg.SpectralBasis.from_points(q, n_eigs=20)
    assert basis.geometry.knn_idx.shape[1] + basis.geometry.more_idx.shape[1] == eg.laplacian.K_KEPT
    np.testing.assert_array_equal(eg.gradient.pose_neighbourhoods(basis, k)[1], neighbors.knn(q, k)[1])


def test_batch_equals_loop(noisy_sphere):
    _, q = noisy_sphere
    ladder = ladder_of(q)
    f = np.c_[q[:, 2], np.sin(3 * q[:, 0]), q[:, 0] * q[:, 1]]
    g, n, w, kept = select_stencil(ladder, f)
    for j in range(f.shape[1]):
        gj, nj, wj, kj = select_stencil(ladder, f[:, j:j + 1])
        np.testing.assert_allclose(g[..., j], gj[..., 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(w[:, j], wj[:, 0])
        np.testing.assert_allclose(n[..., j], nj[..., 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(kept[:, j], kj[:, 0], rtol=0, atol=1e-12)


def test_functions_in_several_passes_equal_one_pass(noisy_sphere, monkeypatch):
    # Many functions on a large cloud go through the rule a few at a time (a memory budget);
    # a budget of two functions a pass gives the one pass' result for five.
    _, q = noisy_sphere
    ladder = ladder_of(q)
    f = np.c_[q[:, 2], np.sin(3 * q[:, 0]), q[:, 0] * q[:, 1], np.cos(2 * q[:, 1]),
              np.random.default_rng(5).standard_normal(q.shape[0])]
    whole = select_stencil(ladder, f)
    monkeypatch.setattr(stencil_scale, "_SELECT_BYTES", 2 * 8 * 3 * q.shape[0] * len(ladder.scales))
    passes = select_stencil(ladder, f)
    for a, b in zip(whole, passes):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_functions_with_a_base_in_several_passes_equal_one_pass(noisy_sphere, monkeypatch):
    _, q = noisy_sphere
    ladder = ladder_of(q)
    base = np.c_[q[:, 2], np.sin(3 * q[:, 0]), q[:, 0] * q[:, 1]]
    f = 0.01 * np.c_[np.cos(2 * q[:, 1]), q[:, 0] ** 3, q[:, 1]]
    whole = select_stencil(ladder, f, shrink=False, base=base)
    monkeypatch.setattr(stencil_scale, "_SELECT_BYTES", 2 * 2 * 8 * 3 * q.shape[0] * len(ladder.scales))
    passes = select_stencil(ladder, f, shrink=False, base=base)
    for a, b in zip(whole, passes):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def tilted_facets_sheet(n=3000, seed=0, cells=30):
    """n uniform points of the unit square on a sheet of small random facets (a grid of cells x
    cells, each tilted by up to 3 degrees about z = 0: about three points a facet), and f = 3x - y +
    2z at them: its gradient on the sheet the facets stand for is (3, -1, 0)."""
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    cell = np.minimum((xy * cells).astype(int), cells - 1)
    slopes = np.tan(np.radians(3.0)) * rng.uniform(-1, 1, (cells, cells, 2))
    centre = (cell + 0.5) / cells
    z = np.einsum("nd,nd->n", slopes[cell[:, 0], cell[:, 1]], xy - centre)
    p = np.c_[xy, z]
    return p, p @ np.array([3.0, -1.0, 2.0])


def test_tilted_narrow_planes_widen_the_whole_gradients_stencils():
    """On facets the planes of few neighbours follow them, and a function with a normal derivative
    has its gradient turned with them. The whole gradient (the function given as the base, no
    residual) is charged its planes' tilt, so the rule widens its stencils where the narrowest is
    off. Measured on the interior: mean angle 0.23 deg against 1.06 deg at the narrowest width
    (0.10 at the widest, 60; without the tilt charge the rule keeps the narrowest); median width 30."""
    p, f = tilted_facets_sheet()
    ladder = ladder_of(p)
    g, _, width, _ = select_stencil(ladder, np.zeros((len(p), 1)), shrink=False, base=f[:, None])
    inner = np.all((p[:, :2] > 0.15) & (p[:, :2] < 0.85), axis=1)

    def mean_angle(x):
        cos = x @ [3.0, -1.0, 0.0] / (np.linalg.norm(x, axis=1) * np.sqrt(10.0))
        return np.degrees(np.arccos(np.clip(cos[inner], -1, 1))).mean()

    narrowest = ladder_gradients(ladder, f[:, None])[:, 0, :, 0]
    assert mean_angle(g[..., 0]) <= 0.5 * mean_angle(narrowest)
    assert np.median(width[inner]) >= 15


def test_the_whole_gradients_choice_does_not_depend_on_units_or_rotation():
    p, f = tilted_facets_sheet()
    residual = 1e-3 * np.sin(7 * p[:, 0])[:, None]  # a residual beside the base
    g, _, width = select_stencil(ladder_of(p), residual, shrink=False, base=f[:, None])[:3]
    scale = np.linalg.norm(g, axis=1).max()
    R = Rotation.from_euler("xyz", [0.4, 1.2, -0.7]).as_matrix()
    moved = (1000.0 * p) @ R.T + [5.0, -3.0, 2.0]
    g_moved, _, width_moved = select_stencil(ladder_of(moved), residual, shrink=False, base=f[:, None])[:3]
    same = (width_moved == width)[:, 0]
    assert same.mean() >= 0.99  # ties broken by rounding at a few points
    np.testing.assert_allclose(1000.0 * g_moved[same, :, 0], g[same, :, 0] @ R.T, rtol=0, atol=1e-5 * scale)


def test_units_and_rotation_do_not_change_the_choice(noisy_sphere):
    _, q = noisy_sphere
    f = np.sin(2 * q[:, 0]) + q[:, 2]
    g, _, width = select_stencil(ladder_of(q), f[:, None])[:3]
    g_mm, _, width_mm = select_stencil(ladder_of(1000.0 * q), f[:, None])[:3]
    np.testing.assert_array_equal(width_mm, width)
    scale = np.abs(g).max()
    np.testing.assert_allclose(1000.0 * g_mm, g, rtol=0, atol=1e-5 * scale)  # float32 stencils
    R = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    g_rot, _, width_rot = select_stencil(ladder_of(q @ R.T), f[:, None])[:3]
    assert np.mean(width_rot == width) >= 0.99  # ties broken by rounding at a few points
    same = (width_rot == width)[:, 0]
    np.testing.assert_allclose(g_rot[same, :, 0], g[same, :, 0] @ R.T, rtol=0, atol=1e-5 * scale)


def test_clean_smooth_residual_keeps_narrow_stencils_and_noise_widens_them(noisy_sphere):
    p, q = noisy_sphere
    f = p[:, 0] * p[:, 1] + p[:, 2]
    _, _, clean = select_stencil(ladder_of(p), f[:, None])[:3]
    _, _, noisy = select_stencil(ladder_of(q), f[:, None])[:3]
    assert np.median(clean) == 10
    assert np.median(noisy[noisy > 0]) >= 20


def test_the_estimate_is_continuous_in_the_data(noisy_sphere):
    """A change of the residual far below its noise moves the gradient in proportion: the weights
    over the widths are smooth where the rule's minimum jumps. Measured on this cloud: at most
    5.4 x eps (relative to the median gradient) for eps from 1e-3 to 1e-5; the rule's minimum
    alone jumps by 728 x eps at eps = 1e-4."""
    _, q = noisy_sphere
    rng = np.random.default_rng(5)
    f = np.sin(2 * q[:, 0]) + q[:, 2] + 0.03 * rng.standard_normal(len(q))
    direction = np.std(f) * rng.standard_normal(len(q))
    ladder = ladder_of(q)
    g0 = select_stencil(ladder, f[:, None])[0][..., 0]
    scale = np.median(np.linalg.norm(g0, axis=1))
    for eps in (1e-3, 1e-4, 1e-5):
        g1 = select_stencil(ladder, (f + eps * direction)[:, None])[0][..., 0]
        assert np.linalg.norm(g1 - g0, axis=1).max() <= 20.0 * eps * scale


def default_against_sin_2x_plus_z(p, q, noise):
    """The default's mean angle (deg) against the exact gradient of f = sin(2x) + z on the unit
    sphere's points p, f known at the displaced points q with noise of the given share of its
    range (60 eigenpairs); the gradient and the scale."""
    fn = np.sin(2 * p[:, 0]) + p[:, 2]
    f = fn + noise * np.ptp(fn) * np.random.default_rng(4).standard_normal(len(p))
    ambient = np.c_[2 * np.cos(2 * p[:, 0]), np.zeros(len(p)), np.ones(len(p))]
    truth = ambient - np.einsum("ij,ij->i", ambient, p)[:, None] * p
    g, _, scale = eg.gradient.adaptive_gradient(eg.SpectralBasis.from_points(q, n_eigs=60), f)
    cos = np.einsum("ij,ij->i", g, truth) / (np.linalg.norm(g, axis=1) * np.linalg.norm(truth, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1))).mean(), g, scale


def test_default_under_noisy_positions_against_the_exact_gradient(noisy_sphere):
    """2500 uniform points of the unit sphere, positions with noise of sd 0.01 per coordinate,
    f = sin(2x) + z at the clean points, 60 eigenpairs. Measured mean angle 1.06 deg (the residual
    dropped at 89% of the points, 2.4% of it kept on average; fit_gradient at k = 15: 2.73 deg, at
    its best k = 40: 1.65 deg)."""
    p, q = noisy_sphere
    angle, g, scale = default_against_sin_2x_plus_z(p, q, 0.0)
    assert angle <= 1.3
    assert scale.stencil is not None and scale.normals.shape == (len(p), 3)
    assert np.abs(np.einsum("ij,ij->i", g, scale.normals)).max() <= 1e-9 * np.linalg.norm(g, axis=1).max()


def test_a_residual_of_noise_is_dropped_under_noisy_positions(noisy_sphere):
    """The same cloud and function with noise of 10% of its range: the residual beyond the
    reconstruction is noise, kept in its Wiener share. Measured: 2.8% of it kept on average, mean
    angle 2.97 deg (fit_gradient at k = 15: 44.2 deg, at k = 60: 11.7 deg; a rule that compared
    the residual dropped with every width kept 6.3%, 3.33 deg)."""
    p, q = noisy_sphere
    angle, _, scale = default_against_sin_2x_plus_z(p, q, 0.1)
    assert angle <= 3.1
    assert scale.kept <= 0.04


def test_reconstruction_under_noisy_positions_keeps_the_share_the_gradient_keeps(noisy_sphere):
    """F = the K1-term reconstruction + w (f - it), with w the kept share of the gradient's
    residual (a noisy function: all its fits over the wide neighbourhoods, no blend)."""
    p, q = noisy_sphere
    basis = eg.SpectralBasis.from_points(q, n_eigs=30)
    f = p[:, 1] + 0.02 * np.random.default_rng(4).standard_normal(len(p))
    assert eg.gradient.wide_fit_share(basis, f[:, None]).tolist() == [1.0]
    F, scale = eg.adaptive_reconstruction(basis, f)
    assert scale.stencil is not None
    recon = basis.reconstruct(f, scale.n_function)
    w = scale.weights
    assert np.mean((w > 0.05) & (w < 0.95)) > 0.01  # shares strictly between 0 and 1 tell w from w^2
    np.testing.assert_allclose(F, recon + w * (f - recon), atol=1e-10 * np.ptp(f))


def test_degenerate_functions_under_noisy_positions(noisy_sphere):
    _, q = noisy_sphere
    basis = eg.SpectralBasis.from_points(q, n_eigs=30)
    assert not eg.gradient.pose_geometry_noise(basis).clean
    g, _, scale = eg.gradient.adaptive_gradient(basis, np.full(len(q), 3.0))
    assert np.abs(g).max() <= 1e-8 and scale.noise <= 1e-12
    np.testing.assert_array_equal(eg.eigen_gradient(basis, np.zeros(len(q))), 0.0)
    spike = np.zeros(len(q))
    spike[7] = 100.0
    for f in (spike, np.random.default_rng(2).standard_normal(len(q))):
        g = eg.eigen_gradient(basis, f)
        assert np.isfinite(g).all()


@pytest.fixture(scope="module")
def facet_sphere():
    """5000 area-uniform samples of an icosphere's 1280 flat faces (rough, clean positions), the
    truth's normals interpolated from the vertices', and a basis."""
    v, f = shapes.icosphere(3)
    p, tri, bary = shapes.sample_mesh_surface(v, f, 5000, seed=0)
    normals = np.einsum("ni,nid->nd", bary, eg.mesh_vertex_normals(v, f)[f[tri]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return p, normals, eg.SpectralBasis.from_points(p, n_eigs=60)


def two_functions_against_truth(p, normals):
    """f1 = sin(2x) + z and f2 = cos(2y - x) at ``p`` (n, 2), and a function from gradients
    (n, 2, 3) to the mean angle (2,) of each (deg) against their ambient gradients projected on
    the planes of ``normals``."""
    f = np.c_[np.sin(2 * p[:, 0]) + p[:, 2], np.cos(2 * p[:, 1] - p[:, 0])]
    ambient = np.stack([np.c_[2 * np.cos(2 * p[:, 0]), np.zeros(len(p)), np.ones(len(p))],
                        np.c_[np.sin(2 * p[:, 1] - p[:, 0]), -2 * np.sin(2 * p[:, 1] - p[:, 0]), np.zeros(len(p))]], axis=1)
    truth = ambient - np.einsum("nmd,nd->nm", ambient, normals)[..., None] * normals[:, None, :]

    def mean_angle(g):
        cos = np.einsum("nmd,nmd->nm", g, truth) / (np.linalg.norm(g, axis=2) * np.linalg.norm(truth, axis=2))
        return np.degrees(np.arccos(np.clip(cos, -1, 1))).mean(axis=0)

    return f, mean_angle


def test_clean_functions_on_rough_positions_take_the_stencil_widths(facet_sphere):
    """Mean angle against the smooth surface's gradient: measured 0.38 and 0.34 deg (0.47 and
    0.54 with the reconstruction's part fitted over ten neighbours; the smoothing of the clean
    path on the same positions: 0.75 and 1.02 deg; fit_gradient at k = 15: 0.46 and 0.48)."""
    p, normals, basis = facet_sphere
    assert eg.gradient.pose_geometry_noise(basis).rough
    f, mean_angle = two_functions_against_truth(p, normals)
    g, _, scale = eg.gradient.adaptive_gradient(basis, f)
    assert scale.stencil is not None and scale.normals.shape == g.shape
    assert np.abs(np.einsum("nmd,nmd->nm", g, scale.normals)).max() <= 1e-9 * np.linalg.norm(g, axis=2).max()
    assert (mean_angle(g) <= [0.5, 0.5]).all()
    np.testing.assert_array_equal(scale.weights, 1.0)  # clean positions and f: the residual is all signal
    assert eg.gradient.adaptive_gradient(basis, f, k=10)[2].stencil is None  # a k given keeps the smoothing


def test_coarse_smooth_samples_keep_the_smoothing():
    """600 uniform samples of the ellipsoid of axes 1, 0.7, 0.5: a residual above SMOOTH_FRACTION
    of the spacing (0.32%) that grows like a smooth surface's; not rough, so the default is the
    smoothing's. Mean angle against the exact gradient measured 0.83 and 1.19 deg (the stencil
    widths, which the rough flag gave before it asked for the growth: 1.03 and 1.28 deg)."""
    axes = np.array([1.0, 0.7, 0.5])
    p = shapes.sample_sphere(600, "uniform", seed=0) * axes
    normals = p / axes**2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    basis = eg.SpectralBasis.from_points(p, n_eigs=100)
    noise = eg.gradient.pose_geometry_noise(basis)
    assert noise.clean and noise.sd >= eg.geometry_noise.SMOOTH_FRACTION * noise.spacing and not noise.rough
    f, mean_angle = two_functions_against_truth(p, normals)
    g, _, scale = eg.gradient.adaptive_gradient(basis, f)
    assert scale.stencil is None
    assert (mean_angle(g) <= [0.9, 1.25]).all()


def test_clean_and_noisy_functions_on_rough_positions_batch_equals_loop(facet_sphere):
    """A clean function (stencil widths) beside a noisy one (smoothing over the wider fits) in
    one call: each as alone; the noisy one's planes are the frames its fits use."""
    p, _, basis = facet_sphere
    f = np.c_[np.sin(2 * p[:, 0]) + p[:, 2], p[:, 1] + 0.05 * np.random.default_rng(1).standard_normal(len(p))]
    assert eg.gradient.wide_fit_share(basis, f).tolist() == [0.0, 1.0]
    g, F, scale = eg.gradient.adaptive_gradient(basis, f)
    for j in range(2):
        gj, Fj, sj = eg.gradient.adaptive_gradient(basis, f[:, j])
        np.testing.assert_allclose(g[:, j], gj, rtol=0, atol=1e-12 * np.abs(gj).max())
        np.testing.assert_allclose(F[:, j], Fj, rtol=0, atol=1e-12 * np.ptp(f[:, j]))
        assert np.abs(np.einsum("nd,nd->n", g[:, j], scale.normals[:, j])).max() <= 1e-9 * np.abs(gj).max()
    assert sj.stencil is None and sj.normals is None  # alone, the noisy function is smoothed in its frames
    assert scale.stencil[1] == eg.gradient.ADAPTIVE_K
    frames = eg.gradient.pose_neighbourhoods(basis, eg.gradient.ADAPTIVE_K)[0].frames
    np.testing.assert_allclose(scale.normals[:, 1], frames[:, :, 2], rtol=0, atol=1e-15)  # renormalised
