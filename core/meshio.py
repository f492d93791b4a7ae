"""Reading point clouds and meshes, and writing results as PLY vertex properties.

Files are read and written by well-kept libraries, imported only when needed:

- PyMeshLab reads PLY, OBJ, OFF, STL, XYZ and PTS (triangulating polygons and, for STL,
  merging the copies of each vertex), and writes PLY with custom per-vertex properties.
- Open3D reads PCD, and the extra per-vertex properties of PLY and PCD files (PyMeshLab keeps
  only the ``quality`` one). Without PyMeshLab, Open3D reads PLY, XYZ, PTS and PCD and writes
  point clouds; OBJ, OFF and STL then need PyMeshLab (Open3D reorders or duplicates their
  vertices, or rejects MeshLab's OFF variants).

Results go into the PLY as double properties named in :data:`RESULT_PROPERTIES`; the command's
main result is also written as the vertex ``quality``, the one scalar MeshLab shows (Render >
Color > Per Vertex Quality), while Open3D and Blender's PLY importer read every property.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import validation
from .fileio import atomic_output
from .pipeline import COORDINATE_NAMES, coordinate_source

__all__ = [
    "Geometry",
    "read_geometry",
    "source_function",
    "write_ply",
    "READ_FORMATS",
    "RESULT_PROPERTIES",
]

#: File extensions :func:`read_geometry` understands.
READ_FORMATS = ("ply", "obj", "off", "stl", "xyz", "pts", "pcd")
_MESHLAB_FORMATS = ("ply", "obj", "off", "stl", "xyz", "pts")
_OPEN3D_FORMATS = ("ply", "xyz", "pts", "pcd")
#: Per-vertex properties written by the command line and the front ends.
RESULT_PROPERTIES = (
    "eigengrad_gradient_x",
    "eigengrad_gradient_y",
    "eigengrad_gradient_z",
    "eigengrad_magnitude",
    "eigengrad_critical",
    "eigengrad_jacobi",
    "eigengrad_kappa",
)
# Open3D maps these PLY/PCD properties onto its own attributes; they are not functions.
_OPEN3D_STANDARD = {"positions", "normals", "colors"}


@dataclass
class Geometry:
    """A point cloud or a triangle mesh read from a file.

    Attributes
    ----------
    points : (n, 3) float64 positions.
    faces : (m, 3) int64 triangles, or None for a point cloud.
    scalars : per-vertex functions found in the file, name -> (n,) float64 (PLY and PCD
        properties, and the vertex ``quality``).
    path : the file it was read from.
    notes : why some of the file's properties could not be read, for error messages.
    """

    points: np.ndarray
    faces: np.ndarray | None = None
    scalars: dict[str, np.ndarray] = field(default_factory=dict)
    path: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def is_mesh(self) -> bool:
        return self.faces is not None and self.faces.shape[0] > 0


def _extension(path: str) -> str:
    return os.path.splitext(path)[1].lower().lstrip(".")


def _import_pymeshlab():
    try:
        import pymeshlab
    except ImportError:
        return None
    return pymeshlab


def _import_open3d():
    try:
        import open3d
    except ImportError:
        return None
    return open3d


def read_geometry(path) -> Geometry:
    """Read a point cloud or a mesh in PLY, OBJ, OFF, STL, XYZ/PTS or PCD.

    Parameters
    ----------
    path : file name; the format follows its extension (any case).

    Returns
    -------
    Geometry with points (n, 3), faces (m, 3) or None, and the per-vertex scalars of the file.

    Raises
    ------
    ValueError
        The file is missing, empty, corrupt or of an unknown format.
    ImportError
        Neither PyMeshLab nor Open3D (as the format needs) is installed.
    """
    path = os.fspath(path)
    ext = _extension(path)
    if ext not in READ_FORMATS:
        raise ValueError(f"cannot read {path!r}: unknown format {ext!r}; "
                         f"supported: {', '.join(READ_FORMATS)}")
    if not os.path.isfile(path):
        raise ValueError(f"input file not found: {path!r}")
    if os.path.getsize(path) == 0:
        raise ValueError(f"cannot read {path!r}: the file is empty")
    pymeshlab = _import_pymeshlab() if ext in _MESHLAB_FORMATS else None
    open3d = _import_open3d()
    if pymeshlab is not None:
        geometry = _read_pymeshlab(pymeshlab, path)
        if ext in ("ply",) and open3d is not None:
            _add_open3d_scalars(open3d, path, geometry)
    elif open3d is not None and ext in _OPEN3D_FORMATS:
        geometry = _read_open3d(open3d, path, ext)
    else:
        needed = {"pcd": "Open3D (pip install open3d)",
                  "obj": "PyMeshLab (pip install pymeshlab)", "off": "PyMeshLab (pip install pymeshlab)",
                  "stl": "PyMeshLab (pip install pymeshlab)"}.get(ext, "PyMeshLab (pip install pymeshlab) or Open3D")
        raise ImportError(f"reading .{ext} files needs {needed}")
    if geometry.n_points == 0:
        raise ValueError(f"cannot read {path!r}: it holds no points")
    return geometry


def _read_pymeshlab(pymeshlab, path: str) -> Geometry:
    ms = pymeshlab.MeshSet()
    try:
        ms.load_new_mesh(path)
    except pymeshlab.PyMeshLabException as exc:
        detail = " ".join(str(exc).split())
        # PyMeshLab repeats the file name before the cause; keep the cause.
        detail = detail.split("Error details:")[-1].strip() or detail
        raise ValueError(f"cannot read {path!r}: {detail}") from None
    mesh = ms.current_mesh()
    points = np.ascontiguousarray(mesh.vertex_matrix(), dtype=np.float64)
    faces = None
    if mesh.face_number() > 0:
        faces = np.ascontiguousarray(mesh.face_matrix(), dtype=np.int64)
    scalars = {}
    if mesh.has_vertex_scalar():
        scalars["quality"] = np.asarray(mesh.vertex_scalar_array(), dtype=np.float64).copy()
    return Geometry(points, faces, scalars, path)


def _open3d_scalars(point_attributes, n: int) -> dict[str, np.ndarray]:
    scalars = {}
    for name in list(point_attributes):
        if name in _OPEN3D_STANDARD:
            continue
        values = np.asarray(point_attributes[name].numpy(), dtype=np.float64)
        if values.shape[0] != n:
            continue
        values = values.reshape(n, -1)
        if values.shape[1] == 1:
            scalars[name] = values[:, 0].copy()
        else:
            for column in range(values.shape[1]):
                scalars[f"{name}_{column}"] = values[:, column].copy()
    return scalars


def _quiet(open3d):
    """Open3D reports read failures on stdout; the caller reports them as errors instead."""
    return open3d.utility.VerbosityContextManager(open3d.utility.VerbosityLevel.Error)


def _read_open3d_points(open3d, path: str):
    with _quiet(open3d):
        cloud = open3d.t.io.read_point_cloud(path)
    if "positions" not in cloud.point:
        return np.zeros((0, 3)), {}
    points = np.asarray(cloud.point["positions"].numpy(), dtype=np.float64)
    return points, _open3d_scalars(cloud.point, points.shape[0])


def _add_open3d_scalars(open3d, path: str, geometry: Geometry) -> None:
    """Add the PLY vertex properties that PyMeshLab does not keep, read by Open3D.

    They are used only when Open3D reads the same vertices; otherwise the geometry keeps
    PyMeshLab's reading and a note says why the other properties are missing."""
    points, scalars = _read_open3d_points(open3d, path)
    if points.shape != geometry.points.shape:
        geometry.notes.append(f"Open3D read {points.shape[0]} vertices where PyMeshLab read "
                              f"{geometry.n_points}, so only 'quality' was taken from the file")
        return
    extent = float(np.ptp(geometry.points, axis=0).max())
    # Open3D may keep float32 coordinates as they are; PyMeshLab widens them.
    if np.abs(points - geometry.points).max(initial=0.0) > 1e-6 * max(extent, 1e-300):
        geometry.notes.append("Open3D and PyMeshLab read different vertex positions, so only "
                              "'quality' was taken from the file")
        return
    for name, values in scalars.items():
        geometry.scalars.setdefault(name, values)


def _read_open3d(open3d, path: str, ext: str) -> Geometry:
    faces = None
    if ext == "ply":
        with _quiet(open3d):
            mesh = open3d.io.read_triangle_mesh(path)
        if len(mesh.triangles) > 0:
            faces = np.asarray(mesh.triangles, dtype=np.int64)
    points, scalars = _read_open3d_points(open3d, path)
    if points.shape[0] == 0:
        raise ValueError(f"cannot read {path!r}: no points found (is the file corrupt?)")
    return Geometry(np.ascontiguousarray(points), faces, scalars, path)


def source_function(geometry: Geometry, name: str) -> np.ndarray:
    """The function named ``name``: a coordinate (``x``, ``y``, ``z``, any case) or one of the
    file's per-vertex scalars (exact name first, then ignoring case).

    Returns
    -------
    (n,) float64 values at the points.
    """
    name = str(name)
    values = coordinate_source(geometry.points, name)
    if values is not None:
        return values
    if name in geometry.scalars:
        return geometry.scalars[name].copy()
    matches = [key for key in geometry.scalars if key.lower() == name.lower()]
    if len(matches) == 1:
        return geometry.scalars[matches[0]].copy()
    coordinates = ", ".join(k for k in COORDINATE_NAMES if len(k) == 1)
    found = ", ".join(sorted(geometry.scalars)) or "none"
    notes = "".join(f"; {note}" for note in geometry.notes)
    if _import_open3d() is None and _extension(geometry.path) == "ply":
        notes += "; PLY properties other than quality need Open3D (pip install open3d)"
    raise ValueError(f"unknown source {name!r} for {geometry.path or 'the input'}: choose a coordinate "
                     f"({coordinates}) or a per-vertex scalar of the file (found: {found}){notes}")


def write_ply(path, points, faces=None, properties=None, quality: str | None = None) -> None:
    """Write points (and triangles) to PLY with extra per-vertex double properties, atomically.

    Parameters
    ----------
    path : destination, ending in ``.ply``; written only when everything succeeded.
    points : (n, 3) positions.
    faces : (m, 3) triangles or None for a point cloud.
    properties : name -> (n,) values, written as ``property double name``.
    quality : name of one of ``properties`` to write also as the vertex ``quality``.

    The file is binary little-endian, so every double reads back exactly (PyMeshLab's ASCII PLY
    keeps custom properties to six digits only).
    """
    path = os.fspath(path)
    if _extension(path) != "ply":
        raise ValueError(f"output must be a .ply file, got {path!r}")
    p = validation.check_points(points, min_points=1)
    f = None if faces is None or np.asarray(faces).size == 0 else validation.check_faces(faces, p.shape[0])
    props: dict[str, np.ndarray] = {}
    for name, values in (properties or {}).items():
        if not str(name).isidentifier():
            raise ValueError(f"property names must be identifiers, got {name!r}")
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (p.shape[0],):
            raise ValueError(f"property {name!r} must have shape ({p.shape[0]},), got {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError(f"property {name!r} contains NaN or Inf")
        props[str(name)] = np.ascontiguousarray(v)
    if quality is not None and quality not in props:
        raise ValueError(f"quality must name one of the properties {sorted(props)}, got {quality!r}")
    pymeshlab = _import_pymeshlab()
    with atomic_output(path) as tmp:
        if pymeshlab is not None:
            _write_pymeshlab(pymeshlab, tmp, p, f, props, quality)
        else:
            open3d = _import_open3d()
            if open3d is None or f is not None:
                raise ImportError("writing PLY results needs PyMeshLab (pip install pymeshlab)"
                                  + ("" if f is not None else " or Open3D"))
            _write_open3d(open3d, tmp, p, props, quality)


def _write_pymeshlab(pymeshlab, path, points, faces, props, quality) -> None:
    ms = pymeshlab.MeshSet()
    kwargs = {"vertex_matrix": points}
    if faces is not None:
        kwargs["face_matrix"] = faces.astype(np.int32)
    if quality is not None:
        kwargs["v_scalar_array"] = props[quality]
    ms.add_mesh(pymeshlab.Mesh(**kwargs))
    # Attributes go on the MeshSet's own copy: PyMeshLab does not carry them through add_mesh.
    mesh = ms.current_mesh()
    save_flags = {}
    for name, values in props.items():
        mesh.add_vertex_custom_scalar_attribute(values, name)
        save_flags[f"__ca_vs__{name}"] = True
    try:
        ms.save_current_mesh(path, binary=True, save_vertex_color=False,
                             save_vertex_quality=quality is not None, save_vertex_normal=False,
                             save_face_color=False, save_face_quality=False, **save_flags)
    except pymeshlab.PyMeshLabException as exc:
        raise ValueError(f"cannot write {path!r}: {' '.join(str(exc).split())}") from None


def _write_open3d(open3d, path, points, props, quality) -> None:
    cloud = open3d.t.geometry.PointCloud(open3d.core.Tensor(points))
    for name, values in props.items():
        cloud.point[name] = open3d.core.Tensor(values.reshape(-1, 1))
    if quality is not None:
        cloud.point["quality"] = open3d.core.Tensor(props[quality].reshape(-1, 1))
    if not open3d.t.io.write_point_cloud(path, cloud, write_ascii=False):
        raise ValueError(f"cannot write {path!r}: Open3D failed to write it")
