"""Gaussian-weighted discrete Laplace operators (paper section 3.2.1 and appendix A).

``(L f)_i = sum_j G_h(i, j) A_j (f_j - f_i)`` with ``G_h(i, j) = exp(-|p_i - p_j|^2 / 4h) / (4 pi h^2)``,
so that ``L = G D``. The three operators differ only in the area weights ``A``:

- Voronoi-Laplace: tangent-plane Voronoi cells of a point cloud,
- mesh-Laplace (Belkin-Sun-Wang 2008): one third of the one-ring area,
- PCD-Laplace (Belkin-Sun-Wang 2009): weights from a Delaunay triangulation of each point's own
  tangent plane, so ``A`` depends on the row and the operator is not symmetric.

Sign: ``L f`` approximates the Laplace-Beltrami operator, negative semi-definite (``L x = -2 x``
on the unit sphere).

Quadrature: the paper's area weights (``quadrature="areas"``, ``L = G D``), or, the pointwise
operators' default, the same kernel reweighted so that its tangential first moments vanish and
normalised by its second moments (:mod:`eigengrad.quadrature`, ``quadrature="moments"``), which
removes the error irregular samples put into the paper's form. Spectral bases use the paper's.

Kernel width ``h``: one number (:func:`global_h`, the spectral bases' default), or one per point
with ``h_ij = (h_i + h_j) / 2`` in the kernel (:func:`adaptive_h`, the pointwise operators'
default), which follows the local spacing and keeps ``G`` symmetric.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

from . import validation
from .areas import mesh_vertex_areas, triangle_areas, voronoi_areas
from .neighbors import knn, mean_spacing, project_to_frames, tangent_frames
from .quadrature import moment_stiffness

__all__ = [
    "voronoi_laplacian",
    "mesh_laplacian",
    "pcd_laplacian",
    "PointGeometry",
    "point_geometry",
    "gaussian_weights",
    "DEFAULT_H_FACTOR",
    "default_h",
    "global_h",
    "adaptive_h",
    "operator_h",
    "smoothed_spacing",
    "sampling_irregularity",
    "DEFAULT_TRUNCATION",
    "QUADRATURES",
    "laplacian_from_stiffness",
]

#: The single-width rule ``h = DEFAULT_H_FACTOR * s90^2`` (:func:`global_h`), with s90 the 90th
#: percentile over the points of their mean distance to their 10 nearest neighbours: about d0^2 on
#: evenly sampled data. The paper's reproduction passes it as ``h=``.
DEFAULT_H_FACTOR = 0.8
DEFAULT_H_PERCENTILE = 90.0
#: The Gaussian is cut where ``exp(-r^2 / 4h)`` falls below this fraction of its peak.
DEFAULT_TRUNCATION = 1e-4
#: Neighbours for spacing, tangent planes and the eigen-gradient.
K_SPACING = 10
#: Neighbours a point cloud's geometry finds once and keeps (the adaptive default's fits over
#: noisy f span 15): one wider query at construction costs less than a second one later.
K_KEPT = 15
#: Variable width ``h_i = c(q) s_ref^(2 - 2b) sbar_i^(2b)`` (:func:`adaptive_h`): ``sbar`` is the
#: local spacing after SPACING_ROUNDS rounds of averaging over the 10 nearest neighbours, which
#: makes it vary on a scale wider than the kernel (the symmetric widths cancel the first-order
#: error only then), s_ref its geometric mean, b = SPACING_EXPONENT. b = 1 keeps the same number
#: of points under every kernel; b < 1 widens the dense parts, where the quadrature error of a
#: given number of points is larger, and narrows the sparse ones, where the curvature bias is.
SPACING_ROUNDS = 300
SPACING_EXPONENT = 1.0
#: ``c(q) = C_REF (q / Q_REF)^C_EXPONENT``, clipped to C_RANGE, grows with the sampling's
#: irregularity q (:func:`sampling_irregularity`): irregular samples need more points under the
#: kernel to average out their quadrature error, regular ones a narrower kernel for less bias.
#: Q_REF is the irregularity of a Poisson-disk sampling (benchmarks/results_uneven_sampling.md).
C_REF = 3.0
Q_REF = 0.072
C_EXPONENT = 0.6
C_RANGE = (0.9, 4.0)
#: The adaptive width never puts more points under the kernel, on average, than this many times
#: the single-width rule does on the same points (the eigensolve's cost grows with them).
NEIGHBOUR_BUDGET = 1.4
#: The pointwise operators' quadratures: the default first, then the paper's ``L = G D``.
QUADRATURES = ("moments", "areas")


@dataclass
class PointGeometry:
    """Neighbourhood data computed once per point set and shared by every later step.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Checked positions.
    tree : scipy.spatial.cKDTree
        k-d tree of ``points``.
    knn_dist : ndarray, shape (n, 10)
        Distances to the 10 nearest neighbours, ascending, in the points' units.
    knn_idx : ndarray, shape (n, 10)
        Their indices.
    frames : ndarray, shape (n, 3, 3)
        PCA tangent frames, column 2 the unoriented normal.
    d0 : float
        Mean distance to the 10 nearest neighbours, in the points' units.
    more_idx : ndarray, shape (n, K_KEPT - 10), optional
        The next nearest neighbours after those 10, nearest first (int32), where they were found
        with them.
    cache : dict, optional
        Per-geometry results later steps reuse (e.g. the gradient's fit weights per k).

    Examples
    --------
    >>> from eigengrad import laplacian, shapes
    >>> geom = laplacian.point_geometry(shapes.icosphere(2)[0])
    >>> geom.knn_idx.shape, geom.more_idx.shape, geom.frames.shape, geom.local_spacing.shape
    ((162, 10), (162, 5), (162, 3, 3), (162,))
    """

    points: np.ndarray  # (n, 3)
    tree: cKDTree
    knn_dist: np.ndarray  # (n, 10)
    knn_idx: np.ndarray  # (n, 10)
    frames: np.ndarray  # (n, 3, 3) PCA frames, column 2 the unoriented normal
    d0: float  # mean distance to the 10 nearest neighbours
    more_idx: np.ndarray | None = None  # (n, K_KEPT - 10) int32, the next nearest
    #: Per-geometry results later steps reuse (e.g. the gradient's fit weights per k).
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def local_spacing(self) -> np.ndarray:
        """(n,) each point's own mean distance to its 10 nearest neighbours."""
        return self.knn_dist.mean(axis=1)


def point_geometry(points, name: str = "points", allow_duplicates: bool = False) -> PointGeometry:
    """Validate ``points`` and compute neighbours, spacing and tangent frames.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions, any unit of length; at least 12 points.
    name : str, optional
        The argument's name, used in error messages.
    allow_duplicates : bool, optional
        Admit coincident points (a mesh's seam vertices); a point cloud's Voronoi cells need
        distinct points.

    Returns
    -------
    PointGeometry
        The checked points and their neighbourhoods.

    Raises
    ------
    ValueError
        If the points are malformed, too few, or (unless allowed) duplicated.

    Examples
    --------
    >>> from eigengrad import laplacian, shapes
    >>> v = shapes.icosphere(2)[0]
    >>> geom = laplacian.point_geometry(v)
    >>> bool(abs(laplacian.point_geometry(3 * v).d0 - 3 * geom.d0) < 1e-12)
    True
    """
    p = validation.check_points(points, name, min_points=K_SPACING + 2)
    tree = cKDTree(p)
    dist, idx = knn(p, min(K_KEPT, p.shape[0] - 1), tree)
    more = idx[:, K_SPACING:].astype(np.int32)
    dist, idx = np.ascontiguousarray(dist[:, :K_SPACING]), np.ascontiguousarray(idx[:, :K_SPACING])
    if not allow_duplicates:
        validation.check_distinct(p, dist[:, 0], name)
    frames = tangent_frames(p, idx)
    return PointGeometry(p, tree, dist, idx, frames, mean_spacing(dist), more)


def global_h(geometry: PointGeometry) -> float:
    """The single kernel width ``DEFAULT_H_FACTOR * s90^2`` (see the constant's note).

    Parameters
    ----------
    geometry : PointGeometry
        The points.

    Returns
    -------
    h : float
        In the points' units squared.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> v = shapes.icosphere(3)[0]
    >>> geom = point_geometry(v)
    >>> bool(0.5 < global_h(geom) / geom.d0**2 < 1.5)
    True
    >>> bool(abs(global_h(point_geometry(10 * v)) / global_h(geom) - 100) < 1e-9)  # length squared
    True
    """
    return float(DEFAULT_H_FACTOR * np.percentile(geometry.local_spacing, DEFAULT_H_PERCENTILE) ** 2)


def smoothed_spacing(geometry: PointGeometry, rounds: int = SPACING_ROUNDS) -> np.ndarray:
    """Each point's mean distance to its 10 nearest neighbours, averaged ``rounds`` times.

    One round replaces every value by the mean of itself and its neighbours' mean, a diffusion
    step on the neighbour graph: after r rounds the spacing varies on about ``sqrt(r)`` spacings.

    Parameters
    ----------
    geometry : PointGeometry
        The points.
    rounds : int, optional
        Rounds of averaging, >= 0.

    Returns
    -------
    ndarray, shape (n,)
        float, in the points' units (a length).

    Examples
    --------
    >>> from eigengrad import shapes
    >>> geom = point_geometry(shapes.icosphere(3)[0])
    >>> s = smoothed_spacing(geom)
    >>> bool(s.std() < geom.local_spacing.std())
    True
    """
    n, k = geometry.knn_idx.shape
    rows = np.repeat(np.arange(n), k)
    M = sp.csr_matrix((np.full(n * k, 0.5 / k), (rows, geometry.knn_idx.ravel())), shape=(n, n))
    M = (M + 0.5 * sp.identity(n, format="csr")).tocsr()
    s = geometry.local_spacing.copy()
    for _ in range(int(rounds)):
        s = M @ s
    return s


def sampling_irregularity(geometry: PointGeometry) -> float:
    """How irregular the sampling is: the median of ``|s_i^2 / mean_j s_j^2 - 1|`` over the points
    (``s`` the local spacing, ``j`` over each point's 10 nearest neighbours).

    Independent of the density's variation and of the units; small for regular samplings
    (icosphere, centroidal Voronoi), larger for Poisson-disk and independent samples.

    Parameters
    ----------
    geometry : PointGeometry
        The points.

    Returns
    -------
    q : float
        Dimensionless, >= 0.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> regular = sampling_irregularity(point_geometry(shapes.icosphere(3)[0]))
    >>> random = sampling_irregularity(point_geometry(shapes.sample_sphere(500, "uniform", spacing="random")))
    >>> bool(regular < 0.05 < random)
    True
    """
    s2 = geometry.local_spacing**2
    return float(np.median(np.abs(s2 / s2[geometry.knn_idx].mean(axis=1) - 1.0)))


def adaptive_h(geometry: PointGeometry, rounds: int = SPACING_ROUNDS, exponent: float = SPACING_EXPONENT,
               c_ref: float = C_REF) -> np.ndarray:
    """The per-point kernel width ``h_i = c(q) s_ref^(2 - 2b) sbar_i^(2b)`` (see SPACING_ROUNDS and
    C_REF), scaled down where it would exceed NEIGHBOUR_BUDGET.

    Parameters
    ----------
    geometry : PointGeometry
        The points.
    rounds : int, optional
        The rule's constant SPACING_ROUNDS.
    exponent : float, optional
        The rule's constant SPACING_EXPONENT.
    c_ref : float, optional
        The rule's constant C_REF.

    Returns
    -------
    h : ndarray, shape (n,)
        float, in the points' units squared, positive and smooth over the points.

    Examples
    --------
    Wider where the polar sampling is sparse (the south), narrower where it is dense:

    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(800, "polar", contrast=5.0, spacing="blue")
    >>> h = adaptive_h(point_geometry(p))
    >>> h.shape, bool(h.min() > 0), bool(h[p[:, 2] < -0.8].mean() > h[p[:, 2] > 0.8].mean())
    ((800,), True, True)
    """
    q = sampling_irregularity(geometry)
    c = float(np.clip(c_ref * (q / Q_REF) ** C_EXPONENT, *C_RANGE))
    s = smoothed_spacing(geometry, rounds)
    s_ref = float(np.exp(np.mean(np.log(s))))
    h = c * s_ref**2 * (s / s_ref) ** (2.0 * exponent)
    # Points under a kernel of width h at a point of spacing s: about h / s^2 times a constant.
    inv_s2 = 1.0 / geometry.local_spacing**2
    ratio = float(np.mean(h * inv_s2) / (global_h(geometry) * np.mean(inv_s2)))
    return h * min(1.0, NEIGHBOUR_BUDGET / ratio)


def default_h(geometry: PointGeometry) -> float:
    """The kernel width ``h=None`` stands for in a spectral basis: :func:`global_h`.

    The pointwise operators' None is :func:`adaptive_h` (:func:`operator_h`); ``h="adaptive"``
    and ``h="global"`` name either anywhere.

    Parameters
    ----------
    geometry : PointGeometry
        The points.

    Returns
    -------
    float
        In the points' units squared.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> geom = point_geometry(shapes.icosphere(3)[0])
    >>> default_h(geom) == global_h(geom)
    True
    """
    return global_h(geometry)


def resolve_h(h, geometry: PointGeometry) -> np.ndarray | float:
    """``h`` as given (a number, or an (n,) array for a per-point width), :func:`default_h` for
    None, :func:`global_h` for ``"global"`` or :func:`adaptive_h` for ``"adaptive"``.

    A per-point width must vary smoothly on the kernel's scale: the pairwise widths
    ``(h_i + h_j) / 2`` only cancel the first-order error when they do.
    """
    if h is None:
        return default_h(geometry)
    if isinstance(h, str):
        if h == "global":
            return global_h(geometry)
        if h == "adaptive":
            return adaptive_h(geometry)
        raise ValueError(f"h must be a positive number, an (n,) array, 'global', 'adaptive' or None, got {h!r}")
    arr = np.asarray(h, dtype=np.float64)
    if arr.ndim == 0:
        return validation.check_positive(h, "h")
    n = geometry.points.shape[0]
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"a per-point h must be ({n},) finite positive, got array of shape {arr.shape}")
    return arr


def operator_h(h, geometry: PointGeometry) -> np.ndarray | float:
    """The width of the pointwise operators (:func:`voronoi_laplacian` and its kin): as
    :func:`resolve_h`, but None stands for :func:`adaptive_h`.

    The pointwise Laplacian of irregular samples needs many points under the kernel to average
    out its quadrature error; a spectral basis integrates that error away and keeps the single
    width, whose smaller curvature bias its eigenvalues prefer (benchmarks/RESULTS.md).

    Parameters
    ----------
    h : float, ndarray of shape (n,), str or None
        A width, ``"global"``, ``"adaptive"`` or None.
    geometry : PointGeometry
        The points.

    Returns
    -------
    float or ndarray, shape (n,)
        In the points' units squared.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> geom = point_geometry(shapes.icosphere(3)[0])
    >>> operator_h(None, geom).shape, operator_h("global", geom) == global_h(geom)
    ((642,), True)
    """
    return resolve_h("adaptive" if h is None else h, geometry)


def gaussian_weights(geometry: PointGeometry, h, truncation: float = DEFAULT_TRUNCATION) -> sp.csr_matrix:
    """Symmetric sparse matrix of ``G_h(i, j)`` for ``i != j`` within the truncation radius.

    A per-point ``h`` uses ``h_ij = (h_i + h_j) / 2``, which keeps the matrix symmetric; the
    first-order drift of a varying width cancels for the ``1 / (4 pi h^2)`` normalisation.

    Parameters
    ----------
    geometry : PointGeometry
        The points.
    h : float or ndarray, shape (n,)
        Kernel width, in the points' units squared.
    truncation : float, optional
        The kernel is dropped where it falls below this fraction of its peak.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
        Non-negative, symmetric, zero diagonal.

    Examples
    --------
    >>> from eigengrad import laplacian, shapes
    >>> geom = laplacian.point_geometry(shapes.icosphere(2)[0])
    >>> W = laplacian.gaussian_weights(geom, laplacian.global_h(geom))
    >>> W.shape, bool(abs(W - W.T).max() == 0), bool(W.diagonal().max() == 0), bool(W.min() >= 0)
    ((162, 162), True, True, True)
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


def _pairs_within(tree: cKDTree, p: np.ndarray, radius: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """Unordered pairs (i < j) with |p_i - p_j| < max(radius_i, radius_j), each listed once."""
    n = p.shape[0]
    counts = tree.query_ball_point(p, radius, return_length=True, workers=-1)
    # Rows of similar neighbour counts together, so each chunk asks for few more than it needs.
    order = np.argsort(counts, kind="stable")
    out = []
    for lo in range(0, n, chunk):
        rows = order[lo : lo + chunk]
        kmax = max(2, int(counts[rows].max()))  # k >= 2 keeps the result two-dimensional
        dist, idx = tree.query(p[rows], k=kmax, distance_upper_bound=float(radius[rows].max()), workers=-1)
        a = np.broadcast_to(rows[:, None], idx.shape)
        m = (dist < radius[rows, None]) & (idx != a) & (idx < n)
        a, b, d = a[m], idx[m], dist[m]
        # A pair both ends see is kept from its smaller end only.
        keep = (d >= radius[b]) | (a < b)
        a, b = a[keep], b[keep]
        out.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1))
    return np.concatenate(out)


def laplacian_from_weights(W: sp.csr_matrix, areas: np.ndarray) -> sp.csr_matrix:
    """``L = G D``: off-diagonal ``W_ij A_j``, rows summing to zero."""
    L = (W @ sp.diags(areas)).tocsr()
    return (L - sp.diags(np.asarray(L.sum(axis=1)).ravel())).tocsr()


def laplacian_from_stiffness(S: sp.csr_matrix, mass: np.ndarray) -> sp.csr_matrix:
    """``L = diag(mass)^-1 (S - diag(S 1))``: rows summing to zero."""
    L = S - sp.diags(np.asarray(S.sum(axis=1)).ravel())
    return (sp.diags(1.0 / mass) @ L).tocsr()


def pointwise_laplacian(geometry: PointGeometry, areas: np.ndarray, h, truncation: float,
                        quadrature: str) -> sp.csr_matrix:
    """The Gaussian operator of :func:`voronoi_laplacian` and :func:`mesh_laplacian` on any areas."""
    quadrature = validation.check_choice(quadrature, QUADRATURES, "quadrature")
    W = gaussian_weights(geometry, operator_h(h, geometry), truncation)
    if quadrature == "areas":
        return laplacian_from_weights(W, areas)
    S, mass = moment_stiffness(geometry.points, geometry.frames, W, areas)
    return laplacian_from_stiffness(S, mass)


def voronoi_laplacian(points, h=None, truncation: float = DEFAULT_TRUNCATION, quadrature: str = "moments"):
    """The paper's point-cloud operator ("Voronoi-Laplace").

    Parameters
    ----------
    points : array_like, shape (n, 3)
        float array.
    h : float, ndarray of shape (n,), str or None, optional
        Kernel width (units of length squared); a number, an (n,) array, ``"global"`` for the
        single width :func:`global_h` (the spectral bases' default and the earlier versions'), or
        None for :func:`adaptive_h`, which keeps the pointwise error down on unevenly and
        irregularly sampled points (benchmarks/RESULTS.md, "Uneven sampling").
    truncation : float, optional
        The kernel is dropped where it falls below this fraction of its peak.
    quadrature : {"moments", "areas"}, optional
        ``"moments"``: the kernel reweighted so that every point's tangential first moment
        vanishes, normalised by its second moment (:func:`eigengrad.quadrature.moment_stiffness`);
        exact for linear functions on a plane and far less sensitive to irregular sampling.
        ``"areas"``: the paper's ``L = G D`` with the Voronoi areas.

    Returns
    -------
    L : scipy.sparse.csr_matrix, shape (n, n)
        ``L @ f`` approximates the Laplace-Beltrami of f (negative semi-definite sign: on the unit
        sphere ``L @ x`` is about ``-2 x``), in the units of f per unit length squared. Rows sum
        to zero; ``diag(A) @ L`` is symmetric for ``"areas"``, ``diag(m) @ L`` for
        ``"moments"``, m the second-moment mass :func:`eigengrad.quadrature.moment_stiffness`
        returns with the stiffness.
    areas : ndarray, shape (n,)
        Voronoi areas ``A``, in the points' units squared.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import laplacian, shapes
    >>> v, _ = shapes.icosphere(3)
    >>> L, areas = laplacian.voronoi_laplacian(v)
    >>> L.shape, bool(abs(areas.sum() / (4 * np.pi) - 1) < 0.02)
    ((642, 642), True)
    >>> bool(np.abs(L @ v[:, 0] + 2 * v[:, 0]).max() < 0.1), bool(np.abs(L @ np.ones(642)).max() < 1e-9)
    (True, True)
    """
    geom = point_geometry(points)
    areas = voronoi_areas(geom.points, geom.tree, geom.frames)
    return pointwise_laplacian(geom, areas, h, truncation, quadrature), areas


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


def mesh_laplacian(vertices, faces, h=None, truncation: float = DEFAULT_TRUNCATION, quadrature: str = "moments"):
    """Belkin-Sun-Wang 2008 mesh-Laplace: Gaussian weights with one-third one-ring areas.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.
    h : float, ndarray of shape (n,), str or None, optional
        As for :func:`voronoi_laplacian` (None: :func:`adaptive_h` of the vertices).
    truncation : float, optional
        As for :func:`voronoi_laplacian`.
    quadrature : {"moments", "areas"}, optional
        As for :func:`voronoi_laplacian`; ``"areas"`` is Belkin-Sun-Wang's ``L = G D``.

    Returns
    -------
    L : scipy.sparse.csr_matrix, shape (n, n)
        As for :func:`voronoi_laplacian`.
    areas : ndarray, shape (n,)
        One third of each vertex's one-ring area, in the vertices' units squared.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import laplacian, shapes
    >>> v, f = shapes.icosphere(3)
    >>> L, areas = laplacian.mesh_laplacian(v, f)
    >>> bool(np.abs(L @ v[:, 0] + 2 * v[:, 0]).max() < 0.1)
    True
    """
    geom, _, areas = mesh_geometry(vertices, faces)
    return pointwise_laplacian(geom, areas, h, truncation, quadrature), areas


def pcd_laplacian(points, h=None, truncation: float = DEFAULT_TRUNCATION):
    """Belkin-Sun-Wang 2009 PCD-Laplace, for the paper's comparison rows only.

    Row ``i`` integrates over a Delaunay triangulation of the points within the kernel radius of
    ``p_i``, projected on ``p_i``'s tangent plane: ``A_j^(i)`` is one third of the area of those
    local triangles at ``j``. The weights depend on the row, so the operator is not symmetric
    and may have complex eigenvalues.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions.
    h : float, ndarray of shape (n,), str or None, optional
        As for :func:`voronoi_laplacian`.
    truncation : float, optional
        As for :func:`voronoi_laplacian`.

    Returns
    -------
    L : scipy.sparse.csr_matrix, shape (n, n)
        As for :func:`voronoi_laplacian`, not symmetric.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import laplacian, shapes
    >>> v, _ = shapes.icosphere(3)
    >>> L = laplacian.pcd_laplacian(v, h="global")
    >>> L.shape, bool(np.abs(L @ np.ones(642)).max() < 1e-9), bool(np.abs(L @ v[:, 0] + 2 * v[:, 0]).max() < 0.5)
    ((642, 642), True, True)
    """
    geom = point_geometry(points)
    p = geom.points
    n = p.shape[0]
    W = gaussian_weights(geom, operator_h(h, geom), truncation)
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
