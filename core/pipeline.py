"""What every front end (command line, Blender, PyMeshLab, Open3D) needs around the numerical
steps: choosing the operator, caching a basis per geometry, deciding whether a given basis is
for these points or for another pose of them, naming a source function, turning a gradient
field and a Jacobi set's polylines into drawable segments, and counting critical points by
kind. Adapters call these instead of repeating them.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from . import validation
from .gradient import pose_geometry_noise
from .schema import CRITICAL_KINDS, Kind
from .spectrum import SpectralBasis, points_hash

__all__ = [
    "LAPLACIANS",
    "resolve_laplacian",
    "build_basis",
    "BasisCache",
    "resolve_basis",
    "polyline_segments",
    "kind_counts",
    "critical_summary",
    "scale_summary",
    "coordinate_source",
    "gradient_segments",
    "COORDINATE_NAMES",
]

#: The operators :func:`build_basis` can use (``"auto"`` picks one from the geometry).
LAPLACIANS = ("auto", "mesh", "points")
#: Names that select a coordinate as the source function (any case).
COORDINATE_NAMES = {"x": 0, "y": 1, "z": 2, "position_x": 0, "position_y": 1, "position_z": 2}


def resolve_laplacian(laplacian: str, faces) -> str:
    """The operator to use: ``"mesh"`` or ``"points"`` (``"auto"``: mesh-Laplace when there are faces).

    Parameters
    ----------
    laplacian : str
        One of :data:`LAPLACIANS` (any case).
    faces : (m, 3) array_like of int or None
        The geometry's triangles, if any.

    Returns
    -------
    str
        ``"mesh"`` or ``"points"``.

    Raises
    ------
    ValueError
        For an unknown name, or ``"mesh"`` without triangles.

    Examples
    --------
    >>> resolve_laplacian("auto", [[0, 1, 2]]), resolve_laplacian("AUTO", None)
    ('mesh', 'points')
    >>> resolve_laplacian("mesh", None)
    Traceback (most recent call last):
        ...
    ValueError: laplacian='mesh' needs triangles, but the geometry has no faces
    """
    lap = str(laplacian).lower()
    if lap not in LAPLACIANS:
        raise ValueError(f"laplacian must be one of {LAPLACIANS}, got {laplacian!r}")
    has_faces = faces is not None and np.asarray(faces).size > 0
    if lap == "auto":
        return "mesh" if has_faces else "points"
    if lap == "mesh" and not has_faces:
        raise ValueError("laplacian='mesh' needs triangles, but the geometry has no faces")
    return lap


def build_basis(points, faces=None, n_eigs: int = 100, laplacian: str = "auto", h=None,
                progress=None) -> SpectralBasis:
    """A spectral basis for a geometry: the mesh-Laplace one when it has triangles (``"auto"``,
    as in the paper), the Voronoi-Laplace one for a point cloud.

    Parameters
    ----------
    points : (n, 3) array_like
        Positions (any units).
    faces : (m, 3) array_like of int or None, optional
        Triangles, or None for a point cloud.
    n_eigs : int, optional
        Number of eigenpairs N.
    laplacian : str, optional
        ``"auto"``, ``"mesh"`` or ``"points"`` (see :func:`resolve_laplacian`).
    h : float or None, optional
        Kernel width of the operator in the units of ``points``; None for its default.
    progress : None, callable or Progress, optional
        Where to report the stages (see :mod:`eigengrad.progress`).

    Returns
    -------
    SpectralBasis
        ``n_eigs`` eigenpairs on the ``n`` points.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> vertices, faces = shapes.icosphere(2)
    >>> basis = build_basis(vertices, faces, n_eigs=8)
    >>> basis.n_points == vertices.shape[0], basis.n_eigs, basis.faces is not None
    (True, 8, True)
    """
    kind = resolve_laplacian(laplacian, faces)
    if kind == "mesh":
        return SpectralBasis.from_mesh(points, faces, n_eigs=n_eigs, h=h, progress=progress)
    return SpectralBasis.from_points(points, n_eigs=n_eigs, h=h, progress=progress)


def _geometry_key(points, faces, n_eigs, laplacian, h) -> str:
    p = np.ascontiguousarray(points, dtype=np.float64)
    h_key = "default" if h is None else hashlib.sha1(np.ascontiguousarray(h, dtype=np.float64).tobytes()).hexdigest()[:16]
    parts = [points_hash(p), str(p.shape), str(int(n_eigs)), resolve_laplacian(laplacian, faces), h_key]
    if faces is not None and np.asarray(faces).size:
        parts.append(hashlib.sha1(np.ascontiguousarray(faces, dtype=np.int64).tobytes()).hexdigest()[:16])
    return "|".join(parts)


class BasisCache:
    """A small LRU cache of spectral bases keyed by the geometry (positions hash, faces, N,
    operator), so that changing the source or K1/K2 never repeats the eigensolve.

    Parameters
    ----------
    max_entries : int, optional
        Bases kept; the least recently used one is dropped beyond that.

    Attributes
    ----------
    hits, misses : int
        Lookups answered from the cache, and bases built.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> vertices, faces = shapes.icosphere(2)
    >>> cache = BasisCache(max_entries=2)
    >>> first = cache.get(vertices, faces, n_eigs=8)
    >>> cache.get(vertices, faces, n_eigs=8) is first, cache.hits, cache.misses, len(cache)
    (True, 1, 1, 1)
    """

    def __init__(self, max_entries: int = 4):
        if isinstance(max_entries, bool) or not isinstance(max_entries, (int, np.integer)) or max_entries < 1:
            raise ValueError(f"max_entries must be a positive integer, got {max_entries!r}")
        self.max_entries = int(max_entries)
        self._entries: OrderedDict[str, SpectralBasis] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, points, faces=None, n_eigs: int = 100, laplacian: str = "auto", h=None,
            progress=None) -> SpectralBasis:
        """The basis for this geometry, from the cache or built (arguments as in
        :func:`build_basis`)."""
        key = _geometry_key(points, faces, n_eigs, laplacian, h)
        if key in self._entries:
            self.hits += 1
            self._entries.move_to_end(key)
            return self._entries[key]
        self.misses += 1
        basis = build_basis(points, faces, n_eigs, laplacian, h, progress)
        self._entries[key] = basis
        while len(self._entries) > self.max_entries:
            self._entries.popitem(last=False)
        return basis

    def clear(self) -> None:
        """Drop every cached basis."""
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


def coordinate_source(points, name: str) -> np.ndarray | None:
    """The coordinate named ``x``/``y``/``z`` (or ``POSITION_X`` ...) as a function, else None.

    Parameters
    ----------
    points : (n, 3) array_like
        Positions.
    name : str
        A key of :data:`COORDINATE_NAMES` in any case, or any other name.

    Returns
    -------
    (n,) ndarray of float64 or None
        That coordinate of every point (a copy), or None when ``name`` is no coordinate.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.vstack([np.zeros(3), np.eye(3)])
    >>> coordinate_source(p, "POSITION_Z").tolist(), coordinate_source(p, "height") is None
    ([0.0, 0.0, 0.0, 1.0], True)
    """
    axis = COORDINATE_NAMES.get(str(name).lower())
    if axis is None:
        return None
    return validation.check_points(points)[:, axis].copy()


def gradient_segments(points, gradient, scale: float | None = None):
    """One segment per point along its gradient, for drawing a field.

    Parameters
    ----------
    points : (n, 3) array_like
        Positions.
    gradient : (n, 3) array_like
        The gradient at each point (any units).
    scale : float, optional
        Length of the longest segment, in the units of ``points``; default 1.5 times the mean
        point spacing, so the picture does not depend on the units of the function or of the
        coordinates.

    Returns
    -------
    starts : (n, 3) ndarray
        The points.
    ends : (n, 3) ndarray
        The segments' other ends.
    magnitudes : (n,) ndarray
        The gradient's length at each point.

    Examples
    --------
    >>> import numpy as np
    >>> p = np.vstack([np.zeros(3), np.eye(3)])
    >>> g = np.array([[1.0, 0, 0], [2, 0, 0], [0, 0, 0], [0, 4, 0]])
    >>> starts, ends, mag = gradient_segments(p, g, scale=0.5)
    >>> (ends - starts)[3].tolist(), mag.tolist()
    ([0.0, 0.5, 0.0], [1.0, 2.0, 0.0, 4.0])
    """
    p = validation.check_points(points)
    g = validation.check_vectors(gradient, p.shape, "gradient")
    mag = np.linalg.norm(g, axis=1)
    if scale is None:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(p).query(p, k=min(11, p.shape[0]))
        spacing = float(d[:, 1:].mean()) if p.shape[0] > 1 else 1.0
        scale = 1.5 * spacing
    scale = validation.check_positive(scale, "scale")
    peak = mag.max()
    factor = scale / peak if peak > 0 else 0.0
    return p, p + g * factor, mag


def resolve_basis(points, faces=None, basis=None, cache=None, n_eigs: int = 100,
                  laplacian: str = "auto", h=None, progress=None):
    """The basis to compute with, the pose to pass as ``points=``, and whether the cache had it.

    Parameters
    ----------
    points : (n, 3) array_like
        Positions of the geometry as it is now.
    faces : (m, 3) array_like of int or None, optional
        Triangles, or None.
    basis : SpectralBasis or None, optional
        A basis given by the caller, or None to take one from ``cache`` (built when missing).
        A given basis with other positions than ``points`` (the same count) is taken as
        another pose of the same shape: its spectrum is reused and ``points`` is returned as
        the pose.
    cache : BasisCache or None, optional
        Where to look bases up; None builds the basis without caching.
    n_eigs : int, optional
        As in :func:`build_basis`, for a basis built here.
    laplacian : str, optional
        As in :func:`build_basis`.
    h : float or None, optional
        As in :func:`build_basis`.
    progress : None, callable or Progress, optional
        As in :func:`build_basis`.

    Returns
    -------
    basis : SpectralBasis
        A basis with ``n_points == n``.
    pose : (n, 3) ndarray or None
        Positions to evaluate at, or None for the basis' own points.
    cached : bool
        Whether the basis was found in ``cache`` (False for a given basis or a new one).

    Raises
    ------
    ValueError
        For a basis or cache of the wrong type, or a basis on another number of points.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> vertices, faces = shapes.icosphere(2)
    >>> basis, pose, cached = resolve_basis(vertices, faces, n_eigs=10)
    >>> pose is None, cached
    (True, False)
    >>> resolve_basis(2 * vertices, faces, basis=basis)[1] is not None
    True
    """
    p = np.asarray(points, dtype=np.float64)
    if basis is None:
        if cache is None:
            return build_basis(p, faces, n_eigs, laplacian, h, progress), None, False
        if not isinstance(cache, BasisCache):
            raise ValueError(f"cache must be an eigengrad.pipeline.BasisCache or None, got {type(cache).__name__}")
        hits = cache.hits
        built = cache.get(p, faces, n_eigs, laplacian, h, progress)
        return built, None, cache.hits > hits
    if not isinstance(basis, SpectralBasis):
        raise ValueError(f"basis must be an eigengrad.SpectralBasis or None, got {type(basis).__name__}")
    if basis.n_points != p.shape[0]:
        raise ValueError(f"basis was built on {basis.n_points} points, but the geometry has {p.shape[0]}")
    if basis.points.shape == p.shape and np.array_equal(basis.points, p):
        return basis, None, False
    return basis, p, False


def polyline_segments(polylines, indices) -> np.ndarray:
    """The segments of a Jacobi set's polylines, as pairs of positions in ``indices``.

    Parameters
    ----------
    polylines : sequence of (L,) array_like of int
        Point-index arrays (a closed one repeats its first index).
    indices : (j,) array_like of int
        The set's points; the segments index into this array, so that the points
        ``positions[indices]`` and the segments together draw the set.

    Returns
    -------
    (e, 2) ndarray of int64
        One row per pair of consecutive points of a polyline.

    Raises
    ------
    ValueError
        When a polyline passes through a point that is not in ``indices``.

    Examples
    --------
    >>> polyline_segments([[5, 7, 9], [2, 3]], [2, 3, 5, 7, 9]).tolist()
    [[2, 3], [3, 4], [0, 1]]
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    size = int(idx.max()) + 1 if idx.size else 0
    pieces = [np.asarray(line, dtype=np.int64).reshape(-1) for line in polylines]
    size = max([size] + [int(line.max()) + 1 for line in pieces if line.size])
    position = np.full(size, -1, dtype=np.int64)
    position[idx] = np.arange(idx.size)
    segments = [np.column_stack([position[line[:-1]], position[line[1:]]]) for line in pieces if line.size > 1]
    lines = np.vstack(segments) if segments else np.zeros((0, 2), dtype=np.int64)
    if lines.size and lines.min() < 0:
        raise ValueError("the Jacobi set's polylines pass through points outside its indices")
    return lines


def kind_counts(codes, multiplicity=None) -> dict:
    """How many critical points of each kind, with and without multiplicity.

    Parameters
    ----------
    codes : (c,) array_like of int
        :class:`~eigengrad.schema.Kind` codes of the critical points.
    multiplicity : (c,) array_like of int or None, optional
        Multiplicities (a monkey saddle counts 2), or None for all 1.

    Returns
    -------
    dict
        For each kind in :data:`~eigengrad.schema.CRITICAL_KINDS`, ``counts[kind]`` the points
        and ``weighted[kind]`` the sum of their multiplicities, and ``index_sum``
        ``= minima - saddles + maxima`` counted with multiplicity (the Euler characteristic
        of a closed surface when the set is right).

    Raises
    ------
    ValueError
        When ``multiplicity`` does not have the shape of ``codes``.

    Examples
    --------
    >>> c = kind_counts([1, 2, 2, 3], [1, 1, 2, 1])
    >>> c["counts"][Kind.SADDLE], c["weighted"][Kind.SADDLE], c["index_sum"]
    (2, 3, -1)
    """
    c = np.asarray(codes, dtype=np.int64).reshape(-1)
    m = np.ones(c.shape[0], dtype=np.int64) if multiplicity is None else np.asarray(multiplicity, dtype=np.int64)
    if m.shape != c.shape:
        raise ValueError(f"multiplicity must have the codes' shape {c.shape}, got {m.shape}")
    counts = {kind: int(np.count_nonzero(c == kind)) for kind in CRITICAL_KINDS}
    weighted = {kind: int(m[c == kind].sum()) for kind in CRITICAL_KINDS}
    index_sum = weighted[Kind.MINIMUM] - weighted[Kind.SADDLE] + weighted[Kind.MAXIMUM]
    return {"counts": counts, "weighted": weighted, "index_sum": int(index_sum)}


def critical_summary(codes, multiplicity=None, surface_euler=None) -> str:
    """The summary of a set of critical points that every command prints.

    Says what is counted (points per kind, saddles also with their multiplicity where a
    degenerate one is present), what is summed, and, for a mesh, its own ``V - E + F``.

    Parameters
    ----------
    codes : (c,) array_like of int
        :class:`~eigengrad.schema.Kind` codes of the critical points.
    multiplicity : (c,) array_like of int or None, optional
        As in :func:`kind_counts`.
    surface_euler : int or None, optional
        The mesh's ``V - E + F``, or None for a point cloud.

    Returns
    -------
    str
        One line.

    Examples
    --------
    >>> critical_summary([1, 2, 2, 3], [1, 1, 2, 1], surface_euler=0)
    '4 critical points (1 minimum, 2 saddles (3 with multiplicity), 1 maximum); index sum minima - saddles + maxima = -1; mesh V - E + F = 0'
    """
    c = kind_counts(codes, multiplicity)
    parts = []
    for kind in CRITICAL_KINDS:
        count = c["counts"][kind]
        text = f"{count} {kind.label if count == 1 else kind.plural}"
        if c["weighted"][kind] != count:
            text += f" ({c['weighted'][kind]} with multiplicity)"
        parts.append(text)
    total = sum(c["counts"].values())
    text = (f"{total} critical point{'' if total == 1 else 's'} ({', '.join(parts)}); "
            f"index sum minima - saddles + maxima = {c['index_sum']}")
    if surface_euler is not None:
        text += f"; mesh V - E + F = {int(surface_euler)}"
    return text


def scale_summary(basis, scale=None, n_function=None, points=None) -> str:
    """What the analysis inferred, in one line for a front end's summary.

    The function's part is the adaptive default's :meth:`ScaleEstimate.summary` (its noise, K1
    and the kept share of the residual) or the K1 that was given; the geometry's part is the
    noise found in the positions of a point cloud (:func:`eigengrad.estimate_geometry_noise`,
    which the default takes out of them), while a mesh's vertices are used as given.

    Parameters
    ----------
    basis : SpectralBasis
        The basis used.
    scale : ScaleEstimate or None, optional
        The adaptive default's estimate, or None when K1 was given.
    n_function : int or None, optional
        The K1 given (None: all N).
    points : (n, 3) array_like or None, optional
        The deformed pose analysed, if not the basis' own.

    Returns
    -------
    str
        The function's part and the geometry's part, joined by ``"; "``.

    Examples
    --------
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(1000, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> scale_summary(basis, n_function=10).split(";")[0]
    'K1 = 10 of 20 (given)'
    """
    if scale is not None:
        function_part = scale.summary()
    else:
        k1 = basis.n_eigs if n_function is None else int(n_function)
        function_part = f"K1 = {k1} of {basis.n_eigs} (given)"
    if basis.faces is not None:
        return f"{function_part}; mesh vertices used as given"
    return f"{function_part}; {pose_geometry_noise(basis, points)}"
