"""Single-level eigensolvers of ``-L phi = lambda phi`` for one given Gaussian operator.

``L = G D`` with ``G`` symmetric and ``D = diag(A)`` positive, so the problem is solved as the
symmetric ``S psi = lambda psi`` with ``S = D^{1/2} (-G) D^{1/2}`` and ``phi = D^{-1/2} psi``:
eigenvalues ascending and >= 0, eigenvectors D-orthonormal (``phi^T D phi = I``). ``S`` is
positive semi-definite (a weighted graph Laplacian in disguise), so shift-invert uses a shift
just below zero and a Cholesky factorisation. The "ritz" solver instead solves a sparse
companion operator on the same points and refines its eigenvectors with the Gaussian operator.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from .. import validation
from ..progress import Progress
from .choice import SINGLE_LEVEL, auto_solver, check_n_eigs, check_solver
from .factorization import default_factor, shift_invert_operator, unit_free_shift
from .lanczos import EIGSH_MARGIN, eigsh_smallest
from .subspace import (
    canonical_signs,
    inverse_iteration_block,
    kernel_means,
    preconditioned_corrections,
    rayleigh_ritz,
    smoothing_step,
    stiffness_product,
)
from .threads import blas_for_blocks, with_limited_blas

__all__ = ["solve_spectrum", "solve_spectrum_products", "companion_operator", "ritz_pairs", "symmetric_form",
           "graph_symmetric_form", "RITZ_OVERSAMPLE", "RITZ_CORRECTIONS", "RITZ_SMOOTHING",
           "RITZ_LANCZOS_RATIO", "RITZ_BLOCK_PAIRS", "RITZ_BLOCK_POWER", "RITZ_BLOCK_OVERSAMPLE",
           "RITZ_BLOCK_CORRECTIONS", "RITZ_BLOCK_SMOOTHING"]

#: Extra eigenpairs of the sparse companion kept for the Rayleigh-Ritz step, as a fraction.
RITZ_OVERSAMPLE = 0.1
#: Preconditioned corrections after the first Rayleigh-Ritz step (each costs one product with
#: the Gaussian operator and one solve with the companion's factor).
RITZ_CORRECTIONS = 2
#: From this many companion pairs on, the subspace starts from block inverse iteration with the
#: companion's factor (RITZ_BLOCK_POWER steps on (1 + RITZ_BLOCK_OVERSAMPLE) x the pairs
#: columns) instead of Lanczos, and takes RITZ_BLOCK_CORRECTIONS corrections.
RITZ_BLOCK_PAIRS = 200
RITZ_BLOCK_POWER = 2
RITZ_BLOCK_OVERSAMPLE = 0.3
RITZ_BLOCK_CORRECTIONS = 4
#: Smoothing steps (:func:`~eigengrad.solvers.subspace.smoothing_step`) after the corrections:
#: they take out the point-to-point roughness the companion leaves in the vectors (one
#: product with the Gaussian operator each); after a block start, RITZ_BLOCK_SMOOTHING.
RITZ_SMOOTHING = 4
RITZ_BLOCK_SMOOTHING = 1
#: Lanczos vectors per companion pair asked (ARPACK's ``ncv`` / ``k``): the pairs only start
#: the Rayleigh-Ritz steps, and a smaller basis costs less orthogonalisation.
RITZ_LANCZOS_RATIO = 1.5


def ritz_pairs(n: int, n_eigs: int) -> int:
    """Companion pairs the "ritz" solver iterates on for ``n_eigs`` of ``n`` points (a block
    start from ``RITZ_BLOCK_PAIRS`` on).

    Examples
    --------
    >>> ritz_pairs(30000, 100), ritz_pairs(30000, 300)
    (110, 330)
    """
    return min(n - 1, n_eigs + max(10, int(RITZ_OVERSAMPLE * n_eigs)))

def symmetric_form(W: sp.spmatrix, areas: np.ndarray) -> sp.csc_matrix:
    """``S = D^1/2 (-G) D^1/2`` of the Gaussian operator with weights ``W``.

    Off-diagonal ``-sqrt(A_i A_j) W_ij``, diagonal ``sum_j W_ij A_j``.

    Parameters
    ----------
    W : (n, n) sparse matrix
        Symmetric non-negative weights, zero diagonal.
    areas : (n,) array
        Positive area weights ``A`` (the diagonal of ``D``), length^2.

    Returns
    -------
    (n, n) scipy.sparse.csc_matrix
        Symmetric positive semi-definite.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    >>> symmetric_form(W, np.ones(2)).toarray().tolist()
    [[1.0, -1.0], [-1.0, 1.0]]
    """
    sqrt_a = np.sqrt(areas)
    off = sp.diags(sqrt_a) @ W @ sp.diags(sqrt_a)
    return (sp.diags(W @ areas) - off).tocsc()


def graph_symmetric_form(W: sp.spmatrix, areas: np.ndarray) -> sp.csc_matrix:
    """Symmetric form ``D^-1/2 (diag(W 1) - W) D^-1/2`` of the graph Laplacian of ``W`` over ``D``.

    Parameters
    ----------
    W : (n, n) sparse matrix
        Symmetric non-negative weights (a companion's).
    areas : (n,) array
        Positive area weights ``A``, length^2.

    Returns
    -------
    (n, n) scipy.sparse.csc_matrix

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    >>> graph_symmetric_form(W, np.full(2, 4.0)).toarray().tolist()
    [[0.25, -0.25], [-0.25, 0.25]]
    """
    inv = 1.0 / np.sqrt(areas)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel() / areas) - sp.diags(inv) @ W @ sp.diags(inv)).tocsc()


def companion_operator(companion: sp.spmatrix, areas: np.ndarray, progress=None):
    """``(S + shift I)^-1`` for the symmetric form ``S`` of a companion's graph Laplacian over D.

    Parameters
    ----------
    companion : (n, n) sparse matrix
        Symmetric non-negative weights of the companion (zero diagonal).
    areas : (n,) array
        Positive area weights ``A``, length^2.
    progress : Progress, optional
        Told about the factorisation's solves.

    Returns
    -------
    LinearOperator
        With ``solve_many``; the preconditioner of :func:`preconditioned_corrections`.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    >>> op = companion_operator(W, np.ones(2))
    >>> S, shift = graph_symmetric_form(W, np.ones(2)), unit_free_shift(np.ones(2))
    >>> x = np.array([1.0, -2.0])
    >>> op.shape, bool(np.allclose(op.matvec(S @ x + shift * x), x))
    ((2, 2), True)
    """
    return shift_invert_operator(graph_symmetric_form(companion, areas), unit_free_shift(areas),
                                 default_factor(), progress)


def _ritz(W, areas, companion, n_eigs, shift, factor, prog, smoothing=None):
    """The "ritz" solver: the companion's eigenvectors, then Rayleigh-Ritz and corrections with
    the Gaussian operator; eigenpairs and ``K`` times them, not yet sign-fixed."""
    n = areas.shape[0]
    # Solve in a bandwidth-reducing order of the companion's graph (the points' neighbourhoods):
    # the Gaussian operator's products, bound by memory, then read nearby rows of the vectors.
    order = reverse_cuthill_mckee(sp.csr_matrix(companion), symmetric_mode=True).astype(np.intp)
    W = sp.csr_matrix(W)[order][:, order]
    companion = sp.csr_matrix(companion)[order][:, order]
    areas = areas[order]
    k_s = ritz_pairs(n, n_eigs)

    def apply_K(Q):
        return stiffness_product(W, areas, Q)

    S = graph_symmetric_form(companion, areas)
    # Nothing below runs threads of eigengrad's own: the dense steps on (n, k_s) blocks may
    # use every core.
    with blas_for_blocks(n, k_s):
        if k_s >= RITZ_BLOCK_PAIRS:
            # Many pairs: Lanczos' one-vector-at-a-time orthogonalisation costs more than the
            # companion's whole use; a block of inverse iteration starts the steps instead.
            op = shift_invert_operator(S, shift, factor)
            columns = min(n, int((1 + RITZ_BLOCK_OVERSAMPLE) * k_s))
            psi = inverse_iteration_block(op, n, columns, RITZ_BLOCK_POWER)
            prog.update(max(0, 50 - prog.done))
            corrections, default_smoothing = RITZ_BLOCK_CORRECTIONS, RITZ_BLOCK_SMOOTHING
        else:
            # The Rayleigh-Ritz steps below absorb a missed copy; neither a recovery pass nor
            # more than the smallest margin of extra Lanczos pairs is needed here.
            _, psi, op = eigsh_smallest(S, k_s, shift, factor, prog, recover=False, margin=EIGSH_MARGIN,
                                        basis_ratio=RITZ_LANCZOS_RATIO)
            corrections, default_smoothing = RITZ_CORRECTIONS, RITZ_SMOOTHING
        smoothing = default_smoothing if smoothing is None else smoothing
        # Iterate on all k_s pairs (the last few converge slowest) and keep the first n_eigs.
        Q = psi / np.sqrt(areas)[:, None]
        del psi
        vals, phi, Kphi = rayleigh_ritz(Q, areas, k_s, apply_K(Q), overwrite=True)
        del Q
        vals, phi, Kphi = preconditioned_corrections(vals, phi, Kphi, areas, op, apply_K, corrections)
        del op
        rowsum = W @ areas
        vals, phi, Kphi = smoothing_step(vals, phi, Kphi, areas, rowsum,
                                         lambda Q, out: kernel_means(W, areas, Q, out), smoothing)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(n)
    return vals[:n_eigs], phi[inverse, :n_eigs], Kphi[inverse, :n_eigs]


@with_limited_blas
def solve_spectrum(W: sp.spmatrix, areas: np.ndarray, n_eigs: int, solver: str = "auto",
                   progress=None, companion: sp.spmatrix | None = None, smoothing: int | None = None):
    """The ``n_eigs`` smallest eigenpairs of ``-G D``, with ``G`` from the weights ``W``.

    Parameters
    ----------
    W : (n, n) sparse matrix
        Symmetric Gaussian weights, zero diagonal.
    areas : (n,) array
        Positive area weights.
    n_eigs : int
        ``2 <= n_eigs < n``.
    solver : str
        ``"dense"``, ``"cholespy"`` or ``"superlu"`` solve the Gaussian operator itself
        (shift-invert with that factorisation); ``"ritz"`` solves the sparse ``companion``
        operator (about 6 non-zeros a row) for a few more eigenpairs than asked and takes the
        Rayleigh-Ritz eigenpairs of the Gaussian operator in their span; ``"auto"`` picks the
        dense solver for small problems, else ``"ritz"`` when a companion is given, else
        cholespy when installed, else SuperLU (:func:`~eigengrad.solvers.choice.auto_solver`).
    progress : callable or Progress, optional
        ``progress(stage, done, total)`` or a :class:`~eigengrad.Progress`.
    companion : (n, n) sparse matrix, optional
        Symmetric weights of a sparse Laplacian on the same points whose graph Laplacian is
        semi-definite (the Voronoi cells' finite-volume weights, or a mesh's cotangent weights).
    smoothing : int, optional
        Smoothing steps of the "ritz" solver (:func:`~eigengrad.solvers.subspace.smoothing_step`);
        by default ``RITZ_SMOOTHING``, or ``RITZ_BLOCK_SMOOTHING`` after a block start.

    Returns
    -------
    eigenvalues : (n_eigs,) array
        Ascending, >= 0, in 1 / length^2.
    eigenvectors : (n, n_eigs) array
        D-orthonormal, sign-fixed (:func:`~eigengrad.solvers.subspace.canonical_signs`).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry, gaussian_weights, resolve_h
    >>> from eigengrad.areas import voronoi_cells
    >>> geom = point_geometry(shapes.icosphere(3)[0])
    >>> areas, _ = voronoi_cells(geom.points, geom.tree, geom.frames)
    >>> W = gaussian_weights(geom, resolve_h(None, geom))
    >>> vals, phi = solve_spectrum(W, areas, 4)
    >>> vals.round(0).tolist()                    # the unit sphere's 0, 2, 2, 2
    [0.0, 2.0, 2.0, 2.0]
    """
    vals, phi, _ = solve_spectrum_products(W, areas, n_eigs, solver, progress, companion, smoothing)
    return vals, phi


def solve_spectrum_products(W, areas, n_eigs, solver="auto", progress=None, companion=None, smoothing=None):
    """:func:`solve_spectrum`, and ``K`` times the eigenvectors where the solver has them.

    Parameters
    ----------
    W : (n, n) sparse matrix
        As for :func:`solve_spectrum`.
    areas : (n,) array
        As for :func:`solve_spectrum`.
    n_eigs : int
        As for :func:`solve_spectrum`.
    solver : str
        As for :func:`solve_spectrum`.
    progress : callable or Progress, optional
        As for :func:`solve_spectrum`.
    companion : (n, n) sparse matrix, optional
        As for :func:`solve_spectrum`; "ritz" needs it.
    smoothing : int, optional
        As for :func:`solve_spectrum`.

    Returns
    -------
    eigenvalues : (n_eigs,) array
        Ascending, >= 0, in 1 / length^2.
    eigenvectors : (n, n_eigs) array
        D-orthonormal, sign-fixed.
    stiffness_eigenvectors : (n, n_eigs) array or None
        ``K @ eigenvectors`` for "ritz" (so that the residual needs no further product), else None.

    Raises
    ------
    ValueError
        If ``n_eigs``, ``solver`` or a matrix's shape is wrong, or "ritz" has no companion.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> from eigengrad.areas import voronoi_cells
    >>> from eigengrad.laplacian import gaussian_weights, point_geometry, resolve_h
    >>> from eigengrad.solvers.subspace import stiffness_product
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    >>> W = gaussian_weights(geom, resolve_h(None, geom))
    >>> vals, phi, Kphi = solve_spectrum_products(W, areas, 4, "ritz", companion=companion)
    >>> bool(np.allclose(Kphi, stiffness_product(W, areas, phi)))
    True
    >>> solve_spectrum_products(W, areas, 4, "dense")[2] is None
    True
    """
    n = areas.shape[0]
    n_eigs = check_n_eigs(n_eigs, n)
    solver = check_solver(solver, ("auto",) + SINGLE_LEVEL)
    for name, M in (("W", W), ("companion", companion)):
        if M is not None and M.shape != (n, n):
            raise ValueError(f"{name} must be ({n}, {n}) for {n} areas, got shape {M.shape}")
    if solver == "ritz" and companion is None:
        raise ValueError("solver='ritz' needs the sparse companion weights")
    if smoothing is not None:
        smoothing = validation.check_count(smoothing, "smoothing")
    prog = Progress.wrap(progress)
    shift = unit_free_shift(areas)
    factor = default_factor()
    if solver == "auto":
        solver = auto_solver(n, n_eigs, companion is not None, multilevel=False)
    prog.start("eigensolve", total=100)
    sqrt_a = np.sqrt(areas)
    if solver == "ritz":
        vals, phi, Kphi = _ritz(W, areas, companion, n_eigs, shift, factor, prog, smoothing)
    else:
        vals, vecs, _ = eigsh_smallest(symmetric_form(W, areas), n_eigs, shift, solver, prog)
        order = np.argsort(vals)
        vals, phi, Kphi = vals[order], vecs[:, order] / sqrt_a[:, None], None
    prog.update(100)
    prog.close()
    signs = canonical_signs(phi, areas)
    # Round-off below zero on the kernel.
    return np.maximum(vals, 0.0), phi * signs, None if Kphi is None else Kphi * signs
