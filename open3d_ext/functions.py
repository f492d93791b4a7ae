"""eigengrad on Open3D geometries: gradients, critical points, Jacobi sets, and things to draw.

Every function takes a legacy or tensor Open3D ``PointCloud`` / ``TriangleMesh``, reads it into
arrays, calls the core and returns the core's results; the drawable geometry it builds is
legacy Open3D geometry (``PointCloud``, ``LineSet``) that ``open3d.visualization.draw_geometries``
and ``draw`` both show. Everything is computed before anything is written to the input, so an
error leaves it as it was.
"""

from __future__ import annotations

import numpy as np

import eigengrad as eg
from eigengrad import pipeline, schema
from eigengrad.gradient import gradient_and_scale
from eigengrad.spectrum import SpectralBasis

from .convert import Host, open3d, read_geometry, read_values, to_tensor

__all__ = [
    "spectral_basis",
    "clear_cache",
    "eigen_gradient",
    "stored_gradient",
    "gradient_lineset",
    "critical_points",
    "jacobi_set",
    "magnitude_colors",
    "GRADIENT_ATTRIBUTE",
    "MAGNITUDE_ATTRIBUTE",
    "KIND_COLORS",
    "JACOBI_COLOR",
]

#: Tensor point attribute holding the ``(n, 3)`` gradient (Open3D writes it to PLY as
#: ``eigengrad_gradient_0/1/2``; the command writes ``eigengrad_gradient_x/y/z``).
GRADIENT_ATTRIBUTE = schema.GRADIENT
#: Tensor point attribute holding the ``(n, 1)`` gradient magnitude.
MAGNITUDE_ATTRIBUTE = schema.MAGNITUDE
#: RGB of each kind of critical point (by its name), the colours of eigengrad's own pictures.
KIND_COLORS = {kind.label: rgb for kind, rgb in schema.KIND_COLOURS.items()}
#: RGB of the Jacobi set's points and lines.
JACOBI_COLOR = schema.JACOBI_COLOUR

# Samples of matplotlib's viridis at 0, 1/4, 1/2, 3/4, 1: the default ramp needs no matplotlib.
_RAMP = np.array([
    [0.267, 0.005, 0.329],
    [0.229, 0.322, 0.546],
    [0.128, 0.567, 0.551],
    [0.369, 0.789, 0.383],
    [0.993, 0.906, 0.144],
])

_CACHE = pipeline.BasisCache()


# -- the spectral basis ----------------------------------------------------------------------

def spectral_basis(geometry, n_eigs: int = 100, laplacian: str = "auto", h=None,
                   progress=None) -> SpectralBasis:
    """The spectral basis of a geometry, to pass as ``basis=`` to the other functions.

    Meshes (geometry with triangles) get the mesh-Laplace basis, point clouds the
    Voronoi-Laplace one (``laplacian="auto"``). Bases are kept in a small cache keyed by the
    positions, triangles, ``n_eigs``, operator and ``h``, so asking again is free.

    Parameters
    ----------
    geometry : legacy or tensor Open3D ``PointCloud`` / ``TriangleMesh`` with n points.
    n_eigs : number of eigenpairs N, 2 <= N < n.
    laplacian : ``"auto"``, ``"mesh"`` or ``"points"``.
    h : kernel width (default: the core's choice from the point spacing).
    progress : a callable ``progress(stage, done, total)`` (e.g. ``eigengrad.progress.tqdm_progress()``).

    Returns
    -------
    eigengrad.SpectralBasis with ``n_points == n``.
    """
    host = read_geometry(geometry)
    return _CACHE.get(host.points, host.faces, n_eigs, laplacian, h, progress)


def clear_cache() -> None:
    """Forget the bases cached by :func:`spectral_basis`."""
    _CACHE.clear()


def _resolve_basis(host: Host, basis, n_eigs, laplacian, h, progress):
    """The basis to use and the pose to pass as ``points=`` (None for the basis' own points)."""
    used, pose, _ = pipeline.resolve_basis(host.points, host.faces, basis, _CACHE, n_eigs, laplacian,
                                           h, progress)
    return used, pose


# -- gradients -------------------------------------------------------------------------------

def eigen_gradient(geometry, values, n_eigs: int = 100, n_function=None, n_embed=None, k: int | None = None,
                   t=None, method: str = "chain", basis=None, laplacian: str = "auto", h=None,
                   progress=None, store: bool = True, return_scale: bool = False):
    """Eigen-gradient of a function on an Open3D geometry.

    Parameters
    ----------
    geometry : legacy or tensor Open3D ``PointCloud`` / ``TriangleMesh`` with n points.
    values : (n,) array or Open3D tensor; on tensor geometry also the name of a point attribute
        of shape (n,) or (n, 1); ``"x"``, ``"y"``, ``"z"`` name a coordinate.
    n_eigs : eigenpairs of the basis built when ``basis`` is None.
    n_function, n_embed : K1 and K2 of :func:`eigengrad.eigen_gradient`.
    k, t, method : as in :func:`eigengrad.eigen_gradient`.
    basis : a basis from :func:`spectral_basis` to reuse; if the geometry's positions differ
        from the basis' (same count), they are taken as a deformed pose of the same shape.
    laplacian, h, progress : as in :func:`spectral_basis`.
    store : on tensor geometry, write the gradient to the point (or vertex) attributes
        ``eigengrad_gradient`` (n, 3) and ``eigengrad_magnitude`` (n, 1), on the geometry's
        device and in its positions' float dtype.
    return_scale : also return one line saying what the default inferred (the function's noise
        and K1, the noise in the positions; :func:`eigengrad.pipeline.scale_summary`).

    Returns
    -------
    (n, 3) float64 numpy gradient, tangent to the surface; with ``return_scale``, the pair
    ``(gradient, summary)``.
    """
    host = read_geometry(geometry)
    f = read_values(host, values)
    used, pose = _resolve_basis(host, basis, n_eigs, laplacian, h, progress)
    grad, scale = gradient_and_scale(used, f, n_function=n_function, n_embed=n_embed, t=t, k=k, points=pose,
                                     method=method)
    if store and host.is_tensor:
        gradient_tensor = to_tensor(host, grad)
        magnitude_tensor = to_tensor(host, np.linalg.norm(grad, axis=1)[:, None])
        host.attributes[GRADIENT_ATTRIBUTE] = gradient_tensor
        host.attributes[MAGNITUDE_ATTRIBUTE] = magnitude_tensor
    if return_scale:
        return grad, pipeline.scale_summary(used, scale, n_function, pose)
    return grad


def stored_gradient(geometry) -> np.ndarray:
    """The gradient that :func:`eigen_gradient` stored on a tensor geometry: (n, 3) float64.

    Reads ``eigengrad_gradient`` or, from a PLY file, its three columns: those the command and
    the other front ends write (``eigengrad_gradient_x``, ``_y``, ``_z``) or those Open3D
    writes for an ``(n, 3)`` attribute (``eigengrad_gradient_0``, ``_1``, ``_2``).
    """
    host = read_geometry(geometry)
    if not host.is_tensor:
        raise ValueError(f"only tensor geometry stores a gradient, got {type(geometry).__name__}")
    attrs = host.attributes
    if GRADIENT_ATTRIBUTE in attrs:
        grad = attrs[GRADIENT_ATTRIBUTE].cpu().numpy()
    else:
        choices = (list(schema.GRADIENT_PROPERTIES), [f"{GRADIENT_ATTRIBUTE}_{i}" for i in range(3)])
        columns = next((names for names in choices if all(c in attrs for c in names)), None)
        if columns is None:
            raise ValueError(f"the geometry has no {GRADIENT_ATTRIBUTE!r} attribute (nor its columns "
                             f"{choices[0]} or {choices[1]}); its attributes: "
                             f"{sorted(a for a in attrs if a != 'positions')}")
        grad = np.column_stack([attrs[c].cpu().numpy().reshape(-1) for c in columns])
    grad = np.asarray(grad, dtype=np.float64)
    if grad.shape != (host.n_points, 3):
        raise ValueError(f"the stored gradient has shape {grad.shape}, expected ({host.n_points}, 3)")
    return grad


# -- drawing ---------------------------------------------------------------------------------

def magnitude_colors(magnitudes, colors="magnitude") -> np.ndarray:
    """RGB in [0, 1] for each magnitude, scaled so that the largest gets the top of the ramp.

    Parameters
    ----------
    magnitudes : (n,) non-negative.
    colors : ``"magnitude"`` (a built-in viridis-like ramp), the name of a matplotlib colormap,
        one RGB triple for all, or an (n, 3) array of RGB.

    Returns
    -------
    (n, 3) float64.
    """
    mag = np.asarray(magnitudes, dtype=np.float64).reshape(-1)
    n = mag.shape[0]
    if isinstance(colors, str):
        peak = mag.max() if n else 0.0
        level = mag / peak if peak > 0 else np.zeros(n)
        if colors == "magnitude":
            stops = np.linspace(0.0, 1.0, _RAMP.shape[0])
            return np.column_stack([np.interp(level, stops, _RAMP[:, c]) for c in range(3)])
        try:
            import matplotlib
        except ImportError as exc:
            raise ImportError(f"colors={colors!r} names a matplotlib colormap, but matplotlib is not "
                              "installed (pip install matplotlib); colors='magnitude' needs nothing") from exc
        try:
            cmap = matplotlib.colormaps[colors]
        except KeyError:
            raise ValueError(f"colors: unknown colormap {colors!r}; use 'magnitude' or a matplotlib "
                             "colormap name such as 'viridis'") from None
        return np.asarray(cmap(level))[:, :3].astype(np.float64)
    try:
        rgb = np.asarray(colors, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"colors must be a colormap name, an RGB triple or an (n, 3) array, got "
                         f"{type(colors).__name__}") from None
    if rgb.shape == (3,):
        rgb = np.tile(rgb, (n, 1))
    if rgb.shape != (n, 3):
        raise ValueError(f"colors must be an RGB triple or one per segment, shape ({n}, 3), got shape {rgb.shape}")
    if not (np.isfinite(rgb).all() and rgb.min() >= 0.0 and rgb.max() <= 1.0):
        raise ValueError(f"colors must be RGB values in [0, 1], got values in [{np.nanmin(rgb)}, {np.nanmax(rgb)}]")
    return rgb


def _line_set(points: np.ndarray, lines: np.ndarray, colors: np.ndarray):
    o3d = open3d()
    lineset = o3d.geometry.LineSet()
    lineset.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64))
    lineset.lines = o3d.utility.Vector2iVector(np.ascontiguousarray(lines, dtype=np.int32).reshape(-1, 2))
    lineset.colors = o3d.utility.Vector3dVector(np.ascontiguousarray(colors, dtype=np.float64).reshape(-1, 3))
    return lineset


def _point_cloud(points: np.ndarray, colors: np.ndarray):
    o3d = open3d()
    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3))
    cloud.colors = o3d.utility.Vector3dVector(np.ascontiguousarray(colors, dtype=np.float64).reshape(-1, 3))
    return cloud


def gradient_lineset(geometry, gradient=None, scale=None, colors="magnitude"):
    """A LineSet with one segment per point along its gradient, coloured by magnitude.

    Parameters
    ----------
    geometry : the Open3D geometry (n points) the gradient lives on.
    gradient : (n, 3); None reads what :func:`eigen_gradient` stored on tensor geometry.
    scale : length of the longest segment; default 1.5 times the mean point spacing.
    colors : see :func:`magnitude_colors`.

    Returns
    -------
    open3d.geometry.LineSet with 2n points (the n starts, then the n ends), n lines
    ``[i, n + i]`` and n colours.
    """
    host = read_geometry(geometry)
    if gradient is None:
        gradient = stored_gradient(geometry)
    starts, ends, magnitudes = pipeline.gradient_segments(host.points, gradient, scale)
    rgb = magnitude_colors(magnitudes, colors)
    n = host.n_points
    lines = np.column_stack([np.arange(n), n + np.arange(n)])
    return _line_set(np.vstack([starts, ends]), lines, rgb)


def _attach(result, **geometry):
    """Attach drawable geometry to a core result object, as attributes."""
    for name, value in geometry.items():
        try:
            setattr(result, name, value)
        except (AttributeError, TypeError):  # a frozen dataclass
            object.__setattr__(result, name, value)
    return result


# -- critical points and Jacobi sets ---------------------------------------------------------

def critical_points(geometry, values, n_eigs: int = 100, n_function=None, k: int | None = None, basis=None,
                    laplacian: str = "auto", h=None, progress=None, rule: str = "index"):
    """Critical points of a function on an Open3D geometry.

    Parameters
    ----------
    geometry, values, n_eigs, basis, laplacian, h, progress : as in :func:`eigen_gradient`.
    n_function : K1, eigenvectors kept; fewer give a simpler set.
    k, rule : as in :func:`eigengrad.critical_points`.

    Returns
    -------
    The core's ``CriticalPoints`` (``indices``, ``positions``, ``kinds``, ``codes``,
    ``magnitude``, ``labels``, ``scale``) with ``point_cloud`` attached: an
    ``open3d.geometry.PointCloud`` of the c critical points coloured by kind (:data:`KIND_COLORS`),
    and ``scale_summary``, one line saying what the default inferred
    (:func:`eigengrad.pipeline.scale_summary`).
    """
    host = read_geometry(geometry)
    f = read_values(host, values)
    used, pose = _resolve_basis(host, basis, n_eigs, laplacian, h, progress)
    result = eg.critical_points(used, f, n_function=n_function, k=k, points=pose, rule=rule)
    indices = np.asarray(result.indices, dtype=np.int64)
    kinds = np.asarray(result.kinds).astype(str)
    rgb = np.array([KIND_COLORS[kind] for kind in kinds], dtype=np.float64).reshape(-1, 3)
    return _attach(result, point_cloud=_point_cloud(host.points[indices], rgb),
                   scale_summary=pipeline.scale_summary(used, result.scale, n_function, pose))


def _geometry_normals(host: Host, normals):
    if isinstance(normals, str):
        if normals != "geometry":
            raise ValueError(f"normals must be 'geometry', None or an (n, 3) array, got {normals!r}")
        return _consistent(host, host.normals)
    if normals is None:
        return None
    array = np.asarray(normals, dtype=np.float64)
    if array.shape != host.points.shape:
        raise ValueError(f"normals must have shape {host.points.shape}, got {array.shape}")
    return _consistent(host, array)


def _consistent(host: Host, normals):
    """The normals as given when they agree over the neighbour graph, else oriented by
    propagation (Open3D's ``estimate_normals()`` leaves their signs arbitrary, and the sign of
    kappa must not change between neighbours), keeping the sign most of them had."""
    if normals is None:
        return None
    oriented = eg.orient_normals(host.points, normals)
    agree = np.einsum("ij,ij->i", oriented, normals) >= 0
    if agree.all() or not agree.any():
        return normals
    return oriented if agree.sum() * 2 >= agree.size else -oriented


def jacobi_set(geometry, f, g, n_eigs: int = 100, n_function=None, k: int | None = None, basis=None,
               normals="geometry", laplacian: str = "auto", h=None, progress=None):
    """Jacobi set of two functions on an Open3D geometry.

    Parameters
    ----------
    geometry, n_eigs, basis, laplacian, h, progress : as in :func:`eigen_gradient`.
    f, g : the two functions, each given like ``values`` of :func:`eigen_gradient`.
    n_function, k : as in :func:`eigengrad.jacobi_set`.
    normals : ``"geometry"`` uses the normals stored on the geometry when it has them and lets
        the core orient its own otherwise; None always lets the core orient; or an (n, 3) array.
        Given normals whose signs disagree between neighbours (as ``estimate_normals()`` leaves
        them) are oriented by propagation first, keeping the sign most of them had; consistent
        ones are used as given.

    Returns
    -------
    The core's ``JacobiSet`` (``indices``, ``positions``, ``kappa``, ``mask``, ``polylines``) with
    ``point_cloud`` (the j Jacobi points) and ``line_set`` (one segment between consecutive
    points of every polyline) attached, both coloured :data:`JACOBI_COLOR`, and
    ``scale_summary`` as for :func:`critical_points`.
    """
    host = read_geometry(geometry)
    f_values = read_values(host, f, "f")
    g_values = read_values(host, g, "g")
    nrm = _geometry_normals(host, normals)
    used, pose = _resolve_basis(host, basis, n_eigs, laplacian, h, progress)
    result = eg.jacobi_set(used, f_values, g_values, n_function=n_function, k=k, points=pose, normals=nrm)
    indices = np.asarray(result.indices, dtype=np.int64)
    cloud = _point_cloud(host.points[indices], np.tile(JACOBI_COLOR, (indices.size, 1)))
    # The LineSet holds the Jacobi points; polylines index the geometry's points.
    lines = pipeline.polyline_segments(result.polylines, indices)
    line_set = _line_set(host.points[indices], lines, np.tile(JACOBI_COLOR, (lines.shape[0], 1)))
    return _attach(result, point_cloud=cloud, line_set=line_set,
                   scale_summary=pipeline.scale_summary(used, result.scale, n_function, pose))
