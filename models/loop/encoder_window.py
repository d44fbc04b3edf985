"""The encoder feedback's readings and the least-squares slope over their window, compiled.

One call of :func:`observe_window` per loop period does what
:class:`models.loop.paths.EncoderFeedbackPath` needs of the period's encoder samples: read the
encoder at each sample (:func:`plant.encoders.reading_deg`, or take readings made outside), append
them to the buffer, find the window of the last ``window_s`` and compute the slope of the readings
over it. The slope is the NumPy expression of the path, bit for bit::

    tc = tw - numpy.sum(tw) / n
    slope = numpy.dot(tc, yw - numpy.sum(yw) / n) / numpy.dot(tc, tc)

with NumPy's pairwise sums (:func:`neurodrone_common.pairwise_sum.pairwise_sum`) and the same BLAS
``ddot`` that ``numpy.dot`` calls (Numba's ``np.dot`` on two contiguous vectors); the window
starts at the first sample at or after ``t_last - window_s - 1e-9`` (``numpy.searchsorted``, left)
and holds at least the last two samples (``tests/test_paths_encoder.py`` compares with the NumPy
expression).
"""

import numpy as np
from numba import njit

from neurodrone_common.pairwise_sum import PAIRWISE_DEPTH, pairwise_sum
from plant.encoders import reading_deg

__all__ = ["observe_window", "FULL", "NO_RATE", "RATE"]

#: Status of :func:`observe_window`: the buffer has no room for the samples (nothing was added;
#: grow it and call again), fewer than two samples (no slope yet), a slope.
FULL, NO_RATE, RATE = -1, 0, 1


@njit(cache=True, nogil=True, error_model="numpy")
def observe_window(t_new, values, read, terms, window_s, t, y, state):
    """Add a period's samples and compute the slope over the window.

    Parameters
    ----------
    t_new : numpy.ndarray
        The samples' times (s), ascending, after those already held.
    values : numpy.ndarray
        The true angles (°) at those times with ``read`` True (read here with ``terms``), or
        the readings (°) themselves with ``read`` False.
    read : bool
    terms : numpy.ndarray
        The encoder's :attr:`plant.encoders.Encoder.terms` (unused with ``read`` False).
    window_s : float
        Span of the slope's window (s).
    t, y : numpy.ndarray
        The buffer of the times and the readings; ``state`` (int64: count, first index of the
        window) says which are in use. Samples before the window are dropped when the buffer is
        full.

    Returns
    -------
    (status, latest, slope) : (int, float, float)
        :data:`FULL`, :data:`NO_RATE` or :data:`RATE`; the newest reading (°) and the slope of the
        readings over the window (°/s; 0 unless ``status`` is :data:`RATE`).
    """
    m = t_new.shape[0]
    count, first = state[0], state[1]
    if count + m > t.shape[0] and first > 0:  # drop the samples before the window
        for i in range(first, count):
            t[i - first] = t[i]
            y[i - first] = y[i]
        count -= first
        first = 0
        state[0], state[1] = count, first
    if count + m > t.shape[0]:
        return FULL, 0.0, 0.0
    for i in range(m):
        t[count + i] = t_new[i]
        y[count + i] = reading_deg(values[i], terms) if read else values[i]
    count += m
    if count == 0:
        return NO_RATE, 0.0, 0.0
    # the first sample at or after the window's start (the times ascend, so it never moves back)
    start = t[count - 1] - window_s - 1e-9
    while first < count and t[first] < start:
        first += 1
    state[0], state[1] = count, first
    latest = y[count - 1]
    if count < 2:
        return NO_RATE, latest, 0.0
    lo = min(first, count - 2)
    n = count - lo
    frames = np.empty((3, PAIRWISE_DEPTH), dtype=np.int64)
    partial = np.empty(PAIRWISE_DEPTH)
    mean_t = (0.0 + pairwise_sum(t, lo, n, frames, partial)) / n
    mean_y = (0.0 + pairwise_sum(y, lo, n, frames, partial)) / n
    tc = np.empty(n)
    yc = np.empty(n)
    for i in range(n):
        tc[i] = t[lo + i] - mean_t
        yc[i] = y[lo + i] - mean_y
    return RATE, latest, np.dot(tc, yc) / np.dot(tc, tc)
