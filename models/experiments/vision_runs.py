"""The horizon estimators on events, and the scores of their output against the truth.

The runs and scores of :mod:`models.experiments.vision_accuracy` (``python -m models.vision_accuracy``):
:func:`series_accuracy` scores one series of estimates against the true seen angle;
:func:`run_estimators` runs the CPU baseline and the spiking network (on the compiled kernel or on
Brian2) over an event array; :func:`evaluate_speed` records the disk at one speed and scores both.
"""

import numpy as np

from plant.angles import axial_difference, full_difference
from models.errors import ModelError

__all__ = [
    "VisionAccuracyError", "ENGINES", "SPEEDS_DEG_S", "SETTLE_S", "MAX_LAG_US", "LAG_STEP_US", "HELD_GRID_US",
    "series_accuracy", "run_estimators", "evaluate_speed",
]


class VisionAccuracyError(ModelError, ValueError):
    """A bad argument of the evaluation; the message names it, its value and the limit."""


#: Engines that can run the spiking network: the compiled kernel (:mod:`models.engine.fast_vision`) or
#: Brian2 itself (:func:`models.vision.hough_snn.estimate_angles_snn`); the spikes are the same.
ENGINES = ("fast", "brian2")
#: Disk speeds of the sweep (deg/s) [chosen: the project's vision-accuracy goal, from still to
#: 1500 °/s].
SPEEDS_DEG_S = (0.0, 100.0, 300.0, 600.0, 900.0, 1200.0, 1500.0)
#: Start of each recording left out of the scores (s). 0.05 [chosen]: longer than the CPU
#: filter's settling (a 20 ms baseline decides the dark side) and the network's 10 ms moving
#: average.
SETTLE_S = 0.05
#: Largest lag searched (µs). 30,000 [chosen]: several times the longest expected (the moving
#: average's 5 ms plus the CPU window's 1.5 ms and filter).
MAX_LAG_US = 30_000
#: Step of the lag search (µs). 50 [chosen]: one network time step.
LAG_STEP_US = 50
#: Grid on which the held estimate is scored (µs) [chosen]: 50, the network's step, so a
#: 20 kHz estimate is scored at its own rate and a 1 kHz one between its updates.
HELD_GRID_US = 50


# ---------------------------------------------------------------------------------------------
# Scores of one series


def series_accuracy(t_us, estimate_deg, truth_t_us, truth_deg, modulo_deg, t_from_us=None, t_to_us=None,
                    max_lag_us=MAX_LAG_US, lag_step_us=LAG_STEP_US):
    """Error, lag, update rate and coverage of one estimate against the true angle.

    Parameters
    ----------
    t_us : array_like of int
        Times of the estimate (µs).
    estimate_deg : array_like of float
        The estimate (deg); NaN where there is none.
    truth_t_us, truth_deg : array_like
        True angle samples (µs, deg); interpolated linearly after unwrapping.
    modulo_deg : {360, 180}
        360 compares full angles, 180 axial ones.
    t_from_us, t_to_us : int, optional
        Span scored (µs, inclusive); default: all of ``t_us``.
    max_lag_us, lag_step_us : int
        The lag search (µs): shifts ``0, step, ..., max`` of the truth.

    Returns
    -------
    dict
        ``mae_deg``, ``lag_ms``, ``mae_lag_corrected_deg``, ``p95_lag_corrected_deg``,
        ``mae_held_deg``, ``update_rate_hz``, ``fraction_with_estimate``, ``n_samples``; NaN
        where undefined.
    """
    if modulo_deg not in (180, 360):
        raise VisionAccuracyError(f"series_accuracy.modulo_deg: must be 180 or 360 (got {modulo_deg!r})")
    t_us = np.asarray(t_us, np.int64)
    estimate_deg = np.asarray(estimate_deg, float)
    use = np.ones(len(t_us), bool)
    if t_from_us is not None:
        use &= t_us >= t_from_us
    if t_to_us is not None:
        use &= t_us <= t_to_us
    t_span, est_span = t_us[use], estimate_deg[use]
    have = np.isfinite(est_span)
    span_s = (t_span[-1] - t_span[0]) * 1e-6 + (np.median(np.diff(t_span)) * 1e-6 if len(t_span) > 1 else 0.0) if len(t_span) else 0.0
    result = {
        "n_samples": int(len(t_span)),
        "fraction_with_estimate": float(np.mean(have)) if len(t_span) else float("nan"),
        "update_rate_hz": float(np.count_nonzero(have) / span_s) if span_s > 0 else float("nan"),
        "mae_deg": float("nan"), "lag_ms": float("nan"), "mae_lag_corrected_deg": float("nan"),
        "p95_lag_corrected_deg": float("nan"), "mae_held_deg": float("nan"),
    }
    if not np.any(have):
        return result
    t_have, est_have = t_span[have].astype(float), est_span[have]
    truth_unwrapped = np.unwrap(np.asarray(truth_deg, float), period=360.0)
    truth_t_us = np.asarray(truth_t_us, float)
    difference = axial_difference if modulo_deg == 180 else full_difference

    def errors(lag_us):
        return np.abs(difference(est_have, np.interp(t_have - lag_us, truth_t_us, truth_unwrapped)))

    result["mae_deg"] = float(np.mean(errors(0)))
    # the newest estimate on a 50 µs grid over the span (from the first estimate on), against
    # the truth interpolated there (the camera's truth is linear between its samples)
    grid = np.arange(t_have[0], t_span[-1] + 1, HELD_GRID_US, dtype=float)
    newest = np.searchsorted(t_have, grid, side="right") - 1
    held_truth = np.interp(grid, truth_t_us, truth_unwrapped)
    result["mae_held_deg"] = float(np.mean(np.abs(difference(est_have[newest], held_truth))))
    lags = np.arange(0, int(max_lag_us) + 1, int(lag_step_us))
    mae_by_lag = np.array([np.mean(errors(lag)) for lag in lags])
    best = int(np.argmin(mae_by_lag))
    # A still truth has no lag: every shift scores the same; report none.
    if np.ptp(np.interp(t_have, truth_t_us, truth_unwrapped)) > 1e-9:
        result["lag_ms"] = float(lags[best] / 1000.0)
        result["mae_lag_corrected_deg"] = float(mae_by_lag[best])
        result["p95_lag_corrected_deg"] = float(np.percentile(errors(lags[best]), 95))
    else:
        result["lag_ms"] = 0.0
        result["mae_lag_corrected_deg"] = result["mae_deg"]
        result["p95_lag_corrected_deg"] = float(np.percentile(errors(0), 95))
    return result


# ---------------------------------------------------------------------------------------------
# Running the estimators


def _check_network_options(cleanup_rule, engine, where):
    from models.vision.hough_snn import CLEANUP_RULES

    if cleanup_rule not in CLEANUP_RULES:
        raise VisionAccuracyError(f"{where}.cleanup_rule: must be one of {', '.join(CLEANUP_RULES)} "
                                  f"(got {cleanup_rule!r})")
    if engine not in ENGINES:
        raise VisionAccuracyError(f"{where}.engine: must be one of {', '.join(ENGINES)} (got {engine!r})")


#: Networks built by :func:`_spiking_network`, by (engine, width, height, clean-up rule): reused
#: (reset) across recordings, since the evidence network takes seconds to build.
_NETWORKS = {}


def _spiking_network(engine, width, height, cleanup_rule):
    """A network for one engine, sensor size and clean-up rule (built once, then reused)."""
    key = (engine, int(width), int(height), cleanup_rule)
    if key not in _NETWORKS:
        from models.vision.hough_snn import HoughParameters

        params = HoughParameters(cleanup_rule=cleanup_rule)
        if engine == "fast":
            from models.engine.fast_vision import FastHoughNetwork as network_class
        else:
            from models.vision.hough_snn import SpikingHoughNetwork as network_class
        _NETWORKS.clear()  # one network at a time: the evidence network holds 4.3 M synapses
        _NETWORKS[key] = network_class(width=int(width), height=int(height), params=params)
    return _NETWORKS[key]


def _run_spiking_network(events, width, height, cleanup_rule, engine):
    """``(t_us_20khz, raw_deg, t_us_1khz, smoothed_deg)`` of the spiking network over a recording."""
    if engine == "fast":
        from models.engine.fast_vision import estimate_angles_fast as estimate
    else:
        from models.vision.hough_snn import estimate_angles_snn as estimate
    return estimate(events, width, height, network=_spiking_network(engine, width, height, cleanup_rule))


def run_estimators(events, width, height, estimators, t_end_us=None, cleanup_rule="ruler", engine="fast"):
    """Run the chosen estimators over one recording.

    Parameters
    ----------
    events : numpy.ndarray
        The recording's events (:data:`plant.events.EVENT_DTYPE`), sorted by time.
    width, height : int
        Sensor size (pixels).
    estimators : sequence of {"snn", "cpu"}
        Which estimators to run.
    t_end_us : int, optional
        End of the CPU baseline's run (µs); default its last event.
    cleanup_rule : {"ruler", "evidence"}
        The spiking network's clean-up (``HoughParameters.cleanup_rule``).
    engine : {"fast", "brian2"}
        What runs the spiking network (:data:`ENGINES`).

    Returns
    -------
    dict
        ``name -> (t_us, angle_deg, modulo_deg)`` for ``cpu``, ``snn`` and ``snn_raw`` as chosen;
        the CPU entry has a fourth element, the fraction of updates with a fresh Hough measurement.
    """
    _check_network_options(cleanup_rule, engine, "run_estimators")
    series = {}
    if "cpu" in estimators:
        from models.vision.hough_cpu import run_cpu_estimator

        t0 = int(events["t"][0]) // 1000 * 1000 if len(events) else 0
        trace = run_cpu_estimator(events, width, height, t_start_us=t0, t_end_us=t_end_us)
        series["cpu"] = (trace.t_us, trace.angle_deg, 360, trace.fresh)
    if "snn" in estimators:
        t_raw, raw, t_1khz, smooth = _run_spiking_network(events, width, height, cleanup_rule, engine)
        series["snn"] = (np.asarray(t_1khz, np.int64), np.asarray(smooth, float), 180)
        series["snn_raw"] = (np.asarray(t_raw, np.int64), np.asarray(raw, float), 180)
    return series


def evaluate_speed(speed_deg_s, duration_s, estimators=("snn", "cpu"), seed=0, record=None, cleanup_rule="ruler",
                   engine="fast"):
    """Record the disk at one speed and score each estimator.

    Parameters
    ----------
    speed_deg_s : float
        Disk speed (deg/s).
    duration_s : float
        Recording length (s), > ``SETTLE_S``.
    estimators : sequence of {"snn", "cpu"}
        Which estimators to run.
    seed : int
        Seed of the camera.
    record : callable, optional
        ``record(speed_deg_s, duration_s, seed) -> (events, angle_t_us, angle_deg)``; default
        :func:`plant.camera.record_spinning_disk`.
    cleanup_rule : {"ruler", "evidence"}
        The spiking network's clean-up (``HoughParameters.cleanup_rule``).
    engine : {"fast", "brian2"}
        What runs the spiking network (:data:`ENGINES`; the same spikes).

    Returns
    -------
    dict
        ``speed_deg_s``, ``n_events``, ``event_rate_hz``, ``cleanup_rule`` and ``estimators``:
        name -> scores (:func:`series_accuracy`; the CPU adds ``mae_axial_deg`` and
        ``fresh_fraction``).
    """
    if duration_s <= SETTLE_S:
        raise VisionAccuracyError(f"evaluate_speed.duration_s: must be > SETTLE_S = {SETTLE_S} s (got {duration_s!r})")
    _check_network_options(cleanup_rule, engine, "evaluate_speed")
    if record is None:
        from plant.camera import record_spinning_disk as record
    events, truth_t_us, truth_deg = record(speed_deg_s, duration_s, seed)
    end_us = int(round(duration_s * 1e6))
    row = {"speed_deg_s": float(speed_deg_s), "duration_s": float(duration_s), "n_events": int(len(events)),
           "event_rate_hz": float(len(events) / duration_s), "cleanup_rule": cleanup_rule, "estimators": {}}
    settle_us = int(round(SETTLE_S * 1e6))
    for name, entry in run_estimators(events, 240, 180, estimators, t_end_us=end_us, cleanup_rule=cleanup_rule,
                                      engine=engine).items():
        t_us, angle, modulo = entry[:3]
        scores = series_accuracy(t_us, angle, truth_t_us, truth_deg, modulo, settle_us, end_us)
        if name == "cpu":
            axial = series_accuracy(t_us, angle, truth_t_us, truth_deg, 180, settle_us, end_us)
            scores["mae_axial_deg"] = axial["mae_deg"]
            scores["mae_axial_lag_corrected_deg"] = axial["mae_lag_corrected_deg"]
            fresh = entry[3][(t_us >= settle_us) & (t_us <= end_us)]
            scores["fresh_fraction"] = float(np.mean(fresh)) if len(fresh) else float("nan")
        row["estimators"][name] = scores
    return row


