"""Compiled inner loop of the event camera for a horizon that need not cross the image centre.

:mod:`plant.camera.kernel_segments` and :mod:`plant.camera.kernel_one_pass` handle the coaxial
rig, whose horizon always crosses the image centre: there a pixel's intensity is a function of
``ρ sin(φ − θ)`` and each threshold crossing has a closed-form time. A rig whose axes are not
collinear (or whose camera shakes) sees the horizon as a general line: the pixel at ``(u, v)``
(screen coordinates about the image centre, :mod:`plant.camera.scene`) has the signed distance

    s(t) = −u sin θ(t) + v cos θ(t) − r(t) = ρ sin(φ − θ(t)) − r(t)

from the line of full angle θ at the offset r (px, positive towards the dark side's normal
``(−sin θ, cos θ)``). Between two trajectory samples both θ and r are linear in time.

The pixel model is the one of :mod:`plant.camera.pixel`, walked over the same pieces as for the
coaxial rig (:func:`plant.camera.pixel.segment_event`), here pieces of the segments on which
``s`` is monotone: the segment is cut where ``ds/dt = −ρ θ' cos(φ − θ) − r'`` vanishes
(``cos(φ − θ) = −r'/(ρ θ')``, in closed form, :func:`plant.camera.pixel.line_source`); on each
piece the time at which the intensity reaches a level is the root of ``s(t) = s_level``, found
by a safeguarded Newton search to 1e-7 µs (:func:`plant.camera.pixel.line_crossing`). (With
``r' = 0`` the closed form of the coaxial kernel could be used; one root finder for both keeps
this kernel one code path.)

Which pixels are visited: those whose signed distance can reach the edge's ramp during the
call, ``|s(t0)| − (ρ max|θ − θ0| + max|r − r0|) ≤ w/2`` (since ``|∂s/∂θ| ≤ ρ``), and those with a
deferred event due, looked for only in a band around the line, a range of columns in each row
(:func:`_pixels_to_visit`). A visited pixel is walked only over the segments in which its
intensity may reach one of its two levels: the intensity is monotone in ``s``, so where it is
strictly between them at both ends of the range ``s`` may take, nothing but the intensity changes
(for the whole call at once where the pixel stays on the ramp). The events are put in µs-tick
order with :func:`plant.camera.ordering.sort_by_tick` (ties in pixel order) and then go through
the same read-out bus with the noise (:func:`plant.camera.readout.finish`).
"""

import math

from numba import njit

from plant.camera.kernel_segments import ensure_capacity
from plant.camera.ordering import sort_by_tick
from plant.camera.pixel import NO_LINE_GEOMETRY, line_event, line_source, segment_walk, walk_end
from plant.camera.pixel import intensity_of_distance as line_intensity

__all__ = ["advance_line", "line_intensity"]

@njit(cache=True, error_model="numpy")
def advance_line(seg_t, seg_theta, seg_r, rho, phi, u, v, codes, ref, ready, gain_on, gain_off, intensity, pending,
                 counters, visits, sensor, refractory, drop, ramp_width, dark, bright, events_bound, out_t, out_pixel,
                 out_p):
    """Advance the pixels over one call's segments for a general line; collect the signal events.

    Parameters
    ----------
    seg_t, seg_theta, seg_r : float64 arrays, length K+1
        Segment boundaries: times (µs), unwrapped line angles (rad) and offsets (px), each linear
        in between; a segment spans less than 90° and may have zero length (a jump).
    rho, phi, u, v : float64 arrays
        Each pixel's polar coordinates about the image centre (px, rad) and its screen
        coordinates ``u = ρ cos φ``, ``v = ρ sin φ`` (px).
    codes : int64 array
        Each pixel's code ``x + 65536·y``.
    ref, ready, gain_on, gain_off, intensity : float64 arrays
        Each pixel's reference intensity, end of its refractory period (µs), threshold gains and
        current intensity (updated in place).
    pending, counters : int64 arrays
        ``pending[:counters[0]]``: the pixels with a deferred event due, in image order (updated).
    visits : int64 array, length n_pixels
        Scratch: the pixels to visit (:func:`_pixels_to_visit`).
    sensor : tuple
        ``(width, height, cx, cy, rho_max)``: the sensor's size (px), its centre (column, row) and
        the largest radius of a pixel centre (px).
    refractory, drop, ramp_width, dark, bright, events_bound
        As :func:`plant.camera.kernel_segments.advance` (``events_bound``: the most events of one pixel
        in one segment).
    out_t, out_pixel, out_p
        Output buffers (replaced by larger ones when too small).

    Returns
    -------
    out_t, out_pixel, out_p, n_out
        The events ordered by µs tick (ties in pixel order).
    """
    n_seg = seg_t.shape[0] - 1
    inverse_span = 1.0 / (bright - dark)
    half_ramp = 0.5 * ramp_width
    theta0 = seg_theta[0]
    r0 = seg_r[0]
    swing_theta = 0.0
    swing_r = 0.0
    for k in range(n_seg + 1):
        d = abs(seg_theta[k] - theta0)
        if d > swing_theta:
            swing_theta = d
        d = abs(seg_r[k] - r0)
        if d > swing_r:
            swing_r = d
    n_visits = _pixels_to_visit(seg_theta[0], seg_r[0], swing_theta, swing_r, half_ramp, u, v, rho, pending,
                                counters[0], visits, sensor)
    sin0 = math.sin(theta0)
    cos0 = math.cos(theta0)
    n_pending = 0
    n_out = 0
    for k in range(n_visits):
        i = visits[k]
        rho_i = rho[i]
        phi_i = phi[i]
        # room for this pixel's events in the call: at most events_bound per segment, and with a
        # refractory period at most one per period (one more per segment for rounding)
        need = n_out + events_bound * (n_seg + 1)
        if refractory > 0.0:
            spaced = int((seg_t[n_seg] - seg_t[0]) / refractory) + 2 * n_seg + 2
            if n_out + spaced < need:
                need = n_out + spaced
        if need > out_t.shape[0]:
            out_t, out_pixel, out_p = ensure_capacity(out_t, out_pixel, out_p, n_out, need - n_out)
        ref_i = ref[i]
        ready_i = ready[i]
        gain_on_i = gain_on[i]
        gain_off_i = gain_off[i]
        code = codes[i]
        intensity1 = intensity[i]
        level_on = ref_i * gain_on_i
        level_off = ref_i * gain_off_i
        # A pixel on the ramp for the whole call whose intensity stays strictly between its levels
        # (the intensity is monotone in s, |s − s0| <= ρ swing_θ + swing_r): no segment changes
        # anything but its intensity, which ends at the kernel's formula at the call's end.
        call_reach = rho_i * swing_theta + swing_r + 1e-9
        s0 = v[i] * cos0 - u[i] * sin0 - r0
        if (level_off < intensity1 < level_on and abs(s0) + call_reach < half_ramp - 1e-9
                and line_intensity(s0 - call_reach, ramp_width, dark, bright) < level_on
                and line_intensity(s0 + call_reach, ramp_width, dark, bright) > level_off):
            intensity[i] = line_intensity(rho_i * math.sin(phi_i - seg_theta[n_seg]) - seg_r[n_seg], ramp_width, dark,
                                          bright)
            continue
        s_start = rho_i * math.sin(phi_i - seg_theta[0]) - seg_r[0]
        for sgm in range(n_seg):
            ta = seg_t[sgm]
            tb = seg_t[sgm + 1]
            theta_a = seg_theta[sgm]
            r_a = seg_r[sgm]
            s_end = rho_i * math.sin(phi_i - seg_theta[sgm + 1]) - seg_r[sgm + 1]
            if tb <= ta:  # a jump: the intensity changes at once; crossings are left at ta
                intensity1 = line_intensity(s_end, ramp_width, dark, bright)
                s_start = s_end
                continue
            # a segment in which the pixel's intensity stays strictly between its levels changes
            # nothing but the intensity: none at all off the ramp; on it, the kernel's formula at
            # the segment's end (what the walk would end with)
            reach = rho_i * abs(seg_theta[sgm + 1] - theta_a) + abs(seg_r[sgm + 1] - r_a)
            if ref_i * gain_off_i < intensity1 < ref_i * gain_on_i:
                if abs(s_start) - reach > half_ramp + 1e-9:
                    s_start = s_end
                    continue
                if (line_intensity(s_start - reach - 1e-9, ramp_width, dark, bright) < ref_i * gain_on_i
                        and line_intensity(s_start + reach + 1e-9, ramp_width, dark, bright) > ref_i * gain_off_i):
                    intensity1 = line_intensity(s_end, ramp_width, dark, bright)
                    s_start = s_end
                    continue
            source = line_source(ta, tb, theta_a, seg_theta[sgm + 1], r_a, seg_r[sgm + 1], rho_i, phi_i, s_end,
                                 ramp_width, dark, bright, inverse_span)
            walk = segment_walk(ta, s_start, intensity1, NO_LINE_GEOMETRY)
            while True:
                walk, ref_i, ready_i, t_event, polarity = line_event(
                    walk, source, ref_i, ready_i, gain_on_i, gain_off_i, drop, refractory)
                if polarity < 0:
                    break
                out_t[n_out] = t_event
                out_p[n_out] = polarity
                out_pixel[n_out] = code
                n_out += 1
            intensity1, _ = walk_end(walk)
            s_start = s_end
        ref[i] = ref_i
        ready[i] = ready_i
        intensity[i] = intensity1
        if intensity1 >= ref_i * gain_on_i or intensity1 <= ref_i * gain_off_i:
            pending[n_pending] = i
            n_pending += 1
    counters[0] = n_pending
    sort_by_tick(out_t, out_pixel, out_p, 0, n_out)
    return out_t, out_pixel, out_p, n_out


@njit(cache=True, error_model="numpy")
def _pixels_to_visit(theta0, r0, swing_theta, swing_r, half_ramp, u, v, rho, pending, n_pending, visits, sensor):
    """The pixels :func:`advance_line` visits in a call, in image order; returns how many.

    Those whose signed distance can reach the ramp, ``|s(t0)| − (ρ swing_θ + swing_r) ≤ w/2``
    (with a margin of 1e-9 px), and the pending ones. The first lie within
    ``D = ρ_max swing_θ + swing_r + w/2`` of the line at the call's start, a range of columns in
    each row (the line ``s = v cos θ0 − u sin θ0 − r0``, solved for ``u`` at ``|s| = D``, widened
    by a pixel against rounding); only those are tested, row by row, so the pixels come in image
    order, merged with the pending list, into ``visits[:n]``.
    """
    width, height, cx, cy, rho_max = sensor
    sin0 = math.sin(theta0)
    cos0 = math.cos(theta0)
    reach = rho_max * swing_theta + swing_r + half_ramp + 1e-9
    n = 0
    p = 0
    for y in range(height):
        c = (cy - y) * cos0 - r0            # s = c − u sin θ0 along the row
        if sin0 == 0.0:
            x_lo = 0
            x_hi = width - 1 if abs(c) <= reach + 1.0 else -1
        else:
            a = (c - reach) / sin0 + cx
            b = (c + reach) / sin0 + cx
            lo = max(min(a, b) - 1.0, 0.0)
            hi = min(max(a, b) + 1.0, width - 1.0)
            x_lo = int(math.ceil(lo))
            x_hi = int(math.floor(hi)) if hi >= lo else -1
        row = y * width
        for x in range(x_lo, x_hi + 1):
            i = row + x
            while p < n_pending and pending[p] < i:
                visits[n] = pending[p]
                n += 1
                p += 1
            if p < n_pending and pending[p] == i:
                visits[n] = i
                n += 1
                p += 1
                continue
            s0 = v[i] * cos0 - u[i] * sin0 - r0
            if abs(s0) - (rho[i] * swing_theta + swing_r) > half_ramp + 1e-9:
                continue
            visits[n] = i
            n += 1
    while p < n_pending:
        visits[n] = pending[p]
        n += 1
        p += 1
    return n
