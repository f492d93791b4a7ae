"""The file format of a :class:`eigengrad.SpectralBasis`: a versioned ``.npz`` with a header,
the arrays, and a fingerprint of the points, read back only when every field is consistent.
"""

from __future__ import annotations

import hashlib
import os
import zipfile

import numpy as np

from . import validation
from .fileio import atomic_output

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "points_hash", "write_basis", "read_basis"]

FORMAT_NAME = "eigengrad.SpectralBasis"
FORMAT_VERSION = 1
_NEEDED = {"points", "areas", "eigenvalues", "eigenvectors", "faces", "h", "kind", "d0", "fingerprint"}


def points_hash(points: np.ndarray) -> str:
    """A short fingerprint of a point set, to check that a basis belongs to some geometry.

    Parameters
    ----------
    points : (n, 3) array
        Positions; any float dtype is hashed as float64.

    Returns
    -------
    str
        16 hexadecimal digits; equal for equal float64 arrays.

    Examples
    --------
    >>> import numpy as np
    >>> points_hash(np.zeros((2, 3))) == points_hash(np.zeros((2, 3), np.float32))
    True
    """
    return hashlib.sha1(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest()[:16]


def write_basis(path, points, areas, eigenvalues, eigenvectors, faces, h, kind, d0, residual) -> None:
    """Write a basis' arrays to ``path`` atomically (a failed write leaves any old file as it was).

    Parameters
    ----------
    path : str or os.PathLike
        The file to write (``.npz``).
    points : (n, 3) array
        Positions the basis was built on.
    areas : (n,) array
        Area weights, length^2.
    eigenvalues : (N,) array
        Ascending, 1 / length^2.
    eigenvectors : (n, N) array
        D-orthonormal.
    faces : (m, 3) int array or None
        Triangles of a mesh basis.
    h : float or (n,) array
        Kernel width, length^2.
    kind : {"points", "mesh"}
        The operator.
    d0 : float
        Mean spacing of the points, length.
    residual : float
        Relative residual of the eigenpairs.

    Examples
    --------
    Usually called by :meth:`eigengrad.SpectralBasis.save`:

    >>> import os, tempfile
    >>> import numpy as np
    >>> path = os.path.join(tempfile.mkdtemp(), "basis.npz")
    >>> p = np.random.default_rng(0).normal(size=(5, 3))
    >>> write_basis(path, p, np.ones(5), np.arange(3.0), np.eye(5)[:, :3], None, 0.1, "points", 1.0, 0.0)
    >>> os.path.exists(path), sorted(read_basis(path))[:3]
    (True, ['areas', 'd0', 'eigenvalues'])
    """
    with atomic_output(os.fspath(path)) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh, format=np.array(FORMAT_NAME), version=np.array(FORMAT_VERSION),
                points=points, areas=areas, eigenvalues=eigenvalues, eigenvectors=eigenvectors,
                faces=faces if faces is not None else np.zeros((0, 3), np.int64),
                h=np.asarray(h, dtype=np.float64), kind=np.array(kind),
                d0=np.array(d0), residual=np.array(residual), fingerprint=np.array(points_hash(points)))


def read_basis(path) -> dict:
    """The fields of a basis file written by :func:`write_basis`, checked for consistency.

    Parameters
    ----------
    path : str or os.PathLike
        A file written by :func:`write_basis`.

    Returns
    -------
    dict
        ``points, areas, eigenvalues, eigenvectors, faces, h, kind, d0, residual``: the
        keyword arguments of :class:`eigengrad.SpectralBasis`.

    Raises
    ------
    ValueError
        For a missing, foreign, truncated, newer or inconsistent file, naming what is wrong.

    Examples
    --------
    Usually called by :meth:`eigengrad.SpectralBasis.load`:

    >>> import os, tempfile
    >>> import numpy as np
    >>> path = os.path.join(tempfile.mkdtemp(), "basis.npz")
    >>> p = np.random.default_rng(0).normal(size=(5, 3))
    >>> write_basis(path, p, np.ones(5), np.arange(3.0), np.eye(5)[:, :3], None, 0.1, "points", 1.0, 0.0)
    >>> fields = read_basis(path)
    >>> bool(np.array_equal(fields["points"], p)), fields["faces"] is None, fields["kind"]
    (True, True, 'points')
    >>> try:
    ...     read_basis(os.path.join(tempfile.mkdtemp(), "missing.npz"))
    ... except ValueError:
    ...     print("refused")
    refused
    """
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
    missing = _NEEDED - set(data)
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
    return dict(points=pts, areas=areas, eigenvalues=vals, eigenvectors=vecs, faces=faces,
                h=float(h) if h.ndim == 0 else h, kind=kind, d0=float(data["d0"]), residual=residual)
