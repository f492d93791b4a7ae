"""Clean functions on rough positions: the stencil widths of the default against the smoothing.

Held-out meshes (PyMeshLab's airplane and its 28,088-vertex bunny.obj, which real_shapes.py does
not use) and real_shapes.py's four, sampled area-uniformly at a few sizes; the two ambient
functions of real_shapes.py, clean; truth their ambient gradient projected on the interpolated
vertex normals. ``default`` is ``eigen_gradient(basis, f)`` (on rough positions a clean
function's residual over the stencil widths, ``stencil_scale.RELIEF_SCALES``; ``growth`` the
exponent of the positions' residual from 8 to 32 neighbours, at least ``SMOOTH_GROWTH`` on a
smooth surface, which is then not rough); ``k = 10`` gives
the fits' neighbours explicitly, which keeps the smoothing (the default for clean functions
before the widths); ``fit`` the quadratic fits. Mean angle error (deg), f1 / f2.

Run: ``python benchmarks/rough_positions.py [--markdown benchmarks/results_rough_positions.md]``
(bases cached with real_shapes.py's under /tmp).
"""

from __future__ import annotations

import argparse
import os
import sys

import eigengrad as eg

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import real_shapes  # noqa: E402  (its meshes, functions, angles and cached bases)
from report import print_table  # noqa: E402

CASES = (("airplane.obj", 3000), ("airplane.obj", 10000), ("airplane.obj", 30000), ("bunny.obj", 3000),
         ("bunny.obj", 10000), ("bunny.obj", 30000))


def meshes():
    for name, n in CASES:
        yield name, real_shapes.load_mesh(name), n
    for name, mesh in real_shapes.shapes_list().items():
        yield name, mesh, 10000


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", default=None, help="write the table to this file")
    args = ap.parse_args(argv)
    lines = ["Command: `python benchmarks/rough_positions.py`. 100 eigenpairs; mean angle (deg), f1 / f2.", "",
             "| mesh (vertices) | samples | residual / spacing | growth | rough | default | k = 10 (smoothing) "
             "| default / k = 10 | fit k = 10 | fit k = 15 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for label, (v, f), n in meshes():
        p, values, _, truth = real_shapes.sampled_truth(v, f, n)
        basis = real_shapes.basis_for(p, 100)
        noise = eg.estimate_geometry_noise(p)
        err = {key: real_shapes.angle_errors(g, truth).mean(axis=0) for key, g in (
            ("default", eg.eigen_gradient(basis, values)), ("k10", eg.eigen_gradient(basis, values, k=10)),
            ("fit10", eg.fit_gradient(p, values, 10)), ("fit15", eg.fit_gradient(p, values, 15)))}
        pair = {key: f"{e[0]:.3f} / {e[1]:.3f}" for key, e in err.items()}
        ratio = err["default"] / err["k10"]
        lines.append(f"| {label} ({len(v)}) | {n} | {noise.sd / noise.spacing:.4f} | {noise.growth:.2f} | "
                     f"{'yes' if noise.clean and noise.rough else 'no'} | {pair['default']} | {pair['k10']} | "
                     f"{ratio[0]:.2f}x / {ratio[1]:.2f}x | {pair['fit10']} | {pair['fit15']} |")
        print(lines[-1], flush=True)
    print_table(lines, args.markdown, append=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
