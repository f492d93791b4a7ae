"""The baselines the paper compares with: quadratic fit, piecewise-linear mesh gradient,
Laplace smoothing, and the smoothness measure of a vector field (section 4.1)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import validation
from .neighbors import knn, project_to_frames, quadratic_gradient, tangent_frames
from .solvers.threads import with_limited_blas

__all__ = ["fit_gradient", "mesh_gradient", "laplace_smoothing", "smoothness"]


@with_limited_blas
def fit_gradient(points, f, k: int = 15):
    """Fit-gradient: least-squares quadratic ``f(u, v)`` over each point and its k neighbours, in
    the tangent plane fitted to them; the gradient is its linear part.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions.
    f : array_like, shape (n,) or (n, m)
        One function or ``m`` functions at the points.
    k : int, optional
        Neighbours per fit (at least 5).

    Returns
    -------
    ndarray, shape (n, 3) or (n, m, 3)
        Tangent gradients, in the function's units per unit of the points' length.

    Raises
    ------
    ValueError
        If an input is malformed or ``k < 5``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import baselines, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], v)
    >>> g = baselines.fit_gradient(v, v[:, 0])
    >>> g.shape, bool(np.abs(g - exact).max() < 0.05)
    ((162, 3), True)
    """
    p = validation.check_points(points)
    a, single = validation.check_function(f, p.shape[0])
    k = validation.check_k(k, p.shape[0])
    if k < 5:
        raise ValueError(f"a quadratic fit needs k >= 5 neighbours, got k={k}")
    _, idx = knn(p, k)
    frames = tangent_frames(p, idx)
    uv = project_to_frames(p[idx] - p[:, None, :], frames)  # (n, k, 2)
    g2 = quadratic_gradient(uv, a, a[idx])
    g = np.einsum("ndj,njm->nmd", frames[:, :, :2], g2)
    return g[:, 0, :] if single else g


@with_limited_blas
def mesh_gradient(vertices, faces, f):
    """Piecewise-linear gradient per triangle, averaged at each vertex with area weights.

    Parameters
    ----------
    vertices : array_like, shape (n, 3)
        Positions.
    faces : array_like, shape (m, 3)
        Vertex indices of the triangles.
    f : array_like, shape (n,) or (n, m)
        One function or ``m`` functions at the vertices.

    Returns
    -------
    ndarray, shape (n, 3) or (n, m, 3)
        Gradients, in the function's units per unit of the vertices' length.

    Raises
    ------
    ValueError
        If an input is malformed or a vertex belongs to no (non-degenerate) triangle.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import baselines, shapes
    >>> v, f = shapes.icosphere(2)
    >>> exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], v)
    >>> g = baselines.mesh_gradient(v, f, np.stack([v[:, 0], 2 * v[:, 0]], axis=1))
    >>> g.shape, bool(np.abs(g[:, 0] - exact).max() < 0.05), bool(np.allclose(g[:, 1], 2 * g[:, 0]))
    ((162, 2, 3), True, True)
    """
    v = validation.check_points(vertices, "vertices", min_points=3)
    tri = validation.check_faces(faces, v.shape[0])
    a, single = validation.check_function(f, v.shape[0])
    p0, p1, p2 = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    normal = np.cross(p1 - p0, p2 - p0)
    area2 = np.linalg.norm(normal, axis=1)  # twice the area
    ok = area2 > 1e-14 * np.ptp(v, axis=0).max() ** 2
    nrm = normal[ok] / area2[ok, None]
    tri, p0, p1, p2, area2 = tri[ok], p0[ok], p1[ok], p2[ok], area2[ok]
    # grad of the hat function of vertex i in a triangle: (n x e_i) / (2 A), e_i the opposite edge.
    g = (np.cross(nrm, p2 - p1)[:, None, :] * a[tri[:, 0]][..., None]
         + np.cross(nrm, p0 - p2)[:, None, :] * a[tri[:, 1]][..., None]
         + np.cross(nrm, p1 - p0)[:, None, :] * a[tri[:, 2]][..., None]) / area2[:, None, None]
    w = area2 / 2.0
    out = np.zeros((v.shape[0], a.shape[1], 3))
    wsum = np.zeros(v.shape[0])
    for c in range(3):
        np.add.at(out, tri[:, c], g * w[:, None, None])
        np.add.at(wsum, tri[:, c], w)
    if np.any(wsum <= 0):
        idx = np.flatnonzero(wsum <= 0)
        raise ValueError(f"vertices: {idx.size} vertices belong to no triangle (first: {idx[:5].tolist()})")
    out /= wsum[:, None, None]
    return out[:, 0, :] if single else out


def laplace_smoothing(points, values, iterations: int = 15, k: int = 10, step: float = 0.5):
    """Umbrella smoothing over the k-nearest-neighbour graph: ``x <- x + step (mean_nbrs(x) - x)``.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions.
    values : array_like, shape (n,) or (n, m)
        A function, several, or the points themselves (n, 3) (surface smoothing).
    iterations : int, optional
        Smoothing rounds, at least 0.
    k : int, optional
        Neighbours averaged.
    step : float, optional
        Fraction of the way to the neighbours' mean per round, in (0, 1].

    Returns
    -------
    ndarray
        The smoothed values, of the shape of ``values``.

    Raises
    ------
    ValueError
        If an input is malformed or out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import baselines, shapes
    >>> p = shapes.sample_sphere(500, "uniform", seed=0)
    >>> noisy = p[:, 2] + 0.1 * np.random.default_rng(0).normal(size=500)
    >>> smooth = baselines.laplace_smoothing(p, noisy, iterations=5)
    >>> smooth.shape, bool(np.abs(smooth - p[:, 2]).mean() < 0.5 * np.abs(noisy - p[:, 2]).mean())
    ((500,), True)
    >>> bool(np.allclose(baselines.laplace_smoothing(p, np.ones(500)), 1))  # constants stay
    True
    """
    p = validation.check_points(points)
    k = validation.check_k(k, p.shape[0])
    iterations = validation.check_count(iterations, "iterations")
    try:
        step_value = float(step)
    except (TypeError, ValueError):
        raise ValueError(f"step must be a number in (0, 1], got {step!r}") from None
    if not 0 < step_value <= 1:
        raise ValueError(f"step must be in (0, 1], got {step!r}")
    step = step_value
    a, single = validation.check_function(values, p.shape[0], "values")
    _, idx = knn(p, k)
    for _ in range(int(iterations)):
        a = a + step * (a[idx].mean(axis=1) - a)
    return a[:, 0] if single else a


def smoothness(points, vectors, k: int = 15, normalize: bool = True) -> float:
    """The paper's smoothness of a vector field: the mean over points of the average dot product of
    a point's vector with those of its k nearest neighbours.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions.
    vectors : array_like, shape (n, 3)
        The vector field.
    k : int, optional
        Neighbours compared with each point.
    normalize : bool, optional
        Make the vectors unit first (default), so the value lies in [-1, 1] and does not depend on
        the field's scale; zero vectors count as 0.

    Returns
    -------
    float
        The smoothness; 1 for a constant non-zero field (with ``normalize``), higher is smoother.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import baselines, shapes
    >>> p = shapes.sample_sphere(500, "uniform", seed=0)
    >>> field = shapes.surface_gradient(shapes.FUNCTIONS["x"], p)
    >>> rough = np.random.default_rng(0).normal(size=(500, 3))
    >>> bool(np.isclose(baselines.smoothness(p, np.ones((500, 3))), 1.0))
    True
    >>> bool(baselines.smoothness(p, field) > 0.8 > 0.2 > abs(baselines.smoothness(p, rough)))
    True
    """
    p = validation.check_points(points)
    vec = validation.check_vectors(vectors, p.shape)
    k = validation.check_k(k, p.shape[0])
    if normalize:
        norm = np.linalg.norm(vec, axis=1, keepdims=True)
        vec = np.divide(vec, norm, out=np.zeros_like(vec), where=norm > 0)
    _, idx = cKDTree(p).query(p, k=k + 1)
    dots = np.einsum("nd,nkd->nk", vec, vec[idx[:, 1:]])
    return float(dots.mean())
