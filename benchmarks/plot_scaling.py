"""Log-log plot of time against points, eigengrad and the peer, from the tables that
``benchmarks/speed.py`` appended to its markdown files; with ``--pairs``, of time and peak memory
against eigenpairs from a table of ``benchmarks/shapes_speed.py``.

    python benchmarks/plot_scaling.py benchmarks/results_speed.md benchmarks/results_scaling.md \
        -o benchmarks/figures/scaling.png
    python benchmarks/plot_scaling.py --pairs benchmarks/results_shapes_speed.md -o benchmarks/figures/pairs.png
"""

from __future__ import annotations

import argparse
import re
import sys

from eigengrad.spectrum import auto_solver

#: The speed benchmark's number of eigenpairs.
N_EIGS = 100


def read_rows(paths):
    """Rows of speed.py tables of N_EIGS pairs by (points, solver), a later table replacing an
    earlier row; the rows of a baseline (the code before a change) are left out."""
    rows = {}
    for path in paths:
        header, pairs = None, N_EIGS
        for line in open(path):
            if line.startswith("Machine:"):
                found = re.search(r"--n-eigs (\d+)", line)
                pairs = int(found.group(1)) if found else N_EIGS
                continue
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells and cells[0] == "points":
                header = cells
                continue
            if header is None or not cells[0].isdigit() or len(cells) != len(header) or pairs != N_EIGS:
                continue
            row = dict(zip(header, cells))
            if "baseline" not in row["solver"]:
                rows[(int(row["points"]), row["solver"])] = row
    return rows


def read_pairs_rows(paths):
    """Rows of shapes_speed.py tables by (shape, points, pairs); a later table replaces an earlier row."""
    rows = {}
    for path in paths:
        header = None
        for line in open(path):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells and cells[0] == "shape":
                header = cells
                continue
            if header is None or len(cells) != len(header) or not cells[1].isdigit():
                continue
            row = dict(zip(header, cells))
            rows[(row["shape"], int(row["points"]), int(row["pairs"]))] = row
    return rows


def plot_pairs(paths, output, plt) -> None:
    """Seconds and peak memory against pairs, both sides, one line per shape and size."""
    rows = read_pairs_rows(paths)
    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 4.2))
    for shape, points in sorted({(s, n) for s, n, _ in rows}):
        pairs = sorted(k for s, n, k in rows if (s, n) == (shape, points))
        if len(pairs) < 2:
            continue
        got = [rows[(shape, points, k)] for k in pairs]
        tag = f"{shape.split(' (')[0]}, {points} points"
        ax_t.loglog(pairs, [float(r["eigengrad"]) for r in got], "o-", lw=2, label=f"eigengrad, {tag}")
        ax_t.loglog(pairs, [float(r["peer"]) for r in got], "s--", color="k", label=f"peer, {tag}")
        ax_m.loglog(pairs, [float(r["peak GB"]) for r in got], "o-", lw=2, label=f"eigengrad, {tag}")
        ax_m.loglog(pairs, [float(r["peer peak GB"]) for r in got], "s--", color="k", label=f"peer, {tag}")
    for ax, label in ((ax_t, "seconds (operator + eigenpairs + 1 gradient)"), (ax_m, "peak memory (GB)")):
        ax.set_xlabel("eigenpairs")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(output, dpi=120)
    print(f"wrote {output}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--pairs", action="store_true", help="against eigenpairs, from shapes_speed.py tables")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if args.pairs:
        plot_pairs(args.tables, args.output, plt)
        return 0

    rows = read_rows(args.tables)
    fig, (ax, ax_m) = plt.subplots(1, 2, figsize=(10, 4.2))
    # The default: the "auto" row where there is one, else the row of the solver auto picks.
    auto = {}
    for n in sorted({n for n, _ in rows}):
        for solver in ("auto", auto_solver(n, N_EIGS)):
            if (n, solver) in rows:
                auto[n] = rows[(n, solver)]
                break
    pts = sorted(auto)
    ax.loglog(pts, [float(auto[n]["eigengrad total"]) for n in pts], "o-", lw=2, label="eigengrad, solver='auto'")
    ax_m.loglog(pts, [float(auto[n]["peak GB"]) for n in pts], "o-", lw=2, label="eigengrad, solver='auto'")
    for solver in sorted({s for _, s in rows} - {"auto"}):
        pts = sorted(n for n, s in rows if s == solver)
        ax.loglog(pts, [float(rows[(n, solver)]["eigengrad total"]) for n in pts], "o:", lw=1,
                  label=f"eigengrad, solver='{solver}'")
    peer = {}
    for (n, _), row in rows.items():
        peer[n] = row
    pts = sorted(peer)
    ax.loglog(pts, [float(peer[n]["peer total"]) for n in pts], "s--", color="k", label="robust-laplacian + eigsh")
    ax_m.loglog(pts, [float(peer[n]["peer peak GB"]) for n in pts], "s--", color="k", label="robust-laplacian + eigsh")
    ax.set_xlabel("points")
    ax.set_ylabel("seconds (operator + 100 eigenpairs + 1 gradient)")
    ax_m.set_xlabel("points")
    ax_m.set_ylabel("peak memory (GB)")
    for a in (ax, ax_m):
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
