"""The encoder-feedback path's compiled window against its NumPy expression, bit for bit."""

import numpy as np
import pytest

from models.control.controller_cpu import SetPoints
from models.loop.config import ClosedLoopConfigError
from models.loop.paths import EncoderFeedbackPath
from plant.angles import wrap_full_float
from plant.dualcopter import DualCopter
from plant.encoders import Encoder


class NumpyEncoderPath:
    """The reference: the path's readings, window and slope written with NumPy, as the path
    computed them before its window was compiled (the encoder read by NumPy's formula too)."""

    def __init__(self, encoder, t0_s, roll0_deg, reference, window_s):
        self.encoder, self.reference, self.window_s = encoder, reference, window_s
        self.t, self.y = [t0_s], [self._read(roll0_deg)]

    def _read(self, angle_deg):
        a = np.asarray(angle_deg, dtype=float)
        e = self.encoder
        theta = np.radians(a)
        err = e.offset_deg + e.eccentricity_deg * np.sin(theta + e._phase1) + e.ovality_deg * np.sin(2.0 * theta
                                                                                                     + e._phase2)
        return np.round((a + err) / e.resolution_deg) * e.resolution_deg

    def observe_plant(self, t_s, roll_deg):
        self.t.extend(np.asarray(t_s, dtype=float).tolist())
        self.y.extend(np.atleast_1d(self._read(roll_deg)).tolist())

    def read(self, t_us):
        t_s = t_us * 1e-6
        t, y = np.array(self.t), np.array(self.y)
        error = wrap_full_float(float(self.reference.angle_deg(t_s)) - float(y[-1]))
        if len(t) < 2:
            return error, None
        first = min(int(np.searchsorted(t, t[-1] - self.window_s - 1e-9)), len(t) - 2)
        tw, yw = t[first:], y[first:]
        tc = tw - tw.mean()
        slope = float(np.dot(tc, yw - yw.mean()) / np.dot(tc, tc))
        return error, float(self.reference.rate_deg_s(t_s)) - slope


@pytest.mark.parametrize("window_s, stride", [(0.010, 1), (0.3, 1), (0.010, 4)])
def test_compiled_window_is_the_numpy_expression_bit_for_bit(window_s, stride):
    """A drone driven by a varying command, read at 20 kHz (or every 4th sub-step), 0.6 s: the
    error and the rate of each period are the NumPy expression's exactly, through the buffer's
    drops (10 ms window) and its growth (0.3 s: 6000 samples, beyond its first 4096)."""
    drone = DualCopter(extra_mass_kg=0.05, roll0_deg=-3.0)
    encoder = Encoder(seed=2, params=drone.params)
    reference = SetPoints([0.0, 0.2], [5.0, -12.5])
    path = EncoderFeedbackPath(drone, encoder, reference, window_s=window_s)
    numpy_path = NumpyEncoderPath(encoder, drone.time_s, drone.roll_deg, reference, window_s)
    assert path.read(0) == numpy_path.read(0) and path.read(0)[1] is None
    rng = np.random.default_rng(5)
    for k in range(600):
        t_sub, roll_sub = drone.step(float(rng.uniform(-2500.0, 2500.0)), 1e-3)
        path.observe_plant(t_sub[stride::stride], roll_sub[stride::stride])
        numpy_path.observe_plant(t_sub[stride::stride], roll_sub[stride::stride])
        got, want = path.read(round(drone.time_s * 1e6)), numpy_path.read(round(drone.time_s * 1e6))
        assert got == want, k
    assert path.read(0)[1] != 0.0  # the drone moved


def test_another_encoder_is_read_by_its_own_read():
    """A stand-in encoder (not plant.encoders.Encoder) is read by its read(): here an offset of
    0.25°, whose rate is the ramp's slope."""

    class Offset:
        @staticmethod
        def read(angle_deg):
            return np.asarray(angle_deg, dtype=float) + 0.25

    class Pose:
        time_s, roll_deg = 0.0, 0.0

    path = EncoderFeedbackPath(Pose(), Offset(), SetPoints([0.0], [1.0]))
    t = 50e-6 * np.arange(1, 41)
    path.observe_plant(t, 10.0 * t)
    error, rate = path.read(2000)
    assert error == pytest.approx(1.0 - (10.0 * t[-1] + 0.25), abs=1e-12)
    assert rate == pytest.approx(-10.0, rel=1e-9)  # tolerance: the rounding of 40 products
    with pytest.raises(ClosedLoopConfigError, match="readings for"):
        path.observe_plant(t, 10.0 * t[:-1])
