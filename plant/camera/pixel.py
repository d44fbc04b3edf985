"""The event camera's per-pixel arithmetic, written once for every kernel.

Model of one pixel (all times in µs, intensities relative; see :mod:`plant.camera`)
------------------------------------------------------------------------------------
The pixel keeps a reference intensity ``ref`` (its memorised log intensity is ``log ref``) and
the earliest time ``ready`` at which it may fire again. It fires an ON event at the first time
``t >= ready`` with ``I(t) >= ref·gain_on`` (``gain_on = exp(C_on)``) and an OFF event at the
first ``t >= ready`` with ``I(t) <= ref·gain_off`` (``gain_off = exp(−C_off)``); an event
multiplies ``ref`` by that gain (moves the log reference by one threshold) and sets
``ready = t + refractory``. A crossing that falls inside the refractory period is, by the
*drop* rule (ESIM's), lost: the reference still moves by the threshold, nothing is emitted, so
the intensity never stays beyond a threshold for longer than an instant. By the *defer* rule
(v2e's) it is deferred to the period's end, and fires then if the intensity is still beyond the
threshold (the reference moves only with emitted events).

Between two trajectory samples the horizon angle is linear in time, so for a horizon through the
image centre ``ψ = φ − θ`` is linear in time and ``I`` is a function of ``ρ sin ψ``
(:mod:`plant.camera.scene`). Each segment is cut where ``sin ψ`` turns (ψ = π/2 + kπ); on each
piece ``I`` is monotone and a threshold crossing is found in closed form with ``asin``: crossing
times are exact, not interpolated between samples.

The helpers
-----------
A pixel is walked over pieces of time on which its intensity is either constant or monotone:
:func:`piece_event` gives its events on one piece, one at a time. What differs between the
kernels is only *when* a monotone intensity reaches a level: in closed form for a horizon through
the image centre (:func:`polar_crossing`, whose segments are cut into pieces by
:func:`segment_turns` and :func:`next_piece`), by a bracketing root search for a general line
(:func:`line_crossing`). Each kernel passes its crossing function and that function's numbers (a
tuple) to :func:`piece_event`.

Every helper but :func:`polar_event` is compiled with ``inline="always"`` (Numba inlines it into
the kernel before typing); :func:`polar_event`, the largest, is compiled once for both kernels
that call it (a cold start saves the compile of a second copy; measured, no slower). Each takes
and returns only numbers: Numba counts references to every array passed to a
function, with an atomic operation per call, which cost more than the model itself (helpers that
wrote the events into the kernel's buffers made the camera 10-25 % slower). The kernel writes
each event into its own buffers.
"""

import math

import numpy as np
from numba import njit

__all__ = ["intensity_of_distance", "deferred_event", "piece_event", "segment_turns", "next_piece", "polar_geometry",
           "polar_crossing", "line_distance", "line_crossing", "polar_source", "polar_piece_end",
           "polar_piece_geometry",
           "line_source", "line_piece_end", "line_piece_geometry", "segment_walk", "constant_walk", "walk_end",
           "segment_event", "polar_event", "line_event", "NO_GEOMETRY", "NO_LINE_GEOMETRY"]

_HALF_PI = 0.5 * math.pi
#: :func:`polar_crossing`'s numbers where none are needed (a piece of constant intensity).
NO_GEOMETRY = (0.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
#: :func:`line_crossing`'s numbers where none are needed (a walk's start, :func:`segment_walk`).
NO_LINE_GEOMETRY = (0.0,) * 12
_INV_PI = 1.0 / math.pi
#: The line kernel's root search stops once its bracket is this narrow, µs.
_TIME_TOLERANCE_US = 1e-7
#: The line kernel's root search gives up after this many steps (it converges in a few).
_MAX_ITERATIONS = 200


@njit(inline="always", error_model="numpy")
def intensity_of_distance(s, ramp_width, dark, bright):
    """Relative intensity of a pixel whose centre is at signed distance ``s`` (px) from the edge.

    The edge is a linear ramp ``ramp_width`` px wide from ``bright`` (``s <= −ramp_width/2``) to
    ``dark`` (``s >= ramp_width/2``) reflectance; for a horizon through the centre ``s = ρ sin ψ``.
    """
    c = s * (1.0 / ramp_width) + 0.5
    if c < 0.0:
        c = 0.0
    elif c > 1.0:
        c = 1.0
    return bright + (dark - bright) * c


@njit(inline="always", error_model="numpy")
def deferred_event(intensity, ref, gain_on, gain_off):
    """The deferred event a pixel of intensity ``intensity`` owes, if any.

    Returns ``(polarity, ref)``: 1 (ON) or 0 (OFF) and the reference moved by that threshold,
    or −1 and the reference unchanged when the intensity is within both thresholds.
    """
    level_on = ref * gain_on
    if intensity >= level_on:
        return 1, level_on
    level_off = ref * gain_off
    if intensity <= level_off:
        return 0, level_off
    return -1, ref


@njit(inline="always", error_model="numpy")
def _next_level(rising, ref, gain_on, gain_off, intensity1, intensity2):
    """The pixel's next level in the direction of a monotone piece's change from ``intensity1`` to ``intensity2``.

    Returns ``(level, reached, polarity, crossed_at_start)``: the level (ON's when rising, OFF's
    when falling), whether the piece reaches it, the event's polarity, and whether the piece's
    start is already at or beyond it.
    """
    if rising:
        level = ref * gain_on
        return level, not level > intensity2, 1, level <= intensity1
    level = ref * gain_off
    return level, not level < intensity2, 0, level >= intensity1


@njit(inline="always", error_model="numpy")
def piece_event(phase, t_from, t1, t2, intensity1, intensity2, ref, ready, gain_on, gain_off, drop, refractory,
                crossing, geometry):
    """The next event of a pixel on the piece ``[t1, t2)`` (``t2 > t1``) of constant or monotone intensity.

    Call first with ``phase = 0``, then with what the previous call returned, until the polarity
    is −1. Only numbers go in and out (Numba counts references to arrays passed to a function,
    which costs more than the model). ``crossing(level, t1, t2, geometry)`` gives the time in
    ``[t1, t2]`` at which a monotone intensity reaches ``level``.

    Constant intensity: only crossings already due are left; by the drop rule they all move the
    reference at ``t1`` and those while the pixel is ready fire; by the defer rule each fires when
    the pixel is ready, while the intensity is still beyond the threshold. Monotone intensity:
    first the crossings against the direction of change (only left at ``t1``), then those along
    it, each at its crossing time ("beyond the level at time t" is "its crossing time is before
    t"); by the drop rule every crossing moves the reference and those at ``t >= ready`` fire, by
    the defer rule an event fires at ``max(crossing, ready)``. A crossing at ``t2`` is left to the
    next piece (or to the pending check).

    Returns
    -------
    phase, t_from, ref, ready, t_event, polarity
        The state to pass back; the event's time (µs) and polarity (1 ON, 0 OFF; −1: no more).
    """
    if phase == 0:
        t_from = t1 if t1 > ready else ready
        phase = 1
    if intensity1 == intensity2:
        if drop:
            while True:
                polarity, ref = deferred_event(intensity1, ref, gain_on, gain_off)
                if polarity < 0:
                    return 3, t_from, ref, ready, t1, -1
                if t1 >= ready:
                    return 1, t_from, ref, t1 + refractory, t1, polarity
        if t_from < t2:
            polarity, ref = deferred_event(intensity1, ref, gain_on, gain_off)
            if polarity >= 0:
                return 1, t_from + refractory, ref, t_from + refractory, t_from, polarity
        return 3, t_from, ref, ready, t1, -1
    rising = intensity2 > intensity1
    if drop:
        while phase == 1:
            if rising:
                level = ref * gain_off
                if level < intensity1:
                    phase = 2
                    break
                polarity = 0
            else:
                level = ref * gain_on
                if level > intensity1:
                    phase = 2
                    break
                polarity = 1
            ref = level
            if t1 >= ready:
                return 1, t_from, ref, t1 + refractory, t1, polarity
        while True:
            level, reached, polarity, crossed_at_start = _next_level(rising, ref, gain_on, gain_off, intensity1,
                                                                     intensity2)
            if not reached:
                break
            if crossed_at_start:
                t_cross = t1
            else:
                t_cross = crossing(level, t1, t2, geometry)
            if t_cross >= t2:
                break
            ref = level
            if t_cross >= ready:
                return 2, t_from, ref, t_cross + refractory, t_cross, polarity
        return 3, t_from, ref, ready, t1, -1
    # A backlog against the direction of change fires while it still holds.
    if phase == 1:
        if t_from < t2:
            if rising:
                level = ref * gain_off
                backlog = not level < intensity1
                if backlog and level < intensity2:
                    backlog = not t_from > crossing(level, t1, t2, geometry)
                polarity = 0
            else:
                level = ref * gain_on
                backlog = not level > intensity1
                if backlog and level > intensity2:
                    backlog = not t_from > crossing(level, t1, t2, geometry)
                polarity = 1
            if backlog:
                return 1, t_from + refractory, level, t_from + refractory, t_from, polarity
        phase = 2
    # Events in the direction of change: at each level's crossing, or when the pixel is ready.
    if t_from < t2:
        level, reached, polarity, crossed_at_start = _next_level(rising, ref, gain_on, gain_off, intensity1, intensity2)
        if not reached:
            return 3, t_from, ref, ready, t1, -1
        if crossed_at_start:
            t_event = t_from
        else:
            t_event = crossing(level, t1, t2, geometry)
            if t_event < t_from:
                t_event = t_from
        if t_event < t2:
            return 2, t_event + refractory, level, t_event + refractory, t_event, polarity
    return 3, t_from, ref, ready, t1, -1


@njit(inline="always", error_model="numpy")
def segment_turns(ta, tb, psi_a, psi_b):
    """Where ``sin ψ`` turns (ψ = π/2 + mπ) inside a segment of a horizon through the centre.

    Returns ``(n_turns, m_first, m_step, psi_low, psi_high)``: how many candidates, the first
    ``m`` and its step in the order ψ meets them, and ψ's range (:func:`next_piece`).
    """
    if psi_b - psi_a != 0.0 and tb > ta:
        psi_low = min(psi_a, psi_b)
        psi_high = max(psi_a, psi_b)
        m_low = math.ceil((psi_low - _HALF_PI) * _INV_PI)
        m_high = math.floor((psi_high - _HALF_PI) * _INV_PI)
        if psi_b - psi_a > 0.0:
            return m_high - m_low + 1, m_low, 1, psi_low, psi_high
        return m_high - m_low + 1, m_high, -1, psi_low, psi_high
    return 0, 0, 1, 0.0, 0.0


@njit(inline="always", error_model="numpy")
def next_piece(turn, turns, ta, tb, psi_a, psi_b):
    """The end of the next monotone piece of a segment: ``(turn, t2, psi2, last)``.

    ``turns`` is :func:`segment_turns`'s tuple; ``turn`` counts the candidates used so far.
    """
    n_turns, m_first, m_step, psi_low, psi_high = turns
    while turn < n_turns:
        psi_turn = (m_first + m_step * turn) * math.pi + _HALF_PI
        turn += 1
        if psi_turn <= psi_low or psi_turn >= psi_high:
            continue
        return turn, ta + (psi_turn - psi_a) / (psi_b - psi_a) * (tb - ta), psi_turn, False
    return turn, tb, psi_b, True


@njit(inline="always", error_model="numpy")
def polar_geometry(t1, t2, psi1, psi2, rho, ramp_width, bright, inverse_span):
    """The numbers of :func:`polar_crossing` for the monotone piece from ``(t1, ψ1)`` to ``(t2, ψ2)``."""
    k = math.floor(0.5 * (psi1 + psi2) * _INV_PI + 0.5)
    sign = 1.0 if (k % 2) == 0 else -1.0
    return (psi1, k, sign, ramp_width / rho, bright, inverse_span, (t2 - t1) / (psi2 - psi1))



@njit(inline="always", error_model="numpy")
def polar_crossing(level, t1, t2, geometry):
    """When the intensity of a monotone piece of a horizon through the centre reaches ``level``.

    ``geometry = (ψ1, k, sign, scale, bright, inverse_span, t_per_psi)``: ψ at ``t1`` (rad),
    ψ within π/2 of ``kπ`` on the piece (where ``sin ψ = (−1)^k sin(ψ − kπ)`` is monotone),
    ``sign = (−1)^k``, ``scale = ramp_width / ρ``, the reflectances' ``1 / (bright − dark)`` and
    ``dt/dψ`` (µs/rad). Closed form with ``asin``, clamped to ``[t1, t2]``.
    """
    psi1, k, sign, scale, bright, inverse_span, t_per_psi = geometry
    q = ((bright - level) * inverse_span - 0.5) * scale
    if q > 1.0:
        q = 1.0
    elif q < -1.0:
        q = -1.0
    t = t1 + (k * math.pi + sign * math.asin(q) - psi1) * t_per_psi
    if t < t1:
        t = t1
    elif t > t2:
        t = t2
    return t


@njit(inline="always", error_model="numpy")
def line_distance(t, ta, theta_a, omega, r_a, q, rho, phi):
    """``s(t) = ρ sin(φ − θ(t)) − r(t)`` on a segment of a general line (θ and r linear from ``ta``)."""
    tau = t - ta
    return rho * math.sin(phi - (theta_a + omega * tau)) - (r_a + q * tau)


@njit(inline="always", error_model="numpy")
def line_crossing(level, t1, t2, geometry):
    """When the intensity of a monotone piece of a general line reaches ``level`` (safeguarded Newton).

    ``geometry = (ramp_width, bright, inverse_span, s1, s2, ta, θa, ω, ra, q, ρ, φ)``: the ramp
    and reflectances, the signed distance (px) at ``t1`` and ``t2``, and the segment's line
    (angle ``θa + ω·(t − ta)`` rad, offset ``ra + q·(t − ta)`` px) and pixel (ρ px, φ rad).
    The root of ``s(t) = s_level`` is bracketed by ``[t1, t2]`` (``s`` is monotone on the piece);
    the search starts at the secant's root and takes Newton steps with
    ``ds/dt = −ρ ω cos(φ − θ(t)) − q``, a bisection wherever a step would leave the bracket, which
    shrinks at every step; it stops once a step, or the bracket, is below :data:`_TIME_TOLERANCE_US`.
    """
    ramp_width, bright, inverse_span, s1, s2, ta, theta_a, omega, r_a, q, rho, phi = geometry
    s_level = ramp_width * ((bright - level) * inverse_span - 0.5)
    f1 = s1 - s_level
    f2 = s2 - s_level
    if f1 == 0.0:
        return t1
    if f2 == 0.0 or (f1 > 0.0) == (f2 > 0.0):
        return t2
    lo, hi = t1, t2
    f_lo = f1
    t = (t1 * f2 - t2 * f1) / (f2 - f1)
    if not (lo < t < hi):
        t = 0.5 * (lo + hi)
    for _ in range(_MAX_ITERATIONS):
        tau = t - ta
        psi = phi - (theta_a + omega * tau)
        f = rho * math.sin(psi) - (r_a + q * tau) - s_level
        if f == 0.0:
            return t
        if (f > 0.0) == (f_lo > 0.0):
            lo, f_lo = t, f
        else:
            hi = t
        if hi - lo <= _TIME_TOLERANCE_US:
            return hi
        slope = -rho * omega * math.cos(psi) - q
        step = f / slope if slope != 0.0 else math.inf
        t_next = t - step
        if not (lo < t_next < hi):
            t_next = 0.5 * (lo + hi)
        elif abs(step) <= _TIME_TOLERANCE_US:
            return t_next
        t = t_next
    return hi


# ----------------------------------------------------------------------------------------------
# Sources of pieces: how a segment is cut into monotone pieces, and each piece's crossing numbers


@njit(inline="always", error_model="numpy")
def polar_source(ta, tb, psi_a, psi_b, rho, ramp_width, dark, bright, inverse_span):
    """The pieces of a segment of a horizon through the centre, for :func:`segment_event`.

    ``ψ = φ − θ`` (rad) goes linearly from ``psi_a`` at ``ta`` to ``psi_b`` at ``tb`` (µs); the
    pixel is at radius ``rho`` (px). Its pieces end where ``sin ψ`` turns (:func:`segment_turns`).
    """
    return (ta, tb, psi_a, psi_b, rho, segment_turns(ta, tb, psi_a, psi_b), ramp_width, dark, bright, inverse_span)


@njit(inline="always", error_model="numpy")
def polar_piece_end(source, turn, t1):
    """The end of the next piece of a :func:`polar_source`: ``(turn, t2, ψ2, s2, I2, last)``."""
    ta, tb, psi_a, psi_b, rho, turns, ramp_width, dark, bright, inverse_span = source
    turn, t2, psi2, last = next_piece(turn, turns, ta, tb, psi_a, psi_b)
    distance2 = rho * math.sin(psi2)
    return turn, t2, psi2, distance2, intensity_of_distance(distance2, ramp_width, dark, bright), last


@njit(inline="always", error_model="numpy")
def polar_piece_geometry(source, t1, t2, psi1, psi2, intensity1, intensity2):
    """:func:`polar_crossing`'s numbers for the piece from ``(t1, ψ1)`` to ``(t2, ψ2)`` of a :func:`polar_source`."""
    if intensity1 == intensity2:
        return NO_GEOMETRY
    return polar_geometry(t1, t2, psi1, psi2, source[4], source[6], source[8], source[9])


@njit(inline="always", error_model="numpy")
def line_source(ta, tb, theta_a, theta_b, r_a, r_b, rho, phi, s_end, ramp_width, dark, bright, inverse_span):
    """The pieces of a segment of a general line, for :func:`segment_event`.

    The line's angle goes linearly from ``theta_a`` to ``theta_b`` (rad) and its offset from
    ``r_a`` to ``r_b`` (px) over ``[ta, tb]`` (µs, ``tb > ta``); the pixel is at ``(ρ, φ)`` (px,
    rad), its signed distance ``s_end`` (px) at ``tb``. The pieces end where ``ds/dt`` vanishes,
    ``cos(φ − θ) = −r'/(ρ θ')``: at most one root of each sign of ``acos`` (ψ spans less than 2π,
    a segment less than 90°), so at most two turns, in time order.
    """
    omega = (theta_b - theta_a) / (tb - ta)
    q = (r_b - r_a) / (tb - ta)
    n_turns = 0
    turn_first = 0.0
    turn_second = 0.0
    if omega != 0.0 and rho > 0.0:
        c = -q / (rho * omega)
        if -1.0 <= c <= 1.0:
            base = math.acos(c)
            psi_a = phi - theta_a
            psi_b = phi - theta_b
            psi_low = min(psi_a, psi_b)
            psi_high = max(psi_a, psi_b)
            for root in (base, -base):
                # the first ψ of this root's family at or above ψ's range start (the next is 2π on)
                psi_turn = root + 2.0 * math.pi * math.ceil((psi_low - root) / (2.0 * math.pi))
                if psi_low < psi_turn < psi_high:
                    t_turn = ta + (phi - psi_turn - theta_a) / omega
                    if n_turns == 0:
                        turn_first = t_turn
                    elif t_turn < turn_first:
                        turn_second = turn_first
                        turn_first = t_turn
                    else:
                        turn_second = t_turn
                    n_turns += 1
    return (ta, tb, theta_a, omega, r_a, q, rho, phi, s_end, n_turns, turn_first, turn_second, ramp_width, dark, bright,
            inverse_span)


@njit(inline="always", error_model="numpy")
def line_piece_end(source, turn, t1):
    """The end of the next piece of a :func:`line_source`: ``(turn, t2, s2, s2, I2, last)``."""
    ta, tb, theta_a, omega, r_a, q, rho, phi, s_end, n_turns, turn_first, turn_second, ramp_width, dark, bright, \
        inverse_span = source
    last = turn == n_turns
    t2 = tb if last else (turn_first if turn == 0 else turn_second)
    if t2 > tb:
        t2 = tb
    if t2 < t1:
        t2 = t1
    s2 = s_end if last else line_distance(t2, ta, theta_a, omega, r_a, q, rho, phi)
    return turn + 1, t2, s2, s2, intensity_of_distance(s2, ramp_width, dark, bright), last


@njit(inline="always", error_model="numpy")
def line_piece_geometry(source, t1, t2, s1, s2, intensity1, intensity2):
    """:func:`line_crossing`'s numbers for the piece from ``(t1, s1)`` to ``(t2, s2)`` of a :func:`line_source`."""
    ta, tb, theta_a, omega, r_a, q, rho, phi = source[0], source[1], source[2], source[3], source[4], source[5], \
        source[6], source[7]
    return (source[12], source[14], source[15], s1, s2, ta, theta_a, omega, r_a, q, rho, phi)


# ----------------------------------------------------------------------------------------------
# One pixel over one segment: its events one at a time


@njit(inline="always", error_model="numpy")
def segment_walk(ta, x_a, intensity_a, no_geometry):
    """The state of :func:`segment_event` at the start ``ta`` of a segment.

    ``x_a``: the source's position at ``ta`` (ψ for :func:`polar_source`, the signed distance for
    :func:`line_source`); ``intensity_a``: the pixel's intensity there; ``no_geometry``: a value
    of the type of the source's crossing numbers.
    """
    # (np.int64: a literal 0 would give the state a type of its own, compiled once more)
    return (np.int64(0), False, 3, ta, ta, x_a, intensity_a, ta, x_a, 0.0, intensity_a, no_geometry)


@njit(inline="always", error_model="numpy")
def constant_walk(ta, tb, intensity, no_geometry):
    """The state of :func:`segment_event` for a segment ``[ta, tb)`` of constant intensity (one piece)."""
    return (np.int64(0), True, 0, ta, ta, 0.0, intensity, tb, 0.0, 0.0, intensity, no_geometry)


@njit(inline="always", error_model="numpy")
def walk_end(walk):
    """``(intensity, s)`` at the end of a walked segment: the pixel's intensity and signed distance (px)."""
    return walk[6], walk[9]


@njit(inline="always", error_model="numpy")
def segment_event(walk, source, ref, ready, gain_on, gain_off, drop, refractory, piece_end, piece_geometry,
                  crossing):
    """The next event of a pixel in a segment, walking the segment's pieces in time order.

    Start with :func:`segment_walk` (or :func:`constant_walk`) and call with what the previous
    call returned until the polarity is −1 (then :func:`walk_end` gives the pixel's intensity at
    the segment's end). ``source`` says how the segment is cut into pieces of monotone intensity:
    ``piece_end(source, turn, t1)`` gives the next piece's end, ``piece_geometry`` the numbers of
    ``crossing`` on it (:func:`polar_source`, :func:`line_source`); each piece is walked by
    :func:`piece_event`. Only numbers go in and out.

    Returns
    -------
    walk, ref, ready, t_event, polarity
        The state to pass back, the pixel's reference and ready time (µs), the event's time (µs)
        and polarity (1 ON, 0 OFF; −1: no more in this segment).
    """
    turn, last, phase, t_from, t1, x1, intensity1, t2, x2, s2, intensity2, geometry = walk
    while True:
        if phase == 3:     # the piece is done (or none begun): on to the next
            intensity1 = intensity2
            t1 = t2
            x1 = x2
            if last:
                return ((turn, last, phase, t_from, t1, x1, intensity1, t2, x2, s2, intensity2, geometry), ref, ready,
                        t1, -1)
            turn, t2, x2, s2, intensity2, last = piece_end(source, turn, t1)
            if not t2 > t1:
                continue
            geometry = piece_geometry(source, t1, t2, x1, x2, intensity1, intensity2)
            phase = 0
            t_from = t1
        phase, t_from, ref, ready, t_event, polarity = piece_event(
            phase, t_from, t1, t2, intensity1, intensity2, ref, ready, gain_on, gain_off, drop, refractory, crossing,
            geometry)
        if polarity >= 0:
            return (turn, last, phase, t_from, t1, x1, intensity1, t2, x2, s2, intensity2, geometry), ref, ready, \
                t_event, polarity
        phase = 3


@njit(cache=True, error_model="numpy")
def polar_event(walk, source, ref, ready, gain_on, gain_off, drop, refractory):
    """:func:`segment_event` for a horizon through the centre (a :func:`polar_source`)."""
    return segment_event(walk, source, ref, ready, gain_on, gain_off, drop, refractory, polar_piece_end,
                         polar_piece_geometry, polar_crossing)


@njit(inline="always", error_model="numpy")
def line_event(walk, source, ref, ready, gain_on, gain_off, drop, refractory):
    """:func:`segment_event` for a general line (a :func:`line_source`)."""
    return segment_event(walk, source, ref, ready, gain_on, gain_off, drop, refractory, line_piece_end,
                         line_piece_geometry, line_crossing)
