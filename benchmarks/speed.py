"""Speed of the whole pipeline against a sparse peer, on points of a real shape.

For each size: eigengrad (neighbours, areas, operator, 100 eigenpairs, one eigen-gradient, the same
again with the fit weights kept, ten at once with the weights computed afresh) and the peer, ``robust_laplacian.point_cloud_laplacian`` + ``scipy.sparse.linalg.eigsh``
(100 pairs, shift-invert), in the same run; the points are a Poisson-disk sampling of
PyMeshLab's bunny. The accuracy column is the eigen-gradient of the height f = z against its
exact surface gradient e_z - (e_z . n) n, with n the bunny's normal at each sample (relative L2
error of the field and median angle, over the points where the exact gradient is longer than 0.2;
the quadratic-fit baseline's error beside it). Prints a markdown table and appends it to the given
file.

    python benchmarks/speed.py --points 10000 --markdown benchmarks/results_speed.md
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time

import numpy as np
from report import print_table


def sample_mesh(ms, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Poisson-disk samples of the current mesh of the PyMeshLab MeshSet ``ms`` and the
    unit surface normals there."""
    mesh = ms.current_mesh_id()
    # Ask for a few more samples than needed, then keep a random subset of exactly n.
    ms.generate_sampling_poisson_disk(samplenum=int(n * 1.15), exactnumflag=False)
    if ms.current_mesh().vertex_number() < n:
        ms.set_current_mesh(mesh)
        ms.generate_sampling_montecarlo(samplenum=n)
    p = ms.current_mesh().vertex_matrix().astype(np.float64)
    normals = ms.current_mesh().vertex_normal_matrix().astype(np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    keep = np.random.default_rng(seed).choice(p.shape[0], n, replace=False)
    return p[keep], normals[keep]


def sample_meshes_folder() -> str:
    """PyMeshLab's folder of sample meshes (bunny, airplane, cow, ...)."""
    import pymeshlab

    return os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")


def bunny_points(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Poisson-disk samples of the bunny and the unit surface normals there."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(sample_meshes_folder(), "bunny.obj"))
    return sample_mesh(ms, n, seed)


def height_gradient_error(p: np.ndarray, normals: np.ndarray, gradient: np.ndarray) -> tuple[float, float]:
    """Relative L2 error (%) and median angle (deg) of a gradient of f = z against the exact one."""
    exact = np.array([0.0, 0.0, 1.0]) - normals[:, 2:3] * normals
    length = np.linalg.norm(exact, axis=1)
    scale = np.ptp(p[:, 2])  # f = z / ptp(z) has unit range, gradient e_z / ptp(z)
    g = gradient * scale
    use = length > 0.2
    rel = np.linalg.norm(g[use] - exact[use]) / np.linalg.norm(exact[use])
    cos = np.einsum("ij,ij->i", g[use], exact[use]) / (np.linalg.norm(g[use], axis=1) * length[use] + 1e-300)
    return 100 * rel, float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1)))))


def run_eigengrad(p: np.ndarray, normals: np.ndarray, n_eigs: int, solver: str = "auto") -> dict:
    import eigengrad as eg
    from eigengrad.progress import Progress

    prog = Progress()
    t0 = time.perf_counter()
    basis = eg.SpectralBasis.from_points(p, n_eigs=n_eigs, solver=solver, progress=prog)
    t_basis = time.perf_counter() - t0
    f = (p[:, 2] - p[:, 2].mean()) / np.ptp(p[:, 2])
    t0 = time.perf_counter()
    gradient = eg.eigen_gradient(basis, f)
    t_grad = time.perf_counter() - t0
    t0 = time.perf_counter()
    eg.eigen_gradient(basis, f)
    t_again = time.perf_counter() - t0  # the fit weights are kept with the basis' geometry
    F = np.stack([np.sin((i + 1) * p[:, i % 3] / np.ptp(p[:, i % 3])) for i in range(10)], axis=1)
    basis.geometry.cache.clear()  # ten at once pay for the weights, as the first one did
    t0 = time.perf_counter()
    eg.eigen_gradient(basis, F)
    t_grad10 = time.perf_counter() - t0
    out = {k: v for k, v in prog.timings.items()}
    out.update(total=t_basis + t_grad, gradient=t_grad, gradient_again=t_again, gradient_x10=t_grad10)
    out["error"], out["angle"] = height_gradient_error(p, normals, gradient)
    out["fit_error"], out["fit_angle"] = height_gradient_error(p, normals, eg.fit_gradient(p, f))
    return out


def run_peer(p: np.ndarray, n_eigs: int) -> dict:
    import robust_laplacian
    import scipy.sparse.linalg as sla

    t0 = time.perf_counter()
    L, M = robust_laplacian.point_cloud_laplacian(p)
    t_op = time.perf_counter() - t0
    t0 = time.perf_counter()
    shift = 1e-8 * abs(L).max()
    sla.eigsh(L, k=n_eigs, M=M, sigma=-shift, which="LM")
    t_eig = time.perf_counter() - t0
    return {"operator": t_op, "eigensolve": t_eig, "total": t_op + t_eig, "nnz_per_row": L.nnz / L.shape[0]}


def child_result(kind: str, p: np.ndarray, normals: np.ndarray, n_eigs: int, solver: str) -> None:
    """Run one side on ``p`` in this process and print its timings and peak memory as JSON
    (the line ``RESULT {...}`` that :func:`run_child` reads)."""
    import json

    out = run_peer(p, n_eigs) if kind == "peer" else run_eigengrad(p, normals, n_eigs, solver)
    out["peak_gb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    print("RESULT " + json.dumps(out), flush=True)


def run_child(script: str, args: list[str], timeout: float, package: str | None = None) -> dict | None:
    """``python script --child ARGS`` in a process of its own: the dict its :func:`child_result`
    printed, or None when it failed or ran past ``timeout`` seconds (its error output is shown).
    With ``package``, a folder holding another ``eigengrad`` package, the child imports that one."""
    import json
    import subprocess

    cmd = [sys.executable, script, "--child", *args]
    env = None
    if package:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [package, os.environ.get("PYTHONPATH")])))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    sys.stderr.write(proc.stderr[-2000:])
    return None


def _child(kind: str, n: int, n_eigs: int, solver: str) -> None:
    p, normals = bunny_points(n)
    child_result(kind, p, normals, n_eigs, solver)


def _run_child(kind: str, n: int, n_eigs: int, solver: str, timeout: float, package: str | None = None) -> dict | None:
    return run_child(__file__, [kind, "--points", str(n), "--n-eigs", str(n_eigs), "--solvers", solver], timeout,
                     package)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter, description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[10000])
    ap.add_argument("--n-eigs", type=int, default=100)
    ap.add_argument("--solvers", nargs="+", default=["auto"], help="eigengrad solvers to time (auto, ritz, multilevel, cholespy, superlu)")
    ap.add_argument("--timeout", type=float, default=1800, help="seconds allowed to each side at each size")
    ap.add_argument("--markdown", default=None, help="append the table to this file")
    ap.add_argument("--section", default=None,
                    help="also put the table in this marked section of benchmarks/RESULTS.md")
    ap.add_argument("--baseline", default=None,
                    help="a folder holding an older eigengrad package (e.g. a `git archive` of core/ linked as "
                         "FOLDER/eigengrad), timed in the same run as the row 'baseline'")
    ap.add_argument("--child", choices=("ours", "peer"), default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child, args.points[0], args.n_eigs, args.solvers[0])
        return 0
    rows = []
    for n in args.points:
        peer = _run_child("peer", n, args.n_eigs, "auto", args.timeout)
        for solver in args.solvers:
            if args.baseline:
                rows.append((n, f"{solver}, baseline", _run_child("ours", n, args.n_eigs, solver, args.timeout,
                                                                  args.baseline), peer))
            ours = _run_child("ours", n, args.n_eigs, solver, args.timeout)
            rows.append((n, solver, ours, peer))
            if ours and peer:
                print(f"{n} points, solver {solver}: eigengrad {ours['total']:.1f} s ({ours['peak_gb']:.2f} GB), "
                      f"peer {peer['total']:.1f} s ({peer['peak_gb']:.2f} GB), ratio {ours['total'] / peer['total']:.2f}",
                      flush=True)
    lines = [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}; "
        f"command: `python benchmarks/speed.py --points {' '.join(map(str, args.points))} --n-eigs {args.n_eigs} "
        f"--solvers {' '.join(args.solvers)}"
        f"{' --baseline ' + args.baseline if args.baseline else ''}`; "
        f"load average {os.getloadavg()[0]:.1f} at the end; "
        "each side runs in its own process (peak memory is that process's).", "",
        "| points | solver | neighbours | areas | operator | eigensolve | subsample | prolongate | refine | 1 gradient | again | 10 gradients | eigengrad total | peak GB | f = z error % / deg | fit error % / deg | peer operator | peer eigensolve | peer total | peer peak GB | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, solver, o, q in rows:
        if not o or not q:
            lines.append(f"| {n} | {solver} | did not finish within {args.timeout:.0f} s: {'eigengrad' if not o else ''} {'peer' if not q else ''} |")
            continue
        lines.append(
            f"| {n} | {solver} | {o.get('neighbours', 0):.2f} | {o.get('areas', 0):.2f} | {o.get('operator', 0):.2f} | "
            f"{o.get('eigensolve', 0):.1f} | {o.get('subsample', 0):.1f} | {o.get('prolongate', 0):.1f} | {o.get('refine', 0):.1f} | "
            f"{o['gradient']:.2f} | {o['gradient_again']:.2f} | {o['gradient_x10']:.2f} | {o['total']:.1f} | {o['peak_gb']:.2f} | "
            f"{o['error']:.2f} / {o['angle']:.2f} | {o['fit_error']:.2f} / {o['fit_angle']:.2f} | "
            f"{q['operator']:.2f} | {q['eigensolve']:.1f} | {q['total']:.1f} | {q['peak_gb']:.2f} | {o['total'] / q['total']:.2f} |")
    print_table(lines, args.markdown, section=args.section)
    return 0


if __name__ == "__main__":
    sys.exit(main())
