"""What both engines of the CPU baseline share: its parameters, its geometry, its trace, its error.

:mod:`models.vision.hough_cpu` (the NumPy reference) and :mod:`models.vision.hough_cpu_compiled`
(the Numba kernel) both import this module and nothing of each other's: the parameters and their
sources (:class:`CpuHoughParameters`), the accumulator's layout for a sensor
(:class:`CpuHoughGeometry`: angles, their float32 sines and cosines, the distance bins), the
output over a recording (:class:`CpuHoughTrace`) and the error type (:class:`CpuHoughError`).
"""

from dataclasses import dataclass

import numpy as np

from models.errors import ModelError

__all__ = ["CPU_ENGINES", "CpuHoughError", "CpuHoughParameters", "CpuHoughGeometry", "CpuHoughTrace"]

#: Engines of the CPU baseline (:attr:`CpuHoughParameters.engine`).
CPU_ENGINES = ("compiled", "numpy")


class CpuHoughError(ModelError, ValueError):
    """A parameter or an input of the CPU baseline is out of range; the message names the
    object, the quantity, the value and the limit."""


@dataclass(frozen=True)
class CpuHoughParameters:
    """Every parameter of the CPU baseline, with its source.

    Attributes
    ----------
    window_us : int
        Sliding window of events voting in the Hough space (µs). 3000 [paper].
    update_period_us : int
        Period of the estimate (µs). 1000, i.e. 1 kHz [paper].
    theta_step_deg : float
        Angle bin of the accumulator (deg). 1.0 [chosen]: half the spiking network's 2° so the
        baseline is not handicapped by its grid; the centroid below refines it below one bin.
    r_step_px : float
        Distance bin of the accumulator (pixels of the full-resolution sensor). 2.0 [chosen]: a
        rasterised line spreads its votes over about ±1 px in ``r``; 2 px bins keep one line in
        one or two bins without merging parallel edges more than 2 px apart.
    min_peak_votes : int
        Votes the best bin needs for a measurement. 20 [chosen]: the same 20 coincident events
        the spiking network needs (Vitale et al.); it rejects sensor noise (a few hundred
        uncorrelated events per 3 ms put at most a handful in one bin) and needs a line of at
        least 20 px worth of events in the window.
    peak_fraction : float
        The angle is the centroid of the contiguous angle bins whose best count is at least this
        fraction of the peak, each weighted by its count above that floor. 0.5 [chosen]: at high
        speed the window holds a wedge of lines (ω·3 ms wide, 4.5° at 1500 °/s) whose votes form
        a plateau; the plateau's centre is the line at the window's middle, its argmax is
        anywhere on it. On the simulated camera 0.5 scatters less than 0.25 (0.11° against
        0.20° at 1500 °/s, 0.24° against 0.43° at 10 °/s).
    max_peak_halfwidth_deg : float
        Largest half-width of that plateau (deg). 15 [chosen]: 3 ms at 10,000 °/s; keeps a
        second line from being merged into the first.
    inlier_band_px : float
        Events within this distance of the found line decide its dark side (px). 3.0 [chosen]:
        the r bin plus a pixel of rasterisation either way.
    measurement_noise_deg : float
        Standard deviation of one Hough measurement in the Kalman filter (deg). 0.5 [chosen]:
        half a bin. Single measurements on the simulated camera scatter less (standard deviation
        0.07–0.15° from 100 to 1500 °/s once their lag is removed), real edges (fatter, with
        flicker) more; half a bin errs towards smoothing, and sets the filter's bandwidth below.
    acceleration_noise_deg2_s3 : float
        Spectral density of the white angular acceleration of the constant-velocity model
        (deg²/s³). 1e6 [chosen]: with 0.5° per 1 ms measurement the filter's bandwidth is about
        (q/(σ²·dt))^(1/4) ≈ 250 rad/s (40 Hz), fast enough for the hand-turned disk and the
        wheel's spin-up (a few 10⁴ °/s²), slow enough to average the 1 kHz measurements.
    initial_rate_std_deg_s : float
        Rate uncertainty when the filter starts (deg/s). 2000 [chosen]: the rig's fastest speeds.
    gate_deg : float
        A measurement farther than this from the prediction (and than 3 standard deviations of
        the innovation) is rejected (deg). 15 [chosen]: ten times the window's blur at 500 °/s;
        keeps a stray edge from pulling the track.
    max_consecutive_rejections : int
        After this many rejected measurements in a row the filter restarts at the measurement.
        3 [chosen]: 3 ms, one window: the line really is elsewhere.
    side_min_rate_deg_s : float
        Polarity decides the dark side only while the line turns faster than this (deg/s), so that
        the sign of the rate is known. 20 [chosen]: below it too few events arrive in 3 ms for a
        measurement.
    side_rate_baseline_us : int
        Baseline over which the filtered angle's change gives that turning rate (µs). 20,000
        [chosen]: the 1 ms Kalman rate scatters by ±30 °/s at low speed; over 20 ms the filtered
        angle's change is good to a few °/s, and a reversal of the hand-turned disk takes longer.
    side_min_correlation : float
        Smallest |correlation| between position along the line and polarity that counts as side
        evidence. 0.3 [chosen]: noise alone gives |r| ≈ 1/√n < 0.1 for n ≥ 100 inliers.
    side_flip_after : int
        Consecutive measurements contradicting the current side before the angle turns by 180°.
        10 [chosen]: when the disk reverses, the polarity flips at once but the filtered rate
        follows only after about 6 ms (the filter's 40 Hz bandwidth); during that time the
        evidence is wrong, so a flip needs 10 ms of it. The side matters only when the track is
        acquired; afterwards it is carried by continuity.
    still_after_us : int
        With no measurement for this long, the rate is set to zero and the angle held (µs).
        5000 [chosen]: a moving edge always makes events, so a silent sensor means a still
        pattern; on the simulated camera every 1 ms update has a measurement down to 5 °/s, so
        5 ms without one means the pattern stopped. Until then the filter coasts at its last
        rate: a disk that stops dead is overshot by rate × 5 ms (5° at 1000 °/s).
    engine : {"compiled", "numpy"}
        What executes the estimator. "compiled" [chosen]: the Numba kernel of
        :mod:`models.vision.hough_cpu_compiled`, the same outputs within floating-point rounding
        (tested) at 10-100 times the speed; "numpy": :class:`models.vision.hough_cpu.CpuHoughEstimator`, the
        reference. Chosen by :func:`models.vision.hough_cpu.cpu_estimator` and
        :func:`models.vision.hough_cpu.run_cpu_estimator`.
    """

    window_us: int = 3000
    update_period_us: int = 1000
    theta_step_deg: float = 1.0
    r_step_px: float = 2.0
    min_peak_votes: int = 20
    peak_fraction: float = 0.5
    max_peak_halfwidth_deg: float = 15.0
    inlier_band_px: float = 3.0
    measurement_noise_deg: float = 0.5
    acceleration_noise_deg2_s3: float = 1e6
    initial_rate_std_deg_s: float = 2000.0
    gate_deg: float = 15.0
    max_consecutive_rejections: int = 3
    side_min_rate_deg_s: float = 20.0
    side_rate_baseline_us: int = 20000
    side_min_correlation: float = 0.3
    side_flip_after: int = 10
    still_after_us: int = 5000
    engine: str = "compiled"

    def __post_init__(self):
        positive = (
            "window_us", "update_period_us", "theta_step_deg", "r_step_px", "min_peak_votes",
            "max_peak_halfwidth_deg", "inlier_band_px", "measurement_noise_deg",
            "acceleration_noise_deg2_s3", "initial_rate_std_deg_s", "gate_deg",
            "max_consecutive_rejections", "side_flip_after", "still_after_us", "side_rate_baseline_us",
        )
        for name in positive:
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise CpuHoughError(f"CpuHoughParameters.{name}: must be > 0 (got {value!r})")
        for name in ("peak_fraction", "side_min_correlation"):
            value = getattr(self, name)
            if not 0 < value < 1:
                raise CpuHoughError(f"CpuHoughParameters.{name}: must be in (0, 1) (got {value!r})")
        if self.engine not in CPU_ENGINES:
            raise CpuHoughError(f"CpuHoughParameters.engine: must be one of {', '.join(CPU_ENGINES)} (got {self.engine!r})")
        if self.side_min_rate_deg_s < 0:
            raise CpuHoughError(f"CpuHoughParameters.side_min_rate_deg_s: must be >= 0 (got {self.side_min_rate_deg_s!r})")
        bins = 180.0 / self.theta_step_deg
        if abs(bins - round(bins)) > 1e-9:
            raise CpuHoughError(
                f"CpuHoughParameters.theta_step_deg: must divide 180° into whole bins (got {self.theta_step_deg!r})"
            )
        if self.window_us < self.update_period_us:
            raise CpuHoughError(
                f"CpuHoughParameters.window_us: must be >= update_period_us = {self.update_period_us} µs "
                f"(got {self.window_us!r})"
            )


@dataclass(frozen=True)
class CpuHoughGeometry:
    """The accumulator's layout for a sensor of ``width × height`` pixels.

    Build it with :meth:`of`. The accumulator has one row per axial angle of ``theta_deg`` and
    ``n_r`` distance bins per row; an event at pixel ``(x, y)`` votes at angle ``θ`` for the bin
    ``rint((dx·sin θ + dy·cos θ + r_max_px) / r_step_px)`` with ``dx = x − centre_x``,
    ``dy = y − centre_y``, all in float32 (``sin32``, ``cos32``).

    Attributes
    ----------
    width, height : int
        Sensor size (pixels).
    centre_x, centre_y : float
        Image centre (pixels).
    theta_deg : numpy.ndarray
        Axial angles of the rows (deg, in [−90, 90)).
    sin32, cos32 : numpy.ndarray of float32
        Their sines and cosines.
    r_max_px : float
        Largest distance of the accumulator (pixels): half the diagonal plus one bin, above every ``|r|``.
    n_r : int
        Distance bins per row.
    halfwidth_bins : int
        Largest half-width of the peak's plateau (angle bins).
    """

    width: int
    height: int
    centre_x: float
    centre_y: float
    theta_deg: np.ndarray
    sin32: np.ndarray
    cos32: np.ndarray
    r_max_px: float
    n_r: int
    halfwidth_bins: int

    @classmethod
    def of(cls, width, height, params, where="CpuHoughEstimator"):
        """The geometry of a ``width × height`` sensor under ``params`` (:class:`CpuHoughParameters`).

        Raises
        ------
        CpuHoughError
            A size is not a positive whole number of pixels (the message names ``where``).
        """
        for name, value in (("width", width), ("height", height)):
            if int(value) != value or value < 1:
                raise CpuHoughError(f"{where}.{name}: must be a positive whole number of pixels (got {value!r})")
        width, height = int(width), int(height)
        n_theta = int(round(180.0 / params.theta_step_deg))
        theta_deg = -90.0 + params.theta_step_deg * np.arange(n_theta)
        theta_rad = np.deg2rad(theta_deg)
        r_max_px = float(np.hypot(width, height) / 2.0 + params.r_step_px)
        return cls(width=width, height=height, centre_x=(width - 1) / 2.0, centre_y=(height - 1) / 2.0,
                   theta_deg=theta_deg, sin32=np.sin(theta_rad).astype(np.float32),
                   cos32=np.cos(theta_rad).astype(np.float32), r_max_px=r_max_px,
                   n_r=int(np.ceil(2 * r_max_px / params.r_step_px)) + 1,
                   halfwidth_bins=int(round(params.max_peak_halfwidth_deg / params.theta_step_deg)))


@dataclass
class CpuHoughTrace:
    """The CPU baseline's output over a recording, one row per update (1 kHz).

    Attributes
    ----------
    t_us : numpy.ndarray of int64
        Update times (µs).
    angle_deg : numpy.ndarray
        Full angle (deg, (−180, 180]); NaN before the first measurement.
    rate_deg_s : numpy.ndarray
        Rate (deg/s); NaN before the first measurement.
    fresh : numpy.ndarray of bool
        Whether a new Hough measurement was fused at that update.
    measured_axial_deg : numpy.ndarray
        The raw Hough measurement (deg, axial, [−90, 90)); NaN where there was none.
    """

    t_us: np.ndarray
    angle_deg: np.ndarray
    rate_deg_s: np.ndarray
    fresh: np.ndarray
    measured_axial_deg: np.ndarray
