"""Compiled inner loop of the event camera for a horizon that need not cross the image centre.

:mod:`plant.camera.kernel_segments` and :mod:`plant.camera.kernel_one_pass` handle the coaxial rig, whose horizon always crosses the image
centre: there a pixel's intensity is a function of ``ρ sin(φ − θ)`` and each threshold crossing
has a closed-form time. A rig whose axes are not collinear (or whose camera shakes) sees the
horizon as a general line: the pixel at ``(u, v)`` (screen coordinates about the image centre,
:mod:`plant.camera.scene`) has the signed distance

    s(t) = −u sin θ(t) + v cos θ(t) − r(t) = ρ sin(φ − θ(t)) − r(t)

from the line of full angle θ at the offset r (px, positive towards the dark side's normal
``(−sin θ, cos θ)``). Between two trajectory samples both θ and r are linear in time.

The pixel model is the same, rule for rule, as :func:`plant.camera.kernel_segments.advance` (the drop
and defer rules, the backlog at a piece's start, an event at ``max(crossing, ready)``), on pieces
of the segments where ``s`` is monotone: the segment is cut where ``ds/dt = −ρ θ' cos(φ − θ) − r'``
vanishes (``cos(φ − θ) = −r'/(ρ θ')``, in closed form); on each piece the intensity is monotone and
the time at which it reaches a level is the root of ``s(t) = s_level``, found by bracketed
regula falsi (Illinois) to 1e-7 µs. (With ``r' = 0`` the closed form of the coaxial kernel could
be used; one root finder for both keeps this kernel one code path.)

Which pixels are visited: those whose signed distance can reach the edge's ramp during the
call, ``|s(t0)| − (ρ max|θ − θ0| + max|r − r0|) ≤ w/2`` (since ``|∂s/∂θ| ≤ ρ``), and those with a
deferred event due. The events are put in µs-tick order with
:func:`plant.camera.ordering.sort_by_tick` (ties in pixel order) and then go through the same
read-out bus with the noise (:func:`plant.camera.readout.finish`).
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
                 refractory, drop, ramp_width, dark, bright, events_bound, out_t, out_pixel, out_p):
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
    pending : bool array
        Pixels with a deferred event due (updated in place).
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
    n_pixels = rho.shape[0]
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
    sin0 = math.sin(theta0)
    cos0 = math.cos(theta0)
    n_out = 0
    for i in range(n_pixels):
        rho_i = rho[i]
        phi_i = phi[i]
        if not pending[i]:
            s0 = v[i] * cos0 - u[i] * sin0 - r0
            if abs(s0) - (rho_i * swing_theta + swing_r) > half_ramp + 1e-9:
                continue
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
            # a segment in which the pixel stays off the ramp, with no event due, changes nothing
            reach = rho_i * abs(seg_theta[sgm + 1] - theta_a) + abs(seg_r[sgm + 1] - r_a)
            if (abs(s_start) - reach > half_ramp + 1e-9 and ref_i * gain_off_i < intensity1 < ref_i * gain_on_i):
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
        pending[i] = intensity1 >= ref_i * gain_on_i or intensity1 <= ref_i * gain_off_i
    sort_by_tick(out_t, out_pixel, out_p, 0, n_out)
    return out_t, out_pixel, out_p, n_out
