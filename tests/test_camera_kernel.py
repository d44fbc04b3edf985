"""The camera's compiled kernels against plain reference implementations.

The kernels (:mod:`plant.camera`'s ``kernel_*``, ``ordering``, ``bands``, ``readout``) are written
for speed: a counting sort on the µs tick, hand-written binary searches, a one-pass merge of signal
and noise through the read-out bus, and event buffers grown once per segment. Each is checked here against the obvious NumPy or Python
formulation; all comparisons are exact (the same floating-point operations, or integers).
"""

import math

import numpy as np
import pytest

from plant.camera import bands, kernel_one_pass, kernel_segments, ordering, readout, step
from plant.camera import pixel as camera_pixel
from plant.camera import CameraParameters, EventCamera, spinning_disk_angle_deg
from plant.events import EVENT_DTYPE


def reference_tick_order(t):
    """Stable order of events by µs tick (NumPy's stable sort)."""
    return np.argsort(np.floor(t), kind="stable")


@pytest.mark.parametrize("case", ["dense", "sparse", "ordered", "one tick", "single"])
def test_sort_by_tick_is_numpys_stable_sort_on_the_tick(case):
    rng = np.random.default_rng(11)
    n = {"dense": 3000, "sparse": 40, "ordered": 500, "one tick": 30, "single": 1}[case]
    if case == "dense":        # ~1000 ticks for 3000 events: the counting sort
        t = 5000.0 + rng.random(n) * 1000.0
    elif case == "sparse":     # far more ticks than events: the merge sort
        t = rng.random(n) * 1e7
    elif case == "ordered":
        t = np.sort(rng.random(n) * 300.0)
    else:
        t = 77.0 + rng.random(n) * 0.999
    # Padding on both sides must stay untouched.
    lo, hi = 3, 3 + n
    padded_t = np.concatenate(([-1.0, -2.0, -3.0], t, [9e9, 8e9]))
    pixel = np.arange(len(padded_t), dtype=np.int64) * 7
    polarity = (np.arange(len(padded_t)) % 2).astype(np.int8)
    order = reference_tick_order(t) + lo
    expected_t = padded_t.copy()
    expected_t[lo:hi] = padded_t[order]
    expected_pixel = pixel.copy()
    expected_pixel[lo:hi] = pixel[order]
    expected_p = polarity.copy()
    expected_p[lo:hi] = polarity[order]
    ordering.sort_by_tick(padded_t, pixel, polarity, lo, hi)
    assert np.array_equal(padded_t, expected_t)
    assert np.array_equal(pixel, expected_pixel)
    assert np.array_equal(polarity, expected_p)


def test_binary_searches_are_numpys_searchsorted():
    rng = np.random.default_rng(12)
    a = np.sort(np.round(rng.random(200) * 50.0, 1))   # many repeated values
    for value in list(a[::7]) + [-1.0, 0.0, 25.05, 50.0, 60.0]:
        for lo, hi in ((0, 200), (13, 150), (40, 40)):
            assert bands.search_left(a, lo, hi, value) == lo + np.searchsorted(a[lo:hi], value, side="left")
            assert bands.search_right(a, lo, hi, value) == lo + np.searchsorted(a[lo:hi], value, side="right")


def reference_finish(signal, noise, t_start, t_end, queue, bus_last, bus_interval):
    """The read-out bus in plain Python: the events that leave before ``t_end``, and the queue.

    ``signal`` and ``noise`` are lists of ``(time, code, polarity)``; the signal is ordered by
    tick, the noise by time. Within a tick the noise goes first, then the signal in its order.
    """
    arriving = [(math.floor(t), 0, k, t, code, p) for k, (t, code, p) in enumerate(noise) if t_start <= t < t_end]
    arriving += [(math.floor(t), 1, k, t, code, p) for k, (t, code, p) in enumerate(signal)]
    arriving.sort()
    served = list(queue)
    previous = bus_last
    for *_, arrival, code, p in arriving:
        previous = max(arrival, previous + bus_interval)
        served.append((previous, code, p))
    split = next((k for k, event in enumerate(served) if event[0] >= t_end), len(served))
    out = [(code & 0xFFFF, code >> 16, math.floor(o), p) for o, code, p in served[:split]]
    return out, served[split:], previous


@pytest.mark.parametrize("bus_interval", [0.0, 0.3, 2.5])
def test_finish_serialises_like_the_plain_bus(bus_interval):
    rng = np.random.default_rng(13)
    t_start, t_end = 2000.0, 3000.0
    signal_t = np.sort(np.floor(t_start + rng.random(600) * 1000.0)) + rng.random(600) * 0.999
    signal = [(float(t), int(readout.pixel_code(rng.integers(240), rng.integers(180))), int(rng.integers(2)))
              for t in signal_t]
    signal.sort(key=lambda event: math.floor(event[0]))      # ordered by tick, not within a tick
    noise_t = np.sort(1500.0 + rng.random(80) * 2000.0)      # extends beyond the call on both sides
    noise_t[10] = noise_t[11] = math.floor(noise_t[12]) + 0.25   # noise sharing a tick
    noise_t.sort()
    noise = [(float(t), int(readout.pixel_code(rng.integers(240), rng.integers(180))), int(rng.integers(2)))
             for t in noise_t]
    queue = [(1999.5 + 0.4 * k, int(readout.pixel_code(k, 3)), k % 2) for k in range(5)] if bus_interval else []
    bus_last = queue[-1][0] if queue else -math.inf

    expected_out, expected_queue, expected_last = reference_finish(signal, noise, t_start, t_end, queue,
                                                                   bus_last, bus_interval)
    columns = lambda events, dtypes: [np.array([e[k] for e in events], dtype=d) for k, d in enumerate(dtypes)]
    s_t, s_code, s_p = columns(signal, (np.float64, np.int64, np.int8))
    n_t, n_code, n_p = columns(noise, (np.float64, np.int64, np.int8))
    q_t, q_code, q_p = columns(queue, (np.float64, np.int64, np.int8)) if queue else (
        np.empty(0), np.empty(0, np.int64), np.empty(0, np.int8))
    spare = 50   # the signal buffers are longer than their events
    s_t, s_code, s_p = (np.concatenate((a, np.zeros(spare, a.dtype))) for a in (s_t, s_code, s_p))
    out = np.zeros(len(signal) + len(noise) + len(queue), dtype=EVENT_DTYPE)
    n_out, new_q_t, new_q_code, new_q_p, last = readout.finish(
        s_t, s_code, s_p, len(signal), n_t, n_code, n_p, t_start, q_t, q_code, q_p, bus_last, bus_interval,
        t_end, out)

    assert [tuple(int(v) for v in e) for e in out[:n_out]] == expected_out
    assert list(zip(new_q_t.tolist(), new_q_code.tolist(), new_q_p.tolist())) == expected_queue
    assert last == expected_last
    if bus_interval == 2.5:   # saturated: 400 µs can serve at most 401 of the ~650 events
        assert len(expected_queue) > 200
    if bus_interval == 0.0:
        assert not expected_queue and len(expected_out) == len(signal) + sum(t_start <= e[0] < t_end for e in noise)


def test_grown_event_buffers_give_the_same_events():
    """Buffers far too small at the start are grown without changing an event (both kernels)."""
    t_us = np.linspace(-20_000.0, 30_000.0, 1001)             # 50 µs samples: the one-pass kernel runs
    angle = spinning_disk_angle_deg(1500.0, t_us)
    params = CameraParameters(refractory_period_us=0.0)   # no refractory bound: the largest reservations
    roomy = EventCamera(params, seed=2)
    cramped = EventCamera(params, seed=2)                  # the one-pass kernel, one-event buffers each call
    cramped_by_segment = EventCamera(params, seed=2)       # the segment-by-segment kernel
    cramped_by_segment._one_pass = False
    cramped_by_segment._buffer_t = np.empty(1)
    cramped_by_segment._buffer_pixel = np.empty(1, np.int64)
    cramped_by_segment._buffer_p = np.empty(1, np.int8)
    capacity = step.STEP_FLOATS.index("buffer_capacity")
    expected, got, got_by_segment = [], [], []
    for k in range(0, 1000, 200):
        expected.append(roomy.events_until(t_us[k:k + 201], angle[k:k + 201]))
        cramped._floats[capacity] = 1.0
        got.append(cramped.events_until(t_us[k:k + 201], angle[k:k + 201]))
        got_by_segment.append(cramped_by_segment.events_until(t_us[k:k + 201], angle[k:k + 201]))
    assert cramped._floats[step.STEP_FLOATS.index("by_segment")] == 0.0
    expected = np.concatenate(expected)
    assert len(expected) > 100_000
    assert np.array_equal(np.concatenate(got), expected)
    assert np.array_equal(np.concatenate(got_by_segment), expected)


def test_the_state_rows_start_cache_lines_and_hold_the_model():
    camera = EventCamera(CameraParameters(width=40, height=30), seed=3)
    state = camera._state
    assert state.shape == (40 * 30, len(kernel_segments.STATE_COLUMNS)) and state.ctypes.data % 64 == 0
    columns = {name: state[:, k] for k, name in enumerate(kernel_segments.STATE_COLUMNS)}
    image = camera._band_pixels
    # The threshold gains are the per-pixel thresholds, in band order.
    assert np.array_equal(columns["gain_on"], np.exp(camera.threshold_on.ravel()[image]))
    assert np.array_equal(columns["gain_off"], np.exp(-camera.threshold_off.ravel()[image]))
    # Pixel codes carry the image position.
    codes = camera._band_codes
    assert np.array_equal(codes & 0xFFFF, image % 40) and np.array_equal(codes >> 16, image // 40)


# ----------------------------------------------------------------------------------------------
# The one-pass kernel against the segment-by-segment one


def tracking_trajectory(seed, duration_ms, samples_per_ms, rate_deg_s=60.0, jitter_deg=0.02, start_deg=-3.0):
    """A drone following the disk: slow relative motion (a drift and a wobble) with jitter.

    Starts near 0°, where the bands' angle ranges wrap around (0° ≡ 180° for a line).
    """
    rng = np.random.default_rng(seed)
    n = duration_ms * samples_per_ms
    t_us = np.rint(np.linspace(0.0, duration_ms * 1000.0, n + 1))
    angle = start_deg + rate_deg_s * t_us * 1e-6 + 2.0 * np.sin(t_us * 2e-5) + rng.normal(0.0, jitter_deg, n + 1)
    return t_us, angle


def run_both_kernels(params, seed, calls):
    """The events of both kernels over the same calls: (one-pass, segment-by-segment), each a list per call."""
    one_pass = EventCamera(params, seed=seed)
    by_segment = EventCamera(params, seed=seed)
    by_segment._one_pass = False
    return ([one_pass.events_until(t, a) for t, a in calls], [by_segment.events_until(t, a) for t, a in calls])


def split_calls(t_us, angle, samples_per_call):
    return [(t_us[k:k + samples_per_call + 1], angle[k:k + samples_per_call + 1])
            for k in range(0, len(t_us) - 1, samples_per_call)]


ONE_PASS_CASES = {
    # name: (parameters, seed, calls)
    "tracking, 1 ms calls of 21 samples": (CameraParameters(), 3,
                                           lambda: split_calls(*tracking_trajectory(1, 150, 20), 20)),
    "tracking, 100 ms calls": (CameraParameters(), 4, lambda: split_calls(*tracking_trajectory(2, 150, 20), 2000)),
    "tracking, fractional times, fast jitter": (
        CameraParameters().without_noise(), 5,
        lambda: split_calls(np.linspace(0.0, 80_000.0, 1601) + np.r_[0.0, np.random.default_rng(6).uniform(
            -10.0, 10.0, 1599), 0.0], tracking_trajectory(7, 80, 20, rate_deg_s=300.0, jitter_deg=0.4)[1], 20)),
    "1200 deg/s, 1 ms calls of 21 samples": (
        CameraParameters(), 8, lambda: split_calls(np.rint(np.linspace(-10_000.0, 40_000.0, 1001)),
                                                   spinning_disk_angle_deg(1200.0, np.linspace(-10_000.0, 40_000.0,
                                                                                               1001)), 20)),
    "-900 deg/s, 100 ms call, saturated read-out": (
        CameraParameters(readout_rate_eps=2e5), 9,
        lambda: split_calls(np.arange(0.0, 60_001.0, 1000.0), spinning_disk_angle_deg(-900.0, np.arange(
            0.0, 60_001.0, 1000.0)), 60)),
    "jumps between calls": (
        CameraParameters().without_noise(), 10,
        lambda: [(t, a + (5.0 if k % 7 == 3 else 0.0)) for k, (t, a) in enumerate(split_calls(
            *tracking_trajectory(11, 60, 20), 20))]),
}


@pytest.mark.parametrize("rule", ["drop", "defer"])
@pytest.mark.parametrize("case", sorted(ONE_PASS_CASES))
def test_the_one_pass_kernel_gives_the_segment_by_segment_events(case, rule):
    """Every event (x, y, t, p) and its order, call by call: exact equality."""
    params, seed, make_calls = ONE_PASS_CASES[case]
    params = CameraParameters(**{**params.__dict__, "refractory_rule": rule})
    one_pass, by_segment = run_both_kernels(params, seed, make_calls())
    assert sum(map(len, by_segment)) > 1000
    assert [len(events) for events in one_pass] == [len(events) for events in by_segment]
    assert np.array_equal(np.concatenate(one_pass), np.concatenate(by_segment))


def test_order_events_is_a_stable_sort_on_segment_tick_and_key():
    rng = np.random.default_rng(14)
    for n, n_seg, span in ((300, 21, 1000.0), (2000, 3, 3000.0), (200, 2, 1e7), (1, 1, 10.0)):
        seg = np.sort(rng.integers(0, n_seg, n))
        t = seg * span / n_seg + rng.random(n) * span / n_seg
        t[rng.random(n) < 0.3] = np.floor(t[0])      # many events sharing ticks
        t = np.maximum(t, seg * span / n_seg)
        code = np.zeros((n + 5, 3), dtype=np.int64)
        code[:n, 1] = seg
        code[:n, 2] = rng.integers(0, 8, n) + (rng.random(n) < 0.5) * (1 << 62)
        gen = rng.permutation(n)
        t, code[:n] = t[gen], code[:n][gen]
        expected = np.lexsort((code[:n, 2], np.floor(t), code[:n, 1]))
        assert np.array_equal(ordering.order_events(np.r_[t, np.zeros(5)], code, n, n_seg), expected)


def test_safe_intervals_keep_the_intensity_between_the_levels_and_are_tight():
    """Sampled densely, the kernel's intensity stays strictly between the levels on the interval."""
    rng = np.random.default_rng(15)
    width, dark, bright = 1.0, 0.1, 0.8
    tight = 0
    for trial in range(300):
        rho = rng.uniform(0.0, 150.0) if trial % 10 else rng.uniform(0.0, 1.0)
        theta = rng.uniform(-50.0, 50.0)
        if trial % 2:    # anywhere
            phi = rng.uniform(-math.pi, math.pi)
        else:            # on the edge's ramp (|s| < 1/2 px), where the pixels fire
            offset = max(-1.0, min(1.0, rng.uniform(-0.5, 0.5) / max(rho, 1e-9)))
            phi = theta + rng.integers(-2, 3) * math.pi + math.asin(offset)
        psi = phi - theta
        s = rho * math.sin(psi)
        intensity = camera_pixel.intensity_of_distance(s, width, dark, bright)
        # a reference one or two thresholds from the present intensity, as after events
        ref = intensity * math.exp(rng.choice([-1, 0, 1]) * 0.2 + rng.uniform(-0.19, 0.19))
        level_on, level_off = ref * math.exp(0.2), ref * math.exp(-0.2)
        down, up = kernel_one_pass._safe_reach(s, psi, rho, level_on, level_off, width, bright, 1.0 / (bright - dark))
        if down < 0.0:   # empty: only when the pixel is at (within 1e-6 of) a level or beyond
            assert not level_off * (1 + 1e-6) < intensity < level_on * (1 - 1e-6), trial
            continue
        thetas = theta + np.linspace(-min(down, 1.0), min(up, 1.0), 20001)
        values = np.array([camera_pixel.intensity_of_distance(rho * math.sin(phi - x), width, dark, bright)
                           for x in thetas])
        assert np.all((values > level_off) & (values < level_on)), trial
        # Tight where it matters (on the edge): at least 90 % of the true reach up (sampled), or
        # the bound's cap of 1/ρ (the horizon moves far less than that per 1 ms call).
        if 1.0 < rho and abs(s) < 0.5 and up < 0.99 / rho:
            beyond = theta + up + np.linspace(0.0, up + 1.0 / rho, 20001)
            outside = np.array([not level_off < camera_pixel.intensity_of_distance(rho * math.sin(phi - x), width, dark,
                                                                              bright) < level_on for x in beyond])
            if outside.any():
                true_reach = beyond[np.argmax(outside)] - theta
                assert up >= 0.9 * true_reach, (trial, up, true_reach)
                tight += 1
    assert tight > 20


def test_noise_events_are_the_numpy_formulation():
    rng = np.random.default_rng(16)
    for n_leak, n_shot in ((40, 0), (37, 3), (0, 2)):
        n = n_leak + n_shot
        pixel = rng.integers(0, 240 * 180, n)
        uniform = rng.random(n)
        shot = rng.integers(0, 2, n_shot)
        arrival = 7 * 10_000 + uniform * 10_000
        polarity = np.concatenate((np.ones(n_leak, dtype=np.int8), shot.astype(np.int8)))
        order = np.argsort(arrival, kind="stable")
        code = readout.pixel_code(pixel % 240, pixel // 240)
        got = readout.noise_events(pixel, uniform, shot, n_leak, 240, 70_000.0, 10_000.0)
        for a, b in zip(got, (arrival[order], code[order], polarity[order])):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("rule", ["drop", "defer"])
def test_switching_between_the_kernels_gives_the_segment_by_segment_events(rule):
    """Fast and slow phases make the camera switch kernels both ways; no event changes."""
    params = CameraParameters(refractory_rule=rule, readout_rate_eps=3e6)
    t_fast = np.arange(0.0, 40_001.0, 1000.0)                         # 1 ms samples at 1200 °/s
    a_fast = spinning_disk_angle_deg(1200.0, t_fast)
    t_slow, a_slow = tracking_trajectory(17, 40, 20, start_deg=0.0)    # 21 samples per 1 ms call
    calls = []
    for phase in range(4):
        offset_t = phase * 80_000.0
        offset_a = calls[-1][1][-1] if calls else 0.0
        calls += [(t + offset_t, a + offset_a) for t, a in split_calls(t_fast, a_fast, 1)]
        offset_a = calls[-1][1][-1]
        calls += [(t + offset_t + 40_000.0, a - a_slow[0] + offset_a) for t, a in split_calls(t_slow, a_slow, 20)]
    camera = EventCamera(params, seed=12)
    by_segment = EventCamera(params, seed=12)
    by_segment._one_pass = False
    mode = step.STEP_FLOATS.index("by_segment")
    modes, got, expected = [], [], []
    for t, a in calls:
        got.append(camera.events_until(t, a))
        expected.append(by_segment.events_until(t, a))
        modes.append(camera._floats[mode])
    switches = np.count_nonzero(np.diff(modes))
    assert switches >= 6 and modes[-1] == 0.0      # both ways, several times
    assert sum(map(len, expected)) > 10_000
    assert [len(e) for e in got] == [len(e) for e in expected]
    assert np.array_equal(np.concatenate(got), np.concatenate(expected))


def test_the_general_line_kernel_finds_the_pixels_near_the_line_as_a_scan_of_every_pixel():
    """The band search (a range of columns per row) gives exactly the pixels a test of every pixel
    gives, in image order, merged with the pending ones: lines of every slope (horizontal,
    vertical, off the sensor), swings from none to large."""
    from plant.camera import kernel_line

    camera = EventCamera(CameraParameters(width=64, height=48), seed=0, horizon_through_centre=False)
    line = camera._line
    u, v, rho = line["u"], line["v"], line["rho"]
    rng = np.random.default_rng(5)
    half_ramp = 0.5
    cases = [(0.0, 0.0, 0.0, 0.0), (0.5 * math.pi, 3.0, 0.0, 0.0), (math.pi, -10.0, 1e-3, 0.2), (1e-14, 5.0, 0.0, 0.1),
             (2.0, 80.0, 0.0, 0.0)]
    cases += [(rng.uniform(-4, 4), rng.uniform(-30, 30), rng.choice([0.0, rng.uniform(0, 0.05)]),
               rng.choice([0.0, rng.uniform(0, 2)])) for _ in range(200)]
    for theta0, r0, swing_theta, swing_r in cases:
        pending = np.sort(rng.choice(u.size, size=rng.integers(0, 6), replace=False)).astype(np.int64)
        s0 = v * math.cos(theta0) - u * math.sin(theta0) - r0
        near = np.abs(s0) - (rho * swing_theta + swing_r) <= half_ramp + 1e-9
        near[pending] = True
        visits = np.zeros(u.size, dtype=np.int64)
        n = kernel_line._pixels_to_visit(theta0, r0, swing_theta, swing_r, half_ramp, u, v, rho, pending,
                                         len(pending), visits, line["sensor"])
        assert np.array_equal(visits[:n], np.flatnonzero(near)), (theta0, r0, swing_theta, swing_r)
