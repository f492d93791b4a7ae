"""How much to smooth, inferred from the data: the noise in f and the adaptive reconstruction.

The default eigen-gradient (``n_function=None``, named ``"adaptive"``) asks for no scale. It

1. estimates the standard deviation ``sigma`` of the noise in f: at every point, the residual of
   the least-squares quadratic through it and its k neighbours, applied to ``f - sum_{i<N}
   alpha_i phi_i`` (what the basis does not represent) and divided by its standard deviation
   under unit white noise; ``sigma`` is the scaled median absolute deviation of those residuals.
   The quadratic removes f's smooth local part and the reconstruction its smooth global part, so
   a clean smooth f gives a noise near 0 and white noise its own standard deviation;
2. picks K1 minimising Stein's unbiased estimate of the Dirichlet-norm error of the
   reconstruction, ``sum_{i<K1} lambda_i (2 sigma^2 v_i - alpha_i^2)``, with ``v_i = sum_j A_j^2
   phi_i(p_j)^2`` the variance of ``alpha_i`` under unit white noise (:func:`choose_n_function`);
3. adds back, point by point, what the K1-term reconstruction leaves, ``r = f - sum_{i<K1}
   alpha_i phi_i``: the quadratic-fit gradient of r after 0, 1, 2, 4, 8 or 16 rounds of
   neighbour averaging, or none, whichever has the least estimated squared error (the
   unsmoothed fit as the unbiased reference, the noise each smoothing leaves measured once per
   geometry with white-noise probes), weighted by a positive-part Wiener factor ``w``
   (:func:`select_smoothing`). Where r is signal (clean data, fine detail) the unsmoothed fit is
   kept whole and the gradient is the quadratic fit of f itself, exact for linear functions;
   where r is noise it is dropped and the gradient is that of the reconstruction.

The adaptive reconstruction ``F = sum_{i<K1} alpha_i phi_i + w S r`` (S the chosen smoothing) is
what :func:`eigengrad.critical_points` and :func:`eigengrad.jacobi_set` work on by default.
Every quantity is a ratio of values of f or of lengths, so no unit enters.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .neighbors import quadratic_fit_weights
from .solvers.threads import RowBlockMatrix, over_row_blocks

__all__ = ["ScaleEstimate", "ADAPTIVE", "MAD_TO_SD", "fit_residual_weights", "noise_sd", "coefficient_variance",
           "choose_n_function", "averaging_matrix", "stencil_matrix", "averaged", "smoothed", "smoothing_noise_ratios",
           "select_smoothing", "SMOOTHING_ROUNDS"]

#: Name of the default choice of scale (``n_function=None``), shown in summaries.
ADAPTIVE = "adaptive"
#: Median absolute deviation to the standard deviation of a Gaussian.
MAD_TO_SD = 1.482602218505602
#: The residual's gradient is kept where its power exceeds this many times the noise's.
NOISE_MARGIN = 3.0
#: Rows of the blocks in which the smoothing's choice runs on the workers.
_ROWS = 8192
#: Rounds of neighbour averaging of the residual tried before its quadratic-fit gradient (0: none).
SMOOTHING_ROUNDS = (0, 1, 2, 4, 8, 16)
#: Rounds of neighbour averaging of the estimated errors before the choice (fewer: noisier choice).
RISK_ROUNDS = 3
#: The noise estimate's median is taken over at most this many points (evenly spread by index).
NOISE_SAMPLE = 20000
#: White-noise probes that measure how much each smoothing leaves of the noise (fixed seed): at
#: most PROBES columns, and only as many as PROBE_VALUES values need: one column from 40,000
#: points on, whose sums are as steady as two columns' at 20,000.
PROBES = 2
PROBE_VALUES = 40000


@dataclass(frozen=True)
class ScaleEstimate:
    """The scale inferred from a function (or m functions) on a basis.

    Parameters
    ----------
    noise : float or ndarray, shape (m,)
        Standard deviation of the noise in f, in the units of f.
    relative_noise : float or ndarray, shape (m,)
        ``noise / (max f - min f)`` (0 for a constant f).
    n_function : int or ndarray, shape (m,)
        The K1 chosen (eigenvectors of the low-pass reconstruction).
    kept : float or ndarray, shape (m,)
        Mean over the points of ``w``, the fraction of the residual beyond the K1-term
        reconstruction that is kept (1: the data as given, 0: the reconstruction only).
    weights : ndarray, shape (n,) or (n, m)
        ``w`` at every point, in [0, 1].
    rounds : ndarray, shape (n,) or (n, m)
        int, the rounds of neighbour averaging of the residual chosen at every point (-1 where it
        was dropped).
    stencil : float or ndarray, shape (m,), optional
        Where the residual's gradient was fitted over stencils of each point's width (noisy
        positions; a clean function on rough ones, :mod:`eigengrad.stencil_scale`), the median
        width (neighbours) where it was kept; for a function of the same call whose residual was
        smoothed instead, its fits' neighbours. None where no function's was.
    normals : ndarray, shape (n, 3) or (n, m, 3), optional
        With ``stencil``, the unit normal of the plane each gradient lies in (the planes fitted
        at the chosen widths; a smoothed function's, its frames'); None otherwise (the planes are
        the pose's frames).
    neighbours : float or ndarray, shape (m,), optional
        The neighbours of the tangent-plane fits (:data:`eigengrad.gradient.ADAPTIVE_K` or the
        paper's 10; between the two where both are blended by the noise in f).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad.scale import ScaleEstimate
    >>> est = ScaleEstimate(0.5, 0.25, 12, 0.5, np.full(3, 0.5), np.zeros(3, int))
    >>> est.summary()
    'adaptive: noise 0.5 (25% of range), K1 = 12, kept 50%'
    """

    noise: float | np.ndarray
    relative_noise: float | np.ndarray
    n_function: int | np.ndarray
    kept: float | np.ndarray
    weights: np.ndarray
    rounds: np.ndarray
    stencil: float | np.ndarray | None = None
    normals: np.ndarray | None = None
    neighbours: float | np.ndarray | None = None

    def summary(self) -> str:
        """One line for front ends, e.g. ``"adaptive: noise 0.031 (2.9% of range), K1 = 41, kept 12%"``."""
        parts = []
        unknown = np.full(np.shape(self.kept), np.nan)
        stencils = np.atleast_1d(unknown if self.stencil is None else self.stencil)
        neighbours = np.atleast_1d(unknown if self.neighbours is None else self.neighbours)
        for s, r, k1, kept, width, k in zip(*(np.atleast_1d(x) for x in (self.noise, self.relative_noise,
                                                                         self.n_function, self.kept)),
                                            stencils, neighbours):
            parts.append(f"noise {s:.3g} ({100 * r:.2g}% of range), K1 = {int(k1)}, kept {100 * kept:.0f}%"
                         + ("" if np.isnan(k) else f", fits over {k:.3g} neighbours")
                         + ("" if np.isnan(width) else f", stencils of {width:.0f} neighbours"))
        return f"{ADAPTIVE}: " + "; ".join(parts)


def fit_residual_weights(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Weights of the residual at a point of the least-squares quadratic through it and its neighbours.

    Parameters
    ----------
    u, v : ndarray, shape (k, n)
        Neighbour offsets in tangent coordinates (``k >= 5``), the batch last
        (:func:`eigengrad.neighbors.tangent_offsets`).

    Returns
    -------
    ndarray, shape (n, k + 1)
        ``R`` such that ``R @ [f(p), f(q_1), ..., f(q_k)]`` is the residual at p divided by its
        standard deviation under unit white noise (``R`` has unit norm per row; unit-free).

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import scale
    >>> u, v = np.random.default_rng(0).normal(size=(2, 10, 4))  # 10 neighbours of 4 points
    >>> R = scale.fit_residual_weights(u, v)
    >>> quadratic = np.concatenate([np.ones((1, 4)), 1 + u * v - v]).T
    >>> R.shape, bool(np.allclose(np.linalg.norm(R, axis=1), 1)), bool(np.abs((R * quadratic).sum(1)).max() < 1e-8)
    ((4, 11), True, True)
    """
    # Row 0 of the hat matrix, the fitted value at the point (its design row is e_0), is the
    # constant coefficient's weights.
    res = -quadratic_fit_weights(u, v, (0,))[0][:, 0]
    res[:, 0] += 1.0
    return res / np.linalg.norm(res, axis=1, keepdims=True)


def noise_sd(residuals: np.ndarray) -> np.ndarray:
    """Robust standard deviation (scaled median absolute deviation) of standardised residuals.

    Parameters
    ----------
    residuals : ndarray, shape (n, m)
        Residuals of m functions, as from :func:`fit_residual_weights`.

    Returns
    -------
    ndarray, shape (m,)
        The standard deviations, in the residuals' units.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import scale
    >>> sd = scale.noise_sd(np.random.default_rng(0).normal(scale=2.0, size=(2000, 1)))
    >>> sd.shape, bool(abs(sd[0] - 2.0) < 0.15)
    ((1,), True)
    """
    centre = np.median(residuals, axis=0)
    return MAD_TO_SD * np.median(np.abs(residuals - centre), axis=0)


def coefficient_variance(basis) -> np.ndarray:
    """The variance of each coefficient ``alpha_i`` under unit white noise.

    ``v_i = sum_j A_j^2 phi_i(p_j)^2``; cached on the basis.

    Parameters
    ----------
    basis : SpectralBasis
        The basis (its ``areas`` and ``eigenvectors``).

    Returns
    -------
    ndarray, shape (N,)
        Positive, in the points' units squared (an area): about the mean area for even samplings.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import scale, shapes
    >>> basis = eg.SpectralBasis.from_points(shapes.icosphere(2)[0], n_eigs=4)
    >>> v = scale.coefficient_variance(basis)
    >>> v.shape, bool(np.allclose(v, basis.areas.mean(), rtol=0.1))
    ((4,), True)
    """
    v = basis.__dict__.get("_coefficient_variance")
    if v is None:
        v = np.einsum("i,ij,ij->j", basis.areas ** 2, basis.eigenvectors, basis.eigenvectors)
        basis.__dict__["_coefficient_variance"] = v
    return v


def choose_n_function(eigenvalues: np.ndarray, variance: np.ndarray, alpha: np.ndarray,
                      sigma: np.ndarray) -> np.ndarray:
    """K1 minimising Stein's unbiased estimate of the Dirichlet error of the reconstruction.

    Parameters
    ----------
    eigenvalues : ndarray, shape (K,)
        The first K eigenvalues.
    variance : ndarray, shape (K,)
        Their :func:`coefficient_variance`.
    alpha : ndarray, shape (K, m)
        Coefficients of the m functions.
    sigma : ndarray, shape (m,)
        Noise standard deviations, in the units of f.

    Returns
    -------
    ndarray, shape (m,)
        int in [1, K]: adding term i changes the estimated error by
        ``lambda_i (2 sigma^2 v_i - alpha_i^2)`` (its noise against its signal, ``alpha_i^2 -
        sigma^2 v_i``), and K1 is where the running sum is lowest.

    Examples
    --------
    A function with four strong coefficients and noise in the others keeps those four:

    >>> import numpy as np
    >>> from eigengrad import scale
    >>> lam = np.array([0, 2, 2, 2, 6, 6, 6, 6, 6.0])
    >>> alpha = np.array([1, 1, 1, 1, 0, 0, 0, 0, 0.0])[:, None]
    >>> scale.choose_n_function(lam, np.full(9, 0.01), alpha, np.array([0.1])).tolist()
    [4]
    """
    step = eigenvalues[:, None] * (2.0 * variance[:, None] * sigma[None, :] ** 2 - alpha ** 2)
    return np.argmin(np.cumsum(step, axis=0), axis=0) + 1


def stencil_matrix(weights: np.ndarray, idx: np.ndarray, centre: np.ndarray | None = None) -> sp.csr_matrix:
    """Sparse form of per-row stencils on a point and its neighbours.

    Parameters
    ----------
    weights : ndarray, shape (r, k + 1)
        The weight of the centre, then of each neighbour.
    idx : ndarray, shape (r, k)
        The neighbours.
    centre : ndarray, shape (r,), optional
        The centre points (default ``arange(r)``, r = n).

    Returns
    -------
    scipy.sparse.csr_matrix, shape (r, n)
        n the number of points (``centre.max() + 1``); repeated columns add up, as the stencil
        does.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import scale
    >>> S = scale.stencil_matrix(np.array([[1.0, -1.0], [2.0, -2.0]]), np.array([[1], [0]]))
    >>> S.toarray().tolist()
    [[1.0, -1.0], [-2.0, 2.0]]
    """
    r, k = idx.shape
    centre = np.arange(r) if centre is None else np.asarray(centre)
    cols = np.concatenate([centre[:, None], idx], axis=1).ravel()
    return sp.csr_matrix((np.ascontiguousarray(weights, dtype=np.float64).ravel(), cols,
                          np.arange(0, r * (k + 1) + 1, k + 1)), shape=(r, int(centre.max()) + 1))


def averaging_matrix(idx: np.ndarray) -> sp.csr_matrix:
    """Sparse mean over each point and its k neighbours.

    Parameters
    ----------
    idx : ndarray, shape (n, k)
        Neighbour indices.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n, n)
        Rows of ``k + 1`` entries ``1 / (k + 1)``, summing to 1.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, scale, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> A = scale.averaging_matrix(neighbors.knn(v, 6)[1])
    >>> A.shape, bool(np.allclose(A.sum(axis=1), 1))
    ((162, 162), True)
    """
    return stencil_matrix(np.full((idx.shape[0], idx.shape[1] + 1), 1.0 / (idx.shape[1] + 1)), idx)


def averaged(values: np.ndarray, average: sp.spmatrix | RowBlockMatrix, rounds: int | None = None) -> np.ndarray:
    """``values`` after ``rounds`` rounds of ``average``.

    Parameters
    ----------
    values : ndarray, shape (n,) or (n, m)
        Values at the points.
    average : scipy.sparse matrix or RowBlockMatrix, shape (n, n)
        Averaging operator, as from :func:`averaging_matrix` (or its
        :class:`~eigengrad.solvers.threads.RowBlockMatrix`, whose products run on the workers).
    rounds : int, optional
        Rounds applied; default :data:`RISK_ROUNDS`.

    Returns
    -------
    ndarray
        The averaged values, of the shape of ``values``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, scale, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> A = scale.averaging_matrix(neighbors.knn(v, 6)[1])
    >>> z = np.random.default_rng(0).normal(size=162)
    >>> bool(scale.averaged(z, A, 4).std() < 0.5 * z.std()), bool(np.allclose(scale.averaged(np.ones(162), A), 1))
    (True, True)
    """
    for _ in range(RISK_ROUNDS if rounds is None else rounds):
        values = average @ values
    return values


def smoothed(values: np.ndarray, average: sp.spmatrix | RowBlockMatrix, rounds=None) -> list:
    """``values`` after each number of rounds of ``average`` in ``rounds``.

    Parameters
    ----------
    values : ndarray, shape (n, m)
        Values at the points.
    average : scipy.sparse matrix or RowBlockMatrix, shape (n, n)
        Averaging operator, as from :func:`averaging_matrix` (or its
        :class:`~eigengrad.solvers.threads.RowBlockMatrix`, whose products run on the workers).
    rounds : sequence of int, optional
        Ascending round counts; default :data:`SMOOTHING_ROUNDS`.

    Returns
    -------
    list of ndarray, shape (n, m)
        One array per entry of ``rounds``.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, scale, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> A = scale.averaging_matrix(neighbors.knn(v, 6)[1])
    >>> z = np.random.default_rng(0).normal(size=(162, 1))
    >>> out = scale.smoothed(z, A, (0, 2, 5))
    >>> len(out), bool(np.array_equal(out[0], z)), bool(np.allclose(out[2], scale.averaged(z, A, 5)))
    (3, True, True)
    """
    out, cur, done = [], values, 0
    rounds = SMOOTHING_ROUNDS if rounds is None else rounds
    for r in rounds:
        for _ in range(r - done):
            cur = average @ cur
        done = r
        out.append(cur)
    return out


def smoothing_noise_ratios(gradient_of, average: sp.spmatrix | RowBlockMatrix, rounds=None, order: np.ndarray | None = None):
    """How much noise each smoothing leaves in the gradient, relative to none.

    Parameters
    ----------
    gradient_of : callable
        ``gradient_of(values (n, m)) -> (n, 2, m)``, a linear gradient estimate.
    average : scipy.sparse matrix or RowBlockMatrix, shape (n, n)
        The averaging operator.
    rounds : sequence of int, optional
        Ascending round counts; default :data:`SMOOTHING_ROUNDS`.
    order : ndarray, shape (n,), optional
        Where the operators take the points in an order of their own, the point at each of its
        positions: the probes are drawn per point and put in that order, so that the ratios do
        not depend on it.

    Returns
    -------
    c : ndarray, shape (J,)
        The noise power of the smoothed gradients, over the unsmoothed gradient's (``c[0] = 1``).
    d : ndarray, shape (J,)
        That of their differences from the unsmoothed one, over the same (``d[0] = 0``).
        White-noise probes with a fixed seed (:data:`PROBES`, :data:`PROBE_VALUES`): no dependence on f.

    Examples
    --------
    >>> import numpy as np
    >>> from eigengrad import neighbors, scale, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> A = scale.averaging_matrix(neighbors.knn(v, 6)[1])
    >>> c, d = scale.smoothing_noise_ratios(lambda s: np.stack([s, s], axis=1), A)
    >>> c.shape, float(c[0]), float(d[0]), bool(np.all(np.diff(c) < 0))
    ((6,), 1.0, 0.0, True)
    """
    n = average.shape[0]
    z = np.random.default_rng(0).standard_normal((n, min(PROBES, max(1, -(-PROBE_VALUES // n)))))
    z = z if order is None else z[order]
    h = [gradient_of(s) for s in smoothed(z, average, rounds)]
    base = np.sum(h[0] ** 2)
    c = np.array([np.sum(g ** 2) for g in h]) / base
    d = np.array([np.sum((g - h[0]) ** 2) for g in h]) / base
    return c, d


def select_smoothing(h: list, noise_power: np.ndarray, c: np.ndarray, d: np.ndarray, average: sp.spmatrix | RowBlockMatrix):
    """Per point, the candidate gradient of the residual of least estimated error, and its weight.

    Parameters
    ----------
    h : list of ndarray, shape (n, 2, m)
        J arrays, the residual's gradient after each smoothing (``h[0]`` none).
    noise_power : ndarray, shape (n, m)
        Expected ``|h[0]|^2`` of the noise alone, already averaged like the estimates (it is f's
        noise variance times a map of the geometry).
    c : ndarray, shape (J,)
        Noise power ratios of the smoothed gradients, from :func:`smoothing_noise_ratios`.
    d : ndarray, shape (J,)
        Noise power ratios of their differences, from :func:`smoothing_noise_ratios`.
    average : scipy.sparse matrix or RowBlockMatrix, shape (n, n)
        Averaging operator; the estimates are averaged ``RISK_ROUNDS`` times.

    Returns
    -------
    choice : ndarray, shape (n, m)
        int, the candidate chosen, or -1 where dropping the residual is best.
    weight : ndarray, shape (n, m)
        In [0, 1], the positive-part Wiener weight of the chosen candidate (0 for -1).

    Notes
    -----
    With ``h[0]`` as the unbiased reference, the squared error of candidate j is estimated as
    ``max(|h_j - h_0|^2 - d_j N, 0) + c_j N`` and that of dropping the residual as
    ``max(|h_0|^2 - N, 0)``, N the noise power.

    Examples
    --------
    A residual far above the noise is kept whole, one far below it is dropped:

    >>> import numpy as np
    >>> from eigengrad import neighbors, scale, shapes
    >>> v, _ = shapes.icosphere(2)
    >>> A = scale.averaging_matrix(neighbors.knn(v, 6)[1])
    >>> c, d = scale.smoothing_noise_ratios(lambda s: np.stack([s, s], axis=1), A, (0, 1))
    >>> h = [np.ones((162, 2, 1)), 0.9 * np.ones((162, 2, 1))]
    >>> choice, weight = scale.select_smoothing(h, np.full((162, 1), 1e-6), c, d, A)
    >>> np.unique(choice).tolist(), bool(weight.min() > 0.99)
    ([0], True)
    >>> choice, weight = scale.select_smoothing(h, np.full((162, 1), 100.0), c, d, A)
    >>> np.unique(choice).tolist(), float(weight.max())
    ([-1], 0.0)
    """
    J, m = len(h), noise_power.shape[1]
    n = h[0].shape[0]
    # The squared magnitudes |h_j|^2 and |h_j - h_0|^2 written side by side in one (n, 2J - 1, m)
    # array, averaged together; each point's own steps in row blocks on the workers.
    maps = np.empty((n, 2 * J - 1, m))
    over_row_blocks(n, functools.partial(_squared_magnitudes, h, maps), _ROWS)
    local = averaged(maps.reshape(n, (2 * J - 1) * m), average).reshape(n, 2 * J - 1, m)
    del maps
    choice, weight = np.empty((n, m), dtype=np.int64), np.empty((n, m))

    def choose(lo, hi):
        powers, noise = local[lo:hi, :J], noise_power[lo:hi]
        diffs = np.concatenate([np.zeros_like(local[lo:hi, :1]), local[lo:hi, J:]], axis=1)  # h_0 - h_0 = 0
        risks = np.concatenate([np.maximum(powers[:, :1] - noise[:, None], 0.0),
                                np.maximum(diffs - d[None, :, None] * noise[:, None], 0.0)
                                + c[None, :, None] * noise[:, None]], axis=1)  # (r, J + 1, m)
        chosen = np.argmin(risks, axis=1) - 1
        pick = np.maximum(chosen, 0)
        power = np.take_along_axis(powers, pick[:, None, :], axis=1)[:, 0]
        cn = c[pick] * noise
        kept = np.ones_like(power)
        has = power > 0
        kept[has] = 1.0 - NOISE_MARGIN * cn[has] / power[has]
        kept[~has & (cn > 0)] = 0.0
        kept = np.clip(kept, 0.0, 1.0)
        kept[chosen < 0] = 0.0
        choice[lo:hi], weight[lo:hi] = chosen, kept

    over_row_blocks(n, choose, _ROWS)
    return choice, weight


def _squared_magnitudes(h: list, out: np.ndarray, lo: int, hi: int) -> None:
    """Rows lo:hi of ``out`` (n, 2J - 1, m): ``|h_j|^2`` for each j, then ``|h_j - h_0|^2`` for j >= 1."""
    J = len(h)
    for j, g in enumerate(h):
        np.einsum("nim,nim->nm", g[lo:hi], g[lo:hi], out=out[lo:hi, j])
    for j, g in enumerate(h[1:]):
        step = g[lo:hi] - h[0][lo:hi]
        np.einsum("nim,nim->nm", step, step, out=out[lo:hi, J + j])
