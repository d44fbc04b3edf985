"""The CPU PD controller of the paper and a loop that runs it on the rig with encoder feedback.

The loop, :func:`run_pd_loop`, measures through :class:`models.loop.closed_loop.EncoderFeedbackPath`,
the encoder feedback of the closed loop, so that every experiment with encoder feedback (Table I
on either controller, the rig's calibration) sees the same measurement.

``u = K_P·e + K_D·ė`` with the error ``e`` in radians (set point − roll, or disk − drone), limited to
the paper's ``u ∈ [−3700, 3700]``; no integral term, no adaptation. The paper's gains: the CPU
vision loop ``K_P = 3000, K_D = 900`` (angles in (−180°, 180°)) and the Loihi vision loop
``K_P = 2000, K_D = 600`` (angles in (−90°, 90°)) [paper]. The encoder experiments of the paper
do not state their gains; :func:`run_pd_loop` defaults to the CPU loop's.
"""

import bisect
import math
from dataclasses import dataclass

import numpy as np

from plant.errors import ParameterError
from plant.dualcopter import DualCopter
from plant.disk import FunctionDisk
from plant.encoders import Encoder
from plant.rig import RigParameters

__all__ = [
    "CpuPD", "CPU_VISION_GAINS", "LOIHI_VISION_GAINS", "SetPoints", "PDLoopResult", "run_pd_loop",
    "RATE_WINDOW_S",
]

#: (K_P, K_D) of the CPU vision loop, per rad and per rad/s [paper].
CPU_VISION_GAINS = (3000.0, 900.0)
#: (K_P, K_D) of the loop with the vision on Loihi, per rad and per rad/s [paper].
LOIHI_VISION_GAINS = (2000.0, 600.0)
#: Window of the least-squares slope that turns encoder readings into a rate, s. [chosen] 10 ms:
#: at 20 kHz that is 200 readings, which beat the 0.1° quantisation down to a rate noise of
#: about 1°/s (a plain 1 ms difference would jump by 100°/s, i.e. 1570 units of u at K_D 900),
#: for a lag of only 5 ms, small against the plant's 100 ms.
RATE_WINDOW_S = 0.010


class CpuPD:
    """The paper's PD controller: ``u = K_P·e + K_D·ė``, saturated.

    Parameters
    ----------
    kp : float, optional
        Proportional gain, thrust units per rad (paper: 3000 CPU vision loop, 2000 Loihi loop).
    kd : float, optional
        Derivative gain, thrust units per rad/s (paper: 900 and 600).
    u_min, u_max : float, optional
        Limits of the output, thrust units (paper: ±3700).
    """

    def __init__(self, kp=CPU_VISION_GAINS[0], kd=CPU_VISION_GAINS[1], u_min=None, u_max=None):
        rig = RigParameters()
        u_min = rig.u_min if u_min is None else u_min
        u_max = rig.u_max if u_max is None else u_max
        for name, value in (("kp", kp), ("kd", kd), ("u_min", u_min), ("u_max", u_max)):
            if not math.isfinite(float(value)):
                raise ParameterError(f"CpuPD.{name}: must be finite (got {value!r})")
        if kp < 0 or kd < 0:
            raise ParameterError(f"CpuPD.kp, kd: must be >= 0 (got {kp!r}, {kd!r})")
        if not u_min < u_max:
            raise ParameterError(f"CpuPD.u_min: must be < u_max = {u_max!r} (got {u_min!r})")
        self.kp, self.kd = float(kp), float(kd)
        self.u_min, self.u_max = float(u_min), float(u_max)

    def command(self, error_rad, rate_rad_s):
        """The command for an error and its rate.

        Parameters
        ----------
        error_rad : float
            Tracking error (set point − roll), rad.
        rate_rad_s : float
            Its time derivative, rad/s.

        Returns
        -------
        float
            ``u``, thrust units, within ``[u_min, u_max]``.
        """
        u = self.kp * error_rad + self.kd * rate_rad_s
        if u > self.u_max:
            return self.u_max
        if u < self.u_min:
            return self.u_min
        if u != u:
            raise ParameterError(f"CpuPD.command: error and rate must be finite (got {error_rad!r}, {rate_rad_s!r})")
        return u

    def __repr__(self):
        return f"CpuPD(kp={self.kp:g}, kd={self.kd:g})"


class SetPoints:
    """A piecewise-constant set point: ``angles_deg[i]`` from ``times_s[i]`` on (rate 0).

    Before ``times_s[0]`` the first angle holds. Its rate is zero everywhere, so a step of the set
    point gives no derivative kick (the D term acts on the measured roll rate).

    Parameters
    ----------
    times_s : sequence of float
        Increasing switch times, s.
    angles_deg : sequence of float
        Set points, deg, one per time.
    """

    def __init__(self, times_s, angles_deg):
        self.times_s = np.asarray(times_s, dtype=float).ravel()
        self.angles_deg = np.asarray(angles_deg, dtype=float).ravel()
        if self.times_s.size == 0 or self.times_s.size != self.angles_deg.size:
            raise ParameterError(
                f"SetPoints: times_s and angles_deg must be non-empty and of equal length "
                f"(got {self.times_s.size} and {self.angles_deg.size})")
        if not (np.all(np.isfinite(self.times_s)) and np.all(np.isfinite(self.angles_deg))):
            raise ParameterError("SetPoints: times_s and angles_deg must be finite")
        if np.any(np.diff(self.times_s) <= 0):
            raise ParameterError(f"SetPoints.times_s: must increase strictly (got {self.times_s.tolist()})")
        self._times, self._angles = self.times_s.tolist(), self.angles_deg.tolist()

    def angle_deg(self, t_s):
        """Set point at times ``t_s`` (s), deg."""
        if isinstance(t_s, float):  # one time (the loops' case): the same index without NumPy's overhead
            return self._angles[max(bisect.bisect_right(self._times, t_s) - 1, 0)]
        idx = np.clip(np.searchsorted(self.times_s, np.asarray(t_s, float), side="right") - 1, 0, None)
        out = self.angles_deg[idx]
        return float(out) if np.ndim(t_s) == 0 else out

    def rate_deg_s(self, t_s):
        """Rate of the set point, deg/s: zero."""
        if isinstance(t_s, float):
            return 0.0
        return 0.0 if np.ndim(t_s) == 0 else np.zeros(np.shape(t_s))


@dataclass(frozen=True)
class PDLoopResult:
    """Traces of one run of :func:`run_pd_loop`, one sample per command period (1 kHz).

    Attributes
    ----------
    t_s : numpy.ndarray
        Times of the control decisions, s (the command ``u[k]`` is held over ``[t_s[k], t_s[k] + 1 ms)``).
    roll_deg : numpy.ndarray
        True roll at those times, deg (unwrapped).
    roll_measured_deg : numpy.ndarray
        Roll as the controller saw it (drone encoder, or the truth), deg.
    target_deg : numpy.ndarray
        True set point / disk angle, deg.
    target_measured_deg : numpy.ndarray
        Set point / disk angle as the controller saw it, deg.
    error_deg : numpy.ndarray
        Error fed to the controller (measured target − measured roll), deg.
    error_rate_deg_s : numpy.ndarray
        Its rate fed to the controller, deg/s.
    u : numpy.ndarray
        Commands, thrust units (saturated).
    saturated_fraction : float
        Share of commands at a limit of ``u``.
    """

    t_s: np.ndarray
    roll_deg: np.ndarray
    roll_measured_deg: np.ndarray
    target_deg: np.ndarray
    target_measured_deg: np.ndarray
    error_deg: np.ndarray
    error_rate_deg_s: np.ndarray
    u: np.ndarray
    saturated_fraction: float

    def window(self, t_from_s, t_to_s=math.inf):
        """Boolean mask of the samples with ``t_from_s ≤ t < t_to_s``."""
        return (self.t_s >= t_from_s) & (self.t_s < t_to_s)

    def rmse_deg(self, t_from_s=0.0, t_to_s=math.inf):
        """RMSE of the true roll against the true target over a time window, deg."""
        m = self.window(t_from_s, t_to_s)
        return float(np.sqrt(np.mean((self.target_deg[m] - self.roll_deg[m]) ** 2)))


class _Still:
    """A reference that stays at 0° (rate 0): with it an encoder-feedback path returns minus its reading and slope."""

    @staticmethod
    def angle_deg(t_s):
        return 0.0

    @staticmethod
    def rate_deg_s(t_s):
        return 0.0


class _Pose:
    """Time and angle of a body at the start of a run, as an encoder-feedback path reads its first sample."""

    def __init__(self, time_s, angle_deg):
        self.time_s, self.roll_deg = float(time_s), float(angle_deg)


class _MeasuredTarget:
    """The target as its own encoder reads it (its latest reading and the slope of its readings),
    from an :class:`models.loop.closed_loop.EncoderFeedbackPath` of the target against :class:`_Still`.

    It is the reference of the drone's feedback path, so that the error is ``measured target −
    measured roll`` (mod 360°) and its rate ``target slope − roll slope``.
    """

    def __init__(self, path):
        self.path = path
        self._t_us = None
        self._reading = self._rate = 0.0

    def update(self, t_us):
        """Read the target's path at ``t_us`` (µs), once per command period."""
        negative_reading, negative_rate = self.path.read(t_us)
        self._reading, self._rate = -negative_reading, -(negative_rate or 0.0)

    def angle_deg(self, t_s):
        return self._reading

    def rate_deg_s(self, t_s):
        return self._rate


def _as_target(target):
    if hasattr(target, "angle_deg"):
        return target
    if callable(target):
        return FunctionDisk(target)
    try:
        value = float(target)
    except (TypeError, ValueError):
        raise ParameterError(
            f"run_pd_loop.target: must be a number, a callable of time, or have angle_deg(t_s) "
            f"(got {type(target).__name__})") from None
    return SetPoints([0.0], [value])


def run_pd_loop(target, duration_s, controller=None, params=None, extra_mass_kg=0.0, roll0_deg=0.0,
                rate0_deg_s=0.0, measurement="encoder", measure_target=False, seed=0,
                encoder_rate_hz=None, rate_window_s=RATE_WINDOW_S, drone=None):
    """Run a PD controller on the dual-copter with encoder feedback, one command per period.

    At each command tick ``t_k`` the controller reads the error ``e = target − roll`` and its rate,
    commands ``u = controller.command(e_rad, ė_rad_s)`` and the drone holds ``u`` for one period.
    With ``measurement="encoder"`` the roll is read by the drone's encoder at up to 20 kHz (every
    sub-step of the plant at the default rate) and the error and its rate are those of the
    project's one encoder-feedback loop, :class:`models.loop.closed_loop.EncoderFeedbackPath`:
    ``target − latest reading`` (wrapped to (−180°, 180°]) and the target's rate minus the
    least-squares slope of the readings over ``rate_window_s``; with ``"true"`` the controller
    sees the true roll and rate. The target's rate is taken from ``target.rate_deg_s`` (exact,
    zero for :class:`SetPoints`), or, with ``measure_target=True``, from a second (disk) encoder
    read the same way (a second :class:`~models.loop.closed_loop.EncoderFeedbackPath`).

    Parameters
    ----------
    target : SetPoints, disk of :mod:`plant.disk`, callable ``t_s -> deg``, or float
        Set point / disk trajectory, deg.
    duration_s : float
        Simulated time, s (a whole number of command periods).
    controller : object with ``command(error_rad, rate_rad_s)``, optional
        Default ``CpuPD()`` (K_P 3000, K_D 900).
    params : RigParameters, optional
    extra_mass_kg, roll0_deg, rate0_deg_s : float, optional
        Passed to :class:`plant.dualcopter.DualCopter`.
    measurement : {"encoder", "true"}, optional
    measure_target : bool, optional
        Read the target through its own encoder (the disk's) instead of knowing it exactly.
    seed : int, optional
        Seed of the drone's encoder (the disk's encoder takes ``seed + 1``).
    encoder_rate_hz : float, optional
        Encoder sample rate, Hz; a divisor of the plant's sub-step rate, at most 20 kHz
        (default: the sub-step rate, 20 kHz).
    rate_window_s : float, optional
        Window of the rate estimate, s.
    drone : DualCopter, optional
        Run this drone (its parameters win over ``params``/``extra_mass_kg``/``roll0_deg``).

    Returns
    -------
    PDLoopResult
    """
    params = (drone.params if drone is not None else None) or params or RigParameters()
    controller = CpuPD() if controller is None else controller
    if measurement not in ("encoder", "true"):
        raise ParameterError(f"run_pd_loop.measurement: must be 'encoder' or 'true' (got {measurement!r})")
    period = params.command_period_s
    n_periods = int(round(duration_s / period))
    if n_periods < 1 or abs(duration_s / period - n_periods) > 1e-6:
        raise ParameterError(
            f"run_pd_loop.duration_s: must be a positive multiple of the command period {period} s (got {duration_s!r})")
    substep_rate = 1.0 / params.substep_s
    encoder_rate_hz = min(substep_rate, params.encoder_max_rate_hz) if encoder_rate_hz is None else encoder_rate_hz
    drone_encoder = Encoder(seed=seed, params=params)
    drone_encoder.sample_times(0.0, 0.0, encoder_rate_hz)  # refuses rates above the encoder's limit
    stride_f = substep_rate / encoder_rate_hz
    stride = int(round(stride_f))
    if stride < 1 or abs(stride_f - stride) > 1e-6 or params.substeps_per_command % stride:
        raise ParameterError(
            f"run_pd_loop.encoder_rate_hz: must divide the sub-step rate {substep_rate:g} Hz into whole "
            f"sub-steps within a command period (got {encoder_rate_hz!r})")
    if not rate_window_s > 0:
        raise ParameterError(f"run_pd_loop.rate_window_s: must be > 0 s (got {rate_window_s!r})")
    target = _as_target(target)
    target_encoder = Encoder(seed=seed + 1, params=params) if measure_target else None
    if drone is None:
        drone = DualCopter(params, extra_mass_kg=extra_mass_kg, roll0_deg=roll0_deg, rate0_deg_s=rate0_deg_s)

    from models.loop.closed_loop import EncoderFeedbackPath

    t0 = drone.time_s
    measured_target = None
    if measure_target:
        measured_target = _MeasuredTarget(EncoderFeedbackPath(_Pose(t0, target.angle_deg(t0)), target_encoder, _Still(),
                                                              window_s=rate_window_s))
    feedback = None
    if measurement == "encoder":
        feedback = EncoderFeedbackPath(drone, drone_encoder, measured_target or target, window_s=rate_window_s)

    out = {k: np.empty(n_periods) for k in ("t", "roll", "roll_m", "tgt", "tgt_m", "err", "derr", "u")}
    deg = math.pi / 180.0
    u_lo, u_hi = getattr(controller, "u_min", params.u_min), getattr(controller, "u_max", params.u_max)
    n_saturated = 0
    for k in range(n_periods):
        t_now = drone.time_s
        t_us = round(t_now * 1e6)
        roll_true = drone.roll_deg
        tgt_true = float(target.angle_deg(t_now))
        if measured_target is not None:
            measured_target.update(t_us)
        if feedback is not None:  # the error and its rate as EncoderFeedbackPath measures them
            err, derr = feedback.read(t_us)
            derr = 0.0 if derr is None else derr
        else:
            tgt_m = measured_target.angle_deg(t_now) if measured_target else tgt_true
            tgt_rate = measured_target.rate_deg_s(t_now) if measured_target else float(target.rate_deg_s(t_now))
            err, derr = tgt_m - roll_true, tgt_rate - drone.rate_deg_s
        u = controller.command(err * deg, derr * deg)
        n_saturated += (u >= u_hi) or (u <= u_lo)
        t_sub, roll_sub = drone.step(u, period)
        if feedback is not None:
            feedback.observe_plant(t_sub[stride::stride], roll_sub[stride::stride])
        if measured_target is not None:
            measured_target.path.observe_plant(t_sub[stride::stride], target.angle_deg(t_sub[stride::stride]))
        out["t"][k], out["roll"][k] = t_now, roll_true
        out["tgt"][k], out["err"][k], out["derr"][k], out["u"][k] = tgt_true, err, derr, u
    # what the controller saw: the encoders' readings at the ticks (each a fixed function of the
    # angle: the readings the paths hold, taken here in one call)
    out["roll_m"] = drone_encoder.read(out["roll"]) if measurement == "encoder" else out["roll"]
    out["tgt_m"] = target_encoder.read(out["tgt"]) if measure_target else out["tgt"]
    return PDLoopResult(
        t_s=out["t"], roll_deg=out["roll"], roll_measured_deg=out["roll_m"], target_deg=out["tgt"],
        target_measured_deg=out["tgt_m"], error_deg=out["err"], error_rate_deg_s=out["derr"], u=out["u"],
        saturated_fraction=n_saturated / n_periods)
