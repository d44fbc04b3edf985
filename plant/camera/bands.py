"""The pixels in bands of radius, and which of them a segment of the horizon sweeps.

A pixel at radius ρ is touched by the edge's ramp (half-width w/2) only while the horizon's axial
angle is within ``asin(w/(2ρ))`` of the pixel's axial angle ``φ mod π``; a band of radii
``[ρ0, 2ρ0)`` uses the bound ``asin(w/(2ρ0))``. With each band sorted by axial angle, the pixels
one segment of the horizon sweeps are one or two contiguous ranges of each band, found by binary
search (:func:`band_range`, :func:`search_left`, :func:`search_right`). Both kernels of a horizon
through the image centre (:mod:`plant.camera.kernel_segments`, :mod:`plant.camera.kernel_one_pass`)
number their pixels in this *band order*.
"""

import math

import numpy as np
from numba import njit

__all__ = ["build_bands", "wrap_pi", "search_left", "search_right", "band_range", "band_swept",
           "RANGE_NONE", "RANGE_FULL", "RANGE_PLAIN", "RANGE_WRAP"]

#: Kinds of a band's range in one segment (:func:`band_range`): none, the whole band, one range,
#: a range that wraps past π (two ranges).
RANGE_NONE, RANGE_FULL, RANGE_PLAIN, RANGE_WRAP = 0, 1, 2, 3


def build_bands(rho, phi, ramp_width):
    """Group pixels in bands of radius, each sorted by axial angle, for the swept-pixel search.

    Parameters
    ----------
    rho, phi : numpy.ndarray
        Polar coordinates of the pixel centres about the image centre (px, rad), in image order.
    ramp_width : float
        Width of the edge's ramp, px.

    Returns
    -------
    pixels : int64 array
        The image index of each pixel in band order.
    alpha : float64 array
        Axial angle ``φ mod π`` of each pixel in band order (sorted within each band), rad.
    offsets : int64 array
        The first pixel of each band, and the total.
    delta : float64 array
        Per band, the largest angle (rad) by which the horizon may miss a pixel's axial angle and
        still touch its ramp.
    """
    alpha = np.mod(phi, math.pi)
    alpha[alpha >= math.pi] = 0.0
    radius_max = float(rho.max()) if rho.size else 0.0
    edges = [0.0, 2.0]
    while edges[-1] <= radius_max:
        edges.append(edges[-1] * 2.0)
    pixels, alphas, offsets, deltas = [], [], [0], []
    half_ramp = 0.5 * ramp_width
    for low, high in zip(edges[:-1], edges[1:]):
        members = np.flatnonzero((rho >= low) & (rho < high))
        members = members[np.argsort(alpha[members], kind="stable")]
        pixels.append(members)
        alphas.append(alpha[members])
        offsets.append(offsets[-1] + len(members))
        deltas.append(math.pi / 2 if low <= half_ramp else math.asin(half_ramp / low) + 1e-9)
    return (np.concatenate(pixels).astype(np.int64), np.concatenate(alphas).astype(np.float64),
            np.asarray(offsets, dtype=np.int64), np.asarray(deltas, dtype=np.float64))


@njit(cache=True, error_model="numpy")
def wrap_pi(angle):
    """``angle`` modulo π, in [0, π)."""
    a = angle - math.floor(angle / math.pi) * math.pi
    if a >= math.pi:
        a -= math.pi
    if a < 0.0:
        a = 0.0
    return a


@njit(cache=True, error_model="numpy")
def search_left(a, lo, hi, value):
    """First index ``i`` in ``[lo, hi]`` with ``a[i] >= value`` (``a[lo:hi]`` sorted; numpy's side="left")."""
    while lo < hi:
        middle = (lo + hi) >> 1
        if a[middle] < value:
            lo = middle + 1
        else:
            hi = middle
    return lo


@njit(cache=True, error_model="numpy")
def search_right(a, lo, hi, value):
    """First index ``i`` in ``[lo, hi]`` with ``a[i] > value`` (``a[lo:hi]`` sorted; numpy's side="right")."""
    while lo < hi:
        middle = (lo + hi) >> 1
        if a[middle] <= value:
            lo = middle + 1
        else:
            hi = middle
    return lo



@njit(cache=True, error_model="numpy")
def band_range(low, high, delta, start, stop):
    """A band's swept range for the horizon between ``low`` and ``high`` (rad).

    Returns ``(kind, a0, a1)``: the pixels with axial angle in ``[a0, a1]`` (:data:`RANGE_PLAIN`),
    or ``>= a0`` and then ``<= a1 − π`` (:data:`RANGE_WRAP`, in that order), or all
    (:data:`RANGE_FULL`), or none.
    """
    if stop <= start:
        return RANGE_NONE, 0.0, 0.0
    width = high - low + 2.0 * delta
    if width >= math.pi:
        return RANGE_FULL, 0.0, 0.0
    a0 = wrap_pi(low - delta)
    a1 = a0 + width
    if a1 <= math.pi:
        return RANGE_PLAIN, a0, a1
    return RANGE_WRAP, a0, a1 - math.pi



@njit(cache=True, error_model="numpy")
def band_swept(kind, a0, a1, band_alpha, start, stop):
    """The pixels of :func:`band_range`'s range as two index ranges ``[lo1, hi1)``, ``[lo2, hi2)``, in that order.

    ``band_alpha[start:stop]`` are the band's axial angles (sorted); the second range is empty
    unless the range wraps past π (:data:`RANGE_WRAP`).
    """
    if kind == RANGE_FULL:
        return start, stop, start, start
    if kind == RANGE_PLAIN:
        return search_left(band_alpha, start, stop, a0), search_right(band_alpha, start, stop, a1), start, start
    if kind == RANGE_WRAP:
        return search_left(band_alpha, start, stop, a0), stop, start, search_right(band_alpha, start, stop, a1)
    return start, start, start, start
