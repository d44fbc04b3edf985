"""How well the drone tracks the disk: RMSE after the plant's delay, and when the line is lost.

The paper ("Experiments"): the disk turns at a constant speed for 10 s; the second half (5 s) is
analysed; the RMSE between the disk's and the drone's encoders is computed "after correction for
the delay, induced by the overall motor plant (on order of 100-150 ms)". We correct by the shift
that minimises the RMSE: the drone's trace at t + s is compared with the disk's at t, for s in
0..300 ms in 1 ms steps (:data:`MAX_SHIFT_S`), and shorter than one period of the error
(360°, or 180° on the spiking path, over the disk's mean speed: at constant speed the error
repeats every turn, so a longer shift would only alias a shorter one).

Modulo. The CPU path knows the dark side of the line (θ ∈ (-180°, 180°]), so its error is taken
modulo 360°. The spiking path's estimate is axial (θ ∈ (-90°, 90°)): its PD brings the drone onto
the line with either side up, and it may track 180° off, which is as good a track of the line. Its
error is therefore taken modulo 180° [chosen]. A run that slips by 180° halfway is then not
penalised for the slip itself, only for the error during it.

Lost track [chosen] (:func:`lost_track_rule`): the line is lost when the RMSE after the shift
exceeds :data:`LOST_RMSE_DEG` (20°: a drone that has lost the line has an error spread over the
whole range, an RMSE of about 104° modulo 360° and 52° modulo 180°; tracking near the limit stays
well below 20°), or when the drone's mean speed over the window departs from the disk's by more
than :data:`LOST_SPEED_FRACTION` (10 %: a drone that slips whole turns can have a moderate RMSE
modulo 180° but not the disk's speed). The speed rule applies only where the disk turns at
:data:`MIN_SPEED_FOR_RULE_DEG_S` or more, since a relative speed of a still disk means nothing.
"""

from dataclasses import asdict, dataclass

import numpy as np

from plant.angles import axial_difference, full_difference
from models.errors import ModelError

__all__ = [
    "MAX_SHIFT_S",
    "WINDOW_S",
    "LOST_RMSE_DEG",
    "LOST_SPEED_FRACTION",
    "MIN_SPEED_FOR_RULE_DEG_S",
    "MetricsError",
    "TrackingMetrics",
    "tracking_metrics",
    "set_point_rmse",
    "lost_track_rule",
    "modulo_for_path",
]

#: Largest plant delay searched (s); the paper's is 100-150 ms.
MAX_SHIFT_S = 0.3
#: Analysis window (s): the last 5 s of a 10 s run [paper, "Experiments"].
WINDOW_S = 5.0
#: RMSE above which the line counts as lost (°) [chosen, module docstring].
LOST_RMSE_DEG = 20.0
#: Relative departure of the drone's mean speed from the disk's that counts as lost [chosen].
LOST_SPEED_FRACTION = 0.10
#: Disk speed from which the speed rule applies (°/s) [chosen]: below it the rule is off.
MIN_SPEED_FOR_RULE_DEG_S = 50.0


class MetricsError(ModelError, ValueError):
    """Traces that cannot be scored: the message names the quantity, its value and the limit."""


@dataclass(frozen=True)
class TrackingMetrics:
    """Scores of one run over its analysis window.

    Attributes
    ----------
    rmse_deg : float
        RMSE (°) between the drone and the disk after the best shift.
    shift_s : float
        That shift (s): the loop's delay, mostly the motor plant's.
    rmse_unshifted_deg : float
        RMSE (°) without the shift.
    modulo_deg : float
        360 or 180: the modulo of the error.
    drone_speed_deg_s, disk_speed_deg_s : float
        Mean speeds over the window (°/s), from the unwrapped encoder traces.
    lost_track : bool
        :func:`lost_track_rule`.
    window_s : float
        Length of the analysis window (s).
    """

    rmse_deg: float
    shift_s: float
    rmse_unshifted_deg: float
    modulo_deg: float
    drone_speed_deg_s: float
    disk_speed_deg_s: float
    lost_track: bool
    window_s: float

    def to_dict(self):
        """As a JSON-serialisable dict."""
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v)) for k, v in asdict(self).items()}


def modulo_for_path(path):
    """180 for the spiking path (axial estimate), 360 otherwise."""
    return 180.0 if path == "snn" else 360.0


def _difference(a, b, modulo):
    return axial_difference(a, b) if modulo == 180.0 else full_difference(a, b)


def _unwrap_deg(angle_deg):
    return np.degrees(np.unwrap(np.radians(np.asarray(angle_deg, dtype=float))))


def lost_track_rule(rmse_deg, drone_speed_deg_s, disk_speed_deg_s):
    """Whether the drone lost the line (module docstring); NaN RMSE counts as lost."""
    if not np.isfinite(rmse_deg) or rmse_deg > LOST_RMSE_DEG:
        return True
    if abs(disk_speed_deg_s) >= MIN_SPEED_FOR_RULE_DEG_S:
        return bool(abs(drone_speed_deg_s - disk_speed_deg_s) > LOST_SPEED_FRACTION * abs(disk_speed_deg_s))
    return False


def tracking_metrics(t_s, drone_deg, disk_deg, *, modulo_deg=360.0, window_s=WINDOW_S,
                     max_shift_s=MAX_SHIFT_S):
    """RMSE of the drone against the disk over the last ``window_s``, after the best delay.

    Parameters
    ----------
    t_s : array_like
        Sample times (s), uniformly spaced (the loop's 1 kHz).
    drone_deg, disk_deg : array_like
        Encoder readings (°), wrapped or not.
    modulo_deg : {360, 180}
        Modulo of the error (:func:`modulo_for_path`).
    window_s : float
        Analysis window (s), taken at the end of the run.
    max_shift_s : float
        Largest delay searched (s); the search runs over 0..max_shift_s in sample steps.

    Returns
    -------
    TrackingMetrics

    Raises
    ------
    MetricsError
        When the traces differ in length, are not uniformly sampled, or are shorter than
        ``window_s + max_shift_s``.
    """
    t = np.asarray(t_s, dtype=float)
    drone = np.asarray(drone_deg, dtype=float)
    disk = np.asarray(disk_deg, dtype=float)
    modulo = float(modulo_deg)
    if modulo not in (180.0, 360.0):
        raise MetricsError(f"tracking_metrics.modulo_deg: must be 180 or 360 (got {modulo_deg})")
    if not (len(t) == len(drone) == len(disk)):
        raise MetricsError(f"tracking_metrics: traces of lengths {len(t)}, {len(drone)}, {len(disk)} differ")
    if len(t) < 3:
        raise MetricsError(f"tracking_metrics: {len(t)} samples; need at least 3")
    dt = float(np.median(np.diff(t)))
    if not (dt > 0 and np.allclose(np.diff(t), dt, rtol=1e-6, atol=1e-9)):
        raise MetricsError("tracking_metrics.t_s: must be uniformly spaced and increasing")
    n_window = int(round(window_s / dt))
    n_shift = int(round(max_shift_s / dt))
    if n_window < 2 or n_window + n_shift > len(t):
        raise MetricsError(
            f"tracking_metrics: the run has {len(t) * dt:.3f} s; the window ({window_s} s) plus the "
            f"largest shift ({max_shift_s} s) need {(n_window + n_shift) * dt:.3f} s")
    end = len(t)
    start = end - n_window
    drone_window = drone[start:end]
    window_time = (n_window - 1) * dt
    drone_unwrapped = _unwrap_deg(drone_window)
    disk_unwrapped = _unwrap_deg(disk[start:end])
    drone_speed = float((drone_unwrapped[-1] - drone_unwrapped[0]) / window_time)
    disk_speed = float((disk_unwrapped[-1] - disk_unwrapped[0]) / window_time)
    # At constant speed the error repeats every turn of the modulo (360°/speed: 300 ms at
    # 1200 °/s): a delay is defined only up to that period, so shorter shifts alone are searched.
    if abs(disk_speed) > 0:
        n_shift = min(n_shift, max(0, int(np.floor(modulo / abs(disk_speed) / dt)) - 1))
    rmse_by_shift = np.empty(n_shift + 1)
    for shift in range(n_shift + 1):
        err = _difference(drone_window, disk[start - shift:end - shift], modulo)
        rmse_by_shift[shift] = float(np.sqrt(np.mean(np.square(err))))
    unshifted = float(rmse_by_shift[0])
    best_shift = int(np.argmin(rmse_by_shift))
    best_rmse = float(rmse_by_shift[best_shift])
    return TrackingMetrics(
        rmse_deg=best_rmse, shift_s=best_shift * dt, rmse_unshifted_deg=unshifted, modulo_deg=modulo,
        drone_speed_deg_s=drone_speed, disk_speed_deg_s=disk_speed,
        lost_track=lost_track_rule(best_rmse, drone_speed, disk_speed), window_s=n_window * dt)


def set_point_rmse(drone_deg, set_point_deg):
    """RMSE (°) of the drone about a set point over the whole run (Table I: "runs of 10 seconds").

    Parameters
    ----------
    drone_deg : array_like
        Drone encoder (°).
    set_point_deg : float or array_like
        Reference (°).
    """
    err = full_difference(np.asarray(drone_deg, dtype=float), set_point_deg)
    return float(np.sqrt(np.mean(np.square(err))))
