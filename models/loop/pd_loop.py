"""The CPU PD on the rig with encoder feedback: one command per period, the error measured by the
closed loop's encoder-feedback path (:class:`models.loop.paths.EncoderFeedbackPath`), so that
every experiment with encoder feedback (Table I on either controller, the rig's calibration) sees
the same measurement.
"""

import math
from dataclasses import dataclass

import numpy as np

from models.control.controller_cpu import RATE_WINDOW_S, CpuPD, SetPoints
from models.loop.paths import EncoderFeedbackPath
from plant.disk import FunctionDisk
from plant.dualcopter import DualCopter
from plant.encoders import Encoder
from plant.errors import ParameterError
from plant.rig import RigParameters

__all__ = ["PDLoopResult", "run_pd_loop"]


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
    from an :class:`models.loop.paths.EncoderFeedbackPath` of the target against :class:`_Still`.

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
    project's one encoder-feedback loop, :class:`models.loop.paths.EncoderFeedbackPath`:
    ``target − latest reading`` (wrapped to (−180°, 180°]) and the target's rate minus the
    least-squares slope of the readings over ``rate_window_s``; with ``"true"`` the controller
    sees the true roll and rate. The target's rate is taken from ``target.rate_deg_s`` (exact,
    zero for :class:`SetPoints`), or, with ``measure_target=True``, from a second (disk) encoder
    read the same way (a second :class:`~models.loop.paths.EncoderFeedbackPath`).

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
