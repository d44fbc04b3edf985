"""The order of the signal events: by µs tick, ties in the kernels' visiting order.

The read-out arbiter serves the events of one µs tick in a fixed order, so the kernels give their
events in a defined order: by tick, stably, in the order the segment-by-segment kernel visits the
pixels (:func:`sort_by_tick`); the one-pass kernel tags its events with (segment, key) so that
:func:`order_events` gives the same order.
"""

import math

import numpy as np
from numba import njit

__all__ = ["sort_by_tick", "order_events"]


@njit(cache=True, error_model="numpy")
def sort_by_tick(t, pixel, p, lo, hi):
    """Order the events ``lo:hi`` by µs tick, in place and stable.

    Called on each segment's events right after the segment (they lie within its time span, so
    ordering within segments orders the whole, and the segment's events are still in cache).
    Events of the same tick keep the kernel's order (deterministic, and the same for any chunking
    of the calls): the read-out arbiter serves them in that order. A counting sort on the integer
    tick, scattering the events straight into their places (a merge sort where the ticks are
    sparse); already ordered events are left alone.
    """
    n = hi - lo
    if n <= 1:
        return
    t_min = t[lo]
    t_max = t[lo]
    ordered = True
    tick_before = math.floor(t[lo])
    for i in range(lo + 1, hi):
        if t[i] < t_min:
            t_min = t[i]
        if t[i] > t_max:
            t_max = t[i]
        tick = math.floor(t[i])
        if tick < tick_before:
            ordered = False
        tick_before = tick
    if ordered:
        return
    base = math.floor(t_min)
    n_ticks = int(math.floor(t_max) - base) + 1
    sorted_t = np.empty(n, dtype=np.float64)
    sorted_pixel = np.empty(n, dtype=np.int64)
    sorted_p = np.empty(n, dtype=np.int8)
    if n_ticks <= 4 * n + 64:
        counts = np.zeros(n_ticks + 1, dtype=np.int64)
        for i in range(lo, hi):
            counts[int(math.floor(t[i]) - base) + 1] += 1
        for k in range(n_ticks):
            counts[k + 1] += counts[k]
        for i in range(lo, hi):
            k = int(math.floor(t[i]) - base)
            place = counts[k]
            counts[k] = place + 1
            sorted_t[place] = t[i]
            sorted_pixel[place] = pixel[i]
            sorted_p[place] = p[i]
    else:
        order = np.argsort(np.floor(t[lo:hi]), kind="mergesort")
        for k in range(n):
            sorted_t[k] = t[lo + order[k]]
            sorted_pixel[k] = pixel[lo + order[k]]
            sorted_p[k] = p[lo + order[k]]
    for k in range(n):
        t[lo + k] = sorted_t[k]
        pixel[lo + k] = sorted_pixel[k]
        p[lo + k] = sorted_p[k]



@njit(cache=True, error_model="numpy")
def order_events(gen_t, gen_code, n_gen, n_seg):
    """The order of events ``0:n_gen`` by (segment, µs tick, key), stable.

    ``gen_code[:, 1]`` is the segment, ``gen_code[:, 2]`` the key. A counting sort on the segment,
    then within each segment an insertion sort on (tick, key) where it has few events, else a
    counting sort on the tick (a stable merge sort where the ticks are sparse) followed by an
    insertion sort on the key within each tick.
    """
    order = np.empty(n_gen, dtype=np.int64)
    if n_gen == 0:
        return order
    ticks = np.empty(n_gen, dtype=np.int64)
    counts = np.zeros(n_seg + 1, dtype=np.int64)
    for e in range(n_gen):
        ticks[e] = int(math.floor(gen_t[e]))
        counts[gen_code[e, 1] + 1] += 1
    for q in range(n_seg):
        counts[q + 1] += counts[q]
    for e in range(n_gen):
        q = gen_code[e, 1]
        order[counts[q]] = e
        counts[q] += 1
    begin = 0
    for q in range(n_seg):
        end = counts[q]
        m = end - begin
        if m <= 32:
            for a in range(begin + 1, end):
                e = order[a]
                tick_e = ticks[e]
                key_e = gen_code[e, 2]
                j = a
                while j > begin:
                    f = order[j - 1]
                    if ticks[f] < tick_e or (ticks[f] == tick_e and gen_code[f, 2] <= key_e):
                        break
                    order[j] = f
                    j -= 1
                order[j] = e
        else:
            tick_min = ticks[order[begin]]
            tick_max = tick_min
            for a in range(begin, end):
                tick_min = min(tick_min, ticks[order[a]])
                tick_max = max(tick_max, ticks[order[a]])
            n_ticks = tick_max - tick_min + 1
            segment = order[begin:end].copy()
            if n_ticks <= 4 * m + 64:
                tick_counts = np.zeros(n_ticks + 1, dtype=np.int64)
                for a in range(m):
                    tick_counts[ticks[segment[a]] - tick_min + 1] += 1
                for k in range(n_ticks):
                    tick_counts[k + 1] += tick_counts[k]
                for a in range(m):
                    e = segment[a]
                    k = ticks[e] - tick_min
                    order[begin + tick_counts[k]] = e
                    tick_counts[k] += 1
            else:
                segment_ticks = np.empty(m, dtype=np.int64)
                for a in range(m):
                    segment_ticks[a] = ticks[segment[a]]
                by_tick = np.argsort(segment_ticks, kind="mergesort")
                for a in range(m):
                    order[begin + a] = segment[by_tick[a]]
            # Within each tick, an insertion sort on the key (stable; a tick holds few events).
            a = begin
            while a < end:
                run_end = a + 1
                while run_end < end and ticks[order[run_end]] == ticks[order[a]]:
                    run_end += 1
                for c in range(a + 1, run_end):
                    e = order[c]
                    key_e = gen_code[e, 2]
                    j = c
                    while j > a and gen_code[order[j - 1], 2] > key_e:
                        order[j] = order[j - 1]
                        j -= 1
                    order[j] = e
                a = run_end
        begin = end
    return order

