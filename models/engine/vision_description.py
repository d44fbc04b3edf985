"""Reading a built Brian2 network into the flat arrays that :mod:`models.engine.vision_kernel` executes.

Brian2 stays the definition of every network: :func:`compile_network` reads a built
:class:`brian2.Network` (its groups' equations, thresholds, resets, refractory periods and
namespaces, its synapses' ``i``, ``j``, ``w`` and ``on_pre`` statements, and Brian2's own order of
the objects in the schedule) into a :class:`CompiledNetwork`. A network with anything the kernel
does not execute exactly (another equation, a plastic or delayed synapse, another ``on_pre``) is
refused with :class:`models.engine.common.FastEngineError`; it then runs on Brian2.

The description has one Brian2 group per layer, as the paper draws the network. Brian2 pays a cost
per object and step; the engine does not have to: layers whose compartments are the same (the
same decay factor, threshold and refractory period; the angle layers of the vision network) are
fused into one *kernel group*, one contiguous range of the index space whose decay and threshold
test are one pass. Fusing changes no spike: every compartment of a kernel group is decayed,
tested and reset by the same operations as in its own layer, and each synaptic pathway still
delivers, in Brian2's order of the pathways, the spikes of its own source layer only (its rows of
the other layers' compartments are empty), so every ``v`` sees the same additions in the same
order. Likewise the pathways out of one kernel
group into one kernel group are joined into one kernel pathway where that is exact
(:func:`_merge_pathways`): the three pathways among the angle layers are one pass over their
spikes. ``tests/test_fast_vision.py`` compares the fused and the unfused executions with Brian2's,
spike for spike.
"""

import math

import brian2 as b2
import numpy as np

from loihi_constraints.compartment import parameters_of
from models.engine.common import (FastEngineError, check_pathway, check_schedule, concatenate, csr_order,
                                  neuron_groups, normalise_code, synapse_arrays, timestep)

__all__ = ["CompiledNetwork", "compile_network", "KIND_INPUT", "KIND_LIF"]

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


class CompiledNetwork:
    """A Brian2 network as flat arrays: every compartment in one index space, every pathway in CSR.

    The index space holds the Brian2 groups (*layers*) one after the other; a *kernel group* is a
    contiguous run of layers with the same compartment (one layer when not fused). The kernel
    decays, tests and resets per kernel group; the pathways read their source layer's spikes.

    Attributes
    ----------
    layer_names : list of str
        Brian2 names of the groups, in the order of the index space.
    layer_start, layer_stop : numpy.ndarray
        Global index range of each layer (int64).
    layer_group : numpy.ndarray
        Kernel group of each layer (int64).
    group_names : list of str
        Name of each kernel group: its layers' names joined by ``+``.
    group_start, group_stop : numpy.ndarray
        Global index range of each kernel group (int64).
    group_kind : numpy.ndarray
        :data:`KIND_INPUT` or :data:`KIND_LIF` per kernel group (int8).
    group_factor : numpy.ndarray
        ``exp(-dt/tau_v)`` per kernel group, 1.0 where there is no decay (``v · 1.0 == v`` exactly).
    group_v_th : numpy.ndarray
        Threshold per kernel group (weight units).
    group_refractory : numpy.ndarray
        Brian2's ``_timestep(refractory, dt)`` per kernel group (int64; 0 for input cells, 1
        without refractoriness).
    group_flush : numpy.ndarray
        Per kernel group, the |v| below which v is set to 0 at the decay: 2^-56 times the smallest
        non-zero |w| into any of its layers (0 where the threshold is not above it). Such a v is
        absorbed exactly by the next weight added (``v + w == w``) and fires nothing, so the
        spikes are those of Brian2; ``v`` differs from Brian2's only where Brian2's is below this
        bound.
    pathway_names : list of str
        Brian2 names of the synaptic pathways in the order Brian2 runs them.
    pathway_source, pathway_target : numpy.ndarray
        Source and target kernel group of each pathway.
    pathway_indptr_base : numpy.ndarray
        Offset of each pathway's row pointers in :attr:`indptr` (one row per compartment of the
        source kernel group, empty outside the source layers).
    pathway_count_term : numpy.ndarray
        Whether the pathway also adds ``w · (event_count_pre - 1)`` (bool).
    pathway_uniform, pathway_weight : numpy.ndarray
        Whether all synapses of a pathway have one weight, and that weight (the same float).
    indptr, post, weight : numpy.ndarray
        Concatenated CSR of all pathways by presynaptic neuron (uint64, uint32, float64): synapses of
        neuron ``i`` of pathway ``p``'s source kernel group are ``indptr[base_p + i] .. indptr[base_p + i + 1]``
        (ascending Brian2 synapse index), targets in the global index space.
    input_group : int
        Kernel group of the input layer (-1 when there is none).
    dt_s : float
        Step (s).
    """

    def __init__(self, **arrays):
        self.__dict__.update(arrays)

    @property
    def n_neurons(self):
        """Compartments (and input cells) in all."""
        return int(self.group_stop[-1]) if len(self.group_stop) else 0

    def layer_range(self, name):
        """(kernel group, global start, global stop) of the Brian2 group called ``name``."""
        if name not in self.layer_names:
            raise FastEngineError(f"CompiledNetwork: no group {name!r} (groups: {self.layer_names})")
        layer = self.layer_names.index(name)
        return int(self.layer_group[layer]), int(self.layer_start[layer]), int(self.layer_stop[layer])

    def group_slice(self, name):
        """Global index range of the Brian2 group called ``name``."""
        _, start, stop = self.layer_range(name)
        return slice(start, stop)


def _group_is_input(group):
    return "event_count" in group.variables and parameters_of(group) is None


def _compile_group(group, dt_s):
    """(kind, decay factor, threshold, refractory steps) of one NeuronGroup, or FastEngineError."""
    name = group.name
    threshold = normalise_code(group.events.get("spike", ""))
    if _group_is_input(group):
        if threshold != [_INPUT_THRESHOLD]:
            raise FastEngineError(f"compile_network: input group {name} has threshold {threshold!r}; "
                                  f"the kernel executes only {_INPUT_THRESHOLD!r}")
        return KIND_INPUT, 1.0, 0.0, 0
    if parameters_of(group) is None:
        raise FastEngineError(f"compile_network: group {name} is neither a loihi_constraints.compartment.lif_group nor an "
                              "event input group")
    equations = normalise_code(str(group.user_equations))
    reset = normalise_code(group.event_codes.get("spike", ""))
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
    steps = timestep(float(refractory), dt_s)
    if steps < 1:
        raise FastEngineError(f"compile_network: group {name} has refractory period {refractory}; the kernel "
                              "needs >= 1 step (loihi_constraints.compartment.lif_group's range)")
    return KIND_LIF, factor, v_th, steps


def _pathway_terms(synapses):
    """Whether the pathway adds the event-count term, or FastEngineError for other statements."""
    statements = normalise_code(synapses.pre.code)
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


def _underlying(obj):
    return obj.source if isinstance(obj, b2.Subgroup) else obj


def _fusion_key(kind, factor, v_th, refractory, name):
    """Layers with equal keys are fused: LIF compartments with the same decay, threshold and
    refractory period (an input layer is never fused)."""
    return ("lif", factor, v_th, refractory) if kind == KIND_LIF else ("input", name)


def _commute(record, members):
    """Whether a pathway and a group of pathways change no common ``v`` (their targets are disjoint):
    then either may run first, with the same additions in each ``v``."""
    for other in members:
        if other["target_layer"] != record["target_layer"]:
            continue  # different layers: disjoint ranges of the index space
        if np.intersect1d(record["targets"], other["targets"], assume_unique=True).size:
            return False
    return True


def _merge_pathways(records):
    """Pathways (in Brian2's order) joined where one kernel pathway executes them exactly.

    A pathway joins an earlier group of pathways from the same kernel group into the same kernel
    group, without the event-count term, when for each of them its source layer lies after theirs
    in the index space or their targets are disjoint: the merged pathway takes the spikes in
    ascending index (a neuron's synapses in the group's order), so a target that both reach gets
    the earlier pathway's additions first, as in Brian2's order. To reach that group it moves
    before the pathways in between, which is exact only when it shares no target with them
    (:func:`_commute`); the spikes, and every ``v``'s additions in their order, are Brian2's. The
    angle layers' three pathways become one.
    """
    merged = []
    for record in records:
        for members in reversed(merged):
            first = members[0]
            if (not record["count"] and not first["count"] and record["group"] == first["group"]
                    and record["target"] == first["target"]
                    and all(record["start"] >= other["stop"] or _commute(record, [other]) for other in members)):
                members.append(record)
                break
            if not _commute(record, members):
                merged.append([record])
                break
        else:
            merged.append([record])
    return merged


def compile_network(network, fuse=True):
    """Read a built Brian2 network of :mod:`loihi_constraints.compartment` groups into a :class:`CompiledNetwork`.

    Parameters
    ----------
    network : brian2.Network
        The network (its schedule must be :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`). Monitors,
        the input reader and network operations are ignored (the executor does their work).
    fuse : bool
        Fuse the layers of one compartment into one kernel group, and the pathways that one kernel
        pathway executes exactly into one (:func:`_merge_pathways`): the same spikes, fewer passes.

    Returns
    -------
    CompiledNetwork

    Raises
    ------
    FastEngineError
        Anything the kernel does not execute exactly as Brian2 does.
    """
    check_schedule(network, "compile_network")
    by_name, dt_s = neuron_groups(network, "compile_network")
    compiled = {group.name: _compile_group(group, dt_s) for group in by_name}
    inputs = [group.name for group in by_name if compiled[group.name][0] == KIND_INPUT]
    if len(inputs) > 1:
        raise FastEngineError(f"compile_network: network {network.name} has two input groups "
                              f"({inputs[0]}, {inputs[1]}); the kernel takes one")
    # the index space: the layers by name, each fused run kept together (at its first layer's place)
    keys = {name: (_fusion_key(*compiled[name], name) if fuse else name) for name in compiled}
    order_of_key = {}
    for group in by_name:
        order_of_key.setdefault(keys[group.name], len(order_of_key))
    groups = sorted(by_name, key=lambda g: order_of_key[keys[g.name]])
    layer_names, layer_start, layer_stop, layer_group = [], [], [], []
    group_members, group_start, group_stop = [], [], []
    offset = 0
    for group in groups:
        if not group_members or keys[group.name] != keys[group_members[-1][-1]]:
            group_members.append([])
            group_start.append(offset)
            group_stop.append(offset)
        group_members[-1].append(group.name)
        layer_names.append(group.name)
        layer_start.append(offset)
        offset += len(group)
        layer_stop.append(offset)
        group_stop[-1] = offset
        layer_group.append(len(group_members) - 1)
    layer_of = {name: k for k, name in enumerate(layer_names)}
    group_of = {name: layer_group[k] for k, name in enumerate(layer_names)}
    input_group = group_of[inputs[0]] if inputs else -1

    # Brian2's order of the pathways in the "synapses" slot (sorted by when, order, name).
    order = {obj.name: position for position, obj in enumerate(network.sorted_objects)}
    pathways = []
    for syn in (obj for obj in network.objects if isinstance(obj, b2.Synapses)):
        source, target = _underlying(syn.source).name, _underlying(syn.target).name
        if source not in layer_of or target not in layer_of:
            raise FastEngineError(f"compile_network: synapses {syn.name} connect groups outside network {network.name}")
        if group_of[target] == input_group:
            raise FastEngineError(f"compile_network: synapses {syn.name} target the input group")
        lif = parameters_of(syn)
        if lif is not None and lif.plastic:
            raise FastEngineError(f"compile_network: synapses {syn.name} are plastic; the kernel has fixed weights")
        check_pathway(syn, dt_s, "compile_network")
        pathways.append((order[syn.pre.name], syn))
    pathways.sort(key=lambda item: item[0])

    records = []
    smallest = np.full(len(group_members), np.inf)  # the smallest non-zero |w| into each kernel group
    for _, syn in pathways:
        source, target = layer_of[_underlying(syn.source).name], layer_of[_underlying(syn.target).name]
        count_term = _pathway_terms(syn)
        if count_term and layer_group[source] != input_group:
            raise FastEngineError(f"compile_network: synapses {syn.name} read event_count_pre from a group that is "
                                  "not the input group")
        pre, post, weight = synapse_arrays(syn)
        nonzero = np.abs(weight[weight != 0])
        if nonzero.size:
            g_tgt = layer_group[target]
            smallest[g_tgt] = min(smallest[g_tgt], float(nonzero.min()))
        records.append({"name": syn.pre.name, "group": layer_group[source], "target": layer_group[target],
                        "start": layer_start[source], "stop": layer_stop[source], "count": count_term,
                        "pre": pre + layer_start[source], "post": post + layer_start[target], "weight": weight,
                        "target_layer": target, "targets": np.unique(post)})
    merged = _merge_pathways(records) if fuse else [[record] for record in records]

    indptr_parts, post_parts, weight_parts = [], [], []
    rows = {key: [] for key in ("name", "source", "target", "base", "count")}
    base, synapse_offset = 0, 0
    for members in merged:
        # rows for the whole source kernel group (empty outside the source layers): the kernel then
        # reads the kernel group's spike list without looking for a layer's range in it
        start, stop = group_start[members[0]["group"]], group_stop[members[0]["group"]]
        pre = np.concatenate([m["pre"] for m in members]) - start
        by_pre, indptr = csr_order(pre, stop - start, synapse_offset)  # ascending source, then Brian2's synapse order
        indptr_parts.append(indptr)
        post_parts.append(np.concatenate([m["post"] for m in members])[by_pre])
        weight_parts.append(np.concatenate([m["weight"] for m in members])[by_pre])
        for key, value in (("name", "+".join(m["name"] for m in members)), ("source", members[0]["group"]),
                           ("target", members[0]["target"]), ("base", base), ("count", members[0]["count"])):
            rows[key].append(value)
        base += stop - start + 1
        synapse_offset += len(pre)

    first = [compiled[members[0]] for members in group_members]
    group_kind = np.asarray([kind for kind, _, _, _ in first], dtype=np.int8)
    group_factor = np.asarray([factor for _, factor, _, _ in first], dtype=np.float64)
    group_v_th = np.asarray([v_th for _, _, v_th, _ in first], dtype=np.float64)
    group_refractory = np.asarray([refractory for _, _, _, refractory in first], dtype=np.int64)
    # A |v| below 2^-56 · (smallest non-zero |w| into the group) is absorbed exactly by the next
    # weight added (v + w == w) and, below the threshold, fires nothing: it is set to 0 instead of
    # decaying through the slow subnormal numbers. Only where the threshold is above that bound.
    group_flush = np.where(np.isfinite(smallest), np.ldexp(np.where(np.isfinite(smallest), smallest, 0.0), -56), 0.0)
    group_flush = np.where(group_v_th > group_flush, group_flush, 0.0)

    def ints(values):
        return np.asarray(values, dtype=np.int64)

    return CompiledNetwork(
        layer_names=layer_names, layer_start=ints(layer_start), layer_stop=ints(layer_stop),
        layer_group=ints(layer_group),
        group_names=["+".join(members) for members in group_members], group_start=ints(group_start),
        group_stop=ints(group_stop), group_kind=group_kind, group_factor=group_factor, group_v_th=group_v_th,
        group_refractory=group_refractory, group_flush=group_flush,
        pathway_names=rows["name"], pathway_source=ints(rows["source"]), pathway_target=ints(rows["target"]),
        pathway_indptr_base=ints(rows["base"]), pathway_count_term=np.asarray(rows["count"], dtype=np.bool_),
        pathway_uniform=np.asarray([w.size > 0 and bool(np.all(w == w[0])) for w in weight_parts], dtype=np.bool_),
        pathway_weight=np.asarray([float(w[0]) if w.size else 0.0 for w in weight_parts]),
        # unsigned: the compiled loops then index without a negative-index check (twice as fast)
        indptr=concatenate(indptr_parts, np.uint64), post=concatenate(post_parts, np.uint32),
        weight=concatenate(weight_parts, np.float64), input_group=int(input_group), dt_s=dt_s)
