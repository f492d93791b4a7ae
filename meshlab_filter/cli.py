"""``eigengrad-meshlab INPUT OUTPUT``: eigen-gradients (and critical points, Jacobi sets) of a
per-vertex function of a mesh file, written to a file MeshLab opens with the results visible.

The output has the gradient magnitude as the vertex quality (MeshLab: Render > Color > Per
Vertex Quality, or Filters > Quality Measure), the critical or Jacobi points as the vertex
selection, optionally colours, and for PLY the custom attributes ``eigengrad_gradient``
(also as ``eigengrad_gradient_x/_y/_z``), ``eigengrad_magnitude``, ``eigengrad_critical``,
``eigengrad_jacobi`` and ``eigengrad_kappa``.

Progress goes to stderr, a one-line summary to stdout. Any failure is one line on stderr and a
non-zero exit status; the output file is written only when everything succeeded.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["main", "build_parser"]

PROG = "eigengrad-meshlab"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Eigen-gradient of a per-vertex function of a mesh or point cloud (any format "
                    "PyMeshLab reads), with optional critical points and Jacobi set, saved to a file "
                    "MeshLab shows (PLY keeps every result as a custom attribute).")
    parser.add_argument("input", metavar="INPUT", help="mesh or point cloud: PLY, OBJ, OFF, STL, XYZ, ...")
    parser.add_argument("output", metavar="OUTPUT", help="result file; its extension picks the format (PLY keeps the attributes)")
    parser.add_argument("--source", default="quality",
                        help="the function: 'quality' (vertex quality, default), a PLY vertex property or "
                             "custom attribute name, or x, y, z")
    parser.add_argument("--n-eigs", type=int, default=100, help="eigenpairs N of the basis (default 100)")
    parser.add_argument("--n-function", type=int, default=None, help="K1: eigenvectors used for the function (default N)")
    parser.add_argument("--n-embed", type=int, default=None, help="K2: eigenvectors of the embedding (default N)")
    parser.add_argument("-k", "--neighbours", type=int, default=10, help="neighbours of the local fits (default 10)")
    parser.add_argument("--laplacian", choices=("auto", "mesh", "points"), default="auto",
                        help="operator: mesh-Laplace with faces, Voronoi-Laplace for a point cloud (default auto)")
    parser.add_argument("--method", choices=("chain", "paper"), default="chain",
                        help="Step-3 estimator of the eigen-gradient (default chain)")
    parser.add_argument("--critical", action="store_true", help="find the critical points (selected in the output)")
    parser.add_argument("--jacobi", metavar="G", default=None,
                        help="find the Jacobi set with the second function G (named like --source; selected)")
    parser.add_argument("--save-points", action="store_true",
                        help="also write the critical points (OUTPUT_critical_points.EXT, codes as quality) and "
                             "the Jacobi set (OUTPUT_jacobi_set.obj: OBJ keeps its polylines as edges) beside OUTPUT")
    parser.add_argument("--clean", action="store_true",
                        help="first remove unreferenced and duplicated vertices and zero-area faces (PyMeshLab filters)")
    parser.add_argument("--colorize", action="store_true", help="colour the vertices by the gradient magnitude")
    parser.add_argument("--ascii", action="store_true", help="write an ASCII PLY instead of a binary one")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    return parser


def _fail(message, status: int = 1, state=None) -> int:
    if state and state.get("bar_open"):
        print(file=sys.stderr)  # end the unfinished progress bar's line
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    return status


def _check_output(path: str) -> None:
    """Fail before the long computation when the output cannot be written."""
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ValueError(f"output {path!r} is a folder")
    if not os.path.splitext(path)[1]:
        raise ValueError(f"output {path!r} has no extension to choose a format from (e.g. .ply)")
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} is not writable")


def _progress_bars(quiet: bool, state: dict):
    """tqdm bars on stderr that remember whether one is left open (to end its line on error)."""
    from ..progress import tqdm_progress

    bars = tqdm_progress(disable=quiet)
    if bars is None or quiet:
        return bars

    def callback(stage: str, done: int, total: int) -> None:
        state["bar_open"] = done < total
        bars(stage, done, total)

    return callback


def run(args, state=None) -> str:
    """Do the work of :func:`main` for parsed ``args``; returns the summary line.
    ``state["bar_open"]`` tells whether a progress bar was left unfinished."""
    state = {} if state is None else state
    from . import files, filters

    pymeshlab = filters._pymeshlab()
    _check_output(args.output)
    ms = pymeshlab.MeshSet()
    loaded = files.load_mesh(ms, args.input)
    if args.clean:
        loaded["vertex_number"] = filters.clean_mesh(ms)["vertex_number"]
    # Read the functions before the gradient replaces the vertex quality.
    f = filters.vertex_function(ms, args.source)
    g = filters.vertex_function(ms, args.jacobi) if args.jacobi is not None else None
    progress = _progress_bars(args.quiet, state)
    common = dict(n_eigs=args.n_eigs, n_function=args.n_function, k=args.neighbours,
                  laplacian=args.laplacian, progress=progress)
    measures = filters.eigen_gradient(ms, source=f, n_embed=args.n_embed, method=args.method,
                                      colorize=args.colorize, **common)
    parts = [f"{loaded['vertex_number']} vertices ({measures['laplacian']} Laplacian, N={measures['n_eigs']})",
             f"|grad| {measures['magnitude_min']:.4g}..{measures['magnitude_max']:.4g}"]
    selected, point_meshes, also = [], [], []
    stem, extension = os.path.splitext(args.output)
    if args.critical:
        found = filters.critical_points(ms, source=f, select=False, new_mesh=args.save_points, **common)
        point_meshes.append((found["new_mesh_id"], f"{stem}_critical_points{extension}"))
        selected.append(filters.CRITICAL_ATTRIBUTE)
        parts.append(f"{found['critical_number']} critical points ({found['minimum_number']} minima, "
                     f"{found['saddle_number']} saddles, {found['maximum_number']} maxima)")
    if g is not None:
        found = filters.jacobi_set(ms, source=f, second_source=g, select=False, new_mesh=args.save_points, **common)
        # PyMeshLab writes edges to OBJ, not to PLY.
        point_meshes.append((found["new_mesh_id"], f"{stem}_jacobi_set.obj"))
        selected.append(filters.JACOBI_ATTRIBUTE)
        parts.append(f"{found['jacobi_number']} Jacobi points")
    if selected:
        filters.select_vertices(ms, *selected)
    written = files.save_mesh(ms, args.output, binary=not args.ascii)
    if args.save_points:
        main_id = ms.current_mesh_id()
        for mesh_id, path in point_meshes:
            if mesh_id is None:  # an empty set has no mesh to write
                continue
            ms.set_current_mesh(mesh_id)
            files.save_mesh(ms, path, binary=not args.ascii)
            also.append(path)
        ms.set_current_mesh(main_id)
    if written["format"] != "ply":
        print(f"{PROG}: note: .{written['format']} files cannot hold custom attributes; the magnitude is "
              "kept only where the format stores vertex quality (use .ply to keep everything)",
              file=sys.stderr)
    return f"wrote {args.output}: " + ", ".join(parts) + (f"; also wrote {', '.join(also)}" if also else "")


def main(argv=None) -> int:
    """Entry point of ``eigengrad-meshlab``; returns the exit status."""
    args = build_parser().parse_args(argv)
    state: dict = {}
    try:
        summary = run(args, state)
    except KeyboardInterrupt:
        return _fail("interrupted", 130, state)
    except (ValueError, ImportError, OSError, MemoryError) as exc:
        return _fail(exc, 1, state)
    except Exception as exc:  # a failure of PyMeshLab or the solver: still one line, no traceback
        return _fail(f"{type(exc).__name__}: {exc}", 1, state)
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
