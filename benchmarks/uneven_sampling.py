"""Table 2 on unevenly sampled spheres: which kernel-width rule holds the paper's cells.

For every sampler (the uniform icosphere; centroidal Voronoi, Poisson-disk and independent
random samples of the "polar" density at several contrasts), size and seed, the Voronoi-L and
mesh-L errors (L2 / Linf %) of ``L f`` for f = x, x^2, e^x against the exact Laplace-Beltrami
operator, the non-zeros per row, and the same for the perturbed rules around the default (to
show the result does not hinge on one constant).

    python benchmarks/uneven_sampling.py --markdown benchmarks/results_uneven_sampling.md

Rules (h in length^2; s the mean distance to the 10 nearest neighbours):

- ``global``: the single width 0.8 s90^2 (``h="global"``, the earlier default); ``global x2``
  twice that;
- ``local c, R``: ``c * sbar^2``, sbar = s averaged R rounds over the neighbours;
- ``adaptive``: :func:`eigengrad.laplacian.adaptive_h`, ``c(q) s_ref^(2 - 2b) sbar^(2b)`` with c
  from the sampling's irregularity q; its variants change its constants (R = SPACING_ROUNDS,
  C_REF, b = SPACING_EXPONENT).

Quadratures: ``areas``, the paper's ``L = G D``; ``moments``, the kernel reweighted so that its
tangential first moments vanish and normalised by its second moments
(:mod:`eigengrad.quadrature`), measured for the global and adaptive widths. The pointwise
operators' default is ``adaptive, moments``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
from scipy.spatial import ConvexHull

from eigengrad import laplacian as lap
from eigengrad import shapes
from eigengrad.areas import voronoi_areas
from eigengrad.quadrature import moment_stiffness
from eigengrad.reproduce import paper_tables

FUNCS = ("x", "x^2", "e^x")
#: Rules also measured with the moment-corrected quadrature (the others: the paper's areas only).
MOMENT_RULES = ("global", "adaptive")
#: The pointwise operators' default: the adaptive width with the moment-corrected quadrature.
DEFAULT = ("adaptive", "moments")


def table2_errors(L, p) -> list[float]:
    """[L2, Linf] (%) for x, x^2, e^x: six numbers."""
    out = []
    for name in FUNCS:
        fn = shapes.FUNCTIONS[name]
        truth = shapes.sphere_laplacian(fn, p)
        e = L @ fn.value(p) - truth
        out += [100 * np.linalg.norm(e) / np.linalg.norm(truth), 100 * np.abs(e).max() / np.abs(truth).max()]
    return out


def adaptive_variant(**kw):
    return lambda g: lap.adaptive_h(g, **kw)


def local(c, rounds):
    return lambda g: c * lap.smoothed_spacing(g, rounds) ** 2


RULES = {
    "global": lap.global_h,
    "global x2": lambda g: 2.0 * lap.global_h(g),
    "local c=3, R=3": local(3.0, 3),
    "local c=3, R=100": local(3.0, 100),
    "adaptive": lap.adaptive_h,
    "adaptive, R=100": adaptive_variant(rounds=100),
    "adaptive, R=1000": adaptive_variant(rounds=1000),
    "adaptive, C_REF=2.5": adaptive_variant(c_ref=2.5),
    "adaptive, C_REF=3.5": adaptive_variant(c_ref=3.5),
    "adaptive, b=0.5, R=100": adaptive_variant(exponent=0.5, rounds=100),
    "adaptive, b=0.75, R=100": adaptive_variant(exponent=0.75, rounds=100),
}


def clouds(sizes, seeds, contrasts):
    """(label, paper sphere key, seed, points, faces) for every case."""
    yield "icosphere", 2562, "uniform_2562", 0, *shapes.icosphere(4)
    for n in sizes:
        key = f"nonuniform_{n}"
        cases = [("cvt", 3.0)] + [(sp, c) for c in contrasts for sp in ("blue", "random")]
        for spacing, contrast in cases:
            for seed in seeds:
                p = shapes.sample_sphere(n, "polar", seed, spacing=spacing, contrast=contrast)
                label = {"cvt": "CVT", "blue": "Poisson-disk", "random": "i.i.d. random"}[spacing]
                yield f"{label}, contrast {contrast:g}", n, key, seed, p, ConvexHull(p).simplices


def bunny_check(n_eigs: int = 30) -> list[str]:
    """PyMeshLab's bunny: eigenvalues and the Laplacian of the coordinates against the cotangent
    Laplacian of the mesh (a sanity check on a real shape, not a truth)."""
    import os

    import pymeshlab
    import scipy.sparse as sp
    from scipy.sparse.linalg import eigsh

    from eigengrad.areas import cotan_weights, mesh_vertex_areas
    from eigengrad.spectrum import SpectralBasis

    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes",
                                  "bunny10k_textured.obj"))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    v, f = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
    M = mesh_vertex_areas(v, f)
    C = cotan_weights(v, f)
    K = (sp.diags(np.asarray(C.sum(axis=1)).ravel()) - C).tocsc()
    shift = -1e-8 * abs(K).max() / M.max()
    ref, _ = eigsh(K, k=n_eigs, M=sp.diags(M).tocsc(), sigma=shift, which="LM")
    ref = np.sort(ref)
    cot_lp = (-(K @ v)) / M[:, None]
    g = lap.point_geometry(v, allow_duplicates=True)
    lines = [f"### Real shape: PyMeshLab's bunny ({v.shape[0]} vertices; sampling irregularity q = "
             f"{lap.sampling_irregularity(g):.3f})", "",
             "Against the mesh's cotangent Laplacian: eigenvalues 1 to "
             f"{n_eigs - 1} (median and largest relative difference), and the Laplacian of the "
             "coordinates (the mean-curvature normal; median relative difference per vertex), with the "
             "paper's quadrature and with the moments'.", "",
             "| operator, width | nnz/row | eigenvalues: median / max diff (%) | L p: median diff (%), areas "
             "| L p, moments |",
             "|---|---|---|---|---|"]
    for kind in ("Voronoi-L", "mesh-L"):
        for h in ("global", "adaptive"):
            basis = (SpectralBasis.from_points(v, n_eigs, h=h) if kind == "Voronoi-L"
                     else SpectralBasis.from_mesh(v, f, n_eigs, h=h))
            rel = np.abs(basis.eigenvalues[1:] / ref[1:] - 1) * 100
            W = lap.gaussian_weights(g, lap.resolve_h(h, g))
            lp = lap.laplacian_from_weights(W, basis.areas) @ v
            d = np.linalg.norm(lp - cot_lp, axis=1) / np.maximum(np.linalg.norm(cot_lp, axis=1), 1e-300)
            lp_moments = (lap.voronoi_laplacian(v, h=h)[0] if kind == "Voronoi-L" else lap.mesh_laplacian(v, f, h=h)[0]) @ v
            d_moments = np.linalg.norm(lp_moments - cot_lp, axis=1) / np.maximum(np.linalg.norm(cot_lp, axis=1), 1e-300)
            lines.append(f"| {kind}, h=\"{h}\" | {W.nnz / v.shape[0] + 1:.0f} | {np.median(rel):.1f} / "
                         f"{rel.max():.1f} | {100 * np.median(d):.1f} | {100 * np.median(d_moments):.1f} |")
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000, 10000])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--contrasts", type=float, nargs="+", default=[5.0, 10.0])
    ap.add_argument("--rules", nargs="+", default=None, help="a subset of the rule names")
    ap.add_argument("--markdown", default=None)
    ap.add_argument("--bunny", action="store_true", help="also the real-shape check (needs pymeshlab)")
    args = ap.parse_args(argv)
    rules = {k: v for k, v in RULES.items() if args.rules is None or k in args.rules}
    paper = paper_tables()["table2_laplacian_error_L2_Linf_percent"]
    t0 = time.perf_counter()
    acc: dict = {}
    for label, n, key, seed, p, f in clouds(args.sizes, range(args.seeds), args.contrasts):
        g = lap.point_geometry(p)
        gm, _, mesh_areas = lap.mesh_geometry(p, f)
        vor_areas = voronoi_areas(p, g.tree, g.frames)
        nnz_global = None
        for name, rule in rules.items():
            W = lap.gaussian_weights(g, rule(g))
            nnz = W.nnz / n + 1.0
            if nnz_global is None:
                nnz_global = lap.gaussian_weights(g, lap.global_h(g)).nnz / n + 1.0
            quadratures = {"areas": lap.laplacian_from_weights}
            if name in MOMENT_RULES:
                quadratures["moments"] = lambda W, a: lap.laplacian_from_stiffness(
                    *moment_stiffness(g.points, g.frames, W, a))
            for quadrature, build in quadratures.items():
                row = ([nnz, nnz / nnz_global] + table2_errors(build(W, vor_areas), p)
                       + table2_errors(build(W, mesh_areas), p))
                label_q = f"{name}, {quadrature}" + (" (default)" if (name, quadrature) == DEFAULT else "")
                acc.setdefault((label, n, key), {}).setdefault(label_q, []).append(row)
        print(f"{label} n={n} seed {seed} done ({time.perf_counter() - t0:.0f} s)", flush=True)

    lines = []
    for (label, n, key), by_rule in acc.items():
        ref = [paper[key][op][j] for op in ("Voronoi-L", "mesh-L") for j in range(3)]
        ref = [v for pair in ref for v in pair]
        seeds_here = len(next(iter(by_rule.values())))
        lines += [f"### {label}, {n} points ({seeds_here} seed{'s' if seeds_here > 1 else ''}; paper: {key})", "",
                  "| rule | nnz/row (x global) | Voronoi-L x | x^2 | e^x | mesh-L x | x^2 | e^x | cells missed (mean; worst seed) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for name, rows in by_rule.items():
            rows = np.array(rows)
            mean = rows.mean(axis=0)
            errs = mean[2:]
            cells = []
            for k in range(6):
                o2, oi = errs[2 * k], errs[2 * k + 1]
                p2, pi = ref[2 * k], ref[2 * k + 1]
                cells.append(f"{o2:.2f}/{oi:.2f}{'' if o2 <= p2 and oi <= pi else ' *'}")
            missed_mean = sum(1 for k in range(6) if errs[2 * k] > ref[2 * k] or errs[2 * k + 1] > ref[2 * k + 1])
            missed_worst = max(sum(1 for k in range(6) if r[2 + 2 * k] > ref[2 * k] or r[3 + 2 * k] > ref[2 * k + 1])
                               for r in rows)
            lines.append(f"| {name} | {mean[0]:.0f} (x{mean[1]:.2f}) | " + " | ".join(cells)
                         + f" | {missed_mean}; {missed_worst} |")
        lines.append("")
    if args.bunny:
        lines += bunny_check()
    header = (f"Command: `python benchmarks/uneven_sampling.py {' '.join(argv or sys.argv[1:])}`; "
              f"{platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}; "
              f"{time.perf_counter() - t0:.0f} s.\n\nCells: L2/Linf (%) of ``L f`` against the exact "
              "Laplace-Beltrami, mean over the seeds; `*` marks a cell above the paper's (both numbers "
              "must be at or under it). Paper: Table 2 (the non-uniform 5000/10000 rows for every sampler).\n")
    text = header + "\n" + "\n".join(lines)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
