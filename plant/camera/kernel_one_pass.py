"""The camera's one-pass kernel for a horizon through the image centre (the coaxial rig).

The closed loop asks for 1 ms at a time in 21 samples while the drone follows the disk, so the
horizon barely moves relative to the camera: the segment-by-segment kernel
(:func:`plant.camera.kernel_segments.advance`) visits the ~360 pixels near the edge 21 times per
call although only a few of them fire. :func:`advance_call` gives :func:`advance`'s events, in
:func:`advance`'s order, from one pass: each pixel near the edge walks the call's segments in
time order with the same per-pixel arithmetic (:mod:`plant.camera.pixel`), and is not visited at
all in a segment (or a call) while the horizon stays in the pixel's *safe interval*, the angles
over which its intensity provably stays strictly between its two levels (:func:`_safe_reach`).
The events are then put into :func:`advance`'s order (:func:`plant.camera.ordering.order_events`).
Where the horizon moves fast relative to the sampling (1 ms samples at 300 °/s and more)
:func:`advance`'s cheaper visits win, so :func:`plant.camera.step.step` switches to it there and
back; :func:`advance` alone is also the reference (``EventCamera._one_pass = False``); the tests
check that both give the same events, switches included.
"""

import math

import numpy as np
from numba import njit

from plant.camera.bands import RANGE_FULL, RANGE_NONE, RANGE_PLAIN, RANGE_WRAP, band_range, band_swept
from plant.camera.kernel_segments import _GAIN_OFF, _GAIN_ON, _INTENSITY, _MARK, _PHI, _READY, _REF, _RHO, _THETA_AT
from plant.camera.ordering import order_events
from plant.camera.pixel import (NO_GEOMETRY, constant_walk, intensity_of_distance, polar_event, polar_source,
                                segment_walk, walk_end)

__all__ = ["PIXEL_INT_COLUMNS", "advance_call", "start_one_pass", "to_one_pass", "to_segment_by_segment"]

_INV_PI = 1.0 / math.pi

#: Columns of the per-pixel integer array of :func:`advance_call`: the pixel's band and its key
#: in the pending list (−1 when not pending).
PIXEL_INT_COLUMNS = ("band", "pending_key")
_BAND, _PENDING_KEY = range(2)
#: Key offset of the events of swept pixels (above every pending-list key), see :func:`advance_call`.
_SWEPT_KEY = 1 << 62
#: Margin of the safe intervals in signed distance, px [chosen]: far above the rounding of
#: ``ρ sin ψ`` (about 1e-13 px) and far below anything that matters (1e-7 of a pixel).
_SAFE_MARGIN_PX = 1e-7


@njit(cache=True, error_model="numpy")
def _level_gaps(s, level_on, level_off, ramp_width, bright, inverse_span):
    """How far a pixel at signed distance ``s`` (px) is from reaching its levels, px.

    The intensity is a non-increasing function of ``s`` (:func:`intensity_of_distance`): ON fires
    once ``s`` falls to the distance where the intensity reaches ``level_on``, OFF once it rises
    to the one of ``level_off``. Returns ``(below, above)``: how far ``s`` may fall and rise while
    staying :data:`_SAFE_MARGIN_PX` clear of both (``inf`` where a level cannot be reached,
    negative where the pixel is already within the margin).
    """
    below = math.inf
    above = math.inf
    c_on = (bright - level_on) * inverse_span      # ON fires where the ramp fraction c <= c_on
    if c_on >= 1.0:
        return -1.0, -1.0
    if c_on >= -1e-9:
        below = s - (ramp_width * (max(c_on, 0.0) - 0.5) + _SAFE_MARGIN_PX)
    c_off = (bright - level_off) * inverse_span    # OFF fires where c >= c_off
    if c_off <= 0.0:
        return -1.0, -1.0
    if c_off <= 1.0 + 1e-9:
        above = (ramp_width * (min(c_off, 1.0) - 0.5) - _SAFE_MARGIN_PX) - s
    return below, above


@njit(cache=True, error_model="numpy")
def _safe_reach(s, psi, rho, level_on, level_off, ramp_width, bright, inverse_span):
    """How far (rad) the horizon may turn down and up before the pixel may reach a level.

    ``s = ρ sin ψ`` at the horizon's present angle θ (ψ = φ − θ). While the horizon stays in
    ``[θ − down, θ + up]`` the pixel's signed distance stays strictly between the distances of its
    two levels (by :data:`_SAFE_MARGIN_PX`), so it cannot fire, nor would any of :func:`advance`'s
    arithmetic change its reference. Bounds: ``|ds/dθ| <= ρ`` (both ways); and, for the level
    the distance moves away from (``ds/dθ = −c``, ``c = ρ cos ψ``, whose sign is that of
    ``(−1)^k`` for ψ within π/2 of ``kπ``), ``s(θ ± δ) = s ∓ c·δ + r`` with ``|r| <= (|s| + 1)·δ²/2``
    for ``ρδ <= 1`` (``|d²s/dθ²| = |s|``), so it does not come back while ``δ <= |c| / ((|s| + 1)/2)``.
    Returns negatives when already within the margin of a level.
    """
    below, above = _level_gaps(s, level_on, level_off, ramp_width, bright, inverse_span)
    if below <= 0.0 or above <= 0.0:
        return -1.0, -1.0
    if rho <= 0.0:
        return math.inf, math.inf
    shrink = 1.0 - 1e-9
    inverse_rho = 1.0 / rho
    if abs(s) > 0.5 * rho:    # near a turning point of s: no direction, the Lipschitz bound only
        lipschitz = min(below, above) * inverse_rho * shrink
        return lipschitz, lipschitz
    # The level s moves away from: s(θ ± δ) comes back towards it by at most r − |c|·δ <= 0 for
    # δ <= |c| / ((|s| + 1)/2), where |c| = √(ρ² − s²) >= 0.86 ρ (|s| <= ρ/2); within ρδ <= 1.
    unreached = min(0.86 * rho / (0.5 * (abs(s) + 1.0)), inverse_rho)
    away_below = max(below * inverse_rho, unreached)
    away_above = max(above * inverse_rho, unreached)
    if math.floor(psi * _INV_PI + 0.5) % 2 == 0:    # cos ψ > 0: s falls as θ rises
        up = min(below * inverse_rho, away_above)
        down = min(above * inverse_rho, away_below)
    else:
        up = min(above * inverse_rho, away_below)
        down = min(below * inverse_rho, away_above)
    return down * shrink, up * shrink


@njit(cache=True, error_model="numpy")
def _set_safe(safe, i, theta, down, up):
    """Store the safe interval ``[theta − down, theta + up]`` of pixel ``i`` (empty when negative)."""
    if down < 0.0 or up < 0.0:
        safe[i, 0] = math.inf
        safe[i, 1] = -math.inf
    else:
        safe[i, 0] = theta - down
        safe[i, 1] = theta + up


@njit(cache=True, error_model="numpy")
def start_one_pass(state, safe, scene_intensity, theta, ramp_width, dark, bright):
    """State of :func:`advance_call` for pixels adapted to the scene at angle ``theta`` (rad).

    ``state``'s reference and intensity columns hold the scene's intensity (``scene_intensity``,
    band order). A pixel's intensity is kept *lazily*: column ``theta_at`` holds the angle at which
    the cached intensity was computed by the kernel's formula (the intensity at any later
    segment boundary is that formula at the boundary's angle, see :func:`advance_call`); NaN marks
    the scene's own value, kept until the pixel is first swept (it may differ from the kernel's
    formula in the last bit); such a pixel gets an empty safe interval (:func:`advance_call`
    walks it until it is first swept). The others get their safe intervals (:func:`_safe_reach`).
    """
    for i in range(state.shape[0]):
        psi = state[i, _PHI] - theta
        s = state[i, _RHO] * math.sin(psi)
        value = intensity_of_distance(s, ramp_width, dark, bright)
        state[i, _INTENSITY] = scene_intensity[i]
        state[i, _THETA_AT] = theta if value == scene_intensity[i] else math.nan
        ref = state[i, _REF]
        if value != scene_intensity[i]:     # walked until first swept (an empty safe interval)
            _set_safe(safe, i, theta, -1.0, -1.0)
            continue
        down, up = _safe_reach(s, psi, state[i, _RHO], ref * state[i, _GAIN_ON],
                               ref * state[i, _GAIN_OFF], ramp_width, bright, 1.0 / (bright - dark))
        _set_safe(safe, i, theta, down, up)


@njit(cache=True, error_model="numpy")
def _grow(buffer, n, capacity):
    """``buffer`` with room for ``capacity`` entries, its first ``n`` kept."""
    if capacity <= buffer.shape[0]:
        return buffer
    grown = np.empty((capacity,) + buffer.shape[1:], dtype=buffer.dtype)
    grown[:n] = buffer[:n]
    return grown


@njit(cache=True, error_model="numpy")
def advance_call(seg_t, seg_theta, state, safe, band_alpha, band_pixels, band_offsets, band_delta, pixel_ints,
                 lists, counters, settings, gen_t, gen_code, gen_p, out_t, out_pixel, out_p):
    """:func:`advance` over all segments of one call in one pass: the same events, in the same order.

    Parameters
    ----------
    seg_t, seg_theta, state, band_alpha, band_pixels, band_offsets, band_delta
        As for :func:`advance`; ``state``'s last column is ``theta_at`` (:func:`start_one_pass`).
    safe : float64 array, shape (n_pixels, 2)
        Each pixel's safe interval of unwrapped horizon angle, rad: while the horizon stays in it
        the pixel's intensity stays strictly between its two levels (:func:`_safe_reach`).
        A pending pixel, and one still holding the scene's intensity, has an empty interval.
    pixel_ints : int64 array, shape (n_pixels, 2)
        Columns :data:`PIXEL_INT_COLUMNS`.
    lists : int64 array, shape (3, n_pixels)
        Row 0: the pending pixels (``counters[0]`` of them, in any order: their keys give the
        order); rows 1 and 2: scratch.
    counters : int64 array
        Pending pixels, segments so far (updated).
    settings : float64 array
        Refractory period (µs), drop rule (1.0 or 0.0), ramp width (px), dark and bright
        reflectance, events bound per pixel and segment (the first entries of :data:`STEP_FLOATS`).
    gen_t, gen_code, gen_p, out_t, out_pixel, out_p
        Buffers (grown when too small): the events as the pixels give them (time, rows pixel
        code / segment / order key, polarity), and ordered.

    Returns
    -------
    gen_t, gen_code, gen_p, out_t, out_pixel, out_p, n_out
        The buffers and the number of events, ordered as :func:`advance` orders them.

    Notes
    -----
    Per segment :func:`advance` visits the pending pixels the segment does not sweep (in the
    pending list's order), then the swept pixels (band by band, each band's range in order),
    and orders the segment's events by µs tick, stably. The pixels do not interact, so here each
    pixel walks the segments in time order with exactly :func:`advance`'s arithmetic, and every
    event carries its segment and the key of its pixel's place in that visiting order: for a
    pending pixel not swept, its place in the pending list, which is the order of (segment it last
    joined the list, its rank in that segment's sweep); for a swept pixel :data:`_SWEPT_KEY` plus
    its rank in the segment's sweep. The events are then ordered by (segment, tick, key), stably.

    A pixel need not be visited in a segment where it is not pending and the horizon stays in
    its safe interval (it cannot reach a level, so :func:`advance` would change nothing but its
    intensity). The intensity is kept lazily: once the kernel has computed it, the intensity at a
    segment boundary is the kernel's formula at that boundary's angle (a pixel the horizon does
    not sweep is saturated, the same value), so it is recomputed, bit for bit, when needed; where
    the horizon is in the safe interval at a visited segment's start, the intensity there is
    strictly between the levels and no comparison of :func:`advance`'s depends on its exact value
    (a piece that ends between the levels too changes nothing), so a value between them stands in.
    """
    refractory = settings[0]
    drop = settings[1] != 0.0
    ramp_width = settings[2]
    dark = settings[3]
    bright = settings[4]
    events_bound = int(settings[5])
    inverse_span = 1.0 / (bright - dark)
    n_bands = band_offsets.shape[0] - 1
    n_seg = seg_t.shape[0] - 1
    segment_base = counters[1]
    counters[1] += n_seg

    # 1. Per segment: its angle range, each band's swept range, the most events a pixel may give.
    seg_low = np.empty(n_seg, dtype=np.float64)
    seg_high = np.empty(n_seg, dtype=np.float64)
    kinds = np.zeros((n_seg, n_bands), dtype=np.int64)
    bounds = np.empty((n_seg, n_bands, 2), dtype=np.float64)
    walk_bound = 0
    low_all = seg_theta[0]
    high_all = seg_theta[0]
    moving = False
    for s in range(n_seg):
        theta_a = seg_theta[s]
        theta_b = seg_theta[s + 1]
        low = min(theta_a, theta_b)
        high = max(theta_a, theta_b)
        seg_low[s] = low
        seg_high[s] = high
        low_all = min(low_all, low)
        high_all = max(high_all, high)
        if theta_a != theta_b:
            moving = True
            for b in range(n_bands):
                kind, a0, a1 = band_range(low, high, band_delta[b], band_offsets[b], band_offsets[b + 1])
                kinds[s, b] = kind
                bounds[s, b, 0] = a0
                bounds[s, b, 1] = a1
        per_pixel = events_bound
        if refractory > 0.0:
            spaced = math.floor((seg_t[s + 1] - seg_t[s]) / refractory) + 2.0
            if spaced < per_pixel:
                per_pixel = int(spaced)
        walk_bound += per_pixel

    # 2. The pixels to walk: those some segment may sweep (a superset: every band's range for the
    #    call's whole angle range, widened by a margin), unless provably quiet, and the pending.
    candidates = lists[1]
    n_candidates = 0
    hull = np.zeros((n_bands, 4), dtype=np.int64)     # per band: the ranges [0, 1) and [2, 3)
    if moving:
        margin = 1e-9 + 1e-13 * max(abs(low_all), abs(high_all))
        for b in range(n_bands):
            start = band_offsets[b]
            stop = band_offsets[b + 1]
            kind, a0, a1 = band_range(low_all - margin, high_all + margin, band_delta[b], start, stop)
            if kind == RANGE_NONE:
                continue
            lo1, hi1, lo2, hi2 = band_swept(kind, a0, a1, band_alpha, start, stop)
            hi2 = min(hi2, lo1) if kind == RANGE_WRAP else hi2     # (the two ranges may not overlap)
            hull[b, 0] = lo1
            hull[b, 1] = hi1
            hull[b, 2] = lo2
            hull[b, 3] = hi2
            for part in range(2):
                lo = lo1 if part == 0 else lo2
                hi = hi1 if part == 0 else hi2
                for i in range(lo, hi):
                    # (A pending pixel, or one holding the scene's intensity, has an empty interval.)
                    if safe[i, 0] <= low_all and high_all <= safe[i, 1]:
                        continue
                    candidates[n_candidates] = i
                    n_candidates += 1
    pending = lists[0]
    for k in range(counters[0]):
        i = pending[k]
        b = pixel_ints[i, _BAND]
        if not (hull[b, 0] <= i < hull[b, 1] or hull[b, 2] <= i < hull[b, 3]):
            candidates[n_candidates] = i
            n_candidates += 1

    # 3. Each candidate walks the segments.
    new_pending = lists[2]
    n_new_pending = 0
    n_gen = 0
    c = 0
    while c < n_candidates:
        # Room for the next pixels' events, grown here (outside the pixel loop) when needed.
        free = gen_t.shape[0] - n_gen
        if free < walk_bound:
            capacity = max(2 * gen_t.shape[0], n_gen + 64 * walk_bound + 1024)
            gen_t = _grow(gen_t, n_gen, capacity)
            gen_code = _grow(gen_code, n_gen, capacity)
            gen_p = _grow(gen_p, n_gen, capacity)
            free = gen_t.shape[0] - n_gen
        c_stop = min(n_candidates, c + free // walk_bound)
        for ci in range(c, c_stop):
            i = candidates[ci]
            b = pixel_ints[i, _BAND]
            start = band_offsets[b]
            n_band = band_offsets[b + 1] - start
            alpha = band_alpha[i]
            rho_i = state[i, _RHO]
            phi_i = state[i, _PHI]
            ref_i = state[i, _REF]
            ready_i = state[i, _READY]
            gain_on_i = state[i, _GAIN_ON]
            gain_off_i = state[i, _GAIN_OFF]
            cached_intensity = state[i, _INTENSITY]
            cached_theta = state[i, _THETA_AT]
            explicit = cached_theta != cached_theta
            key = pixel_ints[i, _PENDING_KEY]
            is_pending = key >= 0
            safe_lo = safe[i, 0]
            safe_hi = safe[i, 1]
            image_index = band_pixels[i]
            s = -1
            while True:
                s += 1
                # Skip the segments in which the pixel provably stays quiet (not pending, the
                # horizon within its safe interval): advance would change nothing but its intensity.
                if not is_pending and not explicit:
                    while s < n_seg and seg_low[s] >= safe_lo and seg_high[s] <= safe_hi:
                        s += 1
                if s >= n_seg:
                    break
                ta = seg_t[s]
                tb = seg_t[s + 1]
                theta_a = seg_theta[s]
                theta_b = seg_theta[s + 1]
                kind = kinds[s, b]
                swept = False
                rank = 2 * start + (i - start)
                if kind == RANGE_FULL:
                    swept = True
                elif kind == RANGE_PLAIN:
                    swept = alpha >= bounds[s, b, 0] and alpha <= bounds[s, b, 1]
                elif kind == RANGE_WRAP:
                    if alpha >= bounds[s, b, 0]:
                        swept = True
                    elif alpha <= bounds[s, b, 1]:
                        swept = True
                        rank += n_band
                psi_b = phi_i - theta_b
                if not swept:
                    if not is_pending:
                        continue
                    # A pending pixel the segment does not sweep (advance's pending pixels).
                    if (ready_i >= tb and not drop) or tb <= ta:
                        continue
                    if not explicit and cached_theta != theta_a:
                        cached_intensity = intensity_of_distance(rho_i * math.sin(phi_i - theta_a), ramp_width, dark,
                                                                 bright)
                        cached_theta = theta_a
                    event_key = key
                    source = polar_source(ta, tb, 0.0, 0.0, 0.0, ramp_width, dark, bright, inverse_span)
                    walk = constant_walk(ta, tb, cached_intensity, NO_GEOMETRY)
                else:
                    # A swept pixel (advance's swept pixels).
                    event_key = _SWEPT_KEY + rank
                    if explicit or cached_theta == theta_a:
                        intensity1 = cached_intensity
                    elif safe_lo <= theta_a <= safe_hi:
                        # The intensity at theta_a is strictly between the levels: every comparison of
                        # the piece's start below then comes out as with any value strictly between
                        # them (a piece that ends between them too changes nothing), so one stands in.
                        intensity1 = 0.5 * (ref_i * gain_on_i + ref_i * gain_off_i)
                    else:
                        intensity1 = intensity_of_distance(rho_i * math.sin(phi_i - theta_a), ramp_width, dark, bright)
                    psi_a = phi_i - theta_a
                    source = polar_source(ta, tb, psi_a, psi_b, rho_i, ramp_width, dark, bright, inverse_span)
                    walk = segment_walk(ta, psi_a, intensity1, NO_GEOMETRY)
                while True:
                    walk, ref_i, ready_i, t_event, polarity = polar_event(
                        walk, source, ref_i, ready_i, gain_on_i, gain_off_i, drop, refractory)
                    if polarity < 0:
                        break
                    gen_t[n_gen] = t_event
                    gen_p[n_gen] = polarity
                    gen_code[n_gen, 0] = image_index
                    gen_code[n_gen, 1] = s
                    gen_code[n_gen, 2] = event_key
                    n_gen += 1
                intensity1, distance2 = walk_end(walk)
                if not swept:
                    safe_lo = math.inf
                    safe_hi = -math.inf
                    if not (intensity1 >= ref_i * gain_on_i or intensity1 <= ref_i * gain_off_i):
                        is_pending = False
                        key = -1
                    continue
                # The segment's end: the intensity is the formula's at theta_b from now on.
                cached_intensity = intensity1
                cached_theta = theta_b
                explicit = False
                if intensity1 >= ref_i * gain_on_i or intensity1 <= ref_i * gain_off_i:
                    # (Re-)joins the pending list at the end, in the sweep's order.
                    is_pending = True
                    key = ((segment_base + s) << 32) + rank
                    safe_lo = math.inf
                    safe_hi = -math.inf
                else:
                    is_pending = False
                    key = -1
                    down, up = _safe_reach(distance2, psi_b, rho_i, ref_i * gain_on_i,
                                           ref_i * gain_off_i, ramp_width, bright, inverse_span)
                    if down < 0.0:
                        safe_lo = math.inf
                        safe_hi = -math.inf
                    else:
                        safe_lo = theta_b - down
                        safe_hi = theta_b + up
            # The pixel after the call.
            if not is_pending and not explicit and safe_lo > safe_hi:
                theta_end = seg_theta[n_seg]
                psi_end = phi_i - theta_end
                down, up = _safe_reach(rho_i * math.sin(psi_end), psi_end, rho_i,
                                       ref_i * gain_on_i, ref_i * gain_off_i, ramp_width, bright, inverse_span)
                if down >= 0.0:
                    safe_lo = theta_end - down
                    safe_hi = theta_end + up
            state[i, _REF] = ref_i
            state[i, _READY] = ready_i
            state[i, _INTENSITY] = cached_intensity
            state[i, _THETA_AT] = cached_theta
            safe[i, 0] = safe_lo
            safe[i, 1] = safe_hi
            pixel_ints[i, _PENDING_KEY] = key
            if is_pending:
                new_pending[n_new_pending] = i
                n_new_pending += 1
        c = c_stop
    for k in range(n_new_pending):
        pending[k] = new_pending[k]
    counters[0] = n_new_pending

    # 4. Order the events by (segment, tick, key), stably (:func:`order_events`).
    if out_t.shape[0] < n_gen:
        out_t = np.empty(n_gen, dtype=np.float64)
        out_pixel = np.empty(n_gen, dtype=np.int64)
        out_p = np.empty(n_gen, dtype=np.int8)
    order = order_events(gen_t, gen_code, n_gen, n_seg)
    for a in range(n_gen):
        e = order[a]
        out_t[a] = gen_t[e]
        out_pixel[a] = gen_code[e, 0]
        out_p[a] = gen_p[e]
    return gen_t, gen_code, gen_p, out_t, out_pixel, out_p, n_gen


@njit(cache=True, error_model="numpy")
def to_segment_by_segment(state, lists, pixel_ints, counters, theta, ramp_width, dark, bright):
    """Turn :func:`advance_call`'s state into :func:`advance`'s, the horizon at ``theta`` (rad).

    The lazy intensities are written out (the kernel's formula at ``theta``, see
    :func:`advance_call`), the marks cleared, and the pending list put into its order (by key).
    """
    for i in range(state.shape[0]):
        theta_at = state[i, _THETA_AT]
        if theta_at == theta_at and theta_at != theta:
            state[i, _INTENSITY] = intensity_of_distance(state[i, _RHO] * math.sin(state[i, _PHI] - theta),
                                                          ramp_width, dark, bright)
        state[i, _MARK] = 0.0
    n_pending = counters[0]
    pending = lists[0]
    keys = np.empty(n_pending, dtype=np.int64)
    for k in range(n_pending):
        keys[k] = pixel_ints[pending[k], _PENDING_KEY]
    order = np.argsort(keys, kind="mergesort")
    in_order = np.empty(n_pending, dtype=np.int64)
    for k in range(n_pending):
        in_order[k] = pending[order[k]]
    for k in range(n_pending):
        pending[k] = in_order[k]
        pixel_ints[in_order[k], _PENDING_KEY] = -1


@njit(cache=True, error_model="numpy")
def to_one_pass(state, safe, lists, pixel_ints, counters, theta, ramp_width, dark, bright):
    """Turn :func:`advance`'s state into :func:`advance_call`'s, the horizon at ``theta`` (rad).

    A pixel whose intensity is the kernel's formula at ``theta`` keeps it lazily, any other keeps
    its value until it is next swept (as :func:`start_one_pass`); the pending list's order becomes
    its keys; the safe intervals are computed afresh (empty for pending pixels).
    """
    n_pending = counters[0]
    pending = lists[0]
    for k in range(n_pending):
        pixel_ints[pending[k], _PENDING_KEY] = k      # below every key a later segment gives
    inverse_span = 1.0 / (bright - dark)
    for i in range(state.shape[0]):
        psi = state[i, _PHI] - theta
        s = state[i, _RHO] * math.sin(psi)
        value = intensity_of_distance(s, ramp_width, dark, bright)
        if value == state[i, _INTENSITY]:
            state[i, _THETA_AT] = theta
        else:
            state[i, _THETA_AT] = math.nan
        if value != state[i, _INTENSITY] or pixel_ints[i, _PENDING_KEY] >= 0:
            _set_safe(safe, i, theta, -1.0, -1.0)
            continue
        ref = state[i, _REF]
        down, up = _safe_reach(s, psi, state[i, _RHO], ref * state[i, _GAIN_ON], ref * state[i, _GAIN_OFF],
                               ramp_width, bright, inverse_span)
        _set_safe(safe, i, theta, down, up)

