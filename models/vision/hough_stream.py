"""Both horizon estimators over a recording read chunk by chunk, in bounded memory.

The whole-array functions (:func:`models.vision.hough_cpu.estimate_angles_cpu`,
:func:`models.vision.hough_snn.estimate_angles_snn`, :func:`models.engine.fast_vision.estimate_angles_fast`)
take every event at once; the functions here take a function that opens the recording's chunks
(time-ordered :data:`plant.events.EVENT_DTYPE` arrays, :meth:`plant.event_io.EventStream.chunks`)
and hold only the events of the chunk being fed, so a recording of any length runs in the memory
of one chunk plus the estimator's state. Their outputs are the whole-array functions' outputs,
row for row (tests/test_hough_stream.py):

* CPU baseline: the same 1 ms update grid (from the first event's time rounded down to the
  period, to the last event's time rounded up), each update given the events of its period; the
  rows come out chunk by chunk.
* Spiking network (Brian2 or the compiled kernel): a first pass over the chunks finds the first
  and last times, which fix the network's step 0 and the number of steps; the second pass feeds
  each 1 ms period's events from a ``network_operation`` during one ``run()`` (Brian2), or
  before each period is computed (compiled kernel), exactly as the whole-array functions do.
  Its output (one value per 50 µs step) is kept: 16 bytes a step, 0.3 GB an hour.
"""

import numpy as np

from plant.events import EVENT_DTYPE, empty_events

__all__ = ["scan_chunks", "stream_angles_cpu", "stream_angles_snn", "ChunkFeeder"]


def scan_chunks(chunks):
    """Count the events and find the first and last times of a chunk iterator.

    Returns
    -------
    n_events : int
    t_first_us, t_last_us : int or None
        None when there are no events.
    """
    n, first, last = 0, None, None
    for chunk in chunks:
        if len(chunk) == 0:
            continue
        if first is None:
            first = int(chunk["t"][0])
        last = int(chunk["t"][-1])
        n += len(chunk)
    return n, first, last


class ChunkFeeder:
    """Hands out the events before or up to a time from a chunk iterator, reading chunks as needed
    and keeping only the events not yet handed out.

    Parameters
    ----------
    chunks : iterator of numpy.ndarray
        Time-ordered :data:`plant.events.EVENT_DTYPE` chunks.
    """

    def __init__(self, chunks):
        self._chunks = iter(chunks)
        self._buffer = empty_events()
        # the buffer's times, contiguous: a search in a field of a structured array copies it
        self._t = np.zeros(0, np.int64)
        self._start = 0  # the first event not yet handed out
        self.exhausted = False
        #: Time of the last event read so far (µs), None before any.
        self.last_t_us = None
        #: Time of the first event of the recording (µs), None before any.
        self.first_t_us = None

    @property
    def pending(self):
        """Events read but not yet handed out."""
        return len(self._buffer) - self._start

    def fill(self):
        """Read the next non-empty chunk into the buffer; False when there is none."""
        for chunk in self._chunks:
            if len(chunk):
                chunk = np.asarray(chunk, EVENT_DTYPE)
                rest = self._buffer[self._start:]
                self._buffer = np.concatenate([rest, chunk]) if len(rest) else chunk
                self._t = np.ascontiguousarray(self._buffer["t"])
                self._start = 0
                if self.first_t_us is None:
                    self.first_t_us = int(chunk["t"][0])
                self.last_t_us = int(chunk["t"][-1])
                return True
        self.exhausted = True
        return False

    def _take(self, t_us, side):
        split = max(int(np.searchsorted(self._t, t_us, side=side)), self._start)
        taken = self._buffer[self._start:split]
        self._start = split
        return taken

    def take_before(self, t_us):
        """The buffered events with ``t < t_us`` (the caller has read far enough)."""
        return self._take(t_us, "left")

    def take_through(self, t_us):
        """All events with ``t <= t_us`` not yet handed out, reading chunks until past ``t_us``."""
        while not self.exhausted and (self.last_t_us is None or self.last_t_us <= t_us):
            self.fill()
        return self._take(t_us, "right")


def stream_angles_cpu(chunks, width, height, params=None):
    """The CPU baseline over chunks; yields its rows as they are computed.

    Parameters
    ----------
    chunks : iterable of numpy.ndarray
        Time-ordered :data:`plant.events.EVENT_DTYPE` chunks of one recording.
    width, height : int
        Sensor size (pixels).
    params : models.vision.hough_cpu.CpuHoughParameters, optional

    Yields
    ------
    t_us : numpy.ndarray of int64
        Update times (µs), as :func:`models.vision.hough_cpu.run_cpu_estimator`'s grid: every period
        from the first event's time rounded down to the period, to the last event's time
        rounded up.
    angle_deg, rate_deg_s : numpy.ndarray
        As :func:`models.vision.hough_cpu.estimate_angles_cpu` (NaN before the first measurement).
    """
    from models.vision.hough_cpu import cpu_estimator

    estimator = cpu_estimator(width, height, params)  # the engine of params.engine (compiled by default)
    period = estimator.params.update_period_us
    feeder = ChunkFeeder(chunks)
    if not feeder.fill():
        return
    next_update = (feeder.first_t_us // period) * period + period
    while True:
        more = feeder.fill()
        # with more to come, the updates whose period is wholly read; at the end, all of them
        last_update = feeder.last_t_us if more else -(-(feeder.last_t_us + 1) // period) * period
        rows_t, rows_angle, rows_rate = [], [], []
        while next_update <= last_update:
            angle, rate = estimator.update(feeder.take_before(next_update), next_update)
            rows_t.append(next_update)
            rows_angle.append(np.nan if angle is None else angle)
            rows_rate.append(np.nan if rate is None else rate)
            next_update += period
        if rows_t:
            yield np.asarray(rows_t, np.int64), np.asarray(rows_angle, float), np.asarray(rows_rate, float)
        if not more:
            return


def stream_angles_snn(open_chunks, width, height, params=None, engine="brian2", progress=None):
    """The spiking network over a recording read twice chunk by chunk (a scan, then the run).

    Parameters
    ----------
    open_chunks : callable
        ``open_chunks()`` returns a new iterator over the recording's time-ordered chunks.
    width, height : int
        Sensor size (pixels).
    params : models.vision.hough_snn.HoughParameters, optional
    engine : {"brian2", "fast"}
        Brian2's runtime or the compiled kernel (:mod:`models.engine.fast_vision`).
    progress : callable, optional
        ``progress(n_events)`` wraps the second pass's chunk iterator (e.g. a progress bar).

    Returns
    -------
    t_us_20khz, raw_angle_deg, t_us_1khz, smoothed_angle_deg : numpy.ndarray
        As :func:`models.vision.hough_snn.estimate_angles_snn`.
    """
    from models.vision.hough_readout import plan_recording, recording_outputs
    from models.vision.hough_snn import SpikingHoughNetwork

    n_events, t_first, t_last = scan_chunks(open_chunks())
    if engine == "fast":
        from models.engine.fast_vision import FastHoughNetwork as network_class
    else:
        network_class = SpikingHoughNetwork
    network = network_class(width=width, height=height, params=params)
    if n_events == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, np.zeros(0), empty.copy(), np.zeros(0)
    n_steps, _ = plan_recording(network, t_first, t_last)
    p = network.params
    dt_us, period, t0_us = int(p.dt_us), p.feed_period_steps, network.t0_us
    chunks = open_chunks()
    feeder = ChunkFeeder(progress(chunks, n_events) if progress else chunks)

    def events_of_feed(k):
        # step = ceil((t - t0) / dt) < (k + 1)·period  <=>  t <= t0 + ((k + 1)·period - 1)·dt
        return feeder.take_through(t0_us + ((k + 1) * period - 1) * dt_us)

    network.run_feeds(n_steps, events_of_feed)
    return recording_outputs(network)
