"""The CPU baseline (:mod:`models.vision.hough_cpu`) as one compiled kernel: the same outputs, faster.

:class:`models.vision.hough_cpu.CpuHoughEstimator` is the definition (vectorised NumPy, readable);
this module executes the same algorithm, update by update, in a Numba function that keeps the
whole state in flat arrays:

- the accumulator holds the same integer votes (integer sums, so the order does not matter):
  each update's events are counted per pixel; then, angle by angle, every pixel's bin at that
  angle is computed with the same float32 operations as NumPy's table
  (``rint((dx·sin θ + dy·cos θ + r_max) / r_step)``, vectorised over the pixels, with a
  multiplication by ``1 / r_step`` where ``r_step`` is a power of two, which is the same
  quotient bit for bit; no table: computing the bins costs less than reading a table from
  memory), the pixels' counts are added into the update's histogram row, and the row is slid
  at once (the leaving update's row subtracted, the row's maximum taken) while it is in the
  first-level cache (the histograms of the window's updates are kept, as NumPy keeps its vote
  arrays); the additions into the rows are most of the time (about 2 ns per pixel and angle);
- the peak, its plateau and the centroid are the same comparisons and the same sums (of
  half-integers, exact in any order);
- the Kalman filter's predict and update are written out element by element in the order of
  :mod:`models.vision.kalman`'s matrix products, with ``pow`` where Python's ``**`` calls it;
- the side correlation (Pearson's r between position along the line and polarity over the
  window's events near the line, which one pass finds and keeps) sums in event order where NumPy sums pairwise and its BLAS
  dot product in its own order: the correlation can differ in its last bits, and it is only
  compared with a threshold and its sign taken.

So the outputs are NumPy's within floating-point rounding (``tests/test_hough_cpu_compiled.py``
compares every output of every update on simulated and real recordings). The engine is chosen
by :attr:`models.vision.hough_cpu.CpuHoughParameters.engine`; :func:`models.vision.hough_cpu.cpu_estimator`
and :func:`models.vision.hough_cpu.run_cpu_estimator` dispatch on it.

Buffers (the window's events and chunks, the turning-rate history) have fixed capacities; a
kernel call that would overflow one returns without changing anything, and the caller grows it
and calls again, so no capacity limits what the estimator accepts.
"""

import math

import numpy as np

from numba import njit

from plant.angles import wrap_axial_float, wrap_full_float

from models.vision.hough_cpu_types import CpuHoughError, CpuHoughGeometry, CpuHoughParameters, CpuHoughTrace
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
(P_WIDTH, P_N_THETA, P_N_R, P_MIN_VOTES, P_HALFWIDTH, P_WINDOW_US, P_MAX_REJECT, P_BASELINE_US,
 P_FLIP_AFTER, P_STILL_US) = range(10)
# --- float parameters ----------------------------------------------------------------------------
(Q_CENTRE_X, Q_CENTRE_Y, Q_R_MAX, Q_R_STEP, Q_THETA_STEP, Q_PEAK_FRACTION, Q_BAND, Q_MEAS_VAR, Q_ACCEL,
 Q_RATE_VAR, Q_GATE, Q_SIDE_MIN_RATE, Q_SIDE_MIN_CORR, Q_INVERSE_STEP) = range(14)

#: Outcomes of a kernel call: done, or a buffer to grow (events, chunks, history) before calling again.
DONE, GROW_EVENTS, GROW_CHUNKS, GROW_HISTORY = 0, 1, 2, 3


# The angle wrapping of plant.angles, compiled.
_wrap_full = njit(nogil=True)(wrap_full_float)
_wrap_axial = njit(nogil=True)(wrap_axial_float)


#: 2^23: a float32 ``v`` in [0, 2^22) plus it lies in [2^23, 2^24), where float32 numbers are the
#: integers, so the addition rounds ``v`` to an integer, half to even (IEEE's default rounding),
#: and subtracting it again is exact: ``(v + 2^23) − 2^23 == rint(v)``, in a form the compiler
#: vectorises (``tests/test_hough_cpu_compiled.py`` compares every pixel's bin at every angle with NumPy's).
_ROUNDING_OFFSET = np.float32(2.0 ** 23)


def _exact_inverse(r_step_px):
    """``1 / r_step_px`` where multiplying a float32 by it equals dividing by ``r_step_px`` bit
    for bit (a power of two whose inverse is a normal float32: both are exact scalings), else 0."""
    mantissa, exponent = math.frexp(float(r_step_px))
    return 1.0 / r_step_px if mantissa == 0.5 and -126 < 1 - exponent < 127 else 0.0


@njit(cache=True, nogil=True)
def _angle_bins(n_pixels, pixel_dx, pixel_dy, sin_k, cos_k, r_max, r_step, inverse_step, out):
    """The distance bins of pixels' votes at one angle: NumPy's float32 operations
    ``rint((dx·sin θ + dy·cos θ + r_max) / r_step)`` (``r_max`` exceeds every ``|r|``, so the
    quotient lies in [0, 2^22)), for the first ``n_pixels`` pixels, in a loop the compiler
    vectorises over the pixels. Where ``inverse_step`` is not 0 it is ``1 / r_step`` and
    ``r_step`` a power of two: multiplying by it then gives the quotient bit for bit (both are
    exact scalings by a power of two) without a division."""
    magic = _ROUNDING_OFFSET
    if inverse_step != 0:
        for t in range(n_pixels):
            v = (pixel_dx[t] * sin_k + pixel_dy[t] * cos_k + r_max) * inverse_step
            out[t] = np.int32((v + magic) - magic)
    else:
        for t in range(n_pixels):
            v = (pixel_dx[t] * sin_k + pixel_dy[t] * cos_k + r_max) / r_step
            out[t] = np.int32((v + magic) - magic)


@njit(cache=True, nogil=True)
def _vote_and_slide(n_pixels, pixel_dx, pixel_dy, pixel_count, pixel_bin, acc, hist, new_slot, leaving, n_leaving,
                    profile, sin32, cos32, ip, fp):
    """The new chunk's votes into its histogram (each pixel ``count`` votes per angle, at
    NumPy's float32 bins :func:`_angle_bins`), ``acc += new − leaving`` (the leaving chunks'
    histograms are cleared: free slots stay zero) and ``profile`` = each angle's row maximum,
    angle by angle: a row's votes, its sliding and its maximum while it is in the first-level
    cache (the bins' arithmetic and the row's passes are loops the compiler vectorises)."""
    n_theta, n_r = ip[P_N_THETA], ip[P_N_R]
    r_max, r_step = np.float32(fp[Q_R_MAX]), np.float32(fp[Q_R_STEP])
    inverse_step = np.float32(fp[Q_INVERSE_STEP])
    new = hist[new_slot]
    for c in range(1, n_leaving):  # more than one chunk leaves only after an irregular update
        old = hist[leaving[c]]
        for i in range(n_theta * n_r):
            acc[i] -= old[i]
        old[:] = 0
    for k in range(n_theta):
        a, b = acc[k * n_r:(k + 1) * n_r], new[k * n_r:(k + 1) * n_r]
        _angle_bins(n_pixels, pixel_dx, pixel_dy, sin32[k], cos32[k], r_max, r_step, inverse_step, pixel_bin)
        for t in range(n_pixels):
            b[pixel_bin[t]] += pixel_count[t]
        m = np.int32(-2147483647)
        if n_leaving:
            c = hist[leaving[0]][k * n_r:(k + 1) * n_r]
            for i in range(n_r):
                v = a[i] + b[i] - c[i]
                a[i] = v
                m = max(m, v)
            for i in range(n_r):
                c[i] = 0
        else:
            for i in range(n_r):
                v = a[i] + b[i]
                a[i] = v
                m = max(m, v)
        profile[k] = m


@njit(cache=True, nogil=True)
def _peak(acc, profile, ip, fp):
    """(found, angle (deg, axial unwrapped near its bin), r (px), votes) of the accumulator and
    its row maxima ``profile``."""
    n_theta, n_r = ip[P_N_THETA], ip[P_N_R]
    best_k, peak = 0, profile[0]
    for k in range(1, n_theta):
        if profile[k] > peak:
            peak, best_k = profile[k], k
    if peak < ip[P_MIN_VOTES]:
        return False, 0.0, 0.0, peak
    floor = fp[Q_PEAK_FRACTION] * peak
    weighted, total = 0.0, 0.0
    total = profile[best_k] - floor  # offset 0
    for direction in (-1, 1):
        for step in range(1, ip[P_HALFWIDTH] + 1):
            value = profile[((best_k + direction * step) % n_theta + n_theta) % n_theta]
            if value < floor:
                break
            w = value - floor
            weighted += w * (direction * step)
            total += w
    centroid = weighted / total  # sums of half-integers: exact in any order
    angle = (-90.0 + fp[Q_THETA_STEP] * best_k) + centroid * fp[Q_THETA_STEP]
    best_r, m = 0, acc[best_k * n_r]
    for r in range(1, n_r):
        if acc[best_k * n_r + r] > m:
            m, best_r = acc[best_k * n_r + r], r
    return True, angle, -fp[Q_R_MAX] + best_r * fp[Q_R_STEP], peak


@njit(cache=True, nogil=True)
def _side_correlation(angle, r_px, ev_x, ev_y, ev_p, first, last, near_along, near_q, fp):
    """Pearson's r of position along the line (+d) and polarity, for the window's events near it.

    One pass over the window finds the events near the line and keeps their position and
    polarity (``near_along``, ``near_q``: room for every event of the window); the sums of the
    second pass run over those alone, in the same (event) order."""
    a = angle * (math.pi / 180.0)
    s, c = math.sin(a), math.cos(a)
    cx, cy, band = np.float32(fp[Q_CENTRE_X]), np.float32(fp[Q_CENTRE_Y]), fp[Q_BAND]
    n = 0
    sum_a, sum_q = 0.0, 0.0
    for e in range(first, last):
        dx = np.float64(np.float32(ev_x[e]) - cx)
        dy = np.float64(np.float32(ev_y[e]) - cy)
        if abs(dx * s + dy * c - r_px) <= band:
            along = dx * c - dy * s
            q = 2.0 * ev_p[e] - 1.0
            near_along[n], near_q[n] = along, q
            sum_a += along
            sum_q += q
            n += 1
    if n < 3:
        return 0.0
    same_a, same_q = True, True
    for i in range(1, n):
        same_a = same_a and near_along[i] == near_along[0]
        same_q = same_q and near_q[i] == near_q[0]
    if same_a or same_q:
        return 0.0
    mean_a, mean_q = sum_a / n, sum_q / n
    saa, sqq, saq = 0.0, 0.0, 0.0
    for i in range(n):
        da = near_along[i] - mean_a
        dq = near_q[i] - mean_q
        saa += da * da
        sqq += dq * dq
        saq += da * dq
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
def _fuse(angle, r_peak, t_now, s, x, ev_x, ev_y, ev_p, first, near_along, near_q, hist_t, hist_a, ip, fp):
    """models.vision.hough_cpu.CpuHoughEstimator._fuse."""
    correlation = _side_correlation(angle, r_peak, ev_x, ev_y, ev_p, first, s[S_EVENT_END], near_along, near_q, fp)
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
    sure = abs(turning) >= fp[Q_SIDE_MIN_RATE] and turning * x[X_RATE] > 0
    if sure and abs(correlation) >= fp[Q_SIDE_MIN_CORR]:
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
def _room(n_new, t_now, s, chunk_t, chunk_start, ev_x, hist_t, ip):
    """Whether the buffers take one more update of ``n_new`` events (DONE) or which to grow."""
    cap = chunk_t.shape[0]
    head, count = s[S_CHUNK_HEAD], s[S_CHUNK_COUNT]
    leaving = 0
    while leaving < count and chunk_t[(head + leaving) % cap] <= t_now - ip[P_WINDOW_US]:
        leaving += 1
    if count + 1 > cap:  # the new chunk's slot must be free before the leaving ones are cleared
        return GROW_CHUNKS
    first = chunk_start[(head + leaving) % cap] if leaving < count else s[S_EVENT_END]
    if s[S_EVENT_END] - first + n_new > ev_x.shape[0]:
        return GROW_EVENTS
    if s[S_HIST_COUNT] + 1 > hist_t.shape[0]:
        return GROW_HISTORY
    return DONE


@njit(cache=True, nogil=True)
def _update(x_new, y_new, p_new, t_now, s, x, acc, profile, hist, leaving, sin32, cos32, delta, touched, pixel_dx, pixel_dy,
            pixel_count, pixel_bin, chunk_t, chunk_start, ev_x, ev_y, ev_p, near_along, near_q, hist_t, hist_a, ip, fp):
    """One update (models.vision.hough_cpu.CpuHoughEstimator.update); the buffers must have room (_room)."""
    width = ip[P_WIDTH]
    n_theta, n_r = ip[P_N_THETA], ip[P_N_R]
    ccap = chunk_t.shape[0]
    # the new chunk's histogram (a free slot, all zero), its events counted per pixel first
    tail = (s[S_CHUNK_HEAD] + s[S_CHUNK_COUNT]) % ccap
    n_new = x_new.shape[0]
    n_touched = np.int64(0)  # (not a literal: one compiled version of _vote_and_slide and _angle_bins)
    for e in range(n_new):
        pixel = np.int64(y_new[e]) * width + x_new[e]
        if delta[pixel] == 0:
            touched[n_touched] = pixel
            n_touched += 1
        delta[pixel] += 1
    cx, cy = fp[Q_CENTRE_X], fp[Q_CENTRE_Y]
    for t in range(n_touched):
        pixel = touched[t]
        pixel_dx[t], pixel_dy[t] = np.float32(pixel % width - cx), np.float32(pixel // width - cy)
        pixel_count[t] = delta[pixel]
        delta[pixel] = 0
    # the chunks that leave the window (older than the window at t_now; never the new one)
    n_leaving, leaving_events = 0, 0
    while s[S_CHUNK_COUNT] > 0 and chunk_t[s[S_CHUNK_HEAD]] <= t_now - ip[P_WINDOW_US]:
        head = s[S_CHUNK_HEAD]
        leaving[n_leaving] = head
        n_leaving += 1
        leaving_events += (chunk_start[(head + 1) % ccap] if s[S_CHUNK_COUNT] > 1 else s[S_EVENT_END]) - chunk_start[head]
        s[S_CHUNK_HEAD] = (head + 1) % ccap
        s[S_CHUNK_COUNT] -= 1
    if n_new or leaving_events:  # otherwise the accumulator, its histograms and the profile stay as they are
        _vote_and_slide(n_touched, pixel_dx, pixel_dy, pixel_count, pixel_bin, acc, hist, tail, leaving, n_leaving,
                        profile, sin32, cos32, ip, fp)
    # the new chunk's events into the window's buffer (compacted to its start when needed)
    if s[S_EVENT_END] + n_new > ev_x.shape[0]:
        first = chunk_start[s[S_CHUNK_HEAD]] if s[S_CHUNK_COUNT] else s[S_EVENT_END]
        live = s[S_EVENT_END] - first
        for e in range(live):
            ev_x[e], ev_y[e], ev_p[e] = ev_x[first + e], ev_y[first + e], ev_p[first + e]
        for c in range(s[S_CHUNK_COUNT]):
            chunk_start[(s[S_CHUNK_HEAD] + c) % ccap] -= first
        s[S_EVENT_END] = live
    end = s[S_EVENT_END]
    for e in range(n_new):
        ev_x[end + e], ev_y[end + e], ev_p[end + e] = x_new[e], y_new[e], p_new[e]
    tail = (s[S_CHUNK_HEAD] + s[S_CHUNK_COUNT]) % ccap
    chunk_t[tail], chunk_start[tail] = t_now, end
    s[S_CHUNK_COUNT] += 1
    s[S_EVENT_END] = end + n_new
    # peak, filter
    found, angle, r_peak, votes = _peak(acc, profile, ip, fp)
    s[S_PEAK_VOTES] = votes
    s[S_FRESH] = 0
    x[X_MEASURED] = _wrap_axial(angle) if found else np.nan
    if s[S_INITIALISED]:
        _kalman_predict(x, (t_now - s[S_T_LAST]) * 1e-6, fp)
    s[S_HAS_T_LAST], s[S_T_LAST] = 1, t_now
    if found:
        _fuse(angle, r_peak, t_now, s, x, ev_x, ev_y, ev_p, chunk_start[s[S_CHUNK_HEAD]], near_along, near_q, hist_t,
              hist_a, ip, fp)
    elif (s[S_INITIALISED] and s[S_HAS_T_MEAS] and t_now - s[S_T_MEAS] >= ip[P_STILL_US]
          and x[X_RATE] != 0.0):
        x[X_RATE] = 0.0
        x[X_P01] = 0.0
        x[X_P10] = 0.0
        x[X_P11] = math.pow(fp[Q_SIDE_MIN_RATE], 2.0)


@njit(cache=True, nogil=True)
def _run(k0, xs, ys, ps, bounds, grid, angle_out, rate_out, fresh_out, measured_out, s, x, acc, profile, hist,
         leaving, sin32, cos32, delta, touched, pixel_dx, pixel_dy, pixel_count, pixel_bin, chunk_t, chunk_start, ev_x, ev_y, ev_p, near_along, near_q, hist_t, hist_a, ip, fp):
    """Updates k0, k0 + 1, ... of a recording; returns (next update, DONE or the buffer to grow)."""
    for k in range(k0, grid.shape[0]):
        lo, hi = bounds[k], bounds[k + 1]
        status = _room(hi - lo, grid[k], s, chunk_t, chunk_start, ev_x, hist_t, ip)
        if status != DONE:
            return k, status
        _update(xs[lo:hi], ys[lo:hi], ps[lo:hi], grid[k], s, x, acc, profile, hist, leaving, sin32, cos32,
                delta, touched, pixel_dx, pixel_dy, pixel_count, pixel_bin, chunk_t, chunk_start, ev_x, ev_y, ev_p, near_along, near_q, hist_t, hist_a, ip, fp)
        if s[S_INITIALISED]:
            angle_out[k], rate_out[k] = x[X_ANGLE], x[X_RATE]
        fresh_out[k] = s[S_FRESH] != 0
        measured_out[k] = x[X_MEASURED]
    return grid.shape[0], DONE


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
        n_theta = len(self.theta_deg)
        kalman = AngleRateKalman(p.measurement_noise_deg, p.acceleration_noise_deg2_s3, p.initial_rate_std_deg_s)
        self._ip = np.array([self.width, n_theta, self.n_r, p.min_peak_votes,
                             geometry.halfwidth_bins, p.window_us,
                             p.max_consecutive_rejections, p.side_rate_baseline_us, p.side_flip_after,
                             p.still_after_us], dtype=np.int64)
        self._fp = np.array([geometry.centre_x, geometry.centre_y, self.r_max_px, p.r_step_px,
                             p.theta_step_deg, p.peak_fraction, p.inlier_band_px, kalman.measurement_variance,
                             kalman.acceleration_noise, kalman.initial_rate_variance, p.gate_deg,
                             p.side_min_rate_deg_s, p.side_min_correlation,
                             _exact_inverse(p.r_step_px)], dtype=np.float64)
        self._sin32, self._cos32 = geometry.sin32, geometry.cos32
        n_pixels = self.width * self.height
        self._delta = np.zeros(n_pixels, dtype=np.int32)
        self._profile = np.zeros(n_theta, dtype=np.int32)
        self.reset()

    def reset(self):
        """Forget every event and the filter's state."""
        self._s = np.zeros(N_INT_STATE, dtype=np.int64)
        self._x = np.full(N_FLOAT_STATE, np.nan)
        self._acc = np.zeros(len(self.theta_deg) * self.n_r, dtype=np.int32)
        self._touched = np.zeros(1024, dtype=np.int64)
        self._pixel_dx = np.zeros(1024, dtype=np.float32)
        self._pixel_dy = np.zeros(1024, dtype=np.float32)
        self._pixel_count = np.zeros(1024, dtype=np.int32)
        self._pixel_bin = np.zeros(1024, dtype=np.int32)
        chunks = -(-self.params.window_us // self.params.update_period_us) + 2
        self._chunk_t = np.zeros(chunks, dtype=np.int64)
        self._chunk_start = np.zeros(chunks, dtype=np.int64)
        self._hist = np.zeros((chunks, self._acc.size), dtype=np.int32)
        self._leaving = np.zeros(chunks, dtype=np.int64)
        self._ev_x = np.zeros(4096, dtype=np.int32)
        self._ev_y = np.zeros(4096, dtype=np.int32)
        self._ev_p = np.zeros(4096, dtype=np.int8)
        self._near_along = np.zeros(4096, dtype=np.float64)
        self._near_q = np.zeros(4096, dtype=np.float64)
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
            size = 2 * len(self._ev_x) + n_new
            for name in ("_ev_x", "_ev_y", "_ev_p", "_near_along", "_near_q"):
                old = getattr(self, name)
                new = np.zeros(size, dtype=old.dtype)
                new[:len(old)] = old
                setattr(self, name, new)
        elif status == GROW_HISTORY:
            cap, head, count = len(self._hist_t), s[S_HIST_HEAD], s[S_HIST_COUNT]
            order = (head + np.arange(count)) % cap
            for name in ("_hist_t", "_hist_a"):
                old = getattr(self, name)
                new = np.zeros(2 * cap, dtype=old.dtype)
                new[:count] = old[order]
                setattr(self, name, new)
            s[S_HIST_HEAD] = 0
        # at most every event of the window plus the new ones can be touched at once
        needed = 2 * len(self._ev_x) + n_new
        if len(self._touched) < needed:
            self._touched = np.zeros(needed, dtype=np.int64)
            self._pixel_dx = np.zeros(needed, dtype=np.float32)
            self._pixel_dy = np.zeros(needed, dtype=np.float32)
            self._pixel_count = np.zeros(needed, dtype=np.int32)
            self._pixel_bin = np.zeros(needed, dtype=np.int32)

    def _check(self, xs, ys, where):
        if len(xs) and (xs.min() < 0 or xs.max() >= self.width or ys.min() < 0 or ys.max() >= self.height):
            raise CpuHoughError(
                f"{where}: event coordinates must lie in [0, {self.width}) × [0, {self.height}) "
                f"(got x in [{xs.min()}, {xs.max()}], y in [{ys.min()}, {ys.max()}])")

    def run(self, events, grid, bounds):
        """Updates at the times ``grid`` with the events ``bounds[k]:bounds[k + 1]`` (a recording).

        Returns
        -------
        CpuHoughTrace
        """
        xs = np.ascontiguousarray(events["x"], dtype=np.int32)
        ys = np.ascontiguousarray(events["y"], dtype=np.int32)
        ps = np.ascontiguousarray(events["p"], dtype=np.int8)
        self._check(xs, ys, "CpuHoughEstimator.update")
        grid = np.ascontiguousarray(grid, dtype=np.int64)
        bounds = np.ascontiguousarray(bounds, dtype=np.int64)
        if len(grid) and self._s[S_HAS_T_LAST] and grid[0] < self._s[S_T_LAST]:
            raise CpuHoughError(f"CpuHoughEstimator.update: t_now_us must not go back in time "
                                f"(got {grid[0]} µs after {self._s[S_T_LAST]} µs)")
        if np.any(np.diff(grid) < 0):
            raise CpuHoughError("CpuHoughEstimator.update: t_now_us must not go back in time (update grid)")
        n = len(grid)
        angle, rate = np.full(n, np.nan), np.full(n, np.nan)
        fresh, measured = np.zeros(n, dtype=bool), np.full(n, np.nan)
        widest = int(np.max(np.diff(bounds))) if n else 0
        self._grow(-1, widest)
        k = 0
        while k < n:
            k, status = _run(k, xs, ys, ps, bounds, grid, angle, rate, fresh, measured, self._s, self._x, self._acc,
                             self._profile, self._hist, self._leaving, self._sin32, self._cos32, self._delta,
                             self._touched, self._pixel_dx, self._pixel_dy, self._pixel_count, self._pixel_bin, self._chunk_t, self._chunk_start, self._ev_x, self._ev_y, self._ev_p, self._near_along, self._near_q,
                             self._hist_t, self._hist_a, self._ip, self._fp)
            if status != DONE:
                self._grow(status, int(bounds[k + 1] - bounds[k]))
        return CpuHoughTrace(grid, angle, rate, fresh, measured)

    def update(self, events, t_now_us):
        """One period's events; returns ``(angle_deg, rate_deg_s)`` at ``t_now_us`` (Nones before
        the first measurement), as :meth:`models.vision.hough_cpu.CpuHoughEstimator.update`."""
        trace = self.run(events, np.array([int(t_now_us)]), np.array([0, len(events)]))
        if not self._s[S_INITIALISED]:
            return None, None
        return float(trace.angle_deg[0]), float(trace.rate_deg_s[0])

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


def run_compiled_estimator(events, grid, bounds, width, height, params):
    """The trace of :func:`models.vision.hough_cpu.run_cpu_estimator` on the compiled kernel."""
    return CompiledCpuHoughEstimator(width, height, params).run(events, grid, bounds)
