"""``eigengrad batch`` on 20 files of 10,000 points: a plain loop over the files in one process
(the peer: the same per-file code, no Dask), then a local Dask cluster of 1 and of 2
single-threaded workers. Writes ``benchmarks/results_batch.md``.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/batch.py [--files 20] [--points 10000]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time

import numpy as np
from report import print_table

from eigengrad import batch, meshio, shapes

HERE = os.path.dirname(os.path.abspath(__file__))


def _files(folder: str, n_files: int, n_points: int) -> None:
    """Ellipsoids of several proportions, non-uniformly sampled (polar), one per seed."""
    for i in range(n_files):
        p = shapes.sample_sphere(n_points, "polar", seed=i)
        p *= np.array([1.0, 1.0 + 0.05 * (i % 5), 1.0 + 0.1 * (i % 3)])
        meshio.write_ply(os.path.join(folder, f"scan{i:02d}.ply"), p)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", type=int, default=20)
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--n-eigs", type=int, default=30)
    parser.add_argument("--output", default=os.path.join(HERE, "results_batch.md"))
    parser.add_argument("--section", default=None,
                    help="also put the table in this marked section of benchmarks/RESULTS.md")
    args = parser.parse_args(argv)
    options = ["--source", "z", "--n-eigs", str(args.n_eigs)]
    rows = []
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as work:
        scans = os.path.join(work, "scans")
        os.makedirs(scans)
        _files(scans, args.files, args.points)
        inputs = batch.collect_inputs(scans)

        out = os.path.join(work, "loop")
        os.makedirs(out)
        started = time.perf_counter()
        loop = [batch.process_file(job) for job in batch.plan_jobs("critical", inputs, options, out_dir=out)]
        rows.append(("plain loop, one process (no Dask)", time.perf_counter() - started, loop))

        for workers in (1, 2):
            started = time.perf_counter()
            result = batch.run_batch("critical", scans, options, out_dir=os.path.join(work, f"dask{workers}"),
                                     n_workers=workers, progress=False)
            rows.append((f"Dask local cluster, {workers} worker{'s' if workers > 1 else ''} x 1 thread",
                         time.perf_counter() - started, result))
        # Every run found the same critical points in every file.
        counts = [[(r["minima"], r["saddles"], r["maxima"]) for r in result] for _, _, result in rows]
        same = all(c == counts[0] for c in counts)
        failed = sum(r["status"] != "done" for _, _, result in rows for r in result)

    lines = [
        "# eigengrad batch: 20 files on Dask",
        "",
        f"Command: `OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/batch.py --files {args.files} "
        f"--points {args.points} --n-eigs {args.n_eigs}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; 1-minute load "
        f"average {load_before:.1f} before and {os.getloadavg()[0]:.1f} after the runs.",
        "",
        f"Each file: `eigengrad critical FILE --source z --n-eigs {args.n_eigs}` on {args.points:,} "
        f"points of a non-uniformly sampled ellipsoid. Times include the cluster's start.",
        "",
        "| run | wall time (s) | per file (s) | vs the plain loop |",
        "|---|---:|---:|---:|",
    ]
    base = rows[0][1]
    for name, seconds, _ in rows:
        lines.append(f"| {name} | {seconds:.1f} | {seconds / args.files:.2f} | {base / seconds:.2f}x |")
    lines += ["", f"Same critical points in every file in all three runs: {same}; failed files: {failed}.", ""]
    print_table(lines, args.output, append=False, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
