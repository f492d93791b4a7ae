"""eigengrad's tangent-plane fans against two established triangulations.

- Planar point sets (in a plane, rotated into 3-D): the fraction of each interior point's
  triangles that are scipy.spatial.Delaunay's (Qhull), for eigengrad and for potpourri3d's
  ``PointCloudLocalTriangulation`` (geometry-central's local Delaunay triangulation in each
  tangent plane, with its degeneracy heuristic).
- Samplings of the unit sphere and of PyMeshLab's bunny: whether the local triangulations
  agree (the share of triangles found in all three corners' fans), the Euler characteristic
  V - E + F of the agreed triangles (2 for a sphere and for the bunny's closed surface only
  when they form one triangulation), the index sum of random functions by eigengrad's
  ``link_index`` on each side's fans (2 when consistent), and the time of each.

    python benchmarks/links_oracle.py --markdown benchmarks/results_links.md
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
from scipy.spatial import Delaunay
from scipy.spatial.transform import Rotation

from eigengrad import shapes
from eigengrad.laplacian import point_geometry
from eigengrad.links import Fans, link_index, tangent_fans

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import print_table  # noqa: E402
from speed import bunny_points  # noqa: E402  (the benchmark folder is no package)


def one_cycle(fans: Fans, n: int) -> np.ndarray:
    """(n,) bool: as many link edges as link vertices, each vertex on two of them (one cycle, or
    several disjoint ones, which a local Delaunay triangulation does not make)."""
    keys = np.concatenate([fans.centre * n + fans.a, fans.centre * n + fans.b])
    pairs, uses = np.unique(keys, return_counts=True)
    owner = pairs // n
    vertices = np.bincount(owner, minlength=n)
    twice = np.bincount(owner, weights=uses == 2, minlength=n)
    edges = np.bincount(fans.centre, minlength=n)
    return (edges >= 3) & (vertices == edges) & (twice == vertices)


def potpourri_fans(points: np.ndarray) -> tuple[Fans, float]:
    """potpourri3d's local triangulation as fans, closed where a point's link is one cycle, and
    the seconds the triangulation took (its own neighbour search included)."""
    import potpourri3d as pp3d

    t = time.perf_counter()
    tri = pp3d.PointCloudLocalTriangulation(points).get_local_triangulation().reshape(-1, 3).astype(np.int64)
    seconds = time.perf_counter() - t
    tri = tri[tri[:, 0] >= 0]
    fans = Fans(tri[:, 0], tri[:, 1], tri[:, 2], np.zeros(points.shape[0], dtype=bool))
    fans.closed = one_cycle(fans, points.shape[0])
    return fans, seconds


def eigengrad_fans(points: np.ndarray) -> tuple[Fans, float]:
    """eigengrad's fans and the seconds they took (neighbours and tangent frames included)."""
    t = time.perf_counter()
    geom = point_geometry(points)
    fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
    return fans, time.perf_counter() - t


def triangles(fans: Fans) -> set:
    return {(int(c), frozenset((int(x), int(y)))) for c, x, y in zip(fans.centre, fans.a, fans.b)}


def agreement(fans: Fans, n: int):
    """Share of the (centre, a, b) triangles found in all three corners' fans, and V - E + F of
    the agreed faces."""
    tri = np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1)
    faces, counts = np.unique(tri, axis=0, return_counts=True)
    agreed = faces[counts == 3]
    per_triangle = np.repeat(counts == 3, counts)
    share = float(per_triangle.mean())
    edges = np.unique(np.sort(np.concatenate([agreed[:, [0, 1]], agreed[:, [1, 2]], agreed[:, [0, 2]]]), axis=1),
                      axis=0)
    return share, n - edges.shape[0] + agreed.shape[0]


def index_sums(fans: Fans, n: int, seeds=range(3)) -> list[int]:
    sums = []
    for s in seeds:
        labels, mult = link_index(np.random.default_rng(s).normal(size=n), fans)
        sums.append(int(np.where(labels == 2, -mult, np.where(labels > 0, 1, 0)).sum()))
    return sums


def planar_rows(seed: int) -> list[str]:
    rows = []
    rng = np.random.default_rng(seed)
    g = np.arange(45) / 44.0
    sets = {"uniform random, 2000": rng.uniform(0, 1, (2000, 2)),
            "jittered grid, 2025": np.column_stack([a.ravel() for a in np.meshgrid(g, g)])
            + rng.uniform(-0.3, 0.3, (2025, 2)) / 44}
    for name, uv in sets.items():
        p = np.column_stack([uv, np.zeros(len(uv))]) @ Rotation.random(random_state=seed).as_matrix().T
        expected = {(int(c), frozenset(int(x) for x in s if x != c)) for s in Delaunay(uv).simplices for c in s}
        far = np.all((uv > 0.12) & (uv < 0.88), axis=1)
        theirs = {t for t in expected if far[t[0]]}
        cells = []
        for build in (eigengrad_fans, potpourri_fans):
            fans, seconds = build(p)
            ours = {t for t in triangles(fans) if far[t[0]]}
            cells.append(f"{100 * len(ours & theirs) / len(theirs):.2f}% / {len(ours - theirs)}")
        rows.append(f"| {name} | {int(far.sum())} | {cells[0]} | {cells[1]} |")
    return rows


def surface_rows() -> list[str]:
    rows = []
    sets = {"sphere, independent uniform, 4000": shapes.sample_sphere(4000, "uniform", seed=0, spacing="random"),
            "sphere, non-uniform CVT, 4000": shapes.sample_sphere(4000, "polar", seed=2),
            "sphere, non-uniform blue noise, 4000": shapes.sample_sphere(4000, "patches", seed=7, spacing="blue"),
            "bunny, Poisson disk, 10000": bunny_points(10000)[0]}
    for name, p in sets.items():
        for side, build in (("eigengrad", eigengrad_fans), ("potpourri3d", potpourri_fans)):
            fans, seconds = build(p)
            share, euler = agreement(fans, p.shape[0])
            sums = index_sums(fans, p.shape[0])
            rows.append(f"| {name} | {side} | {100 * share:.2f}% | {euler} | {100 * fans.closed.mean():.1f}% | "
                        f"{sums} | {seconds:.2f} |")
            print(rows[-1], flush=True)
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown")
    args = ap.parse_args(argv)
    import potpourri3d

    lines = [f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
             f"potpourri3d {potpourri3d.__version__ if hasattr(potpourri3d, '__version__') else '1.4.0'}; "
             "command: `python benchmarks/links_oracle.py`.", "",
             "Planar points rotated into 3-D: share of scipy.spatial.Delaunay's triangles at the points at least "
             "0.12 from the unit square's border that each side finds / triangles there that Delaunay does not have.",
             "", "| planar set | points compared | eigengrad | potpourri3d |", "|---|---|---|---|"]
    lines += planar_rows(0)
    lines += ["", "Surfaces: triangles in all three corners' fans; V - E + F of those; points with a closed link; "
              "index sums of three random functions (2 for one triangulation of a sphere); seconds.", "",
              "| samples | side | triangles agreed | V - E + F | closed | index sums | seconds |",
              "|---|---|---|---|---|---|---|"]
    lines += surface_rows()
    print_table(lines, args.markdown)


if __name__ == "__main__":
    main()
