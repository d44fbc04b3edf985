"""The closed loop's shortcuts change no number (models.loop.runner).

With the project's dual-copter, disks and encoders the loop takes shortcuts: the disk's angle at a
tick as a float, the camera's samples from the sub-step grid a block at a time, the encoders read
after the run, the dual-copter stepped into one buffer. Wrapped in a proxy whose type the loop does
not know, the same objects take the loop's general path, one call per tick as before. Each test
runs both and demands the same bits (tolerance 0) in every trace, count and latency, and in every
sample handed to the camera.
"""

import math

import numpy as np
import pytest

import closed_loop_standins as standins
from models.loop.closed_loop import (ClosedLoopConfig, CpuVisionPath, DiskSpec, EncoderFeedbackPath, LoopParts,
                                     PdControllerAdapter, SetPoint, run_closed_loop)
from models.loop.runner import _DiskOnSubstepGrid, _Loop
from models.control.controller_cpu import CpuPD
from plant.angles import wrap_axial, wrap_axial_float, wrap_full, wrap_full_float
from plant.dualcopter import DualCopter
from plant.encoders import Encoder


class Opaque:
    """Forwards every attribute to the object inside; its type hides the object's from the loop."""

    def __init__(self, inner):
        self._inner = inner

    def __getattr__(self, name):
        return getattr(self._inner, name)


class RecordingCamera(standins.AngleCodingCamera):
    """The angle-coding camera that keeps a copy of every trajectory it is given."""

    def __init__(self):
        super().__init__(period_us=50)
        self.inputs = []

    def events_until(self, t_us, angle_deg):
        self.inputs.append((np.array(t_us, dtype=float), np.array(angle_deg, dtype=float)))
        return super().events_until(t_us, angle_deg)


def _parts(config, opaque):
    drone = DualCopter(extra_mass_kg=config.extra_mass_kg, roll0_deg=config.roll0_deg,
                       rate0_deg_s=config.rate0_deg_s)
    disk = config.disk.build()
    drone_encoder, disk_encoder = Encoder(seed=1), Encoder(seed=2)
    if opaque:
        drone, disk, drone_encoder, disk_encoder = (Opaque(o) for o in (drone, disk, drone_encoder, disk_encoder))
    if config.path == "encoder":
        camera, vision = None, EncoderFeedbackPath(drone, drone_encoder, disk)
    else:
        camera = RecordingCamera()
        vision = CpuVisionPath(standins.DecodingEstimator(), usb_latency_us=4000, processing_us=1000)
    kp, kd = config.gains
    return LoopParts(drone=drone, disk=disk, drone_encoder=drone_encoder, disk_encoder=disk_encoder,
                     camera=camera, vision=vision, controller=PdControllerAdapter(CpuPD(kp=kp, kd=kd)))


CASES = {
    # the spin-up of the wheel to 1200 °/s; the DMA read-out splits each millisecond at 50 µs
    "snn_wheel_dma": ClosedLoopConfig(path="snn", disk=DiskSpec(speed_deg_s=1200.0, spin_up_s=0.5), duration_s=0.3),
    # hand turns (the first at 0.5 s), the embedded CPU's read-out splits at 500 µs, 125 g on an
    # arm; 800 ticks cross the disk's 250-tick blocks
    "snn_hand_embedded_mass": ClosedLoopConfig(path="snn", disk=DiskSpec(kind="hand_turns", seed=1),
                                               duration_s=0.8, readout="embedded_cpu", extra_mass_kg=0.125),
    "cpu_wheel_full_speed": ClosedLoopConfig(path="cpu", disk=DiskSpec(speed_deg_s=800.0, spin_up_s=0.0),
                                             rate0_deg_s=800.0, duration_s=0.3),
    "encoder_set_point_mass": ClosedLoopConfig(path="encoder", disk=DiskSpec(kind="set_point", angle_deg=30.0),
                                               duration_s=0.3, extra_mass_kg=0.125),
    "encoder_wheel": ClosedLoopConfig(path="encoder", disk=DiskSpec(speed_deg_s=600.0, spin_up_s=0.1),
                                      duration_s=0.3),
}


def _same(a, b):
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


def _assert_same_run(a, b):
    """Two closed-loop results with the same traces (to the bit, NaN where NaN), event count and latencies."""
    for name in a.TRACE_NAMES:
        assert _same(getattr(a, name), getattr(b, name)), name
    assert a.n_events == b.n_events
    assert a.latencies.keys() == b.latencies.keys()
    for key, value in a.latencies.items():
        other = b.latencies[key]
        assert value == other or (math.isnan(value) and math.isnan(other)), key


@pytest.mark.parametrize("case", sorted(CASES))
def test_shortcuts_give_the_general_paths_numbers_to_the_bit(case):
    config = CASES[case]
    fast_parts, general_parts = _parts(config, opaque=False), _parts(config, opaque=True)
    fast = run_closed_loop(config, parts=fast_parts)
    general = run_closed_loop(config, parts=general_parts)
    _assert_same_run(fast, general)
    if config.path != "encoder":
        inputs_fast, inputs_general = fast_parts.camera.inputs, general_parts.camera.inputs
        assert len(inputs_fast) == len(inputs_general) == config.n_ticks
        for (t_f, a_f), (t_g, a_g) in zip(inputs_fast, inputs_general):
            np.testing.assert_array_equal(t_f, t_g)
            np.testing.assert_array_equal(a_f, a_g)
        assert fast.n_events > 0
    assert np.ptp(fast.drone_true_deg) > 1.0  # the drone moved (degrees)


def test_the_loop_takes_the_shortcuts_only_where_they_hold():
    config = CASES["snn_wheel_dma"]
    loop = _Loop(config, _parts(config, opaque=False), None)
    assert loop.grid is not None and loop.scalar_disk and loop.drone_encoder_after and loop.disk_encoder_after
    loop = _Loop(config, _parts(config, opaque=True), None)
    assert loop.grid is None and not loop.scalar_disk and not loop.drone_encoder_after
    # a drone already stepped is off the grid of the loop's ticks
    moved = _parts(config, opaque=False)
    moved.drone.step(0.0, 5e-5)
    assert _Loop(config, moved, None).grid is None
    # the stand-ins' stateful encoders are read at each tick
    standin = standins.standin_parts(config, vision="cpu")
    loop = _Loop(config, standin, None)
    assert loop.grid is None and not loop.drone_encoder_after and not loop.disk_encoder_after


def test_disk_on_the_grid_equals_the_disk_asked_at_those_times():
    disk = DiskSpec(kind="hand_turns", seed=4).build()
    grid = _DiskOnSubstepGrid(disk, substep_us=50, per_tick=20)
    for k in (0, 1, 249, 250, 251, 499, 500, 12345, 3):  # block joints, a jump ahead and back
        t_us, angle = grid.window(k)
        expected_t = np.arange(20 * k, 20 * k + 21) * 50.0
        np.testing.assert_array_equal(t_us, expected_t)
        np.testing.assert_array_equal(angle, disk.angle_deg(expected_t * 1e-6))
        t_us[:] = -1.0  # the times handed out are a copy
        np.testing.assert_array_equal(grid.window(k)[0], expected_t)


def test_float_wraps_equal_the_numpy_wraps_to_the_bit():
    rng = np.random.default_rng(5)
    values = np.concatenate([rng.uniform(-2000.0, 2000.0, 5000), rng.normal(0.0, 1e-12, 50),
                             [0.0, -0.0, 90.0, -90.0, 180.0, -180.0, 270.0, 360.0, 1e-300, 5e15]])
    axial = np.array([wrap_axial_float(float(v)) for v in values])
    full = np.array([wrap_full_float(float(v)) for v in values])
    np.testing.assert_array_equal(axial, [wrap_axial(v) for v in values])
    np.testing.assert_array_equal(full, [wrap_full(v) for v in values])
    np.testing.assert_array_equal(np.signbit(full), np.signbit(wrap_full(values)))


class ExactEncoder:
    """Reads the true angle."""

    def read(self, angle_deg):
        return np.asarray(angle_deg, dtype=float) if np.ndim(angle_deg) else float(angle_deg)


def test_encoder_path_slope_over_a_long_window():
    """A 0.3 s window holds 6000 samples at 20 kHz (beyond the path's first buffer): the rate is
    minus the least-squares slope of a 100 °/s ramp, to 1e-9 relative."""
    drone = DualCopter()
    path = EncoderFeedbackPath(drone, ExactEncoder(), SetPoint(0.0), window_s=0.3)
    for k in range(1000):  # 1 s in 1 ms pieces of 20 samples
        t = (20 * k + np.arange(1, 21)) * 50e-6
        path.observe_plant(t, 100.0 * t)
    error, rate = path.read(1_000_000)
    assert rate == pytest.approx(-100.0, rel=1e-9)
    assert error == pytest.approx(-100.0, rel=1e-12)  # 0 − 100 °/s · 1 s


def test_compiled_network_counts_the_event_waits_as_the_path_did():
    """SpikingVisionPath takes the event → network wait from the compiled network's integer
    counters; the mean must equal the path's own float sum over the events, exactly."""
    from models.loop.closed_loop import ClosedLoopConfig, DiskSpec, run_closed_loop
    from models.engine.fast_vision import build_fast_parts

    config = ClosedLoopConfig(path="snn", disk=DiskSpec(kind="constant", speed_deg_s=1200.0, spin_up_s=0.0),
                              duration_s=0.05, seed=3)
    latencies = []
    for counted_by_network in (True, False):
        parts = build_fast_parts(config)
        assert parts.vision._network_counts_waits  # the compiled network has the counters
        parts.vision._network_counts_waits = counted_by_network
        latencies.append(run_closed_loop(config, parts=parts).latencies)
    assert latencies[0]["events_delivered"] == latencies[1]["events_delivered"] > 1000
    assert latencies[0]["event_to_vision_ms"] == latencies[1]["event_to_vision_ms"]


def _diagnostics_equal(a, b):
    assert a.keys() == b.keys()
    for key, value in a.items():
        if isinstance(value, np.ndarray):
            assert _same(np.asarray(value, dtype=float), np.asarray(b[key], dtype=float)), key
        else:
            assert value == b[key], key


@pytest.mark.parametrize("readout", ["dma", "embedded_cpu"])
def test_the_grid_tick_with_the_project_camera_and_compiled_vision_equals_the_general_tick(readout):
    """The tick the loop takes with the project's parts (bound methods, the disk and the plant
    inline, the starvation counter's pass called directly) against the general tick on the same
    objects (the drone behind a proxy): the same traces, counts, latencies and starvation
    counters, to the bit, on a 0.3 s trial at 1200 °/s from t = 0 (every layer busy)."""
    from models.engine.fast_vision import build_fast_parts

    config = ClosedLoopConfig(path="snn", disk=DiskSpec(speed_deg_s=1200.0, spin_up_s=0.0), duration_s=0.3,
                              readout=readout, seed=2)
    grid_parts, general_parts = build_fast_parts(config), build_fast_parts(config)
    general_parts.drone = Opaque(general_parts.drone)
    assert _Loop(config, grid_parts, None).tick.__func__ is _Loop._tick_on_grid  # (a _Loop changes no part)
    assert _Loop(config, general_parts, None).tick.__func__ is _Loop.tick
    grid = run_closed_loop(config, parts=grid_parts)
    general = run_closed_loop(config, parts=general_parts)
    _assert_same_run(grid, general)
    assert grid.n_events > 10_000
    _diagnostics_equal(grid.diagnostics, general.diagnostics)
    assert np.sum(grid.diagnostics["events_on_horizon_per_step"]) > 1000
    assert np.isfinite(grid.estimate_deg).sum() > 200  # the vision estimated


def test_the_cpu_paths_joined_events_equal_numpys_concatenate():
    """The CPU path's join of its pending events and a millisecond's: the bytes of
    ``numpy.concatenate`` for contiguous arrays, views, strided and empty arrays, other dtypes."""
    from models.loop.paths import _joined
    from plant.events import make_events

    rng = np.random.default_rng(7)
    n = 500
    events = make_events(rng.integers(0, 240, n), rng.integers(0, 180, n), np.sort(rng.integers(0, 10**6, n)),
                         rng.integers(0, 2, n))
    plain = np.zeros(7, dtype=[("t", "<i8"), ("x", "<i4")])
    pairs = [(events[:300], events[300:]), (events[17:], events[:0]), (events[:0], events[5:9]),
             (events[::3], events[1::2]), (plain, plain[2:])]
    for first, second in pairs:
        expected = np.concatenate([first, second])
        joined = _joined(first, second)
        assert joined.dtype == expected.dtype and joined.shape == expected.shape
        assert joined.tobytes() == expected.tobytes()
        assert joined.flags.c_contiguous and joined.flags.writeable
        assert not np.shares_memory(joined, first) and not np.shares_memory(joined, second)
