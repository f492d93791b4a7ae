"""eigengrad: gradients, critical points and Jacobi sets of functions on point clouds and
meshes, by the eigen-gradients of Luo, Safa and Wang (SGP 2009).

>>> import numpy as np
>>> import eigengrad as eg
>>> from eigengrad import shapes
>>> points = shapes.sample_sphere(600, "uniform", seed=0)
>>> basis = eg.SpectralBasis.from_points(points, n_eigs=20)
>>> grad = eg.eigen_gradient(basis, points[:, 2])   # the gradient of the height z
>>> exact = np.array([0.0, 0.0, 1.0]) - points[:, 2:] * points   # e_z minus its normal part
>>> grad.shape, bool(np.abs(grad - exact).max() < 0.02)
((600, 3), True)
"""

from .baselines import fit_gradient, laplace_smoothing, mesh_gradient, smoothness
from .critical import CriticalPoints, critical_points
from .geometry_noise import GeometryNoise, estimate_geometry_noise
from .gradient import (
    adaptive_gradient,
    adaptive_reconstruction,
    eigen_gradient,
    eigen_gradient_magnitude,
    estimate_noise,
    infer_scale,
)
from .jacobi import JacobiSet, jacobi_set
from .laplacian import mesh_laplacian, pcd_laplacian, voronoi_laplacian
from .mesh_topology import mesh_critical_points, mesh_jacobi_set
from .normals import mesh_vertex_normals, orient_normals
from .progress import Progress
from .scale import ScaleEstimate
from .spectrum import SpectralBasis

__version__ = "0.1.0"

__all__ = [
    "estimate_geometry_noise",
    "GeometryNoise",
    "voronoi_laplacian",
    "mesh_laplacian",
    "pcd_laplacian",
    "SpectralBasis",
    "eigen_gradient",
    "eigen_gradient_magnitude",
    "estimate_noise",
    "infer_scale",
    "adaptive_gradient",
    "ScaleEstimate",
    "adaptive_reconstruction",
    "fit_gradient",
    "mesh_gradient",
    "laplace_smoothing",
    "smoothness",
    "Progress",
    "critical_points",
    "CriticalPoints",
    "jacobi_set",
    "JacobiSet",
    "mesh_critical_points",
    "mesh_jacobi_set",
    "orient_normals",
    "mesh_vertex_normals",
    "__version__",
]
