"""Reading point clouds and meshes, and writing results as PLY vertex properties.

One file layer for the command line and the front ends, with no host application needed:

- PLY (read and write, every per-vertex property) through ``plyfile``;
- XYZ and PTS (one point per line, ``x y z`` and more columns) through numpy;
- OBJ, OFF and STL through ``trimesh`` (vertices in file order; STL's per-triangle corners
  merged where their positions are equal);
- PCD through Open3D, imported only for that format; an OBJ whose texture seams ``trimesh``
  cannot read in file order goes to PyMeshLab when it is installed.

Input is read exactly or refused: a vertex with NaN or Inf, a line that is not numbers, rows
of different lengths are a ``ValueError`` naming the rows, never a vertex silently dropped (that
would shift the indices of the rest). A first line of an XYZ/PTS file that is a header
(``x y z nx ny nz``) is skipped, and its names label the extra columns.

Results go into the PLY as double properties named in :data:`RESULT_PROPERTIES`, laid out as
:mod:`eigengrad.schema` says; the command's main result is also written as the vertex
``quality``, the one scalar MeshLab shows (Render > Color > Per Vertex Quality), while Open3D
and Blender's PLY importer read every property.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field

import numpy as np

from . import schema, validation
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
_TEXT_FORMATS = ("xyz", "pts")
_TRIMESH_FORMATS = ("obj", "off", "stl")
#: Per-vertex properties written by the command line and the front ends.
RESULT_PROPERTIES = schema.RESULT_PROPERTIES
# PLY vertex properties that are geometry or colour, not functions.
_PLY_GEOMETRY = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha"}
# Open3D maps these PLY/PCD properties onto its own attributes; they are not functions.
_OPEN3D_STANDARD = {"positions", "normals", "colors"}


@dataclass
class Geometry:
    """A point cloud or a triangle mesh read from a file.

    Attributes
    ----------
    points : (n, 3) ndarray of float64
        Positions, one per vertex of the file, in file order (the file's units).
    faces : (m, 3) ndarray of int64 or None
        Triangles (polygons split into fans), or None for a point cloud.
    scalars : dict of str to (n,) ndarray of float64
        Per-vertex functions found in the file (PLY and PCD properties, the vertex
        ``quality``, named extra columns of XYZ/PTS).
    path : str
        The file it was read from.
    notes : list of str
        What the reader did that the user should know (a skipped header line, ...).
    normals : (n, 3) ndarray of float64 or None
        Normals stored in the file, or None.

    Examples
    --------
    >>> import numpy as np
    >>> g = Geometry(np.eye(3), faces=np.array([[0, 1, 2]]))
    >>> g.n_points, g.is_mesh
    (3, True)
    >>> Geometry(np.eye(3)).is_mesh
    False
    """

    points: np.ndarray
    faces: np.ndarray | None = None
    scalars: dict[str, np.ndarray] = field(default_factory=dict)
    path: str = ""
    notes: list[str] = field(default_factory=list)
    normals: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        """The number of vertices, ``n``."""
        return self.points.shape[0]

    @property
    def is_mesh(self) -> bool:
        """Whether the geometry has at least one triangle."""
        return self.faces is not None and self.faces.shape[0] > 0


def _extension(path: str) -> str:
    return os.path.splitext(path)[1].lower().lstrip(".")


def _import_plyfile():
    try:
        import plyfile
    except ImportError:
        raise ImportError("reading and writing PLY files needs plyfile (pip install plyfile), "
                          "a dependency of eigengrad") from None
    return plyfile


def _import_trimesh():
    try:
        import trimesh
    except ImportError:
        raise ImportError("reading OBJ, OFF and STL files needs trimesh (pip install trimesh), "
                          "a dependency of eigengrad") from None
    return trimesh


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
    path : str or os.PathLike
        File name; the format follows its extension (any case), one of :data:`READ_FORMATS`.

    Returns
    -------
    Geometry
        Points ``(n, 3)`` in file order, faces ``(m, 3)`` or None, and the per-vertex scalars
        of the file.

    Raises
    ------
    ValueError
        The file is missing, empty, corrupt or of an unknown format, or a vertex holds NaN
        or Inf (the message names the rows).
    ImportError
        The format needs a library that is not installed (PCD: Open3D).

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "scan.xyz")
    ...     with open(path, "w") as f:
    ...         _ = f.write("x y z t\\n0 0 0 1\\n1 0 0 2\\n0 1 0 3\\n")
    ...     g = read_geometry(path)
    >>> g.points.shape, g.is_mesh, g.scalars["t"].tolist()
    ((3, 3), False, [1.0, 2.0, 3.0])
    >>> g.notes
    ["skipped the header line 1 ('x y z t')"]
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
    if ext == "ply":
        geometry = _read_ply(path)
    elif ext in _TEXT_FORMATS:
        geometry = _read_text_points(path, ext)
    elif ext in _TRIMESH_FORMATS:
        geometry = _read_trimesh(path, ext)
    else:
        geometry = _read_pcd(path)
    if geometry.n_points == 0:
        raise ValueError(f"cannot read {path!r}: it holds no points")
    _refuse_non_finite(geometry.points, path)
    if geometry.faces is not None:
        f = geometry.faces
        if f.size and (f.min() < 0 or f.max() >= geometry.n_points):
            raise ValueError(f"cannot read {path!r}: its faces index vertices out of range "
                             f"[0, {geometry.n_points}): min {int(f.min())}, max {int(f.max())}")
        if f.shape[0] == 0:
            geometry.faces = None
    return geometry


def _refuse_non_finite(points: np.ndarray, path: str, lines=None) -> None:
    """Raise naming the vertices with NaN or Inf (dropping them would renumber the rest)."""
    rows = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if rows.size:
        where = f"rows {rows[:8].tolist()}" + (" ..." if rows.size > 8 else "")
        if lines is not None:
            where += f" (file lines {[int(lines[r]) for r in rows[:8]]})"
        raise ValueError(f"cannot read {path!r}: {rows.size} of its {points.shape[0]} vertices hold NaN "
                         f"or Inf at {where} (0-based); fix or remove them in the file: eigengrad does "
                         "not drop vertices, which would renumber the others")


# -- PLY -------------------------------------------------------------------------------------

def _read_ply(path: str) -> Geometry:
    plyfile = _import_plyfile()
    with open(path, "rb") as stream:
        if stream.read(3) != b"ply":
            raise ValueError(f"cannot read {path!r}: not a PLY file (it does not start with 'ply')")
    try:
        data = plyfile.PlyData.read(path)
        names = [element.name for element in data.elements]
        if schema.PLY_VERTEX not in names:
            raise ValueError("the file has no vertex element")
        vertex = data[schema.PLY_VERTEX].data
        missing = [c for c in schema.PLY_POSITIONS if c not in vertex.dtype.names]
        if missing:
            raise ValueError(f"its vertices have no {'/'.join(missing)} property")
        points = np.column_stack([np.asarray(vertex[c], dtype=np.float64) for c in schema.PLY_POSITIONS])
        faces = _ply_faces(data[schema.PLY_FACE].data) if schema.PLY_FACE in names else None
    except ValueError as exc:
        raise ValueError(f"cannot read {path!r}: {exc}") from None
    except Exception as exc:  # plyfile's parse errors have several types
        raise ValueError(f"cannot read {path!r}: {type(exc).__name__}: {exc}") from None
    scalars = {}
    for name in vertex.dtype.names:
        if name in _PLY_GEOMETRY:
            continue
        values = vertex[name]
        if values.dtype == object:  # a list property: keep it when every row has one length
            lengths = {len(row) for row in values}
            if len(lengths) != 1:
                continue
            table = np.vstack(values).astype(np.float64) if len(values) else np.zeros((0, 0))
            for column in range(table.shape[1]):
                scalars[f"{name}_{column}"] = table[:, column].copy()
        else:
            scalars[name] = np.asarray(values, dtype=np.float64).copy()
    normals = None
    if all(c in vertex.dtype.names for c in ("nx", "ny", "nz")):
        normals = np.column_stack([np.asarray(vertex[c], dtype=np.float64) for c in ("nx", "ny", "nz")])
    return Geometry(np.ascontiguousarray(points), faces, scalars, path, normals=normals)


def _ply_faces(face) -> np.ndarray | None:
    names = face.dtype.names or ()
    prop = next((p for p in ("vertex_indices", "vertex_index") if p in names), None)
    if prop is None:
        raise ValueError(f"its faces have no vertex_indices property (found: {list(names)})")
    return _fans(face[prop])


def _fans(rows) -> np.ndarray:
    """Polygons (index lists) split into triangle fans, in file order."""
    rows = list(rows)
    if not rows:
        return np.zeros((0, 3), dtype=np.int64)
    lengths = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    if np.all(lengths == 3):
        return np.asarray(np.vstack(rows), dtype=np.int64)
    if lengths.min() < 3:
        bad = np.flatnonzero(lengths < 3)
        raise ValueError(f"{bad.size} faces have fewer than 3 corners (first: {bad[:5].tolist()})")
    triangles = []
    for row in rows:
        row = np.asarray(row, dtype=np.int64)
        triangles.append(np.column_stack([np.full(row.size - 2, row[0]), row[1:-1], row[2:]]))
    return np.vstack(triangles)


def write_ply(path, points, faces=None, properties=None, quality: str | None = None) -> None:
    """Write points (and triangles) to PLY with extra per-vertex double properties, atomically.

    The file is binary little-endian in the layout of :mod:`eigengrad.schema`, so every double
    reads back exactly.

    Parameters
    ----------
    path : str or os.PathLike
        Destination, ending in ``.ply``; written only when everything succeeded.
    points : (n, 3) array_like
        Positions, written as doubles.
    faces : (m, 3) array_like of int or None, optional
        Triangles, or None for a point cloud.
    properties : dict of str to (n,) array_like, optional
        Per-vertex values, each written as ``property double name``.
    quality : str, optional
        Name of one of ``properties`` to write also as the vertex ``quality``.

    Returns
    -------
    None

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> p = np.eye(4, 3)
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "out.ply")
    ...     write_ply(path, p, [[0, 1, 2], [0, 2, 3]], {"eigengrad_magnitude": np.arange(4.0)},
    ...               quality="eigengrad_magnitude")
    ...     g = read_geometry(path)
    >>> g.faces.tolist(), g.scalars["quality"].tolist()
    ([[0, 1, 2], [0, 2, 3]], [0.0, 1.0, 2.0, 3.0])
    >>> bool(np.array_equal(g.points, p))
    True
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
        if str(name) in _PLY_GEOMETRY or str(name) == schema.QUALITY:
            raise ValueError(f"property name {name!r} is reserved for the geometry or the quality")
        v = np.asarray(values, dtype=np.float64)
        if v.shape != (p.shape[0],):
            raise ValueError(f"property {name!r} must have shape ({p.shape[0]},), got {v.shape}")
        if not np.isfinite(v).all():
            raise ValueError(f"property {name!r} contains NaN or Inf")
        props[str(name)] = np.ascontiguousarray(v)
    if quality is not None and quality not in props:
        raise ValueError(f"quality must name one of the properties {sorted(props)}, got {quality!r}")
    plyfile = _import_plyfile()
    columns = [*schema.PLY_POSITIONS, *props] + ([schema.QUALITY] if quality is not None else [])
    vertex = np.empty(p.shape[0], dtype=[(name, "<f8") for name in columns])
    for axis, name in enumerate(schema.PLY_POSITIONS):
        vertex[name] = p[:, axis]
    for name, values in props.items():
        vertex[name] = values
    if quality is not None:
        vertex[schema.QUALITY] = props[quality]
    elements = [plyfile.PlyElement.describe(vertex, schema.PLY_VERTEX)]
    if f is not None:
        face = np.empty(f.shape[0], dtype=[(schema.PLY_FACE_INDICES, "<i4", (3,))])
        face[schema.PLY_FACE_INDICES] = f
        elements.append(plyfile.PlyElement.describe(face, schema.PLY_FACE,
                                                    len_types={schema.PLY_FACE_INDICES: "u1"},
                                                    val_types={schema.PLY_FACE_INDICES: "i4"}))
    with atomic_output(path) as tmp:
        _write_plyfile(plyfile, tmp, elements)


def _write_plyfile(plyfile, path: str, elements) -> None:
    try:
        plyfile.PlyData(elements, text=False, byte_order="<").write(path)
    except OSError as exc:
        raise ValueError(f"cannot write {path!r}: {exc.strerror or exc}") from None


# -- XYZ and PTS -----------------------------------------------------------------------------

def _numbers(tokens) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def _read_text_points(path: str, ext: str) -> Geometry:
    with open(path, "rb") as stream:
        raw = stream.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"cannot read {path!r}: not a text file (an .{ext} file holds one point per "
                         "line: x y z, then optional columns)") from None
    text = text.replace(",", " ").replace(";", " ")
    lines = [(number, line.split("#", 1)[0].split()) for number, line in enumerate(text.splitlines(), 1)]
    lines = [(number, tokens) for number, tokens in lines if tokens]
    if not lines:
        raise ValueError(f"cannot read {path!r}: it holds no points (only blank or comment lines)")
    notes, names = [], []
    first_number, first = lines[0]
    if not _numbers(first):
        if any(_numbers([t]) for t in first):
            raise ValueError(f"cannot read {path!r}: line {first_number} mixes numbers and words: "
                             f"{' '.join(first)!r}")
        names = [t for t in first]
        notes.append(f"skipped the header line {first_number} ({' '.join(first)!r})")
        lines = lines[1:]
    elif ext == "pts" and len(first) == 1 and float(first[0]) == len(lines) - 1:
        lines = lines[1:]  # a PTS file may start with its point count
    if not lines:
        raise ValueError(f"cannot read {path!r}: it holds no points after its header")
    widths = np.fromiter((len(tokens) for _, tokens in lines), dtype=np.int64, count=len(lines))
    if np.any(widths != widths[0]):
        bad = int(np.flatnonzero(widths != widths[0])[0])
        number, tokens = lines[bad]
        raise ValueError(f"cannot read {path!r}: line {number} has {widths[bad]} numbers where line "
                         f"{lines[0][0]} has {widths[0]}: {' '.join(tokens)!r}")
    if widths[0] < 3:
        raise ValueError(f"cannot read {path!r}: {widths[0]} column{'s' if widths[0] != 1 else ''} per line; "
                         f"an .{ext} file needs x y z on each line (line {lines[0][0]}: "
                         f"{' '.join(lines[0][1])!r})")
    try:
        table = np.loadtxt(io.StringIO("\n".join(" ".join(tokens) for _, tokens in lines)),
                           dtype=np.float64, ndmin=2)
    except ValueError:
        number, tokens = next((n, t) for n, t in lines if not _numbers(t))
        raise ValueError(f"cannot read {path!r}: line {number} is not numbers: {' '.join(tokens)!r}") from None
    line_numbers = np.array([number for number, _ in lines])
    _refuse_non_finite(table[:, :3], path, line_numbers)
    scalars = {}
    if len(names) == table.shape[1]:
        for column, name in enumerate(names[3:], start=3):
            if name.isidentifier() and name not in _PLY_GEOMETRY:
                scalars[name] = table[:, column].copy()
    normals = None
    if len(names) == table.shape[1] and {"nx", "ny", "nz"} <= set(names):
        normals = np.column_stack([table[:, names.index(c)] for c in ("nx", "ny", "nz")])
    return Geometry(np.ascontiguousarray(table[:, :3]), None, scalars, path, notes, normals)


# -- OBJ, OFF, STL ---------------------------------------------------------------------------

def _obj_vertex_count(path: str) -> int:
    with open(path, "rb") as stream:
        return sum(1 for line in stream if line[:2] in (b"v ", b"v\t"))


def _read_trimesh(path: str, ext: str) -> Geometry:
    trimesh = _import_trimesh()
    try:
        loaded = trimesh.load(path, file_type=ext, process=False, force="mesh", maintain_order=True,
                              skip_materials=True)
        points = np.asarray(loaded.vertices, dtype=np.float64)
        faces = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
        if points.shape[0] == 0 and ext == "obj":  # an OBJ of vertices only: a point cloud
            cloud = trimesh.load(path, file_type=ext, process=False, maintain_order=True,
                                 skip_materials=True)
            points = np.asarray(getattr(cloud, "vertices", np.zeros((0, 3))), dtype=np.float64)
    except Exception as exc:  # trimesh's parse errors have many types
        if ext == "obj":
            return _read_obj_fallback(path, f"{type(exc).__name__}: {exc}")
        raise ValueError(f"cannot read {path!r}: {type(exc).__name__}: {exc}") from None
    if ext == "obj" and points.shape[0] != _obj_vertex_count(path):
        return _read_obj_fallback(path, f"trimesh read {points.shape[0]} vertices where the file has "
                                        f"{_obj_vertex_count(path)} (texture seams)")
    if ext == "stl":
        points, faces = _merge_corners(points, faces, path)
    return Geometry(np.ascontiguousarray(points), faces if faces.size else None, {}, path)


def _merge_corners(points: np.ndarray, faces: np.ndarray, path: str):
    """One vertex per position, in order of first appearance (STL stores every corner)."""
    _refuse_non_finite(points, path)
    _, first, inverse = np.unique(points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return points[first[order]], rank[inverse.reshape(-1)][faces]


def _read_obj_fallback(path: str, why: str) -> Geometry:
    pymeshlab = _import_pymeshlab()
    if pymeshlab is None:
        raise ValueError(f"cannot read {path!r} in file order ({why}); PyMeshLab reads it "
                         "(pip install pymeshlab)")
    ms = pymeshlab.MeshSet()
    try:
        ms.load_new_mesh(path)
    except pymeshlab.PyMeshLabException as exc:
        detail = " ".join(str(exc).split())
        raise ValueError(f"cannot read {path!r}: {detail.split('Error details:')[-1].strip() or detail}") from None
    mesh = ms.current_mesh()
    points = np.ascontiguousarray(mesh.vertex_matrix(), dtype=np.float64)
    faces = np.ascontiguousarray(mesh.face_matrix(), dtype=np.int64) if mesh.face_number() else None
    return Geometry(points, faces, {}, path)


# -- PCD -------------------------------------------------------------------------------------

def _read_pcd(path: str) -> Geometry:
    open3d = _import_open3d()
    if open3d is None:
        raise ImportError("reading .pcd files needs Open3D (pip install open3d)")
    with open3d.utility.VerbosityContextManager(open3d.utility.VerbosityLevel.Error):
        cloud = open3d.t.io.read_point_cloud(path)
    if "positions" not in cloud.point:
        raise ValueError(f"cannot read {path!r}: no points found (is the file corrupt?)")
    points = np.asarray(cloud.point["positions"].numpy(), dtype=np.float64)
    scalars = {}
    for name in list(cloud.point):
        if name in _OPEN3D_STANDARD:
            continue
        values = np.asarray(cloud.point[name].numpy(), dtype=np.float64).reshape(points.shape[0], -1)
        if values.shape[1] == 1:
            scalars[name] = values[:, 0].copy()
        else:
            for column in range(values.shape[1]):
                scalars[f"{name}_{column}"] = values[:, column].copy()
    normals = None
    if "normals" in cloud.point:
        normals = np.asarray(cloud.point["normals"].numpy(), dtype=np.float64)
    return Geometry(np.ascontiguousarray(points), None, scalars, path, normals=normals)


# -- functions -------------------------------------------------------------------------------

def source_function(geometry: Geometry, name: str) -> np.ndarray:
    """The function named ``name``: a coordinate (``x``, ``y``, ``z``, any case) or one of the
    file's per-vertex scalars (exact name first, then ignoring case).

    Parameters
    ----------
    geometry : Geometry
        What :func:`read_geometry` returned.
    name : str
        A coordinate or the name of one of ``geometry.scalars``.

    Returns
    -------
    (n,) ndarray of float64
        The values at the points.

    Raises
    ------
    ValueError
        When no such function exists (the message lists the file's scalars), or when its
        values hold NaN or Inf.

    Examples
    --------
    >>> import numpy as np
    >>> g = Geometry(np.vstack([np.zeros(3), np.eye(3)]), scalars={"Height": np.arange(4.0)})
    >>> source_function(g, "Y").tolist(), source_function(g, "height").tolist()
    ([0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 2.0, 3.0])
    """
    name = str(name)
    values = coordinate_source(geometry.points, name)
    if values is not None:
        return values
    if name in geometry.scalars:
        found = name
    else:
        matches = [key for key in geometry.scalars if key.lower() == name.lower()]
        found = matches[0] if len(matches) == 1 else None
    if found is None:
        coordinates = ", ".join(k for k in COORDINATE_NAMES if len(k) == 1)
        listed = ", ".join(sorted(geometry.scalars)) or "none"
        notes = "".join(f"; {note}" for note in geometry.notes)
        raise ValueError(f"unknown source {name!r} for {geometry.path or 'the input'}: choose a coordinate "
                         f"({coordinates}) or a per-vertex scalar of the file (found: {listed}){notes}")
    values = geometry.scalars[found].copy()
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ValueError(f"source {found!r} of {geometry.path or 'the input'} holds NaN or Inf at "
                         f"{bad.size} vertices (first rows: {bad[:8].tolist()})")
    return values
