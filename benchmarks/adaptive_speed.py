"""Time of the adaptive default against the K1 = N step (the previous default) at 100,000 points.

Both on one basis (i.i.d. uniform samples of the unit sphere, 100 eigenpairs), one function (basis cached under /tmp); "first" clears the
geometry's cached stencils before each call (what a first gradient on a new basis pays), "again"
keeps them. Best of three, each side alternated in one process.

Run: ``python benchmarks/adaptive_speed.py [n] [noise]``, noise the standard deviation of
Gaussian noise added to each coordinate of the positions (default 0; under noise the default fits
the residual over stencils of each point's width, :mod:`eigengrad.stencil_scale`); prints a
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
    p = shapes.sample_sphere(n, "uniform", seed=0, spacing="random")
    p = p + noise * np.random.default_rng(1).standard_normal(p.shape)
    cache = f"/tmp/eigengrad_adaptive_speed_{n}_{noise:g}.npz"
    t = time.perf_counter()
    if os.path.exists(cache):
        basis = eg.SpectralBasis.load(cache)
    else:
        basis = eg.SpectralBasis.from_points(p, n_eigs=100)
        basis.save(cache)
    build = time.perf_counter() - t
    f = np.sin(3 * p[:, 0]) * p[:, 1] + 0.03 * np.random.default_rng(0).standard_normal(n)
    calls = {"adaptive default": lambda: eg.eigen_gradient(basis, f),
             "K1 = N (previous default)": lambda: eg.eigen_gradient(basis, f, n_function=basis.n_eigs)}
    best = {(name, mode): np.inf for name in calls for mode in ("first", "again")}
    for _ in range(3):
        for name, call in calls.items():
            basis.geometry.cache.clear()
            for mode in ("first", "again"):
                t = time.perf_counter()
                call()
                best[(name, mode)] = min(best[(name, mode)], time.perf_counter() - t)
    print(f"{n} points, positions' noise sd {noise:g}, 100 eigenpairs (basis {build:.0f} s); "
          f"{eg.infer_scale(basis, f).summary()}\n")
    print("| call | first (s) | again (s) |\n|---|---|---|")
    for name in calls:
        print(f"| {name} | {best[(name, 'first')]:.3f} | {best[(name, 'again')]:.3f} |")
    ratio = [best[("adaptive default", m)] / best[("K1 = N (previous default)", m)] for m in ("first", "again")]
    print(f"| ratio | {ratio[0]:.2f}x | {ratio[1]:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
