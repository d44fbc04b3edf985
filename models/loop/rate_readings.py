"""How the host can read the error's rate from the chip's axial estimate, one class per reading.

The paper's chip path gives the host an angle only: the memory layer's spiking index (0..90),
mapped linearly to θ ∈ (-90°, 90°), averaged over 200 samples of the 20 kHz output to 1 kHz,
and fed to a PD on the host ("SNN Input/Output Encoding/Decoding", "Loihi vision"). How the PD's
θ̇ was obtained is not stated. :data:`models.loop.config.SNN_RATES` lists the readings the twin
offers; each is a small object with one method, ``from_estimate(t_us, axial_deg, unwrapped_deg)
-> °/s or None``, called once per tick with the smoothed estimate (axial and made continuous);
:func:`rate_reading` builds the one a configuration names, once per run:

* :class:`FiniteDifference`: the change of the (unwrapped) smoothed estimate over a span;
* :class:`WindowSlope`: the least-squares slope of the raw 20 kHz estimates inside the moving
  average's window;
* :class:`KalmanRate`: a constant-velocity Kalman filter on the 1 kHz estimate, as the CPU path
  filters its Hough measurements;
* :class:`GyroRate`: the drone's own gyro (the flight controller's IMU).

:class:`AxialUnwrapper` keeps an axial estimate continuous across ±90° from the previous one.
"""

import math
from collections import deque

import numpy as np

from models.errors import ModelError
from plant.angles import wrap_axial, wrap_axial_float

__all__ = ["RateReadingError", "AxialUnwrapper", "FiniteDifference", "WindowSlope", "KalmanRate", "GyroRate",
           "rate_reading"]


class RateReadingError(ModelError, ValueError):
    """A rate reading's setting is out of range; the message names it, its value and the limit."""


class AxialUnwrapper:
    """An axial angle (°, modulo 180°) made continuous: each value is taken on the branch
    nearest to the previous one, so that +89° followed by -89° reads +91°.

    The first value is kept as it is.
    """

    def __init__(self):
        self.previous = None

    def unwrap(self, angle_deg):
        """The continuous angle (°) of an axial ``angle_deg``."""
        angle = float(angle_deg)
        if self.previous is None:
            self.previous = angle
        else:
            self.previous = self.previous + wrap_axial_float(angle - self.previous)
        return self.previous


class FiniteDifference:
    """Rate as the change of a continuous angle over the last ``span_ms`` ticks (°/s).

    Parameters
    ----------
    span_ms : int
        Span of the difference in 1 ms ticks, >= 1. Until the span is filled the difference is
        taken over the ticks there are; None on the first.
    """

    def __init__(self, span_ms):
        if not (isinstance(span_ms, (int, np.integer)) and span_ms >= 1):
            raise RateReadingError(f"FiniteDifference.span_ms: must be an integer >= 1 (got {span_ms!r})")
        self.span = int(span_ms)
        self._history = deque(maxlen=self.span + 1)  # (t_us, continuous angle)

    def rate(self, t_us, unwrapped_deg):
        """Add the angle (°, continuous) at ``t_us`` (µs) and return the rate (°/s) or None."""
        self._history.append((int(t_us), float(unwrapped_deg)))
        t_old, angle_old = self._history[0]
        if t_us <= t_old:
            return None
        return (float(unwrapped_deg) - angle_old) / ((t_us - t_old) * 1e-6)

    def from_estimate(self, t_us, axial_deg, unwrapped_deg):
        """The reading's one method: :meth:`rate` of the continuous estimate."""
        return self.rate(t_us, unwrapped_deg)


class WindowSlope:
    """Rate as the least-squares slope of raw axial samples inside a window (°/s).

    The samples are taken onto the branch nearest to ``centre_deg`` (the window's mean, which
    the moving average gives) before the fit, so a window that crosses ±90° is one line.

    Parameters
    ----------
    raw_window : callable, optional
        ``raw_window() -> (t_us, angles_deg)``: the raw estimates the moving average holds now
        (ready times, µs; axial angles, °); needed by :meth:`from_estimate` only.
    """

    def __init__(self, raw_window=None):
        self.raw_window = raw_window

    def from_estimate(self, t_us, axial_deg, unwrapped_deg):
        """The reading's one method: :meth:`rate` of the raw window about the axial estimate."""
        t_raw_us, raw_deg = self.raw_window()
        return self.rate(t_raw_us, raw_deg, axial_deg)

    @staticmethod
    def rate(t_us, angles_deg, centre_deg):
        """Slope (°/s) of ``angles_deg`` (axial, °) against ``t_us`` (µs); None for fewer than
        two distinct times."""
        t = np.asarray(t_us, dtype=float) * 1e-6
        if len(t) < 2 or t[-1] == t[0]:
            return None
        y = float(centre_deg) + wrap_axial(np.asarray(angles_deg, dtype=float) - float(centre_deg))
        tc = t - t.mean()
        return float(np.dot(tc, y - y.mean()) / np.dot(tc, tc))


class KalmanRate:
    """Rate from a constant-velocity Kalman filter fed the axial estimate once per tick (°/s).

    Parameters
    ----------
    measurement_noise_deg, acceleration_noise_deg2_s3, initial_rate_std_deg_s : float
        The filter's noise model (:class:`models.vision.kalman.AngleRateKalman`); the defaults of
        the reading are the CPU path's (:class:`models.vision.hough_cpu.CpuHoughParameters`).
    """

    def __init__(self, measurement_noise_deg, acceleration_noise_deg2_s3, initial_rate_std_deg_s):
        from models.vision.kalman import AngleRateKalman

        self.kalman = AngleRateKalman(measurement_noise_deg, acceleration_noise_deg2_s3, initial_rate_std_deg_s)
        self._t_us = None

    @classmethod
    def like_cpu_path(cls):
        """The filter with the CPU path's noise model."""
        from models.vision.hough_cpu import CpuHoughParameters

        p = CpuHoughParameters()
        return cls(p.measurement_noise_deg, p.acceleration_noise_deg2_s3, p.initial_rate_std_deg_s)

    def rate(self, t_us, axial_deg):
        """Fuse the axial estimate (°) at ``t_us`` (µs); the filter's rate (°/s), None at the first."""
        kf = self.kalman
        if not kf.initialised:
            kf.reset(float(axial_deg))
            self._t_us = int(t_us)
            return None
        kf.predict((int(t_us) - self._t_us) * 1e-6)
        self._t_us = int(t_us)
        kf.update(float(axial_deg), axial=True)
        rate = kf.rate_deg_s
        return rate if math.isfinite(rate) else None

    def from_estimate(self, t_us, axial_deg, unwrapped_deg):
        """The reading's one method: :meth:`rate` of the axial estimate."""
        return self.rate(t_us, axial_deg)


class GyroRate:
    """Rate from the drone's gyro: the error's rate with the disk's taken as zero, ``−θ̇_drone`` (°/s).

    Parameters
    ----------
    gyro : object
        The drone (its ``rate_deg_s``, °/s).
    """

    def __init__(self, gyro):
        self.gyro = gyro

    def from_estimate(self, t_us, axial_deg, unwrapped_deg):
        """The reading's one method: minus the drone's rate now."""
        return -float(self.gyro.rate_deg_s)


def rate_reading(name, span_ms=None, raw_window=None, gyro=None):
    """The reading called ``name`` (:data:`models.loop.config.SNN_RATES`, or ``"difference_<n>ms"``).

    Parameters
    ----------
    name : str
    span_ms : int, optional
        Span of a ``"difference_*"`` reading (default: the one in its name).
    raw_window, gyro : optional
        What :class:`WindowSlope` and :class:`GyroRate` read.
    """
    if name.startswith("difference_") and name.endswith("ms"):
        return FiniteDifference(int(name[len("difference_"):-len("ms")]) if span_ms is None else span_ms)
    if name == "window_slope":
        return WindowSlope(raw_window)
    if name == "kalman":
        return KalmanRate.like_cpu_path()
    if name == "gyro":
        return GyroRate(gyro)
    raise RateReadingError(f"rate_reading.name: no rate reading {name!r}")
