"""Loading and saving meshes with eigengrad's results through PyMeshLab.

:func:`save_mesh` writes the current mesh with its vertex quality, selection, colour and, for
PLY, the eigengrad custom attributes, so that MeshLab shows them; the file appears only once
it is complete. :func:`load_mesh` reads any format PyMeshLab reads and, for PLY, attaches the
custom per-vertex properties again, which PyMeshLab's own reader leaves out.
"""

from __future__ import annotations

import os

from ..fileio import atomic_output
from . import filters, plyio

__all__ = ["load_mesh", "save_mesh", "sample_mesh_path", "EIGENGRAD_SCALAR_ATTRIBUTES", "EIGENGRAD_POINT_ATTRIBUTES"]

EIGENGRAD_SCALAR_ATTRIBUTES = (*filters.GRADIENT_COMPONENT_ATTRIBUTES, filters.MAGNITUDE_ATTRIBUTE,
                               filters.CRITICAL_ATTRIBUTE, filters.JACOBI_ATTRIBUTE, filters.KAPPA_ATTRIBUTE)
EIGENGRAD_POINT_ATTRIBUTES = (filters.GRADIENT_ATTRIBUTE,)


def load_mesh(ms, path, attributes: bool = True) -> dict:
    """Load ``path`` as a new current mesh of ``ms``.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
    path : a mesh or point cloud in any format PyMeshLab reads (PLY, OBJ, OFF, STL, XYZ, ...).
    attributes : for PLY, attach every non-standard per-vertex property as a custom attribute
        (scalars as scalar attributes, 3-lists as point attributes).

    Returns
    -------
    dict with ``vertex_number``, ``face_number`` and ``attributes`` (the names attached).

    Raises
    ------
    ValueError when the file is missing or PyMeshLab cannot read it.
    """
    pymeshlab = filters._pymeshlab()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"input {path!r} does not exist or is not a file")
    try:
        ms.load_new_mesh(path)
    except pymeshlab.PyMeshLabException as exc:
        raise ValueError(f"cannot read {path!r}: {_one_line(exc)}") from None
    mesh = ms.current_mesh()
    attached = []
    if attributes and path.lower().endswith(".ply"):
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
            "attributes": attached}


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
