"""Throughput of the CPU baseline (event Hough transform + Kalman filter), events per second.

The simulated camera records the disk at 300 and 1200 °/s; the estimator alone is timed (best of
a few repeats), as it runs in the closed loop: one ``update`` per millisecond over the 3 ms
window. It keeps up with the camera when its events per second exceed the camera's event rate
(real-time factor ≤ 1) and one update takes less than its 1 ms period. Both engines
(:attr:`models.vision.hough_cpu.CpuHoughParameters.engine`) are timed in the same sitting, the NumPy
reference first; the compiled engine's goal is 10 M events/s, and its rows give the ratio.

The compiled rows also give the votes per event (each update's distinct pixels times the 180
angles, over its events: every one is an addition into a histogram row, the kernel's floor) and
the CPU time per vote with everything included: events per second are at most one over their
product.
"""

import os

from benchmarks._timing import best_cpu_of, best_of, spread
from models.vision.hough_cpu import CpuHoughParameters, run_cpu_estimator

#: The compiled engine's goal (events per second).
COMPILED_GOAL = 1e7

#: Disk speeds timed (deg/s).
SPEEDS_DEG_S = (300.0, 1200.0)


def _record(speed_deg_s, duration_s):
    from plant.camera import record_spinning_disk

    events, _, _ = record_spinning_disk(speed_deg_s, duration_s, seed=0)
    return events


def _spread(times):
    return spread(times, 1e3, "ms")


def _votes_per_event(events, end_us, n_theta=180, period_us=1000):
    """Additions into the accumulator per event: each 1 ms update's distinct pixels × the angles."""
    import numpy as np

    bounds = np.searchsorted(events["t"], np.arange(0, end_us + 1, period_us))
    pixels = events["y"].astype(np.int64) * 4096 + events["x"]
    distinct = sum(len(np.unique(pixels[lo:hi])) for lo, hi in zip(bounds[:-1], bounds[1:]))
    return n_theta * distinct / max(len(events), 1)


def run(quick=False):
    """Time the CPU baseline on the simulated camera, both engines.

    Returns
    -------
    list of dict
        Rows ``name``, ``value``, ``unit``, ``goal``, ``note``.
    """
    duration_s = 0.05 if quick else 0.2
    repeats = 1 if quick else 3
    rows = []
    numpy_params = CpuHoughParameters(engine="numpy")
    end_us = int(duration_s * 1e6)
    run_cpu_estimator(_record(300.0, 0.005), 240, 180)  # the compiled kernel loaded once
    for speed in SPEEDS_DEG_S:
        events = _record(speed, duration_s)
        best, times = best_of(repeats, lambda: run_cpu_estimator(events, 240, 180, numpy_params, 0, end_us))
        fast, fast_times = best_of(repeats + 2, lambda: run_cpu_estimator(events, 240, 180, None, 0, end_us))
        fast_cpu, _ = best_cpu_of(repeats + 2, lambda: run_cpu_estimator(events, 240, 180, None, 0, end_us))
        n_updates = len(run_cpu_estimator(events[:0], 240, 180, None, 0, end_us).t_us)
        camera_rate = len(events) / duration_s
        votes = _votes_per_event(events, end_us)
        note = f"{len(events):,} events in {duration_s:g} s at {speed:g} °/s ({camera_rate:.3g} events/s)"
        rows.append({"name": f"hough_cpu events/s @{speed:g} deg/s (NumPy reference)", "value": len(events) / best,
                     "unit": "events/s", "goal": f">= {camera_rate:.3g}",
                     "note": f"{note}, best of {repeats} ({_spread(times)}); goal: keep up with the simulated camera"})
        rows.append({"name": f"hough_cpu events/s @{speed:g} deg/s (compiled)", "value": len(events) / fast,
                     "unit": "events/s", "goal": f">= {COMPILED_GOAL:.3g}",
                     "note": f"{note}, best of {repeats + 2} ({_spread(fast_times)}); "
                             f"{best / fast:.1f}x the NumPy reference of the row above (same sitting); in CPU time "
                             f"{len(events) / fast_cpu:.3g} events/s; {votes:.0f} votes per event, "
                             f"{1e9 * fast_cpu / (votes * len(events)):.2f} ns of CPU per vote (everything "
                             f"included); load average {os.getloadavg()[0]:.1f}"})
        rows.append({"name": f"hough_cpu update time @{speed:g} deg/s (compiled)", "value": 1e3 * fast / n_updates,
                     "unit": "ms", "goal": "<= 1",
                     "note": f"mean wall time of one 1 ms update (3 ms window, 180 angles × 2 px bins); NumPy "
                             f"{1e3 * best / n_updates:.3f} ms"})
    rows.extend(_real_recording_rows(repeats))
    return rows


def _real_recording_rows(repeats):
    """Events per second on a real DAVIS346 wheel recording, when ../shared/data is there."""
    from models.experiments.vision_accuracy import shared_data_dir
    from plant.event_io import read_events

    data = shared_data_dir()
    path = data / "wheel_davis346" / "wheel_11_34_58_crop100.aedat4" if data else None
    if path is None or not path.is_file():
        return []
    recording = read_events(path)
    events, width, height = recording.events, recording.width, recording.height
    best, times = best_of(repeats, lambda: run_cpu_estimator(events, width, height, CpuHoughParameters(engine="numpy")))
    fast, fast_times = best_of(repeats + 2, lambda: run_cpu_estimator(events, width, height))
    duration_s = recording.duration_us * 1e-6
    note = f"{path.name}: {len(events):,} events in {duration_s:.2f} s, 346×260"
    return [{"name": "hough_cpu events/s, real wheel (NumPy reference)", "value": len(events) / best,
             "unit": "events/s", "goal": f">= {len(events) / duration_s:.3g}",
             "note": f"{note}, best of {repeats} ({_spread(times)})"},
            {"name": "hough_cpu events/s, real wheel (compiled)", "value": len(events) / fast, "unit": "events/s",
             "goal": f">= {COMPILED_GOAL:.3g}",
             "note": f"{note}, best of {repeats + 2} ({_spread(fast_times)}); {best / fast:.1f}x the NumPy reference"}]


if __name__ == "__main__":
    for row in run():
        print(f"{row['name']:<36} {row['value']:>10.4g} {row['unit']:<9} goal {row['goal']:<10} {row['note']}")
