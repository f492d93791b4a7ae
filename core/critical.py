"""Critical points of a function on a point cloud from its eigen-gradient (paper section 4).

Everything is computed on ``F``, the function the eigen-gradient differentiates: with
``n_function=K1`` the low-pass reconstruction ``sum_{i < K1} alpha_i phi_i`` (fewer eigenvectors
simplify the set, as in the paper), by default the adaptive reconstruction of
:mod:`eigengrad.scale`, whose scale follows the noise in f.

The paper's rule is that a point is critical when its eigen-gradient magnitude is near zero and
the smallest among its k nearest neighbours. The default (``rule="index"``) gives "near zero" a
topological meaning:

1. Index. Around every point, its fan of tangent-plane Delaunay neighbours (or, for a mesh basis,
   its mesh 1-ring; :mod:`eigengrad.links`), count the sign changes of ``F - F(p)``: none for a
   minimum or maximum, ``2 m >= 4`` for a saddle of multiplicity ``m - 1``. The fans form one
   triangulation, so the indices add up exactly to the Euler characteristic.
2. Scale. Critical points of one k-neighbourhood are one feature seen at the scale of the
   samples: a cluster is replaced by its net index (a saddle-extremum pair made by sampling
   jitter or leftover noise cancels), which keeps the Euler sum.
3. The paper's choice of the point: a cluster is represented by its member with the smallest
   eigen-gradient magnitude (of the kind its net index calls for).

It compares values only, so no unit and no threshold enters. A point cloud's fans are built on
:func:`eigengrad.links.fan_geometry` and mended into one closed surface wherever the cloud is
closed, also under geometry noise (``benchmarks/results_fans.md``); where two parts of the
surface lie closer than the spacing the fans can join them, and the sum is then that of the
surface they make. A mesh basis uses the mesh's own rings. ``benchmarks/results_applications.md``
has the measurements.

``rule="magnitude"`` reads the paper's rule literally: candidates are the local minima of the
magnitude among the k neighbours; one qualifies when the critical point of the local quadratic
fit of ``F``, one Newton step away, lies within ``NEWTON_RADIUS`` (1.5) mean neighbour spacings;
of two of one kind whose fitted points lie within a spacing, the one with the shorter step is
kept. Types from the signs of the determinant and trace of the fit's Hessian; where that Hessian
is degenerate (a monkey saddle) the ring rule of :func:`classify_points` decides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import validation
from .gradient import adaptive_gradient, eigen_gradient, neighbour_count, pose_neighbourhoods
from .links import fan_geometry, link_index, mesh_fans, tangent_fans
from .neighbors import project_to_frames, quadratic_normal_equations
from .scale import ScaleEstimate
from .solvers.threads import with_limited_blas

__all__ = ["CriticalPoints", "critical_points", "merge_clusters", "classify_points", "KINDS", "CODES", "RULES",
           "NEWTON_RADIUS", "local_quadratic"]

#: The fitted critical point lies within this many mean neighbour spacings of the sample.
NEWTON_RADIUS = 1.5
#: Names indexed by code: 0 none, 1 minimum, 2 saddle, 3 maximum.
KINDS = np.array(["none", "minimum", "saddle", "maximum"])
CODES = {"minimum": 1, "saddle": 2, "maximum": 3}
CLASSIFIERS = ("hessian", "ring", "plain")
#: How :func:`critical_points` finds the points (module docstring); the first is the default.
RULES = ("index", "magnitude")
#: The classifier of ``rule="magnitude"`` (chosen by measurement, module docstring).
CLASSIFY = "hessian"
#: A Hessian with ``|det| <= DEGENERATE |H|^2 / 2`` (eigenvalue ratio below about 0.05) is
#: degenerate; the ring rule classifies those points.
DEGENERATE = 0.05


@dataclass
class CriticalPoints:
    """Critical points of one function.

    Parameters
    ----------
    indices : ndarray, shape (c,)
        int, the critical points among the n points.
    positions : ndarray, shape (c, 3)
        Their positions (on the pose they were computed on).
    kinds : ndarray, shape (c,)
        str, ``"minimum"``, ``"saddle"`` or ``"maximum"``.
    codes : ndarray, shape (c,)
        int, 1 minimum, 2 saddle, 3 maximum.
    magnitude : ndarray, shape (n,)
        Gradient magnitude at every point.
    labels : ndarray, shape (n,)
        int, the code of every point (0 for regular points).
    multiplicity : ndarray, shape (c,), optional
        int, 1 except for saddles of index below -1 (a monkey saddle: 2); default all 1.
    scale : ScaleEstimate or None, optional
        The ScaleEstimate the adaptive default inferred (None for an explicit K1).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad.critical import CriticalPoints
    >>> cp = CriticalPoints(np.array([0, 5]), np.zeros((2, 3)), np.array(["maximum", "minimum"]),
    ...                     np.array([3, 1]), np.zeros(6), np.array([3, 0, 0, 0, 0, 1]))
    >>> len(cp), cp.count("maximum"), cp.euler_characteristic
    (2, 1, 2)
    """

    indices: np.ndarray
    positions: np.ndarray
    kinds: np.ndarray
    codes: np.ndarray
    magnitude: np.ndarray
    labels: np.ndarray
    multiplicity: np.ndarray = field(default=None)
    scale: ScaleEstimate | None = None

    def __post_init__(self):
        if self.multiplicity is None:
            self.multiplicity = np.ones(self.indices.shape[0], dtype=np.int64)

    @classmethod
    def empty(cls, magnitude: np.ndarray) -> "CriticalPoints":
        """No critical points; ``magnitude`` (n,) is kept."""
        n = magnitude.shape[0]
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), KINDS[np.zeros(0, np.int64)],
                   np.zeros(0, np.int64), magnitude, np.zeros(n, np.int64), np.zeros(0, np.int64))

    def count(self, kind: str) -> int:
        """Number of critical points of one kind (``"minimum"``, ``"saddle"``, ``"maximum"``)."""
        if kind not in CODES:
            raise ValueError(f"kind must be one of {sorted(CODES)}, got {kind!r}")
        return int(np.count_nonzero(self.codes == CODES[kind]))

    @property
    def euler_characteristic(self) -> int:
        """``#max - sum(saddle multiplicities) + #min`` (2 on a sphere when the set is right)."""
        saddles = int(self.multiplicity[self.codes == CODES["saddle"]].sum())
        return self.count("maximum") - saddles + self.count("minimum")

    def __len__(self) -> int:
        return int(self.indices.shape[0])


def local_quadratic(points, frames, neighbor_idx, values, candidates):
    """Least-squares quadratic of ``values`` over each candidate and its neighbours.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames (columns 0, 1 span the plane).
    neighbor_idx : ndarray, shape (n, k)
        Neighbour indices (``k >= 5``).
    values : ndarray, shape (n,)
        The function.
    candidates : array_like, shape (c,)
        Indices of the points to fit at.

    Returns
    -------
    uv : ndarray, shape (c, k, 2)
        Neighbour offsets in tangent coordinates, in the points' units.
    grad : ndarray, shape (c, 2)
        Gradient of the fit at the candidate, in tangent coordinates (values per unit length).
    hess : ndarray, shape (c, 2, 2)
        Hessian of the fit at the candidate, in tangent coordinates (values per unit length
        squared).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import critical, neighbors
    >>> g = np.linspace(-1, 1, 9)
    >>> X, Y = np.meshgrid(g, g)
    >>> p = np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], axis=1)  # a plane, origin at row 40
    >>> idx = neighbors.knn(p, 8)[1]
    >>> frames = np.tile(np.eye(3), (81, 1, 1))
    >>> uv, grad, hess = critical.local_quadratic(p, frames, idx, p[:, 0] ** 2 - p[:, 1] ** 2 + p[:, 0], [40])
    >>> uv.shape, bool(np.allclose(grad, [[1, 0]])), bool(np.allclose(hess, [[[2, 0], [0, -2]]]))
    ((1, 8, 2), True, True)
    """
    c = np.asarray(candidates, dtype=np.int64)
    nb = neighbor_idx[c]
    uv = project_to_frames(points[nb] - points[c][:, None, :], frames[c])
    X, XtX, scale = quadratic_normal_equations(uv)
    y = np.concatenate([values[c][:, None], values[nb]], axis=1)
    coef = np.linalg.solve(XtX, np.einsum("nki,nk->ni", X, y)[..., None])[..., 0]
    grad = coef[:, 1:3] / scale[:, None]
    s2 = scale**2
    hess = np.empty((c.shape[0], 2, 2))
    hess[:, 0, 0] = 2 * coef[:, 3] / s2
    hess[:, 0, 1] = hess[:, 1, 0] = coef[:, 4] / s2
    hess[:, 1, 1] = 2 * coef[:, 5] / s2
    return uv, grad, hess


def classify_points(points, frames, neighbor_idx, values, candidates, classify: str = "hessian"):
    """Kinds of candidate points from the function around them.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    frames : ndarray, shape (n, 3, 3)
        Tangent frames (columns 0, 1 span the plane).
    neighbor_idx : ndarray, shape (n, k)
        Neighbours.
    values : ndarray, shape (n,)
        The function.
    candidates : array_like, shape (c,)
        Indices of the points to classify.
    classify : {"hessian", "ring", "plain"}, optional
        ``"hessian"`` (default): signs of the determinant and trace of the Hessian of the local
        quadratic fit; where that Hessian is degenerate (``|det| <= DEGENERATE`` times
        ``|H|^2 / 2``, as at a monkey saddle) the ring rule decides. ``"ring"``: sign changes
        around p, by angle, of ``f - f(p) - grad . (q - p)`` (the fit's linear part removed, so
        that a sample beside the true critical point still sees the shape around it): none for
        an extremum, ``2 m >= 4`` for a saddle of multiplicity ``m - 1``. ``"plain"``: the ring
        rule on ``f - f(p)`` itself.

    Returns
    -------
    codes : ndarray, shape (c,)
        int, 0 regular, 1 minimum, 2 saddle, 3 maximum.
    multiplicity : ndarray, shape (c,)
        int, 1 except for degenerate saddles (0 for regular points).

    Raises
    ------
    ValueError
        If ``classify`` is not one of the three rules.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import critical, neighbors
    >>> g = np.linspace(-1, 1, 9)
    >>> X, Y = np.meshgrid(g, g)
    >>> p = np.stack([X.ravel(), Y.ravel(), 0 * X.ravel()], axis=1)  # a plane, origin at row 40
    >>> idx = neighbors.knn(p, 8)[1]
    >>> frames = np.tile(np.eye(3), (81, 1, 1))
    >>> for f in (p[:, 0] ** 2 + p[:, 1] ** 2, p[:, 0] ** 2 - p[:, 1] ** 2, -p[:, 0] ** 2 - p[:, 1] ** 2):
    ...     print(critical.classify_points(p, frames, idx, f, [40], "ring")[0].tolist())
    [1]
    [2]
    [3]
    """
    validation.check_choice(classify, CLASSIFIERS, "classify")
    c = np.asarray(candidates, dtype=np.int64)
    codes = np.zeros(c.shape[0], dtype=np.int64)
    mult = np.zeros(c.shape[0], dtype=np.int64)
    if c.size == 0:
        return codes, mult
    uv, grad, hess = local_quadratic(points, frames, neighbor_idx, values, c)
    nb = neighbor_idx[c]
    order = np.argsort(np.arctan2(uv[..., 1], uv[..., 0]), axis=1)
    ring = np.take_along_axis(nb, order, axis=1)
    rise = values[ring] - values[c][:, None]
    if classify != "plain":
        rise = rise - np.einsum("cki,ci->ck", np.take_along_axis(uv, order[..., None], axis=1), grad)
    up = (rise > 0) | ((rise == 0) & (ring > c[:, None]))
    changes = np.count_nonzero(up != np.roll(up, 1, axis=1), axis=1)
    ring_codes = np.zeros_like(codes)
    ring_codes[(changes == 0) & up[:, 0]] = CODES["minimum"]
    ring_codes[(changes == 0) & ~up[:, 0]] = CODES["maximum"]
    ring_codes[changes >= 4] = CODES["saddle"]
    ring_mult = np.where(changes >= 4, changes // 2 - 1, 1)
    if classify in ("ring", "plain"):
        return ring_codes, np.where(ring_codes > 0, ring_mult, 0)
    det = hess[:, 0, 0] * hess[:, 1, 1] - hess[:, 0, 1] ** 2
    trace = hess[:, 0, 0] + hess[:, 1, 1]
    codes[det < 0] = CODES["saddle"]
    codes[(det > 0) & (trace > 0)] = CODES["minimum"]
    codes[(det > 0) & (trace < 0)] = CODES["maximum"]
    mult[codes > 0] = 1
    degenerate = np.abs(det) <= DEGENERATE * 0.5 * np.einsum("cij,cij->c", hess, hess)
    codes[degenerate] = ring_codes[degenerate]
    mult[degenerate] = np.where(ring_codes[degenerate] > 0, ring_mult[degenerate], 0)
    return codes, mult


@with_limited_blas
def critical_points(basis, f, n_function=None, k: int | None = None, points=None, rule: str = "index") -> CriticalPoints:
    """Critical points of ``f`` (minima, saddles, maxima) from its eigen-gradient.

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    f : array_like, shape (n,)
        Function values at the basis' points.
    n_function : int or None, optional
        K1, eigenvectors of the function: F is the K1-term reconstruction (fewer simplify the
        set). Default ``None``: the adaptive reconstruction
        (:func:`eigengrad.adaptive_reconstruction`), whose scale follows the noise in f.
    k : int or None, optional
        Neighbours for the fans, the clusters and the local fits (at least 5). None: the
        paper's 10 for the fans and the clusters, and the gradient's own default for the fits
        (:func:`eigengrad.eigen_gradient`).
    points : array_like, shape (n, 3), optional
        Positions of a deformed (isometric) pose; the basis is reused.
    rule : {"index", "magnitude"}, optional
        ``"index"`` (default) or ``"magnitude"`` (the paper's rule read literally), see the
        module docstring.

    Returns
    -------
    CriticalPoints
        A function that is constant (or whose K1-term reconstruction is) has none.

    Raises
    ------
    ValueError
        If ``rule``, ``f``, ``n_function`` or ``k`` is out of range.

    Notes
    -----
    With ``F`` the function the eigen-gradient differentiates (see ``n_function``),
    ``rule="index"`` reports, for every cluster of points of nonzero piecewise-linear index of F
    within one k-neighbourhood, the cluster's net index at its point of smallest
    ``|grad F|``. Points on an open boundary are never critical.

    Examples
    --------
    >>> import eigengrad as eg
    >>> from eigengrad import critical, shapes
    >>> v, _ = shapes.icosphere(3)
    >>> basis = eg.SpectralBasis.from_points(v, n_eigs=16)
    >>> cp = critical.critical_points(basis, v[:, 2], n_function=4)
    >>> cp.kinds.tolist(), v[cp.indices, 2].tolist()  # the poles
    (['maximum', 'minimum'], [1.0, -1.0])
    >>> cp = critical.critical_points(basis, v[:, 0] * v[:, 1], n_function=9)
    >>> cp.count("maximum"), cp.count("minimum"), cp.count("saddle"), cp.euler_characteristic
    (2, 2, 2, 2)
    """
    validation.check_choice(rule, RULES, "rule")
    a, single = validation.check_function(f, basis.n_points)
    if not single:
        raise ValueError(f"f must be one function of shape ({basis.n_points},), got shape {np.shape(f)}")
    values = a[:, 0]
    if n_function is not None:
        validation.check_counts(n_function, None, basis.n_eigs)
    geom, idx = pose_neighbourhoods(basis, neighbour_count(k), points)
    if idx.shape[1] < 5:
        raise ValueError(f"k must be at least 5 (a local quadratic needs six samples), got {k}")
    scale = None
    if n_function is None:
        grad, recon, scale = adaptive_gradient(basis, values, k=k, points=points)
    else:
        recon = basis.reconstruct(values, n_function)
        grad = eigen_gradient(basis, values, n_function=n_function, k=k, points=points)
    magnitude = np.linalg.norm(grad, axis=1)
    spread = np.ptp(values)
    # Constant input, or a reconstruction flat to rounding (K1 = 1 keeps only the mean).
    if spread == 0 or np.ptp(recon) <= 1e-9 * spread:
        empty = CriticalPoints.empty(magnitude)
        empty.scale = scale
        return empty
    if rule == "index":
        fans = (mesh_fans(basis.faces, basis.n_points) if basis.faces is not None
                else tangent_fans(*fan_geometry(geom.points, geom.tree), idx, geom.tree))
        labels, mult = link_index(recon, fans)
        cand = np.flatnonzero(labels)
        cand, codes, mult = merge_clusters(cand, labels[cand], mult[cand], idx, magnitude)
    else:
        cand, codes, mult = _magnitude_rule(geom, idx, recon, magnitude)
    labels = np.zeros(values.shape[0], dtype=np.int64)
    labels[cand] = codes
    return CriticalPoints(cand, geom.points[cand], KINDS[codes], codes, magnitude, labels, mult, scale)


def merge_clusters(indices, codes, multiplicity, neighbor_idx, magnitude):
    """Replace each cluster of critical points within one neighbourhood by its net index.

    Parameters
    ----------
    indices : array_like, shape (c,)
        Critical points.
    codes : ndarray, shape (c,)
        1 minimum, 2 saddle, 3 maximum.
    multiplicity : ndarray, shape (c,)
        Saddle multiplicities (1 for extrema).
    neighbor_idx : ndarray, shape (n, k)
        Two points are linked when one is among the other's neighbours.
    magnitude : ndarray, shape (n,)
        Gradient magnitude, which picks the representative.

    Returns
    -------
    indices : ndarray, shape (c',)
        The merged set's points, sorted by index.
    codes : ndarray, shape (c',)
        Their codes.
    multiplicity : ndarray, shape (c',)
        Their multiplicities. A cluster of net index ``+m`` keeps its ``m`` extrema of
        smallest magnitude, one of net ``-m`` its saddle of smallest magnitude with multiplicity
        ``m``, one of net 0 vanishes; the Euler sum is unchanged.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import critical
    >>> neighbour = np.array([[1], [0], [0], [0], [0], [4]])  # points 0 and 1 are neighbours
    >>> magnitude = np.array([0.1, 0.2, 0.0, 0.0, 0.0, 0.3])
    >>> kept = critical.merge_clusters([0, 1, 5], np.array([3, 2, 1]), np.array([1, 1, 1]), neighbour, magnitude)
    >>> [a.tolist() for a in kept]  # the maximum-saddle pair cancels, the minimum stays
    [[5], [1], [1]]
    """
    c = np.asarray(indices, dtype=np.int64)
    if c.size < 2:
        return c, np.asarray(codes, dtype=np.int64), np.asarray(multiplicity, dtype=np.int64)
    slot = np.full(neighbor_idx.shape[0], -1, dtype=np.int64)
    slot[c] = np.arange(c.size)
    linked = slot[neighbor_idx[c]]
    rows, cols = np.nonzero(linked >= 0)
    graph = sp.coo_matrix((np.ones(rows.size), (rows, linked[rows, cols])), shape=(c.size, c.size))
    n_clusters, cluster = connected_components(graph, directed=True, connection="weak")
    index = np.where(codes == CODES["saddle"], -1, 1) * multiplicity
    net = np.bincount(cluster, weights=index, minlength=n_clusters).astype(np.int64)
    keep, new_mult = [], []
    by_magnitude = np.lexsort((c, magnitude[c]))
    for member in by_magnitude:
        m = net[cluster[member]]
        if m > 0 and codes[member] != CODES["saddle"]:
            keep.append(member)
            new_mult.append(1)
            net[cluster[member]] -= 1
        elif m < 0 and codes[member] == CODES["saddle"]:
            keep.append(member)
            new_mult.append(-m)
            net[cluster[member]] = 0
    keep = np.asarray(keep, dtype=np.int64)
    order = np.argsort(c[keep])
    return c[keep][order], np.asarray(codes)[keep][order], np.asarray(new_mult, dtype=np.int64)[order]


def _magnitude_rule(geom, idx, recon, magnitude):
    """The paper's rule read literally (module docstring): indices, codes, multiplicities."""
    n = recon.shape[0]
    rows = np.arange(n)[:, None]
    nbr_mag = magnitude[idx]
    lowest = np.all((magnitude[:, None] < nbr_mag) | ((magnitude[:, None] == nbr_mag) & (rows < idx)), axis=1)
    cand = np.flatnonzero(lowest)
    codes, mult = classify_points(geom.points, geom.frames, idx, recon, cand, CLASSIFY)
    _, g2, hess = local_quadratic(geom.points, geom.frames, idx, recon, cand)
    spacing = np.linalg.norm(geom.points[idx[cand]] - geom.points[cand][:, None, :], axis=2).mean(axis=1)
    # Newton step to the fitted critical point; a singular Hessian gives an infinite step.
    det = hess[:, 0, 0] * hess[:, 1, 1] - hess[:, 0, 1] ** 2
    safe = np.abs(det) > 1e-12 * np.einsum("cij,cij->c", hess, hess)
    step2 = np.full((cand.size, 2), np.inf)
    if safe.any():
        step2[safe] = -np.linalg.solve(hess[safe], g2[safe][..., None])[..., 0]
    step = np.linalg.norm(step2, axis=1) / spacing
    keep = (codes > 0) & (step <= NEWTON_RADIUS)
    cand, codes, mult, step2, step, spacing = (cand[keep], codes[keep], mult[keep], step2[keep],
                                               step[keep], spacing[keep])
    if cand.size > 1:
        fitted = geom.points[cand] + np.einsum("cdj,cj->cd", geom.frames[cand][:, :, :2], step2)
        pairs = cKDTree(fitted).query_pairs(float(spacing.max()), output_type="ndarray")
        if pairs.size:
            i, j = pairs[:, 0], pairs[:, 1]
            near = np.linalg.norm(fitted[i] - fitted[j], axis=1) <= np.maximum(spacing[i], spacing[j])
            same = near & (codes[i] == codes[j])
            i, j = i[same], j[same]
            worse = np.where((step[i] > step[j]) | ((step[i] == step[j]) & (cand[i] > cand[j])), i, j)
            drop = np.zeros(cand.size, dtype=bool)
            drop[worse] = True
            cand, codes, mult = cand[~drop], codes[~drop], mult[~drop]
    return cand, codes, mult
