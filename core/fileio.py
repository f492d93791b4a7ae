"""File output that never leaves a half-written file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["atomic_output"]


@contextlib.contextmanager
def atomic_output(path):
    """Yield a temporary path beside ``path`` (same extension); rename it onto ``path`` only if
    the block finishes without an exception, otherwise delete it.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write. Its folder must exist and be writable; an existing file there is
        replaced only once the block has finished.

    Yields
    ------
    str
        A temporary file name in the same folder with the same extension, to write the
        content to.

    Raises
    ------
    ValueError
        When the destination folder does not exist or is not writable.

    Examples
    --------
    >>> import os, tempfile
    >>> from eigengrad.fileio import atomic_output
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     target = os.path.join(folder, "result.txt")
    ...     with atomic_output(target) as tmp:
    ...         with open(tmp, "w") as f:
    ...             _ = f.write("done")
    ...     try:
    ...         with atomic_output(target) as tmp:
    ...             raise RuntimeError("interrupted")
    ...     except RuntimeError:
    ...         pass
    ...     print(open(target).read(), sorted(os.listdir(folder)))
    done ['result.txt']
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"cannot write {path!r}: folder {folder!r} is not writable")
    base, ext = os.path.splitext(os.path.basename(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=ext, dir=folder)
    os.close(fd)
    try:
        yield tmp
        # mkstemp makes the file private (0600); give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
