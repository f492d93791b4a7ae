"""Log-log plot of time against points, eigengrad and the peer, from the tables that
``benchmarks/speed.py`` appended to its markdown files.

    python benchmarks/plot_scaling.py benchmarks/results_speed.md benchmarks/results_scaling.md \
        -o benchmarks/figures/scaling.png
"""

from __future__ import annotations

import argparse
import sys

from eigengrad.spectrum import auto_solver

#: The speed benchmark's number of eigenpairs.
N_EIGS = 100


def read_rows(paths):
    rows = {}
    for path in paths:
        header = None
        for line in open(path):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells and cells[0] == "points":
                header = cells
                continue
            if header is None or not cells[0].isdigit() or len(cells) != len(header):
                continue
            row = dict(zip(header, cells))
            rows[(int(row["points"]), row["solver"])] = row
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_rows(args.tables)
    fig, ax = plt.subplots(figsize=(6, 4.2))
    # The default: the "auto" row where there is one, else the row of the solver auto picks.
    auto = {}
    for n in sorted({n for n, _ in rows}):
        for solver in ("auto", auto_solver(n, N_EIGS)):
            if (n, solver) in rows:
                auto[n] = float(rows[(n, solver)]["eigengrad total"])
                break
    pts = sorted(auto)
    ax.loglog(pts, [auto[n] for n in pts], "o-", lw=2, label="eigengrad, solver='auto'")
    for solver in sorted({s for _, s in rows} - {"auto"}):
        pts = sorted(n for n, s in rows if s == solver)
        ax.loglog(pts, [float(rows[(n, solver)]["eigengrad total"]) for n in pts], "o:", lw=1,
                  label=f"eigengrad, solver='{solver}'")
    peer = {}
    for (n, _), row in rows.items():
        peer[n] = float(row["peer total"])
    pts = sorted(peer)
    ax.loglog(pts, [peer[n] for n in pts], "s--", color="k", label="robust-laplacian + eigsh")
    ax.set_xlabel("points")
    ax.set_ylabel("seconds (operator + 100 eigenpairs + 1 gradient)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
