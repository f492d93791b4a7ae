"""eigengrad as filters on a :class:`pymeshlab.MeshSet`.

Each function acts on the MeshSet's current mesh, as a PyMeshLab filter does: the results are
stored on the mesh (custom per-vertex attributes, the vertex quality, the vertex selection,
optionally new meshes in the MeshSet) and a small dict of measurements is returned, like
``ms.get_geometric_measures()``.

The spectral basis of a mesh is kept in a cache keyed by its vertex positions, its faces, the
number of eigenpairs and the operator, so calling several filters on the same mesh (another
source, other K1/K2, critical points after the gradient) solves the eigenproblem once.
"""

from __future__ import annotations

import itertools

import numpy as np

from .. import critical as core_critical
from .. import jacobi as core_jacobi
from .. import schema
from ..cleaning import prepare_input
from ..gradient import gradient_and_scale
from ..pipeline import BasisCache, coordinate_source, kind_counts, polyline_segments, resolve_basis, scale_summary
from ..validation import check_function

__all__ = [
    "GRADIENT_ATTRIBUTE",
    "GRADIENT_COMPONENT_ATTRIBUTES",
    "MAGNITUDE_ATTRIBUTE",
    "CRITICAL_ATTRIBUTE",
    "JACOBI_ATTRIBUTE",
    "KAPPA_ATTRIBUTE",
    "eigen_gradient",
    "critical_points",
    "jacobi_set",
    "mesh_arrays",
    "clean_mesh",
    "vertex_function",
    "set_vertex_scalar_attribute",
    "set_vertex_point_attribute",
    "select_vertices",
    "basis_cache",
]

#: Custom per-vertex point attribute: the eigen-gradient, (n, 3).
GRADIENT_ATTRIBUTE = schema.GRADIENT
#: The same as three custom scalar attributes, named as in the PLY files of the other front
#: ends (Open3D and Blender read scalar PLY properties, not PyMeshLab's 3-lists).
GRADIENT_COMPONENT_ATTRIBUTES = schema.GRADIENT_PROPERTIES
#: Custom per-vertex scalar attribute: its magnitude, (n,); also copied into the vertex quality.
MAGNITUDE_ATTRIBUTE = schema.MAGNITUDE
#: Custom per-vertex scalar attribute: 0 none, 1 minimum, 2 saddle, 3 maximum.
CRITICAL_ATTRIBUTE = schema.CRITICAL
#: Custom per-vertex scalar attribute: 1 on the Jacobi set, else 0.
JACOBI_ATTRIBUTE = schema.JACOBI
#: Custom per-vertex scalar attribute: ``kappa = <grad f x grad g, n>`` of the Jacobi set.
KAPPA_ATTRIBUTE = schema.KAPPA

_CACHE = BasisCache(max_entries=4)
_scratch_counter = itertools.count()


def basis_cache() -> BasisCache:
    """The cache of spectral bases shared by the filters of this module (``.clear()`` empties it)."""
    return _CACHE


def _pymeshlab():
    try:
        import pymeshlab
    except ImportError as exc:  # optional dependency
        raise ImportError(
            "eigengrad.meshlab_filter needs PyMeshLab: pip install 'eigengrad[meshlab]' "
            f"(import failed: {exc})") from None
    return pymeshlab


def _current_mesh(ms):
    pymeshlab = _pymeshlab()
    if not isinstance(ms, pymeshlab.MeshSet):
        raise ValueError(f"ms must be a pymeshlab.MeshSet, got {type(ms).__name__}")
    if ms.mesh_number() == 0:
        raise ValueError("the MeshSet holds no mesh: load one first (ms.load_new_mesh(path))")
    mesh = ms.current_mesh()
    if not mesh.is_compact():
        # Custom attributes and the matrices need a compact mesh (no deleted elements).
        mesh.compact()
    return mesh


def mesh_arrays(ms):
    """Vertex positions and triangles of the current mesh.

    Returns
    -------
    vertices : (n, 3) float64.
    faces : (m, 3) int64, or None for a point cloud (no faces).
    """
    mesh = _current_mesh(ms)
    vertices = np.array(mesh.vertex_matrix(), dtype=np.float64)
    faces = None
    if mesh.face_number() > 0:
        faces = np.array(mesh.face_matrix(), dtype=np.int64)
    return vertices, faces


def clean_mesh(ms) -> dict:
    """Make the current mesh usable by the operators: MeshLab's own cleaning filters (duplicated
    vertices and faces, null faces, unreferenced vertices), then the triangles the operators
    count as without area (a sliver MeshLab keeps) and the vertices left on no triangle, as
    :func:`eigengrad.cleaning.prepare_input` decides. A point cloud only loses duplicated points.

    The vertex quality is kept on the vertices that stay; other custom attributes are not
    (clean before computing).

    Returns
    -------
    dict with ``vertex_number``, ``face_number`` after cleaning, ``removed_vertex_number`` and
    ``notes`` (what the second step removed, for a summary).
    """
    mesh = _current_mesh(ms)
    before = mesh.vertex_number()
    ms.meshing_remove_duplicate_vertices()
    notes = []
    if mesh.face_number() > 0:
        ms.meshing_remove_duplicate_faces()
        ms.meshing_remove_null_faces()
        ms.meshing_remove_unreferenced_vertices()
        vertices, faces = mesh_arrays(ms)
        prepared = prepare_input(vertices, faces, mesh_operator=True, clean=True)
        if prepared.points.shape[0] != vertices.shape[0] or prepared.faces.shape[0] != faces.shape[0]:
            _replace_current_mesh(ms, prepared)
            notes = prepared.notes
    mesh = _current_mesh(ms)
    return {"vertex_number": int(mesh.vertex_number()), "face_number": int(mesh.face_number()),
            "removed_vertex_number": int(before - mesh.vertex_number()), "notes": notes}


def _replace_current_mesh(ms, prepared) -> None:
    """Put the cleaned arrays in place of the current mesh, keeping its quality and name."""
    pymeshlab = _pymeshlab()
    mesh = ms.current_mesh()
    kwargs = {"vertex_matrix": prepared.points, "face_matrix": prepared.faces.astype(np.int32)}
    if mesh.has_vertex_scalar():
        kwargs["v_scalar_array"] = np.asarray(mesh.vertex_scalar_array(), dtype=np.float64)[prepared.source_rows]
    label = mesh.label()
    current = ms.current_mesh_id()
    ms.add_mesh(pymeshlab.Mesh(**kwargs), mesh_name=label, set_as_current=True)
    cleaned = ms.current_mesh_id()
    ms.set_current_mesh(current)
    ms.delete_current_mesh()
    ms.set_current_mesh(cleaned)


def _has_scalar_attribute(mesh, name: str) -> bool:
    try:
        mesh.vertex_custom_scalar_attribute_array(name)
    except _pymeshlab().PyMeshLabException:
        return False
    return True


def _has_point_attribute(mesh, name: str) -> bool:
    try:
        mesh.vertex_custom_point_attribute_matrix(name)
    except _pymeshlab().PyMeshLabException:
        return False
    return True


def vertex_function(ms, source) -> np.ndarray:
    """The function named by ``source`` at the current mesh's vertices.

    Parameters
    ----------
    source : ``"quality"`` (the vertex quality), the name of a custom per-vertex scalar
        attribute, ``"x"`` / ``"y"`` / ``"z"`` (any case; an attribute of that name comes
        first), or an array of shape (n,) of values.

    Returns
    -------
    f : (n,) float64.
    """
    mesh = _current_mesh(ms)
    n = mesh.vertex_number()
    if not isinstance(source, str):
        return _one_function(source, n)
    if source.lower() == "quality":
        if not mesh.has_vertex_scalar():
            raise ValueError(
                "source='quality': the mesh has no vertex quality; name a custom scalar attribute "
                "or x, y, z instead")
        return np.array(mesh.vertex_scalar_array(), dtype=np.float64)
    if _has_scalar_attribute(mesh, source):
        return np.array(mesh.vertex_custom_scalar_attribute_array(source), dtype=np.float64)
    coordinate = coordinate_source(mesh.vertex_matrix(), source)
    if coordinate is not None:
        return coordinate
    raise ValueError(
        f"source {source!r} is neither 'quality', a custom per-vertex scalar attribute of the "
        "mesh, nor one of x, y, z")


def _one_function(source, n: int) -> np.ndarray:
    values, single = check_function(source, n, "source")
    if not single:
        raise ValueError(f"source must be one function of shape ({n},), got shape {np.shape(source)}")
    return values[:, 0]


def _scratch_name(mesh) -> str:
    while True:
        name = f"eigengrad_scratch_{next(_scratch_counter)}"
        if not _has_scalar_attribute(mesh, name):
            return name


def set_vertex_scalar_attribute(ms, name: str, values) -> None:
    """Store ``values`` (n,) as the custom per-vertex scalar attribute ``name`` of the current
    mesh, replacing it when it exists.

    PyMeshLab can add an attribute but not overwrite or remove one, so a replacement goes
    through a fresh scratch attribute (``eigengrad_scratch_<i>``, left on the mesh and never
    saved by :func:`eigengrad.meshlab_filter.save_mesh`) copied over by MeshLab's own
    attribute filter.
    """
    mesh = _current_mesh(ms)
    values = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if values.shape[0] != mesh.vertex_number():
        raise ValueError(f"attribute {name!r} needs {mesh.vertex_number()} values, got {values.shape[0]}")
    if not _has_scalar_attribute(mesh, name):
        mesh.add_vertex_custom_scalar_attribute(values, name)
        return
    scratch = _scratch_name(mesh)
    mesh.add_vertex_custom_scalar_attribute(values, scratch)
    ms.compute_new_custom_scalar_attribute_per_vertex(name=name, expr=scratch)


def set_vertex_point_attribute(ms, name: str, values) -> None:
    """Store ``values`` (n, 3) as the custom per-vertex point attribute ``name`` of the
    current mesh, replacing it when it exists (see :func:`set_vertex_scalar_attribute`)."""
    mesh = _current_mesh(ms)
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.shape != (mesh.vertex_number(), 3):
        raise ValueError(f"attribute {name!r} needs shape ({mesh.vertex_number()}, 3), got {values.shape}")
    if not _has_point_attribute(mesh, name):
        mesh.add_vertex_custom_point_attribute(values, name)
        return
    scratch = []
    for column in range(3):
        scratch.append(_scratch_name(mesh))
        mesh.add_vertex_custom_scalar_attribute(np.ascontiguousarray(values[:, column]), scratch[-1])
    ms.compute_new_custom_point_attribute_per_vertex(
        name=name, x_expr=scratch[0], y_expr=scratch[1], z_expr=scratch[2])


def select_vertices(ms, *attributes: str) -> int:
    """Make the vertex selection of the current mesh the vertices where any of the scalar
    ``attributes`` is positive (e.g. ``eigengrad_critical``); returns how many are selected."""
    mesh = _current_mesh(ms)
    for name in attributes:
        if not _has_scalar_attribute(mesh, name):
            raise ValueError(f"cannot select by {name!r}: the mesh has no such custom scalar attribute")
    ms.set_selection_none()
    if attributes:
        ms.compute_selection_by_condition_per_vertex(
            condselect=" || ".join(f"({name} > 0)" for name in attributes))
    return int(ms.current_mesh().selected_vertex_number())


def _add_point_mesh(ms, positions, name: str, scalar_name: str, scalars, edges=None):
    """Add a mesh of the given points (and edges) to the MeshSet, keeping the current one
    current; the points carry ``scalars`` as quality and as the attribute ``scalar_name``.
    Returns the new mesh's id, or None when there are no points."""
    if len(positions) == 0:
        return None
    pymeshlab = _pymeshlab()
    kwargs = {}
    if edges is not None and len(edges):
        kwargs["edge_matrix"] = np.ascontiguousarray(edges, dtype=np.int32)
    scalars = np.ascontiguousarray(scalars, dtype=np.float64)
    points = pymeshlab.Mesh(vertex_matrix=np.ascontiguousarray(positions, dtype=np.float64),
                            v_scalar_array=scalars, **kwargs)
    current = ms.current_mesh_id()
    ms.add_mesh(points, mesh_name=name, set_as_current=True)
    new_id = ms.current_mesh_id()
    # add_mesh copies a mesh without its custom attributes: attach them to the MeshSet's copy.
    ms.current_mesh().add_vertex_custom_scalar_attribute(scalars, scalar_name)
    ms.set_current_mesh(current)
    return new_id


def _basis(ms, n_eigs, laplacian, h, progress, cache, basis):
    """The basis, the pose to evaluate at (None for the basis' own points) and whether it was reused."""
    vertices, faces = mesh_arrays(ms)
    return resolve_basis(vertices, faces, basis, _CACHE if cache is None else cache, n_eigs,
                         laplacian, h, progress)


def _mesh_label(ms) -> str:
    label = ms.current_mesh().label()
    return label if label else f"mesh {ms.current_mesh_id()}"


def eigen_gradient(ms, source="quality", n_eigs: int = 100, n_function=None, n_embed=None,
                   k: int | None = None, t=None, method: str = "chain", laplacian: str = "auto", h=None,
                   set_quality: bool = True, colorize: bool = False, basis=None, cache=None,
                   progress=None) -> dict:
    """Eigen-gradient of a per-vertex function of the current mesh.

    Parameters
    ----------
    ms : pymeshlab.MeshSet; its current mesh (triangles or a point cloud) is used.
    source : ``"quality"``, a custom scalar attribute's name, ``"x"``/``"y"``/``"z"``, or (n,) values.
    n_eigs : eigenpairs N of the basis.
    n_function, n_embed : K1 and K2 (default N), see :func:`eigengrad.eigen_gradient`.
    k, t, method : neighbours, diffusion time and Step-3 estimator of :func:`eigengrad.eigen_gradient`.
    laplacian : ``"auto"`` (mesh-Laplace with faces, Voronoi-Laplace without), ``"mesh"`` or ``"points"``.
    h : kernel width of the operator (default: the core's).
    set_quality : copy the magnitude into the vertex quality, so that MeshLab's quality filters
        (colorize by quality, histogram, select by quality) apply next. The previous quality is
        then gone: to reuse a function kept in the quality, read it first with
        :func:`vertex_function` and pass the values as ``source``.
    colorize : colour the vertices by the magnitude (MeshLab's colorize-by-quality filter).
    basis : a :class:`eigengrad.SpectralBasis` to use instead of the cache: one of these
        vertices, or of another pose of the same shape (same vertex count, e.g. an isometric
        deformation), whose spectrum is then reused with the mesh's own positions.
    cache : a :class:`eigengrad.pipeline.BasisCache` (default: the module's).
    progress : None, a callable ``progress(stage, done, total)`` or an :class:`eigengrad.Progress`.

    Returns
    -------
    dict with ``vertex_number``, ``n_eigs``, ``laplacian`` (``"mesh"``/``"points"``),
    ``basis_reused`` (bool), ``magnitude_min``, ``magnitude_max``, ``magnitude_mean`` and
    ``scale`` (what the default inferred, :func:`eigengrad.pipeline.scale_summary`).
    The mesh gets the point attribute ``eigengrad_gradient`` (n, 3), its components as the
    scalar attributes ``eigengrad_gradient_x``/``_y``/``_z``, and the scalar attribute
    ``eigengrad_magnitude`` (n,).
    """
    f = vertex_function(ms, source)
    spectral, pose, reused = _basis(ms, n_eigs, laplacian, h, progress, cache, basis)
    gradient, scale = gradient_and_scale(spectral, f, n_function=n_function, n_embed=n_embed, t=t, k=k,
                                         points=pose, method=method)
    magnitude = np.linalg.norm(gradient, axis=1)
    set_vertex_point_attribute(ms, GRADIENT_ATTRIBUTE, gradient)
    for column, name in enumerate(GRADIENT_COMPONENT_ATTRIBUTES):
        set_vertex_scalar_attribute(ms, name, gradient[:, column])
    set_vertex_scalar_attribute(ms, MAGNITUDE_ATTRIBUTE, magnitude)
    if set_quality or colorize:
        ms.compute_scalar_by_function_per_vertex(q=MAGNITUDE_ATTRIBUTE)
    if colorize:
        ms.compute_color_from_scalar_per_vertex(minval=float(magnitude.min()), maxval=float(magnitude.max()))
    return {
        "vertex_number": int(gradient.shape[0]),
        "n_eigs": int(spectral.n_eigs),
        "laplacian": spectral.kind,
        "basis_reused": bool(reused),
        "magnitude_min": float(magnitude.min()),
        "magnitude_max": float(magnitude.max()),
        "magnitude_mean": float(magnitude.mean()),
        "scale": scale_summary(spectral, scale, n_function, pose),
    }


def critical_points(ms, source="quality", n_eigs: int = 100, n_function=None, k: int | None = None,
                    laplacian: str = "auto", h=None, select: bool = True, new_mesh: bool = False,
                    basis=None, cache=None, progress=None, rule: str = "index") -> dict:
    """Critical points (minima, saddles, maxima) of a per-vertex function of the current mesh.

    Parameters
    ----------
    ms, source, n_eigs, n_function, k, laplacian, h, basis, cache, progress : as in
        :func:`eigen_gradient`; ``n_function`` (K1) below N simplifies the set.
    select : make the critical points the vertex selection (the rest unselected).
    new_mesh : also add a point mesh of the critical points to the MeshSet (the current mesh
        stays current); its quality and attribute ``eigengrad_critical`` hold the codes.
    rule : ``"index"`` or ``"magnitude"``, as in :func:`eigengrad.critical_points`.

    Returns
    -------
    dict with ``critical_number``, ``minimum_number``, ``saddle_number``, ``maximum_number``,
    ``saddle_multiplicity`` (saddles counted with multiplicity), ``index_sum`` (minima - saddles
    + maxima, with multiplicity), ``indices``, ``codes`` and ``multiplicity`` of the points,
    ``n_eigs``, ``laplacian``, ``basis_reused``, ``new_mesh_id`` (None unless ``new_mesh``
    added one), ``scale`` (as for :func:`eigen_gradient`). The mesh gets the scalar attribute
    ``eigengrad_critical`` (n,): 0 none, 1 minimum, 2 saddle, 3 maximum.
    """
    f = vertex_function(ms, source)
    spectral, pose, reused = _basis(ms, n_eigs, laplacian, h, progress, cache, basis)
    found = core_critical.critical_points(spectral, f, n_function=n_function, k=k, points=pose,
                                          rule=rule)
    labels = np.asarray(found.labels, dtype=np.float64)
    set_vertex_scalar_attribute(ms, CRITICAL_ATTRIBUTE, labels)
    if select:
        select_vertices(ms, CRITICAL_ATTRIBUTE)
    new_id = None
    if new_mesh:
        new_id = _add_point_mesh(ms, found.positions, f"{_mesh_label(ms)} critical points",
                                 CRITICAL_ATTRIBUTE, found.codes)
    counts = kind_counts(found.codes, found.multiplicity)
    return {
        "critical_number": int(len(found)),
        "minimum_number": counts["counts"][schema.Kind.MINIMUM],
        "saddle_number": counts["counts"][schema.Kind.SADDLE],
        "maximum_number": counts["counts"][schema.Kind.MAXIMUM],
        "saddle_multiplicity": counts["weighted"][schema.Kind.SADDLE],
        "index_sum": counts["index_sum"],
        "indices": np.asarray(found.indices, dtype=np.int64),
        "codes": np.asarray(found.codes, dtype=np.int64),
        "multiplicity": np.asarray(found.multiplicity, dtype=np.int64),
        "n_eigs": int(spectral.n_eigs),
        "laplacian": spectral.kind,
        "basis_reused": bool(reused),
        "new_mesh_id": new_id,
        "scale": scale_summary(spectral, found.scale, n_function, pose),
    }


def jacobi_set(ms, source="quality", second_source="x", n_eigs: int = 100, n_function=None,
               k: int | None = None, laplacian: str = "auto", h=None, select: bool = True,
               new_mesh: bool = False, basis=None, cache=None, progress=None) -> dict:
    """Jacobi set of two per-vertex functions of the current mesh: where their gradients are
    parallel, ``kappa = <grad f x grad g, n>`` changing sign.

    Parameters
    ----------
    ms, source, n_eigs, n_function, k, laplacian, h, basis, cache, progress : as in
        :func:`eigen_gradient`.
    second_source : the second function g, named like ``source``.
    select : make the Jacobi points the vertex selection.
    new_mesh : also add a mesh of the Jacobi points, joined by edges along the set's
        polylines, to the MeshSet (the current mesh stays current).

    Returns
    -------
    dict with ``jacobi_number``, ``polyline_number``, ``n_eigs``, ``laplacian``,
    ``basis_reused``, ``new_mesh_id``, ``scale`` (as for :func:`eigen_gradient`). The mesh gets
    the scalar attributes ``eigengrad_jacobi`` (n,) (1 on the set, else 0) and
    ``eigengrad_kappa`` (n,).
    """
    f = vertex_function(ms, source)
    g = vertex_function(ms, second_source)
    spectral, pose, reused = _basis(ms, n_eigs, laplacian, h, progress, cache, basis)
    # Normals: the core's (from the faces of a mesh basis, else oriented by propagation).
    found = core_jacobi.jacobi_set(spectral, f, g, n_function=n_function, k=k, points=pose)
    mask = np.asarray(found.mask, dtype=bool)
    set_vertex_scalar_attribute(ms, JACOBI_ATTRIBUTE, mask.astype(np.float64))
    set_vertex_scalar_attribute(ms, KAPPA_ATTRIBUTE, np.asarray(found.kappa, dtype=np.float64))
    if select:
        select_vertices(ms, JACOBI_ATTRIBUTE)
    new_id = None
    if new_mesh:
        indices = np.asarray(found.indices, dtype=np.int64)
        new_id = _add_point_mesh(ms, found.positions, f"{_mesh_label(ms)} Jacobi set", JACOBI_ATTRIBUTE,
                                 np.ones(indices.size), polyline_segments(found.polylines, indices))
    return {
        "jacobi_number": int(mask.sum()),
        "polyline_number": int(len(found.polylines)),
        "n_eigs": int(spectral.n_eigs),
        "laplacian": spectral.kind,
        "basis_reused": bool(reused),
        "new_mesh_id": new_id,
        "scale": scale_summary(spectral, found.scale, n_function, pose),
    }
