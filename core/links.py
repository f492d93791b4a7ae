"""Links of vertices: the fan of triangles around each point, and the piecewise-linear index there.

A fan is a list of triangles ``(centre, a, b)``; the edge ``(a, b)`` is in the link of ``centre``.
On a triangle mesh every face gives one triangle to each of its corners. On a point cloud each
point gets the fan of its tangent-plane Delaunay neighbours: its k nearest neighbours projected
on its tangent plane, kept when they share a Delaunay edge with it there and it with them in
theirs (or in either's, if each is among the other's candidates), joined in angular order;
where two such edges cross, the Delaunay flip rule keeps one. Points whose k nearest neighbours
do not settle their fan get wider candidates, and the few regions where neighbouring fans still
disagree are mended, so that the fans form one triangulation (on points in a plane, the
Delaunay triangulation away from the border; tests/test_links.py holds them to
scipy.spatial.Delaunay and checks their invariants; benchmarks/results_links.md compares them
with potpourri3d's local triangulation), closed wherever the surface is. On noisy clouds the
fans are built on :func:`fan_geometry`, the points moved onto planes fitted to wider
neighbourhoods (benchmarks/results_fans.md: one closed surface of the right Euler
characteristic on noisy real clouds).

The index (Banchoff 1967): walking around the link of ``p``, ``f - f(p)`` changes sign ``2 m``
times; ``m = 0`` is a minimum or a maximum, ``m = 1`` a regular point, ``m >= 2`` a saddle of
multiplicity ``m - 1``. It only compares values (ties broken by index, a simulated
perturbation), so it is unit-free, and on a closed triangulated surface
``#max - sum(saddle multiplicities) + #min`` is exactly its Euler characteristic.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .neighbors import knn, project_to_frames, tangent_frames

__all__ = ["Fans", "mesh_edges", "mesh_fans", "tangent_fans", "fan_geometry", "link_index"]

#: Points per block in :func:`tangent_fans` (its arrays are (block, k, k)).
_BLOCK = 32768
#: At most this many rounds of removing crossing edges (benchmarks/RESULTS.md, "Fans").
_PASSES = 8
#: Points whose k candidates were not enough are redone from 2 k, then 4 k candidates.
_WIDEN = (2, 4)
#: Neighbours of the planes :func:`fan_geometry` fits (benchmarks/results_fans.md).
FRAME_K = 40
#: A triangle is kept only if its plane is within this many degrees of each corner's tangent plane.
MAX_TILT = 60.0
#: Pieces of the surface with fewer than this share of the largest piece's points are let go.
PIECE = 0.05
#: Holes of at most this many sides are closed even where the corners' own fans are open.
SMALL_HOLE = 10
#: Slack of the empty-circle test (the circle centre's offset along the bisector, in units of
#: the edge length) below which a tie is taken as Delaunay.
_TIE = 1e-9


@dataclass
class Fans:
    """Triangles around each point.

    Attributes
    ----------
    centre : (t,) int array
        The point whose fan holds triangle ``(centre, a, b)``.
    a : (t,) int array
        First link vertex of the triangle.
    b : (t,) int array
        Second link vertex: ``(a, b)`` is a link edge of ``centre``.
    closed : (n,) bool array
        The link of the point is one closed cycle (False on a boundary, at a non-manifold
        vertex, or where a cloud's neighbours leave a gap of half a turn or more).

    Examples
    --------
    >>> import numpy as np
    >>> fans = mesh_fans(np.array([[0, 1, 2]]), 3)      # one triangle: three open fans
    >>> fans.centre.tolist(), fans.closed.tolist()
    ([0, 1, 2], [False, False, False])
    """

    centre: np.ndarray
    a: np.ndarray
    b: np.ndarray
    closed: np.ndarray


def mesh_edges(faces: np.ndarray):
    """Unique edges and, for each, the vertices opposite it.

    Parameters
    ----------
    faces : (m, 3) int array
        Vertex indices of the triangles.

    Returns
    -------
    edges : (e, 2) int array
        ``edges[:, 0] < edges[:, 1]``, sorted.
    opposite : (e, 2) int array
        The opposite vertex in each of the (at most two) triangles; -1 where the edge is on
        the boundary.
    face_count : (e,) int array
        Number of triangles on each edge.

    Examples
    --------
    >>> import numpy as np
    >>> edges, opposite, count = mesh_edges(np.array([[0, 1, 2], [0, 2, 3]]))
    >>> edges.tolist(), count.tolist()
    ([[0, 1], [0, 2], [0, 3], [1, 2], [2, 3]], [1, 2, 1, 1, 1])
    >>> sorted(opposite[1].tolist())               # edge 0-2 is opposite 1 and 3
    [1, 3]
    """
    f = np.asarray(faces, dtype=np.int64)
    half = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    opp = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    key = np.sort(half, axis=1)
    edges, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    order = np.argsort(inverse, kind="stable")
    first = np.zeros(edges.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=first[1:])
    opposite = np.full((edges.shape[0], 2), -1, dtype=np.int64)
    opposite[:, 0] = opp[order[first[:-1]]]
    two = counts >= 2
    opposite[two, 1] = opp[order[first[:-1][two] + 1]]
    return edges, opposite, counts


def mesh_fans(faces: np.ndarray, n: int) -> Fans:
    """The fans of a triangle mesh with ``n`` vertices; closed at interior 2-manifold vertices.

    Parameters
    ----------
    faces : (m, 3) int array
        Vertex indices of the triangles.
    n : int
        Number of vertices.

    Returns
    -------
    Fans
        Three triangles per face, one per corner.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> v, f = shapes.icosphere(1)
    >>> fans = mesh_fans(f, v.shape[0])
    >>> fans.centre.shape, bool(fans.closed.all())
    ((240,), True)
    """
    tri = np.asarray(faces, dtype=np.int64)
    edges, _, counts = mesh_edges(tri)
    boundary = np.zeros(n, dtype=bool)
    boundary[edges[counts != 2].ravel()] = True
    centre = tri.ravel()
    degree = np.bincount(centre, minlength=n)
    # A closed 2-manifold vertex has as many link edges as neighbours (one cycle).
    neighbours = np.bincount(edges.ravel(), minlength=n)
    closed = (degree == neighbours) & ~boundary & (degree >= 3)
    return Fans(centre, tri[:, [1, 2, 0]].ravel(), tri[:, [2, 0, 1]].ravel(), closed)


def _delaunay_neighbours(uv: np.ndarray) -> np.ndarray:
    """(c, k) bool: which offsets ``uv`` (c, k, 2) share a Delaunay edge with the origin.

    ``q`` does when some circle through 0 and ``q`` has no other point strictly inside. Its
    centres are ``q / 2 + s q_perp``; a point ``r`` is inside when ``s (r . q_perp) > b_r`` with
    ``b_r = (|r|^2 - r . q) / 2``, so an empty circle exists when these half-lines in ``s``
    leave an interval. Ties (cocircular points, as on a square grid) and near-ties count as
    Delaunay, so that both diagonals of such a quad are taken and :func:`_crossing_edges` keeps
    one by a rule every corner applies alike (a strict test, decided differently in different
    tangent planes, could leave a quad with no diagonal).
    """
    c, k, _ = uv.shape
    q_perp = np.stack([-uv[..., 1], uv[..., 0]], axis=-1)
    slope = np.einsum("crd,cqd->cqr", uv, q_perp)
    bound = 0.5 * ((uv * uv).sum(-1)[:, None, :] - np.einsum("crd,cqd->cqr", uv, uv))
    other = ~np.eye(k, dtype=bool)[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = bound / slope
    upper = np.where((slope > 0) & other, ratio, np.inf).min(axis=-1)
    lower = np.where((slope < 0) & other, ratio, -np.inf).max(axis=-1)
    blocked = ((slope == 0) & (bound < 0) & other).any(axis=-1)  # r strictly between 0 and q
    return (lower <= upper + _TIE) & ~blocked


def _edge_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """One integer per undirected edge ``a - b`` of an ``n``-point set: ``min * n + max``."""
    return np.minimum(a, b) * n + np.maximum(a, b)


def _angle_at(apex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Angle at ``apex`` between the directions to ``x`` and ``y`` (rows of (c, 3) arrays)."""
    a, b = x - apex, y - apex
    cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _angular_order(ring: np.ndarray, angle: np.ndarray):
    """Slots of each ring in angular order, with the next and previous slot (wrapping)."""
    n, k = ring.shape
    order = np.argsort(np.where(ring, angle, np.inf), axis=1)
    m = ring.sum(axis=1)
    slots = np.arange(k)[None, :]
    following = np.where(slots + 1 < m[:, None], np.roll(order, -1, axis=1), order[:, :1])
    last = np.take_along_axis(order, np.maximum(m - 1, 0)[:, None], axis=1)
    previous = np.where(slots == 0, last, np.roll(order, 1, axis=1))
    return order, following, previous, slots < m[:, None], m


def _crossing_edges(points, frames, neighbor_idx, ring, angle) -> np.ndarray:
    """Keys ``min * n + max`` of the edges to drop where two kept edges cross.

    Near-cocircular quadruples can be split one way in one corner's tangent plane and the other
    way in another's, so that both diagonals of a quad survive. With ``b, c, d`` consecutive in
    the ring of ``p`` and ``b - d`` an edge, the edges ``p - c`` and ``b - d`` cross when ``c``
    lies beyond the line ``b d``. The Delaunay flip rule decides which stays, from 3-d angles
    only, in an order fixed by the indices, so every corner takes the same decision: ``p c`` stays
    when the angles opposite it (at b and d) sum to less than those opposite ``b d``.
    """
    n = neighbor_idx.shape[0]
    order, following, previous, used, m = _angular_order(ring, angle)
    rows = np.arange(n)[:, None]
    centre = np.broadcast_to(rows, ring.shape)
    edges = np.unique(_edge_keys(centre, neighbor_idx, n)[ring])
    slot = used & (m[:, None] >= 3)
    p = centre[slot]
    c = neighbor_idx[rows, order][slot]
    b = neighbor_idx[rows, previous][slot]
    d = neighbor_idx[rows, following][slot]
    cand = (b != d) & np.isin(_edge_keys(b, d, n), edges)
    if not cand.any():
        return np.zeros(0, dtype=np.int64)
    p, b, c, d = p[cand], b[cand], c[cand], d[cand]
    uv = project_to_frames(points[np.stack([b, c, d], axis=1)] - points[p][:, None, :], frames[p])
    line = uv[:, 2] - uv[:, 0]

    def side(x):
        w = x - uv[:, 0]
        return line[:, 0] * w[:, 1] - line[:, 1] * w[:, 0]

    beyond = side(uv[:, 1]) * side(np.zeros_like(uv[:, 1])) < 0
    p, b, c, d = p[beyond], b[beyond], c[beyond], d[beyond]
    p, c = np.minimum(p, c), np.maximum(p, c)
    b, d = np.minimum(b, d), np.maximum(b, d)
    x = points
    opposite_pc = _angle_at(x[b], x[p], x[c]) + _angle_at(x[d], x[p], x[c])
    opposite_bd = _angle_at(x[p], x[b], x[d]) + _angle_at(x[c], x[b], x[d])
    keep_pc = (opposite_pc < opposite_bd) | ((opposite_pc == opposite_bd) & (p < b))
    loser = np.where(keep_pc, b * n + d, p * n + c)
    winner = np.where(keep_pc, p * n + c, b * n + d)
    # An edge that loses elsewhere does not remove its rival now (both would go); the next
    # round, without it, decides again.
    settled = ~np.isin(winner, loser)
    return np.unique(loser[settled] if settled.any() else loser)


def _rings(points, frames, rows, candidates):
    """Tangent-plane Delaunay neighbours of ``rows`` among ``candidates`` (r, K), their angles,
    and whether the candidates were enough.

    They were when the fan closes and every circle through the point and two consecutive
    neighbours (the empty circles of its Delaunay triangles) has a diameter below the distance
    to the farthest candidate, so that no point beyond the candidates can fall inside one.
    """
    r, K = candidates.shape
    ring = np.zeros((r, K), dtype=bool)
    angle = np.zeros((r, K))
    sure = np.zeros(r, dtype=bool)
    block = max(256, _BLOCK * 100 // (K * K))
    for start in range(0, r, block):
        part = slice(start, min(start + block, r))
        nb = candidates[part]
        uv = project_to_frames(points[nb] - points[rows[part]][:, None, :], frames[rows[part]])
        ring[part] = _delaunay_neighbours(uv)
        angle[part] = np.arctan2(uv[..., 1], uv[..., 0])
        order, following, _, used, m = _angular_order(ring[part], angle[part])
        local = np.arange(nb.shape[0])[:, None]
        ua, ub = uv[local, order], uv[local, following]
        turn = ua[..., 0] * ub[..., 1] - ua[..., 1] * ub[..., 0]
        # A straight border (consecutive neighbours half a turn apart) is open, to rounding.
        closed = (m >= 3) & np.all(~used | (turn > _TIE * np.linalg.norm(ua, axis=-1)
                                             * np.linalg.norm(ub, axis=-1)), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            diameter = (np.linalg.norm(ua, axis=-1) * np.linalg.norm(ub, axis=-1)
                        * np.linalg.norm(ua - ub, axis=-1) / np.abs(turn))
        reach = np.where(used, diameter, 0.0).max(axis=1)
        farthest = np.linalg.norm(points[nb[:, -1]] - points[rows[part]], axis=1)
        sure[part] = closed & (reach < farthest)
    return ring, angle, sure


def tangent_fans(points: np.ndarray, frames: np.ndarray, neighbor_idx: np.ndarray, tree=None,
                 mend: bool = True) -> Fans:
    """The fans of a point cloud from tangent-plane Delaunay neighbours (module docstring).

    Parameters
    ----------
    points : (n, 3) array
        Positions.
    frames : (n, 3, 3) array
        Tangent frames (columns 0, 1 span the plane).
    neighbor_idx : (n, k) int array
        The candidates for each point's link, nearest first.
    tree : scipy.spatial.cKDTree, optional
        Of ``points``; with it, the points whose k candidates were not enough (their fan is
        open, or one of its empty circles reaches beyond the k-th neighbour, as in clumpy
        random samplings) are redone from ``2 k``, and those still unsure from ``4 k``.
    mend : bool
        Make the fans one triangulation (:func:`_mend`); False gives each point's own fan.

    Returns
    -------
    Fans
        One triangle per pair of angularly consecutive neighbours. ``q`` is a neighbour of
    ``p`` when the two are each other's candidates and either is a Delaunay neighbour of the
    other in its own tangent plane; of two such edges that cross (the diagonals of a nearly
    cocircular quad, split differently in different planes) the Delaunay flip rule keeps one.
    A point is closed when it has at least three neighbours and every angle between consecutive
    ones is below pi. With ``mend``, the result is one triangulation (each triangle in the fans
    of its three corners; ``tests/test_links.py`` checks it on samplings of the sphere).

    Examples
    --------
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry
    >>> v, f = shapes.icosphere(2)
    >>> geom = point_geometry(v)
    >>> fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
    >>> mesh = mesh_fans(f, v.shape[0])               # the icosphere's own 1-rings
    >>> def triangles(fans):
    ...     return {(c, frozenset((a, b))) for c, a, b in zip(fans.centre.tolist(), fans.a.tolist(), fans.b.tolist())}
    >>> triangles(fans) == triangles(mesh)
    True
    """
    n, k = neighbor_idx.shape
    k_nearest, nearest = k, neighbor_idx
    ring, angle, sure = _rings(points, frames, np.arange(n), neighbor_idx)
    for widen in _WIDEN:
        redo = np.flatnonzero(~sure)
        wide = min(widen * k_nearest, n - 1)
        if tree is None or redo.size == 0 or wide <= k:
            break
        _, found = knn(points, wide, tree, rows=redo)
        ring_r, angle_r, sure[redo] = _rings(points, frames, redo, found)
        neighbor_idx = np.pad(neighbor_idx, ((0, 0), (0, wide - k)), constant_values=-1)
        ring = np.pad(ring, ((0, 0), (0, wide - k)))
        angle = np.pad(angle, ((0, 0), (0, wide - k)))
        neighbor_idx[redo], ring[redo], angle[redo] = found, ring_r, angle_r
        k = wide
    centre = np.broadcast_to(np.arange(n, dtype=np.int64)[:, None], (n, k))
    # An edge either end sees, between two points that are each other's candidates: where two
    # tangent planes split a quad differently, each diagonal may be seen from one end only.
    valid = neighbor_idx >= 0
    forward = (centre * n + neighbor_idx)[valid]
    back = (neighbor_idx * n + centre)[valid]
    ring[valid] = (ring[valid] | np.isin(back, forward[ring[valid]])) & np.isin(back, forward)
    key = _edge_keys(centre, neighbor_idx, n)
    for _ in range(_PASSES):
        drop = _crossing_edges(points, frames, neighbor_idx, ring, angle)
        if drop.size == 0:
            break
        ring &= ~np.isin(key, drop)
    order, following, _, used, m = _angular_order(ring, angle)
    rows = np.arange(n)[:, None]
    wedge = np.mod(angle[rows, following] - angle[rows, order], 2 * np.pi)
    closed = (m >= 3) & np.all(~used | ((wedge > 0) & (wedge < np.pi - _TIE)), axis=1)
    fans = Fans(centre[used], neighbor_idx[rows, order][used], neighbor_idx[rows, following][used], closed)
    return _mend(fans, points, frames[:, :, 2], nearest) if mend else fans


def fan_geometry(points: np.ndarray, tree, k: int = FRAME_K):
    """Positions and tangent frames to build a cloud's fans on, robust to noise in the positions.

    Each point's frame is the least-squares plane of its ``k`` nearest neighbours (centred on
    their mean), and the point is moved onto that plane along its normal: noise across the
    surface, which makes the fans of neighbours disagree, is taken out, while the neighbours
    (and so the combinatorics the index needs) stay those of the cloud.

    Parameters
    ----------
    points : (n, 3) array
        Positions, any unit.
    tree : scipy.spatial.cKDTree
        Of ``points``.
    k : int
        Neighbours of each plane (at most ``n - 1``).

    Returns
    -------
    positions : (n, 3) array
        The points projected on their planes.
    frames : (n, 3, 3) array
        Columns 0, 1 span the plane, column 2 is its (unoriented) normal.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import cKDTree
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(2000, "uniform", seed=0)
    >>> noisy = p * (1 + 0.01 * np.random.default_rng(0).standard_normal((2000, 1)))
    >>> q, frames = fan_geometry(noisy, cKDTree(noisy))
    >>> bool(np.abs(np.linalg.norm(q, axis=1) - 1).std() < np.abs(np.linalg.norm(noisy, axis=1) - 1).std())
    True
    """
    idx = knn(points, min(k, points.shape[0] - 1), tree)[1]
    frames = tangent_frames(points, idx, center="mean")
    normal = frames[:, :, 2]
    height = np.einsum("nd,nd->n", points - points[idx].mean(axis=1), normal)
    return points - height[:, None] * normal, frames


def _unique_faces(tri: np.ndarray, n: int):
    """Distinct sorted rows of ``tri`` and how often each occurs."""
    tri = np.sort(tri, axis=1)
    if n < 2**21:  # a 1-d unique, several times faster
        _, rows, counts = np.unique((tri[:, 0] * n + tri[:, 1]) * n + tri[:, 2], return_index=True,
                                    return_counts=True)
        return tri[rows], counts
    return np.unique(tri, axis=0, return_counts=True)


def _agreed_faces(faces: np.ndarray, agreed: np.ndarray, n: int) -> np.ndarray:
    """The triangles all three corners list, kept while each edge has at most two of them.

    Where more than two agreed triangles share an edge, those are taken one by one (in index
    order) as long as their edges have room.
    """
    tri = faces[agreed]
    keys = _edge_keys(tri[:, [0, 1, 0]].T.ravel(), tri[:, [1, 2, 2]].T.ravel(), n)
    uniq, inverse, uses = np.unique(keys, return_inverse=True, return_counts=True)
    crowded = (uses[inverse.ravel()] > 2).reshape(3, -1).any(axis=0)
    if not crowded.any():
        return tri
    kept, count = np.unique(keys.reshape(3, -1)[:, ~crowded], return_counts=True)
    room = dict(zip(kept.tolist(), count.tolist()))
    extra = []
    for a, b, c in tri[crowded].tolist():
        sides = (a * n + b, b * n + c, a * n + c)
        if all(room.get(s, 0) < 2 for s in sides):
            for s in sides:
                room[s] = room.get(s, 0) + 1
            extra.append((a, b, c))
    return np.vstack([tri[~crowded], np.asarray(extra, dtype=np.int64).reshape(-1, 3)])


def _manifold_vertices(faces: np.ndarray, n: int, rounds: int = 10) -> np.ndarray:
    """Drop triangles until every vertex's link is one path or cycle.

    The link of a vertex is split into its connected parts (the link edges of its triangles,
    joined where they share a neighbour); where there are several, the triangles of all but the
    largest go.
    """
    for _ in range(rounds):
        m = faces.shape[0]
        if m == 0:
            break
        corner = faces.T.ravel()
        x, y = faces[:, [1, 2, 0]].T.ravel(), faces[:, [2, 0, 1]].T.ravel()
        spokes, inverse = np.unique(np.concatenate([corner * n + x, corner * n + y]), return_inverse=True)
        inverse = inverse.ravel()
        graph = sp.coo_matrix((np.ones(3 * m), (inverse[:3 * m], inverse[3 * m:])), shape=(spokes.size,) * 2)
        part = connected_components(graph, directed=False)[1][inverse[:3 * m]]
        width = np.int64(part.max() + 1)
        parts, part_of, size = np.unique(corner * width + part, return_inverse=True, return_counts=True)
        part_of = part_of.ravel()
        vertex = parts // width
        if np.all(vertex[1:] != vertex[:-1]):
            break
        # The largest part of each vertex stays.
        order = np.lexsort((-size, vertex))
        largest = np.zeros(parts.size, dtype=bool)
        largest[order[np.r_[True, vertex[order[1:]] != vertex[order[:-1]]]]] = True
        faces = faces[largest[part_of].reshape(3, m).all(axis=0)]
    return faces


def _boundary_loops(faces: np.ndarray, n: int):
    """The cycles of edges in one triangle only, and the keys of all edges.

    On a surface whose vertices are manifold every boundary vertex has two boundary edges, so
    the boundary is a set of simple cycles.
    """
    keys, uses = np.unique(_edge_keys(faces[:, [0, 1, 0]].ravel(), faces[:, [1, 2, 2]].ravel(), n),
                           return_counts=True)
    border = keys[uses == 1]
    around: dict[int, list[int]] = {}
    for u, v in zip((border // n).tolist(), (border % n).tolist()):
        around.setdefault(u, []).append(v)
        around.setdefault(v, []).append(u)
    loops, seen = [], set()
    for start in around:
        if start in seen:
            continue
        loop, previous, here, step = [start], -1, start, -1
        seen.add(start)
        while len(around[here]) == 2:
            step = around[here][0] if around[here][0] != previous else around[here][1]
            if step == start or step in seen:
                break
            loop.append(step)
            seen.add(step)
            previous, here = here, step
        if step == start and len(loop) >= 3:
            loops.append(loop)
    return loops, set(keys.tolist())


def _fill_hole(loop: list, points: np.ndarray, edges: set, faces: set, n: int):
    """Triangles across a hole: ears cut by the shortest new edge, never one already there.

    Returns the triangles and what is left of the loop when no ear can be cut (empty when the
    hole was closed).
    """
    size = len(loop)
    before = [(i - 1) % size for i in range(size)]
    after = [(i + 1) % size for i in range(size)]
    alive, version = [True] * size, [0] * size
    heap: list = []

    def offer(i):
        gap = points[loop[before[i]]] - points[loop[after[i]]]
        heapq.heappush(heap, (float(gap @ gap), i, version[i]))

    for i in range(size):
        offer(i)
    out, left = [], size
    while left > 3 and heap:
        _, i, v = heapq.heappop(heap)
        if not alive[i] or v != version[i]:
            continue
        a, c = loop[before[i]], loop[after[i]]
        key = min(a, c) * n + max(a, c)
        if key in edges:
            continue
        out.append((a, loop[i], c))
        edges.add(key)
        alive[i] = False
        left -= 1
        after[before[i]], before[after[i]] = after[i], before[i]
        for j in (before[i], after[i]):
            version[j] += 1
            offer(j)
    i = alive.index(True)
    rest = []
    for _ in range(left):
        rest.append(loop[i])
        i = after[i]
    if left == 3:
        a, b, c = sorted(rest)
        if (a * n + b) * n + c not in faces:
            out.append((a, b, c))
            rest = []
    return out, rest


def _hub(rest: list, points: np.ndarray, free: np.ndarray, neighbor_idx: np.ndarray):
    """Close a hole no ear can cut with a fan from a point of no triangle among its neighbours."""
    candidates = np.unique(neighbor_idx[rest].ravel())
    candidates = candidates[(candidates >= 0)]
    candidates = candidates[free[candidates]]
    if candidates.size == 0:
        return []
    centre = points[rest].mean(axis=0)
    hub = int(candidates[np.argmin(((points[candidates] - centre) ** 2).sum(axis=1))])
    free[hub] = False
    return [(hub, rest[i], rest[(i + 1) % len(rest)]) for i in range(len(rest))]


def _insert_points(faces: np.ndarray, points: np.ndarray, lonely: np.ndarray, neighbor_idx: np.ndarray):
    """Put each point of no triangle into the nearest triangle at one of its neighbours, split
    in three (which keeps the surface and its Euler characteristic); rounds of one point per
    triangle until none is left. Points none of whose neighbours is on the surface (a small
    piece let go) take the nearest point that is."""
    n, k = neighbor_idx.shape
    todo = lonely
    while todo.size:
        held = np.zeros(n, dtype=bool)
        held[faces.ravel()] = True
        stranded = todo[~held[neighbor_idx[todo]].any(axis=1)]
        if stranded.size == todo.size:
            on_surface = np.flatnonzero(held)
            nearest = on_surface[cKDTree(points[on_surface]).query(points[stranded])[1]]
            neighbor_idx = neighbor_idx.copy()
            neighbor_idx[stranded, 0] = nearest
        corner = faces.ravel()
        order = np.argsort(corner, kind="stable")
        start = np.searchsorted(corner[order], np.arange(n + 1))
        point = np.repeat(todo, k)
        near = neighbor_idx[todo].ravel()
        point, near = point[near >= 0], near[near >= 0]
        count = start[near + 1] - start[near]
        point = np.repeat(point, count)
        first = np.repeat(start[near] - np.cumsum(count) + count, count) + np.arange(count.sum())
        face = order[first] // 3
        if face.size == 0:
            break
        gap = ((points[faces[face]].mean(axis=1) - points[point]) ** 2).sum(axis=1)
        best = np.lexsort((gap, point))
        best = best[np.r_[True, point[best[1:]] != point[best[:-1]]]]
        face, rows = np.unique(face[best], return_index=True)  # one point per triangle a round
        point = point[best][rows]
        a, b, c = faces[face].T
        keep = np.ones(faces.shape[0], dtype=bool)
        keep[face] = False
        faces = np.vstack([faces[keep], np.column_stack([a, b, point]), np.column_stack([b, c, point]),
                           np.column_stack([c, a, point])])
        todo = np.setdiff1d(todo, point)
    return faces


def _mend(fans: Fans, points: np.ndarray, normals: np.ndarray, neighbor_idx: np.ndarray) -> Fans:
    """Fans as one triangulation, closed wherever the surface is.

    1. Keep the triangles all three corners list, and of those only the ones whose plane is
       within ``MAX_TILT`` of every corner's tangent plane (a triangle across a thin part, or
       between two sheets that nearly touch, stands across them and would make a handle).
    2. Make every edge and vertex manifold (:func:`_agreed_faces`, :func:`_manifold_vertices`);
       pieces of fewer than ``PIECE`` of the largest piece's points are let go.
    3. Close each hole whose corners mostly have closed fans of their own (a true border, as on
       a sheet, has open fans there) or that has at most ``SMALL_HOLE`` sides: ears by the
       shortest new edge, and where none can be cut without repeating an edge, a fan from a
       point of the hole that no triangle holds.
    4. Put every point that no triangle holds into the nearest triangle at its neighbours,
       unless its own fan is open and one of its neighbours is on a border (a sheet's edge).

    Steps 3 and 4 keep each piece's Euler characteristic of a closed surface; a point left in
    no triangle, or on a hole left open, is open and never critical.
    """
    n = fans.closed.shape[0]
    faces, counts = _unique_faces(np.column_stack([fans.centre, fans.a, fans.b]), n)
    x = points[faces]
    plane = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        plane /= np.linalg.norm(plane, axis=1, keepdims=True)
    upright = np.abs(np.einsum("fd,fcd->fc", plane, normals[faces])).min(axis=1) >= np.cos(np.radians(MAX_TILT))
    if np.all(counts == 3) and upright.all():
        return fans
    faces = _manifold_vertices(_agreed_faces(faces, (counts == 3) & upright, n), n)
    if faces.shape[0]:
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
        graph = sp.coo_matrix((np.ones(edges.shape[0]), (edges[:, 0], edges[:, 1])), shape=(n, n))
        piece = connected_components(graph, directed=False)[1]
        size = np.bincount(piece[np.unique(faces)], minlength=n)
        faces = faces[size[piece[faces[:, 0]]] >= PIECE * size.max()]
    loops, edge_keys = _boundary_loops(faces, n)
    face_keys = {(a * n + b) * n + c for a, b, c in np.sort(faces, axis=1).tolist()}
    free = fans.closed.copy()  # a point whose own fan is open lies on a border: it stays there
    free[faces.ravel()] = False
    patches = []
    for loop in loops:
        if len(loop) <= SMALL_HOLE or np.count_nonzero(~fans.closed[loop]) <= len(loop) // 2:
            out, rest = _fill_hole(loop, points, edge_keys, face_keys, n)
            patches += out
            if rest:
                patches += _hub(rest, points, free, neighbor_idx)
    faces = np.vstack([faces, np.asarray(patches, dtype=np.int64).reshape(-1, 3)])
    free[faces.ravel()] = False
    if free.any() and faces.shape[0]:
        faces = _insert_points(faces, points, np.flatnonzero(free), neighbor_idx)
    # Points whose own fans are open (where a thin part leaves gaps) go in too where no
    # neighbour lies on a border.
    held = np.zeros(n, dtype=bool)
    held[faces.ravel()] = True
    if not held.all() and faces.shape[0]:
        keys, uses = np.unique(_edge_keys(faces[:, [0, 1, 0]].ravel(), faces[:, [1, 2, 2]].ravel(), n),
                               return_counts=True)
        border = np.zeros(n, dtype=bool)
        border[keys[uses == 1] // n] = border[keys[uses == 1] % n] = True
        lonely = np.flatnonzero(~held)
        inside = ~(border[neighbor_idx[lonely]] & (neighbor_idx[lonely] >= 0)).any(axis=1)
        faces = _insert_points(faces, points, lonely[inside], neighbor_idx)
    return mesh_fans(faces, n)


def _above(values: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``values[a] > values[b]`` with ties broken by index (simulated perturbation)."""
    va, vb = values[a], values[b]
    return (va > vb) | ((va == vb) & (a > b))


def link_index(values: np.ndarray, fans: Fans):
    """Piecewise-linear critical points of ``values`` from the sign changes around each link.

    Parameters
    ----------
    values : (n,) array
        Any units (only compared).
    fans : Fans
        The triangles around each point (:func:`mesh_fans` or :func:`tangent_fans`).

    Returns
    -------
    labels : (n,) int array
        0 regular (or not closed), 1 minimum, 2 saddle, 3 maximum.
    multiplicity : (n,) int array
        1 for extrema and simple saddles, ``m - 1`` for ``2 m`` changes.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> v, f = shapes.icosphere(2)
    >>> labels, _ = link_index(v[:, 2], mesh_fans(f, v.shape[0]))   # the height on the sphere
    >>> sorted(labels[labels > 0].tolist())                       # one minimum, one maximum
    [1, 3]
    """
    n = values.shape[0]
    a_up = _above(values, fans.a, fans.centre)
    b_up = _above(values, fans.b, fans.centre)
    # Each link edge whose ends lie on different sides is one sign change.
    changes = np.bincount(fans.centre, weights=a_up != b_up, minlength=n).astype(np.int64)
    higher = np.bincount(fans.centre, weights=a_up, minlength=n)
    degree = np.bincount(fans.centre, minlength=n)
    labels = np.zeros(n, dtype=np.int64)
    extremum = fans.closed & (changes == 0)
    labels[extremum & (higher == degree)] = 1
    labels[extremum & (higher == 0)] = 3
    saddle = fans.closed & (changes >= 4)
    labels[saddle] = 2
    multiplicity = np.zeros(n, dtype=np.int64)
    multiplicity[labels > 0] = 1
    multiplicity[saddle] = changes[saddle] // 2 - 1
    return labels, multiplicity
