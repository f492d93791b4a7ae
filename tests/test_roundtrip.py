"""One schema across the front ends: a file written by the command is read by the Open3D and
the MeshLab adapters with the same arrays, what the MeshLab adapter saves is read back by the
command and by Open3D, and every name comes from eigengrad.schema."""

import importlib.util

import numpy as np
import pytest

from eigengrad import cli, meshio, schema, shapes

pymeshlab = pytest.importorskip("pymeshlab")
o3d = pytest.importorskip("open3d")

from eigengrad import meshlab_filter as egm  # noqa: E402
from eigengrad import open3d_ext as eo3d  # noqa: E402

N_EIGS = "30"


@pytest.fixture(scope="module")
def command_output(tmp_path_factory):
    folder = tmp_path_factory.mktemp("roundtrip")
    v, f = shapes.icosphere(3)
    source = folder / "sphere.ply"
    meshio.write_ply(source, v, f, {"heat": np.sin(2 * v[:, 0]) + v[:, 2]})
    out = folder / "critical.ply"
    assert cli.main(["critical", str(source), "-o", str(out), "--source", "heat", "--n-eigs", N_EIGS, "-q"]) == 0
    return v, f, out, meshio.read_geometry(out)


def test_command_output_has_the_schema_layout(command_output):
    v, f, out, written = command_output
    np.testing.assert_array_equal(written.points, v)
    np.testing.assert_array_equal(written.faces, f)
    for name in (*schema.GRADIENT_PROPERTIES, schema.MAGNITUDE, schema.CRITICAL):
        assert written.scalars[name].shape == (v.shape[0],)
    np.testing.assert_array_equal(written.scalars[schema.QUALITY], written.scalars[schema.CRITICAL])
    assert set(np.unique(written.scalars[schema.CRITICAL])) <= {int(k) for k in schema.Kind}


def test_open3d_reads_the_command_output(command_output):
    v, f, out, written = command_output
    gradient = np.column_stack([written.scalars[name] for name in schema.GRADIENT_PROPERTIES])
    cloud = o3d.t.io.read_point_cloud(str(out))
    np.testing.assert_array_equal(eo3d.stored_gradient(cloud), gradient)
    for name in (schema.MAGNITUDE, schema.CRITICAL):
        np.testing.assert_array_equal(cloud.point[name].numpy().ravel(), written.scalars[name])
    np.testing.assert_array_equal(cloud.point["positions"].numpy(), v)


def test_meshlab_reads_the_command_output_and_its_save_reads_back(command_output, tmp_path):
    v, f, out, written = command_output
    ms = pymeshlab.MeshSet()
    loaded = egm.load_mesh(ms, out)
    assert set(schema.GRADIENT_PROPERTIES) | {schema.MAGNITUDE, schema.CRITICAL} <= set(loaded["attributes"])
    mesh = ms.current_mesh()
    np.testing.assert_array_equal(mesh.vertex_matrix(), v)
    np.testing.assert_array_equal(mesh.face_matrix(), f)
    for name in (*schema.GRADIENT_PROPERTIES, schema.MAGNITUDE, schema.CRITICAL):
        np.testing.assert_array_equal(egm.vertex_function(ms, name), written.scalars[name])
    np.testing.assert_array_equal(mesh.vertex_scalar_array(), written.scalars[schema.CRITICAL])
    # Saved again by the MeshLab adapter: the command's reader and Open3D see the same arrays.
    again = tmp_path / "meshlab.ply"
    egm.save_mesh(ms, again, scalar_attributes=[*schema.GRADIENT_PROPERTIES, schema.MAGNITUDE, schema.CRITICAL])
    back = meshio.read_geometry(again)
    np.testing.assert_array_equal(back.points, v)
    np.testing.assert_array_equal(back.faces, f)
    for name in (*schema.GRADIENT_PROPERTIES, schema.MAGNITUDE, schema.CRITICAL):
        np.testing.assert_array_equal(back.scalars[name], written.scalars[name])
    cloud = o3d.t.io.read_point_cloud(str(again))
    gradient = np.column_stack([written.scalars[name] for name in schema.GRADIENT_PROPERTIES])
    np.testing.assert_array_equal(eo3d.stored_gradient(cloud), gradient)


def test_the_command_reads_its_own_output_as_input(command_output, tmp_path):
    """The magnitude the command wrote is a source for the next command, value for value."""
    v, f, out, written = command_output
    again = tmp_path / "again.ply"
    assert cli.main(["gradient", str(out), "-o", str(again), "--source", schema.MAGNITUDE, "--n-eigs", N_EIGS,
                     "-q"]) == 0
    second = meshio.read_geometry(again)
    np.testing.assert_array_equal(second.points, v)
    np.testing.assert_array_equal(second.faces, f)
    assert np.isfinite(second.scalars[schema.MAGNITUDE]).all()


def test_the_adapters_take_their_names_and_colours_from_the_schema():
    assert egm.GRADIENT_COMPONENT_ATTRIBUTES == schema.GRADIENT_PROPERTIES
    assert (egm.MAGNITUDE_ATTRIBUTE, egm.CRITICAL_ATTRIBUTE, egm.JACOBI_ATTRIBUTE, egm.KAPPA_ATTRIBUTE) == (
        schema.MAGNITUDE, schema.CRITICAL, schema.JACOBI, schema.KAPPA)
    assert (eo3d.GRADIENT_ATTRIBUTE, eo3d.MAGNITUDE_ATTRIBUTE) == (schema.GRADIENT, schema.MAGNITUDE)
    assert eo3d.KIND_COLORS == {kind.label: rgb for kind, rgb in schema.KIND_COLOURS.items()}
    from eigengrad.figures import MARKERS

    assert {kind: colour for kind, (_, colour) in MARKERS.items()} == {
        kind.label: code for kind, code in schema.KIND_HEX.items()}


@pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="bpy not installed")
def test_blender_reads_the_command_output_and_its_export_reads_back(command_output, tmp_path):
    """Blender's PLY importer keeps the command's properties as POINT attributes (float32), and
    Blender's PLY export of them is read by the command with the same values."""
    import bpy

    v, f, out, written = command_output
    before = set(bpy.data.objects)
    assert bpy.ops.wm.ply_import(filepath=str(out)) == {"FINISHED"}
    created = [o for o in bpy.data.objects if o not in before]
    try:
        assert len(created) == 1
        mesh = created[0].data
        names = (*schema.GRADIENT_PROPERTIES, schema.MAGNITUDE, schema.CRITICAL)
        for name in names:
            got = np.zeros(len(mesh.vertices), dtype=np.float32)
            mesh.attributes[name].data.foreach_get("value", got)
            np.testing.assert_array_equal(got, written.scalars[name].astype(np.float32))
        exported = tmp_path / "blender.ply"
        bpy.ops.object.select_all(action="DESELECT")
        created[0].select_set(True)
        assert bpy.ops.wm.ply_export(filepath=str(exported), export_selected_objects=True, export_attributes=True,
                                     export_normals=False, export_colors="NONE", export_uv=False,
                                     forward_axis="Y", up_axis="Z") == {"FINISHED"}
        back = meshio.read_geometry(exported)
        np.testing.assert_array_equal(back.points, v.astype(np.float32))
        assert back.faces.shape == f.shape
        for name in names:
            np.testing.assert_array_equal(back.scalars[name], written.scalars[name].astype(np.float32))
    finally:
        for obj in created:
            data = obj.data
            bpy.data.objects.remove(obj)
            bpy.data.meshes.remove(data)
