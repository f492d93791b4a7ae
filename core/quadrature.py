"""Moment-corrected kernel quadrature for the pointwise Laplace operators.

The Gaussian operator ``(L f)_i = sum_j G_ij A_j (f_j - f_i)`` is a quadrature of the heat
kernel's integral. On irregular samples its weights ``S_ij = A_i A_j G_ij`` have a first moment
``sum_j S_ij (p_j - p_i)`` in the tangent plane that the integral does not have; times the
gradient of f, it is the error that dominates on independent random samples and grows with the
density (benchmarks/RESULTS.md, section 7). This step reweights every pair symmetrically,

    S'_ij = S_ij max(0, 1 + (l_i - l_j) . (p_j - p_i)),

with one tangent vector ``l_i`` per point chosen so that every point's tangential first moment
vanishes, and normalises by the second moment instead of the kernel's constant:

    m_i = sum_j S'_ij |p_j - p_i|^2 / 4,   L = diag(m)^-1 (S' - diag(S' 1)).

``S'`` is symmetric with non-negative entries, so ``-L`` is self-adjoint and positive
semi-definite in the inner product of ``m``. By construction ``L`` maps ``|x - p_i|^2`` to 4 at
every ``p_i`` (its Laplacian on any surface) and a linear function on a plane to zero at every
point whose moment could be zeroed. A point at a boundary, whose neighbours lie on one side,
cannot have a zero first moment with non-negative weights; it keeps its own. The vectors ``l``
solve a symmetric positive semi-definite system of two unknowns a point, whose blocks are each
point's tangential second moment.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["moment_stiffness", "MOMENT_RTOL", "MOMENT_MAXITER", "MOMENT_RIDGE", "BOUNDARY_MOMENT"]

#: Relative residual of the conjugate-gradient solve for the reweighting vectors (Table 2's
#: errors are the same to two decimals at 1e-6; the solve takes 20 to 40 iterations).
MOMENT_RTOL = 1e-4
#: Its iteration cap.
MOMENT_MAXITER = 500
#: Ridge on each point's own tangential second moment, relative to it.
MOMENT_RIDGE = 1e-4
#: A point whose first moment exceeds this fraction of ``sum_j S_ij |t_ij|`` is at a boundary
#: and keeps it (with the adaptive width, inside a surface the fraction stays under 0.05 even on
#: independent random samples at density contrast 10; on a boundary it is 0.36 to 0.8, and at a
#: jump of the density 0.2 to 0.8, where points are held like boundary points: RESULTS.md, 7).
BOUNDARY_MOMENT = 0.1


def moment_stiffness(points: np.ndarray, frames: np.ndarray, weights: sp.spmatrix, areas: np.ndarray,
                     rtol: float = MOMENT_RTOL) -> tuple[sp.csr_matrix, np.ndarray]:
    """Symmetric stiffness with vanishing tangential first moments, and its second-moment mass.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    frames : ndarray, shape (n, 3, 3)
        Orthonormal frames; columns 0 and 1 span each point's tangent plane.
    weights : scipy.sparse matrix, shape (n, n)
        Symmetric non-negative kernel ``G_ij``, zero diagonal.
    areas : ndarray, shape (n,)
        Area weights ``A``, positive. They carry the sampling density; the reweighting removes
        what irregular samples leave of the first moments, not a density's drift.
    rtol : float, optional
        Relative residual of the solve for the reweighting vectors.

    Returns
    -------
    stiffness : scipy.sparse.csr_matrix, shape (n, n)
        ``S'``: symmetric, non-negative, zero diagonal.
    mass : ndarray, shape (n,)
        ``m_i = sum_j S'_ij |p_j - p_i|^2 / 4``, in the points' units squared: about the area
        of each point's cell inside the surface (less at a boundary).

    Raises
    ------
    ValueError
        If a point has no neighbour under the kernel (its second moment is zero).

    Examples
    --------
    Independent random points of a unit square: away from its edges (0.2; the kernel reaches
    0.27) a linear function has Laplacian 0 and ``x^2 + y^2`` has 4, to the solve's tolerance.

    >>> import numpy as np
    >>> from eigengrad import laplacian, quadrature
    >>> from eigengrad.areas import voronoi_areas
    >>> p = np.c_[np.random.default_rng(0).random((1500, 2)), np.zeros(1500)]
    >>> geom = laplacian.point_geometry(p)
    >>> W = laplacian.gaussian_weights(geom, 0.002)
    >>> S, mass = quadrature.moment_stiffness(p, geom.frames, W, voronoi_areas(p, geom.tree, geom.frames))
    >>> L = laplacian.laplacian_from_stiffness(S, mass)
    >>> x, y = p[:, 0], p[:, 1]
    >>> inside = np.minimum(np.minimum(x, 1 - x), np.minimum(y, 1 - y)) > 0.2
    >>> bool(abs(S - S.T).max() == 0), bool(np.abs(L @ (3 * x - y))[inside].max() < 1e-3)
    (True, True)
    >>> bool(np.abs(L @ (x**2 + y**2) - 4)[inside].max() < 1e-3)
    True
    """
    n = points.shape[0]
    W = sp.csr_matrix(weights)  # every pair in both orders
    if not W.has_sorted_indices:
        W = W.copy()
        W.sort_indices()
    # Where each stored pair (i, j) finds its mirror (j, i): every pair is computed once, from
    # its upper entry, and written to both.
    mirror = sp.csr_matrix((np.arange(W.nnz, dtype=np.int64), W.indices, W.indptr), shape=W.shape).T.tocsr()
    mirror.sort_indices()
    if not (np.array_equal(mirror.indptr, W.indptr) and np.array_equal(mirror.indices, W.indices)):
        raise ValueError(f"weights must have a symmetric pattern (every pair in both orders), got {W.nnz} "
                         "entries whose transpose differs")
    mirror = mirror.data
    tangent = frames[:, :, :2]
    # Row i of the moment condition, with l_i = tangent_i mu_i and t_i (t_j) the offset
    # p_j - p_i in i's (j's) tangent plane:
    #   sum_j s_ij t_i (1 + t_i . mu_i - t_j . mu_j) = 0,
    # a symmetric positive semi-definite system K mu = rhs, mu' K mu = sum_pairs s (t_i.mu_i - t_j.mu_j)^2:
    # diagonal blocks sum_j s t_i t_i', off-diagonal blocks -s t_i t_j' (and at (j, i) its transpose).
    rhs = np.zeros((n, 2))
    blocks = np.zeros((n, 2, 2))
    spread = np.zeros(n)
    coupling = np.empty((W.nnz, 2, 2))
    for at, rows, cols, s, ti, tj, _ in _pair_chunks(points, tangent, W, areas):
        for a in range(2):
            rhs[:, a] += np.bincount(cols, s * tj[:, a], n) - np.bincount(rows, s * ti[:, a], n)
            for b in range(a, 2):
                both = np.bincount(rows, s * ti[:, a] * ti[:, b], n) + np.bincount(cols, s * tj[:, a] * tj[:, b], n)
                blocks[:, a, b] += both
                if b != a:
                    blocks[:, b, a] += both
        spread += (np.bincount(rows, s * np.hypot(ti[:, 0], ti[:, 1]), n)
                   + np.bincount(cols, s * np.hypot(tj[:, 0], tj[:, 1]), n))
        block = -s[:, None, None] * ti[:, :, None] * tj[:, None, :]
        coupling[at] = block
        coupling[mirror[at]] = np.swapaxes(block, 1, 2)
    trace = blocks[:, 0, 0] + blocks[:, 1, 1]
    lonely = trace <= 0
    if lonely.any():
        idx = np.flatnonzero(lonely)
        raise ValueError(
            f"points: {idx.size} points have no neighbour under the kernel (first: {idx[:5].tolist()}); "
            "pass a larger h or quadrature='areas'"
        )
    # A small ridge on each point's own second moment keeps the solution off the system's nearly
    # null directions (fields of l that barely change l_i - l_j), which the moments do not need.
    diagonal = (1.0 + MOMENT_RIDGE) * blocks
    # Points at a boundary (or a hole) cannot have a zero first moment with non-negative weights:
    # they keep theirs (mu = 0), and the others' mu is solved for.
    free = np.hypot(rhs[:, 0], rhs[:, 1]) <= BOUNDARY_MOMENT * spread
    mu = _solve_moments(sp.bsr_matrix((coupling, W.indices, W.indptr), shape=(2 * n, 2 * n)), diagonal, free,
                        rhs, trace, rtol)
    del coupling
    data = np.empty(W.nnz)
    mass = np.zeros(n)
    for at, rows, cols, s, ti, tj, d2 in _pair_chunks(points, tangent, W, areas):
        # One number for both orders of a pair, so S' is symmetric to the bit.
        weight = s * np.maximum(0.0, 1.0 + np.einsum("ke,ke->k", ti, mu[rows]) - np.einsum("ke,ke->k", tj, mu[cols]))
        data[at] = weight
        data[mirror[at]] = weight
        mass += 0.25 * (np.bincount(rows, weight * d2, n) + np.bincount(cols, weight * d2, n))
    return sp.csr_matrix((data, W.indices.copy(), W.indptr.copy()), shape=(n, n)), mass


def _solve_moments(off_diagonal, diagonal, free, rhs, trace, rtol):
    """Conjugate gradients on the moment system, the unknowns of the points not ``free`` held at 0."""
    n = diagonal.shape[0]
    keep = np.repeat(free, 2).astype(np.float64)

    def apply(x):
        y = off_diagonal @ (keep * x) + np.einsum("nab,nb->na", diagonal, x.reshape(n, 2)).ravel()
        return keep * y + (1.0 - keep) * x

    # Block-Jacobi preconditioner; the tiny isotropic term inverts a point whose neighbours are in line.
    inverse = np.linalg.inv(diagonal + 1e-12 * trace[:, None, None] * np.eye(2))
    inverse[~free] = np.eye(2)
    shape = (2 * n, 2 * n)
    mu, _ = spla.cg(spla.LinearOperator(shape, matvec=apply, dtype=np.float64), keep * rhs.ravel(),
                    rtol=rtol, atol=0.0, maxiter=MOMENT_MAXITER,
                    M=spla.LinearOperator(shape, dtype=np.float64,
                                          matvec=lambda x: np.einsum("nab,nb->na", inverse, x.reshape(n, 2)).ravel()))
    return mu.reshape(n, 2) * free[:, None]


def _pair_chunks(points, tangent, W, areas, entries: int = 1 << 21):
    """The upper entries (i < j) of ``W`` in runs of whole rows of about ``entries`` stored pairs:
    (positions in ``W.data``, i, j, s, t_i, t_j, |d|^2).

    ``s = G_ij A_i A_j``, and ``t_i``, ``t_j`` are the offset ``d = p_j - p_i`` in i's and j's
    tangent planes.
    """
    n = W.shape[0]
    starts = np.searchsorted(W.indptr, np.arange(0, W.nnz, entries), side="right") - 1
    bounds = np.unique(np.r_[starts, n])
    for r0, r1 in zip(bounds[:-1], bounds[1:]):
        lo, hi = W.indptr[r0], W.indptr[r1]
        rows = np.repeat(np.arange(r0, r1), np.diff(W.indptr[r0 : r1 + 1]))
        upper = np.flatnonzero(W.indices[lo:hi] > rows)
        if upper.size == 0:
            continue
        at, rows = lo + upper, rows[upper]
        cols = W.indices[at]
        s = W.data[at] * areas[rows] * areas[cols]
        d = points[cols] - points[rows]
        ti = np.einsum("kd,kde->ke", d, tangent[rows])
        tj = np.einsum("kd,kde->ke", d, tangent[cols])
        yield at, rows, cols, s, ti, tj, np.einsum("kd,kd->k", d, d)
