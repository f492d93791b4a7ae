"""The ``eigengrad`` command: files in, PLY files and pictures out.

::

    eigengrad gradient scan.ply -o grad.ply --source z --png grad.png
    eigengrad basis scan.ply -o scan.npz            # decompose once ...
    eigengrad critical scan.ply -o crit.ply --basis scan.npz   # ... reuse for every function
    eigengrad jacobi scan.ply -o jacobi.ply --source x --second-source y
    eigengrad demo | eigengrad reproduce

Progress bars go to stderr, a one-line summary to stdout (both silenced by ``--quiet``). An
error is one line on stderr and exit status 1 (2 for a usage error); no output file is ever
left half-written.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from . import __version__, figures, meshio, schema
from .cleaning import prepare_input
from .critical import critical_points
from .fileio import atomic_output
from .gradient import eigen_gradient, gradient_and_scale
from .jacobi import jacobi_set
from .mesh_topology import euler_characteristic
from .meshio import source_function
from .pipeline import build_basis, critical_summary, resolve_laplacian, scale_summary
from .progress import Progress, tqdm_progress
from .spectrum import SpectralBasis
from .validation import check_counts

__all__ = ["main", "build_parser", "OPTIONS", "add_options", "add_version", "check_sizes", "operator_name",
           "EXIT_OK", "EXIT_ERROR", "EXIT_USAGE", "COMMANDS"]

#: Exit status of a command that worked, ...
EXIT_OK = 0
#: ... of one that failed (bad input, a file that cannot be written), ...
EXIT_ERROR = 1
#: ... and of a command line that cannot work as given.
EXIT_USAGE = 2
# The command in progress, so that a failure can tidy its progress bar before the error line.
_RUNS: list = []
_DELEGATED = {
    "demo": ("eigengrad.demo", "run the built-in demonstration (its own options follow)"),
    "reproduce": ("eigengrad.reproduce", "reproduce the paper's tables and write the report "
                                         "(its own options follow)"),
    "batch": ("eigengrad.batch", "run gradient, critical or jacobi over many files on Dask "
                                 "(its own options follow)"),
}


class UsageError(Exception):
    """A command line that cannot work as given (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except where there is none to show (required options, off switches and
    None, which each help text explains)."""

    def _get_help_string(self, action):
        if action.required or action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _StoreExplicit(argparse.Action):
    """Store a value and remember that it was given, so that it can be checked against a cache."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        given = set(getattr(namespace, "explicit", None) or ())
        given.add(self.dest)
        namespace.explicit = given


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {value}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite positive number, got {text!r}")
    return value


# -- the options table, shared with eigengrad-meshlab ----------------------------------------

#: Every option of the analysis commands, by destination: (flags, argparse keywords). The
#: ``eigengrad`` subcommands and ``eigengrad-meshlab`` both take theirs from here, so a name,
#: a default or a help text is written once.
OPTIONS = {
    "source": (("--source",), dict(
        default="z", metavar="NAME",
        help="the function: a coordinate (x, y, z) or a per-vertex scalar of the file (a PLY or "
             "PCD property, or quality)")),
    "n_eigs": (("--n-eigs",), dict(
        type=_count, default=100, action=_StoreExplicit, metavar="N",
        help="eigenpairs of the Laplace operator")),
    "laplacian": (("--laplacian",), dict(
        choices=("auto", "mesh", "points"), default="auto", action=_StoreExplicit,
        help="operator: mesh-Laplace for triangles, Voronoi-Laplace for points; auto picks "
             "mesh-Laplace when the input has triangles")),
    "h": (("--h",), dict(
        type=_positive, default=None, action=_StoreExplicit, metavar="H",
        help="Gaussian kernel width, in squared units of the coordinates; None uses 2 d0^2, d0 the "
             "mean distance to the 10 nearest neighbours")),
    "n_function": (("--n-function",), dict(
        type=_count, default=None, metavar="K1",
        help="eigenvectors used for the function; fewer give a smoother, coarser-scale result "
             "(None: all N)")),
    "n_embed": (("--n-embed",), dict(
        type=_count, default=None, metavar="K2",
        help="eigenvectors of the embedding, K1 <= K2 <= N (None: all N; used by --method paper)")),
    "method": (("--method",), dict(
        choices=("chain", "paper"), default="chain",
        help="chain: gradient of the truncated expansion; paper: the paper's step 3 with the "
             "constant C")),
    "t": (("--t",), dict(
        type=_positive, default=None, metavar="T",
        help="diffusion time for --method paper (None: 30 d0^2)")),
    "k": (("-k", "--neighbours", "--k"), dict(
        dest="k", type=_count, default=None, metavar="K",
        help="nearest neighbours of the local fits (default: the adaptive default's, 10 where f is "
             "clean to 15 where it is noisy; the paper's 10 with --n-function or --method paper)")),
    "basis": (("--basis",), dict(
        metavar="CACHE", default=None,
        help="spectral basis cache (.npz): reused when it exists and belongs to INPUT, otherwise "
             "computed and written there")),
    "png": (("--png",), dict(
        metavar="PICTURE", default=None, help="also write a picture of the result (.png)")),
    "view": (("--view",), dict(
        default=None, metavar="VIEW",
        help="the picture's view: front, side, top, or AZIMUTH,ELEVATION in degrees (default: "
             "30,20, a three-quarter view from the front)")),
    "up": (("--up",), dict(
        choices=("x", "y", "z", "-x", "-y", "-z"), default=None,
        help="the input's up axis, kept up in the picture (default: y for OBJ, PLY, OFF; z for "
             "STL, XYZ, PTS, PCD)")),
    "clean": (("--clean",), dict(
        action="store_true",
        help="compute on the cleaned mesh and write it: repeated vertices merged, triangles "
             "without area and vertices on no triangle left out (without it, every input row is "
             "kept and repeated rows get their twin's result)")),
    "quiet": (("--quiet", "-q"), dict(
        action="store_true", help="no progress bars and no summary line (errors are still shown)")),
}
#: The options of the basis, of the gradient (all), of critical points and Jacobi sets, and of
#: the picture.
BASIS_OPTIONS = ("n_eigs", "laplacian", "h")
GRADIENT_OPTIONS = ("n_function", "n_embed", "method", "t", "k")
SET_OPTIONS = ("n_function", "k")
PICTURE_OPTIONS = ("png", "view", "up")


def add_options(parser, *names: str) -> None:
    """Add the options ``names`` (keys of :data:`OPTIONS`) to an argparse parser or group.

    Parameters
    ----------
    parser : argparse.ArgumentParser or argparse._ArgumentGroup
        Where to add them.
    *names : str
        Keys of :data:`OPTIONS`, e.g. ``"source"``, ``"n_eigs"``.

    Returns
    -------
    None

    Examples
    --------
    >>> import argparse
    >>> parser = argparse.ArgumentParser()
    >>> add_options(parser, "source", "n_eigs")
    >>> args = parser.parse_args(["--n-eigs", "8"])
    >>> args.source, args.n_eigs
    ('z', 8)
    """
    for name in names:
        flags, keywords = OPTIONS[name]
        parser.add_argument(*flags, **keywords)


def add_version(parser, prog: str) -> None:
    """``--version``, as every eigengrad command prints it.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    prog : str
        The command's name, printed before the version number.

    Returns
    -------
    None

    Examples
    --------
    >>> import argparse
    >>> parser = argparse.ArgumentParser()
    >>> add_version(parser, "eigengrad-meshlab")
    >>> "--version" in parser.format_help()
    True
    """

    parser.add_argument("--version", action="version", version=f"{prog} {__version__}")


# -- the parser ---------------------------------------------------------------------------

def _add_input(parser, output_help: str) -> None:
    parser.add_argument("input", metavar="INPUT",
                        help="point cloud or mesh: .ply .obj .off .stl .xyz .pts .pcd")
    parser.add_argument("-o", "--output", metavar="OUTPUT", required=True, help=output_help)
    add_options(parser, "quiet", "clean")


def _add_basis_options(parser) -> None:
    add_options(parser.add_argument_group("spectral basis"), *BASIS_OPTIONS)


def _add_analysis_options(parser, embed: bool) -> None:
    add_options(parser, "source")
    add_options(parser.add_argument_group("eigen-gradient"), *(GRADIENT_OPTIONS if embed else SET_OPTIONS))
    add_options(parser, "basis", *PICTURE_OPTIONS)


def build_parser() -> argparse.ArgumentParser:
    """The ``eigengrad`` argument parser with its subcommands.

    Returns
    -------
    argparse.ArgumentParser
        With the subcommands ``gradient``, ``critical``, ``jacobi``, ``basis`` and the delegated
        ``demo``, ``reproduce`` and ``batch``.

    Examples
    --------
    >>> args = build_parser().parse_args(["critical", "scan.ply", "-o", "crit.ply", "--n-eigs", "50"])
    >>> args.command, args.source, args.n_eigs, args.rule
    ('critical', 'z', 50, 'index')
    """
    parser = _Parser(prog="eigengrad", formatter_class=_Formatter,
                     description="Gradients, critical points and Jacobi sets of functions on point "
                                 "clouds and meshes, by eigen-gradients (Luo, Safa, Wang, SGP 2009).")
    add_version(parser, "eigengrad")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    gradient = commands.add_parser(
        "gradient", formatter_class=_Formatter, help="gradient of a function at every point",
        description="Eigen-gradient of a function at every point. Writes a PLY with the vertex "
                    "properties eigengrad_gradient_x/y/z and eigengrad_magnitude (also as quality).")
    _add_input(gradient, "result PLY")
    _add_analysis_options(gradient, embed=True)
    _add_basis_options(gradient)

    critical = commands.add_parser(
        "critical", formatter_class=_Formatter, help="critical points of a function",
        description="Critical points (minima, saddles, maxima) of a function. Writes a PLY with "
                    "eigengrad_critical (0 regular, 1 minimum, 2 saddle, 3 maximum; also as "
                    "quality), eigengrad_magnitude and eigengrad_gradient_x/y/z.")
    _add_input(critical, "result PLY")
    _add_analysis_options(critical, embed=False)
    critical.add_argument("--rule", choices=("index", "magnitude"), default="index",
                          help="index: piecewise-linear index on tangent-plane Delaunay fans, "
                               "merged per neighbourhood (keeps the Euler characteristic); "
                               "magnitude: the paper's rule read literally")
    _add_basis_options(critical)

    jacobi = commands.add_parser(
        "jacobi", formatter_class=_Formatter, help="Jacobi set of two functions",
        description="Jacobi set of two functions f (--source) and g (--second-source): where their "
                    "gradients are parallel. Writes a PLY with eigengrad_jacobi (1 in the set; "
                    "also as quality) and eigengrad_kappa = <grad f x grad g, n>.")
    _add_input(jacobi, "result PLY")
    _add_analysis_options(jacobi, embed=False)
    jacobi.add_argument("--second-source", required=True, metavar="NAME",
                        help="the second function g, named like --source")
    _add_basis_options(jacobi)

    basis = commands.add_parser(
        "basis", formatter_class=_Formatter, help="decompose once, for reuse with --basis",
        description="Compute the spectral basis of a shape and write it to a cache file, to be "
                    "reused by gradient, critical and jacobi with --basis.")
    _add_input(basis, "basis cache to write (.npz)")
    _add_basis_options(basis)

    for name, (_, summary) in _DELEGATED.items():
        commands.add_parser(name, help=summary, add_help=False)
    return parser


# -- running ------------------------------------------------------------------------------

def _check_output(path: str, extension: str | None, option: str) -> None:
    """Fail before the long computation when an output cannot be written."""
    if extension is not None and os.path.splitext(path)[1].lower() != extension:
        raise UsageError(f"{option} must name a {extension} file, got {path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} is not writable")
    if os.path.isdir(path):
        raise ValueError(f"cannot write {path!r}: it is a folder")


class _Run:
    """Progress, stage timings and the summary line of one command."""

    def __init__(self, quiet: bool):

        self.quiet = quiet
        self.progress = Progress(None if quiet else tqdm_progress())
        self.started = time.perf_counter()
        _RUNS.append(self)

    def abandon(self) -> None:
        """After a failure: close the unfinished bar, so that it is not redrawn below the
        error line when the program exits."""
        if self.progress.stage is not None and self.progress.callback is not None:
            tqdm_module = sys.modules.get("tqdm")
            bars = list(getattr(getattr(tqdm_module, "tqdm", None), "_instances", ()) or ())
            for bar in bars:
                bar.close()
            if not bars:
                sys.stderr.write("\n")
        self.progress.stage = None

    def stage(self, name: str) -> None:
        self.progress.start(name, total=1)

    def done(self) -> None:
        self.progress.update(1)
        self.progress.close()

    def summary(self, text: str) -> None:
        self.progress.close()
        if self.quiet:
            return
        times = ", ".join(f"{stage} {seconds:.2f} s" for stage, seconds in self.progress.timings.items())
        total = time.perf_counter() - self.started
        print(f"{text}; {times}; total {total:.2f} s", flush=True)


def _read(run: _Run, path: str):

    run.stage("read")
    geometry = meshio.read_geometry(path)
    run.done()
    return geometry


def _prepare(geometry, args):
    """The distinct points and the triangles with area to compute on (see eigengrad.cleaning)."""

    mesh_operator = resolve_laplacian(args.laplacian, geometry.faces) == "mesh"
    prepared = prepare_input(geometry.points, geometry.faces, mesh_operator=mesh_operator,
                             clean=getattr(args, "clean", False))
    prepared.notes[:0] = geometry.notes
    return prepared


def check_sizes(args, n_points: int, n_eigs: int | None) -> None:
    """The checks that need no eigensolve, before it: eigenpairs, K1/K2 and k against the points.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of a command (``n_eigs``, and where the command has them
        ``n_function``, ``n_embed`` and ``k``).
    n_points : int
        Distinct points of the input.
    n_eigs : int or None
        Eigenpairs of a given (cached) basis, or None to check ``args.n_eigs``.

    Returns
    -------
    None

    Raises
    ------
    ValueError
        Naming the option that does not fit the points.

    Examples
    --------
    >>> args = build_parser().parse_args(["gradient", "scan.ply", "-o", "out.ply", "--n-eigs", "8"])
    >>> check_sizes(args, 300, None)
    >>> check_sizes(args, 8, None)
    Traceback (most recent call last):
        ...
    ValueError: n_eigs (--n-eigs) must be between 2 and 7 for 8 distinct points, got 8
    """

    if n_eigs is None:
        n_eigs = args.n_eigs
        if not 2 <= n_eigs < n_points:
            raise ValueError(f"n_eigs (--n-eigs) must be between 2 and {n_points - 1} for {n_points} "
                             f"distinct points, got {n_eigs}")
    if hasattr(args, "n_function"):
        try:
            check_counts(args.n_function, getattr(args, "n_embed", None), n_eigs)
        except ValueError as exc:
            text = str(exc).replace("n_embed", "n_embed (--n-embed)").replace("n_function", "n_function (--n-function)")
            raise ValueError(f"{text}; the basis has {n_eigs} eigenpairs (--n-eigs)") from None
    if getattr(args, "k", None) is not None and args.k >= n_points:
        raise ValueError(f"k={args.k} (--k) neighbours need more than {args.k} points, got {n_points}")


def _input_summary(prepared, n_eigs: int, kind: str, surface: bool = True) -> str:
    """The input part of every summary: points as read (with their multiplicities), what was
    merged or dropped, the basis, and a mesh's own V - E + F."""

    n = prepared.output_points.shape[0]
    text = f"{n} points"
    if prepared.points.shape[0] != n:
        text += f" ({prepared.points.shape[0]} distinct)"
    if prepared.faces is not None and surface:
        text += f", mesh V - E + F = {euler_characteristic(prepared.points, prepared.faces)}"
    text += f", {n_eigs} eigenpairs ({operator_name(kind)})"
    return text + "".join(f"; {note}" for note in prepared.notes)


def operator_name(kind: str) -> str:
    """How summaries name a basis' operator.

    Parameters
    ----------
    kind : str
        ``"mesh"`` or ``"points"`` (any other name is returned as it is).

    Returns
    -------
    str

    Examples
    --------
    >>> operator_name("mesh"), operator_name("points")
    ('mesh-Laplace', 'Voronoi-Laplace')
    """
    return {"mesh": "mesh-Laplace", "points": "Voronoi-Laplace"}.get(kind, kind)


def _check_cache(basis, prepared, args, cache: str) -> None:
    """Raise unless the cached basis was built on this input with the options given."""
    rebuild = f"rebuild it with: eigengrad basis {args.input} -o {cache}"
    n_points = prepared.points.shape[0]
    if basis.n_points != n_points or not np.array_equal(basis.points, prepared.points):
        raise ValueError(f"basis cache {cache!r} does not belong to {args.input!r}: it was built on "
                         f"{basis.n_points} points (fingerprint {basis.fingerprint()}), the input has "
                         f"{n_points} distinct points with other positions; {rebuild}")
    if basis.kind == "mesh" and prepared.faces is not None and not np.array_equal(basis.faces, prepared.faces):
        raise ValueError(f"basis cache {cache!r} was built on other triangles than {args.input!r}; {rebuild}")
    explicit = getattr(args, "explicit", None) or set()
    if "n_eigs" in explicit and args.n_eigs != basis.n_eigs:
        raise ValueError(f"basis cache {cache!r} holds {basis.n_eigs} eigenpairs, --n-eigs asks for "
                         f"{args.n_eigs}; drop --n-eigs or {rebuild} --n-eigs {args.n_eigs}")
    if "laplacian" in explicit and args.laplacian != "auto" and args.laplacian != basis.kind:
        raise ValueError(f"basis cache {cache!r} holds a {operator_name(basis.kind)} basis, --laplacian "
                         f"asks for {args.laplacian}; {rebuild} --laplacian {args.laplacian}")
    if "h" in explicit and not _same_kernel_width(basis.h, args.h):
        raise ValueError(f"basis cache {cache!r} was built with another kernel width than --h {args.h}; "
                         f"{rebuild} --h {args.h}")


def _same_kernel_width(cached, asked: float) -> bool:
    return np.ndim(cached) == 0 and bool(np.isclose(float(cached), asked, rtol=1e-9, atol=0.0))


def _basis(run: _Run, prepared, args):

    cache = getattr(args, "basis", None)
    n_points = prepared.points.shape[0]
    if cache is not None and os.path.exists(cache):
        run.stage("load basis")
        basis = SpectralBasis.load(cache)
        run.done()
        _check_cache(basis, prepared, args, cache)
        check_sizes(args, n_points, basis.n_eigs)
        return basis
    check_sizes(args, n_points, None)
    basis = build_basis(prepared.points, prepared.faces, n_eigs=args.n_eigs,
                        laplacian=args.laplacian, h=args.h, progress=run.progress)
    run.progress.close()
    if cache is not None:
        run.stage("save basis")
        basis.save(cache)
        run.done()
    return basis


def _write_results(run: _Run, args, prepared, properties: dict, quality: str, picture: dict) -> None:
    """Write the PLY and the optional PNG; neither is left behind when one of them fails.
    ``properties`` are on the distinct points; every output row gets its point's values."""

    run.stage("write")
    rows = prepared.rows
    properties = {name: np.asarray(values)[rows] for name, values in properties.items()}
    for key in ("values", "gradient"):
        if picture.get(key) is not None:
            picture[key] = np.asarray(picture[key])[rows]
    with atomic_output(args.output) as ply_tmp:
        meshio.write_ply(ply_tmp, prepared.output_points, prepared.output_faces, properties, quality=quality)
        if args.png:
            figures.render_result(args.png, prepared.output_points, faces=prepared.output_faces,
                                  title=os.path.basename(args.input), view=args.view,
                                  up=figures.default_up(args.input, args.up), **picture)
    run.done()


def _prepare_outputs(args) -> None:
    _check_output(args.output, ".ply", "-o/--output")
    if getattr(args, "png", None):
        _check_output(args.png, ".png", "--png")
        figures.view_angles(args.view)  # a bad --view fails before the computation
    if getattr(args, "basis", None) and not os.path.exists(args.basis):
        _check_output(args.basis, ".npz", "--basis")


def _gradient_properties(gradient: np.ndarray, magnitude: np.ndarray) -> dict:

    properties = {name: gradient[:, axis] for axis, name in enumerate(schema.GRADIENT_PROPERTIES)}
    properties[schema.MAGNITUDE] = magnitude
    return properties


def _start(args, *sources: str):
    """Check the outputs, read the input, its source functions (on the distinct points) and
    its basis."""

    _prepare_outputs(args)
    run = _Run(args.quiet)
    geometry = _read(run, args.input)
    prepared = _prepare(geometry, args)
    functions = [source_function(geometry, name)[prepared.source_rows] for name in sources]
    return run, prepared, functions, _basis(run, prepared, args)


def _cmd_gradient(args) -> int:
    run, prepared, (f,), basis = _start(args, args.source)
    run.stage("gradient")
    gradient, scale = gradient_and_scale(basis, f, n_function=args.n_function, n_embed=args.n_embed, t=args.t,
                                         k=args.k, method=args.method)
    magnitude = np.linalg.norm(gradient, axis=1)
    run.done()
    _write_results(run, args, prepared, _gradient_properties(gradient, magnitude), schema.MAGNITUDE,
                   dict(values=magnitude, gradient=gradient))
    run.summary(f"gradient of {args.source}: {_input_summary(prepared, basis.n_eigs, basis.kind, False)}; "
                f"|grad| {magnitude.min():.3g}..{magnitude.max():.3g}; "
                f"{scale_summary(basis, scale, args.n_function)} -> {args.output}")
    return EXIT_OK


def _cmd_critical(args) -> int:
    run, prepared, (f,), basis = _start(args, args.source)
    run.stage("critical")
    found = critical_points(basis, f, n_function=args.n_function, k=args.k, rule=args.rule)
    gradient = eigen_gradient(basis, f, n_function=args.n_function, k=args.k)
    run.done()
    properties = _gradient_properties(gradient, found.magnitude)
    properties[schema.CRITICAL] = found.labels.astype(np.float64)
    _write_results(run, args, prepared, properties, schema.CRITICAL,
                   dict(values=found.magnitude, gradient=gradient, critical=found))
    run.summary(f"critical points of {args.source}: {critical_summary(found.codes, found.multiplicity)}; "
                f"{_input_summary(prepared, basis.n_eigs, basis.kind)}; "
                f"{scale_summary(basis, found.scale, args.n_function)} -> {args.output}")
    return EXIT_OK


def _cmd_jacobi(args) -> int:
    run, prepared, (f, g), basis = _start(args, args.source, args.second_source)
    run.stage("jacobi")
    found = jacobi_set(basis, f, g, n_function=args.n_function, k=args.k)
    run.done()
    properties = {schema.JACOBI: found.mask.astype(np.float64), schema.KAPPA: found.kappa}
    _write_results(run, args, prepared, properties, schema.JACOBI,
                   dict(values=found.kappa, value_label="kappa = <grad f x grad g, n>", signed=True,
                        jacobi=found.positions))
    run.summary(f"Jacobi set of {args.source} and {args.second_source}: {len(found)} points in "
                f"{len(found.polylines)} polylines; {_input_summary(prepared, basis.n_eigs, basis.kind, False)}; "
                f"{scale_summary(basis, found.scale, args.n_function)} -> {args.output}")
    return EXIT_OK


def _cmd_basis(args) -> int:
    _check_output(args.output, ".npz", "-o/--output")
    run = _Run(args.quiet)
    geometry = _read(run, args.input)
    prepared = _prepare(geometry, args)
    check_sizes(args, prepared.points.shape[0], None)
    basis = build_basis(prepared.points, prepared.faces, n_eigs=args.n_eigs, laplacian=args.laplacian,
                        h=args.h, progress=run.progress)
    run.progress.close()
    run.stage("save basis")
    basis.save(args.output)
    run.done()
    run.summary(f"basis: {_input_summary(prepared, basis.n_eigs, basis.kind)}, "
                f"eigenvalues {basis.eigenvalues[1]:.4g}..{basis.eigenvalues[-1]:.4g} -> {args.output}")
    return EXIT_OK


#: The analysis commands, by name: each takes the parsed arguments and returns the exit status.
COMMANDS = {"gradient": _cmd_gradient, "critical": _cmd_critical, "jacobi": _cmd_jacobi,
             "basis": _cmd_basis}


def _delegate(name: str, argv: list[str]) -> int:
    import importlib

    module_name = _DELEGATED[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        raise ValueError(f"'eigengrad {name}' is not available in this installation "
                         f"({module_name} is missing)") from None
    status = module.main(argv)
    return EXIT_OK if status is None else int(status)


def _fail(message: str, status: int) -> int:
    while _RUNS:
        _RUNS.pop().abandon()
    print(f"eigengrad: error: {message}", file=sys.stderr, flush=True)
    return status


def main(argv=None) -> int:
    """Run the command line; returns the exit status (0 ok, 1 error, 2 usage).

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``eigengrad``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        :data:`EXIT_OK` (0), :data:`EXIT_ERROR` (1, one line on stderr), :data:`EXIT_USAGE`
        (2) or 130 when interrupted.

    Examples
    --------
    >>> import os, tempfile
    >>> import numpy as np
    >>> from eigengrad import shapes
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     scan = os.path.join(folder, "sphere.xyz")
    ...     np.savetxt(scan, shapes.sample_sphere(300, "uniform", seed=0))
    ...     out = os.path.join(folder, "grad.ply")
    ...     status = main(["gradient", scan, "-o", out, "--n-eigs", "8", "--quiet"])
    ...     written = os.path.exists(out)
    >>> status == EXIT_OK, written
    (True, True)
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    _RUNS.clear()
    try:
        if argv and argv[0] in _DELEGATED:
            return _delegate(argv[0], argv[1:])
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        return COMMANDS[args.command](args)
    except SystemExit as exc:  # --help and --version
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    except UsageError as exc:
        message = str(exc)
        print(message if message.startswith("eigengrad") else f"eigengrad: {message}",
              file=sys.stderr, flush=True)
        return EXIT_USAGE
    except ValueError as exc:
        return _fail(" ".join(str(exc).split()), EXIT_ERROR)
    except ImportError as exc:
        return _fail(f"a library is missing: {exc}", EXIT_ERROR)
    except MemoryError:
        return _fail("out of memory; try fewer points or a smaller --n-eigs", EXIT_ERROR)
    except OSError as exc:
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        return _fail(f"{exc.strerror or exc}{where}", EXIT_ERROR)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except Exception as exc:  # a bug: still one line, with the traceback on request
        if os.environ.get("EIGENGRAD_TRACEBACK"):
            raise
        return _fail(f"internal error {type(exc).__name__}: {exc} "
                     "(set EIGENGRAD_TRACEBACK=1 to see where)", EXIT_ERROR)


if __name__ == "__main__":
    sys.exit(main())
