"""Noise in the geometry and mesh bases on coarse and thin meshes.

Three parts, each against a truth:

1. Figure 3(b)'s surface-noise cases on the sphere (the report's polar sampler, CVT spacing):
   f3 = (sin 5x + 5)(y^3 + 5) e^z with surface noise of 0, 0.25, 0.5 and 1% of the diameter
   (the report's definition: isotropic Gaussian, RMS length that fraction of the diameter), at
   2000 and 10,000 points; mean angle (deg) of the default eigen-gradient
   (``smooth_geometry=None``), of the raw positions (``False``), of the paper's full low-pass
   (``True``) and of the quadratic fit (k = 15); the noise estimate over the true sd.
2. Clean detail and noise on real shapes: PyMeshLab's cow and bunny, 10,000 i.i.d. area-uniform
   samples as point clouds; the truth of an ambient function is its gradient projected on the
   mesh's vertex normals interpolated at the sample; geometry noise 0, 0.25, 0.5, 1% of the
   diameter, f evaluated at the clean sample.
3. Mesh bases on coarse and thin meshes: a thin torus (640 vertices, tube 8 edges round, exact
   normals), a genus-3 implicit surface meshed by PyMeshLab and decimated (2824 vertices, exact
   normals from the implicit function), PyMeshLab's cow, bunny, airplane and bone decimated to
   about 2500 vertices (truth: e_z on the vertex normals' planes). Gradient of z, relative L2
   error of ``eigen_gradient`` with the mesh's own neighbourhoods (now) and with 3-D nearest
   neighbours and PCA frames (before: the same basis with its faces dropped), at the default
   and at K1 = N, against ``mesh_gradient``; the number of vertices where the gradient is far
   from tangent (``|g . n| > 0.5 |g|`` against the vertex normal) and the largest ``|g|``.

Run: ``python benchmarks/geometry_noise.py`` (about ten minutes on two shared cores). Writes
``benchmarks/results_geometry_noise.md``.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np

import eigengrad as eg
from eigengrad import shapes
from eigengrad.fileio import atomic_output
from eigengrad.gradient import pose_geometry_noise
from eigengrad.reproduce import CONTRAST, SAMPLER, gradient_errors, noisy_sample

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results_geometry_noise.md")
N_EIGS = 100
SURFACE = (0.0, 0.0025, 0.005, 0.01)


def _sample_dir():
    import pymeshlab

    return os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")


def _load(name):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(_sample_dir(), name))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    return ms


def _mesh(ms):
    m = ms.current_mesh()
    return m.vertex_matrix().copy(), m.face_matrix().copy()


def decimated(name, n_vertices):
    ms = _load(name)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=2 * n_vertices, preservetopology=True)
    return _mesh(ms)


GENUS3 = "2*y*(y*y-3*x*x)*(1-z*z)+(x*x+y*y)*(x*x+y*y)-(9*z*z-1)*(1-z*z)"


def genus3():
    """The implicit surface GENUS3 = 0 (genus 3), meshed and decimated; exact normals."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.create_implicit_surface(voxelsize=0.05, minx=-1.6, miny=-1.6, minz=-1.2, maxx=1.6, maxy=1.6, maxz=1.2,
                               expr=GENUS3)
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_merge_close_vertices()
    ms.meshing_remove_null_faces()
    ms.meshing_remove_unreferenced_vertices()
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=5550, preservetopology=True, qualitythr=0.5)
    v, f = _mesh(ms)
    x, y, z = v.T
    gx = -12 * x * y * (1 - z * z) + 4 * x * (x * x + y * y)
    gy = 2 * (y * y - 3 * x * x) * (1 - z * z) + 4 * y * y * (1 - z * z) + 4 * y * (x * x + y * y)
    gz = -4 * y * (y * y - 3 * x * x) * z - (18 * z * (1 - z * z) - 2 * z * (9 * z * z - 1))
    n = np.c_[gx, gy, gz]
    return v, f, n / np.linalg.norm(n, axis=1, keepdims=True)


def area_samples(v, f, n, seed):
    """n i.i.d. area-uniform samples of a mesh and its vertex normals interpolated there."""
    rng = np.random.default_rng(seed)
    normals = eg.mesh_vertex_normals(v, f)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    tri = rng.choice(f.shape[0], n, p=area / area.sum())
    a, b = rng.random(n), rng.random(n)
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    w = np.c_[1 - a - b, a, b]
    p = np.einsum("nc,ncd->nd", w, v[f[tri]])
    nrm = np.einsum("nc,ncd->nd", w, normals[f[tri]])
    return p, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def tangent_part(g, n):
    return g - np.einsum("ij,ij->i", g, n)[:, None] * n


def rel(g, truth):
    return float(np.linalg.norm(g - truth) / np.linalg.norm(truth))


def mean_angle(g, truth):
    return gradient_errors(g, truth)["mean_angle"]


# -- 1. figure 3(b) --------------------------------------------------------------------------

def sphere_part(sizes=(2000, 10000)):
    fn = shapes.FUNCTIONS["f3"]
    rows = []
    for n in sizes:
        p = shapes.sample_sphere(n, SAMPLER, 0, spacing="cvt", contrast=CONTRAST)
        truth = shapes.surface_gradient(fn, p)
        for s in SURFACE:
            q, f = noisy_sample(p, fn.value(p), s, 0.0, np.random.default_rng(1000))
            sd = s * 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)) / np.sqrt(3.0)
            basis = eg.SpectralBasis.from_points(q, N_EIGS)
            est = pose_geometry_noise(basis)
            t0 = time.perf_counter()
            default = mean_angle(eg.eigen_gradient(basis, f), truth)
            t_default = time.perf_counter() - t0
            raw = mean_angle(eg.eigen_gradient(basis, f, smooth_geometry=False), truth)
            full = mean_angle(eg.eigen_gradient(basis, f, smooth_geometry=True), truth)
            fit = mean_angle(eg.fit_gradient(q, f, k=15), truth)
            rows.append((n, s, est.sd / sd if sd > 0 else est.sd / est.spacing, est.clean, default, raw, full, fit,
                         t_default))
            print("sphere", rows[-1], flush=True)
    return rows


# -- 2. real shapes as clouds ----------------------------------------------------------------

def real_part(names=("cow.obj", "bunny.obj"), n=10000):
    rows = []
    for name in names:
        v, f = _mesh(_load(name))
        p, nrm = area_samples(v, f, n, seed=1)
        centre, diameter = p.mean(axis=0), 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))
        x = (p - centre) / diameter
        funcs = {"z": (x[:, 2], np.tile([0, 0, 1.0], (n, 1))),
                 "sin": (np.sin(6 * x[:, 0]) * np.cos(4 * x[:, 1]),
                         np.c_[6 * np.cos(6 * x[:, 0]) * np.cos(4 * x[:, 1]),
                               -4 * np.sin(6 * x[:, 0]) * np.sin(4 * x[:, 1]), np.zeros(n)])}
        for s in SURFACE:
            sd = s * diameter / np.sqrt(3.0)
            q = p + sd * np.random.default_rng(2000).standard_normal(p.shape)
            basis = eg.SpectralBasis.from_points(q, N_EIGS)
            est = pose_geometry_noise(basis)
            for fname, (values, grad) in funcs.items():
                truth = tangent_part(grad / diameter, nrm)
                default = mean_angle(eg.eigen_gradient(basis, values), truth)
                raw = mean_angle(eg.eigen_gradient(basis, values, smooth_geometry=False), truth)
                full = mean_angle(eg.eigen_gradient(basis, values, smooth_geometry=True), truth)
                fit = mean_angle(eg.fit_gradient(q, values, k=15), truth)
                rows.append((name.split(".")[0], fname, s, est.sd / sd if sd > 0 else est.sd / est.spacing,
                             est.clean, default, raw, full, fit))
                print("real", rows[-1], flush=True)
    return rows


# -- 3. coarse and thin meshes ---------------------------------------------------------------

def mesh_part():
    meshes = {"thin torus": shapes.torus(), "genus-3 implicit": genus3()}
    for name in ("cow.obj", "bunny.obj", "airplane.obj", "bone.ply"):
        v, f = decimated(name, 2500)
        meshes[name.split(".")[0] + " (decimated)"] = (v, f, None)
    rows = []
    for name, (v, f, exact) in meshes.items():
        vn = eg.mesh_vertex_normals(v, f)
        truth = tangent_part(np.tile([0, 0, 1.0], (len(v), 1)), vn if exact is None else exact)
        basis = eg.SpectralBasis.from_mesh(v, f, n_eigs=N_EIGS)
        before = dataclasses.replace(basis, faces=None)  # 3-D nearest neighbours and PCA frames
        out = {}
        for label, b in (("now", basis), ("before", before)):
            for k1 in (None, basis.n_eigs):
                g = eg.eigen_gradient(b, v[:, 2], n_function=k1)
                mag = np.linalg.norm(g, axis=1)
                off = int(np.sum(np.abs(np.einsum("ij,ij->i", g, vn)) > 0.5 * mag))
                out[(label, k1)] = (rel(g, truth), off, float(mag.max()))
        mg = rel(eg.mesh_gradient(v, f, v[:, 2]), truth)
        rows.append((name, len(v), "exact" if exact is not None else "vertex normals", out, mg,
                     basis.n_eigs))
        print("mesh", rows[-1], flush=True)
    return rows


def write(sphere, real, mesh, seconds):
    lines = ["# Geometry noise and mesh bases on coarse and thin meshes", "",
             f"Command: `python benchmarks/geometry_noise.py` ({seconds / 60:.1f} min; two shared, loaded cores). "
             f"{N_EIGS} eigenpairs throughout; `default` is whatever eigen_gradient's default is at the run "
             "(its scale included).", "",
             "## 1. Figure 3(b)'s surface noise on the sphere (f3, mean angle in degrees)", "",
             "Noise: isotropic Gaussian of RMS length the given fraction of the diameter (the report's); "
             "`estimate/true`: `pose_geometry_noise(basis).sd` over the true per-coordinate sd "
             "(for clean points, over the spacing d0). The paper's figure 3(b): 2.98 deg at 1%.", "",
             "| points | noise | estimate/true | clean | default | raw (`False`) | low-pass (`True`) | fit k=15 | default time (s) |",
             "|---:|---:|---:|:---:|---:|---:|---:|---:|---:|"]
    for n, s, ratio, clean, d, r, t, fit, sec in sphere:
        lines.append(f"| {n} | {100 * s:.2f}% | {ratio:.3f} | {'yes' if clean else 'no'} | {d:.2f} | {r:.2f} | "
                     f"{t:.2f} | {fit:.2f} | {sec:.2f} |")
    lines += ["", "## 2. Real shapes as point clouds (10,000 area-uniform samples, mean angle in degrees)", "",
              "Truth: the ambient gradient on the mesh's interpolated vertex normals' planes; f at the clean samples.",
              "", "| shape | f | noise | estimate/true | clean | default | raw (`False`) | low-pass (`True`) | fit k=15 |",
              "|---|---|---:|---:|:---:|---:|---:|---:|---:|"]
    for shape, fname, s, ratio, clean, d, r, t, fit in real:
        lines.append(f"| {shape} | {fname} | {100 * s:.2f}% | {ratio:.3f} | {'yes' if clean else 'no'} | {d:.2f} | "
                     f"{r:.2f} | {t:.2f} | {fit:.2f} |")
    lines += ["", "## 3. Mesh bases on coarse and thin meshes (gradient of z)", "",
              "Relative L2 error against e_z on the normals' planes; `off`: vertices with |g . n| > 0.5 |g| "
              "(n the vertex normal); `max|g|`: the truth is at most 1. *now*: the mesh's rings, the faces' "
              "normals and the blended stencils; *before*: the same basis with 3-D nearest neighbours and PCA "
              "frames. `default`: eigen_gradient's default scale; `K1=N`: n_function=N.", "",
              "| mesh | vertices | truth | mesh_gradient | now default | now K1=N | before default | before K1=N |",
              "|---|---:|---|---:|---:|---:|---:|---:|"]
    for name, nv, truth, out, mg, n_eigs in mesh:
        cells = []
        for key in (("now", None), ("now", n_eigs), ("before", None), ("before", n_eigs)):
            e, off, mx = out[key]
            cells.append(f"{100 * e:.1f}% (off {off}, max \\|g\\| {mx:.2f})")
        lines.append(f"| {name} | {nv} | {truth} | {100 * mg:.1f}% | " + " | ".join(cells) + " |")
    lines.append("")
    with atomic_output(OUT) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(lines))


def main(argv=None):
    t0 = time.perf_counter()
    mesh = mesh_part()
    sphere = sphere_part()
    real = real_part()
    write(sphere, real, mesh, time.perf_counter() - t0)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
