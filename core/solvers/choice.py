"""Which eigensolver ``solver="auto"`` uses, by problem size, and the checks on a solver's
arguments that cost nothing (made before any eigensolve).
"""

from __future__ import annotations

import numpy as np

from .. import validation
from .factorization import FACTORIZATIONS, default_factor

__all__ = ["SOLVERS", "DENSE_LIMIT", "DENSE_MANY_LIMIT", "RITZ_LIMIT", "MULTILEVEL_LIMIT", "MULTILEVEL_SMALL_LIMIT",
           "MULTILEVEL_SHARE", "COARSE_PER_EIG", "COARSE_MIN", "COARSE_MAX", "coarse_size", "auto_solver",
           "check_solver", "check_n_eigs", "check_truncation", "check_single_width"]

#: Every solver name a basis accepts; the single-level ones solve one given operator.
SINGLE_LEVEL = ("dense",) + FACTORIZATIONS + ("ritz",)
SOLVERS = ("auto",) + SINGLE_LEVEL + ("multilevel",)
#: Below this many points the dense symmetric solver is faster and exact; it is also used up
#: to DENSE_MANY_LIMIT points when more than a tenth of the spectrum is asked for.
DENSE_LIMIT = 1500
DENSE_MANY_LIMIT = 4000
#: From this many points on, ``solver="auto"`` uses the Rayleigh-Ritz solver ("ritz"), whose
#: eigenpairs are those of the Gaussian operator restricted to a subspace (residual reported
#: in ``SpectralBasis.residual``); below it, the exact shift-invert solver.
RITZ_LIMIT = 5000
#: From this many points on, ``solver="auto"`` uses the two-level solver
#: (:mod:`eigengrad.solvers.multilevel`), trading some accuracy for speed (benchmarks/RESULTS.md);
#: from MULTILEVEL_SMALL_LIMIT on too where its subsample is at most MULTILEVEL_SHARE of the points.
MULTILEVEL_LIMIT = 50000
MULTILEVEL_SMALL_LIMIT = 25000
MULTILEVEL_SHARE = 0.25
#: The two-level solver's subsample: this many points per eigenpair asked for, within the
#: bounds (chosen with one correction step; benchmarks/RESULTS.md, "The solvers").
COARSE_PER_EIG = 60
COARSE_MIN, COARSE_MAX = 6000, 20000


def coarse_size(n_eigs: int) -> int:
    """Points of the two-level solver's subsample for ``n_eigs`` eigenpairs.

    Examples
    --------
    >>> coarse_size(100), coarse_size(300), coarse_size(1000)
    (6000, 18000, 20000)
    """
    return int(np.clip(COARSE_PER_EIG * n_eigs, COARSE_MIN, COARSE_MAX))


def auto_solver(n: int, n_eigs: int, companion: bool = True, multilevel: bool = True) -> str:
    """The solver ``solver="auto"`` picks for ``n`` points and ``n_eigs`` eigenpairs.

    Parameters
    ----------
    n : int
        Points.
    n_eigs : int
        Eigenpairs.
    companion : bool
        Whether a sparse companion operator is at hand (needed by "ritz").
    multilevel : bool
        Whether the two-level solver may be used (it needs a single kernel width).

    Returns
    -------
    str
        One of ``"dense"``, ``"cholespy"``, ``"superlu"``, ``"ritz"``, ``"multilevel"``.

    Examples
    --------
    >>> auto_solver(1000, 100)
    'dense'
    >>> auto_solver(20000, 100)
    'ritz'
    >>> auto_solver(100000, 100)
    'multilevel'
    >>> auto_solver(30000, 100), auto_solver(30000, 300)
    ('multilevel', 'ritz')
    """
    if multilevel and (n >= MULTILEVEL_LIMIT
                       or (n >= MULTILEVEL_SMALL_LIMIT and coarse_size(n_eigs) <= MULTILEVEL_SHARE * n)):
        return "multilevel"
    if n <= DENSE_LIMIT or (n <= DENSE_MANY_LIMIT and n_eigs > 0.1 * n):
        return "dense"
    if companion and n >= RITZ_LIMIT:
        return "ritz"
    return default_factor()


def check_solver(solver, allowed=SOLVERS) -> str:
    """``solver`` if it is one of ``allowed``, else a ValueError naming the choices.

    Parameters
    ----------
    solver : str
        The solver asked for.
    allowed : tuple of str, optional
        The solvers accepted; default :data:`SOLVERS`.

    Returns
    -------
    str
        ``solver``.

    Raises
    ------
    ValueError
        If ``solver`` is not one of ``allowed``.

    Examples
    --------
    >>> check_solver("ritz")
    'ritz'
    >>> check_solver("lanczos")
    Traceback (most recent call last):
    ...
    ValueError: solver must be one of 'auto', 'dense', 'cholespy', 'superlu', 'ritz', 'multilevel', got 'lanczos'
    """
    if not isinstance(solver, str) or solver not in allowed:
        names = ", ".join(repr(s) for s in allowed)
        raise ValueError(f"solver must be one of {names}, got {solver!r}")
    return solver


def check_n_eigs(n_eigs, n: int) -> int:
    """``n_eigs`` as an int, if ``2 <= n_eigs < n``; else a ValueError echoing it.

    Parameters
    ----------
    n_eigs : int
        Eigenpairs asked for.
    n : int
        Points.

    Returns
    -------
    int
        ``n_eigs``.

    Raises
    ------
    ValueError
        If ``n_eigs`` is not an integer in ``[2, n)``.

    Examples
    --------
    >>> check_n_eigs(10, 100)
    10
    >>> check_n_eigs(100, 100)
    Traceback (most recent call last):
    ...
    ValueError: n_eigs must be between 2 and n - 1 = 99 for 100 points, got 100
    """
    if isinstance(n_eigs, (bool, np.bool_)) or not isinstance(n_eigs, (int, np.integer)):
        raise ValueError(f"n_eigs must be an integer, got {n_eigs!r}")
    if not 2 <= int(n_eigs) < n:
        raise ValueError(f"n_eigs must be between 2 and n - 1 = {n - 1} for {n} points, got {n_eigs}")
    return int(n_eigs)


def check_truncation(truncation) -> float:
    """``truncation`` as a float if it is in (0, 1); else a ValueError echoing it.

    Parameters
    ----------
    truncation : float
        Kernel cut-off, a fraction of its peak.

    Returns
    -------
    float
        ``truncation``.

    Raises
    ------
    ValueError
        If ``truncation`` is not a number in (0, 1).

    Examples
    --------
    >>> check_truncation(1e-4)
    0.0001
    >>> check_truncation(2)
    Traceback (most recent call last):
    ...
    ValueError: truncation must be in (0, 1), got 2
    """
    value = validation.check_positive(truncation, "truncation")
    if value >= 1:
        raise ValueError(f"truncation must be in (0, 1), got {truncation}")
    return value


def check_single_width(h, solver: str = "multilevel"):
    """``h`` if it is a single kernel width, as the two-level solver needs; else a ValueError.

    Parameters
    ----------
    h : float
        Kernel width, length^2.
    solver : str, optional
        The solver's name, for the message.

    Returns
    -------
    float
        ``h``.

    Raises
    ------
    ValueError
        If ``h`` is a per-point array.

    Examples
    --------
    >>> check_single_width(0.01)
    0.01
    >>> check_single_width([0.01, 0.02])
    Traceback (most recent call last):
    ...
    ValueError: the multilevel solver needs a single kernel width h, got a per-point array of shape (2,)
    """
    if np.ndim(h) != 0:
        raise ValueError(f"the {solver} solver needs a single kernel width h, got a per-point array "
                         f"of shape {np.shape(h)}")
    return h
