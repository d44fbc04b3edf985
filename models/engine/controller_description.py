"""Reading the built spiking PD controller (:mod:`models.control.controller_snn`) into the flat arrays
that :mod:`models.engine.controller_kernel` executes.

:func:`compile_controller` reads the groups' equations, thresholds, resets, refractory periods
and namespaces, the synapses' ``i``, ``j``, ``w`` and ``on_pre`` statements and Brian2's order of
the objects in :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`. The kernel knows three kinds
of group (a :func:`loihi_constraints.compartment.lif_group`; a host input that fires
``i == fire_index``, :func:`models.control.controller_snn.spike_generator_group`; a tonic input,
threshold ``True``) and four forms of ``on_pre`` (each also with the refractory gate
``* int(not_refractory_post)`` on the addition):

- ``v_post += w`` (a static connection),
- ``v_post += w`` then ``w = clip(w + X_post, lo, hi)`` then ``X_post = 0`` (a plastic
  connection whose third factor is the target's variable ``X``; also with ``w - X_post``),
- ``v_post += w`` then ``X_post = 1`` (the reinforcement channel that sets ``X``).

Anything else (another equation or statement, delays, a variable written that the kernel does not
keep) is refused with :class:`models.engine.common.FastEngineError` naming it.
"""

import math
import re

import brian2 as b2
import numpy as np

from loihi_constraints.compartment import has_current, parameters_of
from models.engine.common import (FastEngineError, check_pathway, check_schedule, concatenate, csr_rows,
                                  neuron_groups, normalise_code, timestep)

__all__ = ["CompiledController", "compile_controller"]

#: Kinds of group: a Loihi compartment, a host input (``i == fire_index``), a tonic input (``True``).
KIND_LIF, KIND_INDEX, KIND_TONIC = 0, 1, 2
#: Columns of the int64 group table.
G_START, G_STOP, G_KIND, G_REFRACTORY, G_FIRE, G_DECAYS = range(6)
#: Kinds of pathway (their ``on_pre``).
P_STATIC, P_PLASTIC_PLUS, P_PLASTIC_MINUS, P_SET = range(4)
#: Columns of the int64 pathway table.
Q_SOURCE, Q_TARGET, Q_BASE, Q_KIND, Q_GATE, Q_VAR = range(6)

_GATE = " * int(not_refractory_post)"
_PLASTIC = re.compile(r"^w = clip\(w (?P<sign>[+-]) (?P<var>\w+)_post, (?P<lo>[-+0-9.e]+), (?P<hi>[-+0-9.e]+)\)$")
_SET = re.compile(r"^(?P<var>\w+)_post = 1$")
_CLEAR = re.compile(r"^(?P<var>\w+)_post = 0$")


class CompiledController:
    """A controller network as flat arrays (see :func:`compile_controller`).

    Attributes
    ----------
    group_names : list of str
        Brian2 names of the groups, in the order of the index space.
    groups : numpy.ndarray
        int64 table, one row per group (columns ``G_*``).
    group_floats : numpy.ndarray
        float64 ``(decay factor, v_th)`` per group.
    pathway_names : list of str
        Brian2 names of the pathways in the order Brian2 runs them.
    pathways : numpy.ndarray
        int64 table, one row per pathway (columns ``Q_*``).
    pathway_clip : numpy.ndarray
        float64 ``(lo, hi)`` of each plastic pathway's clip.
    indptr, post, weight : numpy.ndarray
        CSR of all pathways by presynaptic neuron (ascending Brian2 synapse index within a neuron),
        targets in the global index space; ``weight`` is the kernel's copy of every ``w``.
    synapse_position : dict
        Per pathway name, the CSR position of each Brian2 synapse index (int64 array).
    variables : dict
        ``(group name, variable) -> offset`` of the per-compartment variables the synapses set.
    n_variables : int
        Length of the kernel's variable array.
    dt_s : float
    """

    def __init__(self, **arrays):
        self.__dict__.update(arrays)

    @property
    def n_neurons(self):
        return int(self.groups[-1, G_STOP])



def _compile_group(group, dt_s):
    """(kind, decay factor, v_th, refractory steps, decays, variables) of a group."""
    name = group.name
    threshold = normalise_code(group.events.get("spike", ""))
    if parameters_of(group) is None:
        equations = normalise_code(str(group.user_equations))
        shared_index = equations in (["fire_index : integer (shared)"], ["fire_index : 1 (shared)"])
        if threshold == ["i == fire_index"] and shared_index and np.issubdtype(group.variables["fire_index"].dtype,
                                                                               np.integer):
            return KIND_INDEX, 1.0, 0.0, 1, False, []
        if threshold == ["True"] and not equations:
            return KIND_TONIC, 1.0, 0.0, 1, False, []
        raise FastEngineError(f"compile_controller: group {name} has threshold {threshold!r} and equations "
                              f"{equations!r}; the kernel executes lif_group, 'i == fire_index' inputs and 'True' "
                              "inputs")
    if has_current(group):
        raise FastEngineError(f"compile_controller: group {name} has a decaying current (tau_u); the kernel executes "
                              "compartments whose current lasts one step")
    equations = normalise_code(str(group.user_equations))
    reset = normalise_code(group.event_codes.get("spike", ""))
    if threshold != ["v > v_th"] or reset != ["v = 0"]:
        raise FastEngineError(f"compile_controller: group {name} has threshold {threshold!r} and reset {reset!r}; "
                              "the kernel executes 'v > v_th' and 'v = 0'")
    refractory = group._refractory
    first = equations[0] if equations else ""
    if first in ("dv/dt = -v / tau_v : 1", "dv/dt = -v / tau_v : 1 (unless refractory)"):
        if (first.endswith("(unless refractory)")) != (refractory is not False):
            raise FastEngineError(f"compile_controller: group {name}: '(unless refractory)' and its refractory "
                                  f"period {refractory!r} disagree")
        # Brian2's generated code: exp((-dt)/tau_v), then v = factor * v
        factor, decays = math.exp((-dt_s) / float(group.namespace["tau_v"])), True
    elif first == "v : 1":
        factor, decays = 1.0, False
    else:
        raise FastEngineError(f"compile_controller: group {name} has equations {equations!r}; the kernel executes "
                              "'dv/dt = -v / tau_v : 1' or 'v : 1'")
    variables = []
    for line in equations[1:]:
        match = re.fullmatch(r"(\w+) : 1", line)
        if match is None:
            raise FastEngineError(f"compile_controller: group {name} has the equation {line!r}; the kernel keeps "
                                  "only dimensionless variables set by synapses ('X : 1')")
        variables.append(match.group(1))
    if refractory is False:
        steps = 1
    elif isinstance(refractory, str):
        raise FastEngineError(f"compile_controller: group {name} has a refractory condition {refractory!r}")
    else:
        steps = timestep(float(refractory), dt_s)
    return KIND_LIF, factor, float(group.namespace["v_th"]), steps, decays, variables


def _pathway_kind(syn, variables, target_name):
    """(kind, gate, variable offset, lo, hi) of a pathway's ``on_pre``, or FastEngineError."""
    statements = normalise_code(syn.pre.code)
    refused = FastEngineError(f"compile_controller: synapses {syn.name} execute {statements!r} on a spike; the kernel "
                              "executes 'v_post += w' alone, followed by 'w = clip(w ± X_post, lo, hi)' and "
                              "'X_post = 0', or followed by 'X_post = 1'")
    if not statements or statements[0] not in ("v_post += w", "v_post += w" + _GATE):
        raise refused
    gate = statements[0].endswith(_GATE)
    rest = statements[1:]
    if not rest:
        return P_STATIC, gate, -1, 0.0, 0.0
    if len(rest) == 1 and _SET.match(rest[0]):
        var = _SET.match(rest[0]).group("var")
        if (target_name, var) not in variables:
            raise refused
        return P_SET, gate, variables[(target_name, var)], 0.0, 0.0
    if len(rest) == 2 and _PLASTIC.match(rest[0]) and _CLEAR.match(rest[1]):
        m = _PLASTIC.match(rest[0])
        var = m.group("var")
        if _CLEAR.match(rest[1]).group("var") != var or (target_name, var) not in variables:
            raise refused
        kind = P_PLASTIC_PLUS if m.group("sign") == "+" else P_PLASTIC_MINUS
        return kind, gate, variables[(target_name, var)], float(m.group("lo")), float(m.group("hi"))
    raise refused


def compile_controller(network):
    """Read a built controller network (:mod:`models.control.controller_snn`) into a :class:`CompiledController`.

    Monitors and network operations are ignored (the executor does their work).

    Raises
    ------
    FastEngineError
        Anything the kernel does not execute exactly as Brian2 does.
    """
    check_schedule(network, "compile_controller")
    groups, dt_s = neuron_groups(network, "compile_controller")
    rows, floats, names, variables = [], [], [], {}
    offset, n_variables = 0, 0
    for group in groups:
        if isinstance(group, b2.Subgroup):
            raise FastEngineError(f"compile_controller: group {group.name}: the kernel needs whole groups")
        kind, factor, v_th, refractory, decays, extra = _compile_group(group, dt_s)
        n = len(group)
        rows.append([offset, offset + n, kind, refractory, -1, int(decays)])
        floats.append([factor, v_th])
        names.append(group.name)
        for var in extra:
            variables[(group.name, var)] = n_variables
            n_variables += n
        offset += n
    index_of = {name: g for g, name in enumerate(names)}
    order = {obj.name: position for position, obj in enumerate(network.sorted_objects)}
    synapses = sorted((o for o in network.objects if isinstance(o, b2.Synapses)), key=lambda s: order[s.pre.name])
    path_rows, clips, path_names, positions = [], [], [], {}
    indptr_parts, post_parts, weight_parts = [], [], []
    base, synapse_offset = 0, 0
    for syn in synapses:
        if syn.source.name not in index_of or syn.target.name not in index_of or isinstance(syn.target, b2.Subgroup):
            raise FastEngineError(f"compile_controller: synapses {syn.name} connect groups outside network "
                                  f"{network.name} or subgroups")
        check_pathway(syn, dt_s, "compile_controller")
        g_src, g_tgt = index_of[syn.source.name], index_of[syn.target.name]
        kind, gate, var, lo, hi = _pathway_kind(syn, variables, syn.target.name)
        if gate and rows[g_tgt][G_REFRACTORY] <= 1:
            raise FastEngineError(f"compile_controller: synapses {syn.name} gate on a target without refractoriness")
        n_src = len(groups[g_src])
        indptr, post, weight, where = csr_rows(syn, n_src, 0, rows[g_tgt][G_START], synapse_offset)
        indptr_parts.append(indptr)
        post_parts.append(post)
        weight_parts.append(weight)
        positions[syn.name] = where
        path_rows.append([g_src, g_tgt, base, kind, int(gate), var])
        clips.append([lo, hi])
        path_names.append(syn.pre.name)
        base += n_src + 1
        synapse_offset += len(weight)

    return CompiledController(
        group_names=names, groups=np.asarray(rows, dtype=np.int64), group_floats=np.asarray(floats, dtype=np.float64),
        pathway_names=path_names, pathways=np.asarray(path_rows, dtype=np.int64).reshape(-1, 6),
        pathway_clip=np.asarray(clips, dtype=np.float64).reshape(-1, 2),
        indptr=concatenate(indptr_parts, np.int64), post=concatenate(post_parts, np.int64),
        weight=concatenate(weight_parts, np.float64),
        synapse_position=positions, variables=variables, n_variables=max(n_variables, 1), dt_s=dt_s)

