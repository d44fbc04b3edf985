"""The estimators on the real recordings of ``../shared/data``: the spinning wheel and the still camera.

On the spinning-wheel files each estimator's unwrapped angle (modulo 180°: a bar has no dark
side) must turn one way during the spin at a rate within :data:`RATE_TOLERANCE` of the
principal-axis reference (:mod:`models.vision.principal_axis`, no Hough transform); the spiking
estimate must hold still before and after the spin; on the still DAVIS346 file no estimator may
report a turning line. Part of :mod:`models.experiments.vision_accuracy`.
"""

import os
from pathlib import Path

import numpy as np

from models.experiments import vision_runs

__all__ = [
    "RATE_TOLERANCE", "STILL_TOLERANCE_DEG", "STILL_RATE_LIMIT_DEG_S", "SPIN_CONSISTENCY", "shared_data_dir",
    "spin_interval", "wheel_check", "still_check", "real_recordings_check",
]

#: Agreement asked of the estimators' turning rate with the principal-axis reference [chosen:
#: the project's vision-accuracy goal, within 20 %].
RATE_TOLERANCE = 0.20
#: "Holds still": the spiking estimate moves less than this before and after the spin (deg)
#: [chosen]: two of its 2° angle neurons.
STILL_TOLERANCE_DEG = 4.0
#: "No spinning line" on the still file: a spinning line is an estimate that turns one way, at a
#: fitted rate above this (deg/s) [chosen]: ten times the camera's own 0–7 °/s from its gyro, far
#: below the wheel's 1000 °/s ...
STILL_RATE_LIMIT_DEG_S = 70.0
#: ... with at least this share of its changes in that direction [chosen]: the wheel's estimates
#: turn one way in 94–100 % of their 1 ms steps, an estimate wandering among noise lines in about
#: half.
SPIN_CONSISTENCY = 0.8


# ---------------------------------------------------------------------------------------------
# Real recordings


def shared_data_dir():
    """``../shared/data`` beside the checkout, or ``$NEURODRONE_SHARED_DATA``; None if absent."""
    configured = os.environ.get("NEURODRONE_SHARED_DATA")
    path = Path(configured) if configured else Path(__file__).resolve().parents[3] / "shared" / "data"
    return path if path.is_dir() else None


#: The spin (fitted rate) spans the 10 ms bins with at least this share of the busiest bin's
#: events [chosen]: 0.2 keeps the fast, well-lit part of the wheel's spin (1000–3000 °/s).
SPIN_FRACTION = 0.2
#: The wheel counts as moving while its 10 ms bins hold at least this share [chosen]: 0.01 is
#: about twice the background of the recordings after the wheel stopped; "before" and "after"
#: (where the spiking estimate must hold still) lie outside it.
MOTION_FRACTION = 0.01


def spin_interval(events, bin_us=10_000, fraction=SPIN_FRACTION):
    """From the first to the last 10 ms bin with at least ``fraction`` of the busiest bin's events.

    Returns
    -------
    (int, int)
        Start and end (µs).
    """
    t = events["t"].astype(np.int64)
    edges = np.arange(t[0], t[-1] + bin_us, bin_us)
    counts, _ = np.histogram(t, edges)
    busy = np.flatnonzero(counts >= fraction * counts.max())
    return int(edges[busy[0]]), int(edges[busy[-1] + 1])


def _unwrapped_axial(angle_deg):
    """Unwrap an angle series modulo 180° over its finite samples (NaN kept)."""
    out = np.full(len(angle_deg), np.nan)
    have = np.isfinite(angle_deg)
    if np.any(have):
        out[have] = np.unwrap(np.asarray(angle_deg, float)[have] % 180.0, period=180.0)
    return out


def _movement_deg(t_us, angle_deg, t_from_us, t_to_us):
    """Largest excursion (deg, modulo 180°) of the estimate over a span from its first value there."""
    use = (t_us >= t_from_us) & (t_us <= t_to_us) & np.isfinite(angle_deg)
    if not np.any(use):
        return 0.0
    values = _unwrapped_axial(angle_deg[use])
    return float(np.max(values) - np.min(values))


def wheel_check(recording, estimators=("snn", "cpu"), margin_us=20_000, cleanup_rule="ruler", engine="fast"):
    """Check the estimators on one spinning-wheel recording.

    Parameters
    ----------
    recording : plant.event_io.EventRecording
        A wheel file.
    estimators : sequence of {"snn", "cpu"}
        Which estimators to check.
    margin_us : int
        Gap between the spin and the "before" and "after" spans (µs).
    cleanup_rule, engine : str
        The spiking network's clean-up rule and engine (:func:`run_estimators`).

    Returns
    -------
    dict
        ``file``, ``spin_ms`` (start, end from the first event), ``moving_ms`` (the same for
        :data:`MOTION_FRACTION`), ``reference_rate_deg_s``
        (principal axis) and per estimator ``rate_deg_s``, ``rate_ratio``, ``monotonic``
        (fraction of 1 ms steps turning the reference's way during the spin), ``rate_ok``, and
        ``still_before_deg`` / ``still_after_deg`` (largest movement, modulo 180°, before and
        after the wheel moves).
    """
    from models.vision.principal_axis import fit_rate_deg_s, principal_axis_angles

    events = recording.events
    t0 = int(events["t"][0])
    start, end = spin_interval(events)
    moving_from, moving_to = spin_interval(events, fraction=MOTION_FRACTION)
    reference = principal_axis_angles(events)
    reference_rate = fit_rate_deg_s(reference.t_us, reference.unwrapped_deg, start, end)
    result = {"file": Path(recording.path).name if recording.path else "", "spin_ms": [(start - t0) / 1e3, (end - t0) / 1e3],
              "moving_ms": [(moving_from - t0) / 1e3, (moving_to - t0) / 1e3],
              "reference_rate_deg_s": reference_rate, "estimators": {}}
    runs = vision_runs.run_estimators(events, recording.width, recording.height, estimators,
                                      cleanup_rule=cleanup_rule, engine=engine)
    for name, entry in runs.items():
        if name == "snn_raw":
            continue  # 20 kHz neuron indices jump between lines: unwrapping them means nothing
        t_us, angle = entry[0], entry[1]
        unwrapped = _unwrapped_axial(angle)
        rate = fit_rate_deg_s(t_us, unwrapped, start, end)
        spin = (t_us >= start) & (t_us <= end) & np.isfinite(unwrapped)
        steps = np.diff(unwrapped[spin])
        steps = steps[steps != 0]
        monotonic = float(np.mean(np.sign(steps) == np.sign(reference_rate))) if len(steps) else float("nan")
        ratio = rate / reference_rate if reference_rate else float("nan")
        result["estimators"][name] = {
            "rate_deg_s": rate, "rate_ratio": ratio, "rate_ok": bool(abs(ratio - 1.0) <= RATE_TOLERANCE),
            "monotonic": monotonic,
            "still_before_deg": _movement_deg(t_us, angle, t0, moving_from - margin_us),
            "still_after_deg": _movement_deg(t_us, angle, moving_to + margin_us, int(events["t"][-1])),
        }
    return result


def still_check(recording, estimators=("snn", "cpu"), cleanup_rule="ruler", engine="fast"):
    """Check that no estimator reports a turning line on a recording of a still camera.

    ``cleanup_rule`` and ``engine`` are the spiking network's (:func:`run_estimators`).

    Returns
    -------
    dict
        ``file`` and per estimator ``rate_deg_s`` (slope of the unwrapped estimate, deg/s),
        ``one_way`` (largest share of its changes in one direction), ``fraction_with_estimate``,
        ``movement_deg`` (range, modulo 180°) and ``no_spin``: False only for a spinning line,
        a rate of at least :data:`STILL_RATE_LIMIT_DEG_S` with ``one_way`` at least
        :data:`SPIN_CONSISTENCY`.
    """
    from models.vision.principal_axis import fit_rate_deg_s

    events = recording.events
    result = {"file": Path(recording.path).name if recording.path else "", "estimators": {}}
    runs = vision_runs.run_estimators(events, recording.width, recording.height, estimators,
                                      cleanup_rule=cleanup_rule, engine=engine)
    for name, entry in runs.items():
        if name == "snn_raw":
            continue
        t_us, angle = entry[0], entry[1]
        unwrapped = _unwrapped_axial(angle)
        rate = fit_rate_deg_s(t_us, unwrapped)
        steps = np.diff(unwrapped[np.isfinite(unwrapped)])
        steps = steps[steps != 0]
        one_way = float(max(np.mean(steps > 0), np.mean(steps < 0))) if len(steps) else 0.0
        fraction = float(np.mean(np.isfinite(angle))) if len(angle) else 0.0
        spinning = bool(np.isfinite(rate) and abs(rate) >= STILL_RATE_LIMIT_DEG_S and one_way >= SPIN_CONSISTENCY)
        result["estimators"][name] = {
            "rate_deg_s": rate, "one_way": one_way, "fraction_with_estimate": fraction,
            "movement_deg": _movement_deg(t_us, angle, int(t_us[0]), int(t_us[-1])) if len(t_us) else 0.0,
            "no_spin": not spinning,
        }
    return result


def real_recordings_check(data_dir=None, estimators=("snn", "cpu"), cleanup_rule="ruler", engine="fast"):
    """Run :func:`wheel_check` on every wheel file and :func:`still_check` on the still file.

    ``cleanup_rule`` and ``engine`` are the spiking network's (:func:`run_estimators`).

    Returns
    -------
    dict or None
        ``wheels`` (list) and ``still`` (dict or None); None when the data folder is absent.
    """
    from plant.event_io import read_events

    data_dir = Path(data_dir) if data_dir else shared_data_dir()
    if data_dir is None or not data_dir.is_dir():
        return None
    options = {"cleanup_rule": cleanup_rule, "engine": engine}
    wheels = [wheel_check(read_events(path), estimators, **options)
              for path in sorted((data_dir / "wheel_davis346").glob("*.aedat4"))]
    still_path = data_dir / "davis346_static_imu" / "davis.aedat4"
    still = still_check(read_events(still_path), estimators, **options) if still_path.is_file() else None
    return {"wheels": wheels, "still": still}


