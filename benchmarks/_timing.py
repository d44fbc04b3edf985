"""The one timing helper of the benchmarks: wall times, the best of a few repeats, their spread.

Benchmarks take the best (smallest) of a few repeats: on a shared machine the other processes
only ever add time, so the smallest is the closest to the code's own cost; the spread of all
repeats goes into the row's note so that a reader sees how noisy the sitting was.
"""

import time

__all__ = ["timed", "wall_time", "cpu_time", "best_of", "best_cpu_of", "best_value", "spread"]


def timed(function):
    """``(wall time (s), value)`` of one call of ``function()``."""
    start = time.perf_counter()
    value = function()
    return time.perf_counter() - start, value


def wall_time(function):
    """Wall time (s) of one call of ``function()``."""
    return timed(function)[0]


def cpu_time(function):
    """CPU time (s) of this process during one call of ``function()``: what the code itself costs,
    which other processes on a shared machine inflate less than the wall time."""
    start = time.process_time()
    function()
    return time.process_time() - start


def best_cpu_of(repeats, function):
    """``(best, all)`` CPU times (s) of ``repeats`` calls of ``function()``."""
    times = [cpu_time(function) for _ in range(repeats)]
    return min(times), times


def best_of(repeats, function):
    """``(best, all)`` wall times (s) of ``repeats`` calls of ``function()``."""
    times = [wall_time(function) for _ in range(repeats)]
    return min(times), times


def best_value(repeats, function):
    """``(best, all)`` of ``repeats`` values of ``function()`` (a time or a rate it measures itself)."""
    values = [function() for _ in range(repeats)]
    return min(values), values


def spread(values, scale=1.0, unit="", digits=3):
    """The values as text, each times ``scale`` to ``digits`` significant digits: ``"1.2, 1.3 ms"``."""
    text = ", ".join(f"{v * scale:.{digits}g}" for v in values)
    return f"{text} {unit}" if unit else text
