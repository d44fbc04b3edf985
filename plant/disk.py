"""How the disk with the horizon pattern turns: motorised at constant speed, by hand, or any function.

Every disk has ``angle_deg(t_s)`` and ``rate_deg_s(t_s)``, vectorised: a scalar time gives a
float, an array of times an array. Angles are unwrapped (the disk turns through many turns).
Before ``t = 0`` every disk rests at its initial angle (except a :class:`FunctionDisk`, which is
what its function says).

A scalar time (a Python ``int`` or ``float``) is evaluated in plain Python floats, about twenty
times faster than through NumPy's 0-d arrays (the closed loop asks once per millisecond), with the
same operations in the same order: NumPy's scalar arithmetic and power are the C library's, as
Python's, so both give the same bits (``tests/test_disk.py`` checks it). Arrays keep the NumPy
form, whose vectorised ``**`` may round differently in the last bit.
"""

import bisect
import math
from dataclasses import dataclass

import numpy as np

from plant.errors import ParameterError
from plant.rig import RigParameters

__all__ = ["ConstantSpeedDisk", "HandTurn", "HandTurnsDisk", "FunctionDisk"]

_DEFAULT = RigParameters()


def _as_output(values, t_s):
    """Return a float for a scalar time, else the array."""
    return float(values) if np.ndim(t_s) == 0 else values


def _is_scalar(t_s):
    """True for a plain Python number (``bool`` excluded), the input of the fast scalar form."""
    return isinstance(t_s, (float, int)) and not isinstance(t_s, bool)


def _maximum(a, b):
    """``numpy.maximum`` of two floats (``a`` when ``a >= b``, signed zeros included)."""
    return a if a >= b else b


def _clip01(x):
    """``numpy.clip(x, 0.0, 1.0)`` of a float, as NumPy orders its two comparisons."""
    x = x if x > 0.0 else 0.0
    return x if x < 1.0 else 1.0


def _check_finite(owner, name, value):
    if not math.isfinite(float(value)):
        raise ParameterError(f"{owner}.{name}: must be finite (got {value!r})")


class ConstantSpeedDisk:
    """The disk on the motorised wheel: it spins up smoothly, then turns at constant speed.

    During the spin-up (``0 ≤ t < spin_up_s``) the rate follows the smooth step
    ``speed · (3x² − 2x³)``, ``x = t / spin_up_s`` (zero angular acceleration at both ends, as a
    wheel motor's speed controller gives; [chosen]); afterwards it stays at ``speed_deg_s``.

    Parameters
    ----------
    speed_deg_s : float
        The constant speed, deg/s (negative turns clockwise).
    spin_up_s : float, optional
        Duration of the spin-up, s (default ``RigParameters.disk_spin_up_s`` = 2 s; 0 starts at
        full speed).
    angle0_deg : float, optional
        Angle at ``t ≤ 0``, deg.
    """

    def __init__(self, speed_deg_s, spin_up_s=None, angle0_deg=0.0):
        spin_up_s = _DEFAULT.disk_spin_up_s if spin_up_s is None else spin_up_s
        for name, value in (("speed_deg_s", speed_deg_s), ("spin_up_s", spin_up_s), ("angle0_deg", angle0_deg)):
            _check_finite("ConstantSpeedDisk", name, value)
        if spin_up_s < 0:
            raise ParameterError(f"ConstantSpeedDisk.spin_up_s: must be >= 0 s (got {spin_up_s!r})")
        self.speed_deg_s = float(speed_deg_s)
        self.spin_up_s = float(spin_up_s)
        self.angle0_deg = float(angle0_deg)

    def angle_deg(self, t_s):
        """Disk angle at times ``t_s`` (s), deg."""
        if _is_scalar(t_s):
            return self._angle_scalar(float(t_s))
        t = np.asarray(t_s, dtype=float)
        v, T = self.speed_deg_s, self.spin_up_s
        if T == 0:
            travel = v * np.maximum(t, 0.0)
        else:
            x = np.clip(t / T, 0.0, 1.0)
            ramp = v * T * (x ** 3 - 0.5 * x ** 4)
            travel = ramp + v * np.maximum(t - T, 0.0)
        return _as_output(self.angle0_deg + travel, t_s)

    def rate_deg_s(self, t_s):
        """Disk rate at times ``t_s`` (s), deg/s."""
        if _is_scalar(t_s):
            return self._rate_scalar(float(t_s))
        t = np.asarray(t_s, dtype=float)
        v, T = self.speed_deg_s, self.spin_up_s
        if T == 0:
            rate = np.where(t >= 0.0, v, 0.0)
        else:
            x = np.clip(t / T, 0.0, 1.0)
            rate = v * (3.0 * x ** 2 - 2.0 * x ** 3)
        return _as_output(np.asarray(rate, dtype=float), t_s)

    def _angle_scalar(self, t):
        """:meth:`angle_deg` at one time ``t`` (s, float), in Python floats (same operations)."""
        v, T = self.speed_deg_s, self.spin_up_s
        if T == 0:
            return self.angle0_deg + v * _maximum(t, 0.0)
        x = _clip01(t / T)
        ramp = v * T * (x ** 3 - 0.5 * x ** 4)
        return self.angle0_deg + (ramp + v * _maximum(t - T, 0.0))

    def _rate_scalar(self, t):
        """:meth:`rate_deg_s` at one time ``t`` (s, float), in Python floats (same operations)."""
        v, T = self.speed_deg_s, self.spin_up_s
        if T == 0:
            return v if t >= 0.0 else 0.0
        x = _clip01(t / T)
        return v * (3.0 * x ** 2 - 2.0 * x ** 3)


@dataclass(frozen=True)
class HandTurn:
    """One turn of the disk by hand: start at ``start_s``, reach ``target_deg`` after ``duration_s``.

    Attributes
    ----------
    start_s : float
        Start of the turn, s.
    target_deg : float
        Angle reached at the end, deg (unwrapped).
    duration_s : float
        Duration, s (default ``RigParameters.hand_turn_duration_s``).
    """

    start_s: float
    target_deg: float
    duration_s: float = _DEFAULT.hand_turn_duration_s


class HandTurnsDisk:
    """The disk turned by hand: smooth minimum-jerk turns to given angles at given times.

    Each turn goes from the previous angle to its target along the minimum-jerk profile
    ``θ0 + (θ1 − θ0)(10s³ − 15s⁴ + 6s⁵)``, ``s = (t − start)/duration`` (Flash & Hogan 1985: the
    profile of human point-to-point arm movements [other]); between turns the disk rests.

    Parameters
    ----------
    moves : sequence of HandTurn or of tuples ``(start_s, target_deg[, duration_s])``
        The turns, in time order, not overlapping.
    angle0_deg : float, optional
        Angle before the first turn, deg.

    Raises
    ------
    plant.errors.ParameterError
        If a turn has a non-positive duration or starts before the previous one ends.
    """

    def __init__(self, moves, angle0_deg=0.0):
        _check_finite("HandTurnsDisk", "angle0_deg", angle0_deg)
        turns = [m if isinstance(m, HandTurn) else HandTurn(*m) for m in moves]
        end_prev = -math.inf
        for i, m in enumerate(turns):
            for name in ("start_s", "target_deg", "duration_s"):
                _check_finite("HandTurnsDisk", f"moves[{i}].{name}", getattr(m, name))
            if m.duration_s <= 0:
                raise ParameterError(f"HandTurnsDisk.moves[{i}].duration_s: must be > 0 s (got {m.duration_s!r})")
            if m.start_s < end_prev - 1e-12:
                raise ParameterError(
                    f"HandTurnsDisk.moves[{i}].start_s: must be >= the end of the previous turn, "
                    f"{end_prev!r} s (got {m.start_s!r})")
            end_prev = m.start_s + m.duration_s
        self.moves = tuple(turns)
        self.angle0_deg = float(angle0_deg)
        self._starts = np.array([m.start_s for m in turns], dtype=float)
        self._durations = np.array([m.duration_s for m in turns], dtype=float)
        targets = np.array([m.target_deg for m in turns], dtype=float)
        self._froms = np.concatenate([[self.angle0_deg], targets[:-1]]) if turns else np.array([])
        self._targets = targets
        # the same numbers as Python floats, for the scalar form
        self._start_list = self._starts.tolist()
        self._turn_list = list(zip(self._starts.tolist(), self._durations.tolist(), self._froms.tolist(),
                                   targets.tolist()))

    def _scalar_phase(self, t):
        """The last turn started at ``t`` (s, float) and its phase s, or None before the first."""
        idx = bisect.bisect_right(self._start_list, t) - 1
        if idx < 0:
            return None
        start, duration, start_deg, target_deg = self._turn_list[idx]
        s = _clip01((t - start) / duration)
        return s, duration, start_deg, target_deg

    def _segment(self, t):
        """Index of the last turn started at each time (−1 before the first) and its phase s."""
        idx = np.searchsorted(self._starts, t, side="right") - 1
        safe = np.maximum(idx, 0)
        s = np.clip((t - self._starts[safe]) / self._durations[safe], 0.0, 1.0)
        return idx, safe, s

    def angle_deg(self, t_s):
        """Disk angle at times ``t_s`` (s), deg."""
        if _is_scalar(t_s):
            phase = self._scalar_phase(float(t_s))
            if phase is None:
                return self.angle0_deg
            s, _, start_deg, target_deg = phase
            return start_deg + (target_deg - start_deg) * (s ** 3 * (10.0 - 15.0 * s + 6.0 * s ** 2))
        t = np.asarray(t_s, dtype=float)
        if not self.moves:
            return _as_output(np.full(t.shape, self.angle0_deg), t_s)
        idx, safe, s = self._segment(t)
        shape = s ** 3 * (10.0 - 15.0 * s + 6.0 * s ** 2)
        angle = self._froms[safe] + (self._targets[safe] - self._froms[safe]) * shape
        return _as_output(np.where(idx < 0, self.angle0_deg, angle), t_s)

    def rate_deg_s(self, t_s):
        """Disk rate at times ``t_s`` (s), deg/s."""
        if _is_scalar(t_s):
            phase = self._scalar_phase(float(t_s))
            if phase is None:
                return 0.0
            s, duration, start_deg, target_deg = phase
            return (target_deg - start_deg) * (30.0 * s ** 2 * (1.0 - s) ** 2 / duration)
        t = np.asarray(t_s, dtype=float)
        if not self.moves:
            return _as_output(np.zeros(t.shape), t_s)
        idx, safe, s = self._segment(t)
        dshape = 30.0 * s ** 2 * (1.0 - s) ** 2 / self._durations[safe]
        rate = (self._targets[safe] - self._froms[safe]) * dshape
        return _as_output(np.where(idx < 0, 0.0, rate), t_s)


class FunctionDisk:
    """A disk that turns as any user function of time says.

    Parameters
    ----------
    angle_fn : callable
        ``angle_fn(t_s) -> angle_deg``; called with a NumPy array where possible, else element by
        element.
    rate_fn : callable, optional
        ``rate_fn(t_s) -> rate_deg_s``. Default: the central difference of ``angle_fn`` with a
        step of ``difference_step_s``.
    difference_step_s : float, optional
        Step of the numerical derivative, s. [chosen] 1e-4 s: far below the time scale of any
        hand or wheel motion, far above the rounding error of angles of a few thousand degrees.
    """

    def __init__(self, angle_fn, rate_fn=None, difference_step_s=1e-4):
        if not callable(angle_fn):
            raise ParameterError(f"FunctionDisk.angle_fn: must be callable (got {angle_fn!r})")
        if rate_fn is not None and not callable(rate_fn):
            raise ParameterError(f"FunctionDisk.rate_fn: must be callable or None (got {rate_fn!r})")
        if not difference_step_s > 0:
            raise ParameterError(f"FunctionDisk.difference_step_s: must be > 0 s (got {difference_step_s!r})")
        self.angle_fn = angle_fn
        self.rate_fn = rate_fn
        self.difference_step_s = float(difference_step_s)

    @staticmethod
    def _evaluate(fn, t):
        try:
            out = np.asarray(fn(t), dtype=float)
            if out.shape == t.shape:
                return out
        except (TypeError, ValueError):
            pass
        return np.array([float(fn(float(x))) for x in t.ravel()], dtype=float).reshape(t.shape)

    def angle_deg(self, t_s):
        """Disk angle at times ``t_s`` (s), deg."""
        t = np.asarray(t_s, dtype=float)
        return _as_output(self._evaluate(self.angle_fn, t), t_s)

    def rate_deg_s(self, t_s):
        """Disk rate at times ``t_s`` (s), deg/s."""
        t = np.asarray(t_s, dtype=float)
        if self.rate_fn is not None:
            return _as_output(self._evaluate(self.rate_fn, t), t_s)
        h = self.difference_step_s
        rate = (self._evaluate(self.angle_fn, t + h) - self._evaluate(self.angle_fn, t - h)) / (2.0 * h)
        return _as_output(rate, t_s)
