"""Combinatorial references on triangle meshes: piecewise-linear critical points (Banchoff 1967)
and the Jacobi set of two functions (Edelsbrunner and Harer 2002).

Both see a function only through comparisons of vertex values, so ties are broken by a
simulated perturbation: ``f(a) < f(b)`` means ``(f(a), a) < (f(b), b)`` lexicographically, with
``a`` and ``b`` vertex indices. Every result is then exact for the piecewise-linear function.

Critical points: the link of a vertex of a closed 2-manifold is a cycle of its neighbours; walking
around it, ``f - f(v)`` changes sign ``2 m`` times. ``m = 0``: a minimum (all neighbours higher) or
a maximum; ``m = 1``: a regular vertex; ``m >= 2``: a saddle of multiplicity ``m - 1`` (a monkey
saddle has 6 changes, multiplicity 2). The number of sign changes equals the number of link edges
(edges opposite the vertex in its triangles) whose ends lie on different sides, so no ordering of
the link is needed. Then ``#max - sum(saddle multiplicities) + #min`` is the Euler characteristic.

Jacobi set: an edge ``ab`` belongs to it when it is critical for the one combination of ``f`` and
``g`` that is level along it, ``h = (g_b - g_a) f - (f_b - f_a) g`` (``h(a) = h(b)``): its link,
the two opposite vertices ``c`` and ``d``, then lies on one side, ``h(c)`` and ``h(d)`` both above or
both below ``h(a)``. Edges on the boundary have one opposite vertex and are not tested.
The algorithm assumes generic input: where a link vertex has exactly the edge's value of ``h``
(e.g. ``f = x``, ``g = y`` on a mesh with vertices on common meridian planes) the tie is broken
by vertex index, which is consistent but may add short spurious edges; rotating the mesh
slightly, or perturbing the functions, removes them.

Every vertex must belong to a triangle of positive area (as for :func:`eigengrad.mesh_gradient`).
"""

from __future__ import annotations

import numpy as np

from . import validation
from .baselines import mesh_gradient
from .critical import KINDS, CriticalPoints
from .jacobi import JacobiSet, chain_edges
from .links import link_index, mesh_edges, mesh_fans
from .normals import mesh_vertex_normals

__all__ = ["mesh_critical_points", "mesh_jacobi_set", "mesh_edges", "euler_characteristic"]


def _check_mesh(vertices, faces):
    v = validation.check_points(vertices, "vertices", min_points=3)
    f = validation.check_faces(faces, v.shape[0])
    return v, f


def euler_characteristic(vertices, faces) -> int:
    """``V - E + F`` of a triangle mesh (2 for a sphere), counting only vertices that are used.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.

    Returns
    -------
    int
        The Euler characteristic.

    Examples
    --------
    >>> from eigengrad import mesh_topology, shapes
    >>> mesh_topology.euler_characteristic(*shapes.icosphere(2))
    2
    >>> v, f, _ = shapes.torus(around=20, tube=6)
    >>> mesh_topology.euler_characteristic(v, f)
    0
    """
    v, f = _check_mesh(vertices, faces)
    edges, _, _ = mesh_edges(f)
    used = np.unique(f).size
    return int(used - edges.shape[0] + f.shape[0])


def mesh_critical_points(vertices, faces, f) -> CriticalPoints:
    """Piecewise-linear critical points of ``f`` on a triangle mesh (Banchoff), with multiplicities.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Triangles of a 2-manifold (closed, or with a boundary).
    f : array_like, shape (n,)
        Values at the vertices.

    Returns
    -------
    CriticalPoints
        With ``multiplicity`` (1 for extrema and simple saddles, m - 1 for a saddle with 2m sign
        changes). Vertices on the boundary and vertices whose link is not one cycle
        (non-manifold) are not classified. A constant ``f`` has no critical points. ``magnitude``
        is the piecewise-linear gradient's (area-averaged at the vertices).

    Raises
    ------
    ValueError
        If the mesh or ``f`` is malformed.

    Examples
    --------
    >>> from eigengrad import mesh_topology, shapes
    >>> v, f, _ = shapes.torus(around=20, tube=6)
    >>> cp = mesh_topology.mesh_critical_points(v, f, v[:, 0] + 0.1 * v[:, 1])  # a height function
    >>> sorted(cp.kinds.tolist()), cp.euler_characteristic
    (['maximum', 'minimum', 'saddle', 'saddle'], 0)
    """
    v, tri = _check_mesh(vertices, faces)
    n = v.shape[0]
    a, single = validation.check_function(f, n)
    if not single:
        raise ValueError(f"f must be one function of shape ({n},), got shape {np.shape(f)}")
    values = a[:, 0]
    magnitude = np.linalg.norm(mesh_gradient(v, tri, values), axis=1)
    if np.ptp(values) == 0:
        return CriticalPoints.empty(magnitude)
    labels, multiplicity = link_index(values, mesh_fans(tri, n))
    idx = np.flatnonzero(labels)
    return CriticalPoints(idx, v[idx], KINDS[labels[idx]], labels[idx], magnitude, labels,
                          multiplicity[idx])


def mesh_jacobi_set(vertices, faces, f, g) -> JacobiSet:
    """The combinatorial Jacobi set of ``f`` and ``g`` on a triangle mesh (Edelsbrunner-Harer 2002).

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.
    f : array_like, shape (n,)
        The first function's values at the vertices.
    g : array_like, shape (n,)
        The second function's values at the vertices.

    Returns
    -------
    JacobiSet
        Its ``edges`` (e, 2) are the mesh edges in the set; ``indices`` and ``mask`` are their
        vertices; ``polylines`` chain the edges; ``kappa`` is ``<grad f x grad g, n>`` from the
        piecewise-linear gradients and the outward face normals (for display and comparison).

    Raises
    ------
    ValueError
        If the mesh, ``f`` or ``g`` is malformed.

    Examples
    --------
    On the unit sphere the set of ``z`` and ``x`` is the great circle ``y = 0`` (the mesh is
    turned a little so that no vertex ties, see the module docstring).

    >>> import numpy as np
    >>> from eigengrad import mesh_topology, shapes
    >>> v, f = shapes.icosphere(3)
    >>> c, s = np.cos(0.1), np.sin(0.1)
    >>> w = v @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T
    >>> js = mesh_topology.mesh_jacobi_set(w, f, w[:, 2], w[:, 0])
    >>> js.edges.shape[1], bool(np.abs(w[js.indices, 1]).max() < 0.1), len(js.polylines)
    (2, True, 1)
    """
    v, tri = _check_mesh(vertices, faces)
    n = v.shape[0]
    fv = _single(f, n, "f")
    gv = _single(g, n, "g")
    normals = mesh_vertex_normals(v, tri)
    grads = mesh_gradient(v, tri, np.stack([fv, gv], axis=1))
    kappa = np.einsum("ij,ij->i", np.cross(grads[:, 0], grads[:, 1]), normals)
    if np.ptp(fv) == 0 or np.ptp(gv) == 0:
        empty = JacobiSet.empty(kappa)
        empty.edges = np.zeros((0, 2), dtype=np.int64)
        return empty
    edges, opposite, counts = mesh_edges(tri)
    interior = counts == 2
    e, o = edges[interior], opposite[interior]
    a, b, c, d = e[:, 0], e[:, 1], o[:, 0], o[:, 1]
    wf = gv[b] - gv[a]
    wg = -(fv[b] - fv[a])

    def h(x):
        return wf * fv[x] + wg * gv[x]

    ha, hc, hd = h(a), h(c), h(d)
    # Both ends of the edge share one value of h; ties with the link are broken by index
    # against the edge's lower vertex a.
    c_up = (hc > ha) | ((hc == ha) & (c > a))
    d_up = (hd > ha) | ((hd == ha) & (d > a))
    level = (wf == 0) & (wg == 0)  # f and g both constant along the edge: h vanishes
    in_set = (c_up == d_up) & ~level
    jedges = e[in_set]
    mask = np.zeros(n, dtype=bool)
    mask[jedges.ravel()] = True
    idx = np.flatnonzero(mask)
    return JacobiSet(idx, v[idx], kappa, mask, chain_edges(jedges), jedges)


def _single(f, n, name):
    a, single = validation.check_function(f, n, name)
    if not single:
        raise ValueError(f"{name} must be one function of shape ({n},), got shape {np.shape(f)}")
    return a[:, 0]
