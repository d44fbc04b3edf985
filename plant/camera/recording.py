"""The disk spinning in front of the still drone, recorded; and the command line ``python -m plant.camera``.

Command line::

    python -m plant.camera --speed DEG_PER_S --duration S --out FILE [--seed N] [--plot PNG]
"""

import math
import sys
from pathlib import Path

import numpy as np

from neurodrone_common.atomic import atomic_write
from neurodrone_common.cli import ArgumentParser
from plant.angles import wrap_full
from plant.camera.parameters import CameraParameters
from plant.camera.sensor import EventCamera
from plant.errors import ParameterError, PlantError
from plant.events import concatenate_events

__all__ = ["record_spinning_disk", "spinning_disk_chunks", "spinning_disk_angle_deg", "plot_recording", "main",
           "RECORD_SAMPLE_US", "RECORD_CHUNK_US", "PLOT_FRAME_US"]

#: Sample spacing of the disk trajectory in :func:`record_spinning_disk`, µs (the 1 kHz rate of
#: the closed loop and of the ground truth).
RECORD_SAMPLE_US = 1000
#: Length of the calls :func:`record_spinning_disk` makes, µs (bounds the memory of one call).
RECORD_CHUNK_US = 100_000


def spinning_disk_angle_deg(speed_deg_s, t_us):
    """Seen horizon angle of a disk turning at constant speed from 0° at t = 0, degrees."""
    return wrap_full(speed_deg_s * np.asarray(t_us, dtype=float) * 1e-6)


def record_spinning_disk(speed_deg_s, duration_s, seed=0, params=None, spin_up_s=0.0):
    """Record the disk spinning at constant speed in front of the still drone.

    Parameters
    ----------
    speed_deg_s : float
        Disk speed, degrees per second (positive: counter-clockwise as seen on screen).
    duration_s : float
        Length of the recording, s (> 0).
    seed : int, optional
        Seed of the camera (thresholds and noise).
    params : CameraParameters, optional
        Sensor model; default :class:`CameraParameters` ().
    spin_up_s : float, optional
        Time the camera already watches the spinning disk before the recording starts, s; its
        events are discarded (so the recording starts in steady state, refractory backlogs
        included).

    Returns
    -------
    events : numpy.ndarray
        Events (:data:`plant.events.EVENT_DTYPE`) with ``t`` in ``[0, duration_s·1e6)`` µs.
    angle_t_us : numpy.ndarray
        Times of the true horizon angle, every :data:`RECORD_SAMPLE_US` µs from 0 to the end (int64).
    angle_deg : numpy.ndarray
        True seen horizon angle at those times, degrees (0 at t = 0).
    """
    chunks, angle_t_us, angle_deg = spinning_disk_chunks(speed_deg_s, duration_s, seed, params, spin_up_s)
    return concatenate_events(list(chunks)), angle_t_us, angle_deg


def spinning_disk_chunks(speed_deg_s, duration_s, seed=0, params=None, spin_up_s=0.0):
    """:func:`record_spinning_disk` chunk by chunk: the events of each :data:`RECORD_CHUNK_US`.

    Returns
    -------
    chunks : iterator of numpy.ndarray
        The events, one :data:`RECORD_CHUNK_US` of the recording at a time (concatenated: the
        events of :func:`record_spinning_disk`); computed as they are taken.
    angle_t_us, angle_deg : numpy.ndarray
        As :func:`record_spinning_disk`.
    """
    for name, value in (("speed_deg_s", speed_deg_s), ("duration_s", duration_s), ("spin_up_s", spin_up_s)):
        if not (isinstance(value, (int, float, np.number)) and math.isfinite(value)):
            raise ParameterError(f"record_spinning_disk.{name}: must be a finite number (got {value!r})")
    if duration_s <= 0:
        raise ParameterError(f"record_spinning_disk.duration_s: must be > 0 s (got {duration_s!r})")
    if spin_up_s < 0:
        raise ParameterError(f"record_spinning_disk.spin_up_s: must be >= 0 s (got {spin_up_s!r})")
    max_speed = 180.0 / (RECORD_SAMPLE_US * 1e-6)
    if abs(speed_deg_s) >= max_speed:
        raise ParameterError(
            f"record_spinning_disk.speed_deg_s: must be below {max_speed:g} °/s in magnitude "
            f"(less than 180° per {RECORD_SAMPLE_US} µs sample; got {speed_deg_s!r})"
        )
    camera = EventCamera(params=params, seed=seed)
    start_us = -int(round(spin_up_s * 1e6 / RECORD_SAMPLE_US)) * RECORD_SAMPLE_US
    end_us = int(math.ceil(duration_s * 1e6))
    sample_t = np.arange(start_us, end_us, RECORD_SAMPLE_US, dtype=np.int64)
    sample_t = np.append(sample_t, end_us)

    def chunks():
        chunk_start = 0
        while chunk_start < len(sample_t) - 1:
            chunk_stop = min(chunk_start + RECORD_CHUNK_US // RECORD_SAMPLE_US, len(sample_t) - 1)
            times = sample_t[chunk_start:chunk_stop + 1]
            events = camera.events_until(times, spinning_disk_angle_deg(speed_deg_s, times))
            yield events[events["t"] >= 0]
            chunk_start = chunk_stop

    angle_t_us = sample_t[sample_t >= 0]
    return chunks(), angle_t_us, spinning_disk_angle_deg(speed_deg_s, angle_t_us)


# ----------------------------------------------------------------------------------------------
# Command line


def _build_parser():
    parser = ArgumentParser(
        prog="python -m plant.camera",
        description="Record the event camera watching the disk spin at constant speed in front of the still drone.",
    )
    parser.add_argument("--speed", type=float, required=True, metavar="DEG_PER_S", help="disk speed, °/s")
    parser.add_argument("--duration", type=float, required=True, metavar="S", help="length of the recording, s")
    parser.add_argument("--out", required=True, metavar="FILE", help="output file, .npz or .h5")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="seed of thresholds and noise (default 0)")
    parser.add_argument("--spin-up", type=float, default=0.0, metavar="S",
                        help="time the camera watches before the recording starts, s (default 0)")
    parser.add_argument("--plot", metavar="PNG", help="also draw an event frame and the angle trace")
    return parser


#: Length of the event frame of ``--plot``, µs.
PLOT_FRAME_US = 3000


def plot_recording(path, events, width, height, angle_t_us, angle_deg, frame_window_us=PLOT_FRAME_US, n_events=None):
    """Draw an event frame (the last ``frame_window_us`` of events) and the angle trace; write atomically.

    ``n_events`` (default ``len(events)``) is the count shown in the title, for a caller that
    passes only the last frame's events.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    figure, (frame_axes, trace_axes) = plt.subplots(1, 2, figsize=(11, 4))
    frame = np.zeros((height, width))
    if len(events):
        window = events[events["t"] >= events["t"][-1] - frame_window_us]
        np.add.at(frame, (window["y"], window["x"]), np.where(window["p"] == 1, 1.0, -1.0))
    limit = max(1.0, np.abs(frame).max())
    image = frame_axes.imshow(frame, cmap="bwr", vmin=-limit, vmax=limit, origin="upper")
    frame_axes.set_title(f"events of the last {frame_window_us / 1000:g} ms (red ON, blue OFF)")
    frame_axes.set_xlabel("x (column)")
    frame_axes.set_ylabel("y (row)")
    figure.colorbar(image, ax=frame_axes, label="ON − OFF count")
    trace_axes.plot(np.asarray(angle_t_us) * 1e-6, angle_deg, lw=1)
    trace_axes.set_xlabel("time (s)")
    trace_axes.set_ylabel("seen horizon angle (°)")
    trace_axes.set_title(f"{len(events) if n_events is None else n_events:,} events")
    figure.tight_layout()
    try:
        atomic_write(path, lambda file: figure.savefig(file, format="png", dpi=100))
    finally:
        plt.close(figure)


def main(argv=None):
    """Command line: record the spinning disk and write the events; returns the exit code."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    from plant.event_io import WRITE_EXTENSIONS

    out = Path(args.out)
    problems = []
    if out.suffix.lower() not in WRITE_EXTENSIONS or out.suffix.lower() == ".aedat4":
        # AEDAT4 holds no ground-truth angle, which the recording carries
        problems.append(f"--out {args.out}: extension must be one of .h5, .hdf5, .npz")
    elif not out.parent.is_dir() and str(out.parent) not in ("", "."):
        problems.append(f"--out {args.out}: folder {out.parent} does not exist")
    if args.plot is not None:
        plot = Path(args.plot)
        if plot.suffix.lower() != ".png":
            problems.append(f"--plot {args.plot}: must end in .png")
        elif not plot.parent.is_dir() and str(plot.parent) not in ("", "."):
            problems.append(f"--plot {args.plot}: folder {plot.parent} does not exist")
    if problems:
        print(f"error: {problems[0]}", file=sys.stderr)
        return 2
    try:
        chunks, angle_t_us, angle_deg = spinning_disk_chunks(args.speed, args.duration, seed=args.seed,
                                                             spin_up_s=args.spin_up)
    except ParameterError as error:
        message = str(error).replace("record_spinning_disk.speed_deg_s", "--speed")
        message = message.replace("record_spinning_disk.duration_s", "--duration")
        message = message.replace("record_spinning_disk.spin_up_s", "--spin-up")
        message = message.replace("EventCamera.seed", "--seed")
        print(f"error: {message}", file=sys.stderr)
        return 2
    params = CameraParameters()
    try:
        from plant.event_io import open_writer

        tail = concatenate_events([])
        # the events go to the file a chunk at a time; the plot needs only the last frame's
        with open_writer(out, params.width, params.height, angle_t_us=angle_t_us, angle_deg=angle_deg) as writer:
            for chunk in chunks:
                writer.write(chunk)
                if args.plot is not None and len(chunk):
                    tail = concatenate_events([tail, chunk])
                    tail = tail[tail["t"] >= tail["t"][-1] - PLOT_FRAME_US]
        if args.plot is not None:
            plot_recording(args.plot, tail, params.width, params.height, angle_t_us, angle_deg,
                           frame_window_us=PLOT_FRAME_US, n_events=writer.n_events)
    except (OSError, PlantError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"error: interrupted: {out} not written", file=sys.stderr)
        return 130
    rate = writer.n_events / args.duration
    print(f"{writer.n_events:,} events in {args.duration:g} s ({rate / 1e6:.3f} M events/s) -> {out}")
    return 0

