"""What every front end (command line, Blender, PyMeshLab, Open3D) needs around the numerical
steps: choosing the operator, caching a basis per geometry, naming a source function, and
turning a gradient field into drawable segments. Adapters call these instead of repeating them.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np

from . import validation
from .spectrum import SpectralBasis, points_hash

__all__ = [
    "LAPLACIANS",
    "build_basis",
    "BasisCache",
    "coordinate_source",
    "gradient_segments",
    "COORDINATE_NAMES",
]

LAPLACIANS = ("auto", "mesh", "points")
#: Names that select a coordinate as the source function (any case).
COORDINATE_NAMES = {"x": 0, "y": 1, "z": 2, "position_x": 0, "position_y": 1, "position_z": 2}


def _resolve_laplacian(laplacian: str, faces) -> str:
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
    as in the paper), the Voronoi-Laplace one for a point cloud."""
    kind = _resolve_laplacian(laplacian, faces)
    if kind == "mesh":
        return SpectralBasis.from_mesh(points, faces, n_eigs=n_eigs, h=h, progress=progress)
    return SpectralBasis.from_points(points, n_eigs=n_eigs, h=h, progress=progress)


def _geometry_key(points, faces, n_eigs, laplacian, h) -> str:
    p = np.ascontiguousarray(points, dtype=np.float64)
    h_key = "default" if h is None else hashlib.sha1(np.ascontiguousarray(h, dtype=np.float64).tobytes()).hexdigest()[:16]
    parts = [points_hash(p), str(p.shape), str(int(n_eigs)), _resolve_laplacian(laplacian, faces), h_key]
    if faces is not None and np.asarray(faces).size:
        parts.append(hashlib.sha1(np.ascontiguousarray(faces, dtype=np.int64).tobytes()).hexdigest()[:16])
    return "|".join(parts)


class BasisCache:
    """A small LRU cache of spectral bases keyed by the geometry (positions hash, faces, N,
    operator), so that changing the source or K1/K2 never repeats the eigensolve."""

    def __init__(self, max_entries: int = 4):
        if isinstance(max_entries, bool) or not isinstance(max_entries, (int, np.integer)) or max_entries < 1:
            raise ValueError(f"max_entries must be a positive integer, got {max_entries!r}")
        self.max_entries = int(max_entries)
        self._entries: OrderedDict[str, SpectralBasis] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def get(self, points, faces=None, n_eigs: int = 100, laplacian: str = "auto", h=None,
            progress=None) -> SpectralBasis:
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
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


def coordinate_source(points, name: str) -> np.ndarray | None:
    """The coordinate named ``x``/``y``/``z`` (or ``POSITION_X`` ...) as a function, else None."""
    axis = COORDINATE_NAMES.get(str(name).lower())
    if axis is None:
        return None
    return validation.check_points(points)[:, axis].copy()


def gradient_segments(points, gradient, scale: float | None = None):
    """One segment per point along its gradient, for drawing a field.

    Parameters
    ----------
    points : (n, 3); gradient : (n, 3).
    scale : length of the longest segment; default 1.5 times the mean point spacing, so the
        picture does not depend on the units of the function or of the coordinates.

    Returns
    -------
    starts, ends : (n, 3) each; magnitudes : (n,).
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
