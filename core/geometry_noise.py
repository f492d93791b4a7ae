"""Noise in the positions: how much of it there is, and the positions with it taken out.

The estimate. At every point a quadratic height field ``w = c + a u + b v + ...`` is fitted to
the point and its k nearest neighbours, across the normal of the plane fitted to them. Gaussian
noise of standard deviation ``sigma`` along the normal leaves a residual sum of squares of
``sigma^2 (k + 1 - 6)`` on average (six coefficients); the surface itself leaves the terms of
third order and beyond, which grow like ``r^3`` with the neighbourhood's radius ``r``. The median
over the points of the per-point variance (divided by the chi-square median, so that it estimates
the mean) is taken at a few k, and the smallest is kept: it is the scale where the surface's own
shape adds least. A scale whose neighbours spread little more than the noise it finds is
passed over (the fitted plane turns to take the noise up, and the residual underestimates it).
Clean data give a small fraction of the spacing; sharp features and a few outliers move the
median little.

Relief. Clean samples whose residual is still a few thousandths of the spacing are either on a
surface with creases at the spacing's scale (a faceted mesh's samples, a scan's fine relief) or
on a smooth surface sampled coarsely for its curvature. The two differ in how the residual grows
with the neighbourhood: a smooth surface's is its third-order terms, growing like ``r^3``; a
crease's grows slower. The exponent between 8 and 32 neighbours tells them apart.

The denoised positions (:func:`denoised_positions`). A spectral basis' low-pass reconstruction of
the positions holds the shape up to its finest eigenvector and almost none of the noise; the
residual beyond it holds the finer detail and the rest of the noise. The residual is split into
bands by repeated neighbour means, and each band is kept at each point in the proportion of its
local energy above the noise's (a local Wiener weight): detail, coherent over a neighbourhood,
stays; noise goes; with no noise the positions stay exactly as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree
from scipy.stats import chi2

from . import validation
from .neighbors import (
    add_fit_ridge,
    batched_spd_solve,
    combine_columns,
    knn,
    quadratic_columns,
    quadratic_moments,
    quadratic_normal_sums,
    rms_radius,
)
from .solvers.threads import over_row_blocks, with_limited_blas

__all__ = ["GeometryNoise", "estimate_geometry_noise", "denoised_positions", "NOISE_SCALES",
           "CLEAN_FRACTION", "SMOOTH_FRACTION", "GROWTH_SCALES", "SMOOTH_GROWTH", "NOISE_SAMPLE",
           "MAX_NOISE_TO_RADIUS", "DENOISE_ROUNDS"]

#: Neighbour counts at which the height-field residual is measured.
NOISE_SCALES = (8, 16, 32, 64)
#: A scale counts only where the noise it finds is at most this fraction of its neighbours' RMS distance.
MAX_NOISE_TO_RADIUS = 0.25
#: Neighbour means that split the residual beyond the low-pass into bands (denoised_positions).
DENOISE_ROUNDS = 3
#: Points whose fits enter the median (a fixed random subset of larger sets).
NOISE_SAMPLE = 2000
_FIT_BLOCK = 1024
#: Below this fraction of the mean spacing d0 the positions count as clean: the geometry is used
#: as it is (an estimate this small is the surface's own unresolved shape, not noise).
CLEAN_FRACTION = 0.02
#: Below this fraction of d0 the positions are also smooth at the spacing (analytic samples):
#: between it and CLEAN_FRACTION they are rough (a faceted mesh's samples, a scan's fine relief),
#: where the planes and stencils of a clean function are chosen per point's width as under noise.
SMOOTH_FRACTION = 2.5e-3
#: Neighbour counts between which the residual's growth with the radius is measured.
GROWTH_SCALES = (8, 32)
#: At or above this exponent of that growth the residual is a smooth surface's own third-order
#: terms (``r^3``) and the positions are not rough, however coarse the sampling.
SMOOTH_GROWTH = 2.85


@dataclass(frozen=True)
class GeometryNoise:
    """The noise inferred in a point set's positions.

    Parameters
    ----------
    sd : float
        Standard deviation of the noise along the normal, in the points' units (for isotropic
        Gaussian noise, the standard deviation of each coordinate).
    rms : float
        ``sqrt(3) sd``, the RMS length of isotropic noise vectors, in the points' units.
    relative : float
        ``rms`` over the diameter (twice the largest distance from the centroid); unit-free.
    spacing : float
        d0, the mean distance of a point to its 10 nearest neighbours, in the points' units.
    k : int
        The neighbour count whose residual gave the estimate.
    clean : bool
        Whether ``sd < CLEAN_FRACTION * spacing`` (the geometry is then used as it is).
    growth : float
        Exponent of the residual's growth with the neighbourhood's RMS radius between
        ``GROWTH_SCALES`` neighbours (about 3 on a smooth surface, less at creases; ``nan`` for
        sets of no more points than the larger of them).
    rough : bool
        Whether ``sd >= SMOOTH_FRACTION * spacing`` and ``growth < SMOOTH_GROWTH`` (a property):
        relief at the spacing's scale, clean or not.

    Examples
    --------
    >>> from eigengrad import shapes
    >>> est = estimate_geometry_noise(shapes.icosphere(3)[0])
    >>> est.clean, bool(est.sd < est.spacing)
    (True, True)
    """

    sd: float
    rms: float
    relative: float
    spacing: float
    k: int
    clean: bool
    growth: float = float("nan")

    @property
    def rough(self) -> bool:
        """Whether ``sd >= SMOOTH_FRACTION * spacing`` and the residual grows slower than a smooth
        surface's: relief at the scale of the spacing."""
        return bool(self.sd >= SMOOTH_FRACTION * self.spacing and self.growth < SMOOTH_GROWTH)

    def __str__(self) -> str:
        if self.clean:
            relief = f"; relief above {SMOOTH_FRACTION:g} of it" if self.rough else ""
            return (f"geometry noise: none found (sd {self.sd:.3g}, below {CLEAN_FRACTION:g} of the spacing "
                    f"{self.spacing:.3g}{relief})")
        return (f"geometry noise: sd {self.sd:.3g} ({100 * self.relative:.2g}% of the diameter as RMS, "
                f"{self.sd / self.spacing:.2g} of the spacing)")


def _height_residual_variance(points: np.ndarray, rows: np.ndarray, idx: np.ndarray):
    """Residual variance (r,) of the quadratic height field over each point of ``rows`` and its
    neighbours ``idx`` (r, k), and its degrees of freedom."""
    offsets = points[idx] - points[rows][:, None, :]
    centred = offsets - offsets.mean(axis=1, keepdims=True)
    # The plane of the neighbourhood (PCA); the fit's own linear terms absorb its tilt.
    frames = np.linalg.eigh(np.matmul(np.swapaxes(centred, 1, 2), centred))[1][:, :, ::-1]
    # In the plane's frame, the point itself (at (0, 0, 0)) first, the batch last.
    u, v, w = (np.vstack([np.zeros((1, rows.size)), np.einsum("rkd,rd->kr", offsets, frames[:, :, c])])
               for c in range(3))
    scale = rms_radius(u, v)
    columns = quadratic_columns(u / scale, v / scale)
    coef = batched_spd_solve(add_fit_ridge(quadratic_normal_sums(columns)), quadratic_moments(columns, w)[:, None, :])[:, 0]
    resid = w - combine_columns(coef, columns)
    dof = u.shape[0] - 6
    return np.einsum("kr,kr->r", resid, resid) / dof, dof


@with_limited_blas
def estimate_geometry_noise(points, scales=NOISE_SCALES, tree: cKDTree | None = None) -> GeometryNoise:
    """Estimate the standard deviation of the noise in a point set's positions.

    Parameters
    ----------
    points : array_like, shape (n, 3)
        Positions (a point cloud or a mesh's vertices), n > the largest scale.
    scales : tuple of int, optional
        Neighbour counts of the local quadratic fits (see the module docstring).
    tree : scipy.spatial.cKDTree, optional
        k-d tree of the points, to reuse.

    Returns
    -------
    GeometryNoise
        ``sd`` in the points' units; ``relative`` the RMS noise over the diameter. Unit-free
        in the sense that scaling the points scales ``sd`` and keeps ``relative``.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad.shapes import sample_sphere
    >>> p = sample_sphere(1000, "uniform", seed=0)
    >>> noisy = p + 0.01 * np.random.default_rng(0).standard_normal(p.shape)
    >>> est = eg.estimate_geometry_noise(noisy)
    >>> bool(abs(est.sd - 0.01) < 0.0025), est.clean
    (True, False)
    >>> eg.estimate_geometry_noise(p).clean
    True
    """
    p = validation.check_points(points)
    n = p.shape[0]
    ks = sorted({validation.check_k(int(k), n, "scales") for k in scales})
    if ks[0] < 6:
        raise ValueError(f"scales must be at least 6 neighbours (a quadratic has six coefficients), got {list(scales)}")
    tree = cKDTree(p) if tree is None else tree
    # A median needs no more than a few thousand points; a fixed draw keeps it reproducible.
    rows = np.arange(n) if n <= NOISE_SAMPLE else np.sort(np.random.default_rng(0).choice(n, NOISE_SAMPLE, replace=False))
    growth_ks = GROWTH_SCALES if GROWTH_SCALES[1] < n else ()
    dist, idx = knn(p, max([ks[-1], *growth_ks]), tree, rows=rows)
    spacing = float(dist[:, :10].mean()) if dist.shape[1] >= 10 else float(dist.mean())
    fitted = sorted({*ks, *growth_ks})
    residuals, dofs = np.empty((len(fitted), rows.size)), {}

    def block(lo, hi):
        for s, k in enumerate(fitted):
            residuals[s, lo:hi], dofs[k] = _height_residual_variance(p, rows[lo:hi], idx[lo:hi, :k])

    # Blocks of rows on the workers (a fixed cost of every first gradient on a cloud).
    over_row_blocks(rows.size, block, _FIT_BLOCK)
    median, variance, radius = {}, {}, {}
    for s, k in enumerate(fitted):
        median[k] = float(np.median(residuals[s]))
        # The median of a chi-square variable over its degrees of freedom is below 1; divide it out.
        variance[k] = median[k] / (chi2.median(dofs[k]) / dofs[k])
        radius[k] = float(np.median(np.sqrt((dist[:, :k] ** 2).mean(axis=1))))
    growth = float("nan")
    if growth_ks and min(median[k] for k in growth_ks) > 0:
        # The surface's own residual is not chi-square: its growth is the medians' as they are.
        low, high = growth_ks
        growth = 0.5 * np.log(median[high] / median[low]) / np.log(radius[high] / radius[low])
    best, best_k = np.inf, ks[-1]
    for k in ks:
        est = variance[k]
        # A plane fitted to few points turns to take up noise comparable to their spread: such a
        # scale underestimates, and the next one is asked.
        if np.sqrt(est) <= MAX_NOISE_TO_RADIUS * radius[k] and est < best:
            best, best_k = est, k
    if not np.isfinite(best):  # noise beyond every scale's reach: the largest one's residual
        best = variance[ks[-1]]
    sd = float(np.sqrt(max(best, 0.0)))
    diameter = 2.0 * float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))
    rms = float(np.sqrt(3.0) * sd)
    return GeometryNoise(sd=sd, rms=rms, relative=rms / diameter if diameter > 0 else 0.0, spacing=spacing,
                         k=best_k, clean=bool(sd < CLEAN_FRACTION * spacing), growth=float(growth))


def _mean_operator(idx: np.ndarray) -> sp.csr_matrix:
    """(n, n) sparse mean over each point and its neighbours."""
    n, k = idx.shape
    rows = np.repeat(np.arange(n), k + 1)
    cols = np.concatenate([np.arange(n)[:, None], idx], axis=1).ravel()
    return sp.csr_matrix((np.full(rows.size, 1.0 / (k + 1)), (rows, cols)), shape=(n, n))


def denoised_positions(points: np.ndarray, lowpass: np.ndarray, noise_sd: float, neighbor_idx: np.ndarray,
                       rounds: int = DENOISE_ROUNDS) -> np.ndarray:
    """The positions with the noise taken out of their residual beyond a low-pass reconstruction.

    The residual ``h = points - lowpass`` is split into bands by repeated neighbour means
    ``A h, A^2 h, ...``: ``h - A h``, ``A h - A^2 h``, ..., and the coarsest ``A^r h``. Each band is
    kept at each point with the local Wiener weight ``max(0, 1 - e_noise / e)``, e its energy
    averaged over the point and its neighbours and e_noise that of the same band of white noise
    of the given sd (measured by passing a fixed draw of unit noise through the same means).
    Detail coherent over a neighbourhood lives in the coarser bands and stays; noise spreads
    over the fine ones and goes.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions.
    lowpass : ndarray, shape (n, 3)
        Their low-pass reconstruction (e.g. a spectral basis'
        :meth:`~eigengrad.SpectralBasis.reconstruct` of the positions).
    noise_sd : float
        Standard deviation of the noise per coordinate (:func:`estimate_geometry_noise`), in the
        points' units.
    neighbor_idx : ndarray, shape (n, k)
        Neighbours of the means.
    rounds : int, optional
        Number of neighbour means (bands ``rounds + 1``).

    Returns
    -------
    ndarray, shape (n, 3)
        ``lowpass`` plus the kept bands; ``noise_sd = 0`` returns the points themselves.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import neighbors, shapes
    >>> p = shapes.sample_sphere(1000, "uniform", seed=0)
    >>> noisy = p + 0.02 * np.random.default_rng(0).standard_normal(p.shape)
    >>> lowpass = eg.SpectralBasis.from_points(noisy, n_eigs=20).reconstruct(noisy)
    >>> idx = neighbors.knn(noisy, 10)[1]
    >>> out = denoised_positions(noisy, lowpass, 0.02, idx)
    >>> def off_sphere(q):
    ...     return np.abs(np.linalg.norm(q, axis=1) - 1).mean()
    >>> bool(off_sphere(out) < 0.5 * off_sphere(noisy))
    True
    >>> bool(np.array_equal(denoised_positions(noisy, lowpass, 0.0, idx), noisy))
    True
    """
    p = np.asarray(points, dtype=np.float64)
    if noise_sd <= 0:
        return p.copy()
    mean = _mean_operator(np.asarray(neighbor_idx, dtype=np.int64))
    h = p - lowpass
    unit = np.random.default_rng(0).standard_normal(h.shape)
    out = np.asarray(lowpass, dtype=np.float64).copy()
    for band in range(rounds + 1):
        if band < rounds:
            h_next, unit_next = mean @ h, mean @ unit
            part, noise_part = h - h_next, unit - unit_next
        else:
            part, noise_part = h, unit
        noise = noise_sd**2 * float(np.einsum("nd,nd->n", noise_part, noise_part).mean())
        energy = mean @ np.einsum("nd,nd->n", part, part)
        w = np.clip(1.0 - np.divide(noise, energy, out=np.full_like(energy, np.inf), where=energy > 0), 0.0, 1.0)
        out += w[:, None] * part
        if band < rounds:
            h, unit = h_next, unit_next
    return out
