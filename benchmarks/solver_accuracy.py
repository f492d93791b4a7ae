"""How close the fast solvers come to the exact eigenpairs of the Gaussian operator.

On a Poisson-disk sampling of PyMeshLab's bunny (as in ``speed.py``): the exact shift-invert
solve (cholespy) against "ritz" and "multilevel" in several settings (correction steps, extra
coarse eigenpairs kept), for 100 eigenpairs. Columns: time; the largest and median relative
eigenvalue error; the smallest cosine of the principal angles between the first 50
eigenvectors' span and the exact one; and how much the default eigen-gradient
(``eigen_gradient(basis, f)``) moves, relative L2, from the exact basis's, for the height f = z
and for a smooth function of all three coordinates, and for f = z with every eigenpair in the
function (``n_function = N``, no scale chosen from the data), and for f = z from the first 50
eigenpairs on the positions as they are (``n_function=50, smooth_geometry=False``: what
point-to-point roughness in the vectors does to a gradient). Under noisy positions, the last
column is the share of the default gradient's change (f = z, squared) at the points where the
plane of the chosen stencil width differs by more than 0.5 deg from the exact basis's. The residual is ``basis.residual``
(:func:`eigengrad.solvers.subspace.relative_residual`) where the solver has it. ``--noise S``
adds Gaussian noise of standard deviation S x the diameter to every coordinate (seed 1).

The exact solve is the slow part (minutes at 100,000 points); ``--exact-cache FILE`` keeps its
eigenpairs in a ``.npz`` file and reuses them when the points and the number of pairs match.
Past the sizes where it can be made here (1,000,000 points), ``--reference-corrections C``
compares with the two-level solver run to C corrections instead; the tables at the sizes with
both say how far that reference is from the exact solve.

    python benchmarks/solver_accuracy.py --points 30000 --markdown benchmarks/results_solver_accuracy.md
    python benchmarks/solver_accuracy.py --points 100000 --no-ritz --multilevel 1:0.6 2:0.6 2:0.3 \\
        --exact-cache /tmp/exact_100000.npz --markdown benchmarks/results_solver_accuracy.md
    python benchmarks/solver_accuracy.py --points 10000 --noise 0.0025 --ritz-smoothing 0 1 --no-multilevel
    python benchmarks/solver_accuracy.py --points 1000000 --no-ritz --multilevel 1:0.6 --reference-corrections 4
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import print_table  # noqa: E402
from speed import bunny_points  # noqa: E402


def test_functions(p: np.ndarray) -> dict[str, np.ndarray]:
    """The height and a smooth function of all three coordinates, each of unit range."""
    u = (p - p.mean(axis=0)) / np.ptp(p, axis=0)
    smooth = np.sin(3.0 * u[:, 0]) * np.cos(2.0 * u[:, 1]) + u[:, 2] ** 2
    return {"z": u[:, 2], "smooth": smooth / np.ptp(smooth)}


def exact_eigenpairs(p: np.ndarray, n_eigs: int, cache: str | None):
    """The exact (cholespy shift-invert) eigenpairs of ``p``, their seconds, and whether they were cached."""
    import eigengrad as eg

    if cache and os.path.exists(cache):
        saved = np.load(cache)
        if saved["points"].shape == p.shape and np.array_equal(saved["points"], p) and int(saved["n_eigs"]) == n_eigs:
            return saved["eigenvalues"], saved["eigenvectors"], float(saved["seconds"]), True
    t0 = time.perf_counter()
    basis = eg.SpectralBasis.from_points(p, n_eigs, solver="cholespy")
    seconds = time.perf_counter() - t0
    if cache:
        np.savez(cache, points=p, n_eigs=n_eigs, eigenvalues=basis.eigenvalues,
                 eigenvectors=basis.eigenvectors, seconds=seconds)
    return basis.eigenvalues, basis.eigenvectors, seconds, False


def parse_setting(text: str) -> tuple[int, float]:
    """``"corrections:oversample"``, e.g. ``"1:0.6"``."""
    try:
        corrections, oversample = text.split(":")
        return int(corrections), float(oversample)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected CORRECTIONS:OVERSAMPLE such as 1:0.6, got {text!r}") from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--n-eigs", type=int, default=100)
    ap.add_argument("--multilevel", type=parse_setting, nargs="+", default=None,
                    help="multilevel settings CORRECTIONS:OVERSAMPLE (default: 0, 1 and 2 corrections at the "
                         "default oversampling, and the default)")
    ap.add_argument("--no-ritz", action="store_true", help="skip the single-level 'ritz' solver")
    ap.add_argument("--no-multilevel", action="store_true", help="skip the two-level solver")
    ap.add_argument("--ritz-corrections", type=int, nargs="+", default=None,
                    help="correction steps of the 'ritz' rows (default: the solver's own)")
    ap.add_argument("--ritz-smoothing", type=int, nargs="+", default=None,
                    help="smoothing steps of the 'ritz' rows, each with every correction count (default: the solver's own)")
    ap.add_argument("--multilevel-smoothing", type=int, nargs="+", default=None,
                    help="smoothing steps of the multilevel rows, each with every setting (default: the solver's own)")
    ap.add_argument("--noise", type=float, default=0.0, help="geometry noise, standard deviation / diameter")
    ap.add_argument("--exact-cache", default=None, help=".npz file keeping the exact eigenpairs between runs")
    ap.add_argument("--reference-corrections", type=int, default=None,
                    help="compare with the two-level solver at this many corrections instead of the exact solve "
                         "(for clouds too large for it)")
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    ap.add_argument("--section", default=None, help="also put the table in this marked section of benchmarks/RESULTS.md")
    args = ap.parse_args(argv)

    import eigengrad as eg
    from eigengrad.areas import voronoi_cells
    from eigengrad.laplacian import DEFAULT_TRUNCATION, default_h, point_geometry
    from eigengrad.solvers import direct, multilevel
    from eigengrad.solvers.subspace import relative_residual

    p, _ = bunny_points(args.points)
    if args.noise > 0:
        diameter = np.linalg.norm(np.ptp(p, axis=0))
        p = p + args.noise * diameter * np.random.default_rng(1).standard_normal(p.shape)
    functions = test_functions(p)
    geom = point_geometry(p)
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    h = default_h(geom)

    def two_level(corrections, oversample, smoothing):
        """Seconds and basis of the two-level solver at these settings (neighbours and areas shared)."""
        saved = multilevel.OVERSAMPLE
        multilevel.OVERSAMPLE = oversample
        try:
            t0 = time.perf_counter()
            vals, phi, Kphi = multilevel.multilevel_spectrum(geom, areas, h, DEFAULT_TRUNCATION, args.n_eigs,
                                                          companion=companion, corrections=corrections,
                                                          smoothing=smoothing)
            seconds = time.perf_counter() - t0
        finally:
            multilevel.OVERSAMPLE = saved
        residual = relative_residual(Kphi, phi, vals, areas)
        return seconds, eg.SpectralBasis(p, areas, vals, phi, None, h, "points", geom.d0, residual, geom)

    if args.reference_corrections is None:
        exact_vals, exact_vecs, exact_seconds, cached = exact_eigenpairs(p, args.n_eigs, args.exact_cache)
        exact = eg.SpectralBasis(p, areas, exact_vals, exact_vecs, None, h, "points", geom.d0, float("nan"), geom)
        rows = [("exact (cholespy shift-invert)" + (", cached" if cached else ""), exact_seconds, exact)]
    else:
        # Past the sizes where the exact solve can be made: the two-level solver run to many
        # corrections stands in for it (its residual in its row; at the sizes with both, its
        # distance from the exact solve is in the tables there).
        reference_seconds, exact = two_level(args.reference_corrections, multilevel.OVERSAMPLE,
                                               multilevel.SMOOTHING)
        rows = [(f"reference: multilevel, {args.reference_corrections} corrections", reference_seconds, exact)]
    block_start = direct.ritz_pairs(args.points, args.n_eigs) >= direct.RITZ_BLOCK_PAIRS
    ritz_default = ((direct.RITZ_BLOCK_CORRECTIONS, direct.RITZ_BLOCK_SMOOTHING) if block_start
                    else (direct.RITZ_CORRECTIONS, direct.RITZ_SMOOTHING))
    ritz_settings = [] if args.no_ritz else [(c, sm) for sm in args.ritz_smoothing or [ritz_default[1]]
                                             for c in args.ritz_corrections or [ritz_default[0]]]
    for steps, smoothing in ritz_settings:
        saved = (direct.RITZ_CORRECTIONS, direct.RITZ_BLOCK_CORRECTIONS, direct.RITZ_SMOOTHING,
                 direct.RITZ_BLOCK_SMOOTHING)
        direct.RITZ_CORRECTIONS = direct.RITZ_BLOCK_CORRECTIONS = steps
        direct.RITZ_SMOOTHING = direct.RITZ_BLOCK_SMOOTHING = smoothing
        try:
            t0 = time.perf_counter()
            ritz = eg.SpectralBasis.from_points(p, args.n_eigs, solver="ritz")
            seconds = time.perf_counter() - t0
        finally:
            (direct.RITZ_CORRECTIONS, direct.RITZ_BLOCK_CORRECTIONS, direct.RITZ_SMOOTHING,
             direct.RITZ_BLOCK_SMOOTHING) = saved
        label = f"ritz, {steps} correction{'s' if steps != 1 else ''}, {smoothing} smoothing"
        rows.append((label + (" (default)" if (steps, smoothing) == ritz_default else ""), seconds, ritz))
    default = (multilevel.CORRECTIONS, multilevel.OVERSAMPLE)
    settings = args.multilevel or sorted({(0, default[1]), (1, default[1]), (2, default[1]), default})
    if args.no_multilevel:
        settings = []
    for smoothing in args.multilevel_smoothing or [multilevel.SMOOTHING]:
        for corrections, oversample in settings:
            seconds, basis = two_level(corrections, oversample, smoothing)
            label = (f"multilevel, {corrections} correction{'s' if corrections != 1 else ''}, oversample "
                     f"{oversample:g}, {smoothing} smoothing")
            if (corrections, oversample) == default and smoothing == multilevel.SMOOTHING:
                label += " (default)"
            rows.append((label, seconds, basis))

    from eigengrad.gradient import gradient_and_scale

    reference = {name: eg.eigen_gradient(exact, f) for name, f in functions.items()}
    _, reference_scale = gradient_and_scale(exact, functions["z"])
    # The same with every eigenpair in the function (K1 = N): no scale is chosen from the data.
    reference_n = eg.eigen_gradient(exact, functions["z"], n_function=args.n_eigs)
    k_raw = min(50, args.n_eigs)
    reference_raw = eg.eigen_gradient(exact, functions["z"], n_function=k_raw, smooth_geometry=False)
    lines = [f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
             f"load average {os.getloadavg()[0]:.1f} at the end; "
             f"command: `python benchmarks/solver_accuracy.py {' '.join(sys.argv[1:] if argv is None else argv)}`; "
             f"{args.points} points of the bunny"
             + (f" with geometry noise {args.noise:g} x the diameter" if args.noise > 0 else "")
             + f", {args.n_eigs} eigenpairs"
             + ("" if args.reference_corrections is None else
                f"; errors against the two-level solver at {args.reference_corrections} corrections, not the exact "
                "solve")
             + ". The multilevel rows exclude "
             "the neighbours and areas (shared), the others include them.", "",
             "| solver | seconds | residual | eigenvalue error, max | median | min cosine, first 50 | "
             f"default gradient moves by, f = z | smooth f | K1 = N, f = z | K1 = {k_raw}, raw positions | "
             "share of the change where the plane flips |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for label, seconds, basis in rows:
        rel = np.abs(basis.eigenvalues[1:] / exact.eigenvalues[1:] - 1)
        m = min(50, args.n_eigs)
        cos = np.linalg.svd(exact.eigenvectors[:, :m].T @ (areas[:, None] * basis.eigenvectors[:, :m]),
                            compute_uv=False).min()
        moved = []
        for name, f in functions.items():
            g = eg.eigen_gradient(basis, f)
            moved.append(100 * np.linalg.norm(g - reference[name]) / np.linalg.norm(reference[name]))
        g = eg.eigen_gradient(basis, functions["z"], n_function=args.n_eigs)
        moved.append(100 * np.linalg.norm(g - reference_n) / np.linalg.norm(reference_n))
        g = eg.eigen_gradient(basis, functions["z"], n_function=k_raw, smooth_geometry=False)
        moved.append(100 * np.linalg.norm(g - reference_raw) / np.linalg.norm(reference_raw))
        g, scale = gradient_and_scale(basis, functions["z"])
        flips = "-"
        if scale.normals is not None and reference_scale.normals is not None:
            cosine = np.abs(np.einsum("nd,nd->n", scale.normals, reference_scale.normals))
            flipped = cosine < np.cos(np.radians(0.5))
            change = np.sum((g - reference["z"]) ** 2, axis=1)
            if change.sum() > 0:
                flips = f"{100 * change[flipped].sum() / change.sum():.0f}% at {100 * flipped.mean():.1f}% of the points"
        residual = "-" if np.isnan(basis.residual) else f"{basis.residual:.2g}"
        lines.append(f"| {label} | {seconds:.1f} | {residual} | {rel.max():.1e} | {np.median(rel):.1e} | {cos:.6f} | "
                     f"{moved[0]:.2f}% | {moved[1]:.2f}% | {moved[2]:.2f}% | {moved[3]:.2f}% | {flips} |")
    print_table(lines, args.markdown, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
