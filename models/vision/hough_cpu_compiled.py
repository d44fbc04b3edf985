"""The CPU baseline (:mod:`models.vision.hough_cpu`) as one compiled kernel: the same outputs, faster.

:class:`models.vision.hough_cpu.CpuHoughEstimator` is the definition (vectorised NumPy, readable);
this module executes the same algorithm, update by update, in a Numba function that keeps the
whole state in flat arrays:

- the accumulator holds the same integer votes (integer sums, so the order does not matter); its
  arithmetic is in :mod:`models.vision.hough_cpu_votes`: each update's events counted per pixel
  into a list of its distinct pixels, their votes added four angles at a time at NumPy's float32
  bins, each angle's row slid (the leaving update's row subtracted, its maximum taken) while it
  is in the first-level cache;
- the peak, its plateau and the centroid are the same comparisons and the same sums (of
  half-integers, exact in any order);
- the Kalman filter's predict and update are written out element by element in the order of
  :mod:`models.vision.kalman`'s matrix products, with ``pow`` where Python's ``**`` calls it;
- the side correlation (Pearson's r between position along the line and polarity over the
  window's events near the line) takes the same events (the same float64 distance to the line,
  computed once per event and update without a branch) but sums in event order where NumPy sums
  pairwise and its BLAS dot product in its own order: the correlation can differ in its last
  bits, and it is only compared with a threshold and its sign taken. It is computed only where
  its value is used (the turning rate is sure), as NumPy's value is used only there.

So the outputs are NumPy's within floating-point rounding (``tests/test_hough_cpu_compiled.py``
compares every output of every update on simulated and real recordings). The engine is chosen
by :attr:`models.vision.hough_cpu.CpuHoughParameters.engine`; :func:`models.vision.hough_cpu.cpu_estimator`
and :func:`models.vision.hough_cpu.run_cpu_estimator` dispatch on it.

Buffers (the window's events and chunks, the update's distinct pixels, the turning-rate history)
have fixed capacities; a kernel call that would overflow one returns without changing anything,
and the caller grows it and calls again, so no capacity limits what the estimator accepts. One
update (:meth:`CompiledCpuHoughEstimator.update`) is the same kernel over a grid of one time, its
events copied into buffers the estimator keeps, its coordinates checked by the kernel.
"""

import math

import numpy as np

from numba import njit

from plant.angles import wrap_axial_float, wrap_full_float

from models.vision.hough_cpu_types import CpuHoughError, CpuHoughGeometry, CpuHoughParameters, CpuHoughTrace
from models.vision.hough_cpu_votes import ANGLES_PER_PASS, count_pixels, exact_inverse, peak, vote_and_slide
from models.vision.kalman import AngleRateKalman

__all__ = ["CompiledCpuHoughEstimator", "run_compiled_estimator"]

# --- integer state (int64 array) -----------------------------------------------------------------
(S_HAS_T_LAST, S_T_LAST, S_HAS_T_MEAS, S_T_MEAS, S_REJECTIONS, S_SIDE_KNOWN, S_SIDE_DISAGREE, S_FRESH,
 S_PEAK_VOTES, S_CHUNK_HEAD, S_CHUNK_COUNT, S_EVENT_END, S_HIST_HEAD, S_HIST_COUNT, S_INITIALISED) = range(15)
N_INT_STATE = 15
# --- float state (float64 array) -----------------------------------------------------------------
X_ANGLE, X_RATE, X_P00, X_P01, X_P10, X_P11, X_MEASURED = range(7)
N_FLOAT_STATE = 7
# --- integer parameters --------------------------------------------------------------------------
(P_WIDTH, P_HEIGHT, P_SHIFT, P_MIN_VOTES, P_HALFWIDTH, P_WINDOW_US, P_MAX_REJECT, P_BASELINE_US,
 P_FLIP_AFTER, P_STILL_US) = range(10)
# --- float parameters ----------------------------------------------------------------------------
(Q_CENTRE_X, Q_CENTRE_Y, Q_R_MAX, Q_R_STEP, Q_THETA_STEP, Q_PEAK_FRACTION, Q_BAND, Q_MEAS_VAR, Q_ACCEL,
 Q_RATE_VAR, Q_GATE, Q_SIDE_MIN_RATE, Q_SIDE_MIN_CORR, Q_INVERSE_STEP) = range(14)

#: Outcomes of a kernel call: done, a buffer to grow (events, chunks, history, pixels) before
#: calling again, or an event outside the sensor (nothing changed).
DONE, GROW_EVENTS, GROW_CHUNKS, GROW_HISTORY, GROW_PIXELS, OUTSIDE = 0, 1, 2, 3, 4, 5

#: First capacity of the per-update and window buffers (events, distinct pixels).
FIRST_CAPACITY = 4096

# The angle wrapping of plant.angles, compiled.
_wrap_full = njit(nogil=True)(wrap_full_float)
_wrap_axial = njit(nogil=True)(wrap_axial_float)


@njit(cache=True, nogil=True)
def _near_line(s, c, r_px, ev_dx, ev_dy, first, last, near, band):
    """``near`` = 1 for the window's events ``first:last`` within ``band`` of the line
    (``sin``, ``cos`` of its angle ``s``, ``c``; NumPy's float64 distance, the same bits), else 0.
    A loop without a branch, which the compiler vectorises."""
    dx, dy, m = ev_dx[first:last], ev_dy[first:last], near[first:last]  # indices from 0: no wrap-around
    for e in range(last - first):
        m[e] = abs(np.float64(dx[e]) * s + np.float64(dy[e]) * c - r_px) <= band


@njit(cache=True, nogil=True, fastmath={"reassoc", "nsz"})
def _pearson(s, c, ev_dx, ev_dy, ev_p, first, last, near):
    """Pearson's r of the position along the line (+d) and the polarity (±1) of the events
    ``first:last`` where ``near`` is 1 (0 with fewer than 3, or where either is constant over
    them, as NumPy's ``std == 0``).

    Sums of ``near × value`` (a term of an event far from the line is a zero, which changes no
    sum), in the order the compiler vectorises (``reassoc``): the sums' last bits are not
    NumPy's pairwise ones; the all-equal tests are exact (sums of non-negative terms)."""
    dx, dy, p, near = ev_dx[first:last], ev_dy[first:last], ev_p[first:last], near[first:last]
    n, sum_a, sum_q = 0.0, 0.0, 0.0
    for e in range(last - first):
        m = np.float64(near[e])
        n += m
        sum_a += m * (np.float64(dx[e]) * c - np.float64(dy[e]) * s)
        sum_q += m * (2.0 * p[e] - 1.0)
    if n < 3:
        return 0.0
    f = 0
    while near[f] == 0:
        f += 1
    a0, q0 = np.float64(dx[f]) * c - np.float64(dy[f]) * s, 2.0 * p[f] - 1.0
    mean_a, mean_q = sum_a / n, sum_q / n
    off_a, off_q, saa, sqq, saq = 0.0, 0.0, 0.0, 0.0, 0.0
    for e in range(last - first):
        m = np.float64(near[e])
        along = np.float64(dx[e]) * c - np.float64(dy[e]) * s
        q = 2.0 * p[e] - 1.0
        da, dq = along - mean_a, q - mean_q
        off_a += m * abs(along - a0)
        off_q += m * abs(q - q0)
        saa += m * (da * da)
        sqq += m * (dq * dq)
        saq += m * (da * dq)
    if off_a == 0.0 or off_q == 0.0:
        return 0.0
    inv = 1.0 / (n - 1)
    r = saq * inv / math.sqrt(saa * inv) / math.sqrt(sqq * inv)
    return min(max(r, -1.0), 1.0)


@njit(cache=True, nogil=True)
def _kalman_reset(x, angle, fp):
    x[X_ANGLE] = _wrap_full(angle)
    x[X_RATE] = 0.0
    x[X_P00], x[X_P01], x[X_P10], x[X_P11] = fp[Q_MEAS_VAR], 0.0, 0.0, fp[Q_RATE_VAR]


@njit(cache=True, nogil=True)
def _kalman_predict(x, dt, fp):
    """models.vision.kalman.AngleRateKalman.predict, its matrix products element by element."""
    if dt == 0.0:
        return
    q = fp[Q_ACCEL]
    x[X_ANGLE] = _wrap_full(1.0 * x[X_ANGLE] + dt * x[X_RATE])
    p00, p01, p10, p11 = x[X_P00], x[X_P01], x[X_P10], x[X_P11]
    a00, a01 = 1.0 * p00 + dt * p10, 1.0 * p01 + dt * p11  # F @ P
    a10, a11 = 0.0 * p00 + 1.0 * p10, 0.0 * p01 + 1.0 * p11
    q01 = q * (math.pow(dt, 2.0) / 2.0)
    x[X_P00] = (a00 * 1.0 + a01 * dt) + q * (math.pow(dt, 3.0) / 3.0)  # (F P) @ F.T + Q
    x[X_P01] = (a00 * 0.0 + a01 * 1.0) + q01
    x[X_P10] = (a10 * 1.0 + a11 * dt) + q01
    x[X_P11] = (a10 * 0.0 + a11 * 1.0) + q * dt


@njit(cache=True, nogil=True)
def _kalman_update(x, measured, fp):
    residual = _wrap_axial(measured - x[X_ANGLE])
    p00, p01, p10, p11 = x[X_P00], x[X_P01], x[X_P10], x[X_P11]
    s = p00 + fp[Q_MEAS_VAR]
    g0, g1 = p00 / s, p10 / s
    x[X_ANGLE] = _wrap_full(x[X_ANGLE] + g0 * residual)
    x[X_RATE] = x[X_RATE] + g1 * residual
    x[X_P00], x[X_P01] = p00 - g0 * p00, p01 - g0 * p01
    x[X_P10], x[X_P11] = p10 - g1 * p00, p11 - g1 * p01


@njit(cache=True, nogil=True)
def _turning_rate(t_now, s, x, hist_t, hist_a, ip):
    """Axial change of the filtered angle over the history's baseline (deg/s; 0 if too short)."""
    cap = hist_t.shape[0]
    end = (s[S_HIST_HEAD] + s[S_HIST_COUNT]) % cap
    hist_t[end], hist_a[end] = t_now, x[X_ANGLE]
    s[S_HIST_COUNT] += 1
    baseline = ip[P_BASELINE_US]
    while s[S_HIST_COUNT] > 1 and hist_t[(s[S_HIST_HEAD] + 1) % cap] <= t_now - baseline:
        s[S_HIST_HEAD] = (s[S_HIST_HEAD] + 1) % cap
        s[S_HIST_COUNT] -= 1
    t_then, a_then = hist_t[s[S_HIST_HEAD]], hist_a[s[S_HIST_HEAD]]
    if t_now - t_then < baseline // 2:
        return 0.0
    return _wrap_axial(x[X_ANGLE] - a_then) / ((t_now - t_then) * 1e-6)


@njit(cache=True, nogil=True)
def _fuse(angle, r_peak, t_now, s, x, ev_dx, ev_dy, ev_p, first, near, hist_t, hist_a, ip, fp):
    """models.vision.hough_cpu.CpuHoughEstimator._fuse (its correlation computed where it is used)."""
    if s[S_INITIALISED] == 0:
        _kalman_reset(x, angle, fp)
        s[S_INITIALISED] = 1
        s[S_REJECTIONS], s[S_HAS_T_MEAS], s[S_T_MEAS], s[S_FRESH] = 0, 1, t_now, 1
        return
    innovation = _wrap_axial(angle - x[X_ANGLE])
    gate = max(fp[Q_GATE], 3.0 * math.sqrt(x[X_P00] + fp[Q_MEAS_VAR]))
    if abs(innovation) > gate:
        s[S_REJECTIONS] += 1
        if s[S_REJECTIONS] < ip[P_MAX_REJECT]:
            return
        nearest = angle if abs(_wrap_full(angle - x[X_ANGLE])) <= 90 else angle + 180.0
        _kalman_reset(x, nearest, fp)
        s[S_SIDE_KNOWN] = 0
        s[S_HIST_COUNT] = 0
    else:
        _kalman_update(x, angle, fp)
    s[S_REJECTIONS], s[S_HAS_T_MEAS], s[S_T_MEAS], s[S_FRESH] = 0, 1, t_now, 1
    turning = _turning_rate(t_now, s, x, hist_t, hist_a, ip)
    if not (abs(turning) >= fp[Q_SIDE_MIN_RATE] and turning * x[X_RATE] > 0):
        return  # not sure of the turning: the correlation is not used
    a = angle * (math.pi / 180.0)
    sin_a, cos_a = math.sin(a), math.cos(a)
    _near_line(sin_a, cos_a, r_peak, ev_dx, ev_dy, first, s[S_EVENT_END], near, fp[Q_BAND])
    correlation = _pearson(sin_a, cos_a, ev_dx, ev_dy, ev_p, first, s[S_EVENT_END], near)
    if abs(correlation) >= fp[Q_SIDE_MIN_CORR]:
        implied = angle if correlation * turning > 0 else angle + 180.0
        agrees = abs(_wrap_full(implied - x[X_ANGLE])) < 90.0
        if s[S_SIDE_KNOWN] == 0:
            if not agrees:
                x[X_ANGLE] = _wrap_full(x[X_ANGLE] + 180.0)
            s[S_SIDE_KNOWN] = 1
            s[S_SIDE_DISAGREE] = 0
        elif agrees:
            s[S_SIDE_DISAGREE] = 0
        else:
            s[S_SIDE_DISAGREE] += 1
            if s[S_SIDE_DISAGREE] >= ip[P_FLIP_AFTER]:
                x[X_ANGLE] = _wrap_full(x[X_ANGLE] + 180.0)
                s[S_SIDE_DISAGREE] = 0


@njit(cache=True, nogil=True)
def _room(n_new, t_now, s, chunk_t, chunk_start, ev_dx, hist_t, pixel_dx, ip):
    """Whether the buffers take one more update of ``n_new`` events (DONE) or which to grow."""
    cap = chunk_t.shape[0]
    head, count = s[S_CHUNK_HEAD], s[S_CHUNK_COUNT]
    leaving = 0
    while leaving < count and chunk_t[(head + leaving) % cap] <= t_now - ip[P_WINDOW_US]:
        leaving += 1
    if count + 1 > cap:  # the new chunk's slot must be free before the leaving ones are cleared
        return GROW_CHUNKS
    first = chunk_start[(head + leaving) % cap] if leaving < count else s[S_EVENT_END]
    if s[S_EVENT_END] - first + n_new > ev_dx.shape[0]:
        return GROW_EVENTS
    if s[S_HIST_COUNT] + 1 > hist_t.shape[0]:
        return GROW_HISTORY
    if min(n_new, ip[P_WIDTH] * ip[P_HEIGHT] + 1) > pixel_dx.shape[0]:  # a pixel per event, plus one
        return GROW_PIXELS
    return DONE


@njit(cache=True, nogil=True)
def _outside(xs, ys, lo, hi, ip):
    """Whether an event of ``lo:hi`` lies outside the sensor."""
    width, height = ip[P_WIDTH], ip[P_HEIGHT]
    x, y = xs[lo:hi], ys[lo:hi]
    bad = False
    for e in range(hi - lo):
        bad |= (x[e] < 0) | (x[e] >= width) | (y[e] < 0) | (y[e] >= height)
    return bad


@njit(cache=True, nogil=True)
def _update(xs, ys, ps, lo, hi, t_now, s, x, acc, profile, hist, leaving, sin32, cos32, delta, touched, pixel_dx,
            pixel_dy, pixel_count, pixel_bin, chunk_t, chunk_start, ev_dx, ev_dy, ev_p, near, hist_t, hist_a, ip,
            fp):
    """One update with the events ``lo:hi`` (models.vision.hough_cpu.CpuHoughEstimator.update);
    the buffers must have room (_room)."""
    ccap = chunk_t.shape[0]
    n_new = hi - lo
    cx, cy = fp[Q_CENTRE_X], fp[Q_CENTRE_Y]
    n_pixels, n_single = count_pixels(xs, ys, lo, hi, ip[P_SHIFT], cx, cy, delta, touched, pixel_dx, pixel_dy,
                                      pixel_count)
    # the chunks that leave the window (older than the window at t_now; never the new one)
    n_leaving, leaving_events = 0, 0
    while s[S_CHUNK_COUNT] > 0 and chunk_t[s[S_CHUNK_HEAD]] <= t_now - ip[P_WINDOW_US]:
        head = s[S_CHUNK_HEAD]
        leaving[n_leaving] = head
        n_leaving += 1
        leaving_events += (chunk_start[(head + 1) % ccap] if s[S_CHUNK_COUNT] > 1 else s[S_EVENT_END]) - chunk_start[head]
        s[S_CHUNK_HEAD] = (head + 1) % ccap
        s[S_CHUNK_COUNT] -= 1
    tail = (s[S_CHUNK_HEAD] + s[S_CHUNK_COUNT]) % ccap  # a free slot: its histogram is all zero
    if n_new or leaving_events:  # otherwise the accumulator, its histograms and the profile stay as they are
        vote_and_slide(n_pixels, n_single, pixel_dx, pixel_dy, pixel_count, pixel_bin, acc, hist, tail, leaving,
                       n_leaving, profile, sin32, cos32, np.float32(fp[Q_R_MAX]), np.float32(fp[Q_R_STEP]),
                       np.float32(fp[Q_INVERSE_STEP]))
    # the new chunk's events into the window's buffer (compacted to its start when needed), as
    # NumPy's float32 offsets from the centre and polarities
    if s[S_EVENT_END] + n_new > ev_dx.shape[0]:
        first = chunk_start[s[S_CHUNK_HEAD]] if s[S_CHUNK_COUNT] else s[S_EVENT_END]
        live = s[S_EVENT_END] - first
        for e in range(live):
            ev_dx[e], ev_dy[e], ev_p[e] = ev_dx[first + e], ev_dy[first + e], ev_p[first + e]
        for c in range(s[S_CHUNK_COUNT]):
            chunk_start[(s[S_CHUNK_HEAD] + c) % ccap] -= first
        s[S_EVENT_END] = live
    end = s[S_EVENT_END]
    cx32, cy32 = np.float32(cx), np.float32(cy)
    x_new, y_new, p_new = xs[lo:hi], ys[lo:hi], ps[lo:hi]
    to_dx, to_dy, to_p = ev_dx[end:end + n_new], ev_dy[end:end + n_new], ev_p[end:end + n_new]
    for e in range(n_new):
        to_dx[e] = np.float32(x_new[e]) - cx32
        to_dy[e] = np.float32(y_new[e]) - cy32
        to_p[e] = p_new[e]
    chunk_t[tail], chunk_start[tail] = t_now, end
    s[S_CHUNK_COUNT] += 1
    s[S_EVENT_END] = end + n_new
    # peak, filter
    found, angle, r_peak, votes = peak(acc, profile, ip[P_MIN_VOTES], ip[P_HALFWIDTH], fp[Q_PEAK_FRACTION],
                                       fp[Q_THETA_STEP], fp[Q_R_MAX], fp[Q_R_STEP])
    s[S_PEAK_VOTES] = votes
    s[S_FRESH] = 0
    x[X_MEASURED] = _wrap_axial(angle) if found else np.nan
    if s[S_INITIALISED]:
        _kalman_predict(x, (t_now - s[S_T_LAST]) * 1e-6, fp)
    s[S_HAS_T_LAST], s[S_T_LAST] = 1, t_now
    if found:
        _fuse(angle, r_peak, t_now, s, x, ev_dx, ev_dy, ev_p, chunk_start[s[S_CHUNK_HEAD]], near, hist_t, hist_a,
              ip, fp)
    elif (s[S_INITIALISED] and s[S_HAS_T_MEAS] and t_now - s[S_T_MEAS] >= ip[P_STILL_US]
          and x[X_RATE] != 0.0):
        x[X_RATE] = 0.0
        x[X_P01] = 0.0
        x[X_P10] = 0.0
        x[X_P11] = math.pow(fp[Q_SIDE_MIN_RATE], 2.0)


@njit(cache=True, nogil=True)
def _run(k0, xs, ys, ps, bounds, grid, angle_out, rate_out, fresh_out, measured_out, s, x, acc, profile, hist,
         leaving, sin32, cos32, delta, touched, pixel_dx, pixel_dy, pixel_count, pixel_bin, chunk_t, chunk_start, ev_dx,
         ev_dy, ev_p, near, hist_t, hist_a, ip, fp):
    """Updates k0, k0 + 1, ... of a recording; returns (next update, DONE, the buffer to grow, or
    OUTSIDE where an event of the updates from k0 on lies outside the sensor: nothing changed)."""
    n = grid.shape[0]
    if k0 < n and _outside(xs, ys, bounds[k0], bounds[n], ip):
        return k0, OUTSIDE
    for k in range(k0, n):
        lo, hi = bounds[k], bounds[k + 1]
        status = _room(hi - lo, grid[k], s, chunk_t, chunk_start, ev_dx, hist_t, pixel_dx, ip)
        if status != DONE:
            return k, status
        _update(xs, ys, ps, lo, hi, grid[k], s, x, acc, profile, hist, leaving, sin32, cos32, delta, touched, pixel_dx,
                pixel_dy, pixel_count, pixel_bin, chunk_t, chunk_start, ev_dx, ev_dy, ev_p, near, hist_t, hist_a,
                ip, fp)
        if s[S_INITIALISED]:
            angle_out[k], rate_out[k] = x[X_ANGLE], x[X_RATE]
        fresh_out[k] = s[S_FRESH] != 0
        measured_out[k] = x[X_MEASURED]
    return n, DONE


class CompiledCpuHoughEstimator:
    """:class:`models.vision.hough_cpu.CpuHoughEstimator` executed by the compiled kernel.

    The same constructor, :meth:`update`, :meth:`reset` and attributes (``params``, ``width``,
    ``height``, ``theta_deg``, ``fresh``, ``measured_axial_deg``, ``peak_votes``).
    """

    def __init__(self, width=240, height=180, params=None):
        self.params = params if params is not None else CpuHoughParameters()
        self.geometry = geometry = CpuHoughGeometry.of(width, height, self.params)  # and the checks of the sizes
        self.width, self.height = geometry.width, geometry.height
        self.theta_deg, self.n_r, self.r_max_px = geometry.theta_deg, geometry.n_r, geometry.r_max_px
        p = self.params
        kalman = AngleRateKalman(p.measurement_noise_deg, p.acceleration_noise_deg2_s3, p.initial_rate_std_deg_s)
        shift = max(int(self.width - 1).bit_length(), 0)  # rows of 2^shift >= width pixels in the counts
        self._ip = np.array([self.width, self.height, shift, p.min_peak_votes, geometry.halfwidth_bins, p.window_us,
                             p.max_consecutive_rejections, p.side_rate_baseline_us, p.side_flip_after,
                             p.still_after_us], dtype=np.int64)
        self._fp = np.array([geometry.centre_x, geometry.centre_y, self.r_max_px, p.r_step_px,
                             p.theta_step_deg, p.peak_fraction, p.inlier_band_px, kalman.measurement_variance,
                             kalman.acceleration_noise, kalman.initial_rate_variance, p.gate_deg,
                             p.side_min_rate_deg_s, p.side_min_correlation,
                             exact_inverse(p.r_step_px)], dtype=np.float64)
        self._sin32, self._cos32 = geometry.sin32, geometry.cos32
        self._delta = np.zeros(self.height << shift, dtype=np.int32)
        self._profile = np.zeros(len(self.theta_deg), dtype=np.int32)
        # one update's grid, bounds, outputs and events (update() reuses them)
        self._grid1, self._bounds1 = np.zeros(1, dtype=np.int64), np.zeros(2, dtype=np.int64)
        self._out1 = (np.zeros(1), np.zeros(1), np.zeros(1, dtype=bool), np.zeros(1))
        self._in_x, self._in_y = np.zeros(FIRST_CAPACITY, dtype=np.int32), np.zeros(FIRST_CAPACITY, dtype=np.int32)
        self._in_p = np.zeros(FIRST_CAPACITY, dtype=np.int8)
        self.reset()

    def reset(self):
        """Forget every event and the filter's state."""
        self._s = np.zeros(N_INT_STATE, dtype=np.int64)
        self._x = np.full(N_FLOAT_STATE, np.nan)
        self._acc = np.zeros((len(self.theta_deg), self.n_r), dtype=np.int32)
        self._pixels = _pixel_buffers(FIRST_CAPACITY)
        chunks = -(-self.params.window_us // self.params.update_period_us) + 1  # the window and the new one
        self._chunk_t = np.zeros(chunks, dtype=np.int64)
        self._chunk_start = np.zeros(chunks, dtype=np.int64)
        self._hist = np.zeros((chunks,) + self._acc.shape, dtype=np.int32)
        self._leaving = np.zeros(chunks, dtype=np.int64)
        self._events = _event_buffers(FIRST_CAPACITY)
        history = self.params.side_rate_baseline_us // self.params.update_period_us + 8
        self._hist_t = np.zeros(history, dtype=np.int64)
        self._hist_a = np.zeros(history, dtype=np.float64)

    # -- buffers ------------------------------------------------------------------------------
    def _grow(self, status, n_new):
        s = self._s
        if status == GROW_CHUNKS:
            cap, head, count = len(self._chunk_t), s[S_CHUNK_HEAD], s[S_CHUNK_COUNT]
            order = (head + np.arange(count)) % cap
            for name in ("_chunk_t", "_chunk_start", "_hist"):
                old = getattr(self, name)
                new = np.zeros((2 * cap,) + old.shape[1:], dtype=old.dtype)
                new[:count] = old[order]
                setattr(self, name, new)
            self._leaving = np.zeros(2 * cap, dtype=np.int64)
            s[S_CHUNK_HEAD] = 0
        elif status == GROW_EVENTS:
            size = 2 * len(self._events[0]) + n_new
            self._events = tuple(np.concatenate([old, np.zeros(size - len(old), dtype=old.dtype)])
                                 for old in self._events)
        elif status == GROW_HISTORY:
            cap, head, count = len(self._hist_t), s[S_HIST_HEAD], s[S_HIST_COUNT]
            order = (head + np.arange(count)) % cap
            for name in ("_hist_t", "_hist_a"):
                old = getattr(self, name)
                new = np.zeros(2 * cap, dtype=old.dtype)
                new[:count] = old[order]
                setattr(self, name, new)
            s[S_HIST_HEAD] = 0
        elif status == GROW_PIXELS:  # the lists hold one update's pixels only: nothing to keep
            self._pixels = _pixel_buffers(min(max(2 * len(self._pixels[0]), n_new), self.width * self.height + 1))

    def _outside_error(self, xs, ys):
        return CpuHoughError(
            f"CpuHoughEstimator.update: event coordinates must lie in [0, {self.width}) × [0, {self.height}) "
            f"(got x in [{xs.min()}, {xs.max()}], y in [{ys.min()}, {ys.max()}])")

    def _kernel(self, xs, ys, ps, bounds, grid, outputs):
        """All updates of ``grid`` (buffers grown as the kernel asks); raises where an event lies
        outside the sensor, before any update."""
        k = 0
        while k < len(grid):
            k, status = _run(k, xs, ys, ps, bounds, grid, *outputs, self._s, self._x, self._acc, self._profile,
                             self._hist, self._leaving, self._sin32, self._cos32, self._delta, *self._pixels,
                             self._chunk_t, self._chunk_start, *self._events, self._hist_t, self._hist_a,
                             self._ip, self._fp)
            if status == OUTSIDE:
                raise self._outside_error(xs[bounds[0]:bounds[-1]], ys[bounds[0]:bounds[-1]])
            if status != DONE:
                self._grow(status, int(bounds[k + 1] - bounds[k]))

    def _check_time(self, t_first):
        if self._s[S_HAS_T_LAST] and t_first < self._s[S_T_LAST]:
            raise CpuHoughError(f"CpuHoughEstimator.update: t_now_us must not go back in time "
                                f"(got {t_first} µs after {self._s[S_T_LAST]} µs)")

    def run(self, events, grid, bounds):
        """Updates at the times ``grid`` with the events ``bounds[k]:bounds[k + 1]`` (a recording).

        Returns
        -------
        CpuHoughTrace
        """
        xs = np.ascontiguousarray(events["x"], dtype=np.int32)
        ys = np.ascontiguousarray(events["y"], dtype=np.int32)
        ps = np.ascontiguousarray(events["p"], dtype=np.int8)
        grid = np.ascontiguousarray(grid, dtype=np.int64)
        bounds = np.ascontiguousarray(bounds, dtype=np.int64)
        if len(grid):
            self._check_time(grid[0])
        if np.any(np.diff(grid) < 0):
            raise CpuHoughError("CpuHoughEstimator.update: t_now_us must not go back in time (update grid)")
        n = len(grid)
        outputs = (np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool), np.full(n, np.nan))
        self._kernel(xs, ys, ps, bounds, grid, outputs)
        return CpuHoughTrace(grid, *outputs)

    def update(self, events, t_now_us):
        """One period's events; returns ``(angle_deg, rate_deg_s)`` at ``t_now_us`` (Nones before
        the first measurement), as :meth:`models.vision.hough_cpu.CpuHoughEstimator.update`."""
        t_now_us = int(t_now_us)
        self._check_time(t_now_us)
        n = len(events)
        if n > len(self._in_x):
            size = max(n, 2 * len(self._in_x))
            self._in_x, self._in_y = np.zeros(size, dtype=np.int32), np.zeros(size, dtype=np.int32)
            self._in_p = np.zeros(size, dtype=np.int8)
        self._in_x[:n], self._in_y[:n], self._in_p[:n] = events["x"], events["y"], events["p"]
        self._grid1[0], self._bounds1[1] = t_now_us, n
        self._kernel(self._in_x, self._in_y, self._in_p, self._bounds1, self._grid1, self._out1)
        if not self._s[S_INITIALISED]:
            return None, None
        return float(self._x[X_ANGLE]), float(self._x[X_RATE])

    @property
    def fresh(self):
        """Whether the last update fused a new Hough measurement."""
        return bool(self._s[S_FRESH])

    @property
    def measured_axial_deg(self):
        """The last Hough measurement (deg, axial; NaN if the last update had none)."""
        return float(self._x[X_MEASURED])

    @property
    def peak_votes(self):
        """Votes in the best bin at the last update."""
        return int(self._s[S_PEAK_VOTES])

    @property
    def angle_deg(self):
        """The filter's angle (deg; NaN before the first measurement)."""
        return float(self._x[X_ANGLE])

    @property
    def rate_deg_s(self):
        """The filter's rate (deg/s; NaN before the first measurement)."""
        return float(self._x[X_RATE])


def _pixel_buffers(capacity):
    """One update's distinct pixels: (touched, pixel_dx, pixel_dy, pixel_count, pixel_bin) for
    ``capacity`` pixels."""
    return (np.zeros(capacity, dtype=np.int64), np.zeros(capacity, dtype=np.float32),
            np.zeros(capacity, dtype=np.float32), np.zeros(capacity, dtype=np.int32),
            np.zeros((ANGLES_PER_PASS, capacity), dtype=np.int32))


def _event_buffers(capacity):
    """The window's events: (dx, dy (float32), polarity, near the line (0 or 1))."""
    return (np.zeros(capacity, dtype=np.float32), np.zeros(capacity, dtype=np.float32),
            np.zeros(capacity, dtype=np.int8), np.zeros(capacity, dtype=np.uint8))


def run_compiled_estimator(events, grid, bounds, width, height, params):
    """The trace of :func:`models.vision.hough_cpu.run_cpu_estimator` on the compiled kernel."""
    return CompiledCpuHoughEstimator(width, height, params).run(events, grid, bounds)
