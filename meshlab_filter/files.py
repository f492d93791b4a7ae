"""Loading and saving meshes with eigengrad's results through PyMeshLab.

:func:`save_mesh` writes the current mesh with its vertex quality, selection, colour and, for
PLY, the eigengrad custom attributes, so that MeshLab shows them; the file appears only once
it is complete. :func:`load_mesh` reads any format PyMeshLab reads and, for PLY, attaches the
custom per-vertex properties again, which PyMeshLab's own reader leaves out.
"""

from __future__ import annotations

import os

import numpy as np

from .. import meshio
from ..fileio import atomic_output
from . import filters, plyio

__all__ = ["load_mesh", "save_mesh", "sample_mesh_path", "EIGENGRAD_SCALAR_ATTRIBUTES", "EIGENGRAD_POINT_ATTRIBUTES"]

EIGENGRAD_SCALAR_ATTRIBUTES = (*filters.GRADIENT_COMPONENT_ATTRIBUTES, filters.MAGNITUDE_ATTRIBUTE,
                               filters.CRITICAL_ATTRIBUTE, filters.JACOBI_ATTRIBUTE, filters.KAPPA_ATTRIBUTE)
EIGENGRAD_POINT_ATTRIBUTES = (filters.GRADIENT_ATTRIBUTE,)
# The formats eigengrad's own file layer reads (PCD is not one PyMeshLab reads).
_CORE_FORMATS = tuple(ext for ext in meshio.READ_FORMATS if ext != "pcd")


def load_mesh(ms, path, attributes: bool = True) -> dict:
    """Load ``path`` as a new current mesh of ``ms``.

    Files in a format eigengrad reads itself (PLY, OBJ, OFF, STL, XYZ, PTS) are first read by
    :func:`eigengrad.meshio.read_geometry`, so they are refused with the same messages as by
    the ``eigengrad`` command (NaN vertices, a two-column XYZ, an empty file, ...), and a file
    PyMeshLab would read otherwise (a header line taken as a point) gets eigengrad's reading.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    path : a mesh or point cloud in any format PyMeshLab reads (PLY, OBJ, OFF, STL, XYZ, ...).
    attributes : for PLY, attach every non-standard per-vertex property as a custom attribute
        (scalars as scalar attributes, 3-lists as point attributes).

    Returns
    -------
    dict with ``vertex_number``, ``face_number``, ``attributes`` (the names attached) and
    ``notes`` (what the reader did, e.g. a skipped header line).

    Raises
    ------
    ValueError when the file is missing, holds no points, or cannot be read.
    """
    pymeshlab = filters._pymeshlab()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"input {path!r} does not exist or is not a file")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    geometry = None
    if ext in _CORE_FORMATS:
        geometry = meshio.read_geometry(path)
    elif os.path.getsize(path) == 0:
        raise ValueError(f"cannot read {path!r}: the file is empty")
    try:
        ms.load_new_mesh(path)
    except pymeshlab.PyMeshLabException as exc:
        raise ValueError(f"cannot read {path!r}: {_one_line(exc)}") from None
    mesh = ms.current_mesh()
    if geometry is not None and mesh.vertex_number() != geometry.n_points:
        _replace_with(ms, geometry)
        mesh = ms.current_mesh()
    if mesh.vertex_number() == 0:
        ms.delete_current_mesh()
        raise ValueError(f"cannot read {path!r}: PyMeshLab found no points in it (format {ext!r}; "
                         f"eigengrad reads {', '.join(_CORE_FORMATS)} itself)")
    attached = []
    if attributes and ext == "ply":
        properties = plyio.read_vertex_properties(path)
        for name, values in properties.items():
            if name in plyio.STANDARD_VERTEX_PROPERTIES or len(values) != mesh.vertex_number():
                continue
            if values.ndim == 1:
                filters.set_vertex_scalar_attribute(ms, name, values)
            elif values.shape[1] == 3:
                filters.set_vertex_point_attribute(ms, name, values)
            else:
                continue
            attached.append(name)
    return {"vertex_number": int(mesh.vertex_number()), "face_number": int(mesh.face_number()),
            "attributes": attached, "notes": list(geometry.notes) if geometry is not None else []}


def _replace_with(ms, geometry) -> None:
    """Put eigengrad's reading of a file in place of PyMeshLab's (current) one."""
    pymeshlab = filters._pymeshlab()
    kwargs = {"vertex_matrix": geometry.points}
    if geometry.faces is not None:
        kwargs["face_matrix"] = geometry.faces.astype(np.int32)
    if "quality" in geometry.scalars:
        kwargs["v_scalar_array"] = geometry.scalars["quality"]
    ms.delete_current_mesh()
    ms.add_mesh(pymeshlab.Mesh(**kwargs), mesh_name=os.path.basename(geometry.path), set_as_current=True)
    for name, values in geometry.scalars.items():
        if name != "quality" and name.isidentifier():
            filters.set_vertex_scalar_attribute(ms, name, values)


def _one_line(exc) -> str:
    detail = " ".join(str(exc).split())
    # PyMeshLab repeats the file name before the cause; keep the cause.
    return detail.split("Error details:")[-1].strip() or detail


def save_mesh(ms, path, binary: bool = True, scalar_attributes=None, point_attributes=None) -> dict:
    """Write the current mesh of ``ms`` to ``path`` in the format of its extension.

    Vertex quality, colour and the selection (PLY vertex flags) are saved when present; a PLY
    also gets the custom attributes: by default every eigengrad one the mesh has
    (``eigengrad_gradient``, ``eigengrad_magnitude``, ``eigengrad_critical``, ...). Other
    formats cannot hold custom attributes.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    path : destination; its folder must exist. Written to a temporary file first and renamed,
        so a failure never leaves a partial file.
    binary : binary PLY (else ASCII); PLY only.
    scalar_attributes, point_attributes : names of custom attributes to save instead of the
        eigengrad ones (PLY only).

    Returns
    -------
    dict with ``path``, ``format`` (the extension, lower case) and ``attributes`` (the custom
    attributes saved).

    Raises
    ------
    ValueError when the folder is missing or unwritable, the format unknown, a named attribute
    missing, or PyMeshLab fails to write.
    """
    pymeshlab = filters._pymeshlab()
    mesh = filters._current_mesh(ms)
    path = os.fspath(path)
    fmt = os.path.splitext(path)[1].lower().lstrip(".")
    if not fmt:
        raise ValueError(f"output {path!r} has no extension to choose a format from (e.g. .ply)")
    options = {}
    saved = []
    if fmt == "ply":
        options["binary"] = bool(binary)
        options["save_vertex_quality"] = mesh.has_vertex_scalar()
        options["save_vertex_color"] = mesh.has_vertex_color()
        options["save_vertex_flag"] = True
        for names, exists, prefix, defaults in (
                (scalar_attributes, filters._has_scalar_attribute, "__ca_vs__", EIGENGRAD_SCALAR_ATTRIBUTES),
                (point_attributes, filters._has_point_attribute, "__ca_vp__", EIGENGRAD_POINT_ATTRIBUTES)):
            explicit = names is not None
            for name in (defaults if names is None else names):
                if exists(mesh, name):
                    options[prefix + name.lower()] = True
                    saved.append(name)
                elif explicit:
                    raise ValueError(f"cannot save attribute {name!r}: the mesh has no such custom attribute")
    elif scalar_attributes or point_attributes:
        raise ValueError(f"custom attributes can be saved in PLY only, not in {fmt.upper()} ({path!r})")
    with atomic_output(path) as tmp:
        try:
            ms.save_current_mesh(tmp, **options)
        except pymeshlab.PyMeshLabException as exc:
            raise ValueError(f"cannot write {path!r}: {_one_line(exc)}") from None
        if not os.path.getsize(tmp):
            raise ValueError(f"cannot write {path!r}: PyMeshLab wrote nothing")
    return {"path": path, "format": fmt, "attributes": saved}


def sample_mesh_path(name: str) -> str:
    """Path of one of the real meshes that ship with PyMeshLab (``pymeshlab/tests/sample_meshes``):
    e.g. ``"bunny.obj"``, ``"cow.obj"``, ``"bone.ply"``, ``"airplane.obj"``,
    ``"rangemaps/face000.ply"``.

    Raises
    ------
    ValueError when the installed PyMeshLab has no such file (the message lists those it has).
    """
    pymeshlab = filters._pymeshlab()
    folder = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")
    path = os.path.join(folder, name)
    if not os.path.isfile(path):
        found = sorted(os.listdir(folder)) if os.path.isdir(folder) else []
        raise ValueError(f"PyMeshLab ships no sample mesh {name!r} in {folder!r} (found: {', '.join(found) or 'none'})")
    return path
