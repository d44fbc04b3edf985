"""The rotary encoders on the drone's and the disk's axes (CUI AMT22 in the paper).

A reading is the true angle plus a fixed, smooth, angle-dependent error, quantised to the
resolution:

    reading = resolution · round((θ + e(θ)) / resolution),
    e(θ) = offset + a1 sin(θ + φ1) + a2 sin(2θ + φ2)

(an offset, the eccentricity of the code disk, and its ovality: the usual error terms of a
rotary encoder [chosen]). ``offset``, ``a1``, ``a2``, ``φ1``, ``φ2`` are drawn once from the seed,
uniformly with ``|offset| ≤ 0.05°``, ``a1 ≤ 0.06°``, ``a2 ≤ 0.04°`` (the bounds are
``RigParameters.encoder_*_max_deg``), so ``|e| ≤ 0.15°`` and, with the rounding of at most half a
resolution step (0.05°), ``|reading − θ| ≤ 0.2°``, the paper's accuracy. Readings are unwrapped (the host counts the
turns of the absolute single-turn encoder); ask ``read(..., wrapped=True)`` for (−180°, 180°].

The formula is written once, in the compiled :func:`reading_deg` (and :func:`_error_deg` for ``e``),
which :meth:`Encoder.read` applies to each angle and which a compiled kernel may call itself
with :attr:`Encoder.terms` (the closed loop's encoder feedback reads the encoder inside its
kernel): the same operations as NumPy's ``radians``, ``sin`` and ``round`` (round half to even),
so the readings are those of the NumPy form of the formula (``tests/test_encoders.py``).
"""

import math

import numpy as np
from numba import njit

from plant.angles import wrap_full
from plant.errors import ParameterError
from plant.rig import RigParameters

__all__ = ["Encoder", "reading_deg", "T_OFFSET", "T_ECCENTRICITY", "T_OVALITY", "T_PHASE1", "T_PHASE2",
           "T_RESOLUTION"]

#: Positions in :attr:`Encoder.terms` (float64): offset, eccentricity and ovality amplitudes (°),
#: their phases (rad) and the resolution (°).
T_OFFSET, T_ECCENTRICITY, T_OVALITY, T_PHASE1, T_PHASE2, T_RESOLUTION = range(6)


@njit(cache=True, nogil=True)
def _error_deg(angle_deg, terms):
    """``e(θ)`` of one angle (°), deg, for an encoder's :attr:`Encoder.terms`."""
    theta = np.radians(angle_deg)
    return (terms[T_OFFSET] + terms[T_ECCENTRICITY] * math.sin(theta + terms[T_PHASE1])
            + terms[T_OVALITY] * math.sin(2.0 * theta + terms[T_PHASE2]))


@njit(cache=True, nogil=True)
def reading_deg(angle_deg, terms):
    """The (unwrapped) reading of one true angle (°), deg, for an encoder's :attr:`Encoder.terms`:
    ``resolution · round((θ + e(θ)) / resolution)``."""
    q = terms[T_RESOLUTION]
    return np.rint((angle_deg + _error_deg(angle_deg, terms)) / q) * q


@njit(cache=True, nogil=True)
def _apply(angles_deg, terms, out, reading):
    """``out[i]`` = the reading (or, with ``reading`` False, ``e``) of ``angles_deg[i]``."""
    for i in range(angles_deg.shape[0]):
        out[i] = reading_deg(angles_deg[i], terms) if reading else _error_deg(angles_deg[i], terms)


class Encoder:
    """A rotary encoder: 0.1° resolution, 0.2° accuracy, at most 20 kHz.

    Parameters
    ----------
    seed : int, optional
        Seed of this encoder's fixed error pattern.
    params : RigParameters, optional
        Source of the resolution, the accuracy and the highest sample rate.

    Attributes
    ----------
    offset_deg, eccentricity_deg, ovality_deg : float
        The error terms drawn from the seed, deg.
    terms : numpy.ndarray
        Those terms, their phases and the resolution as float64 at :data:`T_OFFSET` …
        :data:`T_RESOLUTION`: the argument of :func:`reading_deg`.
    """

    def __init__(self, seed=0, params=None):
        self.params = params = RigParameters() if params is None else params
        self.seed = seed
        self.resolution_deg = params.encoder_resolution_deg
        self.accuracy_deg = params.encoder_accuracy_deg
        self.max_rate_hz = params.encoder_max_rate_hz
        rng = np.random.default_rng(seed)
        self.offset_deg = float(rng.uniform(-1.0, 1.0) * params.encoder_offset_max_deg)
        self.eccentricity_deg = float(rng.uniform(0.0, 1.0) * params.encoder_eccentricity_max_deg)
        self.ovality_deg = float(rng.uniform(0.0, 1.0) * params.encoder_ovality_max_deg)
        self._phase1 = float(rng.uniform(0.0, 2.0 * math.pi))
        self._phase2 = float(rng.uniform(0.0, 2.0 * math.pi))
        self.terms = np.array([self.offset_deg, self.eccentricity_deg, self.ovality_deg, self._phase1, self._phase2,
                               self.resolution_deg], dtype=np.float64)

    def _each(self, angle_deg, reading):
        """The reading (or ``e``) of each angle: a float for a scalar, else an array of its shape."""
        if isinstance(angle_deg, float):
            return reading_deg(angle_deg, self.terms) if reading else _error_deg(angle_deg, self.terms)
        a = np.asarray(angle_deg, dtype=float)
        if a.ndim == 0:
            return self._each(float(a), reading)
        flat = np.ascontiguousarray(a).reshape(-1)
        out = np.empty(flat.shape[0])
        _apply(flat, self.terms, out, reading)
        return out.reshape(a.shape)

    def error_deg(self, angle_deg):
        """The smooth error ``e(θ)`` before rounding, deg (|e| ≤ accuracy − resolution/2)."""
        return self._each(angle_deg, reading=False)

    def read(self, angle_deg, wrapped=False):
        """Read the encoder at true angle(s) ``angle_deg``.

        Parameters
        ----------
        angle_deg : float or array_like
            True angle(s), deg.
        wrapped : bool, optional
            Return the reading in (−180°, 180°] instead of unwrapped.

        Returns
        -------
        float or numpy.ndarray
            Measured angle(s), deg: multiples of the resolution, within the accuracy of the truth.
        """
        reading = self._each(angle_deg, reading=True)
        if wrapped:
            reading = wrap_full(reading)
            return float(reading) if np.ndim(reading) == 0 else reading
        return reading

    def sample_times(self, t_start_s, t_end_s, rate_hz=None):
        """Sample times from ``t_start_s`` up to ``t_end_s`` (inclusive where it falls), s.

        Parameters
        ----------
        t_start_s, t_end_s : float
            Interval, s.
        rate_hz : float, optional
            Sample rate, Hz (default and highest: ``max_rate_hz`` = 20 kHz).

        Raises
        ------
        plant.errors.ParameterError
            If ``rate_hz`` is not positive or exceeds the encoder's highest rate.
        """
        rate_hz = self.max_rate_hz if rate_hz is None else rate_hz
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= self.max_rate_hz):
            raise ParameterError(
                f"Encoder.rate_hz: must be in (0, {self.max_rate_hz:g}] Hz, the encoder's SPI limit (got {rate_hz!r})")
        if not t_end_s >= t_start_s:
            raise ParameterError(f"Encoder.t_end_s: must be >= t_start_s = {t_start_s!r} (got {t_end_s!r})")
        n = int(math.floor((t_end_s - t_start_s) * rate_hz + 1e-9)) + 1
        return t_start_s + np.arange(n) / rate_hz

    def sample(self, trajectory, t_start_s, t_end_s, rate_hz=None, wrapped=False):
        """Sample a trajectory through the encoder.

        Parameters
        ----------
        trajectory : callable or object with ``angle_deg(t_s)``
            True angle as a function of time, deg (a disk of :mod:`plant.disk`, or
            ``lambda t: ...``, or a tuple ``(t_s, angle_deg)`` of samples, interpolated linearly).
        t_start_s, t_end_s : float
            Interval, s.
        rate_hz : float, optional
            Sample rate, at most 20 kHz (default 20 kHz).
        wrapped : bool, optional
            Readings in (−180°, 180°] instead of unwrapped.

        Returns
        -------
        t_s, reading_deg : numpy.ndarray
        """
        t = self.sample_times(t_start_s, t_end_s, rate_hz)
        if isinstance(trajectory, tuple) and len(trajectory) == 2:
            true = np.interp(t, np.asarray(trajectory[0], float), np.asarray(trajectory[1], float))
        elif hasattr(trajectory, "angle_deg"):
            true = np.asarray(trajectory.angle_deg(t), dtype=float)
        elif callable(trajectory):
            true = np.asarray(trajectory(t), dtype=float)
        else:
            raise ParameterError(
                f"Encoder.sample: trajectory must be callable, have angle_deg(t_s), or be (t_s, angle_deg) "
                f"(got {type(trajectory).__name__})")
        return t, self.read(true, wrapped=wrapped)
