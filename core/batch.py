"""``eigengrad batch``: one command over a collection of files, on Dask.

::

    eigengrad batch critical scans/ --out-dir results --source z --n-eigs 50
    eigengrad batch gradient "scans/**/*.ply" --png
    eigengrad batch jacobi files.txt --source x --second-source y --scheduler tcp://head:8786

Each file goes through the same code as ``eigengrad gradient`` / ``critical`` / ``jacobi`` with
the options that follow (parsed by that command's own parser, so they mean the same thing), and
its result ``NAME.COMMAND.ply`` (and ``NAME.COMMAND.png`` with ``--png``) is written next to the
input or into ``--out-dir``. A file whose result exists is skipped, so an interrupted batch
resumes where it stopped; a file that fails is reported with its error and the others go on.
A summary table (file, points, seconds, counts, error) is written as CSV.

The files are spread over a Dask cluster: a local one by default (one single-threaded worker
process per core, each with one BLAS thread, since the eigensolve is the long step and threads
would compete for the same cores), or an existing cluster given by its scheduler address (the
inputs and outputs must then be on a file system the workers share).
"""

from __future__ import annotations

import argparse
import csv
import glob
import io
import logging
import os
import sys
import time
import traceback
from dataclasses import dataclass

import numpy as np

from . import cli, schema
from .figures import view_angles
from .fileio import atomic_output
from .meshio import READ_FORMATS, read_geometry, source_function
from .pipeline import kind_counts
from .solvers.threads import available_cores

__all__ = ["COMMANDS", "collect_inputs", "plan_jobs", "process_file", "run_batch", "write_summary",
           "SUMMARY_FIELDS", "main"]

#: The commands a batch can run.
COMMANDS = ("gradient", "critical", "jacobi")
#: Columns of the summary CSV.
SUMMARY_FIELDS = ("file", "status", "points", "seconds", "minima", "saddles", "maxima",
                  "jacobi_points", "output", "error")
_LIST_SUFFIXES = (".txt", ".lst", ".list")
_GLOB_CHARACTERS = set("*?[")
# Options that name one file; a batch names its outputs itself.
_PER_FILE_OPTIONS = ("-o", "--output", "--basis", "--png")


def _import_dask():
    try:
        import distributed
    except ImportError:
        raise ImportError("eigengrad batch runs on Dask: pip install 'eigengrad[batch]' "
                          "(dask and distributed)") from None
    return distributed


# -- which files ---------------------------------------------------------------------------

def _is_result(path: str) -> bool:
    """A result this module wrote (``NAME.COMMAND.ply`` / ``.png``): never taken as an input."""
    stem, ext = os.path.splitext(os.path.basename(path))
    return ext.lower() in (".ply", ".png") and os.path.splitext(stem)[1].lstrip(".") in COMMANDS


def _readable(path: str) -> bool:
    return os.path.splitext(path)[1].lower().lstrip(".") in READ_FORMATS and not _is_result(path)


def _read_list(path: str) -> list[str]:
    folder = os.path.dirname(os.path.abspath(path))
    with open(path, encoding="utf-8") as fh:
        lines = [line.strip() for line in fh]
    return [line if os.path.isabs(line) else os.path.join(folder, line)
            for line in lines if line and not line.startswith("#")]


def collect_inputs(sources) -> list[str]:
    """The input files named by folders, glob patterns, list files or files.

    Parameters
    ----------
    sources : str or sequence of str
        A folder gives its readable files (not its sub-folders); a pattern with ``*``, ``?``
        or ``[`` is expanded (``**`` recurses); a ``.txt``/``.lst`` file lists one path a line
        (relative to the list's folder; ``#`` starts a comment); any other path is an input
        file. Results of earlier batches (``NAME.COMMAND.ply``) are left out of folders and
        patterns.

    Returns
    -------
    list of str
        Absolute paths, in the order given (sorted within a folder or pattern), each once.

    Raises
    ------
    ValueError
        When a source is none of these, a pattern matches no readable file, or nothing is
        found at all.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     for name in ("b.xyz", "a.ply", "a.critical.ply", "notes.md"):
    ...         open(os.path.join(folder, name), "w").close()
    ...     with open(os.path.join(folder, "more.txt"), "w") as f:
    ...         _ = f.write("# the same scan again\\nb.xyz\\n")
    ...     found = collect_inputs([folder, os.path.join(folder, "more.txt")])
    >>> [os.path.basename(path) for path in found]
    ['a.ply', 'b.xyz']
    """
    if isinstance(sources, (str, os.PathLike)):
        sources = [sources]
    found: list[str] = []
    for source in sources:
        source = os.fspath(source)
        if os.path.isdir(source):
            found += sorted(os.path.join(source, name) for name in os.listdir(source)
                            if os.path.isfile(os.path.join(source, name)) and _readable(name))
        elif _GLOB_CHARACTERS & set(source):
            matches = sorted(p for p in glob.glob(source, recursive=True) if os.path.isfile(p) and _readable(p))
            if not matches:
                raise ValueError(f"no readable files match {source!r} "
                                 f"(formats: {', '.join(READ_FORMATS)})")
            found += matches
        elif os.path.splitext(source)[1].lower() in _LIST_SUFFIXES and os.path.isfile(source):
            found += _read_list(source)
        elif os.path.exists(source):
            found.append(source)
        else:
            raise ValueError(f"input {source!r} is neither a file, a folder, a list file nor a "
                             f"pattern that matches files")
    unique, seen = [], set()
    for path in found:
        real = os.path.realpath(path)
        if real not in seen:
            seen.add(real)
            unique.append(os.path.abspath(path))
    if not unique:
        raise ValueError(f"no input files found in {list(sources)!r} (formats: {', '.join(READ_FORMATS)})")
    return unique


@dataclass(frozen=True)
class Job:
    """One file of a batch: the command line it runs and where its results go.

    Attributes
    ----------
    command : str
        One of :data:`COMMANDS`.
    input : str
        The input file.
    output : str
        The result ``NAME.COMMAND.ply``.
    picture : str or None
        The picture ``NAME.COMMAND.png``, or None.
    options : tuple of str
        The command's own options.
    """

    command: str
    input: str
    output: str
    picture: str | None
    options: tuple[str, ...]

    def argv(self) -> list[str]:
        """The arguments of ``eigengrad`` that run this job (quietly)."""
        argv = [self.command, self.input, "-o", self.output, *self.options, "--quiet"]
        return argv + (["--png", self.picture] if self.picture else [])


def plan_jobs(command: str, inputs, options=(), out_dir=None, png: bool = False) -> list[Job]:
    """The jobs of a batch: ``NAME.COMMAND.ply`` (and ``.png``) beside each input or in
    ``out_dir``.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS`.
    inputs : sequence of str
        The input files (see :func:`collect_inputs`).
    options : sequence of str, optional
        The command's own options, passed to every job.
    out_dir : str or os.PathLike, optional
        Folder for the results; default beside each input.
    png : bool, optional
        Also write a picture per file.

    Returns
    -------
    list of Job
        One per input, in order.

    Raises
    ------
    ValueError
        For an unknown command, an ``out_dir`` that is a file, or two inputs that would
        write the same result.

    Examples
    --------
    >>> import os
    >>> jobs = plan_jobs("critical", ["/scans/bunny.ply", "/scans/cow.obj"], ["--source", "z"],
    ...                  png=True)
    >>> os.path.basename(jobs[1].output), os.path.basename(jobs[1].picture)
    ('cow.critical.ply', 'cow.critical.png')
    >>> jobs[0].argv()[:4], "--quiet" in jobs[0].argv()
    (['critical', '/scans/bunny.ply', '-o', '/scans/bunny.critical.ply'], True)
    >>> plan_jobs("gradient", ["/a/scan.ply", "/b/scan.xyz"], out_dir="/results")
    Traceback (most recent call last):
        ...
    ValueError: '/a/scan.ply' and '/b/scan.xyz' would both write '/results/scan.gradient.ply'; ...
    """
    if command not in COMMANDS:
        raise ValueError(f"batch runs one of {COMMANDS}, got {command!r}")
    if out_dir is not None:
        out_dir = os.path.abspath(os.fspath(out_dir))
        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise ValueError(f"--out-dir {out_dir!r} exists and is not a folder")
    jobs, owners = [], {}
    for path in inputs:
        folder = out_dir or os.path.dirname(path)
        stem = os.path.splitext(os.path.basename(path))[0]
        output = os.path.join(folder, f"{stem}.{command}.ply")
        if output in owners:
            raise ValueError(f"{owners[output]!r} and {path!r} would both write {output!r}; "
                             f"run them into different --out-dir folders")
        owners[output] = path
        picture = os.path.join(folder, f"{stem}.{command}.png") if png else None
        jobs.append(Job(command, path, output, picture, tuple(options)))
    return jobs


def _check_options(command: str, options) -> None:
    """Parse the per-file options once, so that a mistake is one usage error, not one per file."""
    for option in options:
        name = option.split("=", 1)[0]
        if name in _PER_FILE_OPTIONS:
            raise cli.UsageError(f"eigengrad batch: {name} names one file's output; a batch writes "
                                 f"NAME.{command}.ply (use --out-dir, and --png for pictures)")
    parsed = cli.build_parser().parse_args([command, "input.ply", "-o", "output.ply", *options])
    if getattr(parsed, "view", None) is not None:

        view_angles(parsed.view)


# -- one file ------------------------------------------------------------------------------

def _counts(command: str, output: str) -> dict:
    """Points and counts of a written result, read back from its PLY."""
    geometry = read_geometry(output)
    row = {"points": geometry.n_points}
    if command == "critical":
        labels = np.rint(source_function(geometry, schema.CRITICAL)).astype(int)
        counts = kind_counts(labels[labels > 0])["counts"]
        for kind in schema.CRITICAL_KINDS:
            row[kind.plural] = counts[kind]
    elif command == "jacobi":
        row["jacobi_points"] = int(np.count_nonzero(source_function(geometry, schema.JACOBI) > 0.5))
    return row


def process_file(job: Job) -> dict:
    """Run one job through the command's own code (``eigengrad COMMAND ...``) and return its
    summary row; an error is returned in the row, never raised, so the batch goes on.

    Parameters
    ----------
    job : Job
        What to run (see :func:`plan_jobs`).

    Returns
    -------
    dict
        The summary row, keyed by names of :data:`SUMMARY_FIELDS`; ``status`` is ``"done"``
        or ``"failed"`` (then ``error`` says why), ``seconds`` the wall-clock time.

    Examples
    --------
    >>> import os, tempfile
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     job = plan_jobs("gradient", [os.path.join(folder, "missing.ply")])[0]
    ...     row = process_file(job)
    >>> row["status"], "missing.ply" in row["error"]
    ('failed', True)
    """
    row = {"file": job.input, "output": job.output, "status": "done", "error": ""}
    started = time.perf_counter()
    try:
        args = cli.build_parser().parse_args(job.argv())
        cli.COMMANDS[job.command](args)
        row.update(_counts(job.command, job.output))
    except Exception as exc:  # the row carries any failure; the batch goes on
        message = " ".join(str(exc).split()) or type(exc).__name__
        if not isinstance(exc, (ValueError, OSError, cli.UsageError)):
            message = f"{type(exc).__name__}: {message}"
        row.update(status="failed", error=message)
        if os.environ.get("EIGENGRAD_TRACEBACK"):
            row["error"] += "\n" + traceback.format_exc()
    finally:
        del cli._RUNS[:]  # the command's progress records; nothing to tidy in a batch
    row["seconds"] = round(time.perf_counter() - started, 3)
    return row


def _skipped_row(job: Job) -> dict:
    row = {"file": job.input, "output": job.output, "status": "skipped", "error": "", "seconds": 0.0}
    try:
        row.update(_counts(job.command, job.output))
    except Exception as exc:  # noqa: BLE001 - an unreadable old result is reported, not fatal
        row.update(status="failed", error=f"existing result {job.output!r} is unreadable ({exc}); "
                                          f"delete it or run with --force")
    return row


# -- the batch -----------------------------------------------------------------------------

def default_workers() -> int:
    """Worker processes of the local cluster: one per core available to this process.

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> default_workers() >= 1
    True
    """
    return available_cores()


def _client(distributed, scheduler, n_workers, threads_per_worker):
    if scheduler:
        return distributed.Client(scheduler, timeout="30s"), None
    cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker,
                                       processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                       silence_logs=logging.ERROR)
    return distributed.Client(cluster), cluster


def run_batch(command: str, sources, options=(), out_dir=None, scheduler: str | None = None,
              n_workers: int | None = None, threads_per_worker: int = 1, png: bool = False,
              force: bool = False, progress: bool = True) -> list[dict]:
    """Run ``eigengrad COMMAND`` on every input file, on a Dask cluster.

    Parameters
    ----------
    command : str
        ``"gradient"``, ``"critical"`` or ``"jacobi"``.
    sources : str or sequence of str
        Folders, patterns, list files or files (see :func:`collect_inputs`).
    options : sequence of str, optional
        The command's own options, e.g. ``["--source", "z", "--n-eigs", "50"]``.
    out_dir : str or os.PathLike, optional
        Folder for the results (made if missing); default beside each input.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); default a local cluster
        of ``n_workers`` processes.
    n_workers : int, optional
        Worker processes of the local cluster (default one per core, see
        :func:`default_workers`).
    threads_per_worker : int, optional
        Threads of each local worker.
    png : bool, optional
        Also write ``NAME.COMMAND.png``.
    force : bool, optional
        Recompute files whose result exists (default: skip them).
    progress : bool, optional
        A bar over files on stderr (tqdm).

    Returns
    -------
    list of dict
        One per input in order, keyed by :data:`SUMMARY_FIELDS`; ``status`` is ``"done"``,
        ``"skipped"`` or ``"failed"`` (with ``error``).

    Raises
    ------
    ValueError
        For bad inputs or options, before anything runs.
    ImportError
        When Dask (``distributed``) is not installed.

    Examples
    --------
    Not run here (a doctest starts no Dask cluster); the batch tests run batches.

    >>> rows = run_batch("critical", "scans/", ["--source", "z"], out_dir="results")  # doctest: +SKIP
    >>> [row["file"] for row in rows if row["status"] == "failed"]                    # doctest: +SKIP
    []
    """
    options = [str(o) for o in options]
    _check_options(command, options)
    jobs = plan_jobs(command, collect_inputs(sources), options, out_dir, png)
    if n_workers is not None and (isinstance(n_workers, bool) or int(n_workers) < 1):
        raise ValueError(f"n_workers must be a positive whole number, got {n_workers!r}")
    if isinstance(threads_per_worker, bool) or int(threads_per_worker) < 1:
        raise ValueError(f"threads_per_worker must be a positive whole number, got {threads_per_worker!r}")
    distributed = _import_dask()
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
    rows: dict[int, dict] = {}
    todo = []
    for i, job in enumerate(jobs):
        if not force and os.path.exists(job.output) and (job.picture is None or os.path.exists(job.picture)):
            rows[i] = _skipped_row(job)
        else:
            todo.append(i)
    bar = _file_bar(len(jobs), len(rows), progress)
    try:
        if todo:
            workers = min(n_workers or default_workers(), len(todo))
            client, cluster = _client(distributed, scheduler, workers, int(threads_per_worker))
            try:
                futures = {client.submit(process_file, jobs[i], pure=False,
                                         key=f"eigengrad-{command}-{i}-{os.path.basename(jobs[i].input)}"): i
                           for i in todo}
                for future in distributed.as_completed(futures):
                    i = futures[future]
                    try:
                        rows[i] = future.result()
                    except Exception as exc:  # a worker lost, or a task that could not run
                        rows[i] = {"file": jobs[i].input, "output": jobs[i].output, "status": "failed",
                                   "error": f"{type(exc).__name__}: {exc}"}
                    if bar is not None:
                        bar.update(1)
                        failed = sum(r["status"] == "failed" for r in rows.values())
                        bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=True)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        if bar is not None:
            bar.close()
    return [rows[i] for i in range(len(jobs))]


def _file_bar(total: int, already: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # the bar is optional
        return None
    return tqdm(total=total, initial=already, desc="files", unit="file", file=sys.stderr,
                bar_format="{desc} {n_fmt}/{total_fmt} {percentage:3.0f}%|{bar:20}| "
                           "{elapsed}<{remaining} {postfix}")


def write_summary(path, rows) -> None:
    """Write the summary rows as CSV (columns :data:`SUMMARY_FIELDS`), atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination ``.csv``; its folder must exist.
    rows : iterable of dict
        Rows as :func:`run_batch` returns them; missing fields are left empty, others ignored.

    Returns
    -------
    None

    Examples
    --------
    >>> import os, tempfile
    >>> rows = [{"file": "a.ply", "status": "done", "points": 300, "seconds": 0.5},
    ...         {"file": "b.ply", "status": "failed", "error": "no such file"}]
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = os.path.join(folder, "summary.csv")
    ...     write_summary(path, rows)
    ...     lines = open(path).read().splitlines()
    >>> lines[0].split(",")[:4], len(lines)
    (['file', 'status', 'points', 'seconds'], 3)
    >>> lines[2]
    'b.ply,failed,,,,,,,,no such file'
    """
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=SUMMARY_FIELDS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({name: row.get(name, "") for name in SUMMARY_FIELDS})
    with atomic_output(os.fspath(path)) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(buffer.getvalue())


# -- the command ---------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``eigengrad batch`` (the command's own options pass through).

    Returns
    -------
    argparse.ArgumentParser

    Examples
    --------
    >>> args, rest = build_parser().parse_known_args(["critical", "scans/", "--source", "z"])
    >>> args.command, args.inputs, rest
    ('critical', ['scans/'], ['--source', 'z'])
    """
    parser = cli._Parser(
        prog="eigengrad batch", formatter_class=cli._Formatter, allow_abbrev=False,
        description="Run gradient, critical or jacobi on many files, on a Dask cluster. Options "
                    "not listed here go to the command (e.g. --source z --n-eigs 50).",
        epilog="Results: NAME.COMMAND.ply (and .png) beside each input or in --out-dir; files whose "
               "result exists are skipped.")
    parser.add_argument("command", choices=COMMANDS, help="the command to run on each file")
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="folders, glob patterns (quoted), list files (.txt, one path a line) or files")
    parser.add_argument("--out-dir", default=None, metavar="FOLDER",
                        help="folder for the results (default: beside each input)")
    parser.add_argument("--summary", default=None, metavar="CSV",
                        help="summary table (default: eigengrad-batch-COMMAND.csv in --out-dir, or "
                             "beside the first input)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="address of an existing Dask scheduler, e.g. tcp://host:8786 "
                             "(default: a local cluster)")
    parser.add_argument("--workers", type=cli._count, default=None, metavar="N",
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--threads-per-worker", type=cli._count, default=1, metavar="T",
                        help="threads of each local worker")
    parser.add_argument("--png", action="store_true", help="also write NAME.COMMAND.png")
    parser.add_argument("--force", action="store_true", help="recompute files whose result exists")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary line")
    return parser


def main(argv=None) -> int:
    """``eigengrad batch``: run the batch, write its summary CSV and print one line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``eigengrad batch``; default ``sys.argv[1:]``.

    Returns
    -------
    int
        ``EXIT_OK`` (0) when every file is done or skipped, ``EXIT_ERROR`` (1) when one failed.

    Examples
    --------
    Not run here (a doctest starts no Dask cluster); the batch tests run it.

    >>> main(["critical", "scans/", "--out-dir", "results", "--source", "z"])  # doctest: +SKIP
    0
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args, options = parser.parse_known_args(argv)
    if args.summary is not None:
        cli._check_output(args.summary, ".csv", "--summary")
    started = time.perf_counter()
    rows = run_batch(args.command, args.inputs, options, out_dir=args.out_dir, scheduler=args.scheduler,
                     n_workers=args.workers, threads_per_worker=args.threads_per_worker, png=args.png,
                     force=args.force, progress=not args.quiet)
    summary = args.summary or os.path.join(args.out_dir or os.path.dirname(rows[0]["file"]),
                                           f"eigengrad-batch-{args.command}.csv")
    write_summary(summary, rows)
    failed = [row for row in rows if row["status"] == "failed"]
    if not args.quiet:
        counts = {s: sum(row["status"] == s for row in rows) for s in ("done", "skipped", "failed")}
        print(f"batch {args.command}: {len(rows)} files, {counts['done']} done, {counts['skipped']} "
              f"skipped, {counts['failed']} failed; summary -> {summary}; "
              f"total {time.perf_counter() - started:.2f} s", flush=True)
    for row in failed:
        print(f"eigengrad batch: {os.path.basename(row['file'])}: {row['error']}", file=sys.stderr, flush=True)
    return cli.EXIT_ERROR if failed else cli.EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
