"""Critical points of a function on a point cloud from its eigen-gradient (paper section 4).

The paper's rule: a point is critical when its eigen-gradient magnitude is near zero and the
smallest among its k nearest neighbours. Everything is computed on ``F``, the low-pass
reconstruction ``sum_{i < K1} alpha_i phi_i`` whose gradient the eigen-gradient is, so that
fewer eigenvectors (``n_function``) simplify the set.

"Near zero" is relative to the field around the point, not to a global constant: the local
quadratic fit of ``F`` over the point and its k neighbours predicts where its own critical point
is, one Newton step ``-H^{-1} grad F`` away; the point qualifies when that step is at most
``NEWTON_RADIUS`` (1.5) times its mean neighbour spacing, i.e. the critical point lies inside
its neighbourhood. This is unit-free (scaling coordinates or values changes nothing) and adapts
to the local frequency of the function and the local density of the points. It was chosen by
measurement (``benchmarks/applications.py``, figure 7's function on the 2562-point sphere): at
true critical points the step was at most 1.04 spacings, at the local minima of the magnitude
that are not critical (along valleys of ``|grad F|``) at least 2.86, a margin of 2.7x; the
magnitude relative to its median over the cloud, the other candidate, left 2.1x (0.25 against
0.53) and moves with how much of the surface is flat. With noise the step of a true critical
point can grow (about 1.8 spacings for one minimum of the noisy figure-7 function at K1 = 150,
which is then missed), so the limit is a compromise between misses and spurious points. Two
candidates of one kind whose fitted critical points lie within a spacing of each other are one
critical point seen from two samples; the one nearer to it is kept.

Type, which the paper does not give: the signs of the determinant and trace of the fit's Hessian
(saddle when negative, else minimum or maximum by the trace). At a degenerate Hessian (a monkey
saddle) the ring rule decides: the sign changes, around the point and ordered by angle in the
tangent plane, of ``F(q) - F(p) - grad F . (q - p)``; none for an extremum, ``2 m >= 4`` for a
saddle of multiplicity ``m - 1``. The choice was measured (the classifier table of
``benchmarks/results_applications.md``): the ring rule alone loses saddles whose Hessian has one
small eigenvalue (a ten-point ring then shows only two changes), and the ring on ``F - F(p)``
without the linear part misreads extrema (a sample beside a maximum sees a neighbour above it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from . import validation
from .gradient import eigen_gradient, pose_neighbourhoods
from .neighbors import project_to_frames, quadratic_design

__all__ = ["CriticalPoints", "critical_points", "classify_points", "KINDS", "CODES", "NEWTON_RADIUS", "local_quadratic"]

#: The fitted critical point lies within this many mean neighbour spacings of the sample.
NEWTON_RADIUS = 1.5
#: Names indexed by code: 0 none, 1 minimum, 2 saddle, 3 maximum.
KINDS = np.array(["none", "minimum", "saddle", "maximum"])
CODES = {"minimum": 1, "saddle": 2, "maximum": 3}
CLASSIFIERS = ("hessian", "ring", "plain")
#: The classifier used by :func:`critical_points` (chosen by measurement, module docstring).
CLASSIFY = "hessian"
#: A Hessian with ``|det| <= DEGENERATE |H|^2 / 2`` (eigenvalue ratio below about 0.05) is
#: degenerate; the ring rule classifies those points.
DEGENERATE = 0.05


@dataclass
class CriticalPoints:
    """Critical points of one function.

    Attributes
    ----------
    indices : (c,) int, the critical points among the n points.
    positions : (c, 3) their positions (on the pose they were computed on).
    kinds : (c,) str, ``"minimum"``, ``"saddle"`` or ``"maximum"``.
    codes : (c,) int, 1 minimum, 2 saddle, 3 maximum.
    magnitude : (n,) gradient magnitude at every point.
    labels : (n,) int, the code of every point (0 for regular points).
    multiplicity : (c,) int, 1 except for degenerate (monkey) saddles, ``changes / 2 - 1``.
    """

    indices: np.ndarray
    positions: np.ndarray
    kinds: np.ndarray
    codes: np.ndarray
    magnitude: np.ndarray
    labels: np.ndarray
    multiplicity: np.ndarray = field(default=None)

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


def _above(values_a, values_b, a, b):
    """``values_a > values_b``, ties broken by index (a simulated perturbation)."""
    return (values_a > values_b) | ((values_a == values_b) & (a > b))


def local_quadratic(points, frames, neighbor_idx, values, candidates):
    """Least-squares quadratic of ``values`` over each candidate and its neighbours.

    Parameters
    ----------
    points : (n, 3); frames : (n, 3, 3) tangent frames (columns 0, 1 span the plane).
    neighbor_idx : (n, k); values : (n,); candidates : (c,) indices.

    Returns
    -------
    uv : (c, k, 2) neighbour offsets in tangent coordinates.
    grad : (c, 2) gradient and hess : (c, 2, 2) Hessian of the fit at the candidate, in
        tangent coordinates (units of the points).
    """
    c = np.asarray(candidates, dtype=np.int64)
    nb = neighbor_idx[c]
    uv = project_to_frames(points[nb] - points[c][:, None, :], frames[c])
    u, v = uv[..., 0], uv[..., 1]
    scale = np.sqrt((u * u + v * v).mean(axis=1))
    scale = np.where(scale > 0, scale, 1.0)
    X = quadratic_design(u, v, constant=True)
    centre = np.zeros((c.shape[0], 1, X.shape[-1]))
    centre[:, 0, 0] = 1.0
    X = np.concatenate([centre, X], axis=1)  # the point itself samples (0, 0)
    y = np.concatenate([values[c][:, None], values[nb]], axis=1)
    XtX = np.einsum("nki,nkj->nij", X, X)
    XtX += 1e-12 * np.trace(XtX, axis1=1, axis2=2)[:, None, None] * np.eye(X.shape[-1])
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
    points : (n, 3); frames : (n, 3, 3) tangent frames (columns 0, 1 span the plane).
    neighbor_idx : (n, k) neighbours; values : (n,) the function; candidates : (c,) indices.
    classify : ``"hessian"`` (default): signs of the determinant and trace of the Hessian of the
        local quadratic fit; where that Hessian is degenerate (``|det| <= DEGENERATE`` times
        ``|H|^2 / 2``, as at a monkey saddle) the ring rule decides. ``"ring"``: sign changes
        around p, by angle, of ``f - f(p) - grad . (q - p)`` (the fit's linear part removed, so
        that a sample beside the true critical point still sees the shape around it): none for
        an extremum, ``2 m >= 4`` for a saddle of multiplicity ``m - 1``. ``"plain"``: the ring
        rule on ``f - f(p)`` itself.

    Returns
    -------
    codes : (c,) int, 0 regular, 1 minimum, 2 saddle, 3 maximum.
    multiplicity : (c,) int, 1 except for degenerate saddles.
    """
    if classify not in CLASSIFIERS:
        raise ValueError(f"classify must be one of {CLASSIFIERS}, got {classify!r}")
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


def critical_points(basis, f, n_function=None, k: int = 10, points=None) -> CriticalPoints:
    """Critical points of ``f`` (minima, saddles, maxima) from its eigen-gradient.

    Parameters
    ----------
    basis : SpectralBasis of the shape.
    f : (n,) function values at the basis' points.
    n_function : K1, eigenvectors of the function (default all N); fewer simplify the set.
    k : neighbours for the local-minimum test and the classification (paper: 10).
    points : (n, 3) positions of a deformed (isometric) pose; the basis is reused.

    Returns
    -------
    CriticalPoints. A function that is constant (or whose K1-term reconstruction is) has none.

    Notes
    -----
    With ``F`` the K1-term reconstruction of f (the function the eigen-gradient differentiates),
    a point p is critical when

    1. ``|grad F|(p)`` is smaller than at each of p's k neighbours (ties: the lower index), and
    2. it is near zero relative to the field around p: the critical point of the local quadratic
       fit of F, one Newton step ``-H^{-1} grad F`` away, lies within ``NEWTON_RADIUS`` times
       p's mean neighbour spacing (unit-free, see the module docstring);

    and of two candidates of one kind whose fitted critical points lie within a spacing of each
    other, only the one nearer to it is kept. Kinds: the Hessian rule of the module docstring
    (the ring rule at degenerate points).
    """
    a, single = validation.check_function(f, basis.n_points)
    if not single:
        raise ValueError(f"f must be one function of shape ({basis.n_points},), got shape {np.shape(f)}")
    values = a[:, 0]
    k1, _ = validation.check_counts(n_function, None, basis.n_eigs)
    geom, idx = pose_neighbourhoods(basis, k, points)
    if idx.shape[1] < 5:
        raise ValueError(f"k must be at least 5 (a local quadratic needs six samples), got {k}")
    recon = basis.reconstruct(values, k1)
    grad = eigen_gradient(basis, values, n_function=k1, k=k, points=points)
    magnitude = np.linalg.norm(grad, axis=1)
    spread = np.ptp(values)
    # Constant input, or a reconstruction flat to rounding (K1 = 1 keeps only the mean).
    if spread == 0 or np.ptp(recon) <= 1e-9 * spread:
        return CriticalPoints.empty(magnitude)
    n = values.shape[0]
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
    labels = np.zeros(n, dtype=np.int64)
    labels[cand] = codes
    return CriticalPoints(cand, geom.points[cand], KINDS[codes], codes, magnitude, labels, mult)
