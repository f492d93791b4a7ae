"""One progress channel for every long stage.

Library functions accept ``progress=``: None (silent), a callable
``progress(stage: str, done: int, total: int)``, or a :class:`Progress`. The command line
shows it as tqdm bars (:func:`tqdm_progress`); Blender maps it onto its window-manager
progress indicator.
"""

from __future__ import annotations

import time
from typing import Callable

__all__ = ["Progress", "ProcessRun", "ProcessEnded", "tqdm_progress"]


class Progress:
    """Forwards ``(stage, done, total)`` to a callback and records each stage's duration.

    Parameters
    ----------
    callback : callable or None, optional
        Called as ``callback(stage, done, total)`` at the start of a stage, after each update
        and (with ``done == total``) when a stage is closed early; None records durations only.

    Attributes
    ----------
    stage : str or None
        The stage in progress, None between stages.
    done, total : int
        Steps done and steps in the current stage.
    timings : dict of str to float
        Seconds spent in each stage so far (wall-clock).

    Examples
    --------
    >>> calls = []
    >>> progress = Progress(lambda stage, done, total: calls.append((stage, done, total)))
    >>> progress.start("basis", total=2)
    >>> progress.update()
    >>> progress.close()
    >>> calls
    [('basis', 0, 2), ('basis', 1, 2), ('basis', 2, 2)]
    >>> sorted(progress.timings)
    ['basis']
    """

    def __init__(self, callback: Callable[[str, int, int], None] | None = None):
        self.callback = callback
        self.stage: str | None = None
        self.total = 0
        self.done = 0
        self.timings: dict[str, float] = {}
        self._t0 = 0.0

    @classmethod
    def wrap(cls, progress) -> "Progress":
        """A :class:`Progress` for any accepted ``progress=`` argument.

        Parameters
        ----------
        progress : None, callable or Progress
            A :class:`Progress` is returned as it is; None or a callable is wrapped.

        Returns
        -------
        Progress

        Raises
        ------
        ValueError
            When ``progress`` is none of the accepted kinds.

        Examples
        --------
        >>> Progress.wrap(None).callback is None
        True
        >>> p = Progress()
        >>> Progress.wrap(p) is p
        True
        """
        if isinstance(progress, Progress):
            return progress
        if progress is not None and not callable(progress):
            raise ValueError(f"progress must be None, a callable (stage, done, total) or a Progress, got {progress!r}")
        return cls(progress)

    def start(self, stage: str, total: int = 1) -> None:
        """Close the current stage (if any) and start ``stage`` with ``total`` steps (at least 1).

        Examples
        --------
        >>> p = Progress()
        >>> p.start("eigenpairs", total=0)
        >>> p.stage, p.done, p.total
        ('eigenpairs', 0, 1)
        """
        self.close()
        self.stage, self.total, self.done, self._t0 = stage, max(int(total), 1), 0, time.perf_counter()
        if self.callback is not None:
            self.callback(stage, 0, self.total)

    def update(self, steps: int = 1) -> None:
        """Count ``steps`` more steps done in the current stage (never past its total).

        Examples
        --------
        >>> p = Progress()
        >>> p.start("gradient", total=3)
        >>> p.update(5)
        >>> p.done
        3
        """
        self.done = min(self.total, self.done + steps)
        if self.callback is not None and self.stage is not None:
            self.callback(self.stage, self.done, self.total)

    def remaining(self) -> float | None:
        """Seconds left in the current stage at its mean rate so far; None before the first
        step or without a stage.

        Returns
        -------
        float or None
            Estimated seconds to the end of the stage.

        Examples
        --------
        >>> p = Progress()
        >>> p.start("basis", total=4)
        >>> p.remaining() is None
        True
        >>> p.update()
        >>> p.remaining() >= 0
        True
        """
        if self.stage is None or self.done <= 0 or self.done >= self.total:
            return None
        elapsed = time.perf_counter() - self._t0
        return elapsed * (self.total - self.done) / self.done

    def close(self) -> None:
        """End the current stage: add its duration to :attr:`timings` and report it complete.

        Examples
        --------
        >>> p = Progress()
        >>> p.start("basis")
        >>> p.close()
        >>> p.stage is None, "basis" in p.timings
        (True, True)
        """
        if self.stage is not None:
            self.timings[self.stage] = self.timings.get(self.stage, 0.0) + time.perf_counter() - self._t0
            if self.callback is not None and self.done < self.total:
                self.callback(self.stage, self.total, self.total)
        self.stage = None


def tqdm_progress(disable: bool = False):
    """A ``progress`` callback that draws one tqdm bar per stage on stderr.

    Parameters
    ----------
    disable : bool, optional
        Create the bars disabled (nothing drawn), as for a run without a terminal.

    Returns
    -------
    callable or None
        ``callback(stage, done, total)``; None when tqdm is not installed (progress is then
        silent).

    Examples
    --------
    >>> callback = tqdm_progress(disable=True)
    >>> callback is None or callable(callback)
    True
    >>> if callback is not None:
    ...     callback("basis", 0, 2); callback("basis", 2, 2)
    """
    try:
        from tqdm import tqdm
    except ImportError:  # progress is optional; silent without tqdm
        return None
    bars: dict[str, object] = {}

    def callback(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            for other in bars.values():
                other.close()
            bar = bars[stage] = tqdm(total=total, desc=f"{stage:<11}", leave=True, disable=disable,
                                     bar_format="{desc} {percentage:3.0f}%|{bar:20}| {elapsed}<{remaining}")
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return callback


class ProcessEnded(RuntimeError):
    """The child process of a :class:`ProcessRun` ended (or could not start) without a result.

    Examples
    --------
    >>> issubclass(ProcessEnded, RuntimeError)
    True
    """


def _relay(queue):
    def callback(stage: str, done: int, total: int) -> None:
        queue.put(("progress", stage, int(done), int(total)))

    return callback


def _child_main(queue, function, args, kwargs) -> None:
    """The child's side of :class:`ProcessRun`."""
    try:
        result = function(*args, progress=_relay(queue), **kwargs)
    except Exception as exc:  # sent to the parent, which raises it
        queue.put(("error", exc))
    else:
        queue.put(("result", result))


class ProcessRun:
    """``function(*args, progress=..., **kwargs)`` in a child process, its progress reports
    relayed to a :class:`Progress` of this process.

    A child has an interpreter of its own: a solver that holds the interpreter lock for seconds
    (compiled code that does not release it) cannot starve this process's event loop, and
    :meth:`terminate` stops it at once. ``function`` and its arguments must be picklable (a
    module-level function of an importable module).

    Parameters
    ----------
    function : callable
        A module-level function that accepts a ``progress=`` keyword argument.
    args : tuple, optional
        Its positional arguments.
    kwargs : dict, optional
        Its other keyword arguments.
    progress : None, callable or Progress, optional
        Where the child's progress reports go (see :meth:`Progress.wrap`).

    Examples
    --------
    Starting a process takes longer than a doctest should, so this example is not run; the
    Blender add-on tests run it.

    >>> from eigengrad import pipeline, shapes                       # doctest: +SKIP
    >>> run = ProcessRun(pipeline.build_basis, (shapes.icosphere(3)[0], None, 40))  # doctest: +SKIP
    >>> run.start(); basis = run.wait()                             # doctest: +SKIP
    """

    def __init__(self, function, args=(), kwargs=None, progress=None):
        import multiprocessing

        self.function, self.args, self.kwargs = function, tuple(args), dict(kwargs or {})
        self.progress = Progress.wrap(progress)
        self._context = multiprocessing.get_context("spawn")
        self._queue = self._context.Queue()
        self.process = None

    def start(self) -> None:
        """Start the child process; its reports queue up until :meth:`wait` relays them."""
        self.process = self._context.Process(target=_child_main, daemon=True,
                                             args=(self._queue, self.function, self.args, self.kwargs))
        self.process.start()

    @property
    def pid(self) -> int | None:
        """The child's process id, or None before :meth:`start`."""
        return None if self.process is None else self.process.pid

    def wait(self, poll_seconds: float = 0.1):
        """Relay progress until the child is done; its result, or its exception raised here.
        An exception raised by the progress callback terminates the child and propagates.

        Parameters
        ----------
        poll_seconds : float, optional
            How long to wait for a report before checking that the child is still alive.

        Returns
        -------
        object
            What ``function`` returned in the child.

        Raises
        ------
        ProcessEnded
            When the child ended without a result.
        """
        import queue as queues

        try:
            while True:
                try:
                    message = self._queue.get(timeout=poll_seconds)
                except queues.Empty:
                    if not self.process.is_alive():
                        raise ProcessEnded(f"the computation's process ended without a result "
                                           f"(exit code {self.process.exitcode})") from None
                    continue
                if message[0] == "progress":
                    _, stage, done, total = message
                    if stage != self.progress.stage:
                        self.progress.start(stage, total)
                    self.progress.update(done - self.progress.done)
                elif message[0] == "error":
                    raise message[1]
                else:
                    self.progress.close()
                    return message[1]
        finally:
            self.terminate()

    def terminate(self) -> None:
        """Stop the child if it still runs, and wait (at most 5 s) for it to end."""
        if self.process is not None and self.process.is_alive():
            self.process.terminate()
        if self.process is not None:
            self.process.join(5)
