"""The eigengrad command line, on analytic spheres and on real scans (PyMeshLab's sample meshes,
simplified in a temporary folder): results against exact gradients and against the library's
own arrays, outputs read back with PyMeshLab and Open3D, cache reuse, error paths and exit codes.
"""

import os
import subprocess
import sys
import types

import numpy as np
import pytest

from eigengrad import cli, meshio, shapes
from eigengrad.gradient import eigen_gradient
from eigengrad.pipeline import build_basis

pymeshlab = pytest.importorskip("pymeshlab")
o3d = pytest.importorskip("open3d")

N_EIGS = "30"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Input files: a mesh sphere with a per-vertex property, a point-cloud sphere, a real scan."""
    folder = tmp_path_factory.mktemp("inputs")
    v, f = shapes.icosphere(3)  # 642 vertices
    sphere = str(folder / "sphere.ply")
    meshio.write_ply(sphere, v, f, {"temperature": v[:, 0] + 2.0 * v[:, 2]})
    cloud = str(folder / "cloud.xyz")
    np.savetxt(cloud, shapes.sample_sphere(800, sampler="uniform", seed=3))
    sample = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes", "bunny.obj")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(sample)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=3000, preservenormal=True)
    ms.meshing_remove_unreferenced_vertices()
    bunny = str(folder / "bunny.ply")
    ms.save_current_mesh(bunny, save_vertex_color=False)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(os.path.dirname(sample), "bone.ply"))
    ms.meshing_remove_unreferenced_vertices()
    bone = str(folder / "bone.ply")
    ms.save_current_mesh(bone, save_vertex_color=False)
    return {"sphere": sphere, "cloud": cloud, "bunny": bunny, "bone": bone}


def run(*argv):
    return cli.main([str(a) for a in argv])


def _gradient(geometry):
    return np.stack([geometry.scalars[f"eigengrad_gradient_{c}"] for c in "xyz"], axis=1)


def _sphere_truth(points, ambient):
    """Surface gradient on the unit sphere of the linear function ``ambient . x``."""
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    return ambient - (normals @ ambient)[:, None] * normals


def _median_error(got, truth, floor=0.1):
    """Median relative error over the points where the exact gradient is not nearly zero."""
    size = np.linalg.norm(truth, axis=1)
    keep = size > floor
    return float(np.median(np.linalg.norm(got - truth, axis=1)[keep] / size[keep]))


def _one_line_error(err):
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert lines, "no error message"
    assert "Traceback" not in err
    return lines[-1]


# -- results -----------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["sphere", "cloud"])
def test_gradient_of_a_coordinate_on_spheres(files, tmp_path, which):
    out = tmp_path / "grad.ply"
    assert run("gradient", files[which], "-o", out, "--source", "z", "--n-eigs", N_EIGS, "-q") == 0
    result = meshio.read_geometry(out)
    grad = _gradient(result)
    truth = _sphere_truth(result.points, np.array([0.0, 0.0, 1.0]))
    assert _median_error(grad, truth) < 0.01
    np.testing.assert_allclose(result.scalars["eigengrad_magnitude"], np.linalg.norm(grad, axis=1))
    # The command computes exactly what the library computes.
    source = meshio.read_geometry(files[which])
    basis = build_basis(source.points, source.faces, n_eigs=int(N_EIGS))
    np.testing.assert_allclose(grad, eigen_gradient(basis, source.points[:, 2]), rtol=1e-9, atol=1e-12)


def test_gradient_of_a_file_property(files, tmp_path):
    out = tmp_path / "grad.ply"
    assert run("gradient", files["sphere"], "-o", out, "--source", "temperature", "--n-eigs", N_EIGS,
               "-q") == 0
    result = meshio.read_geometry(out)
    truth = _sphere_truth(result.points, np.array([1.0, 0.0, 2.0]))
    assert _median_error(_gradient(result), truth) < 0.01


@pytest.mark.parametrize("which", ["sphere", "cloud"])
def test_critical_points_of_height_on_spheres(files, tmp_path, which):
    out, picture = tmp_path / "critical.ply", tmp_path / "critical.png"
    assert run("critical", files[which], "-o", out, "--png", picture, "--n-eigs", N_EIGS, "-q") == 0
    result = meshio.read_geometry(out)
    labels = result.scalars["eigengrad_critical"]
    z = result.points[:, 2]
    # Height on a sphere: one maximum at the top vertex, one minimum at the bottom, no saddle.
    assert np.flatnonzero(labels == 3).tolist() == [int(np.argmax(z))]
    assert np.flatnonzero(labels == 1).tolist() == [int(np.argmin(z))]
    assert np.count_nonzero(labels) == 2
    np.testing.assert_array_equal(result.scalars["quality"], labels)
    assert picture.read_bytes()[:8] == PNG_SIGNATURE


def test_critical_rule_option_reaches_the_core(files, tmp_path):
    import eigengrad as eg

    out, basis_file = tmp_path / "critical.ply", tmp_path / "basis.npz"
    for rule in ("index", "magnitude"):
        assert run("critical", files["cloud"], "-o", out, "--source", "x", "--n-eigs", N_EIGS,
                   "--basis", basis_file, "--rule", rule, "-q") == 0
        basis = eg.SpectralBasis.load(basis_file)
        labels = meshio.read_geometry(out).scalars["eigengrad_critical"]
        expected = eg.critical_points(basis, basis.points[:, 0], rule=rule).labels
        np.testing.assert_array_equal(labels, expected)
    assert run("critical", files["cloud"], "-o", out, "--rule", "nearest", "-q") == 2


def test_jacobi_set_of_x_and_y_is_the_equator(files, tmp_path):
    out, picture = tmp_path / "jacobi.ply", tmp_path / "jacobi.png"
    assert run("jacobi", files["sphere"], "-o", out, "--source", "x", "--second-source", "y",
               "--n-eigs", N_EIGS, "--png", picture, "-q") == 0
    result = meshio.read_geometry(out)
    p = result.points
    # kappa = <grad x  x  grad y, n> = z on the unit sphere with outward normals.
    np.testing.assert_allclose(result.scalars["eigengrad_kappa"], p[:, 2], atol=0.02)
    members = result.scalars["eigengrad_jacobi"] > 0
    edges = result.faces[:, :2]
    spacing = np.mean(np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1))
    assert np.abs(p[members, 2]).max() < spacing
    azimuth = np.sort(np.degrees(np.arctan2(p[members, 1], p[members, 0])))
    gaps = np.diff(np.concatenate([azimuth, azimuth[:1] + 360.0]))
    assert gaps.max() < 20.0  # a closed ring around the sphere
    assert picture.read_bytes()[:8] == PNG_SIGNATURE


def test_real_scan_outputs_read_back_in_two_libraries(files, tmp_path):
    out, picture = tmp_path / "bunny_grad.ply", tmp_path / "bunny_grad.png"
    assert run("gradient", files["bunny"], "-o", out, "--png", picture, "--n-eigs", N_EIGS, "-q") == 0
    assert picture.read_bytes()[:8] == PNG_SIGNATURE
    import matplotlib.image

    image = matplotlib.image.imread(str(picture))
    assert image.shape[0] > 300 and image.shape[1] > 300
    assert image[..., :3].std(axis=(0, 1)).min() > 0.05  # a picture, not a blank canvas
    source = meshio.read_geometry(files["bunny"])
    expected = eigen_gradient(build_basis(source.points, source.faces, n_eigs=int(N_EIGS)), source.points[:, 2])
    magnitude = np.linalg.norm(expected, axis=1)
    # PyMeshLab (MeshLab): same vertices and triangles, the magnitude as quality.
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(str(out))
    mesh = ms.current_mesh()
    np.testing.assert_array_equal(mesh.vertex_matrix(), source.points)
    np.testing.assert_array_equal(mesh.face_matrix(), source.faces)
    np.testing.assert_allclose(mesh.vertex_scalar_array(), magnitude, rtol=1e-9, atol=1e-12)
    # Open3D: every property by name.
    cloud = o3d.t.io.read_point_cloud(str(out))
    for axis, c in enumerate("xyz"):
        np.testing.assert_allclose(cloud.point[f"eigengrad_gradient_{c}"].numpy().ravel(), expected[:, axis],
                                   rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cloud.point["eigengrad_magnitude"].numpy().ravel(), magnitude, rtol=1e-9,
                               atol=1e-12)


def test_critical_points_on_a_closed_scan_obey_morse_theory(files, tmp_path, capsys):
    source = meshio.read_geometry(files["bone"])
    v, f = source.points.shape[0], source.faces.shape[0]
    edges = np.unique(np.sort(source.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    assert 3 * f == 2 * edges.shape[0] and v - edges.shape[0] + f == 2  # closed, a topological sphere
    out = tmp_path / "bone.ply"
    assert run("critical", files["bone"], "-o", out, "--n-eigs", N_EIGS) == 0
    summary = capsys.readouterr().out
    assert "index sum minima - saddles + maxima = 2" in summary and "mesh V - E + F = 2" in summary
    labels = meshio.read_geometry(out).scalars["eigengrad_critical"]
    minima, saddles, maxima = (int(np.count_nonzero(labels == code)) for code in (1, 2, 3))
    assert minima >= 1 and maxima >= 1
    assert maxima - saddles + minima == 2  # Euler characteristic of the sphere


def test_critical_and_jacobi_on_a_real_scan(files, tmp_path):
    assert run("critical", files["bunny"], "-o", tmp_path / "c.ply", "--n-eigs", N_EIGS, "--n-function", "10",
               "-q") == 0
    labels = meshio.read_geometry(tmp_path / "c.ply").scalars["eigengrad_critical"]
    assert set(np.unique(labels)) <= {0.0, 1.0, 2.0, 3.0}
    assert np.any(labels == 1) and np.any(labels == 3)  # a bounded function has both extremes
    assert run("jacobi", files["bunny"], "-o", tmp_path / "j.ply", "--source", "x", "--second-source", "y",
               "--n-eigs", N_EIGS, "-q") == 0
    result = meshio.read_geometry(tmp_path / "j.ply")
    assert set(np.unique(result.scalars["eigengrad_jacobi"])) == {0.0, 1.0}


@pytest.mark.parametrize("ext", ["obj", "off", "stl"])
def test_mesh_formats_give_the_ply_result(files, tmp_path, ext):
    source = meshio.read_geometry(files["sphere"])
    converted = str(tmp_path / f"sphere.{ext}")
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=source.points, face_matrix=source.faces.astype(np.int32)))
    ms.save_current_mesh(converted)
    assert run("gradient", converted, "-o", tmp_path / "g.ply", "--n-eigs", N_EIGS, "-q") == 0
    result = meshio.read_geometry(tmp_path / "g.ply")
    assert result.faces.shape == source.faces.shape
    truth = _sphere_truth(result.points, np.array([0.0, 0.0, 1.0]))
    assert _median_error(_gradient(result), truth) < 0.01


@pytest.mark.parametrize("ext", ["pts", "pcd"])
def test_point_cloud_formats(files, tmp_path, ext):
    points = meshio.read_geometry(files["cloud"]).points
    converted = str(tmp_path / f"cloud.{ext}")
    assert o3d.io.write_point_cloud(converted, o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)))
    assert run("critical", converted, "-o", tmp_path / "c.ply", "--n-eigs", N_EIGS, "-q") == 0
    result = meshio.read_geometry(tmp_path / "c.ply")
    assert result.faces is None
    labels = result.scalars["eigengrad_critical"]
    z = result.points[:, 2]
    assert np.flatnonzero(labels).tolist() == sorted([int(np.argmin(z)), int(np.argmax(z))])


def test_picture_checks_its_inputs(tmp_path):
    from eigengrad.figures import render_result, view_frame

    v, f = shapes.icosphere(2)
    with pytest.raises(ValueError, match=r"\.png"):
        render_result(tmp_path / "x.jpg", v)
    with pytest.raises(ValueError, match=r"gradient must have shape \(162, 3\)"):
        render_result(tmp_path / "x.png", v, gradient=v[:10])
    with pytest.raises(ValueError, match="does not exist"):
        render_result(tmp_path / "no" / "x.png", v, values=v[:, 0], faces=f)
    assert os.listdir(tmp_path) == []
    # The view frame is a rotation whose last axis is the data's up axis.
    flat = np.column_stack([v[:, 0] * 3.0, v[:, 1] * 2.0, v[:, 2] * 0.5])
    rotation, centre = view_frame(flat, up="z")
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-9)


# -- the basis cache ---------------------------------------------------------------------------

def test_basis_reuse_gives_the_same_numbers(files, tmp_path, capsys):
    cache = tmp_path / "sphere.npz"
    assert run("basis", files["sphere"], "-o", cache, "--n-eigs", N_EIGS, "-q") == 0
    assert run("gradient", files["sphere"], "-o", tmp_path / "fresh.ply", "--n-eigs", N_EIGS, "-q") == 0
    capsys.readouterr()
    assert run("gradient", files["sphere"], "-o", tmp_path / "reused.ply", "--basis", cache) == 0
    summary = capsys.readouterr().out
    assert "load basis" in summary and "eigensolve" not in summary and f"{N_EIGS} eigenpairs" in summary
    fresh = meshio.read_geometry(tmp_path / "fresh.ply")
    reused = meshio.read_geometry(tmp_path / "reused.ply")
    for name in ("eigengrad_gradient_x", "eigengrad_gradient_y", "eigengrad_gradient_z", "eigengrad_magnitude"):
        np.testing.assert_array_equal(reused.scalars[name], fresh.scalars[name])


def test_missing_cache_is_computed_and_written(files, tmp_path, capsys):
    cache = tmp_path / "new.npz"
    assert run("critical", files["sphere"], "-o", tmp_path / "a.ply", "--basis", cache, "--n-eigs", N_EIGS) == 0
    assert "eigensolve" in capsys.readouterr().out
    assert cache.exists()
    assert run("critical", files["sphere"], "-o", tmp_path / "b.ply", "--basis", cache) == 0
    assert "load basis" in capsys.readouterr().out
    a, b = (meshio.read_geometry(tmp_path / name).scalars["eigengrad_critical"] for name in ("a.ply", "b.ply"))
    np.testing.assert_array_equal(a, b)


def test_cache_of_another_input_is_refused(files, tmp_path, capsys):
    cache = tmp_path / "sphere.npz"
    assert run("basis", files["sphere"], "-o", cache, "--n-eigs", N_EIGS, "-q") == 0
    out = tmp_path / "out.ply"
    assert run("gradient", files["bunny"], "-o", out, "--basis", cache, "-q") == 1
    message = _one_line_error(capsys.readouterr().err)
    assert "does not belong" in message and "eigengrad basis" in message
    assert not out.exists()


@pytest.mark.parametrize("options, expected", [
    (["--n-eigs", "20"], "holds 30 eigenpairs"),
    (["--laplacian", "points"], "mesh-Laplace basis"),
    (["--h", "0.5"], "kernel width"),
])
def test_cache_built_with_other_options_is_refused(files, tmp_path, capsys, options, expected):
    cache = tmp_path / "sphere.npz"
    assert run("basis", files["sphere"], "-o", cache, "--n-eigs", N_EIGS, "-q") == 0
    assert run("gradient", files["sphere"], "-o", tmp_path / "out.ply", "--basis", cache, "-q", *options) == 1
    assert expected in _one_line_error(capsys.readouterr().err)
    assert not (tmp_path / "out.ply").exists()


def test_cache_built_with_the_same_options_is_accepted(files, tmp_path):
    cache = tmp_path / "sphere.npz"
    options = ["--n-eigs", N_EIGS, "--laplacian", "mesh", "--h", "0.03"]
    assert run("basis", files["sphere"], "-o", cache, "-q", *options) == 0
    assert run("gradient", files["sphere"], "-o", tmp_path / "out.ply", "--basis", cache, "-q", *options) == 0
    assert (tmp_path / "out.ply").exists()


def test_corrupt_cache_is_an_error(files, tmp_path, capsys):
    cache = tmp_path / "broken.npz"
    cache.write_bytes(b"PK\x03\x04 not really a zip")
    assert run("gradient", files["sphere"], "-o", tmp_path / "out.ply", "--basis", cache, "-q") == 1
    assert "basis" in _one_line_error(capsys.readouterr().err)


# -- what a user sees --------------------------------------------------------------------------

def test_summary_line_and_progress_bars(files, tmp_path, capsys):
    assert run("gradient", files["cloud"], "-o", tmp_path / "g.ply", "--n-eigs", N_EIGS) == 0
    captured = capsys.readouterr()
    lines = captured.out.strip().splitlines()
    assert len(lines) == 1
    summary = lines[0]
    for part in ("800 points", f"{N_EIGS} eigenpairs", "Voronoi-Laplace", "areas", "eigensolve", "gradient",
                 "total"):
        assert part in summary
    assert "eigensolve" in captured.err and "%" in captured.err  # tqdm bars on stderr


def test_quiet_prints_nothing(files, tmp_path, capsys):
    assert run("gradient", files["sphere"], "-o", tmp_path / "g.ply", "--n-eigs", N_EIGS, "--quiet") == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


@pytest.mark.parametrize("command", [[], ["gradient"], ["critical"], ["jacobi"], ["basis"]])
def test_help_shows_defaults(command, capsys):
    assert run(*command, "--help") == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: eigengrad")
    if command:
        assert "(default: 100)" in text and "(default: auto)" in text
    if command in (["gradient"], ["critical"], ["jacobi"]):
        words = " ".join(text.split())
        assert "(default: z)" in text
        assert ("(default: the adaptive default's, 10 where f is clean to 15 where it is noisy; the paper's 10 "
                "with --n-function or --method paper)") in words


# -- errors ------------------------------------------------------------------------------------

@pytest.fixture
def tiny_cloud(tmp_path):
    path = tmp_path / "tiny.xyz"
    np.savetxt(path, np.eye(3).tolist() + [[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    return path


@pytest.fixture
def corrupt_ply(tmp_path):
    path = tmp_path / "corrupt.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 100\nproperty float x\nend_header\n0 1\n")
    return path


@pytest.mark.parametrize("case, status, message", [
    ("missing input", 1, "not found"),
    ("corrupt input", 1, "cannot read"),
    ("unknown source", 1, "unknown source 'pressure'"),
    ("too few points", 1, "points"),
    ("too many eigenpairs", 1, "n_eigs"),
    ("output folder missing", 1, "does not exist"),
    ("output not ply", 2, ".ply"),
    ("cache not npz", 2, ".npz"),
    ("picture not png", 2, ".png"),
    ("output option missing", 2, "-o/--output"),
    ("not a number", 2, "--n-eigs"),
    ("unknown option", 2, "--colour"),
    ("unknown command", 2, "invalid choice"),
    ("jacobi without second source", 2, "--second-source"),
])
def test_errors_are_one_line_with_an_exit_status(files, tmp_path, tiny_cloud, corrupt_ply, capsys,
                                                case, status, message):
    out = tmp_path / "out.ply"
    sphere = files["sphere"]
    argv = {
        "missing input": ["gradient", tmp_path / "nope.ply", "-o", out],
        "corrupt input": ["gradient", corrupt_ply, "-o", out],
        "unknown source": ["gradient", sphere, "-o", out, "--source", "pressure"],
        "too few points": ["gradient", tiny_cloud, "-o", out, "--n-eigs", "3"],
        "too many eigenpairs": ["gradient", sphere, "-o", out, "--n-eigs", "5000"],
        "output folder missing": ["gradient", sphere, "-o", tmp_path / "no" / "out.ply"],
        "output not ply": ["gradient", sphere, "-o", tmp_path / "out.obj"],
        "cache not npz": ["basis", sphere, "-o", tmp_path / "out.ply"],
        "picture not png": ["gradient", sphere, "-o", out, "--png", tmp_path / "out.jpg"],
        "output option missing": ["gradient", sphere],
        "not a number": ["gradient", sphere, "-o", out, "--n-eigs", "many"],
        "unknown option": ["gradient", sphere, "-o", out, "--colour", "red"],
        "unknown command": ["smooth", sphere],
        "jacobi without second source": ["jacobi", sphere, "-o", out],
    }[case]
    assert run(*argv, "-q") == status
    captured = capsys.readouterr()
    line = _one_line_error(captured.err)
    assert len(captured.err.strip().splitlines()) == 1
    assert message in line and line.startswith("eigengrad")
    assert captured.out == ""
    assert not out.exists()
    assert not any(name.startswith(".") for name in os.listdir(tmp_path))  # no temporary left


def test_failure_while_writing_leaves_no_output(files, tmp_path, capsys, monkeypatch):
    import eigengrad.figures

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(eigengrad.figures, "render_result", broken)
    out, picture = tmp_path / "g.ply", tmp_path / "g.png"
    assert run("gradient", files["sphere"], "-o", out, "--png", picture, "--n-eigs", N_EIGS, "-q") == 1
    assert "No space left" in _one_line_error(capsys.readouterr().err)
    assert os.listdir(tmp_path) == []


# -- delegated commands ------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["demo", "reproduce"])
def test_demo_and_reproduce_are_delegated(command, monkeypatch):
    calls = []
    module = types.ModuleType(f"eigengrad.{command}")
    module.main = lambda argv: calls.append(list(argv)) or 7
    monkeypatch.setitem(sys.modules, f"eigengrad.{command}", module)
    assert run(command, "--seeds", "1", "--help") == 7
    assert calls == [["--seeds", "1", "--help"]]


def test_a_missing_delegated_module_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "eigengrad.demo", None)  # import fails as if it were not installed
    assert run("demo") == 1
    assert "not available" in _one_line_error(capsys.readouterr().err)


# -- end to end, in a new process --------------------------------------------------------------

def _eigengrad(*argv):
    return subprocess.run([sys.executable, "-m", "eigengrad.cli", *map(str, argv)], capture_output=True,
                          text=True, timeout=300)


def test_end_to_end_in_a_subprocess(files, tmp_path):
    out = tmp_path / "g.ply"
    done = _eigengrad("gradient", files["sphere"], "-o", out, "--n-eigs", N_EIGS)
    assert done.returncode == 0, done.stderr
    assert "642 points" in done.stdout and "eigensolve" in done.stderr
    np.testing.assert_allclose(meshio.read_geometry(out).scalars["eigengrad_magnitude"] ** 2,
                               1.0 - meshio.read_geometry(out).points[:, 2] ** 2, atol=0.02)
    failed = _eigengrad("gradient", tmp_path / "missing.ply", "-o", tmp_path / "x.ply")
    assert failed.returncode == 1 and "Traceback" not in failed.stderr
    assert failed.stderr.strip().splitlines()[-1].startswith("eigengrad: error: input file not found")
    usage = _eigengrad("gradient")
    assert usage.returncode == 2 and "Traceback" not in usage.stderr
