"""The state of one compiled network and the calls of its kernel: :class:`NetworkExecutor`.

:class:`NetworkExecutor` holds ``v``, the last spike steps, the input ring and the recording of a
:class:`models.engine.vision_description.CompiledNetwork`, lays out the tables of
:func:`models.engine.vision_kernel.advance_kernel` (two flat arrays, :meth:`NetworkExecutor._pack`)
and calls it a chunk of steps at a time, growing (or trimming) the recording between calls.
Recorded layers, the moving-average window and the watched group are named by their Brian2 group.
"""

import math

import numpy as np

from neurodrone_common.pairwise_sum import PAIRWISE_DEPTH
from models.engine.common import FastEngineError
from models.engine.vision_description import KIND_LIF
from models.engine.vision_kernel import (G_FLUSH_PERIOD, G_KIND, G_MODE, G_REFRACTORY, G_START, G_STOP, GF_FACTOR,
                                         GF_FLUSH, GF_V_TH, MODE_FUSED, MODE_SCAN, P_BASE, P_COLUMNS, P_COUNT,
                                         P_SOURCE, P_TARGET, P_UNIFORM,
                                         S_ALWAYS_SCAN, S_GROUPS_AT, S_GROUPS_F_AT, S_HEADER,
                                         S_INPUT_GROUP, S_LIST_COUNT_AT, S_LISTS_AT, S_N_GROUPS, S_N_PATHWAYS,
                                         S_N_VIEWS, S_PATHWAYS_AT, S_RECORDED, S_RING_AT, S_RING_LENGTH,
                                         S_RING_STEPS, S_TABLE_AT, S_TABLE_LENGTH, S_VIEW_SIZES, S_VIEWS_AT,
                                         S_WATCH_ACTIVE_STEPS, S_WATCH_GROUP, S_WATCH_LAST_STEP, S_WEIGHTS_AT,
                                         S_WINDOW_HEAD, S_WINDOW_SAMPLES, S_WINDOW_SAMPLES_NOW, S_WINDOW_TOTAL,
                                         S_WINDOW_VIEW, S_WORK_AT, S_WORK_LENGTH, advance_kernel)

__all__ = ["NetworkExecutor", "flush_period"]

#: Most steps between two flushes of a group's small ``v`` (see :func:`flush_period`).
MAX_FLUSH_PERIOD = 16


def flush_period(factor, flush):
    """Steps between two flushes of a group (1 .. :data:`MAX_FLUSH_PERIOD`).

    Between two flushes a ``v`` below the bound decays as in Brian2 (it is Brian2's ``v``, and
    absorbed like 0 by the next weight); the period is short enough that such a ``v`` stays 2^30
    above the smallest normal double (2^-1022), so no step computes with subnormal numbers.
    """
    if not (flush > 0.0 and 0.0 < factor < 1.0):
        return 1
    room = math.log2(flush) + 1022.0 - 30.0  # halvings from the bound to 2^-992
    per_step = -math.log2(factor)
    return int(max(1, min(MAX_FLUSH_PERIOD, math.floor(room / per_step))))


class NetworkExecutor:
    """Runs a :class:`models.engine.vision_description.CompiledNetwork` step by step; holds its state.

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
        Name of a group (a kernel group of its own) whose activity the kernel counts: the steps in which it fired
        (:attr:`watched_active_steps`) and the last of them (:attr:`watched_last_step`), two
        integers updated in each step at no other cost (:mod:`models.loop.starvation`).

    Attributes
    ----------
    step : int
        The next step to compute.
    v : numpy.ndarray
        Every compartment's v (global index space; input cells 0).
    group_mode : numpy.ndarray
        :data:`models.engine.vision_kernel.MODE_FUSED` or ``MODE_SCAN`` per kernel group: how its
        threshold test and decay run.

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
        self._watch_group = -1
        if watch is not None:
            if watch not in c.layer_names:
                raise FastEngineError(f"NetworkExecutor.watch: unknown group {watch!r} (known: {c.layer_names})")
            g, start, stop = c.layer_range(watch)
            if (start, stop) != (int(c.group_start[g]), int(c.group_stop[g])):
                raise FastEngineError(f"NetworkExecutor.watch: group {watch!r} is fused with others into kernel "
                                      f"group {c.group_names[g]}; the kernel counts whole kernel groups")
            self._watch_group = g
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
            if name not in c.layer_names:
                raise FastEngineError(f"NetworkExecutor.record: unknown group {name!r} (known: {c.layer_names})")
            g, first, last = c.layer_range(name)
            size = last - first
            stop = size if stop is None else int(stop)
            if not 0 <= int(start) < stop <= size:
                raise FastEngineError(f"NetworkExecutor.record: {label} range {start}..{stop} is outside group {name} "
                                      f"(0..{size})")
            self.views[label] = (first + int(start), first + stop)
            view_rows.append((g, first + int(start), first + stop))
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

        ``self._ints`` (int64): the header (``S_*``), the group table (columns ``G_*``), the
        pathway table (``P_*``), the view table (group, start, stop), ``list_count``, ``lists``
        and the window's ring (rows 0-1: index and step of the last spikes; rows 2-4: the stack of
        :func:`neurodrone_common.pairwise_sum.pairwise_sum`). ``self._floats`` (float64): the groups'
        factor, threshold and flush bound (``GF_*``), the pathways' uniform weights, the window's table and its
        work area (the sums and count, the two value buffers, the partial sums).
        """
        c = self.compiled
        n_groups, n_pathways, n_views = len(c.group_names), len(c.pathway_source), len(self._view_table)
        groups = np.zeros((n_groups, 6), dtype=np.int64)
        groups[:, G_START] = c.group_start
        groups[:, G_STOP] = c.group_stop
        groups[:, G_KIND] = c.group_kind
        groups[:, G_REFRACTORY] = c.group_refractory
        groups[:, G_MODE] = self.group_mode
        groups[:, G_FLUSH_PERIOD] = [flush_period(float(c.group_factor[g]), float(c.group_flush[g]))
                                      for g in range(n_groups)]
        pathways = np.zeros((n_pathways, P_COLUMNS), dtype=np.int64)
        pathways[:, P_SOURCE] = c.pathway_source
        pathways[:, P_TARGET] = c.pathway_target
        pathways[:, P_BASE] = c.pathway_indptr_base
        pathways[:, P_COUNT] = c.pathway_count_term
        pathways[:, P_UNIFORM] = c.pathway_uniform
        ring_length = max(self._window_samples, PAIRWISE_DEPTH)
        int_parts = [("groups", groups.size), ("pathways", pathways.size), ("views", self._view_table.size),
                     ("list_count", n_groups), ("lists", c.n_neurons), ("ring", 5 * ring_length)]
        at, offsets = S_HEADER, {}
        for name, size in int_parts:
            offsets[name] = (at, at + size)
            at += size
        ints = np.zeros(at, dtype=np.int64)
        groups_f = np.zeros((n_groups, 3))
        groups_f[:, GF_FACTOR] = c.group_factor
        groups_f[:, GF_V_TH] = c.group_v_th
        groups_f[:, GF_FLUSH] = c.group_flush
        work_length = 3 + 2 * self._window_samples + PAIRWISE_DEPTH
        float_parts = [("groups_f", groups_f.size), ("weights", n_pathways), ("table", window_table.size),
                       ("work", work_length)]
        at = 0
        for name, size in float_parts:
            offsets[name] = (at, at + size)
            at += size
        floats = np.zeros(at)
        header = {S_N_GROUPS: n_groups, S_N_PATHWAYS: n_pathways, S_N_VIEWS: n_views,
                  S_GROUPS_AT: offsets["groups"][0], S_PATHWAYS_AT: offsets["pathways"][0],
                  S_VIEWS_AT: offsets["views"][0], S_LIST_COUNT_AT: offsets["list_count"][0],
                  S_LISTS_AT: offsets["lists"][0], S_RING_AT: offsets["ring"][0], S_RING_LENGTH: ring_length,
                  S_GROUPS_F_AT: offsets["groups_f"][0], S_WEIGHTS_AT: offsets["weights"][0],
                  S_TABLE_AT: offsets["table"][0], S_TABLE_LENGTH: window_table.shape[1],
                  S_WORK_AT: offsets["work"][0], S_WORK_LENGTH: work_length,
                  S_INPUT_GROUP: c.input_group, S_RING_STEPS: self.ring_steps,
                  S_ALWAYS_SCAN: int(self.always_scan),
                  S_WINDOW_VIEW: self._labels.index(self._window_label) if self._window_label is not None else -1,
                  S_WINDOW_SAMPLES: self._window_samples, S_VIEW_SIZES: self._view_sizes,
                  S_WATCH_GROUP: self._watch_group}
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
        self._scalars = ints[:S_HEADER]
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
        for key in (S_RECORDED, S_WINDOW_HEAD, S_WINDOW_TOTAL, S_WINDOW_SAMPLES_NOW, S_WATCH_ACTIVE_STEPS):
            self._scalars[key] = 0
        self._scalars[S_WATCH_LAST_STEP] = -1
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
            computed = advance_kernel(self.step, chunk, *self._arguments)
            self.step += computed
            done += computed
            if computed < chunk and self.keep_history:  # the recording is full: make room, go on
                self._grow()
            elif computed < chunk:
                self._drop_oldest()

    def _drop_oldest(self):
        """Keep the newest half of the full recording (the kernel's room for a call stays)."""
        n = int(self._scalars[S_RECORDED])
        keep = min(n, self._rec.shape[1] // 2)
        self._rec[:, :keep] = self._rec[:, n - keep:n].copy()
        self._scalars[S_RECORDED] = keep
        self.dropped += n - keep
        self._spikes_cache = {}

    def _grow(self):
        needed = int(self._scalars[S_RECORDED]) + max(1, self._view_sizes)
        rec = np.zeros((3, max(needed, 2 * self._rec.shape[1])), dtype=np.int64)
        n = int(self._scalars[S_RECORDED])
        rec[:, :n] = self._rec[:, :n]
        self._rec = rec
        self._bind()

    @property
    def watched_active_steps(self):
        """Steps computed since the last :meth:`reset` in which the watched group fired (0 without one)."""
        return int(self._scalars[S_WATCH_ACTIVE_STEPS])

    @property
    def watched_last_step(self):
        """The last step in which the watched group fired, -1 before any (or without one)."""
        return int(self._scalars[S_WATCH_LAST_STEP])

    @property
    def n_recorded(self):
        """Spikes recorded so far, all labels together."""
        return int(self._scalars[S_RECORDED])

    def spikes_of(self, label):
        """(indices, steps) recorded under ``label`` (arrays valid until the next :meth:`advance`)."""
        if label not in self.views:
            raise FastEngineError(f"NetworkExecutor.spikes_of: {label!r} is not recorded (recorded: {self._labels})")
        n = int(self._scalars[S_RECORDED])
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
        ``numpy.sum`` of the values in that order, bit for bit
        (:func:`neurodrone_common.pairwise_sum.pairwise_sum`).
        """
        work = self._window_work
        return float(work[0]), float(work[1]), int(work[2])


