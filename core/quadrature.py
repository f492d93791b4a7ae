"""Moment-corrected kernel quadrature for the pointwise Laplace operators.

The Gaussian operator ``(L f)_i = sum_j G_ij A_j (f_j - f_i)`` is a quadrature of the heat
kernel's integral. On irregular samples its weights ``S_ij = A_i A_j G_ij`` have a first moment
``sum_j S_ij (p_j - p_i)`` in the tangent plane that the integral does not have; times the
gradient of f, it is the error that dominates on independent random samples and grows with the
density (benchmarks/RESULTS.md, section 7). This step reweights every pair symmetrically,

    S'_ij = S_ij w(e_ij),   e_ij = (l_i - l_j) . (p_j - p_i),

with one tangent vector ``l_i`` per point chosen so that every point's tangential first moment
vanishes, and normalises by the second moment instead of the kernel's constant:

    m_i = sum_j S'_ij |p_j - p_i|^2 / 4,   L = diag(m)^-1 (S' - diag(S' 1)).

``w(e) = 1 + e`` for ``e >= -1/2`` and ``exp(2 e + 1) / 2`` below (positive, increasing, once
continuously differentiable). It is the derivative of a convex ``psi``, and the first moments are
the gradient of ``Phi(l) = sum_pairs S_ij psi(e_ij)`` in the l's: the l's minimise ``Phi``, by
Newton's method. Where no e falls below -1/2 (ordinary samples) the moments are linear in l and
the first Newton step is exact; at a jump of the density the steps go on until the moments
vanish, the weights staying positive.

``S'`` is symmetric with positive entries, so ``-L`` is self-adjoint and positive semi-definite
in the inner product of ``m``. By construction ``L`` maps ``|x - p_i|^2`` to 4 at every ``p_i``
(its Laplacian on any surface) and a linear function on a plane to zero at every point whose
moment is zeroed. A point at a boundary, whose neighbours lie on one side of a line through it,
cannot have a zero first moment with positive weights (``Phi`` has no minimum in its l); it keeps
its l at 0. Each Newton step solves a symmetric positive semi-definite system of two unknowns a
point, whose blocks are each point's tangential second moment under the current weights.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["moment_stiffness", "MOMENT_RTOL", "MOMENT_MAXITER", "MOMENT_RIDGE", "MOMENT_TOL", "NEWTON_RTOL",
           "NEWTON_STEPS", "SECTORS", "BOUNDARY_GAP"]

#: Relative residual of the conjugate-gradient solve of the first Newton step, the only one on
#: ordinary samples (Table 2's errors are the same to two decimals at 1e-6; it takes 20 to 40
#: iterations).
MOMENT_RTOL = 1e-4
#: Its iteration cap.
MOMENT_MAXITER = 500
#: Ridge on each point's own tangential second moment, relative to it.
MOMENT_RIDGE = 1e-4
#: Newton's method stops when every free point's first moment is under this fraction of
#: ``sum_j S'_ij |p_j - p_i|``.
MOMENT_TOL = 1e-4
#: The relative residual of the solves of the Newton steps after the first (inexact Newton: the
#: steps stay descent directions; at a 1:20 density jump they take 4 to 70 iterations each, where
#: solves to 1e-4 take about 90).
NEWTON_RTOL = 0.1
#: Newton steps at most (ordinary samples take 1, a 1:20 density jump 7 to 9, a plane's edges 9
#: to 11).
NEWTON_STEPS = 20
#: The tangent plane around each point is cut into this many equal angles ...
SECTORS = 64
#: ... and a point whose neighbours under the kernel leave this many consecutive ones empty
#: (169 degrees) is at a boundary and keeps its first moment: past 180 degrees no positive
#: weights zero it. Inside a surface and at a jump of the density the gaps are far smaller; a
#: hold at 135 degrees catches sparse interior points of few neighbours, whose rows the
#: neighbours' corrections then skew (RESULTS.md, 7).
BOUNDARY_GAP = 30
#: Below this e the weights' linear branch turns exponential.
_KNEE = -0.5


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
        Relative residual of the solve of the first Newton step for the reweighting vectors.

    Returns
    -------
    stiffness : scipy.sparse.csr_matrix, shape (n, n)
        ``S'``: symmetric, positive where ``weights`` is, zero diagonal.
    mass : ndarray, shape (n,)
        ``m_i = sum_j S'_ij |p_j - p_i|^2 / 4``, in the points' units squared: about the area
        of each point's cell inside the surface (less at a boundary).

    Raises
    ------
    ValueError
        If a point has no neighbour under the kernel (its second moment is zero).

    Examples
    --------
    Independent random points of a unit square: away from its edges (0.1) a linear function has
    Laplacian 0 and ``x^2 + y^2`` has 4, to the solve's tolerance.

    >>> import numpy as np
    >>> from eigengrad import laplacian, quadrature
    >>> from eigengrad.areas import voronoi_areas
    >>> p = np.c_[np.random.default_rng(0).random((1500, 2)), np.zeros(1500)]
    >>> geom = laplacian.point_geometry(p)
    >>> W = laplacian.gaussian_weights(geom, 0.002)
    >>> S, mass = quadrature.moment_stiffness(p, geom.frames, W, voronoi_areas(p, geom.tree, geom.frames))
    >>> L = laplacian.laplacian_from_stiffness(S, mass)
    >>> x, y = p[:, 0], p[:, 1]
    >>> inside = np.minimum(np.minimum(x, 1 - x), np.minimum(y, 1 - y)) > 0.1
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
    pairs = (points, frames[:, :, :2], W, areas, mirror.data)
    mu = np.zeros((n, 2))  # l_i = tangent_i mu_i
    # The first pass keeps no weights (S itself at l = 0): they would sit beside the system.
    state = _moments(*pairs, mu, hessian=True, angles=True, keep_weights=False)
    trace = state.blocks[:, 0, 0] + state.blocks[:, 1, 1]
    lonely = trace <= 0
    if lonely.any():
        idx = np.flatnonzero(lonely)
        raise ValueError(
            f"points: {idx.size} points have no neighbour under the kernel (first: {idx[:5].tolist()}); "
            "pass a larger h or quadrature='areas'"
        )
    free = _longest_empty_run(state.occupied) < BOUNDARY_GAP
    for step_count in range(NEWTON_STEPS):
        if not (np.hypot(state.moment[:, 0], state.moment[:, 1]) > MOMENT_TOL * state.spread)[free].any():
            break
        if state.coupling is None:
            state = _moments(*pairs, mu, hessian=True, weights=state.weights)
        # A small ridge on each point's own second moment keeps the step off the system's nearly
        # null directions (fields of l that barely change l_i - l_j), which the moments do not need.
        step = _solve_moments(_coupling_product(state.coupling, W),
                              (1.0 + MOMENT_RIDGE) * state.blocks, free, -state.moment, trace,
                              rtol if step_count == 0 else NEWTON_RTOL)
        # Phi is convex: halve the step until it does not rise. Past the first step (after which
        # ordinary samples are done) the trial brings the next step's system along, in the
        # buffer of the one just solved.
        buffers = {"weights": state.weights, "coupling": state.coupling if step_count > 0 else None}
        state = state._replace(weights=None, coupling=None)  # what is not reused is freed
        for _ in range(30):
            trial = _moments(*pairs, mu + step, hessian=step_count > 0, **buffers)
            if trial.potential <= state.potential + 1e-12 * abs(state.potential):
                break
            step *= 0.5
        mu, state = mu + step, trial
    if state.weights is None:  # no step was needed
        state = _moments(*pairs, mu, hessian=False)
    return sp.csr_matrix((state.weights, W.indices.copy(), W.indptr.copy()), shape=(n, n)), state.mass


class _Moments(NamedTuple):
    """The reweighted pairs at one set of l's: ``S'`` (by stored pair), its mass, each point's
    tangential first moment and spread ``sum_j S'_ij |p_j - p_i|``, ``Phi``, and with ``hessian`` the
    Newton system's diagonal blocks and couplings ((2, 2, nnz): the 2 x 2 block of each stored pair); the
    occupied angles (n, SECTORS)."""

    weights: np.ndarray
    mass: np.ndarray
    moment: np.ndarray
    spread: np.ndarray
    potential: float
    blocks: np.ndarray | None
    coupling: np.ndarray | None
    occupied: np.ndarray | None


def _moments(points, tangent, W, areas, mirror, mu, hessian: bool, angles: bool = False,
             weights: np.ndarray | None = None, coupling: np.ndarray | None = None,
             keep_weights: bool = True) -> _Moments:
    """One pass over the pairs at the l's ``tangent mu`` (``angles``: which angles around each
    point its neighbours occupy; ``weights``, ``coupling``: buffers to write them to)."""
    n = points.shape[0]
    if keep_weights and weights is None:
        weights = np.empty(W.nnz)
    mass, moment, spread = np.zeros(n), np.zeros((n, 2)), np.zeros(n)
    potential = 0.0
    blocks = np.zeros((n, 2, 2)) if hessian else None
    if hessian and coupling is None:
        coupling = np.empty((2, 2, W.nnz))
    elif not hessian:
        coupling = None
    occupied = np.zeros(n * SECTORS, dtype=bool) if angles else None
    at_rest = not mu.any()
    for at, rows, cols, s, ti, tj, d2 in _pair_chunks(points, tangent, W, areas):
        # t_i and -t_j are the offset to the other point in i's and in j's tangent plane.
        if at_rest:  # e = 0: w = s, psi'' = 1
            w = h = s
            potential -= (_KNEE + 0.5 * _KNEE ** 2) * float(s.sum())
        else:
            e = np.einsum("ke,ke->k", ti, mu[rows]) - np.einsum("ke,ke->k", tj, mu[cols])
            scaled, curvature = 1.0 + e, np.ones_like(e)  # w / s and psi''(e) = h / s
            psi = e * (1.0 + 0.5 * e) - _KNEE - 0.5 * _KNEE ** 2
            below = np.flatnonzero(e < _KNEE)
            if below.size:
                tail = np.exp((e[below] - _KNEE) / (1.0 + _KNEE))
                scaled[below] = (1.0 + _KNEE) * tail
                curvature[below] = tail
                psi[below] = (1.0 + _KNEE) ** 2 * (tail - 1.0)
            w = s * scaled  # one number for both orders of a pair
            h = s * curvature
            potential += float(s @ psi)
        if keep_weights:
            weights[at] = w
            weights[mirror[at]] = w
        mass += 0.25 * (np.bincount(rows, w * d2, n) + np.bincount(cols, w * d2, n))
        for a in range(2):
            moment[:, a] += np.bincount(rows, w * ti[:, a], n) - np.bincount(cols, w * tj[:, a], n)
        reach = w * np.sqrt(d2)
        spread += np.bincount(rows, reach, n) + np.bincount(cols, reach, n)
        for r, t in ((rows, ti), (cols, -tj)) if angles else ():
            angle = np.floor((np.arctan2(t[:, 1], t[:, 0]) + np.pi) * (SECTORS / (2 * np.pi))).astype(np.int64)
            occupied[r * SECTORS + np.minimum(angle, SECTORS - 1)] = True
        if not hessian:
            continue
        # Phi's Hessian in the mu's: diagonal blocks sum_j h t_i t_i' (t_j t_j' from j's side),
        # off-diagonal blocks -h t_i t_j' at (i, j) and their transposes at (j, i).
        for a in range(2):
            for b in range(a, 2):
                both = np.bincount(rows, h * ti[:, a] * ti[:, b], n) + np.bincount(cols, h * tj[:, a] * tj[:, b], n)
                blocks[:, a, b] += both
                if b != a:
                    blocks[:, b, a] += both
        for a in range(2):
            for b in range(2):
                block = -h * ti[:, a] * tj[:, b]
                coupling[a, b, at] = block
                coupling[b, a, mirror[at]] = block  # the (j, i) block is the transpose
    return _Moments(weights, mass, moment, spread, potential, blocks, coupling,
                    None if occupied is None else occupied.reshape(n, SECTORS))


def _longest_empty_run(occupied: np.ndarray) -> np.ndarray:
    """(n,) the most consecutive empty angles around each point (circularly) of (n, SECTORS)."""
    empty = ~np.concatenate([occupied, occupied], axis=1)
    run = longest = np.zeros(occupied.shape[0], dtype=np.int64)
    for column in empty.T:
        run = np.where(column, run + 1, 0)
        longest = np.maximum(longest, run)
    return np.minimum(longest, occupied.shape[1])


def _coupling_product(coupling: np.ndarray, W: sp.csr_matrix):
    """``x -> C x`` for the (2n,) vectors of the Newton system, C's blocks ``coupling`` (2, 2, nnz) on
    W's pattern: four scalar sparse products on W's own indices (about twice as fast as the
    block-sparse product)."""
    n = W.shape[0]
    parts = [[sp.csr_matrix((W.data, W.indices, W.indptr), shape=(n, n)) for _ in range(2)] for _ in range(2)]
    for a in range(2):
        for b in range(2):
            parts[a][b].data = coupling[a, b]  # W's indices and a view of the blocks: no copies

    def product(x):
        x = x.reshape(n, 2)
        return np.stack([parts[a][0] @ x[:, 0] + parts[a][1] @ x[:, 1] for a in range(2)], axis=1).ravel()

    return product


def _solve_moments(off_diagonal_product, diagonal, free, rhs, trace, rtol):
    """Conjugate gradients on the moment system, the unknowns of the points not ``free`` held at 0."""
    n = diagonal.shape[0]
    keep = np.repeat(free, 2).astype(np.float64)

    def apply(x):
        y = off_diagonal_product(keep * x) + np.einsum("nab,nb->na", diagonal, x.reshape(n, 2)).ravel()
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
