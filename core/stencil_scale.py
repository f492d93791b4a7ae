"""The residual's gradient over a stencil as wide as each point's data call for.

Noise in the positions is noise in the variables: f is known at displaced points, so the
residual beyond the low-pass reconstruction carries noise that grows with the slope of f and
varies over the surface, and the fitted plane's coordinates of every neighbour are off as well.
Averaging the residual's values does not remove it; fitting over more neighbours does, while
bending with the function's curvature (and the plane fitted to them, with the surface's). So
under noisy positions the residual's gradient is fitted at every point over its k nearest
neighbours, in the plane fitted to them, for each k of ``STENCIL_SCALES``, and one is chosen
by the Goldenshluger-Lepski rule: with ``g_k`` the fit at k and ``V_k`` its noise variance,

    B_k = max_{j < k} ( |g_k - g_j|^2 - a V_j )_+ ,        choose  argmin_k  B_k + b V_k ,

the criterion averaged over each point's neighbours first. ``V_k`` is the stencil's power
``|W_k|^2`` times the local noise variance, the squared standardised residual of the point's own
quadratic fit averaged over its neighbours; both are in f's units per length squared, so the
choice does not depend on the units.

Where the whole gradient is fitted over the widths (the low-pass reconstruction's part as well as
the residual's), each width's plane is an estimate too: its height fit's slopes are off by a
``delta`` of mean square about ``|W_k|^2 sigma_k^2`` (the same design; ``sigma_k^2`` the residual
variance of that width's height fit, averaged over the neighbours as f's noise is), which turns a
gradient ``g`` out of the plane by ``g . delta``. So each width is charged ``TILT_SHARE |W_k|^2
sigma_k^2 |g|^2`` as well, ``TILT_SHARE = 1/2`` the mean of ``(g . delta)^2`` over the directions
of ``delta``, ``g`` the widest fit's. The planes of a few neighbours on a faceted mesh's samples
follow the facets; this is what widens them there. Each width's own residual, not the narrowest's:
a facet's relief is correlated over the facet, so a narrow plane's tilt falls slower with the
width than a white relief's would, and a wider fit's residual grows with the facets it spans.

The rule's minimum jumps from one width to the next where two criteria cross, and a change of
the data far below the noise would move the gradient there by as much as the widths' fits
differ. So the fits are weighted, ``exp(-(C_k - C_min) / T)``, with ``T`` a share
(``STENCIL_SOFTNESS``) of the fits' charged variance ``b V`` near the best fit: the estimate is
continuous in the data, and as sharp as the rule where the criteria stand apart.

The residual is kept in the Wiener share of the weighted fit ``g``, ``max(0, 1 - <V> / <|g|^2>)``
with ``V`` its noise variance (the ``V_k`` weighted alike) and ``<.>`` the mean over the point's
neighbours: as far as its power stands above its noise. (A candidate "residual dropped" in the
rule, ``V = 0`` and compared with every width, kept a tenth to a fifth of pure noise: the
narrowest fit's variance is 80 to 95 times the widest's on real shapes, and its excursions above
``a V_j``, averaged, match the widest fit's ``b V_k``; benchmarks/RESULTS.md, section 6.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .neighbors import (
    add_fit_ridge,
    batched_spd_solve,
    neighbours_in_order,
    quadratic_columns,
    quadratic_moments,
    quadratic_normal_sums,
    rms_radius,
    tangent_offsets,
)
from .scale import averaging_matrix, fit_residual_weights, stencil_matrix
from .solvers.threads import RowBlockMatrix, over_row_blocks

__all__ = ["STENCIL_SCALES", "RELIEF_SCALES", "STENCIL_PENALTY", "STENCIL_AVERAGE", "TILT_SHARE", "StencilLadder", "stencil_ladder",
           "ladder_gradients", "select_stencil"]

#: Neighbour counts of the residual's fits (the smallest is the paper's k = 10).
STENCIL_SCALES = (10, 15, 20, 30, 40, 60)
#: The widths for a clean function on rough positions (the relief of a faceted mesh's samples or
#: a scan, below the noise the positions are denoised for); wider ones changed little there
#: (benchmarks/RESULTS.md, "Rough positions").
RELIEF_SCALES = (10, 15, 20, 30)
#: The rule's constants: the variances a difference must exceed to count as bias, and the
#: variances charged to a width's own estimate (chosen on benchmarks/real_shapes.py).
STENCIL_PENALTY = (4.0, 2.0)
#: The weights' temperatures: of the reference variance (a share of the least criterion), then
#: over the widths (a share of that variance); 0: all on the least criterion. Chosen on
#: benchmarks/real_shapes.py.
STENCIL_SOFTNESS = (0.1, 1.0)
#: Neighbours over which the noise and the criterion are averaged, and how many times.
STENCIL_AVERAGE = (30, 2)
#: The share of a width's squared slope error that turns the gradient out of its plane (module docstring).
TILT_SHARE = 0.5
#: Rows of the blocks of the widths' gradients and of the rule.
_CHUNK = 8192
#: Neighbour entries (rows x widest width) of the ladder's build blocks: each block makes a few
#: hundred vector steps per width, and larger blocks spend less of the workers' time between them
#: (benchmarks/RESULTS.md, section 6, "Row blocks").
_LADDER_ENTRIES = 2**19
#: Bytes of the widths' gradients of the functions the rule takes in one pass.
_SELECT_BYTES = 512 * 2**20
_TINY = np.finfo(np.float64).tiny


@dataclass
class StencilLadder:
    """Gradient stencils of one pose at several widths, and what the rule needs of them.

    Parameters
    ----------
    idx : ndarray, shape (n, K)
        Nearest neighbours, nearest first (K the widest scale).
    scales : tuple of int
        The widths.
    frames : ndarray, shape (n, S, 3, 3)
        Per width, the tangent frame of the quadratic height fit to the point's first k
        neighbours (made in the smallest width's frame, which the smallest width keeps).
    offsets : ndarray, shape (2, n, K)
        The neighbours' coordinates (u, then v) in the smallest width's tangent plane, in units
        of the RMS radius of all K (float32: they are large; the fits are made on these rounded
        coordinates, so the maps annihilate their quadratics to float64 rounding).
    maps : ndarray, shape (n, S, 2, 6)
        Per width, the tangent gradient in that width's frame as a map of the moments
        ``f(p) e_0 + sum_{j<k} x_j f(q_j)`` of the quadratic design rows ``x_j = [1, u, v, u^2,
        u v, v^2]`` over ``offsets``: the widths' fits are sums over nested runs of neighbours,
        mapped, with no (n, 2, k) weights kept per width (:meth:`StencilLadder.weights`).
    power : ndarray, shape (n, S)
        ``|W_k|^2`` per point and width, per length squared.
    residual : scipy.sparse.csr_matrix, shape (n, n)
        The standardised residual of each point's quadratic fit at the smallest width.
    height_variance : ndarray, shape (n, S)
        Per width, the residual variance of the quadratic height fit through the point (per
        neighbour beyond its five coefficients; a length squared): the relief the width's plane
        follows (:meth:`StencilLadder.relief` averages it).
    average : RowBlockMatrix, shape (n, n)
        Mean over each point and its ``STENCIL_AVERAGE[0]`` nearest neighbours, on values in
        the order ``order`` (its products on the workers).
    order : ndarray, shape (n,), optional
        The point at each position of ``average``'s order (None: the points' own).
    """

    idx: np.ndarray
    scales: tuple
    frames: np.ndarray
    offsets: np.ndarray
    maps: np.ndarray
    power: np.ndarray
    residual: sp.csr_matrix
    height_variance: np.ndarray
    average: RowBlockMatrix
    order: np.ndarray | None = None
    _relief: np.ndarray | None = field(default=None, repr=False)

    def relief(self) -> np.ndarray:
        """``height_variance`` (n, S) after the neighbour means f's noise takes; made on first use
        (only the whole gradient's rule charges the planes' tilt), then kept."""
        if self._relief is None:
            self._relief = self.neighbour_mean(self.height_variance)
        return self._relief

    def neighbour_mean(self, values: np.ndarray, rounds: int = STENCIL_AVERAGE[1]) -> np.ndarray:
        """``values`` (n, m) after ``rounds`` neighbour means, in the points' own order."""
        local = values if self.order is None else values[self.order]
        for _ in range(rounds):
            local = self.average @ local
        if self.order is None:
            return local
        out = np.empty_like(local)
        out[self.order] = local
        return out

    def weights(self, s: int) -> np.ndarray:
        """The stencil of the width ``scales[s]``, expanded.

        Parameters
        ----------
        s : int
            The width's position in ``scales``.

        Returns
        -------
        ndarray, shape (n, 2, k + 1)
            Weights of the tangent gradient in that width's frame on the point and its first k
            neighbours, per length.

        Examples
        --------
        >>> import numpy as np
        >>> from eigengrad import neighbors
        >>> u, v = np.meshgrid(np.arange(10.0), np.arange(10.0))
        >>> p = np.c_[u.ravel(), v.ravel(), np.zeros(100)]
        >>> ladder = stencil_ladder(p, np.broadcast_to(np.eye(3), (100, 3, 3)), neighbors.knn(p, 20)[1])
        >>> w = ladder.weights(1)  # 15 neighbours
        >>> w.shape, bool(np.abs(w.sum(axis=2)).max() < 1e-5)  # constants have no gradient
        ((100, 2, 16), True)
        """
        k = self.scales[s]
        u, v = (self.offsets[c, :, :k].astype(np.float64) for c in range(2))
        design = np.stack([np.ones_like(u), *quadratic_columns(u, v)[1:]], axis=1)  # (n, 6, k)
        maps = self.maps[:, s]
        return np.concatenate([maps[:, :, :1], np.matmul(maps, design)], axis=2)


def stencil_ladder(points: np.ndarray, frames: np.ndarray, neighbor_idx: np.ndarray,
                   scales=STENCIL_SCALES, order: np.ndarray | None = None) -> StencilLadder:
    """Build the stencils of :class:`StencilLadder` for a pose.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions of the fits (a pose, or its positions with the noise taken out).
    frames : ndarray, shape (n, 3, 3)
        The tangent frames at the smallest width (those of the rest of the estimate), in which
        every width's quadratics are fitted: one design serves all widths, and a wider width's
        gradient is mapped from that chart to its own fitted plane.
    neighbor_idx : ndarray, shape (n, K)
        Nearest neighbours, nearest first; widths above K are dropped.
    scales : sequence of int, optional
        Widths, ascending, each at least 6.
    order : ndarray, shape (n,), optional
        A spatial order of the points (a k-d tree's ``indices``), in which the neighbour means
        run: neighbours close in memory make the sparse products several times faster.

    Returns
    -------
    StencilLadder

    Examples
    --------
    >>> from eigengrad import neighbors, shapes
    >>> v, _ = shapes.icosphere(3)
    >>> idx = neighbors.knn(v, 30)[1]
    >>> ladder = stencil_ladder(v, neighbors.tangent_frames(v, idx[:, :10]), idx)
    >>> ladder.scales, ladder.offsets.shape, ladder.maps.shape, ladder.frames.shape
    ((10, 15, 20, 30), (2, 642, 30), (642, 4, 2, 6), (642, 4, 3, 3))
    """
    n, width = neighbor_idx.shape
    scales = tuple(int(k) for k in scales if k <= width)
    K = scales[-1]
    offsets = np.empty((2, n, K), np.float32)
    maps = np.empty((n, len(scales), 2, 6))
    frames_at = np.empty((n, len(scales), 3, 3))
    power = np.empty((n, len(scales)))
    residual = np.empty((n, scales[0] + 1))
    height_variance = np.empty((n, len(scales)))
    eye = np.eye(2)

    def block(lo, hi):
        rows = slice(lo, hi)
        base = frames[rows]
        # Every fit in the smallest width's frame: one design for all widths, whose normal
        # matrices are sums over nested runs of neighbours. Neighbours first, the batch last.
        u, v, height = tangent_offsets(points, frames, neighbor_idx[:, :K], rows, dims=3)  # (K, r)
        residual[rows] = fit_residual_weights(u[:scales[0]], v[:scales[0]])
        radius = np.sqrt(np.cumsum(u * u + v * v, axis=0) / np.arange(1, K + 1)[:, None])
        unit = rms_radius(u, v)
        # The fits' coordinates as kept (float32): the maps then annihilate the stored design's
        # quadratics to float64 rounding. Read back in C order: the offsets come Fortran-ordered
        # (gathered by a transposed index), and the normal sums over runs of neighbours are 3.5x
        # slower so.
        offsets[0, rows] = (u / unit).T
        offsets[1, rows] = (v / unit).T
        columns = quadratic_columns(*(np.ascontiguousarray(offsets[c, rows].T, dtype=np.float64) for c in range(2)))
        gram = np.zeros((6, 6, hi - lo))
        gram[0, 0] = 1.0  # the point itself samples (0, 0)
        moment = np.zeros((6, hi - lo))  # the design against the heights (the point's is 0)
        squares = np.cumsum(height * height, axis=0)
        linear = np.zeros((6, 2, hi - lo))
        linear[1, 0] = linear[2, 1] = 1.0
        done = 0
        for s, k in enumerate(scales):
            gram += quadratic_normal_sums(columns, done, k)
            moment += quadratic_moments(columns, height, done, k)
            done = k
            # To the width's own unit radius (the fits of the paper's scaling, conditioned alike).
            scale = np.where(radius[k - 1] > 0, radius[k - 1], 1.0)
            c = unit / scale
            d = np.stack([np.ones_like(c), c, c, c * c, c * c, c * c])
            normal_matrix = gram * d[:, None] * d[None, :]
            plane_matrix = add_fit_ridge(normal_matrix[1:, 1:].copy())
            # The coefficient maps (6, 2, r), per length; the maps of the gradient to the width's
            # plane act on them.
            solution = batched_spd_solve(add_fit_ridge(normal_matrix), linear) / scale
            # The quadratic height fit through the point (no constant), and its residual's variance.
            height_moments = d[1:] * moment[1:]
            coef = batched_spd_solve(plane_matrix, height_moments[:, None, :])[:, 0]
            # The residual's sum of squares is |h|^2 - c . X^T h at the normal equations' solution.
            fitted = np.einsum("ar,ar->r", coef, height_moments)
            height_variance[rows, s] = np.maximum(squares[k - 1] - fitted, 0.0) / (k - 5)
            if s:
                # The plane of that fit: slopes (a, b), tangents (1, 0, a) and (0, 1, b); the
                # gradient of the surface f is [X_u X_v] G^-1 (f_u, f_v) with G = I + (a, b)(a, b)^T,
                # in the plane's frame.
                slope = (coef[:2] / scale).T  # (r, 2)
                normal = np.concatenate([-slope, np.ones((slope.shape[0], 1))], axis=1)
                normal /= np.linalg.norm(normal, axis=1, keepdims=True)
                t1 = -normal[:, 0, None] * normal
                t1[:, 0] += 1.0
                t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
                frame = np.stack([t1, np.cross(normal, t1), normal], axis=2)  # in the base frame
                tangents = np.concatenate([np.broadcast_to(eye, slope.shape + (2,)), slope[:, None, :]], axis=1)
                metric_inverse = eye - slope[:, :, None] * slope[:, None, :] / (1.0 + np.sum(slope ** 2, axis=1))[
                    :, None, None]
                to_plane = np.moveaxis(np.matmul(np.swapaxes(frame[:, :, :2], 1, 2), np.matmul(tangents, metric_inverse)),
                                       0, -1)  # (2, 2, r)
                solution = np.stack([to_plane[t, 0] * solution[:, 0] + to_plane[t, 1] * solution[:, 1]
                                     for t in range(2)], axis=1)
                frames_at[rows, s] = np.matmul(base, frame)
            else:
                frames_at[rows, s] = base
            # On the moments of the design in the unit radius of all K neighbours (d rescales).
            solution *= d[:, None]
            maps[rows, s] = np.moveaxis(solution, -1, 0).swapaxes(1, 2)
            # |W|^2 of the weights W = maps @ x_j over the point and its k neighbours.
            power[rows, s] = np.einsum("atr,abr,btr->r", solution, gram, solution)

    over_row_blocks(n, block, max(1024, _LADDER_ENTRIES // K))
    near = neighbor_idx[:, :min(STENCIL_AVERAGE[0], width)]
    if order is not None:
        order = np.asarray(order, dtype=np.int64)
        near = neighbours_in_order(near, order)[1]
    return StencilLadder(neighbor_idx[:, :K], scales, frames_at, offsets, maps, power,
                         stencil_matrix(residual, neighbor_idx[:, :scales[0]]), height_variance, RowBlockMatrix(averaging_matrix(near)),
                         order)


def ladder_gradients(ladder: StencilLadder, values: np.ndarray) -> np.ndarray:
    """Gradients of ``values`` at every width of the ladder, each in its own plane.

    Parameters
    ----------
    ladder : StencilLadder
    values : ndarray, shape (n, m)

    Returns
    -------
    ndarray, shape (n, S, 3, m)
        Ambient vectors, f's units per length.

    Examples
    --------
    The gradient of a linear function is the same at every width:

    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = np.meshgrid(np.arange(20.0), np.arange(20.0))
    >>> p = np.c_[u.ravel(), v.ravel(), np.zeros(400)]
    >>> idx = neighbors.knn(p, 20)[1]
    >>> ladder = stencil_ladder(p, np.broadcast_to(np.eye(3), (400, 3, 3)), idx)
    >>> g = ladder_gradients(ladder, (3 * p[:, 0] - p[:, 1])[:, None])
    >>> bool(np.allclose(g[..., 0], [3.0, -1.0, 0.0], atol=1e-4))
    True
    """
    n, m = values.shape
    out = np.empty((n, len(ladder.scales), 3, m))

    starts = np.r_[0, ladder.scales[:-1]]
    columns = np.ascontiguousarray(values.T)

    def block(lo, hi):
        rows = slice(lo, hi)
        u, v = (ladder.offsets[c, rows].astype(np.float64) for c in range(2))  # (r, K)
        for j, f in enumerate(columns):
            near = f[ladder.idx[rows]]
            uf, vf = u * near, v * near
            # The moments over the runs of neighbours between widths, then summed up to each.
            moments = np.cumsum(np.stack([np.add.reduceat(x, starts, axis=1)
                                          for x in (near, uf, vf, u * uf, u * vf, v * vf)], axis=2), axis=1)
            moments[:, :, 0] += f[rows, None]  # (r, S, 6)
            tangent = np.einsum("rsta,rsa->rst", ladder.maps[rows], moments)
            out[rows, :, :, j] = np.einsum("rsdt,rst->rsd", ladder.frames[rows, :, :, :2], tangent)

    over_row_blocks(n, block, _CHUNK)
    return out


def select_stencil(ladder: StencilLadder, values: np.ndarray, penalty: tuple = STENCIL_PENALTY,
                   softness: tuple | None = None, shrink: bool = True, base: np.ndarray | None = None):
    """The residual's gradient at each point's width by the Goldenshluger-Lepski rule (module docstring).

    Parameters
    ----------
    ladder : StencilLadder
    values : ndarray, shape (n, m)
        The residuals.
    penalty : (float, float), optional
        The rule's ``a`` and ``b``.
    softness : (float, float), optional
        The temperatures (default ``STENCIL_SOFTNESS``); ``(0, 0)``: the rule's minimum alone.
    shrink : bool, optional
        Keep the residual in its Wiener share (the default); False keeps it whole (a residual
        that is all signal: a clean function on clean positions).
    base : ndarray, shape (n, m), optional
        What the residuals are added to (the low-pass reconstruction). Its gradient is fitted
        over the same widths and planes, the rule ranks the sums' fits, each width charged its
        plane's tilt as well, and the gradient returned is the sum's.

    Returns
    -------
    gradient : ndarray, shape (n, 3, m)
        Ambient gradients: the fits' weighted mean times the share kept (plus the base's
        weighted fits, where given).
    normal : ndarray, shape (n, 3, m)
        The unit normal of the plane the gradient lies in: the fits' normals, weighted as the fits.
    width : ndarray, shape (n, m)
        int, the neighbours of the stencil the rule ranks first, 0 where the residual is
        dropped (its share kept is 0).
    kept : ndarray, shape (n, m)
        The share of the residual kept, in [0, 1]: the weighted fit's Wiener share.

    Examples
    --------
    A clean linear residual keeps the paper's ten neighbours; pure noise is dropped at most points:

    >>> import numpy as np
    >>> from eigengrad import neighbors
    >>> u, v = np.meshgrid(np.arange(30.0), np.arange(30.0))
    >>> p = np.c_[u.ravel(), v.ravel(), np.zeros(900)]
    >>> ladder = stencil_ladder(p, np.broadcast_to(np.eye(3), (900, 3, 3)), neighbors.knn(p, 60)[1])
    >>> _, _, width, _ = select_stencil(ladder, (p[:, 0] - 2 * p[:, 1])[:, None])
    >>> int(np.median(width))
    10
    >>> g, _, width, kept = select_stencil(ladder, np.random.default_rng(0).standard_normal((900, 1)))
    >>> bool(np.mean(width == 0) > 0.5), bool(np.median(kept) < 0.1)
    (True, True)
    """
    n, m = values.shape
    stacks = 2 if base is not None and shrink else 1  # the residual's fits beside the whole's
    per_pass = max(1, _SELECT_BYTES // (8 * 3 * n * len(ladder.scales) * stacks))
    if m > per_pass:
        # Each function's result is its own: a few at a time keep the widths' gradients (n, S, 3, m)
        # within _SELECT_BYTES a pass, and the rule's arrays, which scale with them, bounded too.
        parts = [select_stencil(ladder, values[:, lo:lo + per_pass], penalty, softness, shrink,
                                None if base is None else base[:, lo:lo + per_pass])
                 for lo in range(0, m, per_pass)]
        return tuple(np.concatenate([part[i] for part in parts], axis=-1) for i in range(4))
    noise = ladder.neighbour_mean((ladder.residual @ values) ** 2)
    variance = ladder.power[:, :, None] * noise[:, None, :]  # (n, S, m)
    charged_variance = variance
    if base is None:
        ranked = g = ladder_gradients(ladder, values)  # (n, S, 3, m)
    else:
        # The residual's own fits only where its share is read from them.
        g = ladder_gradients(ladder, values) if shrink else None
        ranked = ladder_gradients(ladder, base + values)
        widest = ranked[:, -1]
        slope = ladder.neighbour_mean(np.einsum("ndm,ndm->nm", widest, widest))
        tilt = ladder.power * ladder.relief()  # (n, S)
        charged_variance = variance + TILT_SHARE * tilt[:, :, None] * slope[:, None, :]
    cb, cv = penalty
    S = len(ladder.scales)
    reference, fits = STENCIL_SOFTNESS if softness is None else softness
    # What each point's rows alone decide runs in row blocks on the workers; the neighbour means
    # between the steps couple the rows.
    criterion = np.empty((n, S, m))

    def criteria(rows):
        for s in range(S):
            bias = np.zeros((rows.stop - rows.start, m))
            for j in range(s):
                d = ranked[rows, s] - ranked[rows, j]
                bias = np.maximum(bias, np.einsum("nim,nim->nm", d, d) - cb * charged_variance[rows, j])
            criterion[rows, s] = bias + cv * charged_variance[rows, s]

    _over_rows(n, criteria)
    flat = ladder.neighbour_mean(criterion.reshape(n, -1)).reshape(n, S, m)
    # The temperatures are shares of the fits' charged variance b V_k, weighted as the fits are
    # at a share of the least criterion: near the best fit's, and continuous in the data.
    reference_temperature = reference * flat.min(axis=1)
    sharp = not np.any(reference_temperature > 0)
    charged = np.empty((n, m))

    def charges(rows):
        charged[rows] = cv * np.einsum("nsm,nsm->nm", _weights(flat[rows], reference_temperature[rows], sharp),
                                       charged_variance[rows])

    _over_rows(n, charges)
    fit_temperature = fits * charged
    sharp = not np.any(fit_temperature > 0)
    fit_weight, gradient, normal = np.empty((n, S, m)), np.empty((n, 3, m)), np.empty((n, 3, m))
    fit = gradient if base is None else np.empty((n, 3, m))  # the residual's
    fit_power, fit_noise = np.empty((n, m)), np.empty((n, m))
    choice = np.empty((n, m), dtype=np.int64)

    def weighted(rows):
        fit_weight[rows] = _weights(flat[rows], fit_temperature[rows], sharp)
        choice[rows] = np.argmin(flat[rows], axis=1)
        gradient[rows] = np.einsum("nsm,nsdm->ndm", fit_weight[rows], ranked[rows])
        normal[rows] = np.einsum("nsm,nsd->ndm", fit_weight[rows], ladder.frames[rows, :, :, 2])
        normal[rows] /= np.linalg.norm(normal[rows], axis=1, keepdims=True)
        if shrink:
            if base is not None:
                fit[rows] = np.einsum("nsm,nsdm->ndm", fit_weight[rows], g[rows])
            fit_power[rows] = np.einsum("ndm,ndm->nm", fit[rows], fit[rows])
            fit_noise[rows] = np.einsum("nsm,nsm->nm", fit_weight[rows], variance[rows])

    _over_rows(n, weighted)
    if shrink:
        fit_power, fit_noise = (ladder.neighbour_mean(x) for x in (fit_power, fit_noise))
        kept = np.clip(1.0 - np.divide(fit_noise, fit_power, out=np.ones_like(fit_power), where=fit_power > 0),
                       0.0, 1.0)
        gradient = kept[:, None, :] * fit if base is None else gradient - (1.0 - kept[:, None, :]) * fit
    else:
        kept = np.ones((n, m))
    width = np.where(kept > 0, np.asarray(ladder.scales)[choice], 0)
    return gradient, normal, width, kept


def _over_rows(n: int, work) -> None:
    """``work(rows)`` over slices of ``n`` rows on the workers (:func:`over_row_blocks`)."""
    over_row_blocks(n, lambda lo, hi: work(slice(lo, hi)), _CHUNK)


def _weights(criterion: np.ndarray, temperature: np.ndarray, sharp: bool) -> np.ndarray:
    """Weights over the candidates (axis 1) ``exp(-(C_s - C_min) / T)``, normalised; all on the
    least criterion where ``sharp`` (every ``T`` of the call, over all rows, is 0)."""
    low = criterion.min(axis=1, keepdims=True)
    if sharp:
        return (criterion == low) / np.sum(criterion == low, axis=1, keepdims=True)
    w = np.exp(-(criterion - low) / np.maximum(temperature, _TINY)[:, None, :])
    return w / w.sum(axis=1, keepdims=True)
