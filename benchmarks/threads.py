"""Run-to-run spread of one basis under three thread settings, each run in its own process.

Settings: ``library`` (BLAS and OpenMP at their own defaults, eigengrad's thread control
switched off: what eigengrad did before it set its threads), ``OPENBLAS_NUM_THREADS=1`` (a
user's own setting, which eigengrad leaves as it is) and ``eigengrad`` (its own default,
:mod:`eigengrad.solvers.threads`). The runs are interleaved so that a change in the machine's
load hits every setting alike. Times are of ``SpectralBasis.from_points`` / ``from_mesh`` only
(no file reading); prints a markdown table and appends it to the given file.

    python benchmarks/threads.py --runs 5 --markdown benchmarks/results_threads.md
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from report import print_table  # noqa: E402
from speed import bunny_points  # noqa: E402  (the benchmark folder is no package)

CHILD = r"""
import json, sys, time
import numpy as np
import eigengrad as eg
from eigengrad.solvers import threads
if sys.argv[2] == "library":
    threads.THREAD_CONTROL = False
data = np.load(sys.argv[1])
t = time.perf_counter()
if "faces" in data.files:
    b = eg.SpectralBasis.from_mesh(data["points"], data["faces"], int(sys.argv[3]))
else:
    b = eg.SpectralBasis.from_points(data["points"], int(sys.argv[3]))
print(json.dumps({"seconds": time.perf_counter() - t, "residual": b.residual,
                  "lambda_last": float(b.eigenvalues[-1])}))
"""

SETTINGS = {"library": {}, "OPENBLAS_NUM_THREADS=1": {"OPENBLAS_NUM_THREADS": "1"}, "eigengrad": {}}
USER_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def shapes_to_time(points: int, folder: str) -> dict:
    """A cloud of ``points`` samples of the bunny and PyMeshLab's cow mesh, saved as .npz."""
    import pymeshlab

    out = {}
    cloud = os.path.join(folder, "cloud.npz")
    np.savez(cloud, points=bunny_points(points)[0])
    out[f"bunny cloud, {points} points"] = cloud
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes", "cow.obj"))
    m = ms.current_mesh()
    mesh = os.path.join(folder, "mesh.npz")
    np.savez(mesh, points=m.vertex_matrix().astype(np.float64), faces=m.face_matrix().astype(np.int64))
    out[f"cow mesh, {m.vertex_number()} vertices"] = mesh
    return out


def run(path: str, setting: str, n_eigs: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in USER_VARS}
    env.update(SETTINGS[setting])
    done = subprocess.run([sys.executable, "-c", CHILD, path, setting, str(n_eigs)], env=env,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--n-eigs", type=int, default=100)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--folder", default="/tmp")
    ap.add_argument("--markdown")
    ap.add_argument("--section", default=None,
                    help="also put the table in this marked section of benchmarks/RESULTS.md")
    args = ap.parse_args(argv)
    lines = [f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
             f"command: `python benchmarks/threads.py {' '.join(argv or sys.argv[1:])}`; {args.n_eigs} eigenpairs, "
             f"{args.runs} runs per setting, interleaved, each in its own process.", "",
             "| shape | setting | median s | min s | max s | max / min | residual |", "|---|---|---|---|---|---|---|"]
    for name, path in shapes_to_time(args.points, args.folder).items():
        times = {s: [] for s in SETTINGS}
        residual = {}
        for _ in range(args.runs):
            for s in SETTINGS:
                r = run(path, s, args.n_eigs)
                times[s].append(r["seconds"])
                residual[s] = r["residual"]
        for s, t in times.items():
            t = np.array(t)
            lines.append(f"| {name} | {s} | {np.median(t):.2f} | {t.min():.2f} | {t.max():.2f} | "
                         f"{t.max() / t.min():.2f} | {residual[s]:.1e} |")
            print(lines[-1], flush=True)
    print_table(lines, args.markdown, section=args.section)


if __name__ == "__main__":
    main()
