"""Atomic file writes: a crash or an error never leaves a half-written file nor destroys the old one.

The data go to a temporary file in the target's folder, which is renamed onto the target
(:func:`os.replace`, atomic on one file system) only once it is complete; on any error the
temporary file is removed and the target is left as it was. :func:`atomic_write` writes a file
in one call; :class:`AtomicFile` is the same for a file written piece by piece (a stream of
chunks, or a library that writes to a path of its own, such as h5py or matplotlib).
"""

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "AtomicFile", "permissions_for"]


def permissions_for(path):
    """Permission bits for a new ``path``: those of the file it replaces, else what ``open()`` gives.

    (:func:`tempfile.mkstemp` makes private ``0o600`` files; a result need not be private.)
    """
    try:
        return Path(path).stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def atomic_write(path, data):
    """Write ``data`` to ``path`` atomically.

    Parameters
    ----------
    path : str or path-like
        The target file. Its folder is created when missing.
    data : str, bytes or callable
        The content: text (written as UTF-8), bytes, or a function ``write(file)`` that writes
        to the binary file object it is given (e.g. ``lambda f: figure.savefig(f, format="png")``).

    Returns
    -------
    pathlib.Path
        The target.

    Notes
    -----
    The file is flushed to the disk (:func:`os.fsync`) before the rename, so that the target is
    either the old file or the whole new one even after a power cut. The temporary file is
    ``.NAME.XXXX.tmp`` beside the target; the result gets the permissions of the file it
    replaces, or those a new file would get (:func:`permissions_for`).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    folder.mkdir(parents=True, exist_ok=True)
    if isinstance(data, str):
        encoded = data.encode("utf-8")
        write = lambda file: file.write(encoded)  # noqa: E731
    elif isinstance(data, (bytes, bytearray, memoryview)):
        write = lambda file: file.write(data)  # noqa: E731
    elif callable(data):
        write = data
    else:
        raise TypeError(f"atomic_write({str(path)!r}): data must be str, bytes or a callable (got {type(data).__name__})")
    with AtomicFile(path) as target:
        with target.open("wb") as file:
            write(file)
    return path


class CommitOnSuccess:
    """Context-manager behaviour of a writer with ``commit()`` and ``abort()``: the block's normal end
    commits, any exception (``KeyboardInterrupt`` included) aborts and is raised on."""

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        if kind is None:
            self.commit()
        else:
            self.abort()
        return False


class AtomicFile(CommitOnSuccess):
    """A new version of ``path``, written piece by piece into a temporary file beside it.

    The temporary file ``.NAME.XXXX<suffix>`` is made in the target's folder when the object is
    made; write to it through :meth:`open` or by its path, :attr:`temporary`. :meth:`commit`
    flushes it to the disk (:func:`os.fsync`), gives it the permissions of the file it replaces
    (:func:`permissions_for`) and renames it onto the target; :meth:`abort` removes it. As a
    context manager it commits when the block ends normally and aborts on any exception
    (``KeyboardInterrupt`` included). Until the commit the target is untouched: an error or a
    crash in the middle of the writing leaves the old file (or none) as it was.

    Parameters
    ----------
    path : str or path-like
        The target file.
    suffix : str, optional
        Ending of the temporary file's name (default ``".tmp"``; a writer that infers the
        format from the name, such as matplotlib, wants the target's own suffix).
    create_folder : bool, optional
        Create the target's folder when missing (default True); with False a missing folder
        raises :class:`FileNotFoundError`.

    Examples
    --------
    >>> with AtomicFile("rows.csv") as target:    # doctest: +SKIP
    ...     with target.open("w") as file:
    ...         for row in rows:
    ...             file.write(row)
    """

    def __init__(self, path, suffix=".tmp", create_folder=True):
        self.path = Path(path)
        folder = self.path.parent if str(self.path.parent) else Path(".")
        if create_folder:
            folder.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=suffix, dir=folder)
        os.close(descriptor)
        self.temporary = Path(temporary)
        self.committed = False
        self.aborted = False
        self._files = []

    def open(self, mode="wb", **kwargs):
        """The temporary file opened for writing (:func:`open`'s ``mode`` and keywords); closed by
        :meth:`commit` or :meth:`abort` at the latest."""
        if self.committed or self.aborted:
            raise ValueError(f"AtomicFile({str(self.path)!r}).open: already {'committed' if self.committed else 'aborted'}")
        file = open(self.temporary, mode, **kwargs)
        self._files.append(file)
        return file

    def _close_files(self):
        files, self._files = self._files, []
        for file in files:
            file.close()

    def commit(self):
        """Close the files of :meth:`open`, flush the temporary file to the disk and rename it onto the target.

        Returns
        -------
        pathlib.Path
            The target.
        """
        if self.committed:
            return self.path
        if self.aborted:
            raise ValueError(f"AtomicFile({str(self.path)!r}).commit: already aborted")
        try:
            self._close_files()
            descriptor = os.open(self.temporary, os.O_RDWR)
            try:
                os.fsync(descriptor)
            finally:
                os.close(descriptor)
            os.chmod(self.temporary, permissions_for(self.path))
            os.replace(self.temporary, self.path)
        except BaseException:
            self.abort()
            raise
        self.committed = True
        return self.path

    def abort(self):
        """Close the files of :meth:`open` and remove the temporary file; the target is left as it was."""
        if self.committed or self.aborted:
            return
        self.aborted = True
        try:
            self._close_files()
        finally:
            try:
                os.unlink(self.temporary)
            except FileNotFoundError:
                pass

