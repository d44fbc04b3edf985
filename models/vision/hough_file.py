"""Horizon angle of an event file, by the spiking network or the CPU baseline.

``python -m models.hough EVENTS_FILE --estimator snn|cpu --out angles.csv [--plot PNG]
[--cleanup ruler|evidence] [--rate 1khz|20khz] [--engine fast|brian2] [--start S] [--end S]``

Reads any file :func:`plant.event_io.open_events` takes (``.aedat4``, jAER ``.aedat``, Prophesee
``.raw``/``.dat``, Event Camera Dataset ``.txt``, ``.npz``, ``.h5``, ROS ``.bag``/``.db3``/``.mcap``)
chunk by chunk (:mod:`models.vision.hough_stream`: the memory of one chunk plus the estimator's, the
same rows as the whole-array functions; a progress bar on a terminal), optionally only the part
from ``--start`` to ``--end`` seconds after its first event, and writes the 1 kHz estimate as CSV with the columns
``t_us,angle_deg``: for ``cpu`` the full angle in (−180°, 180°] (dark half on the left of the
line's direction), for ``snn`` the line's axial angle in [−90°, 90°) after the network's
200-sample moving average, or with ``--rate 20khz`` its raw read-out, one row per 50 µs step.
``--cleanup evidence`` runs the network with the evidence clean-up
(:class:`models.vision.hough_snn.HoughParameters` ``cleanup_rule``); the network runs on the compiled
kernel (:mod:`models.engine.fast_vision`, the same spikes) unless ``--engine brian2`` asks for Brian2's runtime.
Updates without an estimate (before the first line is seen) hold
``nan``. The CSV and the plot are written to a temporary file and renamed
(:class:`neurodrone_common.atomic.AtomicFile`), so a crash or
``Ctrl-C`` never leaves half a file (nor replaces an older one). Bad files or options give one
line ``error: ...`` on stderr and exit code 2; ``Ctrl-C`` exits with code 130.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import AtomicFile, CommitOnSuccess
from neurodrone_common.cli import ArgumentParser, exit_command

from plant.errors import EventFileError

__all__ = ["main", "estimate", "estimate_stream", "write_angles_csv", "AnglesCsvWriter", "read_angles_csv", "ESTIMATORS",
           "CLEANUP_RULES", "RATES", "ENGINES"]

#: The estimators the command line offers.
ESTIMATORS = ("snn", "cpu")


class UsageError(Exception):
    """Bad input to the command line: printed as one line, exit code 2."""


#: Clean-up rules of the spiking network (``--cleanup``), as :data:`models.vision.hough_snn.CLEANUP_RULES`.
CLEANUP_RULES = ("ruler", "evidence")
#: Output rates (``--rate``): the 1 kHz moving average, or the network's raw 20 kHz read-out.
RATES = ("1khz", "20khz")
#: Engines of the spiking network (``--engine``): the same spikes (tests/test_fast_vision.py).
ENGINES = ("brian2", "fast")


def estimate(events, width, height, estimator, cleanup="ruler", rate="1khz", engine="brian2"):
    """Angle estimate of one recording.

    Parameters
    ----------
    events : numpy.ndarray
        Events of :data:`plant.events.EVENT_DTYPE`, sorted by ``t``.
    width, height : int
        Sensor size (pixels).
    estimator : {"snn", "cpu"}
        Which estimator.
    cleanup : {"ruler", "evidence"}
        The spiking network's clean-up rule (:class:`models.vision.hough_snn.HoughParameters`
        ``cleanup_rule``); ignored by the CPU baseline.
    rate : {"1khz", "20khz"}
        The spiking network's 1 kHz moving average or its raw 20 kHz read-out (one row per 50 µs
        step); the CPU baseline updates at 1 kHz only.
    engine : {"brian2", "fast"}
        Brian2's runtime or the compiled kernel (spike for spike the same, 10-20 times faster).

    Returns
    -------
    t_us : numpy.ndarray of int64
        Times (µs).
    angle_deg : numpy.ndarray
        Full angle (cpu) or axial angle (snn), deg; NaN where there is no estimate.
    """
    if estimator == "cpu":
        if rate != "1khz":
            raise UsageError(f"--rate {rate}: the CPU baseline updates at 1 kHz only")
        from models.vision.hough_cpu import estimate_angles_cpu

        t_us, angle_deg, _ = estimate_angles_cpu(events, width, height)
        return np.asarray(t_us, np.int64), np.asarray(angle_deg, float)
    if estimator == "snn":
        for option, value, choices in (("--cleanup", cleanup, CLEANUP_RULES), ("--rate", rate, RATES),
                                       ("--engine", engine, ENGINES)):
            if value not in choices:
                raise UsageError(f"{option}: must be one of {', '.join(choices)} (got {value!r})")
        try:
            if engine == "fast":
                from models.engine.fast_vision import estimate_angles_fast as run_network
            else:
                from models.vision.hough_snn import estimate_angles_snn as run_network
        except ModuleNotFoundError as missing:
            raise UsageError(f"--estimator snn: the spiking network is not available ({missing})") from None
        if cleanup == "ruler":  # the default network
            t20, raw, t1, smooth = run_network(events, width, height)
        else:
            from models.vision.hough_snn import HoughParameters

            t20, raw, t1, smooth = run_network(events, width, height, params=HoughParameters(cleanup_rule=cleanup))
        t_us, angle_deg = (t20, raw) if rate == "20khz" else (t1, smooth)
        return np.asarray(t_us, np.int64), np.asarray(angle_deg, float)
    raise UsageError(f"--estimator: must be one of {', '.join(ESTIMATORS)} (got {estimator!r})")


def _check_options(estimator, cleanup, rate, engine):
    if estimator == "cpu":
        if rate != "1khz":
            raise UsageError(f"--rate {rate}: the CPU baseline updates at 1 kHz only")
        return
    if estimator != "snn":
        raise UsageError(f"--estimator: must be one of {', '.join(ESTIMATORS)} (got {estimator!r})")
    for option, value, choices in (("--cleanup", cleanup, CLEANUP_RULES), ("--rate", rate, RATES),
                                   ("--engine", engine, ENGINES)):
        if value not in choices:
            raise UsageError(f"{option}: must be one of {', '.join(choices)} (got {value!r})")


def estimate_stream(open_chunks, width, height, estimator, cleanup="ruler", rate="1khz", engine="brian2",
                    progress=None, n_events=None):
    """:func:`estimate` over a recording read chunk by chunk; yields blocks of rows.

    Parameters
    ----------
    open_chunks : callable
        ``open_chunks()`` returns a new iterator over the recording's time-ordered chunks
        (:meth:`plant.event_io.EventStream.chunks`); the spiking network reads them twice.
    width, height, estimator, cleanup, rate, engine
        As :func:`estimate`.
    progress : callable, optional
        ``progress(chunks, n_events)`` wraps the pass that computes (e.g. in a progress bar);
        ``n_events`` may be None.
    n_events : int, optional
        Events of the recording where known (the CPU baseline's bar; the network counts them).

    Yields
    ------
    t_us : numpy.ndarray of int64
    angle_deg : numpy.ndarray
        The rows :func:`estimate` gives for the whole array, in order, block by block.
    """
    _check_options(estimator, cleanup, rate, engine)
    from models.vision import hough_stream

    if estimator == "cpu":
        chunks = open_chunks()
        for t_us, angle_deg, _ in hough_stream.stream_angles_cpu(progress(chunks, n_events) if progress else chunks,
                                                                 width, height):
            yield t_us, angle_deg
        return
    params = None
    if cleanup != "ruler":
        from models.vision.hough_snn import HoughParameters

        params = HoughParameters(cleanup_rule=cleanup)
    try:
        t20, raw, t1, smooth = hough_stream.stream_angles_snn(open_chunks, width, height, params=params, engine=engine,
                                                              progress=progress)
    except ModuleNotFoundError as missing:
        raise UsageError(f"--estimator snn: the spiking network is not available ({missing})") from None
    t_us, angle_deg = (t20, raw) if rate == "20khz" else (t1, smooth)
    yield np.asarray(t_us, np.int64), np.asarray(angle_deg, float)


def _atomic_target(path, suffix=".tmp"):
    """The :class:`neurodrone_common.atomic.AtomicFile` of ``path``, whose folder must exist."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UsageError(f"{path}: folder {folder} does not exist")
    return AtomicFile(path, suffix=suffix, create_folder=False)


def write_angles_csv(path, t_us, angle_deg):
    """Write ``t_us,angle_deg`` rows atomically (:class:`neurodrone_common.atomic.AtomicFile`).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    t_us : array_like of int
        Times (µs).
    angle_deg : array_like of float
        Angles (deg); NaN is written as ``nan``.
    """
    with AnglesCsvWriter(path) as writer:
        writer.write(t_us, angle_deg)


class AnglesCsvWriter(CommitOnSuccess):
    """Write ``t_us,angle_deg`` rows block by block into a temporary file; :meth:`commit` renames it.

    Used as a context manager: leaving the block by an exception (``Ctrl-C`` included) removes
    the temporary file and leaves any older CSV as it was.
    """

    def __init__(self, path):
        self.path = Path(path)
        self._target = _atomic_target(path)
        self._file = self._target.open("w", newline="")
        self._file.write("t_us,angle_deg\n")
        self.n_rows = 0
        self.n_estimates = 0

    def write(self, t_us, angle_deg):
        """Append rows (NaN written as ``nan``)."""
        angle_deg = np.asarray(angle_deg, float)
        self._file.write("".join(f"{t},{a:.4f}\n" if np.isfinite(a) else f"{t},nan\n"
                                 for t, a in zip(np.asarray(t_us, np.int64), angle_deg)))
        self.n_rows += len(angle_deg)
        self.n_estimates += int(np.count_nonzero(np.isfinite(angle_deg)))

    def commit(self):
        """Close the file and rename it onto the target (:meth:`neurodrone_common.atomic.AtomicFile.commit`)."""
        self._target.commit()

    def abort(self):
        """Drop the temporary file; an older CSV is left as it was."""
        self._target.abort()


def read_angles_csv(path):
    """Read a CSV written by :func:`write_angles_csv`: (t_us int64, angle_deg float)."""
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="ascii")
    data = np.atleast_1d(data)
    if data.dtype.names != ("t_us", "angle_deg"):
        raise ValueError(f"{path}: columns must be t_us,angle_deg (got {data.dtype.names})")
    return data["t_us"].astype(np.int64), data["angle_deg"].astype(float)


def plot_angles(path, t_us, angle_deg, estimator, truth_t_us=None, truth_deg=None, title=None):
    """Plot the estimate (and the true angle when known) to an image file, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from plant.angles import wrap_axial, wrap_full

    t0 = int(t_us[0]) if len(t_us) else 0
    fig, ax = plt.subplots(figsize=(9, 4))
    if truth_t_us is not None and len(truth_t_us):
        wrap = wrap_axial if estimator == "snn" else wrap_full
        ax.plot((np.asarray(truth_t_us) - t0) / 1e3, wrap(truth_deg), ".", ms=1.5, color="0.6", label="true angle")
    ax.plot((np.asarray(t_us) - t0) / 1e3, angle_deg, ".", ms=2, label=f"{estimator} estimate")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("axial angle (deg)" if estimator == "snn" else "full angle (deg)")
    ax.set_ylim(*((-90, 90) if estimator == "snn" else (-180, 180)))
    ax.set_title(title or "")
    ax.legend(loc="upper right", markerscale=4)
    fig.tight_layout()
    try:
        with _atomic_target(path, suffix=Path(path).suffix) as target:
            fig.savefig(target.temporary, dpi=110)
    finally:
        plt.close(fig)


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number of pixels (got {text!r})") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 pixel (got {value})")
    return value


def build_parser():
    """The command line's argument parser."""
    parser = ArgumentParser(prog="python -m models.hough", description=__doc__.split("\n\n")[0])
    parser.add_argument("events_file", metavar="EVENTS_FILE", help="event file (.aedat4, .txt, .npz, .h5)")
    parser.add_argument("--estimator", required=True, choices=ESTIMATORS, help="spiking network or CPU baseline")
    parser.add_argument("--out", required=True, metavar="CSV", help="output CSV (t_us,angle_deg)")
    parser.add_argument("--plot", metavar="PNG", help="also draw the estimate (and the true angle, if the file has it)")
    parser.add_argument("--cleanup", choices=CLEANUP_RULES, default="ruler",
                        help="spiking network: clean-up rule (ruler: the paper-sized network; evidence: the angle "
                             "with the most votes, a more accurate raw read-out at 17x the synapses); default ruler")
    parser.add_argument("--rate", choices=RATES, default="1khz",
                        help="spiking network: the 1 kHz moving average (default) or the raw 20 kHz read-out")
    parser.add_argument("--engine", choices=ENGINES, default="fast",
                        help="spiking network: the compiled kernel (default; the same spikes, 10-20x faster) or "
                             "Brian2's runtime")
    parser.add_argument("--width", type=_positive_int, help="sensor width (pixels), for files that do not store it")
    parser.add_argument("--height", type=_positive_int, help="sensor height (pixels), for files that do not store it")
    parser.add_argument("--start", type=_seconds, metavar="S",
                        help="take the recording from S seconds after its first event (default: its start)")
    parser.add_argument("--end", type=_seconds, metavar="S",
                        help="take the recording until S seconds after its first event (default: its end)")
    return parser


def _seconds(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds (got {text!r})") from None
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0 (got {text!r})")
    return value


#: Events from which a progress bar is shown (on a terminal only).
PROGRESS_MIN_EVENTS = 5_000_000


def _progress_bar(label):
    """``progress(chunks, n_events)``: the chunks, counted on a tqdm bar on stderr when it is a terminal."""
    def progress(chunks, n_events):
        if n_events is not None and n_events < PROGRESS_MIN_EVENTS:
            return chunks
        from tqdm import tqdm

        def counted():
            with tqdm(total=n_events, unit="ev", unit_scale=True, desc=label, disable=None, leave=False) as bar:
                for chunk in chunks:
                    bar.update(len(chunk))
                    yield chunk
        return counted()
    return progress


def main(argv=None):
    """Run the command line; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        from plant.event_io import open_events

        out = Path(args.out)
        if out.is_dir():
            raise UsageError(f"--out {out}: is a folder, expected a CSV file name")
        if args.plot and Path(args.plot).is_dir():
            raise UsageError(f"--plot {args.plot}: is a folder, expected an image file name")
        for option, target in (("--out", out), ("--plot", Path(args.plot) if args.plot else None)):
            if target is not None and not (target.parent if str(target.parent) else Path(".")).is_dir():
                raise UsageError(f"{option} {target}: folder {target.parent} does not exist")
        if args.start is not None and args.end is not None and args.end <= args.start:
            raise UsageError(f"--end {args.end:g} s must be after --start {args.start:g} s")
        _check_options(args.estimator, args.cleanup, args.rate, args.engine)
        stream = open_events(args.events_file, width=args.width, height=args.height)
        first = next(iter(stream.chunks(chunk_events=1)), None)
        if first is None:
            raise UsageError(f"{args.events_file}: has no events")
        t_first = int(first["t"][0])
        start_us = None if args.start is None else t_first + int(round(args.start * 1e6))
        end_us = None if args.end is None else t_first + int(round(args.end * 1e6))
        if start_us is not None or end_us is not None:
            if next(iter(stream.chunks(start_us, end_us, chunk_events=1)), None) is None:
                raise UsageError(f"{args.events_file}: has no events from --start {args.start or 0:g} s "
                                 f"to --end {'its end' if args.end is None else f'{args.end:g} s'}")

        def open_chunks():
            return stream.chunks(start_us, end_us)

        kept_t, kept_angle = [], []
        with AnglesCsvWriter(out) as writer:
            for t_us, angle_deg in estimate_stream(open_chunks, stream.width, stream.height, args.estimator,
                                                   cleanup=args.cleanup, rate=args.rate, engine=args.engine,
                                                   progress=_progress_bar(Path(args.events_file).name),
                                                   n_events=stream.n_events if start_us is None and end_us is None else None):
                writer.write(t_us, angle_deg)
                if args.plot:
                    kept_t.append(t_us)
                    kept_angle.append(angle_deg)
        if args.plot:
            t_us, angle_deg = (np.concatenate(kept_t), np.concatenate(kept_angle)) if kept_t else (np.zeros(0, np.int64), np.zeros(0))
            plot_angles(args.plot, t_us, angle_deg, args.estimator, stream.angle_t_us, stream.angle_deg,
                        title=Path(args.events_file).name)
    except (UsageError, EventFileError) as problem:
        sys.stderr.write(f"error: {problem}\n")
        return 2
    except (ValueError, OSError) as problem:
        sys.stderr.write(f"error: {args.events_file}: {problem}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"error: interrupted: {args.out} not written\n")
        return 130
    rate = "20 kHz" if args.rate == "20khz" else "1 kHz"
    what = args.estimator if args.estimator == "cpu" else f"{args.estimator}, {args.cleanup} clean-up"
    print(f"{args.out}: {writer.n_rows} rows at {rate}, {writer.n_estimates} with an estimate ({what})")
    return 0


if __name__ == "__main__":
    exit_command(main())
