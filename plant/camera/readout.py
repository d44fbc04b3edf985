"""The camera's noise events and its read-out bus.

Pixels travel through the kernels as the code ``x + 65536·y`` (:func:`pixel_code`), so that
writing an event needs no division. :func:`noise_events` turns one noise block's random draws into
events; :func:`finish` merges a call's signal events with the noise and sends them through the
read-out bus of limited rate into :data:`plant.events.EVENT_DTYPE` records.
"""

import math

import numpy as np
from numba import njit

from plant.camera.bands import search_left

__all__ = ["pixel_code", "finish", "noise_events"]


def pixel_code(x, y):
    """The code of pixel ``(x, y)`` the kernels carry: ``x + 65536·y`` (both below 32768)."""
    return np.asarray(x, dtype=np.int64) + (np.asarray(y, dtype=np.int64) << 16)



@njit(cache=True, error_model="numpy")
def finish(t, pixel, p, n_signal, noise_t, noise_pixel, noise_p, t_start,
           queue_t, queue_pixel, queue_p, bus_last_t, bus_interval, t_end, out):
    """Serialise and write out the events of one call, in one pass.

    Merges the signal events (ordered by tick by :func:`advance`) with the noise events that
    arrive in ``[t_start, t_end)`` (``noise_*`` are sorted by time and may extend beyond that
    interval on either side), sends everything through the read-out bus after the events still
    queued from the previous call (``o_i = max(arrival_i, o_{i−1} + bus_interval)``: an event
    that finds the bus busy waits, none is dropped), and writes the events that leave the bus
    before ``t_end`` into ``out`` (an :data:`plant.events.EVENT_DTYPE` array, long enough for
    every event of the call). Pixels are given as ``x + 65536·y`` (:func:`pixel_code`).

    Returns
    -------
    n_out : int
        Number of events written to ``out``.
    queue_t, queue_pixel, queue_p : arrays
        Events still waiting on the bus at ``t_end`` (their output times).
    bus_last_t : float
        Output time of the last event sent.
    """
    j = search_left(noise_t, 0, noise_t.shape[0], t_start)
    n_noise = search_left(noise_t, j, noise_t.shape[0], t_end)
    n_queue = queue_t.shape[0]
    n_total = n_queue + n_signal + (n_noise - j)
    # Allocated before the loop (an array assigned inside it would be reference-counted at every
    # event); the queue stays empty unless the read-out bus is saturated.
    new_queue_t = np.empty(n_total, dtype=np.float64)
    new_queue_pixel = np.empty(n_total, dtype=np.int64)
    new_queue_p = np.empty(n_total, dtype=np.int8)
    out_x = out["x"]
    out_y = out["y"]
    out_t = out["t"]
    out_p = out["p"]
    n_out = 0
    n_kept = 0
    previous = bus_last_t
    # 1. The events still queued from the previous call keep their output times.
    for k in range(n_queue):
        o = queue_t[k]
        if o < t_end and n_kept == 0:
            out_x[n_out] = queue_pixel[k] & 0xFFFF
            out_y[n_out] = queue_pixel[k] >> 16
            out_t[n_out] = math.floor(o)
            out_p[n_out] = queue_p[k]
            n_out += 1
        else:
            new_queue_t[n_kept] = o
            new_queue_pixel[n_kept] = queue_pixel[k]
            new_queue_p[n_kept] = queue_p[k]
            n_kept += 1
    # 2. The new events, signal and noise merged (noise first within a tick), through the bus.
    i = 0
    next_noise = noise_t[j] if j < n_noise else math.inf
    for k in range(n_total - n_queue):
        if i < n_signal and next_noise >= math.floor(t[i]) + 1.0:
            arrival = t[i]
            event_pixel = pixel[i]
            event_p = p[i]
            i += 1
        else:
            arrival = next_noise
            event_pixel = noise_pixel[j]
            event_p = noise_p[j]
            j += 1
            next_noise = noise_t[j] if j < n_noise else math.inf
        earliest = previous + bus_interval
        o = arrival if arrival > earliest else earliest
        previous = o
        if o < t_end and n_kept == 0:
            out_x[n_out] = event_pixel & 0xFFFF
            out_y[n_out] = event_pixel >> 16
            out_t[n_out] = math.floor(o)
            out_p[n_out] = event_p
            n_out += 1
        else:
            new_queue_t[n_kept] = o
            new_queue_pixel[n_kept] = event_pixel
            new_queue_p[n_kept] = event_p
            n_kept += 1
    return n_out, new_queue_t[:n_kept], new_queue_pixel[:n_kept], new_queue_p[:n_kept], previous



@njit(cache=True, error_model="numpy")
def noise_events(pixel_index, uniform, shot_polarity, n_leak, width, block_start_us, block_us):
    """The noise events of one block from its random draws, sorted by time (stable).

    ``pixel_index``: image index ``y·width + x`` of each event; ``uniform``: its uniform draw in
    [0, 1) (arrival ``block_start_us + uniform·block_us``); the first ``n_leak`` events are leak
    events (ON), the others shot noise with polarity ``shot_polarity``. Returns (arrival µs,
    pixel code, polarity).
    """
    n = pixel_index.shape[0]
    arrival = np.empty(n, dtype=np.float64)
    for k in range(n):
        arrival[k] = block_start_us + uniform[k] * block_us
    order = np.argsort(arrival, kind="mergesort")
    sorted_t = np.empty(n, dtype=np.float64)
    code = np.empty(n, dtype=np.int64)
    polarity = np.empty(n, dtype=np.int8)
    for a in range(n):
        k = order[a]
        sorted_t[a] = arrival[k]
        index = np.int64(pixel_index[k])
        code[a] = index % width + ((index // width) << 16)
        polarity[a] = 1 if k < n_leak else np.int8(shot_polarity[k - n_leak])
    return sorted_t, code, polarity
