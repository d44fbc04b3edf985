"""The encoders: 0.1° resolution, 0.2° accuracy, at most 20 kHz."""

import numpy as np
import pytest

from plant.disk import ConstantSpeedDisk
from plant.encoders import Encoder
from plant.errors import ParameterError

SWEEP = np.linspace(-400.0, 800.0, 600001)  # 0.002° steps over more than three turns


@pytest.mark.parametrize("seed", range(8))
def test_readings_are_quantised_to_a_tenth_of_a_degree(seed):
    reading = Encoder(seed).read(SWEEP)
    steps = reading / 0.1
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # multiples of 0.1°
    jumps = np.diff(reading)
    jumps = jumps[np.abs(jumps) > 1e-9]
    np.testing.assert_allclose(jumps, 0.1, atol=1e-9)  # a slow sweep moves one step at a time


@pytest.mark.parametrize("seed", range(8))
def test_readings_are_within_the_accuracy(seed):
    encoder = Encoder(seed)
    error = encoder.read(SWEEP) - SWEEP
    assert np.max(np.abs(error)) <= 0.2 + 1e-9
    # The error is not only rounding: a fixed smooth part of some hundredths of a degree.
    smooth = encoder.error_deg(SWEEP)
    assert np.max(np.abs(smooth)) <= 0.15 + 1e-12
    assert np.ptp(smooth) > 0.01


def test_error_pattern_is_fixed_by_the_seed():
    a, b, c = Encoder(3), Encoder(3), Encoder(4)
    np.testing.assert_array_equal(a.read(SWEEP[:1000]), b.read(SWEEP[:1000]))
    assert a.error_deg(10.0) != c.error_deg(10.0)
    # Periodic in the angle: one turn later the same error.
    assert a.error_deg(10.0) == pytest.approx(a.error_deg(370.0), abs=1e-12)


def test_wrapped_readings():
    enc = Encoder(0)
    assert -180.0 < enc.read(725.0, wrapped=True) <= 180.0
    assert enc.read(725.0, wrapped=True) == pytest.approx(enc.read(725.0) - 720.0, abs=1e-9)


def test_sampling_at_20_khz_and_refusal_above():
    enc = Encoder(1)
    disk = ConstantSpeedDisk(1200.0, spin_up_s=0.0)
    t, reading = enc.sample(disk, 0.0, 0.01)
    assert len(t) == 201
    np.testing.assert_allclose(np.diff(t), 50e-6, rtol=1e-9)
    assert np.max(np.abs(reading - disk.angle_deg(t))) <= 0.2 + 1e-9
    t1, r1 = enc.sample(lambda tt: 2.0 * tt, 0.0, 1.0, rate_hz=10.0)
    assert len(t1) == 11
    t2, r2 = enc.sample((np.array([0.0, 1.0]), np.array([0.0, 2.0])), 0.0, 1.0, rate_hz=10.0)
    np.testing.assert_array_equal(r1, r2)
    for bad in (20001.0, 40000.0, 0.0, -5.0):
        with pytest.raises(ParameterError, match="rate_hz"):
            enc.sample(disk, 0.0, 0.01, rate_hz=bad)
    with pytest.raises(ParameterError, match="trajectory"):
        enc.sample(42, 0.0, 0.01)


def _numpy_reading(encoder, angle_deg):
    """The formula of plant.encoders in NumPy, as the encoder computed it before it was compiled."""
    a = np.asarray(angle_deg, dtype=float)
    theta = np.radians(a)
    e = (encoder.offset_deg + encoder.eccentricity_deg * np.sin(theta + encoder._phase1)
         + encoder.ovality_deg * np.sin(2.0 * theta + encoder._phase2))
    q = encoder.resolution_deg
    return e, np.round((a + e) / q) * q


@pytest.mark.parametrize("seed", range(4))
def test_compiled_reading_is_the_numpy_formula_bit_for_bit(seed):
    """The compiled formula (reading_deg, used by Encoder.read and by kernels) gives NumPy's values
    exactly: the smooth error and the reading, for arrays of any shape and for scalars."""
    from plant.encoders import reading_deg

    rng = np.random.default_rng(seed)
    encoder = Encoder(seed)
    angles = np.concatenate([SWEEP, rng.normal(size=200_000) * 3000.0, [0.0, -0.0, 0.05, -0.05, 179.95]])
    e, reading = _numpy_reading(encoder, angles)
    np.testing.assert_array_equal(encoder.error_deg(angles), e)
    np.testing.assert_array_equal(encoder.read(angles), reading)
    grid = angles[:600].reshape(20, 30)[:, ::2]  # not contiguous, 2-d
    np.testing.assert_array_equal(encoder.read(grid), _numpy_reading(encoder, grid)[1])
    for angle in (12.34, -725.0, 0.0):
        value = encoder.read(angle)
        assert type(value) is float and value == float(_numpy_reading(encoder, angle)[1])
        assert reading_deg(angle, encoder.terms) == value
        assert encoder.error_deg(angle) == float(_numpy_reading(encoder, angle)[0])
