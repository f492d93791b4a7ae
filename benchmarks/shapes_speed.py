"""Speed of the whole pipeline against the sparse peer on several shapes, over repeated runs.

For each shape: eigengrad (``SpectralBasis.from_points`` with ``--pairs`` eigenpairs and the
default gradient of f = z, as in ``speed.py``) and the peer (``robust_laplacian`` +
``scipy.sparse.linalg.eigsh`` with the same number of pairs), each run in a process of its own,
the two sides alternating, ``--runs`` times. Reported per side: the median total, its spread
(max / min over the runs) and the largest peak memory; the ratio is of the medians. The shapes
are Poisson-disk samplings of PyMeshLab's bunny and airplane (thin wings and tail), of the
genus-3 implicit surface of ``geometry_noise.py`` and of the torus knot of ``real_shapes.py``.

    python benchmarks/shapes_speed.py --points 100000 --pairs 100 --runs 5 --section shapes-speed
    python benchmarks/shapes_speed.py --points 30000 --pairs 300 --runs 5 --section shapes-speed-300
    python benchmarks/shapes_speed.py --points 30000 --pairs 100 300 1000 --runs 1 --shapes bunny --section pairs-scaling
"""

from __future__ import annotations

import argparse
import os
import platform
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import print_table  # noqa: E402
from speed import child_result, run_child, sample_mesh, sample_meshes_folder  # noqa: E402

#: What each shape stands for in the report.
SHAPES = {"bunny": "bunny (scan, open)", "airplane": "airplane (thin wings and tail)",
          "genus3": "genus-3 surface", "torus-knot": "torus knot (thin tube, genus 1)"}
#: The stages of eigengrad's progress reported per shape (median seconds).
STAGES = ("neighbours", "areas", "eigensolve", "subsample", "prolongate", "refine")


def shape_points(shape: str, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Poisson-disk samples of ``shape`` (a key of :data:`SHAPES`) and its normals there."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    if shape in ("bunny", "airplane"):
        ms.load_new_mesh(os.path.join(sample_meshes_folder(), f"{shape}.obj"))
    elif shape == "genus3":
        from geometry_noise import genus3

        v, f, _ = genus3()
        ms.add_mesh(pymeshlab.Mesh(v, f))
    elif shape == "torus-knot":
        from real_shapes import torus_knot

        v, f = torus_knot()
        ms.add_mesh(pymeshlab.Mesh(v, f))
    else:
        raise ValueError(f"shape must be one of {', '.join(SHAPES)}, got {shape!r}")
    return sample_mesh(ms, n, seed)


def spread(values: list[float]) -> float:
    """max / min of the runs' times."""
    return max(values) / min(values)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100000)
    ap.add_argument("--pairs", type=int, nargs="+", default=[100], help="eigenpairs, both sides; several make rows each")
    ap.add_argument("--runs", type=int, default=5, help="runs of each side per shape")
    ap.add_argument("--shapes", nargs="+", choices=tuple(SHAPES), default=["bunny", "airplane", "genus3"])
    ap.add_argument("--timeout", type=float, default=1800, help="seconds allowed to one run of one side")
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    ap.add_argument("--section", default=None,
                    help="also put the table in this marked section of benchmarks/RESULTS.md")
    ap.add_argument("--child", choices=("ours", "peer"), default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.points < 100 or min(args.pairs) < 2 or args.runs < 1:
        ap.error(f"need --points >= 100, --pairs >= 2, --runs >= 1; got {args.points}, {args.pairs}, {args.runs}")
    if args.child:
        p, normals = shape_points(args.shapes[0], args.points)
        child_result(args.child, p, normals, args.pairs[0], "auto")
        return 0

    lines = [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"command: `python benchmarks/shapes_speed.py --points {args.points} --pairs {' '.join(map(str, args.pairs))} "
        f"--runs {args.runs} "
        f"--shapes {' '.join(args.shapes)}`; each side runs in its own process, the two alternating; times are "
        "medians over the runs in seconds (runs: those that finished, eigengrad / peer), spread is max / min, "
        "peak GB the largest over the runs; the load average is taken after each shape's runs.", "",
        "| shape | points | pairs | runs | eigengrad | spread | peak GB | peer | spread | peer peak GB | ratio | "
        + " | ".join(STAGES) + " | 1 gradient | f = z error % / deg | load average |",
        "|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(STAGES) + "---|---|---|"]
    for shape, pairs in [(shape, pairs) for shape in args.shapes for pairs in args.pairs]:
        ours, peer = [], []
        for run in range(args.runs):
            common = ["--shapes", shape, "--points", str(args.points), "--pairs", str(pairs)]
            q = run_child(__file__, ["peer", *common], args.timeout)
            o = run_child(__file__, ["ours", *common], args.timeout)
            if q:
                peer.append(q)
            if o:
                ours.append(o)
            print(f"{shape}, {pairs} pairs, run {run + 1}: eigengrad {o['total'] if o else float('nan'):.1f} s, "
                  f"peer {q['total'] if q else float('nan'):.1f} s", flush=True)
        load = os.getloadavg()[0]
        if not ours or not peer:
            lines.append(f"| {SHAPES[shape]} | {args.points} | {pairs} | did not finish within "
                         f"{args.timeout:.0f} s: {'eigengrad' if not ours else ''} {'peer' if not peer else ''} |")
            continue
        t_o, t_q = [o["total"] for o in ours], [q["total"] for q in peer]
        stages = " | ".join(f"{np.median([o.get(s, 0.0) for o in ours]):.1f}" for s in STAGES)
        lines.append(
            f"| {SHAPES[shape]} | {args.points} | {pairs} | {len(t_o)} / {len(t_q)} | {np.median(t_o):.1f} | {spread(t_o):.2f} | "
            f"{max(o['peak_gb'] for o in ours):.2f} | {np.median(t_q):.1f} | {spread(t_q):.2f} | "
            f"{max(q['peak_gb'] for q in peer):.2f} | {np.median(t_o) / np.median(t_q):.2f} | {stages} | "
            f"{np.median([o['gradient'] for o in ours]):.2f} | "
            f"{np.median([o['error'] for o in ours]):.2f} / {np.median([o['angle'] for o in ours]):.2f} | {load:.1f} |")
    print_table(lines, args.markdown, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
