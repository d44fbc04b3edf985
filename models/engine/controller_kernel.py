"""The Numba kernel of the spiking PD controller: steps of a
:class:`models.engine.controller_description.CompiledController`, spike for spike and weight for
weight Brian2's.

Each step in the order of :data:`loihi_constraints.compartment.LOIHI_SCHEDULE`:

1. ``groups``: ``not_refractory = (n − lastspike) >= refractory_steps`` where the group has a
   refractory period of more than one step; a non-refractory compartment decays,
   ``v = exp((−dt)/tau_v) · v`` (the factor computed once, as Brian2's generated code does);
2. ``synapses``: each synaptic pathway in Brian2's order, for each neuron of its source that
   spiked in the previous step (ascending index), each of its synapses (ascending synapse
   index), the statements of its ``on_pre`` in their order
   (:mod:`models.engine.controller_description` lists the forms);
3. ``thresholds``: ``v > v_th`` (and ``not_refractory``) for a compartment, ``i == fire_index`` for a
   host input group, every neuron for a tonic group;
4. ``resets``: ``v = 0``.

Each addition and ``clip`` is the same IEEE double operation in the same order as Brian2's
generated code, so the spikes and the weights are Brian2's (``tests/test_fast_controller.py``
compares every spike of every group and the plastic weights over a closed-loop run with
reward spikes).
"""

from numba import njit

from models.engine.controller_description import (G_DECAYS, G_FIRE, G_KIND, G_REFRACTORY, G_START, G_STOP,
                                                   KIND_INDEX, KIND_LIF, P_PLASTIC_PLUS, P_SET, P_STATIC, Q_BASE,
                                                   Q_GATE, Q_KIND, Q_SOURCE, Q_TARGET, Q_VAR)

__all__ = ["advance_controller"]


@njit(cache=True, nogil=True)
def advance_controller(step0, n_steps, groups, gfloat, pathways, clip, indptr, post, weight, v, lastspike, notref, var,
             spikes, spike_start, spike_count, new_spikes, record, rec_index, rec_step, rec_n, monitor, monitor_period,
             monitor_out):
    """Steps ``step0 .. step0 + n_steps − 1``; returns the steps done (fewer when the record is full)."""
    n_groups = groups.shape[0]
    for n in range(step0, step0 + n_steps):
        if rec_n[0] + v.shape[0] > rec_index.shape[0]:
            return n - step0
        # the weight monitors (Brian2's StateMonitor, when="start")
        if monitor_period > 0 and n % monitor_period == 0:
            row = n // monitor_period
            if row < monitor_out.shape[0]:
                for m in range(monitor.shape[0]):
                    monitor_out[row, m] = weight[monitor[m]]
        # groups: refractoriness, decay
        for g in range(n_groups):
            if groups[g, G_KIND] != KIND_LIF:
                continue
            lo, hi, ref = groups[g, G_START], groups[g, G_STOP], groups[g, G_REFRACTORY]
            if ref > 1:
                for i in range(lo, hi):
                    notref[i] = (n - lastspike[i]) >= ref
            if groups[g, G_DECAYS]:
                factor = gfloat[g, 0]
                if ref > 1:
                    for i in range(lo, hi):
                        if notref[i]:
                            v[i] = factor * v[i]
                else:
                    for i in range(lo, hi):
                        v[i] = factor * v[i]
        # synapses: the previous step's spikes, pathway by pathway in Brian2's order
        for p in range(pathways.shape[0]):
            src, kind, gate, offset = pathways[p, Q_SOURCE], pathways[p, Q_KIND], pathways[p, Q_GATE], pathways[p, Q_VAR]
            first_src, base = groups[src, G_START], pathways[p, Q_BASE]
            lo_w, hi_w = clip[p, 0], clip[p, 1]
            tgt_start = groups[pathways[p, Q_TARGET], G_START]
            if kind == P_STATIC and gate == 0:  # the common case, without the branches below
                for s in range(spike_start[src], spike_start[src] + spike_count[src]):
                    i = spikes[s] - first_src
                    for k in range(indptr[base + i], indptr[base + i + 1]):
                        v[post[k]] += weight[k]
                continue
            for s in range(spike_start[src], spike_start[src] + spike_count[src]):
                i = spikes[s] - first_src
                for k in range(indptr[base + i], indptr[base + i + 1]):
                    j = post[k]
                    if gate == 0 or notref[j]:
                        v[j] += weight[k]
                    if kind == P_STATIC:
                        continue
                    x = offset + (j - tgt_start)
                    if kind == P_SET:
                        var[x] = 1.0
                    else:
                        w = weight[k] + var[x] if kind == P_PLASTIC_PLUS else weight[k] - var[x]
                        if w < lo_w:
                            w = lo_w
                        elif w > hi_w:
                            w = hi_w
                        weight[k] = w
                        var[x] = 0.0
        # thresholds and resets: this step's spikes
        count = 0
        for g in range(n_groups):
            lo, hi, kind = groups[g, G_START], groups[g, G_STOP], groups[g, G_KIND]
            spike_start[g] = count
            if kind == KIND_LIF:
                th = gfloat[g, 1]
                ref = groups[g, G_REFRACTORY]
                for i in range(lo, hi):
                    if v[i] > th and (ref <= 1 or notref[i]):
                        new_spikes[count] = i
                        count += 1
                        lastspike[i] = n
                        v[i] = 0.0
                        if ref > 1:
                            notref[i] = False
            elif kind == KIND_INDEX:
                f = groups[g, G_FIRE]
                if 0 <= f < hi - lo:
                    new_spikes[count] = lo + f
                    count += 1
            else:
                for i in range(lo, hi):
                    new_spikes[count] = i
                    count += 1
            spike_count[g] = count - spike_start[g]
            if record[g]:
                for s in range(spike_start[g], count):
                    rec_index[rec_n[0]] = new_spikes[s]
                    rec_step[rec_n[0]] = n
                    rec_n[0] += 1
        for s in range(count):
            spikes[s] = new_spikes[s]
    return n_steps

