"""The Blender extension in the headless bpy module: its arrays equal eigengrad's on the same
points, its results are right on spheres, bad input cancels without touching anything, and the
built archive installs the way a user installs it."""

import json
import os
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import eigengrad  # noqa: E402
from eigengrad import critical_points, jacobi_set, pipeline, shapes  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import blender_addon  # noqa: E402
import blender_helpers as bh  # noqa: E402
from blender_addon import convert, operators  # noqa: E402

N_EIGS = 40


@pytest.fixture(scope="module", autouse=True)
def addon():
    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


@pytest.fixture(autouse=True)
def fresh_file():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    operators.clear_caches()
    yield


@pytest.fixture
def sphere(small_icosphere):
    """A 642-vertex unit icosphere object, its positions as Blender stores them, and faces."""
    vertices, faces = small_icosphere
    obj = bh.mesh_object("sphere", vertices, faces)
    return obj, bh.positions(obj), faces


def _snapshot(obj):
    data = obj.data
    attrs = {a.name: (a.data_type, a.domain, bh.attribute(data, a.name).copy())
             for a in data.attributes
             if a.data_type in ("FLOAT", "INT", "BOOLEAN", "FLOAT_VECTOR") and a.domain in ("POINT", "FACE")}
    return {"objects": sorted(bpy.data.objects.keys()), "meshes": sorted(bpy.data.meshes.keys()),
            "curves": sorted(bpy.data.hair_curves.keys()), "attributes": attrs,
            "positions": bh.positions(obj), "last": obj.eigengrad.last_operation}


def _assert_unchanged(before, after):
    assert after["objects"] == before["objects"]
    assert after["meshes"] == before["meshes"]
    assert after["curves"] == before["curves"]
    assert after["last"] == before["last"]
    np.testing.assert_array_equal(after["positions"], before["positions"])
    assert sorted(after["attributes"]) == sorted(before["attributes"])
    for name, (dtype, domain, values) in before["attributes"].items():
        assert after["attributes"][name][:2] == (dtype, domain)
        np.testing.assert_array_equal(after["attributes"][name][2], values)


# The reference bases, built by the core from the test's own arrays (independently of the
# add-on's cache) and shared between tests.
_reference_bases = pipeline.BasisCache(max_entries=8)


def _core_basis(points, faces, n_eigs=N_EIGS, laplacian="auto"):
    return _reference_bases.get(points, faces, n_eigs, laplacian)


def _core_gradient(points, faces, f, n_eigs=N_EIGS, laplacian="auto", **kwargs):
    return eigengrad.eigen_gradient(_core_basis(points, faces, n_eigs, laplacian), f, **kwargs)


def _float32_close(actual, expected):
    """The attribute is the core's float64 result stored as float32."""
    np.testing.assert_allclose(actual, expected.astype(np.float32), rtol=0, atol=1e-6 * np.abs(expected).max())


# -- gradient ------------------------------------------------------------------------------

def test_gradient_attributes_equal_core(sphere):
    obj, points, faces = sphere
    assert bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS) == {"FINISHED"}
    expected = _core_gradient(points, faces, points[:, 2])
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), expected)
    _float32_close(bh.attribute(obj.data, "eigengrad_magnitude"), np.linalg.norm(expected, axis=1))
    assert obj.data.attributes["eigengrad_gradient"].domain == "POINT"

    # One segment per point, from the point along the gradient, as pipeline draws it.
    curves = bpy.data.objects["sphere_gradient"]
    assert curves.type == "CURVES" and curves.parent == obj
    segment_points, sizes = bh.curve_positions(curves)
    np.testing.assert_array_equal(sizes, np.full(points.shape[0], 2))
    starts, ends, _ = pipeline.gradient_segments(points, expected)
    np.testing.assert_allclose(segment_points[0::2], starts, atol=1e-6)
    np.testing.assert_allclose(segment_points[1::2], ends, atol=1e-6)


def test_gradient_options_k1_k_and_length(sphere):
    obj, points, faces = sphere
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, n_function=12, k=8,
                               length_scale=0.05)
    expected = _core_gradient(points, faces, points[:, 0], n_function=12, k=8)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), expected)
    segment_points, _ = bh.curve_positions(bpy.data.objects["sphere_gradient"])
    longest = np.linalg.norm(segment_points[1::2] - segment_points[0::2], axis=1).max()
    assert longest == pytest.approx(0.05, rel=1e-5)


def test_gradient_without_curves(sphere):
    obj, _, _ = sphere
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=False)
    assert "eigengrad_gradient" in obj.data.attributes
    assert "sphere_gradient" not in bpy.data.objects


@pytest.mark.slow
def test_gradient_accuracy_against_analytic_truth(icosphere):
    """Uniform 2562-point sphere, mesh Laplacian, N = 100 as in the paper: at most the errors
    of the paper's Table 3 (mesh-L): f1 = x 0.26 % magnitude / 0.316 deg median angle,
    f2 1.7 % / 0.519 deg."""
    vertices, faces = icosphere
    obj = bh.mesh_object("sphere", vertices, faces)
    points = bh.positions(obj)
    paper = {"x": (0.26, 0.316), "f2": (1.7, 0.519)}
    for name, (paper_magnitude, paper_angle) in paper.items():
        fn = shapes.FUNCTIONS[name]
        bh.set_attribute(obj, f"f_{name}", "FLOAT", fn.value(points))
        assert bpy.ops.eigengrad.gradient(source=f"f_{name}", n_eigs=100, as_curves=False) == {"FINISHED"}
        grad = bh.attribute(obj.data, "eigengrad_gradient")
        truth = shapes.surface_gradient(fn, points)
        # The errors as the project's reproduction defines them: magnitude error summed over
        # the points relative to the summed true magnitude, median angle over all points.
        g_mag, t_mag = np.linalg.norm(grad, axis=1), np.linalg.norm(truth, axis=1)
        magnitude_error = 100 * np.abs(g_mag - t_mag).sum() / t_mag.sum()
        cosine = np.einsum("ij,ij->i", grad, truth) / np.maximum(g_mag * t_mag, 1e-300)
        median_angle = np.degrees(np.median(np.arccos(np.clip(cosine, -1, 1))))
        assert magnitude_error <= paper_magnitude, name
        assert median_angle <= paper_angle, name
    # Both functions used one eigensolve.
    assert obj.eigengrad.last_basis == "cached"


# -- sources -------------------------------------------------------------------------------

@pytest.mark.parametrize("name, axis", [("POSITION_X", 0), ("POSITION_Y", 1), ("position_z", 2), ("y", 1)])
def test_coordinate_sources(sphere, name, axis):
    obj, points, faces = sphere
    bpy.ops.eigengrad.gradient(source=name, n_eigs=N_EIGS, as_curves=False)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, faces, points[:, axis]))


def test_float_attribute_source(sphere):
    obj, points, faces = sphere
    values = np.exp(points[:, 0]) * points[:, 1]
    bh.set_attribute(obj, "heat", "FLOAT", values)
    bpy.ops.eigengrad.gradient(source="heat", n_eigs=N_EIGS, as_curves=False)
    stored = values.astype(np.float32).astype(np.float64)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, faces, stored))


def test_vertex_group_source(sphere):
    """Weights of the group's members; vertices outside the group count as weight 0."""
    obj, points, faces = sphere
    group = obj.vertex_groups.new(name="mask")
    members = np.flatnonzero(points[:, 2] > -0.5)
    weights = (points[members, 2] + 0.5) / 1.5
    for index, weight in zip(members.tolist(), weights.tolist()):
        group.add([index], weight, "REPLACE")
    bpy.ops.eigengrad.gradient(source="mask", n_eigs=N_EIGS, as_curves=False)
    expected_f = np.zeros(points.shape[0])
    expected_f[members] = weights.astype(np.float32)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, faces, expected_f))


def test_source_pickers_list_coordinates_attributes_and_groups(sphere):
    obj, points, _ = sphere
    bh.set_attribute(obj, "heat", "FLOAT", points[:, 0])
    bh.set_attribute(obj, "count", "INT", np.arange(points.shape[0]))
    obj.vertex_groups.new(name="mask")
    from blender_addon import convert

    listed = convert.available_sources(obj)
    assert listed[:3] == [("POSITION_X", "coordinate"), ("POSITION_Y", "coordinate"), ("POSITION_Z", "coordinate")]
    assert ("heat", "attribute") in listed and ("mask", "vertex group") in listed
    assert all(name != "count" for name, _ in listed)  # INT attributes are not sources
    obj.eigengrad.source = "heat"
    obj.eigengrad.second_source = "mask"
    assert (obj.eigengrad.source, obj.eigengrad.second_source) == ("heat", "mask")


# -- operator choice, caching, poses ---------------------------------------------------------

def test_loose_vertices_use_the_point_cloud_laplacian(small_icosphere):
    vertices, _ = small_icosphere
    obj = bh.mesh_object("cloud", vertices)  # no faces
    points = bh.positions(obj)
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=False)
    basis = eigengrad.SpectralBasis.from_points(points, n_eigs=N_EIGS)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), eigengrad.eigen_gradient(basis, points[:, 0]))
    with pytest.raises(RuntimeError, match="needs triangles"):
        bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, laplacian="MESH")


def test_point_cloud_object():
    """A Blender point cloud: the Voronoi-Laplace basis of its points, normals left to the core."""
    bpy.ops.object.pointcloud_random_add()
    obj = bpy.context.active_object
    assert obj.type == "POINTCLOUD"
    n = len(obj.data.points)
    obj.data.attributes["position"].data.foreach_set(
        "vector", shapes.sample_sphere(n, "uniform", seed=0).astype(np.float32).ravel())
    points = bh.attribute(obj.data, "position")
    assert bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=30) == {"FINISHED"}
    basis = _core_basis(points, None, n_eigs=30)
    assert basis.kind == "points"
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), eigengrad.eigen_gradient(basis, points[:, 2]))
    assert bpy.ops.eigengrad.jacobi_set(source="POSITION_X", second_source="POSITION_Y", n_eigs=30) == {"FINISHED"}
    expected = jacobi_set(basis, points[:, 0], points[:, 1])
    np.testing.assert_array_equal(bh.attribute(obj.data, "eigengrad_jacobi"), expected.mask)
    assert bpy.ops.eigengrad.critical_points(source="POSITION_Z", n_eigs=30) == {"FINISHED"}
    np.testing.assert_array_equal(bh.attribute(obj.data, "eigengrad_critical"),
                                  critical_points(basis, points[:, 2]).labels)
    assert {"PointCloud_gradient", "PointCloud_critical", "PointCloud_jacobi"} <= set(bpy.data.objects.keys())


def test_points_laplacian_on_a_mesh(sphere):
    obj, points, faces = sphere
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, laplacian="POINTS", as_curves=False)
    expected = _core_gradient(points, faces, points[:, 0], laplacian="points")
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), expected)
    mesh_result = _core_gradient(points, faces, points[:, 0], laplacian="mesh")
    assert not np.allclose(expected, mesh_result, atol=1e-6)  # the choice made a difference


def test_ngons_are_triangulated(small_icosphere):
    """A quad mesh (a UV sphere) gives the same result as its triangulation."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12)
    obj = bpy.context.active_object
    points = bh.positions(obj)
    obj.data.calc_loop_triangles()
    tris = np.array([t.vertices[:] for t in obj.data.loop_triangles])
    assert any(len(p.vertices) == 4 for p in obj.data.polygons)
    bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS, as_curves=False)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, tris, points[:, 2]))


def test_basis_is_cached_per_object_and_geometry(sphere):
    obj, points, _ = sphere
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=False)
    assert obj.eigengrad.last_basis == "computed"
    bpy.ops.eigengrad.gradient(source="POSITION_Y", n_eigs=N_EIGS, n_function=10, as_curves=False)
    assert obj.eigengrad.last_basis == "cached"
    bpy.ops.eigengrad.jacobi_set(source="POSITION_X", second_source="POSITION_Y", n_eigs=N_EIGS)
    assert obj.eigengrad.last_basis == "cached"
    cache = operators.basis_cache(obj)
    assert (cache.misses, cache.hits, cache.stored) == (1, 2, 0)
    # Another N, or moved geometry, is another basis.
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS - 10, as_curves=False)
    assert obj.eigengrad.last_basis == "computed"
    obj.data.vertices[0].co.x += 0.01
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=False)
    assert obj.eigengrad.last_basis == "computed"
    assert cache.misses == 3


def _rotated_shape_key(obj, points, angle=0.7):
    """A shape key that rotates the sphere about z: an isometric deformation."""
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    obj.shape_key_add(name="Basis")
    key = obj.shape_key_add(name="turned")
    key.data.foreach_set("co", (points @ rotation.T).astype(np.float32).ravel())
    key.value = 1.0
    bpy.context.view_layer.update()
    return rotation


def test_deformed_pose_reuses_the_rest_basis(sphere):
    obj, points, faces = sphere
    _rotated_shape_key(obj, points)
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=False)  # rest pose
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, use_deformed=True,
                               reuse_rest_basis=True, as_curves=False)
    assert obj.eigengrad.last_basis == "cached"
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    pose = bh.positions(evaluated)
    assert not np.allclose(pose, points)
    rest_basis = _core_basis(points, faces)
    expected = eigengrad.eigen_gradient(rest_basis, pose[:, 0], points=pose)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), expected)
    # Without reuse, the pose gets its own basis.
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, use_deformed=True,
                               reuse_rest_basis=False, as_curves=False)
    assert obj.eigengrad.last_basis == "computed"
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(pose, faces, pose[:, 0]))


def test_deformed_shape_with_more_points_is_refused(sphere):
    obj, _, _ = sphere
    obj.modifiers.new("subdivide", "SUBSURF")
    before = _snapshot(obj)
    with pytest.raises(RuntimeError, match="has 3842 points but its data has 642"):
        bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, use_deformed=True)
    _assert_unchanged(before, _snapshot(obj))
    # The rest positions remain usable.
    assert bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, use_deformed=False) == {"FINISHED"}


def test_properties_not_given_take_the_panel_settings(sphere):
    obj, points, faces = sphere
    context = bpy.context
    context.scene.eigengrad.n_eigs = 30
    context.scene.eigengrad.k = 12
    context.scene.eigengrad.as_curves = False
    obj.eigengrad.source = "POSITION_Y"
    assert bpy.ops.eigengrad.gradient() == {"FINISHED"}
    expected = _core_gradient(points, faces, points[:, 1], n_eigs=30, k=12)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), expected)
    assert "sphere_gradient" not in bpy.data.objects
    assert obj.eigengrad.last_operation == "Eigen-Gradient"
    assert "642 points" in obj.eigengrad.last_summary
    # What is given wins over the panel.
    bpy.ops.eigengrad.gradient(source="POSITION_Z", k=10)
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"),
                   _core_gradient(points, faces, points[:, 2], n_eigs=30, k=10))


def test_progress_reaches_the_window_manager():
    class Recorder:
        def __init__(self):
            self.values = []

        def progress_update(self, value):
            self.values.append(value)

    recorder = Recorder()
    callback = operators._WindowProgress(recorder)
    vertices, faces = shapes.icosphere(2)
    pipeline.build_basis(vertices, faces, 10, progress=eigengrad.Progress(callback))
    assert "eigensolve" in callback.stages
    assert recorder.values and all(0 <= v <= 100 for v in recorder.values) and 100 in recorder.values


# -- critical points and Jacobi sets ---------------------------------------------------------

def test_critical_points_of_xyz_on_a_sphere(sphere):
    """xyz on the sphere: 4 minima, 6 saddles, 4 maxima."""
    obj, points, faces = sphere
    values = points[:, 0] * points[:, 1] * points[:, 2]
    bh.set_attribute(obj, "xyz", "FLOAT", values)
    assert bpy.ops.eigengrad.critical_points(source="xyz", n_eigs=N_EIGS) == {"FINISHED"}
    labels = bh.attribute(obj.data, "eigengrad_critical")
    assert [int(np.count_nonzero(labels == code)) for code in (1, 2, 3)] == [4, 6, 4]
    basis = _core_basis(points, faces)
    expected = critical_points(basis, values.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(labels, expected.labels)
    # Markers: one diamond (6 vertices) per critical point, material by kind.
    markers = bpy.data.objects["sphere_critical"]
    assert markers.parent == obj and len(markers.data.vertices) == 6 * 14
    kind_of_face = bh.attribute(markers.data, "eigengrad_kind")
    np.testing.assert_array_equal(kind_of_face, np.repeat(expected.codes, 8))
    centres = bh.positions(markers).reshape(14, 6, 3).mean(axis=1)
    np.testing.assert_allclose(centres, points[expected.indices], atol=1e-6)
    assert [m.name for m in markers.data.materials] == ["eigengrad_minimum", "eigengrad_saddle", "eigengrad_maximum"]
    assert "14 critical points (4 minima, 6 saddles, 4 maxima); index sum minima - saddles + maxima = 2" \
        in obj.eigengrad.last_summary
    # The paper's literal rule, chosen in the operator, reaches the core (on a noisy function,
    # where the two rules differ).
    noisy = (values + 0.3 * np.random.default_rng(0).normal(size=values.size)).astype(np.float32)
    bh.set_attribute(obj, "noisy", "FLOAT", noisy)
    literal = critical_points(basis, noisy.astype(np.float64), rule="magnitude")
    assert not np.array_equal(literal.labels, critical_points(basis, noisy.astype(np.float64)).labels)
    assert bpy.ops.eigengrad.critical_points(source="noisy", n_eigs=N_EIGS, rule="MAGNITUDE") == {"FINISHED"}
    np.testing.assert_array_equal(bh.attribute(obj.data, "eigengrad_critical"), literal.labels)


def test_jacobi_set_of_x_and_y_is_the_equator(sphere):
    """kappa = <grad x x grad y, n> = z on the unit sphere: the Jacobi set is the equator."""
    obj, points, faces = sphere
    assert bpy.ops.eigengrad.jacobi_set(source="POSITION_X", second_source="POSITION_Y",
                                        n_eigs=N_EIGS) == {"FINISHED"}
    mask = bh.attribute(obj.data, "eigengrad_jacobi")
    basis = _core_basis(points, faces)
    normals = np.empty(points.size, dtype=np.float32)
    obj.data.vertex_normals.foreach_get("vector", normals)
    expected = jacobi_set(basis, points[:, 0], points[:, 1], normals=normals.reshape(-1, 3).astype(np.float64))
    np.testing.assert_array_equal(mask, expected.mask)
    on_set = points[mask]
    assert on_set.shape[0] > 0
    assert np.abs(on_set[:, 2]).max() < basis.d0  # within one spacing of z = 0
    # It goes all the way round: every longitude sector of 30 degrees has Jacobi points.
    sectors = np.floor((np.arctan2(on_set[:, 1], on_set[:, 0]) + np.pi) / (np.pi / 6)).astype(int) % 12
    assert set(sectors.tolist()) == set(range(12))
    curve_points, sizes = bh.curve_positions(bpy.data.objects["sphere_jacobi"])
    polylines = [line for line in expected.polylines if len(line)]
    np.testing.assert_array_equal(sizes, [len(line) for line in polylines])
    np.testing.assert_allclose(curve_points, points[np.concatenate(polylines)], atol=1e-6)


def test_rerun_replaces_the_helper_objects(sphere):
    obj, _, _ = sphere
    for source in ("POSITION_X", "POSITION_Y"):
        bpy.ops.eigengrad.gradient(source=source, n_eigs=N_EIGS)
        bpy.ops.eigengrad.critical_points(source=source, n_eigs=N_EIGS)
    assert sorted(bpy.data.objects.keys()) == ["sphere", "sphere_critical", "sphere_gradient"]
    assert sorted(bpy.data.hair_curves.keys()) == ["sphere_gradient"]
    assert sorted(bpy.data.meshes.keys()) == ["sphere", "sphere_critical"]


# -- bad input ---------------------------------------------------------------------------------

def _bad_cases(obj, points):
    bh.set_attribute(obj, "count", "INT", np.arange(points.shape[0]))
    bh.set_attribute(obj, "per_face", "FLOAT", np.zeros(len(obj.data.polygons)), domain="FACE")
    holes = points[:, 0].copy()
    holes[5] = np.nan
    bh.set_attribute(obj, "holes", "FLOAT", holes)
    return [
        (bpy.ops.eigengrad.gradient, dict(source="missing"), "no coordinate, float POINT attribute or vertex group named 'missing'"),
        (bpy.ops.eigengrad.gradient, dict(source="count"), "'count' .* is a INT"),
        (bpy.ops.eigengrad.gradient, dict(source="per_face"), "FACE domain"),
        (bpy.ops.eigengrad.gradient, dict(source="holes"), "NaN"),
        (bpy.ops.eigengrad.gradient, dict(source="POSITION_X", n_function=N_EIGS + 5), "n_function"),
        (bpy.ops.eigengrad.gradient, dict(source="POSITION_X", n_eigs=10_000), "n_eigs"),
        (bpy.ops.eigengrad.critical_points, dict(source="holes"), "NaN"),
        (bpy.ops.eigengrad.jacobi_set, dict(source="POSITION_X", second_source="missing"), "'missing'"),
    ]


def test_bad_input_cancels_and_leaves_the_object_untouched(sphere):
    obj, points, _ = sphere
    cases = _bad_cases(obj, points)
    before = _snapshot(obj)
    for operator, kwargs, message in cases:
        with pytest.raises(RuntimeError, match=message):
            operator(n_eigs=kwargs.pop("n_eigs", N_EIGS), **kwargs)
        _assert_unchanged(before, _snapshot(obj))


def test_failed_rerun_keeps_the_previous_results(sphere):
    obj, points, _ = sphere
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS)
    bpy.ops.eigengrad.critical_points(source="POSITION_X", n_eigs=N_EIGS)
    cases = _bad_cases(obj, points)
    before = _snapshot(obj)
    before_curve = bh.curve_positions(bpy.data.objects["sphere_gradient"])[0]
    for operator, kwargs, message in cases:
        with pytest.raises(RuntimeError, match=message):
            operator(n_eigs=kwargs.pop("n_eigs", N_EIGS), **kwargs)
    _assert_unchanged(before, _snapshot(obj))
    np.testing.assert_array_equal(bh.curve_positions(bpy.data.objects["sphere_gradient"])[0], before_curve)


def test_a_failure_while_writing_leaves_nothing_behind(sphere, monkeypatch):
    obj, _, _ = sphere
    from blender_addon import convert

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(convert, "make_curves", broken)
    before = _snapshot(obj)
    with pytest.raises(RuntimeError, match="disk full"):
        bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS, as_curves=True)
    _assert_unchanged(before, _snapshot(obj))


def test_too_few_vertices_cancel():
    obj = bh.mesh_object("tri", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    before = _snapshot(obj)
    with pytest.raises(RuntimeError, match="need at least .* got 3"):
        bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=2)
    _assert_unchanged(before, _snapshot(obj))


def test_unsupported_or_missing_object_is_refused():
    bpy.ops.object.camera_add()
    assert bpy.context.active_object.type == "CAMERA"
    for operator in (bpy.ops.eigengrad.gradient, bpy.ops.eigengrad.critical_points, bpy.ops.eigengrad.jacobi_set):
        assert not operator.poll()
        with pytest.raises(RuntimeError, match="poll"):
            operator()
    assert sorted(bpy.data.objects.keys()) == ["Camera"]


class _RecordingLayout:
    """Stands in for a panel's UILayout and records what the panel draws."""

    def __init__(self, log=None):
        self.log = [] if log is None else log
        self.enabled = True

    def _child(self, *args, **kwargs):
        return _RecordingLayout(self.log)

    column = row = box = _child

    def label(self, text="", **kwargs):
        self.log.append(("label", text))

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties.keys(), name
        self.log.append(("prop", name))

    def operator(self, idname, **kwargs):
        self.log.append(("operator", idname))


def test_panel_draws_the_controls_and_the_last_run(sphere):
    obj, _, _ = sphere
    panel_class = bpy.types.VIEW3D_PT_eigengrad
    layout = _RecordingLayout()
    panel_class.draw(type("PanelStandIn", (), {"layout": layout})(), bpy.context)
    drawn = layout.log
    assert [name for kind, name in drawn if kind == "operator"] == [
        "eigengrad.gradient", "eigengrad.critical_points", "eigengrad.jacobi_set"]
    assert {"source", "second_source", "n_eigs", "n_function", "n_embed", "k", "laplacian",
            "use_deformed", "reuse_rest_basis", "as_curves", "length_scale"} <= {n for k, n in drawn if k == "prop"}
    bpy.ops.eigengrad.gradient(source="POSITION_X", n_eigs=N_EIGS)
    layout = _RecordingLayout()
    panel_class.draw(type("PanelStandIn", (), {"layout": layout})(), bpy.context)
    labels = [name for kind, name in layout.log if kind == "label"]
    assert any(text.startswith("Eigen-Gradient:") and "basis computed" in text for text in labels)
    assert "gradient of POSITION_X at 642 points" in labels
    assert f"Basis in file: {N_EIGS} eigenpairs" in labels
    # K1 = 0 (the adaptive default): the panel shows what was inferred for the function.
    points, faces = bh.positions(obj), sphere[2]
    basis = _core_basis(points, faces)
    assert pipeline.scale_summary(basis, eigengrad.infer_scale(basis, points[:, 0])) in labels


# -- the modal run, Esc, and the basis kept in the file ----------------------------------------

class _Reports(list):
    """Stands in for an operator's report()."""

    def __call__(self, level, message):
        self.append((set(level), message))


def _drive(solve, limit_s=120.0):
    """The window's timer loop: one TIMER event every TIMER_SECONDS until the run ends."""
    deadline = time.monotonic() + limit_s
    while True:
        status = solve.step(bpy.context, "TIMER")
        if status != {"RUNNING_MODAL"}:
            return status
        assert time.monotonic() < deadline, "the run did not end"
        time.sleep(operators.TIMER_SECONDS)


def _held_in_eigensolve(solve):
    """Hold the worker at its first eigensolve report until released, so that the main thread
    sees the run in that stage whatever the machine's speed."""
    reached, release = threading.Event(), threading.Event()
    forward = solve.progress.callback

    def callback(stage, done, total):
        if stage == "eigensolve" and not release.is_set():
            reached.set()
            release.wait(60)
        forward(stage, done, total)

    solve.progress.callback = callback
    return reached, release


def test_modal_run_solves_off_the_main_thread_and_keeps_the_handler_running(sphere):
    obj, points, faces = sphere
    reports = _Reports()
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, report=reports,
                                    source="POSITION_Z", n_eigs=N_EIGS, as_curves=False)
    reached, release = _held_in_eigensolve(solve)
    solve.start(bpy.context)
    assert reached.wait(60)
    # The operator's own modal method, on events while the worker is busy.
    operator = types.SimpleNamespace(_solve=solve)
    modal = operators.EIGENGRAD_OT_gradient.modal
    assert modal(operator, bpy.context, types.SimpleNamespace(type="MOUSEMOVE")) == {"PASS_THROUGH"}
    for _ in range(3):
        assert modal(operator, bpy.context, types.SimpleNamespace(type="TIMER")) == {"RUNNING_MODAL"}
    assert solve.calls_during_eigensolve == 3
    assert all("eigensolve" in text and "Esc to cancel" in text for text in solve.status_history)
    assert "eigengrad_gradient" not in obj.data.attributes  # nothing written while running
    release.set()
    assert _drive(solve) == {"FINISHED"}
    # The eigensolve ran in a process of its own, the rest on the worker thread.
    assert solve.solver_pid is not None and solve.solver_pid != os.getpid()
    assert not solve.thread.is_alive() and not solve.process_run.process.is_alive()
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, faces, points[:, 2]))
    assert obj.eigengrad.last_basis == "computed"
    assert any("INFO" in level and "gradient of POSITION_Z" in text for level, text in reports)


def test_status_text_shows_stage_percentage_and_time_left(sphere):
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, source="POSITION_Z",
                                    n_eigs=N_EIGS)
    solve.progress.start("eigensolve", total=100)
    solve.progress._t0 -= 10.0  # begun ten seconds ago
    solve.progress.update(25)
    text = solve.status_text()
    assert text.startswith("Eigen-Gradient: eigensolve 25% (") and text.endswith("- Esc to cancel")
    left = float(text.split("about ")[1].split(" s left")[0])
    assert 29.0 <= left <= 32.0  # 75 steps to go at 2.5 steps a second
    solve.progress.start("gradient", total=1)
    assert "gradient (" in solve.status_text() and "%" not in solve.status_text()


def test_escape_cancels_and_leaves_the_object_as_it_was(sphere):
    obj, points, _ = sphere
    bpy.ops.eigengrad.critical_points(source="POSITION_X", n_eigs=N_EIGS)  # earlier results to keep
    before = _snapshot(obj)
    stored_before = obj.data[convert.BASIS_PROPERTY]["key"]
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, report=_Reports(),
                                    source="POSITION_Y", n_eigs=N_EIGS - 5)
    reached, release = _held_in_eigensolve(solve)
    solve.start(bpy.context)
    assert reached.wait(60)
    assert solve.step(bpy.context, "TIMER") == {"RUNNING_MODAL"}
    assert solve.step(bpy.context, "ESC") == {"CANCELLED"}
    assert not solve.process_run.process.is_alive()  # the eigensolve was stopped at once
    release.set()
    solve.thread.join(60)
    assert not solve.thread.is_alive()
    assert solve.result is None and solve.error is None
    _assert_unchanged(before, _snapshot(obj))
    assert obj.data[convert.BASIS_PROPERTY]["key"] == stored_before
    assert len(operators.basis_cache(obj)) == 1  # only the earlier run's basis


def test_geometry_edited_during_the_run_is_not_overwritten(sphere):
    obj, _, _ = sphere
    reports = _Reports()
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, report=reports,
                                    source="POSITION_Y", n_eigs=N_EIGS)
    reached, release = _held_in_eigensolve(solve)
    solve.start(bpy.context)
    assert reached.wait(60)
    obj.data.vertices[3].co.z += 0.05
    before = _snapshot(obj)
    release.set()
    assert _drive(solve) == {"CANCELLED"}
    _assert_unchanged(before, _snapshot(obj))
    assert any("ERROR" in level and "changed or removed" in text for level, text in reports)


def test_modal_run_without_a_child_process_computes_on_the_thread(sphere, monkeypatch):
    """Where no child process can start, the worker thread computes the basis itself."""
    obj, points, faces = sphere

    def refused(self):
        raise OSError("no processes here")

    monkeypatch.setattr(operators.ProcessRun, "start", refused)
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, report=_Reports(),
                                    source="POSITION_X", n_eigs=N_EIGS, as_curves=False)
    solve.start(bpy.context)
    assert _drive(solve) == {"FINISHED"}
    assert solve.child_failure == "no processes here" and solve.solver_pid is None
    _float32_close(bh.attribute(obj.data, "eigengrad_gradient"), _core_gradient(points, faces, points[:, 0]))


def test_an_error_in_the_child_process_is_reported_and_changes_nothing(sphere):
    obj, _, _ = sphere
    before = _snapshot(obj)
    reports = _Reports()
    solve = operators.Solve.prepare(operators.EIGENGRAD_OT_gradient, bpy.context, report=reports,
                                    source="POSITION_X", n_eigs=5000)
    solve.start(bpy.context)
    assert _drive(solve) == {"CANCELLED"}
    assert solve.solver_pid is not None  # it was the child's error
    assert any("ERROR" in level and "n_eigs" in text for level, text in reports)
    _assert_unchanged(before, _snapshot(obj))


def test_a_saved_file_reuses_its_stored_basis(sphere, tmp_path, monkeypatch):
    obj, points, faces = sphere
    assert bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS, as_curves=False) == {"FINISHED"}
    first = bh.attribute(obj.data, "eigengrad_gradient")
    path = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert operators._basis_caches == {}  # a loaded file starts with no bases in memory
    builds = []
    real_build = pipeline.build_basis
    monkeypatch.setattr(pipeline, "build_basis", lambda *a, **k: builds.append(a[2]) or real_build(*a, **k))
    obj = bpy.data.objects["sphere"]
    bpy.context.view_layer.objects.active = obj
    obj.data.attributes.remove(obj.data.attributes["eigengrad_gradient"])
    assert bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS, as_curves=False) == {"FINISHED"}
    assert builds == [] and obj.eigengrad.last_basis == "from file"
    # The same result up to round-off (the reloaded basis rebuilds its neighbourhoods).
    np.testing.assert_allclose(bh.attribute(obj.data, "eigengrad_gradient"), first, rtol=0, atol=1e-12)
    # The stored basis is the core's, exactly.
    key = convert.basis_key(points, faces, N_EIGS, "mesh")
    stored, reference = convert.stored_basis(obj.data, key), _core_basis(points, faces)
    np.testing.assert_array_equal(stored.eigenvectors, reference.eigenvectors)
    np.testing.assert_array_equal(stored.areas, reference.areas)
    np.testing.assert_array_equal(stored.faces, reference.faces)
    # Another N, or edited geometry, does not match it: a new eigensolve.
    bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS - 10, as_curves=False)
    assert builds == [N_EIGS - 10] and obj.eigengrad.last_basis == "computed"
    assert convert.stored_basis(obj.data, key) is None  # replaced by the newer basis
    # Without "Keep Basis in File" nothing is stored.
    bpy.context.scene.eigengrad.keep_basis_in_file = False
    obj.data.vertices[0].co.x += 0.01
    bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=N_EIGS - 10, as_curves=False)
    assert convert.stored_basis(obj.data, convert.basis_key(bh.positions(obj), faces, N_EIGS - 10, "mesh")) is None


def test_readme_long_runs_example(tmp_path, capsys):
    """blender_addon/README.md's script under "Long runs", as written: the reopened file's
    critical points come from the stored basis."""
    text = (REPO / "blender_addon" / "README.md").read_text(encoding="utf-8")
    section = text[text.index("### Long runs"):]
    block = section[section.index("```python") + len("```python"):]
    code = block[:block.index("```")]
    expected = code.strip().splitlines()[-1].lstrip("# ").strip()
    exec(compile(code, "README.md", "exec"), {})
    assert capsys.readouterr().out.strip().splitlines()[-1] == expected
    assert bpy.data.objects["Icosphere"].eigengrad.last_basis == "from file"


# -- packaging ---------------------------------------------------------------------------------

def test_registration_and_manifest():
    import tomllib

    manifest = tomllib.loads((REPO / "blender_addon" / "blender_manifest.toml").read_text())
    assert manifest["id"] == "eigengrad" and manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert manifest["version"] == eigengrad.__version__
    assert hasattr(bpy.types, "VIEW3D_PT_eigengrad")
    assert bpy.types.VIEW3D_PT_eigengrad.bl_category == "Eigengrad"
    for idname in ("gradient", "critical_points", "jacobi_set"):
        rna = getattr(bpy.ops.eigengrad, idname).get_rna_type()
        assert {"REGISTER", "UNDO"} <= set(getattr(operators, f"EIGENGRAD_OT_{idname}").bl_options)
        assert {"source", "n_eigs", "n_function", "n_embed", "k", "laplacian"} <= set(rna.properties.keys())


@pytest.mark.slow
def test_built_extension_installs_and_runs(tmp_path):
    """Build the linux-x64 archive as `make blender-extension` does, install it with Blender's
    own installer into a throw-away home in a fresh process, and run its operators there with
    eigengrad and scipy from the bundled wheels only."""
    if not sys.platform.startswith("linux"):
        pytest.skip("the archive under test is the linux-x64 one")
    build = subprocess.run(
        [sys.executable, str(REPO / "blender_addon" / "build_extension.py"), "--platforms", "linux-x64",
         "--output-dir", str(tmp_path / "dist"), "--work-dir", str(tmp_path / "work")],
        capture_output=True, text=True, timeout=600)
    if build.returncode != 0 and "scipy" in build.stderr and not (REPO / "build" / "blender_wheels").exists():
        pytest.skip(f"scipy's wheel could not be downloaded: {build.stderr[-300:]}")
    assert build.returncode == 0, build.stderr[-2000:]
    archive = tmp_path / "dist" / f"eigengrad-{eigengrad.__version__}-linux_x64.zip"
    assert archive.is_file()
    import zipfile

    names = zipfile.ZipFile(archive).namelist()
    assert "blender_manifest.toml" in names and "operators.py" in names
    assert any(n.startswith("wheels/eigengrad-") for n in names)
    assert any(n.startswith("wheels/scipy-") and "manylinux" in n for n in names)
    assert not any("numpy" in n for n in names) and "build_extension.py" not in names

    home = tmp_path / "home"
    env = {k: v for k, v in os.environ.items() if not k.startswith("BLENDER_")}
    run = subprocess.run([sys.executable, str(REPO / "tests" / "blender_helpers.py"), str(archive), str(home)],
                         capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["install"] == ["FINISHED"]
    assert "bl_ext.user_default.eigengrad" in report["addons"]
    assert report["eigengrad_file"].startswith(str(home))
    assert report["scipy_file"].startswith(str(home))
    assert report["gradient"] == report["critical"] == report["jacobi"] == ["FINISHED"]
    assert report["gradient_max_difference"] < 1e-6
    assert report["critical_counts"] == [4, 6, 4]
    assert report["jacobi_points"] > 0
    assert {"sphere_gradient", "sphere_critical", "sphere_jacobi"} <= set(report["objects"])
