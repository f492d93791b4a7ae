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
from .areas import voronoi_areas
from .laplacian import (DEFAULT_TRUNCATION, PointGeometry, gaussian_weights, mesh_geometry,
                        point_geometry, resolve_h)
from .progress import Progress

__all__ = ["SpectralBasis", "solve_spectrum", "FORMAT_VERSION"]

FORMAT_NAME = "eigengrad.SpectralBasis"
FORMAT_VERSION = 1
#: Below this many points the dense symmetric solver is faster and exact; it is also used up
#: to DENSE_MANY_LIMIT points when more than a tenth of the spectrum is asked for.
DENSE_LIMIT = 1500
DENSE_MANY_LIMIT = 4000
#: From this many points on, ``solver="auto"`` uses the two-level solver (eigengrad.multilevel).
MULTILEVEL_LIMIT = 30000


def points_hash(points: np.ndarray) -> str:
    """A short fingerprint of a point set, to check that a basis belongs to some geometry."""
    return hashlib.sha1(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest()[:16]


def solve_spectrum(W: sp.spmatrix, areas: np.ndarray, n_eigs: int, solver: str = "auto",
                   progress=None):
    """The ``n_eigs`` smallest eigenpairs of ``-G D``, with ``G`` from the weights ``W``.

    Parameters
    ----------
    W : (n, n) symmetric sparse Gaussian weights (zero diagonal).
    areas : (n,) positive area weights.
    solver : ``"auto"``, ``"dense"``, ``"cholespy"`` or ``"superlu"`` (shift-invert factorisation).

    Returns
    -------
    eigenvalues : (N,) ascending, >= 0.
    eigenvectors : (n, N) D-orthonormal, sign-fixed.
    """
    n = areas.shape[0]
    if not 2 <= n_eigs < n:
        raise ValueError(f"n_eigs must be between 2 and n - 1 = {n - 1} for {n} points, got {n_eigs}")
    prog = Progress.wrap(progress)
    sqrt_a = np.sqrt(areas)
    # S = D^1/2 (-G) D^1/2 : off-diagonal -sqrt(A_i A_j) W_ij, diagonal sum_j W_ij A_j.
    off = sp.diags(sqrt_a) @ W @ sp.diags(sqrt_a)
    diag = W @ areas
    S = (sp.diags(diag) - off).tocsc()
    # Eigenvalues scale like 1 / length^2; the first non-zero one of a closed surface of
    # area a is about 8 pi / a. The shift is a small fraction of that, so it is unit-free.
    shift = 1e-3 * 8.0 * np.pi / areas.sum()
    if solver == "auto":
        dense = n <= DENSE_LIMIT or (n <= DENSE_MANY_LIMIT and n_eigs > 0.1 * n)
        solver = "dense" if dense else ("cholespy" if _has_cholespy() else "superlu")
    prog.start("eigensolve", total=1)
    if solver == "dense":
        import scipy.linalg as sla

        vals, vecs = sla.eigh(S.toarray(), subset_by_index=[0, n_eigs - 1])
    elif solver in ("cholespy", "superlu"):
        op = _shift_invert_operator(S, shift, solver)
        rng = np.random.default_rng(0)
        v0 = rng.standard_normal(n)
        vals, vecs = spla.eigsh(S, k=n_eigs, sigma=-shift, which="LM", OPinv=op, v0=v0,
                                tol=1e-10)
    else:
        raise ValueError(f"solver must be 'auto', 'dense', 'cholespy' or 'superlu', got {solver!r}")
    prog.update(1)
    prog.close()
    order = np.argsort(vals)
    vals, vecs = vals[order], vecs[:, order]
    vals = np.maximum(vals, 0.0)  # round-off below zero on the kernel
    phi = vecs / sqrt_a[:, None]
    return vals, _fix_signs(phi, areas)


def _has_cholespy() -> bool:
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return False
    return True


def _shift_invert_operator(S: sp.csc_matrix, shift: float, solver: str) -> spla.LinearOperator:
    n = S.shape[0]
    M = (S + shift * sp.identity(n, format="csc")).tocsc()
    if solver == "cholespy":
        from cholespy import CholeskySolverD, MatrixType

        coo = M.tocoo()
        chol = CholeskySolverD(n, coo.row.astype(np.int32), coo.col.astype(np.int32), coo.data, MatrixType.COO)

        def solve(b):
            b = np.ascontiguousarray(b, dtype=np.float64).reshape(n, -1)
            x = np.zeros_like(b)
            chol.solve(b, x)
            return x.reshape(-1) if x.shape[1] == 1 else x
    else:
        lu = spla.splu(M)
        solve = lu.solve
    return spla.LinearOperator((n, n), matvec=solve, dtype=np.float64)


def _fix_signs(phi: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Make the area-weighted third moment of each eigenvector positive (the largest entry
    where that vanishes), so that repeated runs give the same signs."""
    m3 = (areas[:, None] * phi**3).sum(axis=0)
    scale = np.abs(phi).max(axis=0)
    weak = np.abs(m3) <= 1e-8 * scale**3 * areas.sum()
    peak = phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])]
    sign = np.where(weak, np.sign(peak), np.sign(m3))
    sign[sign == 0] = 1.0
    return phi * sign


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
    """

    points: np.ndarray
    areas: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    faces: np.ndarray | None = None
    h: float | np.ndarray = 0.0
    kind: str = "points"
    d0: float = 0.0
    _geometry: PointGeometry | None = field(default=None, repr=False, compare=False)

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
        solver : ``"auto"``, ``"dense"``, ``"cholespy"``, ``"superlu"`` (see :func:`solve_spectrum`)
            or ``"multilevel"`` (see :mod:`eigengrad.multilevel`); ``"auto"`` picks the dense
            solver for small clouds, shift-invert up to ``MULTILEVEL_LIMIT`` points, and the
            two-level solver beyond.
        progress : a callable ``progress(stage, done, total)`` or a :class:`Progress`.
        """
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom = point_geometry(points)
        prog.update(1)
        n_eigs = _check_n_eigs(n_eigs, geom.points.shape[0])
        prog.start("areas", total=1)
        areas = voronoi_areas(geom.points, geom.tree, geom.frames)
        prog.update(1)
        return cls._build(geom, areas, None, "points", n_eigs, h, truncation, solver, prog)

    @classmethod
    def from_mesh(cls, vertices, faces, n_eigs: int = 100, h=None, truncation: float = DEFAULT_TRUNCATION,
                  solver: str = "auto", progress=None) -> "SpectralBasis":
        """Mesh-Laplace eigenbasis (Belkin-Sun-Wang 2008) of a triangle mesh's vertices."""
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom, f, areas = mesh_geometry(vertices, faces)
        prog.update(1)
        n_eigs = _check_n_eigs(n_eigs, geom.points.shape[0])
        return cls._build(geom, areas, f, "mesh", n_eigs, h, truncation, solver, prog)

    @classmethod
    def _build(cls, geom, areas, faces, kind, n_eigs, h, truncation, solver, prog):
        h_value = resolve_h(h, geom)
        n = geom.points.shape[0]
        if solver == "multilevel" or (solver == "auto" and n >= MULTILEVEL_LIMIT and np.ndim(h_value) == 0):
            from .multilevel import multilevel_spectrum

            vals, vecs = multilevel_spectrum(geom, areas, h_value, truncation, n_eigs, progress=prog)
        else:
            prog.start("operator", total=1)
            W = gaussian_weights(geom, h_value, truncation)
            prog.update(1)
            vals, vecs = solve_spectrum(W, areas, n_eigs, solver, prog)
        return cls(geom.points, areas, vals, vecs, faces, h_value, kind, geom.d0, geom)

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
            self._geometry = point_geometry(self.points)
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
                    d0=np.array(self.d0), fingerprint=np.array(self.fingerprint()))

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
        faces = data["faces"] if data["faces"].size else None
        h = data["h"]
        return cls(pts, areas, vals, vecs, faces, float(h) if h.ndim == 0 else h, str(data["kind"]),
                   float(data["d0"]))


def _check_n_eigs(n_eigs, n: int) -> int:
    if isinstance(n_eigs, (bool, np.bool_)) or not isinstance(n_eigs, (int, np.integer)):
        raise ValueError(f"n_eigs must be an integer, got {n_eigs!r}")
    if not 2 <= int(n_eigs) < n:
        raise ValueError(f"n_eigs must be between 2 and n - 1 = {n - 1} for {n} points, got {n_eigs}")
    return int(n_eigs)
