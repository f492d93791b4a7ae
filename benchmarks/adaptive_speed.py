"""Time of the adaptive default against the K1 = N step (the previous default) at 100,000 points.

Both on one basis (i.i.d. uniform samples of the unit sphere or of a mesh, 100 eigenpairs), one
function (basis cached under /tmp); "first" clears the geometry's cached stencils before each
call (what a first gradient on a new basis pays), "again" keeps them. Best of three, each side
alternated in one process.

Run: ``python benchmarks/adaptive_speed.py [n] [noise] [shape] [f_noise] [functions]``, noise the standard
deviation of Gaussian noise added to each coordinate of the positions (default 0; under noise the default fits
the residual over stencils of each point's width, :mod:`eigengrad.stencil_scale`), shape
``sphere`` (the default) or the name of a PyMeshLab sample mesh (e.g. ``bunny.obj``), sampled
area-uniformly and scaled to unit size (its facets make the positions rough: a clean function's
residual is fitted over the stencils too), f_noise the standard deviation of the function's noise
(default 0.03; 0 for a clean function), functions how many go in one call (default 1: f =
sin(3x) y; more add sin(a x_i) x_j of other frequencies and axes, each with noise of its own); prints a
markdown table (copied into ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import eigengrad as eg
from eigengrad import shapes


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 100_000
    noise = float(argv[1]) if len(argv) > 1 else 0.0
    shape = argv[2] if len(argv) > 2 else "sphere"
    if shape == "sphere":
        p = shapes.sample_sphere(n, "uniform", seed=0, spacing="random")
    else:
        from real_shapes import load_mesh

        v, faces = load_mesh(shape)
        p = shapes.sample_mesh_surface(v, faces, n, seed=0)[0]
        p = (p - v.mean(axis=0)) / np.ptp(v, axis=0).max()
    p = p + noise * np.random.default_rng(1).standard_normal(p.shape)
    cache = f"/tmp/eigengrad_adaptive_speed_{n}_{noise:g}" + ("" if shape == "sphere" else f"_{shape}") + ".npz"
    t = time.perf_counter()
    if os.path.exists(cache):
        basis = eg.SpectralBasis.load(cache)
    else:
        basis = eg.SpectralBasis.from_points(p, n_eigs=100)
        basis.save(cache)
    build = time.perf_counter() - t
    f_noise = float(argv[3]) if len(argv) > 3 else 0.03
    f = np.sin(3 * p[:, 0]) * p[:, 1] + f_noise * np.random.default_rng(0).standard_normal(n)
    functions = int(argv[4]) if len(argv) > 4 else 1
    if functions > 1:
        f = np.column_stack([f] + [np.sin((1 + j % 4) * p[:, j % 3]) * p[:, (j + 1) % 3]
                                   + f_noise * np.random.default_rng(j).standard_normal(n) for j in range(1, functions)])
    calls = {"adaptive default": lambda: eg.eigen_gradient(basis, f),
             # k given: the adaptive scale with the smoothing, never the stencil widths of rough positions
             "adaptive, k = 10 given": lambda: eg.eigen_gradient(basis, f, k=10),
             "K1 = N (previous default)": lambda: eg.eigen_gradient(basis, f, n_function=basis.n_eigs)}
    best = {(name, mode): np.inf for name in calls for mode in ("first", "again")}
    for _ in range(3):
        for name, call in calls.items():
            basis.geometry.cache.clear()
            for mode in ("first", "again"):
                t = time.perf_counter()
                call()
                best[(name, mode)] = min(best[(name, mode)], time.perf_counter() - t)
    scale = eg.infer_scale(basis, f if functions == 1 else f[:, 0])
    print(f"{n} points of the {shape}, positions' noise sd {noise:g}, f's noise sd {f_noise:g}, {functions} function(s) a call, "
          f"100 eigenpairs (basis {build:.0f} s); {eg.estimate_geometry_noise(p)}; first function: {scale.summary()}\n")
    print("| call | first (s) | again (s) |\n|---|---|---|")
    for name in calls:
        print(f"| {name} | {best[(name, 'first')]:.3f} | {best[(name, 'again')]:.3f} |")
    ratio = [best[("adaptive default", m)] / best[("K1 = N (previous default)", m)] for m in ("first", "again")]
    print(f"| ratio | {ratio[0]:.2f}x | {ratio[1]:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
