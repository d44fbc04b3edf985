"""The spiking Hough network of Vitale et al. (ICRA 2021), Fig. 3: DVS events → line angle at 20 kHz.

Five layers of Loihi compartments (:mod:`loihi_constraints.compartment`), one step of 50 µs per layer:

(b) **input**, ``ceil(width/4) × ceil(height/4)`` cells: event ``(x, y)`` → cell ``(x >> 2, y >> 2)``.
    Each step the cell fires when it received at least one event, and carries the number of its
    events (``event_count``) so that several events of one cell in one step all count;
(c) **Hough**, 90 θ × 40 r: binary synapses wherever ``r = x·cos θ + y·sin θ`` (r from the sensor
    centre, 10-px bins over (-200, 200), :mod:`models.vision.hough_geometry`), each adding
    ``w · event_count_pre``; decay of 3 steps (τ = 3·dt); threshold 20·w;
(d) **read-out**, 90 angle neurons: all r of one θ → one neuron, which fires when any of them fired;
(e) **clean-up**, one winner per step, by one of two rules (``HoughParameters.cleanup_rule``):

    * ``"ruler"`` (default, the paper's size), 90 neurons: a strict order of inhibition among the
      read-out's outputs leaves exactly one winner when several fired
      (:func:`models.vision.hough_geometry.cleanup_priority_rank`);
    * ``"evidence"`` (:func:`models.vision.hough_geometry.evidence_cleanup_connections`): each angle's
      votes are the Hough spikes of the newest step and the read-out spikes of the 5 steps before
      (delayed copies of the read-out) from the angles within ±8° (twice within ±4°); vote levels
      (84 per angle, set by an *awake* neuron that fires from the first event on) and an
      inhibition among them leave exactly one winner per step, the angle with the most votes (the
      ruler order among equals). It runs in parallel with the read-out, so the latency stays 5
      steps; it has 17 times the ruler's synapses (4.34 M) and 19,262 compartments (ruler 3,870);

(f) **memory**, 90: self-excitation keeps the last angle firing every step; the clean-up's winner
    excites its own memory neuron and inhibits all others (ruler; evidence: an *any* neuron, which
    fires with every winner, inhibits them all), which overwrites the stored angle.

Brian2 objects (all on one clock, schedule :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`), one
group per layer as in the paper's figure: the input group ``hough_input`` (a plain NeuronGroup
declared to the checker as the host's spike injection, :func:`loihi_constraints.compartment.declare_input`)
with its reader ``hough_input_reader``; the lif_groups ``hough_layer``, ``hough_readout``,
``hough_cleanup`` and ``hough_memory`` (the evidence rule adds ``hough_readout_delayed``, the
read-out's delayed copies, ``hough_vote_levels``, ``hough_awake`` and ``hough_any``), each with its
role for the checker; one Synapses object per pair of layers (``hough_input_to_hough``,
``hough_to_readout``, ``hough_readout_to_cleanup``, ``hough_cleanup_to_memory``,
``hough_memory_self``; the evidence rule's in :meth:`SpikingHoughNetwork._evidence_connections`);
the output monitor ``hough_memory_spikes``. The angle layers share one compartment (memoryless,
one threshold): the compiled engine executes them as one (:mod:`models.engine.vision_description`),
the description keeps them apart.

The angle layers are indexed by the line's axial angle, ``φ = -90° + 2°·index`` in the project's
convention (counter-clockwise on screen from +x, row 0 at the top; θ of the Hough layer is the
normal in image axes, the line is at ``90° - θ``). An event set at step 0 gives the first memory
spike at step 4: the estimate is ready at the end of that step, 250 µs (5 steps) after the events'
step began, as in the paper's Fig. 3.

Working range (measured, see the tests and ``benchmarks/hough_snn.py``): with the paper's
threshold (20 events within about 3 steps) a line through the centre needs about 0.2 M events/s to
fire the Hough layer at all; a horizon turning at 1200 °/s is tracked within about 1° RMSE (after
the average's 5 ms lag) from 0.4 to 0.7 M events/s and 3° at 1 M; above about 2 M events/s every
θ fires every step and the estimate is meaningless (the clean-up's top-ranked angle always wins).
The ruler's raw 20 kHz output scatters 2-5° about the line (it picks among a line's cluster of
active read-outs by rank); the evidence rule's stays within about 1° of it from 100 to 1500 °/s
on the simulated camera (``python -m models.vision_accuracy --cleanup evidence``).

Events enter while the network runs: :meth:`SpikingHoughNetwork.feed` puts events into a NumPy
ring buffer of per-step counts, which a Cython user function reads in the input layer's step
(``when="before_thresholds"``); ``feed`` is meant to be called from a ``network_operation`` (every
1 ms, or any period up to the buffer's horizon) inside one long ``run()``.
:func:`estimate_angles_snn` runs a whole recording the same way.

Use
---
Closed loop (one long run; the loop's own ``network_operation`` at ``when="start"``)::

    from models.brian_setup import configure_brian
    from models.vision.hough_snn import SpikingHoughNetwork
    configure_brian()
    snn = SpikingHoughNetwork(width=240, height=180)   # snn.network: the brian2.Network
    # in the 1 ms network_operation at simulated time T (µs):
    snn.feed(events)              # events of [T, T + 1 ms): each enters at step ceil(t / 50 µs);
                                  # events already past enter at the next step not yet computed
    angle = snn.smoothed_angle_deg()   # 200-sample doubled-angle average, None before any output
    raw = snn.latest_angle_deg()       # the memory's newest index as an angle, None before any
    # the objects of snn.network may be added to another Network; the schedule must be
    # loihi_constraints.compartment.LOIHI_SCHEDULE.
    t_us, raw = snn.raw_output(); t1_us, smooth = snn.smoothed_output()   # after (or during) the run

Whole recording::

    t20_us, raw_deg, t1_us, smooth_deg = estimate_angles_snn(events, width, height)

Time stamps: an event at ``t`` enters at step ``n = ceil((t - t0_us) / dt)``; the raw estimate of
step ``n`` is stamped ``t0_us + (n + 1)·dt`` (the end of its step, when it exists); the 1 kHz
average ``j`` covers the steps ``20(j+1) - 200 .. 20(j+1) - 1`` and is stamped
``t0_us + 20(j+1)·dt``.
"""

import brian2 as b2
import numpy as np

from models.vision import hough_geometry as geometry
from models.vision import input_queue
from models.brian_setup import CACHE_DIR, collector_frozen, use_project_cache
from loihi_constraints.compartment import (LOIHI_SCHEDULE, declare_input, decay_steps_to_tau,
                                           input_statements, lif_group, lif_synapses)
from models.vision.hough_parameters import (CLEANUP_RULES, HOUGH_DECAY_READINGS, INPUT_SPIKES, HoughNetworkError,
                                            HoughParameters)
from models.vision.hough_readout import MemoryReadout, check_events, run_recording
from plant.events import EVENT_DTYPE

# HoughParameters, HoughNetworkError and the rule names stay importable from here (documented in
# models.vision.hough_parameters)
__all__ = [
    "SpikingHoughNetwork",
    "build_vision_network",
    "build_evidence_vision_network",
    "estimate_angles_snn",
]


#: The paper's layers in order (Fig. 3), with the Brian2 names of their groups.
LAYER_NAMES = {
    "input": "hough_input",
    "hough": "hough_layer",
    "readout": "hough_readout",
    "cleanup": "hough_cleanup",
    "memory": "hough_memory",
}
#: The Brian2 names of the groups after the Hough layer; the evidence clean-up adds the read-out's
#: delayed copies, the vote levels, the awake and the any neuron.
ANGLE_LAYER_NAMES = {
    "readout": "hough_readout",
    "delayed": "hough_readout_delayed",
    "levels": "hough_vote_levels",
    "cleanup": "hough_cleanup",
    "memory": "hough_memory",
    "awake": "hough_awake",
    "any": "hough_any",
}

_COUNTS_KEY = "_hough_event_counts"

#: The unused cell lists of :func:`models.vision.input_queue.queue_events` (``list_cells=False``).
_NO_LIST = np.zeros(1, dtype=np.int64)


def _event_count_function(counts, ring_steps):
    """Brian2 function ``take_event_count(i, step, n)``: read and clear one cell's count of a step.

    ``counts`` is the flat ring buffer, ``ring_steps × n`` int32 (slot ``(step % ring_steps)·n + i``).
    Reading clears the slot, so that the ring can be refilled. Cython and NumPy implementations.
    """

    def take_event_count(i, step, n):
        slot = (np.asarray(step, dtype=np.int64) % ring_steps) * np.asarray(n, dtype=np.int64) + np.asarray(i)
        out = counts[slot].copy()
        counts[slot] = 0
        return out

    function = b2.Function(take_event_count, arg_units=[1, 1, 1], return_unit=1,
                           arg_types=["integer", "integer", "integer"], return_type="integer", stateless=False)
    cython_code = f"""
    cdef int take_event_count(const long long i, const long long step, const long long n):
        global _namespace{_COUNTS_KEY}
        cdef long long slot = (step % {int(ring_steps)}) * n + i
        cdef int count = _namespace{_COUNTS_KEY}[slot]
        _namespace{_COUNTS_KEY}[slot] = 0
        return count
    """
    function.implementations.add_implementation("cython", cython_code, namespace={_COUNTS_KEY: counts},
                                                name="take_event_count")
    return function




class SpikingHoughNetwork(MemoryReadout):
    """The spiking Hough network for one sensor size, ready to run and to be fed while it runs.

    Parameters
    ----------
    width, height : int
        Sensor size in pixels (the events' source), 240 × 180 for the DAVIS240C.
    params : HoughParameters, optional
        Network parameters; default the paper's.
    t0_us : int
        Event time (µs) of network step 0.
    monitor_layers : iterable of str
        Layers whose spikes are recorded (``"memory"`` is always recorded: it is the output);
        any of ``"input"``, ``"hough"``, ``"readout"``, ``"cleanup"``. Spikes of layer L are in
        ``self.monitors[L]``.

    Attributes
    ----------
    network : brian2.Network
        All groups, synapses and monitors, schedule :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`.
    groups : dict
        ``"input"`` (the input group), ``"hough"``, ``"readout"``, ``"cleanup"``, ``"memory"`` (each a
        :func:`~loihi_constraints.compartment.lif_group`; Brian2 names in :data:`LAYER_NAMES`); the
        evidence rule adds ``"delayed"``, ``"levels"``, ``"awake"`` and ``"any"``
        (:data:`ANGLE_LAYER_NAMES`). An angle layer's neuron ``m`` is angle ``m``; evidence: clean-up
        neuron ``(l - 1)·n + m`` is angle ``m`` at vote level ``l``.
    synapses : dict
        One Synapses object per connection between two layers: ``"input_to_hough"``,
        ``"hough_to_readout"``, ruler: ``"readout_to_cleanup"``, ``"cleanup_to_memory"``,
        ``"memory_self"``; evidence: those of :meth:`_evidence_connections`. Brian2 names: the key,
        prefixed with ``hough_``.
    dt_us : float
        Step (µs).
    pipeline_latency_s : float
        From the events' step to the memory's output being ready: 5 steps (s).
    late_events : int
        Events fed after their step was computed (they entered at the next step instead).
    """

    #: Layers from the input to the memory; the first memory spike comes this many steps after the
    #: input's step, the estimate being ready at the end of that step.
    N_LAYERS = 5

    def __init__(self, width=240, height=180, params=None, t0_us=0, monitor_layers=()):
        self.params = params if params is not None else HoughParameters()
        if not isinstance(self.params, HoughParameters):
            raise HoughNetworkError(
                f"SpikingHoughNetwork.params: must be a HoughParameters (got {type(params).__name__})")
        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, (int, np.integer)) and 1 <= value <= 32767):
                raise HoughNetworkError(
                    f"SpikingHoughNetwork.{name}: must be an integer in 1..32767 px (got {value!r})")
        unknown = set(monitor_layers) - set(LAYER_NAMES)
        if unknown:
            raise HoughNetworkError(
                f"SpikingHoughNetwork.monitor_layers: unknown layer(s) {sorted(unknown)} "
                f"(known: {sorted(LAYER_NAMES)})")
        if str(b2.prefs.codegen.runtime.cython.cache_dir) != str(CACHE_DIR / "cython"):
            use_project_cache()  # the project's cache and logging; the caller's target stays
        p = self.params
        self.width, self.height = int(width), int(height)
        self.dt_us = float(p.dt_us)
        self.pipeline_latency_s = self.N_LAYERS * p.dt_us * 1e-6
        self.t0_us = int(t0_us)
        self.late_events = 0
        self.n_columns, self.n_rows = geometry.input_shape(width, height, p.downsample_shift)
        self.n_cells = self.n_columns * self.n_rows
        self.n_angles = p.n_theta
        self._ring_steps = int(p.input_buffer_steps)
        self._counts = np.zeros(self._ring_steps * self.n_cells, dtype=np.int32)
        self._feed_params = input_queue.feed_parameters(self.width, self.height, self.t0_us, int(self.dt_us),
                                                        self._ring_steps, self.n_columns, self.n_cells,
                                                        int(p.downsample_shift))
        self._feed_steps = np.zeros(4096, dtype=np.int64)  # the feed kernel's scratch
        self._output_history = True  # every memory spike is kept (keep_output_history)
        self._dropped_output = 0
        self._build(set(monitor_layers) | {"memory"})

    # ------------------------------------------------------------------ description
    def _build(self, monitor_layers):
        p = self.params
        dt = p.dt
        take_event_count = _event_count_function(self._counts, self._ring_steps)
        # one clock for every object: Brian2 then skips the per-step bookkeeping of several clocks
        clock = b2.Clock(dt=dt, name="hough_clock")

        inputs = b2.NeuronGroup(self.n_cells, "event_count : integer", threshold="event_count > 0", reset=None,
                                namespace={"take_event_count": take_event_count}, name=LAYER_NAMES["input"],
                                clock=clock)
        reader = inputs.run_regularly("event_count = take_event_count(i, t_in_timesteps, N)",
                                      when="before_thresholds", name="hough_input_reader")
        declare_input(inputs, "DVS events down-sampled by 4 (2-bit shift); fires in each step with >= 1 event and "
                              "carries the step's event count (host spike injection)")
        if p.hough_decay_reading == "current":
            decays = {"tau_u": decay_steps_to_tau(p.hough_decay_steps, dt),
                      "tau_v": (None if p.hough_voltage_decay_steps is None
                                else decay_steps_to_tau(p.hough_voltage_decay_steps, dt))}
        else:
            decays = {"tau_v": decay_steps_to_tau(p.hough_decay_steps, dt)}
        hough = lif_group(p.n_theta * p.n_r, LAYER_NAMES["hough"], v_th=p.hough_threshold, dt=dt,
                          refractory_steps=p.hough_refractory_steps, clock=clock,
                          role=f"Hough space, {p.n_theta} θ × {p.n_r} r, neuron k·{p.n_r} + b", **decays)
        self.groups = {"input": inputs, "hough": hough}
        # the angle layers: one lif_group each, all with the same memoryless compartment
        angle_tau = decay_steps_to_tau(p.angle_decay_steps, dt)
        for layer, (size, role) in self._angle_layers().items():
            self.groups[layer] = lif_group(size, ANGLE_LAYER_NAMES[layer], v_th=p.angle_threshold, dt=dt,
                                           tau_v=angle_tau, clock=clock, role=role)

        pre, post = geometry.hough_connections(self.width, self.height, p.n_theta, p.n_r, p.r_bin_px,
                                               p.downsample_shift)
        # lif_synapses adds w per spike; the second statement adds w per further event of the cell
        # in that step, so one step of a cell adds w · event_count in all.
        self.synapses = {"input_to_hough": lif_synapses(
            inputs, hough, "hough_input_to_hough", weight=p.hough_weight, i=pre, j=post, share_clock=True,
            extra_on_pre=(input_statements(hough, "w * (event_count_pre - 1)")
                          if p.input_spikes == "graded" else ""),
            role="binary Hough connection r = x·cos θ + y·sin θ; adds w · (events of the cell in its step)")}
        pre, post = geometry.readout_connections(p.n_theta, p.n_r)
        self.synapses["hough_to_readout"] = lif_synapses(hough, self.groups["readout"], "hough_to_readout",
                                                         weight=p.readout_weight, i=pre, j=post, share_clock=True,
                                                         role="all r of one θ to its angle neuron")
        parts = self._evidence_connections() if p.cleanup_rule == "evidence" else self._ruler_connections()
        for key, (source, target, (pre, post, weight), role) in parts.items():
            if len(pre):
                name = key if key.startswith("hough_") else f"hough_{key}"
                self.synapses[key] = lif_synapses(self.groups[source], self.groups[target], name,
                                                  weight=weight, i=pre, j=post, share_clock=True, role=role)

        self.monitors = {layer: b2.SpikeMonitor(self.groups[layer], name=f"{LAYER_NAMES[layer]}_spikes")
                         for layer in sorted(monitor_layers)}
        self.network = b2.Network(reader, *self.groups.values(), *self.synapses.values(), *self.monitors.values(),
                                  name="hough_snn_network")
        self.network.schedule = list(LOIHI_SCHEDULE)
        self._clock = clock
        self.network.store("initial")

    def _angle_layers(self):
        """(size, role) of each layer after the Hough layer, by the clean-up rule, in their order."""
        p, n = self.params, self.n_angles
        angle = f"index = line angle -90° + {180 / n:g}°·index"
        readout = (n, f"angle read-out: any r of one θ ({angle})")
        memory = (n, f"memory: keeps the last angle (self-excitation), overwritten by a new winner ({angle})")
        if p.cleanup_rule == "ruler":
            return {"readout": readout,
                    "cleanup": (n, f"clean-up: one winner among the active read-out angles, strict order ({angle})"),
                    "memory": memory}
        rows = max(p.evidence_window_steps - 1, 1)  # the read-out and its delayed copies
        levels = geometry.evidence_levels(p.evidence_half_width, p.evidence_window_steps, p.evidence_inner_half_width)
        layers = {"readout": readout}
        if rows > 1:
            layers["delayed"] = ((rows - 1) * n, f"the read-out delayed by 1 .. {rows - 1} steps, neuron "
                                                 f"(d - 1)·{n} + angle for a delay of d steps")
        layers.update({
            "levels": (levels * n, f"vote levels: neuron angle·{levels} + l - 1 fires with >= l votes for the angle"),
            "cleanup": (levels * n, f"clean-up: one winner per step, the angle with the most votes (neuron "
                                    f"(l - 1)·{n} + angle: the angle at level l)"),
            "memory": memory,
            "awake": (1, "awake: fires from the first input event on, sets the levels' thresholds"),
            "any": (1, "any: fires with every winner, tells the memory to drop the stored angle"),
        })
        return layers

    def _ruler_connections(self):
        """Each connection after the read-out: (source layer, target layer, (pre, post, weight), role)."""
        p, n = self.params, self.n_angles
        index = np.arange(n)
        return {
            "readout_to_cleanup": ("readout", "cleanup", geometry.cleanup_connections(
                n, p.cleanup_excitation, p.cleanup_inhibition), "same angle +, better-ranked angles -"),
            "cleanup_to_memory": ("cleanup", "memory", geometry.memory_connections(
                n, p.memory_input_weight, p.memory_overwrite_inhibition), "same angle +, others -: overwrite"),
            "memory_self": ("memory", "memory", (index, index, np.full(n, float(p.memory_self_weight))),
                            "self-excitation: hold the angle"),
        }

    def _evidence_connections(self):
        """Each connection of the evidence clean-up: (source layer, target layer, (pre, post, weight), role).

        :func:`models.vision.hough_geometry.evidence_cleanup_connections` numbers the read-out and
        its delayed copies as one *history* (row 0 the read-out); its parts are cut here at the
        read-out's end into the two layers.
        """
        p, n = self.params, self.n_angles
        votes = geometry.evidence_cleanup_connections(n, p.n_r, p.evidence_half_width, p.evidence_window_steps,
                                                      p.evidence_inner_half_width, p.cleanup_excitation,
                                                      p.cleanup_inhibition)
        levels = geometry.evidence_levels(p.evidence_half_width, p.evidence_window_steps, p.evidence_inner_half_width)
        memory = geometry.evidence_memory_connections(n, levels, p.evidence_memory_input_weight,
                                                      p.memory_overwrite_inhibition)
        index = np.arange(n)
        parts = {
            "hough_to_levels": ("hough", "levels", votes["hough_to_levels"],
                                "every Hough spike is a vote for the levels of the angles within evidence_half_width "
                                "(newest step of the clean-up's window)"),
            "input_to_awake": ("input", "awake", (np.arange(self.n_cells), np.zeros(self.n_cells, np.int64),
                                                  np.ones(self.n_cells)), "any input event wakes the awake neuron"),
        }
        for source in ("readout", "delayed"):
            for target in ("delayed", "levels"):
                pre, post, weight = votes["history_to_history" if target == "delayed" else "history_to_levels"]
                keep = (pre < n) if source == "readout" else (pre >= n)
                pre = pre[keep] - (0 if source == "readout" else n)
                post = post[keep] - (n if target == "delayed" else 0)
                parts[f"{source}_to_{target}"] = (source, target, (pre, post, weight[keep]),
                                                  "delayed copy of the read-out" if target == "delayed"
                                                  else "a vote of an older step for the levels nearby")
        parts.update({
            "awake_self": ("awake", "awake", votes["awake_self"], "self-excitation: awake from the first event on"),
            "awake_to_levels": ("awake", "levels", votes["awake_to_levels"], "level l's threshold: -(l - 1)"),
            "levels_to_cleanup": ("levels", "cleanup", votes["levels_to_winners"],
                                  "own level +, any level above and a better-ranked angle's same level -"),
            "levels_to_any": ("levels", "any", votes["levels_to_any"], "every first level: a winner exists"),
            "cleanup_to_memory": ("cleanup", "memory", memory["cleanup_to_memory"], "the winner's angle +"),
            "any_to_memory": ("any", "memory", memory["any_to_memory"], "every memory -: overwrite"),
            "memory_self": ("memory", "memory", (index, index, np.full(n, float(p.memory_self_weight))),
                            "self-excitation: hold the angle"),
        })
        return parts

    # ------------------------------------------------------------------ running
    @property
    def current_step(self):
        """The next step the network will compute (during a network operation: the current one)."""
        return int(self._clock.variables["timestep"].get_value().item())

    def reset(self, t0_us=0):
        """Back to the state after construction (t = 0, no events, no spikes), step 0 at ``t0_us``.

        Objects added to :attr:`network` after construction must have been removed first.
        """
        self.network.restore("initial")
        self._counts[:] = 0
        self.t0_us = int(t0_us)
        self.late_events = 0
        self._dropped_output = 0

    def event_steps(self, t_us):
        """Step at which events of time ``t_us`` enter: ``ceil((t - t0_us) / dt)``."""
        t = np.asarray(t_us, dtype=np.int64) - self.t0_us
        return -((-t) // int(self.dt_us))

    def feed(self, events):
        """Queue events for the coming steps; call it from a ``network_operation`` or before ``run()``.

        Each event enters at step ``ceil((t - t0_us) / dt)``; an event whose step has already been
        computed enters at the next step not yet computed (counted in :attr:`late_events`).

        Parameters
        ----------
        events : numpy.ndarray
            Events (:data:`plant.events.EVENT_DTYPE`), any order, pixels inside the sensor.

        Raises
        ------
        HoughNetworkError
            Pixels outside the sensor, or an event beyond the input buffer's horizon
            (``input_buffer_steps`` steps from the current step).
        """
        events = self._event_array(events, "SpikingHoughNetwork.feed")
        n = events.shape[0]
        if n == 0:
            return
        now = self.current_step
        if n > len(self._feed_steps):
            self._feed_steps = np.zeros(max(n, 2 * len(self._feed_steps)), dtype=np.int64)
        params = self._feed_params
        params[input_queue.F_T0_US] = self.t0_us
        # Brian2's input reader scans every cell: no lists of the cells per step (list_cells=False)
        status, where, late, _ = input_queue.queue_events(events, params, now, self._counts, _NO_LIST, _NO_LIST,
                                                           self._feed_steps, False)
        if status != input_queue.FEED_OK:
            self._raise_feed_error(events, status, where, now, "SpikingHoughNetwork.feed")
        self.late_events += int(late)

    def _event_array(self, events, where):
        """``events`` as a C-contiguous :data:`plant.events.EVENT_DTYPE` array (as they are if they are).

        Pixels outside the sensor are refused before any cast to int16, which could wrap them
        into range.
        """
        dtype = getattr(events, "dtype", None)
        if (dtype is EVENT_DTYPE or dtype == EVENT_DTYPE) and events.flags.c_contiguous:
            return events
        check_events(events, where)
        if events.dtype == EVENT_DTYPE:
            return np.ascontiguousarray(events)
        converted = np.zeros(len(events), dtype=EVENT_DTYPE)
        for name, limit, size in (("x", self.width, "width"), ("y", self.height, "height")):
            values = np.asarray(events[name], dtype=np.int64)
            bad = (values < 0) | (values >= limit)
            if np.any(bad):
                raise HoughNetworkError(f"{where}: event {name} = {int(values[bad][0])} px is outside "
                                        f"the sensor ({size} {limit} px)")
            converted[name] = values
        converted["t"] = np.asarray(events["t"], dtype=np.int64)
        return converted

    def _raise_feed_error(self, events, status, where, now, caller):
        """The :class:`HoughNetworkError` of a refused feed (``status`` of :func:`models.vision.input_queue.queue_events`)."""
        if status == input_queue.FEED_OUTSIDE_X or status == input_queue.FEED_OUTSIDE_Y:
            outside_x = status == input_queue.FEED_OUTSIDE_X
            name, size, limit = ("x", "width", self.width) if outside_x else ("y", "height", self.height)
            raise HoughNetworkError(f"{caller}: event {name} = {int(events[name][where])} px is outside "
                                    f"the sensor ({size} {limit} px)")
        horizon = now + self._ring_steps
        raise HoughNetworkError(
            f"{caller}: event t = {int(events['t'][where])} µs is beyond the input buffer's horizon "
            f"(t <= {self.t0_us + (horizon - 1) * int(self.dt_us)} µs at step {now}, {self._ring_steps} steps)")

    # ------------------------------------------------------------------ output

    def run_feeds(self, n_steps, events_of_feed):
        """Compute ``n_steps`` steps in one ``run()``, feeding ``events_of_feed(k)`` at the start of
        the k-th period of ``feed_period_steps`` (a ``network_operation``, as the closed loop does)."""
        p = self.params
        period = p.feed_period_steps
        n_feeds = -(-int(n_steps) // period)
        feed_index = [0]

        def feed_next_period():
            k = feed_index[0]
            if k < n_feeds:
                self.feed(events_of_feed(k))
            feed_index[0] = k + 1

        feeder = b2.NetworkOperation(feed_next_period, dt=period * p.dt, when="start", name="hough_recording_feeder")
        self.network.add(feeder)
        try:
            with collector_frozen():
                self.network.run(int(n_steps) * p.dt)
        finally:
            self.network.remove(feeder)


def build_vision_network(width=240, height=180, params=None):
    """The spiking vision network for the Loihi checker: a :class:`SpikingHoughNetwork` (``.network``)."""
    return SpikingHoughNetwork(width=width, height=height, params=params)


def build_evidence_vision_network(width=240, height=180):
    """The vision network with the evidence clean-up (``cleanup_rule="evidence"``), for the Loihi checker.

    ``python -m loihi_constraints report models.vision.hough_snn:build_evidence_vision_network``: 25
    cores of one chip (the ruler's network, ``vision``, 5).
    """
    return SpikingHoughNetwork(width=width, height=height, params=HoughParameters(cleanup_rule="evidence"))


def estimate_angles_snn(events, width, height, params=None, network=None):
    """Run a whole recording through the spiking Hough network in one ``run()``.

    The events are fed 1 ms (``feed_period_steps``) at a time by a ``network_operation``, the
    same path as the closed loop.

    Parameters
    ----------
    events : numpy.ndarray
        Events (:data:`plant.events.EVENT_DTYPE`) sorted by time.
    width, height : int
        Sensor size (pixels), from the recording.
    params : HoughParameters, optional
        Network parameters (ignored when ``network`` is given).
    network : SpikingHoughNetwork, optional
        A network of the same sensor size to reuse (it is reset first); saves building one.

    Returns
    -------
    t_us_20khz : numpy.ndarray
        End of each step (µs, int64, the recording's time base; step 0 starts at the first event's
        time rounded down to a multiple of dt).
    raw_angle_deg : numpy.ndarray
        Raw estimate per step (°, [-90°, 90°)), NaN before the first.
    t_us_1khz : numpy.ndarray
        Times of the smoothed estimate (µs, every 1 ms).
    smoothed_angle_deg : numpy.ndarray
        200-sample doubled-angle moving average (°, [-90°, 90°)), NaN before the first estimate.
        Runs until the last event's estimate is ready (5 steps), rounded up to a whole 1 ms.
    """
    check_events(events, "estimate_angles_snn")
    if network is None:
        network = SpikingHoughNetwork(width=width, height=height, params=params)
    elif (network.width, network.height) != (int(width), int(height)):
        raise HoughNetworkError(f"estimate_angles_snn.network: built for {network.width}×{network.height} px, "
                                f"the recording is {width}×{height} px")
    return run_recording(network, events, "estimate_angles_snn")
