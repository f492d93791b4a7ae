"""Jacobi sets of two functions on a point cloud (paper section 4, figures 5 and 6).

``kappa(x) = <grad f x grad g, n_x>`` vanishes where the two gradients are parallel; a point is
in the Jacobi set when kappa changes sign between it and one of its k nearest neighbours and it
is the one of the pair nearer to the zero (``|kappa|`` not larger than the neighbour's). The
second condition keeps one side of each sign change, so the set is about a spacing wide instead
of a band on both sides of the curve; ``benchmarks/applications.py`` measures both. A point
where kappa vanishes (to rounding) belongs to the set when its neighbours take both signs.

The sign of kappa depends on the orientation of the normal, so normals must agree over the
whole cloud: a mesh basis takes them from its faces, a point cloud orients its tangent-frame
normals by propagation (:func:`eigengrad.normals.orient_normals`), outwards on closed surfaces.
Points where ``|kappa|`` is at rounding level relative to ``|grad f| |grad g|`` count as zero
(no sign), so that ``f = g`` or a constant gives an empty set rather than noise.

``polylines`` orders the set for drawing (curves in Blender, a LineSet in Open3D): the points of
each connected piece are joined by a minimum spanning tree, and its longest path is one
polyline, closed (first index repeated at the end) when its ends are neighbours; points far
from every polyline start new pieces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

from . import validation
from .gradient import gradient_and_scale, neighbour_count, pose_neighbourhoods
from .normals import mesh_vertex_normals, orient_normals
from .scale import ScaleEstimate
from .solvers.threads import with_limited_blas

__all__ = ["JacobiSet", "jacobi_set", "chain_edges", "order_polylines", "ZERO_KAPPA"]

#: ``|kappa| <= ZERO_KAPPA |grad f| |grad g|`` has no sign (parallel to rounding).
ZERO_KAPPA = 1e-9


@dataclass
class JacobiSet:
    """The Jacobi set of two functions.

    Parameters
    ----------
    indices : ndarray, shape (j,)
        int, the points in the set.
    positions : ndarray, shape (j, 3)
        Their positions (on the pose used).
    kappa : ndarray, shape (n,)
        ``<grad f x grad g, n>`` at every point, in the units of f times g per unit length squared.
    mask : ndarray, shape (n,)
        bool, membership of every point.
    polylines : list of ndarray, optional
        int index arrays, the set ordered along its pieces for drawing; a closed polyline repeats
        its first index at the end.
    edges : ndarray, shape (e, 2), optional
        int mesh edges in the set (mesh reference only), else None.
    scale : ScaleEstimate or None, optional
        The ScaleEstimate the adaptive default inferred for f and g (None for an explicit K1 and
        for the mesh reference).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad.jacobi import JacobiSet
    >>> js = JacobiSet.empty(np.zeros(5))
    >>> len(js), js.mask.shape, js.polylines
    (0, (5,), [])
    """

    indices: np.ndarray
    positions: np.ndarray
    kappa: np.ndarray
    mask: np.ndarray
    polylines: list = field(default_factory=list)
    edges: np.ndarray | None = None
    scale: ScaleEstimate | None = None

    @classmethod
    def empty(cls, kappa: np.ndarray, scale: ScaleEstimate | None = None) -> "JacobiSet":
        n = kappa.shape[0]
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), kappa, np.zeros(n, bool), [],
                   None, scale)

    def __len__(self) -> int:
        return int(self.indices.shape[0])


def chain_edges(edges: np.ndarray) -> list:
    """Split a graph given by its edges into polylines between vertices of degree != 2, and cycles.

    Parameters
    ----------
    edges : array_like, shape (e, 2)
        int vertex pairs.

    Returns
    -------
    list of ndarray
        int vertex arrays; a cycle repeats its first vertex at the end.

    Examples
    --------
    >>> from eigengrad import jacobi
    >>> [c.tolist() for c in jacobi.chain_edges([[0, 1], [1, 2], [2, 3], [5, 6], [6, 7], [7, 5]])]
    [[0, 1, 2, 3], [5, 6, 7, 5]]
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if edges.shape[0] == 0:
        return []
    adjacency: dict[int, list[tuple[int, int]]] = {}
    for e, (a, b) in enumerate(edges.tolist()):
        adjacency.setdefault(a, []).append((b, e))
        adjacency.setdefault(b, []).append((a, e))
    used = np.zeros(edges.shape[0], dtype=bool)
    lines = []

    def walk(start, first_edge, nxt):
        line = [start, nxt]
        used[first_edge] = True
        cur = nxt
        while len(adjacency[cur]) == 2:
            (n1, e1), (n2, e2) = adjacency[cur]
            step = (n1, e1) if not used[e1] else (n2, e2)
            if used[step[1]]:
                break
            used[step[1]] = True
            cur = step[0]
            line.append(cur)
        return np.array(line, dtype=np.int64)

    for vertex, nbrs in adjacency.items():  # open chains start at ends and branch points
        if len(nbrs) != 2:
            for nxt, e in nbrs:
                if not used[e]:
                    lines.append(walk(vertex, e, nxt))
    for e in np.flatnonzero(~used):  # what is left are cycles of degree-2 vertices
        if not used[e]:
            a, b = edges[e]
            lines.append(walk(int(a), int(e), int(b)))
    return lines


def order_polylines(points: np.ndarray, members: np.ndarray, link_radius: float) -> list:
    """Order the points ``members`` into polylines for drawing.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    members : array_like, shape (j,)
        Indices of the points to order.
    link_radius : float
        Points closer than this are joined (a few spacings), in the points' units.

    Returns
    -------
    list of ndarray
        int arrays of point indices; closed polylines repeat their first index at the end.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import jacobi
    >>> t = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    >>> circle = np.stack([np.cos(t), np.sin(t), 0 * t], axis=1)  # neighbours 0.31 apart
    >>> lines = jacobi.order_polylines(circle, np.arange(20), 0.5)
    >>> len(lines), len(lines[0]), bool(lines[0][0] == lines[0][-1])  # one closed loop
    (1, 21, True)
    """
    members = np.asarray(members, dtype=np.int64)
    if members.size < 2:
        return [members.copy()] if members.size else []
    from scipy.spatial import cKDTree

    lines = []
    remaining = members
    while remaining.size >= 2:
        q = points[remaining]
        pairs = cKDTree(q).query_pairs(link_radius, output_type="ndarray")
        if pairs.shape[0] == 0:
            break
        d = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1) + 1e-12 * link_radius
        m = remaining.size
        graph = sp.coo_matrix((d, (pairs[:, 0], pairs[:, 1])), shape=(m, m)).tocsr()
        tree = csgraph.minimum_spanning_tree(graph)
        tree = tree + tree.T
        n_pieces, piece = csgraph.connected_components(tree, directed=False)
        covered = np.zeros(m, dtype=bool)
        for c in range(n_pieces):
            local = np.flatnonzero(piece == c)
            if local.size < 2:
                covered[local] = True
                continue
            # The tree's longest path: farthest from any node, then farthest from that.
            d1 = csgraph.dijkstra(tree, indices=local[0])
            end_a = local[np.argmax(np.where(np.isfinite(d1[local]), d1[local], -1))]
            d2, pred = csgraph.dijkstra(tree, indices=end_a, return_predecessors=True)
            end_b = local[np.argmax(np.where(np.isfinite(d2[local]), d2[local], -1))]
            path = [end_b]
            while path[-1] != end_a:
                path.append(pred[path[-1]])
            path = np.array(path[::-1], dtype=np.int64)
            if path.size > 2 and np.linalg.norm(q[path[0]] - q[path[-1]]) < link_radius:
                path = np.append(path, path[0])
            lines.append(remaining[path])
            # Points of the piece within the link radius of the path are drawn by it.
            near = cKDTree(q[path]).query(q[local], k=1)[0] < link_radius
            covered[local[near]] = True
        if covered.all():
            break
        nxt = remaining[~covered]
        if nxt.size == remaining.size:
            break
        remaining = nxt
    return lines


def _resolve_normals(basis, geom_points, normals):
    """Given normals (normalised), a mesh basis' face normals on the pose, or None."""
    n = basis.n_points
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != (n, 3) or not np.isfinite(nrm).all():
            raise ValueError(f"normals must be a finite ({n}, 3) array, got shape {nrm.shape}")
        length = np.linalg.norm(nrm, axis=1)
        if np.any(length == 0):
            raise ValueError(f"normals contain {int(np.count_nonzero(length == 0))} zero vectors")
        return nrm / length[:, None]
    if basis.faces is not None:
        return mesh_vertex_normals(geom_points, basis.faces)
    return None


@with_limited_blas
def jacobi_set(basis, f, g, n_function=None, k: int | None = None, points=None, normals=None) -> JacobiSet:
    """The Jacobi set of ``f`` and ``g`` from their eigen-gradients.

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    f : array_like, shape (n,)
        The first function's values at the basis' points.
    g : array_like, shape (n,)
        The second function's values at the basis' points.
    n_function : int or None, optional
        K1 for both functions; fewer simplify the set. Default ``None``: the adaptive scale of
        :func:`eigengrad.eigen_gradient`, inferred for each function from its noise.
    k : int or None, optional
        Neighbours of the gradient fits and of the sign-change test. None: the paper's 10 for
        the test, the gradient's own default for the fits (:func:`eigengrad.eigen_gradient`).
    points : array_like, shape (n, 3), optional
        Positions of a deformed (isometric) pose; the basis is reused.
    normals : array_like, shape (n, 3), optional
        Consistently oriented normals; default: from the faces of a mesh basis, else the pose's
        tangent-frame normals oriented by propagation (outwards when closed).

    Returns
    -------
    JacobiSet
        Empty when f or g is constant.

    Raises
    ------
    ValueError
        If f, g, ``n_function`` or ``normals`` is malformed.

    Examples
    --------
    On the unit sphere ``kappa`` of ``z`` and ``x`` is ``y``: the set is the great circle ``y = 0``.

    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import jacobi, shapes
    >>> v, _ = shapes.icosphere(3)
    >>> basis = eg.SpectralBasis.from_points(v, n_eigs=16)
    >>> js = jacobi.jacobi_set(basis, v[:, 2], v[:, 0], n_function=4)
    >>> bool(len(js) > 30), bool(np.abs(v[js.indices, 1]).max() < 0.2), len(js.polylines)
    (True, True, 1)
    >>> bool(np.corrcoef(js.kappa, v[:, 1])[0, 1] > 0.99)
    True
    """
    n = basis.n_points
    fa, f_single = validation.check_function(f, n, "f")
    ga, g_single = validation.check_function(g, n, "g")
    if not (f_single and g_single):
        raise ValueError(f"f and g must each be one function of shape ({n},), got {np.shape(f)} and {np.shape(g)}")
    if n_function is not None:
        validation.check_counts(n_function, None, basis.n_eigs)

    geom, idx = pose_neighbourhoods(basis, neighbour_count(k), points)
    both = np.concatenate([fa, ga], axis=1)
    # Default: each function's adaptive scale (eigengrad.scale), as eigen_gradient's.
    grads, inferred = gradient_and_scale(basis, both, n_function=n_function, k=k, points=points)
    nrm = _resolve_normals(basis, geom.points, normals)
    if nrm is None:
        nrm = orient_normals(geom.points, geom.frames[:, :, 2], neighbor_idx=geom.knn_idx)
    kappa = np.einsum("ij,ij->i", np.cross(grads[:, 0], grads[:, 1]), nrm)
    if np.ptp(fa) == 0 or np.ptp(ga) == 0:
        return JacobiSet.empty(kappa, inferred)
    scale = np.linalg.norm(grads[:, 0], axis=1) * np.linalg.norm(grads[:, 1], axis=1)
    sign = np.where(np.abs(kappa) <= ZERO_KAPPA * scale, 0.0, np.sign(kappa))
    nbr_sign = sign[idx]
    change = (sign[:, None] * nbr_sign) < 0
    nearer = np.abs(kappa)[:, None] <= np.abs(kappa)[idx]
    # A point where kappa vanishes lies on the set when its neighbours take both signs.
    on_zero = (sign == 0) & np.any(nbr_sign > 0, axis=1) & np.any(nbr_sign < 0, axis=1)
    mask = np.any(change & nearer, axis=1) | on_zero
    members = np.flatnonzero(mask)
    spacing = float(geom.knn_dist[:, : min(idx.shape[1], geom.knn_dist.shape[1])].mean())
    lines = order_polylines(geom.points, members, 2.5 * spacing)
    return JacobiSet(members, geom.points[members], kappa, mask, lines, None, inferred)
