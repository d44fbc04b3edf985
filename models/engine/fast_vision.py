"""The spiking Hough network on the compiled engine, spike for spike Brian2's, and the loop's builders.

The engine is three modules: :mod:`models.engine.vision_description` reads a built Brian2 network
into flat arrays (fusing layers of one compartment), :mod:`models.engine.vision_kernel` executes
them step by step in Numba, :mod:`models.engine.vision_executor` holds the state and calls the
kernel. This module runs the vision network of :mod:`models.vision.hough_snn` on them
(:class:`FastHoughNetwork`) and builds the closed loop's parts with the compiled engines.

Use
---
Offline, a whole recording (the same outputs as :func:`models.vision.hough_snn.estimate_angles_snn`)::

    t20_us, raw_deg, t1_us, smooth_deg = estimate_angles_fast(events, 240, 180)

In the closed loop (:func:`models.loop.closed_loop.run_closed_loop` with other parts)::

    result = run_closed_loop(config, parts=build_fast_parts(config))

:class:`FastHoughNetwork` is a :class:`models.vision.hough_snn.SpikingHoughNetwork` (built by it, so
``.network`` is the Brian2 description the Loihi checker reads) whose steps are executed by the
kernel: ``feed``, ``smoothed_angle_deg``, ``raw_output`` work as there; :meth:`advance`
computes steps; :attr:`FastHoughNetwork.engine_network` is a Brian2 ``Network`` holding a single
``network_operation`` that advances the kernel by each millisecond at the end of that
millisecond, so that a loop's ``when="start"`` operation sees the same state as with Brian2.
"""

import brian2 as b2
import numpy as np

from models.engine.common import FastEngineError, mark_executed, numpy_description
from models.engine.vision_description import CompiledNetwork, compile_network
from models.engine.vision_executor import NetworkExecutor
from models.engine.vision_kernel import MODE_FUSED, MODE_SCAN, numpy_sum
from models.vision import hough_geometry as geometry
from models.vision.hough_readout import check_events, run_recording
from models.vision.hough_snn import HoughNetworkError, SpikingHoughNetwork
from models.vision.input_queue import F_T0_US, FEED_OK, feed_parameters, queue_events
from plant.angles import wrap_axial_float

# the engine's names (FastEngineError, compile_network, CompiledNetwork, NetworkExecutor, MODE_SCAN,
# MODE_FUSED, numpy_sum) stay importable from here; they are documented in their own modules
__all__ = [
    "FastHoughNetwork",
    "estimate_angles_fast",
    "executes",
    "build_fast_parts",
    "run_closed_loop_fast",
    "closed_loop_trial",
    "doubled_angle_mean_of_sums",
]


class FastHoughNetwork(SpikingHoughNetwork):
    """The spiking Hough network, described by Brian2, executed by the compiled kernel.

    It is built exactly as :class:`models.vision.hough_snn.SpikingHoughNetwork` (same parameters; its
    ``network`` is the Brian2 description), then :func:`compile_network` reads that network.
    Feeding, the outputs and the time stamps are those of the base class; only the steps are
    computed by :class:`NetworkExecutor` instead of ``network.run``.

    Parameters
    ----------
    width, height, params, t0_us, monitor_layers
        As for :class:`models.vision.hough_snn.SpikingHoughNetwork`.

    Attributes
    ----------
    compiled : CompiledNetwork
    executor : NetworkExecutor
    fed_events : int
        Events fed since the last :meth:`reset` (those of refused feeds not counted).
    fed_wait_us : int
        Their summed wait (µs) from each event to the start of its step, ``t0_us + step·dt - t``
        with ``step = ceil((t - t0_us)/dt)`` (lateness ignored): ``fed_wait_us / fed_events`` is
        the mean event → network delay that :class:`models.loop.closed_loop.SpikingVisionPath` reports,
        exact in integers, without a pass over the events in Python.

    Notes
    -----
    :attr:`engine_network` holds one ``network_operation`` (``when="end"``, every
    :attr:`engine_period`) that computes each period's steps at its end: add its objects to a
    closed loop's Network instead of :attr:`network`'s.
    """

    #: Period of :attr:`engine_network`'s operation (1 ms, the closed loop's period).
    engine_period = 1 * b2.ms
    #: Whether the layers of one compartment (the angle layers) run as one kernel group
    #: (:func:`models.engine.vision_description.compile_network`'s ``fuse``; the same spikes).
    fuse_layers = True

    def __init__(self, width=240, height=180, params=None, t0_us=0, monitor_layers=()):
        with numpy_description():  # the description is never run by Brian2: nothing to compile for it
            super().__init__(width=width, height=height, params=params, t0_us=t0_us, monitor_layers=monitor_layers)
        self._compile()

    @classmethod
    def from_spiking(cls, snn):
        """Take over a built :class:`models.vision.hough_snn.SpikingHoughNetwork` (no second build).

        The new object shares the original's Brian2 objects and input buffer: use the new one
        only, and do not run the original's ``network`` any more.
        """
        if not isinstance(snn, SpikingHoughNetwork):
            raise FastEngineError(f"FastHoughNetwork.from_spiking.snn: must be a SpikingHoughNetwork "
                                  f"(got {type(snn).__name__})")
        fast = cls.__new__(cls)
        fast.__dict__.update(snn.__dict__)
        fast._compile()
        return fast

    def _compile(self):
        if "t0_us" in self.__dict__:  # taken over from a SpikingHoughNetwork: now the property's
            self._t0_us = int(self.__dict__.pop("t0_us"))

        self.compiled = compile_network(self.network, fuse=self.fuse_layers)
        mark_executed(self.network)  # executed by the kernel, never by a Brian2 run
        record = {}
        for layer in self.monitors:
            group = self.groups[layer]
            if isinstance(group, b2.Subgroup):
                record[layer] = (group.source.name, int(group.start), int(group.stop))
            else:
                record[layer] = (group.name, 0, None)
        self._counts[:] = 0
        self._slot_events = np.zeros(self._ring_steps, dtype=np.int64)
        self._slot_cells = np.zeros(self._ring_steps * self.n_cells, dtype=np.int64)
        # the moving average's window: sin and cos of each memory index's doubled angle, computed
        # by the same NumPy operations as models.vision.hough_geometry.doubled_angle_mean
        doubled = np.deg2rad(2.0 * geometry.angle_index_to_deg(np.arange(self.n_angles), self.n_angles))
        table = np.stack([np.sin(doubled), np.cos(doubled)])
        self.executor = NetworkExecutor(self.compiled, counts=self._counts, ring_steps=self._ring_steps,
                                        record=record, chunk_steps=int(self.params.feed_period_steps),
                                        slot_events=self._slot_events, slot_cells=self._slot_cells,
                                        window=("memory", int(self.params.moving_average_samples), table),
                                        watch=self.groups["hough"].name)
        self.executor.keep_history = self.__dict__.get("_output_history", True)
        self._smoothed_cache = {}
        self.fed_events = 0
        self.fed_wait_us = 0
        self._window_sums_view = self.executor._window_work[:3]  # the kernel's window sums and count
        self._last_window = (None, None)
        period = self.engine_period
        self._steps_per_period = int(round(float(period / self.params.dt)))
        if self._steps_per_period < 1 or abs(float(period / self.params.dt) - self._steps_per_period) > 1e-9:
            raise FastEngineError(f"FastHoughNetwork.engine_period: {period} must be a whole number of steps "
                                  f"(dt {self.params.dt})")
        self._engine_network = None
        self._feed_params = feed_parameters(self.width, self.height, self.t0_us, int(self.dt_us), self._ring_steps,
                                            self.n_columns, self.n_cells, int(self.params.downsample_shift))
        self._feed_steps = np.zeros(4096, dtype=np.int64)  # the feed kernel's scratch

    @property
    def engine_network(self):
        """A Brian2 Network of one ``network_operation`` that computes each period's steps at its end."""
        from loihi_constraints.compartment import LOIHI_SCHEDULE

        if self._engine_network is None:
            operation = _PeriodOperation(self._end_of_period, self._forget_engine_clock, dt=self.engine_period,
                                         when="end", name="fast_hough_engine")
            self._engine_clock_timestep = operation.clock.variables["timestep"]
            self._engine_timestep_array = None
            self._engine_network = b2.Network(operation, name="fast_hough_engine_network")
            self._engine_network.schedule = list(LOIHI_SCHEDULE)
        return self._engine_network

    def _forget_engine_clock(self):
        """Before each run: the clock's array is looked up again at the run's first period."""
        self._engine_timestep_array = None

    def _end_of_period(self):
        # the operation's clock counts periods; at the end of period k the steps up to the end of
        # that period are due (read as an integer: no unit arithmetic in the loop). The clock's
        # array is looked up once per run (the lookup goes through the device's weak dictionary,
        # a few µs): Brian2's run loop itself holds that array for the run and counts in it in place
        timestep = self._engine_timestep_array
        if timestep is None:
            timestep = self._engine_timestep_array = self._engine_clock_timestep.get_value()
        target = (int(timestep[0]) + 1) * self._steps_per_period
        executor = self.executor
        if target > executor.step:
            executor.advance(target - executor.step)

    @property
    def t0_us(self):
        """Event time (µs) of step 0 (int)."""
        return self._t0_us

    @t0_us.setter
    def t0_us(self, value):
        self._t0_us = int(value)
        params = self.__dict__.get("_feed_params")
        if params is not None:  # the feed kernel's copy
            params[F_T0_US] = self._t0_us

    @property
    def current_step(self):
        """The next step the kernel will compute."""
        return int(self.executor.step)

    def warm_up(self):
        """Compile (or load from Numba's cache) the feed and step kernels now, then :meth:`reset`.

        The first call of each kernel in a process costs its compile (seconds, once per machine)
        or its cache load (tens of ms); timing code calls this first.
        """
        from plant.events import make_events

        self.reset(self.t0_us)
        self.feed(make_events([0], [0], [self.t0_us], [1]))
        self.advance(1)
        self.reset(self.t0_us)

    def advance(self, n_steps):
        """Compute the next ``n_steps`` steps (events must have been fed before)."""
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
            raise FastEngineError(f"FastHoughNetwork.advance.n_steps: must be an integer >= 0 (got {n_steps!r})")
        self.executor.advance(int(n_steps))

    def run_feeds(self, n_steps, events_of_feed):
        """Compute ``n_steps`` steps, feeding ``events_of_feed(k)`` before the k-th period of
        ``feed_period_steps`` is computed (what the Brian2 network's ``network_operation`` does)."""
        period = int(self.params.feed_period_steps)
        for k in range(-(-int(n_steps) // period)):
            self.feed(events_of_feed(k))
            self.advance(min(period, int(n_steps) - k * period))

    def feed(self, events):
        """Queue events for the coming steps, as :meth:`models.vision.hough_snn.SpikingHoughNetwork.feed`.

        The same checks, steps and errors; the counts are added per event (cost grows with the
        events, not with the ring buffer's size) and the kernel is told which steps have events.
        An array of :data:`plant.events.EVENT_DTYPE` goes to the kernel as it is (no copy).
        """
        events = self._event_array(events, "FastHoughNetwork.feed")
        n = events.shape[0]
        if n == 0:
            return
        now = self.executor.step
        if n > len(self._feed_steps):
            self._feed_steps = np.zeros(max(n, 2 * len(self._feed_steps)), dtype=np.int64)
        status, where, late, wait = queue_events(events, self._feed_params, now, self._counts, self._slot_events,
                                                 self._slot_cells, self._feed_steps)
        if status != FEED_OK:
            self._raise_feed_error(events, status, where, now, "FastHoughNetwork.feed")
        if late:
            self.late_events += late
        self.fed_events += n
        self.fed_wait_us += wait

    def reset(self, t0_us=0):
        """Back to step 0 at ``t0_us``: no events, no spikes (the Brian2 description is untouched)."""
        self._counts[:] = 0
        self.t0_us = int(t0_us)
        self.late_events = 0
        self.fed_events = 0
        self.fed_wait_us = 0
        self.executor.reset()

    def keep_output_history(self, keep=True):
        """As :meth:`models.vision.hough_snn.SpikingHoughNetwork.keep_output_history`: without the history the
        kernel's recording keeps a fixed size (its older half dropped when full)."""
        super().keep_output_history(keep)
        self.executor.keep_history = bool(keep)

    @property
    def dropped_output_spikes(self):
        """Recorded spikes dropped since the last :meth:`reset` (0 while the history is kept)."""
        return self.executor.dropped

    def forget_old_output(self):
        """Nothing to do: the kernel's recording drops its oldest spikes itself when it is full."""

    def layer_spikes(self, layer):
        """(neuron indices, steps) of a monitored layer's spikes so far (int64 arrays, copies)."""
        if layer not in self.monitors:
            raise HoughNetworkError(f"FastHoughNetwork.layer_spikes: layer {layer!r} is not monitored "
                                    f"(monitored: {sorted(self.monitors)})")
        self._require_output_history("FastHoughNetwork.layer_spikes")
        index, steps = self.executor.spikes_of(layer)
        return index.copy(), steps.copy()

    def layer_v(self, layer):
        """v of a layer's compartments now (a copy)."""
        group = self.groups[layer]
        if isinstance(group, b2.Subgroup):
            whole = self.compiled.group_slice(group.source.name)
            return self.executor.v[whole.start + int(group.start):whole.start + int(group.stop)].copy()
        return self.executor.v[self.compiled.group_slice(group.name)].copy()

    def memory_spikes(self):
        """(neuron indices, network steps) of the memory layer's spikes kept so far, as the Brian2 network's."""
        return self.executor.spikes_of("memory")

    #: Most windows :meth:`smoothed_angle_deg` remembers.
    _SMOOTHED_CACHE_SIZE = 4096

    def smoothed_angle_deg(self):
        """As :meth:`models.vision.hough_snn.SpikingHoughNetwork.smoothed_angle_deg`, the same value.

        The kernel keeps the last ``moving_average_samples`` memory spikes and, after each call,
        the NumPy sums (bit for bit, :attr:`NetworkExecutor.window_sums`) of the sines and cosines
        of their doubled angles over the window; the mean's angle is computed from them as
        :func:`models.vision.hough_geometry.doubled_angle_mean` does, and looked up when the sums were
        seen before (the memory holds one angle for many steps).
        """
        key = self._window_sums_view.tobytes()  # (sum of sines, sum of cosines, count) as bytes
        if key == self._last_window[0]:  # the window of the last call (one angle held)
            return self._last_window[1]
        if key[16:] == _NO_SAMPLES:
            value = None
        else:
            value = self._smoothed_cache.get(key)
            if value is None:
                work = self._window_sums_view
                value = doubled_angle_mean_of_sums(work[0], work[1], int(work[2]))
                if len(self._smoothed_cache) >= self._SMOOTHED_CACHE_SIZE:
                    self._smoothed_cache.clear()
                self._smoothed_cache[key] = value
        self._last_window = (key, value)
        return value


class _PeriodOperation(b2.NetworkOperation):
    """A ``network_operation`` that calls ``before_run()`` (no arguments) before each run of its
    Network, after Brian2's own preparation of the operation."""

    def __init__(self, function, before_run, **kwargs):
        super().__init__(function, **kwargs)
        self._before_run_callback = before_run

    def before_run(self, run_namespace):
        super().before_run(run_namespace)
        self._before_run_callback()


#: The bytes of a count of 0.0 (an empty window) in the window's key.
_NO_SAMPLES = np.float64(0.0).tobytes()


def doubled_angle_mean_of_sums(sum_sin, sum_cos, count):
    """:func:`models.vision.hough_geometry.doubled_angle_mean` from the NumPy sums of the doubled angles'
    sines and cosines over ``count`` samples: the same operations, the same value (°).

    The wrap is :func:`plant.angles.wrap_axial`'s arithmetic on the NumPy scalar (the same
    operations as on its 0-d array, without building one)."""
    mean_sin = np.float64(sum_sin) / np.intp(count)
    mean_cos = np.float64(sum_cos) / np.intp(count)
    return float(wrap_axial_float(0.5 * np.rad2deg(np.arctan2(mean_sin, mean_cos))))


def brian2_layer_spikes(snn, layer):
    """(neuron indices, steps) of a monitored layer of a Brian2-run :class:`SpikingHoughNetwork`."""
    monitor = snn.monitors[layer]
    index = np.asarray(monitor.variables["i"].get_value(), dtype=np.int64)
    t = np.asarray(monitor.variables["t"].get_value())
    return index.copy(), np.rint(t / (snn.dt_us * 1e-6)).astype(np.int64)


def estimate_angles_fast(events, width, height, params=None, network=None):
    """:func:`models.vision.hough_snn.estimate_angles_snn` on the compiled kernel: the same outputs.

    The events are fed ``feed_period_steps`` at a time and each period is then computed, as the
    Brian2 version's ``network_operation`` does.

    Parameters
    ----------
    events : numpy.ndarray
        Events (:data:`plant.events.EVENT_DTYPE`) sorted by time.
    width, height : int
        Sensor size (pixels).
    params : HoughParameters, optional
        Network parameters (ignored when ``network`` is given).
    network : FastHoughNetwork, optional
        A network of the same sensor size to reuse (it is reset first).

    Returns
    -------
    t_us_20khz, raw_angle_deg, t_us_1khz, smoothed_angle_deg : numpy.ndarray
        As :func:`models.vision.hough_snn.estimate_angles_snn`.
    """
    check_events(events, "estimate_angles_fast")
    if network is None:
        network = FastHoughNetwork(width=width, height=height, params=params)
    elif not isinstance(network, FastHoughNetwork):
        raise FastEngineError(
            f"estimate_angles_fast.network: must be a FastHoughNetwork (got {type(network).__name__})")
    elif (network.width, network.height) != (int(width), int(height)):
        raise HoughNetworkError(f"estimate_angles_fast.network: built for {network.width}×{network.height} px, "
                                f"the recording is {width}×{height} px")
    return run_recording(network, events, "estimate_angles_fast")


def executes(params):
    """Whether the kernel executes the vision network of ``params`` (a
    :class:`models.vision.hough_snn.HoughParameters`): every network but the Hough layer's current reading
    (``hough_decay_reading="current"``, whose compartments have a current ``u``)."""
    return params.hough_decay_reading == "voltage"


def build_fast_parts(config, record_spikes=False):
    """:func:`models.loop.closed_loop.build_parts` with the spiking networks on the compiled kernels
    (``record_spikes`` as there).

    The parts are built as usual (the Brian2 descriptions included); on the ``"snn"`` path the
    vision's network is then taken over by a :class:`FastHoughNetwork` and the loop runs its
    :attr:`FastHoughNetwork.engine_network` instead of the Brian2 groups; the spiking PD, where
    there is one, is taken over by :class:`models.engine.fast_controller.FastPDController` likewise.
    """
    from models.loop.closed_loop import build_parts
    from models.engine.fast_controller import take_over_controller

    with numpy_description():  # the descriptions are never run by Brian2: nothing to compile for them
        parts = take_over_controller(build_parts(config, record_spikes=record_spikes))
    if config.path != "snn":
        return parts
    snn = parts.vision.snn
    fast = FastHoughNetwork.from_spiking(snn)
    parts.vision = parts.vision.on_network(fast)  # the same path's settings (rate reading, unwrap)
    parts.networks = [fast.engine_network if net is snn.network else net for net in parts.networks]
    return parts


def run_closed_loop_fast(config, progress=None):
    """:func:`models.loop.closed_loop.run_closed_loop` with :func:`build_fast_parts`; the same result."""
    from models.loop.closed_loop import run_closed_loop

    return run_closed_loop(config, progress=progress, parts=build_fast_parts(config))


def closed_loop_trial(params):
    """Sweep runner (``"models.engine.fast_vision:closed_loop_trial"``): :func:`models.loop.trials.closed_loop_trial`
    on the compiled kernels (:func:`build_fast_parts`); the same summary and traces (the spikes are
    the same). The engine is an argument of the run, never a function replaced at run time (safe on
    a threaded Dask worker)."""
    import models.loop.trials as trials

    return trials.closed_loop_trial(params, build_parts=build_fast_parts)
