"""eigengrad for PyMeshLab: eigen-gradients, critical points and Jacobi sets as filters on a
:class:`pymeshlab.MeshSet`, and the ``eigengrad-meshlab`` command that turns mesh files into
files MeshLab opens with the results visible.

>>> import pymeshlab
>>> from eigengrad import meshlab_filter as egm
>>> ms = pymeshlab.MeshSet()
>>> egm.load_mesh(ms, "bunny.ply")                               # doctest: +SKIP
>>> egm.eigen_gradient(ms, source="z", n_eigs=60)                 # doctest: +SKIP
>>> egm.critical_points(ms, source="eigengrad_magnitude")         # doctest: +SKIP
>>> egm.save_mesh(ms, "bunny_gradient.ply")                       # doctest: +SKIP

Results live on the current mesh: the custom point attribute ``eigengrad_gradient``, the custom
scalar attributes ``eigengrad_magnitude``, ``eigengrad_critical``, ``eigengrad_jacobi`` and
``eigengrad_kappa``, the vertex quality (the magnitude) and the vertex selection. PyMeshLab is
imported only when a function needs it.
"""

from .files import load_mesh, sample_mesh_path, save_mesh
from .filters import (
    CRITICAL_ATTRIBUTE,
    GRADIENT_ATTRIBUTE,
    GRADIENT_COMPONENT_ATTRIBUTES,
    JACOBI_ATTRIBUTE,
    KAPPA_ATTRIBUTE,
    MAGNITUDE_ATTRIBUTE,
    basis_cache,
    clean_mesh,
    critical_points,
    eigen_gradient,
    jacobi_set,
    mesh_arrays,
    select_vertices,
    set_vertex_point_attribute,
    set_vertex_scalar_attribute,
    vertex_function,
)

__all__ = [
    "eigen_gradient",
    "critical_points",
    "jacobi_set",
    "load_mesh",
    "save_mesh",
    "sample_mesh_path",
    "mesh_arrays",
    "clean_mesh",
    "vertex_function",
    "set_vertex_scalar_attribute",
    "set_vertex_point_attribute",
    "select_vertices",
    "basis_cache",
    "GRADIENT_ATTRIBUTE",
    "GRADIENT_COMPONENT_ATTRIBUTES",
    "MAGNITUDE_ATTRIBUTE",
    "CRITICAL_ATTRIBUTE",
    "JACOBI_ATTRIBUTE",
    "KAPPA_ATTRIBUTE",
]
