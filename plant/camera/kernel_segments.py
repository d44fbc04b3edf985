"""The camera's segment-by-segment kernel for a horizon through the image centre (the coaxial rig).

:func:`advance` takes the trajectory segment by segment: in each it finds the pixels the horizon
sweeps (contiguous ranges of the bands, :mod:`plant.camera.bands`), gives the pending pixels it does
not sweep their deferred events, walks each swept pixel over the segment with the per-pixel
arithmetic of :mod:`plant.camera.pixel`, and orders the segment's events by µs tick. It is the
reference of the one-pass kernel (:mod:`plant.camera.kernel_one_pass`), and the faster of the two
where the horizon moves far between samples (:mod:`plant.camera.step` switches).

Speed
-----
At 1200 °/s the default sensor gives about 2.8 M events/s, so each event may cost only a few
tens of nanoseconds in all. Most of that budget went, in a first version, to Numba's reference
counting: every array passed to a helper function or re-assigned inside a loop is counted with
an atomic operation at each call or iteration. Hence:

* the per-pixel model is written once, in :mod:`plant.camera.pixel`, as helpers that Numba
  inlines and that take and return only numbers (:func:`plant.camera.pixel.segment_event` gives a
  pixel's events over one segment one at a time; the kernel writes each into its buffers);
* the event buffers are grown at most once per segment, before the pixel loops, for the most
  events the segment can give (with a refractory period a pixel fires at most once per period);
* a pixel's numbers are one 64-byte row of one array (:data:`STATE_COLUMNS`), so that visiting a
  pixel with a deferred event touches one cache line;
* the events are ordered by a counting sort on the integer tick, per segment while they are in
  cache, and serialised and written out in one pass (:func:`plant.camera.readout.finish`); the
  kernels carry pixels as ``x + 65536·y`` (:func:`plant.camera.readout.pixel_code`), so that
  writing an event needs no division.

None of this changes an event: the arithmetic of every time, reference and comparison is the
same, operation for operation, as in the straightforward form (no ``fastmath``).
"""

import math

import numpy as np
from numba import njit

from plant.camera.bands import RANGE_NONE, band_range, band_swept
from plant.camera.ordering import sort_by_tick
from plant.camera.pixel import NO_GEOMETRY, constant_walk, polar_event, polar_source, segment_walk, walk_end

__all__ = ["STATE_COLUMNS", "advance", "events_bound_per_pixel_segment", "ensure_capacity"]

#: Columns of the per-pixel state array (one 64-byte row per pixel, so that visiting a pixel
#: touches one cache line): polar radius (px), polar angle (rad), reference intensity, time the
#: refractory period ends (µs), ON and OFF threshold gains, current intensity, and, for
#: :func:`advance_call`, the horizon angle at which that intensity was computed (rad; NaN while
#: it is the scene's own value), for :func:`advance` the mark of the last segment that swept it.
STATE_COLUMNS = ("rho", "phi", "ref", "ready", "gain_on", "gain_off", "intensity", "theta_at")
_RHO, _PHI, _REF, _READY, _GAIN_ON, _GAIN_OFF, _INTENSITY, _THETA_AT = range(8)
#: :func:`advance` (segment by segment) keeps the mark of the last segment that swept a pixel in
#: the last column; :func:`advance_call` the angle of the cached intensity (:func:`start_one_pass`).
_MARK = _THETA_AT


def events_bound_per_pixel_segment(log_contrast, threshold_min):
    """Upper bound on the events of one pixel in one (≤ 90°) trajectory segment.

    A segment has at most three monotone pieces, each spanning at most the full log contrast,
    and the pixel may start with a backlog of at most one more full contrast.
    """
    return int(4 * (math.ceil(log_contrast / threshold_min) + 2) + 8)


@njit(cache=True, error_model="numpy")
def ensure_capacity(out_t, out_pixel, out_p, n_out, needed):
    """Grow the output buffers so that ``needed`` more events fit."""
    if n_out + needed <= out_t.shape[0]:
        return out_t, out_pixel, out_p
    capacity = max(2 * out_t.shape[0], n_out + needed + 1024)
    grown_t = np.empty(capacity, dtype=np.float64)
    grown_pixel = np.empty(capacity, dtype=np.int64)
    grown_p = np.empty(capacity, dtype=np.int8)
    grown_t[:n_out] = out_t[:n_out]
    grown_pixel[:n_out] = out_pixel[:n_out]
    grown_p[:n_out] = out_p[:n_out]
    return grown_t, grown_pixel, grown_p


@njit(cache=True, error_model="numpy")
def advance(seg_t, seg_theta, state, band_alpha, band_pixels, band_offsets, band_delta,
            refractory, drop, ramp_width, dark, bright, pending, counters, events_bound,
            out_t, out_pixel, out_p, segment_first_event):
    """Advance every pixel over the trajectory segments; collect the signal events.

    Pixels are numbered in *band order* here: bands of radius, each sorted by axial angle
    ``φ mod π``, so that the pixels one segment sweeps are contiguous in memory. Every per-pixel
    array is in that order; ``band_pixels[i]`` is the code ``x + 65536·y`` (:func:`pixel_code`) of
    pixel ``i``, the code the events carry.
    A pixel's numbers are one row of ``state`` (one cache line), see :data:`STATE_COLUMNS`.

    Parameters
    ----------
    seg_t, seg_theta : float64 arrays, length K+1
        Segment boundaries: times (µs) and unwrapped horizon angles (rad), θ linear in between;
        each segment spans at most 90°.
    state : float64 array, shape (n_pixels, 8)
        Each pixel's polar coordinates, reference, ready time, threshold gains, current
        intensity and the mark of the last segment that swept it (updated in place; columns
        :data:`STATE_COLUMNS`). The current intensity is the intensity at the end of the
        segments processed so far: a pixel the horizon does not sweep keeps its intensity.
    band_alpha, band_pixels, band_offsets, band_delta
        Axial angle of each pixel (sorted within each band), its code, the first pixel
        of each band (and the total), and the largest angle by which the horizon may miss a
        band pixel's axial angle and still touch its ramp.
    refractory : float
        Refractory period, µs.
    drop : bool
        The refractory rule: True drops a crossing inside the refractory period (the reference
        follows, nothing is emitted; ESIM), False defers it to the period's end (v2e).
    ramp_width, dark, bright : float
        Edge ramp width (px), reflectances.
    pending, counters : int64 arrays
        ``pending[:counters[0]]`` are the pixels whose intensity is beyond a threshold at the
        current time (a deferred event is due); ``counters[1]`` counts the segments (the marks).
        Both updated in place.
    events_bound : int
        Upper bound on the events of one pixel in one segment.
    out_t, out_pixel, out_p
        Output buffers (grown when too small): exact event time (µs), pixel code, polarity.
    segment_first_event : int64 array, length K+1
        Filled with the index of each segment's first event (and the total at the end).

    Returns
    -------
    out_t, out_pixel, out_p, n_out
        Event buffers and the number of events in them, ordered by µs tick (:func:`sort_by_tick`).

    Notes
    -----
    The per-pixel model (see the module's docstring) comes from :mod:`plant.camera.pixel`,
    whose inlined helpers take and return only numbers: Numba counts references to every array
    passed to a function or carried around a loop, with an atomic operation each time, which cost
    more than the model itself. For the same reason the buffers are grown once per segment, for
    the most events the segment can give, never inside the pixel loops.
    """
    n_out = 0
    n_bands = band_offsets.shape[0] - 1
    range_lo = np.empty(2 * n_bands, dtype=np.int64)
    range_hi = np.empty(2 * n_bands, dtype=np.int64)
    inverse_span = 1.0 / (bright - dark)
    for s in range(seg_t.shape[0] - 1):
        segment_first_event[s] = n_out
        ta = seg_t[s]
        tb = seg_t[s + 1]
        theta_a = seg_theta[s]
        theta_b = seg_theta[s + 1]
        counters[1] += 1
        mark = float(counters[1])
        # 1. The pixels the horizon sweeps: contiguous ranges of each band (two per band, the second
        #    where the range wraps past π).
        n_ranges = 0
        if theta_a != theta_b:
            low = min(theta_a, theta_b)
            high = max(theta_a, theta_b)
            for b in range(n_bands):
                start = band_offsets[b]
                stop = band_offsets[b + 1]
                kind, a0, a1 = band_range(low, high, band_delta[b], start, stop)
                if kind == RANGE_NONE:
                    continue
                range_lo[n_ranges], range_hi[n_ranges], range_lo[n_ranges + 1], range_hi[n_ranges + 1] = \
                    band_swept(kind, a0, a1, band_alpha, start, stop)
                n_ranges += 2
        n_swept = 0
        for r in range(n_ranges):
            n_swept += range_hi[r] - range_lo[r]
            for i in range(range_lo[r], range_hi[r]):
                state[i, _MARK] = mark
        # Room for every event the segment can give: with a refractory period a pixel fires at
        # most once per period (one more for rounding), and never more than events_bound.
        per_pixel = events_bound
        if refractory > 0.0:
            spaced = math.floor((tb - ta) / refractory) + 2.0
            if spaced < per_pixel:
                per_pixel = int(spaced)
        needed = (n_swept + counters[0]) * per_pixel
        if n_out + needed > out_t.shape[0]:
            out_t, out_pixel, out_p = ensure_capacity(out_t, out_pixel, out_p, n_out, needed)
        # 2. The pixels to visit: first the pending pixels the horizon does not sweep (constant
        #    intensity, deferred events only), then the swept pixels, exactly: the segment is cut
        #    where sin ψ turns (ψ = π/2 + mπ) into monotone pieces, and each piece's events are
        #    found in closed form.
        no_source = polar_source(ta, tb, 0.0, 0.0, 0.0, ramp_width, dark, bright, inverse_span)
        n_pending_new = 0
        for part in range(n_ranges + 1):
            lo = 0 if part == 0 else range_lo[part - 1]
            hi = counters[0] if part == 0 else range_hi[part - 1]
            for k in range(lo, hi):
                if part == 0:
                    i = pending[k]
                    if state[i, _MARK] == mark:
                        continue
                    if (state[i, _READY] >= tb and not drop) or tb <= ta:
                        # Still refractory for the whole segment (or a jump): nothing changes yet.
                        pending[n_pending_new] = i
                        n_pending_new += 1
                        continue
                    source = no_source
                    walk = constant_walk(ta, tb, state[i, _INTENSITY], NO_GEOMETRY)
                else:
                    i = k
                    psi_a = state[i, _PHI] - theta_a
                    source = polar_source(ta, tb, psi_a, state[i, _PHI] - theta_b, state[i, _RHO], ramp_width, dark,
                                          bright, inverse_span)
                    walk = segment_walk(ta, psi_a, state[i, _INTENSITY], NO_GEOMETRY)
                ref_i = state[i, _REF]
                ready_i = state[i, _READY]
                gain_on_i = state[i, _GAIN_ON]
                gain_off_i = state[i, _GAIN_OFF]
                image_index = band_pixels[i]
                while True:
                    walk, ref_i, ready_i, t_event, polarity = polar_event(
                        walk, source, ref_i, ready_i, gain_on_i, gain_off_i, drop, refractory)
                    if polarity < 0:
                        break
                    out_t[n_out] = t_event
                    out_p[n_out] = polarity
                    out_pixel[n_out] = image_index
                    n_out += 1
                intensity_i, _ = walk_end(walk)
                state[i, _REF] = ref_i
                state[i, _READY] = ready_i
                state[i, _INTENSITY] = intensity_i
                if intensity_i >= ref_i * gain_on_i or intensity_i <= ref_i * gain_off_i:
                    pending[n_pending_new] = i
                    n_pending_new += 1
        counters[0] = n_pending_new
        sort_by_tick(out_t, out_pixel, out_p, segment_first_event[s], n_out)
    segment_first_event[seg_t.shape[0] - 1] = n_out
    return out_t, out_pixel, out_p, n_out

