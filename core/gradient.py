"""Eigen-gradients (paper section 3.2, Steps 1 to 3).

Step 1: ``alpha_i = <f, phi_i>_D``; ``V = [e^{t lambda_i / 2} alpha_i]`` (first K1 entries).
Step 2: embed every point as ``Phi(x) = [e^{-t lambda_i / 2} phi_i(x)]`` (first K2 entries).
Step 3: at each point fit the tangent planes of its k neighbours in R^3 and in the eigenspace,
project V on the latter, estimate ``D Phi`` by least squares and pull the projection back.

Two estimators of Step 3 are offered:

- ``method="paper"``: the paper's pull-back, ``|v_x| u_x / (C |u_x|)`` with
  ``C = sqrt(2 t (4 pi t)^{d/2})`` (Theorem 3.2).
- ``method="chain"``: ``F(y) = V . y`` is linear on the eigenspace, so by the chain rule the
  gradient is ``D Phi^T V``. ``Phi . V`` is the low-pass reconstruction
  ``sum_{i<K1} alpha_i phi_i``; ``D Phi`` is estimated to second order, by a least-squares
  quadratic over each point's neighbours in its tangent plane, and contracted with V, which is
  the same as the linear part of a quadratic fit of the reconstruction. It needs neither t nor
  C, and K2 does not enter.

``benchmarks/RESULTS.md`` compares the two; the default is the more accurate.

The scale: an explicit ``n_function=K1`` gives the gradient of the K1-term reconstruction (the
paper's smoothing). Without it (``"adaptive"``, the default of ``method="chain"``) K1 and the
part of f beyond the reconstruction that is kept are inferred from the noise in f
(:mod:`eigengrad.scale`): clean data keep the quadratic fit of f itself, noisy data its
reconstruction.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from . import validation
from .geometry_noise import GeometryNoise, denoised_positions, estimate_geometry_noise
from .laplacian import PointGeometry, point_geometry
from .neighbors import (
    knn,
    mean_spacing,
    mesh_ring_neighbours,
    mesh_stencil_weights,
    neighbours_in_order,
    offset_frames,
    project_to_frames,
    quadratic_fit_weights,
    tangent_offsets,
)
from .normals import mesh_frames
from .scale import (
    NOISE_SAMPLE,
    SMOOTHING_ROUNDS,
    ScaleEstimate,
    averaged,
    averaging_matrix,
    choose_n_function,
    coefficient_variance,
    fit_residual_weights,
    noise_sd,
    select_smoothing,
    smoothed,
    smoothing_noise_ratios,
    stencil_matrix,
)
from .solvers.threads import RowBlockMatrix, over_row_blocks, with_limited_blas
from .spectrum import points_hash
from .stencil_scale import RELIEF_SCALES, STENCIL_AVERAGE, STENCIL_SCALES, StencilLadder, select_stencil, stencil_ladder

__all__ = ["eigen_gradient", "eigen_gradient_magnitude", "estimate_noise", "infer_scale", "adaptive_reconstruction",
           "adaptive_gradient", "gradient_and_scale",
           "pose_neighbourhoods", "neighbour_count", "DEFAULT_METHOD", "METHODS", "DEFAULT_T_FACTOR", "PAPER_K",
           "ADAPTIVE_K", "WIDE_FIT_NOISE", "wide_fit_share"]

METHODS = ("chain", "paper")
DEFAULT_METHOD = "chain"
#: The paper's diffusion time ``t = 30 d0^2``.
DEFAULT_T_FACTOR = 30.0
#: Neighbours of the fits with an explicit K1 or ``method="paper"``: the paper's k.
PAPER_K = 10
#: Neighbours of the adaptive default's stencils, smoothing and noise estimate where f is noisy:
#: the wider fit averages the noise at little cost in bias (chosen on benchmarks/real_shapes.py;
#: benchmarks/RESULTS.md section 6).
ADAPTIVE_K = 15
#: Relative noise of f (its sd over its range) across which the adaptive default's fits widen
#: from PAPER_K to ADAPTIVE_K neighbours: between what a quadratic fit leaves of clean data and
#: the smallest noise of benchmarks/real_shapes.py (benchmarks/RESULTS.md section 6).
WIDE_FIT_NOISE = (1e-3, 5e-3)
_CHUNK = 16384
#: Rows per block of the stencils' fits (their batch-last arrays fit the caches).
_FIT_CHUNK = 8192
#: Fewest neighbours for the tangent-plane fits of each method.
MIN_K = {"chain": 5, "paper": 3}
_MIN_K_WHY = {"chain": "a quadratic through the point has 5 more unknowns",
              "paper": "the 2 x 2 map D Phi needs more than 2 offsets"}


def neighbour_count(k):
    """``k`` as given, or the paper's :data:`PAPER_K` for None: the fits with K1 given, the
    critical points' fans and the Jacobi sets' test (the adaptive default decides its own per
    function, :func:`wide_fit_share`).

    Parameters
    ----------
    k : int or None
        The neighbour count a caller gave (checked where it is used), or None.

    Returns
    -------
    int or the given k

    Examples
    --------
    >>> neighbour_count(None), neighbour_count(12)
    (10, 12)
    """
    return PAPER_K if k is None else k


def pose_neighbourhoods(basis, k: int, points=None) -> tuple[PointGeometry, np.ndarray]:
    """Geometry (neighbours, tangent frames) of the pose to work on and its k-NN indices.

    ``points=None`` is the basis' own pose; a deformed pose of the same shape (same number of
    points) gets its own neighbourhoods, kept on the basis for the next call with that pose.
    A mesh basis' neighbourhoods follow the mesh (:func:`_mesh_pose`).

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    k : int
        Neighbours per point.
    points : array_like, shape (n, 3), optional
        Positions of a deformed pose; default the basis' own.

    Returns
    -------
    geometry : PointGeometry
        The pose's points, tree, spacing and tangent frames.
    idx : ndarray, shape (n, k) or (n, w)
        Neighbour indices (a mesh's ring neighbours may be wider than k).

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> geom, idx = eg.gradient.pose_neighbourhoods(basis, 10, points=2 * p)
    >>> idx.shape, bool(np.allclose(geom.points, 2 * p))
    ((600, 10), True)
    """
    geom = _pose_geometry(basis, points)
    k = validation.check_k(k, geom.points.shape[0])
    if basis.faces is not None:
        return _mesh_pose(geom, basis.faces, k)
    return geom, _pose_knn(geom, k)


def _pose_knn(geom: PointGeometry, k: int) -> np.ndarray:
    """The k nearest neighbours (n, k) of a pose's points, kept on its geometry: the first k of
    a wider set already found there (the geometry's own, the stencil ladder's), else a query of
    its tree."""
    if k == geom.knn_idx.shape[1]:
        return geom.knn_idx
    idx = geom.cache.get(("knn", k))
    if idx is not None:
        return idx
    first = geom.knn_idx.shape[1]
    if k < first:
        idx = np.ascontiguousarray(geom.knn_idx[:, :k])
    elif geom.more_idx is not None and k <= first + geom.more_idx.shape[1]:
        idx = np.hstack([geom.knn_idx, geom.more_idx[:, :k - first]])
    else:
        wider = [key[1] for key in geom.cache if isinstance(key, tuple) and key[0] == "knn" and key[1] > k]
        idx = np.ascontiguousarray(geom.cache[("knn", min(wider))][:, :k]) if wider else knn(geom.points, k, geom.tree)[1]
    geom.cache[("knn", k)] = idx
    return idx


def _pose_geometry(basis, points) -> PointGeometry:
    """The point geometry of the basis' own pose (``points=None``) or of a deformed pose."""
    if points is None:
        geom = basis.geometry
    else:
        p = validation.check_points(points, "points")
        if p.shape != basis.points.shape:
            raise ValueError(
                f"points (a deformed pose) must have the basis' shape {basis.points.shape}, got {p.shape}")
        key = points_hash(p)
        cached = basis.pose_cache
        if cached is not None and cached[0] == key:
            geom = cached[1]
        else:
            geom = point_geometry(p, allow_duplicates=basis.faces is not None)
            basis.pose_cache = (key, geom)
    return geom


def _mesh_pose(geom: PointGeometry, faces: np.ndarray, k: int, idx: np.ndarray | None = None):
    """A mesh pose's own neighbourhoods: neighbours along its rings, frames across its faces'
    normals, and its gradient stencils (:func:`eigengrad.neighbors.mesh_stencil_weights`) kept
    with the geometry for the fits; built once per pose and k.

    3-D nearest neighbours and their fitted planes reach across a mesh's thin parts and tilt
    where it is coarse for its curvature (benchmarks/RESULTS.md, "Mesh bases").
    """
    key = ("mesh pose", k)
    cached = geom.cache.get(key)
    if cached is not None:
        return cached
    if idx is None:
        idx = mesh_ring_neighbours(geom.points, faces, k, geom.tree)
    frames = mesh_frames(geom.points, faces, idx)
    first = idx[:, :geom.knn_idx.shape[1]]
    mesh_geom = PointGeometry(geom.points, geom.tree,
                              np.linalg.norm(geom.points[first] - geom.points[:, None, :], axis=2), first,
                              frames, geom.d0)
    mesh_geom.cache[("chain", idx.shape[1])] = mesh_stencil_weights(geom.points, faces, frames, idx)
    mesh_geom.cache[key] = (mesh_geom, idx)
    geom.cache[key] = (mesh_geom, idx)
    return mesh_geom, idx


def _neighbourhoods(basis, k: int, points, smooth_geometry, k2: int, method: str) -> tuple[PointGeometry, np.ndarray]:
    """:func:`pose_neighbourhoods`, with the method's smallest k checked and the geometry's noise handled.

    ``smooth_geometry=True``: the tangent planes and offsets come from the pose's low-pass
    reconstruction from the first K2 eigenvectors (the paper's projection of M onto its K2
    lowest modes), while the neighbours stay those of the pose itself. ``False``: from the pose
    as it is. ``None`` (the default): from the pose with its noise taken out as much as the
    noise calls for (:func:`eigengrad.geometry_noise.denoised_positions`, with the noise from
    :func:`eigengrad.estimate_geometry_noise`); clean positions, and a mesh's vertices, are used
    as they are.
    """
    if smooth_geometry is not None:
        if not isinstance(smooth_geometry, (bool, np.bool_)):
            raise ValueError(f"smooth_geometry must be None (adapt to the noise in the positions), True or "
                             f"False, got {smooth_geometry!r}")
        smooth_geometry = bool(smooth_geometry)
    geom, idx = pose_neighbourhoods(basis, k, points)
    if idx.shape[1] < MIN_K[method]:
        raise ValueError(f"k must be at least {MIN_K[method]} for method={method!r} "
                         f"({_MIN_K_WHY[method]}), got {idx.shape[1]}")
    # A mesh's vertices are kept under the default: on a coarse mesh the surface's own shape
    # between neighbouring vertices cannot be told from noise (benchmarks/RESULTS.md).
    if smooth_geometry is False or (smooth_geometry is None and basis.faces is not None):
        return geom, idx
    if smooth_geometry is None:
        noise = pose_geometry_noise(basis, points)
        if noise.clean:
            return geom, idx
    key = ("smoothed", smooth_geometry is None, k, k2)
    cached = geom.cache.get(key)
    if cached is not None:
        return cached
    lowpass = basis.reconstruct(geom.points, k2)
    smooth = lowpass if smooth_geometry else denoised_positions(geom.points, lowpass, noise.sd, idx)
    if basis.faces is not None:
        out = _mesh_pose(PointGeometry(smooth, geom.tree, geom.knn_dist, geom.knn_idx, geom.frames, geom.d0),
                         basis.faces, k, idx)
    else:
        out = (PointGeometry(smooth, geom.tree, geom.knn_dist, geom.knn_idx, _frames_in_blocks(smooth, idx), geom.d0),
               idx)
    geom.cache[key] = out
    return out


def _frames_in_blocks(points: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """:func:`~eigengrad.neighbors.tangent_frames` of ``points`` (n, 3) over ``idx`` (n, k), in
    row blocks on the workers."""
    frames = np.empty((points.shape[0], 3, 3))

    def block(lo, hi):
        frames[lo:hi] = offset_frames(points[idx[lo:hi]] - points[lo:hi, None, :])

    over_row_blocks(points.shape[0], block, _FIT_CHUNK)
    return frames


def pose_geometry_noise(basis, points=None) -> GeometryNoise:
    """The noise :func:`eigengrad.estimate_geometry_noise` finds in the positions of a basis'
    pose (``points=None``: its own), kept with the pose's geometry; the default
    ``smooth_geometry=None`` of the eigen-gradient takes it out of the positions.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad.shapes import sample_sphere
    >>> p = sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> pose_geometry_noise(basis).clean
    True
    """
    geom = _pose_geometry(basis, points)
    noise = geom.cache.get("geometry noise")
    if noise is None:
        noise = estimate_geometry_noise(geom.points, tree=geom.tree)
        geom.cache["geometry noise"] = noise
    return noise


def _resolve_t(t, geom: PointGeometry, idx: np.ndarray, lam_max: float) -> float:
    if t is None:
        d = np.linalg.norm(geom.points[idx] - geom.points[:, None, :], axis=2)
        t = DEFAULT_T_FACTOR * mean_spacing(d) ** 2
    t = validation.check_positive(t, "t")
    # V holds e^{t lambda / 2}; past about e^700 it overflows float64.
    if 0.5 * t * lam_max > 700.0:
        raise ValueError(f"t={t:.3g} is too large for these eigenvalues (t * lambda_max / 2 = "
                         f"{0.5 * t * lam_max:.3g} overflows); use a smaller t or fewer eigenvectors")
    return t


def _prepare(basis, f, n_function, n_embed, k, points, method, smooth_geometry=None):
    validation.check_choice(method, METHODS, "method")
    a, single = validation.check_function(f, basis.n_points)
    k1, k2 = validation.check_counts(n_function, n_embed, basis.n_eigs)
    geom, idx = _neighbourhoods(basis, neighbour_count(k), points, smooth_geometry, k2, method)
    alpha = basis.eigenvectors[:, :k1].T @ (basis.areas[:, None] * a)  # (K1, m)
    return a, single, k1, k2, geom, idx, alpha


def _tangent_offsets(geom: PointGeometry, idx: np.ndarray, rows: slice) -> np.ndarray:
    """Neighbour offsets in the tangent plane of each point of ``rows``: (r, k, 2)."""
    p = geom.points
    return project_to_frames(p[idx[rows]] - p[rows][:, None, :], geom.frames[rows])


def _least_squares_2d(U: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Per-point least squares ``U g = rhs``: U (r, k, 2), rhs (r, k, m) -> g (r, 2, m)."""
    UtU = np.einsum("rki,rkj->rij", U, U)
    Utb = np.einsum("rki,rkm->rim", U, rhs)
    return np.linalg.solve(UtU, Utb)


def _to_ambient(frames: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """Tangent coordinates (r, 2, m) to 3-D vectors (r, m, 3)."""
    return np.swapaxes(np.matmul(frames[:, :, :2], g2), 1, 2)


def _chain_weights(geom: PointGeometry, idx: np.ndarray) -> np.ndarray:
    """(n, 2, k + 1) quadratic-fit gradient weights of the pose, kept on its geometry per k."""
    key = ("chain", idx.shape[1])
    weights = geom.cache.get(key)
    if weights is None:
        n = geom.points.shape[0]
        weights = np.empty((n, 2, idx.shape[1] + 1))

        def block(lo, hi):
            fit, scale = quadratic_fit_weights(*tangent_offsets(geom.points, geom.frames, idx, slice(lo, hi)), (1, 2))
            weights[lo:hi] = fit / scale[:, None, None]

        over_row_blocks(n, block, _FIT_CHUNK)
        geom.cache[key] = weights
    return weights


def _chain(basis, geom, idx, alpha, k1):
    recon = basis.eigenvectors[:, :k1] @ alpha  # (n, m): Phi . V
    n, m = recon.shape
    weights = _chain_weights(geom, idx)
    out = np.empty((n, m, 3))
    for lo in range(0, n, _CHUNK):
        rows = slice(lo, min(n, lo + _CHUNK))
        values = np.concatenate([recon[rows][:, None, :], recon[idx[rows]]], axis=1)
        out[rows] = _to_ambient(geom.frames[rows], np.matmul(weights[rows], values))
    return out


def _fit_residuals(geom: PointGeometry, idx: np.ndarray):
    """Sparse (r, n) standardised quadratic-fit residuals at r <= NOISE_SAMPLE points of the pose
    (every point of a smaller one, else evenly spread by index), kept on its geometry per k."""
    key = ("fit residual", idx.shape[1])
    op = geom.cache.get(key)
    if op is None:
        n = geom.points.shape[0]
        rows = np.arange(n) if n <= NOISE_SAMPLE else np.linspace(0, n - 1, NOISE_SAMPLE).astype(np.int64)
        weights = np.empty((rows.size, idx.shape[1] + 1))

        def block(lo, hi):
            weights[lo:hi] = fit_residual_weights(*tangent_offsets(geom.points, geom.frames, idx, rows[lo:hi]))

        over_row_blocks(rows.size, block, _FIT_CHUNK)
        op = geom.cache[key] = stencil_matrix(weights, idx[rows], rows)  # rows end at n - 1: (r, n)
    return op


def _apply(weights: np.ndarray, idx: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per-point stencils (n, [2,] k + 1) applied to values (n, m) at each point and its neighbours."""
    n = values.shape[0]
    out = np.empty(weights.shape[:-1] + values.shape[1:])
    for lo in range(0, n, _CHUNK):
        rows = slice(lo, min(n, lo + _CHUNK))
        stacked = np.concatenate([values[rows][:, None, :], values[idx[rows]]], axis=1)
        out[rows] = np.matmul(weights[rows], stacked) if weights.ndim == 3 else np.einsum(
            "rk,rkm->rm", weights[rows], stacked)
    return out


class _LocalOperators(NamedTuple):
    """A pose's gradient stencils as a sparse operator on values in the k-d tree's order of its
    points, where neighbours lie close in memory: the adaptive default's repeated products run
    1.5x to 4x faster than in the points' own order."""

    #: (n,) the point at each local position, and the local position of each point.
    order: np.ndarray
    inverse: np.ndarray
    #: (2n, n): rows 2i and 2i + 1 the tangent gradient at local position i (its products on the workers).
    both: RowBlockMatrix

    def gradient(self, values: np.ndarray) -> np.ndarray:
        """Tangent gradients (n, 2, m) of values (n, m) in the local order."""
        return (self.both @ values).reshape(-1, 2, values.shape[1])

    def neighbours(self, idx: np.ndarray) -> np.ndarray:
        """Neighbour indices (n, k) of the points as those of the local positions, in local positions."""
        return self.inverse[idx[self.order]]


class _Smoothing(NamedTuple):
    """What the smoothing's choice needs of a pose, in the order of its :class:`_LocalOperators`."""

    #: (n, n) the mean over each point and its neighbours (its products on the workers).
    average: RowBlockMatrix
    #: (n,) the noise power of the stencils per point under unit noise, averaged like the estimates.
    noise_power: np.ndarray
    #: (J,) each smoothing's noise ratios (:func:`eigengrad.scale.smoothing_noise_ratios`).
    c: np.ndarray
    d: np.ndarray


def _local_operators(geom: PointGeometry, idx: np.ndarray) -> _LocalOperators:
    """The :class:`_LocalOperators` of a pose for its k-NN ``idx``, kept on its geometry per k."""
    key = ("local operators", idx.shape[1])
    ops = geom.cache.get(key)
    if ops is None:
        weights = _chain_weights(geom, idx)
        n = idx.shape[0]
        order = np.asarray(geom.tree.indices, dtype=np.int64)
        inverse, local_idx = neighbours_in_order(idx, order)
        both = stencil_matrix(weights[order].reshape(2 * n, -1), np.repeat(local_idx, 2, axis=0),
                              np.repeat(np.arange(n), 2))
        ops = geom.cache[key] = _LocalOperators(order, inverse, RowBlockMatrix(both))
    return ops


def _fits_gradient(geom: PointGeometry, idx: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Gradients (n, m, 3) of values (n, m) by the pose's fits over its k-NN ``idx``, in its frames."""
    ops = _local_operators(geom, idx)
    return _to_ambient(geom.frames, ops.gradient(values[ops.order])[ops.inverse])


def _smoothing(geom: PointGeometry, idx: np.ndarray) -> _Smoothing:
    """The :class:`_Smoothing` of a pose for its k-NN ``idx``, kept on its geometry per k."""
    key = ("smoothing", idx.shape[1])
    out = geom.cache.get(key)
    if out is None:
        ops = _local_operators(geom, idx)
        weights = _chain_weights(geom, idx)
        average = RowBlockMatrix(averaging_matrix(ops.neighbours(idx)))
        power = averaged(np.einsum("nij,nij->n", weights, weights)[ops.order], average)
        out = geom.cache[key] = _Smoothing(average, power,
                                           *smoothing_noise_ratios(ops.gradient, average, order=ops.order))
    return out


def _stencil_ladder(basis, geom: PointGeometry, points, scales: tuple) -> StencilLadder:
    """The pose's gradient stencils at the widths ``scales``, over the pose's own nearest
    neighbours and ``geom``'s positions and frames; kept on ``geom``."""
    key = ("stencil ladder", scales)
    ladder = geom.cache.get(key)
    if ladder is None:
        pose = _pose_geometry(basis, points)
        ladder = geom.cache[key] = stencil_ladder(geom.points, geom.frames, _pose_knn(pose, _ladder_width(pose, scales)),
                                                  scales, order=pose.tree.indices)
    return ladder


def _ladder_width(pose: PointGeometry, scales: tuple) -> int:
    """Neighbours of the stencil ladder of the widths ``scales`` on a pose."""
    return min(pose.points.shape[0] - 1, max(max(scales), STENCIL_AVERAGE[0]))


def _adaptive(basis, f, k, points, n_embed, smooth_geometry):
    """The adaptive default (:mod:`eigengrad.scale`): the checked f, whether it was one function,
    the function differentiated F (n, m), the gradient (n, m, 3) and the ScaleEstimate.

    With ``k=None`` the fits span :data:`PAPER_K` neighbours where f is clean and :data:`ADAPTIVE_K`
    where it is noisy (a wider fit averages noise and costs bias), blended per function between
    the two by its relative noise (:func:`wide_fit_share`). The residual's gradient comes from
    the stencil ladder (:mod:`eigengrad.stencil_scale`) under noisy positions, and for the clean
    functions' part on rough ones (:attr:`~eigengrad.geometry_noise.GeometryNoise.rough`), where
    the reconstruction's gradient is fitted over the same widths; from the smoothings of
    :mod:`eigengrad.scale` otherwise.
    """
    a, single = validation.check_function(f, basis.n_points)
    _, k2 = validation.check_counts(None, n_embed, basis.n_eigs)
    noise = None if basis.faces is not None else pose_geometry_noise(basis, points)  # a mesh's vertices stay
    stencils = STENCIL_SCALES if noise is not None and not noise.clean else None
    if k is not None:
        F, g, est = _adaptive_at(basis, a, k, points, k2, smooth_geometry, stencils)
        return a, single, F, g, _one_function(est) if single else est
    share = wide_fit_share(basis, a, points, k2)
    # On rough positions a clean function's residual is fitted at each point's width too: the
    # planes of the nearest neighbours follow the relief (benchmarks/RESULTS.md, "Real shapes").
    narrow_stencils = RELIEF_SCALES if noise is not None and noise.clean and noise.rough else stencils
    parts = {}
    for count, columns in ((PAPER_K, share < 1.0), (ADAPTIVE_K, share > 0.0)):
        if columns.any():
            parts[count] = (columns, _adaptive_at(basis, a[:, columns], count, points, k2, smooth_geometry,
                                                  narrow_stencils if count == PAPER_K else stencils))
    if len(parts) == 1:
        F, g, est = next(iter(parts.values()))[1]
    else:
        if (parts[PAPER_K][1][2].stencil is None) != (parts[ADAPTIVE_K][1][2].stencil is None):
            # A clean function's stencils on rough positions beside a noisy one's smoothing: the
            # smoothed part's planes are its frames, its stencils its fits' neighbours.
            count = PAPER_K if parts[PAPER_K][1][2].stencil is None else ADAPTIVE_K
            columns, (Fc, gc, ec) = parts[count]
            frames = _neighbourhoods(basis, count, points, smooth_geometry, k2, "chain")[0].frames
            ec = dataclasses.replace(ec, stencil=np.full(Fc.shape[1], float(count)),
                                     normals=np.repeat(frames[:, None, :, 2], Fc.shape[1], axis=1))
            parts[count] = (columns, (Fc, gc, ec))
        F, g = np.zeros(a.shape), np.zeros(a.shape + (3,))
        normals = None
        for count, (columns, (Fc, gc, ec)) in parts.items():
            weight = share[columns] if count == ADAPTIVE_K else 1.0 - share[columns]
            F[:, columns] += weight * Fc
            g[:, columns] += weight[:, None] * gc
            if ec.normals is not None:
                normals = np.zeros(g.shape) if normals is None else normals
                normals[:, columns] += weight[:, None] * ec.normals
        # The estimate reported for a blended function is that of the fit with the larger share.
        est = _merged_estimates(parts[PAPER_K], parts[ADAPTIVE_K], share >= 0.5)
        if normals is not None:
            # Over the stencil ladder each width has its own planes: the blend goes in their mean.
            normals /= np.linalg.norm(normals, axis=2, keepdims=True)
            g -= np.einsum("nmd,nmd->nm", g, normals)[..., None] * normals
            est = dataclasses.replace(est, normals=normals)
    est = dataclasses.replace(est, neighbours=PAPER_K + share * (ADAPTIVE_K - PAPER_K))
    return a, single, F, g, _one_function(est) if single else est


def wide_fit_share(basis, a: np.ndarray, points=None, n_embed=None) -> np.ndarray:
    """Per function, the share of the adaptive default's fits over :data:`ADAPTIVE_K` neighbours
    (against :data:`PAPER_K`).

    0 on a mesh basis (its vertices are kept as they are); on a point cloud it rises from 0 to 1,
    in ``log`` of f's relative noise read at the paper's k on the positions as they are
    (:func:`estimate_noise` with the raw positions' frames), across
    :data:`WIDE_FIT_NOISE`: clean functions keep the narrower, less biased fit. Noise in the
    positions counts through f: its values at displaced points are noisy to the fits.

    Parameters
    ----------
    basis : SpectralBasis
    a : ndarray, shape (n, m)
        The functions.
    points : array_like, shape (n, 3), optional
        A deformed pose.
    n_embed : int, optional
        The eigenvectors of the low-pass residual the noise is read from (default all N).

    Returns
    -------
    ndarray, shape (m,)
        In [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(800, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=30)
    >>> noisy = p[:, 0] + 0.05 * np.random.default_rng(0).standard_normal(800)
    >>> wide_fit_share(basis, np.c_[p[:, 0], noisy]).tolist()
    [0.0, 1.0]
    """
    m = a.shape[1]
    if basis.faces is not None:
        return np.zeros(m)
    _, k2 = validation.check_counts(None, n_embed, basis.n_eigs)
    # Read on the positions as they are: denoised frames would cost a second denoising pass
    # (the fits' own width denoises again) and move the reading little.
    sigma = _noise_at(basis, a, PAPER_K, points, k2, smooth_geometry=False)
    spread = np.ptp(a, axis=0)
    rel = np.divide(sigma, spread, out=np.zeros_like(sigma), where=spread > 0)
    low, high = WIDE_FIT_NOISE
    return np.clip(np.log(np.maximum(rel, low / 10) / low) / np.log(high / low), 0.0, 1.0)


def _merged_estimates(narrow, wide, pick_wide: np.ndarray) -> ScaleEstimate:
    """One ScaleEstimate over all functions from those of two column sets ``(columns, (F, g,
    est))``: each function's from the wide fit where ``pick_wide``, else from the narrow one."""
    parts = [(columns, choose, est) for (columns, (_, _, est)), choose in ((narrow, ~pick_wide), (wide, pick_wide))]
    fields = {}
    for name in ("noise", "relative_noise", "n_function", "kept", "weights", "rounds", "stencil", "normals"):
        if getattr(parts[0][2], name) is None:  # both passes see the same positions
            fields[name] = None
            continue
        axis = 1 if name == "normals" else -1  # normals are (n, m, 3)
        first = np.moveaxis(np.asarray(getattr(parts[0][2], name)), axis, -1)
        out = np.zeros(first.shape[:-1] + pick_wide.shape, dtype=first.dtype)
        for columns, choose, est in parts:
            out[..., columns & choose] = np.moveaxis(np.asarray(getattr(est, name)), axis, -1)[..., choose[columns]]
        fields[name] = np.moveaxis(out, -1, axis)
    return ScaleEstimate(**fields)


def _one_function(est: ScaleEstimate) -> ScaleEstimate:
    """The estimate of one function, as scalars and (n,) maps."""
    return ScaleEstimate(float(est.noise[0]), float(est.relative_noise[0]), int(est.n_function[0]),
                         float(est.kept[0]), est.weights[:, 0], est.rounds[:, 0],
                         None if est.stencil is None else float(est.stencil[0]),
                         None if est.normals is None else est.normals[:, 0],
                         None if est.neighbours is None else float(np.atleast_1d(est.neighbours)[0]))


def _adaptive_at(basis, a, k, points, k2, smooth_geometry, stencils):
    """The adaptive default with the fits over k neighbours: F (n, m), the gradient (n, m, 3) and
    the ScaleEstimate (arrays over the m functions); the residual's gradient over the stencil
    ladder of the widths ``stencils`` where given, else over the smoothings of :mod:`eigengrad.scale`."""
    if stencils is not None:
        # The ladder's neighbours first: the fits' k nearest are their first columns.
        pose = _pose_geometry(basis, points)
        _pose_knn(pose, _ladder_width(pose, stencils))
    geom, idx = _neighbourhoods(basis, k, points, smooth_geometry, k2, "chain")
    phi = basis.eigenvectors[:, :k2]
    alpha = phi.T @ (basis.areas[:, None] * a)  # (K2, m)
    sigma = noise_sd(_fit_residuals(geom, idx) @ (a - phi @ alpha))
    k1 = choose_n_function(basis.eigenvalues[:k2], coefficient_variance(basis)[:k2], alpha, sigma)
    recon = phi @ np.where(np.arange(k2)[:, None] < k1[None, :], alpha, 0.0)
    width = normal = None
    if stencils is not None:
        # Noise or relief in the positions: the residual's gradient over stencils and planes of
        # each point's width, the whole gradient in the chosen plane.
        ladder = _stencil_ladder(basis, geom, points, stencils)
        if pose_geometry_noise(basis, points).clean:
            # Rough positions, a clean function: its residual is all signal and kept whole, and
            # the reconstruction's gradient is fitted over the same widths (in the narrow planes of
            # a faceted mesh's samples it would keep their tilt).
            g, normal, width, w = select_stencil(ladder, a - recon, shrink=False, base=recon)
            g = np.swapaxes(g, 1, 2)
        else:
            # Under noisy positions the residual carries their noise and is kept in its Wiener
            # share; the reconstruction's gradient is the fits' over k neighbours.
            high, normal, width, w = select_stencil(ladder, a - recon)
            g = _fits_gradient(geom, idx, recon) + np.swapaxes(high, 1, 2)
        normal = np.swapaxes(normal, 1, 2)  # (n, m, 3)
        g -= np.einsum("nmd,nmd->nm", g, normal)[..., None] * normal
        kept_values = a - recon  # F keeps the share w of it, as the gradient does
        rounds = np.where(width > 0, 0, -1)
    else:
        # In the local order of the operators, back to the points' order once chosen.
        ops = _local_operators(geom, idx)
        low = _fits_gradient(geom, idx, recon)
        smoothing = _smoothing(geom, idx)
        levels = smoothed((a - recon)[ops.order], smoothing.average)  # J arrays (n, m)
        h = [ops.gradient(v) for v in levels]
        choice, w = select_smoothing(h, smoothing.noise_power[:, None] * sigma[None, :] ** 2, smoothing.c, smoothing.d,
                                     smoothing.average)
        pick = np.maximum(choice, 0)
        # The chosen level's gradient and values, picked level by level (no stacked copies).
        high, kept_values = np.empty_like(h[0]), np.empty_like(levels[0])
        for j, (hj, level) in enumerate(zip(h, levels)):
            chosen = pick == j
            np.copyto(high, hj, where=chosen[:, None, :])
            np.copyto(kept_values, level, where=chosen)
        del h, levels
        high, kept_values, w, choice, pick = (x[ops.inverse] for x in (high, kept_values, w, choice, pick))
        g = low + _to_ambient(geom.frames, w[:, None, :] * high)
        rounds = np.where(choice < 0, -1, np.asarray(SMOOTHING_ROUNDS)[pick])
    spread = np.ptp(a, axis=0)
    rel = np.divide(sigma, spread, out=np.zeros_like(sigma), where=spread > 0)
    stencil = None if width is None else np.array([np.median(c[c > 0]) if np.any(c > 0) else 0.0 for c in width.T])
    est = ScaleEstimate(sigma, rel, k1.astype(np.int64), w.mean(axis=0), w, rounds, stencil, normal,
                        np.full(a.shape[1], float(k)))
    return recon + w * kept_values, g, est


@with_limited_blas
def adaptive_gradient(basis, f, k: int | None = None, points=None, n_embed=None, smooth_geometry=None):
    """The adaptive default's gradient, the function it differentiates and the scale, in one pass.

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    f : array_like, shape (n,) or (n, m)
        Function values at the basis' points.
    k : int or None, optional
        Neighbours of the tangent-plane fits (None: 10 or 15 by the noise in f,
        :func:`wide_fit_share`), as for :func:`eigen_gradient`.
    points : array_like, shape (n, 3), optional
        Positions of a deformed pose; the basis' own by default.
    n_embed : int, optional
        Upper bound on K1 (default all N).
    smooth_geometry : bool or None, optional
        As for :func:`eigen_gradient`.

    Returns
    -------
    grad : ndarray, shape (n, 3) or (n, m, 3)
        As :func:`eigen_gradient` with ``n_function=None``.
    F : ndarray
        Same shape as f, as :func:`adaptive_reconstruction`.
    scale : ScaleEstimate
        What was inferred.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> grad, F, scale = eg.gradient.adaptive_gradient(basis, p[:, 0])
    >>> exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], p)
    >>> grad.shape, F.shape, bool(np.abs(grad - exact).max() < 0.02)
    ((600, 3), (600,), True)
    """
    _, single, F, g, est = _adaptive(basis, f, k, points, n_embed, smooth_geometry)
    return (g[:, 0, :], F[:, 0], est) if single else (g, F, est)


@with_limited_blas
def adaptive_reconstruction(basis, f, k: int | None = None, points=None, n_embed=None, smooth_geometry=None):
    """The function the adaptive default differentiates, and the scale it inferred.

    ``F = sum_{i<K1} alpha_i phi_i + w (f - sum_{i<K1} alpha_i phi_i)`` with K1 and the local
    weights w of :func:`infer_scale` (see :mod:`eigengrad.scale`).

    Parameters
    ----------
    basis : SpectralBasis
        As for :func:`eigen_gradient`.
    f : array_like, shape (n,) or (n, m)
        As for :func:`eigen_gradient`.
    k : int or None, optional
        As for :func:`eigen_gradient`.
    points : array_like, shape (n, 3), optional
        As for :func:`eigen_gradient`.
    n_embed : int, optional
        As for :func:`eigen_gradient`.
    smooth_geometry : bool or None, optional
        As for :func:`eigen_gradient`.

    Returns
    -------
    F : ndarray
        Same shape as f, in the units of f.
    scale : ScaleEstimate
        What was inferred.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> noisy = p[:, 2] + 0.1 * np.random.default_rng(0).standard_normal(len(p))
    >>> F, scale = eg.adaptive_reconstruction(basis, noisy)
    >>> F.shape, scale.n_function <= 20
    ((600,), True)
    >>> bool(np.abs(F - p[:, 2]).mean() < 0.5 * np.abs(noisy - p[:, 2]).mean())
    True
    """
    _, F, est = adaptive_gradient(basis, f, k, points, n_embed, smooth_geometry)
    return F, est


@with_limited_blas
def estimate_noise(basis, f, k: int | None = None, points=None):
    """Standard deviation of the noise in ``f``, estimated from the data.

    The scaled median absolute deviation of the residuals of local quadratic fits to the part of
    f the basis does not represent (:mod:`eigengrad.scale`, step 1).

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    f : array_like, shape (n,) or (n, m)
        Function values at the basis' points.
    k : int or None, optional
        Neighbours of the local quadratic fits (at least 5). None: the paper's :data:`PAPER_K`
        (the estimate that sets the adaptive default's width, :func:`wide_fit_share`).
    points : array_like, shape (n, 3), optional
        Positions of a deformed pose; the basis' own by default.

    Returns
    -------
    float or ndarray, shape (m,)
        In the units of f; 0 for a constant f.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> f = p[:, 0] + 0.05 * np.random.default_rng(0).standard_normal(len(p))
    >>> bool(abs(eg.estimate_noise(basis, f) / 0.05 - 1) < 0.1)
    True
    """
    a, single = validation.check_function(f, basis.n_points)
    sigma = _noise_at(basis, a, neighbour_count(k), points, basis.n_eigs)
    return float(sigma[0]) if single else sigma


def _noise_at(basis, a: np.ndarray, k: int, points, k2: int, smooth_geometry=None) -> np.ndarray:
    """The noise sd (m,) of f's residual beyond its K2-term reconstruction, from the quadratic
    fits over k neighbours (on positions as :func:`_neighbourhoods` treats ``smooth_geometry``)."""
    geom, idx = _neighbourhoods(basis, k, points, smooth_geometry, k2, "chain")
    phi = basis.eigenvectors[:, :k2]
    return noise_sd(_fit_residuals(geom, idx) @ (a - phi @ (phi.T @ (basis.areas[:, None] * a))))


@with_limited_blas
def infer_scale(basis, f, k: int | None = None, points=None, n_embed=None, smooth_geometry=None) -> ScaleEstimate:
    """The scale the default eigen-gradient (``n_function=None``) infers for ``f``.

    Parameters
    ----------
    basis : SpectralBasis
        As for :func:`eigen_gradient`.
    f : array_like, shape (n,) or (n, m)
        As for :func:`eigen_gradient`.
    k : int or None, optional
        As for :func:`eigen_gradient`.
    points : array_like, shape (n, 3), optional
        As for :func:`eigen_gradient`.
    n_embed : int, optional
        K1 is at most ``n_embed`` (default all N).
    smooth_geometry : bool or None, optional
        As for :func:`eigen_gradient`.

    Returns
    -------
    ScaleEstimate
        The noise, K1 and the kept fraction of the residual, per function; its ``summary()`` is
        one line for a front end.

    Examples
    --------
    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> bool(eg.infer_scale(basis, p[:, 0] * p[:, 1]).kept > 0.9)
    True
    >>> noisy = p[:, 0] + 0.1 * np.random.default_rng(0).standard_normal(len(p))
    >>> bool(eg.infer_scale(basis, noisy).kept < 0.5)
    True
    """
    return _adaptive(basis, f, k, points, n_embed, smooth_geometry)[-1]


def _paper(basis, geom, idx, alpha, k1, k2, t, magnitude_only):
    lam = basis.eigenvalues[:k2]
    embed = np.exp(-0.5 * t * lam)  # Step 2 scaling
    V = np.zeros((k2, alpha.shape[1]))
    V[:k1] = np.exp(0.5 * t * lam[:k1])[:, None] * alpha  # Step 1
    phi = basis.eigenvectors[:, :k2] * embed  # Phi(x), (n, K2)
    C = np.sqrt(2.0 * t * (4.0 * np.pi * t))  # d = 2
    n, m = geom.points.shape[0], alpha.shape[1]
    out = np.empty((n, m)) if magnitude_only else np.empty((n, m, 3))
    for lo in range(0, n, _CHUNK):
        rows = slice(lo, min(n, lo + _CHUNK))
        off = phi[idx[rows]] - phi[rows][:, None, :]  # (r, k, K2)
        # Tangent plane of the images: top-2 right singular vectors of the offsets, via the
        # small k x k Gram matrix.
        gram = np.einsum("rai,rbi->rab", off, off)
        w, vec = np.linalg.eigh(gram)
        sig = np.sqrt(np.maximum(w[:, -2:][:, ::-1], 0.0))  # (r, 2)
        sig = np.where(sig > 0, sig, 1.0)
        basis_omega = np.einsum("rki,rkj->rij", off, vec[:, :, -2:][:, :, ::-1]) / sig[:, None, :]  # (r, K2, 2)
        c = np.einsum("rij,im->rjm", basis_omega, V)  # coordinates of v_x in T Omega, (r, 2, m)
        mag = np.linalg.norm(c, axis=1) / C  # |v_x| / C, (r, m)
        if magnitude_only:
            out[rows] = mag
            continue
        U = _tangent_offsets(geom, idx, rows)  # (r, k, 2)
        Ut = np.einsum("rki,rij->rkj", off, basis_omega)  # (r, k, 2) image offsets in T Omega
        # D Phi: Ut ~ U M^T; least squares M^T = (U^T U)^-1 U^T Ut.
        Mt = _least_squares_2d(U, Ut)  # (r, 2, 2) = M^T
        u = np.linalg.solve(np.swapaxes(Mt, 1, 2), c)  # pull back: M u = c
        norm_u = np.linalg.norm(u, axis=1, keepdims=True)
        norm_u = np.where(norm_u > 0, norm_u, 1.0)
        out[rows] = _to_ambient(geom.frames[rows], u / norm_u * mag[:, None, :])
    return out


@with_limited_blas
def eigen_gradient(basis, f, n_function=None, n_embed=None, t=None, k: int | None = None, points=None,
                   method: str = DEFAULT_METHOD, smooth_geometry=None):
    """Eigen-gradient of ``f`` at every point.

    Parameters
    ----------
    basis : SpectralBasis
        The basis of the shape.
    f : array_like, shape (n,) or (n, m)
        Function values at the basis' points.
    n_function : int or None, optional
        K1, eigenvectors used for the function: the gradient of the K1-term reconstruction, the
        paper's. Default ``None``, "adaptive" (``method="chain"``): K1 and how much of f beyond the
        reconstruction to keep, point by point, are inferred from the noise in f
        (:mod:`eigengrad.scale`; :func:`infer_scale` tells what was inferred). With
        ``method="paper"`` the default is all N (K2).
    n_embed : int or None, optional
        K2 >= K1, eigenvectors of the embedding (default: all N); ``method="paper"`` only.
    t : float, optional
        Diffusion time, in the points' units squared (default ``30 d0^2``, d0 the mean distance
        to the k nearest neighbours).
    k : int or None, optional
        Neighbours of the tangent-plane fits. None: under the adaptive default the paper's
        :data:`PAPER_K` (10) where f is clean and :data:`ADAPTIVE_K` (15) where it is noisy,
        blended between (:func:`wide_fit_share`); with K1 given or ``method="paper"``, 10. A k
        given keeps the smoothing for every function on rough positions (the stencil widths a
        clean function gets there without one cost several times the step).
    points : array_like, shape (n, 3), optional
        Positions of a deformed (isometric) pose of the same shape; the spectral part is reused
        and the tangent planes come from the pose.
    method : {"chain", "paper"}, optional
        The estimator of Step 3 (see the module docstring).
    smooth_geometry : bool or None, optional
        None (default): the noise in the positions is estimated
        (:func:`eigengrad.estimate_geometry_noise`) and, where there is any, taken out of them
        before the tangent planes and offsets are fitted, as much as it calls for
        (:func:`eigengrad.geometry_noise.denoised_positions`); clean positions, and a mesh basis'
        vertices, are used as they are. True: fit them to the low-pass reconstruction of the
        positions from K2 eigenvectors (the paper's smoothing). False: to the raw positions.

    Returns
    -------
    grad : ndarray, shape (n, 3) or (n, m, 3)
        (n, 3) for one function, (n, m, 3) for m functions; tangent to the (smoothed) surface, in
        the units of f per unit of the points' length.

    Examples
    --------
    The gradient of ``x`` on the unit sphere is ``e_x`` minus its normal part:

    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> exact = shapes.surface_gradient(shapes.FUNCTIONS["x"], p)
    >>> g = eg.eigen_gradient(basis, p[:, 0], n_function=4)
    >>> g.shape, bool(np.abs(g - exact).max() < 0.05)
    ((600, 3), True)
    >>> g2 = eg.eigen_gradient(basis, np.stack([p[:, 0], 3 * p[:, 0]], axis=1), n_function=4)
    >>> g2.shape, bool(np.allclose(g2[:, 1], 3 * g))
    ((600, 2, 3), True)
    """
    if method == "chain" and n_function is None:
        return adaptive_gradient(basis, f, k, points, n_embed, smooth_geometry)[0]
    a, single, k1, k2, geom, idx, alpha = _prepare(basis, f, n_function, n_embed, k, points, method,
                                                   smooth_geometry)
    if method == "chain":
        g = _chain(basis, geom, idx, alpha, k1)
    else:
        g = _paper(basis, geom, idx, alpha, k1, k2, _resolve_t(t, geom, idx, basis.eigenvalues[k2 - 1]), False)
    return g[:, 0, :] if single else g


@with_limited_blas
def gradient_and_scale(basis, f, n_function=None, n_embed=None, t=None, k: int | None = None, points=None,
                       method: str = DEFAULT_METHOD, smooth_geometry=None):
    """:func:`eigen_gradient` with the scale its default inferred, for a front end to report.

    Parameters
    ----------
    basis, f, n_function, n_embed, t, k, points, method, smooth_geometry
        As for :func:`eigen_gradient`.

    Returns
    -------
    grad : ndarray, shape (n, 3) or (n, m, 3)
        The eigen-gradient, as :func:`eigen_gradient` returns it.
    scale : ScaleEstimate or None
        What the adaptive default inferred; None when K1 was given or ``method="paper"``.

    Examples
    --------
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=15)
    >>> g, scale = gradient_and_scale(basis, p[:, 2])
    >>> g.shape, scale.n_function <= 15, gradient_and_scale(basis, p[:, 2], n_function=10)[1] is None
    ((600, 3), True, True)
    """
    if method == "chain" and n_function is None:
        grad, _, scale = adaptive_gradient(basis, f, k, points, n_embed, smooth_geometry)
        return grad, scale
    return eigen_gradient(basis, f, n_function, n_embed, t, k, points, method, smooth_geometry), None


@with_limited_blas
def eigen_gradient_magnitude(basis, f, n_function=None, n_embed=None, t=None, k: int | None = None,
                             points=None, method: str = DEFAULT_METHOD, smooth_geometry=None):
    """``|grad f|`` at every point. With ``method="paper"`` the pull-back is skipped.

    Parameters
    ----------
    basis : SpectralBasis
        As for :func:`eigen_gradient`.
    f : array_like, shape (n,) or (n, m)
        As for :func:`eigen_gradient`.
    n_function : int or None, optional
        As for :func:`eigen_gradient`.
    n_embed : int or None, optional
        As for :func:`eigen_gradient`.
    t : float, optional
        As for :func:`eigen_gradient`.
    k : int or None, optional
        As for :func:`eigen_gradient`.
    points : array_like, shape (n, 3), optional
        As for :func:`eigen_gradient`.
    method : {"chain", "paper"}, optional
        As for :func:`eigen_gradient`.
    smooth_geometry : bool or None, optional
        As for :func:`eigen_gradient`.

    Returns
    -------
    ndarray, shape (n,) or (n, m)
        Non-negative, in the units of f per unit of the points' length.

    Examples
    --------
    On the unit sphere ``|grad x| = sqrt(1 - x^2)``:

    >>> import numpy as np
    >>> import eigengrad as eg
    >>> from eigengrad import shapes
    >>> p = shapes.sample_sphere(600, "uniform", seed=0)
    >>> basis = eg.SpectralBasis.from_points(p, n_eigs=20)
    >>> m = eg.eigen_gradient_magnitude(basis, p[:, 0], n_function=4)
    >>> m.shape, bool(np.abs(m - np.sqrt(1 - p[:, 0] ** 2)).max() < 0.05)
    ((600,), True)
    """
    if method == "paper":
        a, single, k1, k2, geom, idx, alpha = _prepare(basis, f, n_function, n_embed, k, points, method,
                                                       smooth_geometry)
        mag = _paper(basis, geom, idx, alpha, k1, k2, _resolve_t(t, geom, idx, basis.eigenvalues[k2 - 1]), True)
        return mag[:, 0] if single else mag
    g = eigen_gradient(basis, f, n_function, n_embed, t, k, points, method, smooth_geometry)
    return np.linalg.norm(g, axis=-1)
