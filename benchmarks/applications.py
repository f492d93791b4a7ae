"""The paper's applications (section 4, figures 5 to 8), measured.

- Figure 7: critical points of ``sin(theta) sin(6 theta) sin(2 phi)`` on the 2562-point unit
  sphere with 250 eigenvectors, against the piecewise-linear (Banchoff) critical points of the
  icosphere mesh.
- The "near zero" rule and the classifier, chosen by these numbers.
- Simplification: counts against the number of eigenvectors on noisy functions.
- Jacobi set of x and y on the unit sphere (the great circle z = 0): distance, coverage, the
  Edelsbrunner-Harer mesh reference, and fewer eigenvectors.
- Isometric reuse: a flat sheet's basis on rolled poses (gradients and contours).
- Time of both functions against the eigensolve they reuse.

Run: ``python benchmarks/applications.py`` (about a minute and a half on two shared cores, a third of it
the 100,000-point eigensolve of the timing table). Writes
``benchmarks/results_applications.md`` and PNGs under ``benchmarks/figures/``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

import eigengrad as eg
import eigengrad.mesh_topology  # noqa: F401  (euler_characteristic)
from eigengrad import critical, shapes
from eigengrad.critical import local_quadratic
from eigengrad.fileio import atomic_output

HERE = os.path.dirname(os.path.abspath(__file__))
FIGURES = os.path.join(HERE, "figures")
RESULTS = os.path.join(HERE, "results_applications.md")
COLOURS = {1: "tab:blue", 2: "tab:green", 3: "tab:red"}
out_lines: list[str] = []


def emit(line: str = "") -> None:
    print(line)
    out_lines.append(line)


def table(header, rows):
    emit("| " + " | ".join(header) + " |")
    emit("|" + "---|" * len(header))
    for r in rows:
        emit("| " + " | ".join(str(x) for x in r) + " |")
    emit()


def timed(fn, *args, repeat=3, **kw):
    best, out = np.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args, **kw)
        best = min(best, time.perf_counter() - t)
    return out, best


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sphere_axes(fig, pos, title):
    ax = fig.add_subplot(*pos, projection="3d")
    ax.set_title(title, fontsize=9)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()
    return ax


def draw_critical(ax, points, cp, front=None):
    front = np.ones(points.shape[0], bool) if front is None else front
    ax.scatter(*points[front].T, s=1, c="0.8", depthshade=False)
    for code, colour in COLOURS.items():
        sel = cp.indices[(cp.codes == code) & front[cp.indices]]
        ax.scatter(*points[sel].T, s=18, c=colour, depthshade=False,
                   label=f"{critical.KINDS[code]} ({int(np.sum(cp.codes == code))})")


def counts(cp):
    return f"{cp.count('maximum')}/{cp.count('saddle')}/{cp.count('minimum')}"


def match(cp_positions, ref_positions, radius):
    """(missed reference points, spurious computed points, max shift of the matched)."""
    if len(cp_positions) == 0:
        return len(ref_positions), 0, float("nan")
    d_ref, _ = cKDTree(cp_positions).query(ref_positions)
    d_cp, _ = cKDTree(ref_positions).query(cp_positions)
    shift = float(d_ref[d_ref <= radius].max()) if np.any(d_ref <= radius) else float("nan")
    return int(np.sum(d_ref > radius)), int(np.sum(d_cp > radius)), shift


# -- figure 7 --------------------------------------------------------------------------------

def figure7(v, faces, basis):
    emit("## Figure 7: critical points on the unit sphere")
    emit()
    emit("Icosphere vertices (2562) as a point cloud, Voronoi-Laplace basis with 250 eigenpairs, "
         "`f = sin(theta) sin(6 theta) sin(2 phi)`. Reference: the piecewise-linear critical points of the "
         "icosphere mesh (`mesh_critical_points`). Counts are max/saddle/min; a point is recovered when a "
         "computed point of the same kind lies within 0.14 (the paper's bound).")
    emit()
    f, _ = shapes.spherical_function_fig7(v)
    ref = eg.mesh_critical_points(v, faces, f)
    rows = []
    for k1 in (250, 150, 100, 64):
        cp = eg.critical_points(basis, f, n_function=k1)
        missed, spurious, shift = match(cp.positions, ref.positions, 0.14)
        d, j = cKDTree(cp.positions).query(ref.positions)
        same_kind = int(np.sum(cp.codes[j] == ref.codes))
        rows.append([k1, counts(cp), cp.euler_characteristic, counts(ref), missed, spurious,
                     f"{shift:.3f}", f"{same_kind}/{len(ref)}"])
    table(["eigenvectors K1", "computed", "Euler", "mesh", "missed", "spurious", "max shift", "same kind"], rows)
    cp = eg.critical_points(basis, f)
    plt = _plt()
    fig = plt.figure(figsize=(9, 4.5))
    for i, (elev, azim) in enumerate([(20, 45), (-60, 200)]):
        ax = sphere_axes(fig, (1, 2, i + 1), f"K1 = 250, view {i + 1}")
        view = np.array([np.cos(np.radians(elev)) * np.cos(np.radians(azim)),
                         np.cos(np.radians(elev)) * np.sin(np.radians(azim)), np.sin(np.radians(elev))])
        front = v @ view > -0.1
        draw_critical(ax, v, cp, front)
        ref_front = ref.positions[ref.positions @ view > -0.1]
        ax.scatter(*ref_front.T, s=40, facecolors="none", edgecolors="k", linewidths=0.6, depthshade=False)
        ax.view_init(elev, azim)
    fig.legend(*fig.axes[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8)
    fig.suptitle("Critical points (filled) and the mesh reference (circles)", fontsize=10)
    save(fig, "critical_points_fig7.png")
    return f, ref


def save(fig, name):
    os.makedirs(FIGURES, exist_ok=True)
    path = os.path.join(FIGURES, name)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    _plt().close(fig)
    emit(f"![{name}](figures/{name})")
    emit()


# -- the rule and the classifier -----------------------------------------------------------------

def candidates_study(basis, f, ref):
    """Local minima of the magnitude: Newton step and median ratio at true and other candidates."""
    geom = basis.geometry
    idx = geom.knn_idx
    recon = basis.reconstruct(f)
    mag = np.linalg.norm(eg.eigen_gradient(basis, f), axis=1)
    n = mag.size
    rows = np.arange(n)[:, None]
    lowest = np.all((mag[:, None] < mag[idx]) | ((mag[:, None] == mag[idx]) & (rows < idx)), axis=1)
    cand = np.flatnonzero(lowest)
    _, g2, hess = local_quadratic(geom.points, geom.frames, idx, recon, cand)
    spacing = np.linalg.norm(geom.points[idx[cand]] - geom.points[cand][:, None], axis=2).mean(1)
    step = np.linalg.norm(np.linalg.solve(hess, g2[..., None])[..., 0], axis=1) / spacing
    ratio = mag[cand] / np.median(mag)
    d, j = cKDTree(ref.positions).query(geom.points[cand])
    # The candidate nearest to each reference point is its true counterpart; other candidates
    # within 0.14 of one are duplicates, the rest are not critical at all.
    true = np.zeros(cand.size, bool)
    for r in range(len(ref)):
        mine = np.flatnonzero((j == r) & (d <= 0.14))
        if mine.size:
            true[mine[np.argmin(d[mine])]] = True
    duplicate = ~true & (d <= 0.14)
    return cand, step, ratio, true, duplicate


def _sequences_and_cases(bases):
    """The noisy benchmark: (basis, function, K1 list) sequences, 160 cases in all."""
    (ico, v), (polar4000, p4), (waves, pw), (polar, p) = bases
    k7 = (250, 200, 150, 100, 64, 60, 49, 36, 25, 16, 9, 4)
    seqs = []
    for basis, pts, seeds in ((ico, v, range(4)), (polar4000, p4, range(2)), (waves, pw, range(2))):
        f7, _ = shapes.spherical_function_fig7(pts)
        seqs += [(basis, f7 + 0.1 * np.random.default_rng(s).normal(size=f7.size), k7) for s in seeds]
    xyz = p[:, 0] * p[:, 1] * p[:, 2]
    seqs += [(polar, xyz + a * np.random.default_rng(s).normal(size=xyz.size), (60, 49, 36, 25, 16, 9, 4, 2))
             for a in (0.05, 0.1) for s in range(4)]
    return seqs


def euler_and_growth(sequences, find):
    """Over (basis, f, K1 list) sequences: the cases with Euler sum 2, the cases, and the
    sequences whose count grows as K1 falls. ``find(basis, f, k1)`` gives the critical points,
    or None to leave the case out."""
    ok = cases = grows = 0
    for basis, f, ks in sequences:
        sizes = []
        for k1 in ks:
            cp = find(basis, f, k1)
            if cp is None:
                continue
            ok += cp.euler_characteristic == 2
            cases += 1
            sizes.append(len(cp))
        grows += any(y > x for x, y in zip(sizes, sizes[1:]))
    return ok, cases, grows


def rule_and_classifier(basis, f, ref):
    emit("## The rule and the classifier")
    emit()
    emit("`critical_points` offers two rules (module docstring of `eigengrad.critical`). `index` (default): "
         "the piecewise-linear index of F on each point's fan of tangent-plane Delaunay neighbours (a mesh "
         "basis: its 1-ring), clusters within one 10-neighbourhood merged by net index, each represented by its "
         "point of smallest eigen-gradient magnitude. `magnitude`: the paper's rule read literally, local minima "
         "of the magnitude among 10 neighbours whose local quadratic fit puts a critical point within "
         f"{critical.NEWTON_RADIUS} spacings, typed by one of three classifiers.")
    emit()
    emit("Rows: the rules. Clean `f = sin(theta) sin(6 theta) sin(2 phi)` with 250 eigenpairs on three samplings "
         "of the unit sphere (the icosphere's 2562 vertices, a 4000-point `polar` sampling with 5:1 density, a "
         "2562-point `waves` sampling), against its 46 critical points from the 40962-vertex icosphere's "
         "piecewise-linear reference: found with the right kind within 0.14 / spurious (none within 0.14) / the "
         "largest distance to the nearest computed point. `xyz` on a 1500-point `polar` sphere: right kind within "
         "0.14 of the 14 analytic points. Noisy: 160 cases, figure 7's function + 0.1 N(0,1) on the three "
         "samplings (4, 2 and 2 seeds, K1 = 250, 200, 150, 100, 64, 60, 49, 36, 25, 16, 9, 4) and "
         "`xyz + s N(0,1)` (s = 0.05, 0.1, 4 seeds, K1 = 60, 49, 36, 25, 16, 9, 4, 2): how many have "
         "`#max - #saddle + #min = 2`, and in how many of the 16 sequences the count grows as K1 falls.")
    emit()
    v = basis.points
    vf, ff = shapes.icosphere(6)
    truth = eg.mesh_critical_points(vf, ff, shapes.spherical_function_fig7(vf)[0])
    p4 = shapes.sample_sphere(4000, "polar", seed=2)
    pw = shapes.sample_sphere(2562, "waves", seed=4)
    samplings = [("icosphere", basis), ("polar 4000", eg.SpectralBasis.from_points(p4, n_eigs=250)),
                 ("waves 2562", eg.SpectralBasis.from_points(pw, n_eigs=250))]
    p = shapes.sample_sphere(1500, "polar", seed=1)
    polar = eg.SpectralBasis.from_points(p, n_eigs=60)
    xyz = p[:, 0] * p[:, 1] * p[:, 2]
    s = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    xyz_truth = np.vstack([s / np.sqrt(3), np.eye(3), -np.eye(3)])
    xyz_codes = np.concatenate([np.where(s.prod(1) > 0, 3, 1), np.full(6, 2)])
    seqs = _sequences_and_cases([(basis, v), (samplings[1][1], p4), (samplings[2][1], pw), (polar, p)])
    rows = []
    original = critical.CLASSIFY
    try:
        for rule, method in (("index", None), ("magnitude", "hessian"), ("magnitude", "ring"), ("magnitude", "plain")):
            if method is not None:
                critical.CLASSIFY = method
            cells = []
            for _, b in samplings:
                cp = eg.critical_points(b, shapes.spherical_function_fig7(b.points)[0], rule=rule)
                d, j = cKDTree(cp.positions).query(truth.positions)
                found = int(np.sum((cp.codes[j] == truth.codes) & (d <= 0.14)))
                spurious = int(np.sum(cKDTree(truth.positions).query(cp.positions)[0] > 0.14))
                cells.append(f"{found}/{len(truth)} / {spurious} / {d.max():.3f}")
            cp2 = eg.critical_points(polar, xyz, rule=rule)
            d2, j2 = cKDTree(cp2.positions).query(xyz_truth)
            xyz_ok = int(np.sum((cp2.codes[j2] == xyz_codes) & (d2 < 0.14)))
            euler_ok, cases, grows = euler_and_growth(
                seqs, lambda b, g, k1: eg.critical_points(b, g, n_function=k1, rule=rule))
            name = rule if method is None else f"{rule}, {method}"
            if rule == "index":
                name += " (default)"
            rows.append([name, *cells, f"{xyz_ok}/14", f"{euler_ok}/{cases}", f"{grows}/{len(seqs)}"])
    finally:
        critical.CLASSIFY = original
    table(["rule", "fig. 7 icosphere", "fig. 7 polar 4000", "fig. 7 waves 2562", "xyz", "noisy with Euler 2",
           "sequences that grow"], rows)
    emit("The index rule's sum is exact wherever the fans form one triangulation (on these spheres they do: "
         "the icosphere cloud's fans are its mesh's 1-rings, and `tests/test_links.py` checks the others), so "
         "the remaining question is only whether merging at the scale of one neighbourhood removes real "
         "features: on the clean function it removed none.")
    emit()
    cand, step, ratio, true, duplicate = candidates_study(basis, f, ref)
    other = ~true & ~duplicate

    def lo(x):
        return f"{x.min():.2f}" if x.size else "-"

    emit("The threshold of the `magnitude` rule. Local minima of the eigen-gradient magnitude among 10 neighbours "
         f"(figure 7's function, K1 = 250, icosphere): {cand.size} candidates, {int(true.sum())} of them the "
         f"counterparts of the {len(ref)} mesh critical points (the nearest within 0.14 of each), the others "
         "duplicates beside a true point or local minima of `|grad F|` that are not critical.")
    emit()
    table(["measure", f"true ({int(true.sum())}): max", f"duplicates ({int(duplicate.sum())}): min",
           f"not critical ({int(other.sum())}): min"], [
        ["Newton step to the fitted critical point / spacing", f"{step[true].max():.2f}", lo(step[duplicate]),
         lo(step[other])],
        ["magnitude / median magnitude", f"{ratio[true].max():.2f}", lo(ratio[duplicate]), lo(ratio[other])],
    ])
    emit(f"It keeps candidates with a Newton step <= {critical.NEWTON_RADIUS} spacings: a margin of "
         f"{lo(step[other])} / {step[true].max():.2f} = "
         f"{(step[other].min() / step[true].max()) if other.any() else float('nan'):.1f}x on the clean function, "
         "which noise erodes (next section).")
    emit()
    return polar, p


# -- simplification ----------------------------------------------------------------------------

def nearest_candidate_step(basis, f, k1, position):
    """Newton step (in spacings) of the local minimum of the magnitude nearest to ``position``."""
    geom = basis.geometry
    idx = geom.knn_idx
    mag = np.linalg.norm(eg.eigen_gradient(basis, f, n_function=k1), axis=1)
    rows = np.arange(mag.size)[:, None]
    lowest = np.flatnonzero(np.all((mag[:, None] < mag[idx]) | ((mag[:, None] == mag[idx]) & (rows < idx)), axis=1))
    c = lowest[np.argmin(np.linalg.norm(geom.points[lowest] - position, axis=1))]
    _, g2, hess = local_quadratic(geom.points, geom.frames, idx, basis.reconstruct(f, k1), np.array([c]))
    spacing = np.linalg.norm(geom.points[idx[c]] - geom.points[c], axis=1).mean()
    return float(np.linalg.norm(np.linalg.solve(hess[0], g2[0])) / spacing)


def simplification(v, basis, f7, ref, polar, p):
    emit("## Simplification by the number of eigenvectors")
    emit()
    emit("Counts max/saddle/min and `#max - #saddle + #min` (2 on a sphere) against K1. Figure 7's function plus "
         "Gaussian noise of standard deviation 0.1 (its amplitude is about 0.9) on the 2562-point sphere, with both "
         "rules; `xyz + 0.1 N(0,1)` on the non-uniform 1500-point sphere, four seeds, default rule.")
    emit()
    rng = np.random.default_rng(0)
    noisy7 = f7 + 0.1 * rng.normal(size=f7.size)
    xyz = p[:, 0] * p[:, 1] * p[:, 2]
    noisy_xyz = [xyz + 0.1 * np.random.default_rng(s).normal(size=p.shape[0]) for s in range(4)]
    ks = (250, 200, 150, 100, 64, 60, 49, 36, 25, 16, 9, 4, 2)
    rows = []
    sizes = {"index": [], "magnitude": []}
    off = {"index": [], "magnitude": []}
    for k1 in ks:
        row = [k1]
        for rule in ("index", "magnitude"):
            cp = eg.critical_points(basis, noisy7, n_function=k1, rule=rule)
            sizes[rule].append(len(cp))
            if cp.euler_characteristic != 2:
                off[rule].append(k1)
            row += [counts(cp), cp.euler_characteristic]
        right = "-"
        if k1 <= polar.n_eigs:
            cps = [eg.critical_points(polar, g, n_function=k1) for g in noisy_xyz]
            right = ", ".join(f"{counts(c)} ({c.euler_characteristic})" for c in cps)
        rows.append(row + [right])
    table(["K1", "fig. 7 + noise, index", "Euler", "... magnitude", "Euler", "xyz + noise, seeds 0-3 (Euler)"], rows)
    for rule in ("index", "magnitude"):
        n = sizes[rule]
        grows = [f"K1 {ka} -> {kb}: {a} -> {b}" for ka, kb, a, b in zip(ks, ks[1:], n, n[1:]) if b > a]
        emit(f"- Figure 7 + noise, `{rule}`: the count " + ("never grows as K1 decreases" if not grows else
             f"grows at {'; '.join(grows)}") + "; the Euler sum is " +
             ("2 at every K1." if not off[rule] else f"off at K1 = {', '.join(map(str, off[rule]))}."))
    for k1 in off["magnitude"]:
        if k1 < 64:  # below 64 terms the reconstruction is no longer figure 7's function
            continue
        cp = eg.critical_points(basis, noisy7, n_function=k1, rule="magnitude")
        d, _ = cKDTree(cp.positions).query(ref.positions) if len(cp) else (np.full(len(ref), np.inf), None)
        for r in np.flatnonzero(d > 0.14):
            steps = nearest_candidate_step(basis, noisy7, k1, ref.positions[r])
            emit(f"  - `magnitude`, K1 = {k1}: the {ref.kinds[r]} at {np.round(ref.positions[r], 3).tolist()} is "
                 f"missed; the nearest local minimum of the magnitude has a Newton step of {steps:.2f} spacings "
                 f"(limit {critical.NEWTON_RADIUS}).")
        extra = cKDTree(ref.positions).query(cp.positions)[0] > 0.14 if len(cp) else np.zeros(0, bool)
        for i in np.flatnonzero(extra):
            emit(f"  - `magnitude`, K1 = {k1}: a {cp.kinds[i]} at {np.round(cp.positions[i], 3).tolist()} has no "
                 "mesh critical point within 0.14.")
    emit()
    plt = _plt()
    fig = plt.figure(figsize=(12, 3.6))
    for i, k1 in enumerate((250, 64, 25, 4)):
        ax = sphere_axes(fig, (1, 4, i + 1), f"K1 = {k1}")
        cp = eg.critical_points(basis, noisy7, n_function=k1)
        front = v @ np.array([0.6, 0.6, 0.5]) > -0.1
        draw_critical(ax, v, cp, front)
        ax.view_init(30, 45)
    fig.suptitle("Figure 7's function + noise: fewer eigenvectors, fewer critical points "
                 "(blue minimum, green saddle, red maximum)", fontsize=10)
    save(fig, "critical_points_simplification.png")


def noise_levels(v, faces, basis):
    emit("Held out (not used to choose the rule): other noise levels and samplings not seen above (the last "
         "one independent uniform samples, whose clumps and gaps made the fans' candidates widen). Figure 7's "
         "function + s N(0,1), three seeds each (100-102), K1 = 250, 200, 150, 100, 64, 49, 36, 25, 16, 9, 4 "
         "(33 cases per cell; s = 0 is the clean function, its three sequences alike, and on the icosphere its "
         "reconstruction from 9 or 4 terms is zero to rounding, so those cases are left out): cases whose Euler "
         "sum is not 2 / sequences (of 3) in which the count grows as K1 "
         "falls. On the icosphere the piecewise-linear reference of the same F (its mesh) is given too: where "
         "it grows, F itself gains critical points when a term is removed.")
    emit()
    ks = (250, 200, 150, 100, 64, 49, 36, 25, 16, 9, 4)
    p = shapes.sample_sphere(4000, "patches", seed=7)
    q = np.random.default_rng(5).normal(size=(4000, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # independent uniform samples: clumps and gaps
    clouds = [("icosphere 2562", basis, v), ("patches 4000", eg.SpectralBasis.from_points(p, n_eigs=250), p),
              ("independent uniform 4000", eg.SpectralBasis.from_points(q, n_eigs=250), q)]
    rows = []
    for name, b, pts in clouds:
        f7, _ = shapes.spherical_function_fig7(pts)
        for sd in (0.0, 0.05, 0.2, 0.3):
            row = [name, sd]
            for rule in ("index", "magnitude", "reference"):
                if rule == "reference" and b is not basis:
                    row.append("-")
                    continue
                def find(b, g, k1):
                    recon = b.reconstruct(g, k1)
                    if np.ptp(recon) <= 1e-9 * np.ptp(g):
                        return None  # constant to rounding: no critical point is the answer
                    if rule == "reference":
                        return eg.mesh_critical_points(v, faces, recon)
                    return eg.critical_points(b, g, n_function=k1, rule=rule)

                seqs = [(b, f7 + sd * np.random.default_rng(seed).normal(size=f7.size), ks)
                        for seed in (100, 101, 102)]
                ok, cases, grows = euler_and_growth(seqs, find)
                row.append(f"{cases - ok}/{cases}, {grows}/3")
            rows.append(row)
    table(["cloud", "noise s", "index", "magnitude", "mesh reference of F"], rows)


# -- real meshes -------------------------------------------------------------------------------

def fan_diagnostics(geom, faces, k=10):
    """How far a cloud's fans are from one triangulation, and neighbours across gaps.

    Returns (fraction of the points' own fan triangles in the fans of all three corners, fraction
    of points left open after mending, fraction of k-NN pairs more than 3 mesh edges apart).
    """
    import scipy.sparse as sp

    from eigengrad.links import mesh_edges, tangent_fans

    own = tangent_fans(geom.points, geom.frames, geom.knn_idx[:, :k], geom.tree, mend=False)
    tri = np.sort(np.column_stack([own.centre, own.a, own.b]), axis=1)
    _, inverse, counts = np.unique(tri, axis=0, return_inverse=True, return_counts=True)
    agree = float(np.mean(counts[inverse.ravel()] == 3))
    fans = tangent_fans(geom.points, geom.frames, geom.knn_idx[:, :k], geom.tree)
    n = geom.points.shape[0]
    edges, _, _ = mesh_edges(faces)
    adj = sp.coo_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(n, n)).tocsr()
    reach = (adj + sp.identity(n, format="csr")).astype(bool)
    reach3 = (reach @ reach @ reach).astype(bool).tocsr()
    rows = np.repeat(np.arange(n), k)
    near = np.asarray(reach3[rows, geom.knn_idx[:, :k].ravel()]).ravel()
    return agree, float(np.mean(~fans.closed)), float(np.mean(~near))


def real_meshes():
    try:
        import pymeshlab
    except ImportError:
        emit("(PyMeshLab is not installed: the real-mesh section is skipped; `pip install pymeshlab`.)")
        emit()
        return
    folder = os.path.join(os.path.dirname(pymeshlab.__file__), "tests", "sample_meshes")
    emit("## Real meshes: the point-cloud set against the mesh reference at every scale")
    emit()
    emit("PyMeshLab's sample meshes (duplicate vertices merged), their vertices as a point cloud "
         "(Voronoi-Laplace basis, 100 eigenpairs). Function: the height along the longest axis, scaled to "
         "[-0.5, 0.5], plus noise of standard deviation 0.02. At each K1 the cloud and the reference see the same "
         "reconstruction F: `critical_points` on the cloud (both rules), `mesh_critical_points` (Banchoff) of F "
         "on the mesh. Last column: a mesh-Laplace basis (`SpectralBasis.from_mesh`), whose `critical_points` use "
         "the mesh's 1-rings, against the reference of its own F. Counts max/saddle/min (Euler sum); the mesh's "
         "own V - E + F is given with its name.")
    emit()
    rows, diagnostics = [], []
    for name in ("bone.ply", "cow.obj"):
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(os.path.join(folder, name))
        ms.meshing_remove_duplicate_vertices()
        ms.meshing_remove_unreferenced_vertices()
        m = ms.current_mesh()
        v, faces = m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)
        basis = eg.SpectralBasis.from_points(v, n_eigs=100)
        mesh_basis = eg.SpectralBasis.from_mesh(v, faces, n_eigs=100)
        axis = int(np.argmax(np.ptp(v, axis=0)))
        height = (v[:, axis] - v[:, axis].min()) / np.ptp(v[:, axis]) - 0.5
        f = height + 0.02 * np.random.default_rng(0).normal(size=v.shape[0])
        chi = eg.mesh_topology.euler_characteristic(v, faces)
        spacing = basis.geometry.local_spacing.mean()
        for k1 in (100, 50, 25, 12, 6, 3):
            cp = eg.critical_points(basis, f, n_function=k1)
            literal = eg.critical_points(basis, f, n_function=k1, rule="magnitude")
            ref = eg.mesh_critical_points(v, faces, basis.reconstruct(f, k1))
            on_mesh = eg.critical_points(mesh_basis, f, n_function=k1)
            mesh_ref = eg.mesh_critical_points(v, faces, mesh_basis.reconstruct(f, k1))
            if len(cp) and len(ref):
                d, j = cKDTree(cp.positions).query(ref.positions)
                kinds = f"{np.mean((d <= 2 * spacing) & (cp.codes[j] == ref.codes)):.2f}"
            else:
                kinds = "-"
            rows.append([f"{name} ({v.shape[0]} vertices, V-E+F = {chi})", k1,
                         f"{counts(ref)} ({ref.euler_characteristic})",
                         f"{counts(cp)} ({cp.euler_characteristic})", kinds,
                         f"{counts(literal)} ({literal.euler_characteristic})",
                         f"{counts(on_mesh)} ({on_mesh.euler_characteristic}) vs {counts(mesh_ref)} "
                         f"({mesh_ref.euler_characteristic})"])
        agree, open_fans, across = fan_diagnostics(basis.geometry, faces)
        ratio = np.percentile(basis.geometry.local_spacing, 95) / np.percentile(basis.geometry.local_spacing, 5)
        diagnostics.append(f"| {name} | {100 * agree:.1f}% | {100 * open_fans:.1f}% | {100 * across:.2f}% | "
                           f"{ratio:.1f} |")
    table(["mesh", "K1", "mesh reference of F", "cloud, index", "reference points with a cloud point of the same "
           "kind within 2 spacings", "cloud, magnitude", "mesh basis, index vs its reference"], rows)
    emit("Why the cloud fails on the cow. The index rule's sum is exact when the cloud's fans form one "
         "triangulation; these columns measure how far they are from one: the share of the points' own fan "
         "triangles that are in the fans of all three of their corners, the share of points left open after the "
         "disagreeing regions are mended (never critical), the share of 10-nearest-neighbour pairs more than 3 "
         "mesh edges apart (neighbours across a thin part or a crease), and the ratio of the 95th to the 5th "
         "percentile of the local spacing.")
    emit()
    emit("| mesh | own fan triangles in all three fans | points left open | 10-NN pairs > 3 edges apart | spacing p95 / p5 |")
    emit("|---|---|---|---|---|")
    for line in diagnostics:
        emit(line)
    emit()
    emit("The bone is sampled finely for its shape and the cloud agrees with the reference at every scale. The "
         "cow's 2903 vertices are coarse for its ears, horns, legs and tail: its neighbourhoods reach across "
         "thin parts, its points' own fans disagree over large regions, and mending leaves a large share of its "
         "points open (table), so no local rule on the cloud alone sees its surface; both rules miss its Euler "
         "sum. With its faces "
         "(a mesh basis) the index rule follows the mesh's own rings and keeps the reference's sum at every K1.")
    emit()


# -- Jacobi sets -------------------------------------------------------------------------------

def jacobi(v_rot, faces):
    emit("## Jacobi set of x and y on the unit sphere")
    emit()
    emit("The truth is the great circle z = 0. Icosphere (2562 vertices) under a generic rotation, so "
         "that no vertex lies exactly on z = 0 or on a meridian plane (ties the combinatorial algorithm "
         "would have to break); point-cloud basis with 100 eigenpairs. Distance: `|z|` of the set's points "
         "(mean / max); coverage: the fraction of 720 samples of the circle with a set point within half "
         "a mean spacing (d0/2) and within d0.")
    emit()
    circle_t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    circle = np.stack([np.cos(circle_t), np.sin(circle_t), 0 * circle_t], 1)
    basis, t_eig = timed(eg.SpectralBasis.from_points, v_rot, n_eigs=100, repeat=1)
    d0 = basis.geometry.local_spacing.mean()
    x, y = v_rot[:, 0], v_rot[:, 1]

    def stats(name, pos, extra=""):
        z = np.abs(pos[:, 2])
        dc, _ = cKDTree(pos).query(circle)
        return [name, len(pos), f"{z.mean():.4f} / {z.max():.4f}", f"{np.mean(dc <= d0 / 2):.3f}",
                f"{np.mean(dc <= d0):.3f}", extra]

    js = eg.jacobi_set(basis, x, y)
    both_sides = np.any((np.sign(js.kappa)[:, None] * np.sign(js.kappa)[basis.geometry.knn_idx]) < 0, axis=1)
    ref = eg.mesh_jacobi_set(v_rot, faces, x, y)
    mesh_basis = eg.SpectralBasis.from_mesh(v_rot, faces, n_eigs=100)
    js_mesh = eg.jacobi_set(mesh_basis, x, y)
    rows = [
        stats("point cloud, `jacobi_set`", js.positions, f"{len(js.polylines)} polyline(s), closed: "
              f"{bool(js.polylines and js.polylines[0][0] == js.polylines[0][-1])}"),
        stats("point cloud, both sides of each sign change", v_rot[both_sides], "rule without the nearer-to-zero test"),
        stats("mesh basis (face normals), `jacobi_set`", js_mesh.positions, f"{len(js_mesh.polylines)} polyline(s)"),
        stats("mesh reference, vertices of the edges", ref.positions,
              f"{ref.edges.shape[0]} edges, {len(ref.polylines)} cycle(s)"),
    ]
    table(["set", "points", "mean / max distance", f"coverage d0/2 (d0 = {d0:.3f})", "coverage d0", "notes"], rows)
    d_cloud_ref = cKDTree(ref.positions).query(js.positions)[0]
    emit(f"Point-cloud set against the mesh reference: every point within {d_cloud_ref.max():.3f} of a reference "
         f"vertex (mean {d_cloud_ref.mean():.3f}).")
    emit()
    emit("Fewer eigenvectors (figure 5): `f = x + 0.3 sin(6y)`, `g = y + 0.3 cos(5z)` on the same cloud.")
    emit()
    f = x + 0.3 * np.sin(6 * y)
    g = y + 0.3 * np.cos(5 * v_rot[:, 2])
    rows = []
    for k1 in (100, 49, 25, 16, 9, 4):
        j = eg.jacobi_set(basis, f, g, n_function=k1)
        rows.append([k1, len(j), len([line for line in j.polylines if line.size > 5])])
    table(["K1", "points in the set", "polylines (> 5 points)"], rows)
    plt = _plt()
    fig = plt.figure(figsize=(12, 4))
    panels = [("x, y: point cloud", js, v_rot), ("x, y: mesh reference", ref, v_rot)]
    for i, (title, jset, pts) in enumerate(panels):
        ax = sphere_axes(fig, (1, 4, i + 1), title)
        ax.scatter(*pts.T, s=0.5, c="0.85", depthshade=False)
        for line in jset.polylines:
            ax.plot(*pts[line].T, c="tab:red", lw=1.2)
        ax.view_init(25, 30)
    for i, k1 in enumerate((100, 9)):
        j = eg.jacobi_set(basis, f, g, n_function=k1)
        ax = sphere_axes(fig, (1, 4, 3 + i), f"perturbed f, g: K1 = {k1}")
        ax.scatter(*v_rot.T, s=0.5, c="0.85", depthshade=False)
        ax.scatter(*j.positions.T, s=3, c="tab:red", depthshade=False)
        ax.view_init(25, 30)
    save(fig, "jacobi_sets.png")
    return basis, t_eig


# -- isometric reuse ---------------------------------------------------------------------------

def isometric():
    emit("## Isometric reuse (figure 6)")
    emit()
    emit("A jittered 48 x 32 grid on [-pi/2, pi/2] x [0, 2] (1536 points) and its basis (60 eigenpairs), "
         "reused on the sheet rolled around the y axis with radius R (an exact isometry). "
         "`f = sin(2u) cos(2v)`, analytic gradient by the chain rule; error: mean |grad - truth| / max |truth| "
         "over points 4 grid steps from the border.")
    emit()
    rng = np.random.default_rng(0)
    nu, nv = 48, 32
    u, w = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, nu), np.linspace(0, 2.0, nv), indexing="ij")
    step = np.pi / (nu - 1)
    u = u.ravel() + rng.uniform(-0.2, 0.2, nu * nv) * step
    w = w.ravel() + rng.uniform(-0.2, 0.2, nu * nv) * step
    flat = np.stack([u, w, 0 * u], 1)
    sheet = eg.SpectralBasis.from_points(flat, n_eigs=60)
    f = np.sin(2 * u) * np.cos(2 * w)
    fu, fv = 2 * np.cos(2 * u) * np.cos(2 * w), -2 * np.sin(2 * u) * np.sin(2 * w)
    inside = (np.abs(u) < np.pi / 2 - 4 * step) & (w > 4 * step) & (w < 2 - 4 * step)

    def roll(radius):
        if radius is None:
            return flat
        return np.stack([radius * np.sin(u / radius), w, radius - radius * np.cos(u / radius)], 1)

    def truth(radius):
        if radius is None:
            return np.stack([fu, fv, 0 * fu], 1)
        e_u = np.stack([np.cos(u / radius), 0 * u, np.sin(u / radius)], 1)
        return fu[:, None] * e_u + fv[:, None] * np.array([0.0, 1.0, 0.0])

    def err(g, t):
        return np.linalg.norm(g - t, axis=1)[inside].mean() / np.linalg.norm(t, axis=1).max()

    rows = []
    poses = (None, 1.0, 0.8, 0.6)
    cps_flat = eg.critical_points(sheet, f)
    for radius in poses:
        pose = roll(radius)
        t = truth(radius)
        reused = eg.eigen_gradient(sheet, f, points=pose)
        own = eg.eigen_gradient(eg.SpectralBasis.from_points(pose, n_eigs=60), f)
        fit = eg.fit_gradient(pose, f)
        cp = eg.critical_points(sheet, f, points=pose)
        same = np.array_equal(np.sort(cp.indices), np.sort(cps_flat.indices))
        js = eg.jacobi_set(sheet, pose[:, 0], pose[:, 1], points=pose)
        if radius is not None and len(js):
            off = np.abs(np.abs(u[js.indices]) - radius * np.pi / 2).max()
            contour = f"{len(js)} points, max ||u| - R pi/2| = {off:.3f}"
        else:
            contour = f"{len(js)} points"
        rows.append(["flat" if radius is None else f"R = {radius}", f"{100 * err(reused, t):.2f}%",
                     f"{100 * err(own, t):.2f}%", f"{100 * err(fit, t):.2f}%",
                     "same" if same else "differ", contour])
    table(["pose", "sheet's basis", "pose's own basis", "quadratic fit (k=15)", "critical points vs flat",
           "contour (Jacobi set of x, y), grid step 0.067"], rows)
    emit("The flat sheet's basis does as well on every rolled pose as a basis rebuilt on that pose: the error "
         "is the spectral truncation's, which an isometry does not change. For R = 1 the contour would be the "
         "sheet's border (u / R = +-pi/2 exactly there), so the set is (nearly) empty; for R < 1 it is the two "
         "lines |u| = R pi / 2.")
    emit()
    plt = _plt()
    fig = plt.figure(figsize=(12, 4))
    for i, radius in enumerate((1.0, 0.8, 0.6)):
        pose = roll(radius)
        js = eg.jacobi_set(sheet, pose[:, 0], pose[:, 1], points=pose)
        ax = fig.add_subplot(1, 3, i + 1, projection="3d")
        ax.scatter(*pose.T, s=0.5, c=f, cmap="coolwarm", depthshade=False)
        for line in js.polylines:
            ax.plot(*pose[line].T, c="k", lw=2.5)
        ax.set_title(f"R = {radius}: contour from the flat sheet's basis", fontsize=9)
        ax.set_box_aspect(tuple(np.ptp(pose, axis=0) + 0.2))
        ax.view_init(25, -70)
        ax.set_axis_off()
    save(fig, "isometric_contours.png")


# -- timing ------------------------------------------------------------------------------------

def timing(basis_2562, t_eig_2562):
    emit("## Time against the eigensolve")
    emit()
    emit("Best of three calls on one basis (the gradient's fit weights are kept after the first), on this machine's "
         "shared cores; the eigensolve is timed once (`SpectralBasis.from_points`, "
         "which includes neighbours, areas and the operator, with the solver `auto` picks). The 100,000-point "
         "sphere is drawn with blue-noise spacing (Lloyd's iterations take long at that size).")
    emit()
    rows = []
    cases = [("rotated icosphere", basis_2562, t_eig_2562)]
    for n in (10000, 100000):
        p = shapes.sample_sphere(n, "polar", seed=3, spacing="cvt" if n <= 10000 else "blue")
        basis, t_eig = timed(eg.SpectralBasis.from_points, p, n_eigs=100, repeat=1)
        cases.append(("non-uniform sphere", basis, t_eig))
    for name, b, t_e in cases:
        q = b.points
        f = q[:, 0] * q[:, 1] * q[:, 2] + 0.3 * np.sin(4 * q[:, 0])
        _, t_cp = timed(eg.critical_points, b, f)
        _, t_js = timed(eg.jacobi_set, b, q[:, 0], q[:, 1])
        rows.append([name, b.n_points, b.n_eigs, f"{t_e:.2f}", f"{t_cp:.3f}", f"{t_js:.3f}",
                     f"{t_cp / t_e:.3f}", f"{t_js / t_e:.3f}"])
    table(["cloud", "points", "N", "eigensolve (s)", "critical_points (s)", "jacobi_set (s)",
           "ratio crit / eig", "ratio jacobi / eig"], rows)


def main():
    emit("# Applications: critical points, Jacobi sets, isometric reuse")
    emit()
    emit("Produced by `python benchmarks/applications.py`; every number below is recomputed by it.")
    emit()
    t0 = time.perf_counter()
    v, faces = shapes.icosphere(4)
    basis250 = eg.SpectralBasis.from_points(v, n_eigs=250)
    f7, ref = figure7(v, faces, basis250)
    polar, p = rule_and_classifier(basis250, f7, ref)
    simplification(v, basis250, f7, ref, polar, p)
    noise_levels(v, faces, basis250)
    real_meshes()
    v_rot = v @ Rotation.random(random_state=3).as_matrix().T
    basis_rot, t_eig = jacobi(v_rot, faces)
    isometric()
    timing(basis_rot, t_eig)
    emit(f"Total run time: {time.perf_counter() - t0:.0f} s.")
    with atomic_output(RESULTS) as tmp:
        with open(tmp, "w") as fh:
            fh.write("\n".join(out_lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
