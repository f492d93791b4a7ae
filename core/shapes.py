"""Test shapes and functions with known gradients and Laplace-Beltrami values.

Samplers of the unit sphere (uniform icosphere, non-uniform random clouds) and ambient test
functions ``F(x, y, z)`` with their gradient and Hessian, from which the surface gradient
(tangential part of grad F) and, on the unit sphere, the Laplace-Beltrami operator follow.

Non-uniform samplers (the paper does not say how its spheres were sampled; these are the
definitions used by the benchmarks):

- ``"polar"``: profile ``((1 + z) / 2)^2``, densest at the north pole, sparsest at the south;
- ``"patches"``: profile ``max_c exp(-|x - c|^2 / 0.3)`` around four random centres;
- ``"waves"``: profile ``(1 + sin(3x) cos(2y)) / 2``, dense and sparse lobes all over.

The density is ``1 + (contrast - 1) * profile``: ``contrast`` times more points per area in
the densest region than in the sparsest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import validation
from .areas import triangle_areas

__all__ = [
    "icosphere",
    "torus",
    "sample_sphere",
    "density_jump_sphere",
    "sample_mesh_surface",
    "TestFunction",
    "FUNCTIONS",
    "surface_gradient",
    "sphere_laplacian",
    "SAMPLERS",
]


def icosphere(subdivisions: int = 4):
    """Unit icosphere, by ``subdivisions`` rounds of midpoint subdivision of the icosahedron.

    Parameters
    ----------
    subdivisions : int, optional
        Rounds of subdivision, at least 0: ``10 * 4**s + 2`` vertices (2562 for s = 4).

    Returns
    -------
    vertices : ndarray, shape (10 * 4**s + 2, 3)
        Points on the unit sphere.
    faces : ndarray, shape (20 * 4**s, 3)
        int64 vertex indices, wound outwards.

    Raises
    ------
    ValueError
        If ``subdivisions`` is not a non-negative integer.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> v, f = shapes.icosphere(2)
    >>> v.shape, f.shape, bool(np.allclose(np.linalg.norm(v, axis=1), 1))
    ((162, 3), (320, 3), True)
    """
    subdivisions = validation.check_count(subdivisions, "subdivisions")
    t = (1.0 + 5**0.5) / 2.0
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.ravel()
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = f.shape[0]
        e01, e12, e20 = (inv[:m] + len(v), inv[m : 2 * m] + len(v), inv[2 * m :] + len(v))
        f = np.concatenate([
            np.stack([f[:, 0], e01, e20], 1), np.stack([f[:, 1], e12, e01], 1),
            np.stack([f[:, 2], e20, e12], 1), np.stack([e01, e12, e20], 1)])
        v = np.concatenate([v, mid])
    return v, f


def torus(major: float = 1.0, minor: float = 0.08, around: int = 80, tube: int = 8):
    """A triangulated torus about the z axis and its exact unit normals.

    Parameters
    ----------
    major : float, optional
        Radius of the centre circle.
    minor : float, optional
        Radius of the tube (``0 < minor < major``), in the same unit as ``major``.
    around : int, optional
        Vertices along the centre circle (at least 3).
    tube : int, optional
        Vertices round the tube (at least 3).

    Returns
    -------
    vertices : ndarray, shape (around * tube, 3)
        Positions.
    faces : ndarray, shape (2 * around * tube, 3)
        int64 vertex indices, wound outwards.
    normals : ndarray, shape (around * tube, 3)
        The exact outward unit normals at the vertices.

    Raises
    ------
    ValueError
        If the radii or the counts are out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> v, f, n = shapes.torus(around=20, tube=6)
    >>> v.shape, f.shape, bool(np.allclose(np.linalg.norm(n, axis=1), 1))
    ((120, 3), (240, 3), True)
    """
    if not 0 < minor < major:
        raise ValueError(f"torus radii need 0 < minor < major, got major={major!r}, minor={minor!r}")
    for name, count in (("around", around), ("tube", tube)):
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 3:
            raise ValueError(f"{name} must be an integer of at least 3, got {count!r}")
    u = np.arange(around) * 2 * np.pi / around
    w = np.arange(tube) * 2 * np.pi / tube
    U, W = np.meshgrid(u, w, indexing="ij")
    ring = major + minor * np.cos(W)
    vertices = np.stack([ring * np.cos(U), ring * np.sin(U), minor * np.sin(W)], -1).reshape(-1, 3)
    normals = np.stack([np.cos(W) * np.cos(U), np.cos(W) * np.sin(U), np.sin(W)], -1).reshape(-1, 3)
    i, j = np.arange(around)[:, None], np.arange(tube)[None, :]
    a, b = i * tube + j, ((i + 1) % around) * tube + j
    c, d = ((i + 1) % around) * tube + (j + 1) % tube, i * tube + (j + 1) % tube
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices, faces.astype(np.int64), normals


# Each density profile runs from 0 (sparsest) to 1 (densest); the sampler scales it to
# 1 + (contrast - 1) * profile.
def _profile_polar(p, rng):
    return ((1.0 + p[:, 2]) / 2.0) ** 2


def _profile_patches(p, rng):
    centres = rng.normal(size=(4, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    d2 = ((p[:, None, :] - centres[None]) ** 2).sum(-1)
    return np.exp(-d2 / 0.3).max(axis=1)


def _profile_waves(p, rng):
    return 0.5 * (1.0 + np.sin(3.0 * p[:, 0]) * np.cos(2.0 * p[:, 1]))


SAMPLERS: dict[str, Callable] = {
    "polar": _profile_polar,
    "patches": _profile_patches,
    "waves": _profile_waves,
}


def sample_sphere(n: int, sampler: str = "polar", seed: int = 0, spacing: str = "cvt",
                  contrast: float = 3.0, lloyd_iterations: int = 10) -> np.ndarray:
    """``n`` random points on the unit sphere, uniform (``sampler="uniform"``) or non-uniform.

    Points are drawn by rejection from one of the density profiles listed in the module
    docstring, scaled to run from 1 to ``contrast`` (densest / sparsest area per point).

    - ``spacing="random"``: independent (i.i.d.) samples of the density.
    - ``spacing="blue"``: a variable-radius Poisson-disk sampling (an (eps, delta)-sampling in
      the sense of the paper's appendix A), by sample elimination: three times too many are
      drawn and the ones closest to a neighbour, relative to the local radius
      ``density^(-1/2)``, are eliminated until ``n`` remain. The density is kept; no two
      points come closer than a fixed fraction of the local radius, and no disk of a fixed
      multiple of it is empty, as in a scan or a mesh's vertices.
    - ``spacing="cvt"`` (default): the Poisson-disk points then run ``lloyd_iterations`` of
      Lloyd's algorithm towards a centroidal Voronoi tessellation of the density, the usual way
      to make well-shaped non-uniform samplings and meshes.

    Parameters
    ----------
    n : int
        Number of points.
    sampler : str, optional
        ``"uniform"`` or a density profile of :data:`SAMPLERS`.
    seed : int, optional
        Seed for ``numpy.random.default_rng``.
    spacing : {"cvt", "blue", "random"}, optional
        How the points are spread (above).
    contrast : float, optional
        Densest over sparsest density, at least 1.
    lloyd_iterations : int, optional
        Lloyd iterations, for ``"cvt"``.

    Returns
    -------
    ndarray, shape (n, 3)
        float64 points on the unit sphere.

    Raises
    ------
    ValueError
        If ``n``, ``sampler``, ``spacing`` or ``contrast`` is out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(500, "polar", seed=1, spacing="blue", contrast=10.0)
    >>> p.shape, bool(np.allclose(np.linalg.norm(p, axis=1), 1))
    ((500, 3), True)
    >>> bool((p[:, 2] > 0).sum() > 300)  # the polar profile is densest at the north pole
    True
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer number of points, got {n!r}")
    rng = np.random.default_rng(seed)
    if sampler != "uniform" and sampler not in SAMPLERS:
        raise ValueError(f"sampler must be 'uniform' or one of {sorted(SAMPLERS)}, got {sampler!r}")
    if spacing not in ("cvt", "blue", "random"):
        raise ValueError(f"spacing must be 'cvt', 'blue' or 'random', got {spacing!r}")
    if not contrast >= 1.0:
        raise ValueError(f"contrast must be >= 1, got {contrast!r}")
    params_seed = int(rng.integers(2**31))

    def density(p):
        if sampler == "uniform":
            return np.ones(p.shape[0])
        return 1.0 + (contrast - 1.0) * SAMPLERS[sampler](p, np.random.default_rng(params_seed))

    want = n if spacing == "random" else 3 * n
    out, count = [], 0
    while count < want:
        p = rng.normal(size=(4 * want, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        p = p[rng.uniform(0, contrast, size=p.shape[0]) < density(p)]
        out.append(p)
        count += p.shape[0]
    p = np.concatenate(out)[:want]
    if spacing != "random":
        p = _eliminate_to(p, n, 1.0 / np.sqrt(density(p)))
    if spacing == "cvt":
        p = _lloyd_on_sphere(p, density, lloyd_iterations)
    return p


def density_jump_sphere(n_north: int, n_south: int, seed: int = 0) -> np.ndarray:
    """Independent uniform samples of the two hemispheres of the unit sphere, ``n_north`` with
    z > 0 then ``n_south`` with z < 0: a jump of the density at the equator (two scans of one
    surface at different distances).

    Parameters
    ----------
    n_north, n_south : int
        Points on each hemisphere, positive.
    seed : int, optional
        Seed for ``numpy.random.default_rng``.

    Returns
    -------
    ndarray, shape (n_north + n_south, 3)
        float64 points on the unit sphere, the northern ones first.

    Raises
    ------
    ValueError
        If a count is not a positive integer.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> p = shapes.density_jump_sphere(400, 20)
    >>> p.shape, bool((p[:400, 2] > 0).all() and (p[400:, 2] < 0).all())
    ((420, 3), True)
    """
    for name, count in (("n_north", n_north), ("n_south", n_south)):
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"{name} must be a positive integer number of points, got {count!r}")
    rng = np.random.default_rng(seed)
    sides = []
    for count, sign in ((n_north, 1), (n_south, -1)):
        v = rng.standard_normal((4 * count, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        sides.append(v[np.sign(v[:, 2]) == sign][:count])
    return np.concatenate(sides)


def sample_mesh_surface(vertices, faces, n: int, seed=0):
    """Area-uniform i.i.d. samples of a triangle mesh's surface (a point cloud of the faceted
    surface), with the triangle and barycentric coordinates of each.

    Parameters
    ----------
    vertices : array_like, shape (v, 3)
        Positions.
    faces : array_like, shape (t, 3)
        Vertex indices of the triangles.
    n : int
        Samples, positive.
    seed : int or numpy.random.Generator, optional
        Seed for ``numpy.random.default_rng``, or the generator to draw from.

    Returns
    -------
    points : ndarray, shape (n, 3)
        The samples.
    triangle : ndarray, shape (n,)
        The face each sample lies on.
    barycentric : ndarray, shape (n, 3)
        Its coordinates on that face's three vertices (non-negative, summing to 1).

    Raises
    ------
    ValueError
        If the mesh is malformed, has no area, or ``n`` is not a positive integer.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> v, f = shapes.icosphere(1)
    >>> p, tri, bary = shapes.sample_mesh_surface(v, f, 500)
    >>> p.shape, bool(np.allclose(np.einsum("ni,nid->nd", bary, v[f[tri]]), p))
    ((500, 3), True)
    """
    v = validation.check_points(vertices, "vertices")
    f = validation.check_faces(faces, v.shape[0], allow_degenerate=True)  # no area: never drawn
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer number of samples, got {n!r}")
    area = triangle_areas(v, f)
    if not area.sum() > 0:
        raise ValueError(f"the mesh has no area to sample ({f.shape[0]} faces, all degenerate)")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    tri = rng.choice(len(f), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.c_[1 - s, s * (1 - r2), s * r2]
    return np.einsum("ni,nid->nd", bary, v[f[tri]]), tri, bary


def _lloyd_on_sphere(p: np.ndarray, density: Callable, iterations: int) -> np.ndarray:
    """Move every point to the density-weighted centroid of its spherical Voronoi cell."""
    from scipy.spatial import SphericalVoronoi

    for _ in range(iterations):
        sv = SphericalVoronoi(p)
        sv.sort_vertices_of_regions()
        longest = max(len(r) for r in sv.regions)
        # Pad each cell's vertex loop by repeating its last vertex (zero-area fan triangles).
        loops = np.array([r + [r[-1]] * (longest - len(r)) for r in sv.regions])
        a, b = p[:, None, :], sv.vertices[loops]
        c = np.roll(b, -1, axis=1)
        centre = (a + b + c) / 3.0
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=2)
        w = area * density(centre.reshape(-1, 3)).reshape(area.shape)
        q = (centre * w[..., None]).sum(axis=1) / w.sum(axis=1)[:, None]
        p = q / np.linalg.norm(q, axis=1, keepdims=True)
    return p


def _eliminate_to(p: np.ndarray, n: int, local_scale: np.ndarray) -> np.ndarray:
    """Drop the points nearest to a neighbour (relative to ``local_scale``) until ``n`` remain."""
    from scipy.spatial import cKDTree

    while p.shape[0] > n:
        d, j = cKDTree(p).query(p, k=2)
        d, j = d[:, 1], j[:, 1]
        ratio = d / np.minimum(local_scale, local_scale[j])
        excess = p.shape[0] - n
        # Drop at most a tenth per round, and of each closest pair only one point.
        order = np.argsort(ratio)[: max(1, min(excess, p.shape[0] // 10))]
        drop = np.zeros(p.shape[0], bool)
        drop[order] = True
        drop &= ~(drop[j] & (j < np.arange(p.shape[0])))
        keep = ~drop
        p, local_scale = p[keep], local_scale[keep]
    return p


@dataclass(frozen=True)
class TestFunction:
    """An ambient function with its gradient and Hessian, vectorised over (n, 3) points.

    Parameters
    ----------
    name : str
        The function's name (a key of :data:`FUNCTIONS`).
    value : callable
        ``(n, 3)`` points to ``(n,)`` values.
    gradient : callable
        ``(n, 3)`` points to the ``(n, 3)`` ambient gradient.
    hessian : callable
        ``(n, 3)`` points to the ``(n, 3, 3)`` ambient Hessian.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> fn = shapes.FUNCTIONS["xyz"]
    >>> p = np.array([[1.0, 2.0, 3.0]])
    >>> fn.value(p).tolist(), fn.gradient(p).tolist(), float(fn.hessian(p)[0, 0, 1])
    ([6.0], [[6.0, 3.0, 2.0]], 3.0)
    """

    name: str
    value: Callable[[np.ndarray], np.ndarray]
    gradient: Callable[[np.ndarray], np.ndarray]  # (n, 3)
    hessian: Callable[[np.ndarray], np.ndarray]  # (n, 3, 3)

    __test__ = False  # not a pytest class


def _hess(entries):
    def h(p):
        out = np.zeros((p.shape[0], 3, 3))
        for (a, b), fn in entries.items():
            out[:, a, b] = out[:, b, a] = fn(p)
        return out
    return h


def _f2(p):
    x, y = p[:, 0], p[:, 1]
    return (np.sin(2 * x) + 2) * (2 - np.cos(2 * y))


def _f2_grad(p):
    x, y = p[:, 0], p[:, 1]
    return np.stack([2 * np.cos(2 * x) * (2 - np.cos(2 * y)), (np.sin(2 * x) + 2) * 2 * np.sin(2 * y), 0 * x], 1)


def _f3(p):
    x, y, z = p.T
    return (np.sin(5 * x) + 5) * (y**3 + 5) * np.exp(z)


def _f3_grad(p):
    x, y, z = p.T
    a, b, c = np.sin(5 * x) + 5, y**3 + 5, np.exp(z)
    return np.stack([5 * np.cos(5 * x) * b * c, a * 3 * y**2 * c, a * b * c], 1)


def _f3_hess(p):
    x, y, z = p.T
    a, b, c = np.sin(5 * x) + 5, y**3 + 5, np.exp(z)
    da, db = 5 * np.cos(5 * x), 3 * y**2
    return _hess({
        (0, 0): lambda q: -25 * np.sin(5 * x) * b * c, (1, 1): lambda q: a * 6 * y * c,
        (2, 2): lambda q: a * b * c, (0, 1): lambda q: da * db * c,
        (0, 2): lambda q: da * b * c, (1, 2): lambda q: a * db * c})(p)


FUNCTIONS: dict[str, TestFunction] = {
    "x": TestFunction("x", lambda p: p[:, 0].copy(),
                      lambda p: np.tile([1.0, 0, 0], (p.shape[0], 1)), _hess({})),
    "x^2": TestFunction("x^2", lambda p: p[:, 0] ** 2,
                        lambda p: np.stack([2 * p[:, 0], 0 * p[:, 0], 0 * p[:, 0]], 1),
                        _hess({(0, 0): lambda p: 2.0 + 0 * p[:, 0]})),
    "e^x": TestFunction("e^x", lambda p: np.exp(p[:, 0]),
                        lambda p: np.stack([np.exp(p[:, 0]), 0 * p[:, 0], 0 * p[:, 0]], 1),
                        _hess({(0, 0): lambda p: np.exp(p[:, 0])})),
    "xyz": TestFunction("xyz", lambda p: p[:, 0] * p[:, 1] * p[:, 2],
                        lambda p: np.stack([p[:, 1] * p[:, 2], p[:, 0] * p[:, 2], p[:, 0] * p[:, 1]], 1),
                        _hess({(0, 1): lambda p: p[:, 2], (0, 2): lambda p: p[:, 1], (1, 2): lambda p: p[:, 0]})),
    # Table 3's f2 and figure 2/3's test function.
    "f2": TestFunction("f2", _f2, _f2_grad, _hess({
        (0, 0): lambda p: -4 * np.sin(2 * p[:, 0]) * (2 - np.cos(2 * p[:, 1])),
        (1, 1): lambda p: (np.sin(2 * p[:, 0]) + 2) * 4 * np.cos(2 * p[:, 1]),
        (0, 1): lambda p: 4 * np.cos(2 * p[:, 0]) * np.sin(2 * p[:, 1])})),
    "f3": TestFunction("f3", _f3, _f3_grad, _f3_hess),
}


def surface_gradient(fn: TestFunction, points: np.ndarray, normals: np.ndarray | None = None) -> np.ndarray:
    """Tangential part of the ambient gradient: ``grad F - (grad F . n) n``.

    Parameters
    ----------
    fn : TestFunction
        The ambient function.
    points : ndarray, shape (n, 3)
        Positions.
    normals : ndarray, shape (n, 3), optional
        Unit normals; default the unit sphere's, ``points / |points|``.

    Returns
    -------
    ndarray, shape (n, 3)
        The surface gradient, tangent to the surface, in the function's units per unit of length.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> v, _ = shapes.icosphere(2)
    >>> g = shapes.surface_gradient(shapes.FUNCTIONS["x"], v)
    >>> g.shape, bool(np.allclose(np.einsum("nd,nd->n", g, v), 0)), bool(np.allclose(g[:, 0], 1 - v[:, 0] ** 2))
    ((162, 3), True, True)
    """
    n = points / np.linalg.norm(points, axis=1, keepdims=True) if normals is None else normals
    g = fn.gradient(points)
    return g - np.einsum("ij,ij->i", g, n)[:, None] * n


def sphere_laplacian(fn: TestFunction, points: np.ndarray) -> np.ndarray:
    """Laplace-Beltrami of ``fn`` restricted to the unit sphere.

    ``Delta_S F = tr(H) - n^T H n - 2 dF/dn`` (mean curvature of the unit sphere: 1).

    Parameters
    ----------
    fn : TestFunction
        The ambient function.
    points : ndarray, shape (n, 3)
        Points on the unit sphere.

    Returns
    -------
    ndarray, shape (n,)
        The Laplace-Beltrami values (sign convention: ``Delta_S x = -2 x``, negative semi-definite).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> v, _ = shapes.icosphere(2)
    >>> bool(np.allclose(shapes.sphere_laplacian(shapes.FUNCTIONS["x"], v), -2 * v[:, 0]))
    True
    >>> bool(np.allclose(shapes.sphere_laplacian(shapes.FUNCTIONS["xyz"], v), -12 * v.prod(axis=1)))
    True
    """
    n = points / np.linalg.norm(points, axis=1, keepdims=True)
    H = fn.hessian(points)
    g = fn.gradient(points)
    return np.trace(H, axis1=1, axis2=2) - np.einsum("ni,nij,nj->n", n, H, n) - 2 * np.einsum("ij,ij->i", g, n)


def spherical_function_fig7(points: np.ndarray):
    """Figure 7's ``f = sin(theta) sin(6 theta) sin(2 phi)`` and its surface gradient on the unit sphere.

    theta is the polar angle from +z, phi the azimuth. Returns (values (n,), gradient (n, 3)).
    """
    x, y, z = points.T
    theta = np.arccos(np.clip(z, -1, 1))
    phi = np.arctan2(y, x)
    f = np.sin(theta) * np.sin(6 * theta) * np.sin(2 * phi)
    d_theta = (np.cos(theta) * np.sin(6 * theta) + 6 * np.sin(theta) * np.cos(6 * theta)) * np.sin(2 * phi)
    d_phi_over_sin = np.sin(6 * theta) * 2 * np.cos(2 * phi)
    e_theta = np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), -np.sin(theta)], 1)
    e_phi = np.stack([-np.sin(phi), np.cos(phi), 0 * phi], 1)
    return f, d_theta[:, None] * e_theta + d_phi_over_sin[:, None] * e_phi
