"""The spectral basis: eigenpairs of ``-L phi = lambda phi`` (paper section 3.2.1), computed
once for a point cloud or mesh and reused for every function on it.

The eigensolvers live in :mod:`eigengrad.solvers` (this module only calls them), the file
format in :mod:`eigengrad.basis_file`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import validation
from .areas import cotan_weights, voronoi_cells
from .basis_file import FORMAT_VERSION, points_hash, read_basis, write_basis
from .laplacian import DEFAULT_TRUNCATION, PointGeometry, mesh_geometry, point_geometry
from .progress import Progress
from .solvers.choice import auto_solver
from .solvers.direct import solve_spectrum
from .solvers.dispatch import basis_spectrum, check_basis_arguments
from .solvers.subspace import stiffness_product
from .solvers.threads import with_limited_blas

__all__ = ["SpectralBasis", "solve_spectrum", "auto_solver", "stiffness_product", "points_hash",
           "FORMAT_VERSION"]


@dataclass
class SpectralBasis:
    """Eigenpairs of a discrete Laplace operator on a point set, computed once and reused.

    Attributes
    ----------
    points : (n, 3) array
        Positions the basis was built on.
    areas : (n,) array
        Area weights ``A`` (the diagonal of ``D``), length^2.
    eigenvalues : (N,) array
        Ascending, >= 0 (``-L phi = lambda phi``), 1 / length^2.
    eigenvectors : (n, N) array
        D-orthonormal: ``phi.T @ (areas[:, None] * phi) == I``.
    faces : (m, 3) int array or None
        Triangles for a mesh basis.
    h : float or (n,) array
        Kernel width used, length^2.
    kind : {"points", "mesh"}
        Voronoi-Laplace or mesh-Laplace.
    d0 : float
        Mean spacing of the points.
    residual : float
        ``max |-L phi - lambda phi| / (lambda_max max |phi|)`` of the eigenpairs (round-off for
        the shift-invert and dense solvers; the Rayleigh-Ritz solvers report theirs).
    pose_cache : tuple or None
        ``(points_hash(pose), PointGeometry)`` of the last deformed pose gradients were taken
        on, so that a second call with that pose reuses its neighbourhoods; not saved.

    Examples
    --------
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> basis = eg.SpectralBasis.from_points(shapes.icosphere(2)[0], n_eigs=4)
    >>> basis.n_points, basis.n_eigs
    (162, 4)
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
    pose_cache: tuple | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        # The basis owns its arrays: a caller editing its own points later must not change it.
        self.points = np.array(self.points, dtype=np.float64)
        if self.faces is not None:
            self.faces = np.array(self.faces, dtype=np.int64)

    # -- construction -------------------------------------------------------------------
    @classmethod
    @with_limited_blas
    def from_points(cls, points, n_eigs: int = 100, h=None, truncation: float = DEFAULT_TRUNCATION,
                    solver: str = "auto", progress=None) -> "SpectralBasis":
        """Voronoi-Laplace eigenbasis of a point cloud.

        Every argument is checked before the areas and the eigensolve, the costly steps.

        Parameters
        ----------
        points : (n, 3) array
            Distinct positions, any units of length.
        n_eigs : int
            Number of eigenpairs N (the paper uses 100), ``2 <= N < n``.
        h : float, (n,) array or None
            Kernel width (length^2); None picks :func:`eigengrad.laplacian.default_h`.
        truncation : float
            Kernel cut-off in (0, 1), see :func:`eigengrad.voronoi_laplacian`.
        solver : str
            ``"auto"``, ``"dense"``, ``"cholespy"``, ``"superlu"``, ``"ritz"`` (see
            :func:`eigengrad.solvers.direct.solve_spectrum`) or ``"multilevel"`` (see
            :mod:`eigengrad.solvers.multilevel`); ``"auto"`` picks by size
            (:func:`eigengrad.solvers.choice.auto_solver`): dense for small clouds, exact
            shift-invert below ``RITZ_LIMIT`` points, "ritz" below ``MULTILEVEL_LIMIT``, and
            the two-level solver beyond (and from ``MULTILEVEL_SMALL_LIMIT`` where its
            subsample is at most ``MULTILEVEL_SHARE`` of the points).
        progress : callable, Progress or None
            ``progress(stage, done, total)`` or a :class:`Progress`.

        Returns
        -------
        SpectralBasis
            ``eigenvalues`` (N,), ``eigenvectors`` (n, N), ``areas`` (n,).

        Examples
        --------
        >>> import eigengrad as eg
        >>> from eigengrad import shapes
        >>> basis = eg.SpectralBasis.from_points(shapes.icosphere(3)[0], n_eigs=9)
        >>> basis.eigenvalues.round(0).tolist()        # the unit sphere's l(l + 1)
        [0.0, 2.0, 2.0, 2.0, 6.0, 6.0, 6.0, 6.0, 6.0]
        """
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom = point_geometry(points)
        prog.update(1)
        n_eigs, solver, h_value = check_basis_arguments(geom, n_eigs, solver, h, truncation)
        prog.start("areas", total=1)
        areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
        prog.update(1)
        return cls._build(geom, areas, None, "points", n_eigs, h_value, truncation, solver, prog, companion)

    @classmethod
    @with_limited_blas
    def from_mesh(cls, vertices, faces, n_eigs: int = 100, h=None, truncation: float = DEFAULT_TRUNCATION,
                  solver: str = "auto", progress=None) -> "SpectralBasis":
        """Mesh-Laplace eigenbasis (Belkin-Sun-Wang 2008) of a triangle mesh's vertices.

        Every argument is checked before the eigensolve.

        Parameters
        ----------
        vertices : (n, 3) array
            Positions, any units of length.
        faces : (m, 3) int array
            Triangles, indices into ``vertices``.
        n_eigs : int
            As for :meth:`from_points`.
        h : float, (n,) array or None
            As for :meth:`from_points`.
        truncation : float
            As for :meth:`from_points`.
        solver : str
            As for :meth:`from_points`; the sparse companion of "ritz" is the cotangent Laplacian.
        progress : callable, Progress or None
            As for :meth:`from_points`.

        Returns
        -------
        SpectralBasis
            With ``faces`` and ``kind == "mesh"``.

        Examples
        --------
        >>> import eigengrad as eg
        >>> from eigengrad import shapes
        >>> v, f = shapes.icosphere(3)
        >>> basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=4)
        >>> basis.kind, basis.eigenvectors.shape
        ('mesh', (642, 4))
        """
        prog = Progress.wrap(progress)
        prog.start("neighbours", total=1)
        geom, f, areas = mesh_geometry(vertices, faces)
        prog.update(1)
        n_eigs, solver, h_value = check_basis_arguments(geom, n_eigs, solver, h, truncation)
        # The cotangent Laplacian (semi-definite even with obtuse triangles, being the P1
        # stiffness matrix) spans the same smooth functions as the Gaussian operator's eigenvectors.
        companion = cotan_weights(geom.points, f)
        return cls._build(geom, areas, f, "mesh", n_eigs, h_value, truncation, solver, prog, companion)

    @classmethod
    def _build(cls, geom, areas, faces, kind, n_eigs, h_value, truncation, solver, prog, companion):
        vals, vecs, residual = basis_spectrum(geom, areas, h_value, truncation, n_eigs, solver, prog, companion)
        return cls(geom.points, areas, vals, vecs, faces, h_value, kind, geom.d0, residual, geom)

    # -- helpers ------------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of points n."""
        return self.points.shape[0]

    @property
    def n_eigs(self) -> int:
        """Number of eigenpairs N."""
        return self.eigenvalues.shape[0]

    @property
    def geometry(self) -> PointGeometry:
        """Neighbours and tangent frames of ``points`` (rebuilt lazily after ``load``)."""
        if self._geometry is None:
            # A mesh may have coincident vertices (seams); only a cloud must not.
            self._geometry = point_geometry(self.points, allow_duplicates=self.faces is not None)
        return self._geometry

    def coefficients(self, f: np.ndarray, n_function: int | None = None) -> np.ndarray:
        """Step 1: the spectral coefficients ``alpha = phi^T D f`` of ``f``.

        Parameters
        ----------
        f : (n,) or (n, m) array
            One function, or m functions as columns, at the points.
        n_function : int, optional
            K1, how many eigenvectors to use (all N by default).

        Returns
        -------
        (K1,) or (K1, m) array
            In the units of ``f`` times length.

        Examples
        --------
        >>> import eigengrad as eg
        >>> from eigengrad import shapes
        >>> v = shapes.icosphere(3)[0]
        >>> basis = eg.SpectralBasis.from_points(v, n_eigs=9)
        >>> alpha = basis.coefficients(v[:, 2])          # z: a degree-1 harmonic
        >>> bool(abs(alpha[0]) < 1e-8 and (alpha[4:] ** 2).sum() < 1e-6 * (alpha ** 2).sum())
        True
        """
        a, single = validation.check_function(f, self.n_points)
        k1 = self.n_eigs if n_function is None else validation.check_counts(n_function, None, self.n_eigs)[0]
        alpha = self.eigenvectors[:, :k1].T @ (self.areas[:, None] * a)
        return alpha[:, 0] if single else alpha

    def reconstruct(self, f: np.ndarray, n_function: int | None = None) -> np.ndarray:
        """The low-pass reconstruction ``sum_{i < K1} alpha_i phi_i`` of ``f``.

        Parameters
        ----------
        f : (n,) or (n, m) array
            One function, or m functions as columns, at the points.
        n_function : int, optional
            K1 (all N by default).

        Returns
        -------
        array of the shape of ``f``
            In the units of ``f``.

        Examples
        --------
        >>> import numpy as np, eigengrad as eg
        >>> from eigengrad import shapes
        >>> v = shapes.icosphere(3)[0]
        >>> basis = eg.SpectralBasis.from_points(v, n_eigs=9)
        >>> float(np.abs(basis.reconstruct(v[:, 2]) - v[:, 2]).max()) < 0.01   # z is in the span
        True
        """
        alpha = self.coefficients(f, n_function)
        return self.eigenvectors[:, : alpha.shape[0]] @ alpha

    def fingerprint(self) -> str:
        """:func:`eigengrad.basis_file.points_hash` of the basis' points (16 hexadecimal digits).

        Examples
        --------
        >>> import eigengrad as eg
        >>> from eigengrad import shapes
        >>> basis = eg.SpectralBasis.from_points(shapes.icosphere(2)[0], n_eigs=4)
        >>> len(basis.fingerprint())
        16
        """
        return points_hash(self.points)

    # -- persistence --------------------------------------------------------------------
    def save(self, path) -> None:
        """Write the basis to ``path`` (a versioned ``.npz``, :mod:`eigengrad.basis_file`), atomically.

        Parameters
        ----------
        path : str or os.PathLike
            The file to write.

        Examples
        --------
        >>> import eigengrad as eg, tempfile, os
        >>> from eigengrad import shapes
        >>> basis = eg.SpectralBasis.from_points(shapes.icosphere(2)[0], n_eigs=4)
        >>> path = os.path.join(tempfile.mkdtemp(), "sphere.npz")
        >>> basis.save(path)
        >>> bool((eg.SpectralBasis.load(path).eigenvalues == basis.eigenvalues).all())
        True
        """
        write_basis(path, self.points, self.areas, self.eigenvalues, self.eigenvectors, self.faces,
                    self.h, self.kind, self.d0, self.residual)

    @classmethod
    def load(cls, path) -> "SpectralBasis":
        """Read a basis written by :meth:`save`; a foreign, truncated or newer file is a ValueError.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.

        Returns
        -------
        SpectralBasis
            Its neighbours and tangent frames are rebuilt when first needed.

        Raises
        ------
        ValueError
            For a missing, foreign, truncated, newer or inconsistent file.

        Examples
        --------
        >>> import numpy as np, eigengrad as eg, tempfile, os
        >>> from eigengrad import shapes
        >>> v, f = shapes.icosphere(2)
        >>> basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=4)
        >>> path = os.path.join(tempfile.mkdtemp(), "sphere.npz")
        >>> basis.save(path)
        >>> loaded = eg.SpectralBasis.load(path)
        >>> loaded.kind, bool(np.array_equal(loaded.faces, f)), loaded.fingerprint() == basis.fingerprint()
        ('mesh', True, True)
        """
        return cls(**read_basis(path))
