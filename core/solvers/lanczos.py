"""The smallest eigenpairs of a symmetric positive semi-definite matrix: shift-invert Lanczos
(ARPACK through ``scipy.sparse.linalg.eigsh``) or the dense LAPACK solver, with a search for
the copies of repeated eigenvalues that Lanczos misses.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..progress import Progress
from .factorization import shift_invert_operator

__all__ = ["EIGSH_MARGIN", "eigsh_smallest", "recover_missed_copies"]

#: Extra pairs asked of Lanczos so that no copy of a repeated eigenvalue is missed.
EIGSH_MARGIN = 10


def eigsh_smallest(S: sp.spmatrix, k: int, shift: float, solver: str, prog: Progress,
                   recover: bool = True, margin: int | None = None, basis_ratio: float = 2.0):
    """The ``k`` smallest eigenpairs of a symmetric positive semi-definite ``S``.

    Parameters
    ----------
    S : (n, n) sparse matrix
        Symmetric positive semi-definite.
    k : int
        ``1 <= k < n``.
    shift : float
        Shift-invert about ``-shift`` (:func:`~eigengrad.solvers.factorization.unit_free_shift`).
    solver : {"dense", "cholespy", "superlu"}
        The dense LAPACK solver, or shift-invert Lanczos with that factorisation.
    prog : Progress
        Told about the solves.
    recover : bool
        Look for copies of repeated eigenvalues that Lanczos missed
        (:func:`recover_missed_copies`).
    margin : int, optional
        Extra pairs asked of Lanczos; by default ``max(EIGSH_MARGIN, k // 2)``.
    basis_ratio : float
        Lanczos vectors kept (ARPACK's ``ncv``) per pair asked, at least 1.2; fewer cost less
        orthogonalisation per step and more restarts.

    Returns
    -------
    values : (k,) array
        In no particular order for Lanczos, ascending for the dense solver.
    vectors : (n, k) array
        Orthonormal.
    operator : LinearOperator or None
        The shift-inverted operator (None for the dense solver), for further solves.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from eigengrad.progress import Progress
    >>> S = sp.diags(np.arange(50.0)).tocsc()
    >>> vals, _, _ = eigsh_smallest(S, 3, 0.1, "superlu", Progress.wrap(None))
    >>> np.sort(vals).round(8).tolist()
    [0.0, 1.0, 2.0]
    """
    n = S.shape[0]
    if solver == "dense":
        return (*sla.eigh(S.toarray(), subset_by_index=[0, k - 1]), None)
    # Lanczos finds the copies of a repeated eigenvalue late (a symmetric sphere has
    # multiplicities 2l + 1): ask for a margin of extra pairs and keep the k smallest.
    k_ask = min(n - 1, k + (max(EIGSH_MARGIN, k // 2) if margin is None else max(0, int(margin))))
    op = shift_invert_operator(S, shift, solver, prog, expected_solves=4 * k_ask)
    v0 = np.random.default_rng(0).standard_normal(n)
    vals, vecs = spla.eigsh(S, k=k_ask, sigma=-shift, which="LM", OPinv=op, v0=v0, tol=1e-10,
                            ncv=min(n, max(int(max(1.2, basis_ratio) * k_ask) + 1, 20)))
    if recover:
        vals, vecs = recover_missed_copies(S, op, vals, vecs)
    order = np.argsort(vals)[:k]
    return vals[order], vecs[:, order], op


def recover_missed_copies(S, op, vals, vecs, block: int = 8, steps: int = 40):
    """Eigenpairs of ``S`` below the largest found that Lanczos missed, added to those found.

    Inverse iteration on a random block kept orthogonal to the vectors found converges to the
    smallest eigenpairs not found yet (an exactly repeated eigenvalue's last copies); a
    Rayleigh-Ritz step keeps those below the largest eigenvalue found.

    Parameters
    ----------
    S : (n, n) sparse matrix
        Symmetric positive semi-definite.
    op : LinearOperator
        ``(S + shift I)^-1`` with a ``solve_many`` method.
    vals : (k,) array
        Eigenvalues found.
    vecs : (n, k) array
        Orthonormal.
    block : int
        Size of the random block.
    steps : int
        Number of inverse iterations.

    Returns
    -------
    vals : (k + j,) array
        Eigenvalues, those found then those recovered.
    vecs : (n, k + j) array
        The input pairs followed by the ``j >= 0`` recovered ones.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from eigengrad.solvers.factorization import shift_invert_operator
    >>> S = sp.diags([0.0, 1.0, 1.0, 2.0] + [5.0] * 20).tocsc()
    >>> op = shift_invert_operator(S, 0.1, "superlu")
    >>> found = np.eye(24)[:, [0, 1, 3]]          # Lanczos missed the second copy of 1
    >>> vals, vecs = recover_missed_copies(S, op, np.array([0.0, 1.0, 2.0]), found)
    >>> np.sort(vals).round(8).tolist()
    [0.0, 1.0, 1.0, 2.0]
    """
    n = S.shape[0]
    if n - vecs.shape[1] <= block:
        return vals, vecs
    R = np.random.default_rng(1).standard_normal((n, block))
    for _ in range(steps):
        R -= vecs @ (vecs.T @ R)
        R, _ = np.linalg.qr(op.solve_many(R))
    R -= vecs @ (vecs.T @ R)
    R, _ = np.linalg.qr(R)
    ritz, Y = np.linalg.eigh(R.T @ (S @ R))
    new = ritz < vals.max() * (1 - 1e-10)
    if not new.any():
        return vals, vecs
    X = R @ Y[:, new]
    return np.concatenate([vals, ritz[new]]), np.hstack([vecs, X])
