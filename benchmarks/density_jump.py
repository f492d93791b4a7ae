"""A density jump: independent samples of the unit sphere, one hemisphere 20 times denser.

The pointwise Laplacians (L2 % of ``L f`` against the exact Laplace-Beltrami operator, on each
hemisphere, and the time to build each) and the default eigen-gradient of z (relative L2 error
against its exact surface gradient, each hemisphere).

    python benchmarks/density_jump.py --section density-jump
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
from report import print_table

import eigengrad as eg
from eigengrad import shapes

OPERATORS = {
    "default (adaptive width, moments)": {},
    "adaptive width, quadrature='areas'": {"quadrature": "areas"},
    "the paper's (h='global', quadrature='areas')": {"h": "global", "quadrature": "areas"},
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dense", type=int, default=20000)
    ap.add_argument("--sparse", type=int, default=1000)
    ap.add_argument("--section", default=None)
    args = ap.parse_args(argv)
    p = shapes.density_jump_sphere(args.dense, args.sparse)
    sides = (p[:, 2] > 0, p[:, 2] < 0)
    lines = [f"Command: `python benchmarks/density_jump.py {' '.join(argv or sys.argv[1:])}`; {args.dense} and "
             f"{args.sparse} points on the two hemispheres; {platform.machine()}, numpy {np.__version__}.", "",
             "| operator | time (s) | nnz/row | x: dense / sparse L2 (%) | x^2 | e^x |", "|---|---|---|---|---|---|"]
    for name, options in OPERATORS.items():
        start = time.perf_counter()
        L, _ = eg.voronoi_laplacian(p, **options)
        seconds = time.perf_counter() - start
        cells = []
        for fname in ("x", "x^2", "e^x"):
            fn = shapes.FUNCTIONS[fname]
            truth = shapes.sphere_laplacian(fn, p)
            e = L @ fn.value(p) - truth
            cells.append(" / ".join(f"{100 * np.linalg.norm(e[s]) / np.linalg.norm(truth[s]):.1f}" for s in sides))
        lines.append(f"| {name} | {seconds:.1f} | {L.nnz / len(p):.0f} | " + " | ".join(cells) + " |")
    basis = eg.SpectralBasis.from_points(p, n_eigs=100)
    g = eg.eigen_gradient(basis, p[:, 2])
    truth = np.array([0.0, 0.0, 1.0]) - p[:, 2:3] * p
    errors = [100 * np.linalg.norm(g[s] - truth[s]) / np.linalg.norm(truth[s]) for s in sides]
    lines += ["", f"Default eigen-gradient of z (100 eigenpairs): {errors[0]:.2f}% dense, {errors[1]:.2f}% sparse "
              "(relative L2)."]
    print_table(lines, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
