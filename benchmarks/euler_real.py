"""Whether the critical points' fans form one closed surface on closed real point clouds.

The index rule of :func:`eigengrad.critical_points` sums to the V - E + F of the fans of
:func:`eigengrad.links.tangent_fans` whatever the function, so the Euler characteristic of its
critical points is right exactly when those fans are one closed triangulation of the surface.
Clouds: PyMeshLab's cow and bone (spheres, Euler characteristic 2) and the trefoil torus-knot
tube (genus 1, 0) of ``benchmarks/real_shapes.py``, sampled area-uniformly the same way, clean
and with isotropic Gaussian geometry noise of RMS 0.25%, 0.5% and 1% of the diameter.

For each cloud: V - E + F of the fans' triangles (every point counted), the edges in one
triangle only (open) and in more than two (non-manifold), the points whose link is not one
cycle, the index sum of a random function (equal to V - E + F on a closed triangulation) and
the seconds of the fans. ``--geometry`` picks the positions and frames the fans are built on:
``raw`` (the cloud's own and its 10-neighbour planes, :func:`eigengrad.laplacian.point_geometry`)
or ``fan`` (:func:`eigengrad.links.fan_geometry`, what :func:`eigengrad.critical_points` uses;
its time is counted with the fans').

    python benchmarks/euler_real.py --points 10000 30000 --geometry fan --markdown benchmarks/results_fans.md

The code before this change is measured with the same script on a detached worktree of that
commit (``git worktree add --detach /tmp/old 03db2fe``, a folder ``/tmp/oldpkg`` with a link
``eigengrad -> /tmp/old/core``, ``PYTHONPATH=/tmp/oldpkg python benchmarks/euler_real.py
--geometry raw``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from eigengrad import links, shapes
from eigengrad.laplacian import point_geometry
from eigengrad.links import link_index, mesh_edges, tangent_fans

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import real_shapes  # noqa: E402  (the shapes of the real-shape benchmark)
from report import print_table  # noqa: E402

GEOMETRY_NOISE = (0.0, 0.0025, 0.005, 0.01)


def clouds(n_points: int, seed: int = 0, names=None):
    """(shape, noise, positions) for the closed shapes, as ``real_shapes.run`` makes them."""
    for name, (v, f) in real_shapes.shapes_list().items():
        if name not in real_shapes.EULER or (names and not any(s in name for s in names)):
            continue
        p, _, _ = shapes.sample_mesh_surface(v, f, n_points, seed)
        diameter = 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))
        for geo in GEOMETRY_NOISE:
            noise = np.random.default_rng(7 + int(geo * 1e4)).standard_normal(p.shape) / np.sqrt(3)
            yield name, geo, p + geo * diameter * noise


def surface_counts(fans, n: int) -> dict:
    """V - E + F with every point counted, open and non-manifold edges, points not closed."""
    faces = np.unique(np.sort(np.column_stack([fans.centre, fans.a, fans.b]), axis=1), axis=0)
    edges, _, count = mesh_edges(faces)
    return dict(chi=n - edges.shape[0] + faces.shape[0], open=int(np.count_nonzero(count == 1)),
                nonmanifold=int(np.count_nonzero(count > 2)), not_closed=int(np.count_nonzero(~fans.closed)))


def measure(n_points: int, which: str, names=None, repeat: int = 1) -> list:
    rows = []
    for name, geo, q in clouds(n_points, names=names):
        geom = point_geometry(q)
        seconds = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            if which == "raw":
                fans = tangent_fans(geom.points, geom.frames, geom.knn_idx, geom.tree)
            else:
                fans = tangent_fans(*links.fan_geometry(geom.points, geom.tree), geom.knn_idx, geom.tree)
            seconds = min(seconds, time.perf_counter() - t)
        c = surface_counts(fans, n_points)
        labels, mult = link_index(np.random.default_rng(1).normal(size=n_points), fans)
        index = int(np.where(labels == 2, -mult, np.where(labels > 0, 1, 0)).sum())
        rows.append([name, f"{100 * geo:g}%", n_points, real_shapes.EULER[name], c["chi"], index, c["open"],
                     c["nonmanifold"], c["not_closed"], f"{seconds:.2f}"])
        print(rows[-1], flush=True)
    return rows


def critical(n_points: int, n_eigs: int, seed: int = 0) -> list:
    """Euler characteristic and count of ``critical_points`` of real_shapes' f1 (adaptive default
    and K1 = N) in its Euler cases, on the same clouds and cached bases as that benchmark."""
    import zlib

    import eigengrad as eg

    rows = []
    for name, (v, f) in real_shapes.shapes_list().items():
        if name not in real_shapes.EULER:
            continue
        p, _, _ = shapes.sample_mesh_surface(v, f, n_points, seed)
        diameter = 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))
        values, _ = real_shapes.functions(p, v.mean(axis=0), np.ptp(v, axis=0).max())
        for case, geo, fun in real_shapes.CASES:
            if case not in real_shapes.EULER_CASES:
                continue
            noise = np.random.default_rng(7 + int(geo * 1e4)).standard_normal(p.shape) / np.sqrt(3)
            basis = real_shapes.basis_for(p + geo * diameter * noise, n_eigs)
            crng = np.random.default_rng([seed, zlib.crc32(case.encode())])
            fv = (values + fun * np.ptp(values, axis=0) * crng.standard_normal(values.shape))[:, 0]  # as real_shapes
            cp = eg.critical_points(basis, fv)
            old = eg.critical_points(basis, fv, n_function=basis.n_eigs)
            rows.append([name, case, real_shapes.EULER[name], cp.euler_characteristic, len(cp),
                         f"{old.euler_characteristic} ({len(old)})"])
            print(rows[-1], flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[10000, 30000])
    ap.add_argument("--geometry", choices=("raw", "fan"), default="fan")
    ap.add_argument("--shapes", nargs="*", default=None, help="substrings of shape names to run")
    ap.add_argument("--critical", action="store_true",
                    help="instead: critical_points of real_shapes.py's f1 on its Euler cases (its bases, cached)")
    ap.add_argument("--eigs", type=int, default=100, help="eigenpairs of the bases (with --critical)")
    ap.add_argument("--repeat", type=int, default=1, help="time the fans this many times, keep the best")
    ap.add_argument("--label", default="", help="a heading for the table (e.g. the commit measured)")
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    args = ap.parse_args(argv)
    if args.critical:
        rows = critical(args.points[0], args.eigs)
        text = "\n".join([f"Command: `python benchmarks/euler_real.py --critical --points {args.points[0]}`.", "",
                          "| shape | case | surface's Euler | Euler of the critical points (adaptive) | critical points "
                          "| K1 = N: Euler (points) |", "|---|---|---|---|---|---|"]
                         + ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]) + "\n"
        print(text)
        if args.markdown:
            with open(args.markdown, "a") as fh:
                fh.write(text + "\n")
        return 0
    rows = []
    for n in args.points:
        rows += measure(n, args.geometry, args.shapes, args.repeat)
    command = (f"python benchmarks/euler_real.py --points {' '.join(map(str, args.points))} "
               f"--geometry {args.geometry}" + (f" --repeat {args.repeat}" if args.repeat > 1 else ""))
    lines = ([f"### {args.label}", ""] if args.label else []) + [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other work (times are noisy), "
        f"Python {platform.python_version()}; command: `{command}`.", "",
        "| shape | geometry noise | points | surface's Euler | fans' V - E + F | index sum of a random function "
        "| open edges | non-manifold edges | points not closed | fans (s)" + (f", best of {args.repeat}" if args.repeat > 1 else "") + " |", "|" + "---|" * 10]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    print_table(lines, args.markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
