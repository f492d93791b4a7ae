"""eigengrad on Open3D geometries.

Eigen-gradients, critical points and Jacobi sets of functions on legacy and tensor Open3D
point clouds and triangle meshes, with Open3D geometry back to look at.

>>> import open3d as o3d                                                    # doctest: +SKIP
>>> from eigengrad import open3d_ext as eo3d                                # doctest: +SKIP
>>> pcd = o3d.t.io.read_point_cloud("scan.ply")                             # doctest: +SKIP
>>> basis = eo3d.spectral_basis(pcd, n_eigs=100)                            # doctest: +SKIP
>>> grad = eo3d.eigen_gradient(pcd, "z", basis=basis)   # also stored on pcd  # doctest: +SKIP
>>> o3d.t.io.write_point_cloud("scan_gradient.ply", pcd)                    # doctest: +SKIP
>>> cp = eo3d.critical_points(pcd, "z", basis=basis, n_function=20)         # doctest: +SKIP
>>> o3d.visualization.draw_geometries([pcd.to_legacy(), cp.point_cloud,
...                                    eo3d.gradient_lineset(pcd, grad)])   # doctest: +SKIP

Open3D itself is imported on first use; ``pip install open3d`` if it is missing.
"""

from .functions import (
    GRADIENT_ATTRIBUTE,
    JACOBI_COLOR,
    KIND_COLORS,
    MAGNITUDE_ATTRIBUTE,
    clear_cache,
    critical_points,
    eigen_gradient,
    gradient_lineset,
    jacobi_set,
    magnitude_colors,
    spectral_basis,
    stored_gradient,
)

__all__ = [
    "spectral_basis",
    "clear_cache",
    "eigen_gradient",
    "stored_gradient",
    "gradient_lineset",
    "magnitude_colors",
    "critical_points",
    "jacobi_set",
    "GRADIENT_ATTRIBUTE",
    "MAGNITUDE_ATTRIBUTE",
    "KIND_COLORS",
    "JACOBI_COLOR",
]
