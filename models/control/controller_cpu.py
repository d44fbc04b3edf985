"""The CPU PD controller of the paper, its gains, and the set points it follows.

The loop that runs it on the rig with encoder feedback is :func:`models.loop.pd_loop.run_pd_loop`
(the loop's room: it measures through the closed loop's encoder-feedback path).

``u = K_P·e + K_D·ė`` with the error ``e`` in radians (set point − roll, or disk − drone), limited to
the paper's ``u ∈ [−3700, 3700]``; no integral term, no adaptation. The paper's gains: the CPU
vision loop ``K_P = 3000, K_D = 900`` (angles in (−180°, 180°)) and the Loihi vision loop
``K_P = 2000, K_D = 600`` (angles in (−90°, 90°)) [paper]. The encoder experiments of the paper
do not state their gains; :func:`models.loop.pd_loop.run_pd_loop` defaults to the CPU loop's.
"""

import bisect
import math

import numpy as np

from plant.errors import ParameterError
from plant.rig import RigParameters

__all__ = ["CpuPD", "CPU_VISION_GAINS", "LOIHI_VISION_GAINS", "SetPoints", "RATE_WINDOW_S"]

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
