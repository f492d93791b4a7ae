"""eigengrad: gradients, critical points and Jacobi sets of functions on point clouds and
meshes, by the eigen-gradients of Luo, Safa and Wang (SGP 2009).

>>> import eigengrad as eg
>>> basis = eg.SpectralBasis.from_points(points, n_eigs=100)   # doctest: +SKIP
>>> grad = eg.eigen_gradient(basis, f)                          # doctest: +SKIP
"""

from .baselines import fit_gradient, laplace_smoothing, mesh_gradient, smoothness
from .gradient import eigen_gradient, eigen_gradient_magnitude
from .laplacian import mesh_laplacian, pcd_laplacian, voronoi_laplacian
from .progress import Progress
from .spectrum import SpectralBasis

__version__ = "0.1.0"

__all__ = [
    "voronoi_laplacian",
    "mesh_laplacian",
    "pcd_laplacian",
    "SpectralBasis",
    "eigen_gradient",
    "eigen_gradient_magnitude",
    "fit_gradient",
    "mesh_gradient",
    "laplace_smoothing",
    "smoothness",
    "Progress",
    "__version__",
]
