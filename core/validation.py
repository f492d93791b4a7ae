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
    """Return ``points`` as a C-contiguous ``(n, 3)`` float64 array, or raise ``ValueError``."""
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
    """Raise if a point coincides with another (``nn_dist`` is each point's nearest-neighbour distance)."""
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
    drops them itself, e.g. :func:`eigengrad.cleaning.prepare_input`)."""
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
    """Return ``f`` as an ``(n, m)`` float64 array and whether the input was one function ``(n,)``."""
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
    """Return per-point vectors as a float64 array of the points' ``shape``, finite everywhere."""
    a = _real_array(vectors, name)
    if a.shape != tuple(shape):
        raise ValueError(f"{name} must have the points' shape {tuple(shape)}, got {_describe(a)}")
    _reject_non_finite_rows(a, name)
    return a


def check_k(k, n: int, name: str = "k") -> int:
    """A neighbour count: an integer with 1 <= k < n."""
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {k!r}")
    k = int(k)
    if k < 1:
        raise ValueError(f"{name} must be at least 1, got {k}")
    if k >= n:
        raise ValueError(f"{name}={k} neighbours need more than {k} points, got {n}")
    return k


def check_positive(value, name: str):
    """A finite positive number (scalar), or raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return v


def check_counts(n_function, n_embed, n_eigs: int) -> tuple[int, int]:
    """Resolve K1 (``n_function``) and K2 (``n_embed``): 1 <= K1 <= K2 <= n_eigs."""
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
