"""A compiled executor for the project's Brian2 spiking networks, spike for spike the same.

Brian2 stays the definition of every network: :func:`compile_network` reads a built
:class:`brian2.Network` (its groups' equations, thresholds, resets, refractory periods and
namespaces, its synapses' ``i``, ``j``, ``w`` and ``on_pre`` statements, and Brian2's own order of
the objects in the schedule) and turns it into flat arrays that one Numba kernel executes, step
by step, in the order of :data:`models.loihi_lif.LOIHI_SCHEDULE`:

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
   ring buffer (and clears the slot), like the Cython function of :mod:`models.hough_snn`;
4. ``thresholds``: ``v > v_th and not_refractory`` (input cells: ``event_count > 0``);
5. ``resets``: ``v = 0``.

Every operation is the same IEEE double operation in the same order as Brian2's Cython code
(the reference: :func:`models.brian_setup.configure_brian`'s default target; Brian2's NumPy
target applies each ``on_pre`` statement to all synapses before the next, the same additions in
another order), so the spikes are identical (``tests/test_fast_vision.py`` checks every spike of every layer, in open
and in closed loop). Two shortcuts change no spike: an addition of ``w · 0`` is skipped (it
could only turn -0.0 into +0.0), and a ``|v|`` below 2^-56 of the smallest weight into its group
is set to 0 at the decay instead of decaying through the slow subnormal numbers (the next weight
added absorbs such a ``v`` exactly, ``v + w == w``, and it is far below every threshold), so ``v``
equals Brian2's wherever Brian2's is above that bound. A network with anything the kernel does not
know (another equation, a plastic or delayed synapse, another ``on_pre``) is refused with
:class:`FastEngineError`; it then runs on Brian2 as before.

The cost per step is one vectorised pass over the compartments (decay; threshold test of blocks
of 16, a block whose largest ``v`` is below the threshold is passed over) plus one addition per
delivered synaptic event; the input cells are read from lists the feed keeps per step. The cost
grows with the number of events, not with the number of synapses or pixels.

Use
---
Offline, a whole recording (the same outputs as :func:`models.hough_snn.estimate_angles_snn`)::

    t20_us, raw_deg, t1_us, smooth_deg = estimate_angles_fast(events, 240, 180)

In the closed loop (:func:`models.closed_loop.run_closed_loop` with other parts)::

    result = run_closed_loop(config, parts=build_fast_parts(config))

:class:`FastHoughNetwork` is a :class:`models.hough_snn.SpikingHoughNetwork` (built by it, so
``.network`` is the Brian2 description the Loihi checker reads) whose steps are executed by the
kernel: ``feed``, ``smoothed_angle_deg``, ``raw_output`` work as there; :meth:`advance`
computes steps; :attr:`FastHoughNetwork.engine_network` is a Brian2 ``Network`` holding a single
``network_operation`` that advances the kernel by each millisecond at the end of that
millisecond, so that a loop's ``when="start"`` operation sees the same state as with Brian2.
"""

import math

import brian2 as b2
import numpy as np

try:  # Numba compiles the kernel; without it the same code runs as (slow) Python.
    from numba import njit
except ImportError:  # pragma: no cover - numba is a dependency of the fast engine
    def njit(*args, **kwargs):
        if args and callable(args[0]):
            return args[0]
        return lambda function: function

from models.hough_snn import HoughNetworkError, SpikingHoughNetwork

__all__ = [
    "FastEngineError",
    "CompiledNetwork",
    "compile_network",
    "NetworkExecutor",
    "FastHoughNetwork",
    "estimate_angles_fast",
    "build_fast_parts",
    "run_closed_loop_fast",
    "closed_loop_trial",
]

# The statements the kernel executes, exactly as models.loihi_lif writes them.
# A group with a one-step refractory period has no refractoriness at all (models.loihi_lif):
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


class FastEngineError(ValueError):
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
    return "event_count" in group.variables and not hasattr(group, "_lif")


def _compile_group(group, dt_s):
    """(kind, decay factor, threshold, refractory steps) of one NeuronGroup, or FastEngineError."""
    name = group.name
    threshold = _normalise(group.events.get("spike", ""))
    if _group_is_input(group):
        if threshold != [_INPUT_THRESHOLD]:
            raise FastEngineError(f"compile_network: input group {name} has threshold {threshold!r}; "
                                  f"the kernel executes only {_INPUT_THRESHOLD!r}")
        return KIND_INPUT, 1.0, 0.0, 0
    if not hasattr(group, "_lif"):
        raise FastEngineError(f"compile_network: group {name} is neither a models.loihi_lif.lif_group nor an "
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
                              "needs >= 1 step (models.loihi_lif.lif_group's range)")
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
    """Read a built Brian2 network of :mod:`models.loihi_lif` groups into a :class:`CompiledNetwork`.

    Parameters
    ----------
    network : brian2.Network
        The network (its schedule must be :data:`models.loihi_lif.LOIHI_SCHEDULE`). Monitors,
        the input reader and network operations are ignored (the executor does their work).

    Returns
    -------
    CompiledNetwork

    Raises
    ------
    FastEngineError
        Anything the kernel does not execute exactly as Brian2 does.
    """
    from models.loihi_lif import LOIHI_SCHEDULE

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
        lif = getattr(syn, "_lif", None)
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


#: Block of compartments tested together before looking at each (lets the compiler vectorise the
#: test of a block; most blocks hold no spike).
_BLOCK = 16


@njit(cache=True, nogil=True)
def _advance_kernel(step0, n_steps, v, last_step, event_count, refractory_steps, neuron_group,
                    group_start, group_stop, group_kind, group_factor, group_v_th, group_refractory, group_flush,
                    pathway_source, pathway_target, pathway_indptr_base, pathway_count_term, pathway_uniform,
                    pathway_weight, indptr, post, weight,
                    input_group, counts, ring_steps, slot_events, slot_cells, always_scan,
                    spikes, spike_count, record, rec_index, rec_step):
    """Compute steps ``step0 .. step0 + n_steps - 1``; returns the number of recorded spikes.

    ``spikes[group_start[g] : group_start[g] + spike_count[g]]`` holds group g's spikes of the
    previous step (ascending) on entry, and those of the last step computed on return.
    """
    n_groups = len(group_start)
    n_recorded = 0
    for s in range(n_steps):
        n = step0 + s
        # 1. groups: decay of the non-refractory compartments; |v| below the group's flush bound
        #    becomes 0 (such a v can change no spike, CompiledNetwork.group_flush)
        for g in range(n_groups):
            if group_kind[g] != 1 or group_factor[g] == 1.0:
                continue
            f = group_factor[g]
            flush = group_flush[g]
            # views with indices from 0: the compiler then vectorises these loops
            vg = v[group_start[g]:group_stop[g]]
            if group_refractory[g] == 1:  # never refractory at this point of a step
                for i in range(vg.shape[0]):
                    x = f * vg[i]
                    vg[i] = x if abs(x) >= flush else 0.0
            else:
                r = group_refractory[g]
                lg = last_step[group_start[g]:group_stop[g]]
                for i in range(vg.shape[0]):
                    if n - lg[i] >= r:
                        x = f * vg[i]
                        vg[i] = x if abs(x) >= flush else 0.0
        # 2. synapses: the previous step's spikes, pathway by pathway in Brian2's order
        for p in range(len(pathway_source)):
            g = pathway_source[p]
            first = group_start[g]
            base = pathway_indptr_base[p] - first
            with_count = pathway_count_term[p]
            # a target of refractory period 1 step is never refractory here (it fired at most
            # in the previous step): no test. v += w * 0 is skipped (it changes no v but -0.0).
            check = group_refractory[pathway_target[p]] != 1
            uniform = pathway_uniform[p]  # one weight for all: no weight to load per synapse
            w_all = pathway_weight[p]
            for k in range(first, first + spike_count[g]):
                pre = spikes[k]
                count_minus_one = event_count[pre] - 1
                add_count = with_count and count_minus_one != 0
                if uniform and not check:
                    w = w_all
                    w_count = w * count_minus_one
                    if add_count:
                        for syn in range(indptr[base + pre], indptr[base + pre + 1]):
                            j = post[syn]
                            v[j] += w
                            v[j] += w_count
                    else:
                        for syn in range(indptr[base + pre], indptr[base + pre + 1]):
                            v[post[syn]] += w
                    continue
                for syn in range(indptr[base + pre], indptr[base + pre + 1]):
                    j = post[syn]
                    if check and n - last_step[j] < refractory_steps[j]:
                        continue
                    w = weight[syn]
                    v[j] += w
                    if add_count:
                        v[j] += w * count_minus_one
        # 3. before_thresholds: this step's event counts of the input cells (read and cleared)
        if input_group >= 0:
            i0 = group_start[input_group]
            for k in range(i0, i0 + spike_count[input_group]):
                event_count[spikes[k]] = 0  # only the last step's spiking cells hold a count
            m = 0
            ring_slot = n % ring_steps
            n_cells = group_stop[input_group] - i0
            slot0 = ring_slot * n_cells
            if not always_scan:
                # the feed listed the slot's cells: take them in ascending order (insertion sort)
                for k in range(slot_events[ring_slot]):
                    c = slot_cells[slot0 + k]
                    event_count[i0 + c] = counts[slot0 + c]
                    counts[slot0 + c] = 0
                    position = m
                    while position > 0 and spikes[i0 + position - 1] > i0 + c:
                        spikes[i0 + position] = spikes[i0 + position - 1]
                        position -= 1
                    spikes[i0 + position] = i0 + c
                    m += 1
                slot_events[ring_slot] = 0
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
            spike_count[input_group] = m
        # 4. thresholds (and the monitors), 5. resets; a block of compartments whose largest v is
        #    not above the threshold is passed over
        for g in range(n_groups):
            if group_kind[g] != 1:
                continue
            a = group_start[g]
            vg = v[a:group_stop[g]]
            lg = last_step[a:group_stop[g]]
            size = vg.shape[0]
            th = group_v_th[g]
            r = group_refractory[g]
            m = 0
            i0 = 0
            while i0 < size:
                i1 = min(i0 + _BLOCK, size)
                top = vg[i0]
                if i1 - i0 == _BLOCK:
                    for i in range(i0 + 1, i0 + _BLOCK):  # a fixed trip count: unrolled, vectorised
                        top = max(top, vg[i])
                else:
                    for i in range(i0 + 1, i1):
                        top = max(top, vg[i])
                if top > th:
                    for i in range(i0, i1):
                        if vg[i] > th and n - lg[i] >= r:
                            spikes[a + m] = a + i
                            m += 1
                i0 = i1
            spike_count[g] = m
        for g in range(n_groups):
            if group_kind[g] != 1:
                continue
            a = group_start[g]
            for k in range(a, a + spike_count[g]):
                i = spikes[k]
                last_step[i] = n
                v[i] = 0.0
        for g in range(n_groups):
            if record[g]:
                a = group_start[g]
                for k in range(a, a + spike_count[g]):
                    rec_index[n_recorded] = spikes[k]
                    rec_step[n_recorded] = n
                    n_recorded += 1
    return n_recorded


_FEED_OK, _FEED_OUTSIDE_X, _FEED_OUTSIDE_Y, _FEED_BEYOND_HORIZON = 0, 1, 2, 3


@njit(cache=True, nogil=True)
def _feed_kernel(x, y, t, width, height, t0_us, dt_us, now, ring_steps, n_columns, n_cells, shift, counts,
                 slot_events, slot_cells):
    """Check and queue events as :meth:`models.hough_snn.SpikingHoughNetwork.feed` does.

    Returns (status, index of the offending event, late events). Nothing is queued unless all
    events pass: step ``ceil((t - t0)/dt)``, a step already computed moves to ``now``, a step at or
    beyond ``now + ring_steps`` is refused; cell ``(y >> shift)·n_columns + (x >> shift)``
    (:func:`models.hough_geometry.input_cell_of_event`).
    """
    n = len(t)
    late = 0
    for k in range(n):
        if x[k] < 0 or x[k] >= width:
            return _FEED_OUTSIDE_X, k, 0
    for k in range(n):
        if y[k] < 0 or y[k] >= height:
            return _FEED_OUTSIDE_Y, k, 0
    worst, worst_k = -1, 0
    for k in range(n):
        step = -((t0_us - np.int64(t[k])) // dt_us)
        if step < now:
            step = now
        if step > worst:
            worst, worst_k = step, k
    if worst >= now + ring_steps:
        return _FEED_BEYOND_HORIZON, worst_k, 0
    for k in range(n):
        step = -((t0_us - np.int64(t[k])) // dt_us)
        if step < now:
            step = now
            late += 1
        ring_slot = step % ring_steps
        cell = (np.int64(y[k]) >> shift) * n_columns + (np.int64(x[k]) >> shift)
        if counts[ring_slot * n_cells + cell] == 0:  # a new cell of this step: list it
            slot_cells[ring_slot * n_cells + slot_events[ring_slot]] = cell
            slot_events[ring_slot] += 1
        counts[ring_slot * n_cells + cell] += 1
    return _FEED_OK, 0, late


class _GrowingSpikes:
    """Spike indices and steps of one group, appended in amortised O(1)."""

    def __init__(self):
        self.index = np.zeros(1024, dtype=np.int64)
        self.step = np.zeros(1024, dtype=np.int64)
        self.n = 0

    def extend(self, index, step):
        n_new = self.n + len(index)
        if n_new > len(self.index):
            capacity = max(n_new, 2 * len(self.index))
            self.index = np.concatenate([self.index[:self.n], np.zeros(capacity - self.n, dtype=np.int64)])
            self.step = np.concatenate([self.step[:self.n], np.zeros(capacity - self.n, dtype=np.int64)])
        self.index[self.n:n_new] = index
        self.step[self.n:n_new] = step
        self.n = n_new

    def arrays(self):
        return self.index[:self.n], self.step[:self.n]

    def clear(self):
        self.n = 0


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
        Most steps one kernel call computes (bounds the recording scratch memory).
    slot_events, slot_cells : numpy.ndarray, optional
        Kept by whoever fills ``counts``: the number of distinct cells queued in each ring slot
        (int64, ``ring_steps``) and those cells (int64, ``ring_steps × n_cells``, slot-major, any
        order); the kernel reads the listed cells only and empties the slot's list. None: every
        slot is scanned whole at every step.

    Attributes
    ----------
    step : int
        The next step to compute.
    v : numpy.ndarray
        Every compartment's v (global index space; input cells 0).
    """

    def __init__(self, compiled, counts=None, ring_steps=1, record=(), chunk_steps=20, slot_events=None,
                 slot_cells=None):
        self.compiled = c = compiled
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
        recorded_groups = {name for name, _, _ in record.values()}
        self.record_flags = np.array([name in recorded_groups for name in c.group_names], dtype=np.bool_)
        self.chunk_steps = int(chunk_steps)
        n_recorded_neurons = int(sum(c.group_stop[g] - c.group_start[g] for g in range(len(c.group_names))
                                     if self.record_flags[g]))
        self._rec_index = np.zeros(max(1, n_recorded_neurons * self.chunk_steps), dtype=np.int64)
        self._rec_step = np.zeros_like(self._rec_index)
        self.recorded = {label: _GrowingSpikes() for label in self.views}
        self.reset()

    def reset(self):
        """Back to step 0: v = 0, no spikes, nothing recorded (the ring buffer is left alone)."""
        c = self.compiled
        n = c.n_neurons
        self.step = 0
        self.v = np.zeros(n)
        self.last_step = np.full(n, -(1 << 40), dtype=np.int64)  # Brian2: lastspike = -10000 s
        self.event_count = np.zeros(n, dtype=np.int32)
        self.spikes = np.zeros(n, dtype=np.int64)
        self.spike_count = np.zeros(len(c.group_names), dtype=np.int64)
        if not self.always_scan:
            self.slot_events[:] = 0
        for spikes in self.recorded.values():
            spikes.clear()

    def advance(self, n_steps):
        """Compute the next ``n_steps`` steps."""
        c = self.compiled
        done = 0
        while done < n_steps:
            chunk = min(self.chunk_steps, n_steps - done)
            n_rec = _advance_kernel(
                self.step, chunk, self.v, self.last_step, self.event_count, c.refractory_steps, c.neuron_group,
                c.group_start, c.group_stop, c.group_kind, c.group_factor, c.group_v_th, c.group_refractory,
                c.group_flush, c.pathway_source, c.pathway_target, c.pathway_indptr_base, c.pathway_count_term,
                c.pathway_uniform, c.pathway_weight,
                c.indptr, c.post, c.weight, c.input_group, self.counts, self.ring_steps, self.slot_events,
                self.slot_cells,
                self.always_scan, self.spikes, self.spike_count, self.record_flags, self._rec_index, self._rec_step)
            if n_rec:
                self._store(n_rec)
            self.step += chunk
            done += chunk

    def _store(self, n_rec):
        c = self.compiled
        index, step = self._rec_index[:n_rec], self._rec_step[:n_rec]
        for label, spikes in self.recorded.items():
            start, stop = self.views[label]
            mine = (index >= start) & (index < stop)
            spikes.extend(index[mine] - start, step[mine])

    def spikes_of(self, label):
        """(indices, steps) recorded under ``label`` (views, valid until the next :meth:`advance`)."""
        return self.recorded[label].arrays()


class FastHoughNetwork(SpikingHoughNetwork):
    """The spiking Hough network, described by Brian2, executed by the compiled kernel.

    It is built exactly as :class:`models.hough_snn.SpikingHoughNetwork` (same parameters; its
    ``network`` is the Brian2 description), then :func:`compile_network` reads that network.
    Feeding, the outputs and the time stamps are those of the base class; only the steps are
    computed by :class:`NetworkExecutor` instead of ``network.run``.

    Parameters
    ----------
    width, height, params, t0_us, monitor_layers
        As for :class:`models.hough_snn.SpikingHoughNetwork`.

    Attributes
    ----------
    compiled : CompiledNetwork
    executor : NetworkExecutor

    Notes
    -----
    :attr:`engine_network` holds one ``network_operation`` (``when="end"``, every
    :attr:`engine_period`) that computes each period's steps at its end: add its objects to a
    closed loop's Network instead of :attr:`network`'s.
    """

    #: Period of :attr:`engine_network`'s operation (1 ms, the closed loop's period).
    engine_period = 1 * b2.ms

    def __init__(self, width=240, height=180, params=None, t0_us=0, monitor_layers=()):
        super().__init__(width=width, height=height, params=params, t0_us=t0_us, monitor_layers=monitor_layers)
        self._compile()

    @classmethod
    def from_spiking(cls, snn):
        """Take over a built :class:`models.hough_snn.SpikingHoughNetwork` (no second build).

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
        from models.hough_snn import LAYER_NAMES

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
        self.executor = NetworkExecutor(self.compiled, counts=self._counts, ring_steps=self._ring_steps,
                                        record=record, chunk_steps=int(self.params.feed_period_steps),
                                        slot_events=self._slot_events, slot_cells=self._slot_cells)
        self._layer_names = dict(LAYER_NAMES)
        period = self.engine_period
        self._steps_per_period = int(round(float(period / self.params.dt)))
        if self._steps_per_period < 1 or abs(float(period / self.params.dt) - self._steps_per_period) > 1e-9:
            raise FastEngineError(f"FastHoughNetwork.engine_period: {period} must be a whole number of steps "
                                  f"(dt {self.params.dt})")
        self._engine_network = None

    @property
    def engine_network(self):
        """A Brian2 Network of one ``network_operation`` that computes each period's steps at its end."""
        from models.loihi_lif import LOIHI_SCHEDULE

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
        """Queue events for the coming steps, as :meth:`models.hough_snn.SpikingHoughNetwork.feed`.

        The same checks, steps and errors; the counts are added per event (cost grows with the
        events, not with the ring buffer's size) and the kernel is told which steps have events.
        """
        from models import hough_geometry as geometry
        from models.hough_snn import _check_events, _plan_recording

        _check_events(events, "FastHoughNetwork.feed")
        if len(events) == 0:
            return
        now = self.current_step
        # contiguous copies: one compiled signature for every feed (a lone event's field is
        # contiguous, a longer array's field is strided)
        x, y, t = (np.ascontiguousarray(events[name]) for name in ("x", "y", "t"))
        status, where, late = _feed_kernel(
            x, y, t, self.width, self.height, self.t0_us, int(self.dt_us), now,
            self._ring_steps, self.n_columns, self.n_cells, int(self.params.downsample_shift), self._counts,
            self._slot_events, self._slot_cells)
        if status == _FEED_OUTSIDE_X or status == _FEED_OUTSIDE_Y:
            outside_x = status == _FEED_OUTSIDE_X
            name, size, limit = ("x", "width", self.width) if outside_x else ("y", "height", self.height)
            raise HoughNetworkError(f"FastHoughNetwork.feed: event {name} = {int(events[name][where])} px is outside "
                                    f"the sensor ({size} {limit} px)")
        if status == _FEED_BEYOND_HORIZON:
            horizon = now + self._ring_steps
            raise HoughNetworkError(
                f"FastHoughNetwork.feed: event t = {int(events['t'][where])} µs is beyond the input buffer's horizon "
                f"(t <= {self.t0_us + (horizon - 1) * int(self.dt_us)} µs at step {now}, {self._ring_steps} steps)")
        self.late_events += int(late)

    def reset(self, t0_us=0):
        """Back to step 0 at ``t0_us``: no events, no spikes (the Brian2 description is untouched)."""
        self._counts[:] = 0
        self.t0_us = int(t0_us)
        self.late_events = 0
        self.executor.reset()

    def layer_spikes(self, layer):
        """(neuron indices, steps) of a monitored layer's spikes so far (int64 arrays, copies)."""
        if layer not in self.monitors:
            raise HoughNetworkError(f"FastHoughNetwork.layer_spikes: layer {layer!r} is not monitored "
                                    f"(monitored: {sorted(self.monitors)})")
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
        """As :meth:`models.hough_snn.SpikingHoughNetwork.smoothed_angle_deg`, the same value.

        The average is a function of the window's memory indices alone; windows seen before (the
        memory holds one angle for many steps) are looked up instead of recomputed.
        """
        from models import hough_geometry as geometry

        index, steps = self._memory_spikes()
        if len(index) == 0:
            return None
        n = self.params.moving_average_samples
        first = max(len(index) - n, 0)
        window_index, window_steps = index[first:], steps[first:]
        if window_steps[0] < self.current_step - n:  # some of the last n spikes are too old
            keep = window_steps >= self.current_step - n
            if not np.any(keep):
                return None
            window_index = window_index[keep]
        key = window_index.tobytes()
        cache = self.__dict__.setdefault("_smoothed_cache", {})
        value = cache.get(key)
        if value is None:
            value = geometry.doubled_angle_mean(geometry.angle_index_to_deg(window_index, self.n_angles))
            if len(cache) >= self._SMOOTHED_CACHE_SIZE:
                cache.clear()
            cache[key] = value
        return value


def brian2_layer_spikes(snn, layer):
    """(neuron indices, steps) of a monitored layer of a Brian2-run :class:`SpikingHoughNetwork`."""
    monitor = snn.monitors[layer]
    index = np.asarray(monitor.variables["i"].get_value(), dtype=np.int64)
    t = np.asarray(monitor.variables["t"].get_value())
    return index.copy(), np.rint(t / (snn.dt_us * 1e-6)).astype(np.int64)


def estimate_angles_fast(events, width, height, params=None, network=None):
    """:func:`models.hough_snn.estimate_angles_snn` on the compiled kernel: the same outputs.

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
        As :func:`models.hough_snn.estimate_angles_snn`.
    """
    from models.hough_snn import _check_events, _plan_recording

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


def build_fast_parts(config):
    """:func:`models.closed_loop.build_parts` with the vision network on the compiled kernel.

    The parts are built as usual (the Brian2 description of the vision network included); on the
    ``"snn"`` path the vision's network is then taken over by a :class:`FastHoughNetwork` and the
    loop runs its :attr:`FastHoughNetwork.engine_network` instead of the Brian2 groups. Other paths
    (and the spiking PD, which stays on Brian2) are returned unchanged.
    """
    from models.closed_loop import SpikingVisionPath, build_parts

    parts = build_parts(config)
    if config.path != "snn":
        return parts
    snn = parts.vision.snn
    fast = FastHoughNetwork.from_spiking(snn)
    parts.vision = SpikingVisionPath(fast)
    parts.networks = [fast.engine_network if net is snn.network else net for net in parts.networks]
    return parts


def run_closed_loop_fast(config, progress=None):
    """:func:`models.closed_loop.run_closed_loop` with :func:`build_fast_parts`; the same result."""
    from models.closed_loop import run_closed_loop

    return run_closed_loop(config, progress=progress, parts=build_fast_parts(config))


def closed_loop_trial(params):
    """Sweep runner (``"models.fast_vision:closed_loop_trial"``): :func:`models.trials.closed_loop_trial`
    on the compiled vision kernel; the same summary and traces (the spikes are the same)."""
    import models.trials as trials

    original = _swap_run_closed_loop()
    try:
        return trials.closed_loop_trial(params)
    finally:
        _restore_run_closed_loop(original)


def _swap_run_closed_loop():
    import models.closed_loop as closed_loop

    original = closed_loop.run_closed_loop

    def run_fast(config, progress=None, parts=None):
        return original(config, progress=progress, parts=build_fast_parts(config) if parts is None else parts)

    closed_loop.run_closed_loop = run_fast
    return original


def _restore_run_closed_loop(original):
    import models.closed_loop as closed_loop

    closed_loop.run_closed_loop = original
