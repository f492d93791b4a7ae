"""Nearest neighbours, point spacing and local tangent frames (batched PCA)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["knn", "mean_spacing", "tangent_frames", "project_to_frames", "quadratic_design", "quadratic_gradient",
           "quadratic_gradient_weights", "quadratic_normal_equations"]


def knn(points: np.ndarray, k: int, tree: cKDTree | None = None, rows: np.ndarray | None = None):
    """The ``k`` nearest neighbours of every point (or of the points ``rows``), itself excluded.

    Returns
    -------
    dist : (n, k) float64, ascending.
    idx : (n, k) int64.
    """
    tree = cKDTree(points) if tree is None else tree
    rows = np.arange(points.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    dist, idx = tree.query(points[rows], k=k + 1, workers=-1)
    # The point itself comes first unless it has a duplicate at distance 0; drop one copy of i per row.
    n = rows.shape[0]
    line = np.arange(n)
    is_self = idx == rows[:, None]
    has_self = is_self.any(axis=1)
    drop = np.where(has_self, np.argmax(is_self, axis=1), k)
    keep = np.ones_like(idx, dtype=bool)
    keep[line, drop] = False
    return dist[keep].reshape(n, k), idx[keep].reshape(n, k).astype(np.int64)


def mean_spacing(knn_dist: np.ndarray) -> float:
    """The paper's d0: the mean distance of a point to its k nearest neighbours."""
    return float(knn_dist.mean())


def tangent_frames(points: np.ndarray, neighbor_idx: np.ndarray, center: str = "point"):
    """Least-squares tangent planes of every neighbourhood (PCA of the offsets).

    Parameters
    ----------
    points : (n, D) positions (D = 3 for the surface, D = K2 in the eigenspace).
    neighbor_idx : (n, k) neighbour indices.
    center : ``"point"`` fits a plane through the point itself (offsets p_j - p_i);
        ``"mean"`` through the neighbourhood's centroid.

    Returns
    -------
    frames : (n, D, D) orthonormal columns, sorted by decreasing spread: columns 0 and 1 span
        the tangent plane, column 2 (for D = 3) is the unoriented normal.
    """
    offsets = points[neighbor_idx] - points[:, None, :]
    if center == "mean":
        offsets = offsets - offsets.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", offsets, offsets)
    _, vecs = np.linalg.eigh(cov)
    frames = vecs[:, :, ::-1]
    if points.shape[1] == 3 and neighbor_idx.shape[1] >= 6:
        frames = _refine_normals(offsets, frames)
    return frames


def _refine_normals(offsets: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Tilt each PCA frame to the normal of a quadratic height fit through the point.

    PCA of a lopsided neighbourhood on a curved surface tilts the plane by an angle of the
    order of spacing / radius; the slope of the fitted ``w = a u + b v + c u^2 + d uv + e v^2``
    at the point removes that first-order tilt.
    """
    local = np.einsum("nki,nij->nkj", offsets, frames)  # (n, k, 3) in the PCA frame
    u, v, w = local[..., 0], local[..., 1], local[..., 2]
    X = quadratic_design(u, v, constant=False)
    XtX = np.einsum("nki,nkj->nij", X, X)
    XtX += 1e-12 * np.trace(XtX, axis1=1, axis2=2)[:, None, None] * np.eye(X.shape[-1])
    coef = np.linalg.solve(XtX, np.einsum("nki,nk->ni", X, w)[..., None])[..., 0]
    scale = np.sqrt((u * u + v * v).mean(axis=1))
    slope_u, slope_v = coef[:, 0] / scale, coef[:, 1] / scale
    normal_local = np.stack([-slope_u, -slope_v, np.ones_like(slope_u)], axis=1)
    normal = np.einsum("nij,nj->ni", frames, normal_local)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # Re-orthonormalise the tangent axes against the new normal (Gram-Schmidt).
    t1 = frames[:, :, 0] - np.einsum("ni,ni->n", frames[:, :, 0], normal)[:, None] * normal
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normal, t1)
    return np.stack([t1, t2, normal], axis=2)


def quadratic_design(u: np.ndarray, v: np.ndarray, constant: bool = True) -> np.ndarray:
    """Design matrix of a quadratic in (u, v), rescaled per row to unit mean radius.

    Columns: [1,] u, v, u^2, u v, v^2 (u, v divided by the row's RMS radius). Returns (n, k, 5|6).
    """
    scale = np.sqrt((u * u + v * v).mean(axis=1, keepdims=True))
    scale = np.where(scale > 0, scale, 1.0)
    u, v = u / scale, v / scale
    cols = [u, v, u * u, u * v, v * v]
    if constant:
        cols.insert(0, np.ones_like(u))
    return np.stack(cols, axis=-1)


def quadratic_normal_equations(uv: np.ndarray):
    """The least-squares quadratic through a point (at the origin) and its neighbours.

    Parameters
    ----------
    uv : (n, k, 2) neighbour offsets in tangent coordinates.

    Returns
    -------
    X : (n, k + 1, 6) design, the point itself first, in offsets divided by ``scale``.
    XtX : (n, 6, 6) its normal matrix, with a ridge of 1e-12 of its trace.
    scale : (n,) the RMS neighbour distance (coefficients of degree d are in units of scale^-d).
    """
    u, v = uv[..., 0], uv[..., 1]
    scale = np.sqrt((u * u + v * v).mean(axis=1))
    scale = np.where(scale > 0, scale, 1.0)
    X = quadratic_design(u, v, constant=True)
    centre_row = np.zeros((uv.shape[0], 1, X.shape[-1]))
    centre_row[:, 0, 0] = 1.0
    X = np.concatenate([centre_row, X], axis=1)  # the point itself samples (0, 0)
    XtX = np.matmul(np.swapaxes(X, 1, 2), X)
    XtX += 1e-12 * np.trace(XtX, axis1=1, axis2=2)[:, None, None] * np.eye(X.shape[-1])
    return X, XtX, scale


def quadratic_gradient_weights(uv: np.ndarray) -> np.ndarray:
    """Weights of the linear part of the least-squares quadratic through a point and its neighbours.

    Parameters
    ----------
    uv : (n, k, 2) neighbour offsets in tangent coordinates.

    Returns
    -------
    (n, 2, k + 1) ``W`` such that the gradient in tangent coordinates is ``W @ [f(p), f(q_1), ...,
    f(q_k)]``: it depends on the geometry only, so it is computed once for any number of functions.
    """
    X, XtX, scale = quadratic_normal_equations(uv)
    n = uv.shape[0]
    Xt = np.swapaxes(X, 1, 2)
    # Rows 1 and 2 of the normal equations' inverse are the linear coefficients' weights.
    unit = np.zeros((n, X.shape[-1], 2))
    unit[:, 1, 0] = unit[:, 2, 1] = 1.0
    try:
        rows = _cholesky_solve(np.linalg.cholesky(XtX), unit)
    except np.linalg.LinAlgError:  # not positive definite to rounding: the general solver
        rows = np.linalg.solve(XtX, unit)
    return np.matmul(np.swapaxes(rows, 1, 2), Xt) / scale[:, None, None]


def _cholesky_solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``L L^T x = b`` for a batch of small factors: L (n, d, d) lower, b (n, d, r).

    Substitution row by row over the whole batch (numpy's batched ``solve`` costs about ten
    times more on 6 x 6 systems).
    """
    d = L.shape[-1]
    y = np.empty_like(b)
    for i in range(d):
        y[:, i] = (b[:, i] - np.einsum("nj,njr->nr", L[:, i, :i], y[:, :i])) / L[:, i, i, None]
    x = np.empty_like(b)
    for i in range(d - 1, -1, -1):
        x[:, i] = (y[:, i] - np.einsum("nj,njr->nr", L[:, i + 1:, i], x[:, i + 1:])) / L[:, i, i, None]
    return x


def quadratic_gradient(uv: np.ndarray, values_center: np.ndarray, values_nbrs: np.ndarray) -> np.ndarray:
    """Linear part of the least-squares quadratic through each point and its neighbours.

    Parameters
    ----------
    uv : (n, k, 2) neighbour offsets in tangent coordinates.
    values_center : (n, m) values at the points; values_nbrs : (n, k, m) at the neighbours.

    Returns
    -------
    (n, 2, m) gradient in tangent coordinates.
    """
    y = np.concatenate([values_center[:, None, :], values_nbrs], axis=1)
    return np.matmul(quadratic_gradient_weights(uv), y)


def project_to_frames(offsets: np.ndarray, frames: np.ndarray, dims: int = 2) -> np.ndarray:
    """Coordinates of ``offsets`` (n, k, D) in the first ``dims`` columns of ``frames``: (n, k, dims)."""
    return np.einsum("nkd,ndj->nkj", offsets, frames[:, :, :dims])
