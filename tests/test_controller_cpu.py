"""The CPU PD controller and the encoder-feedback loop helper."""

import math

import numpy as np
import pytest

from models.control.controller_cpu import CPU_VISION_GAINS, LOIHI_VISION_GAINS, CpuPD, SetPoints
from models.loop.pd_loop import run_pd_loop
from plant.disk import HandTurnsDisk
from plant.errors import ParameterError


def test_pd_formula_and_saturation():
    pd = CpuPD()
    assert (pd.kp, pd.kd) == CPU_VISION_GAINS == (3000.0, 900.0)
    assert LOIHI_VISION_GAINS == (2000.0, 600.0)
    assert pd.command(0.1, -0.2) == pytest.approx(3000 * 0.1 - 900 * 0.2, abs=1e-12)
    assert pd.command(math.radians(20.0), 0.0) == pytest.approx(1047.2, abs=0.1)
    assert pd.command(2.0, 0.0) == 3700.0 and pd.command(-2.0, -1.0) == -3700.0
    assert CpuPD(*LOIHI_VISION_GAINS).command(0.5, 0.5) == pytest.approx(1300.0)


def test_pd_refuses_bad_gains():
    with pytest.raises(ParameterError, match="kp"):
        CpuPD(kp=-1.0)
    with pytest.raises(ParameterError, match="u_min"):
        CpuPD(u_min=10.0, u_max=-10.0)


def test_set_points_are_piecewise_constant_with_zero_rate():
    sp = SetPoints([0.0, 10.0, 20.0], [20.0, -20.0, 30.0])
    np.testing.assert_array_equal(sp.angle_deg(np.array([-1.0, 0.0, 9.999, 10.0, 25.0])), [20, 20, 20, -20, 30])
    assert sp.rate_deg_s(5.0) == 0.0
    with pytest.raises(ParameterError, match="times_s"):
        SetPoints([0.0, 0.0], [1.0, 2.0])


def test_loop_rate_is_the_slope_of_the_encoder_readings_on_a_ramp():
    """The loop's rate (EncoderFeedbackPath's least-squares slope) is exact on a ramp: a 'drone'
    turning at 1234.5 °/s read by an ideal encoder against a set point of 0°."""
    from models.loop.closed_loop import EncoderFeedbackPath

    class Pose:
        time_s, roll_deg = 0.0, 3.0

    class Ideal:
        @staticmethod
        def read(angle_deg):
            return angle_deg

    path = EncoderFeedbackPath(Pose(), Ideal(), SetPoints([0.0], [0.0]))
    t = 50e-6 * np.arange(1, 500)
    path.observe_plant(t, 3.0 + 1234.5 * t)
    error, rate = path.read(round(t[-1] * 1e6))
    assert rate == pytest.approx(-1234.5, rel=1e-9)   # tolerance: rounding of 200 products
    assert error == pytest.approx(-(3.0 + 1234.5 * t[-1]), abs=1e-12)


@pytest.fixture(scope="module")
def hand_run():
    disk = HandTurnsDisk([(0.2, 40.0, 0.8), (4.0, -30.0, 0.8)])
    return run_pd_loop(disk, 8.0, measurement="encoder", measure_target=True, seed=5)


def test_loop_traces_are_consistent(hand_run):
    r = hand_run
    assert len(r.t_s) == 8000
    np.testing.assert_allclose(np.diff(r.t_s), 1e-3, rtol=1e-9)
    assert np.max(np.abs(r.roll_measured_deg - r.roll_deg)) <= 0.2 + 1e-9  # encoder accuracy
    assert np.max(np.abs(r.target_measured_deg - r.target_deg)) <= 0.2 + 1e-9
    np.testing.assert_allclose(r.error_deg, r.target_measured_deg - r.roll_measured_deg, atol=1e-12)
    np.testing.assert_allclose(r.u, np.clip(3000 * np.radians(r.error_deg) + 900 * np.radians(r.error_rate_deg_s),
                                            -3700, 3700), atol=1e-9)


def test_loop_follows_hand_turns(hand_run):
    # The PD rings (phase margin ≈ 26° with the 100 ms delay: ~50 % overshoot, ~3 s to settle);
    # 2.5–3 s after each turn the drone sits on the disk's angle within 1.5°.
    r = hand_run
    overshoot = np.max(r.roll_deg[r.window(0.0, 4.0)]) - 40.0
    assert 5.0 < overshoot < 30.0
    for t_from in (3.5, 7.5):
        assert np.max(np.abs((r.target_deg - r.roll_deg)[r.window(t_from, t_from + 0.5)])) < 1.5


def test_loop_is_deterministic_and_refuses_bad_rates(hand_run):
    disk = HandTurnsDisk([(0.2, 40.0, 0.8), (4.0, -30.0, 0.8)])
    again = run_pd_loop(disk, 8.0, measurement="encoder", measure_target=True, seed=5)
    np.testing.assert_array_equal(again.roll_deg, hand_run.roll_deg)
    with pytest.raises(ParameterError, match="rate_hz"):
        run_pd_loop(0.0, 0.01, encoder_rate_hz=40000.0)
    with pytest.raises(ParameterError, match="encoder_rate_hz"):
        run_pd_loop(0.0, 0.01, encoder_rate_hz=3000.0)
    with pytest.raises(ParameterError, match="measurement"):
        run_pd_loop(0.0, 0.01, measurement="vision")
