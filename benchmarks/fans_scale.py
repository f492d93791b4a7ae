"""Cost of the critical points' fans at scale, and whether they still form one triangulation.

For blue-noise samplings and independent uniform samples of the unit sphere (the worst case
measured: clumps and gaps make many points widen their candidates), times
``eigengrad.links.tangent_fans`` on the positions and planes of ``eigengrad.links.fan_geometry``
(what ``critical_points`` does, that step's time included), the peak memory it adds, the share of
points redone with wider candidates, and the index sum of xyz (exactly 2 when the fans form one
triangulation) with the number of critical points after merging (14 for xyz).

    python benchmarks/fans_scale.py --markdown benchmarks/results_fans.md
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time

import numpy as np

from eigengrad import shapes
from eigengrad.critical import merge_clusters
from eigengrad.laplacian import point_geometry
from eigengrad.links import _rings, fan_geometry, link_index, tangent_fans

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import print_table  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def measure(name: str, points: np.ndarray) -> list:
    geom = point_geometry(points)
    _, _, sure = _rings(geom.points, geom.frames, np.arange(points.shape[0]), geom.knn_idx)
    before = peak_gb()
    t = time.perf_counter()
    fans = tangent_fans(*fan_geometry(geom.points, geom.tree), geom.knn_idx, geom.tree)
    seconds = time.perf_counter() - t
    xyz = points[:, 0] * points[:, 1] * points[:, 2]
    labels, mult = link_index(xyz, fans)
    index = np.where(labels == 2, -mult, np.where(labels > 0, 1, 0))
    found = np.flatnonzero(labels)
    merged, _, _ = merge_clusters(found, labels[found], mult[found], geom.knn_idx, np.abs(xyz))
    return [name, points.shape[0], f"{100 * np.mean(~sure):.1f}%", f"{seconds:.1f}",
            f"{max(peak_gb() - before, 0.0):.2f}", int(np.count_nonzero(~fans.closed)), int(index.sum()),
            len(merged)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[100000, 1000000])
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    args = ap.parse_args(argv)
    rows = []
    for n in args.points:
        uniform = np.random.default_rng(0).normal(size=(n, 3))
        uniform /= np.linalg.norm(uniform, axis=1, keepdims=True)
        rows.append(measure("independent uniform", uniform))
        print(rows[-1], flush=True)
        if n <= 100000:  # blue-noise sampling takes long beyond that
            rows.append(measure("blue noise, polar", shapes.sample_sphere(n, "polar", seed=0, spacing="blue")))
            print(rows[-1], flush=True)
    lines = [f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; command: "
             f"`python benchmarks/fans_scale.py --points {' '.join(map(str, args.points))}`.", "",
             "| sampling | points | redone with wider candidates | fans (s) | added peak GB | open points | "
             "index sum of xyz | critical points after merging |",
             "|---|---|---|---|---|---|---|---|"]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    print_table(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
