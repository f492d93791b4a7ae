"""Open3D geometries to arrays and back.

Four kinds of geometry are read: the legacy ``open3d.geometry.PointCloud`` and ``TriangleMesh``
and the tensor ``open3d.t.geometry.PointCloud`` and ``TriangleMesh``. Positions come back as
``(n, 3)`` float64 numpy arrays on the CPU whatever the geometry's device and dtype; results are
written back as tensor point attributes on the geometry's own device.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eigengrad import pipeline, validation

__all__ = ["open3d", "Host", "read_geometry", "read_values", "to_tensor", "GEOMETRY_KINDS"]

#: The kinds of geometry accepted, as reported in error messages.
GEOMETRY_KINDS = ("open3d.geometry.PointCloud", "open3d.geometry.TriangleMesh",
                  "open3d.t.geometry.PointCloud", "open3d.t.geometry.TriangleMesh")


def open3d():
    """The ``open3d`` module, imported on first use (it is an optional dependency)."""
    try:
        import open3d as o3d
    except ImportError as exc:
        raise ImportError(
            "eigengrad.open3d_ext needs Open3D: install it with `pip install open3d` "
            f"(or `pip install eigengrad[open3d]`); importing it failed with: {exc}") from exc
    return o3d


@dataclass
class Host:
    """What eigengrad needs from one Open3D geometry.

    Attributes
    ----------
    geometry : the Open3D object itself.
    kind : ``"legacy_pointcloud"``, ``"legacy_mesh"``, ``"tensor_pointcloud"`` or ``"tensor_mesh"``.
    points : (n, 3) float64 positions.
    faces : (m, 3) int64 triangles, or None for a point cloud (or a mesh without triangles).
    normals : (n, 3) float64 normals stored on the geometry, or None.
    attributes : the tensor geometry's per-point ``TensorMap`` (``point`` or ``vertex``), else None.
    """

    geometry: object
    kind: str
    points: np.ndarray
    faces: np.ndarray | None
    normals: np.ndarray | None
    attributes: object | None

    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def is_tensor(self) -> bool:
        return self.attributes is not None


def _tensor_numpy(tensor) -> np.ndarray:
    return tensor.cpu().numpy()


def _copy(array, dtype) -> np.ndarray:
    # numpy views of Open3D data share its memory: a basis must not change when the geometry does.
    return np.array(array, dtype=dtype, copy=True, order="C")


def read_geometry(geometry, name: str = "geometry") -> Host:
    """Read positions, triangles and normals of an Open3D geometry.

    Raises
    ------
    ValueError
        for an object that is not one of :data:`GEOMETRY_KINDS`, an empty geometry, or
        positions with NaN or Inf (the message says which).
    """
    o3d = open3d()
    faces = normals = attributes = None
    if isinstance(geometry, o3d.geometry.PointCloud):
        kind = "legacy_pointcloud"
        points = np.asarray(geometry.points)
        if geometry.has_normals():
            normals = np.asarray(geometry.normals)
    elif isinstance(geometry, o3d.geometry.TriangleMesh):
        kind = "legacy_mesh"
        points = np.asarray(geometry.vertices)
        if geometry.has_triangles():
            faces = np.asarray(geometry.triangles)
        if geometry.has_vertex_normals():
            normals = np.asarray(geometry.vertex_normals)
    elif isinstance(geometry, o3d.t.geometry.PointCloud):
        kind = "tensor_pointcloud"
        attributes = geometry.point
        points = _tensor_numpy(attributes["positions"]) if "positions" in attributes else np.zeros((0, 3))
        if "normals" in attributes:
            normals = _tensor_numpy(attributes["normals"])
    elif isinstance(geometry, o3d.t.geometry.TriangleMesh):
        kind = "tensor_mesh"
        attributes = geometry.vertex
        points = _tensor_numpy(attributes["positions"]) if "positions" in attributes else np.zeros((0, 3))
        if "indices" in geometry.triangle and geometry.triangle["indices"].shape[0] > 0:
            faces = _tensor_numpy(geometry.triangle["indices"])
        if "normals" in attributes:
            normals = _tensor_numpy(attributes["normals"])
    else:
        raise ValueError(f"{name} must be one of {', '.join(GEOMETRY_KINDS)}, got {type(geometry).__module__}."
                         f"{type(geometry).__name__}")
    if np.size(points) == 0:
        raise ValueError(f"{name} is empty: the {type(geometry).__name__} has no points")
    points = validation.check_points(_copy(points, np.float64), name=f"{name} positions")
    if faces is not None:
        faces = _copy(faces, np.int64)
    if normals is not None:
        normals = _copy(normals, np.float64)
        if normals.shape != points.shape:
            raise ValueError(f"{name} normals have shape {normals.shape}, but the geometry has "
                             f"{points.shape[0]} points")
    return Host(geometry, kind, points, faces, normals, attributes)


def read_values(host: Host, values, name: str = "values") -> np.ndarray:
    """One value per point: an array of length n, an Open3D tensor, or (tensor geometry) the
    name of a point attribute; ``"x"``, ``"y"``, ``"z"`` name a coordinate on any geometry (an
    attribute of the same name takes precedence).

    Returns
    -------
    (n,) float64.
    """
    o3d = open3d()
    n = host.n_points
    if isinstance(values, str):
        if host.is_tensor and values in host.attributes:
            array = _tensor_numpy(host.attributes[values])
        else:
            array = pipeline.coordinate_source(host.points, values)
            if array is None:
                if host.is_tensor:
                    available = sorted(k for k in host.attributes if k != "positions")
                    raise ValueError(f"{name}: the geometry has no point attribute {values!r} "
                                     f"(its attributes: {available}; or use 'x', 'y', 'z')")
                raise ValueError(f"{name}: a legacy Open3D geometry has no named attributes, got "
                                 f"{values!r}; pass an array of {n} values or 'x', 'y', 'z'")
    elif isinstance(values, o3d.core.Tensor):
        array = _tensor_numpy(values)
    else:
        array = values
    try:
        array = _copy(array, np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numbers, one per point, got {type(values).__name__}: {exc}") from None
    if array.ndim == 2 and array.shape[1] == 1:
        array = array[:, 0]  # a scalar attribute as Open3D stores it, (n, 1)
    if array.shape != (n,):
        raise ValueError(f"{name} must hold one value per point, shape ({n},) (or ({n}, 1)), "
                         f"got shape {array.shape}")
    return validation.check_function(array, n, name)[0][:, 0]


def to_tensor(host: Host, array: np.ndarray):
    """``array`` as an Open3D tensor on the geometry's device, in its positions' float dtype."""
    o3d = open3d()
    positions = host.attributes["positions"]
    dtype = np.float32 if positions.dtype == o3d.core.float32 else np.float64
    return o3d.core.Tensor(np.ascontiguousarray(array, dtype=dtype), device=positions.device)
