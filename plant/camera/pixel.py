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

Every helper is compiled with ``inline="always"`` (Numba inlines it into the kernel before
typing) and takes and returns only numbers: Numba counts references to every array passed to a
function, with an atomic operation per call, which cost more than the model itself (helpers that
wrote the events into the kernel's buffers made the camera 10-25 % slower). The kernel writes
each event into its own buffers.
"""

import math

from numba import njit

__all__ = ["intensity_of_distance", "deferred_event", "piece_event", "segment_turns",
           "next_piece", "polar_geometry", "polar_crossing", "line_distance", "line_crossing"]

_HALF_PI = 0.5 * math.pi
#: :func:`polar_crossing`'s numbers where none are needed (a piece of constant intensity).
NO_GEOMETRY = (0.0, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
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
            if rising:
                level = ref * gain_on
                if level > intensity2:
                    break
                polarity = 1
                crossed_at_start = level <= intensity1
            else:
                level = ref * gain_off
                if level < intensity2:
                    break
                polarity = 0
                crossed_at_start = level >= intensity1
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
        if rising:
            level = ref * gain_on
            if level > intensity2:
                return 3, t_from, ref, ready, t1, -1
            polarity = 1
            crossed_at_start = level <= intensity1
        else:
            level = ref * gain_off
            if level < intensity2:
                return 3, t_from, ref, ready, t1, -1
            polarity = 0
            crossed_at_start = level >= intensity1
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
    """When the intensity of a monotone piece of a general line reaches ``level`` (Illinois method).

    ``geometry = (ramp_width, bright, inverse_span, s1, s2, ta, θa, ω, ra, q, ρ, φ)``: the ramp
    and reflectances, the signed distance (px) at ``t1`` and ``t2``, and the segment's line
    (angle ``θa + ω·(t − ta)`` rad, offset ``ra + q·(t − ta)`` px) and pixel (ρ px, φ rad).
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
    f_lo, f_hi = f1, f2
    side = 0
    for _ in range(_MAX_ITERATIONS):
        if hi - lo <= _TIME_TOLERANCE_US:
            break
        t = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (lo < t < hi):
            t = 0.5 * (lo + hi)
        f = line_distance(t, ta, theta_a, omega, r_a, q, rho, phi) - s_level
        if f == 0.0:
            return t
        if (f > 0.0) == (f_lo > 0.0):
            lo, f_lo = t, f
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = t, f
            if side == 1:
                f_lo *= 0.5
            side = 1
    return hi
