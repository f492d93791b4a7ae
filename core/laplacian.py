"""Gaussian-weighted discrete Laplace operators (paper section 3.2.1 and appendix A).

``(L f)_i = sum_j G_h(i, j) A_j (f_j - f_i)`` with ``G_h(i, j) = exp(-|p_i - p_j|^2 / 4h) / (4 pi h^2)``,
so that ``L = G D``. The three operators differ only in the area weights ``A``:

- Voronoi-Laplace: tangent-plane Voronoi cells of a point cloud,
- mesh-Laplace (Belkin-Sun-Wang 2008): one third of the one-ring area,
- PCD-Laplace (Belkin-Sun-Wang 2009): weights from a Delaunay triangulation of each point's own
  tangent plane, so ``A`` depends on the row and the operator is not symmetric.

Sign: ``L f`` approximates the Laplace-Beltrami operator, negative semi-definite (``L x = -2 x``
on the unit sphere).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

from . import validation
from .areas import mesh_vertex_areas, triangle_areas, voronoi_areas
from .neighbors import knn, mean_spacing, project_to_frames, tangent_frames

__all__ = [
    "voronoi_laplacian",
    "mesh_laplacian",
    "pcd_laplacian",
    "PointGeometry",
    "point_geometry",
    "gaussian_weights",
    "DEFAULT_H_FACTOR",
    "DEFAULT_TRUNCATION",
]

#: Default kernel width ``h = DEFAULT_H_FACTOR * s90^2``, with s90 the 90th percentile over the
#: points of their mean distance to their 10 nearest neighbours: about d0^2 on evenly sampled
#: data, and wide enough for the sparse parts of unevenly sampled data (benchmarks/RESULTS.md).
DEFAULT_H_FACTOR = 0.8
DEFAULT_H_PERCENTILE = 90.0
#: The Gaussian is cut where ``exp(-r^2 / 4h)`` falls below this fraction of its peak.
DEFAULT_TRUNCATION = 1e-4
#: Neighbours for spacing, tangent planes and the eigen-gradient.
K_SPACING = 10


@dataclass
class PointGeometry:
    """Neighbourhood data computed once per point set and shared by every later step."""

    points: np.ndarray  # (n, 3)
    tree: cKDTree
    knn_dist: np.ndarray  # (n, 10)
    knn_idx: np.ndarray  # (n, 10)
    frames: np.ndarray  # (n, 3, 3) PCA frames, column 2 the unoriented normal
    d0: float  # mean distance to the 10 nearest neighbours
    #: Per-geometry results later steps reuse (e.g. the gradient's fit weights per k).
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def local_spacing(self) -> np.ndarray:
        """(n,) each point's own mean distance to its 10 nearest neighbours."""
        return self.knn_dist.mean(axis=1)


def point_geometry(points, name: str = "points", allow_duplicates: bool = False) -> PointGeometry:
    """Validate ``points`` and compute neighbours, spacing and tangent frames.

    ``allow_duplicates`` admits coincident points (a mesh's seam vertices); a point cloud's
    Voronoi cells need distinct points."""
    p = validation.check_points(points, name, min_points=K_SPACING + 2)
    tree = cKDTree(p)
    dist, idx = knn(p, K_SPACING, tree)
    if not allow_duplicates:
        validation.check_distinct(p, dist[:, 0], name)
    frames = tangent_frames(p, idx)
    return PointGeometry(p, tree, dist, idx, frames, mean_spacing(dist))


def default_h(geometry: PointGeometry) -> float:
    """``DEFAULT_H_FACTOR * s90^2`` (see the constant's note)."""
    return float(DEFAULT_H_FACTOR * np.percentile(geometry.local_spacing, DEFAULT_H_PERCENTILE) ** 2)


def resolve_h(h, geometry: PointGeometry) -> np.ndarray | float:
    """``h`` as given (a number, or an (n,) array for a per-point width), or :func:`default_h`.

    A per-point width must vary smoothly on the kernel's scale: the pairwise widths
    ``(h_i + h_j) / 2`` only cancel the first-order error when they do.
    """
    if h is None:
        return default_h(geometry)
    if isinstance(h, str):
        raise ValueError(f"h must be a positive number, an (n,) array or None, got {h!r}")
    arr = np.asarray(h, dtype=np.float64)
    if arr.ndim == 0:
        return validation.check_positive(h, "h")
    n = geometry.points.shape[0]
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"a per-point h must be ({n},) finite positive, got array of shape {arr.shape}")
    return arr


def gaussian_weights(geometry: PointGeometry, h, truncation: float = DEFAULT_TRUNCATION) -> sp.csr_matrix:
    """Symmetric sparse matrix of ``G_h(i, j)`` for ``i != j`` within the truncation radius.

    A per-point ``h`` uses ``h_ij = (h_i + h_j) / 2``, which keeps the matrix symmetric; the
    first-order drift of a varying width cancels for the ``1 / (4 pi h^2)`` normalisation.
    """
    truncation = validation.check_positive(truncation, "truncation")
    if truncation >= 1:
        raise ValueError(f"truncation must be in (0, 1), got {truncation}")
    p = geometry.points
    n = p.shape[0]
    cut = 4.0 * np.log(1.0 / truncation)  # r^2 < cut * h
    h_arr = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
    radius = np.sqrt(cut * h_arr)
    if np.ptp(h_arr) == 0:
        pairs = geometry.tree.query_pairs(float(radius[0]), output_type="ndarray")
    else:
        pairs = _pairs_within(geometry.tree, p, radius)
    i, j = pairs[:, 0], pairs[:, 1]
    d2 = np.einsum("ij,ij->i", p[i] - p[j], p[i] - p[j])
    hij = 0.5 * (h_arr[i] + h_arr[j])
    keep = d2 < cut * hij
    i, j, d2, hij = i[keep], j[keep], d2[keep], hij[keep]
    w = np.exp(-d2 / (4.0 * hij)) / (4.0 * np.pi * hij**2)
    upper = sp.coo_matrix((w, (i, j)), shape=(n, n))
    return (upper + upper.T).tocsr()


def _pairs_within(tree: cKDTree, p: np.ndarray, radius: np.ndarray, chunk: int = 32768) -> np.ndarray:
    """Unordered pairs (i < j) with |p_i - p_j| < max(radius_i, radius_j)."""
    counts = tree.query_ball_point(p, radius, return_length=True, workers=-1)
    out = []
    for lo in range(0, p.shape[0], chunk):
        hi = min(p.shape[0], lo + chunk)
        kmax = int(counts[lo:hi].max())
        dist, idx = tree.query(p[lo:hi], k=kmax, workers=-1)
        rows = np.arange(lo, hi)[:, None].repeat(kmax, axis=1)
        m = (dist < radius[lo:hi, None]) & (idx != rows) & (idx < p.shape[0])
        a, b = rows[m], idx[m]
        out.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1))
    pairs = np.unique(np.concatenate(out), axis=0)
    return pairs


def laplacian_from_weights(W: sp.csr_matrix, areas: np.ndarray) -> sp.csr_matrix:
    """``L = G D``: off-diagonal ``W_ij A_j``, rows summing to zero."""
    L = (W @ sp.diags(areas)).tocsr()
    return (L - sp.diags(np.asarray(L.sum(axis=1)).ravel())).tocsr()


def voronoi_laplacian(points, h=None, truncation: float = DEFAULT_TRUNCATION):
    """The paper's point-cloud operator ("Voronoi-Laplace").

    Parameters
    ----------
    points : (n, 3) float array.
    h : kernel width (units of length squared); a number, an (n,) array, or None for
        :func:`default_h`.
    truncation : the kernel is dropped where it falls below this fraction of its peak.

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix, ``L @ f`` approximates the Laplace-Beltrami of f.
    areas : (n,) Voronoi areas ``A``.
    """
    geom = point_geometry(points)
    areas = voronoi_areas(geom.points, geom.tree, geom.frames)
    W = gaussian_weights(geom, resolve_h(h, geom), truncation)
    return laplacian_from_weights(W, areas), areas


def mesh_geometry(vertices, faces):
    """Validate a triangle mesh; returns (PointGeometry of its vertices, faces, one-third areas)."""
    v = validation.check_points(vertices, "vertices", min_points=3)
    f = validation.check_faces(faces, v.shape[0])
    tri = triangle_areas(v, f)
    scale = float(np.ptp(v, axis=0).max())
    flat = tri <= 1e-14 * scale**2
    if flat.all():
        raise ValueError(f"faces: all {f.shape[0]} triangles have zero area")
    areas = mesh_vertex_areas(v, f[~flat])
    orphan = areas <= 0
    if orphan.any():
        idx = np.flatnonzero(orphan)
        raise ValueError(
            f"vertices: {idx.size} vertices belong to no triangle of positive area (first: {idx[:5].tolist()}); "
            "remove them or use the point-cloud operator"
        )
    if v.shape[0] < K_SPACING + 2:
        raise ValueError(f"vertices: need at least {K_SPACING + 2} vertices, got {v.shape[0]}")
    tree = cKDTree(v)
    dist, idx = knn(v, K_SPACING, tree)
    geom = PointGeometry(v, tree, dist, idx, tangent_frames(v, idx), mean_spacing(dist))
    return geom, f, areas


def mesh_laplacian(vertices, faces, h=None, truncation: float = DEFAULT_TRUNCATION):
    """Belkin-Sun-Wang 2008 mesh-Laplace: Gaussian weights with one-third one-ring areas.

    Returns
    -------
    L : (n, n) csr_matrix; areas : (n,) one third of each vertex's one-ring area.
    """
    geom, _, areas = mesh_geometry(vertices, faces)
    W = gaussian_weights(geom, resolve_h(h, geom), truncation)
    return laplacian_from_weights(W, areas), areas


def pcd_laplacian(points, h=None, truncation: float = DEFAULT_TRUNCATION):
    """Belkin-Sun-Wang 2009 PCD-Laplace, for the paper's comparison rows only.

    Row ``i`` integrates over a Delaunay triangulation of the points within the kernel radius of
    ``p_i``, projected on ``p_i``'s tangent plane: ``A_j^(i)`` is one third of the area of those
    local triangles at ``j``. The weights depend on the row, so the operator is not symmetric
    and may have complex eigenvalues.

    Returns
    -------
    L : (n, n) csr_matrix.
    """
    geom = point_geometry(points)
    p = geom.points
    n = p.shape[0]
    W = gaussian_weights(geom, resolve_h(h, geom), truncation)
    values = np.empty_like(W.data)
    for i in range(n):  # one planar Delaunay per point; a comparison operator, not a hot path
        lo, hi = W.indptr[i], W.indptr[i + 1]
        cols = W.indices[lo:hi]
        local = np.concatenate([[i], cols])
        q = project_to_frames((p[local] - p[i])[None], geom.frames[i : i + 1])[0]
        if cols.size < 3:
            values[lo:hi] = 0.0
            continue
        tri = Delaunay(q, qhull_options="QJ").simplices
        e1, e2 = q[tri[:, 1]] - q[tri[:, 0]], q[tri[:, 2]] - q[tri[:, 0]]
        ta = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        a = np.bincount(tri.ravel(), weights=np.repeat(ta / 3.0, 3), minlength=local.size)
        values[lo:hi] = W.data[lo:hi] * a[1:]
    L = sp.csr_matrix((values, W.indices.copy(), W.indptr.copy()), shape=(n, n))
    return (L - sp.diags(np.asarray(L.sum(axis=1)).ravel())).tocsr()
