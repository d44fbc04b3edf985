"""The closed loop's vision paths and controllers: small adapters with one interface each.

* ``vision.observe(events, t_end_us, seen_deg_at_t_end)`` after the camera's millisecond;
* ``vision.read(t_us) -> (error_deg or None, rate_deg_s or None)`` at the tick;
* ``vision.latencies() -> dict``;
* ``controller.command(error_deg, rate_deg_s) -> u``.

:class:`CpuVisionPath` (events over USB to the host's event Hough + Kalman),
:class:`SpikingVisionPath` (events over AER to the spiking Hough network, smoothed to 1 kHz),
:class:`EncoderFeedbackPath` (no vision: the reference minus the drone's encoder) and the
adapters of the CPU PD and the spiking PD. :mod:`models.loop.closed_loop` describes the loop.
"""

import math
from array import array

import numpy as np

from models.loop.config import (ENCODER_RATE_WINDOW_S, LOOP_PERIOD_US, SNN_RATE_SPAN_MS, SNN_RATES,
                                ClosedLoopConfigError)
from models.loop.encoder_window import FULL, RATE, observe_window
from models.loop import rate_readings
from models.loop.rate_readings import AxialUnwrapper, FiniteDifference
from plant.angles import wrap_axial_float, wrap_full_float

__all__ = ["CpuVisionPath", "SpikingVisionPath", "EncoderFeedbackPath", "PdControllerAdapter", "SpikingPdAdapter"]


class CpuVisionPath:
    """Events over USB to the host, the CPU event-Hough + Kalman estimator every 1 ms.

    Parameters
    ----------
    estimator : object
        ``update(events, t_now_us) -> (angle_deg or None, rate_deg_s or None)``, e.g.
        :class:`models.vision.hough_cpu.CpuHoughEstimator`; called once per millisecond with the events
        that reached the host since the last call and ``t_now_us`` = the newest time those events
        can have (host time minus the USB latency).
    usb_latency_us : int
        Camera → host latency (µs).
    processing_us : int
        Time one update takes (µs); its result is read by the first tick at or after it is done.
    """

    def __init__(self, estimator, usb_latency_us, processing_us):
        from plant.events import EVENT_DTYPE

        self.estimator = estimator
        self.usb_latency_us = int(usb_latency_us)
        self.processing_us = int(processing_us)
        self._pending = np.zeros(0, dtype=EVENT_DTYPE)
        self._outputs = []  # (ready_us, angle, rate), in ready order
        self._latest = (None, None)
        self._delivery_sum_us = 0.0
        self._delivered = 0
        self._updates = 0
        self._t_end_us = 0
        # starvation counters (models.loop.starvation): per update whether it fused a measurement, the
        # data time of the last one that did, and per tick the age of the estimate read
        self._fresh = array("b")  # 8 bits a tick (the counters are the result's size, no Python objects)
        self._fresh_unknown = False  # an update whose estimator does not say
        self._last_evidence_us = None
        self._latest_age_ms = math.inf
        self._ages = array("d")

    def observe(self, events, t_end_us, seen_deg=None):
        """Queue the millisecond's events and run the host's update at host time ``t_end_us``."""
        if len(events):
            self._pending = _joined(self._pending, events) if len(self._pending) else events
        data_time_us = int(t_end_us) - self.usb_latency_us
        # the estimator takes the events with t < t_now_us (models.vision.hough_cpu)
        n_arrived = int(np.searchsorted(self._pending["t"], data_time_us, side="left"))
        arrived, self._pending = self._pending[:n_arrived], self._pending[n_arrived:]
        if n_arrived:
            self._delivery_sum_us += float(np.sum(int(t_end_us) - arrived["t"]))
            self._delivered += n_arrived
        angle, rate = self.estimator.update(arrived, data_time_us)
        self._updates += 1
        self._t_end_us = int(t_end_us)
        fresh = getattr(self.estimator, "fresh", None)
        if fresh is None:
            self._fresh_unknown = True
        self._fresh.append(1 if fresh else 0)
        if fresh:
            self._last_evidence_us = data_time_us
        age_ms = math.inf if self._last_evidence_us is None else (data_time_us - self._last_evidence_us) / 1000.0
        self._outputs.append((int(t_end_us) + self.processing_us, angle, rate, age_ms))

    def read(self, t_us):
        """Newest estimate whose update finished by ``t_us``: (angle_deg, rate_deg_s), or Nones."""
        while self._outputs and self._outputs[0][0] <= t_us:
            _, angle, rate, age_ms = self._outputs.pop(0)
            if angle is not None:
                self._latest = (wrap_full_float(float(angle)), None if rate is None else float(rate))
                self._latest_age_ms = age_ms
        self._ages.append(self._latest_age_ms)
        return self._latest

    def diagnostics(self, n_ticks):
        """The starvation counters per tick (:mod:`models.loop.starvation`): per tick k, whether the update
        at the end of the millisecond before fused a Hough measurement, and the age (ms) of the
        estimate read at k's newest evidence behind the data time of its update."""
        n = int(n_ticks)
        if n == 0 or self._fresh_unknown:
            return {"hough_note": "the CPU estimator does not say which updates had a measurement"}
        active = np.zeros(n, dtype=np.int64)
        fresh = np.asarray(self._fresh[:n - 1], dtype=np.int64)
        active[1:1 + len(fresh)] = fresh
        return {"hough_active": active, "hough_units_per_tick": 1, "hough_active_unit": "1 ms updates",
                "evidence_age_ms": np.asarray(self._ages[:n], dtype=float)}

    def latencies(self):
        """Measured event → estimator delay (ms), processing (ms) and update rate (Hz)."""
        mean_us = self._delivery_sum_us / self._delivered if self._delivered else float("nan")
        rate_hz = self._updates / (self._t_end_us * 1e-6) if self._t_end_us else float("nan")
        return {"event_to_vision_ms": mean_us / 1000.0, "vision_processing_ms": self.processing_us / 1000.0,
                "vision_update_rate_hz": rate_hz, "events_delivered": self._delivered}


def _joined(first, second):
    """``numpy.concatenate([first, second])`` of two event arrays (a new array, the same bytes);
    two C-contiguous arrays of one structured dtype are joined as bytes (NumPy's concatenate
    works out the promotion of structured dtypes in Python, tens of µs a call)."""
    if (first.dtype == second.dtype and first.dtype.names is not None and first.flags.c_contiguous
            and second.flags.c_contiguous):
        return np.concatenate([first.view(np.uint8), second.view(np.uint8)]).view(first.dtype)
    return np.concatenate([first, second])


class SpikingVisionPath:
    """Events over AER to the chip: the spiking Hough network, smoothed to 1 kHz on the chip side.

    Parameters
    ----------
    snn : object
        The vision network (:class:`models.vision.hough_snn.SpikingHoughNetwork`): ``feed(events)``
        queues events for its coming 50 µs steps (each enters at the next step),
        ``smoothed_angle_deg()`` gives the 200-sample moving average of its raw estimate in
        (-90°, 90°) (None before its first estimate), ``dt_us`` its step (µs) and
        ``pipeline_latency_s`` the time from an event's step to the estimate (s).
    rate_span_ms : int
        Span of the finite difference that gives the rate, :data:`SNN_RATE_SPAN_MS`; only with
        ``rate_reading`` None (the difference over this span).
    record_spikes : bool
        Keep every memory-layer spike of the run (the network's ``raw_output`` reads them). Default
        False: the network keeps only the spikes its moving average reads, and the Hough activity
        is counted tick by tick, so that the run's memory does not grow with its length.
    rate_reading : str, optional
        How the rate is read, one of :data:`models.loop.config.SNN_RATES`; None: the finite
        difference over ``rate_span_ms``.
    unwrap : bool
        Hand out the estimate made continuous across ±90° (:class:`AxialUnwrapper`) instead of
        the axial θ ∈ (-90°, 90°].
    gyro : object, optional
        The drone (its ``rate_deg_s``, °/s) for the ``"gyro"`` reading.
    """

    def __init__(self, snn, rate_span_ms=None, record_spikes=False, rate_reading=None, unwrap=False, gyro=None):
        self.snn = snn
        self.dt_us = float(getattr(snn, "dt_us", 50.0))
        self.rate_span = None  # ticks of the finite difference, on the "difference_*" readings
        if rate_reading is None:
            self.rate_span = int(SNN_RATE_SPAN_MS if rate_span_ms is None else rate_span_ms)
            if self.rate_span < 1:
                raise ClosedLoopConfigError(f"SpikingVisionPath.rate_span_ms: must be >= 1 (got {rate_span_ms})")
            rate_reading = f"difference_{self.rate_span}ms"
        elif rate_reading not in SNN_RATES:
            raise ClosedLoopConfigError(f"SpikingVisionPath.rate_reading: must be one of {SNN_RATES} "
                                        f"(got {rate_reading!r})")
        elif rate_reading.startswith("difference_"):
            self.rate_span = int(rate_reading[len("difference_"):-len("ms")])
        if rate_reading == "gyro" and not hasattr(gyro, "rate_deg_s"):
            raise ClosedLoopConfigError("SpikingVisionPath.gyro: the 'gyro' reading needs the drone "
                                        f"(an object with rate_deg_s; got {type(gyro).__name__})")
        self.rate_reading = rate_reading
        self.unwrap = bool(unwrap)
        self.gyro = gyro
        self._unwrapper = AxialUnwrapper()
        self._rate_source = rate_readings.rate_reading(rate_reading, self.rate_span, raw_window=self._raw_window,
                                                       gyro=gyro)
        self.record_spikes = bool(record_spikes)
        keep_output_history = getattr(snn, "keep_output_history", None)
        if keep_output_history is not None:
            keep_output_history(self.record_spikes)
        self._forget_old_output = None if self.record_spikes else getattr(snn, "forget_old_output", None)
        self._wait_sum_us = 0.0
        self._delivered = 0
        self._t_end_us = 0
        # the compiled network counts the fed events and their waits itself, in exact integers
        # (the same mean as the sum below; models.engine.fast_vision.FastHoughNetwork.fed_wait_us)
        self._network_counts_waits = hasattr(snn, "fed_wait_us") and getattr(snn, "t0_us", None) == 0
        # starvation counters (models.loop.starvation), per tick: the steps so far in which the Hough
        # layer fired and the last of them. The compiled engine's kernel counts them; on Brian2 a
        # population-rate monitor of the Hough group (brian_objects) holds the steps since the last
        # tick, counted and emptied at each tick
        executor = getattr(snn, "executor", None)
        self._kernel_counts = executor if hasattr(executor, "watched_active_steps") else None
        self._active_cumulative = array("q")
        self._last_active = array("q")
        self._activity_monitor = None
        self._monitored_steps = 0  # steps the activity monitor has held
        self._monitored_active_steps = 0
        self._monitored_last_step = -1

    def brian_objects(self):
        """Brian2 objects the loop adds to its Network for the run (the Hough activity monitor on
        Brian2; none on the compiled engine, whose kernel counts)."""
        if self._kernel_counts is not None:
            return []
        groups = getattr(self.snn, "groups", None)
        if not groups or "hough" not in groups:
            return []
        import brian2 as b2

        if self._activity_monitor is None:
            self._activity_monitor = b2.PopulationRateMonitor(groups["hough"], name="hough_activity")
        return [self._activity_monitor]

    def diagnostics(self, n_ticks):
        """The starvation counters per tick (:mod:`models.loop.starvation`): the steps of the millisecond
        before tick k in which the Hough layer fired, and the age (ms) of its last firing at k."""
        from models.loop.starvation import evidence_age_ms

        n = int(n_ticks)
        counted = self._kernel_counts is not None or self._activity_monitor is not None
        if not counted or len(self._active_cumulative) < n:
            return {"hough_note": "the spiking vision has no Hough activity counter"}
        cumulative = np.asarray(self._active_cumulative[:n], dtype=np.int64)
        active = np.diff(cumulative, prepend=0)
        last = np.asarray(self._last_active[:n], dtype=np.int64)
        steps = int(round(LOOP_PERIOD_US / self.dt_us))
        return {"hough_active": active, "hough_units_per_tick": steps, "hough_active_unit": "50 µs steps",
                "evidence_age_ms": evidence_age_ms(last, n)}

    def observe(self, events, t_end_us, seen_deg=None):
        """Send the millisecond's events to the chip (each enters at the next 50 µs step)."""
        if len(events) and not self._network_counts_waits:
            t = events["t"].astype(float)
            step_start = np.ceil(t / self.dt_us) * self.dt_us
            self._wait_sum_us += float(np.sum(step_start - t))
            self._delivered += len(events)
        self.snn.feed(events)
        self._t_end_us = int(t_end_us)

    def read(self, t_us):
        """The smoothed estimate at ``t_us`` (axial, °) and its finite-difference rate (°/s)."""
        if self._kernel_counts is not None:
            self._active_cumulative.append(self._kernel_counts.watched_active_steps)
            self._last_active.append(self._kernel_counts.watched_last_step)
        elif self._activity_monitor is not None:
            self._count_monitored_activity()
        if self._forget_old_output is not None:
            self._forget_old_output()
        angle = self.snn.smoothed_angle_deg()
        if angle is None or not math.isfinite(angle):
            return (None, None)
        angle = wrap_axial_float(float(angle))
        unwrapped = self._unwrapper.unwrap(angle)
        rate = self._rate_source.from_estimate(t_us, angle, unwrapped)
        return (unwrapped if self.unwrap else angle, rate)

    def on_network(self, snn):
        """A path with this one's settings on another network (the compiled engine's)."""
        by_span = isinstance(self._rate_source, FiniteDifference)  # (any span, not only those of SNN_RATES)
        return SpikingVisionPath(snn, rate_span_ms=self.rate_span, record_spikes=self.record_spikes,
                                 rate_reading=None if by_span else self.rate_reading, unwrap=self.unwrap,
                                 gyro=self.gyro)

    def _raw_window(self):
        """(ready times µs, axial angles °) of the raw estimates the moving average holds now:
        the memory's spikes of the last ``moving_average_samples`` steps."""
        from models.vision.hough_geometry import angle_index_to_deg

        index, steps = self.snn.memory_spikes()
        n = int(self.snn.params.moving_average_samples)
        recent = slice(max(len(index) - n, 0), len(index))
        index, steps = np.asarray(index[recent]), np.asarray(steps[recent])
        keep = steps >= self.snn.current_step - n
        t_us = float(self.snn.t0_us) + (steps[keep] + 1.0) * self.dt_us
        return t_us, angle_index_to_deg(index[keep], self.snn.n_angles)

    def _count_monitored_activity(self):
        """Add the steps the Brian2 activity monitor holds (those since the last tick) to the
        counters, the same as :func:`models.loop.starvation.hough_activity_from_rates` over the whole
        run, and empty the monitor."""
        monitor = self._activity_monitor
        rate = monitor.variables["rate"].get_value()
        if len(rate):
            fired = np.flatnonzero(rate > 0)
            if len(fired):
                self._monitored_active_steps += len(fired)
                self._monitored_last_step = self._monitored_steps + int(fired[-1])
            self._monitored_steps += len(rate)
            monitor.resize(0)  # a shorter view of the same buffer: it is refilled without reallocation
            monitor.variables["N"].get_value()[...] = 0
        self._active_cumulative.append(self._monitored_active_steps)
        self._last_active.append(self._monitored_last_step)

    def latencies(self):
        """Measured event → network delay (ms), the network's pipeline (ms) and step rate (Hz)."""
        wait_us, delivered = self._wait_sum_us, self._delivered
        if self._network_counts_waits:
            wait_us, delivered = float(self.snn.fed_wait_us), int(self.snn.fed_events)
        mean_us = wait_us / delivered if delivered else float("nan")
        pipeline_ms = float(getattr(self.snn, "pipeline_latency_s", 5 * self.dt_us * 1e-6)) * 1000.0
        return {"event_to_vision_ms": mean_us / 1000.0, "vision_processing_ms": pipeline_ms,
                "vision_update_rate_hz": 1e6 / self.dt_us, "events_delivered": delivered}


class EncoderFeedbackPath:
    """No vision: the error is the reference minus the drone's encoder (Table I's experiments).

    The encoder is read at every plant sub-step (20 kHz, the AMT22's SPI limit); the error's rate
    is minus the least-squares slope of the readings over the last :data:`ENCODER_RATE_WINDOW_S`
    (plus the reference's own rate, zero for a set point), as in
    :func:`models.loop.pd_loop.run_pd_loop`, which measures through this path. The
    readings, their window and its slope are kept by one compiled call per period
    (:func:`models.loop.encoder_window.observe_window`, which reads the project's
    :class:`plant.encoders.Encoder` itself; another encoder is read here, by its ``read``).
    """

    #: Samples the buffer holds at first [chosen]: 4096, twenty times the 10 ms window at 20 kHz,
    #: so that the samples before the window are dropped once every 200 periods; it grows for a
    #: longer window.
    _CAPACITY = 4096

    def __init__(self, drone, encoder, reference, window_s=None):
        from plant.encoders import Encoder

        self.drone = drone
        self.encoder = encoder
        self.reference = reference
        self.window_s = ENCODER_RATE_WINDOW_S if window_s is None else float(window_s)
        self._angle_deg = reference.angle_deg
        self._rate_deg_s = getattr(reference, "rate_deg_s", None)
        # the project's encoder is read inside the kernel, with its terms; any other by its read()
        self._terms = encoder.terms if type(encoder) is Encoder else np.zeros(0)
        self._read_in_kernel = type(encoder) is Encoder
        # the readings and their times; self._state: (count in use, first index of the window)
        self._t = np.empty(self._CAPACITY)
        self._reading = np.empty(self._CAPACITY)
        self._t[0] = float(drone.time_s) if hasattr(drone, "time_s") else 0.0
        self._reading[0] = self._latest = float(encoder.read(drone.roll_deg))
        self._state = np.array([1, 0], dtype=np.int64)
        self._slope = None  # the window's slope (°/s), None before two readings

    def observe_plant(self, t_s, roll_deg):
        """Read the encoder at the plant's sub-step samples of the last millisecond."""
        t_new = _samples(t_s)
        if self._read_in_kernel:
            values = _samples(roll_deg)
        else:
            values = _samples(self.encoder.read(np.asarray(roll_deg, dtype=float)))
        if len(values) != len(t_new):
            raise ClosedLoopConfigError(f"EncoderFeedbackPath.observe_plant: {len(values)} readings for "
                                        f"{len(t_new)} times")
        while True:
            status, latest, slope = observe_window(t_new, values, self._read_in_kernel, self._terms, self.window_s,
                                                   self._t, self._reading, self._state)
            if status != FULL:
                break
            size = 2 * (int(self._state[0]) + len(t_new))
            self._t = np.concatenate([self._t, np.empty(size - len(self._t))])
            self._reading = np.concatenate([self._reading, np.empty(size - len(self._reading))])
        self._latest = latest
        self._slope = slope if status == RATE else None

    def observe(self, events, t_end_us, seen_deg=None):
        """Nothing to do with events: the encoder path has no camera."""

    def read(self, t_us):
        """(reference - drone encoder, its rate) at ``t_us``: (°, °/s)."""
        t_s = t_us * 1e-6
        error = wrap_full_float(float(self._angle_deg(t_s)) - self._latest)
        if self._slope is None:
            return (error, None)
        reference_rate = 0.0 if self._rate_deg_s is None else float(self._rate_deg_s(t_s))
        return (error, reference_rate - self._slope)

    def latencies(self):
        """The encoder path has no vision."""
        return {"event_to_vision_ms": 0.0, "vision_processing_ms": 0.0,
                "vision_update_rate_hz": 1e6 / LOOP_PERIOD_US, "events_delivered": 0}


def _samples(values):
    """``values`` as a 1-d float64 array (itself where it is one)."""
    if type(values) is np.ndarray and values.dtype == np.float64 and values.ndim == 1:
        return values
    return np.atleast_1d(np.asarray(values, dtype=float)).reshape(-1)


class PdControllerAdapter:
    """The CPU PD in degrees outside, radians inside: ``u = K_P·θ + K_D·θ̇`` (θ in rad).

    Parameters
    ----------
    pd : object
        ``command(error_rad, rate_rad_s) -> u``, e.g. :class:`models.control.controller_cpu.CpuPD`.
    """

    def __init__(self, pd):
        self.pd = pd

    def command(self, error_deg, rate_deg_s):
        """u for an error (°) and its rate (°/s; None counts as 0)."""
        rate = 0.0 if rate_deg_s is None else math.radians(rate_deg_s)
        return float(self.pd.command(math.radians(error_deg), rate))


class SpikingPdAdapter:
    """The spiking PD of :mod:`models.control.controller_snn`, driven once per loop period.

    At each tick it reads the command the network decoded at its last step (the answer to the
    input set at the previous tick: the network needs a few of its 0.25 ms steps per answer) and
    sets this tick's error and rate as the input for the coming steps.

    Parameters
    ----------
    controller : models.control.controller_snn.SpikingPDController
        ``set_input(error_rad, rate_rad_s)``, ``command(default)``, ``network``.
    """

    def __init__(self, controller):
        self.controller = controller

    def command(self, error_deg, rate_deg_s):
        """u decoded now; then the input (°, °/s) for the next answer."""
        u = float(self.controller.command(default=0.0))
        rate = 0.0 if rate_deg_s is None else math.radians(rate_deg_s)
        self.controller.set_input(math.radians(error_deg), rate)
        return u
