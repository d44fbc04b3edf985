"""A compiled executor for the project's Brian2 spiking networks, spike for spike the same.

Brian2 stays the definition of every network: :func:`compile_network` reads a built
:class:`brian2.Network` (its groups' equations, thresholds, resets, refractory periods and
namespaces, its synapses' ``i``, ``j``, ``w`` and ``on_pre`` statements, and Brian2's own order of
the objects in the schedule) and turns it into flat arrays that one Numba kernel executes, step
by step, in the order of :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`:

1. ``groups``: each compartment's ``not_refractory = (n - lastspike_step) >= refractory_steps``
   (always true for a group without refractoriness, whose refractory period is one step); a
   non-refractory compartment decays, ``v = exp(-dt/tau_v) · v`` (the factor computed once, with
   the same C ``exp`` of the same ``(-dt)/tau_v`` that Brian2's generated code computes);
2. ``synapses``: each synaptic pathway in Brian2's order (sorted by name within the slot), for
   each neuron that spiked in the previous step (ascending index), each of its synapses
   (ascending synapse index): ``v_post += w`` and, where the statement is there,
   ``v_post += w · (event_count_pre - 1)``, both only when the target is not refractory, as two
   separate float additions like Brian2's loop;
3. ``before_thresholds``: the input layer takes this step's event count of each cell from the
   ring buffer (and clears the slot), like the Cython function of :mod:`models.vision.hough_snn`;
4. ``thresholds``: ``v > v_th and not_refractory`` (input cells: ``event_count > 0``);
5. ``resets``: ``v = 0``.

Every operation is the same IEEE double operation in the same order as Brian2's Cython code
(the reference: :func:`models.brian_setup.configure_brian`'s default target; Brian2's NumPy
target applies each ``on_pre`` statement to all synapses before the next, the same additions in
another order), so the spikes are identical (``tests/test_fast_vision.py`` checks every spike of
every layer, in open and in closed loop). The shortcuts change no spike:

- an addition of ``w · 0`` is skipped (it could only turn -0.0 into +0.0);
- a ``|v|`` below 2^-56 of the smallest weight into its group is set to 0 instead of decaying
  through the slow subnormal numbers (the next weight added absorbs such a ``v`` exactly,
  ``v + w == w``, and it is far below every threshold), at the decay of every
  :func:`_flush_period`-th step (up to 16; in between such a ``v`` is Brian2's and stays far above
  the subnormal numbers), so ``v`` equals Brian2's wherever Brian2's is above that bound;
- where a group's refractory period is one step, its threshold >= 0 and its decay factor in
  [0, 1] (:data:`MODE_FUSED`, the Hough and angle layers), the threshold test of a step and the
  decay of the next are one vectorised pass (the proof is at :data:`MODE_FUSED`), except in the
  last step of a call, so that ``v`` between calls is that of the step computed; other groups
  (:data:`MODE_SCAN`) are tested and decayed step by step as Brian2 does;
- the 200-sample moving average of the memory's angle is computed from the NumPy sums (the
  same pairwise additions, :func:`_pairwise_sum`) of a table of the doubled angles' sines and
  cosines over the window, kept by the kernel, bit for bit the value of
  :func:`models.vision.hough_geometry.doubled_angle_mean` on the window.

A network with anything the kernel does not know (another equation, a plastic or delayed
synapse, another ``on_pre``) is refused with :class:`FastEngineError`; it then runs on Brian2 as
before.

The cost per step is one vectorised pass over the compartments (the fused threshold test and
decay; a chunk of 256 with a spike is read again) plus one addition per delivered synaptic event;
the input cells are read from lists the feed keeps per step. One kernel call computes a
millisecond (20 steps) and the window's sums; its tables and most of its state are two flat
arrays (:meth:`NetworkExecutor._pack`), so that the call passes few arguments.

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

import math

import brian2 as b2
import numpy as np

from numba import njit

from loihi_constraints.compartment import parameters_of
from models.vision import hough_geometry as geometry
from models.errors import ModelError
from models.vision.hough_snn import HoughNetworkError, SpikingHoughNetwork
from models.vision.input_queue import F_T0_US, FEED_OK, feed_parameters, queue_events
from plant.angles import wrap_axial

__all__ = [
    "FastEngineError",
    "CompiledNetwork",
    "compile_network",
    "NetworkExecutor",
    "FastHoughNetwork",
    "estimate_angles_fast",
    "executes",
    "build_fast_parts",
    "run_closed_loop_fast",
    "closed_loop_trial",
    "MODE_SCAN",
    "MODE_FUSED",
    "numpy_sum",
    "doubled_angle_mean_of_sums",
]

# The statements the kernel executes, exactly as loihi_constraints.compartment writes them.
# A group with a one-step refractory period has no refractoriness at all (loihi_constraints.compartment):
# its decay has no "(unless refractory)" and the synapses into it no "* int(not_refractory_post)".
_LIF_DECAY_EQUATION = "dv/dt = -v / tau_v : 1 (unless refractory)"
_LIF_DECAY_EQUATION_NO_REFRACTORY = "dv/dt = -v / tau_v : 1"
_LIF_NO_DECAY_EQUATION = "v : 1"
_LIF_THRESHOLD = "v > v_th"
_LIF_RESET = "v = 0"
_REFRACTORY_GATE = " * int(not_refractory_post)"
_ON_PRE_WEIGHT = "v_post += w" + _REFRACTORY_GATE
_ON_PRE_COUNT = "v_post += w * (event_count_pre - 1)" + _REFRACTORY_GATE
_INPUT_THRESHOLD = "event_count > 0"

#: Kinds of compartment in :class:`CompiledNetwork`.
KIND_INPUT, KIND_LIF = 0, 1


class FastEngineError(ModelError, ValueError):
    """The network holds something the compiled kernel cannot execute exactly; the message names
    the object, what it holds and what the kernel accepts."""


def _normalise(code):
    return [" ".join(line.split()) for line in str(code).strip().splitlines() if line.strip()]


def _timestep(duration_s, dt_s):
    """Brian2's ``_timestep``: the whole steps in a duration (with its 1e-3·dt tolerance)."""
    return int(np.int64((duration_s + 1e-3 * dt_s) / dt_s))


class CompiledNetwork:
    """A Brian2 network as flat arrays: every compartment in one index space, every pathway in CSR.

    Attributes
    ----------
    group_names : list of str
        Brian2 names of the groups, in the order of the index space.
    group_start, group_stop : numpy.ndarray
        Global index range of each group (int64).
    kind : numpy.ndarray
        :data:`KIND_INPUT` or :data:`KIND_LIF` per compartment (int8).
    decay_factor : numpy.ndarray
        ``exp(-dt/tau_v)`` per compartment, 1.0 where there is no decay (``v · 1.0 == v`` exactly).
    v_th : numpy.ndarray
        Threshold per compartment (weight units).
    refractory_steps : numpy.ndarray
        Brian2's ``_timestep(refractory, dt)`` per compartment (int64; 0 for input cells).
    pathway_names : list of str
        Brian2 names of the synaptic pathways in the order Brian2 runs them.
    pathway_source : numpy.ndarray
        Source group of each pathway (index into ``group_names``).
    pathway_target : numpy.ndarray
        Target group of each pathway.
    pathway_indptr_base : numpy.ndarray
        Offset of each pathway's row pointers in :attr:`indptr`.
    pathway_count_term : numpy.ndarray
        Whether the pathway also adds ``w · (event_count_pre - 1)`` (bool).
    pathway_uniform, pathway_weight : numpy.ndarray
        Whether all synapses of a pathway have one weight, and that weight (the same float).
    indptr, post, weight : numpy.ndarray
        Concatenated CSR of all pathways by presynaptic neuron (uint64, uint32, float64): synapses of neuron ``i`` of
        pathway ``p`` are ``indptr[base_p + i] .. indptr[base_p + i + 1]`` (ascending Brian2
        synapse index), targets in the global index space.
    group_kind, group_factor, group_v_th, group_refractory : numpy.ndarray
        The same per group (every compartment of a group has the same values).
    group_flush : numpy.ndarray
        Per group, the |v| below which v is set to 0 at the decay: 2^-56 times the smallest
        non-zero |w| into the group (0 where the threshold is not above it). Such a v is absorbed
        exactly by the next weight added (``v + w == w``) and fires nothing, so the spikes are
        those of Brian2; ``v`` differs from Brian2's only where Brian2's is below this bound.
    neuron_group : numpy.ndarray
        Group of each compartment (int64).
    input_group : int
        Index of the input group (-1 when there is none).
    dt_s : float
        Step (s).
    """

    def __init__(self, **arrays):
        self.__dict__.update(arrays)

    @property
    def n_neurons(self):
        """Compartments (and input cells) in all."""
        return int(self.group_stop[-1]) if len(self.group_stop) else 0

    def group_slice(self, name):
        """Global index range of the group called ``name``."""
        g = self.group_names.index(name)
        return slice(int(self.group_start[g]), int(self.group_stop[g]))


def _group_is_input(group):
    return "event_count" in group.variables and parameters_of(group) is None


def _compile_group(group, dt_s):
    """(kind, decay factor, threshold, refractory steps) of one NeuronGroup, or FastEngineError."""
    name = group.name
    threshold = _normalise(group.events.get("spike", ""))
    if _group_is_input(group):
        if threshold != [_INPUT_THRESHOLD]:
            raise FastEngineError(f"compile_network: input group {name} has threshold {threshold!r}; "
                                  f"the kernel executes only {_INPUT_THRESHOLD!r}")
        return KIND_INPUT, 1.0, 0.0, 0
    if parameters_of(group) is None:
        raise FastEngineError(f"compile_network: group {name} is neither a loihi_constraints.compartment.lif_group nor an "
                              "event input group")
    equations = _normalise(str(group.user_equations))
    reset = _normalise(group.event_codes.get("spike", ""))
    if threshold != [_LIF_THRESHOLD] or reset != [_LIF_RESET]:
        raise FastEngineError(f"compile_network: group {name} has threshold {threshold!r} and reset {reset!r}; "
                              f"the kernel executes only {_LIF_THRESHOLD!r} and {_LIF_RESET!r}")
    first = " ".join(equations[0].split()) if equations else ""
    refractory = group._refractory
    if first == " ".join(_LIF_DECAY_EQUATION_NO_REFRACTORY.split()) and refractory is False:
        tau_v = float(group.namespace["tau_v"])
        factor = math.exp((-dt_s) / tau_v)  # as below
    elif first == " ".join(_LIF_DECAY_EQUATION.split()):
        tau_v = float(group.namespace["tau_v"])
        # Brian2's generated code: _lio_2 = (- dt) / tau_v; _lio_3 = exp(_lio_2); _v = _lio_3 * v
        factor = math.exp((-dt_s) / tau_v)
    elif first == _LIF_NO_DECAY_EQUATION:
        factor = 1.0
    else:
        raise FastEngineError(f"compile_network: group {name} has equations {equations!r}; the kernel executes "
                              f"{_LIF_DECAY_EQUATION!r} or {_LIF_NO_DECAY_EQUATION!r}")
    extra = [line for line in equations[1:] if "(constant)" not in line]
    if extra:
        raise FastEngineError(f"compile_network: group {name} has further equations {extra!r} that change in a run; "
                              "the kernel executes only v")
    v_th = float(group.namespace["v_th"])
    if refractory is False:
        # no refractoriness: the same spikes as a refractory period of one step
        return KIND_LIF, factor, v_th, 1
    if isinstance(refractory, str):
        raise FastEngineError(f"compile_network: group {name} has a refractory condition {refractory!r}; the kernel "
                              "executes only a fixed refractory period")
    steps = _timestep(float(refractory), dt_s)
    if steps < 1:
        raise FastEngineError(f"compile_network: group {name} has refractory period {refractory}; the kernel "
                              "needs >= 1 step (loihi_constraints.compartment.lif_group's range)")
    return KIND_LIF, factor, v_th, steps


def _pathway_terms(synapses):
    """Whether the pathway adds the event-count term, or FastEngineError for other statements."""
    statements = _normalise(synapses.pre.code)
    target = synapses.target.source if isinstance(synapses.target, b2.Subgroup) else synapses.target
    if getattr(target, "_refractory", None) is False:
        # a target without refractoriness: the statements carry no refractory gate
        statements = [line + _REFRACTORY_GATE for line in statements]
    if statements == [_ON_PRE_WEIGHT]:
        return False
    if statements == [_ON_PRE_WEIGHT, _ON_PRE_COUNT]:
        return True
    raise FastEngineError(f"compile_network: synapses {synapses.name} execute {statements!r} on a spike; the "
                          f"kernel executes {_ON_PRE_WEIGHT!r}, optionally followed by {_ON_PRE_COUNT!r}")


def compile_network(network):
    """Read a built Brian2 network of :mod:`loihi_constraints.compartment` groups into a :class:`CompiledNetwork`.

    Parameters
    ----------
    network : brian2.Network
        The network (its schedule must be :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`). Monitors,
        the input reader and network operations are ignored (the executor does their work).

    Returns
    -------
    CompiledNetwork

    Raises
    ------
    FastEngineError
        Anything the kernel does not execute exactly as Brian2 does.
    """
    from loihi_constraints.compartment import LOIHI_SCHEDULE

    schedule = list(network.schedule) if network.schedule is not None else list(b2.prefs.core.network.default_schedule)
    if schedule != list(LOIHI_SCHEDULE):
        raise FastEngineError(f"compile_network: network {network.name} has schedule {schedule}; the kernel executes "
                              f"{LOIHI_SCHEDULE}")
    groups = sorted((obj for obj in network.objects if isinstance(obj, b2.NeuronGroup)), key=lambda g: g.name)
    synapses = [obj for obj in network.objects if isinstance(obj, b2.Synapses)]
    if not groups:
        raise FastEngineError(f"compile_network: network {network.name} has no NeuronGroup")
    dt_s = float(groups[0].clock.dt_)
    for group in groups:
        if float(group.clock.dt_) != dt_s:
            raise FastEngineError(f"compile_network: group {group.name} has dt {group.clock.dt}; all groups need "
                                  f"the same step ({dt_s} s)")
    names, starts, stops = [], [], []
    kind, factor, v_th, refractory = [], [], [], []
    input_group = -1
    offset = 0
    for g, group in enumerate(groups):
        k, f, th, r = _compile_group(group, dt_s)
        if k == KIND_INPUT:
            if input_group >= 0:
                raise FastEngineError(f"compile_network: network {network.name} has two input groups "
                                      f"({names[input_group]}, {group.name}); the kernel takes one")
            input_group = g
        n = len(group)
        names.append(group.name)
        starts.append(offset)
        offset += n
        stops.append(offset)
        kind.append(np.full(n, k, dtype=np.int8))
        factor.append(np.full(n, f))
        v_th.append(np.full(n, th))
        refractory.append(np.full(n, r, dtype=np.int64))
    index_of = {group.name: g for g, group in enumerate(groups)}

    def underlying(obj):
        return obj.source if isinstance(obj, b2.Subgroup) else obj

    # Brian2's order of the pathways in the "synapses" slot (sorted by when, order, name).
    order = {obj.name: position for position, obj in enumerate(network.sorted_objects)}
    pathways = []
    for syn in synapses:
        if underlying(syn.source).name not in index_of or underlying(syn.target).name not in index_of:
            raise FastEngineError(f"compile_network: synapses {syn.name} connect groups outside network {network.name}")
        if input_group >= 0 and index_of[underlying(syn.target).name] == input_group:
            raise FastEngineError(f"compile_network: synapses {syn.name} target the input group")
        if len(syn._pathways) != 1 or syn._pathways[0] is not syn.pre:
            raise FastEngineError(f"compile_network: synapses {syn.name} have pathways other than on_pre")
        lif = parameters_of(syn)
        if lif is not None and lif.plastic:
            raise FastEngineError(f"compile_network: synapses {syn.name} are plastic; the kernel has fixed weights")
        if float(syn.clock.dt_) != dt_s:
            raise FastEngineError(f"compile_network: synapses {syn.name} have dt {syn.clock.dt}; need {dt_s} s")
        delays = np.asarray(syn.pre.variables["delay"].get_value()) if "delay" in syn.pre.variables else np.zeros(1)
        if np.any(delays != 0):
            raise FastEngineError(f"compile_network: synapses {syn.name} have delays up to {delays.max()} s; "
                                  "the kernel "
                                  "executes only the one-step transmission (delay 0)")
        pathways.append((order[syn.pre.name], syn))
    pathways.sort(key=lambda item: item[0])

    indptr_parts, post_parts, weight_parts = [], [], []
    pathway_names, pathway_source, pathway_target, pathway_base, pathway_count = [], [], [], [], []
    base, synapse_offset = 0, 0
    for _, syn in pathways:
        # _synaptic_pre/_post index the underlying groups (also when a subgroup was connected)
        g_src, g_tgt = index_of[underlying(syn.source).name], index_of[underlying(syn.target).name]
        count_term = _pathway_terms(syn)
        if count_term and g_src != input_group:
            raise FastEngineError(f"compile_network: synapses {syn.name} read event_count_pre from a group that is "
                                  "not the input group")
        pre = np.asarray(syn.variables["_synaptic_pre"].get_value(), dtype=np.int64)
        post = np.asarray(syn.variables["_synaptic_post"].get_value(), dtype=np.int64)
        weight = np.asarray(syn.variables["w"].get_value(), dtype=np.float64)
        by_pre = np.argsort(pre, kind="stable")  # ascending synapse index within each neuron
        n_src = len(groups[g_src])
        counts = np.bincount(pre, minlength=n_src)
        indptr_parts.append(synapse_offset + np.concatenate(([0], np.cumsum(counts))).astype(np.int64))
        post_parts.append(post[by_pre] + starts[g_tgt])
        weight_parts.append(weight[by_pre])
        pathway_names.append(syn.pre.name)
        pathway_source.append(g_src)
        pathway_target.append(g_tgt)
        pathway_base.append(base)
        pathway_count.append(count_term)
        base += n_src + 1
        synapse_offset += len(pre)

    def cat(parts, dtype):
        return np.ascontiguousarray(np.concatenate(parts).astype(dtype)) if parts else np.zeros(0, dtype=dtype)

    group_kind = np.asarray([int(k[0]) for k in kind], dtype=np.int8)
    group_factor = np.asarray([float(f[0]) for f in factor])
    group_v_th = np.asarray([float(t[0]) for t in v_th])
    group_refractory = np.asarray([int(r[0]) for r in refractory], dtype=np.int64)
    # A |v| below 2^-56 · (smallest non-zero |w| into the group) is absorbed exactly by the next
    # weight added (v + w == w) and, below the threshold, fires nothing: it is set to 0 instead of
    # decaying through the slow subnormal numbers. Only where the threshold is above that bound.
    smallest = np.full(len(groups), np.inf)
    for (_, syn), weights in zip(pathways, weight_parts):
        nonzero = np.abs(weights[weights != 0])
        if nonzero.size:
            g_tgt = index_of[underlying(syn.target).name]
            smallest[g_tgt] = min(smallest[g_tgt], float(nonzero.min()))
    group_flush = np.where(np.isfinite(smallest), np.ldexp(np.where(np.isfinite(smallest), smallest, 0.0), -56), 0.0)
    group_flush = np.where(group_v_th > group_flush, group_flush, 0.0)
    neuron_group = np.repeat(np.arange(len(groups), dtype=np.int64), np.diff(np.concatenate(([0], stops))))

    return CompiledNetwork(
        group_kind=group_kind, group_factor=group_factor, group_v_th=group_v_th,
        group_refractory=group_refractory, group_flush=group_flush,
        neuron_group=neuron_group,
        group_names=names, group_start=np.asarray(starts, dtype=np.int64), group_stop=np.asarray(stops, dtype=np.int64),
        kind=cat(kind, np.int8), decay_factor=cat(factor, np.float64), v_th=cat(v_th, np.float64),
        refractory_steps=cat(refractory, np.int64), pathway_names=pathway_names,
        pathway_source=np.asarray(pathway_source, dtype=np.int64),
        pathway_target=np.asarray(pathway_target, dtype=np.int64),
        pathway_indptr_base=np.asarray(pathway_base, dtype=np.int64),
        pathway_count_term=np.asarray(pathway_count, dtype=np.bool_),
        pathway_uniform=np.asarray([w.size > 0 and bool(np.all(w == w[0])) for w in weight_parts], dtype=np.bool_),
        pathway_weight=np.asarray([float(w[0]) if w.size else 0.0 for w in weight_parts]),
        # unsigned: the compiled loops then index without a negative-index check (twice as fast)
        indptr=cat(indptr_parts, np.uint64), post=cat(post_parts, np.uint32), weight=cat(weight_parts, np.float64),
        input_group=int(input_group), dt_s=dt_s)


#: Block of input cells tested together before looking at each (lets the compiler vectorise the
#: test of a block; most blocks hold no event).
_BLOCK = 16
#: Compartments of one vectorised threshold pass; a chunk with spikes is read again for them
#: [chosen: a long chunk keeps the vectorised loop's overhead small (3600 Hough compartments: 15
#: chunks), a short one keeps the second reading short: groups of up to _SMALL_GROUP compartments
#: (the 270 angle compartments, whose memory fires every step) take _SMALL_CHUNK].
_CHUNK = 256
_SMALL_GROUP, _SMALL_CHUNK = 1024, 64

#: How a group's threshold test and decay are executed (:class:`NetworkExecutor` picks per group).
#: ``MODE_SCAN``: step by step as Brian2 (decay, synapses, threshold test of every compartment);
#: always exact. ``MODE_FUSED``: the threshold test of step n and the decay of step n + 1 in one
#: pass: each compartment above the threshold is a spike of step n and keeps its v (the reset
#: sets it to 0, whose decay is 0), every other one is decayed now; a second pass, only when there
#: were spikes, takes the compartments still above the threshold, in ascending order. Nothing
#: reads or changes v between the two (the reset changes only the spiking compartments), so v is
#: Brian2's; the last step of each kernel call is not fused (v between calls is that of the step
#: computed). Exact when the refractory period is 1 step (no compartment is refractory at the
#: decay or the threshold), the threshold is >= 0 and the decay factor is in [0, 1]: a
#: compartment with ``v <= v_th`` then has ``fl(f·v) <= v_th`` (``0 <= fl(f·v) <= v`` for
#: ``v >= 0``; ``fl(f·v) <= 0 <= v_th`` for ``v < 0``; a flushed v is 0), so after the pass exactly
#: the spiking compartments are above the threshold.
MODE_SCAN, MODE_FUSED = 0, 1

# Columns of NetworkExecutor's int64 group table, float64 group table and int64 pathway table.
_G_START, _G_STOP, _G_KIND, _G_REFRACTORY, _G_MODE, _G_FLUSH_PERIOD = range(6)
_GF_FACTOR, _GF_V_TH, _GF_FLUSH = range(3)
_P_SOURCE, _P_TARGET, _P_BASE, _P_COUNT, _P_UNIFORM = range(5)
# Entries of the header of NetworkExecutor's int64 array (scalars, then where each table starts).
(_S_RECORDED, _S_WINDOW_HEAD, _S_WINDOW_TOTAL, _S_INPUT_GROUP, _S_RING_STEPS, _S_ALWAYS_SCAN, _S_WINDOW_VIEW,
 _S_WINDOW_SAMPLES, _S_WINDOW_SAMPLES_NOW, _S_N_GROUPS, _S_N_PATHWAYS, _S_N_VIEWS, _S_GROUPS_AT, _S_PATHWAYS_AT,
 _S_VIEWS_AT, _S_LIST_COUNT_AT, _S_LISTS_AT, _S_RING_AT, _S_RING_LENGTH, _S_GROUPS_F_AT, _S_WEIGHTS_AT,
 _S_TABLE_AT, _S_TABLE_LENGTH, _S_WORK_AT, _S_WORK_LENGTH, _S_VIEW_SIZES, _S_WATCH_GROUP, _S_WATCH_ACTIVE_STEPS,
 _S_WATCH_LAST_STEP, _S_HEADER) = range(30)
#: Most steps between two flushes of a group's small ``v`` (see :func:`_flush_period`).
_MAX_FLUSH_PERIOD = 16


#: NumPy's block of its pairwise summation (``PW_BLOCKSIZE``).
_PAIRWISE_BLOCK = 128
#: Depth of the explicit stack of :func:`_pairwise_sum` (halving 2^63 elements down to one block).
_PAIRWISE_DEPTH = 64


@njit(cache=True, nogil=True)
def _pairwise_block(a, lo, n):
    """NumPy's pairwise sum of ``a[lo : lo + n]`` for ``n <= 128``: one pass, 8 accumulators."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise_sum(a, lo, n, frames, partial):
    """NumPy's pairwise summation of ``a[lo : lo + n]`` (``DOUBLE_pairwise_sum``), bit for bit.

    The same additions in the same order: blocks of up to 128 (:func:`_pairwise_block`), a longer
    range split into halves at a multiple of 8, ``sum(left) + sum(right)``. The recursion runs on
    an explicit stack (``frames``: int64 (3, 64), ``partial``: float64 (64,)), because a cached
    recursive Numba function can crash when it is loaded from the cache.
    """
    if n <= _PAIRWISE_BLOCK:
        return _pairwise_block(a, lo, n)
    # frames[:, d] = (start, length, state) of the range at depth d; state 0: not split yet,
    # 1: its left half is being summed, 2: its right half (partial[d] holds the left's sum)
    top = 0
    frames[0, 0] = lo
    frames[1, 0] = n
    frames[2, 0] = 0
    while True:
        f_lo = frames[0, top]
        f_n = frames[1, top]
        if f_n > _PAIRWISE_BLOCK:
            half = f_n // 2
            half -= half % 8
            frames[2, top] = 1
            top += 1
            frames[0, top] = f_lo
            frames[1, top] = half
            frames[2, top] = 0
            continue
        value = _pairwise_block(a, f_lo, f_n)
        top -= 1
        while top >= 0 and frames[2, top] == 2:  # both halves done: add them, go up
            value = partial[top] + value
            top -= 1
        if top < 0:
            return value
        # the left half of frames[:, top] is done: keep it, sum the right half
        partial[top] = value
        frames[2, top] = 2
        p_lo = frames[0, top]
        p_n = frames[1, top]
        half = p_n // 2
        half -= half % 8
        top += 1
        frames[0, top] = p_lo + half
        frames[1, top] = p_n - half
        frames[2, top] = 0


def numpy_sum(values):
    """``numpy.sum`` of a 1-d float64 array as the kernel computes it (:func:`_pairwise_sum`): for tests."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    frames = np.zeros((3, _PAIRWISE_DEPTH), dtype=np.int64)
    return 0.0 + _pairwise_sum(values, 0, len(values), frames, np.zeros(_PAIRWISE_DEPTH))


@njit(cache=True, nogil=True)
def _sort_ascending(a, lo, n):
    """Insertion sort of ``a[lo : lo + n]`` (a few entries)."""
    for k in range(lo + 1, lo + n):
        x = a[k]
        position = k
        while position > lo and a[position - 1] > x:
            a[position] = a[position - 1]
            position -= 1
        a[position] = x


@njit(cache=True, nogil=True)
def _advance_kernel(step0, n_steps, ints, floats, indptr, post, weight, v, last_step, event_count, counts,
                    slot_events, slot_cells, rec):
    """Compute steps ``step0 .. step0 + n_steps - 1``; returns the steps computed, fewer when ``rec``
    has no room for another step's spikes (see :class:`NetworkExecutor` for the arrays).

    ``ints`` (int64) holds the scalars (``_S_*``), the group, pathway and view tables, each
    group's spikes of the last step (``lists``, ``list_count``) and the window's ring; ``floats``
    the groups' decay factors, thresholds and flush bounds, the pathways' uniform weights, the
    window's table and its sums. ``lists[group_start[g] : group_start[g] + list_count[g]]`` holds
    group g's spikes of the previous step (ascending) on entry, and those of the last step
    computed on return. Spikes of the recorded views are appended to ``rec``.
    """
    scalars = ints
    n_groups = ints[_S_N_GROUPS]
    n_pathways = ints[_S_N_PATHWAYS]
    n_total = v.shape[0]
    at = ints[_S_GROUPS_AT]
    groups = ints[at:at + 6 * n_groups].reshape((n_groups, 6))
    at = ints[_S_PATHWAYS_AT]
    pathways = ints[at:at + 5 * n_pathways].reshape((n_pathways, 5))
    at = ints[_S_VIEWS_AT]
    views = ints[at:at + 3 * ints[_S_N_VIEWS]].reshape((ints[_S_N_VIEWS], 3))
    at = ints[_S_LIST_COUNT_AT]
    list_count = ints[at:at + n_groups]
    at = ints[_S_LISTS_AT]
    lists = ints[at:at + n_total]
    at = ints[_S_RING_AT]
    window_ring = ints[at:at + 5 * ints[_S_RING_LENGTH]].reshape((5, ints[_S_RING_LENGTH]))
    at = ints[_S_GROUPS_F_AT]
    groups_f = floats[at:at + 3 * n_groups].reshape((n_groups, 3))
    at = ints[_S_WEIGHTS_AT]
    pathway_weight = floats[at:at + n_pathways]
    at = ints[_S_TABLE_AT]
    window_table = floats[at:at + 2 * ints[_S_TABLE_LENGTH]].reshape((2, ints[_S_TABLE_LENGTH]))
    at = ints[_S_WORK_AT]
    window_work = floats[at:at + ints[_S_WORK_LENGTH]]
    input_group = scalars[_S_INPUT_GROUP]
    ring_steps = scalars[_S_RING_STEPS]
    always_scan = scalars[_S_ALWAYS_SCAN] != 0
    window_view = scalars[_S_WINDOW_VIEW]
    window_samples = scalars[_S_WINDOW_SAMPLES]
    n_recorded = scalars[_S_RECORDED]
    watch_group = scalars[_S_WATCH_GROUP]
    head = scalars[_S_WINDOW_HEAD]
    total = scalars[_S_WINDOW_TOTAL]
    spikes = lists[:n_total]
    decayed_ahead = 0  # bit g: group g's decay of this step was done by the last step's fused pass
    room = rec.shape[1]
    steps_done = n_steps
    for s in range(n_steps):
        if n_recorded + ints[_S_VIEW_SIZES] > room:  # a step records at most every viewed neuron
            steps_done = s
            break
        n = step0 + s
        # v between two calls is that of the last step computed: no fused pass in the last step
        # (nor in one after which the recording may be full)
        fuse_allowed = s < n_steps - 1 and n_recorded + 2 * ints[_S_VIEW_SIZES] <= room
        # 1. groups: decay of the non-refractory compartments; every flush period, |v| below the
        #    group's flush bound becomes 0 (such a v can change no spike, CompiledNetwork.group_flush;
        #    between two flushes v is Brian2's, and stays far above the subnormal numbers)
        for g in range(n_groups):
            if groups[g, _G_KIND] != KIND_LIF:
                continue
            f = groups_f[g, _GF_FACTOR]
            if f == 1.0 or (decayed_ahead >> g) & 1:
                continue
            flush = groups_f[g, _GF_FLUSH]
            do_flush = flush > 0.0 and n % groups[g, _G_FLUSH_PERIOD] == 0
            # views with indices from 0: the compiler then vectorises these loops
            vg = v[groups[g, _G_START]:groups[g, _G_STOP]]
            r = groups[g, _G_REFRACTORY]
            if r == 1:  # never refractory at this point of a step
                if do_flush:
                    for i in range(vg.shape[0]):
                        x = f * vg[i]
                        vg[i] = x if abs(x) >= flush else 0.0
                else:
                    for i in range(vg.shape[0]):
                        vg[i] = f * vg[i]
            else:
                lg = last_step[groups[g, _G_START]:groups[g, _G_STOP]]
                for i in range(vg.shape[0]):
                    if n - lg[i] >= r:
                        x = f * vg[i]
                        vg[i] = x if (not do_flush or abs(x) >= flush) else 0.0
        decayed_ahead = 0
        # 2. synapses: the previous step's spikes, pathway by pathway in Brian2's order
        for p in range(n_pathways):
            g = pathways[p, _P_SOURCE]
            target = pathways[p, _P_TARGET]
            first = groups[g, _G_START]
            base = pathways[p, _P_BASE] - first
            with_count = pathways[p, _P_COUNT] != 0
            # a target of refractory period 1 step is never refractory here (it fired at most
            # in the previous step): no test. v += w * 0 is skipped (it changes no v but -0.0).
            r_target = groups[target, _G_REFRACTORY]
            check = r_target != 1
            uniform = pathways[p, _P_UNIFORM] != 0  # one weight for all: no weight to load per synapse
            w_all = pathway_weight[p]
            for k in range(first, first + list_count[g]):
                pre = spikes[k]
                count_minus_one = event_count[pre] - 1
                add_count = with_count and count_minus_one != 0
                lo = indptr[base + pre]
                hi = indptr[base + pre + 1]
                if uniform and not check:
                    w = w_all
                    w_count = w * count_minus_one
                    if add_count:
                        for syn in range(lo, hi):
                            j = post[syn]
                            v[j] += w
                            v[j] += w_count
                    else:
                        for syn in range(lo, hi):
                            v[post[syn]] += w
                    continue
                for syn in range(lo, hi):
                    j = post[syn]
                    if check and n - last_step[j] < r_target:
                        continue
                    w = weight[syn]
                    v[j] += w
                    if add_count:
                        v[j] += w * count_minus_one
        # 3. before_thresholds: this step's event counts of the input cells (read and cleared)
        if input_group >= 0:
            i0 = groups[input_group, _G_START]
            for k in range(i0, i0 + list_count[input_group]):
                event_count[spikes[k]] = 0  # only the last step's spiking cells hold a count
            m = 0
            ring_slot = n % ring_steps
            n_cells = groups[input_group, _G_STOP] - i0
            slot0 = ring_slot * n_cells
            if not always_scan:
                # the feed listed the slot's cells: take them, then sort them ascending
                for k in range(slot_events[ring_slot]):
                    c = slot_cells[slot0 + k]
                    event_count[i0 + c] = counts[slot0 + c]
                    counts[slot0 + c] = 0
                    spikes[i0 + k] = i0 + c
                m = slot_events[ring_slot]
                slot_events[ring_slot] = 0
                _sort_ascending(spikes, i0, m)
            else:
                for c0 in range(0, n_cells, _BLOCK):
                    c1 = min(c0 + _BLOCK, n_cells)
                    any_event = 0
                    for c in range(c0, c1):
                        any_event |= counts[slot0 + c]
                    if any_event == 0:
                        continue
                    for c in range(c0, c1):
                        count = counts[slot0 + c]
                        if count > 0:
                            event_count[i0 + c] = count
                            counts[slot0 + c] = 0
                            spikes[i0 + m] = i0 + c
                            m += 1
            list_count[input_group] = m
        # 4. thresholds, 5. resets (and the monitors)
        for g in range(n_groups):
            if groups[g, _G_KIND] != KIND_LIF:
                continue
            a = groups[g, _G_START]
            th = groups_f[g, _GF_V_TH]
            r = groups[g, _G_REFRACTORY]
            m = 0
            stop = groups[g, _G_STOP]
            chunk = _CHUNK if stop - a > _SMALL_GROUP else _SMALL_CHUNK
            if groups[g, _G_MODE] == MODE_FUSED and fuse_allowed and g < 63:
                # the threshold test of this step and the decay of the next in one pass (MODE_FUSED),
                # a chunk at a time; a chunk with spikes is then read again for them (ascending)
                f = groups_f[g, _GF_FACTOR]
                flush = groups_f[g, _GF_FLUSH]
                with_flush = flush > 0.0 and (n + 1) % groups[g, _G_FLUSH_PERIOD] == 0
                for c0 in range(a, stop, chunk):
                    # views with indices from 0: the compiler then vectorises these loops
                    vc = v[c0:min(c0 + chunk, stop)]
                    above = 0
                    if with_flush:
                        for i in range(vc.shape[0]):
                            x = vc[i]
                            fire = x > th
                            above += fire
                            y = f * x
                            y = y if abs(y) >= flush else 0.0
                            vc[i] = x if fire else y
                    else:
                        for i in range(vc.shape[0]):
                            x = vc[i]
                            fire = x > th
                            above += fire
                            vc[i] = x if fire else f * x
                    if above:  # refractory period 1: every compartment above the threshold fires
                        for i in range(vc.shape[0]):
                            if vc[i] > th:
                                spikes[a + m] = c0 + i
                                m += 1
                decayed_ahead |= 1 << g
            else:
                # every compartment, a chunk at a time: one vectorised pass counts those above the
                # threshold, a second one (only when there are any) takes them in ascending order
                for c0 in range(a, stop, chunk):
                    vc = v[c0:min(c0 + chunk, stop)]
                    above = 0
                    for i in range(vc.shape[0]):
                        above += vc[i] > th
                    if above:
                        for i in range(vc.shape[0]):
                            if vc[i] > th and n - last_step[c0 + i] >= r:
                                spikes[a + m] = c0 + i
                                m += 1
            list_count[g] = m
            if g == watch_group and m > 0:  # the starvation counters (models.loop.starvation)
                scalars[_S_WATCH_ACTIVE_STEPS] += 1
                scalars[_S_WATCH_LAST_STEP] = n
            for k in range(a, a + m):
                i = spikes[k]
                last_step[i] = n
                v[i] = 0.0
        for q in range(views.shape[0]):
            g = views[q, 0]
            start = views[q, 1]
            stop = views[q, 2]
            a = groups[g, _G_START]
            for k in range(a, a + list_count[g]):
                i = spikes[k]
                if start <= i < stop:
                    rec[0, n_recorded] = i - start
                    rec[1, n_recorded] = n
                    rec[2, n_recorded] = q
                    n_recorded += 1
                    if q == window_view:
                        window_ring[0, head] = i - start
                        window_ring[1, head] = n
                        head += 1
                        if head == window_samples:
                            head = 0
                        total += 1
    scalars[_S_RECORDED] = n_recorded
    scalars[_S_WINDOW_HEAD] = head
    scalars[_S_WINDOW_TOTAL] = total
    if window_view >= 0:
        _window_sums(step0 + steps_done, window_samples, head, total, window_ring, window_table, window_work,
                     scalars)
    return steps_done


@njit(cache=True, nogil=True)
def _window_sums(now, n_samples, head, total, ring, table, work, scalars):
    """The window's sums (see :attr:`NetworkExecutor.window_sums`) into ``work[0:3]``."""
    m = min(total, n_samples)
    position = head - m
    if position < 0:
        position += n_samples
    count = 0
    values_0 = work[3:3 + n_samples]
    values_1 = work[3 + n_samples:3 + 2 * n_samples]
    for q in range(m):
        if ring[1, position] >= now - n_samples:  # steps ascend: once kept, the rest are kept
            index = ring[0, position]
            values_0[count] = table[0, index]
            values_1[count] = table[1, index]
            count += 1
        position += 1
        if position == n_samples:
            position = 0
    frames = ring[2:5]
    partial = work[3 + 2 * n_samples:]
    work[0] = 0.0 + _pairwise_sum(values_0, 0, count, frames, partial)  # numpy.sum: 0.0 + the pairwise sum
    work[1] = 0.0 + _pairwise_sum(values_1, 0, count, frames, partial)
    work[2] = count
    scalars[_S_WINDOW_SAMPLES_NOW] = count


def _flush_period(factor, flush):
    """Steps between two flushes of a group (1 .. :data:`_MAX_FLUSH_PERIOD`).

    Between two flushes a ``v`` below the bound decays as in Brian2 (it is Brian2's ``v``, and
    absorbed like 0 by the next weight); the period is short enough that such a ``v`` stays 2^30
    above the smallest normal double (2^-1022), so no step computes with subnormal numbers.
    """
    if not (flush > 0.0 and 0.0 < factor < 1.0):
        return 1
    room = math.log2(flush) + 1022.0 - 30.0  # halvings from the bound to 2^-992
    per_step = -math.log2(factor)
    return int(max(1, min(_MAX_FLUSH_PERIOD, math.floor(room / per_step))))


class NetworkExecutor:
    """Runs a :class:`CompiledNetwork` step by step; holds its state.

    Parameters
    ----------
    compiled : CompiledNetwork
    counts : numpy.ndarray, optional
        Ring buffer of the input cells' event counts, ``ring_steps × n_cells`` int32 (slot
        ``(step % ring_steps)·n_cells + cell``), read and cleared at each step.
    ring_steps : int
        Steps in the ring buffer.
    record : iterable of str, or dict
        Names of the groups whose spikes are recorded, or ``{label: (group name, start, stop)}``
        to record the neurons ``start .. stop - 1`` of a group (a Brian2 subgroup) under ``label``,
        with indices counted from ``start``.
    chunk_steps : int
        Most steps one kernel call computes (the recording grows between calls, or between steps
        when a call fills it).
    slot_events, slot_cells : numpy.ndarray, optional
        Kept by whoever fills ``counts``: the number of distinct cells queued in each ring slot
        (int64, ``ring_steps``) and those cells (int64, ``ring_steps × n_cells``, slot-major, any
        order); the kernel reads the listed cells only and empties the slot's list. None: every
        slot is scanned whole at every step.
    window : tuple, optional
        ``(label, n_samples, table)``: keep the last ``n_samples`` spikes recorded under ``label``
        and, after each kernel call, the sums of :attr:`window_sums` over them; ``table`` is a
        float64 array (2, size of the recorded range) of the two values summed per neuron.
    watch : str, optional
        Name of a group whose activity the kernel counts: the steps in which it fired
        (:attr:`watched_active_steps`) and the last of them (:attr:`watched_last_step`), two
        integers updated in each step at no other cost (:mod:`models.loop.starvation`).

    Attributes
    ----------
    step : int
        The next step to compute.
    v : numpy.ndarray
        Every compartment's v (global index space; input cells 0).
    group_mode : numpy.ndarray
        :data:`MODE_FUSED` or :data:`MODE_SCAN` per group: how its threshold test and decay run.

    Notes
    -----
    The kernel takes its tables and most of its state in two flat arrays (``_ints``, ``_floats``,
    laid out by :meth:`_pack`) so that a call passes 14 arguments (Numba's call costs about
    0.07 µs per argument): ``v``, ``last_step``, ``event_count``, the CSR arrays, the input ring
    and ``rec`` (recorded spikes: view-relative index, step, view) are separate.
    """

    def __init__(self, compiled, counts=None, ring_steps=1, record=(), chunk_steps=20, slot_events=None,
                 slot_cells=None, window=None, watch=None):
        self.compiled = c = compiled
        if watch is not None and watch not in c.group_names:
            raise FastEngineError(f"NetworkExecutor.watch: unknown group {watch!r} (known: {c.group_names})")
        self._watch_group = -1 if watch is None else c.group_names.index(watch)
        self.always_scan = slot_events is None or slot_cells is None
        self.slot_events = np.zeros(max(1, int(ring_steps)), dtype=np.int64) if self.always_scan else slot_events
        self.slot_cells = np.zeros(1, dtype=np.int64) if self.always_scan else slot_cells
        if c.input_group >= 0:
            n_cells = int(c.group_stop[c.input_group] - c.group_start[c.input_group])
            if counts is None or len(counts) != n_cells * int(ring_steps) or counts.dtype != np.int32:
                raise FastEngineError(f"NetworkExecutor.counts: need an int32 ring of {ring_steps} × {n_cells} "
                                      f"slots for group {c.group_names[c.input_group]}")
        self.counts = counts if counts is not None else np.zeros(1, dtype=np.int32)
        self.ring_steps = int(ring_steps)
        if not isinstance(record, dict):
            record = {name: (name, 0, None) for name in record}
        self.views = {}
        view_rows = []
        for label, (name, start, stop) in record.items():
            if name not in c.group_names:
                raise FastEngineError(f"NetworkExecutor.record: unknown group {name!r} (known: {c.group_names})")
            g = c.group_names.index(name)
            size = int(c.group_stop[g] - c.group_start[g])
            stop = size if stop is None else int(stop)
            if not 0 <= int(start) < stop <= size:
                raise FastEngineError(f"NetworkExecutor.record: {label} range {start}..{stop} is outside group {name} "
                                      f"(0..{size})")
            self.views[label] = (int(c.group_start[g]) + int(start), int(c.group_start[g]) + stop)
            view_rows.append((g, int(c.group_start[g]) + int(start), int(c.group_start[g]) + stop))
        self._labels = list(self.views)
        self._view_table = np.asarray(view_rows, dtype=np.int64).reshape(-1, 3)
        self._view_sizes = sum(stop - start for _, start, stop in view_rows)
        self.chunk_steps = int(chunk_steps)
        if self.chunk_steps < 1:
            raise FastEngineError(f"NetworkExecutor.chunk_steps: must be >= 1 (got {chunk_steps})")
        self.group_mode = self._threshold_modes()
        self._rec = np.zeros((3, max(1024, 4 * self.chunk_steps * self._view_sizes)), dtype=np.int64)
        #: Whether the recording keeps every spike (grows as needed) or, False, only the newest
        #: (when full, the older half is dropped: a fixed size for a run of any length).
        self.keep_history = True
        self._spikes_cache = {}
        self._window_label = None
        n_samples = 1
        table = np.zeros((2, 1))
        if window is not None:
            label, n_samples, table = window
            if label not in self.views:
                raise FastEngineError(f"NetworkExecutor.window: {label!r} is not recorded (recorded: {self._labels})")
            start, stop = self.views[label]
            table = np.ascontiguousarray(table, dtype=np.float64)
            if table.shape != (2, stop - start) or not (isinstance(n_samples, (int, np.integer)) and n_samples >= 1):
                raise FastEngineError(f"NetworkExecutor.window: need n_samples >= 1 and a table of shape "
                                      f"(2, {stop - start}) (got {n_samples!r}, {table.shape})")
            self._window_label = label
        self._window_samples = int(n_samples)
        self._pack(table)
        self.reset()

    def _threshold_modes(self):
        """:data:`MODE_FUSED` for each LIF group where it is exact (see there), else :data:`MODE_SCAN`."""
        c = self.compiled
        mode = np.full(len(c.group_names), MODE_SCAN, dtype=np.int64)
        for g in range(len(c.group_names)):
            if (c.group_kind[g] == KIND_LIF and c.group_refractory[g] == 1 and c.group_v_th[g] >= 0.0
                    and 0.0 <= c.group_factor[g] < 1.0 and g < 63):
                mode[g] = MODE_FUSED
        return mode

    def _pack(self, window_table):
        """The kernel's tables and state in two flat arrays (fewer arguments: a cheaper call).

        ``self._ints`` (int64): the header (``_S_*``), the group table (columns ``_G_*``), the
        pathway table (``_P_*``), the view table (group, start, stop), ``list_count``, ``lists``
        and the window's ring (rows 0-1: index and step of the last spikes; rows 2-4:
        :func:`_pairwise_sum`'s stack). ``self._floats`` (float64): the groups' factor, threshold
        and flush bound (``_GF_*``), the pathways' uniform weights, the window's table and its
        work area (the sums and count, the two value buffers, the partial sums).
        """
        c = self.compiled
        n_groups, n_pathways, n_views = len(c.group_names), len(c.pathway_source), len(self._view_table)
        groups = np.zeros((n_groups, 6), dtype=np.int64)
        groups[:, _G_START] = c.group_start
        groups[:, _G_STOP] = c.group_stop
        groups[:, _G_KIND] = c.group_kind
        groups[:, _G_REFRACTORY] = c.group_refractory
        groups[:, _G_MODE] = self.group_mode
        groups[:, _G_FLUSH_PERIOD] = [_flush_period(float(c.group_factor[g]), float(c.group_flush[g]))
                                      for g in range(n_groups)]
        pathways = np.zeros((n_pathways, 5), dtype=np.int64)
        pathways[:, _P_SOURCE] = c.pathway_source
        pathways[:, _P_TARGET] = c.pathway_target
        pathways[:, _P_BASE] = c.pathway_indptr_base
        pathways[:, _P_COUNT] = c.pathway_count_term
        pathways[:, _P_UNIFORM] = c.pathway_uniform
        ring_length = max(self._window_samples, _PAIRWISE_DEPTH)
        int_parts = [("groups", groups.size), ("pathways", pathways.size), ("views", self._view_table.size),
                     ("list_count", n_groups), ("lists", c.n_neurons), ("ring", 5 * ring_length)]
        at, offsets = _S_HEADER, {}
        for name, size in int_parts:
            offsets[name] = (at, at + size)
            at += size
        ints = np.zeros(at, dtype=np.int64)
        groups_f = np.zeros((n_groups, 3))
        groups_f[:, _GF_FACTOR] = c.group_factor
        groups_f[:, _GF_V_TH] = c.group_v_th
        groups_f[:, _GF_FLUSH] = c.group_flush
        work_length = 3 + 2 * self._window_samples + _PAIRWISE_DEPTH
        float_parts = [("groups_f", groups_f.size), ("weights", n_pathways), ("table", window_table.size),
                       ("work", work_length)]
        at = 0
        for name, size in float_parts:
            offsets[name] = (at, at + size)
            at += size
        floats = np.zeros(at)
        header = {_S_N_GROUPS: n_groups, _S_N_PATHWAYS: n_pathways, _S_N_VIEWS: n_views,
                  _S_GROUPS_AT: offsets["groups"][0], _S_PATHWAYS_AT: offsets["pathways"][0],
                  _S_VIEWS_AT: offsets["views"][0], _S_LIST_COUNT_AT: offsets["list_count"][0],
                  _S_LISTS_AT: offsets["lists"][0], _S_RING_AT: offsets["ring"][0], _S_RING_LENGTH: ring_length,
                  _S_GROUPS_F_AT: offsets["groups_f"][0], _S_WEIGHTS_AT: offsets["weights"][0],
                  _S_TABLE_AT: offsets["table"][0], _S_TABLE_LENGTH: window_table.shape[1],
                  _S_WORK_AT: offsets["work"][0], _S_WORK_LENGTH: work_length,
                  _S_INPUT_GROUP: c.input_group, _S_RING_STEPS: self.ring_steps,
                  _S_ALWAYS_SCAN: int(self.always_scan),
                  _S_WINDOW_VIEW: self._labels.index(self._window_label) if self._window_label is not None else -1,
                  _S_WINDOW_SAMPLES: self._window_samples, _S_VIEW_SIZES: self._view_sizes,
                  _S_WATCH_GROUP: self._watch_group}
        for key, value in header.items():
            ints[key] = value

        def part(array, name, shape=None):
            lo, hi = offsets[name]
            view = array[lo:hi]
            return view.reshape(shape) if shape is not None else view

        part(ints, "groups")[:] = groups.ravel()
        part(ints, "pathways")[:] = pathways.ravel()
        part(ints, "views")[:] = self._view_table.ravel()
        part(floats, "groups_f")[:] = groups_f.ravel()
        part(floats, "weights")[:] = c.pathway_weight
        part(floats, "table")[:] = window_table.ravel()
        self._ints, self._floats = ints, floats
        # views into the two arrays, for the Python side
        self._scalars = ints[:_S_HEADER]
        self._groups = part(ints, "groups", groups.shape)
        self._pathways = part(ints, "pathways", pathways.shape)
        self._list_count = part(ints, "list_count")
        self._lists = part(ints, "lists")
        self._window_ring = part(ints, "ring", (5, ring_length))
        self._groups_f = part(floats, "groups_f", groups_f.shape)
        self._window_table = part(floats, "table", window_table.shape)
        self._window_work = part(floats, "work")

    def reset(self):
        """Back to step 0: v = 0, no spikes, nothing recorded (the ring buffer is left alone)."""
        c = self.compiled
        n = c.n_neurons
        self.step = 0
        self.v = np.zeros(n)
        self.last_step = np.full(n, -(1 << 40), dtype=np.int64)  # Brian2: lastspike = -10000 s
        self.event_count = np.zeros(n, dtype=np.int32)
        self._lists[:] = 0
        self._list_count[:] = 0
        if not self.always_scan:
            self.slot_events[:] = 0
        self.dropped = 0  # spikes dropped from the recording since the reset (keep_history False)
        for key in (_S_RECORDED, _S_WINDOW_HEAD, _S_WINDOW_TOTAL, _S_WINDOW_SAMPLES_NOW, _S_WATCH_ACTIVE_STEPS):
            self._scalars[key] = 0
        self._scalars[_S_WATCH_LAST_STEP] = -1
        self._window_work[:3] = 0.0
        self._spikes_cache = {}
        self._bind()

    def _bind(self):
        """The kernel's arguments after ``step0, n_steps`` (rebuilt when an array is replaced)."""
        c = self.compiled
        self._arguments = (self._ints, self._floats, c.indptr, c.post, c.weight, self.v, self.last_step,
                           self.event_count, self.counts, self.slot_events, self.slot_cells, self._rec)

    @property
    def spikes(self):
        """Each group's spikes of the last step: ``spikes[group_start[g] : + spike_count[g]]``."""
        return self._lists[:self.compiled.n_neurons]

    @property
    def spike_count(self):
        """Spikes of each group in the last step."""
        return self._list_count[:len(self.compiled.group_names)]

    def advance(self, n_steps):
        """Compute the next ``n_steps`` steps."""
        done = 0
        chunk_steps = self.chunk_steps
        while done < n_steps:
            chunk = min(chunk_steps, n_steps - done)
            computed = _advance_kernel(self.step, chunk, *self._arguments)
            self.step += computed
            done += computed
            if computed < chunk and self.keep_history:  # the recording is full: make room, go on
                self._grow()
            elif computed < chunk:
                self._drop_oldest()

    def _drop_oldest(self):
        """Keep the newest half of the full recording (the kernel's room for a call stays)."""
        n = int(self._scalars[_S_RECORDED])
        keep = min(n, self._rec.shape[1] // 2)
        self._rec[:, :keep] = self._rec[:, n - keep:n].copy()
        self._scalars[_S_RECORDED] = keep
        self.dropped += n - keep
        self._spikes_cache = {}

    def _grow(self):
        needed = int(self._scalars[_S_RECORDED]) + max(1, self._view_sizes)
        rec = np.zeros((3, max(needed, 2 * self._rec.shape[1])), dtype=np.int64)
        n = int(self._scalars[_S_RECORDED])
        rec[:, :n] = self._rec[:, :n]
        self._rec = rec
        self._bind()

    @property
    def watched_active_steps(self):
        """Steps computed since the last :meth:`reset` in which the watched group fired (0 without one)."""
        return int(self._scalars[_S_WATCH_ACTIVE_STEPS])

    @property
    def watched_last_step(self):
        """The last step in which the watched group fired, -1 before any (or without one)."""
        return int(self._scalars[_S_WATCH_LAST_STEP])

    @property
    def n_recorded(self):
        """Spikes recorded so far, all labels together."""
        return int(self._scalars[_S_RECORDED])

    def spikes_of(self, label):
        """(indices, steps) recorded under ``label`` (arrays valid until the next :meth:`advance`)."""
        if label not in self.views:
            raise FastEngineError(f"NetworkExecutor.spikes_of: {label!r} is not recorded (recorded: {self._labels})")
        n = int(self._scalars[_S_RECORDED])
        if len(self._labels) == 1:
            return self._rec[0, :n], self._rec[1, :n]
        cached = self._spikes_cache.get(label)
        if cached is not None and cached[0] == n:
            return cached[1], cached[2]
        mine = self._rec[2, :n] == self._labels.index(label)
        index, step = self._rec[0, :n][mine], self._rec[1, :n][mine]
        self._spikes_cache[label] = (n, index, step)
        return index, step

    @property
    def window_sums(self):
        """(sum of ``table[0]``, sum of ``table[1]``, count) over the window, after the last kernel call.

        The window is the last ``n_samples`` spikes recorded under the window's label, less those
        of steps before ``step - n_samples``, in their order (step, then index); each sum is
        ``numpy.sum`` of the values in that order, bit for bit (:func:`_pairwise_sum`).
        """
        work = self._window_work
        return float(work[0]), float(work[1]), int(work[2])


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

    def __init__(self, width=240, height=180, params=None, t0_us=0, monitor_layers=()):
        from models.engine.fast_controller import numpy_description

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
        from models.vision.hough_snn import LAYER_NAMES

        if "t0_us" in self.__dict__:  # taken over from a SpikingHoughNetwork: now the property's
            self._t0_us = int(self.__dict__.pop("t0_us"))

        self.compiled = compile_network(self.network)
        # The description's objects are executed by the kernel, never by a Brian2 run: tell Brian2
        # so that it does not warn, when they are deleted, that they were never in a run network.
        for obj in self.network.objects:
            for part in [obj, *getattr(obj, "contained_objects", [])]:
                if getattr(part, "_network", "unset") is None:
                    part._network = self.network.id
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
        self._layer_names = dict(LAYER_NAMES)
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
            operation = b2.NetworkOperation(self._end_of_period, dt=self.engine_period, when="end",
                                            name="fast_hough_engine")
            self._engine_clock_timestep = operation.clock.variables["timestep"]
            self._engine_network = b2.Network(operation, name="fast_hough_engine_network")
            self._engine_network.schedule = list(LOIHI_SCHEDULE)
        return self._engine_network

    def _end_of_period(self):
        # the operation's clock counts periods; at the end of period k the steps up to the end of
        # that period are due (read as an integer: no unit arithmetic in the loop)
        period = int(self._engine_clock_timestep.get_value().item())
        target = (period + 1) * self._steps_per_period
        if target > self.executor.step:
            self.executor.advance(target - self.executor.step)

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

    def _memory_spikes(self):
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


#: The bytes of a count of 0.0 (an empty window) in the window's key.
_NO_SAMPLES = np.float64(0.0).tobytes()


def doubled_angle_mean_of_sums(sum_sin, sum_cos, count):
    """:func:`models.vision.hough_geometry.doubled_angle_mean` from the NumPy sums of the doubled angles'
    sines and cosines over ``count`` samples: the same operations, the same value (°)."""
    mean_sin = np.float64(sum_sin) / np.intp(count)
    mean_cos = np.float64(sum_cos) / np.intp(count)
    return float(wrap_axial(0.5 * np.rad2deg(np.arctan2(mean_sin, mean_cos))))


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
    from models.vision.hough_snn import _check_events, _plan_recording

    _check_events(events, "estimate_angles_fast")
    if network is None:
        network = FastHoughNetwork(width=width, height=height, params=params)
    elif not isinstance(network, FastHoughNetwork):
        raise FastEngineError(
            f"estimate_angles_fast.network: must be a FastHoughNetwork (got {type(network).__name__})")
    elif (network.width, network.height) != (int(width), int(height)):
        raise HoughNetworkError(f"estimate_angles_fast.network: built for {network.width}×{network.height} px, "
                                f"the recording is {width}×{height} px")
    if len(events) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, np.zeros(0), empty.copy(), np.zeros(0)
    n_steps, period, n_feeds, bounds = _plan_recording(network, events, "estimate_angles_fast")
    for k in range(n_feeds):
        network.feed(events[bounds[k]:bounds[k + 1]])
        network.advance(min(period, n_steps - k * period))
    t20, raw = network.raw_output()
    t1, smooth = network.smoothed_output()
    return t20, raw, t1, smooth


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
    from models.engine.fast_controller import numpy_description, take_over_controller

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
