"""The Numba kernel that executes a :class:`models.engine.vision_description.CompiledNetwork`, spike for
spike Brian2's.

One call of :func:`advance_kernel` computes steps in the order of
:data:`loihi_constraints.compartment.LOIHI_SCHEDULE`, per kernel group (fused layers, see
:mod:`models.engine.vision_description`):

1. ``groups``: each compartment's ``not_refractory = (n - lastspike_step) >= refractory_steps``
   (always true for a group without refractoriness, whose refractory period is one step); a
   non-refractory compartment decays, ``v = exp(-dt/tau_v) · v`` (the factor computed once, with
   the same C ``exp`` of the same ``(-dt)/tau_v`` that Brian2's generated code computes);
2. ``synapses``: each synaptic pathway in Brian2's order (sorted by name within the slot), for
   each neuron of its source layers that spiked in the previous step (ascending index), each of its synapses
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
  :func:`models.engine.vision_executor.flush_period`-th step (up to 16; in between such a ``v`` is Brian2's and stays far above
  the subnormal numbers), so ``v`` equals Brian2's wherever Brian2's is above that bound;
- where a group's refractory period is one step, its threshold >= 0 and its decay factor in
  [0, 1] (:data:`MODE_FUSED`, the Hough and angle layers), the threshold test of a step and the
  decay of the next are one vectorised pass (the proof is at :data:`MODE_FUSED`), except in the
  last step of a call, so that ``v`` between calls is that of the step computed; other groups
  (:data:`MODE_SCAN`) are tested and decayed step by step as Brian2 does;
- the 200-sample moving average of the memory's angle is computed from the NumPy sums (the
  same pairwise additions, :func:`neurodrone_common.pairwise_sum.pairwise_sum`) of a table of the
  doubled angles' sines and cosines over the window, kept by the kernel, bit for bit the value of
  :func:`models.vision.hough_geometry.doubled_angle_mean` on the window.

The cost per step is one vectorised pass over the compartments (the fused threshold test and
decay; a chunk of 256 with a spike is read again) plus one addition per delivered synaptic event;
the input cells are read from lists the feed keeps per step. One kernel call computes a
millisecond (20 steps) and the window's sums; its tables and most of its state are two flat
arrays (:meth:`models.engine.vision_executor.NetworkExecutor._pack`), so that the call passes few arguments.
"""

import numpy as np  # noqa: F401 (np.int64 in kernels)
from numba import njit

# (numpy_sum stays importable from here)
from neurodrone_common.pairwise_sum import numpy_sum, pairwise_sum as _pairwise_sum
from models.engine.vision_description import KIND_LIF

__all__ = ["advance_kernel", "numpy_sum", "MODE_SCAN", "MODE_FUSED"]

#: Block of input cells tested together before looking at each (lets the compiler vectorise the
#: test of a block; most blocks hold no event).
_BLOCK = 16
#: Compartments of one vectorised threshold pass; a chunk with spikes is read again for them
#: [chosen: a long chunk keeps the vectorised loop's overhead small (3600 Hough compartments: 15
#: chunks), a short one keeps the second reading short: groups of up to _SMALL_GROUP compartments
#: (the 270 angle compartments, whose memory fires every step) take _SMALL_CHUNK].
_CHUNK = 256
_SMALL_GROUP, _SMALL_CHUNK = 1024, 64

#: How a group's threshold test and decay are executed (:class:`models.engine.vision_executor.NetworkExecutor` picks per group).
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
G_START, G_STOP, G_KIND, G_REFRACTORY, G_MODE, G_FLUSH_PERIOD = range(6)
GF_FACTOR, GF_V_TH, GF_FLUSH = range(3)
P_SOURCE, P_TARGET, P_BASE, P_COUNT, P_UNIFORM = range(5)
#: Columns of the pathway table.
P_COLUMNS = 5
# Entries of the header of NetworkExecutor's int64 array (scalars, then where each table starts).
(S_RECORDED, S_WINDOW_HEAD, S_WINDOW_TOTAL, S_INPUT_GROUP, S_RING_STEPS, S_ALWAYS_SCAN, S_WINDOW_VIEW,
 S_WINDOW_SAMPLES, S_WINDOW_SAMPLES_NOW, S_N_GROUPS, S_N_PATHWAYS, S_N_VIEWS, S_GROUPS_AT, S_PATHWAYS_AT,
 S_VIEWS_AT, S_LIST_COUNT_AT, S_LISTS_AT, S_RING_AT, S_RING_LENGTH, S_GROUPS_F_AT, S_WEIGHTS_AT,
 S_TABLE_AT, S_TABLE_LENGTH, S_WORK_AT, S_WORK_LENGTH, S_VIEW_SIZES, S_WATCH_GROUP, S_WATCH_ACTIVE_STEPS,
 S_WATCH_LAST_STEP, S_HEADER) = range(30)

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
def advance_kernel(step0, n_steps, ints, floats, indptr, post, weight, v, last_step, event_count, counts,
                    slot_events, slot_cells, rec):
    """Compute steps ``step0 .. step0 + n_steps - 1``; returns the steps computed, fewer when ``rec``
    has no room for another step's spikes (see :class:`NetworkExecutor` for the arrays).

    ``ints`` (int64) holds the scalars (``S_*``), the group, pathway and view tables, each
    group's spikes of the last step (``lists``, ``list_count``) and the window's ring; ``floats``
    the groups' decay factors, thresholds and flush bounds, the pathways' uniform weights, the
    window's table and its sums. ``lists[group_start[g] : group_start[g] + list_count[g]]`` holds
    group g's spikes of the previous step (ascending) on entry, and those of the last step
    computed on return. Spikes of the recorded views are appended to ``rec``.
    """
    scalars = ints
    n_groups = ints[S_N_GROUPS]
    n_pathways = ints[S_N_PATHWAYS]
    n_total = v.shape[0]
    at = ints[S_GROUPS_AT]
    groups = ints[at:at + 6 * n_groups].reshape((n_groups, 6))
    at = ints[S_PATHWAYS_AT]
    pathways = ints[at:at + P_COLUMNS * n_pathways].reshape((n_pathways, P_COLUMNS))
    at = ints[S_VIEWS_AT]
    views = ints[at:at + 3 * ints[S_N_VIEWS]].reshape((ints[S_N_VIEWS], 3))
    at = ints[S_LIST_COUNT_AT]
    list_count = ints[at:at + n_groups]
    at = ints[S_LISTS_AT]
    lists = ints[at:at + n_total]
    at = ints[S_RING_AT]
    window_ring = ints[at:at + 5 * ints[S_RING_LENGTH]].reshape((5, ints[S_RING_LENGTH]))
    at = ints[S_GROUPS_F_AT]
    groups_f = floats[at:at + 3 * n_groups].reshape((n_groups, 3))
    at = ints[S_WEIGHTS_AT]
    pathway_weight = floats[at:at + n_pathways]
    at = ints[S_TABLE_AT]
    window_table = floats[at:at + 2 * ints[S_TABLE_LENGTH]].reshape((2, ints[S_TABLE_LENGTH]))
    at = ints[S_WORK_AT]
    window_work = floats[at:at + ints[S_WORK_LENGTH]]
    input_group = scalars[S_INPUT_GROUP]
    ring_steps = scalars[S_RING_STEPS]
    always_scan = scalars[S_ALWAYS_SCAN] != 0
    window_view = scalars[S_WINDOW_VIEW]
    window_samples = scalars[S_WINDOW_SAMPLES]
    n_recorded = scalars[S_RECORDED]
    watch_group = scalars[S_WATCH_GROUP]
    head = scalars[S_WINDOW_HEAD]
    total = scalars[S_WINDOW_TOTAL]
    spikes = lists[:n_total]
    decayed_ahead = 0  # bit g: group g's decay of this step was done by the last step's fused pass
    room = rec.shape[1]
    steps_done = n_steps
    for s in range(n_steps):
        if n_recorded + ints[S_VIEW_SIZES] > room:  # a step records at most every viewed neuron
            steps_done = s
            break
        n = step0 + s
        # v between two calls is that of the last step computed: no fused pass in the last step
        # (nor in one after which the recording may be full)
        fuse_allowed = s < n_steps - 1 and n_recorded + 2 * ints[S_VIEW_SIZES] <= room
        # 1. groups: decay of the non-refractory compartments; every flush period, |v| below the
        #    group's flush bound becomes 0 (such a v can change no spike, CompiledNetwork.group_flush;
        #    between two flushes v is Brian2's, and stays far above the subnormal numbers)
        for g in range(n_groups):
            if groups[g, G_KIND] != KIND_LIF:
                continue
            f = groups_f[g, GF_FACTOR]
            if f == 1.0 or (decayed_ahead >> g) & 1:
                continue
            flush = groups_f[g, GF_FLUSH]
            do_flush = flush > 0.0 and n % groups[g, G_FLUSH_PERIOD] == 0
            # views with indices from 0: the compiler then vectorises these loops
            vg = v[groups[g, G_START]:groups[g, G_STOP]]
            r = groups[g, G_REFRACTORY]
            if r == 1:  # never refractory at this point of a step
                if do_flush:
                    for i in range(vg.shape[0]):
                        x = f * vg[i]
                        vg[i] = x if abs(x) >= flush else 0.0
                else:
                    for i in range(vg.shape[0]):
                        vg[i] = f * vg[i]
            else:
                lg = last_step[groups[g, G_START]:groups[g, G_STOP]]
                for i in range(vg.shape[0]):
                    if n - lg[i] >= r:
                        x = f * vg[i]
                        vg[i] = x if (not do_flush or abs(x) >= flush) else 0.0
        decayed_ahead = 0
        # 2. synapses: the previous step's spikes, pathway by pathway in Brian2's order
        for p in range(n_pathways):
            g = pathways[p, P_SOURCE]
            target = pathways[p, P_TARGET]
            first = groups[g, G_START]
            # rows for every compartment of the source kernel group (empty outside the source layers)
            base = pathways[p, P_BASE] - first
            with_count = pathways[p, P_COUNT] != 0
            # a target of refractory period 1 step is never refractory here (it fired at most
            # in the previous step): no test. v += w * 0 is skipped (it changes no v but -0.0).
            r_target = groups[target, G_REFRACTORY]
            check = r_target != 1
            uniform = pathways[p, P_UNIFORM] != 0  # one weight for all: no weight to load per synapse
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
            i0 = groups[input_group, G_START]
            for k in range(i0, i0 + list_count[input_group]):
                event_count[spikes[k]] = 0  # only the last step's spiking cells hold a count
            m = 0
            ring_slot = n % ring_steps
            n_cells = groups[input_group, G_STOP] - i0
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
            if groups[g, G_KIND] != KIND_LIF:
                continue
            a = groups[g, G_START]
            th = groups_f[g, GF_V_TH]
            r = groups[g, G_REFRACTORY]
            m = 0
            stop = groups[g, G_STOP]
            chunk = _CHUNK if stop - a > _SMALL_GROUP else _SMALL_CHUNK
            if groups[g, G_MODE] == MODE_FUSED and fuse_allowed and g < 63:
                # the threshold test of this step and the decay of the next in one pass (MODE_FUSED),
                # a chunk at a time; a chunk with spikes is then read again for them (ascending)
                f = groups_f[g, GF_FACTOR]
                flush = groups_f[g, GF_FLUSH]
                with_flush = flush > 0.0 and (n + 1) % groups[g, G_FLUSH_PERIOD] == 0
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
                scalars[S_WATCH_ACTIVE_STEPS] += 1
                scalars[S_WATCH_LAST_STEP] = n
            for k in range(a, a + m):
                i = spikes[k]
                last_step[i] = n
                v[i] = 0.0
        for q in range(views.shape[0]):
            g = views[q, 0]
            start = views[q, 1]
            stop = views[q, 2]
            a = groups[g, G_START]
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
    scalars[S_RECORDED] = n_recorded
    scalars[S_WINDOW_HEAD] = head
    scalars[S_WINDOW_TOTAL] = total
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
    count = np.int64(0)  # (not a literal: one compiled version of _pairwise_sum)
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
    first = np.int64(0)
    work[0] = 0.0 + _pairwise_sum(values_0, first, count, frames, partial)  # numpy.sum: 0.0 + the pairwise sum
    work[1] = 0.0 + _pairwise_sum(values_1, first, count, frames, partial)
    work[2] = count
    scalars[S_WINDOW_SAMPLES_NOW] = count

