"""Nearest neighbours, point spacing and local tangent frames (batched PCA).

A mesh has neighbourhoods of its own: :func:`mesh_ring_neighbours` takes them along its edges
(rings), so that they never reach across a thin part to the other side, and
:func:`normal_frames` puts the tangent plane across the normal from its faces;
:func:`mesh_stencil_weights` blends the quadratic fit over the rings with the faces'
piecewise-linear gradient, by how exactly each reproduces the linear functions of the position.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

__all__ = ["knn", "mean_spacing", "tangent_frames", "offset_frames", "project_to_frames", "quadratic_design", "transposed_quadratic_design", "fit_ridge", "quadratic_gradient",
           "quadratic_gradient_weights", "quadratic_fit_weights", "batch_last", "neighbours_in_order", "tangent_offsets", "quadratic_columns", "rms_radius", "quadratic_moments", "quadratic_normal_sums",
           "add_fit_ridge",
           "combine_columns", "batched_spd_solve", "quadratic_normal_equations", "mesh_ring_neighbours", "normal_frames", "refine_normals",
           "mesh_gradient_weights", "mesh_stencil_weights", "linear_precision_error"]


def knn(points: np.ndarray, k: int, tree: cKDTree | None = None, rows: np.ndarray | None = None):
    """The ``k`` nearest neighbours of every point (or of the points ``rows``), itself excluded.

    Parameters
    ----------
    points : ndarray, shape (n, D)
        Positions.
    k : int
        Neighbours per point (``k < n``).
    tree : scipy.spatial.cKDTree, optional
        A k-d tree of ``points``, reused if given.
    rows : ndarray, shape (r,), optional
        Indices of the points whose neighbours are wanted; default all.

    Returns
    -------
    dist : ndarray, shape (n, k) or (r, k)
        Distances, ascending, in the points' units.
    idx : ndarray, shape (n, k) or (r, k)
        Neighbour indices (int64).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> dist, idx = neighbors.knn(v, 6)
    >>> idx.shape, bool((idx != np.arange(162)[:, None]).all()), bool((np.diff(dist, axis=1) >= 0).all())
    ((162, 6), True, True)
    """
    tree = cKDTree(points) if tree is None else tree
    if rows is None:
        # Queried in the tree's own order, nearby points one after the other (about 15% faster).
        rows = np.asarray(tree.indices, dtype=np.int64) if tree.n == points.shape[0] else np.arange(points.shape[0])
        order = rows
    else:
        rows, order = np.asarray(rows, dtype=np.int64), None
    dist, idx = tree.query(points[rows], k=k + 1, workers=-1)
    idx = idx.astype(np.int64, copy=False)
    # The point itself comes first unless it has a duplicate at distance 0; drop one copy of i per row.
    first = idx[:, 0] == rows
    if first.all():
        dist, idx = dist[:, 1:], idx[:, 1:]
    else:
        n = rows.shape[0]
        is_self = idx == rows[:, None]
        drop = np.where(is_self.any(axis=1), np.argmax(is_self, axis=1), k)
        keep = np.ones_like(idx, dtype=bool)
        keep[np.arange(n), drop] = False
        dist, idx = dist[keep].reshape(n, k), idx[keep].reshape(n, k)
    if order is None:
        return np.ascontiguousarray(dist), np.ascontiguousarray(idx)
    out_dist, out_idx = np.empty(dist.shape), np.empty(idx.shape, dtype=np.int64)
    out_dist[order], out_idx[order] = dist, idx
    return out_dist, out_idx


def mean_spacing(knn_dist: np.ndarray) -> float:
    """The paper's d0: the mean distance of a point to its k nearest neighbours.

    Parameters
    ----------
    knn_dist : ndarray, shape (n, k)
        Neighbour distances, as from :func:`knn`.

    Returns
    -------
    float
        Their mean, in the points' units.

    Examples
    --------
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> d0 = neighbors.mean_spacing(neighbors.knn(v, 6)[0])
    >>> bool(0.1 < d0 < 0.4), bool(abs(neighbors.mean_spacing(neighbors.knn(10 * v, 6)[0]) - 10 * d0) < 1e-9)
    (True, True)
    """
    return float(knn_dist.mean())


def tangent_frames(points: np.ndarray, neighbor_idx: np.ndarray, center: str = "point"):
    """Least-squares tangent planes of every neighbourhood (PCA of the offsets).

    Parameters
    ----------
    points : ndarray, shape (n, D)
        Positions (D = 3 for the surface, D = K2 in the eigenspace).
    neighbor_idx : ndarray, shape (n, k)
        Neighbour indices.
    center : {"point", "mean"}, optional
        ``"point"`` fits a plane through the point itself (offsets p_j - p_i); ``"mean"`` through
        the neighbourhood's centroid.

    Returns
    -------
    frames : ndarray, shape (n, D, D)
        Orthonormal columns, sorted by decreasing spread: columns 0 and 1 span the tangent plane,
        column 2 (for D = 3) is the unoriented normal.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> frames = neighbors.tangent_frames(v, neighbors.knn(v, 8)[1])
    >>> frames.shape, bool(np.all(np.abs(np.einsum("nd,nd->n", frames[:, :, 2], v)) > 0.999))
    ((162, 3, 3), True)
    """
    offsets = points[neighbor_idx] - points[:, None, :]
    if center == "mean":
        offsets = offsets - offsets.mean(axis=1, keepdims=True)
    return offset_frames(offsets)


def offset_frames(offsets: np.ndarray) -> np.ndarray:
    """The frames of :func:`tangent_frames` from each point's neighbour offsets.

    Parameters
    ----------
    offsets : ndarray, shape (n, k, D)
        Neighbour offsets ``p_j - p_i`` (or from the neighbourhood's centroid).

    Returns
    -------
    frames : ndarray, shape (n, D, D)
        As :func:`tangent_frames`; for D = 3 and k >= 6 the normal is refined
        (:func:`refine_normals`).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> idx = neighbors.knn(v, 8)[1]
    >>> bool(np.array_equal(neighbors.offset_frames(v[idx] - v[:, None, :]), neighbors.tangent_frames(v, idx)))
    True
    """
    _, vecs = np.linalg.eigh(np.matmul(np.swapaxes(offsets, 1, 2), offsets))
    frames = vecs[:, :, ::-1]
    if offsets.shape[2] == 3 and offsets.shape[1] >= 6:
        frames = refine_normals(offsets, frames)
    return frames


def refine_normals(offsets: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Tilt each frame (a PCA or a mesh frame) to the normal of a quadratic height fit through the point.

    PCA of a lopsided neighbourhood on a curved surface tilts the plane by an angle of the
    order of spacing / radius; the slope of the fitted ``w = a u + b v + c u^2 + d uv + e v^2``
    at the point removes that first-order tilt.

    Parameters
    ----------
    offsets : ndarray, shape (n, k, 3)
        Neighbour offsets ``p_j - p_i`` (``k >= 5``), in the points' units.
    frames : ndarray, shape (n, 3, 3)
        Orthonormal frames whose column 2 is the normal to refine.

    Returns
    -------
    ndarray, shape (n, 3, 3)
        Right-handed orthonormal frames; column 2 is the refined normal, on the side of the input's.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> idx = neighbors.knn(v, 8)[1]
    >>> tilted = v + 0.1 * np.roll(v, 1, axis=1)
    >>> tilted /= np.linalg.norm(tilted, axis=1, keepdims=True)
    >>> refined = neighbors.refine_normals(v[idx] - v[:, None, :], neighbors.normal_frames(tilted))
    >>> bool(np.einsum("nd,nd->n", tilted, v).min() < 0.999), bool(np.einsum("nd,nd->n", refined[:, :, 2], v).min() > 0.999)
    (True, True)
    """
    # In the frame, the neighbours first and the batch last (see quadratic_fit_weights).
    u, v, w = (np.einsum("nkd,nd->kn", offsets, frames[:, :, c]) for c in range(3))
    scale = rms_radius(u, v)
    columns = quadratic_columns(u / scale, v / scale)
    normal_matrix = add_fit_ridge(quadratic_normal_sums(columns)[1:, 1:].copy())  # no constant
    coef = batched_spd_solve(normal_matrix, quadratic_moments(columns, w)[1:, None, :])[:, 0]
    slope_u, slope_v = coef[0] / scale, coef[1] / scale
    normal_local = np.stack([-slope_u, -slope_v, np.ones_like(slope_u)], axis=1)
    normal = np.einsum("nij,nj->ni", frames, normal_local)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # Re-orthonormalise the tangent axes against the new normal (Gram-Schmidt).
    t1 = frames[:, :, 0] - np.einsum("ni,ni->n", frames[:, :, 0], normal)[:, None] * normal
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    return np.stack([t1, t2, normal], axis=2)


def fit_ridge(normal_matrix: np.ndarray) -> np.ndarray:
    """The ridge the local fits add to their normal matrices: 1e-12 of each one's trace.

    Parameters
    ----------
    normal_matrix : ndarray, shape (n, d, d)
        A batch of normal matrices.

    Returns
    -------
    ndarray, shape (n, d, d)
        ``1e-12 trace(M) I`` for each matrix ``M``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> neighbors.fit_ridge(np.broadcast_to(np.eye(2), (1, 2, 2)))[0].tolist()
    [[2e-12, 0.0], [0.0, 2e-12]]
    """
    return 1e-12 * np.trace(normal_matrix, axis1=1, axis2=2)[:, None, None] * np.eye(normal_matrix.shape[-1])


def quadratic_design(u: np.ndarray, v: np.ndarray, constant: bool = True) -> np.ndarray:
    """Design matrix of a quadratic in (u, v), rescaled per row to unit mean radius.

    Parameters
    ----------
    u : ndarray, shape (n, k)
        First tangent coordinate of each point's neighbours.
    v : ndarray, shape (n, k)
        Second tangent coordinate of each point's neighbours, in the unit of ``u``.
    constant : bool, optional
        Include the constant column first.

    Returns
    -------
    ndarray, shape (n, k, 6) or (n, k, 5)
        Columns [1,] u, v, u^2, u v, v^2, with u, v divided by the row's RMS radius.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u = np.array([[1.0, -1.0, 0.0, 0.0]])
    >>> v = np.array([[0.0, 0.0, 2.0, -2.0]])
    >>> X = neighbors.quadratic_design(u, v)
    >>> X.shape, bool(np.allclose((X[0, :, 1:3] ** 2).sum(axis=1).mean(), 1.0))
    ((1, 4, 6), True)
    """
    return np.swapaxes(transposed_quadratic_design(u, v, constant)[0], 1, 2)


def transposed_quadratic_design(u: np.ndarray, v: np.ndarray, constant: bool = True, point_first: bool = False):
    """The transpose of :func:`quadratic_design`, in its own buffer, and the rows' RMS radius.

    One row of monomials per point is contiguous, so normal matrices and weights are plain
    batched products.

    Parameters
    ----------
    u, v : ndarray, shape (n, k)
        Tangent coordinates of each point's neighbours.
    constant : bool, optional
        Include the constant row first.
    point_first : bool, optional
        Put the point itself (its column e_0) before its neighbours; needs ``constant``.

    Returns
    -------
    Xt : ndarray, shape (n, 6 or 5, k [+ 1])
        Rows [1,] u, v, u^2, u v, v^2, with u, v divided by ``scale``.
    scale : ndarray, shape (n,)
        The RMS radius of the k neighbours, in the units of u.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = np.array([[1.0, -1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 2.0, -2.0]])
    >>> Xt, scale = neighbors.transposed_quadratic_design(u, v, point_first=True)
    >>> Xt.shape, Xt[0, :, 0].tolist(), bool(np.array_equal(Xt[:, :, 1:], np.swapaxes(neighbors.quadratic_design(u, v), 1, 2)))
    ((1, 6, 5), [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], True)
    """
    n, k = u.shape
    scale = np.sqrt((u * u + v * v).mean(axis=1))
    scale = np.where(scale > 0, scale, 1.0)
    first, c = int(point_first), int(constant)
    Xt = np.empty((n, 5 + c, k + first))
    if point_first:
        Xt[:, :, 0] = 0.0
        Xt[:, 0, 0] = 1.0
    cols = Xt[:, :, first:]
    if constant:
        cols[:, 0] = 1.0
    su, sv = cols[:, c], cols[:, c + 1]
    np.divide(u, scale[:, None], out=su)
    np.divide(v, scale[:, None], out=sv)
    np.multiply(su, su, out=cols[:, c + 2])
    np.multiply(su, sv, out=cols[:, c + 3])
    np.multiply(sv, sv, out=cols[:, c + 4])
    return Xt, scale


def quadratic_normal_equations(uv: np.ndarray):
    """The least-squares quadratic through a point (at the origin) and its neighbours.

    Parameters
    ----------
    uv : ndarray, shape (n, k, 2)
        Neighbour offsets in tangent coordinates.

    Returns
    -------
    X : ndarray, shape (n, k + 1, 6)
        Design, the point itself first, in offsets divided by ``scale``.
    XtX : ndarray, shape (n, 6, 6)
        Its normal matrix, with a ridge of 1e-12 of its trace.
    scale : ndarray, shape (n,)
        The RMS neighbour distance, in the offsets' units (coefficients of degree d are in units
        of scale^-d).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> uv = np.random.default_rng(0).normal(size=(4, 10, 2))
    >>> X, XtX, scale = neighbors.quadratic_normal_equations(uv)
    >>> X.shape, XtX.shape, bool(np.allclose(XtX, np.swapaxes(XtX, 1, 2)))
    ((4, 11, 6), (4, 6, 6), True)
    """
    Xt, scale = transposed_quadratic_design(uv[..., 0], uv[..., 1], constant=True, point_first=True)
    X = np.swapaxes(Xt, 1, 2)  # the point itself samples (0, 0)
    XtX = np.matmul(Xt, X)
    XtX += fit_ridge(XtX)
    return X, XtX, scale


def quadratic_gradient_weights(uv: np.ndarray) -> np.ndarray:
    """Weights of the linear part of the least-squares quadratic through a point and its neighbours.

    Parameters
    ----------
    uv : ndarray, shape (n, k, 2)
        Neighbour offsets in tangent coordinates (``k >= 5``).

    Returns
    -------
    ndarray, shape (n, 2, k + 1)
        ``W`` such that the gradient in tangent coordinates is ``W @ [f(p), f(q_1), ..., f(q_k)]``,
        in the function's units per unit of ``uv``: it depends on the geometry only, so it is
        computed once for any number of functions.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> uv = np.random.default_rng(0).normal(size=(3, 10, 2))
    >>> W = neighbors.quadratic_gradient_weights(uv)
    >>> f = np.concatenate([np.zeros((3, 1)), 2 * uv[..., 0] - uv[..., 1]], axis=1)  # 2u - v
    >>> W.shape, bool(np.allclose(np.einsum("ntk,nk->nt", W, f), [2.0, -1.0]))
    ((3, 2, 11), True)
    """
    weights, scale = quadratic_fit_weights(*batch_last(uv), (1, 2))
    weights /= scale[:, None, None]
    return weights


def batch_last(uv: np.ndarray) -> tuple:
    """Tangent coordinates (n, k, 2) as two contiguous arrays (k, n), the batch last.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = neighbors.batch_last(np.arange(12.0).reshape(2, 3, 2))
    >>> u.tolist(), v.shape
    ([[0.0, 6.0], [2.0, 8.0], [4.0, 10.0]], (3, 2))
    """
    return np.ascontiguousarray(uv[..., 0].T), np.ascontiguousarray(uv[..., 1].T)


def neighbours_in_order(neighbor_idx: np.ndarray, order: np.ndarray):
    """Neighbour indices restated for the points taken in another order (e.g. a k-d tree's).

    Parameters
    ----------
    neighbor_idx : ndarray, shape (n, k)
        Each point's neighbours.
    order : ndarray, shape (n,)
        The point at each position of the new order (a permutation).

    Returns
    -------
    inverse : ndarray, shape (n,)
        The position of each point in the new order.
    local : ndarray, shape (n, k)
        Row i: the neighbours of the point at position i, as positions.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> inverse, local = neighbors.neighbours_in_order(np.array([[1], [2], [0]]), np.array([2, 0, 1]))
    >>> inverse.tolist(), local.ravel().tolist()
    ([1, 2, 0], [1, 2, 0])
    """
    order = np.asarray(order, dtype=np.int64)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    return inverse, inverse[neighbor_idx[order]]


def tangent_offsets(points: np.ndarray, frames: np.ndarray, neighbor_idx: np.ndarray, rows=slice(None),
                    dims: int = 2) -> list:
    """Offsets of each point's neighbours in its frame, the neighbours first and the batch last.

    The same coordinates as :func:`project_to_frames` of ``points[idx] - points``, one array per
    axis, computed coordinate by coordinate (no batched 3 x 3 products).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    frames : ndarray, shape (n, 3, 3)
        Orthonormal frames, columns the axes.
    neighbor_idx : ndarray, shape (n, k)
    rows : slice or ndarray, optional
        The points wanted (default all).
    dims : int, optional
        The frame's axes to project on (2: the tangent plane, 3: with the normal).

    Returns
    -------
    list of ndarray, shape (k, r)
        ``dims`` arrays, in the points' units.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> idx = neighbors.knn(v, 6)[1]
    >>> frames = neighbors.tangent_frames(v, idx)
    >>> u, w = neighbors.tangent_offsets(v, frames, idx)
    >>> uv = neighbors.project_to_frames(v[idx] - v[:, None, :], frames)
    >>> bool(np.allclose(u, uv[..., 0].T) and np.allclose(w, uv[..., 1].T))
    True
    """
    nb = neighbor_idx[rows].T
    frame = frames[rows]
    offsets = [points[nb, d] - points[rows, d] for d in range(3)]
    return [offsets[0] * frame[:, 0, c] + offsets[1] * frame[:, 1, c] + offsets[2] * frame[:, 2, c]
            for c in range(dims)]


#: Exponents (a, b) of the monomials u^a v^b of the quadratic design, in its column order.
_QUADRATIC_EXPONENTS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
#: Sums of degree 3 and 4 as products of two of the design's columns: (a, b) -> their indices.
_PRODUCT_COLUMNS = {(3, 0): (3, 1), (2, 1): (3, 2), (1, 2): (5, 1), (0, 3): (5, 2), (4, 0): (3, 3),
                    (3, 1): (3, 4), (2, 2): (3, 5), (1, 3): (4, 5), (0, 4): (5, 5)}


def quadratic_columns(u: np.ndarray, v: np.ndarray) -> list:
    """The quadratic design's columns over neighbours in the first axis, batch last.

    Parameters
    ----------
    u, v : ndarray, shape (k, n)
        Tangent coordinates of the k neighbours of n points.

    Returns
    -------
    list
        ``[None, u, v, u^2, u v, v^2]`` (None for the constant column 1).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> cols = neighbors.quadratic_columns(np.array([[2.0]]), np.array([[3.0]]))
    >>> [float(c[0, 0]) for c in cols[1:]]
    [2.0, 3.0, 4.0, 6.0, 9.0]
    """
    return [None, u, v, u * u, u * v, v * v]


def rms_radius(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """RMS distance of each point's neighbours in its tangent plane, batch last; 1 where it is 0.

    Parameters
    ----------
    u, v : ndarray, shape (k, n)
        Tangent coordinates of the k neighbours of n points.

    Returns
    -------
    ndarray, shape (n,)
        In the units of u and v.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> neighbors.rms_radius(np.array([[3.0, 0.0]]), np.array([[4.0, 0.0]])).tolist()
    [5.0, 1.0]
    """
    radius = np.sqrt((u * u + v * v).mean(axis=0))
    radius[radius <= 0] = 1.0
    return radius


def quadratic_moments(columns: list, values: np.ndarray, lo: int = 0, hi: int | None = None) -> np.ndarray:
    """``sum_j x_j values_j`` over the design rows of neighbours lo:hi (the normal equations' right side).

    Parameters
    ----------
    columns : list
        From :func:`quadratic_columns`, arrays (k, n).
    values : ndarray, shape (k, n)
        A value at each neighbour, batch last.
    lo, hi : int, optional
        The neighbours summed (default all).

    Returns
    -------
    ndarray, shape (6, n)

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> cols = neighbors.quadratic_columns(np.array([[2.0], [1.0]]), np.array([[3.0], [0.0]]))
    >>> neighbors.quadratic_moments(cols, np.array([[1.0], [2.0]]))[:, 0].tolist()  # rows (1,2,3,4,6,9), (1,1,0,1,0,0)
    [3.0, 4.0, 3.0, 6.0, 6.0, 9.0]
    """
    part = values[lo:hi]
    return np.stack([part.sum(axis=0)] + [np.einsum("kn,kn->n", column[lo:hi], part) for column in columns[1:]])


def quadratic_normal_sums(columns: list, lo: int = 0, hi: int | None = None) -> np.ndarray:
    """``sum_j x_j x_j^T`` over the design rows ``x_j = [1, u, v, u^2, u v, v^2]`` of neighbours lo:hi.

    Summed from the 15 monomials ``u^a v^b`` (a + b <= 4) of the rows, batch last.

    Parameters
    ----------
    columns : list
        From :func:`quadratic_columns`, arrays (k, n).
    lo, hi : int, optional
        The neighbours summed (default all).

    Returns
    -------
    ndarray, shape (6, 6, n)

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = np.random.default_rng(0).normal(size=(2, 7, 3))
    >>> X = neighbors.quadratic_design(u.T, v.T)  # (3, 7, 6), in units of the RMS radius
    >>> scale = np.sqrt((u * u + v * v).mean(axis=0))
    >>> G = neighbors.quadratic_normal_sums(neighbors.quadratic_columns(u / scale, v / scale))
    >>> bool(np.allclose(np.moveaxis(G, -1, 0), np.swapaxes(X, 1, 2) @ X))
    True
    """
    part = [None] + [c[lo:hi] for c in columns[1:]]
    power = {(0, 0): np.full(part[1].shape[1], float(part[1].shape[0]))}
    for exponents, column in zip(_QUADRATIC_EXPONENTS[1:], part[1:]):
        power[exponents] = column.sum(axis=0)
    for exponents, (left, right) in _PRODUCT_COLUMNS.items():
        power[exponents] = np.einsum("kn,kn->n", part[left], part[right])
    normal = np.empty((6, 6, part[1].shape[1]))
    for i, (ai, bi) in enumerate(_QUADRATIC_EXPONENTS):
        for j, (aj, bj) in enumerate(_QUADRATIC_EXPONENTS[i:], start=i):
            normal[i, j] = normal[j, i] = power[ai + aj, bi + bj]
    return normal


def add_fit_ridge(normal: np.ndarray) -> np.ndarray:
    """Add :func:`fit_ridge`'s ridge, 1e-12 of the trace, to batch-last normal matrices (d, d, n), in place.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> neighbors.add_fit_ridge(np.eye(2)[:, :, None].copy())[:, :, 0].tolist()
    [[1.000000000002, 0.0], [0.0, 1.000000000002]]
    """
    ridge = 1e-12 * np.trace(normal)
    for i in range(normal.shape[0]):
        normal[i, i] += ridge
    return normal


def quadratic_fit_weights(u: np.ndarray, v: np.ndarray, coefficients=(0, 1, 2, 3, 4, 5)):
    """Rows of the least-squares quadratic's coefficient map, as weights on a point and its neighbours.

    The quadratic ``c0 + c1 u + c2 v + c3 u^2 + c4 u v + c5 v^2`` through the point (at the
    origin) and its neighbours, in offsets divided by their RMS radius ``scale``, with the ridge
    of :func:`fit_ridge`: ``c = (X^T X)^-1 X^T [f(p), f(q_1), ..., f(q_k)]``. The normal matrix
    is summed from the neighbours' monomials (:func:`quadratic_normal_sums`) and solved over the
    whole batch at once, entry by entry (:func:`batched_spd_solve`; numpy's batched solvers
    spend most of their time per 6 x 6 matrix).

    Parameters
    ----------
    u, v : ndarray, shape (k, n)
        Neighbour offsets in tangent coordinates (``k >= 5``), the batch last
        (:func:`batch_last`, :func:`tangent_offsets`).
    coefficients : sequence of int, optional
        The coefficients wanted, indices into ``(c0, ..., c5)``.

    Returns
    -------
    weights : ndarray, shape (n, len(coefficients), k + 1)
        ``weights[i, j] @ [f(p), f(q_1), ...]`` is coefficient ``coefficients[j]`` at point i, in
        f's units per ``scale`` to its degree.
    scale : ndarray, shape (n,)
        The RMS neighbour distance, in the units of u and v (1 where it is 0).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = np.random.default_rng(0).normal(size=(2, 12, 4))  # 12 neighbours of 4 points
    >>> W, scale = neighbors.quadratic_fit_weights(u, v, (0, 4))
    >>> su, sv = u / scale, v / scale
    >>> f = np.concatenate([np.full((1, 4), 2.0), 2 + 3 * su * sv - sv]).T  # c0 = 2, c4 = 3
    >>> W.shape, bool(np.allclose(np.einsum("nck,nk->nc", W, f), [2.0, 3.0]))
    ((4, 2, 13), True)
    """
    k, n = u.shape
    # The batch in the last axis: every step below is one vector operation over all points.
    scale = rms_radius(u, v)
    columns = quadratic_columns(u / scale, v / scale)
    normal = quadratic_normal_sums(columns)
    normal[0, 0] += 1.0  # the point itself samples (0, 0)
    unit = np.zeros((6, len(coefficients), n))
    for j, c in enumerate(coefficients):
        unit[c, j] = 1.0
    rows = batched_spd_solve(add_fit_ridge(normal), unit)  # (X^T X)^-1 is symmetric: its rows are its columns
    weights = np.empty((n, len(coefficients), k + 1))
    weights[:, :, 0] = rows[0].T
    for j in range(len(coefficients)):
        weights[:, j, 1:] = combine_columns(rows[:, j], columns).T
    return weights, scale


def combine_columns(coefficients: np.ndarray, columns: list, scales=None) -> np.ndarray:
    """``sum_a coefficients[a] scales[a] columns[a]``: a quadratic's values at the neighbours, batch last.

    Parameters
    ----------
    coefficients : ndarray, shape (6, n)
    columns : list
        From :func:`quadratic_columns`, arrays (k, n).
    scales : ndarray, shape (6, n), optional
        Factors per coefficient (default 1).

    Returns
    -------
    ndarray, shape (k, n)

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> cols = neighbors.quadratic_columns(np.array([[2.0]]), np.array([[3.0]]))
    >>> neighbors.combine_columns(np.arange(6.0)[:, None], cols).tolist()  # 0 + 2 + 6 + 12 + 24 + 45
    [[89.0]]
    """
    c = coefficients if scales is None else coefficients * scales
    out = c[0] + c[1] * columns[1]
    for a in range(2, 6):
        out += c[a] * columns[a]
    return out


def batched_spd_solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``A x = b`` for a batch of small symmetric positive definite systems, batch last.

    Cholesky factorisation and substitution entry by entry, each a vector operation over the
    batch. Systems that are not positive definite to rounding (a pivot that is not positive)
    are solved by ``numpy.linalg.solve``.

    Parameters
    ----------
    matrix : ndarray, shape (d, d, n)
        The systems' matrices (only the lower triangle is read).
    rhs : ndarray, shape (d, c, n)
        Their right-hand sides.

    Returns
    -------
    ndarray, shape (d, c, n)

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> A = np.array([[4.0, 2.0], [2.0, 3.0]])[:, :, None] * np.array([1.0, 2.0])  # two systems
    >>> b = np.ones((2, 1, 2))
    >>> x = neighbors.batched_spd_solve(A, b)
    >>> bool(np.allclose(np.einsum("ijn,jcn->icn", A, x), b))
    True
    """
    d = matrix.shape[0]
    lower = np.zeros_like(matrix)
    good = np.ones(matrix.shape[-1], dtype=bool)
    for j in range(d):
        pivot = matrix[j, j] - np.einsum("mn,mn->n", lower[j, :j], lower[j, :j])
        good &= pivot > 0
        lower[j, j] = np.sqrt(np.where(pivot > 0, pivot, 1.0))
        for i in range(j + 1, d):
            lower[i, j] = (matrix[i, j] - np.einsum("mn,mn->n", lower[i, :j], lower[j, :j])) / lower[j, j]
    y = np.empty_like(rhs)
    for i in range(d):
        y[i] = (rhs[i] - np.einsum("mn,mcn->cn", lower[i, :i], y[:i])) / lower[i, i]
    x = np.empty_like(rhs)
    for i in range(d - 1, -1, -1):
        x[i] = (y[i] - np.einsum("mn,mcn->cn", lower[i + 1:, i], x[i + 1:])) / lower[i, i]
    if not good.all():
        x[:, :, ~good] = np.linalg.solve(np.moveaxis(matrix[:, :, ~good], -1, 0),
                                         np.moveaxis(rhs[:, :, ~good], -1, 0)).transpose(1, 2, 0)
    return x


def quadratic_gradient(uv: np.ndarray, values_center: np.ndarray, values_nbrs: np.ndarray) -> np.ndarray:
    """Linear part of the least-squares quadratic through each point and its neighbours.

    Parameters
    ----------
    uv : ndarray, shape (n, k, 2)
        Neighbour offsets in tangent coordinates.
    values_center : ndarray, shape (n, m)
        Values at the points.
    values_nbrs : ndarray, shape (n, k, m)
        Values at the neighbours.

    Returns
    -------
    ndarray, shape (n, 2, m)
        Gradient in tangent coordinates, in the values' units per unit of ``uv``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> uv = np.random.default_rng(0).normal(size=(3, 10, 2))
    >>> f = 1.0 + uv[..., 0] ** 2 + 3 * uv[..., 1]  # gradient (0, 3) at the origin
    >>> g = neighbors.quadratic_gradient(uv, np.ones((3, 1)), f[..., None])
    >>> g.shape, bool(np.allclose(g[:, :, 0], [0.0, 3.0]))
    ((3, 2, 1), True)
    """
    y = np.concatenate([values_center[:, None, :], values_nbrs], axis=1)
    return np.matmul(quadratic_gradient_weights(uv), y)


def project_to_frames(offsets: np.ndarray, frames: np.ndarray, dims: int = 2) -> np.ndarray:
    """Coordinates of ``offsets`` in the first ``dims`` columns of ``frames``.

    Parameters
    ----------
    offsets : ndarray, shape (n, k, D)
        Vectors at each point.
    frames : ndarray, shape (n, D, D)
        Orthonormal frames (columns).
    dims : int, optional
        The leading frame columns to project on.

    Returns
    -------
    ndarray, shape (n, k, dims)
        The coordinates, in the offsets' units.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> frames = np.tile(np.eye(3), (2, 1, 1))
    >>> neighbors.project_to_frames(np.ones((2, 4, 3)), frames).shape
    (2, 4, 2)
    """
    return np.matmul(offsets, frames[:, :, :dims])


def _edge_graph(faces: np.ndarray, n: int) -> sp.csr_matrix:
    """Boolean vertex adjacency of a triangle mesh (its edges), symmetric, zero diagonal."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = e[e[:, 0] != e[:, 1]]
    A = sp.coo_matrix((np.ones(e.shape[0], dtype=np.int8), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.int8)
    A.setdiag(0)
    A.eliminate_zeros()
    return A.tocsr()


def mesh_ring_neighbours(vertices: np.ndarray, faces: np.ndarray, k: int, tree: cKDTree | None = None,
                         max_rings: int = 4) -> np.ndarray:
    """Each vertex's neighbours along the mesh: its whole one-ring, then the nearest of the next rings.

    The rings follow the edges, so a neighbourhood stays on its own sheet of the surface where 3-D
    nearest neighbours would take points across a thin part (a rim, a limb, a fin).

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.
    k : int
        Neighbours at least; the width is ``max(k, largest valence)``, at most ``2 k``, so that
        every one-ring up to that size is whole.
    tree : scipy.spatial.cKDTree, optional
        A k-d tree of the vertices, for vertices whose piece of mesh has too few rings (a stray
        triangle): their missing slots are filled with 3-D nearest neighbours.
    max_rings : int, optional
        Rings searched (each ring costs a sparse product).

    Returns
    -------
    ndarray, shape (n, w)
        int64: the one-ring first (by distance), then the second, third... ring, each by distance.

    Raises
    ------
    ValueError
        If the mesh has too few vertices for ``w`` neighbours each.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, f = shapes.icosphere(2)
    >>> idx = neighbors.mesh_ring_neighbours(v, f, 10)
    >>> ring = {int(j) for j in f[(f == 0).any(axis=1)].ravel()} - {0}
    >>> idx.shape, set(idx[0, :len(ring)].tolist()) == ring
    ((162, 10), True)
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = v.shape[0]
    A = _edge_graph(np.asarray(faces, dtype=np.int64), n)
    valence = np.diff(A.indptr)
    # Whole one-rings, but a pole of high valence does not widen every vertex's fit beyond 2k.
    width = int(max(k, min(valence.max(), 2 * k)))
    reach = A.astype(np.int32) + sp.identity(n, dtype=np.int32, format="csr")
    level = A.astype(np.int32)  # ring number of each vertex within reach; 0 on the diagonal only
    front = reach
    for ring in range(2, max_rings + 1):
        if np.diff(level.indptr).min() >= width:
            break
        front = (front @ reach).astype(bool).astype(np.int32)
        new = front - (front.multiply(level.astype(bool)) + sp.identity(n, dtype=np.int32, format="csr")).astype(bool)
        new = new.astype(bool).astype(np.int32)
        new.eliminate_zeros()
        level = (level + ring * new).tocsr()
    lv = level.tocoo()
    rows, cols, ring_of = lv.row, lv.col, lv.data
    dist = np.linalg.norm(v[rows] - v[cols], axis=1)
    order = np.lexsort((dist, ring_of, rows))
    rows, cols = rows[order], cols[order]
    count = np.bincount(rows, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    slot = np.arange(rows.size) - start[rows]
    keep = slot < width
    idx = np.full((n, width), -1, dtype=np.int64)
    idx[rows[keep], slot[keep]] = cols[keep]
    short = np.flatnonzero(count < width)
    if short.size:
        # A piece of mesh with too few vertices: 3-D nearest neighbours fill the slots left.
        _, near = knn(v, min(n - 1, width + int(count.max(initial=0))), tree, rows=short)
        for r, i in enumerate(short):
            have = idx[i, : count[i]]
            extra = near[r][~np.isin(near[r], have)][: width - count[i]]
            idx[i, count[i]: count[i] + extra.size] = extra
        if (idx < 0).any():
            raise ValueError(f"vertices: the mesh has {n} vertices, too few for {width} neighbours each")
    return idx


def normal_frames(normals: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """Orthonormal frames whose third column is the given unit normal.

    Parameters
    ----------
    normals : ndarray, shape (n, 3)
        Unit normals (a mesh's, from its faces).
    offsets : ndarray, shape (n, k, 3), optional
        Neighbour offsets; the first tangent axis is then their direction of largest spread in the
        tangent plane (as :func:`tangent_frames` sorts its axes), else the coordinate axis farthest
        from the normal, projected.

    Returns
    -------
    ndarray, shape (n, 3, 3)
        Right-handed frames: columns 0 and 1 span the tangent plane, column 2 is ``normals``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(1)
    >>> frames = neighbors.normal_frames(v)
    >>> orthonormal = np.allclose(np.einsum("nji,njk->nik", frames, frames), np.eye(3))
    >>> bool(orthonormal), bool(np.allclose(frames[:, :, 2], v)), bool(np.allclose(np.linalg.det(frames), 1))
    (True, True, True)
    """
    nrm = np.asarray(normals, dtype=np.float64)
    n = nrm.shape[0]
    axis = np.zeros((n, 3))
    axis[np.arange(n), np.argmin(np.abs(nrm), axis=1)] = 1.0
    if offsets is not None:
        tang = offsets - np.einsum("nkd,nd->nk", offsets, nrm)[..., None] * nrm[:, None, :]
        _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", tang, tang))
        axis = np.where(np.linalg.norm(tang, axis=(1, 2))[:, None] > 0, vecs[:, :, -1], axis)
    t1 = axis - np.einsum("nd,nd->n", axis, nrm)[:, None] * nrm
    length = np.linalg.norm(t1, axis=1)
    fallback = np.zeros((n, 3))
    fallback[np.arange(n), np.argmin(np.abs(nrm), axis=1)] = 1.0
    fallback -= np.einsum("nd,nd->n", fallback, nrm)[:, None] * nrm
    t1 = np.where((length > 1e-8)[:, None], t1, fallback)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    return np.stack([t1, t2, nrm], axis=2)


def mesh_gradient_weights(vertices: np.ndarray, faces: np.ndarray, frames: np.ndarray,
                          idx: np.ndarray) -> np.ndarray:
    """The piecewise-linear vertex gradient (area-weighted mean of its faces') as per-vertex stencils.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames of the vertices.
    idx : ndarray, shape (n, w)
        Neighbours holding each vertex's one-ring (:func:`mesh_ring_neighbours`).

    Returns
    -------
    ndarray, shape (n, 2, w + 1)
        Weights ``W``: ``W @ [f(p), f(q_1), ..., f(q_w)]`` is the mean gradient of the faces around
        the vertex, in its tangent coordinates (so projected on its tangent plane), in the
        function's units per unit of length. A corner missing from ``idx`` (a one-ring wider than
        ``w``) drops out, which :func:`linear_precision_error` then shows.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, f = shapes.icosphere(2)
    >>> idx = neighbors.mesh_ring_neighbours(v, f, 8)
    >>> W = neighbors.mesh_gradient_weights(v, f, neighbors.normal_frames(v), idx)
    >>> W.shape, bool(np.allclose(W.sum(axis=2), 0))  # constants have no gradient
    ((162, 2, 9), True)
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n, w = idx.shape
    p0, p1, p2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(normal, axis=1)
    ok = area2 > 1e-14 * np.ptp(v, axis=0).max() ** 2
    f, p0, p1, p2, normal, area2 = f[ok], p0[ok], p1[ok], p2[ok], normal[ok], area2[ok]
    unit = normal / area2[:, None]
    # Gradient of the hat function of each corner: (n_f x opposite edge) / (2 area).
    hat = np.stack([np.cross(unit, p2 - p1), np.cross(unit, p0 - p2), np.cross(unit, p1 - p0)], axis=1)
    hat /= area2[:, None, None]
    wsum = np.bincount(f.ravel(), weights=np.repeat(area2, 3), minlength=n)
    wsum = np.where(wsum > 0, wsum, 1.0)
    # Slot of each neighbour in its vertex's row (0 is the vertex itself).
    rows = np.repeat(np.arange(n), w)
    slot_of = sp.csr_matrix((np.tile(np.arange(1, w + 1), n), (rows, idx.ravel())), shape=(n, n))
    out = np.zeros((n, 2, w + 1))
    for c in range(3):
        i = f[:, c]
        share = (area2 / wsum[i])[:, None]
        for cc in range(3):
            j = f[:, cc]
            slot = np.zeros(f.shape[0], dtype=np.int64) if cc == c else np.asarray(slot_of[i, j]).ravel()
            g = np.einsum("fd,fdt->ft", hat[:, cc], frames[i][:, :, :2]) * share
            good = (slot > 0) | (cc == c)
            for t in range(2):
                np.add.at(out[:, t, :], (i[good], slot[good]), g[good, t])
    return out


def linear_precision_error(weights: np.ndarray, points: np.ndarray, idx: np.ndarray,
                           frames: np.ndarray) -> np.ndarray:
    """How far gradient stencils are from exact on the linear functions of the position.

    The gradient of the coordinate ``x_c`` on the surface is ``e_c`` projected on the tangent plane,
    in tangent coordinates ``frames[:, c, :2]``; a stencil ``W`` gives ``W @ x_c``.

    Parameters
    ----------
    weights : ndarray, shape (n, 2, w + 1)
        Gradient stencils over each point and its neighbours ``idx``.
    points : ndarray, shape (n, 3)
        Positions.
    idx : ndarray, shape (n, w)
        Neighbour indices.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames the stencils' coordinates refer to.

    Returns
    -------
    ndarray, shape (n,)
        The Frobenius norm of the (2, 3) difference (unit-free: a gradient of a coordinate is a
        number).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, f = shapes.icosphere(2)
    >>> idx = neighbors.mesh_ring_neighbours(v, f, 8)
    >>> frames = neighbors.normal_frames(v)
    >>> W = neighbors.mesh_gradient_weights(v, f, frames, idx)
    >>> err = neighbors.linear_precision_error(W, v, idx, frames)
    >>> err.shape, bool(err.max() < 0.2)
    ((162,), True)
    """
    stacked = np.concatenate([points[:, None, :], points[idx]], axis=1)  # (n, w + 1, 3)
    est = np.matmul(weights, stacked)  # (n, 2, 3)
    return np.linalg.norm(est - np.swapaxes(frames[:, :, :2], 1, 2), axis=(1, 2))


def mesh_stencil_weights(vertices: np.ndarray, faces: np.ndarray, frames: np.ndarray,
                         idx: np.ndarray) -> np.ndarray:
    """Gradient stencils of a mesh: the quadratic fit over the rings and the faces' piecewise-linear
    gradient, blended at each vertex by their exactness on linear functions.

    Where the mesh is fine for its curvature the quadratic fit is exact on the coordinates to
    second order and gets the larger share; where it is coarse (a thin rim a few edges round, a
    sharp crease) the surface is no height function over the tangent plane across the rings, the
    fit's error on the coordinates grows and the faces' gradient, exact per face, takes over.
    The shares are ``e_pl^2 / (e_q^2 + e_pl^2)`` and its complement, with ``e`` the
    :func:`linear_precision_error` of each stencil.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Positions.
    faces : ndarray, shape (m, 3)
        Vertex indices of the triangles.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames of the vertices.
    idx : ndarray, shape (n, w)
        Neighbours holding each vertex's one-ring (:func:`mesh_ring_neighbours`).

    Returns
    -------
    ndarray, shape (n, 2, w + 1)
        Weights, as :func:`quadratic_gradient_weights` for the offsets of ``idx``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, shapes
    >>> v, f = shapes.icosphere(2)
    >>> idx = neighbors.mesh_ring_neighbours(v, f, 8)
    >>> frames = neighbors.normal_frames(v)
    >>> blend = neighbors.mesh_stencil_weights(v, f, frames, idx)
    >>> linear = neighbors.mesh_gradient_weights(v, f, frames, idx)
    >>> e_blend = neighbors.linear_precision_error(blend, v, idx, frames)
    >>> blend.shape, bool(e_blend.max() <= neighbors.linear_precision_error(linear, v, idx, frames).max())
    ((162, 2, 9), True)
    """
    v = np.asarray(vertices, dtype=np.float64)
    quad = quadratic_gradient_weights(project_to_frames(v[idx] - v[:, None, :], frames))
    linear = mesh_gradient_weights(v, faces, frames, idx)
    e_q = linear_precision_error(quad, v, idx, frames) ** 2
    e_pl = linear_precision_error(linear, v, idx, frames) ** 2
    total = e_q + e_pl
    share = np.divide(e_pl, total, out=np.full_like(total, 0.5), where=total > 0)
    return share[:, None, None] * quad + (1.0 - share)[:, None, None] * linear
