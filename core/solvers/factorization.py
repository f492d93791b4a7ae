"""Factorisation back ends: ``(S + shift I)^-1`` from one sparse Cholesky (cholespy) or LU
(SuperLU) factorisation of a symmetric positive semi-definite ``S``.

The shift is just below zero relative to the operator's scale (:func:`unit_free_shift`), so the
shifted matrix is positive definite and the factorisation exists for any units of length.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..progress import Progress

__all__ = ["FACTORIZATIONS", "has_cholespy", "default_factor", "unit_free_shift", "shift_invert_operator"]

#: The factorisations :func:`shift_invert_operator` knows, fastest first.
FACTORIZATIONS = ("cholespy", "superlu")


#: A block's right-hand sides are solved for in chunks of about this many bytes, at least
#: ``SOLVE_MIN_COLUMNS`` columns each.
SOLVE_CHUNK_BYTES = 1.28e8
SOLVE_MIN_COLUMNS = 16


def has_cholespy() -> bool:
    """Whether the optional sparse Cholesky back end (``pip install eigengrad[fast]``) is installed.

    Returns
    -------
    bool

    Examples
    --------
    >>> has_cholespy() in (True, False)
    True
    """
    try:
        import cholespy  # noqa: F401  (optional dependency, probed lazily)
    except ImportError:
        return False
    return True


def default_factor() -> str:
    """``"cholespy"`` when installed, else ``"superlu"`` (always there, with scipy).

    Returns
    -------
    str
        One of :data:`FACTORIZATIONS`.

    Examples
    --------
    >>> default_factor() in FACTORIZATIONS
    True
    """
    return "cholespy" if has_cholespy() else "superlu"


def unit_free_shift(areas: np.ndarray) -> float:
    """A shift a small fraction below the first non-zero eigenvalue's scale.

    Eigenvalues scale like 1 / length^2; the first non-zero one of a closed surface of area
    ``a`` is about ``8 pi / a``, so a fixed fraction of that is independent of the units.

    Parameters
    ----------
    areas : (n,) array
        Positive area weights (length^2).

    Returns
    -------
    float
        The shift, in 1 / length^2.

    Examples
    --------
    >>> import numpy as np
    >>> s = unit_free_shift(np.full(100, 4 * np.pi / 100))   # the unit sphere
    >>> bool(np.isclose(s, 2e-3))
    True
    """
    return 1e-3 * 8.0 * np.pi / areas.sum()


def _cholespy_solve(M: sp.csc_matrix):
    """The solve of a cholespy factorisation of ``M``, for one or several right-hand sides."""
    from cholespy import CholeskySolverD, MatrixType  # optional dependency

    n = M.shape[0]
    coo = M.tocoo()
    chol = CholeskySolverD(n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data, MatrixType.COO)

    def factor_solve(b):
        b = np.ascontiguousarray(b, dtype=np.float64).reshape(n, -1)
        x = np.zeros_like(b)
        chol.solve(b, x)
        return x.reshape(-1) if x.shape[1] == 1 else x

    return factor_solve


def shift_invert_operator(S: sp.spmatrix, shift: float, solver: str, prog: Progress | None = None,
                          expected_solves: int = 400) -> spla.LinearOperator:
    """``(S + shift I)^-1`` from one factorisation; counts its solves as progress.

    Parameters
    ----------
    S : (n, n) sparse matrix
        Symmetric positive semi-definite.
    shift : float
        Positive; :func:`unit_free_shift`.
    solver : {"cholespy", "superlu"}
        The factorisation.
    prog : Progress, optional
        Told about the solves, up to 99% of ``expected_solves``.
    expected_solves : int
        How many solves the caller expects (for the progress only).

    Returns
    -------
    scipy.sparse.linalg.LinearOperator
        (n, n); its ``solve_many(B, overwrite=False)`` solves for a block ``B`` of shape (n, m),
        a chunk of columns at a time (so that the factorisation's own copies stay small),
        writing the solutions in ``B`` itself where ``overwrite``; ``release()`` frees the
        factorisation (a later solve raises ``ValueError``).

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> S = sp.diags([1.0, 2.0, 3.0]).tocsc()
    >>> op = shift_invert_operator(S, 1.0, "superlu")
    >>> op.matvec(np.ones(3)).round(4).tolist()
    [0.5, 0.3333, 0.25]
    """
    if solver not in FACTORIZATIONS:
        raise ValueError(f"unknown factorisation {solver!r}; expected one of {list(FACTORIZATIONS)}")
    n = S.shape[0]
    M = (S + shift * sp.identity(n, format="csc")).tocsc()
    held = [_cholespy_solve(M) if solver == "cholespy" else spla.splu(M).solve]
    del M
    count = [0]

    def factor_solve(b):
        if held[0] is None:
            raise ValueError("this factorisation was released; make a new operator to solve again")
        return held[0](b)

    def solve(b):
        count[0] += 1
        if prog is not None and count[0] % 10 == 0:
            # Lanczos needs a few solves per eigenpair; report up to 99% until it returns.
            prog.update(max(0, min(99, 100 * count[0] // expected_solves) - prog.done))
        return factor_solve(b)

    columns = max(SOLVE_MIN_COLUMNS, int(SOLVE_CHUNK_BYTES // (8 * n)))

    def solve_many(B, overwrite=False):
        out = B if overwrite else np.empty((n, B.shape[1]))
        for lo in range(0, B.shape[1], columns):
            chunk = B[:, lo:lo + columns]
            chunk = np.asfortranarray(chunk) if solver == "superlu" else np.ascontiguousarray(chunk)
            out[:, lo:lo + columns] = factor_solve(chunk).reshape(n, -1)
        return out

    def release():
        held[0] = None

    op = spla.LinearOperator((n, n), matvec=solve, dtype=np.float64)
    op.solve_many, op.release = solve_many, release
    return op
