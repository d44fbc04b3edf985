"""The starvation diagnostics of the closed loop (models.loop.starvation), on inputs whose rates are known."""

import math

import numpy as np
import pytest

import closed_loop_standins as standins
from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, run_closed_loop
from models.loop.starvation import (EventStepCounter, count_events_per_step, evidence_age_ms, hough_activity_from_rates,
                               starvation_summary)
from plant.events import make_events
from plant.camera.scene import DiskScene

CENTRE = DiskScene().centre_xy  # (119.5, 89.5)


def _pixel_at(angle_deg, along_px, across_px):
    """The pixel nearest to the point ``along_px`` along the horizon of ``angle_deg`` and
    ``across_px`` off it (screen axes: u right, v up; pixel rows go down)."""
    theta = math.radians(angle_deg)
    u = along_px * math.cos(theta) - across_px * math.sin(theta)
    v = along_px * math.sin(theta) + across_px * math.cos(theta)
    return int(round(CENTRE[0] + u)), int(round(CENTRE[1] - v))


class KnownRateCamera:
    """In each 50 µs step s (events at 50·s − 25 µs, which enter at step s): 2 events in even steps
    (1 on the horizon, 1 30 px off it), 6 in odd steps (4 on, 2 off). The horizon is the seen
    angle at the event's time, linear between the loop's samples."""

    def events_until(self, t_us, angle_deg):
        t_us = np.asarray(t_us, dtype=float)
        first = math.ceil((t_us[0] + 25) / 50)
        steps = np.arange(first, math.ceil((t_us[-1] + 25) / 50))
        steps = steps[50 * steps - 25 < t_us[-1]]
        xs, ys, ts = [], [], []
        for s in steps:
            t = 50 * s - 25
            angle = float(np.interp(t, t_us, angle_deg))
            n_on, n_off = (4, 2) if s % 2 else (1, 1)
            for i in range(n_on):
                xs_i, ys_i = _pixel_at(angle, 10.0 + 15.0 * i, 0.0)
                xs.append(xs_i), ys.append(ys_i), ts.append(t)
            for i in range(n_off):
                xs_i, ys_i = _pixel_at(angle, 5.0 * i, 30.0)
                xs.append(xs_i), ys.append(ys_i), ts.append(t)
        return make_events(xs, ys, ts, np.ones(len(ts)))


def test_counter_takes_each_event_to_its_step_and_measures_its_distance_at_its_time():
    """Samples at 0 and 1000 µs: the horizon turns from 0° to 90°. At 500 µs it is at 45°: a pixel
    on the 45° diagonal through the centre is on it, one on the 0° line 40 px out is 28 px off."""
    x_on, y_on = _pixel_at(45.0, 30.0, 0.0)  # 0.5 px from the exact diagonal at most
    x_off, y_off = _pixel_at(0.0, 40.0, 0.0)
    events = make_events([x_on, x_off, x_on, x_on], [y_on, y_off, y_on, y_on], [500, 500, 501, 1000], [1, 1, 1, 1])
    counts = np.zeros(30, dtype=np.int32)
    counts_on = np.zeros(30, dtype=np.int32)
    outside = count_events_per_step(events, np.array([0.0, 1000.0]), np.array([0.0, 90.0]), np.zeros(2),
                                    np.array([CENTRE[0], CENTRE[1], 2.0, 50.0, 0.0]), counts, counts_on)
    assert outside == 0
    # steps ceil(t/50): 500 -> 10, 501 -> 11, 1000 -> 20
    assert counts[10] == 2 and counts[11] == 1 and counts[20] == 1 and counts.sum() == 4
    # at 501 µs the line is at 45.09°: 30 px out that is 0.05 px; at 1000 µs it is at 90°: 21 px off
    assert counts_on[10] == 1 and counts_on[11] == 1 and counts_on[20] == 0


def test_loop_reports_the_known_event_rate_on_and_off_the_horizon():
    """The drone held still, the disk at 100 °/s, the KnownRateCamera: events per step 2 or 6 in equal
    numbers (percentiles 10/50/90: 2, 4, 6), on the horizon 1 or 4 (1, 2.5, 4); the seen horizon
    turns at exactly 100 °/s."""
    config = ClosedLoopConfig(path="cpu", kp=0.0, kd=0.0, disk=DiskSpec(speed_deg_s=100.0), duration_s=0.2)
    parts = standins.standin_parts(config, vision="cpu")
    parts.camera = KnownRateCamera()
    result = run_closed_loop(config, parts=parts)
    counts = result.diagnostics["events_per_step"]
    assert counts.sum() == result.n_events == 4 * 20 * config.n_ticks  # steps 1 .. 4000, 4 on average
    assert counts[0] == 0
    summary = starvation_summary(result, 0.1)
    assert summary["events_per_step"] == {"p10": 2.0, "p50": 4.0, "p90": 6.0,
                                          "on_horizon": {"p10": 1.0, "p50": 2.5, "p90": 4.0}}
    speed = summary["relative_speed_deg_s"]
    assert speed == pytest.approx({"p10": 100.0, "p50": 100.0, "p90": 100.0}, rel=1e-9)
    # the stand-in estimator does not say which updates measured: None, with the reason
    assert summary["hough_active_fraction"] is None and summary["stale_fraction"] is None
    assert "measurement" in summary["diagnostics_notes"]["hough_active_fraction"]


def test_hough_activity_per_tick_from_the_per_step_rates():
    """Active steps 5, 25 and 26 of 3 ticks (60 steps): per tick the active steps of the millisecond
    before, the last active step before the tick, and its age."""
    rate = np.zeros(60)
    rate[[5, 25, 26]] = 1.0
    active, last = hough_activity_from_rates(rate, 3)
    assert active.tolist() == [0, 1, 2]
    assert last.tolist() == [-1, 5, 26]
    age = evidence_age_ms(last, 3)
    assert math.isinf(age[0])
    assert age[1] == pytest.approx((20 - 6) * 0.05) and age[2] == pytest.approx((40 - 27) * 0.05)


def _fast_still_run(path):
    from models.engine.fast_vision import run_closed_loop_fast

    config = ClosedLoopConfig(path=path, disk=DiskSpec(speed_deg_s=0.0, spin_up_s=0.0), duration_s=0.2, seed=3)
    return run_closed_loop_fast(config)


@pytest.mark.parametrize("path", ["snn", "cpu"])
def test_still_disk_starves_both_visions(path):
    """Disk and drone at rest: only the camera's noise (leak 0.1 Hz + shot 0.001 Hz per pixel,
    43,200 pixels: 0.22 events per step on average) reaches the vision, far below the Hough
    threshold (21 events): the layer never fires, every tick is stale, the image does not move."""
    result = _fast_still_run(path)
    summary = starvation_summary(result, 0.1)
    assert summary["hough_active_fraction"] == 0.0
    assert summary["stale_fraction"] == 1.0
    assert summary["relative_speed_deg_s"]["p90"] == pytest.approx(0.0, abs=1e-6)
    mean_rate = result.diagnostics["events_per_step"][2001:].mean()
    assert mean_rate == pytest.approx(43200 * 0.101 * 50e-6, rel=0.25)  # 0.22 per step, Poisson over 2000 steps
    assert summary["events_per_step"]["p90"] <= 1.0


def test_cpu_vision_on_a_turning_disk_measures_every_update():
    """The drone held still, the disk at 400 °/s: every 1 ms update of the CPU Hough finds the line
    (hough_active_fraction 1) and no estimate is older than 5 ms (stale_fraction 0)."""
    from models.engine.fast_vision import run_closed_loop_fast

    config = ClosedLoopConfig(path="cpu", kp=0.0, kd=0.0, disk=DiskSpec(speed_deg_s=400.0, spin_up_s=0.0),
                              duration_s=0.2, seed=1)
    summary = starvation_summary(run_closed_loop_fast(config), 0.1)
    assert summary["hough_active_fraction"] == 1.0
    assert summary["stale_fraction"] == 0.0
    assert summary["relative_speed_deg_s"]["p50"] == pytest.approx(400.0, rel=1e-6)


def test_counter_for_a_camera_uses_its_scenes_centre():
    from plant.camera import EventCamera

    counter = EventStepCounter.for_camera(3, EventCamera())
    assert (counter.cx, counter.cy) == CENTRE
    assert len(counter.counts) == 61


def test_kernel_counts_the_hough_layers_active_steps_as_its_spikes_show():
    """A horizon at 1200 °/s for 50 ms (sparse: 0.3 M events/s) through the compiled network with the
    Hough layer monitored: the kernel's two counters equal the distinct steps of its spikes and
    the last of them."""
    from horizon_events import constant_speed, rotating_horizon_events
    from models.engine.fast_vision import FastHoughNetwork, estimate_angles_fast

    events, _, _ = rotating_horizon_events(constant_speed(1200.0, 10.0), 0.05, 240, 180, seed=4)
    network = FastHoughNetwork(240, 180, monitor_layers=("hough",))
    estimate_angles_fast(events, 240, 180, network=network)
    _, steps = network.layer_spikes("hough")
    assert 0 < len(np.unique(steps)) < network.current_step
    assert network.executor.watched_active_steps == len(np.unique(steps))
    assert network.executor.watched_last_step == steps.max()
    network.reset()
    assert network.executor.watched_active_steps == 0 and network.executor.watched_last_step == -1


def test_counter_on_a_misaligned_rig_measures_the_distance_from_its_general_line():
    """A camera tilted by β = 3° about the body's x axis, disk and drone at 0°: the pinhole sees the
    horizon at θ = 0 shifted by r = f tan β = 10.43 px (f = 199.1 px). Ten events on that line
    count as on the horizon for its counter, ten on the centre line do not (10 px off); the
    coaxial camera's counter says the opposite."""
    from plant.camera import CameraParameters, EventCamera
    from plant.disk import ConstantSpeedDisk
    from plant.disturbances import CameraOnMisalignedRig, RigDisturbances

    d = RigDisturbances(misalignment_on=True, camera_tilt_deg=3.0, disk_axis_offset_mm=0.0, disk_axis_tilt_deg=0.0,
                        camera_offset_mm=0.0)
    camera = CameraOnMisalignedRig(EventCamera(CameraParameters().without_noise(), horizon_through_centre=False),
                                   ConstantSpeedDisk(0.0), d.rig_geometry())
    t_us, seen = np.array([0.0, 1000.0]), np.zeros(2)
    theta, offset = camera.horizon_line(t_us, seen)
    expected_r = d.focal_length_px * math.tan(math.radians(3.0))
    np.testing.assert_allclose(theta, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(offset), expected_r, rtol=1e-9)
    xs = list(range(20, 220, 20))
    row_line = int(round(CENTRE[1] - offset[0]))  # v = cy − y = r
    row_centre = int(round(CENTRE[1] + 0.4))
    events = make_events(xs + xs, [row_line] * 10 + [row_centre] * 10, [500] * 20, np.ones(20))
    misaligned = EventStepCounter.for_camera(2, camera)
    assert misaligned.horizon_line is not None
    misaligned.add(events, t_us, seen)
    coaxial = EventStepCounter.for_camera(2, EventCamera())
    assert coaxial.horizon_line is None
    coaxial.add(events, t_us, seen)
    assert misaligned.counts.sum() == coaxial.counts.sum() == 20
    assert misaligned.counts_on.sum() == 10 and misaligned.counts_on[10] == 10
    assert coaxial.counts_on.sum() == 10
    # the same events, shifted onto the centre row, are what the coaxial counter took
    assert int(round(CENTRE[1] - offset[0])) != row_centre


def test_counter_of_a_vibrating_camera_follows_its_line():
    """A vibrating mount (coaxial axes) also sees the pinhole's line: the counter asks the camera."""
    from plant.camera import CameraParameters, EventCamera
    from plant.disk import ConstantSpeedDisk
    from plant.disturbances import CameraOnMisalignedRig, RigDisturbances

    d = RigDisturbances(vibration_on=True)
    camera = CameraOnMisalignedRig(EventCamera(CameraParameters().without_noise(), horizon_through_centre=False),
                                   ConstantSpeedDisk(0.0), d.rig_geometry(), vibration=d)
    counter = EventStepCounter.for_camera(2, camera)
    t_us = np.arange(0.0, 1001.0, 50.0)
    seen = np.full(t_us.shape, 10.0)
    theta, offset = counter.horizon_line(t_us, seen)
    rotation, _, _ = camera.mount_motion(t_us)
    # the mount turns with the drone: the seen angle is disk − (roll + δ)
    assert np.ptp(theta) > 0 and np.abs(theta - (10.0 - rotation)).max() < 1e-3 * np.abs(rotation).max()
    # asked again for the same samples, the camera gives its kept answer
    again = camera.horizon_line(t_us, seen.copy())
    assert again[0] is theta and again[1] is offset
