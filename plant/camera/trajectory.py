"""A call's trajectory checked and cut into segments of unwrapped horizon angle."""

import math

import numpy as np
from numba import njit

from plant.angles import wrap_full_float

__all__ = ["prepare_trajectory", "TRAJECTORY_OK", "TRAJECTORY_NOT_FINITE", "TRAJECTORY_NOT_INCREASING",
           "TRAJECTORY_STEP_TOO_LARGE"]

#: :func:`plant.angles.wrap_full` of one angle (deg), compiled into the kernels (the same operations).
_wrap_full = njit(inline="always", error_model="numpy")(wrap_full_float)


#: Codes :func:`prepare_trajectory` returns.
TRAJECTORY_OK, TRAJECTORY_NOT_FINITE, TRAJECTORY_NOT_INCREASING, TRAJECTORY_STEP_TOO_LARGE = 0, 1, 2, 3


@njit(cache=True, error_model="numpy")
def prepare_trajectory(t, angle_deg, theta_now, last_angle_deg, max_segment_rad):
    """Check a trajectory and turn it into segments of unwrapped angle.

    Parameters
    ----------
    t, angle_deg : float64 arrays
        The caller's samples (µs, degrees).
    theta_now : float
        Unwrapped angle the camera is at, rad.
    last_angle_deg : float
        The caller's previous last sample, degrees: a first sample that differs is a jump,
        taken as a segment of zero duration at ``t[0]``.
    max_segment_rad : float
        Largest angle one segment may span; longer sample segments are cut in equal parts.

    Returns
    -------
    code, index : int
        :data:`TRAJECTORY_OK` or the problem, and the sample where it is.
    seg_t, seg_theta : float64 arrays
        Segment boundaries (the first segment is the jump, possibly of zero angle). The angles
        are sequential sums of the caller's wrapped steps, so a trajectory cut into calls at
        sample points gives bit-identical angles.
    """
    n = t.shape[0]
    empty = np.empty(0, dtype=np.float64)
    for i in range(n):
        if not (math.isfinite(t[i]) and math.isfinite(angle_deg[i])):
            return TRAJECTORY_NOT_FINITE, i, empty, empty
    for i in range(1, n):
        if not t[i] > t[i - 1]:
            return TRAJECTORY_NOT_INCREASING, i, empty, empty
    steps = np.empty(n, dtype=np.float64)
    if angle_deg[0] == last_angle_deg:
        steps[0] = 0.0
    else:
        steps[0] = _wrap_full(angle_deg[0] - last_angle_deg)
    parts_total = 1
    for i in range(1, n):
        step = _wrap_full(angle_deg[i] - angle_deg[i - 1])
        if abs(step) >= 180.0:
            return TRAJECTORY_STEP_TOO_LARGE, i, empty, empty
        steps[i] = step
    theta = np.empty(n + 1, dtype=np.float64)
    sample_t = np.empty(n + 1, dtype=np.float64)
    theta[0] = theta_now
    sample_t[0] = t[0]
    for i in range(n):
        theta[i + 1] = theta[i] + math.radians(steps[i])
        sample_t[i + 1] = t[i]
    parts = np.empty(n, dtype=np.int64)
    parts_total = 0
    for i in range(n):
        span = abs(theta[i + 1] - theta[i])
        count = 1
        if span > max_segment_rad:
            count = int(math.ceil(span / max_segment_rad))
        parts[i] = count
        parts_total += count
    if parts_total == n:
        return TRAJECTORY_OK, 0, sample_t, theta
    seg_t = np.empty(parts_total + 1, dtype=np.float64)
    seg_theta = np.empty(parts_total + 1, dtype=np.float64)
    seg_t[0] = sample_t[0]
    seg_theta[0] = theta[0]
    k = 1
    for i in range(n):
        count = parts[i]
        for j in range(1, count):
            fraction = j / count
            seg_t[k] = sample_t[i] + (sample_t[i + 1] - sample_t[i]) * fraction
            seg_theta[k] = theta[i] + (theta[i + 1] - theta[i]) * fraction
            k += 1
        seg_t[k] = sample_t[i + 1]
        seg_theta[k] = theta[i + 1]
        k += 1
    return TRAJECTORY_OK, 0, seg_t, seg_theta

