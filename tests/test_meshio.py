"""Reading inputs and writing PLY results (eigengrad.meshio), checked with PyMeshLab, Open3D and
Blender's own readers."""

import importlib.util
import os

import numpy as np
import pytest

from eigengrad import meshio, shapes

pymeshlab = pytest.importorskip("pymeshlab")
o3d = pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def sphere():
    return shapes.icosphere(2)  # 162 vertices, 320 triangles


def _save_pymeshlab(path, vertices, faces=None, quality=None):
    ms = pymeshlab.MeshSet()
    kwargs = {"vertex_matrix": vertices}
    if faces is not None:
        kwargs["face_matrix"] = faces.astype(np.int32)
    if quality is not None:
        kwargs["v_scalar_array"] = quality
    ms.add_mesh(pymeshlab.Mesh(**kwargs))
    ms.save_current_mesh(str(path), **({"save_vertex_quality": True} if quality is not None else {}))


def _same_point_set(a, b, tol):
    from scipy.spatial import cKDTree

    d, _ = cKDTree(b).query(a)
    return a.shape == b.shape and d.max() <= tol


# -- reading ---------------------------------------------------------------------------------

@pytest.mark.parametrize("ext", ["ply", "obj", "off"])
def test_reads_meshes_in_order(tmp_path, sphere, ext):
    v, f = sphere
    path = tmp_path / f"sphere.{ext}"
    _save_pymeshlab(path, v, f)
    g = meshio.read_geometry(path)
    assert g.is_mesh
    np.testing.assert_allclose(g.points, v, atol=1e-9)
    np.testing.assert_array_equal(g.faces, f)


def test_reads_stl_with_merged_vertices(tmp_path, sphere):
    # STL stores each triangle's corners separately; the reader must give back one vertex each.
    v, f = sphere
    path = tmp_path / "sphere.stl"
    _save_pymeshlab(path, v, f)
    g = meshio.read_geometry(path)
    assert g.points.shape == v.shape and g.faces.shape == f.shape
    assert _same_point_set(g.points, v, 1e-6)  # STL is single precision
    # Same triangles, as sets of positions.
    key = lambda pts, tri: sorted(tuple(np.round(np.sort(pts[t], axis=0).ravel(), 5)) for t in tri)  # noqa: E731
    assert key(g.points, g.faces) == key(v, f)


@pytest.mark.parametrize("ext", ["xyz", "pts", "pcd"])
def test_reads_point_clouds(tmp_path, sphere, ext):
    v, _ = sphere
    path = str(tmp_path / f"points.{ext}")
    assert o3d.io.write_point_cloud(path, o3d.geometry.PointCloud(o3d.utility.Vector3dVector(v)))
    g = meshio.read_geometry(path)
    assert not g.is_mesh and g.faces is None
    np.testing.assert_allclose(g.points, v, atol=1e-6)


def test_reads_ply_vertex_properties_and_quality(tmp_path, sphere):
    v, _ = sphere
    temperature = np.sin(3 * v[:, 0]) + v[:, 1]
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(v))
    cloud.point["Temperature"] = o3d.core.Tensor(temperature.reshape(-1, 1))
    cloud.point["quality"] = o3d.core.Tensor(v[:, 2].reshape(-1, 1).copy())
    path = str(tmp_path / "props.ply")
    assert o3d.t.io.write_point_cloud(path, cloud)
    g = meshio.read_geometry(path)
    np.testing.assert_allclose(g.scalars["Temperature"], temperature)
    np.testing.assert_allclose(g.scalars["quality"], v[:, 2])
    # By exact name, ignoring case, or a coordinate.
    np.testing.assert_allclose(meshio.source_function(g, "Temperature"), temperature)
    np.testing.assert_allclose(meshio.source_function(g, "temperature"), temperature)
    np.testing.assert_allclose(meshio.source_function(g, "Y"), g.points[:, 1])
    np.testing.assert_allclose(meshio.source_function(g, "position_x"), g.points[:, 0])


def test_reads_quality_of_a_mesh(tmp_path, sphere):
    v, f = sphere
    path = tmp_path / "quality.ply"
    _save_pymeshlab(path, v, f, quality=v[:, 0] * v[:, 1])
    g = meshio.read_geometry(path)
    np.testing.assert_allclose(meshio.source_function(g, "quality"), v[:, 0] * v[:, 1])


def test_reads_pcd_fields(tmp_path, sphere):
    v, _ = sphere
    cloud = o3d.t.geometry.PointCloud(o3d.core.Tensor(v.astype(np.float32)))
    intensity = (v[:, 2] + 2.0).astype(np.float32)
    cloud.point["intensity"] = o3d.core.Tensor(intensity.reshape(-1, 1))
    path = str(tmp_path / "scan.pcd")
    assert o3d.t.io.write_point_cloud(path, cloud)
    g = meshio.read_geometry(path)
    np.testing.assert_allclose(meshio.source_function(g, "intensity"), intensity)


def test_unknown_source_names_the_choices(tmp_path, sphere):
    v, f = sphere
    path = tmp_path / "quality.ply"
    _save_pymeshlab(path, v, f, quality=v[:, 0])
    g = meshio.read_geometry(path)
    with pytest.raises(ValueError, match=r"unknown source 'pressure'.*quality"):
        meshio.source_function(g, "pressure")


def test_reads_pymeshlab_point_attributes_as_columns(tmp_path, sphere):
    """A custom point attribute saved by PyMeshLab (a 3-list per vertex) comes back as three
    scalars, and the reader keeps the file's vertex order and quality."""
    v, f = sphere
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32), v_scalar_array=v[:, 0]))
    ms.current_mesh().add_vertex_custom_point_attribute(2.0 * v, "eigengrad_gradient")
    path = str(tmp_path / "points.ply")
    ms.save_current_mesh(path, binary=True, save_vertex_quality=True, __ca_vp__eigengrad_gradient=True)
    g = meshio.read_geometry(path)
    np.testing.assert_allclose(g.points, v, atol=1e-6)
    for column in range(3):
        np.testing.assert_allclose(g.scalars[f"eigengrad_gradient_{column}"], 2.0 * v[:, column], atol=1e-6)
    np.testing.assert_allclose(g.scalars["quality"], v[:, 0], atol=1e-6)


def test_read_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        meshio.read_geometry(tmp_path / "missing.ply")
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        meshio.read_geometry(empty)
    corrupt = tmp_path / "corrupt.ply"
    corrupt.write_text("ply\nformat ascii 1.0\nelement vertex 10\nproperty float x\nend_header\n1 2\n")
    with pytest.raises(ValueError, match="cannot read"):
        meshio.read_geometry(corrupt)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x00\x01not a ply file at all" * 10)
    with pytest.raises(ValueError, match="cannot read"):
        meshio.read_geometry(garbage)
    other = tmp_path / "points.csv"
    other.write_text("1,2,3\n")
    with pytest.raises(ValueError, match=r"unknown format 'csv'"):
        meshio.read_geometry(other)


# -- writing ---------------------------------------------------------------------------------

def _properties(v):
    return {
        "eigengrad_gradient_x": v[:, 0] * 2.0,
        "eigengrad_gradient_y": -v[:, 1],
        "eigengrad_gradient_z": v[:, 2] ** 3,
        "eigengrad_magnitude": np.linalg.norm(v, axis=1) + v[:, 0],
        "eigengrad_critical": (np.arange(v.shape[0]) % 4).astype(float),
    }


@pytest.mark.parametrize("with_faces", [True, False])
def test_written_ply_reads_back_in_pymeshlab_and_open3d(tmp_path, sphere, with_faces):
    v, f = sphere
    props = _properties(v)
    path = str(tmp_path / "result.ply")
    meshio.write_ply(path, v, f if with_faces else None, props, quality="eigengrad_magnitude")
    same = np.testing.assert_array_equal  # binary doubles: exact
    with open(path, "rb") as fh:
        assert fh.read(40).startswith(b"ply\nformat binary_little_endian 1.0")
    # MeshLab / PyMeshLab: the geometry, and the main result as vertex quality.
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(path)
    m = ms.current_mesh()
    same(m.vertex_matrix(), v)
    if with_faces:
        np.testing.assert_array_equal(m.face_matrix(), f)
    else:
        assert m.face_number() == 0
    same(m.vertex_scalar_array(), props["eigengrad_magnitude"])
    # Open3D: every property, by name.
    cloud = o3d.t.io.read_point_cloud(path)
    for name, values in props.items():
        same(cloud.point[name].numpy().ravel(), values)
    if with_faces:
        mesh = o3d.io.read_triangle_mesh(path)
        np.testing.assert_array_equal(np.asarray(mesh.triangles), f)
    # And our reader: everything at once.
    g = meshio.read_geometry(path)
    for name, values in props.items():
        same(g.scalars[name], values)


@pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="bpy not installed")
def test_written_ply_reads_back_in_blender(tmp_path, sphere):
    import bpy

    v, f = sphere
    props = _properties(v)
    path = str(tmp_path / "result.ply")
    meshio.write_ply(path, v, f, props, quality="eigengrad_critical")
    before = set(bpy.data.objects)
    assert bpy.ops.wm.ply_import(filepath=path) == {"FINISHED"}
    created = [o for o in bpy.data.objects if o not in before]
    try:
        assert len(created) == 1
        mesh = created[0].data
        assert len(mesh.vertices) == v.shape[0] and len(mesh.polygons) == f.shape[0]
        for name, values in props.items():
            got = np.zeros(len(mesh.vertices), dtype=np.float32)
            mesh.attributes[name].data.foreach_get("value", got)
            np.testing.assert_allclose(got, values, rtol=1e-6, atol=1e-6)  # Blender keeps float32
    finally:
        for obj in created:
            data = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(data)


def test_write_errors_leave_nothing(tmp_path, sphere):
    v, f = sphere
    with pytest.raises(ValueError, match="does not exist"):
        meshio.write_ply(tmp_path / "no" / "such" / "out.ply", v, f, _properties(v))
    with pytest.raises(ValueError, match=r"\.ply"):
        meshio.write_ply(tmp_path / "out.obj", v, f, _properties(v))
    with pytest.raises(ValueError, match=r"shape \(162,\)"):
        meshio.write_ply(tmp_path / "out.ply", v, f, {"eigengrad_magnitude": np.zeros(5)})
    bad = _properties(v)
    bad["eigengrad_magnitude"][3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        meshio.write_ply(tmp_path / "out.ply", v, f, bad)
    with pytest.raises(ValueError, match="quality must name"):
        meshio.write_ply(tmp_path / "out.ply", v, f, _properties(v), quality="eigengrad_jacobi")
    assert os.listdir(tmp_path) == []


def test_failed_write_keeps_the_previous_file(tmp_path, sphere, monkeypatch):
    v, f = sphere
    path = tmp_path / "out.ply"
    meshio.write_ply(path, v, f, _properties(v))
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise ValueError("disk full")

    monkeypatch.setattr(meshio, "_write_plyfile", broken)
    with pytest.raises(ValueError, match="disk full"):
        meshio.write_ply(path, v, f, _properties(v))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["out.ply"]


# -- without PyMeshLab and Open3D: the core's own file layer ---------------------------------

@pytest.fixture
def without_hosts(monkeypatch):
    """As in a base install: importing pymeshlab or open3d fails."""
    import builtins

    real_import = builtins.__import__

    def refuse(name, *args, **kwargs):
        if name.split(".")[0] in ("pymeshlab", "open3d"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", refuse)


@pytest.mark.parametrize("ext", ["ply", "obj", "off"])
def test_meshes_read_without_host_libraries(tmp_path, sphere, ext, without_hosts):
    v, f = sphere
    path = tmp_path / f"sphere.{ext}"
    ms = pymeshlab.MeshSet()  # the module was imported before the hosts were hidden
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f.astype(np.int32), v_scalar_array=v[:, 1]))
    ms.save_current_mesh(str(path), **({"save_vertex_quality": True} if ext == "ply" else {}))
    g = meshio.read_geometry(path)
    np.testing.assert_allclose(g.points, v, atol=1e-6)
    np.testing.assert_array_equal(g.faces, f)
    if ext == "ply":
        np.testing.assert_allclose(meshio.source_function(g, "quality"), v[:, 1], atol=1e-6)


def test_pcd_needs_open3d(tmp_path, sphere, without_hosts):
    path = tmp_path / "scan.pcd"
    path.write_text("# .PCD v0.7\n")
    with pytest.raises(ImportError, match="Open3D"):
        meshio.read_geometry(path)


def test_results_written_without_host_libraries(tmp_path, sphere, without_hosts):
    v, f = sphere
    props = _properties(v)
    for faces, name in ((None, "cloud.ply"), (f, "mesh.ply")):
        meshio.write_ply(tmp_path / name, v, faces, props, quality="eigengrad_magnitude")
        g = meshio.read_geometry(tmp_path / name)
        np.testing.assert_array_equal(g.points, v)
        if faces is None:
            assert g.faces is None
        else:
            np.testing.assert_array_equal(g.faces, f)
        for key, values in props.items():
            np.testing.assert_array_equal(g.scalars[key], values)
        np.testing.assert_array_equal(g.scalars["quality"], props["eigengrad_magnitude"])
    assert sorted(os.listdir(tmp_path)) == ["cloud.ply", "mesh.ply"]


def test_pcd_with_nan_or_garbage_is_refused(tmp_path):
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 5\n"
              "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 5\nDATA ascii\n")
    nan = tmp_path / "nan.pcd"
    nan.write_text(header + "0 0 0\n1 0 0\nnan nan nan\n0 0 1\n0 1 1\n")
    with pytest.raises(ValueError, match=r"1 of its 5 vertices hold NaN or Inf at rows \[2\]"):
        meshio.read_geometry(nan)
    garbage = tmp_path / "garbage.pcd"
    garbage.write_text("garbage\n")
    with pytest.raises(ValueError, match="no points found"):
        meshio.read_geometry(garbage)
