"""Writing event files chunk by chunk, atomically: :class:`EventWriter`.

The writer checks every chunk (sensor bounds, time order across chunks) and hands it to the
format's writer (:mod:`plant.event_io.npz`, :mod:`plant.event_io.hdf5`,
:mod:`plant.event_io.aedat4`), which writes into a temporary file beside the target
(:class:`neurodrone_common.atomic.AtomicFile`); the file is renamed onto the target only when the
writer is closed without an error, so
an error, a full disk or ``Ctrl-C`` never leaves a partial file nor destroys an existing one.
"""

from pathlib import Path

from neurodrone_common.atomic import AtomicFile, atomic_write
from plant.errors import EventFileError
from plant.event_io import aedat4, hdf5, npz
from plant.event_io.checks import (TimeOrder, angles_from_arrays, check_size_argument, columns_of,
                                   events_from_columns, validate_angles)

__all__ = ["EventWriter", "write_atomically", "FORMAT_WRITERS"]

#: The format writer of each extension: a class ``(temporary_path, width, height)`` with
#: ``append(events)``, ``finish(angle_t_us, angle_deg)`` and ``abort()``.
FORMAT_WRITERS = {".npz": npz.NpzWriter, ".h5": hdf5.Hdf5Writer, ".hdf5": hdf5.Hdf5Writer,
                  ".aedat4": aedat4.Aedat4Writer}


class EventWriter:
    """Write an event file chunk by chunk; the file appears only when all went well.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; the extension (one of :data:`FORMAT_WRITERS`) chooses the format.
    width, height : int
        Sensor size in pixels.
    angle_t_us, angle_deg : array_like, optional
        Ground-truth horizon angle (degrees) at times ``angle_t_us`` (µs); both or neither.

    Examples
    --------
    >>> with EventWriter("out.h5", 240, 180) as writer:    # doctest: +SKIP
    ...     for chunk in chunks:
    ...         writer.write(chunk)
    """

    def __init__(self, path, width, height, angle_t_us=None, angle_deg=None):
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in FORMAT_WRITERS:
            known = ", ".join(FORMAT_WRITERS)
            raise EventFileError(path, f"cannot write extension {path.suffix!r}: expected one of {known}")
        check_size_argument(path, "width", width, required=True)
        check_size_argument(path, "height", height, required=True)
        self.path = path
        self.width, self.height = int(width), int(height)
        self.angle_t_us, self.angle_deg = angles_from_arrays(path, angle_t_us, angle_deg)
        validate_angles(path, self.angle_t_us, self.angle_deg, action="cannot write: ")
        if self.angle_t_us is not None and suffix == ".aedat4":
            raise EventFileError(path, "cannot write: AEDAT4 holds no ground-truth angle (write .npz or .h5)")
        self._order = TimeOrder(path, action="cannot write: ")
        folder = path.parent if str(path.parent) else Path(".")
        if not folder.is_dir():
            raise EventFileError(path, f"cannot write: the folder {str(folder)!r} does not exist")
        self._target = AtomicFile(path, suffix=".part", create_folder=False)
        try:
            self._format = FORMAT_WRITERS[suffix](self._target.temporary, self.width, self.height)
        except BaseException as error:
            self._remove_temporary()
            _reraise_os_error(path, error)
            raise
        self.closed = False

    @property
    def n_events(self):
        """Events written so far."""
        return self._order.n_events

    def write(self, events):
        """Append events (a structured array with x, y, t, p; later than those before)."""
        try:
            columns = columns_of(self.path, events)
            chunk = events_from_columns(self.path, columns, self.width, self.height, action="cannot write: ",
                                        offset=self._order.n_events)
            self._order.check(chunk["t"])
            if len(chunk):
                self._format.append(chunk)
        except BaseException as error:
            self.abort()
            _reraise_os_error(self.path, error)
            raise

    def close(self):
        """Finish the file and rename it onto the target."""
        if self.closed:
            return
        try:
            self._format.finish(self.angle_t_us, self.angle_deg)
            self._target.commit()
            self.closed = True
        except BaseException as error:
            self.abort()
            _reraise_os_error(self.path, error)
            raise

    def abort(self):
        """Drop the temporary file; the target is left as it was."""
        if self.closed:
            return
        self.closed = True
        try:
            self._format.abort()
        finally:
            self._remove_temporary()

    def _remove_temporary(self):
        self._target.abort()
        for leftover in getattr(getattr(self, "_format", None), "side_files", ()):
            Path(leftover).unlink(missing_ok=True)

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        if kind is None:
            self.close()
        else:
            self.abort()
        return False


def write_atomically(path, write):
    """Call ``write(file_handle)`` on a temporary file beside ``path``, then rename it onto ``path``."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise EventFileError(path, f"cannot write: the folder {str(folder)!r} does not exist")
    try:
        atomic_write(path, write)
    except BaseException as error:
        _reraise_os_error(path, error)
        raise


def _reraise_os_error(path, error):
    if isinstance(error, OSError) and not isinstance(error, EventFileError):
        raise EventFileError(path, f"cannot write: {error.strerror or error}") from None
