"""How the kernel width h and the truncation of the Gaussian trade accuracy for density.

For h = c * s90^2 (s90: 90th percentile of the per-point mean distance to the 10 nearest
neighbours) and several truncations, and for the default adaptive width (``h=None``, one row
per cloud at the default truncation): Table 2's Laplacian errors of x and x^2 on the uniform
icosphere and a non-uniform sphere, the non-zeros per row of the operator, and the first
non-trivial eigenvalues against 2 and 6.

    python benchmarks/kernel_width.py --markdown benchmarks/results_kernel_width.md
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from eigengrad import shapes
from eigengrad.areas import voronoi_areas
from eigengrad.laplacian import DEFAULT_TRUNCATION, adaptive_h, gaussian_weights, laplacian_from_weights, point_geometry
from eigengrad.spectrum import solve_spectrum


def errors(L, p, name):
    fn = shapes.FUNCTIONS[name]
    truth = shapes.sphere_laplacian(fn, p)
    e = L @ fn.value(p) - truth
    return 100 * np.linalg.norm(e) / np.linalg.norm(truth), 100 * np.abs(e).max() / np.abs(truth).max()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--factors", type=float, nargs="+", default=[0.5, 0.65, 0.8, 1.0, 1.25])
    ap.add_argument("--truncations", type=float, nargs="+", default=[1e-3, 1e-4, 1e-6])
    ap.add_argument("--markdown", default=None)
    args = ap.parse_args(argv)
    clouds = {"uniform 2562 (icosphere)": shapes.icosphere(4)[0],
              "non-uniform 5000 (polar, contrast 3)": shapes.sample_sphere(5000, "polar", 0),
              "non-uniform 5000 (waves, contrast 5)": shapes.sample_sphere(5000, "waves", 1, contrast=5.0),
              "Poisson-disk 5000 (polar, contrast 5)": shapes.sample_sphere(5000, "polar", 0, spacing="blue",
                                                                             contrast=5.0)}
    lines = ["| cloud | c | truncation | nnz/row | x: L2/Linf % | x^2: L2/Linf % | lambda_1..3 | lambda_4..8 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, p in clouds.items():
        g = point_geometry(p)
        A = voronoi_areas(p, g.tree, g.frames)
        s90 = np.percentile(g.local_spacing, 90)
        cases = [(f"{c:g}", c * s90**2, tr) for c in args.factors for tr in args.truncations]
        cases.append(("adaptive", adaptive_h(g), DEFAULT_TRUNCATION))
        for label, h, tr in cases:
            W = gaussian_weights(g, h, tr)
            L = laplacian_from_weights(W, A)
            ex, ex2 = errors(L, p, "x"), errors(L, p, "x^2")
            vals, _ = solve_spectrum(W, A, 9)
            lines.append(f"| {name} | {label} | {tr:g} | {L.nnz / len(p):.0f} | {ex[0]:.2f}/{ex[1]:.2f} | "
                         f"{ex2[0]:.2f}/{ex2[1]:.2f} | {vals[1:4].mean():.3f} | {vals[4:9].mean():.3f} |")
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write("Command: `python benchmarks/kernel_width.py`\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
