"""How close the fast solvers come to the exact eigenpairs of the Gaussian operator.

On a Poisson-disk sampling of PyMeshLab's bunny (as in ``speed.py``): the exact shift-invert
solve (cholespy) against "ritz" and "multilevel" (with and without its correction step), for
100 eigenpairs. Columns: time; the largest and median relative eigenvalue error; the smallest
cosine of the principal angles between the first 50 eigenvectors' span and the exact one; and
how much the eigen-gradient of f = z moves, relative to the exact basis's.

    python benchmarks/solver_accuracy.py --points 30000 --markdown benchmarks/results_solver_accuracy.md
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--n-eigs", type=int, default=100)
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    args = ap.parse_args(argv)

    import eigengrad as eg
    from eigengrad.areas import voronoi_cells
    from eigengrad.laplacian import DEFAULT_TRUNCATION, default_h, point_geometry
    from eigengrad.solvers import multilevel

    p, _ = bunny_points(args.points)
    f = (p[:, 2] - p[:, 2].mean()) / np.ptp(p[:, 2])
    t0 = time.perf_counter()
    exact = eg.SpectralBasis.from_points(p, args.n_eigs, solver="cholespy")
    rows = [("exact (cholespy shift-invert)", time.perf_counter() - t0, exact)]
    t0 = time.perf_counter()
    ritz = eg.SpectralBasis.from_points(p, args.n_eigs, solver="ritz")
    rows.append(("ritz", time.perf_counter() - t0, ritz))
    geom = point_geometry(p)
    areas, companion = voronoi_cells(geom.points, geom.tree, geom.frames)
    h = default_h(geom)
    for corrections in (0, 1, 2):
        t0 = time.perf_counter()
        vals, phi, _ = multilevel.multilevel_spectrum(geom, areas, h, DEFAULT_TRUNCATION, args.n_eigs,
                                                      companion=companion, corrections=corrections)
        basis = eg.SpectralBasis(p, areas, vals, phi, None, h, "points", geom.d0, 0.0, geom)
        label = f"multilevel, {corrections} correction{'s' if corrections != 1 else ''}"
        if corrections == multilevel.CORRECTIONS:
            label += " (default)"
        rows.append((label, time.perf_counter() - t0, basis))

    g_exact = eg.eigen_gradient(exact, f)
    lines = [f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
             f"command: `python benchmarks/solver_accuracy.py --points {args.points} --n-eigs {args.n_eigs}`; "
             f"{args.points} points of the bunny, {args.n_eigs} eigenpairs. The multilevel rows exclude "
             "the neighbours and areas (shared), the others include them.", "",
             "| solver | seconds | eigenvalue error, max | median | min cosine, first 50 | gradient of z moves by |",
             "|---|---|---|---|---|---|"]
    for label, seconds, basis in rows:
        rel = np.abs(basis.eigenvalues[1:] / exact.eigenvalues[1:] - 1)
        m = min(50, args.n_eigs)
        cos = np.linalg.svd(exact.eigenvectors[:, :m].T @ (areas[:, None] * basis.eigenvectors[:, :m]),
                            compute_uv=False).min()
        g = eg.eigen_gradient(basis, f)
        moved = 100 * np.linalg.norm(g - g_exact) / np.linalg.norm(g_exact)
        lines.append(f"| {label} | {seconds:.1f} | {rel.max():.1e} | {np.median(rel):.1e} | {cos:.6f} | {moved:.2f}% |")
    print_table(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
