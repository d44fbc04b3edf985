"""The event camera against a brute-force reference of the same pixel model.

The reference samples the scene every 1 µs on a small patch and applies the plain threshold rule
(an event when the log intensity is one threshold beyond the pixel's reference and the pixel is out
of its refractory period; the event moves the reference by one threshold), with the camera's own
per-pixel thresholds and refractory period and no noise. The camera computes exact crossing
times; the reference sees them at the next microsecond, so per-pixel event counts must agree
exactly and timestamps within 5 µs (the issue's tolerance).
"""

import math

import numpy as np
import pytest

from plant.camera import CameraParameters, EventCamera

#: Timestamp tolerance of the comparison, µs (the issue's).
TIMESTAMP_TOLERANCE_US = 5


def brute_force_events(scene, xs, ys, threshold_on, threshold_off, refractory_us, t_us, angle_deg,
                       rule="drop", substeps=1, offset_px=None):
    """Events of the pixels ``(xs, ys)`` by the plain threshold rule, sampled every 1 µs.

    Parameters
    ----------
    scene : plant.camera.scene.DiskScene
    xs, ys : numpy.ndarray
        Pixel columns and rows.
    threshold_on, threshold_off : numpy.ndarray
        The pixels' thresholds, log units.
    refractory_us : float
        Refractory period, µs: a pixel may fire at a sample ``t`` only if ``t − t_last >= refractory``.
    rule : {"drop", "defer"}
        ``"drop"`` (ESIM): a crossing seen while the pixel is refractory moves the reference and
        emits nothing. ``"defer"`` (v2e): it waits, and fires when the pixel is ready if still due.
    substeps : int
        Samples per µs (the scene is sampled every ``1/substeps`` µs; events are stamped with the
        µs tick at or after the sample that sees them).
    t_us, angle_deg : numpy.ndarray
        The trajectory: the angle is linear between these samples.
    offset_px : numpy.ndarray, optional
        The horizon's offset from the image centre at ``t_us`` (px), linear in between.

    Returns
    -------
    dict
        ``(x, y, p) -> list of timestamps``.
    """
    times = np.arange(int(t_us[0]) * substeps, int(t_us[-1]) * substeps) / substeps
    angles = np.interp(times, t_us, angle_deg)
    offsets = 0.0 if offset_px is None else np.interp(times, t_us, offset_px)[:, None]
    log_intensity = scene.log_intensity(angles[:, None], xs[None, :], ys[None, :], offsets)
    reference = log_intensity[0].copy()
    last = np.full(len(xs), -np.inf)
    events = {}
    for k in range(1, len(times)):
        t = times[k]
        stamp = int(math.ceil(t))
        while True:
            ready = (t - last) >= refractory_us
            difference = log_intensity[k] - reference
            crossed_on = difference >= threshold_on
            crossed_off = difference <= -threshold_off
            on = ready & crossed_on
            off = ready & crossed_off
            if rule == "drop":
                # crossings of refractory pixels: the reference follows, no event
                held = ~ready & (crossed_on | crossed_off)
                reference = reference + (held & crossed_on) * threshold_on - (held & crossed_off) * threshold_off
            elif not (on.any() or off.any()):
                break
            if not (on.any() or off.any() or (rule == "drop" and held.any())):
                break
            for i in np.flatnonzero(on):
                events.setdefault((xs[i], ys[i], 1), []).append(stamp)
            for i in np.flatnonzero(off):
                events.setdefault((xs[i], ys[i], 0), []).append(stamp)
            reference = reference + on * threshold_on - off * threshold_off
            last = np.where(on | off, t, last)
            if refractory_us > 0 and rule == "defer":
                break
    return events


def camera_events_on_patch(camera, t_us, angle_deg, xs, ys, call_us=1000, offset_px=None):
    """Run the camera over the trajectory (calls of ``call_us``) and keep the patch's events."""
    chunks = []
    for start in range(0, len(t_us) - 1, call_us // int(t_us[1] - t_us[0])):
        stop = min(start + call_us // int(t_us[1] - t_us[0]), len(t_us) - 1)
        if offset_px is None:
            chunks.append(camera.events_until(t_us[start:stop + 1], angle_deg[start:stop + 1]))
        else:
            chunks.append(camera.events_until(t_us[start:stop + 1], angle_deg[start:stop + 1],
                                              offset_px[start:stop + 1]))
    events = np.concatenate(chunks)
    on_patch = np.isin(events["x"], np.unique(xs)) & np.isin(events["y"], np.unique(ys))
    result = {}
    for event in events[on_patch]:
        result.setdefault((int(event["x"]), int(event["y"]), int(event["p"])), []).append(int(event["t"]))
    return result


def patch(x0, y0, size=8):
    """Columns and rows of a ``size``×``size`` patch with its top-left corner at ``(x0, y0)``."""
    x, y = np.meshgrid(np.arange(x0, x0 + size), np.arange(y0, y0 + size))
    return x.ravel(), y.ravel()


def compare(reference, camera):
    """Assert equal per-pixel, per-polarity counts and timestamps within the tolerance."""
    assert set(reference) == set(camera), "pixels/polarities with events differ"
    worst = 0
    for key, times in reference.items():
        assert len(camera[key]) == len(times), f"pixel {key}: {len(camera[key])} events, reference {len(times)}"
        worst = max(worst, int(np.max(np.abs(np.asarray(camera[key]) - np.asarray(times)))))
    assert worst <= TIMESTAMP_TOLERANCE_US, f"largest timestamp difference {worst} µs"
    return worst


def trajectory_constant_speed(speed_deg_s, angle0_deg, duration_us, step_us=1000):
    """Samples every ``step_us`` of a constant-speed horizon, starting at t = 0."""
    t_us = np.arange(0, duration_us + 1, step_us)
    return t_us, angle0_deg + speed_deg_s * t_us * 1e-6


@pytest.fixture(scope="module")
def reference_params():
    # Noise off and no read-out limit: the reference models the deterministic pixel only.
    return CameraParameters().without_noise()


def with_rule(params, rule, **changes):
    """``params`` with the refractory rule ``rule`` (and further changes)."""
    return CameraParameters(**{**params.__dict__, "refractory_rule": rule, **changes})


@pytest.mark.parametrize("rule", ["drop", "defer"])
@pytest.mark.parametrize("refractory_us", [500.0, 0.0])
def test_matches_brute_force_at_1000_deg_s(reference_params, refractory_us, rule):
    """8×8 pixels about 63 px from the centre, the horizon sweeping over them at 1000 °/s."""
    camera = EventCamera(with_rule(reference_params, rule, refractory_period_us=refractory_us), seed=3)
    xs, ys = patch(175, 60)            # φ ≈ 28°, ρ ≈ 63 px
    t_us, angle = trajectory_constant_speed(1000.0, 15.0, 30_000)
    camera_result = camera_events_on_patch(camera, t_us, angle, xs, ys)
    reference = brute_force_events(camera.scene, xs, ys, camera.threshold_on[ys, xs], camera.threshold_off[ys, xs],
                                   refractory_us, t_us, angle, rule=rule)
    n_events = sum(len(v) for v in reference.values())
    if rule == "defer" or refractory_us == 0:
        # Every pixel is crossed once: about ln(8)/0.2 ≈ 10 events each, none lost.
        assert n_events >= 64 * 7
    else:
        # The edge crosses a pixel in about 0.9 ms: one event, 500 µs blind, one more.
        assert 64 <= n_events <= 64 * 3
    compare(reference, camera_result)


@pytest.mark.parametrize("rule", ["drop", "defer"])
def test_matches_brute_force_near_the_centre(reference_params, rule):
    """Pixels 0.7-5.7 px from the centre, where the edge turns slowly across a pixel."""
    camera = EventCamera(with_rule(reference_params, rule), seed=4)
    xs, ys = patch(116, 86)
    t_us, angle = trajectory_constant_speed(1000.0, 10.0, 120_000)
    camera_result = camera_events_on_patch(camera, t_us, angle, xs, ys, call_us=7000)
    reference = brute_force_events(camera.scene, xs, ys, camera.threshold_on[ys, xs], camera.threshold_off[ys, xs],
                                   reference_params.refractory_period_us, t_us, angle, rule=rule)
    assert sum(len(v) for v in reference.values()) > 300
    compare(reference, camera_result)


@pytest.mark.parametrize("rule", ["drop", "defer"])
def test_matches_brute_force_when_the_horizon_turns_back(reference_params, rule):
    """The horizon swings back and forth over the patch (as under closed-loop control)."""
    camera = EventCamera(with_rule(reference_params, rule), seed=5)
    xs, ys = patch(175, 60)
    t_us = np.arange(0, 40_001, 1000)
    angle = 28.0 + 8.0 * np.sin(2 * math.pi * t_us / 9000.0) + 2.0 * np.sin(2 * math.pi * t_us / 2300.0)
    camera_result = camera_events_on_patch(camera, t_us, angle, xs, ys)
    reference = brute_force_events(camera.scene, xs, ys, camera.threshold_on[ys, xs], camera.threshold_off[ys, xs],
                                   reference_params.refractory_period_us, t_us, angle, rule=rule)
    assert sum(len(v) for v in reference.values()) > (1000 if rule == "defer" else 300)
    compare(reference, camera_result)


# --- a horizon that does not cross the image centre (the misaligned rig) -----------------------


def _line_camera(params, seed):
    return EventCamera(params, seed=seed, horizon_through_centre=False)


@pytest.mark.parametrize("rule", ["drop", "defer"])
def test_general_line_matches_brute_force_when_the_horizon_moves_in_angle_and_offset(reference_params, rule):
    """The horizon swings in θ and shifts in r at once (a misaligned disk axis: both at the
    rotation frequency, plus a faster wobble), over a patch 60 px from the centre."""
    camera = _line_camera(with_rule(reference_params, rule), seed=6)
    xs, ys = patch(160, 40)
    t_us = np.arange(0, 40_001, 1000)
    angle = 46.0 + 6.0 * np.sin(2 * math.pi * t_us / 11000.0)
    offset = 8.0 * np.sin(2 * math.pi * t_us / 17000.0) + 1.5 * np.sin(2 * math.pi * t_us / 2900.0)
    camera_result = camera_events_on_patch(camera, t_us, angle, xs, ys, offset_px=offset)
    reference = brute_force_events(camera.scene, xs, ys, camera.threshold_on[ys, xs], camera.threshold_off[ys, xs],
                                   reference_params.refractory_period_us, t_us, angle, rule=rule, offset_px=offset)
    assert sum(len(v) for v in reference.values()) > 300
    compare(reference, camera_result)


def test_general_line_matches_brute_force_when_the_line_only_translates(reference_params):
    """θ fixed, r sweeping back and forth over the patch (no turning of the angle at all)."""
    camera = _line_camera(with_rule(reference_params, "defer", refractory_period_us=0.0), seed=7)
    xs, ys = patch(100, 20)
    t_us = np.arange(0, 30_001, 1000)
    angle = np.full(t_us.shape, 10.0)
    offset = 65.0 + 12.0 * np.sin(2 * math.pi * t_us / 13000.0)
    camera_result = camera_events_on_patch(camera, t_us, angle, xs, ys, offset_px=offset)
    reference = brute_force_events(camera.scene, xs, ys, camera.threshold_on[ys, xs], camera.threshold_off[ys, xs],
                                   0.0, t_us, angle, rule="defer", offset_px=offset)
    assert sum(len(v) for v in reference.values()) > 300
    compare(reference, camera_result)


def test_general_line_crossing_times_are_exact_for_a_translating_edge(reference_params):
    """A horizontal line (θ = 0) moving up at 1 px/ms past the pixel row 10.5 px above the centre:
    ``s = v − r(t)``, so the level of each threshold is met when ``r = v − s_level``, at a
    time known in closed form; each event's timestamp is its floor."""
    params = with_rule(reference_params, "defer", refractory_period_us=0.0)
    camera = _line_camera(params, seed=8)
    scene = camera.scene
    t_us = np.arange(0.0, 4001.0, 1000.0)
    offset = 8.0 + t_us / 1000.0         # r from 8 to 12 px: the edge passes v = 10.5 px
    angle = np.zeros(t_us.shape)
    x, y = 50, 79                        # v = cy − y = 89.5 − 79 = 10.5 px
    events = np.concatenate([camera.events_until(t_us[k:k + 2], angle[k:k + 2], offset[k:k + 2])
                             for k in range(len(t_us) - 1)])
    mine = events[(events["x"] == x) & (events["y"] == y)]
    # the pixel starts on the dark side (s = 2.5 px) and ends on the bright one: ON events, the
    # k-th at the intensity dark · exp(k C_on)
    assert len(mine) >= 8 and np.all(mine["p"] == 1)
    levels = scene.dark_reflectance * np.exp(camera.threshold_on[y, x] * np.arange(1, len(mine) + 1))
    s_level = ((scene.bright_reflectance - levels) / (scene.bright_reflectance - scene.dark_reflectance) - 0.5)
    times = (10.5 - s_level - 8.0) * 1000.0
    assert np.array_equal(mine["t"], np.floor(times).astype(np.int64))


@pytest.mark.parametrize("rule", ["drop", "defer"])
def test_general_line_through_the_centre_gives_the_coaxial_cameras_events(reference_params, rule):
    """With zero offset the general kernel gives the coaxial kernels' events (sorted, noise off),
    through a jump, a swing back and fast sweeps cut into segments."""
    params = with_rule(reference_params, rule)
    coaxial, general = EventCamera(params, seed=9), _line_camera(params, seed=9)
    t_us = np.arange(0, 60_001, 50)
    angle = 20.0 + 40.0 * np.sin(2 * math.pi * t_us / 37_000.0) + 400.0 * t_us / 60_000.0
    angle[600:] += 25.0                  # a jump at 30 ms
    results = []
    for camera in (coaxial, general):
        chunks = [camera.events_until(t_us[k:k + 21], angle[k:k + 21]) for k in range(0, len(t_us) - 1, 20)]
        results.append(np.sort(np.concatenate(chunks), order=["t", "x", "y", "p"]))
    assert len(results[0]) > 20_000
    assert np.array_equal(results[0], results[1])


def test_coaxial_camera_refuses_an_offset(reference_params):
    from plant.errors import ParameterError

    with pytest.raises(ParameterError, match="offset_px"):
        EventCamera(reference_params).events_until(np.array([0.0, 1000.0]), np.zeros(2), np.ones(2))


def test_general_line_chunked_and_one_shot_give_the_same_events():
    """With noise and the read-out limit on: one call, 1 ms calls and uneven calls at sample
    points give the same events, bit for bit (as the coaxial camera)."""
    params = CameraParameters(leak_rate_hz=20.0, shot_noise_rate_hz=5.0, readout_rate_eps=2e6)
    t_us = np.arange(0, 50_001, 50)
    angle = 10.0 + 300.0 * t_us * 1e-6 + 3.0 * np.sin(2 * math.pi * t_us / 7000.0)
    offset = 4.0 * np.sin(2 * math.pi * t_us / 23_000.0)
    one_shot = _line_camera(params, 11).events_until(t_us, angle, offset)
    camera = _line_camera(params, 11)
    per_ms = np.concatenate([camera.events_until(t_us[k:k + 21], angle[k:k + 21], offset[k:k + 21])
                             for k in range(0, len(t_us) - 1, 20)])
    cuts = [0, 7, 300, 301, 640, len(t_us) - 1]
    camera = _line_camera(params, 11)
    uneven = np.concatenate([camera.events_until(t_us[a:b + 1], angle[a:b + 1], offset[a:b + 1])
                             for a, b in zip(cuts[:-1], cuts[1:])])
    assert len(one_shot) > 10_000
    assert np.array_equal(one_shot, per_ms) and np.array_equal(one_shot, uneven)
