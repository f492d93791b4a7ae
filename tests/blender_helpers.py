"""Helpers for the Blender tests: objects from arrays, arrays from objects, and (run as a
script) the check that the built extension installs and runs in a throw-away Blender home.

    python tests/blender_helpers.py EXTENSION_ZIP [HOME]

prints one JSON line with what the installed extension did. eigengrad and scipy may then come
only from the extension's own site-packages (the wheels it bundles), not from the environment
that runs the script.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile

import numpy as np

BLENDER_USER_DIRS = ("BLENDER_USER_RESOURCES", "BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS",
                     "BLENDER_USER_EXTENSIONS", "BLENDER_USER_DATAFILES")


def mesh_object(name, vertices, faces=()):
    """A mesh object linked to the scene and made active: vertices (n, 3), faces (m, 3)."""
    import bpy

    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices).tolist(), [], np.asarray(faces, dtype=int).tolist())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def positions(obj):
    """The object's vertex positions as Blender stores them (float32), as float64 (n, 3)."""
    buf = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def attribute(data, name):
    """A POINT/FACE attribute's values: (n,) or (n, 3)."""
    attr = data.attributes[name]
    if attr.data_type == "FLOAT_VECTOR":
        buf = np.empty(len(attr.data) * 3, dtype=np.float32)
        attr.data.foreach_get("vector", buf)
        return buf.reshape(-1, 3).astype(np.float64)
    dtype = {"FLOAT": np.float32, "INT": np.int32, "BOOLEAN": bool}[attr.data_type]
    buf = np.empty(len(attr.data), dtype=dtype)
    attr.data.foreach_get("value", buf)
    return buf


def set_attribute(obj, name, data_type, values, domain="POINT"):
    attr = obj.data.attributes.new(name, data_type, domain)
    attr.data.foreach_set("value", np.asarray(values, dtype=np.float32 if data_type == "FLOAT" else np.int32))
    return attr


def curve_positions(obj):
    """(points (p, 3) float64, sizes (c,)) of a Curves object."""
    curves = obj.data
    buf = np.empty(len(curves.points) * 3, dtype=np.float32)
    curves.position_data.foreach_get("vector", buf)
    sizes = np.array([c.points_length for c in curves.curves], dtype=int)
    return buf.reshape(-1, 3).astype(np.float64), sizes


class _OnlyFrom:
    """A meta-path finder that lets the named top-level packages be imported from one folder
    only, so that an installed extension cannot silently use the test environment's copies."""

    def __init__(self, names, folder):
        self.names, self.folder = set(names), folder

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in self.names:
            return None
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec(fullname, [self.folder])
        if spec is None:
            raise ImportError(f"{fullname} is not in {self.folder}")
        return spec


def _install_and_run(zip_path: str, home: str | None = None) -> dict:
    """Install the extension into a throw-away Blender home (``home``, default a new temporary
    folder) and run its three operators on an icosphere."""
    home = home or tempfile.mkdtemp(prefix="eigengrad-blender-home-")
    os.environ["HOME"] = home
    for key in BLENDER_USER_DIRS:
        os.environ[key] = os.path.join(home, key.lower())
    site = os.path.join(os.environ["BLENDER_USER_EXTENSIONS"], ".local", "lib",
                        f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
    sys.meta_path.insert(0, _OnlyFrom({"eigengrad", "scipy"}, site))

    import bpy

    report = {"home": home}
    report["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True))
    report["addons"] = sorted(bpy.context.preferences.addons.keys())

    import scipy

    import eigengrad

    report["eigengrad_file"] = eigengrad.__file__
    report["scipy_file"] = scipy.__file__
    report["scipy_version"] = scipy.__version__
    from eigengrad import pipeline, shapes

    vertices, faces = shapes.icosphere(3)
    obj = mesh_object("sphere", vertices, faces)
    points = positions(obj)
    report["gradient"] = sorted(bpy.ops.eigengrad.gradient(source="POSITION_Z", n_eigs=40))
    basis = pipeline.build_basis(points, faces, 40)
    expected = eigengrad.eigen_gradient(basis, points[:, 2])
    report["gradient_max_difference"] = float(np.abs(attribute(obj.data, "eigengrad_gradient") - expected).max())
    set_attribute(obj, "xyz_product", "FLOAT", points[:, 0] * points[:, 1] * points[:, 2])
    report["critical"] = sorted(bpy.ops.eigengrad.critical_points(source="xyz_product", n_eigs=40))
    labels = attribute(obj.data, "eigengrad_critical")
    report["critical_counts"] = [int(np.count_nonzero(labels == code)) for code in (1, 2, 3)]
    report["jacobi"] = sorted(bpy.ops.eigengrad.jacobi_set(source="POSITION_X", second_source="POSITION_Y",
                                                           n_eigs=40))
    report["jacobi_points"] = int(attribute(obj.data, "eigengrad_jacobi").sum())
    report["objects"] = sorted(bpy.data.objects.keys())
    return report


if __name__ == "__main__":
    print(json.dumps(_install_and_run(os.path.abspath(sys.argv[1]), *sys.argv[2:3])))
