"""NumPy's summation compiled: ``numpy.sum`` of a float64 range, bit for bit, inside a Numba kernel.

NumPy sums a contiguous float64 array by pairwise summation (``DOUBLE_pairwise_sum``): blocks of up
to 128 values with 8 accumulators, a longer range split into halves at a multiple of 8. A kernel
that must give the value NumPy gives (the vision kernel's moving average, the encoder path's
window slope) sums with :func:`pairwise_sum`: the same additions in the same order.
"""

import numpy as np

from numba import njit

__all__ = ["pairwise_sum", "numpy_sum", "PAIRWISE_DEPTH"]

#: NumPy's block of its pairwise summation (``PW_BLOCKSIZE``).
_PAIRWISE_BLOCK = 128
#: Depth of the explicit stack of :func:`pairwise_sum` (halving 2^63 elements down to one block).
PAIRWISE_DEPTH = 64


@njit(cache=True, nogil=True)
def _pairwise_block(a, lo, n):
    """NumPy's pairwise sum of ``a[lo : lo + n]`` for ``n <= 128``: one pass, 8 accumulators."""
    if n < 8:
        res = -0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a, lo, n, frames, partial):
    """NumPy's pairwise summation of ``a[lo : lo + n]`` (``DOUBLE_pairwise_sum``), bit for bit.

    ``numpy.sum`` of the range is ``0.0 + pairwise_sum(...)`` (NumPy starts its reduction from 0).
    The same additions in the same order: blocks of up to 128 (:func:`_pairwise_block`), a longer
    range split into halves at a multiple of 8, ``sum(left) + sum(right)``. The recursion runs on
    an explicit stack (``frames``: int64 (3, :data:`PAIRWISE_DEPTH`), ``partial``: float64
    (:data:`PAIRWISE_DEPTH`,)), because a cached recursive Numba function can crash when it is
    loaded from the cache.
    """
    if n <= _PAIRWISE_BLOCK:
        return _pairwise_block(a, lo, n)
    # frames[:, d] = (start, length, state) of the range at depth d; state 0: not split yet,
    # 1: its left half is being summed, 2: its right half (partial[d] holds the left's sum)
    top = 0
    frames[0, 0] = lo
    frames[1, 0] = n
    frames[2, 0] = 0
    while True:
        f_lo = frames[0, top]
        f_n = frames[1, top]
        if f_n > _PAIRWISE_BLOCK:
            half = f_n // 2
            half -= half % 8
            frames[2, top] = 1
            top += 1
            frames[0, top] = f_lo
            frames[1, top] = half
            frames[2, top] = 0
            continue
        value = _pairwise_block(a, f_lo, f_n)
        top -= 1
        while top >= 0 and frames[2, top] == 2:  # both halves done: add them, go up
            value = partial[top] + value
            top -= 1
        if top < 0:
            return value
        # the left half of frames[:, top] is done: keep it, sum the right half
        partial[top] = value
        frames[2, top] = 2
        p_lo = frames[0, top]
        p_n = frames[1, top]
        half = p_n // 2
        half -= half % 8
        top += 1
        frames[0, top] = p_lo + half
        frames[1, top] = p_n - half
        frames[2, top] = 0


def numpy_sum(values):
    """``numpy.sum`` of a 1-d float64 array as the kernels compute it (:func:`pairwise_sum`): for tests."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    frames = np.zeros((3, PAIRWISE_DEPTH), dtype=np.int64)
    return 0.0 + pairwise_sum(values, 0, len(values), frames, np.zeros(PAIRWISE_DEPTH))
