"""eigengrad.open3d_ext: the four kinds of Open3D geometry give the core's results, results
are stored as tensor attributes that survive PLY, drawable geometry has the right sizes and
colours, and bad input is refused without touching the geometry."""

import os
import subprocess
import sys

import numpy as np
import pytest

o3d = pytest.importorskip("open3d")

import eigengrad as eg  # noqa: E402
from eigengrad import open3d_ext as eo3d  # noqa: E402
from eigengrad import pipeline, shapes  # noqa: E402
from eigengrad.critical import critical_points as core_critical_points  # noqa: E402
from eigengrad.jacobi import jacobi_set as core_jacobi_set  # noqa: E402

N_EIGS = 30
EXAMPLE = os.path.join(os.path.dirname(__file__), os.pardir, "open3d_ext", "examples",
                       "bunny_critical_points.py")


@pytest.fixture(scope="module")
def sphere(small_icosphere):
    v, f = small_icosphere
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


@pytest.fixture(scope="module")
def point_basis(sphere):
    return eg.SpectralBasis.from_points(sphere[0], n_eigs=N_EIGS)


@pytest.fixture(scope="module")
def mesh_basis(sphere):
    return eg.SpectralBasis.from_mesh(sphere[0], sphere[1], n_eigs=N_EIGS)


def legacy_cloud(points, normals=None):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


def legacy_mesh(points, faces):
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(points), o3d.utility.Vector3iVector(faces))


def tensor_cloud(points, dtype=np.float64):
    return o3d.t.geometry.PointCloud(o3d.core.Tensor(points.astype(dtype)))


def tensor_mesh(points, faces, dtype=np.float64):
    return o3d.t.geometry.TriangleMesh(o3d.core.Tensor(points.astype(dtype)), o3d.core.Tensor(faces))


def geometry_of(kind, sphere, dtype=np.float64):
    v, f = sphere
    return {"legacy_cloud": lambda: legacy_cloud(v),
            "legacy_mesh": lambda: legacy_mesh(v, f),
            "tensor_cloud": lambda: tensor_cloud(v, dtype),
            "tensor_mesh": lambda: tensor_mesh(v, f, dtype)}[kind]()


KINDS = ["legacy_cloud", "legacy_mesh", "tensor_cloud", "tensor_mesh"]


# -- gradients ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_gradient_equals_core(kind, sphere, point_basis, mesh_basis):
    v, _ = sphere
    f = v[:, 0] * v[:, 1] + v[:, 2] ** 2
    geometry = geometry_of(kind, sphere)
    grad = eo3d.eigen_gradient(geometry, f, n_eigs=N_EIGS, n_function=20)
    basis = mesh_basis if "mesh" in kind else point_basis
    np.testing.assert_allclose(grad, eg.eigen_gradient(basis, f, n_function=20), rtol=1e-10, atol=1e-12)
    # Meshes use the mesh-Laplace basis, clouds the Voronoi-Laplace one.
    assert eo3d.spectral_basis(geometry, N_EIGS).kind == ("mesh" if "mesh" in kind else "points")


def test_gradient_matches_analytic_surface_gradient(sphere):
    v, _ = sphere
    grad = eo3d.eigen_gradient(tensor_cloud(v), "x", n_eigs=N_EIGS)
    exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], v)
    # 642 points, 30 eigenpairs, |grad x| <= 1: measured max errors 1.7e-3 to 5.5e-3 across
    # the core's choices of kernel width.
    assert np.abs(grad - exact).max() < 1e-2


def test_float32_positions_give_the_core_result_on_the_same_positions(sphere):
    v, _ = sphere
    cloud = tensor_cloud(v, np.float32)
    grad = eo3d.eigen_gradient(cloud, "z", n_eigs=N_EIGS)
    p32 = v.astype(np.float32).astype(np.float64)
    basis = eg.SpectralBasis.from_points(p32, n_eigs=N_EIGS)
    np.testing.assert_allclose(grad, eg.eigen_gradient(basis, p32[:, 2]), rtol=1e-10, atol=1e-12)


def test_values_by_attribute_coordinate_or_tensor(sphere, point_basis):
    v, _ = sphere
    f = np.sin(3 * v[:, 0]) + v[:, 1]
    reference = eg.eigen_gradient(point_basis, f)
    cloud = tensor_cloud(v)
    cloud.point["scalar"] = o3d.core.Tensor(f)
    cloud.point["column"] = o3d.core.Tensor(f[:, None])
    for values in ("scalar", "column", o3d.core.Tensor(f), f.tolist()):
        np.testing.assert_allclose(eo3d.eigen_gradient(cloud, values, basis=point_basis, store=False),
                                   reference, rtol=1e-10, atol=1e-12)
    # Coordinate names work on every kind of geometry.
    np.testing.assert_allclose(eo3d.eigen_gradient(legacy_cloud(v), "Y", basis=point_basis),
                               eg.eigen_gradient(point_basis, v[:, 1]), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("kind", ["tensor_cloud", "tensor_mesh"])
def test_stored_attributes(kind, dtype, sphere):
    geometry = geometry_of(kind, sphere, dtype)
    grad = eo3d.eigen_gradient(geometry, "z", n_eigs=N_EIGS)
    attrs = geometry.point if kind == "tensor_cloud" else geometry.vertex
    positions = attrs["positions"]
    stored_g, stored_m = attrs[eo3d.GRADIENT_ATTRIBUTE], attrs[eo3d.MAGNITUDE_ATTRIBUTE]
    for tensor in (stored_g, stored_m):
        assert tensor.dtype == positions.dtype
        assert tensor.device == positions.device
    assert tuple(stored_g.shape) == grad.shape and tuple(stored_m.shape) == (grad.shape[0], 1)
    tol = 1e-6 if dtype == np.float32 else 1e-14
    np.testing.assert_allclose(stored_g.numpy(), grad, atol=tol)
    np.testing.assert_allclose(stored_m.numpy()[:, 0], np.linalg.norm(grad, axis=1), atol=tol)
    np.testing.assert_allclose(eo3d.stored_gradient(geometry), grad, atol=tol)


def test_legacy_geometry_is_not_modified(sphere):
    cloud = legacy_cloud(sphere[0])
    eo3d.eigen_gradient(cloud, "x", n_eigs=N_EIGS)
    assert not cloud.has_colors() and not cloud.has_normals()
    np.testing.assert_array_equal(np.asarray(cloud.points), sphere[0])


def test_ply_round_trip(tmp_path, sphere):
    cloud = tensor_cloud(sphere[0])
    grad = eo3d.eigen_gradient(cloud, "x", n_eigs=N_EIGS)
    path = str(tmp_path / "gradient.ply")
    assert o3d.t.io.write_point_cloud(path, cloud)
    back = o3d.t.io.read_point_cloud(path)
    # Open3D splits the (n, 3) attribute into three columns.
    assert {f"{eo3d.GRADIENT_ATTRIBUTE}_{i}" for i in range(3)} <= set(back.point)
    np.testing.assert_array_equal(eo3d.stored_gradient(back), grad)
    np.testing.assert_array_equal(back.point[eo3d.MAGNITUDE_ATTRIBUTE].numpy()[:, 0], np.linalg.norm(grad, axis=1))
    np.testing.assert_array_equal(back.point.positions.numpy(), sphere[0])


# -- reuse -------------------------------------------------------------------------------------

def test_basis_is_cached_and_reused(sphere):
    cloud = legacy_cloud(sphere[0])
    eo3d.clear_cache()
    basis = eo3d.spectral_basis(cloud, N_EIGS)
    assert eo3d.spectral_basis(tensor_cloud(sphere[0]), N_EIGS) is basis
    np.testing.assert_array_equal(basis.points, sphere[0])
    f = sphere[0][:, 2] ** 2
    np.testing.assert_array_equal(eo3d.eigen_gradient(cloud, f, basis=basis), eg.eigen_gradient(basis, f))


def test_a_deformed_pose_reuses_the_basis(sphere, point_basis):
    v, _ = sphere
    c, s = np.cos(0.7), np.sin(0.7)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pose = v @ rotation.T
    grad = eo3d.eigen_gradient(legacy_cloud(pose), v[:, 0], basis=point_basis)
    np.testing.assert_allclose(grad, eg.eigen_gradient(point_basis, v[:, 0], points=pose), rtol=1e-10, atol=1e-12)
    # The tangent planes come from the pose: the field turns with the shape.
    rest = eg.eigen_gradient(point_basis, v[:, 0])
    assert np.abs(grad - rest).max() > 0.1
    assert np.median(np.linalg.norm(grad - rest @ rotation.T, axis=1)) < 1e-6


# -- drawing -----------------------------------------------------------------------------------

def test_gradient_lineset_sizes_and_geometry(sphere):
    v, _ = sphere
    cloud = tensor_cloud(v)
    grad = eo3d.eigen_gradient(cloud, "x", n_eigs=N_EIGS)
    n = v.shape[0]
    for lineset in (eo3d.gradient_lineset(cloud, grad), eo3d.gradient_lineset(cloud)):
        points, lines, colors = (np.asarray(a) for a in (lineset.points, lineset.lines, lineset.colors))
        assert points.shape == (2 * n, 3) and lines.shape == (n, 2) and colors.shape == (n, 3)
        np.testing.assert_array_equal(lines, np.column_stack([np.arange(n), n + np.arange(n)]))
        starts, ends, _ = pipeline.gradient_segments(v, grad)
        np.testing.assert_allclose(points[:n], starts)
        np.testing.assert_allclose(points[n:], ends)
    # Segments point along the gradient; the longest is the given scale.
    lineset = eo3d.gradient_lineset(cloud, grad, scale=0.25)
    points = np.asarray(lineset.points)
    seg = points[n:] - points[:n]
    assert np.linalg.norm(seg, axis=1).max() == pytest.approx(0.25)
    np.testing.assert_allclose(seg, grad * 0.25 / np.linalg.norm(grad, axis=1).max(), atol=1e-12)


def test_gradient_lineset_colors(sphere):
    v, _ = sphere
    grad = eo3d.eigen_gradient(legacy_cloud(v), "x", n_eigs=N_EIGS)
    magnitude = np.linalg.norm(grad, axis=1)
    colors = np.asarray(eo3d.gradient_lineset(legacy_cloud(v), grad).colors)
    assert ((colors >= 0) & (colors <= 1)).all()
    # The strongest segment gets the top of the ramp (viridis yellow), the weakest the darkest.
    np.testing.assert_allclose(colors[np.argmax(magnitude)], [0.993, 0.906, 0.144])
    brightness = colors.sum(axis=1)
    assert brightness[np.argmin(magnitude)] == brightness.min()
    # A matplotlib colormap by name gives matplotlib's colours.
    matplotlib = pytest.importorskip("matplotlib")
    named = np.asarray(eo3d.gradient_lineset(legacy_cloud(v), grad, colors="plasma").colors)
    np.testing.assert_allclose(named, matplotlib.colormaps["plasma"](magnitude / magnitude.max())[:, :3])
    single = np.asarray(eo3d.gradient_lineset(legacy_cloud(v), grad, colors=(1, 0, 0)).colors)
    np.testing.assert_array_equal(single, np.tile([1.0, 0.0, 0.0], (v.shape[0], 1)))


def test_gradient_lineset_bad_input(sphere):
    v, _ = sphere
    cloud = legacy_cloud(v)
    grad = np.zeros_like(v)
    with pytest.raises(ValueError, match="shape"):
        eo3d.gradient_lineset(cloud, grad[:-1])
    with pytest.raises(ValueError, match="unknown colormap"):
        eo3d.gradient_lineset(cloud, grad, colors="no-such-map")
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        eo3d.gradient_lineset(cloud, grad, colors=(255, 0, 0))
    with pytest.raises(ValueError, match="only tensor geometry"):
        eo3d.gradient_lineset(cloud)
    with pytest.raises(ValueError, match="no 'eigengrad_gradient' attribute"):
        eo3d.gradient_lineset(tensor_cloud(v))


# -- critical points and Jacobi sets ------------------------------------------------------------

@pytest.mark.parametrize("kind", KINDS)
def test_critical_points_equal_core(kind, sphere, point_basis, mesh_basis):
    v, _ = sphere
    geometry = geometry_of(kind, sphere)
    basis = mesh_basis if "mesh" in kind else point_basis
    result = eo3d.critical_points(geometry, "z", n_eigs=N_EIGS)
    core = core_critical_points(basis, v[:, 2])
    np.testing.assert_array_equal(result.indices, core.indices)
    np.testing.assert_array_equal(result.kinds, core.kinds)
    np.testing.assert_array_equal(result.labels, core.labels)
    # The height on a sphere: one minimum at the south pole, one maximum at the north pole.
    assert sorted(result.kinds.tolist()) == ["maximum", "minimum"]
    np.testing.assert_allclose(result.positions[result.kinds == "maximum"], [[0, 0, 1]], atol=1e-12)
    cloud = result.point_cloud
    np.testing.assert_array_equal(np.asarray(cloud.points), v[result.indices])
    expected = [eo3d.KIND_COLORS[kind] for kind in result.kinds]
    np.testing.assert_allclose(np.asarray(cloud.colors), expected)
    # The rule reaches the core (a noisy function, where the two rules differ).
    noisy = v[:, 0] * v[:, 1] * v[:, 2] + 0.3 * np.random.default_rng(0).normal(size=v.shape[0])
    literal = core_critical_points(basis, noisy, rule="magnitude")
    assert not np.array_equal(literal.labels, core_critical_points(basis, noisy).labels)
    np.testing.assert_array_equal(eo3d.critical_points(geometry, noisy, n_eigs=N_EIGS, rule="magnitude").labels,
                                  literal.labels)


def test_critical_points_with_saddles_colour_by_kind(sphere, point_basis):
    v, _ = sphere
    f = v[:, 0] ** 2 - v[:, 1] ** 2  # saddles at the poles, extrema on the equator
    result = eo3d.critical_points(legacy_cloud(v), f, basis=point_basis)
    core = core_critical_points(point_basis, f)
    np.testing.assert_array_equal(result.indices, core.indices)
    assert {"minimum", "saddle", "maximum"} <= set(result.kinds.tolist())
    colors = np.asarray(result.point_cloud.colors)
    for kind, rgb in eo3d.KIND_COLORS.items():
        np.testing.assert_allclose(colors[result.kinds == kind], np.tile(rgb, (result.count(kind), 1)))


def _check_jacobi_drawables(result, points):
    np.testing.assert_array_equal(np.asarray(result.point_cloud.points), points[result.indices])
    lineset = result.line_set
    np.testing.assert_array_equal(np.asarray(lineset.points), points[result.indices])
    lines = np.asarray(lineset.lines)
    expected_segments = sum(max(len(p) - 1, 0) for p in result.polylines)
    assert lines.shape == (expected_segments, 2) and np.asarray(lineset.colors).shape == (expected_segments, 3)
    # Each line joins consecutive points of a polyline.
    joined = result.indices[lines]
    consecutive = {tuple(pair) for p in result.polylines for pair in zip(p[:-1], p[1:])}
    assert {tuple(pair) for pair in joined.tolist()} == consecutive


@pytest.mark.parametrize("kind", KINDS)
def test_jacobi_set_equals_core(kind, sphere, point_basis, mesh_basis):
    v, _ = sphere
    geometry = geometry_of(kind, sphere)
    basis = mesh_basis if "mesh" in kind else point_basis
    result = eo3d.jacobi_set(geometry, "x", "y", n_eigs=N_EIGS)
    core = core_jacobi_set(basis, v[:, 0], v[:, 1])
    np.testing.assert_array_equal(result.indices, core.indices)
    np.testing.assert_allclose(result.kappa, core.kappa, rtol=1e-10, atol=1e-12)
    # grad x, grad y and the outward normal: kappa = z, the set is the equator.
    assert result.indices.size > 0
    assert np.abs(v[result.indices, 2]).max() < 2 * point_basis.d0
    _check_jacobi_drawables(result, v)


def test_jacobi_set_uses_the_geometrys_normals(sphere, point_basis):
    v, _ = sphere
    inward = -v
    cloud = legacy_cloud(v, normals=inward)
    result = eo3d.jacobi_set(cloud, "x", "y", basis=point_basis)
    core = core_jacobi_set(point_basis, v[:, 0], v[:, 1], normals=inward)
    np.testing.assert_allclose(result.kappa, core.kappa, rtol=1e-10, atol=1e-12)
    # Inward normals flip the sign of kappa.
    np.testing.assert_allclose(result.kappa, -core_jacobi_set(point_basis, v[:, 0], v[:, 1], normals=v).kappa,
                               rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(result.indices, core.indices)
    # Without them the core orients its own normals (outwards on this closed surface).
    outward = core_jacobi_set(point_basis, v[:, 0], v[:, 1]).kappa
    ignored = eo3d.jacobi_set(cloud, "x", "y", basis=point_basis, normals=None)
    np.testing.assert_allclose(ignored.kappa, outward, rtol=1e-10, atol=1e-12)
    tensor = tensor_cloud(v)
    tensor.point["normals"] = o3d.core.Tensor(inward)
    np.testing.assert_allclose(eo3d.jacobi_set(tensor, "x", "y", basis=point_basis).kappa, core.kappa,
                               rtol=1e-10, atol=1e-12)


# -- bad input ---------------------------------------------------------------------------------

@pytest.mark.parametrize("empty", [o3d.geometry.PointCloud, o3d.geometry.TriangleMesh,
                                   o3d.t.geometry.PointCloud, o3d.t.geometry.TriangleMesh])
def test_empty_geometry(empty):
    with pytest.raises(ValueError, match="is empty"):
        eo3d.eigen_gradient(empty(), np.zeros(0))


def test_not_a_geometry(sphere):
    with pytest.raises(ValueError, match="must be one of open3d.geometry.PointCloud.*got numpy.ndarray"):
        eo3d.eigen_gradient(sphere[0], sphere[0][:, 0])


def test_nan_positions(sphere):
    v = sphere[0].copy()
    v[7] = np.nan
    with pytest.raises(ValueError, match=r"geometry positions contain NaN or Inf at 1 rows \(first: \[7\]\)"):
        eo3d.eigen_gradient(legacy_cloud(v), "x")


def test_wrong_length_values(sphere):
    n = sphere[0].shape[0]
    with pytest.raises(ValueError, match=rf"one value per point, shape \({n},\).*got shape \({n - 1},\)"):
        eo3d.eigen_gradient(legacy_cloud(sphere[0]), np.zeros(n - 1))
    with pytest.raises(ValueError, match=r"got shape \(642, 2\)"):
        eo3d.critical_points(legacy_cloud(sphere[0]), np.zeros((n, 2)))


def test_nan_values(sphere):
    f = sphere[0][:, 0].copy()
    f[3] = np.inf
    with pytest.raises(ValueError, match="NaN or Inf"):
        eo3d.eigen_gradient(legacy_cloud(sphere[0]), f)


def test_missing_attribute_name(sphere):
    cloud = tensor_cloud(sphere[0])
    cloud.point["temperature"] = o3d.core.Tensor(sphere[0][:, :1])
    with pytest.raises(ValueError, match=r"no point attribute 'pressure' \(its attributes: \['temperature'\]"):
        eo3d.eigen_gradient(cloud, "pressure")
    with pytest.raises(ValueError, match="legacy Open3D geometry has no named attributes, got 'pressure'"):
        eo3d.eigen_gradient(legacy_cloud(sphere[0]), "pressure")
    with pytest.raises(ValueError, match="g: the geometry has no point attribute 'pressure'"):
        eo3d.jacobi_set(cloud, "temperature", "pressure")


def test_bad_basis(sphere, point_basis):
    with pytest.raises(ValueError, match="basis was built on 642 points, but the geometry has 641"):
        eo3d.eigen_gradient(legacy_cloud(sphere[0][:-1]), "x", basis=point_basis)
    with pytest.raises(ValueError, match="must be an eigengrad.SpectralBasis.*got str"):
        eo3d.eigen_gradient(legacy_cloud(sphere[0]), "x", basis="basis.npz")


def test_errors_leave_tensor_geometry_unchanged(sphere, point_basis):
    v, _ = sphere
    cloud = tensor_cloud(v)
    cloud.point["f"] = o3d.core.Tensor(v[:, :1])
    before = set(cloud.point)
    for call in (lambda: eo3d.eigen_gradient(cloud, np.zeros(3), basis=point_basis),
                 lambda: eo3d.eigen_gradient(cloud, "f", basis=point_basis, n_function=N_EIGS + 1),
                 lambda: eo3d.eigen_gradient(cloud, "f", basis=point_basis, k=v.shape[0])):
        with pytest.raises(ValueError):
            call()
        assert set(cloud.point) == before
    # A successful call replaces earlier results in one go.
    eo3d.eigen_gradient(cloud, "f", basis=point_basis)
    first = cloud.point[eo3d.GRADIENT_ATTRIBUTE].numpy().copy()
    with pytest.raises(ValueError):
        eo3d.eigen_gradient(cloud, "f", basis=point_basis, method="nope")
    np.testing.assert_array_equal(cloud.point[eo3d.GRADIENT_ATTRIBUTE].numpy(), first)


def test_bad_normals_argument(sphere, point_basis):
    with pytest.raises(ValueError, match=r"normals must have shape \(642, 3\), got \(3,\)"):
        eo3d.jacobi_set(legacy_cloud(sphere[0]), "x", "y", basis=point_basis, normals=[0, 0, 1])
    with pytest.raises(ValueError, match="normals must be 'geometry', None or an"):
        eo3d.jacobi_set(legacy_cloud(sphere[0]), "x", "y", basis=point_basis, normals="mesh")


# -- the example -------------------------------------------------------------------------------

def _load_example():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bunny_critical_points", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def test_example_runs_and_draws(tmp_path):
    pytest.importorskip("pymeshlab")
    pytest.importorskip("matplotlib")
    example = _load_example()
    png, ply = str(tmp_path / "bunny.png"), str(tmp_path / "bunny.ply")
    # The example's own sizes: on coarser clouds (2000 points) the ears' tips have no reliable
    # fan and are left open, so the height's maxima there are not reported.
    result = example.run(output=png, n_points=3000, n_eigs=60, n_function=20, ply_output=ply)
    points = result.cloud.point.positions.numpy()
    assert points.shape == (3000, 3)
    # The example's numbers are the core's on the same cloud.
    core = eg.SpectralBasis.from_points(points, n_eigs=60)
    np.testing.assert_allclose(result.gradient, eg.eigen_gradient(core, points[:, 1]), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(result.critical.indices, core_critical_points(core, points[:, 1], n_function=20).indices)
    assert result.critical.count("minimum") >= 1 and result.critical.count("maximum") >= 1
    # The picture is a real PNG with something drawn on it.
    with open(png, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    image = pytest.importorskip("matplotlib.image").imread(png)
    assert image.shape[0] >= 400 and image[..., :3].std() > 0.05
    assert result.renderer in ("open3d", "matplotlib")
    np.testing.assert_array_equal(eo3d.stored_gradient(o3d.t.io.read_point_cloud(ply)), result.gradient)


def test_example_command_line(tmp_path):
    pytest.importorskip("pymeshlab")
    pytest.importorskip("matplotlib")
    png = tmp_path / "cli.png"
    done = subprocess.run([sys.executable, EXAMPLE, "--output", str(png), "--points", "800", "--n-eigs", "20",
                           "--n-function", "10", "--renderer", "matplotlib"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "800 points; critical points:" in done.stdout and png.stat().st_size > 1000
    bad = subprocess.run([sys.executable, EXAMPLE, str(tmp_path / "missing.ply"), "--output", str(png)],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "error: no such file" in bad.stderr and "Traceback" not in bad.stderr


def test_example_reads_a_ply_and_its_attribute(tmp_path, sphere):
    pytest.importorskip("matplotlib")
    v, _ = sphere
    cloud = tensor_cloud(v)
    cloud.point["height"] = o3d.core.Tensor(v[:, 2:3])
    path = str(tmp_path / "sphere.ply")
    assert o3d.t.io.write_point_cloud(path, cloud)
    example = _load_example()
    result = example.run(path, output=str(tmp_path / "sphere.png"), n_points=1000, n_eigs=N_EIGS,
                         n_function=N_EIGS, function="height", renderer="matplotlib")
    points = result.cloud.point.positions.numpy()
    assert points.shape == v.shape  # fewer points than n_points: nothing thinned
    basis = eg.SpectralBasis.from_points(points, n_eigs=N_EIGS)
    np.testing.assert_allclose(result.gradient, eg.eigen_gradient(basis, points[:, 2]), rtol=1e-10, atol=1e-12)
    assert sorted(result.critical.kinds.tolist()) == ["maximum", "minimum"]
    assert result.renderer == "matplotlib" and os.path.getsize(result.image_path) > 1000


def test_missing_open3d_is_explained():
    code = ("import sys; sys.modules['open3d'] = None\n"
            "import eigengrad.open3d_ext as eo3d\n"
            "try:\n    eo3d.eigen_gradient(None, [])\n"
            "except ImportError as exc:\n    print(exc)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "eigengrad.open3d_ext needs Open3D: install it with `pip install open3d`" in done.stdout


def test_results_do_not_share_memory_with_the_geometry(sphere):
    v, _ = sphere
    cloud = legacy_cloud(v.copy())
    tensor = tensor_cloud(v)
    eo3d.clear_cache()
    basis = eo3d.spectral_basis(cloud, N_EIGS)
    assert eo3d.spectral_basis(tensor, N_EIGS) is basis
    # Moving the geometry afterwards leaves the basis as it was built.
    np.asarray(cloud.points)[0] += 1.0
    tensor.point.positions.numpy()[0] += 1.0
    np.testing.assert_array_equal(basis.points, v)
    assert eo3d.spectral_basis(cloud, N_EIGS) is not basis


def test_unoriented_normals_are_oriented_before_the_jacobi_set(sphere, point_basis):
    """Half the normals flipped at random (as Open3D's estimate_normals() leaves them) give the
    set of the consistent normals, not a set broken into many pieces."""
    v, _ = sphere
    outward = v / np.linalg.norm(v, axis=1, keepdims=True)
    flip = np.random.default_rng(4).random(v.shape[0]) < 0.5
    scrambled = np.where(flip[:, None], -outward, outward)
    reference = core_jacobi_set(point_basis, v[:, 0], v[:, 1], normals=outward)
    for normals in ("geometry", scrambled):
        cloud = legacy_cloud(v, normals=scrambled)
        result = eo3d.jacobi_set(cloud, "x", "y", basis=point_basis, normals=normals)
        np.testing.assert_array_equal(result.mask, reference.mask)
        assert len(result.polylines) == len(reference.polylines)
        np.testing.assert_allclose(np.abs(result.kappa), np.abs(reference.kappa), rtol=0,
                                   atol=1e-12 * np.abs(reference.kappa).max())


def test_command_output_is_read_by_stored_gradient(tmp_path, sphere):
    """`eigengrad gradient` writes eigengrad_gradient_x/y/z; Open3D reads the file and
    stored_gradient gives back the same (n, 3) array."""
    from eigengrad import cli, meshio

    v, f = sphere
    source = tmp_path / "sphere.ply"
    meshio.write_ply(source, v, f)
    out = tmp_path / "grad.ply"
    assert cli.main(["gradient", str(source), "-o", str(out), "--n-eigs", str(N_EIGS), "-q"]) == 0
    written = meshio.read_geometry(out)
    expected = np.column_stack([written.scalars[f"eigengrad_gradient_{a}"] for a in "xyz"])
    cloud = o3d.t.io.read_point_cloud(str(out))
    np.testing.assert_array_equal(eo3d.stored_gradient(cloud), expected)
    mesh = o3d.t.io.read_triangle_mesh(str(out))
    if "eigengrad_gradient_x" in mesh.vertex:
        np.testing.assert_array_equal(eo3d.stored_gradient(mesh), expected)
