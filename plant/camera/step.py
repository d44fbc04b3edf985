"""One call of the camera on the coaxial rig, in one dispatch: which kernel, then the read-out.

:func:`step` checks and cuts the trajectory (:mod:`plant.camera.trajectory`), advances the pixels
with the one-pass kernel (:mod:`plant.camera.kernel_one_pass`) or, where the horizon moves fast
between samples, the segment-by-segment one (:mod:`plant.camera.kernel_segments`), and sends the
events with the noise through the read-out bus (:mod:`plant.camera.readout`). Both kernels give the
same events, in the same order, so the switch changes nothing but the speed.
"""

import math

import numpy as np
from numba import njit

from plant.camera.kernel_one_pass import advance_call, to_one_pass, to_segment_by_segment
from plant.camera.kernel_segments import advance
from plant.camera.readout import finish
from plant.camera.trajectory import TRAJECTORY_OK, prepare_trajectory
from plant.events import EVENT_DTYPE

__all__ = ["step", "STEP_FLOATS", "BY_SEGMENT_ABOVE_RAD", "F_THETA", "F_LAST_ANGLE"]

#: The event record the kernels write (:data:`plant.events.EVENT_DTYPE`).
EVENT_RECORD = EVENT_DTYPE

#: Entries of the float array :func:`step` reads and updates: the sensor's settings (those of
#: :func:`advance_call`), then the camera's running values.
STEP_FLOATS = ("refractory_us", "drop", "ramp_width_px", "dark", "bright", "events_bound", "max_segment_rad",
               "bus_interval_us", "buffer_capacity", "theta_rad", "last_angle_deg", "bus_last_us", "motion_rad",
               "by_segment")
_F_MAX_SEGMENT, _F_BUS_INTERVAL, _F_CAPACITY, _F_THETA, _F_LAST_ANGLE, _F_BUS_LAST, _F_MOTION, _F_BY_SEGMENT = \
    range(6, 14)
#: :func:`step` runs :func:`advance` (segment by segment) instead of :func:`advance_call` while the
#: horizon sweeps more than this per trajectory segment (rad, a running mean over about 8 calls)
#: [chosen: :func:`advance_call` saves visiting a pixel once per segment but costs more per visit;
#: measured, it is the faster one for the closed loop's 1 ms calls of 21 samples (0.004-0.015° per
#: segment), the slower one for 1 ms samples at 300 °/s and more (0.3° per segment)], and back
#: below half of it (hysteresis: a switch converts the state of all pixels, about 1 ms).
BY_SEGMENT_ABOVE_RAD = math.radians(0.1)
_MOTION_WEIGHT = 0.125
#: Where :func:`step` keeps the unwrapped horizon angle (rad) and the caller's last angle (degrees).
F_THETA, F_LAST_ANGLE = _F_THETA, _F_LAST_ANGLE
#: Smallest event buffer :func:`step` starts a call with (events; grown when too small).
_MIN_CAPACITY = 1024


@njit(cache=True, error_model="numpy")
def step(t, angle_deg, state, safe, band_alpha, band_pixels, band_offsets, band_delta, pixel_ints, lists,
         counters, floats, noise_t, noise_pixel, noise_p, queue, buffer_t, buffer_pixel, buffer_p):
    """One call of :meth:`plant.camera.EventCamera.events_until` after its argument checks, in one dispatch.

    Checks the trajectory and cuts it into segments (:func:`prepare_trajectory`), advances the
    pixels (:func:`advance_call`, or :func:`advance` while the horizon sweeps more than
    :data:`BY_SEGMENT_ABOVE_RAD` per segment: the state is converted at each switch,
    :func:`to_segment_by_segment`, :func:`to_one_pass`; the events are the same either way), merges
    the noise and sends everything through the read-out bus (:func:`finish`). ``floats`` holds
    :data:`STEP_FLOATS` (the running values are updated); ``queue`` the events waiting on the bus,
    one row (output time, pixel code, polarity) each.

    Returns
    -------
    code, index : int
        :data:`TRAJECTORY_OK`, or the trajectory's problem and where (then nothing has changed).
    events : numpy.ndarray
        The call's events (:data:`plant.events.EVENT_DTYPE`).
    queue : float64 array, shape (n, 3)
        The events still waiting on the bus.
    buffer_t, buffer_pixel, buffer_p : arrays
        :func:`advance`'s event buffers (given, grown when too small, and kept by the caller:
        fresh memory for every call of a few MB would cost its page faults each time).
    """
    code, index, seg_t, seg_theta = prepare_trajectory(t, angle_deg, floats[_F_THETA], floats[_F_LAST_ANGLE],
                                                       floats[_F_MAX_SEGMENT])
    if code != TRAJECTORY_OK:
        return code, index, np.empty(0, dtype=EVENT_RECORD), queue, buffer_t, buffer_pixel, buffer_p
    capacity = int(floats[_F_CAPACITY])
    # Which kernel: by the horizon's sweep per call (a running mean), with hysteresis.
    low = seg_theta[0]
    high = seg_theta[0]
    for k in range(seg_theta.shape[0]):
        low = min(low, seg_theta[k])
        high = max(high, seg_theta[k])
    motion = (high - low) / (seg_theta.shape[0] - 1)
    if floats[_F_MOTION] == floats[_F_MOTION]:      # (NaN before the first call: no mean yet)
        motion = floats[_F_MOTION] + (motion - floats[_F_MOTION]) * _MOTION_WEIGHT
    floats[_F_MOTION] = motion
    ramp_width = floats[2]
    dark = floats[3]
    bright = floats[4]
    if floats[_F_BY_SEGMENT] == 0.0 and motion > BY_SEGMENT_ABOVE_RAD:
        to_segment_by_segment(state, lists, pixel_ints, counters, floats[_F_THETA], ramp_width, dark, bright)
        floats[_F_BY_SEGMENT] = 1.0
    elif floats[_F_BY_SEGMENT] != 0.0 and motion < 0.5 * BY_SEGMENT_ABOVE_RAD:
        to_one_pass(state, safe, lists, pixel_ints, counters, floats[_F_THETA], ramp_width, dark, bright)
        floats[_F_BY_SEGMENT] = 0.0
    if floats[_F_BY_SEGMENT] != 0.0:
        buffer_t, buffer_pixel, buffer_p, n_signal = advance(
            seg_t, seg_theta, state, band_alpha, band_pixels, band_offsets, band_delta, floats[0], floats[1] != 0.0,
            ramp_width, dark, bright, lists[0], counters, int(floats[5]), buffer_t, buffer_pixel, buffer_p,
            np.empty(seg_t.shape[0], dtype=np.int64))
        out_t = buffer_t
        out_pixel = buffer_pixel
        out_p = buffer_p
    else:
        _, _, _, out_t, out_pixel, out_p, n_signal = advance_call(
            seg_t, seg_theta, state, safe, band_alpha, band_pixels, band_offsets, band_delta, pixel_ints, lists,
            counters, floats, np.empty(capacity, dtype=np.float64), np.empty((capacity, 3), dtype=np.int64),
            np.empty(capacity, dtype=np.int8), np.empty(0, dtype=np.float64), np.empty(0, dtype=np.int64),
            np.empty(0, dtype=np.int8))
    # The next call's buffers: room for twice this call's events (they are grown when too small).
    floats[_F_CAPACITY] = max(_MIN_CAPACITY, 2 * n_signal)
    n_queue = queue.shape[0]
    queue_t = np.empty(n_queue, dtype=np.float64)
    queue_pixel = np.empty(n_queue, dtype=np.int64)
    queue_p = np.empty(n_queue, dtype=np.int8)
    for k in range(n_queue):
        queue_t[k] = queue[k, 0]
        queue_pixel[k] = int(queue[k, 1])
        queue_p[k] = int(queue[k, 2])
    t_start = t[0]
    t_end = t[t.shape[0] - 1]
    events = np.empty(n_queue + n_signal + noise_t.shape[0], dtype=EVENT_RECORD)
    n_out, new_t, new_pixel, new_p, floats[_F_BUS_LAST] = finish(
        out_t, out_pixel, out_p, n_signal, noise_t, noise_pixel, noise_p, t_start, queue_t, queue_pixel, queue_p,
        floats[_F_BUS_LAST], floats[_F_BUS_INTERVAL], t_end, events)
    new_queue = np.empty((new_t.shape[0], 3), dtype=np.float64)
    for k in range(new_t.shape[0]):
        new_queue[k, 0] = new_t[k]
        new_queue[k, 1] = new_pixel[k]
        new_queue[k, 2] = new_p[k]
    floats[_F_THETA] = seg_theta[seg_theta.shape[0] - 1]
    floats[_F_LAST_ANGLE] = angle_deg[angle_deg.shape[0] - 1]
    return TRAJECTORY_OK, 0, events[:n_out], new_queue, buffer_t, buffer_pixel, buffer_p

