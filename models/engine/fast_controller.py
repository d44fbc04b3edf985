"""The adaptive spiking PD controller on a compiled kernel, spike for spike and weight for weight Brian2's.

Brian2 stays the definition: :class:`FastPDController` builds the network of
:mod:`models.control.controller_snn` (its ``network`` is the Brian2 description the Loihi checker
reads); :func:`models.engine.controller_description.compile_controller` reads that built network
into flat arrays, which :func:`models.engine.controller_kernel.advance_controller` executes step by
step in Brian2's order (the same spikes and plastic weights, ``tests/test_fast_controller.py``).

The host couples as with Brian2: :meth:`FastPDController.add_host_operation` functions are
called at the end of every command period's first step (Brian2's ``when="end"``, ``dt`` =
command period), :meth:`FastPDController.run` runs one trial; in a closed loop,
:attr:`FastPDController.engine_network` is a Brian2 Network of one ``network_operation`` that
computes each command period's steps at its end.
"""

import math

import brian2 as b2
import numpy as np

from loihi_constraints.compartment import LOIHI_SCHEDULE
from models.control.controller_snn import ControllerParameterError, SpikingPDController
from models.engine.common import FastEngineError, mark_executed, numpy_description
from models.engine.controller_description import G_FIRE, G_START, G_STOP, CompiledController, compile_controller
from models.engine.controller_kernel import advance_controller

# compile_controller, CompiledController and numpy_description stay importable from here
__all__ = ["FastPDController", "build_fast_controller", "take_over_controller"]

#: A ``lastspike`` long before every run (Brian2 starts it at −10⁴ s).
_NEVER = -(2 ** 40)


class FastPDController(SpikingPDController):
    """:class:`models.control.controller_snn.SpikingPDController` whose steps the compiled kernel computes.

    Built exactly as the base class (same parameters; ``network`` is the Brian2 description, never
    run); the host interface is the base class's: :meth:`set_input`, :meth:`command`,
    :meth:`add_host_operation`, :meth:`run`, :meth:`b_count`, :meth:`weights`,
    :meth:`reward_spike_times`.

    Parameters
    ----------
    params, adaptive, record
        As for the base class.
    record_groups : sequence of str, optional
        Groups (keys of ``groups``) whose every spike is kept, for :meth:`spikes_of`.
    """

    def __init__(self, params=None, adaptive=True, record=True, record_groups=()):
        with numpy_description():
            super().__init__(params, adaptive=adaptive, record=record)
        self._compile(record_groups)

    @classmethod
    def from_spiking(cls, controller, record_groups=()):
        """Take over a built :class:`SpikingPDController` (its Brian2 objects; do not run its network)."""
        if not isinstance(controller, SpikingPDController):
            raise FastEngineError(f"FastPDController.from_spiking.controller: must be a SpikingPDController "
                                  f"(got {type(controller).__name__})")
        fast = cls.__new__(cls)
        fast.__dict__.update(controller.__dict__)
        fast._compile(record_groups)
        return fast

    def _compile(self, record_groups):
        self.compiled = c = compile_controller(self.network)
        mark_executed(self.network)  # executed by the kernel, never by a Brian2 run
        self._gid = {key: c.group_names.index(group.name) for key, group in self.groups.items()}
        unknown = [name for name in record_groups if name not in self._gid]
        if unknown:
            raise FastEngineError(f"FastPDController.record_groups: no group {unknown[0]!r} (groups: "
                                  f"{', '.join(self._gid)})")
        self._record = np.zeros(len(c.group_names), dtype=np.bool_)
        for name in record_groups:
            self._record[self._gid[name]] = True
        if self.r_plus_monitor is not None:
            self._record[self._gid["r_plus"]] = self._record[self._gid["r_minus"]] = True
        self._monitor = np.zeros(0, dtype=np.int64)
        if self.w_plus_monitor is not None:
            self._monitor = np.array([c.synapse_position["ctrl_ff_plus_b"][0],
                                      c.synapse_position["ctrl_ff_minus_b"][0]], dtype=np.int64)
        self._monitor_period = int(round(self.params.monitor_dt_ms / self.params.dt_ms))
        self._groups = c.groups.copy()
        self._weight = c.weight.copy()
        n = c.n_neurons
        self._v = np.zeros(n)
        self._lastspike = np.full(n, _NEVER, dtype=np.int64)
        self._notref = np.ones(n, dtype=np.bool_)
        self._var = np.zeros(c.n_variables)
        self._spikes = np.zeros(n, dtype=np.int64)
        self._new_spikes = np.zeros(n, dtype=np.int64)
        self._spike_start = np.zeros(len(c.group_names), dtype=np.int64)
        self._spike_count = np.zeros(len(c.group_names), dtype=np.int64)
        self._rec_index = np.zeros(4 * n + 64, dtype=np.int64)
        self._rec_step = np.zeros(4 * n + 64, dtype=np.int64)
        self._rec_n = np.zeros(1, dtype=np.int64)
        self._monitor_out = np.zeros((0, len(self._monitor)))
        self.step = 0
        self._host = []
        self._b_count_t, self._b_count = [], []
        self._engine_network = None
        self._steps_per_command = int(self.params.steps_per_command)
        for key in ("error", "rate"):
            self._groups[self._gid[key], G_FIRE] = int(self.groups[key].variables["fire_index"].get_value())
        self._command_group = self._gid["command"]
        self._command_start = int(c.groups[self._command_group, G_START])
        self._pack_arguments()

    def _pack_arguments(self):
        """The kernel's arguments after the step count, in its order (again whenever an array is replaced)."""
        c = self.compiled
        self._arguments = (self._groups, c.group_floats, c.pathways, c.pathway_clip, c.indptr, c.post, self._weight,
                           self._v, self._lastspike, self._notref, self._var, self._spikes, self._spike_start,
                           self._spike_count, self._new_spikes, self._record, self._rec_index, self._rec_step,
                           self._rec_n, self._monitor, self._monitor_period, self._monitor_out)

    # --- the kernel ------------------------------------------------------------------------------
    def advance(self, n_steps):
        """Compute the next ``n_steps`` steps."""
        if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 0):
            raise FastEngineError(f"FastPDController.advance.n_steps: must be an integer >= 0 (got {n_steps!r})")
        end = self.step + int(n_steps)
        if len(self._monitor):
            rows = -(-end // self._monitor_period)
            if rows > self._monitor_out.shape[0]:
                grown = np.zeros((max(rows, 2 * self._monitor_out.shape[0]), len(self._monitor)))
                grown[:self._monitor_out.shape[0]] = self._monitor_out
                self._monitor_out = grown
                self._pack_arguments()
        while self.step < end:
            self.step += int(advance_controller(self.step, end - self.step, *self._arguments))
            if self.step < end:  # the spike record is full
                size = 2 * len(self._rec_index)
                for name in ("_rec_index", "_rec_step"):
                    grown = np.zeros(size, dtype=np.int64)
                    grown[:len(getattr(self, name))] = getattr(self, name)
                    setattr(self, name, grown)
                self._pack_arguments()

    def _last_spikes(self, key):
        g = self._gid[key]
        start = self._spike_start[g]
        return self._spikes[start:start + self._spike_count[g]] - self.compiled.groups[g, G_START]

    # --- host interface ------------------------------------------------------------------------
    def set_input(self, error_rad, rate_rad_s):
        """As :meth:`SpikingPDController.set_input` (the same neurons fire from the next step on)."""
        e_low, e_scale, e_top, r_low, r_scale, r_top = self._encode_constants
        e, r = float(error_rad), float(rate_rad_s)
        if not (math.isfinite(e) and math.isfinite(r)):
            raise ControllerParameterError(
                f"SpikingPDController.set_input: error and rate must be finite (got {error_rad!r}, {rate_rad_s!r})")
        self._groups[self._gid["error"], G_FIRE] = min(max(int(round((e - e_low) * e_scale)), 0), e_top)
        self._groups[self._gid["rate"], G_FIRE] = min(max(int(round((r - r_low) * r_scale)), 0), r_top)

    def input_indices(self):
        return int(self._groups[self._gid["error"], G_FIRE]), int(self._groups[self._gid["rate"], G_FIRE])

    def command_index(self):
        g = self._command_group  # (the first spike of the command group's last step, as _last_spikes gives)
        if self._spike_count[g]:
            return int(self._spikes[self._spike_start[g]]) - self._command_start
        return -1

    def b_count_now(self):
        return int(self._spike_count[self._gid["b"]])

    def add_host_operation(self, function):
        """Call ``function()`` at the end of the first step of every command period (t = 0 first),
        as the base class's ``network_operation``; returns ``function``."""
        self._host.append(function)
        return function

    def run(self, duration_s, report=None):
        """One run of ``duration_s`` seconds: the steps, the host operations, the records."""
        n_end = self.step + int(np.int64((float(duration_s) + 1e-3 * self.compiled.dt_s) / self.compiled.dt_s))
        period = self._steps_per_command
        recording = self.b_count_recorder is not None
        while self.step < n_end:
            tick = -(-self.step // period) * period  # the next step that ends a host tick
            self.advance(min(tick, n_end - 1) - self.step + 1)
            if tick < n_end:
                if recording:
                    self._b_count_t.append(tick * self.compiled.dt_s)
                    self._b_count.append(self.b_count_now())
                for function in self._host:
                    function()

    @property
    def engine_network(self):
        """A Brian2 Network of one ``network_operation`` (``when="end"``, every command period) that
        computes each period's steps at its end; a closed loop runs it instead of :attr:`network`."""
        if self._engine_network is None:
            operation = b2.NetworkOperation(self._end_of_period, dt=self.params.command_period, when="end",
                                            name="fast_controller_engine")
            self._engine_timestep = operation.clock.variables["timestep"]
            self._engine_network = b2.Network(operation, name="fast_controller_engine_network")
            self._engine_network.schedule = list(LOIHI_SCHEDULE)
        return self._engine_network

    def _end_of_period(self):
        target = (int(self._engine_timestep.get_value().item()) + 1) * self._steps_per_command
        if target > self.step:
            self.advance(target - self.step)

    # --- records -------------------------------------------------------------------------------
    def spikes_of(self, key):
        """Every spike of a group named in ``record_groups`` (or R±): (indices, steps), in order."""
        g = self._gid[key]
        if not self._record[g]:
            raise FastEngineError(f"FastPDController.spikes_of: group {key!r} is not recorded")
        n = int(self._rec_n[0])
        index, step = self._rec_index[:n], self._rec_step[:n]
        c = self.compiled
        mine = (index >= c.groups[g, G_START]) & (index < c.groups[g, G_STOP])
        return index[mine] - c.groups[g, G_START], step[mine].copy()

    def weights(self):
        if not len(self._monitor):
            raise ControllerParameterError("SpikingPDController.weights: built with record=False (no monitor)")
        rows = -(-self.step // self._monitor_period)
        t = np.arange(rows) * self._monitor_period * self.compiled.dt_s
        return t, self._monitor_out[:rows, 0].copy(), self._monitor_out[:rows, 1].copy()

    def reward_spike_times(self):
        if self.r_plus_monitor is None:
            raise ControllerParameterError("SpikingPDController.reward_spike_times: built with record=False")
        return tuple(self.spikes_of(key)[1] * self.compiled.dt_s for key in ("r_plus", "r_minus"))

    def plastic_weights(self):
        """Every plastic weight now, per pathway name, in Brian2's synapse order."""
        out = {}
        for key in ("ff_plus_b", "ff_minus_b"):
            name = self.synapses[key].name
            out[name] = self._weight[self.compiled.synapse_position[name]].copy()
        return out


def take_over_controller(parts):
    """Closed-loop parts (:class:`models.loop.closed_loop.LoopParts`) with their spiking PD, if any, on
    the compiled kernel: the loop runs its :attr:`FastPDController.engine_network` instead of
    the Brian2 network; the same commands (``tests/test_fast_controller.py``)."""
    from models.loop.closed_loop import SpikingPdAdapter

    if not isinstance(parts.controller, SpikingPdAdapter) or isinstance(parts.controller.controller,
                                                                         FastPDController):
        return parts
    snn_pd = parts.controller.controller
    fast = FastPDController.from_spiking(snn_pd)
    parts.controller = SpikingPdAdapter(fast)
    parts.networks = [fast.engine_network if net is snn_pd.network else net for net in parts.networks]
    return parts


def build_fast_controller(params=None, adaptive=True, record=True):
    """:func:`models.control.controller_snn.build_controller_network` on the compiled kernel."""
    return FastPDController(params, adaptive=adaptive, record=record)
