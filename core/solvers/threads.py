"""How many threads eigengrad uses, so that it never runs more threads than cores.

eigengrad runs two kinds of threads: its own workers (row blocks of the Gaussian operator in
:mod:`eigengrad.solvers.multilevel`, and the k-d tree queries), and the threads of the BLAS
and OpenMP libraries under numpy and scipy. Its own workers use every core; while it builds a
basis (called from the main thread), BLAS runs on one thread, so that workers x BLAS threads
<= cores. BLAS parallelism pays
only on large dense products, and most of a basis' work is Lanczos' matrix-vector steps, small
projected eigenproblems and sparse products, where a multi-threaded BLAS mostly waits on its
own threads (measured in benchmarks/RESULTS.md, "Threads").

A user's own ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` or ``MKL_NUM_THREADS`` is respected:
where any of them is set, eigengrad leaves the BLAS and OpenMP threads as the user set them, and
``OMP_NUM_THREADS`` also bounds eigengrad's own workers.
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading

from threadpoolctl import threadpool_limits

__all__ = ["USER_VARIABLES", "THREAD_CONTROL", "available_cores", "user_thread_settings", "worker_count",
           "limited_blas", "with_limited_blas"]

#: The environment variables through which a user sets the threads of BLAS and OpenMP.
USER_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: False leaves every library's threads at its own default (for benchmarks that compare).
THREAD_CONTROL = True


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform has one).

    Returns
    -------
    int
        At least 1.

    Examples
    --------
    >>> available_cores() >= 1
    True
    """
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def user_thread_settings() -> dict[str, str]:
    """The thread variables of :data:`USER_VARIABLES` that are set (non-empty) in the environment.

    Returns
    -------
    dict of str to str
        Variable name to its value.

    Examples
    --------
    >>> import os
    >>> "OPENBLAS_NUM_THREADS" in user_thread_settings() or "OPENBLAS_NUM_THREADS" not in os.environ
    True
    """
    return {name: os.environ[name] for name in USER_VARIABLES if os.environ.get(name, "").strip()}


def worker_count() -> int:
    """How many worker threads eigengrad's own thread pools use.

    Every available core, or fewer where the user's ``OMP_NUM_THREADS`` says so.

    Returns
    -------
    int
        Between 1 and :func:`available_cores`.

    Examples
    --------
    >>> 1 <= worker_count() <= available_cores()
    True
    """
    cores = available_cores()
    try:
        asked = int(os.environ.get("OMP_NUM_THREADS", ""))
    except ValueError:
        return cores
    return max(1, min(cores, asked))


def limited_blas():
    """A context in which BLAS and OpenMP run on one thread, unless the user set their threads.

    Only the main thread sets the limits: they are process-wide, and OpenBLAS does not reliably
    take a change of its threads from a worker thread while others use it, so bases built in
    threads of the caller's own leave BLAS as the caller set it (the caller chose that
    concurrency; eigengrad's batch command runs single-threaded worker processes instead).

    Returns
    -------
    context manager
        ``threadpoolctl.threadpool_limits(1)``, or one that changes nothing where any of
        :data:`USER_VARIABLES` is set, :data:`THREAD_CONTROL` is False, or the caller is not
        the main thread.

    Examples
    --------
    >>> import numpy as np
    >>> with limited_blas():
    ...     x = np.ones((50, 50)) @ np.ones((50, 50))
    >>> float(x[0, 0])
    50.0
    """
    if (not THREAD_CONTROL or user_thread_settings()
            or threading.current_thread() is not threading.main_thread()):
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def with_limited_blas(function):
    """Decorator: run ``function`` inside :func:`limited_blas`.

    Parameters
    ----------
    function : callable
        The function to wrap.

    Returns
    -------
    callable
        ``function`` wrapped, with its name and docstring.

    Examples
    --------
    >>> @with_limited_blas
    ... def f():
    ...     return 1
    >>> f()
    1
    """
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        with limited_blas():
            return function(*args, **kwargs)

    return wrapper
