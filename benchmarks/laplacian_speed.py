"""Time and accuracy of the pointwise Laplacian against a peer, on independent random samples.

For each size: ``eigengrad.voronoi_laplacian`` with its default (adaptive width, moment-corrected
quadrature), the same width with the paper's quadrature (``quadrature="areas"``), and the peer
``robust_laplacian.point_cloud_laplacian`` (its ``-M^-1 L``), all on the same i.i.d. samples of
the "polar" density at contrast 5 on the unit sphere, in one run. Time: best of ``--runs``, each
operator built from the points alone; accuracy: L2 / Linf (%) of ``L f`` for f = x^2 and e^x
against the exact Laplace-Beltrami operator (Table 2's measure).

    python benchmarks/laplacian_speed.py --points 10000 50000 --section laplacian-speed
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
import robust_laplacian
import scipy.sparse as sp
from report import print_table

import eigengrad as eg
from eigengrad import shapes


def peer(points):
    L, M = robust_laplacian.point_cloud_laplacian(points)
    return -(sp.diags(1.0 / M.diagonal()) @ L)


OPERATORS = {
    "eigengrad default (moments)": lambda p: eg.voronoi_laplacian(p)[0],
    "eigengrad, quadrature='areas'": lambda p: eg.voronoi_laplacian(p, quadrature="areas")[0],
    "robust-laplacian": peer,
}


def errors(L, p) -> str:
    out = []
    for name in ("x^2", "e^x"):
        fn = shapes.FUNCTIONS[name]
        truth = shapes.sphere_laplacian(fn, p)
        e = L @ fn.value(p) - truth
        out.append(f"{100 * np.linalg.norm(e) / np.linalg.norm(truth):.2f}/{100 * np.abs(e).max() / np.abs(truth).max():.2f}")
    return " | ".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[10000, 50000])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--section", default=None, help="also put the table in this section of RESULTS.md")
    args = ap.parse_args(argv)
    lines = [f"Command: `python benchmarks/laplacian_speed.py {' '.join(argv or sys.argv[1:])}`; "
             f"{platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; i.i.d. "
             "samples, polar density, contrast 5; best of "
             f"{args.runs}.", "",
             "| points | operator | time (s) | time / default | nnz/row | x^2 L2/Linf (%) | e^x L2/Linf (%) |",
             "|---|---|---|---|---|---|---|"]
    for n in args.points:
        p = shapes.sample_sphere(n, "polar", seed=0, spacing="random", contrast=5.0)
        times = {}
        for name, build in OPERATORS.items():
            best = np.inf
            for _ in range(args.runs):
                t = time.perf_counter()
                L = build(p)
                best = min(best, time.perf_counter() - t)
            times[name] = best
            ratio = best / times["eigengrad default (moments)"]
            lines.append(f"| {n:,} | {name} | {best:.2f} | {ratio:.2f}x | {L.nnz / n:.0f} | {errors(L, p)} |")
            print(lines[-1], flush=True)
    print_table(lines, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
