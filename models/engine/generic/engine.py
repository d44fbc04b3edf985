"""A Brian2 network compiled for the generic kernel, and its runs.

:func:`compile_network` admits the network (:func:`models.engine.common.admit`), lets Brian2
write its NumPy code objects (a run of zero duration on the NumPy target: nothing is compiled
and no step is computed), translates each object's statements
(:mod:`~models.engine.generic.translate`) and lays out the kernel's tables. The network's state
at that moment (every variable, ``lastspike``, the delays) is the engine's initial state; the
Brian2 objects are not changed.

:meth:`GenericNetwork.run` computes steps. Spikes of input groups are inputs: a
SpikeGeneratorGroup's are its own; a PoissonGroup's and a PoissonInput's draws are given
(``inputs``, ``poisson_counts``: e.g. recorded from a Brian2 run) or drawn by the engine from its
own generator (``seed``; not Brian2's stream of random numbers); a host input group's
(:func:`loihi_constraints.compartment.declare_input`, or ``host_groups``) must be given.
"""

import brian2 as b2
import numpy as np
from brian2.core.namespace import get_local_namespace
from brian2.core.variables import ArrayVariable
from brian2.groups.neurongroup import Resetter, StateUpdater, Thresholder

from loihi_constraints.compartment import declared_input, parameters_of

from models.engine.common import MONITORS, GenericEngineError, admit, csr_order

from .kernel import (G_SIZE, K_EXT, OP_GIVEN, OP_PATHWAY, OP_PROGRAM, OP_RESET, OP_THRESHOLD, P_NSYN, S_COND,
                     S_LASTSPIKE, S_NOTREF, S_PATHWAY, S_START, S_STOP, run_steps)
from .translate import Memory, ProgramBuilder, code_statements, variable_key

__all__ = ["GenericNetwork", "compile_network"]


def _parent(group):
    return group.source if isinstance(group, b2.Subgroup) else group


def _main_codeobj(obj):
    objs = [c for c in obj.code_objects if c.template_name != "synapses_push_spikes"]
    return objs[0] if objs else None


class _Plan:
    """One scheduled operation before translation."""

    def __init__(self, op, obj, group=None, pathway=None, codeobj=None, code="", conditional=True):
        self.op, self.obj, self.group, self.pathway = op, obj, group, pathway
        self.codeobj, self.code, self.conditional = codeobj, code, conditional
        self.statements = None


def _given(group, host_groups):
    return (isinstance(group, (b2.SpikeGeneratorGroup, b2.PoissonGroup)) or declared_input(group)
            or group.name in host_groups)


def _plan(network, host_groups):
    """Scheduled operations in Brian2's order, each with its code object and abstract code."""
    plans = []
    for obj in network.sorted_objects:
        if not obj.active or isinstance(obj, MONITORS):
            continue
        owner = getattr(obj, "group", None)
        owner = _parent(owner) if owner is not None else None
        if isinstance(obj, (b2.SpikeGeneratorGroup, )):
            plans.append(_Plan(OP_GIVEN, obj, group=obj))
        elif isinstance(obj, Thresholder):
            if _given(owner, host_groups):
                if not isinstance(owner, b2.SpikeGeneratorGroup):
                    plans.append(_Plan(OP_GIVEN, obj, group=owner))
                continue
            plans.append(_Plan(OP_THRESHOLD, obj, group=owner, codeobj=_main_codeobj(obj), code=obj.abstract_code))
        elif isinstance(obj, Resetter):
            if not _given(owner, host_groups):
                plans.append(_Plan(OP_RESET, obj, group=owner, codeobj=_main_codeobj(obj), code=obj.abstract_code,
                                   conditional=False))
        elif isinstance(obj, StateUpdater):
            if isinstance(owner, b2.Synapses):
                if obj.abstract_code.strip():  # admission refuses synaptic traces first
                    raise GenericEngineError(f"compile_network: synapses {owner.name}: state equations "
                                             f"{obj.abstract_code.strip()!r}; the engine runs no synaptic equations")
                continue
            if not _given(owner, host_groups) and obj.abstract_code.strip():
                plans.append(_Plan(OP_PROGRAM, obj, group=owner, codeobj=_main_codeobj(obj), code=obj.abstract_code))
        elif isinstance(obj, b2.synapses.synapses.SynapticPathway):
            if obj.prepost != "pre":
                raise GenericEngineError(f"compile_network: synapses {obj.synapses.name}: on_post pathway; the engine "
                                         "runs presynaptic pathways only")
            plans.append(_Plan(OP_PATHWAY, obj, group=_parent(obj.source), pathway=obj, codeobj=_main_codeobj(obj),
                               code=obj.abstract_code))
        elif isinstance(obj, b2.PoissonInput):
            plans.append(_Plan(OP_PROGRAM, obj, group=_parent(obj.group), codeobj=_main_codeobj(obj),
                               code=obj.abstract_code))
        elif isinstance(obj, b2.NetworkOperation):
            continue  # admitted only with host_groups: the host's code, replaced by the given spikes
        elif isinstance(obj, (b2.NeuronGroup, b2.PoissonGroup, b2.Synapses)):
            continue
        elif owner is not None and _given(owner, host_groups):
            continue  # an input group's own code (e.g. the reader of host events): its spikes are given
        elif owner is not None and obj.name == f"{owner.name}_current_decay" and parameters_of(owner) is not None \
                and parameters_of(owner).tau_u is not None:
            plans.append(_Plan(OP_PROGRAM, obj, group=owner, codeobj=_main_codeobj(obj), code=obj.abstract_code))
        else:
            raise GenericEngineError(f"compile_network: {obj.name}: a {type(obj).__name__}"
                                     + (f" of {owner.name}" if owner is not None else "")
                                     + "; the engine runs no code beyond a compartment's own (the current decay of a "
                                       "lif_group with tau_u)")
    return plans


class GenericNetwork:
    """A Brian2 network on the generic kernel (built by :func:`compile_network`).

    Attributes
    ----------
    dt_s : float
        Time step (s).
    group_names : list of str
        Groups whose spikes are recorded (every group with spikes), in table order.
    input_names : list of str
        The groups among them whose spikes are inputs (SpikeGeneratorGroup, PoissonGroup, host
        input groups), in table order.
    written : set of str
        ``group.variable`` of every variable the run computes (:meth:`state` reads them).
    step : int
        Next step to compute (Brian2's ``timestep`` of the network when compiled, then on).
    """

    def __init__(self, network, namespace=None, host_groups=()):
        self.name = network.name
        self.host_groups = set(host_groups)
        self.description, self.dt_s = admit(network, namespace, self.host_groups)
        previous = b2.prefs.codegen.target
        b2.prefs.codegen.target = "numpy"
        try:
            network.run(0 * b2.second, namespace=namespace or {})
        finally:
            b2.prefs.codegen.target = previous
        self.step = int(round(float(network.t_) / self.dt_s))
        self._build(network)

    # ------------------------------------------------------------------ build
    def _build(self, network):
        plans = _plan(network, self.host_groups)
        groups = []
        for p in plans:
            if p.group is not None and p.op in (OP_THRESHOLD, OP_GIVEN) and p.group not in groups:
                groups.append(p.group)
        for p in plans:
            if p.op == OP_PATHWAY and p.group not in groups:
                groups.append(p.group)
        self._groups = groups
        self.group_names = [g.name for g in groups]
        gindex = {g.name: k for k, g in enumerate(groups)}
        written = set()
        for p in plans:
            if p.codeobj is None:
                continue
            p.statements = code_statements(p.codeobj, p.code)
            for st in p.statements[1]:
                var = p.codeobj.variables.get(st.var)
                if st.op != ":=" and isinstance(var, ArrayVariable):
                    written.add(variable_key(var))
            if p.op == OP_THRESHOLD:
                for name in ("not_refractory", "lastspike"):
                    if name in p.group.variables:
                        written.add(f"{p.group.name}.{name}")
        payload = {}
        for g in groups:
            if _given(g, self.host_groups) and isinstance(g, b2.NeuronGroup):
                names = [n for n, v in g.variables.items() if isinstance(v, ArrayVariable) and not n.startswith("_")
                         and not v.scalar and v.owner is g and n not in ("i", "lastspike", "not_refractory")
                         and not v.read_only]
                payload[g.name] = names
                written.update(f"{g.name}.{n}" for n in names)
        memory = Memory()
        for key in sorted(written):
            owner_name, var_name = key.split(".", 1)
            owner = next(o for o in network.objects if o.name == owner_name)
            memory.add(key, owner.variables[var_name].get_value())
        # pathways
        pathways, pre_all, post_all, delay_all, ptr_all, syn_all = [], [], [], [], [], []
        syn_base = ptr_base = q_base = qn_base = 0
        ptab = []
        for p in plans:
            if p.op != OP_PATHWAY:
                continue
            syn = p.pathway.synapses
            pre = np.asarray(syn.variables["_synaptic_pre"].get_value(), dtype=np.int64)
            post = np.asarray(syn.variables["_synaptic_post"].get_value(), dtype=np.int64)
            n_syn = pre.size
            delays = np.asarray(p.pathway.variables["delay"].get_value(), dtype=np.float64) \
                if "delay" in p.pathway.variables else np.zeros(1)
            steps = np.floor(delays / self.dt_s + 0.5).astype(np.int64)
            steps = np.broadcast_to(steps, (n_syn,)) if steps.size == 1 else steps
            n_source = len(p.group)
            order, ptr = csr_order(pre, n_source, syn_base)
            syn_all.append(order.astype(np.int64) + syn_base)
            ptr_all.append(ptr)
            pre_all.append(pre)
            post_all.append(post)
            delay_all.append(np.ascontiguousarray(steps, dtype=np.int64))
            n_bins = int(steps.max()) + 1 if n_syn else 1
            # columns P_SOURCE, P_NSYN, P_PTRBASE, P_QBASE, P_NBINS, P_CAP, P_QNBASE of the kernel
            ptab.append([gindex[p.group.name], n_syn, ptr_base, q_base, n_bins, max(n_syn, 1), qn_base])
            pathways.append(p)
            p.pathway_index = len(pathways) - 1
            p.syn_base = syn_base
            syn_base += n_syn
            ptr_base += ptr.size
            q_base += n_bins * max(n_syn, 1)
            qn_base += n_bins
        cat = (lambda parts, dtype: np.concatenate(parts).astype(dtype) if parts else np.zeros(1, dtype=dtype))
        self._pre, self._post = cat(pre_all, np.int64), cat(post_all, np.int64)
        self._delay, self._ptr, self._syn_of = cat(delay_all, np.int64), cat(ptr_all, np.int64), cat(syn_all, np.int64)
        self._ptab = np.asarray(ptab, dtype=np.int64).reshape(-1, 7)
        self._queue = np.zeros(max(q_base, 1), dtype=np.int64)
        self._queue_n = np.zeros(max(qn_base, 1), dtype=np.int64)
        self._queue_now = np.zeros(max(len(pathways), 1), dtype=np.int64)
        # programs
        rows, sched, self._poisson_inputs, self._given = [], [], [], {}
        n_regs = 1
        width = max([len(g) for g in groups] + [int(r[P_NSYN]) for r in ptab] + [1])
        for p in plans:
            # columns S_OP, S_START, S_STOP, S_GROUP, S_PATHWAY, S_COND, S_LASTSPIKE, S_NOTREF of the kernel
            row = [p.op, 0, 0, gindex.get(getattr(p.group, "name", ""), -1), -1, -1, -1, -1]
            if p.op == OP_GIVEN:
                self._given[p.group.name] = p.group
                sched.append(row)
                continue
            domain = {OP_PATHWAY: "events", OP_RESET: "spikes"}.get(p.op, "neurons")
            external = {}
            if isinstance(p.obj, b2.PoissonInput):
                fname = next(n for n in p.codeobj.variables if n.endswith("_binomial"))
                external[fname] = (K_EXT, 0)
                self._poisson_inputs.append((len(sched), p.obj))
            if p.op == OP_PATHWAY:
                lo = p.syn_base
                pre = self._pre[lo:lo + p.pathway.synapses.variables["_synaptic_pre"].size]
                post = self._post[lo:lo + pre.size]
                builder = ProgramBuilder(p.obj.name, p.codeobj, memory, written, domain, syn_base=lo, pre=pre,
                                         post=post, external=external)
                row[S_PATHWAY] = p.pathway_index
            else:
                builder = ProgramBuilder(p.obj.name, p.codeobj, memory, written, domain, external=external)
            builder.scalar_statements(p.statements[0])
            builder.vector_statements(p.statements[1], conditional=p.conditional)
            if p.op == OP_PATHWAY:
                # event by event where Brian2 loops, unless no two synapses share a target and
                # nothing presynaptic is written: the events are then independent, and running
                # the statements one after another over all of them gives the same values
                independent = np.unique(post).size == post.size and not builder.writes_pre
                row[S_COND] = int(builder.per_event and not independent)
            if p.op == OP_THRESHOLD:
                row[S_COND] = builder.condition()
                for col, name in ((S_LASTSPIKE, "lastspike"), (S_NOTREF, "not_refractory")):
                    key = f"{p.group.name}.{name}"
                    row[col] = memory.bases[key][0] if key in memory.bases else -1
            row[S_START], row[S_STOP] = len(rows), len(rows) + len(builder.rows)
            rows.extend(builder.rows)
            n_regs = max(n_regs, builder.n_regs)
            sched.append(row)
        self._memory = memory
        self._mem = memory.array()
        self._code = np.asarray(rows, dtype=np.int64).reshape(-1, 8)
        self._sched = np.asarray(sched, dtype=np.int64).reshape(-1, 8)
        self._regs = np.zeros((n_regs, width))
        self._arange = np.arange(width, dtype=np.int64)
        sizes = [len(g) for g in groups]
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._gtab = np.asarray([[offsets[k], sizes[k], 1] for k in range(len(groups))], dtype=np.int64).reshape(-1, 3)
        self._spikes = np.zeros(max(int(offsets[-1]), 1), dtype=np.int64)
        self._n_spikes = np.zeros(max(len(groups), 1), dtype=np.int64)
        self._payload = payload
        self._gindex = gindex
        self.input_names = [name for name in self.group_names if name in self._given]
        self.written = written

    # ------------------------------------------------------------------ inputs
    def _input_table(self, n0, n_steps, inputs, rng):
        """CSR of the given spikes per (group, step), the payload bases and values."""
        groups = self._groups
        ptr = np.zeros((max(len(groups), 1), n_steps + 1), dtype=np.int64)
        idx_parts, val_parts, names = [], [], sorted({n for v in self._payload.values() for n in v})
        store = np.full((max(len(groups), 1), max(len(names), 1)), -1, dtype=np.int64)
        total = 0
        for name, group in self._given.items():
            g = self._gindex[name]
            payload = {}
            if name in inputs:
                given = inputs[name]
                i, t = np.asarray(given[0], dtype=np.int64), np.asarray(given[1], dtype=np.float64)
                payload = dict(given[2]) if len(given) > 2 else {}
                steps = np.round(t / self.dt_s).astype(np.int64)
            elif isinstance(group, b2.SpikeGeneratorGroup):
                times = np.asarray(group.variables["spike_time"].get_value(), dtype=np.float64)
                i = np.asarray(group.variables["neuron_index"].get_value(), dtype=np.int64)
                steps = np.asarray((times + 1e-3 * self.dt_s) / self.dt_s, dtype=np.int32).astype(np.int64)
                if float(np.asarray(group.variables["period"].get_value())) > 0:
                    raise GenericEngineError(f"GenericNetwork.run: group {name}: a periodic SpikeGeneratorGroup; the "
                                             "engine runs its spikes once (give them as inputs instead)")
            elif isinstance(group, b2.PoissonGroup):
                rates = np.broadcast_to(np.asarray(group.variables["rates"].get_value(), dtype=np.float64),
                                        (len(group),))
                fired = rng.random((n_steps, len(group))) < rates * self.dt_s
                s, i = np.nonzero(fired)
                steps = s.astype(np.int64) + n0
            else:
                raise GenericEngineError(f"GenericNetwork.run.inputs: group {name} is a host input; give its spikes "
                                         f"(inputs={{{name!r}: (indices, times_s)}})")
            keep = (steps >= n0) & (steps < n0 + n_steps)
            i, steps = i[keep], steps[keep]
            order = np.lexsort((i, steps))
            i, steps = i[order], steps[order]
            if i.size and (i.min() < 0 or i.max() >= len(group)):
                raise GenericEngineError(f"GenericNetwork.run.inputs: group {name}: index {int(i.max())} outside "
                                         f"0..{len(group) - 1}")
            counts = np.bincount(steps - n0, minlength=n_steps)
            ptr[g] = total + np.concatenate([[0], np.cumsum(counts)])
            idx_parts.append(i)
            values = np.zeros((max(len(names), 1), i.size))
            for v, var in enumerate(names):
                if var in self._payload.get(name, ()):
                    store[g, v] = self._memory.bases[f"{name}.{var}"][0]
                    if var in payload:
                        values[v] = np.asarray(payload[var], dtype=np.float64)[keep][order]
                    else:
                        store[g, v] = -1
            val_parts.append(values)
            total += i.size
        idx = np.concatenate(idx_parts) if idx_parts else np.zeros(1, dtype=np.int64)
        vals = np.concatenate(val_parts, axis=1) if val_parts else np.zeros((1, 1))
        return ptr, idx.astype(np.int64), store, np.ascontiguousarray(vals)

    def _external(self, n0, n_steps, poisson_counts, rng):
        ext_bases = np.full(max(self._sched.shape[0], 1), -1, dtype=np.int64)
        parts, base = [], 0
        for s, obj in self._poisson_inputs:
            n = len(obj.group)
            if obj.name in poisson_counts:
                counts = np.asarray(poisson_counts[obj.name], dtype=np.float64)[:n_steps]
                if counts.shape != (n_steps, n):
                    raise GenericEngineError(f"GenericNetwork.run.poisson_counts: {obj.name}: need shape "
                                             f"({n_steps}, {n}) (got {counts.shape})")
            else:
                p = float(obj._rate * self.dt_s) if not hasattr(obj._rate, "dim") else float(obj._rate) * self.dt_s
                counts = rng.binomial(int(obj._N), p, size=(n_steps, n)).astype(np.float64)
            ext_bases[s] = base
            parts.append(counts.ravel())
            base += counts.size
        # every PoissonInput program addresses its table at 0: shift its K_EXT operands to its base
        return (np.concatenate(parts) if parts else np.zeros(1)), ext_bases

    # ------------------------------------------------------------------ run
    def run(self, duration_s, inputs=None, poisson_counts=None, seed=None):
        """Compute ``duration_s`` of the network; returns ``{group: (indices, times_s)}`` of this run.

        Parameters
        ----------
        duration_s : float
            Simulated time (s), a whole number of steps.
        inputs : dict, optional
            Group name → ``(indices, times_s)`` or ``(indices, times_s, {variable: values})``: the
            spikes of an input group (times absolute, as Brian2's SpikeMonitor gives them) with
            the values of its variables at each spike (e.g. ``event_count``).
        poisson_counts : dict, optional
            PoissonInput name → array (steps × target neurons) of the number of its sources that
            fire in each step.
        seed : int, optional
            Seed of the engine's own draws (PoissonGroup and PoissonInput not given).
        """
        n_steps = int(round(float(duration_s) / self.dt_s))
        if n_steps < 0 or abs(n_steps * self.dt_s - float(duration_s)) > 1e-9 * max(1.0, abs(float(duration_s))):
            raise GenericEngineError(f"GenericNetwork.run.duration_s: {duration_s} s is not a whole number of "
                                     f"steps of {self.dt_s} s")
        rng = np.random.default_rng(seed)
        n0 = self.step
        ptr, idx, store, vals = self._input_table(n0, n_steps, dict(inputs or {}), rng)
        ext, ext_bases = self._external(n0, n_steps, dict(poisson_counts or {}), rng)
        code = self._code.copy()
        for s, _ in self._poisson_inputs:
            lo, hi = self._sched[s, S_START], self._sched[s, S_STOP]
            for col in (2, 4, 6):
                hit = code[lo:hi, col] == K_EXT
                code[lo:hi, col + 1][hit] += ext_bases[s]
        reserve = int(self._gtab[:, G_SIZE].sum()) if len(self._groups) else 0
        capacity = max(1024, 4 * reserve, min(reserve * n_steps // 8, 1 << 22))
        out_i = np.zeros(capacity, dtype=np.int64)
        out_s, out_g = np.zeros_like(out_i), np.zeros_like(out_i)
        out_n = np.zeros(1, dtype=np.int64)
        n, n1 = n0, n0 + n_steps
        while n < n1:
            n = run_steps(n, n1, n0, self.dt_s, self._sched, code, self._mem, self._regs, self._arange, self._gtab,
                          self._spikes, self._n_spikes, self._ptab, self._ptr, self._syn_of, self._delay, self._pre,
                          self._post, self._queue, self._queue_n, self._queue_now, ptr,
                          idx, store, vals, ext, ext_bases, out_i, out_s, out_g, out_n, reserve)
            if n < n1:
                out_i, out_s, out_g = (np.concatenate([a, np.zeros_like(a)]) for a in (out_i, out_s, out_g))
        self._n_spikes[:] = 0  # as Brian2 empties the spike spaces after a run
        self.step = n1
        m = int(out_n[0])
        out = {}
        for g, name in enumerate(self.group_names):
            sel = out_g[:m] == g
            out[name] = (out_i[:m][sel].copy(), out_s[:m][sel] * self.dt_s)
        return out

    def state(self, group, variable):
        """The current value of ``group.variable`` (NumPy array) as the engine holds it."""
        key = f"{group}.{variable}"
        if key not in self._memory.bases:
            raise GenericEngineError(f"GenericNetwork.state: {key} is not a variable the run writes "
                                     f"(written: {sorted(self.written)})")
        base, size = self._memory.bases[key]
        return self._mem[base:base + size].copy()


def compile_network(network, namespace=None, host_groups=()):
    """Compile a Brian2 network (or ``collect()`` list) for the generic kernel.

    Parameters
    ----------
    network : brian2.Network or list of Brian2 objects
    namespace : dict, optional
        The run namespace (as for ``Network.run``; default, as there, the caller's names).
    host_groups : iterable of str
        Groups whose spikes the host's network operations set: their spikes become inputs of
        :meth:`GenericNetwork.run`, and the network operations are left out.

    Returns
    -------
    GenericNetwork

    Raises
    ------
    GenericEngineError
        Naming the object and the term that the engine cannot run.
    """
    if not isinstance(network, b2.Network):
        network = b2.Network(*network) if isinstance(network, (list, tuple)) else network
    if namespace is None:  # as Network.run: the caller's local and global names
        namespace = get_local_namespace(level=1)
    return GenericNetwork(network, namespace=namespace, host_groups=host_groups)
