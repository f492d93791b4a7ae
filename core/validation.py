"""Input checks shared by every public function.

Each check raises ``ValueError`` with a message that names the problem and echoes what was
received, so that a script, the command line and the add-ons can show it as it is.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "check_points",
    "check_faces",
    "check_function",
    "check_vectors",
    "check_k",
    "check_positive",
    "check_choice",
    "check_distinct",
    "check_counts",
]


def _describe(a) -> str:
    arr = np.asarray(a)
    return f"array of shape {arr.shape} and dtype {arr.dtype}"


def _reject_complex(a, name: str) -> None:
    try:
        is_complex = np.iscomplexobj(a)
    except (TypeError, ValueError):  # ragged input: the conversion below says so
        return
    if is_complex:
        raise ValueError(f"{name} must be real numbers, got complex values ({_describe(a)})")


def _real_array(a, name: str) -> np.ndarray:
    """``a`` as a float64 array; complex or non-numeric input is a ValueError."""
    _reject_complex(a, name)
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers, got {type(a).__name__}: {exc}") from None


def _reject_non_finite_rows(a: np.ndarray, name: str) -> None:
    """Raise if a row (a point) of the 2-D array ``a`` holds NaN or Inf, naming the first rows."""
    rows = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if rows.size:
        raise ValueError(f"{name} contains NaN or Inf at {rows.size} points (first: {rows[:5].tolist()})")


def check_points(points, name: str = "points", min_points: int = 4) -> np.ndarray:
    """Return ``points`` as a C-contiguous ``(n, 3)`` float64 array, or raise ``ValueError``.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Point coordinates, in any unit.
    name : str, optional
        The argument's name, used in error messages.
    min_points : int, optional
        The fewest points accepted.

    Returns
    -------
    ndarray, shape (n, 3)
        The points as C-contiguous float64.

    Raises
    ------
    ValueError
        If the shape is not ``(n, 3)``, a coordinate is complex, NaN or Inf, there are fewer than
        ``min_points`` points, or the points coincide or are collinear.

    Examples
    --------
    >>> from eigengrad import shapes, validation
    >>> validation.check_points(shapes.icosphere(1)[0]).shape
    (42, 3)
    >>> try:
    ...     validation.check_points([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]])
    ... except ValueError as exc:
    ...     print(exc)
    points: the 4 points are collinear; a surface needs two dimensions
    """
    _reject_complex(points, name)
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (n, 3) array of numbers, got {type(points).__name__}: {exc}") from None
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {_describe(p)}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        idx = np.flatnonzero(bad)
        raise ValueError(f"{name} contain NaN or Inf at {idx.size} rows (first: {idx[:5].tolist()})")
    if p.shape[0] < min_points:
        raise ValueError(f"{name}: need at least {min_points} points, got {p.shape[0]}")
    extent = np.ptp(p, axis=0)
    if not np.any(extent > 0):
        raise ValueError(f"{name}: all {p.shape[0]} points coincide")
    # A surface needs two independent directions; collinear input has a rank-1 spread.
    centred = p - p.mean(axis=0)
    sv = np.linalg.svd(centred[:: max(1, p.shape[0] // 20000)], compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise ValueError(f"{name}: the {p.shape[0]} points are collinear; a surface needs two dimensions")
    return np.ascontiguousarray(p)


def check_distinct(points: np.ndarray, nn_dist: np.ndarray, name: str = "points") -> None:
    """Raise if a point coincides with another.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Checked point coordinates.
    nn_dist : ndarray, shape (n,)
        Each point's distance to its nearest other point, in the points' units.
    name : str, optional
        The argument's name, used in the error message.

    Raises
    ------
    ValueError
        If a nearest-neighbour distance is at most ``1e-12`` times the points' extent.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import validation
    >>> p = np.eye(3)
    >>> validation.check_distinct(p, np.array([1.4, 1.4, 1.4]))  # no error
    >>> try:
    ...     validation.check_distinct(p, np.array([0.0, 1.4, 1.4]))
    ... except ValueError as exc:
    ...     print(str(exc).split(";")[0])
    points contain 1 duplicated points (first rows: [0])
    """
    scale = float(np.ptp(points, axis=0).max())
    dup = nn_dist <= 1e-12 * scale
    if dup.any():
        idx = np.flatnonzero(dup)
        raise ValueError(
            f"{name} contain {idx.size} duplicated points (first rows: {idx[:6].tolist()}); "
            "merge duplicates before building a point-cloud operator"
        )


def check_faces(faces, n_vertices: int, name: str = "faces", allow_degenerate: bool = False) -> np.ndarray:
    """Return ``faces`` as an ``(m, 3)`` int64 array of valid vertex indices, or raise.

    Triangles with a repeated vertex are refused unless ``allow_degenerate`` (for code that
    drops them itself, e.g. :func:`eigengrad.cleaning.prepare_input`).

    Parameters
    ----------
    faces : array_like, shape (m, 3)
        Triangles as vertex indices; whole-valued floats are accepted.
    n_vertices : int
        The number of vertices the indices refer to.
    name : str, optional
        The argument's name, used in error messages.
    allow_degenerate : bool, optional
        Accept triangles with a repeated vertex.

    Returns
    -------
    ndarray, shape (m, 3)
        The triangles as C-contiguous int64.

    Raises
    ------
    ValueError
        If the shape is wrong, there are no triangles, an index is not an integer or lies
        outside ``[0, n_vertices)``, or a triangle repeats a vertex (unless allowed).

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_faces([[0, 1, 2], [0, 2, 3.0]], 4).dtype
    dtype('int64')
    >>> try:
    ...     validation.check_faces([[0, 1, 4]], 4)
    ... except ValueError as exc:
    ...     print(exc)
    faces index vertices out of range [0, 4): min 0, max 4
    """
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"{name} must have shape (m, 3) (triangles), got {_describe(f)}")
    if f.shape[0] == 0:
        raise ValueError(f"{name}: got no triangles")
    if not np.issubdtype(f.dtype, np.integer):
        if np.issubdtype(f.dtype, np.floating) and np.all(np.isfinite(f)) and np.all(f == np.round(f)):
            f = f.astype(np.int64)
        else:
            raise ValueError(f"{name} must hold integer vertex indices, got {_describe(f)}")
    f = f.astype(np.int64, copy=False)
    if f.min() < 0 or f.max() >= n_vertices:
        raise ValueError(
            f"{name} index vertices out of range [0, {n_vertices}): min {int(f.min())}, max {int(f.max())}"
        )
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    if degenerate.any() and not allow_degenerate:
        idx = np.flatnonzero(degenerate)
        raise ValueError(f"{name} contain {idx.size} triangles with a repeated vertex (first: {idx[:5].tolist()})")
    return np.ascontiguousarray(f)


def check_function(f, n: int, name: str = "f") -> tuple[np.ndarray, bool]:
    """Return ``f`` as an ``(n, m)`` float64 array and whether the input was one function ``(n,)``.

    Parameters
    ----------
    f : array_like, shape (n,) or (n, m)
        One function or ``m`` functions sampled at the ``n`` points.
    n : int
        The number of points.
    name : str, optional
        The argument's name, used in error messages.

    Returns
    -------
    values : ndarray, shape (n, m)
        The functions as C-contiguous float64 columns (``m = 1`` for one function).
    single : bool
        True when ``f`` had shape ``(n,)``.

    Raises
    ------
    ValueError
        If the shape does not match ``n`` points, there are no functions, or a value is
        complex, NaN or Inf.

    Examples
    --------
    >>> from eigengrad import validation
    >>> values, single = validation.check_function([1.0, 2.0, 3.0], 3)
    >>> values.shape, single
    ((3, 1), True)
    """
    a = _real_array(f, name)
    single = a.ndim == 1
    if a.ndim not in (1, 2) or a.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},) or ({n}, m) to match the {n} points, got {_describe(a)}")
    if single:
        a = a[:, None]
    if a.shape[1] == 0:
        raise ValueError(f"{name}: got zero functions, shape {a.shape}")
    _reject_non_finite_rows(a, name)
    return np.ascontiguousarray(a), single


def check_vectors(vectors, shape: tuple, name: str = "vectors") -> np.ndarray:
    """Return per-point vectors as a float64 array of the points' ``shape``, finite everywhere.

    Parameters
    ----------
    vectors : array_like, shape (n, 3)
        One vector per point.
    shape : tuple of int
        The shape required, usually the points' ``(n, 3)``.
    name : str, optional
        The argument's name, used in error messages.

    Returns
    -------
    ndarray, shape ``shape``
        The vectors as float64.

    Raises
    ------
    ValueError
        If the shape differs or a vector holds complex, NaN or Inf values.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_vectors([[1, 0, 0], [0, 1, 0]], (2, 3)).dtype
    dtype('float64')
    """
    a = _real_array(vectors, name)
    if a.shape != tuple(shape):
        raise ValueError(f"{name} must have the points' shape {tuple(shape)}, got {_describe(a)}")
    _reject_non_finite_rows(a, name)
    return a


def check_k(k, n: int, name: str = "k") -> int:
    """Check a neighbour count: an integer with ``1 <= k < n``.

    Parameters
    ----------
    k : int
        The neighbour count.
    n : int
        The number of points.
    name : str, optional
        The argument's name, used in error messages.

    Returns
    -------
    int
        ``k`` as a Python int.

    Raises
    ------
    ValueError
        If ``k`` is not an integer (booleans included) or lies outside ``[1, n)``.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_k(10, 100)
    10
    >>> try:
    ...     validation.check_k(5, 5)
    ... except ValueError as exc:
    ...     print(exc)
    k=5 neighbours need more than 5 points, got 5
    """
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {k!r}")
    k = int(k)
    if k < 1:
        raise ValueError(f"{name} must be at least 1, got {k}")
    if k >= n:
        raise ValueError(f"{name}={k} neighbours need more than {k} points, got {n}")
    return k


def check_count(value, name: str) -> int:
    """Check a non-negative integer (a number of steps or iterations), or raise.

    Parameters
    ----------
    value : int
        The count; a bool is refused.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    int
        ``value`` as an int.

    Raises
    ------
    ValueError
        If ``value`` is not an integer or is negative.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_count(3, "steps")
    3
    >>> try:
    ...     validation.check_count(-1, "steps")
    ... except ValueError as exc:
    ...     print(exc)
    steps must be a non-negative integer, got -1
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
    return int(value)


def check_choice(value, choices: tuple, name: str):
    """Check that ``value`` is one of ``choices``, or raise.

    Parameters
    ----------
    value : object
        The argument.
    choices : tuple of str
        The accepted names.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    object
        ``value``.

    Raises
    ------
    ValueError
        If ``value`` is not among ``choices``.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_choice("areas", ("moments", "areas"), "quadrature")
    'areas'
    >>> try:
    ...     validation.check_choice("gauss", ("moments", "areas"), "quadrature")
    ... except ValueError as exc:
    ...     print(exc)
    quadrature must be one of ('moments', 'areas'), got 'gauss'
    """
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_positive(value, name: str):
    """Check a finite positive number (scalar), or raise.

    Parameters
    ----------
    value : float
        The number.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    float
        ``value`` as a float.

    Raises
    ------
    ValueError
        If ``value`` is not a number, not finite, or not above zero.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_positive("0.5", "h")
    0.5
    >>> try:
    ...     validation.check_positive(0, "h")
    ... except ValueError as exc:
    ...     print(exc)
    h must be a finite positive number, got 0
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return v


def check_counts(n_function, n_embed, n_eigs: int) -> tuple[int, int]:
    """Resolve K1 (``n_function``) and K2 (``n_embed``): ``1 <= K1 <= K2 <= n_eigs``.

    Parameters
    ----------
    n_function : int or None
        K1, the eigenfunctions that represent the function; None means K2.
    n_embed : int or None
        K2, the eigenfunctions of the embedding (at least 2); None means ``n_eigs``.
    n_eigs : int
        The eigenpairs in the basis.

    Returns
    -------
    k1 : int
        The resolved K1.
    k2 : int
        The resolved K2.

    Raises
    ------
    ValueError
        If a count is not an integer or None, or the counts break ``1 <= K1 <= K2 <= n_eigs``
        with ``K2 >= 2``.

    Examples
    --------
    >>> from eigengrad import validation
    >>> validation.check_counts(None, None, 20)
    (20, 20)
    >>> validation.check_counts(5, 10, 20)
    (5, 10)
    """
    def as_count(v, name, default):
        if v is None:
            return default
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{name} must be an integer or None, got {v!r}")
        return int(v)

    k2 = as_count(n_embed, "n_embed", n_eigs)
    k1 = as_count(n_function, "n_function", k2)
    if not 2 <= k2 <= n_eigs:
        raise ValueError(f"n_embed must be between 2 and the basis' {n_eigs} eigenpairs, got {k2}")
    if not 1 <= k1 <= k2:
        raise ValueError(f"n_function must be between 1 and n_embed={k2}, got {k1}")
    return k1, k2
