"""The event camera: determinism, noise, polarity, geometry, analytic counts, the command line."""

import math

import numpy as np
import pytest

from plant.angles import wrap_full
from plant.camera import CameraParameters, EventCamera, main, record_spinning_disk, spinning_disk_angle_deg
from plant.errors import ParameterError
from plant.events import EVENT_DTYPE
from plant.camera.scene import DiskScene


def run_in_calls(camera, t_us, angle_deg, boundaries):
    """Feed the trajectory in calls that end at the sample indices ``boundaries``."""
    chunks, start = [], 0
    for stop in list(boundaries) + [len(t_us) - 1]:
        if stop > start:
            chunks.append(camera.events_until(t_us[start:stop + 1], angle_deg[start:stop + 1]))
            start = stop
    return np.concatenate(chunks)


@pytest.fixture(scope="module")
def fast_recording():
    """0.2 s of the disk at 1200 °/s, the default sensor with v2e's deferral, without noise, after 50 ms spin-up."""
    params = CameraParameters(leak_rate_hz=0.0, shot_noise_rate_hz=0.0, refractory_rule="defer")
    return record_spinning_disk(1200.0, 0.2, seed=0, params=params, spin_up_s=0.05)


# ----------------------------------------------------------------------------------------------
# Parameters


def test_thresholds_are_drawn_per_pixel_from_the_seed():
    camera = EventCamera(seed=1)
    on, off = camera.threshold_on, camera.threshold_off
    assert on.shape == off.shape == (180, 240)
    # 43,200 draws of N(0.2, 0.03): standard error of the mean 1.4e-4; tolerance 1e-3 (7 SE).
    assert abs(on.mean() - 0.2) < 1e-3 and abs(off.mean() - 0.2) < 1e-3
    assert abs(on.std() - 0.03) < 1e-3 and abs(off.std() - 0.03) < 1e-3
    assert np.array_equal(on, EventCamera(seed=1).threshold_on)
    assert not np.array_equal(on, EventCamera(seed=2).threshold_on)
    assert not np.array_equal(on, off)


@pytest.mark.parametrize("field, value", [
    ("width", 0), ("height", 2.5), ("threshold_on_mean", 0.0), ("threshold_sigma", -0.1),
    ("refractory_period_us", -1.0), ("leak_rate_hz", math.inf), ("readout_rate_eps", 0.0),
    ("refractory_rule", "hold"),
])
def test_bad_parameters_are_refused_with_name_and_value(field, value):
    with pytest.raises(ParameterError, match=rf"CameraParameters\.{field}.*{value!r}"):
        CameraParameters(**{field: value})


def test_bad_trajectories_are_refused():
    camera = EventCamera()
    with pytest.raises(ParameterError, match="increase strictly"):
        camera.events_until([0, 10, 10], [0, 1, 2])
    with pytest.raises(ParameterError, match="less than 180°"):
        camera.events_until([0, 10], [0, 180])
    camera.events_until([0, 10], [0, 1])
    with pytest.raises(ParameterError, match="camera's time 10.0 µs"):
        camera.events_until([20, 30], [1, 2])


# ----------------------------------------------------------------------------------------------
# Determinism across chunking


def test_chunked_and_one_shot_give_the_same_events():
    """With noise and the read-out limit on: one call, 1 ms calls and irregular calls agree."""
    t_us = np.arange(0, 60_001, 1000)
    angle = wrap_full(170.0 + 900.0 * t_us * 1e-6 + 10.0 * np.sin(t_us / 7000.0))
    params = CameraParameters(leak_rate_hz=50.0, shot_noise_rate_hz=20.0, readout_rate_eps=2e6)
    one_shot = EventCamera(params, seed=7).events_until(t_us, angle)
    per_ms = run_in_calls(EventCamera(params, seed=7), t_us, angle, range(1, len(t_us)))
    irregular = run_in_calls(EventCamera(params, seed=7), t_us, angle, [3, 4, 17, 40, 41, 59])
    assert len(one_shot) > 50_000
    assert np.array_equal(one_shot, per_ms)
    assert np.array_equal(one_shot, irregular)
    other_seed = EventCamera(params, seed=8).events_until(t_us, angle)
    assert not np.array_equal(one_shot, other_seed)


def test_events_are_sorted_within_the_interval_and_of_the_project_dtype(fast_recording):
    events, angle_t_us, angle_deg = fast_recording
    assert events.dtype == EVENT_DTYPE
    assert np.all(np.diff(events["t"]) >= 0)
    assert events["t"][0] >= 0 and events["t"][-1] < 200_000
    assert np.all((events["x"] >= 0) & (events["x"] < 240) & (events["y"] >= 0) & (events["y"] < 180))
    assert np.array_equal(angle_t_us, np.arange(0, 200_001, 1000))
    assert np.allclose(angle_deg, wrap_full(1.2 * np.arange(201)))


# ----------------------------------------------------------------------------------------------
# Noise


def test_a_still_scene_without_noise_gives_no_events():
    camera = EventCamera(CameraParameters().without_noise())
    assert len(camera.events_until(np.arange(0, 1_000_001, 1000), np.full(1001, 33.0))) == 0


def test_a_still_scene_gives_noise_at_the_configured_rate():
    params = CameraParameters(leak_rate_hz=0.3, shot_noise_rate_hz=0.2)
    camera = EventCamera(params, seed=11)
    duration_s = 2.0
    events = camera.events_until([0, 2_000_000], [-60.0, -60.0])
    n_leak, n_shot = 43_200 * 0.3 * duration_s, 43_200 * 0.2 * duration_s
    expected = n_leak + n_shot
    # Poisson counts: tolerance 5 standard deviations.
    assert abs(len(events) - expected) < 5 * math.sqrt(expected)
    n_off = np.count_nonzero(events["p"] == 0)      # only shot noise is OFF, half of it
    assert abs(n_off - n_shot / 2) < 5 * math.sqrt(n_shot / 2)
    # Spread evenly over the sensor and the time: each quarter within 5 standard deviations.
    for column in (events["x"] < 120, events["y"] < 90, events["t"] < 1_000_000):
        assert abs(np.count_nonzero(column) - len(events) / 2) < 5 * math.sqrt(len(events) / 4)


# ----------------------------------------------------------------------------------------------
# Signal: polarity, geometry, counts


def test_polarity_follows_brightening_and_darkening(fast_recording):
    """ON where the pixel is brighter than 30 ms before, OFF where darker.

    30 ms covers the passage of the edge and the longest deferred backlog (a pixel with a 0.075
    threshold, 4 standard deviations low, fires 28 events 0.5 ms apart); the edge comes back only
    after 150 ms.
    """
    events, _, _ = fast_recording
    scene = DiskScene()
    rho, _ = scene.polar_coordinates(events["x"], events["y"])
    far = rho > 30          # the edge's passage takes < 2 ms there
    e = events[far]
    now = scene.intensity(spinning_disk_angle_deg(1200.0, e["t"]), e["x"], e["y"])
    before = scene.intensity(spinning_disk_angle_deg(1200.0, e["t"] - 30_000), e["x"], e["y"])
    changed = now != before
    # All but noise events (about 4 per 0.2 s at the default rates) fall where the pixel changed.
    assert np.count_nonzero(~changed) < 20
    brighter = now > before
    assert np.array_equal(e["p"][changed] == 1, brighter[changed])
    assert 0.45 < np.mean(e["p"]) < 0.55


def test_events_lie_on_the_horizon_line_without_refractory_period():
    """With no refractory period every event fires while the edge covers the pixel."""
    params = CameraParameters(refractory_period_us=0.0).without_noise()
    t_us = np.arange(0, 50_001, 1000)
    events = EventCamera(params).events_until(t_us, spinning_disk_angle_deg(1200.0, t_us))
    distance = DiskScene().signed_distance(spinning_disk_angle_deg(1200.0, events["t"]), events["x"], events["y"])
    # Ramp half-width 0.5 px, plus the edge's motion within the 1 µs tick (< 0.004 px).
    assert np.max(np.abs(distance)) <= 0.505
    assert len(events) > 100_000


def test_deferred_events_trail_the_horizon_by_at_most_the_backlog(fast_recording):
    """With the 0.5 ms refractory period a pixel's ~10 events follow the edge within ~6 ms."""
    events, _, _ = fast_recording
    scene = DiskScene()
    rho, phi = scene.polar_coordinates(events["x"], events["y"])
    horizon = np.deg2rad(spinning_disk_angle_deg(1200.0, events["t"]))
    lag = np.mod(horizon - phi, math.pi)          # how far the edge has gone past the pixel
    lag = np.where(lag > math.pi / 2, lag - math.pi, lag)
    edge_half_width = np.arcsin(np.minimum(1.0, 0.5 / np.maximum(rho, 0.5)))
    # Largest backlog: ln(8)/min threshold events, 0.5 ms apart, at 1200 °/s.
    max_backlog_deg = math.ceil(math.log(8) / 0.05) * 0.5e-3 * 1200.0
    signal = rho > 5
    behind = lag[signal] - edge_half_width[signal]
    ahead = -lag[signal] - edge_half_width[signal]
    assert np.all(ahead <= 1e-3)
    assert np.all(behind <= math.radians(max_backlog_deg))
    # Most events fire while the edge still covers the pixel or just after it.
    assert np.mean(behind < math.radians(2.0)) > 0.5


def test_one_passage_gives_floor_of_contrast_over_threshold_events():
    """With deferral, each pixel the edge sweeps once emits floor(ln(R_bright/R_dark)/C) events of one polarity."""
    params = CameraParameters(refractory_rule="defer").without_noise()
    camera = EventCamera(params, seed=2)
    t_us = np.arange(0, 400_001, 1000)
    # 10° -> 160° in 300 ms, then 100 ms still (the deferred backlogs drain).
    angle = np.where(t_us < 300_000, 10.0 + 150.0 * t_us / 300_000, 160.0)
    events = camera.events_until(t_us, angle)
    scene = camera.scene
    x, y = np.meshgrid(np.arange(240), np.arange(180))
    rho, phi = scene.polar_coordinates(x, y)
    axial = np.rad2deg(np.mod(phi, math.pi))
    swept_once = (rho > 3) & (axial > 15) & (axial < 155)
    counts = np.zeros((2, 180, 240), dtype=int)
    np.add.at(counts, (events["p"], events["y"], events["x"]), 1)
    start_bright = scene.intensity(10.0, x, y) == scene.bright_reflectance
    contrast = math.log(scene.bright_reflectance / scene.dark_reflectance)
    expected_off = np.floor(contrast / camera.threshold_off)
    expected_on = np.floor(contrast / camera.threshold_on)
    darkening = swept_once & start_bright
    brightening = swept_once & ~start_bright
    assert darkening.sum() > 15_000 and brightening.sum() > 15_000
    assert np.array_equal(counts[0][darkening], expected_off[darkening])
    assert np.all(counts[1][darkening] == 0)
    assert np.array_equal(counts[1][brightening], expected_on[brightening])
    assert np.all(counts[0][brightening] == 0)
    untouched = (rho > 3) & ((axial < 5) | (axial > 165))
    assert counts[:, untouched].sum() == 0


def test_the_drop_rule_fires_once_per_passage_shorter_than_the_refractory_period():
    """ESIM's rule: the crossings after the first fall in the refractory period and are lost.

    At 1200 °/s (20.9 rad/s) the 1-px edge ramp passes a pixel at radius ρ in 1/(ρ·ω): 0.48 ms at
    ρ = 100 px, less than the 500 µs refractory period, so each such pixel fires exactly once per
    passage, and its reference still follows the whole contrast.
    """
    params = CameraParameters().without_noise()
    assert params.refractory_rule == "drop"
    camera = EventCamera(params, seed=2)
    t_us = np.arange(0, 120_001, 1000)
    angle = np.where(t_us < 100_000, spinning_disk_angle_deg(1200.0, t_us), spinning_disk_angle_deg(1200.0, 100_000))
    events = camera.events_until(t_us, angle)             # 10° -> 130°, then 20 ms still
    x, y = np.meshgrid(np.arange(240), np.arange(180))
    rho, phi = camera.scene.polar_coordinates(x, y)
    axial = np.rad2deg(np.mod(phi, math.pi))
    swept_once = (rho > 100) & (axial > 5) & (axial < 115)
    counts = np.zeros((180, 240), dtype=int)
    np.add.at(counts, (events["y"], events["x"]), 1)
    assert swept_once.sum() > 1000
    assert np.all(counts[swept_once] == 1)
    # The reference followed the dropped crossings: within one threshold of the final intensity.
    final = camera.scene.log_intensity(120.0, x, y)
    gap = final - camera.reference_log_intensity
    assert np.all((gap[swept_once] < camera.threshold_on[swept_once])
                  & (gap[swept_once] > -camera.threshold_off[swept_once]))
    # Deferral keeps every crossing: ln 8 / 0.2 ≈ 10 events per pixel instead.
    deferred = EventCamera(CameraParameters(refractory_rule="defer").without_noise(), seed=2).events_until(t_us, angle)
    assert len(deferred) > 5 * len(events)


def test_a_jump_fires_at_the_start_of_the_call():
    """An angle that jumps between calls fires the jumped pixels at the new call's first time."""
    params = CameraParameters(refractory_period_us=0.0).without_noise()
    camera = EventCamera(params, seed=1)
    assert len(camera.events_until([0, 1000], [0.0, 0.0])) == 0
    events = camera.events_until([1000, 2000], [20.0, 20.0])
    assert len(events) > 1000
    assert np.all(events["t"] == 1000)


def test_read_out_limit_delays_but_never_drops():
    params = CameraParameters(readout_rate_eps=1e6, leak_rate_hz=0.0, shot_noise_rate_hz=0.0)
    t_us = np.arange(0, 30_001, 1000)
    angle = spinning_disk_angle_deg(1200.0, t_us)
    limited = EventCamera(params, seed=0)
    unlimited = EventCamera(params.without_noise(), seed=0)
    a = limited.events_until(t_us, angle)
    b = unlimited.events_until(t_us, angle)
    # The limited stream is never faster than 1 event/µs (so at most 1 + 1 per tick with rounding).
    _, per_tick = np.unique(a["t"], return_counts=True)
    assert per_tick.max() <= 2 and per_tick.max() < np.unique(b["t"], return_counts=True)[1].max()
    assert len(a) < len(b)
    # Once the scene stops, the queue drains: the same events, later or at the same time.
    tail_t = np.arange(30_000, 130_001, 1000)
    a = np.concatenate([a, limited.events_until(tail_t, np.full(len(tail_t), angle[-1]))])
    b = np.concatenate([b, unlimited.events_until(tail_t, np.full(len(tail_t), angle[-1]))])
    assert len(a) == len(b)
    # FIFO: the k-th event leaves no earlier than the k-th event of the unlimited sensor.
    assert np.all(a["t"] >= b["t"])


def test_larger_sensors_work_and_cost_follows_events():
    params = CameraParameters(width=640, height=480, refractory_rule="defer").without_noise()
    t_us = np.arange(0, 40_001, 1000)
    angle = spinning_disk_angle_deg(1200.0, np.minimum(t_us, 20_000))   # 20 ms turning, 20 ms still
    events = EventCamera(params).events_until(t_us, angle)
    assert events["x"].max() < 640 and events["y"].max() < 480
    counts = np.zeros((480, 640), dtype=int)
    np.add.at(counts, (events["y"], events["x"]), 1)
    # About ten events per pixel the edge swept (ln 8 / 0.2), as on the 240×180 sensor.
    assert 8 < len(events) / np.count_nonzero(counts) < 12


# ----------------------------------------------------------------------------------------------
# Command line


def test_command_line_writes_events_and_truth(tmp_path, capsys):
    from plant.event_io import read_events

    out = tmp_path / "disk.npz"
    plot = tmp_path / "disk.png"
    assert main(["--speed", "600", "--duration", "0.02", "--out", str(out), "--seed", "3", "--plot", str(plot)]) == 0
    recording = read_events(out)
    reference, angle_t_us, angle_deg = record_spinning_disk(600.0, 0.02, seed=3)
    assert np.array_equal(recording.events, reference)
    assert np.array_equal(recording.angle_t_us, angle_t_us)
    assert np.allclose(recording.angle_deg, angle_deg)
    assert (recording.width, recording.height) == (240, 180)
    assert plot.stat().st_size > 1000


@pytest.mark.parametrize("argv, fragment", [
    (["--speed", "100", "--duration", "-1", "--out", "x.npz"], "--duration"),
    (["--speed", "1e9", "--duration", "1", "--out", "x.npz"], "--speed"),
    (["--speed", "100", "--duration", "1", "--out", "x.csv"], "extension"),
    (["--speed", "fast", "--duration", "1", "--out", "x.npz"], "--speed"),
    (["--duration", "1", "--out", "x.npz"], "--speed"),
])
def test_command_line_bad_input_gives_one_error_line_and_exit_code_2(argv, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = main(argv)
    except SystemExit as stop:
        code = stop.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and fragment in err[0]
    assert not (tmp_path / "x.npz").exists()


_WITHOUT_JIT_SCRIPT = """
import json, sys
import numpy as np
sys.path.insert(0, {tests!r})
from test_camera_reference import brute_force_events, camera_events_on_patch, patch, trajectory_constant_speed
from plant.camera import CameraParameters, EventCamera
camera = EventCamera(CameraParameters(width=24, height=18).without_noise(), seed=1)
xs, ys = patch(16, 2, size=4)
t_us, angle = trajectory_constant_speed(1000.0, 20.0, 30_000)
result = camera_events_on_patch(camera, t_us, angle, xs, ys)
print(json.dumps({{" ".join(map(str, key)): value for key, value in result.items()}}))
"""


def test_the_uncompiled_kernel_gives_the_compiled_events():
    """Without Numba (here: NUMBA_DISABLE_JIT) the same code runs as Python, with the same events."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_camera_reference import camera_events_on_patch, patch, trajectory_constant_speed

    script = _WITHOUT_JIT_SCRIPT.format(tests=str(Path(__file__).parent))
    environment = dict(os.environ, NUMBA_DISABLE_JIT="1")
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=environment,
                               timeout=300, check=True)
    interpreted = {tuple(map(int, key.split())): value for key, value in json.loads(completed.stdout).items()}
    camera = EventCamera(CameraParameters(width=24, height=18).without_noise(), seed=1)
    xs, ys = patch(16, 2, size=4)
    t_us, angle = trajectory_constant_speed(1000.0, 20.0, 30_000)
    compiled = camera_events_on_patch(camera, t_us, angle, xs, ys)
    assert sum(map(len, compiled.values())) > 50
    assert set(compiled) == set(interpreted)
    for key, times in compiled.items():
        # Same counts; times equal up to the last bit of the two math libraries (1 µs tick).
        assert len(interpreted[key]) == len(times)
        assert np.max(np.abs(np.asarray(interpreted[key]) - np.asarray(times))) <= 1
