"""Blender data to arrays and back: positions, triangles, normals, source functions, output
attributes and the helper objects (gradient segments, Jacobi curves, critical-point markers).
Nothing here computes; the operators pass these arrays to eigengrad and write back its results.
"""

from __future__ import annotations

import hashlib
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np

from eigengrad import schema

#: Output attribute names (POINT domain).
GRADIENT_ATTRIBUTE = schema.GRADIENT
MAGNITUDE_ATTRIBUTE = schema.MAGNITUDE
CRITICAL_ATTRIBUTE = schema.CRITICAL
JACOBI_ATTRIBUTE = schema.JACOBI
#: Custom property that marks the helper objects this add-on made (and may replace).
OUTPUT_TAG = "eigengrad_output"
COORDINATE_SOURCES = ("POSITION_X", "POSITION_Y", "POSITION_Z")
SUPPORTED_TYPES = {"MESH", "POINTCLOUD"}
#: Custom property of a mesh or point cloud that holds its stored spectral basis.
BASIS_PROPERTY = "eigengrad_basis"


@dataclass
class Geometry:
    """The arrays of one object, in its local coordinates.

    rest : (n, 3) positions of the object's own data (no shape keys or modifiers).
    pose : (n, 3) evaluated positions (shape keys, armature) or None when not asked for.
    faces : (m, 3) triangles (n-gons triangulated) or None for loose vertices / point clouds.
    normals : (n, 3) oriented vertex normals of the shown shape, or None for point clouds.
    """

    rest: np.ndarray
    pose: np.ndarray | None
    faces: np.ndarray | None
    normals: np.ndarray | None

    @property
    def shown(self) -> np.ndarray:
        """The positions the user sees: the pose when there is one, else the rest positions."""
        return self.rest if self.pose is None else self.pose


def check_object(obj) -> None:
    if obj is None:
        raise ValueError("no active object: select a mesh or point cloud object")
    if obj.type not in SUPPORTED_TYPES:
        raise ValueError(f"the active object {obj.name!r} is a {obj.type}; eigengrad works on "
                         f"{' and '.join(sorted(SUPPORTED_TYPES))} objects")


def _positions(data) -> np.ndarray:
    if isinstance(data, bpy.types.Mesh):
        buf = np.empty(len(data.vertices) * 3, dtype=np.float32)
        data.vertices.foreach_get("co", buf)
    else:
        attr = data.attributes["position"]
        buf = np.empty(len(attr.data) * 3, dtype=np.float32)
        attr.data.foreach_get("vector", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def _triangles(mesh) -> np.ndarray | None:
    if len(mesh.polygons) == 0:
        return None
    mesh.calc_loop_triangles()
    buf = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", buf)
    return buf.reshape(-1, 3).astype(np.int64)


def _vertex_normals(mesh) -> np.ndarray:
    buf = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertex_normals.foreach_get("vector", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def read_geometry(obj, depsgraph=None, deformed: bool = False) -> Geometry:
    """Positions, triangles and normals of a mesh or point-cloud object.

    With ``deformed=True`` the evaluated positions (shape keys, armature, other deforming
    modifiers) are read as the pose; modifiers that change the number of points are refused.
    """
    check_object(obj)
    data = obj.data
    rest = _positions(data)
    is_mesh = obj.type == "MESH"
    faces = _triangles(data) if is_mesh else None
    normals = _vertex_normals(data) if is_mesh and faces is not None else None
    pose = None
    if deformed:
        if depsgraph is None:
            depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        if is_mesh:
            mesh = evaluated.to_mesh()
            try:
                pose = _positions(mesh)
                pose_normals = _vertex_normals(mesh) if faces is not None else None
            finally:
                evaluated.to_mesh_clear()
        else:
            pose = _positions(evaluated.data)
            pose_normals = None
        if pose.shape != rest.shape:
            raise ValueError(f"the deformed {obj.name!r} has {pose.shape[0]} points but its data has "
                             f"{rest.shape[0]}: modifiers that add or remove points are not supported")
        if pose_normals is not None:
            normals = pose_normals
    return Geometry(rest, pose, faces, normals)


def available_sources(obj) -> list[tuple[str, str]]:
    """(name, kind) of every usable source: coordinates, float POINT attributes, vertex groups."""
    out = [(name, "coordinate") for name in COORDINATE_SOURCES]
    if obj is None or obj.type not in SUPPORTED_TYPES:
        return out
    for attr in obj.data.attributes:
        if attr.domain == "POINT" and attr.data_type == "FLOAT" and not attr.name.startswith("."):
            out.append((attr.name, "attribute"))
    if obj.type == "MESH":
        out.extend((group.name, "vertex group") for group in obj.vertex_groups)
    return out


def _vertex_group_weights(obj, group) -> np.ndarray:
    weights = np.zeros(len(obj.data.vertices), dtype=np.float64)
    index = group.index
    for vertex in obj.data.vertices:
        for element in vertex.groups:
            if element.group == index:
                weights[vertex.index] = element.weight
                break
    return weights


def read_source(obj, points: np.ndarray, name: str) -> np.ndarray:
    """The function named ``name`` at every point: a coordinate (``POSITION_X``/``Y``/``Z``), a
    float POINT attribute or a vertex group (weight 0 outside the group). (n,) float64."""
    from eigengrad import pipeline

    if not name:
        raise ValueError("no source function given: name a float attribute, a vertex group or "
                         "POSITION_X / POSITION_Y / POSITION_Z")
    values = pipeline.coordinate_source(points, name)
    if values is not None:
        return values
    attr = obj.data.attributes.get(name)
    if attr is not None:
        if attr.domain != "POINT" or attr.data_type != "FLOAT":
            raise ValueError(f"attribute {name!r} of {obj.name!r} is a {attr.data_type} on the "
                             f"{attr.domain} domain; a source must be a FLOAT attribute on POINT")
        buf = np.empty(len(attr.data), dtype=np.float32)
        attr.data.foreach_get("value", buf)
        return buf.astype(np.float64)
    if obj.type == "MESH":
        group = obj.vertex_groups.get(name)
        if group is not None:
            return _vertex_group_weights(obj, group)
    names = ", ".join(repr(n) for n, _ in available_sources(obj))
    raise ValueError(f"{obj.name!r} has no coordinate, float POINT attribute or vertex group "
                     f"named {name!r}; available: {names}")


_FOREACH_KEY = {"FLOAT": "value", "INT": "value", "BOOLEAN": "value", "FLOAT_VECTOR": "vector"}


def write_point_attribute(obj, name: str, data_type: str, values: np.ndarray) -> None:
    """Create (or replace) the POINT attribute ``name`` of the object's data from ``values``."""
    data = obj.data
    old = data.attributes.get(name)
    if old is not None:
        data.attributes.remove(old)
    attr = data.attributes.new(name, data_type, "POINT")
    dtype = {"FLOAT": np.float32, "FLOAT_VECTOR": np.float32, "INT": np.int32, "BOOLEAN": bool}[data_type]
    attr.data.foreach_set(_FOREACH_KEY[data_type], np.ascontiguousarray(values, dtype=dtype).ravel())
    if isinstance(data, bpy.types.Mesh):
        data.update()
    else:
        data.update_tag()


@contextmanager
def all_or_nothing(obj):
    """Undo what a block added (attributes of ``obj``'s data, objects, meshes, curves) when it
    fails, so that an error while writing results leaves no partial output behind."""
    attributes = {a.name for a in obj.data.attributes}
    collections = (bpy.data.objects, bpy.data.meshes, bpy.data.hair_curves)
    before = [set(c.keys()) for c in collections]
    try:
        yield
    except Exception:
        for name in [a.name for a in obj.data.attributes if a.name not in attributes]:
            obj.data.attributes.remove(obj.data.attributes[name])
        for collection, names in zip(collections, before):
            for item in [item for item in collection if item.name not in names]:
                collection.remove(item)
        raise


def _material(name: str, colour) -> bpy.types.Material:
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        mat.diffuse_color = colour  # Workbench and the solid viewport
        if not mat.node_tree and hasattr(mat, "use_nodes"):
            mat.use_nodes = True
        bsdf = mat.node_tree.nodes.get("Principled BSDF") if mat.node_tree else None
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = colour
    return mat


def _replace_output_object(name: str, data, parent) -> bpy.types.Object:
    """Put ``data`` into the helper object ``name`` (made by an earlier run) or a new one,
    parented to ``parent`` so that it follows the object, and linked beside it."""
    obj = bpy.data.objects.get(name)
    if obj is not None and obj.get(OUTPUT_TAG) and obj.type == _object_type(data):
        old = obj.data
        obj.data = data
        if old is not None and old.users == 0:
            _remove_data(old)
    else:
        obj = bpy.data.objects.new(name, data)
        obj[OUTPUT_TAG] = True
        collections = parent.users_collection or (bpy.context.scene.collection,)
        for collection in collections:
            collection.objects.link(obj)
    data.name = name
    obj.parent = parent
    obj.matrix_parent_inverse.identity()
    return obj


def _object_type(data) -> str:
    return "CURVES" if isinstance(data, bpy.types.Curves) else "MESH"


def _remove_data(data) -> None:
    if isinstance(data, bpy.types.Curves):
        bpy.data.hair_curves.remove(data)
    elif isinstance(data, bpy.types.Mesh):
        bpy.data.meshes.remove(data)


def make_curves(name: str, parent, polylines: list[np.ndarray], radius: float, material_name: str,
                colour, point_values: dict[str, np.ndarray] | None = None) -> bpy.types.Object:
    """A Curves object with one curve per polyline.

    Parameters
    ----------
    polylines : list of (k_i, 3) arrays, k_i >= 1, in the parent's local coordinates.
    radius : curve radius in the same units.
    point_values : optional FLOAT POINT attributes, each (sum k_i,).
    """
    sizes = [int(p.shape[0]) for p in polylines]
    curves = bpy.data.hair_curves.new(name)
    if sizes:
        curves.add_curves(sizes)
        flat = np.concatenate(polylines).astype(np.float32).ravel()
        curves.position_data.foreach_set("vector", flat)
        radii = curves.attributes.get("radius") or curves.attributes.new("radius", "FLOAT", "POINT")
        radii.data.foreach_set("value", np.full(sum(sizes), radius, dtype=np.float32))
        for key, values in (point_values or {}).items():
            attr = curves.attributes.new(key, "FLOAT", "POINT")
            attr.data.foreach_set("value", np.asarray(values, dtype=np.float32))
    curves.materials.append(_material(material_name, colour))
    return _replace_output_object(name, curves, parent)


def make_markers(name: str, parent, positions: np.ndarray, kinds, size: float) -> bpy.types.Object:
    """A mesh of small diamonds (octahedra), one at each critical point, coloured by kind
    through one material per kind; ``eigengrad_kind`` (INT, FACE) holds 1/2/3."""
    order = tuple(kind.label for kind in schema.CRITICAL_KINDS)
    corners = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    tris = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                     [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    verts = (positions[:, None, :] + size * corners[None]).reshape(-1, 3)
    faces = (tris[None] + 6 * np.arange(positions.shape[0])[:, None, None]).reshape(-1, 3)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.tolist(), [], faces.tolist())
    for kind in schema.CRITICAL_KINDS:
        mesh.materials.append(_material(f"eigengrad_{kind.label}", (*schema.KIND_COLOURS[kind], 1.0)))
    kind_index = np.array([order.index(str(k)) for k in kinds], dtype=np.int32)
    per_face = np.repeat(kind_index, tris.shape[0])
    if per_face.size:
        mesh.polygons.foreach_set("material_index", per_face)
        attr = mesh.attributes.new("eigengrad_kind", "INT", "FACE")
        attr.data.foreach_set("value", per_face + 1)
    mesh.update()
    return _replace_output_object(name, mesh, parent)


# -- the spectral basis stored with the file -------------------------------------------------

def positions_hash(points: np.ndarray) -> str:
    """A fingerprint of positions (exact bytes as float64)."""
    return hashlib.sha1(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest()


def resolve_laplacian(laplacian: str, faces) -> str:
    """``"mesh"`` or ``"points"`` for the panel's choice (AUTO: mesh when there are triangles)."""
    lap = str(laplacian).lower()
    if lap not in ("auto", "mesh", "points"):
        raise ValueError(f"laplacian must be AUTO, MESH or POINTS, got {laplacian!r}")
    if lap == "auto":
        return "mesh" if faces is not None else "points"
    if lap == "mesh" and faces is None:
        raise ValueError("laplacian='mesh' needs triangles, but the geometry has no faces")
    return lap


def basis_key(points, faces, n_eigs: int, laplacian: str) -> str:
    """What a basis depends on: positions, triangles (mesh-Laplace only), N and the operator."""
    parts = [positions_hash(points), str(np.shape(points)), str(int(n_eigs)), laplacian]
    if laplacian == "mesh":
        parts.append(hashlib.sha1(np.ascontiguousarray(faces, dtype=np.int64).tobytes()).hexdigest())
    return "|".join(parts)


def store_basis(data, key: str, basis) -> None:
    """Keep ``basis`` on a mesh or point cloud (``data[BASIS_PROPERTY]``), saved with the file.

    The arrays are double (int for the triangles) ID-property arrays, so they read back exactly;
    an earlier stored basis is replaced.
    """
    h = np.asarray(basis.h, dtype=np.float64)
    blob = {
        "key": key, "kind": basis.kind, "d0": float(basis.d0), "residual": float(basis.residual),
        "n": int(basis.n_points), "n_eigs": int(basis.n_eigs),
        "points": np.ascontiguousarray(basis.points, dtype=np.float64).ravel(),
        "areas": np.ascontiguousarray(basis.areas, dtype=np.float64),
        "eigenvalues": np.ascontiguousarray(basis.eigenvalues, dtype=np.float64),
        "eigenvectors": np.ascontiguousarray(basis.eigenvectors, dtype=np.float64).ravel(),
        "h": h.reshape(-1),
        "h_scalar": int(h.ndim == 0),
    }
    if basis.faces is not None:
        blob["faces"] = np.ascontiguousarray(basis.faces, dtype=np.int32).ravel()
    data[BASIS_PROPERTY] = blob


def _array(blob, name: str, dtype, size: int) -> np.ndarray:
    values = np.frombuffer(blob[name], dtype=dtype)
    if values.size != size:
        raise ValueError(f"{name} has {values.size} values, expected {size}")
    return values.copy()


def stored_basis(data, key: str):
    """The basis stored on ``data`` for ``key`` (see :func:`basis_key`), or None when there is
    none, it belongs to other geometry or options, or it does not read back whole."""
    from eigengrad import SpectralBasis

    blob = data.get(BASIS_PROPERTY)
    if blob is None or blob.get("key") != key:
        return None
    try:
        n, n_eigs = int(blob["n"]), int(blob["n_eigs"])
        points = _array(blob, "points", np.float64, 3 * n).reshape(n, 3)
        areas = _array(blob, "areas", np.float64, n)
        values = _array(blob, "eigenvalues", np.float64, n_eigs)
        vectors = _array(blob, "eigenvectors", np.float64, n * n_eigs).reshape(n, n_eigs)
        h = np.frombuffer(blob["h"], dtype=np.float64).copy()
        faces = None
        if "faces" in blob:
            faces = np.frombuffer(blob["faces"], dtype=np.int32).astype(np.int64).reshape(-1, 3)
        kind = str(blob["kind"])
    except (KeyError, TypeError, ValueError):
        return None
    if positions_hash(points) != key.split("|", 1)[0]:
        return None
    return SpectralBasis(points, areas, values, vectors, faces, float(h[0]) if blob["h_scalar"] else h,
                         kind, float(blob["d0"]), float(blob["residual"]))
