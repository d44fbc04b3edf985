"""Event files: read AEDAT4, Event Camera Dataset text, NPZ and HDF5; write NPZ and HDF5.

Every reader returns an :class:`EventRecording`: the events as a :data:`plant.events.EVENT_DTYPE`
array sorted by time (``t`` in µs, ``p`` 1 ON, 0 OFF), the sensor's width and height, and the
optional ground-truth horizon angle that the project's own recordings carry. The format comes from
the file's extension:

``.aedat4``
    AEDAT4 (iniVation DV), decoded by the ``aedat`` package; the first event stream of a file
    with several streams. Sensor size: the event stream's header.
``.txt``
    Event Camera Dataset text (Mueggler et al., IJRR 2017): one event a line, ``t[s] x y p``
    (p: 1 ON, 0 OFF; −1 is read as OFF, as some converters write it), seconds rounded to the
    nearest µs, an optional first line ``width height``; ``calib.txt``
    beside it is read too. Sensor size: the header line, else the caller's, else 240×180 (the
    DAVIS240C of the dataset).
``.npz``
    NumPy archive written by :func:`write_events`. Sensor size: stored arrays.
``.h5``, ``.hdf5``
    HDF5 written by :func:`write_events`. Sensor size: stored attributes.

A file that cannot be read (truncated, wrong columns, coordinates outside the sensor, time going
backwards, ...) raises :class:`plant.errors.EventFileError` naming the file and the problem.
Writers write to a temporary file beside the target and then rename it (:func:`os.replace`), so a
failed write never leaves a half-written file nor destroys an existing one.

Layout of the files written here (both formats hold the same names)::

    x, y        int16   pixel column and row (row 0 at the top)
    t           int64   timestamp, µs
    p           int8    polarity, 1 ON, 0 OFF
    width       int     sensor width, pixels   (NPZ: 0-d array; HDF5: root attribute)
    height      int     sensor height, pixels  (NPZ: 0-d array; HDF5: root attribute)
    angle_t_us  int64   optional: times of the ground-truth horizon angle, µs
    angle_deg   float64 optional: ground-truth horizon angle, degrees (plant.angles convention)

In HDF5, ``x``, ``y``, ``t``, ``p`` are datasets of the group ``events``.
"""

import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plant.errors import EventFileError
from plant.events import empty_events

__all__ = [
    "EventRecording",
    "read_events",
    "write_events",
    "ECD_SENSOR_WIDTH",
    "ECD_SENSOR_HEIGHT",
    "READ_EXTENSIONS",
    "WRITE_EXTENSIONS",
    "ECD_CALIBRATION_NAMES",
]

#: Sensor of the Event Camera Dataset (DAVIS240C, Mueggler et al., IJRR 2017): 240×180 pixels.
ECD_SENSOR_WIDTH = 240
#: See :data:`ECD_SENSOR_WIDTH`.
ECD_SENSOR_HEIGHT = 180

#: Extensions :func:`read_events` understands, and the format each means.
READ_EXTENSIONS = {
    ".aedat4": "AEDAT4",
    ".txt": "Event Camera Dataset text",
    ".npz": "NPZ",
    ".h5": "HDF5",
    ".hdf5": "HDF5",
}
#: Extensions :func:`write_events` understands.
WRITE_EXTENSIONS = {".npz": "NPZ", ".h5": "HDF5", ".hdf5": "HDF5"}

#: Names of the columns of a calib.txt of the Event Camera Dataset (pinhole and radial-tangential
#: distortion: focal lengths and principal point in pixels, distortion dimensionless).
ECD_CALIBRATION_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")

# The largest sensor side an int16 coordinate can address.
_MAX_SENSOR_SIDE = int(np.iinfo(np.int16).max) + 1


@dataclass(frozen=True)
class EventRecording:
    """Events read from (or about to be written to) a file, with the sensor's geometry.

    Attributes
    ----------
    events : numpy.ndarray
        Events of dtype :data:`plant.events.EVENT_DTYPE`, sorted by ``t`` (µs).
    width, height : int
        Sensor size in pixels; every event has ``0 <= x < width`` and ``0 <= y < height``.
    angle_t_us : numpy.ndarray or None
        Times of the ground-truth horizon angle samples (int64, µs); None when the file has none.
    angle_deg : numpy.ndarray or None
        Ground-truth horizon angle at ``angle_t_us`` (float64, degrees, :mod:`plant.angles`
        convention); None when the file has none.
    path : str or None
        The file the events came from.
    calibration : dict or None
        Camera intrinsics where the file has them (the Event Camera Dataset's ``calib.txt``:
        ``fx``, ``fy``, ``cx``, ``cy`` in pixels, ``k1``, ``k2``, ``p1``, ``p2``, ``k3``); else None.
    """

    events: np.ndarray
    width: int
    height: int
    angle_t_us: np.ndarray = None
    angle_deg: np.ndarray = None
    path: str = None
    calibration: dict = None

    @property
    def duration_us(self):
        """Time from the first to the last event, µs (0 with fewer than two events)."""
        if len(self.events) < 2:
            return 0
        return int(self.events["t"][-1] - self.events["t"][0])

    def __len__(self):
        return len(self.events)


# --------------------------------------------------------------------------------------------
# Public entry points


def read_events(path, width=None, height=None):
    """Read an event file; the format comes from the extension.

    Parameters
    ----------
    path : str or os.PathLike
        ``.aedat4``, ``.txt`` (Event Camera Dataset), ``.npz`` or ``.h5``/``.hdf5``.
    width, height : int, optional
        Sensor size in pixels, for files that do not store it. Where the file stores a size, a
        different value given here is an error; for Event Camera Dataset text without a
        ``width height`` header line they replace the dataset's 240×180.

    Returns
    -------
    EventRecording
        The events (sorted by time, µs), the sensor size and the optional ground-truth angle.

    Raises
    ------
    plant.errors.EventFileError
        The file is missing, has an unknown extension, is truncated or malformed, has events
        outside the sensor or timestamps that go backwards, or stores no sensor size and none was
        given.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in READ_EXTENSIONS:
        raise EventFileError(path, f"unknown extension {path.suffix!r}: expected one of {_extension_list(READ_EXTENSIONS)}")
    _check_size_argument(path, "width", width)
    _check_size_argument(path, "height", height)
    if not path.is_file():
        raise EventFileError(path, "no such file" if not path.exists() else "not a regular file")
    reader = {".aedat4": _read_aedat4, ".txt": _read_ecd_text, ".npz": _read_npz, ".h5": _read_hdf5, ".hdf5": _read_hdf5}[suffix]
    recording = reader(path, width, height)
    _validate_events(path, recording.events, recording.width, recording.height)
    _validate_angles(path, recording.angle_t_us, recording.angle_deg)
    return recording


def write_events(path, events, width, height, angle_t_us=None, angle_deg=None):
    """Write events (and an optional ground-truth angle) to ``.npz`` or ``.h5``/``.hdf5``.

    The file is written to a temporary file in the same folder and then renamed onto ``path``, so
    a failure leaves no partial file and an existing file intact.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; the extension chooses the format.
    events : numpy.ndarray
        Structured array with fields ``x``, ``y``, ``t`` (µs), ``p`` (1 ON, 0 OFF), sorted by ``t``
        (e.g. of dtype :data:`plant.events.EVENT_DTYPE`).
    width, height : int
        Sensor size in pixels.
    angle_t_us, angle_deg : array_like, optional
        Ground-truth horizon angle (degrees) at times ``angle_t_us`` (µs, non-decreasing); both or
        neither.

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    plant.errors.EventFileError
        Unknown extension, events that do not fit the sensor or go backwards in time, angle arrays
        that do not match, or the write failed (the message says why).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_EXTENSIONS:
        raise EventFileError(path, f"cannot write extension {path.suffix!r}: expected one of {_extension_list(WRITE_EXTENSIONS)}")
    _check_size_argument(path, "width", width, required=True)
    _check_size_argument(path, "height", height, required=True)
    events = _events_from_columns(path, _columns_of(path, events), int(width), int(height), action="cannot write: ")
    _validate_events(path, events, int(width), int(height), action="cannot write: ")
    angle_t_us, angle_deg = _angles_from_arrays(path, angle_t_us, angle_deg)
    _validate_angles(path, angle_t_us, angle_deg, action="cannot write: ")
    arrays = {"x": events["x"], "y": events["y"], "t": events["t"], "p": events["p"]}
    if angle_t_us is not None:
        arrays["angle_t_us"] = angle_t_us
        arrays["angle_deg"] = angle_deg
    writer = _write_npz if suffix == ".npz" else _write_hdf5
    _write_atomically(path, lambda handle: writer(handle, arrays, int(width), int(height)))
    return path


# --------------------------------------------------------------------------------------------
# Readers


def _read_aedat4(path, width, height):
    try:
        import aedat
    except ImportError as error:  # pragma: no cover - aedat is a dependency of the project
        raise EventFileError(path, f"reading AEDAT4 needs the 'aedat' package ({error})") from None
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
    except RuntimeError as error:
        raise EventFileError(path, f"not a readable AEDAT4 file: {_aedat_problem(error)}") from None
    event_stream_ids = sorted(i for i, s in streams.items() if s.get("type") == "events")
    if not event_stream_ids:
        kinds = ", ".join(str(s.get("type")) for s in streams.values()) or "none"
        raise EventFileError(path, f"no event stream in the file (streams: {kinds})")
    stream_id = event_stream_ids[0]
    header = streams[stream_id]
    file_width, file_height = header.get("width"), header.get("height")
    if file_width is None or file_height is None:
        file_width, file_height = _size_from_caller(path, width, height, "its event stream's header has no width/height")
    else:
        _check_agrees(path, int(file_width), int(file_height), width, height, "its event stream's header")
    chunks = []
    try:
        for packet in decoder:
            if packet.get("stream_id") == stream_id and "events" in packet:
                chunks.append(packet["events"])
    except RuntimeError as error:
        raise EventFileError(path, f"truncated or corrupt AEDAT4 file after {sum(map(len, chunks))} events: {_aedat_problem(error)}") from None
    packets = np.concatenate(chunks) if chunks else np.zeros(0, dtype=[("t", "<u8"), ("x", "<u2"), ("y", "<u2"), ("on", "?")])
    # checks the coordinates against the sensor before they are cast to int16
    events = _events_from_columns(path, _columns_of(path, packets), int(file_width), int(file_height))
    return EventRecording(events, int(file_width), int(file_height), path=str(path))


def _aedat_problem(error):
    text = str(error)
    if "fill whole buffer" in text:
        return "the file ends in the middle of a packet (truncated)"
    return text


def _read_ecd_text(path, width, height):
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise EventFileError(path, f"cannot read the file: {error.strerror or error}") from None
    header_size, skip_rows = _ecd_header(path, raw)
    if header_size is not None:
        _check_agrees(path, *header_size, width, height, "its header line 'width height'")
        file_width, file_height = header_size
    elif width is not None or height is not None:
        file_width, file_height = _size_from_caller(path, width, height, "")
    else:
        file_width, file_height = ECD_SENSOR_WIDTH, ECD_SENSOR_HEIGHT
    body = raw.split(b"\n", skip_rows)[-1] if skip_rows else raw
    if not body.strip():
        raise EventFileError(path, "no events: the file is empty (expected one event a line, 't x y p')")
    try:
        table = np.loadtxt(_lines(body), dtype=np.float64, ndmin=2, comments="#")
    except ValueError:
        raise EventFileError(path, _diagnose_ecd_text(raw, skip_rows)) from None
    if table.shape[1] != 4:
        raise EventFileError(path, _diagnose_ecd_text(raw, skip_rows))

    def line_of(index):
        return _ecd_line_number(raw, skip_rows, index)

    t_s, x, y, p = table.T
    bad = ~np.isfinite(t_s) | (np.abs(t_s) * 1e6 >= 2.0**62)
    if bad.any():
        index = int(np.argmax(bad))
        raise EventFileError(path, f"{_event_name(index, line_of)}: time {t_s[index]} s is not a finite number of µs within int64")
    polarity = p.copy()
    polarity[polarity == -1] = 0  # some converters write OFF as -1
    for name, column in (("x", x), ("y", y), ("p", polarity)):
        not_integer = column != np.round(column)
        if not_integer.any():
            index = int(np.argmax(not_integer))
            raise EventFileError(path, f"{_event_name(index, line_of)}: {name}={column[index]:g} is not an integer")
    events = empty_events(len(table))
    events["t"] = np.rint(t_s * 1e6).astype(np.int64)
    backwards = np.diff(events["t"]) < 0
    if backwards.any():
        index = int(np.argmax(backwards)) + 1
        t_us = events["t"]
        raise EventFileError(path, f"timestamps go backwards at {_event_name(index, line_of)} (t={t_us[index]} µs after {t_us[index - 1]} µs)")
    events["p"] = _checked_polarity(path, polarity, line_of)
    for name, column, limit, side in (("x", x, file_width, "width"), ("y", y, file_height, "height")):
        _check_coordinates(path, name, column, limit, side, line_of)
        events[name] = column
    calibration = _read_ecd_calibration(path.with_name("calib.txt"), file_width, file_height)
    return EventRecording(events, int(file_width), int(file_height), path=str(path), calibration=calibration)


def _lines(body):
    # np.loadtxt wants text lines; decoding once is far faster than parsing line by line.
    return body.decode("ascii", errors="replace").splitlines()


def _ecd_header(path, raw):
    """Return ((width, height), 1) for a first line 'width height', else (None, 0)."""
    first = raw.split(b"\n", 1)[0].split(b"#", 1)[0].split()
    if len(first) != 2:
        return None, 0
    try:
        width, height = (int(token) for token in first)
    except ValueError:
        first_line = raw.split(b"\n", 1)[0]
        raise EventFileError(path, f"line 1: expected 4 columns 't x y p' or a header 'width height', got {_quote(first_line)}") from None
    for name, value in (("width", width), ("height", height)):
        if not 1 <= value <= _MAX_SENSOR_SIDE:
            raise EventFileError(path, f"line 1: sensor {name}={value} in the header line is outside 1..{_MAX_SENSOR_SIDE}")
    return (width, height), 1


def _diagnose_ecd_text(raw, skip_rows):
    """Find the first malformed line of an Event Camera Dataset text and say what is wrong."""
    lines = raw.split(b"\n")
    ends_without_newline = not raw.endswith(b"\n")
    for number, line in enumerate(lines[skip_rows:], start=skip_rows + 1):
        tokens = line.split(b"#", 1)[0].split()
        if not tokens:
            continue
        is_last = number == len(lines)
        hint = " (the file ends in the middle of this line: truncated)" if is_last and ends_without_newline else ""
        if len(tokens) != 4:
            return f"line {number}: expected 4 columns 't x y p', got {len(tokens)}{hint}"
        for name, token in zip(("t", "x", "y", "p"), tokens):
            try:
                float(token)
            except ValueError:
                return f"line {number}: column {name} is not a number: {_quote(token)}{hint}"
    return "cannot parse the text as 't x y p' lines"  # pragma: no cover - loadtxt and this agree


def _read_ecd_calibration(path, width, height):
    """Read an Event Camera Dataset calib.txt (fx fy cx cy k1 k2 p1 p2 k3) beside events.txt."""
    if not path.is_file():
        return None
    tokens = path.read_bytes().split()
    if len(tokens) != len(ECD_CALIBRATION_NAMES):
        raise EventFileError(path, f"expected {len(ECD_CALIBRATION_NAMES)} numbers 'fx fy cx cy k1 k2 p1 p2 k3', got {len(tokens)}")
    try:
        values = [float(token) for token in tokens]
    except ValueError as error:
        raise EventFileError(path, f"not a number: {error}") from None
    calibration = dict(zip(ECD_CALIBRATION_NAMES, values))
    for name, limit in (("cx", width), ("cy", height)):
        if not 0 <= calibration[name] < limit:
            raise EventFileError(path, f"principal point {name}={calibration[name]:g} px outside the sensor (0..{limit})")
    for name in ("fx", "fy"):
        if not calibration[name] > 0:
            raise EventFileError(path, f"focal length {name}={calibration[name]:g} px must be > 0")
    return calibration


def _read_npz(path, width, height):
    if not zipfile.is_zipfile(path):
        raise EventFileError(path, "truncated or not an NPZ archive (no zip directory at its end)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as error:
        raise EventFileError(path, f"truncated or not an NPZ archive ({type(error).__name__}: {error})") from None
    return _recording_from_arrays(path, arrays, arrays, width, height, "its arrays 'width'/'height'")


def _read_hdf5(path, width, height):
    import h5py

    try:
        with h5py.File(path, "r") as handle:
            if "events" not in handle:
                raise EventFileError(path, f"no 'events' in the file (has: {', '.join(handle.keys()) or 'nothing'})")
            node = handle["events"]
            if isinstance(node, h5py.Group):
                arrays = {name: node[name][()] for name in node.keys() if isinstance(node[name], h5py.Dataset)}
            else:
                arrays = {"events": node[()]}
            for name in ("angle_t_us", "angle_deg"):
                if name in handle:
                    arrays[name] = handle[name][()]
            attributes = {name: handle.attrs[name] for name in ("width", "height") if name in handle.attrs}
    except EventFileError:
        raise
    except (OSError, KeyError, ValueError) as error:
        raise EventFileError(path, f"truncated or not an HDF5 file ({type(error).__name__}: {error})") from None
    return _recording_from_arrays(path, arrays, attributes, width, height, "its attributes 'width'/'height'")


def _recording_from_arrays(path, arrays, size_source, width, height, where):
    """Build a recording from the arrays of an NPZ or HDF5 file (columns or one structured array)."""
    columns = _columns_of(path, arrays["events"]) if "events" in arrays else _columns_of(path, arrays)
    if "width" in size_source and "height" in size_source:
        file_width = _stored_size(path, "width", size_source["width"])
        file_height = _stored_size(path, "height", size_source["height"])
        _check_agrees(path, file_width, file_height, width, height, where)
    else:
        file_width, file_height = _size_from_caller(path, width, height, f"the file stores no sensor size ({where.removeprefix('its ')})")
    events = _events_from_columns(path, columns, file_width, file_height)
    angle_t_us, angle_deg = _angles_from_arrays(path, arrays.get("angle_t_us"), arrays.get("angle_deg"))
    return EventRecording(events, file_width, file_height, angle_t_us, angle_deg, path=str(path))


# --------------------------------------------------------------------------------------------
# Writers


def _write_npz(handle, arrays, width, height):
    np.savez(handle, **arrays, width=np.int64(width), height=np.int64(height))


def _write_hdf5(handle, arrays, width, height):
    import h5py

    with h5py.File(handle, "w") as h5:
        h5.attrs["width"] = np.int64(width)
        h5.attrs["height"] = np.int64(height)
        h5.attrs["time_unit"] = "us"
        group = h5.create_group("events")
        for name in ("x", "y", "t", "p"):
            group.create_dataset(name, data=arrays[name])
        if "angle_t_us" in arrays:
            h5.create_dataset("angle_t_us", data=arrays["angle_t_us"])
            h5.create_dataset("angle_deg", data=arrays["angle_deg"])
            h5["angle_deg"].attrs["unit"] = "deg"


def _write_atomically(path, write):
    """Call ``write(file_handle)`` on a temporary file beside ``path``, then rename it onto ``path``."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise EventFileError(path, f"cannot write: the folder {str(folder)!r} does not exist")
    descriptor, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=folder)
    try:
        with os.fdopen(descriptor, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, _permissions_for(path))
        os.replace(temporary, path)
    except BaseException as error:
        try:
            os.unlink(temporary)
        except FileNotFoundError:
            pass
        if isinstance(error, OSError):
            raise EventFileError(path, f"cannot write: {error.strerror or error}") from None
        raise


def _permissions_for(path):
    """Mode of the file being replaced, else what ``open()`` would give (mkstemp makes 0600)."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


# --------------------------------------------------------------------------------------------
# Checks shared by readers and writers


def _columns_of(path, source):
    """Return the x, y, t, p columns of a structured array or a mapping of arrays."""
    names = source.dtype.names if isinstance(source, np.ndarray) else tuple(source.keys())
    if names is None:
        raise EventFileError(path, f"events must be a structured array with fields x, y, t, p (got a plain array of dtype {source.dtype})")
    names = set(names)
    polarity_name = "p" if "p" in names else ("on" if "on" in names else ("polarity" if "polarity" in names else None))
    missing = [name for name in ("x", "y", "t") if name not in names] + (["p"] if polarity_name is None else [])
    if missing:
        raise EventFileError(path, f"events lack the field(s) {', '.join(missing)} (expected x, y, t, p; got {', '.join(sorted(names)) or 'none'})")
    columns = {name: np.asarray(source[name]) for name in ("x", "y", "t")}
    columns["p"] = np.asarray(source[polarity_name])
    lengths = {name: column.shape for name, column in columns.items()}
    if any(len(shape) != 1 for shape in lengths.values()) or len({shape[0] for shape in lengths.values()}) != 1:
        raise EventFileError(path, f"the columns x, y, t, p must be 1-D of one length (got shapes {lengths})")
    return columns


def _events_from_columns(path, columns, width, height, action=""):
    """Convert x, y, t, p columns to an EVENT_DTYPE array, refusing non-integer values and
    coordinates outside the sensor (which also keeps them inside int16)."""
    for name, column in columns.items():
        if column.dtype.kind not in "iub":
            if column.dtype.kind != "f":
                raise EventFileError(path, f"events column {name} has dtype {column.dtype}: expected integers")
            not_integer = ~np.isfinite(column) | (column != np.round(column))
            if not_integer.any():
                index = int(np.argmax(not_integer))
                raise EventFileError(path, f"event {index}: {name}={column[index]!r} is not an integer")
    for name, limit, side in (("x", width, "width"), ("y", height, "height")):
        try:
            _check_coordinates(path, name, columns[name], limit, side, None)
        except EventFileError as error:
            raise EventFileError(path, action + error.problem) from None
    events = empty_events(len(columns["x"]))
    events["x"] = columns["x"]
    events["y"] = columns["y"]
    t = columns["t"]
    if t.dtype.kind == "u" and len(t) and t.max() > np.iinfo(np.int64).max:
        raise EventFileError(path, f"timestamp {t.max()} µs does not fit int64")
    events["t"] = t
    events["p"] = _checked_polarity(path, columns["p"], None)
    return events


def _checked_polarity(path, polarity, line_of):
    polarity = np.asarray(polarity)
    bad = (polarity != 0) & (polarity != 1)
    if bad.any():
        index = int(np.argmax(bad))
        raise EventFileError(path, f"{_event_name(index, line_of)}: polarity p={polarity[index]:g} is not 1 (ON) or 0 (OFF)")
    return polarity.astype(np.int8)


def _check_coordinates(path, name, column, limit, side, line_of):
    """Raise when a coordinate column leaves [0, limit)."""
    if len(column) == 0:
        return
    outside = (column < 0) | (column >= limit)
    if outside.any():
        index = int(np.argmax(outside))
        value = column[index]
        value = int(value) if float(value).is_integer() else float(value)
        where = f"the sensor {side} {limit}" if side in ("width", "height") else f"the {side} (0..{limit - 1})"
        raise EventFileError(path, f"{_event_name(index, line_of)}: {name}={value} outside {where}")


def _validate_events(path, events, width, height, action=""):
    """Check events against the sensor and time order; the message names the first bad event."""
    for name, limit, side in (("x", width, "width"), ("y", height, "height")):
        try:
            _check_coordinates(path, name, events[name], limit, side, None)
        except EventFileError as error:
            raise EventFileError(path, action + error.problem) from None
    t = events["t"]
    if len(t) > 1:
        backwards = np.diff(t) < 0
        if backwards.any():
            index = int(np.argmax(backwards)) + 1
            raise EventFileError(path, f"{action}timestamps go backwards at event {index} (t={t[index]} µs after {t[index - 1]} µs)")


def _angles_from_arrays(path, angle_t_us, angle_deg):
    if angle_t_us is None and angle_deg is None:
        return None, None
    if angle_t_us is None or angle_deg is None:
        present = "angle_t_us" if angle_deg is None else "angle_deg"
        absent = "angle_deg" if angle_deg is None else "angle_t_us"
        raise EventFileError(path, f"{present} is given without {absent}: the ground-truth angle needs both")
    angle_t_us = np.asarray(angle_t_us)
    angle_deg = np.asarray(angle_deg, dtype=np.float64)
    if angle_t_us.ndim != 1 or angle_deg.ndim != 1 or len(angle_t_us) != len(angle_deg):
        raise EventFileError(path, f"angle_t_us and angle_deg must be 1-D of one length (got shapes {angle_t_us.shape} and {angle_deg.shape})")
    if angle_t_us.dtype.kind == "f":
        if not np.all(np.isfinite(angle_t_us)):
            raise EventFileError(path, "angle_t_us holds a value that is not finite")
        angle_t_us = np.rint(angle_t_us)
    elif angle_t_us.dtype.kind not in "iu":
        raise EventFileError(path, f"angle_t_us has dtype {angle_t_us.dtype}: expected integers (µs)")
    return angle_t_us.astype(np.int64), angle_deg


def _validate_angles(path, angle_t_us, angle_deg, action=""):
    if angle_t_us is None:
        return
    if not np.all(np.isfinite(angle_deg)):
        index = int(np.argmax(~np.isfinite(angle_deg)))
        raise EventFileError(path, f"{action}angle sample {index}: angle_deg={angle_deg[index]} is not finite")
    if len(angle_t_us) > 1:
        backwards = np.diff(angle_t_us) < 0
        if backwards.any():
            index = int(np.argmax(backwards)) + 1
            raise EventFileError(path, f"{action}angle times go backwards at sample {index} (t={angle_t_us[index]} µs after {angle_t_us[index - 1]} µs)")


def _check_size_argument(path, name, value, required=False):
    if value is None:
        if required:
            raise EventFileError(path, f"the sensor {name} is required (got None)")
        return
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 1 <= value <= _MAX_SENSOR_SIDE:
        raise EventFileError(path, f"sensor {name} must be an integer in 1..{_MAX_SENSOR_SIDE} pixels (got {value!r})")


def _stored_size(path, name, value):
    value = np.asarray(value)
    if value.shape != () or value.dtype.kind not in "iu" or not 1 <= int(value) <= _MAX_SENSOR_SIDE:
        raise EventFileError(path, f"stored sensor {name} must be an integer in 1..{_MAX_SENSOR_SIDE} pixels (got {value!r})")
    return int(value)


def _size_from_caller(path, width, height, why):
    if width is None or height is None:
        missing = " and ".join(name for name, value in (("width", width), ("height", height)) if value is None)
        reason = f"{why}: " if why else ""
        raise EventFileError(path, f"{reason}give the sensor {missing} (read_events(path, width=..., height=...))")
    return int(width), int(height)


def _check_agrees(path, file_width, file_height, width, height, where):
    for name, stored, given in (("width", file_width, width), ("height", file_height, height)):
        if given is not None and int(given) != stored:
            raise EventFileError(path, f"sensor {name} {given} given, but {where} says {stored}")


def _event_name(index, line_of):
    """'event 17', or 'event 17 (line 19)' where ``line_of(index)`` gives the line of a text file."""
    return f"event {index}" if line_of is None else f"event {index} (line {line_of(index)})"


def _ecd_line_number(raw, skip_rows, index):
    """1-based line of the ``index``-th event of a text file (skipping blank and comment lines)."""
    seen = -1
    for number, line in enumerate(raw.split(b"\n")[skip_rows:], start=skip_rows + 1):
        if line.split(b"#", 1)[0].strip():
            seen += 1
            if seen == index:
                return number
    return None  # pragma: no cover - index comes from the parsed table


def _quote(data):
    text = data.decode("ascii", errors="replace") if isinstance(data, bytes) else str(data)
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _extension_list(extensions):
    return ", ".join(f"{suffix} ({name})" for suffix, name in extensions.items())
