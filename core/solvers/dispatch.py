"""The eigenpairs of a basis: the operator built and solved by the solver that fits its size.

This is the entry point :class:`eigengrad.SpectralBasis` calls; it picks between the
single-level solvers (:mod:`eigengrad.solvers.direct`) and the two-level one
(:mod:`eigengrad.solvers.multilevel`), and reports the residual of what it returns.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..laplacian import PointGeometry, gaussian_weights, resolve_h
from ..progress import Progress
from .choice import auto_solver, check_n_eigs, check_single_width, check_solver, check_truncation
from .direct import solve_spectrum_products
from .multilevel import multilevel_spectrum
from .subspace import relative_residual, stiffness_product

__all__ = ["basis_spectrum", "check_basis_arguments", "check_connected_kernel"]


def check_basis_arguments(geom: PointGeometry, n_eigs, solver, h, truncation) -> tuple[int, str, float | np.ndarray]:
    """The checks on a basis' arguments that need no operator, made before any costly step.

    Parameters
    ----------
    geom : PointGeometry
        The points' neighbours (for ``n`` and the default kernel width).
    n_eigs : int
        ``2 <= n_eigs < n``.
    solver : str
        One of :data:`eigengrad.solvers.choice.SOLVERS`.
    h : float, (n,) array or None
        Kernel width; ``"multilevel"`` needs a single one.
    truncation : float
        In (0, 1).

    Returns
    -------
    n_eigs : int
    solver : str
        As given (``"auto"`` is resolved later, once the companion is known).
    h_value : float or (n,) array
        :func:`eigengrad.laplacian.resolve_h`.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> check_basis_arguments(geom, 10, "auto", 0.05, 1e-4)
    (10, 'auto', 0.05)
    >>> check_basis_arguments(geom, 10, "multilevel", [0.05] * 162, 1e-4)
    Traceback (most recent call last):
    ...
    ValueError: the multilevel solver needs a single kernel width h, got a per-point array of shape (162,)
    """
    n_eigs = check_n_eigs(n_eigs, geom.points.shape[0])
    solver = check_solver(solver)
    h_value = resolve_h(h, geom)
    if solver == "multilevel":
        check_single_width(h_value)
    check_truncation(truncation)
    return n_eigs, solver, h_value


def check_connected_kernel(W: sp.csr_matrix, geom: PointGeometry) -> None:
    """A ValueError when more than 1% of the points have no neighbour within the kernel radius.

    Such a point is a component of its own (one more zero eigenvalue), which a stray scan
    point may be; when many are alone, ``h`` is too small for the sampling.

    Parameters
    ----------
    W : (n, n) scipy.sparse.csr_matrix
        Gaussian weights.
    geom : PointGeometry
        The n points (for the message).

    Raises
    ------
    ValueError
        If more than 1% of the rows of ``W`` are empty, naming the first of them.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> check_connected_kernel(sp.csr_matrix((162, 162)), geom)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: h is too small: 162 points have no neighbour within the kernel radius (first: [0, 1, 2, 3, 4]; ...
    """
    lonely = np.diff(W.indptr) == 0
    if lonely.sum() > 0.01 * lonely.size:
        idx = np.flatnonzero(lonely)
        raise ValueError(
            f"h is too small: {idx.size} points have no neighbour within the kernel radius "
            f"(first: {idx[:5].tolist()}; mean spacing d0 = {geom.d0:.3g}, so h should be about d0^2)")


def basis_spectrum(geom: PointGeometry, areas: np.ndarray, h_value, truncation: float, n_eigs: int,
                   solver: str, progress=None, companion: sp.spmatrix | None = None):
    """Eigenpairs of the Gaussian operator of ``geom`` with kernel width ``h_value``.

    Parameters
    ----------
    geom : PointGeometry
        Points (n, 3), neighbours and tangent frames.
    areas : (n,) array
        Positive area weights (length^2).
    h_value : float or (n,) array
        Kernel width (length^2).
    truncation : float
        Kernel cut-off, in (0, 1).
    n_eigs : int
        Eigenpairs, ``2 <= n_eigs < n``.
    solver : str
        ``"auto"`` (:func:`~eigengrad.solvers.choice.auto_solver`), ``"multilevel"``, or a
        single-level solver of :func:`~eigengrad.solvers.direct.solve_spectrum`.
    progress : callable or Progress, optional
        ``progress(stage, done, total)`` or a :class:`~eigengrad.Progress`.
    companion : (n, n) sparse matrix, optional
        Weights of a sparse semi-definite Laplacian on the same points.

    Returns
    -------
    eigenvalues : (n_eigs,) array
        Ascending, >= 0, in 1 / length^2.
    eigenvectors : (n, n_eigs) array
        D-orthonormal, sign-fixed.
    residual : float
        ``max |-L phi - lambda phi| / (lambda_max max |phi|)``.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry, resolve_h
    >>> from eigengrad.areas import voronoi_cells
    >>> geom = point_geometry(shapes.icosphere(2)[0])
    >>> areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    >>> vals, phi, res = basis_spectrum(geom, areas, resolve_h(None, geom), 1e-4, 4, "auto")
    >>> phi.shape, bool(res < 1e-8)
    ((162, 4), True)
    """
    prog = Progress.wrap(progress)
    n = geom.points.shape[0]
    n_eigs, solver, h_value = check_basis_arguments(geom, n_eigs, solver, h_value, truncation)
    if solver == "auto":
        solver = auto_solver(n, n_eigs, companion is not None, multilevel=np.ndim(h_value) == 0)
    if solver == "multilevel":
        vals, vecs, Kvecs = multilevel_spectrum(geom, areas, h_value, truncation, n_eigs, progress=prog,
                                                companion=companion)
    else:
        prog.start("operator", total=1)
        W = gaussian_weights(geom, h_value, truncation)
        check_connected_kernel(W, geom)
        prog.update(1)
        vals, vecs, Kvecs = solve_spectrum_products(W, areas, n_eigs, solver, prog, companion)
        if Kvecs is None:
            Kvecs = stiffness_product(W, areas, vecs)
    return vals, vecs, relative_residual(Kvecs, vecs, vals, areas)
