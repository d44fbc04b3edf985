"""The compiled CPU baseline's accumulator: one update's votes, the sliding window, the peak.

:mod:`models.vision.hough_cpu_compiled` calls these kernels once per update; they give the
integers of NumPy's accumulator (:class:`models.vision.hough_cpu.CpuHoughEstimator`) and its peak:

- :func:`count_pixels` counts the update's events per pixel and lists its distinct pixels
  (the pixels with one event first, then those with more and their counts): each pixel's
  votes are computed once per update however many events it has;
- :func:`angle_bins` is NumPy's table of bins computed for one angle: the float32 operations
  ``rint((dx·sin θ + dy·cos θ + r_max) / r_step)`` in a loop the compiler vectorises over the
  pixels (``rint`` as ``(v + 2^23) − 2^23``; where ``r_step`` is a power of two the division
  is a multiplication by its inverse, the same quotient bit for bit); computing them costs less
  than reading a table from memory;
- :func:`vote_and_slide` adds the pixels' votes four angles at a time (one pass over the pixels
  adds into four rows, the pixels with one event without reading a count) into the new update's
  histogram rows, then slides each row (``acc += new − leaving``, the leaving row cleared for
  its slot's next use, the row's maximum taken) while it is in the first-level cache; the adds
  into the rows, one per distinct pixel and angle, are most of the time;
- :func:`peak` is NumPy's argmax, plateau and centroid (sums of half-integers, exact in any order).

The indices are loop counters and the bins unsigned, so the compiled loops carry no negative-index
wrap-around; no array is sliced inside a loop.
"""

import math

import numpy as np

from numba import njit

__all__ = ["angle_bins", "count_pixels", "exact_inverse", "peak", "vote_and_slide"]

#: 2^23: a float32 ``v`` in [0, 2^22) plus it lies in [2^23, 2^24), where float32 numbers are the
#: integers, so the addition rounds ``v`` to an integer, half to even (IEEE's default rounding),
#: and subtracting it again is exact: ``(v + 2^23) − 2^23 == rint(v)``, in a form the compiler
#: vectorises (``tests/test_hough_cpu_compiled.py`` compares every pixel's bin at every angle with NumPy's).
_ROUNDING_OFFSET = np.float32(2.0 ** 23)

#: Angles whose votes one pass over the pixels adds (four rows of 153 int32 bins: 2.4 kB).
ANGLES_PER_PASS = 4


def exact_inverse(r_step_px):
    """``1 / r_step_px`` where multiplying a float32 by it equals dividing by ``r_step_px`` bit
    for bit (a power of two whose inverse is a normal float32: both are exact scalings), else 0."""
    mantissa, exponent = math.frexp(float(r_step_px))
    return 1.0 / r_step_px if mantissa == 0.5 and -126 < 1 - exponent < 127 else 0.0


@njit(cache=True, nogil=True)
def count_pixels(xs, ys, lo, hi, shift, cx, cy, delta, touched, pixel_dx, pixel_dy, pixel_count):
    """The distinct pixels of the events ``lo:hi``: ``(n_pixels, n_single)``.

    ``pixel_dx``, ``pixel_dy`` (float32, NumPy's ``(x − cx).astype(float32)``) list them, the
    ``n_single`` pixels with one event first, then the others with their event counts in
    ``pixel_count``. ``delta`` counts per pixel ``(y << shift) | x`` (rows of ``2^shift`` ≥ the
    width: a pixel's column and row are a mask and a shift, no division) and is left all zero;
    ``touched`` is room for the pixels in the order of their first events plus one. Both loops
    are without a branch on the data (a pixel's first event is as likely as not)."""
    x, y = xs[lo:hi], ys[lo:hi]  # indices from 0: no wrap-around
    n_touched = 0
    for e in range(hi - lo):
        pixel = (np.int64(y[e]) << shift) | x[e]
        c = delta[pixel]
        touched[n_touched] = pixel
        n_touched += c == 0
        delta[pixel] = c + 1
    mask = (np.int64(1) << shift) - 1
    n_single, n_multiple = 0, 0
    for t in range(n_touched):
        pixel = touched[t]
        c = delta[pixel]
        delta[pixel] = 0
        single = c == 1
        at = np.uint64(n_single if single else n_touched - 1 - n_multiple)  # the others from the end
        pixel_dx[at], pixel_dy[at] = np.float32((pixel & mask) - cx), np.float32((pixel >> shift) - cy)
        pixel_count[at] = c
        n_single += single
        n_multiple += not single
    return n_touched, n_single


@njit(cache=True, nogil=True, inline="always")
def angle_bins(n_pixels, pixel_dx, pixel_dy, sin_k, cos_k, r_max, r_step, inverse_step, out, row):
    """The distance bins of pixels' votes at one angle into ``out[row, :n_pixels]``: NumPy's
    float32 operations ``rint((dx·sin θ + dy·cos θ + r_max) / r_step)`` (``r_max`` exceeds every
    ``|r|``, so the quotient lies in [0, 2^22)), in a loop the compiler vectorises over the
    pixels. Where ``inverse_step`` is not 0 it is ``1 / r_step`` and ``r_step`` a power of two:
    multiplying by it then gives the quotient bit for bit (both are exact scalings by a power of
    two) without a division."""
    magic = _ROUNDING_OFFSET
    if inverse_step != 0:
        for t in range(n_pixels):
            v = (pixel_dx[t] * sin_k + pixel_dy[t] * cos_k + r_max) * inverse_step
            out[row, t] = np.int32((v + magic) - magic)
    else:
        for t in range(n_pixels):
            v = (pixel_dx[t] * sin_k + pixel_dy[t] * cos_k + r_max) / r_step
            out[row, t] = np.int32((v + magic) - magic)


@njit(cache=True, nogil=True, inline="always")
def _slide_row(acc, hist, new_slot, old_slot, slide, k, profile):
    """Row ``k``: ``acc += new − old`` (``old`` cleared) where ``slide``, else ``acc += new``;
    ``profile[k]`` = the row's maximum."""
    n_r = acc.shape[1]
    if slide:
        for i in range(n_r):
            acc[k, i] += hist[new_slot, k, i] - hist[old_slot, k, i]
            hist[old_slot, k, i] = 0
    else:
        for i in range(n_r):
            acc[k, i] += hist[new_slot, k, i]
    m = acc[k, 0]
    for i in range(n_r):
        m = max(m, acc[k, i])
    profile[k] = m


@njit(cache=True, nogil=True)
def vote_and_slide(n_pixels, n_single, pixel_dx, pixel_dy, pixel_count, pixel_bin, acc, hist, new_slot, leaving,
                   n_leaving, profile, sin32, cos32, r_max, r_step, inverse_step):
    """The new update's votes into ``hist[new_slot]`` (all zero: each pixel of
    :func:`count_pixels`'s lists ``count`` votes per angle at :func:`angle_bins`'s bins),
    ``acc += new − Σ leaving`` (the leaving updates' histograms ``hist[leaving[:n_leaving]]``
    cleared: free slots stay zero) and ``profile`` = each angle's row maximum.

    ``acc`` is (angles, bins) int32, ``hist`` (slots, angles, bins), ``pixel_bin`` (4, pixels)."""
    n_theta, n_r = acc.shape
    for c in range(1, n_leaving):  # more than one chunk leaves only after an irregular update
        old = leaving[c]
        for k in range(n_theta):
            for i in range(n_r):
                acc[k, i] -= hist[old, k, i]
                hist[old, k, i] = 0
    slide = n_leaving > 0
    old = leaving[0] if slide else new_slot
    n_passes = n_theta // ANGLES_PER_PASS
    counts, bins = pixel_count[n_single:n_pixels], pixel_bin[:, n_single:]  # the others' (indices from 0)
    for p in range(n_passes):
        k = ANGLES_PER_PASS * p
        for j in range(ANGLES_PER_PASS):
            angle_bins(n_pixels, pixel_dx, pixel_dy, sin32[k + j], cos32[k + j], r_max, r_step, inverse_step,
                       pixel_bin, j)
        for t in range(n_single):
            hist[new_slot, k, np.uint32(pixel_bin[0, t])] += 1
            hist[new_slot, k + 1, np.uint32(pixel_bin[1, t])] += 1
            hist[new_slot, k + 2, np.uint32(pixel_bin[2, t])] += 1
            hist[new_slot, k + 3, np.uint32(pixel_bin[3, t])] += 1
        for t in range(n_pixels - n_single):
            w = counts[t]
            hist[new_slot, k, np.uint32(bins[0, t])] += w
            hist[new_slot, k + 1, np.uint32(bins[1, t])] += w
            hist[new_slot, k + 2, np.uint32(bins[2, t])] += w
            hist[new_slot, k + 3, np.uint32(bins[3, t])] += w
        for j in range(ANGLES_PER_PASS):
            _slide_row(acc, hist, new_slot, old, slide, k + j, profile)
    for k in range(ANGLES_PER_PASS * n_passes, n_theta):  # the angles left over, one at a time
        angle_bins(n_pixels, pixel_dx, pixel_dy, sin32[k], cos32[k], r_max, r_step, inverse_step, pixel_bin,
                   np.int64(0))  # not a literal: one compiled angle_bins
        for t in range(n_pixels):
            hist[new_slot, k, np.uint32(pixel_bin[0, t])] += pixel_count[t]
        _slide_row(acc, hist, new_slot, old, slide, k, profile)


@njit(cache=True, nogil=True)
def peak(acc, profile, min_votes, halfwidth, peak_fraction, theta_step, r_max, r_step):
    """(found, angle (deg, axial unwrapped near its bin), r (px), votes) of the accumulator
    ``acc`` (angles, bins) and its row maxima ``profile``."""
    n_theta, n_r = acc.shape
    best_k, top = 0, profile[0]
    for k in range(1, n_theta):
        if profile[k] > top:
            top, best_k = profile[k], k
    if top < min_votes:
        return False, 0.0, 0.0, top
    floor = peak_fraction * top
    weighted, total = 0.0, 0.0
    total = profile[best_k] - floor  # offset 0
    for direction in (-1, 1):
        for step in range(1, halfwidth + 1):
            value = profile[((best_k + direction * step) % n_theta + n_theta) % n_theta]
            if value < floor:
                break
            w = value - floor
            weighted += w * (direction * step)
            total += w
    centroid = weighted / total  # sums of half-integers: exact in any order
    angle = (-90.0 + theta_step * best_k) + centroid * theta_step
    best_r, m = 0, acc[best_k, 0]
    for r in range(1, n_r):
        if acc[best_k, r] > m:
            m, best_r = acc[best_k, r], r
    return True, angle, -r_max + best_r * r_step, top
