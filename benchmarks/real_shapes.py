"""The default eigen-gradient on real shapes, clean and noisy, against the best estimate in hindsight.

Shapes: PyMeshLab's bunny (open, holes at the base), cow (closed), bone (closed) and a trefoil
torus-knot tube built here (closed, genus 1, thin). Each is sampled area-uniformly (i.i.d.,
``N_POINTS`` points) as a point cloud. Ambient functions of the normalised position; the truth is
their ambient gradient projected on the mesh's area-weighted vertex normals, interpolated
barycentrically at the samples (the smooth surface the mesh stands for).

Cases: clean; function noise of 1%, 3%, 10% of the range; geometry noise (RMS) of 0.25%, 0.5%, 1%
of the diameter, f evaluated at the clean sample; both (3% and 0.5%). One basis per shape and
geometry, reused across functions and function-noise cases. For every case:

- ``default``: ``eigen_gradient(basis, f)`` (the public default, whatever it is today);
- ``best``: the best in hindsight of the eigen-gradient at any K1 <= N (a grid), with and
  without ``smooth_geometry``, and of ``fit_gradient`` at k from 10 to 60;
- ``fit15``: ``fit_gradient(k=15)``; ``K1=N``: the previous default (``n_function=N``);
- the noise estimate against the true standard deviation of the function noise;
- time of the default against ``n_function=N`` (today's step) on one basis, first call (the
  geometry's stencils not yet cached) and repeated;
- the Euler characteristic of the default's critical points on the closed shapes.

Run: ``python benchmarks/real_shapes.py [--points 10000] [--eigs 100]`` (a few minutes on two
shared cores; bases cached under ``/tmp/eigengrad_real_shapes``). Writes
``benchmarks/results_real_shapes.md``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
import zlib

import numpy as np

import eigengrad as eg
from eigengrad import shapes
from eigengrad.fileio import atomic_output
from eigengrad.gradient import _neighbourhoods as default_neighbourhoods

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results_real_shapes.md")
CACHE = "/tmp/eigengrad_real_shapes"
FUNCTION_NOISE = (0.01, 0.03, 0.10)
GEOMETRY_NOISE = (0.0025, 0.005, 0.01)
CASES = ([("clean", 0.0, 0.0)] + [(f"f {100 * s:g}%", 0.0, s) for s in FUNCTION_NOISE]
         + [(f"geom {100 * s:g}%", s, 0.0) for s in GEOMETRY_NOISE] + [("both 0.5% / 3%", 0.005, 0.03)])
K1_GRID = (5, 10, 15, 20, 30, 40, 50, 60, 70, 80, 90, 100, 120, 150, 200)
FIT_K = (10, 15, 20, 30, 40, 50, 60)


def sample_meshes_dir() -> str:
    import pymeshlab

    return os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")


def load_mesh(name: str):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(sample_meshes_dir(), name))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    return m.vertex_matrix().astype(float), m.face_matrix().astype(np.int64)


def torus_knot(p: int = 2, q: int = 3, n_u: int = 600, n_v: int = 40, tube: float = 0.18):
    """A closed tube around the (p, q) torus knot: genus 1, thin relative to its length."""
    t = np.linspace(0, 2 * np.pi, n_u, endpoint=False)
    r = 1.0 + 0.45 * np.cos(q * t)
    c = np.c_[r * np.cos(p * t), r * np.sin(p * t), 0.45 * np.sin(q * t)]
    dc = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    T = dc / np.linalg.norm(dc, axis=1, keepdims=True)
    N = np.cross(T, [0.0, 0.0, 1.0])
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    B = np.cross(T, N)
    v = np.linspace(0, 2 * np.pi, n_v, endpoint=False)
    verts = (c[:, None, :] + tube * (np.cos(v)[None, :, None] * N[:, None, :]
                                     + np.sin(v)[None, :, None] * B[:, None, :])).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u), np.arange(n_v), indexing="ij")
    a = i * n_v + j
    b = ((i + 1) % n_u) * n_v + j
    c2 = ((i + 1) % n_u) * n_v + (j + 1) % n_v
    d = i * n_v + (j + 1) % n_v
    faces = np.concatenate([np.c_[a.ravel(), b.ravel(), c2.ravel()], np.c_[a.ravel(), c2.ravel(), d.ravel()]])
    return verts, faces


def shapes_list():
    return {"bunny (open)": load_mesh("bunny10k_textured.obj"), "cow (closed)": load_mesh("cow.obj"),
            "bone (closed)": load_mesh("bone.ply"), "torus knot (closed, genus 1)": torus_knot()}


#: Euler characteristic of the closed surfaces the meshes stand for (the cow's mesh has V - E + F
#: = 1 from a pinched vertex; its surface is a sphere's).
EULER = {"cow (closed)": 2, "bone (closed)": 2, "torus knot (closed, genus 1)": 0}
#: Cases whose critical points are counted (the index rule, the adaptive default, f1).
EULER_CASES = ("clean", "f 3%", "geom 0.5%", "both 0.5% / 3%")


def functions(p, centre, size):
    """Two ambient functions of the normalised position and their ambient gradients: (n, 2), (n, 2, 3)."""
    q = (p - centre) / size
    f1 = np.sin(3 * q[:, 0]) * np.cos(2 * q[:, 1]) + q[:, 2]
    g1 = np.c_[3 * np.cos(3 * q[:, 0]) * np.cos(2 * q[:, 1]), -2 * np.sin(3 * q[:, 0]) * np.sin(2 * q[:, 1]),
               np.ones(len(q))]
    arg = 4 * q[:, 0] - 3 * q[:, 1] + 5 * q[:, 2]
    f2 = np.cos(arg)
    g2 = -np.sin(arg)[:, None] * np.array([4.0, -3.0, 5.0])
    return np.c_[f1, f2], np.stack([g1, g2], axis=1) / size


def sampled_truth(v, f, n: int, seed: int = 0):
    """Area-uniform samples of a mesh, the two functions there, their ambient gradients and the
    truth (those projected on the interpolated vertex normals): (n, 3), (n, 2), (n, 2, 3), (n, 2, 3)."""
    p, tri, bary = shapes.sample_mesh_surface(v, f, n, seed)
    normals = np.einsum("ni,nid->nd", bary, eg.mesh_vertex_normals(v, f)[f[tri]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    values, ambient = functions(p, v.mean(axis=0), np.ptp(v, axis=0).max())
    truth = ambient - np.einsum("nmd,nd->nm", ambient, normals)[..., None] * normals[:, None, :]
    return p, values, ambient, truth


def angle_errors(g, truth):
    """Per-point angles (deg) between (n, m, 3) fields; a zero estimate counts 90 degrees."""
    ng, nt = np.linalg.norm(g, axis=-1), np.linalg.norm(truth, axis=-1)
    denom = ng * nt
    cos = np.divide(np.einsum("nmd,nmd->nm", g, truth), denom, out=np.zeros_like(denom), where=denom > 0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def basis_for(points, n_eigs):
    """The point-cloud basis, cached by the points, N and the source of the modules that build it."""
    os.makedirs(CACHE, exist_ok=True)
    h = hashlib.sha1(points.tobytes() + str(n_eigs).encode())
    for module in ("laplacian", "areas", "neighbors"):  # what the operator is built from
        with open(os.path.join(os.path.dirname(eg.__file__), module + ".py"), "rb") as fh:
            h.update(fh.read())
    path = os.path.join(CACHE, h.hexdigest()[:20] + ".npz")
    if os.path.exists(path):
        return eg.SpectralBasis.load(path)
    b = eg.SpectralBasis.from_points(points, n_eigs=n_eigs)
    b.save(path)
    return b


def timed(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def frames_floor(basis, ambient, truth, scale):
    """Mean angle (deg) of the exact ambient gradients projected on the default's tangent planes
    (after its handling of the noise in the positions; under noisy positions the planes of the
    stencils' widths, ``scale.normals``): the part of the error that comes from the planes alone."""
    if scale.normals is not None:
        nrm = scale.normals  # (n, m, 3)
    else:
        # The planes of the neighbours each function's fits spanned (the nearer width where blended).
        nrm = np.empty(ambient.shape)
        for j, k in enumerate(np.rint(np.atleast_1d(scale.neighbours)).astype(int)):
            geom, _ = default_neighbourhoods(basis, int(k), None, None, basis.n_eigs, "chain")
            nrm[:, j] = geom.frames[:, :, 2]
    proj = ambient - np.einsum("nmd,nmd->nm", ambient, nrm)[..., None] * nrm
    return angle_errors(proj, truth).mean(axis=0)


def run(n_points: int, n_eigs: int, seed: int = 0, shape_names=None):
    rows, timing, notes, euler = [], [], [], []
    for name, (v, f) in shapes_list().items():
        if shape_names and not any(s in name for s in shape_names):
            continue
        p, values, ambient, truth = sampled_truth(v, f, n_points, seed)
        diameter = 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))
        bases = {}
        for case, geo, fun in CASES:
            crng = np.random.default_rng([seed, zlib.crc32(case.encode())])
            if geo not in bases:
                q = p + geo * diameter * np.random.default_rng(7 + int(geo * 1e4)).standard_normal(p.shape) / np.sqrt(3)
                t0 = time.perf_counter()
                bases[geo] = basis_for(q, n_eigs)
                notes.append(f"{name}, geometry noise {100 * geo:g}%: basis {time.perf_counter() - t0:.1f} s")
            basis = bases[geo]
            q = basis.points
            sd = fun * np.ptp(values, axis=0)
            fv = values + sd * crng.standard_normal(values.shape)
            basis.geometry.cache.clear()
            t0 = time.perf_counter()
            eg.eigen_gradient(basis, fv)
            t_first = time.perf_counter() - t0
            basis.geometry.cache.clear()
            t0 = time.perf_counter()
            eg.eigen_gradient(basis, fv, n_function=basis.n_eigs)
            t_first_old = time.perf_counter() - t0
            default, t_default = timed(lambda: eg.eigen_gradient(basis, fv))
            scale = eg.infer_scale(basis, fv)
            floor = frames_floor(basis, ambient, truth, scale)
            est = np.atleast_1d(eg.estimate_noise(basis, fv))
            k1n, t_old = timed(lambda: eg.eigen_gradient(basis, fv, n_function=basis.n_eigs))
            cands = {}
            for k1 in [k for k in K1_GRID if k <= basis.n_eigs]:
                for sg in (False, True):
                    cands[f"K1={k1}{' sg' if sg else ''}"] = eg.eigen_gradient(basis, fv, n_function=k1,
                                                                              smooth_geometry=sg)
            for k in FIT_K:
                cands[f"fit k={k}"] = eg.fit_gradient(q, fv, k=k)
            for j in range(values.shape[1]):
                err = {key: angle_errors(g[:, j:j + 1], truth[:, j:j + 1]).mean() for key, g in cands.items()}
                best_key = min(err, key=err.get)
                d = angle_errors(default[:, j:j + 1], truth[:, j:j + 1]).mean()
                rows.append(dict(shape=name, case=case, fn=f"f{j + 1}", default=d, best=err[best_key],
                                 best_key=best_key, fit15=err["fit k=15"],
                                 old=angle_errors(k1n[:, j:j + 1], truth[:, j:j + 1]).mean(),
                                 sd=sd[j], est=est[j], k1=int(np.atleast_1d(scale.n_function)[j]),
                                 kept=float(np.atleast_1d(scale.kept)[j]), noisy=bool(geo or fun),
                                 floor=floor[j]))
                r = rows[-1]
                print(f"{name:30s} {case:16s} f{j+1}: default {d:6.2f} best {r['best']:6.2f} ({best_key:12s}) "
                      f"fit15 {r['fit15']:6.2f} K1=N {r['old']:6.2f} | sd {r['sd']:.4f} est {r['est']:.4f} "
                      f"K1 {r['k1']} kept {r['kept']:.2f}", flush=True)
            timing.append((name, case, t_default, t_old, t_first, t_first_old))
            if name in EULER and case in EULER_CASES:
                cp = eg.critical_points(basis, fv[:, 0])
                old = eg.critical_points(basis, fv[:, 0], n_function=basis.n_eigs)
                euler.append((name, case, EULER[name], cp.euler_characteristic, len(cp),
                              f"{old.euler_characteristic} ({len(old)})", cp.scale.summary()))
                print("   critical points:", euler[-1], flush=True)
    return rows, timing, notes, euler


def report(rows, timing, notes, euler, n_points, n_eigs, command):
    lines = ["# Real shapes: the default eigen-gradient against the best in hindsight", "",
             f"Command: `{command}`. {n_points} area-uniform i.i.d. samples per shape, {n_eigs} eigenpairs, "
             "point-cloud bases (Voronoi-Laplace); the default's fits over its own neighbours (10 where f "
             "and the positions are clean, 15 where either is noisy), the candidates' eigen-gradients and "
             "the K1=N step over the paper's 10. Machine: x86_64, 2 cores shared with other jobs "
             "(timings are ratios within one run).", "",
             "Mean angle error (deg) against the ambient gradient projected on the interpolated vertex "
             "normals. `best` is the best in hindsight over the eigen-gradient at K1 in "
             f"{list(K1_GRID)} (<= N) with and without `smooth_geometry`, and `fit_gradient` at k in "
             f"{list(FIT_K)}. Noise: true sd of the function noise against `estimate_noise`.", "",
             "`planes` is the mean angle of the exact ambient gradient projected on the default's tangent "
             "planes: what the planes alone cost (the geometry-noise cases are dominated by it).", "",
             "| shape | case | f | default | best (which) | default / best | default / fit k=15 | K1=N (previous) "
             "| planes | noise sd: true / estimated | K1 chosen | kept |", "|" + "---|" * 12]
    for r in rows:
        ratio_est = (f"{r['sd']:.4g} / {r['est']:.4g}" + (f" ({100 * (r['est'] / r['sd'] - 1):+.0f}%)" if r["sd"] > 0 else ""))
        lines.append(f"| {r['shape']} | {r['case']} | {r['fn']} | {r['default']:.2f} | {r['best']:.2f} ({r['best_key']}) | "
                     f"{r['default'] / r['best']:.2f} | {r['default'] / r['fit15']:.2f} | {r['old']:.2f} | "
                     f"{r['floor']:.2f} | {ratio_est} | {r['k1']} | {r['kept']:.2f} |")
    d_best = np.array([r["default"] / r["best"] for r in rows])
    d_fit = np.array([r["default"] / r["fit15"] for r in rows])
    clean = np.array([r["case"] == "clean" for r in rows])
    est_err = np.array([abs(r["est"] / r["sd"] - 1) for r in rows if r["sd"] > 0])
    lines += ["", "## Summary against the targets", "",
              "| target | result |", "|---|---|",
              f"| default <= 1.1x best in hindsight | {np.count_nonzero(d_best <= 1.1)} of {d_best.size}; median "
              f"{np.median(d_best):.2f}x, worst {d_best.max():.2f}x |",
              f"| clean: default <= 1.0x fit k=15 | {np.count_nonzero(d_fit[clean] <= 1.0)} of {clean.sum()}; worst "
              f"{d_fit[clean].max():.2f}x |",
              f"| noisy: default <= 0.8x fit k=15 | {np.count_nonzero(d_fit[~clean] <= 0.8)} of {(~clean).sum()}; "
              f"median {np.median(d_fit[~clean]):.2f}x, worst {d_fit[~clean].max():.2f}x |",
              f"| function noise estimate within 25% | {np.count_nonzero(est_err <= 0.25)} of {est_err.size}; worst "
              f"{100 * est_err.max():.0f}% |"]
    t = np.array([row[2:] for row in timing])
    lines += [f"| time: default <= 2x the K1=N step (two functions; first call on a basis, stencils not cached) | "
              f"median {np.median(t[:, 2] / t[:, 3]):.2f}x, worst {np.max(t[:, 2] / t[:, 3]):.2f}x (median "
              f"{1e3 * np.median(t[:, 2]):.0f} ms against {1e3 * np.median(t[:, 3]):.0f} ms) |",
              f"| the same, repeated call (stencils cached) | median {np.median(t[:, 0] / t[:, 1]):.2f}x, worst "
              f"{np.max(t[:, 0] / t[:, 1]):.2f}x (median {1e3 * np.median(t[:, 0]):.0f} ms against "
              f"{1e3 * np.median(t[:, 1]):.0f} ms) |"]
    if euler:
        lines += [f"| Euler characteristic of the default's critical points on the closed shapes | "
                  f"{sum(e[2] == e[3] for e in euler)} of {len(euler)} |", "",
                  "## Critical points (index rule, adaptive default, f1)", "",
                  "The Euler sum of the index rule is that of the fans' triangulation whatever the function, "
                  "so a miss is the fans' (points left open where neighbouring fans disagree), as the "
                  "explicit K1 = N column shows.", "",
                  "| shape | case | surface's Euler | found (adaptive) | critical points | K1 = N: found (points) "
                  "| inferred scale |", "|---|---|---|---|---|---|---|"]
        lines += ["| " + " | ".join(str(x) for x in e) + " |" for e in euler]
    lines += ["", "Bases: " + "; ".join(notes) + "."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10000)
    ap.add_argument("--eigs", type=int, default=100)
    ap.add_argument("--shapes", nargs="*", default=None, help="substrings of shape names to run")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)
    rows, timing, notes, euler = run(args.points, args.eigs, shape_names=args.shapes)
    cmd = "python benchmarks/real_shapes.py" + ("" if args.points == 10000 else f" --points {args.points}") + (
        "" if args.eigs == 100 else f" --eigs {args.eigs}")
    text = report(rows, timing, notes, euler, args.points, args.eigs, cmd)
    print(text)
    if not args.no_write and not args.shapes:
        with atomic_output(RESULTS) as tmp:
            with open(tmp, "w") as fh:
                fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
