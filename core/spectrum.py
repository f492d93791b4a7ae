"""The spectral basis: eigenpairs of ``-L phi = lambda phi`` (paper section 3.2.1).

``L = G D`` with ``G`` symmetric and ``D = diag(A)`` positive, so the problem is solved as the
symmetric ``S psi = lambda psi`` with ``S = D^{1/2} (-G) D^{1/2}`` and ``phi = D^{-1/2} psi``:
eigenvalues ascending and >= 0, eigenvectors D-orthonormal (``phi^T D phi = I``).
``S`` is positive semi-definite (a weighted graph Laplacian in disguise), so shift-invert uses
a shift just below zero, relative to the operator's scale, and a Cholesky factorisation.
"""

from __future__ import annotations

import hashlib
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import validation
from .areas import cotan_weights, voronoi_cells
from .laplacian import (DEFAULT_TRUNCATION, PointGeometry, gaussian_weights, mesh_geometry,
                        point_geometry, resolve_h)
from .progress import Progress

__all__ = ["SpectralBasis", "solve_spectrum", "auto_solver", "FORMAT_VERSION"]

FORMAT_NAME = "eigengrad.SpectralBasis"
FORMAT_VERSION = 1
#: Below this many points the dense symmetric solver is faster and exact; it is also used up
#: to DENSE_MANY_LIMIT points when more than a tenth of the spectrum is asked for.
DENSE_LIMIT = 1500
DENSE_MANY_LIMIT = 4000
#: From this many points on, ``solver="auto"`` uses the two-level solver (eigengrad.multilevel):
#: 2.4x faster than "ritz" at 100,000 points, with eigenvalues within 3e-3 of the exact ones
#: instead of 4e-4 (benchmarks/RESULTS.md).
MULTILEVEL_LIMIT = 50000
#: From this many points on, ``solver="auto"`` uses the Rayleigh-Ritz solver ("ritz"), whose
#: eigenpairs are those of the Gaussian operator restricted to a subspace (residual reported
#: in ``SpectralBasis.residual``); below it, the exact shift-invert solver.
RITZ_LIMIT = 5000
#: Extra pairs asked of Lanczos so that no copy of a repeated eigenvalue is missed.
EIGSH_MARGIN = 10
#: Extra eigenpairs of the sparse companion kept for the Rayleigh-Ritz step, as a fraction.
RITZ_OVERSAMPLE = 0.1
#: Preconditioned corrections after the first Rayleigh-Ritz step (each costs one product with
#: the Gaussian operator and one solve with the companion's factor; see benchmarks/RESULTS.md).
RITZ_CORRECTIONS = 4


def points_hash(points: np.ndarray) -> str:
    """A short fingerprint of a point set, to check that a basis belongs to some geometry."""
    return hashlib.sha1(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest()[:16]


def _symmetric_form(W: sp.spmatrix, areas: np.ndarray) -> sp.csc_matrix:
    """``S = D^1/2 (-G) D^1/2``: off-diagonal ``-sqrt(A_i A_j) W_ij``, diagonal ``sum_j W_ij A_j``.

    Also, with ``W`` any symmetric non-negative weights, the symmetric form of their graph
    Laplacian over ``D``."""
    sqrt_a = np.sqrt(areas)
    off = sp.diags(sqrt_a) @ W @ sp.diags(sqrt_a)
    return (sp.diags(W @ areas) - off).tocsc()


def _graph_symmetric_form(W: sp.spmatrix, areas: np.ndarray) -> sp.csc_matrix:
    """Symmetric form ``D^-1/2 (diag(W 1) - W) D^-1/2`` of the graph Laplacian of ``W`` over ``D``."""
    inv = 1.0 / np.sqrt(areas)
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel() / areas) - sp.diags(inv) @ W @ sp.diags(inv)).tocsc()


def _eigsh_smallest(S: sp.csc_matrix, k: int, shift: float, solver: str, prog: Progress,
                    recover: bool = True):
    """The k smallest eigenpairs of a symmetric positive semi-definite S by shift-invert.

    Returns (values, vectors, the shift-inverted operator or None for the dense solver)."""
    n = S.shape[0]
    if solver == "dense":
        import scipy.linalg as sla

        return (*sla.eigh(S.toarray(), subset_by_index=[0, k - 1]), None)
    # Lanczos finds the copies of a repeated eigenvalue late (a symmetric sphere has
    # multiplicities 2l + 1): ask for a margin of extra pairs and keep the k smallest.
    k_ask = min(n - 1, k + max(EIGSH_MARGIN, k // 2))
    op = _shift_invert_operator(S, shift, solver, prog, expected_solves=4 * k_ask)
    v0 = np.random.default_rng(0).standard_normal(n)
    vals, vecs = spla.eigsh(S, k=k_ask, sigma=-shift, which="LM", OPinv=op, v0=v0, tol=1e-10,
                            ncv=min(n, max(2 * k_ask + 1, 20)))
    if recover:
        vals, vecs = _recover_missed_copies(S, op, vals, vecs)
    order = np.argsort(vals)[:k]
    return vals[order], vecs[:, order], op


def _recover_missed_copies(S, op, vals, vecs, block: int = 8, steps: int = 40):
    """Look for eigenvectors that Lanczos missed: inverse iteration on a random block kept
    orthogonal to the vectors found converges to the smallest eigenpairs not found yet (an
    exactly repeated eigenvalue's last copies); a Rayleigh-Ritz step merges any below the
    largest eigenvalue found."""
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


def auto_solver(n: int, n_eigs: int, companion: bool = True, multilevel: bool = True) -> str:
    """The solver ``solver="auto"`` picks for ``n`` points and ``n_eigs`` eigenpairs.

    ``companion``: whether a sparse companion operator is at hand (needed by "ritz");
    ``multilevel``: whether the two-level solver may be used (it needs a single kernel width).
    """
    if multilevel and n >= MULTILEVEL_LIMIT:
        return "multilevel"
    if n <= DENSE_LIMIT or (n <= DENSE_MANY_LIMIT and n_eigs > 0.1 * n):
        return "dense"
    if companion and n >= RITZ_LIMIT:
        return "ritz"
    return _default_factor()


def _default_factor() -> str:
    return "cholespy" if _has_cholespy() else "superlu"


def solve_spectrum(W: sp.spmatrix, areas: np.ndarray, n_eigs: int, solver: str = "auto",
                   progress=None, companion: sp.spmatrix | None = None):
    """The ``n_eigs`` smallest eigenpairs of ``-G D``, with ``G`` from the weights ``W``.

    Parameters
    ----------
    W : (n, n) symmetric sparse Gaussian weights (zero diagonal).
    areas : (n,) positive area weights.
    solver : ``"dense"``, ``"cholespy"`` or ``"superlu"`` solve the Gaussian operator itself
        (shift-invert with that factorisation); ``"ritz"`` solves the sparse ``companion``
        operator (about 6 non-zeros a row) for a few more eigenpairs than asked and takes the
        Rayleigh-Ritz eigenpairs of the Gaussian operator in their span; ``"auto"`` picks the
        dense solver for small problems, else ``"ritz"`` when a companion is given, else
        cholespy when installed, else SuperLU (:func:`auto_solver`).
    companion : (n, n) symmetric weights of a sparse Laplacian on the same points whose graph
        Laplacian is semi-definite (the Voronoi cells' finite-volume weights, or a mesh's
        cotangent weights).

    Returns
    -------
    eigenvalues : (N,) ascending, >= 0.
    eigenvectors : (n, N) D-orthonormal, sign-fixed.
    """
    vals, phi, _ = _solve_spectrum(W, areas, n_eigs, solver, progress, companion)
    return vals, phi


def _solve_spectrum(W, areas, n_eigs, solver, progress, companion):
    """:func:`solve_spectrum`, and ``K`` times the eigenvectors where the solver has them
    ("ritz"; None otherwise), so that the residual needs no further product."""
    n = areas.shape[0]
    if not 2 <= n_eigs < n:
        raise ValueError(f"n_eigs must be between 2 and n - 1 = {n - 1} for {n} points, got {n_eigs}")
    prog = Progress.wrap(progress)
    shift = _unit_free_shift(areas)
    factor = _default_factor()
    if solver == "auto":
        solver = auto_solver(n, n_eigs, companion is not None, multilevel=False)
    if solver not in ("dense", "cholespy", "superlu", "ritz"):
        raise ValueError(f"solver must be 'auto', 'dense', 'cholespy', 'superlu' or 'ritz', got {solver!r}")
    prog.start("eigensolve", total=100)
    sqrt_a = np.sqrt(areas)
    if solver == "ritz":
        if companion is None:
            raise ValueError("solver='ritz' needs the sparse companion weights")
        k_s = min(n - 1, n_eigs + max(10, int(RITZ_OVERSAMPLE * n_eigs)))
        # The Rayleigh-Ritz steps below absorb a missed copy; no recovery pass is needed here.
        _, psi, op = _eigsh_smallest(_graph_symmetric_form(companion, areas), k_s, shift, factor, prog,
                                     recover=False)
        apply_K = lambda Q: stiffness_product(W, areas, Q)  # noqa: E731
        # Iterate on all k_s pairs (the last few converge slowest) and keep the first n_eigs.
        Q = psi / sqrt_a[:, None]
        vals, phi, Kphi = rayleigh_ritz(Q, areas, k_s, apply_K(Q))
        vals, phi, Kphi = preconditioned_corrections(vals, phi, Kphi, areas, op, apply_K, RITZ_CORRECTIONS)
        vals, phi, Kphi = vals[:n_eigs], phi[:, :n_eigs], Kphi[:, :n_eigs]
    else:
        vals, vecs, _ = _eigsh_smallest(_symmetric_form(W, areas), n_eigs, shift, solver, prog)
        order = np.argsort(vals)
        vals, phi, Kphi = vals[order], vecs[:, order] / sqrt_a[:, None], None
    prog.update(100)
    prog.close()
    signs = _canonical_signs(phi, areas)
    # Round-off below zero on the kernel.
    return np.maximum(vals, 0.0), phi * signs, None if Kphi is None else Kphi * signs


def preconditioned_corrections(vals, phi, Kphi, areas, op, apply_K, steps: int, step_done=None):
    """Block Davidson steps on the Ritz pairs ``(vals, phi)`` of ``K phi = lambda D phi``
    (``Kphi = K @ phi``, ``phi`` D-orthonormal): each step adds the residuals, through the
    sparse companion's factorisation ``op``, to the subspace and takes its Ritz pairs again.
    They recover what a subspace from the companion or a subsample misses. K is applied once
    per step, to the corrections only, and no (n, 2m) block is formed; ``step_done()`` is
    called after each step. Returns the same number of pairs, and K times the vectors."""
    import scipy.linalg as sla

    sqrt_a = np.sqrt(areas)
    m = phi.shape[1]
    for _ in range(steps):
        # The residual D phi diag(vals) - K phi, scaled for the symmetric form, in one buffer.
        r = phi * vals[None, :]
        r *= areas[:, None]
        np.subtract(r, Kphi, out=r)
        r /= sqrt_a[:, None]
        correction = op.solve_many(r)
        del r
        correction /= sqrt_a[:, None]
        correction = _d_orthonormal_complement(correction, phi, areas)
        if correction.shape[1] == 0:  # converged: nothing new to add
            break
        Kc = apply_K(correction)
        # [phi, correction] is D-orthonormal: the projected problem is a standard one.
        off = 0.5 * (phi.T @ Kc + (correction.T @ Kphi).T)
        Kr = np.block([[0.5 * (phi.T @ Kphi + Kphi.T @ phi), off],
                       [off.T, 0.5 * (correction.T @ Kc + Kc.T @ correction)]])
        vals, Y = sla.eigh(Kr, subset_by_index=[0, m - 1])
        phi = _combine(phi, correction, Y[:m], Y[m:])
        del correction
        Kphi = _combine(Kphi, Kc, Y[:m], Y[m:])
        del Kc
        if step_done is not None:
            step_done()
    return vals, phi, Kphi


def _combine(A: np.ndarray, B: np.ndarray, YA: np.ndarray, YB: np.ndarray) -> np.ndarray:
    """``A YA + B YB`` with one temporary."""
    out = A @ YA
    out += B @ YB
    return out


def _d_gram(A: np.ndarray, B: np.ndarray, areas: np.ndarray, rows: int = 65536) -> np.ndarray:
    """``A^T D B``, in row blocks so that no (n, m) temporary is made."""
    out = np.zeros((A.shape[1], B.shape[1]))
    for lo in range(0, A.shape[0], rows):
        hi = lo + rows
        out += A[lo:hi].T @ (areas[lo:hi, None] * B[lo:hi])
    return out


def _d_orthonormal_complement(X: np.ndarray, basis: np.ndarray, areas: np.ndarray, drop: float = 1e-10):
    """D-orthonormal columns spanning the part of span(X) D-orthogonal to the D-orthonormal
    ``basis``: block Gram-Schmidt and an eigen-decomposition of the Gram matrix, twice (for
    round-off), dropping directions below ``drop`` of the largest. Costs a few products with
    tall matrices, several times less than a QR of ``[basis, X]``."""
    for _ in range(2):
        X -= basis @ _d_gram(basis, X, areas)
        gram = _d_gram(X, X, areas)
        s, V = np.linalg.eigh(0.5 * (gram + gram.T))
        if s.size == 0 or s[-1] <= 0:
            return X[:, :0]
        keep = s > drop * s[-1]
        X = X @ (V[:, keep] / np.sqrt(s[keep]))
    return X


def companion_operator(companion: sp.spmatrix, areas: np.ndarray, progress=None):
    """``(S + shift I)^-1`` for the symmetric form S of a companion's graph Laplacian over D."""
    return _shift_invert_operator(_graph_symmetric_form(companion, areas), _unit_free_shift(areas),
                                  _default_factor(), progress)


def _unit_free_shift(areas: np.ndarray) -> float:
    # Eigenvalues scale like 1 / length^2; the first non-zero one of a closed surface of
    # area a is about 8 pi / a. The shift is a small fraction of that, so it is unit-free.
    return 1e-3 * 8.0 * np.pi / areas.sum()


def stiffness_product(W: sp.spmatrix, areas: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """``K Q`` with ``K = D (-G) D = diag(A * (W A)) - D W D`` (the Gaussian operator's stiffness)."""
    return areas[:, None] * ((W @ areas)[:, None] * Q - W @ (areas[:, None] * Q))


def rayleigh_ritz(Q: np.ndarray, areas: np.ndarray, n_eigs: int, KQ: np.ndarray):
    """Ritz pairs of ``K phi = lambda D phi`` in the span of the columns of Q (n, m >= n_eigs),
    given ``KQ = K @ Q``; returns the values, the vectors and K times the vectors."""
    import scipy.linalg as sla

    Kr = Q.T @ KQ
    Mr = _d_gram(Q, Q, areas)
    vals, Y = sla.eigh(0.5 * (Kr + Kr.T), 0.5 * (Mr + Mr.T), subset_by_index=[0, n_eigs - 1])
    return vals, Q @ Y, KQ @ Y


def _has_cholespy() -> bool:
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return False
    return True


def _shift_invert_operator(S: sp.csc_matrix, shift: float, solver: str, prog: Progress | None = None,
                           expected_solves: int = 400) -> spla.LinearOperator:
    """``(S + shift I)^-1`` from one factorisation; counts its solves as progress."""
    n = S.shape[0]
    M = (S + shift * sp.identity(n, format="csc")).tocsc()
    if solver == "cholespy":
        from cholespy import CholeskySolverD, MatrixType

        coo = M.tocoo()
        chol = CholeskySolverD(n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data, MatrixType.COO)

        def factor_solve(b):
            b = np.ascontiguousarray(b, dtype=np.float64).reshape(n, -1)
            x = np.zeros_like(b)
            chol.solve(b, x)
            return x.reshape(-1) if x.shape[1] == 1 else x
    elif solver == "superlu":
        factor_solve = spla.splu(M).solve
    else:
        raise ValueError(f"unknown factorisation {solver!r}")
    count = [0]

    def solve(b):
        count[0] += 1
        if prog is not None and count[0] % 10 == 0:
            # Lanczos needs a few solves per eigenpair; report up to 99% until it returns.
            prog.update(max(0, min(99, 100 * count[0] // expected_solves) - prog.done))
        return factor_solve(b)

    op = spla.LinearOperator((n, n), matvec=solve, dtype=np.float64)
    op.solve_many = lambda B: factor_solve(np.asfortranarray(B) if solver == "superlu" else B)
    return op


def _relative_residual(Kvecs, vecs, vals, areas, rows: int = 65536) -> float:
    """``max |K phi / A - lambda phi| / (lambda_max max |phi|)``, in row blocks."""
    worst = 0.0
    for lo in range(0, vecs.shape[0], rows):
        hi = lo + rows
        block = Kvecs[lo:hi] / areas[lo:hi, None] - vecs[lo:hi] * vals[None, :]
        worst = max(worst, float(np.abs(block).max()))
    return worst / (max(vals[-1], 1e-300) * np.abs(vecs).max())


def _canonical_signs(phi: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Signs (+-1 per column) that make the area-weighted third moment of each eigenvector
    positive (the largest entry where that vanishes), so that repeated runs give the same signs."""
    m3 = (areas[:, None] * phi**3).sum(axis=0)
    scale = np.abs(phi).max(axis=0)
    weak = np.abs(m3) <= 1e-8 * scale**3 * areas.sum()
    peak = phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])]
    sign = np.where(weak, np.sign(peak), np.sign(m3))
    sign[sign == 0] = 1.0
    return sign


@dataclass
class SpectralBasis:
    """Eigenpairs of a discrete Laplace operator on a point set, computed once and reused.

    Attributes
    ----------
    points : (n, 3) positions the basis was built on.
    areas : (n,) area weights ``A`` (the diagonal of ``D``).
    eigenvalues : (N,) ascending, >= 0 (``-L phi = lambda phi``).
    eigenvectors : (n, N) D-orthonormal: ``phi.T @ (areas[:, None] * phi) == I``.
    faces : (m, 3) triangles for a mesh basis, else None.
    h : kernel width used (scalar or (n,)).
    kind : ``"points"`` (Voronoi-Laplace) or ``"mesh"`` (mesh-Laplace).
    residual : ``max |-L phi - lambda phi| / (lambda_max max |phi|)`` of the eigenpairs (about
        1e-14 for the shift-invert and dense solvers; the Rayleigh-Ritz solvers report theirs).
    """

    points: np.ndarray
    areas: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    faces: np.ndarray | None = None
    h: float | np.ndarray = 0.0
    kind: str = "points"
    d0: float = 0.0
    residual: float = float("nan")
    _geometry: PointGeometry | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        # The basis owns its arrays: a caller editing its own points later must not change it.
        self.points = np.array(self.points, dtype=np.float64)
        if self.faces is not None:
            self.faces = np.array(self.faces, dtype=np.int64)

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_points(cls, points, n_eigs: int = 100, h=None, truncation: float = DEFAULT_TRUNCATION,
                    solver: str = "auto", progress=None) -> "SpectralBasis":
        """Voronoi-Laplace eigenbasis of a point cloud.

        Parameters
        ----------
        points : (n, 3)
        n_eigs : number of eigenpairs N (the paper uses 100), 2 <= N < n.
        h, truncation : kernel width and cut-off, see :func:`eigengrad.voronoi_laplacian`.
        solver : ``"auto"``, ``"dense"``, ``"cholespy"``, ``"superlu"``, ``"ritz"`` (see
            :func:`solve_spectrum`) or ``"multilevel"`` (see :mod:`eigengrad.multilevel`);
            ``"auto"`` picks by size (:func:`auto_solver`): dense for small clouds, exact
            shift-invert below ``RITZ_LIMIT`` points, "ritz" below ``MULTILEVEL_LIMIT``, and the
            two-level solver beyond.
        progress : a callable ``progress(stage, done, total)`` or a :class:`Progress`.
        """
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom = point_geometry(points)
        prog.update(1)
        n_eigs = _check_n_eigs(n_eigs, geom.points.shape[0])
        prog.start("areas", total=1)
        areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
        prog.update(1)
        return cls._build(geom, areas, None, "points", n_eigs, h, truncation, solver, prog, companion)

    @classmethod
    def from_mesh(cls, vertices, faces, n_eigs: int = 100, h=None, truncation: float = DEFAULT_TRUNCATION,
                  solver: str = "auto", progress=None) -> "SpectralBasis":
        """Mesh-Laplace eigenbasis (Belkin-Sun-Wang 2008) of a triangle mesh's vertices."""
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom, f, areas = mesh_geometry(vertices, faces)
        prog.update(1)
        n_eigs = _check_n_eigs(n_eigs, geom.points.shape[0])
        # The cotangent Laplacian (semi-definite even with obtuse triangles, being the P1
        # stiffness matrix) spans the same smooth functions as the Gaussian operator's eigenvectors.
        companion = cotan_weights(geom.points, f)
        return cls._build(geom, areas, f, "mesh", n_eigs, h, truncation, solver, prog, companion)

    @classmethod
    def _build(cls, geom, areas, faces, kind, n_eigs, h, truncation, solver, prog, companion):
        h_value = resolve_h(h, geom)
        n = geom.points.shape[0]
        if solver == "auto":
            solver = auto_solver(n, n_eigs, companion is not None, multilevel=np.ndim(h_value) == 0)
        if solver == "multilevel":
            from .multilevel import multilevel_spectrum

            vals, vecs, Kvecs = multilevel_spectrum(geom, areas, h_value, truncation, n_eigs, progress=prog,
                                                    companion=companion)
        else:
            prog.start("operator", total=1)
            W = gaussian_weights(geom, h_value, truncation)
            _check_connected_kernel(W, geom)
            prog.update(1)
            vals, vecs, Kvecs = _solve_spectrum(W, areas, n_eigs, solver, prog, companion)
            if Kvecs is None:
                Kvecs = stiffness_product(W, areas, vecs)
        residual = _relative_residual(Kvecs, vecs, vals, areas)
        return cls(geom.points, areas, vals, vecs, faces, h_value, kind, geom.d0, residual, geom)

    # -- helpers ------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        return self.points.shape[0]

    @property
    def n_eigs(self) -> int:
        return self.eigenvalues.shape[0]

    @property
    def geometry(self) -> PointGeometry:
        """Neighbours and tangent frames of ``points`` (rebuilt lazily after ``load``)."""
        if self._geometry is None:
            # A mesh may have coincident vertices (seams); only a cloud must not.
            self._geometry = point_geometry(self.points, allow_duplicates=self.faces is not None)
        return self._geometry

    def coefficients(self, f: np.ndarray, n_function: int | None = None) -> np.ndarray:
        """Step 1: ``alpha = phi^T D f`` for the first ``n_function`` eigenvectors: (K1,) or (K1, m)."""
        a, single = validation.check_function(f, self.n_points)
        k1 = self.n_eigs if n_function is None else validation.check_counts(n_function, None, self.n_eigs)[0]
        alpha = self.eigenvectors[:, :k1].T @ (self.areas[:, None] * a)
        return alpha[:, 0] if single else alpha

    def reconstruct(self, f: np.ndarray, n_function: int | None = None) -> np.ndarray:
        """The low-pass reconstruction ``sum_{i < K1} alpha_i phi_i`` of ``f``: same shape as f."""
        alpha = self.coefficients(f, n_function)
        return self.eigenvectors[:, : alpha.shape[0]] @ alpha

    def fingerprint(self) -> str:
        return points_hash(self.points)

    # -- persistence --------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the basis to ``path`` (a versioned ``.npz``), atomically."""
        from .fileio import atomic_output

        with atomic_output(os.fspath(path)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(
                    fh, format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION),
                    points=self.points, areas=self.areas, eigenvalues=self.eigenvalues,
                    eigenvectors=self.eigenvectors,
                    faces=self.faces if self.faces is not None else np.zeros((0, 3), np.int64),
                    h=np.asarray(self.h, dtype=np.float64), kind=np.array(self.kind),
                    d0=np.array(self.d0), residual=np.array(self.residual),
                    fingerprint=np.array(self.fingerprint()))

    @classmethod
    def load(cls, path) -> "SpectralBasis":
        """Read a basis written by :meth:`save`; a foreign, truncated or newer file is a ValueError."""
        path = os.fspath(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ValueError(f"basis file not found: {path!r}") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{path!r} is not a readable eigengrad basis file ({exc})") from None
        if "format" not in data or str(data["format"]) != FORMAT_NAME:
            raise ValueError(f"{path!r} is not an eigengrad basis file (no '{FORMAT_NAME}' header)")
        version = int(data.get("version", -1))
        if version != FORMAT_VERSION:
            raise ValueError(f"{path!r} has basis format version {version}; this eigengrad reads version {FORMAT_VERSION}")
        needed = {"points", "areas", "eigenvalues", "eigenvectors", "faces", "h", "kind", "d0", "fingerprint"}
        missing = needed - set(data)
        if missing:
            raise ValueError(f"{path!r} is missing fields {sorted(missing)}")
        pts, areas, vals, vecs = data["points"], data["areas"], data["eigenvalues"], data["eigenvectors"]
        n = pts.shape[0] if pts.ndim == 2 else -1
        if (pts.ndim != 2 or pts.shape[1] != 3 or areas.shape != (n,) or vals.ndim != 1
                or vecs.shape != (n, vals.shape[0])):
            raise ValueError(
                f"{path!r} has inconsistent shapes: points {pts.shape}, areas {areas.shape}, "
                f"eigenvalues {vals.shape}, eigenvectors {vecs.shape}")
        if points_hash(pts) != str(data["fingerprint"]):
            raise ValueError(f"{path!r} is corrupt: its points do not match its fingerprint")
        if not (np.isfinite(vecs).all() and np.isfinite(vals).all() and np.all(areas > 0)):
            raise ValueError(f"{path!r} is corrupt: non-finite eigenpairs or non-positive areas")
        kind, h = str(data["kind"]), data["h"]
        if kind not in ("points", "mesh"):
            raise ValueError(f"{path!r} is corrupt: unknown basis kind {kind!r}")
        if not (np.all(np.isfinite(h)) and np.all(h > 0)) or h.ndim not in (0, 1):
            raise ValueError(f"{path!r} is corrupt: kernel width h must be positive, got shape {h.shape}")
        if np.any(vals < 0) or np.any(np.diff(vals) < 0):
            raise ValueError(f"{path!r} is corrupt: eigenvalues must be ascending and non-negative")
        faces = data["faces"] if data["faces"].size else None
        if faces is not None:
            try:
                faces = validation.check_faces(faces, n, "faces in the basis file")
            except ValueError as exc:
                raise ValueError(f"{path!r} is corrupt: {exc}") from None
        residual = float(data["residual"]) if "residual" in data else float("nan")
        return cls(pts, areas, vals, vecs, faces, float(h) if h.ndim == 0 else h, kind,
                   float(data["d0"]), residual)


def _check_connected_kernel(W: sp.csr_matrix, geom: PointGeometry) -> None:
    """A point without a neighbour within the kernel's radius is a component of its own (one
    more zero eigenvalue), which a stray scan point may be; when more than 1% of the points are
    alone, h is too small for the sampling."""
    lonely = np.diff(W.indptr) == 0
    if lonely.sum() > 0.01 * lonely.size:
        idx = np.flatnonzero(lonely)
        raise ValueError(
            f"h is too small: {idx.size} points have no neighbour within the kernel radius "
            f"(first: {idx[:5].tolist()}; mean spacing d0 = {geom.d0:.3g}, so h should be about d0^2)")


def _check_n_eigs(n_eigs, n: int) -> int:
    if isinstance(n_eigs, (bool, np.bool_)) or not isinstance(n_eigs, (int, np.integer)):
        raise ValueError(f"n_eigs must be an integer, got {n_eigs!r}")
    if not 2 <= int(n_eigs) < n:
        raise ValueError(f"n_eigs must be between 2 and n - 1 = {n - 1} for {n} points, got {n_eigs}")
    return int(n_eigs)
