"""eigengrad.meshlab_filter: the filters on a PyMeshLab MeshSet, PLY round trips, the
eigengrad-meshlab command and its error paths, and the examples (run as scripts)."""

import os
import subprocess
import sys

import numpy as np
import pytest

pymeshlab = pytest.importorskip("pymeshlab")

import eigengrad as eg  # noqa: E402
from eigengrad import critical as core_critical  # noqa: E402
from eigengrad import jacobi as core_jacobi  # noqa: E402
from eigengrad import meshlab_filter as egm  # noqa: E402
from eigengrad import shapes  # noqa: E402
from eigengrad.meshlab_filter import cli, plyio  # noqa: E402
from eigengrad.pipeline import BasisCache  # noqa: E402

EXAMPLES = os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "meshlab_filter", "examples")
N_EIGS = 40


def meshset(vertices, faces=None, quality=None, label="test"):
    """A MeshSet holding one mesh (or point cloud) made from arrays."""
    kwargs = {"vertex_matrix": np.ascontiguousarray(vertices, dtype=np.float64)}
    if faces is not None:
        kwargs["face_matrix"] = np.ascontiguousarray(faces, dtype=np.int32)
    if quality is not None:
        kwargs["v_scalar_array"] = np.ascontiguousarray(quality, dtype=np.float64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(**kwargs), label)
    return ms


@pytest.fixture(scope="module")
def bunny():
    """PyMeshLab's bunny simplified to about 2500 vertices and cleaned: (vertices, faces)."""
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, egm.sample_mesh_path("bunny.obj"))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=5000)
    egm.clean_mesh(ms)
    return egm.mesh_arrays(ms)


@pytest.fixture(scope="module")
def cache():
    return BasisCache(max_entries=8)


@pytest.fixture(scope="module")
def sphere_xyz(small_icosphere):
    """642-vertex icosphere with f = xyz as quality: 4 minima, 6 saddles, 4 maxima."""
    vertices, faces = small_icosphere
    return vertices, faces, shapes.FUNCTIONS["xyz"].value(vertices)


def test_gradient_attributes_shapes_and_equality_with_core(bunny):
    vertices, faces = bunny
    ms = meshset(vertices, faces)
    # A cache of its own: whether the basis is reused must not depend on which test ran first.
    measures = egm.eigen_gradient(ms, source="y", n_eigs=N_EIGS, cache=BasisCache())
    mesh = ms.current_mesh()
    n = vertices.shape[0]
    gradient = mesh.vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    magnitude = mesh.vertex_custom_scalar_attribute_array(egm.MAGNITUDE_ATTRIBUTE)
    assert gradient.shape == (n, 3) and magnitude.shape == (n,)
    for column, name in enumerate(egm.GRADIENT_COMPONENT_ATTRIBUTES):
        np.testing.assert_array_equal(mesh.vertex_custom_scalar_attribute_array(name), gradient[:, column])
    # Same arrays into the core, with a basis built independently of the adapter.
    basis = eg.SpectralBasis.from_mesh(vertices, faces, n_eigs=N_EIGS)
    np.testing.assert_allclose(gradient, eg.eigen_gradient(basis, vertices[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(magnitude, np.linalg.norm(gradient, axis=1), rtol=1e-15, atol=0)
    np.testing.assert_array_equal(mesh.vertex_scalar_array(), magnitude)  # quality = magnitude
    assert measures["laplacian"] == "mesh" and measures["n_eigs"] == N_EIGS
    assert measures["vertex_number"] == n and not measures["basis_reused"]
    assert measures["magnitude_max"] == pytest.approx(magnitude.max())
    assert measures["magnitude_min"] == pytest.approx(magnitude.min())


def test_second_call_reuses_basis_and_replaces_attributes(bunny):
    vertices, faces = bunny
    ms = meshset(vertices, faces)
    cache = BasisCache()
    egm.eigen_gradient(ms, source="x", n_eigs=N_EIGS, cache=cache)
    second = egm.eigen_gradient(ms, source="z", n_eigs=N_EIGS, n_function=20, cache=cache, colorize=True)
    assert second["basis_reused"] and cache.misses == 1 and cache.hits == 1
    basis = cache.get(vertices, faces, N_EIGS)
    expected = eg.eigen_gradient(basis, vertices[:, 2], n_function=20)
    mesh = ms.current_mesh()
    np.testing.assert_array_equal(mesh.vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE), expected)
    np.testing.assert_array_equal(mesh.vertex_custom_scalar_attribute_array(egm.MAGNITUDE_ATTRIBUTE),
                                  np.linalg.norm(expected, axis=1))
    np.testing.assert_array_equal(mesh.vertex_custom_scalar_attribute_array(egm.GRADIENT_COMPONENT_ATTRIBUTES[2]),
                                  expected[:, 2])
    assert mesh.has_vertex_color()
    colors = mesh.vertex_color_matrix()
    assert not np.allclose(colors, colors[0])  # coloured by magnitude, not uniform


def test_given_basis_of_another_pose_is_reused(small_icosphere):
    """A rotated sphere is an isometric pose: the spectrum of the first is reused with the
    rotated positions, as eigengrad.eigen_gradient(points=...) does."""
    vertices, faces = small_icosphere
    basis = eg.SpectralBasis.from_mesh(vertices, faces, n_eigs=30)
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    pose = vertices @ rotation.T
    f = shapes.FUNCTIONS["xyz"].value(vertices)
    ms = meshset(pose, faces, quality=f)
    measures = egm.eigen_gradient(ms, n_eigs=30, basis=basis)
    assert measures["basis_reused"] is False and measures["n_eigs"] == 30
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE),
                                  eg.eigen_gradient(basis, f, points=pose))
    with pytest.raises(ValueError, match="built on 642 points"):
        egm.eigen_gradient(meshset(*shapes.icosphere(2)), source="x", basis=basis)


def test_sources_quality_attribute_array_and_coordinates(bunny, cache):
    vertices, faces = bunny
    values = np.sin(3 * vertices[:, 0]) + vertices[:, 1] ** 2
    ms = meshset(vertices, faces, quality=values)
    np.testing.assert_array_equal(egm.vertex_function(ms, "quality"), values)
    np.testing.assert_array_equal(egm.vertex_function(ms, "Z"), vertices[:, 2])
    egm.set_vertex_scalar_attribute(ms, "my_function", 2 * values)
    np.testing.assert_array_equal(egm.vertex_function(ms, "my_function"), 2 * values)
    np.testing.assert_array_equal(egm.vertex_function(ms, values), values)
    basis = cache.get(vertices, faces, N_EIGS)
    egm.eigen_gradient(ms, source="my_function", n_eigs=N_EIGS, cache=cache)
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE),
                                  eg.eigen_gradient(basis, 2 * values))


@pytest.mark.parametrize("source, message", [
    ("quality", "no vertex quality"),
    ("missing_attribute", "'missing_attribute'"),
    (np.zeros(7), "got array of shape (7"),
])
def test_bad_sources_name_the_problem(source, message):
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)  # a generated mesh has no vertex quality (one built from arrays has)
    with pytest.raises(ValueError) as info:
        egm.eigen_gradient(ms, source=source, n_eigs=N_EIGS)
    assert message in str(info.value)
    mesh = ms.current_mesh()
    assert not mesh.has_vertex_scalar()  # nothing written
    with pytest.raises(pymeshlab.PyMeshLabException):
        mesh.vertex_custom_scalar_attribute_array(egm.MAGNITUDE_ATTRIBUTE)


def test_empty_meshset_and_wrong_object():
    with pytest.raises(ValueError, match="holds no mesh"):
        egm.eigen_gradient(pymeshlab.MeshSet(), source="x")
    with pytest.raises(ValueError, match="pymeshlab.MeshSet, got ndarray"):
        egm.eigen_gradient(np.zeros((4, 3)), source="x")


def test_point_cloud_without_faces_uses_point_operator(rng):
    points = shapes.sample_sphere(1500, seed=3)
    ms = meshset(points)
    assert ms.current_mesh().face_number() == 0
    cache = BasisCache()
    measures = egm.eigen_gradient(ms, source="x", n_eigs=30, cache=cache)
    assert measures["laplacian"] == "points"
    gradient = ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    basis = cache.get(points, None, 30)
    assert cache.misses == 1 and basis.kind == "points" and basis.faces is None
    np.testing.assert_array_equal(basis.points, points)
    np.testing.assert_array_equal(gradient, eg.eigen_gradient(basis, points[:, 0]))
    exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], points)
    # x is a degree-1 harmonic, inside the first 30 eigenpairs: 0.17% was measured here.
    assert np.linalg.norm(gradient - exact) / np.linalg.norm(exact) < 0.01


def test_mesh_with_points_operator_on_request(sphere_xyz):
    vertices, faces, f = sphere_xyz
    ms = meshset(vertices, faces, quality=f)
    cache = BasisCache()
    measures = egm.eigen_gradient(ms, n_eigs=30, laplacian="points", cache=cache)
    assert measures["laplacian"] == "points"
    basis = cache.get(vertices, faces, 30, "points")
    assert cache.misses == 1 and basis.kind == "points"
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE),
                                  eg.eigen_gradient(basis, f))


def test_critical_points_on_sphere_known_counts(sphere_xyz):
    vertices, faces, f = sphere_xyz
    ms = meshset(vertices, faces, quality=f)
    original_id = ms.current_mesh_id()
    cache = BasisCache()
    found = egm.critical_points(ms, n_eigs=30, new_mesh=True, cache=cache)
    assert (found["minimum_number"], found["saddle_number"], found["maximum_number"]) == (4, 6, 4)
    assert found["critical_number"] == 14
    core = core_critical.critical_points(cache.get(vertices, faces, 30), f)
    mesh = ms.current_mesh()
    assert ms.current_mesh_id() == original_id
    labels = mesh.vertex_custom_scalar_attribute_array(egm.CRITICAL_ATTRIBUTE)
    np.testing.assert_array_equal(labels, core.labels)
    np.testing.assert_array_equal(mesh.vertex_selection_array(), core.labels > 0)
    # The rule reaches the core (a noisy function, where the two rules differ).
    noisy = f + 0.3 * np.random.default_rng(0).normal(size=f.size)
    spectral = cache.get(vertices, faces, 30)
    literal = core_critical.critical_points(spectral, noisy, rule="magnitude")
    assert not np.array_equal(literal.labels, core_critical.critical_points(spectral, noisy).labels)
    egm.critical_points(ms, source=noisy, n_eigs=30, cache=cache, rule="magnitude")
    np.testing.assert_array_equal(ms.current_mesh().vertex_custom_scalar_attribute_array(egm.CRITICAL_ATTRIBUTE),
                                  literal.labels)
    points = ms.mesh(found["new_mesh_id"])
    assert points.vertex_number() == 14 and points.face_number() == 0
    np.testing.assert_array_equal(points.vertex_matrix(), core.positions)
    np.testing.assert_array_equal(points.vertex_scalar_array(), core.codes)
    np.testing.assert_array_equal(points.vertex_custom_scalar_attribute_array(egm.CRITICAL_ATTRIBUTE), core.codes)


def test_jacobi_set_of_x_and_y_is_the_equator(icosphere):
    # kappa = <grad x x grad y, n> = n_z = z on the unit sphere: the set is the equator.
    vertices, faces = icosphere
    ms = meshset(vertices, faces)
    cache = BasisCache()
    found = egm.jacobi_set(ms, source="x", second_source="y", n_eigs=30, new_mesh=True, cache=cache)
    core = core_jacobi.jacobi_set(cache.get(vertices, faces, 30), vertices[:, 0], vertices[:, 1])
    mesh = ms.current_mesh()
    on_set = mesh.vertex_custom_scalar_attribute_array(egm.JACOBI_ATTRIBUTE) > 0
    np.testing.assert_array_equal(on_set, core.mask)
    np.testing.assert_array_equal(mesh.vertex_custom_scalar_attribute_array(egm.KAPPA_ATTRIBUTE), core.kappa)
    np.testing.assert_array_equal(mesh.vertex_selection_array(), core.mask)
    assert found["jacobi_number"] == on_set.sum() > 0
    spacing = np.mean(np.linalg.norm(vertices[faces[:, 0]] - vertices[faces[:, 1]], axis=1))
    assert np.abs(vertices[on_set, 2]).max() < spacing
    # Every vertex within a third of a spacing of the equator is on the set.
    assert on_set[np.abs(vertices[:, 2]) < spacing / 3].all()
    lines = ms.mesh(found["new_mesh_id"])
    assert found["polyline_number"] == len(core.polylines) > 0
    assert lines.vertex_number() == on_set.sum()
    assert lines.edge_number() == sum(len(line) - 1 for line in core.polylines)
    segments = lines.vertex_matrix()[lines.edge_matrix()]
    ends = {tuple(np.round(p, 12)) for line in core.polylines for p in vertices[line]}
    assert all(tuple(np.round(p, 12)) in ends for p in segments.reshape(-1, 3))


def test_replacing_attributes_covers_every_vertex_whatever_the_selection(rng):
    ms = pymeshlab.MeshSet()
    ms.create_sphere(subdiv=3)
    n = ms.current_mesh().vertex_number()
    egm.set_vertex_scalar_attribute(ms, "a", np.zeros(n))
    egm.set_vertex_point_attribute(ms, "p", np.zeros((n, 3)))
    ms.compute_selection_by_condition_per_vertex(condselect="(x > 0.5)")
    assert 0 < ms.current_mesh().selected_vertex_number() < n
    values, vectors = rng.normal(size=n), rng.normal(size=(n, 3))
    egm.set_vertex_scalar_attribute(ms, "a", values)
    egm.set_vertex_point_attribute(ms, "p", vectors)
    mesh = ms.current_mesh()
    np.testing.assert_array_equal(mesh.vertex_custom_scalar_attribute_array("a"), values)
    np.testing.assert_array_equal(mesh.vertex_custom_point_attribute_matrix("p"), vectors)


def test_set_attribute_checks_length(bunny):
    vertices, faces = bunny
    ms = meshset(vertices, faces)
    with pytest.raises(ValueError, match=f"needs {vertices.shape[0]} values, got 3"):
        egm.set_vertex_scalar_attribute(ms, "a", [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"needs shape"):
        egm.set_vertex_point_attribute(ms, "b", np.zeros((vertices.shape[0], 2)))
    with pytest.raises(ValueError, match="no such custom scalar attribute"):
        egm.select_vertices(ms, "not_there")


@pytest.mark.parametrize("binary", [True, False])
def test_ply_round_trip_keeps_attributes_quality_and_selection(sphere_xyz, tmp_path, binary):
    vertices, faces, f = sphere_xyz
    ms = meshset(vertices, faces, quality=f)
    egm.eigen_gradient(ms, source=f, n_eigs=30)
    egm.critical_points(ms, source=f, n_eigs=30)
    mesh = ms.current_mesh()
    path = tmp_path / "sphere.ply"
    written = egm.save_mesh(ms, path, binary=binary)
    assert set(written["attributes"]) == {egm.GRADIENT_ATTRIBUTE, egm.MAGNITUDE_ATTRIBUTE, egm.CRITICAL_ATTRIBUTE,
                                          *egm.GRADIENT_COMPONENT_ATTRIBUTES}
    assert os.listdir(tmp_path) == ["sphere.ply"]  # no temporary file left
    again = pymeshlab.MeshSet()
    loaded = egm.load_mesh(again, path)
    reread = again.current_mesh()
    assert set(loaded["attributes"]) == set(written["attributes"])
    np.testing.assert_allclose(reread.vertex_matrix(), vertices, rtol=0, atol=1e-6 if not binary else 0)
    np.testing.assert_array_equal(reread.face_matrix(), faces)
    # Binary PLY holds the doubles; ASCII PLY prints the custom properties with six decimals
    # (rounded: at most half a unit of the sixth decimal off) and the quality in full.
    rounding = 0.0 if binary else 0.5e-6 + 1e-12

    def assert_kept(again, before):
        np.testing.assert_allclose(again, before, rtol=0, atol=rounding)

    for name in written["attributes"]:
        if name == egm.GRADIENT_ATTRIBUTE:
            assert_kept(reread.vertex_custom_point_attribute_matrix(name), mesh.vertex_custom_point_attribute_matrix(name))
        else:
            assert_kept(reread.vertex_custom_scalar_attribute_array(name), mesh.vertex_custom_scalar_attribute_array(name))
    assert_kept(reread.vertex_scalar_array(), mesh.vertex_scalar_array())
    np.testing.assert_array_equal(reread.vertex_selection_array(), mesh.vertex_selection_array())
    assert reread.selected_vertex_number() == 14


def test_ply_vertex_properties_match_pymeshlab_reader(tmp_path):
    """The PLY reader agrees with PyMeshLab on a real scan whose vertices follow a camera element."""
    path = egm.sample_mesh_path("rangemaps/face000.ply")
    properties = plyio.read_vertex_properties(path)
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    mesh = ms.current_mesh()
    np.testing.assert_array_equal(np.c_[properties["x"], properties["y"], properties["z"]], mesh.vertex_matrix())
    np.testing.assert_array_equal(properties["quality"], mesh.vertex_scalar_array())


def test_ply_reader_rejects_non_ply(tmp_path):
    path = tmp_path / "not.ply"
    path.write_bytes(b"solid nothing\n")
    with pytest.raises(ValueError, match="not a PLY file"):
        plyio.read_vertex_properties(path)


def test_ply_reader_rejects_truncated_and_ragged_files(tmp_path):
    header = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty list uchar float g\nend_header\n"
    ragged = tmp_path / "ragged.ply"
    ragged.write_text(header + "0 3 1 2 3\n1 3 1 2 3\n2 2 1 2\n")
    with pytest.raises(ValueError, match="rows of different lengths"):
        plyio.read_vertex_properties(ragged)
    truncated = tmp_path / "truncated.ply"
    truncated.write_text(header + "0 3 1 2 3\n1 3 1 2 3\n")
    with pytest.raises(ValueError, match="cannot read the PLY file"):
        plyio.read_vertex_properties(truncated)
    good = tmp_path / "good.ply"
    good.write_text(header + "0 3 1 2 3\n1 3 4 5 6\n2 3 7 8 9\n")
    properties = plyio.read_vertex_properties(good)
    np.testing.assert_array_equal(properties["x"], [0, 1, 2])
    np.testing.assert_array_equal(properties["g"], np.arange(1, 10).reshape(3, 3))


def test_open3d_reads_the_gradient_components(sphere_xyz, tmp_path):
    open3d = pytest.importorskip("open3d")
    vertices, faces, f = sphere_xyz
    ms = meshset(vertices, faces)
    egm.eigen_gradient(ms, source=f, n_eigs=30)
    path = str(tmp_path / "sphere.ply")
    egm.save_mesh(ms, path)
    cloud = open3d.t.io.read_point_cloud(path)
    gradient = ms.current_mesh().vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE)
    for column, name in enumerate(egm.GRADIENT_COMPONENT_ATTRIBUTES):
        np.testing.assert_array_equal(cloud.point[name].numpy()[:, 0], gradient[:, column])


def test_save_other_formats_and_failures_leave_nothing(sphere_xyz, tmp_path):
    vertices, faces, f = sphere_xyz
    ms = meshset(vertices, faces, quality=f)
    assert egm.save_mesh(ms, tmp_path / "sphere.off")["attributes"] == []
    again = pymeshlab.MeshSet()
    egm.load_mesh(again, tmp_path / "sphere.off")
    np.testing.assert_allclose(again.current_mesh().vertex_matrix(), vertices, atol=1e-6)
    with pytest.raises(ValueError, match="PLY only"):
        egm.save_mesh(ms, tmp_path / "sphere.obj", scalar_attributes=["eigengrad_magnitude"])
    with pytest.raises(ValueError, match="no such custom attribute"):
        egm.save_mesh(ms, tmp_path / "named.ply", scalar_attributes=["not_there"])
    with pytest.raises(ValueError, match="does not exist"):
        egm.save_mesh(ms, tmp_path / "missing" / "sphere.ply")
    with pytest.raises(ValueError, match="cannot write"):
        egm.save_mesh(ms, tmp_path / "sphere.unknownformat")
    assert sorted(os.listdir(tmp_path)) == ["sphere.off"]


def test_load_mesh_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        egm.load_mesh(pymeshlab.MeshSet(), tmp_path / "none.ply")
    bad = tmp_path / "bad.ply"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="cannot read"):
        egm.load_mesh(pymeshlab.MeshSet(), bad)


def test_sample_mesh_path_lists_what_exists():
    assert os.path.isfile(egm.sample_mesh_path("cow.obj"))
    with pytest.raises(ValueError, match="bunny.obj"):
        egm.sample_mesh_path("no_such_mesh.ply")


# -- the command ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def range_map(tmp_path_factory):
    """PyMeshLab's range map (a real scan, 260 units across, with quality) simplified to about
    2000 vertices and cleaned, as a PLY file."""
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, egm.sample_mesh_path("rangemaps/face000.ply"))
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=4000, preserveboundary=True)
    egm.clean_mesh(ms)
    path = str(tmp_path_factory.mktemp("input") / "face.ply")
    ms.save_current_mesh(path)
    return path


def run_command(*args):
    return subprocess.run([sys.executable, "-m", "eigengrad.meshlab_filter.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def assert_one_line_error(stderr: str, expected: str):
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("eigengrad-meshlab: error: ") and expected in last, stderr
    assert "Traceback" not in stderr


def test_command_writes_ply_meshlab_shows(range_map, tmp_path):
    output = tmp_path / "face_out.ply"
    result = run_command(range_map, output, "--source", "quality", "--n-eigs", 30, "--critical", "--colorize")
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert "eigensolve" in result.stderr  # progress bars go to stderr
    assert result.stdout.startswith(f"wrote {output}:") and "eigenpairs (mesh-Laplace)" in result.stdout
    assert os.listdir(tmp_path) == ["face_out.ply"]
    source = pymeshlab.MeshSet()
    source.load_new_mesh(range_map)
    f = source.current_mesh().vertex_scalar_array()
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, output)
    mesh = ms.current_mesh()
    vertices, faces = egm.mesh_arrays(ms)
    basis = eg.SpectralBasis.from_mesh(vertices, faces, n_eigs=30)
    expected = eg.eigen_gradient(basis, f)
    np.testing.assert_allclose(mesh.vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE), expected,
                               rtol=0, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_array_equal(mesh.vertex_scalar_array(),
                                  mesh.vertex_custom_scalar_attribute_array(egm.MAGNITUDE_ATTRIBUTE))
    labels = mesh.vertex_custom_scalar_attribute_array(egm.CRITICAL_ATTRIBUTE)
    np.testing.assert_array_equal(labels, core_critical.critical_points(basis, f).labels)
    np.testing.assert_array_equal(mesh.vertex_selection_array(), labels > 0)
    assert mesh.has_vertex_color()
    assert f"critical points of quality: {int(np.count_nonzero(labels))} critical points" in result.stdout


def test_command_point_cloud_xyz_with_jacobi(tmp_path):
    points = shapes.sample_sphere(600, seed=5)
    source = tmp_path / "cloud.xyz"
    np.savetxt(source, points)
    output = tmp_path / "cloud.ply"
    status = cli.main([str(source), str(output), "--source", "x", "--jacobi", "y", "--n-eigs", "30",
                       "--save-points", "-q"])
    assert status == 0
    assert sorted(os.listdir(tmp_path)) == ["cloud.ply", "cloud.xyz", "cloud_jacobi_set.obj"]
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, output)
    mesh = ms.current_mesh()
    assert mesh.face_number() == 0 and mesh.vertex_number() == 600
    on_set = mesh.vertex_custom_scalar_attribute_array(egm.JACOBI_ATTRIBUTE) > 0
    np.testing.assert_array_equal(mesh.vertex_selection_array(), on_set)
    basis = eg.SpectralBasis.from_points(egm.mesh_arrays(ms)[0], n_eigs=30)
    core = core_jacobi.jacobi_set(basis, mesh.vertex_matrix()[:, 0], mesh.vertex_matrix()[:, 1])
    np.testing.assert_array_equal(on_set, core.mask)
    egm.load_mesh(ms, tmp_path / "cloud_jacobi_set.obj")
    lines = ms.current_mesh()
    assert lines.vertex_number() == core.mask.sum()
    assert lines.edge_number() == sum(len(line) - 1 for line in core.polylines)


def test_command_bone_needs_clean(tmp_path, capsys):
    """PyMeshLab's bone.ply has vertices in no triangle: refused before the eigensolve with the
    main command's message, which names --clean; --clean removes them with MeshLab's filters."""
    bone = egm.sample_mesh_path("bone.ply")
    output = tmp_path / "bone.ply"
    assert cli.main([bone, str(output), "--source", "z", "--n-eigs", "20", "-q"]) == 1
    err = capsys.readouterr().err
    assert_one_line_error(err, "359 vertices lie on no triangle with area (rows [1513,")
    assert "rerun with --clean" in err
    assert not output.exists()
    assert cli.main([bone, str(output), "--source", "z", "--n-eigs", "20", "--clean"]) == 0
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, bone)
    removed = egm.clean_mesh(ms)
    assert removed["removed_vertex_number"] > 0
    written = pymeshlab.MeshSet()
    egm.load_mesh(written, output)
    assert written.current_mesh().vertex_number() == removed["vertex_number"]
    assert f"wrote {output}: gradient of z: {removed['vertex_number']} points" in capsys.readouterr().out


def test_command_other_output_format_notes_what_is_lost(range_map, tmp_path, capsys):
    output = tmp_path / "face.obj"
    assert cli.main([range_map, str(output), "--source", "z", "--n-eigs", "20", "-q"]) == 0
    captured = capsys.readouterr()
    assert "cannot hold custom attributes" in captured.err and output.exists()


@pytest.mark.parametrize("case", ["missing_input", "unreadable_input", "missing_attribute", "no_quality",
                                  "missing_folder", "output_is_folder", "no_extension", "unknown_format",
                                  "mesh_operator_on_cloud", "too_many_eigenpairs"])
def test_command_errors_are_one_line_and_leave_no_output(range_map, tmp_path, capsys, case):
    cloud = tmp_path / "cloud.xyz"
    np.savetxt(cloud, shapes.sample_sphere(300, seed=1))
    garbage = tmp_path / "garbage.ply"
    garbage.write_text("ply\nformat nonsense\n")
    (tmp_path / "folder.ply").mkdir()
    output = tmp_path / "out" / "result.ply"
    output.parent.mkdir()
    args, expected = {
        "missing_input": ([tmp_path / "nothing.ply", output, "--source", "x"], "does not exist"),
        "unreadable_input": ([garbage, output, "--source", "x"], "cannot read"),
        "missing_attribute": ([range_map, output, "--source", "temperature"], "'temperature'"),
        "no_quality": ([cloud, output, "--source", "quality"], "no vertex quality"),
        "missing_folder": ([range_map, tmp_path / "absent" / "r.ply", "--source", "x"], "does not exist"),
        "output_is_folder": ([range_map, tmp_path / "folder.ply", "--source", "x"], "is a folder"),
        "too_many_eigenpairs": ([cloud, output, "--source", "x", "--n-eigs", "5000"], "5000"),
        "no_extension": ([range_map, tmp_path / "out" / "result", "--source", "x"], "no extension"),
        "unknown_format": ([range_map, tmp_path / "out" / "result.unknownformat", "--source", "x",
                            "--n-eigs", "10"], "cannot write"),
        "mesh_operator_on_cloud": ([cloud, output, "--source", "x", "--laplacian", "mesh"], "needs triangles"),
    }[case]
    assert cli.main([str(a) for a in args] + ["-q"]) == 1
    captured = capsys.readouterr()
    assert_one_line_error(captured.err, expected)
    assert len(captured.err.strip().splitlines()) == 1
    assert os.listdir(output.parent) == []


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root may write anywhere")
def test_command_unwritable_folder(range_map, tmp_path, capsys):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert cli.main([range_map, str(locked / "r.ply"), "--source", "x", "-q"]) == 1
        assert_one_line_error(capsys.readouterr().err, "not writable")
    finally:
        locked.chmod(0o700)


def test_command_entry_point_runs_without_traceback(tmp_path):
    result = run_command(tmp_path / "absent.obj", tmp_path / "out.ply")
    assert result.returncode == 1
    assert_one_line_error(result.stderr, "does not exist")
    assert result.stdout == ""


# -- the examples, run as scripts -------------------------------------------------------------


def run_example(name, *args, cwd):
    result = subprocess.run([sys.executable, os.path.join(EXAMPLES, name), *map(str, args)],
                            capture_output=True, text=True, timeout=300, cwd=cwd)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_example_sphere_critical_points(tmp_path):
    out = run_example("sphere_critical_points.py", "--subdivisions", 3, "--n-eigs", 30,
                      "--output", tmp_path / "sphere.ply", cwd=tmp_path)
    assert "4 minima, 6 saddles, 4 maxima; minima - saddles + maxima = 2" in out
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, tmp_path / "sphere_critical_points.ply")
    assert ms.current_mesh().vertex_number() == 14
    np.testing.assert_array_equal(np.sort(ms.current_mesh().vertex_scalar_array()), [1] * 4 + [2] * 6 + [3] * 4)


def test_example_bunny_height_gradient(tmp_path):
    out = run_example("bunny_height_gradient.py", "--vertices", 2000, "--n-eigs", 40,
                      "--output", tmp_path / "bunny.ply", cwd=tmp_path)
    assert "eigen-gradient" in out and "piecewise-linear" in out
    ms = pymeshlab.MeshSet()
    loaded = egm.load_mesh(ms, tmp_path / "bunny.ply")
    assert {egm.GRADIENT_ATTRIBUTE, egm.MAGNITUDE_ATTRIBUTE, egm.CRITICAL_ATTRIBUTE} <= set(loaded["attributes"])
    mesh = ms.current_mesh()
    assert mesh.vertex_custom_point_attribute_matrix(egm.GRADIENT_ATTRIBUTE).shape == (mesh.vertex_number(), 3)
    assert mesh.selected_vertex_number() == np.count_nonzero(
        mesh.vertex_custom_scalar_attribute_array(egm.CRITICAL_ATTRIBUTE))


def test_example_cow_point_cloud_jacobi(tmp_path):
    out = run_example("cow_point_cloud_jacobi.py", "--points", 1500, "--n-eigs", 30,
                      "--output", tmp_path / "cow.ply", cwd=tmp_path)
    assert "points Laplacian" in out
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, tmp_path / "cow.ply")
    mesh = ms.current_mesh()
    assert mesh.face_number() == 0
    on_set = mesh.vertex_custom_scalar_attribute_array(egm.JACOBI_ATTRIBUTE) > 0
    assert 0 < on_set.sum() < mesh.vertex_number()
    egm.load_mesh(ms, tmp_path / "cow_jacobi_set.obj")
    lines = ms.current_mesh()
    assert lines.vertex_number() == on_set.sum() and lines.edge_number() > 0
    assert "polylines" in out


def test_attribute_names_match_the_other_front_ends():
    from eigengrad.meshio import RESULT_PROPERTIES

    names = {*egm.GRADIENT_COMPONENT_ATTRIBUTES, egm.MAGNITUDE_ATTRIBUTE, egm.CRITICAL_ATTRIBUTE,
             egm.JACOBI_ATTRIBUTE, egm.KAPPA_ATTRIBUTE}
    assert names == set(RESULT_PROPERTIES)


def test_missing_pymeshlab_is_a_helpful_import_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "pymeshlab", None)  # makes "import pymeshlab" fail
    with pytest.raises(ImportError, match=r"pip install 'eigengrad\[meshlab\]'"):
        egm.load_mesh(object(), tmp_path / "x.ply")
    assert cli.main([str(tmp_path / "x.ply"), str(tmp_path / "y.ply"), "-q"]) == 1
    assert_one_line_error(capsys.readouterr().err, "needs PyMeshLab")


@pytest.mark.parametrize("name, content, message", [
    ("empty.xyz", "", "the file is empty"),
    ("two.xyz", "0 0\n1 0\n0 1\n1 1\n", "2 columns per line; an .xyz file needs x y z"),
    ("scan.txt", "0 0 0\n1 0 0\n0 1 0\n0 0 1\n", "PyMeshLab found no points in it"),
    ("nan.xyz", "0 0 0\n1 0 0\nnan 1 0\n0 0 1\n0 1 1\n", "hold NaN or Inf at rows [2]"),
])
def test_command_refuses_bad_files_as_the_main_command_does(tmp_path, capsys, name, content, message):
    from eigengrad import cli as core_cli

    source = tmp_path / name
    source.write_text(content)
    output = tmp_path / "out" / "result.ply"
    output.parent.mkdir()
    assert cli.main([str(source), str(output), "-q"]) == 1
    assert_one_line_error(capsys.readouterr().err, message)
    assert os.listdir(output.parent) == []
    if name.endswith(".xyz"):  # the main command reads these itself: the same message
        assert core_cli.main(["gradient", str(source), "-o", str(output), "-q"]) == 1
        assert message in capsys.readouterr().err


def test_command_reads_an_xyz_header_as_a_header(tmp_path, capsys):
    points = shapes.sample_sphere(300, seed=2)
    source = tmp_path / "scan.xyz"
    source.write_text("x y z\n" + "\n".join(" ".join(repr(float(c)) for c in p) for p in points) + "\n")
    output = tmp_path / "scan.ply"
    assert cli.main([str(source), str(output), "--n-eigs", "20"]) == 0
    assert "300 points" in capsys.readouterr().out
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, output)
    np.testing.assert_array_equal(ms.current_mesh().vertex_matrix(), points)


def test_clean_removes_a_sliver_meshlab_keeps(small_icosphere, tmp_path):
    """A triangle of area ~1e-17 on three vertices of one edge: MeshLab's null-face filter
    keeps it, the operators count it as without area; clean_mesh removes it too."""
    v, f = small_icosphere
    a, b, c = f[0]
    mid = 0.5 * (v[a] + v[b]) + 1e-14 * np.cross(v[b] - v[a], v[c] - v[a])
    vertices = np.vstack([v, mid])
    m = vertices.shape[0] - 1
    faces = np.vstack([f[1:], [[a, m, c], [m, b, c], [a, b, m]]])
    meshlab_only = meshset(vertices, faces)
    meshlab_only.meshing_remove_null_faces()
    assert meshlab_only.current_mesh().face_number() == faces.shape[0]
    ms = meshset(vertices, faces, quality=vertices[:, 2])
    cleaned = egm.clean_mesh(ms)
    assert cleaned["face_number"] == faces.shape[0] - 1 and cleaned["vertex_number"] == vertices.shape[0]
    assert any("dropped 1 triangle" in note for note in cleaned["notes"])
    measures = egm.eigen_gradient(ms, n_eigs=20)
    np.testing.assert_array_equal(egm.vertex_function(ms, "quality"),
                                  ms.current_mesh().vertex_custom_scalar_attribute_array(egm.MAGNITUDE_ATTRIBUTE))
    assert measures["vertex_number"] == vertices.shape[0]


def test_command_shares_the_main_commands_options():
    from eigengrad import cli as core_cli

    parser = cli.build_parser()
    options = {flag for action in parser._actions for flag in action.option_strings}
    for name in ("source", *core_cli.GRADIENT_OPTIONS, *core_cli.BASIS_OPTIONS, "basis", *core_cli.PICTURE_OPTIONS,
                 "clean", "quiet"):
        flags, keywords = core_cli.OPTIONS[name]
        assert set(flags) <= options
        action = next(a for a in parser._actions if flags[0] in a.option_strings)
        assert action.default == keywords.get("default", False if keywords.get("action") == "store_true" else None)
    assert "--version" in options


def test_command_basis_cache_picture_and_version(small_icosphere, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    v, f = small_icosphere
    source = tmp_path / "sphere.ply"
    from eigengrad import meshio

    meshio.write_ply(source, v, f)
    cache, picture = tmp_path / "sphere.npz", tmp_path / "sphere.png"
    first, second = tmp_path / "first.ply", tmp_path / "second.ply"
    assert cli.main([str(source), str(first), "--n-eigs", "20", "--basis", str(cache), "--png", str(picture),
                     "--critical", "-q"]) == 0
    assert cache.exists() and picture.stat().st_size > 0
    basis = eg.SpectralBasis.load(cache)
    np.testing.assert_array_equal(basis.points, v)
    assert cli.main([str(source), str(second), "--basis", str(cache), "--critical", "-q"]) == 0
    a, b = pymeshlab.MeshSet(), pymeshlab.MeshSet()
    egm.load_mesh(a, first)
    egm.load_mesh(b, second)
    for name in (egm.MAGNITUDE_ATTRIBUTE, egm.CRITICAL_ATTRIBUTE):
        np.testing.assert_array_equal(a.current_mesh().vertex_custom_scalar_attribute_array(name),
                                      b.current_mesh().vertex_custom_scalar_attribute_array(name))
    with pytest.raises(SystemExit):
        cli.main(["--version"])
    assert capsys.readouterr().out.startswith("eigengrad-meshlab ")


def test_command_refuses_repeated_points_naming_clean(tmp_path, capsys):
    points = shapes.sample_sphere(300, seed=1)
    source = tmp_path / "scan.xyz"
    np.savetxt(source, np.vstack([points, points[:40]]))
    output = tmp_path / "out" / "scan.ply"
    output.parent.mkdir()
    assert cli.main([str(source), str(output), "--n-eigs", "20", "-q"]) == 1
    err = capsys.readouterr().err
    assert_one_line_error(err, "40 rows repeat the position of another; rerun with --clean")
    assert os.listdir(output.parent) == []
    assert cli.main([str(source), str(output), "--n-eigs", "20", "--clean", "-q"]) == 0
    ms = pymeshlab.MeshSet()
    egm.load_mesh(ms, output)
    assert ms.current_mesh().vertex_number() == 300


def test_readme_command_runs_as_written(tmp_path):
    """meshlab_filter/README.md's command line, as written, on PyMeshLab's bone: its summary
    line is the one the README shows, and the picture is written."""
    import shlex
    import shutil

    text = open(os.path.join(os.path.dirname(__file__), os.pardir, "meshlab_filter", "README.md")).read()
    block = text[text.index("$ eigengrad-meshlab bone.ply"):]
    command, shown = block.splitlines()[:2]
    shutil.copy(egm.sample_mesh_path("bone.ply"), tmp_path / "bone.ply")
    done = subprocess.run([sys.executable, "-m", "eigengrad.meshlab_filter.cli", *shlex.split(command)[2:]],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = done.stdout.strip()
    # Counts and sizes exactly; the inferred noise to the printed digits may move with BLAS.
    assert summary.split("; adaptive:")[0] == shown.split("; adaptive:")[0]
    assert summary.split("mesh vertices used as given; ")[1] == shown.split("mesh vertices used as given; ")[1]
    assert sorted(os.listdir(tmp_path)) == ["bone.ply", "bone_z.ply", "bone_z.png"]
