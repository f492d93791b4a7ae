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

from .neighbors import project_to_frames

__all__ = ["voronoi_areas", "mesh_vertex_areas", "triangle_areas"]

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
    points : (n, 3)
    tree : scipy.spatial.cKDTree of ``points``.
    frames : (n, 3, 3) tangent frames (columns 0 and 1 span the plane).
    k : first neighbourhood size.

    Returns
    -------
    areas : (n,) float64, positive.
    """
    n = points.shape[0]
    k = min(k, n - 1)
    areas = np.empty(n)
    for lo in range(0, n, chunk):
        rows = np.arange(lo, min(n, lo + chunk))
        areas[rows] = _cells_with_security_check(points, tree, frames, rows, k)
    return areas


def _cells_with_security_check(points, tree, frames, rows, k):
    n = points.shape[0]
    dist, idx = tree.query(points[rows], k=k + 1, workers=-1)
    dist, idx = dist[:, 1:], idx[:, 1:]
    local_spacing = dist[:, : min(10, k)].mean(axis=1)
    area, reach = _cells(points, frames, rows, idx, dist, 2.0 * dist[:, -1])
    unsure = reach > 0.5 * dist[:, -1]
    if unsure.any() and k < n - 1:
        r2 = rows[unsure]
        k2 = min(4 * k, n - 1)
        d2, i2 = tree.query(points[r2], k=k2 + 1, workers=-1)
        d2, i2 = d2[:, 1:], i2[:, 1:]
        a2, reach2 = _cells(points, frames, r2, i2, d2, 2.0 * d2[:, -1])
        still_open = reach2 > 0.5 * d2[:, -1]
        if still_open.any():
            sub = np.flatnonzero(still_open)
            a2[sub], _ = _cells(points, frames, r2[sub], i2[sub], d2[sub], local_spacing[unsure][sub])
        area[unsure] = a2
    return area


def _cells(points, frames, rows, idx, dist, box_radius):
    """Tangent-plane Voronoi cells of ``rows`` among ``idx``, closed by a box of ``box_radius``.

    Returns the areas and the distance of each cell's farthest vertex from its point.
    """
    m = rows.shape[0]
    q = project_to_frames(points[idx] - points[rows][:, None, :], frames[rows])  # (m, k, 2)
    q2 = np.einsum("nkj,nkj->nk", q, q)
    # A neighbour straight above the plane projects onto the point: it bounds nothing.
    tiny = q2 <= (1e-8 * dist[:, -1:]) ** 2
    q2 = np.where(tiny, 1.0, q2)
    a = np.where(tiny[..., None], 0.0, 2.0 * q / q2[..., None])
    ang = 2 * np.pi * np.arange(_BOX_DIRECTIONS) / _BOX_DIRECTIONS
    box = np.stack([np.cos(ang), np.sin(ang)], axis=1) / np.cos(np.pi / _BOX_DIRECTIONS)
    a_box = box[None, :, :] / box_radius[:, None, None]
    a = np.concatenate([a, a_box.repeat(1, axis=0).reshape(m, _BOX_DIRECTIONS, 2)], axis=1)
    valid = np.concatenate([~tiny, np.ones((m, _BOX_DIRECTIONS), bool)], axis=1)

    hull = _convex_hull_around_origin(a, valid)  # (m, h, 2) counter-clockwise, padded by repeats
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
    return area, reach


def _convex_hull_around_origin(a: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Convex hull of each row of 2-D points that surround the origin, in angular order.

    Returns an (n, m, 2) array whose rows list the hull vertices counter-clockwise; rows with
    fewer than m vertices repeat their last vertex (zero-length edges).
    """
    n, m, _ = a.shape
    theta = np.arctan2(a[..., 1], a[..., 0])
    theta = np.where(valid, theta, np.inf)
    order = np.argsort(theta, axis=1, kind="stable")
    pts = np.take_along_axis(a, order[..., None], axis=1)
    alive = np.take_along_axis(valid, order, axis=1)
    for _ in range(m):
        pts, alive = _compact(pts, alive)
        count = alive.sum(axis=1)
        pos = np.arange(m)[None, :]
        # Cyclic neighbours among the alive prefix of each row.
        nxt = np.where(pos + 1 < count[:, None], pos + 1, 0)
        prv = np.where(pos > 0, pos - 1, count[:, None] - 1)
        p_prev = np.take_along_axis(pts, prv[..., None], axis=1)
        p_next = np.take_along_axis(pts, nxt[..., None], axis=1)
        cross = ((pts[..., 0] - p_prev[..., 0]) * (p_next[..., 1] - p_prev[..., 1])
                 - (pts[..., 1] - p_prev[..., 1]) * (p_next[..., 0] - p_prev[..., 0]))
        # A hull vertex turns left (prev, vertex, next counter-clockwise); any other lies in the
        # triangle (origin, prev, next), so it is nearer the origin than prev or next. Testing the
        # distance too keeps the far point of a collinear triple (equal angles), so no hull vertex
        # ever tests reflex and all reflex vertices of a sweep can go together.
        scale = np.einsum("nmj,nmj->nm", p_next - p_prev, p_next - p_prev)
        r2 = np.einsum("nmj,nmj->nm", pts, pts)
        inner = r2 < np.maximum(np.einsum("nmj,nmj->nm", p_prev, p_prev), np.einsum("nmj,nmj->nm", p_next, p_next))
        drop = alive & (cross <= 1e-12 * scale) & inner & (count[:, None] > 3)
        if not drop.any():
            break
        alive = alive & ~drop
    pts, alive = _compact(pts, alive)
    count = alive.sum(axis=1)
    last = np.take_along_axis(pts, (count - 1)[:, None, None].repeat(2, axis=2), axis=1)
    return np.where(alive[..., None], pts, last)


def _compact(pts: np.ndarray, alive: np.ndarray):
    """Move each row's alive entries to the front, keeping their order."""
    order = np.argsort(~alive, axis=1, kind="stable")
    return np.take_along_axis(pts, order[..., None], axis=1), np.take_along_axis(alive, order, axis=1)


def _fill_degenerate(verts: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Replace vertices of zero-length hull edges by the previous real vertex of the row."""
    if not same.any():
        return verts
    n, m, _ = verts.shape
    idx = np.where(~same, np.arange(m)[None, :], 0)
    idx = np.maximum.accumulate(idx, axis=1)
    return np.take_along_axis(verts, idx[..., None].repeat(2, axis=2), axis=1)


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) areas of the triangles."""
    e1 = vertices[faces[:, 1]] - vertices[faces[:, 0]]
    e2 = vertices[faces[:, 2]] - vertices[faces[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def mesh_vertex_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """One third of the one-ring area of every vertex (Belkin-Sun-Wang 2008): (n,)."""
    tri = triangle_areas(vertices, faces)
    return np.bincount(faces.ravel(), weights=np.repeat(tri / 3.0, 3), minlength=vertices.shape[0])
