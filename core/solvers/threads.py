"""How many threads eigengrad uses, so that it never runs more threads than cores.

eigengrad runs two kinds of threads: its own workers (row blocks of the Gaussian operator in
:mod:`eigengrad.solvers.multilevel`, the k-d tree queries, the row blocks of the gradient's
local fits and of the adaptive scale's sparse averages, :class:`RowBlockMatrix`), and the threads of the BLAS
and OpenMP libraries under numpy and scipy. Its own workers use every core; while it builds a
basis (called from the main thread), BLAS runs on one thread, so that workers x BLAS threads
<= cores. BLAS parallelism pays only on large dense products: most of a basis' work on small
and mid clouds is Lanczos' matrix-vector steps, small projected eigenproblems and sparse
products, where a multi-threaded BLAS mostly waits on its own threads. The dense steps on tall
blocks (Lanczos' orthogonalisation for many eigenpairs, the Rayleigh-Ritz products), run while
no worker of eigengrad's own is running, get one BLAS thread per core instead
(:func:`blas_for_blocks`; measured in benchmarks/RESULTS.md, "Threads").

A user's own ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` or ``MKL_NUM_THREADS`` is respected:
where any of them is set, eigengrad leaves the BLAS and OpenMP threads as the user set them, and
``OMP_NUM_THREADS`` also bounds eigengrad's own workers.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp
from threadpoolctl import threadpool_limits

__all__ = ["USER_VARIABLES", "THREAD_CONTROL", "BLOCK_BLAS_ELEMENTS", "available_cores", "user_thread_settings",
           "worker_count", "limited_blas", "with_limited_blas", "blas_for_blocks", "over_row_blocks", "RowBlockMatrix"]

#: The environment variables through which a user sets the threads of BLAS and OpenMP.
USER_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: False leaves every library's threads at its own default (for benchmarks that compare).
THREAD_CONTROL = True
#: Dense blocks of at least this many entries (rows x columns) get one BLAS thread per core.
BLOCK_BLAS_ELEMENTS = 1_000_000
#: Products of a :class:`RowBlockMatrix` with fewer multiply-adds (non-zeros x columns) stay on
#: the calling thread: below it, starting the workers costs more than they save.
PARALLEL_PRODUCT_WORK = 4_000_000
#: Columns of a dense block that a :class:`RowBlockMatrix` multiplies in one pass: a sparse row
#: reads whole rows of the block, which then stay in cache (wider blocks run 1.5x to 2x slower).
PRODUCT_COLUMNS = 32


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


def _controlled() -> bool:
    """Whether eigengrad sets the threads here (see :func:`limited_blas`)."""
    return (THREAD_CONTROL and not user_thread_settings()
            and threading.current_thread() is threading.main_thread())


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
    if not _controlled():
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def blas_for_blocks(rows: int, columns: int):
    """A context for dense work on (rows, columns) blocks: BLAS on one thread per core
    (:func:`worker_count`) when the blocks have at least :data:`BLOCK_BLAS_ELEMENTS` entries,
    else as :func:`limited_blas`.

    Only for work during which eigengrad's own worker threads are idle or make no BLAS calls
    (sparse products), so that threads never outnumber the cores.

    Parameters
    ----------
    rows, columns : int
        The shape of the largest dense block of the work.

    Returns
    -------
    context manager
        Changes nothing where :func:`limited_blas` would change nothing.

    Examples
    --------
    >>> import numpy as np
    >>> with blas_for_blocks(2000, 600):
    ...     x = np.ones((2000, 600)).T @ np.ones((2000, 600))
    >>> float(x[0, 0])
    2000.0
    """
    if not _controlled():
        return contextlib.nullcontext()
    if rows * columns >= BLOCK_BLAS_ELEMENTS:
        return threadpool_limits(limits=worker_count(), user_api="blas")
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


def over_row_blocks(n: int, work, rows: int = 32768) -> None:
    """Run ``work(lo, hi)`` over row blocks of ``n`` rows, one block per worker at a time.

    The blocks have equal sizes of at most ``rows`` rows, as many as a multiple of
    :func:`worker_count` (a short last block would leave a core idle for a whole round). ``work``
    must release the GIL to run in parallel (numpy's and scipy's batched products and sparse
    products do) and must not start threads of its own; BLAS runs on one thread meanwhile.

    Parameters
    ----------
    n : int
        Rows.
    work : callable
        ``work(lo, hi)`` for the rows ``lo:hi``; its return value is ignored.
    rows : int, optional
        Largest block.

    Examples
    --------
    >>> import numpy as np
    >>> out = np.zeros(10)
    >>> def fill(lo, hi):
    ...     out[lo:hi] = np.arange(lo, hi)
    >>> over_row_blocks(10, fill, rows=3)
    >>> out.tolist() == list(range(10))
    True
    """
    if n <= 0:
        return
    workers = worker_count()
    count = workers * math.ceil(n / (workers * rows))
    size = math.ceil(n / count)
    blocks = [(lo, min(n, lo + size)) for lo in range(0, n, size)]
    with limited_blas(), ThreadPoolExecutor(max_workers=max(1, min(len(blocks), workers))) as pool:
        for _ in pool.map(lambda block: work(*block), blocks):
            pass


class RowBlockMatrix:
    """A sparse matrix kept in row blocks, one per worker, whose products with dense arrays run
    on the workers.

    scipy's sparse products run on one thread and release the GIL; the blocks are cut once, so
    that each product only starts the workers (:func:`worker_count`). Every entry of a product
    is the same sum, in the same order, as ``matrix @ values`` gives: the result is bit for bit
    scipy's.

    Parameters
    ----------
    matrix : scipy.sparse matrix or ndarray, shape (n, c)
        Kept in CSR row blocks (the matrix given is not kept).

    Attributes
    ----------
    shape : tuple of int
        ``(n, c)``.
    blocks : tuple of (int, int, scipy.sparse.csr_matrix)
        ``(lo, hi, rows lo:hi)``.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> A = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(3000, 3000))
    >>> x = np.random.default_rng(0).standard_normal((3000, 40))
    >>> B = RowBlockMatrix(A)
    >>> bool(np.array_equal(B @ x, A @ x)), bool(np.array_equal(B @ x[:, 0], A @ x[:, 0]))
    (True, True)
    """

    def __init__(self, matrix):
        matrix = sp.csr_matrix(matrix)
        self.shape = matrix.shape
        self.dtype = matrix.dtype
        self.nnz = matrix.nnz
        n = matrix.shape[0]
        count = max(1, min(worker_count(), n))
        # Cut where the non-zeros split evenly: each worker gets the same work.
        cuts = np.searchsorted(matrix.indptr, np.linspace(0, matrix.nnz, count + 1)[1:-1])
        bounds = np.unique(np.r_[0, np.minimum(cuts, n), n])
        self.blocks = tuple((int(lo), int(hi), _row_block(matrix, lo, hi)) for lo, hi in zip(bounds[:-1], bounds[1:]))

    def __matmul__(self, values):
        values = np.asarray(values)
        if values.ndim not in (1, 2) or values.shape[0] != self.shape[1]:
            raise ValueError(f"a RowBlockMatrix of shape {self.shape} multiplies arrays of {self.shape[1]} rows "
                             f"(one or two axes), got shape {values.shape}")
        columns = 1 if values.ndim == 1 else values.shape[1]
        out = np.empty((self.shape[0],) + values.shape[1:], np.result_type(self.dtype, values.dtype))
        spans = [(lo, min(columns, lo + PRODUCT_COLUMNS)) for lo in range(0, columns, PRODUCT_COLUMNS)]
        parts = [values] if len(spans) == 1 else [np.ascontiguousarray(values[:, lo:hi]) for lo, hi in spans]

        def work(block):
            lo, hi, rows = block
            if len(spans) == 1:
                out[lo:hi] = rows @ values
            else:
                for (c0, c1), part in zip(spans, parts):
                    out[lo:hi, c0:c1] = rows @ part

        workers = min(len(self.blocks), worker_count())
        if workers < 2 or self.nnz * columns < PARALLEL_PRODUCT_WORK:
            for block in self.blocks:
                work(block)
        else:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                for _ in pool.map(work, self.blocks):
                    pass
        return out


def _row_block(matrix: sp.csr_matrix, lo: int, hi: int) -> sp.csr_matrix:
    """Rows lo:hi of a CSR matrix on views of its entries (slicing would copy them)."""
    start, end = matrix.indptr[lo], matrix.indptr[hi]
    return sp.csr_matrix((matrix.data[start:end], matrix.indices[start:end], matrix.indptr[lo:hi + 1] - start),
                         shape=(hi - lo, matrix.shape[1]), copy=False)
