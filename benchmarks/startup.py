"""Start-up cost of the command line: `eigengrad gradient scan.ply -o out.ply` with the core's own
file layer, against the same run with PyMeshLab and Open3D loaded first (what every command
paid when reading and writing went through them).

    python benchmarks/startup.py [--repeats 5] [--output benchmarks/startup.md]
"""

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

from report import print_table

RUN = ("from eigengrad.cli import main; import sys; "
       "sys.exit(main(['gradient', {src!r}, '-o', {out!r}, '--n-eigs', '20', '-q']))")


def timed(code: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--output", default=os.path.join(os.path.dirname(__file__), "startup.md"))
    args = parser.parse_args(argv)
    from eigengrad import meshio, shapes

    folder = tempfile.mkdtemp()
    v, f = shapes.icosphere(2)
    src, out = os.path.join(folder, "scan.ply"), os.path.join(folder, "out.ply")
    meshio.write_ply(src, v, f)
    plain = RUN.format(src=src, out=out)
    hosts = "import pymeshlab, open3d; " + plain
    rows = {"core file layer": [], "PyMeshLab and Open3D loaded first": []}
    for _ in range(args.repeats):  # interleaved, so that load changes hit both alike
        rows["core file layer"].append(timed(plain))
        rows["PyMeshLab and Open3D loaded first"].append(timed(hosts))
    base = statistics.median(rows["core file layer"])
    lines = [
        "# Command start-up: the core's file layer against loading the host libraries",
        "",
        f"`python benchmarks/startup.py --repeats {args.repeats}`; machine: {platform.machine()}, "
        f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} when it finished (other work "
        f"running: compare the ratio, not the seconds), Python {platform.python_version()}; "
        "`eigengrad gradient` on a 162-vertex "
        "PLY with 20 eigenpairs (the computation is a small part), one process per run, runs interleaved.",
        "",
        "| run | median wall time (s) | min (s) | ratio to the core file layer |",
        "|---|---|---|---|",
    ]
    for name, times in rows.items():
        lines.append(f"| {name} | {statistics.median(times):.2f} | {min(times):.2f} | "
                     f"{statistics.median(times) / base:.2f} |")
    print_table(lines, args.output, append=False)


if __name__ == "__main__":
    main()
