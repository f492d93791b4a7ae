"""Subspace steps on the generalized problem ``K phi = lambda D phi`` (``K = D (-G) D``, the
Gaussian operator's stiffness; ``D = diag(A)``): the Rayleigh-Ritz step, preconditioned block
corrections, D-orthonormalisation, the residual and a canonical choice of signs.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .threads import over_row_blocks, worker_count

__all__ = ["stiffness_product", "stiffness_from_means", "kernel_means", "inverse_iteration_block", "rayleigh_ritz",
           "preconditioned_corrections", "smoothing_step",
           "d_gram", "d_orthonormal_complement", "relative_residual", "canonical_signs"]


#: Rows per block of the in-place and blockwise dense steps.
_ROWS = 16384


def stiffness_product(W: sp.spmatrix, areas: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``K Q`` with ``K = D (-G) D = diag(A * (W A)) - D W D``.

    Parameters
    ----------
    W : (n, n) sparse matrix
        Symmetric Gaussian weights, zero diagonal.
    areas : (n,) array
        Positive area weights ``A``.
    Q : (n, m) array
        Block of vectors.

    Returns
    -------
    (n, m) array
        ``K @ Q``; zero for constant columns.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    >>> stiffness_product(W, np.ones(2), np.ones((2, 1))).ravel().tolist()   # constants: kernel
    [0.0, 0.0]
    """
    W = sp.csr_matrix(W)
    return stiffness_from_means(Q, kernel_means(W, areas, Q), W @ areas, areas)


def stiffness_from_means(Q: np.ndarray, means: np.ndarray, rowsum: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """``K Q = D (s Q - W D Q)`` from the kernel's sums ``W D Q``, in place of them.

    Parameters
    ----------
    Q : (n, m) array
        Block of vectors.
    means : (n, m) array
        ``W D Q`` (:func:`kernel_means`); overwritten with the result.
    rowsum : (n,) array
        The kernel's row sums ``s = W A``.
    areas : (n,) array
        Area weights, the diagonal of ``D``.

    Returns
    -------
    (n, m) array
        ``K @ Q`` (the array ``means``).

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W, areas = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]])), np.ones(2)
    >>> Q = np.array([[1.0], [-1.0]])
    >>> stiffness_from_means(Q, kernel_means(W, areas, Q), W @ areas, areas).ravel().tolist()
    [2.0, -2.0]
    """
    for lo in range(0, Q.shape[0], _ROWS):  # a block of rows at a time: no (n, m) temporary
        rows = slice(lo, lo + _ROWS)
        means[rows] = areas[rows, None] * (rowsum[rows, None] * Q[rows] - means[rows])
    return means


def kernel_means(W: sp.spmatrix, areas: np.ndarray, Q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``W D Q``, the kernel's area-weighted sums of the columns of ``Q``, in row blocks on
    every core (sparse products release the GIL).

    Parameters
    ----------
    W : (n, n) sparse matrix
        Symmetric Gaussian weights, zero diagonal.
    areas : (n,) array
        Area weights ``A``.
    Q : (n, m) array
        Block of vectors.
    out : (n, m) array, optional
        Where to write the result (not ``Q``); a new array by default.

    Returns
    -------
    (n, m) array
        ``W @ (A[:, None] * Q)`` (``out`` where given).

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> W = sp.csr_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    >>> kernel_means(W, np.array([1.0, 2.0]), np.array([[1.0], [3.0]])).ravel().tolist()
    [6.0, 1.0]
    """
    W = sp.csr_matrix(W)
    AQ = areas[:, None] * Q
    if out is None:
        out = np.empty_like(AQ)

    def block(lo, hi):
        out[lo:hi] = W[lo:hi] @ AQ

    over_row_blocks(Q.shape[0], block, rows=max(1024, Q.shape[0] // (2 * worker_count()) + 1))
    return out


def d_gram(A: np.ndarray, B: np.ndarray, areas: np.ndarray, rows: int = 65536) -> np.ndarray:
    """``A^T D B``, in row blocks so that no (n, m) temporary is made.

    Parameters
    ----------
    A : (n, p) array
        Left block.
    B : (n, q) array
        Right block.
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    rows : int
        Rows per block.

    Returns
    -------
    (p, q) array
        ``A^T D B``.

    Examples
    --------
    >>> import numpy as np
    >>> d_gram(np.ones((3, 1)), np.ones((3, 1)), np.array([1.0, 2.0, 3.0])).tolist()
    [[6.0]]
    """
    out = np.zeros((A.shape[1], B.shape[1]))
    for lo in range(0, A.shape[0], rows):
        hi = lo + rows
        out += A[lo:hi].T @ (areas[lo:hi, None] * B[lo:hi])
    return out


def d_orthonormal_complement(X: np.ndarray, basis: np.ndarray, areas: np.ndarray, drop: float = 1e-10):
    """D-orthonormal columns spanning the part of span(X) D-orthogonal to ``basis``.

    Block Gram-Schmidt and an eigen-decomposition of the Gram matrix, twice (for round-off),
    dropping directions below ``drop`` of the largest: a few products with tall matrices
    instead of a QR of ``[basis, X]``.

    Parameters
    ----------
    X : (n, p) array
        Overwritten (the result is written in its buffer).
    basis : (n, m) array
        D-orthonormal.
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    drop : float
        Relative threshold below which a direction counts as already spanned.

    Returns
    -------
    (n, r) array
        ``r <= p`` D-orthonormal columns, D-orthogonal to ``basis``.

    Examples
    --------
    >>> import numpy as np
    >>> basis = np.eye(3)[:, :1]
    >>> d_orthonormal_complement(np.ones((3, 1)), basis, np.ones(3)).ravel().round(4).tolist()
    [0.0, 0.7071, 0.7071]
    """
    for _ in range(2):
        coefficients = d_gram(basis, X, areas)
        for lo in range(0, X.shape[0], _ROWS):  # in place: no (n, p) temporary
            X[lo:lo + _ROWS] -= basis[lo:lo + _ROWS] @ coefficients
        gram = d_gram(X, X, areas)
        s, V = np.linalg.eigh(0.5 * (gram + gram.T))
        if s.size == 0 or s[-1] <= 0:
            return X[:, :0]
        keep = s > drop * s[-1]
        X = _rotate_rows(X, V[:, keep] / np.sqrt(s[keep]))
    return X


def inverse_iteration_block(op, n: int, columns: int, power: int, seed: int = 0) -> np.ndarray:
    """An orthonormal (n, columns) block near the span of ``op``'s dominant eigenvectors:
    ``power`` steps of block inverse iteration from a seeded Gaussian block.

    With ``op`` a shift-inverted factorisation, each step is one block solve and a QR: dense
    products on the whole block, where Lanczos orthogonalises one vector at a time. The block
    only starts the Rayleigh-Ritz steps, which make its columns eigenvectors.

    Parameters
    ----------
    op : LinearOperator
        With ``solve_many`` (:func:`~eigengrad.solvers.factorization.shift_invert_operator`).
    n : int
        Rows.
    columns : int
        Columns, ``<= n``.
    power : int
        Steps, at least 1.
    seed : int, optional
        Of the starting block, so that repeated runs agree.

    Returns
    -------
    (n, columns) array
        Orthonormal columns.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from eigengrad.solvers.factorization import shift_invert_operator
    >>> op = shift_invert_operator(sp.diags(np.arange(50.0)).tocsc(), 0.5, "superlu")
    >>> Q = inverse_iteration_block(op, 50, 6, 3)
    >>> bool(np.allclose(Q.T @ Q, np.eye(6)))
    True
    >>> bool(np.linalg.norm(Q[:3], axis=1).min() > 0.99)    # the three smallest are in its span
    True
    """
    X = np.random.default_rng(seed).standard_normal((n, columns))
    for _ in range(max(1, int(power))):
        X = _orthonormal_columns(op.solve_many(X, overwrite=True))
    return X


def _orthonormal_columns(X: np.ndarray) -> np.ndarray:
    """An orthonormal basis of span(X) by Cholesky QR on the unit-scaled columns, in ``X``'s
    buffer: products on the whole block, several times faster than Householder QR; Householder
    where the Gram matrix is numerically singular."""
    X /= np.linalg.norm(X, axis=0)
    try:
        R = sla.cholesky(X.T @ X, lower=False)
    except np.linalg.LinAlgError:
        return np.linalg.qr(X)[0]
    return _rotate_rows(X, sla.solve_triangular(R, np.eye(R.shape[0]), lower=False))


def rayleigh_ritz(Q: np.ndarray, areas: np.ndarray, n_eigs: int, KQ: np.ndarray, overwrite: bool = False):
    """Ritz pairs of ``K phi = lambda D phi`` in the span of the columns of ``Q``.

    Parameters
    ----------
    Q : (n, m) array
        ``m >= n_eigs`` independent columns.
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    n_eigs : int
        Ritz pairs wanted, ``<= m``.
    KQ : (n, m) array
        ``K @ Q``.
    overwrite : bool, optional
        Write ``phi`` and ``K phi`` in the buffers of ``Q`` and ``KQ`` (no new (n, m) block).

    Returns
    -------
    vals : (n_eigs,) array
        Ascending.
    phi : (n, n_eigs) array
        D-orthonormal.
    Kphi : (n, n_eigs) array
        ``K @ phi``.

    Examples
    --------
    >>> import numpy as np
    >>> K = np.diag([0.0, 2.0, 1.0])
    >>> vals, phi, _ = rayleigh_ritz(np.eye(3), np.ones(3), 2, K @ np.eye(3))
    >>> vals.round(8).tolist()
    [0.0, 1.0]
    """
    vals, Y = _ritz_coefficients(Q, KQ, areas, n_eigs)
    if overwrite:
        return vals, _rotate_rows(Q, Y), _rotate_rows(KQ, Y)
    return vals, Q @ Y, KQ @ Y


def _ritz_coefficients(Q: np.ndarray, KQ: np.ndarray, areas: np.ndarray, n_eigs: int):
    """The projected pencil's ``n_eigs`` smallest eigenpairs: Ritz values and ``Y`` with ``phi = Q Y``."""
    Kr = Q.T @ KQ
    Mr = d_gram(Q, Q, areas)
    return sla.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T), subset_by_index=[0, n_eigs - 1])


def _rotate_rows(A: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``A Y`` for a (p, r) ``Y``, ``r <= p``, written in the buffer of a C-contiguous ``A`` a
    block of rows at a time; where ``r < p`` the result is a C-contiguous (n, r) view of the
    buffer's start (row ``i`` of it ends before row ``i + 1`` of ``A`` starts, so each block is
    read before it is overwritten)."""
    n, r = A.shape[0], Y.shape[1]
    if not A.flags.c_contiguous:
        return A @ Y
    out = A if r == A.shape[1] else A.reshape(-1)[:n * r].reshape(n, r)
    for lo in range(0, n, _ROWS):
        out[lo:lo + _ROWS] = A[lo:lo + _ROWS] @ Y
    return out


def _combine(A: np.ndarray, B: np.ndarray, YA: np.ndarray, YB: np.ndarray) -> np.ndarray:
    """``A <- A YA + B YB`` for a square ``YA``, in place, a block of rows at a time."""
    for lo in range(0, A.shape[0], _ROWS):
        rows = slice(lo, lo + _ROWS)
        out = A[rows] @ YA
        out += B[rows] @ YB
        A[rows] = out
    return A


def preconditioned_corrections(vals, phi, Kphi, areas, op, apply_K, steps: int, step_done=None,
                               release: bool = False):
    """Block Davidson steps on Ritz pairs of ``K phi = lambda D phi``.

    Each step adds the residuals, through the sparse companion's factorisation ``op``, to the
    subspace and takes its Ritz pairs again: they recover what a subspace from the companion
    or a subsample misses. ``K`` is applied once per step, to the corrections only, and no
    (n, 2m) block is formed.

    Parameters
    ----------
    vals : (m,) array
        Ritz values, ascending.
    phi : (n, m) array
        D-orthonormal Ritz vectors; overwritten.
    Kphi : (n, m) array
        ``K @ phi``; overwritten.
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    op : LinearOperator
        A preconditioner with ``solve_many`` (the companion's shift-inverted symmetric form).
    apply_K : callable
        ``Q -> K @ Q`` for (n, p) blocks.
    steps : int
        At most this many steps; fewer when the corrections add nothing new.
    step_done : callable, optional
        Called with no argument after each step.
    release : bool, optional
        Free ``op``'s factorisation (``op.release()``) after the last step's solve, before its
        product with ``K``, for a caller that needs it no more.

    Returns
    -------
    vals : (m,) array
        Improved Ritz values, ascending.
    phi : (n, m) array
        Their D-orthonormal vectors.
    Kphi : (n, m) array
        ``K @ phi``.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> from eigengrad.solvers.factorization import shift_invert_operator
    >>> K = np.diag(np.arange(6.0))
    >>> op = shift_invert_operator(sp.csc_matrix(K), 0.1, "superlu")
    >>> Q = np.eye(6)[:, :2] + 0.1        # a rough guess of the first two
    >>> vals, phi, Kphi = rayleigh_ritz(Q, np.ones(6), 2, K @ Q)
    >>> vals, _, _ = preconditioned_corrections(vals, phi, Kphi, np.ones(6), op, lambda X: K @ X, 3)
    >>> (vals.round(6) + 0.0).tolist()
    [0.0, 1.0]
    """
    sqrt_a = np.sqrt(areas)
    m = phi.shape[1]
    for step in range(steps):
        # The residual D phi diag(vals) - K phi, scaled for the symmetric form, in one buffer.
        r = phi * vals[None, :]
        r *= areas[:, None]
        np.subtract(r, Kphi, out=r)
        r /= sqrt_a[:, None]
        correction = op.solve_many(r, overwrite=True)
        del r  # the same buffer: not kept once the complement below replaces it
        if release and step + 1 == steps:
            op.release()
        correction /= sqrt_a[:, None]
        correction = d_orthonormal_complement(correction, phi, areas)
        if correction.shape[1] == 0:  # converged: nothing new to add
            break
        Kc = apply_K(correction)
        # [phi, correction] is D-orthonormal: the projected problem is a standard one. phi are
        # Ritz vectors, so phi^T K phi = diag(vals); K is symmetric, so the other blocks need
        # one product each (made symmetric where square).
        off, corner = phi.T @ Kc, correction.T @ Kc
        Kr = np.block([[np.diag(vals), off],
                       [off.T, 0.5 * (corner + corner.T)]])
        vals, Y = sla.eigh(Kr, subset_by_index=[0, m - 1])
        phi = _combine(phi, correction, Y[:m], Y[m:])
        del correction
        Kphi = _combine(Kphi, Kc, Y[:m], Y[m:])
        del Kc
        if step_done is not None:
            step_done()
    return vals, phi, Kphi


def smoothing_step(vals, phi, Kphi, areas, rowsum, means, steps: int = 1):
    """Steps of the eigen-equation's own fixed point, each followed by Rayleigh-Ritz.

    ``K phi = lambda D phi`` reads, point by point, ``phi_i = (W D phi)_i / (s_i - lambda)``
    with ``s = W A`` the kernel's row sums. Its right side is a Gaussian average, so one step
    removes the point-to-point roughness that a subspace from a sparse companion (and the
    corrections through its factor) leaves in the vectors, which a gradient would amplify; the
    Rayleigh-Ritz step that follows sorts out the smooth mixing the step leaves. Each step costs
    one product with the kernel, ``W D Q``: ``K Q = D (s Q - W D Q)`` follows from it, and so
    does ``W D`` of the next step's vectors (rotated by the Ritz coefficients); the first step's
    ``W D phi = s phi - D^-1 K phi`` comes from the ``K phi`` given.

    Parameters
    ----------
    vals : (m,) array
        Ritz values, ascending.
    phi : (n, m) array
        D-orthonormal Ritz vectors; overwritten (unless no step is taken).
    Kphi : (n, m) array
        ``K @ phi``; overwritten (unless no step is taken).
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    rowsum : (n,) array
        The kernel's row sums ``s = W A``.
    means : callable
        ``(Q, out) -> W D Q`` for (n, p) blocks, written in ``out``: the kernel's weighted sums.
    steps : int, optional
        At most this many; they stop where some ``s_i <= lambda_max``, for which the step is
        not a contraction.

    Returns
    -------
    vals : (m,) array
    phi : (n, m) array
    Kphi : (n, m) array
        As :func:`rayleigh_ritz` after the last step taken (the input where none was).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> from eigengrad.laplacian import point_geometry, gaussian_weights, default_h
    >>> geom = point_geometry(shapes.icosphere(3)[0])
    >>> W, areas = gaussian_weights(geom, default_h(geom)), np.full(642, 4 * np.pi / 642)
    >>> rough = np.random.default_rng(0).normal(size=(642, 4)) * 0.05 + geom.points[:, [0, 0, 1, 2]]
    >>> rough[:, 0] = 1.0
    >>> apply_K = lambda Q: stiffness_product(W, areas, Q)
    >>> vals, phi, Kphi = rayleigh_ritz(rough, areas, 4, apply_K(rough))
    >>> vals[1:].round(1).tolist()                # the roughness raises the Ritz values
    [2.2, 2.2, 2.2]
    >>> means = lambda Q, out: kernel_means(W, areas, Q, out)
    >>> vals, phi, _ = smoothing_step(vals, phi, Kphi, areas, W @ areas, means)
    >>> vals[1:].round(1).tolist()                # the unit sphere's 2, 2, 2
    [2.0, 2.0, 2.0]
    """
    m = phi.shape[1]
    if steps <= 0 or np.any(rowsum <= vals[-1]):
        return vals, phi, Kphi
    # Three (n, m) buffers at most: the step's vectors Q, their sums W D Q, and K Q (only when
    # another step follows; the last step writes K Q over W D Q).
    means_phi = Kphi
    for lo in range(0, phi.shape[0], _ROWS):  # W D phi = s phi - D^-1 K phi, over K phi
        rows = slice(lo, lo + _ROWS)
        means_phi[rows] = rowsum[rows, None] * phi[rows] - Kphi[rows] / areas[rows, None]
    free, spare = phi, None
    for step in range(steps):
        gap = rowsum[:, None] - vals[None, :]
        if step > 0 and np.any(gap <= 0):
            break
        Q = means_phi
        Q /= gap
        del gap
        means_Q = means(Q, free)
        if step + 1 < steps:
            spare = np.empty_like(Q) if spare is None else spare
            np.copyto(spare, means_Q)
            KQ = stiffness_from_means(Q, spare, rowsum, areas)
        else:
            KQ = stiffness_from_means(Q, means_Q, rowsum, areas)
        vals, Y = _ritz_coefficients(Q, KQ, areas, m)
        phi, Kphi = _rotate_rows(Q, Y), _rotate_rows(KQ, Y)
        if step + 1 < steps:
            means_phi = _rotate_rows(means_Q, Y)
            # Next step: its sums go to this step's phi's buffer (not needed after the quotient),
            # its K Q to this step's.
            free, spare = phi, Kphi
        del Q, KQ, means_Q
    return vals, phi, Kphi


def relative_residual(Kvecs, vecs, vals, areas, rows: int = 65536) -> float:
    """``max |K phi / A - lambda phi| / (lambda_max max |phi|)``, in row blocks.

    Parameters
    ----------
    Kvecs : (n, m) array
        ``K @ vecs``.
    vecs : (n, m) array
        Eigenvector estimates.
    vals : (m,) array
        Ascending.
    areas : (n,) array
        Area weights, the diagonal of ``D``.
    rows : int
        Rows per block.

    Returns
    -------
    float
        0 for exact eigenpairs.

    Examples
    --------
    >>> import numpy as np
    >>> relative_residual(np.diag([0.0, 2.0]), np.eye(2), np.array([0.0, 2.0]), np.ones(2))
    0.0
    """
    worst = 0.0
    for lo in range(0, vecs.shape[0], rows):
        hi = lo + rows
        block = Kvecs[lo:hi] / areas[lo:hi, None] - vecs[lo:hi] * vals[None, :]
        worst = max(worst, float(np.abs(block).max()))
    return worst / (max(vals[-1], 1e-300) * np.abs(vecs).max())


def canonical_signs(phi: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Signs (+-1 per column) that make repeated runs give the same eigenvectors.

    The area-weighted third moment of each eigenvector is made positive, or its largest entry
    where that moment vanishes.

    Parameters
    ----------
    phi : (n, m) array
        Eigenvectors as columns.
    areas : (n,) array
        Area weights.

    Returns
    -------
    (m,) array of +1.0 and -1.0
        Multiply the columns of ``phi`` by them.

    Examples
    --------
    >>> import numpy as np
    >>> canonical_signs(np.array([[-1.0], [-2.0], [1.0]]), np.ones(3)).tolist()
    [-1.0]
    """
    m3 = (areas[:, None] * phi**3).sum(axis=0)
    scale = np.abs(phi).max(axis=0)
    weak = np.abs(m3) <= 1e-8 * scale**3 * areas.sum()
    peak = phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])]
    sign = np.where(weak, np.sign(peak), np.sign(m3))
    sign[sign == 0] = 1.0
    return sign
