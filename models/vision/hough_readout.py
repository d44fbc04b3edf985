"""The spiking Hough network's output, read from its memory layer, and the run of a whole recording.

:class:`MemoryReadout` turns the memory's spikes into the raw 20 kHz estimate (one axial angle per
step), its 1 kHz doubled-angle moving average and the closed loop's current values; any engine
that provides the memory's spikes (``memory_spikes``) and the step (``current_step``) inherits
them: Brian2's :class:`models.vision.hough_snn.SpikingHoughNetwork` and the compiled
:class:`models.engine.fast_vision.FastHoughNetwork`.

:func:`plan_recording` and :func:`run_recording` run a recording through either engine the same
way (step 0 at the first event's step, 1 ms feeds, until the last event's estimate is ready,
rounded up to a whole output period), for the whole-array functions and the chunked stream alike.
"""

import numpy as np

from models.vision import hough_geometry as geometry
from models.vision.hough_parameters import HoughNetworkError

__all__ = ["MemoryReadout", "check_events", "plan_recording", "run_recording", "recording_outputs"]


def check_events(events, where):
    """Refuse anything but an event array with fields x, y, t (:class:`HoughNetworkError`)."""
    names = getattr(getattr(events, "dtype", None), "names", None) or ()
    missing = [n for n in ("x", "y", "t") if n not in names]
    if missing:
        raise HoughNetworkError(
            f"{where}.events: must be an event array with fields x, y, t (missing {', '.join(missing)})")


class MemoryReadout:
    """The outputs of the spiking Hough network, from the memory layer's spikes.

    A subclass provides ``params`` (:class:`models.vision.hough_parameters.HoughParameters`),
    ``n_angles``, ``dt_us``, ``t0_us``, ``current_step``, ``monitors["memory"]`` (or its own
    :meth:`memory_spikes`) and sets ``_output_history`` and ``_dropped_output``.
    """

    #: Memory spikes the Brian2 monitor holds before :meth:`forget_old_output` drops the older ones
    #: [chosen: 4096 (48 KiB); the moving average needs the last ``moving_average_samples``, and a
    #: drop every 4096 spikes (0.2 s at one a step) costs nothing next to the run].
    OUTPUT_KEPT_MAX = 4096

    def keep_output_history(self, keep=True):
        """Keep every memory spike of the run (the default: :meth:`raw_output` reads them), or,
        ``keep=False``, only the last ``moving_average_samples`` that :meth:`smoothed_angle_deg` and
        :meth:`latest_angle_deg` read (a run of any length in bounded memory; the closed loop's choice).
        """
        self._output_history = bool(keep)

    @property
    def dropped_output_spikes(self):
        """Memory spikes dropped since the last :meth:`reset` (0 while the history is kept)."""
        return self._dropped_output

    def forget_old_output(self):
        """Without the history (:meth:`keep_output_history`): once the memory's monitor holds
        :data:`OUTPUT_KEPT_MAX` spikes, drop all but the last ``moving_average_samples``. Call it
        between two steps (a closed loop: at each tick); the outputs read from the last spikes are
        unchanged.
        """
        if self._output_history:
            return
        monitor = self.monitors["memory"]
        n_now = int(monitor.variables["N"].get_value().item())
        if n_now < self.OUTPUT_KEPT_MAX:
            return
        keep = min(int(self.params.moving_average_samples), n_now)
        for name in ("i", "t"):
            values = monitor.variables[name].get_value()
            values[:keep] = values[n_now - keep:n_now].copy()
        monitor.resize(keep)  # a smaller view of the same buffer: no reallocation when it refills
        monitor.variables["N"].get_value()[...] = keep
        self._dropped_output += n_now - keep

    def _require_output_history(self, caller):
        dropped = self.dropped_output_spikes
        if dropped:
            raise HoughNetworkError(
                f"{caller}: {dropped} memory spikes of this run were dropped (bounded run, "
                f"keep_output_history(False)); call keep_output_history() before the run to read them")

    def memory_spikes(self):
        """(neuron indices, network steps) of the memory layer's spikes kept so far, in time order."""
        monitor = self.monitors["memory"]
        index = monitor.variables["i"].get_value()
        t = monitor.variables["t"].get_value()
        return index, np.rint(np.asarray(t) / (self.dt_us * 1e-6)).astype(np.int64)

    def latest_angle_deg(self):
        """The memory's newest output as an axial angle (°), or None before any."""
        index, _ = self.memory_spikes()
        if len(index) == 0:
            return None
        return float(geometry.angle_index_to_deg(int(index[-1]), self.n_angles))

    def smoothed_angle_deg(self):
        """Doubled-angle mean (°) of the raw estimates of the last ``moving_average_samples`` steps.

        Reads the steps computed so far (inside a network operation at step k: steps before k).
        None before the first output.
        """
        index, steps = self.memory_spikes()
        if len(index) == 0:
            return None
        n = self.params.moving_average_samples
        recent = slice(max(len(index) - n, 0), len(index))
        keep = steps[recent] >= self.current_step - n
        if not np.any(keep):
            return None
        return geometry.doubled_angle_mean(geometry.angle_index_to_deg(index[recent][keep], self.n_angles))

    def raw_output(self):
        """The raw 20 kHz estimate of every step computed so far.

        Returns
        -------
        t_us : numpy.ndarray
            ``t0_us + (n + 1)·dt`` for step n (µs, int64): when its result is ready.
        angle_deg : numpy.ndarray
            The memory's spiking index of step n as an axial angle (°, [-90°, 90°)); NaN where no
            memory neuron fired (before the first input).

        Raises
        ------
        HoughNetworkError
            When spikes of the run were dropped (:meth:`keep_output_history` ``(False)``).
        """
        self._require_output_history("SpikingHoughNetwork.raw_output")
        n_steps = self.current_step
        index, steps = self.memory_spikes()
        angle = np.full(n_steps, np.nan)
        inside = steps < n_steps
        angle[steps[inside]] = geometry.angle_index_to_deg(index[inside], self.n_angles)
        t_us = self.t0_us + (np.arange(n_steps, dtype=np.int64) + 1) * int(self.dt_us)
        return t_us, angle

    def smoothed_output(self):
        """The 1 kHz output: 200-sample doubled-angle moving average of :meth:`raw_output`, every 20 steps.

        Returns
        -------
        t_us : numpy.ndarray
            ``t0_us + 20(j+1)·dt`` (µs, int64), the end of the window's last step.
        angle_deg : numpy.ndarray
            Average (°, [-90°, 90°)); NaN where the window has no estimate.
        """
        _, raw = self.raw_output()
        stride = self.params.output_stride_steps
        smooth = geometry.doubled_angle_moving_average(raw, self.params.moving_average_samples, stride)
        t_us = self.t0_us + (np.arange(len(smooth), dtype=np.int64) + 1) * stride * int(self.dt_us)
        return t_us, smooth


def plan_recording(network, t_first_us, t_last_us):
    """Reset ``network`` to the step of ``t_first_us`` and plan the run of a recording.

    Parameters
    ----------
    network : SpikingHoughNetwork
        The network that will run the recording (any engine).
    t_first_us, t_last_us : int
        The recording's first and last event times (µs).

    Returns
    -------
    n_steps, n_feeds : int
        Steps to run (until the last event's estimate is ready, ``N_LAYERS`` + 1 steps after its
        step, rounded up to a whole output period) and feeds of ``feed_period_steps`` each.
    """
    p = network.params
    network.reset(t0_us=(int(t_first_us) // p.dt_us) * p.dt_us)
    last_step = int(network.event_steps(np.array([int(t_last_us)]))[0])
    stride = p.output_stride_steps
    n_steps = last_step + network.N_LAYERS + 1
    n_steps = -(-n_steps // stride) * stride
    return n_steps, -(-n_steps // p.feed_period_steps)


def recording_outputs(network):
    """``(t_us_20khz, raw_angle_deg, t_us_1khz, smoothed_angle_deg)`` of the steps computed."""
    t20, raw = network.raw_output()
    t1, smooth = network.smoothed_output()
    return t20, raw, t1, smooth


def run_recording(network, events, caller):
    """Run a whole recording through ``network`` (reset first), 1 ms of events per feed.

    Parameters
    ----------
    network : SpikingHoughNetwork
        Any engine; its ``run_feeds`` computes the steps.
    events : numpy.ndarray
        Events (:data:`plant.events.EVENT_DTYPE`) sorted by time.
    caller : str
        Name used in error messages.

    Returns
    -------
    t_us_20khz, raw_angle_deg, t_us_1khz, smoothed_angle_deg : numpy.ndarray
        As :func:`models.vision.hough_snn.estimate_angles_snn`.
    """
    if len(events) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, np.zeros(0), empty.copy(), np.zeros(0)
    t = np.asarray(events["t"], dtype=np.int64)
    if np.any(np.diff(t) < 0):
        raise HoughNetworkError(f"{caller}.events: must be sorted by t (found a decreasing time)")
    n_steps, n_feeds = plan_recording(network, t[0], t[-1])
    period = network.params.feed_period_steps
    bounds = np.searchsorted(network.event_steps(t), np.arange(n_feeds + 1) * period, side="left")
    network.run_feeds(n_steps, lambda k: events[bounds[k]:bounds[k + 1]])
    return recording_outputs(network)
