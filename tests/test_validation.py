"""Bad input to the numerical core: each case is a ``ValueError`` whose message names the problem
(checked with ``match=``), never a silent NaN and never another exception type."""

import numpy as np
import pytest

import eigengrad as eg
from eigengrad import shapes, validation


@pytest.fixture(scope="module")
def sphere():
    """The 162-vertex icosphere: small enough for every bad-input case to be quick."""
    return shapes.icosphere(2)


@pytest.fixture(scope="module")
def basis(sphere):
    return eg.SpectralBasis.from_points(sphere[0], n_eigs=10)


@pytest.fixture(scope="module")
def x(sphere):
    return sphere[0][:, 0].copy()


def with_value(a, row, col, value):
    """A float copy of ``a`` with one entry replaced (``col`` ignored for 1-D arrays)."""
    out = np.array(a, dtype=float)
    out[(row,) if out.ndim == 1 else (row, col)] = value
    return out


def shape_pattern(shape):
    """A regex for a shape tuple as Python prints it: ``(162,)``, ``(162, 2)``."""
    return r"\(" + r",\s*".join(str(s) for s in shape) + (r",\)" if len(shape) == 1 else r"\)")


# -- points ----------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(162,), (162, 2), (162, 4), (162, 3, 1)])
def test_points_of_the_wrong_shape(sphere, shape):
    bad = np.resize(sphere[0], shape)
    with pytest.raises(ValueError, match=r"shape \(n, 3\).*" + shape_pattern(shape)):
        eg.SpectralBasis.from_points(bad, n_eigs=5)


def test_points_that_are_not_numbers():
    with pytest.raises(ValueError, match="array of numbers.*could not convert"):
        eg.SpectralBasis.from_points([["a", "b", "c"]] * 20, n_eigs=5)


def test_ragged_points():
    with pytest.raises(ValueError, match="array of numbers"):
        eg.SpectralBasis.from_points([[1.0, 2.0, 3.0], [1.0, 2.0]], n_eigs=5)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("build", ["from_points", "voronoi_laplacian", "fit_gradient", "mesh"])
def test_points_with_nan_or_inf(sphere, value, build):
    v, f = sphere
    bad = with_value(v, 7, 1, value)
    calls = {
        "from_points": lambda: eg.SpectralBasis.from_points(bad, n_eigs=5),
        "voronoi_laplacian": lambda: eg.voronoi_laplacian(bad),
        "fit_gradient": lambda: eg.fit_gradient(bad, v[:, 0]),
        "mesh": lambda: eg.SpectralBasis.from_mesh(bad, f, n_eigs=5),
    }
    with pytest.raises(ValueError, match=r"NaN or Inf at 1 rows \(first: \[7\]\)"):
        calls[build]()


def test_fewer_points_than_neighbours(sphere):
    with pytest.raises(ValueError, match="need at least 12 points, got 8"):
        eg.SpectralBasis.from_points(sphere[0][:8], n_eigs=3)
    with pytest.raises(ValueError, match="k=15 neighbours need more than 15 points, got 10"):
        eg.fit_gradient(sphere[0][:10], sphere[0][:10, 0])


@pytest.mark.parametrize("n_eigs", [162, 500, 1, 0, -3])
def test_n_eigs_out_of_range(sphere, n_eigs):
    with pytest.raises(ValueError, match=rf"n_eigs must be between 2 and n - 1 = 161 .*got {n_eigs}"):
        eg.SpectralBasis.from_points(sphere[0], n_eigs=n_eigs)


@pytest.mark.parametrize("n_eigs", [10.0, "10", None, True])
def test_n_eigs_not_an_integer(sphere, n_eigs):
    with pytest.raises(ValueError, match="n_eigs must be an integer"):
        eg.SpectralBasis.from_points(sphere[0], n_eigs=n_eigs)


def test_collinear_points():
    s = np.linspace(0.0, 1.0, 50)
    line = np.c_[s, 2.0 * s, -s + 3.0]
    with pytest.raises(ValueError, match="50 points are collinear"):
        eg.SpectralBasis.from_points(line, n_eigs=5)
    with pytest.raises(ValueError, match="collinear"):
        eg.fit_gradient(line, s)


def test_all_points_equal():
    with pytest.raises(ValueError, match="all 50 points coincide"):
        eg.SpectralBasis.from_points(np.full((50, 3), 2.5), n_eigs=5)


def test_duplicate_points(sphere):
    v = sphere[0]
    dup = np.vstack([v, v[[3, 40]]])
    for call in (lambda: eg.SpectralBasis.from_points(dup, n_eigs=5), lambda: eg.voronoi_laplacian(dup)):
        with pytest.raises(ValueError, match=r"4 duplicated points \(first rows: \[3, 40, 162, 163\]\)"):
            call()


def test_duplicates_are_relative_to_the_scale(sphere):
    """Two points 1e-9 apart on a sphere of radius 1e-6 are distinct at that scale: no error."""
    v = sphere[0] * 1e-6
    near = np.vstack([v, v[:1] + [1e-9, 0.0, 0.0]])
    basis = eg.SpectralBasis.from_points(near, n_eigs=5)
    assert np.isfinite(basis.eigenvectors).all()


# -- faces -----------------------------------------------------------------------------------

@pytest.mark.parametrize("extra, message", [
    ([0, 1, 162], r"out of range \[0, 162\): min 0, max 162"),
    ([0, 1, -1], r"out of range \[0, 162\): min -1, max 161"),
    ([0, 1, 1], r"1 triangles with a repeated vertex \(first: \[320\]\)"),
])
@pytest.mark.parametrize("call", ["from_mesh", "mesh_laplacian", "mesh_gradient"])
def test_bad_faces(sphere, extra, message, call):
    v, f = sphere
    bad = np.vstack([f, extra])
    calls = {
        "from_mesh": lambda: eg.SpectralBasis.from_mesh(v, bad, n_eigs=5),
        "mesh_laplacian": lambda: eg.mesh_laplacian(v, bad),
        "mesh_gradient": lambda: eg.mesh_gradient(v, bad, v[:, 0]),
    }
    with pytest.raises(ValueError, match=message):
        calls[call]()


def test_faces_of_non_integer_floats(sphere):
    v, f = sphere
    with pytest.raises(ValueError, match="integer vertex indices.*float64"):
        eg.SpectralBasis.from_mesh(v, f + 0.5, n_eigs=5)
    with pytest.raises(ValueError, match="integer vertex indices"):
        eg.SpectralBasis.from_mesh(v, np.where(f == 0, np.nan, f.astype(float)), n_eigs=5)


def test_faces_of_integral_floats_are_accepted(sphere):
    v, f = sphere
    a = eg.SpectralBasis.from_mesh(v, f.astype(float), n_eigs=5)
    b = eg.SpectralBasis.from_mesh(v, f, n_eigs=5)
    np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)
    np.testing.assert_array_equal(a.faces, f)


def test_faces_that_are_not_triangles(sphere):
    v, f = sphere
    with pytest.raises(ValueError, match=r"shape \(m, 3\) \(triangles\), got array of shape \(320, 4\)"):
        eg.SpectralBasis.from_mesh(v, np.c_[f, f[:, 0]], n_eigs=5)
    with pytest.raises(ValueError, match="got no triangles"):
        eg.SpectralBasis.from_mesh(v, np.zeros((0, 3), int), n_eigs=5)


def test_vertices_in_no_triangle(sphere):
    v, f = sphere
    with pytest.raises(ValueError, match=r"1 vertices belong to no triangle.*\[162\]"):
        eg.SpectralBasis.from_mesh(np.vstack([v, [[2.0, 2.0, 2.0]]]), f, n_eigs=5)


def test_mesh_with_only_flat_triangles():
    s = np.linspace(0.0, 1.0, 12)
    # Two skew lines: the vertices span 3-D, but every triangle lies on one line.
    v = np.vstack([np.c_[s, 0 * s, 0 * s], np.c_[0 * s, s, 0 * s + 1.0]])
    i = np.arange(10)
    faces = np.vstack([np.c_[i, i + 1, i + 2], np.c_[i, i + 1, i + 2] + 12])
    with pytest.raises(ValueError, match="all 20 triangles have zero area"):
        eg.SpectralBasis.from_mesh(v, faces, n_eigs=5)


# -- functions -------------------------------------------------------------------------------

@pytest.mark.parametrize("call", ["eigen_gradient", "magnitude", "paper_magnitude", "reconstruct",
                                  "fit_gradient", "mesh_gradient"])
def test_function_of_the_wrong_length_or_with_nan(sphere, basis, x, call):
    v, f = sphere
    calls = {
        "eigen_gradient": lambda g: eg.eigen_gradient(basis, g),
        "magnitude": lambda g: eg.eigen_gradient_magnitude(basis, g),
        "paper_magnitude": lambda g: eg.eigen_gradient_magnitude(basis, g, method="paper"),
        "reconstruct": lambda g: basis.reconstruct(g),
        "fit_gradient": lambda g: eg.fit_gradient(v, g),
        "mesh_gradient": lambda g: eg.mesh_gradient(v, f, g),
    }
    with pytest.raises(ValueError, match=r"shape \(162,\) or \(162, m\).*got array of shape \(161,\)"):
        calls[call](x[:-1])
    with pytest.raises(ValueError, match=r"shape \(162,\) or \(162, m\).*\(162, 1, 1\)"):
        calls[call](x[:, None, None])
    with pytest.raises(ValueError, match=r"NaN or Inf at 1 points \(first: \[4\]\)"):
        calls[call](with_value(x, 4, None, np.nan))
    with pytest.raises(ValueError, match=r"NaN or Inf at 2 points \(first: \[4, 9\]\)"):
        calls[call](with_value(with_value(np.c_[x, x], 4, 1, np.inf), 9, 0, -np.inf))
    with pytest.raises(ValueError, match="array of numbers"):
        calls[call](["a"] * 162)
    with pytest.raises(ValueError, match="zero functions"):
        calls[call](np.zeros((162, 0)))


# -- counts, neighbours, widths --------------------------------------------------------------

@pytest.mark.parametrize("method", ["chain", "paper"])
@pytest.mark.parametrize("kw, message", [
    ({"n_function": 8, "n_embed": 5}, "n_function must be between 1 and n_embed=5, got 8"),
    ({"n_embed": 11}, "n_embed must be between 2 and the basis' 10 eigenpairs, got 11"),
    ({"n_function": 11}, "n_function must be between 1 and n_embed=10, got 11"),
    ({"n_function": 0}, "n_function must be between 1 and n_embed=10, got 0"),
    ({"n_function": 1, "n_embed": 1}, "n_embed must be between 2 .* got 1"),
    ({"n_function": 3.0}, r"n_function must be an integer or None, got 3\.0"),
    ({"n_embed": "4"}, "n_embed must be an integer or None, got '4'"),
])
def test_counts(basis, x, method, kw, message):
    with pytest.raises(ValueError, match=message):
        eg.eigen_gradient(basis, x, method=method, **kw)
    with pytest.raises(ValueError, match=message):
        eg.eigen_gradient_magnitude(basis, x, method=method, **kw)


@pytest.mark.parametrize("k, message", [
    (0, "k must be at least 1, got 0"),
    (-1, "k must be at least 1, got -1"),
    (10.0, r"k must be an integer, got 10\.0"),
    (True, "k must be an integer, got True"),
    ("10", "k must be an integer, got '10'"),
    (162, "k=162 neighbours need more than 162 points, got 162"),
])
@pytest.mark.parametrize("call", ["eigen_gradient", "paper", "magnitude", "fit_gradient", "smoothness"])
def test_bad_k(sphere, basis, x, k, message, call):
    v = sphere[0]
    calls = {
        "eigen_gradient": lambda: eg.eigen_gradient(basis, x, k=k),
        "paper": lambda: eg.eigen_gradient(basis, x, k=k, method="paper"),
        "magnitude": lambda: eg.eigen_gradient_magnitude(basis, x, k=k),
        "fit_gradient": lambda: eg.fit_gradient(v, x, k=k),
        "smoothness": lambda: eg.smoothness(v, v, k=k),
    }
    with pytest.raises(ValueError, match=message):
        calls[call]()


def test_quadratic_fit_needs_five_neighbours(sphere, x):
    with pytest.raises(ValueError, match="quadratic fit needs k >= 5 neighbours, got k=3"):
        eg.fit_gradient(sphere[0], x, k=3)


@pytest.mark.parametrize("method, k", [("chain", 1), ("chain", 2), ("chain", 4), ("paper", 1), ("paper", 2)])
def test_too_few_neighbours_for_the_tangent_fits(basis, x, method, k):
    """A quadratic through a point and k < 5 neighbours is underdetermined (the chain rule
    estimate), and the paper's 2 x 2 map of D Phi needs more than 2 offsets."""
    with pytest.raises(ValueError, match=rf"\bk\b.*{k}"):
        eg.eigen_gradient(basis, x, k=k, method=method)


def test_smallest_k_of_each_method_works(basis, x):
    for method, k in (("chain", 5), ("paper", 3)):
        assert np.isfinite(eg.eigen_gradient(basis, x, k=k, method=method)).all()


@pytest.mark.parametrize("h", [0, -1.0, np.nan, np.inf, "wide", "1"])
@pytest.mark.parametrize("call", ["from_points", "from_mesh", "voronoi_laplacian", "mesh_laplacian"])
def test_bad_h(sphere, h, call):
    v, f = sphere
    calls = {
        "from_points": lambda: eg.SpectralBasis.from_points(v, n_eigs=5, h=h),
        "from_mesh": lambda: eg.SpectralBasis.from_mesh(v, f, n_eigs=5, h=h),
        "voronoi_laplacian": lambda: eg.voronoi_laplacian(v, h=h),
        "mesh_laplacian": lambda: eg.mesh_laplacian(v, f, h=h),
    }
    with pytest.raises(ValueError, match=r"h must be a (finite )?positive number"):
        calls[call]()


def test_bad_per_point_h(sphere):
    v = sphere[0]
    with pytest.raises(ValueError, match=r"per-point h must be \(162,\).*shape \(3,\)"):
        eg.voronoi_laplacian(v, h=np.ones(3))
    with pytest.raises(ValueError, match=r"per-point h must be \(162,\) finite positive"):
        eg.voronoi_laplacian(v, h=with_value(np.full(162, 0.01), 5, None, -1.0))


def test_h_too_small_for_any_neighbour(sphere):
    v = sphere[0]
    try:
        basis = eg.SpectralBasis.from_points(v, n_eigs=5, h=1e-8)
    except ValueError as exc:
        assert "h" in str(exc)
        return
    assert basis.eigenvalues[1] > 0, f"no error, but eigenvalues {basis.eigenvalues}"


@pytest.mark.parametrize("t", [0, -1.0, np.nan, np.inf, "soon"])
def test_bad_t(basis, x, t):
    with pytest.raises(ValueError, match=r"t must be a (finite )?positive number"):
        eg.eigen_gradient(basis, x, t=t, method="paper")
    with pytest.raises(ValueError, match=r"t must be a (finite )?positive number"):
        eg.eigen_gradient_magnitude(basis, x, t=t, method="paper")


def test_bad_truncation_solver_method_progress(sphere, basis, x):
    v = sphere[0]
    with pytest.raises(ValueError, match=r"truncation must be in \(0, 1\), got 2"):
        eg.voronoi_laplacian(v, truncation=2)
    with pytest.raises(ValueError, match="truncation must be a finite positive number"):
        eg.SpectralBasis.from_points(v, n_eigs=5, truncation=0)
    with pytest.raises(ValueError, match="solver must be .*got 'fast'"):
        eg.SpectralBasis.from_points(v, n_eigs=5, solver="fast")
    with pytest.raises(ValueError, match=r"method must be one of \('chain', 'paper'\), got 'exact'"):
        eg.eigen_gradient(basis, x, method="exact")
    with pytest.raises(ValueError, match="progress must be None, a callable.*got 3"):
        eg.SpectralBasis.from_points(v, n_eigs=5, progress=3)


def test_deformed_pose_of_the_wrong_shape_or_with_nan(sphere, basis, x):
    v = sphere[0]
    with pytest.raises(ValueError, match=r"basis' shape \(162, 3\), got \(161, 3\)"):
        eg.eigen_gradient(basis, x, points=v[:-1])
    with pytest.raises(ValueError, match=r"NaN or Inf at 1 rows \(first: \[3\]\)"):
        eg.eigen_gradient(basis, x, points=with_value(v, 3, 0, np.nan))


# -- baselines -------------------------------------------------------------------------------

def test_smoothness_and_smoothing_inputs(sphere, x):
    v = sphere[0]
    with pytest.raises(ValueError, match=r"vectors must have the points' shape \(162, 3\), got array of shape \(161, 3\)"):
        eg.smoothness(v, v[:-1])
    with pytest.raises(ValueError, match="vectors contains NaN or Inf at 1 points"):
        eg.smoothness(v, with_value(v, 0, 0, np.nan))
    with pytest.raises(ValueError, match="iterations must be a non-negative integer, got -1"):
        eg.laplace_smoothing(v, x, iterations=-1)
    with pytest.raises(ValueError, match=r"iterations must be a non-negative integer, got 2\.5"):
        eg.laplace_smoothing(v, x, iterations=2.5)
    for step in (0, 2, -0.5):
        with pytest.raises(ValueError, match=rf"step must be in \(0, 1\], got {step}"):
            eg.laplace_smoothing(v, x, step=step)
    with pytest.raises(ValueError, match=r"values must have shape \(162,\)"):
        eg.laplace_smoothing(v, x[:-1])


def test_smoothing_step_that_is_not_a_number(sphere, x):
    with pytest.raises(ValueError, match="step"):
        eg.laplace_smoothing(sphere[0], x, step="a")


# -- the checks themselves -------------------------------------------------------------------

def test_check_points_returns_contiguous_float64():
    p = np.random.default_rng(0).integers(-50, 50, size=(12, 6)).astype(np.int32)[:, ::2]
    out = validation.check_points(p)
    assert out.dtype == np.float64 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, p)


def test_check_function_reports_single():
    a, single = validation.check_function(np.arange(5.0), 5)
    assert single and a.shape == (5, 1)
    a, single = validation.check_function(np.ones((5, 2)), 5)
    assert not single and a.shape == (5, 2)


def test_check_counts_defaults():
    assert validation.check_counts(None, None, 30) == (30, 30)
    assert validation.check_counts(None, 12, 30) == (12, 12)
    assert validation.check_counts(5, None, 30) == (5, 30)
    assert validation.check_counts(np.int64(4), np.int32(9), 30) == (4, 9)


# -- input types -----------------------------------------------------------------------------

def test_empty_inputs(sphere):
    with pytest.raises(ValueError, match="need at least 12 points, got 0"):
        eg.SpectralBasis.from_points(np.zeros((0, 3)), n_eigs=5)
    with pytest.raises(ValueError, match="need at least 4 points, got 0"):
        eg.fit_gradient(np.zeros((0, 3)), [])


def test_other_number_types_are_converted(sphere, basis, x):
    v = sphere[0]
    v32 = v.astype(np.float32)
    a = eg.SpectralBasis.from_points(v32, n_eigs=5)
    b = eg.SpectralBasis.from_points(v32.astype(np.float64).tolist(), n_eigs=5)
    np.testing.assert_array_equal(a.eigenvectors, b.eigenvectors)
    steps = np.round(10 * x).astype(np.int32)
    np.testing.assert_array_equal(eg.eigen_gradient(basis, steps), eg.eigen_gradient(basis, steps.astype(float)))
    np.testing.assert_array_equal(eg.eigen_gradient(basis, list(x)), eg.eigen_gradient(basis, x))


def test_complex_input(sphere, basis, x):
    v = sphere[0]
    with pytest.raises(ValueError, match="complex"):
        eg.eigen_gradient(basis, x + 1j * v[:, 1])
    with pytest.raises(ValueError, match="complex"):
        eg.SpectralBasis.from_points(v + 1j * v, n_eigs=5)


def test_diffusion_time_that_overflows(basis, x):
    with pytest.raises(ValueError, match=r"\bt\b"):
        eg.eigen_gradient(basis, x, t=1e4, method="paper")
