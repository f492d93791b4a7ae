"""Two-level eigensolver for large clouds: solve on a subsample, prolongate, refine.

The first eigenfunctions of the Laplacian are smooth, so a well-spread subsample of the points
resolves them. The subsample's eigenpairs are computed exactly (shift-invert), extended to every
point by the Nystrom formula of the Gaussian operator,

    phi(x) = sum_j G_c(x, p_j) A_j phi(p_j) / (sum_j G_c(x, p_j) A_j - lambda),

which is ``(L phi)(x) = -lambda phi(x)`` solved for ``phi(x)``, and then refined by a
Rayleigh-Ritz step with the full operator on all points (the generalized problem
``K y = lambda M y`` with ``K = D (-G) D``, ``M = D`` restricted to the extended vectors). The
result is an exact D-orthonormal eigenbasis of the full operator restricted to that subspace;
the full operator is applied in row blocks and never stored.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import validation
from ..areas import voronoi_cells
from ..laplacian import PointGeometry, default_h, gaussian_weights, point_geometry
from ..progress import Progress
from .choice import COARSE_MAX, COARSE_MIN, check_n_eigs, check_single_width, check_truncation, coarse_size
from .direct import companion_operator, solve_spectrum
from .subspace import canonical_signs, preconditioned_corrections, rayleigh_ritz, smoothing_step, stiffness_from_means
from .threads import blas_for_blocks, over_row_blocks, with_limited_blas, worker_count

__all__ = ["multilevel_spectrum", "spread_subsample", "in_tree_order", "kernel_row_blocks", "BlockedStiffness",
           "COARSE_POINTS"]

#: Extra coarse eigenpairs kept in the subspace, as a fraction of those asked for; the last
#: ones converge slowest, so they are kept until the end and dropped there.
OVERSAMPLE = 0.6
#: Preconditioned correction steps on the full cloud after the Rayleigh-Ritz step.
CORRECTIONS = 1
#: Smoothing steps after the corrections (they take out the roughness the companion's solves leave).
SMOOTHING = 1
#: The full cloud's Gaussian weights are kept between products up to this size (bytes).
CACHE_BYTES = 1.0e9
#: Rows of the Gaussian weights built at a time by each worker: the pair search's records and
#: the sparse block's construction take about 80 bytes a pair while a block is built.
KERNEL_BLOCK_ROWS = 8192
COARSE_POINTS = (COARSE_MIN, COARSE_MAX)
#: Smoothing steps of the subsample's own "ritz" solve: its eigenvectors only start the
#: prolongation, which the refinement's own smoothing step follows.
COARSE_SMOOTHING = 1
#: Kernel cut-off of the prolongation (the Nystrom extension of the subsample's eigenvectors):
#: it only starts the refinement, so a shorter reach than the operator's will do.
PROLONGATION_TRUNCATION = 1e-2


def spread_subsample(points: np.ndarray, m: int) -> np.ndarray:
    """Indices of about ``m`` well-spread points.

    One point per occupied voxel, the one nearest its voxel's centre, with the voxel size
    chosen (bisected on a log scale) so that about ``m`` voxels are occupied.

    Parameters
    ----------
    points : (n, 3) array
        Positions.
    m : int
        Points wanted; all ``n`` when ``m >= n``.

    Returns
    -------
    (about m,) int array
        Sorted indices into ``points``, within 2% of ``m`` when the bisection converges.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> sub = spread_subsample(shapes.icosphere(4)[0], 500)
    >>> bool(abs(sub.size - 500) <= 10)
    True
    """
    n = points.shape[0]
    if m >= n:
        return np.arange(n)
    lo = points.min(axis=0)
    extent = float(np.ptp(points, axis=0).max())
    # Occupied voxels grow like size^-2 on a surface: bisect the size on a log scale.
    a, b = extent / np.sqrt(50.0 * m), extent / np.sqrt(m / 50.0)
    best = None
    for _ in range(30):
        size = np.sqrt(a * b)
        keys = np.floor((points - lo) / size).astype(np.int64)
        # One integer per voxel, ordered as the voxels' (x, y, z) keys: a 1-d unique is many
        # times faster than a unique of rows.
        span = keys.max(axis=0) + 1
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
        occupied = counts.size
        best = (size, keys, inverse.ravel())
        if abs(occupied - m) <= 0.02 * m:
            break
        if occupied > m:
            a = size
        else:
            b = size
    size, keys, inverse = best
    centre = (keys + 0.5) * size + lo
    d2 = np.einsum("ij,ij->i", points - centre, points - centre)
    order = np.lexsort((d2, inverse))
    first = np.ones(n, bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return np.sort(order[first])


def kernel_row_blocks(tree: cKDTree, rows_points: np.ndarray, h: float, truncation: float,
                      exclude_self_offset: int | None = None, workers: int = -1):
    """Gaussian kernel ``exp(-r^2 / 4h) / (4 pi h^2)`` between ``rows_points`` and the tree's points.

    Only pairs within the truncation radius ``sqrt(4 h log(1 / truncation))`` are kept.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Over ``tree.n`` points.
    rows_points : (r, 3) array
        Positions of the rows, in the tree points' units.
    h : float
        Kernel width, length^2.
    truncation : float
        In (0, 1).
    exclude_self_offset : int, optional
        When the rows are the tree's own points starting at that index: drop the diagonal.
    workers : int
        Threads of the k-d tree queries: -1 for :func:`~eigengrad.solvers.threads.worker_count`,
        1 inside a thread pool that already uses every core.

    Returns
    -------
    (r, tree.n) scipy.sparse.csr_matrix

    Examples
    --------
    >>> import numpy as np
    >>> from scipy.spatial import cKDTree
    >>> p = np.array([[0.0, 0, 0], [0.1, 0, 0], [5.0, 0, 0]])
    >>> kernel_row_blocks(cKDTree(p), p[:1], 0.01, 1e-4).nnz      # itself and its neighbour
    2
    """
    cut = 4.0 * np.log(1.0 / truncation)
    radius = float(np.sqrt(cut * h))
    r = len(rows_points)
    parts = 1 if workers == 1 else min(r, worker_count() if workers in (-1, None) else max(1, int(workers)))
    bounds = np.linspace(0, r, parts + 1).astype(int)

    def rows(lo, hi):
        # A dual-tree traversal (rows' tree against the points') finds every pair within the
        # radius at once; it releases the GIL, so that row blocks run in parallel threads.
        found = cKDTree(rows_points[lo:hi]).sparse_distance_matrix(tree, radius, output_type="ndarray")
        i, j, d = found["i"], found["j"], found["v"]
        if exclude_self_offset is not None:
            keep = j != i + (lo + exclude_self_offset)
            i, j, d = i[keep], j[keep], d[keep]
        del found
        w = np.exp(-(d * d) / (4.0 * h)) / (4.0 * np.pi * h * h)
        return sp.csr_matrix((w, (i, j)), shape=(hi - lo, tree.n))

    if parts == 1:
        return rows(0, r)
    with ThreadPoolExecutor(max_workers=parts) as pool:
        blocks = list(pool.map(lambda b: rows(*b), zip(bounds[:-1], bounds[1:])))
    return sp.vstack(blocks, format="csr")


def in_tree_order(geom: PointGeometry) -> tuple[cKDTree, np.ndarray]:
    """A k-d tree over the points put in the leaf order of their own tree.

    Points close in space become close in memory, so that a row block of the Gaussian
    operator and its products read a few contiguous stretches of a block of vectors instead
    of rows scattered over all of it (the products are bound by memory, not arithmetic). Only
    the positions are reordered (the neighbour lists and frames are not needed there).

    Parameters
    ----------
    geom : PointGeometry
        Of n points.

    Returns
    -------
    tree : scipy.spatial.cKDTree
        Over the reordered points ``tree.data``: point ``i`` is point ``order[i]`` of ``geom``.
    order : (n,) int array
        A permutation of ``range(n)``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> tree, order = in_tree_order(geom)
    >>> bool(np.array_equal(tree.data, geom.points[order])), sorted(order.tolist()) == list(range(162))
    (True, True)
    """
    order = np.asarray(geom.tree.indices, dtype=np.intp)
    return cKDTree(geom.points[order]), order


class BlockedStiffness:
    """``Q -> K Q`` with ``K = D (-G) D``, the Gaussian weights built in row blocks.

    The blocks are kept for the next product while they fit in ``cache_bytes``, else rebuilt
    each time, so that the full operator is never stored on large clouds.

    Parameters
    ----------
    tree : scipy.spatial.cKDTree
        Over the n points (``tree.data``).
    areas : (n,) array
    h : float
    truncation : float
    cache_bytes : float
        Memory for kept blocks.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry, gaussian_weights
    >>> from eigengrad.solvers.subspace import stiffness_product
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> areas, Q = np.full(162, 4 * np.pi / 162), np.random.default_rng(0).normal(size=(162, 3))
    >>> K = BlockedStiffness(geom.tree, areas, 0.05, 1e-4)
    >>> W = gaussian_weights(geom, 0.05, 1e-4)
    >>> bool(np.allclose(K(Q), stiffness_product(W, areas, Q))), bool(np.allclose(K.row_sums(), W @ areas))
    (True, True)
    """

    def __init__(self, tree: cKDTree, areas: np.ndarray, h: float, truncation: float,
                 cache_bytes: float = CACHE_BYTES):
        self.tree, self.areas, self.h, self.truncation = tree, areas, float(h), truncation
        self.cache_bytes = cache_bytes
        self._blocks: dict[int, tuple] = {}
        self._cached_bytes = 0
        self._rowsum = np.full(tree.n, np.nan)

    def _block(self, lo: int, hi: int):
        """Rows ``lo:hi`` of ``W D`` (the weights scaled by the columns' areas, so that a
        product needs no scaled copy of its block) and of the row sums ``W A``."""
        if lo in self._blocks:
            return self._blocks[lo]
        WD = kernel_row_blocks(self.tree, self.tree.data[lo:hi], self.h, self.truncation,
                               exclude_self_offset=lo, workers=1)
        WD.data *= self.areas[WD.indices]
        entry = (WD, np.asarray(WD.sum(axis=1)).ravel())
        self._rowsum[lo:hi] = entry[1]
        size = WD.data.nbytes + WD.indices.nbytes + WD.indptr.nbytes
        # Blocks are built a few at a time in threads: the budget is approximate.
        if self._cached_bytes + size <= self.cache_bytes:
            self._blocks[lo] = entry
            self._cached_bytes += size
        return entry

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        return stiffness_from_means(Q, self.means(Q), self.row_sums(), self.areas)

    def means(self, Q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``W D Q`` (:func:`~eigengrad.solvers.subspace.kernel_means`), in ``out`` where given."""
        if out is None:
            out = np.empty_like(Q)

        def block(lo, hi):
            out[lo:hi] = self._block(lo, hi)[0] @ Q

        over_row_blocks(self.tree.n, block, rows=KERNEL_BLOCK_ROWS)
        return out

    def row_sums(self) -> np.ndarray:
        """The kernel's row sums ``W A`` (kept from the products made; built where none was)."""
        if np.isnan(self._rowsum).any():
            over_row_blocks(self.tree.n, self._block, rows=KERNEL_BLOCK_ROWS)
        return self._rowsum


@with_limited_blas
def multilevel_spectrum(geom: PointGeometry, areas: np.ndarray, h: float, truncation: float,
                        n_eigs: int, coarse_points: int | None = None, progress=None,
                        companion=None, corrections: int = CORRECTIONS, smoothing: int = SMOOTHING):
    """Eigenpairs of the Voronoi-Laplace operator of ``geom`` by the two-level scheme.

    Every argument is checked before the subsample and its eigensolve.

    Parameters
    ----------
    geom : PointGeometry
        The n points' neighbours and tangent frames.
    areas : (n,) array
        Positive area weights, length^2.
    h : float
        One kernel width, length^2.
    truncation : float
        Kernel cut-off in (0, 1).
    n_eigs : int
        ``2 <= n_eigs < n``.
    coarse_points : int, optional
        Subsample size; by default :func:`~eigengrad.solvers.choice.coarse_size`.
    progress : callable or Progress, optional
        ``progress(stage, done, total)`` or a :class:`~eigengrad.Progress`.
    companion : (n, n) sparse matrix, optional
        Weights of a semi-definite Laplacian on the same points (the Voronoi cells'
        finite-volume weights, a mesh's cotangent weights); with it, ``corrections``
        preconditioned correction steps follow the Rayleigh-Ritz step
        (:func:`eigengrad.solvers.subspace.preconditioned_corrections`).
    corrections : int
        Non-negative.
    smoothing : int
        Non-negative; smoothing steps (:func:`eigengrad.solvers.subspace.smoothing_step`) last.

    Returns
    -------
    eigenvalues : (n_eigs,) array
        Ascending, >= 0.
    eigenvectors : (n, n_eigs) array
        D-orthonormal.
    stiffness_eigenvectors : (n, n_eigs) array
        ``K`` times the eigenvectors (for the residual, so that the full operator is applied
        only once).

    Examples
    --------
    >>> from eigengrad import shapes
    >>> from eigengrad.areas import voronoi_cells
    >>> from eigengrad.laplacian import default_h, point_geometry
    >>> geom = point_geometry(shapes.icosphere(4)[0])
    >>> areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    >>> vals, phi, _ = multilevel_spectrum(geom, areas, default_h(geom), 1e-4, 4, coarse_points=800,
    ...                                    companion=companion)
    >>> vals.round(1).tolist()                     # the unit sphere's 0, 2, 2, 2
    [0.0, 2.0, 2.0, 2.0]
    """
    prog = Progress.wrap(progress)
    n = geom.points.shape[0]
    # Every argument is checked before the subsample and its eigensolve.
    n_eigs = check_n_eigs(n_eigs, n)
    h = validation.check_positive(check_single_width(h), "h")
    truncation = check_truncation(truncation)
    if coarse_points is not None and (isinstance(coarse_points, bool) or not isinstance(coarse_points, (int, np.integer))
                                      or coarse_points <= n_eigs + 1):
        raise ValueError(f"coarse_points must be an integer above n_eigs + 1 = {n_eigs + 1}, got {coarse_points!r}")
    corrections = validation.check_count(corrections, "corrections")
    smoothing = validation.check_count(smoothing, "smoothing")
    m = coarse_points or coarse_size(n_eigs)
    h_full = default_h(geom)
    # Everything below runs on the points in their tree's leaf order (in_tree_order); the
    # eigenvectors are put back in the caller's order at the end.
    tree, order = in_tree_order(geom)
    points = tree.data
    areas = areas[order]
    if companion is not None:
        companion = sp.csr_matrix(companion)[order][:, order]
    prog.start("subsample", total=1)
    sub = spread_subsample(points, m)
    coarse = point_geometry(points[sub])
    coarse_areas, coarse_companion = voronoi_cells(coarse.points, coarse.tree, coarse.frames)
    # The same kernel width relative to the subsample's own spacing as on the full cloud.
    h_c = float(h) * default_h(coarse) / h_full
    W_c = gaussian_weights(coarse, h_c, truncation)
    prog.update(1)
    k_c = min(coarse.points.shape[0] - 1, n_eigs + max(10, int(OVERSAMPLE * n_eigs)))
    vals_c, phi_c = solve_spectrum(W_c, coarse_areas, k_c, "auto", prog, coarse_companion, COARSE_SMOOTHING)

    prog.start("prolongate", total=1)
    Q = np.empty((n, k_c))
    smallest_gap = np.full(n, np.inf)
    weighted = coarse_areas[:, None] * phi_c

    def block(lo, hi):
        E = kernel_row_blocks(coarse.tree, points[lo:hi], h_c, max(truncation, PROLONGATION_TRUNCATION),
                               workers=1)
        gap = (E @ coarse_areas)[:, None] - vals_c[None, :]
        smallest_gap[lo:hi] = gap.min(axis=1)
        Q[lo:hi] = E @ weighted
        Q[lo:hi] /= gap

    over_row_blocks(n, block)
    if np.any(smallest_gap <= 0):
        raise ValueError("the subsample is too coarse for the eigenpairs asked for; "
                         "use fewer eigenpairs or solver='cholespy'")
    prog.update(1)

    prog.start("refine", total=1 + (corrections if companion is not None else 0))
    apply_K = BlockedStiffness(tree, areas, h, truncation)
    # The workers of apply_K make sparse products only: the dense steps may use every core.
    # The (n, k_c) blocks are the largest arrays: every step below writes its result in the
    # buffers of its input.
    with blas_for_blocks(n, k_c):
        vals, phi, Kphi = rayleigh_ritz(Q, areas, k_c, apply_K(Q), overwrite=True)
        Q = None  # its buffer is phi now
        prog.update(1)
        if companion is not None and corrections > 0:
            op = companion_operator(companion, areas)
            del companion  # the factor keeps what the corrections need
            vals, phi, Kphi = preconditioned_corrections(vals, phi, Kphi, areas, op, apply_K, corrections,
                                                         step_done=lambda: prog.update(1), release=True)
            del op
        vals, phi, Kphi = smoothing_step(vals, phi, Kphi, areas, apply_K.row_sums(), apply_K.means, smoothing)
    vals, phi, Kphi = vals[:n_eigs], phi[:, :n_eigs], Kphi[:, :n_eigs]
    prog.close()
    signs = canonical_signs(phi, areas)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(n)
    phi, Kphi = phi[inverse], Kphi[inverse]
    phi *= signs
    Kphi *= signs
    return np.maximum(vals, 0.0), phi, Kphi
