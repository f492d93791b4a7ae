"""Area weights A_j: Voronoi cells in fitted tangent planes (point clouds) and one-third one-ring
areas (meshes).

The Voronoi cell of a point among its neighbours projected on its tangent plane is the
intersection of the half-planes ``x . q_j <= |q_j|^2 / 2`` (q_j the projected neighbour
offsets). Writing each as ``x . a_j <= 1`` with ``a_j = 2 q_j / |q_j|^2``, the cell is the polar
of the convex hull of the a_j, so its vertices are the polars of the hull's edges. The hull of
points sorted by angle around the origin is found for all points at once by deleting reflex
vertices until none is left, which keeps the whole computation vectorised.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .neighbors import project_to_frames

__all__ = ["voronoi_areas", "voronoi_cells", "mesh_vertex_areas", "triangle_areas", "cotan_weights"]

# Cells are closed by a regular polygon with this many sides (see voronoi_areas).
_BOX_DIRECTIONS = 8


def voronoi_areas(points: np.ndarray, tree, frames: np.ndarray, k: int = 16,
                  chunk: int = 65536) -> np.ndarray:
    """Area of each point's Voronoi cell among its neighbours, in its fitted tangent plane.

    A cell computed from the ``k`` nearest neighbours is exact when all its vertices lie within
    half the distance to the k-th neighbour (no farther point can cut it); the few cells that
    fail this are recomputed from 4k neighbours. Cells still open after that belong to boundary
    points of an open surface; they are closed at the point's mean neighbour distance.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    tree : scipy.spatial.cKDTree
        A k-d tree of ``points``.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames (columns 0 and 1 span the plane).
    k : int, optional
        First neighbourhood size.
    chunk : int, optional
        Points handled per batch (bounds the memory).

    Returns
    -------
    areas : ndarray, shape (n,)
        float64, positive, in the points' units squared.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import cKDTree
    >>> from eigengrad import areas, neighbors, shapes
    >>> p = shapes.sample_sphere(500, "uniform", seed=0)
    >>> a = areas.voronoi_areas(p, cKDTree(p), neighbors.normal_frames(p))
    >>> a.shape, bool(a.min() > 0), bool(abs(a.sum() / (4 * np.pi) - 1) < 0.02)
    ((500,), True, True)
    """
    return voronoi_cells(points, tree, frames, k, chunk)[0]


def voronoi_cells(points: np.ndarray, tree, frames: np.ndarray, k: int = 16, chunk: int = 65536):
    """Tangent-plane Voronoi cells: their areas and the finite-volume weights of their edges.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    tree : scipy.spatial.cKDTree
        A k-d tree of ``points``.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames (columns 0 and 1 span the plane).
    k : int, optional
        First neighbourhood size.
    chunk : int, optional
        Points handled per batch (bounds the memory).

    Returns
    -------
    areas : ndarray, shape (n,)
        Cell areas, in the points' units squared, as :func:`voronoi_areas`.
    weights : scipy.sparse.csr_matrix, shape (n, n)
        Symmetric, ``w_ij = l_ij / |q_ij|`` (edge length over the distance in the plane; unit-free)
        averaged over the cells of i and j; the graph Laplacian of these weights over
        ``diag(areas)`` is the classic sparse Voronoi Laplacian, which the eigensolvers use as a
        cheap companion of the Gaussian operator.

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import cKDTree
    >>> from eigengrad import areas, neighbors, shapes
    >>> p = shapes.sample_sphere(500, "uniform", seed=0)
    >>> a, W = areas.voronoi_cells(p, cKDTree(p), neighbors.normal_frames(p))
    >>> W.shape, bool(abs(W - W.T).max() < 1e-12), bool(W.min() >= 0)
    ((500, 500), True, True)
    """
    n = points.shape[0]
    k = min(k, n - 1)
    areas = np.empty(n)
    parts = []
    for lo in range(0, n, chunk):
        rows = np.arange(lo, min(n, lo + chunk))
        areas[rows], edges = _cells_with_security_check(points, tree, frames, rows, k)
        parts.append(edges)
    r = np.concatenate([e[0] for e in parts])
    c = np.concatenate([e[1] for e in parts])
    w = np.concatenate([e[2] for e in parts])
    W = sp.coo_matrix((w, (r, c)), shape=(n, n)).tocsr()
    return areas, (0.5 * (W + W.T)).tocsr()


def _cells_with_security_check(points, tree, frames, rows, k):
    n = points.shape[0]
    dist, idx = tree.query(points[rows], k=k + 1, workers=-1)
    dist, idx = dist[:, 1:], idx[:, 1:]
    local_spacing = dist[:, : min(10, k)].mean(axis=1)
    area, reach, edges = _cells(points, frames, rows, idx, dist, 2.0 * dist[:, -1])
    unsure = reach > 0.5 * dist[:, -1]
    if unsure.any() and k < n - 1:
        r2 = rows[unsure]
        k2 = min(4 * k, n - 1)
        d2, i2 = tree.query(points[r2], k=k2 + 1, workers=-1)
        d2, i2 = d2[:, 1:], i2[:, 1:]
        a2, reach2, edges2 = _cells(points, frames, r2, i2, d2, 2.0 * d2[:, -1])
        still_open = reach2 > 0.5 * d2[:, -1]
        parts = [edges2]
        if still_open.any():
            sub = np.flatnonzero(still_open)
            a2[sub], _, edges3 = _cells(points, frames, r2[sub], i2[sub], d2[sub], local_spacing[unsure][sub])
            open_rows = r2[sub]
            parts = [_drop_rows(edges2, open_rows), edges3]
        area[unsure] = a2
        edges = [np.concatenate(x) for x in zip(_drop_rows(edges, r2), *parts)]
    return area, edges


def _drop_rows(edges, rows):
    keep = ~np.isin(edges[0], rows)
    return [e[keep] for e in edges]


def _cells(points, frames, rows, idx, dist, box_radius):
    """Tangent-plane Voronoi cells of ``rows`` among ``idx``, closed by a box of ``box_radius``.

    Returns the areas, the distance of each cell's farthest vertex from its point, and the
    cell edges shared with real neighbours as (rows, neighbours, l_ij / |q_ij|).
    """
    m, k = idx.shape
    q = project_to_frames(points[idx] - points[rows][:, None, :], frames[rows])  # (m, k, 2)
    q2 = np.einsum("nkj,nkj->nk", q, q)
    # A neighbour straight above the plane projects onto the point: it bounds nothing.
    tiny = q2 <= (1e-8 * dist[:, -1:]) ** 2
    q2 = np.where(tiny, 1.0, q2)
    a = np.where(tiny[..., None], 0.0, 2.0 * q / q2[..., None])
    ang = 2 * np.pi * np.arange(_BOX_DIRECTIONS) / _BOX_DIRECTIONS
    box = np.stack([np.cos(ang), np.sin(ang)], axis=1) / np.cos(np.pi / _BOX_DIRECTIONS)
    a_box = box[None, :, :] / box_radius[:, None, None]
    a = np.concatenate([a, a_box.reshape(m, _BOX_DIRECTIONS, 2)], axis=1)
    valid = np.concatenate([~tiny, np.ones((m, _BOX_DIRECTIONS), bool)], axis=1)

    hull, source = _convex_hull_around_origin(a, valid)  # (m, h, 2) counter-clockwise, padded
    # Cell vertex of hull edge (a_p, a_q): x . a_p = 1 and x . a_q = 1.
    ap, aq = hull, np.roll(hull, -1, axis=1)
    det = ap[..., 0] * aq[..., 1] - ap[..., 1] * aq[..., 0]
    same = np.abs(det) <= 1e-300
    det = np.where(same, 1.0, det)
    verts = np.stack([(aq[..., 1] - ap[..., 1]) / det, (ap[..., 0] - aq[..., 0]) / det], axis=-1)
    verts = _fill_degenerate(verts, same)
    x, y = verts[..., 0], verts[..., 1]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    reach = np.sqrt((x * x + y * y).max(axis=1))
    # The edge of hull point e runs between the vertices of hull edges (e-1, e) and (e, e+1).
    length = np.linalg.norm(verts - np.roll(verts, 1, axis=1), axis=-1)
    real = (source < k) & (length > 0)
    r_local, e = np.nonzero(real)
    col = source[r_local, e]
    nbr = idx[r_local, col]
    weight = length[r_local, e] * 0.5 * np.linalg.norm(a[r_local, col], axis=-1)  # |a| = 2 / |q|
    return area, reach, (rows[r_local], nbr, weight)


def _convex_hull_around_origin(a: np.ndarray, valid: np.ndarray):
    """Convex hull of each row of 2-D points that surround the origin, in angular order.

    Returns an (n, m, 2) array whose rows list the hull vertices counter-clockwise (rows with
    fewer than m vertices repeat their first vertex: zero-length edges), and (n, m) the column
    of ``a`` each hull vertex came from (m for the repeats).
    """
    n, m, _ = a.shape
    theta = np.arctan2(a[..., 1], a[..., 0])
    theta = np.where(valid, theta, np.inf)
    order = np.argsort(theta, axis=1, kind="stable")
    pts = np.take_along_axis(a, order[..., None], axis=1)
    alive = np.take_along_axis(valid, order, axis=1)
    pts, alive, src = _compact(pts, alive, order)
    # A row whose sweep drops nothing is done: later sweeps run on the rows still changing.
    rows = np.arange(n)
    for _ in range(m):
        p_row, a_row = pts[rows], alive[rows]
        count = a_row.sum(axis=1)
        # Cyclic neighbours among the alive prefix of each row (what lies past it is not alive).
        r = np.arange(len(rows))
        p_prev = np.roll(p_row, 1, axis=1)
        p_prev[:, 0] = p_row[r, count - 1]
        p_next = np.roll(p_row, -1, axis=1)
        p_next[r, count - 1] = p_row[:, 0]
        cross = ((p_row[..., 0] - p_prev[..., 0]) * (p_next[..., 1] - p_prev[..., 1])
                 - (p_row[..., 1] - p_prev[..., 1]) * (p_next[..., 0] - p_prev[..., 0]))
        # A hull vertex turns left (prev, vertex, next counter-clockwise); any other lies in the
        # triangle (origin, prev, next), so it is nearer the origin than prev or next. Testing the
        # distance too keeps the far point of a collinear triple (equal angles), so no hull vertex
        # ever tests reflex and all reflex vertices of a sweep can go together.
        scale = np.einsum("nmj,nmj->nm", p_next - p_prev, p_next - p_prev)
        r2 = np.einsum("nmj,nmj->nm", p_row, p_row)
        inner = r2 < np.maximum(np.einsum("nmj,nmj->nm", p_prev, p_prev), np.einsum("nmj,nmj->nm", p_next, p_next))
        drop = a_row & (cross <= 1e-12 * scale) & inner & (count[:, None] > 3)
        changed = drop.any(axis=1)
        if not changed.any():
            break
        rows = rows[changed]
        pts[rows], alive[rows], src[rows] = _compact(p_row[changed], a_row[changed] & ~drop[changed], src[rows])
    # Pad with the first vertex: the closing edge (last, first) then sits right after the last
    # vertex, and every padded edge has zero length.
    return np.where(alive[..., None], pts, pts[:, :1, :]), np.where(alive, src, m)


def _compact(pts: np.ndarray, alive: np.ndarray, src: np.ndarray):
    """Move each row's alive entries to the front, keeping their order."""
    order = np.argsort(~alive, axis=1, kind="stable")
    return (np.take_along_axis(pts, order[..., None], axis=1), np.take_along_axis(alive, order, axis=1),
            np.take_along_axis(src, order, axis=1))


def _fill_degenerate(verts: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Replace vertices of zero-length hull edges by the previous real vertex of the row."""
    if not same.any():
        return verts
    n, m, _ = verts.shape
    idx = np.where(~same, np.arange(m)[None, :], 0)
    idx = np.maximum.accumulate(idx, axis=1)
    return np.take_along_axis(verts, idx[..., None].repeat(2, axis=2), axis=1)


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas of the triangles.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.

    Returns
    -------
    ndarray, shape (m,)
        Areas, non-negative, in the vertices' units squared.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import areas
    >>> areas.triangle_areas(np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0]]), np.array([[0, 1, 2]]))
    array([3.])
    """
    e1 = vertices[faces[:, 1]] - vertices[faces[:, 0]]
    e2 = vertices[faces[:, 2]] - vertices[faces[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def mesh_vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """One third of the one-ring area of every vertex (Belkin-Sun-Wang 2008).

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.

    Returns
    -------
    ndarray, shape (n,)
        Areas in the vertices' units squared; they sum to the mesh's area.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import areas, shapes
    >>> v, f = shapes.icosphere(2)
    >>> a = areas.mesh_vertex_areas(v, f)
    >>> a.shape, bool(np.isclose(a.sum(), areas.triangle_areas(v, f).sum()))
    ((162,), True)
    """
    tri = triangle_areas(vertices, faces)
    return np.bincount(faces.ravel(), weights=np.repeat(tri / 3.0, 3), minlength=vertices.shape[0])


def cotan_weights(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Symmetric cotangent weights ``(cot a_ij + cot b_ij) / 2`` of a triangle mesh.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
        Symmetric, unit-free, non-zero on the mesh's edges only.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import areas, shapes
    >>> v, f = shapes.icosphere(2)
    >>> W = areas.cotan_weights(v, f)
    >>> W.shape, bool(abs(W - W.T).max() < 1e-12), bool(W.diagonal().max() == 0)
    ((162, 162), True, True)
    """
    n = vertices.shape[0]
    rows, cols, vals = [], [], []
    for c in range(3):
        i, j, o = faces[:, (c + 1) % 3], faces[:, (c + 2) % 3], faces[:, c]
        u, v = vertices[i] - vertices[o], vertices[j] - vertices[o]
        cot = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(np.cross(u, v), axis=1), 1e-300)
        rows += [i, j]
        cols += [j, i]
        vals += [0.5 * cot, 0.5 * cot]
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return W.tocsr()
