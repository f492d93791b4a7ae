"""Reproduce the paper's Tables 2 and 3 and figure 3(b) and write the report.

Definitions (the paper leaves them open; these are ours, written down in the report):

- Non-uniform spheres: ``eigengrad.shapes.sample_sphere`` with the ``"polar"`` density, three
  times denser at one pole than at the other, spaced as a centroidal Voronoi tessellation of
  that density (Lloyd's algorithm), the usual way non-uniform samplings and meshes are made;
  the paper's non-uniform errors fall with the number of points, which independent random
  samples do not allow at these kernel widths. The ``"patches"`` and ``"waves"`` densities,
  contrast 5 and independent random samples are the held-out cases.
- The mesh of a sphere's points (mesh-L rows) is their convex hull, i.e. their spherical
  Delaunay triangulation; the uniform sphere is the 2562-vertex icosphere.
- Table 2 error: ``100 |Lf - Df|_2 / |Df|_2`` and ``100 max|Lf - Df| / max|Df|``.
- Table 3 and figure 3(b): magnitude (length) error ``100 sum | |g| - |g*| | / sum |g*|``; angle
  in degrees, the median (Table 3) or the mean (figure 3(b)) over all points.
- Surface noise ``s``: every point moved by a Gaussian vector of RMS length ``s`` times the
  shape's diameter; function noise ``s``: Gaussian of standard deviation ``s`` times the range
  of f. "Both noises" is 1% surface and 2% function noise, as in figure 3's caption. With these
  definitions our quadratic fit reproduces the paper's quadratic-fit column.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from importlib import resources

import numpy as np
from scipy.spatial import ConvexHull

from . import shapes
from .baselines import fit_gradient, mesh_gradient
from .gradient import eigen_gradient
from .laplacian import QUADRATURES, mesh_laplacian, pcd_laplacian, voronoi_laplacian
from .spectrum import SpectralBasis

__all__ = ["paper_tables", "table2", "table3", "figure3b", "gradient_errors", "main"]

SAMPLER = "polar"
HELD_OUT = ("patches", "waves")
CONTRAST = 3.0


def paper_tables() -> dict:
    """The paper's numbers (re-typed from its tables).

    Returns
    -------
    dict
        Keyed by table: ``"table2_laplacian_error_L2_Linf_percent"``,
        ``"table3_gradient_error"``, ``"figure3b_noise"``, ... ; each with a ``"_setup"`` text
        and one entry per sphere or noise case. Errors are percentages, angles degrees.

    Examples
    --------
    >>> tables = paper_tables()
    >>> tables["table2_laplacian_error_L2_Linf_percent"]["functions"]
    ['x', 'x^2', 'e^x']
    >>> sorted(tables["table3_gradient_error"]["uniform_2562"])
    ['f1', 'f2']
    """
    text = resources.files("eigengrad").joinpath("data/paper_tables.json").read_text()
    return json.loads(text)


def gradient_errors(g: np.ndarray, truth: np.ndarray) -> dict:
    """Magnitude error (%), median and mean angle (degrees) of a field against the truth.

    Parameters
    ----------
    g : (n, 3) ndarray
        The estimated gradient at each point.
    truth : (n, 3) ndarray
        The exact gradient at each point.

    Returns
    -------
    dict
        ``"magnitude"``: ``100 * sum | |g| - |truth| | / sum |truth|`` (percent);
        ``"median_angle"`` and ``"mean_angle"``: the angle between ``g`` and ``truth`` over the
        points (degrees).

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.array([[1.0, 0, 0], [0, 2, 0], [0, 0, 1]])
    >>> estimate = np.array([[0.0, 1, 0], [0, 2, 0], [0, 0, 1]])
    >>> e = gradient_errors(estimate, truth)
    >>> round(e["magnitude"]), round(e["median_angle"]), round(e["mean_angle"])
    (0, 0, 30)
    """
    ng, nt = np.linalg.norm(g, axis=1), np.linalg.norm(truth, axis=1)
    cos = np.einsum("ij,ij->i", g, truth) / np.maximum(ng * nt, 1e-300)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return {"magnitude": 100.0 * np.abs(ng - nt).sum() / nt.sum(),
            "median_angle": float(np.median(ang)), "mean_angle": float(ang.mean())}


def _laplacian_error(L, p, fn):
    truth = shapes.sphere_laplacian(fn, p)
    e = L @ fn.value(p) - truth
    return 100.0 * np.linalg.norm(e) / np.linalg.norm(truth), 100.0 * np.abs(e).max() / np.abs(truth).max()


def _sphere(name: str, seed: int, sampler: str = SAMPLER, contrast: float = CONTRAST, spacing: str = "cvt"):
    """Points and faces of one of the paper's spheres."""
    if name == "uniform_2562":
        return shapes.icosphere(4)
    n = int(name.split("_")[1])
    p = shapes.sample_sphere(n, sampler, seed, spacing=spacing, contrast=contrast)
    return p, ConvexHull(p).simplices


def _mean_over(seeds, fn):
    rows = [fn(s) for s in seeds]
    return np.mean(np.array(rows, dtype=float), axis=0), np.std(np.array(rows, dtype=float), axis=0)


def table2(seeds=(0, 1, 2), sampler: str = SAMPLER, with_pcd: bool = True, contrast: float = CONTRAST,
           spacing: str = "cvt", h=None, quadrature: str = "moments") -> dict:
    """Table 2: L2 / Linf errors (%) of ``L f`` for x, x^2, e^x on the three spheres.

    Parameters
    ----------
    seeds : sequence of int, optional
        Random samplings averaged per cell on the non-uniform spheres.
    sampler : str, optional
        The non-uniform density: ``"polar"``, ``"patches"`` or ``"stripes"``.
    with_pcd : bool, optional
        Also the (slow) PCD-Laplace rows.
    contrast : float, optional
        Density contrast of the non-uniform spheres.
    spacing : str, optional
        How the non-uniform points are spaced: ``"cvt"``, ``"blue"`` or ``"random"``.
    h : float, str or None, optional
        The kernel width of every operator (None: the default; ``"global"``: the single
        width).
    quadrature : {"moments", "areas"}, optional
        Voronoi-L's and mesh-L's quadrature (``"areas"``: the paper's ``L = G D``).

    Returns
    -------
    dict
        ``out[sphere][operator]`` with ``"mean"`` and ``"std"``: (3, 2) nested lists, one row
        per function, the L2 and Linf errors in percent.

    Examples
    --------
    Each call takes longer than a doctest should, so this example is not run here; the test
    suite checks the same cells against the paper's (tests/test_laplacian.py) and
    ``make reproduce`` runs it.

    >>> cells = table2(seeds=(0,), with_pcd=False)                  # doctest: +SKIP
    >>> sorted(cells["uniform_2562"])                               # doctest: +SKIP
    ['Voronoi-L', 'mesh-L']
    """
    out = {}
    funcs = [shapes.FUNCTIONS[k] for k in ("x", "x^2", "e^x")]
    for sphere in ("uniform_2562", "nonuniform_5000", "nonuniform_10000"):
        use = (0,) if sphere.startswith("uniform") else seeds
        ops = {"mesh-L": lambda p, f: mesh_laplacian(p, f, h=h, quadrature=quadrature)[0],
               "Voronoi-L": lambda p, f: voronoi_laplacian(p, h=h, quadrature=quadrature)[0]}
        if with_pcd:
            ops["PCD-L"] = lambda p, f: pcd_laplacian(p, h=h)
        out[sphere] = {}
        for op_name, op in ops.items():
            def one(seed):
                p, f = _sphere(sphere, seed, sampler, contrast, spacing)
                L = op(p, f)
                return [v for fn in funcs for v in _laplacian_error(L, p, fn)]
            mean, std = _mean_over(use, one)
            out[sphere][op_name] = {"mean": mean.reshape(3, 2).tolist(), "std": std.reshape(3, 2).tolist()}
    return out


def table3(seeds=(0, 1, 2), sampler: str = SAMPLER, n_eigs: int = 100, method: str | None = None,
           contrast: float = CONTRAST, spacing: str = "cvt", h=None) -> dict:
    """Table 3: magnitude error (%) and median angle (deg) of eigen-gradients of f1 = x and f2.

    Parameters
    ----------
    seeds : sequence of int, optional
        Random samplings averaged per cell on the non-uniform spheres.
    sampler : str, optional
        The non-uniform density: ``"polar"``, ``"patches"`` or ``"stripes"``.
    n_eigs : int, optional
        Eigenpairs N of each basis.
    method : str or None, optional
        ``"chain"`` or ``"paper"`` (None: :func:`eigengrad.eigen_gradient`'s default).
    contrast : float, optional
        Density contrast of the non-uniform spheres.
    spacing : str, optional
        How the non-uniform points are spaced.
    h : float, str or None, optional
        The kernel width of every operator.

    Returns
    -------
    dict
        ``out[sphere][operator]`` with ``"f1"``, ``"f2"`` (magnitude error in percent, median
        angle in degrees) and their ``"std_f1"``, ``"std_f2"`` over the seeds.

    Examples
    --------
    Each call takes longer than a doctest should, so this example is not run here; the test
    suite checks the same cells against the paper's (tests/test_gradient.py) and
    ``make reproduce`` runs it.

    >>> cells = table3(seeds=(0,))                                  # doctest: +SKIP
    >>> len(cells["nonuniform_2000"]["mesh-L"]["f1"])               # doctest: +SKIP
    2
    """
    kw = {} if method is None else {"method": method}
    out = {}
    funcs = {"f1": shapes.FUNCTIONS["x"], "f2": shapes.FUNCTIONS["f2"]}
    for sphere in ("uniform_2562", "nonuniform_2000", "nonuniform_5000"):
        use = (0,) if sphere.startswith("uniform") else seeds
        out[sphere] = {}
        for op_name in ("Voronoi-L", "mesh-L"):
            def one(seed):
                p, f = _sphere(sphere, seed, sampler, contrast, spacing)
                basis = (SpectralBasis.from_points(p, n_eigs, h=h) if op_name == "Voronoi-L"
                         else SpectralBasis.from_mesh(p, f, n_eigs, h=h))
                vals = np.stack([fn.value(p) for fn in funcs.values()], axis=1)
                g = eigen_gradient(basis, vals, **kw)
                row = []
                for j, fn in enumerate(funcs.values()):
                    e = gradient_errors(g[:, j], shapes.surface_gradient(fn, p))
                    row += [e["magnitude"], e["median_angle"]]
                return row
            mean, std = _mean_over(use, one)
            out[sphere][op_name] = {"f1": mean[:2].tolist(), "f2": mean[2:].tolist(),
                                    "std_f1": std[:2].tolist(), "std_f2": std[2:].tolist()}
    return out


NOISE_CASES = {
    "no_noise": (0.0, 0.0),
    "surface_noise_1pc": (0.01, 0.0),
    "function_noise_3pc": (0.0, 0.03),
    "both_noises": (0.01, 0.02),
}


def noisy_sample(p: np.ndarray, f: np.ndarray, surface: float, function: float, rng):
    """Apply the report's surface and function noise definitions."""
    diameter = 2.0 * np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))
    q = p + surface * diameter * rng.standard_normal(p.shape) / np.sqrt(3.0)
    g = f + function * np.ptp(f) * rng.standard_normal(f.shape)
    return q, g


def figure3b(seeds=(0, 1, 2), sampler: str = SAMPLER, n: int = 2000, n_eigs: int = 100,
             method: str | None = None, contrast: float = CONTRAST, spacing: str = "cvt",
             smooth_geometry: bool = False, h=None) -> dict:
    """Figure 3(b): mean angle (deg) and length error (%) of the eigen-gradient and the
    quadratic fit of f3 = (sin 5x + 5)(y^3 + 5) e^z under noise.

    Parameters
    ----------
    seeds : sequence of int, optional
        Random samplings (and noise draws) averaged per case.
    sampler : str, optional
        The non-uniform density.
    n : int, optional
        Points per sphere.
    n_eigs : int, optional
        Eigenpairs N of each basis.
    method : str or None, optional
        ``"chain"`` or ``"paper"`` (None: the default).
    contrast : float, optional
        Density contrast of the sphere.
    spacing : str, optional
        How the points are spaced.
    smooth_geometry : bool, optional
        Pass ``smooth_geometry=True`` to :func:`eigengrad.eigen_gradient`.
    h : float, str or None, optional
        The kernel width of every operator.

    Returns
    -------
    dict
        For each case of ``NOISE_CASES``, ``"mean"`` and ``"std"``: [eigen-gradient mean angle
        (deg), its length error (%), quadratic fit mean angle (deg), its length error (%)].

    Examples
    --------
    Each call takes longer than a doctest should, so this example is not run here; the test
    suite checks the eigen-gradient's cells against the paper's (tests/test_gradient.py) and
    ``make reproduce`` runs it.

    >>> cells = figure3b(seeds=(0,))                                # doctest: +SKIP
    >>> sorted(cells)                                               # doctest: +SKIP
    ['both_noises', 'function_noise_3pc', 'no_noise', 'surface_noise_1pc']
    """
    kw = {} if method is None else {"method": method}
    if smooth_geometry:
        kw["smooth_geometry"] = True
    fn = shapes.FUNCTIONS["f3"]
    out = {}
    for case, (s_noise, f_noise) in NOISE_CASES.items():
        def one(seed):
            p = shapes.sample_sphere(n, sampler, seed, spacing=spacing, contrast=contrast)
            truth = shapes.surface_gradient(fn, p)
            q, f = noisy_sample(p, fn.value(p), s_noise, f_noise, np.random.default_rng(1000 + seed))
            basis = SpectralBasis.from_points(q, n_eigs, h=h)
            e = gradient_errors(eigen_gradient(basis, f, **kw), truth)
            qf = gradient_errors(fit_gradient(q, f, k=15), truth)
            return [e["mean_angle"], e["magnitude"], qf["mean_angle"], qf["magnitude"]]
        mean, std = _mean_over(seeds, one)
        out[case] = {"mean": mean.tolist(), "std": std.tolist()}
    return out


def real_shape_check(n_eigs=(100, 300), mesh_file: str = "bunny10k_textured.obj") -> dict:
    """Gradient errors on PyMeshLab's bunny for ambient functions, exact from the mesh normals.

    The coordinates are mapped to [-1, 1] for the functions only; the operators see the raw
    coordinates. Needs pymeshlab (for the file and its normals).
    """
    try:
        import pymeshlab
    except ImportError:
        raise ValueError("the real-shape check reads PyMeshLab's sample bunny: pip install pymeshlab") from None
    folder = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")
    ms = pymeshlab.MeshSet()
    ms.load_new_mesh(os.path.join(folder, mesh_file))
    ms.meshing_remove_duplicate_vertices()
    ms.meshing_remove_unreferenced_vertices()
    m = ms.current_mesh()
    v, f = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
    normals = m.vertex_normal_matrix()
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    centre, size = v.mean(axis=0), np.ptp(v, axis=0).max()
    u = 2.0 * (v - centre) / size
    funcs = {"x": shapes.FUNCTIONS["x"], "f2": shapes.FUNCTIONS["f2"]}
    values = np.stack([fn.value(u) for fn in funcs.values()], axis=1)
    truths = [shapes.surface_gradient(fn, u, normals) * (2.0 / size) for fn in funcs.values()]
    out = {"points": int(v.shape[0]), "rows": {}}
    bases = {"Voronoi-L": SpectralBasis.from_points(v, max(n_eigs)),
             "mesh-L": SpectralBasis.from_mesh(v, f, max(n_eigs))}
    for name, basis in bases.items():
        for k in n_eigs:
            g = eigen_gradient(basis, values, n_function=k, n_embed=k)
            out["rows"][f"eigen {name}, {k} eigenvectors"] = [
                gradient_errors(g[:, j], t) for j, t in enumerate(truths)]
        g = eigen_gradient(basis, values)
        out["rows"][f"eigen {name}, default (adaptive scale, {max(n_eigs)} eigenpairs)"] = [
            gradient_errors(g[:, j], t) for j, t in enumerate(truths)]
    fit = fit_gradient(v, values)
    out["rows"]["quadratic fit, k = 15"] = [gradient_errors(fit[:, j], t) for j, t in enumerate(truths)]
    pl = mesh_gradient(v, f, values)
    out["rows"]["piecewise-linear on the mesh"] = [gradient_errors(pl[:, j], t) for j, t in enumerate(truths)]
    return out


# -- report ---------------------------------------------------------------------------------

def _cell(ours, theirs, lower_is_better=True):
    if theirs is None:
        return f"{ours:.2f}"
    ok = ours <= theirs if lower_is_better else ours >= theirs
    return f"{ours:.2f} / {theirs:.2f} {'ok' if ok else 'MISS'}"


def report(results: dict, paper: dict) -> tuple[str, list[str]]:
    """Markdown tables of ours beside the paper's, and the list of acceptance cells missed."""
    lines, misses = [], []
    t2 = results.get("table2")
    if t2:
        lines += ["### Table 2: Laplacian error, L2 / Linf (%), ours / paper", "",
                  "| sphere | operator | x | x^2 | e^x |", "|---|---|---|---|---|"]
        for sphere, ops in t2.items():
            for op, v in ops.items():
                cells = []
                for j, fname in enumerate(("x", "x^2", "e^x")):
                    p2, pinf = paper["table2_laplacian_error_L2_Linf_percent"][sphere][op][j]
                    o2, oinf = v["mean"][j]
                    ok = o2 <= p2 and oinf <= pinf
                    cells.append(f"{o2:.2f}/{oinf:.2f} vs {p2:.2f}/{pinf:.2f}{'' if ok else ' MISS'}")
                    if not ok and op != "PCD-L":
                        misses.append(f"Table 2 {sphere} {op} {fname}: {o2:.2f}/{oinf:.2f} vs {p2:.2f}/{pinf:.2f}")
                lines.append(f"| {sphere} | {op} | " + " | ".join(cells) + " |")
        lines.append("")
    t3 = results.get("table3")
    if t3:
        lines += ["### Table 3: gradient error, magnitude (%) / median angle (deg), ours vs paper", "",
                  "| sphere | operator | f1 | f2 |", "|---|---|---|---|"]
        for sphere, ops in t3.items():
            for op, v in ops.items():
                cells = []
                for fk in ("f1", "f2"):
                    pm, pa = paper["table3_gradient_error"][sphere][fk][op]
                    om, oa = v[fk]
                    ok = om <= pm and oa <= pa
                    cells.append(f"{om:.2f}% / {oa:.3f} vs {pm:.2f}% / {pa:.3f}{'' if ok else ' MISS'}")
                    if not ok:
                        misses.append(f"Table 3 {sphere} {op} {fk}: {om:.2f}/{oa:.3f} vs {pm:.2f}/{pa:.3f}")
                lines.append(f"| {sphere} | {op} | " + " | ".join(cells) + " |")
        lines.append("")
    f3 = results.get("figure3b")
    if f3:
        lines += ["### Figure 3(b): f3 under noise, mean angle (deg) / length error (%)", "",
                  "| case | eigen-gradient, ours | paper | quadratic fit, ours | paper | eigen beats fit by (ours, paper) |",
                  "|---|---|---|---|---|---|"]
        for case, v in f3.items():
            ea, el, qa, ql = v["mean"]
            pea, pel, pqa, pql = paper["figure3b_noise"][case]
            ok = ea <= pea and el <= pel
            if not ok:
                misses.append(f"Figure 3(b) {case} eigen-gradient: {ea:.2f}/{el:.2f} vs {pea:.2f}/{pel:.2f}")
            margin = ""
            if case in ("function_noise_3pc", "both_noises"):
                ours_m, theirs_m = (qa / ea, ql / el), (pqa / pea, pql / pel)
                margin = (f"angle x{ours_m[0]:.1f} (paper x{theirs_m[0]:.1f}), "
                          f"length x{ours_m[1]:.1f} (paper x{theirs_m[1]:.1f})")
                if ours_m[0] < theirs_m[0] or ours_m[1] < theirs_m[1]:
                    misses.append(f"Figure 3(b) {case} margin over the fit: {margin}")
            lines.append(f"| {case} | {ea:.2f} / {el:.2f}{'' if ok else ' MISS'} | {pea:.2f} / {pel:.2f} | "
                         f"{qa:.2f} / {ql:.2f} | {pqa:.2f} / {pql:.2f} | {margin} |")
        lines.append("")
    rs = results.get("real_shape")
    if rs:
        lines += [f"### Real shape: PyMeshLab's bunny ({rs['points']} vertices), ambient functions on [-1, 1]^3", "",
                  "magnitude error (%) / median angle (deg)", "",
                  "| estimate | F = x | F = f2 |", "|---|---|---|"]
        for name, errs in rs["rows"].items():
            lines.append(f"| {name} | " + " | ".join(
                f"{e['magnitude']:.2f} / {e['median_angle']:.2f}" for e in errs) + " |")
        lines.append("")
    return "\n".join(lines), misses


def main(argv=None) -> int:
    """``eigengrad reproduce``: compute the tables, print ours beside the paper's.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``eigengrad reproduce``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 (the acceptance cells missed are printed, not an error).

    Examples
    --------
    Takes minutes, so not run here; ``make reproduce`` runs it.

    >>> main(["--seeds", "1", "--only", "table2", "--no-pcd", "--no-real-shape"])  # doctest: +SKIP
    0
    """
    parser = argparse.ArgumentParser(
        prog="eigengrad reproduce", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Reproduce the paper's Tables 2 and 3 and figure 3(b); print ours beside theirs.")
    parser.add_argument("--seeds", type=int, default=3, help="random samplings averaged per cell")
    parser.add_argument("--sampler", default=SAMPLER, help="non-uniform density: polar, patches or stripes")
    parser.add_argument("--json", default=None, help="also write the raw numbers to this JSON file")
    parser.add_argument("--markdown", default=None, help="write the markdown tables to this file")
    parser.add_argument("--no-pcd", action="store_true", help="skip the slow PCD-Laplace rows")
    parser.add_argument("--contrast", type=float, default=CONTRAST, help="density contrast of the non-uniform spheres")
    parser.add_argument("--spacing", default="cvt", choices=("cvt", "blue", "random"), help="how the non-uniform points are spaced")
    parser.add_argument("--smooth-geometry", action="store_true", help="figure 3(b) with smooth_geometry=True")
    parser.add_argument("--h", default=None, choices=("global", "adaptive"),
                        help="kernel width of every operator (default: the library's; 'global': the single "
                             "width of earlier versions)")
    parser.add_argument("--quadrature", default=QUADRATURES[0], choices=QUADRATURES,
                        help="Table 2's Voronoi-L and mesh-L quadrature ('areas': the paper's L = G D)")
    parser.add_argument("--no-real-shape", action="store_true", help="skip the bunny check (needs pymeshlab)")
    parser.add_argument("--method", default=None, choices=("chain", "paper"),
                        help="Step 3 estimator for Table 3 and figure 3(b) (default: eigen_gradient's)")
    parser.add_argument("--only", nargs="+", default=None, choices=("table2", "table3", "figure3b"),
                        help="compute only these parts")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be at least 1, got {args.seeds}")
    seeds = tuple(range(args.seeds))
    t0 = time.perf_counter()
    parts = set(args.only or ("table2", "table3", "figure3b"))
    results = {}
    if "table2" in parts:
        results["table2"] = table2(seeds, args.sampler, not args.no_pcd, args.contrast, args.spacing, h=args.h,
                                   quadrature=args.quadrature)
    if "table3" in parts:
        results["table3"] = table3(seeds, args.sampler, method=args.method, contrast=args.contrast,
                                   spacing=args.spacing, h=args.h)
    if "figure3b" in parts:
        results["figure3b"] = figure3b(seeds, args.sampler, method=args.method, contrast=args.contrast,
                                       spacing=args.spacing, smooth_geometry=args.smooth_geometry, h=args.h)
    if not args.no_real_shape:
        results["real_shape"] = real_shape_check()
    text, misses = report(results, paper_tables())
    header = (f"Sampler: {args.sampler}, contrast {args.contrast:g}, spacing {args.spacing}, h={args.h or 'default'}, "
              f"quadrature={args.quadrature}, smooth_geometry={args.smooth_geometry}, method={args.method or 'default'}, seeds {list(seeds)}; "
              f"{platform.machine()}, Python "
              f"{platform.python_version()}, numpy {np.__version__}; {time.perf_counter() - t0:.0f} s\n")
    print(header)
    print(text)
    print("Acceptance cells missed:" if misses else "Every acceptance cell is at or under the paper's.")
    for m in misses:
        print("  " + m)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"sampler": args.sampler, "seeds": list(seeds), "results": results, "misses": misses}, fh, indent=1)
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(header + "\n" + text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
