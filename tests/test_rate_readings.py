"""The chip path's rate readings and the host's unwrapping (models.loop.rate_readings, the snn path).

Each reading is checked against the exact slope of a linear ramp of the angle, across the ±90°
wrap of the axial estimate; the unwrapping against the continuation across +89° → -89°.
"""

import numpy as np
import pytest

from models.loop.config import SNN_RATES, ClosedLoopConfig, ClosedLoopConfigError
from models.loop.paths import SpikingVisionPath
from models.loop.rate_readings import AxialUnwrapper, FiniteDifference, KalmanRate, RateReadingError, WindowSlope
from plant.angles import wrap_axial, wrap_axial_float

#: Slope of the test ramps (°/s) and their start (°), chosen so that they cross +90° within 20 ms.
RATE = 1234.5
START = 80.0


def test_unwrapping_continues_across_plus_and_minus_90():
    up = AxialUnwrapper()
    assert [up.unwrap(a) for a in (85.0, 89.0, -89.0, -85.0)] == [85.0, 89.0, 91.0, 95.0]
    down = AxialUnwrapper()
    assert [down.unwrap(a) for a in (-89.0, 89.0, 85.0)] == [-89.0, -91.0, -95.0]
    # a whole turn of the axial angle comes back as 180° more
    turn = AxialUnwrapper()
    values = [turn.unwrap(wrap_axial_float(a)) for a in np.arange(0.0, 181.0, 10.0)]
    assert values[-1] == pytest.approx(180.0, abs=1e-12)


@pytest.mark.parametrize("span", [1, 5, 10])
def test_finite_difference_gives_a_ramps_slope_for_every_span(span):
    reading = FiniteDifference(span)
    unwrap = AxialUnwrapper()
    rates = []
    for k in range(30):
        t_us = 1000 * k
        axial = wrap_axial_float(START + RATE * t_us * 1e-6)  # crosses +90° at 8.1 ms
        rates.append(reading.rate(t_us, unwrap.unwrap(axial)))
    assert rates[0] is None
    assert np.allclose(rates[1:], RATE, rtol=0, atol=1e-6)


def test_finite_difference_refuses_a_span_below_one():
    with pytest.raises(RateReadingError, match="span_ms"):
        FiniteDifference(0)


def test_window_slope_is_the_ramps_slope_across_the_wrap():
    t_us = 50.0 * np.arange(1, 201)  # 200 raw samples at 20 kHz
    axial = wrap_axial(START + RATE * t_us * 1e-6)  # crosses +90° after 8.1 ms
    assert np.any(axial < 0) and np.any(axial > 0)
    centre = wrap_axial_float(START + RATE * t_us.mean() * 1e-6)
    assert WindowSlope.rate(t_us, axial, centre) == pytest.approx(RATE, rel=1e-12)
    assert WindowSlope.rate(t_us[:1], axial[:1], centre) is None


def test_kalman_rate_converges_to_a_ramps_slope():
    """A constant-velocity filter on an exact ramp has no steady-state error in its rate."""
    reading = KalmanRate.like_cpu_path()
    rates = [reading.rate(1000 * k, wrap_axial_float(START + RATE * k * 1e-3)) for k in range(2000)]
    assert rates[0] is None
    assert rates[-1] == pytest.approx(RATE, abs=1e-6)


class RampNetwork:
    """A stand-in vision network whose raw estimate is an exact ramp, quantised to its 2° bins.

    The memory spikes once per 50 µs step with the bin of ``START + RATE·t``; the smoothed
    estimate is the exact ramp's value at the middle of the last 200 steps.
    """

    dt_us = 50.0
    t0_us = 0
    n_angles = 90

    class params:
        moving_average_samples = 200

    def __init__(self):
        self.current_step = 0

    def angle_at(self, t_us):
        return START + RATE * t_us * 1e-6

    def feed(self, events):
        self.current_step += 20  # one millisecond per tick

    def smoothed_angle_deg(self):
        if self.current_step == 0:
            return None
        steps = np.arange(max(0, self.current_step - 200), self.current_step)
        return wrap_axial_float(self.angle_at(float(np.mean((steps + 1) * self.dt_us))))

    def memory_spikes(self):
        steps = np.arange(self.current_step)
        exact = wrap_axial(self.angle_at((steps + 1) * self.dt_us))
        index = np.rint((exact + 90.0) / 2.0).astype(np.int64) % 90
        return index, steps


class Gyro:
    rate_deg_s = 321.0


def _rates(reading, unwrap=False):
    snn = RampNetwork()
    path = SpikingVisionPath(snn, rate_reading=reading, unwrap=unwrap, gyro=Gyro())
    out = []
    for k in range(40):
        out.append(path.read(1000 * k))
        path.observe(np.zeros(0, dtype=[("t", "i8")]), 1000 * (k + 1))
    return out


@pytest.mark.parametrize("reading", ["difference_1ms", "difference_5ms", "difference_10ms"])
def test_the_spiking_path_reads_a_ramps_slope_by_difference(reading):
    rates = [rate for _, rate in _rates(reading)[21:]]  # once both ends have a full 10 ms window
    assert np.allclose(rates, RATE, atol=1e-6)


def test_the_spiking_path_reads_a_ramps_slope_from_the_raw_window():
    """The quantised staircase's least-squares slope is the ramp's within a bin over the window."""
    rates = np.array([rate for _, rate in _rates("window_slope")[12:]])
    bin_deg, window_s = 2.0, 200 * 50e-6
    assert np.all(np.abs(rates - RATE) < bin_deg / window_s)
    assert abs(np.mean(rates) - RATE) < 0.05 * RATE


def test_the_gyro_reading_is_minus_the_drones_rate():
    assert {rate for _, rate in _rates("gyro")[1:]} == {-321.0}


def test_the_spiking_path_hands_out_the_wrapped_or_the_unwrapped_estimate():
    wrapped = [angle for angle, _ in _rates("difference_10ms")[1:]]
    unwrapped = [angle for angle, _ in _rates("difference_10ms", unwrap=True)[1:]]
    assert min(wrapped) < -80 and max(wrapped) < 90  # it crossed the wrap
    assert np.all(np.diff(unwrapped) > 0) and max(unwrapped) > 90
    assert np.allclose(wrap_axial(np.array(unwrapped)), wrapped, atol=1e-9)


def test_the_config_names_the_reading_and_keeps_old_keys():
    default = ClosedLoopConfig(path="snn")
    assert "snn_rate" not in default.to_dict() and "snn_unwrap" not in default.to_dict()
    changed = default.with_(snn_rate="kalman", snn_unwrap=True)
    data = changed.to_dict()
    assert data["snn_rate"] == "kalman" and data["snn_unwrap"] is True
    assert ClosedLoopConfig.from_dict(data) == changed
    assert ClosedLoopConfig.from_dict(default.to_dict()) == default
    assert set(SNN_RATES) >= {"difference_10ms", "window_slope", "kalman", "gyro"}
    with pytest.raises(ClosedLoopConfigError, match="snn_rate"):
        default.with_(snn_rate="difference_3ms")
    with pytest.raises(ClosedLoopConfigError, match="snn_unwrap"):
        default.with_(snn_unwrap="yes")


def test_both_engines_build_the_path_with_the_configs_reading():
    from models.engine.fast_vision import build_fast_parts
    from models.loop.parts import build_parts

    config = ClosedLoopConfig(path="snn", duration_s=0.01).with_(snn_rate="gyro", snn_unwrap=True)
    for build in (build_parts, build_fast_parts):
        parts = build(config)
        assert parts.vision.rate_reading == "gyro" and parts.vision.unwrap is True
        assert parts.vision.gyro is parts.drone



def test_a_path_moved_to_another_network_keeps_its_reading():
    for kwargs in ({"rate_span_ms": 3}, {"rate_reading": "kalman", "unwrap": True}, {"rate_reading": "gyro"}):
        path = SpikingVisionPath(RampNetwork(), gyro=Gyro(), **kwargs)
        moved = path.on_network(RampNetwork())
        assert (moved.rate_reading, moved.rate_span, moved.unwrap, moved.gyro) == (
            path.rate_reading, path.rate_span, path.unwrap, path.gyro)
    assert SpikingVisionPath(RampNetwork(), rate_span_ms=3).on_network(RampNetwork()).rate_span == 3


def test_every_configured_reading_is_an_object_with_one_method():
    """rate_reading() builds each reading of SNN_RATES once; each answers from_estimate(t_us, axial,
    unwrapped) as its own rate method does; an unknown name is refused by name."""
    from models.loop.rate_readings import GyroRate, rate_reading

    t_us, angles = np.array([0.0, 1000.0, 2000.0]), np.array([10.0, 10.5, 11.0])
    for name in SNN_RATES:
        reading = rate_reading(name, raw_window=lambda: (t_us, angles), gyro=Gyro())
        assert callable(reading.from_estimate)
        if name.startswith("difference_"):
            span = int(name[len("difference_"):-len("ms")])
            assert isinstance(reading, FiniteDifference) and reading.span == span
            assert reading.from_estimate(0, 80.0, 80.0) is None
            assert reading.from_estimate(1000, -89.0, 91.0) == pytest.approx(11000.0)  # 11° in 1 ms, unwrapped
        elif name == "window_slope":
            assert isinstance(reading, WindowSlope)
            assert reading.from_estimate(2000, 10.5, 10.5) == pytest.approx(500.0)  # 0.5° per ms
        elif name == "kalman":
            assert isinstance(reading, KalmanRate) and reading.from_estimate(0, 5.0, 5.0) is None
        else:
            assert isinstance(reading, GyroRate) and reading.from_estimate(0, 5.0, 5.0) == -321.0
    assert rate_reading("difference_5ms", span_ms=3).span == 3
    with pytest.raises(RateReadingError, match="'spline'"):
        rate_reading("spline")
