"""``eigengrad-meshlab INPUT OUTPUT``: eigen-gradients (and critical points, Jacobi sets) of a
per-vertex function of a mesh file, written to a file MeshLab opens with the results visible.

The output has the gradient magnitude as the vertex quality (MeshLab: Render > Color > Per
Vertex Quality, or Filters > Quality Measure), the critical or Jacobi points as the vertex
selection, optionally colours, and for PLY the custom attributes ``eigengrad_gradient``
(also as ``eigengrad_gradient_x/_y/_z``), ``eigengrad_magnitude``, ``eigengrad_critical``,
``eigengrad_jacobi`` and ``eigengrad_kappa``.

It takes the options of ``eigengrad`` (one table: the same names, defaults and summary lines)
and reads input through the same file layer, so a file is refused with the same message by
both. Progress goes to stderr, a one-line summary to stdout (both silenced by ``--quiet``). Any
failure is one line on stderr and a non-zero exit status; the output file is written only when
everything succeeded.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from .. import schema

__all__ = ["main", "build_parser"]

PROG = "eigengrad-meshlab"


def build_parser() -> argparse.ArgumentParser:
    """The ``eigengrad-meshlab`` parser: the options of ``eigengrad`` (one table, the same names
    and defaults) and those that only MeshLab output has."""
    from .. import cli as core_cli

    parser = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Eigen-gradient of a per-vertex function of a mesh or point cloud (any format "
                    "PyMeshLab reads), with optional critical points and Jacobi set, saved to a file "
                    "MeshLab shows (PLY keeps every result as a custom attribute).")
    core_cli.add_version(parser, PROG)
    parser.add_argument("input", metavar="INPUT", help="mesh or point cloud: PLY, OBJ, OFF, STL, XYZ, ...")
    parser.add_argument("output", metavar="OUTPUT", help="result file; its extension picks the format (PLY keeps the attributes)")
    core_cli.add_options(parser, "source", *core_cli.GRADIENT_OPTIONS, *core_cli.BASIS_OPTIONS, "basis",
                         *core_cli.PICTURE_OPTIONS, "clean", "quiet")
    parser.add_argument("--critical", action="store_true", help="find the critical points (selected in the output)")
    parser.add_argument("--jacobi", metavar="G", default=None,
                        help="find the Jacobi set with the second function G (named like --source; selected)")
    parser.add_argument("--rule", choices=("index", "magnitude"), default="index",
                        help="critical points: the index rule, or the paper's rule read literally")
    parser.add_argument("--save-points", action="store_true",
                        help="also write the critical points (OUTPUT_critical_points.EXT, codes as quality) and "
                             "the Jacobi set (OUTPUT_jacobi_set.obj: OBJ keeps its polylines as edges) beside OUTPUT")
    parser.add_argument("--colorize", action="store_true", help="colour the vertices by the gradient magnitude")
    parser.add_argument("--ascii", action="store_true", help="write an ASCII PLY instead of a binary one")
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


def _spectral_basis(ms, args, progress):
    """The basis of the (cleaned) mesh: loaded from ``--basis`` when it exists and belongs to
    the mesh, else None (the filters' cache builds it; it is then saved to ``--basis``)."""
    from ..spectrum import SpectralBasis
    from . import filters

    if args.basis is None or not os.path.exists(args.basis):
        return None
    basis = SpectralBasis.load(args.basis)
    vertices, _ = filters.mesh_arrays(ms)
    if basis.n_points != vertices.shape[0] or not np.array_equal(basis.points, vertices):
        raise ValueError(f"basis cache {args.basis!r} does not belong to {args.input!r}: it was built on "
                         f"{basis.n_points} points (fingerprint {basis.fingerprint()}); delete it or name "
                         "another --basis")
    return basis


def _picture(ms, args, measures, found_critical, found_jacobi) -> None:
    from ..figures import default_up, render_result
    from . import filters

    mesh = filters._current_mesh(ms)
    vertices, faces = filters.mesh_arrays(ms)
    picture = dict(values=np.asarray(mesh.vertex_custom_scalar_attribute_array(filters.MAGNITUDE_ATTRIBUTE)),
                   gradient=np.asarray(mesh.vertex_custom_point_attribute_matrix(filters.GRADIENT_ATTRIBUTE)))
    if found_critical is not None:
        picture["critical"] = _Critical(vertices[found_critical["indices"]],
                                        [schema.Kind(c).label for c in found_critical["codes"]])
    if found_jacobi is not None:
        picture["jacobi"] = vertices[np.asarray(mesh.vertex_custom_scalar_attribute_array(filters.JACOBI_ATTRIBUTE)) > 0]
    render_result(args.png, vertices, faces=faces, title=os.path.basename(args.input), view=args.view,
                  up=default_up(args.input, args.up), **picture)


class _Critical:
    """Positions and kinds of critical points, as the picture needs them."""

    def __init__(self, positions, kinds):
        self.positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        self.kinds = np.asarray(kinds, dtype=str)


def _refuse_what_clean_fixes(ms, args) -> None:
    """Before the eigensolve, refuse with the message of ``eigengrad`` what ``--clean`` fixes:
    vertices on no triangle with area, and repeated points (the filters compute on the mesh's
    own vertices, so they cannot give a repeated row its twin's result as ``eigengrad`` does)."""
    from ..cleaning import prepare_input
    from ..pipeline import resolve_laplacian
    from . import filters

    vertices, faces = filters.mesh_arrays(ms)
    prepared = prepare_input(vertices, faces, mesh_operator=resolve_laplacian(args.laplacian, faces) == "mesh")
    if prepared.duplicate_rows:
        raise ValueError(f"{prepared.notes[0].split(' (')[0]}; rerun with --clean to merge them (MeshLab's "
                         "filter; the output then has the merged vertices), or use `eigengrad`, which "
                         "keeps every row and gives it its twin's result")


def run(args, state=None) -> str:
    """Do the work of :func:`main` for parsed ``args``; returns the summary line.
    ``state["bar_open"]`` tells whether a progress bar was left unfinished."""
    state = {} if state is None else state
    from .. import cli as core_cli
    from ..fileio import atomic_output
    from ..mesh_topology import euler_characteristic
    from ..pipeline import critical_summary
    from . import files, filters

    pymeshlab = filters._pymeshlab()
    _check_output(args.output)
    if args.png:
        core_cli._check_output(args.png, ".png", "--png")
        if args.view is not None:
            from ..figures import view_angles

            view_angles(args.view)  # a bad --view fails before the computation
    if args.basis and not os.path.exists(args.basis):
        core_cli._check_output(args.basis, ".npz", "--basis")
    ms = pymeshlab.MeshSet()
    loaded = files.load_mesh(ms, args.input)
    notes = list(loaded.get("notes", []))
    if args.clean:
        cleaned = filters.clean_mesh(ms)
        loaded["vertex_number"] = cleaned["vertex_number"]
        notes += cleaned["notes"]
    else:
        _refuse_what_clean_fixes(ms, args)
    # Read the functions before the gradient replaces the vertex quality.
    f = filters.vertex_function(ms, args.source)
    g = filters.vertex_function(ms, args.jacobi) if args.jacobi is not None else None
    basis = _spectral_basis(ms, args, None)
    core_cli.check_sizes(args, loaded["vertex_number"], None if basis is None else basis.n_eigs)
    progress = _progress_bars(args.quiet, state)
    common = dict(n_eigs=args.n_eigs, n_function=args.n_function, k=args.k, laplacian=args.laplacian,
                  h=args.h, basis=basis, progress=progress)
    measures = filters.eigen_gradient(ms, source=f, n_embed=args.n_embed, method=args.method, t=args.t,
                                      colorize=args.colorize, **common)
    vertices, faces = filters.mesh_arrays(ms)
    if args.basis and basis is None:  # the filters' cache holds the basis just built
        basis = filters.basis_cache().get(vertices, faces, args.n_eigs, args.laplacian, args.h)
        basis.save(args.basis)
    kind = core_cli.operator_name(measures["laplacian"])
    described = f"{loaded['vertex_number']} points"
    if faces is not None and measures["laplacian"] == "mesh":
        described += f", mesh V - E + F = {euler_characteristic(vertices, faces)}"
    parts = [f"gradient of {args.source}: {described}, {measures['n_eigs']} eigenpairs ({kind})"
             + "".join(f"; {note}" for note in notes),
             f"|grad| {measures['magnitude_min']:.3g}..{measures['magnitude_max']:.3g}",
             measures["scale"]]
    selected, point_meshes, also = [], [], []
    found_critical = found_jacobi = None
    stem, extension = os.path.splitext(args.output)
    if args.critical:
        found_critical = filters.critical_points(ms, source=f, select=False, new_mesh=args.save_points,
                                                 rule=args.rule, **common)
        point_meshes.append((found_critical["new_mesh_id"], f"{stem}_critical_points{extension}"))
        selected.append(filters.CRITICAL_ATTRIBUTE)
        parts.append(f"critical points of {args.source}: "
                     f"{critical_summary(found_critical['codes'], found_critical['multiplicity'])}")
    if g is not None:
        found_jacobi = filters.jacobi_set(ms, source=f, second_source=g, select=False,
                                          new_mesh=args.save_points, **common)
        # PyMeshLab writes edges to OBJ, not to PLY.
        point_meshes.append((found_jacobi["new_mesh_id"], f"{stem}_jacobi_set.obj"))
        selected.append(filters.JACOBI_ATTRIBUTE)
        parts.append(f"Jacobi set of {args.source} and {args.jacobi}: {found_jacobi['jacobi_number']} points in "
                     f"{found_jacobi['polyline_number']} polylines")
    if selected:
        filters.select_vertices(ms, *selected)
    if args.png:
        with atomic_output(args.png) as png_tmp:
            png_args = argparse.Namespace(**{**vars(args), "png": png_tmp})
            _picture(ms, png_args, measures, found_critical, found_jacobi)
            written = files.save_mesh(ms, args.output, binary=not args.ascii)
    else:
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
    return f"wrote {args.output}: " + "; ".join(parts) + (f"; also wrote {', '.join(also)}" if also else "")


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
    if not args.quiet:
        print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
